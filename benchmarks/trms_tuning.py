"""
TRMS retuning: what decentralised PIDs can reach at each Ms limit, and what the identified model gets.

For each limit on the maximum sensitivity (each loop with the other closed) the joint PID design of
``fracid_ros.core.tuning.design`` runs twice on the same step sequence (0.05 rad pitch, then 0.1
rad yaw, 37 s apart):

* on the simulator's exact linearisation at the operating point (the sampled pulse responses
  :math:`C A_d^{m-1} B_d` and :math:`C (zI - A_d)^{-1} B_d` of its ZOH discretisation): the best
  a decentralised PID can do on this plant at that limit;
* on the identified fractional model (a model JSON, default the demo's sample bag).

Every design is then measured on the nonlinear TRMS under relay_pid's own PidController: the
shipped loops hold the operating point until 60 s, the new gains go in there (bumplessly), the
steps follow one segment later. Ms "on the plant" is on the exact linearisation.

    python benchmarks/trms_tuning.py [--model MODEL.json] [--ms 1.6,2,2.5,3] [--json OUT]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
import math
from pathlib import Path
import platform
import sys
import time

import numpy as np
from scipy.signal import cont2discrete

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fracid_ros.core import tuning  # noqa: E402
from fracid_ros.core.models import FractionalModel  # noqa: E402
from relay_pid.control import PidGains  # noqa: E402
from relay_pid.control import TitoRelayPid  # noqa: E402
from relay_pid.experiment import run_relay_experiment  # noqa: E402
from relay_pid.presets import get_preset  # noqa: E402
from relay_pid.presets import make_controller  # noqa: E402
from trms_sim.plants import make_plant  # noqa: E402
from trms_verification import linearised_matrices  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = ROOT / 'bags' / 'sample_trms_20261213_103216.model.json'
SETTLED = 60.0           # s: the shipped loops hold the operating point from here
STEPS = tuning.StepSequence((0.05, 0.1), 37.0)


class LinearElement:
    """One element of :math:`C (sI - A)^{-1} B` with the interface the tuning core reads."""

    delay = 0.0

    def __init__(self, a, b, c, output: int, input_: int) -> None:
        self.a, self.b, self.c = a, b, c
        self.output, self.input = output, input_

    def frequency_response(self, w):
        w = np.asarray(w, dtype=float)
        flat = w.reshape(-1)
        eye = np.eye(self.a.shape[0])
        out = np.array([self.c[self.output] @ np.linalg.solve(1j * wk * eye - self.a, self.b[:, self.input])
                        for wk in flat])
        return out.reshape(w.shape)

    def static_gain(self) -> float:
        return float(self.c[self.output] @ np.linalg.solve(-self.a, self.b[:, self.input]))


def operating_inputs(preset) -> np.ndarray:
    """The inputs that hold the operating point: the shipped loops' mean over the second before SETTLED."""
    plant = make_plant('trms', preset['sample_time'])
    rec = run_relay_experiment(plant, make_controller(preset), SETTLED, None)
    last = rec.t >= SETTLED - 1.0
    return np.array([rec.u1[last].mean(), rec.u2[last].mean()])


def exact_linear_plant(u_op, h: float, samples: int, w):
    """(elements, SampledPlant, FrequencyData in loop order) of the exact linearisation at ``u_op``."""
    a, b, c = linearised_matrices(u_op)
    ad, bd, *_ = cont2discrete((a, b, c, np.zeros((2, 2))), h)
    pulses = np.zeros((2, 2, samples))
    x = bd.copy()
    for m in range(1, samples):
        pulses[:, :, m] = c @ x
        x = ad @ x
    eye = np.eye(ad.shape[0])
    g = np.array([c @ np.linalg.solve(np.exp(1j * wk * h) * eye - ad, bd) for wk in w])
    elements = {f'g{o + 1}{i + 1}': LinearElement(a, b, c, o, i) for o in range(2) for i in range(2)}
    return elements, tuning.SampledPlant(pulses, h), tuning.FrequencyData(np.asarray(w), np.moveaxis(g, 0, -1), h)


def measure(preset, pids, loops: tuning.LoopSettings) -> tuning.Performance:
    """The step sequence on the nonlinear TRMS, the new PIDs in from SETTLED, the steps a segment later."""
    h = preset['sample_time']
    base = make_controller(preset)
    k1, _, n = STEPS.indices(h)
    t_first = SETTLED + STEPS.segment + k1 * h
    op = np.array(preset['setpoint']['after'], dtype=float)
    rest = np.array(preset['setpoint']['before'], dtype=float)
    sp = preset['setpoint']
    moves = np.array([sp['step_time'] + d for d in sp['step_delay']])

    def setpoint(t):
        t = np.asarray(t, dtype=float)
        shape = (2,) + (1,) * t.ndim
        r = np.where(t >= moves.reshape(shape), op.reshape(shape), rest.reshape(shape))
        r = r + np.where(t >= t_first - 0.5 * h, np.array([STEPS.amplitudes[0], 0.0]).reshape(shape), 0.0)
        return r + np.where(t >= t_first + STEPS.segment - 0.5 * h,
                            np.array([0.0, STEPS.amplitudes[1]]).reshape(shape), 0.0)

    controller = TitoRelayPid(base.pids, base.relays, setpoint, pairing=preset['pairing'])
    plant = make_plant('trms', h)
    first = run_relay_experiment(plant, controller, SETTLED, None)
    for pid, new in zip(controller.pids, pids):
        pid.set_gains(PidGains(**new.as_dict()))
    second = run_relay_experiment(plant, controller, STEPS.segment + n * h + 1.0, None, reset_plant=False)
    t = np.concatenate([first.t, second.t])
    y = np.array([np.concatenate([first.y1, second.y1]), np.concatenate([first.y2, second.y2])])
    u = np.array([np.concatenate([first.u1, second.u1]), np.concatenate([first.u2, second.u2])])
    before = (t >= t_first - 1.0) & (t < t_first - 0.5 * h)
    measured_loops = replace(loops, u_operating=tuple(u[:, before].mean(axis=1)))
    return tuning.performance_from_record(t, y, u, measured_loops, STEPS, t_first, y_operating=tuple(op))


