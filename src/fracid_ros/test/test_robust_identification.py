"""Records this project did not design: any window, any start, jittered stamps, parts that disagree, the verdict."""

from fracid_ros.core.identification import identify
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import phase_crossover
from fracid_ros.core.record import Record
import numpy as np
import pytest
from relay_pid.experiment import autoregressive_noise
from relay_pid.experiment import gaussian_noise
from relay_pid.experiment import run_relay_experiment
from relay_pid.presets import get_preset
from relay_pid.presets import make_controller
from trms_sim.linear import make_plant

ELEMENTS = ('g11', 'g12', 'g21', 'g22')


def g1_record(noise=None, **overrides):
    preset = get_preset('G1', **overrides)
    rec = run_relay_experiment(make_plant('g1', preset['sample_time']), make_controller(preset),
                               preset['duration'], preset['t0'], noise=noise)
    return Record.from_dataset_array(rec.as_array())


def worst_error(result, truth):
    return max(frequency_error(result.models[g], truth[g]) for g in ELEMENTS)


def test_a_window_that_is_not_a_power_of_two_samples_is_fitted_as_it_is(truth):
    # 132 s at 0.25 s: 528 samples after t0 (this crashed with a broadcast error before)
    result = identify(g1_record(window=132.0))
    assert result.samples == 528 and result.window == pytest.approx(132.0)
    assert result.ok and worst_error(result, truth('G1')) < 0.05


def test_a_record_that_begins_at_the_step_is_not_taken_for_a_rest(truth):
    # The first sample carries the step; the inputs hold still for four samples only because the
    # plant's dead time holds the outputs.  Taking them for a rest gave g11 a gain of -0.96.
    # The record is fitted as from a rest just before its first sample, the inputs there free.
    record = g1_record(setpoint={'step_time': 0.0, 'step_delay': (0.0, 0.0)})
    result = identify(record)
    assert any('does not start at rest' in n for n in result.notes)
    assert any('as from a rest just before its first sample' in n for n in result.notes)
    assert {s['chosen'] for s in result.strategy.values()} == {'record'}
    assert result.ok and worst_error(result, truth('G1')) < 0.01
    # Told the state before the record, the whole record is fitted from its first sample.
    told = identify(record, rest_before=(0.0, 0.0, 0.0, 0.0))
    assert {s['chosen'] for s in told.strategy.values()} == {'record'}
    assert told.ok and worst_error(told, truth('G1')) < 0.01


@pytest.mark.parametrize('late', [8.0, 40.0])
def test_a_record_logged_in_the_transient_is_not_fitted_as_from_a_rest(truth, late):
    # Logging began 8 or 40 s after the step, the outputs still moving: no input step at the
    # first sample holds that free response, and the model is the relay window's (2.4 % off at
    # 8 s, whose static gains the window sees less well than the record from a rest).
    record = g1_record(setpoint={'step_time': 0.0, 'step_delay': (0.0, 0.0)})
    keep = record.t >= record.t[0] + late
    cut = Record.from_arrays(record.t[keep], record.u[keep, 0], record.u[keep, 1], record.y[keep, 0],
                             record.y[keep, 1], t0=record.t0)
    result = identify(cut)
    assert {s['chosen'] for s in result.strategy.values()} == {'window'}
    assert any('it does not start at rest (logging began in a transient)' in n for n in result.notes)
    assert result.ok and worst_error(result, truth('G1')) < 0.05


def test_parts_of_the_record_that_disagree_leave_the_window_fit_and_say_so(truth):
    # A disturbance on y1 during the setpoint transient (a load that came and went) makes the
    # record from its rest disagree with the relay window; the model comes from the window.
    record = g1_record()
    y = record.y.copy()
    bump = (record.t > 60.0) & (record.t < 140.0)
    y[bump, 0] += 0.5
    disturbed = Record.from_arrays(record.t, record.u[:, 0], record.u[:, 1], y[:, 0], y[:, 1], t0=record.t0)
    result = identify(disturbed, structure='fo1')
    assert result.strategy['y1']['chosen'] == 'window'
    assert result.strategy['y1']['agreement']['agree'] is False
    assert any("y1: the record's parts disagree" in n for n in result.notes)
    assert result.strategy['y2']['chosen'] == 'record'
    errors = {g: frequency_error(result.models[g], truth('G1')[g]) for g in ELEMENTS}
    assert errors['g21'] < 0.05 and errors['g22'] < 0.05


