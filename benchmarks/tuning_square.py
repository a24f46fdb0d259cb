"""
Tuning of n loops: the joint design against the BLT reference on the Ogunnaike-Ray column (3 x 3).

The column's elements (``trms_sim``'s built-in ``or3``, or a plant YAML such as
``src/trms_sim/config/or3_ogunnaike_ray.yaml``) as FractionalModel (``true``), or the models
identified from relay_pid's shipped ``OR3`` relay run (``identified``, ``fracid_ros.core.identification``
on the noise-free record, the elements of ``--lag-pairs`` fitted as two fractional lags in parallel
with one delay: by default the column's lead-lag g33, which that structure holds exactly;
``--lag-pairs ''`` fits every element with the single or double fractional pole); the loops as
relay_pid's ``OR3`` preset runs them (three P loops, h = 0.25).  Compared, loop by loop:

* ``blt``: Luyben's biggest log-modulus PI (Ziegler-Nichols from each paired element's ultimate
  point, detuned by a common F until L_cm^max = 2n = 6 dB on the sampled model);
* ``new@blt_ms``: the joint design (``fracid_ros.core.tuning.design``, 3n gains) held to Ms_i <=
  the largest of BLT's loop Ms, every loop;
* ``new@MS``: the same design at each ``--ms-max`` (default 1.6 and 2.0);
* ``shipped``: the preset's P loops.

For each: the Ms of every loop (the others closed) and the generalised-Nyquist stability on the
model and on the true elements, the IAE of the step sequence (one setpoint step per loop in turn,
each loop's error over the whole sequence) predicted on the model, and the same sequence measured
on the simulated column (``trms_sim.linear.LinearPlant``, ZOH-exact) under relay_pid's own
``PidController`` laws (``relay_pid.experiment.run_loops``), not the model's prediction.
Prints a table and writes ``benchmarks/results/tuning_square.json``.

``--scaling 1,2,3,4`` also times the design (Ms <= 1.6) on random n x n plants of fractional
first-order lags with dead times (seed 1: diagonal gains 2-4 of either sign, the others 0.15-1;
time constants 1-8 s, orders 0.7-1.2, dead times 0.2-2 s; h = 0.1 s, P loops at 0.3 / g_ii),
each against its BLT reference on the same model: how the time grows with n.

    python benchmarks/tuning_square.py [--plant or3|PATH.yaml] [--sources true,identified]
                                       [--lag-pairs g33|''] [--ms-max 1.6,2.0] [--structure pid|pi] [--maxiter 60]
                                       [--scaling 1,2,3,4] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import sys
import time

from fracid_ros.core import tuning
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.record import Record
import numpy as np
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import relay_pid_controller
from relay_pid.experiment import run_loops
from relay_pid.presets import get_preset
from relay_pid.presets import make_controller
from trms_sim.linear import LinearPlant
from trms_sim.linear import plant_spec

SOURCES = ('true', 'identified')
#: The column's elements fitted as a lag pair by default: g33 = 0.87 (11.61 s + 1) / ((3.89 s + 1)(18.8 s + 1)) e^-s
#: is exactly two first-order lags in parallel with one delay.
COLUMN_LAG_PAIRS = ('g33',)


def true_models(spec) -> dict:
    """The plant's exact elements as FractionalModel (the same coefficients, orders and delays)."""
    return {f'g{i + 1}{j + 1}': FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients,
                                                e.den_orders, e.delay)
            for i, row in enumerate(spec.elements) for j, e in enumerate(row)}


def identified_models(spec, preset, lag_pairs=()) -> tuple[dict, float, bool]:
    """
    The models identified from the preset's relay run on the plant (noise-free): models, seconds, ok.

    ``lag_pairs``: the elements fitted as two fractional lags in parallel with one delay
    (:attr:`IdentificationOptions.lag_pairs`).
    """
    run = run_loops(LinearPlant(spec.elements, preset['sample_time']), make_controller(preset), preset['duration'],
                    preset['t0'])
    started = time.perf_counter()
    result = identify(Record.from_dataset_array(run.as_array()), IdentificationOptions(lag_pairs=tuple(lag_pairs)))
    return result.models, time.perf_counter() - started, bool(result.ok)


