"""
The figures of an identification and a short Markdown report (matplotlib, Agg, PNG).

The paper's pictures, for our results:

* :func:`plot_record`: the record with t0 marked and the fitted spans shaded (Figures 3, 12);
* :func:`plot_outputs`: measured and model outputs y1, y2 over the window (Figures 4, 5, 7, 8);
* :func:`plot_nyquist`: Nyquist plots of the four elements, with the truth where it is known
  and any other model set (Figures 6, 9), frequencies marked on the curves;

each for a plant of c loops too (c outputs and c inputs, the c^2 elements g11..gcc by rows);
* :func:`plot_bode`: the same as Bode plots;
* :func:`plot_validation`: measured and model outputs of a verification (Figure 13);
* :func:`write_identify_report`, :func:`write_compare_report`, :func:`write_validate_report`:
  ``report.md`` linking them.

matplotlib is imported when a figure is drawn, with the Agg backend (no display needed).
"""

from __future__ import annotations

import math
from pathlib import Path

from fracid_ros.core.identification import element_names
from fracid_ros.core.identification import ELEMENTS
from fracid_ros.core.record import format_time
import numpy as np

__all__ = ['NO_UNITS', 'input_label', 'output_label', 'percent', 'plot_bode', 'plot_nyquist', 'plot_outputs',
           'plot_record', 'plot_validation', 'write_compare_report', 'write_identify_report',
           'write_validate_report']

# Colours of measured data, our models, the truth and the other model sets, in that order.
MEASURED = '#555555'
MODEL = '#d62728'
TRUTH = '#1f77b4'
OTHERS = ('#2ca02c', '#9467bd', '#ff7f0e', '#8c564b', '#e377c2')
#: The identification's segments, as the report names them.
SEGMENTS = {'window': 'relay window from the steady span before it', 'relay': 'relay window',
            'record': 'from rest through the window', 'transient': 'setpoint transient'}


def _pyplot():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    return plt


def _legend_above(ax, ncol: int) -> None:
    # Above the axes, so that no curve is hidden (relay oscillations fill the whole panel).
    ax.legend(loc='lower left', bbox_to_anchor=(0.0, 1.0), ncol=ncol, fontsize=8, frameon=False,
              borderaxespad=0.2)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


# ------------------------------------------------------------------------------ figures
#: units of (outputs, inputs) when the record states none
NO_UNITS = (('', ''), ('', ''))


def _in(unit: str) -> str:
    return f' [{unit}]' if unit else ''


def _nth(values, i: int, default: str) -> str:
    # Names and units are stated for as many loops as the source knew (a CSV's defaults name two):
    # a loop beyond them has none.
    return values[i] if values and i < len(values) else default


def output_label(names, i: int, units=NO_UNITS) -> str:
    """'y1' or, when the plant names its outputs, 'pitch (y1)'; with its unit, 'pitch (y1) [rad]'."""
    name = _nth(names, i, f'y{i + 1}')
    return (name if name == f'y{i + 1}' else f'{name} (y{i + 1})') + _in(_nth(units[0], i, ''))


def input_label(i: int, units=NO_UNITS) -> str:
    """'u1', or 'u1 [V]' with its unit."""
    return f'u{i + 1}' + _in(_nth(units[1], i, ''))


def _colour(i: int) -> str:
    """The colour of loop i's signals: those of a TITO plant first, as they always were."""
    return ((MODEL, TRUTH) + OTHERS)[i % (2 + len(OTHERS))]


def _elements(models: dict) -> tuple:
    """The element names of a model set by rows, and the number of loops: ``(names, c)``."""
    c = math.isqrt(len(models))
    return element_names(c), c


