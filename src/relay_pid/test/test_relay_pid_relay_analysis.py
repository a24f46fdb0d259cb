"""Tests of relay_pid.relay_analysis: describing function, ultimate point, oscillation metrics."""

import doctest
import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from relay_pid.control import PidController, PidGains, Relay, TitoRelayPid
import relay_pid.relay_analysis as relay_analysis
from relay_pid.relay_analysis import (describing_function, oscillation_metrics, relay_point,
                                           ultimate_from_relay)
from relay_pid.experiment import run_relay_experiment
from relay_pid_fake_plant import FopdtTitoPlant

H = 0.005
# loop 1: FOPDT 1 e^{-0.5 s} / (s + 1); loop 2: integrator plus delay 0.5 e^{-0.4 s} / s
K1, TAU1, THETA1 = 1.0, 1.0, 0.5
K2, THETA2 = 0.5, 0.4


def test_doctests():
    result = doctest.testmod(relay_analysis)
    assert result.attempted >= 3 and result.failed == 0


@functools.lru_cache(maxsize=None)
def relay_record(d=1.0, eps=0.0, duration=40.0):
    """Pure relay feedback (PID gains 0) on two decoupled reference plants (cached, read-only)."""
    plant = FopdtTitoPlant([[K1, 0.0], [0.0, K2]], [[TAU1, 1.0], [1.0, math.inf]],
                           [[THETA1, 0.0], [0.0, THETA2]], H)
    pids = [PidController(PidGains(0.0), H) for _ in range(2)]
    c = TitoRelayPid(pids, [Relay(d, eps), Relay(d, eps)], (0.0, 0.0))
    rec = run_relay_experiment(plant, c, duration, 0.0)
    keep = rec.t > 10.0
    return rec.t[keep], (rec.r1 - rec.y1)[keep], (rec.r2 - rec.y2)[keep]


def fopdt_ultimate(k, tau, theta):
    wu = brentq(lambda w: math.atan(w * tau) + w * theta - math.pi, 1e-9, math.pi / theta)
    return math.sqrt(1.0 + (wu * tau) ** 2) / k, wu


def test_relay_oscillation_matches_exact_solution():
    """The simulated oscillation equals the closed-form relay limit cycle (sampling aside)."""
    t, e1, e2 = relay_record(d=1.0)
    m1 = oscillation_metrics(t, e1, cycles=8)
    m2 = oscillation_metrics(t, e2, cycles=8)
    # FOPDT: a = K d (1 - e^{-theta/tau}), half period theta + tau ln(2 - e^{-theta/tau})
    a1 = K1 * (1.0 - math.exp(-THETA1 / TAU1))
    T1 = 2.0 * (THETA1 + TAU1 * math.log(2.0 - math.exp(-THETA1 / TAU1)))
    assert m1.amplitude == pytest.approx(a1, rel=0.01)
    assert m1.period == pytest.approx(T1, rel=0.01)
    # integrator plus delay: triangle, a = K d theta, period 4 theta
    assert m2.amplitude == pytest.approx(K2 * THETA2, rel=0.01)
    assert m2.period == pytest.approx(4.0 * THETA2, rel=0.01)
    assert m1.period_spread < 1e-6 and m2.period_spread < 1e-6


def test_ultimate_gain_within_describing_function_accuracy():
    t, e1, e2 = relay_record(d=1.0)
    # FOPDT, theta/tau = 0.5: DF under-estimates ku by 15 % and over-estimates wu by 2.8 %
    m1 = oscillation_metrics(t, e1, cycles=8)
    ku, wu = ultimate_from_relay(1.0, m1.amplitude, m1.period)
    ku_true, wu_true = fopdt_ultimate(K1, TAU1, THETA1)
    assert ku_true == pytest.approx(3.81, abs=0.01) and wu_true == pytest.approx(3.67, abs=0.01)
    assert 0.80 < ku / ku_true < 1.30 and abs(wu / wu_true - 1.0) < 0.05   # stated accuracy
    assert ku / ku_true == pytest.approx(0.85, abs=0.02)
    assert wu / wu_true == pytest.approx(1.028, abs=0.01)
    # integrator plus delay: wu exact, ku_DF / ku = 8 / pi^2
    m2 = oscillation_metrics(t, e2, cycles=8)
    ku, wu = ultimate_from_relay(1.0, m2.amplitude, m2.period)
    assert wu == pytest.approx(math.pi / (2.0 * THETA2), rel=0.01)
    assert ku / (math.pi / (2.0 * K2 * THETA2)) == pytest.approx(8.0 / math.pi ** 2, rel=0.02)


