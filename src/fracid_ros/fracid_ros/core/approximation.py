"""
Integer-order views of a fractional model, for the tools of the integer-order world.

A model's lists are coefficients *with orders* (``sum b_k s^(q_k) / sum a_k s^(p_k)``), not
polynomial coefficient vectors: given to ``control.tf`` or ``scipy.signal.lti`` as they are, the
fractional orders are silently dropped.  What this module gives instead:

* :func:`oustaloup`: the recursive approximation of :math:`s^\\alpha`, :math:`0 < \\alpha < 1`,
  over a band :math:`[\\omega_b, \\omega_h]` (Oustaloup et al., IEEE Trans. Circuits Syst. I
  47(1), 2000): :math:`K \\prod_{k=-N}^{N} (s + \\omega'_k) / (s + \\omega_k)` with
  :math:`\\omega'_k = \\omega_b (\\omega_h/\\omega_b)^{(k + N + (1 - \\alpha)/2)/(2N + 1)}`,
  :math:`\\omega_k = \\omega_b (\\omega_h/\\omega_b)^{(k + N + (1 + \\alpha)/2)/(2N + 1)}`,
  :math:`K = \\omega_h^\\alpha`;
* :func:`rational_approximation`: the model as a ratio of polynomials, each fractional power
  :math:`s^q = s^{\\lfloor q \\rfloor} s^{q - \\lfloor q \\rfloor}` with the second factor by
  :func:`oustaloup` (integer orders stay exact), and its delay apart or as a Padé approximant
  (:func:`pade`);
* :func:`scipy_transfer_function` and :func:`control_frequency_response` (python-control, if
  installed): the objects those libraries' users work with.

Oustaloup's approximation is poor within a decade or two of its band's edges (measured on
:math:`12.8/(16.7 s^{0.95} + 1)` over 0.01-10 rad/s: 94 % off at 10 rad/s with the band
exactly there, 9.5 % with a decade of margin, 1 % with two, 0.2 % with three, whatever N from
3 to 8), so :func:`rational_approximation` widens the band it is given, where the response must
hold, by ``margin`` (1000: three decades) on each side.  Outside the widened band,
:math:`s^\\alpha` is replaced by constants.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as P

__all__ = ['control_frequency_response', 'oustaloup', 'pade', 'rational_approximation',
           'scipy_transfer_function']


def oustaloup(alpha: float, w_low: float, w_high: float, order: int = 5) -> tuple:
    """
    Zeros, poles and gain of the Oustaloup approximation of :math:`s^\\alpha` (module docstring).

    :param alpha: the order, 0 <= alpha < 1 (0 gives the constant 1).
    :param w_low, w_high: the band, rad/s, 0 < w_low < w_high.
    :param order: N: 2N + 1 zeros and poles.
    :returns: ``(zeros, poles, gain)``, zeros and poles negative real.
    :raises ValueError: an order outside [0, 1), or a band that is not one.
    """
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f'the Oustaloup approximation takes an order in [0, 1); got {alpha!r}')
    if not (0.0 < w_low < w_high and math.isfinite(w_high)):
        raise ValueError(f'the band must be 0 < w_low < w_high < inf; got [{w_low!r}, {w_high!r}]')
    if int(order) < 1:
        raise ValueError(f'order must be >= 1; got {order!r}')
    if alpha == 0.0:
        return np.array([]), np.array([]), 1.0
    n = int(order)
    k = np.arange(-n, n + 1)
    ratio = w_high / w_low
    zeros = -w_low * ratio ** ((k + n + 0.5 * (1.0 - alpha)) / (2 * n + 1))
    poles = -w_low * ratio ** ((k + n + 0.5 * (1.0 + alpha)) / (2 * n + 1))
    return zeros, poles, float(w_high ** alpha)


def _power(q: float, band: tuple, order: int) -> tuple:
    """:math:`s^q` as (numerator, denominator), ascending coefficients."""
    whole = math.floor(q + 1e-12)
    frac = q - whole
    if frac < 1e-12:
        frac = 0.0
    zeros, poles, gain = oustaloup(frac, band[0], band[1], order)
    num = gain * P.polyfromroots(zeros) if len(zeros) else np.array([1.0])
    den = P.polyfromroots(poles) if len(poles) else np.array([1.0])
    return P.polymul(num, np.r_[np.zeros(whole), 1.0]), den      # times s^whole


def _sum_of_terms(coefficients, orders, band, order) -> tuple:
    """
    :math:`\\sum_k c_k s^{q_k}` as (numerator, denominator), ascending; the terms of one
    fractional part share a denominator.
    """
    by_fraction: dict = {}
    for c, q in zip(coefficients, orders):
        num, den = _power(float(q), band, order)
        key = round(float(q) - math.floor(float(q) + 1e-12), 12)
        total, den0 = by_fraction.get(key, (np.array([0.0]), den))
        by_fraction[key] = (P.polyadd(total, c * num), den0)
    num, den = np.array([0.0]), np.array([1.0])
    for part, part_den in by_fraction.values():
        num = P.polyadd(P.polymul(num, part_den), P.polymul(part, den))
        den = P.polymul(den, part_den)
    return num, den


def pade(delay: float, order: int = 3) -> tuple:
    """
    Padé approximant of :math:`e^{-Ls}` of degree ``order``: ``(num, den)``, highest power first.

    :math:`\\sum_k (-1)^k c_k (Ls)^k / \\sum_k c_k (Ls)^k`, :math:`c_k = (2n - k)!\\, n! /
    ((2n)!\\, k!\\, (n - k)!)`.
    """
    if delay < 0 or not math.isfinite(delay):
        raise ValueError(f'delay must be finite and >= 0; got {delay!r}')
    n = int(order)
    if n < 1:
        raise ValueError(f'order must be >= 1; got {order!r}')
    c = np.array([math.factorial(2 * n - k) * math.factorial(n)
                  / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k)) for k in range(n + 1)])
    scaled = c * delay ** np.arange(n + 1)
    num = scaled * (-1.0) ** np.arange(n + 1)
    return num[::-1], scaled[::-1]


def rational_approximation(model, band: tuple, order: int | None = None, pade_order: int | None = None,
                           margin: float = 1000.0) -> tuple:
    """
    The model as ``(num, den, delay)``: polynomials (highest power first) and the delay left over.

    Integer orders are exact; each fractional power goes through :func:`oustaloup` over
    ``band`` widened by ``margin`` on each side (module docstring).  With ``pade_order``, the
    delay is folded in as a Padé approximant and the returned delay is 0.  Measured over
    0.01-10 rad/s with the defaults (N one per decade of the widened band, 9 here): within 0.2 %
    on a double pole :math:`5.7/(1.2 s^{2.4} + 0.3 s^{1.1} + 1)` and on a fractional zero
    (N = 5 left ripples of 3 % and 1.2 %).

    :param model: a :class:`~fracid_ros.core.models.FractionalModel`.
    :param band: ``(w_low, w_high)``, rad/s: where the response must hold.
    :param order: Oustaloup's N; None: one per decade of the widened band, at least 5.
    """
    if not (0.0 < band[0] < band[1] and math.isfinite(band[1])) or margin < 1.0:
        raise ValueError(f'the band must be 0 < w_low < w_high < inf and margin >= 1; got {band!r}, {margin!r}')
    wide = (band[0] / margin, band[1] * margin)
    if order is None:
        order = max(5, math.ceil(math.log10(wide[1] / wide[0])))
    n_num, n_den = _sum_of_terms(model.num_coefficients, model.num_orders, wide, order)
    d_num, d_den = _sum_of_terms(model.den_coefficients, model.den_orders, wide, order)
    num = P.polymul(n_num, d_den)
    den = P.polymul(n_den, d_num)
    num, den = np.trim_zeros(num[::-1], 'f'), np.trim_zeros(den[::-1], 'f')
    scale = den[0]
    num, den = num / scale, den / scale
    delay = float(model.delay)
    if pade_order is not None and delay > 0:
        p_num, p_den = pade(delay, pade_order)
        num, den = np.polymul(num, p_num), np.polymul(den, p_den)
        delay = 0.0
    return num, den, delay


def scipy_transfer_function(model, band: tuple, order: int | None = None, pade_order: int | None = None,
                            margin: float = 1000.0):
    """
    ``(scipy.signal.TransferFunction, delay)`` of :func:`rational_approximation` (delay 0 with
    ``pade_order``).
    """
    from scipy import signal
    num, den, delay = rational_approximation(model, band, order, pade_order, margin)
    return signal.TransferFunction(num, den), delay


def control_frequency_response(model, w):
    """
    The model's exact frequency response at ``w`` (rad/s) as python-control's
    ``FrequencyResponseData``: Bode, Nyquist and margins of the fractional model itself, no
    approximation.

    :raises ImportError: python-control is not installed (``pip install control``).
    """
    try:
        import control
    except ImportError as exc:
        raise ImportError('python-control is not installed (pip install control); the response itself is '
                          'model.frequency_response(w)') from exc
    w = np.asarray(w, dtype=float)
    return control.FrequencyResponseData(model.frequency_response(w), w)
