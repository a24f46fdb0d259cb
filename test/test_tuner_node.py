"""
Launch-free tests of the tuner node: a model in, relay_pid's gains out through set_parameters.

relay_pid runs with the shipped G1 settings (no plant is needed: gains change through its
parameter service whether or not it controls anything); a probe publishes the identifier's
``model`` message for the exact G1 elements.
"""

import json
import pathlib
import re
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from fracid_ros.core import tuning
from fracid_ros.tuner_node import TunerNode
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
from trms_sim.linear import plant_spec

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'src' / 'relay_pid' / 'config'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name) + '_' + uuid.uuid4().hex[:6]


def g1_event(node_name, plant='g1'):
    params = []
    for i, row in enumerate(plant_spec(plant).elements):
        for j, e in enumerate(row):
            g = f'g{i + 1}{j + 1}'
            for key in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders'):
                params.append(Parameter(f'{g}.{key}', Parameter.Type.DOUBLE_ARRAY, [float(v) for v in getattr(e, key)]))
            params.append(Parameter(f'{g}.delay', Parameter.Type.DOUBLE, float(e.delay)))
    return ParameterEvent(node=node_name, new_parameters=[p.to_parameter_msg() for p in params])


class Probe(Node):
    def __init__(self, context, namespace):
        super().__init__('probe', context=context, namespace=namespace)
        self.results = []
        self.states = []
        self.model_pub = self.create_publisher(ParameterEvent, 'model', LATCHED)
        self.create_subscription(String, 'tuning_result', lambda m: self.results.append(json.loads(m.data)), LATCHED)
        self.create_subscription(DiagnosticArray, 'tuning_status',
                                 lambda m: self.states.append(m.status[0].message), LATCHED)
        self.tune = self.create_client(Trigger, 'tune')


