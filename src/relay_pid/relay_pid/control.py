"""Discrete PID, relay and the n-loop relay-PID controller (two loops: TITO).

This module is pure Python + NumPy (no ROS).  It implements the controller
side of the single-run closed-loop relay experiment for square plants with n
inputs and n outputs (n = 2: two-input two-output): n decentralised PID loops
hold the plant at its setpoints and, from the experiment start ``t0``, a relay
is added in parallel to each loop,

.. math::

    u_i(t) = \\mathrm{sat}_i\\bigl(\\mathrm{PID}_i(e_i) + \\mathrm{relay}_i(e_i)\\bigr),
    \\qquad e_i = r_i - y_i,

so that the loops oscillate around their setpoints.

Conventions
-----------
* ``e = r - y`` everywhere (error = setpoint minus measurement).
* A loop whose process gain is negative uses negative PID gains and a relay
  with ``sign=-1``; gains of either sign are accepted.
* Times are in seconds, ``dt`` is the sample time of the controller.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from collections.abc import Sequence
from dataclasses import dataclass
import math
from numbers import Real

import numpy as np

__all__ = [
    'PidGains',
    'PidController',
    'Relay',
    'RelaySettings',
    'RelayPhase',
    'DecentralisedRelayPid',
    'TitoRelayPid',
    'relay_pid_controller',
    'ANTI_WINDUP_MODES',
]

#: Accepted values of ``PidController(anti_windup=...)``.
ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')


def _finite(name: str, value, *, allow_none: bool = False) -> float | None:
    """Return ``value`` as a float, raising a ValueError naming it if not finite."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f'{name} must be a finite real number, got {value!r}') from None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


def _check_states(call: str, values) -> None:
    """Raise a ValueError naming the first non-finite ``(name, value)`` a call would store."""
    for name, value in values:
        if value is not None and not math.isfinite(value):
            raise ValueError(f'{call} would make the {name} {value!r} (too large a value); '
                             'the state is unchanged')


