"""Tests of relay_pid.control: PidGains, PidController, Relay, TitoRelayPid."""

import doctest
import math

import numpy as np
import pytest

import relay_pid.control as control
from relay_pid.control import PidController, PidGains, Relay, TitoRelayPid
from relay_pid.presets import make_controller


def test_doctests():
    result = doctest.testmod(control)
    assert result.attempted >= 4 and result.failed == 0


# --------------------------------------------------------------------------- #
# PidGains
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize('field', ['kp', 'ki', 'kd', 'b', 'c', 'n', 'tf', 'tt'])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_gains_reject_non_finite_naming_the_field(field, bad):
    kwargs = dict(kp=1.0, ki=0.5, kd=0.1)
    kwargs[field] = bad
    with pytest.raises(ValueError, match=f'PidGains.{field} must be finite'):
        PidGains(**kwargs)


def test_gains_accept_negative_and_reject_inconsistent():
    g = PidGains(kp=-0.1, ki=-0.02, kd=-0.5)
    assert (g.kp, g.ki, g.kd) == (-0.1, -0.02, -0.5)
    assert g.derivative_filter_time() == pytest.approx(0.5)   # |kd/(kp N)|
    assert g.tracking_time(0.1) == pytest.approx(math.sqrt(5.0 * 5.0))  # sqrt(Ti Td)
    assert PidGains(2.0, 1.0).tracking_time(0.1) == pytest.approx(2.0)   # Ti for PI
    with pytest.raises(ValueError, match='n .* must be > 0, got 0'):
        PidGains(1.0, n=0.0)
    with pytest.raises(ValueError, match='tf .* must be >= 0, got -1'):
        PidGains(1.0, tf=-1.0)
    with pytest.raises(ValueError, match='tt .* must be > 0, got 0'):
        PidGains(1.0, ki=1.0, tt=0.0)
    with pytest.raises(ValueError, match='kd=0.5 with kp=0 needs an explicit tf'):
        PidGains(0.0, kd=0.5)
    with pytest.raises(ValueError, match="PidGains.kp must be a finite real number, got 'x'"):
        PidGains('x')
    with pytest.raises(dataclass_frozen_error()):
        g.kp = 3.0


def dataclass_frozen_error():
    import dataclasses
    return dataclasses.FrozenInstanceError


def test_controller_rejects_bad_settings():
    g = PidGains(1.0)
    with pytest.raises(ValueError, match=r'dt \(sample time\) must be > 0, got 0'):
        PidController(g, 0.0)
    with pytest.raises(ValueError, match='u_min < u_max, got u_min=1.0, u_max=1.0'):
        PidController(g, 0.1, u_min=1.0, u_max=1.0)
    with pytest.raises(ValueError, match="anti_windup must be one of .* got 'clamp'"):
        PidController(g, 0.1, anti_windup='clamp')
    pid = PidController(g, 0.1)
    with pytest.raises(ValueError, match='update y must be finite, got nan'):
        pid.update(1.0, math.nan)
    with pytest.raises(RuntimeError, match='before update'):
        pid.track(0.0)


# --------------------------------------------------------------------------- #
# PID against hand-computed sequences
# --------------------------------------------------------------------------- #
def test_proportional_with_setpoint_weight_and_bias():
    pid = PidController(PidGains(kp=2.0, b=0.5), dt=0.1, bias=0.3)
    # u = 0.3 + 2 (0.5 * 1 - y)
    assert [pid.update(1.0, y) for y in (0.0, 0.5, 1.0)] == pytest.approx([1.3, 0.3, -0.7])


def test_integral_backward_euler_sequence():
    pid = PidController(PidGains(kp=0.0, ki=0.5), dt=0.2)
    # I_k = I_{k-1} + ki h e_k with e = 1, 1, -2, 0, 3  (ki h = 0.1)
    es = [1.0, 1.0, -2.0, 0.0, 3.0]
    assert [pid.update(e, 0.0) for e in es] == pytest.approx([0.1, 0.2, 0.0, 0.0, 0.3])


