"""Shipped experiment settings (plain data) and builders for them.

``PRESETS[name]`` is a plain dict (numbers, strings, tuples, None), so it can
be dumped to YAML / ROS parameters as is.  Keys:

``description`` : str
``sample_time`` : float
    Controller / plant sample time [s].
``pairing`` : ((out, in), (out, in))
    Loop i measures ``y[pairing[i][0]]`` and drives ``u[pairing[i][1]]``.
``gains`` : two dicts
    :class:`~relay_pid.control.PidGains` keyword arguments, by loop; their number sets the
    number of loops n (the shipped presets have two; every per-loop and per-output tuple then
    has n entries, and :func:`make_controller` builds the n-loop controller).
``u_limits`` : two (u_min, u_max)
    Actuator limits by loop (None = unlimited).
``anti_windup`` : str
    :class:`~relay_pid.control.PidController` anti-windup scheme.
``bias`` : two floats
    PID output bias :math:`u_0` by loop (0: start from rest).
``setpoint`` : dict
    ``{'kind': 'step', 'step_time', 'step_delay', 'before', 'after', 'probe_time',
    'probe_size'}`` (per output; output i steps at ``step_time + step_delay[i]``, then by
    ``probe_size[i]`` at ``probe_time[i]`` when that size is not 0) or
    ``{'kind': 'mixed_sinusoid'}`` or ``{'kind': 'constant', 'value'}``.
``relay`` : dict of per-loop tuples - the excitation hooks
    ``height``, ``bias``, ``hysteresis``, ``sign`` (+1/-1, sign of the loop's
    process gain) and ``delay`` (switch-in delay [s] after ``t0``).
``t0`` : float
    Experiment start [s] (relays in from the first sample with t >= t0).
``window`` : float
    Suggested identification window after ``t0`` [s].
``duration`` : float
    Simulated duration [s] = ``t0 + window``.

Use :func:`get_preset` to get a modified copy (e.g. different relay heights
so that the two loops do not lock to one frequency) and
:func:`make_controller` / :func:`make_setpoint` to build the objects.
"""

from __future__ import annotations

from collections.abc import Callable
import copy
import math
from typing import Any

from relay_pid.control import DecentralisedRelayPid
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import relay_pid_controller
from relay_pid.control import RelayPhase
from relay_pid.control import RelaySettings
from relay_pid.experiment import mixed_sinusoid
from relay_pid.experiment import step_setpoint

__all__ = ['PRESETS', 'get_preset', 'make_controller', 'make_setpoint', 'relay_phases', 'relays_in', 'static_steps']

