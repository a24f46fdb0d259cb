"""Relays with a dead time in series and relay phases of one experiment, against exact limit cycles."""

import math

import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import RelayPhase
from relay_pid.control import RelaySettings
from relay_pid.control import TitoRelayPid
from relay_pid.experiment import run_relay_experiment
from relay_pid.relay_analysis import oscillation_metrics
from relay_pid.relay_pid_node import controller_from_parameters
from relay_pid.relay_pid_node import default_parameters
from relay_pid.relay_pid_node import parameter_table
from relay_pid.relay_pid_node import relay_phases_from_parameters
from relay_pid.relay_pid_node import RelayPidNode
from relay_pid_fake_plant import FopdtTitoPlant

H = 0.005
# loop 1: FOPDT 1 e^{-0.5 s} / (s + 1); loop 2: integrator plus delay 0.5 e^{-0.4 s} / s
K1, TAU1, THETA1 = 1.0, 1.0, 0.5
K2, THETA2 = 0.5, 0.4


def fopdt_cycle(k, tau, theta, d):
    """The relay limit cycle of K e^{-theta s} / (tau s + 1): amplitude and period (exact)."""
    decay = math.exp(-theta / tau)
    return k * d * (1.0 - decay), 2.0 * (theta + tau * math.log(2.0 - decay))


def decoupled_plant():
    return FopdtTitoPlant([[K1, 0.0], [0.0, K2]], [[TAU1, 1.0], [1.0, math.inf]],
                          [[THETA1, 0.0], [0.0, THETA2]], H)


def relay_loops(relays, phases=()):
    """Pure relay feedback (PID gains 0) on the two decoupled plants."""
    pids = [PidController(PidGains(0.0), H) for _ in range(2)]
    return TitoRelayPid(pids, relays, (0.0, 0.0), relay_phases=phases)


def cycle(rec, e, start, end):
    keep = (rec.t > start) & (rec.t < end)
    return oscillation_metrics(rec.t[keep], e[keep], cycles=6)


def test_a_dead_time_in_series_adds_to_the_plants_delay_in_the_exact_limit_cycle():
    dead = (0.3, 0.2)
    c = relay_loops([Relay(1.0, dead_time=dead[0]), Relay(1.0, dead_time=dead[1])])
    rec = run_relay_experiment(decoupled_plant(), c, 40.0, 0.0)
    m1, m2 = cycle(rec, rec.r1 - rec.y1, 10.0, 40.0), cycle(rec, rec.r2 - rec.y2, 10.0, 40.0)
    a1, period1 = fopdt_cycle(K1, TAU1, THETA1 + dead[0], 1.0)
    assert m1.amplitude == pytest.approx(a1, rel=0.01)
    assert m1.period == pytest.approx(period1, rel=0.01)
    # integrator plus delay: a triangle, amplitude K d theta, period 4 theta
    assert m2.amplitude == pytest.approx(K2 * (THETA2 + dead[1]), rel=0.01)
    assert m2.period == pytest.approx(4.0 * (THETA2 + dead[1]), rel=0.01)
    # the plain relay's period is shorter: the dead time moved the oscillation down in frequency
    assert m1.period > 1.3 * fopdt_cycle(K1, TAU1, THETA1, 1.0)[1]


