"""PID tuning of n loops: Ms with the other loops closed, GN stability, the n-loop closed loop, BLT, the design."""

import math

from fracid_ros.core import closed_loop
from fracid_ros.core import robustness as rb
from fracid_ros.core import tuning
from fracid_ros.core.models import FractionalModel
import numpy as np
import pytest
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import relay_pid_controller
from relay_pid.experiment import run_loops
from relay_pid.presets import get_preset
from relay_pid.presets import make_controller
from relay_pid.relay_analysis import oscillation_metrics
from relay_pid.relay_analysis import ultimate_from_relay
from trms_sim.linear import make_plant
from trms_sim.linear import plant_spec

H = 0.25
ZERO = FractionalModel.single_pole(0.0, 1.0, 1.0, 1.0)


def as_models(name):
    """The plant's exact elements as FractionalModel (same coefficients, orders and delays)."""
    return {f'g{i + 1}{j + 1}': FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients, e.den_orders,
                                                e.delay)
            for i, row in enumerate(plant_spec(name).elements) for j, e in enumerate(row)}


def diagonal(*elements):
    """The n x n plant with these diagonal elements and zero coupling."""
    n = len(elements)
    return {f'g{i + 1}{j + 1}': elements[i] if i == j else ZERO for i in range(n) for j in range(n)}


@pytest.fixture(scope='module')
def column():
    """The Ogunnaike-Ray column's true elements, its OR3 loops and their BLT PIs (sampled)."""
    models = as_models('or3')
    loops = tuning.LoopSettings.from_preset(get_preset('OR3'))
    return models, loops, tuning.blt(models, loops)


# ---------------------------------------------------------------------------------- settings

def test_loop_settings_of_n_loops_default_to_n_of_each_and_check_their_counts():
    pids = tuple(tuning.PidSettings(1.0 + i, 0.1) for i in range(3))
    loops = tuning.LoopSettings(H, pids)
    assert loops.n == 3 and loops.pairing == ((0, 0), (1, 1), (2, 2))
    assert loops.u_limits == ((-math.inf, math.inf),) * 3 and loops.u_operating == (0.0, 0.0, 0.0)
    assert loops.deviation_limits.shape == (3, 2) and not loops.limited
    one = tuning.LoopSettings(H, pids[:1])
    assert one.pairing == ((0, 0),) and one.u_operating == (0.0,)
    two = tuning.LoopSettings(H, pids[:2])
    assert two.pairing == ((0, 0), (1, 1)) and two.u_limits == ((-math.inf, math.inf),) * 2
    assert tuning.LoopSettings.from_preset(get_preset('OR3')).n == 3


@pytest.mark.parametrize('kwargs, match', [
    ({'pids': ()}, '1 to 9 loops'),
    ({'pids': (tuning.PidSettings(1.0),) * 10}, '1 to 9 loops'),
    ({'pairing': ((0, 0), (1, 1))}, r'pairing must use each output and each input 0 \.\. 2 once'),
    ({'pairing': ((0, 0), (1, 1), (1, 2))}, 'pairing must use each output'),
    ({'u_limits': ((0.0, 1.0),) * 2}, 'u_limits must be 3'),
    ({'u_limits': ((0.0, 1.0), (2.0, 1.0), (None, None))}, 'low < high'),
    ({'u_operating': (0.0, 0.0)}, 'u_operating needs 3 values'),
])
def test_bad_settings_of_three_loops_are_refused_naming_the_count(kwargs, match):
    args = {'pids': (tuning.PidSettings(1.0),) * 3, **kwargs}
    with pytest.raises(ValueError, match=match):
        tuning.LoopSettings(H, **args)


