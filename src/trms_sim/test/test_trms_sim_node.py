"""
Launch-free tests of the trms_sim node: lockstep exactness and determinism, realtime pacing,
bad input, /clock, start-up errors, and the TRMS through the node.

Each test runs on a private context and DDS domain (``ros_context``); the simulator and a driver
node (a stand-in controller that answers each ``state`` with one ``command``) are spun on their
own executor threads.  Waits are bounded and the assertions are on message content.
"""

from array import array
import math
import os
import pathlib
import subprocess
import sys
import time

import domain_coordinator
import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trms_sim.linear import plant_spec
from trms_sim.linear import PlantConfigError
from trms_sim.linear import simulate_zoh
from trms_sim.linear import UnknownPlantError
from trms_sim.noise import noise_std_for_snr
from trms_sim.plants import make_plant
from trms_sim.trms_sim_node import TrmsSimNode

NS = '/rig'
PACKAGE = pathlib.Path(__file__).resolve().parents[1]
ROOT = PACKAGE.parents[1]                       # the workspace (its install/)
CONFIG = PACKAGE / 'config'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
HAVE_TRMS = (PACKAGE / 'trms_sim' / 'trms.py').is_file()


class Driver(Node):
    """
    Record every ``state``; answer state k with ``policy(k, msg)`` (None: no answer).

    Each record is ``(stamp_ns, position, velocity, names, wall_time)``.
    """

    def __init__(self, context, policy=None, qos=RELIABLE, **kwargs):
        super().__init__('driver', context=context, namespace=NS, **kwargs)
        self.states = []
        self._policy = policy
        self._pub = self.create_publisher(Float64MultiArray, 'command', RELIABLE)
        self.create_subscription(JointState, 'state', self._on_state, qos)

    def _on_state(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        k = len(self.states)
        self.states.append((stamp, tuple(msg.position), tuple(msg.velocity), list(msg.name),
                            time.monotonic()))
        if self._policy is not None:
            data = self._policy(k, msg)
            if data is not None:
                self.send(data)

    def send(self, data):
        self._pub.publish(Float64MultiArray(data=array('d', data)))  # array: Inf passes

    def matched(self):
        return self._pub.get_subscription_count() > 0


def sim_node(context, **params):
    overrides = [Parameter(name.replace('__', '.'), value=value)
                 for name, value in params.items()]
    return TrmsSimNode(context=context, namespace=NS, parameter_overrides=overrides)


def constant(u):
    return lambda k, msg: u


def run_lockstep(context, spin, wait, samples, policy, timeout=20.0, **params):
    """Run the sim in lockstep against a driver until ``samples`` states arrived."""
    sim = sim_node(context, mode='lockstep', **params)
    driver = Driver(context, lambda k, msg: policy(k, msg) if k < samples - 1 else None)
    with spin(context, [sim, driver]):
        assert wait(lambda: len(driver.states) >= samples, timeout), (
            f'only {len(driver.states)} of {samples} lockstep states within {timeout} s')
        time.sleep(0.05)  # nothing more may come: the driver stopped answering
        stats = dict(k=sim.sample_count, rejected=sim.rejected_count,
                     saturated=sim.saturation_count, stopped=sim.stopped,
                     reason=sim.stop_reason, noise_std=sim.noise_std)
    return driver.states, stats


# -- lockstep: exact, deterministic ---------------------------------------------------------

@pytest.mark.parametrize('plant, n', [('g2', 150), ('f1', 80)])
def test_linear_step_response_through_the_node_equals_the_exact_one(
        ros_context, spin, wait, plant, n):
    u = (1.0, -0.5)
    states, stats = run_lockstep(ros_context, spin, wait, n, constant(u), plant=plant)
    assert len(states) == n and stats['k'] == n - 1
    spec = plant_spec(plant)
    exact = simulate_zoh(spec.elements, np.tile(u, (n, 1)), spec.sample_time)
    np.testing.assert_allclose(np.array([s[1] for s in states]), exact, rtol=0, atol=1e-9)
    assert np.ptp(exact[:, 0]) > 0.1  # the step really moved the outputs
    h_ns = spec.sample_time * 1e9
    assert [s[0] for s in states] == [round(k * h_ns) for k in range(n)]
    assert all(s[3] == ['y1', 'y2'] and s[2] == () for s in states)


def test_lockstep_runs_are_deterministic_for_a_seed(ros_context, spin, wait):
    def p_control(k, msg):  # closed loop on the noisy outputs, so the loop is tested too
        return [0.3 * (1.0 - msg.position[0]), 0.3 * (0.5 - msg.position[1])]

    runs = [run_lockstep(ros_context, spin, wait, 200, p_control, plant='f1',
                         noise__std=[0.01, 0.02], seed=seed)[0] for seed in (7, 7, 8)]
    first, again, other = ([(s[0], s[1]) for s in run] for run in runs)
    assert first == again
    assert first != other
    assert first[0][1] != (0.0, 0.0)  # the plant rests at 0: sample 0 carries the noise


# -- realtime pacing ------------------------------------------------------------------------

# At factor 10 the sample time is 0.1 s (100 samples per wall second): a 2-core CI machine busy
# with other tests cannot promise 500 Python callbacks per second without a skipped sample.
@pytest.mark.parametrize('factor, seconds, h', [(1.0, 2.5, 0.02), (10.0, 2.0, 0.1)])
def test_realtime_pacing_follows_the_wall_clock(ros_context, spin, wait, factor, seconds, h):
    sim = sim_node(ros_context, plant='g2', sample_time=h, real_time_factor=factor)
    driver = Driver(ros_context)
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: len(driver.states) > 5, 5.0), 'no realtime states'
        first = driver.states[-1]
        k0, w0 = sim.sample_count, time.monotonic()
        time.sleep(seconds)
        last = driver.states[-1]
        k1, w1 = sim.sample_count, time.monotonic()
    h_ns = round(h * 1e9)
    received = (last[0] - first[0]) / 1e9 / (last[4] - first[4])
    node = (k1 - k0) * h / (w1 - w0)
    assert received / factor == pytest.approx(1.0, rel=0.05), (received, node)
    assert node / factor == pytest.approx(1.0, rel=0.05), (received, node)
    stamps = np.array([s[0] for s in driver.states])
    # One message per sample, none skipped, stamps h apart from the first sample's time.
    np.testing.assert_array_equal(np.diff(stamps), np.full(stamps.size - 1, h_ns))


