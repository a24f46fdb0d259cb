r"""
Decentralised PID tuning of a TITO process from its four identified fractional elements.

Everything here works on the fractional models exactly where they allow it: their frequency
responses (robustness) and their operational-matrix kernels (closed-loop simulation).  The
controller is the discrete law of ``relay_pid.control.PidController``, replicated in
:class:`DiscretePid` (this module imports neither ROS nor relay_pid; a test drives both with the
same signals and holds them equal to round-off).

The discrete PID (backward Euler, sample time :math:`h`, :math:`q = z^{-1}`)
----------------------------------------------------------------------------------

.. math::

    v_k = u_0 + k_p (b r_k - y_k) + I_k + D_k,\qquad
    I_k = I_{k-1} + k_i h (r_k - y_k),\qquad
    D_k = \frac{T_f D_{k-1} + k_d (w_k - w_{k-1})}{T_f + h},\ w = c r - y,

:math:`u_k = \mathrm{sat}(v_k)`, :math:`T_f = |k_d / (k_p N)|`, with back-calculation
(:math:`I_k \leftarrow I_k + \frac{h}{T_t + h}(u_k - v_k)` before the next sample) or
conditional-integration anti-windup.  Its feedback part is

.. math::

    C(q) = k_p + \frac{k_i h}{1 - q} + \frac{k_d (1 - q)}{T_f + h - T_f q}.

Robustness (frequency domain)
-----------------------------
Loop :math:`i` measures :math:`y_{m_i}` and drives :math:`u_{a_i}`; :math:`\tilde G_{ij} =
G_{m_i a_j}` is the plant in loop order.  The sampled plant seen by the digital controller
(zero-order hold, output sampled at :math:`t_k`, input applied at :math:`t_k`) is

.. math::

    G_d(e^{j\omega h}) = \sum_{k=-K}^{K} G(j\omega_k)\,
        \frac{1 - e^{-j\omega h}}{j\omega_k h},\qquad \omega_k = \omega + k\,\frac{2\pi}{h},

exact as :math:`K \to \infty` (Richardson-extrapolated from :math:`K` = 32 and 64); the :math:`k = 0`
term alone is the usual hold approximation
:math:`G(j\omega)\,\mathrm{sinc}(\omega h / 2)\,e^{-j\omega h/2}` and the alias terms correct it
near the Nyquist frequency.  With :math:`C = \mathrm{diag}(c_1, c_2)` the effective open loop of
loop :math:`i` with the other loop closed is

.. math::

    L_i^{\mathrm{eff}} = c_i\Bigl(\tilde g_{ii} - \frac{\tilde g_{ij}\tilde g_{ji} c_j}
        {1 + c_j \tilde g_{jj}}\Bigr),\qquad
    S_i = \frac{1}{1 + L_i^{\mathrm{eff}}} = \frac{1 + c_j \tilde g_{jj}}{\det(I + \tilde G C)},

which is the diagonal element of the output sensitivity :math:`(I + \tilde G C)^{-1}`; the
robustness measure of each loop is :math:`M_{s,i} = \max_\omega |S_i(j\omega)|`
(Astrom and Hagglund, *Advanced PID Control*, 2006, ch. 4: :math:`1/M_s` is the shortest distance
from the Nyquist curve to -1) on a dense logarithmic grid up to the Nyquist frequency, refined
around the peak.  Closed-loop stability is the generalised Nyquist criterion on the return
difference :math:`F = \det(I + \tilde G C)`: with stable elements and :math:`n` integrating
loops, the number of closed-loop poles outside the unit circle is
:math:`Z = n/2 - \Delta/\pi`, :math:`\Delta` the change of :math:`\arg F` from
:math:`\omega \to 0^+` to the Nyquist frequency (the indentation around :math:`z = 1` contributes
:math:`-n\pi`).

Performance (time domain)
-------------------------
Each path's response to the held input is, at the sample instants, a causal convolution with
its sampled pulse response :math:`p[m] = S(mh - L) - S((m-1)h - L)`, where :math:`S` is the
delay-free step response.  :math:`S` comes from the operational matrices: the block-pulse kernel
of :func:`fracid_ros.core.models.model_kernel` (the first row of :math:`N_F D_F^{-1}`) on blocks
of :math:`h/8`, summed to block averages of the step response and interpolated to points.  The
closed loop is then solved either

* stepwise, one sample at a time, with the exact law above (limits and anti-windup included),
  each input's future contribution added as one vector operation, :math:`O(N^2)`; or
* when no limit is reached, in closed form in the algebra of causal power series (lower
  triangular Toeplitz matrices): :math:`\tilde u = (I + C_y \tilde P)^{-1} C_r \tilde r`,
  :math:`\tilde y = \tilde P \tilde u`, with :math:`C_y` and :math:`C_r` the feedback and
  setpoint series of the PID and the 2 x 2 inverse through the series inverse of its determinant
  (FFT products and Newton's iteration, :math:`O(N \log N)`).

The performance of a setpoint-step sequence (loop 1 steps, then loop 2, each loop's error
counted over the whole sequence, so the interaction is in it): the integrated absolute error
:math:`\mathrm{IAE}_i = h \sum_k |r_{i,k} - y_{i,k}|`, the overshoot of each loop's own step,
the peak interaction, the control effort and the time at an input limit.

The design (:func:`design`)
---------------------------
Both loops' :math:`(k_p, k_i, k_d)` and setpoint weights :math:`(b, c) \in [0, 1]^2` (the
derivative filter ratio :math:`N` fixed; b and c only with ``setpoint_weights``) minimise
:math:`\sum_i \mathrm{IAE}_i / |A_i|` (:math:`A_i` the step sizes) subject to
:math:`M_{s,i} \le M_{s,\max}`, overshoot and saturation limits, closed-loop stability.  The
weights enter only the setpoint path :math:`C_r = k_p b + k_i h/(1 - q) + c\,D(q)` of
:math:`u = C_r r - C_y y`, so Ms (of :math:`C_y`) does not depend on them; seeded
by the BLT settings of the model (:func:`blt`), searched by a seeded differential evolution in a
box around the seed (a penalty for violated constraints), polished by a compass search.

The reference (:func:`blt`)
---------------------------
The classic TITO relay autotuning: ultimate gains and periods of the loops (from the relay
oscillation of the record, :func:`relay_ultimate`, or from the model), Ziegler-Nichols settings
:math:`K_{ZN} = K_u/2.2`, :math:`T_{ZN} = P_u/1.2`, detuned by the biggest log-modulus tuning
(Luyben, *Ind. Eng. Chem. Process Des. Dev.* 25, 1986): :math:`K_c = K_{ZN}/F`,
:math:`T_I = F\,T_{ZN}`, with :math:`F` such that

.. math::

    L_{cm}^{\max} = \max_\omega 20 \log_{10}\Bigl|\frac{W}{1 + W}\Bigr| = 2n\ \mathrm{dB}
    \ (= 4\ \mathrm{dB},\ n = 2),\qquad W = -1 + \det(I + G C),

evaluated on the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import math
import time

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.haar import series_inverse
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.models import model_kernel

__all__ = [
    'ANTI_WINDUP_MODES', 'BltResult', 'ClosedLoopResponse', 'DesignOptions', 'DiscretePid', 'Evaluation',
    'LoopSettings', 'Performance', 'PidSettings', 'Robustness', 'SampledPlant', 'StepSequence', 'TuningResult',
    'blt', 'design', 'evaluate', 'frequency_grid', 'lcm_max', 'models_from_parameters', 'performance',
    'performance_from_record', 'pid_frequency_response',
    'relay_pid_parameters', 'relay_ultimate', 'robustness', 'sampled_frequency_response', 'simulate_loops',
    'ultimate_from_model', 'ziegler_nichols',
]

ELEMENTS = ('g11', 'g12', 'g21', 'g22')
ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')
#: Alias terms K of the sampled frequency response on each side of the base band (Richardson with 2K).
ALIAS_TERMS = 32
#: Kernel sub-blocks per sample of the closed-loop simulation.
OVERSAMPLE = 8


# --------------------------------------------------------------------------------------------
# Controller settings and the discrete law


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


@dataclass(frozen=True)
class LoopSettings:
    """
    The two loops as the controller runs them.

    Attributes
    ----------
    sample_time : float
        Controller sample time :math:`h` (s).
    pids : (PidSettings, PidSettings)
        By loop.
    pairing : ((int, int), (int, int))
        ``(measured output, driven input)`` of each loop (0-based).
    u_limits : ((float, float), (float, float))
        Limits of the input each loop drives, absolute (``-inf``/``inf``: none).
    anti_windup : {'back_calculation', 'conditional', 'none'}
    u_operating : (float, float)
        The input each loop drives at the operating point the model is linearised around; the
        simulation works in deviations from it, so the limits become ``u_limits - u_operating``.
    """

    sample_time: float
    pids: tuple
    pairing: tuple = ((0, 0), (1, 1))
    u_limits: tuple = ((-math.inf, math.inf), (-math.inf, math.inf))
    anti_windup: str = 'back_calculation'
    u_operating: tuple = (0.0, 0.0)

    def __post_init__(self) -> None:
        h = _finite('LoopSettings.sample_time', self.sample_time)
        if h <= 0:
            raise ValueError(f'LoopSettings.sample_time must be > 0; got {self.sample_time!r}')
        object.__setattr__(self, 'sample_time', h)
        pids = tuple(p if isinstance(p, PidSettings) else PidSettings(**p) for p in self.pids)
        if len(pids) != 2:
            raise ValueError(f'LoopSettings.pids needs two loops; got {len(pids)}')
        object.__setattr__(self, 'pids', pids)
        try:
            pairing = tuple((int(m), int(a)) for m, a in self.pairing)
        except (TypeError, ValueError):
            raise ValueError(f'pairing must be ((out, in), (out, in)); got {self.pairing!r}') from None
        if sorted(p[0] for p in pairing) != [0, 1] or sorted(p[1] for p in pairing) != [0, 1]:
            raise ValueError(f'pairing must use each output and each input once; got {self.pairing!r}')
        object.__setattr__(self, 'pairing', pairing)
        limits = tuple((_limit(lo, -math.inf), _limit(hi, math.inf)) for lo, hi in self.u_limits)
        if len(limits) != 2 or any(math.isnan(v) for lim in limits for v in lim) \
                or not all(lo < hi for lo, hi in limits):
            raise ValueError(f'u_limits must be two (low, high) with low < high; got {self.u_limits!r}')
        object.__setattr__(self, 'u_limits', limits)
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f'anti_windup must be one of {ANTI_WINDUP_MODES}; got {self.anti_windup!r}')
        op = tuple(_finite('u_operating', v) for v in self.u_operating)
        if len(op) != 2:
            raise ValueError(f'u_operating needs two values; got {self.u_operating!r}')
        object.__setattr__(self, 'u_operating', op)

    @classmethod
    def from_preset(cls, preset: dict, u_operating=None) -> 'LoopSettings':
        """From a relay_pid preset dict (``relay_pid.presets.PRESETS[name]``: plain data)."""
        try:
            return cls(preset['sample_time'], tuple(PidSettings(**g) for g in preset['gains']),
                       preset.get('pairing', ((0, 0), (1, 1))),
                       preset.get('u_limits', ((None, None), (None, None))),
                       preset.get('anti_windup', 'back_calculation'),
                       (0.0, 0.0) if u_operating is None else u_operating)
        except KeyError as exc:
            raise ValueError(f'the preset lacks the key {exc.args[0]!r}') from None

    def with_pids(self, pids) -> 'LoopSettings':
        """The same loops with other PIDs."""
        return replace(self, pids=tuple(pids))

    @property
    def deviation_limits(self) -> np.ndarray:
        """(2, 2) limits of each loop's input in deviation from the operating point."""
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


