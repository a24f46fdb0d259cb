r"""
What the data say about a fit: residual statistics, parameter covariance, frequency-domain bands.

* **Covariance.**  The output-error estimate :math:`\hat\theta` of one output (both gains, both
  paths' nonlinear parameters) has the sandwich covariance
  :math:`C = B^{-1} S B^{-1}`, :math:`B = A^T A`, with :math:`A` the weighted Jacobian of the
  model output (the segments' levels projected out) and :math:`S` the long-run covariance of
  the scores :math:`A_k \rho_k` (Newey and West 1987, Bartlett weights over a bandwidth read
  off the residuals' autocorrelation).  White measurement noise fed back through the loops
  leaves the direct output-error estimate consistent (the model's output at a block depends on
  inputs up to the block before it, and these on past noise only); the residuals are still
  correlated from one block to the next (blocks average interpolated samples, rigs add coloured
  noise), which the long-run covariance accounts for and the textbook :math:`\sigma^2 B^{-1}`
  does not.  The method's own precision is added as a systematic error: every parameter change
  whose effect on the fitted output stays within the evaluation grid's own error (estimated by
  evaluating the model on a grid twice as coarse, :func:`discretisation_error`, and at least
  :data:`RESIDUAL_FLOOR` of the signal, RMS over the rows) is as good as the fit,
  :math:`C \mathrel{+}= n\,\epsilon^2 B^{-1}`; on a record without measurable noise the
  fit's own residual is systematic too and takes that place when larger.  On a noise-free
  record the residual is discretisation, correlated from block to block and not averaged away;
  without this a record that hardly determines a static gain (measured: a fractional lag of
  order 0.5 whose creep the window does not see, 16 % off) was called certain to 1 %.
* **Bands.**  Each element's frequency response :math:`G(j\omega; K, \theta)` is linearised in
  its parameters, :math:`\mathrm{Cov}[\Re G, \Im G] = J C_{path} J^T`, and the 95 % band is the
  disc of radius :math:`\sqrt{\chi^2_{2,0.95}\,\lambda_{max}}` around the model.
* **Residual tests.**  Ljung-Box on the relay window; the fit against the record's own noise
  floor (median absolute second difference of the samples).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtri

from fracid_ros.core.metrics import phase_crossover
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.solver import fd_steps

WHITENESS_LAGS = 20
EXACT_FIT_PERCENT = 99.99            # a fit this close leaves nothing for a richer structure
RESIDUAL_FLOOR = 1e-4                # of the relay window's RMS deviation: the least systematic error assumed
NOISE_DIFFERENCE_ORDER = 4           # of the divided differences that estimate white noise (noise_floor)
NOISE_FREE = 1e-3                    # white noise below this fraction of the signal: a noise-free record
NOISE_FILTER_TAPS = 9                # of the samples' own annihilating filter (noise_floor)
OSCILLATION_SHARE = 0.5              # that filter's estimate replaces the differences' below this share of it
BAND_PROBABILITY = 0.95
BAND_POINTS = 48                     # frequencies of a band in the result


def ljung_box(residual: np.ndarray, first_lag: int) -> tuple[float, float]:
    r"""
    Ljung-Box statistic of a residual and its 99 % limit for white noise.

    :math:`Q = N (N + 2) \sum_k \hat\rho_k^2 / (N - k)` over :data:`WHITENESS_LAGS` lags from
    ``first_lag``.
    """
    e = residual - residual.mean()
    n = len(e)
    lags = np.arange(first_lag, first_lag + WHITENESS_LAGS)
    lags = lags[lags < n // 2]
    denom = float(e @ e)
    if denom == 0 or lags.size == 0:
        return 0.0, math.inf
    rho = np.array([float(e[k:] @ e[:-k]) / denom for k in lags])
    q = float(n * (n + 2) * np.sum(rho ** 2 / (n - lags)))
    return q, float(chdtri(lags.size, 0.01))


def autocorrelation(e: np.ndarray, lags: int) -> np.ndarray:
    """Sample autocorrelation of ``e`` at lags 0..lags (by FFT)."""
    e = e - e.mean()
    n = len(e)
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(e, size)
    acov = np.fft.irfft(f * np.conj(f), size)[:lags + 1]
    return acov / acov[0] if acov[0] > 0 else np.zeros(lags + 1)


def bandwidth(e: np.ndarray) -> tuple[int, float]:
    """
    Bartlett bandwidth for the long-run covariance, and the effective number of independent rows.

    The bandwidth is twice the first lag at which the residual's autocorrelation falls below 0.1
    (at least 1, at most a tenth of the rows); :math:`n_{eff} = n / (1 + 2 \\sum_l (1 - l/(L+1))
    \\rho_l)`.
    """
    n = len(e)
    top = max(1, n // 10)
    acf = autocorrelation(e, top)
    small = np.flatnonzero(np.abs(acf[1:]) < 0.1)
    first = int(small[0]) + 1 if small.size else top
    lags = int(min(top, max(1, 2 * first)))
    weights = 1.0 - np.arange(1, lags + 1) / (lags + 1.0)
    inflation = 1.0 + 2.0 * float(np.sum(weights * acf[1:lags + 1]))
    return lags, float(n / min(max(inflation, 1.0), 50.0))


def long_run_covariance(scores: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West estimate of :math:`\\sum_l \\mathrm{E}[s_k s_{k+l}^T]` from rows ``scores`` (n, p)."""
    s = scores
    out = s.T @ s
    for lag in range(1, lags + 1):
        w = 1.0 - lag / (lags + 1.0)
        g = s[lag:].T @ s[:-lag]
        out += w * (g + g.T)
    return out


