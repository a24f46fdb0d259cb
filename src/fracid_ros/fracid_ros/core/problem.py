r"""
The least-squares problem of one output: its two paths, its segments and its static rows.

Each output is fitted with both of its paths at once (eqs. 32-34),

.. math::

    \hat y_i = g_{i1} u_1 + g_{i2} u_2
             = U_1^T E_H N_{i1} D_{i1}^{-1} H_M + U_2^T E_H N_{i2} D_{i2}^{-1} H_M ,

evaluated through the cancellation of the Haar matrices at the collocation points
(:mod:`fracid_ros.core.haar`): every response is a causal convolution of the block inputs with
the block-pulse kernel :math:`N_F D_F^{-1}`.

The problem is linear in each path's static gain and in each segment's output level, so those
are projected out (variable projection, Golub and Pereyra 1973; Kaufman's Jacobian): the
optimiser sees only the nonlinear parameters (time constants, orders, delay).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import math

import numpy as np

from fracid_ros.core.haar import block_pulse_integral_row_derivative
from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.haar import convolution_size
from fracid_ros.core.haar import convolve_spectra
from fracid_ros.core.haar import held_input_integral_row
from fracid_ros.core.haar import held_input_integral_row_derivative
from fracid_ros.core.haar import series_inverse
from fracid_ros.core.haar import spectrum
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.models import kernel_diverges


@dataclass(frozen=True)
class Bounds:
    """
    Search box of the nonlinear parameters of one path.

    ``tau`` is the characteristic time in s (:math:`a_1 = \\tau^{l}`); None means from the block
    width to five window lengths.  ``delay`` None means [0, window / 4].
    """

    tau: tuple[float, float] | None = None
    order: tuple[float, float] = (0.3, 1.6)
    order_gap: tuple[float, float] = (0.2, 1.5)     # fo2: l2 - l1
    delay: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ('tau', 'order', 'order_gap', 'delay'):
            b = getattr(self, name)
            if b is None:
                continue
            if len(b) != 2 or not all(math.isfinite(v) for v in b) or not b[0] < b[1]:
                raise ValueError(f'bounds.{name} must be (low, high) with low < high; got {b!r}')
        if self.order[0] <= 0 or (self.tau is not None and self.tau[0] <= 0):
            raise ValueError(f'order and tau bounds must be positive; got order={self.order}, tau={self.tau}')
        if self.delay is not None and self.delay[0] < 0:
            raise ValueError(f'delay bounds must be >= 0; got {self.delay}')



# --------------------------------------------------------------------------------------------
# Path structures: parameter vectors, boxes, kernels.

_PARAM_NAMES = {
    'fo1': ('log_tau', 'order', 'delay'),
    'foptd': ('log_tau', 'delay'),
    'fo2': ('log_tau1', 'log_tau2', 'order1', 'order_gap', 'delay'),
}


class PathStructure:
    """Nonlinear parameters of one path of a given structure, with an optional fixed delay."""

    def __init__(self, structure: str, bounds: Bounds, fixed_delay: float | None,
                 tau_box: tuple[float, float], delay_box: tuple[float, float]) -> None:
        self.structure = structure
        self.fixed_delay = fixed_delay
        names = list(_PARAM_NAMES[structure])
        box = {
            'log_tau': (math.log(tau_box[0]), math.log(tau_box[1])),
            'log_tau1': (math.log(tau_box[0]), math.log(tau_box[1])),
            'log_tau2': (math.log(tau_box[0]), math.log(tau_box[1])),
            'order': bounds.order,
            'order1': bounds.order,
            'order_gap': bounds.order_gap,
            'delay': delay_box,
        }
        if fixed_delay is not None:
            names.remove('delay')
        self.names = tuple(names)
        self.lower = np.array([box[n][0] for n in names])
        self.upper = np.array([box[n][1] for n in names])

    @property
    def size(self) -> int:
        return len(self.names)

    def feasible(self, theta: np.ndarray) -> np.ndarray:
        """``theta`` (..., size) clipped to the box."""
        return np.clip(theta, self.lower, self.upper)

    def unstable(self, theta: np.ndarray) -> np.ndarray:
        r"""
        Whether each double pole of the batch is unstable (a denominator zero in the right half plane).

        With positive coefficients and orders up to 2 every term of
        :math:`D(j\omega) = \tau_2^{l_2} (j\omega)^{l_2} + \tau_1^{l_1} (j\omega)^{l_1} + 1` adds
        phase below 180 degrees and the model is stable.  A top order above 2 is negative damping
        in the highest term, which the middle term may or may not outweigh: the model is stable
        when :math:`\Im D > 0` where :math:`\Re D` first reaches 0 (the locus passes the origin
        on the left).  Such models fit a lightly damped resonance well (the TRMS pitch has order
        2.6, stable) and can fit it with a zero inside (the TRMS yaw at order 2.07 was unstable,
        and gave the tuner a yaw loop of kp 0.1, ki 8.8): those are refused.
        """
        p = theta.shape[0]
        out = np.zeros(p, bool)
        if self.structure != 'fo2':
            return out
        l1 = theta[:, 2]
        l2 = l1 + theta[:, 3]
        check = np.flatnonzero(l2 > 2.0)
        if check.size == 0:
            return out
        a1 = np.exp(theta[check, 0] * l1[check])[:, None]
        a2 = np.exp(theta[check, 1] * l2[check])[:, None]
        o1, o2 = l1[check, None], l2[check, None]
        w = np.logspace(-8, 8, 1601)[None]
        with np.errstate(over='ignore', invalid='ignore'):
            re = 1.0 + a2 * w ** o2 * np.cos(o2 * np.pi / 2) + a1 * w ** o1 * np.cos(o1 * np.pi / 2)
            im = a2 * w ** o2 * np.sin(o2 * np.pi / 2) + a1 * w ** o1 * np.sin(o1 * np.pi / 2)
        k = np.argmax(re <= 0, axis=1)
        out[check] = ~(im[np.arange(len(k)), k] > 0)
        return out

    def delays(self, theta: np.ndarray) -> np.ndarray:
        if self.fixed_delay is not None:
            return np.full(theta.shape[:-1], self.fixed_delay)
        return theta[..., self.names.index('delay')]

    def operator_rows(self, theta: np.ndarray, m: int, h: float, derivatives: bool = False):
        r"""
        First rows of :math:`N` and :math:`D` (unit gain) for a batch, and their derivatives.

        ``fo1``: :math:`D = \tau^l I + F^l`, :math:`N = P^l_L`.  ``fo2``: :math:`D = \tau_2^{l_2} I +
        \tau_1^{l_1} F^{l_2 - l_1} + F^{l_2}`, :math:`N = P^{l_2}_L` (eqs. 19-20 with :math:`a_0 = 1`),
        :math:`F` of eq. 10 acting on the output's samples and :math:`P_L` the delayed held input's
        exact row (:func:`fracid_ros.core.haar.held_input_integral_row`).

        With ``derivatives``, also the rows of :math:`\partial N/\partial\theta_k` and
        :math:`\partial D/\partial\theta_k` for every parameter (the delay last), factored: each is a
        combination of a few rows that several parameters share,

        .. math::

            \partial_k N = \sum_b c^N_{kb} B^N_b, \qquad
            \partial_k D = \sum_b c^D_{kb} B^D_b + c^I_k e_0,

        (``fo2``: :math:`B^N = (\partial_{l} P^{l_2}_L, \partial_L P^{l_2}_L)`, :math:`B^D =
        (F^{l_2 - l_1}, \partial_l F^{l_2}, \partial_l F^{l_2 - l_1})`; :math:`e_0` the identity's
        row), so the kernel's derivatives take one convolution per shared row
        (:meth:`OutputProblem._kernel_and_derivatives`).  Returns ``(n, d, (B^N (p, bn, m), c^N (p,
        k, bn), B^D (p, bd, m), c^D (p, k, bd), c^I (p, k)))``.
        """
        p = theta.shape[0]
        delays = self.delays(theta)
        free_delay = self.fixed_delay is None
        if self.structure == 'fo2':
            lt1, lt2, l1, gap = theta[:, 0], theta[:, 1], theta[:, 2], theta[:, 3]
            l2 = l1 + gap
            t1, t2 = np.exp(lt1 * l1), np.exp(lt2 * l2)
            rows, drows = block_pulse_integral_row_derivative(np.concatenate([gap, l2]), m, h)
            f_gap, f_top = rows[:p], rows[p:]
            d = t1[:, None] * f_gap + f_top
            d[:, 0] += t2
            if not derivatives:
                return held_input_integral_row(l2, m, h, delays), d
            n, dn_top, dn_delay = held_input_integral_row_derivative(l2, m, h, delays)
            df_gap, df_top = drows[:p], drows[p:]
            k = 4 + free_delay
            n_basis = np.stack([dn_top, dn_delay] if free_delay else [dn_top], axis=1)
            n_coef = np.zeros((p, k, n_basis.shape[1]))
            n_coef[:, 2, 0] = n_coef[:, 3, 0] = 1.0                      # d/d l1 and d/d gap: the top order
            if free_delay:
                n_coef[:, 4, 1] = 1.0                                    # d/d L
            d_basis = np.stack([f_gap, df_top, df_gap], axis=1)
            d_coef = np.zeros((p, k, 3))
            d_unit = np.zeros((p, k))
            d_coef[:, 0, 0] = l1 * t1                                    # d/d log tau1
            d_unit[:, 1] = l2 * t2                                       # d/d log tau2
            d_coef[:, 2, 0], d_coef[:, 2, 1] = t1 * lt1, 1.0             # d/d l1 (gap held)
            d_unit[:, 2] = t2 * lt2
            d_coef[:, 3, 1], d_coef[:, 3, 2] = 1.0, t1                   # d/d gap (l1 held)
            d_unit[:, 3] = t2 * lt2
            return n, d, (n_basis, n_coef, d_basis, d_coef, d_unit)
        order = theta[:, 1] if self.structure == 'fo1' else np.ones(p)
        lt = theta[:, 0]
        t = np.exp(lt * order)
        f_top, df_top = block_pulse_integral_row_derivative(order, m, h)
        d = f_top.copy()
        d[:, 0] += t
        if not derivatives:
            return held_input_integral_row(order, m, h, delays), d
        n, dn_top, dn_delay = held_input_integral_row_derivative(order, m, h, delays)
        single = self.structure == 'fo1'
        k = (2 if single else 1) + free_delay
        n_rows = ([dn_top] if single else []) + ([dn_delay] if free_delay else [])
        n_basis = np.stack(n_rows, axis=1) if n_rows else np.zeros((p, 0, m))
        n_coef = np.zeros((p, k, n_basis.shape[1]))
        if single:
            n_coef[:, 1, 0] = 1.0                                        # d/d l
        if free_delay:
            n_coef[:, -1, -1] = 1.0                                      # d/d L
        d_basis = df_top[:, None] if single else np.zeros((p, 0, m))
        d_coef = np.zeros((p, k, d_basis.shape[1]))
        d_unit = np.zeros((p, k))
        d_unit[:, 0] = order * t                                         # d/d log tau
        if single:
            d_coef[:, 1, 0] = 1.0                                        # d/d l
            d_unit[:, 1] = t * lt
        return n, d, (n_basis, n_coef, d_basis, d_coef, d_unit)

    def kernels(self, theta: np.ndarray, m: int, h: float) -> np.ndarray:
        """Unit-gain pulse responses N D^-1 (samples at the grid's ends) for a batch of parameter vectors."""
        n, d = self.operator_rows(theta, m, h)
        return causal_convolve(n, series_inverse(d), m)

    def model(self, gain: float, theta: np.ndarray) -> FractionalModel:
        delay = float(self.delays(theta))
        if self.structure == 'fo2':
            l1 = float(theta[2])
            l2 = l1 + float(theta[3])
            return FractionalModel.double_pole(gain, math.exp(theta[1] * l2), l2,
                                               math.exp(theta[0] * l1), l1, 1.0, delay)
        order = float(theta[1]) if self.structure == 'fo1' else 1.0
        m = FractionalModel.single_pole(gain, math.exp(theta[0] * order), order, 1.0, delay)
        return m if self.structure == 'fo1' else replace(m, structure='foptd')

    def readable(self, gain: float, theta: np.ndarray, prefix: str) -> dict:
        out = {f'{prefix}.gain': gain}
        for n, v in zip(self.names, theta):
            if n.startswith('log_'):
                out[f'{prefix}.{n[4:]}'] = math.exp(v)
            elif n == 'order_gap':
                out[f'{prefix}.order2'] = float(theta[self.names.index('order1')] + v)
            else:
                out[f'{prefix}.{n}'] = float(v)
        if self.fixed_delay is not None:
            out[f'{prefix}.delay'] = self.fixed_delay
        return out


class SampleRows:
    """
    The measured samples a problem fits: per row its segment, its time after the segment's
    start (s), its value (a deviation from the segment's reference) and its weight.

    The model is evaluated on a uniform grid of step :math:`h` per segment (its samples at
    :math:`(i + 1) h`, and 0 at the start, where the segment rests); a row takes it linearly
    interpolated at its own time, so jittered stamps are fitted where they are.
    """

    def __init__(self, segment, time, value, weight) -> None:
        self.segment = np.asarray(segment, dtype=int)
        self.time = np.asarray(time, dtype=float)
        self.value = np.asarray(value, dtype=float)
        self.weight = np.asarray(weight, dtype=float)

    def __len__(self) -> int:
        return len(self.value)

    def gather(self, h: float, grid: int):
        """Flat indices into the (segments, grid + 1) zero-prefixed grid and weights of the interpolation."""
        g = self.time / h                    # grid position: 0 at the start (value 0), i + 1 at z[i]
        j = np.floor(g + 1e-9).astype(int)
        frac = np.clip(g - j, 0.0, 1.0)
        frac[frac < 1e-9] = 0.0
        inside = j + (frac > 0) <= grid
        j = np.clip(j, 0, grid)
        j1 = np.clip(j + 1, 0, grid)
        base = self.segment * (grid + 1)
        return base + j, base + j1, frac, inside

    def subset(self, keep: np.ndarray) -> 'SampleRows':
        return SampleRows(self.segment[keep], self.time[keep], self.value[keep], self.weight[keep])


def _index(members: np.ndarray):
    """``members`` (row indices) as a slice where they run up one by one, else unchanged.

    ``a[..., index]`` with an index array copies the rows with the indexed axis outermost in
    memory; everything computed from it then strides across the batch (measured: an einsum over
    such columns 30 times slower).  A slice is a view of the same rows (a product over them sums
    in another order than over the strided copy: the same to rounding).
    """
    if len(members) and np.all(np.diff(members) == 1):
        return slice(int(members[0]), int(members[-1]) + 1)
    return members


def _gather(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``a[..., index]``, C-contiguous (the last axis innermost, as :func:`_index` explains)."""
    return np.take(a, index, axis=-1)


class OutputProblem:
    r"""
    Weighted least-squares problem of one output with its n paths (eqs. 32-34) on its samples.

    The data hold one or more segments (the relay window from the steady span before it, or
    the record from its initial rest); each starts at rest and they share the model.  Every
    measured sample is a row: the model's response at that instant (eq. 23 evaluated at the
    sample instants, :meth:`PathStructure.operator_rows`), followed by optional static rows (one
    per steady level: :math:`\bar y - y_{ref} = G(0)(\bar u - u_{ref})`).  Fitting samples, not
    block averages of their interpolant, keeps the data as measured (a fractional response
    between samples is far from linear: the interpolant's block averages were 1-2 % off for
    orders near 0.5, measured) and keeps the fit causal: the model at a sample depends only on
    inputs before it, so noise fed back by the loops does not bias it.

    Each segment's output level is a free parameter: the model is
    :math:`y_k = b_s + \sum_j K_j r_{j,k}` on segment :math:`s` (and on the static rows that refer
    to it).  A level taken from the mean of a few rest samples carries their noise into every
    deviation and every static equation, which biased the static gains under noise (measured on
    Wood-Berry at 20 dB, common step: g21's gain error 9.6 -> 6.0 % with the rest level exact).
    The levels are projected out with the gains (Frisch-Waugh-Lovell): every weighted vector is
    replaced by its residual from the weighted level columns, :meth:`project`.
    """

    def __init__(self, rows: SampleRows, inputs_fine, h_fine, paths, static=None, levels=None,
                 steps=None, whitening=None, tied=None, leads=None, decays=None) -> None:
        # static: optional (du (r, n), dy (r,), weights (r,), segment (r,)): r more rows, one per
        # steady state, whose unit-gain responses are du (G(0) of a unit-gain path is 1)
        # whitening: optional AR coefficients (a_1, ..., a_p) of the noise on the sample rows
        # (the criterion's prediction errors, :meth:`whiten`); None: white noise (output error)
        # tied: optional {path: leader}: the path is the second lag of the leader's element (two
        # lags in parallel on one input), and its delay is the leader's: the joint vector holds
        # it once, in the leader's part (a fixed delay: the same on both)
        # leads: optional per segment, lead times (s) of more input steps before its start, each
        # of free height (a segment whose inputs before it are unknown, :meth:`_step_rows`)
        # decays: optional per segment, time constants (s) of free exponentials projected out with
        # its level (:meth:`project`): an unknown past's free response without the model's kernel
        segments, _, grid = inputs_fine.shape
        self.rows = rows
        self._i0, self._i1, self._frac, inside = rows.gather(h_fine, grid)
        self._on_grid = not np.any(self._frac)        # every row at a grid instant: no interpolation
        target = rows.value
        weights = rows.weight * inside
        groups = rows.segment.copy()
        if static is not None:
            du = np.atleast_2d(np.asarray(static[0], dtype=float))
            dy = np.atleast_1d(np.asarray(static[1], dtype=float))
            sw = np.atleast_1d(np.asarray(static[2], dtype=float))
            seg = np.atleast_1d(np.asarray(static[3] if len(static) > 3 else np.zeros(len(dy)), dtype=int))
            static = (du, dy, sw, seg)
            target = np.append(target, dy)
            weights = np.append(weights, sw)
            groups = np.append(groups, seg)
        if levels is None:
            levels = np.ones(segments, bool)
        levels = np.asarray(levels, bool)
        groups = np.where(levels[np.clip(groups, 0, segments - 1)] & (groups >= 0), groups, -1)
        self.static = static
        self.levels = levels
        self.steps = np.zeros(segments, bool) if steps is None else np.asarray(steps, bool)
        self._step_segments = np.flatnonzero(self.steps)
        self.leads = tuple(tuple(float(v) for v in seg) for seg in leads) if leads is not None else ((),) * segments
        # every step column: (segment, lead in grid steps); lead 0 is the step at the segment's start
        self._step_columns = []
        for seg in self._step_segments:
            blocks = sorted({int(round(v / h_fine)) for v in self.leads[seg]} - {0})
            self._step_columns += [(int(seg), 0)] + [(int(seg), b) for b in blocks if b > 0]
        self._extension = max([b for _, b in self._step_columns], default=0)
        self.groups = groups
        self.target = np.asarray(target, dtype=float)      # (rows [+ static rows],)
        self.weights = np.asarray(weights, dtype=float)    # zero outside the data
        self.inputs = inputs_fine                          # (S, n, grid): one input per path
        self.h = h_fine
        self.paths = paths                                 # n PathStructure, path j driven by input j
        self.tied = self._check_tied(paths, tied)
        self._slots = self._parameter_slots()
        self.segments, self.m_fine = segments, grid
        self.blocks = len(rows)
        self.evaluations = 0
        self._input_spectra = {}                           # path -> spectrum of its inputs
        self.whitening = None if whitening is None else np.asarray(whitening, dtype=float)
        # the sample rows of each segment in time order: the noise filter runs along them
        self._ordered = [np.flatnonzero(rows.segment == g)[np.argsort(rows.time[rows.segment == g], kind='stable')]
                         for g in range(segments)]
        self._used = self.weights > 0
        self._level_rows = []
        for g in range(segments):
            members = np.flatnonzero(groups == g)
            d = self._filter((groups == g) * self.weights)[members]
            norm = float(d @ d)
            if norm > 0:
                self._level_rows.append((_index(members), d, norm))
        self.decays = tuple(tuple(float(v) for v in seg) for seg in decays) if decays is not None else ((),) * segments
        self._decay_rows = []
        for g, times in enumerate(self.decays):
            if not times:
                continue
            members = np.flatnonzero(groups == g)
            sample = np.zeros(len(self.target), bool)
            sample[:len(rows)] = rows.segment == g
            t = np.where(sample, np.append(rows.time, np.zeros(len(self.target) - len(rows))), 0.0)
            cols = np.stack([self._filter(self.weights * sample * np.exp(-t / tau)) for tau in times])
            basis, r = np.linalg.qr(self.project(cols)[:, members].T)
            keep = np.abs(np.diag(r)) > 1e-9 * max(float(np.abs(np.diag(r)).max()), 1e-300)
            if keep.any():
                self._decay_rows.append((_index(members), basis[:, keep]))
        self.wy = self.project(self._filter(self.weights * self.target))

    def _filter(self, a: np.ndarray) -> np.ndarray:
        r"""
        The noise model's inverse on weighted vectors ``a`` (..., rows [+ static rows]).

        With the noise of the sample rows an autoregression :math:`A(q) v_k = e_k`,
        :math:`A(q) = 1 - a_1 q^{-1} - \dots - a_p q^{-p}`, the prediction errors of the output
        are :math:`A(q) (y_k - \hat y_k)`: the prediction-error criterion of a Box-Jenkins model
        with the fitted transfer functions and the noise model :math:`1 / A(q)` (Ljung 1999,
        sec. 7.2), consistent in closed loop where output error is not (the loops feed coloured
        noise back into the inputs).  Each segment is filtered along its own rows (their first p
        rows with the lags they have).  A static row is the mean of n samples, weighted
        :math:`\sqrt n` for white noise; the mean of an autoregression has the long-run variance
        :math:`\sigma_e^2 / A(1)^2` over n, so its weight is multiplied by :math:`|A(1)|`, as a
        constant's is through the filter.
        """
        if self.whitening is None:
            return a
        out = a.copy()
        for order in self._ordered:
            run = _index(order)
            for lag, coef in enumerate(self.whitening, start=1):
                if len(order) <= lag:
                    continue
                if isinstance(run, slice):          # rows in time order already: views (_index)
                    out[..., run.start + lag:run.stop] -= coef * a[..., run.start:run.stop - lag]
                else:
                    out[..., order[lag:]] -= coef * a[..., order[:-lag]]
        out[..., len(self.rows):] *= abs(1.0 - float(np.sum(self.whitening)))
        out[..., :len(self._used)] *= self._used
        return out

    def project(self, a: np.ndarray) -> np.ndarray:
        """Remove the weighted level columns (and decays) from weighted vectors ``a`` (..., rows), in place."""
        for members, d, norm in self._level_rows:
            coef = a[..., members] @ d / norm
            a[..., members] -= coef[..., None] * d
        for members, basis in self._decay_rows:
            a[..., members] -= (a[..., members] @ basis) @ basis.T
        return a

    def levels_of(self, residual: np.ndarray) -> np.ndarray:
        """The level of each segment given the unprojected residual ``target - sum K r`` (NaN: none)."""
        out = np.full(self.segments, np.nan)
        for g in range(self.segments):
            members = np.flatnonzero(self.groups == g)
            d = self.weights[members]
            if d @ d > 0:
                out[g] = float((d * d) @ residual[members] / (d @ d))
        return out

    def level_column(self) -> np.ndarray:
        """Indicator matrix (rows, segments) of the rows that share each segment's level."""
        col = np.zeros((len(self.groups), self.segments))
        inside = self.groups >= 0
        col[np.flatnonzero(inside), self.groups[inside]] = 1.0
        return col

    def _at_rows(self, flat: np.ndarray) -> np.ndarray:
        """Values at the sample rows from values at the grid's ends (..., segments x (grid + 1)), linear between."""
        if self._on_grid:
            return _gather(flat, self._i0)
        return (1.0 - self._frac) * _gather(flat, self._i0) + self._frac * _gather(flat, self._i1)

    def _rows(self, z: np.ndarray, j: int, derivative: bool = False) -> np.ndarray:
        # (..., S, grid) samples at the grid's ends -> (..., rows [+ static rows]) criterion rows
        lead = z.shape[:-2]
        flat = np.concatenate([np.zeros(lead + (self.segments, 1)), z], axis=-1).reshape(lead + (-1,))
        y = self._at_rows(flat)
        if self.static is None:
            return y
        rows = len(self.static[1])
        value = np.zeros(rows) if derivative else self.static[0][:, j]
        return np.concatenate([y, np.broadcast_to(value, y.shape[:-1] + (rows,))], axis=-1)

    def _step_rows(self, cumulative: np.ndarray, derivative: bool = False) -> np.ndarray:
        r"""
        Rows of the step columns: a path's response to a unit step of its input at the start of
        each segment with a free input level, zero elsewhere; 1 on that segment's static rows.

        A segment with ``leads`` has a step column for each lead :math:`L_k` too: the response
        :math:`S(t + L_k)` to a unit step :math:`L_k` before its start.  With the heights free,
        the steps span every input before the segment that is constant between the leads (and
        before the last): the segment's free response from an unknown past, to the resolution
        of the leads.  A step persists into the segment, so each also moves the level of the
        static rows, by 1 per unit of height (their sum is the input level's correction).

        ``cumulative`` (..., grid + extension) is the path's step response on the grid (the
        cumulative sum of its pulse response) and as far beyond as the longest lead; returns
        (..., n_steps, rows [+ static rows]).
        """
        lead = cumulative.shape[:-1]
        q = len(self._step_columns)
        mf = self.m_fine
        # the value at the segment's start first (0, or S(L_k) for a step before it), then the grid's ends
        z = np.zeros(lead + (q, self.segments, mf + 1))
        for k, (seg, shift) in enumerate(self._step_columns):
            z[..., k, seg, 1:] = cumulative[..., shift:shift + mf]
            if shift:
                z[..., k, seg, 0] = cumulative[..., shift - 1]
        lead2 = lead + (q,)
        flat = z.reshape(lead2 + (-1,))
        y = self._at_rows(flat)
        if self.static is None:
            return y
        seg = self.static[3]
        value = np.zeros((q, len(seg)))
        if not derivative:
            for k, (s, _) in enumerate(self._step_columns):
                value[k] = (seg == s).astype(float)
        return np.concatenate([y, np.broadcast_to(value, y.shape[:-1] + (len(seg),))], axis=-1)

    @property
    def columns_per_path(self) -> int:
        """Linear columns of each path: its gain, then its input steps (one per segment with a free input
        level, and one per lead of a segment whose inputs before it are unknown)."""
        return 1 + len(self._step_columns)

    def step_names(self) -> list:
        """The step columns' names: ``input_level_k`` at a segment's start, ``input_step_Ls`` L s before it."""
        names, levels = [], 0
        for _, shift in self._step_columns:
            if shift:
                names.append(f'input_step_{shift * self.h:.4g}s')
            else:
                names.append(f'input_level_{levels}')
                levels += 1
        return names

    def responses(self, j: int, theta: np.ndarray) -> np.ndarray:
        """Unit-gain responses of path j at the rows, shape (p, rows [+ static rows]); rows that diverge are NaN."""
        return self.columns(j, theta, steps=False)[:, 0]

    def columns(self, j: int, theta: np.ndarray, steps: bool = True) -> np.ndarray:
        """
        The linear columns of path j at the rows, shape (p, c, rows [+ static rows]).

        Column 0 is the unit-gain response to the record's input; the others (``steps``) are the
        unit-gain responses to a unit step at the start of each segment whose input level is free.
        """
        theta = np.atleast_2d(theta)
        path = self.paths[j]
        extension = self._extension if steps else 0
        g_long = path.kernels(theta, self.m_fine + extension, self.h)     # as far as the longest lead
        g = g_long[:, :self.m_fine]
        bad = kernel_diverges(g_long) | path.unstable(theta)
        nfft = convolution_size(self.m_fine)
        z = convolve_spectra(self._input_spectrum(j, nfft), spectrum(g, nfft)[:, None, :], nfft, self.m_fine)
        y = self._rows(z, j)[:, None]
        if steps and len(self._step_segments):
            y = np.concatenate([y, self._step_rows(np.cumsum(g_long, axis=-1))], axis=1)
        y[bad] = np.nan
        self.evaluations += theta.shape[0]
        return y

    def responses_and_derivatives(self, j: int, theta: np.ndarray) -> tuple:
        """Column 0 of :meth:`columns_and_derivatives`: the gain regressor and its derivatives."""
        y, dy = self.columns_and_derivatives(j, theta, steps=False)
        return y[:, 0], dy[:, 0]

    def columns_and_derivatives(self, j: int, theta: np.ndarray, steps: bool = True) -> tuple:
        r"""
        The linear columns of path j at the rows and their exact parameter derivatives.

        With the pulse response :math:`g = N D^{-1}`, every parameter (the delay too, which lives
        in :math:`N`) gives :math:`\partial g = D^{-1} (\partial N - g * \partial D)`, and a column
        driven by :math:`u` moves by :math:`u * \partial g`.  Returns ``y`` (p, c, rows) and ``dy``
        (p, c, k, rows), NaN where the recursion diverges.
        """
        path = self.paths[j]
        p = theta.shape[0]
        mf = self.m_fine
        nfft = convolution_size(mf)
        g, g_hat, dg = self._kernel_and_derivatives(path, theta, mf)        # (p, mf), (p, f), (p, k, mf)
        bad = kernel_diverges(g) | path.unstable(theta)
        u_hat = self._input_spectrum(j, nfft)                                # (S, f)
        z = convolve_spectra(u_hat, g_hat[:, None, :], nfft, mf)            # (p, S, mf)
        dz = convolve_spectra(u_hat, spectrum(dg, nfft)[:, :, None, :], nfft, mf)     # (p, k, S, mf)
        y = self._rows(z, j)[:, None]
        dy = self._rows(dz, j, derivative=True)[:, None]
        if steps and len(self._step_segments):
            if self._extension:
                # the steps before a segment need the kernel beyond the grid
                g, _, dg = self._kernel_and_derivatives(path, theta, mf + self._extension)
                bad |= kernel_diverges(g)
            y = np.concatenate([y, self._step_rows(np.cumsum(g, axis=-1))], axis=1)
            ds = self._step_rows(np.cumsum(dg, axis=-1), derivative=True)   # (p, k, q, rows)
            dy = np.concatenate([dy, np.swapaxes(ds, 1, 2)], axis=1)
        y[bad] = np.nan
        self.evaluations += p
        return y, dy

    def _kernel_and_derivatives(self, path, theta: np.ndarray, m: int) -> tuple:
        r"""
        The unit-gain pulse response :math:`g = N D^{-1}` of ``path`` over ``m`` grid steps, its
        spectrum at :func:`~fracid_ros.core.haar.convolution_size` ``(m)`` and its parameter derivatives
        (p, k, m),

        .. math::

            \partial_k g = D^{-1} (\partial_k N - g\, \partial_k D)
                = \sum_b c^N_{kb}\, D^{-1} B^N_b - \sum_b c^D_{kb}\, (g D^{-1}) B^D_b - c^I_k\, g D^{-1}

        with the factors of :meth:`PathStructure.operator_rows`: one convolution per shared row
        instead of two per parameter (``fo2``, 5 parameters: 16 transforms instead of 24).  Each
        row's spectrum is taken once; every product is a causal convolution of two length-``m``
        rows, without wrap-around at the transform length.
        """
        n, d, (n_basis, n_coef, d_basis, d_coef, d_unit) = path.operator_rows(theta, m, self.h, derivatives=True)
        nfft = convolution_size(m)
        inv_d_hat = spectrum(series_inverse(d), nfft)                        # (p, f)
        g = convolve_spectra(spectrum(n, nfft), inv_d_hat, nfft, m)         # (p, m)
        g_hat = spectrum(g, nfft)
        g_inv_d = convolve_spectra(g_hat, inv_d_hat, nfft, m)               # g D^-1
        with np.errstate(over='ignore', invalid='ignore'):
            dg = -d_unit[:, :, None] * g_inv_d[:, None, :]
            if n_basis.shape[1]:
                dg += np.einsum('pkb,pbm->pkm', n_coef,
                                convolve_spectra(inv_d_hat[:, None, :], spectrum(n_basis, nfft), nfft, m))
            if d_basis.shape[1]:
                dg -= np.einsum('pkb,pbm->pkm', d_coef,
                                convolve_spectra(spectrum(g_inv_d, nfft)[:, None, :], spectrum(d_basis, nfft), nfft, m))
        return g, g_hat, dg

    def paths_columns_and_derivatives(self, parts) -> list:
        r"""
        :meth:`columns_and_derivatives` of every path at once: a list of ``(y, dy)``, one per path,
        for the paths' parameters ``parts`` (:meth:`split`, each (p, k_j)).

        The paths of one structure (and one delay, free or the same fixed one) share each call:
        their batches are stacked, so the recursion :math:`D^{-1}`
        (:func:`~fracid_ros.core.haar.series_inverse`, some 50 transforms of a few points each)
        and every transform run once for all of them instead of once per path.  With the few
        starts of the global phase on its coarse grid a call's cost is mostly its fixed part
        (measured, 3 paths, 8 starts, 225 blocks: 3.8 ms stacked against 6.2 ms path by path; 1
        start: 2.2 against 4.6 ms).  Stacks are limited to :data:`STACKED_POINTS` transform
        points: beyond that the arrays leave the cache and stacking is slower (8 starts on 1800
        blocks: 39 against 38 ms).  Every row is transformed on its own, so the columns and
        derivatives are the per-path ones to the bit.
        """
        out = [None] * len(self.paths)
        if self._extension:
            # steps before a segment: every path on its own, with its kernel beyond the grid
            return [self.columns_and_derivatives(j, part) for j, part in enumerate(parts)]
        groups: dict = {}
        for j, path in enumerate(self.paths):
            groups.setdefault((path.structure, path.fixed_delay), []).append(j)
        mf = self.m_fine
        nfft = convolution_size(mf)
        p = parts[0].shape[0]
        per_call = max(1, STACKED_POINTS // (nfft * max(1, p)))
        for members in (m[k:k + per_call] for m in groups.values() for k in range(0, len(m), per_call)):
            if len(members) == 1:
                out[members[0]] = self.columns_and_derivatives(members[0], parts[members[0]])
                continue
            path = self.paths[members[0]]
            count = len(members)
            theta = np.concatenate([parts[j] for j in members])                     # (count p, k)
            # as columns_and_derivatives, on the stacked rows
            g, g_hat, dg = self._kernel_and_derivatives(path, theta, mf)
            bad = kernel_diverges(g) | path.unstable(theta)
            u_hat = np.stack([self._input_spectrum(j, nfft) for j in members])            # (count, S, f)
            f = g_hat.shape[-1]
            z = convolve_spectra(u_hat[:, None], g_hat.reshape(count, p, 1, f), nfft, mf)  # (count, p, S, mf)
            dg_hat = spectrum(dg, nfft).reshape(count, p, -1, 1, f)
            dz = convolve_spectra(u_hat[:, None, None], dg_hat, nfft, mf)                 # (count, p, k, S, mf)
            for c, j in enumerate(members):
                rows = slice(c * p, (c + 1) * p)
                y = self._rows(z[c], j)[:, None]
                dy = self._rows(dz[c], j, derivative=True)[:, None]
                if len(self._step_segments):
                    y = np.concatenate([y, self._step_rows(np.cumsum(g[rows], axis=-1))], axis=1)
                    ds = self._step_rows(np.cumsum(dg[rows], axis=-1), derivative=True)
                    dy = np.concatenate([dy, np.swapaxes(ds, 1, 2)], axis=1)
                y[bad[rows]] = np.nan
                self.evaluations += p
                out[j] = (y, dy)
        return out

    def _input_spectrum(self, j: int, nfft: int) -> np.ndarray:
        """The spectrum of path j's input in each segment, (S, nfft/2 + 1): the data's, computed once."""
        if (j, nfft) not in self._input_spectra:
            self._input_spectra[(j, nfft)] = spectrum(self.inputs[:, j], nfft)
        return self._input_spectra[(j, nfft)]

    def linear_fit(self, weighted_columns: np.ndarray) -> tuple:
        """
        Least-squares coefficients of batches of weighted, level-projected columns (p, C, rows).

        Returns ``(coefficients (p, C), weighted residuals (p, rows))``; a batch entry whose
        columns are not finite gets a huge residual.
        """
        a = weighted_columns
        with np.errstate(over='ignore', invalid='ignore'):
            gram = a @ np.swapaxes(a, 1, 2)
            rhs = a @ self.wy
            scale = np.maximum(np.einsum('pii->pi', gram), 1e-300)
            reg = 1e-13 * scale[:, :, None] * np.eye(a.shape[1])
            finite = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
            coef = np.zeros(rhs.shape)
            if finite.any():
                try:
                    coef[finite] = np.linalg.solve(gram[finite] + reg[finite], rhs[finite][:, :, None])[:, :, 0]
                except np.linalg.LinAlgError:
                    coef[finite] = np.stack([np.linalg.lstsq(g, r, rcond=None)[0]
                                             for g, r in zip(gram[finite] + reg[finite], rhs[finite])])
            res = self.wy - np.einsum('pc,pcr->pr', coef, a)
        bad = ~finite | ~np.all(np.isfinite(res), -1)
        res[bad] = 1e6 * (np.abs(self.wy).max() + 1.0)
        coef[bad] = np.nan
        return coef, res

    def weighted(self, r: np.ndarray) -> np.ndarray:
        """Weighted responses with the levels projected out: the regressors of the gains."""
        with np.errstate(over='ignore', invalid='ignore'):
            return self.project(self._filter(self.weights * r))

    def ordered_rows(self) -> list:
        """The sample rows of each segment in time order (index arrays), the noise filter's order."""
        return self._ordered

    def whitened(self, coefficients) -> 'OutputProblem':
        """The same problem with the noise of its sample rows an autoregression (:meth:`_filter`); None: white."""
        return OutputProblem(self.rows, self.inputs, self.h, self.paths, self.static, self.levels, self.steps,
                             coefficients, self.tied, self.leads, self.decays)

    def with_leads(self, leads) -> 'OutputProblem':
        """The same problem with other lead times (s) of its segments' free input steps (:meth:`_step_rows`)."""
        return OutputProblem(self.rows, self.inputs, self.h, self.paths, self.static, self.levels, self.steps,
                             self.whitening, self.tied, leads, self.decays)

    def gains(self, *responses: np.ndarray) -> np.ndarray:
        """Weighted least-squares gains for batches of responses, one batch per path: shape (p, n)."""
        with np.errstate(over='ignore', invalid='ignore'):
            return self._gains([self.weighted(r) for r in responses])

    def _gains(self, weighted: list) -> np.ndarray:
        if len(weighted) == 2:
            a1, a2 = weighted
            g11 = np.sum(a1 * a1, -1)
            g22 = np.sum(a2 * a2, -1)
            g12 = np.sum(a1 * a2, -1)
            b1 = np.sum(a1 * self.wy, -1)
            b2 = np.sum(a2 * self.wy, -1)
            det = g11 * g22 - g12 * g12
            with np.errstate(divide='ignore', invalid='ignore'):
                k1 = (g22 * b1 - g12 * b2) / det
                k2 = (g11 * b2 - g12 * b1) / det
            return np.stack([k1, k2], -1)
        a = np.stack(weighted, axis=1)                         # (p, n, rows)
        gram = a @ np.swapaxes(a, 1, 2)
        rhs = a @ self.wy
        gains = np.full(rhs.shape, np.nan)
        finite = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
        if finite.any():
            with np.errstate(divide='ignore', invalid='ignore'):
                gains[finite] = solve_batch(gram[finite], rhs[finite])
        return gains

    def pair_costs(self, r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
        """Projected cost of every pair (a, b) of path-1 and path-2 candidates, shape (n1, n2)."""
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            return self._pair_costs(self.weighted(r1), self.weighted(r2))

    def _pair_costs(self, a1, a2):
        g11 = np.sum(a1 * a1, -1)[:, None]
        g22 = np.sum(a2 * a2, -1)[None, :]
        g12 = a1 @ a2.T
        b1 = (a1 @ self.wy)[:, None]
        b2 = (a2 @ self.wy)[None, :]
        det = g11 * g22 - g12 * g12
        with np.errstate(divide='ignore', invalid='ignore'):
            explained = (g22 * b1 * b1 - 2 * g12 * b1 * b2 + g11 * b2 * b2) / det
            cost = self.wy @ self.wy - explained
        cost[~np.isfinite(cost) | (det <= 1e-12 * g11 * g22)] = np.inf
        return cost

    def conditional_costs(self, candidates: np.ndarray, fixed: list) -> np.ndarray:
        r"""
        Projected cost of each candidate response of one path, with the other paths' responses fixed.

        ``candidates`` (p, rows): unit-gain responses of the path screened; ``fixed``: the unit-gain
        responses (rows,) of the paths already chosen (any number, each with a free gain).  With
        :math:`F` the fixed paths' weighted columns and :math:`P_F^\perp` the projection on their
        orthogonal complement, a candidate :math:`a` leaves
        :math:`\|P_F^\perp w y\|^2 - (a^T P_F^\perp w y)^2 / \|P_F^\perp a\|^2` (the cost of the
        least-squares fit on all the columns, :math:`a` and :math:`F` together).  Shape (p,);
        ``inf`` where the candidate is not finite or lies in the span of :math:`F`.
        """
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            return self._conditional_costs(self.weighted(candidates), [self.weighted(r) for r in fixed])

    def _conditional_costs(self, weighted: np.ndarray, fixed: list) -> np.ndarray:
        # :meth:`conditional_costs` on weighted, level-projected candidates and fixed columns
        # (the screening weighs each path's candidates once and scores them many times)
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            a = weighted
            wy = self.wy
            if fixed:
                f = np.stack(fixed, axis=1)                                   # (rows, k)
                q, _ = np.linalg.qr(f)
                wy = wy - q @ (q.T @ wy)
                a = a - (a @ q) @ q.T
            energy = np.sum(a * a, -1)
            full = np.sum(weighted ** 2, -1)
            explained = (a @ wy) ** 2 / energy
            cost = wy @ wy - explained
        cost[~np.isfinite(cost) | (energy <= 1e-12 * full)] = np.inf
        return cost

    def coarsened(self, factor: int, free_levels: bool = True) -> 'OutputProblem':
        """
        The same problem on a grid ``factor`` times coarser (for the global phase).

        The held inputs are averaged over ``factor`` grid steps and so are the samples (about what
        a factor-times-coarser record would give); ``free_levels=False`` holds the segments'
        levels (and input levels) at their references.
        """
        # A segment whose inputs before it are unknown keeps its level free, and its free response
        # from that past is held by exponentials of the leads' time constants instead of the
        # model's own steps (which the screening, one column per candidate, cannot project out):
        # held at a reference, that response would be misfit everywhere it lasts.
        unknown = np.array([len(v) > 0 for v in self.leads])
        levels = self.levels if free_levels else self.levels & unknown
        decays = None if free_levels or not unknown.any() else self.leads
        if factor <= 1:
            if free_levels:
                return self
            return OutputProblem(self.rows, self.inputs, self.h, self.paths, self.static, levels,   # no steps
                                 tied=self.tied, decays=decays)
        grid = -(-self.m_fine // factor) * factor
        inputs = np.zeros((self.segments, len(self.paths), grid))
        inputs[:, :, :self.m_fine] = self.inputs
        inputs = inputs.reshape(self.segments, len(self.paths), -1, factor).mean(-1)
        # Each coarse row is the mean of the samples in one coarse grid step, compared with the
        # model at their mean instant (to second order the model's mean over them): averaged
        # data for averaged inputs.  Samples taken one in `factor`
        # would see a relay oscillation that the averaged inputs no longer carry (measured on
        # the TRMS: the yaw fit then lost its basin).
        h_coarse = self.h * factor
        cells = np.floor(self.rows.time / h_coarse + 1e-9).astype(int)
        key = self.rows.segment * (grid // factor + 1) + cells
        used = self.rows.weight > 0
        uniq, inverse = np.unique(key[used], return_inverse=True)
        count = np.bincount(inverse)
        value = np.bincount(inverse, self.rows.value[used]) / count
        weight = np.bincount(inverse, self.rows.weight[used]) / count
        time = np.bincount(inverse, self.rows.time[used]) / count
        seg = uniq // (grid // factor + 1)
        # cells at least half full (a grid finer than the samples holds fewer than `factor` per cell)
        full = count >= max(1, int(count.max()) // 2)
        rows = SampleRows(seg[full], time[full], value[full], weight[full])
        # Each coarse row stands for `factor` rows: scale the static rows alike.
        static = None if self.static is None else (self.static[0], self.static[1],
                                                   self.static[2] / math.sqrt(factor), self.static[3])
        steps = self.steps if free_levels else None
        return OutputProblem(rows, inputs, self.h * factor, self.paths, static, levels, steps, tied=self.tied,
                             leads=self.leads if free_levels else None, decays=decays)

    def emphasised(self, rows: np.ndarray, share: float) -> 'OutputProblem | None':
        """
        The same problem with ``rows`` (indices) weighted up to carry half the criterion's energy,
        or None when they carry ``share`` of it or more already (or nothing).

        Energies are taken about each part's weighted mean (the levels are free).
        """
        w = self.weights[:len(self.rows)]
        mask = np.zeros(len(self.rows), bool)
        mask[rows] = True
        part = (w * self.rows.value)[mask]
        part_energy = float(np.sum((part - part.mean()) ** 2)) if part.size else 0.0
        total = float(self.wy @ self.wy)
        if part_energy <= 0.0 or part_energy >= share * total:
            return None
        boost = math.sqrt(max(total - part_energy, part_energy) / part_energy)
        weight = np.where(mask, self.rows.weight * boost, self.rows.weight)
        rows_up = SampleRows(self.rows.segment, self.rows.time, self.rows.value, weight)
        return OutputProblem(rows_up, self.inputs, self.h, self.paths, self.static, self.levels, self.steps,
                             self.whitening, self.tied, self.leads, self.decays)

    def refined(self, factor: int, inputs: np.ndarray | None = None) -> 'OutputProblem':
        """
        The same problem on a grid ``factor`` times finer, the same rows: the held inputs repeated,
        or ``inputs`` (S, paths, grid factor), the record's held inputs averaged on the finer grid.
        """
        if inputs is None:
            inputs = np.repeat(self.inputs, factor, axis=-1)
        elif inputs.shape != self.inputs.shape[:-1] + (self.inputs.shape[-1] * factor,):
            raise ValueError(f'inputs on a grid {factor} times finer must have the shape '
                             f'{self.inputs.shape[:-1] + (self.inputs.shape[-1] * factor,)}; got {inputs.shape}')
        return OutputProblem(self.rows, inputs, self.h / factor, self.paths, self.static, self.levels, self.steps,
                             self.whitening, self.tied, self.leads, self.decays)

    @staticmethod
    def _check_tied(paths, tied) -> dict:
        tied = {int(j): int(k) for j, k in (tied or {}).items()}
        for j, k in tied.items():
            if not (0 <= j < len(paths) and 0 <= k < len(paths)) or j == k or k in tied:
                raise ValueError(f'tied must map a path to another, untied path of the {len(paths)}; got {tied!r}')
            free = ('delay' in paths[j].names, 'delay' in paths[k].names)
            if free[0] != free[1] or paths[j].fixed_delay != paths[k].fixed_delay:
                raise ValueError(f'paths {j} and {k} are tied by their delay, which both must have free or fixed alike')
        return tied

    def _parameter_slots(self) -> list:
        """For each path, the index in the joint vector of each of its parameters (a tied delay: the leader's)."""
        slots, at = [], 0
        for j, path in enumerate(self.paths):
            own = [n for n in path.names if not (j in self.tied and n == 'delay')]
            index = dict(zip(own, range(at, at + len(own))))
            at += len(own)
            slots.append(index)
        out = []
        for j, path in enumerate(self.paths):
            leader = self.tied.get(j)
            out.append(np.array([slots[leader]['delay'] if leader is not None and n == 'delay' else slots[j][n]
                                 for n in path.names], dtype=int))
        return out

    def slots(self, j: int) -> np.ndarray:
        """Where each parameter of path j sits in the joint vector (a tied delay: in its leader's part)."""
        return self._slots[j]

    def own_names(self, j: int) -> tuple:
        """The names of path j's parameters that the joint vector holds in its part (a tied delay is not)."""
        return tuple(n for n in self.paths[j].names if not (j in self.tied and n == 'delay'))

    @property
    def size(self) -> int:
        """Length of the joint parameter vector."""
        return int(self.offsets[-1])

    @property
    def offsets(self) -> np.ndarray:
        """Where each path's own parameters start in the joint vector (n + 1 entries, the last its size)."""
        return np.concatenate([[0], np.cumsum([len(self.own_names(j)) for j in range(len(self.paths))])])

    def split(self, x: np.ndarray) -> tuple:
        """The joint parameters ``x`` (..., size) as the n paths' full parameter vectors (a tied delay repeated)."""
        return tuple(x[..., self._slots[j]] for j in range(len(self.paths)))

    def join(self, parts) -> np.ndarray:
        """The joint vector of the paths' full parameter vectors (inverse of :meth:`split`; tied delays once)."""
        parts = [np.asarray(p, dtype=float) for p in parts]
        lead = np.broadcast_shapes(*[p.shape[:-1] for p in parts])
        x = np.empty(lead + (self.size,))
        order = sorted(range(len(self.paths)), key=lambda j: j not in self.tied)
        for j in order:                                   # the leaders' delays written last
            x[..., self._slots[j]] = parts[j]
        return x

    def scatter(self, local: np.ndarray, j: int, out: np.ndarray) -> None:
        """Add path j's parameter derivatives ``local`` (..., size_j, R) into ``out`` (..., size, R) in place."""
        out[..., self._slots[j], :] += local

    def residuals_of(self, *responses: np.ndarray) -> np.ndarray:
        """Weighted residuals of batches of responses (one per path), the gains and levels projected out."""
        weighted = [self.weighted(r) for r in responses]
        with np.errstate(over='ignore', invalid='ignore'):
            k = self._gains(weighted)
            res = self.wy
            for j, a in enumerate(weighted):
                res = res - k[:, j:j + 1] * a
        res[~np.all(np.isfinite(res), -1)] = 1e6 * (np.abs(self.wy).max() + 1.0)
        return res

    def cost(self, x: np.ndarray) -> float:
        """Projected cost (squared weighted residual, gains and levels projected out) at the joint parameters ``x``."""
        responses = [self.responses(j, part) for j, part in enumerate(self.split(np.atleast_2d(x)))]
        if len(responses) == 2:
            return float(self.pair_costs(*responses)[0, 0])
        res = self.residuals_of(*responses)[0]
        return float(res @ res)

    def feasible(self, x: np.ndarray) -> np.ndarray:
        """Parameters of every path made feasible (:meth:`PathStructure.feasible`)."""
        return self.join([p.feasible(part) for p, part in zip(self.paths, self.split(x))])

    def lower(self) -> np.ndarray:
        return self.join([p.lower for p in self.paths])

    def upper(self) -> np.ndarray:
        return self.join([p.upper for p in self.paths])

    def names(self) -> tuple:
        """The joint vector's parameter names, path by path."""
        return tuple(n for j in range(len(self.paths)) for n in self.own_names(j))


#: transform points (stacked rows times their length) up to which paths share a call of
#: :meth:`OutputProblem.paths_columns_and_derivatives`
STACKED_POINTS = 24000


def solve_batch(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve a batch of small systems (p, k, k) x = (p, k); least squares where one is singular."""
    try:
        return np.linalg.solve(gram, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(g, r, rcond=None)[0] for g, r in zip(gram, rhs)])


def criterion_weights(segment: np.ndarray, criterion: str) -> np.ndarray:
    """
    Residual weights of eq. 34 (``iste``: k), ISE (1) or ITSE (sqrt k), k counting each
    segment's rows, 1 at its last.
    """
    w = np.ones(len(segment))
    if criterion == 'ise':
        return w
    for s in np.unique(segment):
        members = np.flatnonzero(segment == s)
        k = np.arange(1, len(members) + 1, dtype=float) / len(members)
        w[members] = k if criterion == 'iste' else np.sqrt(k)
    return w
