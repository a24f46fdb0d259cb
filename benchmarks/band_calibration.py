"""
Whether the 95 % bands are 95 % bands: the coverage of the true response over noise seeds.

One plant and one experiment design, the measurement noise inside the loops (as
``closed_loop_noise.py`` puts it there), identified again for each seed; for each element, how
often the true frequency response at the corpus's w_c (the true element's phase crossover,
``corpus.crossover``) lies inside the reported 95 % band, the median of the error over the
radius (0.49 for an exact linearised band of a complex Gaussian error with equal variances:
the root of chi-square's median over its 95 % quantile, both with 2 degrees of freedom), and
the band's median radius relative to the response.

    python benchmarks/band_calibration.py --plant G1 --seeds 40 [--snr 20] [--variant preset|common]
        [--structure fo1|auto] [--jobs 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

import closed_loop_noise  # noqa: E402
import corpus  # noqa: E402
from fracid_ros.core.identification import identify  # noqa: E402
import numpy as np  # noqa: E402
from relay_pid.experiment import gaussian_noise  # noqa: E402
from relay_pid.presets import get_preset  # noqa: E402
from trms_sim.noise import noise_std_for_snr  # noqa: E402

#: noise seeds start here, apart from closed_loop_noise.py's 0..N-1
SEED_OFFSET = 1000


def _setup(plant: str, snr: float, variant: str) -> tuple:
    preset = get_preset(plant, **closed_loop_noise.VARIANTS[variant])
    clean = closed_loop_noise.run(plant, variant=variant)
    window = (clean.t >= clean.t0) & (clean.t < clean.t0 + preset['window'])
    return preset, noise_std_for_snr(clean.y[window], snr), closed_loop_noise.elements_of(plant)


def one_seed(args: tuple) -> dict:
    """Identify one noisy run: per element (error at w_c, band radius there, |G(j w_c)|)."""
    plant, snr, variant, structure, seed = args
    preset, std, truth = _setup(plant, snr, variant)
    record = closed_loop_noise.run(plant, gaussian_noise(std, SEED_OFFSET + seed), variant)
    result = identify(record, structure=structure)
    out = {}
    for name, element in truth.items():
        w = np.array([corpus.crossover(element, preset['sample_time'])])
        true = element.frequency_response(w)[0]
        error = abs(result.models[name].frequency_response(w)[0] - true)
        out[name] = (float(error), float(result.band_radius(name, w)[0]), float(abs(true)))
    return {'seed': seed, 'ok': bool(result.ok), 'structure': result.structure, 'elements': out}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--plant', default='G1')
    parser.add_argument('--seeds', type=int, default=40)
    parser.add_argument('--snr', type=float, default=20.0)
    parser.add_argument('--variant', choices=sorted(closed_loop_noise.VARIANTS), default='preset')
    parser.add_argument('--structure', default='auto')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    work = [(args.plant, args.snr, args.variant, args.structure, seed) for seed in range(args.seeds)]
    began = time.perf_counter()
    if args.jobs > 1:
        import multiprocessing
        with multiprocessing.get_context('spawn').Pool(args.jobs) as pool:
            runs = pool.map(one_seed, work, chunksize=1)
    else:
        runs = [one_seed(w) for w in work]
    summary = {}
    for name in runs[0]['elements']:
        e = np.array([r['elements'][name] for r in runs])
        summary[name] = {'coverage': float(np.mean(e[:, 0] <= e[:, 1])),
                         'median_error_over_radius': float(np.median(e[:, 0] / e[:, 1])),
                         'median_relative_radius': float(np.median(e[:, 1] / e[:, 2]))}
        print(f'{name}: inside the band {100 * summary[name]["coverage"]:.0f} %, median error / radius '
              f'{summary[name]["median_error_over_radius"]:.2f}, median radius '
              f'{100 * summary[name]["median_relative_radius"]:.1f} % of |G|')
    print(f'{args.seeds} seeds, structures {sorted({r["structure"] for r in runs})}, '
          f'{time.perf_counter() - began:.0f} s')
    if args.json:
        args.json.write_text(json.dumps({'date': time.strftime('%Y-%m-%d'), 'options': vars(args) | {'json': None},
                                         'summary': summary, 'runs': runs}, indent=1, default=str) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