def test_jittered_stamps_are_fitted_from_the_actual_stamps(truth):
    # The G1 record with every stamp moved by up to 20 % of the period and the outputs sampled
    # at the moved instants (the exact response interpolated finely): the inputs are held
    # between the actual stamps.
    record = g1_record()
    rng = np.random.default_rng(5)
    t = record.t + rng.uniform(-0.2, 0.2, record.t.size) * 0.25
    t[0] = record.t[0]
    fine = np.arange(record.t[0], record.t[-1] + 0.25, 0.25 / 64)
    plant = make_plant('g1', 0.25 / 64)
    u_fine = record.u[np.clip(np.searchsorted(t, fine, side='right') - 1, 0, len(t) - 1)]
    y_fine = np.array([plant.output()] + [plant.step(uk) for uk in u_fine[:-1]])
    y = np.column_stack([np.interp(t, fine, y_fine[:, i]) for i in range(2)])
    jittered = Record.from_arrays(t, record.u[:, 0], record.u[:, 1], y[:, 0], y[:, 1], t0=record.t0)
    assert jittered.stamp_jitter > 0.2
    result = identify(jittered, structure='fo1')
    assert any('stamps jitter' in n and 'nothing is resampled' in n for n in result.notes)
    assert result.ok and worst_error(result, truth('G1')) < 1.0


