"""Elements with a zero: two fractional lags in parallel with one delay (``lag_pairs``)."""

from pathlib import Path
import sys

from fracid_ros.core.errors import InvalidModelError
from fracid_ros.core.identification import _output_problem
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import static_gain_error
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.preparation import prepare
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.solver import _residuals_and_jacobian
import numpy as np
import pytest
from trms_sim.linear import TransferElement

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / 'benchmarks'))
from square import relay_run  # noqa: E402


def lead_lag(gain, t_zero, t_fast, t_slow, delay):
    """:math:`K (T_z s + 1) e^{-Ls} / ((T_f s + 1)(T_s s + 1))`, a rational element with a zero."""
    return TransferElement((gain * t_zero, gain), (1.0, 0.0), (t_fast * t_slow, t_fast + t_slow, 1.0),
                           (2.0, 1.0, 0.0), delay)


def test_parallel_is_the_sum_of_the_two_models_as_one_ratio():
    first = FractionalModel.single_pole(1.5, 2.0, 0.7, 1.0, 0.4)
    second = FractionalModel.single_pole(-0.6, 9.0, 1.2, 1.0, 0.4)
    pair = FractionalModel.parallel(first, second)
    w = np.logspace(-3, 2, 41)
    assert np.allclose(pair.frequency_response(w), first.frequency_response(w) + second.frequency_response(w),
                       rtol=1e-12, atol=1e-15)
    assert pair.static_gain() == pytest.approx(0.9, rel=1e-14)
    assert pair.num_orders == (1.2, 0.7, 0.0) and pair.den_orders == (pytest.approx(1.9), 1.2, 0.7, 0.0)
    # the partial fractions of a rational lead-lag give back its own ratio, equal orders merged
    merged = FractionalModel.lag_pair(0.45, 4.0, 1.0, 0.42, 18.0, 1.0, 1.0)
    assert merged.num_orders == (1.0, 0.0) and merged.den_orders == (2.0, 1.0, 0.0)
    assert merged.num_coefficients == pytest.approx((0.45 * 18.0 + 0.42 * 4.0, 0.87))
    assert merged.den_coefficients == pytest.approx((72.0, 22.0, 1.0))
    assert merged.structure == 'fo1+fo1'


def test_parallel_models_must_share_their_delay():
    with pytest.raises(InvalidModelError, match='share their delay; got 0.4 and 1.0'):
        FractionalModel.parallel(FractionalModel.single_pole(1, 2, 1, 1, 0.4),
                                 FractionalModel.single_pole(1, 3, 1, 1, 1.0))


@pytest.mark.parametrize('bad, match', [(('g3',), "unknown element 'g3'"), (('g11', 'g11'), 'names an element twice')])
def test_lag_pairs_refuses_what_is_not_an_element_once(bad, match):
    with pytest.raises(ValueError, match=match):
        IdentificationOptions(lag_pairs=bad)
    assert IdentificationOptions(lag_pairs='g11, g22').lag_pairs == ('g11', 'g22')


@pytest.fixture(scope='module')
def lead_lag_record():
    """One loop on a lead-lag plant (its zero between the two poles), P control, a relay from 40 s."""
    element = lead_lag(0.9, 6.0, 2.0, 11.0, 0.7)
    return element, relay_run([[element]], 0.1, [0.8], [0.2], [1.0], t0=40.0, window=90.0)


