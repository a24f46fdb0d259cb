"""
The global strategy and the local least-squares fit of one output (paper, fact 4 of the reference).

A single deterministic start misses the global minimum (measured: 2 to 4 of 15 starts reach it
on G1), so each output is fitted by:

1. a scrambled Sobol sample of each path's nonlinear parameters, every pair of candidates
   scored at once by its projected cost through Gram matrices (N x N pairs for 2N responses);
2. batched Levenberg-Marquardt from the best distinct pairs (and any seeds) on a coarse grid;
3. each path re-screened against the other's refined response (the weak cross path into an
   output is found there);
4. refinement at full resolution from the best coarse solutions and, unchanged, the seeds;
5. where the coarse grid misleads (it sees more misfit at the solution than the full grid),
   1-4 again on a finer one; where a fit of the whole record has a relay window that its
   transient swamps, 1-4 also with the window weighted up, as a seed;
6. for the structure chosen, basin hopping around its solution (:func:`hop_basins`) when its
   fit leaves more of the relay window unexplained than the record's noise.

Deterministic for a given seed.
"""

from __future__ import annotations

import itertools
import math
from typing import Callable

import numpy as np

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.problem import solve_batch


def fd_steps(problem: OutputProblem) -> np.ndarray:
    names = problem.names()
    return np.array([problem.h * 1e-3 if n == 'delay' else 1e-6 for n in names])


def batched_jacobian(fun: Callable, x: np.ndarray, steps: np.ndarray, lower, upper) -> tuple:
    """Forward differences evaluated as one batch (step reversed at an upper bound)."""
    n = len(x)
    dx = np.where(x + steps > upper, -steps, steps)
    xs = np.repeat(x[None, :], n + 1, axis=0)
    xs[1:][np.arange(n), np.arange(n)] += dx
    f = fun(xs)
    return f[0], (f[1:] - f[0]).T / dx


def _residuals_and_jacobian(problem: OutputProblem, x: np.ndarray) -> tuple:
    r"""
    Projected residuals at a batch of points and their variable-projection Jacobians.

    With the weighted linear columns :math:`A = Q W [a_1 \dots a_C]` (each path's gain column
    and input-level columns; :math:`Q` removes the segments' levels,
    :meth:`OutputProblem.project`) and coefficients :math:`k = A^+ Q W y`, the residual is
    :math:`\rho = P^\perp Q W y`, :math:`P^\perp = I - A A^+`, and Kaufman's Jacobian is
    :math:`\partial\rho/\partial\theta_i = -P^\perp Q W \sum_c (\partial a_c/\partial\theta_i) k_c`
    over the columns of the path that :math:`\theta_i` belongs to, built from the exact derivatives.

    The paths are evaluated together (:meth:`OutputProblem.paths_columns_and_derivatives`: the
    same numbers, to the bit, with fewer calls).
    """
    evaluated = problem.paths_columns_and_derivatives(problem.split(x))
    q = evaluated[0][0].shape[1]
    with np.errstate(over='ignore', invalid='ignore'):
        a = problem.weighted(np.concatenate([c for c, _ in evaluated], axis=1))            # (s, C, R)
        k, res = problem.linear_fit(a)
        kk = np.nan_to_num(k)
        local = [np.einsum('sc,sckr->skr', kk[:, j * q:(j + 1) * q], d) for j, (_, d) in enumerate(evaluated)]
        if problem.tied:
            # a tied delay moves both its paths' columns: their derivatives add in the leader's slot
            joint = np.zeros(local[0].shape[:1] + (problem.size,) + local[0].shape[2:])
            for j, block in enumerate(local):
                problem.scatter(block, j, joint)
        else:
            joint = np.concatenate(local, axis=1)
        cols = -problem.weighted(joint)                                                   # (s, n, R)
        gram = a @ np.swapaxes(a, 1, 2)
        reg = 1e-13 * np.maximum(np.einsum('sii->si', gram), 1e-300)[:, :, None] * np.eye(a.shape[1])
        rhs = a @ np.swapaxes(cols, 1, 2)
        good = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=(1, 2))
        coef = np.zeros(rhs.shape)
        if good.any():
            coef[good] = _solve_batch_matrix(gram[good] + reg[good], rhs[good])   # (s, C, n)
        jac = cols - np.swapaxes(coef, 1, 2) @ a
    bad = ~np.all(np.isfinite(jac), axis=(1, 2))
    jac[bad] = 0.0
    return res, jac


def _residuals(problem: OutputProblem, x: np.ndarray) -> np.ndarray:
    """
    The projected residuals of :func:`_residuals_and_jacobian` alone, to the bit: a trial step's
    cost, for which the derivatives (three quarters of an evaluation on a long grid) are not needed.
    """
    parts = problem.split(x)
    with np.errstate(over='ignore', invalid='ignore'):
        a = problem.weighted(np.concatenate([problem.columns(j, part) for j, part in enumerate(parts)], axis=1))
        return problem.linear_fit(a)[1]


