"""
TRMS: relay phases in one run, the frequencies each phase puts into the record, and the model's |g|.

1. The shipped TRMS experiment (relay_pid preset 'TRMS': settle at the operating point, the
   experiment's probe steps, relays in 70 s after its start, t0 = 130 s) on the nonlinear
   simulator, without ROS, with the relay phases given (``--phases``): each phase from its start
   (s after t0) runs loop i's relay with its height and a dead time in series
   (:class:`relay_pid.control.Relay`), which moves the loop's oscillation to where
   :math:`\\arg P_{ii}(j\\omega) - \\omega\\theta = -\\pi` (P the loop as the relay sees it, the
   PIDs closed).  ``--phases ''`` is the shipped single-phase experiment.
2. Per phase and loop: the oscillation's frequency and amplitude (``oscillation_metrics`` of the
   error over the phase's last 70 %) and the periodogram peak of the loop's input there; over
   the whole window, the share of each input's power (its mean removed) within 15 % of the two
   modes of the linearisation at the operating point (pitch 2.07 rad/s, yaw 0.31 rad/s).
3. The record from 3 s before the first probe step to the end identified (``--structure``,
   default auto, and ``--mode-pairs``); each identified |g_ij| against the simulator's exact linearisation on a log grid
   from 0.05 to 5 rad/s (the issue's band, the two modes included): the largest relative error
   of the magnitude, and the error at the two modes.

    python benchmarks/trms_phases.py [--phases '20:0.02,0.85:0.04,1.7;45:0.02,0.0:0.04,10'] \\
        [--window 120] [--structure fo2] [--mode-pairs g11,g12] [--json benchmarks/results/trms_phases.json]

A phase is ``start:height1,dead_time1:height2,dead_time2``; phases are separated by ``;``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fracid_ros.core.identification import ELEMENTS  # noqa: E402
from fracid_ros.core.identification import identify  # noqa: E402
from fracid_ros.core.record import Record  # noqa: E402
import numpy as np  # noqa: E402
from relay_pid.control import RelayPhase  # noqa: E402
from relay_pid.control import RelaySettings  # noqa: E402
from relay_pid.experiment import run_relay_experiment  # noqa: E402
from relay_pid.presets import get_preset  # noqa: E402
from relay_pid.presets import make_controller  # noqa: E402
from relay_pid.presets import relays_in  # noqa: E402
from relay_pid.presets import static_steps  # noqa: E402
from relay_pid.relay_analysis import oscillation_metrics  # noqa: E402
from trms_robustness import linearised_response  # noqa: E402
from trms_sim.plants import make_plant  # noqa: E402

#: The lightly damped modes of the linearisation at the operating point, rad/s (pitch, yaw).
MODES = {'pitch mode': 2.073, 'yaw mode': 0.3085}
#: The band of the issue's magnitude target, rad/s.
BAND = (0.05, 5.0)


def parse_phases(text: str) -> list:
    phases = []
    for part in filter(None, (p.strip() for p in text.split(';'))):
        start, *loops = part.split(':')
        settings = []
        for loop in loops:
            height, dead = (float(v) for v in loop.split(','))
            settings.append(RelaySettings(height, dead_time=dead))
        phases.append(RelayPhase(float(start), tuple(settings)))
    return phases


def run(phases: list, window: float):
    preset = get_preset('TRMS')
    controller = make_controller(preset)
    controller.relay_phases = phases
    plant = make_plant('trms', preset['sample_time'])
    rec = run_relay_experiment(plant, controller, relays_in(preset) + window, preset['t0'])
    return rec, preset


def periodogram(t, u):
    """(w, power) of u, its mean removed, Hann-windowed and zero-padded to 8 times its length."""
    x = (u - u.mean()) * np.hanning(len(u))
    spectrum = np.abs(np.fft.rfft(x, 8 * len(x))) ** 2
    return 2 * np.pi * np.fft.rfftfreq(8 * len(x), t[1] - t[0]), spectrum


def band_share(t, u, w_centre, width=0.15):
    """Share of the power of u (its mean removed) within +-width of w_centre."""
    w, spectrum = periodogram(t, u)
    inside = (w >= (1 - width) * w_centre) & (w <= (1 + width) * w_centre)
    return float(spectrum[inside].sum() / spectrum[1:].sum())


def dominant_frequency(t, u):
    """The frequency of the periodogram's peak, rad/s."""
    w, spectrum = periodogram(t, u)
    return float(w[1 + int(np.argmax(spectrum[1:]))])


def phase_table(rec, phases, window):
    t0 = rec.t0
    bounds = [0.0] + [p.start for p in phases] + [window]
    rows = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        keep = (rec.t >= t0 + a + 0.3 * (b - a)) & (rec.t < t0 + b)
        row = {'phase': k + 1, 'from': a, 'to': b, 'loops': []}
        for i, (y, r, u) in enumerate(((rec.y1, rec.r1, rec.u1), (rec.y2, rec.r2, rec.u2))):
            settings = phases[k - 1].settings[i] if k else None
            entry = {'dead_time': settings.dead_time if settings else 0.0}
            try:
                m = oscillation_metrics(rec.t[keep], (r - y)[keep], cycles=2)
                entry.update(frequency=2 * np.pi / m.period, amplitude=m.amplitude, spread=m.period_spread)
            except ValueError as exc:
                entry.update(frequency=None, reason=str(exc))
            entry['input_peak'] = dominant_frequency(rec.t[keep], u[keep])
            entry['input_share_at_peak'] = band_share(rec.t[keep], u[keep], entry['input_peak'])
            row['loops'].append(entry)
        rows.append(row)
    window = rec.t >= t0
    whole = {'phase': 'all', 'from': 0.0, 'to': window_end(rec),
             'share': [{name: band_share(rec.t[window], u[window], w) for name, w in MODES.items()}
                       for u in (rec.u1, rec.u2)]}
    return rows, whole


