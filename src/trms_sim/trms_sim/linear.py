"""
Linear n x n plants (n inputs, n outputs; TITO for n = 2) with dead times and fractional-order elements.

Every element is a fractional (or rational) transfer function with a dead time,

.. math::

    G(s) = \\frac{\\sum_j b_j s^{m_j}}{\\sum_i a_i s^{l_i}}\\, e^{-Ls},

and the plant is the n x n matrix :math:`y_i = \\sum_{j=1}^{n} G_{ij} u_j` (n >= 1; the number of
inputs and outputs is read from the elements).  A digital controller holds its output constant
over a sample, :math:`u(t) = u[n]` on :math:`[t_n, t_{n+1})`, so the input is a sum of steps and
the output at the sample instants is *exactly* a convolution of the input increments with the step
responses :math:`S_{ij}` of the delay-free elements:

.. math::

    y_i(t_k) = y_i^{\\mathrm{rest}}
        + \\sum_{j} \\sum_{n<k} \\bigl(u_j[n] - u_j[n-1]\\bigr)\\,
          S_{ij}\\bigl(t_k - t_n - L_{ij}\\bigr), \\qquad u[-1] = u_{\\mathrm{init}},

with :math:`S(\\tau) = 0` for :math:`\\tau \\le 0`, so a dead time that is not a whole number
of samples costs nothing extra: :math:`S` is simply evaluated at shifted times.  Rational
elements use the matrix exponential (exact to round-off); fractional ones the fixed Talbot
inverse Laplace transform (:mod:`trms_sim.talbot`, ~1e-13).

Outputs are sampled *before* the input of the same instant acts (left limits); this only
matters for biproper elements without dead time, whose output jumps at :math:`t_k`.

The built-in plants are those of Kothari et al. and one 3 x 3 benchmark:

* ``G1`` (Wood-Berry distillation column), default sample time 0.25 s,
* ``G2`` (second-order lags with a 1 s dead time), default sample time 1/32 s,
* ``F1`` (a fractional-order example of this package), default sample time 0.2 s,
* ``OR3`` (the Ogunnaike-Ray 3 x 3 distillation column), default sample time 0.25,

see :data:`BUILTIN_PLANTS`; :func:`make_plant` builds one of them or a plant read from YAML.
The simulator has one unit of time, called the second throughout.  OR3's model is in minutes:
with it every time (sample time, dead times, time constants, the node's stamps) is a model
minute counted as one simulator second.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from functools import cached_property
from typing import Any
from typing import Iterable
from typing import Mapping
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike
from numpy.typing import NDArray

from trms_sim.talbot import FractionalRatio
from trms_sim.talbot import InverseLaplaceError
from trms_sim.talbot import checked_talbot

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

__all__ = [
    'BUILTIN_PLANTS',
    'BUILTIN_SAMPLE_TIMES',
    'InverseLaplaceError',
    'LinearPlant',
    'LinearTitoPlant',
    'MAX_ABS_INPUT',
    'PlantConfigError',
    'PlantDivergedError',
    'PlantInputError',
    'PlantSpec',
    'TransferElement',
    'TransferElementError',
    'UnknownPlantError',
    'load_plant_file',
    'make_plant',
    'plant_spec',
    'simulate_zoh',
]

# Orders closer than this to an integer are integers (decides the exact state-space path).
_INTEGER_ORDER_TOL = 1e-12
# Dead times within this many samples of a whole number are whole (m*h - L == 0 exactly).
_WHOLE_SAMPLE_TOL = 1e-9
# Block length of the propagated matrix exponential on uniform grids (vectorisation only).
_EXPM_BLOCK = 128
# The step-response tables of LinearPlant are computed this many samples at a time, as
# the simulation reaches their end.  A fixed chunk (instead of doubling the computed length)
# bounds the one-off cost of the step that triggers it (~4 ms for four fractional elements)
# which matters in a real-time loop; the storage itself still doubles (amortised O(1) copy).
_TABLE_CHUNK = 1024
# Lags a fractional element of LinearPlant sums directly at each step; longer ones come from
# blocks convolved by FFT (_OnlineConvolution).
_DIRECT_LAGS = 64
#: Default bound on |u| of LinearPlant.step.  The output is a sum of input increments times
#: step responses, so an input of magnitude U leaves a rounding error of about U * 1e-16 (times
#: the gains) in every later output, also after the input has come back: at 1e6 that is still
#: below the 1e-9 the plants are exact to; at 1e308 the output overflows.
MAX_ABS_INPUT = 1e6


class TransferElementError(ValueError):
    """A transfer element's coefficients, orders or delay are invalid."""


class PlantInputError(ValueError):
    """An input vector given to a plant is malformed (wrong length, NaN, Inf, beyond its bound)."""


class PlantDivergedError(RuntimeError):
    """The plant output became non-finite (unstable element or overflow)."""


class UnknownPlantError(ValueError):
    """A plant name is neither a built-in plant nor an existing YAML file."""


class PlantConfigError(ValueError):
    """A plant description (YAML file or mapping) is malformed."""


# --------------------------------------------------------------------------------------------
# Transfer elements
# --------------------------------------------------------------------------------------------

def _float_tuple(field: str, value: Any) -> tuple[float, ...]:
    """Return ``value`` as a non-empty tuple of finite floats, or raise naming ``field``."""
    if isinstance(value, (str, bytes)):
        raise TransferElementError(f'{field} must be a sequence of numbers, got {value!r}')
    if np.isscalar(value):
        value = (value,)
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise TransferElementError(
            f'{field} must be a sequence of numbers, got {value!r}') from None
    if not items:
        raise TransferElementError(f'{field} must not be empty')
    bad = [v for v in items if not math.isfinite(v)]
    if bad:
        raise TransferElementError(f'{field} must be finite, got {bad[0]!r} in {items!r}')
    return items


def _check_orders(field: str, orders: tuple[float, ...]) -> None:
    negative = [o for o in orders if o < 0.0]
    if negative:
        raise TransferElementError(
            f'{field} must be >= 0, got {negative[0]!r} in {orders!r}')
    for hi, lo in zip(orders, orders[1:]):
        if not lo < hi:
            raise TransferElementError(
                f'{field} must be strictly decreasing (highest order first), '
                f'got {lo!r} after {hi!r} in {orders!r}')


def _nonzero_terms(coefficients: tuple[float, ...],
                   orders: tuple[float, ...]) -> tuple[FloatArray, FloatArray]:
    """Coefficients and orders with the zero coefficients dropped (they do not contribute)."""
    c = np.asarray(coefficients, dtype=float)
    o = np.asarray(orders, dtype=float)
    keep = c != 0.0
    return c[keep], o[keep]


def _fractional_polynomial(coefficients: FloatArray, orders: FloatArray,
                           s: ComplexArray) -> ComplexArray:
    """:math:`\\sum_i c_i s^{o_i}` on the principal branch, :math:`s \\ne 0`."""
    log_s = np.log(s)
    value = np.zeros(np.shape(s), dtype=complex)
    for c, o in zip(coefficients, orders):
        value += c if o == 0.0 else c * np.exp(o * log_s)
    return value


def _commensurate_base(orders: FloatArray, max_denominator: int = 1000,
                       max_degree: int = 300) -> int | None:
    """
    Smallest ``N`` such that every order is an integer multiple of ``1/N``, or None.

    With :math:`\\lambda = s^{1/N}` a commensurate fractional polynomial is an ordinary
    polynomial in :math:`\\lambda` of degree :math:`N \\max_i l_i` (refused above
    ``max_degree``: its roots would not be accurate).
    """
    for n in range(1, max_denominator + 1):
        scaled = orders * n
        if np.all(np.abs(scaled - np.round(scaled)) <= 1e-9 * np.maximum(1.0, scaled)):
            return n if scaled.max(initial=0.0) <= max_degree else None
    return None


def _principal_sheet_poles(coefficients: FloatArray, orders: FloatArray) -> ComplexArray | None:
    """
    Zeros :math:`p \\ne 0` of :math:`D(s) = \\sum_i a_i s^{l_i}` with :math:`|\\arg p| < \\pi`.

    For commensurate orders :math:`l_i = d_i / N`, :math:`D` is a polynomial in
    :math:`\\lambda = s^{1/N}`; a root :math:`\\lambda` is a zero on the principal sheet
    exactly when :math:`|\\arg\\lambda| < \\pi / N`, and then :math:`p = \\lambda^N`.
    The roots are polished by Newton steps on :math:`D` itself.  Returns None when the orders
    are not commensurate (with a small enough ``N``) or a zero is not simple: deflation is
    then impossible and only the Talbot self-check protects the result.
    """
    n = _commensurate_base(orders)
    if n is None:
        return None
    degrees = np.round(orders * n).astype(int)
    poly = np.zeros(degrees.max() + 1)
    poly[degrees.max() - degrees] = coefficients
    lam = np.roots(poly)
    lam = lam[np.abs(lam) > 1e-300]
    # Strictly inside the sector: zeros on its edge sit on the branch cut, which the Talbot
    # contour encloses anyway.
    lam = lam[np.abs(np.angle(lam)) < (np.pi / n) * (1.0 - 1e-9)]
    if lam.size == 0:
        return np.zeros(0, dtype=complex)
    poles = np.abs(lam) ** n * np.exp(1j * n * np.angle(lam))
    d_coefficients = coefficients * orders
    for _ in range(3):
        d = _fractional_polynomial(coefficients, orders, poles)
        dd = _fractional_polynomial(d_coefficients, orders - 1.0, poles)
        poles = poles - d / dd
    dd = _fractional_polynomial(d_coefficients, orders - 1.0, poles)
    scale = np.abs(coefficients).max() * np.maximum(1.0, np.abs(poles)) ** orders.max()
    if np.any(np.abs(dd) * np.maximum(1.0, np.abs(poles)) < 1e-8 * scale):
        return None  # (nearly) multiple zero: 1/(s-p) deflation would be wrong
    return poles


