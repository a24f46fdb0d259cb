"""
Launch-free tests of the tuner's ``autotune`` service on G1 and the TRMS in lockstep (issue 7, "Done when").

The five nodes run in one process, each on its own SingleThreadedExecutor thread, in a private
context on a reserved DDS domain under a namespace of their own (``conftest.py``), with the
shipped settings of ``test_graph.py``: trms_sim (G1, lockstep), relay_pid (G1, settle check on),
the recorder (M = 512) and the identifier (structure fo1), plus the tuner.  One ``autotune``
call, made before the loops have settled (the tuner calls ``start_experiment`` again until
relay_pid takes it), runs the experiment, the fit, the design and the two verification runs.
The TRMS test runs the shipped TRMS experiment (fo2, M = 4096): about 3 min of wall time, the
fit and the design in child processes.
"""

import json
import pathlib
import re
import threading
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from fracid_ros.core import tuning
from fracid_ros.identifier_node import IdentifierNode
from fracid_ros.recorder_node import RecorderNode
from fracid_ros.tuner_node import current_setpoints
from fracid_ros.tuner_node import TunerNode
from fracid_ros.tuner_node import verification_parameters
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid.relay_pid_node import RelayPidNode
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trms_sim.testing import flat_parameters
from trms_sim.trms_sim_node import TrmsSimNode


ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_CONFIG = ROOT / 'src' / 'trms_sim' / 'config' / 'trms_sim_g1.yaml'
PID_CONFIG = ROOT / 'src' / 'relay_pid' / 'config' / 'g1.yaml'
RECORDER_CONFIG = ROOT / 'src' / 'fracid_ros' / 'config' / 'recorder.yaml'
IDENTIFIER_CONFIG = ROOT / 'src' / 'fracid_ros' / 'config' / 'identifier.yaml'
TRMS_SIM_CONFIG = ROOT / 'src' / 'trms_sim' / 'config' / 'trms_sim_lockstep.yaml'
TRMS_PID_CONFIG = ROOT / 'src' / 'relay_pid' / 'config' / 'trms.yaml'
SAMPLES = 512
RESULT_TIMEOUT = 90.0       # wall s from the call to tuning_result (about 15-25 s on two cores)
LATCHED = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
OLD = {'loop1': (1.0, 0.0, 0.0), 'loop2': (-0.1, 0.0, 0.0)}     # the shipped G1 gains (kp, ki, kd)
SETPOINTS = {'setpoint.kind': 'step', 'setpoint.step_time': 10.0, 'loop1.setpoint': 1.0,
             'loop1.setpoint_before_step': 0.0, 'loop1.step_delay': 0.0, 'loop2.setpoint': 1.0,
             'loop2.setpoint_before_step': 0.0, 'loop2.step_delay': 100.0, 'loop1.probe_step.size': 0.0,
             'loop2.probe_step.size': 0.0}
TRMS_PROBES = {'loop1.probe_step.time': 0.0, 'loop2.probe_step.time': 0.0}


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name) + '_' + uuid.uuid4().hex[:6]


class Probe(Node):
    def __init__(self, context, namespace):
        super().__init__('probe', context=context, namespace=namespace)
        self.lock = threading.Lock()
        self.results = []
        self.states = []
        self.create_subscription(String, 'tuning_result', self._on_result, LATCHED)
        self.create_subscription(DiagnosticArray, 'tuning_status', self._on_status, LATCHED)
        self.autotune = self.create_client(Trigger, 'autotune')
        self.tune = self.create_client(Trigger, 'tune')

    def _on_result(self, msg):
        with self.lock:
            self.results.append(json.loads(msg.data))

    def _on_status(self, msg):
        s = msg.status[0]
        with self.lock:
            self.states.append((s.message, {kv.key: kv.value for kv in s.values}.get('reason', '')))