def measure(spec, loops: tuning.LoopSettings, pids, steps: tuning.StepSequence) -> tuning.ClosedLoopResponse:
    """The step sequence on the simulated plant under relay_pid's PidController laws, in loop order."""
    h = loops.sample_time
    *ks, n = steps.indices(h)
    times = np.zeros(loops.n)
    target = np.zeros(loops.n)
    for i, (m, _) in enumerate(loops.pairing):
        # setpoints are by output; each changes half a sample before its step's sample
        times[m] = (ks[i] - 0.5) * h
        target[m] = steps.amplitudes[i]

    def setpoints(t):
        return np.where(t >= times, target, 0.0)
    ctl = relay_pid_controller([PidController(PidGains(**p.as_dict()), h, u_min=lo, u_max=hi,
                                              anti_windup=loops.anti_windup)
                                for p, (lo, hi) in zip(pids, loops.u_limits)], [Relay(1.0)] * loops.n,
                               setpoints=setpoints, pairing=loops.pairing)
    rec = run_loops(LinearPlant(spec.elements, h), ctl, n * h, None)
    order_y = [m for m, _ in loops.pairing]
    order_u = [a for _, a in loops.pairing]
    return tuning.ClosedLoopResponse(rec.t, rec.r.T[order_y], rec.y.T[order_y], rec.u.T[order_u], np.array([True]))


def row(label: str, ev: tuning.Evaluation, measured: tuning.Performance, truth: tuning.Robustness,
        seconds: float | None = None) -> dict:
    pred = ev.performance
    return {
        'label': label, 'pids': [p.as_dict() for p in ev.pids],
        'ms': list(ev.robustness.ms), 'stable': ev.robustness.stable,
        'ms_true': list(truth.ms), 'stable_true': truth.stable,
        'iae_predicted': list(pred.iae), 'iae_measured': list(measured.iae),
        'iae_total_predicted': pred.iae_total, 'iae_total_measured': measured.iae_total,
        'overshoot_predicted': list(pred.overshoot), 'overshoot_measured': list(measured.overshoot),
        'u_peak_measured': list(measured.u_peak), 'feasible': ev.feasible, 'reasons': list(ev.reasons),
        'design_s': seconds,
    }


def run(spec, source: str, ms_values, structure: str, maxiter: int, lag_pairs=()) -> dict:
    """BLT, the designs, the shipped loops on one model of the plant; each measured on the plant."""
    preset = get_preset('OR3')
    loops = tuning.LoopSettings.from_preset(preset)
    fit_s, fit_ok = 0.0, True
    if source == 'true':
        models = true_models(spec)
    else:
        models, fit_s, fit_ok = identified_models(spec, preset, lag_pairs)
    truth = true_models(spec)
    started = time.perf_counter()
    reference = tuning.blt(models, loops)
    blt_s = time.perf_counter() - started
    steps = tuning.DesignOptions().step_sequence(models, loops.pairing)
    ref_eval = tuning.evaluate(models, loops, reference.pids, tuning.DesignOptions(steps=steps))
    blt_ms = max(ref_eval.robustness.ms)
    cases = [('new@blt_ms', blt_ms)] + [(f'new@{v:g}', v) for v in ms_values]
    evaluations = [('blt', ref_eval, blt_s)]
    for label, ms_max in cases:
        options = tuning.DesignOptions(ms_max=ms_max, structure=structure, maxiter=maxiter, steps=steps)
        t0 = time.perf_counter()
        res = tuning.design(models, loops, options, reference=reference)
        evaluations.append((label, res.new, time.perf_counter() - t0))
    evaluations.append(('shipped', tuning.evaluate(models, loops, None, tuning.DesignOptions(steps=steps)), None))
    rows = []
    for label, ev, seconds in evaluations:
        measured = tuning.performance(measure(spec, loops, ev.pids, steps), steps, loops)
        rows.append(row(label, ev, measured, tuning.robustness(truth, loops.with_pids(ev.pids)), seconds))
    return {'model': source, 'identification_s': fit_s, 'identification_ok': fit_ok,
            'lag_pairs': list(lag_pairs) if source == 'identified' else [],
            'models': {k: str(m) for k, m in models.items()}, 'blt_detuning': reference.detuning,
            'blt_lcm_db': reference.lcm, 'blt_ms_max': blt_ms, 'structure': structure, 'maxiter': maxiter,
            'steps': steps.to_dict(), 'rows': rows}


