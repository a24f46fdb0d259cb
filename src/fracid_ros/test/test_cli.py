"""The `fracid identify` command: output, model JSON, exit codes and one-line errors."""

import contextlib
import io
import json
from pathlib import Path
import re
import sys
from types import SimpleNamespace

from fracid_ros.cli import main
from fracid_ros.core.identification import element_names
from fracid_ros.core.models import FractionalModel
import numpy as np
import pytest

# the generators of the n x n benchmark: random plants of n loops and their relay runs
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / 'benchmarks'))
from square import random_plant  # noqa: E402


@pytest.fixture
def g1_csv(tmp_path, relay_record):
    path = tmp_path / 'g1.csv'
    relay_record('G1').to_csv(path)
    return path


def test_identify_prints_the_models_and_writes_the_json(g1_csv, tmp_path, capsys):
    out = tmp_path / 'model.json'
    assert main(['identify', str(g1_csv), '--json', str(out), '--structure', 'fo1', '--window', '128']) == 0
    printed = capsys.readouterr().out
    assert 'g21(s) = 6.6 / (10.9 s^1 + 1) e^(-7 s)' in printed
    data = json.loads(out.read_text())
    assert {'g11', 'g12', 'g21', 'g22', 'fit', 'samples', 'sample_time', 'structure', 'warnings'} <= set(data)
    assert data['g12']['num_coefficients'][0] == pytest.approx(-18.9, rel=1e-3)


