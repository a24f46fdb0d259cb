r"""
Frequency responses of the sampled loops, and their robustness: Ms per loop and closed-loop stability.

Loop :math:`i` measures :math:`y_{m_i}` and drives :math:`u_{a_i}`; :math:`\tilde G_{ij} =
G_{m_i a_j}` is the plant in loop order.  The sampled plant seen by the digital controller
(zero-order hold, output sampled at :math:`t_k`, input applied at :math:`t_k`) is

.. math::

    G_d(e^{j\omega h}) = \sum_{k=-K}^{K} G(j\omega_k)\,
        \frac{1 - e^{-j\omega h}}{j\omega_k h},\qquad \omega_k = \omega + k\,\frac{2\pi}{h},

exact as :math:`K \to \infty` (Richardson-extrapolated from :math:`K` = 32 and 64); the :math:`k = 0`
term alone is the usual hold approximation
:math:`G(j\omega)\,\mathrm{sinc}(\omega h / 2)\,e^{-j\omega h/2}` and the alias terms correct it
near the Nyquist frequency.  With :math:`C = \mathrm{diag}(c_1, \dots, c_n)` each loop's
sensitivity with the others closed is the diagonal element

.. math::

    S_i = \bigl[(I + \tilde G C)^{-1}\bigr]_{ii}
        = \frac{\det\bigl(I + \tilde G C\bigr)_{\hat\imath\hat\imath}}{\det(I + \tilde G C)},

:math:`(\cdot)_{\hat\imath\hat\imath}` the matrix without row and column :math:`i` (the
cofactor; 1 for :math:`n = 1`).  For two loops this is the effective open loop of loop :math:`i`
with the other loop closed,

.. math::

    L_i^{\mathrm{eff}} = c_i\Bigl(\tilde g_{ii} - \frac{\tilde g_{ij}\tilde g_{ji} c_j}
        {1 + c_j \tilde g_{jj}}\Bigr),\qquad
    S_i = \frac{1}{1 + L_i^{\mathrm{eff}}} = \frac{1 + c_j \tilde g_{jj}}{\det(I + \tilde G C)},

computed in this closed form for :math:`n = 2`; the robustness measure of each loop is
:math:`M_{s,i} = \max_\omega |S_i(j\omega)|`
(Astrom and Hagglund, *Advanced PID Control*, 2006, ch. 4: :math:`1/M_s` is the shortest distance
from the Nyquist curve to -1) on a dense logarithmic grid up to the Nyquist frequency, refined
around the peak.  Closed-loop stability is the generalised Nyquist criterion on the return
difference :math:`F = \det(I + \tilde G C)`: with stable elements and :math:`n_I` integrating
loops, the number of closed-loop poles outside the unit circle is
:math:`Z = n_I/2 - \Delta/\pi`, :math:`\Delta` the change of :math:`\arg F` from
:math:`\omega \to 0^+` to the Nyquist frequency (the indentation around :math:`z = 1` contributes
:math:`-n_I\pi`), for any number of loops.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import math
import re

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from fracid_ros.core.models import model_kernel
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import PidSettings

__all__ = ['ALIAS_TERMS', 'ELEMENTS', 'FrequencyData', 'Robustness', 'UncertaintyBands', 'WorstCase',
           'element_names', 'frequency_grid', 'lcm_max', 'loop_sensitivities', 'model_size', 'pid_frequency_response',
           'return_difference', 'robustness', 'sampled_frequency_response', 'sensitivity_curves', 'small_solve',
           'worst_case', 'worst_case_sensitivities']

#: The elements of a TITO plant.
ELEMENTS = ('g11', 'g12', 'g21', 'g22')
_ELEMENT_NAME = re.compile(r'g([1-9])([1-9])')
#: Alias terms K of the sampled frequency response on each side of the base band (Richardson with 2K).
ALIAS_TERMS = 32


def element_names(n: int) -> tuple:
    """``('g11', 'g12', ..., 'gnn')``: the elements of an n x n plant, row by row (g_ij: input j to output i)."""
    return tuple(f'g{i + 1}{j + 1}' for i in range(n) for j in range(n))


def model_size(models) -> int:
    """
    n of the n x n plant ``models`` describes: the largest index among its keys ``gij``.

    2 when no key names an element (so that the error then names the TITO elements).
    """
    try:
        keys = list(models)
    except TypeError:
        return 2
    found = [m for m in (_ELEMENT_NAME.fullmatch(str(k)) for k in keys) if m]
    if not found:
        return 2
    return max(max(int(m.group(1)), int(m.group(2))) for m in found)


def _element(models, name: str, n: int):
    try:
        return models[name]
    except (KeyError, TypeError):
        if n == 2:
            raise ValueError(f'models must hold the four elements {ELEMENTS}; {name!r} is missing') from None
        raise ValueError(f'models of a {n} x {n} plant must hold the {n * n} elements g11 .. g{n}{n}; '
                         f'{name!r} is missing') from None


def _check_models(models, n: int | None = None) -> dict:
    """
    The n^2 elements of ``models`` (n inferred from its keys, :func:`model_size`), checked.

    ``n``: the number of loops they are for; models of another size are refused.
    """
    size = model_size(models)
    if n is not None and size != n:
        raise ValueError(f'the models describe a {size} x {size} plant, the loops are {n}: a decentralised '
                         f'design needs one loop per output')
    out = {}
    for name in element_names(size):
        m = _element(models, name, size)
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
    size = model_size(models)
    times = [_characteristic_time(models[f'g{i + 1}{i + 1}']) for i in range(size)]
    lo = 1e-3 / max(times)
    hi = math.pi / h if h > 0 else 1e3 / max(min(times), 1e-9)
    return np.logspace(math.log10(lo), math.log10(hi), points)


def _loop_order(models, pairing) -> list:
    """Elements in loop order: ``[[g~11, g~12, ...], [g~21, ...], ...]`` with g~ij = G[m_i][a_j]."""
    n = len(pairing)
    return [[models[f'g{pairing[i][0] + 1}{pairing[j][1] + 1}'] for j in range(n)] for i in range(n)]


@dataclass(frozen=True, eq=False)
class FrequencyData:
    """Sampled plant in loop order on a frequency grid (computed once per model)."""

    w: np.ndarray
    g: np.ndarray            # (n, n, nw), loop order
    h: float

    @classmethod
    def build(cls, models, pairing, h: float, w: ArrayLike | None = None, aliases: int = ALIAS_TERMS):
        n = len(pairing)
        models = _check_models(models, n)
        w = frequency_grid(models, h) if w is None else np.asarray(w, dtype=float)
        elements = _loop_order(models, pairing)
        g = np.array([[sampled_frequency_response(elements[i][j], w, h, aliases) for j in range(n)]
                      for i in range(n)])
        return cls(w, g, h)

    @property
    def n(self) -> int:
        """The number of loops."""
        return int(self.g.shape[0])


def _sensitivities(g: np.ndarray, c1: np.ndarray, c2: np.ndarray):
    """|S_1|, |S_2| and det(I + G C) of two loops for controller responses c1, c2 of shape (B, nw)."""
    m11 = 1.0 + g[0, 0] * c1
    m22 = 1.0 + g[1, 1] * c2
    det = m11 * m22 - g[0, 1] * g[1, 0] * c1 * c2
    with np.errstate(divide='ignore', invalid='ignore'):
        s1 = np.abs(m22 / det)
        s2 = np.abs(m11 / det)
    return s1, s2, det


def loop_sensitivities(g: np.ndarray, c: np.ndarray):
    """
    ``(|S|, det)``: each loop's :math:`|S_i|` with the others closed and :math:`\\det(I + \\tilde G C)`, any n.

    ``g`` (n, n, nw) in loop order, ``c`` (n, B, nw) the loops' controller responses; returns
    arrays (n, B, nw) and (B, nw).  :math:`S_i` is the diagonal of the inverse (the cofactor ratio
    of the module docstring), by :func:`small_solve` (a singular matrix is no error: its
    :math:`|S_i|` is inf or NaN, as in the 2 x 2 form); for two loops :func:`robustness` uses the
    closed form, which this equals to round-off.
    """
    g = np.asarray(g)
    c = np.asarray(c)
    n = g.shape[0]
    # (I + G C)_ij = delta_ij + g~_ij c_j, matrix axes first: (n, n, B, nw)
    ret = g[:, :, None, :] * c[None, :, :, :]
    ret[np.arange(n), np.arange(n)] += 1.0
    eye = np.broadcast_to(np.eye(n)[:, :, None, None], ret.shape)
    with np.errstate(all='ignore'):
        inv, det = small_solve(ret, eye)
    return np.abs(inv[np.arange(n), np.arange(n)]), det


def small_solve(a: np.ndarray, b: np.ndarray | None = None):
    """
    ``(x, det)``: :math:`a x = b` and :math:`\\det a` for a batch of small systems, matrix axes first.

    ``a`` (n, n, ...), ``b`` (n, k, ...) or None (the determinant alone).  Gaussian elimination with
    partial pivoting, :math:`P a = L U` with the pivot of largest modulus in each column chosen per
    system, :math:`\\det a = (-1)^s \\prod_k u_{kk}` (:math:`s` the row exchanges), then back
    substitution; vectorised over the batch (:math:`O(n^3)` operations on whole arrays), which for
    the many 3 x 3 systems of a frequency grid is faster than numpy's batched LAPACK calls.  A zero
    pivot gives inf or NaN, never an error.
    """
    n = a.shape[0]
    a = np.array(a, dtype=complex)
    b = None if b is None else np.array(b, dtype=complex)
    det = np.ones(a.shape[2:], dtype=complex)
    rows = np.arange(n)
    for k in range(n):
        if k < n - 1:
            p = k + np.argmax(np.abs(a[k:, k]), axis=0)             # pivot row per system
            swap = p != k
            if np.any(swap):
                # rows k and p exchanged per system, rows above k untouched: one gather of rows k..n-1
                perm = np.broadcast_to(rows[k:].reshape((n - k,) + (1,) * p.ndim), (n - k,) + p.shape).copy()
                perm[0] = p
                np.put_along_axis(perm, (p - k)[None], k, axis=0)
                a[k:] = np.take_along_axis(a[k:], (perm - k)[:, None], axis=0)
                if b is not None:
                    b[k:] = np.take_along_axis(b[k:], (perm - k)[:, None], axis=0)
                det = np.where(swap, -det, det)
        pivot = a[k, k]
        det = det * pivot
        if k < n - 1:
            factor = a[k + 1:, k] / pivot
            a[k + 1:, k:] -= factor[:, None] * a[k, k:][None]
            if b is not None:
                b[k + 1:] -= factor[:, None] * b[k][None]
    if b is None:
        return None, det
    x = np.empty_like(b)
    for i in range(n - 1, -1, -1):
        acc = b[i] - np.sum(a[i, i + 1:, None] * x[i + 1:], axis=0) if i < n - 1 else b[i]
        x[i] = acc / a[i, i]
    return x, det


def _loop_sensitivities(data_g: np.ndarray, c: list):
    """|S_i| (n, B, nw) and det (B, nw): the 2 x 2 closed form for two loops, else the cofactors."""
    if len(c) == 2:
        s1, s2, det = _sensitivities(data_g, c[0], c[1])
        return np.stack([s1, s2]), det
    return loop_sensitivities(data_g, np.stack(c))


def _encirclements(det: np.ndarray, integrators) -> np.ndarray:
    """Closed-loop poles outside the stability region, Z = n/2 - Delta/pi (module docstring)."""
    phase = np.unwrap(np.angle(det), axis=-1)
    delta = phase[..., -1] - phase[..., 0]
    return np.asarray(integrators, dtype=float) / 2.0 - delta / math.pi


@dataclass(frozen=True)
class Robustness:
    """
    Frequency-domain robustness of the n loops.

    ``ms`` and ``w_peak`` by loop (each with the others closed); ``stable`` from the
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
    n = len(pairing)
    return np.array([[sampled_frequency_response(elements[i][j], np.atleast_1d(w), h, aliases)
                      for j in range(n)] for i in range(n)])