def window_end(rec):
    return float(rec.t[-1] - rec.t0)


def magnitude_errors(models, u_op):
    w = np.logspace(np.log10(BAND[0]), np.log10(BAND[1]), 400)
    w = np.unique(np.concatenate([w, list(MODES.values())]))
    true = linearised_response(u_op, w)
    out = {}
    for i in range(2):
        for j in range(2):
            name = f'g{i + 1}{j + 1}'
            g = np.abs(models[name].frequency_response(w))
            ref = np.abs(true[:, i, j])
            rel = np.abs(g - ref) / ref
            k = int(np.argmax(rel))
            out[name] = {'max_relative': float(rel[k]), 'at': float(w[k]),
                         **{name_: {'model': float(g[w == wm][0]), 'linearisation': float(ref[w == wm][0])}
                            for name_, wm in MODES.items()}}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--phases', default='20:0.02,0.85:0.04,1.7;45:0.02,0.0:0.04,10',
                        help="relay phases 'start:h1,dead1:h2,dead2;...' ('' for the shipped experiment)")
    parser.add_argument('--window', type=float, default=None,
                        help='seconds of relays from t0 (default: the preset window without phases, else 120)')
    parser.add_argument('--no-fit', action='store_true', help='only the phases and the spectra')
    parser.add_argument('--structure', default='auto', help="the identification's structure (default auto)")
    parser.add_argument('--mode-pairs', default='', help='elements fitted as two modes, e.g. g11,g12')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    phases = parse_phases(args.phases)
    preset = get_preset('TRMS')
    window = args.window or (120.0 if phases else preset['window'])
    began = time.process_time()
    rec, preset = run(phases, window)
    sim_s = time.process_time() - began
    table, whole = phase_table(rec, phases, window)
    out = {'date': time.strftime('%Y-%m-%d'), 'machine': f'{platform.machine()}, {os.cpu_count()} cores',
           'phases': args.phases, 'structure': args.structure, 'mode_pairs': args.mode_pairs, 'window': window,
           'simulation_cpu_seconds': sim_s, 'table': table,
           'whole_window': whole}
    print(f'# TRMS, relays in at t0 = {rec.t0:g} s for {window:g} s; phases {args.phases!r}')
    print(f"{'phase':<7}{'span s':<12}{'loop':<6}{'dead s':>7}{'w error':>9}{'amp':>9}"
          f"{'w input':>9}{'share':>7}")
    for row in table:
        for i, e in enumerate(row['loops']):
            w = e.get('frequency')
            print(f"{row['phase']:<7}{row['from']:>4g}-{row['to']:<7g}{i + 1:<6}{e['dead_time']:7.2f}"
                  f"{w if w else float('nan'):9.3f}{e.get('amplitude', float('nan')):9.4f}"
                  f"{e['input_peak']:9.3f}{e['input_share_at_peak']:7.2f}")
    for i, share in enumerate(whole['share']):
        print(f"u{i + 1} over the window: power within 15 % of the pitch mode {100 * share['pitch mode']:.1f} %, "
              f"of the yaw mode {100 * share['yaw mode']:.1f} %")
    if not args.no_fit:
        start = min(static_steps(preset)) - 3.0
        arr = rec.as_array()
        record = Record.from_dataset_array(arr[:, arr[0] >= start - 1e-9])
        began = time.process_time()
        result = identify(record, structure=args.structure,
                          mode_pairs=tuple(v for v in args.mode_pairs.split(',') if v))
        fit_s = time.process_time() - began
        u_op = record.u[record.t < record.t[0] + 2.5].mean(axis=0)
        errors = magnitude_errors(result.models, u_op)
        out.update(fit_cpu_seconds=fit_s, ok=bool(result.ok), reasons=list(result.reasons),
                   structure=result.structure, magnitude=errors,
                   fit_percent={k: v.fit_percent for k, v in result.fits.items()},
                   models={g: result.models[g].to_dict() for g in ELEMENTS})
        print(f'\n# identified in {fit_s:.1f} s CPU from {len(record.t)} samples; ok {result.ok}; '
              f"fits {', '.join(f'{k} {v.fit_percent:.2f} %' for k, v in result.fits.items())}")
        print(f"{'element':<8}{'max |g| error':>14}{'at rad/s':>10}{'|g| 2.07 model/lin':>22}"
              f"{'|g| 0.31 model/lin':>22}")
        for name, e in errors.items():
            p, y = e['pitch mode'], e['yaw mode']
            print(f"{name:<8}{100 * e['max_relative']:13.1f}%{e['at']:10.3f}"
                  f"{p['model']:11.3g}/{p['linearisation']:<10.3g}{y['model']:11.3g}/{y['linearisation']:<10.3g}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + '\n')


if __name__ == '__main__':
    main()
