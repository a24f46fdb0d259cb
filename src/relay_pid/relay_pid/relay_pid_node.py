"""
ROS 2 adapter of the n-loop relay-PID controller (:class:`relay_pid.control.DecentralisedRelayPid`;
:class:`relay_pid.control.TitoRelayPid` for the two loops of the default).

The control law, the relays and the experiment timing live in :mod:`relay_pid.control`; this
node only moves data between the graph and that object, and adds what a live rig needs around
it: the start/stop services, the experiment status, the settle check, and the safety aborts.

The number of loops n is the read-only parameter ``loops`` (default 2, 1 .. :data:`MAX_LOOPS`),
read before anything else is declared: it sets the parameter groups ``loop1`` ... ``loopN``
(:func:`parameter_table`), the length 2n of ``pairing``, and the lengths n below.

Interface (all names relative, so the node runs under a namespace):

* subscribes ``state`` (sensor_msgs/JointState, reliable, depth 10): ``position`` = [y1, y2]
  (n values [y1, ..., yN]), ``header.stamp`` = the time of the sample.  The stamp is the
  controller's clock.
* publishes ``command`` (std_msgs/Float64MultiArray, reliable, depth :data:`STREAM_HISTORY`,
  so that a reader that lost one gets it again): ``data`` = [u1, u2] ([u1, ..., uN]),
  the inputs after the limits; exactly one per accepted ``state`` (a lockstep simulator waits
  for it), plus one safe command when the watchdog trips.
* publishes ``experiment_status`` (diagnostic_msgs/DiagnosticArray, reliable, transient local,
  depth 1) on every change: ``status[0].name`` = ``relay_experiment``, ``message`` one of
  ``idle``, ``running``, ``done``, ``aborted``; see :meth:`RelayPidNode.status_values`.
* services ``start_experiment`` and ``stop_experiment`` (std_srvs/Trigger).
* parameters: ``loops``, then see :data:`PARAMETERS` (two loops) and :func:`parameter_table`
  (n loops), each with a descriptor; gains, setpoints, relay, settle and safety settings can be
  changed at run time through the standard parameter services.

A state with the wrong number of positions, NaN or Inf, a position beyond the loop's
``max_abs_output`` (no plausible reading: a corrupted sample), or a repeated stamp is dropped with
a throttled warning: no command is published for it, it does not feed the watchdog, and it never
reaches the controller's state.  A position beyond ``max_abs_output`` during an experiment also
aborts it, as any position outside the safe band does.

A tuner trying gains on the live loops sets them with ``trial.lease`` (:mod:`relay_pid.trial`):
the values every parameter had before the trial go back by themselves when the lease is not
renewed in time (the tuner died), and a renewal after that is refused with the reason.

The watchdog runs on the steady clock (wall time), whatever ``use_sim_time`` says: under sim
time, a simulator that dies stops ``/clock`` too, and a timer or an age measured on the node's
clock would then never trip.  Everything about the samples (t0, the settle check, the maximum
duration, the status stamps) stays in the stamps' time.
"""

from collections import deque
import math
import sys
import threading

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from relay_pid import executables
from relay_pid.control import _how_many
from relay_pid.control import _number
from relay_pid.control import ANTI_WINDUP_MODES
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import RelayPhase
from relay_pid.control import RelaySettings
from relay_pid.control import relay_pid_controller
from relay_pid.experiment import mixed_sinusoid
from relay_pid.experiment import step_setpoint
from relay_pid.trial import LEASE_PARAMETER
from relay_pid.trial import TrialLease
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

#: Depth of the ``command`` publisher's history: a reliable reader that lost a command (a frame
#: dropped on the network) gets it again only while the writer holds it, and a lockstep loop
#: publishes hundreds per second (trms_sim's ``state`` publisher has the same).
STREAM_HISTORY = 1000
#: Requests queued per service: the default 10 dropped 39 of 50 simultaneous calls, whose
#: callers then waited for ever.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)

__all__ = ['LOOPS_PARAMETER', 'MAX_LOOPS', 'MAX_RELAY_PHASES', 'PARAMETERS', 'PHASES_PARAMETER', 'RelayPidNode',
           'controller_from_parameters', 'default_parameters', 'loop_names', 'main', 'max_abs_outputs',
           'parameter_table', 'relay_phases_from_parameters']

#: The read-only parameter that sets the number of loops n; declared before every other one.
LOOPS_PARAMETER = 'loops'
#: The largest n: the loop groups are named loop1 .. loop9 (one digit in every message).
MAX_LOOPS = 9
#: The read-only parameter that sets the number of relay phases of an experiment (declared after
#: ``loops``): phase 1 is each loop's ``relay.*``, phases 2 .. P ``relay_phaseK.start`` and
#: ``loopN.relay.phaseK.*``.
PHASES_PARAMETER = 'relay_phases'
#: The most relay phases one experiment has.
MAX_RELAY_PHASES = 8
#: The loop groups of the default two loops (``loop_names(n)`` for n loops).
LOOPS = ('loop1', 'loop2')
#: A state stamped more than this many sample times after the last, or not after it, leaves the
#: stream: held until the next state tells a stray sample from a restarted source.
STAMP_JUMP_STEPS = 100
SETPOINT_KINDS = ('constant', 'step', 'mixed_sinusoid')
SETTLE_MODES = ('steady', 'error')
STATUS_NAME = 'relay_experiment'
INF = math.inf
#: Longest settle.time the 'error' settle check can look back over (sets the history kept).
MAX_SETTLE_TIME = 600.0
#: Derived max_abs_output: this many times the farther end of the loop's safe band.
PLAUSIBLE_FACTOR = 10.0
#: Derived max_abs_output of a loop whose safe band is unbounded.
PLAUSIBLE_UNBOUNDED = 1e6
#: Bound of the gains, the relay settings and u_bias.  The shipped gains are at most 5 and the
#: relays at most 0.3; beyond 1e3 a setting is a typo, not a design.
SETTING_LIMIT = 1e3

_DOUBLE = ParameterType.PARAMETER_DOUBLE
_INTEGER = ParameterType.PARAMETER_INTEGER
_BOOL = ParameterType.PARAMETER_BOOL
_STRING = ParameterType.PARAMETER_STRING
_INTEGER_ARRAY = ParameterType.PARAMETER_INTEGER_ARRAY
_DOUBLE_ARRAY = ParameterType.PARAMETER_DOUBLE_ARRAY


def _p(kind, default, description, lo=None, hi=None, read_only=False, constraints=''):
    return {'type': kind, 'default': default, 'description': description, 'range': (lo, hi),
            'read_only': read_only, 'constraints': constraints}


