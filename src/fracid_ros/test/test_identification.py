"""Single-step TITO identification (eqs. 28-34) on exactly simulated relay records."""

import json

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.identification import Bounds
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import static_gain_error
from fracid_ros.core.record import Record
import numpy as np
import pytest
from trms_sim.linear import simulate_zoh
from trms_sim.linear import TransferElement

ELEMENTS = ('g11', 'g12', 'g21', 'g22')


def assert_accurate(result, truth, e_f=1.0, gain=1.0):
    for name in ELEMENTS:
        assert frequency_error(result.models[name], truth[name]) <= e_f, (name, result.models[name])
        assert static_gain_error(result.models[name], truth[name]) <= gain, (name, result.models[name])


def test_g1_noise_free_single_pole_recovers_all_four_elements(relay_record, truth):
    result = identify(relay_record('G1'), structure='fo1')
    assert result.ok and result.warnings == []
    assert_accurate(result, truth('G1'), e_f=0.1, gain=0.1)
    assert result.models['g21'].delay == pytest.approx(7.0, abs=0.01)


def test_g1_with_blocks_finer_than_the_sampling(relay_record, truth):
    # M = 1024 blocks over a window of 512 samples: the held inputs are represented exactly.
    result = identify(relay_record('G1'), structure='fo1', samples=1024)
    assert result.samples == 1024 and result.block_width == pytest.approx(0.125)
    assert result.ok
    assert_accurate(result, truth('G1'), e_f=0.5, gain=0.5)


def test_g2_needs_and_gets_the_double_pole(relay_record, truth):
    result = identify(relay_record('G2'), structure='auto')
    assert result.structure == 'fo2'
    assert result.ok
    assert_accurate(result, truth('G2'), e_f=1.0, gain=1.0)


def test_result_serialises_to_the_model_json(relay_record):
    result = identify(relay_record('G1'), structure='fo1')
    data = json.loads(json.dumps(result.to_json()))
    for name in ELEMENTS:
        assert set(data[name]) == {'num_coefficients', 'num_orders', 'den_coefficients', 'den_orders', 'delay'}
        assert data[name]['den_orders'][-1] == 0
    assert set(data['fit']) == {'y1', 'y2'} and set(data['fit']['y1']) == {'cost', 'e_t'}
    assert data['samples'] == result.samples and data['structure'] == 'fo1' and data['warnings'] == []


def test_identification_is_deterministic(relay_record):
    a = identify(relay_record('G1'), structure='fo1', transient='off')
    b = identify(relay_record('G1'), structure='fo1', transient='off')
    assert a.models == b.models


def test_an_exact_fit_s_bands_do_not_depend_on_its_rounding(relay_record):
    # G1's record from the setpoint step: no rest before the window, and the window fitted with
    # its past unknown; some of those input steps lie so far back that they are nearly
    # undetermined (the scaled Jacobian's condition about 1e13).  The fit is exact, so its
    # residuals are rounding: the outputs scaled by 1 + 1e-13 must give the same verdict and the
    # same standard errors of the gains (they moved between 1 and 5 % of the gain before).
    record = relay_record('G1')
    scaled = Record(record.t, record.u, record.y * (1.0 + 1e-13), record.relay, record.t0)
    a = identify(record, structure='fo1', transient='off')
    b = identify(scaled, structure='fo1', transient='off')
    assert a.strategy['y1']['chosen'] == 'window' and any(n.startswith('no rest before the window') for n in a.notes)
    assert a.fits['y1'].jacobian_condition > 1e12
    assert a.ok and b.ok
    for name in ('y1', 'y2'):
        np.testing.assert_allclose(b.fits[name].gain_relative_error, a.fits[name].gain_relative_error, rtol=0.01)


def open_loop_record(u1, u2, ts=0.25, pre=40):
    """Plant G1 driven open loop by given input sequences after `pre` samples of rest."""
    g = [[TransferElement.first_order(12.8, 16.7, 1.0), TransferElement.first_order(-18.9, 21.0, 3.0)],
         [TransferElement.first_order(6.6, 10.9, 7.0), TransferElement.first_order(-19.4, 14.4, 3.0)]]
    u = np.zeros((pre + len(u1), 2))
    u[pre:, 0], u[pre:, 1] = u1, u2
    y = simulate_zoh(g, u, ts)
    t = np.arange(len(u)) * ts
    return Record.from_arrays(t, u[:, 0], u[:, 1], y[:, 0], y[:, 1], t0=t[pre])