def robustness(models, loops: LoopSettings, data: FrequencyData | None = None, refine: bool = True,
               continuous: bool = False) -> Robustness:
    """
    Maximum sensitivity of each loop with the others closed, and closed-loop stability.

    Parameters
    ----------
    models : dict
        ``g11`` ... ``gnn`` (:class:`~fracid_ros.core.models.FractionalModel`), n = ``loops.n``.
    loops : LoopSettings
    data : FrequencyData, optional
        A precomputed grid (:meth:`FrequencyData.build`); built when None.
    refine : bool
        Refine each peak by a bounded scalar search between the grid neighbours.
    continuous : bool
        Analyse the continuous loop (no hold, continuous PID) instead of the sampled one.
    """
    models = _check_models(models, loops.n)
    h = 0.0 if continuous else loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    if loops.n == 2:
        return _robustness_two(models, loops, data, refine, h)
    return _robustness_n(models, loops, data, refine, h)


def _robustness_n(models, loops: LoopSettings, data: FrequencyData, refine: bool, h: float) -> Robustness:
    """:func:`robustness` of any number of loops, by the cofactors of :func:`loop_sensitivities`."""
    n = loops.n
    c = [pid_frequency_response(p, data.w, h)[None] for p in loops.pids]
    s, det = loop_sensitivities(data.g, np.stack(c))
    integrators = sum(int(p.ki != 0) for p in loops.pids)
    z = float(_encirclements(det, integrators)[0])
    ms, wp = [], []
    for i in range(n):
        def neg(logw, i=i):
            w = np.atleast_1d(np.exp(logw))
            g = _point_response(models, loops.pairing, h, w)
            cw = np.stack([pid_frequency_response(p, w, h)[None] for p in loops.pids])
            return -float(loop_sensitivities(g, cw)[0][i, 0, 0])
        peak, w_peak = _peak(s[i, 0], data.w, neg if refine else None)
        ms.append(peak)
        wp.append(w_peak)
    ms_mimo = _ms_mimo(data.g, [ci[0] for ci in c])
    n_unstable = int(round(z))
    return Robustness(tuple(ms), tuple(wp), bool(n_unstable == 0 and abs(z - n_unstable) < 0.25
                                                 and all(math.isfinite(v) for v in ms)), n_unstable, ms_mimo)