def _loop_parameters(loop, kp, relay_height, relay_sign, safe_band):
    n = loop[-1]
    return {
        f'{loop}.kp': _p(_DOUBLE, kp, f'proportional gain of loop {n} (any sign: negative for a '
                         'negative process gain); changed bumplessly at run time',
                         -SETTING_LIMIT, SETTING_LIMIT),
        f'{loop}.ki': _p(_DOUBLE, 0.0, f'integral gain of loop {n} [u/(e s)]; changed bumplessly',
                         -SETTING_LIMIT, SETTING_LIMIT),
        f'{loop}.kd': _p(_DOUBLE, 0.0, f'derivative gain of loop {n} [u s/e], filtered with '
                         'Tf = |kd/(kp n)|; changed bumplessly', -SETTING_LIMIT, SETTING_LIMIT),
        f'{loop}.b': _p(_DOUBLE, 1.0, f'setpoint weight of the proportional term of loop {n}',
                        0.0, 1.0),
        f'{loop}.c': _p(_DOUBLE, 0.0, f'setpoint weight of the derivative term of loop {n} '
                        '(0: derivative on the measurement)', 0.0, 1.0),
        f'{loop}.n': _p(_DOUBLE, 10.0, f'derivative filter divisor N of loop {n}', 0.1, 1000.0),
        f'{loop}.u_min': _p(_DOUBLE, -INF, f'lower limit of the input driven by loop {n} '
                            '(PID + relay)', -INF, INF, read_only=True),
        f'{loop}.u_max': _p(_DOUBLE, INF, f'upper limit of the input driven by loop {n}',
                            -INF, INF, read_only=True),
        f'{loop}.u_bias': _p(_DOUBLE, 0.0, f'PID output bias u0 of loop {n} (feedforward)',
                             -SETTING_LIMIT, SETTING_LIMIT, read_only=True),
        f'{loop}.setpoint': _p(_DOUBLE, 1.0, f'setpoint of the output measured by loop {n} '
                               "(kind 'constant'; the value after the step for 'step'); within "
                               f'+-{loop}.max_abs_output', -1e6, 1e6),
        f'{loop}.setpoint_before_step': _p(_DOUBLE, 0.0, f'setpoint of loop {n} before '
                                           "setpoint.step_time (kind 'step'); within "
                                           f'+-{loop}.max_abs_output', -1e6, 1e6),
        f'{loop}.step_delay': _p(_DOUBLE, 0.0, f'loop {n} steps its setpoint this long after '
                                 "setpoint.step_time (kind 'step') [s]", 0.0, 1e6),
        f'{loop}.probe_step.time': _p(_DOUBLE, 0.0, f'time of a second, small setpoint step of '
                                      f"loop {n} (kind 'step'; not before its first step) [s]",
                                      -1e9, 1e9),
        f'{loop}.probe_step.size': _p(_DOUBLE, 0.0, f'size of that probe step of loop {n} (0: '
                                      'none): excites the static gains at the operating point',
                                      -1e6, 1e6),
        f'{loop}.experiment_step.time': _p(_DOUBLE, 0.0, f'time of loop {n}\'s setpoint step of each '
                                           'experiment, s after start_experiment (the relays join after '
                                           'relay.delay)', 0.0, 1e6),
        f'{loop}.experiment_step.size': _p(_DOUBLE, 0.0, f'size of that step of loop {n} (0: none); it '
                                           'ends with the experiment, so every experiment\'s record holds '
                                           'its own steps', -1e6, 1e6),
        f'{loop}.relay.height': _p(_DOUBLE, relay_height, f'relay height d > 0 of loop {n} '
                                   '(not while an experiment runs); with finite input limits '
                                   'below half their span (u_max - u_min) / 2', 0.0,
                                   SETTING_LIMIT),
        f'{loop}.relay.hysteresis': _p(_DOUBLE, 0.0, f'relay hysteresis half-width of loop {n}',
                                       0.0, SETTING_LIMIT),
        f'{loop}.relay.bias': _p(_DOUBLE, 0.0, f'relay output bias of loop {n} (asymmetric '
                                 'relay: output bias +- height)', -SETTING_LIMIT, SETTING_LIMIT),
        f'{loop}.relay.sign': _p(_INTEGER, relay_sign, f'sign (+1/-1) of the process gain seen '
                                 f'by loop {n}', -1, 1),
        f'{loop}.relay.delay': _p(_DOUBLE, 0.0, f'switch-in delay of the relay of loop {n} '
                                  'after the experiment start [s]', 0.0, 1e6),
        f'{loop}.relay.dead_time': _p(_DOUBLE, 0.0, f'dead time between the relay decision of loop '
                                      f'{n} and its output [s]: moves the oscillation to a lower '
                                      'frequency, where the loop phase is -180 deg + w dead_time',
                                      0.0, 1e4),
        f'{loop}.settle_band': _p(_DOUBLE, 0.005, f'settle band of the error of loop {n} (see '
                                  'settle.mode)', 0.0, 1e6),
        f'{loop}.safe_min': _p(_DOUBLE, safe_band[0], f'lower end of the safe band of the output '
                               f'measured by loop {n}; leaving it aborts an experiment',
                               -INF, INF),
        f'{loop}.safe_max': _p(_DOUBLE, safe_band[1], f'upper end of the safe band of the output '
                               f'measured by loop {n}', -INF, INF),
        f'{loop}.max_abs_output': _p(_DOUBLE, 0.0, f'largest plausible |y| of the output measured '
                                     f'by loop {n}: a state beyond it is dropped (and aborts an '
                                     f'experiment); 0 = {PLAUSIBLE_FACTOR:g} x the farther end of '
                                     f'the safe band ({PLAUSIBLE_UNBOUNDED:g} if the band is '
                                     'unbounded)', 0.0, 1e12),
    }


#: The parameter ``relay_phases`` (see :data:`PHASES_PARAMETER`).
PHASES_SPEC = _p(_INTEGER, 1, 'number of relay phases of an experiment: phase 1 runs each loop with its '
                 'relay.* settings from t0, phase K (K = 2 .. P) from relay_phaseK.start seconds after t0 '
                 'with loopN.relay.phaseK.*; phases of other heights, hystereses and dead times put other '
                 'frequencies into the one record', 1, MAX_RELAY_PHASES, read_only=True)

#: The parameter ``loops`` (see :data:`LOOPS_PARAMETER`).
LOOPS_SPEC = _p(_INTEGER, 2, 'number of loops n (= plant inputs = plant outputs): sets the '
                'parameter groups loop1 ... loopN, the 2n values of pairing and the n values of '
                'state, command and safety.safe_command', 1, MAX_LOOPS, read_only=True)

#: Per-loop defaults (kp, relay height, relay sign, safe band) of loops 1 and 2: the G1 settings.
_SHIPPED_LOOPS = {'loop1': (1.0, 0.3, 1, (-1.0, 3.0)), 'loop2': (-0.1, 0.1, -1, (-2.0, 4.0))}
#: Per-loop defaults of loops 3 .. 9, neutral: kp 1, a relay of 0.1 for a positive process gain
#: and no safe band (the plant is not known; set them for it).
NEUTRAL_LOOP = (1.0, 0.1, 1, (-INF, INF))