PRESETS: dict[str, dict[str, Any]] = {
    'G1': {
        'description': ('Wood-Berry column (outputs y1, y2), P-only loops; Kp = 1 on both '
                        'loops is unstable since g22 < 0, so loop 2 uses Kp = -0.1'),
        'sample_time': 0.25,
        'pairing': ((0, 0), (1, 1)),
        'gains': ({'kp': 1.0, 'ki': 0.0, 'kd': 0.0},
                  {'kp': -0.1, 'ki': 0.0, 'kd': 0.0}),
        'u_limits': ((None, None), (None, None)),
        'anti_windup': 'back_calculation',
        'bias': (0.0, 0.0),
        # Staggered steps (loop 2 steps 100 s after loop 1): see G2.
        'setpoint': {'kind': 'step', 'step_time': 10.0, 'step_delay': (0.0, 100.0),
                     'probe_time': (0.0, 0.0), 'probe_size': (0.0, 0.0),
                     'before': (0.0, 0.0), 'after': (1.0, 1.0)},
        # Unequal heights: with (0.1, 0.1) both loops lock to one period (12.25 s); with
        # (0.3, 0.1) they oscillate at about 4.25 s and 12.75 s.
        'experiment_steps': ((0.0, 0.0), (0.0, 0.0)),
        'relay': {'height': (0.3, 0.1), 'bias': (0.0, 0.0), 'hysteresis': (0.0, 0.0),
                  'sign': (1, -1), 'delay': (0.0, 0.0)},
        't0': 300.0,
        'window': 128.0,
        'duration': 428.0,
    },
    'G2': {
        'description': ('TITO plant G2, PI loops. P-only loops leave an offset that a small relay '
                        'cannot cross at setpoint 1 (and Kp = 1 puts loop 2 close to its ultimate '
                        'gain, about 1.07); integral action removes the offset, so the setpoint '
                        'step can be large enough to carry the static gains at 20 dB SNR; the '
                        'two setpoints step 55 s apart. '
                        'Unequal relay heights keep the loops off one frequency (periods 5.1 s '
                        'and 2.5 s)'),
        'sample_time': 1.0 / 32.0,
        'pairing': ((0, 0), (1, 1)),
        'gains': ({'kp': 1.0, 'ki': 0.5, 'kd': 0.0},
                  {'kp': 0.5, 'ki': 0.5, 'kd': 0.0}),
        'u_limits': ((None, None), (None, None)),
        'anti_windup': 'back_calculation',
        'bias': (0.0, 0.0),
        # Staggered steps (loop 2 steps 55 s after loop 1): two independent transients pin
        # both static gains into each output, which the relay oscillation does not.
        'setpoint': {'kind': 'step', 'step_time': 5.0, 'step_delay': (0.0, 55.0),
                     'probe_time': (0.0, 0.0), 'probe_size': (0.0, 0.0),
                     'before': (0.0, 0.0), 'after': (1.0, 1.0)},
        'experiment_steps': ((0.0, 0.0), (0.0, 0.0)),
        'relay': {'height': (0.1, 0.05), 'bias': (0.0, 0.0), 'hysteresis': (0.0, 0.0),
                  'sign': (1, 1), 'delay': (0.0, 0.0)},
        # The loops have settled 36 s after loop 2's step; the record from rest to the window's
        # end (128 s) is then one segment of 4096 blocks for the identifier.
        't0': 96.0,
        'window': 32.0,
        'duration': 128.0,
    },
    'TRMS': {
        'description': (
            "Nonlinear TRMS (trms_sim 'trms': pitch, yaw [rad]; main, tail motor [V], "
            '+-2.5 V). Changed from the paper (PID1 Kp 3, Ki 8, Kd 10; PID2 Kp 2, Ki 0.5, Kd 5; '
            'setpoints 0.4 and 0.5 rad): '
            '(1) derivative filter N = 100 on both loops: with N = 10 the paper\'s PIDs are '
            'unstable on this model (the pitch swings 2.7 rad peak to peak, the inputs mostly at '
            'their limits), and N = 10 on the yaw loop lets its relay swing 0.12 rad at a '
            'period (3.2 s) close to the pitch loop\'s (3.0 s); '
            '(2) pitch setpoint -0.137 rad, 0.4 rad above the rest (-0.537 rad), instead of '
            '0.4 rad: holding 0.4 rad at yaw 0.5 rad takes 2.495 V of the 2.5 V, so no relay '
            'can swing u1 around it (u1 sits at the limit in 54-71 % of the window and the pitch '
            'stays below its setpoint); -0.137 rad takes 1.36 V (0.0 rad works too, but leaves '
            'u1 0.18 V to the limit); '
            '(3) PID1 Kp 1, Ki 1, Kd 3: the paper\'s PID1 (with N = 100) saturates u1 under a '
            '0.1 V relay, and with a relay small enough not to (0.03 V) the pitch swings only '
            '0.01 rad and the identifier finds the two paths into each output nearly collinear; '
            '(4) steps from the rest (pitch -0.536907, yaw 0 rad) to the operating point, '
            'staggered: pitch at 5 s, yaw 10 s later; settled from 60 s on; then small probe '
            'steps, the experiment\'s own (+0.05 rad pitch at its start, 60 s, +0.1 rad yaw 35 s '
            'later; each experiment takes them and they end with it) from which the identified '
            'record starts (the swing from the rest is far from linear: the exact '
            'linearisation at the operating point predicts the yaw of the relay window with '
            '160 % error after it, 10 % after the probe steps with these relays); '
            '(5) small, unequal relays, 0.02 V on u1 and 0.04 V on u2, relays in 70 s after the '
            'start (130 s): '
            'the TRMS is lightly damped (pitch mode zeta 0.03, yaw mode 0.005 at the operating '
            'point) with Coulomb friction, so its response is close to linear only for small '
            'swings (relays 0.1/0.2 V: 42 % yaw error of the linearisation, 0.02/0.04 V: 10 %); '
            'periods 2.0 s and 2.34 s, corr(u1, u2) 0.09 over the window, no sample at a '
            'limit. PID2 keeps the paper\'s gains'),
        'sample_time': 0.01,
        'pairing': ((0, 0), (1, 1)),
        'gains': ({'kp': 1.0, 'ki': 1.0, 'kd': 3.0, 'n': 100.0},
                  {'kp': 2.0, 'ki': 0.5, 'kd': 5.0, 'n': 100.0}),
        'u_limits': ((-2.5, 2.5), (-2.5, 2.5)),
        'anti_windup': 'back_calculation',
        'bias': (0.0, 0.0),
        # 'before' is the rest, atan(Gy/Gz) = -0.5369066 rad on the model (on a rig: the
        # measured rest pitch); the loops then hold the rest until the steps.
        # The probe steps (+0.05 rad pitch at 60 s, +0.1 rad yaw at 95 s) start from the
        # settled operating point (both outputs within 1e-5 rad from 60 s): the identifier's
        # record starts there (recorder pre_window 73 s), not at the rest, so the large swing
        # from the rest, on which the TRMS is far from linear, stays out of the fit.  35 s
        # after each probe the lightly damped yaw has settled again, so the record holds two
        # steady levels, which pin the four static gains.
        # The probe steps belong to the experiment (experiment_steps, by loop: s after the start,
        # size): each experiment's record holds its own, so a second autotune has them too.  With
        # the start at 60 s and the relays 70 s later, the first experiment is the one of the
        # timed probe steps at 60 s and 95 s and the relays at 130 s that this preset had before.
        'setpoint': {'kind': 'step', 'step_time': 5.0, 'step_delay': (0.0, 10.0),
                     'probe_time': (0.0, 0.0), 'probe_size': (0.0, 0.0),
                     'before': (-0.536907, 0.0), 'after': (-0.137, 0.5)},
        'experiment_steps': ((0.0, 0.05), (35.0, 0.1)),
        'relay': {'height': (0.02, 0.04), 'bias': (0.0, 0.0), 'hysteresis': (0.0, 0.0),
                  'sign': (1, 1), 'delay': (70.0, 70.0)},
        't0': 60.0,
        'window': 50.0,
        'duration': 180.0,
    },
    'OR3': {
        'description': ('Ogunnaike-Ray column, 3 x 3 (trms_sim plant or3, minutes as the time unit), '
                        'P-only loops at about the BLT gains (Luyben 1986: 1.51, -0.295, 2.63): stable, '
                        'settled by 150; common setpoint steps at 5; relays of distinct heights, so that '
                        'the three loops oscillate at their own periods'),
        'sample_time': 0.25,
        'pairing': ((0, 0), (1, 1), (2, 2)),
        'gains': ({'kp': 1.5, 'ki': 0.0, 'kd': 0.0},
                  {'kp': -0.3, 'ki': 0.0, 'kd': 0.0},
                  {'kp': 2.6, 'ki': 0.0, 'kd': 0.0}),
        'u_limits': ((None, None), (None, None), (None, None)),
        'anti_windup': 'back_calculation',
        'bias': (0.0, 0.0, 0.0),
        'setpoint': {'kind': 'step', 'step_time': 5.0, 'step_delay': (0.0, 0.0, 0.0),
                     'probe_time': (0.0, 0.0, 0.0), 'probe_size': (0.0, 0.0, 0.0),
                     'before': (0.0, 0.0, 0.0), 'after': (1.0, 0.5, 1.0)},
        'experiment_steps': ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        'relay': {'height': (0.3, 0.15, 0.2), 'bias': (0.0, 0.0, 0.0), 'hysteresis': (0.0, 0.0, 0.0),
                  'sign': (1, -1, 1), 'delay': (0.0, 0.0, 0.0)},
        't0': 200.0,
        'window': 200.0,
        'duration': 400.0,
    },
}


