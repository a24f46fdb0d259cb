"""
ROS 2 adapter of the PID design on the identified model (:func:`fracid_ros.core.tuning.design`).

The maths lives in :mod:`fracid_ros.core.tuning`; this node takes the ``model``, reads the loops
as relay_pid runs them (its parameters), designs the PIDs in a worker thread and, when the new
gains meet every constraint, applies them through relay_pid's standard ``set_parameters``
service (relay_pid changes gains bumplessly).

n loops: a model of n loops (the elements g11 .. gnn of the message, n = 2 for a TITO plant) is
designed on relay_pid's loops loop1 .. loopN (3n gains, pairing of 2n numbers, the limits of each
loop); relay_pid's read-only ``loops`` (2 when it has none) must be that n, else the design (or
the autotune) fails with a reason that names both.

Interface (all names relative):

* subscribes ``model`` (rcl_interfaces/ParameterEvent, reliable, transient local, depth 1; the
  identifier's message, ``docs/interfaces.md``) and ``command`` (std_msgs/Float64MultiArray, the
  inputs applied: the last one is the operating point of the input limits); for the autotune
  also ``state`` (sensor_msgs/JointState) and ``experiment_status`` (relay_pid's, latched).
* calls ``<relay_pid>/get_parameters`` and ``<relay_pid>/set_parameters``
  (``relay_pid`` parameter, default ``relay_pid``): reads ``loops``, ``sample_time``, ``pairing``,
  ``anti_windup``, ``loopN.kp``, ``ki``, ``kd``, ``b``, ``c``, ``n``, ``u_min``, ``u_max``,
  ``setpoint``, ``setpoint_before_step``; sets ``loopN.kp``, ``ki``, ``kd``, ``b``, ``c``, ``n``;
  the autotune also reads and sets (``set_parameters_atomically``) the setpoint parameters
  :func:`setpoint_names` and calls ``start_experiment`` and ``stop_experiment``.
* publishes ``tuning_result`` (std_msgs/String, reliable, transient local, depth 1): the result as
  JSON (:meth:`TuningResult.to_dict`: old, BLT reference and new gains with their predicted
  Ms, IAE, overshoot; ``ok``, ``reasons``, ``notes``) plus ``applied`` (true/false) and
  ``applied_reason``.
* subscribes ``identification_status`` (the identifier's): an autotune whose fit failed ends
  there, with the identifier's reason.
* publishes ``tuning_status`` (diagnostic_msgs/DiagnosticArray, reliable, transient local,
  depth 1) on every change: ``status[0].name`` = ``tuning``, ``message`` one of ``idle``,
  ``designing``, ``autotuning``, ``applied``, ``kept`` (a design that does not meet a
  constraint, or ``apply`` false: the old gains stay), ``restored``, ``failed``; ``values`` hold
  ``reason``.
* services ``tune`` (std_srvs/Trigger): design again on the last model; ``autotune``: below.
* parameters: ``relay_pid``, ``model_source`` (the identifier's node name: ``model`` is taken
  only while no other node publishes it), ``auto`` (design on each new model), ``apply``
  (false by default: apply a design on an arriving model or ``tune``; the autotune verifies on
  the plant and applies what measures better either way), ``ms_max``,
  ``overshoot_max``, ``saturation_max`` (0: 5 % of a step segment), ``structure``,
  ``setpoint_weights`` (design b and c too), ``robust`` (hold each loop's worst-case Ms over the
  model's 95 % uncertainty bands, the model message's ``g.band_frequencies`` and ``g.band_radius``,
  under ``ms_max``; the result and the log then carry the worst-case Ms and the predicted IAE's
  range over plants in the bands; a model without bands fails with the elements named), ``steps``
  (the step sizes by loop; empty: relay_pid's setpoint steps), ``segment`` (0: from the model),
  ``maxiter``, ``seed``, ``service_timeout``, ``design_process`` (each design in a child
  process: :mod:`fracid_ros.worker_process`); ``autotune.settle_time``, ``lead``,
  ``improvement_min``, ``start_timeout``, ``retry_period``, ``model_timeout``,
  ``stall_timeout``, ``rest_time``, ``prediction_tolerance``, ``abort_deviation``,
  ``trial_lease`` (each with its range and description).

Autotune (issue 7): the service ``autotune`` (std_srvs/Trigger) answers at once and runs the
whole sequence in a worker thread while the node goes on serving (a second call, ``tune`` and the
``auto`` design are refused meanwhile).  The keep / restore rules are pure functions of what was
measured (:mod:`fracid_ros.core.autotune`); this node waits, measures and talks to relay_pid:

1. ``autotune.rest_time`` of sim time after this node's last change to relay_pid's gains or
   setpoints (a previous autotune's), then ``start_experiment`` of relay_pid (called again
   every ``autotune.retry_period`` while it says the loops have not settled, for at most
   ``autotune.start_timeout``), then the first ``model``
   that comes after it (``autotune.model_timeout``); relay_pid's ``stop_experiment`` if the
   relays are still in;
2. ``autotune.settle_time`` of sim time for the loops to settle, the design on that model; a
   design that misses a constraint (Ms over ``ms_max``, ...) ends here, the old gains kept;
3. the verification of the old gains: the design's step sequence (loop 1 steps, one segment
   later loop 2, and so on to loop n) through relay_pid's setpoint parameters, all set in one atomic call, the steps
   half a sample before the sample that takes them (relay_pid compares t >= t_step on the state
   stamps), ``autotune.lead`` ahead; the run is recorded from ``state`` and ``command`` (sim time
   of the state stamps, each command paired with its state in publish-time order) and scored
   with :func:`tuning.performance_from_record` (the prediction's definitions); relay_pid's
   setpoint parameters are put back as they were;
4. unless the old gains' measured IAE is off the predicted one by more than
   ``autotune.prediction_tolerance`` (the model does not describe the loops: nothing is tried,
   the old gains are kept), the new gains applied, the settle time, the same verification,
   aborted as soon as an output is further from its predicted response than
   ``autotune.abort_deviation`` times its loop's step (the old gains then go back at once); they
   are kept when the measured total IAE is below ``(1 - autotune.improvement_min)`` times the old
   gains' and every Ms within ``ms_max``, else the old gains go back in one set_parameters call;
5. ``tuning_result`` carries the design's JSON plus ``autotune``: ``kept``, ``restored``,
   ``reason``, ``old`` and ``new`` each with ``pids``, ``predicted`` and ``measured`` (``iae``
   by loop, ``iae_total``, ``overshoot``, ``settled``, ``u_peak``, ``saturation_run``) and the
   predicted ``ms``, ``ratio`` (measured over
   predicted total IAE), sim and wall times; one summary line goes to the log.  ``tuning_status``
   says ``autotuning`` (with the stage) while it runs, then ``applied`` (new gains kept),
   ``kept`` (design refused), ``restored`` (old gains back) or ``failed``.

Every change the autotune makes to relay_pid (setpoints, gains) is a *trial* under relay_pid's
``trial.lease`` (``autotune.trial_lease`` wall s, renewed four times per lease by a timer): the
result closes it (the values stay), a failure ends it at once (relay_pid sets back every value
from before the trial), and when this node dies relay_pid does the same when the lease runs out.
"""

import json
import math
import sys
import threading
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from fracid_ros import messages
from fracid_ros import pairing
from fracid_ros.core import autotune as decisions
from fracid_ros.core import messages as core_messages
from fracid_ros.core import tuning
from fracid_ros.hand_back import HandBack
from fracid_ros.worker_process import ProcessCall
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterEvent
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Header
from std_msgs.msg import String
from std_srvs.srv import Trigger