def loop_names(loops=2):
    """The parameter groups of ``loops`` loops: ('loop1', ..., 'loopN')."""
    return tuple(f'loop{i + 1}' for i in range(_loop_count(loops)))


def _loop_count(loops):
    """``loops`` as an int in 1 .. MAX_LOOPS, or a ValueError naming it."""
    if isinstance(loops, bool) or not isinstance(loops, int) or not 1 <= loops <= MAX_LOOPS:
        raise ValueError(f'{LOOPS_PARAMETER} must be an integer from 1 to {MAX_LOOPS}, got {loops!r}')
    return loops


def _vector(symbol, loops):
    """'[u1, u2]', '[y1, y2, y3]': the n values of a message, for its description."""
    return '[' + ', '.join(f'{symbol}{i + 1}' for i in range(loops)) + ']'


def _index_set(loops):
    """{0, 1, 2}: the indices 0 .. n-1 as a set, for a description."""
    return '{' + ', '.join(str(i) for i in range(loops)) + '}'


def _phase_parameters(loops, phases):
    """The parameters of relay phases 2 .. ``phases`` (phase 1 is each loop's ``relay.*``)."""
    table = {}
    for k in range(2, _phase_count(phases) + 1):
        table[f'relay_phase{k}.start'] = _p(_DOUBLE, 60.0 * (k - 1), f'start of relay phase {k}, '
                                            's after t0 (increasing from phase to phase)', 0.0, 1e6)
        for loop in loop_names(loops):
            n = loop[4:]
            table.update({
                f'{loop}.relay.phase{k}.height': _p(_DOUBLE, 0.0, f'relay height of loop {n} in phase {k} '
                                                    f'(0: {loop}.relay.height)', 0.0, SETTING_LIMIT),
                f'{loop}.relay.phase{k}.hysteresis': _p(_DOUBLE, 0.0, f'relay hysteresis of loop {n} '
                                                        f'in phase {k}', 0.0, SETTING_LIMIT),
                f'{loop}.relay.phase{k}.bias': _p(_DOUBLE, 0.0, f'relay output bias of loop {n} in '
                                                  f'phase {k}', -SETTING_LIMIT, SETTING_LIMIT),
                f'{loop}.relay.phase{k}.dead_time': _p(_DOUBLE, 0.0, f'relay dead time of loop {n} in '
                                                       f'phase {k} [s]', 0.0, 1e4),
            })
    return table


def _phase_count(phases):
    """``relay_phases`` as an int in 1 .. MAX_RELAY_PHASES, or a ValueError naming it."""
    if isinstance(phases, bool) or not isinstance(phases, int) or not 1 <= phases <= MAX_RELAY_PHASES:
        raise ValueError(f'{PHASES_PARAMETER} must be an integer from 1 to {MAX_RELAY_PHASES}, got {phases!r}')
    return phases


def parameter_table(loops=2, phases=1):
    """
    Every parameter declared after ``loops`` for n = ``loops`` loops (n in 1 .. MAX_LOOPS), and
    after ``relay_phases`` for ``phases`` relay phases (1 .. MAX_RELAY_PHASES; their parameters
    only for phases > 1).

    name -> type, default, description, (min, max), read-only, constraints.  Loops 1 and 2 have the
    G1 defaults of ``config/g1.yaml`` whatever n, loops 3 .. n the neutral :data:`NEUTRAL_LOOP`
    (kp 1, ki = kd = 0, relay height 0.1, sign +1, an unbounded safe band, so max_abs_output
    derives to ``PLAUSIBLE_UNBOUNDED``); ``pairing`` defaults to the identity
    [0, 0, 1, 1, ..., n-1, n-1] and ``safety.safe_command`` to n zeros.
    """
    n = _loop_count(loops)
    groups = {}
    for loop in loop_names(n):
        groups.update(_loop_parameters(loop, *_SHIPPED_LOOPS.get(loop, NEUTRAL_LOOP)))
    pairing = ', '.join(f'out{i + 1}, in{i + 1}' for i in range(n))
    names = ','.join(f'y{i + 1}name' for i in range(n))
    mixed = '' if n == 2 else '; two loops only'
    return {
        'sample_time': _p(_DOUBLE, 0.25, 'controller sample time [s]; the state stamps should '
                          'advance by it', 1e-5, 100.0, read_only=True),
        'pairing': _p(_INTEGER_ARRAY, [i for i in range(n) for _ in range(2)],
                      f'loop pairing [{pairing}]: loop i measures y[out_i] and drives u[in_i] '
                      '(0-based)', read_only=True,
                      constraints=f'a permutation pairing of outputs {_index_set(n)} and inputs '
                      f'{_index_set(n)}'),
        'anti_windup': _p(_STRING, 'back_calculation', 'PID anti-windup scheme', read_only=True,
                          constraints='one of ' + ', '.join(ANTI_WINDUP_MODES)),
        'setpoint.kind': _p(_STRING, 'step', 'setpoint profile', constraints='one of '
                            + ', '.join(SETPOINT_KINDS) + " (mixed_sinusoid: the paper's Table 3, "
                            f'by output{mixed})'),
        'setpoint.step_time': _p(_DOUBLE, 10.0, "time of the setpoint step (kind 'step') [s]",
                                 -1e9, 1e9),
        **groups,
        'settle.check': _p(_BOOL, True, 'refuse start_experiment until the loops have settled'),
        'settle.mode': _p(_STRING, 'steady', 'settle criterion over the last settle.time seconds',
                          constraints="'steady': each error stays within a band of +-settle_band "
                          'around some level, i.e. max - min <= 2 settle_band (allows the offset of '
                          "P-only loops); 'error': |error| <= settle_band"),
        'settle.time': _p(_DOUBLE, 20.0, 'time the errors must stay in their settle band [s]',
                          0.0, MAX_SETTLE_TIME),
        'safety.watchdog_timeout': _p(_DOUBLE, 2.0, 'abort and send safety.safe_command when no '
                                      'valid state came for this long, in wall time (steady '
                                      'clock, also under use_sim_time) [s] (0: off)', 0.0, 3600.0,
                                      read_only=True),
        'safety.safe_command': _p(_DOUBLE_ARRAY, [0.0] * n, f'command {_vector("u", n)} sent when the '
                                  'watchdog trips', constraints=_how_many(n, 'finite value')),
        'safety.max_duration': _p(_DOUBLE, 600.0, 'abort an experiment this long after t0, in '
                                  'state time [s] (0: no limit)', 0.0, 1e9),
        LEASE_PARAMETER: _p(_DOUBLE, 0.0, 'lease of a trial, in wall time (steady clock) [s]: set '
                            'with other parameters it opens a trial (their values before it are '
                            'remembered), alone it renews the open trial, 0 closes it and the values '
                            'stay; when no renewal comes within the lease, every parameter the trial '
                            'changed goes back (relay_pid.trial)', 0.0, 3600.0),
        'state_names': _p(_STRING, '', "the plant's output names, comma-separated (e.g. 'pitch,yaw'): "
                          'a state whose names are these in another order is read by name, one with '
                          'other names is dropped; empty: the positions in order, whatever the names',
                          read_only=True, constraints=f"'' or {_how_many(n, 'name')} '{names}'"),
        **_phase_parameters(n, phases),
    }


