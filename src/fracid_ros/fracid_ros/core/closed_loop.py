r"""
The closed loops simulated at the sample instants: stepwise with limits, or in closed form.

With the pulse responses of :mod:`fracid_ros.core.sampled_plant`, the closed loop is solved
either

* stepwise, one sample at a time, with the exact law above (limits and anti-windup included),
  each input's future contribution added as one vector operation, :math:`O(N^2)`; or
* when no limit is reached, in closed form in the algebra of causal power series (lower
  triangular Toeplitz matrices): :math:`\tilde u = (I + C_y \tilde P)^{-1} C_r \tilde r`,
  :math:`\tilde y = \tilde P \tilde u`, with :math:`C_y` and :math:`C_r` the (diagonal) feedback
  and setpoint series of the PIDs.  For two loops the 2 x 2 inverse is the adjugate over the
  series inverse of the determinant (FFT products and Newton's iteration, :math:`O(N \log N)`);
  for n loops the inverse :math:`X` of the matrix series :math:`M = I + C_y \tilde P` comes from
  the matrix Newton iteration

  .. math::

      X \leftarrow X + X (I - M X) \bmod x^{2k},\qquad X_0 = M_0^{-1},

  which, with :math:`X` right to :math:`k` terms, is right to :math:`2k` (:math:`I - MX` starts
  at :math:`x^k`): :math:`O(n^3 N \log N)`.  The default linear solve evaluates the same series
  on a circle of the z-plane instead and solves the n x n system at each FFT frequency
  (:class:`_LoopSolver`).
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
from fracid_ros.core.robustness import small_solve
from fracid_ros.core.sampled_plant import SampledPlant
from fracid_ros.core.sampled_plant import _next_pow2

__all__ = ['ClosedLoopResponse', 'simulate_loops']


@dataclass(frozen=True, eq=False)
class ClosedLoopResponse:
    """
    Closed-loop signals in loop order, deviations from the operating point.

    ``r``, ``y``, ``u`` have shape (n, N) (or (B, n, N) for a batch): loop i's setpoint, its
    measured output and the input it drives; ``method`` is 'linear' or 'stepwise' (per candidate
    for a batch: ``stepwise`` marks those solved sample by sample).
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    stepwise: np.ndarray


def _gain_arrays(pids, h):
    """Per-loop arrays (n, B) of kp, ki, kd, b, c, tf, tt from pids[loop] = list of PidSettings."""
    keys = ('kp', 'ki', 'kd', 'b', 'c')
    out = {k: np.array([[getattr(p, k) for p in loop] for loop in pids]) for k in keys}
    out['tf'] = np.array([[p.filter_time() for p in loop] for loop in pids])
    out['tt'] = np.array([[p.tracking_time(h) for p in loop] for loop in pids])
    return out


def _series_controllers(g: dict, h: float, n: int):
    """Feedback and setpoint series (loops, B, n) of the PID law (zero initial conditions)."""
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


