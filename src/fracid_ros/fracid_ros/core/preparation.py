r"""
Record preparation: what a record says about its own initial state, and the data of each fit.

A relay record has up to four parts: an initial rest (the process at rest before the setpoint
steps), the setpoint transient, steady levels (where the loops have settled, e.g. between
staggered or probe steps) and the relay window from t0.  What can be fitted depends on which of
them the record holds and which are trustworthy:

* the **window problem**: the relay window, from a stretch of the steady span before it (so
  the fit sees the level it starts from), plus one static equation per other steady level in
  the record, :math:`\bar y_s - y_{ref} = G(0)(\bar u_s - u_{ref})`, relative to the level before
  the window.  It needs the loops settled before the window; it does not need a rest.
* the **record problem**: the record from its initial rest through the relay window in one
  segment (or, when the record is far longer than the window, the transient as a second
  segment), plus the steady levels as static equations relative to the rest.  It needs a rest
  that is one: the inputs constant at the start *and* the outputs not moving before them
  (a strictly proper plant cannot answer an input before it changes; a record that starts at
  the setpoint step shows its inputs constant for a few samples only because the plant's dead
  time holds the outputs, and is not at rest, see :func:`initial_rest`).  A user who knows the
  state before the record can say so (``rest_before``).
* with neither (logging began after a step, and the relays joined before the loops settled):
  the **unknown past**.  Both problems start from an unknown state: the record from its first
  sample, the window from half a window before it, each with the inputs before it as input
  steps of free height at lead times before its start (:func:`_unknown_past_problem`): the
  initial state is estimated with the models.

Blocks are the record's samples (or ``M`` blocks over the window); a window need not hold a
power of two of them: the evaluation is a causal convolution (by FFT), and the dense Haar
reference pads to the next power of two without changing the first blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import math

import numpy as np

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.record import Record
from fracid_ros.core.record import STAMP_JITTER_NOTE
from fracid_ros.core.record import zoh_block_averages

MIN_WINDOW_SAMPLES = 32
REST_MIN_SAMPLES = 4        # an initial rest holds at least this many samples
PRE_WINDOW_FRACTION = 0.5   # the window problem starts this fraction of the window before it
PRE_WINDOW_MIN = 4          # and needs at least this many settled samples there
TRANSIENT_BLOCKS = 16       # the record segment's blocks, at most, per block of the relay window
RECORD_BLOCKS = 16384       # (or this many): longer records fit their transient as a second segment
SETTLED_DRIFT = 1e-3        # a pre-window span drifting by more than this fraction of the window's swing is not settled
NOISY = 1e-3                # (on a record whose sample-to-sample noise is below this fraction of it)
CREEP_FLOOR = 1e-6          # a drift below this fraction of the swing, noise-free, is no creep left to fit
STEADY_TOLERANCE = 0.001    # a steady span's signals stay within this fraction of their excursion
STEADY_MIN_SAMPLES = 20     # and hold at least this many samples (and 5 % of the span searched)
STEADY_DRIFT = 1e-4         # and drift by less than this fraction of the excursion
STEADY_CHANGE_DRIFT = 1e-3  # and than this fraction of the level's change
JITTER_OVERSAMPLE = 8       # grid steps per sample period, at least, on a record whose stamps jitter
STATIC_WEIGHT = 0.25        # residual weight of a steady span's static row per root of its samples


@dataclass(frozen=True)
class Segment:
    """One span of the record: the held inputs on a uniform grid and the output samples, as deviations."""

    kind: str                    # 'window', 'record' or 'transient'
    start: float                 # s, absolute
    length: float                # s
    inputs_fine: np.ndarray      # (c, grid): held inputs averaged over each grid step, c loops
    times: np.ndarray            # (n,) sample instants after the start, s
    outputs: np.ndarray          # (n, c) samples, deviations from y_ref
    in_window: np.ndarray        # (n,) the sample lies in the relay window
    u_ref: np.ndarray            # (c,)
    y_ref: np.ndarray            # (c,)
    free_level: bool = True      # the output level is fitted (False: the user gave it)
    free_input: bool = False     # the input level before the segment is fitted too
    past: tuple = ()             # lead times (s) of input steps of free height before the start (an unknown past)


@dataclass(frozen=True)
class Problem:
    """The data of one fit: its segments (on one grid), their samples, static rows, the relay window's rows."""

    kind: str                    # 'window' or 'record'
    h: float                     # block width of the window's M blocks, s
    ratio: int                   # grid steps per block
    grid: int                    # grid steps per segment
    segments: tuple
    static: tuple | None         # (du (r, c), dy (r, c), weight (r,), segment (r,))
    rest_assumed: bool = False   # the process taken as at rest just before the record, its levels unknown

    @property
    def h_fine(self) -> float:
        return self.h / self.ratio

    @property
    def levels(self) -> np.ndarray:
        return np.array([seg.free_level for seg in self.segments])

    @property
    def steps(self) -> np.ndarray:
        return np.array([seg.free_input for seg in self.segments])

    @property
    def leads(self) -> tuple:
        return tuple(seg.past for seg in self.segments)

    @property
    def relay_rows(self) -> np.ndarray:
        """Indices of the relay window's samples among the stacked rows (segment after segment)."""
        return np.flatnonzero(np.concatenate([seg.in_window for seg in self.segments]))

    @property
    def segment_of_rows(self) -> np.ndarray:
        return np.concatenate([np.full(len(seg.times), k) for k, seg in enumerate(self.segments)])

    def rows(self, i: int, weights: np.ndarray | None = None):
        """The samples of output i as :class:`fracid_ros.core.problem.SampleRows`."""
        from fracid_ros.core.problem import SampleRows
        time = np.concatenate([seg.times for seg in self.segments])
        value = np.concatenate([seg.outputs[:, i] for seg in self.segments])
        return SampleRows(self.segment_of_rows, time, value, np.ones(len(value)) if weights is None else weights)

    @property
    def inputs_fine(self) -> np.ndarray:
        return np.stack([seg.inputs_fine for seg in self.segments])