# --------------------------------------------------------------------------------------------
# Frequency responses and robustness


def _element(models, name: str):
    try:
        return models[name]
    except (KeyError, TypeError):
        raise ValueError(f'models must hold the four elements {ELEMENTS}; {name!r} is missing') from None


def _check_models(models) -> dict:
    out = {}
    for name in ELEMENTS:
        m = _element(models, name)
        if not hasattr(m, 'frequency_response'):
            raise ValueError(f'{name} must be a FractionalModel; got {type(m).__name__}')
        out[name] = m
    return out


def pid_frequency_response(pid: PidSettings, w: ArrayLike, h: float) -> np.ndarray:
    """
    Feedback part :math:`C` of the PID at the frequencies ``w`` (rad/s).

    ``h > 0``: the discrete law at :math:`q = e^{-j\\omega h}`,
    :math:`C = k_p + k_i h/(1 - q) + k_d (1 - q)/(T_f + h - T_f q)`.  ``h = 0``: the continuous
    :math:`k_p + k_i/(j\\omega) + k_d j\\omega / (T_f j\\omega + 1)`.
    """
    w = np.asarray(w, dtype=float)
    tf = pid.filter_time()
    with np.errstate(divide='ignore', invalid='ignore'):
        if h == 0:
            s = 1j * w
            return pid.kp + pid.ki / s + pid.kd * s / (tf * s + 1.0)
        q = np.exp(-1j * w * h)
        return pid.kp + pid.ki * h / (1.0 - q) + pid.kd * (1.0 - q) / (tf + h - tf * q)


def _pid_batch_response(kp, ki, kd, tf, w: np.ndarray, h: float) -> np.ndarray:
    """(B, nw) feedback responses of a batch of discrete (h > 0) or continuous (h = 0) PIDs."""
    kp, ki, kd, tf = (np.asarray(v, dtype=float)[..., None] for v in (kp, ki, kd, tf))
    if h == 0:
        s = 1j * w
        return kp + ki / s + kd * s / (tf * s + 1.0)
    q = np.exp(-1j * w * h)
    return kp + ki * h / (1.0 - q) + kd * (1.0 - q) / (tf + h - tf * q)


def sampled_frequency_response(model, w: ArrayLike, h: float, aliases: int = ALIAS_TERMS) -> np.ndarray:
    """
    :math:`G_d(e^{j\\omega h})` of ``model`` behind a zero-order hold, sampled at ``h``.

    The alias sum of the module docstring: its partial sums :math:`S_K` converge as :math:`1/K`
    (terms fall as :math:`k^{-2}` for a first-order element), so the value is the Richardson
    extrapolation :math:`2 S_{2K} - S_K` with :math:`K` = ``aliases`` (measured on G1 against the
    exact ZOH pulse response: 5e-5 relative at the Nyquist frequency, 1e-6 at 1 rad/s, against
    6e-3 and 1e-4 for :math:`S_{32}`); ``aliases = 0`` is the hold approximation alone; ``h = 0``
    returns the continuous :math:`G(j\\omega)`.
    """
    w = np.asarray(w, dtype=float)
    if h == 0:
        return model.frequency_response(w)
    ws = 2.0 * math.pi / h
    k = np.arange(-2 * aliases, 2 * aliases + 1, dtype=float)
    wk = w[..., None] + k * ws
    with np.errstate(divide='ignore', invalid='ignore'):
        hold = (1.0 - np.exp(-1j * w * h))[..., None] / (1j * wk * h)
        terms = model.frequency_response(wk) * hold
    # the k = 0 term at w = 0 is G(0) (the hold is 1 there)
    terms = np.where(np.isfinite(terms), terms, 0.0)
    out = np.sum(terms, axis=-1)
    if aliases:
        out = 2.0 * out - np.sum(terms[..., aliases:3 * aliases + 1], axis=-1)
    if np.any(w == 0):
        out = np.where(w == 0, model.frequency_response(np.zeros_like(w)), out)
    return out


def _characteristic_time(model) -> float:
    """Delay plus the 63 % rise time of the delay-free step response (s), from its kernel."""
    k0 = model.static_gain()
    if not math.isfinite(k0) or k0 == 0:
        return max(model.delay, 1.0)
    a = dict(zip(model.den_orders, model.den_coefficients))
    lead = model.den_orders[0]
    guess = (abs(model.den_coefficients[0] / a.get(0.0, model.den_coefficients[-1]))) ** (1.0 / lead) \
        if lead > 0 else 1.0
    span = 8.0 * max(guess, 1e-6)
    free = replace(model, delay=0.0)
    for _ in range(12):
        g = model_kernel(free, 1024, span / 1024)
        step = np.cumsum(g) / k0
        hit = np.flatnonzero(step >= 1.0 - math.exp(-1.0))
        if hit.size:
            return model.delay + (hit[0] + 0.5) * span / 1024
        span *= 4.0
    return model.delay + span


def frequency_grid(models, h: float, points: int = 1500) -> np.ndarray:
    """
    Logarithmic grid from 1e-3 / (slowest characteristic time) to the Nyquist frequency.

    ``h = 0``: to 1e3 / (fastest characteristic time) instead.
    """
    models = _check_models(models)
    times = [_characteristic_time(models[n]) for n in ('g11', 'g22')]
    lo = 1e-3 / max(times)
    hi = math.pi / h if h > 0 else 1e3 / max(min(times), 1e-9)
    return np.logspace(math.log10(lo), math.log10(hi), points)


def _loop_order(models, pairing) -> list:
    """Elements in loop order: ``[[g~11, g~12], [g~21, g~22]]`` with g~ij = G[m_i][a_j]."""
    return [[models[f'g{pairing[i][0] + 1}{pairing[j][1] + 1}'] for j in range(2)] for i in range(2)]


@dataclass(frozen=True, eq=False)
class FrequencyData:
    """Sampled plant in loop order on a frequency grid (computed once per model)."""

    w: np.ndarray
    g: np.ndarray            # (2, 2, nw), loop order
    h: float

    @classmethod
    def build(cls, models, pairing, h: float, w: ArrayLike | None = None, aliases: int = ALIAS_TERMS):
        models = _check_models(models)
        w = frequency_grid(models, h) if w is None else np.asarray(w, dtype=float)
        elements = _loop_order(models, pairing)
        g = np.array([[sampled_frequency_response(elements[i][j], w, h, aliases) for j in range(2)]
                      for i in range(2)])
        return cls(w, g, h)


def _sensitivities(g: np.ndarray, c1: np.ndarray, c2: np.ndarray):
    """|S_1|, |S_2| and det(I + G C) for controller responses c1, c2 of shape (B, nw)."""
    m11 = 1.0 + g[0, 0] * c1
    m22 = 1.0 + g[1, 1] * c2
    det = m11 * m22 - g[0, 1] * g[1, 0] * c1 * c2
    with np.errstate(divide='ignore', invalid='ignore'):
        s1 = np.abs(m22 / det)
        s2 = np.abs(m11 / det)
    return s1, s2, det


def _encirclements(det: np.ndarray, integrators) -> np.ndarray:
    """Closed-loop poles outside the stability region, Z = n/2 - Delta/pi (module docstring)."""
    phase = np.unwrap(np.angle(det), axis=-1)
    delta = phase[..., -1] - phase[..., 0]
    return np.asarray(integrators, dtype=float) / 2.0 - delta / math.pi


@dataclass(frozen=True)
class Robustness:
    """
    Frequency-domain robustness of the two loops.

    ``ms`` and ``w_peak`` by loop (each with the other loop closed); ``stable`` from the
    generalised Nyquist criterion; ``unstable_poles`` the count it gives (rounded);
    ``ms_mimo`` the peak of the largest singular value of :math:`(I + \\tilde G C)^{-1}`.
    """

    ms: tuple
    w_peak: tuple
    stable: bool
    unstable_poles: int
    ms_mimo: float

    def to_dict(self) -> dict:
        return {'ms': list(self.ms), 'w_peak': list(self.w_peak), 'stable': self.stable,
                'unstable_poles': self.unstable_poles, 'ms_mimo': self.ms_mimo}


def _point_response(models, pairing, h, w, aliases=ALIAS_TERMS):
    elements = _loop_order(models, pairing)
    return np.array([[sampled_frequency_response(elements[i][j], np.atleast_1d(w), h, aliases)
                      for j in range(2)] for i in range(2)])


