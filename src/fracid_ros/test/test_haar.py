"""Operational matrices of the Haar wavelet method against analytic results (paper, eqs. 5-13)."""

import math

from fracid_ros.core.haar import block_pulse_fractional_integral
from fracid_ros.core.haar import block_pulse_integral_row
from fracid_ros.core.haar import block_pulse_integral_row_derivative
from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.haar import check_resolution
from fracid_ros.core.haar import collocation_points
from fracid_ros.core.haar import delay_matrix
from fracid_ros.core.haar import haar_delay_matrix
from fracid_ros.core.haar import haar_fractional_integral
from fracid_ros.core.haar import haar_matrix
from fracid_ros.core.haar import haar_matrix_inverse
from fracid_ros.core.haar import series_inverse
from fracid_ros.core.haar import toeplitz_from_row
import numpy as np
import pytest
from scipy.special import gamma


@pytest.mark.parametrize('m', [2, 4, 64, 256])
def test_haar_rows_are_orthogonal_and_the_inverse_is_exact(m):
    phi = haar_matrix(m)
    gram = phi @ phi.T
    np.testing.assert_allclose(gram, np.diag(np.diag(gram)), atol=1e-12)
    np.testing.assert_allclose(haar_matrix_inverse(m) @ phi, np.eye(m), atol=1e-12)


def test_haar_matrix_of_four_blocks_is_the_textbook_one():
    expected = np.array([[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 0, 0], [0, 0, 1, -1]], dtype=float)
    np.testing.assert_array_equal(haar_matrix(4), expected)


def test_collocation_points_are_the_block_midpoints():
    np.testing.assert_allclose(collocation_points(4, 2.0), [0.25, 0.75, 1.25, 1.75])


@pytest.mark.parametrize('alpha', [0.3, 0.6, 1.0, 1.7, 2.4])
def test_fractional_integral_of_a_constant_is_exact_in_block_averages(alpha):
    # I^a 1 = t^a / Gamma(a + 1); F^a maps block averages to block averages exactly, so the
    # cell averages of t^a / Gamma(a + 1) come out to rounding.
    m, t_final = 64, 2.0
    edges = np.linspace(0.0, t_final, m + 1)
    expected = np.diff(edges ** (alpha + 1)) / (gamma(alpha + 2) * (t_final / m))
    got = np.ones(m) @ block_pulse_fractional_integral(alpha, m, t_final)
    np.testing.assert_allclose(got, expected, rtol=1e-10)
    # and through the Haar matrices, as the paper writes it
    c = np.ones(m) @ haar_matrix_inverse(m)
    np.testing.assert_allclose(c @ haar_fractional_integral(alpha, m, t_final) @ haar_matrix(m),
                               expected, rtol=1e-10)


def test_order_one_is_ordinary_integration_of_block_averages():
    # The block average of the integral of a piecewise-constant signal: half the own block plus
    # every earlier block, times h.
    m, t_final = 16, 4.0
    h = t_final / m
    u = np.random.default_rng(1).standard_normal(m)
    cumulative = np.concatenate([[0.0], np.cumsum(u)[:-1]]) * h
    expected = cumulative + 0.5 * h * u
    np.testing.assert_allclose(u @ block_pulse_fractional_integral(1.0, m, t_final), expected, rtol=1e-12)


def test_order_zero_is_the_identity():
    np.testing.assert_array_equal(block_pulse_integral_row(0.0, 8, 0.3), np.eye(8)[0])


def test_order_derivative_matches_finite_differences():
    a = np.array([0.3, 0.9, 1.6])
    row, drow = block_pulse_integral_row_derivative(a, 32, 0.2)
    eps = 1e-6
    fd = (block_pulse_integral_row(a + eps, 32, 0.2) - block_pulse_integral_row(a - eps, 32, 0.2)) / (2 * eps)
    np.testing.assert_allclose(row, block_pulse_integral_row(a, 32, 0.2))
    np.testing.assert_allclose(drow, fd, rtol=1e-6, atol=1e-9)