def test_hysteresis_relay_point_on_integrator_plus_delay():
    eps = 0.05
    t, _, e2 = relay_record(d=1.0, eps=eps)
    m = oscillation_metrics(t, e2, cycles=8)
    # exact triangle: switching at +-eps, a = K d theta + eps, T = 4 theta + 4 eps / (K d)
    assert m.amplitude == pytest.approx(K2 * THETA2 + eps, rel=0.01)
    assert m.period == pytest.approx(4.0 * THETA2 + 4.0 * eps / K2, rel=0.01)
    w, g_df = relay_point(1.0, m.amplitude, m.period, eps)
    g_true = K2 * np.exp(-1j * w * THETA2) / (1j * w)
    assert g_df.imag == pytest.approx(-math.pi * eps / 4.0)
    # triangle wave: the first harmonic is 8/pi^2 of the peak, so |G_DF| / |G| = pi^2 / 8
    assert abs(g_df) / abs(g_true) == pytest.approx(math.pi ** 2 / 8.0, rel=0.03)
    assert np.angle(g_df) == pytest.approx(np.angle(g_true), abs=math.radians(10.0))


def test_ultimate_from_relay_formulas_and_errors():
    ku, wu = ultimate_from_relay(0.5, 0.2, 4.0)
    assert ku == pytest.approx(4 * 0.5 / (math.pi * 0.2)) and wu == pytest.approx(math.pi / 2)
    ku_h, _ = ultimate_from_relay(0.5, 0.2, 4.0, hysteresis=0.1)
    assert ku_h == pytest.approx(4 * 0.5 / (math.pi * math.sqrt(0.2 ** 2 - 0.1 ** 2)))
    n = describing_function(0.5, 0.2, 0.1)
    assert -1.0 / n.real == pytest.approx(-1.0 / ku_h * (1 + (0.1 ** 2) / (0.2 ** 2 - 0.1 ** 2)))
    assert abs(n) == pytest.approx(4 * 0.5 / (math.pi * 0.2))
    with pytest.raises(ValueError, match='relay_height must be finite and > 0, got 0.0'):
        ultimate_from_relay(0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match='oscillation_amplitude must be finite and > 0'):
        ultimate_from_relay(1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match='period must be finite and > 0, got nan'):
        ultimate_from_relay(1.0, 1.0, math.nan)
    with pytest.raises(ValueError, match='hysteresis=0.3 must be smaller than the oscillation'):
        ultimate_from_relay(1.0, 0.2, 1.0, hysteresis=0.3)


# --------------------------------------------------------------------------- #
# oscillation_metrics
# --------------------------------------------------------------------------- #
def test_oscillation_metrics_sine_with_offset():
    t = np.arange(0.0, 30.0, 0.01)
    m = oscillation_metrics(t, 0.3 * np.sin(2 * np.pi * t / 2.5 + 0.4) - 0.7)
    assert m.period == pytest.approx(2.5, rel=1e-4)
    assert m.amplitude == pytest.approx(0.3, rel=1e-3)
    assert m.frequency == pytest.approx(2 * np.pi / 2.5, rel=1e-4)
    assert m.offset == pytest.approx(-0.7, abs=0.01)
    assert m.n_cycles == 11 and m.period_spread < 1e-4
    assert oscillation_metrics(t, 0.3 * np.sin(2 * np.pi * t / 2.5), cycles=3).n_cycles == 3


def test_oscillation_metrics_noise_needs_deadband():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 40.0, 0.01)
    e = np.sin(2 * np.pi * t / 4.0) + 0.05 * rng.standard_normal(t.size)
    noisy = oscillation_metrics(t, e)
    assert noisy.n_cycles > 15                 # chatter at each crossing
    m = oscillation_metrics(t, e, deadband=0.2)
    # crossings at 4, 8, ..., 36 s; the one at t = 0 is not armed (never below -deadband)
    assert m.n_cycles == 8
    assert m.crossings == pytest.approx(np.arange(4.0, 37.0, 4.0), abs=0.05)
    assert m.period == pytest.approx(4.0, rel=0.02)
    assert m.amplitude == pytest.approx(1.0, rel=0.15)


def test_oscillation_metrics_errors():
    t = np.linspace(0, 1, 100)
    with pytest.raises(ValueError, match='need at least one full cycle'):
        oscillation_metrics(t, t)
    with pytest.raises(ValueError, match='same length'):
        oscillation_metrics(t, t[:-1])
    with pytest.raises(ValueError, match='strictly increasing'):
        oscillation_metrics(t[::-1], t)
    with pytest.raises(ValueError, match="center must be 'mean', 'median' or a number"):
        oscillation_metrics(t, np.sin(20 * t), center='zero')