def plot_record(t, u, y, t0: float | None, path, *, title: str = 'Record', window=None,
                segments=(), names=('y1', 'y2'), units=NO_UNITS) -> Path:
    """
    The record: outputs above, inputs below, t0 marked, the identification window shaded.
    ``units`` are the (outputs', inputs') units the record states, for the axes.

    ``window`` is ``(start, length)`` in s; ``segments`` the identification's segments
    (``{'kind', 'start', 'length'}``), of which a ``transient`` or ``record`` segment is shaded
    lighter as the setpoint transient fitted with the window.
    """
    plt = _pyplot()
    c = np.shape(u)[1]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.4), sharex=True)
    for ax, values, name in ((axes[0], y, 'y'), (axes[1], u, 'u')):
        for i in range(c):
            ax.plot(t, values[:, i], lw=0.9, color=_colour(i),
                    label=f'{output_label(names, i, units)}, {input_label(i, units)}' if name == 'y' else None)
        ax.set_ylabel('outputs ' + ', '.join(output_label(names, i, units) for i in range(c)) if name == 'y'
                      else 'inputs ' + ', '.join(input_label(i, units) for i in range(c)) + ' (applied)')
        ax.grid(alpha=0.3)
    for ax in axes:
        for seg in segments:
            if seg['kind'] in ('transient', 'record'):
                end = seg['start'] + seg['length']
                if window is not None:
                    end = min(end, window[0])
                ax.axvspan(seg['start'], end, color='#ffd27f', alpha=0.25, lw=0,
                           label='fitted setpoint transient' if ax is axes[0] else None)
        if window is not None:
            ax.axvspan(window[0], window[0] + window[1], color='#7fb2ff', alpha=0.2, lw=0,
                       label='identification window' if ax is axes[0] else None)
        if t0 is not None:
            ax.axvline(t0, color='k', ls='--', lw=1.0, label=f't0 = {format_time(t0)} s' if ax is axes[0] else None)
    _legend_above(axes[0], ncol=3 if c <= 2 else 4)
    axes[1].set_xlabel('t (s)')
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_outputs(result, t, y, path, *, title: str = 'Measured and model outputs over the window',
                 names=('y1', 'y2'), units=NO_UNITS) -> Path:
    """
    Measured and model outputs y1, y2 (y1..yc) over the identification window, each with its
    residual (measured - model) in a panel below; e_t (eq. 35) and the fit in the legend.

    ``t``, ``y`` are the record's instants and measured outputs (kept for the callers; the
    result holds the relay window's samples as deviations from the steady state before it).
    """
    plt = _pyplot()
    mask = np.asarray(result.block_mask, bool)
    level = np.asarray(result.steady_state['y'], dtype=float)
    tb = result.block_time[mask]
    c = len(result.fits)
    fig, axes = plt.subplots(2 * c, 1, figsize=(9, 4 * c), sharex=True, gridspec_kw={'height_ratios': (3, 1) * c})
    for i in range(c):
        ax, below = axes[2 * i], axes[2 * i + 1]
        fit = result.fits[f'y{i + 1}']
        measured = result.block_outputs[mask, i] + level[i]
        model = result.block_model[mask, i] + level[i]
        ax.plot(tb, measured, color=MEASURED, lw=1.6, label='measured')
        ax.plot(tb, model, '--', color=MODEL, lw=1.2,
                label=f'model ({fit.structure}), e_t = {fit.e_t:.3g}, fit {fit.fit_percent:.2f} %')
        ax.set_ylabel(output_label(names, i, units))
        ax.grid(alpha=0.3)
        _legend_above(ax, ncol=2)
        below.plot(tb, measured - model, color=MODEL, lw=0.8)
        below.axhline(0.0, color='k', lw=0.5)
        below.set_ylabel('residual' + _in(_nth(units[0], i, '')))
        below.grid(alpha=0.3)
    axes[-1].set_xlabel('t (s); the samples of the relay window')
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def _frequencies(model, reference=None) -> np.ndarray:
    """0 to 1.5 w_c of the reference (the truth) or of the model, else to where |G| has fallen."""
    from fracid_ros.offline import crossover
    w_c = crossover(reference) if reference is not None else None
    if w_c is None:
        w_c = crossover(model)
    if w_c is None:
        # No phase crossover (no delay, low order): to where the gain is 5 % of the static gain.
        w = np.logspace(-4, 3, 2000)
        mag = np.abs(model.frequency_response(w))
        below = np.flatnonzero(mag < 0.05 * mag[0])
        w_c = float(w[below[0]]) if below.size else 10.0
    # Even steps show the curve's shape; logarithmic ones resolve a resonance or a slow mode far
    # below w_c (a lightly damped peak spans a relative width of about twice its damping).
    top = 1.5 * w_c
    return np.unique(np.concatenate([np.linspace(0.0, top, 800), np.geomspace(1e-3 * top, top, 1600)]))


def _marks(w_max: float) -> np.ndarray:
    """Frequencies 1, 2, 5 times a power of ten below ``w_max``, at most six, the largest ones."""
    low = math.floor(math.log10(w_max)) - 3
    nice = np.array([m * 10.0 ** e for e in range(low, low + 5) for m in (1.0, 2.0, 5.0)])
    return nice[nice <= w_max][-6:]


