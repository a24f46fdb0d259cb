"""
Launch-free tests of the tuner's robust design: the bands come in the model message it already receives.

relay_pid runs with the shipped G1 settings; a probe plays the identifier and publishes the exact G1
elements, with or without each element's ``band_frequencies`` and ``band_radius``.
"""

import json
import re
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from fracid_ros.core.models import FractionalModel
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from test_tuner_node import g1_event
from test_tuner_node import graph
from test_tuner_node import LATCHED
from trms_sim.linear import plant_spec

BAND_FREQUENCIES = [0.0, 0.01, 0.1, 0.5, 1.0]
RELATIVE = 0.05


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name) + '_' + uuid.uuid4().hex[:6]


def banded_event(node_name):
    """G1's model message with a 5 % band on every element."""
    event = g1_event(node_name)
    w = np.array(BAND_FREQUENCIES)
    for i, row in enumerate(plant_spec('g1').elements):
        for j, e in enumerate(row):
            model = FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients, e.den_orders, e.delay)
            g = f'g{i + 1}{j + 1}'
            radius = RELATIVE * np.abs(model.frequency_response(w))
            event.new_parameters += [Parameter(f'{g}.band_frequencies', Parameter.Type.DOUBLE_ARRAY,
                                               BAND_FREQUENCIES).to_parameter_msg(),
                                     Parameter(f'{g}.band_radius', Parameter.Type.DOUBLE_ARRAY,
                                               [float(r) for r in radius]).to_parameter_msg()]
    return event


class Listener(Node):
    def __init__(self, context, namespace):
        super().__init__('listener', context=context, namespace=namespace)
        self.results = []
        self.states = []
        self.create_subscription(String, 'tuning_result', lambda m: self.results.append(json.loads(m.data)), LATCHED)
        self.create_subscription(DiagnosticArray, 'tuning_status', self._on_status, LATCHED)

    def _on_status(self, msg):
        status = msg.status[0]
        self.states.append((status.message, {kv.key: kv.value for kv in status.values}.get('reason', '')))


def test_robust_tuner_holds_the_worst_case_ms_of_the_model_message_bands(ros_context, namespace, spin, wait):
    relay_pid, tuner, probe = graph(ros_context, namespace, robust=True, maxiter=3, design_process=False)
    listener = Listener(ros_context, namespace)
    assert tuner.get_parameter('robust').value is True
    with spin(ros_context, [relay_pid, tuner, probe, listener]):
        probe.model_pub.publish(banded_event(namespace + '/identifier'))
        assert wait(lambda: listener.results or any(s == 'failed' for s, _ in listener.states), timeout=90.0)
        assert listener.results, f'no tuning_result; status {listener.states}'
        result = listener.results[-1]
        assert result['ok'] and result['options']['robust']
        worst = result['new']['worst_case']['ms']
        assert max(worst) <= 1.6 and all(w >= m for w, m in zip(worst, result['new']['robustness']['ms']))
        spread = result['new']['iae_interval']
        assert spread['total_low'] <= result['new']['iae_total'] <= spread['total_high']
        assert spread['draws'] == 24 and spread['unstable'] == 0


def test_robust_tuner_fails_a_model_without_bands_and_names_the_elements(ros_context, namespace, spin, wait):
    relay_pid, tuner, probe = graph(ros_context, namespace, robust=True, maxiter=3, design_process=False)
    listener = Listener(ros_context, namespace)
    with spin(ros_context, [relay_pid, tuner, probe, listener]):
        probe.model_pub.publish(g1_event(namespace + '/identifier'))
        assert wait(lambda: any(s == 'failed' for s, _ in listener.states), timeout=60.0), listener.states
        reason = [r for s, r in listener.states if s == 'failed'][-1]
        assert 'no uncertainty band for g11, g12, g21, g22' in reason, reason
        assert not listener.results


def test_the_robust_parameter_is_off_by_default_and_described(ros_context, namespace):
    nodes = graph(ros_context, namespace)
    try:
        tuner = nodes[1]
        assert tuner.get_parameter('robust').value is False
        descriptor = tuner.describe_parameter('robust')
        assert 'worst-case Ms' in descriptor.description and 'band_radius' in descriptor.description
    finally:
        for node in nodes:
            node.destroy_node()
