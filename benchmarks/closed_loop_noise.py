"""
Identification with the measurement noise inside the loops, as on a rig.

``identification.py`` adds the noise to a noise-free record afterwards, so the inputs carry none
of it.  Here the noise is on the outputs the controller measures (relay_pid's PIDs and relays
act on it, and the recorded inputs carry it back), at the same SNR definition: the noise
variance is var(y_dev) / 10^(SNR/10) of the noise-free run over the relay window.  Core
defaults, seeds 0..N-1.  ``--colour a`` makes the noise a first-order autoregression of
coefficient a (same variance); ``--noise-model`` sets the identification's option.

    python benchmarks/closed_loop_noise.py [--seeds 5] [--snr 20] [--variant preset|common] [--json OUT]
    python benchmarks/closed_loop_noise.py --plants G1 --seeds 3 --colour 0.9 --noise-model off   # then auto
    python benchmarks/closed_loop_noise.py --plants OR3 --seeds 10 --lag-pair g33    # the 3 x 3 column
    python benchmarks/closed_loop_noise.py --plants OR3 --seeds 10 --lag-pair g33 --variant staggered3
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fracid_ros.core.identification import identify  # noqa: E402
from fracid_ros.core.metrics import frequency_error  # noqa: E402
from fracid_ros.core.metrics import static_gain_error  # noqa: E402
from fracid_ros.core.record import Record  # noqa: E402
import numpy as np  # noqa: E402
from relay_pid.experiment import autoregressive_noise  # noqa: E402
from relay_pid.experiment import gaussian_noise  # noqa: E402
from relay_pid.experiment import run_loops  # noqa: E402
from relay_pid.experiment import run_relay_experiment  # noqa: E402
from relay_pid.presets import get_preset  # noqa: E402
from relay_pid.presets import make_controller  # noqa: E402
from trms_sim.linear import LinearPlant  # noqa: E402
from trms_sim.linear import make_plant  # noqa: E402
from trms_sim.linear import plant_spec  # noqa: E402
from trms_sim.noise import noise_std_for_snr  # noqa: E402


#: Experiment variants: the shipped preset, or one common setpoint step and equal relay heights.
VARIANTS = {'preset': {}, 'common': {'setpoint': {'step_delay': (0.0, 0.0)}, 'relay': {'height': (0.1, 0.1)}},
            # the column with its three setpoint steps 60 apart (three steady states, so that each
            # static gain of y3's paths is determined) and its relays from 330, when all have settled
            'staggered3': {'setpoint': {'step_delay': (0.0, 60.0, 120.0)}, 't0': 330.0, 'duration': 530.0},
            # and loop 3 at a lower P gain with a taller relay, so that u3 moves less with y3
            'staggered3_loop3': {'setpoint': {'step_delay': (0.0, 60.0, 120.0)}, 't0': 330.0, 'duration': 530.0,
                                 'gains': ({'kp': 1.5, 'ki': 0.0, 'kd': 0.0}, {'kp': -0.3, 'ki': 0.0, 'kd': 0.0},
                                           {'kp': 1.0, 'ki': 0.0, 'kd': 0.0}),
                                 'relay': {'height': (0.3, 0.15, 1.0)}}}


def run(plant: str, noise=None, variant: str = 'preset') -> Record:
    preset = get_preset(plant, **VARIANTS[variant])
    if len(plant_spec(plant.lower()).elements) != 2:
        # n loops: the same closed loop through relay_pid's n-loop controller
        rec = run_loops(LinearPlant(plant_spec(plant.lower()).elements, preset['sample_time']),
                        make_controller(preset), preset['duration'], preset['t0'], noise=noise)
        return Record.from_dataset_array(rec.as_array())
    rec = run_relay_experiment(make_plant(plant.lower(), preset['sample_time']), make_controller(preset),
                               preset['duration'], preset['t0'], noise=noise)
    return Record.from_dataset_array(rec.as_array())


def elements_of(plant: str) -> dict:
    """The plant's elements (trms_sim TransferElement objects) by name, g11 .. gnn."""
    rows = plant_spec(plant.lower()).elements
    return {f'g{i + 1}{j + 1}': g for i, row in enumerate(rows) for j, g in enumerate(row)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--plants', default='G1,G2')
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--snr', type=float, default=20.0)
    parser.add_argument('--variant', choices=sorted(VARIANTS), default='preset',
                        help='preset: the shipped experiment; common: one common setpoint step, equal relays (0.1); '
                             'staggered3: the column (OR3) with its three steps 60 apart; staggered3_loop3: and '
                             'loop 3 at kp 1.0 with a relay of 1.0')
    parser.add_argument('--colour', type=float, default=0.0,
                        help='AR(1) coefficient of the noise, 0 <= a < 1 (default 0: white)')
    parser.add_argument('--noise-model', choices=('auto', 'off'), help="the identification's noise_model option")
    parser.add_argument('--lag-pair', action='append', default=[], metavar='gIJ',
                        help="an element fitted as two lags in parallel (the identification's lag_pairs; "
                             'the column: --plants OR3 --lag-pair g33)')
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    if not 0.0 <= args.colour < 1.0:
        parser.error(f'--colour must be in [0, 1); got {args.colour}')
    options = {'noise_model': args.noise_model} if args.noise_model else {}
    if args.lag_pair:
        options['lag_pairs'] = tuple(args.lag_pair)
    out = {'date': time.strftime('%Y-%m-%d'), 'snr_db': args.snr, 'variant': args.variant, 'colour': args.colour,
           'noise_model': args.noise_model or 'auto', 'plants': {}}
    for plant in args.plants.split(','):
        preset = get_preset(plant, **VARIANTS[args.variant])
        clean = run(plant, variant=args.variant)
        win = (clean.t >= clean.t0) & (clean.t < clean.t0 + preset['window'])
        std = noise_std_for_snr(clean.y[win], args.snr)
        truth = elements_of(plant)
        names = tuple(truth)
        runs = []
        for seed in range(args.seeds):
            noise = autoregressive_noise(std, args.colour, seed) if args.colour > 0 else gaussian_noise(std, seed)
            record = run(plant, noise, args.variant)
            began = time.perf_counter()
            result = identify(record, **options)
            runs.append({'seed': seed, 'elapsed': time.perf_counter() - began, 'ok': result.ok,
                         'structure': result.structure, 'warnings': list(result.warnings),
                         'e_f': {g: frequency_error(result.models[g], truth[g]) for g in names},
                         'gain': {g: static_gain_error(result.models[g], truth[g]) for g in names}})
            print(f'{plant} seed {seed}: {runs[-1]["elapsed"]:.1f} s, ok {result.ok}, e_f '
                  + ' '.join(f'{runs[-1]["e_f"][g]:.2f}' for g in names), file=sys.stderr)
        median = {g: float(np.median([r['e_f'][g] for r in runs])) for g in names}
        worst = {g: float(np.max([r['e_f'][g] for r in runs])) for g in names}
        # the median over the seeds of each record's worst element, the figure for n loops
        median_worst = float(np.median([max(r['e_f'].values()) for r in runs]))
        out['plants'][plant] = {'noise_std': std.tolist(), 'runs': runs, 'median_e_f': median,
                                'worst_e_f': worst, 'median_of_worst_e_f': median_worst}
        print(f'{plant}, noise in the loop at {args.snr:g} dB, {args.seeds} seeds: median e_f '
              + ', '.join(f'{g} {median[g]:.2f}' for g in names) + ' %; worst '
              + ', '.join(f'{g} {worst[g]:.2f}' for g in names) + f' %; median of the worst {median_worst:.2f} %')
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
