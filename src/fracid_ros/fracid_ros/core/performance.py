r"""
Setpoint-step sequences and their performance.

The performance of a setpoint-step sequence (loop 1 steps, then loop 2, ..., then loop n, each
loop's error counted over the whole sequence, so the interaction is in it): the integrated absolute error
:math:`\mathrm{IAE}_i = h \sum_k |r_{i,k} - y_{i,k}|`, the overshoot of each loop's own step,
the peak interaction, the control effort and the time at an input limit.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fracid_ros.core.closed_loop import ClosedLoopResponse
from fracid_ros.core.closed_loop import simulate_loops
from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import MAX_LOOPS
from fracid_ros.core.pid import _finite
from fracid_ros.core.robustness import _encirclements
from fracid_ros.core.robustness import _loop_sensitivities
from fracid_ros.core.robustness import pid_frequency_response
from fracid_ros.core.sampled_plant import SampledPlant
from fracid_ros.core.sampled_plant import _next_pow2

__all__ = ['IaeInterval', 'Performance', 'StepSequence', 'iae_interval', 'performance', 'performance_arrays']

#: Plants drawn inside the bands for :func:`iae_interval` (four structured, the rest random).
BAND_DRAWS = 24


@dataclass(frozen=True)
class StepSequence:
    """
    Setpoint steps of the n loops in turn (n = ``len(amplitudes)``): loop 1 by ``amplitudes[0]``
    at ``lead``, loop 2 by ``amplitudes[1]`` one ``segment`` later, ..., loop n at
    ``lead + (n - 1) segment``; ``n segment + lead`` long.  Deviations from the operating point,
    by loop.
    """

    amplitudes: tuple = (1.0, 1.0)
    segment: float = 100.0
    lead: float | None = None        # None: one sample

    def __post_init__(self) -> None:
        try:
            amps = tuple(_finite('StepSequence.amplitudes', a) for a in self.amplitudes)
        except TypeError:
            raise ValueError(f'StepSequence.amplitudes must be a sequence of one value per loop; '
                             f'got {self.amplitudes!r}') from None
        if not 1 <= len(amps) <= MAX_LOOPS or not all(amps):
            raise ValueError(f'StepSequence.amplitudes needs one non-zero value per loop (two for TITO, at most '
                             f'{MAX_LOOPS}); got {self.amplitudes!r}')
        object.__setattr__(self, 'amplitudes', amps)
        seg = _finite('StepSequence.segment', self.segment)
        if seg <= 0:
            raise ValueError(f'StepSequence.segment must be > 0; got {self.segment!r}')
        object.__setattr__(self, 'segment', seg)
        if self.lead is not None and _finite('StepSequence.lead', self.lead) < 0:
            raise ValueError(f'StepSequence.lead must be >= 0; got {self.lead!r}')

    @property
    def n(self) -> int:
        """The number of loops."""
        return len(self.amplitudes)

    def indices(self, h: float) -> tuple:
        """Sample indices of the n steps and the length N: ``(k_1, ..., k_n, N)``."""
        lead = max(1, int(round((self.lead if self.lead is not None else h) / h)))
        seg = int(round(self.segment / h))
        return tuple(lead + i * seg for i in range(self.n + 1))

    def setpoints(self, h: float) -> np.ndarray:
        """(n, N) setpoint deviations by loop."""
        *ks, n = self.indices(h)
        r = np.zeros((self.n, n))
        for i, k in enumerate(ks):
            r[i, k:] = self.amplitudes[i]
        return r

    def to_dict(self) -> dict:
        return {'amplitudes': list(self.amplitudes), 'segment': self.segment, 'lead': self.lead}


@dataclass(frozen=True)
class Performance:
    """
    Time-domain figures of a step sequence, by loop.

    ``iae``: :math:`h\\sum_k |r_k - y_k|` over the whole sequence; ``overshoot``: percent of the
    loop's own step; ``interaction``: the peak deviation of the loop while another loop
    steps, relative to that loop's step (the largest over the other loops); ``u_peak``: max :math:`|\\tilde u|`;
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
    """The figures of :class:`Performance` as arrays (B, n) for a batch response (B, n, N)."""
    h = loops.sample_time
    y = resp.y if resp.y.ndim == 3 else resp.y[None]
    u = resp.u if resp.u.ndim == 3 else resp.u[None]
    r = np.broadcast_to(resp.r, y.shape)
    idx = steps.indices(h)
    loops_n = steps.n
    if y.shape[1] != loops_n:
        raise ValueError(f'the response has {y.shape[1]} loops, the step sequence {loops_n}')
    amps = np.array(steps.amplitudes)
    e = r - y
    finite = np.all(np.isfinite(y), axis=(1, 2)) & np.all(np.isfinite(u), axis=(1, 2))
    with np.errstate(all='ignore'):
        iae = h * np.sum(np.abs(e), axis=-1)
        own = [slice(idx[i], idx[i + 1]) for i in range(loops_n)]
        overshoot = np.stack([100.0 * np.maximum(np.max(y[:, i, own[i]], axis=-1) / amps[i] - 1.0, 0.0)
                              if amps[i] > 0 else
                              100.0 * np.maximum(np.min(y[:, i, own[i]], axis=-1) / amps[i] - 1.0, 0.0)
                              for i in range(loops_n)], axis=-1)
        if loops_n == 1:
            inter = np.zeros((y.shape[0], 1))
        else:
            inter = np.stack([np.max(np.stack([np.max(np.abs(e[:, i, own[j]]), axis=-1) / abs(amps[j])
                                               for j in range(loops_n) if j != i]), axis=0)
                              for i in range(loops_n)], axis=-1)
        u_peak = np.max(np.abs(u), axis=-1)
        u_var = np.sum(np.abs(np.diff(u, axis=-1)), axis=-1)
        lim = loops.deviation_limits
        tol = 1e-9 * np.maximum(1.0, np.abs(np.where(np.isfinite(lim), lim, 0.0)))
        at = (u <= (lim[:, 0] + tol[:, 0])[None, :, None]) | (u >= (lim[:, 1] - tol[:, 1])[None, :, None])
        sat = h * np.sum(at, axis=-1)
        run = h * _longest_run(at) if np.any(at) else np.zeros(at.shape[:-1])
        settled = np.stack([np.abs(e[:, i, idx[i + 1] - 1]) / abs(amps[i]) for i in range(loops_n)], axis=-1)
    bad = ~finite
    for arr in (iae, overshoot, inter, u_peak, u_var, settled):
        arr[bad] = np.inf
    return {'iae': iae, 'overshoot': overshoot, 'interaction': inter, 'u_peak': u_peak, 'u_variation': u_var,
            'saturation': sat, 'saturation_run': run, 'settled': settled, 'finite': finite}