def autotune_once(probe, pid, tuner, call, wait, trms, expect_failure=False):
    """
    One autotune call to its tuning_result: relay_pid's gains and setpoints after it, the result, wall s.

    ``expect_failure``: the call ends ``failed`` instead, and the result is None.
    """
    with probe.lock:
        before = (len(probe.results), len(probe.states))
    called = time.monotonic()
    answer = call(probe.autotune, Trigger.Request())
    assert answer.success and answer.message.startswith('started'), answer.message
    again = call(probe.autotune, Trigger.Request())
    assert not again.success and 'running' in again.message
    busy = call(probe.tune, Trigger.Request())
    assert not busy.success

    def ended():
        with probe.lock:
            return len(probe.results) > before[0] or any(m == 'failed' for m, _ in probe.states[before[1]:])
    # the TRMS: 180 s of sim per experiment at a few hundred samples/s, a 10-70 s fit and two
    # verifications: 4-7 min of wall time on two loaded cores
    assert wait(ended, RESULT_TIMEOUT * (8 if trms else 1)), f'no tuning_result; status {probe.states[-3:]}'
    wall = time.monotonic() - called
    if expect_failure:
        assert len(probe.results) == before[0] and probe.states[-1][0] == 'failed', probe.states[-3:]
    else:
        assert len(probe.results) > before[0], f'no tuning_result; status {probe.states[-3:]}'
    assert wait(lambda: probe.states[-1][0] != 'autotuning', 5.0)
    gains = {loop: tuple(pid.get_parameter(f'{loop}.{k}').value for k in ('kp', 'ki', 'kd')) for loop in OLD}
    setpoints = {k: pid.get_parameter(k).value for k in SETPOINTS | TRMS_PROBES}
    assert not tuner._autotuning
    return gains, setpoints, None if expect_failure else probe.results[-1], wall


def run_autotune(ros_context, namespace, spin, wait, call, tmp_path, plant='g1', structure='fo1',
                 identifier_params=None, expect_failure=False, **tuner_params):
    """Run the five nodes, call autotune once; return relay_pid's gains and setpoints after, result, probe, wall s."""
    runs, probe = run_autotunes(ros_context, namespace, spin, wait, call, tmp_path, 1, plant, structure,
                                identifier_params, expect_failure, **tuner_params)
    gains, setpoints, result, wall = runs[0]
    return gains, setpoints, result, probe, wall


