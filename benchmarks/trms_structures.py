"""
TRMS: how close each element structure can come to the exact linearisation, with perfect data.

Each element of the simulator's linearisation at the operating point is fitted in the frequency
domain, by least squares on the relative complex error :math:`(\\hat g - g) / |g|` over a log grid
from 0.05 to 5 rad/s (with dense points around the pitch mode at 2.07 rad/s and the yaw mode at
0.31 rad/s), from ``--trials`` random starts, with the identifier's element structures:

* ``fo2``: :math:`K e^{-Ls} / (a_2 s^{l_2} + a_1 s^{l_1} + 1)` (the double fractional pole);
* ``fo2+fo2``: two of them in parallel with one delay (two modes, partial fractions).

The largest relative error of |g| over the band is the floor that no experiment can bring the
identified element below with that structure (issue 15 asks for 15 %).

    python benchmarks/trms_structures.py [--trials 60] [--structures fo2 fo2+fo2] [--json OUT]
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

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from trms_robustness import linearised_response  # noqa: E402

U_OP = np.array([1.4916, 0.7784])       # V: the operating point's inputs (trms_robustness's default)
#: order bounds as the identifier's double pole has them, at most
ORDER_BOX = (0.05, 2.5)


def double_pole(p, s):
    gain, log_a2, l2, a1, l1, delay = p
    return gain / (np.exp(log_a2) * s ** l2 + a1 * s ** l1 + 1.0) * np.exp(-delay * s)


def two_modes(p, s):
    return double_pole(p[:6], s) + double_pole(np.r_[p[6:11], p[5]], s)


STRUCTURES = {'fo2': (double_pole, 6), 'fo2+fo2': (two_modes, 11)}


def random_start(rng, size, static):
    one = [rng.uniform(-3, 6), rng.uniform(0.5, 2.3), rng.uniform(-3, 3), rng.uniform(0.2, 1.5)]
    if size == 6:
        return np.array([static] + one + [rng.uniform(0, 0.5)])
    other = [rng.uniform(-3, 6), rng.uniform(0.5, 2.3), rng.uniform(-3, 3), rng.uniform(0.2, 1.5)]
    return np.array([static * rng.uniform(-1, 1)] + one + [rng.uniform(0, 0.3), static * rng.uniform(-1, 1)] + other)


def bounds(size):
    lo = [-np.inf, -10, ORDER_BOX[0], -np.inf, ORDER_BOX[0], 0.0]
    hi = [np.inf, 12, ORDER_BOX[1], np.inf, ORDER_BOX[1], 2.0]
    if size == 11:
        lo += lo[:5]
        hi += hi[:5]
    return np.array(lo), np.array(hi)


def best_fit(g, w, structure, trials, seed):
    model, size = STRUCTURES[structure]
    s = 1j * w
    lo, hi = bounds(size)
    rng = np.random.default_rng(seed)

    def residual(p):
        r = (model(p, s) - g) / np.abs(g)
        return np.concatenate([r.real, r.imag])

    best = None
    for _ in range(trials):
        start = np.clip(random_start(rng, size, g[0].real), lo + 1e-9, hi - 1e-9)
        with np.errstate(all='ignore'):
            try:
                fit = least_squares(residual, start, bounds=(lo, hi), max_nfev=400)
            except ValueError:
                continue
        if np.isfinite(fit.cost) and (best is None or fit.cost < best.cost):
            best = fit
    rel = np.abs(np.abs(model(best.x, s)) - np.abs(g)) / np.abs(g)
    k = int(np.argmax(rel))
    return {'max_relative': float(rel[k]), 'at': float(w[k]), 'median_relative': float(np.median(rel)),
            'parameters': best.x.tolist()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--trials', type=int, default=60)
    parser.add_argument('--structures', nargs='+', default=list(STRUCTURES), choices=list(STRUCTURES))
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    w = np.unique(np.concatenate([np.logspace(np.log10(0.05), np.log10(5.0), 300),
                                  np.linspace(0.25, 0.37, 60), np.linspace(1.8, 2.4, 60)]))
    g = linearised_response(U_OP, w)
    out = {'date': time.strftime('%Y-%m-%d'), 'machine': f'{platform.machine()}, {os.cpu_count()} cores',
           'trials': args.trials, 'seed': args.seed, 'fits': {}}
    print(f"{'element':<8}{'structure':<10}{'max |g| error':>14}{'at rad/s':>10}{'median':>8}")
    for structure in args.structures:
        for i in range(2):
            for j in range(2):
                name = f'g{i + 1}{j + 1}'
                fit = best_fit(g[:, i, j], w, structure, args.trials, args.seed)
                out['fits'].setdefault(structure, {})[name] = fit
                print(f"{name:<8}{structure:<10}{100 * fit['max_relative']:13.1f}%{fit['at']:10.3f}"
                      f"{100 * fit['median_relative']:7.1f}%", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + '\n')


if __name__ == '__main__':
    main()