def performance(resp: ClosedLoopResponse, steps: StepSequence, loops: LoopSettings) -> Performance:
    """The :class:`Performance` of one response (n, N)."""
    a = performance_arrays(resp, steps, loops)
    return Performance(*(tuple(float(v) for v in a[k][0]) for k in (
        'iae', 'overshoot', 'interaction', 'u_peak', 'u_variation', 'saturation', 'saturation_run', 'settled')),
        finite=bool(a['finite'][0]))


@dataclass(frozen=True)
class IaeInterval:
    r"""
    The range of the predicted IAE over plants drawn inside the model's uncertainty bands (:func:`iae_interval`).

    ``low`` and ``high`` by loop and ``total_low``, ``total_high`` (of :math:`\sum_i \mathrm{IAE}_i`,
    the figure ``Performance.iae_total`` predicts), over the nominal model and ``draws`` plants;
    ``unstable``: how many of them the PIDs do not stabilise (their IAE is inf); ``reason``: why
    the interval is unbounded, when it is.
    """

    low: tuple
    high: tuple
    total_low: float
    total_high: float
    draws: int
    unstable: int
    reason: str = ''

    def to_dict(self) -> dict:
        def finite(v):
            return v if math.isfinite(v) else None
        return {'low': [finite(v) for v in self.low], 'high': [finite(v) for v in self.high],
                'total_low': finite(self.total_low), 'total_high': finite(self.total_high), 'draws': self.draws,
                'unstable': self.unstable, 'reason': self.reason}