#: Requests queued per service: the default 10 dropped 39 of 50 simultaneous calls, whose
#: callers then waited for ever.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)

__all__ = ['TunerNode', 'STATUS_NAME', 'current_setpoints', 'loops_from_parameters', 'main',
           'read_names', 'setpoint_names', 'verification_parameters']

STATUS_NAME = 'tuning'
LOOP_KEYS = ('kp', 'ki', 'kd', 'b', 'c', 'n', 'u_min', 'u_max', 'setpoint', 'setpoint_before_step')
SETPOINT_LOOP_KEYS = ('setpoint', 'setpoint_before_step', 'step_delay', 'probe_step.time', 'probe_step.size')
#: relay_pid's read-only number of loops (relay_pid.relay_pid_node.LOOPS_PARAMETER; absent: 2).
LOOPS_PARAMETER = 'loops'


def read_names(n=2):
    """relay_pid's parameters the design of ``n`` loops reads: the common ones, then loop1 .. loopN."""
    return ['sample_time', 'pairing', 'anti_windup'] + [f'loop{i + 1}.{k}' for i in range(n) for k in LOOP_KEYS]


def setpoint_names(n=2):
    """relay_pid's setpoint parameters of ``n`` loops that a verification run sets and puts back."""
    return ['setpoint.kind', 'setpoint.step_time'] + [
        f'loop{i + 1}.{k}' for i in range(n) for k in SETPOINT_LOOP_KEYS]


#: The TITO lists (:func:`read_names` and :func:`setpoint_names` of two loops).
READ = read_names(2)
SETPOINT_READ = setpoint_names(2)
WORKER_JOIN_TIMEOUT = 1.0
#: relay_pid's parameter that opens, renews and closes a trial (relay_pid.trial.LEASE_PARAMETER).
LEASE_PARAMETER = 'trial.lease'
#: The lease (s) that ends a failed autotune's trial: relay_pid puts the values back at once.
TRIAL_ABORT_LEASE = 1e-3
#: Wall s between two looks at a condition that no callback announces (a service appearing in the
#: graph); every other wait of the autotune wakes on the callback that changes what it waits for.
GRAPH_RECHECK = 0.05
#: Wall s after which a wait looks again even without news (a safety net, not the pace).
NEWS_RECHECK = 1.0
#: Depth of the state and command readers (a busy executor must not lose verification samples).
SAMPLE_QUEUE = 1000