def test_derivative_filter_sequence_on_measurement():
    # kp=1, kd=1, N=10 -> Tf = 0.1; h = 0.1: D_k = 0.5 D_{k-1} + 5 (w_k - w_{k-1}), w = -y
    pid = PidController(PidGains(kp=1.0, kd=1.0, n=10.0), dt=0.1)
    us, ds = [], []
    for y in (0.0, 1.0, 1.0, 1.0):
        us.append(pid.update(0.0, y))
        ds.append(pid.derivative)
    assert ds == pytest.approx([0.0, -5.0, -2.5, -1.25])
    assert us == pytest.approx([0.0, -6.0, -3.5, -2.25])


def test_derivative_kick_only_with_setpoint_weight_c():
    for c, expected in ((0.0, 0.0), (1.0, 1.0 / 0.1)):
        # unfiltered (tf = 0) backward difference: D = kd (w_k - w_{k-1}) / h
        pid = PidController(PidGains(kp=0.0, kd=1.0, tf=0.0, c=c), dt=0.1)
        pid.update(0.0, 0.0)
        assert pid.update(1.0, 0.0) == pytest.approx(expected)


def test_reset_bumpless_start_at_a_steady_state():
    pid = PidController(PidGains(kp=2.0, ki=1.0, kd=0.5), dt=0.1, bias=0.2)
    pid.update(0.0, 5.0)
    pid.reset(u=1.5, y=0.7, r=0.7)
    # the next update at the same operating point returns the same input (e = 0, no D kick)
    assert pid.update(0.7, 0.7) == pytest.approx(1.5)
    pid.reset(u=-0.4, y=2.0, r=2.5)           # not at the setpoint: P part is absorbed too
    assert pid.update(2.5, 2.0) == pytest.approx(-0.4 + 1.0 * 0.1 * 0.5)


def test_p_only_reset_is_a_manual_reset():
    pid = PidController(PidGains(kp=-0.1), dt=0.25)
    pid.reset(u=3.0, y=1.0, r=1.0)
    assert pid.update(1.5, 1.0) == pytest.approx(3.0 - 0.05)


# --------------------------------------------------------------------------- #
# Anti-windup
# --------------------------------------------------------------------------- #
def _first_order_loop(pid, r_profile, n, h, tau=1.0):
    """Exact ZOH simulation of y' = (u - y)/tau under pid; returns y, u, integral."""
    a = math.exp(-h / tau)
    y = 0.0
    ys, us, integ = [], [], []
    for k in range(n):
        u = pid.update(r_profile(k * h), y)
        ys.append(y)
        us.append(u)
        integ.append(pid.integral)
        y = a * y + (1 - a) * u
    return np.array(ys), np.array(us), np.array(integ)


def _recovery_time(t, y, target, tol, t_from):
    """Time after t_from from which |y - target| <= tol for good."""
    bad = np.nonzero((t >= t_from) & (np.abs(y - target) > tol))[0]
    if bad.size == 0:
        return 0.0
    if bad[-1] == t.size - 1:
        return math.inf
    return t[bad[-1] + 1] - t_from


@pytest.mark.parametrize('mode', ['back_calculation', 'conditional'])
def test_anti_windup_bounds_integrator_and_recovers(mode):
    h, n = 0.01, 8000
    t = np.arange(n) * h

    def r(tk):                    # unreachable setpoint (y <= u_max = 1) for 20 s, then 0.5
        return 5.0 if tk < 20.0 else 0.5

    results = {}
    for m in ('none', mode):
        pid = PidController(PidGains(kp=1.0, ki=1.0), h, u_min=-1.0, u_max=1.0,
                            anti_windup=m)
        results[m] = _first_order_loop(pid, r, n, h)
    y_nw, u_nw, i_nw = results['none']
    y_aw, u_aw, i_aw = results[mode]
    # without anti-windup the integrator runs away (ki * e * 20 s ~ 80), with it it stays bounded
    assert i_nw[t < 20.0].max() > 70.0
    assert i_aw.max() < 1.0 + 1e-9
    # the saturated phase is the same (u = u_max), the recovery is not
    assert np.all(u_aw[(t > 0.5) & (t < 20.0)] == 1.0)
    rec_aw = _recovery_time(t, y_aw, 0.5, 0.02, 20.0)
    rec_nw = _recovery_time(t, y_nw, 0.5, 0.02, 20.0)
    assert rec_aw < 6.0
    assert rec_nw > 30.0


