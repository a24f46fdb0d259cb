"""
Launch-free tests of the tuner node on plants of n loops: the Ogunnaike-Ray column (3 x 3).

relay_pid runs the shipped OR3 settings (``loops: 3``, three P loops); a probe plays the
identifier and publishes the ``model`` message of the column's exact elements (g11 .. g33).
The tuner reads relay_pid's three loops, designs the 9 gains and sets loop1 .. loop3; a model
whose number of loops is not relay_pid's is refused with both numbers in the reason.  The
autotune test adds trms_sim's column in lockstep: every stage of the autotune (experiment,
model, design, the verification of the old and the new gains, keep or restore) on three loops,
with the probe's exact model in place of the identifier's fit (the fit of the column's relay
record takes about a minute by itself: ``benchmarks/tuning_square.py``).
"""

import json
import math
import pathlib
import re
import threading
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from fracid_ros.core import tuning
from fracid_ros.tuner_node import current_setpoints
from fracid_ros.tuner_node import loops_from_parameters
from fracid_ros.tuner_node import read_names
from fracid_ros.tuner_node import setpoint_names
from fracid_ros.tuner_node import TunerNode
from fracid_ros.tuner_node import verification_parameters
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid.relay_pid_node import RelayPidNode
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_tuner_node import g1_event   # the model message of a built-in plant's exact elements
from trms_sim.testing import flat_parameters
from trms_sim.trms_sim_node import TrmsSimNode

ROOT = pathlib.Path(__file__).resolve().parents[1]
PID_CONFIG = ROOT / 'src' / 'relay_pid' / 'config'
OR3_PID = PID_CONFIG / 'or3.yaml'
OR3_SIM = ROOT / 'src' / 'trms_sim' / 'config' / 'trms_sim_or3.yaml'
LATCHED = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOOPS = ('loop1', 'loop2', 'loop3')
GAINS = ('kp', 'ki', 'kd')
#: The shipped OR3 gains (kp, ki, kd) of the three loops.
OR3_OLD = {'loop1': (1.5, 0.0, 0.0), 'loop2': (-0.3, 0.0, 0.0), 'loop3': (2.6, 0.0, 0.0)}
#: autotune.lead of the column's autotunes, sim s: the setpoint call must be answered within it,
#: and in lockstep the column's 0.25 s samples go by fast.  With the default 10 s (40 samples) a
#: full test run once saw the answer come more than 21 sim s after the call (the first step at
#: 1121.25 s, relay_pid taking the setpoints at 1132.5 s): 240 samples here.
COLUMN_LEAD = 60.0


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name) + '_' + uuid.uuid4().hex[:6]


def autotune_once(probe, sim, relay_pid, call, wait, timeout):
    """One autotune call to its end: (wall s, relay_pid's gains, its setpoints, the tuning state)."""
    assert wait(lambda: sim.sim_time >= 1.0, 30.0), f'sim at {sim.sim_time} s'
    started = time.monotonic()
    answer = call(probe.autotune, Trigger.Request())
    assert answer.success, answer.message
    assert wait(lambda: probe.results or probe.last_state()[0] == 'failed', timeout), probe.states[-3:]
    wall = time.monotonic() - started
    assert probe.results, f'no tuning_result; status {probe.states[-3:]}'
    assert wait(lambda: probe.last_state()[0] != 'autotuning', 5.0)
    gains = gains_of(relay_pid)
    setpoints = {k: relay_pid.get_parameter(k).value for k in setpoint_names(3)}
    return wall, gains, setpoints, probe.last_state()[0]


class Probe(Node):
    def __init__(self, context, namespace, publishes_model=True):
        super().__init__('probe', context=context, namespace=namespace)
        self.lock = threading.Lock()
        self.results = []
        self.states = []
        self.experiment = []
        # (the tuner drops every model while a node other than model_source publishes the topic)
        self.model_pub = self.create_publisher(ParameterEvent, 'model', LATCHED) if publishes_model else None
        self.create_subscription(String, 'tuning_result', self._on_result, LATCHED)
        self.create_subscription(DiagnosticArray, 'tuning_status', self._on_status, LATCHED)
        self.create_subscription(DiagnosticArray, 'experiment_status', self._on_experiment, LATCHED)
        self.tune = self.create_client(Trigger, 'tune')
        self.autotune = self.create_client(Trigger, 'autotune')

    def _on_result(self, msg):
        with self.lock:
            self.results.append(json.loads(msg.data))

    def _on_status(self, msg):
        s = msg.status[0]
        with self.lock:
            self.states.append((s.message, {kv.key: kv.value for kv in s.values}.get('reason', '')))

    def _on_experiment(self, msg):
        for s in msg.status:
            with self.lock:
                self.experiment.append(s.message)

    def last_state(self):
        with self.lock:
            return self.states[-1] if self.states else ('', '')