def noise_floor(record_y: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    r"""
    Standard deviation of white measurement noise on the samples, per output, from the data alone.

    The median absolute k-th divided difference (:data:`NOISE_DIFFERENCE_ORDER`) on the actual
    stamps, scaled to unit norm: over k + 1 consecutive samples the weights
    :math:`w_j = 1 / \prod_{m \ne j} (t_j - t_m)` annihilate every polynomial of degree below k,
    so a smooth response contributes :math:`O(h^k y^{(k)})`, and divided by :math:`\|w\|`
    white noise of any stamps gives :math:`\sigma` (the median of its absolute value
    :math:`0.6745 \sigma`).  On uniform stamps the weights are the binomial ones,
    :math:`(1, -4, 6, -4, 1) / \sqrt{70}` for k = 4.

    Why k = 4 and the stamps: the second difference (k = 2) took the oscillation of noise-free
    records for noise (a sine at 40 samples a period: 1 % of its RMS, with k = 4 0.01 %;
    measured on noise-free corpus records: 0.35-0.78 % of the window's RMS, with k = 4
    0.01-0.04 %; on white noise at 20 and 30 dB, 17 of 20 outputs within 10 % of the true
    level against 16 with k = 2, the worst 31 % high against 50 %), and on
    stamps jittering by 20 % the plain difference of the samples leaves a first-order term
    :math:`(h_1 - h_2) \dot y` (0.80 % where the uniform twin of the record gave 0.23 %).

    A loop that oscillates at a few samples a period (a relay whose limit cycle the sampling
    sets) passes the differences almost whole.  Where they put the noise at
    :data:`NOISE_FREE` of the signal or more, the samples' own annihilating filter is taken too:
    the eigenvector :math:`w` of the smallest eigenvalue of the lagged samples' Gram matrix
    (:data:`NOISE_FILTER_TAPS` taps), which annihilates any sum of fewer exponentials and
    sinusoids than its taps (Pisarenko 1973), and the median of :math:`|w \cdot y|` (the relay's
    switches are a few rows of many).  It replaces the differences' estimate where it is below
    :data:`OSCILLATION_SHARE` of it: on white noise the two agree to 10-25 % (the filter, fitted
    to the noise, reads it a little low), on a noise-free corpus record oscillating at 4 samples
    a period the differences read 70 % of the relay window's RMS as noise and the filter 4e-7; on
    corpus records at 20 dB that oscillate so, the differences read 4 to 33 times the noise and
    the filter 0.7 to 5 times it.
    """
    y = np.asarray(record_y, dtype=float)
    floor = _differences_floor(y, t)
    rms = np.std(y, axis=0) if len(y) else np.zeros(y.shape[1])
    taps = NOISE_FILTER_TAPS
    for c in np.flatnonzero(floor >= NOISE_FREE * rms):
        if len(y) < 4 * taps:
            break
        lagged = np.lib.stride_tricks.sliding_window_view(y[:, c] - y[:, c].mean(), taps)
        _, vectors = np.linalg.eigh(lagged.T @ lagged)
        own = float(np.median(np.abs(lagged @ vectors[:, 0]))) / 0.6745
        if own < OSCILLATION_SHARE * floor[c]:
            floor[c] = own
    return floor


def _differences_floor(y: np.ndarray, t: np.ndarray | None) -> np.ndarray:
    """The noise's standard deviation per output from the k-th divided differences (:func:`noise_floor`)."""
    k = NOISE_DIFFERENCE_ORDER
    n = len(y) - k
    if n < 1:
        return np.zeros(y.shape[1])
    if t is None:
        t = np.arange(len(y), dtype=float)
    else:
        t = np.asarray(t, dtype=float)
        t = (t - t[0]) * ((len(t) - 1) / (t[-1] - t[0]))        # in mean sample periods
    windows = np.arange(n)[:, None] + np.arange(k + 1)[None, :]
    tw = t[windows]
    gaps = tw[:, :, None] - tw[:, None, :]
    gaps[:, np.arange(k + 1), np.arange(k + 1)] = 1.0
    w = 1.0 / np.prod(gaps, axis=2)
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    z = np.einsum('nj,njc->nc', w, y[windows])
    return np.median(np.abs(z), axis=0) / 0.6745


def noise_autoregression(residuals: list, max_order: int) -> dict:
    r"""
    An autoregression :math:`A(q) v_k = e_k` of the residuals, chosen by BIC up to ``max_order``.

    ``residuals`` is a list of 1-D residual sequences (one per segment, in time order), each
    taken about its mean; the lags never cross from one to the next.  Least squares on the lagged rows of all of them;
    an order whose :math:`A` has a root on or outside the unit circle is skipped.  Returns
    ``order`` (0: white), ``coefficients`` :math:`(a_1, \dots, a_p)`, ``variance`` (of
    :math:`e`), ``residual_variance`` (of :math:`v`) and ``peak`` (the largest spectral density
    :math:`\sigma_e^2 / |A(e^{j\omega})|^2`, the noise power per row at its strongest frequency).
    """
    # each about its own mean (a segment's level is free in the fit)
    parts = [np.asarray(r, dtype=float) - np.mean(r) for r in residuals if len(r) > max_order + 1]
    n_total = sum(len(r) - max_order for r in parts)
    best = {'order': 0, 'coefficients': np.zeros(0)}
    if not parts or n_total < 10 * (max_order + 1):
        return {**best, 'variance': 0.0, 'residual_variance': 0.0, 'peak': 0.0}
    target = np.concatenate([r[max_order:] for r in parts])
    lagged = np.column_stack([np.concatenate([r[max_order - lag:len(r) - lag] for r in parts])
                              for lag in range(1, max_order + 1)])
    v0 = float(target @ target / len(target))
    best.update(variance=v0, bic=len(target) * math.log(max(v0, 1e-300)))
    for order in range(1, max_order + 1):
        a, *_ = np.linalg.lstsq(lagged[:, :order], target, rcond=None)
        e = target - lagged[:, :order] @ a
        var = float(e @ e / len(target))
        if np.any(np.abs(np.roots(np.concatenate([[1.0], -a]))) >= 1.0):
            continue
        bic = len(target) * math.log(max(var, 1e-300)) + order * math.log(len(target))
        if bic < best['bic']:
            best = {'order': order, 'coefficients': a, 'variance': var, 'bic': bic}
    w = np.linspace(0.0, math.pi, 512)
    a_w = 1.0 - np.exp(-1j * np.outer(w, np.arange(1, best['order'] + 1))) @ best['coefficients']
    peak = float(best['variance'] / np.min(np.abs(a_w) ** 2)) if best['order'] else best['variance']
    return {'order': best['order'], 'coefficients': best['coefficients'], 'variance': best['variance'],
            'residual_variance': v0, 'peak': peak}


def _two_sided_jacobian(fun, x: np.ndarray, steps: np.ndarray, lower, upper) -> np.ndarray:
    """
    Central differences evaluated as one batch; one-sided where a side leaves the box or the
    model's stable region (an optimum on the edge of stability is common for a lightly damped
    resonance), zero where neither side is usable.
    """
    n = len(x)
    xs = np.repeat(x[None, :], 2 * n, axis=0)
    xs[np.arange(n), np.arange(n)] += steps
    xs[n + np.arange(n), np.arange(n)] -= steps
    f = fun(np.vstack([x[None], np.clip(xs, lower, upper)]))
    f0, up, down = f[0], f[1:n + 1], f[n + 1:]
    up_ok = np.all(np.isfinite(up), -1) & (x + steps <= upper)
    down_ok = np.all(np.isfinite(down), -1) & (x - steps >= lower)
    jac = np.zeros((n, f0.size))
    both = up_ok & down_ok
    jac[both] = (up[both] - down[both]) / (2 * steps[both, None])
    only_up = up_ok & ~down_ok
    jac[only_up] = (up[only_up] - f0) / steps[only_up, None]
    only_down = down_ok & ~up_ok
    jac[only_down] = (f0 - down[only_down]) / steps[only_down, None]
    return jac.T


def output_statistics(problem: OutputProblem, x: np.ndarray, output_index: int, relay_rows: np.ndarray) -> dict:
    """Gains, levels, fitted response, long-run covariance, conditioning and residual tests at the optimum."""
    thetas = problem.split(x)
    n_paths = len(thetas)
    # per path (q, rows): its gain column, then its input-level columns
    cols = [problem.columns(j, theta)[0] for j, theta in enumerate(thetas)]
    q = cols[0].shape[0]
    coef, _ = problem.linear_fit(problem.weighted(np.concatenate(cols)[None]))
    coef = coef[0]
    per_path = [coef[j * q:(j + 1) * q] for j in range(n_paths)]
    k = np.array([c[0] for c in per_path])
    linear = per_path[0] @ cols[0]
    for c, a in zip(per_path[1:], cols[1:]):
        linear = linear + c @ a
    raw = problem.target - linear
    levels = problem.levels_of(raw)
    level_rows = problem.level_column() @ np.nan_to_num(levels)
    yhat = linear + level_rows
    w = problem.weights
    mask = w > 0
    resid_all = problem.target - yhat
    resid = resid_all[mask]
    # Jacobian of yhat in (K1, theta1, c1, ..., Kn, thetan, cn), the linear coefficients free again.
    steps = fd_steps(problem)
    offsets = problem.offsets

    def yhat_batch(xs):
        parts = problem.split(xs)
        out = np.einsum('c,pcr->pr', per_path[0], problem.columns(0, parts[0]))
        for j in range(1, n_paths):
            out = out + np.einsum('c,pcr->pr', per_path[j], problem.columns(j, parts[j]))
        return out

    jac_theta = _two_sided_jacobian(yhat_batch, x, steps, problem.lower(), problem.upper())
    jac = np.column_stack([block for j in range(n_paths)
                           for block in (cols[j][0], jac_theta[:, offsets[j]:offsets[j + 1]], cols[j][1:].T)])
    # the criterion's rows: weighted, through the noise model's inverse if it has one, levels out
    a = problem.weighted(jac.T.copy()).T[mask]
    rho_all = problem.weighted(resid_all)
    rho = rho_all[mask]
    relay_mask = mask[relay_rows]
    relay_resid = resid_all[relay_rows][relay_mask]
    # the long-run covariance spans the correlation left in the criterion's residuals
    lags, n_eff = bandwidth(relay_resid if problem.whitening is None else rho_all[relay_rows][relay_mask])
    y_relay = problem.target[relay_rows][relay_mask]
    rms_relay = float(np.sqrt(np.mean((y_relay - y_relay.mean()) ** 2))) if y_relay.size else 0.0
    scale = np.maximum(np.linalg.norm(a, axis=0), 1e-300)
    try:
        cond = float(np.linalg.cond(a / scale)) if np.all(np.isfinite(a)) else math.inf
    except np.linalg.LinAlgError:
        cond = math.inf
    grid_error = discretisation_error(problem, x, k)
    precision = max(RESIDUAL_FLOOR * rms_relay, grid_error)
    floor = precision
    relay_rms = float(np.sqrt(np.mean(relay_resid ** 2))) if relay_resid.size else 0.0
    white = (float(noise_floor(y_relay[:, None], problem.rows.time[relay_rows][relay_mask])[0])
             if y_relay.size > 3 else 0.0)
    if white < NOISE_FREE * rms_relay:
        # A record without measurable noise: what the model leaves is systematic (a structure
        # that does not hold exactly, a process not quite at rest), not averaged away.
        floor = max(floor, relay_rms)
    try:
        b_inv = _normal_inverse(a, scale)
        # Residuals within the evaluation's precision (an exact fit) are its rounding: their
        # long-run covariance, through the directions an unknown past leaves nearly undetermined
        # (b_inv up to 1e26 there), moved a static gain's standard error between 1 and 5 % from
        # one rounding of the same fit to another.  The precision floor stands for them.
        cov = a.shape[0] * floor ** 2 * b_inv
        if relay_rms > precision:
            cov = cov + b_inv @ long_run_covariance(a * rho[:, None], lags) @ b_inv
        if not np.all(np.isfinite(cov)):
            raise np.linalg.LinAlgError
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        cov = np.full((jac.shape[1], jac.shape[1]), np.inf)
        se = np.full(jac.shape[1], np.inf)
    # Separation of the paths is a property of the relay excitation: judged on the relay
    # window, centred (what separates the paths is how their responses move there, not the
    # levels the setpoint steps left them at).  With n paths the pair that is the most nearly
    # collinear is reported.
    centred = []
    for j in range(n_paths):
        wr = (w * cols[j][0])[relay_rows][relay_mask]
        centred.append(wr - wr.mean())
    path_corr, path_pair = 0.0, (0, 0)
    for j in range(n_paths):
        for m in range(j + 1, n_paths):
            denom = np.linalg.norm(centred[j]) * np.linalg.norm(centred[m])
            corr = float(centred[j] @ centred[m] / denom) if denom > 0 else 1.0
            if abs(corr) > abs(path_corr) or (j, m) == (0, 1):
                path_corr, path_pair = corr, (j, m)
    # the gain of path j is the first of its 1 + size_j + (q - 1) columns
    starts = gain_columns(problem, q)
    se_k = tuple(se[s] for s in starts)
    gain_rel = tuple(float(s / abs(kk)) if kk != 0 else math.inf for s, kk in zip(se_k, k))
    y_dev = problem.target[mask]
    spread = np.linalg.norm(y_dev - y_dev.mean())
    fit_percent = float(100.0 * (1.0 - np.linalg.norm(resid) / spread)) if spread > 0 else 0.0
    relay_spread = np.linalg.norm(y_relay - y_relay.mean())
    relay_fit = float(100.0 * (1.0 - np.linalg.norm(relay_resid) / relay_spread)) if relay_spread > 0 else 0.0
    e_t = float(np.mean(relay_resid ** 2))                 # eq. 35 on the relay window
    sse = float(resid @ resid)
    cost = float(rho @ rho)
    lb_q, lb_limit = ljung_box(relay_resid, first_lag=1)
    names = []
    for j in range(n_paths):
        prefix = path_label(problem, output_index, j)
        names += [f'{prefix}.gain'] + [f'{prefix}.{n}' for n in problem.own_names(j)] \
            + [f'{prefix}.{name}' for name in problem.step_names()]
    return {
        'gains': k, 'levels': levels, 'yhat': yhat, 'se': dict(zip(names, map(float, se))), 'cov': cov,
        'cond': cond, 'path_corr': path_corr, 'path_pair': path_pair, 'gain_rel': gain_rel, 'fit_percent': fit_percent,
        'relay_fit_percent': relay_fit, 'relay_rms': float(np.sqrt(np.mean(relay_resid ** 2))),
        'relay_signal_rms': rms_relay, 'e_t': e_t, 'cost': cost, 'sse': sse, 'params': thetas,
        'jac_names': names, 'whiteness': (lb_q, lb_limit), 'n_eff': n_eff, 'bandwidth': lags,
        'relay_cost': float(np.sum((w[relay_rows][relay_mask] * relay_resid) ** 2)),
        'relay_rows_used': int(relay_mask.sum()), 'precision': precision, 'grid_error': grid_error,
        'systematic': floor, 'columns': q,
        'input_levels': tuple(c[1:] for c in per_path),
    }


def _normal_inverse(a: np.ndarray, scale: np.ndarray) -> np.ndarray:
    r"""
    :math:`(A^T A)^{-1}` from the singular values of :math:`A` with its columns scaled to unit norm.

    Inverting :math:`A^T A` itself squares the condition number: a record whose unknown past
    leaves some input-step heights nearly undetermined has :math:`\kappa(A) \approx 10^{13}`, so
    :math:`\kappa(A^T A)` is beyond double precision (measured on the G1 record logged from the
    setpoint step, two roundings of the same exact fit: the gain's entry of the inverse 330 and
    535, and some diagonal entries negative; from the singular values 401 and 400).  From
    :math:`A D^{-1} = U S V^T`, :math:`(A^T A)^{-1} = D^{-1} V S^{-2} V^T D^{-1}`, each direction
    accurate to the rounding of :math:`A` itself.  Raises ``LinAlgError`` where a column is a
    combination of the others.
    """
    if not np.all(np.isfinite(a)):
        raise np.linalg.LinAlgError('non-finite Jacobian')
    _, s, vt = np.linalg.svd(a / scale, full_matrices=False)
    if s.size == 0 or not s[-1] > 0:
        raise np.linalg.LinAlgError('singular Jacobian')
    v = vt.T / s                                    # V S^-1
    return (v @ v.T) / np.outer(scale, scale)


def gain_columns(problem: OutputProblem, q: int) -> np.ndarray:
    """
    Where each path's gain sits among the covariance's columns (path by path: its gain, its own
    parameters, its q - 1 input levels).
    """
    sizes = [1 + len(problem.own_names(j)) + q - 1 for j in range(len(problem.paths))]
    return np.concatenate([[0], np.cumsum(sizes)])[:-1].astype(int)


def path_label(problem: OutputProblem, output_index: int, j: int) -> str:
    """
    ``g{i}{j}`` of path j; the second part of a pair (a path tied to its element's first)
    ``g{i}{j}.lag2`` (a single pole) or ``g{i}{j}.mode2`` (a double pole).
    """
    leader = problem.tied.get(j)
    if leader is None:
        return f'g{output_index + 1}{j + 1}'
    part = 'mode2' if problem.paths[j].structure == 'fo2' else 'lag2'
    return f'g{output_index + 1}{leader + 1}.{part}'


def discretisation_error(problem: OutputProblem, x: np.ndarray, gains: np.ndarray,
                         fine: OutputProblem | None = None) -> float:
    """
    RMS error of the model's samples that the evaluation grid itself causes, estimated at ``x``.

    The same model on a grid twice as fine (``fine``; by default the held inputs exactly as
    before) differs from it by about :math:`1 - 2^{-p}` of the grid's own error, with the
    scheme's order :math:`p` between 1 and 2 for fractional orders: the difference is the estimate.
    """
    thetas = problem.split(x)
    fine = problem.refined(2) if fine is None else fine
    n = len(problem.rows)
    here = gains[0] * problem.responses(0, thetas[0])[0][:n]
    finer = gains[0] * fine.responses(0, thetas[0])[0][:n]
    for j in range(1, len(thetas)):
        here = here + gains[j] * problem.responses(j, thetas[j])[0][:n]
        finer = finer + gains[j] * fine.responses(j, thetas[j])[0][:n]
    diff = (here - finer)[problem.weights[:n] > 0]
    return float(np.sqrt(np.mean(diff ** 2))) if diff.size and np.all(np.isfinite(diff)) else 0.0


def band_frequencies(model, block_width: float, points: int = BAND_POINTS) -> tuple[np.ndarray, float]:
    """
    The frequencies a band covers, and the upper one w_c of the verdict.

    w_c is the model's phase crossover (where a relay experiment excites it), else the frequency
    where its gain has fallen to a tenth; never above half the Nyquist frequency of the blocks.
    """
    nyquist_half = 0.5 * math.pi / block_width
    try:
        wc = phase_crossover(model, w_max=10 * nyquist_half)
    except ValueError:
        w = np.logspace(-6, math.log10(nyquist_half), 2000)
        mag = np.abs(model.frequency_response(w))
        below = np.flatnonzero(mag <= 0.1 * abs(model.static_gain()))
        wc = float(w[below[0]]) if below.size else nyquist_half
    wc = min(wc, nyquist_half)
    w = np.concatenate([[0.0], wc * np.logspace(-3, 0, points - 1)])
    return w, wc


def band_radius_of(model_of, values: np.ndarray, cov: np.ndarray, w: np.ndarray, lower=None, upper=None) -> np.ndarray:
    """
    95 % radius at ``w`` of the frequency response of ``model_of(values)`` from the covariance of ``values``.

    The linearised band of :func:`band_radius` for any parametrisation (a lag pair: both gains
    and both lags' parameters), the derivatives by forward differences.
    """
    w = np.asarray(w, dtype=float)
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(cov)):
        return np.full(w.shape, np.inf)
    upper = np.full(values.shape, np.inf) if upper is None else np.asarray(upper, dtype=float)
    base = model_of(values).frequency_response(w)
    cols = []
    for i in range(values.size):
        step = 1e-6 * max(1.0, abs(values[i]))
        hi = values.copy()
        hi[i] += step
        if hi[i] > upper[i]:
            hi[i] -= 2 * step
            step = -step
        cols.append((model_of(hi).frequency_response(w) - base) / step)
    return _radius(np.stack(cols, axis=-1), cov)