def _peak(curve: np.ndarray, w: np.ndarray, neg=None) -> tuple:
    """
    The peak of a sensitivity curve on the grid ``w`` and where it is; with ``neg`` (minus the
    curve at log w), refined between the grid's neighbours of the peak.
    """
    k = int(np.nanargmax(curve))
    peak, w_peak = float(curve[k]), float(w[k])
    if neg is not None and 0 < k < len(w) - 1:
        res = optimize.minimize_scalar(neg, bounds=(math.log(w[k - 1]), math.log(w[k + 1])),
                                       method='bounded', options={'xatol': 1e-7})
        if -res.fun > peak:
            peak, w_peak = float(-res.fun), float(math.exp(res.x))
    return peak, w_peak


def _ms_mimo(g: np.ndarray, c: list) -> float:
    """Peak of the largest singular value of S = (I + G C)^-1, n x n per frequency."""
    n = len(c)
    gc = g * np.stack(c)[None, :, :]
    eye = np.eye(n)[:, :, None]
    ret = np.moveaxis(eye + gc, -1, 0)
    with np.errstate(all='ignore'):
        sv = np.linalg.svd(ret, compute_uv=False)
    return float(np.max(1.0 / sv[:, -1]))


def _robustness_two(models, loops: LoopSettings, data: FrequencyData, refine: bool, h: float) -> Robustness:
    """:func:`robustness` of two loops: the 2 x 2 closed form (the same numbers as the general path to round-off)."""
    p1, p2 = loops.pids
    c1 = pid_frequency_response(p1, data.w, h)[None]
    c2 = pid_frequency_response(p2, data.w, h)[None]
    s1, s2, det = _sensitivities(data.g, c1, c2)
    integrators = int(p1.ki != 0) + int(p2.ki != 0)
    z = float(_encirclements(det, integrators)[0])
    ms, wp = [], []
    for i, s in enumerate((s1[0], s2[0])):
        def neg(logw, i=i):
            w = np.exp(logw)
            g = _point_response(models, loops.pairing, h, w)[..., 0]
            a = pid_frequency_response(p1, w, h)
            b = pid_frequency_response(p2, w, h)
            m11, m22 = 1 + g[0, 0] * a, 1 + g[1, 1] * b
            d = m11 * m22 - g[0, 1] * g[1, 0] * a * b
            return -abs((m22 if i == 0 else m11) / d)
        peak, w_peak = _peak(s, data.w, neg if refine else None)
        ms.append(peak)
        wp.append(w_peak)
    ms_mimo = _ms_mimo(data.g, [c1[0], c2[0]])
    n_unstable = int(round(z))
    return Robustness(tuple(ms), tuple(wp), bool(n_unstable == 0 and abs(z - n_unstable) < 0.25
                                                 and all(math.isfinite(v) for v in ms)), n_unstable, ms_mimo)


