"""LinearTitoPlant and simulate_zoh: exactness at the samples, superposition, errors."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from trms_sim.linear import BUILTIN_PLANTS
from trms_sim.linear import BUILTIN_SAMPLE_TIMES
from trms_sim.linear import InverseLaplaceError
from trms_sim.linear import LinearTitoPlant
from trms_sim.linear import PlantDivergedError
from trms_sim.linear import PlantInputError
from trms_sim.linear import TransferElement
from trms_sim.linear import make_plant
from trms_sim.linear import simulate_zoh
from trms_sim_reference import mittag_leffler_steps

ZERO = TransferElement.constant(0.0)


def diagonal(element: TransferElement):
    return ((element, ZERO), (ZERO, ZERO))


def random_inputs(count: int, seed: int, width: int = 2) -> np.ndarray:
    """Piecewise-constant random levels for ``width`` inputs: many increments, some repeated samples."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(-1.0, 1.0, size=(count, width))
    hold = rng.random(count) < 0.5
    for k in np.flatnonzero(hold[1:]) + 1:
        levels[k] = levels[k - 1]
    return levels


def run(plant: LinearTitoPlant, u: np.ndarray) -> np.ndarray:
    """y[k] = y(t_k) by stepping: output() at k = 0, then step(u[k-1])."""
    plant.reset()
    return np.array([plant.output()] + [plant.step(row) for row in u[:-1]])


# -- exactness at the sample instants --------------------------------------------------------

def test_fractional_delay_reproduces_the_shifted_analytic_step():
    # L = 0.37 s at h = 0.1 s: 3.7 samples, the response starts between samples.
    element = TransferElement.first_order(2.0, 1.5, delay=0.37)
    plant = LinearTitoPlant(diagonal(element), 0.1)
    u = np.zeros((3000, 2))  # > one 1024-sample table chunk
    u[5:, 0] = 1.0  # step at t_5 = 0.5 s
    y = run(plant, u)[:, 0]
    t = np.arange(3000) * 0.1
    shifted = t - 0.5 - 0.37
    expected = np.where(shifted > 0.0, 2.0 * (1.0 - np.exp(-np.maximum(shifted, 0.0) / 1.5)), 0)
    assert np.max(np.abs(y - expected)) <= 1e-12
    assert y[8] == 0.0 and y[9] > 0.0  # t_8 = 0.8 < 0.87 < t_9 = 0.9


def test_fractional_element_with_fractional_delay_matches_mittag_leffler():
    element = TransferElement.first_order(1.0, 2.0, delay=0.45, order=0.8)
    h = 0.2
    plant = LinearTitoPlant(diagonal(element), h)
    u = np.zeros((120, 2))
    u[3:, 0] = 1.0
    y = run(plant, u)[:, 0]
    tau = np.arange(120) * h - 3 * h - 0.45
    expected = np.zeros(120)
    expected[tau > 0] = mittag_leffler_steps(0.8, 2.0, tau[tau > 0])
    assert np.max(np.abs(y - expected)) <= 5e-13


def test_whole_sample_delay_starts_exactly_at_its_sample():
    # 0.3 / 0.1 is 2.9999999999999996 in floating point; it must count as 3 samples, or the
    # fractional element would answer the residue tau ~ 5e-17 with tau^0.7 ~ 1e-12.
    element = TransferElement.first_order(1.0, 1.5, delay=0.3, order=0.7)
    plant = LinearTitoPlant(diagonal(element), 0.1)
    ys = [plant.step([1.0, 0.0])[0] for _ in range(5)]
    assert ys[:3] == [0.0, 0.0, 0.0] and ys[3] > 0.0


def test_ramp_input_is_exact_for_zoh():
    # Staircase input u[n] = n h on 1/(s+1): y(t_k) = sum_n h S(t_k - t_n), S = 1 - e^-t.
    element = TransferElement.first_order(1.0, 1.0)
    h = 0.05
    n = 400
    u = np.column_stack([np.arange(n) * h, np.zeros(n)])
    y = simulate_zoh(diagonal(element), u, h)[:, 0]
    # Increments h from n = 1 on: y(t_k) = sum_{m=1}^{k-1} h (1 - e^{-m h}), closed form.
    m = np.maximum(np.arange(n) - 1, 0)
    q = math.exp(-h)
    expected = h * (m - q * (1 - q ** m) / (1 - q))
    assert np.max(np.abs(y - expected)) <= 1e-12


# -- stepping == batch, superposition, steady states ----------------------------------------