def _radius(jac: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """95 % radius of a complex response with Jacobian ``jac`` (nw, k) in parameters of covariance ``cov``."""
    re, im = jac.real, jac.imag
    c_rr = np.einsum('wi,ij,wj->w', re, cov, re)
    c_ii = np.einsum('wi,ij,wj->w', im, cov, im)
    c_ri = np.einsum('wi,ij,wj->w', re, cov, im)
    lam = 0.5 * (c_rr + c_ii) + np.sqrt(0.25 * (c_rr - c_ii) ** 2 + c_ri ** 2)
    return np.sqrt(chdtri(2, 1.0 - BAND_PROBABILITY) * np.clip(lam, 0, None))


def band_radius(path, gain: float, theta: np.ndarray, cov: np.ndarray, w: np.ndarray) -> np.ndarray:
    """95 % radius of the frequency response of one path at ``w`` from its (gain, theta) covariance."""
    w = np.asarray(w, dtype=float)
    if not np.all(np.isfinite(cov)):
        return np.full(w.shape, np.inf)
    base = path.model(1.0, theta).frequency_response(w)
    cols = [base]                                            # d G / d K
    for i, name in enumerate(path.names):
        step = 1e-6 * max(1.0, abs(theta[i])) if name != 'delay' else 1e-6 * max(1e-3, abs(theta[i]) + 1e-3)
        hi = np.array(theta, dtype=float)
        hi[i] += step
        if hi[i] > path.upper[i]:
            hi[i] -= 2 * step
            step = -step
        cols.append(gain * (path.model(1.0, hi).frequency_response(w) - base) / step)
    return _radius(np.stack(cols, axis=-1), cov)              # (nw, 1 + n)