def test_a_step_sequence_of_n_loops_steps_each_loop_in_turn():
    steps = tuning.StepSequence((1.0, -0.5, 2.0), 10.0)
    assert steps.indices(H) == (1, 41, 81, 121)
    r = steps.setpoints(H)
    assert r.shape == (3, 121)
    for i, (k, a) in enumerate(zip((1, 41, 81), (1.0, -0.5, 2.0))):
        assert not np.any(r[i, :k]) and np.all(r[i, k:] == a)
    with pytest.raises(ValueError, match='one non-zero value per loop'):
        tuning.StepSequence((1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match='one non-zero value per loop'):
        tuning.StepSequence((1.0,) * 10)


def test_models_of_another_size_than_the_loops_are_refused(column):
    models, loops, _ = column
    with pytest.raises(ValueError, match='3 x 3 plant, the loops are 2'):
        tuning.robustness(models, tuning.LoopSettings(H, loops.pids[:2]))
    partial = {k: v for k, v in models.items() if k != 'g32'}
    with pytest.raises(ValueError, match="the 9 elements g11 .. g33; 'g32' is missing"):
        tuning.robustness(partial, loops)
    with pytest.raises(ValueError, match='ms_max needs one value or 3'):
        tuning.DesignOptions(ms_max=(1.5, 1.6)).loop_ms_limits(3)


# ---------------------------------------------------------------------------------- a diagonal plant

def test_a_diagonal_plant_is_n_independent_loops_in_ms_stability_and_iae():
    # Three decoupled lags under PI: each loop's Ms, stability and IAE those of the loop alone.
    lags = [FractionalModel.single_pole(k, t, 1.0, 1.0, delay=d) for k, t, d in
            ((1.5, 4.0, 0.5), (-0.8, 9.0, 1.0), (2.0, 2.0, 0.25))]
    pids = (tuning.PidSettings(0.8, 0.2), tuning.PidSettings(-1.0, -0.1, -0.5), tuning.PidSettings(0.3, 0.15))
    loops = tuning.LoopSettings(H, pids)
    models = diagonal(*lags)
    steps = tuning.StepSequence((1.0, 0.5, -1.0), 40.0)
    ev = tuning.evaluate(models, loops, options=tuning.DesignOptions(steps=steps))
    assert ev.robustness.stable and ev.robustness.unstable_poles == 0
    k = steps.indices(H)
    for i in range(3):
        alone = tuning.LoopSettings(H, (pids[i],))
        # the loop's own step comes i segments later: alone it needs i segments fewer after it
        own = tuning.StepSequence((steps.amplitudes[i],), steps.segment * (3 - i), lead=k[i] * H)
        single = tuning.evaluate({'g11': lags[i]}, alone, options=tuning.DesignOptions(steps=own))
        assert single.robustness.stable
        assert ev.robustness.ms[i] == pytest.approx(single.robustness.ms[0], rel=1e-9)
        assert ev.performance.iae[i] == pytest.approx(single.performance.iae[0], rel=1e-9)
        assert ev.performance.overshoot[i] == pytest.approx(single.performance.overshoot[0], abs=1e-6)


@pytest.mark.parametrize('k', [0.3, 1.0, 2.5])
def test_ms_of_an_integral_loop_among_three_is_the_closed_form(k):
    # L = k / (s (s + 1)) in loop 2 of a diagonal 3 x 3 plant: |S|^2 = x (1 + x) / ((k - x)^2 + x), x = w^2.
    x = (k + math.sqrt(k * k + 2 * k)) / 2
    exact = math.sqrt(x * (1 + x) / ((k - x) ** 2 + x))
    lag = FractionalModel.single_pole(1.0, 1.0, 1.0, 1.0)
    loops = tuning.LoopSettings(H, (tuning.PidSettings(0.0, 0.5), tuning.PidSettings(0.0, k),
                                    tuning.PidSettings(0.0, 0.2)))
    rob = tuning.robustness(diagonal(lag, lag, lag), loops, continuous=True)
    assert rob.ms[1] == pytest.approx(exact, rel=1e-8)
    assert rob.w_peak[1] == pytest.approx(math.sqrt(x), rel=1e-4)
    assert rob.stable and rob.unstable_poles == 0


def test_iae_of_proportional_loops_on_decoupled_lags_is_the_geometric_sum():
    # y_(k+1) = a y_k + (1 - a) u_k exactly (ZOH), u_k = kp e_k: e_k = e_inf + (r - e_inf) lam^k.
    tau, kp = 5.0, 2.0
    lag = FractionalModel.single_pole(1.0, tau, 1.0, 1.0)
    loops = tuning.LoopSettings(H, (tuning.PidSettings(kp),) * 4)
    steps = tuning.StepSequence((1.0, 0.5, -0.25, 2.0), 20.0)
    r = steps.setpoints(H)
    plant = tuning.SampledPlant.from_models(diagonal(*[lag] * 4), H, r.shape[1])
    perf = tuning.performance(tuning.simulate_loops(plant, loops, r), steps, loops)
    a = math.exp(-H / tau)
    lam = a - (1 - a) * kp
    *ks, n = steps.indices(H)
    for i, (amp, k) in enumerate(zip(steps.amplitudes, ks)):
        count = n - k
        e_inf = amp / (1 + kp)
        iae = H * (count * abs(e_inf) + abs(amp - e_inf) * (1 - lam ** count) / (1 - lam))
        assert perf.iae[i] == pytest.approx(iae, rel=1e-6)
    # the last loop rests while the others step: no interaction in a decoupled plant
    assert perf.interaction[3] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------- two loops, general path

def test_two_loops_through_the_general_path_are_the_tito_closed_forms():
    models = as_models('G1')
    pids = (tuning.PidSettings(-0.09, -0.017, -0.15, b=0.7), tuning.PidSettings(0.5, 0.06, 0.25, c=0.5))
    loops = tuning.LoopSettings(H, pids, pairing=((1, 1), (0, 0)))
    data = tuning.FrequencyData.build(models, loops.pairing, H)
    # sensitivities and the return difference
    c = [tuning.pid_frequency_response(p, data.w, H)[None] for p in pids]
    s1, s2, det = rb._sensitivities(data.g, *c)
    s, det_n = rb.loop_sensitivities(data.g, np.stack(c))
    np.testing.assert_allclose(s, np.stack([s1, s2]), rtol=1e-10)
    np.testing.assert_allclose(det_n, det, rtol=1e-12)
    np.testing.assert_allclose(rb.return_difference(data.g, np.stack(c)), det, rtol=1e-12)
    # Ms, their peaks, stability
    two = rb._robustness_two(models, loops, data, True, H)
    general = rb._robustness_n(models, loops, data, True, H)
    assert general.ms == pytest.approx(two.ms, rel=1e-9)
    assert general.w_peak == pytest.approx(two.w_peak, rel=1e-5)
    assert (general.stable, general.unstable_poles) == (two.stable, two.unstable_poles) == (True, 0)
    assert general.ms_mimo == two.ms_mimo
    # the closed loop: the n x n solve per frequency and the matrix Newton series
    r = tuning.StepSequence((1.0, -0.5), 60.0).setpoints(H)
    plant = tuning.SampledPlant.from_models(models, H, r.shape[1])
    solver = closed_loop._LoopSolver(plant.loop_order(loops.pairing)[:, :, :r.shape[1]], loops, r)
    g = closed_loop._gain_arrays([[p] for p in pids], H)
    u2, y2 = solver.linear(g)
    un, yn = solver.linear_n(g)
    np.testing.assert_allclose(un, u2, atol=1e-11)
    np.testing.assert_allclose(yn, y2, atol=1e-11)
    cy, cr = closed_loop._series_controllers(g, H, r.shape[1])
    p = solver.p[:, :, :r.shape[1]]
    us, ys = closed_loop._linear_solve(p, cy, cr, np.broadcast_to(r, (1, 2, r.shape[1])))
    un, yn = closed_loop._linear_solve_n(p, cy, cr, np.broadcast_to(r, (1, 2, r.shape[1])))
    np.testing.assert_allclose(un, us, atol=1e-10)
    np.testing.assert_allclose(yn, ys, atol=1e-10)


# ---------------------------------------------------------------------------------- the 3 x 3 closed loop

def test_the_series_and_linear_solves_of_three_loops_equal_the_stepwise_one(column):
    models, loops, ref = column
    pids = (ref.pids[0].with_gains(1.2, 0.1, 0.6), ref.pids[1], ref.pids[2].with_gains(2.0, 0.3, 0.5))
    lp = loops.with_pids(pids)
    r = tuning.StepSequence((1.0, 0.5, -1.0), 40.0).setpoints(H)
    plant = tuning.SampledPlant.from_models(models, H, r.shape[1])
    step = tuning.simulate_loops(plant, lp, r, method='stepwise')
    assert np.max(np.abs(step.y)) > 1.0                          # the loops do move
    for method in ('series', 'linear', 'auto'):
        other = tuning.simulate_loops(plant, lp, r, method=method)
        np.testing.assert_allclose(other.y, step.y, atol=1e-9)
        np.testing.assert_allclose(other.u, step.u, atol=1e-9)


def test_closed_loop_of_three_loops_on_the_kernels_is_relay_pid_on_the_column(column):
    # The column under relay_pid's n-loop controller (trms_sim.linear, ZOH-exact), loop 1's input
    # limited so that it saturates on its step; the pairing permuted in the inputs' order.
    models, _, ref = column
    pids = ref.pids
    loops = tuning.LoopSettings(H, pids, u_limits=((-0.6, 0.6), (None, None), (None, None)))
    steps = tuning.StepSequence((1.0, 0.5, 1.0), 30.0)
    r = steps.setpoints(H)
    plant = tuning.SampledPlant.from_models(models, H, r.shape[1])
    ours = tuning.simulate_loops(plant, loops, r)
    assert ours.stepwise.all()
    *ks, n = steps.indices(H)
    target = np.array(steps.amplitudes)
    times = (np.array(ks) - 0.5) * H

    def setpoints(t):
        return np.where(t >= times, target, 0.0)
    ctl = relay_pid_controller([PidController(PidGains(**p.as_dict()), H, u_min=lo, u_max=hi)
                                for p, (lo, hi) in zip(pids, loops.u_limits)], [Relay(1.0)] * 3,
                               setpoints=setpoints)
    rec = run_loops(make_plant('or3', H), ctl, n * H, None)
    # Relative to the signals' size (u3 reaches tens: g31 and g32 are large).  The kernels' pulses
    # are within about 1e-4 of each pulse's peak here (the dead times 2.6, 9.2, 9.4 and 1.2 are not
    # whole samples, and the step responses are interpolated between blocks of h/8), so the loops
    # agree to a few 1e-5, not to the 1e-5 absolute of G1's whole-sample delays.
    assert np.max(np.abs(ours.y - rec.y.T)) < 5e-5 * np.max(np.abs(rec.y))
    assert np.max(np.abs(ours.u - rec.u.T)) < 5e-5 * np.max(np.abs(rec.u))
    assert np.max(np.abs(rec.u[:, 0])) == pytest.approx(0.6)


# ---------------------------------------------------------------------------------- stability

def _cubic(gain):
    """gain / (s + 1)^3: phase -180 deg at w = sqrt(3), |.| = gain / 8 there."""
    return FractionalModel((gain,), (0.0,), (1.0, 3.0, 3.0, 1.0), (3.0, 2.0, 1.0, 0.0))


@pytest.mark.parametrize('factor, stable', [(0.97, True), (1.03, False)])
def test_gn_stability_flips_at_the_analytic_gain_margin_of_a_coupled_plant(factor, stable):
    # G = g(s) M, C = k I: det(I + k g M) = prod over the eigenvalues l of M of (1 + k l g), so the
    # loops are stable iff k l_max < 8 (g = 1 / (s + 1)^3); l_max = 1 + sqrt(1/2) here.
    m = np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.5], [0.0, 0.5, 1.0]])
    k_u = 8.0 / (1.0 + math.sqrt(0.5))
    models = {f'g{i + 1}{j + 1}': _cubic(m[i, j]) if m[i, j] else ZERO for i in range(3) for j in range(3)}
    loops = tuning.LoopSettings(H, (tuning.PidSettings(factor * k_u),) * 3)
    rob = tuning.robustness(models, loops, continuous=True)
    assert rob.stable is stable
    assert rob.unstable_poles == (0 if stable else 2)            # a complex pair crosses
    if stable:
        assert all(math.isfinite(v) and v > 1.0 for v in rob.ms)