def sensitivity_curves(models, loops: LoopSettings, pids=None, data: FrequencyData | None = None) -> tuple:
    """
    ``(w, |S_1(jw)|, ..., |S_n(jw)|)``: each loop's sensitivity with the others closed, on the grid
    of :func:`robustness` (its peaks are ``Robustness.ms`` before their refinement); ``pids``
    replace ``loops.pids``.
    """
    models = _check_models(models, loops.n)
    h = loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    pids = loops.pids if pids is None else tuple(pids)
    s, _ = _loop_sensitivities(data.g, [pid_frequency_response(p, data.w, h)[None] for p in pids])
    return (data.w,) + tuple(si[0] for si in s)


def lcm_max(models, loops: LoopSettings, data: FrequencyData | None = None, continuous: bool = False) -> float:
    """
    Luyben's biggest log modulus :math:`\\max_\\omega 20\\log_{10}|W/(1+W)|`, :math:`W = \\det(I+GC) - 1` (dB).

    Any number of loops: :math:`\\det(I + GC)` is the 2 x 2 closed form for two loops, else by LU.
    """
    models = _check_models(models, loops.n)
    h = 0.0 if continuous else loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    c = [pid_frequency_response(p, data.w, h)[None] for p in loops.pids]
    if loops.n == 2:
        _, _, det = _sensitivities(data.g, c[0], c[1])
    else:
        det = return_difference(data.g, np.stack(c))
    wm = det - 1.0
    with np.errstate(divide='ignore', invalid='ignore'):
        lc = 20.0 * np.log10(np.abs(wm / det))
    return float(np.nanmax(lc))


def return_difference(g: np.ndarray, c: np.ndarray) -> np.ndarray:
    """:math:`\\det(I + \\tilde G C)` (B, nw) for ``g`` (n, n, nw) in loop order and ``c`` (n, B, nw)."""
    g = np.asarray(g)
    c = np.asarray(c)
    n = g.shape[0]
    ret = g[:, :, None, :] * c[None, :, :, :]
    ret[np.arange(n), np.arange(n)] += 1.0
    with np.errstate(all='ignore'):
        return small_solve(ret)[1]


# --------------------------------------------------------------------------------------------
# Robustness over the identified model's uncertainty bands

#: A band radius at or above this is unbounded (the model message's 1e300; JSON null, inf).
UNBOUNDED_RADIUS = 1e299
#: Coordinate-ascent passes over the elements per frequency (the search; the evaluation takes more).
WORST_CASE_PASSES = 1


def _radius_array(name: str, key: str, values) -> np.ndarray:
    try:
        out = np.array([math.inf if v is None else float(v) for v in values], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'the band of {name}: {key} must be a list of numbers; got {values!r}') from None
    return out


