"""
Robust design from the model's uncertainty bands: the worst-case Ms against closed forms and sampling.

The worst case of one loop's sensitivity over discs about the elements (every element anywhere in
its disc, independently) has closed forms where one element is free (SISO:
``max |1/(1 + L + delta C)| = 1/(|1 + L| - r|C|)``); with all four elements of a TITO plant free
it is checked against dense sampling of the discs' boundaries refined by a local search.
"""

import itertools
import json

from fracid_ros import tune_cli
from fracid_ros.core import tuning
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.robustness import _sensitivities
from fracid_ros.core.robustness import loop_sensitivities
import numpy as np
import pytest
from scipy import optimize
from trms_sim.linear import plant_spec


def _random_loops(n, nw, seed, relative):
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(n, n, nw)) + 1j * rng.normal(size=(n, n, nw))
    c = rng.normal(size=(n, 1, nw)) + 1j * rng.normal(size=(n, 1, nw))
    return g, c, relative * np.abs(g)


def g1_models():
    out = {}
    for i, row in enumerate(plant_spec('g1').elements):
        for j, e in enumerate(row):
            out[f'g{i + 1}{j + 1}'] = FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients,
                                                      e.den_orders, e.delay)
    return out


@pytest.fixture(scope='module')
def g1():
    from relay_pid.presets import get_preset
    return g1_models(), tuning.LoopSettings.from_preset(get_preset('G1'))


# ------------------------------------------------------------------ the worst case against closed forms

@pytest.mark.parametrize('r', [0.0, 0.05, 0.3, 0.9])
def test_one_loop_worst_case_is_one_over_distance_to_minus_one_less_r_c(r):
    rng = np.random.default_rng(3)
    nw = 50
    g = (rng.normal(size=(1, 1, nw)) + 1j * rng.normal(size=(1, 1, nw)))
    c = rng.normal(size=(1, 1, nw)) + 1j * rng.normal(size=(1, 1, nw))
    radius = np.full((1, 1, nw), r)
    got = tuning.worst_case_sensitivities(g, c, radius)[0, 0]
    margin = np.abs(1.0 + g[0, 0] * c[0, 0]) - r * np.abs(c[0, 0])
    expected = np.where(margin > 0, 1.0 / margin, np.inf)
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_two_loops_with_only_g11_uncertain_is_the_closed_form_of_the_effective_loop():
    # 1/S_1 = 1 + c1 g11 - c1 c2 g12 g21 / (1 + c2 g22): linear in g11, so max |S_1| = 1/(|1/S_1| - r |c1|)
    g, c, _ = _random_loops(2, 40, 5, 0.0)
    radius = np.zeros((2, 2, 40))
    radius[0, 0] = 0.1 * np.abs(g[0, 0])
    s1, _, _ = _sensitivities(g, c[0], c[1])
    margin = 1.0 / s1[0] - radius[0, 0] * np.abs(c[0, 0])
    got = tuning.worst_case_sensitivities(g, c, radius)[0, 0]
    np.testing.assert_allclose(got, np.where(margin > 0, 1.0 / margin, np.inf), rtol=1e-10)


def _refined_brute_force(g, c, radius, loop, points=12):
    """max |S_loop| over the four discs' boundaries: a grid of phases, then a local search from the best."""
    phases = 2 * np.pi * np.arange(points) / points
    grid = np.array(list(itertools.product(phases, repeat=4)))            # (P, 4)
    unit = np.exp(1j * grid).T.reshape(2, 2, -1)                            # (2, 2, P)
    best = []
    for k in range(g.shape[-1]):
        gk = g[:, :, k, None] + radius[:, :, k, None] * unit
        s = _sensitivities(gk, c[0, :, k], c[1, :, k])[loop]
        start = grid[int(np.argmax(s))]

        def neg(theta, k=k):
            d = radius[:, :, k] * np.exp(1j * np.asarray(theta)).reshape(2, 2)
            return -float(_sensitivities((g[:, :, k] + d)[:, :, None], c[0, :, k], c[1, :, k])[loop][0])
        with np.errstate(invalid='ignore'):     # a simplex on a singular plant compares inf with inf
            res = optimize.minimize(neg, start, method='Nelder-Mead', options={'xatol': 1e-9, 'fatol': 1e-12})
        best.append(max(-res.fun, float(np.max(s))))
    return np.array(best)