def test_csv_without_relay_column_needs_t0(tmp_path, capsys, relay_record):
    rec = relay_record('G1')
    path = tmp_path / 'norelay.csv'
    lines = ['t,u1,u2,y1,y2'] + [','.join(repr(float(v)) for v in row)
                                 for row in zip(rec.t, rec.u[:, 0], rec.u[:, 1], rec.y[:, 0], rec.y[:, 1])]
    path.write_text('\n'.join(lines) + '\n')
    assert main(['identify', str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and 'give the relay switch time t0' in err
    assert err.count('\n') == 1 and 'Traceback' not in err
    assert main(['identify', str(path), '--t0', '300', '--structure', 'fo1', '--transient', 'off']) == 0


@pytest.mark.parametrize('content, match', [
    (None, 'no such file'),
    ('t,u1,y1,y2\n0,1,2,3\n', r'missing column\(s\) u2'),
    ('t,u1,u2,y1,y2,relay\n' + ''.join(f'{k},1,x,0,0,0\n' for k in range(20)), "column u2 holds 'x'"),
    ('t,u1,u2,y1,y2,relay\n' + ''.join(f'{k},{k % 3},{k % 2},0,0,0\n' for k in range(40)), 'never switched'),
])
def test_bad_input_is_one_line_on_stderr_and_exit_2(tmp_path, capsys, content, match):
    path = tmp_path / 'bad.csv'
    if content is not None:
        path.write_text(content)
    assert main(['identify', str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and err.count('\n') == 1
    assert re.search(match, err), err


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ValueError, match='no such file'):
        main(['--debug', 'identify', str(tmp_path / 'nope.csv')])


def test_bad_option_values_are_argparse_errors(g1_csv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(['identify', str(g1_csv), '--fixed-delay', 'g21:7'])
    assert exc.value.code == 2
    assert 'expected ELEMENT=SECONDS' in capsys.readouterr().err


# --------------------------------------------------------------------------- the model JSON
ELEMENT_KEYS = {'num_coefficients', 'num_orders', 'den_coefficients', 'den_orders', 'delay'}


def assert_model_json(data):
    """The model JSON of docs/interfaces.md: keys and types, as a consumer relies on them."""
    from fracid_ros.offline import model_json_problems
    assert model_json_problems(data) == []
    assert {'g11', 'g12', 'g21', 'g22', 'fit', 'samples', 'sample_time', 'structure', 'warnings'} <= set(data)
    for g in ('g11', 'g12', 'g21', 'g22'):
        assert set(data[g]) == ELEMENT_KEYS
        for key in ELEMENT_KEYS - {'delay'}:
            assert isinstance(data[g][key], list) and all(isinstance(v, float) for v in data[g][key])
        assert data[g]['den_orders'][-1] == 0.0
        assert isinstance(data[g]['delay'], float) and data[g]['delay'] >= 0
    assert set(data['fit']) == {'y1', 'y2'}
    assert all(set(f) == {'cost', 'e_t'} and all(isinstance(v, float) for v in f.values())
               for f in data['fit'].values())
    assert isinstance(data['samples'], int) and isinstance(data['sample_time'], float)
    assert data['structure'] in ('fo1', 'fo2', 'foptd', 'mixed')
    assert isinstance(data['warnings'], list) and all(isinstance(w, str) for w in data['warnings'])


def test_the_written_json_follows_the_interface_schema(g1_csv, tmp_path):
    out = tmp_path / 'model.json'
    assert main(['identify', str(g1_csv), '--json', str(out), '--structure', 'fo1']) == 0
    data = json.loads(out.read_text())
    assert_model_json(data)
    assert data['samples'] == 512 and data['sample_time'] == 0.25 and data['structure'] == 'fo1'
    assert data['g21']['delay'] == pytest.approx(7.0, abs=1e-4)


@pytest.mark.parametrize('change, problem', [
    (lambda d: d.pop('g22'), 'g22 is missing'),
    (lambda d: d['g11'].pop('delay'), 'g11.delay is missing'),
    (lambda d: d['g12'].update(num_orders='0'), "g12.num_orders is '0'; expected a list of numbers"),
    (lambda d: d['g21'].update(den_coefficients=[]), 'g21.den_coefficients is []; expected a list of numbers'),
    (lambda d: d['g11'].update(delay=True), 'g11.delay is True; expected a number'),
    (lambda d: d.update(samples=512.0), 'samples is 512.0; expected an integer'),
    (lambda d: d.update(warnings='none'), 'warnings must be a list of strings'),
    (lambda d: d['fit'].update(y1={'cost': 'x'}), 'fit.y1 must hold the numbers cost and e_t'),
])
def test_model_json_problems_name_the_key_and_the_rule(change, problem):
    from fracid_ros.offline import model_json_problems
    data = {g: {'num_coefficients': [1.0], 'num_orders': [0.0], 'den_coefficients': [2.0, 1.0],
                'den_orders': [1.0, 0.0], 'delay': 0.5} for g in ('g11', 'g12', 'g21', 'g22')}
    data.update(fit={'y1': {'cost': 1.0, 'e_t': None}, 'y2': {'cost': 1.0, 'e_t': 0.1}}, samples=512,
                sample_time=0.25, structure='fo1', warnings=[])
    assert model_json_problems(data) == []
    change(data)
    assert model_json_problems(data) == [problem]


# --------------------------------------------------------------------------- progress
def test_progress_names_the_stages_on_stderr_only_when_asked(g1_csv, capsys):
    assert main(['identify', str(g1_csv), '--structure', 'fo1', '--progress']) == 0
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    stages = [re.match(r'fracid: +(\d+) % (.*) \(\d+\.\d s\)$', line) for line in lines]
    assert all(stages), lines
    names = [m.group(2) for m in stages]
    assert names[0] == 'y1 window fo1: screening' and names[-1] == 'done'
    for output in ('y1', 'y2'):
        for fit in ('window', 'record'):
            # every fit goes through the stages of the global search in order
            own = [n.split(': ')[1] for n in names if n.startswith(f'{output} {fit} fo1: ')]
            assert own[:2] == ['screening', 'coarse refinement'] and own[-1] == 'fine refinement', (output, fit, own)
    percents = [int(m.group(1)) for m in stages]
    assert percents == sorted(percents) and percents[0] == 0 and percents[-1] == 100
    assert percents[names.index('y2 window fo1: screening')] == 50
    assert 'fracid:' not in captured.out
    # Not a terminal and not asked: nothing on stderr.
    assert main(['identify', str(g1_csv), '--structure', 'fo1']) == 0
    assert capsys.readouterr().err == ''


def test_a_live_progress_line_is_redrawn_and_cleared():
    import io
    from fracid_ros.offline import ProgressLine
    stream = io.StringIO()
    line = ProgressLine(stream, live=True)
    line('y1 fo1: screening', 0.0)
    line('y2 fo2: fine refinement', 0.875)
    line.close()
    text = stream.getvalue()
    # two redraws in place, then the line blanked and the cursor back at its start
    assert '\n' not in text and text.count('\r') == 4
    frames = text.split('\r')[1:]
    assert frames[1].startswith('fracid: [#####################...]  88 % y2 fo2: fine refinement (')
    assert frames[2] == ' ' * len(frames[1]) and frames[3] == ''


# --------------------------------------------------------------------------- validate, compare
def test_validate_prints_e_t_and_the_relative_error_and_writes_the_figure(g1_csv, tmp_path, capsys):
    model = tmp_path / 'model.json'
    assert main(['identify', str(g1_csv), '--json', str(model), '--structure', 'fo1']) == 0
    capsys.readouterr()
    figure, out = tmp_path / 'val.png', tmp_path / 'val.json'
    assert main(['validate', str(model), str(g1_csv), '--figure', str(figure), '--json', str(out),
                 '--window', '300,']) == 0
    printed = capsys.readouterr().out
    assert '# compared over 300 s .. 427.75 s (512 samples)' in printed
    rows = dict(re.findall(r'^(y[12]) +(\S+) +\S+$', printed, re.M))
    data = json.loads(out.read_text())
    assert set(data) == {'model', 'data', 'span', 'samples', 'steady_state', 'rest_samples', 'e_t',
                         'relative_error_percent'}
    assert data['span'] == [300.0, 427.75] and data['samples'] == 512 and data['rest_samples'] == 40
    for name in ('y1', 'y2'):
        # the exact models of G1 are recovered: the verification error is the discretisation's only
        assert data['e_t'][name] < 1e-8 and data['relative_error_percent'][name] < 0.01
        assert float(rows[name]) == pytest.approx(data['e_t'][name], rel=1e-3)
    assert figure.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and figure.stat().st_size > 20_000


def test_validate_accepts_a_csv_without_relay_and_needs_no_t0(tmp_path, capsys, relay_record):
    rec = relay_record('G1')
    path = tmp_path / 'run.csv'
    rows = np.column_stack([rec.t, rec.u, rec.y])
    path.write_text('t,u1,u2,y1,y2\n' + ''.join(','.join(repr(float(v)) for v in row) + '\n' for row in rows))
    model = tmp_path / 'truth.json'
    from fracid_ros.offline import model_json
    from fracid_ros.offline import truth_models
    model.write_text(json.dumps(model_json(truth_models(plant='g1'))))
    assert main(['validate', str(model), str(path)]) == 0
    printed = capsys.readouterr().out
    assert 'no relay switch' in printed and '(1712 samples)' in printed


def test_compare_tabulates_ours_the_baseline_and_the_paper(g1_csv, tmp_path, capsys):
    out = tmp_path / 'cmp.json'
    assert main(['compare', str(g1_csv), '--plant', 'g1', '--structure', 'fo1', '--json', str(out)]) == 0
    printed = capsys.readouterr().out
    assert re.search(r'^fracid \(fo1\) +0\.00 +0\.00 +0\.00 +0\.00$', printed, re.M)
    assert re.search(r'^Table 2, proposed: printed e_f +4\.51 +7\.72 +6\.44 +4\.41$', printed, re.M)
    data = json.loads(out.read_text())
    assert set(data) == {'data', 'truth', 'w_c', 'methods'}
    assert data['truth'] == 'G1' and data['w_c']['g21'] == pytest.approx(0.271, abs=1e-3)
    assert list(data['methods']) == ['fracid', 'foptd', 'paper.proposed', 'paper.proposed_snr20',
                                     'paper.berner2017a']
    for name, entry in data['methods'].items():
        assert {'label', 'models', 'e_f', 'static_gain_error'} <= set(entry)
        assert set(entry['e_f']) == set(entry['static_gain_error']) == {'g11', 'g12', 'g21', 'g22'}
        assert all(set(entry['models'][g]) == ELEMENT_KEYS for g in entry['models'])
    assert data['methods']['fracid']['converged'] is True
    assert max(data['methods']['fracid']['e_f'].values()) < 0.01
    # G1 is first order plus delay: the integer baseline is exact on it too
    assert max(data['methods']['foptd']['e_f'].values()) < 0.01
    berner = data['methods']['paper.berner2017a']
    assert berner['printed_e_f'] == {'g11': 12.9246, 'g12': 7.7301, 'g21': 3.2263, 'g22': 2.8706}
    # recomputed with w_c = the true phase crossover: g11's static gain 15.9 against 12.8
    assert berner['static_gain_error']['g11'] == pytest.approx(100 * 3.1 / 12.8)


def test_compare_with_a_truth_file_and_our_model_file(g1_csv, tmp_path, capsys):
    from fracid_ros.offline import model_json
    from fracid_ros.offline import truth_models
    truth = tmp_path / 'truth.json'
    truth.write_text(json.dumps(model_json(truth_models(plant='G1'))))
    assert main(['compare', str(g1_csv), '--truth', str(truth), '--model', str(truth),
                 '--structure', 'fo1']) == 0
    printed = capsys.readouterr().out
    assert re.search(r'^fracid \(truth\.json\) +0\.00 +0\.00 +0\.00 +0\.00$', printed, re.M)
    assert 'Table 2' not in printed          # no plant named: no printed models
    assert main(['compare', str(g1_csv), '--truth', str(truth), '--paper', 'g1', '--model', str(truth),
                 '--structure', 'fo1']) == 0
    assert 'Table 2, Berner et al. (2017a)' in capsys.readouterr().out


# --------------------------------------------------------------------------- bad input
def _one_line_error(capsys):
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and err.count('\n') == 1 and 'Traceback' not in err, err
    return err


@pytest.mark.parametrize('content, match', [
    ('not json', r'is not JSON \(Expecting value at line 1, column 1\)'),
    ('[1, 2]', r'holds a JSON list; expected an object with g11'),
    ('{"g11": {}}', r'is not a model JSON: g11.num_coefficients is missing; g11.num_orders is missing; '
                    r'g11.den_coefficients is missing \(and \d+ more\)'),
    (json.dumps({g: {'num_coefficients': [1.0], 'num_orders': [2.0], 'den_coefficients': [1.0, 1.0],
                     'den_orders': [1.0, 0.0], 'delay': 0.0} for g in ('g11', 'g12', 'g21', 'g22')}),
     r'g11: the model is improper: numerator order 2.0 exceeds denominator order 1.0'),
    (None, r'no such model file'),
])
def test_a_bad_model_file_is_one_line(g1_csv, tmp_path, capsys, content, match):
    model = tmp_path / 'model.json'
    if content is not None:
        model.write_text(content)
    assert main(['validate', str(model), str(g1_csv)]) == 2
    assert re.search(match, _one_line_error(capsys))


def test_too_few_samples_after_t0_is_one_line(tmp_path, capsys, relay_record):
    rec = relay_record('G1')
    cut = tmp_path / 'short.csv'
    k = rec.index_t0 + 20
    from fracid_ros.core.record import Record
    Record.from_arrays(rec.t[:k], rec.u[:k, 0], rec.u[:k, 1], rec.y[:k, 0], rec.y[:k, 1], t0=rec.t0).to_csv(cut)
    assert main(['identify', str(cut)]) == 2
    assert 'the window holds 20 samples (5 s from 300 s); at least 32 are needed' in _one_line_error(capsys)


@pytest.mark.parametrize('argv, match', [
    (['validate', '{model}', '{csv}', '--window', '500,600'], r'the span 500 s .. 600 s holds 0 sample\(s\)'),
    (['validate', '{model}', '{csv}', '--rest', '-1'], r'--rest must be a positive span in s; got -1'),
    (['identify', '{csv}', '--namespace', '/g1'], r'is read as a CSV: the namespace and topic names apply to bags'),
    (['identify', '{missing}'], r'missing.csv: no such file or directory; expected a rosbag2 directory, an .mcap'),
    (['identify', '{binary}'], r'binary.csv is not a CSV text file'),
    (['identify', '{csv}', '--json', '{nodir}'], r"--json .*nodir/model.json: the directory .*nodir does not exist"),
    (['identify', '{csv}', '--report', '{csv}'], r"--report .*g1.csv is a file; expected a directory"),
    (['validate', '{model}', '{csv}', '--figure', '{nodir}'], r"--figure .*nodir/model.json: the directory"),
])
def test_bad_values_are_one_line_errors(g1_csv, tmp_path, capsys, argv, match):
    from fracid_ros.offline import model_json
    from fracid_ros.offline import truth_models
    model = tmp_path / 'truth.json'
    model.write_text(json.dumps(model_json(truth_models(plant='g1'))))
    binary = tmp_path / 'binary.csv'
    binary.write_bytes(b'\x89PNG\r\n\x1a\n\xff\xfe\x00')
    names = {'model': model, 'csv': g1_csv, 'missing': tmp_path / 'missing.csv', 'binary': binary,
             'nodir': tmp_path / 'nodir' / 'model.json'}
    assert main([a.format(**names) for a in argv + ['--structure', 'fo1'] * (argv[0] == 'identify')]) == 2
    assert re.search(match, _one_line_error(capsys))


def test_argparse_refuses_bad_spans_and_plants(g1_csv, tmp_path, capsys):
    for argv, match in ((['validate', 'm.json', str(g1_csv), '--window', '5,1'], 'expected START < END'),
                        (['compare', str(g1_csv), '--plant', 'g7'], "invalid choice: 'G7'"),
                        (['compare', str(g1_csv)], 'one of the arguments --plant --truth is required')):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and match in capsys.readouterr().err


def test_replay_is_a_fracid_command_and_a_missing_bag_is_one_line(tmp_path, capsys):
    missing = tmp_path / 'no_such_bag'
    assert main(['replay', str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and 'no such bag' in err[0]


# --------------------------------------------------------------------------- three loops
@pytest.fixture(scope='module')
def column_run(tmp_path_factory):
    """
    ``fracid identify`` of a relay run of a random 3 x 3 plant of fractional lags (seed 3 of
    benchmarks/square.py: fo1 fits it exactly) as a CSV, run once for the tests below (the fit takes
    about 3 s): the plant's elements, the files, the status and what it printed.
    """
    elements, record = random_plant(3, 3)
    directory = tmp_path_factory.mktemp('column')
    run = SimpleNamespace(elements=elements, csv=directory / 'column.csv', model=directory / 'model.json',
                          report=directory / 'report')
    record.to_csv(run.csv)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        run.status = main(['identify', str(run.csv), '--structure', 'fo1', '--json', str(run.model),
                           '--report', str(run.report)])
    run.printed = printed.getvalue()
    return run


def test_identify_of_three_loops_writes_the_nine_elements_and_a_report_of_three_outputs(column_run):
    assert column_run.status == 0, column_run.printed
    names = element_names(3)
    printed = column_run.printed.splitlines()
    assert [line.split('(s) = ')[0] for line in printed if '(s) = ' in line] == list(names)
    assert [line.split(':')[0] for line in printed if re.match(r'# y\d: ', line)] == ['# y1', '# y2', '# y3']
    data = json.loads(column_run.model.read_text())
    assert set(names) <= set(data) and set(data['uncertainty']) == set(names)
    assert set(data['fit']) == {'y1', 'y2', 'y3'} and data['diagnostics']['ok'] is True
    assert set(data['diagnostics']['outputs']) == {'y1', 'y2', 'y3'}
    for i in range(3):
        for j in range(3):
            g = f'g{i + 1}{j + 1}'
            assert set(data[g]) == ELEMENT_KEYS
            assert FractionalModel.from_dict(data[g]).static_gain() == pytest.approx(
                column_run.elements[i][j].static_gain(), rel=1e-3), g
    report = (column_run.report / 'report.md').read_text()
    assert re.findall(r'^\| (y\d) \| fo1 \|', report, re.M) == ['y1', 'y2', 'y3']
    assert re.findall(r'^\| (g\d\d) \| ', report, re.M) == list(names)
    assert 'The most correlated pair of the 3 inputs over the window' in report
    for figure in ('record.png', 'outputs.png', 'nyquist.png', 'bode.png'):
        assert (column_run.report / figure).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f'({figure})' in report


def test_validate_of_the_three_loop_model_on_its_record_prints_y1_to_y3(column_run, tmp_path, capsys):
    assert column_run.status == 0
    out = tmp_path / 'validation.json'
    assert main(['validate', str(column_run.model), str(column_run.csv), '--json', str(out),
                 '--report', str(tmp_path / 'report')]) == 0
    printed = capsys.readouterr().out
    rows = re.findall(r'^(y\d) +(\S+) +(\S+)$', printed, re.M)
    assert [name for name, _, _ in rows] == ['y1', 'y2', 'y3']
    # the exact models, driven from the record's start: the discretisation's error only
    assert all(float(error) < 0.1 for _, _, error in rows)
    data = json.loads(out.read_text())
    assert set(data['e_t']) == set(data['relative_error_percent']) == {'y1', 'y2', 'y3'}
    assert len(data['steady_state']['u']) == len(data['steady_state']['y']) == 3
    report = (tmp_path / 'report' / 'report.md').read_text()
    assert re.findall(r'^\| (y\d) \| ', report, re.M) == ['y1', 'y2', 'y3']


def test_a_model_of_other_loops_than_the_record_or_with_an_element_missing_is_one_line(
        column_run, g1_csv, tmp_path, capsys):
    from fracid_ros.offline import model_json
    from fracid_ros.offline import truth_models
    tito = tmp_path / 'tito.json'
    tito.write_text(json.dumps(model_json(truth_models(plant='g1'))))
    assert main(['validate', str(tito), str(column_run.csv)]) == 2
    assert re.search(r'tito.json is a model of 2 loop\(s\) \(g11..g22\) and .*column.csv a record of 3; expected a '
                     r'model of as many loops as the record', _one_line_error(capsys))
    assert main(['validate', str(column_run.model), str(g1_csv)]) == 2
    assert re.search(r'model.json is a model of 3 loop\(s\) \(g11..g33\) and .*g1.csv a record of 2',
                     _one_line_error(capsys))
    data = json.loads(column_run.model.read_text())
    damages = ((lambda d: d.pop('g23'), r'is not a model JSON: g23 is missing'),
               (lambda d: d.pop('g33'), r'is not a model JSON: g33 is missing'),
               (lambda d: d['g31'].update(delay='x'), r"g31.delay is 'x'; expected a number"),
               (lambda d: d['g13'].pop('delay'), r'g13.delay is missing'),
               (lambda d: d['g32'].update(num_orders=[]), r'g32.num_orders is \[\]; expected a list of numbers'),
               (lambda d: d['g33'].update(den_orders=[0.0, 1.0]), r'g33: den_orders must be strictly decreasing'))
    for change, problem in damages:
        damaged = json.loads(json.dumps(data))
        change(damaged)
        path = tmp_path / 'damaged.json'
        path.write_text(json.dumps(damaged))
        assert main(['validate', str(path), str(column_run.csv)]) == 2
        assert re.search(problem, _one_line_error(capsys))


def test_compare_a_truth_and_a_rest_of_two_loops_refuse_a_record_of_three(column_run, capsys):
    csv = str(column_run.csv)
    assert main(['compare', csv, '--plant', 'g1']) == 2
    assert re.search(r'fracid compare compares the four elements of a TITO plant with its truth; .*column.csv is a '
                     r'record of 3 loops', _one_line_error(capsys))
    assert main(['identify', csv, '--plant', 'g1']) == 2
    assert '--plant and --truth compare the four elements of a TITO plant' in _one_line_error(capsys)
    # per-loop values: 2c of them, checked against the record's loops before the fit
    assert main(['identify', csv, '--rest-before', '0,0,0,0']) == 2
    assert r'rest_before must be 6 finite numbers (u1..u3, y1..y3)' in _one_line_error(capsys)
    with pytest.raises(SystemExit):
        main(['identify', csv, '--rest-before', '0,0,0,0,0'])
    assert 'expected four finite numbers U1,U2,Y1,Y2 (2c numbers U1..Uc,Y1..Yc' in capsys.readouterr().err


def test_a_model_json_of_one_or_three_loops_is_read_with_its_own_elements(tmp_path):
    from fracid_ros.offline import model_json_problems
    from fracid_ros.offline import read_model_json
    element = {'num_coefficients': [1.0], 'num_orders': [0.0], 'den_coefficients': [2.0, 1.0],
               'den_orders': [1.0, 0.0], 'delay': 0.5}
    one = tmp_path / 'one.json'
    one.write_text(json.dumps({'g11': element, 'fit': {'y1': {'cost': 1.0, 'e_t': 0.1}}}))
    assert model_json_problems(json.loads(one.read_text())) == []
    assert list(read_model_json(one)) == ['g11']
    three = {f'g{i}{j}': element for i in (1, 2, 3) for j in (1, 2, 3)}
    assert model_json_problems(three) == []
    del three['g32']
    assert model_json_problems(three) == ['g32 is missing']
    # no element at all: the TITO keys are what is missing
    assert model_json_problems({'fit': {}})[:2] == ['g11 is missing', 'g12 is missing']


def test_compare_refuses_a_model_or_a_truth_that_is_not_of_two_loops(g1_csv, tmp_path, capsys):
    element = {'num_coefficients': [1.0], 'num_orders': [0.0], 'den_coefficients': [2.0, 1.0],
               'den_orders': [1.0, 0.0], 'delay': 0.5}
    three = tmp_path / 'three.json'
    three.write_text(json.dumps({f'g{i}{j}': element for i in (1, 2, 3) for j in (1, 2, 3)}))
    assert main(['compare', str(g1_csv), '--truth', str(three)]) == 2
    assert 'three.json is a model of 3 loop(s)' in _one_line_error(capsys)
    assert main(['compare', str(g1_csv), '--plant', 'g1', '--model', str(three)]) == 2
    assert 'compares the four elements of a TITO plant; ' in _one_line_error(capsys)
