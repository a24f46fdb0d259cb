"""`fracid tune MODEL.json`: printed gains, result JSON, figure, exit codes and one-line errors."""

import argparse
import json
import struct

from fracid_ros import tune_cli
from fracid_ros.core.identification import identify
import pytest


def run(argv):
    parser = argparse.ArgumentParser()
    parser.add_argument('--debug', action='store_true')
    tune_cli.add_arguments(parser)
    return tune_cli.run(parser.parse_args(argv))


@pytest.fixture(scope='module')
def g1_model(tmp_path_factory, request):
    from relay_pid.experiment import run_relay_experiment
    from relay_pid.presets import get_preset
    from relay_pid.presets import make_controller
    from trms_sim.linear import make_plant
    from fracid_ros.core.record import Record
    preset = get_preset('G1')
    rec = run_relay_experiment(make_plant('g1', 0.25), make_controller(preset), preset['duration'], preset['t0'])
    result = identify(Record.from_dataset_array(rec.as_array()), structure='fo1')
    path = tmp_path_factory.mktemp('tune') / 'g1.model.json'
    path.write_text(json.dumps(result.to_json()))
    return path


def test_tune_prints_old_blt_and_new_gains_and_writes_json_and_figure(g1_model, tmp_path, capsys):
    out, png = tmp_path / 'tune.json', tmp_path / 'tune.png'
    assert run([str(g1_model), '--preset', 'g1', '--maxiter', '20', '--json', str(out), '--figure', str(png)]) == 0
    printed = capsys.readouterr().out
    assert 'g11(s) = 12.8 / (16.7 s^1 + 1) e^(-1 s)' in printed
    for label in ('old ', 'BLT ', 'new '):
        assert label in printed
    data = json.loads(out.read_text())
    assert data['ok'] and data['new']['feasible'] and not data['old']['feasible']
    assert max(data['new']['robustness']['ms']) <= 1.6
    assert data['new']['iae_total'] < data['reference']['iae_total'] < data['old']['iae_total']
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # three rows (steps, inputs, |S| with the Ms limit) at 110 dpi: 11 x 9.9 in
    width, height = struct.unpack('>II', png.read_bytes()[16:24])
    assert (width, height) == (1210, 1089)


def test_tune_reads_a_relay_pid_parameter_file_and_reports_an_unmet_limit(g1_model, tmp_path, capsys):
    params = tmp_path / 'g1.yaml'
    params.write_text('/**/relay_pid:\n  ros__parameters:\n    sample_time: 0.25\n    pairing: [0, 0, 1, 1]\n'
                      '    loop1: {kp: 1.0, setpoint: 1.0, setpoint_before_step: 0.0}\n'
                      '    loop2: {kp: -0.1, setpoint: 2.0, setpoint_before_step: 0.0}\n')
    out = tmp_path / 'tune.json'
    status = run([str(g1_model), '--params', str(params), '--ms-max', '1.01', '--maxiter', '3', '--json', str(out)])
    assert status == 1
    printed = capsys.readouterr().out
    assert '# not met: loop' in printed and 'Ms' in printed
    data = json.loads(out.read_text())
    assert not data['ok'] and data['steps']['amplitudes'] == [1.0, 2.0]


@pytest.mark.parametrize('content, extra, match', [
    (None, [], 'no such file'),
    ('{"g11": {}}', [], "lacks the key 'num_coefficients'"),
    ('[1, 2]', [], 'expected a JSON object'),
    ('not json', [], 'not JSON'),
])
def test_bad_model_files_are_one_line_errors(tmp_path, capsys, content, extra, match):
    path = tmp_path / 'model.json'
    if content is not None:
        path.write_text(content)
    assert run([str(path), '--preset', 'g1'] + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and match in err and err.count('\n') == 1


def test_a_parameter_file_without_ros_parameters_is_refused(g1_model, tmp_path, capsys):
    params = tmp_path / 'bad.yaml'
    params.write_text('relay_pid: {kp: 1}\n')
    assert run([str(g1_model), '--params', str(params)]) == 2
    assert 'ros__parameters' in capsys.readouterr().err