@pytest.mark.parametrize('relative', [0.05, 0.2])
def test_two_loops_worst_case_agrees_with_sampling_all_four_discs(relative):
    g, c, radius = _random_loops(2, 12, 11, relative)
    got = tuning.worst_case_sensitivities(g, c, radius, passes=4)
    for loop in (0, 1):
        brute = _refined_brute_force(g, c, radius, loop)
        # where sampling finds a plant on the stability boundary (|S| beyond 1e6), the worst case is unbounded
        singular = brute > 1e6
        assert np.array_equal(np.isinf(got[loop, 0]), singular), (got[loop, 0], brute)
        np.testing.assert_allclose(got[loop, 0][~singular], brute[~singular], rtol=1e-3)
    if relative == 0.2:
        assert np.any(np.isinf(got)), 'the wider discs should reach a singular plant somewhere'


def test_three_loops_worst_case_is_reached_in_the_discs_and_beats_sampling_and_local_search():
    g, c, radius = _random_loops(3, 16, 2, 0.05)
    got, delta = tuning.worst_case_sensitivities(g, c, radius, passes=4, perturbations=True)
    finite = np.isfinite(got[:, 0])
    assert np.mean(finite) > 0.8
    # attained: each loop's maximiser lies in the discs and gives the value reported
    for i in range(3):
        assert np.all(np.abs(delta[i][..., 0, :]) <= radius * (1 + 1e-9))
        s, _ = loop_sensitivities(g + delta[i][:, :, 0, :], c)
        np.testing.assert_allclose(s[i, 0][finite[i]], got[i, 0][finite[i]], rtol=1e-9)
    # and not a poor local maximum: above 200 random plants of the discs' boundaries, the best refined locally
    rng = np.random.default_rng(0)
    sampled = np.zeros((3, 16))
    best_theta = np.zeros((3, 16, 9))
    for _ in range(200):
        theta = 2 * np.pi * rng.random(radius.shape)
        s, _ = loop_sensitivities(g + radius * np.exp(1j * theta), c)
        better = s[:, 0] > sampled
        sampled = np.where(better, s[:, 0], sampled)
        best_theta = np.where(better[..., None], np.moveaxis(theta.reshape(9, 16), 0, -1)[None], best_theta)
    # four passes reach the local search's maximum where |S| is of a size that Ms limits are (< 3);
    # near the stability boundary the ascent converges more slowly, so 32 passes there
    converged = tuning.worst_case_sensitivities(g, c, radius, passes=32)
    for i in range(3):
        for k in np.flatnonzero(finite[i])[:1]:
            def neg(th, i=i, k=k):
                d = radius[:, :, k] * np.exp(1j * np.asarray(th)).reshape(3, 3)
                return -float(loop_sensitivities((g[:, :, k] + d)[:, :, None], c[:, :, k:k + 1])[0][i, 0, 0])
            res = optimize.minimize(neg, best_theta[i, k], method='Nelder-Mead',
                                    options={'xatol': 1e-8, 'fatol': 1e-12, 'maxiter': 2000})
            assert converged[i, 0, k] >= -res.fun * (1 - 1e-5), (i, k, converged[i, 0, k], -res.fun)
            if got[i, 0, k] < 3.0:
                assert got[i, 0, k] >= -res.fun * (1 - 1e-4), (i, k, got[i, 0, k], -res.fun)
    assert np.all(got[:, 0][finite] >= sampled[finite] * (1 - 1e-12))


@pytest.mark.parametrize('n', [2, 3])
def test_zero_radius_is_the_nominal_sensitivity_bit_for_bit(n):
    g, c, _ = _random_loops(n, 30, 7, 0.0)
    got = tuning.worst_case_sensitivities(g, c, np.zeros(g.shape))
    if n == 2:
        s1, s2, _ = _sensitivities(g, c[0], c[1])
        nominal = np.stack([s1, s2])
    else:
        nominal, _ = loop_sensitivities(g, c)
    assert np.array_equal(got, nominal)


def test_an_unbounded_radius_makes_the_worst_case_infinite_at_that_frequency_only():
    g, c, radius = _random_loops(2, 10, 1, 0.01)
    radius[0, 1, 4] = np.inf
    got = tuning.worst_case_sensitivities(g, c, radius)
    assert np.all(np.isinf(got[:, 0, 4]))
    assert np.all(np.isfinite(np.delete(got[:, 0], 4, axis=-1)))