def _solve_batch_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a batch of small systems with several right-hand sides; least squares where singular."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(ak, bk, rcond=None)[0] for ak, bk in zip(a, b)])


def batched_levenberg_marquardt(problem: OutputProblem, starts: np.ndarray, iterations: int,
                                 tolerance: float = 1e-10, keep: int | None = None,
                                 stall: int | None = None) -> tuple:
    """
    Run projected Levenberg-Marquardt from many starts at once.

    Every iteration evaluates the Jacobians of all active starts as one batch and their trial
    steps as another, so the per-call cost of the FFTs is shared.  Steps are clipped to the box;
    Marquardt's diagonal scaling makes them independent of parameter units.  A start stops when
    its accepted step no longer lowers the cost by a relative ``tolerance`` or moves any parameter
    by more than ``tolerance`` of its range, when the residual is at rounding level, or when no
    damping gives a descent (a local minimum, possibly on the box).  Starts far worse than the
    best are dropped after a few iterations, and with ``keep`` only that many of the best go on
    after :data:`KEEP_AFTER`: only the best one is used.  A trial step's Jacobian is evaluated
    with it, or, on a long batch whose steps are mostly refused, only once the step is taken
    (:data:`LAZY_JACOBIAN_POINTS`, :data:`LAZY_ACCEPTANCE`).  A start whose cost falls by less than
    :data:`STALL_GAIN` per :data:`STALL_ITERATIONS` iterations (checked every ``stall``
    iterations, from ``2 stall`` on; default :data:`STALL_ITERATIONS`) has stalled.

    Returns
    -------
    x : ndarray (s, n)
    cost : ndarray (s,)
        Half the sum of squared weighted residuals.
    converged : ndarray of bool (s,)

    """
    lower, upper = problem.lower(), problem.upper()
    x = problem.feasible(starts)
    s, n = x.shape
    lam = np.full(s, 1e-2)
    active = np.ones(s, bool)
    converged = np.zeros(s, bool)
    r, jac = _residuals_and_jacobian(problem, x)
    cost = 0.5 * np.sum(r * r, -1)
    floor = 1e-13 * 0.5 * float(problem.wy @ problem.wy)
    span = upper - lower
    window_cost = cost.copy()
    stall = stall or STALL_ITERATIONS
    stall_gain = STALL_GAIN * stall / STALL_ITERATIONS      # the same rate of decrease per iteration
    tried = taken_steps = 0                                 # trial steps, and those taken
    for it in range(iterations):
        done = active & (cost <= floor)
        if it >= 2 * stall and it % stall == 0:
            # A start that creeps down a flat valley by less than STALL_GAIN (relative) per
            # STALL_ITERATIONS iterations is at its minimum to the precision that matters: the
            # iterations left would lower the cost by well under 1 % (measured on the TRMS yaw:
            # 0.2 % over the last 40 of 120) while the parameters slide along the valley, whose
            # width the standard errors report.
            done |= active & (window_cost - cost <= stall_gain * window_cost)
        if it % stall == 0:
            window_cost = cost.copy()
        converged |= done
        active &= ~done
        if it >= 6:
            hopeless = active & (cost > 100.0 * cost.min())
            active &= ~hopeless
        if keep is not None and it == KEEP_AFTER:
            active &= cost <= np.sort(cost)[min(keep, s) - 1]
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        xa, ja = x[idx], jac[idx]
        jtj = ja @ ja.transpose(0, 2, 1)
        jtr = ja @ r[idx][:, :, None]
        diag = np.maximum(np.einsum('sii->si', jtj), 1e-30)
        damped = jtj + lam[idx][:, None, None] * (diag[:, :, None] * np.eye(n))
        step = solve_batch(damped, jtr[:, :, 0])
        # Parameters on a bound whose step points out of the box are held there and the step is
        # solved again without them; clipping alone would bend the step and stall the start.
        blocked = ((xa <= lower + 1e-12 * span) & (step > 0)) | ((xa >= upper - 1e-12 * span) & (step < 0))
        if blocked.any():
            free = ~blocked
            reduced = damped * free[:, :, None] * free[:, None, :] + np.eye(n) * blocked[:, :, None]
            step = solve_batch(reduced, jtr[:, :, 0] * free) * free
        # A trust radius of a tenth of the box per iteration keeps a Gauss-Newton step along a
        # nearly flat direction from throwing a start into another basin.
        reach = np.max(np.abs(step) / span, axis=-1, keepdims=True)
        step = step * np.minimum(1.0, STEP_LIMIT / np.maximum(reach, 1e-300))
        # Stationary to the tolerance: the undamped Gauss-Newton model of the free parameters
        # cannot lower the cost by a relative ``tolerance`` (its largest decrease is
        # g' (J'J)^-1 g / 2).  Without this test a start at its minimum takes at least one more
        # trial, each a full evaluation, and in a curved valley up to 17 rejected ones (the
        # damping from 1e-2 past 1e8 by fours); measured: 3-10 % fewer evaluations on G1 and G2.
        free = ~blocked if blocked.any() else np.ones_like(step, bool)
        gn_matrix = (jtj * free[:, :, None] * free[:, None, :]
                     + np.eye(n) * (~free[:, :, None] + 1e-12 * diag[:, :, None]))
        gradient = jtr[:, :, 0] * free
        predicted = 0.5 * np.einsum('si,si->s', gradient, solve_batch(gn_matrix, gradient))
        stationary = predicted <= tolerance * cost[idx]
        if stationary.any():
            active[idx[stationary]] = False
            converged[idx[stationary]] = True
            keep_going = ~stationary
            idx, xa, step = idx[keep_going], xa[keep_going], step[keep_going]
            if idx.size == 0:
                break
        trial = problem.feasible(xa - step)
        # A trial's Jacobian is only used if its step is taken.  Where few are (a nonlinear
        # plant's fit creeping along its valley: 60 % on the TRMS) and the batch is long, the
        # trials' residuals are evaluated alone (a quarter to a third of an evaluation there)
        # and the Jacobians then at the steps taken; where most are (an exact fit: 83 % on G2),
        # the Jacobian comes with the trial.  The same iterates either way, to rounding.
        lazy = (idx.size * problem.m_fine >= LAZY_JACOBIAN_POINTS
                and tried > 0 and taken_steps < LAZY_ACCEPTANCE * tried)
        if lazy:
            rt, jt = _residuals(problem, trial), None
        else:
            rt, jt = _residuals_and_jacobian(problem, trial)
        ct = 0.5 * np.sum(rt * rt, -1)
        better = ct < cost[idx]
        tried, taken_steps = tried + better.size, taken_steps + int(better.sum())
        gain = (cost[idx] - ct) / np.maximum(cost[idx], 1e-300)
        moved = np.max(np.abs(trial - xa) / span, axis=-1)
        taken = []
        for k, i in enumerate(idx):
            if better[k]:
                x[i], r[i], cost[i] = trial[k], rt[k], ct[k]
                if jt is not None:
                    jac[i] = jt[k]
                lam[i] = max(lam[i] / 3.0, 1e-9)
                if gain[k] < tolerance or moved[k] < tolerance:
                    active[i], converged[i] = False, True
                elif jt is None:
                    taken.append(i)
            else:
                lam[i] *= 4.0
                # A rejected step that no longer moves the parameters: nothing is left to gain.
                if lam[i] > 1e8 or moved[k] < tolerance:
                    active[i], converged[i] = False, True
        if taken:
            jac[taken] = _residuals_and_jacobian(problem, x[taken])[1]
    # At the iteration limit, a start still creeping by under ten times STALL_GAIN per
    # STALL_ITERATIONS has its minimum to well under 1 % of the cost; one still falling faster
    # has not converged.
    converged |= active & (window_cost - cost <= 10.0 * stall_gain * window_cost)
    return x, cost, converged