def test_the_held_inputs_of_jittered_stamps_are_averaged_exactly_on_a_finer_grid():
    # A held input's average over a grid step is exact, so each pair of steps of the grid twice
    # as fine averages to the step they halve; and a step with a switch inside it holds the two
    # values for the times each lasts there.
    from fracid_ros.core.identification import IdentificationOptions
    from fracid_ros.core.preparation import inputs_on_finer_grid
    from fracid_ros.core.preparation import prepare
    record = g1_record()
    rng = np.random.default_rng(11)
    t = record.t + rng.uniform(-0.2, 0.2, record.t.size) * 0.25
    t[0] = record.t[0]
    jittered = Record.from_arrays(t, record.u[:, 0], record.u[:, 1], record.y[:, 0], record.y[:, 1], t0=record.t0)
    data = prepare(jittered, IdentificationOptions()).problems['window']
    assert data.ratio == 8
    np.testing.assert_array_equal(inputs_on_finer_grid(jittered, data, 1), data.inputs_fine)
    finer = inputs_on_finer_grid(jittered, data, 2)
    assert finer.shape == data.inputs_fine.shape[:-1] + (2 * data.grid,)
    np.testing.assert_allclose(0.5 * (finer[..., 0::2] + finer[..., 1::2]), data.inputs_fine, rtol=0, atol=1e-12)
    (segment,) = data.segments
    h = data.h_fine / 2
    k = int(np.flatnonzero(np.diff(jittered.u[:, 0]) != 0)[-1]) + 1     # the last switch of u1
    switch = jittered.t[k]
    step = int((switch - segment.start) // h)
    share = (switch - segment.start) / h - step                         # of that step before the switch
    before, after = jittered.u[k - 1, 0] - segment.u_ref[0], jittered.u[k, 0] - segment.u_ref[0]
    assert finer[0, 0, step] == pytest.approx(share * before + (1 - share) * after, abs=1e-12)


def test_collinear_inputs_into_paths_of_the_same_dynamics_are_not_ok():
    # G2's g11 and g12 share their dynamics (both e^-s / (s + 1)^2): with u2 = u1 / 2 the record
    # holds only g11 + g12 / 2 on y1, and no fit can split it.  Where the paths differ (G1's in
    # delay and time constant) only the assumed structure would split them: inputs that move
    # together are a reason not to use the model either way.
    t = np.arange(1600) / 32.0
    square = np.sign(np.sin(2 * np.pi * t / 5.0)) * (t >= 5.0)
    g2 = make_plant('g2', 1.0 / 32.0)
    u = np.column_stack([0.1 * square, 0.05 * square])
    y = np.array([g2.output()] + [g2.step(uk) for uk in u[:-1]])
    record = Record.from_arrays(t, u[:, 0], u[:, 1], y[:, 0], y[:, 1], t0=5.0)
    result = identify(record, structure='fo2')
    assert not result.ok
    assert any('g11' in r or 'g12' in r for r in result.reasons), result.reasons
    assert result.reasons[0].startswith('u1 and u2 move together over the window (corr 1.0000)')


@pytest.mark.slow   # about 40 s: FRACID_SLOW=1 (benchmarks/band_calibration.py measures it over 40 seeds)
def test_the_band_holds_the_true_response_at_the_phase_crossover_under_noise_in_the_loops(truth):
    clean = g1_record()
    win = (clean.t >= clean.t0) & (clean.t < clean.t0 + 128.0)
    std = 0.1 * clean.y[win].std(axis=0)                  # 20 dB over the relay window
    inside, radii, errors = 0, [], []
    for seed in range(3):
        result = identify(g1_record(noise=gaussian_noise(std, seed)))
        for g in ELEMENTS:
            wc = phase_crossover(truth('G1')[g])
            error = abs(result.models[g].frequency_response(np.array([wc]))[0]
                        - truth('G1')[g].frequency_response(np.array([wc]))[0])
            radius = float(result.band_radius(g, wc)[0])
            inside += error <= radius
            radii.append(radius)
            errors.append(error)
    assert inside >= 10                                    # of 12
    assert np.median(radii) < 4.0 * np.median(errors)      # honest, not huge


def test_the_json_carries_the_verdict_and_the_bands(relay_record):
    result = identify(relay_record('G2'))
    data = result.to_json()
    assert data['diagnostics']['ok'] is True and data['diagnostics']['reasons'] == []
    assert set(data['uncertainty']) == set(ELEMENTS)
    band = data['uncertainty']['g21']
    assert len(band['frequencies']) == len(band['radius']) == len(band['relative'])
    assert band['frequencies'][0] == 0.0 and band['frequencies'][-1] == pytest.approx(band['w_c'])
    assert 0 < band['max_relative'] < 0.1
    assert data['diagnostics']['strategy']['y1']['chosen'] in ('record', 'window')


def test_double_poles_with_a_top_order_above_two_are_refused_only_when_unstable():
    from fracid_ros.core.problem import Bounds
    from fracid_ros.core.problem import PathStructure
    import math
    path = PathStructure('fo2', Bounds(), None, (0.01, 100.0), (0.0, 10.0))

    def theta(a2, l2, a1, l1):
        return [math.log(a1) / l1, math.log(a2) / l2, l1, l2 - l1, 0.0]
    batch = np.array([theta(12.13, 2.066, 0.2534, 0.5662),     # the TRMS yaw fit that was unstable
                      theta(0.2762, 2.585, 0.7977, 1.085),     # the TRMS pitch fit, stable
                      theta(1.0, 2.0, 2.0, 1.0),               # (s + 1)^2
                      theta(1.0, 2.3, 0.01, 1.0)])
    assert path.unstable(batch).tolist() == [True, False, False, True]


def _unit_problem(value, weight=None, m=400, h=0.1):
    from fracid_ros.core.problem import Bounds, OutputProblem, PathStructure, SampleRows
    path = PathStructure('fo1', Bounds(), None, (0.01, 100.0), (0.0, 1.0))
    t = h * np.arange(1, m + 1)
    rows = SampleRows(np.zeros(m, int), t, value, np.ones(m) if weight is None else weight)
    return OutputProblem(rows, np.ones((1, 2, m)), h, [path, path], levels=np.ones(1, bool))


def test_a_relay_window_that_a_transient_swamps_is_weighted_up_to_carry_half_the_energy():
    m = 400
    value = np.concatenate([np.full(300, 10.0), 10.0 + 0.01 * np.sign(np.sin(np.arange(100)))])
    value[:50] = np.linspace(0.0, 10.0, 50)              # a transient from rest to its level
    window = np.arange(300, m)
    problem = _unit_problem(value)
    up = problem.emphasised(window, 0.01)
    assert up is not None
    part = (up.weights[:m] * up.rows.value)[window]
    part_energy = np.sum((part - part.mean()) ** 2)
    total = up.wy @ up.wy
    assert part_energy == pytest.approx(0.5 * total, rel=0.05)
    # rows outside the window keep their weights; a window that carries its share already is left
    np.testing.assert_array_equal(up.rows.weight[:300], problem.rows.weight[:300])
    assert problem.emphasised(np.arange(m), 0.01) is None


def test_a_grid_finer_than_the_samples_coarsens_to_cells_of_several_samples():
    # Eight grid steps per sample (jittered stamps): a coarse cell of 16 steps holds 2 samples
    # and must keep them (a threshold of half the factor left the global phase without rows).
    from fracid_ros.core.problem import Bounds, OutputProblem, PathStructure, SampleRows
    path = PathStructure('fo1', Bounds(), None, (0.01, 100.0), (0.0, 1.0))
    ts, ratio, n = 0.1, 8, 100
    rows = SampleRows(np.zeros(n, int), ts * np.arange(1, n + 1), np.ones(n), np.ones(n))
    problem = OutputProblem(rows, np.ones((1, 2, n * ratio)), ts / ratio, [path, path])
    coarse = problem.coarsened(16)
    assert len(coarse.rows) >= n // 2 - 1
    assert np.all(np.isfinite(coarse.responses(0, np.array([[0.0, 1.0, 0.0]]))))


def test_a_span_whose_input_still_creeps_against_its_change_is_not_steady():
    # A derivative kick makes u1's range a hundred times its change; over the span after it u1
    # still creeps by 0.5 % of the change: steady by the range, not by the change.
    from fracid_ros.core.preparation import steady_spans
    ts = 0.05
    t = ts * np.arange(2000)
    step = t >= 5.0
    u1 = np.where(step, 0.1 * (1.0 - 0.3 / np.sqrt(1.0 + np.maximum(t - 5.0, 0.0))), 0.0)
    u1[100] = 10.0                                        # the kick
    y1 = np.where(step, 1.0, 0.0)
    record = Record.from_arrays(t, u1, np.zeros_like(t), y1, np.zeros_like(t), t0=float(t[-1]) - 1.0)
    assert steady_spans(record, float(t[0]), 90.0) == []
    u_settled = np.where(step, 0.1, 0.0)
    u_settled[100] = 10.0
    settled = Record.from_arrays(t, u_settled, np.zeros_like(t), y1, np.zeros_like(t), t0=float(t[-1]) - 1.0)
    assert len(steady_spans(settled, float(t[0]), 90.0)) == 1


def test_a_noise_spike_the_controller_sees_is_no_move_of_the_outputs_before_the_inputs():
    # At rest with the noise in the loop, a spike of the measured output moves the command on
    # the same sample (u = -kp y_measured): one sample beyond the tolerance on both is noise.
    # Read as a move, it made a record logged from rest "not at rest", and the record's
    # transient was dropped (worst e_f 6424 % on a corpus record, 16 % with it).
    from fracid_ros.core.preparation import initial_rest
    rng = np.random.default_rng(5)
    ts = 0.05
    n = 400
    t = ts * np.arange(n)
    noise = 0.01 * rng.standard_normal((n, 2))
    noise[40] = [0.08, -0.08]                             # the spike, one sample before the step
    step = (t >= 41 * ts).astype(float)
    y = noise.copy()
    y[45:] += 0.5 * (1.0 - np.exp(-(t[45:] - t[45])))[:, None]     # the plant answers later
    u = step[:, None] * 0.2 - 0.5 * y
    record = Record.from_arrays(t, u[:, 0], u[:, 1], y[:, 0], y[:, 1], t0=float(t[300]))
    rest, why_not = initial_rest(record)
    assert why_not is None and 38 <= rest <= 41
    # a record whose outputs move before its inputs, for good, is still no rest
    y_early = y.copy()
    y_early[20:] += 0.3
    record = Record.from_arrays(t, u[:, 0], u[:, 1], y_early[:, 0], y_early[:, 1], t0=float(t[300]))
    rest, why_not = initial_rest(record)
    assert rest == 0 and 'does not start at rest' in why_not


def _candidate(sse, relay_rms, noise=1e-6, past=()):
    from types import SimpleNamespace

    from fracid_ros.core.identification import _Candidate
    stats = {'fit_percent': 90.0, 'relay_rms': relay_rms, 'precision': 1e-12, 'sse': sse}
    data = SimpleNamespace(segments=(SimpleNamespace(past=past),), relay_rows=None)
    return _Candidate('window', 'fo1', problem=None, fit={'x': None}, stats=stats, bic=0.0, data=data)


def test_restarts_search_again_only_an_unexplained_fit_and_keep_one_better_on_both_counts(monkeypatch):
    # The decision of identification._restarted, with the searches stood in for: each restart
    # returns the next of `trials` (sse, relay_rms); the kept fit explains both better.
    from fracid_ros.core import identification
    from fracid_ros.core.identification import IdentificationOptions
    trials = []

    def fake_fit_output(problem, options, label, **kwargs):
        return {'x': None, 'seed': options.seed}

    def fake_refine(problem, fit, i, data):
        sse, relay = trials.pop(0)
        return problem, fit, {'fit_percent': 90.0, 'relay_rms': relay, 'precision': 1e-12, 'sse': sse}

    monkeypatch.setattr(identification, 'fit_output', fake_fit_output)
    monkeypatch.setattr(identification, '_refine_until_precise', fake_refine)
    monkeypatch.setattr(identification, '_hopped', lambda candidate, i, options, noise: candidate)
    options = IdentificationOptions(restarts=3)
    # explained down to the noise: no search
    same, ran = identification._restarted(_candidate(1.0, 1e-6), 0, options, noise_rms=1e-6)
    assert ran == 0 and same.stats['sse'] == 1.0
    # lower sse but more of the relay window left: not kept; then one better on both: kept, and
    # it is explained, so the third restart does not run
    trials[:] = [(0.5, 2e-3), (0.2, 4e-6), (0.0, 0.0)]
    best, ran = identification._restarted(_candidate(1.0, 1e-3), 0, options, noise_rms=1e-6)
    assert ran == 2 and best.stats['sse'] == 0.2 and best.stats['relay_rms'] == 4e-6
    assert best.fit['seed'] == 2 * identification.RESTART_SEED_STEP
    assert trials == [(0.0, 0.0)]
    # none of them better: the first fit stays
    trials[:] = [(2.0, 1e-3), (1.5, 5e-4), (0.9, 2e-3)]
    best, ran = identification._restarted(_candidate(1.0, 1e-3), 0, options, noise_rms=1e-6)
    assert ran == 3 and best.stats['sse'] == 1.0
    # a record whose past is unknown is searched again twice even with the option off
    trials[:] = [(2.0, 1e-3), (1.5, 5e-4)]
    best, ran = identification._restarted(_candidate(1.0, 1e-3, past=(4.0, 8.0)), 0, IdentificationOptions(),
                                          noise_rms=1e-6)
    assert ran == identification.UNKNOWN_PAST_RESTARTS == 2 and trials == []
    _, ran = identification._restarted(_candidate(1.0, 1e-3), 0, IdentificationOptions(), noise_rms=1e-6)
    assert ran == 0


def test_the_mixtures_searched_again_are_all_with_two_loops_and_one_path_away_with_more():
    from dataclasses import replace
    from types import SimpleNamespace
    from fracid_ros.core import identification
    from fracid_ros.core.identification import IdentificationOptions
    options = IdentificationOptions()

    def candidate(structure, channels):
        data = SimpleNamespace(inputs_fine=np.zeros((1, channels, 4)))   # (segments, inputs, grid)
        return SimpleNamespace(structure=structure, data=data)
    assert identification._mixtures(candidate('fo2', 2), 0, options) == ['fo1/fo2', 'fo2/fo1']
    assert identification._mixtures(candidate('fo1/fo2', 2), 0, options) == ['fo2/fo1']
    assert identification._mixtures(candidate('fo1', 3), 0, options) == ['fo2/fo1/fo1', 'fo1/fo2/fo1', 'fo1/fo1/fo2']
    assert identification._mixtures(candidate('fo1/fo2/fo2', 3), 0, options) == ['fo1/fo1/fo2', 'fo1/fo2/fo1']
    # a lag pair's element is two single poles whatever the structure: with two loops the
    # uniform structures are its only mixtures, fitted already
    paired = replace(options, lag_pairs=('g11',))
    assert identification._mixtures(candidate('fo1', 2), 0, paired) == []
    assert identification._mixtures(candidate('fo2', 3), 0, replace(options, lag_pairs=('g12',))) == [
        'fo1/fo2/fo2', 'fo2/fo2/fo1']


def test_the_noise_autoregression_recovers_its_coefficients_and_calls_white_noise_white():
    from fracid_ros.core.statistics import noise_autoregression
    rng = np.random.default_rng(3)
    e = rng.standard_normal(20000)
    v = np.zeros_like(e)
    for k in range(2, len(e)):                         # A(q) = 1 - 1.2 q^-1 + 0.5 q^-2
        v[k] = 1.2 * v[k - 1] - 0.5 * v[k - 2] + e[k]
    # two segments: the lags never cross from one into the other
    ar = noise_autoregression([v[:12000], v[12000:] + 50.0 - v[12000]], 4)
    assert ar['order'] == 2
    np.testing.assert_allclose(ar['coefficients'], [1.2, -0.5], atol=0.03)
    assert ar['variance'] == pytest.approx(1.0, rel=0.05)
    # the peak of sigma^2 / |A(e^jw)|^2 is at the resonance of A
    w = np.linspace(0.0, np.pi, 20001)
    true_peak = np.max(1.0 / np.abs(1 - 1.2 * np.exp(-1j * w) + 0.5 * np.exp(-2j * w)) ** 2)
    assert ar['peak'] == pytest.approx(true_peak, rel=0.15)
    white = noise_autoregression([e], 4)
    assert white['order'] == 0 and white['coefficients'].size == 0
    assert white['peak'] == pytest.approx(white['variance'])


def test_the_noise_floor_takes_white_noise_on_any_stamps_and_not_a_relay_oscillation_sampled_coarsely():
    from fracid_ros.core.statistics import noise_floor
    rng = np.random.default_rng(11)
    n = 20000
    # stamps jittering by up to 40 % of the period, a cubic trend and two relay-like signals
    t = np.arange(n) * 0.01 + rng.uniform(-0.004, 0.004, n)
    x = t / t[-1]
    smooth = np.column_stack([3.0 * x ** 3 - 2.0 * x, np.sin(2 * np.pi * t / 0.4), np.sin(2 * np.pi * t / 0.4)])
    sigma = np.array([0.01, 0.02, 0.0])
    y = smooth + sigma * rng.standard_normal((n, 3))
    floor = noise_floor(y, t)
    np.testing.assert_allclose(floor[:2], sigma[:2], rtol=0.05)
    # a sine of amplitude 1 at 40 samples a period, noise-free: below 1e-3 of its RMS, the
    # threshold of a noise-free record (the second difference calls it 1 % noise)
    assert floor[2] < 1e-3 * np.sqrt(0.5)
    assert np.median(np.abs(np.diff(y[:, 2], 2))) / (0.6745 * np.sqrt(6)) > 5e-3
    # a cubic on jittered stamps, exactly: the fourth divided difference annihilates it
    assert noise_floor(smooth[:, :1], t)[0] < 1e-9
    # on uniform stamps the weights are the binomial ones
    u = rng.standard_normal((500, 1))
    fourth = np.convolve(u[:, 0], [1, -4, 6, -4, 1], 'valid') / np.sqrt(70)
    assert noise_floor(u)[0] == pytest.approx(np.median(np.abs(fourth)) / 0.6745)
    assert noise_floor(u, np.arange(500) * 0.25)[0] == pytest.approx(noise_floor(u)[0])


def test_the_noise_floor_does_not_take_a_relay_cycle_of_a_few_samples_for_noise():
    # A loop whose relay cycle is four samples long (the sampling sets it) over a slow decay:
    # the fourth differences pass the cycle almost whole; the samples' own annihilating filter
    # does not, with or without white noise on top.  White noise alone keeps the differences'
    # estimate.
    from fracid_ros.core.statistics import noise_floor
    rng = np.random.default_rng(5)
    n = 400
    k = np.arange(n)
    cycle = 1e-4 * np.array([1.0, 0.45, -1.2, -0.95])[k % 4] + 2e-4 * np.exp(-k / 60.0) + 1.7
    clean = noise_floor(cycle[:, None], 0.156 * k)[0]
    differences = np.median(np.abs(np.convolve(cycle, [1, -4, 6, -4, 1], 'valid'))) / (0.6745 * np.sqrt(70))
    assert differences > 0.3 * cycle.std() and clean < 1e-6 * cycle.std()
    sigma = 2e-6
    noisy = noise_floor((cycle + sigma * rng.standard_normal(n))[:, None])[0]
    assert noisy == pytest.approx(sigma, rel=0.3)
    white = rng.standard_normal((n, 2)) * [1.0, 3.0]
    fourth = [np.convolve(white[:, c], [1, -4, 6, -4, 1], 'valid') / np.sqrt(70) for c in range(2)]
    np.testing.assert_allclose(noise_floor(white), np.median(np.abs(fourth), axis=1) / 0.6745, rtol=1e-12)


def test_the_whitened_criterion_is_the_prediction_error_through_the_noise_model():
    m, a = 400, 0.8
    value = np.sin(0.05 * np.arange(m))
    problem = _unit_problem(value)
    whitened = problem.whitened([a])
    r = np.random.default_rng(1).standard_normal((3, m))
    # A(q) r_k = r_k - a r_(k-1) along the rows, then the segment's (filtered) level projected out
    filtered = r.copy()
    filtered[:, 1:] -= a * r[:, :-1]
    level = np.ones(m)
    level[1:] -= a
    expected = filtered - np.outer(filtered @ level / (level @ level), level)
    np.testing.assert_allclose(whitened.weighted(r.copy()), expected, atol=1e-12)
    # a constant is the level: nothing of it is left, filtered or not
    assert np.abs(whitened.weighted(np.full((1, m), 3.0))).max() < 1e-12
    # without a noise model the problem is the output-error one
    np.testing.assert_allclose(problem.whitened(None).weighted(r.copy()), problem.weighted(r.copy()))
    np.testing.assert_allclose(whitened.wy, expected_wy := whitened.weighted(value[None].copy())[0])
    assert np.isfinite(expected_wy).all()


def test_coloured_noise_in_the_loops_is_fitted_through_an_autoregressive_noise_model(relay_record):
    clean = g1_record()
    win = (clean.t >= clean.t0) & (clean.t < clean.t0 + 128.0)
    std = 0.1 * clean.y[win].std(axis=0)                  # 20 dB over the relay window
    record = g1_record(noise=autoregressive_noise(std, 0.9, 1))
    result = identify(record, structure='fo1')
    for label in ('y1', 'y2'):
        model = result.strategy[label]['noise_model']
        assert model['used'] is True and model['order'] >= 1, model
        assert model['coefficients'][0] == pytest.approx(0.9, abs=0.05)
        assert 1.0 <= model['output_error_cost_ratio'] <= model['allowed_ratio']
    assert result.to_json()['diagnostics']['strategy']['y1']['noise_model']['used'] is True
    plain = identify(record, structure='fo1', noise_model='off')
    assert plain.strategy['y1']['noise_model'] == {'order': 0, 'used': False, 'why': 'off'}
    assert plain.models['g11'] != result.models['g11']
    # white noise keeps output error; a noise-free record is left as it is
    white = identify(g1_record(noise=gaussian_noise(std, 1)), structure='fo1')
    assert all(s['noise_model']['why'].startswith('the residuals are white enough') for s in white.strategy.values())
    exact = identify(relay_record('G1'), structure='fo1')
    assert all(s['noise_model']['why'] == 'the record has no measurable noise' for s in exact.strategy.values())


def test_a_structure_that_does_not_hold_keeps_its_output_error_fit_where_the_noise_model_explains_worse():
    # A first order with delay fitted to the fractional G2 at 40 dB: the residuals are the
    # misfit, coloured; a refit through their autoregression that explains the record clearly
    # worse in output error is not taken for a noise model.
    preset = get_preset('G2')

    def record(noise=None):
        rec = run_relay_experiment(make_plant('g2', preset['sample_time']), make_controller(preset),
                                   preset['duration'], preset['t0'], noise=noise)
        return Record.from_dataset_array(rec.as_array())
    clean = record()
    std = 0.01 * clean.y[clean.t >= clean.t0].std(axis=0)
    result = identify(record(gaussian_noise(std, 0)), structure='foptd')
    assert not result.ok
    kept = [s['noise_model'] for s in result.strategy.values() if not s['noise_model']['used']]
    assert kept and all('the residuals are not only noise' in m['why'] for m in kept), result.strategy
    assert all(m['output_error_cost_ratio'] > m['allowed_ratio'] for m in kept)


def test_a_record_logged_after_the_step_before_the_loops_settle_is_fitted_with_its_past_unknown(truth):
    # Logging starts 50 s after loop 1's step; the relays join at 150 s, before loop 2 (stepped
    # at 110 s) has settled.  With no rest and no steady state before the window this record
    # allowed no fit; its inputs before the first sample are now steps of free height.
    record = g1_record(t0=150.0)
    keep = record.t >= 60.0
    late = Record.from_signals(record.t[keep], record.u[keep], record.y[keep], t0=record.t0)
    result = identify(late)
    assert any('the inputs before it are unknown' in n for n in result.notes)
    assert result.ok and worst_error(result, truth('G1')) < 0.05


def test_a_denser_past_keeps_every_lead_and_halves_the_ratio_between_them():
    from fracid_ros.core.identification import IdentificationOptions
    from fracid_ros.core.preparation import denser_past, prepare
    record = g1_record(t0=150.0)
    keep = record.t >= 60.0
    late = Record.from_signals(record.t[keep], record.u[keep], record.y[keep], t0=record.t0)
    data = prepare(late, IdentificationOptions()).problems['record']
    past = data.segments[0].past
    denser = denser_past(data)
    leads = np.array(denser.segments[0].past)
    assert set(past) <= set(leads) and len(leads) == 2 * len(past)
    # a ladder of ratio sqrt 2 from the longest lead, each lead within the rounding to the samples
    ladder = max(past) / np.sqrt(2.0) ** np.arange(len(leads))
    np.testing.assert_allclose(leads[::-1], ladder, rtol=0, atol=late.sample_time)
    assert leads.max() == max(past) and leads.min() < min(past)
    assert denser.leads == (tuple(leads),) and denser.segments[0].times is data.segments[0].times


def test_a_denser_past_holds_more_of_a_fractional_elements_free_response():
    # A half-order lag remembers its past as a power of time.  The record starts after 40 s of a
    # slowly varying input; with the model exact, input steps at halves of the span before it
    # leave 1e-9 of the signal's energy unheld, at ratios of sqrt 2 (their leads include the
    # others) a million times less.
    from fracid_ros.core.problem import Bounds, OutputProblem, PathStructure, SampleRows
    h, m, before = 0.1, 400, 400
    path = PathStructure('fo1', Bounds(), None, (0.01, 100.0), (0.0, 2.0))
    theta = np.array([[np.log(3.0), 0.5, 0.2]])
    u = np.zeros((1, 1, before + m))
    u[0, 0, :before] = 1.0 + 0.5 * np.sin(0.1 * h * np.arange(-before, 0))
    u[0, 0, before:] = np.sign(np.sin(0.9 * h * np.arange(m)))
    longer = OutputProblem(SampleRows(np.zeros(m, int), h * np.arange(before, before + m), np.zeros(m), np.ones(m)),
                           u, h, [path])
    truth = longer.columns(0, theta)[0, 0]
    rows = SampleRows(np.zeros(m, int), h * np.arange(m), truth, np.ones(m))

    def unheld(leads):
        # the share of the record's energy outside the span of the path's columns and its level
        problem = OutputProblem(rows, u[:, :, before:], h, [path], steps=np.ones(1, bool), leads=(leads,))
        a = problem.weighted(problem.columns(0, theta)[0]).T
        r = problem.wy - a @ np.linalg.lstsq(a, problem.wy, rcond=None)[0]
        return float(r @ r) / float(truth @ truth)
    span = m * h
    halves = unheld(tuple(span / 2 ** k for k in range(8)))
    root2 = unheld(tuple(span / 2 ** (k / 2) for k in range(16)))
    assert unheld(()) > 1e-4 and 1e-11 < halves < 1e-8 and root2 < 1e-4 * halves


def test_a_step_before_a_segment_gives_the_response_a_longer_record_shows():
    # The step column of a lead L is the response to a unit step L before the segment: the
    # response of the same path on a record that begins L earlier with that step, and so are
    # its derivatives.
    from fracid_ros.core.problem import Bounds, OutputProblem, PathStructure, SampleRows
    h, m, lead = 0.1, 300, 120
    path = PathStructure('fo1', Bounds(), None, (0.01, 100.0), (0.0, 2.0))
    theta = np.array([[np.log(1.7), 0.7, 0.45]])
    inputs = np.zeros((1, 2, m + lead))
    inputs[0, 0] = 1.0
    t_long = h * np.arange(lead, lead + m)
    longer = OutputProblem(SampleRows(np.zeros(m, int), t_long, np.zeros(m), np.ones(m)), inputs, h, [path, path])
    t = h * np.arange(m)
    segment = OutputProblem(SampleRows(np.zeros(m, int), t, np.zeros(m), np.ones(m)), np.zeros((1, 2, m)), h,
                            [path, path], steps=np.ones(1, bool), leads=((lead * h,),))
    assert segment.columns_per_path == 3
    y, dy = segment.columns_and_derivatives(0, theta)
    y_long, dy_long = longer.columns_and_derivatives(0, theta)
    np.testing.assert_allclose(y[0, 2], y_long[0, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(dy[0, 2], dy_long[0, 0], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(segment.columns(0, theta)[0, 2], y_long[0, 0], rtol=1e-9, atol=1e-12)
    # the step at the segment's start is the response to an input that steps there
    stepped = OutputProblem(SampleRows(np.zeros(m, int), t, np.zeros(m), np.ones(m)), np.ones((1, 2, m)), h,
                            [path, path])
    np.testing.assert_allclose(y[0, 1], stepped.columns(0, theta)[0, 0], rtol=1e-9, atol=1e-12)
    assert y[0, 1, 0] == 0.0 and y[0, 2, 0] > 0.0
    # the global phase holds the unknown past with exponentials of the leads' time constants
    coarse = segment.coarsened(1, free_levels=False)
    decay = coarse.project(np.exp(-t / (lead * h)))
    assert np.linalg.norm(decay) < 1e-9 * np.linalg.norm(np.exp(-t / (lead * h)))
