"""Plants of n loops: records of c inputs and c outputs, and all c^2 elements from one relay run."""

import json
from pathlib import Path
import sys

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.identification import _output_problem
from fracid_ros.core.identification import element_names
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.preparation import prepare
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.record import Record
import numpy as np
import pytest

# the generators of the n x n benchmark: random plants, the Ogunnaike-Ray column, their relay runs
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / 'benchmarks'))
from square import column  # noqa: E402
from square import random_plant  # noqa: E402


def worst_error(result, elements):
    n = len(elements)
    return max(frequency_error(result.models[f'g{i + 1}{j + 1}'], elements[i][j]) for i in range(n) for j in range(n))


def test_a_record_of_three_loops_round_trips_through_csv_and_the_dataset_array(tmp_path):
    rng = np.random.default_rng(3)
    t = 0.5 * np.arange(64)
    record = Record.from_signals(t, rng.standard_normal((64, 3)), rng.standard_normal((64, 3)), t0=10.0)
    assert record.channels == 3 and record.u.shape == (64, 3)
    array = record.as_array()
    assert array.shape == (8, 64)                      # t, u1..u3, y1..y3, relay
    back = Record.from_dataset_array(array)
    np.testing.assert_array_equal(back.u, record.u)
    np.testing.assert_array_equal(back.y, record.y)
    path = tmp_path / 'three.csv'
    record.to_csv(path)
    assert path.read_text().splitlines()[0] == 't,u1,u2,u3,y1,y2,y3,relay'
    again = Record.from_csv(path)
    np.testing.assert_array_equal(again.as_array(), array)
    # a TITO record reads and writes as before
    tito = Record.from_signals(t, record.u[:, :2], record.y[:, :2], t0=10.0)
    tito.to_csv(path)
    assert path.read_text().splitlines()[0] == 't,u1,u2,y1,y2,relay'
    assert Record.from_csv(path).channels == 2


def test_records_of_loops_that_do_not_match_are_refused_naming_what_is_missing(tmp_path):
    t = np.arange(32.0)
    with pytest.raises(InvalidRecordError, match=r'as many outputs as inputs.*3 input\(s\) and 2 output'):
        Record.from_signals(t, np.zeros((32, 3)), np.zeros((32, 2)), t0=5.0)
    path = tmp_path / 'short.csv'
    path.write_text('t,u1,u2,u3,y1,y2,relay\n' + ''.join(f'{k},0,0,0,0,0,{int(k >= 5)}\n' for k in range(32)))
    with pytest.raises(InvalidRecordError, match=r'missing column\(s\) y3.*t,u1..u3,y1..y3'):
        Record.from_csv(path)
    with pytest.raises(InvalidRecordError, match=r'\(2c \+ 2\) x n'):
        Record.from_dataset_array(np.zeros((7, 32)))


def test_gains_and_conditional_costs_are_the_least_squares_fit_on_every_path():
    elements, record = random_plant(3, 5)
    options = IdentificationOptions(structure='fo1')
    data = prepare(record, options).problems['record']
    problem = _output_problem(data, 1, 'fo1', options, (0.2, 600.0), (0.0, 30.0))
    rng = np.random.default_rng(0)
    thetas = [problem.paths[j].feasible(rng.uniform(problem.paths[j].lower, problem.paths[j].upper, (4, 3)))
              for j in range(3)]
    responses = [problem.responses(j, thetas[j]) for j in range(3)]
    weighted = [problem.weighted(r) for r in responses]
    # the gains of three paths: the normal equations of the three weighted columns
    gains = problem.gains(*responses)
    for p in range(4):
        columns = np.column_stack([w[p] for w in weighted])
        expected, *_ = np.linalg.lstsq(columns, problem.wy, rcond=None)
        np.testing.assert_allclose(gains[p], expected, rtol=1e-7)
    # the cost of each candidate of path 2 with paths 0 and 1 fixed: the residual of all three
    fixed = [responses[0][1], responses[1][2]]
    costs = problem.conditional_costs(responses[2], fixed)
    for p in range(4):
        columns = np.column_stack([weighted[0][1], weighted[1][2], weighted[2][p]])
        coef, *_ = np.linalg.lstsq(columns, problem.wy, rcond=None)
        residual = problem.wy - columns @ coef
        assert costs[p] == pytest.approx(residual @ residual, rel=1e-7)
    # with nothing fixed, one column alone
    alone = problem.conditional_costs(responses[2], [])
    a = weighted[2][0]
    assert alone[0] == pytest.approx(problem.wy @ problem.wy - (a @ problem.wy) ** 2 / (a @ a), rel=1e-9)