def graph(context, namespace, **tuner_params):
    relay_pid = RelayPidNode(context=context, namespace=namespace,
                             cli_args=['--ros-args', '--params-file', str(CONFIG / 'g1.yaml')])
    # the probe plays the identifier
    params = {'maxiter': 15, 'model_source': 'probe', **tuner_params}
    tuner = TunerNode(context=context, namespace=namespace,
                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    return relay_pid, tuner, Probe(context, namespace)


def test_a_model_retunes_relay_pid_through_set_parameters(ros_context, namespace, spin, wait):
    relay_pid, tuner, probe = graph(ros_context, namespace, apply=True)
    with spin(ros_context, [relay_pid, tuner, probe]):
        probe.model_pub.publish(g1_event(namespace + '/identifier'))
        assert wait(lambda: probe.results or 'failed' in probe.states, timeout=90.0), 'no tuning_result'
        assert probe.results, f'no tuning_result; status {probe.states}'
        result = probe.results[-1]
        assert result['ok'] and result['applied'], result['applied_reason']
        assert wait(lambda: probe.states and probe.states[-1] == 'applied')
        for i, loop in enumerate(('loop1', 'loop2')):
            for key in ('kp', 'ki', 'kd'):
                assert relay_pid.get_parameter(f'{loop}.{key}').value == pytest.approx(result['new']['pids'][i][key])
        assert max(result['new']['robustness']['ms']) <= 1.6
        assert result['new']['iae_total'] < result['reference']['iae_total'] < result['old']['iae_total']
        assert result['old']['pids'][0]['kp'] == 1.0 and result['old']['pids'][1]['kp'] == -0.1


def test_a_design_that_misses_a_limit_keeps_the_old_gains_and_says_why(ros_context, namespace, spin, wait, call):
    relay_pid, tuner, probe = graph(ros_context, namespace, ms_max=1.01, maxiter=3, auto=False)
    with spin(ros_context, [relay_pid, tuner, probe]):
        refused = call(probe.tune, Trigger.Request())
        assert not refused.success and 'no model' in refused.message
        probe.model_pub.publish(g1_event(namespace + '/identifier'))
        assert wait(lambda: tuner._models is not None, timeout=10.0)
        assert call(probe.tune, Trigger.Request()).success
        assert wait(lambda: probe.results or 'failed' in probe.states, timeout=90.0), 'no tuning_result'
        assert probe.results, f'no tuning_result; status {probe.states}'
        result = probe.results[-1]
        assert not result['ok'] and not result['applied']
        assert 'Ms' in result['applied_reason'] and '> 1.01' in result['applied_reason']
        assert wait(lambda: probe.states and probe.states[-1] == 'kept')
        assert relay_pid.get_parameter('loop1.kp').value == 1.0
        assert relay_pid.get_parameter('loop2.kp').value == -0.1


def test_a_model_from_a_node_that_is_not_the_identifier_is_not_designed_on(ros_context, namespace, spin,
                                                                          wait):
    # The probe publishes models, but the tuner takes them from `identifier` only.
    relay_pid, tuner, probe = graph(ros_context, namespace, model_source='identifier', apply=True)
    with spin(ros_context, [relay_pid, tuner, probe]):
        assert wait(lambda: tuner.count_publishers(tuner._model_sub.topic_name) >= 1)
        probe.model_pub.publish(g1_event(namespace + '/identifier'))      # self-reported name
        time.sleep(1.0)
        assert not probe.results and set(probe.states) <= {'idle'}, probe.states
        assert tuner.get_parameter('model_source').value == 'identifier'


def test_a_model_of_three_loops_is_not_designed_on_two_loops_of_relay_pid(ros_context, namespace, spin, wait):
    # G1's relay_pid runs two loops: the column's model (g11 .. g33) is taken, and its design
    # (auto) fails at once with both numbers in the reason; no gains, no tuning_result.
    relay_pid, tuner, probe = graph(ros_context, namespace, apply=True)
    with spin(ros_context, [relay_pid, tuner, probe]):
        probe.model_pub.publish(g1_event(namespace + '/identifier', plant='or3'))
        assert wait(lambda: probe.states and probe.states[-1] == 'failed', timeout=20.0), probe.states
        assert not probe.results and set(probe.states) <= {'idle', 'designing', 'failed'}, probe.states
        assert len(tuner._models) == 9
        assert relay_pid.get_parameter('loop1.kp').value == 1.0
        assert relay_pid.get_parameter('loop2.kp').value == -0.1
        # a TITO model after it is taken as ever
        probe.model_pub.publish(g1_event(namespace + '/identifier'))
        assert wait(lambda: tuner._models is not None and len(tuner._models) == 4, timeout=10.0)
        assert sorted(tuner._models) == ['g11', 'g12', 'g21', 'g22']


def test_loops_from_relay_pid_parameters():
    values = {'sample_time': 0.25, 'pairing': [1, 1, 0, 0], 'anti_windup': 'conditional'}
    for i in (1, 2):
        values.update({f'loop{i}.{k}': v for k, v in zip(
            ('kp', 'ki', 'kd', 'b', 'c', 'n', 'u_min', 'u_max', 'setpoint', 'setpoint_before_step'),
            (0.5 * i, 0.1, 0.0, 1.0, 0.0, 10.0, -2.0, 2.0, 1.5, 0.5 * i))})
    from fracid_ros.tuner_node import loops_from_parameters
    loops, steps = loops_from_parameters(values, (0.3, -0.2))
    assert loops.pairing == ((1, 1), (0, 0)) and loops.anti_windup == 'conditional'
    assert loops.pids[1] == tuning.PidSettings(1.0, 0.1, 0.0)
    assert steps == (1.0, 0.5)
    assert loops.deviation_limits.tolist() == [[-2.3, 1.7], [-1.8, 2.2]]


def test_an_autotune_after_a_design_on_an_arriving_model_runs_at_the_defaults(ros_context, namespace, spin, wait, call):
    # The defaults (auto: true) design on the arriving model first, and keep the running gains
    # (apply: false; a design on an arriving model is unverified); the autotune that follows
    # must then run its sequence (here it cannot start an experiment: no plant) and say so,
    # not fail because the design had replaced one of the node's methods by a string.
    relay_pid, tuner, probe = graph(ros_context, namespace, **{'autotune.start_timeout': 2.0,
                                                              'autotune.retry_period': 0.2})
    autotune = probe.create_client(Trigger, 'autotune')
    reasons = []
    probe.create_subscription(DiagnosticArray, 'tuning_status',
                              lambda m: reasons.append(m.status[0].values[0].value), LATCHED)
    with spin(ros_context, [relay_pid, tuner, probe]):
        probe.model_pub.publish(g1_event(namespace + '/identifier'))
        assert wait(lambda: probe.states and probe.states[-1] in ('applied', 'kept', 'failed'), timeout=90.0), \
            probe.states
        assert probe.states[-1] == 'kept', probe.states
        assert 'the apply parameter is false' in reasons[-1], reasons
        answer = call(autotune, Trigger.Request())
        assert answer.success, answer.message
        assert wait(lambda: probe.states[-1] in ('failed', 'restored', 'kept'), timeout=60.0), probe.states
        reason = reasons[-1]
        assert 'not callable' not in reason and 'start_experiment' in reason, reasons


def test_the_shipped_parameter_file_holds_the_defaults_and_loads(ros_context):
    # A user starts from the file: it must load, and say what the node does without it.
    path = pathlib.Path(__file__).resolve().parents[1] / 'src' / 'fracid_ros' / 'config' / 'tuner.yaml'
    plain = TunerNode(context=ros_context, namespace='/plain')
    configured = TunerNode(context=ros_context, namespace='/configured',
                           cli_args=['--ros-args', '--params-file', str(path)])
    try:
        names = [n for n in plain._parameters if n != 'use_sim_time']
        assert all(plain.describe_parameter(n).description for n in names)
        assert {n: configured.get_parameter(n).value for n in names} == \
            {n: plain.get_parameter(n).value for n in names}
    finally:
        plain.destroy_node()
        configured.destroy_node()
