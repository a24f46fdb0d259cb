"""
Launch-free tests of the relay_pid node with n loops (``loops`` = 1, 3) against a 3 x 3 plant.

The plant is the FOPDT plant of ``relay_pid_fake_plant`` (3 x 3, diagonally dominant, random
couplings with a fixed seed), run in lockstep by a node written here: it publishes the state of
sample k, waits for the command of that sample, steps, and publishes sample k + 1.  Both sides
are deterministic, so a run through the graph must give the record of the pure library
(:func:`relay_pid.relay_pid_node.controller_from_parameters` stepped on the same plant) sample by
sample.
"""

import math
import re
import time

from lockstep_plant import LockstepPlant
from lockstep_plant import state_message
import numpy as np
import pytest
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid.relay_pid_node import controller_from_parameters
from relay_pid.relay_pid_node import default_parameters
from relay_pid.relay_pid_node import max_abs_outputs
from relay_pid.relay_pid_node import parameter_table
from relay_pid.relay_pid_node import PARAMETERS
from relay_pid.relay_pid_node import PLAUSIBLE_UNBOUNDED
from relay_pid.relay_pid_node import RelayPidNode
from relay_pid_fake_plant import FopdtPlant
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: rcl's rosout profile is reliable and transient local: a reader must be too
ROSOUT = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
H = 0.1
T0 = 10.0
#: Three PI loops at (1, -0.5, 0.5) with unequal relays, loop 3's 0.5 s after the others.
THREE_LOOPS = {'loops': 3, 'sample_time': H, 'setpoint.kind': 'constant', 'settle.check': False,
               'loop1.setpoint': 1.0, 'loop2.setpoint': -0.5, 'loop3.setpoint': 0.5,
               **{f'loop{i}.{k}': v for i in (1, 2, 3) for k, v in (('kp', 1.5), ('ki', 1.0))},
               'loop2.relay.sign': 1, 'loop1.relay.height': 0.05, 'loop2.relay.height': 0.1,
               'loop3.relay.height': 0.15, 'loop3.relay.delay': 0.5}


def square_plant():
    """3 x 3 FOPDT plant: unit diagonal gains, couplings within +-0.2, tau in [1, 2] s, 0.3 s delay."""
    rng = np.random.default_rng(7)
    gain = np.eye(3) + rng.uniform(-0.2, 0.2, (3, 3)) * (1.0 - np.eye(3))
    return FopdtPlant(gain, rng.uniform(1.0, 2.0, (3, 3)), np.full((3, 3), 0.3), H)


def state_of(t, y):
    """A state of len(y) outputs, named y1..yn."""
    return state_message(t, y, [f'y{i + 1}' for i in range(len(y))])


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name)


def make_graph(context, namespace, **values):
    node = RelayPidNode(context=context, namespace=namespace,
                        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    return node, LockstepPlant(context, namespace, square_plant())


def run_until(plant, wait, hold_at, timeout=20.0):
    plant.run(hold_at)
    assert wait(plant.held, timeout), f'the lockstep did not reach t = {hold_at} s in {timeout} s'


def library_record(values, samples, t0):
    """The same settings stepped by the pure library on the same plant: rows (t, y.., u..)."""
    controller = controller_from_parameters(values)
    plant = square_plant()
    plant.reset()
    if t0 is not None:
        controller.start_experiment(t0)
    rows = []
    for _ in range(samples):
        t, y = plant.time, plant.output()
        u, _ = controller.update(t, y)
        plant.step(u)
        rows.append((t, *y, *u))
    return np.array(rows)


# --------------------------------------------------------------------------- the experiment
def test_three_loops_run_the_experiment_with_three_relays_and_commands_of_three(
        ros_context, namespace, spin, wait, call):
    node, plant = make_graph(ros_context, namespace, **THREE_LOOPS)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, T0)
        started = call(plant.start_client, Trigger.Request())
        run_until(plant, wait, 25.0)
        relays_in = node.controller.relay_states
        stopped = call(plant.stop_client, Trigger.Request())
        assert wait(lambda: plant.status('done') is not None)
        rec = plant.record()
    assert started.success and stopped.success, (started.message, stopped.message)
    assert relays_in == (True, True, True)
    # one command of three values per state, nothing else
    assert len(rec) == plant.published == 250 and plant.extra_commands == []
    assert set(plant.command_lengths) == {3}
    running, done = plant.status('running')[1], plant.status('done')[1]
    assert float(running['t0']) == T0
    assert running['relay_height'] == '0.05,0.1,0.15' and running['relay_sign'] == '1,1,1'
    assert running['relay_delay'] == '0.0,0.0,0.5' and running['pairing'] == '0:0,1:1,2:2'
    assert [running[f'loop{i}.relay_height'] for i in (1, 2, 3)] == ['0.05', '0.1', '0.15']
    assert float(running['loop1.relay_start']) == float(running['loop2.relay_start']) == T0
    assert math.isnan(float(running['loop3.relay_start']))       # its delay is still running
    assert float(done['loop3.relay_start']) == T0 + 0.5 and float(done['t_end']) == 24.9
    # sample by sample the library's run; at t0 the relays of loops 1 and 2 are in, loop 3's not
    np.testing.assert_allclose(rec, library_record(THREE_LOOPS, len(rec), T0), rtol=0, atol=1e-9)
    without = library_record(THREE_LOOPS, len(rec), None)
    k = int(np.flatnonzero(rec[:, 0] == T0)[0])
    assert np.all(rec[:k] == without[:k])
    np.testing.assert_allclose(np.abs(rec[k, 4:] - without[k, 4:]), [0.05, 0.1, 0.0], atol=1e-12)
    # each relay keeps its loop oscillating around its setpoint
    errors = np.array([1.0, -0.5, 0.5]) - rec[rec[:, 0] >= 12.0, 1:4]
    assert all(np.count_nonzero(np.diff(np.sign(errors[:, i])) != 0) >= 10 for i in range(3))


