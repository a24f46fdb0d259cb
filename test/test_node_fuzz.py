"""
Each node under a seeded stream of malformed input, then asked to do its job.

For every node: a few hundred messages on each of its input topics (``node_fuzz.py``: wrong
lengths, names and layouts, NaN, inf, 1e308, stamps back, repeated or far ahead, garbage
strings, damaged copies of valid datasets and models, mixed with valid messages) and service
calls at random moments.  What must hold: no exception escapes a callback, every service call
is answered, and afterwards the node does its normal work on valid input: trms_sim steps,
relay_pid answers each state with a finite command, the recorder publishes a dataset and every
bag it wrote reads back or is refused with a reason, the identifier fits G1, the tuner designs
on G1.  ``FRACID_FUZZ_SEEDS`` (default 1) and ``FRACID_FUZZ_MESSAGES`` (default 300) widen the
run; ``benchmarks/fuzz_nodes.py`` runs more.
"""

import json
import os
import pathlib
import random
import re
import threading
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from fracid_ros import bag_io
from fracid_ros import messages
from fracid_ros.identifier_node import IdentifierNode
from fracid_ros.recorder_node import RecorderNode
from fracid_ros.tuner_node import TunerNode
import node_fuzz
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid.relay_pid_node import RelayPidNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_tuner_node import g1_event
from trms_sim.linear import plant_spec
from trms_sim.trms_sim_node import TrmsSimNode

ROOT = pathlib.Path(__file__).resolve().parents[1]
PID_CONFIG = ROOT / 'src' / 'relay_pid' / 'config' / 'g1.yaml'
G1_BAG = ROOT / 'bags' / 'sample_g1_20261213_103006'
SEEDS = range(int(os.environ.get('FRACID_FUZZ_SEEDS', '1')))
MESSAGES = int(os.environ.get('FRACID_FUZZ_MESSAGES', '300'))
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
H = 0.25


@pytest.fixture
def namespace(request):
    return '/' + re.sub(r'\W', '_', request.node.name)[:40] + '_' + uuid.uuid4().hex[:6]


class Fuzzer(Node):
    """Publishes on every input topic of the graph, calls every service, keeps what comes back."""

    def __init__(self, context, namespace, name='fuzzer'):
        super().__init__(name, context=context, namespace=namespace)
        self.state_pub = self.create_publisher(JointState, 'state', RELIABLE)
        self.command_pub = self.create_publisher(Float64MultiArray, 'command', RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticArray, 'experiment_status', LATCHED)
        self.dataset_pub = self.create_publisher(Float64MultiArray, 'dataset', LATCHED)
        self.model_pub = self.create_publisher(ParameterEvent, 'model', LATCHED)
        self.lock = threading.Lock()
        self.received = {'state': [], 'command': [], 'dataset': [], 'model': [], 'tuning_result': []}
        for topic, kind, qos in (('state', JointState, RELIABLE), ('command', Float64MultiArray, RELIABLE),
                                 ('dataset', Float64MultiArray, LATCHED), ('model', ParameterEvent, LATCHED),
                                 ('tuning_result', String, LATCHED)):
            self.create_subscription(kind, topic, lambda m, topic=topic: self._keep(topic, m), qos)
        self.clients_ = {name: self.create_client(Trigger, name) for name in
                         ('start_experiment', 'stop_experiment', 'identify', 'tune', 'autotune')}
        self.calls = []

    def _keep(self, topic, msg):
        with self.lock:
            self.received[topic].append((time.monotonic(), msg))

    def count(self, topic):
        with self.lock:
            return len(self.received[topic])

    def since(self, topic, start):
        with self.lock:
            return [m for _, m in self.received[topic][start:]]

    def call_at_random(self, rng, names):
        name = rng.choice(names)
        client = self.clients_[name]
        if client.service_is_ready():
            self.calls.append((name, client.call_async(Trigger.Request())))

    def unanswered(self, wait):
        wait(lambda: all(f.done() for _, f in self.calls), 30.0)
        return [name for name, f in self.calls if not f.done()]


def _fuzz_states_and_commands(fuzzer, rng, count, names=('y1', 'y2'), services=()):
    t = 0.0
    for k in range(count):
        t += H
        choice = rng.random()
        if choice < 0.45:
            fuzzer.state_pub.publish(node_fuzz.joint_state(rng, t, names))
        elif choice < 0.85:
            fuzzer.command_pub.publish(node_fuzz.command(rng))
        elif choice < 0.95:
            fuzzer.status_pub.publish(node_fuzz.status(rng, t))
        elif services:
            fuzzer.call_at_random(rng, services)
        if k % 20 == 0:
            time.sleep(0.01)
    return t


def _valid_state(t, y=(0.0, 0.0), names=('y1', 'y2')):
    msg = JointState(name=list(names), position=[float(v) for v in y])
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    return msg


