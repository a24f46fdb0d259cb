"""TrmsPlant: rest and steady states, couplings, saturation, energy, errors, RK4 convergence."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.optimize import fsolve
from trms_sim.linear import PlantDivergedError
from trms_sim.linear import PlantInputError
from trms_sim.plants import make_plant
from trms_sim.trms import auto_substeps
from trms_sim.trms import fastest_rate
from trms_sim.trms import MAX_SUBSTEP
from trms_sim.trms import RK4_STEP_BOUND
from trms_sim.trms import trms_derivative
from trms_sim.trms import TrmsParameters
from trms_sim.trms import TrmsPlant

#: Values quoted by shared/reference/trms-model.md for Model A at um = 0.5 V and 1.0 V.
REFERENCE_STEADY = {0.5: (-0.43, 103.0), 1.0: (-0.26, 162.0)}
#: Tolerance against those two-to-three-digit figures: pitch [rad], main rotor speed [rad/s].
REFERENCE_PITCH_TOL = 0.01
REFERENCE_SPEED_TOL = 1.0


def run(plant: TrmsPlant, inputs) -> np.ndarray:
    """States after each step (rows), from a reset."""
    plant.reset()
    states = []
    for u in inputs:
        plant.step(u)
        states.append(plant.state)
    return np.array(states)


def mechanical_energy(p: TrmsParameters, x, phi0: float = 0.0) -> float:
    """Kinetic energy of beam and rotors plus gravity and cable potential (own formula)."""
    psi, dpsi, phi, dphi, wm, wt = x
    s, c = math.sin(psi), math.cos(psi)
    h = p.hz * c + p.hy * s
    m11 = p.ipsi - p.it1
    m22 = p.iphi + (p.ic - p.im1) * c * c
    kinetic = (0.5 * m11 * dpsi ** 2 - h * dpsi * dphi + 0.5 * m22 * dphi ** 2
               + 0.5 * p.it1 * (wt + dpsi) ** 2 + 0.5 * p.im1 * (wm + dphi * c) ** 2)
    # -dV/dpsi = Gz sin(psi) - Gy cos(psi), the gravity torque of the model.
    potential = p.gz * c + p.gy * s + 0.5 * p.cc * (phi - phi0) ** 2
    return kinetic + potential


def solve_equilibrium(plant: TrmsPlant, u, guess) -> np.ndarray:
    """Independent equilibrium: fsolve on the full right-hand side with zero angular rates."""
    def residual(z):
        x = (z[0], 0.0, z[1], 0.0, z[2], z[3])
        return plant.derivative(x, u)[[1, 3, 4, 5]]

    z = fsolve(residual, guess, xtol=1e-13)
    return np.array([z[0], 0.0, z[1], 0.0, z[2], z[3]])


# -- rest and steady states ------------------------------------------------------------------

def test_rest_pitch_is_atan_gy_over_gz_and_stays_there():
    p = TrmsParameters()
    expected = math.atan(p.gy / p.gz)
    assert expected == pytest.approx(-0.537, abs=5e-4)
    plant = TrmsPlant()
    assert p.rest_pitch == pytest.approx(expected, abs=1e-15)
    np.testing.assert_allclose(plant.state, [expected, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(plant.output(), [expected, 0.0], atol=1e-15)
    np.testing.assert_allclose(plant.steady_state((0.0, 0.0)), plant.state, atol=1e-15)
    for _ in range(2000):  # 20 s
        plant.step((0.0, 0.0))
    assert plant.time == pytest.approx(20.0)
    np.testing.assert_allclose(plant.state, [expected, 0, 0, 0, 0, 0], atol=1e-12)


def test_rest_pitch_is_the_stable_branch():
    plant = TrmsPlant()
    eigenvalues = np.linalg.eigvals(plant.jacobian(plant.state, (0.0, 0.0)))
    assert np.all(eigenvalues.real < 0.0)
    # The other root of tan(psi) = Gy/Gz (pi away) is the inverted, unstable pendulum.
    inverted = plant.state + np.array([math.pi, 0, 0, 0, 0, 0])
    assert np.max(np.linalg.eigvals(plant.jacobian(inverted, (0.0, 0.0))).real) > 1.0


@pytest.mark.parametrize('voltage', sorted(REFERENCE_STEADY))
def test_steady_main_voltage_gives_the_reference_pitch_and_rotor_speed(voltage):
    plant = TrmsPlant()
    u = (voltage, 0.0)
    equilibrium = plant.steady_state(u)
    # Own closed form against an independent fsolve of the full right-hand side.
    solved = solve_equilibrium(plant, u, [-0.5, 0.0, 100.0, 0.0])
    np.testing.assert_allclose(equilibrium, solved, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(plant.derivative(equilibrium, u))) < 1e-12
    # Against the reference's figures (which used H, not H^2: equilibria do not depend on it).
    pitch, speed = REFERENCE_STEADY[voltage]
    assert equilibrium[0] == pytest.approx(pitch, abs=REFERENCE_PITCH_TOL)
    assert equilibrium[4] == pytest.approx(speed, abs=REFERENCE_SPEED_TOL)
    assert equilibrium[5] == 0.0
    # The simulation from rest approaches it (the yaw is a lightly damped 0.33 rad/s mode and
    # still swings after a minute, so pitch and speed are checked to its coupling level).
    for _ in range(6000):  # 60 s
        plant.step(u)
    assert plant.state[0] == pytest.approx(equilibrium[0], abs=5e-3)
    assert plant.state[4] == pytest.approx(equilibrium[4], abs=0.2)
    # Started on the equilibrium the integrator stays there.
    held = TrmsPlant(initial_state=equilibrium)
    for _ in range(3000):
        held.step(u)
    np.testing.assert_allclose(held.state, equilibrium, rtol=1e-10, atol=1e-10)


def test_steady_state_matches_fsolve_across_the_input_box():
    plant = TrmsPlant()
    for u in [(2.5, 0.0), (-1.5, 0.7), (0.3, -2.0), (2.5, 2.5), (-2.5, -2.5)]:
        equilibrium = plant.steady_state(u)
        guess = [equilibrium[0] + 0.05, equilibrium[2] + 0.1,
                 1.02 * equilibrium[4], 1.02 * equilibrium[5]]
        np.testing.assert_allclose(equilibrium, solve_equilibrium(plant, u, guess),
                                   rtol=1e-8, atol=1e-9)
        assert np.max(np.abs(plant.derivative(equilibrium, u))) < 1e-11


def test_steady_state_saturates_the_input_and_honours_phi0():
    plant = TrmsPlant(phi0=0.4)
    np.testing.assert_array_equal(plant.steady_state((7.0, -3.0)), plant.steady_state((2.5, -2.5)))
    assert plant.steady_state((0.0, 0.0))[2] == pytest.approx(0.4)
    assert plant.output()[1] == pytest.approx(0.4)
    with pytest.raises(PlantInputError, match='nan'):
        plant.steady_state((float('nan'), 0.0))


def test_steady_state_refuses_when_no_equilibrium_exists():
    weak = dataclasses.replace(TrmsParameters(), gz=-0.01, gy=0.005)
    with pytest.raises(ValueError, match='no pitch equilibrium'):
        TrmsPlant(parameters=weak).steady_state((2.5, 0.0))
    loose = dataclasses.replace(TrmsParameters(), cc=0.0)
    with pytest.raises(ValueError, match='no yaw equilibrium'):
        TrmsPlant(parameters=loose).steady_state((1.0, 0.0))
    assert TrmsPlant(parameters=loose).steady_state((0.0, 0.0))[2] == 0.0


# -- couplings -------------------------------------------------------------------------------

def test_main_rotor_lifts_pitch_and_turns_yaw_by_reaction():
    plant = TrmsPlant()
    rest = plant.output()
    for _ in range(500):  # 5 s of 1 V on the main motor
        plant.step((1.0, 0.0))
    pitch, yaw = plant.output()
    assert pitch > rest[0] + 0.1
    assert yaw < -0.1  # reaction torque against the cable spring
    # The undriven tail rotor only turns relative to the pitching beam (its inertia lags).
    assert abs(plant.state[5]) < 1.0 < plant.state[4]
    assert plant.steady_state((1.0, 0.0))[2] < -1.0


def test_tail_rotor_drives_yaw_and_couples_into_pitch():
    plant = TrmsPlant()
    rest = plant.output()
    pitch_seen = []
    for _ in range(500):  # 5 s of 1 V on the tail motor
        plant.step((0.0, 1.0))
        pitch_seen.append(plant.output()[0])
    pitch, yaw = plant.output()
    assert yaw > 0.1
    assert abs(plant.state[4]) < 1.0 < plant.state[5]  # main rotor: relative motion only
    # Tail motor reaction on the pitch: a visible deviation, downwards at first and in the end.
    assert min(pitch_seen) < rest[0] - 1e-3
    assert plant.steady_state((0.0, 1.0))[0] < rest[0]


def test_velocity_is_the_derivative_of_the_output():
    plant = TrmsPlant()
    outputs = [plant.output()]
    velocities = [plant.velocity()]
    for _ in range(300):
        plant.step((1.2, 0.8))
        outputs.append(plant.output())
        velocities.append(plant.velocity())
    outputs = np.array(outputs)
    velocities = np.array(velocities)
    central = (outputs[2:] - outputs[:-2]) / (2 * plant.sample_time)
    np.testing.assert_allclose(central, velocities[1:-1], atol=2e-3)
    assert np.max(np.abs(velocities)) > 0.1  # the check is not vacuous
    np.testing.assert_array_equal(plant.velocity(), plant.state[[1, 3]])


# -- saturation ------------------------------------------------------------------------------

def test_saturation_clips_and_counts():
    plant = TrmsPlant()
    assert plant.input_limits == ((-2.5, 2.5), (-2.5, 2.5))
    assert plant.saturation_count == 0
    plant.step((3.0, -4.0))
    np.testing.assert_array_equal(plant.last_input, [2.5, -2.5])
    assert plant.saturation_count == 1 and plant.saturation_counts == (1, 1)
    plant.step((1.0, 2.5))  # on the limit is not clipped
    assert plant.saturation_count == 1
    plant.step((2.6, 0.0))
    assert plant.saturation_count == 2 and plant.saturation_counts == (2, 1)
    plant.reset()
    assert plant.saturation_count == 0 and plant.saturation_counts == (0, 0)
    # Clipped input gives exactly the trajectory of the limit, however far beyond it.
    over = run(TrmsPlant(), [(9.0, -9.0)] * 100 + [(1e308, -1e308)] * 100)
    limit = run(TrmsPlant(), [(2.5, -2.5)] * 200)
    np.testing.assert_array_equal(over, limit)


# -- energy ----------------------------------------------------------------------------------

def test_frictionless_model_conserves_energy():
    # Without friction, drag, thrust and back-EMF and with zero input the Euler-Lagrange model
    # is conservative: a check of the reconstructed equations, the H^2 elimination included.
    p = dataclasses.replace(TrmsParameters(), fvpsi=0.0, fcpsi=0.0, fvphi=0.0, fcphi=0.0,
                            fvm=0.0, fvt=0.0, ctm=0.0, ctt=0.0, crm=0.0, crt=0.0,
                            kvm=0.0, kvt=0.0)
    plant = TrmsPlant(parameters=p, initial_state=(0.2, 0.5, 0.3, -0.4, 150.0, -80.0))
    start = mechanical_energy(p, plant.state)
    drift = 0.0
    for _ in range(3000):
        plant.step((0.0, 0.0))
        drift = max(drift, abs(mechanical_energy(p, plant.state) - start))
    assert drift / abs(start) < 1e-9


def test_displaced_pitch_decays_back_to_rest_with_falling_energy():
    p = TrmsParameters()
    rest = p.rest_pitch
    plant = TrmsPlant(initial_state=(rest + 0.2, 0.0, 0.0, 0.0, 0.0, 0.0))
    energy = [mechanical_energy(p, plant.state)]
    pitch = []
    for _ in range(15000):  # 150 s
        pitch.append(plant.step((0.0, 0.0))[0])
        energy.append(mechanical_energy(p, plant.state))
    energy = np.array(energy)
    assert np.max(np.diff(energy)) <= 1e-12  # dissipation only
    assert energy[-1] - mechanical_energy(p, plant.steady_state((0, 0))) < 1e-3 * (
        energy[0] - mechanical_energy(p, plant.steady_state((0, 0))))
    assert np.max(np.abs(np.array(pitch[-500:]) - rest)) < 1e-3
    assert np.max(np.abs(np.array(pitch[:500]) - rest)) > 0.19


# -- errors ----------------------------------------------------------------------------------

@pytest.mark.parametrize('u, match', [
    ((1.0,), r'shape \(2,\)'),
    ((1.0, 2.0, 3.0), r'shape \(2,\)'),
    (np.array([[1.0, 2.0]]), r'shape \(2,\)'),
    ('ab', 'must be 2 numbers'),
    (None, r'shape \(2,\)'),
    ((float('nan'), 0.0), r'finite, got \[nan, 0.0\]'),
    ((0.0, float('inf')), r'finite, got \[0.0, inf\]'),
    (np.array([1.0, -np.inf]), r'finite, got \[1.0, -inf\]'),
    (('x', 1.0), 'must be 2 numbers'),
    ([object(), 1.0], 'must be 2 numbers'),
])
def test_bad_input_raises_and_names_it(u, match):
    plant = TrmsPlant()
    with pytest.raises(PlantInputError, match=match):
        plant.step(u)
    assert plant.step_count == 0 and plant.saturation_count == 0


def test_non_finite_state_raises_diverged_and_keeps_the_state():
    plant = TrmsPlant(initial_state=(0.0, 1e160, 0.0, 1e160, 0.0, 0.0))
    before = plant.state
    with pytest.raises(PlantDivergedError, match='non-finite at t=0.01 s'):
        plant.step((0.0, 0.0))
    np.testing.assert_array_equal(plant.state, before)
    assert plant.time == 0.0
    plant.set_state((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    plant.step((0.0, 0.0))
    assert np.all(np.isfinite(plant.state))


@pytest.mark.parametrize('kwargs, error, match', [
    ({'sample_time': 0.0}, ValueError, 'sample_time'),
    ({'sample_time': float('nan')}, ValueError, 'sample_time'),
    ({'sample_time': 'fast'}, ValueError, 'sample_time'),
    ({'substeps': 0}, ValueError, 'substeps'),
    ({'substeps': 2.0}, ValueError, 'substeps'),
    ({'substeps': True}, ValueError, 'substeps'),
    ({'phi0': float('inf')}, ValueError, 'phi0'),
    ({'parameters': {'lm': 0.3}}, ValueError, 'TrmsParameters'),
    ({'initial_state': (0.0,) * 5}, PlantInputError, r'initial_state must have shape \(6,\)'),
    ({'initial_state': (0.0,) * 5 + (float('nan'),)}, PlantInputError,
     'initial_state must be finite'),
])
def test_bad_construction_raises(kwargs, error, match):
    with pytest.raises(error, match=match):
        TrmsPlant(**kwargs)


@pytest.mark.parametrize('changes, match', [
    ({'lm': 0.0}, r'lm must be > 0'),
    ({'im1': -1e-4}, r'im1 must be > 0'),
    ({'cc': -1.0}, r'cc must be >= 0'),
    ({'gz': float('nan')}, r'gz must be finite'),
    ({'ctm': 'big'}, r'ctm must be a number'),
    ({'ipsi': 1e-5}, 'positive definite'),
    ({'direction_dependent': 1}, 'must be a bool'),
])
def test_bad_parameters_raise(changes, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(TrmsParameters(), **changes)


def test_parameters_are_frozen_and_average_the_paper_pairs():
    p = TrmsParameters()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.lm = 1.0  # type: ignore[misc]
    assert p.ctm == pytest.approx((1.4971e-5 + 8.9974e-6) / 2, rel=1e-15)
    assert p.ctt == pytest.approx((3.7755e-6 + 2.3046e-6) / 2, rel=1e-15)
    assert p.crm == pytest.approx((5.0582e-7 + 4.5047e-7) / 2, rel=1e-15)
    assert p.crt == pytest.approx((9.7031e-8 + 9.9176e-8) / 2, rel=1e-15)
    assert p.coefficients() == (p.ctm, p.ctm, p.ctt, p.ctt, p.crm, p.crm, p.crt, p.crt)


def test_direction_dependent_mode_uses_the_pairs():
    p = dataclasses.replace(TrmsParameters(), direction_dependent=True)
    assert p.coefficients() == (1.4971e-5, 8.9974e-6, 3.7755e-6, 2.3046e-6,
                                5.0582e-7, 4.5047e-7, 9.7031e-8, 9.9176e-8)
    averaged = TrmsPlant()
    directed = TrmsPlant(parameters=p)
    # More thrust forwards, less backwards than the average.
    assert directed.steady_state((1.0, 0.0))[0] > averaged.steady_state((1.0, 0.0))[0]
    assert directed.steady_state((-1.0, 0.0))[0] > averaged.steady_state((-1.0, 0.0))[0]
    for u in [(1.0, 0.5), (-1.0, -0.5)]:
        equilibrium = directed.steady_state(u)
        guess = equilibrium[[0, 2, 4, 5]] * np.array([1.05, 1.05, 1.02, 1.02])
        np.testing.assert_allclose(equilibrium, solve_equilibrium(directed, u, guess),
                                   rtol=1e-8, atol=1e-9)


# -- determinism, protocol, integration accuracy ---------------------------------------------

def test_two_runs_are_bit_identical_and_reset_restarts():
    rng = np.random.default_rng(7)
    inputs = rng.uniform(-3.0, 3.0, size=(1500, 2))
    first = run(TrmsPlant(), inputs)
    plant = TrmsPlant()
    second = run(plant, inputs)
    np.testing.assert_array_equal(first, second)
    assert plant.step_count == 1500 and plant.time == pytest.approx(15.0)
    np.testing.assert_array_equal(run(plant, inputs), first)


def test_protocol_and_make_plant():
    plant = make_plant('TRMS')
    assert isinstance(plant, TrmsPlant)
    assert plant.sample_time == 0.01 and plant.output_names == ('pitch', 'yaw')
    assert make_plant('trms', 0.02).sample_time == 0.02
    assert make_plant('trms', 0.02, phi0=0.1).phi0 == 0.1
    y = plant.step(np.array([1.0, 1.0]))
    assert isinstance(y, np.ndarray) and y.shape == (2,)
    np.testing.assert_array_equal(y, plant.output())
    assert plant.output() is not plant.output()  # copies


def test_automatic_substeps_follow_the_fastest_eigenvalue():
    rate = fastest_rate()
    assert 3.0 < rate < 6.0  # tail rotor at full speed, time constant about 0.23 s
    for h in (0.001, 0.0025, 0.01, 0.02, 0.05, 0.1):
        n = auto_substeps(h)
        assert h / n <= MAX_SUBSTEP * (1 + 1e-12) and h / n * rate <= RK4_STEP_BOUND
        assert n == 1 or h / (n - 1) > min(MAX_SUBSTEP, RK4_STEP_BOUND / rate)
    assert TrmsPlant().substeps == 2
    assert TrmsPlant(sample_time=0.001).substeps == 1
    assert TrmsPlant(sample_time=0.05).substeps == 10
    assert TrmsPlant(substeps=7).substeps == 7


def _piecewise_run(sample_time: float, substeps: int | None, horizon: float = 10.0):
    """Final state under inputs that change every 0.2 s (rotors kept turning forwards)."""
    levels = np.random.default_rng(3).uniform(0.3, 2.0, size=(int(horizon / 0.2) + 1, 2))
    plant = TrmsPlant(sample_time=sample_time, substeps=substeps)
    for k in range(int(round(horizon / sample_time))):
        plant.step(levels[int(k * sample_time / 0.2 + 1e-9)])
    return plant.state


@pytest.fixture(scope='module')
def reference_state():
    """The piecewise run with 0.5 ms RK4 steps (error ~1e-13, far below what is compared)."""
    return _piecewise_run(0.002, 4)


def test_rk4_converges_with_fourth_order(reference_state):
    reference = reference_state
    errors = [np.max(np.abs(_piecewise_run(h, 1) - reference)) for h in (0.02, 0.01, 0.005)]
    assert errors[0] < 1e-5 and errors[2] < 1e-8
    for coarse, fine in zip(errors, errors[1:]):
        assert 10.0 < coarse / fine < 25.0  # 2^4 = 16


def test_sample_time_does_not_change_the_trajectory(reference_state):
    reference = reference_state
    for h in (0.001, 0.0025, 0.005, 0.01, 0.02, 0.05):
        state = _piecewise_run(h, None)  # automatic substeps
        np.testing.assert_allclose(state, reference, rtol=0, atol=1e-7)


def test_jacobian_and_derivative_helpers():
    plant = TrmsPlant()
    x = plant.steady_state((1.0, 0.5))
    np.testing.assert_allclose(trms_derivative(x, (1.0, 0.5)), plant.derivative(x, (1.0, 0.5)))
    jac = plant.jacobian(x, (1.0, 0.5))
    assert jac.shape == (6, 6)
    np.testing.assert_array_equal(jac[0], [0, 1, 0, 0, 0, 0])
    with pytest.raises(PlantInputError, match='state'):
        plant.derivative((0.0, 0.0), (0.0, 0.0))


# -- cost and purity -------------------------------------------------------------------------

def test_one_step_is_well_under_300_microseconds():
    plant = TrmsPlant()
    u = np.array([1.0, 0.5])
    for _ in range(200):
        plant.step(u)
    best = math.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(1000):
            plant.step(u)
        best = min(best, (time.perf_counter() - start) / 1000)
    assert best < 300e-6, f'one step took {best * 1e6:.1f} us'


def test_module_does_not_import_rclpy():
    import trms_sim
    package_root = os.path.dirname(os.path.dirname(os.path.abspath(trms_sim.__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [package_root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    code = 'import sys, trms_sim.trms; assert "rclpy" not in sys.modules, "rclpy imported"'
    subprocess.run([sys.executable, '-c', code], check=True, env=env)