@pytest.mark.parametrize('name', sorted(BUILTIN_PLANTS))
def test_stepping_equals_batch(name):
    plant = make_plant(name)
    n = len(plant.output_names)
    u = random_inputs(2500, seed=1, width=n)
    stepped = run(plant, u)
    batch = simulate_zoh(plant.elements, u, plant.sample_time)
    assert stepped.shape == batch.shape == (2500, n)
    # Same terms, different summation order: round-off scales with the output (G1 reaches
    # |y| ~ 4.5 here and differs by 7e-13; G2, F1 by ~4e-14).
    scale = max(1.0, np.abs(batch).max())
    assert np.max(np.abs(stepped - batch)) <= 1e-12 * scale
    assert np.max(np.abs(plant.simulate(u) - batch)) <= 1e-12 * scale
    fft = simulate_zoh(plant.elements, u, plant.sample_time, method='fft')
    assert np.max(np.abs(fft - batch)) <= 1e-9 * max(1.0, np.abs(batch).max())


def test_superposition():
    elements = BUILTIN_PLANTS['F1']
    h = BUILTIN_SAMPLE_TIMES['F1']
    a, b = random_inputs(600, 2), random_inputs(600, 3)
    ya = simulate_zoh(elements, a, h)
    yb = simulate_zoh(elements, b, h)
    assert np.max(np.abs(simulate_zoh(elements, 2.0 * a - 0.5 * b, h) - (2.0 * ya - 0.5 * yb))) \
        <= 1e-12
    # Each input acts through its own column: u2 alone gives g12 u2 and g22 u2.
    only_u2 = np.column_stack([np.zeros(600), b[:, 1]])
    y = simulate_zoh(elements, only_u2, h)
    g12 = simulate_zoh(((elements[0][1], ZERO), (ZERO, ZERO)), b[:, ::-1] * [1, 0], h)[:, 0]
    assert np.max(np.abs(y[:, 0] - g12)) <= 1e-12


def test_initial_steady_state_and_static_gain():
    plant = make_plant('g1', initial_input=(0.5, -0.2))
    gain = plant.static_gain()
    assert np.allclose(gain, [[12.8, -18.9], [6.6, -19.4]], rtol=0, atol=0)
    rest = gain @ np.array([0.5, -0.2])
    assert np.array_equal(plant.output(), rest)
    for _ in range(50):  # holding the initial input keeps the steady state
        assert np.max(np.abs(plant.step([0.5, -0.2]) - rest)) <= 1e-12
    # A long step to a new level settles at G(0) u: after 800 s the slowest lag (21 s,
    # 3 s dead time) has e^{-797/21} ~ 3e-17 left.
    plant.reset()
    assert plant.time == 0.0 and np.array_equal(plant.output(), rest)
    target = np.array([1.0, 0.3])
    for _ in range(int(800.0 / plant.sample_time)):
        y = plant.step(target)
    assert plant.time == pytest.approx(800.0)
    assert np.max(np.abs(y - gain @ target)) <= 1e-12


def test_fractional_plant_approaches_static_gain_slowly():
    # Fractional lags settle algebraically (1 - S ~ t^-alpha / ...), still towards G(0).
    plant = make_plant('F1')
    y = plant.simulate(np.ones((20000, 2)))[-1]
    assert np.allclose(plant.static_gain(), [[1.0, 0.4], [0.3, 1.0]])
    assert np.all(np.abs(y - plant.static_gain().sum(axis=1)) < 2e-3)


def test_biproper_output_is_the_left_limit():
    # G = (s + 2)/(s + 1) = 1 + 1/(s+1): S(tau) = 2 - e^-tau, jump 1 at tau = 0+.
    element = TransferElement((1.0, 2.0), (1.0, 0.0), (1.0, 1.0), (1.0, 0.0))
    plant = LinearTitoPlant(diagonal(element), 0.5)
    assert plant.output()[0] == 0.0
    y1 = plant.step([1.0, 0.0])[0]
    assert y1 == pytest.approx(2.0 - math.exp(-0.5), abs=1e-14)


def test_input_limits_saturate():
    plant = make_plant('g2', input_limits=((-1.0, 1.0), (0.0, 0.5)))
    assert plant.input_limits == ((-1.0, 1.0), (0.0, 0.5))
    free = make_plant('g2')
    for _ in range(100):
        assert np.array_equal(plant.step([5.0, -3.0]), free.step([1.0, 0.0]))
    assert np.array_equal(plant.last_input, [1.0, 0.0])
    with pytest.raises(ValueError, match='lo <= hi'):
        make_plant('g2', input_limits=((1.0, -1.0), (0.0, 0.5)))