@dataclass(frozen=True, eq=False)
class UncertaintyBands:
    r"""
    Each element's 95 % band: the disc of radius :math:`r_{ij}(\omega)` about the nominal :math:`g_{ij}(j\omega)`.

    ``frequencies[name]`` (rad/s, >= 0) and ``radius[name]`` (>= 0; 1e300, inf or None: unbounded)
    by element name ``gij``, as the identifier gives them (the model JSON's ``uncertainty``, the
    model message's ``g.band_frequencies`` and ``g.band_radius``).

    On another frequency grid (:meth:`relative_radius`) the band is carried as its *relative*
    radius :math:`\rho_{ij} = r_{ij}/|g_{ij}|`, interpolated linearly in :math:`\log\omega` between
    the band's frequencies, linearly in :math:`\omega` from its value at 0 up to the lowest
    positive one, and held beyond the highest (the band ends at the element's phase crossover
    :math:`\omega_c`, at most half the Nyquist frequency: above it the relative uncertainty is
    taken to stay what it is at :math:`\omega_c`, a multiplicative band, since the absolute radius
    there says nothing about the fall of :math:`|g|`).  The relative radius is smooth where a
    resonance makes :math:`r` and :math:`|g|` peak together, which a sparse band would miss in
    absolute terms.  A stretch between two frequencies of which one is unbounded is unbounded.
    The sampled loop sees the disc of radius :math:`\rho_{ij}(\omega)\,|G_{d,ij}(e^{j\omega h})|`
    about the sampled response (:meth:`loop_radius`): exact for the base-band term of the alias
    sum, the aliases of the band itself neglected (the band lies below half the Nyquist frequency).
    """

    frequencies: dict
    radius: dict

    def __post_init__(self) -> None:
        freqs, radii = {}, {}
        for name in self.radius:
            if name not in self.frequencies:
                raise ValueError(f'the band of {name} has radii but no frequencies')
            w = _radius_array(name, 'frequencies', self.frequencies[name])
            r = _radius_array(name, 'radius', self.radius[name])
            if w.size == 0 or w.shape != r.shape:
                raise ValueError(f'the band of {name} needs as many radii as frequencies (at least one); got '
                                 f'{w.size} frequencies and {r.size} radii')
            if not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ValueError(f'the band of {name}: frequencies must be finite and >= 0 rad/s; got {w.tolist()}')
            if np.any(np.isnan(r)) or np.any(r < 0):
                raise ValueError(f'the band of {name}: radii must be >= 0 (1e300 or null: unbounded); got '
                                 f'{r.tolist()}')
            order = np.argsort(w, kind='stable')
            freqs[name] = w[order]
            radii[name] = np.where(r >= UNBOUNDED_RADIUS, math.inf, r[order])
        object.__setattr__(self, 'frequencies', freqs)
        object.__setattr__(self, 'radius', radii)

    @classmethod
    def from_uncertainty(cls, uncertainty) -> 'UncertaintyBands':
        """From the model JSON's ``uncertainty``: ``{name: {'frequencies': [...], 'radius': [...], ...}}``."""
        if not isinstance(uncertainty, dict):
            raise ValueError(f'uncertainty must be an object of element bands; got {type(uncertainty).__name__}')
        bad = [k for k, v in uncertainty.items() if not (isinstance(v, dict) and 'frequencies' in v and 'radius' in v)]
        if bad:
            raise ValueError(f'uncertainty: the band of {", ".join(map(str, bad))} has no frequencies and radius')
        return cls({k: v['frequencies'] for k, v in uncertainty.items()},
                   {k: v['radius'] for k, v in uncertainty.items()})

    @classmethod
    def from_values(cls, values: dict) -> 'UncertaintyBands':
        """From the ``model`` message's values: ``g.band_frequencies`` and ``g.band_radius`` of each element g."""
        freqs, radii = {}, {}
        for key, value in values.items():
            m = re.fullmatch(r'(g[1-9][1-9])\.band_(frequencies|radius)', str(key))
            if m:
                (freqs if m.group(2) == 'frequencies' else radii)[m.group(1)] = value
        lone = sorted(set(freqs) ^ set(radii))
        if lone:
            raise ValueError(f'the model values hold band_frequencies and band_radius of different elements: '
                             f'{", ".join(lone)} has only one of them')
        return cls(freqs, radii)

    @classmethod
    def relative(cls, models, relative, frequencies=(0.0, 1.0)) -> 'UncertaintyBands':
        """Bands of a constant relative radius (``relative``: one number, or one per element name)."""
        out_w, out_r = {}, {}
        for name, model in models.items():
            rho = relative[name] if isinstance(relative, dict) else relative
            w = np.asarray(frequencies, dtype=float)
            out_w[name] = w
            out_r[name] = float(rho) * np.abs(model.frequency_response(w))
        return cls(out_w, out_r)

    def missing(self, names) -> tuple:
        """The element names of ``names`` without a band."""
        return tuple(n for n in names if n not in self.radius)

    def relative_radius(self, name: str, model, w: ArrayLike) -> np.ndarray:
        """:math:`\\rho(\\omega) = r/|g|` of ``name`` (nominal ``model``) at ``w`` (class docstring); inf: none."""
        w = np.asarray(w, dtype=float)
        f, r = self.frequencies[name], self.radius[name]
        with np.errstate(divide='ignore', invalid='ignore'):
            rel = np.where(np.isinf(r), math.inf, r / np.maximum(np.abs(model.frequency_response(f)), 1e-300))
        unbounded = np.isinf(rel).astype(float)
        rel = np.where(np.isinf(rel), 0.0, rel)
        pos = f > 0
        if not np.any(pos):
            value = np.full(w.shape, rel[-1])
            return np.where(unbounded[-1] > 0, math.inf, value)
        lf = np.log(f[pos])
        with np.errstate(divide='ignore'):
            lw = np.log(np.maximum(w, 1e-300))
        value = np.interp(lw, lf, rel[pos])
        flag = np.interp(lw, lf, unbounded[pos])
        if f[0] == 0 and f[pos][0] > 0:
            below = w < f[pos][0]
            t = np.clip(w / f[pos][0], 0.0, 1.0)
            value = np.where(below, rel[0] + (rel[pos][0] - rel[0]) * t, value)
            flag = np.where(below, unbounded[0] + (unbounded[pos][0] - unbounded[0]) * t, flag)
        return np.where(flag > 0, math.inf, value)

    def loop_radius(self, models, pairing, data: 'FrequencyData') -> np.ndarray:
        """
        (n, n, nw) radii about the sampled responses ``data.g``, loop order: :math:`\\rho_{m_i a_j}|\\tilde G_{d,ij}|`.

        :raises ValueError: an element without a band (named).
        """
        n = len(pairing)
        names = element_names(n)
        missing = self.missing(names)
        if missing:
            raise ValueError(f'the model has no uncertainty band for {", ".join(missing)} (each element needs '
                             f'its band_frequencies and band_radius, the model JSON\'s "uncertainty")')
        out = np.empty(data.g.shape)
        for i in range(n):
            for j in range(n):
                name = f'g{pairing[i][0] + 1}{pairing[j][1] + 1}'
                rho = self.relative_radius(name, models[name], data.w)
                with np.errstate(invalid='ignore'):
                    out[i, j] = np.where(np.isinf(rho), math.inf, rho * np.abs(data.g[i, j]))
        return out