def test_leaving_loop_3_s_safe_band_aborts_the_experiment_naming_loop_3(
        ros_context, namespace, spin, wait, call):
    # the loops hold y3 within 0.002 of 0.5 before t0; loop 3's relay swings it by about 0.04
    values = {**THREE_LOOPS, 'loop3.safe_max': 0.52}
    node, plant = make_graph(ros_context, namespace, **values)
    with spin(ros_context, [node, plant]):
        assert wait(plant.connected)
        run_until(plant, wait, T0)
        assert call(plant.start_client, Trigger.Request()).success
        run_until(plant, wait, 20.0)
        aborted = plant.status('aborted')
        running = node.controller.experiment_running
        rec = plant.record()
    assert aborted is not None and not running, plant.statuses
    reason = aborted[1]['reason']
    assert reason.startswith('y3 = ') and 'left the safe band [-inf, 0.52] of loop3' in reason, reason
    t_out = float(re.search(r'at t = (\S+) s', reason).group(1))
    k = int(np.argmin(np.abs(rec[:, 0] - t_out)))
    assert rec[k, 0] == pytest.approx(t_out, abs=1e-9)
    assert rec[k, 3] > 0.52 and np.all(rec[100:k, 3] <= 0.52)             # 100: t = 10 s
    assert np.all(rec[100:k, 1:3] > [-1.0, -2.0]) and np.all(rec[100:k, 1:3] < [3.0, 4.0])
    assert float(aborted[1]['t_end']) == pytest.approx(t_out - H) and float(aborted[1]['t0']) == T0
    # the PI loops go on: one command per state
    assert len(rec) == plant.published == 200 and set(plant.command_lengths) == {3}


def test_a_state_of_two_positions_is_dropped_with_a_warning_when_loops_is_3(
        ros_context, namespace, spin, wait):
    # no watchdog: its safe command would be a second command
    node = RelayPidNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter('loops', value=3), Parameter('safety.watchdog_timeout', value=0.0)])
    source = Node('source', context=ros_context, namespace=namespace)
    state_pub = source.create_publisher(JointState, 'state', RELIABLE)
    commands, warnings = [], []

    def on_log(msg):
        if msg.level == Log.WARN and msg.name.endswith('relay_pid'):
            warnings.append(msg.msg)
    source.create_subscription(Float64MultiArray, 'command', lambda m: commands.append(list(m.data)),
                               RELIABLE)
    source.create_subscription(Log, '/rosout', on_log, ROSOUT)
    with spin(ros_context, [node, source]):
        assert wait(lambda: state_pub.get_subscription_count() >= 1
                    and source.count_publishers('/rosout') >= 2)
        time.sleep(0.2)
        state_pub.publish(state_of(0.0, [0.1, 0.2]))
        assert wait(lambda: any('positions' in w for w in warnings), 5.0), warnings
        state_pub.publish(state_of(0.0, [0.1, 0.2, 0.3]))    # the node keeps running
        assert wait(lambda: len(commands) == 1, 5.0), commands
        time.sleep(0.2)
    assert 'dropped a state with 2 positions (expected 3: [y1, y2, y3])' in warnings
    # kp e with G1's P gains on loops 1 and 2 (1, -0.1), loop 3's kp 1, and the setpoints 0
    # before the step at 10 s: e = -y
    assert commands == [pytest.approx([-0.1, 0.02, -0.3])]