#: Every parameter of the node with two loops (``loops`` = 2, the default) but ``loops`` itself:
#: name -> type, default, description, (min, max), read-only.  The defaults are the G1 settings
#: of ``config/g1.yaml``.
PARAMETERS = parameter_table(2)

_GAIN_KEYS = ('kp', 'ki', 'kd', 'b', 'c', 'n')


def _state_names(text, loops=2):
    """The ``loops`` names of ``state_names`` as a list, [] for none; ValueError otherwise."""
    names = [n.strip() for n in str(text).split(',')] if str(text).strip() else []
    if names and (len(names) != loops or not all(names) or len(set(names)) != len(names)):
        example = ','.join('abcdefghi'[:loops])
        kind = _how_many(loops, 'name') if loops == 1 else f'{_number(loops)} different names'
        raise ValueError(f"state_names must be '' or {kind} '{example}'; got {text!r}")
    return names
_RELAY_KEYS = ('height', 'hysteresis', 'bias', 'sign', 'dead_time', 'delay')


def default_parameters(loops=2, phases=1):
    """Return the default value of every parameter of ``loops`` loops and ``phases`` relay phases,
    ``loops`` and ``relay_phases`` too (a new dict)."""
    table = parameter_table(loops, phases)
    return {LOOPS_PARAMETER: loops, PHASES_PARAMETER: phases,
            **{name: (list(spec['default']) if isinstance(spec['default'], list) else spec['default'])
               for name, spec in table.items()}}


def _loops_of(values):
    """The number of loops a parameter dict describes (``loops``, 2 when it is not in it)."""
    return _loop_count(values.get(LOOPS_PARAMETER, 2))


def _phases_of(values):
    """The number of relay phases a parameter dict describes (``relay_phases``, 1 when it is not in it)."""
    return _phase_count(values.get(PHASES_PARAMETER, 1))


def _descriptor(name, spec):
    lo, hi = spec['range']
    descriptor = ParameterDescriptor(name=name, type=spec['type'], description=spec['description'],
                                     additional_constraints=spec['constraints'],
                                     read_only=spec['read_only'])
    if spec['type'] == _DOUBLE:
        descriptor.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
    elif spec['type'] == _INTEGER:
        step = 2 if name.endswith('relay.sign') else 1
        descriptor.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=step)]
    return descriptor


def _pairing(values):
    """
    ``pairing`` as ((out, in), ...) by loop, each index in 0 .. n-1; ValueError naming a bad one.

    That each output and each input is used exactly once (a permutation pairing) the controller
    checks, with the message of :class:`relay_pid.control.DecentralisedRelayPid`.
    """
    n = _loops_of(values)
    p = list(values['pairing'])
    if len(p) != 2 * n:
        layout = ', '.join(f'out{i + 1}, in{i + 1}' for i in range(n))
        count = '' if n == 2 else f' (2 values per loop, {LOOPS_PARAMETER} = {n})'
        raise ValueError(f'pairing must be [{layout}]{count}, got {p!r}')
    for k, value in enumerate(p):
        # before the setpoints are laid out by output: an index beyond n would land nowhere
        if not 0 <= int(value) < n:
            role = 'output' if k % 2 == 0 else 'input'
            raise ValueError(f'pairing[{k}] = {value!r} (the {role} of loop {k // 2 + 1}) must be one '
                             f'of the {role}s 0 .. {n - 1} ({LOOPS_PARAMETER} = {n}), got pairing {p!r}')
    return tuple((int(p[2 * i]), int(p[2 * i + 1])) for i in range(n))


def _gains(values, loop):
    try:
        return PidGains(**{k: values[f'{loop}.{k}'] for k in _GAIN_KEYS})
    except ValueError as exc:
        raise ValueError(f'{loop}: {exc}') from None


def _relay(values, loop):
    try:
        return Relay(values[f'{loop}.relay.height'], hysteresis=values[f'{loop}.relay.hysteresis'],
                     bias=values[f'{loop}.relay.bias'], sign=values[f'{loop}.relay.sign'],
                     dead_time=values[f'{loop}.relay.dead_time'])
    except ValueError as exc:
        raise ValueError(f'{loop}: {exc}') from None


def _phase_height(values, loop, k):
    """Loop ``loop``'s relay height in phase ``k`` (its phase-1 height where the phase gives 0)."""
    return values[f'{loop}.relay.phase{k}.height'] or values[f'{loop}.relay.height']


def relay_phases_from_parameters(values):
    """
    The relay phases 2 .. P a parameter dict describes, as :class:`relay_pid.control.RelayPhase`.

    :raises ValueError: naming the parameter, for starts that do not increase or settings a relay
        refuses.
    """
    n = _loops_of(values)
    v = default_parameters(n, _phases_of(values))
    v.update(values)
    phases, last = [], 0.0
    for k in range(2, _phases_of(v) + 1):
        start = v[f'relay_phase{k}.start']
        if not start > last:
            raise ValueError(f'relay_phase{k}.start = {start!r} must be after the start of phase {k - 1} '
                             f'({last!r} s after t0): the phases follow one another')
        last = start
        settings = []
        for loop in loop_names(n):
            try:
                settings.append(RelaySettings(_phase_height(v, loop, k), v[f'{loop}.relay.phase{k}.hysteresis'],
                                              v[f'{loop}.relay.phase{k}.bias'], v[f'{loop}.relay.phase{k}.dead_time']))
            except ValueError as exc:
                raise ValueError(f'{loop}.relay.phase{k}: {exc}') from None
        phases.append(RelayPhase(start, tuple(settings)))
    return tuple(phases)


def _setpoints(values, pairing):
    """Return the setpoint specification of the controller (indexed by output)."""
    kind = values['setpoint.kind']
    if kind not in SETPOINT_KINDS:
        raise ValueError(f"setpoint.kind must be one of {', '.join(SETPOINT_KINDS)}, got {kind!r}")
    n = len(pairing)
    if kind == 'mixed_sinusoid':
        if n != 2:
            raise ValueError("setpoint.kind 'mixed_sinusoid' is the paper's two-output profile "
                             f"(Table 3); {LOOPS_PARAMETER} = {n} needs 'constant' or 'step'")
        return mixed_sinusoid
    after = [0.0] * n
    before = [0.0] * n
    times = [0.0] * n
    probe_times = [0.0] * n
    probe_sizes = [0.0] * n
    for loop, (out, _) in zip(loop_names(n), pairing):
        after[out] = values[f'{loop}.setpoint']
        before[out] = values[f'{loop}.setpoint_before_step']
        times[out] = values['setpoint.step_time'] + values[f'{loop}.step_delay']
        probe_times[out] = values[f'{loop}.probe_step.time']
        probe_sizes[out] = values[f'{loop}.probe_step.size']
    if kind == 'constant':
        return tuple(after)
    return step_setpoint(tuple(times), before, after, tuple(probe_times), tuple(probe_sizes), outputs=n)


