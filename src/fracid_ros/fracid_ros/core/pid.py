r"""
The PID law of the tuning: controller settings, the n loops, and the discrete law of relay_pid.

The controller is the discrete law of ``relay_pid.control.PidController``, replicated in
:class:`DiscretePid` (this module imports neither ROS nor relay_pid; a test drives both with the
same signals and holds them equal to round-off).

.. math::

    v_k = u_0 + k_p (b r_k - y_k) + I_k + D_k,\qquad
    I_k = I_{k-1} + k_i h (r_k - y_k),\qquad
    D_k = \frac{T_f D_{k-1} + k_d (w_k - w_{k-1})}{T_f + h},\ w = c r - y,

:math:`u_k = \mathrm{sat}(v_k)`, :math:`T_f = |k_d / (k_p N)|`, with back-calculation
(:math:`I_k \leftarrow I_k + \frac{h}{T_t + h}(u_k - v_k)` before the next sample) or
conditional-integration anti-windup.  Its feedback part is

.. math::

    C(q) = k_p + \frac{k_i h}{1 - q} + \frac{k_d (1 - q)}{T_f + h - T_f q}.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import math

import numpy as np

__all__ = ['ANTI_WINDUP_MODES', 'DiscretePid', 'LoopSettings', 'MAX_LOOPS', 'PidSettings']


ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')


def _finite(name: str, value, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a real number; got {value!r}') from None
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite; got {value!r}')
    return value


@dataclass(frozen=True)
class PidSettings:
    """
    One loop's PID: the fields of ``relay_pid.control.PidGains`` (parallel form, any sign).

    ``PidSettings(**preset['gains'][i])`` takes a relay_pid preset's gains as they are.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    b: float = 1.0
    c: float = 0.0
    n: float = 10.0
    tf: float | None = None
    tt: float | None = None

    def __post_init__(self) -> None:
        for name in ('kp', 'ki', 'kd', 'b', 'c', 'n'):
            object.__setattr__(self, name, _finite(f'PidSettings.{name}', getattr(self, name)))
        for name in ('tf', 'tt'):
            object.__setattr__(self, name, _finite(f'PidSettings.{name}', getattr(self, name), allow_none=True))
        if self.n <= 0:
            raise ValueError(f'PidSettings.n (derivative filter divisor) must be > 0; got {self.n!r}')
        if self.tf is not None and self.tf < 0:
            raise ValueError(f'PidSettings.tf must be >= 0; got {self.tf!r}')
        if self.tt is not None and self.tt <= 0:
            raise ValueError(f'PidSettings.tt must be > 0; got {self.tt!r}')
        if self.kd != 0 and self.kp == 0 and self.tf is None:
            raise ValueError(f'PidSettings: kd={self.kd!r} with kp=0 needs an explicit tf')

    def filter_time(self) -> float:
        """:math:`T_f`: ``tf`` if given, else :math:`|k_d / (k_p N)|` (0 without derivative)."""
        if self.tf is not None:
            return self.tf
        if self.kd == 0:
            return 0.0
        return abs(self.kd / (self.kp * self.n))

    def tracking_time(self, h: float) -> float:
        """:math:`T_t`: ``tt`` if given, else :math:`\\sqrt{T_i T_d}` (PID), :math:`T_i` (PI), ``h``."""
        if self.tt is not None:
            return self.tt
        if self.ki == 0 or self.kp == 0:
            return float(h)
        ti = abs(self.kp / self.ki)
        if self.kd != 0:
            return math.sqrt(ti * abs(self.kd / self.kp))
        return ti

    def with_gains(self, kp: float, ki: float, kd: float) -> 'PidSettings':
        """The same law (weights, filter ratio, explicit Tt) with new gains; an explicit tf is dropped."""
        return replace(self, kp=float(kp), ki=float(ki), kd=float(kd), tf=None)

    def as_dict(self) -> dict:
        """Keyword arguments of ``relay_pid.control.PidGains`` (None fields left out)."""
        out = {k: getattr(self, k) for k in ('kp', 'ki', 'kd', 'b', 'c', 'n')}
        out.update({k: getattr(self, k) for k in ('tf', 'tt') if getattr(self, k) is not None})
        return out


def _limit(value, default: float) -> float:
    return default if value is None else float(value)


#: Most loops the tuning takes: the elements are named g11 .. g99, one digit per index.
MAX_LOOPS = 9