def test_each_phase_oscillates_as_its_own_settings_do_and_the_relays_get_their_own_back():
    phases = (RelayPhase(30.0, (RelaySettings(0.5, dead_time=0.6), RelaySettings(2.0))),
              RelayPhase(60.0, (RelaySettings(1.0, hysteresis=0.05), RelaySettings(1.0, dead_time=0.4))))
    c = relay_loops([Relay(1.0), Relay(1.0)], phases)
    seen = []
    plant = decoupled_plant()
    c.start_experiment(0.0)
    rows = []
    y = plant.output()
    for _ in range(int(round(90.0 / H))):
        t = plant.time
        u, _ = c.update(t, y)
        seen.append(c.relay_phase)
        rows.append((t, *y))
        y = plant.step(u)
    t, y1, y2 = np.array(rows).T
    assert seen[0] == 1 and seen[int(31.0 / H)] == 2 and seen[-1] == 3
    for (start, end), (d1, theta1, d2, theta2) in zip(((10.0, 30.0), (40.0, 60.0), (70.0, 90.0)),
                                                      ((1.0, 0.0, 1.0, 0.0), (0.5, 0.6, 2.0, 0.0),
                                                       (1.0, 0.0, 1.0, 0.4))):
        keep = (t > start) & (t < end)
        m1 = oscillation_metrics(t[keep], -y1[keep], cycles=4)
        m2 = oscillation_metrics(t[keep], -y2[keep], cycles=4)
        if start != 70.0:          # phase 3's loop 1 has hysteresis: checked below
            a1, period1 = fopdt_cycle(K1, TAU1, THETA1 + theta1, d1)
            assert m1.amplitude == pytest.approx(a1, rel=0.02), start
            assert m1.period == pytest.approx(period1, rel=0.02), start
        assert m2.amplitude == pytest.approx(K2 * d2 * (THETA2 + theta2), rel=0.02), start
        assert m2.period == pytest.approx(4.0 * (THETA2 + theta2), rel=0.02), start
    # hysteresis lengthens the plain relay's cycle
    keep = t > 70.0
    assert oscillation_metrics(t[keep], -y1[keep], cycles=4).period > fopdt_cycle(K1, TAU1, THETA1, 1.0)[1]
    c.stop_experiment()
    assert c.relay_phase == 0
    assert [r.settings for r in c.relays] == [RelaySettings(1.0), RelaySettings(1.0)]


def test_a_relay_with_a_dead_time_gives_its_bias_until_its_first_decision_is_that_old():
    relay = Relay(1.0, bias=0.25, dead_time=0.3)
    times = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
    errors = [1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0]
    assert [relay(e, t) for e, t in zip(errors, times)] == [0.25, 0.25, 0.25, 1.25, 1.25, -0.75, -0.75,
                                                            -0.75, 1.25]
    assert relay.state == 1
    with pytest.raises(ValueError, match='needs the time'):
        relay(1.0)
    relay.reset()
    assert relay(-1.0, 1.0) == 0.25