def test_plants_inside_a_relative_band_have_ms_at_most_the_worst_case(g1):
    # each element's gain scaled by 1 +- 5 %: each sampled element is (1 +- 0.05) G_d, on the band's edge
    from dataclasses import replace
    models, loops = g1
    pids = (loops.pids[0].with_gains(0.5, 0.06, 0.2), loops.pids[1].with_gains(-0.09, -0.017, -0.15))
    designed = loops.with_pids(pids)
    bands = tuning.UncertaintyBands.relative(models, 0.05)
    worst = tuning.worst_case(models, designed, bands)
    nominal = tuning.robustness(models, designed).ms
    peaks = []
    for signs in ((1, 1, 1, 1), (-1, -1, -1, -1), (1, -1, -1, 1), (-1, 1, 1, -1)):      # g11, g12, g21, g22
        scaled = {name: replace(m, num_coefficients=tuple((1 + 0.05 * sg) * v for v in m.num_coefficients))
                  for (name, m), sg in zip(sorted(models.items()), signs)}
        peaks.append(tuning.robustness(scaled, designed).ms)
    peaks = np.array(peaks)
    assert np.all(peaks <= np.array(worst.ms) + 1e-9)
    assert np.all(np.array(worst.ms) > np.array(nominal)) and np.all(peaks.max(axis=0) > np.array(nominal))
    assert worst.robustly_stable


# ------------------------------------------------------------------ the bands

def test_bands_interpolate_the_relative_radius_in_log_frequency_and_hold_it_beyond():
    models = g1_models()
    w = np.array([0.0, 0.01, 0.1, 1.0])
    g11 = models['g11']
    rho = np.array([0.02, 0.02, 0.04, 0.08])
    bands = tuning.UncertaintyBands({'g11': w}, {'g11': rho * np.abs(g11.frequency_response(w))})
    got = bands.relative_radius('g11', g11, [0.005, 0.01, np.sqrt(0.1), 10.0])
    np.testing.assert_allclose(got, [0.02, 0.02, 0.06, 0.08], rtol=1e-12)
    unbounded = tuning.UncertaintyBands({'g11': w}, {'g11': [0.1, 0.1, 1e300, 0.1]})
    got = unbounded.relative_radius('g11', g11, [0.01, 0.05, 0.1, 0.5, 1.0])
    assert np.isfinite(got[0]) and np.all(np.isinf(got[1:4])) and np.isfinite(got[4])


def test_bands_come_from_the_model_message_values_and_name_what_is_missing():
    values = {'g11.band_frequencies': [0.0, 1.0], 'g11.band_radius': [0.1, 0.2], 'g12.delay': 1.0}
    bands = tuning.UncertaintyBands.from_values(values)
    assert bands.missing(tuning.ELEMENTS) == ('g12', 'g21', 'g22')
    with pytest.raises(ValueError, match='g12 has only one'):
        tuning.UncertaintyBands.from_values({'g12.band_radius': [0.1]})
    with pytest.raises(ValueError, match='as many radii as frequencies'):
        tuning.UncertaintyBands({'g11': [0.0, 1.0]}, {'g11': [0.1]})
    with pytest.raises(ValueError, match='radii must be >= 0'):
        tuning.UncertaintyBands({'g11': [0.0, 1.0]}, {'g11': [0.1, -1.0]})


# ------------------------------------------------------------------ the design

def test_robust_design_needs_bands_and_names_the_missing_elements(g1):
    models, loops = g1
    options = tuning.DesignOptions(robust=True, maxiter=2)
    with pytest.raises(ValueError, match='needs the model.s uncertainty bands'):
        tuning.design(models, loops, options)
    partial = tuning.UncertaintyBands.relative({'g11': models['g11']}, 0.01)
    with pytest.raises(ValueError, match='no uncertainty band for g12, g21, g22'):
        tuning.design(models, loops, options, bands=partial)


def test_robust_design_refuses_a_band_that_is_unbounded_on_the_grid(g1):
    models, loops = g1
    bands = tuning.UncertaintyBands.relative(models, 0.01, frequencies=(0.0, 0.1, 1.0))
    radius = dict(bands.radius)
    radius['g21'] = np.array([radius['g21'][0], 1e300, radius['g21'][2]])
    bands = tuning.UncertaintyBands(bands.frequencies, radius)
    with pytest.raises(ValueError, match=r'robust design refused: .*unbounded.*g21 at'):
        tuning.design(models, loops, tuning.DesignOptions(robust=True, maxiter=2), bands=bands)


