"""Tests of relay_pid.experiment and relay_pid.presets with a fake FOPDT TITO plant."""

import doctest
import math

import numpy as np
import pytest

import relay_pid.experiment as experiment
import relay_pid.presets as presets
from relay_pid.control import PidController, PidGains, Relay, TitoRelayPid
from relay_pid.experiment import (ExperimentRecord, autoregressive_noise, gaussian_noise, mixed_sinusoid,
                                  run_relay_experiment, step_setpoint)
from relay_pid.presets import PRESETS, get_preset, make_controller, make_setpoint, relays_in, static_steps
from relay_pid.relay_analysis import oscillation_metrics
from relay_pid_fake_plant import FopdtTitoPlant, wood_berry

H = 0.05


def coupled_plant():
    """A moderately coupled, stable FOPDT TITO plant (positive diagonal gains)."""
    return FopdtTitoPlant([[1.0, 0.3], [0.2, 0.8]], [[2.0, 3.0], [2.5, 1.5]],
                          [[0.5, 1.0], [0.8, 0.4]], H)


def pi_controller(d=(0.1, 0.2), setpoints=None, **kwargs):
    pids = [PidController(PidGains(1.0, 0.5), H), PidController(PidGains(1.2, 0.6), H)]
    if setpoints is None:
        setpoints = step_setpoint(5.0, 0.0, (1.0, 0.5))
    return TitoRelayPid(pids, [Relay(d[0]), Relay(d[1])], setpoints, **kwargs)


def test_doctests():
    for module in (experiment, presets):
        result = doctest.testmod(module)
        assert result.attempted >= 1 and result.failed == 0


def test_fake_plant_step_response_is_exact_fopdt():
    plant = FopdtTitoPlant([[2.0, 0.0], [0.0, 1.0]], [[1.0, 1.0], [1.0, 1.0]],
                           [[0.5, 0.0], [0.0, 0.0]], 0.1)
    ys = [plant.output()[0]]
    for _ in range(30):
        ys.append(plant.step([1.0, 0.0])[0])
    t = np.arange(31) * 0.1
    expected = np.where(t > 0.5, 2.0 * (1.0 - np.exp(-(t - 0.5))), 0.0)
    assert ys == pytest.approx(expected, abs=1e-12)
    assert plant.time == pytest.approx(3.0)


# --------------------------------------------------------------------------- #
# Runner
# --------------------------------------------------------------------------- #
def test_runner_tracks_setpoints_without_relay():
    plant = coupled_plant()
    rec = run_relay_experiment(plant, pi_controller(), 60.0, None)
    assert len(rec) == 1200 and rec.t0 is None and not rec.relay.any()
    assert rec.sample_time == pytest.approx(H)
    assert rec.t[0] == 0.0 and rec.t[-1] == pytest.approx(60.0 - H)
    late = rec.t > 40.0
    assert np.max(np.abs(rec.r1[late] - rec.y1[late])) < 1e-4
    assert np.max(np.abs(rec.r2[late] - rec.y2[late])) < 1e-4
    # at rest before the step
    assert np.all(rec.y1[rec.t <= 5.0] == 0.0) and np.all(rec.u1[rec.t < 5.0] == 0.0)


def test_runner_record_rows_pair_input_with_measured_output():
    plant = coupled_plant()
    rec = run_relay_experiment(plant, pi_controller(), 10.0, 3.0)
    # replay: feeding the recorded inputs reproduces the recorded outputs
    plant.reset()
    for k in range(len(rec)):
        assert plant.time == pytest.approx(rec.t[k])
        assert plant.output() == pytest.approx([rec.y1[k], rec.y2[k]], abs=1e-14)
        plant.step([rec.u1[k], rec.u2[k]])
    arr = rec.as_array()
    assert arr.shape == (6, len(rec))
    assert np.array_equal(arr[0], rec.t) and np.array_equal(arr[2], rec.u2)
    assert np.array_equal(arr[3], rec.y1) and np.array_equal(arr[5], rec.relay)


