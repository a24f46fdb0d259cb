#!/usr/bin/env python3
"""
The offline command's wall time against the dense HWOM evaluation, measured in the same run.

Issue 14 asks that ``fracid identify`` on a Wood-Berry CSV with ``--samples 1024``, process start
included, cost at most 5 dense HWOM evaluations at M = 1024 (the paper's method as written:
``models.simulate(..., method='dense')``, a single pole).  A ratio measured in one run holds on
another machine; seconds do not.  For each plant the shipped noise-free relay record is written
as the interface's CSV, then the dense evaluation and the command are timed alternately,
``--repeats`` times each; the medians and their ratio are printed (and written with ``--json``).

Its first row, ``fracid identify`` on the TRMS sample bag in at most 3 s, is measured the same way
with ``--bags`` (the command on each bag as it is, one block per sample):

    python benchmarks/cli_speed.py --plants G1 G2 --repeats 3 --json benchmarks/results/cli_speed.json
    python benchmarks/cli_speed.py --plants --bags bags/sample_trms_20261213_103216 --repeats 3
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from experiments import relay_record  # noqa: E402
from fracid_ros.core.models import FractionalModel  # noqa: E402
from fracid_ros.core.models import simulate  # noqa: E402

M = 1024


def dense_evaluation() -> float:
    """Seconds of one dense HWOM evaluation of a single fractional pole at M = 1024."""
    model = FractionalModel.single_pole(12.8, 16.7, 0.95, 1.0, 1.3)
    u = np.random.default_rng(0).standard_normal(M)
    began = time.perf_counter()
    simulate(model, u, 128.0, method='dense')
    return time.perf_counter() - began


def command(data: Path, structure: str, samples: int | None = M) -> float:
    """Wall seconds of ``fracid identify DATA [--samples 1024]`` in a fresh process (exit 0 or 1 both count)."""
    began = time.perf_counter()
    blocks = ['--samples', str(samples)] if samples else []
    done = subprocess.run([sys.executable, '-m', 'fracid_ros.cli', 'identify', str(data), *blocks,
                           '--structure', structure], capture_output=True, text=True)
    seconds = time.perf_counter() - began
    if done.returncode not in (0, 1):
        raise RuntimeError(f'fracid identify {data} exited with {done.returncode}:\n{done.stderr[-2000:]}')
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--plants', nargs='*', default=['G1', 'G2'], choices=['G1', 'G2'])
    parser.add_argument('--bags', nargs='*', type=Path, default=[],
                        help='bags (or CSV) identified as they are, one block per sample')
    parser.add_argument('--structure', default='auto', choices=['fo1', 'fo2', 'auto'])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for plant in args.plants:
            record, _ = relay_record(plant)
            path = Path(tmp, f'{plant.lower()}.csv')
            record.to_csv(path)
            dense, wall = [], []
            for _ in range(args.repeats):
                dense.append(dense_evaluation())
                wall.append(command(path, args.structure))
            row = {'plant': plant, 'structure': args.structure, 'samples': M, 'dense_s': dense, 'command_s': wall,
                   'ratio': statistics.median(wall) / statistics.median(dense)}
            rows.append(row)
            print(f'{plant}: fracid identify {statistics.median(wall):.2f} s, dense evaluation '
                  f'{statistics.median(dense):.3f} s (medians of {args.repeats}): '
                  f'{row["ratio"]:.1f} dense evaluations', flush=True)
    for bag in args.bags:
        dense, wall = [], []
        for _ in range(args.repeats):
            dense.append(dense_evaluation())
            wall.append(command(bag, args.structure, samples=None))
        row = {'bag': str(bag), 'structure': args.structure, 'dense_s': dense, 'command_s': wall,
               'ratio': statistics.median(wall) / statistics.median(dense)}
        rows.append(row)
        print(f'{bag}: fracid identify {statistics.median(wall):.2f} s, dense evaluation '
              f'{statistics.median(dense):.3f} s (medians of {args.repeats}): '
              f'{row["ratio"]:.1f} dense evaluations', flush=True)
    if args.json:
        args.json.write_text(json.dumps({'date': datetime.date.today().isoformat(), 'machine': platform.node(),
                                         'cpus': os.cpu_count(), 'rows': rows}, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