@pytest.mark.parametrize('make, match', [
    (lambda: RelayPhase(0.0, (RelaySettings(1.0),)), 'start must be > 0'),
    (lambda: RelayPhase(5.0, ()), 'one RelaySettings per loop'),
    (lambda: RelaySettings(0.0), 'height must be > 0'),
    (lambda: RelaySettings(1.0, dead_time=-0.1), 'dead_time must be >= 0'),
    (lambda: RelaySettings(1.0, hysteresis=math.nan), 'hysteresis'),
    (lambda: relay_loops([Relay(1.0)] * 2, (RelayPhase(5.0, (RelaySettings(1.0),)),)), 'needs two RelaySettings'),
    (lambda: relay_loops([Relay(1.0)] * 2, (RelayPhase(5.0, (RelaySettings(1.0),) * 2),
                                            RelayPhase(5.0, (RelaySettings(1.0),) * 2))),
     'must be after the previous phase start'),
])
def test_bad_phases_are_refused_with_the_value(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_a_refused_sample_at_a_phase_change_leaves_the_phase_and_the_relays_as_they_were():
    phase = RelayPhase(1.0, (RelaySettings(0.5, dead_time=0.1), RelaySettings(0.2)))
    c = relay_loops([Relay(1.0), Relay(1.0)], (phase,))
    c.start_experiment(0.0)
    for k in range(200):
        c.update(k * H, [0.1, -0.1])
    with pytest.raises(RuntimeError, match='cannot change while an experiment runs'):
        c.relay_phases = ()
    # the PID of loop 1 refuses the sample (a bad setpoint) after the phase change was decided
    c.set_setpoints((lambda t: math.nan, 0.0))
    with pytest.raises(ValueError):
        c.update(1.0, [0.1, -0.1])
    assert c.relay_phase == 1 and c.relays[0].settings == RelaySettings(1.0)
    c.set_setpoints((0.0, 0.0))
    c.update(1.0, [0.1, -0.1])
    assert c.relay_phase == 2 and c.relays[0].settings == phase.settings[0]


def test_the_phase_parameters_build_the_controllers_phases():
    values = {**default_parameters(2, 3), 'relay_phase2.start': 20.0, 'relay_phase3.start': 45.0,
              'loop1.relay.phase2.dead_time': 1.5, 'loop2.relay.phase3.height': 0.05,
              'loop2.relay.phase3.hysteresis': 0.01, 'loop1.relay.dead_time': 0.25}
    phases = relay_phases_from_parameters(values)
    assert [p.start for p in phases] == [20.0, 45.0]
    # a phase height of 0 takes the loop's relay.height
    assert phases[0].settings == (RelaySettings(0.3, dead_time=1.5), RelaySettings(0.1))
    assert phases[1].settings == (RelaySettings(0.3), RelaySettings(0.05, hysteresis=0.01))
    c = controller_from_parameters(values)
    assert c.relay_phases == phases and c.relays[0].dead_time == 0.25
    with pytest.raises(ValueError, match=r'relay_phase3.start = 10.0 must be after the start of phase 2'):
        relay_phases_from_parameters({**values, 'relay_phase3.start': 10.0})
    with pytest.raises(ValueError, match=r'loop1: relay.phase2.height 5.0 must be below half the input'):
        controller_from_parameters({**values, 'loop1.u_min': -1.0, 'loop1.u_max': 1.0,
                                    'loop1.relay.phase2.height': 5.0})
    assert 'relay_phase2.start' not in parameter_table(2)


def test_the_node_declares_the_phases_refuses_changes_while_running_and_reports_the_phase(ros_context):
    overrides = [Parameter('relay_phases', value=2), Parameter('relay_phase2.start', value=12.0),
                 Parameter('loop2.relay.phase2.dead_time', value=2.0), Parameter('settle.check', value=False)]
    node = RelayPidNode(context=ros_context, parameter_overrides=overrides)
    try:
        for name in ('relay_phase2.start', 'loop1.relay.phase2.height', 'loop2.relay.phase2.dead_time'):
            descriptor = node.describe_parameter(name)
            assert descriptor.description and descriptor.floating_point_range, name
        assert node.controller.relay_phases[0].settings[1] == RelaySettings(0.1, dead_time=2.0)
        result = node.set_parameters([Parameter('relay_phase2.start', value=0.0)])[0]
        assert not result.successful
        assert node.set_parameters([Parameter('loop1.relay.phase2.hysteresis', value=0.02)])[0].successful
        assert node.controller.relay_phases[0].settings[0].hysteresis == 0.02
        values = dict((v.key, v.value) for v in node.status_values())
        assert values['relay_phase'] == '0' and values['relay_dead_time'] == '0.0,0.0'
        c = node.controller
        c.start_experiment(0.0)
        for k in range(60):
            c.update(k * 0.25, [0.5, 0.5])
        values = dict((v.key, v.value) for v in node.status_values())
        assert values['relay_phase'] == '2' and values['relay_dead_time'] == '0.0,2.0'
        result = node.set_parameters([Parameter('loop1.relay.phase2.bias', value=0.01)])[0]
        assert not result.successful and 'cannot change while an experiment is running' in result.reason
    finally:
        node.destroy_node()
    with pytest.raises(InvalidParameterValueException):
        RelayPidNode(context=ros_context, parameter_overrides=[Parameter('relay_phases', value=9)])


def test_each_experiment_carries_its_own_setpoint_steps_and_they_end_with_it():
    c = relay_loops([Relay(0.1), Relay(0.1)])
    c.experiment_steps = ((0.0, 0.2), (1.0, -0.5))
    c.set_setpoints((1.0, 2.0))
    assert c.setpoint(5.0).tolist() == [1.0, 2.0]
    for start in (10.0, 30.0):                     # two experiments, the same steps in each
        c.start_experiment(start)
        assert c.setpoint(start - H).tolist() == [1.0, 2.0]
        assert c.setpoint(start).tolist() == [1.2, 2.0]
        assert c.setpoint(start + 1.0).tolist() == pytest.approx([1.2, 1.5])
        c.stop_experiment()
        assert c.setpoint(start + 1.0).tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match='time must be >= 0'):
        c.experiment_steps = ((-1.0, 0.1), (0.0, 0.0))
    with pytest.raises(ValueError, match='needs two'):
        c.experiment_steps = ((0.0, 0.1),)
    c.start_experiment(50.0)
    with pytest.raises(RuntimeError, match='cannot change while an experiment runs'):
        c.experiment_steps = ((0.0, 0.0), (0.0, 0.0))