def random_models(n: int, seed: int = 1) -> dict:
    """A random n x n plant of fractional first-order lags with dead times (module docstring)."""
    rng = np.random.default_rng(seed)
    gains = 0.5 * rng.uniform(0.3, 2.0, (n, n)) * rng.choice([-1, 1], (n, n))
    gains[np.diag_indices(n)] = 2.0 * rng.uniform(1.0, 2.0, n) * rng.choice([-1, 1], n)
    return {f'g{i + 1}{j + 1}': FractionalModel.single_pole(gains[i, j], rng.uniform(1.0, 8.0), rng.uniform(0.7, 1.2),
                                                              1.0, delay=round(rng.uniform(0.2, 2.0), 1))
            for i in range(n) for j in range(n)}


def scaling(sizes, structure: str, maxiter: int) -> list:
    """Design time, evaluations and outcome on a random plant of each size."""
    out = []
    print(f'design time against n (random plants, seed 1, {structure}, Ms <= 1.6):')
    print(f'  {"n":>2s} {"design s":>9s} {"CPU s":>7s} {"evals":>6s} {"ms/eval":>8s} {"ok":>5s} {"max Ms":>7s} '
          f'{"IAE new":>8s} {"IAE BLT":>8s}')
    for n in sizes:
        models = random_models(n)
        gains = [models[f'g{i + 1}{i + 1}'].static_gain() for i in range(n)]
        loops = tuning.LoopSettings(0.1, tuple(tuning.PidSettings(0.3 / k) for k in gains))
        t0, c0 = time.perf_counter(), time.process_time()
        res = tuning.design(models, loops, tuning.DesignOptions(structure=structure, maxiter=maxiter))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ref = res.reference.performance.iae_total if res.reference is not None else float('nan')
        row_ = {'n': n, 'design_s': wall, 'design_cpu_s': cpu, 'evaluations': res.evaluations, 'ok': res.ok,
                'ms': list(res.new.robustness.ms), 'stable': res.new.robustness.stable,
                'iae_total': res.new.performance.iae_total, 'iae_total_blt': ref}
        out.append(row_)
        print(f'  {n:2d} {wall:9.1f} {cpu:7.1f} {res.evaluations:6d} {1e3 * cpu / res.evaluations:8.2f} '
              f'{str(res.ok):>5s} {max(row_["ms"]):7.3f} {row_["iae_total"]:8.2f} {ref:8.2f}', flush=True)
    return out


