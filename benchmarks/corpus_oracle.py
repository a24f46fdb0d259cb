"""
What the corpus's records carry: each output fitted from its true parameters.

The identification searches each output's parameters globally; this fits them locally from the
true elements (the structure of each path the truth's: a single pole for ``fopdt`` and ``fo1``,
a double pole for ``fo2`` and ``so``), on the same data the identification fits (the record from
its rest where it has one, else the relay window from its settled span), with the same criterion,
levels and steps.  The minimum it reaches is the one a global search that never lost the truth's
basin would return, so its e_f is what the record itself allows.  Its 95 % band at that minimum
says how well the record determines each element (the Cramer-Rao bound of the output-error fit,
linearised).  Where the identification's own worst e_f is far above this one, the search failed;
where both are alike, the record carries no more.

    python benchmarks/corpus_oracle.py --cases benchmarks/results/corpus_snr20_mixtures.json --snr 20 \\
        --jobs 2 --json benchmarks/results/corpus_oracle_snr20.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import corpus  # noqa: E402

SINGLE = ('fopdt', 'fo1')


def true_theta(element: dict, structure: str) -> np.ndarray:
    """The truth's nonlinear parameters in the path's own coordinates (problem.PathStructure)."""
    den, orders, delay = element['den'], element['den_orders'], element['delay']
    if structure == 'fo1':
        order = orders[0]
        return np.array([math.log(den[0]) / order, order, delay])
    l2, l1 = orders[0], orders[1]
    return np.array([math.log(den[1]) / l1, math.log(den[0]) / l2, l1, l2 - l1, delay])


def oracle_row(case: int) -> dict:
    from fracid_ros.core import identification as ident
    from fracid_ros.core.identification import IdentificationOptions
    from fracid_ros.core.metrics import frequency_error
    from fracid_ros.core.preparation import prepare
    from fracid_ros.core.solver import refine
    from fracid_ros.core.statistics import band_radius
    from fracid_ros.core.statistics import output_statistics
    spec, columns, info = corpus.draw_case(case)
    out = {'seed': spec['seed'], 'noise': spec['noise']['snr_db'], 'colour': spec['noise']['colour'],
           'logging': spec['logging'], 'steps': spec['steps'], 'coupling': spec['plant']['coupling'],
           'families': [spec['plant']['elements'][g]['family'] for g in corpus.ELEMENTS]}
    began = time.perf_counter()
    record = corpus.to_record(columns)
    options = IdentificationOptions(window=info['window'])
    try:
        prep = prepare(record, options)
    except Exception as exc:            # noqa: BLE001 - the identification refuses these before a fit
        out['error'] = f'{type(exc).__name__}: {exc}'
        return out
    # The record from a rest assumed just before its first sample is the truth's data only for
    # a record that begins at the step (the oracle knows where logging began).
    record_fits = 'record' in prep.problems and (spec['logging'] == 'at'
                                                 or not prep.problems['record'].rest_assumed)
    kind = 'record' if record_fits else 'window'
    data = prep.problems[kind]
    out['data'] = kind
    # the identification's default search box (identify)
    tau_box = (max(2.0 * record.sample_time, prep.h / prep.ratio, 1e-6), 5.0 * prep.window[1])
    delay_box = (0.0, 0.25 * prep.window[1])
    out['e_f'], out['band'] = {}, {}
    for i in range(2):
        names = [f'g{i + 1}{j + 1}' for j in range(2)]
        kinds = ['fo1' if spec['plant']['elements'][g]['family'] in SINGLE else 'fo2' for g in names]
        structure = kinds[0] if kinds[0] == kinds[1] else '/'.join(kinds)
        problem = ident._output_problem(data, i, structure, options, tau_box, delay_box)
        start = problem.join([problem.paths[j].feasible(true_theta(spec['plant']['elements'][g], kinds[j]))
                              for j, g in enumerate(names)])
        x, cost, converged = refine(problem, start[None], tolerance=1e-8)
        fit = {'x': x[0], 'cost': float(cost[0]), 'converged': bool(converged[0])}
        problem, fit, stats = ident._refine_until_precise(problem, fit, i, data)
        at_truth = output_statistics(problem, start, i, data.relay_rows)
        candidate = ident._Candidate(kind, structure, problem, fit, stats, 0.0, data)
        for j, g in enumerate(names):
            model, entry, band = ident._band(candidate, j, prep.h)
            truth = info['truth'][g]
            wc = np.array([info['w_c'][g]])
            out['e_f'][g] = frequency_error(model, truth, info['w_c'][g])
            err = abs(model.frequency_response(wc)[0] - truth.frequency_response(wc)[0])
            mag = abs(truth.frequency_response(wc)[0])
            radius = float(band_radius(*entry, wc)[0])
            out['band'][g] = {'error': float(err), 'radius': radius, 'relative_at_wc': radius / max(mag, 1e-300),
                              'max_relative': band['max_relative']}
        out.setdefault('cost', {})[f'y{i + 1}'] = {'minimum': float(stats['cost']), 'truth': float(at_truth['cost'])}
    out['worst_e_f'] = max(out['e_f'].values())
    out['elapsed'] = time.perf_counter() - began
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--cases', type=Path, nargs='+', required=True, help='corpus JSON files of earlier runs')
    parser.add_argument('--snr', type=float, metavar='DB', help='only their records at this SNR')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    earlier = [row for path in args.cases for row in json.loads(path.read_text())['rows']]
    by_seed = {row['seed']: row for row in earlier}
    cases = list(dict.fromkeys(row['seed'] // 1000 for row in earlier
                               if args.snr is None or row['noise'] == args.snr))
    if args.jobs > 1:
        import multiprocessing
        pool = multiprocessing.get_context('spawn').Pool(args.jobs)
        results = pool.imap(oracle_row, cases)
    else:
        results = map(oracle_row, cases)
    rows = []
    for row in results:
        found = by_seed.get(row['seed'], {})
        row['identified_worst_e_f'] = found.get('worst_e_f')
        rows.append(row)
        print(f'{row["seed"]:>8d} oracle {row.get("worst_e_f", float("nan")):9.2f} %  identified '
              f'{row["identified_worst_e_f"] if row["identified_worst_e_f"] is not None else float("nan"):9.2f} %  '
              f'{row.get("data", "")} {row.get("error", "")}', file=sys.stderr, flush=True)
        if args.json:
            args.json.write_text(json.dumps({'date': time.strftime('%Y-%m-%d'), 'rows': rows, 'summary': summary(rows)},
                                            indent=1, default=float) + '\n')
    print(json.dumps(summary(rows), indent=1))
    return 0


def summary(rows: list) -> dict:
    """The medians, and the coverage of the bands at the truth's own minimum, white and coloured apart."""
    fitted = [r for r in rows if 'worst_e_f' in r]
    out = _summary(fitted)
    for name, part in (('white', [r for r in fitted if not r.get('colour')]),
                       ('coloured', [r for r in fitted if r.get('colour')])):
        out[name] = _summary(part)
    out['records'] = len(rows)
    return out


def _summary(fitted: list) -> dict:
    both = [r for r in fitted if r.get('identified_worst_e_f') is not None]
    bands = [b for r in fitted for b in r['band'].values()]
    return {
        'fitted': len(fitted),
        'median_oracle_worst_e_f': float(np.median([r['worst_e_f'] for r in fitted])) if fitted else None,
        'median_identified_worst_e_f': float(np.median([r['identified_worst_e_f'] for r in both])) if both else None,
        'oracle_within_5': sum(r['worst_e_f'] <= 5.0 for r in fitted),
        'median_band_at_wc': float(np.median([b['relative_at_wc'] for b in bands])) if bands else None,
        'records_all_bands_under_10': sum(all(b['max_relative'] <= 0.10 for b in r['band'].values()) for r in fitted),
        'oracle_coverage': float(np.mean([b['error'] <= b['radius'] for b in bands])) if bands else None,
        'identified_far_worse': sum(r['identified_worst_e_f'] > 2 * r['worst_e_f'] + 1.0 for r in both),
    }


if __name__ == '__main__':
    sys.exit(main())