def plot_nyquist(models: dict, path, *, truth: dict | None = None, others: dict | None = None,
                 label: str = 'identified', title: str | None = None) -> Path:
    """
    Nyquist plots of g11, g12, g21, g22 (the c x c elements of a model of c loops, in their
    places) from 0 to 1.5 w_c (w_c of the truth when given).

    ``others`` maps a legend label to another set of as many models (a baseline, printed models).
    The truth's point at w_c (the end of eq. 36's range) is marked.
    """
    from fracid_ros.offline import crossover
    plt = _pyplot()
    elements, c = _elements(models)
    if title is None:
        title = 'Nyquist plots of the four elements' if c == 2 else f'Nyquist plots of the {c * c} elements'
    fig, axes = plt.subplots(c, c, figsize=(5 * c, 4.5 * c), squeeze=False)
    for ax, g in zip(axes.ravel(), elements):
        ref = truth[g] if truth else None
        w = _frequencies(models[g], ref)
        heading = f'{g}(jw), w = 0 .. {w[-1]:.3g} rad/s (marks: w in rad/s)'
        if truth:
            z = truth[g].frequency_response(w)
            ax.plot(z.real, z.imag, color=TRUTH, lw=2.4, alpha=0.6, label='true')
            w_c = crossover(truth[g])
            if w_c is not None:
                zc = truth[g].frequency_response(np.array([w_c]))[0]
                ax.plot(zc.real, zc.imag, 'o', color=TRUTH, ms=5, label='true at w_c (end of the e_f range)')
                heading += f'; w_c = {w_c:.3g} rad/s'
        for k, (name, other) in enumerate((others or {}).items()):
            z = other[g].frequency_response(w)
            ax.plot(z.real, z.imag, ':', color=OTHERS[k % len(OTHERS)], lw=1.5, label=name)
        z = models[g].frequency_response(w)
        ax.plot(z.real, z.imag, '--', color=MODEL, lw=1.4, label=label)
        ax.plot([z.real[0]], [z.imag[0]], 's', color=MODEL, ms=4, label=f'{label} at w = 0 (static gain)')
        marks = _marks(float(w[-1]))
        zm = models[g].frequency_response(marks)
        ax.plot(zm.real, zm.imag, '.', color=MODEL, ms=6)
        for wm, point in zip(marks, zm):
            ax.annotate(f'{wm:g}', (point.real, point.imag), textcoords='offset points', xytext=(4, 3),
                        fontsize=7, color=MODEL)
        ax.axhline(0, color='k', lw=0.5)
        ax.axvline(0, color='k', lw=0.5)
        ax.set_title(heading, fontsize=9)
        ax.set_xlabel(f'Re {g}(jw)')
        ax.set_ylabel(f'Im {g}(jw)')
        ax.grid(alpha=0.3)
    # One legend for the panels, below them: the curves are the same in each.
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc='lower center', ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title)
    rows = math.ceil(len(names) / 3)
    fig.tight_layout(rect=(0, (0.025 * rows + 0.01) * 2 / c, 1, 1))
    return _save(fig, path)