def test_back_calculation_tracks_total_input_with_offset():
    pid = PidController(PidGains(kp=0.0, ki=1.0, tt=0.1), dt=0.1, u_min=-1.0, u_max=1.0)
    pid.update(1.0, 0.0)                       # I = 0.1, v = 0.1
    pid.track(1.0, offset=0.9)                 # total 1.0 = 0.1 + 0.9 (not limited): no change
    assert pid.integral == pytest.approx(0.1)
    pid.update(1.0, 0.0)                       # I = 0.2
    pid.track(1.0, offset=1.0)                 # total limited to 1.0: PID share 0.0, v = 0.2
    # correction h/(Tt + h) * (0 - 0.2) = -0.1
    assert pid.integral == pytest.approx(0.1)


def test_anti_windup_inactive_for_p_only():
    pid = PidController(PidGains(kp=1.0), dt=0.1, u_min=-1.0, u_max=1.0)
    pid.reset(u=0.5, y=0.0, r=0.0)
    for _ in range(50):
        pid.update(10.0, 0.0)
    assert pid.integral == pytest.approx(0.5)
    assert pid.update(0.0, 0.0) == pytest.approx(0.5)


# --------------------------------------------------------------------------- #
# Bumpless gain change
# --------------------------------------------------------------------------- #
def test_set_gains_is_bumpless():
    h = 0.1
    pid = PidController(PidGains(kp=1.0, ki=0.5, kd=0.2), h)
    r, y = 1.0, 0.4
    us = [pid.update(r, y) for _ in range(5)]
    assert np.diff(us) == pytest.approx([0.5 * h * 0.6] * 4)
    new = PidGains(kp=3.0, ki=1.0, kd=2.0, b=0.5, c=1.0)
    pid.set_gains(new)
    u_next = pid.update(r, y)
    # only the new integral increment; a naive change would jump by (3*0.5*1 - 3*0.4) - 0.6
    assert u_next - us[-1] == pytest.approx(1.0 * h * 0.6)
    assert pid.gains is new


def test_set_gains_bumpless_in_closed_loop():
    h, n = 0.05, 1200
    a = math.exp(-h)
    pid = PidController(PidGains(kp=0.5, ki=0.3), h)
    y, us = 0.0, []
    for k in range(n):
        if k == 600:
            pid.set_gains(PidGains(kp=4.0, ki=2.0))
        u = pid.update(1.0 if k * h < 20.0 else 1.5, y)
        us.append(u)
        y = a * y + (1 - a) * u
    du = np.abs(np.diff(us))
    assert 600 * h >= 20.0                      # the change is not at the setpoint step
    assert du[599] < 0.01                       # u[600] - u[599]: no jump at the change
    assert du[599] < 0.2 * du.max()


# --------------------------------------------------------------------------- #
# Relay
# --------------------------------------------------------------------------- #
RELAY_TABLE = [
    # (error, expected output) for height 1, hysteresis 0.1, bias 0, sign +1
    (0.0, 1.0),      # first error chooses the state: e >= 0 -> +1
    (-0.1, 1.0),     # at -eps: hold (strict inequality)
    (-0.05, 1.0),
    (-0.1001, -1.0),  # below -eps: switch
    (0.0, -1.0),
    (0.1, -1.0),     # at +eps: hold
    (0.1001, 1.0),
    (0.05, 1.0),
    (-5.0, -1.0),
    (5.0, 1.0),
]


def test_relay_hysteresis_switching_table():
    relay = Relay(height=1.0, hysteresis=0.1)
    assert relay.state is None
    for e, expected in RELAY_TABLE:
        assert relay(e) == expected, f'e={e}'
        assert relay.output == expected


def test_relay_initial_state_from_first_error_inside_band():
    relay = Relay(height=2.0, hysteresis=0.5)
    assert relay(-0.2) == -2.0                 # inside the band but negative -> -d
    relay.reset()
    assert relay(0.2) == 2.0


def test_relay_bias_and_sign():
    relay = Relay(height=0.1, bias=0.05, sign=-1)
    assert relay(1.0) == pytest.approx(-0.05)   # negative process gain: e > 0 -> bias - d
    assert relay(-1.0) == pytest.approx(0.15)
    assert Relay(0.1, bias=0.05)(1.0) == pytest.approx(0.15)