def test_zero_bands_give_the_nominal_design_exactly_and_a_point_interval(g1):
    models, loops = g1
    options = tuning.DesignOptions(maxiter=3, popsize=6, band_draws=4)
    nominal = tuning.design(models, loops, options)
    zero = tuning.design(models, loops, tuning.DesignOptions(maxiter=3, popsize=6, band_draws=4, robust=True),
                         bands=tuning.UncertaintyBands.relative(models, 0.0))
    assert [p.as_dict() for p in zero.pids] == [p.as_dict() for p in nominal.pids]
    # the grids are equal bit for bit (test above); the peaks' refinements differ in round-off only
    np.testing.assert_allclose(zero.new.worst_case.ms, nominal.new.robustness.ms, rtol=1e-13)
    spread = zero.new.iae_interval
    assert spread.low == spread.high == nominal.new.performance.iae
    assert 'worst_case' not in nominal.to_dict()['new'] and 'robust' not in nominal.to_dict()['options']


def test_robust_design_holds_the_worst_case_ms_that_the_nominal_design_exceeds(g1):
    models, loops = g1
    bands = tuning.UncertaintyBands.relative(models, 0.08)
    nominal = tuning.design(models, loops, tuning.DesignOptions(maxiter=3, popsize=6, band_draws=6), bands=bands)
    robust = tuning.design(models, loops, tuning.DesignOptions(maxiter=3, popsize=6, band_draws=6, robust=True),
                           bands=bands)
    assert nominal.ok and max(nominal.new.worst_case.ms) > 1.6
    assert robust.ok and max(robust.new.worst_case.ms) <= 1.6 and max(robust.new.robustness.ms) <= 1.6
    for result in (nominal, robust):
        spread = result.new.iae_interval
        assert spread.total_low <= result.new.performance.iae_total <= spread.total_high
        assert spread.total_high > spread.total_low and spread.draws == 6 and spread.unstable == 0
    data = robust.to_dict()
    assert data['options']['robust'] and len(data['new']['worst_case']['ms']) == 2
    assert data['new']['iae_interval']['total_high'] == robust.new.iae_interval.total_high
    # a worst-case Ms over the limit is a reason, named by loop, where the nominal one is within it
    limit = 0.5 * (robust.new.robustness.ms[0] + robust.new.worst_case.ms[0])
    tight = tuning.evaluate(models, loops, robust.pids, tuning.DesignOptions(robust=True, ms_max=limit), bands=bands)
    assert not tight.feasible and tight.reasons[0].startswith('loop 1: worst-case Ms over the uncertainty band')


# ------------------------------------------------------------------ fracid tune --robust

def _run(argv):
    import argparse
    parser = argparse.ArgumentParser()
    parser.add_argument('--debug', action='store_true')
    tune_cli.add_arguments(parser)
    return tune_cli.run(parser.parse_args(argv))


def test_fracid_tune_robust_reads_the_model_json_uncertainty_and_reports_the_interval(tmp_path, capsys):
    models = g1_models()
    doc = {name: m.to_dict() for name, m in models.items()}
    path = tmp_path / 'g1.model.json'
    path.write_text(json.dumps(doc))
    assert _run([str(path), '--preset', 'g1', '--robust', '--maxiter', '2']) == 2
    assert 'needs the model\'s uncertainty bands' in capsys.readouterr().err
    w = [0.0, 0.01, 0.1, 1.0]
    doc['uncertainty'] = {name: {'frequencies': w, 'radius': list(0.05 * np.abs(m.frequency_response(np.array(w)))),
                                 'relative': [0.05] * 4, 'w_c': 1.0} for name, m in models.items()}
    path.write_text(json.dumps(doc))
    out, png = tmp_path / 'tune.json', tmp_path / 'tune.png'
    assert _run([str(path), '--preset', 'g1', '--robust', '--maxiter', '2', '--band-draws', '4',
                 '--json', str(out), '--figure', str(png)]) == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    printed = capsys.readouterr().out
    assert 'Ms wc' in printed and 'over 4 plants in the uncertainty band' in printed
    data = json.loads(out.read_text())
    assert max(data['new']['worst_case']['ms']) <= 1.6 and data['options']['robust']
    low, high = data['new']['iae_interval']['total_low'], data['new']['iae_interval']['total_high']
    assert low <= data['new']['iae_total'] <= high