# -- bad input ------------------------------------------------------------------------------

def test_bad_commands_are_survived_and_the_last_good_one_is_held(ros_context, spin, wait):
    script = [[1.0, 0.5], [1.0], [math.nan, 0.0], [math.inf, 1.0], [], [1.0, 2.0, 3.0],
              [0.2, -0.3], [-math.inf, -math.inf], [0.2, math.nan]]
    n = 60
    states, stats = run_lockstep(ros_context, spin, wait, n,
                                 lambda k, msg: script[k] if k < len(script) else [0.0, 1.0],
                                 plant='g2')
    held, applied = (0.0, 0.0), []
    for k in range(n):
        data = script[k] if k < len(script) else [0.0, 1.0]
        if len(data) == 2 and all(math.isfinite(v) for v in data):
            held = tuple(data)
        applied.append(held)
    assert applied[:9] == [(1.0, 0.5)] * 6 + [(0.2, -0.3)] * 3
    spec = plant_spec('g2')
    exact = simulate_zoh(spec.elements, np.array(applied), spec.sample_time)
    np.testing.assert_allclose(np.array([s[1] for s in states]), exact, atol=1e-9)
    assert stats['rejected'] == 7 and not stats['stopped']


def test_realtime_holds_the_last_good_command_between_and_over_bad_ones(
        ros_context, spin, wait):
    sim = sim_node(ros_context, plant='g2', sample_time=0.01)
    driver = Driver(ros_context)
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: len(driver.states) > 3 and driver.matched(), 5.0)
        driver.send([0.7, -0.2])
        assert wait(lambda: sim.command == (0.7, -0.2), 2.0)
        for bad in ([0.1], [math.nan, 0.0], [0.0, math.inf]):
            driver.send(bad)
        assert wait(lambda: sim.rejected_count == 3, 2.0)
        k = sim.sample_count
        assert wait(lambda: sim.sample_count > k + 10, 2.0), 'the node stopped stepping'
        assert sim.command == (0.7, -0.2) and not sim.stopped
    assert all(np.all(np.isfinite(s[1])) for s in driver.states)