def plot_bode(models: dict, path, *, truth: dict | None = None, others: dict | None = None,
              label: str = 'identified', title: str | None = None) -> Path:
    """
    Gain (dB) and phase (deg, the dead time in it) of g11, g12, g21, g22, from 1e-3 to 3 times
    w_c (the truth's when given), beside :func:`plot_nyquist`: the same models and legend.  The
    four elements of a TITO model side by side; those of c loops in c rows of c, gain above phase.
    """
    from fracid_ros.offline import crossover
    plt = _pyplot()
    elements, c = _elements(models)
    if title is None:
        title = 'Bode plots of the four elements' if c == 2 else f'Bode plots of the {c * c} elements'
    columns = c * c if c <= 2 else c
    rows = math.ceil(c * c / columns)
    fig, grid = plt.subplots(2 * rows, columns, figsize=(3.5 * columns, 6.5 * rows), squeeze=False)
    # axes[0, k] and axes[1, k]: element k's gain and phase panels, on the element's own frequencies
    axes = np.array([[grid[2 * (k // columns) + part, k % columns] for k in range(c * c)] for part in (0, 1)])
    for k in range(c * c):
        axes[1, k].sharex(axes[0, k])
        axes[0, k].tick_params(labelbottom=False)
    for k, g in enumerate(elements):
        ref = truth[g] if truth else None
        w_c = (crossover(ref) if ref is not None else None) or crossover(models[g])
        top = 3.0 * (w_c or float(_frequencies(models[g], ref)[-1]))
        w = np.geomspace(1e-3 * top, top, 1500)
        curves = []
        if truth:
            curves.append(('true', truth[g], dict(color=TRUTH, lw=2.4, alpha=0.6)))
        for j, (name, other) in enumerate((others or {}).items()):
            curves.append((name, other[g], dict(color=OTHERS[j % len(OTHERS)], lw=1.5, ls=':')))
        curves.append((label, models[g], dict(color=MODEL, lw=1.4, ls='--')))
        for name, model, style in curves:
            z = model.frequency_response(w)
            with np.errstate(divide='ignore'):
                axes[0, k].semilogx(w, 20.0 * np.log10(np.abs(z)), label=name, **style)
            axes[1, k].semilogx(w, np.degrees(np.unwrap(np.angle(z))), **style)
        if w_c is not None:
            for ax in axes[:, k]:
                ax.axvline(w_c, color='k', lw=0.6, ls='--')
        axes[0, k].set_title(f'{g}(jw)' + (f'; w_c = {w_c:.3g} rad/s' if w_c else ''), fontsize=9)
        axes[0, k].set_ylabel(f'|{g}(jw)| (dB)')
        axes[1, k].set_ylabel(f'arg {g}(jw) (deg)')
        axes[1, k].set_xlabel('w (rad/s)')
        for ax in axes[:, k]:
            ax.grid(alpha=0.3, which='both')
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc='lower center', ncol=len(names), fontsize=8, frameon=False)
    fig.suptitle(title)
    # the title above rows of panels needs its own room (one row leaves it enough)
    fig.tight_layout(rect=(0, 0.04 / rows, 1, 1 if rows == 1 else 0.985))
    return _save(fig, path)


def percent(x) -> str:
    """A percentage with two decimals, or two significant digits below 0.01."""
    if x is None or not math.isfinite(x):
        return 'n/a'
    return f'{x:.2f}' if abs(x) >= 0.01 or x == 0 else f'{x:.2g}'


def plot_validation(validation, path, *, title: str = 'Verification: measured and model outputs',
                    t0: float | None = None, names=('y1', 'y2'), units=NO_UNITS) -> Path:
    """Measured and model outputs over the record, a panel per output, the compared span shaded, the errors named."""
    plt = _pyplot()
    v = validation
    fig, axes = plt.subplots(v.channels, 1, figsize=(9, 3 * v.channels), sharex=True, squeeze=False)
    axes = axes[:, 0]
    whole = bool(np.all(v.mask))
    for i, ax in enumerate(axes):
        ax.plot(v.t, v.y[:, i], color=MEASURED, lw=1.4, label='measured')
        ax.plot(v.t, v.y_model[:, i], '--', color=MODEL, lw=1.1,
                label=f'model, e_t = {v.e_t[i]:.3g}, error {percent(v.relative_error[i])} %')
        if not whole:
            ax.axvspan(v.span[0], v.span[1], color='#7fb2ff', alpha=0.2, lw=0, label='compared span')
        if t0 is not None:
            ax.axvline(t0, color='k', ls='--', lw=1.0, label=f't0 = {format_time(t0)} s')
        ax.set_ylabel(output_label(names, i, units))
        ax.grid(alpha=0.3)
        _legend_above(ax, ncol=4)
    axes[-1].set_xlabel('t (s)')
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------ reports
def _number(x) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and not math.isfinite(x)) else f'{x:.3g}'


def _comparison_table(comparison: dict, labels: dict) -> list:
    lines = ['| method | ' + ' | '.join(f'{g} e_f' for g in ELEMENTS) + ' | '
             + ' | '.join(f'{g} gain' for g in ELEMENTS) + ' |',
             '|---' * 9 + '|']
    for method in comparison['e_f']:
        e_f = comparison['e_f'][method]
        gain = comparison['static_gain_error'][method]
        lines.append(f'| {labels.get(method, method)} | ' + ' | '.join(_number(e_f[g]) for g in ELEMENTS)
                     + ' | ' + ' | '.join(_number(gain[g]) for g in ELEMENTS) + ' |')
    return lines


def write_identify_report(directory, data, result, *, truth: dict | None = None, others: dict | None = None,
                          comparison: dict | None = None, labels: dict | None = None,
                          label: str = 'identified', command: str = '') -> Path:
    """
    Write ``record.png``, ``outputs.png``, ``nyquist.png``, ``bode.png`` and ``report.md`` into ``directory``.

    ``data`` is the :class:`fracid_ros.offline.Data` read; ``truth``, ``others`` as for
    :func:`plot_nyquist`; ``comparison`` a :func:`fracid_ros.offline.compare` result for the
    e_f table, ``labels`` its method names; ``label`` names ``result``'s models in the Nyquist legend.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    elements, c = _elements(result.models)
    plot_record(data.t, data.u, data.y, data.t0, directory / 'record.png',
                title=f'Record {data.path.name}', window=(result.window_start, result.window),
                segments=result.segments, names=data.names, units=data.units)
    plot_outputs(result, data.t, data.y, directory / 'outputs.png', names=data.names, units=data.units)
    plot_nyquist(result.models, directory / 'nyquist.png', truth=truth, others=others, label=label)
    plot_bode(result.models, directory / 'bode.png', truth=truth, others=others, label=label)
    lines = [f'# Identification of {data.path.name}', '']
    if command:
        lines += ['```sh', command, '```', '']
    lines += [f'- Record: {data.describe()}',
              f'- Window: {result.window_start:g} s + {result.window:g} s, M = {result.samples} blocks of '
              f'{result.block_width:g} s; segments: '
              + ', '.join(f'{SEGMENTS.get(s["kind"], s["kind"])} {s["start"]:g} s + {s["length"]:g} s'
                          for s in result.segments),
              f'- Structure: {result.structure}; {"ok" if result.ok else "NOT OK: " + "; ".join(result.reasons)}; '
              f'{result.elapsed:.2f} s',
              (f'- corr(u1, u2) over the window: {result.input_correlation:.3f}' if c == 2 else
               f'- The most correlated pair of the {c} inputs over the window: corr {result.input_correlation:.3f}'),
              '']
    if result.input_correlations:
        # the identifiability of n paths per output: how the inputs move together over the window
        lines += ['| corr over the window | ' + ' | '.join(f'u{k + 1}' for k in range(c)) + ' |',
                  '|---|' + '---|' * c]
        lines += [f'| u{j + 1} | ' + ' | '.join(f'{v:.3f}' for v in row) + ' |'
                  for j, row in enumerate(result.input_correlations)]
        lines += ['']
    lines += ['## Models (paper notation)', '', '```text']
    lines += [result.models[g].format(g) for g in elements]
    lines += ['```', '', '## Fit', '',
              '| output | structure | fit % | e_t (eq. 35) | J (criterion) | path correlation | converged |',
              '|---|---|---|---|---|---|---|']
    for name, fit in result.fits.items():
        lines.append(f'| {name} | {fit.structure} | {fit.fit_percent:.2f} | {fit.e_t:.3g} | {fit.cost:.3g} | '
                     f'{fit.path_correlation:.3f} | {"yes" if fit.converged else "no: " + fit.message} |')
    lines += ['', '## Uncertainty', '',
              'Radius of the 95 % band of each frequency response (from the parameter covariance), '
              'relative to the response, from 0 to the model\'s phase crossover w_c:', '',
              '| element | w_c (rad/s) | largest | at 0 (static gain) | at w_c | fitted on |',
              '|---|---|---|---|---|---|']
    for g in elements:
        band = result.uncertainty.get(g)
        if band:
            rel = np.asarray(band['relative'], dtype=float)
            fit = result.fits[f'y{g[1]}']
            lines.append(f'| {g} | {_number(band["w_c"])} | {percent(100 * band["max_relative"])} % | '
                         f'{percent(100 * rel[0])} % | {percent(100 * rel[-1])} % | {fit.data} |')
    lines += ['', '## Verdict', '']
    lines += ([f'- not ok: {w}' for w in result.reasons] or ['- ok: the models can be used.'])
    lines += ['', '## Warnings', '']
    lines += [f'- {w}' for w in result.notes] or ['None: the record supports the model.']
    if comparison is not None:
        lines += ['', '## Against the truth', '',
                  'e_f (eq. 36, %, w_c = phase crossover of the true element) and static-gain error (%):', '']
        lines += _comparison_table(comparison, labels or {})
        lines += ['', 'w_c (rad/s): ' + ', '.join(f'{g} {_number(comparison["w_c"][g])}' for g in ELEMENTS)]
    which = 'four' if c == 2 else str(c * c)
    lines += ['', '## Figures', '',
              '![The record, t0 and the identification window](record.png)', '',
              '![Measured and model outputs over the window](outputs.png)', '',
              f'![Nyquist plots of the {which} elements](nyquist.png)', '',
              f'![Bode plots of the {which} elements](bode.png)', '']
    path = directory / 'report.md'
    path.write_text('\n'.join(lines))
    return path


def write_compare_report(directory, data, comparison: dict, candidates: dict, labels: dict, truth: dict, *,
                         ours: str, result=None, printed: dict | None = None, command: str = '') -> Path:
    """
    Write ``nyquist.png``, ``bode.png``, ``record.png`` (and ``outputs.png`` of our fit) and ``report.md``
    of a comparison.

    ``candidates`` maps a method name to its four models, ``labels`` to its legend label;
    ``ours`` names our method (drawn as the main curve); ``result`` is our identification when
    it was run here; ``printed`` maps methods to the e_f the paper prints for them.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    window = (result.window_start, result.window) if result is not None else None
    plot_record(data.t, data.u, data.y, data.t0, directory / 'record.png', title=f'Record {data.path.name}',
                window=window, segments=result.segments if result is not None else (), names=data.names,
                units=data.units)
    plot_nyquist(candidates[ours], directory / 'nyquist.png', truth=truth, label=labels[ours],
                 others={labels[n]: m for n, m in candidates.items() if n != ours},
                 title='Nyquist plots: the truth and every model set')
    plot_bode(candidates[ours], directory / 'bode.png', truth=truth, label=labels[ours],
              others={labels[n]: m for n, m in candidates.items() if n != ours},
              title='Bode plots: the truth and every model set')
    lines = [f'# Comparison on {data.path.name}', '']
    if command:
        lines += ['```sh', command, '```', '']
    lines += [f'- Record: {data.describe()}', '',
              '## e_f (eq. 36) and static-gain error, %', '',
              'w_c = the phase crossover of the true element (rad/s): '
              + ', '.join(f'{g} {_number(comparison["w_c"][g])}' for g in ELEMENTS), '']
    lines += _comparison_table(comparison, labels)
    if printed:
        lines += ['', 'e_f as the paper prints it (Table 2; not reproducible from the printed models for any '
                      'single w_c):', '', '| method | ' + ' | '.join(ELEMENTS) + ' |', '|---' * 5 + '|']
        lines += [f'| {labels[n]} | ' + ' | '.join(_number(v[g]) for g in ELEMENTS) + ' |' for n, v in printed.items()]
    lines += ['', '## Models', '']
    for name, models in candidates.items():
        lines += [f'{labels[name]}:', '', '```text'] + [models[g].format(g) for g in ELEMENTS] + ['```', '']
    lines += ['## Figures', '', '![The record](record.png)', '',
              '![Nyquist plots of the four elements](nyquist.png)', '',
              '![Bode plots of the four elements](bode.png)', '']
    if result is not None:
        plot_outputs(result, data.t, data.y, directory / 'outputs.png', names=data.names, units=data.units)
        lines += ['![Measured and model outputs over the window](outputs.png)', '']
    path = directory / 'report.md'
    path.write_text('\n'.join(lines))
    return path


def write_validate_report(directory, data, validation, model_path, *, command: str = '') -> Path:
    """Write ``validation.png`` and ``report.md`` of a verification into ``directory``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    plot_validation(validation, directory / 'validation.png',
                    title=f'Verification of {Path(model_path).name} on {data.path.name}', t0=data.t0)
    v = validation
    lines = [f'# Verification of {Path(model_path).name} on {data.path.name}', '']
    if command:
        lines += ['```sh', command, '```', '']
    lines += [f'- Record: {data.describe()}',
              f'- Compared: {v.span[0]:g} s .. {v.span[1]:g} s ({v.samples} samples); the models driven '
              f'from the record\'s start, from the steady state u = {_vector(v.steady_state["u"])}, '
              f'y = {_vector(v.steady_state["y"])} (mean of the first {v.rest_samples} samples)', '',
              '| output | e_t (eq. 35) | 100 ‖y − ŷ‖ / ‖y − y(0)‖ (%) |', '|---|---|---|']
    for i in range(v.channels):
        lines.append(f'| y{i + 1} | {v.e_t[i]:.4g} | {percent(v.relative_error[i])} |')
    lines += ['', '![Measured and model outputs](validation.png)', '']
    path = directory / 'report.md'
    path.write_text('\n'.join(lines))
    return path


def _vector(values) -> str:
    return '[' + ', '.join(f'{v:.4g}' for v in values) + ']'