def run_autotunes(ros_context, namespace, spin, wait, call, tmp_path, count, plant='g1', structure='fo1',
                  identifier_params=None, expect_failure=False, **tuner_params):
    """Run the five nodes, call autotune ``count`` times in a row: [(gains, setpoints, result, wall s)], probe."""
    ros = ['--ros-args', '--params-file']
    trms = plant == 'trms'
    pid = RelayPidNode(context=ros_context, namespace=namespace,
                       cli_args=ros + [str(TRMS_PID_CONFIG if trms else PID_CONFIG)])
    recorder = RecorderNode(context=ros_context, namespace=namespace, cli_args=ros + [str(RECORDER_CONFIG)],
                            parameter_overrides=[Parameter('samples', value=4096 if trms else SAMPLES),
                                                 Parameter('pre_window', value=73.0 if trms else 300.0),
                                                 Parameter('bag_directory', value=str(tmp_path))])
    identifier = IdentifierNode(context=ros_context, namespace=namespace, cli_args=ros + [str(IDENTIFIER_CONFIG)],
                                parameter_overrides=[Parameter(k, value=v) for k, v in
                                                     {'structure': structure, **(identifier_params or {})}.items()])
    params = {'maxiter': 15, 'auto': False, 'autotune.retry_period': 0.2, **tuner_params}
    tuner = TunerNode(context=ros_context, namespace=namespace,
                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    probe = Probe(ros_context, namespace)
    sim = TrmsSimNode(context=ros_context, namespace=namespace,
                      cli_args=ros + [str(TRMS_SIM_CONFIG if trms else SIM_CONFIG)])
    with spin(ros_context, [sim, pid, recorder, identifier, tuner, probe]):
        # the TRMS: once settled at the operating point (its experiment's probe steps come at the
        # start, its relays 70 s later); G1: at once
        start = 60.0 if trms else 1.0
        assert wait(lambda: sim.sim_time >= start, 30.0 + start / 2.0), f'sim at {sim.sim_time} s'
        runs = [autotune_once(probe, pid, tuner, call, wait, trms, expect_failure) for _ in range(count)]
    return runs, probe


def test_autotune_on_g1_keeps_better_gains_measured_as_predicted(ros_context, namespace, spin, wait, call,
                                                                 tmp_path):
    gains, setpoints, result, probe, wall = run_autotune(ros_context, namespace, spin, wait, call, tmp_path)
    report = result['autotune']
    assert report['kept'] and not report['restored'], report['reason']
    assert result['applied'] and probe.states[-1][0] == 'applied'
    stages = [r for m, r in probe.states if m == 'autotuning']
    assert any('settle' in r for r in stages)       # called before the loops settled: retried
    assert any('verifying the old' in r for r in stages) and any('verifying the new' in r for r in stages)
    old, new = report['old'], report['new']
    assert [[p[k] for k in ('kp', 'ki', 'kd')] for p in old['pids']] == [list(v) for v in OLD.values()]
    assert new['measured']['iae_total'] < old['measured']['iae_total']
    for key in ('old', 'new'):
        for i in range(2):
            assert report[key]['measured']['iae'][i] == pytest.approx(report[key]['predicted']['iae'][i], rel=0.15), \
                (key, i, report[key])
        assert report[key]['ratio'] == pytest.approx(1.0, abs=0.15)
    assert max(new['ms']) <= report['ms_max'][0] == 1.6
    for i, loop in enumerate(OLD):
        assert gains[loop] == pytest.approx(tuple(new['pids'][i][k] for k in ('kp', 'ki', 'kd')))
    assert setpoints == {**SETPOINTS, **TRMS_PROBES}    # the verification's setpoints were put back
    print(f"\nG1 autotune: measured IAE old {old['measured']['iae_total']:.4f}, new {new['measured']['iae_total']:.4f};"
          f" measured/predicted old {old['ratio']:.4f}, new {new['ratio']:.4f}; wall {wall:.1f} s "
          f"(sim to {report['sim_end']:.0f} s)")


def test_autotune_restores_the_old_gains_when_the_verification_is_not_good_enough(
        ros_context, namespace, spin, wait, call, tmp_path):
    # An improvement of 100 % cannot be measured: the new gains go on, are verified, and come off.
    gains, setpoints, result, probe, _ = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                                      **{'autotune.improvement_min': 1.0})
    report = result['autotune']
    assert not report['kept'] and report['restored']
    assert not result['applied'] and probe.states[-1][0] == 'restored'
    assert 'measured IAE' in report['reason'] and 'old gains restored' in report['reason']
    assert report['new']['measured']['iae_total'] < report['old']['measured']['iae_total']
    assert gains == OLD
    assert setpoints == {**SETPOINTS, **TRMS_PROBES}


def test_autotune_aborts_the_new_gains_verification_when_the_loops_leave_the_prediction(
        ros_context, namespace, spin, wait, call, tmp_path):
    # Measured and predicted agree to about 1e-4 of a step on G1: a bound of 1e-6 of a step trips
    # right after the first step, and the old gains go back before the run ends.
    gains, setpoints, result, probe, _ = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                                      **{'autotune.abort_deviation': 1e-6})
    report = result['autotune']
    assert not report['kept'] and report['restored'] and probe.states[-1][0] == 'restored'
    assert 'verification of the new gains was aborted' in report['reason'], report['reason']
    assert 'from its predicted response' in report['reason'] and 'old gains restored' in report['reason']
    assert 'measured' in report['old'] and 'measured' not in report['new']
    assert gains == OLD
    assert setpoints == {**SETPOINTS, **TRMS_PROBES}


def test_autotune_does_not_try_new_gains_when_the_model_mispredicts_the_running_loops(
        ros_context, namespace, spin, wait, call, tmp_path):
    # G1's model predicts the old loops' IAE to 1e-4: a tolerance of 1e-9 calls that a miss.
    gains, setpoints, result, probe, _ = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                                      **{'autotune.prediction_tolerance': 1e-9})
    report = result['autotune']
    assert not report['kept'] and not report['restored'] and probe.states[-1][0] == 'kept'
    assert 'the model does not describe the running loops' in report['reason'], report['reason']
    assert report['old']['ratio'] == pytest.approx(1.0, abs=1e-3)
    assert 'measured' in report['old'] and 'measured' not in report['new']
    assert gains == OLD
    assert setpoints == {**SETPOINTS, **TRMS_PROBES}