def test_a_second_experiment_on_the_plant_holds_the_same_steps_and_static_gains():
    # P loops on the decoupled FOPDT plant: steps at the start, relays 20 s later, twice in one run
    pids = [PidController(PidGains(0.5), H), PidController(PidGains(0.5), H)]
    c = TitoRelayPid(pids, [Relay(0.05), Relay(0.08)], (0.0, 0.0), relay_delays=(20.0, 20.0),
                     experiment_steps=((0.0, 0.2), (8.0, 0.1)))
    plant = decoupled_plant()
    rows, y = [], plant.output()
    for k in range(int(round(90.0 / H))):
        t = plant.time
        if abs(t - 5.0) < H / 2 or abs(t - 50.0) < H / 2:
            c.start_experiment(t)
        if abs(t - 40.0) < H / 2 or abs(t - 85.0) < H / 2:
            c.stop_experiment()
        u, _ = c.update(t, y)
        rows.append((t, *u, *y, *c.setpoint(t)))
        y = plant.step(u)
    t, u1, u2, y1, y2, r1, r2 = np.array(rows).T
    for start in (5.0, 50.0):
        # loop 1 before its relay: its step settled to K kp / (1 + K kp) of 0.2 (a P loop's offset)
        before = (t > start + 15.0) & (t < start + 20.0)
        assert y1[before].mean() == pytest.approx(0.2 * K1 * 0.5 / (1 + K1 * 0.5), rel=1e-3)
        assert r2[(t > start + 8.0) & (t < start + 35.0)] == pytest.approx(0.1)
        assert r1[(t > start - 1.0) & (t < start)] == pytest.approx(0.0)
    assert c.setpoint(89.0).tolist() == [0.0, 0.0]


def test_the_experiment_step_parameters(ros_context):
    values = {**default_parameters(2), 'loop1.experiment_step.size': 0.05, 'loop2.experiment_step.time': 35.0,
              'loop2.experiment_step.size': 0.1}
    assert controller_from_parameters(values).experiment_steps == ((0.0, 0.05), (35.0, 0.1))
    with pytest.raises(ValueError, match=r'loop1.setpoint \+ experiment_step.size = 40.0 is beyond'):
        controller_from_parameters({**values, 'loop1.experiment_step.size': 39.0})
    node = RelayPidNode(context=ros_context, parameter_overrides=[Parameter('settle.check', value=False)])
    try:
        assert node.set_parameters([Parameter('loop2.experiment_step.size', value=0.1)])[0].successful
        assert node.controller.experiment_steps[1] == (0.0, 0.1)
        node.controller.start_experiment(0.0)
        result = node.set_parameters([Parameter('loop2.experiment_step.time', value=3.0)])[0]
        assert not result.successful and 'experiment settings cannot change' in result.reason
    finally:
        node.destroy_node()


@pytest.mark.parametrize('seed', range(4))
def test_a_dead_time_relay_on_random_first_order_plants_meets_the_exact_limit_cycle(seed):
    rng = np.random.default_rng(seed)
    k, tau, theta = rng.uniform(0.5, 3.0), rng.uniform(0.3, 3.0), rng.uniform(0.05, 1.0)
    dead, d = rng.uniform(0.0, 1.5), rng.uniform(0.1, 2.0)
    # the plant's delay a whole number of samples (as the reference plant needs); the relay's
    # dead time too, since a decision takes effect at the first sample that is theta later
    h = theta / math.ceil(100.0 * theta / min(tau, theta + dead))
    dead = h * round(dead / h)
    amplitude, period = fopdt_cycle(k, tau, theta + dead, d)
    plant = FopdtTitoPlant([[k, 0.0], [0.0, 1.0]], [[tau, 1.0], [1.0, 1.0]], [[theta, 0.0], [0.0, 10 * h]], h)
    pids = [PidController(PidGains(0.0), h) for _ in range(2)]
    c = TitoRelayPid(pids, [Relay(d, dead_time=dead), Relay(0.1)], (0.0, 0.0))
    rec = run_relay_experiment(plant, c, 14.0 * period, 0.0)
    m = cycle(rec, rec.r1 - rec.y1, 4.0 * period, 14.0 * period)
    assert m.amplitude == pytest.approx(amplitude, rel=0.02), (k, tau, theta, dead, d)
    assert m.period == pytest.approx(period, rel=0.02), (k, tau, theta, dead, d)