def test_collinear_inputs_give_warnings_not_a_confident_model():
    # u2 a scaled copy of u1: the record determines only g_i1 + 0.5 g_i2.  The fit is exact either
    # way (here it returns g21 and g22 swapped and rescaled), so only the inputs can tell.
    square = np.sign(np.sin(2 * np.pi * np.arange(512) * 0.25 / 12.0))
    record = open_loop_record(0.1 * square, 0.05 * square)
    result = identify(record, structure='fo1', transient='off')
    assert result.input_correlation == pytest.approx(1.0)
    assert not result.ok
    assert result.reasons[0].startswith('u1 and u2 move together over the window (corr 1.0000)')


def test_distinct_inputs_give_no_warning():
    rng = np.random.default_rng(4)
    prbs1 = np.repeat(np.sign(rng.standard_normal(64)), 8) * 0.1
    prbs2 = np.repeat(np.sign(rng.standard_normal(64)), 8) * 0.1
    result = identify(open_loop_record(prbs1, prbs2), structure='fo1', transient='off')
    assert result.ok and result.warnings == []
    assert result.input_correlation == pytest.approx(np.corrcoef(prbs1, prbs2)[0, 1], abs=1e-9)


def test_a_model_the_bounds_cannot_hold_is_reported_not_returned_silently(relay_record):
    # The true delays (1 to 7 s) are outside a delay box of [0, 0.2] s.
    result = identify(relay_record('G1'), structure='fo1', transient='off', bounds=Bounds(delay=(0.0, 0.2)))
    assert any('delay at the search bound' in w for w in result.warnings)


def test_fixed_delays_are_held(relay_record):
    fixed = {'g11': 1.0, 'g12': 3.0, 'g21': 7.0, 'g22': 3.0}
    result = identify(relay_record('G1'), structure='fo1', transient='off', fixed_delays=fixed)
    assert {k: result.models[k].delay for k in ELEMENTS} == fixed
    assert result.ok


def test_a_constant_input_is_refused(relay_record):
    rec = relay_record('G1')
    frozen = Record.from_arrays(rec.t, rec.u[:, 0], np.full(len(rec.t), 0.3), rec.y[:, 0], rec.y[:, 1], t0=rec.t0)
    with pytest.raises(IdentificationError, match='u2 is constant over the window'):
        identify(frozen)


def test_a_window_too_short_is_refused(relay_record):
    with pytest.raises(IdentificationError, match='the window holds 20 samples'):
        identify(relay_record('G1'), window=5.0)


@pytest.mark.parametrize('kwargs, match', [
    (dict(structure='fo3'), 'structure must be one of'),
    (dict(criterion='iae'), 'criterion must be one of'),
    (dict(samples=8), r'samples \(blocks M of the window\) must be an integer >= 16; got 8'),
    (dict(samples=2.5), 'must be an integer'),
    (dict(rest_before=(0, 0, 1)), 'rest_before must be four finite numbers'),
    (dict(window=-1.0), 'window must be a positive length'),
    (dict(fixed_delays={'g1x': 1.0}), 'unknown element'),   # g13 is one of 3 loops: identify refuses it on 2
    (dict(fixed_delays={'g12': -1.0}), 'fixed delay of g12 must be >= 0'),
    (dict(transient='maybe'), 'transient must be one of'),
    (dict(restarts=-1), 'restarts must be an integer >= 0; got -1'),
    (dict(restarts=True), 'restarts must be an integer'),
    (dict(noise_model='arx'), "noise_model must be one of auto, off; got 'arx'"),
])
def test_invalid_options_name_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        IdentificationOptions(**kwargs)


def test_invalid_bounds_name_the_value():
    with pytest.raises(ValueError, match=r'bounds.order must be \(low, high\)'):
        Bounds(order=(1.5, 0.5))