def _minimum_phase(magnitude: np.ndarray, size: int) -> np.ndarray:
    r"""
    The minimum-phase spectrum (``size // 2 + 1`` points of an rfft) of the given magnitude on the same points.

    The real cepstrum of :math:`\log|W|` folded onto positive quefrencies (Oppenheim and Schafer,
    *Discrete-Time Signal Processing*, sec. 13.8): :math:`W = \exp(\mathrm{rfft}(\hat c))`.
    """
    peak = float(np.max(magnitude))
    if peak == 0:
        return np.zeros(magnitude.shape, dtype=complex)
    cep = np.fft.irfft(np.log(np.maximum(magnitude, 1e-12 * peak)), size)
    fold = np.zeros(size)
    fold[0] = cep[0]
    fold[1:size // 2] = 2.0 * cep[1:size // 2]
    fold[size // 2] = cep[size // 2]
    return np.exp(np.fft.rfft(fold))


def _band_draws(names, draws: int, seed: int) -> list:
    """(sign, all-pass pole or None) per element name for each draw: four structured, the rest random."""
    diagonal = {name: name[1] == name[2] for name in names}
    out = [{n: (1.0, None) for n in names}, {n: (-1.0, None) for n in names},
           {n: (1.0 if diagonal[n] else -1.0, None) for n in names},
           {n: (-1.0 if diagonal[n] else 1.0, None) for n in names}][:draws]
    rng = np.random.default_rng(seed)
    while len(out) < draws:
        out.append({n: (float(rng.choice((-1.0, 1.0))), float(rng.uniform(-0.8, 0.8))) for n in names})
    return out


def iae_interval(models, loops: LoopSettings, steps: StepSequence, bands, plant: SampledPlant, data,
                 nominal: Performance, draws: int = BAND_DRAWS, seed: int = 0) -> IaeInterval:
    r"""
    The predicted IAE of ``loops.pids`` over plants drawn inside each element's uncertainty band.

    Each drawn plant perturbs every element multiplicatively, :math:`G'_{d,ij} = G_{d,ij}
    (1 + s_{ij} W_{ij} A_{ij})`: :math:`W_{ij}` the causal minimum-phase filter whose magnitude is
    the band's relative radius :math:`
ho_{ij}(\omega)` (:meth:`UncertaintyBands.relative_radius`,
    on an FFT grid of four times the sequence), :math:`s_{ij} = \pm 1`, and :math:`A_{ij}` 1 or a
    first-order all-pass :math:`(z^{-1} - lpha)/(1 - lpha z^{-1})` with :math:`lpha` uniform
    in (-0.8, 0.8).  So every drawn element lies on the boundary of its band at every frequency
    (:math:`|G' - G| = 
ho|G|`, the disc of the worst-case Ms), is causal, and keeps the nominal's
    delay.  The first four draws are structured (all :math:`s = +1`; all -1; +1 on the diagonal
    and -1 off it; the reverse, with :math:`A = 1`), the others random (seeded).  Each draw's
    closed loop is checked by the generalised Nyquist criterion on the grid of ``data`` and, when
    stable, simulated as the nominal is (:func:`fracid_ros.core.closed_loop.simulate_loops`).

    What it is: the range of the prediction over a finite set of plants consistent with the
    bands, the nominal included; its ends are lower bounds of the range over the whole band
    (more draws widen it).  What it is not: a confidence interval: the draws are not weighted by
    the identification's probability, and each sits at the full 95 % radius at every frequency at
    once, which a per-frequency band does not imply (so it is wide in magnitude); it does not
    hold the mismatch of a nonlinear plant or of a wrong structure that the band itself misses.
    """
    h = loops.sample_time
    r = steps.setpoints(h)
    length = r.shape[1]
    names = sorted(models)
    size = _next_pow2(4 * length)
    wq = 2.0 * math.pi * np.arange(size // 2 + 1) / (size * h)
    filters, on_grid = {}, {}
    for name in names:
        rho = bands.relative_radius(name, models[name], wq)
        if not np.all(np.isfinite(rho)):
            inf = (math.inf,) * loops.n
            return IaeInterval(inf, inf, math.inf, math.inf, 0, 0,
                               f'the uncertainty band of {name} is unbounded: the IAE is not bounded by the band')
        spectrum = _minimum_phase(rho, size)
        filters[name] = np.fft.irfft(spectrum, size)[:length]
        on_grid[name] = np.interp(data.w, wq, spectrum.real) + 1j * np.interp(data.w, wq, spectrum.imag)
    pulses = plant.pulses[:, :, :length]
    n = loops.n
    c = [pid_frequency_response(p, data.w, h)[None] for p in loops.pids]
    integrators = sum(int(p.ki != 0) for p in loops.pids)
    q = np.exp(-1j * data.w * h)
    iae = [np.asarray(nominal.iae, dtype=float)]
    unstable = 0
    for draw in _band_draws(names, draws, seed):
        perturbed = pulses.copy()
        factor = {}
        for name in names:
            o, i = int(name[1]) - 1, int(name[2]) - 1
            sign, alpha = draw[name]
            if alpha is None:
                kernel, allpass = filters[name], 1.0
            else:
                impulse = np.concatenate([[-alpha], (1.0 - alpha * alpha) * alpha ** np.arange(length - 1)])
                kernel = causal_convolve(impulse, filters[name], length)
                allpass = (q - alpha) / (1.0 - alpha * q)
            perturbed[o, i] += sign * causal_convolve(pulses[o, i], kernel, length)
            factor[name] = 1.0 + sign * on_grid[name] * allpass
        g = np.array([[data.g[a, b] * factor[f'g{loops.pairing[a][0] + 1}{loops.pairing[b][1] + 1}']
                       for b in range(n)] for a in range(n)])
        _, det = _loop_sensitivities(g, c)
        if abs(float(_encirclements(det, integrators)[0])) >= 0.25:
            unstable += 1
            iae.append(np.full(n, math.inf))
            continue
        resp = simulate_loops(SampledPlant(perturbed, h), loops, r)
        perf = performance(resp, steps, loops)
        iae.append(np.asarray(perf.iae, dtype=float) if perf.finite else np.full(n, math.inf))
    iae = np.array(iae)
    totals = np.sum(iae, axis=1)
    reason = f'{unstable} of {draws} plants in the band are not stabilised by these gains' if unstable else ''
    return IaeInterval(tuple(float(v) for v in iae.min(axis=0)), tuple(float(v) for v in iae.max(axis=0)),
                       float(totals.min()), float(totals.max()), int(draws), unstable, reason)
