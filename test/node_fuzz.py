"""
Seeded malformed messages for the nodes' input topics, and a spinner that keeps what escapes.

Each generator draws one message from a ``random.Random``: mostly malformed (wrong lengths,
names or layouts, NaN, inf, 1e308, stamps back, repeated or far ahead, garbage strings), some
valid, so that a node sees its normal input between the bad.  ``test/test_node_fuzz.py`` sends
them to each node and then checks that the node still does its job;
``benchmarks/fuzz_nodes.py`` runs the same with more messages and seeds.
"""

import math
import threading

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import ParameterValue
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 0.0, -0.0, 1e6, -1e6)
NAMES = ([], ['y1'], ['y1', 'y2'], ['y2', 'y1'], ['pitch', 'yaw'], ['y1', 'y2', 'y3'], ['', ''],
         ['y1', 'y1'])


def number(rng, normal=1.0):
    """A float: normal most of the time, else a special value."""
    return rng.choice(SPECIAL) if rng.random() < 0.3 else rng.gauss(0.0, normal)


def numbers(rng, length, normal=1.0):
    return [number(rng, normal) for _ in range(length)]


def stamp(rng, t):
    """The stamp of sim time ``t``, or one repeated, far back, far ahead, or at the limits."""
    kind = rng.random()
    if kind < 0.6:
        seconds = t
    elif kind < 0.7:
        seconds = 0.0
    elif kind < 0.8:
        seconds = max(t - rng.uniform(1.0, 100.0), 0.0)
    elif kind < 0.9:
        seconds = t + rng.choice([1e3, 1e6, 1e9, 2.0 ** 31 - 2])
    else:
        seconds = rng.choice([2.0 ** 31 - 1 + 0.999999999, 0.000000001])
    sec = min(int(seconds), 2 ** 31 - 1)
    return Time(sec=sec, nanosec=min(int(round((seconds - int(seconds)) * 1e9)), 999_999_999))


def joint_state(rng, t, names=('y1', 'y2')):
    msg = JointState()
    msg.header.stamp = stamp(rng, t)
    if rng.random() < 0.5:
        msg.name = list(names)
        msg.position = [rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0)]
    else:
        msg.name = list(rng.choice(NAMES))
        msg.position = numbers(rng, rng.choice([0, 1, 2, 2, 3]))
    if rng.random() < 0.2:
        msg.velocity = numbers(rng, rng.choice([0, 1, 2, 5]))
    return msg


def command(rng):
    msg = Float64MultiArray(data=numbers(rng, rng.choice([0, 1, 2, 2, 2, 3, 7])))
    if rng.random() < 0.2:
        msg.layout.dim = [MultiArrayDimension(label='x', size=rng.choice([0, 1, 2, 2 ** 31]),
                                              stride=rng.choice([0, 2, 7]))]
        msg.layout.data_offset = rng.choice([0, 1, 5])
    return msg


