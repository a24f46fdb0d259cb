"""
Launch-free tests of the relay_pid node against a small lockstep plant node written here.

The plant node wraps ``trms_sim.plants.make_plant`` and runs in lockstep: it publishes the state
of sample k, waits for the command of that sample, steps, and publishes sample k + 1.  Since both
the plant and the controller are deterministic, a run through the graph must give the same
record as the pure library (:func:`relay_pid.experiment.run_relay_experiment`) with the same t0;
several tests assert exactly that, which checks the adapter (stamps, t0, one command per state)
sample by sample.
"""

import math
import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time

from lockstep_plant import LockstepPlant
from lockstep_plant import state_message
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid.experiment import run_relay_experiment
from relay_pid.presets import PRESETS
from relay_pid.relay_pid_node import controller_from_parameters
from relay_pid.relay_pid_node import parameter_table
from relay_pid.relay_pid_node import PARAMETERS
from relay_pid.relay_pid_node import RelayPidNode
from relay_pid.relay_pid_node import SERVICE_QOS
from relay_pid.relay_analysis import oscillation_metrics
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trms_sim.plants import make_plant
from trms_sim.testing import flat_parameters

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
FAST = {'settle.check': False}


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name)


def make_graph(context, namespace, plant='g1', config='g1.yaml', **overrides):
    """A relay_pid node (shipped config + overrides) and a lockstep plant."""
    cli_args = ['--ros-args', '--params-file', str(CONFIG / config)] if config else None
    node = RelayPidNode(context=context, namespace=namespace, cli_args=cli_args,
                        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    return node, LockstepPlant(context, namespace, plant)


def config_values(config):
    """The ros__parameters of a shipped YAML file, flattened to dotted names."""
    return flat_parameters(CONFIG / config)


def library_record(plant, values, duration, t0):
    """The same settings run by the pure library: rows (t, y1, y2, u1, u2)."""
    rec = run_relay_experiment(make_plant(plant), controller_from_parameters(values), duration, t0)
    return np.column_stack([rec.t, rec.y1, rec.y2, rec.u1, rec.u2])


def assert_same_as_library(record, plant, values, t0):
    h = make_plant(plant).sample_time
    expected = library_record(plant, values, len(record) * h, t0)
    assert record.shape == expected.shape
    np.testing.assert_allclose(record, expected, rtol=0, atol=1e-9)


def run_until(plant, wait, hold_at, timeout=20.0):
    plant.run(hold_at)
    assert wait(plant.held, timeout), \
        f'the lockstep did not reach t = {hold_at} s in {timeout} s (at t = {plant.time} s)'


def trigger(call, client):
    return call(client, Trigger.Request())


def set_parameters(plant, params, timeout=5.0):
    """Set parameters on relay_pid through its set_parameters service; return the results."""
    client = plant.parameters
    assert client.wait_for_services(timeout_sec=timeout)
    event = threading.Event()
    future = client.set_parameters([Parameter(k, value=v) for k, v in params.items()])
    future.add_done_callback(lambda _f: event.set())
    assert event.wait(timeout), 'set_parameters did not answer'
    return future.result().results


# --------------------------------------------------------------------------- closed loop
def test_tracks_setpoints_without_the_relay(ros_context, namespace, spin, wait, call):
    gains = {'loop1.kp': 0.3, 'loop1.ki': 0.03, 'loop2.kp': -0.05, 'loop2.ki': -0.005,
             'setpoint.kind': 'constant', 'loop1.setpoint': 1.0, 'loop2.setpoint': 0.5,
             'settle.mode': 'error', 'settle.time': 10.0, 'loop1.settle_band': 0.01,
             'loop2.settle_band': 0.01}
    node, plant = make_graph(ros_context, namespace, **gains)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 50.0)             # e = (-0.018, 0.054) at 50 s
        early = trigger(call, plant.start_client)
        run_until(plant, wait, 150.0)
        late = trigger(call, plant.start_client)     # |e| <= 0.01 for 10 s: accepted
        cancel = trigger(call, plant.stop_client)
        rec = plant.record()
        assert plant.status()[0] == 'idle' and plant.extra_commands == []
    assert not early.success and "settle.mode 'error'" in early.message
    assert late.success and cancel.success, (late.message, cancel.message)
    last = rec[rec[:, 0] >= 140.0]
    np.testing.assert_allclose(last[:, 1], 1.0, atol=0.01)
    np.testing.assert_allclose(last[:, 2], 0.5, atol=0.01)
    assert len(rec) == 600 and np.all(np.diff(rec[:, 0]) == pytest.approx(0.25))
    assert_same_as_library(rec, 'g1', {**config_values('g1.yaml'), **gains}, None)