def print_result(res: dict) -> None:
    n = len(res['rows'][0]['ms'])
    pairs = ', '.join(res.get('lag_pairs') or ()) or 'none'
    fit = '' if res['model'] == 'true' else \
        f', identified in {res["identification_s"]:.1f} s, ok {res["identification_ok"]}, lag pairs {pairs}'
    print(f'OR3 ({res["model"]} model{fit}): steps {res["steps"]["amplitudes"]} every {res["steps"]["segment"]:.1f} s, '
          f'BLT F = {res["blt_detuning"]:.3f} (L_cm {res["blt_lcm_db"]:.2f} dB), '
          f'largest BLT Ms {res["blt_ms_max"]:.3f}')
    head = ' '.join(f'{"Ms" + str(i + 1):>6s}' for i in range(n))
    iae = ' '.join(f'{"IAE" + str(i + 1):>8s}' for i in range(n))
    print(f'  {"gains":11s} {head} {"GN":>6s} {iae} {"IAE pred":>9s} {"IAE meas":>9s} '
          f'{"max OS %":>8s} {"design s":>8s}')
    for r in res['rows']:
        ms = ' '.join(f'{v:6.3f}' for v in r['ms'])
        meas = ' '.join(f'{v:8.2f}' for v in r['iae_measured'])
        stable = 'stable' if r['stable'] and r['stable_true'] else 'UNSTABLE'
        seconds = f'{r["design_s"]:8.1f}' if r['design_s'] is not None else f'{"":8s}'
        print(f'  {r["label"]:11s} {ms} {stable:>6s} {meas} {r["iae_total_predicted"]:9.2f} '
              f'{r["iae_total_measured"]:9.2f} {max(r["overshoot_measured"]):8.1f} {seconds}')
    blt = next(r for r in res['rows'] if r['label'] == 'blt')
    for r in res['rows']:
        if r['label'].startswith('new'):
            equal_or_lower = max(r['ms']) <= res['blt_ms_max'] + 1e-12
            change = 100 * (r['iae_total_measured'] / blt['iae_total_measured'] - 1)
            relation = '<=' if equal_or_lower else '>'
            print(f'  {r["label"]}: measured IAE {r["iae_total_measured"]:.2f} against BLT '
                  f'{blt["iae_total_measured"]:.2f} ({change:+.0f} %), largest Ms {max(r["ms"]):.3f} '
                  f'({relation} BLT\'s {res["blt_ms_max"]:.3f})')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--plant', default='or3', help="trms_sim plant name or YAML path (default 'or3')")
    parser.add_argument('--sources', default=','.join(SOURCES), help='models to tune on: true, identified')
    parser.add_argument('--lag-pairs', default=None, metavar='gIJ,...',
                        help='elements of the identified model fitted as two fractional lags in parallel with one '
                             "delay (default for the column: g33, its lead-lag; '' for none)")
    parser.add_argument('--ms-max', default='1.6,2.0', help='Ms limits of the extra designs (comma-separated)')
    parser.add_argument('--structure', choices=('pid', 'pi'), default='pid')
    parser.add_argument('--maxiter', type=int, default=60, help='generations of the search (default 60)')
    parser.add_argument('--scaling', default='', metavar='N1,N2,...',
                        help='also time the design on random plants of these sizes (default: none)')
    parser.add_argument('--json', type=Path, default=Path(__file__).parent / 'results' / 'tuning_square.json')
    args = parser.parse_args(argv)
    spec = plant_spec(args.plant)
    if len(spec.elements) != 3:
        parser.error(f'{args.plant} has {len(spec.elements)} outputs; the OR3 loops are 3')
    ms_values = [float(v) for v in args.ms_max.split(',') if v]
    if args.lag_pairs is None:
        lag_pairs = COLUMN_LAG_PAIRS if args.plant == 'or3' else ()
    else:
        lag_pairs = tuple(v for v in args.lag_pairs.replace(',', ' ').split() if v)
    try:
        IdentificationOptions(lag_pairs=lag_pairs)
    except ValueError as exc:
        parser.error(str(exc))
    out = []
    for source in (v for v in args.sources.split(',') if v):
        if source not in SOURCES:
            parser.error(f'unknown source {source!r}; known: {", ".join(SOURCES)}')
        res = run(spec, source, ms_values, args.structure, args.maxiter, lag_pairs)
        print_result(res)
        out.append(res)
    sizes = [int(v) for v in args.scaling.split(',') if v]
    timing = scaling(sizes, args.structure, args.maxiter) if sizes else []
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        'date': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
        'machine': f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}',
        'command': 'python benchmarks/tuning_square.py ' + ' '.join(argv if argv is not None else sys.argv[1:]),
        'plant': args.plant, 'results': out, 'scaling': timing}, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