def test_autotune_keeps_the_old_gains_when_the_design_misses_the_ms_limit(
        ros_context, namespace, spin, wait, call, tmp_path):
    gains, _, result, probe, _ = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                              ms_max=1.01, maxiter=3)
    report = result['autotune']
    assert not report['kept'] and not report['restored'] and probe.states[-1][0] == 'kept'
    assert 'Ms' in report['reason'] and '> 1.01' in report['reason']
    assert 'measured' not in report['old'] and 'measured' not in report['new']
    assert gains == OLD


@pytest.mark.slow   # about 4 minutes: FRACID_SLOW=1 (BENCHMARKS.md, section 7)
def test_autotune_on_the_trms_keeps_gains_measured_better_or_restores_the_shipped_ones(
        ros_context, namespace, spin, wait, call, tmp_path):
    # The nonlinear TRMS, the shipped experiment (its probe steps at its start and 35 s later,
    # t0 = 70 s after the start; started at 60 s here, so steps at 60 s and 95 s, t0 = 130 s), the
    # identifier's fo2 structure, verification steps of 0.05 rad (pitch) and 0.1 rad (yaw), and
    # ms_max 2.5: at 1.6 no PID of relay_pid's law beats the shipped gains' IAE on this plant
    # (BENCHMARKS.md, section 7; the shipped loops have Ms 3.74 / 2.80 on its exact linearisation).
    # The fo2 model misses the pitch resonance (the identifier says "not ok"), and the design on
    # it depends on details: with t0 at 130.08 s the new gains measured -18 % and were kept, at
    # 130.09 s the design went elsewhere (Ms 1.32 / 2.49 on the model), measured +14 %, and the
    # shipped gains went back.  Both are the autotune's contract on a model it cannot trust: kept
    # only when measured better, otherwise the running gains exactly as they were.
    # The restore paths (forced failure, aborted verification, mispredicted loops) are G1's tests.
    shipped = flat_parameters(TRMS_PID_CONFIG)
    gains, setpoints, result, probe, wall = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                                         plant='trms', structure='fo2', steps=[0.05, 0.1], ms_max=2.5)
    report = result['autotune']
    old, new = report['old'], report['new']
    assert [[p[k] for k in ('kp', 'ki', 'kd')] for p in old['pids']] == \
        [[shipped[f'{loop}.{k}'] for k in ('kp', 'ki', 'kd')] for loop in OLD]
    # the model predicts the running loops (else no new gains would have been tried)
    assert old['ratio'] == pytest.approx(1.0, abs=0.15), old
    # the design's limits hold on the model; on the nonlinear plant the model's error moves the
    # overshoot (16.7 and 20.4 % measured on pitch and yaw in one run, under 20 in another)
    assert max(new['ms']) <= 2.5 and max(new['predicted']['overshoot']) <= 20.0
    for key in ('old', 'new'):
        assert report[key]['measured']['finite']
    assert new['measured']['saturation_run'] == [0.0, 0.0]          # never at a limit
    assert setpoints == {k: shipped[k] for k in setpoints}
    if report['kept']:
        assert not report['restored'] and probe.states[-1][0] == 'applied'
        assert new['measured']['iae_total'] < old['measured']['iae_total']
        # the model's prediction of the new loops is reported, not part of the contract on this
        # plant: one kept run measured 1.48 times the predicted IAE (the model misses the pitch
        # resonance), others within 15 %
        assert new['ratio'] is not None and 0.0 < new['ratio'] < 5.0, new
        # and the reason says so when the ratio is outside autotune.prediction_tolerance (0.5)
        assert (not 1 / 1.5 <= new['ratio'] <= 1.5) == ('model does not describe the new loops' in report['reason'])
        assert max(new['measured']['overshoot']) <= 25.0
        kept = [new['pids'][i][k] for i in range(2) for k in ('kp', 'ki', 'kd')]
        assert [v for loop in OLD for v in gains[loop]] == pytest.approx(kept)
    else:
        assert report['restored'] and probe.states[-1][0] == 'restored'
        assert 'measured IAE' in report['reason'] and 'old gains restored' in report['reason']
        assert new['measured']['iae_total'] >= old['measured']['iae_total']
        assert gains == {loop: tuple(shipped[f'{loop}.{k}'] for k in ('kp', 'ki', 'kd')) for loop in OLD}
    print(f"\nTRMS autotune: measured IAE shipped {old['measured']['iae_total']:.4f}, new "
          f"{new['measured']['iae_total']:.4f} ({'kept' if report['kept'] else 'restored'}); "
          f"measured/predicted {old['ratio']:.3f} / {new['ratio']:.3f}; "
          f"Ms {new['ms'][0]:.3f} / {new['ms'][1]:.3f}; wall {wall:.1f} s")


