"""PID tuning on the fractional models: the control law, Ms, the closed-loop simulation, BLT, the design."""

import dataclasses
import json
import math

from fracid_ros.core import tuning
from fracid_ros.core.models import FractionalModel
import numpy as np
import pytest
from relay_pid.control import PidController
from relay_pid.control import PidGains
from relay_pid.control import Relay
from relay_pid.control import TitoRelayPid
from relay_pid.experiment import run_relay_experiment
from relay_pid.experiment import step_setpoint
from relay_pid.presets import get_preset
from relay_pid.relay_analysis import oscillation_metrics
from relay_pid.relay_analysis import ultimate_from_relay
from trms_sim.linear import make_plant
from trms_sim.linear import plant_spec

H = 0.25


def as_models(name):
    """The plant's exact elements as FractionalModel (same coefficients, orders and delays)."""
    return {f'g{i + 1}{j + 1}': FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients, e.den_orders,
                                                e.delay)
            for i, row in enumerate(plant_spec(name).elements) for j, e in enumerate(row)}


def decoupled(g11, g22):
    zero = FractionalModel.single_pole(0.0, 1.0, 1.0, 1.0)
    return {'g11': g11, 'g12': zero, 'g21': zero, 'g22': g22}


def relay_pid_run(plant, loops, pids, steps):
    """The step sequence on a trms_sim plant under relay_pid's controller, in loop order."""
    h = loops.sample_time
    k1, k2, n = steps.indices(h)
    times, after = [0.0, 0.0], [0.0, 0.0]
    for i, (m, _) in enumerate(loops.pairing):
        times[m] = ((k1, k2)[i] - 0.5) * h
        after[m] = steps.amplitudes[i]
    ctl = TitoRelayPid([PidController(PidGains(**p.as_dict()), h, u_min=lo, u_max=hi, anti_windup=loops.anti_windup)
                        for p, (lo, hi) in zip(pids, loops.u_limits)], [Relay(1.0), Relay(1.0)],
                       step_setpoint(tuple(times), 0.0, tuple(after)), pairing=loops.pairing)
    rec = run_relay_experiment(plant, ctl, n * h, None)
    ys = np.array([rec.y1, rec.y2])
    us = np.array([rec.u1, rec.u2])
    return ys[[m for m, _ in loops.pairing]], us[[a for _, a in loops.pairing]]


# ---------------------------------------------------------------------------------- the law

@pytest.mark.parametrize('anti_windup', tuning.ANTI_WINDUP_MODES)
@pytest.mark.parametrize('gains', [
    {'kp': 1.3, 'ki': 0.7, 'kd': 0.4, 'b': 0.6, 'c': 0.3, 'n': 8.0},
    {'kp': -0.2, 'ki': -0.05, 'kd': 0.0},
    {'kp': 0.0, 'ki': 2.0, 'kd': 0.5, 'tf': 0.1, 'tt': 0.3},
])
def test_discrete_pid_is_relay_pid_controller_driven_by_the_same_signals(anti_windup, gains):
    rng = np.random.default_rng(7)
    h = 0.1
    ref = PidController(PidGains(**gains), h, u_min=-0.8, u_max=0.5, bias=0.1, anti_windup=anti_windup)
    ours = tuning.DiscretePid.from_settings(tuning.PidSettings(**gains), h, -0.8, 0.5, 0.1, anti_windup)
    r = np.repeat(rng.uniform(-1, 1, 20), 10)
    y = np.cumsum(rng.normal(0, 0.05, r.size))
    for k in range(r.size):
        a = ref.update(r[k], y[k])
        b = ours.update(r[k], y[k])
        assert b == pytest.approx(a, abs=1e-13), k
        if k % 3 == 0:            # a relay in parallel, as in the experiment
            offset = 0.3 * (-1) ** k
            applied = ref.saturate(ref.unsaturated + offset)
            ref.track(applied, offset)
            ours.track(applied, offset)


# ---------------------------------------------------------------------------------- robustness

