"""The shipped TRMS preset on the nonlinear TRMS model (trms_sim.trms, ROS-free).

The preset's settings and the reasons for each change from the paper are in
relay_pid.presets.PRESETS['TRMS'] and config/trms.yaml; these tests hold the preset to what that
text claims: the record starts at rest, the loops settle before t0, the relays then give two
sustained oscillations with distinct periods, and no input sits at its +-2.5 V limit.  The last
tests check the two reasons that forced the changes (the paper's settings fail on this model).
"""

import numpy as np
import pytest

from relay_pid.experiment import run_relay_experiment
from relay_pid.presets import PRESETS, get_preset, make_controller, relays_in
from relay_pid.relay_analysis import oscillation_metrics

trms = pytest.importorskip('trms_sim.trms')

LIMIT = 2.5
REST_PITCH = -0.5369065658283427     # atan(Gy/Gz) of the model
PAPER_PID1 = {'kp': 3.0, 'ki': 8.0, 'kd': 10.0}
PAPER_PID2 = {'kp': 2.0, 'ki': 0.5, 'kd': 5.0}


def run(preset):
    plant = trms.TrmsPlant(sample_time=preset['sample_time'])
    rec = run_relay_experiment(plant, make_controller(preset), preset['duration'], preset['t0'])
    return rec, plant


def at_limit(u):
    """Number of samples at (or beyond) the input limit."""
    return int(np.count_nonzero(np.abs(u) >= LIMIT - 1e-9))


@pytest.fixture(scope='module')
def shipped():
    preset = PRESETS['TRMS']
    rec, plant = run(preset)
    return preset, rec, plant


def test_trms_preset_has_the_keys_of_the_others():
    p, g1 = PRESETS['TRMS'], PRESETS['G1']
    assert set(p) == set(g1)
    assert set(p['setpoint']) == set(g1['setpoint']) and set(p['relay']) == set(g1['relay'])
    assert p['duration'] == relays_in(p) + p['window']
    # the probe steps are the experiment's own: at its start and 35 s later, the relays 70 s on
    assert p['experiment_steps'] == ((0.0, 0.05), (35.0, 0.1)) and p['relay']['delay'] == (70.0, 70.0)
    assert p['setpoint']['probe_size'] == (0.0, 0.0)
    assert p['sample_time'] == trms.DEFAULT_SAMPLE_TIME
    assert p['u_limits'] == ((-LIMIT, LIMIT), (-LIMIT, LIMIT))
    # PID2 is the paper's; both loops filter the derivative with N = 100
    assert {k: p['gains'][1][k] for k in PAPER_PID2} == PAPER_PID2
    assert [g['n'] for g in p['gains']] == [100.0, 100.0]
    assert p['relay']['height'][0] != p['relay']['height'][1]
    # the yaw step comes after the pitch step
    assert p['setpoint']['step_delay'][1] > p['setpoint']['step_delay'][0] == 0.0


def test_trms_record_starts_at_rest_and_settles_before_t0(shipped):
    preset, rec, plant = shipped
    sp = preset['setpoint']
    assert sp['before'] == pytest.approx((REST_PITCH, 0.0), abs=1e-6)
    assert rec.y1[0] == pytest.approx(REST_PITCH, abs=1e-12) and rec.y2[0] == 0.0
    before_step = rec.t < sp['step_time']
    assert np.max(np.abs(rec.u1[before_step])) < 1e-4
    assert np.max(np.abs(rec.u2[before_step])) < 1e-4
    assert np.max(np.abs(rec.y1[before_step] - REST_PITCH)) < 1e-6
    # the two steps, staggered
    k = np.flatnonzero(np.diff(rec.r2))[0] + 1
    assert rec.t[k] == pytest.approx(sp['step_time'] + sp['step_delay'][1])
    # settled after the probe steps: both errors within 0.005 rad for the 8 s before t0
    # (measured 4e-5 and 8e-4 rad)
    t0 = relays_in(preset)
    late = (rec.t >= t0 - 8.0) & (rec.t < t0)
    assert np.max(np.abs((rec.r1 - rec.y1)[late])) < 0.005
    assert np.max(np.abs((rec.r2 - rec.y2)[late])) < 0.005
    # the experiment's probe steps, at its start and 35 s later
    assert rec.r1[rec.t < preset['t0']].max() == pytest.approx(sp['after'][0])
    assert rec.r1[late] == pytest.approx(sp['after'][0] + 0.05)
    assert rec.r2[(rec.t > preset['t0'] + 35.0)][0] == pytest.approx(sp['after'][1] + 0.1)
    # no input at its limit on the way
    pre = rec.t < t0
    assert at_limit(rec.u1[pre]) == 0 and at_limit(rec.u2[pre]) == 0