def test_realtime_goes_to_the_safe_input_when_the_commands_stop_and_back_when_they_return(
        ros_context, spin, wait):
    # A controller that died left the plant at its last command for good, without a word.
    sim = sim_node(ros_context, plant='g2', sample_time=0.01, command_timeout=0.3,
                   safe_input=[0.1, -0.1])
    driver = Driver(ros_context)
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: len(driver.states) > 3 and driver.matched(), 5.0)
        assert sim.command == (0.0, 0.0)          # no timeout before the first command
        driver.send([0.7, -0.2])
        assert wait(lambda: sim.command == (0.7, -0.2), 2.0)
        assert wait(lambda: sim.command == (0.1, -0.1), 3.0), sim.command
        k = sim.sample_count
        assert wait(lambda: sim.sample_count > k + 10, 2.0) and not sim.stopped
        driver.send([0.5, 0.5])
        assert wait(lambda: sim.command == (0.5, 0.5), 2.0)


def test_out_of_range_commands_are_saturated_and_counted(ros_context, spin, wait, tmp_path):
    plant = tmp_path / 'limited.yaml'
    plant.write_text((CONFIG / 'g1_wood_berry.yaml').read_text()
                     + 'input_limits: [[-1.0, 1.0], [-0.5, 0.5]]\n')
    script = [[5.0, 0.0], [0.5, -3.0], [0.2, 0.1], [-2.0, 2.0]]
    n = 40
    states, stats = run_lockstep(ros_context, spin, wait, n,
                                 lambda k, msg: script[k % 4], plant=str(plant))
    applied = np.clip([script[k % 4] for k in range(n)], [-1.0, -0.5], [1.0, 0.5])
    exact = simulate_zoh(plant_spec('g1').elements, applied, 0.25)
    np.testing.assert_allclose(np.array([s[1] for s in states]), exact, atol=1e-9)
    assert stats['saturated'] == sum(1 for k in range(n - 1) if k % 4 != 2)


def test_a_huge_command_to_a_linear_plant_is_refused_and_the_last_good_one_held(
        ros_context, spin, wait):
    # G2 has no actuator limits to saturate at: beyond max_abs_input (1e6) a command is refused
    # like a NaN, instead of staying in every later output.
    script = [[0.5, -0.2], [1e308, 0.0], [0.0, -1e308], [0.3, 0.1], [1e7, 1.0], [-1e6, 1e6]]
    n = 40
    states, stats = run_lockstep(ros_context, spin, wait, n,
                                 lambda k, msg: script[k] if k < len(script) else [0.3, 0.1],
                                 plant='g2')
    applied = [(0.5, -0.2)] * 3 + [(0.3, 0.1)] * 2 + [(-1e6, 1e6)] + [(0.3, 0.1)] * (n - 6)
    spec = plant_spec('g2')
    exact = simulate_zoh(spec.elements, np.array(applied), spec.sample_time)
    positions = np.array([s[1] for s in states])
    assert np.all(np.isfinite(positions)) and len(states) == n
    np.testing.assert_allclose(positions, exact, rtol=1e-12, atol=1e-9)
    assert stats['rejected'] == 3 and stats['saturated'] == 0 and not stats['stopped']


