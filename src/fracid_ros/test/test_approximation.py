"""Integer-order views of fractional models: Oustaloup's s^alpha, Padé's delay, the whole model."""

import importlib.util
import math

from fracid_ros.core.approximation import control_frequency_response
from fracid_ros.core.approximation import oustaloup
from fracid_ros.core.approximation import pade
from fracid_ros.core.approximation import rational_approximation
from fracid_ros.core.approximation import scipy_transfer_function
from fracid_ros.core.models import FractionalModel
import numpy as np
import pytest
from scipy import signal


@pytest.mark.parametrize('alpha', [0.1, 0.5, 0.95])
def test_oustaloup_follows_s_to_the_alpha_well_inside_its_band(alpha):
    zeros, poles, gain = oustaloup(alpha, 1e-4, 1e3, 8)
    w = np.logspace(-1, 0, 20)                       # three decades inside each edge
    h = gain * np.prod((1j * w[:, None] - zeros) / (1j * w[:, None] - poles), axis=1)
    np.testing.assert_allclose(h / (1j * w) ** alpha, 1.0, atol=0.01)
    assert np.all(zeros < 0) and np.all(poles < 0)


MODELS = {
    'G1 g11': FractionalModel((12.8,), (0.0,), (16.7, 1.0), (0.95, 0.0), 1.0),
    'a double pole': FractionalModel((5.7,), (0.0,), (1.2, 0.3, 1.0), (2.4, 1.1, 0.0), 0.4),
    'a fractional zero': FractionalModel((1.0, 2.0), (0.5, 0.0), (2.0, 1.0), (1.5, 0.0), 0.0),
}


@pytest.mark.parametrize('name', list(MODELS))
def test_the_rational_approximation_holds_over_the_band_it_is_asked_for(name):
    model = MODELS[name]
    w = np.logspace(-2, 1, 60)
    tf, delay = scipy_transfer_function(model, (1e-2, 1e1))
    assert delay == model.delay
    _, h = signal.freqresp(tf, w)
    np.testing.assert_allclose(h * np.exp(-1j * w * delay) / model.frequency_response(w), 1.0, atol=0.01)


def test_integer_orders_are_exact_and_the_delay_can_be_a_pade_approximant():
    model = FractionalModel((2.0,), (0.0,), (3.0, 1.0), (1.0, 0.0), 0.5)
    num, den, delay = rational_approximation(model, (1e-2, 1e2))
    np.testing.assert_allclose(num, [2.0 / 3.0]) and np.testing.assert_allclose(den, [1.0, 1.0 / 3.0])
    assert delay == 0.5
    num, den, delay = rational_approximation(model, (1e-2, 1e2), pade_order=4)
    assert delay == 0.0 and len(den) == 6
    w = np.array([0.1, 1.0, 3.0])
    _, h = signal.freqresp(signal.TransferFunction(num, den), w)
    np.testing.assert_allclose(h / model.frequency_response(w), 1.0, atol=1e-5)   # Pade (4, 4) to w L = 1.5
    p_num, p_den = pade(1.0, 1)                      # (1 - s/2) / (1 + s/2)
    np.testing.assert_allclose(p_num, [-0.5, 1.0]) and np.testing.assert_allclose(p_den, [0.5, 1.0])


def test_bad_orders_and_bands_are_refused_with_the_value():
    with pytest.raises(ValueError, match='order in \\[0, 1\\); got 1.2'):
        oustaloup(1.2, 0.1, 10.0)
    with pytest.raises(ValueError, match='0 < w_low < w_high'):
        rational_approximation(MODELS['G1 g11'], (10.0, 1.0))
    with pytest.raises(ValueError, match='delay must be finite'):
        pade(-1.0)


def test_the_exact_response_as_python_control_data_or_a_clear_import_error():
    w = np.logspace(-2, 1, 5)
    if importlib.util.find_spec('control') is None:
        with pytest.raises(ImportError, match='pip install control'):
            control_frequency_response(MODELS['G1 g11'], w)
        return
    data = control_frequency_response(MODELS['G1 g11'], w)
    np.testing.assert_allclose(np.squeeze(data.fresp), MODELS['G1 g11'].frequency_response(w))
    assert math.isclose(float(data.omega[0]), 1e-2)
