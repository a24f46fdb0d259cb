r"""
The closed loops simulated at the sample instants: stepwise with limits, or in closed form.

With the pulse responses of :mod:`fracid_ros.core.sampled_plant`, the closed loop is solved
either

* stepwise, one sample at a time, with the exact law above (limits and anti-windup included),
  each input's future contribution added as one vector operation, :math:`O(N^2)`; or
* when no limit is reached, in closed form in the algebra of causal power series (lower
  triangular Toeplitz matrices): :math:`\tilde u = (I + C_y \tilde P)^{-1} C_r \tilde r`,
  :math:`\tilde y = \tilde P \tilde u`, with :math:`C_y` and :math:`C_r` the feedback and
  setpoint series of the PID and the 2 x 2 inverse through the series inverse of its determinant
  (FFT products and Newton's iteration, :math:`O(N \log N)`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.haar import series_inverse
from fracid_ros.core.pid import DiscretePid
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.sampled_plant import SampledPlant
from fracid_ros.core.sampled_plant import _next_pow2

__all__ = ['ClosedLoopResponse', 'simulate_loops']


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