def unbounded_band(radius: np.ndarray, w: np.ndarray, pairing) -> str | None:
    """
    Why the worst case over ``radius`` (loop order, :meth:`UncertaintyBands.loop_radius`) is unbounded, or None.

    Names each element whose band is unbounded on the grid and the frequency span.
    """
    bad = ~np.isfinite(radius)
    if not np.any(bad):
        return None
    parts = []
    n = len(pairing)
    for i in range(n):
        for j in range(n):
            if np.any(bad[i, j]):
                k = np.flatnonzero(bad[i, j])
                parts.append(f'g{pairing[i][0] + 1}{pairing[j][1] + 1} at {w[k[0]]:.4g} .. {w[k[-1]]:.4g} rad/s')
    return ('the uncertainty band is unbounded (radius 1e300: the fit\'s covariance says nothing there) for '
            + ', '.join(parts) + ': the worst-case Ms over the band is infinite there')


def _disc_maximum(a, b, c, d, r):
    r"""
    The maximum of :math:`|T(\delta)|`, :math:`T = (a\delta + b)/(c\delta + d)`, on :math:`|\delta| \le r`, and where.

    With :math:`D = |d|^2 - r^2|c|^2 > 0` (the pole :math:`-d/c` outside the disc) the image of
    the disc is the disc of centre :math:`(b\bar d - a\bar c r^2)/D` and radius
    :math:`r|ad - bc|/D`, so the maximum is :math:`|\mathrm{centre}| + \mathrm{radius}` at
    :math:`w^* = \mathrm{centre}\,(1 + \mathrm{radius}/|\mathrm{centre}|)`, reached at
    :math:`\delta^* = (d w^* - b)/(a - c w^*)`; :math:`D \le 0`: unbounded (inf, and
    :math:`\delta^*` = NaN).  Elementwise on arrays.
    """
    with np.errstate(all='ignore'):
        r2 = r * r
        big_d = d.real ** 2 + d.imag ** 2 - r2 * (c.real ** 2 + c.imag ** 2)
        centre = (b * np.conj(d) - a * np.conj(c) * r2) / big_d
        rad = r * np.abs(a * d - b * c) / big_d
        size = np.abs(centre)
        peak = size + rad
        # the farthest point of the image disc, centre (1 + rad/|centre|), and its preimage
        target = centre * (1.0 + rad / size)
        delta = (d * target - b) / (a - c * target)
        fine = (big_d > 0) & np.isfinite(peak)
        peak = np.where(fine, peak, math.inf)
        delta = np.where(fine & np.isfinite(delta), delta, np.nan)
    return peak, delta