def _count(what: str, values, n: int) -> tuple:
    try:
        values = tuple(values)
    except TypeError:
        raise ValueError(f'{what} must be a sequence of {n} (one per loop); got {values!r}') from None
    return values


@dataclass(frozen=True)
class LoopSettings:
    """
    The n decentralised loops (n = 1 .. 9) as the controller runs them.

    The number of loops n is the number of PIDs; the other per-loop fields default to n of
    their kind (identity pairing, no limits, a zero operating point).

    Attributes
    ----------
    sample_time : float
        Controller sample time :math:`h` (s).
    pids : tuple of PidSettings
        By loop, n of them.
    pairing : tuple of (int, int)
        ``(measured output, driven input)`` of each loop (0-based): a permutation pairing, each
        output and each input in exactly one loop; default ``((0, 0), (1, 1), ...)``.
    u_limits : tuple of (float, float)
        Limits of the input each loop drives, absolute (``-inf``/``inf`` or None: none).
    anti_windup : {'back_calculation', 'conditional', 'none'}
    u_operating : tuple of float
        The input each loop drives at the operating point the model is linearised around; the
        simulation works in deviations from it, so the limits become ``u_limits - u_operating``.
    """

    sample_time: float
    pids: tuple
    pairing: tuple | None = None
    u_limits: tuple | None = None
    anti_windup: str = 'back_calculation'
    u_operating: tuple | None = None

    def __post_init__(self) -> None:
        h = _finite('LoopSettings.sample_time', self.sample_time)
        if h <= 0:
            raise ValueError(f'LoopSettings.sample_time must be > 0; got {self.sample_time!r}')
        object.__setattr__(self, 'sample_time', h)
        pids = tuple(p if isinstance(p, PidSettings) else PidSettings(**p)
                     for p in _count('LoopSettings.pids', self.pids, 'n'))
        n = len(pids)
        if not 1 <= n <= MAX_LOOPS:
            raise ValueError(f'LoopSettings.pids needs 1 to {MAX_LOOPS} loops (two for TITO); got {n}')
        object.__setattr__(self, 'pids', pids)
        raw = tuple((i, i) for i in range(n)) if self.pairing is None else self.pairing
        try:
            pairing = tuple((int(m), int(a)) for m, a in raw)
        except (TypeError, ValueError):
            raise ValueError(f'pairing must be n = {n} pairs ((out, in), ...); got {self.pairing!r}') from None
        if len(pairing) != n or sorted(p[0] for p in pairing) != list(range(n)) \
                or sorted(p[1] for p in pairing) != list(range(n)):
            raise ValueError(f'pairing must use each output and each input 0 .. {n - 1} once; got {self.pairing!r}')
        object.__setattr__(self, 'pairing', pairing)
        raw = ((None, None),) * n if self.u_limits is None else _count('u_limits', self.u_limits, n)
        try:
            limits = tuple((_limit(lo, -math.inf), _limit(hi, math.inf)) for lo, hi in raw)
        except (TypeError, ValueError):
            limits = ()
        if len(limits) != n or any(math.isnan(v) for lim in limits for v in lim) \
                or not all(lo < hi for lo, hi in limits):
            raise ValueError(f'u_limits must be {n} (low, high) with low < high; got {self.u_limits!r}')
        object.__setattr__(self, 'u_limits', limits)
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f'anti_windup must be one of {ANTI_WINDUP_MODES}; got {self.anti_windup!r}')
        raw = (0.0,) * n if self.u_operating is None else _count('u_operating', self.u_operating, n)
        op = tuple(_finite('u_operating', v) for v in raw)
        if len(op) != n:
            raise ValueError(f'u_operating needs {n} values (one per loop); got {self.u_operating!r}')
        object.__setattr__(self, 'u_operating', op)

    @property
    def n(self) -> int:
        """The number of loops."""
        return len(self.pids)

    @classmethod
    def from_preset(cls, preset: dict, u_operating=None) -> 'LoopSettings':
        """From a relay_pid preset dict (``relay_pid.presets.PRESETS[name]``: plain data)."""
        try:
            return cls(preset['sample_time'], tuple(PidSettings(**g) for g in preset['gains']),
                       preset.get('pairing'), preset.get('u_limits'),
                       preset.get('anti_windup', 'back_calculation'), u_operating)
        except KeyError as exc:
            raise ValueError(f'the preset lacks the key {exc.args[0]!r}') from None

    def with_pids(self, pids) -> 'LoopSettings':
        """The same loops with other PIDs."""
        return replace(self, pids=tuple(pids))

    @property
    def deviation_limits(self) -> np.ndarray:
        """(n, 2) limits of each loop's input in deviation from the operating point."""
        return np.array([[lo - u0, hi - u0] for (lo, hi), u0 in zip(self.u_limits, self.u_operating)])

    @property
    def limited(self) -> bool:
        """Whether any input limit is finite."""
        return bool(np.any(np.isfinite(self.deviation_limits)))