@dataclass(frozen=True)
class Prepared:
    """What :func:`prepare` found in the record: the window, the fits it allows, and why."""

    h: float
    ratio: int
    window: tuple                # relay window (start, length), s
    window_samples: int          # blocks M of the relay window
    problems: dict               # 'window', 'record' -> Problem (those the record allows); 'window_past':
    #                              the window with its past unknown, fitted after the settled window
    input_correlation: float     # corr(u1, u2) over the window (c loops: the pair of inputs most correlated)
    relay_ss: tuple              # steady state before the window (u (c,), y (c,))
    notes: list = field(default_factory=list)      # what the record handling decided, and why
    rest: int = 0                # samples of the initial rest (0: none)
    settled: bool = True         # the loops had settled before the window
    input_pair: tuple = (0, 1)   # the inputs of input_correlation (0-based)
    input_correlations: tuple = ()   # c > 2 loops: the c x c correlation matrix of the inputs over the window


def _segment(record: Record, kind: str, start: float, length: float, grid: int, h_fine: float,
             u_ref: np.ndarray, y_ref: np.ndarray, window: tuple, free_level: bool = True,
             free_input: bool = False, past: tuple = ()) -> Segment:
    t = record.t
    ts = record.sample_time
    inputs_fine = zoh_block_averages(t, record.u - u_ref, start, h_fine, grid).T
    inside = (t >= start - 1e-9 * ts) & (t < start + length - 1e-9 * ts) & (t <= start + grid * h_fine + 1e-9 * ts)
    times = np.maximum(t[inside] - start, 0.0)
    in_window = (t[inside] >= window[0] - 1e-9 * ts) & (t[inside] < window[0] + window[1] - 1e-9 * ts)
    return Segment(kind, start, length, inputs_fine, times, record.y[inside] - y_ref, in_window, u_ref, y_ref,
                   free_level, free_input or bool(past), tuple(past))


def inputs_on_finer_grid(record: Record, data: Problem, factor: int) -> np.ndarray:
    """
    The held inputs of ``data``'s segments averaged exactly over a grid ``factor`` times finer,
    (S, c, grid factor): where stamps jitter, a switch between grid instants enters each grid
    step as its average, so a finer grid holds it more exactly (repeating the averages does not).
    """
    h_fine = data.h_fine / factor
    return np.stack([zoh_block_averages(record.t, record.u - seg.u_ref, seg.start, h_fine, data.grid * factor).T
                     for seg in data.segments])


def noise_scale(values: np.ndarray) -> np.ndarray:
    """Robust sample-to-sample noise standard deviation per column (median absolute difference)."""
    if len(values) < 3:
        return np.zeros(values.shape[1:])
    return np.median(np.abs(np.diff(values, axis=0)), axis=0) / (0.6745 * math.sqrt(2.0))


def settling_time(record: Record, start: float, span: float) -> float:
    """
    Time after which the inputs stay at their steady state before ``start`` (s).

    An input has settled once it stays within 1 % of its excursion before the window, or within
    four standard deviations of its fluctuation over the last ``span`` s (noise fed back by the
    loops), of its mean over that span.
    """
    t = record.t
    before = t < start
    last = before & (t >= start - span)
    u_ss = record.u[last].mean(axis=0)
    excursion = np.ptp(record.u[before], axis=0)
    tol = np.maximum(0.01 * excursion, 4.0 * record.u[last].std(axis=0)) + 1e-12
    moving = np.flatnonzero(np.any(np.abs(record.u[before] - u_ss) > tol, axis=1))
    return float(t[moving[-1] + 1]) if moving.size else float(t[0])