def test_a_diverging_plant_stops_with_an_error_and_never_publishes_nan(
        ros_context, spin, wait, tmp_path):
    plant = tmp_path / 'unstable.yaml'
    plant.write_text('sample_time: 1.0\nelements:\n  g11: {num: [1.0], den: [1.0, -5.0]}\n'
                     '  g12: 0\n  g21: 0\n  g22: {num: [1.0], den: [1.0, 1.0]}\n')
    sim = sim_node(ros_context, plant=str(plant), mode='lockstep')
    driver = Driver(ros_context, constant([1.0, 0.0]))
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: sim.stopped, 10.0), 'the diverging plant did not stop'
        count = len(driver.states)
        driver.send([1.0, 0.0])  # ignored from now on
        time.sleep(0.2)
        assert len(driver.states) == count and sim.stopped
        assert 'non-finite' in sim.stop_reason
    positions = np.array([s[1] for s in driver.states])
    assert count > 100 and np.all(np.isfinite(positions)) and positions[-1, 0] > 1e300


def test_a_linear_plant_can_start_at_the_steady_state_of_a_held_input(ros_context, spin, wait):
    states, stats = run_lockstep(ros_context, spin, wait, 30, constant([1.0, -0.5]),
                                 plant='g1', initial_state=[1.0, -0.5])
    rest = np.array([12.8 + 18.9 * 0.5, 6.6 + 19.4 * 0.5])  # G1(0) [1, -0.5]
    np.testing.assert_allclose(np.array([s[1] for s in states]), np.tile(rest, (30, 1)),
                               atol=1e-9)


# -- an n x n linear plant ------------------------------------------------------------------