def oscillation_run(context, namespace, spin, wait, call, plant_name, config, t_start, t_end,
                    with_record=False, **overrides):
    node, plant = make_graph(context, namespace, plant_name, config, **overrides)
    with spin(context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, t_start)
        response = trigger(call, plant.start_client)
        assert response.success, response.message
        run_until(plant, wait, t_end, timeout=30.0)
        running = plant.status('running')
        rec = plant.record()
    assert running is not None and float(running[1]['t0']) == t_start
    values = {**config_values(config), **overrides}
    assert_same_as_library(rec, plant_name, values, t_start)
    after = rec[rec[:, 0] >= t_start + 8.0]
    metrics = []
    for i, loop in enumerate(('loop1', 'loop2')):
        # center 0: the cycles are counted at the output's crossings of its setpoint
        e = values[f'{loop}.setpoint'] - after[:, 1 + i]
        m = oscillation_metrics(after[:, 0], e, center=0.0)
        assert m.n_cycles >= 5, (loop, m.n_cycles)
        metrics.append(m)
    return (metrics, rec) if with_record else metrics


def test_g1_shipped_settings_sustain_two_distinct_relay_oscillations(
        ros_context, namespace, spin, wait, call):
    m1, m2 = oscillation_run(ros_context, namespace, spin, wait, call, 'g1', 'g1.yaml',
                             250.0, 340.0)
    # loop 1 carries loop 2's slow swing through g12, so its cycles vary a little
    assert 3.8 < m1.period < 4.8 and m1.period_spread < 0.15
    assert 12.0 < m2.period < 13.5 and m2.period_spread < 0.02
    assert m1.amplitude > 0.2 and m2.amplitude > 0.5


def test_g2_shipped_settings_sustain_two_distinct_relay_oscillations(
        ros_context, namespace, spin, wait, call):
    m1, m2 = oscillation_run(ros_context, namespace, spin, wait, call, 'g2', 'g2.yaml',
                             96.0, 136.0)
    assert 4.8 < m1.period < 5.5 and m1.period_spread < 0.02
    # loop 2 carries loop 1's swing through g21, so its cycles vary a little
    assert 2.3 < m2.period < 2.7 and m2.period_spread < 0.06
    assert m1.amplitude > 0.05 and m2.amplitude > 0.08


def test_trms_shipped_settings_sustain_two_distinct_relay_oscillations(
        ros_context, namespace, spin, wait, call):
    # trms.yaml's experiment takes its probe steps at its start and 35 s later, and its relays
    # join 70 s after the start (t0 = 130 s when started at 60 s), for a 50 s window; here,
    # without the probe steps and the relays' delay, 25 s of relay from t = 40 s (the loops have
    # settled by 34.6 s) keep the lockstep run (6500 samples of 0.01 s) short.
    no_probe = {'loop1.experiment_step.size': 0.0, 'loop2.experiment_step.size': 0.0,
                'loop1.relay.delay': 0.0, 'loop2.relay.delay': 0.0}
    (m1, m2), rec = oscillation_run(ros_context, namespace, spin, wait, call, 'trms',
                                    'trms.yaml', 40.0, 65.0, with_record=True, **no_probe)
    print(f'\nTRMS relay periods {m1.period:.3f} s (spread {m1.period_spread:.2f}), '
          f'{m2.period:.3f} s ({m2.period_spread:.2f}); amplitudes {m1.amplitude:.4f}, '
          f'{m2.amplitude:.4f} rad')
    # the pitch beats with the yaw swing through the coupling, so its cycles vary
    assert 1.8 < m1.period < 2.2 and m1.period_spread < 0.3
    assert 2.2 < m2.period < 2.5 and m2.period_spread < 0.1
    assert m2.period / m1.period > 1.1
    assert 0.002 < m1.amplitude < 0.01 and 0.004 < m2.amplitude < 0.012
    # no command at the +-2.5 V limits, before or after t0
    assert np.count_nonzero(np.abs(rec[:, 3:]) >= 2.5 - 1e-9) == 0
    assert rec[0, 1] == pytest.approx(-0.5369, abs=1e-4) and rec[0, 2] == 0.0   # from rest