def _assert_survived(spinner, fuzzer, wait):
    assert not spinner.errors, spinner.errors[:5]
    assert not fuzzer.unanswered(wait), fuzzer.unanswered(wait)


@pytest.mark.parametrize('seed', SEEDS)
def test_relay_pid_survives_malformed_input_and_then_controls(ros_context, namespace, wait, seed):
    rng = random.Random(1000 + seed)
    pid = RelayPidNode(context=ros_context, namespace=namespace,
                       cli_args=['--ros-args', '--params-file', str(PID_CONFIG), '-p', 'settle.check:=false'])
    fuzzer = Fuzzer(ros_context, namespace)
    with node_fuzz.GuardedSpinner(ros_context, [pid, fuzzer]) as spinner:
        assert wait(lambda: fuzzer.state_pub.get_subscription_count() >= 1, 10.0)
        _fuzz_states_and_commands(fuzzer, rng, MESSAGES, services=['start_experiment', 'stop_experiment'])
        time.sleep(0.5)
        _assert_survived(spinner, fuzzer, wait)
        # a fresh run of valid states (after stamps up to 2**31 s: a restart for the controller):
        # each gets a finite command
        start = fuzzer.count('command')
        base = 1e5
        for k in range(20):
            fuzzer.state_pub.publish(_valid_state(base + k * H, (0.01 * k, -0.01 * k)))
            time.sleep(0.01)
        assert wait(lambda: fuzzer.count('command') - start >= 20, 10.0), fuzzer.count('command') - start
        commands = [m.data for m in fuzzer.since('command', start)]
        assert all(len(c) == 2 and np.all(np.isfinite(c)) for c in commands), commands[:3]
        assert not spinner.errors, spinner.errors[:5]


@pytest.mark.parametrize('seed', SEEDS)
def test_trms_sim_survives_malformed_commands_and_then_steps(ros_context, namespace, wait, seed):
    rng = random.Random(2000 + seed)
    sim = TrmsSimNode(context=ros_context, namespace=namespace,
                      parameter_overrides=[Parameter('plant', value='g1'), Parameter('mode', value='lockstep'),
                                           Parameter('lockstep_subscribers', value=1)])
    fuzzer = Fuzzer(ros_context, namespace)
    with node_fuzz.GuardedSpinner(ros_context, [sim, fuzzer]) as spinner:
        assert wait(lambda: fuzzer.count('state') >= 1, 10.0)
        for k in range(MESSAGES):
            fuzzer.command_pub.publish(node_fuzz.command(rng))
            if k % 20 == 0:
                time.sleep(0.01)
        time.sleep(0.5)
        _assert_survived(spinner, fuzzer, wait)
        # valid commands, one at a time: each is answered by the next sample
        for _ in range(10):
            before = fuzzer.count('state')
            fuzzer.command_pub.publish(Float64MultiArray(data=[0.1, -0.1]))
            assert wait(lambda: fuzzer.count('state') > before, 5.0)
        states = fuzzer.since('state', 0)
        stamps = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in states]
        assert np.all(np.diff(stamps) > 0) and np.allclose(np.diff(stamps), H)
        assert all(np.all(np.isfinite(s.position)) for s in states)
        assert not spinner.errors, spinner.errors[:5]


@pytest.mark.parametrize('seed', SEEDS)
def test_the_recorder_survives_malformed_input_and_then_records(ros_context, namespace, wait, tmp_path, seed):
    rng = random.Random(3000 + seed)
    recorder = RecorderNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter('samples', value=64), Parameter('pre_window', value=5.0),
        Parameter('bag_directory', value=str(tmp_path)), Parameter('stop_when_done', value=False)])
    fuzzer = Fuzzer(ros_context, namespace)
    with node_fuzz.GuardedSpinner(ros_context, [recorder, fuzzer]) as spinner:
        assert wait(lambda: fuzzer.state_pub.get_subscription_count() >= 1
                    and fuzzer.status_pub.get_subscription_count() >= 1, 10.0)
        _fuzz_states_and_commands(fuzzer, rng, MESSAGES)
        time.sleep(1.0)
        _assert_survived(spinner, fuzzer, wait)
        # a valid experiment: 40 samples of rest, relay in at t0, 64 samples after
        datasets = fuzzer.count('dataset')
        base = 1e5
        t0 = base + 40 * H
        for k in range(40 + 64 + 4):
            t = base + k * H
            if k == 40:
                fuzzer.status_pub.publish(DiagnosticArray(status=[DiagnosticStatus(
                    name='relay_experiment', message='running',
                    values=[KeyValue(key='t0', value=repr(t0))])]))
            fuzzer.state_pub.publish(_valid_state(t, (0.1 * k, -0.1 * k)))
            fuzzer.command_pub.publish(Float64MultiArray(data=[float(k), -float(k)]))
            time.sleep(0.005)
        assert wait(lambda: fuzzer.count('dataset') > datasets, 15.0), 'no dataset after the fuzz'
        data = messages.dataset_array(fuzzer.since('dataset', datasets)[-1])
        assert data.shape[0] == 6 and data.shape[1] >= 64
        assert np.all(np.diff(data[0]) > 0) and data[0, -1] >= t0 + 63 * H - 1e-6
        assert not spinner.errors, spinner.errors[:5]
    # every bag written reads back, or is refused with a reason
    for bag in sorted(p for p in tmp_path.iterdir() if p.is_dir()):
        try:
            bag_io.read_record(bag)
        except ValueError as exc:
            assert str(exc)