@pytest.mark.parametrize('loops, structure, lag_pairs', [(3, 'fo1', ()), (3, 'fo1/fo2/fo1', ('g22',)), (3, 'fo2', ()),
                                                          (2, 'fo1', ()), (2, 'fo2', ()), (2, 'fo1/fo2', ('g22',))])
def test_paths_evaluated_together_give_their_columns_and_derivatives_to_the_bit(loops, structure, lag_pairs):
    # the stacked evaluation of an output's paths (one transform per stack) is the per-path one,
    # on a coarse grid (stacked) and the full one (path by path beyond STACKED_POINTS), with
    # input-level steps and with a lag pair's tied delay; TITO too, whose fits use it
    elements, record = random_plant(loops, 2)
    options = IdentificationOptions(structure='auto', lag_pairs=lag_pairs)
    data = prepare(record, options).problems['record']
    full = _output_problem(data, 1, structure, options, (0.2, 600.0), (0.0, 30.0))
    stepped = OutputProblem(full.rows, full.inputs, full.h, full.paths, full.static, full.levels,
                            np.ones(full.segments, bool), tied=full.tied)
    rng = np.random.default_rng(4)
    for problem in (full.coarsened(8, free_levels=False), stepped.coarsened(4), full):
        for starts in (1, 5):
            x = rng.uniform(problem.lower(), problem.upper(), (starts, problem.size))
            parts = problem.split(problem.feasible(x))
            together = problem.paths_columns_and_derivatives(parts)
            for j, part in enumerate(parts):
                y, dy = problem.columns_and_derivatives(j, part)
                assert np.array_equal(together[j][0], y, equal_nan=True)
                assert np.array_equal(together[j][1], dy, equal_nan=True)


def test_the_nine_elements_of_a_three_by_three_column_come_from_one_relay_run():
    # The Ogunnaike-Ray column with g33 a first-order lag: the column's own g33 has a zero, which
    # neither model structure holds (on it the single pole leaves 0.1 % of y3's energy, and g31 and g32
    # trade their time constants for it; benchmarks/square.py --column).
    elements, record = column(first_order_g33=True)
    result = identify(record, structure='fo1')
    assert result.channels == 3 and list(result.models) == list(element_names(3))
    assert worst_error(result, elements) < 0.1
    for i in range(3):
        for j in range(3):
            assert result.models[f'g{i + 1}{j + 1}'].static_gain() == pytest.approx(
                elements[i][j].static_gain(), rel=1e-3)
    data = json.loads(json.dumps(result.to_json()))
    assert set(element_names(3)) <= set(data) and set(data['uncertainty']) == set(element_names(3))
    assert set(data['fit']) == {'y1', 'y2', 'y3'}
    assert len(result.summary().splitlines()) >= 9 and result.summary().startswith('g11(s) = ')
    assert all(f.fit_percent > 99.9 for f in result.fits.values())
    # the inputs' correlation matrix over the window: symmetric, unit diagonal, its largest
    # entry the pair that input_correlation names
    corr = np.array(data['diagnostics']['input_correlations'])
    assert corr.shape == (3, 3) and np.allclose(corr, corr.T) and np.allclose(np.diag(corr), 1.0)
    off = np.abs(corr - np.eye(3))
    assert off.max() == pytest.approx(abs(result.input_correlation))


@pytest.mark.parametrize('n, seed', [(1, 0), (3, 2), (3, 3)])
def test_random_plants_of_one_and_three_loops_are_identified(n, seed):
    elements, record = random_plant(n, seed)
    result = identify(record, structure='fo1')
    assert result.channels == n and result.ok
    assert worst_error(result, elements) < 1.0


def test_a_three_loop_fit_in_a_wrong_valley_is_not_ok():
    # Of eight random 3 x 3 plants (benchmarks/square.py) one fit of y1 stays in a valley that
    # leaves 0.11 % of its relay window: g13, its weakest path, 118 % off.  Its band says so.
    elements, record = random_plant(3, 1)
    result = identify(record, structure='fo1')
    assert frequency_error(result.models['g13'], elements[0][2]) > 10.0
    assert not result.ok and any(r.startswith('g13: the frequency response is uncertain') for r in result.reasons)


def test_names_of_elements_the_record_does_not_have_are_refused():
    elements, record = random_plant(1, 0)
    with pytest.raises(IdentificationError, match=r'fixed_delays names g22, which a record of 1 loops'):
        identify(record, structure='fo1', fixed_delays={'g22': 1.0})
    with pytest.raises(IdentificationError, match=r'rest_before must be 2 finite numbers \(u1..u1, y1..y1\)'):
        identify(record, structure='fo1', rest_before=(0.0, 0.0, 0.0, 0.0))
