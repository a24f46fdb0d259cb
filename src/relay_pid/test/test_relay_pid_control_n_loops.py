"""Tests of relay_pid.control with n loops (DecentralisedRelayPid, n = 1, 3, 4), and of the helpers
that lay the settings out for n loops (step_setpoint, presets)."""


import numpy as np
import pytest

from relay_pid.control import DecentralisedRelayPid
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import relay_pid_controller
from relay_pid.control import TitoRelayPid
from relay_pid.experiment import run_relay_experiment
from relay_pid.experiment import step_setpoint
from relay_pid.presets import get_preset
from relay_pid.presets import make_controller
from relay_pid.presets import make_setpoint
from relay_pid_fake_plant import FopdtPlant


def _loops(kp, ki=None, heights=None, signs=None, h=0.1, **kwargs):
    n = len(kp)
    ki = ki or [0.0] * n
    heights = heights or [0.1] * n
    signs = signs or [1] * n
    pids = [PidController(PidGains(kp[i], ki[i]), h) for i in range(n)]
    relays = [Relay(heights[i], sign=signs[i]) for i in range(n)]
    return DecentralisedRelayPid(pids, relays, **kwargs)


# --------------------------------------------------------------------------- hand-computed values
def test_one_loop_pi_plus_relay_against_hand_computed_values():
    c = _loops([2.0], [1.0], [0.25], h=0.5, setpoints=(1.0,))
    assert c.loops == 1 and c.pairing == ((0, 0),) and c.relay_delays == (0.0,)
    u0, active0 = c.update(0.0, [0.0])
    assert c.start_experiment(0.5) == 0.5
    u1, active1 = c.update(0.5, [0.5])
    u2, active2 = c.update(1.0, [1.5])
    # e = 1, 0.5, -0.5; I = 0.5, 0.75, 0.5 (ki h e added each sample); v = kp e + I;
    # the relay (in from t = 0.5) adds +0.25 for e >= 0, then -0.25 for e < 0
    np.testing.assert_allclose([u0, u1, u2], [[2.5], [2.0], [-0.75]], rtol=0, atol=1e-12)
    assert (active0, active1, active2) == (False, True, True)
    assert c.t0 == 0.5 and c.relay_start_times == (0.5,) and c.relay_states == (True,)
    assert c.pids[0].integral == pytest.approx(0.5)


def test_three_loops_with_a_permutation_pairing_against_hand_computed_values():
    # loop 1 measures y3 and drives u1, loop 2 measures y1 and drives u2, loop 3 y2 and u3
    c = _loops([1.0, 2.0, 3.0], heights=[0.1, 0.2, 0.3], signs=[1, 1, -1],
               pairing=((2, 0), (0, 1), (1, 2)), setpoints=(1.0, 2.0, 3.0))
    y = [0.5, 1.0, 2.0]
    u, active = c.update(0.0, y)
    # e = (r3 - y3, r1 - y1, r2 - y2) = (1, 0.5, 1) by loop; u[in] = kp e
    assert u.tolist() == pytest.approx([1.0, 1.0, 3.0]) and not active
    c.start_experiment(0.0)
    u, active = c.update(0.1, y)
    # plus the relays: +0.1, +0.2 and, with sign -1 on loop 3, -0.3
    assert u.tolist() == pytest.approx([1.1, 1.2, 2.7]) and active
    assert c.relay_states == (True, True, True) and c.relay_start_times == (0.1, 0.1, 0.1)
    c.stop_experiment()
    assert c.update(0.2, y)[0].tolist() == pytest.approx([1.0, 1.0, 3.0])