def steady_spans(record: Record, t_from: float, t_until: float, skip_initial: bool = True) -> list[tuple[float, float]]:
    r"""
    The spans between ``t_from`` and ``t_until`` where the process rests at a level.

    Where the inputs *and* the outputs stay within :data:`STEADY_TOLERANCE` of their excursion
    over the searched span (plus four times the sample-to-sample noise) for at least a twentieth
    of it, the process rests; the later half of each such run (the slowest tails have died out
    there) is returned, as ``(start, end)`` times, unless (``skip_initial``) the inputs there are
    still at their values of ``t_from`` (the initial rest itself).
    """
    t = record.t
    span = (t >= t_from) & (t < t_until)
    n = int(span.sum())
    if n < 4 * STEADY_MIN_SAMPLES:
        return []
    ts = record.t[span]
    z = np.column_stack([record.u[span], record.y[span]])
    noise = noise_scale(z)
    tol = STEADY_TOLERANCE * np.ptp(z, axis=0) + 4.0 * noise + 1e-12
    width = max(STEADY_MIN_SAMPLES, n // 20)
    # A window is quiet when every signal stays within tol of the window's median.
    starts = np.arange(0, n - width + 1, max(1, width // 4))
    quiet = np.array([np.all(np.abs(z[k:k + width] - np.median(z[k:k + width], axis=0)) <= tol)
                      for k in starts])
    spans, k = [], 0
    while k < len(starts):
        if not quiet[k]:
            k += 1
            continue
        first = k
        while k + 1 < len(starts) and quiet[k + 1]:
            k += 1
        lo, hi = starts[first], starts[k] + width
        lo = lo + (hi - lo) // 2
        # Flat, not creeping: the two halves' means agree to STEADY_DRIFT of the excursion (a
        # slow tail still 0.1 % from its level is a static equation 0.1 % wrong, which on
        # noise-free data is all the residual there is).
        # The drift is also measured against the level's own change (the larger of the two
        # inputs', of the two outputs'): a PID's derivative kick at the step made an input's
        # range 150 times its change, and a span whose input still crept by 0.7 % of that
        # change passed as steady (measured on a strongly coupled record of fractional lags, PID
        # loops: its static equation was 1.7 % off for the true model, and the record fit took
        # a minimum with a cross path 100 % wrong).  G1's and the TRMS's steady spans drift by
        # 7e-4 and 2e-4 of their change at most.
        half = (hi - lo) // 2
        drift = np.abs(z[lo + half:hi].mean(axis=0) - z[lo:lo + half].mean(axis=0))
        change = np.abs(z[lo:hi].mean(axis=0) - z[0])
        c = record.channels
        scale = np.minimum(STEADY_DRIFT * np.ptp(z, axis=0),
                           STEADY_CHANGE_DRIFT * np.repeat([change[:c].max(), change[c:].max()], c))
        flat = np.all(drift <= scale + 3.0 * noise / math.sqrt(max(half, 1)) + 1e-12)
        moved = np.any(np.abs(z[lo:hi, :c].mean(axis=0) - z[0, :c]) > tol[:c])
        if flat and (moved or not skip_initial):
            spans.append((float(ts[lo]), float(ts[hi - 1]) + record.sample_time))
        k += 1
    return spans


def static_rows(record: Record, spans: list, u_ref: np.ndarray, y_ref: np.ndarray, segment: int = 0) -> tuple | None:
    r"""
    One static equation per output and steady span: :math:`\bar y - y_{ref} = G(0)\,(\bar u - u_{ref})`.

    Weighted as :data:`STATIC_WEIGHT` squared times the span's samples.  They pin the static
    gains, which the relay oscillation carries little of; on a lightly damped plant they also
    keep the fit from trading wrong static gains for ringing it cannot follow, because they ask
    for the level and not for the transient into it (measured on the TRMS yaw: both yaw paths'
    static gains wrong in sign without them, within 5 % of the linearisation's with them).
    ``y_ref`` is the level of ``segment``, which the fit adjusts: the rows share that level.

    Returns ``(du (r, c), dy (r, c), weight in samples (r,), segment (r,))`` or None.
    """
    rows = []
    for lo, hi in spans:
        inside = (record.t >= lo) & (record.t < hi)
        if inside.sum() >= 2:
            # Weighed as a fraction of its samples: a span is steady only to STEADY_DRIFT, and a
            # full weight lets that residual creep bias an otherwise exact fit (G1, noise-free).
            rows.append((record.u[inside].mean(axis=0) - u_ref, record.y[inside].mean(axis=0) - y_ref,
                         STATIC_WEIGHT ** 2 * float(inside.sum())))
    if not rows:
        return None
    return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows]), np.full(len(rows), segment))


#: Samples in a row beyond the tolerance that make a move (a signal leaving its rest).
MOVE_RUN = 3