def worst_case_sensitivities(g: np.ndarray, c: np.ndarray, radius: np.ndarray,
                             passes: int = WORST_CASE_PASSES, perturbations: bool = False):
    r"""
    Each loop's worst-case :math:`|S_i|` over the elements' discs, every element independently.

    Parameters
    ----------
    g : ndarray (n, n, nw)
        The sampled plant in loop order (nominal).
    c : ndarray (n, B, nw)
        The loops' controller responses.
    radius : ndarray (n, n, nw)
        Each element's disc radius about ``g`` (:meth:`UncertaintyBands.loop_radius`); inf: unbounded.
    passes : int
        Coordinate-ascent passes over the elements.
    perturbations : bool
        Also return the maximisers: :math:`\delta` (n, n, n, B, nw), loop first, then the element.

    Returns
    -------
    ndarray (n, B, nw)
        :math:`\max |S_i(j\omega)|` over :math:`\tilde g_{kl} + \delta_{kl}`, :math:`|\delta_{kl}| \le r_{kl}(\omega)`;
        inf where it is unbounded (a plant in the band puts :math:`\det(I + \tilde G C)` through 0).

    Notes
    -----
    One element at a time.  Perturbing :math:`\tilde g_{kl}` by :math:`\delta` adds the rank-one
    term :math:`\delta c_l e_k e_l^T` to the return difference :math:`M = I + \tilde G C`, and with
    :math:`X = M^{-1}` (Sherman-Morrison)

    .. math::

        S_i(\delta) = [(M + \delta c_l e_k e_l^T)^{-1}]_{ii}
            = \frac{X_{ii} + \delta c_l (X_{ii} X_{lk} - X_{ik} X_{li})}{1 + \delta c_l X_{lk}},

    a linear-fractional (Möbius) function of :math:`\delta`: the disc :math:`|\delta| \le r` maps
    to a disc, and the maximum of :math:`|S_i|` over it is in closed form (:func:`_disc_maximum`).
    For two loops this is the familiar :math:`1/S_1 = 1 + c_1 g_{11} - c_1 c_2 g_{12} g_{21}/(1 +
    c_2 g_{22})`: linear in :math:`g_{11}`, :math:`g_{12}`, :math:`g_{21}` and bilinear in
    :math:`g_{22}`; for :math:`g_{11}` alone the worst case is
    :math:`1/(|1/S_1| - r_{11}|c_1|)` (SISO: :math:`1/(|1 + L| - r|C|)`).  With all elements free,
    :math:`S_i` is multilinear-fractional in them and the joint maximum over the polydisc is
    sought by coordinate ascent: each step moves one element to its exact maximiser on its disc
    (about the nominal), given the others, and updates :math:`X` by the rank-one formula; the
    value never decreases.  The first pass from the nominal aligns each element's first-order
    effect (the linearised worst case :math:`|S_i| + \sum |\partial S_i/\partial g_{kl}| r_{kl}`
    to first order); the further passes correct for the curvature.  The value is reached by a
    plant in the discs (``perturbations`` returns it), so it is a lower bound of the true
    maximum; the tests hold it within 1e-3 of a dense sampling of the four discs' boundaries,
    refined by a local search, for two loops, and within 1e-4 of a local search from the best of
    200 random plants for three loops where :math:`|S_i| < 3`.  Near the stability boundary the
    ascent converges more slowly (at :math:`|S_i| \approx 10`, 1.4 % low after four passes,
    within 1e-5 after 32): the design's search takes one pass (:data:`WORST_CASE_PASSES`), its
    evaluation four (:data:`EVALUATION_PASSES`), and the gains are backed off until the
    evaluation's value holds.  The last value is recomputed from the perturbed plant (for two
    loops by the same closed form as the nominal), so a zero radius gives the nominal
    :math:`|S_i|` bit for bit.

    What it assumes: the band is a frequency-by-frequency set (every element anywhere in its
    disc at each frequency, independently of the other frequencies and elements), which is more
    than any one plant of the identified family can do, so the worst case is conservative; a
    band that is a 95 % region per element and frequency makes no joint probability statement.
    If every loop's worst case is finite at every frequency, no plant in the band has
    :math:`\det(I + \tilde G C) = 0` on the unit circle at those frequencies, so by zero
    exclusion none that is continuous in :math:`\omega` from the nominal crosses into
    instability (robust stability on the grid).
    """
    g = np.asarray(g)
    c = np.asarray(c)
    n = g.shape[0]
    batch = c.shape[1]
    radius = np.asarray(radius, dtype=float)
    unbounded = np.any(~np.isfinite(radius), axis=(0, 1))
    r = np.where(np.isfinite(radius), radius, 0.0)
    active = [(k, l) for k in range(n) for l in range(n) if np.any(r[k, l] > 0)]
    out = np.empty((n, batch, g.shape[-1]))
    found = np.zeros((n, n, n, batch, g.shape[-1]), dtype=complex) if perturbations else None
    ret0 = g[:, :, None, :] * c[None, :, :, :]
    ret0[np.arange(n), np.arange(n)] += 1.0
    eye = np.broadcast_to(np.eye(n)[:, :, None, None], ret0.shape)
    with np.errstate(all='ignore'):
        x0, _ = small_solve(ret0, eye)
    for i in range(n):
        x = x0.copy()
        delta = np.zeros((n, n, batch, g.shape[-1]), dtype=complex)
        infinite = np.zeros((batch, g.shape[-1]), dtype=bool)
        with np.errstate(all='ignore'):
            for _ in range(max(1, int(passes)) if active else 0):
                for k, l in active:
                    cl = c[l]
                    current = delta[k, l]
                    a = cl * (x[i, i] * x[l, k] - x[i, k] * x[l, i])
                    cc = cl * x[l, k]
                    b = x[i, i] - a * current
                    d = 1.0 - cc * current
                    peak, best = _disc_maximum(a, b, cc, d, r[k, l][None, :])
                    infinite |= np.isinf(peak)
                    best = np.where(np.isfinite(best) & (r[k, l][None, :] > 0), best, current)
                    step = best - current
                    scale = step * cl / (1.0 + step * cl * x[l, k])
                    x = x - scale * x[:, k][:, None] * x[l, :][None, :]
                    delta[k, l] = best
        perturbed = g[:, :, None, :] + delta
        if n == 2:
            s1, s2, _ = _sensitivities(perturbed, c[0], c[1])
            s_i = (s1, s2)[i]
        else:
            ret = perturbed * c[None, :, :, :]
            ret[np.arange(n), np.arange(n)] += 1.0
            with np.errstate(all='ignore'):
                inv, _ = small_solve(ret, eye)
            s_i = np.abs(inv[i, i])
        out[i] = np.where(infinite | unbounded[None, :], math.inf, s_i)
        if perturbations:
            found[i] = delta
    return (out, found) if perturbations else out