def test_three_loops_switch_their_relays_in_after_their_own_delays():
    c = _loops([0.0, 0.0, 0.0], setpoints=(1.0, 1.0, 1.0), relay_delays=(0.0, 0.2, 0.1))
    assert c.start_experiment(0.0) == 0.0
    states = []
    for k in range(4):
        c.update(k * 0.1, [0.0, 0.0, 0.0])
        states.append(c.relay_states)
    assert states == [(True, False, False), (True, False, True), (True, True, True),
                      (True, True, True)]
    assert c.relay_start_times == pytest.approx((0.0, 0.2, 0.1)) and c.t0 == 0.0


def test_four_loops_with_limits_against_a_reference_computed_here():
    """Random gains, relays, limits, pairing and samples (fixed seed) against the loop equations:

    e_i = r[m_i] - y[m_i],  I_i += ki_i h e_i,  u[a_i] = clip(kp_i e_i + I_i + rho_i d_i s_i sigma_i),

    s_i the relay state (+1 from e >= 0 at its first sample, then +1 for e > 0 and -1 for e < 0).
    Without anti-windup the integrators do not see the limits.
    """
    rng = np.random.default_rng(16)
    n, h = 4, 0.05
    kp = rng.uniform(-2.0, 2.0, n)
    ki = rng.uniform(0.0, 1.0, n)
    height = rng.uniform(0.05, 0.5, n)
    sign = rng.choice([-1, 1], n)
    limit = rng.uniform(0.5, 1.5, n)
    outs, ins = rng.permutation(n), rng.permutation(n)
    pairing = tuple((int(m), int(a)) for m, a in zip(outs, ins))
    r = rng.uniform(-1.0, 1.0, n)
    pids = [PidController(PidGains(kp[i], ki[i]), h, u_min=-limit[i], u_max=limit[i],
                          anti_windup='none') for i in range(n)]
    relays = [Relay(height[i], sign=int(sign[i])) for i in range(n)]
    c = DecentralisedRelayPid(pids, relays, setpoints=tuple(r), pairing=pairing)
    integral = np.zeros(n)
    state = [None] * n
    clipped = 0
    start = 10
    for k in range(40):
        if k == start:
            c.start_experiment(k * h)
        y = r + rng.normal(0.0, 0.5, n)
        u, active = c.update(k * h, y)
        expected = np.zeros(n)
        for i, (m, a) in enumerate(pairing):
            e = r[m] - y[m]
            integral[i] += ki[i] * h * e
            relay = 0.0
            if k >= start:
                state[i] = (1 if e >= 0 else -1) if state[i] is None else (1 if e > 0 else -1)
                relay = sign[i] * height[i] * state[i]
            v = kp[i] * e + integral[i] + relay
            expected[a] = min(max(v, -limit[i]), limit[i])
            clipped += abs(v) > limit[i]
        np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)
        assert active == (k >= start)
    assert 0 < clipped < 40 * n, clipped       # the limits were reached, but not always
    assert c.t0 == pytest.approx(start * h)


def test_is_settled_with_three_bands():
    c = _loops([0.0, 0.0, 0.0], setpoints=(0.0, 0.0, 0.0))
    for k, e3 in enumerate([0.5, 0.05, 0.01, 0.02]):
        c.update(k * 1.0, [0.0, 0.0, -e3])
    assert c.is_settled((0.1, 0.1, 0.06), 2.0)          # loop 3 within 0.06 from t = 1
    assert not c.is_settled((0.1, 0.1, 0.06), 2.5)
    assert not c.is_settled((0.1, 0.1, 0.015), 0.5)     # loop 3's last error is 0.02
    assert c.is_settled(0.6, 3.0)
    with pytest.raises(ValueError, match=r'band must be one value or three values \(by loop\)'):
        c.is_settled((0.1, 0.1), 1.0)