def status(rng, t):
    """experiment_status: often well formed with garbage values, sometimes without a status."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp(rng, t)
    if rng.random() < 0.1:
        return msg
    values = []
    for key in rng.sample(['t0', 'relay_height', 'reason', 't_end', 'junk'], rng.randint(0, 5)):
        value = rng.choice([repr(t), 'nan', 'inf', '-1', 'abc', '', '1e308', repr(t + 1e9),
                            '0x10', '1' * 400])
        values.append(KeyValue(key=key, value=value))
    msg.status = [DiagnosticStatus(
        name=rng.choice(['relay_experiment', 'relay_experiment', 'other', '']),
        message=rng.choice(['idle', 'running', 'done', 'aborted', 'RUNNING', '', 'exploded']),
        level=rng.choice([b'\x00', b'\x01', b'\x02', b'\x03']),
        values=values)] * rng.choice([1, 1, 2])
    return msg


def dataset(rng, valid=None):
    """A dataset message: ``valid`` (a Float64MultiArray) unchanged or damaged, or garbage."""
    if valid is not None and rng.random() < 0.6:
        data = list(valid.data)
        rows, cols = valid.layout.dim[0].size, valid.layout.dim[1].size
        kind = rng.randrange(6)
        if kind == 0:
            data[rng.randrange(len(data))] = rng.choice(SPECIAL[:5])
        elif kind == 1:
            data = data[:rng.randrange(len(data))]
        elif kind == 2:
            cols = rng.choice([0, 1, cols + 1, 2 ** 31])
        elif kind == 3:
            rows = rng.choice([0, 5, 7, 2 ** 31])
        elif kind == 4:
            data[:cols] = reversed(data[:cols])               # time runs backwards
        else:
            data[5 * cols:] = numbers(rng, cols)              # the relay row is garbage
        msg = Float64MultiArray(data=data)
        msg.layout.dim = [MultiArrayDimension(label='signal', size=rows, stride=rows * cols),
                          MultiArrayDimension(label='sample', size=cols, stride=cols)]
        return msg
    msg = Float64MultiArray(data=numbers(rng, rng.choice([0, 1, 6, 60, 600])))
    dims = rng.choice([0, 1, 2, 3])
    msg.layout.dim = [MultiArrayDimension(label=rng.choice(['signal', 'sample', 'x', '']),
                                          size=rng.choice([0, 1, 6, 10, 100, 2 ** 32 - 1]),
                                          stride=rng.choice([0, 6, 60]))
                      for _ in range(dims)]
    return msg


def _parameter_value(rng):
    kind = rng.choice([ParameterType.PARAMETER_NOT_SET, ParameterType.PARAMETER_BOOL,
                       ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE,
                       ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE_ARRAY,
                       ParameterType.PARAMETER_DOUBLE_ARRAY, ParameterType.PARAMETER_STRING_ARRAY,
                       ParameterType.PARAMETER_INTEGER_ARRAY])
    value = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_BOOL:
        value.bool_value = rng.random() < 0.5
    elif kind == ParameterType.PARAMETER_INTEGER:
        value.integer_value = rng.choice([0, -1, 1, 2 ** 62, 512])
    elif kind == ParameterType.PARAMETER_DOUBLE:
        value.double_value = number(rng)
    elif kind == ParameterType.PARAMETER_STRING:
        value.string_value = rng.choice(['', 'fo1', 'fo2', 'x' * 1000, 'nan'])
    elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        value.double_array_value = numbers(rng, rng.choice([0, 1, 2, 3, 5, 100]))
    elif kind == ParameterType.PARAMETER_STRING_ARRAY:
        value.string_array_value = ['w'] * rng.choice([0, 1, 3])
    elif kind == ParameterType.PARAMETER_INTEGER_ARRAY:
        value.integer_array_value = [1, 2, 3][:rng.randrange(4)]
    return value


def model_event(rng, valid=None, node='identifier'):
    """A model ParameterEvent: ``valid`` with some parameters damaged, or random parameters."""
    msg = ParameterEvent(node=rng.choice([node, node, '/someone/else', '']))
    if valid is not None and rng.random() < 0.6:
        params = [ParameterMsg(name=p.name, value=p.value) for p in valid.new_parameters]
        for _ in range(rng.randint(1, 3)):
            if not params:
                break
            i = rng.randrange(len(params))
            if rng.random() < 0.3:
                del params[i]
            else:
                params[i] = ParameterMsg(name=params[i].name, value=_parameter_value(rng))
        msg.node = valid.node if rng.random() < 0.5 else msg.node
        msg.new_parameters = params
        return msg
    names = [f'g{i}{j}.{field}' for i in (1, 2) for j in (1, 2)
             for field in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders', 'delay')]
    names += ['samples', 'sample_time', 'structure', 'warnings', 'ok', 'reasons', 'junk']
    msg.new_parameters = [ParameterMsg(name=name, value=_parameter_value(rng))
                          for name in rng.sample(names, rng.randint(0, len(names)))]
    return msg


class GuardedSpinner:
    """
    Spin nodes, each on its own SingleThreadedExecutor thread, keeping every exception that
    escapes a callback instead of letting it end the thread (a node that raised is a defect
    the test reports; the node goes on being spun so later checks can still run).
    """

    def __init__(self, context, nodes):
        self.nodes = list(nodes)
        self.errors = []
        self.turns = 0
        self._stop = threading.Event()
        self._executors = []
        self._threads = []
        for node in self.nodes:
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            self._executors.append(executor)
            self._threads.append(threading.Thread(target=self._spin, args=(executor,), daemon=True))

    def _spin(self, executor):
        while not self._stop.is_set():
            try:
                executor.spin_once(timeout_sec=0.05)
                self.turns += 1
            except ExternalShutdownException:
                return
            except Exception as exc:        # noqa: BLE001 - kept and asserted on by the test
                self.errors.append(f'{type(exc).__name__}: {exc}')

    def __enter__(self):
        for thread in self._threads:
            thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        for executor in self._executors:
            executor.shutdown(timeout_sec=2.0)
        for node in self.nodes:
            node.destroy_node()