def test_trms_relays_sustain_two_distinct_oscillations_without_saturation(shipped):
    preset, rec, plant = shipped
    assert rec.t0 == relays_in(preset) == 130.0
    win = rec.experiment_window(preset['window'])
    assert len(win) == 5000 and win.relay.all()
    # no sample at a limit over the whole record, and the plant never clipped an input
    assert at_limit(rec.u1) == 0 and at_limit(rec.u2) == 0
    assert plant.saturation_counts == (0, 0)
    # small swings around the operating point (u1 1.362 V, u2 0.720 V): u1 in [1.38, 1.60] V,
    # u2 in [0.61, 0.95] V measured
    assert 1.3 < win.u1.min() and win.u1.max() < 1.7 and 0.5 < win.u2.min() and win.u2.max() < 1.05
    late = win.segment(rec.t0 + 8.0)
    m1 = oscillation_metrics(late.t, late.r1 - late.y1, center=0.0)
    m2 = oscillation_metrics(late.t, late.r2 - late.y2, center=0.0)
    # measured: 1.99 s (spread 19 %: the pitch beats with the yaw swing) and 2.34 s (4 %)
    assert m1.n_cycles >= 18 and m2.n_cycles >= 15
    assert 1.8 < m1.period < 2.2 and m1.period_spread < 0.25
    assert 2.2 < m2.period < 2.5 and m2.period_spread < 0.1
    assert m2.period / m1.period > 1.1            # not locked to one frequency
    # around the setpoints, amplitudes about 0.0047 and 0.0073 rad
    assert 0.003 < m1.amplitude < 0.008 and 0.005 < m2.amplitude < 0.01
    for r, y in ((late.r1, late.y1), (late.r2, late.y2)):
        assert abs(np.mean(r - y)) < 0.001
    # sustained: the last cycles swing as much as the first ones
    for m in (m1, m2):
        first, last = np.mean(m.amplitudes[:5]), np.mean(m.amplitudes[-5:])
        assert 0.7 < last / first < 1.4, (first, last)
    du = np.vstack([win.u1 - win.u1.mean(), win.u2 - win.u2.mean()])
    assert abs(np.corrcoef(du)[0, 1]) < 0.1        # measured 0.089


def test_equal_relays_lock_the_trms_loops_to_one_period():
    # why the shipped heights differ: with 0.02 V on both the loops share one period (1.80 s)
    preset = get_preset('TRMS', relay={'height': (0.02, 0.02)})
    rec, _ = run(preset)
    late = rec.segment(relays_in(preset) + 8.0)
    m1 = oscillation_metrics(late.t, late.r1 - late.y1, center=0.0)
    m2 = oscillation_metrics(late.t, late.r2 - late.y2, center=0.0)
    assert abs(m2.period / m1.period - 1.0) < 0.02


def test_paper_pids_with_the_default_derivative_filter_are_unstable_on_the_trms():
    preset = get_preset('TRMS', gains=({**PAPER_PID1, 'n': 10.0}, {**PAPER_PID2, 'n': 10.0}),
                        setpoint={'after': (0.4, 0.5)})
    rec, _ = run(preset)
    late = (rec.t >= 30.0) & (rec.t < preset['t0'])       # the experiment not started yet
    assert np.ptp(rec.y1[late]) > 1.0                      # measured 2.7 rad
    assert at_limit(rec.u1[late]) > 0.3 * np.count_nonzero(late)


def test_paper_pitch_setpoint_leaves_the_relay_no_room():
    # pitch 0.4 rad at yaw 0.5 rad takes 2.495 V of 2.5 V: with the relays in, u1 sits at the
    # limit and the pitch stays below its setpoint (it never crosses it)
    preset = get_preset('TRMS', gains=({**PAPER_PID1, 'n': 100.0}, {**PAPER_PID2, 'n': 100.0}),
                        setpoint={'after': (0.4, 0.5)}, experiment_steps=((0.0, 0.0), (0.0, 0.0)),
                        relay={'height': (0.1, 0.2)})
    rec, _ = run(preset)
    steady = (rec.t >= relays_in(preset) - 5.0) & (rec.t < relays_in(preset))
    assert np.mean(rec.u1[steady]) == pytest.approx(2.495, abs=0.002)
    win = rec.experiment_window(preset['window'])
    assert at_limit(win.u1) > 0.5 * len(win)               # measured 71 %
    with pytest.raises(ValueError, match='upward crossing'):
        oscillation_metrics(win.t[800:], (win.r1 - win.y1)[800:], center=0.0)
