#!/usr/bin/env python3
"""
Benchmark of the single-run TITO identification (issue targets: accuracy, noise, speed).

Runs the shipped relay experiments on the paper's G1 and G2 without ROS, identifies the four
elements noise-free and at 20 dB SNR over ``--seeds`` noise seeds, and reports e_f (eq. 36, w_c
= the true element's phase crossover) and the static-gain error per element for our models, the
integer first-order-plus-delay baseline on the same data, and the paper's printed models.  Also
times one evaluation (dense HWOM against the fast path) and the whole identification.

    python benchmarks/identification.py                 # everything, prints Markdown
    python benchmarks/identification.py --plants G1 --seeds 3 --json out.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from experiments import BERNER_MODELS  # noqa: E402
from experiments import ELEMENTS  # noqa: E402
from experiments import PAPER_MODELS  # noqa: E402
from experiments import PAPER_PRINTED_EF  # noqa: E402
from experiments import relay_record  # noqa: E402
from experiments import true_elements  # noqa: E402
from experiments import with_noise  # noqa: E402
from fracid_ros.core.errors import IdentificationError  # noqa: E402
from fracid_ros.core.identification import identify  # noqa: E402
from fracid_ros.core.metrics import frequency_error  # noqa: E402
from fracid_ros.core.metrics import static_gain_error  # noqa: E402
from fracid_ros.core.models import FractionalModel  # noqa: E402
from fracid_ros.core.models import simulate  # noqa: E402


def errors(models: dict, truth: dict) -> dict:
    return {name: {'e_f': frequency_error(models[name], truth[name]),
                   'gain': static_gain_error(models[name], truth[name])} for name in ELEMENTS}


def accuracy(plant: str, seeds: int, snr_db: float, options: dict) -> dict:
    record, preset = relay_record(plant)
    truth = true_elements(plant)
    out = {'plant': plant, 'preset': {k: preset[k] for k in ('sample_time', 't0', 'window', 'duration')},
           'options': options}
    t = time.perf_counter()
    clean = identify(record, **options)
    out['noise_free'] = {'errors': errors(clean.models, truth), 'structure': clean.structure,
                         'warnings': clean.warnings, 'ok': clean.ok, 'elapsed': time.perf_counter() - t,
                         'models': {k: clean.models[k].format(k) for k in ELEMENTS},
                         'input_correlation': clean.input_correlation}
    base = identify(record, **{**options, 'structure': 'foptd'})
    out['baseline_noise_free'] = {'errors': errors(base.models, truth),
                                  'models': {k: base.models[k].format(k) for k in ELEMENTS}}
    out['paper_models'] = {'errors': errors(PAPER_MODELS[plant], truth)}
    out['berner_models'] = {'errors': errors(BERNER_MODELS[plant], truth)}
    runs, base_runs = [], []
    for seed in range(seeds):
        noisy = with_noise(record, snr_db, seed, preset['window'])
        t = time.perf_counter()
        res = identify(noisy, **options)
        runs.append({'seed': seed, 'errors': errors(res.models, truth), 'structure': res.structure,
                     'warnings': res.warnings, 'ok': res.ok, 'elapsed': time.perf_counter() - t})
        b = identify(noisy, **{**options, 'structure': 'foptd'})
        base_runs.append({'seed': seed, 'errors': errors(b.models, truth)})
        print(f'  {plant} seed {seed}: e_f ' + ' '.join(f'{runs[-1]["errors"][k]["e_f"]:.2f}' for k in ELEMENTS)
              + f' ({runs[-1]["elapsed"]:.1f} s)', file=sys.stderr)
    out['noisy'] = runs
    out['baseline_noisy'] = base_runs
    return out


def _median(runs, name, key='e_f'):
    return float(np.median([r['errors'][name][key] for r in runs])) if runs else float('nan')


def speed(repeats: int) -> dict:
    """Dense HWOM against the fast path for one evaluation, and the whole identification at M = 1024."""
    rows = []
    models = {'fo1': FractionalModel.single_pole(12.8, 16.7, 0.95, 1.0, 1.3),
              'fo2': FractionalModel.double_pole(1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 1.0)}
    for m in (256, 1024, 4096):
        u = np.random.default_rng(0).standard_normal(m)
        for name, model in models.items():
            t = time.perf_counter()
            dense = simulate(model, u, 128.0, method='dense')
            t_dense = time.perf_counter() - t
            t = time.perf_counter()
            for _ in range(repeats):
                fast = simulate(model, u, 128.0)
            t_fast = (time.perf_counter() - t) / repeats
            rows.append({'M': m, 'structure': name, 'dense_s': t_dense, 'fast_s': t_fast,
                         'ratio': t_dense / t_fast,
                         'agreement': float(np.max(np.abs(fast - dense)) / np.max(np.abs(dense)))})
            print(f'  M={m} {name}: dense {t_dense:.4f} s fast {t_fast:.5f} s', file=sys.stderr)
    whole = []
    for plant, structure in (('G1', 'fo1'), ('G1', 'auto'), ('G2', 'fo2'), ('G2', 'auto')):
        record, _ = relay_record(plant)
        for transient in ('off', 'auto'):
            t = time.perf_counter()
            try:
                res = identify(record, samples=1024, structure=structure, transient=transient)
            except IdentificationError as exc:
                # G2's window alone (transient off) does not start from a steady state: refused
                whole.append({'plant': plant, 'structure': structure, 'transient': transient,
                              'seconds': time.perf_counter() - t, 'refused': str(exc)})
                print(f'  whole {plant} {structure} transient={transient}: refused ({exc})', file=sys.stderr)
                continue
            whole.append({'plant': plant, 'structure': structure, 'transient': transient,
                          'M': res.samples, 'seconds': time.perf_counter() - t, 'ok': res.ok})
            print(f'  whole {plant} {structure} transient={transient}: {whole[-1]["seconds"]:.2f} s',
                  file=sys.stderr)
    return {'evaluation': rows, 'identification': whole}


def markdown(results: dict) -> str:
    lines = []
    for acc in results['accuracy']:
        plant = acc['plant']
        lines.append(f'### {plant}: e_f (%) per element, g11 g12 g21 g22\n')
        lines.append('| method | data | g11 | g12 | g21 | g22 |')
        lines.append('|---|---|---|---|---|---|')

        def row(label, data, values):
            lines.append(f'| {label} | {data} | ' + ' | '.join(f'{v:.2f}' for v in values) + ' |')
        row(f'fracid ({acc["noise_free"]["structure"]})', 'noise-free',
            [acc['noise_free']['errors'][k]['e_f'] for k in ELEMENTS])
        row('fracid, median of seeds', '20 dB', [_median(acc['noisy'], k) for k in ELEMENTS])
        row('fracid, worst seed', '20 dB', [max(r['errors'][k]['e_f'] for r in acc['noisy']) for k in ELEMENTS])
        row('integer FOPDT baseline (same data)', 'noise-free',
            [acc['baseline_noise_free']['errors'][k]['e_f'] for k in ELEMENTS])
        row('integer FOPDT baseline, median', '20 dB', [_median(acc['baseline_noisy'], k) for k in ELEMENTS])
        row('paper\'s printed models, our e_f', 'noise-free',
            [acc['paper_models']['errors'][k]['e_f'] for k in ELEMENTS])
        row('Berner et al. printed models, our e_f', 'noise-free',
            [acc['berner_models']['errors'][k]['e_f'] for k in ELEMENTS])
        row('paper, e_f as printed', 'noise-free', PAPER_PRINTED_EF[plant]['proposed'])
        row('paper, e_f as printed', '20 dB', PAPER_PRINTED_EF[plant]['proposed_20db'])
        lines.append('')
        lines.append('Static-gain error (%): noise-free '
                     + ' '.join(f'{acc["noise_free"]["errors"][k]["gain"]:.2f}' for k in ELEMENTS)
                     + '; 20 dB median ' + ' '.join(f'{_median(acc["noisy"], k, "gain"):.2f}' for k in ELEMENTS)
                     + '\n')
        lines.append('Noise-free models: ' + '; '.join(acc['noise_free']['models'].values()) + '\n')
    if 'speed' in results:
        lines.append('### One evaluation of a path response: dense HWOM against the fast path\n')
        lines.append('| M | structure | dense (s) | fast (s) | dense / fast | max rel. difference |')
        lines.append('|---|---|---|---|---|---|')
        for r in results['speed']['evaluation']:
            lines.append(f'| {r["M"]} | {r["structure"]} | {r["dense_s"]:.4f} | {r["fast_s"]:.5f} | '
                         f'{r["ratio"]:.0f} | {r["agreement"]:.1e} |')
        lines.append('\n### Whole TITO identification (both outputs, global strategy), M = 1024\n')
        lines.append('| plant | structure | transient segment | seconds |')
        lines.append('|---|---|---|---|')
        for r in results['speed']['identification']:
            seconds = f'refused in {r["seconds"]:.2f}' if 'refused' in r else f'{r["seconds"]:.2f}'
            lines.append(f'| {r["plant"]} | {r["structure"]} | {r["transient"]} | {seconds} |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--plants', default='G1,G2')
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--snr', type=float, default=20.0)
    parser.add_argument('--no-speed', action='store_true')
    parser.add_argument('--no-accuracy', action='store_true')
    parser.add_argument('--repeats', type=int, default=20)
    parser.add_argument('--json', type=Path)
    parser.add_argument('--option', action='append', default=[], metavar='KEY=VALUE',
                        help='identification option, e.g. --option criterion=ise (Python literal values)')
    args = parser.parse_args(argv)
    options = {}
    for item in args.option:
        key, _, value = item.partition('=')
        try:
            options[key] = eval(value, {})  # literal numbers and strings only, from the command line
        except Exception:
            options[key] = value
    results = {'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
               'machine': f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}',
               'command': ' '.join(['python', 'benchmarks/identification.py'] + (argv or sys.argv[1:])),
               'accuracy': []}
    for plant in ([] if args.no_accuracy else args.plants.split(',')):
        results['accuracy'].append(accuracy(plant.strip(), args.seeds, args.snr, options))
    if not args.no_speed:
        results['speed'] = speed(args.repeats)
    text = markdown(results)
    print(f'Run {results["date"]} on {results["machine"]}: `{results["command"]}`\n')
    print(text)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
