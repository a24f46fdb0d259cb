r"""
Single-step identification of the four fractional transfer functions of a TITO process (eqs. 28-34).

From one closed-loop relay record, each output is fitted with both of its paths at once,

.. math::

    \hat y_i = g_{i1} u_1 + g_{i2} u_2
             = U_1^T E_H N_{i1} D_{i1}^{-1} H_M + U_2^T E_H N_{i2} D_{i2}^{-1} H_M
    \quad\text{(eqs. 32-33)},

by minimising :math:`J_i = \sum_k [w_k (y_i(k) - \hat y_i(k))]^2` over the parameters of both
paths: ISE (:math:`w_k = 1`, the default: maximum likelihood for white measurement noise), the
paper's ISTE (eq. 34, :math:`w_k = k`) or ITSE.

The stages live in their own modules: :mod:`.preparation` (what the record says about its
initial state; the data of each fit), :mod:`.problem` (paths, segments, levels, static rows),
:mod:`.solver` (the global strategy and the local fit), :mod:`.statistics` (covariance, bands,
residual tests).  This module holds the options, the result and the strategy that combines
them:

* **Two fits, compared.**  The *window* fit takes the relay window alone (from the steady span
  before it, with the record's other steady levels as static equations); the *record* fit
  takes the record from its initial rest (the setpoint transient carries the static gains the
  relay oscillation does not, fact 5).  The record fit also starts from the window fit's
  solution.  Its model must explain the relay window about as well as the window's own fit
  does (within the chi-square spread of the difference for the window's effective number of
  rows); otherwise the parts of the record disagree (a rest that was not one, a disturbance in
  the transient, a nonlinear plant) and the window's model is taken, if it is determined on its
  own, or the result is not ok.  Which one, and why, is in ``result.strategy``.
* **A verdict.**  ``result.ok`` only when the fits converged, explain the record as far as its
  noise allows, and every element's 95 % frequency-response band (from the long-run parameter
  covariance) stays within :data:`UNCERTAINTY_LIMIT` of the response up to its phase crossover.
  ``result.reasons`` says why not; ``result.notes`` holds what a user should know but need not
  act on (non-white residuals of a nonlinear plant, jittered stamps, a transient left out).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import functools
import itertools
import math
import time
from typing import Callable

import numpy as np
from scipy.special import chdtri

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.haar import check_resolution
from fracid_ros.core.preparation import denser_past
from fracid_ros.core.preparation import inputs_on_finer_grid
from fracid_ros.core.preparation import prepare
from fracid_ros.core.preparation import Problem
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.problem import Bounds
from fracid_ros.core.problem import criterion_weights
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.problem import PathStructure
from fracid_ros.core.record import Record
from fracid_ros.core.record import STAMP_JITTER_NOTE
from fracid_ros.core.solver import batched_levenberg_marquardt
from fracid_ros.core.solver import double_pole_seeds
from fracid_ros.core.solver import FINE_ITERATIONS
from fracid_ros.core.solver import FINE_KEEP
from fracid_ros.core.solver import fit_output
from fracid_ros.core.solver import hop_basins
from fracid_ros.core.solver import refine
from fracid_ros.core.statistics import band_frequencies
from fracid_ros.core.statistics import band_radius
from fracid_ros.core.statistics import band_radius_of
from fracid_ros.core.statistics import discretisation_error
from fracid_ros.core.statistics import gain_columns
from fracid_ros.core.statistics import path_label
from fracid_ros.core.statistics import EXACT_FIT_PERCENT
from fracid_ros.core.statistics import noise_autoregression
from fracid_ros.core.statistics import noise_floor
from fracid_ros.core.statistics import NOISE_FREE
from fracid_ros.core.statistics import output_statistics

__all__ = ['Bounds', 'ELEMENTS', 'IdentificationOptions', 'IdentificationResult', 'OutputFit', 'identify']

ELEMENTS = ('g11', 'g12', 'g21', 'g22')


def element_names(channels: int = 2) -> tuple:
    """The elements g_ij (input j to output i) of a plant of ``channels`` loops, row by row (:data:`ELEMENTS` for 2)."""
    return tuple(f'g{i + 1}{j + 1}' for i in range(channels) for j in range(channels))

STRUCTURES = ('fo1', 'fo2', 'auto', 'foptd')
CRITERIA = ('iste', 'ise', 'itse')
TRANSIENTS = ('auto', 'on', 'off')
NOISE_MODELS = ('auto', 'off')

# Thresholds of the verdict and of the notes.
INPUT_CORRELATION_LIMIT = 0.9       # |corr(u1, u2)| over the window: a note above it
INPUT_COLLINEAR_LIMIT = 0.999       # and a reason not to use the model above this
PATH_CORRELATION_LIMIT = 0.97       # |corr| of the two fitted path responses into one output
UNCERTAINTY_LIMIT = 0.10            # 95 % band radius / |G|, at most, from 0 to w_c
MIN_FIT_PERCENT = 50.0              # 100 (1 - ||y - yhat|| / ||y - mean y||)
UNEXPLAINED_LIMIT = 0.03            # of the window's RMS signal, unexplained beyond the noise: not ok
NOISE_MARGIN = 5.0                  # residual RMS above this many times the noise floor is unexplained signal
AGREEMENT_PROBABILITY = 0.999       # of the chi-square test that the record's model explains the window
EXACT_MARGIN = 3.0                  # a residual within this many times the evaluation's precision is exact
AGREEMENT_FLOOR = 1e-3              # of the window's RMS signal: below this the fits agree whatever the ratio
PRECISION_TARGET = 5e-4             # of the window's RMS signal: the evaluation grid's own error, at most
MAX_REFINEMENT = 4                  # times finer than the samples, at most, to get there
GRID_SHARE = 0.25                   # of the relay window's residual RMS: a grid's change above it is refined away
MAX_POLISH = 8                      # times finer than the data's grid, at most, for that
POLISH_GAIN = 0.1                   # a finer grid is kept where it lowers that residual by this share
POLISH_FLOOR = 1e-5                 # of the window's RMS signal: a residual below it is left as it is
MAX_GRID = 1 << 16                  # grid steps per segment, at most
AGREEMENT_MARGIN = 0.25             # the record fit may leave this much more of the window's cost (12 % RMS)
NOISE_MODEL_ORDER = 4               # autoregressive noise model's order, at most
COLOURED_GAIN = 1.2                 # residual variance over the noise model's innovation variance: coloured above
NOISE_MODEL_PASSES = 3              # noise model estimated and the fit refitted through it, at most
#: Double-pole starts from the single-pole fit, at most: two per path would be 2^8 for the four
#: mode pairs of a TITO output (as many starts as the whole search has); four paths have 16.
MAX_DOUBLE_POLE_SEEDS = 16


def _is_element_name(name) -> bool:
    return (isinstance(name, str) and len(name) == 3 and name[0] == 'g' and name[1] in '123456789'
            and name[2] in '123456789')


@dataclass(frozen=True)
class IdentificationOptions:
    """
    Options of :func:`identify`; every field has a default that works on records of any design.

    Attributes
    ----------
    structure : {'fo1', 'fo2', 'auto', 'foptd'}
        Single fractional pole (eq. 25), double fractional pole (eq. 27), the better of the two
        by the Bayesian information criterion, or the integer first-order-plus-delay baseline.
    samples : int or None
        Number of blocks M of the relay window (any integer >= 16).  None: one block per sample.
    window : float or None
        Length of the relay window in s from its start; None: to the end of the record.
    start : float
        Start of the relay window in s relative to t0 (0, the paper's choice).
    transient : {'auto', 'on', 'off'}
        ``auto``: fit the record from its initial rest too when it has one, and compare;
        ``on``: only that (refused when the record does not start at rest); ``off``: the relay
        window only (with the record's steady levels).
    rest_before : (u1, u2, y1, y2) or None
        The process rested at these inputs and outputs before the record's first sample (a
        record that starts at the setpoint step): the record is then fitted from its first
        sample with that initial state.  None: found in the record, or none.
    criterion : {'iste', 'ise', 'itse'}
        Residual weights :math:`w_k = k` (eq. 34), 1, or :math:`\\sqrt{k}`.
    bounds : Bounds
    fixed_delays : dict
        Element name -> delay in s, held fixed in the fit.
    candidates : int or None
        Sobol candidates per path in the global screening (a power of two); None: 512.
    local_starts : int
        Best distinct candidate pairs refined by local least squares.
    steady_window : float or None
        Settled span before the relay window that the window fit starts from (s); None: half
        the window, or what has settled.
    oversample : int or None
        Evaluation sub-blocks per block; None: enough that a sub-block is no wider than a sample.
    seed : int
        Seed of the Sobol scrambling (the result is deterministic for a given seed).
    noise_model : {'auto', 'off'}
        ``auto``: where the record has measurable noise and the chosen fit's residuals are
        coloured, refit each output by prediction error through an autoregressive noise model
        estimated from them (a Box-Jenkins model, :meth:`OutputProblem.whitened`), and keep that
        fit where it explains the record in output error within the spread the noise allows;
        ``off``: output error (white noise) only.
    restarts : int
        Independent searches (other scramblings) for an output whose fit, after basin hopping,
        still leaves more of the relay window unexplained than the noise; a restart is kept when
        it explains both the fitted rows and the relay window better.  0 (the default): none.
        Each costs about one more search of that output, and on a plant that the model class
        cannot explain (the nonlinear TRMS) every one ends in the same minimum.
    lag_pairs : tuple of str
        Elements (``'g33'``) fitted as two fractional lags in parallel with one dead time,

        .. math::

            g(s) = \\Bigl(\\frac{K_1}{\\tau_1^{l_1} s^{l_1} + 1} + \\frac{K_2}{\\tau_2^{l_2} s^{l_2} + 1}\\Bigr)
                e^{-Ls},

        whatever ``structure`` says for the other paths: an element with a zero (a lead-lag,
        the inverse response of a column's composition, a sum of two transport paths), which
        neither pole structure holds.  In the joint fit the pair is two paths driven by the
        same input, sharing one delay; the model is their sum as one ratio
        (:meth:`FractionalModel.lag_pair`).
    mode_pairs : tuple of str
        Elements (``'g11'``) fitted as two poles of the fitted structure in parallel with one
        dead time: under the double pole two modes,

        .. math::

            g(s) = \\Bigl(\\frac{K_1}{a_2 s^{l_2} + a_1 s^{l_1} + 1}
                + \\frac{K_2}{b_2 s^{m_2} + b_1 s^{m_1} + 1}\\Bigr) e^{-Ls}

        (``fo2+fo2``), under the single pole a lag pair (``fo1+fo1``), each under ``auto``.  The
        elements of a multivariable plant share its poles, so an element of a plant with two
        lightly damped modes (the TRMS's pitch at 2.07 rad/s and yaw at 0.31 rad/s) carries both,
        and one double pole holds only one of them (BENCHMARKS.md, section 11).  The double-pole
        fit starts from the single-pole pair, as every double pole does.

    """

    structure: str = 'auto'
    samples: int | None = None
    window: float | None = None
    start: float = 0.0
    transient: str = 'auto'
    rest_before: tuple | None = None
    criterion: str = 'ise'
    bounds: Bounds = field(default_factory=Bounds)
    fixed_delays: dict = field(default_factory=dict)
    candidates: int | None = None
    local_starts: int = 8
    steady_window: float | None = None
    oversample: int | None = None
    seed: int = 0
    restarts: int = 0
    noise_model: str = 'auto'
    lag_pairs: tuple = ()
    mode_pairs: tuple = ()

    def __post_init__(self) -> None:
        for option in ('lag_pairs', 'mode_pairs'):
            value = getattr(self, option)
            if isinstance(value, str):
                value = tuple(v for v in value.replace(',', ' ').split() if v)
            pairs = tuple(value)
            for name in pairs:
                if not _is_element_name(name):
                    raise ValueError(f'{option} names an unknown element {name!r}; expected element names such as '
                                     f'g11 or g33 (gij, i and j from 1 to the number of loops)')
            if len(set(pairs)) != len(pairs):
                raise ValueError(f'{option} names an element twice: {pairs!r}')
            object.__setattr__(self, option, pairs)
        both = sorted(set(self.lag_pairs) & set(self.mode_pairs))
        if both:
            raise ValueError(f'{", ".join(both)} is in both lag_pairs and mode_pairs; an element is one pair or '
                             f'the other')
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(f'noise_model must be one of {", ".join(NOISE_MODELS)}; got {self.noise_model!r}')
        if self.structure not in STRUCTURES:
            raise ValueError(f'structure must be one of {", ".join(STRUCTURES)}; got {self.structure!r}')
        if self.criterion not in CRITERIA:
            raise ValueError(f'criterion must be one of {", ".join(CRITERIA)}; got {self.criterion!r}')
        if self.samples is not None:
            if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)) or self.samples < 16:
                raise ValueError(f'samples (blocks M of the window) must be an integer >= 16; got {self.samples!r}')
        if self.window is not None and not (math.isfinite(self.window) and self.window > 0):
            raise ValueError(f'window must be a positive length in s; got {self.window!r}')
        if isinstance(self.start, str) or not math.isfinite(self.start):
            raise ValueError(f'start must be finite seconds relative to t0; got {self.start!r}')
        if self.transient not in TRANSIENTS:
            raise ValueError(f'transient must be one of {", ".join(TRANSIENTS)}; got {self.transient!r}')
        if self.rest_before is not None:
            values = tuple(float(v) for v in self.rest_before)
            if len(values) < 2 or len(values) % 2 or not all(math.isfinite(v) for v in values):
                raise ValueError(f'rest_before must be four finite numbers u1, u2, y1, y2 (2c numbers u1..uc, '
                                 f'y1..yc for c loops); got {self.rest_before!r}')
            object.__setattr__(self, 'rest_before', values)
        for name, value in self.fixed_delays.items():
            if not _is_element_name(name):
                raise ValueError(f'fixed_delays names an unknown element {name!r}; expected one of {ELEMENTS} '
                                 f'(gij, i and j from 1 to the number of loops)')
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'fixed delay of {name} must be >= 0; got {value!r}')
        if self.candidates is not None:
            check_resolution(self.candidates)
        if isinstance(self.restarts, bool) or not isinstance(self.restarts, (int, np.integer)) or self.restarts < 0:
            raise ValueError(f'restarts must be an integer >= 0; got {self.restarts!r}')
        if self.local_starts < 1:
            raise ValueError(f'local_starts must be >= 1; got {self.local_starts}')
        if self.steady_window is not None and not (math.isfinite(self.steady_window) and self.steady_window > 0):
            raise ValueError(f'steady_window must be a positive length in s; got {self.steady_window!r}')
        if self.oversample is not None:
            check_resolution(self.oversample) if self.oversample > 1 else None


@dataclass(frozen=True)
class OutputFit:
    """Fit of one output (both of its paths)."""

    output: str
    structure: str
    cost: float                 # J_i of the chosen criterion (eq. 34), on the block grid
    e_t: float                  # eq. 35: mean squared error over the relay window's blocks
    fit_percent: float          # 100 (1 - ||y - yhat|| / ||y - mean y||) over the fitted rows
    converged: bool
    message: str
    parameters: dict            # name -> value, per path
    standard_errors: dict       # name -> standard error (long-run covariance)
    gain_relative_error: tuple[float, float]   # relative standard errors of K_i1, K_i2
    path_correlation: float     # corr of the two fitted path responses (weighted)
    jacobian_condition: float
    evaluations: int
    data: str = 'record'        # which fit the model comes from: 'record' or 'window'
    relay_fit_percent: float = 0.0   # the fit over the relay window alone


@dataclass(frozen=True)
class IdentificationResult:
    """
    The four models and everything a user needs to judge them.

    ``ok`` is True only when nothing in ``reasons``; ``warnings`` holds the reasons, then the
    notes (empty when the record supports the model and there is nothing to say).
    """

    models: dict                 # element name -> FractionalModel
    fits: dict                   # 'y1', 'y2' -> OutputFit
    samples: int                 # blocks M of the relay window
    block_width: float           # h = window / M, s
    sample_time: float           # of the record (mean period), s
    window_start: float          # absolute time, s
    window: float                # length, s
    t0: float
    structure: str
    input_correlation: float     # corr(u1, u2) over the window (deviation variables)
    steady_state: dict           # 'u', 'y' -> [2 values], before the relay window
    segments: list               # [{'kind', 'start', 'length'}] of the fits the models come from
    warnings: list
    elapsed: float               # s
    options: IdentificationOptions
    block_time: np.ndarray = field(repr=False)      # the relay window's sample instants (absolute s)
    block_inputs: np.ndarray = field(repr=False)    # (n, 2) inputs there, deviation from the steady state
    block_outputs: np.ndarray = field(repr=False)   # (n, 2) measured outputs, deviation
    block_model: np.ndarray = field(repr=False)     # (n, 2) model, deviation
    block_mask: np.ndarray = field(repr=False)      # samples fitted
    reasons: list = field(default_factory=list)     # why the model must not be used (empty: ok)
    notes: list = field(default_factory=list)       # what to know, not to act on
    strategy: dict = field(default_factory=dict)    # per output: which fits, which was kept, why
    uncertainty: dict = field(default_factory=dict)  # element -> 95 % band: frequencies, radius, relative
    covariances: dict = field(default_factory=dict, repr=False)   # element -> (path, gain, theta, cov)
    input_correlations: tuple = ()   # c > 2 loops: the c x c correlation matrix of the inputs over the window

    @property
    def ok(self) -> bool:
        """True when the models can be used: converged, explaining the record, determined to the bound."""
        return not self.reasons

    @property
    def channels(self) -> int:
        """The number of loops (inputs, outputs) the models are for: 2 for a TITO plant."""
        return len(self.fits)

    @property
    def converged(self) -> bool:
        """True when both outputs' local fits converged (whether or not the model is ok)."""
        return all(f.converged for f in self.fits.values())

    def band_radius(self, element: str, w) -> np.ndarray:
        """The 95 % radius of ``element``'s frequency response at ``w`` (rad/s)."""
        entry = self.covariances[element]
        w = np.atleast_1d(np.asarray(w, dtype=float))
        if len(entry) == 3:                  # a lag pair: (model of the parameters, parameters, covariance)
            return band_radius_of(*entry, w)
        path, gain, theta, cov = entry
        return band_radius(path, gain, theta, cov, w)

    def to_json(self) -> dict:
        """The model JSON of ``docs/interfaces.md`` plus ``uncertainty`` and ``diagnostics`` (non-finite as null)."""
        return _finite_json(self._json())

    def _json(self) -> dict:
        out = {name: model.to_dict() for name, model in self.models.items()}
        out['fit'] = {k: {'cost': f.cost, 'e_t': f.e_t} for k, f in self.fits.items()}
        out['samples'] = self.samples
        out['sample_time'] = self.block_width
        out['structure'] = self.structure
        out['warnings'] = list(self.warnings)
        out['uncertainty'] = self.uncertainty
        out['diagnostics'] = {
            'ok': self.ok,
            'reasons': list(self.reasons),
            'notes': list(self.notes),
            'strategy': self.strategy,
            'record_sample_time': self.sample_time,
            'window_start': self.window_start,
            'window': self.window,
            't0': self.t0,
            'input_correlation': self.input_correlation,
            **({'input_correlations': [list(row) for row in self.input_correlations]}
               if self.input_correlations else {}),
            'steady_state': self.steady_state,
            'segments': self.segments,
            'elapsed_s': self.elapsed,
            'outputs': {k: {
                'structure': f.structure, 'fit_percent': f.fit_percent, 'relay_fit_percent': f.relay_fit_percent,
                'data': f.data, 'converged': f.converged,
                'message': f.message, 'path_correlation': f.path_correlation,
                'jacobian_condition': f.jacobian_condition,
                'gain_relative_error': list(f.gain_relative_error),
                'parameters': f.parameters, 'standard_errors': f.standard_errors,
                'evaluations': f.evaluations,
            } for k, f in self.fits.items()},
        }
        return out

    def summary(self) -> str:
        """The four models in the paper's notation, one per line, then why not ok, then the notes."""
        lines = [model.format(name) for name, model in self.models.items()]
        lines += [f'not ok: {w}' for w in self.reasons]
        lines += [f'warning: {w}' for w in self.notes]
        return '\n'.join(lines)


def _finite_json(value):
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite_json(value.tolist())
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


finite_json = _finite_json


def _progress_stage(progress, prefix: str, base: float, share: float, name: str, fraction: float) -> None:
    progress(f'{prefix}: {name}', base + share * fraction)


def _bic(cost_unweighted: float, n: int, p: int) -> float:
    return n * math.log(max(cost_unweighted, 1e-300) / n) + p * math.log(n)


@dataclass
class _Candidate:
    """One fitted structure of one output on one problem."""

    kind: str
    structure: str
    problem: OutputProblem
    fit: dict
    stats: dict
    bic: float
    data: Problem


def _fit_bic(problem: OutputProblem, data: Problem, stats: dict) -> float:
    """BIC of a fit: its rows used, and a gain per path, the free levels and the nonlinear parameters."""
    p = len(problem.paths) + int(data.levels.sum()) + problem.size
    return _bic(stats['sse'], int(np.count_nonzero(problem.weights)), p)


def _path_structures(structure: str, n: int = 2) -> tuple:
    """``'fo2'`` -> ('fo2', 'fo2'); ``'fo1/fo2'`` -> ('fo1', 'fo2'): the structures of an output's n paths."""
    parts = structure.split('/')
    return (parts[0],) * n if len(parts) == 1 else tuple(parts)


def _pair_paths(options: IdentificationOptions, i: int, channels: int) -> list:
    """
    The paths of output i fitted as a pair (:attr:`IdentificationOptions.lag_pairs` and
    :attr:`~IdentificationOptions.mode_pairs`), 0-based, in order.
    """
    return [j for j in range(channels) if f'g{i + 1}{j + 1}' in options.lag_pairs + options.mode_pairs]


def _pair_kinds(options: IdentificationOptions, i: int, kinds: list) -> list:
    """
    The structures of output i's paths with its pairs: a lag pair's two lags are single poles, a
    mode pair's two poles are its element's structure in ``kinds``; the pairs' second paths after
    the n element paths, in the order of :func:`_pair_paths`.
    """
    channels = len(kinds)
    out = ['fo1' if f'g{i + 1}{j + 1}' in options.lag_pairs else kind for j, kind in enumerate(kinds)]
    return out + [out[j] for j in _pair_paths(options, i, channels)]


def _output_problem(data: Problem, i: int, structure: str, options: IdentificationOptions, tau_box, delay_box):
    rows = data.rows(i)
    rows.weight = criterion_weights(rows.segment, options.criterion)
    channels = data.inputs_fine.shape[1]
    pairs = _pair_paths(options, i, channels)
    kinds = _pair_kinds(options, i, list(_path_structures(structure, channels)))
    delays = [options.fixed_delays.get(f'g{i + 1}{j + 1}') for j in range(channels)]
    delays += [delays[j] for j in pairs]
    # The second part of each pair: one more path on the same input, after the n element paths,
    # its delay the first part's (or the same fixed delay).
    paths = [PathStructure(kind, options.bounds, delay, tau_box, delay_box) for kind, delay in zip(kinds, delays)]
    tied = {channels + k: j for k, j in enumerate(pairs)}
    inputs = data.inputs_fine
    static = None
    if data.static is not None:
        du, dy, count, segment = data.static
        # the weight of `count` samples at the criterion's full weight (1 at a segment's end)
        static = (du, dy[:, i], np.sqrt(count), segment)
    if pairs:
        inputs = np.concatenate([inputs, inputs[:, pairs]], axis=1)
        if static is not None:
            static = (np.concatenate([static[0], static[0][:, pairs]], axis=1),) + static[1:]
    return OutputProblem(rows, inputs, data.h_fine, paths, static, data.levels, data.steps, tied=tied,
                         leads=data.leads)


def _fit_structures(data: Problem, i: int, options, tau_box, delay_box, seeds_by_structure: dict, stage_for):
    """Fit the structures the options ask for on one problem; the candidates by structure."""
    label = f'y{i + 1}'
    structures = ('fo1', 'fo2') if options.structure in ('auto', 'fo2') else (options.structure,)
    wanted = ('fo1', 'fo2') if options.structure == 'auto' else (options.structure,)
    out = {}
    single = None
    for structure in structures:
        problem = _output_problem(data, i, structure, options, tau_box, delay_box)
        seeds = list(seeds_by_structure.get(structure, []))
        if structure == 'fo2' and single is not None:
            seeds = _spread(double_pole_seeds(single[1], single[0], problem, tau_box), MAX_DOUBLE_POLE_SEEDS) + seeds
        # The record's relay window is also searched with more weight if the transient swamps
        # it, for each structure (corpus record 2134001, y2 of two fractional double poles: the
        # double pole's search on the record as it is found the true valley in 1 of 4
        # scramblings, with the window weighted up in 4 of 4).
        # A misleading coarse grid makes the search repeat finer; the double pole starts from
        # the single pole's solution, which has had that (on the TRMS, the repeat for the double
        # pole too cost 16 s of 40 and found the same minima).
        first = structure == structures[0]
        emphasis = data.relay_rows if data.kind == 'record' else None
        fit = fit_output(problem, options, label, seeds=seeds, stage=stage_for(structure), emphasis=emphasis,
                         repeat=first)
        if structure == 'fo1':
            single = (problem, fit['x'])
        if structure not in wanted:
            continue
        problem, fit, stats = _refine_until_precise(problem, fit, i, data)
        out[structure] = _Candidate(data.kind, structure, problem, fit, stats, _fit_bic(problem, data, stats), data)
        exact = stats['fit_percent'] >= EXACT_FIT_PERCENT or stats['relay_rms'] <= EXACT_MARGIN * stats['precision']
        if options.structure == 'auto' and structure == 'fo1' and exact:
            # The single pole leaves nothing beyond the evaluation's own precision: the double
            # pole cannot be justified, and is not fitted.  Otherwise it is, and BIC decides: a
            # residual that looks white does not say the single pole suffices (measured on G2 at
            # 20 dB, fitted on samples: the Ljung-Box test passed y2's single pole in every seed,
            # and its weak cross path g21 came out 8-10 % off instead of 1-2 %).
            return out
    if options.structure == 'auto' and 'fo1' in out and 'fo2' in out:
        # The two paths into an output need not share a structure (a fractional lag beside a
        # lightly damped second order): the mixed pairs, from the paths of the two fits.  The
        # double pole embeds the single one only up to its box (its second time constant at
        # least two sample periods), which costs a fast single-pole path accuracy.
        # With n paths there are 2^n - 2 mixtures, each seeded path by path from the two fits.
        parts = {'fo1': out['fo1'].problem.split(out['fo1'].fit['x']),
                 'fo2': out['fo2'].problem.split(out['fo2'].fit['x'])}
        n_paths = len(out['fo1'].problem.paths)
        channels = data.inputs_fine.shape[1]
        # a lag pair's lags are single poles in both fits; a mode pair's two poles follow its element
        free = [j for j in range(channels) if f'g{i + 1}{j + 1}' not in options.lag_pairs]
        for choice in itertools.product(('fo1', 'fo2'), repeat=len(free)):
            if len(set(choice)) < 2:
                continue
            kinds = ['fo1'] * channels
            for j, kind in zip(free, choice):
                kinds[j] = kind
            structure = '/'.join(kinds)
            problem = _output_problem(data, i, structure, options, tau_box, delay_box)
            seed = problem.join([parts[problem.paths[j].structure][j] for j in range(n_paths)])
            x, cost, converged = refine(problem, seed[None], tolerance=1e-8)
            fit = {'x': x[0], 'cost': float(cost[0]), 'converged': bool(converged[0])}
            problem, fit, stats = _refine_until_precise(problem, fit, i, data)
            out[structure] = _Candidate(data.kind, structure, problem, fit, stats, _fit_bic(problem, data, stats),
                                        data)
    return out


def _spread(seeds: list, count: int) -> list:
    """At most ``count`` of ``seeds``, evenly spread over the list (all of them when they are fewer)."""
    if len(seeds) <= count:
        return seeds
    return [seeds[k] for k in np.unique(np.linspace(0, len(seeds) - 1, count).round().astype(int))]


def _refine_until_precise(problem: OutputProblem, fit: dict, i: int, data: Problem):
    """
    Refit on a finer evaluation grid while the grid's own error is above :data:`PRECISION_TARGET`.

    The error of the samples' scheme grows as the fractional orders fall (order 0.5 at 10
    samples per time constant: 0.2-0.3 % of the signal; integer orders: 1e-5).  Each halving of
    the grid step (the held inputs exactly as before) is refitted from the solution at hand, up
    to :data:`MAX_REFINEMENT` times finer than the samples.
    """
    stats = output_statistics(problem, fit['x'], i, data.relay_rows)
    factor = 1
    while (stats['precision'] > PRECISION_TARGET * stats['relay_signal_rms'] and factor < MAX_REFINEMENT
           and problem.m_fine * 2 <= MAX_GRID):
        finer = problem.refined(2)
        refit, stats = _refit(finer, problem, fit['x'], i, data)
        fit = {**refit, 'start_costs': fit.get('start_costs')}
        problem, factor = finer, factor * 2
    return problem, fit, stats


def _refit(finer: OutputProblem, problem: OutputProblem, x: np.ndarray, i: int, data: Problem) -> tuple:
    """The fit refitted from ``x`` on ``finer`` (``problem`` on a finer grid): its figures and statistics there."""
    xs, cost, converged = batched_levenberg_marquardt(finer, x[None], iterations=FINE_ITERATIONS, tolerance=1e-8)
    finer.evaluations += problem.evaluations
    fit = {'x': xs[0], 'cost': float(cost[0]), 'converged': bool(converged[0])}
    return fit, output_statistics(finer, fit['x'], i, data.relay_rows)


def _past_densified(candidate: _Candidate, i: int, noise_rms: float) -> tuple[_Candidate, dict | None]:
    """
    The chosen fit of an unknown past refitted with twice as many lead times per octave, where
    the one it has leaves the relay window unexplained; and what was done (None: nothing).

    The input steps before the record hold its free response exactly only for inputs constant
    between the leads (:func:`~fracid_ros.core.preparation._unknown_past_problem`).  A
    fractional element remembers its past as a power of time, so a past at halves leaves some of
    that response unheld, and the models take it up (corpus record 2026000, noise-free: g22's
    static gain 5 % off, its relay window 5e-5 of the signal unexplained).  The denser past
    (:func:`~fracid_ros.core.preparation.denser_past`) holds every response the other did, so
    its refit from the fit's solution lowers the cost; it is kept where it lowers the window's
    residual by :data:`POLISH_GAIN` at least.  Only from the fit's solution: a search of its own
    in the freer past found some valleys and lost others (BENCHMARKS.md section 8).
    """
    if not _unknown_past(candidate) or _explained(candidate.stats, noise_rms):
        return candidate, None
    data = denser_past(candidate.data)
    problem = candidate.problem.with_leads(data.leads)
    refit, stats = _refit(problem, candidate.problem, candidate.fit['x'], i, data)
    info = {'leads': [len(seg.past) for seg in candidate.data.segments],
            'denser': [len(seg.past) for seg in data.segments],
            'relay_rms': [candidate.stats['relay_rms'], stats['relay_rms']]}
    info['used'] = bool(stats['relay_rms'] < (1.0 - POLISH_GAIN) * candidate.stats['relay_rms']
                        and stats['sse'] <= candidate.stats['sse'])
    if not info['used']:
        return candidate, info
    fit = {**candidate.fit, **refit}
    return replace(candidate, problem=problem, fit=fit, stats=stats, data=data,
                   bic=_fit_bic(problem, data, stats)), info


def _grid_polished(candidate: _Candidate, i: int, record: Record) -> tuple[_Candidate, int]:
    """
    The chosen fit refitted on finer grids while the grid's own error is most of what it leaves.

    On a noise-free record the residual is the evaluation grid's error and what the structure
    cannot hold.  The grid's error is not averaged away, and it moves the parameters along the
    directions the record determines least (measured on noise-free corpus records whose
    discretisation error was 3e-5 to 8e-4 of the signal, below :data:`PRECISION_TARGET`: an
    element 2-4 % off in e_f, within 0.1-0.9 % on grids up to 8 times finer).  While
    :func:`~fracid_ros.core.statistics.discretisation_error` (the model's change to a grid twice
    as fine: half the grid's error for a scheme of first order, as a held input's switch between
    grid instants is) exceeds :data:`GRID_SHARE` of the relay window's residual, the fit is
    refitted from its solution on a grid twice as fine, up to :data:`MAX_POLISH` times finer
    than the data's, and the refit is kept while it lowers that residual by :data:`POLISH_GAIN`
    at least (a residual that is not the grid's does not fall).
    A fit that leaves less than :data:`POLISH_FLOOR` of the window's signal is left as it is:
    its elements are well within 0.1 % (the shipped noise-free G1 and G2 records).  Where the
    record's stamps jitter, the finer grid takes the record's held inputs averaged on it
    (:func:`~fracid_ros.core.preparation.inputs_on_finer_grid`), and the grid's error is the
    model's change from the one grid to the other, its inputs' share included.  Returns the
    candidate and its grid's factor over the data's.
    """
    factor = max(1, candidate.problem.m_fine // max(1, candidate.data.grid))
    jittered = record.stamp_jitter > STAMP_JITTER_NOTE
    while True:
        stats = candidate.stats
        if (stats['relay_rms'] <= POLISH_FLOOR * stats['relay_signal_rms']
                or factor * 2 > MAX_POLISH or candidate.problem.m_fine * 2 > MAX_GRID):
            return candidate, factor
        problem = candidate.problem
        if jittered:
            averaged = inputs_on_finer_grid(record, candidate.data, 2 * factor)
            paths = [problem.tied.get(j, j) for j in range(len(problem.paths))]   # a pair's second part: its input
            finer = problem.refined(2, inputs=averaged[:, paths])
            grid_error = discretisation_error(problem, candidate.fit['x'], stats['gains'], finer)
        else:
            finer, grid_error = problem.refined(2), stats['grid_error']
        if grid_error <= GRID_SHARE * stats['relay_rms']:
            return candidate, factor
        refit, fresh = _refit(finer, problem, candidate.fit['x'], i, candidate.data)
        if not fresh['relay_rms'] < (1.0 - POLISH_GAIN) * stats['relay_rms']:
            return candidate, factor
        candidate = replace(candidate, problem=finer, fit={**candidate.fit, **refit}, stats=fresh)
        factor *= 2


def _best(candidates: dict) -> _Candidate:
    return min(candidates.values(), key=lambda c: c.bic)


def _agreement(record_fit: _Candidate, window_fit: _Candidate) -> dict:
    r"""
    How well the record fit explains the relay window, against the window fit's own.

    Both residuals are taken over the same samples (the relay window's), each in its own fit.
    Under a model that holds for the whole record, the record fit's residual there exceeds the
    window fit's (which has the window to itself) by about :math:`\sigma^2 \chi^2_p`: the test
    allows the 99.9 % quantile of that for the window's effective number of independent rows, and
    a floor of :data:`AGREEMENT_FLOOR` of the signal (RMS), and never less than
    :data:`AGREEMENT_MARGIN` more (measured on G2 at 20 dB: the chi-square quantile alone
    allowed 2.6 % where noise gave 3-5 %, and the window's model, worse in its static gains,
    was taken in two seeds of six).  The record fit is not evaluated on
    the window fit's data: where the process had not quite settled before the window, that data
    is the less exact of the two, and the true model would look worse there than the window's
    own fit.
    """
    cost_record = record_fit.stats['relay_cost']
    cost_window = window_fit.stats['relay_cost']
    n_rows = max(1, window_fit.stats['relay_rows_used'])
    p = len(window_fit.problem.paths) + window_fit.problem.size
    n_eff = max(window_fit.stats['n_eff'], p + 1.0)
    allowed = cost_window * max(1.0 + chdtri(p, 1.0 - AGREEMENT_PROBABILITY) / n_eff, 1.0 + AGREEMENT_MARGIN)
    floor = (AGREEMENT_FLOOR * window_fit.stats['relay_signal_rms']) ** 2 * n_rows
    ratio = cost_record / cost_window if cost_window > 0 else math.inf
    return {'agree': bool(cost_record <= allowed + floor), 'cost_ratio': float(ratio),
            'allowed_ratio': float((allowed + floor) / cost_window) if cost_window > 0 else math.inf,
            'record_relay_fit_percent': float(record_fit.stats['relay_fit_percent']),
            'window_relay_fit_percent': float(window_fit.stats['relay_fit_percent'])}


def _choose(fitted: dict, i: int, noise_rms: float, options: IdentificationOptions,
            block_width: float) -> tuple[_Candidate, dict, list]:
    """Choose the record's or the window's fit for output i: (candidate, strategy, notes)."""
    label = f'y{i + 1}'
    notes = []
    window, whole = fitted.get('window'), fitted.get('record')
    strategy = {'fits': [k for k in ('window', 'record') if k in fitted]}
    if window is not None and whole is not None:
        w_best, r_best = _best(window), _best(whole)
        # the parts agree when any structure fitted to the whole record explains the window
        closest = min(whole.values(), key=lambda c: c.stats['relay_cost'])
        check = _agreement(closest, w_best)
        strategy['agreement'] = check
        unrested = _not_from_rest(r_best, w_best, noise_rms)
        if unrested:
            strategy['chosen'] = 'window'
            strategy['why'] = 'the record is not explained from a rest just before its first sample'
            notes.append(f'{label}: {unrested}; the model is the relay window\'s')
            return w_best, strategy, notes
        if check['agree']:
            strategy['chosen'] = 'record'
            strategy['why'] = 'the record fit explains the relay window as well as its own fit does'
            return r_best, strategy, notes
        if _unknown_past(w_best) and _unknown_past(r_best):
            # Both pasts unknown, the window's the shorter: a past it cannot hold (a memory
            # longer than half a window) it fits with wrong models (measured on a noise-free
            # corpus record: g21 102 % off, its relay window explained to 98.5 %, its bands under
            # 10 %).  Its fit seeds the record's; the record's is the model, judged by the
            # verdict with this disagreement (`_parts_disagree`).
            strategy['chosen'] = 'record'
            strategy['why'] = ('the inputs before the record are unknown: the window fit (its own past unknown, '
                               'half a window long) only seeds the record fit')
            return r_best, strategy, notes
        if not r_best.data.rest_assumed and _uncertain(w_best, i, options, block_width):
            # The relay window alone does not determine the model (inputs that move nearly
            # together over it, a static gain it hardly sees): its fit is refused whatever it
            # explains, and a better fit of it is no evidence against the record's model (on
            # corpus records at 20 dB the record fit, in the true valley, explained the window
            # 1.7-105 times worse than a window fit 69-95 % off: BENCHMARKS.md section 8).  The
            # record's model is kept and refused for the disagreement (`_parts_disagree`).  Not
            # a record from a rest only assumed: there the disagreement says the rest is wrong
            # (kept, on corpus records at 20 dB logged after the step, their bands held the
            # truth for 55 % of the elements against 67 % for the window's).
            strategy['chosen'] = 'record'
            strategy['why'] = (f'the record fit explains the relay window {check["cost_ratio"]:.3g} times worse than '
                               f'the window fit (allowed {check["allowed_ratio"]:.3g}), but the window alone does '
                               f'not determine the model (a band wider than {100 * UNCERTAINTY_LIMIT:.0f} %)')
            return r_best, strategy, notes
        strategy['chosen'] = 'window'
        strategy['why'] = (f'the record fit explains the relay window {check["cost_ratio"]:.3g} times worse than the '
                           f'window fit (allowed {check["allowed_ratio"]:.3g})')
        notes.append(f'{label}: the record\'s parts disagree: its model from the rest through the window explains '
                     f'the relay window with {check["record_relay_fit_percent"]:.2f} % against '
                     f'{check["window_relay_fit_percent"]:.2f} % for the window alone (cost {check["cost_ratio"]:.3g} '
                     f'times, allowed {check["allowed_ratio"]:.3g}); the model is the relay window\'s')
        return w_best, strategy, notes
    if whole is not None:
        strategy['chosen'] = 'record'
        strategy['why'] = 'the window does not start from a steady state: only the record from its rest is fitted'
        return _best(whole), strategy, notes
    strategy['chosen'] = 'window'
    strategy['why'] = 'the record does not start at rest: only the relay window and the steady levels are fitted'
    return _best(window), strategy, notes


def _not_from_rest(candidate: _Candidate, window: _Candidate, noise_rms: float) -> str | None:
    """
    Why a record fitted as from a rest just before its first sample is not (Problem.rest_assumed), or None.

    Under that rest the model explains the record before the relay window as closely as the
    window: its residual there, RMS, is within three times the evaluation's precision or
    :data:`NOISE_MARGIN` times the noise.  The noise is the lesser of the noise floor and the
    relay window's residual in the window's own fit: the floor, from differences of the samples,
    also reads the response to inputs that switch at every sample (on a noise-free G1 record
    1e5 times the window fit's residual, on a corpus record at 20 dB 29 times the noise it was
    built with), and this fit's own residual is what a wrong rest makes worse.  Logging that
    began in a transient leaves the transient's free response, which no input step at the
    first sample holds, beyond that; under noise much of it passes (BENCHMARKS.md section 8,
    "Records that begin at the step").
    """
    if not candidate.data.rest_assumed:
        return None
    problem, stats = candidate.problem, candidate.stats
    n = problem.blocks
    before = problem.weights[:n] > 0
    before[candidate.data.relay_rows] = False
    if not before.any():
        return None
    rms = float(np.sqrt(np.mean((problem.target[:n] - stats['yhat'][:n])[before] ** 2)))
    noise = min(noise_rms, window.stats['relay_rms'])
    allowed = max(EXACT_MARGIN * stats['precision'], NOISE_MARGIN * noise)
    if rms <= allowed:
        return None
    return (f'the record from a rest just before its first sample leaves {rms:.3g} (RMS) before the relay window, '
            f'more than the {allowed:.3g} the noise and the precision allow: it does not start at rest (logging '
            f'began in a transient)')


def _unknown_past(candidate: _Candidate) -> bool:
    """Whether the candidate's data start from an unknown past (input steps before a segment)."""
    return any(seg.past for seg in candidate.data.segments)


def _parts_disagree(chosen: _Candidate, fitted: dict, label: str, kept_despite: bool) -> str | None:
    """
    Why a model from the record is not ok: its record fit explains the relay window worse than
    the window's own fit (a missed minimum, or parts that disagree), or None.  The record's model
    is kept over the window's only where the record's past is unknown or the window alone does
    not determine the model (`_choose`: ``kept_despite``, the disagreement it found).
    """
    window = fitted.get('window')
    if window is None or chosen.kind != 'record' or not (kept_despite or _unknown_past(chosen)):
        return None
    check = _agreement(chosen, _best(window))
    if check['agree']:
        return None
    if not _unknown_past(chosen):
        return (f'{label}: the record\'s parts disagree: its model from the rest through the window explains the '
                f'relay window with {check["record_relay_fit_percent"]:.2f} % against '
                f'{check["window_relay_fit_percent"]:.2f} % for the window alone (cost {check["cost_ratio"]:.3g} '
                f'times, allowed {check["allowed_ratio"]:.3g}); the window alone does not determine the model, so '
                f'the model is the record\'s: a disturbance during the record, a missed minimum, or noise the '
                f'window fit took up')
    return (f'{label}: the fit of the record from its unknown past explains the relay window with '
            f'{check["record_relay_fit_percent"]:.2f} % against {check["window_relay_fit_percent"]:.2f} % for the '
            f'window\'s own fit (cost {check["cost_ratio"]:.3g} times, allowed {check["allowed_ratio"]:.3g}): the '
            f'search may have missed the minimum (its restarts did not find a better one), or the record\'s parts '
            f'disagree; a record from before the step (or given its rest, rest_before) determines more')


def _explained(stats: dict, noise_rms: float) -> bool:
    """The fit leaves no more of the relay window than the evaluation's precision or the noise."""
    return (stats['fit_percent'] >= EXACT_FIT_PERCENT or stats['relay_rms'] <= EXACT_MARGIN * stats['precision']
            or stats['relay_rms'] <= NOISE_MARGIN * noise_rms)


def _hopped(candidate: _Candidate, i: int, options: IdentificationOptions, noise_rms: float) -> _Candidate:
    """
    The chosen fit of output i after basin hopping (:func:`~fracid_ros.core.solver.hop_basins`).

    Only a fit that leaves more of the relay window unexplained than the record's noise
    (:data:`NOISE_MARGIN` times its estimate, ``noise_rms``) is hopped from: one exact to the
    evaluation's precision, or down to the noise, has no better minimum to find.
    """
    stats = candidate.stats
    if _explained(stats, noise_rms):
        return candidate
    fit = hop_basins(candidate.problem, candidate.fit, options.seed + 7907 * (i + 1))
    if fit is candidate.fit:
        return candidate
    stats = output_statistics(candidate.problem, fit['x'], i, candidate.data.relay_rows)
    return replace(candidate, fit=fit, stats=stats)


def _rescored(candidate: _Candidate) -> float:
    """The candidate's BIC on its current fit (basin hopping and restarts change the fit, not the score)."""
    return _fit_bic(candidate.problem, candidate.data, candidate.stats)


def _mixtures(candidate: _Candidate, i: int, options: IdentificationOptions) -> list:
    """
    The mixed structures of output i to search globally from ``candidate``: with two loops both
    (``fo1/fo2``, ``fo2/fo1``); with more, those one path away from the candidate's structure
    (the 2^n - 2 mixtures would cost that many global searches).
    """
    channels = candidate.data.inputs_fine.shape[1]
    free = [j for j in range(channels) if f'g{i + 1}{j + 1}' not in options.lag_pairs]
    current = list(_path_structures(candidate.structure, channels))
    if channels == 2:
        choices = [c for c in itertools.product(('fo1', 'fo2'), repeat=len(free)) if len(set(c)) > 1]
    else:
        choices = []
        for k in range(len(free)):
            choice = [current[j] for j in free]
            choice[k] = 'fo2' if choice[k] == 'fo1' else 'fo1'
            if len(set(choice)) > 1:
                choices.append(tuple(choice))
    out = []
    for choice in choices:
        kinds = list(current)
        for j, kind in zip(free, choice):
            kinds[j] = kind
        if '/'.join(kinds) != candidate.structure:
            out.append('/'.join(kinds))
    return out


#: RMS share of the relay window's signal that a fit may leave, at most, for the mixed search
MIXTURE_SEARCH_LIMIT = 0.05


def _uncertain(candidate: _Candidate, i: int, options: IdentificationOptions, block_width: float) -> bool:
    """Whether a path of the candidate's output has a band wider than :data:`UNCERTAINTY_LIMIT` allows."""
    channels = candidate.data.inputs_fine.shape[1]
    pairs = _pair_paths(options, i, channels)
    for j in range(channels):
        second = channels + pairs.index(j) if j in pairs else None
        if _band(candidate, j, block_width, second)[2]['max_relative'] > UNCERTAINTY_LIMIT:
            return True
    return False


def _mixed_searched(candidate: _Candidate, i: int, options: IdentificationOptions, noise_rms: float,
                    tau_box, delay_box, block_width: float, separable: bool = True) -> tuple[_Candidate, list]:
    """
    The chosen fit of output i, or a better one from a global search of the mixed structures;
    also the structures searched.

    With ``structure='auto'`` the mixtures of a single and a double pole (a fractional lag beside
    a lightly damped second order) are only refined from the paths of the two uniform fits
    (:func:`_fit_structures`).  Where each uniform fit lands in a wrong valley for the path whose
    structure it lacks, those seeds are wrong too: on the noise-free corpus record 2140000 (y1:
    g11 a single fractional pole, g12 a lightly damped second order) the best fit left 3.3 % of
    the relay window and put g11 162 % off; a global search of ``fo1/fo2`` found it (0.04 %).
    A fit that would be refused, either leaving more of the relay window than the noise, after
    basin hopping, or with a band wider than :data:`UNCERTAINTY_LIMIT`, is searched globally as
    each mixture (:func:`_mixtures`), and the best by BIC is kept.  Not where it leaves more than
    :data:`MIXTURE_SEARCH_LIMIT` of the window's signal: no path's structure explains that much
    (on the nonlinear TRMS, 7.9 and 45.5 %, the two searches cost 41 s and found nothing better).
    Nor where the inputs move together (``separable`` False): no fit can tell the paths apart.
    """
    stats = candidate.stats
    too_much = stats['relay_rms'] > MIXTURE_SEARCH_LIMIT * stats['relay_signal_rms']
    if not separable or options.structure != 'auto' or too_much:
        return candidate, []
    if _explained(stats, noise_rms) and not _uncertain(candidate, i, options, block_width):
        return candidate, []
    best, best_bic, searched = candidate, _rescored(candidate), []
    emphasis = candidate.data.relay_rows if candidate.kind == 'record' else None
    for structure in _mixtures(candidate, i, options):
        problem = _output_problem(candidate.data, i, structure, options, tau_box, delay_box)
        fit = fit_output(problem, options, f'y{i + 1}', emphasis=emphasis, repeat=True)
        problem, fit, stats = _refine_until_precise(problem, fit, i, candidate.data)
        problem.evaluations += candidate.problem.evaluations
        trial = replace(candidate, structure=structure, problem=problem, fit=fit, stats=stats)
        trial = _hopped(trial, i, options, noise_rms)
        trial = replace(trial, bic=_rescored(trial))
        searched.append(structure)
        if trial.bic < best_bic:
            best, best_bic = trial, trial.bic
    return best, searched


#: Seed step between the independent searches of :func:`_restarted` (a prime, so that no restart
#: repeats the scrambling of another output's search or of basin hopping).
RESTART_SEED_STEP = 104729


#: independent searches again, at least, for an unexplained output of a record whose past is unknown
UNKNOWN_PAST_RESTARTS = 2


def _restarted(candidate: _Candidate, i: int, options: IdentificationOptions,
               noise_rms: float) -> tuple[_Candidate, int]:
    """
    The chosen fit of output i, or a better one from up to ``options.restarts`` independent
    searches; also how many ran.

    Which distinct candidate pairs start the local fits moves with the Sobol sample, so the
    global phase is chaotic in its seed: on noise-free corpus records whose fit missed the true
    valley (2134001, 2140000) one scrambling in two to four found it.  A fit that, after
    basin hopping, still leaves more of the relay window unexplained than the noise is searched
    again, on the same problem and structure, from other scramblings (each hopped too); one that
    leaves less of both the fitted rows and the relay window is kept, and the restarts stop once
    one is explained.  A record whose past is unknown is searched again at least
    :data:`UNKNOWN_PAST_RESTARTS` times: its many free steps make its landscape the most chaotic
    (of three such corpus records left unexplained, two restarts found the true valley of one).
    """
    best, ran = candidate, 0
    emphasis = candidate.data.relay_rows if candidate.kind == 'record' else None
    restarts = max(options.restarts, UNKNOWN_PAST_RESTARTS) if _unknown_past(candidate) else options.restarts
    for r in range(1, restarts + 1):
        if _explained(best.stats, noise_rms):
            break
        again = replace(options, seed=options.seed + RESTART_SEED_STEP * r)
        fit = fit_output(candidate.problem, again, f'y{i + 1}', emphasis=emphasis, repeat=True)
        problem, fit, stats = _refine_until_precise(candidate.problem, fit, i, candidate.data)
        trial = _hopped(replace(candidate, problem=problem, fit=fit, stats=stats), i, again, noise_rms)
        ran += 1
        if trial.stats['sse'] < best.stats['sse'] and trial.stats['relay_rms'] <= best.stats['relay_rms']:
            best = trial
    return best, ran


def _nested_refit(candidate: _Candidate, fitted: dict, i: int, options: IdentificationOptions,
                  tau_box: tuple, delay_box: tuple) -> tuple[_Candidate, dict | None]:
    r"""
    The chosen fit of output i, or the uniform double pole refitted from it where the double
    pole's own search ended above it; and what was done (``strategy['nested_refit']``).

    The double pole :math:`\tau_1^{l_1} s^{l_1} + \tau_2^{l_2} s^{l_2} + 1` holds the single pole
    (its second term small), so every structure with single-pole paths is nested in the uniform
    double pole, and the double pole's minimum can cost no more than theirs (up to the box,
    which keeps its second time constant off zero).  A double-pole fit that leaves more than the
    chosen fit did, or none where a mixture is chosen, is a search that missed its valley,
    whatever the residual says.  On the noise-free corpus record 2071000 (y2: g21 an integer
    second order, g22 a fractional double pole), from the Sobol scrambling of seed 1, the single
    pole fitted to :data:`EXACT_FIT_PERCENT`, so the double pole was not searched, and the
    mixture ``fo2/fo1`` found by the mixtures' global search (sum of squares 1.2e-6) was kept
    with g22 17 % off; the double pole refitted from it
    (:func:`~fracid_ros.core.solver.double_pole_seeds`) reached the true valley (7.9e-10).  On
    2133001 (y1: g11 an integer, g12 a fractional double pole), seed 1, the double pole's search
    ended at 0.077 against the mixture's 9.8e-6; refitted from the mixture, 2.5e-13, and the
    record's worst e_f went from 31.8 to 0.15 %.  The refit is kept where its BIC is lower.
    """
    double = fitted.get(candidate.kind, {}).get('fo2')
    mixed = 'fo2' in candidate.structure.split('/') and 'fo1' in candidate.structure.split('/')
    if options.structure != 'auto' or not mixed or (double is not None
                                                     and double.stats['sse'] <= candidate.stats['sse']):
        return candidate, None
    target = (double.problem if double is not None
              else _output_problem(candidate.data, i, 'fo2', options, tau_box, delay_box))
    seeds = _spread(double_pole_seeds(candidate.fit['x'], candidate.problem, target, tau_box), MAX_DOUBLE_POLE_SEEDS)
    x, cost, converged = refine(target, np.array(seeds), tolerance=1e-8, keep=FINE_KEEP)
    best = int(np.argmin(cost))
    fit = {'x': x[best], 'cost': float(cost[best]), 'converged': bool(converged[best])}
    problem, fit, stats = _refine_until_precise(target, fit, i, candidate.data)
    trial = _Candidate(candidate.kind, 'fo2', problem, fit, stats, _fit_bic(problem, candidate.data, stats),
                       candidate.data)
    used = trial.bic < _rescored(candidate)
    done = {'from': candidate.structure, 'sse': [candidate.stats['sse'], stats['sse']], 'used': bool(used)}
    return (trial if used else candidate), done


def _whitened(candidate: _Candidate, i: int, options: IdentificationOptions, noise_rms: float) -> tuple:
    r"""
    The chosen fit of output i refitted by prediction error through a noise model, or as it is;
    and what was done (``strategy['noise_model']``).

    Output error is maximum likelihood for white measurement noise; with coloured noise in the
    loops it is neither efficient nor, in closed loop, consistent (the inputs carry the past
    noise, which the present noise is correlated with).  The noise model is an autoregression
    of the fit's own residuals on the sample rows (:func:`noise_autoregression`, BIC), the output
    refitted from the fit's solution through its inverse (:meth:`OutputProblem.whitened`), and
    both repeated while the residuals stay coloured, up to :data:`NOISE_MODEL_PASSES` times.

    The refit is kept where it explains the record in output error about as well as the
    output-error fit: by at most :math:`\chi^2_{p, 0.999}` times the noise's peak spectral
    density more cost (the output-error cost rises from its minimum by a quadratic form of the
    estimate's error, whose mean is at most p times that density), and never by more than
    :data:`AGREEMENT_MARGIN` of it, the margin the record and window fits are held to (a
    systematic residual, whose autoregression has a root near 1, would allow almost anything;
    measured: AR(1) noise of 0.5-0.9 in the loops raised it by 0.07-11 %, and the refit that
    raised it 11 % took Wood-Berry's g11 from 31 to 5 % e_f; a first order with delay fitted to
    the fractional G2 by 9 and 47 %, the second refused by the chi-square bound).  A residual
    that is not noise (a structure that does not hold, a nonlinear plant) fails that test and
    keeps the output-error fit.  A record without measurable noise is left as it is.
    """
    stats = candidate.stats
    info: dict = {'order': 0, 'used': False}
    if options.noise_model == 'off':
        info['why'] = 'off'
        return candidate, info
    if noise_rms < NOISE_FREE * stats['relay_signal_rms'] or stats['fit_percent'] >= EXACT_FIT_PERCENT:
        info['why'] = 'the record has no measurable noise'
        return candidate, info

    def raw_cost(c: _Candidate) -> float:
        w = c.problem.weights
        return float(np.sum((w * (c.problem.target - c.stats['yhat'])) ** 2))

    def autoregression(c: _Candidate) -> dict:
        resid = c.problem.target - c.stats['yhat']
        used = c.problem.weights > 0
        return noise_autoregression([resid[rows[used[rows]]] for rows in c.problem.ordered_rows()],
                                    NOISE_MODEL_ORDER)

    ar = autoregression(candidate)
    first = ar
    best = candidate
    for _ in range(NOISE_MODEL_PASSES):
        if ar['order'] == 0 or ar['residual_variance'] < COLOURED_GAIN * ar['variance']:
            break
        problem = candidate.problem.whitened(ar['coefficients'])
        x, cost, converged = batched_levenberg_marquardt(problem, best.fit['x'][None], iterations=FINE_ITERATIONS,
                                                         tolerance=1e-8)
        problem.evaluations += best.problem.evaluations
        fit = dict(candidate.fit, x=x[0], cost=float(cost[0]), converged=bool(converged[0]))
        best = replace(candidate, problem=problem, fit=fit,
                       stats=output_statistics(problem, x[0], i, candidate.data.relay_rows))
        info.update(order=int(ar['order']), coefficients=[float(a) for a in ar['coefficients']])
        ar = autoregression(best)
    if best is candidate:
        info['why'] = (f'the residuals are white enough (their variance '
                       f'{first["residual_variance"] / max(first["variance"], 1e-300):.3g} times the best '
                       f'autoregression\'s innovations, at most {COLOURED_GAIN:g})')
        return candidate, info
    p = len(candidate.problem.paths) + candidate.problem.size
    allowed = min(raw_cost(candidate) + chdtri(p, 1.0 - AGREEMENT_PROBABILITY) * first['peak'],
                  (1.0 + AGREEMENT_MARGIN) * raw_cost(candidate))
    info['output_error_cost_ratio'] = raw_cost(best) / max(raw_cost(candidate), 1e-300)
    info['allowed_ratio'] = float(allowed / max(raw_cost(candidate), 1e-300))
    if raw_cost(best) > allowed:
        info['why'] = (f'the fit through the noise model explains the record {info["output_error_cost_ratio"]:.3g} '
                       f'times worse in output error (allowed {info["allowed_ratio"]:.3g}): the residuals are not '
                       f'only noise; the output-error fit is kept')
        return candidate, info
    info['used'] = True
    info['why'] = (f'coloured residuals (AR({info["order"]})): fitted by prediction error through that noise model')
    return best, info


@dataclass(frozen=True)
class LagPairModel:
    """
    The model of a pair (a lag pair, or a mode pair of two double poles) from its parameters
    ``(K1, theta1, K2, theta2)`` (the second part's own ones: a tied delay is the first's), as its
    band and the result's covariances need it; its structure is ``fo1+fo1`` or ``fo2+fo2``.

    A class, not a closure, so that a result crosses to the fit's child process and back.
    """

    first: PathStructure
    second: PathStructure
    first_size: int
    tied: bool

    def __call__(self, p) -> FractionalModel:
        p = np.asarray(p, dtype=float)
        lead = p[1:1 + self.first_size]
        rest = p[2 + self.first_size:]
        if self.tied:
            rest = np.append(rest, lead[self.first.names.index('delay')])
        return FractionalModel.parallel(self.first.model(float(p[0]), lead),
                                        self.second.model(float(p[1 + self.first_size]), rest),
                                        structure=f'{self.first.structure}+{self.second.structure}')


def _band(candidate: _Candidate, j: int, block_width: float, second: int | None = None):
    """
    Element j of the candidate's output: its model, parameter covariance and 95 % band.

    ``second``: the path of the element's second lag (a lag pair), whose gain and parameters
    enter the element's model and covariance too.
    """
    stats = candidate.stats
    problem = candidate.problem
    path = problem.paths[j]
    q = stats['columns']
    starts = gain_columns(problem, q)
    gain = float(stats['gains'][j])
    theta = stats['params'][j]
    if second is None:
        index = list(range(starts[j], starts[j] + 1 + path.size))
        cov = stats['cov'][np.ix_(index, index)]
        model = path.model(gain, theta)
        w, wc = band_frequencies(model, block_width)
        radius = band_radius(path, gain, theta, cov, w)
        entry = (path, gain, theta, cov)
    else:
        own = [len(problem.own_names(k)) for k in (j, second)]
        index = [c for k, size in zip((j, second), own) for c in range(starts[k], starts[k] + 1 + size)]
        cov = stats['cov'][np.ix_(index, index)]
        model_of = LagPairModel(path, problem.paths[second], own[0], second in problem.tied)
        other = problem.paths[second]
        values = np.concatenate([[gain], theta[:own[0]],
                                 [float(stats['gains'][second])], stats['params'][second][:own[1]]])
        model = model_of(values)
        w, wc = band_frequencies(model, block_width)
        lower = np.concatenate([[-np.inf], path.lower[:own[0]], [-np.inf], other.lower[:own[1]]])
        upper = np.concatenate([[np.inf], path.upper[:own[0]], [np.inf], other.upper[:own[1]]])
        radius = band_radius_of(model_of, values, cov, w, lower, upper)
        entry = (model_of, values, cov)
    mag = np.abs(model.frequency_response(w))
    relative = radius / np.maximum(mag, 1e-300)
    band = {'frequencies': w, 'radius': radius, 'relative': relative, 'w_c': wc,
            'max_relative': float(np.max(relative)), 'probability': 0.95}
    return model, entry, band


def identify(record: Record, options: IdentificationOptions | None = None, *,
             progress: Callable[[str, float], None] | None = None, **overrides) -> IdentificationResult:
    """
    Identify g11, g12, g21, g22 from one relay record (Table 1 of the paper, steps 2-4); from a
    record of c loops (:attr:`Record.channels`), the c^2 elements g_ij, each output fitted over
    its c paths.

    Parameters
    ----------
    record : Record
    options : IdentificationOptions, optional
    progress : callable, optional
        ``progress(stage, fraction)`` at each stage of the global search (screening, coarse
        refinement, re-screening rounds, fine refinement, per output, fit and structure), with
        the fraction of the whole identification done so far (0 to 1); ``'done', 1.0`` at the end.
    **overrides
        Fields of :class:`IdentificationOptions` to change, e.g. ``structure='fo2'``.

    Returns
    -------
    IdentificationResult
        ``result.ok`` is False, and ``result.reasons`` says why, when the model must not be used.

    """
    started = time.perf_counter()
    options = replace(options or IdentificationOptions(), **overrides)
    prep = prepare(record, options)
    h = prep.h
    h_fine = h / prep.ratio
    # no time constant below two sample periods: faster dynamics are not in the record, and a
    # term at the grid's own resolution fitted the grid's error instead (measured: a double
    # pole whose second term sat at one grid step, its samples 3 % off on a grid twice as fine)
    tau_box = options.bounds.tau or (max(2.0 * record.sample_time, h_fine, 1e-6), 5.0 * prep.window[1])
    delay_box = options.bounds.delay or (0.0, 0.25 * prep.window[1])
    kinds = [k for k in ('window', 'window_past', 'record') if k in prep.problems]
    n_struct = 2 if options.structure in ('auto', 'fo2') else 1
    models, fits, covariances, uncertainty = {}, {}, {}, {}
    reasons: list[str] = []
    notes: list[str] = list(prep.notes)
    strategies = {}
    m = prep.window_samples
    start, length = prep.window
    ts = record.sample_time
    in_window = (record.t >= start - 1e-9 * ts) & (record.t < start + length - 1e-9 * ts)
    window_outputs, window_model = [], []
    segments_out = {}
    floor = noise_floor(record.y[in_window], record.t[in_window])
    channels = record.channels
    unknown = sorted(set(options.fixed_delays) - set(element_names(channels)))
    if unknown:
        raise IdentificationError(f'fixed_delays names {", ".join(unknown)}, which a record of {channels} loops '
                                  f'does not have (its elements: {", ".join(element_names(channels))})')
    separable = channels == 1 or abs(prep.input_correlation) <= INPUT_COLLINEAR_LIMIT
    for i in range(channels):
        label = f'y{i + 1}'
        fitted = {}
        seeds: dict = {}
        for n_kind, kind in enumerate(kinds):
            def stage_for(structure, n_kind=n_kind, kind=kind):
                if progress is None:
                    return None
                share = 1.0 / (channels * len(kinds) * n_struct)
                index = n_kind * n_struct + (1 if structure == 'fo2' and n_struct == 2 else 0)
                shown = 'window, its past unknown' if kind == 'window_past' else kind
                return functools.partial(_progress_stage, progress, f'{label} {shown} {structure}',
                                         i / channels + share * index, share)
            fitted[kind] = _fit_structures(prep.problems[kind], i, options, tau_box, delay_box, seeds, stage_for)
            # the record fit also starts from the window fit's solutions
            seeds = {s: [c.fit['x']] for s, c in fitted[kind].items()}
            if kind == 'window_past':
                # The window with its past unknown, searched from the settled window's solutions
                # too (it holds them: its extra input steps are linear), is the window's fit.  Its
                # own search alone is the more chaotic one: on a noise-free corpus record logged at
                # the step (2154000) it ended with y2's window explained to 13 %, the settled
                # window's fit to 99.99 %.
                fitted['window'] = fitted.pop('window_past')
        chosen, strategy, choice_notes = _choose(fitted, i, floor[i], options, h)
        chosen = _hopped(chosen, i, options, floor[i])
        chosen, strategy['mixtures_searched'] = _mixed_searched(chosen, i, options, floor[i], tau_box, delay_box,
                                                                h, separable)
        chosen, strategy['restarts'] = _restarted(chosen, i, options, floor[i])
        chosen, nested = _nested_refit(chosen, fitted, i, options, tau_box, delay_box)
        if nested is not None:
            strategy['nested_refit'] = nested
        chosen, densified = _past_densified(chosen, i, floor[i])
        if densified is not None:
            strategy['denser_past'] = densified
            if densified['used']:
                before, after = densified['relay_rms']
                notes.append(f'{label}: the inputs before its fit\'s start taken as steps at '
                             f'{max(densified["denser"])} lead times instead of {max(densified["leads"])} '
                             f'(twice as many per octave), which '
                             f'lowered what the fit leaves of the relay window from {before:.3g} to {after:.3g} (RMS)')
        chosen, strategy['noise_model'] = _whitened(chosen, i, options, floor[i])
        chosen, strategy['grid_refinement'] = _grid_polished(chosen, i, record)
        strategy['hopped'] = bool(chosen.fit.get('hopped', False))
        strategies[label] = strategy
        kept_despite = strategy['chosen'] == 'record' and not strategy.get('agreement', {}).get('agree', True)
        disagreement = _parts_disagree(chosen, fitted, label, kept_despite)
        if disagreement:
            reasons.append(disagreement)
        notes.extend(choice_notes)
        stats, problem, fit, data = chosen.stats, chosen.problem, chosen.fit, chosen.data
        converged = fit['converged'] and stats['fit_percent'] >= MIN_FIT_PERCENT
        message = 'converged' if fit['converged'] else 'the local fit reached its iteration limit'
        if stats['fit_percent'] < MIN_FIT_PERCENT:
            message = f'poor fit ({stats["fit_percent"]:.1f} % < {MIN_FIT_PERCENT:g} %)'
        if not converged:
            reasons.append(f'{label}: {message}')
        # Explained as far as the noise allows.
        noise_rms = floor[i]
        unexplained = stats['relay_rms']
        signal = stats['relay_signal_rms']
        if unexplained > NOISE_MARGIN * noise_rms and unexplained > UNEXPLAINED_LIMIT * signal:
            reasons.append(f'{label}: the model leaves {100 * unexplained / signal:.1f} % (RMS) of the relay window '
                           f'unexplained where the record\'s noise is {100 * noise_rms / signal:.2f} %: it misses '
                           f'part of the response (another structure, such as an element with a zero: lag_pairs fits '
                           f'one as two lags in parallel; an element with two modes: mode_pairs fits one as two '
                           f'double poles; a nonlinear plant, a disturbance, or parts of the record that disagree)'
                           + ('' if options.restarts or _unknown_past(chosen) else '; on a linear plant the search '
                              'may have missed the minimum: restarts = 2 searches again from other starts'))
        params = {}
        pairs = _pair_paths(options, i, channels)
        for j in range(channels):
            name = f'g{i + 1}{j + 1}'
            theta = stats['params'][j]
            second = channels + pairs.index(j) if j in pairs else None
            model, cov_entry, band = _band(chosen, j, h, second)
            models[name] = model
            covariances[name] = cov_entry
            uncertainty[name] = band
            params.update(problem.paths[j].readable(float(stats['gains'][j]), theta, name))
            path = problem.paths[j]
            at_bound = [n for n, v, lo, hi in zip(path.names, theta, path.lower, path.upper)
                        if min(v - lo, hi - v) < 1e-6 * (hi - lo) and n != 'order_gap']
            if second is not None:
                other = problem.paths[second]
                theta2 = stats['params'][second]
                part = path_label(problem, i, second)
                readable = other.readable(float(stats['gains'][second]), theta2, part)
                readable.pop(f'{part}.delay', None)
                params.update(readable)
                at_bound += [f'{part[len(name) + 1:]}.{n}' for n, v, lo, hi in zip(problem.own_names(second), theta2,
                                                                                   other.lower, other.upper)
                             if min(v - lo, hi - v) < 1e-6 * (hi - lo)]
            if at_bound:
                notes.append(f'{name}: {", ".join(at_bound)} at the search bound; widen the bounds '
                             f'or the data may not determine it')
            if band['max_relative'] > UNCERTAINTY_LIMIT:
                k = int(np.argmax(band['relative']))
                reasons.append(
                    f'{name}: the frequency response is uncertain by up to {100 * band["max_relative"]:.0f} % '
                    f'(95 % band) between 0 and w_c = {band["w_c"]:.4g} rad/s (at {band["frequencies"][k]:.4g} '
                    f'rad/s; {100 * band["relative"][0]:.0f} % at 0, the static gain): the record does not '
                    f'determine it to {100 * UNCERTAINTY_LIMIT:.0f} %')
        if abs(stats['path_corr']) > PATH_CORRELATION_LIMIT:
            a, b = (path_label(problem, i, k) for k in stats['path_pair'])
            same = b in (f'{a}.lag2', f'{a}.mode2')
            notes.append(f'{label}: the responses of {"its two" if len(problem.paths) == 2 else "two of its"} paths '
                         f'are nearly collinear (corr {stats["path_corr"]:.3f}); {a} and {b} are hard to separate '
                         f'from this record: ' + ('the two parts of the pair are alike (one may be enough)'
                                                  if same else 'make the two relay excitations differ'))
        q, q_limit = stats['whiteness']
        if q > q_limit and stats['fit_percent'] < EXACT_FIT_PERCENT:
            notes.append(f'{label}: the residuals are not white (Ljung-Box Q = {q:.0f} > {q_limit:.0f}): '
                         f'expected on a nonlinear plant or with coloured noise; otherwise the model misses '
                         f'dynamics or the data hold disturbances')
        fits[label] = OutputFit(label, chosen.structure, stats['cost'], stats['e_t'], stats['fit_percent'], converged,
                                str(message), params, stats['se'], stats['gain_rel'], stats['path_corr'],
                                stats['cond'], problem.evaluations, chosen.kind, stats['relay_fit_percent'])
        # The relay window's samples, as deviations from the steady state before it.
        rows = data.relay_rows
        seg = data.segments[0]
        y_ss = prep.relay_ss[1][i]
        window_outputs.append(problem.target[rows] + seg.y_ref[i] - y_ss)
        window_model.append(stats['yhat'][rows] + seg.y_ref[i] - y_ss)
        for s in data.segments:
            segments_out[(s.kind, s.start)] = {'kind': s.kind, 'start': s.start, 'length': s.length}
    ua, ub = (f'u{k + 1}' for k in prep.input_pair)
    if channels > 1 and abs(prep.input_correlation) > INPUT_COLLINEAR_LIMIT:
        # one input is a multiple of the other: no record of them can tell g_i1 from g_i2
        reasons.insert(0, f'{ua} and {ub} move together over the window (corr {prep.input_correlation:.4f}): the '
                          f'record cannot separate the two paths into each output; excite the loops differently')
    elif channels > 1 and abs(prep.input_correlation) > INPUT_CORRELATION_LIMIT:
        notes.insert(0, f'{ua} and {ub} are nearly collinear over the window (corr {prep.input_correlation:.3f}); '
                        f'the record can hardly separate the paths into each output')
    kinds = {f.structure for f in fits.values()}
    structure = kinds.pop() if len(kinds) == 1 else 'mixed'
    if '/' in structure:
        structure = 'mixed'
    if progress is not None:
        progress('done', 1.0)
    return IdentificationResult(
        models=models, fits=fits, samples=m, block_width=h, sample_time=record.sample_time,
        window_start=start, window=length, t0=record.t0, structure=structure,
        input_correlation=prep.input_correlation, input_correlations=prep.input_correlations,
        steady_state={'u': prep.relay_ss[0].tolist(), 'y': prep.relay_ss[1].tolist()},
        segments=sorted(segments_out.values(), key=lambda s: s['start']),
        warnings=reasons + notes, elapsed=time.perf_counter() - started, options=options,
        block_time=record.t[in_window], block_inputs=record.u[in_window] - prep.relay_ss[0],
        block_outputs=np.column_stack(window_outputs), block_model=np.column_stack(window_model),
        block_mask=np.ones(int(in_window.sum()), bool),
        reasons=reasons, notes=notes, strategy=strategies, uncertainty=uncertainty, covariances=covariances)