@pytest.mark.parametrize('k', [0.3, 1.0, 2.5])
def test_ms_of_an_integral_loop_on_a_first_order_lag_is_the_closed_form(k):
    # L = k / (s (s + 1)): |S|^2 = x (1 + x) / ((k - x)^2 + x), x = w^2, peaks at 2x^2 - 2kx - k = 0.
    x = (k + math.sqrt(k * k + 2 * k)) / 2
    exact = math.sqrt(x * (1 + x) / ((k - x) ** 2 + x))
    lag = FractionalModel.single_pole(1.0, 1.0, 1.0, 1.0)
    loops = tuning.LoopSettings(H, (tuning.PidSettings(0.0, k), tuning.PidSettings(0.0, 0.5)))
    rob = tuning.robustness(decoupled(lag, lag), loops, continuous=True)
    assert rob.ms[0] == pytest.approx(exact, rel=1e-8)
    assert rob.w_peak[0] == pytest.approx(math.sqrt(x), rel=1e-4)
    assert rob.stable and rob.unstable_poles == 0


def test_the_sensitivity_curves_peak_at_the_robustness_ms_and_follow_the_closed_form_at_low_frequency():
    # The sampled loop of an integral controller on a lag: |S| = |1 / (1 + L)| -> w / k at low w.
    lag = FractionalModel.single_pole(1.0, 1.0, 1.0, 1.0)
    loops = tuning.LoopSettings(H, (tuning.PidSettings(0.0, 0.4), tuning.PidSettings(0.1, 0.2)))
    models = decoupled(lag, lag)
    w, s1, s2 = tuning.sensitivity_curves(models, loops)
    rob = tuning.robustness(models, loops)
    for s, ms in zip((s1, s2), rob.ms):
        assert s.shape == w.shape and np.nanmax(s) <= ms <= 1.001 * np.nanmax(s)
    low = w < 1e-3
    np.testing.assert_allclose(s1[low], w[low] / 0.4, rtol=1e-2)
    # other PIDs than the loops' own
    _, other, _ = tuning.sensitivity_curves(models, loops, (tuning.PidSettings(0.0, 0.8), loops.pids[1]))
    np.testing.assert_allclose(other[low], w[low] / 0.8, rtol=1e-2)


def exact_pulses(element, h, samples):
    t = np.arange(samples + 1) * h - element.delay
    s = np.where(t > 0, element.step_response(np.maximum(t, 0.0)), 0.0)
    return np.concatenate([[0.0], np.diff(s)[:samples - 1]])


def test_sampled_frequency_response_is_the_dtft_of_the_exact_zoh_pulse_response():
    g21 = plant_spec('G1').elements[1][0]
    p = exact_pulses(g21, H, 6000)                     # 1500 s: e^(-1500 / 10.9) is nothing
    w = np.array([1e-3, 0.05, 0.3, 1.0, 4.0, 12.0])
    dtft = np.exp(-1j * np.outer(w * H, np.arange(p.size))) @ p
    ours = tuning.sampled_frequency_response(as_models('G1')['g21'], w, H)
    assert np.max(np.abs(ours - dtft) / np.abs(dtft)) < 1e-4
    hold_only = tuning.sampled_frequency_response(as_models('G1')['g21'], w, H, aliases=0)
    assert np.abs(hold_only[-1] - dtft[-1]) / np.abs(dtft[-1]) > 0.1     # the aliases matter near Nyquist


def test_ms_of_the_sampled_loop_matches_the_exact_discrete_loop():
    models = as_models('G1')
    pids = (tuning.PidSettings(0.5, 0.06, 0.25), tuning.PidSettings(-0.09, -0.017, -0.15))
    loops = tuning.LoopSettings(H, pids)
    rob = tuning.robustness(models, loops)
    w = np.concatenate([np.linspace(0.01, 1.5, 1500), np.linspace(1.5, math.pi / H, 300)])
    e = plant_spec('G1').elements
    z = np.exp(-1j * np.outer(w * H, np.arange(2400)))        # 600 s: e^(-600 / 21) is nothing
    g = [[z @ exact_pulses(e[i][j], H, 2400) for j in range(2)] for i in range(2)]
    c = [tuning.pid_frequency_response(p, w, H) for p in pids]
    det = (1 + g[0][0] * c[0]) * (1 + g[1][1] * c[1]) - g[0][1] * g[1][0] * c[0] * c[1]
    ms = (np.max(np.abs((1 + g[1][1] * c[1]) / det)), np.max(np.abs((1 + g[0][0] * c[0]) / det)))
    np.testing.assert_allclose(rob.ms, ms, rtol=2e-3)