def max_abs_outputs(values):
    """
    Return the plausible bound on |y| of each loop's measured output (by loop).

    ``{loop}.max_abs_output`` if set (> 0), else derived from the loop's safe band: a reading
    this far beyond the band the experiment must stay in is a corrupted sample, not the plant.
    """
    bounds = []
    for loop in loop_names(_loops_of(values)):
        given = values[f'{loop}.max_abs_output']
        if given > 0.0:
            bounds.append(float(given))
            continue
        ends = (values[f'{loop}.safe_min'], values[f'{loop}.safe_max'])
        if all(math.isfinite(v) for v in ends):
            bounds.append(PLAUSIBLE_FACTOR * max(abs(v) for v in ends))
        else:
            bounds.append(PLAUSIBLE_UNBOUNDED)
    return tuple(bounds)


def _check_other(values):
    """Validate what neither the descriptors nor relay_pid.control check."""
    if values['anti_windup'] not in ANTI_WINDUP_MODES:
        raise ValueError(f"anti_windup must be one of {', '.join(ANTI_WINDUP_MODES)}, got "
                         f"{values['anti_windup']!r}")
    if values['settle.mode'] not in SETTLE_MODES:
        raise ValueError(f"settle.mode must be one of {', '.join(SETTLE_MODES)}, got "
                         f"{values['settle.mode']!r}")
    n = _loops_of(values)
    loops = loop_names(n)
    safe = list(values['safety.safe_command'])
    if len(safe) != n or not all(math.isfinite(v) for v in safe):
        raise ValueError(f'safety.safe_command must be {_how_many(n, "finite value")} '
                         f'{_vector("u", n)}, got {safe!r}')
    for loop in loops:
        lo, hi = values[f'{loop}.safe_min'], values[f'{loop}.safe_max']
        if not lo < hi:
            raise ValueError(f'{loop}: safe_min < safe_max is required, got [{lo!r}, {hi!r}]')
    for loop, bound in zip(loops, max_abs_outputs(values)):
        # A bound inside the safe band would drop readings the band accepts.
        ends = [abs(v) for v in (values[f'{loop}.safe_min'], values[f'{loop}.safe_max'])
                if math.isfinite(v)]
        if ends and bound < max(ends):
            raise ValueError(f'{loop}: max_abs_output {bound!r} must be at least the farther end '
                             f'of the safe band, {max(ends)!r} (0: derived from the band)')
        after = values[f'{loop}.setpoint']
        size = values[f'{loop}.probe_step.size']
        for name, r in ((f'{loop}.setpoint', after),
                        (f'{loop}.setpoint_before_step', values[f'{loop}.setpoint_before_step']),
                        (f'{loop}.setpoint + probe_step.size', after + size),
                        (f'{loop}.setpoint + experiment_step.size', after + values[f'{loop}.experiment_step.size'])):
            if not abs(r) <= bound:
                raise ValueError(f'{name} = {r!r} is beyond the plausible bound +-{bound!r} of '
                                 f'the output (max_abs_output): no reading could reach it')
        lo, hi = values[f'{loop}.u_min'], values[f'{loop}.u_max']
        heights = [('relay.height', values[f'{loop}.relay.height'])] + [
            (f'relay.phase{k}.height', _phase_height(values, loop, k)) for k in range(2, _phases_of(values) + 1)]
        for name, height in heights:
            if math.isfinite(hi - lo) and not height < 0.5 * (hi - lo):
                raise ValueError(f'{loop}: {name} {height!r} must be below half the input '
                                 f'range (u_max - u_min) / 2 = {0.5 * (hi - lo)!r}: a relay this '
                                 'tall reaches a limit at every PID output')


def controller_from_parameters(values):
    """
    Build the controller described by a parameter dict (names as in :func:`parameter_table`).

    ``loops`` (2 when missing) sets n: two loops give a :class:`relay_pid.control.TitoRelayPid`,
    other n a :class:`relay_pid.control.DecentralisedRelayPid`.  Missing names take their
    defaults.  No ROS is needed, so the same settings can be run off-line (two loops with
    :func:`relay_pid.experiment.run_relay_experiment`).

    :raises ValueError: naming the parameter and the rule, for settings the controller refuses.
    """
    n = _loops_of(values)
    loops = loop_names(n)
    v = default_parameters(n, _phases_of(values))
    v.update(values)
    _check_other(v)
    pairing = _pairing(v)
    dt = v['sample_time']
    pids = []
    for loop in loops:
        try:
            pids.append(PidController(_gains(v, loop), dt, u_min=v[f'{loop}.u_min'],
                                      u_max=v[f'{loop}.u_max'], bias=v[f'{loop}.u_bias'],
                                      anti_windup=v['anti_windup']))
        except ValueError as exc:
            raise ValueError(str(exc) if str(exc).startswith(loop) else f'{loop}: {exc}') from None
    relays = [_relay(v, loop) for loop in loops]
    history = min(int(math.ceil(MAX_SETTLE_TIME / dt)) + 2, 2_000_000)
    return relay_pid_controller(pids, relays, setpoints=_setpoints(v, pairing), pairing=pairing,
                                relay_delays=[v[f'{loop}.relay.delay'] for loop in loops],
                                history=history, max_abs_output=max_abs_outputs(v),
                                relay_phases=relay_phases_from_parameters(v),
                                experiment_steps=experiment_steps(v))


def experiment_steps(values):
    """``(time, size)`` of each loop's experiment step, from ``loopN.experiment_step.*``."""
    return tuple((values[f'{loop}.experiment_step.time'], values[f'{loop}.experiment_step.size'])
                 for loop in loop_names(_loops_of(values)))


def _time(t):
    """A stamp for a message: ``%g`` below 1e5 s, milliseconds beyond (an epoch stamp in ``%g`` is 1.79755e+09)."""
    t = float(t)
    return f'{t:g}' if not math.isfinite(t) or abs(t) < 1e5 else f'{t:.3f}'


def _stamp_seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def _list(values):
    return ','.join(repr(float(x)) for x in values)