# --------------------------------------------------------------------------- #
# PID gains
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class PidGains:
    """Gains of a parallel-form PID with setpoint weights and derivative filter.

    The control law (continuous time) is

    .. math::

        u = u_0 + k_p (b r - y) + k_i \\int_0^t (r - y)\\,d\\tau + D,
        \\qquad T_f \\dot D + D = k_d \\frac{d}{dt}(c r - y),

    with :math:`T_f = |k_d / (k_p N)|` unless ``tf`` is given explicitly.

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral and derivative gains (parallel form, any sign;
        ``ki`` in units of u / (e s), ``kd`` in u s / e).  All must be finite.
    b : float, default 1
        Setpoint weight of the proportional term.
    c : float, default 0
        Setpoint weight of the derivative term (``c = 0``: derivative on the
        measurement only, no derivative kick on setpoint steps).
    n : float, default 10
        Derivative filter divisor :math:`N` (> 0); used when ``tf`` is None.
    tf : float or None
        Explicit derivative filter time constant :math:`T_f \\ge 0` [s].
        Required when ``kd != 0`` and ``kp == 0`` (then :math:`k_d/(k_p N)`
        is undefined).  ``tf = 0`` gives an unfiltered backward difference.
    tt : float or None
        Tracking time constant :math:`T_t > 0` [s] of the back-calculation
        anti-windup.  None selects the Astrom-Hagglund rule
        :math:`T_t = \\sqrt{T_i T_d}` (PID) or :math:`T_t = T_i` (PI), with
        :math:`T_i = |k_p / k_i|`, :math:`T_d = |k_d / k_p|`; for ``kp == 0``
        the controller falls back to :math:`T_t = dt`.

    Raises
    ------
    ValueError
        If a value is NaN/inf, ``n <= 0``, ``tf < 0``, ``tt <= 0`` or the
        derivative filter is undefined (``kd != 0``, ``kp == 0``, no ``tf``).

    Examples
    --------
    >>> g = PidGains(kp=2.0, ki=0.5, kd=1.0)
    >>> g.derivative_filter_time()
    0.05
    >>> PidGains(kp=-0.1, ki=0.0, kd=0.0).kp       # negative gains are fine
    -0.1
    >>> PidGains(kp=float('nan'), ki=0, kd=0)
    Traceback (most recent call last):
    ...
    ValueError: PidGains.kp must be finite, got nan
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    b: float = 1.0
    c: float = 0.0
    n: float = 10.0
    tf: float | None = None
    tt: float | None = None

    def __post_init__(self):
        for name in ('kp', 'ki', 'kd', 'b', 'c', 'n'):
            object.__setattr__(self, name, _finite(f'PidGains.{name}', getattr(self, name)))
        for name in ('tf', 'tt'):
            object.__setattr__(
                self, name, _finite(f'PidGains.{name}', getattr(self, name), allow_none=True))
        if self.n <= 0.0:
            raise ValueError(f'PidGains.n (derivative filter divisor N) must be > 0, '
                             f'got {self.n!r}')
        if self.tf is not None and self.tf < 0.0:
            raise ValueError(f'PidGains.tf (derivative filter time constant) must be >= 0, '
                             f'got {self.tf!r}')
        if self.tt is not None and self.tt <= 0.0:
            raise ValueError(f'PidGains.tt (tracking time constant) must be > 0, got {self.tt!r}')
        if self.kd != 0.0 and self.kp == 0.0 and self.tf is None:
            raise ValueError(f'PidGains: kd={self.kd!r} with kp=0 needs an explicit tf '
                             '(Tf = kd/(kp*N) is undefined)')

    # Derived quantities ---------------------------------------------------
    def derivative_filter_time(self) -> float:
        """Derivative filter time constant :math:`T_f` [s].

        Returns ``tf`` if given, else :math:`|k_d/(k_p N)|` (0 when ``kd == 0``).
        """
        if self.tf is not None:
            return self.tf
        if self.kd == 0.0:
            return 0.0
        return abs(self.kd / (self.kp * self.n))

    def tracking_time(self, dt: float) -> float:
        """Tracking time constant :math:`T_t` [s] of the back-calculation.

        Parameters
        ----------
        dt : float
            Sample time, used as the fallback when :math:`T_i` is undefined.
        """
        if self.tt is not None:
            return self.tt
        if self.ki == 0.0 or self.kp == 0.0:
            return float(dt)
        ti = abs(self.kp / self.ki)
        if self.kd != 0.0:
            return math.sqrt(ti * abs(self.kd / self.kp))
        return ti


# --------------------------------------------------------------------------- #
# Discrete PID
# --------------------------------------------------------------------------- #
class PidController:
    """Discrete parallel-form PID with setpoint weights, filter and anti-windup.

    Discretisation (backward Euler for every state, sample time :math:`h`)::

        e_k = r_k - y_k
        I_k = I_{k-1} + k_i h e_k                                   (integral)
        D_k = Tf/(Tf+h) D_{k-1} + k_d/(Tf+h) (w_k - w_{k-1}),  w = c r - y
        v_k = u0 + k_p (b r_k - y_k) + I_k + D_k                    (unsaturated)
        u_k = min(max(v_k, u_min), u_max)                           (returned)

    The derivative filter is the backward-Euler image of
    :math:`k_d s / (T_f s + 1)` and is stable for every :math:`T_f \\ge 0`.
    On the first update after construction or :meth:`reset` without ``y`` the
    derivative has no previous sample and is 0 (no derivative kick).

    Anti-windup (``anti_windup``):

    ``'back_calculation'`` (default)
        The integrator is driven by the mismatch between the input actually
        applied and the unsaturated PID output,
        :math:`\\dot I = k_i e + (u_{\\mathrm{applied}} - v)/T_t`, discretised
        by backward Euler, which gives the correction (applied before the next
        sample is integrated)
        :math:`I_k \\leftarrow I_k + \\frac{h}{T_t + h}(u_{\\mathrm{applied},k} - v_k)`.
        The factor :math:`h/(T_t+h) \\in (0, 1)`, so the correction never
        overshoots, whatever :math:`T_t`.
    ``'conditional'``
        Conditional integration (clamping): when the applied input differs
        from the unsaturated output and the last increment :math:`k_i h e_k`
        pushed further into the saturation, that increment is removed.
    ``'none'``
        No anti-windup.

    Anti-windup acts only when ``ki != 0``: for a P or PD controller the
    integrator is a constant offset (set by :meth:`reset` or bumpless gain
    changes) and must not drift during saturation.

    By default the applied input is the controller's own saturated output.
    When something else is added before the actuator (the relay of the relay
    experiment), call :meth:`track` after :meth:`update` with the total
    applied input and the part not produced by this PID, so that
    anti-windup sees what the actuator actually got.

    Parameters
    ----------
    gains : PidGains
        Controller gains.
    dt : float
        Sample time [s] (> 0).
    u_min, u_max : float, default -inf, +inf
        Output limits (``u_min < u_max``); infinite means unlimited.
    bias : float, default 0
        Output bias / feedforward offset :math:`u_0` (e.g. the steady-state
        input around which the loop operates).
    anti_windup : {'back_calculation', 'conditional', 'none'}
        Anti-windup scheme, see above.

    Examples
    --------
    A P controller (kp = 2) with bias 0.5:

    >>> pid = PidController(PidGains(kp=2.0), dt=0.1, bias=0.5)
    >>> pid.update(r=1.0, y=0.25)
    2.0
    >>> pid = PidController(PidGains(kp=0.0, ki=1.0), dt=0.5, u_max=1.0)
    >>> [pid.update(1.0, 0.0) for _ in range(3)]
    [0.5, 1.0, 1.0]
    """

    def __init__(self, gains: PidGains, dt: float, u_min: float = -math.inf,
                 u_max: float = math.inf, bias: float = 0.0,
                 anti_windup: str = 'back_calculation'):
        if not isinstance(gains, PidGains):
            raise ValueError(f'gains must be a PidGains instance, got {type(gains).__name__}')
        dt = _finite('PidController.dt', dt)
        if dt <= 0.0:
            raise ValueError(f'PidController.dt (sample time) must be > 0, got {dt!r}')
        u_min = float(u_min)
        u_max = float(u_max)
        if math.isnan(u_min) or math.isnan(u_max):
            raise ValueError(f'PidController limits must not be NaN, got u_min={u_min!r}, '
                             f'u_max={u_max!r}')
        if not u_min < u_max:
            raise ValueError(f'PidController needs u_min < u_max, got u_min={u_min!r}, '
                             f'u_max={u_max!r}')
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f'PidController.anti_windup must be one of {ANTI_WINDUP_MODES}, '
                             f'got {anti_windup!r}')
        self._gains = gains
        self._dt = dt
        self._u_min = u_min
        self._u_max = u_max
        self._bias = _finite('PidController.bias', bias)
        self._anti_windup = anti_windup
        self.reset()

    # ------------------------------------------------------------------ #
    # Properties
    # ------------------------------------------------------------------ #
    @property
    def gains(self) -> PidGains:
        """Current gains (change them with :meth:`set_gains`)."""
        return self._gains

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def limits(self) -> tuple[float, float]:
        """Output limits ``(u_min, u_max)``."""
        return self._u_min, self._u_max

    @property
    def anti_windup(self) -> str:
        """Anti-windup scheme name."""
        return self._anti_windup

    @property
    def bias(self) -> float:
        """Output bias / feedforward :math:`u_0` (settable; a change is a step)."""
        return self._bias

    @bias.setter
    def bias(self, value: float) -> None:
        self._bias = _finite('PidController.bias', value)

    @property
    def integral(self) -> float:
        """Integrator state :math:`I` (in output units, anti-windup applied)."""
        self._commit()
        return self._i

    @property
    def derivative(self) -> float:
        """Filtered derivative term :math:`D` of the last update."""
        return self._d

    @property
    def unsaturated(self) -> float | None:
        """Unsaturated output :math:`v_k` of the last update (None before any)."""
        return self._v

    @property
    def output(self) -> float | None:
        """Saturated output :math:`u_k` of the last update (None before any)."""
        return self._u

    def saturate(self, u: float) -> float:
        """Clip ``u`` to the output limits."""
        return min(max(float(u), self._u_min), self._u_max)

    # ------------------------------------------------------------------ #
    # Core
    # ------------------------------------------------------------------ #
    def reset(self, u: float | None = None, y: float | None = None,
              r: float | None = None) -> None:
        """Reset the states, optionally for a bumpless start at a known input.

        Parameters
        ----------
        u : float, optional
            Input to continue from: the integrator is set so that an update
            with the same ``r`` and ``y`` returns ``u`` (plus one integral
            increment :math:`k_i h e`).  Without ``u`` the integrator is 0.
        y : float, optional
            Current measurement.  It initialises the derivative's previous
            sample (no derivative kick) and the proportional part of the
            bumpless start.  Without it the proportional part is taken as 0.
        r : float, optional
            Current setpoint; defaults to ``y`` (the loop is at its setpoint).

        Notes
        -----
        With ``u`` given, :math:`I = u - u_0 - k_p (b r - y)`.  For a P-only
        controller this is the classic manual reset: the loop then runs as
        :math:`u = u + k_p e` around the given input.
        """
        u = _finite('PidController.reset u', u, allow_none=True)
        y = _finite('PidController.reset y', y, allow_none=True)
        r = _finite('PidController.reset r', r, allow_none=True)
        g = self._gains
        rr = None if y is None else (y if r is None else r)
        w_prev = None if y is None else g.c * rr - y
        p = 0.0 if y is None else g.kp * (g.b * rr - y)
        i = 0.0 if u is None else u - self._bias - p
        _check_states(f'PidController.reset(u={u!r}, y={y!r}, r={r!r})',
                      (('integral', i), ('derivative sample', w_prev)))
        self._d = 0.0
        self._v = None
        self._u = None
        self._r = rr
        self._y = y
        self._di = 0.0
        self._pending = None      # (u_applied, offset) awaiting anti-windup commit
        self._w_prev = w_prev
        self._i = i

    def update(self, r: float, y: float) -> float:
        """Advance one sample and return the saturated output :math:`u_k`.

        Parameters
        ----------
        r : float
            Setpoint :math:`r_k`.
        y : float
            Measurement :math:`y_k`.

        Returns
        -------
        float
            :math:`u_k = \\mathrm{sat}(v_k)`; :attr:`unsaturated` holds
            :math:`v_k`.

        Raises
        ------
        ValueError
            If ``r`` or ``y`` is not finite, or so large that the error, the integral, the
            derivative or the output would not be finite (e.g. ``y = 1e308``); the state is
            then unchanged, so the next update with sane values goes on from the last one.
        """
        r = _finite('PidController.update r', r)
        y = _finite('PidController.update y', y)
        g = self._gains
        h = self._dt
        # Everything is computed before anything is stored: a value that overflows a term
        # must not leave a NaN or Inf behind, which every later sample would inherit.
        e = r - y
        di = g.ki * h * e
        i = self._committed_integral() + di
        w = g.c * r - y
        if self._w_prev is None:
            d = 0.0
        else:
            tf = g.derivative_filter_time()
            d = (tf * self._d + g.kd * (w - self._w_prev)) / (tf + h)
        v = self._bias + g.kp * (g.b * r - y) + i + d
        _check_states(f'PidController.update(r={r!r}, y={y!r})',
                      (('error', e), ('integral', i), ('derivative', d), ('output', v)))
        u = self.saturate(v)
        self._i = i
        self._d = d
        self._w_prev = w
        self._r, self._y = r, y
        self._di = di
        self._v = v
        self._u = u
        self._pending = (u, 0.0)
        return u

    def track(self, u_applied: float, offset: float = 0.0) -> None:
        """Tell anti-windup which input was actually applied at the last update.

        Parameters
        ----------
        u_applied : float
            Total input the actuator received at the last sample (after every
            addition and limit).
        offset : float, default 0
            Part of ``u_applied`` that is not produced by this PID (e.g. the
            relay output).  Anti-windup sees the mismatch
            :math:`(u_{\\mathrm{applied}} - \\mathrm{offset}) - v_k`, which is 0
            whenever the sum was not limited.

        Raises
        ------
        RuntimeError
            If called before any :meth:`update` since the last reset.
        ValueError
            If a value is not finite, or the anti-windup correction it implies would not be;
            the previous report then stands.
        """
        if self._v is None:
            raise RuntimeError('PidController.track called before update')
        u_applied = _finite('PidController.track u_applied', u_applied)
        offset = _finite('PidController.track offset', offset)
        # Checked now, not when the correction is applied at the next update: a correction
        # that overflows would otherwise make every later update fail.
        _check_states(f'PidController.track(u_applied={u_applied!r}, offset={offset!r})',
                      (('mismatch', (u_applied - offset) - self._v),
                       ('integral', self._committed_integral((u_applied, offset)))))
        self._pending = (u_applied, offset)

    def set_gains(self, new: PidGains) -> None:
        """Change the gains bumplessly.

        The integrator absorbs the change of the proportional term at the last
        (r, y), :math:`I \\leftarrow I + k_p^{old}(b^{old} r - y) -
        k_p^{new}(b^{new} r - y)`, and the derivative's previous sample is
        re-expressed with the new ``c``; so an update with unchanged r and y
        continues from the last output (only the new integral increment is
        added).  The integrator is kept in output units, so a change of ``ki``
        alone never makes the output jump.

        Parameters
        ----------
        new : PidGains
            The new gains.
        """
        if not isinstance(new, PidGains):
            raise ValueError(f'set_gains needs a PidGains instance, got {type(new).__name__}')
        old = self._gains
        i = self._committed_integral()
        w_prev = self._w_prev
        if self._r is not None:
            r, y = self._r, self._y
            i += old.kp * (old.b * r - y) - new.kp * (new.b * r - y)
            if w_prev is not None:
                w_prev = new.c * r - y
        _check_states(f'PidController.set_gains({new!r})',
                      (('integral', i), ('derivative sample', w_prev)))
        self._pending = None
        self._i = i
        self._w_prev = w_prev
        self._gains = new

    # ------------------------------------------------------------------ #
    def _commit(self) -> None:
        """Apply the anti-windup correction for the last update (once)."""
        self._i = self._committed_integral()
        self._pending = None

    def _committed_integral(self, pending: tuple[float, float] | None = None) -> float:
        """Integrator after the anti-windup correction of ``pending`` (default: the one due).

        Changes nothing, so a caller can check the result before storing it.
        """
        if pending is None:
            pending = self._pending
        if pending is None:
            return self._i
        u_applied, offset = pending
        g = self._gains
        if g.ki == 0.0 or self._anti_windup == 'none':
            return self._i
        mismatch = (u_applied - offset) - self._v
        if mismatch == 0.0:
            return self._i
        if self._anti_windup == 'back_calculation':
            tt = g.tracking_time(self._dt)
            return self._i + self._dt / (tt + self._dt) * mismatch
        # conditional integration
        if self._di * mismatch < 0.0:
            return self._i - self._di
        return self._i


# --------------------------------------------------------------------------- #
# Relay
# --------------------------------------------------------------------------- #
class Relay:
    """Relay with hysteresis, bias (asymmetry), sign and a dead time in series.

    With state :math:`s \\in \\{-1, +1\\}` the output is

    .. math::

        \\mathrm{relay}(e) = \\beta + \\sigma d s, \\qquad
        s \\leftarrow \\begin{cases} +1 & e > \\varepsilon \\\\
                                    -1 & e < -\\varepsilon \\\\
                                    s  & |e| \\le \\varepsilon \\end{cases}

    (height :math:`d`, hysteresis :math:`\\varepsilon`, bias :math:`\\beta`,
    sign :math:`\\sigma`).  With :math:`\\sigma = -1` (negative process gain)
    a positive error gives :math:`\\beta - d`.  The initial state is chosen
    from the first error: :math:`s = +1` if :math:`e \\ge 0`, else -1 (this
    holds inside the hysteresis band too).  :meth:`reset` forgets the state.

    With a dead time :math:`\\theta > 0` the output at time :math:`t` is the one decided at
    :math:`t - \\theta` (the state then in effect; :math:`\\beta` alone before the first
    decision is that old).  A dead time in series moves the oscillation of a relay loop: with
    the describing function :math:`N(a) = 4d / (\\pi a)` the loop oscillates where
    :math:`\\arg G(j\\omega) - \\omega\\theta = -\\pi`, so at a lower frequency than the plain
    relay's ultimate point (one of the relay variants of the multiple-point autotuning
    literature; hysteresis moves it likewise, to :math:`\\arg G = -\\pi + \\arcsin(\\varepsilon/a)`).
    The times are those the caller gives (:meth:`__call__`'s ``t``); with no dead time they
    may be left out.

    Parameters
    ----------
    height : float
        Relay amplitude :math:`d > 0`.
    hysteresis : float, default 0
        Half-width :math:`\\varepsilon \\ge 0` of the hysteresis band.
    bias : float, default 0
        Output bias :math:`\\beta`; the output is :math:`\\beta \\pm d`.
    sign : {+1, -1}, default +1
        Sign of the loop's process gain.
    dead_time : float, default 0
        Dead time :math:`\\theta \\ge 0` [s] between the relay's decision and its output.

    Examples
    --------
    >>> relay = Relay(height=1.0, hysteresis=0.1)
    >>> [relay(e) for e in (0.05, 0.2, 0.0, -0.05, -0.2, 0.05, 0.11)]
    [1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0]
    >>> relay = Relay(height=0.5, bias=0.2, sign=-1)
    >>> [relay(e) for e in (1.0, -1.0)]
    [-0.3, 0.7]
    """

    def __init__(self, height: float, hysteresis: float = 0.0, bias: float = 0.0,
                 sign: int = 1, dead_time: float = 0.0):
        if sign not in (1, -1) or isinstance(sign, bool):
            raise ValueError(f'Relay.sign must be +1 or -1, got {sign!r}')
        self.sign = int(sign)
        self.configure(RelaySettings(height, hysteresis, bias, dead_time))
        self._state: int | None = None
        self._output: float | None = None
        # (time, state) at each decision that changed the state, oldest first, pruned to the one
        # in effect at the delayed time: a tuple, so that a shallow copy is a snapshot
        self._switches: tuple = ()

    @property
    def settings(self) -> 'RelaySettings':
        """Height, hysteresis, bias and dead time as one value."""
        return RelaySettings(self.height, self.hysteresis, self.bias, self.dead_time)

    def configure(self, settings: 'RelaySettings') -> None:
        """Take new settings (a relay phase); the state and the pending decisions are kept."""
        if not isinstance(settings, RelaySettings):
            raise ValueError(f'Relay.configure needs RelaySettings, got {settings!r}')
        self.height = settings.height
        self.hysteresis = settings.hysteresis
        self.bias = settings.bias
        self.dead_time = settings.dead_time

    @property
    def state(self) -> int | None:
        """Current switching state :math:`s` (+1/-1) or None before the first call."""
        return self._state

    @property
    def output(self) -> float | None:
        """Last output or None before the first call."""
        return self._output

    def reset(self) -> None:
        """Forget the state and the pending decisions: the next error chooses the state again."""
        self._state = None
        self._output = None
        self._switches = ()

    def __call__(self, e: float, t: float | None = None) -> float:
        """Return the relay output for the error ``e`` at time ``t`` (and update the state).

        ``t`` [s] is needed with a dead time (non-decreasing from call to call).
        """
        e = _finite('Relay error', e)
        if self.dead_time > 0.0 and t is None:
            raise ValueError(f'Relay with dead_time {self.dead_time!r} needs the time of each call')
        if t is not None:
            t = _finite('Relay time', t)
        if self._state is None:
            state = 1 if e >= 0.0 else -1
        elif e > self.hysteresis:
            state = 1
        elif e < -self.hysteresis:
            state = -1
        else:
            state = self._state
        if state != self._state:
            self._switches = self._switches + ((t, state),)
        self._state = state
        if self.dead_time > 0.0:
            # the decision in effect at t - theta (to a millionth of theta, against rounding)
            due = t - self.dead_time * (1.0 - 1e-6)
            switches = self._switches
            k = len(switches) - 1
            while k >= 0 and (switches[k][0] is None or switches[k][0] > due):
                k -= 1
            if k > 0:
                self._switches = switches[k:]
            delayed = switches[k][1] if k >= 0 else 0
        else:
            # the last two switches: a phase that brings a dead time in knows the state before
            # the last switch too
            delayed = state
            if len(self._switches) > 2:
                self._switches = self._switches[-2:]
        self._output = self.bias + self.sign * self.height * delayed
        return self._output

    def __repr__(self) -> str:
        delay = f', dead_time={self.dead_time!r}' if self.dead_time else ''
        return (f'Relay(height={self.height!r}, hysteresis={self.hysteresis!r}, '
                f'bias={self.bias!r}, sign={self.sign!r}{delay})')


@dataclass(frozen=True)
class RelaySettings:
    """The settings of one relay phase: height d > 0, hysteresis >= 0, bias, dead time >= 0 [s]."""

    height: float
    hysteresis: float = 0.0
    bias: float = 0.0
    dead_time: float = 0.0

    def __post_init__(self):
        height = _finite('Relay.height', self.height)
        if height <= 0.0:
            raise ValueError(f'Relay.height must be > 0, got {self.height!r}')
        hysteresis = _finite('Relay.hysteresis', self.hysteresis)
        if hysteresis < 0.0:
            raise ValueError(f'Relay.hysteresis must be >= 0, got {self.hysteresis!r}')
        dead_time = _finite('Relay.dead_time', self.dead_time)
        if dead_time < 0.0:
            raise ValueError(f'Relay.dead_time must be >= 0, got {self.dead_time!r}')
        object.__setattr__(self, 'height', height)
        object.__setattr__(self, 'hysteresis', hysteresis)
        object.__setattr__(self, 'bias', _finite('Relay.bias', self.bias))
        object.__setattr__(self, 'dead_time', dead_time)


@dataclass(frozen=True)
class RelayPhase:
    """From ``start`` seconds after t0 on, loop i's relay runs with ``settings[i]``."""

    start: float
    settings: tuple

    def __post_init__(self):
        start = _finite('RelayPhase.start', self.start)
        if start <= 0.0:
            raise ValueError(f'RelayPhase.start must be > 0 s after t0 (the first phase is the '
                             f"relays' own settings), got {self.start!r}")
        settings = tuple(self.settings)
        if not settings or not all(isinstance(v, RelaySettings) for v in settings):
            raise ValueError(f'RelayPhase.settings must be one RelaySettings per loop, got {self.settings!r}')
        object.__setattr__(self, 'start', start)
        object.__setattr__(self, 'settings', settings)


# --------------------------------------------------------------------------- #
# n loops with relays in parallel
# --------------------------------------------------------------------------- #
SetpointSpec = Callable[[float], Sequence[float]] | Sequence[float | Callable[[float], float]]

_NUMBER_WORDS = ('zero', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine')


def _number(n: int) -> str:
    """``n`` in words up to nine (the messages of two loops read 'two values'), digits beyond."""
    return _NUMBER_WORDS[n] if 0 <= n < len(_NUMBER_WORDS) else str(n)


def _how_many(n: int, noun: str) -> str:
    """'one finite value', 'three finite values': a count of ``noun`` for a message."""
    return f'{_number(n)} {noun}' + ('' if n == 1 else 's')


def _indices(n: int) -> str:
    """'0', '0 and 1', '0, 1 and 2': the indices 0 .. n-1 for a message."""
    names = [str(i) for i in range(n)]
    return names[0] if n == 1 else ', '.join(names[:-1]) + ' and ' + names[-1]


class DecentralisedRelayPid:
    """n decentralised PID loops (n >= 1) with a relay switched in parallel to each.

    Loop ``i`` (``i = 0 .. n-1``) measures ``y[pairing[i][0]]`` and drives ``u[pairing[i][1]]``:

    .. math::

        e_i = r_{m_i} - y_{m_i}, \\qquad
        u_{a_i} = \\mathrm{sat}_i\\bigl(v_i + \\rho_i\\,\\mathrm{relay}_i(e_i)\\bigr),

    where :math:`v_i` is the unsaturated output of ``pids[i]``, :math:`\\rho_i`
    is 1 while loop i's relay is in and 0 otherwise, and
    :math:`\\mathrm{sat}_i` are ``pids[i]``'s limits.  The PID is then told the
    applied input (:meth:`PidController.track` with the relay output as
    offset), so anti-windup sees the real actuator input.  The pairing is a
    permutation pairing: :math:`i \\mapsto m_i` and :math:`i \\mapsto a_i` are
    both permutations of :math:`0 .. n-1`, so the plant is square (n inputs,
    n outputs) and each input is driven by exactly one loop.

    Setpoints are indexed by **output**: ``setpoint(t)[j]`` is the setpoint
    of ``y[j]``; PIDs, relays and delays are indexed by **loop**.

    Experiment timing: :meth:`start_experiment` arms the relays; loop ``i``'s
    relay joins at the first update with
    :math:`t_k \\ge t_{start} + \\delta_i` (within ``1e-6 dt``), and on the
    next update at the earliest.  :attr:`t0` is the time of the first update
    with any relay in (loop delays are relative to the arm time, so with
    :math:`\\delta = (0, \\delta_2, ...)` :attr:`t0` is loop 1's start).  Each
    relay is reset when it joins, so its first error chooses its initial state.

    Parameters
    ----------
    pids : sequence of n PidController
        Loop controllers (their ``dt`` should be the update period); their
        number sets n.
    relays : sequence of n Relay
        Loop relays (different heights/bias/hysteresis make the loops
        oscillate at different frequencies, which is what separates the
        n x n paths in the record).
    setpoints : callable or sequence of n (float or callable), default all 0
        ``f(t) -> (r_1, ..., r_n)`` or per-output constants / callables of time.
    pairing : sequence of n (int, int), default ((0, 0), (1, 1), ...)
        ``(measured output, driven input)`` of each loop; each of the
        outputs and inputs must be used exactly once.
    relay_delays : sequence of n float, default all 0
        Per-loop switch-in delay [s] after the experiment start.
    history : int, default 20000
        Number of recent samples kept for :meth:`is_settled`.
    max_abs_output : sequence of n float, default all inf
        Per-loop bound on the magnitude of the measured output: a measurement beyond it is
        no plausible reading of the plant (a corrupted sample), and :meth:`update` refuses it
        before it reaches any state (see :meth:`check_outputs`).
    relay_phases : sequence of RelayPhase, default none
        Later phases of one experiment: from ``phase.start`` seconds after :attr:`t0` on,
        loop i's relay runs with ``phase.settings[i]`` (height, hysteresis, bias, dead time);
        before the first phase's start, and again after :meth:`stop_experiment`, the relays'
        own settings.  Phases at other heights, hystereses and dead times put other frequencies
        into one record (see :class:`Relay`); a relay keeps its state across a phase change.
    experiment_steps : sequence of n (float, float), default none
        Setpoint steps that belong to each experiment, by loop: ``(time, size)`` adds ``size``
        to the setpoint of the output loop i measures from ``time`` seconds after
        :meth:`start_experiment` until the experiment ends (:meth:`stop_experiment`).  With the
        relays' switch-in delays (``relay_delays``) after them, every experiment's record holds
        its own steps and the steady levels after them, which pin the static gains at the
        operating point however many experiments ran before (a profile's timed probe steps come
        once).  ``size`` 0: no step.

    Notes
    -----
    :meth:`update` and :meth:`track` either complete or raise with every state (PIDs,
    relays, experiment timing) as it was, so one bad sample never outlives its own update.

    Examples
    --------
    Three P loops, loop i measuring y[i] and driving u[(i + 1) mod 3], relays in from t = 0:

    >>> pids = [PidController(PidGains(kp), 0.1) for kp in (1.0, 2.0, 3.0)]
    >>> c = DecentralisedRelayPid(pids, [Relay(0.5) for _ in range(3)],
    ...                           setpoints=(1.0, 1.0, 1.0), pairing=((0, 1), (1, 2), (2, 0)))
    >>> c.start_experiment(0.0)
    0.0
    >>> c.update(0.0, [0.0, 0.5, 2.0])[0].tolist()
    [-3.5, 1.5, 1.5]
    """

    #: The number of loops the class is made for (None: any n >= 1, set by ``pids``).
    REQUIRED_LOOPS: int | None = None

    def __init__(self, pids: Sequence[PidController], relays: Sequence[Relay],
                 setpoints: SetpointSpec | None = None,
                 pairing: Sequence[Sequence[int]] | None = None,
                 relay_delays: Sequence[float] | None = None, history: int = 20000,
                 max_abs_output: Sequence[float] | None = None,
                 relay_phases: Sequence[RelayPhase] = (),
                 experiment_steps: Sequence[Sequence[float]] | None = None):
        name = type(self).__name__
        pids = tuple(pids)
        relays = tuple(relays)
        required = self.REQUIRED_LOOPS
        if (len(pids) < 1 if required is None else len(pids) != required) \
                or not all(isinstance(p, PidController) for p in pids):
            need = 'at least one' if required is None else _number(required)
            raise ValueError(f'{name} needs {need} PidController, got {pids!r}')
        n = len(pids)
        if len(relays) != n or not all(isinstance(r, Relay) for r in relays):
            raise ValueError(f'{name} needs {_number(n)} Relay, got {relays!r}')
        self._n = n
        if pairing is None:
            pairing = tuple((i, i) for i in range(n))
        try:
            pairing = tuple((int(m), int(a)) for m, a in pairing)
        except (TypeError, ValueError):
            layout = ', '.join(['(out, in)'] * n) + (',' if n == 1 else '')
            raise ValueError(f'pairing must be ({layout}), got {pairing!r}') from None
        if (len(pairing) != n or sorted(p[0] for p in pairing) != list(range(n))
                or sorted(p[1] for p in pairing) != list(range(n))):
            raise ValueError(f'pairing must use each output and each input ({_indices(n)}) '
                             f'exactly once, got {pairing!r}')
        history = int(history)
        if history < 1:
            raise ValueError(f'history must be >= 1, got {history!r}')
        self._pids = pids
        self._relays = relays
        self._pairing = pairing
        self.relay_delays = (0.0,) * n if relay_delays is None else relay_delays
        self.max_abs_output = (math.inf,) * n if max_abs_output is None else max_abs_output
        self.set_setpoints((0.0,) * n if setpoints is None else setpoints)
        self._history: deque = deque(maxlen=history)
        self._last_t: float | None = None
        self._armed_at: float | None = None
        self._active = [False] * n
        self._relay_start: list = [None] * n
        self._t0: float | None = None
        self._last_u: np.ndarray | None = None
        self._phase = 0                     # the running phase (0: the relays' own settings)
        self._own_settings: tuple | None = None
        self.relay_phases = relay_phases
        self.experiment_steps = ((0.0, 0.0),) * n if experiment_steps is None else experiment_steps

    # ------------------------------------------------------------------ #
    @property
    def loops(self) -> int:
        """The number of loops n (= inputs = outputs)."""
        return self._n

    @property
    def pids(self) -> tuple[PidController, ...]:
        """The loop PIDs (by loop)."""
        return self._pids

    @property
    def relays(self) -> tuple[Relay, ...]:
        """The loop relays (by loop)."""
        return self._relays

    @property
    def pairing(self) -> tuple[tuple[int, int], ...]:
        """``((measured output, driven input), ...)`` by loop."""
        return self._pairing

    @property
    def dt(self) -> float:
        """Sample time of loop 1's PID [s]."""
        return self._pids[0].dt

    @property
    def relay_delays(self) -> tuple[float, ...]:
        """Per-loop switch-in delay [s] (settable while no experiment runs)."""
        return self._delays

    @relay_delays.setter
    def relay_delays(self, value: Sequence[float]) -> None:
        value = tuple(value)
        if len(value) != self._n:
            raise ValueError(f'relay_delays needs {_how_many(self._n, "value")}, got {value!r}')
        value = tuple(_finite(f'relay_delays[{i}]', v) for i, v in enumerate(value))
        if min(value) < 0.0:
            raise ValueError(f'relay_delays must be >= 0, got {value!r}')
        self._delays = value

    @property
    def relay_phases(self) -> tuple[RelayPhase, ...]:
        """The later relay phases of an experiment (settable while no experiment runs)."""
        return self._phases

    @relay_phases.setter
    def relay_phases(self, value: Sequence[RelayPhase]) -> None:
        if self._armed_at is not None:
            raise RuntimeError('relay_phases cannot change while an experiment runs')
        phases = tuple(value)
        last = 0.0
        for k, phase in enumerate(phases):
            if not isinstance(phase, RelayPhase):
                raise ValueError(f'relay_phases[{k}] must be a RelayPhase, got {phase!r}')
            if len(phase.settings) != self._n:
                raise ValueError(f'relay_phases[{k}] needs {_how_many(self._n, "RelaySettings")} '
                                 f'(by loop), got {len(phase.settings)}')
            if not phase.start > last:
                raise ValueError(f'relay_phases[{k}].start {phase.start!r} must be after the previous '
                                 f'phase start {last!r} (starts in s after t0, increasing)')
            last = phase.start
        self._phases = phases

    @property
    def experiment_steps(self) -> tuple[tuple[float, float], ...]:
        """``(time after start_experiment [s], size)`` of each loop's experiment step (settable while
        no experiment runs)."""
        return self._experiment_steps

    @experiment_steps.setter
    def experiment_steps(self, value: Sequence[Sequence[float]]) -> None:
        if self._armed_at is not None:
            raise RuntimeError('experiment_steps cannot change while an experiment runs')
        try:
            steps = tuple((float(time), float(size)) for time, size in value)
        except (TypeError, ValueError):
            raise ValueError(f'experiment_steps must be {_how_many(self._n, "(time, size) pair")} (by loop), '
                             f'got {value!r}') from None
        if len(steps) != self._n:
            raise ValueError(f'experiment_steps needs {_how_many(self._n, "(time, size) pair")} (by loop), '
                             f'got {value!r}')
        for i, (time, size) in enumerate(steps):
            _finite(f'experiment_steps[{i}] time', time)
            _finite(f'experiment_steps[{i}] size', size)
            if time < 0.0:
                raise ValueError(f'experiment_steps[{i}] time must be >= 0 s after the start, got {time!r}')
        self._experiment_steps = steps

    @property
    def relay_phase(self) -> int:
        """The running relay phase, 1 .. len(relay_phases) + 1 (0 while no relay is in)."""
        return self._phase + 1 if self._t0 is not None and self._armed_at is not None else 0

    @property
    def max_abs_output(self) -> tuple[float, ...]:
        """Per-loop bound on ``|y|`` of the measured output (settable; inf: none)."""
        return self._max_abs

    @max_abs_output.setter
    def max_abs_output(self, value: Sequence[float]) -> None:
        value = tuple(value)
        if len(value) != self._n:
            raise ValueError(f'max_abs_output needs {_how_many(self._n, "value")} (by loop), '
                             f'got {value!r}')
        bounds = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (Real, np.floating, np.integer)) \
                    or math.isnan(v) or not v > 0.0:
                raise ValueError(f'max_abs_output[{i}] must be > 0 (inf: no bound), got {v!r}')
            bounds.append(float(v))
        self._max_abs = tuple(bounds)

    def check_outputs(self, y: Sequence[float]) -> np.ndarray:
        """Return ``y`` as an array, or raise a ValueError naming the implausible value.

        A measurement must be n finite values, each loop's within
        ``|y| <= max_abs_output``; nothing is changed either way.
        """
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (self._n,) or not np.all(np.isfinite(y)):
            raise ValueError(f'update y must be {_how_many(self._n, "finite value")}, got {y!r}')
        for i, (m, _) in enumerate(self._pairing):
            if abs(y[m]) > self._max_abs[i]:
                raise ValueError(f'y{m + 1} = {float(y[m])!r} is beyond the plausible bound '
                                 f'+-{self._max_abs[i]!r} of loop {i + 1} (max_abs_output)')
        return y

    @property
    def experiment_running(self) -> bool:
        """True from :meth:`start_experiment` until :meth:`stop_experiment`."""
        return self._armed_at is not None

    @property
    def relay_states(self) -> tuple[bool, ...]:
        """Whether each loop's relay is in (by loop)."""
        return tuple(self._active)

    @property
    def relay_start_times(self) -> tuple[float | None, ...]:
        """Time of the first update with each loop's relay in (by loop)."""
        return tuple(self._relay_start)

    @property
    def t0(self) -> float | None:
        """Time of the first update with a relay in (None before that)."""
        return self._t0

    @property
    def last_time(self) -> float | None:
        """Time of the last update (None before any)."""
        return self._last_t

    def set_setpoints(self, setpoints: SetpointSpec) -> None:
        """Replace the setpoints (a callable of time or n constants/callables)."""
        if callable(setpoints):
            self._sp = setpoints
        else:
            sp = tuple(setpoints)
            if len(sp) != self._n:
                raise ValueError(f'setpoints needs {_how_many(self._n, "value")} or a callable, '
                                 f'got {setpoints!r}')
            for j, s in enumerate(sp):
                if not callable(s):
                    _finite(f'setpoints[{j}]', s)
            self._sp = sp

    def setpoint(self, t: float) -> np.ndarray:
        """Setpoints of ``(y[0], ..., y[n-1])`` at time ``t`` (a running experiment's steps in)."""
        if callable(self._sp):
            r = np.asarray(self._sp(t), dtype=float).reshape(-1)
        else:
            r = np.array([s(t) if callable(s) else s for s in self._sp], dtype=float)
        if r.shape != (self._n,) or not np.all(np.isfinite(r)):
            raise ValueError(f'setpoint at t={t!r} must be {_how_many(self._n, "finite value")}, '
                             f'got {r!r}')
        if self._armed_at is not None:
            tol = 1e-6 * self.dt
            for (m, _), (time, size) in zip(self._pairing, self._experiment_steps):
                if size and t >= self._armed_at + time - tol:
                    r[m] += size
        return r

    # ------------------------------------------------------------------ #
    def reset(self) -> None:
        """Reset PIDs, relays, the clock, the history and the experiment."""
        for p in self._pids:
            p.reset()
        for r in self._relays:
            r.reset()
        self._history.clear()
        self._last_t = None
        self._armed_at = None
        self._active = [False] * self._n
        self._relay_start = [None] * self._n
        self._t0 = None
        self._last_u = None
        self._own_phase()

    def _own_phase(self) -> None:
        """Give the relays back their own settings after a later phase."""
        if self._phase and self._own_settings is not None:
            for relay, own in zip(self._relays, self._own_settings):
                relay.configure(own)
        self._phase = 0

    def start_experiment(self, t: float, delays: Sequence[float] | None = None) -> float:
        """Arm the relays from time ``t`` (in from the next update at the earliest).

        Parameters
        ----------
        t : float
            Experiment start time [s]: loop i's relay joins at the first update
            with :math:`t_k \\ge t + \\delta_i`.
        delays : sequence of n float, optional
            Per-loop switch-in delays; replaces :attr:`relay_delays`.

        Returns
        -------
        float
            The predicted :math:`t_0` (first update with a relay in), assuming
            updates every :attr:`dt` from the last one (or ``t`` itself before
            any update).  :attr:`t0` holds the actual time once it happened.

        Raises
        ------
        RuntimeError
            If an experiment is already running.
        """
        t = _finite('start_experiment t', t)
        if self._armed_at is not None:
            raise RuntimeError('an experiment is already running; call stop_experiment first')
        if delays is not None:
            self.relay_delays = delays
        self._armed_at = t
        self._active = [False] * self._n
        self._relay_start = [None] * self._n
        self._t0 = None
        self._own_phase()
        self._own_settings = tuple(r.settings for r in self._relays)
        first = t + min(self._delays)
        if self._last_t is None:
            return first
        h = self.dt
        n = max(1, math.ceil((first - self._last_t) / h - 1e-6))
        return self._last_t + n * h

    def stop_experiment(self) -> None:
        """Switch every relay out from the next update (t0 keeps its value)."""
        self._armed_at = None
        self._active = [False] * self._n
        self._own_phase()

    def update(self, t: float, y: Sequence[float]) -> tuple[np.ndarray, bool]:
        """One control step.

        Parameters
        ----------
        t : float
            Sample time instant [s] (non-decreasing).
        y : array_like, shape (n,)
            Measured outputs ``(y[0], ..., y[n-1])``.

        Returns
        -------
        u : ndarray, shape (n,)
            Applied inputs ``(u[0], ..., u[n-1])`` after limits.
        relay_active : bool
            True if at least one relay was in at this update.

        Raises
        ------
        ValueError
            If ``t`` goes back, ``y`` is not n finite values or is beyond
            :attr:`max_abs_output`, or a loop's PID refuses the sample; nothing has changed
            then.
        """
        t = _finite('update t', t)
        y = self.check_outputs(y)
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f'update t={t!r} is before the last update t={self._last_t!r}; '
                             'call reset() to restart the clock')
        r = self.setpoint(t)
        tol = 1e-6 * self.dt
        active = list(self._active)
        starts = list(self._relay_start)
        t0 = self._t0
        joining = []
        if self._armed_at is not None:
            for i in range(self._n):
                if not active[i] and t >= self._armed_at + self._delays[i] - tol \
                        and (self._last_t is None or t > self._last_t):
                    active[i] = True
                    starts[i] = t
                    joining.append(i)
                    if t0 is None:
                        t0 = t
        phase = self._phase
        if t0 is not None and self._armed_at is not None and self._phases:
            phase = sum(1 for p in self._phases if t - t0 >= p.start - tol)
        saved = self._save_loops()
        try:
            if phase != self._phase:
                for relay, settings in zip(self._relays, (self._own_settings if phase == 0
                                                          else self._phases[phase - 1].settings)):
                    relay.configure(settings)
            for i in joining:
                self._relays[i].reset()
            u = np.zeros(self._n)
            errors = []
            for i, (m, a) in enumerate(self._pairing):
                pid = self._pids[i]
                pid.update(r[m], y[m])
                e = r[m] - y[m]
                errors.append(abs(e))
                rel = self._relays[i](e, t) if active[i] else 0.0
                ui = pid.saturate(pid.unsaturated + rel)
                pid.track(ui, offset=rel)
                u[a] = ui
        except ValueError:
            self._restore_loops(saved)
            raise
        self._active = active
        self._relay_start = starts
        self._t0 = t0
        self._phase = phase
        self._history.append((t, *errors))
        self._last_t = t
        self._last_u = u.copy()
        return u, any(self._active)

    def track(self, u_applied: Sequence[float]) -> None:
        """Report the inputs really applied at the last update (further limits).

        Use only when something downstream changed the inputs returned by
        :meth:`update` (e.g. a tighter actuator limit); ``u_applied`` is
        indexed by input like the output of :meth:`update`.
        """
        u_applied = np.asarray(u_applied, dtype=float).reshape(-1)
        if u_applied.shape != (self._n,) or not np.all(np.isfinite(u_applied)):
            raise ValueError(f'track u_applied must be {_how_many(self._n, "finite value")}, '
                             f'got {u_applied!r}')
        saved = self._save_loops()
        try:
            for i, (_, a) in enumerate(self._pairing):
                rel = self._relays[i].output if self._active[i] else 0.0
                self._pids[i].track(u_applied[a], offset=rel or 0.0)
        except ValueError:
            self._restore_loops(saved)
            raise

    def _save_loops(self) -> list:
        # Every attribute of the PIDs and relays is an immutable value (float, None, tuple,
        # frozen PidGains), so a shallow copy of each instance's dict is a full snapshot.
        return [(obj, dict(vars(obj))) for obj in self._pids + self._relays]

    @staticmethod
    def _restore_loops(saved: list) -> None:
        for obj, state in saved:
            vars(obj).clear()
            vars(obj).update(state)

    def is_settled(self, band: float | Sequence[float], time: float) -> bool:
        """Whether every loop error stayed within ``band`` for the last ``time`` s.

        Parameters
        ----------
        band : float or sequence of n float
            Error band (by loop): settled means :math:`|e_i| \\le band_i` for every loop i.
        time : float
            Required duration [s]: the trailing run of samples inside the band
            must span at least ``time`` (``time = 0``: the last sample is in).

        Returns
        -------
        bool
            False before any update or if the kept history is shorter.
        """
        try:
            band = np.broadcast_to(np.asarray(band, dtype=float), (self._n,))
        except ValueError:
            raise ValueError(f'is_settled band must be one value or '
                             f'{_how_many(self._n, "value")} (by loop), got {band!r}') from None
        if not np.all(np.isfinite(band)) or np.any(band < 0):
            raise ValueError(f'is_settled band must be finite and >= 0, got {band!r}')
        band = band.tolist()
        time = _finite('is_settled time', time)
        if not self._history:
            return False
        t_last = self._history[-1][0]
        t_first = None
        for t, *errors in reversed(self._history):
            if any(e > b for e, b in zip(errors, band)):
                break
            t_first = t
            if t_last - t_first >= time - 1e-9 * max(1.0, abs(time)):
                return True
        return t_first is not None and t_last - t_first >= time - 1e-9 * max(1.0, abs(time))