def robustness(models, loops: LoopSettings, data: FrequencyData | None = None, refine: bool = True,
               continuous: bool = False) -> Robustness:
    """
    Maximum sensitivity of each loop with the other closed, and closed-loop stability.

    Parameters
    ----------
    models : dict
        ``g11`` ... ``g22`` (:class:`~fracid_ros.core.models.FractionalModel`).
    loops : LoopSettings
    data : FrequencyData, optional
        A precomputed grid (:meth:`FrequencyData.build`); built when None.
    refine : bool
        Refine each peak by a bounded scalar search between the grid neighbours.
    continuous : bool
        Analyse the continuous loop (no hold, continuous PID) instead of the sampled one.
    """
    models = _check_models(models)
    h = 0.0 if continuous else loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    p1, p2 = loops.pids
    c1 = pid_frequency_response(p1, data.w, h)[None]
    c2 = pid_frequency_response(p2, data.w, h)[None]
    s1, s2, det = _sensitivities(data.g, c1, c2)
    integrators = int(p1.ki != 0) + int(p2.ki != 0)
    z = float(_encirclements(det, integrators)[0])
    ms, wp = [], []
    for i, s in enumerate((s1[0], s2[0])):
        k = int(np.nanargmax(s))
        peak, w_peak = float(s[k]), float(data.w[k])
        if refine and 0 < k < len(data.w) - 1:
            def neg(logw, i=i):
                w = np.exp(logw)
                g = _point_response(models, loops.pairing, h, w)[..., 0]
                a = pid_frequency_response(p1, w, h)
                b = pid_frequency_response(p2, w, h)
                m11, m22 = 1 + g[0, 0] * a, 1 + g[1, 1] * b
                d = m11 * m22 - g[0, 1] * g[1, 0] * a * b
                return -abs((m22 if i == 0 else m11) / d)
            res = optimize.minimize_scalar(neg, bounds=(math.log(data.w[k - 1]), math.log(data.w[k + 1])),
                                           method='bounded', options={'xatol': 1e-7})
            if -res.fun > peak:
                peak, w_peak = float(-res.fun), float(math.exp(res.x))
        ms.append(peak)
        wp.append(w_peak)
    # largest singular value of S = (I + G C)^-1, 2 x 2 per frequency
    gc = data.g * np.stack([c1[0], c2[0]])[None, :, :]
    eye = np.eye(2)[:, :, None]
    ret = np.moveaxis(eye + gc, -1, 0)
    with np.errstate(all='ignore'):
        sv = np.linalg.svd(ret, compute_uv=False)
    ms_mimo = float(np.max(1.0 / sv[:, -1]))
    n_unstable = int(round(z))
    return Robustness(tuple(ms), tuple(wp), bool(n_unstable == 0 and abs(z - n_unstable) < 0.25
                                                 and all(math.isfinite(v) for v in ms)), n_unstable, ms_mimo)


def lcm_max(models, loops: LoopSettings, data: FrequencyData | None = None, continuous: bool = False) -> float:
    """
    Luyben's biggest log modulus :math:`\\max_\\omega 20\\log_{10}|W/(1+W)|`, :math:`W = \\det(I+GC) - 1` (dB).
    """
    models = _check_models(models)
    h = 0.0 if continuous else loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    c1 = pid_frequency_response(loops.pids[0], data.w, h)[None]
    c2 = pid_frequency_response(loops.pids[1], data.w, h)[None]
    _, _, det = _sensitivities(data.g, c1, c2)
    wm = det - 1.0
    with np.errstate(divide='ignore', invalid='ignore'):
        lc = 20.0 * np.log10(np.abs(wm / det))
    return float(np.nanmax(lc))


# --------------------------------------------------------------------------------------------
# The sampled plant: pulse responses from the operational-matrix kernels


def _next_pow2(n: int) -> int:
    return 1 << max(1, int(n - 1).bit_length())


def step_response_points(model: FractionalModel, t: ArrayLike, h: float, oversample: int = OVERSAMPLE) -> np.ndarray:
    """
    Step response :math:`S(t)` of ``model`` (delay included) at the times ``t``, from its kernel.

    The block-pulse kernel on blocks of :math:`\\delta = h/` ``oversample`` gives block averages
    :math:`\\bar S_q` of the delay-free step response; the values at the block boundaries follow
    from the fourth-order reconstruction
    :math:`S(q\\delta) = (-\\bar S_{q-2} + 7\\bar S_{q-1} + 7\\bar S_q - \\bar S_{q+1})/12`
    (the mean of the two neighbours next to :math:`t = 0`, where a fractional response is not
    smooth; :math:`S(0) = 0`), and other times are interpolated linearly between boundaries.
    """
    t = np.asarray(t, dtype=float)
    if model.num_orders[0] >= model.den_orders[0]:
        raise ValueError(f'{model} is not strictly proper; the sampled loop needs strictly proper elements')
    tau = t - model.delay
    span = max(float(np.max(tau, initial=0.0)), h)
    delta = h / oversample
    m = _next_pow2(int(math.ceil(span / delta)) + 2)
    free = replace(model, delay=0.0)
    avg = np.cumsum(model_kernel(free, m, delta))
    edge = np.zeros(m + 1)
    edge[1:m] = 0.5 * (avg[:-1] + avg[1:])
    edge[m] = avg[-1]
    edge[2:m - 1] = (-avg[:-3] + 7.0 * avg[1:-2] + 7.0 * avg[2:-1] - avg[3:]) / 12.0
    return np.where(tau > 0, np.interp(tau, np.arange(m + 1) * delta, edge), 0.0)


@dataclass(frozen=True, eq=False)
class SampledPlant:
    """
    The plant at the sample rate: ``pulses[o, i, m]`` is output o's response at :math:`t_m` to a
    unit input i held on :math:`[0, h)` (``pulses[..., 0] = 0``: strictly proper, sampled before
    the input of the same instant acts).
    """

    pulses: np.ndarray
    h: float

    @classmethod
    def from_models(cls, models, h: float, samples: int, oversample: int = OVERSAMPLE) -> 'SampledPlant':
        """Pulse responses :math:`p[m] = S(mh - L) - S((m-1)h - L)` from the kernels of the four models."""
        models = _check_models(models)
        t = np.arange(samples + 1) * h
        pulses = np.zeros((2, 2, samples))
        for o in range(2):
            for i in range(2):
                s = step_response_points(models[f'g{o + 1}{i + 1}'], t, h, oversample)
                pulses[o, i, 1:] = np.diff(s)[:samples - 1]
        return cls(pulses, float(h))

    @classmethod
    def from_step_responses(cls, steps, h: float, samples: int) -> 'SampledPlant':
        """From step responses ``steps[o][i](t)`` (callables, delay included) at the sample instants."""
        t = np.arange(samples) * h
        pulses = np.zeros((2, 2, samples))
        for o in range(2):
            for i in range(2):
                s = np.asarray(steps[o][i](t), dtype=float)
                pulses[o, i] = np.concatenate([[s[0]], np.diff(s)])
        return cls(pulses, float(h))

    @property
    def samples(self) -> int:
        return int(self.pulses.shape[-1])

    def truncated(self, samples: int) -> 'SampledPlant':
        return SampledPlant(self.pulses[:, :, :samples], self.h)

    def loop_order(self, pairing) -> np.ndarray:
        """(2, 2, N) pulses in loop order."""
        return np.array([[self.pulses[pairing[i][0], pairing[j][1]] for j in range(2)] for i in range(2)])

    def respond(self, u: ArrayLike) -> np.ndarray:
        """Open-loop outputs (2, N) for inputs ``u`` (2, N), by input index."""
        u = np.asarray(u, dtype=float)
        n = u.shape[-1]
        return np.array([sum(causal_convolve(self.pulses[o, i, :n], u[i], n) for i in range(2)) for o in range(2)])


# --------------------------------------------------------------------------------------------
# Closed-loop simulation


