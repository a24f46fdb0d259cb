"""
Plants of n loops: random n x n plants and the Ogunnaike-Ray column, identified from one relay run.

Each random plant has fractional first-order lags with dead times (gains 0.3-2 of either sign,
the diagonal twice as strong; time constants 1-8 s; orders 0.7-1.2; dead times 0.2-2 s), P
loops at 0.3-0.6 of the own path's gain, setpoints stepped at 2 s, relays of distinct heights
(0.1-0.3) from t0 = 60 s, a 120 s window at 0.1 s, no noise.  ``--column`` also runs the
Ogunnaike-Ray column (``or3``, its g33 with a zero) and its variant with g33 a first-order lag,
under relay_pid's ``OR3`` preset, and the published column again with g33 fitted as a lag pair
(``lag_pairs=('g33',)``) under the single pole and under ``auto``.  Printed per record: the fit
time (wall and CPU), the verdict, the worst e_f and static-gain error over the n^2 elements; per
n: how many records are ok, how many ok ones are within 1 %, how many worse than 10 % are ok
(none should be), and the median fit time per output and of the whole fit against the TITO
records' in the same run.

    python benchmarks/square.py [--sizes 1 2 3 4] [--seeds 8] [--column] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from fracid_ros.core.identification import identify
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import static_gain_error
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
from trms_sim.linear import TransferElement


def relay_run(elements, sample_time, kp, heights, setpoints, t0, window, step_time=2.0):
    """A noise-free record: P loops (loop i on y_i and u_i), setpoints stepped at ``step_time``, relays from t0."""
    n = len(elements)
    plant = LinearPlant(elements, sample_time)
    pids = [PidController(PidGains(kp[i], 0.0), sample_time) for i in range(n)]
    signs = [int(np.sign(elements[i][i].static_gain())) for i in range(n)]
    relays = [Relay(heights[i], sign=signs[i]) for i in range(n)]
    target = np.asarray(setpoints, dtype=float)
    controller = relay_pid_controller(pids, relays, setpoints=lambda t: target * (t >= step_time))
    return Record.from_dataset_array(run_loops(plant, controller, t0 + window, t0).as_array())


def random_plant(n, seed):
    """A random n x n plant (module docstring) and its relay run: ``(elements, record)``."""
    rng = np.random.default_rng(seed)
    gains = rng.uniform(0.3, 2.0, (n, n)) * rng.choice([-1, 1], (n, n))
    gains[np.diag_indices(n)] *= 2.0
    elements = [[TransferElement.first_order(gains[i, j], rng.uniform(1.0, 8.0), rng.uniform(0.2, 2.0),
                                             rng.uniform(0.7, 1.2)) for j in range(n)] for i in range(n)]
    # relays of distinct heights: the loops oscillate at their own frequencies, the inputs do
    # not move together
    kp = rng.uniform(0.3, 0.6, n) / np.diag(gains)
    heights = rng.permutation(np.linspace(0.1, 0.3, n)) if n > 1 else np.array([0.2])
    setpoints = rng.uniform(0.5, 1.0, n) * rng.choice([-1, 1], n)
    return elements, relay_run(elements, 0.1, kp, heights, setpoints, t0=60.0, window=120.0)


def column(first_order_g33: bool):
    """The Ogunnaike-Ray column (optionally g33 a first-order lag) under relay_pid's OR3 preset: (elements, record)."""
    elements = [list(row) for row in plant_spec('or3').elements]
    if first_order_g33:
        elements[2][2] = TransferElement.first_order(0.87, 11.0, 1.0)
    preset = get_preset('OR3')
    run = run_loops(LinearPlant(elements, preset['sample_time']), make_controller(preset), preset['duration'],
                    preset['t0'])
    return elements, Record.from_dataset_array(run.as_array())


def errors(result, elements) -> list:
    n = len(elements)
    return [frequency_error(result.models[f'g{i + 1}{j + 1}'], elements[i][j]) for i in range(n) for j in range(n)]


def gain_errors(result, elements) -> list:
    n = len(elements)
    return [static_gain_error(result.models[f'g{i + 1}{j + 1}'], elements[i][j]) for i in range(n) for j in range(n)]


def run_one(name, elements, record, structure='fo1', lag_pairs=()) -> dict:
    started, cpu = time.perf_counter(), time.process_time()
    result = identify(record, structure=structure, lag_pairs=lag_pairs)
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu
    e = errors(result, elements)
    gain = gain_errors(result, elements)
    row = {'case': name, 'n': len(elements), 'seconds': elapsed, 'cpu_seconds': cpu, 'ok': result.ok,
           'evaluations': sum(f.evaluations for f in result.fits.values()), 'worst_e_f': max(e),
           'e_f': e, 'static_gain_error': gain, 'reasons': result.reasons}
    print(f'{name:>12}  n={len(elements)}  {elapsed:6.1f} s ({cpu:6.1f} s CPU)  ok={str(result.ok):5}  '
          f'worst e_f {max(e):8.3f} %, static gain {max(gain):8.3f} %', flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=[1, 2, 3, 4])
    parser.add_argument('--seeds', type=int, default=8)
    parser.add_argument('--column', action='store_true', help='also the Ogunnaike-Ray column and its variant')
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    rows = []
    for n in args.sizes:
        for seed in range(args.seeds):
            elements, record = random_plant(n, seed)
            rows.append(run_one(f'random {seed}', elements, record))
    if args.column:
        for first_order in (True, False):
            elements, record = column(first_order)
            rows.append(run_one('or3 fo g33' if first_order else 'or3', elements, record))
        # the published g33 (a lead-lag) as two lags in parallel, under the default structure too
        for structure in ('fo1', 'auto'):
            rows.append(run_one(f'or3 pair {structure}', elements, record, structure, lag_pairs=('g33',)))
    print()
    per_output, cpu_whole = {}, {}
    for n in args.sizes:
        mine = [r for r in rows if r['n'] == n and r['case'].startswith('random')]
        ok = [r for r in mine if r['ok']]
        per_output[n] = float(np.median([r['seconds'] / n for r in mine]))
        cpu_whole[n] = float(np.median([r['cpu_seconds'] for r in mine]))
        print(f'n = {n}: {len(ok)} of {len(mine)} ok, {sum(r["worst_e_f"] <= 1.0 for r in ok)} of them within 1 %, '
              f'{sum(r["worst_e_f"] > 10.0 for r in ok)} ok worse than 10 %; '
              f'median fit {per_output[n]:.2f} s per output'
              + (f' ({per_output[n] / per_output[2]:.2f} x the TITO records\')' if 2 in per_output and n != 2 else '')
              + f'; median CPU time of the whole fit {cpu_whole[n]:.2f} s'
              + (f' ({cpu_whole[n] / cpu_whole[2]:.2f} x TITO)' if 2 in cpu_whole and n != 2 else ''))
    if args.json:
        args.json.write_text(json.dumps({'rows': rows, 'seconds_per_output': per_output,
                                         'cpu_seconds_whole_fit': cpu_whole}, indent=1))


if __name__ == '__main__':
    main()