COARSE_GRID = 256      # evaluation sub-blocks of the global phase
STALL_ITERATIONS = 20  # local-fit iterations over which a relative cost decrease below
STALL_GAIN = 1e-3      # STALL_GAIN counts as convergence
LAZY_JACOBIAN_POINTS = 8192  # trial starts x grid blocks from which a trial may come without its Jacobian,
LAZY_ACCEPTANCE = 0.65       # where fewer of the trial steps than this share have been taken
TRANSIENT_BLOCKS = 4     # the transient segment's blocks, at most, per block of the relay window
RESCREEN_STARTS = 4     # starts per path when one path is re-screened against the other
FINE_ITERATIONS = 240    # Levenberg-Marquardt iterations at full resolution
FINE_STARTS = 3          # best coarse solutions refined at full resolution
FINE_KEEP = 2            # of them and the seeds, those that go on after KEEP_AFTER iterations
KEEP_AFTER = 10          # iterations of the local fit before it keeps only the best starts
DISTINCT_SHARE = 0.01    # of more than two paths, only those further apart than this share of the box
EMPHASIS_SHARE = 0.01       # a relay window below this share of the energy is also searched weighted up
REPEAT_GAIN = 0.01          # a repeated global phase goes on while it lowers the cost by this share
GLOBAL_GRID_LIMIT = 4096    # the finest grid of a repeated global phase (its memory: candidates x grid)
EXACT_RELATIVE_COST = 1e-6   # unexplained share of the signal's energy (0.1 % RMS) taken as exact
COARSE_ITERATIONS = 15   # Levenberg-Marquardt iterations of the global phase
SEEDED_MISLEAD_MARGIN = 4.0     # a seeded fit (repeat=False) repeats where the coarse grid misleads this much
STEP_LIMIT = 0.1       # largest Levenberg-Marquardt step, as a fraction of the search box
HOP_STARTS = 24        # starts per round of basin hopping around the chosen solution
HOP_SCALE = 0.15       # their spread, as a fraction of the search box either side
HOP_ROUNDS = 3         # rounds at most
HOP_GAIN = 1e-3        # a round moves on when it lowers the cost by this share
HOP_GRID = 1024        # sub-blocks of the grid the hopping searches on, at most
HOP_ITERATIONS = 240   # Levenberg-Marquardt iterations of a hopping start
HOP_STALL = 10         # stall window (iterations) of a hopping start
REFINE_GRID = 2048     # sub-blocks, at least, of the coarser grids a long record's refinement starts on
REFINE_STALL = 5       # stall window (iterations) of a refinement seeded from a coarser grid's minimum