def _first_sustained(beyond: np.ndarray, run: int = MOVE_RUN) -> int:
    """
    First index from which ``beyond`` holds ``run`` samples in a row; ``len(beyond)`` if never.

    A single sample beyond the tolerance is noise, not a move: with the noise fed back, a spike
    of a measured output moves the controller's command on the same sample, and the pair would
    read as an output that moved no later than its input (a record that does not start at rest).
    A step, or a transient, stays beyond it.
    """
    n = len(beyond)
    for k in np.flatnonzero(beyond):
        # a run, or a move that the end of the span cuts short
        if beyond[k:k + run].all():
            return int(k)
    return n


def initial_rest(record: Record) -> tuple[int, str | None]:
    """
    Samples at the start of the record during which the process rests, and why not if none.

    The inputs must not move (within 1e-3 of their range plus six times their sample-to-sample
    noise, around the median of the first four samples: noise fed back through the loops moves
    them from the first sample on; a move holds :data:`MOVE_RUN` samples in a row), *and* the
    outputs must not move before the inputs do.  A
    strictly proper plant answers an input change one sample later at the earliest; outputs
    that move while the inputs are still constant answer inputs from before the record (a
    record that starts at the setpoint step, or after it), and the record's first samples are
    not a rest even though its inputs hold still (the plant's dead time held the outputs).
    """
    pre = record.u[:record.index_t0]
    ypre = record.y[:record.index_t0]
    if len(pre) < REST_MIN_SAMPLES + 1:
        return 0, None
    noise = noise_scale(pre)
    tol = 1e-3 * np.ptp(record.u, axis=0) + 6.0 * noise + 1e-12
    rest = _first_sustained(np.any(np.abs(pre - np.median(pre[:4], axis=0)) > tol, axis=1))
    if rest < REST_MIN_SAMPLES:
        return 0, None
    ynoise = noise_scale(ypre)
    ytol = 1e-3 * np.ptp(record.y, axis=0) + 6.0 * ynoise + 1e-12
    first_y = _first_sustained(np.any(np.abs(ypre - np.median(ypre[:4], axis=0)) > ytol, axis=1))
    if first_y <= rest and rest < len(pre):
        return 0, (f'the outputs move at sample {first_y} while the inputs hold still until sample {rest}: '
                   f'the record does not start at rest (it starts at or after a step), so the state before '
                   f'it is unknown; give it (rest_before) if it is known')
    if first_y < rest:
        return 0, (f'the outputs move at sample {first_y} while the inputs hold still: the record does '
                   f'not start at rest')
    return rest, None


