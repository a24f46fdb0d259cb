"""
The main job (``python -m fracid_ros.demo``, what ``tools/demo`` runs) on G1, as a user runs it.

The four nodes as separate processes on a reserved DDS domain, the one service call, and then
what the user is promised: the four models printed in the paper's notation within e_f <= 2 %,
the bag in the bag directory (read back by :func:`fracid_ros.bag_io.read_record`, relay in at the
call), and the model JSON beside it, equal to the printed models.
"""

import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

import domain_coordinator
from fracid_ros import bag_io
from fracid_ros.core.identification import ELEMENTS
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.models import FractionalModel
from fracid_ros.demo import _Watcher
from rosgraph_msgs.msg import Clock
from trms_sim.linear import plant_spec

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEMO_TIMEOUT = 180.0        # wall s (about 15 s on two cores)
LATENCY = 0.1               # wall s from the demo's seeing sim t >= t0 to the relays in


def node_log(tmp_path, node):
    """The lines a node of the demo logged (rcl's log files under ROS_LOG_DIR)."""
    lines = [line for path in sorted((tmp_path / 'log').glob('*.log'))
             for line in path.read_text(errors='replace').splitlines() if f'.{node}]' in line]
    return '\n'.join(lines[-40:])


@pytest.mark.parametrize('executor', ['single', 'events'])
def test_the_demo_on_g1_prints_four_models_and_leaves_the_bag_and_the_model_json(tmp_path, executor):
    # events: trms_sim and relay_pid on rclpy's EventsExecutor (the demo's --executor)
    bags = tmp_path / 'bags'
    with domain_coordinator.domain_id() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=str(tmp_path / 'log'))
        done = subprocess.run(
            [sys.executable, '-m', 'fracid_ros.demo', '--plant', 'g1', '--structure', 'fo1',
             '--bag-directory', str(bags), '--timeout', str(DEMO_TIMEOUT - 30.0),
             '--executor', executor],
            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=DEMO_TIMEOUT)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = done.stdout
    # The call once the demo sees sim t >= 300 s.  The lockstep runs on while the demo polls its
    # /clock (every 20 ms) and the call travels, so the bound is a wall-time latency, 0.1 s, at
    # the lockstep rate the demo measured (2688 samples/s of 0.25 s once: 323.25 s, 35 ms late).
    match = re.search(r'\[demo\] start_experiment at sim t = (\d+\.\d+) s', out)
    rate = re.search(r'lockstep to t0 [\d.]+ s \((\d+) samples/s\)', out)
    assert match and rate, out
    latest = 300.0 + max(20.0, LATENCY * float(rate.group(1)) * 0.25)
    assert 300.0 <= float(match.group(1)) <= latest, out
    printed = {m.group(1): m.group(0) for m in re.finditer(r'^(g\d\d)\(s\) = .*$', out, re.M)}
    assert sorted(printed) == list(ELEMENTS)
    (bag,) = [p for p in bags.iterdir() if p.is_dir()]
    record = bag_io.read_record(bag)
    assert record.t[0] == 0.0 and 300.0 <= record.t0 <= latest, (record.t[0], record.t0,
                                                                 node_log(tmp_path, 'recorder'))
    model = json.loads(bag.with_name(bag.name + '.model.json').read_text())
    assert model['structure'] == 'fo1' and model['warnings'] == []
    assert model['diagnostics'] == {'ok': True, 'reasons': []}
    assert 'verdict: ok, the models can be used' in out
    assert model['samples'] == 512 and model['sample_time'] == 0.25
    true = plant_spec('g1').elements
    for i in range(2):
        for j in range(2):
            g = f'g{i + 1}{j + 1}'
            fitted = FractionalModel.from_dict(model[g])
            assert fitted.format(g) == printed[g]
            assert frequency_error(fitted, true[i][j]) <= 2.0, printed[g]
    assert re.search(r'e_f \(eq\. 36.*g22 [\d.e-]+ %', out)
    assert re.search(r'call -> model [\d.]+ s', out)
    # the controller stops with the simulator once the record is in, not on its watchdog
    assert 'simulator and controller stopped' in out
    assert 'watchdog' not in node_log(tmp_path, 'relay_pid'), node_log(tmp_path, 'relay_pid')
    assert re.search(r'stages: start-up [\d.]+ s; simulator up [\d.]+ s; '
                     r'lockstep to t0 [\d.]+ s \(\d+ samples/s\); '
                     r'experiment recorded [\d.]+ s; dataset to model [\d.]+ s', out), out


def test_the_demo_takes_clock_only_when_it_reads_the_sim_time_and_times_the_lockstep_from_sample_0(
        ros_context):
    # Each /clock woke the demo's spinning executor, once per sample: 0.6-1.2 ms of CPU per
    # sample, 15-20 % of what the graph took on two cores.  And the lockstep rate to t0 was
    # counted from the simulator's process start (2-7 s of imports, discovery and start hold).
    watcher = _Watcher(ros_context, '/demo_settings')
    try:
        assert '/clock' not in {sub.topic_name for sub in watcher.node.subscriptions}
        (clock,) = watcher.clock_node.subscriptions
        assert clock.topic_name == '/clock' and clock.qos_profile.depth == 1
        assert watcher.sim_now() == -1.0 and watcher.first_clock is None

        def clock_at(sim):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(sim), int(round((sim % 1.0) * 1e9))
            watcher._on_clock(msg)

        clock_at(25.0)                          # the first taken: sample 100 of 0.25 s
        seen_at = watcher.first_clock[0]
        clock_at(200.0)                         # sample 800
        first, rate = watcher.since_first_clock(seen_at + 1.4, 0.25)
        assert rate == pytest.approx(700 / 1.4)
        assert first == pytest.approx(seen_at - 100 / rate)    # sample 0, put back at that rate
    finally:
        watcher.clock_executor.shutdown()
        watcher.clock_node.destroy_node()
        watcher.node.destroy_node()