def test_gn_stability_of_one_loop_is_the_nyquist_criterion():
    loops = tuning.LoopSettings(H, (tuning.PidSettings(7.5),))
    assert tuning.robustness({'g11': _cubic(1.0)}, loops, continuous=True).stable
    loops = tuning.LoopSettings(H, (tuning.PidSettings(8.5),))
    rob = tuning.robustness({'g11': _cubic(1.0)}, loops, continuous=True)
    assert not rob.stable and rob.unstable_poles == 2


# ---------------------------------------------------------------------------------- BLT

def test_blt_of_three_loops_meets_six_db_and_luybens_published_column_settings():
    # Luyben (1986), Ogunnaike-Ray column, continuous PI: F = 2.15, Kc = 1.51, -0.295, 2.63,
    # tau_I = 16.4, 18.0, 6.61 min (three digits published).
    models = as_models('or3')
    loops = tuning.LoopSettings.from_preset(get_preset('OR3'))
    res = tuning.blt(models, loops, continuous=True)
    assert res.lcm == pytest.approx(6.0, abs=1e-6)
    assert res.detuning == pytest.approx(2.15, abs=0.02)
    assert [p.kp for p in res.pids] == pytest.approx([1.51, -0.295, 2.63], rel=0.01)
    assert [p.kp / p.ki for p in res.pids] == pytest.approx([16.4, 18.0, 6.61], rel=0.01)
    sampled = tuning.blt(models, loops)
    assert sampled.lcm == pytest.approx(6.0, abs=1e-6)
    assert tuning.lcm_max(models, loops.with_pids(sampled.pids)) == pytest.approx(6.0, abs=1e-6)
    assert tuning.robustness(models, loops.with_pids(sampled.pids)).stable