# --------------------------------------------------------------------------- the experiment
def test_start_is_refused_before_a_state_and_until_the_loops_settle(ros_context, namespace,
                                                                    spin, wait, call):
    node, plant = make_graph(ros_context, namespace)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        first = trigger(call, plant.start_client)
        run_until(plant, wait, 20.0)            # the setpoint step at 10 s is still settling
        early = trigger(call, plant.start_client)
        run_until(plant, wait, 90.0)            # settled at about 77 s
        late = trigger(call, plant.start_client)
        stop = trigger(call, plant.stop_client)
        run_until(plant, wait, 95.0)
    assert not first.success and 'no state' in first.message
    assert not early.success and 'not settled' in early.message and 'settle.check' in early.message
    assert late.success, late.message
    assert stop.success and 'cancelled' in stop.message   # stopped before the next sample came
    assert plant.status('running') is None and plant.status()[0] == 'idle'


def test_fifty_simultaneous_start_calls_all_get_an_answer(ros_context, namespace, spin, wait):
    # The services' default queue of 10 requests dropped 39 of 50, whose callers waited for ever.
    node, plant = make_graph(ros_context, namespace)
    with spin(ros_context, [node, plant]):
        # a client whose response queue holds them all (the default keeps 10)
        client = plant.create_client(Trigger, 'start_experiment', qos_profile=SERVICE_QOS)
        assert wait(plant.connected) and client.wait_for_service(timeout_sec=5.0)
        futures = [client.call_async(Trigger.Request()) for _ in range(50)]
        assert wait(lambda: all(f.done() for f in futures), 20.0), \
            sum(f.done() for f in futures)
    answers = [f.result() for f in futures]
    assert all(not a.success and 'no state' in a.message for a in answers), answers[:3]


def test_t0_is_the_stamp_of_the_first_command_with_the_relay(
        ros_context, namespace, spin, wait, call):
    node, plant = make_graph(ros_context, namespace, **FAST, **{'loop2.relay.delay': 2.0})
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        first = trigger(call, plant.start_client)
        second = trigger(call, plant.start_client)
        run_until(plant, wait, 30.0)
        third = trigger(call, plant.start_client)
        relay_change = set_parameters(plant, {'loop1.relay.height': 0.5})
        stop = trigger(call, plant.stop_client)
        assert wait(lambda: plant.status('done') is not None)
        run_until(plant, wait, 35.0)
        rec = plant.record()
    assert first.success, first.message
    assert not second.success and 'already running' in second.message
    assert not third.success and 'already running' in third.message
    assert not relay_change[0].successful and 'while an experiment is running' in \
        relay_change[0].reason
    assert stop.success and 'switched out' in stop.message
    # The first command that differs from a run without relay is the first with the relay in.
    values = {**config_values('g1.yaml'), **FAST, 'loop2.relay.delay': 2.0}
    without = library_record('g1', values, len(rec) * 0.25, None)
    k = int(np.argmax(np.any(rec[:, 3:] != without[:, 3:], axis=1)))
    running = plant.status('running')[1]
    assert float(running['t0']) == rec[k, 0] == 20.0
    assert running['relay_height'] == '0.3,0.1' and running['relay_sign'] == '1,-1'
    assert float(running['loop1.relay_start']) == 20.0 and running['relay_delay'] == '0.0,2.0'
    assert float(plant.status('done')[1]['loop2.relay_start']) == 22.0
    # loop 2's relay is still out at t0 and u2 reacts to the relay only through the plant
    np.testing.assert_allclose(np.abs(rec[k, 3:] - without[k, 3:]), [0.3, 0.0], atol=1e-12)
    done = plant.status('done')[1]
    assert done['t0'] == running['t0'] and float(done['t_end']) == 29.75
    # relays out after t_end, PIDs still on: the stream goes on, one command per state
    assert rec[-1, 0] == 34.75 and len(rec) == plant.published and plant.extra_commands == []
    assert_same_as_library(rec[rec[:, 0] < 30.0], 'g1', values, 20.0)


def test_leaving_the_safe_band_aborts_the_experiment(ros_context, namespace, spin, wait, call):
    node, plant = make_graph(ros_context, namespace, **FAST, **{'loop1.safe_max': 1.2})
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 90.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 120.0)
        rec = plant.record()
        aborted = plant.status('aborted')
        assert not node.controller.experiment_running
    assert aborted is not None, plant.statuses
    reason = aborted[1]['reason']
    assert reason.startswith('y1 = ') and 'safe band [-1, 1.2] of loop1' in reason
    t_out = float(re.search(r'at t = (\S+) s', reason).group(1))
    k = int(np.flatnonzero(rec[:, 0] == t_out)[0])
    assert rec[k, 1] > 1.2 and np.all(rec[360:k, 1] <= 1.2)   # 360: t = 90 s
    assert float(aborted[1]['t_end']) == t_out - 0.25 and aborted[1]['t0'] == '90.0'
    assert rec[-1, 0] == 119.75 and plant.extra_commands == []   # the PIDs go on


