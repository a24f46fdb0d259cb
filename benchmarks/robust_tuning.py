"""
Robust against nominal design: Ms held on the worst case of the identified model's uncertainty bands.

For each plant the joint PID design of ``fracid_ros.core.tuning.design`` runs twice on the
identified model at the same Ms limit: nominal (``DesignOptions()``), and robust
(``DesignOptions(robust=True)`` with the model's 95 % bands). Both report the worst-case Ms over
the bands and the predicted IAE's range over plants drawn inside them; each design is then
measured on the plant:

* **G1** (Wood-Berry) identified from the shipped relay record at 20 dB SNR (noise seed 0, as
  ``benchmarks/tuning.py``): Ms on the true G1, IAE measured on the exact plant under
  relay_pid's PidController, the step sequence of the design;
* **TRMS**: the model of a TRMS identification with its bands (``--trms-model``, a model JSON
  with ``uncertainty``: ``fracid identify bags/sample_trms_20261213_103216 --force --json FILE``),
  Ms on the simulator's exact linearisation at the operating point, IAE measured on the
  nonlinear TRMS (the machinery of ``benchmarks/trms_tuning.py``: 0.05 rad pitch, then 0.1 rad
  yaw, 37 s apart). Also with an *oracle* band, 1.1 |g_exact - g_model| on every element (not
  available in practice: it shows what the robust design does when the band holds the model's
  actual error).

    OPENBLAS_NUM_THREADS=1 python benchmarks/robust_tuning.py --trms-model FILE [--plants G1,TRMS] [--json OUT]
        [--figure PNG]

``--figure`` draws, per case, each loop's Ms on the plant (nominal and robust design, the limit
dashed) and the predicted total IAE with its interval over the band beside the measured one.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
from pathlib import Path
import platform
import sys
import time

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from experiments import relay_record  # noqa: E402
from experiments import with_noise  # noqa: E402
from fracid_ros.core import tuning  # noqa: E402
from fracid_ros.core.identification import identify  # noqa: E402
from fracid_ros.core.models import FractionalModel  # noqa: E402
from relay_pid.presets import get_preset  # noqa: E402
import trms_tuning  # noqa: E402

_spec = importlib.util.spec_from_file_location('tuning_benchmark', HERE / 'tuning.py')
tuning_benchmark = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tuning_benchmark)


def _finite(v):
    return float(v) if math.isfinite(v) else None


def design_row(label, models, loops, options, bands, on_plant, measure, normalise):
    """One design on the model, its figures on the model and on the plant."""
    cpu = time.process_time()
    try:
        result = tuning.design(models, loops, options, bands=bands)
    except ValueError as exc:
        return {'design': label, 'refused': str(exc), 'design_cpu_s': time.process_time() - cpu}
    cpu = time.process_time() - cpu
    new = result.new
    ms_plant = on_plant(new.pids)
    measured = measure(new.pids, result.steps)
    spread = new.iae_interval
    return {
        'design': label, 'ok': result.ok, 'reasons': list(result.reasons), 'design_cpu_s': cpu,
        'pids': [p.as_dict() for p in new.pids],
        'ms_model': list(new.robustness.ms), 'ms_worst_case': [_finite(v) for v in new.worst_case.ms],
        'ms_plant': list(ms_plant),
        'iae_predicted': list(new.performance.iae), 'iae_predicted_total': new.performance.iae_total,
        'iae_interval': spread.to_dict(),
        'iae_measured': list(measured.iae), 'iae_measured_total': measured.iae_total,
        'measured_in_interval': bool(spread.total_low <= measured.iae_total <= spread.total_high),
        'iae_measured_normalised': normalise(measured.iae),
        'overshoot_measured': list(measured.overshoot),
    }


def show(plant, band, r):
    if 'refused' in r:
        print(f'{plant:5s} {band:10s} {r["design"]:8s} refused: {r["refused"]}')
        return
    wc = '/'.join('inf' if v is None else f'{v:.3f}' for v in r['ms_worst_case'])
    lo, hi = r['iae_interval']['total_low'], r['iae_interval']['total_high']
    interval = f'{lo:.4g} .. {"inf" if hi is None else f"{hi:.4g}"}'
    print(f'{plant:5s} {band:10s} {r["design"]:8s} ok {str(r["ok"]):5s} Ms model {r["ms_model"][0]:.3f}/'
          f'{r["ms_model"][1]:.3f} worst {wc} plant {r["ms_plant"][0]:.3f}/{r["ms_plant"][1]:.3f}  IAE pred '
          f'{r["iae_predicted_total"]:.4g} [{interval}] meas {r["iae_measured_total"]:.4g}  '
          f'({r["design_cpu_s"]:.1f} s CPU){"  " + "; ".join(r["reasons"]) if r["reasons"] else ""}')


def g1_case(ms_max: float, maxiter: int) -> dict:
    """G1 identified at 20 dB (benchmarks/tuning.py's record and noise), its bands, designs measured on G1."""
    record, preset = relay_record('G1')
    record = with_noise(record, 20.0, 0, preset['window'])
    cpu = time.process_time()
    result = identify(record)
    fit_cpu = time.process_time() - cpu
    models = result.models
    bands = tuning.UncertaintyBands.from_uncertainty(result.uncertainty)
    loops = tuning.LoopSettings.from_preset(preset)
    truth = tuning_benchmark.true_models('g1')

    def on_plant(pids):
        return tuning.robustness(truth, loops.with_pids(pids)).ms

    def measure(pids, steps):
        return tuning.performance(tuning_benchmark.measure('g1', loops, pids, steps), steps, loops)

    rows = []
    for label, robust in (('nominal', False), ('robust', True)):
        options = tuning.DesignOptions(ms_max=ms_max, maxiter=maxiter, robust=robust)
        r = design_row(label, models, loops, options, bands, on_plant, measure, lambda iae: float(sum(iae)))
        rows.append(r)
        show('G1', '20 dB', r)
    return {'plant': 'G1', 'model': 'identified at 20 dB SNR (noise seed 0)', 'identification_cpu_s': fit_cpu,
            'models': {k: str(m) for k, m in models.items()},
            'max_relative_band': {k: float(np.max(v['relative'])) for k, v in result.uncertainty.items()},
            'bands': 'the identifier\'s 95 % bands', 'rows': rows}


def oracle_bands(models, exact, h) -> tuning.UncertaintyBands:
    """1.1 |g_exact - g_model| on 0 and 200 log frequencies up to Nyquist (a band that holds the error)."""
    w = np.concatenate([[0.0], np.logspace(-3, math.log10(math.pi / h), 200)])
    return tuning.UncertaintyBands({k: w for k in models},
                                   {k: 1.1 * np.abs(exact[k].frequency_response(w) - models[k].frequency_response(w))
                                    for k in models})


def trms_case(path: Path, ms_max: float, maxiter: int) -> list:
    preset = get_preset('TRMS')
    h = preset['sample_time']
    u_op = trms_tuning.operating_inputs(preset)
    loops = tuning.LoopSettings.from_preset(preset, tuple(u_op))
    steps = trms_tuning.STEPS
    n = steps.indices(h)[2]
    w = np.logspace(-3, math.log10(math.pi / h), 3000)
    exact, exact_plant, exact_data = trms_tuning.exact_linear_plant(u_op, h, n, w)
    doc = json.loads(path.read_text())
    models = {k: FractionalModel.from_dict(doc[k]) for k in tuning.ELEMENTS}
    options_plant = tuning.DesignOptions(steps=steps)

    def on_plant(pids):
        return tuning.evaluate(exact, loops, pids, options_plant, exact_plant, exact_data).robustness.ms

    def measure(pids, _steps):
        return trms_tuning.measure(preset, pids, loops)

    out = []
    for band_name, bands in (('identifier', tuning.UncertaintyBands.from_uncertainty(doc['uncertainty'])),
                             ('oracle', oracle_bands(models, exact, h))):
        rows = []
        for label, robust in (('nominal', False), ('robust', True)):
            options = tuning.DesignOptions(ms_max=ms_max, steps=steps, maxiter=maxiter, robust=robust)
            r = design_row(label, models, loops, options, bands, on_plant, measure, trms_tuning.normalised)
            rows.append(r)
            show('TRMS', band_name, r)
        out.append({'plant': 'TRMS', 'model': str(path), 'models': {k: str(m) for k, m in models.items()},
                    'structure': doc.get('structure'), 'model_ok': (doc.get('diagnostics') or {}).get('ok'),
                    'max_relative_band': {k: float(np.max(bands.relative_radius(k, models[k], bands.frequencies[k])))
                                          for k in tuning.ELEMENTS},
                    'bands': 'the identifier\'s 95 % bands' if band_name == 'identifier' else
                             'oracle: 1.1 |g_exact - g_model| per element (not available in practice)',
                    'u_operating': u_op.tolist(), 'steps': steps.to_dict(), 'rows': rows})
    return out


def plot(cases, path: Path, ms_max: float) -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, axes = plt.subplots(2, len(cases), figsize=(3.6 * len(cases), 6.0), constrained_layout=True,
                             squeeze=False)
    for k, case in enumerate(cases):
        rows = [r for r in case['rows'] if 'refused' not in r]
        title = f"{case['plant']}, {'oracle' if case['bands'].startswith('oracle') else 'identifier'} band"
        ax = axes[0, k]
        for j, r in enumerate(rows):
            ax.bar(np.arange(2) + 0.38 * j, r['ms_plant'], 0.36, label=r['design'],
                   color=('tab:gray', 'tab:blue')[j % 2])
        ax.axhline(ms_max, color='r', ls='--', lw=0.8)
        ax.set_ylim(1.0, max(max(r['ms_plant']) for r in rows) * 1.08)
        ax.set_xticks(np.arange(2) + 0.19, ['loop 1', 'loop 2'])
        ax.set_title(f'{title}\nMs on the plant', fontsize=9)
        ax.legend(fontsize=8)
        ax = axes[1, k]
        for j, r in enumerate(rows):
            lo, hi = r['iae_interval']['total_low'], r['iae_interval']['total_high']
            pred = r['iae_predicted_total']
            color = ('tab:gray', 'tab:blue')[j % 2]
            top = max(x['iae_measured_total'] for x in rows) * 1.5 if hi is None else hi
            ax.errorbar([j], [pred], yerr=[[pred - lo], [top - pred]], fmt='o', capsize=5, color=color,
                        label='predicted, band interval' if j == 0 else None)
            if hi is None:
                ax.plot([j], [top], '^', color=color)
                ax.annotate(f"unbounded:\n{r['iae_interval']['unstable']}/{r['iae_interval']['draws']} unstable",
                            (j + 0.05, top), fontsize=7, ha='left', va='top')
            ax.plot([j + 0.15], [r['iae_measured_total']], 'kx', label='measured' if j == 0 else None)
        ax.set_xticks(range(len(rows)), [r['design'] for r in rows])
        ax.set_xlim(-0.5, len(rows) - 0.5)
        ax.set_title('IAE (sum over the loops)', fontsize=9)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--plants', default='G1,TRMS')
    parser.add_argument('--trms-model', type=Path, help='a TRMS model JSON with its "uncertainty"')
    parser.add_argument('--ms-max', type=float, default=1.6)
    parser.add_argument('--maxiter', type=int, default=60)
    parser.add_argument('--json', type=Path, default=HERE / 'results' / 'robust_tuning.json')
    parser.add_argument('--figure', type=Path, metavar='PNG')
    args = parser.parse_args(argv)
    plants = args.plants.upper().split(',')
    if 'TRMS' in plants and args.trms_model is None:
        parser.error('--trms-model FILE is needed for the TRMS (fracid identify bags/sample_trms_20261213_103216 '
                     '--force --json FILE)')
    cases = []
    if 'G1' in plants:
        cases.append(g1_case(args.ms_max, args.maxiter))
    if 'TRMS' in plants:
        cases += trms_case(args.trms_model, args.ms_max, args.maxiter)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        'date': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
        'machine': f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}',
        'command': 'OPENBLAS_NUM_THREADS=1 python benchmarks/robust_tuning.py '
                   + ' '.join(argv if argv is not None else sys.argv[1:]),
        'ms_max': args.ms_max, 'cases': cases}, indent=1) + '\n')
    if args.figure:
        plot(cases, args.figure, args.ms_max)
    return 0


if __name__ == '__main__':
    sys.exit(main())