def test_the_3x3_column_publishes_three_outputs_and_takes_three_inputs(ros_context, spin, wait):
    # OR3 (the Ogunnaike-Ray column): state k carries three positions, a 3-long command moves
    # them exactly as the plant says, per-output noise has three deviations, and a 2-long
    # command (a TITO controller's) is refused while the last good one is held.
    n, u0, std, seed = 80, [0.1, -0.2, 0.3], np.array([0.01, 0.02, 0.03]), 4
    levels = np.random.default_rng(33).uniform(-1.0, 1.0, (n // 10 + 1, 3)).tolist()

    def command(k):
        return [1.0, 0.0] if k == 30 else levels[k // 10]

    states, stats = run_lockstep(ros_context, spin, wait, n, lambda k, msg: command(k),
                                 plant='or3', initial_state=u0, noise__std=std.tolist(), seed=seed)
    held, applied = tuple(u0), []
    for k in range(n):
        if len(command(k)) == 3:
            held = tuple(command(k))
        applied.append(held)
    spec = plant_spec('or3')
    exact = simulate_zoh(spec.elements, np.array(applied), spec.sample_time, initial_input=u0)
    positions = np.array([s[1] for s in states])
    assert positions.shape == (n, 3) and stats['k'] == n - 1
    assert all(s[3] == ['y1', 'y2', 'y3'] and s[2] == () for s in states)
    draws = std * np.random.default_rng(seed).standard_normal((n, 3))
    np.testing.assert_allclose(positions - exact, draws, rtol=0, atol=1e-9)
    np.testing.assert_allclose(exact[0], make_plant('or3').static_gain() @ u0, rtol=0, atol=1e-12)
    assert np.ptp(exact[:, 2]) > 1.0  # the commands moved y3 (gains 34.68 and 46.2)
    assert stats['rejected'] == 1 and stats['saturated'] == 0 and not stats['stopped']
    assert [s[0] for s in states] == [round(k * 0.25e9) for k in range(n)]


@pytest.mark.parametrize('params, error, match', [
    (dict(noise__std=[0.1, 0.2]), ValueError, r'noise.std must have one or three values'),
    (dict(safe_input=[0.1, 0.2]), ValueError, r'safe_input must be three finite values \[u1, u2, u3\]'),
    (dict(initial_state=[0.1, 0.2]), ValueError, r'initial_input must have shape \(3,\), got shape \(2,\)'),
])
def test_per_input_and_per_output_parameters_of_a_3x3_plant_take_three_values(
        ros_context, params, error, match):
    with pytest.raises(error, match=match):
        sim_node(ros_context, plant='or3', **params)


def test_the_or3_parameter_file_configures_the_node_for_three_outputs(ros_context):
    sim = TrmsSimNode(context=ros_context, namespace=NS, cli_args=[
        '--ros-args', '--params-file', str(CONFIG / 'trms_sim_or3.yaml')])
    try:
        assert sim.get_parameter('plant').value == 'or3'
        assert list(sim.get_parameter('noise.std').value) == [0.0, 0.0, 0.0]
        assert sim.sample_time == 0.25 and sim.plant.output_names == ('y1', 'y2', 'y3')
        assert sim.command == (0.0, 0.0, 0.0) and sim.noise_std is None
    finally:
        sim.destroy_node()


# -- noise by SNR ---------------------------------------------------------------------------

def test_snr_noise_is_calibrated_on_the_first_samples_of_motion(ros_context, spin, wait):
    n, window, seed, snr = 120, 40, 3, 20.0
    states, stats = run_lockstep(
        ros_context, spin, wait, n, lambda k, msg: [1.0, 0.0] if k >= 5 else [0.0, 0.0],
        plant='g2', noise__snr_db=snr, noise__calibration_samples=window, seed=seed)
    spec = plant_spec('g2')
    u = np.array([[1.0, 0.0] if k >= 5 else [0.0, 0.0] for k in range(n)])
    exact = simulate_zoh(spec.elements, u, spec.sample_time)
    moving = int(np.flatnonzero(np.any(np.abs(exact - exact[0]) > 1e-9, axis=1))[0])
    last = moving + window - 1  # the calibration sample, still published noise-free
    std = noise_std_for_snr(np.vstack([exact[:1], exact[moving:last + 1]]), snr)
    np.testing.assert_allclose(stats['noise_std'], std, rtol=1e-12)
    y = np.array([s[1] for s in states])
    np.testing.assert_allclose(y[:last + 1], exact[:last + 1], atol=1e-9)
    draws = std * np.random.default_rng(seed).standard_normal((n - last - 1, 2))
    np.testing.assert_allclose(y[last + 1:] - exact[last + 1:], draws, atol=1e-9)


# -- /clock and use_sim_time ----------------------------------------------------------------

def test_lockstep_publishes_clock_and_a_sim_time_node_follows_it(ros_context, spin, wait):
    n = 50
    sim = sim_node(ros_context, plant='g1', mode='lockstep', lockstep_timeout=0.0)
    driver = Driver(ros_context, lambda k, msg: [1.0, 0.0] if k < n - 1 else None)
    follower = Node('follower', context=ros_context, namespace=NS,
                    parameter_overrides=[Parameter('use_sim_time', value=True)])
    clocks, ticks = [], []
    # This observer's queue holds the whole run: with RELIABLE's depth of 10, an executor that
    # served it only after the run kept the last 10 clocks and failed the count below (1 run in
    # 3 alone here), which measured the observer, not the simulator's /clock.
    follower.create_subscription(Clock, '/clock',
                                 lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE))
    follower.create_timer(1.0, lambda: ticks.append(follower.get_clock().now().nanoseconds))
    with spin(ros_context, [sim, driver, follower]):
        assert wait(lambda: len(driver.states) >= n, 10.0)
        # The sim now waits at sample n - 1 for a command that never comes.
        t_last = (n - 1) * 250_000_000
        assert wait(lambda: follower.get_clock().now().nanoseconds == t_last, 5.0), (
            f'follower at {follower.get_clock().now().nanoseconds} ns, sim at {t_last}')
        # The follower's time source and this subscription take /clock each on its own: the
        # last message may reach one before the other (measured: 1 s of sim apart, suite load).
        assert wait(lambda: clocks and clocks[-1] == t_last, 5.0), clocks[-3:]
    stamps = [s[0] for s in driver.states]
    # Every /clock message carries a state's stamp, in order, and the last one is the sample
    # the sim waits at.  Not every sample's clock arrives: /clock is reliable with depth 1 (only
    # the newest time matters), so a sample the writer replaces before the reader takes it is
    # gone, and the subscription may be discovered only after some samples.
    assert len(clocks) >= n // 4 and clocks[-1] == t_last
    assert set(clocks) <= set(stamps) and clocks == sorted(set(clocks))
    # The follower's 1 s timer ran in sim time: at most one tick per sim second (12.25 s here),
    # each on a sample's stamp.
    assert 1 <= len(ticks) <= 13 and all(t % 250_000_000 == 0 for t in ticks)


def test_two_lockstep_rigs_in_one_domain_each_keep_their_own_clock(ros_context, spin, wait):
    # /clock is one topic per domain: two lockstep rigs would both drive it.  Remapped per rig
    # (-r /clock:=/<rig>/clock on each of the rig's nodes), each rig's sim-time nodes follow
    # their own simulator, here two that run 40 and 80 samples.
    rigs = {}
    for rig, n in (('rig_a', 40), ('rig_b', 80)):
        remap = ['--ros-args', '-r', f'/clock:=/{rig}/clock']
        sim = TrmsSimNode(context=ros_context, namespace=f'/{rig}', cli_args=remap,
                          parameter_overrides=[Parameter('plant', value='g1'),
                                               Parameter('mode', value='lockstep'),
                                               Parameter('lockstep_timeout', value=0.0)])
        driver = Node('driver', context=ros_context, namespace=f'/{rig}')
        pub = driver.create_publisher(Float64MultiArray, 'command', RELIABLE)
        count = []
        driver.create_subscription(
            JointState, 'state',
            lambda msg, pub=pub, count=count, n=n: (count.append(1), len(count) < n
                                                    and pub.publish(Float64MultiArray(data=[1.0, 0.0]))),
            RELIABLE)
        follower = Node('follower', context=ros_context, namespace=f'/{rig}', cli_args=remap,
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
        rigs[rig] = (sim, driver, follower, count, n)
    nodes = [node for sim, driver, follower, _, _ in rigs.values() for node in (sim, driver, follower)]
    with spin(ros_context, nodes):
        for rig, (sim, driver, follower, count, n) in rigs.items():
            t_last = (n - 1) * 250_000_000
            assert wait(lambda: follower.get_clock().now().nanoseconds == t_last, 10.0), (
                rig, follower.get_clock().now().nanoseconds, t_last, len(count))
        time.sleep(0.2)
        # and they stay apart: each follower holds its own simulator's last sample
        assert [r[2].get_clock().now().nanoseconds for r in rigs.values()] == \
            [39 * 250_000_000, 79 * 250_000_000]


def test_lockstep_publishes_the_state_again_when_no_command_comes(ros_context, spin, wait):
    # The driver "loses" the first state (no answer): after lockstep_timeout the sim publishes
    # sample 0 again, and the loop goes on from there.
    states, stats = run_lockstep(ros_context, spin, wait, 6,
                                 lambda k, msg: None if k == 0 else [1.0, 0.0],
                                 plant='g1', lockstep_timeout=0.2)
    stamps = [s[0] for s in states]
    assert stamps == [0, 0, 250_000_000, 500_000_000, 750_000_000, 1_000_000_000]
    assert states[0][1] == states[1][1] and stats['k'] == 4
    assert states[1][4] - states[0][4] >= 0.2


def test_lockstep_waits_for_lockstep_subscribers_before_sample_0(ros_context, spin, wait):
    # A recorder in another process may match the simulator after the controller: lockstep then
    # waits for it, so that it gets the record from sample 0 (at rest).
    sim = sim_node(ros_context, plant='g1', mode='lockstep', lockstep_subscribers=2)
    driver = Driver(ros_context, lambda k, msg: [1.0, 0.0] if k < 9 else None)
    with spin(ros_context, [sim, driver]):
        assert wait(driver.matched, 5.0)
        assert not wait(lambda: driver.states, 0.5), 'lockstep started with one subscriber'
        recorder = Node('recorder', context=ros_context, namespace=NS)
        stamps = []
        recorder.create_subscription(JointState, 'state', lambda m: stamps.append(
            m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), RELIABLE)
        with spin(ros_context, [recorder]):
            assert wait(lambda: len(stamps) >= 10, 10.0), stamps
    assert stamps[:10] == [k * 250_000_000 for k in range(10)]
    assert [s[0] for s in driver.states[:10]] == stamps[:10]


def test_lockstep_holds_sample_0_for_lockstep_start_hold_once_the_graph_is_connected(
        ros_context, spin, wait):
    # A reader in another process can match after the simulator sees it: the hold lets it catch up.
    sim = sim_node(ros_context, plant='g1', mode='lockstep', lockstep_start_hold=0.6)
    driver = Driver(ros_context, lambda k, msg: [1.0, 0.0] if k < 4 else None)
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: driver.matched() and sim._state_pub.get_subscription_count() > 0, 5.0)
        matched = time.monotonic()
        assert wait(lambda: len(driver.states) >= 5, 10.0), driver.states
    assert driver.states[0][4] - matched >= 0.5
    assert [s[0] for s in driver.states] == [k * 250_000_000 for k in range(5)]


def test_a_best_effort_state_subscriber_still_gets_every_lockstep_sample(
        ros_context, spin, wait):
    sim = sim_node(ros_context, plant='g2', mode='lockstep')
    driver = Driver(ros_context, lambda k, msg: [0.5, 0.5] if k < 99 else None,
                    qos=qos_profile_sensor_data)
    with spin(ros_context, [sim, driver]):
        assert wait(lambda: len(driver.states) >= 100, 10.0)
    assert [s[0] for s in driver.states] == [round(k * 1e9 / 32) for k in range(100)]


# -- start-up errors ------------------------------------------------------------------------

def test_an_unknown_plant_name_raises_with_the_valid_names(ros_context):
    with pytest.raises(UnknownPlantError, match=r"unknown plant 'nope'.*valid names: trms, "
                                                r'f1, g1, g2'):
        sim_node(ros_context, plant='nope')


@pytest.mark.parametrize('params, error, match', [
    (dict(mode='fast'), ValueError, 'mode must be one of realtime, lockstep'),
    (dict(sample_time=-0.1), InvalidParameterValueException, 'sample_time'),
    (dict(initial_state='still'), ValueError, "initial_state must be 'rest'"),
    (dict(noise__std=[0.1], noise__snr_db=20.0), ValueError, 'not both'),
    (dict(noise__std=[0.1, 0.2, 0.3]), ValueError, 'one or two values'),
    (dict(safe_input=[0.1]), ValueError, 'safe_input must be two finite values'),
    (dict(command_timeout=-1.0), InvalidParameterValueException, 'command_timeout'),
])
def test_bad_parameters_raise_at_start_up(ros_context, params, error, match):
    with pytest.raises(error, match=match):
        sim_node(ros_context, plant='g1', **params)


def test_a_malformed_yaml_plant_raises_naming_the_file_and_the_problem(ros_context, tmp_path):
    plant = tmp_path / 'broken.yaml'
    plant.write_text('elements:\n  g11: {num: [1.0], den: [1.0, 1.0]}\n  g12: 0\n')
    with pytest.raises(PlantConfigError, match=r'broken\.yaml.*missing \[.g21., .g22.\]'):
        sim_node(ros_context, plant=str(plant))


def test_main_prints_the_error_on_one_line_and_exits_nonzero():
    exe = ROOT / 'install' / 'trms_sim' / 'lib' / 'trms_sim' / 'trms_sim'
    code = 'import sys; from trms_sim.trms_sim_node import main; sys.exit(main())'
    command = [str(exe)] if exe.exists() else [sys.executable, '-c', code]
    with domain_coordinator.domain_id() as domain:
        result = subprocess.run(
            command + ['--ros-args', '-p', 'plant:=nope', '--log-level', 'fatal'],
            capture_output=True, text=True, timeout=30,
            env={**os.environ, 'ROS_DOMAIN_ID': str(domain)})
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('trms_sim: error: unknown plant')
    assert 'valid names: trms, f1, g1, g2' in lines[0]


def test_the_node_module_and_a_linear_plant_load_without_scipy():
    # The demo starts the simulator last: scipy.signal alone took 1.1 s of its 1.4 s of imports
    # (4-5 s on a loaded machine), and every lockstep run waited for it before sample 0.
    code = ('import sys; import trms_sim.trms_sim_node; from trms_sim.plants import make_plant; '
            "plant = make_plant('or3', None); plant.step((0.0, 0.0, 0.0)); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'sympy', 'pandas'}))")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == '[]'


# -- shipped parameter files ----------------------------------------------------------------

def test_the_g1_parameter_file_configures_the_node_in_a_namespace(ros_context):
    sim = TrmsSimNode(context=ros_context, namespace=NS, cli_args=[
        '--ros-args', '--params-file', str(CONFIG / 'trms_sim_g1.yaml')])
    try:
        assert sim.get_parameter('plant').value == 'g1'
        assert sim.get_parameter('mode').value == 'lockstep'
        assert sim.sample_time == 0.25 and sim.plant.output_names == ('y1', 'y2')
    finally:
        sim.destroy_node()


# -- the TRMS through the node --------------------------------------------------------------

trms = pytest.mark.skipif(not HAVE_TRMS, reason='trms_sim/trms.py (the TRMS plant) not there')


@trms
def test_trms_rests_at_the_gravity_pitch_with_zero_input(ros_context, spin, wait):
    states, stats = run_lockstep(ros_context, spin, wait, 100, constant([0.0, 0.0]),
                                 plant='trms')
    rest = math.atan(0.15032 / -0.25254)  # atan(Gy/Gz), about -0.537 rad
    assert states[0][3] == ['pitch', 'yaw'] and len(states[0][2]) == 2
    pitch = np.array([s[1][0] for s in states])
    np.testing.assert_allclose(pitch, rest, atol=1e-3)
    assert rest == pytest.approx(-0.537, abs=1e-3)


@trms
def test_trms_main_voltage_lifts_the_pitch_and_turns_the_yaw(ros_context, spin, wait):
    n = round(3.0 / make_plant('trms').sample_time)  # 3 s of sim time
    states, stats = run_lockstep(ros_context, spin, wait, n, constant([1.0, 0.0]),
                                 plant='trms', timeout=30.0)
    pitch = np.array([s[1][0] for s in states])
    yaw = np.array([s[1][1] for s in states])
    assert pitch[-1] > pitch[0] + 0.05, 'the main rotor did not lift the pitch'
    assert abs(yaw[-1] - yaw[0]) > 1e-3, 'the main rotor did not couple into yaw'
    assert stats['saturated'] == 0


@trms
def test_trms_commands_beyond_the_voltage_limits_are_saturated(ros_context, spin, wait):
    states, stats = run_lockstep(ros_context, spin, wait, 20, constant([4.0, -3.0]),
                                 plant='trms')
    assert stats['saturated'] == 19


@trms
def test_trms_saturates_a_command_of_1e308_and_its_states_stay_finite(ros_context, spin, wait):
    def policy(k, msg):
        return [1e308, -1e308] if k == 10 else [1.0, 0.0]

    n = 60
    states, stats = run_lockstep(ros_context, spin, wait, n, policy, plant='trms')
    plant = make_plant('trms')
    expected = [plant.output().tolist()]
    for k in range(n - 1):
        expected.append(plant.step([2.5, -2.5] if k == 10 else [1.0, 0.0]).tolist())
    assert [list(s[1]) for s in states] == expected
    assert stats['saturated'] == 1 and stats['rejected'] == 0 and not stats['stopped']


@trms
def test_trms_starts_from_a_given_initial_state(ros_context, spin, wait):
    states, stats = run_lockstep(ros_context, spin, wait, 5, constant([0.0, 0.0]),
                                 plant='trms', initial_state=[0.1, 0.0, 0.2, 0.5, 0.0, 0.0])
    assert states[0][1] == (0.1, 0.2) and states[0][2] == (0.0, 0.5)
    assert states[1][1][1] > 0.2  # the yaw rate carries it on