@pytest.mark.parametrize('seed', SEEDS)
def test_the_identifier_survives_malformed_datasets_and_then_fits_g1(ros_context, namespace, wait, seed):
    rng = random.Random(4000 + seed)
    valid = messages.dataset_message(bag_io.read_record(G1_BAG))
    identifier = IdentifierNode(context=ros_context, namespace=namespace,
                                parameter_overrides=[Parameter('structure', value='fo1')])
    fuzzer = Fuzzer(ros_context, namespace)
    with node_fuzz.GuardedSpinner(ros_context, [identifier, fuzzer]) as spinner:
        assert wait(lambda: fuzzer.dataset_pub.get_subscription_count() >= 1, 10.0)
        for _ in range(max(MESSAGES // 10, 10)):
            fuzzer.dataset_pub.publish(node_fuzz.dataset(rng, valid))
            if rng.random() < 0.2:
                fuzzer.call_at_random(rng, ['identify'])
            time.sleep(0.02)
        _assert_survived(spinner, fuzzer, wait)
        models = fuzzer.count('model')
        fuzzer.dataset_pub.publish(valid)

        def g1_model():
            return next((m for m in fuzzer.since('model', models)
                         if messages.model_event_values(m).get('ok')), None)
        assert wait(lambda: g1_model() is not None, 180.0), 'no model after the fuzz'
        fitted = messages.models_of_event(g1_model())
        true = plant_spec('g1').elements
        for i in range(2):
            for j in range(2):
                g = fitted[f'g{i + 1}{j + 1}']
                assert g.static_gain() == pytest.approx(true[i][j].static_gain(), rel=0.02)
        assert not spinner.errors, spinner.errors[:5]


@pytest.mark.parametrize('seed', SEEDS)
def test_the_tuner_survives_malformed_models_and_then_designs(ros_context, namespace, wait, seed):
    rng = random.Random(5000 + seed)
    valid = g1_event(namespace + '/identifier')
    pid = RelayPidNode(context=ros_context, namespace=namespace,
                       cli_args=['--ros-args', '--params-file', str(PID_CONFIG)])
    tuner = TunerNode(context=ros_context, namespace=namespace,
                      parameter_overrides=[Parameter('maxiter', value=5), Parameter('auto', value=False)])
    # the fuzzer is the configured model source: malformed models from the trusted node
    fuzzer = Fuzzer(ros_context, namespace, name='identifier')
    with node_fuzz.GuardedSpinner(ros_context, [pid, tuner, fuzzer]) as spinner:
        assert wait(lambda: fuzzer.model_pub.get_subscription_count() >= 1, 10.0)
        for _ in range(max(MESSAGES // 5, 20)):
            fuzzer.model_pub.publish(node_fuzz.model_event(rng, valid, namespace + '/identifier'))
            if rng.random() < 0.15:
                fuzzer.call_at_random(rng, ['tune'])
            time.sleep(0.02)
        _fuzz_states_and_commands(fuzzer, rng, MESSAGES // 2)
        _assert_survived(spinner, fuzzer, wait)
        taken = tuner._model_count
        fuzzer.model_pub.publish(valid)
        assert wait(lambda: tuner._model_count > taken, 10.0), 'the valid model was not taken'
        answer = None
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:          # a design from the fuzz may still be running
            future = fuzzer.clients_['tune'].call_async(Trigger.Request())
            assert wait(future.done, 10.0)
            answer = future.result()
            if answer.success:      # a design of the fuzz's may have ended just before: later ones count
                results = fuzzer.count('tuning_result')
                break
            time.sleep(0.5)
        assert answer is not None and answer.success, answer
        assert wait(lambda: fuzzer.count('tuning_result') > results and not tuner._busy, 120.0), \
            'no tuning_result'
        time.sleep(0.2)     # ours is the last one
        result = json.loads(fuzzer.since('tuning_result', results)[-1].data)
        assert result['ok'] and max(result['new']['robustness']['ms']) <= 1.6 + 1e-9, result.get('reasons')
        assert not spinner.errors, spinner.errors[:5]

