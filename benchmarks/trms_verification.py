"""
TRMS: identify from the shipped relay experiment, then verify on fresh closed-loop runs (Table 3).

1. The shipped TRMS experiment (relay_pid preset 'TRMS': settle at the operating point, the
   experiment's probe steps, relays 0.02/0.04 V 70 s after its start, t0 = 130 s) on the
   nonlinear simulator, without ROS; the record from 3 s before the first probe step (what the
   recorder keeps with the demo's pre-window) is identified with the core's defaults.
2. Verification runs of the same loops, relays out, from the rest: the same swing to the
   operating point, then either setpoint steps or the paper's mixed sinusoids (Table 3),
   centred on the operating point, at the paper's amplitudes and at a quarter of them.  The
   models are driven with each run's measured inputs from the settled operating point
   (:func:`fracid_ros.core.validation.validate`); e_t (eq. 35) and
   100 ||y - yhat|| / ||y - y(0)|| per output.
3. The same for the exact linearisation of the simulator at the operating point (Jacobians of
   the ODE, ZOH-discretised): what any linear model can reach on these runs.

    python benchmarks/trms_verification.py [--json benchmarks/results/trms_verification.json]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import time

from fracid_ros.core.identification import ELEMENTS
from fracid_ros.core.identification import identify
from fracid_ros.core.record import Record
from fracid_ros.core.validation import validate
import numpy as np
from relay_pid.control import TitoRelayPid
from relay_pid.experiment import run_relay_experiment
from relay_pid.presets import get_preset
from relay_pid.presets import make_controller
from relay_pid.presets import static_steps
from scipy.signal import cont2discrete
from trms_sim.plants import make_plant

PAPER_TABLE3 = {'step': (0.76, 0.30), 'mixed sinusoid': (0.12, 1.89)}   # "Error %", y1 and y2
#: Table 3's mixed sinusoids: (amplitude, frequency rad/s) by output, about the operating point.
MIXED = (((0.1, 0.6283), (0.1, 0.3141), (0.1, 0.1256)),
         ((0.8, 0.6283), (0.3, 0.3141), (0.3, 0.06283)))
SETTLED = 60.0          # s: the loops hold the operating point (within 1e-5 rad) from here


def shipped_record():
    preset = get_preset('TRMS')
    start = min(static_steps(preset)) - 3.0
    plant = make_plant('trms', preset['sample_time'])
    rec = run_relay_experiment(plant, make_controller(preset), preset['duration'], preset['t0'])
    arr = rec.as_array()
    return Record.from_dataset_array(arr[:, arr[0] >= start - 1e-9]), preset


def verification_run(preset, profile, duration):
    """The shipped loops without relays; ``profile(t) -> (dr1, dr2)`` from SETTLED on."""
    base = make_controller(preset)
    sp = preset['setpoint']
    op = np.array(sp['after'], dtype=float)
    rest = np.array(sp['before'], dtype=float)
    steps = np.array([sp['step_time'] + d for d in sp['step_delay']])

    def setpoint(t):
        t = np.asarray(t, dtype=float)
        shape = (2,) + (1,) * t.ndim
        r = np.where(t >= steps.reshape(shape), op.reshape(shape), rest.reshape(shape))
        return r + np.where(t >= SETTLED, profile(np.maximum(t - SETTLED, 0.0)), 0.0)

    controller = TitoRelayPid(base.pids, base.relays, setpoint, pairing=preset['pairing'])
    plant = make_plant('trms', preset['sample_time'])
    rec = run_relay_experiment(plant, controller, duration, None)
    arr = rec.as_array()
    keep = arr[0] >= SETTLED - 3.0 - 1e-9
    return arr[:, keep], plant


def steps_profile(t):
    t = np.asarray(t, dtype=float)
    p = np.where(t >= 0.0, -0.05, 0.0) + np.where(t >= 40.0, 0.08, 0.0)
    y = np.where(t >= 15.0, -0.1, 0.0) + np.where(t >= 55.0, 0.15, 0.0)
    return np.array([p, y])


def mixed_profile(scale):
    def profile(t):
        t = np.asarray(t, dtype=float)
        return np.array([scale * sum(a * np.sin(w * t) for a, w in terms) for terms in MIXED])
    return profile


def linearised_matrices(u_op):
    """(A, B, C) of the simulator's ODE linearised at the steady state of ``u_op`` (pitch, yaw out)."""
    plant = make_plant('trms', 0.01)
    x = plant.steady_state(u_op)
    a = plant.jacobian(x, u_op)
    b = np.zeros((6, 2))
    for j in range(2):
        du = np.zeros(2)
        du[j] = 1e-6
        b[:, j] = (plant.derivative(x, u_op + du) - plant.derivative(x, u_op - du)) / 2e-6
    c = np.zeros((2, 6))
    c[0, 0] = c[1, 2] = 1.0
    return a, b, c