class DiscretePid:
    """
    The discrete law of ``relay_pid.control.PidController``, vectorised over a batch of controllers.

    Every gain may be an array of shape (B,) (a batch of candidates); :meth:`update` takes and
    returns arrays of that shape.  The sequence of operations is PidController's: the
    anti-windup correction of the last sample is committed at the start of the next
    :meth:`update`; the first update after :meth:`reset` has no derivative (no previous sample).
    """

    def __init__(self, kp, ki, kd, b, c, tf, tt, h: float, u_min=-math.inf, u_max=math.inf, bias=0.0,
                 anti_windup: str = 'back_calculation') -> None:
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f'anti_windup must be one of {ANTI_WINDUP_MODES}; got {anti_windup!r}')
        values = (kp, ki, kd, b, c, tf, tt, u_min, u_max, bias)
        arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))
        (self.kp, self.ki, self.kd, self.b, self.c, self.tf, self.tt, self.u_min, self.u_max,
         self.bias) = (np.array(a, dtype=float) for a in arrays)
        self.h = float(h)
        self.anti_windup = anti_windup
        self._integrating = self.ki != 0
        # back-calculation gain h / (Tt + h), zero where there is no integral action
        self._aw = np.where(self._integrating, self.h / (self.tt + self.h), 0.0)
        self.reset()

    @classmethod
    def from_settings(cls, pid: PidSettings, h: float, u_min=-math.inf, u_max=math.inf, bias=0.0,
                      anti_windup: str = 'back_calculation') -> 'DiscretePid':
        """One controller from :class:`PidSettings`."""
        return cls(pid.kp, pid.ki, pid.kd, pid.b, pid.c, pid.filter_time(), pid.tracking_time(h), h,
                   u_min, u_max, bias, anti_windup)

    def reset(self) -> None:
        """Zero states; the next update has no derivative."""
        shape = self.kp.shape
        self.i = np.zeros(shape)
        self.d = np.zeros(shape)
        self.w_prev = None
        self.v = None
        self.u = None
        self._di = np.zeros(shape)
        self._pending = None

    def _commit(self) -> None:
        if self._pending is None:
            return
        u_applied, offset = self._pending
        self._pending = None
        if self.anti_windup == 'none':
            return
        mismatch = (u_applied - self.v) if offset is None else ((u_applied - offset) - self.v)
        if self.anti_windup == 'back_calculation':
            self.i = self.i + self._aw * mismatch
        else:
            self.i = np.where(self._integrating & (self._di * mismatch < 0), self.i - self._di, self.i)

    def update(self, r, y) -> np.ndarray:
        """One sample: returns :math:`u_k = \\mathrm{sat}(v_k)`."""
        r = np.asarray(r, dtype=float)
        y = np.asarray(y, dtype=float)
        self._commit()
        # the expressions (and their order of operations) of PidController.update: conditional
        # integration decides on the sign of a mismatch that is zero only when computed alike
        h = self.h
        self._di = self.ki * h * (r - y)
        self.i = self.i + self._di
        w = self.c * r - y
        if self.w_prev is None:
            self.d = np.zeros(np.broadcast(w, self.kp).shape)
        else:
            self.d = (self.tf * self.d + self.kd * (w - self.w_prev)) / (self.tf + h)
        self.w_prev = w
        self.v = self.bias + self.kp * (self.b * r - y) + self.i + self.d
        self.u = np.minimum(np.maximum(self.v, self.u_min), self.u_max)
        self._pending = (self.u, None)
        return self.u

    def track(self, u_applied, offset=0.0) -> None:
        """The input actually applied at the last update (PidController.track)."""
        if self.v is None:
            raise RuntimeError('DiscretePid.track called before update')
        self._pending = (np.asarray(u_applied, dtype=float), np.asarray(offset, dtype=float))