def test_whole_block_delay_is_a_shift_and_a_sub_block_delay_interpolates():
    m = 8
    u = np.arange(1.0, m + 1)
    np.testing.assert_allclose(u @ delay_matrix(2.0, m, 8.0), [0, 0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(u @ delay_matrix(0.25, m, 8.0), 0.75 * u + 0.25 * np.r_[0, u[:-1]])


def test_haar_delay_matrix_acts_like_the_block_pulse_one():
    m, t_final, delay = 16, 4.0, 0.6
    u = np.random.default_rng(2).standard_normal(m)
    via_haar = u @ haar_matrix_inverse(m) @ haar_delay_matrix(delay, m, t_final) @ haar_matrix(m)
    np.testing.assert_allclose(via_haar, u @ delay_matrix(delay, m, t_final), atol=1e-12)


def test_series_inverse_inverts_the_toeplitz_matrix():
    d = block_pulse_integral_row(np.array([0.8, 1.9]), 64, 0.1)
    d[:, 0] += np.array([2.0, 0.5])
    g = series_inverse(d)
    for k in range(2):
        np.testing.assert_allclose(toeplitz_from_row(d[k]) @ toeplitz_from_row(g[k]), np.eye(64), atol=1e-11)


def test_the_series_inverse_keeps_its_first_terms_when_its_tail_explodes():
    # 1 / (1 - 2x) = sum 2^k x^k: by k = 712 the terms pass 1e214 and the last products overflow.
    # Each Newton step only appends terms, so the first ones stay exact (the full products of
    # before spread the overflow through the transforms to every term) and the kernel's
    # divergence test sees the non-finite tail.
    m = 713
    d = np.zeros(m)
    d[0], d[1] = 1.0, -2.0
    g = series_inverse(d)
    np.testing.assert_allclose(g[:40], 2.0 ** np.arange(40), rtol=1e-6)
    assert not np.all(np.isfinite(g))


def test_causal_convolution_is_the_toeplitz_product():
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(16), rng.standard_normal(16)
    np.testing.assert_allclose(toeplitz_from_row(causal_convolve(a, b)), toeplitz_from_row(a) @ toeplitz_from_row(b),
                               atol=1e-12)


def test_causal_convolution_and_the_series_inverse_hold_at_lengths_that_are_not_powers_of_two():
    # the transforms take 2-3-5 lengths (haar._fft_size): no wrap-around at any length
    rng = np.random.default_rng(4)
    for m in (1, 2, 3, 7, 45, 100, 713, 1027):
        a, b = rng.standard_normal((2, m))
        np.testing.assert_allclose(causal_convolve(a, b), np.convolve(a, b)[:m], atol=1e-11 * m)
        d = block_pulse_integral_row(np.array([0.7]), m, 0.05)
        d[:, 0] += 1.5
        g = series_inverse(d)
        np.testing.assert_allclose(causal_convolve(d, g)[0], np.eye(1, m)[0], atol=1e-10)


@pytest.mark.parametrize('m, exc, match', [
    (3, ValueError, 'power of two'),
    (1, ValueError, 'power of two'),
    (0, ValueError, 'power of two'),
    (8.0, TypeError, 'must be an int'),
    (True, TypeError, 'must be an int'),
    ('8', TypeError, 'must be an int'),
])
def test_bad_resolution_is_rejected(m, exc, match):
    with pytest.raises(exc, match=match):
        check_resolution(m)


def test_negative_orders_and_delays_are_rejected():
    with pytest.raises(ValueError, match='orders must be finite and >= 0'):
        block_pulse_integral_row(-0.5, 8, 1.0)
    with pytest.raises(ValueError, match='delay must be finite and >= 0'):
        delay_matrix(-1.0, 8, 1.0)
    with pytest.raises(ValueError, match='delay must be finite'):
        delay_matrix(math.nan, 8, 1.0)


def test_the_held_input_row_gives_the_exact_fractional_integral_of_a_delayed_held_input():
    # I^a of a unit step delayed by L, at t = (k + 1) h: (t - L)^a / Gamma(a + 1)
    from math import gamma
    from fracid_ros.core.haar import held_input_integral_row
    h, m = 0.3, 40
    for a in (0.5, 1.0, 1.7):
        for delay in (0.0, 0.45, 2.1):
            row = held_input_integral_row(np.array([a]), m, h, np.array([delay]))[0]
            t = h * np.arange(1, m + 1)
            exact = np.clip(t - delay, 0.0, None) ** a / gamma(a + 1.0)
            np.testing.assert_allclose(np.cumsum(row), exact, rtol=1e-12, atol=1e-14)


def test_the_held_input_row_derivatives_are_those_of_the_row():
    from fracid_ros.core.haar import held_input_integral_row
    from fracid_ros.core.haar import held_input_integral_row_derivative
    a, delay = np.array([0.7, 1.3]), np.array([0.45, 1.0])
    row, d_alpha, d_delay = held_input_integral_row_derivative(a, 12, 0.3, delay)
    eps = 1e-7
    np.testing.assert_allclose((held_input_integral_row(a + eps, 12, 0.3, delay) - row) / eps, d_alpha, atol=1e-6)
    np.testing.assert_allclose((held_input_integral_row(a, 12, 0.3, delay + eps) - row) / eps, d_delay, atol=1e-5)