def test_an_unstable_pair_of_loops_is_found_unstable():
    # Kp = 1 on both G1 loops: g22 < 0, so loop 2 has positive feedback (paper-method.md, fact 7).
    loops = tuning.LoopSettings(H, (tuning.PidSettings(1.0, 0.1), tuning.PidSettings(1.0, 0.1)))
    rob = tuning.robustness(as_models('G1'), loops)
    assert not rob.stable and rob.unstable_poles >= 1
    stable = tuning.robustness(as_models('G1'), loops.with_pids(
        (tuning.PidSettings(0.375, 0.045), tuning.PidSettings(-0.075, -0.0032))))
    assert stable.stable and stable.unstable_poles == 0


# ---------------------------------------------------------------------------------- simulation

@pytest.mark.parametrize('anti_windup', tuning.ANTI_WINDUP_MODES)
def test_closed_loop_on_the_fractional_kernels_is_relay_pid_on_the_exact_plant(anti_windup):
    # True G1, PID loops, loop 1's input limited so that it saturates on its step.
    pids = (tuning.PidSettings(0.6, 0.06, 0.3), tuning.PidSettings(-0.09, -0.017, -0.15, b=0.7))
    loops = tuning.LoopSettings(H, pids, u_limits=((-0.25, 0.25), (None, None)), anti_windup=anti_windup)
    steps = tuning.StepSequence((1.0, 1.0), 100.0)
    r = steps.setpoints(H)
    plant = tuning.SampledPlant.from_models(as_models('G1'), H, r.shape[1])
    ours = tuning.simulate_loops(plant, loops, r)
    assert ours.stepwise.all()
    y, u = relay_pid_run(make_plant('g1', H), loops, pids, steps)
    assert np.max(np.abs(ours.y - y)) < 1e-5
    assert np.max(np.abs(ours.u - u)) < 1e-5
    assert np.max(np.abs(u[0])) == pytest.approx(0.25)


def test_the_linear_solves_equal_the_stepwise_one_when_no_limit_is_reached():
    pids = (tuning.PidSettings(-0.09, -0.017, -0.15, c=0.5), tuning.PidSettings(0.5, 0.06, 0.25))
    loops = tuning.LoopSettings(H, pids, pairing=((1, 1), (0, 0)))
    r = tuning.StepSequence((1.0, -0.5), 60.0).setpoints(H)
    plant = tuning.SampledPlant.from_models(as_models('G1'), H, r.shape[1])
    step = tuning.simulate_loops(plant, loops, r, method='stepwise')
    for method in ('linear', 'series', 'auto'):
        other = tuning.simulate_loops(plant, loops, r, method=method)
        np.testing.assert_allclose(other.y, step.y, atol=1e-9)
        np.testing.assert_allclose(other.u, step.u, atol=1e-9)


def test_iae_of_a_proportional_loop_on_a_lag_is_the_geometric_sum():
    # y_(k+1) = a y_k + (1 - a) u_k exactly (ZOH), u_k = kp e_k: e_k = e_inf + (r - e_inf) lam^k.
    tau, kp = 5.0, 2.0
    lag = FractionalModel.single_pole(1.0, tau, 1.0, 1.0)
    loops = tuning.LoopSettings(H, (tuning.PidSettings(kp), tuning.PidSettings(kp)))
    steps = tuning.StepSequence((1.0, 0.5), 30.0)
    r = steps.setpoints(H)
    plant = tuning.SampledPlant.from_models(decoupled(lag, lag), H, r.shape[1])
    perf = tuning.performance(tuning.simulate_loops(plant, loops, r), steps, loops)
    a = math.exp(-H / tau)
    lam = a - (1 - a) * kp
    k1, k2, n = steps.indices(H)
    for i, (amp, count) in enumerate(((1.0, n - k1), (0.5, n - k2))):
        e_inf = amp / (1 + kp)
        iae = H * (count * e_inf + (amp - e_inf) * (1 - lam ** count) / (1 - lam))
        assert perf.iae[i] == pytest.approx(iae, rel=1e-6)
        assert perf.overshoot[i] == 0.0
    zero = tuning.performance(tuning.simulate_loops(plant, loops.with_pids(
        (tuning.PidSettings(0.0), tuning.PidSettings(0.0))), r), steps, loops)
    assert zero.iae == pytest.approx((H * (n - k1), 0.5 * H * (n - k2)), rel=1e-12)