def normalised(iae) -> float:
    return float(sum(v / abs(a) for v, a in zip(iae, STEPS.amplitudes)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--model', type=Path, default=DEFAULT_MODEL, help='model JSON of a TRMS identification')
    parser.add_argument('--ms', default='1.6,2.0,2.5,3.0', help='Ms limits to design for (the same on both loops)')
    parser.add_argument('--maxiter', type=int, default=60)
    parser.add_argument('--setpoint-weights', action='store_true', help='design b and c too (DesignOptions)')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args(argv)
    preset = get_preset('TRMS')
    h = preset['sample_time']
    u_op = operating_inputs(preset)
    loops = tuning.LoopSettings.from_preset(preset, tuple(u_op))
    n = STEPS.indices(h)[2]
    w = np.logspace(-3, math.log10(math.pi / h), 3000)
    exact, exact_plant, exact_data = exact_linear_plant(u_op, h, n, w)
    doc = json.loads(args.model.read_text())
    identified = {k: FractionalModel.from_dict(doc[k]) for k in tuning.ELEMENTS}
    exact_ref = tuning.blt(exact, loops, data=exact_data)
    shipped = tuning.evaluate(exact, loops, None, tuning.DesignOptions(steps=STEPS), exact_plant, exact_data)
    shipped_measured = measure(preset, loops.pids, loops)
    shipped_model = tuning.evaluate(identified, loops, None, tuning.DesignOptions(steps=STEPS))
    base = normalised(shipped_measured.iae)
    rows = [{'design on': '-', 'ms_max': None, 'gains': 'shipped', 'pids': [p.as_dict() for p in loops.pids],
             'ms_plant': list(shipped.robustness.ms), 'ms_model': list(shipped_model.robustness.ms),
             'iae_predicted': normalised(shipped_model.performance.iae),
             'iae_measured': list(shipped_measured.iae), 'iae_total': base, 'ratio': 1.0,
             'overshoot': list(shipped_measured.overshoot), 'saturation_run': list(shipped_measured.saturation_run)}]
    print(f'operating inputs {u_op.round(4).tolist()} V; steps {STEPS}; normalised IAE = sum IAE_i / |step_i|')
    print(f"{'design on':<11} {'Ms max':>6} {'Ms plant':>12} {'Ms model':>12} {'IAE pred':>9} {'IAE meas':>9} "
          f"{'ratio':>6} {'overshoot %':>13} {'design s':>8}")

    def show(r):
        ms_max = '-' if r['ms_max'] is None else f"{r['ms_max']:.2f}"
        print(f"{r['design on']:<11} {ms_max:>6} {r['ms_plant'][0]:6.2f}{r['ms_plant'][1]:6.2f} "
              f"{r['ms_model'][0]:6.2f}{r['ms_model'][1]:6.2f} {r['iae_predicted']:9.3f} {r['iae_total']:9.3f} "
              f"{r['ratio']:6.3f} {r['overshoot'][0]:6.1f}{r['overshoot'][1]:7.1f} {r.get('seconds', 0.0):8.1f}")
    show(rows[0])
    for ms_max in (float(v) for v in args.ms.split(',')):
        options = tuning.DesignOptions(ms_max=ms_max, steps=STEPS, maxiter=args.maxiter,
                                       setpoint_weights=args.setpoint_weights)
        for label, models, kwargs in (('linearised', exact, {'reference': exact_ref, 'plant': exact_plant,
                                                             'data': exact_data}),
                                      ('identified', identified, {})):
            began = time.perf_counter()
            result = tuning.design(models, loops, options, **kwargs)
            seconds = time.perf_counter() - began
            pids = result.new.pids
            on_plant = tuning.evaluate(exact, loops, pids, options, exact_plant, exact_data)
            on_model = tuning.evaluate(identified, loops, pids, options)
            measured = measure(preset, pids, loops)
            total = normalised(measured.iae)
            r = {'design on': label, 'ms_max': ms_max, 'pids': [p.as_dict() for p in pids],
                 'ok_on_design_plant': result.ok, 'reasons': list(result.reasons),
                 'ms_plant': list(on_plant.robustness.ms), 'ms_model': list(on_model.robustness.ms),
                 'iae_predicted': normalised(result.new.performance.iae),
                 'iae_measured': list(measured.iae), 'iae_total': total, 'ratio': total / base,
                 'overshoot': list(measured.overshoot), 'saturation_run': list(measured.saturation_run),
                 'seconds': seconds}
            rows.append(r)
            show(r)
    if args.json:
        args.json.write_text(json.dumps({
            'date': time.strftime('%Y-%m-%d'), 'machine': f'{platform.machine()}, {platform.python_version()}',
            'command': 'python benchmarks/trms_tuning.py ' + ' '.join(argv if argv is not None else sys.argv[1:]),
            'steps': STEPS.to_dict(), 'u_operating': u_op.tolist(), 'model': str(args.model.relative_to(ROOT))
            if args.model.is_relative_to(ROOT) else str(args.model), 'rows': rows}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