def _series_matmul(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """First ``n`` terms of the matrix series product: ``a`` (k, l, ..., A), ``b`` (l, m, ..., B) -> (k, m, ..., n)."""
    size = _next_pow2(a.shape[-1] + b.shape[-1])
    prod = np.einsum('ij...f,jk...f->ik...f', np.fft.rfft(a, size), np.fft.rfft(b, size))
    return np.fft.irfft(prod, size)[..., :n]


def _matrix_series_inverse(m: np.ndarray) -> np.ndarray:
    """
    Inverse of the causal matrix series ``m`` (n, n, ..., N): the matrix Newton iteration of the module docstring.

    The leading axes after the first two are a batch; :math:`M_0` must be invertible.
    """
    n, total = m.shape[0], m.shape[-1]
    lead = np.moveaxis(m[..., 0], (0, 1), (-2, -1))
    x = np.moveaxis(np.linalg.inv(lead), (-2, -1), (0, 1))[..., None]
    eye = np.eye(n).reshape((n, n) + (1,) * (m.ndim - 3))
    k = 1
    while k < total:
        k2 = min(2 * k, total)
        e = -_series_matmul(m[..., :k2], x, k2)
        e[..., 0] += eye
        # I - M X vanishes below x^k in exact arithmetic: only its terms from x^k on correct X
        e[..., :k] = 0.0
        x = np.concatenate([x, np.zeros(x.shape[:-1] + (k2 - k,))], axis=-1) + _series_matmul(x, e, k2)
        k = k2
    return x


def _linear_solve_n(p: np.ndarray, cy: np.ndarray, cr: np.ndarray, r: np.ndarray):
    """
    u = (I + Cy P)^-1 Cr r, y = P u for n loops by the matrix series inverse (any n; p (n, n, N), cy (n, B, N)).

    Returns u, y of shape (B, n, N).
    """
    n = r.shape[-1]
    loops = p.shape[0]
    with np.errstate(all='ignore'):
        m = causal_convolve(cy[:, None], p[:, :, None, :], n)          # (n, n, B, N): Cy_i p_ij
        m[np.arange(loops), np.arange(loops), ..., 0] += 1.0
        x = _matrix_series_inverse(m)
        f = causal_convolve(cr, np.moveaxis(r, -2, 0), n)               # (n, B, N)
        u = _series_matmul(x, f[:, None], n)[:, 0]                       # (n, B, N)
        y = _series_matmul(p[:, :, None, :], u[:, None], n)[:, 0]
    return np.moveaxis(u, 0, -2), np.moveaxis(y, 0, -2)


def _linear_solve(p: np.ndarray, cy: np.ndarray, cr: np.ndarray, r: np.ndarray):
    """u = (I + Cy P)^-1 Cr r, y = P u, as causal series for two loops (batch axis B second: cy (2, B, n))."""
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
    Sample-by-sample closed loop with the exact law (batch B): returns u, y of shape (B, loops, n).

    The convolution is blocked: inside a block of ``block`` samples each output takes the direct
    sum over the block's earlier inputs; at the block's end its inputs are convolved (FFT) into all
    later outputs.  The same sums as sample by sample, :math:`O(N \\cdot block + N^2 \\log N / block)`.
    """
    n = r.shape[-1]
    batch = g['kp'].shape[1]
    pid = DiscretePid(g['kp'].T, g['ki'].T, g['kd'].T, g['b'].T, g['c'].T, g['tf'].T, g['tt'].T, h,
                      limits[:, 0][None, :], limits[:, 1][None, :], 0.0, anti_windup)
    loops = p.shape[0]
    y = np.zeros((batch, loops, n))
    u = np.zeros((batch, loops, n))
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
    Closed-loop response of the sampled plant under the n discrete PIDs.

    Parameters
    ----------
    plant : SampledPlant
    loops : LoopSettings
        Sample time (must equal ``plant.h``), pairing, limits, anti-windup, operating point.
    r : array_like, shape (n, N)
        Setpoint deviations by loop; ``r[:, 0]`` should be 0 (the loop starts at rest, as the
        PID's first sample has no derivative).
    pids : list of n-tuples of PidSettings, optional
        A batch of candidate controllers (default: ``loops.pids`` alone).
    method : {'auto', 'linear', 'series', 'stepwise'}
        'linear': the causal series solved on a circle in the z-plane (FFT), limits ignored;
        'series': the same by the power-series algebra (Newton's series inverse), a check;
        'stepwise': sample by sample with the limits; 'auto': 'linear', and stepwise for the
        candidates whose input reaches a limit.

    Returns
    -------
    ClosedLoopResponse
        Arrays (n, N) when ``pids`` is None, else (B, n, N).
    """
    if abs(plant.h - loops.sample_time) > 1e-12 * loops.sample_time:
        raise ValueError(f'plant sampled at {plant.h!r} s, loops at {loops.sample_time!r} s')
    r = np.asarray(r, dtype=float)
    loop_count = loops.n
    if r.ndim != 2 or r.shape[0] != loop_count:
        raise ValueError(f'r must have shape ({loop_count}, N), one row per loop; got {r.shape}')
    n = r.shape[-1]
    if n > plant.samples:
        raise ValueError(f'the plant holds {plant.samples} samples, the setpoints {n}')
    if method not in ('auto', 'linear', 'series', 'stepwise'):
        raise ValueError(f"method must be 'auto', 'linear', 'series' or 'stepwise'; got {method!r}")
    single = pids is None
    batch = [loops.pids] if single else [tuple(c) for c in pids]
    if any(len(c) != loop_count for c in batch):
        counts = sorted({len(c) for c in batch})
        raise ValueError(f'each candidate needs {loop_count} PIDs (one per loop); got {counts}')
    g = _gain_arrays([[c[i] for c in batch] for i in range(loop_count)], loops.sample_time)
    p = plant.loop_order(loops.pairing)[:, :, :n]
    u, y, step = _LoopSolver(p, loops, r).solve(g, method)
    t = np.arange(n) * loops.sample_time
    if single:
        return ClosedLoopResponse(t, r, y[0], u[0], step)
    return ClosedLoopResponse(t, np.broadcast_to(r, u.shape), y, u, step)


class _LoopSolver:
    """
    Closed-loop solver for one plant (loop order, (n, n, N)) and one setpoint sequence (n, N).

    The linear solve evaluates the causal series on the circle :math:`|z| = \\rho > 1`: the
    transforms of the plant pulses and of the setpoints are computed once (FFT of
    :math:`x_m \\rho^{-m}`, :math:`M \\ge 2N` points), the controllers are rational in
    :math:`q = z^{-1}`, the closed loop is solved pointwise (the 2 x 2 adjugate for two loops, an
    n x n elimination per frequency otherwise, :func:`~fracid_ros.core.robustness.small_solve`) and
    transformed back; the samples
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

    def _controllers(self, g: dict):
        """Feedback and setpoint responses (n, B, F) on the circle."""
        h = self.loops.sample_time
        kp, ki, kd, b, c, tf = (g[k][..., None] for k in ('kp', 'ki', 'kd', 'b', 'c', 'tf'))
        integ = ki * self.integ
        deriv = kd * self.diff / (tf * self.diff + h)
        return kp + integ + deriv, kp * b + integ + c * deriv

    def linear(self, g: dict):
        """u, y (B, n, N) of the unlimited loops."""
        if self.p.shape[0] != 2:
            return self.linear_n(g)
        cy, cr = self._controllers(g)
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

    def linear_n(self, g: dict):
        """u, y (B, n, N) of the unlimited loops, any n: an n x n solve per frequency of the circle."""
        cy, cr = self._controllers(g)
        loops = self.p.shape[0]
        p = self.p_hat                                                 # (n, n, F)
        with np.errstate(all='ignore'):
            # (I + Cy P)_ij = delta_ij + cy_i p_ij, matrix axes first: (n, n, B, F)
            ret = cy[:, None] * p[:, :, None, :]
            ret[np.arange(loops), np.arange(loops)] += 1.0
            f = cr * self.r_hat[:, None, :]                             # (n, B, F)
            # a candidate whose return difference is singular somewhere gets NaN alone (no error)
            u = small_solve(ret, f[:, None])[0][:, 0]                   # (n, B, F)
            y = np.einsum('ijf,jbf->ibf', p, u)
            out = np.fft.irfft(np.concatenate([u, y], axis=0), self.m)[..., :self.n] * self.undamp
        return np.moveaxis(out[:loops], 0, 1), np.moveaxis(out[loops:], 0, 1)

    def series(self, g: dict):
        """u, y (B, n, N) of the unlimited loops by the power-series algebra (Newton inverse)."""
        cy, cr = _series_controllers(g, self.loops.sample_time, self.n)
        loops = self.p.shape[0]
        r = np.broadcast_to(self.r, (cy.shape[1], loops, self.n))
        if loops == 2:
            return _linear_solve(self.p[:, :, :self.n], cy, cr, r)
        return _linear_solve_n(self.p[:, :, :self.n], cy, cr, r)

    def solve(self, g: dict, method: str = 'auto'):
        """u, y (B, n, N) and the mask of candidates solved stepwise."""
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