@pytest.mark.slow   # about 9 minutes: FRACID_SLOW=1 (BENCHMARKS.md, section 11)
def test_two_autotunes_in_a_row_on_the_trms_each_end_kept_or_restored_with_a_reason(
        ros_context, namespace, spin, wait, call, tmp_path):
    # Each experiment takes its own probe steps (relay_pid's experiment_step) and its relays 70 s
    # after its start, so the second record holds the steps and steady levels the fit needs as
    # the first does.  Before, the probe steps were timed once (60 s and 95 s): the second
    # record had none, one fit did not converge and another mispredicted the running loops
    # 11-fold.
    # autotune.rest_time: the second experiment's record starts 3 s before its steps, so the loops
    # must rest from the first autotune's last change (its verification; the yaw mode rings for
    # tens of seconds within relay_pid's settle band): without it, the record did not start at
    # rest, the fit lost the pitch step and g22 came out -0.12 against 5.5
    runs, probe = run_autotunes(ros_context, namespace, spin, wait, call, tmp_path, 2, plant='trms',
                                structure='fo2', steps=[0.05, 0.1], ms_max=2.5, **{'autotune.rest_time': 60.0})
    ends = [m for m, _ in probe.states if m in ('applied', 'kept', 'restored', 'failed')]
    assert 'failed' not in ends and len(ends) == 2, probe.states
    lines = []
    for k, (gains, _, result, wall) in enumerate(runs):
        report = result['autotune']
        old, new = report['old'], report['new']
        assert report['reason'], report
        if report['kept']:
            # the model of the experiment predicted the loops that ran it (else nothing is tried)
            assert old['ratio'] == pytest.approx(1.0, abs=0.5), (k, old)
            assert new['measured']['iae_total'] < old['measured']['iae_total']
        else:
            # restored after a verification, or the design refused with its reason (nothing tried)
            assert report['restored'] or 'measured' not in new, report['reason']
        end = 'applied' if report['kept'] else 'restored' if report['restored'] else 'kept (old gains)'
        measured = ', '.join(f"{key} {report[key]['measured']['iae_total']:.4f}" for key in ('old', 'new')
                             if 'measured' in report[key])
        lines.append(f"autotune {k + 1}: {end}; measured IAE {measured or 'none'}; wall {wall:.0f} s; "
                     f"{report['reason']}")
    print('\n' + '\n'.join(lines))


def test_autotune_fails_at_once_with_the_reason_when_the_identification_fails(
        ros_context, namespace, spin, wait, call, tmp_path):
    # A window of 0.5 s after t0 holds no relay period: the identifier refuses the dataset.
    gains, setpoints, result, probe, wall = run_autotune(ros_context, namespace, spin, wait, call, tmp_path,
                                                         identifier_params={'window': 0.5}, expect_failure=True)
    state, reason = probe.states[-1]
    assert state == 'failed' and 'the identification of the experiment failed' in reason, probe.states[-1]
    assert wall < RESULT_TIMEOUT and gains == OLD
    assert setpoints == {**SETPOINTS, **TRMS_PROBES}


