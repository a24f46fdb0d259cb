"""
Per-step CPU cost of ``LinearTitoPlant.step`` over a long run, early and late.

40 000 steps of each built-in linear plant under a random piecewise-constant input (a new level
every 400 steps): the CPU time of steps 0-20 000 and of 20 000-40 000.  Rational elements step
by their exact recursion (constant cost); fractional ones sum their step table against the whole
history (cost growing with the run).

    python benchmarks/plant_steps.py                      # this checkout's trms_sim
    python benchmarks/plant_steps.py OTHER/src/trms_sim   # another checkout's, to compare
"""

import sys
import time

import numpy as np

if len(sys.argv) > 1:
    sys.path.insert(0, sys.argv[1])
from trms_sim.linear import make_plant  # noqa: E402  (after the path of the checkout to time)

WINDOW = 1000      # steps per timed window
STEPS = 40000

for name in ('g1', 'g2', 'f1'):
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