def _merge(base: dict[str, Any], over: dict[str, Any], path: str) -> None:
    for key, value in over.items():
        if key not in base:
            raise ValueError(f'unknown preset key {path + key!r}; known: {sorted(base)}')
        if isinstance(base[key], dict) and isinstance(value, dict):
            _merge(base[key], value, f'{path}{key}.')
        else:
            base[key] = copy.deepcopy(value)


def get_preset(name: str | dict[str, Any], **overrides) -> dict[str, Any]:
    """Deep copy of a preset with (nested) overrides.

    Parameters
    ----------
    name : str or dict
        A key of :data:`PRESETS` or a preset dict.
    **overrides
        Top-level keys to replace; dict values are merged, e.g.
        ``get_preset('G1', relay={'height': (0.3, 0.1)}, t0=250.0)``.
        ``duration`` follows the relays' start plus ``window`` (:func:`relays_in`) unless given.

    Raises
    ------
    ValueError
        For an unknown preset name or key.
    """
    if isinstance(name, dict):
        preset = copy.deepcopy(name)
    else:
        if name not in PRESETS:
            raise ValueError(f'unknown preset {name!r}; known: {sorted(PRESETS)}')
        preset = copy.deepcopy(PRESETS[name])
    _merge(preset, overrides, '')
    moved = 't0' in overrides or 'window' in overrides or 'delay' in overrides.get('relay', {})
    if moved and 'duration' not in overrides:
        preset['duration'] = relays_in(preset) + preset['window']
    return preset