def _range(lo, hi):
    return ParameterDescriptor(floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


def _loop_count_of(values, key='setpoint'):
    """The loops n whose ``loop<i>.<key>`` the values hold (loop1 .. loopN, counted from 1)."""
    n = 0
    while f'loop{n + 1}.{key}' in values:
        n += 1
    return n


def current_setpoints(values, t):
    """
    The setpoint of each loop at time ``t`` by relay_pid's setpoint parameters (:func:`setpoint_names`).

    Kind ``constant`` or ``step`` (with its probe step); ``mixed_sinusoid`` has no operating point
    to step from and raises ValueError.  One value per loop whose parameters ``values`` hold
    (loop1 .. loopN).  No ROS is needed.
    """
    kind = values['setpoint.kind']
    if kind not in ('constant', 'step'):
        raise ValueError(f"relay_pid's setpoint.kind is {kind!r}: the verification steps from a steady "
                         "setpoint ('constant' or 'step')")
    out = []
    for i in range(1, _loop_count_of(values) + 1):
        after = float(values[f'loop{i}.setpoint'])
        if kind == 'constant':
            out.append(after)
            continue
        if t < float(values['setpoint.step_time']) + float(values[f'loop{i}.step_delay']):
            out.append(float(values[f'loop{i}.setpoint_before_step']))
            continue
        size = float(values[f'loop{i}.probe_step.size'])
        out.append(after + (size if size and t >= float(values[f'loop{i}.probe_step.time']) else 0.0))
    return tuple(out)


def verification_parameters(r0, steps, h, t_first):
    """
    relay_pid's setpoint parameters of a verification run: ``steps`` from the setpoints ``r0``.

    Loop 1 steps at the sample stamped ``t_first``, each next loop one segment later (whole
    samples, as :meth:`tuning.StepSequence.indices` counts them); each step time sits half a
    sample before its sample, so a stamp a little off ``k h`` still takes the step on the right
    sample.  Probe steps are switched off.  One dict, to be set in one atomic call.

    :raises ValueError: ``r0`` does not hold one setpoint per step.
    """
    *ks, _ = steps.indices(h)
    if len(r0) != len(ks):
        raise ValueError(f'verification_parameters needs one setpoint per loop ({len(ks)}); got r0 = {tuple(r0)!r}')
    out = {'setpoint.kind': 'step', 'setpoint.step_time': float(t_first - 0.5 * h)}
    for i, k in enumerate(ks):
        out[f'loop{i + 1}.setpoint_before_step'] = float(r0[i])
        out[f'loop{i + 1}.setpoint'] = float(r0[i] + steps.amplitudes[i])
        out[f'loop{i + 1}.step_delay'] = 0.0 if i == 0 else float((k - ks[0]) * h)
        out[f'loop{i + 1}.probe_step.size'] = 0.0
    return out


def loops_from_parameters(values, u_operating=None):
    """
    relay_pid's n loops and setpoint steps from its parameter values: ``(LoopSettings, steps)``.

    n is the length of ``pairing`` over two ([out1, in1, ..., outN, inN]); ``values`` hold
    ``sample_time``, ``pairing``, ``anti_windup`` and for each loop the names of
    :data:`LOOP_KEYS` (:func:`read_names`).  ``steps`` are the setpoint steps by loop (1.0 where a
    loop has none); ``u_operating`` the input each loop drives at the operating point (zeros by
    default).  Two loops give what :func:`fracid_ros.core.messages.loops_from_values` gives.

    :raises ValueError: a pairing of an odd length or of none, or a loop's parameter missing.
    """
    p = list(values['pairing'] or ())
    if not p or len(p) % 2:
        raise ValueError(f'relay_pid pairing must be [out1, in1, ..., outN, inN] (2n numbers); got {p!r}')
    n = len(p) // 2
    if n == 2:
        return core_messages.loops_from_values(values, u_operating)
    missing = [f'loop{i + 1}.{k}' for i in range(n) for k in LOOP_KEYS if values.get(f'loop{i + 1}.{k}') is None]
    if missing:
        raise ValueError(f'relay_pid pairing {p!r} is of {n} loops, but these parameters are missing: '
                         + ', '.join(missing[:6]) + (' ...' if len(missing) > 6 else ''))
    pids, limits, steps = [], [], []
    for i in range(1, n + 1):
        pids.append(tuning.PidSettings(**{k: float(values[f'loop{i}.{k}'])
                                          for k in core_messages.RELAY_PID_GAIN_KEYS}))
        limits.append((float(values[f'loop{i}.u_min']), float(values[f'loop{i}.u_max'])))
        steps.append(float(values[f'loop{i}.setpoint']) - float(values[f'loop{i}.setpoint_before_step']))
    pairs = tuple((int(p[2 * i]), int(p[2 * i + 1])) for i in range(n))
    loops = tuning.LoopSettings(float(values['sample_time']), tuple(pids), pairs, tuple(limits),
                                str(values['anti_windup']), tuple(u_operating) if u_operating else (0.0,) * n)
    return loops, tuple(a if a else 1.0 for a in steps)


def loops_mismatch(model_loops, relay_pid_loops, relay_pid):
    """
    Why a model of ``model_loops`` loops cannot be designed on ``relay_pid``'s ``relay_pid_loops``
    loops; None when they are the same number.
    """
    if model_loops == relay_pid_loops:
        return None
    return (f'the model has {model_loops} loops ({_element_span(model_loops)}) but {relay_pid} runs '
            f'{relay_pid_loops} (its loops parameter): the design needs one loop per output')


def _element_span(n):
    return ', '.join(tuning.element_names(n)) if n <= 2 else f'g11 .. g{n}{n}'


class _Failed(Exception):
    """The autotune cannot go on; the message says why."""


class _Aborted(_Failed):
    """The new gains' verification left the predicted response: the old gains go back at once."""


class _Closing(Exception):
    """The node is being destroyed."""


def _measured(perf):
    return {'iae': list(perf.iae), 'iae_total': perf.iae_total, 'overshoot': list(perf.overshoot),
            'settled': list(perf.settled), 'u_peak': list(perf.u_peak),
            'saturation_run': list(perf.saturation_run), 'finite': perf.finite}


def _interval_text(low, high):
    """``low .. high`` of an IAE interval (None or inf: unbounded)."""
    def text(v):
        return 'inf' if v is None or not math.isfinite(v) else f'{v:.4g}'
    return f'{text(low)} .. {text(high)}'


def _described(description, lo, hi):
    descriptor = _range(lo, hi)
    descriptor.description = description
    return descriptor


class TunerNode(Node):
    """
    Retune relay_pid's loops (two, or the n of its ``loops``) from each identified ``model``.

    Keyword arguments go to :class:`rclpy.node.Node` (context, namespace, parameter_overrides,
    ...).  Out-of-range parameters raise at construction.
    """

    def __init__(self, **kwargs):
        super().__init__('tuner', **kwargs)
        self._relay_pid = self.declare_parameter('relay_pid', 'relay_pid', ParameterDescriptor(
            description='the relay_pid node whose loops are read and set (a name relative to this node\'s '
                        'namespace, or absolute)', read_only=True)).value
        self._model_source = self.declare_parameter('model_source', 'identifier', ParameterDescriptor(
            description='the node whose models are taken (a name relative to this node\'s namespace, or '
                        'absolute): a model topic with any other publisher is not designed on',
            read_only=True)).value
        self.declare_parameter('auto', True, ParameterDescriptor(description='design on each new model'))
        # Opt-in: a design on an arriving model is unverified (the autotune measures its gains and
        # keeps them only when they prove better, whatever this says).
        self.declare_parameter('apply', False, ParameterDescriptor(description='apply gains of a design on '
                                                                               'a model (auto or tune) that '
                                                                               'meet every constraint'))
        self.declare_parameter('ms_max', 1.6, _described(
            'maximum sensitivity allowed on each loop, the other loops closed (> 1)', 1.0001, 10.0))
        self.declare_parameter('overshoot_max', 20.0, _described(
            "overshoot allowed on each loop's own setpoint step, %", 0.0, 1000.0))
        self.declare_parameter('saturation_max', 0.0, _described(
            'longest stretch an input may sit at its limit, sim s (0: 5 % of a step segment)', 0.0, 1e6))
        self.declare_parameter('structure', 'pid', ParameterDescriptor(
            description='the controllers designed: pid or pi (the running derivative filter ratio is kept)',
            additional_constraints='pid or pi'))
        self.declare_parameter('setpoint_weights', False, ParameterDescriptor(
            description='design the setpoint weights b and c too (in [0, 1]); false: keep the running ones'))
        self.declare_parameter('robust', False, ParameterDescriptor(
            description="hold each loop's worst-case Ms over the model's 95 % uncertainty bands (the model "
                        'message\'s g.band_frequencies and g.band_radius) under ms_max, not only the nominal Ms; '
                        "report the predicted IAE's range over plants in the bands"))
        # statically typed (an empty list has no type of its own), [] when no override gave a value
        if self.declare_parameter('steps', Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(
                description='setpoint step size of each loop in the design criterion (empty: relay_pid\'s '
                            'setpoint steps)')).value is None:
            self.set_parameters([Parameter('steps', Parameter.Type.DOUBLE_ARRAY, [])])
        self.declare_parameter('segment', 0.0, _described(
            'sim s each step of the criterion lasts (0: eight times the slowest paired element\'s delay '
            'plus 63 % rise time)', 0.0, 1e6))
        self.declare_parameter('maxiter', 60, ParameterDescriptor(
            description='generations of the differential-evolution search of the gains',
            integer_range=[IntegerRange(from_value=1, to_value=10000, step=1)]))
        self.declare_parameter('seed', 0, ParameterDescriptor(
            description='seed of the search (a design is deterministic for a seed)'))
        self.declare_parameter('design_process', True, ParameterDescriptor(
            description='run each design in a child process (its own interpreter and core), not in '
                        "the node's worker thread"))
        self.declare_parameter('service_timeout', 10.0, _described(
            "wall s to wait for relay_pid's parameter and experiment services", 0.0, 3600.0))
        self.declare_parameter('autotune.settle_time', 0.0, _described(
            'sim s the loops get to settle after the experiment and after new gains (0: one step segment)',
            0.0, 1e6))
        self.declare_parameter('autotune.lead', 10.0, _described(
            'sim s from the setpoint change to the first verification step (covers the parameter '
            'call)', 0.0, 1e6))
        self.declare_parameter('autotune.improvement_min', 0.0, _described(
            'relative drop of the measured total IAE the new gains must show to be kept', 0.0, 1.0))
        self.declare_parameter('autotune.start_timeout', 600.0, _described(
            'wall s of start_experiment retries while relay_pid says the loops have not settled',
            0.0, 86400.0))
        self.declare_parameter('autotune.retry_period', 1.0, _described(
            'wall s between two start_experiment calls', 0.01, 3600.0))
        self.declare_parameter('autotune.model_timeout', 600.0, _described(
            'wall s from the accepted start_experiment to the model', 0.0, 86400.0))
        self.declare_parameter('autotune.stall_timeout', 10.0, _described(
            'wall s without a new state that fails a wait in sim time', 0.1, 3600.0))
        self.declare_parameter('autotune.rest_time', 0.0, _described(
            "sim s since this node last changed relay_pid's gains or setpoints before an autotune starts "
            "its experiment: the recorder's pre_window, so that a second autotune's record starts at rest", 0.0, 1e6))
        self.declare_parameter('autotune.prediction_tolerance', 0.5, _described(
            "the model must predict the old gains' measured IAE within this relative tolerance (measured / "
            'predicted in [1 / (1 + tol), 1 + tol]) for the new gains to be tried (0: no check)', 0.0, 1e6))
        self.declare_parameter('autotune.abort_deviation', 1.0, _described(
            "abort the new gains' verification, and restore the old gains at once, when an output "
            'leaves its predicted response by more than this many times its loop step (0: never)', 0.0, 1e6))
        self.declare_parameter('autotune.trial_lease', 10.0, _described(
            "wall s of the lease on relay_pid's trial.lease: every change of the autotune goes back by "
            'itself when this node stops renewing it (it died) (0: no lease, a dead tuner leaves its '
            'trial values)', 0.0, 3600.0))
        if self.get_parameter('structure').value not in ('pid', 'pi'):
            self.destroy_node()
            raise ValueError(f"structure must be 'pid' or 'pi'; got {self.get_parameter('structure').value!r}")

        self._models = None
        self._bands = (None, None)     # (models, their UncertaintyBands or the reason there are none)
        self._u_command = None
        self._busy = False
        self._worker = None
        self._closing = False
        self._calls_lock = threading.Lock()
        self._calls = set()           # designs running in child processes (ended on destroy)
        self._waiting_since = None
        self._pending = None            # (loops, steps) read, waiting for the worker
        self._client = AsyncParameterClient(self, self._relay_pid)
        # autotune: the worker's view of the graph, written by the executor's callbacks
        self._autotune_worker = None
        self._autotuning = False
        self._lock = threading.Lock()
        # Each callback that changes what the worker may wait for counts a generation and wakes
        # it: the waits take no CPU while nothing happens and react within one message.
        self._news = threading.Condition(self._lock)
        self._generation = 0
        self._model_count = 0
        self._sim_time = None           # stamp of the last state (s)
        self._state_at = None           # wall (monotonic) time it came
        self._y_latest = None           # the last state (t, y1, ..., yn)
        self._changed_at = None         # sim time of this node's last change to relay_pid
        self._experiment = ('', {}, 0)  # relay_pid's experiment_status: message, values, count
        self._fit_failures = (0, '')    # the identifier's failed fits: count, the last reason
        self._recording = None          # list of (publish_ns, receive_ns, topic, value) while verifying
        # the autotune's trial at relay_pid: its lease (s) while open, when it was last sent, and the
        # reason relay_pid gave when a renewal was refused; the lock orders every request that
        # carries trial.lease, so that a renewal never follows the call that closed the trial
        self._trial_lock = threading.Lock()
        self._trial = None
        self._trial_sent = 0.0
        self._trial_lost = ''

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._result_pub = self.create_publisher(String, 'tuning_result', latched)
        self._status_pub = self.create_publisher(DiagnosticArray, 'tuning_status', latched)
        self._model_sub = self.create_subscription(ParameterEvent, 'model', self._on_model, latched)
        samples = QoSProfile(depth=SAMPLE_QUEUE, reliability=ReliabilityPolicy.RELIABLE)
        self._command_sub = self.create_subscription(Float64MultiArray, 'command', self._on_command, samples)
        self._state_sub = self.create_subscription(JointState, 'state', self._on_state, samples)
        self._experiment_sub = self.create_subscription(DiagnosticArray, 'experiment_status',
                                                        self._on_experiment, latched)
        self._identification_sub = self.create_subscription(DiagnosticArray, 'identification_status',
                                                            self._on_identification, latched)
        self._tune_srv = self.create_service(Trigger, 'tune', self._on_tune, qos_profile=SERVICE_QOS)
        self._autotune_srv = self.create_service(Trigger, 'autotune', self._on_autotune,
                                                 qos_profile=SERVICE_QOS)
        self._start_client = self.create_client(Trigger, 'start_experiment')
        self._stop_client = self.create_client(Trigger, 'stop_experiment')
        self._done = HandBack(self, self._on_design_done)     # the design, back in the executor
        self._wait_timer = self.create_timer(0.1, self._poll_services)
        self._wait_timer.cancel()
        # wall time: the lease is about this process being alive, whatever the sim clock does
        self._trial_timer = self.create_timer(0.25, self._renew_trial, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status('idle')

    # ------------------------------------------------------------------ inputs
    def _strangers_on_model(self):
        """Publishers of ``model`` other than ``model_source`` (full names), as discovery reports them."""
        source = self._model_source if self._model_source.startswith('/') else \
            f'{self.get_namespace().rstrip("/")}/{self._model_source}'
        names = {f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                 for i in self.get_publishers_info_by_topic(self._model_sub.topic_name)}
        return sorted(names - {source})

    def _on_model(self, msg):
        strangers = self._strangers_on_model()
        if strangers:
            # Without DDS security a node name proves little, but a model from a node that is
            # not the configured identifier is not designed on, nor applied.
            self.get_logger().warning(
                f'model dropped: {", ".join(strangers)} publish(es) {self._model_sub.topic_name}; '
                f'expected only {self._model_source} (model_source)', throttle_duration_sec=5.0)
            return
        values = messages.model_event_values(msg)
        try:
            models = core_messages.models_from_values(values)
        except ValueError as exc:
            self.get_logger().warning(f'model dropped: {exc}', throttle_duration_sec=5.0)
            return
        # n loops from the element names (g11 .. gnn); whether relay_pid runs n loops is checked
        # when the loops are read for a design (the model names none of relay_pid's parameters)
        try:
            bands = tuning.UncertaintyBands.from_values(values)
        except ValueError as exc:
            bands = f'the model\'s uncertainty bands cannot be read: {exc}'
        with self._lock:
            self._bands = (models, bands)
        self._models = models
        with self._lock:
            self._model_count += 1
            self._announce()
        self.get_logger().info('model received:\n' + '\n'.join(
            models[g].format(g) for g in tuning.element_names(tuning.model_size(models))))
        if self._autotuning:
            return          # the autotune designs on it, and verifies the design on the plant
        if self.get_parameter('auto').value:
            if values.get('ok', True) is False:
                # The identifier says this model must not be used: no design (nor gains) from it
                # without a measurement; the autotune, which verifies on the plant, still may.
                self.get_logger().warning(
                    'model not designed on: the identifier marks it not ok ('
                    + '; '.join(values.get('reasons', []) or ['no reason given']) + ')')
                return
            self._start('model')

    def _on_command(self, msg, info):
        try:
            u = pairing.command_sample(msg, None)      # n loops: any count, checked where it is used
        except pairing.BadMessageError:
            return
        self._u_command = u
        self._keep(pairing.COMMAND, u, info)

    def _on_state(self, msg, info):
        try:
            sample = pairing.state_sample(msg, None)
        except pairing.BadMessageError:
            return
        with self._lock:
            self._sim_time = sample[0]
            self._state_at = time.monotonic()
            self._y_latest = sample
            self._announce()
        self._keep(pairing.STATE, sample, info)

    def _keep(self, topic, value, info):
        with self._lock:
            if self._recording is not None:
                self._recording.append((int(info.get('source_timestamp') or 0),
                                        int(info.get('received_timestamp') or time.time_ns()), topic, value))

    def _on_experiment(self, msg):
        status = pairing.relay_status(msg)
        if status is not None:
            with self._lock:
                self._experiment = (*status, self._experiment[2] + 1)
                self._announce()

    def _on_identification(self, msg):
        for status in msg.status:
            if status.name == 'identification' and status.message == 'failed':
                reason = {kv.key: kv.value for kv in status.values}.get('reason', '')
                with self._lock:
                    self._fit_failures = (self._fit_failures[0] + 1, reason)
                    self._announce()

    def _on_tune(self, request, response):
        response.success = False
        if self._models is None:
            response.message = 'no model received yet: nothing to tune on'
        elif self._autotuning:
            response.message = 'an autotune is running; call again when tuning_status says how it ended'
        elif self._busy:
            response.message = 'a design is running; call again when tuning_status says applied, kept or failed'
        else:
            self._start('service')
            response.success = True
            response.message = 'designing on the last model; the result comes on tuning_result and tuning_status'
        return response

    # ------------------------------------------------------------------ sequence
    def _start(self, trigger):
        if self._busy:
            self.get_logger().info(f'a design is running: the {trigger} waits for it')
            return
        self._busy = True
        self._design_trigger = trigger         # what started this design (model or service)
        self._waiting_since = time.monotonic()
        self._publish_status('designing', f'reading the loops from {self._relay_pid}')
        self._wait_timer.reset()
        self._poll_services()

    def _poll_services(self):
        if not self._busy or self._pending is not None:
            self._wait_timer.cancel()
            return
        if self._client.services_are_ready():
            self._wait_timer.cancel()
            models = self._models
            names = [LOOPS_PARAMETER] + read_names(tuning.model_size(models))
            future = self._client.get_parameters(names)
            future.add_done_callback(lambda f, r=(names, models): self._on_loops(f, *r))
            self._pending = 'reading'
            return
        if time.monotonic() - self._waiting_since > self.get_parameter('service_timeout').value:
            self._wait_timer.cancel()
            self._finish_failed(f'the parameter services of {self._relay_pid} are not available')

    def _on_loops(self, future, names, models):
        try:
            response = future.result()
            values = {name: parameter_value_to_python(v) for name, v in zip(names, response.values)}
            mismatch = self._loops_mismatch(models, values)
            if mismatch is None:
                loops, steps = loops_from_parameters(values, self._u_operating(values['pairing']))
                options = self._options(steps)
        except Exception as exc:  # noqa: B902 - report any bad answer, keep the node
            self._pending = None
            self._finish_failed(f'cannot read the loops from {self._relay_pid}: {exc}')
            return
        if mismatch is not None:
            self._pending = None
            self._finish_failed(f'not designed: {mismatch}')
            return
        self._pending = (loops, options)
        self._worker = threading.Thread(target=self._design, args=(models, loops, options),
                                        name='tuner-design', daemon=True)
        self._worker.start()

    def _loops_mismatch(self, models, values):
        """Why ``models`` do not fit relay_pid's loops (``loops`` in ``values``; absent: 2); None if they do."""
        running = values.get(LOOPS_PARAMETER)
        return loops_mismatch(tuning.model_size(models), 2 if running is None else int(running), self._relay_pid)

    def _u_operating(self, pairing_values):
        """The last command's input of each loop by relay_pid's ``pairing``; None without a command of n inputs."""
        p = [int(v) for v in pairing_values or ()]
        u = self._u_command
        if u is None or len(p) != 2 * len(u):
            return None
        return tuple(u[p[2 * i + 1]] for i in range(len(u)))

    def _options(self, steps):
        given = list(self.get_parameter('steps').value or [])
        n = len(steps)
        if given and len(given) != n:
            count = 'two' if n == 2 else f'{n}'
            raise ValueError(f'steps must be {count} step sizes (by loop) or empty; got {given!r}')
        amplitudes = tuple(given) if given else steps
        segment = self.get_parameter('segment').value
        saturation = self.get_parameter('saturation_max').value
        return tuning.DesignOptions(
            ms_max=self.get_parameter('ms_max').value, overshoot_max=self.get_parameter('overshoot_max').value,
            saturation_max=saturation or None, structure=self.get_parameter('structure').value,
            setpoint_weights=self.get_parameter('setpoint_weights').value,
            steps=tuning.StepSequence(amplitudes, segment) if segment else None, amplitudes=amplitudes,
            maxiter=self.get_parameter('maxiter').value, seed=self.get_parameter('seed').value,
            robust=self.get_parameter('robust').value)

    def _bands_of(self, models, options):
        """The uncertainty bands that came with ``models`` for a robust design (None otherwise); raise without."""
        if not options.robust:
            return None
        with self._lock:
            of, bands = self._bands
        if of is not models:
            raise ValueError('robust is true but the uncertainty bands of this model were not kept')
        if isinstance(bands, str):
            raise ValueError(f'robust is true but {bands}')
        return bands

    def _run_design(self, models, loops, options):
        """:func:`tuning.design` in a child process (``design_process``) or in this thread."""
        bands = self._bands_of(models, options)
        if not self.get_parameter('design_process').value:
            return tuning.design(models, loops, options, bands=bands)
        call = ProcessCall(tuning.design, models, loops, options, bands=bands)
        with self._calls_lock:
            self._calls.add(call)
        if self._closing:
            call.terminate()
        try:
            return call.result()
        finally:
            with self._calls_lock:
                self._calls.discard(call)

    def _design(self, models, loops, options):
        """Worker thread: the design; the outcome goes back to the executor."""
        try:
            outcome = self._run_design(models, loops, options)
        except Exception as exc:  # noqa: B902 - a failed design must never kill the node
            outcome = f'{type(exc).__name__}: {exc}'
        self._done.put(outcome)

    def _on_design_done(self, outcome):
        if self._closing:
            return
        self._pending = None
        self._worker = None
        if isinstance(outcome, str):
            self._finish_failed(f'the design failed: {outcome}')
            return
        self.get_logger().info(self._summary(outcome))
        if not outcome.ok:
            self._finish(outcome, False, 'not applied: ' + '; '.join(outcome.reasons))
        elif not self.get_parameter('apply').value:
            self._finish(outcome, False, 'not applied: the apply parameter is false')
        else:
            params = core_messages.relay_pid_values(outcome.pids)
            future = self._client.set_parameters([Parameter(k, value=v) for k, v in params.items()])
            future.add_done_callback(lambda f, r=outcome: self._on_applied(f, r))

    def _on_applied(self, future, result):
        try:
            answers = future.result().results
            refused = [a.reason for a in answers if not a.successful]
        except Exception as exc:  # noqa: B902
            refused = [str(exc)]
        if refused:
            self._finish(result, False, f'{self._relay_pid} refused the gains: ' + '; '.join(refused))
        else:
            self._finish(result, True, f'applied to {self._relay_pid}')

    def _finish(self, result, applied, reason):
        out = result.to_dict()
        out['applied'] = applied
        out['applied_reason'] = reason
        self._result_pub.publish(String(data=json.dumps(out)))
        self._busy = False
        state = 'applied' if applied else 'kept'
        self._publish_status(state, reason)
        # one call site per severity: rclpy refuses a call site whose severity changes
        if applied:
            self.get_logger().info(f'tuning {state}: {reason}')
        else:
            self.get_logger().warning(f'tuning {state}: {reason}')

    def _finish_failed(self, reason):
        self._busy = False
        self._publish_status('failed', reason)
        self.get_logger().error(f'tuning failed: {reason}')

    # ------------------------------------------------------------------ autotune
    def _on_autotune(self, request, response):
        response.success = False
        if self._autotuning:
            response.message = 'an autotune is running; its result comes on tuning_result and tuning_status'
        elif self._busy:
            response.message = 'a design is running; call again when tuning_status says applied, kept or failed'
        else:
            # the worker first, then the flag: a previous sequence's last line checks the worker
            self._autotune_worker = threading.Thread(target=self._autotune, name='tuner-autotune', daemon=True)
            self._autotuning = True
            self._autotune_worker.start()
            response.success = True
            response.message = ('started: experiment, model, design, verification of the old and the new gains; '
                                'progress on tuning_status, the result on tuning_result')
        return response

    def _autotune(self):
        """Worker thread: the whole sequence; every wait is bounded and gives up when the node closes."""
        started = time.monotonic()
        self._old_pids = None           # set once new gains went to relay_pid
        self._trial_lost = ''
        try:
            self._autotune_sequence(started)
        except _Closing:
            pass
        except _Failed as exc:
            self._autotune_failed(str(exc))
        except Exception as exc:  # noqa: B902 - a failed autotune must never kill the node
            self._autotune_failed(f'{type(exc).__name__}: {exc}')
        finally:
            # The result is out before this line runs, and a client may have started the next
            # autotune meanwhile (measured): only this sequence's own flag may be cleared here.
            if self._autotune_worker is threading.current_thread():
                self._autotuning = False

    def _restore_old_gains(self):
        self._set(core_messages.relay_pid_values(self._old_pids), 'restoring the old gains')
        self._old_pids = None

    def _autotune_failed(self, reason):
        if self._old_pids is not None and not self._closing:
            try:
                self._restore_old_gains()
                reason += '; old gains restored'
            except (_Failed, _Closing) as exc:
                reason += f'; the old gains could not be restored: {exc}'
        self._end_trial(keep=False)
        self._autotuning = False
        if not self._closing:
            self._publish_status('failed', 'autotune: ' + reason)
            self.get_logger().error(f'autotune failed: {reason}')

    def _stage(self, text):
        if self._closing:
            raise _Closing()
        self._publish_status('autotuning', text)
        self.get_logger().info(f'autotune: {text}')

    def _announce(self):
        """Wake the autotune's waits (called with ``self._lock`` held, by the callback that changed something)."""
        self._generation += 1
        self._news.notify_all()

    def _generation_now(self):
        with self._lock:
            return self._generation

    def _wait_for_news(self, seen, timeout):
        """Block until a callback announces a change after generation ``seen``, at most ``timeout`` s."""
        with self._lock:
            self._news.wait_for(lambda: self._generation != seen, max(0.0, timeout))

    def _wait(self, predicate, timeout, what, recheck=NEWS_RECHECK):
        """
        Wait until ``predicate()`` is true (return its value); fail after ``timeout`` s.

        The predicate is looked at again on every announced change, and every ``recheck`` s
        for conditions no callback announces (a service appearing in the graph).
        """
        end = time.monotonic() + timeout
        while True:
            if self._closing:
                raise _Closing()
            seen = self._generation_now()
            value = predicate()
            if value:
                return value
            remaining = end - time.monotonic()
            if remaining <= 0:
                raise _Failed(f'{what} within {timeout:g} s')
            self._wait_for_news(seen, min(remaining, recheck))

    def _now(self):
        with self._lock:
            return self._sim_time, self._state_at

    def _wait_sim(self, t_target, what, guard=None):
        """
        Wait until a state stamped t_target or later came; fail when states stop coming.

        ``guard(sample)``, called on the newest state ``(t, y1, ..., yn)`` at each poll, returns None or
        the reason to abort (:class:`_Aborted`).
        """
        stall = self.get_parameter('autotune.stall_timeout').value
        while True:
            if self._closing:
                raise _Closing()
            seen = self._generation_now()
            if self._trial_lost:
                raise _Failed(f'relay_pid ended the trial: {self._trial_lost}')
            if guard is not None:
                with self._lock:
                    sample = self._y_latest
                reason = guard(sample) if sample is not None else None
                if reason:
                    raise _Aborted(reason)
            t, at = self._now()
            if t is not None and t >= t_target - 1e-9:
                return t
            quiet = time.monotonic() - at if at is not None else math.inf
            if at is None or quiet > stall:
                raise _Failed(f'no state for {stall:g} s while waiting for {what} (sim t = {t}, waiting for '
                              f'{t_target:g} s)')
            # the guard sees every state: each one wakes this wait
            self._wait_for_news(seen, min(stall - quiet, NEWS_RECHECK))

    def _result(self, future, timeout, what):
        event = threading.Event()
        future.add_done_callback(lambda _f: event.set())
        end = time.monotonic() + timeout
        while not event.wait(0.05):
            if self._closing:
                raise _Closing()
            if time.monotonic() > end:
                raise _Failed(f'{what}: no answer within {timeout:g} s')
        return future.result()

    def _trigger(self, client, what):
        timeout = self.get_parameter('service_timeout').value
        self._wait(client.service_is_ready, timeout, f'{what}: the service {client.srv_name} is not available',
                   recheck=GRAPH_RECHECK)
        return self._result(client.call_async(Trigger.Request()), timeout, what)

    def _get(self, names):
        timeout = self.get_parameter('service_timeout').value
        self._wait(self._client.services_are_ready, timeout,
                   f'the parameter services of {self._relay_pid} are not available', recheck=GRAPH_RECHECK)
        response = self._result(self._client.get_parameters(names), timeout, f'get_parameters of {self._relay_pid}')
        if len(response.values) != len(names):
            raise _Failed(f'{self._relay_pid} answered {len(response.values)} of {len(names)} parameters')
        return {n: parameter_value_to_python(v) for n, v in zip(names, response.values)}

    def _set(self, values, what):
        """
        Set relay_pid's parameters in one atomic call (all or none); raise _Failed when refused.

        With ``autotune.trial_lease`` the call carries ``trial.lease``: the first opens the trial
        at relay_pid (the values before it are remembered there), the others renew it.
        """
        if self._trial_lost:
            raise _Failed(f'relay_pid ended the trial: {self._trial_lost}')
        lease = self.get_parameter('autotune.trial_lease').value
        params = [Parameter(k, value=v) for k, v in values.items()]
        timeout = self.get_parameter('service_timeout').value
        with self._trial_lock:
            if lease > 0.0:
                params.append(Parameter(LEASE_PARAMETER, value=float(lease)))
                self._trial, self._trial_sent = float(lease), time.monotonic()
            future = self._client.set_parameters_atomically(params)
        response = self._result(future, timeout, what)
        self._changed_at = self._now()[0]
        if not response.result.successful:
            raise _Failed(f'{what}: {self._relay_pid} refused: {response.result.reason}')

    def _renew_trial(self):
        """Timer: renew the open trial's lease four times per lease (a request, no wait)."""
        with self._trial_lock:
            if self._trial is None or time.monotonic() - self._trial_sent < self._trial / 4.0:
                return
            self._trial_sent = time.monotonic()
            future = self._client.set_parameters_atomically([Parameter(LEASE_PARAMETER, value=self._trial)])
        future.add_done_callback(self._on_renewed)

    def _on_renewed(self, future):
        try:
            result = future.result().result
        except Exception as exc:  # noqa: B902 - a lost answer: the next renewal tries again
            self.get_logger().warning(f'trial lease renewal at {self._relay_pid} got no answer: {exc}')
            return
        if not result.successful:
            with self._lock:
                self._trial_lost = result.reason
                self._announce()
            self.get_logger().error(f'trial lease renewal refused by {self._relay_pid}: {result.reason}')

    def _end_trial(self, keep):
        """
        Close the autotune's trial at relay_pid: keep the values (``trial.lease`` 0), or set the lease to
        a millisecond so that relay_pid puts back every value from before the trial at once.
        """
        with self._trial_lock:
            lease, self._trial = self._trial, None
            if lease is None or self._closing:
                return
            future = self._client.set_parameters_atomically(
                [Parameter(LEASE_PARAMETER, value=0.0 if keep else TRIAL_ABORT_LEASE)])
        what = 'closing the trial' if keep else 'ending the trial (relay_pid sets back the values from before it)'
        try:
            response = self._result(future, self.get_parameter('service_timeout').value, what)
        except (_Failed, _Closing) as exc:
            self.get_logger().warning(f'{what}: {exc}; the lease runs out within {lease:g} s')
            return
        if not response.result.successful:
            self.get_logger().warning(f'{what}: {self._relay_pid} refused: {response.result.reason}')

    def _start_experiment(self):
        rest = self.get_parameter('autotune.rest_time').value
        if rest and self._changed_at is not None:
            self._stage(f'{rest:g} s of rest after the last change (sim t = {self._changed_at:g} s)')
            self._wait_sim(self._changed_at + rest, 'the loops to rest before the experiment')
        timeout = self.get_parameter('autotune.start_timeout').value
        end = time.monotonic() + timeout
        while True:
            with self._lock:
                counts = (self._model_count, self._experiment[2], self._fit_failures[0])
            answer = self._trigger(self._start_client, 'start_experiment')
            if answer.success:
                return counts
            if 'not settled' not in answer.message:
                raise _Failed(f'start_experiment refused: {answer.message}')
            if time.monotonic() > end:
                raise _Failed(f'the loops did not settle within {timeout:g} s: {answer.message}')
            self._stage(f'waiting for the loops to settle: {answer.message}')
            pause = time.monotonic() + self.get_parameter('autotune.retry_period').value
            while time.monotonic() < pause:
                if self._closing:
                    raise _Closing()
                with self._lock:
                    # only closing ends the pause early (destroy_node announces it)
                    self._news.wait(max(0.0, pause - time.monotonic()))

    def _new_model(self, counts):
        """The model that came after the call, None while none did; fail when the experiment aborted."""
        with self._lock:
            if self._model_count > counts[0]:
                return self._models
            message, values, count = self._experiment
            failures, reason = self._fit_failures
        if message == 'aborted' and count > counts[1]:       # not an abort from before the call
            raise _Failed(f"the experiment was aborted: {values.get('reason', '')}")
        if failures > counts[2]:
            raise _Failed(f'the identification of the experiment failed: {reason}')
        return None

    def _autotune_sequence(self, started):
        self._stage(f'start_experiment of {self._relay_pid}')
        counts = self._start_experiment()
        t_call = self._now()[0]
        self._stage('experiment running; waiting for the model')
        models = self._wait(lambda: self._new_model(counts), self.get_parameter('autotune.model_timeout').value,
                            'no model after the experiment')
        with self._lock:
            running = self._experiment[0] == 'running'
        if running:
            self._trigger(self._stop_client, 'stop_experiment')
        n = tuning.model_size(models)
        values = self._get([LOOPS_PARAMETER] + read_names(n) + setpoint_names(n))
        mismatch = self._loops_mismatch(models, values)
        if mismatch is not None:
            raise _Failed(f'the model of the experiment cannot be designed on: {mismatch}')
        loops, amplitudes = loops_from_parameters(values)
        options = self._options(amplitudes)
        steps = options.step_sequence(models, loops.pairing)
        settle = self.get_parameter('autotune.settle_time').value or steps.segment
        t = self._now()[0]
        self._stage(f'model in; {settle:g} s for the loops to settle')
        self._wait_sim(t + settle, 'the loops to settle after the experiment')
        loops, amplitudes = loops_from_parameters(values, self._u_operating(values['pairing']))
        self._stage('designing on the new model')
        result = self._run_design(models, loops, options)
        if self._closing:
            raise _Closing()
        self.get_logger().info(self._summary(result))
        report = {'t_experiment': t_call, 'ms_max': list(options.ms_limits),
                  'old': {'pids': [p.as_dict() for p in loops.pids], 'predicted': _measured(result.old.performance),
                          'ms': list(result.old.robustness.ms)},
                  'new': {'pids': [p.as_dict() for p in result.pids], 'predicted': _measured(result.new.performance),
                          'ms': list(result.new.robustness.ms)}}
        for key, ev in (('old', result.old), ('new', result.new)):
            if ev.worst_case is not None:
                report[key]['worst_case_ms'] = ev.worst_case.to_dict()['ms']
            if ev.iae_interval is not None:
                report[key]['predicted']['iae_interval'] = ev.iae_interval.to_dict()
        decision = decisions.after_design(result.ok, result.reasons)
        if decision is not None:
            return self._autotune_done(result, report, decision, started)
        self._stage('verifying the old gains')
        old = self._verify(loops, steps, values)
        report['old']['measured'] = _measured(old)
        predicted = report['old']['predicted']['iae_total']
        report['old']['ratio'] = decisions.prediction_ratio(old.iae_total, predicted)
        decision = decisions.after_old_verification(old.iae_total, predicted,
                                                    self.get_parameter('autotune.prediction_tolerance').value)
        if decision is not None:
            return self._autotune_done(result, report, decision, started)
        self._stage('applying the new gains')
        self._old_pids = loops.pids
        self._set(core_messages.relay_pid_values(result.pids), 'applying the new gains')
        self._wait_sim(self._now()[0] + settle, 'the loops to settle on the new gains')
        self._stage('verifying the new gains')
        try:
            new = self._verify(loops, steps, values, predicted=result.new.response)
        except _Aborted as exc:
            self._restore_old_gains()
            return self._autotune_done(result, report, decisions.after_aborted_verification(str(exc)), started)
        report['new']['measured'] = _measured(new)
        report['new']['ratio'] = decisions.prediction_ratio(new.iae_total, report['new']['predicted']['iae_total'])
        decision = decisions.after_new_verification(
            new.iae_total, new.finite, old.iae_total, self.get_parameter('autotune.improvement_min').value,
            max(result.new.robustness.ms), self.get_parameter('ms_max').value,
            predicted=report['new']['predicted']['iae_total'],
            tolerance=self.get_parameter('autotune.prediction_tolerance').value)
        if decision.restored:
            self._restore_old_gains()
        return self._autotune_done(result, report, decision, started)

    def _verify(self, loops, steps, values, predicted=None):
        """
        Run the step sequence from the present setpoints and score it; relay_pid's setpoints go back.

        ``predicted`` (a :class:`tuning.ClosedLoopResponse` of the sequence, loop order, deviations)
        arms the guard of ``autotune.abort_deviation``: the run stops as soon as an output is
        further from its prediction than that many times its loop's step.
        """
        h = loops.sample_time
        indices = steps.indices(h)
        k1, n = indices[0], indices[-1]
        t_now = self._now()[0]
        lead = max(self.get_parameter('autotune.lead').value, 2.0 * h)
        t_first = t_now + math.ceil(lead / h + k1) * h
        r0 = current_setpoints(values, t_first)
        change = verification_parameters(r0, steps, h, t_first)
        restore = {k: values[k] for k in change}
        with self._lock:
            self._recording = []
        try:
            self._set(change, 'the verification setpoints')
            try:
                t_seen = self._now()[0]
                if t_seen >= t_first - 2.0 * h:
                    raise _Failed(f'the first step (t = {t_first:g} s) came before relay_pid took the setpoints '
                                  f'(sim t = {t_seen:g} s); raise autotune.lead')
                t_last = t_first + (n - k1 - 1) * h
                guard = self._deviation_guard(loops, steps, predicted, r0, t_first - k1 * h) \
                    if predicted is not None else None
                # two samples more: by then the command of the last one is in, as a rule
                self._wait_sim(t_last + 2.0 * h, 'the end of the verification', guard)
                samples = self._record(t_first - (k1 + 0.5) * h, n, h, loops.n)
            finally:
                self._set(restore, 'restoring the setpoints')
        finally:
            with self._lock:
                self._recording = None
        t, u, y = samples
        u_op = tuple(float(u[a, k1 - 1]) for _, a in loops.pairing)
        record_loops = tuning.LoopSettings(h, loops.pids, loops.pairing, loops.u_limits, loops.anti_windup, u_op)
        return tuning.performance_from_record(t, y, u, record_loops, steps, t_first)

    def _deviation_guard(self, loops, steps, predicted, r0, t_zero):
        """The guard of :meth:`_wait_sim` for a verification whose sample k is at ``t_zero + k h``."""
        factor = self.get_parameter('autotune.abort_deviation').value
        if not factor:
            return None
        h = loops.sample_time
        y_pred = np.asarray(predicted.y)
        outputs = [m for m, _ in loops.pairing]
        bound = [factor * abs(a) for a in steps.amplitudes]

        def guard(sample):
            k = int(round((sample[0] - t_zero) / h))
            if k < 0 or k >= y_pred.shape[-1] or len(sample) != 1 + loops.n:     # not of these loops
                return None
            for i, m in enumerate(outputs):
                off = sample[1 + m] - r0[i] - y_pred[i, k]     # r0 by loop, y_pred in loop order
                if abs(off) > bound[i]:
                    return (f'at t = {sample[0]:g} s, y{m + 1} = {sample[1 + m]:.4g} is {off:+.3g} from its predicted '
                            f'response (more than autotune.abort_deviation = {factor:g} times loop {i + 1}\'s step, '
                            f'{bound[i]:.3g})')
            return None
        return guard

    def _record(self, t_start, n, h, channels=2):
        """The n paired samples of ``channels`` loops from t_start once all are in (a command may be on its way)."""
        timeout = self.get_parameter('autotune.stall_timeout').value
        end = time.monotonic() + timeout
        while True:
            samples = self._paired(t_start, n, h, channels)
            if samples is not None:
                return samples
            if self._closing:
                raise _Closing()
            if time.monotonic() > end:
                with self._lock:
                    events = list(self._recording or ())
                kept = {topic: sum(1 for e in events
                                   if e[2] == topic and (topic != pairing.STATE or e[3][0] >= t_start))
                        for topic in (pairing.STATE, pairing.COMMAND)}
                raise _Failed(f'the verification record is incomplete after {timeout:g} s: '
                              f'{kept[pairing.STATE]} states from t = {t_start + 0.5 * h:g} s and '
                              f'{kept[pairing.COMMAND]} commands in all, {n} samples needed '
                              '(the tuner missed messages)')
            time.sleep(0.05)       # pairing the whole record takes a while: leave the executor the time

    def _paired(self, t_start, n, h, channels=2):
        """(t, u, y) of n paired samples from t_start, or None while they are not all in."""
        with self._lock:
            events = list(self._recording or ())
        # the states and commands of the loops' length only (a stray message of another plant is skipped)
        events = [e for e in events if pairing.sample_channels(e[2], e[3]) == channels]
        samples = pairing.pair_samples(pairing.pairing_order(events), channels)
        t = samples.t
        first = int(np.searchsorted(t, t_start))
        if t.size - first < n:
            return None
        sel = slice(first, first + n)
        gaps = np.abs(np.diff(t[sel]) - h) > 0.25 * h
        if np.any(gaps) or abs(t[first] - t_start - 0.5 * h) > 0.25 * h:
            raise _Failed(f'the verification record has gaps (samples missed near t = {t[sel][1:][gaps][:3]})')
        return t[sel], samples.u[sel].T, samples.y[sel].T

    def _autotune_done(self, result, report, decision, started):
        self._end_trial(keep=True)
        kept, restored, reason, state = decision.kept, decision.restored, decision.reason, decision.state
        out = result.to_dict()
        out['applied'] = kept
        out['applied_reason'] = reason
        report.update(kept=kept, restored=restored, reason=reason, sim_end=self._now()[0],
                      elapsed_s=time.monotonic() - started, steps=result.steps.to_dict())
        out['autotune'] = report
        self._autotuning = False        # a client that sees the end may call again at once
        self._result_pub.publish(String(data=json.dumps(out)))
        self._publish_status(state, 'autotune: ' + reason)

        def iae(key, kind):
            v = report[key].get(kind)
            return 'n/a' if v is None else f"{v['iae_total']:.4g}"
        spread = report['new']['predicted'].get('iae_interval')
        band = '' if spread is None else (f' (band {_interval_text(spread["total_low"], spread["total_high"])})')
        line = (f'autotune {state}: IAE old {iae("old", "measured")} measured / {iae("old", "predicted")} predicted, '
                f'new {iae("new", "measured")} / {iae("new", "predicted")}{band}, Ms {max(report["new"]["ms"]):.3f}; '
                f'{reason} ({report["elapsed_s"]:.1f} s)')
        if kept:        # one call site per severity (above)
            self.get_logger().info(line)
        else:
            self.get_logger().warning(line)

    @staticmethod
    def _summary(result):
        def gains(ev):
            return ', '.join(f'({p.kp:.4g}, {p.ki:.4g}, {p.kd:.4g})' for p in ev.pids)

        def line(label, ev):
            ms = ' / '.join(f'{v:.3f}' for v in ev.robustness.ms)
            text = f'  {label} {gains(ev)}: Ms {ms}, IAE {ev.performance.iae_total:.4g}'
            if ev.iae_interval is not None:
                spread = ev.iae_interval
                text += f' (over the uncertainty band {_interval_text(spread.total_low, spread.total_high)})'
            if ev.worst_case is not None:
                text += ', worst-case Ms ' + ' / '.join(f'{v:.3f}' for v in ev.worst_case.ms)
            return text
        lines = [f'designed in {result.elapsed:.1f} s ({result.evaluations} evaluations):',
                 line('old', result.old), line('new', result.new)]
        if result.reference is not None:
            lines.append(f'  BLT {gains(result.reference)}: IAE {result.reference.performance.iae_total:.4g}')
        return '\n'.join(lines)

    def _publish_status(self, state, reason=''):
        level = {'idle': DiagnosticStatus.OK, 'designing': DiagnosticStatus.OK, 'applied': DiagnosticStatus.OK,
                 'autotuning': DiagnosticStatus.OK, 'kept': DiagnosticStatus.WARN,
                 'restored': DiagnosticStatus.WARN, 'failed': DiagnosticStatus.ERROR}[state]
        status = DiagnosticStatus(level=level, name=STATUS_NAME, message=state,
                                  hardware_id=self.get_fully_qualified_name(),
                                  values=[KeyValue(key='reason', value=reason)])
        self._status_pub.publish(DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()),
                                                 status=[status]))

    def destroy_node(self):
        """Destroy the node without waiting more than WORKER_JOIN_TIMEOUT for a running design."""
        self._closing = True
        if hasattr(self, '_news'):
            with self._lock:
                self._announce()
        with getattr(self, '_calls_lock', threading.Lock()):
            calls = list(getattr(self, '_calls', ()))
        for call in calls:
            call.terminate()
        for worker in (getattr(self, '_worker', None), getattr(self, '_autotune_worker', None)):
            if worker is not None and worker.is_alive():
                worker.join(timeout=WORKER_JOIN_TIMEOUT)
        return super().destroy_node()


def main(args=None):
    """Run the node until SIGINT, SIGTERM or an external shutdown; return the exit status."""
    from fracid_ros import executables
    return executables.run(TunerNode, 'tuner', args)


if __name__ == '__main__':
    sys.exit(main())
