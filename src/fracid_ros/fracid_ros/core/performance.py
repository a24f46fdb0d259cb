r"""
Setpoint-step sequences and their performance.

The performance of a setpoint-step sequence (loop 1 steps, then loop 2, ..., then loop n, each
loop's error counted over the whole sequence, so the interaction is in it): the integrated absolute error
:math:`\mathrm{IAE}_i = h \sum_k |r_{i,k} - y_{i,k}|`, the overshoot of each loop's own step,
the peak interaction, the control effort and the time at an input limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fracid_ros.core.closed_loop import ClosedLoopResponse
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import MAX_LOOPS
from fracid_ros.core.pid import _finite

__all__ = ['Performance', 'StepSequence', 'performance', 'performance_arrays']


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