def test_runner_switches_relay_at_first_sample_at_or_after_t0():
    rec = run_relay_experiment(coupled_plant(), pi_controller(), 20.0, 7.01)
    first = rec.t[np.argmax(rec.relay == 1)]
    assert first == pytest.approx(7.05)
    assert rec.t0 == first
    assert np.all(rec.relay[rec.t < 7.05 - 1e-9] == 0) and np.all(rec.relay[rec.t >= 7.05] == 1)
    # before t0 the record is the relay-free run
    ref = run_relay_experiment(coupled_plant(), pi_controller(), 20.0, None)
    before = rec.t < 7.05
    assert np.array_equal(rec.u1[before], ref.u1[before])
    assert not np.array_equal(rec.u1[~before], ref.u1[~before])


def test_runner_produces_sustained_oscillation():
    rec = run_relay_experiment(coupled_plant(), pi_controller(d=(0.1, 0.2)), 150.0, 50.0)
    after = rec.t >= 80.0
    for r, y in ((rec.r1, rec.y1), (rec.r2, rec.y2)):
        m = oscillation_metrics(rec.t[after], (r - y)[after], cycles=5)
        assert m.n_cycles == 5
        assert m.period_spread < 1e-3           # period stable over the last cycles
        assert np.ptp(m.amplitudes) / m.amplitude < 1e-3
        assert 0.5 < m.period < 5.0 and m.amplitude > 5e-3
        # oscillation around the setpoint (PI: no offset)
        assert abs(m.offset) < 0.1 * m.amplitude


def test_runner_per_loop_delay_and_noise_on_measurement_only():
    c = pi_controller(relay_delays=(0.0, 2.0))
    rec = run_relay_experiment(coupled_plant(), c, 20.0, 5.0)
    assert rec.t0 == pytest.approx(5.0)
    assert c.relay_start_times == pytest.approx((5.0, 7.0))

    plant = coupled_plant()
    rec = run_relay_experiment(plant, pi_controller(), 60.0, None,
                               noise=lambda t, y: y + np.array([0.1, 0.0]))
    # the controller drives the *measured* y1 to the setpoint, so the true y1 sits 0.1 lower
    assert rec.y1[-1] == pytest.approx(1.0, abs=1e-4)
    assert plant.output()[0] == pytest.approx(0.9, abs=1e-4)


def test_runner_rejects_bad_arguments():
    with pytest.raises(ValueError, match='duration must be > 0, got 0.0'):
        run_relay_experiment(coupled_plant(), pi_controller(), 0.0, None)
    with pytest.raises(ValueError, match='shorter than one sample'):
        run_relay_experiment(coupled_plant(), pi_controller(), 0.01, None)


def test_gaussian_noise_is_reproducible_and_scaled():
    a, b = gaussian_noise((0.1, 0.0), seed=3), gaussian_noise((0.1, 0.0), seed=3)
    xs = np.array([a(0.0, np.zeros(2)) for _ in range(4000)])
    ys = np.array([b(0.0, np.zeros(2)) for _ in range(4000)])
    assert np.array_equal(xs, ys)
    assert np.std(xs[:, 0]) == pytest.approx(0.1, rel=0.05)
    assert np.all(xs[:, 1] == 0.0)
    with pytest.raises(ValueError, match='std must be >= 0'):
        gaussian_noise(-1.0)


def test_autoregressive_noise_has_its_pole_and_its_standard_deviation():
    noise = autoregressive_noise((0.1, 0.0), 0.9, seed=3)
    xs = np.array([noise(0.0, np.zeros(2)) for _ in range(20000)])[:, 0]
    assert np.std(xs) == pytest.approx(0.1, rel=0.1)
    # the lag-one autocorrelation of an AR(1) is its pole
    assert np.corrcoef(xs[1:], xs[:-1])[0, 1] == pytest.approx(0.9, abs=0.02)
    again = autoregressive_noise((0.1, 0.0), 0.9, seed=3)
    assert np.array_equal(np.array([again(0.0, np.zeros(2)) for _ in range(5)])[:, 0], xs[:5])
    with pytest.raises(ValueError, match='pole must be inside'):
        autoregressive_noise(0.1, 1.0)
    with pytest.raises(ValueError, match='std must be >= 0'):
        autoregressive_noise(-0.1, 0.5)