def test_relay_ultimate_of_three_loops_is_relay_pid_describing_function_on_the_column_record():
    preset = get_preset('OR3')
    loops = tuning.LoopSettings.from_preset(preset)
    rec = run_loops(make_plant('or3', H), make_controller(preset), preset['duration'], preset['t0'])
    ours = tuning.relay_ultimate(rec.t, rec.y.T, rec.relay, loops, preset['relay']['height'],
                                 preset['relay']['sign'], window=preset['window'])
    win = (rec.t >= rec.t0) & (rec.t < rec.t0 + preset['window'])
    assert len(ours) == 3
    for i in range(3):
        full = oscillation_metrics(rec.t[win], rec.y[win, i])
        m = oscillation_metrics(rec.t[win], rec.y[win, i], cycles=full.n_cycles - 1)
        ku_relay, _ = ultimate_from_relay(preset['relay']['height'][i], m.amplitude, m.period)
        kp = preset['gains'][i]['kp']
        assert ours[i][0] == pytest.approx(kp + preset['relay']['sign'][i] * ku_relay, rel=1e-12)
        assert ours[i][1] == pytest.approx(m.period, rel=1e-12)
    with pytest.raises(ValueError, match='heights needs 3 values'):
        tuning.relay_ultimate(rec.t, rec.y.T, rec.relay, loops, (0.3, 0.15))