# ---------------------------------------------------------------------------------- BLT

def test_blt_on_wood_berry_gives_luybens_published_settings():
    # Luyben (1986): F = 2.55, Kc = 0.375 / -0.075, tau_I = 8.29 / 23.6 min, continuous PI.
    loops = tuning.LoopSettings(H, (tuning.PidSettings(1.0), tuning.PidSettings(-0.1)))
    res = tuning.blt(as_models('G1'), loops, continuous=True)
    assert res.detuning == pytest.approx(2.55, abs=0.01)
    assert res.lcm == pytest.approx(4.0, abs=1e-6)
    assert [p.kp for p in res.pids] == pytest.approx([0.375, -0.075], rel=0.01)
    assert [p.kp / p.ki for p in res.pids] == pytest.approx([8.29, 23.6], rel=0.005)
    assert [u[0] for u in res.ultimate] == pytest.approx([2.1, -0.42], rel=0.01)      # two digits published


def test_relay_ultimate_is_relay_pid_describing_function_on_the_shipped_g1_record(relay_record):
    preset = get_preset('G1')
    loops = tuning.LoopSettings.from_preset(preset)
    rec = relay_record('G1')
    ours = tuning.relay_ultimate(rec.t, rec.y.T, rec.relay, loops, preset['relay']['height'],
                                 preset['relay']['sign'], window=preset['window'])
    band = (0.02, 0.05)
    banded = tuning.relay_ultimate(rec.t, rec.y.T, rec.relay, loops, preset['relay']['height'],
                                   preset['relay']['sign'], window=preset['window'], deadband=band)
    win = (rec.t >= rec.t0) & (rec.t < rec.t0 + preset['window'])
    for i in range(2):
        full = oscillation_metrics(rec.t[win], rec.y[win, i])
        m = oscillation_metrics(rec.t[win], rec.y[win, i], cycles=full.n_cycles - 1)
        full_b = oscillation_metrics(rec.t[win], rec.y[win, i], deadband=band[i])
        m_b = oscillation_metrics(rec.t[win], rec.y[win, i], deadband=band[i], cycles=full_b.n_cycles - 1)
        assert banded[i][1] == pytest.approx(m_b.period, rel=1e-12)
        ku_relay, _ = ultimate_from_relay(preset['relay']['height'][i], m.amplitude, m.period)
        kp = preset['gains'][i]['kp']
        assert ours[i][0] == pytest.approx(kp + preset['relay']['sign'][i] * ku_relay, rel=1e-12)
        assert ours[i][1] == pytest.approx(m.period, rel=1e-12)


# ---------------------------------------------------------------------------------- design

@pytest.fixture(scope='module')
def g1_reference():
    models = as_models('G1')
    loops = tuning.LoopSettings.from_preset(get_preset('G1'))
    return models, loops, tuning.blt(models, loops)


def test_the_design_on_g1_beats_blt_at_equal_or_lower_ms(g1_reference):
    models, loops, ref = g1_reference
    ref_eval = tuning.evaluate(models, loops, ref.pids)
    options = tuning.DesignOptions(ms_max=ref_eval.robustness.ms, maxiter=30)
    res = tuning.design(models, loops, options, reference=ref)
    assert res.ok, res.reasons
    assert all(a <= b for a, b in zip(res.new.robustness.ms, ref_eval.robustness.ms))
    assert res.new.performance.iae_total < 0.6 * ref_eval.performance.iae_total
    assert res.reference.performance.iae == pytest.approx(ref_eval.performance.iae)
    assert max(res.new.performance.overshoot) <= 20.0
    assert not res.old.feasible and res.improvement > 0.5            # shipped P loops: Ms 2.4, offsets
    json.dumps(res.to_dict())


def test_a_design_that_cannot_meet_the_ms_limit_says_so(g1_reference):
    models, loops, ref = g1_reference
    options = tuning.DesignOptions(ms_max=1.01, maxiter=5, popsize=5, polish=False)
    res = tuning.design(models, loops, options, reference=ref)
    assert not res.ok
    assert any('Ms' in reason and '> 1.01' in reason for reason in res.reasons)
    assert not res.new.feasible