@dataclass(frozen=True)
class WorstCase:
    """
    Each loop's worst-case Ms over the model's uncertainty bands (:func:`worst_case_sensitivities`).

    ``ms`` and ``w_peak`` by loop (inf: unbounded at some frequency, ``reason`` says where);
    ``robustly_stable``: the nominal loop stable and every worst case finite on the grid (zero
    exclusion, see :func:`worst_case_sensitivities`).
    """

    ms: tuple
    w_peak: tuple
    robustly_stable: bool
    reason: str = ''

    def to_dict(self) -> dict:
        return {'ms': [v if math.isfinite(v) else None for v in self.ms], 'w_peak': list(self.w_peak),
                'robustly_stable': self.robustly_stable, 'reason': self.reason}


#: Coordinate-ascent passes of :func:`worst_case` (an evaluation, not the search).
EVALUATION_PASSES = 4


def worst_case(models, loops: LoopSettings, bands: UncertaintyBands, data: FrequencyData | None = None,
               nominal: Robustness | None = None, refine: bool = True,
               passes: int = EVALUATION_PASSES) -> WorstCase:
    """
    The worst-case Ms of each loop (the others closed) over ``bands``, on the grid of :func:`robustness`.

    ``nominal``: the nominal :class:`Robustness` (for its stability; computed when None); each
    peak is refined between its grid neighbours as the nominal one is.
    """
    models = _check_models(models, loops.n)
    h = loops.sample_time
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    if nominal is None:
        nominal = robustness(models, loops, data)
    radius = bands.loop_radius(models, loops.pairing, data)
    reason = unbounded_band(radius, data.w, loops.pairing) or ''
    unbounded = bool(reason)
    c = np.stack([pid_frequency_response(p, data.w, h)[None] for p in loops.pids])
    s = worst_case_sensitivities(data.g, c, radius, passes)
    ms, wp = [], []
    for i in range(loops.n):
        curve = s[i, 0]
        if not np.all(np.isfinite(curve)):
            k = np.flatnonzero(~np.isfinite(curve))
            ms.append(math.inf)
            wp.append(float(data.w[k[0]]))
            if not unbounded:
                reason += ('; ' if reason else '') + (
                    f'loop {i + 1}: a plant in the band puts the loop on the stability boundary at '
                    f'{data.w[k[0]]:.4g} .. {data.w[k[-1]]:.4g} rad/s (the worst-case |S| is unbounded)')
            continue

        def neg(logw, i=i):
            w = np.atleast_1d(np.exp(logw))
            point = FrequencyData(w, _point_response(models, loops.pairing, h, w), h)
            rad = bands.loop_radius(models, loops.pairing, point)
            cw = np.stack([pid_frequency_response(p, w, h)[None] for p in loops.pids])
            value = worst_case_sensitivities(point.g, cw, rad, passes)[i, 0, 0]
            return -float(value) if math.isfinite(value) else -1e300
        peak, w_peak = _peak(curve, data.w, neg if refine else None)
        ms.append(peak)
        wp.append(w_peak)
    stable = bool(nominal.stable and all(math.isfinite(v) for v in ms))
    return WorstCase(tuple(ms), tuple(wp), stable, reason)