def test_a_tied_delay_has_exact_derivatives_in_the_joint_vector(lead_lag_record):
    _, record = lead_lag_record
    options = IdentificationOptions(structure='fo1', lag_pairs=('g11',))
    prep = prepare(record, options)
    problem = _output_problem(prep.problems['record'], 0, 'fo1', options, (0.2, 400.0), (0.0, 20.0))
    assert problem.tied == {1: 0} and problem.size == 5
    assert problem.names() == ('log_tau', 'order', 'delay', 'log_tau', 'order')
    x = np.array([np.log(2.5), 0.9, 0.8, np.log(9.0), 1.05])
    first, second = problem.split(x)
    assert second[-1] == first[-1] == 0.8                 # one delay, in the first lag's part
    assert np.array_equal(problem.join([first, second]), x)
    # Kaufman's Jacobian is linear in the columns' derivatives: the shared delay's column is the
    # sum of the two delays' columns of the same paths untied
    untied = OutputProblem(problem.rows, problem.inputs, problem.h, problem.paths, problem.static, problem.levels,
                           problem.steps)
    _, jac = _residuals_and_jacobian(problem, x[None])
    _, jac_untied = _residuals_and_jacobian(untied, np.append(x, 0.8)[None])
    np.testing.assert_allclose(jac[0, [0, 1, 3, 4]], jac_untied[0, [0, 1, 3, 4]], rtol=1e-12, atol=1e-15)
    assert np.allclose(jac[0, 2], jac_untied[0, 2] + jac_untied[0, 5], rtol=1e-12, atol=1e-15)
    assert np.abs(jac_untied[0, 5]).max() > 0.1 * np.abs(jac_untied[0, 2]).max()     # both lags move with it


def test_a_lead_lag_element_is_identified_exactly_as_a_lag_pair_and_not_by_one_pole(lead_lag_record):
    element, record = lead_lag_record
    pair = identify(record, structure='fo1', lag_pairs=('g11',))
    assert pair.ok, pair.reasons
    assert pair.models['g11'].structure == 'fo1+fo1'
    assert frequency_error(pair.models['g11'], element) < 0.5
    assert static_gain_error(pair.models['g11'], element) < 0.5
    params = pair.fits['y1'].parameters
    assert {'g11.lag2.gain', 'g11.lag2.tau', 'g11.lag2.order'} <= set(params) and 'g11.lag2.delay' not in params
    assert params['g11.delay'] == pytest.approx(0.7, abs=0.02)
    # the two lags are the partial fractions: the poles at 2 s and 11 s, residues of one sign
    assert sorted([params['g11.tau'], params['g11.lag2.tau']]) == [pytest.approx(2.0, rel=0.02),
                                                                  pytest.approx(11.0, rel=0.02)]
    # the band covers the element and is tight on this noise-free record
    band = pair.uncertainty['g11']
    assert band['max_relative'] < 0.1
    wc = band['w_c']
    radius = float(pair.band_radius('g11', wc)[0])
    assert np.isfinite(radius) and radius < 0.1 * abs(pair.models['g11'].frequency_response(np.array([wc]))[0])
    json_model = pair.to_json()['g11']
    assert FractionalModel.from_dict(json_model).frequency_response(np.array([0.3])) == pytest.approx(
        pair.models['g11'].frequency_response(np.array([0.3])))
    single = identify(record, structure='fo1')
    assert frequency_error(single.models['g11'], element) > 5 * frequency_error(pair.models['g11'], element)
    assert any('lag_pairs' in reason for reason in single.reasons) or not single.ok


def test_a_tito_output_with_one_lag_pair_keeps_its_other_path_and_is_exact():
    g21 = lead_lag(-0.8, 4.0, 1.5, 9.0, 0.5)
    elements = [[TransferElement.first_order(1.6, 3.0, 0.3, 0.9), TransferElement.first_order(0.5, 5.0, 1.0)],
                [g21, TransferElement.first_order(2.0, 2.0, 0.4, 1.1)]]
    record = relay_run(elements, 0.1, [0.35, 0.25], [0.2, 0.12], [1.0, -0.7], t0=50.0, window=110.0)
    result = identify(record, structure='fo1', lag_pairs=('g21',))
    errors = {name: frequency_error(result.models[name], elements[int(name[1]) - 1][int(name[2]) - 1])
              for name in ('g11', 'g12', 'g21', 'g22')}
    assert max(errors.values()) < 1.0, errors
    assert result.ok, result.reasons
    assert result.models['g21'].structure == 'fo1+fo1' and result.models['g22'].structure == 'fo1'


def test_the_command_line_and_the_identifier_node_set_lag_pairs():
    from fracid_ros import cli
    from fracid_ros.identifier_node import options_from_parameters
    args = cli.build_parser().parse_args(['identify', 'record.csv', '--lag-pair', 'g33', '--lag-pair', 'g12'])
    assert cli.options_from_args(args).lag_pairs == ('g33', 'g12')
    assert cli.options_from_args(cli.build_parser().parse_args(['identify', 'record.csv'])).lag_pairs == ()
    assert options_from_parameters({'lag_pairs': ['g33']}).lag_pairs == ('g33',)
    assert options_from_parameters({}).lag_pairs == ()
    with pytest.raises(ValueError, match="lag_pairs names an unknown element 'x'"):
        options_from_parameters({'lag_pairs': ['x']})