class FirstOrderLag:
    """K/(T s + 1) described by its frequency response only (what design reads with plant and data given)."""

    delay = 0.0

    def __init__(self, k, t):
        self.k, self.t = k, t

    def frequency_response(self, w):
        return self.k / (1j * np.asarray(w, dtype=float) * self.t + 1.0)

    def static_gain(self):
        return self.k


def test_a_design_on_a_plant_given_by_its_exact_pulses_and_frequency_response_is_the_models_design():
    # Two decoupled lags, once as FractionalModel and once as exact ZOH pulses
    # p[m] = K (1 - a) a^(m - 1), a = e^(-h/T), with G_d(z) = K (1 - a) / (z - a).
    lags = {'g11': (2.0, 5.0), 'g22': (-0.5, 12.0)}
    h, steps = H, tuning.StepSequence((1.0, 1.0), 60.0)
    loops = tuning.LoopSettings(h, (tuning.PidSettings(1.0, 0.1), tuning.PidSettings(-1.0, -0.05)))
    models = decoupled(*(FractionalModel.single_pole(k, t, 1.0, 1.0) for k, t in lags.values()))
    duck = {**models, **{name: FirstOrderLag(*lag) for name, lag in lags.items()}}
    n = steps.indices(h)[2]
    pulses = np.zeros((2, 2, n))
    w = tuning.frequency_grid(models, h)
    g = np.zeros((2, 2, w.size), dtype=complex)
    for i, (k, t) in enumerate(lags.values()):
        a = math.exp(-h / t)
        pulses[i, i, 1:] = k * (1 - a) * a ** np.arange(n - 1)
        g[i, i] = k * (1 - a) / (np.exp(1j * w * h) - a)
    options = tuning.DesignOptions(steps=steps, maxiter=15, reference='none')
    reference = tuning.blt(models, loops)
    ours = tuning.design(duck, loops, options, reference, tuning.SampledPlant(pulses, h),
                         tuning.FrequencyData(w, g, h))
    theirs = tuning.design(models, loops, options, reference)
    assert ours.ok and theirs.ok, (ours.reasons, theirs.reasons)
    assert ours.new.robustness.ms == pytest.approx(theirs.new.robustness.ms, rel=5e-3)
    assert ours.new.performance.iae == pytest.approx(theirs.new.performance.iae, rel=2e-2)
    assert ours.old.performance.iae == pytest.approx(theirs.old.performance.iae, rel=1e-4)
    with pytest.raises(ValueError, match=f'holds {n - 1} pulse samples at h = 0.25 s; the step sequence needs {n}'):
        tuning.design(duck, loops, options, reference, tuning.SampledPlant(pulses[:, :, :-1], h),
                      tuning.FrequencyData(w, g, h))


def test_setpoint_weights_change_the_setpoint_response_and_leave_ms_as_it_is(g1_reference):
    models, loops, _ = g1_reference
    one = (tuning.PidSettings(0.5, 0.06, 0.25, n=10.0), tuning.PidSettings(-0.09, -0.017, -0.15, n=10.0))
    other = tuple(dataclasses.replace(p, b=0.3, c=0.7) for p in one)
    a, b = (tuning.evaluate(models, loops, pids) for pids in (one, other))
    assert a.robustness.ms == b.robustness.ms and a.robustness.stable and b.robustness.stable
    assert a.performance.iae != pytest.approx(b.performance.iae, rel=1e-3)


def test_designing_the_setpoint_weights_too_is_no_worse_and_stays_in_relay_pids_ranges(g1_reference):
    models, loops, ref = g1_reference
    fixed, free = (tuning.design(models, loops, tuning.DesignOptions(maxiter=15, setpoint_weights=w), reference=ref)
                   for w in (False, True))
    assert fixed.ok and free.ok, (fixed.reasons, free.reasons)
    assert all((p.b, p.c) == (q.b, q.c) for p, q in zip(fixed.pids, loops.pids))
    assert all(0.0 <= p.b <= 1.0 and 0.0 <= p.c <= 1.0 for p in free.pids)
    assert free.new.performance.iae_total <= 1.01 * fixed.new.performance.iae_total
    assert max(free.new.robustness.ms) <= 1.6