def test_protocol_properties():
    plant = make_plant('G2', output_names=('pitch', 'yaw'))
    assert plant.sample_time == 1.0 / 32.0
    assert plant.output_names == ('pitch', 'yaw')
    assert plant.input_limits is None
    y = plant.step([1.0, 0.0])
    assert isinstance(y, np.ndarray) and y.shape == (2,)
    assert plant.time == pytest.approx(1.0 / 32.0) and plant.step_count == 1
    y[0] = 99.0  # the returned array is a copy
    assert plant.output()[0] != 99.0


# -- errors ----------------------------------------------------------------------------------

@pytest.mark.parametrize('u, message', [
    ([1.0], r'shape \(2,\)'),
    ([1.0, 2.0, 3.0], r'shape \(2,\)'),
    ([math.nan, 0.0], 'must be finite, got \\[nan, 0.0\\]'),
    ([0.0, math.inf], 'must be finite, got \\[0.0, inf\\]'),
    (['a', 0.0], 'must be 2 numbers'),
])
def test_bad_inputs_are_refused(u, message):
    plant = make_plant('g1')
    with pytest.raises(PlantInputError, match=message):
        plant.step(u)
    assert plant.step_count == 0
    assert issubclass(PlantInputError, ValueError)


@pytest.mark.parametrize('u', [[1e308, 0.0], [0.0, -1e308], [1e6 * (1 + 1e-12), 0.0]])
def test_an_input_beyond_max_abs_input_is_refused_and_changes_nothing(u):
    # Accepted, an input of 1e308 stayed in G2's outputs as about 1e305 after it had gone.
    plant, twin = make_plant('g2'), make_plant('g2')
    levels = random_inputs(20, seed=3)
    for row in levels:
        plant.step(row)
        twin.step(row)
    before = (plant.step_count, plant.output().tolist(), plant.last_input.tolist())
    with pytest.raises(PlantInputError, match=r'lies beyond max_abs_input 1000000.0; the plant '
                                              'stays at step 20'):
        plant.step(u)
    assert (plant.step_count, plant.output().tolist(), plant.last_input.tolist()) == before
    for row in random_inputs(20, seed=4):
        assert plant.step(row).tolist() == twin.step(row).tolist()


def test_max_abs_input_is_configurable_and_applies_after_the_input_limits():
    assert make_plant('g1').max_abs_input == 1e6
    assert make_plant('g1', max_abs_input=10.0).step([-10.0, 10.0]).tolist() == [0.0, 0.0]
    with pytest.raises(PlantInputError, match=r'u = \[10.5, 0.0\] lies beyond max_abs_input'):
        make_plant('g1', max_abs_input=10.0).step([10.5, 0.0])
    limited = make_plant('g1', input_limits=((-1.0, 1.0), (-1.0, 1.0)), max_abs_input=2.0)
    limited.step([1e308, -1e308])                 # an actuator saturates first
    assert limited.last_input.tolist() == [1.0, -1.0]
    with pytest.raises(ValueError, match=r'max_abs_input must be > 0 \(inf: no bound\), got 0'):
        make_plant('g1', max_abs_input=0.0)
    with pytest.raises(ValueError, match=r'initial_input \[20.0, 0.0\] lies beyond max_abs_input'):
        make_plant('g1', initial_input=(20.0, 0.0), max_abs_input=10.0)


def test_batch_bad_inputs():
    elements = BUILTIN_PLANTS['G1']
    with pytest.raises(PlantInputError, match=r'shape \(N, 2\), got shape \(5,\)'):
        simulate_zoh(elements, np.zeros(5), 0.25)
    u = np.zeros((5, 2))
    u[3, 1] = math.nan
    with pytest.raises(PlantInputError, match=r'u\[3\]'):
        simulate_zoh(elements, u, 0.25)
    with pytest.raises(ValueError, match='sample_time must be finite and > 0'):
        simulate_zoh(elements, np.zeros((5, 2)), 0.0)
    with pytest.raises(ValueError, match='2x2'):
        LinearTitoPlant([[ZERO, ZERO]], 0.1)