def test_a_tuner_that_stops_mid_autotune_leaves_the_loops_on_the_values_before_its_trial(
        ros_context, namespace, spin, wait, call, tmp_path):
    """The tuner goes away with the new gains on and the verification's setpoints set: relay_pid's lease runs out."""
    ros = ['--ros-args', '--params-file']
    pid = RelayPidNode(context=ros_context, namespace=namespace, cli_args=ros + [str(PID_CONFIG)])
    recorder = RecorderNode(context=ros_context, namespace=namespace, cli_args=ros + [str(RECORDER_CONFIG)],
                            parameter_overrides=[Parameter('samples', value=SAMPLES),
                                                 Parameter('pre_window', value=300.0),
                                                 Parameter('bag_directory', value=str(tmp_path))])
    identifier = IdentifierNode(context=ros_context, namespace=namespace, cli_args=ros + [str(IDENTIFIER_CONFIG)],
                                parameter_overrides=[Parameter('structure', value='fo1')])
    lease = 1.0
    tuner = TunerNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter(k, value=v) for k, v in {'maxiter': 15, 'auto': False, 'autotune.retry_period': 0.2,
                                           'autotune.trial_lease': lease}.items()])
    probe = Probe(ros_context, namespace)
    sim = TrmsSimNode(context=ros_context, namespace=namespace, cli_args=ros + [str(SIM_CONFIG)])

    def values():
        gains = {loop: tuple(pid.get_parameter(f'{loop}.{k}').value for k in ('kp', 'ki', 'kd')) for loop in OLD}
        return gains, {k: pid.get_parameter(k).value for k in SETPOINTS | TRMS_PROBES}

    def verifying_the_new_gains():
        with probe.lock:
            stage = any(m == 'autotuning' and 'verifying the new' in r for m, r in probe.states)
        return stage and values()[1]['setpoint.step_time'] != SETPOINTS['setpoint.step_time']
    with spin(ros_context, [sim, pid, recorder, identifier, probe]):
        with spin(ros_context, [tuner]):
            assert wait(lambda: sim.sim_time >= 1.0, 30.0)
            assert call(probe.autotune, Trigger.Request()).success
            assert wait(verifying_the_new_gains, RESULT_TIMEOUT), probe.states[-3:]
            during = values()
            stopped = time.monotonic()
        # the tuner is gone (its executor stopped, the node destroyed): no renewal, no result
        assert wait(lambda: values() == (OLD, SETPOINTS | TRMS_PROBES), lease + 3.0), values()
        back = time.monotonic() - stopped
        assert pid.get_parameter('trial.lease').value == 0.0
        t_back = sim.sim_time
        assert wait(lambda: sim.sim_time > t_back + 20.0, 10.0)     # the loops run on
    assert during[0] != OLD and during[1] != SETPOINTS | TRMS_PROBES
    assert not probe.results and probe.states[-1][0] == 'autotuning'
    assert back < lease + 3.0
    print(f'\nthe values from before the trial were back {back:.2f} s after the tuner stopped (lease {lease:g} s)')


def test_verification_parameters_step_from_the_present_setpoints():
    values = {**SETPOINTS, 'loop1.probe_step.time': 60.0, 'loop1.probe_step.size': 0.05,
              'loop2.probe_step.time': 0.0}
    assert current_setpoints(values, 9.99) == (0.0, 0.0)
    assert current_setpoints(values, 70.0) == (1.05, 0.0)
    assert current_setpoints(values, 200.0) == (1.05, 1.0)
    assert current_setpoints({**values, 'setpoint.kind': 'constant'}, 0.0) == (1.0, 1.0)
    with pytest.raises(ValueError, match='steady setpoint'):
        current_setpoints({**values, 'setpoint.kind': 'mixed_sinusoid'}, 0.0)
    steps = tuning.StepSequence((0.5, -0.2), 10.1)
    change = verification_parameters((1.05, 1.0), steps, 0.25, 500.0)
    assert change == {'setpoint.kind': 'step', 'setpoint.step_time': 499.875,
                      'loop1.setpoint_before_step': 1.05, 'loop1.setpoint': 1.55, 'loop1.step_delay': 0.0,
                      'loop1.probe_step.size': 0.0, 'loop2.setpoint_before_step': 1.0, 'loop2.setpoint': 0.8,
                      'loop2.step_delay': 10.0, 'loop2.probe_step.size': 0.0}


def test_autotune_without_relay_pid_fails_with_the_reason_and_can_be_called_again(ros_context, namespace, spin,
                                                                                  wait, call):
    tuner = TunerNode(context=ros_context, namespace=namespace,
                      parameter_overrides=[Parameter('service_timeout', value=0.3)])
    probe = Probe(ros_context, namespace)
    with spin(ros_context, [tuner, probe]):
        for _ in range(2):
            assert call(probe.autotune, Trigger.Request()).success
            assert wait(lambda: probe.states and probe.states[-1][0] == 'failed', 10.0), probe.states
            assert 'start_experiment' in probe.states[-1][1] and 'not available' in probe.states[-1][1]
            assert wait(lambda: not tuner._autotuning, 2.0)
            probe.states.clear()
    assert not probe.results