# --------------------------------------------------------------------------- checks
def test_n_loop_settings_are_checked_naming_the_bad_value():
    pid = PidController(PidGains(1.0), 0.1)
    with pytest.raises(ValueError, match='DecentralisedRelayPid needs at least one PidController'):
        DecentralisedRelayPid([], [])
    with pytest.raises(ValueError, match='DecentralisedRelayPid needs three Relay, got'):
        DecentralisedRelayPid([pid] * 3, [Relay(0.1)] * 2)
    with pytest.raises(ValueError, match='TitoRelayPid needs two PidController'):
        TitoRelayPid([pid] * 3, [Relay(0.1)] * 3)
    with pytest.raises(ValueError, match=r'pairing must use each output and each input \(0, 1 and 2\) '
                                         r'exactly once, got \(\(0, 0\), \(1, 1\), \(1, 2\)\)'):
        _loops([1.0] * 3, pairing=((0, 0), (1, 1), (1, 2)))
    with pytest.raises(ValueError, match=r'pairing must use each output and each input \(0, 1 and 2\)'):
        _loops([1.0] * 3, pairing=((0, 0), (1, 1), (3, 2)))
    with pytest.raises(ValueError, match=r'pairing must be \(\(out, in\), \(out, in\), \(out, in\)\)'):
        _loops([1.0] * 3, pairing=((0, 0), (1, 1), 2))
    with pytest.raises(ValueError, match='relay_delays needs three values'):
        _loops([1.0] * 3, relay_delays=(0.0, 0.0))
    with pytest.raises(ValueError, match='setpoints needs one value or a callable'):
        _loops([1.0], setpoints=(1.0, 2.0))
    c = _loops([1.0] * 3, max_abs_output=(10.0, 10.0, 5.0))
    with pytest.raises(ValueError, match=r'update y must be three finite values'):
        c.update(0.0, [0.0, 0.0])
    with pytest.raises(ValueError, match=r'y3 = 6.0 is beyond the plausible bound \+-5.0 of loop 3'):
        c.update(0.0, [0.0, 0.0, 6.0])
    with pytest.raises(ValueError, match='max_abs_output needs three values'):
        c.max_abs_output = (1.0, 1.0)
    with pytest.raises(ValueError, match='track u_applied must be three finite values'):
        c.track([0.0])
    assert c.last_time is None                          # nothing got through


def test_a_sample_refused_by_loop_3_leaves_loops_1_and_2_as_they_were():
    pids = [PidController(PidGains(1.0, 1.0, 0.5), 0.01) for _ in range(3)]
    c = DecentralisedRelayPid(pids, [Relay(0.1) for _ in range(3)], setpoints=(0.0, 0.0, 0.0))
    c.update(0.0, [0.1, 0.2, 0.3])
    before = [dict(vars(p)) for p in pids], c.last_time
    with pytest.raises(ValueError, match=r'would make the derivative'):
        c.update(0.01, [0.1, 0.2, 1e308])
    assert ([dict(vars(p)) for p in pids], c.last_time) == before


def test_the_controller_of_two_loops_is_the_tito_one():
    pids = [PidController(PidGains(1.0), 0.1) for _ in range(3)]
    relays = [Relay(0.1) for _ in range(3)]
    assert type(relay_pid_controller(pids[:2], relays[:2])) is TitoRelayPid
    c = relay_pid_controller(pids, relays, setpoints=(1.0, 2.0, 3.0))
    assert type(c) is DecentralisedRelayPid and c.loops == 3
    with pytest.raises(ValueError, match='records two loops .* the controller has 3'):
        run_relay_experiment(FopdtPlant(np.eye(3), np.ones((3, 3)), np.zeros((3, 3)), 0.1), c, 1.0, None)


