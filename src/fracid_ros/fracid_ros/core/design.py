r"""
The joint design of the n loops' PIDs on the identified model, and the evaluation of a set of PIDs.

All n loops' :math:`(k_p, k_i, k_d)` (3n gains) and setpoint weights :math:`(b, c) \in [0, 1]^2`
(the derivative filter ratio :math:`N` fixed; b and c only with ``setpoint_weights``) minimise
:math:`\sum_i \mathrm{IAE}_i / |A_i|` (:math:`A_i` the step sizes, one step per loop in turn)
subject to :math:`M_{s,i} \le M_{s,\max}` (each loop with the others closed), overshoot and
saturation limits, closed-loop stability (the generalised Nyquist criterion on
:math:`\det(I + \tilde G C)`).  The weights enter only the setpoint path
:math:`C_r = k_p b + k_i h/(1 - q) + c\,D(q)` of :math:`u = C_r r - C_y y`, so Ms (of :math:`C_y`)
does not depend on them; seeded by the BLT settings of the model (:func:`blt`), searched by a
seeded differential evolution in a box around the seed (a penalty for violated constraints),
polished by a compass search.

*Robust design* (``DesignOptions(robust=True)`` and the model's ``bands``, :class:`UncertaintyBands`):
the constraint is each loop's worst-case Ms over the identified elements' 95 % bands,
:math:`\max_\omega \max_{|\delta_{kl}| \le r_{kl}(\omega)} |S_i|`
(:func:`fracid_ros.core.robustness.worst_case_sensitivities`: every element anywhere in its disc,
independently), in the search, the back-off and the verdict, instead of the nominal Ms (which is
still reported, and still held).  A band that is unbounded anywhere on the grid makes that Ms
infinite: the design is refused with the element and the frequencies.  With ``bands`` and
without ``robust`` the design is the nominal one, and the bands only add the worst-case Ms and
the IAE interval to its evaluations.  The predicted IAE of the new gains then carries its range
over plants drawn inside the bands (:func:`fracid_ros.core.performance.iae_interval`).

The search has ``popsize`` candidates per coordinate (36n for PIDs), and each candidate costs the
n x n return difference on the frequency grid and one closed-loop solve (:math:`O(n^3)` per
frequency), so its time grows with n about as :math:`n^2` to :math:`n^3`; two loops take the
2 x 2 closed forms throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import math
import time

import numpy as np
from scipy import optimize

from fracid_ros.core.closed_loop import ClosedLoopResponse
from fracid_ros.core.closed_loop import _LoopSolver
from fracid_ros.core.closed_loop import simulate_loops
from fracid_ros.core.performance import BAND_DRAWS
from fracid_ros.core.performance import IaeInterval
from fracid_ros.core.performance import Performance
from fracid_ros.core.performance import StepSequence
from fracid_ros.core.performance import performance
from fracid_ros.core.performance import iae_interval
from fracid_ros.core.performance import performance_arrays
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import _finite
from fracid_ros.core.relay_reference import BltResult
from fracid_ros.core.relay_reference import blt
from fracid_ros.core.robustness import FrequencyData
from fracid_ros.core.robustness import Robustness
from fracid_ros.core.robustness import UncertaintyBands
from fracid_ros.core.robustness import WorstCase
from fracid_ros.core.robustness import _characteristic_time
from fracid_ros.core.robustness import _check_models
from fracid_ros.core.robustness import _encirclements
from fracid_ros.core.robustness import _loop_sensitivities
from fracid_ros.core.robustness import _pid_batch_response
from fracid_ros.core.robustness import robustness
from fracid_ros.core.robustness import unbounded_band
from fracid_ros.core.robustness import worst_case
from fracid_ros.core.robustness import worst_case_sensitivities
from fracid_ros.core.sampled_plant import SampledPlant

__all__ = ['DesignOptions', 'Evaluation', 'TuningResult', 'UncertaintyBands', 'design', 'evaluate']


@dataclass(frozen=True)
class DesignOptions:
    """
    Options of :func:`design` and :func:`evaluate`.

    Attributes
    ----------
    ms_max : float or sequence of float
        Maximum sensitivity allowed per loop (each with the others closed); > 1; one value for
        every loop or one per loop.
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
    amplitudes : sequence of float, optional
        Step sizes by loop when ``steps`` is None; default 1 for every loop.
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
    robust : bool
        Hold each loop's *worst-case* Ms over the model's uncertainty bands (the ``bands`` of
        :func:`design`) at or under ``ms_max``, not only the nominal one (module docstring).
        False (default): the nominal design, exactly as without bands.  A switch of what the
        constraint means, like ``structure``: the bands are data of the model, and go to
        :func:`design` with it.
    band_draws : int
        Plants drawn inside the bands for the predicted IAE's interval (>= 0; 0: none).
    """

    ms_max: float | tuple = 1.6
    overshoot_max: float = 20.0
    saturation_max: float | None = None
    structure: str = 'pid'
    setpoint_weights: bool = False
    steps: StepSequence | None = None
    amplitudes: tuple | None = None
    search_range: float = 20.0
    popsize: int = 12
    maxiter: int = 60
    seed: int = 0
    polish: bool = True
    margin: float = 0.002
    reference: str = 'model'
    robust: bool = False
    band_draws: int = BAND_DRAWS

    def __post_init__(self) -> None:
        try:
            limits = np.atleast_1d(np.asarray(self.ms_max, dtype=float)) if np.ndim(self.ms_max) <= 1 else None
        except (TypeError, ValueError):
            limits = None
        if limits is None or limits.size == 0 or not np.all(np.isfinite(limits)) or not np.all(limits > 1.0):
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
        if not isinstance(self.robust, (bool, np.bool_)):
            raise ValueError(f'robust must be True or False; got {self.robust!r}')
        if isinstance(self.band_draws, bool) or int(self.band_draws) != self.band_draws or self.band_draws < 0:
            raise ValueError(f'band_draws must be an integer >= 0; got {self.band_draws!r}')

    @property
    def ms_limits(self) -> tuple:
        """``ms_max`` per loop: as given when one per loop, else for two loops (:meth:`loop_ms_limits` for n)."""
        if np.size(self.ms_max) == 1:
            return self.loop_ms_limits(2)
        return tuple(float(v) for v in np.asarray(self.ms_max, dtype=float))

    def loop_ms_limits(self, n: int) -> tuple:
        """``ms_max`` for each of ``n`` loops."""
        limits = np.atleast_1d(np.asarray(self.ms_max, dtype=float))
        if limits.size not in (1, n):
            raise ValueError(f'ms_max needs one value or {n} (one per loop); got {self.ms_max!r}')
        return tuple(float(v) for v in np.broadcast_to(limits, (n,)))

    def step_sequence(self, models, pairing=((0, 0), (1, 1))) -> StepSequence:
        """The steps of the criterion (``steps``, or the default from the paired elements)."""
        n = len(pairing)
        if self.steps is not None:
            if self.steps.n != n:
                raise ValueError(f'the step sequence has {self.steps.n} steps, the loops are {n}: one step per loop')
            return self.steps
        models = _check_models(models, n)
        slow = max(_characteristic_time(models[f'g{m + 1}{a + 1}']) for m, a in pairing)
        amplitudes = (1.0,) * n if self.amplitudes is None else tuple(self.amplitudes)
        if len(amplitudes) != n:
            raise ValueError(f'amplitudes needs {n} step sizes (one per loop); got {self.amplitudes!r}')
        return StepSequence(amplitudes, 8.0 * slow)

    def saturation_limit(self, steps: StepSequence) -> float:
        return 0.05 * steps.segment if self.saturation_max is None else float(self.saturation_max)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """
    One set of PIDs (one per loop) on the model: robustness, performance, whether the constraints hold, why not.

    With the model's uncertainty bands also ``worst_case`` (the worst-case Ms over them) and, for
    the design's new gains, ``iae_interval`` (the predicted IAE's range over plants in them).
    """

    pids: tuple
    robustness: Robustness
    performance: Performance
    feasible: bool
    reasons: tuple
    response: ClosedLoopResponse = field(repr=False)
    worst_case: WorstCase | None = None
    iae_interval: IaeInterval | None = None

    def to_dict(self) -> dict:
        out = {'pids': [p.as_dict() for p in self.pids], 'robustness': self.robustness.to_dict(),
               'performance': self.performance.to_dict(), 'iae_total': self.performance.iae_total,
               'feasible': self.feasible, 'reasons': list(self.reasons)}
        if self.worst_case is not None:
            out['worst_case'] = self.worst_case.to_dict()
        if self.iae_interval is not None:
            out['iae_interval'] = self.iae_interval.to_dict()
        return out


def _reasons(rob: Robustness, perf: Performance, options: DesignOptions, steps: StepSequence,
             worst: WorstCase | None = None) -> tuple:
    out = []
    if not rob.stable:
        out.append(f'closed loop unstable ({rob.unstable_poles} poles outside the unit circle by the '
                   f'generalised Nyquist criterion)')
    if not perf.finite:
        out.append('the simulated closed loop diverges')
    limits = options.loop_ms_limits(len(rob.ms))
    for i in range(len(rob.ms)):
        if rob.ms[i] > limits[i]:
            out.append(f'loop {i + 1}: Ms = {rob.ms[i]:.3f} > {limits[i]:.4g}')
        if options.robust and worst is not None and not worst.ms[i] <= limits[i]:
            out.append(f'loop {i + 1}: worst-case Ms over the uncertainty band = {worst.ms[i]:.3f} > {limits[i]:.4g}'
                       + ('' if math.isfinite(worst.ms[i]) else
                          f' (a plant in the band reaches the stability boundary from {worst.w_peak[i]:.4g} rad/s)'))
        if perf.overshoot[i] > options.overshoot_max:
            out.append(f'loop {i + 1}: overshoot {perf.overshoot[i]:.1f} % > {options.overshoot_max:g} %')
        lim = options.saturation_limit(steps)
        if perf.saturation_run[i] > lim:
            out.append(f'loop {i + 1}: input at its limit for {perf.saturation_run[i]:.3g} s on end '
                       f'(> {lim:.3g} s)')
    return tuple(out)


def evaluate(models, loops: LoopSettings, pids=None, options: DesignOptions | None = None,
             plant: SampledPlant | None = None, data: FrequencyData | None = None,
             bands: UncertaintyBands | None = None, interval: bool = False) -> Evaluation:
    """
    Robustness and step-sequence performance of ``pids`` (default ``loops.pids``) on the model.

    ``plant`` and ``data`` are the sampled plant and frequency grid, built when not given.
    ``bands``: the model's uncertainty bands, for the worst-case Ms (held when ``options.robust``)
    and, with ``interval``, the predicted IAE's range over plants in them (``options.band_draws``).
    """
    options = options or DesignOptions()
    loops = loops if pids is None else loops.with_pids(pids)
    models = _check_models(models, loops.n)
    steps = options.step_sequence(models, loops.pairing)
    r = steps.setpoints(loops.sample_time)
    if plant is None or plant.samples < r.shape[1]:
        plant = SampledPlant.from_models(models, loops.sample_time, r.shape[1])
    rob = robustness(models, loops, data)
    # the series solves assume a stable loop; an unstable one is simulated as it diverges
    resp = simulate_loops(plant, loops, r, method='auto' if rob.stable else 'stepwise')
    perf = performance(resp, steps, loops)
    if bands is None:
        if options.robust:
            raise ValueError(_NO_BANDS)
        reasons = _reasons(rob, perf, options, steps)
        return Evaluation(loops.pids, rob, perf, not reasons, reasons, resp)
    if data is None:
        data = FrequencyData.build(models, loops.pairing, loops.sample_time)
    worst = worst_case(models, loops, bands, data, rob)
    spread = iae_interval(models, loops, steps, bands, plant, data, perf, int(options.band_draws), options.seed) \
        if interval and options.band_draws else None
    reasons = _reasons(rob, perf, options, steps, worst)
    return Evaluation(loops.pids, rob, perf, not reasons, reasons, resp, worst, spread)


_NO_BANDS = ('robust design (DesignOptions.robust) needs the model\'s uncertainty bands: bands = UncertaintyBands '
             '(each element\'s band_frequencies and band_radius of the model message, or the model JSON\'s '
             '"uncertainty"); none were given')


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
            'options': {'ms_max': list(o.loop_ms_limits(len(self.new.pids))), 'overshoot_max': o.overshoot_max,
                        'saturation_max': o.saturation_limit(self.steps), 'structure': o.structure,
                        'search_range': o.search_range, 'popsize': o.popsize, 'maxiter': o.maxiter, 'seed': o.seed,
                        **({'robust': True, 'band_draws': o.band_draws} if o.robust else {})},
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
        self.n = loops.n
        span = math.log10(options.search_range)
        self.with_d = options.structure == 'pid'
        self.with_weights = bool(options.setpoint_weights)
        # The box spans the seed and, when its signs agree, the running gains, each widened by
        # search_range: a reference that the model makes very slow (the TRMS yaw: BLT's ki is
        # 1/1500 of the running one) must not shut the search out of the gains that work.
        running = [p for p in loops.pids]
        bounds = []
        for i in range(self.n):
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
        self.ms_limit = np.array(options.loop_ms_limits(self.n)) * (1.0 - options.margin)
        self.sat_limit = options.saturation_limit(steps)
        self.scale = 1.0
        self.evaluations = 0
        self.integrators = self.n
        self.radius = None           # (n, n, nw) band radii in loop order: the worst-case Ms is constrained

    @property
    def dim(self) -> int:
        return len(self.bounds)

    @property
    def per_loop(self) -> int:
        """Search coordinates per loop: log kp, log ki[, Td][, b[, c]]."""
        gains = 3 if self.with_d else 2
        return gains + ((2 if self.with_d else 1) if self.with_weights else 0)

    def gains(self, x: np.ndarray):
        """(kp, ki, kd) arrays (n, B) from x (d, B)."""
        x = np.atleast_2d(np.asarray(x, dtype=float).T).T if np.ndim(x) == 1 else np.asarray(x, dtype=float)
        per, n = self.per_loop, self.n
        kp = np.stack([self.sign[i] * 10.0 ** x[per * i] for i in range(n)])
        ki = np.stack([self.sign[i] * 10.0 ** x[per * i + 1] for i in range(n)])
        kd = np.stack([kp[i] * x[per * i + 2] for i in range(n)]) if self.with_d else np.zeros_like(kp)
        return kp, ki, kd

    def weights(self, x: np.ndarray):
        """(b, c) arrays (n, B) from x (d, B): the searched weights, or the running ones."""
        x = np.asarray(x, dtype=float)
        shape = (self.n, x.shape[1])
        if not self.with_weights:
            return (np.array([[p.b] for p in self.law]) * np.ones(shape),
                    np.array([[p.c] for p in self.law]) * np.ones(shape))
        per, first = self.per_loop, 3 if self.with_d else 2
        b = np.stack([x[per * i + first] for i in range(self.n)])
        c = np.stack([x[per * i + first + 1] for i in range(self.n)]) if self.with_d else \
            np.array([[p.c] for p in self.law]) * np.ones(shape)
        return b, c

    def pids(self, x) -> tuple:
        x = np.asarray(x, dtype=float)[:, None]
        kp, ki, kd = self.gains(x)
        b, c = self.weights(x)
        return tuple(replace(self.law[i].with_gains(kp[i, 0], ki[i, 0], kd[i, 0]), b=float(b[i, 0]),
                             c=float(c[i, 0])) for i in range(self.n))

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

    def normalised_iae(self, x: np.ndarray) -> float:
        """:math:`\\sum_i \\mathrm{IAE}_i / |A_i|` of one point, simulated whatever its Ms (inf if it diverges)."""
        kp, ki, kd = self.gains(np.asarray(x, dtype=float)[:, None])
        g = self.arrays(kp, ki, kd, *self.weights(np.asarray(x, dtype=float)[:, None]))
        u, y, _ = self.solver.solve(g)
        resp = ClosedLoopResponse(np.arange(self.r.shape[1]) * self.h, self.r, y, u, None)
        a = performance_arrays(resp, self.steps, self.loops)
        value = float(np.sum(a['iae'][0] / np.abs(np.array(self.steps.amplitudes))))
        return value if bool(a['finite'][0]) else math.inf

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return self(x[:, None])[0]
        kp, ki, kd = self.gains(x)
        batch = x.shape[1]
        self.evaluations += batch
        g = self.arrays(kp, ki, kd, *self.weights(x))
        c = [_pid_batch_response(kp[i], ki[i], kd[i], g['tf'][i], self.data.w, self.h) for i in range(self.n)]
        s, det = _loop_sensitivities(self.data.g, c)
        ms = np.moveaxis(np.nanmax(s, axis=-1), 0, -1)
        z = _encirclements(det, self.integrators)
        stable = (np.abs(z) < 0.25) & np.all(np.isfinite(ms), axis=-1)
        f = np.full(batch, 1e3)
        if self.radius is not None:
            # the worst case over the bands; unbounded counts as a violation of 50 per loop (not simulated)
            worst = worst_case_sensitivities(self.data.g, np.stack(c), self.radius)
            with np.errstate(invalid='ignore'):
                ms = np.maximum(ms, np.moveaxis(np.max(worst, axis=-1), 0, -1))
            ms = np.where(np.isfinite(ms), ms, self.ms_limit + 50.0 * (self.ms_limit - 1.0))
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
           data: FrequencyData | None = None, bands: UncertaintyBands | None = None) -> TuningResult:
    """
    Design the n loops' PIDs jointly on the identified model (module docstring, *The design*).

    Parameters
    ----------
    models : dict
        ``g11`` ... ``gnn`` (FractionalModel), deviation model around the operating point.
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
    bands : UncertaintyBands, optional
        The model's uncertainty bands (per element, about ``models``).  Needed by
        ``options.robust``; without it they only add the worst-case Ms and the IAE interval.

    Returns
    -------
    TuningResult

    Raises
    ------
    ValueError
        ``options.robust`` without ``bands``, or with an element missing from them, or with a band
        that is unbounded on the grid (the worst-case Ms is infinite there: no gains can hold it).
    """
    started = time.perf_counter()
    options = options or DesignOptions()
    models = _check_models(models, loops.n)
    steps = options.step_sequence(models, loops.pairing)
    ms_limits = options.loop_ms_limits(loops.n)
    h = loops.sample_time
    n = steps.indices(h)[-1]
    if plant is None:
        plant = SampledPlant.from_models(models, h, n)
    elif plant.samples < n or plant.h != h:
        raise ValueError(f'the given plant holds {plant.samples} pulse samples at h = {plant.h:g} s; the step '
                         f'sequence needs {n} at the loops\' h = {h:g} s')
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)
    radius = None
    if options.robust:
        if bands is None:
            raise ValueError(_NO_BANDS)
        radius = bands.loop_radius(models, loops.pairing, data)
        unbounded = unbounded_band(radius, data.w, loops.pairing)
        if unbounded:
            raise ValueError(f'robust design refused: {unbounded}; no gains can hold Ms <= ms_max on the band')
    notes = []
    if reference is None and options.reference == 'model':
        try:
            reference = blt(models, loops, kind='pi', data=data)
        except ValueError as exc:
            notes.append(f'no BLT reference: {exc}')
    ref_eval = evaluate(models, loops, reference.pids, options, plant, data, bands) if reference is not None else None
    old_eval = evaluate(models, loops, None, options, plant, data, bands)
    if not old_eval.robustness.stable:
        notes.append('the running gains are unstable on the model: the model does not describe the loops as '
                     'they run, or they are unstable')
    # The seed: the BLT PI (or the given reference), Td = 0; else SIMC rules on each paired element.
    seed_pids = reference.pids if reference is not None else _simc_seed(models, loops)
    problem = _Problem(models, loops, options, steps, plant, data, seed_pids)
    problem.radius = radius
    x_seed = problem.x_of(seed_pids)
    problem.scale = 1.0
    f_seed = float(problem(x_seed))
    problem.scale = f_seed if math.isfinite(f_seed) and f_seed < 100 else 1.0
    if problem.scale == 1.0 and f_seed < 1e3 and loops.n != 2:
        # Candidates that are not simulated cost 100 + their Ms violation.  A seed of a large IAE
        # (the column's: over 300) scales the criterion by that IAE, or candidates like it would
        # cost more than those far beyond the Ms limit; below half of 100 the scale stays 1 (an
        # unstable seed, 1e3, keeps it too).  Two loops keep the scale of 1: the TITO designs stay
        # as they were (the TRMS design on its identified model has a seed of 132 there).
        j_seed = problem.normalised_iae(x_seed)
        if math.isfinite(j_seed) and j_seed >= 50.0:
            problem.scale = j_seed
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
    new_eval = evaluate(models, loops, pids, options, plant, data, bands)
    # The refined peaks may sit a little above the grid's (and the worst case of the evaluation,
    # with more passes, above the search's): back off the gains until they hold.
    for _ in range(60):
        held = new_eval.robustness.ms if not options.robust else \
            tuple(max(a, b) for a, b in zip(new_eval.robustness.ms, new_eval.worst_case.ms))
        if all(m <= lim for m, lim in zip(held, ms_limits)) or not new_eval.robustness.stable:
            break
        pids = tuple(p.with_gains(0.995 * p.kp, 0.995 * p.ki, 0.995 * p.kd) for p in pids)
        new_eval = evaluate(models, loops, pids, options, plant, data, bands)
    if bands is not None and options.band_draws:
        new_eval = replace(new_eval, iae_interval=iae_interval(
            models, loops.with_pids(pids), steps, bands, plant, data, new_eval.performance,
            int(options.band_draws), options.seed))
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
