"""
Per-step CPU cost of ``LinearTitoPlant.step`` over a long run, early and late.

40 000 steps (``--steps``) of each built-in linear plant under a random piecewise-constant input
(a new level every 400 steps): the CPU time per step over the first and the second half of the
run.  Rational elements step by their exact recursion; fractional ones by an online convolution
of their step table with the history (the last 64 lags directly, older ones by FFT blocks).

    python benchmarks/plant_steps.py                          # this checkout's trms_sim
    python benchmarks/plant_steps.py --checkout OTHER/src/trms_sim   # another checkout's
    python benchmarks/plant_steps.py --steps 200000 --plants f1
"""

import argparse
import sys
import time

import numpy as np

parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
parser.add_argument('--checkout', help="another checkout's src/trms_sim to time")
parser.add_argument('--steps', type=int, default=40000)
parser.add_argument('--plants', default='g1,g2,f1')
args = parser.parse_args()
if args.checkout:
    sys.path.insert(0, args.checkout)
from trms_sim.linear import make_plant  # noqa: E402  (after the path of the checkout to time)

WINDOW = 1000      # steps per timed window
STEPS = args.steps

for name in args.plants.split(','):
    plant = make_plant(name)
    rng = np.random.default_rng(0)
    u = np.zeros(2)
    windows = []
    began = time.process_time()
    for k in range(STEPS):
        if k % 400 == 0:
            u = rng.uniform(-1, 1, 2)
        plant.step(u)
        if (k + 1) % WINDOW == 0:
            windows.append((time.process_time() - began) / WINDOW * 1e6)
            began = time.process_time()
    # medians over the windows of each half: a noisy machine moves single windows 2-fold
    half = len(windows) // 2
    early, late = np.median(windows[:half]), np.median(windows[half:])
    print(f'{name}: {early:.0f} us/step (median over steps 0-{STEPS // 2}), {late:.0f} us/step '
          f'({STEPS // 2}-{STEPS}); late/early {late / early:.2f}')