@dataclass(frozen=True, eq=False)
class ClosedLoopResponse:
    """
    Closed-loop signals in loop order, deviations from the operating point.

    ``r``, ``y``, ``u`` have shape (2, N) (or (B, 2, N) for a batch): loop i's setpoint, its
    measured output and the input it drives; ``method`` is 'linear' or 'stepwise' (per candidate
    for a batch: ``stepwise`` marks those solved sample by sample).
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    stepwise: np.ndarray


def _gain_arrays(pids, h):
    """Per-loop arrays (2, B) of kp, ki, kd, b, c, tf, tt from pids[loop] = list of PidSettings."""
    keys = ('kp', 'ki', 'kd', 'b', 'c')
    out = {k: np.array([[getattr(p, k) for p in loop] for loop in pids]) for k in keys}
    out['tf'] = np.array([[p.filter_time() for p in loop] for loop in pids])
    out['tt'] = np.array([[p.tracking_time(h) for p in loop] for loop in pids])
    return out


def _series_controllers(g: dict, h: float, n: int):
    """Feedback and setpoint series (2, B, n) of the PID law (zero initial conditions)."""
    k = np.arange(n)
    tf = g['tf'][..., None]
    a = tf / (tf + h)
    with np.errstate(divide='ignore', invalid='ignore'):
        # (1 - q) / (1 - a q) = 1 + sum_k a^(k-1) (a - 1) q^k  (a = 0: 1 - q)
        filt = np.where(k == 0, 1.0, a ** np.maximum(k - 1, 0) * (a - 1.0))
    deriv = g['kd'][..., None] / (tf + h) * filt
    integ = g['ki'][..., None] * h * np.ones(n)
    unit = (k == 0).astype(float)
    cy = g['kp'][..., None] * unit + integ + deriv
    cr = (g['kp'] * g['b'])[..., None] * unit + integ + g['c'][..., None] * deriv
    return cy, cr


def _linear_solve(p: np.ndarray, cy: np.ndarray, cr: np.ndarray, r: np.ndarray):
    """u = (I + Cy P)^-1 Cr r, y = P u, as causal series (batch axis B second: cy (2, B, n))."""
    n = r.shape[-1]
    m11 = causal_convolve(cy[0], p[0, 0], n)
    m12 = causal_convolve(cy[0], p[0, 1], n)
    m21 = causal_convolve(cy[1], p[1, 0], n)
    m22 = causal_convolve(cy[1], p[1, 1], n)
    m11[..., 0] += 1.0
    m22[..., 0] += 1.0
    det = causal_convolve(m11, m22, n) - causal_convolve(m12, m21, n)
    with np.errstate(all='ignore'):
        inv = series_inverse(det)
        f1 = causal_convolve(cr[0], r[..., 0, :], n)
        f2 = causal_convolve(cr[1], r[..., 1, :], n)
        u1 = causal_convolve(inv, causal_convolve(m22, f1, n) - causal_convolve(m12, f2, n), n)
        u2 = causal_convolve(inv, causal_convolve(m11, f2, n) - causal_convolve(m21, f1, n), n)
        y1 = causal_convolve(p[0, 0], u1, n) + causal_convolve(p[0, 1], u2, n)
        y2 = causal_convolve(p[1, 0], u1, n) + causal_convolve(p[1, 1], u2, n)
    return np.stack([u1, u2], axis=-2), np.stack([y1, y2], axis=-2)


def _stepwise(p: np.ndarray, g: dict, h: float, limits: np.ndarray, anti_windup: str, r: np.ndarray,
              block: int = 64):
    """
    Sample-by-sample closed loop with the exact law (batch B): returns u, y of shape (B, 2, n).

    The convolution is blocked: inside a block of ``block`` samples each output takes the direct
    sum over the block's earlier inputs; at the block's end its inputs are convolved (FFT) into all
    later outputs.  The same sums as sample by sample, :math:`O(N \\cdot block + N^2 \\log N / block)`.
    """
    n = r.shape[-1]
    batch = g['kp'].shape[1]
    pid = DiscretePid(g['kp'].T, g['ki'].T, g['kd'].T, g['b'].T, g['c'].T, g['tf'].T, g['tt'].T, h,
                      limits[:, 0][None, :], limits[:, 1][None, :], 0.0, anti_windup)
    y = np.zeros((batch, 2, n))
    u = np.zeros((batch, 2, n))
    nfft = _next_pow2(n + block)
    p_hat = np.fft.rfft(p[:, :, :n], nfft)
    with np.errstate(all='ignore'):
        for s in range(0, n, block):
            e = min(s + block, n)
            for k in range(s, e):
                if k > s:
                    y[:, :, k] += np.einsum('ijl,bjl->bi', p[:, :, k - s:0:-1], u[:, :, s:k])
                u[:, :, k] = pid.update(r[..., k], y[:, :, k])
            if not np.all(np.isfinite(u[:, :, s:e])):
                u[:, :, s:] = np.nan
                y[:, :, s:] = np.nan
                break
            if e < n:
                c = np.fft.irfft(np.einsum('ijf,bjf->bif', p_hat, np.fft.rfft(u[:, :, s:e], nfft)), nfft)
                y[:, :, e:] += c[:, :, e - s:n - s]
    return u, y


def simulate_loops(plant: SampledPlant, loops: LoopSettings, r: ArrayLike, pids=None,
                   method: str = 'auto') -> ClosedLoopResponse:
    """
    Closed-loop response of the sampled plant under the two discrete PIDs.

    Parameters
    ----------
    plant : SampledPlant
    loops : LoopSettings
        Sample time (must equal ``plant.h``), pairing, limits, anti-windup, operating point.
    r : array_like, shape (2, N)
        Setpoint deviations by loop; ``r[:, 0]`` should be 0 (the loop starts at rest, as the
        PID's first sample has no derivative).
    pids : list of (PidSettings, PidSettings), optional
        A batch of candidate controllers (default: ``loops.pids`` alone).
    method : {'auto', 'linear', 'series', 'stepwise'}
        'linear': the causal series solved on a circle in the z-plane (FFT), limits ignored;
        'series': the same by the power-series algebra (Newton's series inverse), a check;
        'stepwise': sample by sample with the limits; 'auto': 'linear', and stepwise for the
        candidates whose input reaches a limit.

    Returns
    -------
    ClosedLoopResponse
        Arrays (2, N) when ``pids`` is None, else (B, 2, N).
    """
    if abs(plant.h - loops.sample_time) > 1e-12 * loops.sample_time:
        raise ValueError(f'plant sampled at {plant.h!r} s, loops at {loops.sample_time!r} s')
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[0] != 2:
        raise ValueError(f'r must have shape (2, N); got {r.shape}')
    n = r.shape[-1]
    if n > plant.samples:
        raise ValueError(f'the plant holds {plant.samples} samples, the setpoints {n}')
    if method not in ('auto', 'linear', 'series', 'stepwise'):
        raise ValueError(f"method must be 'auto', 'linear', 'series' or 'stepwise'; got {method!r}")
    single = pids is None
    batch = [loops.pids] if single else [tuple(c) for c in pids]
    g = _gain_arrays([[c[i] for c in batch] for i in range(2)], loops.sample_time)
    p = plant.loop_order(loops.pairing)[:, :, :n]
    u, y, step = _LoopSolver(p, loops, r).solve(g, method)
    t = np.arange(n) * loops.sample_time
    if single:
        return ClosedLoopResponse(t, r, y[0], u[0], step)
    return ClosedLoopResponse(t, np.broadcast_to(r, u.shape), y, u, step)


class _LoopSolver:
    """
    Closed-loop solver for one plant (loop order, (2, 2, N)) and one setpoint sequence (2, N).

    The linear solve evaluates the causal series on the circle :math:`|z| = \\rho > 1`: the
    transforms of the plant pulses and of the setpoints are computed once (FFT of
    :math:`x_m \\rho^{-m}`, :math:`M \\ge 2N` points), the controllers are rational in
    :math:`q = z^{-1}`, the 2 x 2 closed loop is solved pointwise and transformed back; the samples
    beyond :math:`M` alias in with weight :math:`\\rho^{-M} = 10^{-14}` (bounded responses of a
    stable loop), the round-off grows by at most :math:`\\rho^N \\le 10^7`.
    """

    def __init__(self, p: np.ndarray, loops: LoopSettings, r: np.ndarray) -> None:
        self.p = p
        self.loops = loops
        self.r = r
        n = r.shape[-1]
        self.n = n
        self.m = _next_pow2(2 * n)
        self.rho = 10.0 ** (14.0 / self.m)
        damp = self.rho ** -np.arange(n)
        self.p_hat = np.fft.rfft(p[:, :, :n] * damp, self.m)
        self.r_hat = np.fft.rfft(r * damp, self.m)
        q = np.exp(-2j * math.pi * np.arange(self.m // 2 + 1) / self.m) / self.rho
        h = loops.sample_time
        self.q = q
        self.integ = h / (1.0 - q)
        self.diff = 1.0 - q
        self.undamp = self.rho ** np.arange(n)

    def linear(self, g: dict):
        """u, y (B, 2, N) of the unlimited loops."""
        h = self.loops.sample_time
        kp, ki, kd, b, c, tf = (g[k][..., None] for k in ('kp', 'ki', 'kd', 'b', 'c', 'tf'))
        integ = ki * self.integ
        deriv = kd * self.diff / (tf * self.diff + h)
        cy = kp + integ + deriv
        cr = kp * b + integ + c * deriv
        p = self.p_hat
        with np.errstate(all='ignore'):
            m11 = 1.0 + cy[0] * p[0, 0]
            m12 = cy[0] * p[0, 1]
            m21 = cy[1] * p[1, 0]
            m22 = 1.0 + cy[1] * p[1, 1]
            f1 = cr[0] * self.r_hat[0]
            f2 = cr[1] * self.r_hat[1]
            det = m11 * m22 - m12 * m21
            u1 = (m22 * f1 - m12 * f2) / det
            u2 = (m11 * f2 - m21 * f1) / det
            y1 = p[0, 0] * u1 + p[0, 1] * u2
            y2 = p[1, 0] * u1 + p[1, 1] * u2
            out = np.fft.irfft(np.stack([u1, u2, y1, y2], axis=1), self.m)[..., :self.n] * self.undamp
        return out[:, :2], out[:, 2:]

    def series(self, g: dict):
        """u, y (B, 2, N) of the unlimited loops by the power-series algebra (Newton inverse)."""
        cy, cr = _series_controllers(g, self.loops.sample_time, self.n)
        return _linear_solve(self.p[:, :, :self.n], cy, cr, np.broadcast_to(self.r, (cy.shape[1], 2, self.n)))

    def solve(self, g: dict, method: str = 'auto'):
        """u, y (B, 2, N) and the mask of candidates solved stepwise."""
        loops = self.loops
        batch = g['kp'].shape[1]
        limits = loops.deviation_limits
        if method == 'stepwise':
            u, y = _stepwise(self.p, g, loops.sample_time, limits, loops.anti_windup, self.r)
            return u, y, np.ones(batch, dtype=bool)
        u, y = self.series(g) if method == 'series' else self.linear(g)
        step = np.zeros(batch, dtype=bool)
        if method == 'auto' and loops.limited:
            lo = limits[:, 0][None, :, None]
            hi = limits[:, 1][None, :, None]
            hit = np.any((u < lo) | (u > hi), axis=(1, 2)) & np.all(np.isfinite(u), axis=(1, 2))
            if np.any(hit):
                gs = {k: v[:, hit] for k, v in g.items()}
                us, ys = _stepwise(self.p, gs, loops.sample_time, limits, loops.anti_windup, self.r)
                u[hit], y[hit] = us, ys
                step = hit
        return u, y, step


# --------------------------------------------------------------------------------------------
# Setpoint steps and performance


@dataclass(frozen=True)
class StepSequence:
    """
    Setpoint steps of the two loops in turn: loop 1 by ``amplitudes[0]`` at ``lead``, loop 2 by
    ``amplitudes[1]`` one ``segment`` later; ``2 segment + lead`` long.  Deviations from the
    operating point, by loop.
    """

    amplitudes: tuple = (1.0, 1.0)
    segment: float = 100.0
    lead: float | None = None        # None: one sample

    def __post_init__(self) -> None:
        amps = tuple(_finite('StepSequence.amplitudes', a) for a in self.amplitudes)
        if len(amps) != 2 or not all(amps):
            raise ValueError(f'StepSequence.amplitudes needs two non-zero values; got {self.amplitudes!r}')
        object.__setattr__(self, 'amplitudes', amps)
        seg = _finite('StepSequence.segment', self.segment)
        if seg <= 0:
            raise ValueError(f'StepSequence.segment must be > 0; got {self.segment!r}')
        object.__setattr__(self, 'segment', seg)
        if self.lead is not None and _finite('StepSequence.lead', self.lead) < 0:
            raise ValueError(f'StepSequence.lead must be >= 0; got {self.lead!r}')

    def indices(self, h: float) -> tuple[int, int, int]:
        """Sample indices of the two steps and the length N."""
        lead = max(1, int(round((self.lead if self.lead is not None else h) / h)))
        seg = int(round(self.segment / h))
        return lead, lead + seg, lead + 2 * seg

    def setpoints(self, h: float) -> np.ndarray:
        """(2, N) setpoint deviations by loop."""
        k1, k2, n = self.indices(h)
        r = np.zeros((2, n))
        r[0, k1:] = self.amplitudes[0]
        r[1, k2:] = self.amplitudes[1]
        return r

    def to_dict(self) -> dict:
        return {'amplitudes': list(self.amplitudes), 'segment': self.segment, 'lead': self.lead}


@dataclass(frozen=True)
class Performance:
    """
    Time-domain figures of a step sequence, by loop.

    ``iae``: :math:`h\\sum_k |r_k - y_k|` over the whole sequence; ``overshoot``: percent of the
    loop's own step; ``interaction``: the peak deviation of the loop while the *other* loop
    steps, relative to the other loop's step; ``u_peak``: max :math:`|\\tilde u|`;
    ``u_variation``: :math:`\\sum_k |\\Delta u_k|`; ``saturation``: total time at a limit (s);
    ``saturation_run``: the longest stretch at a limit (s); ``settled``: the error of each loop
    at the end of its step segment, relative to its step.
    """

    iae: tuple
    overshoot: tuple
    interaction: tuple
    u_peak: tuple
    u_variation: tuple
    saturation: tuple
    saturation_run: tuple
    settled: tuple
    finite: bool

    @property
    def iae_total(self) -> float:
        return float(sum(self.iae))

    def to_dict(self) -> dict:
        keys = ('iae', 'overshoot', 'interaction', 'u_peak', 'u_variation', 'saturation', 'saturation_run', 'settled')
        out = {k: list(getattr(self, k)) for k in keys}
        out['finite'] = self.finite
        return out


def _longest_run(mask: np.ndarray) -> np.ndarray:
    """Longest run of True along the last axis (samples)."""
    m = mask.astype(np.int64)
    out = np.zeros(m.shape[:-1], dtype=np.int64)
    run = np.zeros(m.shape[:-1], dtype=np.int64)
    for k in range(m.shape[-1]):
        run = (run + 1) * m[..., k]
        out = np.maximum(out, run)
    return out


def performance_arrays(resp: ClosedLoopResponse, steps: StepSequence, loops: LoopSettings) -> dict:
    """The figures of :class:`Performance` as arrays (B, 2) for a batch response (B, 2, N)."""
    h = loops.sample_time
    y = resp.y if resp.y.ndim == 3 else resp.y[None]
    u = resp.u if resp.u.ndim == 3 else resp.u[None]
    r = np.broadcast_to(resp.r, y.shape)
    k1, k2, n = steps.indices(h)
    amps = np.array(steps.amplitudes)
    e = r - y
    finite = np.all(np.isfinite(y), axis=(1, 2)) & np.all(np.isfinite(u), axis=(1, 2))
    with np.errstate(all='ignore'):
        iae = h * np.sum(np.abs(e), axis=-1)
        own = [slice(k1, k2), slice(k2, n)]
        other = [slice(k2, n), slice(k1, k2)]
        overshoot = np.stack([100.0 * np.maximum(np.max(y[:, i, own[i]], axis=-1) / amps[i] - 1.0, 0.0)
                              if amps[i] > 0 else
                              100.0 * np.maximum(np.min(y[:, i, own[i]], axis=-1) / amps[i] - 1.0, 0.0)
                              for i in range(2)], axis=-1)
        inter = np.stack([np.max(np.abs(e[:, i, other[i]]), axis=-1) / abs(amps[1 - i]) for i in range(2)], axis=-1)
        u_peak = np.max(np.abs(u), axis=-1)
        u_var = np.sum(np.abs(np.diff(u, axis=-1)), axis=-1)
        lim = loops.deviation_limits
        tol = 1e-9 * np.maximum(1.0, np.abs(np.where(np.isfinite(lim), lim, 0.0)))
        at = (u <= (lim[:, 0] + tol[:, 0])[None, :, None]) | (u >= (lim[:, 1] - tol[:, 1])[None, :, None])
        sat = h * np.sum(at, axis=-1)
        run = h * _longest_run(at) if np.any(at) else np.zeros(at.shape[:-1])
        settled = np.stack([np.abs(e[:, 0, k2 - 1]) / abs(amps[0]), np.abs(e[:, 1, n - 1]) / abs(amps[1])], axis=-1)
    bad = ~finite
    for arr in (iae, overshoot, inter, u_peak, u_var, settled):
        arr[bad] = np.inf
    return {'iae': iae, 'overshoot': overshoot, 'interaction': inter, 'u_peak': u_peak, 'u_variation': u_var,
            'saturation': sat, 'saturation_run': run, 'settled': settled, 'finite': finite}


def performance(resp: ClosedLoopResponse, steps: StepSequence, loops: LoopSettings) -> Performance:
    """The :class:`Performance` of one response (2, N)."""
    a = performance_arrays(resp, steps, loops)
    return Performance(*(tuple(float(v) for v in a[k][0]) for k in (
        'iae', 'overshoot', 'interaction', 'u_peak', 'u_variation', 'saturation', 'saturation_run', 'settled')),
        finite=bool(a['finite'][0]))


# --------------------------------------------------------------------------------------------
# The classic reference: ultimate points, Ziegler-Nichols, BLT


def ultimate_from_model(model, h: float = 0.0, w_max: float | None = None,
                        sign: float | None = None) -> tuple[float, float]:
    """
    Ultimate gain and period of one element under proportional control.

    The first frequency where the phase lag of :math:`\\sigma G` reaches 180 degrees (the sampled
    :math:`G_d` for ``h > 0``): :math:`K_u = 1/G(j\\omega_u)` (real, of the sign :math:`\\sigma`),
    :math:`P_u = 2\\pi/\\omega_u`.  :math:`\\sigma` is ``sign`` (e.g. that of the running
    controller) or the sign of the static gain.

    Raises
    ------
    ValueError
        If the phase lag stays below 180 degrees, or :math:`\\sigma G(0) < 0` (the model
        contradicts the sign of the loop).
    """
    k0 = model.static_gain()
    sign = math.copysign(1.0, k0 if sign is None or sign == 0 else sign)
    if math.isfinite(k0) and k0 * sign < 0:
        raise ValueError(f'{model} has a static gain of sign {math.copysign(1, k0):+.0f}, the loop runs with '
                         f'gains of sign {sign:+.0f}: the model contradicts the loop')
    hi = w_max or (math.pi / h if h > 0 else 1e3 / max(_characteristic_time(model), 1e-9))
    w = np.logspace(math.log10(hi) - 6, math.log10(hi), 6001)
    g = sign * sampled_frequency_response(model, w, h)
    phase = np.unwrap(np.angle(g))
    below = np.flatnonzero(phase <= -math.pi)
    if below.size == 0 or below[0] == 0:
        raise ValueError(f'the phase lag of {model} does not reach 180 deg below {hi:.3g} rad/s: no ultimate point')
    k = below[0]

    def f(logw):
        ph = np.unwrap(np.angle(sign * sampled_frequency_response(model, np.array([w[k - 1], math.exp(logw)]), h)))
        return ph[-1] + math.pi
    wu = math.exp(optimize.brentq(f, math.log(w[k - 1]), math.log(w[k]), xtol=1e-13))
    gu = sampled_frequency_response(model, np.array([wu]), h)[0]
    return float(sign / abs(gu)), float(2.0 * math.pi / wu)


def _oscillation(t: np.ndarray, x: np.ndarray, skip: int = 1, deadband: float = 0.0) -> tuple[float, float, int]:
    """
    Mean period and half peak-to-peak amplitude between upward mean crossings, first ``skip`` cycles left out.

    ``deadband``: the Schmitt trigger of ``relay_pid.tuning.oscillation_metrics`` (a crossing
    counts once the centred signal went below ``-deadband`` and rises above ``+deadband``; its
    time is the last interpolated zero crossing before that).
    """
    xc = x - np.mean(x)
    k = np.nonzero((xc[:-1] <= 0.0) & (xc[1:] > 0.0))[0]
    tc = t[k] + (t[k + 1] - t[k]) * (-xc[k]) / (xc[k + 1] - xc[k])
    if deadband > 0.0:
        keep, armed, j, last = [], False, 0, None
        for i in range(xc.size):
            while j < k.size and k[j] < i:
                last = j
                j += 1
            if xc[i] < -deadband:
                armed = True
            elif armed and xc[i] > deadband and last is not None:
                keep.append(last)
                armed = False
        tc, k = tc[keep], k[keep]
    if tc.size < 2 + skip:
        raise ValueError(f'found {tc.size} upward crossings: need at least {2 + skip} for {1 + skip} cycles')
    amps = np.array([(np.max(x[a:b + 2]) - np.min(x[a:b + 2])) / 2.0 for a, b in zip(k[:-1], k[1:])])
    return float(np.mean(np.diff(tc)[skip:])), float(np.mean(amps[skip:])), int(tc.size - 1 - skip)


def relay_ultimate(t: ArrayLike, y: ArrayLike, relay: ArrayLike, loops: LoopSettings, heights,
                   signs=(1, 1), window: float | None = None, skip: int = 1, deadband=(0.0, 0.0),
                   smooth=1) -> tuple:
    """
    Ultimate gain and period of each loop from a closed-loop relay record (describing function).

    The relay of loop i (height :math:`d_i`) in parallel with its running PID makes the loop
    oscillate where :math:`1 + (C_i + \\sigma_i K_u') G_i^{\\mathrm{eff}} = 0`, with
    :math:`K_u' = 4 d_i / (\\pi a_i)` (``relay_pid.tuning.ultimate_from_relay``) and :math:`a_i`,
    :math:`P_i` the amplitude and period of the loop's measured output (half peak-to-peak and the
    mean interval of upward mean crossings, the first ``skip`` cycles left out:
    ``relay_pid.tuning.oscillation_metrics``).  The ultimate gain of the loop (the other loop
    closed, as it was in the experiment) is then :math:`K_u = \\sigma_i |C_i(e^{j\\omega_i h}) +
    \\sigma_i K_u'|`: exactly :math:`k_p + \\sigma_i K_u'` for a P controller; for PI/PID the
    phase of :math:`C_i` at :math:`\\omega_i` is neglected.  :math:`\\sigma_i` is the sign of the
    loop's process gain.

    Parameters
    ----------
    t : array_like, shape (N,)
    y : array_like, shape (2, N)
        Measured outputs by output index.
    relay : array_like, shape (N,)
        1 where a relay was in.
    loops : LoopSettings
        The loops as they ran in the experiment (pairing, PIDs).
    heights, signs : (float, float)
        Relay heights and process-gain signs by loop.
    window : float, optional
        Analyse only this long from the first relay sample (s).
    deadband : (float, float)
        Schmitt-trigger band of the crossings by loop (0: none, the classic analysis); under
        measurement noise a few noise standard deviations, or noise crossings shorten the period.
    smooth : int or 'auto'
        Width (samples) of a centred moving average applied before the analysis (1: none); it
        keeps noise peaks out of the amplitude.  'auto': a twentieth of the period found without
        it (the fundamental then loses less than 0.5 %).

    Returns
    -------
    ((Ku1, Pu1), (Ku2, Pu2))
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    on = np.asarray(relay) > 0.5
    if not np.any(on):
        raise ValueError('the record has no relay samples')
    k0 = int(np.flatnonzero(on)[0])
    sel = np.arange(t.size) >= k0
    sel &= on
    if window is not None:
        sel &= t < t[k0] + window
    out = []
    for i in range(2):
        d = _finite('relay height', heights[i])
        if d <= 0:
            raise ValueError(f'relay heights must be > 0; got {heights!r}')
        sigma = 1.0 if signs[i] >= 0 else -1.0
        x = y[loops.pairing[i][0], sel]
        width = smooth
        if smooth == 'auto':
            width = int(round(_oscillation(t[sel], x, skip, float(deadband[i]))[0] / (20.0 * loops.sample_time)))
        if int(width) > 1:
            w = int(width)
            x = np.convolve(np.pad(x, (w // 2, w - 1 - w // 2), mode='edge'), np.ones(w) / w, 'valid')
        period, amp, _ = _oscillation(t[sel], x, skip, float(deadband[i]))
        ku_relay = 4.0 * d / (math.pi * amp)
        c = pid_frequency_response(loops.pids[i], np.array([2 * math.pi / period]), loops.sample_time)[0]
        out.append((float(sigma * abs(c + sigma * ku_relay)), float(period)))
    return tuple(out)


def ziegler_nichols(ku: float, pu: float, kind: str = 'pi') -> tuple[float, float, float]:
    """
    Ziegler-Nichols ultimate-cycle settings as parallel gains ``(kp, ki, kd)``.

    PI: :math:`K_c = K_u/2.2`, :math:`T_I = P_u/1.2`; PID: :math:`K_c = K_u/1.7`,
    :math:`T_I = P_u/2`, :math:`T_D = P_u/8`; :math:`k_i = K_c/T_I`, :math:`k_d = K_c T_D`.
    """
    if kind == 'pi':
        kc, ti, td = ku / 2.2, pu / 1.2, 0.0
    elif kind == 'pid':
        kc, ti, td = ku / 1.7, pu / 2.0, pu / 8.0
    else:
        raise ValueError(f"kind must be 'pi' or 'pid'; got {kind!r}")
    return kc, kc / ti, kc * td


@dataclass(frozen=True)
class BltResult:
    """BLT settings: the PIDs, the detuning factor F, the biggest log modulus there (dB), the ultimate points."""

    pids: tuple
    detuning: float
    lcm: float
    ultimate: tuple
    kind: str
    criterion: str
    continuous: bool = False

    def to_dict(self) -> dict:
        return {'pids': [p.as_dict() for p in self.pids], 'detuning': self.detuning, 'lcm_db': self.lcm,
                'ultimate': [list(u) for u in self.ultimate], 'kind': self.kind, 'criterion': self.criterion}


def _blt_pids(loops, ultimate, kind, f):
    pids = []
    for pid, (ku, pu) in zip(loops.pids, ultimate):
        kc, ki, kd = ziegler_nichols(ku, pu, kind)
        ti = kc / ki
        td = kd / kc
        kp = kc / f
        pids.append(pid.with_gains(kp, kp / (ti * f), kp * td / f if td else 0.0))
    return tuple(pids)


def blt(models, loops: LoopSettings, ultimate=None, kind: str = 'pi', detuning: float | None = None,
        lcm_target: float = 4.0, continuous: bool = False, data: FrequencyData | None = None) -> BltResult:
    """
    Biggest-log-modulus tuning (Luyben 1986) of the two loops.

    Parameters
    ----------
    models : dict
        The four elements (the criterion is evaluated on them).
    loops : LoopSettings
        Sample time, pairing and the law (weights, filter ratio) the settings are for.
    ultimate : ((Ku1, Pu1), (Ku2, Pu2)), optional
        By loop, e.g. from :func:`relay_ultimate`; default: each paired diagonal element's own
        ultimate point (:func:`ultimate_from_model`, the other loop open, as Luyben).
    kind : {'pi', 'pid'}
        Ziegler-Nichols PI (Luyben's choice) or PID (:math:`T_D` divided by F as well).
    detuning : float, optional
        A fixed F instead of the log-modulus criterion.
    lcm_target : float
        :math:`L_{cm}^{\\max}` in dB; Luyben's :math:`2n = 4` dB for a 2 x 2 system.
    continuous : bool
        Continuous loop (the literature's setting) instead of the sampled one.
    """
    models = _check_models(models)
    h = 0.0 if continuous else loops.sample_time
    if ultimate is None:
        pairs = [f'g{m + 1}{a + 1}' for m, a in loops.pairing]
        ultimate = tuple(ultimate_from_model(models[name], h, sign=pid.kp or None)
                         for name, pid in zip(pairs, loops.pids))
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)

    def lcm(f):
        return lcm_max(models, loops.with_pids(_blt_pids(loops, ultimate, kind, f)), data, continuous)
    if detuning is not None:
        f = _finite('detuning', detuning)
        if f <= 0:
            raise ValueError(f'detuning must be > 0; got {detuning!r}')
        criterion = 'fixed'
    else:
        criterion = 'lcm'
        if lcm(1.0) <= lcm_target:
            f = 1.0
        else:
            hi = 2.0
            while lcm(hi) > lcm_target:
                hi *= 2.0
                if hi > 1e4:
                    raise ValueError(f'no detuning factor below 1e4 brings L_cm down to {lcm_target} dB')
            f = optimize.brentq(lambda x: lcm(x) - lcm_target, hi / 2.0 if hi > 2 else 1.0, hi, xtol=1e-10)
    pids = _blt_pids(loops, ultimate, kind, f)
    return BltResult(pids, float(f), lcm(f), tuple(tuple(u) for u in ultimate), kind, criterion, continuous)


# --------------------------------------------------------------------------------------------
# Evaluation and design


@dataclass(frozen=True)
class DesignOptions:
    """
    Options of :func:`design` and :func:`evaluate`.

    Attributes
    ----------
    ms_max : float or (float, float)
        Maximum sensitivity allowed per loop (each with the other closed); > 1.
    overshoot_max : float
        Overshoot allowed on each loop's own step (%).
    saturation_max : float or None
        Longest stretch an input may sit at a limit (s); None: 5 % of a step segment.
    structure : {'pid', 'pi'}
        Controllers designed (the derivative filter ratio N of the current PIDs is kept).
    setpoint_weights : bool
        Design the setpoint weights too: :math:`b \\in [0, 1]` of the proportional term and, for
        PIDs, :math:`c \\in [0, 1]` of the derivative term (relay_pid's ranges).  They shape the
        response to setpoints only: Ms and the response to disturbances do not depend on them, so
        the feedback gains can go as far as Ms allows while b and c keep the overshoot down (a
        two-degree-of-freedom PID, Åström and Hägglund 2006, ch. 3).  False (default): the running
        b and c.
    steps : StepSequence or None
        The step sequence of the criterion; None: ``amplitudes`` and a segment of eight times the
        slower paired element's characteristic time (delay + 63 % rise time).
    amplitudes : (float, float)
        Step sizes by loop when ``steps`` is None.
    search_range : float
        The search box: the seed's :math:`|k_p|` and :math:`|k_i|` divided and multiplied by it;
        :math:`T_d = k_d/k_p` from 0 to half the seed's :math:`T_i`.
    popsize, maxiter, seed : int
        Differential evolution (scipy), deterministic for a seed.
    polish : bool
        A compass search from the best point (batched: all neighbours in one evaluation).
    margin : float
        Relative margin on ``ms_max`` during the search (the grid slightly under-estimates a peak).
    reference : {'model', 'none'}
        Compute the BLT reference on the model (ultimate points of the diagonal elements) when no
        reference is given to :func:`design`.
    """

    ms_max: float | tuple = 1.6
    overshoot_max: float = 20.0
    saturation_max: float | None = None
    structure: str = 'pid'
    setpoint_weights: bool = False
    steps: StepSequence | None = None
    amplitudes: tuple = (1.0, 1.0)
    search_range: float = 20.0
    popsize: int = 12
    maxiter: int = 60
    seed: int = 0
    polish: bool = True
    margin: float = 0.002
    reference: str = 'model'

    def __post_init__(self) -> None:
        limits = np.broadcast_to(np.asarray(self.ms_max, dtype=float), (2,)) if np.ndim(self.ms_max) <= 1 else None
        if limits is None or not np.all(np.isfinite(limits)) or not np.all(limits > 1.0):
            raise ValueError(f'ms_max must be > 1 (|S| tends to 1 at high frequency), one value or one per '
                             f'loop; got {self.ms_max!r}')
        if _finite('overshoot_max', self.overshoot_max) < 0:
            raise ValueError(f'overshoot_max must be >= 0 (%); got {self.overshoot_max!r}')
        if self.saturation_max is not None and _finite('saturation_max', self.saturation_max) < 0:
            raise ValueError(f'saturation_max must be >= 0 (s); got {self.saturation_max!r}')
        if self.structure not in ('pid', 'pi'):
            raise ValueError(f"structure must be 'pid' or 'pi'; got {self.structure!r}")
        if not _finite('search_range', self.search_range) > 1.0:
            raise ValueError(f'search_range must be > 1; got {self.search_range!r}')
        if self.reference not in ('model', 'none'):
            raise ValueError(f"reference must be 'model' or 'none'; got {self.reference!r}")
        if int(self.popsize) < 4 or int(self.maxiter) < 1:
            raise ValueError(f'popsize must be >= 4 and maxiter >= 1; got {self.popsize}, {self.maxiter}')

    @property
    def ms_limits(self) -> tuple:
        """``ms_max`` per loop."""
        return tuple(float(v) for v in np.broadcast_to(np.asarray(self.ms_max, dtype=float), (2,)))

    def step_sequence(self, models, pairing=((0, 0), (1, 1))) -> StepSequence:
        """The steps of the criterion (``steps``, or the default from the paired elements)."""
        if self.steps is not None:
            return self.steps
        models = _check_models(models)
        slow = max(_characteristic_time(models[f'g{m + 1}{a + 1}']) for m, a in pairing)
        return StepSequence(tuple(self.amplitudes), 8.0 * slow)

    def saturation_limit(self, steps: StepSequence) -> float:
        return 0.05 * steps.segment if self.saturation_max is None else float(self.saturation_max)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One pair of PIDs on the model: robustness, performance, whether the constraints hold and why not."""

    pids: tuple
    robustness: Robustness
    performance: Performance
    feasible: bool
    reasons: tuple
    response: ClosedLoopResponse = field(repr=False)

    def to_dict(self) -> dict:
        return {'pids': [p.as_dict() for p in self.pids], 'robustness': self.robustness.to_dict(),
                'performance': self.performance.to_dict(), 'iae_total': self.performance.iae_total,
                'feasible': self.feasible, 'reasons': list(self.reasons)}


def _reasons(rob: Robustness, perf: Performance, options: DesignOptions, steps: StepSequence) -> tuple:
    out = []
    if not rob.stable:
        out.append(f'closed loop unstable ({rob.unstable_poles} poles outside the unit circle by the '
                   f'generalised Nyquist criterion)')
    if not perf.finite:
        out.append('the simulated closed loop diverges')
    for i in range(2):
        if rob.ms[i] > options.ms_limits[i]:
            out.append(f'loop {i + 1}: Ms = {rob.ms[i]:.3f} > {options.ms_limits[i]:.4g}')
        if perf.overshoot[i] > options.overshoot_max:
            out.append(f'loop {i + 1}: overshoot {perf.overshoot[i]:.1f} % > {options.overshoot_max:g} %')
        lim = options.saturation_limit(steps)
        if perf.saturation_run[i] > lim:
            out.append(f'loop {i + 1}: input at its limit for {perf.saturation_run[i]:.3g} s on end '
                       f'(> {lim:.3g} s)')
    return tuple(out)


def evaluate(models, loops: LoopSettings, pids=None, options: DesignOptions | None = None,
             plant: SampledPlant | None = None, data: FrequencyData | None = None) -> Evaluation:
    """
    Robustness and step-sequence performance of ``pids`` (default ``loops.pids``) on the model.

    ``plant`` and ``data`` are the sampled plant and frequency grid, built when not given.
    """
    options = options or DesignOptions()
    models = _check_models(models)
    loops = loops if pids is None else loops.with_pids(pids)
    steps = options.step_sequence(models, loops.pairing)
    r = steps.setpoints(loops.sample_time)
    if plant is None or plant.samples < r.shape[1]:
        plant = SampledPlant.from_models(models, loops.sample_time, r.shape[1])
    rob = robustness(models, loops, data)
    # the series solves assume a stable loop; an unstable one is simulated as it diverges
    resp = simulate_loops(plant, loops, r, method='auto' if rob.stable else 'stepwise')
    perf = performance(resp, steps, loops)
    reasons = _reasons(rob, perf, options, steps)
    return Evaluation(loops.pids, rob, perf, not reasons, reasons, resp)


@dataclass(frozen=True, eq=False)
class TuningResult:
    """
    Result of :func:`design`.

    ``old``, ``new`` and ``reference`` (the BLT settings, or None) are :class:`Evaluation` on the
    model; ``ok`` is True when the new PIDs meet every constraint (``reasons`` say why not);
    ``notes`` say what else the design met (a reference that could not be computed, a model that
    contradicts the running loops);
    ``improvement`` is :math:`1 - \\mathrm{IAE}_{new} / \\mathrm{IAE}_{old}` of the normalised
    totals (NaN when the old loops are unstable).
    """

    new: Evaluation
    old: Evaluation
    reference: Evaluation | None
    blt: BltResult | None
    steps: StepSequence
    options: DesignOptions
    ok: bool
    reasons: tuple
    evaluations: int
    elapsed: float
    notes: tuple = ()

    @property
    def pids(self) -> tuple:
        return self.new.pids

    @property
    def improvement(self) -> float:
        a = _objective_value(self.old.performance, self.steps)
        b = _objective_value(self.new.performance, self.steps)
        return float(1.0 - b / a) if math.isfinite(a) and a > 0 else float('nan')

    def to_dict(self) -> dict:
        o = self.options
        return {
            'ok': self.ok, 'reasons': list(self.reasons), 'notes': list(self.notes),
            'new': self.new.to_dict(), 'old': self.old.to_dict(),
            'reference': None if self.reference is None else {**self.reference.to_dict(), 'blt': self.blt.to_dict()},
            'improvement': self.improvement, 'steps': self.steps.to_dict(),
            'options': {'ms_max': list(o.ms_limits), 'overshoot_max': o.overshoot_max,
                        'saturation_max': o.saturation_limit(self.steps), 'structure': o.structure,
                        'search_range': o.search_range, 'popsize': o.popsize, 'maxiter': o.maxiter, 'seed': o.seed},
            'evaluations': self.evaluations, 'elapsed_s': self.elapsed,
        }


def _objective_value(perf: Performance, steps: StepSequence) -> float:
    return float(sum(v / abs(a) for v, a in zip(perf.iae, steps.amplitudes)))


class _Problem:
    """Batch objective of the search: x (d, B) -> penalised normalised IAE (B,)."""

    def __init__(self, models, loops, options, steps, plant, data, seed_pids):
        self.loops = loops
        self.options = options
        self.steps = steps
        self.data = data
        self.h = loops.sample_time
        self.r = steps.setpoints(self.h)
        self.solver = _LoopSolver(plant.loop_order(loops.pairing)[:, :, :self.r.shape[1]], loops, self.r)
        self.sign = np.array([math.copysign(1.0, p.kp) for p in seed_pids])
        kp = np.array([abs(p.kp) for p in seed_pids])
        ki = np.array([abs(p.ki) for p in seed_pids])
        ti = kp / ki
        span = math.log10(options.search_range)
        self.with_d = options.structure == 'pid'
        self.with_weights = bool(options.setpoint_weights)
        # The box spans the seed and, when its signs agree, the running gains, each widened by
        # search_range: a reference that the model makes very slow (the TRMS yaw: BLT's ki is
        # 1/1500 of the running one) must not shut the search out of the gains that work.
        running = [p for p in loops.pids]
        bounds = []
        for i in range(2):
            kps, kis, tds = [kp[i]], [ki[i]], [0.5 * ti[i]]
            old = running[i]
            if old.kp * self.sign[i] > 0 and old.ki * self.sign[i] > 0:
                kps.append(abs(old.kp))
                kis.append(abs(old.ki))
                tds.append(abs(old.kp / old.ki) * 0.5)
                if old.kd * self.sign[i] > 0:
                    tds.append(1.5 * abs(old.kd / old.kp))
            bounds += [(math.log10(min(kps)) - span, math.log10(max(kps)) + span),
                       (math.log10(min(kis)) - span, math.log10(max(kis)) + span)]
            if self.with_d:
                bounds.append((0.0, max(tds)))
            if self.with_weights:
                bounds += [(0.0, 1.0)] * (2 if self.with_d else 1)
        self.bounds = bounds
        self.law = loops.pids
        self.ms_limit = np.array(options.ms_limits) * (1.0 - options.margin)
        self.sat_limit = options.saturation_limit(steps)
        self.scale = 1.0
        self.evaluations = 0
        self.integrators = 2

    @property
    def dim(self) -> int:
        return len(self.bounds)

    @property
    def per_loop(self) -> int:
        """Search coordinates per loop: log kp, log ki[, Td][, b[, c]]."""
        gains = 3 if self.with_d else 2
        return gains + ((2 if self.with_d else 1) if self.with_weights else 0)

    def gains(self, x: np.ndarray):
        """(kp, ki, kd) arrays (2, B) from x (d, B)."""
        x = np.atleast_2d(np.asarray(x, dtype=float).T).T if np.ndim(x) == 1 else np.asarray(x, dtype=float)
        per = self.per_loop
        kp = np.stack([self.sign[i] * 10.0 ** x[per * i] for i in range(2)])
        ki = np.stack([self.sign[i] * 10.0 ** x[per * i + 1] for i in range(2)])
        kd = np.stack([kp[i] * x[per * i + 2] for i in range(2)]) if self.with_d else np.zeros_like(kp)
        return kp, ki, kd

    def weights(self, x: np.ndarray):
        """(b, c) arrays (2, B) from x (d, B): the searched weights, or the running ones."""
        x = np.asarray(x, dtype=float)
        shape = (2, x.shape[1])
        if not self.with_weights:
            return (np.array([[p.b] for p in self.law]) * np.ones(shape),
                    np.array([[p.c] for p in self.law]) * np.ones(shape))
        per, first = self.per_loop, 3 if self.with_d else 2
        b = np.stack([x[per * i + first] for i in range(2)])
        c = np.stack([x[per * i + first + 1] for i in range(2)]) if self.with_d else \
            np.array([[p.c] for p in self.law]) * np.ones(shape)
        return b, c

    def pids(self, x) -> tuple:
        x = np.asarray(x, dtype=float)[:, None]
        kp, ki, kd = self.gains(x)
        b, c = self.weights(x)
        return tuple(replace(self.law[i].with_gains(kp[i, 0], ki[i, 0], kd[i, 0]), b=float(b[i, 0]),
                             c=float(c[i, 0])) for i in range(2))

    def x_of(self, pids) -> np.ndarray | None:
        """The search point of ``pids`` (None when the signs differ or a gain is zero)."""
        x = []
        for i, p in enumerate(pids):
            if p.kp * self.sign[i] <= 0 or p.ki * self.sign[i] <= 0:
                return None
            x += [math.log10(abs(p.kp)), math.log10(abs(p.ki))]
            if self.with_d:
                x.append(p.kd / p.kp)
            if self.with_weights:
                x += [p.b, p.c] if self.with_d else [p.b]
        lo = np.array([b[0] for b in self.bounds])
        hi = np.array([b[1] for b in self.bounds])
        return np.clip(np.array(x), lo, hi)

    def arrays(self, kp, ki, kd, b=None, c=None) -> dict:
        b = np.array([[p.b] for p in self.law]) * np.ones_like(kp) if b is None else b
        c = np.array([[p.c] for p in self.law]) * np.ones_like(kp) if c is None else c
        n = np.array([[p.n] for p in self.law])
        tf = np.where(kd != 0, np.abs(kd / (kp * n)), 0.0)
        tt_fixed = np.array([[np.nan if p.tt is None else p.tt] for p in self.law]) * np.ones_like(kp)
        with np.errstate(divide='ignore', invalid='ignore'):
            ti = np.abs(kp / ki)
            rule = np.where(kd != 0, np.sqrt(ti * np.abs(kd / kp)), ti)
        tt = np.where(np.isfinite(tt_fixed), tt_fixed, rule)
        return {'kp': kp, 'ki': ki, 'kd': kd, 'b': b, 'c': c, 'tf': tf, 'tt': tt}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return self(x[:, None])[0]
        kp, ki, kd = self.gains(x)
        batch = x.shape[1]
        self.evaluations += batch
        g = self.arrays(kp, ki, kd, *self.weights(x))
        c1 = _pid_batch_response(kp[0], ki[0], kd[0], g['tf'][0], self.data.w, self.h)
        c2 = _pid_batch_response(kp[1], ki[1], kd[1], g['tf'][1], self.data.w, self.h)
        s1, s2, det = _sensitivities(self.data.g, c1, c2)
        ms = np.stack([np.nanmax(s1, axis=-1), np.nanmax(s2, axis=-1)], axis=-1)
        z = _encirclements(det, self.integrators)
        stable = (np.abs(z) < 0.25) & np.all(np.isfinite(ms), axis=-1)
        f = np.full(batch, 1e3)
        v_ms = np.sum(np.maximum(ms - self.ms_limit, 0.0) / (self.ms_limit - 1.0), axis=-1)
        # far beyond the limit: the penalty alone decides, no simulation
        run = stable & (v_ms < 1.0)
        f[stable & ~run] = 100.0 + v_ms[stable & ~run]
        if np.any(run):
            gs = {k: v[:, run] for k, v in g.items()}
            u, y, _ = self.solver.solve(gs)
            resp = ClosedLoopResponse(np.arange(self.r.shape[1]) * self.h, self.r, y, u, None)
            a = performance_arrays(resp, self.steps, self.loops)
            amps = np.abs(np.array(self.steps.amplitudes))
            j = np.sum(a['iae'] / amps, axis=-1) / self.scale
            v = v_ms[run] + np.sum(np.maximum(a['overshoot'] - self.options.overshoot_max, 0.0), axis=-1) \
                / max(self.options.overshoot_max, 5.0) \
                + np.sum(np.maximum(a['saturation_run'] - self.sat_limit, 0.0), axis=-1) / self.steps.segment
            val = j + np.where(v > 0, 1.0 + 10.0 * v, 0.0)
            f[run] = np.where(a['finite'] & np.isfinite(val), val, 1e3)
        return f


def design(models, loops: LoopSettings, options: DesignOptions | None = None,
           reference: BltResult | None = None, plant: SampledPlant | None = None,
           data: FrequencyData | None = None) -> TuningResult:
    """
    Design both loops' PIDs jointly on the identified model (module docstring, *The design*).

    Parameters
    ----------
    models : dict
        ``g11`` ... ``g22`` (FractionalModel), deviation model around the operating point.
    loops : LoopSettings
        The loops as they run now (their PIDs are the "old" gains; their law, N, b, c are kept).
    options : DesignOptions, optional
    reference : BltResult, optional
        The BLT settings to compare with (e.g. from the relay record); default: :func:`blt` on the
        model (``options.reference == 'model'``).
    plant, data : SampledPlant, FrequencyData, optional
        The sampled plant and its frequency grid (built from ``models`` when not given): another
        description of the same plant, e.g. an exact linearisation, whose ``models`` then only
        need ``frequency_response``, ``static_gain`` and ``delay`` (and ``options.steps`` and a
        ``reference`` are needed, which are otherwise derived from the fractional elements).

    Returns
    -------
    TuningResult
    """
    started = time.perf_counter()
    options = options or DesignOptions()
    models = _check_models(models)
    steps = options.step_sequence(models, loops.pairing)
    h = loops.sample_time
    n = steps.indices(h)[2]
    if plant is None:
        plant = SampledPlant.from_models(models, h, n)
    elif plant.samples < n or plant.h != h:
        raise ValueError(f'the given plant holds {plant.samples} pulse samples at h = {plant.h:g} s; the step '
                         f'sequence needs {n} at the loops\' h = {h:g} s')
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    notes = []
    if reference is None and options.reference == 'model':
        try:
            reference = blt(models, loops, kind='pi', data=data)
        except ValueError as exc:
            notes.append(f'no BLT reference: {exc}')
    ref_eval = evaluate(models, loops, reference.pids, options, plant, data) if reference is not None else None
    old_eval = evaluate(models, loops, None, options, plant, data)
    if not old_eval.robustness.stable:
        notes.append('the running gains are unstable on the model: the model does not describe the loops as '
                     'they run, or they are unstable')
    # The seed: the BLT PI (or the given reference), Td = 0; else SIMC rules on each paired element.
    seed_pids = reference.pids if reference is not None else _simc_seed(models, loops)
    problem = _Problem(models, loops, options, steps, plant, data, seed_pids)
    x_seed = problem.x_of(seed_pids)
    problem.scale = 1.0
    f_seed = float(problem(x_seed))
    problem.scale = f_seed if math.isfinite(f_seed) and f_seed < 100 else 1.0
    dim = problem.dim
    pop = int(options.popsize) * dim
    sampler = __import__('scipy.stats', fromlist=['qmc']).qmc.LatinHypercube(d=dim, seed=options.seed)
    lo = np.array([b[0] for b in problem.bounds])
    hi = np.array([b[1] for b in problem.bounds])
    init = lo + sampler.random(pop) * (hi - lo)
    init[0] = x_seed
    x_old = problem.x_of(loops.pids)
    if x_old is not None:
        init[1] = x_old
    with np.errstate(all='ignore'):
        res = optimize.differential_evolution(
            problem, problem.bounds, init=init, seed=options.seed, maxiter=int(options.maxiter), tol=1e-4,
            atol=0.0, mutation=(0.5, 1.0), recombination=0.7, polish=False, vectorized=True, updating='deferred')
        x_best, f_best = res.x, float(res.fun)
        if f_seed < f_best:
            x_best, f_best = x_seed, f_seed
        if options.polish:
            x_best, f_best = _compass(problem, x_best, f_best, lo, hi)
    pids = problem.pids(x_best)
    new_eval = evaluate(models, loops, pids, options, plant, data)
    # The refined peaks may sit a little above the grid's: back off the gains until they hold.
    for _ in range(60):
        if all(m <= lim for m, lim in zip(new_eval.robustness.ms, options.ms_limits)) \
                or not new_eval.robustness.stable:
            break
        pids = tuple(p.with_gains(0.995 * p.kp, 0.995 * p.ki, 0.995 * p.kd) for p in pids)
        new_eval = evaluate(models, loops, pids, options, plant, data)
    return TuningResult(new_eval, old_eval, ref_eval, reference, steps, options, new_eval.feasible,
                        new_eval.reasons, problem.evaluations, time.perf_counter() - started, tuple(notes))


def _compass(problem, x: np.ndarray, fx: float, lo: np.ndarray, hi: np.ndarray, iterations: int = 60):
    """
    Batched compass search: all 2d neighbours :math:`x \\pm \\delta_i e_i` in one call; move to the best
    improvement, halve :math:`\\delta` when there is none, stop below 1e-3 of the box.
    """
    delta = 0.05 * (hi - lo)
    dim = x.size
    for _ in range(iterations):
        if np.all(delta < 1e-3 * (hi - lo)):
            break
        cand = np.repeat(x[:, None], 2 * dim, axis=1)
        cand[np.arange(dim), np.arange(dim)] += delta
        cand[np.arange(dim), dim + np.arange(dim)] -= delta
        cand = np.clip(cand, lo[:, None], hi[:, None])
        f = problem(cand)
        k = int(np.argmin(f))
        if f[k] < fx - 1e-12 * abs(fx):
            x, fx = cand[:, k].copy(), float(f[k])
        else:
            delta = 0.5 * delta
    return x, fx


def _simc_seed(models, loops: LoopSettings) -> tuple:
    """
    SIMC PI settings (Skogestad 2003) of each paired element seen as first order plus delay.

    :math:`K` the static gain, :math:`\\theta` the delay, :math:`T` the 63 % rise time after it,
    :math:`\\tau_c = \\max(\\theta, T/4, 2h)`: :math:`k_p = T / (|K| (\\tau_c + \\theta))`,
    :math:`T_i = \\min(T, 4(\\tau_c + \\theta))`; the sign is the running controller's.
    """
    out = []
    for (m, a), pid in zip(loops.pairing, loops.pids):
        g = models[f'g{m + 1}{a + 1}']
        k = abs(g.static_gain())
        if not (math.isfinite(k) and k > 0):
            k = 1.0
        theta = g.delay
        lag = max(_characteristic_time(g) - theta, loops.sample_time)
        tc = max(theta, 0.25 * lag, 2.0 * loops.sample_time)
        sign = math.copysign(1.0, pid.kp if pid.kp else g.static_gain())
        kp = sign * lag / (k * (tc + theta))
        out.append(pid.with_gains(kp, kp / min(lag, 4.0 * (tc + theta)), 0.0))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# The graph's names (pure: the node converts messages to and from these dicts)


def models_from_parameters(values: dict) -> dict:
    """The four elements from the ``model`` message's values (:func:`fracid_ros.core.messages.models_from_values`)."""
    from fracid_ros.core.messages import models_from_values
    return models_from_values(values)


def relay_pid_parameters(pids) -> dict:
    """relay_pid's gain parameters of the PIDs (:func:`fracid_ros.core.messages.relay_pid_values`)."""
    from fracid_ros.core.messages import relay_pid_values
    return relay_pid_values(pids)


def performance_from_record(t: ArrayLike, y: ArrayLike, u: ArrayLike, loops: LoopSettings, steps: StepSequence,
                            t_first_step: float, y_operating=None) -> Performance:
    """
    The :class:`Performance` of a measured verification run, with the definitions of the prediction.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times of the run, at the loops' sample time.
    y, u : array_like, shape (2, N)
        Measured outputs and applied inputs, by output and input index (as the ``state`` and
        ``command`` topics carry them).
    loops : LoopSettings
        Pairing and limits (``u_operating``: the inputs before the first step, by loop).
    steps : StepSequence
        The steps that were applied: loop 1's at ``t_first_step``, loop 2's one segment later.
    t_first_step : float
        Time of loop 1's step (the first sample with the new setpoint).
    y_operating : (float, float), optional
        The loops' setpoints before the step, by loop; default: the measured outputs at the
        sample before the step.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    h = loops.sample_time
    k1, _, n = steps.indices(h)
    start = int(np.searchsorted(t, t_first_step - (k1 + 0.5) * h))     # k1 samples before the step
    if start + n > t.size:
        raise ValueError(f'the run holds {t.size - start} samples from the start of the sequence; the steps need {n}')
    sel = slice(start, start + n)
    yl = np.array([y[m, sel] for m, _ in loops.pairing])
    ul = np.array([u[a, sel] for _, a in loops.pairing])
    y0 = yl[:, k1 - 1] if y_operating is None else np.asarray(y_operating, dtype=float)
    u0 = np.asarray(loops.u_operating, dtype=float)
    resp = ClosedLoopResponse(t[sel] - t[start], steps.setpoints(h), yl - y0[:, None], ul - u0[:, None],
                              np.array([True]))
    return performance(resp, steps, loops)