def test_the_watchdog_aborts_and_sends_the_safe_command(ros_context, namespace, spin, wait, call):
    node, plant = make_graph(ros_context, namespace, **FAST, **{
        'safety.watchdog_timeout': 0.3, 'safety.safe_command': [0.25, -0.5]})
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 25.0)            # then no state comes
        assert wait(lambda: plant.status('aborted') is not None, 3.0)
        assert wait(lambda: plant.extra_commands, 1.0)
        refused = trigger(call, plant.start_client)
        run_until(plant, wait, 27.0)            # states come again: control resumes
        after = trigger(call, plant.start_client)
    reason = plant.status('aborted')[1]['reason']
    assert reason.startswith('watchdog: no valid state for') and 'timeout 0.3 s' in reason
    assert plant.extra_commands == [[0.25, -0.5]]
    assert not refused.success and 'watchdog' in refused.message
    assert after.success, after.message


def test_under_sim_time_the_watchdog_trips_when_the_simulator_and_its_clock_stop(
        ros_context, namespace, spin, wait, call):
    # A dead simulator stops /clock as well: the node's (sim) clock stands still, and only a
    # watchdog on the steady clock notices.
    node = RelayPidNode(context=ros_context, namespace=namespace, cli_args=[
        '--ros-args', '--params-file', str(CONFIG / 'g1.yaml')], parameter_overrides=[
        Parameter(k, value=v) for k, v in {**FAST, 'use_sim_time': True,
                                           'safety.watchdog_timeout': 0.3,
                                           'safety.safe_command': [0.25, -0.5]}.items()])
    plant = LockstepPlant(ros_context, namespace, clock=True)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 25.0)            # the simulator stops: no state, no /clock
        stopped = time.monotonic()
        assert wait(lambda: plant.status('aborted') is not None, 3.0), plant.statuses
        tripped = time.monotonic() - stopped
        assert wait(lambda: plant.extra_commands, 1.0)
        sim_now = node.get_clock().now().nanoseconds
        run_until(plant, wait, 27.0)            # it comes back: control resumes
    reason = plant.status('aborted')[1]['reason']
    assert reason.startswith('watchdog: no valid state for') and 'timeout 0.3 s' in reason
    assert 0.3 <= tripped < 2.0, tripped
    assert sim_now == 24_750_000_000          # sim time stood at the last sample
    assert plant.extra_commands == [[0.25, -0.5]]
    # the samples themselves stayed in sim time: the loop ran on from where it stopped
    assert plant.record()[-1, 0] == 26.75


def test_the_maximum_duration_aborts_the_experiment(ros_context, namespace, spin, wait, call):
    node, plant = make_graph(ros_context, namespace, **FAST, **{'safety.max_duration': 5.0})
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 30.0)
        rec = plant.record()
        stop = trigger(call, plant.stop_client)
    message, values = plant.status()
    assert message == 'aborted'
    assert values['reason'].startswith('max_duration 5 s reached at t = 25 s')
    assert float(values['t0']) == 20.0 and float(values['t_end']) == 24.75
    assert not stop.success and 'aborted' in stop.message
    # the relay was in for exactly the samples 20.0 .. 24.75
    cfg = {**config_values('g1.yaml'), **FAST}
    np.testing.assert_allclose(rec[rec[:, 0] < 25.0], library_record('g1', cfg, 25.0, 20.0),
                               rtol=0, atol=1e-9)
    relay_free = library_record('g1', cfg, 25.25, None)
    assert not np.allclose(rec[100, 3:], relay_free[100, 3:])  # t = 25: relay out, PID only


# --------------------------------------------------------------------------- parameters
def test_a_gain_change_through_set_parameters_is_bumpless(ros_context, namespace, spin, wait):
    node, plant = make_graph(ros_context, namespace)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 90.0)            # settled, with the P offset e1 = 0.037
        results = set_parameters(plant, {'loop1.kp': 1.5, 'loop2.kp': -0.15, 'loop2.ki': -0.004})
        run_until(plant, wait, 150.0)
        rec = plant.record()
        gains = [p.gains for p in node.controller.pids]
    assert all(r.successful for r in results), [r.reason for r in results]
    assert (gains[0].kp, gains[1].kp, gains[1].ki) == (1.5, -0.15, -0.004)
    k = int(np.flatnonzero(rec[:, 0] == 90.0)[0])
    e1 = 1.0 - rec[k, 1]
    e2 = 1.0 - rec[k, 2]
    # A change that is not bumpless would step u by (kp_new - kp_old) e: 0.5 e1 and 0.05 e2.
    assert abs(rec[k, 3] - rec[k - 1, 3]) < 1e-5 < 1e-2 < 0.5 * e1
    assert abs(rec[k, 4] - rec[k - 1, 4]) < 1e-3 < 0.05 * e2   # 1e-3: one integral increment
    # the new integral action then removes loop 2's offset
    assert abs(1.0 - rec[-1, 2]) < 0.5 * abs(1.0 - rec[k, 2])