def fit_output(problem: OutputProblem, options, label: str,
               seeds: list | None = None, stage: Callable[[str, float], None] | None = None,
               emphasis: np.ndarray | None = None, repeat: bool = True) -> dict:
    """
    Global screening and coarse refinement on a coarse grid, then refinement at full resolution.

    1. A scrambled Sobol sample of ``options.candidates`` parameter vectors per path; every pair
       is scored by its projected cost through Gram matrices (:meth:`OutputProblem.pair_costs`).
    2. Batched Levenberg-Marquardt from the ``options.local_starts`` best distinct pairs (and the
       ``seeds``), on a grid of at most :data:`COARSE_GRID` sub-blocks.
    3. The three best coarse solutions (and the seeds) refined at full resolution
       (:func:`refine`: on a long record from coarser grids); after ten iterations the two best
       go on; the best is returned.
    4. The coarse grid checked at that solution: where it leaves more of the signal unexplained
       than the full grid does, its landscape is not the full one's near the minimum (the
       averaged inputs are first-order wrong at every jump: a setpoint step through a PID's
       derivative; measured on a strongly coupled record, the minimum found 8 times coarser cost
       70 times the one found 2 times coarser), 1-3 are repeated on a grid twice as fine, from
       the solution found, while that finds a lower minimum, down to the full grid (or
       :data:`GLOBAL_GRID_LIMIT` sub-blocks).

    With ``emphasis`` (the rows of the relay window in a fit of the whole record), a window
    that carries less than :data:`EMPHASIS_SHARE` of the criterion's energy is also searched
    with its rows weighted up to carry as much as the rest, and that search's solution seeds
    the full one.  The relay window separates the paths; a setpoint transient through
    correlated inputs does not, and its energy can swamp the window's (measured: 2e6 times on a
    strongly coupled record, whose true minimum, 0.4 wide in log tau, no start found; with the
    window weighted up the search found it, the fit then exact on the real weights).

    ``repeat=False`` (a fit seeded from a solution that has had step 4) repeats only where the
    coarse grid sees more than :data:`SEEDED_MISLEAD_MARGIN` times the full grid's misfit
    (measured on a noise-free corpus record: the double pole, seeded from the single pole, stayed
    at 10^4 times the true minimum's cost on a grid 16 times coarser that saw 16 times its misfit).

    ``stage(name, fraction)`` is called as each phase starts (fraction of this fit done).
    """
    stage = stage or (lambda name, fraction: None)
    factor = 1 << max(0, (-(-problem.m_fine // COARSE_GRID) - 1).bit_length())   # a power of two
    seeds = list(seeds or [])
    balanced = None if emphasis is None else problem.emphasised(emphasis, EMPHASIS_SHARE)
    if balanced is not None:
        seeds.append(_fit_on_grid(balanced, options, label, seeds, stage, factor)['x'])
    best_fit = None
    while True:
        fit = _fit_on_grid(problem, options, label, seeds, stage, factor)
        improved = best_fit is None or fit['cost'] < (1.0 - REPEAT_GAIN) * best_fit['cost']
        if best_fit is None or fit['cost'] < best_fit['cost']:
            best_fit = fit
        # Finer while the last repetition found a better minimum (on a nonlinear plant the
        # residual is systematic, the coarse grid sees more of it, and a finer search finds the
        # same minimum: one repetition is spent there, not all of them).
        margin = 1.0 if repeat else SEEDED_MISLEAD_MARGIN
        if (not improved or factor <= 1 or 2 * problem.m_fine > factor * GLOBAL_GRID_LIMIT
                or not _coarse_misleads(problem, factor, best_fit, margin)):
            break
        factor //= 2
        seeds = seeds + [best_fit['x']]
    return best_fit


def _relative_cost(problem: OutputProblem, x: np.ndarray) -> float:
    cost = problem.cost(x)
    signal = float(problem.wy @ problem.wy)
    return cost / signal if signal > 0 else math.inf


def _coarse_misleads(problem: OutputProblem, factor: int, fit: dict, margin: float = 1.0) -> bool:
    """Whether the grid ``factor`` times coarser sees more than ``margin`` times the full grid's misfit at the fit."""
    fine = _relative_cost(problem, fit['x'])
    if not math.isfinite(fine) or fine <= EXACT_RELATIVE_COST:
        return False            # the fit is exact to the evaluation's precision: nothing to find
    # Noise is averaged away on the coarse grid, so at a fit that leaves noise only the coarse
    # grid sees less misfit than the full one; more means its own error dominates there.
    return _relative_cost(problem.coarsened(factor, free_levels=True), fit['x']) > margin * fine


def _fit_on_grid(problem: OutputProblem, options, label: str, seeds: list, stage, factor: int) -> dict:
    """Steps 1-3 of :func:`fit_output` with the global phase ``factor`` times coarser."""
    stage('screening', 0.0)
    # The global phase holds the segments' levels at their references (the rest's or the
    # steady span's mean): freeing them there moved the TRMS yaw fit to another basin (relay-window
    # fit 93 -> 82 %); the full-resolution refinement frees them.
    coarse = problem.coarsened(factor, free_levels=False)
    n_cand = options.candidates or 512
    # Imported here: scipy.stats takes 0.35-0.55 s to import, which every process that imports
    # the core (the tuner, the recorder, `fracid --help`) paid and only a fit needs.  A generator
    # of the same sequence without it moved every fit's candidates, and with them the sample TRMS
    # bag's y2 into a worse minimum (BENCHMARKS.md section 8, "Another generator of the points").
    from scipy.stats import qmc
    thetas, responses = [], []
    for j, path in enumerate(coarse.paths):
        sampler = qmc.Sobol(path.size, scramble=True, seed=options.seed + 7919 * j + 104729 * int(label[1:]))
        theta = path.feasible(qmc.scale(sampler.random(n_cand), path.lower, path.upper))
        r = np.concatenate([coarse.responses(j, chunk) for chunk in np.array_split(theta, max(1, n_cand // 128))])
        thetas.append(theta)
        responses.append(r)
    ok = [np.all(np.isfinite(r), -1) for r in responses]
    weighted = None
    if len(coarse.paths) == 2:
        starts = _pair_starts(coarse, thetas, responses, ok, options.local_starts, seeds)
    else:
        # every candidate weighed once (the noise filter and the level projection), scored many times
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            weighted = [coarse.weighted(r[k]) for r, k in zip(responses, ok)]
        starts = _greedy_starts(coarse, thetas, weighted, ok, options.local_starts, seeds)
    if not starts:
        raise IdentificationError(f'{label}: no candidate model gives a finite response; '
                                  f'check the bounds and the block width')
    stage('coarse refinement', 0.3)
    x, cost, _ = batched_levenberg_marquardt(coarse, np.array(starts), iterations=COARSE_ITERATIONS, tolerance=1e-6)
    # Re-screen each path against the other's refined response: the weaker path into an output
    # barely moves the pair costs of the first screening, so its basin is found here.  With
    # more than two paths each round starts from about as many points in all as with two (2 per
    # path for 3 or 4 paths, not 4): every start there costs n paths per evaluation and more
    # iterations, and the rounds took over half the n = 3 fit.
    n_paths = len(coarse.paths)
    per_path = RESCREEN_STARTS if n_paths <= 2 else max(1, (2 * RESCREEN_STARTS) // n_paths)
    for _round in range(2):
        stage(f're-screening {_round + 1}', 0.45 + 0.15 * _round)
        best = int(np.argmin(cost))
        own = coarse.split(x[best])
        # each path's response at the best solution, computed (and for n paths weighed) once a
        # round: every other path is screened against it (n (n - 1) evaluations before, n now)
        at_best = [coarse.responses(k, own[k][None])[0] for k in range(n_paths)] if n_paths > 1 else []
        at_best_weighted = []
        if n_paths > 2:
            with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
                at_best_weighted = [coarse.weighted(r) for r in at_best]
        fresh = []
        for j in range(n_paths):
            others = [k for k in range(n_paths) if k != j]
            fixed = [at_best[k] for k in others]
            if not all(np.all(np.isfinite(r)) for r in fixed) or not ok[j].any():
                continue
            if n_paths == 2:
                r_other = fixed[0][None]
                screened = (coarse.pair_costs(responses[0][ok[0]], r_other)[:, 0] if j == 0
                            else coarse.pair_costs(r_other, responses[1][ok[1]])[0])
            else:
                with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
                    screened = coarse._conditional_costs(weighted[j], [at_best_weighted[k] for k in others])
            cands = thetas[j][ok[j]][np.argsort(screened)[:per_path]]
            parts = [np.repeat(part[None], len(cands), 0) for part in own]
            parts[j] = cands
            fresh.append(coarse.join(parts))
        if not fresh:
            break
        xr, cr, _ = batched_levenberg_marquardt(coarse, np.vstack(fresh), iterations=COARSE_ITERATIONS, tolerance=1e-6)
        if cr.min() >= cost.min() * (1 - 1e-6):
            break
        x, cost = np.vstack([x, xr]), np.concatenate([cost, cr])
    # Full resolution from the best coarse solutions and, unchanged, from the seeds: the coarse
    # grid can misplace fast dynamics (G2's g22 has tau = 0.1 s against coarse blocks of 0.125 s).
    ranked = np.argsort(cost)[:FINE_STARTS]
    if len(coarse.paths) > 2:
        ranked = _distinct(x[ranked], problem.upper() - problem.lower(), ranked)
    finals = [x[k] for k in ranked] + list(seeds or [])
    stage('fine refinement', 0.75)
    x, cost, converged = refine(problem, np.array(finals), keep=FINE_KEEP)
    best = int(np.argmin(cost))
    return {'x': x[best], 'cost': float(cost[best]), 'converged': bool(converged[best]),
            'start_costs': np.sort(cost)}


def _distinct(x: np.ndarray, span: np.ndarray, index: np.ndarray) -> list:
    """
    The entries of ``index`` (solutions ``x``, best first) that are not within
    :data:`DISTINCT_SHARE` of the box (in every parameter) of a better one kept.

    With more than two paths the three best coarse solutions are often one minimum reached from
    several starts, and each copy refined at full resolution costs as much as the first (measured
    on the 24 outputs of the 8 random 3 x 3 records of ``benchmarks/square.py``: all three within
    1 % of the box of the best in 13, within 1e-4 in 7; 5 have three distinct ones).  One copy
    refined gives the same minimum: the same verdicts and worst e_f on those records.  Two
    paths keep their three starts (their models as they were).
    """
    kept = []
    for k in range(len(index)):
        if all(np.max(np.abs(x[k] - x[c]) / span) > DISTINCT_SHARE for c in kept):
            kept.append(k)
    return [int(index[k]) for k in kept]


def _pair_starts(coarse: OutputProblem, thetas: list, responses: list, ok: list, count: int, seeds) -> list:
    """The best distinct pairs of two paths' candidates by their joint projected cost, after the seeds."""
    n_cand = len(thetas[0])
    costs = np.full((n_cand, len(thetas[1])), np.inf)
    costs[np.ix_(ok[0], ok[1])] = coarse.pair_costs(responses[0][ok[0]], responses[1][ok[1]])
    starts, used1, used2 = list(seeds or []), set(), set()
    # Only the best few hundred pairs can seed a start: partition instead of sorting n^2 costs.
    flat_costs = costs.ravel()
    top = min(flat_costs.size - 1, 64 * count)
    head = np.argpartition(flat_costs, top)[:top + 1]
    for flat in head[np.argsort(flat_costs[head])]:
        a, b = np.unravel_index(flat, costs.shape)
        if not np.isfinite(costs[a, b]) or len(starts) >= count + len(seeds or []):
            break
        # Distinct starts: each candidate of either path seeds at most one local fit.
        if a in used1 or b in used2:
            continue
        used1.add(a)
        used2.add(b)
        starts.append(coarse.join([thetas[0][a], thetas[1][b]]))
    return starts


def _distinct_pairs(costs: np.ndarray, count: int) -> list:
    """The ``count`` best pairs (a, b) of a cost matrix in which no row and no column repeats."""
    flat_costs = costs.ravel()
    top = min(flat_costs.size - 1, 64 * count)
    head = np.argpartition(flat_costs, top)[:top + 1]
    pairs, used1, used2 = [], set(), set()
    for flat in head[np.argsort(flat_costs[head])]:
        a, b = np.unravel_index(flat, costs.shape)
        if not np.isfinite(costs[a, b]) or len(pairs) >= count:
            break
        if a in used1 or b in used2:
            continue
        used1.add(a)
        used2.add(b)
        pairs.append((int(a), int(b)))
    return pairs


def _greedy_starts(coarse: OutputProblem, thetas: list, weighted: list, ok: list, count: int, seeds) -> list:
    r"""
    Starts for an output with n != 2 paths, after the seeds: pair screening, completed greedily.

    The pair screening of two paths scores all :math:`N^2` pairs; for n paths that would be
    :math:`N^n`.  Instead every pair of paths is screened as for two (the others left out:
    two paths whose inputs move together trade gain between them, and only their joint cost
    sees it), and each of its ``count`` best distinct pairs is completed path by path, as
    orthogonal matching pursuit builds a sparse fit: with the chosen responses fixed, the
    remaining path and candidate that lower the joint cost most
    (:meth:`OutputProblem.conditional_costs`), until every path has one.  The ``count``
    completed starts of least joint cost are returned.  That is :math:`n (n - 1) / 2` pair
    screenings and :math:`n^2 (n - 1)^2 / 4` screenings of N candidates per start kept, instead of
    :math:`N^n` costs.  One path alone (n = 1) is screened candidate by candidate.  The
    re-screening rounds of :func:`_fit_on_grid` then move each path against the others'
    refined responses.  ``weighted``: each path's valid candidates' responses, weighted and
    level-projected (:meth:`OutputProblem.weighted`), in the order of ``ok``.
    """
    n = len(coarse.paths)
    valid = [np.flatnonzero(k) for k in ok]
    starts = list(seeds or [])
    if any(v.size == 0 for v in valid):
        return starts
    # where each candidate sits among its path's valid ones
    position = [dict(zip(v.tolist(), range(v.size))) for v in valid]
    if n == 1:
        alone = coarse._conditional_costs(weighted[0], [])
        best = [k for k in np.argsort(alone)[:count] if np.isfinite(alone[k])]
        return starts + [thetas[0][valid[0][k]] for k in best]
    openings = []
    for j, k in itertools.combinations(range(n), 2):
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            costs = coarse._pair_costs(weighted[j], weighted[k])
        openings += [{j: int(valid[j][a]), k: int(valid[k][b])} for a, b in _distinct_pairs(costs, count)]
    completed = {}
    for chosen in openings:
        cost = math.inf
        while len(chosen) < n:
            fixed = [weighted[m][position[m][c]] for m, c in chosen.items()]
            cost, pick = math.inf, None
            for j in range(n):
                if j in chosen:
                    continue
                c = coarse._conditional_costs(weighted[j], fixed)
                k = int(np.argmin(c))
                if pick is None or c[k] < cost:
                    cost, pick = float(c[k]), (j, int(valid[j][k]))
            chosen[pick[0]] = pick[1]
        key = tuple(chosen[j] for j in range(n))
        if math.isfinite(cost) and key not in completed:
            completed[key] = cost
    for key in sorted(completed, key=completed.get)[:count]:
        starts.append(coarse.join([thetas[j][key[j]] for j in range(n)]))
    return starts


def _ladder_factor(problem: OutputProblem) -> int:
    """How many times coarser the first grid of :func:`refine`'s ladder is: the largest power of two
    that leaves at least :data:`REFINE_GRID` blocks on each of its grids (1: the grid itself)."""
    factor = 1
    while problem.m_fine >= 2 * factor * REFINE_GRID:
        factor *= 2
    return factor


def refine(problem: OutputProblem, starts: np.ndarray, tolerance: float = 1e-8, keep: int | None = None) -> tuple:
    """
    :func:`batched_levenberg_marquardt` at full resolution, started from its minimum on coarser grids.

    On a long record most iterations are spent creeping along the minimum's valley, each at the
    full grid's cost.  The grids 2, 4, ... times coarser that keep at least :data:`REFINE_GRID`
    sub-blocks (averaged inputs and samples, :meth:`OutputProblem.coarsened`) see the same
    minimum to the square of their block width, so the iterations run there first, from the
    coarsest to the full grid.
    A record shorter than twice :data:`REFINE_GRID` is refined on its own grid only.  With
    ``keep``, only that many of the starts go on after :data:`KEEP_AFTER` iterations on the first
    grid, and only they are refined on the finer ones.
    Returns ``(x, cost, converged)`` on the full grid.

    It refines a hopping minimum found on a coarser grid, the mixed structures' seeds from two
    fits, and the global phase's starts (:func:`_fit_on_grid`).  From those the first grid
    chooses which basin a start falls into: measured on the TRMS (11 396 blocks, whose yaw
    paths' responses correlate 0.998), a first grid of 1425 blocks found a y2 minimum 1.5 %
    lower in cost with g21's static gain +0.39 against -1.52 on the shipped experiment (the
    linearisation: -1.67).  The ladder's first grid is the coarsest of at least
    :data:`REFINE_GRID` blocks (2849 there).  Against the full grid choosing the basins of the
    global phase's starts, it found the same y2 minimum on the shipped record (cost 0.063828
    against 0.063829) and a lower one on a demo's record (0.064685 against 0.064803), with about
    a quarter of the full-grid evaluations (202 starts evaluated against 756 on the shipped one).
    """
    x = np.atleast_2d(starts)
    factor = _ladder_factor(problem)
    stall = None
    while factor > 1:
        grid = problem.coarsened(factor, free_levels=True)
        x, cost, _ = batched_levenberg_marquardt(grid, x, iterations=FINE_ITERATIONS, tolerance=tolerance,
                                                 stall=stall, keep=keep)
        problem.evaluations += grid.evaluations
        if keep is not None:
            # the starts kept after KEEP_AFTER iterations (or any that stopped lower before it)
            x, keep = x[np.sort(np.argsort(cost, kind='stable')[:keep])], None
        # From a coarser grid's minimum the valley is the same: creeping along it is seen sooner.
        factor, stall = factor // 2, REFINE_STALL
    return batched_levenberg_marquardt(problem, x, iterations=FINE_ITERATIONS, tolerance=tolerance, stall=stall,
                                       keep=keep)


def hop_basins(problem: OutputProblem, fit: dict, seed: int) -> dict:
    r"""
    Basin hopping from a local minimum: a better minimum nearby, or ``fit`` unchanged.

    Each round draws :data:`HOP_STARTS` starts uniformly within :data:`HOP_SCALE` of the search
    box around the best solution so far and refines them all at once (batched
    Levenberg-Marquardt, :data:`HOP_ITERATIONS`), on the full grid or, for a long record, on
    one at most :data:`HOP_GRID` sub-blocks long, and moves on from the best of them while that
    lowers the cost there, at most :data:`HOP_ROUNDS` rounds; the minimum found is refined on the
    full grid and taken when it lowers the full cost too.

    The global phase screens on coarse grids with a few starts; its minima can sit in a valley
    next to the true one (measured on noise-free records of the validation corpus: a solution at
    10^3 to 10^5 times the true model's cost, which the local fit reaches from 2-20 % of the box
    around the truth, but from no screening start).  Deterministic for a given ``seed``.
    """
    factor = 1
    while problem.m_fine > factor * HOP_GRID:
        factor *= 2
    grid = problem.coarsened(factor, free_levels=True) if factor > 1 else problem
    lower, upper = problem.lower(), problem.upper()
    rng = np.random.default_rng(seed)
    x, grid_cost, hopped = fit['x'], _cost(grid, fit['x']), False
    for _round in range(HOP_ROUNDS):
        offsets = HOP_SCALE * (upper - lower) * rng.uniform(-1.0, 1.0, (HOP_STARTS, x.size))
        starts = np.clip(x + offsets, lower, upper)
        xs, costs, _ = batched_levenberg_marquardt(grid, starts, iterations=HOP_ITERATIONS, tolerance=1e-8,
                                                   stall=HOP_STALL)
        best = int(np.argmin(costs))
        if not costs[best] < (1.0 - HOP_GAIN) * grid_cost:
            break
        x, grid_cost, hopped = xs[best], float(costs[best]), True
    if grid is not problem:
        problem.evaluations += grid.evaluations         # the fit's figure counts the hopping too
    if not hopped:
        return fit
    if grid is not problem:
        xf, cf, conv = refine(problem, x[None], tolerance=1e-8)
        x, cost, converged = xf[0], float(cf[0]), bool(conv[0])
    else:
        cost, converged = grid_cost, True
    if not cost < (1.0 - HOP_GAIN) * float(fit['cost']):
        return fit
    return {**fit, 'x': x, 'cost': cost, 'converged': converged, 'hopped': True}


def _cost(problem: OutputProblem, x: np.ndarray) -> float:
    """The local fit's cost at ``x`` (no iteration)."""
    return float(batched_levenberg_marquardt(problem, x[None], iterations=0)[1][0])


def double_pole_seeds(x: np.ndarray, source: OutputProblem, target: OutputProblem, tau_box: tuple) -> list:
    r"""
    Embed a single-pole solution of ``source`` in the double-pole parameters of ``target``, two ways per path.

    :math:`\tau^l s^l + 1` is the double pole with :math:`\tau_1 = \tau`, :math:`l_1 = l` and a
    second term :math:`(\tau_2 s)^{l_2}` as small as the box allows, or with the single pole as
    the highest term and a small lower one; the combinations over the paths are returned.  A
    path that is a single pole in ``target`` too (a lag of a pair), or a double pole in
    ``source`` already (a mixture's), keeps its parameters.
    """
    per_path = []
    for j, theta in enumerate(source.split(x)):
        if target.paths[j].structure != 'fo2' or source.paths[j].structure == 'fo2':
            per_path.append([[float(v) for v in theta]])
            continue
        log_tau, order = float(theta[0]), float(theta[1])
        tail = [] if source.paths[j].fixed_delay is not None else [float(theta[2])]
        # the small term a few times inside the box, not on its bound, so the fit can grow it
        low = max(math.log(tau_box[0]) + 0.5, log_tau - 2.0)
        gap = 0.5 * order if order > 0.6 else 0.3
        per_path.append([
            [log_tau, low, order, 1.0] + tail,                       # tau1 s^l1 leads
            [low, log_tau, max(0.3, order - gap), gap] + tail,        # tau2 s^l2 leads
        ])
    return [target.join([np.array(part) for part in combination]) for combination in itertools.product(*per_path)]