@pytest.mark.parametrize('kwargs, message', [
    (dict(height=0.0), 'Relay.height must be > 0, got 0.0'),
    (dict(height=math.nan), 'Relay.height must be finite'),
    (dict(height=1.0, hysteresis=-0.1), 'Relay.hysteresis must be >= 0, got -0.1'),
    (dict(height=1.0, sign=0), 'Relay.sign must be \\+1 or -1, got 0'),
    (dict(height=1.0, bias=math.inf), 'Relay.bias must be finite'),
])
def test_relay_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Relay(**kwargs)


# --------------------------------------------------------------------------- #
# TitoRelayPid
# --------------------------------------------------------------------------- #
def _tito(h=0.1, kp=(0.0, 0.0), ki=(0.0, 0.0), d=(1.0, 0.5), **kwargs):
    pids = [PidController(PidGains(kp[i], ki[i]), h) for i in range(2)]
    relays = [Relay(d[0]), Relay(d[1], sign=-1)]
    return TitoRelayPid(pids, relays, **kwargs)


def test_t0_is_first_update_with_relay_and_prediction():
    c = _tito(setpoints=(1.0, -1.0))
    for k in range(3):                          # t = 0, 0.1, 0.2
        u, active = c.update(k * 0.1, [0.0, 0.0])
        assert not active and np.all(u == 0.0)
    assert not c.experiment_running
    predicted = c.start_experiment(0.35)
    assert predicted == pytest.approx(0.4)
    assert c.experiment_running and c.t0 is None
    flags = []
    for k in range(3, 8):
        u, active = c.update(k * 0.1, [0.0, 0.0])
        flags.append(active)
    assert flags == [False, True, True, True, True]
    assert c.t0 == pytest.approx(0.4)
    assert c.relay_start_times == pytest.approx((0.4, 0.4))
    # loop 1: e = +1 -> +d; loop 2: e = -1, sign -1 -> +0.5
    assert u == pytest.approx([1.0, 0.5])
    c.stop_experiment()
    u, active = c.update(0.8, [0.0, 0.0])
    assert not active and not c.experiment_running and np.all(u == 0.0)
    assert c.t0 == pytest.approx(0.4)


def test_start_experiment_at_current_time_means_next_update():
    c = _tito()
    c.update(0.0, [0.0, 0.0])
    assert c.start_experiment(0.0) == pytest.approx(0.1)
    assert c.update(0.0, [0.0, 0.0])[1] is False   # same instant again: not yet
    assert c.update(0.1, [0.0, 0.0])[1] is True
    assert c.t0 == pytest.approx(0.1)
    with pytest.raises(RuntimeError, match='already running'):
        c.start_experiment(1.0)


def test_per_loop_switch_in_delay():
    c = _tito(relay_delays=(0.0, 0.25), setpoints=(1.0, 1.0))
    assert c.start_experiment(0.0) == pytest.approx(0.0)
    states = []
    for k in range(6):
        c.update(k * 0.1, [0.0, 0.0])
        states.append(c.relay_states)
    assert states == [(True, False), (True, False), (True, False),
                      (True, True), (True, True), (True, True)]
    assert c.t0 == 0.0
    assert c.relay_start_times == pytest.approx((0.0, 0.3))


def test_pairing_and_output_indexed_setpoints():
    # loop 0 measures y[1] and drives u[0]; loop 1 measures y[0] and drives u[1]
    c = _tito(kp=(2.0, 3.0), pairing=((1, 0), (0, 1)), setpoints=(10.0, 20.0))
    u, _ = c.update(0.0, [1.0, 2.0])
    assert u == pytest.approx([2.0 * (20.0 - 2.0), 3.0 * (10.0 - 1.0)])
    with pytest.raises(ValueError, match='pairing must use each output and each input'):
        _tito(pairing=((0, 0), (0, 1)))


def test_setpoint_callables_and_validation():
    c = _tito(kp=(1.0, 1.0), setpoints=lambda t: (t, 2 * t))
    assert c.update(1.0, [0.0, 0.0])[0] == pytest.approx([1.0, 2.0])
    c = _tito(kp=(1.0, 1.0), setpoints=(lambda t: 3.0, 4.0))
    assert c.update(0.0, [0.0, 0.0])[0] == pytest.approx([3.0, 4.0])
    with pytest.raises(ValueError, match='setpoints needs two values'):
        _tito(setpoints=(1.0,))
    with pytest.raises(ValueError, match=r'update y must be two finite values'):
        c.update(0.1, [0.0, math.nan])
    with pytest.raises(ValueError, match='before the last update'):
        c.update(-1.0, [0.0, 0.0])