def tuner_node(context, namespace, **params):
    params = {'maxiter': 8, 'model_source': 'probe', **params}      # the probe plays the identifier
    return TunerNode(context=context, namespace=namespace,
                     parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def relay_pid_node(context, namespace, config=OR3_PID):
    return RelayPidNode(context=context, namespace=namespace, cli_args=['--ros-args', '--params-file', str(config)])


def gains_of(relay_pid):
    return {loop: tuple(relay_pid.get_parameter(f'{loop}.{k}').value for k in GAINS) for loop in LOOPS}


def test_a_model_of_the_column_retunes_relay_pids_three_loops(ros_context, namespace, spin, wait):
    relay_pid = relay_pid_node(ros_context, namespace)
    tuner = tuner_node(ros_context, namespace, apply=True)
    probe = Probe(ros_context, namespace)
    with spin(ros_context, [relay_pid, tuner, probe]):
        probe.model_pub.publish(g1_event(namespace + '/identifier', 'or3'))
        assert wait(lambda: probe.results or probe.last_state()[0] == 'failed', timeout=120.0), probe.states
        assert probe.results, f'no tuning_result; status {probe.states}'
        result = probe.results[-1]
        assert result['ok'] and result['applied'], (result['applied_reason'], result.get('reasons'))
        assert wait(lambda: probe.last_state()[0] == 'applied', 5.0), probe.states
        assert probe.last_state()[1] == 'applied to relay_pid'
        gains = gains_of(relay_pid)
    new = result['new']
    assert len(new['pids']) == 3 and len(new['robustness']['ms']) == 3
    for i, loop in enumerate(LOOPS):
        assert gains[loop] == pytest.approx(tuple(new['pids'][i][k] for k in GAINS)), loop
        assert gains[loop] != OR3_OLD[loop]
        # the loops' signs are the column's: loop 2 (g22 < 0) keeps negative gains
        assert math.copysign(1.0, new['pids'][i]['kp']) == math.copysign(1.0, OR3_OLD[loop][0])
    assert [[p[k] for k in GAINS] for p in result['old']['pids']] == [list(v) for v in OR3_OLD.values()]
    assert max(new['robustness']['ms']) <= 1.6 and new['robustness']['stable']
    assert new['iae_total'] < result['reference']['iae_total'] < result['old']['iae_total']
    assert result['steps']['amplitudes'] == [1.0, 0.5, 1.0]       # relay_pid's OR3 setpoint steps


@pytest.mark.parametrize('pid_config, plant, model_loops, pid_loops', [
    ('g1.yaml', 'or3', 3, 2),
    ('or3.yaml', 'g1', 2, 3),
])
def test_a_model_whose_loops_are_not_relay_pids_is_refused_naming_both(ros_context, namespace, spin, wait, call,
                                                                       pid_config, plant, model_loops, pid_loops):
    relay_pid = relay_pid_node(ros_context, namespace, PID_CONFIG / pid_config)
    tuner = tuner_node(ros_context, namespace, apply=True, auto=False)
    probe = Probe(ros_context, namespace)
    with spin(ros_context, [relay_pid, tuner, probe]):
        before = gains_of_loops(relay_pid, pid_loops)
        probe.model_pub.publish(g1_event(namespace + '/identifier', plant))
        assert wait(lambda: tuner._models is not None, timeout=10.0)
        assert tuning.model_size(tuner._models) == model_loops
        assert call(probe.tune, Trigger.Request()).success
        assert wait(lambda: probe.last_state()[0] == 'failed', timeout=20.0), probe.states
        reason = probe.last_state()[1]
        assert f'the model has {model_loops} loops' in reason and f'relay_pid runs {pid_loops}' in reason, reason
        assert not probe.results
        assert gains_of_loops(relay_pid, pid_loops) == before
        assert not tuner._busy


def gains_of_loops(relay_pid, n):
    return [tuple(relay_pid.get_parameter(f'loop{i + 1}.{k}').value for k in GAINS) for i in range(n)]


def test_the_loops_of_three_from_relay_pid_parameters():
    values = {k: v for k, v in flat_parameters(OR3_PID).items() if k in read_names(3)}
    loops, steps = loops_from_parameters(values, (0.1, 0.2, 0.3))
    assert loops.n == 3 and loops.pairing == ((0, 0), (1, 1), (2, 2))
    assert [p.kp for p in loops.pids] == [1.5, -0.3, 2.6]
    assert steps == (1.0, 0.5, 1.0) and loops.u_operating == (0.1, 0.2, 0.3)
    assert loops.u_limits == ((-math.inf, math.inf),) * 3
    # two loops: the same as before (core.messages.loops_from_values)
    g1 = {k: v for k, v in flat_parameters(PID_CONFIG / 'g1.yaml').items() if k in read_names(2)}
    assert loops_from_parameters(g1)[0].n == 2
    with pytest.raises(ValueError, match=r'pairing must be \[out1, in1, \.\.\., outN, inN\]'):
        loops_from_parameters({**values, 'pairing': [0, 0, 1]})
    with pytest.raises(ValueError, match='loop3.kp'):
        loops_from_parameters({k: v for k, v in values.items() if k != 'loop3.kp'})
    assert read_names(2)[:3] == ['sample_time', 'pairing', 'anti_windup'] and len(read_names(3)) == 3 + 30
    assert setpoint_names(3)[-1] == 'loop3.probe_step.size'


def test_verification_setpoints_of_three_loops_step_one_segment_apart():
    values = {k: v for k, v in flat_parameters(OR3_PID).items() if k in setpoint_names(3)}
    assert current_setpoints(values, 0.0) == (0.0, 0.0, 0.0)
    assert current_setpoints(values, 100.0) == (1.0, 0.5, 1.0)
    steps = tuning.StepSequence((1.0, 0.5, -1.0), 20.1)
    change = verification_parameters((1.0, 0.5, 1.0), steps, 0.25, 300.0)
    k1, k2, k3, _ = steps.indices(0.25)
    assert change['setpoint.step_time'] == 299.875
    assert [change[f'loop{i}.setpoint'] for i in (1, 2, 3)] == [2.0, 1.0, 0.0]
    assert [change[f'loop{i}.step_delay'] for i in (1, 2, 3)] == [0.0, (k2 - k1) * 0.25, (k3 - k1) * 0.25]
    assert all(change[f'loop{i}.probe_step.size'] == 0.0 for i in (1, 2, 3))
    assert set(change) <= set(setpoint_names(3))
    with pytest.raises(ValueError, match='one setpoint per loop'):
        verification_parameters((1.0, 0.5), steps, 0.25, 300.0)


def test_autotune_on_the_column_runs_every_stage_on_three_loops(ros_context, namespace, spin, wait, call):
    # The column in lockstep, relay_pid's OR3 loops, the probe's exact model published when the
    # relays go in (in place of the identifier's fit).  The exact model predicts the shipped P
    # loops' IAE (measured on the linear column under relay_pid's own laws, as in
    # benchmarks/tuning_square.py); the new gains are kept when they measure better.
    shipped = flat_parameters(OR3_PID)
    sim = TrmsSimNode(context=ros_context, namespace=namespace, cli_args=['--ros-args', '--params-file', str(OR3_SIM)])
    relay_pid = relay_pid_node(ros_context, namespace)
    tuner = tuner_node(ros_context, namespace, auto=False, maxiter=5, segment=60.0,
                       **{'autotune.retry_period': 0.2, 'autotune.settle_time': 150.0,
                          'autotune.lead': COLUMN_LEAD})
    probe = Probe(ros_context, namespace)
    sent = []

    def publish_model_when_running():
        with probe.lock:
            running = 'running' in probe.experiment
        if running and not sent:
            sent.append(time.monotonic())
            probe.model_pub.publish(g1_event(namespace + '/identifier', 'or3'))
    probe.create_timer(0.05, publish_model_when_running)
    with spin(ros_context, [sim, relay_pid, tuner, probe]):
        wall, gains, setpoints, state = autotune_once(probe, sim, relay_pid, call, wait, 170.0)
    result = probe.results[-1]
    report = result['autotune']
    stages = [r for m, r in probe.states if m == 'autotuning']
    assert any('verifying the old' in r for r in stages) and any('verifying the new' in r for r in stages), stages
    old, new = report['old'], report['new']
    assert [[p[k] for k in GAINS] for p in old['pids']] == [list(v) for v in OR3_OLD.values()]
    assert len(old['measured']['iae']) == 3 and len(new['measured']['iae']) == 3
    # the exact model predicts the running loops' IAE loop by loop
    for i in range(3):
        assert old['measured']['iae'][i] == pytest.approx(old['predicted']['iae'][i], rel=0.1), (i, old)
    assert old['ratio'] == pytest.approx(1.0, abs=0.1)
    assert max(new['ms']) <= 1.6
    assert setpoints == {k: shipped[k] for k in setpoints}      # the verification's setpoints were put back
    if report['kept']:
        assert state == 'applied' and result['applied'] and not report['restored']
        assert new['measured']['iae_total'] < old['measured']['iae_total']
        for i, loop in enumerate(LOOPS):
            assert gains[loop] == pytest.approx(tuple(new['pids'][i][k] for k in GAINS))
    else:
        assert state == 'restored' and report['restored'], report['reason']
        assert gains == OR3_OLD
    new_iae = new.get('measured', {}).get('iae_total', math.nan)
    print(f"\nOR3 autotune: {state}; measured IAE old {old['measured']['iae_total']:.2f} "
          f"(predicted {old['predicted']['iae_total']:.2f}), new {new_iae:.2f} "
          f"(predicted {new['predicted']['iae_total']:.2f}); Ms {', '.join(f'{v:.3f}' for v in new['ms'])}; "
          f'wall {wall:.1f} s (sim to {report["sim_end"]:.0f} s)')


def test_autotune_on_the_column_through_the_recorder_and_the_identifier(ros_context, namespace, spin, wait, call,
                                                                       tmp_path):
    # The whole graph: trms_sim's column, relay_pid's OR3 loops, the recorder (M = 512 from t0,
    # from rest), the identifier (fo1, g33 a lag pair; the fit in its child process, as shipped)
    # and the tuner; one autotune call.
    from fracid_ros.identifier_node import IdentifierNode
    from fracid_ros.recorder_node import RecorderNode
    ros = ['--ros-args', '--params-file']
    config = ROOT / 'src' / 'fracid_ros' / 'config'
    shipped = flat_parameters(OR3_PID)
    sim = TrmsSimNode(context=ros_context, namespace=namespace, cli_args=ros + [str(OR3_SIM)])
    relay_pid = relay_pid_node(ros_context, namespace)
    recorder = RecorderNode(context=ros_context, namespace=namespace, cli_args=ros + [str(config / 'recorder.yaml')],
                            parameter_overrides=[Parameter('samples', value=512), Parameter('pre_window', value=300.0),
                                                 Parameter('bag_directory', value=str(tmp_path))])
    identifier = IdentifierNode(context=ros_context, namespace=namespace,
                                cli_args=ros + [str(config / 'identifier.yaml')],
                                parameter_overrides=[Parameter('structure', value='fo1'),
                                                     Parameter('lag_pairs', value=['g33'])])
    tuner = tuner_node(ros_context, namespace, model_source='identifier', auto=False, maxiter=5, segment=60.0,
                       **{'autotune.retry_period': 0.2, 'autotune.settle_time': 150.0,
                          'autotune.lead': COLUMN_LEAD})
    probe = Probe(ros_context, namespace, publishes_model=False)
    with spin(ros_context, [sim, relay_pid, recorder, identifier, tuner, probe]):
        wall, gains, setpoints, state = autotune_once(probe, sim, relay_pid, call, wait, 400.0)
    result = probe.results[-1]
    report = result['autotune']
    old, new = report['old'], report['new']
    assert [[p[k] for k in GAINS] for p in old['pids']] == [list(v) for v in OR3_OLD.values()]
    assert old['ratio'] == pytest.approx(1.0, abs=0.15), old
    assert max(new['ms']) <= 1.6
    assert setpoints == {k: shipped[k] for k in setpoints}
    assert report['kept'] and state == 'applied', report['reason']
    assert new['measured']['iae_total'] < old['measured']['iae_total']
    for i, loop in enumerate(LOOPS):
        assert gains[loop] == pytest.approx(tuple(new['pids'][i][k] for k in GAINS))
    print(f"\nOR3 autotune through the identifier: {state}; measured IAE old {old['measured']['iae_total']:.2f} "
          f"(predicted {old['predicted']['iae_total']:.2f}), new {new['measured']['iae_total']:.2f} "
          f"(predicted {new['predicted']['iae_total']:.2f}); Ms {', '.join(f'{v:.3f}' for v in new['ms'])}; "
          f'wall {wall:.1f} s (sim to {report["sim_end"]:.0f} s)')