def make_setpoint(preset: dict[str, Any]) -> Callable:
    """Setpoint callable ``r(t) -> ndarray(n)`` (per output) of a preset of n loops."""
    sp = preset['setpoint']
    kind = sp.get('kind')
    n = len(preset['gains'])
    if kind == 'step':
        delay = sp.get('step_delay', (0.0,) * n)
        return step_setpoint(tuple(sp['step_time'] + d for d in delay),
                             sp['before'], sp['after'], sp.get('probe_time'),
                             sp.get('probe_size', 0.0), outputs=n)
    if kind == 'mixed_sinusoid':
        if n != 2:
            raise ValueError(f"setpoint kind 'mixed_sinusoid' is the paper's two-output profile; "
                             f'the preset has {n} loops')
        return mixed_sinusoid
    if kind == 'constant':
        value = sp['value']
        return step_setpoint(0.0, value, value, outputs=n)
    raise ValueError(f"setpoint kind must be 'step', 'mixed_sinusoid' or 'constant', "
                     f'got {kind!r}')


def make_controller(preset: str | dict[str, Any]) -> DecentralisedRelayPid:
    """Build the controller of a preset (name or dict): n loops, n = ``len(preset['gains'])``.

    Two loops give a :class:`~relay_pid.control.TitoRelayPid`, other n a
    :class:`~relay_pid.control.DecentralisedRelayPid`.

    Examples
    --------
    >>> c = make_controller('G1')
    >>> c.pids[1].gains.kp, c.relays[1].sign, c.dt
    (-0.1, -1, 0.25)
    """
    if isinstance(preset, str):
        preset = get_preset(preset)
    h = preset['sample_time']
    rel = preset['relay']
    pids, relays = [], []
    for i in range(len(preset['gains'])):
        lo, hi = preset['u_limits'][i]
        pids.append(PidController(
            PidGains(**preset['gains'][i]), h,
            u_min=-math.inf if lo is None else lo, u_max=math.inf if hi is None else hi,
            bias=preset['bias'][i], anti_windup=preset['anti_windup']))
        relays.append(Relay(rel['height'][i], hysteresis=rel['hysteresis'][i],
                            bias=rel['bias'][i], sign=rel['sign'][i],
                            dead_time=rel.get('dead_time', (0.0,) * len(preset['gains']))[i]))
    return relay_pid_controller(pids, relays, setpoints=make_setpoint(preset),
                                pairing=preset['pairing'], relay_delays=rel['delay'],
                                relay_phases=relay_phases(preset),
                                experiment_steps=preset.get('experiment_steps'))


def relay_phases(preset: dict[str, Any]) -> tuple[RelayPhase, ...]:
    """The later relay phases of a preset: ``preset['relay']['phases']``, each a dict of ``start``
    (s after t0) and, by loop, ``height`` and optionally ``hysteresis``, ``bias``, ``dead_time``."""
    phases = []
    for phase in preset['relay'].get('phases', ()):
        n = len(phase['height'])
        settings = tuple(RelaySettings(phase['height'][i], phase.get('hysteresis', (0.0,) * n)[i],
                                       phase.get('bias', (0.0,) * n)[i], phase.get('dead_time', (0.0,) * n)[i])
                         for i in range(n))
        phases.append(RelayPhase(phase['start'], settings))
    return tuple(phases)


def relays_in(preset: dict[str, Any]) -> float:
    """When the first relay joins, s: the experiment's start ``t0`` plus the least relay delay."""
    return float(preset['t0']) + min(preset['relay']['delay'])


def static_steps(preset: dict[str, Any]) -> list[float]:
    """
    The times (s, absolute) of the small setpoint steps that pin the static gains: the profile's
    probe steps and the experiment's own steps (``experiment_steps``, after ``t0``), sorted.
    """
    sp = preset['setpoint']
    times = [t for t, size in zip(sp.get('probe_time', ()), sp.get('probe_size', ())) if size != 0.0]
    times += [float(preset['t0']) + t for t, size in preset.get('experiment_steps', ()) if size != 0.0]
    return sorted(times)