def test_relay_does_not_leak_into_integrator_without_limits():
    h = 0.1
    c = _tito(h=h, kp=(0.5, 0.5), ki=(1.0, 1.0), setpoints=(1.0, 1.0))
    c.start_experiment(0.0)
    rng = np.random.default_rng(1)
    sum_e = np.zeros(2)
    for k in range(50):
        y = rng.normal(1.0, 0.3, 2)
        c.update(k * h, y)
        sum_e += 1.0 - y
    assert [p.integral for p in c.pids] == pytest.approx(list(1.0 * h * sum_e))


def test_saturation_of_pid_plus_relay_is_seen_by_anti_windup():
    h = 0.1
    pids = [PidController(PidGains(0.0, 1.0, tt=h), h, u_min=-1.0, u_max=1.0)
            for _ in range(2)]
    c = TitoRelayPid(pids, [Relay(0.8), Relay(0.8)], setpoints=(1.0, 1.0))
    c.start_experiment(0.0)
    for k in range(200):
        u, _ = c.update(k * h, [0.0, 0.0])     # e = 1 forever: PID + relay saturate
        assert np.all(u <= 1.0)
    # the integrator settles where PID share = u_max - relay = 0.2 (plus one increment)
    assert pids[0].integral == pytest.approx(0.2, abs=0.11)


def test_is_settled():
    c = _tito(setpoints=(0.0, 0.0))
    assert not c.is_settled(0.1, 0.0)
    errors = [0.5, 0.2, 0.05, 0.04, -0.05, 0.01, 0.0, 0.02]
    for k, e in enumerate(errors):
        c.update(k * 0.5, [-e, 0.0])
    # inside 0.06 from t = 1.0 to t = 3.5 -> 2.5 s
    assert c.is_settled(0.06, 2.5)
    assert not c.is_settled(0.06, 2.6)
    assert c.is_settled(0.3, 3.0)
    assert not c.is_settled(0.01, 0.5)
    assert c.is_settled((0.06, 0.0), 2.5)
    assert not c.is_settled((0.06, -0.0 + 1e-12), 10.0)
    with pytest.raises(ValueError, match='band must be finite and >= 0'):
        c.is_settled(-1.0, 1.0)


# --------------------------------------------------------------------------- #
# Huge and non-finite samples: refused, and the state is as it was
# --------------------------------------------------------------------------- #
def _trms_pid():
    # The TRMS pitch loop (relay_pid.presets): kd != 0 makes a huge sample overflow the
    # derivative, which used to leave a NaN in the integrator through the anti-windup.
    return PidController(PidGains(kp=1.0, ki=1.0, kd=3.0, n=100.0), 0.01,
                         u_min=-2.5, u_max=2.5)


def _run(pid, ys, r=-0.137):
    out = []
    for y in ys:
        out.append(pid.update(r, y))
        pid.track(out[-1])
    return out


def _state(obj):
    return dict(vars(obj))


@pytest.mark.parametrize('bad, match', [
    (1e308, r'update\(r=-0.137, y=1e\+308\) would make the derivative -inf'),
    (-1e308, r'y=-1e\+308\) would make the derivative inf'),
    (math.nan, 'update y must be finite, got nan'),
    (math.inf, 'update y must be finite, got inf'),
])
def test_a_huge_or_non_finite_measurement_is_refused_and_changes_nothing(bad, match):
    pid, twin = _trms_pid(), _trms_pid()
    ys = [-0.5, -0.45, -0.4, -0.38]
    _run(pid, ys)
    _run(twin, ys)
    before = _state(pid)
    with pytest.raises(ValueError, match=match):
        pid.update(-0.137, bad)
    assert _state(pid) == before
    # the next sane samples go on exactly as if the bad one never came
    assert _run(pid, [-0.36, -0.35]) == _run(twin, [-0.36, -0.35])
    assert math.isfinite(pid.integral) and math.isfinite(pid.derivative)