def test_a_trial_whose_lease_is_not_renewed_goes_back_to_the_values_before_it(
        ros_context, namespace, spin, wait, call):
    """A tuner that opens a trial and dies: relay_pid sets every changed value back by itself."""
    node = RelayPidNode(context=ros_context, namespace=namespace)
    probe = Node('probe', context=ros_context, namespace=namespace)
    client = probe.create_client(SetParametersAtomically, 'relay_pid/set_parameters_atomically')

    def atomically(**values):
        request = SetParametersAtomically.Request(parameters=[
            Parameter(k.replace('__', '.'), value=v).to_parameter_msg() for k, v in values.items()])
        return call(client, request).result

    def current(name):
        return node.get_parameter(name).value
    with spin(ros_context, [node, probe]):
        opened = atomically(loop1__kp=2.5, loop2__setpoint=0.5, trial__lease=0.6)
        assert opened.successful, opened.reason
        # a change inside the trial, and a renewal, keep it open past its first lease
        assert atomically(loop1__kp=3.0, loop1__ki=0.01).successful
        time.sleep(0.4)
        assert atomically(trial__lease=0.6).successful
        time.sleep(0.4)
        assert (current('loop1.kp'), current('loop1.ki'), current('loop2.setpoint')) == (3.0, 0.01, 0.5)
        # no renewal: within the lease and the 0.1 s timer everything is back, the gains bumplessly
        assert wait(lambda: current('trial.lease') == 0.0, timeout=1.5)
        back = (current('loop1.kp'), current('loop1.ki'), current('loop2.setpoint'))
        gains = node.controller.pids[0].gains
        late = atomically(trial__lease=0.6)
        # a trial that is closed keeps its values
        assert atomically(loop1__kd=0.01, trial__lease=5.0).successful
        closed = atomically(trial__lease=0.0)
        time.sleep(0.3)
        kept = current('loop1.kd')
    defaults = (PARAMETERS['loop1.kp']['default'], PARAMETERS['loop1.ki']['default'],
                PARAMETERS['loop2.setpoint']['default'])
    assert back == defaults
    assert (gains.kp, gains.ki) == defaults[:2]
    assert not late.successful and 'none is open' in late.reason and 'went back' in late.reason, late.reason
    assert closed.successful and kept == 0.01


@pytest.mark.parametrize('name, value, reason', [
    ('loop1.kp', math.nan, 'out of range'),
    ('loop1.ki', -1e6, 'loop1.ki out of range Min: -1000.0, Max: 1000.0, value: -1000000.0'),
    ('loop2.kd', 5e3, 'out of range'),
    ('loop1.relay.height', 1e6, 'Parameter loop1.relay.height out of range'),
    ('loop1.setpoint', 1e6, 'loop1.setpoint = 1000000.0 is beyond the plausible bound +-30.0'),
    ('loop2.setpoint_before_step', -41.0, 'beyond the plausible bound +-40.0'),
    ('loop1.probe_step.size', 29.5, 'loop1.setpoint + probe_step.size = 30.5 is beyond'),
    ('loop1.max_abs_output', 2.0, 'max_abs_output 2.0 must be at least the farther end of the '
     'safe band, 3.0'),
    ('loop1.relay.height', 0.0, 'Relay.height must be > 0'),
    ('loop2.relay.sign', 0, 'not a valid step'),
    ('setpoint.kind', 'ramp', 'setpoint.kind must be one of constant, step, mixed_sinusoid'),
    ('loop1.safe_min', 5.0, 'safe_min < safe_max'),
    ('settle.mode', 'soon', 'settle.mode must be one of'),
    ('safety.safe_command', [0.0], 'two finite values'),
    ('sample_time', 0.1, 'read-only'),
])
def test_invalid_parameters_are_refused_with_a_reason(
        ros_context, namespace, spin, call, name, value, reason):
    node = RelayPidNode(context=ros_context, namespace=namespace)
    probe = Node('probe', context=ros_context, namespace=namespace)
    client = probe.create_client(SetParameters, 'relay_pid/set_parameters')
    with spin(ros_context, [node, probe]):
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()])
        (result,) = call(client, request).results
        current = node.get_parameter(name).value
    assert not result.successful and reason in result.reason, result.reason
    assert current == PARAMETERS[name]['default']