def test_blocks_wider_than_a_sample_keep_the_inputs_within_block_variation(relay_record, truth):
    # M = 256 blocks of two samples.  Evaluated on sub-blocks of one sample the held inputs stay
    # exact; averaged to one value per block (oversample=1) they cost tens of percent
    # (paper-method.md, fact 10).
    exact = identify(relay_record('G1'), structure='fo1', samples=256)
    assert exact.block_width == pytest.approx(0.5)
    assert_accurate(exact, truth('G1'), e_f=0.1, gain=0.1)
    coarse = identify(relay_record('G1'), structure='fo1', samples=256, oversample=1, transient='off')
    worst = max(frequency_error(coarse.models[k], truth('G1')[k]) for k in ELEMENTS)
    assert worst > 5.0


def test_progress_reports_every_stage_in_order(relay_record):
    seen = []
    result = identify(relay_record('G1'), structure='auto', progress=lambda stage, f: seen.append((stage, f)))
    stages = [s for s, _ in seen]
    fractions = [f for _, f in seen]
    assert stages[0] == 'y1 window fo1: screening' and stages[-1] == 'done' and fractions[-1] == 1.0
    assert fractions == sorted(fractions) and all(0.0 <= f <= 1.0 for f in fractions)
    assert 'y2 record fo1: fine refinement' in stages and 'y1 window fo1: coarse refinement' in stages
    # auto fits fo2 only where fo1 leaves structured residuals: not on the exact G1 record
    assert not any('fo2' in s for s in stages) and result.structure == 'fo1'
    # y2 starts half-way: each output is half of the work; the record fit starts after the window fit
    assert dict(seen)['y2 window fo1: screening'] == 0.5
    assert 0.0 < dict(seen)['y1 record fo1: screening'] < 0.5


def test_the_steady_levels_of_the_g1_record_are_static_equations_of_the_true_gains(relay_record):
    # G1's record rests at 0, steps loop 1 at 10 s and loop 2 at 110 s: the level before t0 is
    # found (the one after loop 1's step still creeps by more than 1e-4 and is left out), and
    # its static equation holds for the true G(0) to the creep that is left.
    from fracid_ros.core.preparation import static_rows, steady_spans
    record = relay_record('G1')
    spans = steady_spans(record, float(record.t[0]), record.t0)
    assert len(spans) == 1 and 200.0 < spans[0][0] < spans[0][1] <= record.t0
    du, dy, weight, segment = static_rows(record, spans, record.u[0], record.y[:4].mean(axis=0))
    assert segment.tolist() == [0]
    g0 = np.array([[12.8, -18.9], [6.6, -19.4]])
    np.testing.assert_allclose(du @ g0.T, dy, rtol=0, atol=3e-4 * np.abs(dy).max())
    assert weight[0] == pytest.approx(0.25 ** 2 * 270)


@pytest.mark.slow   # about 40 s: FRACID_SLOW=1 (the sample TRMS bag's fit runs in test_offline_bags)
def test_the_trms_static_gains_match_the_simulators_linearisation():
    # The shipped TRMS experiment (settle, probe steps, small relays): without the static
    # equations of its two steady levels both yaw paths came out with the wrong sign.
    trms = pytest.importorskip('trms_sim.trms')
    from relay_pid.experiment import run_relay_experiment
    from relay_pid.presets import get_preset, make_controller
    preset = get_preset('TRMS')
    plant = trms.TrmsPlant(sample_time=preset['sample_time'])
    arr = run_relay_experiment(plant, make_controller(preset), preset['duration'],
                               preset['t0']).as_array()
    result = identify(Record.from_dataset_array(arr[:, arr[0] >= 57.0 - 1e-9]))
    # The verdict is honest about this plant: nonlinear and lightly damped, its record does not
    # determine the resonances (issue of the TRMS resonance); the static gains it does.
    assert not result.ok and any('uncertain' in r for r in result.reasons)
    gains = {g: result.models[g].static_gain() for g in ELEMENTS}
    # the exact linearisation at the operating point: G(0) = [[0.404, -0.024], [-1.674, 5.531]]
    assert gains['g11'] == pytest.approx(0.404, rel=0.02)
    # g21 within 10 %: the two yaw paths' responses are nearly collinear on this record (corr
    # 0.998), and the nonlinear plant's best linear fit trades their static gains a little.
    assert gains['g21'] == pytest.approx(-1.674, rel=0.10)
    assert gains['g22'] == pytest.approx(5.531, rel=0.05)
    assert -0.06 < gains['g12'] < -0.01
