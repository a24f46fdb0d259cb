"""Fractional models: validation, frequency response, and the two evaluation paths of eq. 23."""

import math

from fracid_ros.core.errors import InvalidModelError
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.models import simulate
import mpmath
import numpy as np
import pytest


def mittag_leffler_step(t, order, tau):
    """Step response of 1/(tau s^a + 1): (t^a / tau) E_{a, a+1}(-t^a / tau), to 30 digits."""
    mpmath.mp.dps = 40
    out = []
    for tk in t:
        z = -mpmath.mpf(tk) ** order / tau
        out.append(float(-z * mpmath.nsum(lambda k: z ** k / mpmath.gamma(order * k + order + 1), [0, mpmath.inf])))
    return np.array(out)


MODELS = [
    FractionalModel.single_pole(12.8, 16.7, 1.0, 1.0, 1.3),
    FractionalModel.single_pole(-2.0, 3.0, 0.6, 1.5, 0.0),
    FractionalModel.double_pole(1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 1.0),
    FractionalModel.double_pole(0.9, 0.3, 1.7, 1.1, 0.8, 1.0, 0.37),
    FractionalModel((1.0, 0.5), (0.5, 0.0), (2.0, 1.0, 1.0), (1.4, 0.6, 0.0), 0.2),
]


@pytest.mark.parametrize('model', MODELS, ids=lambda m: m.format('g'))
@pytest.mark.parametrize('m', [64, 256])
def test_fast_path_equals_the_dense_haar_evaluation(model, m):
    u = np.random.default_rng(m).standard_normal(m)
    fast = simulate(model, u, 40.0, method='fast')
    dense = simulate(model, u, 40.0, method='dense')
    np.testing.assert_allclose(fast, dense, rtol=1e-10, atol=1e-10 * np.max(np.abs(dense)))


@pytest.mark.parametrize('order, tau', [(0.5, 1.0), (0.8, 2.0), (1.0, 1.5)])
def test_step_response_converges_to_mittag_leffler(order, tau):
    # Block-pulse products are first-order accurate: the error at the collocation points must
    # shrink as the blocks get finer, and be small at the finest.
    t_final = 8.0
    model = FractionalModel.single_pole(1.0, tau, order, 1.0)
    errors = []
    for m in (64, 256, 1024):
        y = simulate(model, np.ones(m), t_final)
        t = (np.arange(m) + 0.5) * t_final / m
        pick = slice(m // 16, None, m // 16)        # away from the t^a singularity at 0
        exact = mittag_leffler_step(t[pick], order, tau)
        errors.append(np.max(np.abs(y[pick] - exact)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 2e-3


def test_order_one_single_pole_is_the_exponential():
    model = FractionalModel.single_pole(2.0, 5.0, 1.0, 1.0)
    m, t_final = 1024, 20.0
    y = simulate(model, np.ones(m), t_final)
    t = (np.arange(m) + 0.5) * t_final / m
    np.testing.assert_allclose(y, 2.0 * (1 - np.exp(-t / 5.0)), atol=2e-4)


def test_delay_shifts_the_response_by_sub_block_amounts():
    base = FractionalModel.single_pole(1.0, 2.0, 0.9, 1.0)
    m, t_final = 256, 16.0
    u = np.ones(m)
    y0 = simulate(base, u, t_final)
    y1 = simulate(FractionalModel.single_pole(1.0, 2.0, 0.9, 1.0, delay=3.0), u, t_final)
    y2 = simulate(FractionalModel.single_pole(1.0, 2.0, 0.9, 1.0, delay=3.03125), u, t_final)  # half a block
    np.testing.assert_allclose(y1[48:], y0[:-48], atol=1e-14)
    np.testing.assert_allclose(y2[49:], 0.5 * (y0[1:-48] + y0[:-49]), atol=1e-14)


def test_frequency_response_of_a_first_order_lag_with_delay():
    model = FractionalModel.single_pole(3.0, 4.0, 1.0, 1.0, 0.5)
    w = np.logspace(-3, 1, 50)
    expected = 3.0 / (4.0j * w + 1.0) * np.exp(-0.5j * w)
    np.testing.assert_allclose(model.frequency_response(w), expected, rtol=1e-12)
    assert model.static_gain() == pytest.approx(3.0)


def test_fractional_frequency_response_uses_the_principal_branch():
    model = FractionalModel.single_pole(1.0, 1.0, 0.5, 1.0)
    w = 4.0
    assert model.frequency_response(w) == pytest.approx(1.0 / (2.0 * np.exp(1j * np.pi / 4) + 1.0))


def test_format_uses_the_paper_notation():
    model = FractionalModel.single_pole(12.67, 17.01, 0.952, 0.95, 0.84)
    assert model.format('g11') == 'g11(s) = 12.67 / (17.01 s^0.952 + 0.95) e^(-0.84 s)'


def test_json_round_trip():
    model = MODELS[3]
    assert FractionalModel.from_dict(model.to_dict()) == model


@pytest.mark.parametrize('kwargs, match', [
    (dict(num_coefficients=(1.0,), num_orders=(0.0, 1.0), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'differ in length'),
    (dict(num_coefficients=(1.0,), num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(0.0, 1.0)),
     'strictly decreasing'),
    (dict(num_coefficients=(1.0,), num_orders=(2.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'improper'),
    (dict(num_coefficients=(math.nan,), num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'finite'),
    (dict(num_coefficients=(1.0,), num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0),
          delay=-1.0), 'delay must be finite and >= 0'),
    (dict(num_coefficients=(1.0,), num_orders=(-1.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'must be >= 0'),
    # what a malformed model message carries (a list where a number belongs, text, nesting)
    (dict(num_coefficients=(1.0,), num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0),
          delay=[0.5, 1.0]), 'delay must be a number of seconds'),
    (dict(num_coefficients='abc', num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'must be a sequence of numbers'),
    (dict(num_coefficients=[[1.0, 2.0]], num_orders=(0.0,), den_coefficients=(1.0, 1.0), den_orders=(1.0, 0.0)),
     'must be a sequence of numbers'),
])
def test_invalid_models_are_rejected_with_the_reason(kwargs, match):
    with pytest.raises(InvalidModelError, match=match):
        FractionalModel(**kwargs)


def test_simulate_rejects_bad_arguments():
    model = MODELS[0]
    with pytest.raises(ValueError, match='power of two'):
        simulate(model, np.ones(100), 10.0)
    with pytest.raises(ValueError, match="'fast' or 'dense'"):
        simulate(model, np.ones(8), 10.0, method='exact')
    with pytest.raises(ValueError, match='t_final'):
        simulate(model, np.ones(8), -1.0)


def test_a_diverging_recursion_is_refused():
    # A double pole whose block-pulse recursion is unstable at this coarse block width.
    model = FractionalModel.double_pole(1.0, 0.01, 2.0, 0.01, 1.0, 1.0)
    with pytest.raises(InvalidModelError, match='diverges'):
        simulate(model, np.ones(64), 64.0)