@pytest.mark.parametrize('overrides, error', [
    ({'loop1.kp': math.inf}, InvalidParameterValueException),
    ({'loop1.relay.height': 0.0}, ValueError),
    ({'loop1.kp': 0.0, 'loop1.kd': 1.0}, ValueError),
    ({'pairing': [0, 0, 0, 1]}, ValueError),
    ({'loop2.u_min': 1.0, 'loop2.u_max': -1.0}, ValueError),
    ({'anti_windup': 'clamp'}, ValueError),
    ({'loop1.ki': -1e6}, InvalidParameterValueException),
    ({'loop2.relay.height': 1e6}, InvalidParameterValueException),
    ({'loop1.setpoint': 1e6}, ValueError),
    # the setpoint 1.0 beyond ten times a band of +-0.05
    ({'loop1.safe_min': -0.05, 'loop1.safe_max': 0.05}, ValueError),
    # with the TRMS's +-2.5 V, a 2.5 V relay reaches a limit at every PID output
    ({'loop1.u_min': -2.5, 'loop1.u_max': 2.5, 'loop1.relay.height': 2.5}, ValueError),
])
def test_bad_settings_fail_at_construction(ros_context, overrides, error):
    with pytest.raises(error):
        RelayPidNode(context=ros_context,
                     parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_every_parameter_has_a_descriptor(ros_context):
    node = RelayPidNode(context=ros_context)
    try:
        for name, descriptor in zip(PARAMETERS, node.describe_parameters(list(PARAMETERS))):
            assert descriptor.description, name
            if isinstance(PARAMETERS[name]['default'], float):
                assert descriptor.floating_point_range, name
    finally:
        node.destroy_node()


def test_shipped_configs_are_the_presets_with_distinct_relays():
    for config, preset in (('g1.yaml', PRESETS['G1']), ('g2.yaml', PRESETS['G2']),
                           ('trms.yaml', PRESETS['TRMS']), ('or3.yaml', PRESETS['OR3'])):
        v = config_values(config)
        loops = len(preset['gains'])
        # a file of other than two loops says how many (loops is read first, 2 when absent)
        expected = set(PARAMETERS) if loops == 2 else set(parameter_table(loops)) | {'loops'}
        assert set(v) == expected, set(v) ^ expected
        assert v.get('loops', 2) == loops
        assert v['sample_time'] == preset['sample_time']
        assert v['anti_windup'] == preset['anti_windup']
        assert v['pairing'] == [x for pair in preset['pairing'] for x in pair]
        assert len(v['safety.safe_command']) == loops
        for i in range(loops):
            loop = f'loop{i + 1}'
            gains = {'n': 10.0, **preset['gains'][i]}      # PidGains' default N = 10
            assert {k: v[f'{loop}.{k}'] for k in gains} == gains
            lo, hi = preset['u_limits'][i]
            assert v[f'{loop}.u_min'] == (-math.inf if lo is None else lo)
            assert v[f'{loop}.u_max'] == (math.inf if hi is None else hi)
            assert v[f'{loop}.u_bias'] == preset['bias'][i]
            for key in ('sign', 'height', 'hysteresis', 'bias', 'delay'):
                assert v[f'{loop}.relay.{key}'] == preset['relay'][key][i], (config, loop, key)
            assert v[f'{loop}.setpoint'] == preset['setpoint']['after'][i]
            assert v[f'{loop}.setpoint_before_step'] == preset['setpoint']['before'][i]
            assert v[f'{loop}.step_delay'] == preset['setpoint']['step_delay'][i]
            assert v[f'{loop}.probe_step.time'] == preset['setpoint']['probe_time'][i]
            assert v[f'{loop}.probe_step.size'] == preset['setpoint']['probe_size'][i]
            assert (v[f'{loop}.experiment_step.time'], v[f'{loop}.experiment_step.size']) == \
                preset['experiment_steps'][i]
            # the safe band holds the whole setpoint step
            assert v[f'{loop}.safe_min'] < min(preset['setpoint']['before'][i],
                                               preset['setpoint']['after'][i])
            assert v[f'{loop}.safe_max'] > max(preset['setpoint']['before'][i],
                                               preset['setpoint']['after'][i])
        assert v['setpoint.kind'] == preset['setpoint']['kind']
        assert v['setpoint.step_time'] == preset['setpoint']['step_time']
        heights = [v[f'loop{i + 1}.relay.height'] for i in range(loops)]
        assert len(set(heights)) == loops, heights


# --------------------------------------------------------------------------- bad input
def test_bad_state_messages_are_dropped_and_the_node_keeps_running(
        ros_context, namespace, spin, wait):
    node, plant = make_graph(ros_context, namespace)
    bad = [state_message(5.0, [0.1, 0.2, 0.3]), state_message(5.0, [0.1]), state_message(5.0, []),
           state_message(5.0, [math.nan, 0.0]), state_message(5.0, [0.0, math.inf]),
           state_message(5.0, [-math.inf, 0.0])]
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        for hold in (2.0, 4.0, 6.0):
            run_until(plant, wait, hold)
            with plant.lock:
                repeat = state_message(plant.samples[-1][0], plant.samples[-1][1:3])
                plant.inject = bad + [repeat]
        run_until(plant, wait, 10.0)
        rec = plant.record()
    assert len(rec) == plant.published == 40 and plant.extra_commands == []
    assert_same_as_library(rec, 'g1', config_values('g1.yaml'), None)


def test_a_huge_state_on_the_trms_is_dropped_and_the_control_goes_on(
        ros_context, namespace, spin, wait):
    # One position of 1e308 used to overflow the derivative and leave a NaN in the integrator:
    # every later state was refused and no command went out.  Each corrupted copy carries the
    # stamp of the good state that follows it, so only dropping it keeps the good one.
    node, plant = make_graph(ros_context, namespace, plant='trms', config='trms.yaml')
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        for hold in (0.3, 0.6):
            run_until(plant, wait, hold)
            with plant.lock:
                t = plant.plant.time
                plant.inject = [state_message(t, [1e308, 0.0]), state_message(t, [0.0, -1e308]),
                                state_message(t, [-8.0, 0.0])]   # beyond 7 rad: no pitch
        run_until(plant, wait, 1.0)
        rec = plant.record()
        pids = node.controller.pids
        states = [(p.integral, p.derivative, p.unsaturated) for p in pids]
    assert len(rec) == plant.published == 100 and plant.extra_commands == []
    assert np.all(np.isfinite(rec)) and np.all(np.isfinite(states))
    assert np.all(np.abs(rec[:, 3:]) <= 2.5)
    assert_same_as_library(rec, 'trms', config_values('trms.yaml'), None)


def test_an_implausible_state_during_an_experiment_aborts_it_and_is_dropped(
        ros_context, namespace, spin, wait, call):
    # On G1 (no input limits) the same state used to make relay_pid publish -1e308.
    node, plant = make_graph(ros_context, namespace, **FAST)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 25.0)
        with plant.lock:
            plant.inject = [state_message(25.0, [1e308, 1.0])]
        run_until(plant, wait, 30.0)
        rec = plant.record()
        aborted = plant.status('aborted')
        running = node.controller.experiment_running
    assert aborted is not None and not running, plant.statuses
    reason = aborted[1]['reason']
    assert reason == ('y1 = 1e+308 is beyond the plausible bound +-30.0 of loop 1 '
                      '(max_abs_output) at t = 25 s: state dropped'), reason
    assert float(aborted[1]['t_end']) == 24.75 and aborted[1]['t0'] == '20.0'
    # one command per good state, every one of them sane; the PIDs go on from t = 25 s
    assert len(rec) == plant.published and rec[-1, 0] == 29.75 and plant.extra_commands == []
    assert np.all(np.isfinite(rec)) and np.all(np.abs(rec[:, 3:]) < 5.0)
    cfg = {**config_values('g1.yaml'), **FAST}
    np.testing.assert_allclose(rec[rec[:, 0] < 25.0], library_record('g1', cfg, 25.0, 20.0),
                               rtol=0, atol=1e-9)