class TitoRelayPid(DecentralisedRelayPid):
    """Two decentralised PID loops with a relay switched in parallel (two-input two-output).

    :class:`DecentralisedRelayPid` with n = 2: the same control law, timing and checks, for
    exactly two loops (a third PID or relay is an error, not a larger controller).

    Parameters
    ----------
    pids : sequence of two PidController
        Loop controllers (their ``dt`` should be the update period).
    relays : sequence of two Relay
        Loop relays (different heights/bias/hysteresis make the loops
        oscillate at different frequencies, which is what separates the four
        paths in the record).
    setpoints : callable or sequence of two (float or callable)
        ``f(t) -> (r_1, r_2)`` or per-output constants / callables of time.
    pairing : ((int, int), (int, int)), default ((0, 0), (1, 1))
        ``(measured output, driven input)`` of each loop; each of the
        outputs and inputs must be used exactly once.
    relay_delays : (float, float), default (0, 0)
        Per-loop switch-in delay [s] after the experiment start.
    history : int, default 20000
        Number of recent samples kept for :meth:`is_settled`.
    max_abs_output : (float, float), default (inf, inf)
        Per-loop bound on the magnitude of the measured output (see
        :class:`DecentralisedRelayPid`).
    relay_phases : sequence of RelayPhase, default none
        Later relay phases of an experiment (see :class:`DecentralisedRelayPid`).
    experiment_steps : ((float, float), (float, float)), optional
        Each loop's setpoint step of every experiment (see :class:`DecentralisedRelayPid`).
    """

    REQUIRED_LOOPS = 2

    def __init__(self, pids: Sequence[PidController], relays: Sequence[Relay],
                 setpoints: SetpointSpec = (0.0, 0.0),
                 pairing: Sequence[Sequence[int]] = ((0, 0), (1, 1)),
                 relay_delays: Sequence[float] = (0.0, 0.0), history: int = 20000,
                 max_abs_output: Sequence[float] = (math.inf, math.inf),
                 relay_phases: Sequence[RelayPhase] = (),
                 experiment_steps: Sequence[Sequence[float]] | None = None):
        super().__init__(pids, relays, setpoints, pairing, relay_delays, history, max_abs_output,
                         relay_phases, experiment_steps)


def relay_pid_controller(pids: Sequence[PidController], relays: Sequence[Relay],
                         **kwargs) -> DecentralisedRelayPid:
    """The controller of ``len(pids)`` loops: a :class:`TitoRelayPid` for two, else the n-loop one.

    ``kwargs`` go to the constructor (setpoints, pairing, relay_delays, history, max_abs_output,
    relay_phases, experiment_steps).
    """
    pids = tuple(pids)
    cls = TitoRelayPid if len(pids) == TitoRelayPid.REQUIRED_LOOPS else DecentralisedRelayPid
    return cls(pids, relays, **kwargs)