class RelayPidNode(Node):
    """
    n decentralised PID loops (parameter ``loops``, default 2) with a relay switched in parallel by a
    service call.

    Keyword arguments go to :class:`rclpy.node.Node` (context, namespace, parameter_overrides,
    cli_args, ...).  Bad parameter values raise at construction: out-of-range values with
    :class:`rclpy.exceptions.InvalidParameterValueException`, combinations the controller refuses
    with :class:`ValueError`.
    """

    def __init__(self, **kwargs):
        super().__init__('relay_pid', **kwargs)
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self):
        self._lock = threading.RLock()
        # loops first: the override of it decides which parameters exist
        n = self.declare_parameter(LOOPS_PARAMETER, LOOPS_SPEC['default'],
                                   _descriptor(LOOPS_PARAMETER, LOOPS_SPEC)).value
        self._loops = loop_names(n)
        phases = self.declare_parameter(PHASES_PARAMETER, PHASES_SPEC['default'],
                                        _descriptor(PHASES_PARAMETER, PHASES_SPEC)).value
        self._values = {LOOPS_PARAMETER: n, PHASES_PARAMETER: phases}
        for name, spec in parameter_table(n, phases).items():
            self._values[name] = self.declare_parameter(
                name, spec['default'], _descriptor(name, spec)).value
        self._controller = controller_from_parameters(self._values)
        self._pairing = self._controller.pairing
        self._state_names = _state_names(self._values['state_names'], n)
        self._state = 'idle'          # published status: idle, running, done, aborted
        self._start_pending = False   # start accepted, relays in at the next state
        self._reason = ''
        self._t_end = None
        self._last_state_at = None    # steady-clock time of the last valid state
        self._watchdog_tripped = False
        self._steady = deque()        # (t, e_loop1, ..., e_loopN) over the last settle.time
        self._last_y = None
        self._held_stamp = None       # a state's stamp that left the stream, until the next one

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        self._command_pub = self.create_publisher(
            Float64MultiArray, 'command',
            QoSProfile(depth=STREAM_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST))
        self._status_pub = self.create_publisher(DiagnosticArray, 'experiment_status', latched)
        self._state_sub = self.create_subscription(JointState, 'state', self._on_state, reliable)
        self._start_srv = self.create_service(Trigger, 'start_experiment', self._on_start,
                                              qos_profile=SERVICE_QOS)
        self._stop_srv = self.create_service(Trigger, 'stop_experiment', self._on_stop,
                                             qos_profile=SERVICE_QOS)
        timeout = self._values['safety.watchdog_timeout']
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = None
        if timeout > 0.0:
            self._watchdog = self.create_timer(min(0.1, max(0.005, timeout / 5.0)),
                                               self._on_watchdog, clock=self._steady_clock)
        self._trial = TrialLease()
        self._trial_timer = self.create_timer(0.1, self._on_trial_timer, clock=self._steady_clock)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._publish_status(self._stamp_now())

    # ------------------------------------------------------------------ read-only views
    @property
    def controller(self):
        """The controller this node drives (read it; do not step it): n = ``controller.loops``."""
        return self._controller

    @property
    def status(self):
        """The experiment status last published (idle, running, done or aborted)."""
        return self._state

    def status_values(self):
        """
        Return the KeyValue pairs of the status message.

        ``t0`` (stamp of the first sample with a relay in, 'nan' before any), ``relay_height``,
        ``relay_bias``, ``relay_hysteresis``, ``relay_sign``, ``relay_delay``, ``relay_dead_time``
        (comma-separated, by loop; the running phase's), ``relay_phase`` (the running relay phase,
        1 .. relay_phases; 0 while no relay is in), ``loop1.relay_height`` ... ``loopN.relay_height``,
        ``loop1.relay_start`` ... ``loopN.relay_start`` (stamp at which each relay joined), ``t_end`` (stamp of the last
        sample with the relays in, once done or aborted), ``sample_time``, ``pairing``, and
        ``reason`` (why it was aborted; empty otherwise).
        """
        c = self._controller
        t0 = c.t0 if c.t0 is not None else math.nan
        starts = [math.nan if s is None else s for s in c.relay_start_times]
        values = [
            ('t0', repr(float(t0))),
            ('relay_height', _list(r.height for r in c.relays)),
            ('relay_bias', _list(r.bias for r in c.relays)),
            ('relay_hysteresis', _list(r.hysteresis for r in c.relays)),
            ('relay_sign', ','.join(str(r.sign) for r in c.relays)),
            ('relay_delay', _list(c.relay_delays)),
            ('relay_dead_time', _list(r.dead_time for r in c.relays)),
            ('relay_phase', str(c.relay_phase)),
        ]
        for i, loop in enumerate(self._loops):
            values.append((f'{loop}.relay_height', repr(float(c.relays[i].height))))
            values.append((f'{loop}.relay_start', repr(float(starts[i]))))
        values += [
            ('t_end', repr(float(math.nan if self._t_end is None else self._t_end))),
            ('sample_time', repr(float(c.dt))),
            ('pairing', ','.join(f'{m}:{a}' for m, a in self._pairing)),
            ('reason', self._reason),
        ]
        return [KeyValue(key=k, value=v) for k, v in values]

    def _publish_status(self, stamp):
        level = DiagnosticStatus.WARN if self._state == 'aborted' else DiagnosticStatus.OK
        status = DiagnosticStatus(level=level, name=STATUS_NAME, message=self._state,
                                  hardware_id=self.get_fully_qualified_name(),
                                  values=self.status_values())
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp
        self._status_pub.publish(msg)

    # ------------------------------------------------------------------ samples
    def _checked_state(self, msg):
        """Return y as n floats, or None (with a throttled warning) for a bad message."""
        pos = list(msg.position)
        names = list(msg.name)
        expected = self._state_names
        n = len(self._loops)
        if expected and names and len(pos) == n and names != expected:
            if sorted(names) != sorted(expected) or len(names) != n:
                self.get_logger().warning(
                    f'dropped a state of {names} (expected {expected}, state_names): another '
                    "plant's, or a miswired topic", throttle_duration_sec=2.0)
                return None
            # JointState names its positions: read them by name
            pos = [pos[names.index(name)] for name in expected]
        if len(pos) != n:
            self.get_logger().warning(
                f'dropped a state with {len(pos)} positions (expected {n}: {_vector("y", n)})',
                throttle_duration_sec=2.0)
            return None
        if not all(math.isfinite(v) for v in pos):
            self.get_logger().warning(f'dropped a state with non-finite positions {pos!r}',
                                      throttle_duration_sec=2.0)
            return None
        t = _stamp_seconds(msg.header.stamp)
        last = self._controller.last_time
        if last is not None and t == last:
            self.get_logger().warning(f'dropped a state with a repeated stamp t = {t!r} s',
                                      throttle_duration_sec=2.0)
            return None
        return pos

    def _on_state(self, msg):
        with self._lock:
            y = self._checked_state(msg)
            if y is None:
                return
            t = _stamp_seconds(msg.header.stamp)
            c = self._controller
            try:
                c.check_outputs(y)
            except ValueError as exc:
                # Before anything else: an implausible reading must not restart the clock,
                # feed the watchdog or reach the PIDs, but it does end an experiment.
                reason = f'{exc} at t = {_time(t)} s: state dropped'
                if c.experiment_running or self._start_pending:
                    self._abort(reason, msg.header.stamp)
                else:
                    self.get_logger().warning(f'dropped a state: {reason}',
                                              throttle_duration_sec=2.0)
                return
            last = c.last_time
            if last is not None and t == last:
                # the sample again (re-published, or a copy): it was answered once
                self.get_logger().warning(f'a state repeated the stamp t = {t!r} s: dropped',
                                          throttle_duration_sec=2.0)
                return
            if last is not None and not last < t <= last + STAMP_JUMP_STEPS * c.dt:
                held = self._held_stamp
                if held is not None and held <= t <= held + STAMP_JUMP_STEPS * c.dt:
                    # The stamps go on from the held one, or the source published it again
                    # (a lockstep simulator waits for its command and re-publishes it).
                    self._held_stamp = None
                    if held < last:         # they began again: a restarted source
                        self._restart(t, last, msg.header.stamp)
                        last = None
                    else:                   # they went on after a gap: the loops go on
                        self.get_logger().warning(
                            f'the state stamps went on at t = {held!r} s after a gap from t = '
                            f'{last!r} s', throttle_duration_sec=2.0)
                else:
                    self._hold(t, last)
                    return
            elif last is not None and self._held_stamp is not None:
                self.get_logger().warning(
                    f'the state stamped t = {self._held_stamp!r} s was a stray sample (the stamps '
                    f'went on from t = {last!r} s): dropped', throttle_duration_sec=2.0)
                self._held_stamp = None
            self._last_state_at = self._steady_clock.now()
            if self._watchdog_tripped:
                self._watchdog_tripped = False
                self.get_logger().info('state received again: control resumed')
            if last is not None:
                dt = t - last
                if abs(dt - c.dt) > 0.05 * c.dt:
                    self.get_logger().warning(
                        f'state interval {dt:.6g} s differs from sample_time {c.dt:.6g} s',
                        throttle_duration_sec=5.0)
            self._last_y = y
            self._check_safety(t, y, msg.header.stamp)
            if self._start_pending:
                self._start_pending = False
                c.start_experiment(t)
            try:
                u, _ = c.update(t, y)
            except ValueError as exc:
                self.get_logger().error(f'controller refused the sample at t = {t!r} s: {exc}',
                                        throttle_duration_sec=2.0)
                return
            self._remember_errors(t, y)
            self._command_pub.publish(Float64MultiArray(data=[float(v) for v in u]))
            if c.experiment_running and c.t0 is not None and self._state != 'running':
                self._state = 'running'
                self._reason = ''
                self._t_end = None
                self.get_logger().info(f'relay experiment running: t0 = {c.t0!r} s')
                self._publish_status(msg.header.stamp)

    def _hold(self, t, last):
        """
        A state that leaves the stream (stamped before the last, or far after it): not given to
        the controller, and not answered (a command for it would be taken by a lockstep
        simulator as the command of its own sample).  The next state decides: it goes on from
        the last (this one was a stray sample, dropped: an experiment goes on) or from this one,
        or repeats it (a lockstep simulator re-publishes a sample that got no command).  Then,
        if this one was earlier than the last, the source restarted: the controller starts
        afresh; if later, the stream went on after a gap: the loops go on (the PIDs step by
        the sample time, so a gap does not kick them).
        """
        self._held_stamp = t
        self.get_logger().warning(
            f'a state stamped t = {t!r} s leaves the stream (the last was t = {last!r} s, '
            f'sample time {self._controller.dt!r} s): held until the next state tells a stray '
            'sample from a restart', throttle_duration_sec=2.0)

    def _restart(self, t, last, stamp):
        """Start the controller afresh: the state stamps began again (a restarted simulator)."""
        self.get_logger().warning(f'the state stamps began again (t = {t!r} s after {last!r} s): '
                                  'controller reset')
        self._held_stamp = None
        if self._controller.experiment_running or self._start_pending:
            self._abort(f'the state stamps began again (t = {t!r} s after {last!r} s)', stamp)
        self._controller.reset()
        self._steady.clear()

    def _check_safety(self, t, y, stamp):
        c = self._controller
        for i, (out, _) in enumerate(self._pairing):
            loop = self._loops[i]
            lo, hi = self._values[f'{loop}.safe_min'], self._values[f'{loop}.safe_max']
            if not lo <= y[out] <= hi:
                reason = (f'y{out + 1} = {y[out]:.6g} left the safe band [{lo:.6g}, {hi:.6g}] '
                          f'of {loop} at t = {_time(t)} s')
                if c.experiment_running or self._start_pending:
                    self._abort(reason, stamp)
                else:
                    self.get_logger().warning(reason, throttle_duration_sec=5.0)
                return
        limit = self._values['safety.max_duration']
        if limit > 0.0 and c.experiment_running and c.t0 is not None and t - c.t0 >= limit:
            self._abort(f'max_duration {limit:.6g} s reached at t = {_time(t)} s '
                        f'(t0 = {_time(c.t0)} s)', stamp)

    def _abort(self, reason, stamp):
        self._t_end = self._controller.last_time
        self._controller.stop_experiment()
        self._start_pending = False
        self._state = 'aborted'
        self._reason = reason
        self.get_logger().error(f'relay experiment aborted: {reason}')
        self._publish_status(stamp)

    def _loop_errors(self, t, y):
        r = self._controller.setpoint(t)
        return [r[out] - y[out] for out, _ in self._pairing]

    def _remember_errors(self, t, y):
        e = self._loop_errors(t, y)
        self._steady.append((t, *e))
        span = self._values['settle.time'] * (1.0 + 1e-9) + 1e-9
        while self._steady and t - self._steady[0][0] > span:
            self._steady.popleft()

    def _settled(self):
        band = [self._values[f'{loop}.settle_band'] for loop in self._loops]
        time = self._values['settle.time']
        if self._values['settle.mode'] == 'error':
            return self._controller.is_settled(band, time)
        if not self._steady:
            return False
        if self._steady[-1][0] - self._steady[0][0] < time - 1e-9 * max(1.0, time):
            return False
        for i, b in enumerate(band):
            e = [s[1 + i] for s in self._steady]
            if max(e) - min(e) > 2.0 * b:
                return False
        return True

    # ------------------------------------------------------------------ services
    def _on_start(self, request, response):
        with self._lock:
            response.success = False
            c = self._controller
            if self._start_pending or c.experiment_running:
                t0 = 'pending' if c.t0 is None else f'{c.t0!r} s'
                response.message = (f'an experiment is already running (t0 = {t0}); '
                                    'call stop_experiment first')
            elif c.last_time is None:
                response.message = 'no state received yet: nothing to start the experiment on'
            elif self._watchdog_tripped:
                response.message = 'no state is coming in (the watchdog tripped)'
            elif self._outside_safe_band():
                response.message = self._outside_safe_band()
            elif self._values['settle.check'] and not self._settled():
                band = [self._values[f'{loop}.settle_band'] for loop in self._loops]
                mode = self._values['settle.mode']
                rule = ('vary by at most 2 band (peak to peak)' if mode == 'steady'
                        else 'stay within +-band')
                e = self._loop_errors(c.last_time, self._last_y)
                now = ', '.join(f'{x:.4g}' for x in e)
                bands = ', '.join(f'{x:.4g}' for x in band)
                response.message = (
                    f'the loops have not settled: the errors (now {now}) must '
                    f"{rule} ({bands}) for {self._values['settle.time']:.4g}"
                    f" s (settle.mode '{mode}'); set settle.check to false to skip this check")
            else:
                self._start_pending = True
                response.success = True
                response.message = (f'relays switch in at the next sample (expected t0 = '
                                    f'{_time(c.last_time + c.dt)} s); t0 is published on '
                                    'experiment_status')
                self.get_logger().info('start_experiment accepted')
            if not response.success:
                self.get_logger().warning(f'start_experiment refused: {response.message}')
            return response

    def _outside_safe_band(self):
        if self._last_y is None:
            return ''
        for i, (out, _) in enumerate(self._pairing):
            loop = self._loops[i]
            lo, hi = self._values[f'{loop}.safe_min'], self._values[f'{loop}.safe_max']
            if not lo <= self._last_y[out] <= hi:
                return (f'y{out + 1} = {self._last_y[out]:.6g} is outside the safe band '
                        f'[{lo:.6g}, {hi:.6g}] of {loop}')
        return ''

    def _on_stop(self, request, response):
        with self._lock:
            c = self._controller
            response.success = True
            if self._start_pending:
                self._start_pending = False
                response.message = 'start cancelled before the relays switched in'
            elif c.experiment_running and c.t0 is None:
                c.stop_experiment()
                response.message = 'experiment stopped before a relay switched in'
            elif c.experiment_running:
                self._t_end = c.last_time
                c.stop_experiment()
                self._state = 'done'
                self._reason = ''
                response.message = (f'relays switched out after t = {_time(self._t_end)} s '
                                    f'(t0 = {_time(c.t0)} s); the PID loops go on')
                self.get_logger().info(f'relay experiment done: {response.message}')
                self._publish_status(self._stamp_now())
            else:
                response.success = False
                response.message = f'no experiment is running (status: {self._state})'
            return response

    def _stamp_now(self):
        """
        Return the stamp of a change between samples: the last sample's, else 0 (no sample yet).

        Every status is so in the states' clock: a stamp from this node's clock would be wall
        time here and sim time there, or 0 before /clock.
        """
        t = self._controller.last_time
        if t is None:
            return Time()
        sec = int(math.floor(t))
        return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))

    # ------------------------------------------------------------------ watchdog
    def _on_watchdog(self):
        with self._lock:
            if self._last_state_at is None or self._watchdog_tripped:
                return
            age = (self._steady_clock.now() - self._last_state_at).nanoseconds * 1e-9
            timeout = self._values['safety.watchdog_timeout']
            if age <= timeout:
                return
            self._watchdog_tripped = True
            safe = [float(v) for v in self._values['safety.safe_command']]
            self._command_pub.publish(Float64MultiArray(data=safe))
            reason = (f'watchdog: no valid state for {age:.3g} s (timeout {timeout:.3g} s); '
                      f'command set to the safe value {safe!r}')
            self.get_logger().error(reason)
            if self._controller.experiment_running or self._start_pending:
                self._abort(reason, self._stamp_now())

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, params):
        with self._lock:
            values = dict(self._values)
            values.update({p.name: p.value for p in params})
            names = {p.name for p in params}
            running = self._controller.experiment_running or self._start_pending
            try:
                relay_names = [n for n in names if ('.relay.' in n or n.startswith('relay_phase')
                                                    or '.experiment_step.' in n)
                               and values[n] != self._values.get(n)]
                if running and relay_names:
                    raise ValueError(f"{', '.join(sorted(relay_names))}: relay and experiment settings "
                                     'cannot change while an experiment is running (stop it first)')
                _check_other(values)
                for loop in self._loops:
                    _gains(values, loop)
                    _relay(values, loop)
                relay_phases_from_parameters(values)
                _setpoints(values, self._pairing)
                if LEASE_PARAMETER in names:
                    self._trial.check(names, values[LEASE_PARAMETER])
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(successful=True)

    def _apply_parameters(self, params):
        with self._lock:
            old = dict(self._values)
            self._values.update({p.name: p.value for p in params})
            names = {p.name for p in params}
            c = self._controller
            for i, loop in enumerate(self._loops):
                if any(f'{loop}.{k}' in names for k in _GAIN_KEYS):
                    c.pids[i].set_gains(_gains(self._values, loop))
                    self.get_logger().info(f'{loop} gains now {c.pids[i].gains} (bumpless)')
                if any(f'{loop}.relay.{k}' in names for k in _RELAY_KEYS[:5]):
                    new = _relay(self._values, loop)
                    relay = c.relays[i]
                    relay.configure(new.settings)
                    relay.sign = new.sign
            if any('.experiment_step.' in n for n in names):
                c.experiment_steps = experiment_steps(self._values)
            if any('.relay.phase' in n or n.startswith('relay_phase') for n in names):
                c.relay_phases = relay_phases_from_parameters(self._values)
            if any(n.endswith('.relay.delay') for n in names):
                c.relay_delays = [self._values[f'{loop}.relay.delay'] for loop in self._loops]
            if names & {'setpoint.kind', 'setpoint.step_time'} or any(
                    n.endswith(('.setpoint', '.setpoint_before_step', '.step_delay',
                                '.probe_step.time', '.probe_step.size')) for n in names):
                c.set_setpoints(_setpoints(self._values, self._pairing))
            if any(n.endswith(('.safe_min', '.safe_max', '.max_abs_output')) for n in names):
                c.max_abs_output = max_abs_outputs(self._values)
            if any('.relay.' in n and old.get(n) != self._values[n] for n in names):
                self._publish_status(self._stamp_now())
            lease = self._values[LEASE_PARAMETER] if LEASE_PARAMETER in names else None
            line = self._trial.changed(old, names, lease, self._steady_seconds())
            if line:
                self.get_logger().info(line)

    # ------------------------------------------------------------------ trial lease
    def _steady_seconds(self):
        return self._steady_clock.now().nanoseconds * 1e-9

    def _on_trial_timer(self):
        with self._lock:
            saved = self._trial.expired(self._steady_seconds())
            if saved is None:
                return
            reason = self._trial.restored
        values = {**saved, LEASE_PARAMETER: 0.0}
        result = self.set_parameters_atomically([Parameter(n, value=v) for n, v in values.items()])
        back = ', '.join(f'{n} = {v!r}' for n, v in sorted(saved.items()))
        if result.successful:
            self.get_logger().warning(f'trial: {reason} ({back})')
        else:
            self.get_logger().error(f'trial: {reason}, but relay_pid refused them: {result.reason} ({back})')


def main(args=None):
    """Run the node until SIGINT, SIGTERM or an external shutdown; return the exit status."""
    return executables.run(RelayPidNode, 'relay_pid', args)


if __name__ == '__main__':
    sys.exit(main())