# --------------------------------------------------------------------------- parameters
def test_loops_declares_the_groups_of_n_loops_and_the_identity_pairing(ros_context):
    node = RelayPidNode(context=ros_context, parameter_overrides=[Parameter('loops', value=3)])
    try:
        table = parameter_table(3)
        names = ['loops', *table]
        descriptors = node.describe_parameters(names)
        values = {name: node.get_parameter(name).value for name in table}
        values = {k: list(v) if k in ('pairing', 'safety.safe_command') else v for k, v in values.items()}
        has_loop4 = node.has_parameter('loop4.kp')
        refused = node.set_parameters([Parameter('loops', value=2)])[0]
        status = node.status_values()
    finally:
        node.destroy_node()
    assert descriptors[0].read_only and descriptors[0].integer_range[0].from_value == 1 \
        and descriptors[0].integer_range[0].to_value == 9
    for name, descriptor in zip(names[1:], descriptors[1:]):
        assert descriptor.description, name
        if isinstance(table[name]['default'], float):
            assert descriptor.floating_point_range, name
    assert not has_loop4 and not refused.successful
    assert values['pairing'] == [0, 0, 1, 1, 2, 2] and values['safety.safe_command'] == [0.0] * 3
    # loops 1 and 2 keep their shipped defaults, loop 3 has the neutral ones
    assert all(values[k] == PARAMETERS[k]['default'] for k in PARAMETERS
               if k.startswith(('loop1.', 'loop2.')))
    assert (values['loop3.kp'], values['loop3.relay.height'], values['loop3.relay.sign']) == (1.0, 0.1, 1)
    assert (values['loop3.safe_min'], values['loop3.safe_max']) == (-math.inf, math.inf)
    assert {kv.key for kv in status} >= {'loop3.relay_height', 'loop3.relay_start'}
    assert max_abs_outputs(default_parameters(3)) == (30.0, 40.0, PLAUSIBLE_UNBOUNDED)


def test_one_loop_is_a_node_of_its_own(ros_context):
    node = RelayPidNode(context=ros_context, parameter_overrides=[Parameter('loops', value=1)])
    try:
        assert node.controller.loops == 1 and not node.has_parameter('loop2.kp')
        assert list(node.get_parameter('pairing').value) == [0, 0]
        assert node._checked_state(state_of(1.0, [0.5])) == [0.5]
        assert node._checked_state(state_of(1.0, [0.5, 0.5])) is None
    finally:
        node.destroy_node()
    # the default is the two loops of PARAMETERS, whose names are all that is declared
    node = RelayPidNode(context=ros_context)
    try:
        assert node.controller.loops == 2 and not node.has_parameter('loop3.kp')
        own = set(node.list_parameters([], 0).names) - {'use_sim_time', 'start_type_description_service'}
        assert own == {'loops', 'relay_phases', *PARAMETERS}
    finally:
        node.destroy_node()


@pytest.mark.parametrize('overrides, error, match', [
    ({'loops': 0}, InvalidParameterValueException, 'loops'),
    ({'loops': 10}, InvalidParameterValueException, 'loops'),
    ({'loops': 3, 'pairing': [0, 0, 1, 1, 3, 2]}, ValueError,
     r'pairing\[4\] = 3 \(the output of loop 3\) must be one of the outputs 0 .. 2'),
    ({'loops': 3, 'pairing': [0, 0, 1, 1, 1, 2]}, ValueError,
     r'pairing must use each output and each input \(0, 1 and 2\) exactly once'),
    ({'loops': 3, 'pairing': [0, 0, 1, 1]}, ValueError,
     r'pairing must be \[out1, in1, out2, in2, out3, in3\] \(2 values per loop, loops = 3\)'),
    ({'loops': 3, 'safety.safe_command': [0.0, 0.0]}, ValueError,
     r'safety.safe_command must be three finite values \[u1, u2, u3\]'),
    ({'loops': 3, 'setpoint.kind': 'mixed_sinusoid'}, ValueError, "two-output profile"),
    ({'loops': 3, 'state_names': 'a,b'}, ValueError, "three different names 'a,b,c'"),
    ({'loops': 3, 'loop3.relay.height': 0.0}, ValueError, 'loop3: Relay.height must be > 0'),
])
def test_bad_n_loop_settings_fail_at_construction_naming_the_value(ros_context, overrides, error, match):
    with pytest.raises(error, match=match):
        RelayPidNode(context=ros_context,
                     parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_a_trial_of_loop_3_s_gains_goes_back_when_its_lease_runs_out(ros_context, namespace, spin, call):
    node = RelayPidNode(context=ros_context, namespace=namespace,
                        parameter_overrides=[Parameter('loops', value=3)])
    probe = Node('probe', context=ros_context, namespace=namespace)
    client = probe.create_client(SetParametersAtomically, 'relay_pid/set_parameters_atomically')
    with spin(ros_context, [node, probe]):
        request = SetParametersAtomically.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg()
            for k, v in (('loop3.kp', 2.5), ('loop3.setpoint', 0.5), ('trial.lease', 0.3))])
        opened = call(client, request).result
        during = node.controller.pids[2].gains.kp
        deadline = time.monotonic() + 3.0
        while node.get_parameter('trial.lease').value != 0.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        back = (node.get_parameter('loop3.kp').value, node.get_parameter('loop3.setpoint').value)
        gains = node.controller.pids[2].gains.kp
    assert opened.successful, opened.reason
    assert during == 2.5 and back == (1.0, 1.0) and gains == 1.0
