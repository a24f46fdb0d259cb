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


# ---------------------------------------------------------------------------------- n loops

@pytest.fixture(scope='module')
def column_model(tmp_path_factory):
    """The Ogunnaike-Ray column's true elements as a model JSON of three outputs (g11 .. g33)."""
    from fracid_ros.core.models import FractionalModel
    from trms_sim.linear import plant_spec
    data = {f'g{i + 1}{j + 1}': FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients,
                                                e.den_orders, e.delay).to_dict()
            for i, row in enumerate(plant_spec('or3').elements) for j, e in enumerate(row)}
    path = tmp_path_factory.mktemp('tune3') / 'or3.model.json'
    path.write_text(json.dumps(data))
    return path


def test_tune_designs_three_loops_from_a_relay_pid_parameter_file_of_three_loops(column_model, tmp_path, capsys):
    params = tmp_path / 'or3.yaml'
    params.write_text('/**/relay_pid:\n  ros__parameters:\n    loops: 3\n    sample_time: 0.25\n'
                      '    pairing: [0, 0, 1, 1, 2, 2]\n'
                      '    loop1: {kp: 1.5, setpoint: 1.0, setpoint_before_step: 0.0}\n'
                      '    loop2: {kp: -0.3, setpoint: 0.5, setpoint_before_step: 0.0}\n'
                      '    loop3: {kp: 2.6, setpoint: 1.0, setpoint_before_step: 0.0}\n')
    out, png = tmp_path / 'tune.json', tmp_path / 'tune.png'
    status = run([str(column_model), '--params', str(params), '--structure', 'pi', '--maxiter', '4',
                  '--json', str(out), '--figure', str(png)])
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert 'g33(s) = (10.1 s + 0.87) / (73.13 s^2 + 22.69 s + 1) e^(-1 s)' in printed
    assert 'loop 3' in printed and 'Ms <= [1.6, 1.6, 1.6]' in printed
    data = json.loads(out.read_text())
    assert data['ok'] and len(data['new']['pids']) == 3 and data['steps']['amplitudes'] == [1.0, 0.5, 1.0]
    assert max(data['new']['robustness']['ms']) <= 1.6 and data['new']['robustness']['stable']
    assert data['new']['iae_total'] < data['reference']['iae_total'] < data['old']['iae_total']
    # three columns (one per loop) of three rows at 110 dpi: 16.5 x 9.9 in
    width, height = struct.unpack('>II', png.read_bytes()[16:24])
    assert (width, height) == (1815, 1089)


@pytest.mark.parametrize('extra, match', [
    (['--preset', 'or3'], 'the model has 2 outputs, the loops (preset OR3) are 3'),
    (['--preset', 'g1', '--steps', '1,1,1'], '--steps needs 2 values'),
    (['--preset', 'g1', '--ms-max', '1.5,1.5,1.5'], '--ms-max needs one value or 2'),
    (['--preset', 'g1', '--u-operating', '0'], '--u-operating needs 2 values'),
])
def test_counts_that_do_not_match_the_loops_are_one_line_errors(g1_model, capsys, extra, match):
    assert run([str(g1_model)] + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and match in err and err.count('\n') == 1


def test_a_parameter_file_of_three_loops_needs_six_pairing_numbers(column_model, tmp_path, capsys):
    params = tmp_path / 'bad3.yaml'
    params.write_text('/**/relay_pid:\n  ros__parameters:\n    loops: 3\n    pairing: [0, 0, 1, 1]\n')
    assert run([str(column_model), '--params', str(params)]) == 2
    assert 'pairing must be [out1, in1, out2, in2, out3, in3] (6 numbers for loops: 3)' in capsys.readouterr().err