# --------------------------------------------------------------------------- setpoints and presets
def test_step_setpoint_lays_out_n_outputs():
    r = step_setpoint((1.0, 2.0, 3.0), 0.0, (1.0, 2.0, 3.0), probe_time=(5.0, 5.0, 6.0),
                      probe_size=(0.0, 0.0, 0.5))
    assert r(2.5).tolist() == [1.0, 2.0, 0.0] and r(6.0).tolist() == [1.0, 2.0, 3.5]
    assert r(np.array([0.0, 10.0])).shape == (3, 2) and r.t_step == (1.0, 2.0, 3.0)
    one = step_setpoint((4.0,), (0.5,), (1.5,), outputs=1)
    assert one(3.0).tolist() == [0.5] and one(4.0).tolist() == [1.5] and one.t_step == 4.0
    assert step_setpoint(1.0, outputs=4)(1.0).tolist() == [1.0] * 4
    with pytest.raises(ValueError, match='the same number of outputs'):
        step_setpoint((1.0, 2.0, 3.0), (0.0, 0.0))
    with pytest.raises(ValueError, match=r'after must be one value or 3 \(one per output\)'):
        step_setpoint(1.0, 0.0, (1.0, 2.0), outputs=3)


def test_a_preset_of_three_loops_builds_the_three_loop_controller():
    three = get_preset('G2', pairing=((0, 0), (1, 1), (2, 2)),
                       gains=({'kp': 1.0}, {'kp': 0.5}, {'kp': 2.0, 'ki': 0.1}),
                       u_limits=((None, None), (None, None), (-1.0, 1.0)), bias=(0.0, 0.0, 0.2),
                       setpoint={'step_delay': (0.0, 55.0, 20.0), 'before': (0.0, 0.0, 0.5),
                                 'after': (1.0, 1.0, 2.0), 'probe_time': (0.0, 0.0, 0.0),
                                 'probe_size': (0.0, 0.0, 0.0)},
                       relay={'height': (0.1, 0.05, 0.2), 'bias': (0.0, 0.0, 0.0),
                              'hysteresis': (0.0, 0.0, 0.01), 'sign': (1, 1, -1),
                              'delay': (0.0, 0.0, 1.0)},
                       experiment_steps=((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    c = make_controller(three)
    assert type(c) is DecentralisedRelayPid and c.loops == 3
    assert c.pids[2].limits == (-1.0, 1.0) and c.pids[2].bias == 0.2
    assert (c.relays[2].height, c.relays[2].sign, c.relays[2].hysteresis) == (0.2, -1, 0.01)
    assert c.relay_delays == (0.0, 0.0, 1.0)
    r = make_setpoint(three)
    assert r(24.0).tolist() == [1.0, 0.0, 0.5] and r(25.0).tolist() == [1.0, 0.0, 2.0]
    assert r(60.0).tolist() == [1.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="'mixed_sinusoid' is the paper's two-output profile"):
        make_setpoint({**three, 'setpoint': {'kind': 'mixed_sinusoid'}})
    assert type(make_controller('G2')) is TitoRelayPid


def test_three_loops_hold_a_coupled_plant_and_oscillate_under_their_relays():
    # A 3 x 3 FOPDT plant, diagonally dominant (random couplings, fixed seed), PI loops: the
    # loops settle at their setpoints, then each relay makes its loop's error change sign.
    rng = np.random.default_rng(3)
    gain = np.eye(3) + rng.uniform(-0.2, 0.2, (3, 3)) * (1 - np.eye(3))
    plant = FopdtPlant(gain, rng.uniform(1.0, 2.0, (3, 3)), np.full((3, 3), 0.2), 0.1)
    pids = [PidController(PidGains(0.8, 0.4), 0.1) for _ in range(3)]
    c = DecentralisedRelayPid(pids, [Relay(d) for d in (0.05, 0.1, 0.15)], setpoints=(1.0, -0.5, 0.5))
    plant.reset()
    errors = []
    for k in range(600):
        if k == 400:
            c.start_experiment(plant.time)
        y = plant.output()
        u, _ = c.update(plant.time, y)
        plant.step(u)
        errors.append(c.setpoint(0.0) - y)
    errors = np.array(errors)
    assert np.all(np.abs(errors[350:400]) < 1e-3)
    for i in range(3):
        crossings = np.count_nonzero(np.diff(np.sign(errors[420:, i])) != 0)
        assert crossings >= 10, (i, crossings)