def _controller_canonical(num: FloatArray, den: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """
    (A, B, C, D) of ``num(s) / den(s)`` (descending powers, ``den[0] != 0``, 1 <= len(num) <= len(den)).

    The controller canonical form of :func:`scipy.signal.tf2ss`, the same floating-point steps
    (equal to the bit; a test compares them), in numpy only: importing scipy.signal took 1.1 s
    of the simulator's 1.4 s of imports on an idle machine (4-5 s loaded), and the demo starts the
    simulator last, so every lockstep run waited for it.
    """
    den = np.trim_zeros(np.asarray(den, dtype=float), 'f')
    num, den = np.asarray(num, dtype=float) / den[0], den / den[0]
    # scipy drops leading numerator coefficients within 1e-14 of zero (with a warning), keeping one
    leading = 0
    while leading < num.size - 1 and abs(num[leading]) <= 1e-14:
        leading += 1
    num = num[leading:]
    k = den.size
    if num.size > k:
        raise ValueError('Improper transfer function. `num` is longer than `den`.')
    num = np.concatenate((np.zeros(k - num.size), num))
    a = np.vstack((-den[np.newaxis, 1:], np.eye(k - 2, k - 1)))
    b = np.eye(k - 1, 1)
    c = num[np.newaxis, 1:] - np.outer(num[:1], den[1:])
    return a, b, c, float(num[0])


def _expm(matrices: FloatArray) -> FloatArray:
    """
    Matrix exponential of a stack of small matrices, in numpy only.

    Scaling and squaring with a degree-18 Taylor polynomial:
    :math:`e^{X} = (e^{X/2^s})^{2^s}` with :math:`\\|X/2^s\\|_1 \\le 1/2`, where the Taylor
    remainder is below :math:`0.5^{19}/19! \\approx 10^{-23}`.

    Not :func:`scipy.linalg.expm`: scipy links its own OpenBLAS, whose thread pool fights
    numpy's over the cores right after any numpy BLAS call, and every scipy LAPACK call then
    costs ~8 ms instead of ~50 us (measured on 2 cores) - a latency spike in a real-time loop.
    """
    a = np.asarray(matrices, dtype=float)
    n = a.shape[-1]
    flat = a.reshape(-1, n, n)
    norms = np.abs(flat).sum(axis=-2).max(axis=-1)
    squarings = np.ceil(np.log2(np.maximum(norms, 1e-300) / 0.5)).clip(min=0).astype(int)
    out = np.empty_like(flat)
    eye = np.eye(n)
    for count in np.unique(squarings):
        chosen = squarings == count
        x = flat[chosen] / 2.0 ** count
        result = eye + x / 18.0
        for k in range(17, 0, -1):  # Horner: I + X/1 (I + X/2 (... (I + X/18)))
            result = eye + (x @ result) / k
        for _ in range(count):
            result = result @ result
        out[chosen] = result
    return out.reshape(a.shape)


def _format_terms(coefficients: tuple[float, ...], orders: tuple[float, ...]) -> str:
    parts = []
    for c, o in zip(coefficients, orders):
        if c == 0.0:
            continue
        if o == 0.0:
            parts.append(f'{c:g}')
        elif o == 1.0:
            parts.append(f'{c:g} s')
        else:
            parts.append(f'{c:g} s^{o:g}')
    return ' + '.join(parts).replace('+ -', '- ') or '0'


@dataclass(frozen=True)
class TransferElement:
    """
    A fractional-order (or rational) transfer function with a dead time.

    .. math::

        G(s) = \\frac{\\sum_j b_j s^{m_j}}{\\sum_i a_i s^{l_i}}\\, e^{-Ls},

    with :math:`s^\\alpha = e^{\\alpha \\log s}` on the principal branch
    (:math:`|\\arg s| < \\pi`).

    Parameters
    ----------
    num_coefficients, num_orders
        :math:`b_j` and :math:`m_j`, highest order first.  Orders are >= 0 and strictly
        decreasing.  Zero coefficients are allowed (``(0.0,), (0.0,)`` is the zero element).
    den_coefficients, den_orders
        :math:`a_i` and :math:`l_i`, same rules; at least one coefficient is non-zero.
    delay
        Dead time :math:`L \\ge 0` in seconds.

    Raises
    ------
    TransferElementError
        (a ValueError) naming the invalid value: empty or mismatched tuples, non-finite
        numbers, negative or non-decreasing orders, a zero denominator, a negative delay, or
        an improper element (highest numerator order above the highest denominator order:
        its step response is not a function).

    Notes
    -----
    :meth:`step_response` is the response to a unit step *without* the dead time; it is
    exact (matrix exponential) for rational elements and a checked fixed Talbot inversion
    for fractional ones.
    """

    num_coefficients: tuple[float, ...]
    num_orders: tuple[float, ...]
    den_coefficients: tuple[float, ...]
    den_orders: tuple[float, ...]
    delay: float = 0.0

    def __post_init__(self) -> None:
        # Frozen dataclass: normalise the fields through object.__setattr__.
        for field in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders'):
            object.__setattr__(self, field, _float_tuple(field, getattr(self, field)))
        for side in ('num', 'den'):
            coefficients = getattr(self, f'{side}_coefficients')
            orders = getattr(self, f'{side}_orders')
            if len(coefficients) != len(orders):
                raise TransferElementError(
                    f'{side}_coefficients has {len(coefficients)} entries but {side}_orders '
                    f'has {len(orders)}: {coefficients!r} vs {orders!r}')
            _check_orders(f'{side}_orders', orders)
        if all(c == 0.0 for c in self.den_coefficients):
            raise TransferElementError(
                f'den_coefficients must not all be zero, got {self.den_coefficients!r}')
        try:
            delay = float(self.delay)
        except (TypeError, ValueError):
            raise TransferElementError(
                f'delay must be a number of seconds, got {self.delay!r}') from None
        if not (math.isfinite(delay) and delay >= 0.0):
            raise TransferElementError(f'delay must be finite and >= 0 s, got {delay!r}')
        object.__setattr__(self, 'delay', delay)
        num_c, num_o = self._num_terms
        den_c, den_o = self._den_terms
        if num_c.size and num_o.max() > den_o.max():
            raise TransferElementError(
                f'improper element: highest numerator order {num_o.max():g} exceeds highest '
                f'denominator order {den_o.max():g} (num_orders={self.num_orders!r}, '
                f'den_orders={self.den_orders!r}); its step response is not a function')

    # -- constructors ------------------------------------------------------------------------

    @classmethod
    def first_order(cls, gain: float, time_constant: float, delay: float = 0.0,
                    order: float = 1.0) -> TransferElement:
        """
        :math:`G(s) = K e^{-Ls} / (T s^\\alpha + 1)`.

        Parameters
        ----------
        gain
            :math:`K`.
        time_constant
            :math:`T > 0` (in :math:`\\mathrm{s}^\\alpha`).
        delay
            :math:`L \\ge 0` in seconds.
        order
            :math:`\\alpha > 0`; 1 is the ordinary first-order lag.
        """
        if not (math.isfinite(time_constant) and time_constant > 0.0):
            raise TransferElementError(
                f'time_constant must be finite and > 0, got {time_constant!r}')
        if not (math.isfinite(order) and order > 0.0):
            raise TransferElementError(f'order must be finite and > 0, got {order!r}')
        return cls((gain,), (0.0,), (time_constant, 1.0), (order, 0.0), delay)

    @classmethod
    def second_order(cls, gain: float, t2: float, t1: float, delay: float = 0.0,
                     order2: float = 2.0, order1: float = 1.0) -> TransferElement:
        """
        :math:`G(s) = K e^{-Ls} / (T_2 s^{\\lambda_2} + T_1 s^{\\lambda_1} + 1)`.

        Parameters
        ----------
        gain
            :math:`K`.
        t2, t1
            :math:`T_2 \\ne 0` and :math:`T_1` (``t1 = 0`` drops the middle term).
        delay
            :math:`L \\ge 0` in seconds.
        order2, order1
            :math:`\\lambda_2 > \\lambda_1 > 0`.  ``(s + 1)^2`` is
            ``second_order(1, 1, 2)``.
        """
        if not order2 > order1 > 0.0:
            raise TransferElementError(
                f'second_order needs order2 > order1 > 0, got order2={order2!r}, '
                f'order1={order1!r}')
        if t2 == 0.0:
            raise TransferElementError('second_order needs t2 != 0; use first_order instead')
        return cls((gain,), (0.0,), (t2, t1, 1.0), (order2, order1, 0.0), delay)

    @classmethod
    def constant(cls, gain: float, delay: float = 0.0) -> TransferElement:
        """A static gain :math:`K e^{-Ls}` (``constant(0)`` is the zero element)."""
        return cls((gain,), (0.0,), (1.0,), (0.0,), delay)

    # -- derived data ------------------------------------------------------------------------

    @cached_property
    def _num_terms(self) -> tuple[FloatArray, FloatArray]:
        return _nonzero_terms(self.num_coefficients, self.num_orders)

    @cached_property
    def _den_terms(self) -> tuple[FloatArray, FloatArray]:
        return _nonzero_terms(self.den_coefficients, self.den_orders)

    def is_rational(self) -> bool:
        """True when every order is an integer (within 1e-12): a rational transfer function."""
        orders = np.concatenate([self._num_terms[1], self._den_terms[1]])
        return bool(np.all(np.abs(orders - np.round(orders)) <= _INTEGER_ORDER_TOL))

    def is_zero(self) -> bool:
        """True when the numerator is identically zero."""
        return self._num_terms[0].size == 0

    def __str__(self) -> str:
        text = (f'({_format_terms(self.num_coefficients, self.num_orders)}) / '
                f'({_format_terms(self.den_coefficients, self.den_orders)})')
        return text + (f' e^(-{self.delay:g} s)' if self.delay else '')

    # -- frequency domain --------------------------------------------------------------------

    def evaluate(self, s: ArrayLike, include_delay: bool = True) -> ComplexArray:
        """
        :math:`G(s)` at complex points :math:`s \\ne 0` (principal branch).

        Parameters
        ----------
        s
            Complex points, not 0 and not on the negative real axis for fractional orders.
        include_delay
            Multiply by :math:`e^{-Ls}`.
        """
        s = np.asarray(s, dtype=complex)
        num = _fractional_polynomial(*self._num_terms, s)
        den = _fractional_polynomial(*self._den_terms, s)
        value = num / den
        return value * np.exp(-self.delay * s) if include_delay and self.delay else value

    def frequency_response(self, w: ArrayLike) -> ComplexArray:
        """
        :math:`G(j\\omega)` including the dead time.

        .. math::

            (j\\omega)^\\alpha = |\\omega|^\\alpha e^{j\\,\\mathrm{sign}(\\omega)\\,\\alpha\\pi/2},
            \\qquad G(j\\omega) = \\frac{\\sum_j b_j (j\\omega)^{m_j}}
            {\\sum_i a_i (j\\omega)^{l_i}}\\, e^{-j\\omega L}.

        Parameters
        ----------
        w
            Angular frequencies in rad/s (any sign; :math:`\\omega = 0` gives the static
            gain, infinite for integrators).

        Returns
        -------
        numpy.ndarray
            Complex array of the shape of ``w``.
        """
        w = np.asarray(w, dtype=float)
        magnitude = np.abs(w)
        half_turn = np.sign(w) * (np.pi / 2.0)

        def poly(coefficients: FloatArray, orders: FloatArray) -> ComplexArray:
            value = np.zeros(w.shape, dtype=complex)
            for c, o in zip(coefficients, orders):
                # |w|**0 == 1 also at w == 0, so constant terms survive the zero frequency.
                value += c * magnitude ** o * np.exp(1j * o * half_turn)
            return value

        with np.errstate(divide='ignore', invalid='ignore'):
            value = poly(*self._num_terms) / poly(*self._den_terms)
        return value * np.exp(-1j * w * self.delay)

    def static_gain(self) -> float:
        """
        :math:`G(0) = \\lim_{s \\to 0} G(s)`.

        The lowest-order terms dominate at :math:`s \\to 0`: with :math:`b_{\\min}
        s^{m_{\\min}}` and :math:`a_{\\min} s^{l_{\\min}}` the lowest non-zero terms,
        :math:`G(0) = b_{\\min}/a_{\\min}` if :math:`m_{\\min} = l_{\\min}`, 0 if
        :math:`m_{\\min} > l_{\\min}` (a differentiator) and, for an integrator
        (:math:`m_{\\min} < l_{\\min}`), ``+inf`` or ``-inf`` with the sign of
        :math:`b_{\\min}/a_{\\min}` (it does not raise).
        """
        num_c, num_o = self._num_terms
        den_c, den_o = self._den_terms
        if num_c.size == 0:
            return 0.0
        b, m = num_c[-1], num_o[-1]
        a, lo = den_c[-1], den_o[-1]
        if m > lo:
            return 0.0
        if m < lo:
            return math.copysign(math.inf, b / a)
        return float(b / a)

    # -- time domain -------------------------------------------------------------------------

    @cached_property
    def _state_space(self) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """(A, B, C, D) of the delay-free rational element (controllable canonical form)."""
        num_c, num_o = self._num_terms
        den_c, den_o = self._den_terms
        degree = int(round(den_o.max()))
        den = np.zeros(degree + 1)
        den[degree - np.round(den_o).astype(int)] = den_c
        num = np.zeros(degree + 1)
        num[degree - np.round(num_o).astype(int)] = num_c
        if degree == 0:
            return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), float(num[0] / den[0])
        return _controller_canonical(np.trim_zeros(num, 'f'), den)

    @cached_property
    def _deflation(self) -> tuple[ComplexArray, ComplexArray]:
        """
        Principal-sheet poles :math:`p` of :math:`F(s) = G(s)/s` and their residues.

        .. math::  R_p = \\frac{N(p)}{p\\, D'(p)}, \\qquad
                   D'(s) = \\sum_i a_i l_i s^{l_i - 1}.
        """
        den_c, den_o = self._den_terms
        poles = _principal_sheet_poles(den_c, den_o)
        if poles is None or poles.size == 0:
            return np.zeros(0, dtype=complex), np.zeros(0, dtype=complex)
        num = _fractional_polynomial(*self._num_terms, poles)
        d_den = _fractional_polynomial(den_c * den_o, den_o - 1.0, poles)
        return poles, num / (poles * d_den)

    def step_response(self, tau: ArrayLike) -> FloatArray:
        """
        Unit-step response of the element *without* its dead time.

        .. math::

            S(\\tau) = \\mathcal{L}^{-1}\\Bigl[\\frac{N(s)}{s\\,D(s)}\\Bigr](\\tau),
            \\qquad S(\\tau) = 0 \\text{ for } \\tau \\le 0,

        so the response of :math:`G` to a step at time 0 is :math:`S(t - L)`.

        Rational elements: with a state-space realisation :math:`(A, B, C, D)`,

        .. math::

            S(\\tau) = C \\int_0^\\tau e^{A\\sigma}\\,d\\sigma\\, B + D
                     = [C \\; D]\\, \\exp\\!\\Bigl(\\begin{bmatrix} A & B \\\\ 0 & 0
                       \\end{bmatrix}\\tau\\Bigr)\\, e_{n+1},

        exact to round-off.  On a uniform grid :math:`\\tau_0 + kh` only powers of
        :math:`E = \\exp(Mh)` are used (two exponentials per call); their last row stays exactly
        :math:`e_{n+1}^T`, so the round-off stays at :math:`\\sim\\epsilon T/h` (1e-15 to
        1e-13) however long the grid.  Other times use one ``expm`` each (slower).

        Fractional elements: fixed Talbot inversion (:func:`trms_sim.talbot.checked_talbot`,
        20 nodes checked against 16) of :math:`N(s)/(s D(s))`, with the principal-sheet poles
        deflated when the orders are commensurate; accuracy ~1e-13 on well-damped elements.

        Parameters
        ----------
        tau
            Times in seconds (finite).

        Returns
        -------
        numpy.ndarray
            :math:`S(\\tau)`, same shape as ``tau``.

        Raises
        ------
        ValueError
            If a time is NaN or infinite.
        InverseLaplaceError
            (a ValueError) if the Talbot self-check fails for a fractional element.
        """
        tau = np.asarray(tau, dtype=float)
        if not np.all(np.isfinite(tau)):
            bad = tau[~np.isfinite(tau)].ravel()[0]
            raise ValueError(f'step_response needs finite times, got tau={float(bad)!r}')
        out = np.zeros(tau.shape)
        positive = tau > 0.0
        if self.is_zero() or not np.any(positive):
            return out
        times = tau[positive]
        # Unstable elements overflow to inf at large times; LinearPlant turns that into
        # PlantDivergedError, so numpy's overflow warnings would only be noise.
        with np.errstate(over='ignore', invalid='ignore'):
            if self.is_rational():
                out[positive] = self._rational_step(times)
            else:
                poles, residues = self._deflation
                transform = FractionalRatio(*self._num_terms, *self._den_terms, s_power=1.0)
                out[positive] = checked_talbot(transform, times, poles=poles, residues=residues,
                                               what=f'the step response of {self}')
        return out

    @cached_property
    def _augmented(self) -> tuple[FloatArray, FloatArray]:
        """:math:`M = [[A, B], [0, 0]]` and :math:`w = [C\\; D]`, so
        :math:`S(\\tau) = w^T e^{M\\tau} e_{n+1}`."""
        a, b, c, d = self._state_space
        n = a.shape[0]
        augmented = np.zeros((n + 1, n + 1))
        augmented[:n, :n] = a
        augmented[:n, n:] = b
        return augmented, np.append(c.ravel(), d)

    def _augmented_expm(self, tau: FloatArray) -> FloatArray:
        """:math:`e^{M\\tau}` for each ``tau``, with its last row set to exactly (0 ... 0 1).

        The last row of :math:`e^{M\\tau}` is exactly :math:`e_{n+1}^T`, and products of
        such matrices keep it exact in floating point.  That is what keeps powers of
        :math:`e^{Mh}` accurate: with a perturbed eigenvalue :math:`1 + \\epsilon` the
        error of the n-th power would grow like :math:`n\\epsilon`, whereas with the exact
        row it stays at :math:`\\epsilon\\,T/h` (contraction of the stable part).
        """
        matrix = self._augmented[0]
        phi = _expm(np.multiply.outer(tau, matrix))
        phi[..., -1, :] = 0.0
        phi[..., -1, -1] = 1.0
        return phi

    def _rational_step(self, tau: FloatArray) -> FloatArray:
        """Exact step response at positive times ``tau`` (1-D)."""
        if self._state_space[0].shape[0] == 0:
            return np.full(tau.shape, self._state_space[3])
        row = self._augmented[1]
        count = tau.size
        spacing = (tau[-1] - tau[0]) / (count - 1) if count > 2 else 0.0
        uniform = spacing > 0.0 and np.allclose(
            tau, tau[0] + spacing * np.arange(count), rtol=0.0,
            atol=1e-12 * max(1.0, float(np.abs(tau).max())))
        if not uniform:
            return self._augmented_expm(tau)[:, :, -1] @ row
        # Uniform grid tau_0 + (qB + j) h:  S = w^T e^{M tau_0} (E^B)^q E^j e_{n+1}, E = e^{Mh},
        # with e^{M tau_0} = E^{n_0} e^{M delta}, tau_0 = n_0 h + delta.  Only powers of E
        # are used, whose last row stays exact (see _augmented_expm): the error stays at
        # ~eps T/h for any grid length, where a direct expm(M tau) at tau = 5000 s would
        # already be off by ~1e-12.
        step = self._augmented_expm(np.array(spacing))
        whole = math.floor(tau[0] / spacing)
        delta = max(tau[0] - whole * spacing, 0.0)
        start = np.linalg.matrix_power(step, whole) @ self._augmented_expm(np.array(delta))
        block = min(_EXPM_BLOCK, count)
        columns = np.empty((step.shape[0], block))
        columns[:, 0] = 0.0
        columns[-1, 0] = 1.0
        for j in range(1, block):
            columns[:, j] = step @ columns[:, j - 1]
        leap = np.linalg.matrix_power(step, block)
        rows = np.empty((-(-count // block), step.shape[0]))
        rows[0] = row @ start
        for q in range(1, rows.shape[0]):
            rows[q] = rows[q - 1] @ leap
        return (rows @ columns).ravel()[:count]


# --------------------------------------------------------------------------------------------
# n x n plants
# --------------------------------------------------------------------------------------------

#: ``elements[i][j]``, input j -> output i, n x n (n >= 1).
Elements = tuple[tuple[TransferElement, ...], ...]
Limits = tuple[tuple[float, float], ...]

_NUMBER_WORDS = ('one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine')


def _count(n: int) -> str:
    """``n`` for a message: a word up to nine ('two numbers'), digits beyond."""
    return _NUMBER_WORDS[n - 1] if 1 <= n <= len(_NUMBER_WORDS) else str(n)


def _default_output_names(n: int) -> tuple[str, ...]:
    return tuple(f'y{i + 1}' for i in range(n))


def _limits_pattern(n: int) -> str:
    """``((lo1, hi1), (lo2, hi2))`` for n = 2; the shape of an n-long ``input_limits``."""
    if n <= 3:
        return '(' + ', '.join(f'(lo{j + 1}, hi{j + 1})' for j in range(n)) + (',)' if n == 1 else ')')
    return f'((lo1, hi1), ..., (lo{n}, hi{n}))'


def _check_elements(elements: Any) -> Elements:
    """``elements`` as an n x n tuple of tuples of :class:`TransferElement`, n >= 1."""
    expected = ('elements must be a square nested sequence, n rows of n elements (2x2 for a TITO '
                'plant; elements[i][j]: input j -> output i)')
    try:
        rows = [list(row) for row in elements]
    except TypeError:
        raise ValueError(f'{expected}, got {elements!r}') from None
    n = len(rows)
    if n == 0 or any(len(row) != n for row in rows):
        shape = [len(row) for row in rows]
        raise ValueError(f'{expected}, got {n} rows of lengths {shape}')
    for i, row in enumerate(rows):
        for j, element in enumerate(row):
            if not isinstance(element, TransferElement):
                raise ValueError(f'elements[{i}][{j}] must be a TransferElement, '
                                 f'got {type(element).__name__}: {element!r}')
    return tuple(tuple(row) for row in rows)


def _check_sample_time(sample_time: Any) -> float:
    try:
        h = float(sample_time)
    except (TypeError, ValueError):
        raise ValueError(f'sample_time must be a number of seconds, got {sample_time!r}') from None
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f'sample_time must be finite and > 0 s, got {sample_time!r}')
    return h


def _check_input(name: str, u: Any, n: int) -> FloatArray:
    """``u`` as a float array of shape (n,), or PlantInputError naming the bad value."""
    try:
        vector = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise PlantInputError(f'{name} must be {n} numbers, got {u!r}') from None
    if vector.shape != (n,):
        raise PlantInputError(f'{name} must have shape ({n},), got shape {vector.shape}: {u!r}')
    # math.isfinite on a few scalars is ~5x cheaper than np.all(np.isfinite(...)) per step.
    if not all(map(math.isfinite, vector.tolist())):
        raise PlantInputError(f'{name} must be finite, got {vector.tolist()!r}')
    return vector


def _check_max_abs_input(value: Any) -> float:
    try:
        bound = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'max_abs_input must be a number > 0, got {value!r}') from None
    if not bound > 0.0:
        raise ValueError(f'max_abs_input must be > 0 (inf: no bound), got {value!r}')
    return bound


def _check_limits(limits: Any, n: int) -> Limits | None:
    """None, or ``((lo1, hi1), ..., (lon, hin))`` with lo <= hi, one pair per input."""
    if limits is None:
        return None
    pattern = _limits_pattern(n)
    try:
        array = np.asarray(limits, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'input_limits must be {pattern}, got {limits!r}') from None
    if array.shape != (n, 2) or np.any(np.isnan(array)) or np.any(array[:, 0] > array[:, 1]):
        raise ValueError(f'input_limits must be {pattern} with lo <= hi, got {limits!r}')
    return tuple((float(lo), float(hi)) for lo, hi in array)


def _gain_matrix(elements: Elements) -> FloatArray:
    n = len(elements)
    return np.array([[elements[i][j].static_gain() for j in range(n)] for i in range(n)])


def _rest_output(elements: Elements, initial_input: FloatArray) -> FloatArray:
    """Steady state :math:`G(0) u_{\\mathrm{init}}`; refuses integrators driven off zero."""
    n = len(elements)
    gain = _gain_matrix(elements)
    y = np.zeros(n)
    for i in range(n):
        for j in range(n):
            if initial_input[j] == 0.0:
                continue  # 0 * inf is an undriven integrator: it rests at 0
            if not math.isfinite(gain[i, j]):
                raise ValueError(
                    f'no steady state: element g{i + 1}{j + 1} = {elements[i][j]} integrates '
                    f'(G(0) = {gain[i, j]}) but initial_input[{j}] = {initial_input[j]!r} != 0')
            y[i] += gain[i, j] * initial_input[j]
    return y


def _step_table(element: TransferElement, sample_time: float, start: int,
                stop: int) -> FloatArray:
    """
    :math:`S(m h - L)` for :math:`m = \\mathrm{start} \\dots \\mathrm{stop}-1`.

    A dead time within 1e-9 samples of a whole number is taken as whole, so that
    :math:`mh - L` is exactly 0 at the sample where the response starts instead of a
    rounding residue like 5e-17 (which a fractional element would already answer with
    :math:`\\tau^\\alpha \\approx 10^{-12}`).
    """
    shift = element.delay / sample_time
    if abs(shift - round(shift)) <= _WHOLE_SAMPLE_TOL:
        shift = float(round(shift))
    m = np.arange(start, stop, dtype=float)
    return element.step_response((m - shift) * sample_time)


class _OnlineConvolution:
    r"""
    :math:`c[k] = \sum_{n=0}^{k} d[n]\, a[k-n]` for one new :math:`d[k]` at a time, exactly.

    The kernel :math:`a` is known ahead (a step table), the input only up to now.  Lags below
    :math:`B` = ``direct`` are summed at each step (a dot product of length :math:`B`).  The
    lags :math:`m \in [S, 2S)`, for :math:`S = B, 2B, 4B, \dots`, come from blocks: when the
    input block :math:`d[jS : (j+1)S]` is complete (at :math:`k = (j+1)S - 1`), its FFT
    convolution with :math:`a[S:2S]` is added to the outputs :math:`(j+1)S \dots (j+3)S - 2`,
    the first of which is the next one.  Each pair :math:`(n, m)` is counted once: :math:`m`
    lies in one range, :math:`n` in one block of it.  A step costs :math:`O(B)` plus
    :math:`O(\log^2 k)` amortised, instead of the :math:`O(k)` of the whole dot product; a
    block of :math:`S` samples reads the kernel up to lag :math:`2S`, so the kernel must be
    known up to :math:`2(k+1)` at step :math:`k`.  The FFT's rounding is about
    :math:`10^{-16}` of the sum of :math:`|d|\,|a|` (measured on F1 over 200 000 steps: 2.5e-14
    of the output scale from the batch sum).

    :meth:`value` is pure; :meth:`commit` takes the step (so a step the plant refuses leaves
    no trace).
    """

    def __init__(self, direct: int = _DIRECT_LAGS) -> None:
        self._direct = int(direct)
        self._future = np.zeros(4 * self._direct)      # block contributions to outputs k...
        self._spectra: dict[int, np.ndarray] = {}      # S -> rfft of a[S:2S] padded to 2S

    def value(self, k: int, d: FloatArray, a: FloatArray) -> float:
        """:math:`c[k]` from :math:`d[0..k]` and the kernel :math:`a` (at least ``k + 1`` long)."""
        lags = min(self._direct, k + 1)
        direct = float(np.dot(a[:lags], d[k - lags + 1:k + 1][::-1]))
        return direct + (float(self._future[k]) if k < self._future.size else 0.0)

    def commit(self, k: int, d: FloatArray, a: FloatArray) -> None:
        """Step :math:`k` is taken: convolve the blocks that end at it (``a`` at least ``2(k+1)`` long)."""
        n = k + 1
        size = self._direct
        while n % size == 0:
            spectrum = self._spectra.get(size)
            if spectrum is None:
                spectrum = self._spectra[size] = np.fft.rfft(a[size:2 * size], 2 * size)
            out = np.fft.irfft(np.fft.rfft(d[n - size:n], 2 * size) * spectrum, 2 * size)[:2 * size - 1]
            end = n + out.size
            if end > self._future.size:
                grown = np.zeros(max(end, 2 * self._future.size))
                grown[:self._future.size] = self._future
                self._future = grown
            self._future[n:end] += out
            size *= 2


def _zoh_increments(u: FloatArray, initial_input: FloatArray) -> FloatArray:
    """:math:`u[n] - u[n-1]` with :math:`u[-1] = u_{\\mathrm{init}}`, shape (N, n)."""
    return np.diff(u, axis=0, prepend=initial_input[None, :])


class _RationalRecursion:
    """
    The rational elements of a plant with their dead times, stepped exactly at the samples in
    O(1) per step.

    With the delay-free realisation :math:`(A, B, C, D)`, the dead time
    :math:`L = (d + f) h` (:math:`d` whole, :math:`0 \\le f < 1`) and a held input, the delayed
    input over :math:`[t_k, t_{k+1})` is :math:`w[k-d-1]` until :math:`t_k + f h`, then
    :math:`w[k-d]`.  So

    .. math::

        x[k+1] = \\Phi x[k] + \\Gamma_1 w[k-d-1] + \\Gamma_0 w[k-d], \\qquad
        y(t_{k+1}) = C x[k+1] + D\\, w[k-d],

    :math:`\\Phi = e^{Ah}`, :math:`\\Gamma_0 = \\int_0^{(1-f)h} e^{As} ds\\, B`,
    :math:`\\Gamma_1 = e^{A(1-f)h} \\int_0^{fh} e^{As} ds\\, B` (the modified z-transform of
    a fractional delay) for each element, with :math:`w = u - u_{\\mathrm{init}}` and :math:`w[n < 0] = 0`.  The
    same numbers as the step-table sum of :class:`LinearPlant` (to round-off: the
    recursion's error stays at :math:`\\sim\\epsilon` on a stable element, :math:`\\sim k\\epsilon`
    on an integrator), with the value just before :math:`t_{k+1}` of the feedthrough term as
    there (:math:`S(0) = 0`).  :math:`\\Phi` and the :math:`\\Gamma` come from the augmented
    exponential of :meth:`TransferElement._augmented_expm`.
    """

    def __init__(self, elements: dict, sample_time: float, outputs: int) -> None:
        """``elements``: {(i, j): rational TransferElement} from input j to output i < ``outputs``."""
        blocks = []
        for (i, j), element in elements.items():
            a, _, c, d = element._state_space
            n = a.shape[0]
            shift = element.delay / sample_time
            if abs(shift - round(shift)) <= _WHOLE_SAMPLE_TOL:
                shift = float(round(shift))
            lag = int(math.floor(shift))
            frac = shift - lag
            if n:
                rest = element._augmented_expm(np.array((1.0 - frac) * sample_time))
                first = element._augmented_expm(np.array(frac * sample_time))
                phi = element._augmented_expm(np.array(sample_time))[:n, :n]
                gamma0, gamma1 = rest[:n, n], rest[:n, :n] @ first[:n, n]
            else:
                phi, gamma0, gamma1 = np.zeros((0, 0)), np.zeros(0), np.zeros(0)
            blocks.append((i, j, lag, phi, gamma0, gamma1, c.ravel(), float(d)))
        # All elements as one block-diagonal system: one step is a few small products,
        # whatever the number of elements.
        count = len(blocks)
        order = sum(b[3].shape[0] for b in blocks)
        self._phi = np.zeros((order, order))
        self._gamma0 = np.zeros((order, count))
        self._gamma1 = np.zeros((order, count))
        self._c = np.zeros((outputs, order))
        self._d = np.zeros((outputs, count))
        self.inputs = np.array([b[1] for b in blocks], dtype=int)       # j of each element
        self.lags = np.array([b[2] for b in blocks], dtype=int)
        start = 0
        for e, (i, _, _, phi, gamma0, gamma1, c, d) in enumerate(blocks):
            stop = start + phi.shape[0]
            self._phi[start:stop, start:stop] = phi
            self._gamma0[start:stop, e] = gamma0
            self._gamma1[start:stop, e] = gamma1
            self._c[i, start:stop] = c
            self._d[i, e] = d
            start = stop
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(self._phi.shape[0])
        self._pending = self._x

    def advance(self, w_now: np.ndarray, w_before: np.ndarray) -> np.ndarray:
        """The output deviations (n,) at :math:`t_{k+1}`; the new state waits for :meth:`commit`."""
        # an unstable element overflows: LinearPlant.step refuses the non-finite output
        with np.errstate(over='ignore', invalid='ignore'):
            x = self._phi @ self._x + self._gamma1 @ w_before + self._gamma0 @ w_now
            self._pending = x
            return self._c @ x + self._d @ w_now

    def commit(self) -> None:
        self._x = self._pending


class LinearPlant:
    """
    An n x n plant of :class:`TransferElement`, simulated exactly at the sample instants.

    ``elements[i][j]`` maps input :math:`u_j` to output :math:`y_i`,
    :math:`y_i = \\sum_{j=1}^{n} g_{ij} u_j` (for n = 2, :math:`y_1 = g_{11} u_1 + g_{12} u_2`,
    :math:`y_2 = g_{21} u_1 + g_{22} u_2`); n >= 1 is read from the elements.  The input is held
    over each sample (zero-order hold) and

    .. math::

        y_i(t_k) = y_i^{\\mathrm{rest}} + \\sum_{j=1}^{n} \\sum_{m=0}^{k-1}
            \\Delta u_j[m]\\, S_{ij}\\bigl((k - m)h - L_{ij}\\bigr),
        \\qquad \\Delta u[m] = u[m] - u[m-1],\\; u[-1] = u_{\\mathrm{init}},

    with :math:`y^{\\mathrm{rest}} = G(0)\\,u_{\\mathrm{init}}` (the initial input applied
    forever in the past).  A rational element steps by its exact sampled recursion
    (:class:`_RationalRecursion`): O(1) time and memory per step, however long the run.  A
    fractional element has an infinite memory: its table :math:`S_{ij}(mh - L_{ij})` is
    convolved with the whole history of increments, online (:class:`_OnlineConvolution`: the
    last 64 lags directly, older ones by FFT blocks of doubling length), O(log^2 k) amortised
    per step instead of a dot product of length k; its memory grows with the run (the history
    and a table twice as long).  The tables are computed lazily, 1024 samples at a time, so
    the plant runs for any number of samples.

    Fractional elements are probed at construction on a geometric grid of times from
    :math:`h/2` to :math:`10^6\\max(1, h)` s, so that a Talbot self-check failure (see
    :func:`trms_sim.talbot.checked_talbot`) surfaces here and not hours into a run.

    Parameters
    ----------
    elements
        n x n nested sequence of :class:`TransferElement` (n >= 1).
    sample_time
        :math:`h > 0` in seconds.
    output_names
        Names of :math:`(y_1, \\dots, y_n)`; None: ``('y1', ..., 'yn')``.
    initial_input
        :math:`u_{\\mathrm{init}}`, the input held before :math:`t = 0`, n numbers; None: zeros.
    input_limits
        None, or ``((lo1, hi1), ..., (lon, hin))``: :meth:`step` saturates the input to these
        bounds, as an actuator would.
    max_abs_input
        Largest :math:`|u_j|` :meth:`step` accepts after that saturation (default
        :data:`MAX_ABS_INPUT`): a larger input is refused rather than applied, since the
        plant would carry its rounding error (or overflow) in every later output.  The
        initial input must lie within it too.

    Raises
    ------
    ValueError
        For malformed elements, sample time, names, initial input or limits (the message names
        the value and the length n expected), and when an integrating element is driven by a
        non-zero initial input (no steady state).
    InverseLaplaceError
        (a ValueError) if the step response of a fractional element cannot be computed
        reliably at some time of the probe grid.
    """

    def __init__(self, elements: Any, sample_time: float,
                 output_names: Sequence[str] | None = None,
                 initial_input: ArrayLike | None = None,
                 input_limits: Any = None, max_abs_input: float = MAX_ABS_INPUT) -> None:
        self._elements = _check_elements(elements)
        n = self._n = len(self._elements)
        self._sample_time = _check_sample_time(sample_time)
        names = _default_output_names(n) if output_names is None else tuple(output_names)
        if len(names) != n or not all(isinstance(name, str) and name for name in names):
            raise ValueError(f'output_names must be {_count(n)} non-empty strings (one per output), '
                             f'got {output_names!r}')
        self._output_names: tuple[str, ...] = names
        self._initial_input = _check_input('initial_input',
                                           np.zeros(n) if initial_input is None else initial_input, n)
        self._max_abs_input = _check_max_abs_input(max_abs_input)
        if np.any(np.abs(self._initial_input) > self._max_abs_input):
            raise ValueError(f'initial_input {self._initial_input.tolist()!r} lies beyond '
                             f'max_abs_input {self._max_abs_input!r}')
        self._input_limits = _check_limits(input_limits, n)
        if self._input_limits is not None:
            lo, hi = np.array(self._input_limits).T
            if np.any(self._initial_input < lo) or np.any(self._initial_input > hi):
                raise ValueError(f'initial_input {self._initial_input.tolist()!r} lies outside '
                                 f'input_limits {self._input_limits!r}')
        self._y_rest = _rest_output(self._elements, self._initial_input)
        self._active = [(i, j) for i in range(n) for j in range(n)
                        if not self._elements[i][j].is_zero()]
        probe = np.geomspace(0.5 * self._sample_time, 1e6 * max(1.0, self._sample_time), 301)
        for i, j in self._active:
            if not self._elements[i][j].is_rational():
                self._elements[i][j].step_response(probe)
        rational = {(i, j): self._elements[i][j] for i, j in self._active
                    if self._elements[i][j].is_rational()}
        self._summed = [(i, j) for i, j in self._active if (i, j) not in rational]
        self._recursion = _RationalRecursion(rational, self._sample_time, n) if rational else None
        # the deviations w = u - u_init of the last lag + 2 inputs, per input, for the recursion
        self._lag_span = 2 + (int(self._recursion.lags.max()) if rational else 0)
        # _tables[i][j][m] = S_ij(m h - L_ij) for m < _table_length; capacity may be larger.
        self._tables = [[np.zeros(_TABLE_CHUNK) for _ in range(n)] for _ in range(n)]
        self._table_length = 0
        self._ensure_tables(_TABLE_CHUNK)
        self.reset()

    # -- protocol ----------------------------------------------------------------------------

    @property
    def sample_time(self) -> float:
        """Sample time :math:`h` in seconds."""
        return self._sample_time

    @property
    def output_names(self) -> tuple[str, ...]:
        """Names of the n outputs."""
        return self._output_names

    @property
    def input_limits(self) -> Limits | None:
        """``((lo1, hi1), ..., (lon, hin))`` the inputs are saturated to, or None."""
        return self._input_limits

    @property
    def max_abs_input(self) -> float:
        """Largest :math:`|u_j|` :meth:`step` accepts (after saturation)."""
        return self._max_abs_input

    @property
    def time(self) -> float:
        """:math:`t_k = k h` in seconds."""
        return self._k * self._sample_time

    @property
    def step_count(self) -> int:
        """Number :math:`k` of steps taken since the last reset."""
        return self._k

    @property
    def elements(self) -> Elements:
        """The n x n elements, ``elements[i][j]`` from input j to output i."""
        return self._elements

    @property
    def initial_input(self) -> FloatArray:
        """Input held before :math:`t = 0` (a copy)."""
        return self._initial_input.copy()

    @property
    def last_input(self) -> FloatArray:
        """Input applied over the last sample after saturation (``initial_input`` at k=0)."""
        return self._u_previous.copy()

    def reset(self) -> None:
        """Return to the initial steady state :math:`y = G(0)\\,u_{\\mathrm{init}}` at t = 0."""
        n = self._n
        self._k = 0
        self._u_previous = self._initial_input.copy()
        self._y = self._y_rest.copy()
        # The input increments du[0..k] (for the fractional elements only: the rational ones
        # keep their state), and each fractional element's convolution of its table with them.
        self._increments = np.zeros((n, _TABLE_CHUNK if self._summed else 1))
        self._convolutions = {ij: _OnlineConvolution() for ij in self._summed}
        self._deviations = np.zeros((n, self._lag_span))     # ring: w[k] at index k % span
        if self._recursion is not None:
            self._recursion.reset()

    def output(self) -> FloatArray:
        """Noise-free :math:`y(t_k)`, shape (n,)."""
        return self._y.copy()

    def step(self, u: ArrayLike) -> FloatArray:
        """
        Hold ``u`` over :math:`[t_k, t_{k+1})`, advance to :math:`k+1`, return :math:`y(t_{k+1})`.

        Parameters
        ----------
        u
            Input :math:`(u_1, \\dots, u_n)`, finite; saturated to :attr:`input_limits` if set,
            then within :attr:`max_abs_input`.

        Returns
        -------
        numpy.ndarray
            :math:`y(t_{k+1})`, shape (n,).

        Raises
        ------
        PlantInputError
            (a ValueError) if ``u`` does not have n entries, is NaN/Inf or lies beyond
            :attr:`max_abs_input`; the plant stays at step k.
        PlantDivergedError
            If the output becomes non-finite; the plant stays at step k.
        """
        n = self._n
        u = _check_input('u', u, n)
        if self._input_limits is not None:
            lo, hi = np.array(self._input_limits).T
            u = np.clip(u, lo, hi)
        bound = self._max_abs_input
        if max(map(abs, u.tolist())) > bound:
            raise PlantInputError(f'u = {u.tolist()!r} lies beyond max_abs_input {bound!r}; '
                                  f'the plant stays at step {self._k}')
        k = self._k
        y = self._y_rest.copy()
        if self._summed:
            capacity = self._increments.shape[1]
            if k >= capacity:
                grown = np.zeros((n, 2 * capacity))
                grown[:, :capacity] = self._increments
                self._increments = grown
            self._increments[:, k] = u - self._u_previous
            # the blocks that end at k read the table up to lag 2 (k + 1) + 1
            self._ensure_tables(2 * k + 4)
            for i, j in self._summed:
                # y(t_{k+1}) = sum_n du[n] S((k + 1 - n) h - L): the kernel is S from lag 1
                y[i] += self._convolutions[(i, j)].value(k, self._increments[j], self._tables[i][j][1:])
        recursion = self._recursion
        if recursion is not None:
            span = self._lag_span
            ring = self._deviations
            ring[:, k % span] = u - self._initial_input
            now = k - recursion.lags
            # w[n] for n = k - lag and n - 1 (span > lag + 1 keeps both), zero for n < 0
            w_now = ring[recursion.inputs, now % span] * (now >= 0)
            w_before = ring[recursion.inputs, (now - 1) % span] * (now >= 1)
            y += recursion.advance(w_now, w_before)
        if not all(map(math.isfinite, y.tolist())):
            if self._summed:
                self._increments[:, k] = 0.0
            raise PlantDivergedError(
                f'plant output became non-finite at t={(k + 1) * self._sample_time:g} s '
                f'(step {k + 1}): {dict(zip(self._output_names, y.tolist()))}')
        if recursion is not None:
            recursion.commit()
        for i, j in self._summed:
            self._convolutions[(i, j)].commit(k, self._increments[j], self._tables[i][j][1:])
        self._k = k + 1
        self._u_previous = u
        self._y = y
        return y.copy()

    # -- extras ------------------------------------------------------------------------------

    def static_gain(self) -> FloatArray:
        """:math:`G(0)`, shape (n, n) (``inf`` entries for integrators)."""
        return _gain_matrix(self._elements)

    def frequency_response(self, w: ArrayLike) -> ComplexArray:
        """:math:`G(j\\omega)` with dead times, shape ``np.shape(w) + (n, n)``."""
        w = np.asarray(w, dtype=float)
        n = self._n
        return np.stack([np.stack([self._elements[i][j].frequency_response(w)
                                   for j in range(n)], axis=-1) for i in range(n)], axis=-2)

    def simulate(self, u: ArrayLike, method: str = 'direct') -> FloatArray:
        """
        Batch run from the initial steady state, reusing the plant's step tables.

        Does not touch the stepping state.  ``u`` is (N, n), the result ``y[k]`` is
        :math:`y(t_k)`, shape (N, n); ``method`` and errors as in :func:`simulate_zoh`.
        """
        n = self._n
        inputs = _check_batch_input(u, n)
        self._ensure_tables(inputs.shape[0])
        tables = [[self._tables[i][j][:inputs.shape[0]] for j in range(n)] for i in range(n)]
        return _simulate(self._elements, inputs, self._sample_time, self._initial_input,
                         self._input_limits, method, tables)

    def _ensure_tables(self, length: int) -> None:
        """Compute the step tables up to at least ``length`` samples, in whole chunks."""
        start = self._table_length
        if length <= start:
            return
        stop = start + -(-(length - start) // _TABLE_CHUNK) * _TABLE_CHUNK
        for i, j in self._active:
            table = self._tables[i][j]
            if stop > table.size:
                grown = np.zeros(max(stop, 2 * table.size))
                grown[:start] = table[:start]
                self._tables[i][j] = table = grown
            table[start:stop] = _step_table(self._elements[i][j], self._sample_time, start, stop)
        self._table_length = stop


#: The two-input two-output name of :class:`LinearPlant` (the same class), kept for the TITO code.
LinearTitoPlant = LinearPlant


def simulate_zoh(elements: Any, u: ArrayLike, sample_time: float,
                 initial_input: ArrayLike | None = None, input_limits: Any = None,
                 method: str = 'direct') -> FloatArray:
    """
    Exact sampled response of an n x n plant to zero-order-hold inputs, all at once.

    .. math::

        y_i[k] = y_i(t_k) = y_i^{\\mathrm{rest}}
            + \\sum_{j} \\bigl(\\Delta u_j * S_{ij}\\bigr)[k],
        \\qquad S_{ij}[m] = S_{ij}(mh - L_{ij}),\\; S_{ij}[0] = 0,

    the same numbers as ``y[0] = plant.output()`` and ``y[k] = plant.step(u[k-1])``
    (``u[k]`` acts from :math:`t_k` on, so it first shows in ``y[k+1]``).

    Parameters
    ----------
    elements
        n x n nested sequence of :class:`TransferElement` (n >= 1).
    u
        Inputs, shape (N, n); ``u[k]`` is held over :math:`[t_k, t_{k+1})`.
    sample_time
        :math:`h > 0` in seconds.
    initial_input
        Input held before :math:`t = 0`, n numbers; None: zeros.
    input_limits
        None or ``((lo1, hi1), ..., (lon, hin))`` to saturate ``u`` to.
    method
        ``'direct'`` (default: exact summation, agrees with stepping to ~1e-14, O(N^2) in
        compiled code) or ``'fft'`` (O(N log N), relative error ~1e-13 of the largest
        partial sums, for very long records); passed to :func:`scipy.signal.convolve`.

    Returns
    -------
    numpy.ndarray
        :math:`y(t_k)`, shape (N, n).

    Raises
    ------
    PlantInputError
        If ``u`` is not (N, n) or contains NaN/Inf.
    PlantDivergedError
        If the output becomes non-finite.
    """
    checked = _check_elements(elements)
    n = len(checked)
    return _simulate(checked, _check_batch_input(u, n), _check_sample_time(sample_time),
                     _check_input('initial_input', np.zeros(n) if initial_input is None else initial_input, n),
                     _check_limits(input_limits, n), method, None)


def _check_batch_input(u: Any, n: int) -> FloatArray:
    try:
        inputs = np.array(u, dtype=float)
    except (TypeError, ValueError):
        raise PlantInputError(f'u must be an (N, {n}) array of numbers, got {u!r}') from None
    if inputs.ndim != 2 or inputs.shape[1] != n:
        raise PlantInputError(f'u must have shape (N, {n}), got shape {inputs.shape}')
    if not np.all(np.isfinite(inputs)):
        row = int(np.flatnonzero(~np.all(np.isfinite(inputs), axis=1))[0])
        raise PlantInputError(f'u must be finite, got u[{row}] = {inputs[row].tolist()!r}')
    return inputs


def _simulate(elements: Elements, inputs: FloatArray, h: float, u0: FloatArray,
              limits: Limits | None, method: str, tables: list[list[FloatArray]] | None) -> FloatArray:
    """Validated core of :func:`simulate_zoh`; ``tables`` (N samples each) may be given."""
    if method not in ('direct', 'fft'):
        raise ValueError(f"method must be 'direct' or 'fft', got {method!r}")
    if limits is not None:
        lo, hi = np.array(limits).T
        inputs = np.clip(inputs, lo, hi)
    count = inputs.shape[0]
    y = np.tile(_rest_output(elements, u0), (count, 1))
    if count == 0:
        return y
    from scipy.signal import convolve     # here: scipy.signal takes a second to import
    increments = _zoh_increments(inputs, u0)
    n = len(elements)
    for i in range(n):
        for j in range(n):
            element = elements[i][j]
            if element.is_zero():
                continue
            table = tables[i][j] if tables is not None else _step_table(element, h, 0, count)
            # table[0] = S(-L) = 0, so increment n never acts on y[n] itself.
            y[:, i] += convolve(increments[:, j], table, method=method)[:count]
    if not np.all(np.isfinite(y)):
        row = int(np.flatnonzero(~np.all(np.isfinite(y), axis=1))[0])
        raise PlantDivergedError(f'plant output became non-finite at t={row * h:g} s '
                                 f'(sample {row}): {y[row].tolist()!r}')
    return y


# --------------------------------------------------------------------------------------------
# Built-in plants and plant files
# --------------------------------------------------------------------------------------------

_fo = TransferElement.first_order
_so = TransferElement.second_order

#: Built-in plants, ``name -> elements`` (``elements[i][j]``: input j -> output i).
#:
#: * ``G1``, Wood-Berry distillation column:
#:   ``[[12.8 e^-s/(16.7s+1), -18.9 e^-3s/(21s+1)],
#:   [6.6 e^-7s/(10.9s+1), -19.4 e^-3s/(14.4s+1)]]``
#: * ``G2``: ``[[e^-s/(s+1)^2, 0.3 e^-s/(s+1)^2], [0.3 e^-s/(s+1)^2, e^-s/(0.1s+1)^2]]``
#: * ``F1``, fractional example of this package (commensurate orders, one underdamped
#:   element, dead times that are not whole samples at its 0.2 s default):
#:   ``[[e^-0.5s/(2s^0.8+1), 0.4 e^-s/(3s^0.9+1)],
#:   [0.3 e^-0.7s/(2.5s^1.2+1), e^-0.3s/(1.5s^0.7+1)]]``
#: * ``OR3``, the Ogunnaike-Ray distillation column, 3 x 3 (Ogunnaike, B. A. and Ray, W. H.
#:   (1979), "Multivariable controller design for linear systems having multiple time delays",
#:   AIChE Journal 25(6), 1043-1057), the usual 3 x 3 benchmark of multiloop and relay
#:   autotuning (Luyben's (1986) BLT tuning, Ind. Eng. Chem. Process Des. Dev. 25, 654-660,
#:   is tried on it); time in minutes:
#:   ``[[0.66 e^-2.6s/(6.7s+1), -0.61 e^-3.5s/(8.64s+1), -0.0049 e^-s/(9.06s+1)],
#:   [1.11 e^-6.5s/(3.25s+1), -2.36 e^-3s/(5s+1), -0.01 e^-1.2s/(7.09s+1)],
#:   [-34.68 e^-9.2s/(8.15s+1), 46.2 e^-9.4s/(10.9s+1),
#:   0.87 (11.61s+1) e^-s/((3.89s+1)(18.8s+1))]]``.
#:   At its 0.25 default the dead times 2.6, 1.2, 9.2 and 9.4 are not whole samples;
#:   g33's denominator is expanded, :math:`(3.89s+1)(18.8s+1) = 73.132 s^2 + 22.69 s + 1`.
BUILTIN_PLANTS: dict[str, Elements] = {
    'G1': ((_fo(12.8, 16.7, 1.0), _fo(-18.9, 21.0, 3.0)),
           (_fo(6.6, 10.9, 7.0), _fo(-19.4, 14.4, 3.0))),
    'G2': ((_so(1.0, 1.0, 2.0, 1.0), _so(0.3, 1.0, 2.0, 1.0)),
           (_so(0.3, 1.0, 2.0, 1.0), _so(1.0, 0.01, 0.2, 1.0))),
    'F1': ((_fo(1.0, 2.0, 0.5, order=0.8), _fo(0.4, 3.0, 1.0, order=0.9)),
           (_fo(0.3, 2.5, 0.7, order=1.2), _fo(1.0, 1.5, 0.3, order=0.7))),
    'OR3': ((_fo(0.66, 6.7, 2.6), _fo(-0.61, 8.64, 3.5), _fo(-0.0049, 9.06, 1.0)),
            (_fo(1.11, 3.25, 6.5), _fo(-2.36, 5.0, 3.0), _fo(-0.01, 7.09, 1.2)),
            (_fo(-34.68, 8.15, 9.2), _fo(46.2, 10.9, 9.4),
             TransferElement((10.1007, 0.87), (1.0, 0.0), (73.132, 22.69, 1.0), (2.0, 1.0, 0.0), 1.0))),
}

#: Default sample times in seconds: G1 0.25 s, G2 1/32 s, F1 0.2 s; OR3 0.25 (a quarter of
#: its model's minute, which the simulator counts as its second).
BUILTIN_SAMPLE_TIMES: dict[str, float] = {'G1': 0.25, 'G2': 1.0 / 32.0, 'F1': 0.2, 'OR3': 0.25}


@dataclass(frozen=True)
class PlantSpec:
    """
    Everything needed to build a :class:`LinearPlant`.

    Attributes
    ----------
    name
        Built-in name or file path.
    elements
        n x n elements.
    sample_time
        Default sample time in seconds, or None (then :func:`make_plant` needs one).
    output_names
        Names of the n outputs; None (the default) becomes ``('y1', ..., 'yn')``.
    initial_input
        Input held before t = 0, n numbers; None (the default) becomes n zeros.
    input_limits
        None or ((lo1, hi1), ..., (lon, hin)).
    max_abs_input
        Largest accepted :math:`|u_j|` after saturation (see :class:`LinearPlant`).
    """

    name: str
    elements: Elements
    sample_time: float | None = None
    output_names: tuple[str, ...] | None = None
    initial_input: tuple[float, ...] | None = None
    input_limits: Limits | None = None
    max_abs_input: float = MAX_ABS_INPUT

    def __post_init__(self) -> None:
        # Frozen dataclass: the defaults that depend on n go in through object.__setattr__.
        n = len(self.elements)
        if self.output_names is None:
            object.__setattr__(self, 'output_names', _default_output_names(n))
        if self.initial_input is None:
            object.__setattr__(self, 'initial_input', (0.0,) * n)


_FILE_KEYS = {'outputs', 'sample_time', 'initial_input', 'input_limits', 'max_abs_input',
              'elements'}
_ELEMENT_KEYS = {'num', 'num_orders', 'den', 'den_orders', 'delay'}
# g<i><j> with one digit each: g111 could be g_{1,11} or g_{11,1}, so files describe up to 9 x 9.
_ELEMENT_NAME = re.compile(r'g([1-9])([1-9])')
_ELEMENTS_TEXT = 'a mapping with gij for i, j = 1..n, e.g. g11, g12, g21, g22 for a 2 x 2 plant'


def _element_names(n: int) -> list[str]:
    """``g11, g12, ..., gnn``, row by row (input j -> output i)."""
    return [f'g{i}{j}' for i in range(1, n + 1) for j in range(1, n + 1)]


def _element_names_text(n: int) -> str:
    names = _element_names(n)
    return ', '.join(names) if n <= 3 else f'{names[0]}, {names[1]}, ..., {names[-1]}'


def _element_from_mapping(where: str, data: Any) -> TransferElement:
    """One element from ``{num, num_orders, den, den_orders, delay}`` or a bare number."""
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        return TransferElement.constant(float(data))
    if not isinstance(data, Mapping):
        raise PlantConfigError(f'{where}: expected a mapping with keys num, den (and optional '
                               f'num_orders, den_orders, delay) or a number, got {data!r}')
    unknown = sorted(set(map(str, data)) - _ELEMENT_KEYS)
    if unknown:
        raise PlantConfigError(f'{where}: unknown keys {unknown}; valid keys are '
                               f'{sorted(_ELEMENT_KEYS)}')
    missing = [key for key in ('num', 'den') if key not in data]
    if missing:
        raise PlantConfigError(f'{where}: missing key(s) {missing}')

    def as_list(key: str) -> list[Any]:
        value = data[key]
        return list(value) if isinstance(value, (list, tuple)) else [value]

    num, den = as_list('num'), as_list('den')
    # Omitted orders mean an ordinary polynomial: len-1, ..., 1, 0.
    num_orders = as_list('num_orders') if 'num_orders' in data else list(range(len(num))[::-1])
    den_orders = as_list('den_orders') if 'den_orders' in data else list(range(len(den))[::-1])
    try:
        return TransferElement(tuple(num), tuple(num_orders), tuple(den), tuple(den_orders),
                               data.get('delay', 0.0))
    except TransferElementError as error:
        raise PlantConfigError(f'{where}: {error}') from None


def _spec_from_mapping(name: str, data: Any) -> PlantSpec:
    """
    A :class:`PlantSpec` from a file's mapping (see :func:`load_plant_file`).

    n is the largest index among the keys ``gij`` of ``elements``; every ``gij``, i, j = 1..n,
    must be there and nothing else.
    """
    if not isinstance(data, Mapping):
        raise PlantConfigError(f'{name}: expected a mapping with an "elements" key at the top '
                               f'level, got {type(data).__name__}: {data!r}')
    unknown = sorted(set(map(str, data)) - _FILE_KEYS)
    if unknown:
        raise PlantConfigError(f'{name}: unknown top-level keys {unknown}; valid keys are '
                               f'{sorted(_FILE_KEYS)}')
    if 'elements' not in data:
        raise PlantConfigError(f'{name}: missing "elements" ({_ELEMENTS_TEXT})')
    block = data['elements']
    if not isinstance(block, Mapping):
        raise PlantConfigError(f'{name}: "elements" must be {_ELEMENTS_TEXT}, got {block!r}')
    keys = [str(key) for key in block]
    indices = [match.groups() for match in map(_ELEMENT_NAME.fullmatch, keys) if match]
    n = max((int(index) for pair in indices for index in pair), default=0)
    expected = _element_names(n)
    missing = [key for key in expected if key not in keys]
    extra = sorted(set(keys) - set(expected))
    if n == 0 or missing or extra:
        needs = (f'needs exactly {_element_names_text(n)} for a {n} x {n} plant (n = {n}, the '
                 f'largest index among its keys; ' if n else 'needs keys gij, i, j = 1..n (')
        wide = [key for key in extra if re.fullmatch(r'g\d+', key)]
        hint = (f'; {wide} are no gij: i and j are one digit each (1..9), so a plant file is at '
                f'most 9 x 9' if wide else '')
        raise PlantConfigError(f'{name}: "elements" {needs}missing {missing}, unexpected {extra}){hint}')
    rows = tuple(tuple(_element_from_mapping(f'{name}: elements.g{i}{j}', block[f'g{i}{j}'])
                       for j in range(1, n + 1)) for i in range(1, n + 1))
    try:
        sample_time = (None if data.get('sample_time') is None
                       else _check_sample_time(data['sample_time']))
        outputs = data.get('outputs')
        names = _default_output_names(n) if outputs is None else outputs
        if (not isinstance(names, (list, tuple)) or len(names) != n
                or not all(isinstance(o, str) and o for o in names)):
            raise ValueError(f'outputs must be {_count(n)} non-empty strings (one per output of the '
                             f'{n} x {n} plant), got {outputs!r}')
        initial = data.get('initial_input')
        initial = _check_input('initial_input', np.zeros(n) if initial is None else initial, n)
        limits = _check_limits(data.get('input_limits'), n)
        max_abs_input = _check_max_abs_input(data.get('max_abs_input', MAX_ABS_INPUT))
        _rest_output(rows, initial)
    except ValueError as error:
        raise PlantConfigError(f'{name}: {error}') from None
    return PlantSpec(name, rows, sample_time, tuple(names), tuple(float(v) for v in initial),
                     limits, max_abs_input)


def load_plant_file(path: str | os.PathLike[str]) -> PlantSpec:
    """
    Read a plant description from YAML.

    A 2 x 2 (TITO) plant:

    .. code-block:: yaml

        outputs: [y1, y2]            # optional
        sample_time: 0.25            # optional default sample time
        initial_input: [0.0, 0.0]    # optional
        input_limits: [[-1, 1], [-1, 1]]   # optional
        max_abs_input: 1.0e+6        # optional, the default
        elements:                    # g_ij: input j -> output i
          g11: {num: [12.8], num_orders: [0], den: [16.7, 1.0], den_orders: [1, 0], delay: 1.0}
          g12: {num: [-18.9], den: [21.0, 1.0], delay: 3.0}   # orders default to len-1..0
          g21: {num: [6.6], den: [10.9, 1.0], delay: 7.0}
          g22: {num: [-19.4], den: [14.4, 1.0], delay: 3.0}

    An element may also be a bare number (a static gain, e.g. ``g12: 0``).

    An n x n plant has the elements ``gij`` for i, j = 1..n, all of them and no others; n is
    the largest index among the keys.  Each index is one digit (``g111`` could be
    :math:`g_{1,11}` or :math:`g_{11,1}`), so a file describes at most a 9 x 9 plant.
    ``outputs`` then has n names (default ``y1 ... yn``), ``initial_input`` n numbers and
    ``input_limits`` n pairs.  A 3 x 3 plant, the Ogunnaike-Ray column (``OR3``, also
    ``config/or3_ogunnaike_ray.yaml``):

    .. code-block:: yaml

        outputs: [y1, y2, y3]                      # optional, the default
        sample_time: 0.25
        initial_input: [0.0, 0.0, 0.0]             # optional, the default
        input_limits: [[-1, 1], [-1, 1], [-1, 1]]  # optional
        elements:
          g11: {num: [0.66], den: [6.7, 1.0], delay: 2.6}
          g12: {num: [-0.61], den: [8.64, 1.0], delay: 3.5}
          g13: {num: [-0.0049], den: [9.06, 1.0], delay: 1.0}
          g21: {num: [1.11], den: [3.25, 1.0], delay: 6.5}
          g22: {num: [-2.36], den: [5.0, 1.0], delay: 3.0}
          g23: {num: [-0.01], den: [7.09, 1.0], delay: 1.2}
          g31: {num: [-34.68], den: [8.15, 1.0], delay: 9.2}
          g32: {num: [46.2], den: [10.9, 1.0], delay: 9.4}
          # 0.87 (11.61 s + 1) / ((3.89 s + 1)(18.8 s + 1)), the product expanded
          g33: {num: [10.1007, 0.87], den: [73.132, 22.69, 1.0], delay: 1.0}

    Raises
    ------
    PlantConfigError
        (a ValueError) naming the file, the element and the problem: a missing or an
        unexpected ``gij`` (named), ``outputs``, ``initial_input`` or ``input_limits`` of a
        length other than n, a malformed element.
    """
    import yaml  # only needed for files; keeps the built-in path free of the dependency

    name = os.fspath(path)
    try:
        with open(name, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except OSError as error:
        raise PlantConfigError(f'{name}: cannot read plant file: {error}') from None
    except yaml.YAMLError as error:
        raise PlantConfigError(f'{name}: not valid YAML: {error}') from None
    return _spec_from_mapping(name, data)


def plant_spec(name_or_path: str | os.PathLike[str]) -> PlantSpec:
    """
    The :class:`PlantSpec` of a built-in plant (case-insensitive name) or of a YAML file.

    Raises
    ------
    UnknownPlantError
        If the name is not built in and no such file exists; the message lists the names.
    PlantConfigError
        If the file is malformed.
    """
    key = os.fspath(name_or_path)
    builtin = key.strip().upper()
    if builtin in BUILTIN_PLANTS:
        return PlantSpec(builtin, BUILTIN_PLANTS[builtin], BUILTIN_SAMPLE_TIMES[builtin])
    if os.path.isfile(key):
        return load_plant_file(key)
    raise UnknownPlantError(
        f'unknown plant {key!r}: not a built-in plant (valid names: '
        f'{", ".join(sorted(BUILTIN_PLANTS))}, case-insensitive) and no such YAML file')


def make_plant(name_or_path: str | os.PathLike[str], sample_time: float | None = None, *,
               output_names: Iterable[str] | None = None,
               initial_input: ArrayLike | None = None,
               input_limits: Any = None,
               max_abs_input: float | None = None) -> LinearPlant:
    """
    Build a :class:`LinearPlant` from a built-in name or a YAML file.

    Parameters
    ----------
    name_or_path
        ``'g1'``, ``'g2'``, ``'f1'``, ``'or3'`` (case-insensitive, see :data:`BUILTIN_PLANTS`)
        or the path of a YAML plant file (see :func:`load_plant_file`).
    sample_time
        Seconds; None takes the default (:data:`BUILTIN_SAMPLE_TIMES` or the file's).
    output_names, initial_input, input_limits, max_abs_input
        Override the plant's defaults (None keeps them).

    Raises
    ------
    UnknownPlantError, PlantConfigError
        See :func:`plant_spec`.
    ValueError
        If no sample time is given and the file has none.
    """
    spec = plant_spec(name_or_path)
    h = spec.sample_time if sample_time is None else sample_time
    if h is None:
        raise ValueError(f'{spec.name}: no sample_time in the file; pass sample_time=...')
    return LinearPlant(
        spec.elements, h,
        output_names=spec.output_names if output_names is None else tuple(output_names),
        initial_input=spec.initial_input if initial_input is None else initial_input,
        input_limits=spec.input_limits if input_limits is None else input_limits,
        max_abs_input=spec.max_abs_input if max_abs_input is None else max_abs_input)