def test_unstable_plant_raises_instead_of_returning_nan():
    unstable = TransferElement((1.0,), (0.0,), (1.0, -50.0), (1.0, 0.0))  # 1/(s - 50)
    plant = LinearTitoPlant(diagonal(unstable), 1.0)
    with pytest.raises(PlantDivergedError, match='non-finite'):
        for _ in range(100):
            plant.step([1.0, 0.0])
    k = plant.step_count
    assert np.all(np.isfinite(plant.output())) and k < 100
    with pytest.raises(PlantDivergedError):
        simulate_zoh(diagonal(unstable), np.ones((100, 2)), 1.0)


def test_integrator_with_nonzero_initial_input_has_no_steady_state():
    integrator = TransferElement((1.0,), (0.0,), (1.0, 0.0), (1.0, 0.0))
    with pytest.raises(ValueError, match='no steady state'):
        LinearTitoPlant(diagonal(integrator), 0.1, initial_input=(1.0, 0.0))
    plant = LinearTitoPlant(diagonal(integrator), 0.1, initial_input=(0.0, 3.0))
    assert np.array_equal(plant.output(), [0.0, 0.0])


# -- cost ------------------------------------------------------------------------------------

def test_step_cost_stays_small_for_long_runs():
    # O(log^2 k) amortised per step (online convolution); ~35 us at k = 20000 on the
    # development machine (2 cores).  The bound is loose so that a loaded CI machine does not
    # fail: it catches a regression to a growing cost.
    plant = make_plant('f1')
    plant.simulate(np.zeros((12000, 2)))  # tables ready, as in a long run
    u = random_inputs(12000, seed=4)
    for row in u[:10000]:
        plant.step(row)
    durations = []
    for row in u[10000:]:
        start = time.perf_counter()
        plant.step(row)
        durations.append(time.perf_counter() - start)
    assert np.median(durations) < 1e-3


def test_unreliable_fractional_element_is_refused_at_construction():
    # Underdamped, non-commensurate order: no deflation, and the Talbot self-check fails
    # where the poles cross the contour (t ~ 5..20 s).  The plant must say so when built,
    # not when a run reaches that time.
    element = TransferElement.first_order(1.0, 1.0, order=math.pi / 1.75)
    with pytest.raises(InverseLaplaceError, match='principal sheet'):
        LinearTitoPlant(diagonal(element), 0.5)


def _random_rational(rng):
    """A random proper rational element: order 0-3, a dead time of any fraction of a sample."""
    kind = rng.integers(0, 5)
    delay = float(rng.choice([0.0, rng.uniform(0, 3.0), round(rng.uniform(0, 3.0), 1)]))
    gain = float(rng.uniform(-5, 5))
    if kind == 0:
        return TransferElement.constant(gain, delay)
    if kind == 1:
        return TransferElement.first_order(gain, float(rng.uniform(0.05, 20)), delay)
    if kind == 2:
        return TransferElement.second_order(gain, float(rng.uniform(0.01, 30)), float(rng.uniform(0.0, 10)), delay)
    if kind == 3:      # biproper: a zero, feedthrough D != 0
        return TransferElement((float(rng.uniform(-3, 3)), gain), (1.0, 0.0),
                               (float(rng.uniform(0.1, 5)), 1.0), (1.0, 0.0), delay)
    # third order with a zero (lead-lag times a lightly damped pair)
    return TransferElement((float(rng.uniform(0.1, 2)), gain), (1.0, 0.0),
                           (float(rng.uniform(0.5, 3)), float(rng.uniform(0.5, 3)),
                            float(rng.uniform(0.1, 3)), 1.0), (3.0, 2.0, 1.0, 0.0), delay)