# --------------------------------------------------------------------------- #
# Record and setpoints
# --------------------------------------------------------------------------- #
def test_record_validation_and_read_only():
    t = np.arange(5) * 0.5
    z = np.zeros(5)
    rec = ExperimentRecord(t, z, z, z, z, [0, 0, 1, 1, 1], t0=1.0)
    assert rec.relay.dtype == np.int8 and np.all(np.isnan(rec.r1))
    with pytest.raises(ValueError):
        rec.t[0] = 3.0
    with pytest.raises(ValueError, match='u1 has 4 samples, t has 5'):
        ExperimentRecord(t, z[:4], z, z, z, z)
    with pytest.raises(ValueError, match='relay must hold only 0 and 1'):
        ExperimentRecord(t, z, z, z, z, z + 2)
    with pytest.raises(ValueError, match='y2 has non-finite values'):
        ExperimentRecord(t, z, z, z, np.full(5, np.nan), z)
    with pytest.raises(ValueError, match='strictly increasing'):
        ExperimentRecord(t[::-1], z, z, z, z, z)
    win = rec.experiment_window(1.0)
    assert win.t.tolist() == [1.0, 1.5] and win.t0 == 1.0
    with pytest.raises(ValueError, match='no experiment'):
        ExperimentRecord(t, z, z, z, z, z).experiment_window(1.0)


def test_step_setpoint_and_mixed_sinusoid():
    r = step_setpoint(10.0, 0.0, (1.0, 0.5))
    assert r(9.999).tolist() == [0.0, 0.0] and r(10.0).tolist() == [1.0, 0.5]
    assert r(np.array([0.0, 20.0])).shape == (2, 2)
    t = 3.7
    expected = (0.1 * math.sin(0.6283 * t) + 0.1 * math.sin(0.3141 * t)
                + 0.1 * math.sin(0.1256 * t) + 0.4,
                0.8 * math.sin(0.6283 * t) + 0.3 * math.sin(0.3141 * t)
                + 0.3 * math.sin(0.06283 * t))
    assert mixed_sinusoid(t) == pytest.approx(expected)
    assert mixed_sinusoid(np.linspace(0, 10, 7)).shape == (2, 7)
    with pytest.raises(ValueError, match='t_step must be finite'):
        step_setpoint(math.nan)


def test_mixed_sinusoid_drives_controller():
    c = pi_controller(setpoints=mixed_sinusoid)
    rec = run_relay_experiment(coupled_plant(), c, 5.0, None)
    assert rec.r1[0] == pytest.approx(0.4) and rec.r2[0] == 0.0
    assert np.allclose(np.vstack([rec.r1, rec.r2]), mixed_sinusoid(rec.t))


# --------------------------------------------------------------------------- #
# Presets
# --------------------------------------------------------------------------- #
def test_presets_hold_the_shipped_settings():
    g1, g2 = PRESETS['G1'], PRESETS['G2']
    assert g1['sample_time'] == 0.25 and g2['sample_time'] == 1 / 32
    assert [g['kp'] for g in g1['gains']] == [1.0, -0.1]
    assert [(g['kp'], g['ki']) for g in g2['gains']] == [(1.0, 0.5), (0.5, 0.5)]
    assert all(g['ki'] == 0.0 for g in g1['gains'])
    assert all(g['kd'] == 0.0 for p in (g1, g2) for g in p['gains'])
    assert g1['setpoint'] == {'kind': 'step', 'step_time': 10.0, 'step_delay': (0.0, 100.0),
                              'probe_time': (0.0, 0.0), 'probe_size': (0.0, 0.0),
                              'before': (0.0, 0.0), 'after': (1.0, 1.0)}
    assert g2['setpoint']['step_time'] == 5.0 and g2['setpoint']['after'] == (1.0, 1.0)
    assert g2['setpoint']['step_delay'] == (0.0, 55.0)
    assert g1['relay']['height'] == (0.3, 0.1) and g2['relay']['height'] == (0.1, 0.05)
    assert g1['relay']['sign'] == (1, -1)
    assert (g1['t0'], g1['window']) == (300.0, 128.0)
    assert (g2['t0'], g2['window']) == (96.0, 32.0)
    for p in (g1, g2):
        assert p['duration'] == p['t0'] + p['window'] == relays_in(p) + p['window']
        assert set(p['relay']) == {'height', 'bias', 'hysteresis', 'sign', 'delay'}
    # the TRMS experiment's probe steps are its own: at its start and 35 s later, its relays
    # 70 s after the start
    trms = PRESETS['TRMS']
    assert trms['duration'] == relays_in(trms) + trms['window'] == 180.0
    assert static_steps(trms) == [60.0, 95.0]


