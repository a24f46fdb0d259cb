"""The demo's experiment settings, without running the graph (test/test_demo.py runs it)."""

import pathlib

import pytest

from fracid_ros.demo import build_parser
from fracid_ros.demo import described_experiment
from fracid_ros.demo import main
from fracid_ros.demo import shipped_experiment

ROOT = pathlib.Path(__file__).resolve().parents[3]


def test_the_shipped_experiments_take_the_presets_t0_and_a_power_of_two_of_the_window():
    trms, g1, g2 = (shipped_experiment(n) for n in ('trms', 'g1', 'g2'))
    assert (trms.start_at, trms.sample_time, trms.samples) == (60.0, 0.01, 4096)   # 50 s window
    # the TRMS record starts 3 s before the experiment's first probe step (at its start, 60 s),
    # at the operating point; the relays join 70 s after the start
    assert 130.0 - trms.pre_window == pytest.approx(57.0)
    assert (g1.start_at, g1.samples, g2.start_at, g2.samples) == (300.0, 512, 96.0, 1024)
    # the linear plants' records reach back to the rest at t = 0, with room for a late call
    assert g1.pre_window > g1.start_at and g2.pre_window > g2.start_at


def test_a_described_plant_takes_the_sample_time_of_its_controller_file():
    e = described_experiment(ROOT / 'src/trms_sim/config/g1_wood_berry.yaml',
                             ROOT / 'src/relay_pid/config/g1.yaml', 300.0, 128.0)
    assert (e.sample_time, e.samples, e.start_at) == (0.25, 512, 300.0)
    assert pathlib.Path(e.controller_config).is_absolute()


def test_a_described_plant_needs_a_relay_pid_file(tmp_path):
    bad = tmp_path / 'params.yaml'
    bad.write_text('/**/relay_pid:\n  ros__parameters:\n    loop1: {kp: 1.0}\n')
    with pytest.raises(ValueError, match='no ros__parameters.sample_time'):
        described_experiment(ROOT / 'src/trms_sim/config/g1_wood_berry.yaml', bad, 10.0, 32.0)
    with pytest.raises(FileNotFoundError, match='no such file'):
        described_experiment(tmp_path / 'missing.yaml', bad, 10.0, 32.0)


@pytest.mark.parametrize('argv, message', [
    (['--plant', 'g3'], "--plant must be one of trms, g1, g2, or3 or a .yaml file, got 'g3'"),
    (['--plant', 'my_plant.yaml'], 'needs --controller FILE and --t0 S'),
    (['--plant', 'g1', '--t0', '100'], '--controller, --t0 and --window are for a YAML plant'),
])
def test_bad_demo_arguments_are_one_line_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_the_defaults_are_the_trms_in_lockstep_into_bags():
    args = build_parser().parse_args([])
    assert (args.plant, args.mode, str(args.bag_directory)) == ('trms', 'lockstep', 'bags')


def test_the_simulator_and_the_controller_run_on_the_events_executor_unless_told_otherwise(tmp_path):
    # The EventsExecutor about doubles the four-process lockstep rate (BENCHMARKS.md, section 3);
    # the recorder and the identifier take the message info and guard conditions it lacks.
    from fracid_ros.demo import node_commands
    for argv, expected in (([], 'events'), (['--executor', 'single'], 'single')):
        args = build_parser().parse_args(argv + ['--bag-directory', str(tmp_path)])
        commands = node_commands(shipped_experiment('trms'), args)
        for name in ('trms_sim', 'relay_pid'):
            command = commands[name]
            assert command[command.index('--executor') + 1] == expected, name
        for name in ('recorder', 'identifier'):
            assert '--executor' not in commands[name], name


def test_the_column_is_identified_with_its_g33_as_a_lag_pair_and_the_others_with_none(tmp_path):
    from fracid_ros.demo import node_commands
    assert shipped_experiment('or3').lag_pairs == ('g33',)
    assert shipped_experiment('g1').lag_pairs == ()
    for argv, plant, expected in ((['--plant', 'or3'], 'or3', ['lag_pairs:=[g33]']),
                                  (['--plant', 'g1'], 'g1', []),
                                  (['--plant', 'g1', '--lag-pair', 'g21'], 'g1', ['lag_pairs:=[g21]'])):
        args = build_parser().parse_args(argv + ['--bag-directory', str(tmp_path)])
        identifier = node_commands(shipped_experiment(plant), args)['identifier']
        assert [a for a in identifier if a.startswith('lag_pairs')] == expected