@pytest.mark.parametrize('kwargs, match', [
    ({'ms_max': 1.0}, 'ms_max must be > 1'),
    ({'ms_max': (1.5, 0.9)}, 'ms_max must be > 1'),
    ({'structure': 'pd'}, 'structure'),
    ({'search_range': 1.0}, 'search_range'),
    ({'overshoot_max': -1}, 'overshoot_max'),
])
def test_bad_design_options_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tuning.DesignOptions(**kwargs)


def test_loop_settings_from_a_preset_and_bad_settings():
    loops = tuning.LoopSettings.from_preset(get_preset('TRMS'))
    assert loops.u_limits == ((-2.5, 2.5), (-2.5, 2.5)) and loops.pids[0].n == 100.0
    with pytest.raises(ValueError, match='pairing'):
        tuning.LoopSettings(H, loops.pids, pairing=((0, 0), (0, 1)))
    with pytest.raises(ValueError, match='u_limits'):
        tuning.LoopSettings(H, loops.pids, u_limits=((1.0, -1.0), (None, None)))


def test_the_tuning_core_and_command_import_without_ros_or_the_other_packages():
    import subprocess
    import sys
    code = ('import sys, fracid_ros.core.tuning, fracid_ros.tune_cli; '
            'bad = [m for m in sys.modules if m.split(".")[0] in ("rclpy", "relay_pid", "trms_sim")]; '
            'assert not bad, bad')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_model_parameters_and_relay_pid_parameters_round_trip(g1_reference):
    models, loops, ref = g1_reference
    values = {f'{n}.{k}': v for n, m in models.items() for k, v in m.to_dict().items()}
    values['y1.cost'] = 0.0
    assert tuning.models_from_parameters(values) == models
    del values['g21.delay']
    with pytest.raises(ValueError, match="lacks the parameter 'g21.delay'"):
        tuning.models_from_parameters(values)
    params = tuning.relay_pid_parameters(ref.pids)
    assert params['loop2.kp'] == ref.pids[1].kp and params['loop1.n'] == 10.0 and len(params) == 12
    with pytest.raises(ValueError, match='tf'):
        tuning.relay_pid_parameters((tuning.PidSettings(1.0, tf=0.1), ref.pids[1]))


def test_measured_performance_of_a_run_from_an_operating_point_is_the_predicted_one():
    # G1 held at (0.5, -0.3) by PI loops, then the step sequence; the record's figures equal the
    # prediction of the same steps on the exact model from rest (linear plant, no limits).
    models = as_models('G1')
    pids = (tuning.PidSettings(0.5, 0.06, 0.25), tuning.PidSettings(-0.09, -0.017, -0.15))
    steps = tuning.StepSequence((0.4, -0.2), 80.0)
    k1, k2, n = steps.indices(H)
    t_step = 400.0
    op = (0.5, -0.3)
    ctl = TitoRelayPid([PidController(PidGains(**p.as_dict()), H) for p in pids], [Relay(1.0), Relay(1.0)],
                       lambda t: np.array([op[0] + (0.4 if t >= t_step - 0.5 * H else 0.0),
                                           op[1] + (-0.2 if t >= t_step + (k2 - k1 - 0.5) * H else 0.0)]))
    rec = run_relay_experiment(make_plant('g1', H), ctl, t_step + n * H, None)
    i_op = int(round((t_step - H) / H))
    loops = tuning.LoopSettings(H, pids, u_operating=(rec.u1[i_op], rec.u2[i_op]))
    measured = tuning.performance_from_record(rec.t, [rec.y1, rec.y2], [rec.u1, rec.u2], loops, steps,
                                              t_step, y_operating=op)
    predicted = tuning.evaluate(models, loops, options=tuning.DesignOptions(steps=steps)).performance
    assert measured.iae == pytest.approx(predicted.iae, rel=1e-4)
    assert measured.overshoot == pytest.approx(predicted.overshoot, abs=1e-3)
    assert measured.u_peak == pytest.approx(predicted.u_peak, rel=1e-4)
    with pytest.raises(ValueError, match='the steps need'):
        tuning.performance_from_record(rec.t[:-10], [rec.y1[:-10], rec.y2[:-10]], [rec.u1[:-10], rec.u2[:-10]],
                                       loops, steps, t_step)