def test_a_probe_step_follows_the_first_step_of_its_output_only():
    r = step_setpoint((5.0, 15.0), (-0.5, 0.0), (-0.1, 0.5), probe_time=(60.0, 75.0),
                      probe_size=(0.05, 0.0))
    t = np.array([4.99, 5.0, 59.99, 60.0, 74.99, 75.0, 1e6])
    np.testing.assert_allclose(r(t), [[-0.5, -0.1, -0.1, -0.05, -0.05, -0.05, -0.05],
                                      [0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5]])
    assert r.probe_time[1] == np.inf          # a size of 0 is no probe step
    with pytest.raises(ValueError, match='probe_time .* before t_step'):
        step_setpoint(10.0, probe_time=(5.0, 20.0), probe_size=0.1)
    with pytest.raises(ValueError, match='probe_size must be finite'):
        step_setpoint(10.0, probe_time=20.0, probe_size=np.nan)


def test_get_preset_overrides_are_copies():
    p = get_preset('G1', relay={'height': (0.3, 0.1), 'delay': (0.0, 4.0)}, t0=250.0)
    assert p['relay']['height'] == (0.3, 0.1) and p['relay']['sign'] == (1, -1)
    assert p['duration'] == 250.0 + 128.0
    assert PRESETS['G1']['relay']['height'] == (0.3, 0.1) and PRESETS['G1']['t0'] == 300.0
    c = make_controller(p)
    assert c.relays[0].height == 0.3 and c.relay_delays == (0.0, 4.0)
    with pytest.raises(ValueError, match="unknown preset key 'relay.heigth'"):
        get_preset('G1', relay={'heigth': (1, 1)})
    with pytest.raises(ValueError, match="unknown preset 'G3'"):
        get_preset('G3')


def test_g2_preset_builds():
    c = make_controller('G2')
    assert c.dt == 1 / 32 and [p.gains.kp for p in c.pids] == [1.0, 0.5]
    r = make_setpoint(PRESETS['G2'])
    assert r(4.99).tolist() == [0.0, 0.0] and r(5.0).tolist() == [1.0, 0.0]
    assert r(59.99).tolist() == [1.0, 0.0] and r(60.0).tolist() == [1.0, 1.0]


def test_g1_preset_on_wood_berry():
    preset = PRESETS['G1']
    plant = wood_berry(preset['sample_time'])
    c = make_controller(preset)
    rec = run_relay_experiment(plant, c, preset['duration'], preset['t0'])
    assert len(rec) == 1712
    assert rec.t0 == 300.0 and rec.t[np.argmax(rec.relay)] == 300.0
    # P-only steady state before t0: y = (I + G(0) K)^-1 G(0) K r
    K = np.array([[12.8, -18.9], [6.6, -19.4]]) @ np.diag([1.0, -0.1])
    y_ss = np.linalg.solve(np.eye(2) + K, K @ [1.0, 1.0])
    before = (rec.t > 250.0) & (rec.t < 300.0)
    assert np.max(np.abs(rec.y1[before] - y_ss[0])) < 1e-3
    assert np.max(np.abs(rec.y2[before] - y_ss[1])) < 1e-3
    # sustained oscillation in the suggested window
    win = rec.experiment_window(preset['window'])
    assert len(win) == 512 and win.relay.all()
    # two distinct periods (unequal relay heights); loop 1 carries loop 2's slow swing through
    # g12, so its cycles vary a little
    m1 = oscillation_metrics(win.t, win.r1 - win.y1, cycles=4)
    m2 = oscillation_metrics(win.t, win.r2 - win.y2, cycles=4)
    assert 3.8 < m1.period < 4.8 and m1.period_spread < 0.1
    assert 12.0 < m2.period < 13.5 and m2.period_spread < 0.01