def test_a_stray_stamp_during_an_experiment_costs_only_that_message(ros_context, namespace, spin, wait, call):
    # Stamps far ahead, back, and at the limit of the stamp, each followed by the stream's own
    # next state: held, then dropped as strays, unanswered; the experiment runs on exactly as
    # without them (before, the first one reset the controller and aborted the experiment).
    node, plant = make_graph(ros_context, namespace, **FAST)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        for hold, stray in ((22.0, 1e9), (24.0, 3.0), (26.0, 2.0 ** 31 - 1)):
            run_until(plant, wait, hold)
            with plant.lock:
                plant.inject = [state_message(stray, [0.0, 0.0])]
        run_until(plant, wait, 30.0)
        rec = plant.record()
        running = node.controller.experiment_running
    assert running and plant.status('aborted') is None, plant.statuses
    assert len(rec) == plant.published == 120 and plant.extra_commands == []
    cfg = {**config_values('g1.yaml'), **FAST}
    np.testing.assert_allclose(rec, library_record('g1', cfg, 30.0, 20.0), rtol=0, atol=1e-9)


def test_a_restarted_source_resets_the_controller_and_ends_the_experiment_with_the_reason(
        ros_context, namespace, spin, wait, call):
    # The plant starts again from t = 0 (a restarted simulator): its first state is held and
    # not answered; the plant publishes it again (as trms_sim's lockstep does when no command
    # comes), which makes it the new stream: the controller starts afresh there.
    node, plant = make_graph(ros_context, namespace, **FAST)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, 20.0)
        assert trigger(call, plant.start_client).success
        run_until(plant, wait, 25.0)
        with plant.lock:
            plant.plant.reset()
            plant.samples.clear()
        run_until(plant, wait, 5.0)
        rec = plant.record()
        aborted = plant.status('aborted')
    assert aborted is not None, plant.statuses
    assert aborted[1]['reason'] == 'the state stamps began again (t = 0.0 s after 24.75 s)', aborted
    # after the restart: the same as a fresh controller from t = 0
    assert len(rec) == 20 and plant.extra_commands == []
    np.testing.assert_allclose(rec, library_record('g1', {**config_values('g1.yaml'), **FAST}, 5.0, None),
                               rtol=0, atol=1e-9)