def test_an_overflowing_integral_increment_is_refused_naming_the_integral():
    pid = PidController(PidGains(kp=0.0, ki=10.0), dt=1.0)
    pid.update(0.0, 1.0)
    before = _state(pid)
    with pytest.raises(ValueError, match=r'y=-1e\+308\) would make the integral inf'):
        pid.update(0.0, -1e308)
    assert _state(pid) == before and pid.integral == -10.0


def test_track_set_gains_and_reset_refuse_values_that_overflow_the_state():
    pid = PidController(PidGains(kp=1.0, ki=1.0), dt=0.1)
    pid.update(1.0, 0.0)
    pid.track(1.0)
    before = _state(pid)
    # the anti-windup correction would be inf: refused now, not at the next update
    with pytest.raises(ValueError, match=r'track\(u_applied=-1e\+308, offset=1e\+308\) would '
                                         'make the mismatch -inf'):
        pid.track(-1e308, offset=1e308)
    assert _state(pid) == before
    pid.update(1.0, -1e308)                       # finite, if absurd: no overflow yet
    pid.track(pid.output)
    before = _state(pid)
    with pytest.raises(ValueError, match=r'set_gains\(.*\) would make the integral -inf'):
        pid.set_gains(PidGains(kp=1e3, ki=1.0))
    assert _state(pid) == before
    with pytest.raises(ValueError, match=r'reset\(u=0.0, y=-1e\+308, r=1e\+308\) would make '
                                         'the integral -inf'):
        pid.reset(u=0.0, y=-1e308, r=1e308)
    assert _state(pid) == before


def _trms_tito(max_abs_output=(math.inf, math.inf)):
    # the TRMS loops with their relays in at the experiment's start (the preset's join 70 s later)
    c = make_controller('TRMS')
    c.max_abs_output = max_abs_output
    c.relay_delays = (0.0, 0.0)
    return c


def _tito_state(c):
    return ([_state(p) for p in c.pids], [_state(r) for r in c.relays], c.relay_states,
            c.relay_start_times, c.t0, c.last_time, len(c._history))


def test_tito_update_refuses_a_huge_sample_with_both_loops_unchanged():
    # the bad sample is the one at which the relays would join: they must not have joined
    c, twin = _trms_tito(), _trms_tito()
    y = [(-0.5369, 0.0), (-0.53, 0.001), (-0.52, 0.002)]
    for cc in (c, twin):
        for k, yk in enumerate(y):
            cc.update(k * 0.01, yk)
        cc.start_experiment(0.025)
    before = _tito_state(c)
    # loop 2 overflows after loop 1 has been updated: loop 1 is rolled back too
    with pytest.raises(ValueError, match=r'y=1e\+308\) would make the derivative'):
        c.update(0.03, [-0.51, 1e308])
    assert _tito_state(c) == before and c.t0 is None
    for k in range(3, 8):
        u, _ = c.update(k * 0.01, [-0.51, 0.003])
        v, _ = twin.update(k * 0.01, [-0.51, 0.003])
        assert np.all(np.isfinite(u)) and u.tolist() == v.tolist()
    assert c.t0 == twin.t0 == 0.03


def test_tito_max_abs_output_refuses_implausible_samples_before_any_state():
    c = _trms_tito(max_abs_output=(7.0, 12.0))
    c.update(0.0, [-0.5369, 0.0])
    before = _tito_state(c)
    # 1e3 rad overflows nothing, but no pitch reading can be that: refused by the bound
    for y, match in (([1e3, 0.0], r'y1 = 1000.0 is beyond the plausible bound \+-7.0 of loop 1'),
                     ([0.0, -12.5], r'y2 = -12.5 is beyond the plausible bound \+-12.0 of loop 2'),
                     ([0.0, 1e308], r'y2 = 1e\+308 is beyond')):
        with pytest.raises(ValueError, match=match):
            c.update(0.01, y)
        assert _tito_state(c) == before
    assert c.update(0.01, [-7.0, 12.0])[0].tolist() == [2.5, -2.5]   # at the bound: accepted
    with pytest.raises(ValueError, match=r'max_abs_output\[1\] must be > 0 \(inf: no bound\), '
                                         'got 0.0'):
        c.max_abs_output = (1.0, 0.0)
    with pytest.raises(ValueError, match='max_abs_output needs two values'):
        c.max_abs_output = (1.0,)
    assert c.max_abs_output == (7.0, 12.0)