def test_a_lag_pair_result_crosses_to_a_child_process_and_back(lead_lag_record):
    import pickle
    _, record = lead_lag_record
    result = identify(record, structure='fo1', lag_pairs=('g11',))
    back = pickle.loads(pickle.dumps(result))
    w = np.array([0.05, 0.5])
    assert np.array_equal(back.band_radius('g11', w), result.band_radius('g11', w))
    # two near-equal orders are printed apart
    text = result.models['g11'].format()
    orders = [term.split('s^')[1] for term in text.split('/')[1].split(' + ') if 's^' in term]
    assert len(set(orders)) == len(orders)


def two_modes(k1, w1, z1, k2, w2, z2, delay):
    """:math:`(K_1 / (s^2/w_1^2 + 2 z_1 s/w_1 + 1) + K_2 / (s^2/w_2^2 + 2 z_2 s/w_2 + 1)) e^{-Ls}`, rational."""
    d1, d2 = np.array([1 / w1 ** 2, 2 * z1 / w1, 1.0]), np.array([1 / w2 ** 2, 2 * z2 / w2, 1.0])
    return TransferElement(tuple(np.polyadd(k1 * d2, k2 * d1)), (2.0, 1.0, 0.0), tuple(np.polymul(d1, d2)),
                           (4.0, 3.0, 2.0, 1.0, 0.0), delay)


@pytest.fixture(scope='module')
def two_mode_record():
    """One loop on an element with two lightly damped modes (0.8 rad/s, zeta 0.3; 3 rad/s, zeta 0.15)."""
    element = two_modes(1.0, 0.8, 0.3, 0.5, 3.0, 0.15, 0.3)
    return element, relay_run([[element]], 0.05, [0.5], [0.3], [1.0], t0=30.0, window=80.0)


def test_an_element_with_two_modes_is_identified_as_a_mode_pair_and_refused_as_one_double_pole(two_mode_record):
    element, record = two_mode_record
    single = identify(record, structure='fo2')
    assert not single.ok and any('mode_pairs' in reason for reason in single.reasons), single.reasons
    for structure in ('fo2', 'auto'):
        pair = identify(record, structure=structure, mode_pairs=('g11',))
        assert pair.ok, pair.reasons
        model = pair.models['g11']
        assert model.structure == 'fo2+fo2'
        assert frequency_error(model, element) < 1.0, structure
        assert static_gain_error(model, element) < 0.5
        params = pair.fits['y1'].parameters
        assert {'g11.mode2.gain', 'g11.mode2.tau1', 'g11.mode2.order1'} <= set(params)
        assert 'g11.mode2.delay' not in params and params['g11.delay'] == pytest.approx(0.3, abs=0.02)
    # both peaks, where a single double pole misses one
    w = np.array([0.8, 3.0])
    assert np.abs(model.frequency_response(w)) == pytest.approx(np.abs(element.frequency_response(w)), rel=0.01)
    assert frequency_error(single.models['g11'], element) > 20 * frequency_error(model, element)


def test_mode_pairs_are_checked_and_set_from_the_command_line_and_the_node():
    from fracid_ros import cli
    from fracid_ros.identifier_node import options_from_parameters
    with pytest.raises(ValueError, match='g11 is in both lag_pairs and mode_pairs'):
        IdentificationOptions(lag_pairs=('g11',), mode_pairs=('g11', 'g22'))
    with pytest.raises(ValueError, match="mode_pairs names an unknown element 'g1'"):
        IdentificationOptions(mode_pairs=('g1',))
    args = cli.build_parser().parse_args(['identify', 'record.csv', '--mode-pair', 'g11', '--mode-pair', 'g21'])
    assert cli.options_from_args(args).mode_pairs == ('g11', 'g21')
    assert options_from_parameters({'mode_pairs': ['g12']}).mode_pairs == ('g12',)
    assert options_from_parameters({}).mode_pairs == ()