def test_a_gap_in_the_stamps_does_not_reset_the_loops_nor_end_the_experiment(ros_context, namespace, spin, wait, call):
    # 40 s without states (a source that paused), then the stream goes on: the first state after
    # the gap is held, the next confirms the stream; the experiment runs on.
    node = RelayPidNode(context=ros_context, namespace=namespace,
                        cli_args=['--ros-args', '--params-file', str(CONFIG / 'g1.yaml')],
                        parameter_overrides=[Parameter(k, value=v) for k, v in FAST.items()])
    source = Node('source', context=ros_context, namespace=namespace)
    state_pub = source.create_publisher(JointState, 'state', RELIABLE)
    commands = []
    source.create_subscription(Float64MultiArray, 'command', lambda m: commands.append(list(m.data)), RELIABLE)
    starter = source.create_client(Trigger, 'start_experiment')
    stamps = [0.25 * k for k in range(100)] + [65.0 + 0.25 * k for k in range(20)]
    with spin(ros_context, [node, source]):
        assert wait(lambda: state_pub.get_subscription_count() >= 1 and len(commands) == 0)
        for i, t in enumerate(stamps):
            if t == 20.0:
                assert trigger(call, starter).success
            state_pub.publish(state_message(t, [0.0, 0.0]))
            assert wait(lambda: len(commands) >= i + (0 if t >= 65.0 else 1), 5.0), (t, len(commands))
            time.sleep(0.002)
        assert wait(lambda: len(commands) == len(stamps) - 1, 5.0), len(commands)
        running = node.controller.experiment_running
        status = node.status
    assert running and status == 'running', status      # the held 65.0 s is the only one unanswered


def test_main_runs_until_sigint_and_reports_bad_settings(ros_context):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_context.get_domain_id())}
    code = 'import sys; from relay_pid.relay_pid_node import main; sys.exit(main())'
    bad = subprocess.run([sys.executable, '-c', code, '--ros-args', '-p',
                          'loop1.relay.height:=0.0'], env=env, capture_output=True, text=True,
                         timeout=20)
    proc = subprocess.Popen([sys.executable, '-c', code, '--ros-args', '--params-file',
                             str(CONFIG / 'g2.yaml')], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        probe = Node('probe', context=ros_context)
        client = probe.create_client(Trigger, '/start_experiment')
        up = client.wait_for_service(timeout_sec=10.0)
        probe.destroy_node()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert up, 'the node did not come up'
    assert bad.returncode == 1
    assert 'relay_pid: error: loop1: Relay.height must be > 0' in bad.stderr
    assert proc.returncode == 0, out


def test_states_are_read_by_their_names_when_the_plant_s_names_are_configured(ros_context):
    node = RelayPidNode(context=ros_context, parameter_overrides=[Parameter('state_names', value='pitch,yaw')])
    try:
        def state(names, position):
            msg = state_message(1.0, position)
            msg.name = names
            return msg
        assert node._checked_state(state(['pitch', 'yaw'], [0.1, 0.2])) == [0.1, 0.2]
        assert node._checked_state(state(['yaw', 'pitch'], [0.2, 0.1])) == [0.1, 0.2]   # swapped
        assert node._checked_state(state(['y1', 'y2'], [0.1, 0.2])) is None              # another plant
        assert node._checked_state(state([], [0.1, 0.2])) == [0.1, 0.2]                  # unnamed
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="state_names must be '' or two different names"):
        RelayPidNode(context=ros_context, parameter_overrides=[Parameter('state_names', value='pitch')])