@pytest.mark.parametrize('seed', range(12))
def test_rational_elements_step_by_their_recursion_exactly_as_the_table_sum(seed):
    # Random rational plants (some with a fractional element too, which keeps the table path),
    # random sample times, initial inputs and held inputs with steps and ramps: stepping (the
    # O(1) recursion for rational elements) equals the batch's exact table sum.
    rng = np.random.default_rng(seed)
    h = float(rng.choice([0.01, 0.05, 0.25, 1.0]))
    elements = [[_random_rational(rng) for _ in range(2)] for _ in range(2)]
    if seed % 3 == 0:
        elements[1][0] = TransferElement.first_order(0.7, 3.0, 0.35, order=0.6)
    u0 = rng.uniform(-1, 1, 2)
    plant = LinearTitoPlant(elements, h, initial_input=u0)
    n = int(rng.integers(200, 1500))
    u = np.cumsum(rng.normal(0, 0.3, (n, 2)) * (rng.random((n, 2)) < 0.1), axis=0) + u0
    batch = plant.simulate(u)
    stepped = np.array([plant.output()] + [plant.step(row) for row in u[:-1]])
    scale = max(1.0, float(np.abs(batch).max()))
    np.testing.assert_allclose(stepped, batch, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize('seed', range(8))
def test_fractional_elements_step_by_their_online_convolution_exactly_as_the_table_sum(seed):
    # Random fractional elements (single and double poles, orders 0.3-1.9 in tenths, so that
    # the plant can find the poles of the underdamped ones; fractional dead times), sample
    # times, initial inputs and run lengths across many FFT block sizes: stepping (the last 64
    # lags directly, older ones by blocks) equals the batch's exact sum.
    rng = np.random.default_rng(100 + seed)
    h = float(rng.choice([0.01, 0.1, 0.25, 1.0]))

    def order(lo, hi):
        return round(float(rng.uniform(lo, hi)), 1)

    def element():
        delay = float(rng.choice([0.0, rng.uniform(0, 5 * h)]))
        gain = float(rng.uniform(-3, 3))
        if rng.random() < 0.5:
            return TransferElement.first_order(gain, float(rng.uniform(0.5, 50) * h), delay, order=order(0.3, 1.9))
        l1 = order(0.3, 1.0)
        return TransferElement((gain,), (0.0,), (float(rng.uniform(1, 40) * h), float(rng.uniform(0.5, 20) * h), 1.0),
                               (l1 + order(0.2, 0.9), l1, 0.0), delay)
    elements = [[element() for _ in range(2)] for _ in range(2)]
    u0 = rng.uniform(-1, 1, 2)
    plant = LinearTitoPlant(elements, h, initial_input=u0)
    n = int(rng.integers(64, 9000))
    u = np.cumsum(rng.normal(0, 0.3, (n, 2)) * (rng.random((n, 2)) < 0.05), axis=0) + u0
    batch = plant.simulate(u)
    stepped = np.array([plant.output()] + [plant.step(row) for row in u[:-1]])
    scale = max(1.0, float(np.abs(batch).max()))
    np.testing.assert_allclose(stepped, batch, rtol=0, atol=1e-11 * scale)


def test_a_rational_plant_steps_in_constant_time_and_memory():
    # G1 (Wood-Berry, rational with dead times): the 20 000th steps cost what the first do, and
    # nothing grows with the run (the table sum took twice as long at 20k-40k as at 0-20k).
    plant = make_plant('g1')
    u = np.array([0.1, -0.05])
    for _ in range(200):
        plant.step(u)
    began = time.process_time()
    for _ in range(2000):
        plant.step(u)
    early = time.process_time() - began
    for _ in range(20000):
        plant.step(u)
    began = time.process_time()
    for _ in range(2000):
        plant.step(u)
    late = time.process_time() - began
    assert late < 3.0 * early + 0.05, (early, late)
    assert plant._increments.size <= 2
    assert np.allclose(plant.output(), plant.static_gain() @ u, rtol=1e-9)


def test_the_rational_state_space_is_scipys_controller_canonical_form_to_the_bit():
    # The simulator builds it in numpy (scipy.signal is slow to import): the same steps as
    # scipy.signal.tf2ss, so the plants' outputs are unchanged to the bit.
    import warnings

    import scipy.signal
    from trms_sim.linear import _controller_canonical
    rng = np.random.default_rng(20261224)
    cases = [([1.0], [11.0, 1.0]), ([0.87 * 11.61, 0.87], [3.89 * 18.8, 3.89 + 18.8, 1.0]),
             ([2.0, 3.0], [4.0, 1.0]), ([1e-17, 1.0, 2.0], [3.0, 1.0, 5.0])]
    for _ in range(200):
        degree = int(rng.integers(1, 5))
        cases.append((rng.normal(size=int(rng.integers(1, degree + 2))) * 10.0 ** rng.uniform(-3, 3),
                      rng.normal(size=degree + 1) * 10.0 ** rng.uniform(-3, 3, size=degree + 1)))
    for num, den in cases:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')             # scipy's BadCoefficients on 1e-17
            expected = scipy.signal.tf2ss(num, den)
        got = _controller_canonical(np.asarray(num), np.asarray(den))
        for mine, theirs in zip(got[:3], expected[:3]):
            assert mine.shape == theirs.shape and np.array_equal(mine, theirs), (num, den)
        assert got[3] == float(np.asarray(expected[3]).ravel()[0])
    with pytest.raises(ValueError, match='Improper'):
        _controller_canonical(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0]))