def _pre_window(record: Record, start: float, length: float, h: float,
                wanted: float | None) -> tuple[float, bool, str | None]:
    """Length of the settled span used before the window (a whole number of blocks), and whether it is settled."""
    t = record.t
    ts = record.sample_time
    available = start - float(t[0])
    t_settled = settling_time(record, start, min(20 * ts, available))
    span = min(PRE_WINDOW_FRACTION * length if wanted is None else wanted, start - t_settled)
    blocks = int(math.floor(span / h + 1e-9))
    if blocks * h < PRE_WINDOW_MIN * ts:
        return 0.0, False, (f'the inputs settle only {start - t_settled:.4g} s before the window: '
                            f'the window does not start from a steady state')
    span = blocks * h
    drift, swing, white, count = _span_drift(record, start, length, span)
    noise = white / math.sqrt(max(count // 2, 1))
    if np.any(drift > SETTLED_DRIFT * swing + 4.0 * noise):
        k = int(np.argmax(drift / swing))
        why = (f'y{k + 1} drifts by {100 * drift[k] / swing[k]:.1f} % of its swing over the {span:.4g} s before '
               f'the window')
        if np.all(white > NOISY * swing):
            # Noise fed back by the loops makes the process wander slowly: a drift of the
            # half-means says nothing about a transient left over, and the window fit (whose
            # input level before the span is free) is used, the verdict judging it.
            return span, True, why + ' (noise fed back by the loops, or the loops had not quite settled)'
        return span, False, why + ': the loops had not settled'
    return span, True, None


def _span_drift(record: Record, start: float, length: float, span: float) -> tuple:
    """
    Over ``span`` before the window: each output's drift (its half-means' difference), its swing
    over the window, its sample-to-sample noise (:func:`noise_scale`), and the span's samples.
    """
    t, ts = record.t, record.sample_time
    pre = (t >= start - span - 1e-9 * ts) & (t < start - 1e-9 * ts)
    win = (t >= start) & (t < start + length)
    z = record.y[pre]
    half = len(z) // 2
    swing = np.ptp(record.y[win], axis=0) + 1e-300
    if half == 0:
        return np.zeros(z.shape[1]), swing, np.zeros(z.shape[1]), len(z)
    drift = np.abs(z[half:].mean(axis=0) - z[:half].mean(axis=0))
    return drift, swing, noise_scale(z), len(z)


def _creeping(record: Record, start: float, length: float, span: float) -> bool:
    """
    Whether the outputs over ``span`` before the window still creep on a record without measurable noise.

    Noise-free: every output's sample-to-sample noise there is below :data:`NOISY` of its swing
    over the window; creeping: an output's half-means there differ by more than
    :data:`CREEP_FLOOR` of that swing.
    """
    drift, swing, white, count = _span_drift(record, start, length, span)
    if count < 4:
        return False            # nothing to tell the noise or a creep from
    return bool(np.all(white <= NOISY * swing) and np.any(drift > CREEP_FLOOR * swing))


def prepare(record: Record, options) -> Prepared:
    """
    Cut the relay window, find the rest and the steady levels, and form the data of each fit.

    Raises :class:`IdentificationError` for a window that holds too few samples, an input that
    does not move over it, or a record that allows no fit (no settled span before the window
    and no rest at its start).
    """
    ts = record.sample_time
    t = record.t
    notes = []
    if record.stamp_jitter > STAMP_JITTER_NOTE:
        dt = np.diff(t)
        notes.append(f'the sample stamps jitter: steps from {dt.min():.6g} to {dt.max():.6g} s around a mean of '
                     f'{ts:.6g} s (up to {100 * record.stamp_jitter:.1f} % of it); the inputs are taken as held '
                     f'between the actual stamps and the outputs as linear between them, nothing is resampled')
    start = record.t0 + float(options.start)
    start = float(t[np.argmin(np.abs(t - start))])       # windows start at a sample instant
    if start <= t[0]:
        raise IdentificationError(
            f'the window starts at {start:g} s, at or before the first sample ({t[0]:g} s): no sample '
            f'before it gives the steady state; start = {options.start} s relative to t0 = {record.t0:g} s')
    end = float(t[-1]) + ts                               # the last command is held one period
    length = options.window if options.window is not None else end - start
    length = min(length, end - start)
    n_window = int(round(length / ts))
    if n_window < MIN_WINDOW_SAMPLES:
        raise IdentificationError(
            f'the window holds {n_window} samples ({length:g} s from {start:g} s); '
            f'at least {MIN_WINDOW_SAMPLES} are needed')
    if options.samples is None:
        m_window = n_window
        h = ts                                            # one block per sample
        length = n_window * ts
    else:
        m_window = options.samples
        h = length / m_window
    if options.oversample is not None:
        ratio = max(1, options.oversample)
    else:
        ratio = 1 if h <= ts * (1 + 1e-9) else 1 << int(math.ceil(math.log2(h / ts - 1e-9)))
        if record.stamp_jitter > STAMP_JITTER_NOTE:
            # A held input that switches between grid instants enters as its exact average over
            # the grid step, which is first-order wrong in the step's width at every switch;
            # on uniform stamps every switch is on the grid.  Measured on a noise-free record
            # with 5 % jitter: worst e_f 1.7 % on the samples' grid, 0.65 % at 4 times finer,
            # 0.02 % at 8 (0.04 % for the same record with exact stamps); the fit takes 3.5 times
            # as long.
            ratio = max(ratio, JITTER_OVERSAMPLE)
    win = (t >= start) & (t < start + length)
    pre_span, settled, why = _pre_window(record, start, length, h, options.steady_window)
    creeping = _creeping(record, start, length, pre_span)
    if why:
        notes.append(why)
    pre = (t >= start - pre_span - 1e-9 * ts) & (t < start - 1e-9 * ts)
    if pre.sum() == 0:
        pre = t < start
        pre &= t >= t[pre][-1] - 1e-9 * ts if pre.any() else pre
    u_ss, y_ss = record.u[pre].mean(axis=0), record.y[pre].mean(axis=0)
    uw = record.u[win] - u_ss
    c = record.channels
    for j in range(c):
        if np.ptp(uw[:, j]) <= 1e-12 * (1 + np.max(np.abs(record.u[:, j]))):
            raise IdentificationError(
                f'u{j + 1} is constant over the window ({record.u[win][0, j]:g}): nothing identifies '
                + ' and '.join(f'g{i + 1}{j + 1}' for i in range(c)) + '; expected a relay excitation')
    corr, pair, correlations = 0.0, (0, min(1, c - 1)), ()
    if c > 1:
        # the pair of inputs that moves most nearly together (for two loops, corr(u1, u2))
        matrix = np.corrcoef(uw[:, 0], uw[:, 1]) if c == 2 else np.corrcoef(uw.T)
        for j in range(c):
            for k in range(j + 1, c):
                if (j, k) == (0, 1) or abs(matrix[j, k]) > abs(corr):
                    corr, pair = float(matrix[j, k]), (j, k)
        if c > 2:
            correlations = tuple(tuple(float(v) for v in row) for row in matrix)
    problems = {}
    # -- the window problem: from the settled span before the window, with the other levels
    if settled and options.transient != 'on':
        offset = int(round(pre_span / h))
        seg_start = start - offset * h
        m = offset + m_window
        # The input level before the window's segment is free: the loops' inputs fluctuate with
        # the noise they feed back (their mean over the span is uncertain), and a process that
        # has not quite settled (a fractional lag creeps for long) keeps answering inputs from
        # before the span; a step of the input level at the segment's start stands for both.
        window_seg = _segment(record, 'window', seg_start, offset * h + length, m * ratio, h / ratio, u_ss, y_ss,
                              (start, length), free_input=True)
        levels = [s for s in steady_spans(record, float(t[0]), seg_start - 1e-9 * ts, skip_initial=False)]
        static = static_rows(record, levels, u_ss, y_ss, segment=0)
        problems['window'] = Problem('window', h, ratio, m * ratio, (window_seg,), static)
    # -- the record problem: from the rest at the start
    rest = 0
    rested = False              # a rest of the record's own, at its start, or given
    assumed = False
    if options.transient != 'off':
        rest_before = getattr(options, 'rest_before', None)
        free = True
        free_input = False
        if rest_before is not None:
            record = with_rest_before(record, rest_before, max(REST_MIN_SAMPLES, int(math.ceil(h / ts)) + 1))
            rest = int(np.count_nonzero(record.t < t[0] - 0.5 * ts))
            u_rest = np.asarray(rest_before[:c], dtype=float)
            y_rest = np.asarray(rest_before[c:], dtype=float)
            free = False
            rested = True
            notes.append(f'the process rests at u = {_fmt(u_rest)}, y = {_fmt(y_rest)} before the record '
                         f'(as given): the record is fitted from its first sample')
        else:
            rest, why_not = initial_rest(record)
            rested = bool(rest)
            if why_not:
                notes.append(why_not)
            if rest:
                u_rest, y_rest = record.u[:rest].mean(axis=0), record.y[:rest].mean(axis=0)
                # inputs that move at rest (noise fed back by the loops): their mean over the rest
                # is uncertain, so the input level before the record is fitted too
                free_input = bool(np.any(np.ptp(record.u[:rest], axis=0) > 1e-9 * (1.0 + np.abs(u_rest))))
        first = float(record.t[0])
        if not rest and rest_before is None:
            # No rest at the start (logging began at or after a step): the earliest steady level
            # the record passes through before the window's own span is a rest too, and the
            # record from there (the next steps' transients, the later levels) carries what the
            # window does not.
            level = _earliest_level(record, start - pre_span if pre_span > 0 else start)
            if level is not None:
                lo, hi = level
                inside = (t >= lo) & (t < hi)
                u_rest, y_rest = record.u[inside].mean(axis=0), record.y[inside].mean(axis=0)
                free_input = bool(np.any(np.ptp(record.u[inside], axis=0) > 1e-9 * (1.0 + np.abs(u_rest))))
                first, rest = lo, int(inside.sum())
                notes.append(f'the record is fitted from its earliest steady level ({lo:.6g} s to {hi:.6g} s) as '
                             f'from a rest')
            elif 'window' in problems and options.transient != 'on':
                # Logging began at or after a step and the loops settled before the window.  A
                # record that begins at the step starts from a rest it does not show: the outputs
                # at their first sample, the inputs just before it unknown (a step of free height
                # at the first sample).  The record from there is fitted as from that rest, and
                # taken only where it explains the record before the window as well as the noise
                # allows and agrees with the window's own fit (`_choose`); logging that began
                # later in a transient fails that, and the model is the window's.  Measured on
                # the corpus: BENCHMARKS.md section 8, "Records that begin at the step".
                first, free_input, assumed = float(t[0]), True, True
                u_rest, y_rest = record.u[0], record.y[0]
        if rest or assumed:
            problem = _record_problem(record, options, start, length, m_window, h, ratio, first, u_rest, y_rest,
                                      free, problems.get('window'), u_ss, y_ss, pre_span, free_input)
            if problem is not None:
                problems['record'] = replace(problem, rest_assumed=assumed)
            if assumed:
                notes.append('the record does not start at rest: it is also fitted as from a rest just before its '
                             'first sample (as a record that begins at the setpoint step is), the inputs before it '
                             'fitted, and that fit is kept only where it explains the record and agrees with the '
                             'relay window\'s own')
        elif 'window' not in problems and rest_before is None and options.transient != 'on':
            # Logging began after a step and the loops had not settled before the window: the
            # inputs before the record are unknown, and with them the free response the record
            # starts with.  The record is fitted from its first sample with those inputs as
            # steps of free height before it (the initial state, estimated with the models).
            # The relay window, from half a window before it, with its past unknown too: its fit,
            # where the relay separates the paths, starts the record's (on a corpus record the
            # record's own search ended at 10^5 times the cost of the minimum the truth is in).
            # Only where nothing else can be fitted: beside a settled window's fit, on noisy
            # records logged late, the freedom of that past let wrong minima pass the verdict
            # (24 corpus records at 20 dB: 2 ok with 14 and 540 % e_f; BENCHMARKS.md section 8).
            before = min(int(round(PRE_WINDOW_FRACTION * length / h)), int(math.floor((start - first) / h + 1e-9)))
            problems['window'] = _unknown_past_problem(record, start, length, m_window, h, ratio, before,
                                                       'window')
            problem = _unknown_past_problem(record, start, length, m_window, h, ratio,
                                            int(math.floor((start - first) / h + 1e-9)))
            problems['record'] = problem
            seg = problem.segments[0]
            notes.append(f'the record does not start at rest and the loops had not settled before the window: '
                         f'the inputs before it are unknown, and the record is fitted from its first sample '
                         f'({seg.start:.6g} s) with them as {len(seg.past) + 1} input steps of free height up to '
                         f'{max(seg.past):.4g} s before it (its initial state estimated with the models)')
        elif options.transient == 'on':
            raise IdentificationError(
                'transient = on, but the record does not start at rest'
                + (f' ({notes[-1]})' if notes else f': the inputs move within its first {REST_MIN_SAMPLES} samples')
                + '; record from before the setpoint step, or give the state before it (rest_before)')
    if (settled and 'window' in problems and not rested and creeping
            and getattr(options, 'rest_before', None) is None and options.transient != 'on'):
        # No rest at the start, no measurable noise, and a drift before the window beyond
        # CREEP_FLOOR of the swing (a span truly at rest needs nothing): "settled" before the window means
        # drifting by less than SETTLED_DRIFT of the swing, and a fractional lag creeps for long
        # (its step response approaches the final value as a power of t, not exponentially), so
        # on an exact record what is left of the transient is most of what a settled window's fit
        # leaves, and the models take it up.  The window is also fitted with its past unknown
        # (`_unknown_past_problem`, which holds any leftover free response), from the settled
        # window's solutions (`identify`).  Measured on five noise-free corpus records logged
        # after the step, fitted from their true parameters: worst e_f 0.36-33.7 % with the
        # settled window, 0.03-0.73 % with its past unknown (BENCHMARKS.md section 8).  Not on
        # noisy records: there the leftover drifts are below the noise, and the freedom of that
        # past let wrong minima pass the verdict.
        before = int(round(pre_span / h))
        problems['window_past'] = _unknown_past_problem(record, start, length, m_window, h, ratio, before, 'window')
        notes.append(f'no rest before the window and no measurable noise: the relay window is also fitted from '
                     f'{before * h:.4g} s before it with the inputs before that unknown (what is left of the '
                     f'transient there), from the settled window\'s solutions, and that fit is the window\'s')
    if not problems:
        why = [n for n in notes if not n.startswith('the sample stamps jitter')]
        reason = '; '.join(why) if why else 'no settled span before the window'
        raise IdentificationError(
            f'the record allows no fit: the window does not start from a steady state and the record does not '
            f'start at rest ({reason}); record from before the setpoint step, or switch the relays in once '
            f'the loops have settled')
    return Prepared(h, ratio, (start, length), m_window, problems, corr, (u_ss, y_ss), notes, rest, settled, pair,
                    correlations)


#: input steps before a record whose past is unknown: at the record's length before its start, and
#: at halves of that down to a sample (the recent past finer, as a fading memory is)
PAST_STEPS = 8


def denser_past(data: Problem) -> Problem:
    r"""
    The same data with twice as many lead times per octave in each unknown past.

    Between consecutive leads :math:`L_k > L_{k+1}` their geometric mean
    :math:`\sqrt{L_k L_{k+1}}` joins, and one more below the shortest at the same ratio
    (leads at halves become leads at ratios of :math:`\sqrt 2`), each rounded to the grid.  The
    leads of before are among them, so the denser past holds every free response the other did.
    """
    h_fine = data.h_fine

    def denser(past: tuple) -> tuple:
        if not past:
            return past
        leads = sorted(past, reverse=True)
        ratio = leads[0] / leads[1] if len(leads) > 1 else 2.0
        middle = [math.sqrt(a * b) for a, b in zip(leads, leads[1:])] + [leads[-1] / math.sqrt(ratio)]
        rounded = {round(v / h_fine) * h_fine for v in middle}
        return tuple(sorted(set(past) | {v for v in rounded if v > 0.0}))
    return replace(data, segments=tuple(replace(seg, past=denser(seg.past)) for seg in data.segments))


def _unknown_past_problem(record: Record, start: float, length: float, m_window: int, h: float,
                          ratio: int, blocks: int, kind: str = 'record') -> Problem:
    r"""
    The record from ``blocks`` blocks before the window (its first sample), its inputs before that unknown.

    For :math:`t \ge 0` the output is the response to the recorded inputs plus the free response
    of the inputs before the record, :math:`\sum_j \int_{-\infty}^0 g_j(t - s) u_j(s) ds`.  An
    input constant between the leads :math:`0 < L_1 < \dots < L_K` (and before the last) gives
    :math:`\sum_k c_{jk} S_j(t + L_k)`, linear in the heights :math:`c_{jk}` and exact for any
    input that is, to the leads' resolution (:meth:`OutputProblem._step_rows`).  The longest lead
    is the segment's length (a longer past shows as a level and a slow drift the shorter leads
    hold), the others halve down to a sample: :data:`PAST_STEPS` of them.
    """
    t = record.t
    ts = record.sample_time
    blocks = min(blocks, TRANSIENT_BLOCKS * m_window)
    seg_start = start - blocks * h
    m = blocks + m_window
    span = m * h
    past = tuple(sorted({round(span / 2 ** k / ts) * ts for k in range(PAST_STEPS)} - {0.0}))
    inside = t >= seg_start - 1e-9 * ts
    u_ref, y_ref = record.u[inside][0], record.y[inside][0]
    seg = _segment(record, kind, seg_start, start + length - seg_start, m * ratio, h / ratio, u_ref, y_ref,
                   (start, length), free_input=True, past=past)
    spans = steady_spans(record, seg_start, start, skip_initial=False)
    return Problem(kind, h, ratio, m * ratio, (seg,), static_rows(record, spans, u_ref, y_ref, segment=0))


def _earliest_level(record: Record, before: float) -> tuple[float, float] | None:
    """The earliest steady span (``steady_spans``) that ends a transient before ``before`` (s), or None."""
    t = record.t
    spans = steady_spans(record, float(t[0]), before, skip_initial=False)
    ts = record.sample_time
    for lo, hi in spans:
        # a transient must follow it before `before`: the inputs move between its end and then
        after = (t >= hi) & (t < before - 1e-9 * ts)
        if after.sum() >= REST_MIN_SAMPLES and np.any(np.ptp(record.u[after], axis=0)
                                                     > 0.01 * np.ptp(record.u, axis=0) + 1e-12):
            return lo, hi
    return None


def _fmt(values) -> str:
    return '(' + ', '.join(f'{v:.6g}' for v in values) + ')'


def with_rest_before(record: Record, rest_before, count: int) -> Record:
    """The record with ``count`` samples of the given rest (u1, u2, y1, y2; u1..uc, y1..yc) before its first one."""
    values = np.asarray(rest_before, dtype=float)
    c = record.channels
    if values.shape != (2 * c,) or not np.all(np.isfinite(values)):
        names = 'u1, u2, y1, y2' if c == 2 else f'u1..u{c}, y1..y{c}'
        raise IdentificationError(f'rest_before must be {2 * c} finite numbers ({names}); got {rest_before!r}')
    ts = record.sample_time
    t = np.concatenate([record.t[0] - ts * np.arange(count, 0, -1), record.t])
    u = np.vstack([np.tile(values[:c], (count, 1)), record.u])
    y = np.vstack([np.tile(values[c:], (count, 1)), record.y])
    return Record.from_signals(t, u, y, t0=record.t0)


def _record_problem(record, options, start, length, m_window, h, ratio, first, u_rest, y_rest, free,
                    window_problem, u_ss, y_ss, pre_span, free_input=False):
    """The record from its rest through the window: one segment, or the transient as a second."""
    t = record.t
    ts = record.sample_time
    window = (start, length)
    # the segment starts at the first block boundary (counted back from the window) inside the record
    offset = int(math.floor((start - first) / h + 1e-9))
    seg_start = start - offset * h
    m = offset + m_window
    spans = steady_spans(record, first, start)
    if m <= max(TRANSIENT_BLOCKS * m_window, RECORD_BLOCKS) or window_problem is None:
        seg = _segment(record, 'record', seg_start, start + length - seg_start, m * ratio, h / ratio, u_rest, y_rest,
                       window, free, free_input)
        static = static_rows(record, spans, u_rest, y_rest, segment=0)
        return Problem('record', h, ratio, m * ratio, (seg,), static)
    # Too long for one segment: the transient from the rest until the inputs have settled is a
    # second segment (at most TRANSIENT_BLOCKS window lengths); what follows before the window is
    # steady and enters as static rows relative to the rest.
    t_settled = settling_time(record, start, min(20 * ts, start - float(t[0])))
    # half as long again as the inputs took to settle: the outputs' slow tails
    needed = int(math.ceil(1.5 * (t_settled - seg_start) / h)) + 1
    m_tr = min(TRANSIENT_BLOCKS * m_window, max(window_problem.grid // ratio, needed))
    grid = max(window_problem.grid, m_tr * ratio)
    t_len = min(start - seg_start, m_tr * h)
    wseg = window_problem.segments[0]
    window_seg = _segment(record, 'window', wseg.start, wseg.length, grid, h / ratio, u_ss, y_ss, window,
                          free_input=True)
    transient = _segment(record, 'transient', seg_start, t_len, grid, h / ratio, u_rest, y_rest, window, free,
                         free_input)
    steady = [(lo, hi) for lo, hi in spans if lo >= seg_start + t_len]
    if not steady:
        # what is left before the window is steady: its mean is one static equation per output
        steady = [(seg_start + t_len, start)]
    static = static_rows(record, steady, u_rest, y_rest, segment=1)
    return Problem('record', h, ratio, grid, (window_seg, transient), static)
