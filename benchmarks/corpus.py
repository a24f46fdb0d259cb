"""
A validation corpus of closed-loop relay records that no preset was tuned on.

Each record is drawn at random, from one seed, over what a user may bring:

* **plants**: every element one of an integer first-order lag, a single fractional pole
  :math:`K/(T s^\\alpha + 1)`, a double fractional pole :math:`K/(T_2 s^{l_2} + T_1 s^{l_1} + 1)`
  or a lightly damped integer second order :math:`K/(T^2 s^2 + 2\\zeta T s + 1)`
  (:math:`\\zeta` 0.15-0.5), with or without dead times, weakly or strongly coupled
  (:math:`|K_{12} K_{21} / (K_{11} K_{22})|` up to 0.8), time scales from 0.3 s to 60 s;
* **experiment designs**: P, PI or PID loops (relay_pid's own law, detuned from each main
  path's ultimate point), equal or different relay heights, hysteresis, common or staggered
  setpoint steps or none (relays from rest), logging that starts before, at or after the step,
  window lengths that are not powers of two, sample periods of 1/8 to 1/60 of the fastest
  time constant;
* **noise** inside the loops (the controllers see it and the inputs carry it back): none,
  30, 20 or 10 dB, white or coloured (first-order autoregressive), SNR per output over the
  relay window of the noise-free run;
* **stamp jitter**: the controller samples at jittered instants (each up to a fraction of the
  period early or late) and holds u between them; the record carries the actual stamps.

The closed loop is simulated exactly for held inputs from each element's exact step response
(``trms_sim.linear.TransferElement.step_response``) at every lag of the run and
interpolated at jittered instants (exact at the multiples of the period for uniform ones).  A
draw whose loops are unstable, do not settle where the design needs it, or whose relays do not
switch is drawn again; what is
kept is described by its ``spec`` (JSON), from which :func:`build` makes the record again.

    python benchmarks/corpus.py --count 240 --seed 2026 --jobs 2 --json benchmarks/results/corpus.json
    python benchmarks/corpus.py --count 12 --seed 7 --quick       # a fast slice
    python benchmarks/corpus.py --cases benchmarks/results/corpus.json --noise-free --jobs 2 \\
        --json benchmarks/results/corpus_noise_free.json            # an earlier run's noise-free records
    python benchmarks/corpus.py --cases A.json B.json --refused-before-fit --jobs 2   # those that allowed no fit
    python benchmarks/corpus.py --cases A.json --only 2134001 2074000          # some of its rows again
    python benchmarks/corpus.py --cases A.json --snr 20 --jobs 2               # its records at 20 dB
    python benchmarks/corpus.py --summarise A.json B.json          # the summary of stored rows, and by logging

A record that begins at the setpoint step is identified twice: as it is, and with the rest before
it given (``rest_before``, as a user who started logging at the step knows it); its accuracy
counts the second.

``e_f`` (eq. 36) takes w_c = the true element's phase crossover; an element whose phase
never reaches -180 deg (no delay, low order) takes the frequency where its gain has fallen to
a tenth, and no w_c exceeds half the Nyquist frequency (nothing above it is in a record).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

ELEMENTS = ('g11', 'g12', 'g21', 'g22')
FAMILIES = ('fopdt', 'fo1', 'fo2', 'so')
TABLE_DENSITY = 16          # step-response table points per sample period (jittered stamps)


# --------------------------------------------------------------------------------------------
# Drawing a spec

def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _commensurate(order: float) -> float:
    # Orders on a grid of 0.1 keep the elements commensurate: the simulator then finds their
    # principal-sheet poles, and its Talbot inversion stays exact for underdamped ones.
    return round(float(order) * 10.0) / 10.0


def _draw_element(rng, family: str, gain: float, tau: float, delay: float) -> dict:
    """One element as num/den coefficients and orders (trms_sim's TransferElement fields)."""
    if family == 'fopdt':
        den, orders = [tau, 1.0], [1.0, 0.0]
    elif family == 'fo1':
        alpha = _commensurate(rng.uniform(0.5, 1.4))
        den, orders = [tau ** alpha, 1.0], [alpha, 0.0]
    elif family == 'fo2':
        l2 = _commensurate(rng.uniform(1.2, 1.9))
        l1 = _commensurate(rng.uniform(0.4, min(1.0, l2 - 0.3)))
        c1 = float(rng.uniform(0.5, 2.0))
        den, orders = [tau ** l2, c1 * tau ** l1, 1.0], [l2, l1, 0.0]
    elif family == 'so':
        zeta = float(rng.uniform(0.15, 0.5))
        den, orders = [tau * tau, 2.0 * zeta * tau, 1.0], [2.0, 1.0, 0.0]
    else:
        raise ValueError(family)
    return {'family': family, 'num': [gain], 'num_orders': [0.0], 'den': den, 'den_orders': orders,
            'delay': delay}


def draw_spec(seed: int) -> dict:
    """Draw one case from ``seed`` (plant, experiment design, noise, jitter); see the module docstring."""
    rng = np.random.default_rng(seed)
    base = _log_uniform(rng, 0.3, 60.0)
    coupling = 'strong' if rng.random() < 0.3 else 'weak'
    delays_on = rng.random() < 0.8
    elements = {}
    main_gain = [float(rng.choice([-1, 1]) * _log_uniform(rng, 0.3, 20.0)) for _ in range(2)]
    ratio = _log_uniform(rng, 0.3, 0.8) if coupling == 'strong' else _log_uniform(rng, 0.02, 0.3)
    cross = math.sqrt(ratio * abs(main_gain[0] * main_gain[1]))
    spread = _log_uniform(rng, 0.5, 2.0)
    cross_gain = [float(rng.choice([-1, 1]) * cross * spread), float(rng.choice([-1, 1]) * cross / spread)]
    for name in ELEMENTS:
        i, j = int(name[1]) - 1, int(name[2]) - 1
        family = str(rng.choice(FAMILIES, p=(0.25, 0.3, 0.25, 0.2)))
        tau = base * _log_uniform(rng, 0.3, 3.0)
        delay = float(rng.uniform(0.05, 0.8) * tau) if delays_on else 0.0
        gain = main_gain[i] if i == j else cross_gain[i]
        elements[name] = _draw_element(rng, family, gain, tau, delay)
    fastest = min(_time_scale(e) for e in elements.values())
    slowest = max(_time_scale(e) + e['delay'] for e in elements.values())
    # 1/8 to 1/60 of the fastest time scale, but records of about 800 to 5000 samples (a run
    # lasts some 40 slowest time scales)
    sample_time = float(np.clip(fastest / rng.uniform(8.0, 60.0), 40 * slowest / 5000, 40 * slowest / 800))
    controller = str(rng.choice(['P', 'PI', 'PID'], p=(0.3, 0.45, 0.25)))
    equal_relays = bool(rng.random() < 0.3)
    snr = [None, 30.0, 20.0, 10.0][int(rng.choice(4, p=(0.35, 0.25, 0.3, 0.1)))]
    spec = {
        'seed': int(seed),
        'plant': {'elements': elements, 'coupling': coupling, 'delays': bool(delays_on)},
        'sample_time': sample_time,
        'controller': controller,
        'detune': float(rng.uniform(0.15, 0.4)),
        'integral_factor': float(rng.uniform(1.0, 2.5)),
        'relay': {'equal': equal_relays, 'size': [float(rng.uniform(0.04, 0.2)) for _ in range(2)],
                  'hysteresis': bool(rng.random() < 0.3), 'hysteresis_fraction': float(rng.uniform(0.1, 0.4))},
        'steps': str(rng.choice(['common', 'staggered', 'none'], p=(0.4, 0.45, 0.15))),
        'setpoint': [float(rng.choice([-1, 1]) * rng.uniform(0.5, 2.0)) for _ in range(2)],
        'logging': str(rng.choice(['before', 'at', 'after'], p=(0.5, 0.25, 0.25))),
        'window_periods': float(rng.uniform(4.0, 12.0)),
        'noise': {'snr_db': snr, 'colour': float(rng.uniform(0.5, 0.9)) if rng.random() < 0.4 else 0.0,
                  'seed': int(rng.integers(1 << 30))},
        'jitter': float(rng.choice([0.0, 0.0, 0.05, 0.2])),
        'jitter_seed': int(rng.integers(1 << 30)),
    }
    return spec


def _time_scale(element) -> float:
    """A characteristic time of an element (a spec dict or a TransferElement): its top coefficient's root."""
    if isinstance(element, dict):
        return float(element['den'][0] ** (1.0 / element['den_orders'][0]))
    return float(element.den_coefficients[0] ** (1.0 / element.den_orders[0]))


# --------------------------------------------------------------------------------------------
# The true plant and the closed loop

def true_elements(spec: dict) -> dict:
    """The four elements of the spec as trms_sim TransferElement objects."""
    from trms_sim.linear import TransferElement
    return {name: TransferElement(tuple(e['num']), tuple(e['num_orders']), tuple(e['den']),
                                  tuple(e['den_orders']), e['delay'])
            for name, e in spec['plant']['elements'].items()}


def crossover(element, sample_time: float) -> float:
    """The w_c of e_f for this corpus (module docstring)."""
    from fracid_ros.core.metrics import phase_crossover
    nyquist_half = 0.5 * math.pi / sample_time
    try:
        return min(phase_crossover(element, w_max=10 * nyquist_half), nyquist_half)
    except ValueError:
        w = np.logspace(-5, math.log10(nyquist_half), 4000)
        mag = np.abs(element.frequency_response(w))
        below = np.flatnonzero(mag <= 0.1 * abs(element.static_gain()))
        return float(w[below[0]]) if below.size else nyquist_half


def _ultimate(element, sample_time: float) -> tuple[float, float]:
    """Ultimate gain and period of a main element alone, with the hold's half-sample lag."""
    w = np.logspace(-4, math.log10(math.pi / sample_time), 6000) / 1.0
    g = element.frequency_response(w) * np.exp(-0.5j * w * sample_time)
    phase = np.unwrap(np.angle(np.sign(element.static_gain()) * g))
    k = np.flatnonzero(phase <= -math.pi)
    if k.size == 0:
        k = np.array([len(w) - 1])
    wu = float(w[k[0]])
    return float(1.0 / abs(g[k[0]])), 2.0 * math.pi / wu


class _StepTables:
    """
    Step responses of the four elements at every lag the run needs.

    Uniform stamps: exactly at the multiples of the period (the lags of a uniform run).  Jittered
    stamps: tabulated at 1/TABLE_DENSITY of the period and interpolated linearly.
    """

    def __init__(self, elements: dict, sample_time: float, horizon: float, uniform: bool) -> None:
        self.uniform = uniform
        self.ts = sample_time
        self.dt = sample_time if uniform else sample_time / TABLE_DENSITY
        self.grid = np.arange(0.0, horizon + 2 * sample_time, self.dt)
        self.tables = {}
        self.delays = {}
        for name, e in elements.items():
            self.delays[name] = e.delay
            lags = self.grid - e.delay if uniform else self.grid
            self.tables[name] = e.step_response(lags)
            if not np.all(np.isfinite(self.tables[name])):
                raise ArithmeticError(f'{name}: step response not finite')

    def value(self, name: str, lag: np.ndarray) -> np.ndarray:
        if self.uniform:
            return self.tables[name][np.rint(lag / self.ts).astype(int)]
        tau = lag - self.delays[name]
        return np.interp(tau, self.grid, self.tables[name], left=0.0)


def _controller(spec: dict, elements: dict):
    from relay_pid.control import PidController
    from relay_pid.control import PidGains
    from relay_pid.control import Relay
    from relay_pid.control import TitoRelayPid
    ts = spec['sample_time']
    pids, relays, heights = [], [], []
    for i in range(2):
        g = elements[f'g{i + 1}{i + 1}']
        ku, pu = _ultimate(g, ts)
        sign = 1 if g.static_gain() > 0 else -1
        kp = sign * spec['detune'] * ku
        ki = kd = 0.0
        if spec['controller'] in ('PI', 'PID'):
            ki = kp / (spec['integral_factor'] * pu)
        if spec['controller'] == 'PID':
            kd = kp * pu / 16.0
        pids.append(PidController(PidGains(kp=kp, ki=ki, kd=kd, n=10.0), ts))
        size = spec['relay']['size'][0 if spec['relay']['equal'] else i]
        if spec['controller'] == 'P' and spec['steps'] != 'none':
            # A P loop keeps an offset r / (1 + K kp): only a relay above |r| / |K| crosses it.
            size = 1.2 + 15.0 * size
        heights.append(size * max(abs(spec['setpoint'][i]), 0.5) / abs(g.static_gain()))
    if spec['relay']['equal']:
        heights = [heights[0], heights[0]]
    for i in range(2):
        g = elements[f'g{i + 1}{i + 1}']
        sign = 1 if g.static_gain() > 0 else -1
        # hysteresis as a fraction of the output swing the relay causes (about height * |K|)
        eps = (spec['relay']['hysteresis_fraction'] * heights[i] * abs(g.static_gain()) * 0.3
               if spec['relay']['hysteresis'] else 0.0)
        relays.append(Relay(heights[i], hysteresis=eps, sign=sign))
    return pids, relays, TitoRelayPid


def _schedule(spec: dict, elements: dict) -> dict:
    """Times of the steps, t0, the window and the logging span (s)."""
    slow = max(_time_scale(e) + e.delay for e in elements.values())
    settle = 12.0 * slow
    ts = spec['sample_time']
    step = 10.0 * ts + 0.5 * slow
    stagger = settle if spec['steps'] == 'staggered' else 0.0
    t0 = step + stagger + settle if spec['steps'] != 'none' else step
    _, pu1 = _ultimate(elements['g11'], ts)
    _, pu2 = _ultimate(elements['g22'], ts)
    window = spec['window_periods'] * max(pu1, pu2)
    n_window = max(int(round(window / ts)), 200 + spec['seed'] % 97)
    n_window = min(n_window, 6000)
    if n_window & (n_window - 1) == 0:
        n_window += 3                        # never a power of two
    window = n_window * ts
    if spec['steps'] == 'none' or spec['logging'] == 'before':
        log_start = 0.0
    elif spec['logging'] == 'at':
        log_start = step
    else:
        log_start = step + 0.25 * slow * (1.0 + 3.0 * np.random.default_rng(spec['seed'] + 1).random())
    return {'step': step, 'stagger': stagger, 't0': t0, 'window': window, 'log_start': log_start,
            'duration': t0 + window, 'slow': slow}


def _instants(spec: dict, duration: float) -> np.ndarray:
    ts = spec['sample_time']
    n = int(math.floor(duration / ts)) + 1
    t = ts * np.arange(n)
    if spec['jitter'] > 0:
        rng = np.random.default_rng(spec['jitter_seed'])
        t = t + rng.uniform(-spec['jitter'], spec['jitter'], n) * ts
        t[0] = 0.0
    return t


def _noise_sequence(spec: dict, n: int, std: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(spec['noise']['seed'])
    white = rng.standard_normal((n, 2))
    a = spec['noise']['colour']
    if a <= 0:
        return white * std
    coloured = np.empty_like(white)
    coloured[0] = white[0]
    for k in range(1, n):
        coloured[k] = a * coloured[k - 1] + math.sqrt(1 - a * a) * white[k]
    return coloured * std


def simulate(spec: dict, noise_std=None, tables=None) -> dict:
    """
    Run the closed loop of ``spec`` and return every signal (all samples from t = 0).

    The controller updates at each instant t_k on the measured outputs (noise included) and
    its command is held until t_{k+1}; the plant is at rest with zero inputs before t = 0.
    """
    elements = true_elements(spec)
    sched = _schedule(spec, elements)
    t = _instants(spec, sched['duration'])
    n = len(t)
    pids, relays, tito = _controller(spec, elements)
    sp = np.array(spec['setpoint'])
    steps = spec['steps']

    def setpoint(time_):
        if steps == 'none':
            return np.zeros(2)
        r = np.zeros(2)
        r[0] = sp[0] if time_ >= sched['step'] - 1e-9 else 0.0
        r[1] = sp[1] if time_ >= sched['step'] + sched['stagger'] - 1e-9 else 0.0
        return r

    controller = tito(pids, relays, setpoint)
    controller.start_experiment(sched['t0'])
    if tables is None:
        tables = _StepTables(elements, spec['sample_time'], sched['duration'] - t[0] + spec['sample_time'],
                             uniform=spec['jitter'] == 0)
    noise = np.zeros((n, 2)) if noise_std is None else _noise_sequence(spec, n, np.asarray(noise_std))
    u = np.zeros((n, 2))
    y = np.zeros((n, 2))
    du = np.zeros((n, 2))
    relay = np.zeros(n, dtype=bool)
    u_prev = np.zeros(2)
    limit = 1e3 * (np.abs(sp).max() + 1.0)
    for k in range(n):
        if k:
            lags = t[k] - t[:k]
            for i in range(2):
                y[k, i] = sum(float(du[:k, j] @ tables.value(f'g{i + 1}{j + 1}', lags)) for j in range(2))
        if not np.all(np.abs(y[k]) < limit):
            raise ArithmeticError(f'the closed loop diverges (|y| > {limit:g} at t = {t[k]:g} s)')
        ym = y[k] + noise[k]
        uk, active = controller.update(float(t[k]), ym)
        u[k] = uk
        du[k] = uk - u_prev
        u_prev = uk
        relay[k] = active
        y[k] = ym
    return {'t': t, 'u': u, 'y': y, 'relay': relay, 't0': controller.t0, 'schedule': sched,
            'heights': [r.height for r in relays], 'tables': tables}


def _check(spec: dict, run: dict, settling: bool = True) -> None:
    """
    Refuse draws the design cannot use (the loops must settle before t0, relays must switch).

    ``settling`` judges the settling before t0; it is a property of the design, judged on the
    noise-free run only (the noise's own range would exceed 5 % of the swing on every noisy run
    with steps, and leave only the records without steps).
    """
    t, u, y = run['t'], run['u'], run['y']
    sched = run['schedule']
    t0 = run['t0']
    before = (t >= t0 - 0.1 * sched['slow'] * 4) & (t < t0)
    win = t >= t0
    for i in range(2):
        swing = np.ptp(y[win, i])
        if swing <= 0:
            raise ArithmeticError('no relay oscillation')
        if settling and spec['steps'] != 'none' and np.ptp(y[before, i]) > 0.05 * swing:
            raise ArithmeticError('the loops have not settled before t0')
        # the relay keeps switching: the input crosses its median by a quarter of the relay
        # height at least six times (a PI loop can absorb a relay with hysteresis and stop it)
        height = run['heights'][i]
        level = np.median(u[win, i])
        side = np.where(u[win, i] > level + 0.25 * height, 1, np.where(u[win, i] < level - 0.25 * height, -1, 0))
        side = side[side != 0]
        if np.count_nonzero(np.diff(side)) < 6:
            raise ArithmeticError('the relays hardly switch')
        if np.ptp(y[win, i]) > 20 * (abs(spec['setpoint'][i]) + 1):
            raise ArithmeticError('the relay oscillation is too large')


def build(spec: dict):
    """
    The record of ``spec`` from the logging start and the run's facts.

    Returns ``(columns, info)``: ``columns`` the arrays t, u1, u2, y1, y2, relay (:func:`to_record`
    makes a fracid Record of them); ``info`` the true elements, w_c per element, the noise
    standard deviations, the correlation of the inputs over the window and the schedule.
    """
    clean = simulate(spec)
    _check(spec, clean)
    sched = clean['schedule']
    win = (clean['t'] >= clean['t0']) & (clean['t'] < clean['t0'] + sched['window'])
    std = None
    run = clean
    if spec['noise']['snr_db'] is not None:
        dev = clean['y'][win] - clean['y'][win].mean(axis=0)
        std = np.sqrt(np.mean(dev ** 2, axis=0) / 10 ** (spec['noise']['snr_db'] / 10))
        run = simulate(spec, noise_std=std, tables=clean['tables'])
        _check(spec, run, settling=False)
    keep = run['t'] >= sched['log_start'] - 1e-9
    uw = run['u'][win] - run['u'][win].mean(axis=0)
    corr = float(np.corrcoef(uw.T)[0, 1])
    t = run['t'][keep]
    columns = {'t': t, 'u1': run['u'][keep, 0], 'u2': run['u'][keep, 1], 'y1': run['y'][keep, 0],
               'y2': run['y'][keep, 1], 'relay': run['relay'][keep].astype(float)}
    elements = true_elements(spec)
    info = {'truth': elements,
            'w_c': {name: crossover(e, spec['sample_time']) for name, e in elements.items()},
            'noise_std': None if std is None else std.tolist(), 'input_correlation': corr,
            'schedule': sched, 'window': sched['window'], 'samples': int(len(t))}
    return columns, info


def to_record(columns: dict):
    """A fracid Record of the columns of :func:`build` (may raise: that is the product's verdict)."""
    from fracid_ros.core.record import Record
    return Record.from_arrays(columns['t'], columns['u1'], columns['u2'], columns['y1'], columns['y2'],
                              relay=columns['relay'])


def draw_case(seed: int, attempts: int = 40):
    """Draw specs from ``seed`` on until one gives a usable record: ``(spec, columns, info)``."""
    for k in range(attempts):
        spec = draw_spec(seed * 1000 + k)
        try:
            columns, info = build(spec)
        except (ArithmeticError, ValueError, FloatingPointError):
            continue
        spec['draw'] = k
        return spec, columns, info
    raise RuntimeError(f'seed {seed}: no usable draw in {attempts} attempts')


def corpus_specs(count: int, seed: int) -> list:
    """The specs of a corpus of ``count`` records (each drawn from seed + index)."""
    return [draw_case(seed + index)[0] for index in range(count)]


# --------------------------------------------------------------------------------------------
# Scoring

def score(spec: dict, columns: dict, info: dict, **options) -> dict:
    """Identify one record with the core defaults (plus ``options``) and score it against its truth."""
    from fracid_ros.core.errors import IdentificationError
    from fracid_ros.core.errors import InvalidRecordError
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    from fracid_ros.core.metrics import static_gain_error
    began = time.perf_counter()
    out = {'seed': spec['seed'], 'draw': spec.get('draw'), 'noise': spec['noise']['snr_db'],
           'colour': spec['noise']['colour'], 'jitter': spec['jitter'], 'controller': spec['controller'],
           'steps': spec['steps'], 'logging': spec['logging'], 'equal_relays': spec['relay']['equal'],
           'families': [spec['plant']['elements'][g]['family'] for g in ELEMENTS],
           'coupling': spec['plant']['coupling'], 'samples': info['samples'],
           'input_correlation': info['input_correlation']}
    told_too = spec['logging'] == 'at' and spec['steps'] != 'none'

    def told(record):
        # The record begins at the step: a user who knows the rest before it says so.
        try:
            fit = identify(record, window=info['window'], rest_before=(0.0, 0.0, 0.0, 0.0), **options)
        except (InvalidRecordError, IdentificationError) as exc:
            return {'ok': False, 'error': f'{type(exc).__name__}: {exc}'}
        return {'ok': bool(fit.ok), 'worst_e_f': max(frequency_error(fit.models[g], info['truth'][g],
                                                                     info['w_c'][g]) for g in ELEMENTS)}
    try:
        record = to_record(columns)
        result = identify(record, window=info['window'], **options)
    except (InvalidRecordError, IdentificationError) as exc:
        # refused with a reason: what the product must do when the record allows no fit
        out.update(status='refused', ok=False, error=f'{type(exc).__name__}: {exc}')
        if told_too and isinstance(exc, IdentificationError):
            out['told'] = told(record)
        out['elapsed'] = time.perf_counter() - began
        return out
    except Exception as exc:         # noqa: BLE001 - a benchmark records every crash
        out.update(status='crash', error=f'{type(exc).__name__}: {exc}', elapsed=time.perf_counter() - began)
        return out
    out['elapsed'] = time.perf_counter() - began
    out['ok'] = bool(result.ok)
    out['status'] = 'ok' if result.ok else 'refused'
    out['reasons'] = list(getattr(result, 'reasons', []))
    out['warnings'] = list(result.warnings)
    out['e_f'] = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in ELEMENTS}
    out['gain_error'] = {g: static_gain_error(result.models[g], info['truth'][g]) for g in ELEMENTS}
    out['worst_e_f'] = max(out['e_f'].values())
    if told_too:
        out['told'] = told(record)
    bands = getattr(result, 'uncertainty', None)
    if bands:
        out['band'] = {}
        for g in ELEMENTS:
            wc = info['w_c'][g]
            err = abs(result.models[g].frequency_response(np.array([wc]))[0]
                      - info['truth'][g].frequency_response(np.array([wc]))[0])
            radius = float(result.band_radius(g, wc)[0])
            out['band'][g] = {'error': float(err), 'radius': radius}
    return out


def summarise(rows: list) -> dict:
    """The corpus figures of the robust-identification targets."""
    crashed = [r for r in rows if r['status'] == 'crash']
    scored = [r for r in rows if 'e_f' in r]
    ok = [r for r in scored if r['ok']]
    clean = [r for r in scored if r['noise'] is None and abs(r['input_correlation']) <= 0.9]
    # A record that begins at the step counts the fit with the rest given, also where the fit
    # without it was refused before a model.
    told_only = [r for r in rows if 'e_f' not in r and 'worst_e_f' in r.get('told', {})]
    clean = [r for r in scored + told_only if r['noise'] is None and abs(r['input_correlation']) <= 0.9]
    for r in clean:
        if 'worst_e_f' in r.get('told', {}):
            r['accuracy_e_f'] = r['told']['worst_e_f']
    clean_unfitted = [r for r in rows if 'e_f' not in r and r not in told_only and r['noise'] is None
                      and abs(r['input_correlation']) <= 0.9]
    noisy20 = [r for r in scored if r['noise'] == 20.0]
    out = {
        'records': len(rows), 'crashes': len(crashed), 'ok': len(ok),
        'refused_with_model': len(scored) - len(ok), 'refused_without_model': len(rows) - len(scored) - len(crashed),
        'ok_worse_than_10': sum(1 for r in ok if r['worst_e_f'] > 10.0),
        'clean_separable': len(clean) + len(clean_unfitted), 'clean_separable_unfitted': len(clean_unfitted),
        'clean_within_1': sum(1 for r in clean if r.get('accuracy_e_f', r.get('worst_e_f', math.inf)) <= 1.0),
        'clean_within_5': sum(1 for r in clean if r.get('accuracy_e_f', r.get('worst_e_f', math.inf)) <= 5.0),
        'ok_told_worse_than_10': sum(1 for r in rows if r.get('told', {}).get('ok') and r['told']['worst_e_f'] > 10),
        'median_worst_20db': float(np.median([r['worst_e_f'] for r in noisy20])) if noisy20 else None,
        'records_20db': len(noisy20),
    }
    twins = [(r['worst_e_f'], r['twin_worst_e_f']) for r in scored if r.get('twin_worst_e_f') is not None
             and r['jitter'] >= 0.2]
    if twins:
        ratio = np.array([j / max(w, 1e-3) for j, w in twins])
        out['jitter_records'] = len(twins)
        out['jitter_median_ratio'] = float(np.median(ratio))
        out['jitter_within_1_5'] = int(np.sum(ratio <= 1.5))
    banded = [(b['error'], b['radius']) for r in scored if r['noise'] is not None and 'band' in r
              for b in r['band'].values()]
    if banded:
        err, rad = np.array(banded).T
        out['band_coverage'] = float(np.mean(err <= rad))
        out['band_width_ratio'] = float(np.median(rad) / max(np.median(err), 1e-300))
    return out


def by_logging(rows: list) -> dict:
    """Per logging start (before, at, after the step): the median of the worst e_f at 20 dB and the band coverage."""
    out = {}
    for logging in ('before', 'at', 'after'):
        part = [r for r in rows if r['logging'] == logging]
        noisy20 = [r['worst_e_f'] for r in part if r['noise'] == 20.0 and 'e_f' in r]
        banded = [b['error'] <= b['radius'] for r in part if r['noise'] is not None and 'band' in r
                  for b in r['band'].values()]
        out[logging] = {'records': len(part), 'records_20db': len(noisy20),
                        'median_worst_20db': float(np.median(noisy20)) if noisy20 else None,
                        'band_coverage': float(np.mean(banded)) if banded else None}
    return out


def case_row(seed: int, options: dict) -> dict:
    """Draw and score one case (and its exact-stamp twin when its stamps jitter): its row."""
    spec, columns, info = draw_case(seed)
    row = score(spec, columns, info, **options)
    if spec['jitter'] > 0 and 'e_f' in row:
        # the same record with exact stamps (same plant, design and noise), for the jitter target
        twin = dict(spec, jitter=0.0)
        try:
            twin_columns, twin_info = build(twin)
            twin_row = score(twin, twin_columns, twin_info, **options)
            row['twin_worst_e_f'] = twin_row.get('worst_e_f')
        except (ArithmeticError, ValueError):
            row['twin_worst_e_f'] = None
    return row


def _case_row(args):
    return case_row(*args)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--count', type=int, default=240)
    parser.add_argument('--seed', type=int, default=2026)
    parser.add_argument('--jobs', type=int, default=1, help='records identified at once (processes)')
    parser.add_argument('--json', type=Path, help='the rows and the summary, rewritten after every record')
    parser.add_argument('--quick', action='store_true', help='candidates 128 (a fast slice)')
    parser.add_argument('--restarts', type=int, default=0, help='the identification\'s restarts option')
    parser.add_argument('--cases', type=Path, nargs='+',
                        help='corpus JSON files of earlier runs: identify their records again (not --count/--seed)')
    parser.add_argument('--noise-free', action='store_true', help='with --cases: only its noise-free records')
    parser.add_argument('--coloured', action='store_true',
                        help='with --cases: only its records with coloured noise at 20 or 30 dB')
    parser.add_argument('--refused-before-fit', action='store_true',
                        help='with --cases: only its records that allowed no fit (refused before a model)')
    parser.add_argument('--snr', type=float, metavar='DB', help='with --cases: only its records at this SNR')
    parser.add_argument('--only', type=int, nargs='+', metavar='SEED',
                        help='with --cases: only the rows of these seeds (as the rows print them)')
    parser.add_argument('--noise-model', choices=('auto', 'off'), help="the identification's noise_model option")
    parser.add_argument('--fit-seed', type=int, metavar='N',
                        help="the identification's seed option (its Sobol scrambling): how much the results owe to one")
    parser.add_argument('--candidates', type=int, metavar='N',
                        help="the identification's candidates option (Sobol points per path in the screening)")
    parser.add_argument('--summarise', type=Path, nargs='+', metavar='JSON',
                        help='identify nothing: the summary of the rows of these corpus JSON files, and by logging')
    args = parser.parse_args()
    if args.summarise:
        rows = [row for path in args.summarise for row in json.loads(path.read_text())['rows']]
        print(json.dumps({'all': summarise(rows), 'by_logging': by_logging(rows)}, indent=1))
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    rows = []
    began = time.perf_counter()
    options = {'candidates': 128} if args.quick else {}
    if args.restarts:
        options['restarts'] = args.restarts
    if args.noise_model:
        options['noise_model'] = args.noise_model
    if args.fit_seed is not None:
        options['seed'] = args.fit_seed
    if args.candidates is not None:
        options['candidates'] = args.candidates
    if args.cases is not None:
        # A row's seed is its case seed times 1000 plus the draw that gave a usable record.
        earlier = [row for path in args.cases for row in json.loads(path.read_text())['rows']]
        cases = [row['seed'] // 1000 for row in earlier if (not args.noise_free or row['noise'] is None)
                 and (not args.coloured or (row['noise'] in (20.0, 30.0) and row['colour'] > 0))
                 and (not args.refused_before_fit or 'allows no fit' in row.get('error', ''))
                 and (args.snr is None or row['noise'] == args.snr)
                 and (not args.only or row['seed'] in args.only)]
        cases = list(dict.fromkeys(cases))          # a record in several files once
        args.seed, args.count = (cases[0] if cases else args.seed), len(cases)
    else:
        cases = [args.seed + index for index in range(args.count)]
    work = [(case, options) for case in cases]
    if args.jobs > 1:
        import multiprocessing
        pool = multiprocessing.get_context('spawn').Pool(args.jobs)
        results = pool.imap(_case_row, work)
    else:
        pool = None
        results = map(_case_row, work)
    for index, row in enumerate(results):
        rows.append(row)
        worst = row.get('worst_e_f', float('nan'))
        print(f'{index:4d} seed {row["seed"]:>8d} {row["status"]:8s} worst e_f {worst:8.2f} %  '
              f'noise {str(row["noise"]):5s} jitter {row["jitter"]:.2f} {row["controller"]:3s} '
              f'{row["steps"]:9s} {row["logging"]:6s} {",".join(row["families"])} '
              f'{row.get("elapsed", 0):.1f} s {row.get("error", "")}', file=sys.stderr, flush=True)
        if args.json:
            summary = summarise(rows)
            summary['elapsed_s'] = time.perf_counter() - began
            args.json.write_text(json.dumps({'date': time.strftime('%Y-%m-%d'), 'seed': args.seed,
                                             'count': args.count, 'done': len(rows), 'options': options,
                                             'summary': summary, 'rows': rows}, indent=1, default=float) + '\n')
    if pool is not None:
        pool.close()
    summary = summarise(rows)
    summary['elapsed_s'] = time.perf_counter() - began
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