def linearisation(u_op):
    """Exact linear model of the simulator at the steady state of ``u_op`` (ZOH, 0.01 s)."""
    a, b, c = linearised_matrices(u_op)
    ad, bd, *_ = cont2discrete((a, b, c, np.zeros((2, 2))), 0.01)
    return ad, bd, c


def linear_errors(lin, arr):
    ad, bd, c = lin
    u = arr[1:3].T - arr[1:3, 0]
    y = arr[3:5].T - arr[3:5, 0]
    z = np.zeros(6)
    yh = np.zeros_like(y)
    for k in range(len(u)):
        yh[k] = c @ z
        z = ad @ z + bd @ u[k]
    e_t = np.mean((y - yh) ** 2, axis=0)
    rel = 100 * np.linalg.norm(y - yh, axis=0) / np.linalg.norm(y, axis=0)
    return e_t.tolist(), rel.tolist()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--json', type=pathlib.Path, default=None)
    args = parser.parse_args()
    record, preset = shipped_record()
    began = time.perf_counter()
    result = identify(record)
    fit_s = time.perf_counter() - began
    models = result.models
    print(f'# identified in {fit_s:.1f} s from {len(record.t)} samples '
          f'({record.t[0]:g} .. {record.t[-1]:g} s, t0 = {record.t0:g} s)')
    print(result.summary())
    runs = {'step': (steps_profile, 130.0),
            'mixed sinusoid': (mixed_profile(1.0), 160.0),
            'mixed sinusoid / 4': (mixed_profile(0.25), 160.0)}
    u_op = record.u[record.t < record.t[0] + 2.5].mean(axis=0)
    lin = linearisation(u_op)
    out = {'date': time.strftime('%Y-%m-%d'), 'machine': f'{platform.node()} {platform.machine()}, '
           f'{__import__("os").cpu_count()} cores', 'fit_seconds': fit_s,
           'models': {g: models[g].to_dict() for g in ELEMENTS},
           'warnings': list(result.warnings), 'runs': {}}
    print(f"\n{'run':<20} {'output':<6} {'e_t model':>10} {'rel % model':>11} "
          f"{'e_t linearised':>15} {'rel % linearised':>16} {'paper Error %':>13}")
    for name, (profile, duration) in runs.items():
        arr, plant = verification_run(preset, profile, duration)
        v = validate(models, arr[0], arr[1:3].T, arr[3:5].T)
        lin_e, lin_rel = linear_errors(lin, arr)
        saturated = [int(n) for n in plant.saturation_counts]
        out['runs'][name] = {'e_t': list(v.e_t), 'relative_percent': list(v.relative_error),
                             'linearised_e_t': lin_e, 'linearised_relative_percent': lin_rel,
                             'samples': int(arr.shape[1]), 'saturated_samples': saturated,
                             'y_range': np.ptp(arr[3:5], axis=1).tolist()}
        for i in range(2):
            paper = PAPER_TABLE3.get(name, (None, None))[i]
            print(f'{name:<20} y{i + 1:<5} {v.e_t[i]:10.3g} {v.relative_error[i]:11.2f} '
                  f'{lin_e[i]:15.3g} {lin_rel[i]:16.2f} {"" if paper is None else paper:>13}')
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + '\n')


if __name__ == '__main__':
    main()