def test_measured_performance_of_three_loops_from_a_record_is_the_predicted_one(column):
    # The column under relay_pid's PI loops from rest, the step sequence stepped by output; the
    # record's figures equal the prediction on the exact elements (linear plant, no limits).
    models, loops, ref = column
    loops = loops.with_pids(ref.pids)
    steps = tuning.StepSequence((0.5, -0.25, 0.5), 40.0)
    *ks, n = steps.indices(H)
    t_step = 2.0
    times = t_step + (np.array(ks) - ks[0] - 0.5) * H
    target = np.array(steps.amplitudes)
    ctl = relay_pid_controller([PidController(PidGains(**p.as_dict()), H) for p in ref.pids], [Relay(1.0)] * 3,
                               setpoints=lambda t: np.where(t >= times, target, 0.0))
    rec = run_loops(make_plant('or3', H), ctl, t_step + n * H, None)
    measured = tuning.performance_from_record(rec.t, rec.y.T, rec.u.T, loops, steps, t_step)
    predicted = tuning.evaluate(models, loops, options=tuning.DesignOptions(steps=steps)).performance
    assert measured.iae == pytest.approx(predicted.iae, rel=1e-4)
    assert measured.u_peak == pytest.approx(predicted.u_peak, rel=1e-4)


# ---------------------------------------------------------------------------------- the design

def test_the_design_on_the_column_meets_its_ms_limit_on_every_loop_is_stable_and_beats_blt(column):
    models, loops, ref = column
    ref_eval = tuning.evaluate(models, loops, ref.pids)
    ms_max = max(ref_eval.robustness.ms)
    options = tuning.DesignOptions(ms_max=ms_max, structure='pi', maxiter=8)
    res = tuning.design(models, loops, options, reference=ref)
    assert res.ok, res.reasons
    assert res.new.robustness.stable and len(res.new.pids) == 3
    assert all(m <= ms_max for m in res.new.robustness.ms)
    assert res.new.performance.iae_total < ref_eval.performance.iae_total
    assert res.to_dict()['options']['ms_max'] == [ms_max] * 3
