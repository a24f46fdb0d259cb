"""
Fractional-order transfer functions with delay and their response through the operational matrices.

A model is (paper, eqs. 15-16)

.. math::

    G(s) = \\frac{\\sum_j b_j s^{m_j}}{\\sum_i a_i s^{l_i}} e^{-L s},

with the named single-pole (eq. 25) and double-pole (eq. 27) structures

.. math::

    G(s) = \\frac{b_0 e^{-Ls}}{a_1 s^{l_1} + a_0},\\qquad
    G(s) = \\frac{b_0 e^{-Ls}}{a_2 s^{l_2} + a_1 s^{l_1} + a_0}.

Integrating the differential equation by the highest order :math:`l_n` gives the algebraic form
(eqs. 17-23) :math:`Y^T D = U^T E_H N` with

.. math::

    D = \\sum_i a_i P^{l_n - l_i},\\qquad N = \\sum_j b_j P^{l_n - m_j},\\qquad
    y(t) = U^T E_H N D^{-1} H_M(t).

:func:`simulate` evaluates this either densely, as written (``method='dense'``, :math:`O(M^3)`),
or as the causal convolution it reduces to at the collocation points (``method='fast'``,
:math:`O(M \\log M)`): :math:`y_s = u_s E N_F D_F^{-1}` with the block-pulse matrices, all
upper-triangular Toeplitz.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math

import numpy as np
from numpy.typing import ArrayLike

from fracid_ros.core.errors import InvalidModelError
from fracid_ros.core.haar import block_pulse_integral_row
from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.haar import check_resolution
from fracid_ros.core.haar import FloatArray
from fracid_ros.core.haar import haar_delay_matrix
from fracid_ros.core.haar import haar_fractional_integral
from fracid_ros.core.haar import haar_matrix
from fracid_ros.core.haar import haar_matrix_inverse
from fracid_ros.core.haar import series_inverse


def _as_tuple(name: str, values) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))
    except (TypeError, ValueError):
        raise InvalidModelError(f'{name} must be a sequence of numbers; got {values!r}') from None
    if not out:
        raise InvalidModelError(f'{name} must not be empty')
    if not all(math.isfinite(v) for v in out):
        raise InvalidModelError(f'{name} must be finite; got {out}')
    return out


def _check_orders(name: str, orders: tuple[float, ...]) -> None:
    if any(o < 0 for o in orders):
        raise InvalidModelError(f'{name} must be >= 0; got {orders}')
    if any(b >= a for a, b in zip(orders, orders[1:])):
        raise InvalidModelError(f'{name} must be strictly decreasing (highest order first); got {orders}')


@dataclass(frozen=True)
class FractionalModel:
    """
    A fractional-order transfer function :math:`\\sum_j b_j s^{m_j} / \\sum_i a_i s^{l_i}\\, e^{-Ls}`.

    Coefficients and orders are listed highest order first (the model JSON's convention).
    Validated on construction: equal lengths, finite values, orders >= 0 and strictly decreasing,
    a proper model (the highest numerator order does not exceed the highest denominator order)
    and a delay >= 0.
    """

    num_coefficients: tuple[float, ...]
    num_orders: tuple[float, ...]
    den_coefficients: tuple[float, ...]
    den_orders: tuple[float, ...]
    delay: float = 0.0
    structure: str = field(default='general', compare=False)

    def __post_init__(self) -> None:
        for name in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders'):
            object.__setattr__(self, name, _as_tuple(name, getattr(self, name)))
        if len(self.num_coefficients) != len(self.num_orders):
            raise InvalidModelError(
                f'num_coefficients and num_orders differ in length: '
                f'{len(self.num_coefficients)} vs {len(self.num_orders)}')
        if len(self.den_coefficients) != len(self.den_orders):
            raise InvalidModelError(
                f'den_coefficients and den_orders differ in length: '
                f'{len(self.den_coefficients)} vs {len(self.den_orders)}')
        _check_orders('num_orders', self.num_orders)
        _check_orders('den_orders', self.den_orders)
        if self.num_orders[0] > self.den_orders[0]:
            raise InvalidModelError(
                f'the model is improper: numerator order {self.num_orders[0]} exceeds '
                f'denominator order {self.den_orders[0]}')
        if self.den_coefficients[0] == 0:
            raise InvalidModelError('the leading denominator coefficient must not be zero')
        try:
            delay = float(self.delay)
        except (TypeError, ValueError):
            raise InvalidModelError(f'delay must be a number of seconds; got {self.delay!r}') from None
        if not math.isfinite(delay) or delay < 0:
            raise InvalidModelError(f'delay must be finite and >= 0; got {self.delay!r}')
        object.__setattr__(self, 'delay', delay)

    @classmethod
    def single_pole(cls, b0: float, a1: float, l1: float, a0: float, delay: float = 0.0) -> 'FractionalModel':
        """Single fractional pole :math:`b_0 e^{-Ls} / (a_1 s^{l_1} + a_0)` (paper, eq. 25)."""
        return cls((b0,), (0.0,), (a1, a0), (l1, 0.0), delay, structure='fo1')

    @classmethod
    def double_pole(cls, b0: float, a2: float, l2: float, a1: float, l1: float, a0: float,
                    delay: float = 0.0) -> 'FractionalModel':
        """Double fractional pole :math:`b_0 e^{-Ls} / (a_2 s^{l_2} + a_1 s^{l_1} + a_0)` (paper, eq. 27)."""
        return cls((b0,), (0.0,), (a2, a1, a0), (l2, l1, 0.0), delay, structure='fo2')

    @classmethod
    def parallel(cls, first: 'FractionalModel', second: 'FractionalModel',
                 structure: str = 'general') -> 'FractionalModel':
        r"""
        The sum of two models with the same delay as one ratio: :math:`(N_1 D_2 + N_2 D_1) / (D_1 D_2)\, e^{-Ls}`.

        Terms of equal order (to 1e-12) are merged, terms whose coefficients cancel dropped.
        Two fractional lags in parallel, :math:`K_1 / (\tau_1^{l_1} s^{l_1} + 1) + K_2 /
        (\tau_2^{l_2} s^{l_2} + 1)`, give a numerator of orders :math:`l_1` and :math:`l_2` (a
        zero) over a denominator of orders :math:`l_1 + l_2`, :math:`l_1`, :math:`l_2`, 0.
        """
        if abs(first.delay - second.delay) > 1e-12 * max(1.0, first.delay):
            raise InvalidModelError(f'parallel models must share their delay; got {first.delay} and {second.delay}')

        def product(a, b):
            return [(ca * cb, oa + ob) for ca, oa in a for cb, ob in b]

        def terms(coefficients, orders):
            return list(zip(coefficients, orders))

        def collect(pairs):
            merged = {}
            for c, o in pairs:
                key = next((k for k in merged if abs(k - o) <= 1e-12 * max(1.0, abs(o))), o)
                merged[key] = merged.get(key, 0.0) + c
            kept = sorted(((o, c) for o, c in merged.items() if c != 0.0), reverse=True)
            return tuple(c for _, c in kept) or (0.0,), tuple(o for o, _ in kept) or (0.0,)

        n1, d1 = terms(first.num_coefficients, first.num_orders), terms(first.den_coefficients, first.den_orders)
        n2, d2 = terms(second.num_coefficients, second.num_orders), terms(second.den_coefficients, second.den_orders)
        num = collect(product(n1, d2) + product(n2, d1))
        den = collect(product(d1, d2))
        return cls(num[0], num[1], den[0], den[1], first.delay, structure=structure)

    @classmethod
    def lag_pair(cls, k1: float, a1: float, l1: float, k2: float, a2: float, l2: float,
                 delay: float = 0.0) -> 'FractionalModel':
        r"""Two fractional lags in parallel, :math:`(K_1 / (a_1 s^{l_1} + 1) + K_2 / (a_2 s^{l_2} + 1))\, e^{-Ls}`."""
        return cls.parallel(cls.single_pole(k1, a1, l1, 1.0, delay), cls.single_pole(k2, a2, l2, 1.0, delay),
                            structure='fo1+fo1')

    @classmethod
    def from_dict(cls, data: dict) -> 'FractionalModel':
        """Build from the model JSON's element object (see ``docs/interfaces.md``)."""
        try:
            return cls(data['num_coefficients'], data['num_orders'], data['den_coefficients'],
                       data['den_orders'], data.get('delay', 0.0))
        except KeyError as exc:
            raise InvalidModelError(f'model element lacks the key {exc.args[0]!r}') from None

    def to_dict(self) -> dict:
        """The model JSON's element object."""
        return {
            'num_coefficients': list(self.num_coefficients),
            'num_orders': list(self.num_orders),
            'den_coefficients': list(self.den_coefficients),
            'den_orders': list(self.den_orders),
            'delay': self.delay,
        }

    def frequency_response(self, w: ArrayLike) -> np.ndarray:
        """
        :math:`G(j\\omega)` with the principal branch :math:`(j\\omega)^a = \\omega^a e^{j\\pi a/2}`.

        Returns a complex array of the shape of ``w``.
        """
        w = np.asarray(w, dtype=float)
        jw = 1j * w[..., None]
        with np.errstate(divide='ignore', invalid='ignore'):
            num = np.sum(np.asarray(self.num_coefficients) * _jw_power(w, self.num_orders), axis=-1)
            den = np.sum(np.asarray(self.den_coefficients) * _jw_power(w, self.den_orders), axis=-1)
            return num / den * np.exp(-jw[..., 0] * self.delay)

    def static_gain(self) -> float:
        """:math:`G(0)`: the ratio of the order-0 coefficients (inf for an integrating model)."""
        num0 = sum(b for b, o in zip(self.num_coefficients, self.num_orders) if o == 0)
        den0 = sum(a for a, o in zip(self.den_coefficients, self.den_orders) if o == 0)
        if den0 == 0:
            return math.copysign(math.inf, num0) if num0 else math.nan
        return num0 / den0

    def normalised(self) -> 'FractionalModel':
        """The same model with the order-0 denominator coefficient scaled to 1 (removes eq. 34's redundant scale)."""
        den0 = sum(a for a, o in zip(self.den_coefficients, self.den_orders) if o == 0)
        if den0 == 0:
            den0 = self.den_coefficients[0]
        return FractionalModel(tuple(b / den0 for b in self.num_coefficients), self.num_orders,
                               tuple(a / den0 for a in self.den_coefficients), self.den_orders,
                               self.delay, structure=self.structure)

    def format(self, name: str = 'G', digits: int = 4) -> str:
        """Plain-text form in the paper's notation, e.g. ``g11(s) = 12.67 / (17.01 s^0.952 + 0.95) e^(-0.84 s)``."""
        def poly(coeffs, orders):
            # orders that differ beyond the digits shown (a lag pair's two near-integer orders)
            # are printed with as many more as tell them apart
            places = digits
            while places < 15 and len({f'{o:.{places}g}' for o in orders}) < len(orders):
                places += 1
            terms = []
            for c, o in zip(coeffs, orders):
                cs = f'{c:.{digits}g}'
                text = f'{o:.{places}g}'
                if o == 0:
                    terms.append(cs)
                elif o == 1:
                    terms.append(f'{cs} s')
                else:
                    terms.append(f'{cs} s^{text}')
            text = ' + '.join(terms).replace('+ -', '- ')
            return f'({text})' if len(terms) > 1 else text
        out = f'{name}(s) = {poly(self.num_coefficients, self.num_orders)} / ' \
              f'{poly(self.den_coefficients, self.den_orders)}'
        if self.delay > 0:
            out += f' e^(-{self.delay:.{digits}g} s)'
        return out

    def __str__(self) -> str:
        return self.format()


def _jw_power(w: np.ndarray, orders) -> np.ndarray:
    o = np.asarray(orders, dtype=float)
    mag = np.where(o == 0, 1.0, np.abs(w[..., None]) ** o)
    return mag * np.exp(1j * np.pi / 2 * o * np.sign(w[..., None]))


def operator_row(coefficients: ArrayLike, orders: ArrayLike, top_order: ArrayLike, m: int, h: float) -> FloatArray:
    """
    First row of :math:`\\sum_i c_i F^{l_n - o_i}`, the block-pulse form of eqs. 19-20.

    All arguments may carry a leading batch axis: ``coefficients`` and ``orders`` of shape
    ``(p, n)``, ``top_order`` of shape ``(p,)``; the result is ``(p, m)``.
    """
    c = np.asarray(coefficients, dtype=float)
    o = np.asarray(orders, dtype=float)
    top = np.asarray(top_order, dtype=float)
    rows = block_pulse_integral_row(top[..., None] - o, m, h)
    return np.einsum('...n,...nm->...m', c, rows)


def model_kernel(model: FractionalModel, m: int, h: float) -> FloatArray:
    """
    First row of :math:`N_F D_F^{-1}` (no delay): the model's block-pulse pulse response.

    Raises
    ------
    InvalidModelError
        If the block-pulse recursion diverges at this block width (a coarse ``h`` against fast
        dynamics can make the discrete double-pole recursion unstable: choose a finer ``h``).

    """
    top = model.den_orders[0]
    d = operator_row(model.den_coefficients, model.den_orders, top, m, h)
    n = operator_row(model.num_coefficients, model.num_orders, top, m, h)
    g = causal_convolve(n, series_inverse(d), m)
    if not np.all(np.isfinite(g)) or kernel_diverges(g):
        raise InvalidModelError(
            f'the block-pulse recursion of {model} diverges at block width h = {h:g} s; '
            f'use a finer block width (larger M or a shorter window)')
    return g


def kernel_diverges(g: np.ndarray) -> np.ndarray:
    """
    Tell, per row, whether a pulse response grows without bound instead of settling.

    The step response of a stable model is bounded; a recursion that has become unstable shows a
    tail whose partial sums grow far beyond anything earlier.  The test: the largest step-response
    value over the last quarter exceeds 1e3 times that over the first three quarters, or is not
    finite.
    """
    s = np.abs(np.cumsum(g, axis=-1))
    q = max(1, g.shape[-1] * 3 // 4)
    head = np.max(s[..., :q], axis=-1)
    tail = np.max(s[..., q:], axis=-1) if g.shape[-1] > q else head
    return ~np.isfinite(tail) | (tail > 1e3 * np.maximum(head, 1e-300))


def shift_blocks(y: ArrayLike, delay: ArrayLike, h: float) -> FloatArray:
    """
    Apply the sub-block delay of :func:`fracid_ros.core.haar.delay_row` to block signals.

    ``y`` of shape ``(..., m)`` and ``delay`` broadcastable to the leading axes.
    Equivalent to the product with the delay matrix, without building it.
    """
    y = np.asarray(y, dtype=float)
    d = np.asarray(delay, dtype=float)
    shift = d / h
    n = np.floor(shift).astype(int)
    frac = shift - n
    m = y.shape[-1]
    padded = np.concatenate([np.zeros(y.shape[:-1] + (m + 1,)), y], axis=-1)
    idx = np.arange(m)
    base = (m + 1) + idx - n[..., None]
    i0 = np.clip(base, 0, 2 * m)
    i1 = np.clip(base - 1, 0, 2 * m)
    return (1.0 - frac[..., None]) * np.take_along_axis(padded, i0, -1) \
        + frac[..., None] * np.take_along_axis(padded, i1, -1)


def simulate(model: FractionalModel, u: ArrayLike, t_final: float, method: str = 'fast') -> FloatArray:
    """
    Response of ``model`` to the block values ``u`` over a window of length ``t_final`` (eq. 23).

    Parameters
    ----------
    model : FractionalModel
    u : array_like, shape (M,)
        Block averages of the input (deviation from the initial steady state), :math:`M = 2^J`.
    t_final : float
        Window length :math:`T_f`; the block width is :math:`h = T_f / M`.
    method : {'fast', 'dense'}
        ``'dense'`` builds :math:`\\Phi`, :math:`P^\\alpha` and :math:`E_H` and evaluates
        :math:`U^T E_H N D^{-1} \\Phi` as the paper writes it (the reference);
        ``'fast'`` evaluates :math:`u_s E N_F D_F^{-1}` as causal convolutions.

    Returns
    -------
    ndarray, shape (M,)
        The output's block values at the collocation points.

    """
    u = np.asarray(u, dtype=float)
    if u.ndim != 1:
        raise ValueError(f'u must be one-dimensional; got shape {u.shape}')
    m = check_resolution(len(u))
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f't_final must be finite and > 0; got {t_final!r}')
    h = t_final / m
    if method == 'fast':
        y = causal_convolve(u, model_kernel(model, m, h), m)
        return shift_blocks(y, model.delay, h)
    if method == 'dense':
        return _simulate_dense(model, u, t_final)
    raise ValueError(f"method must be 'fast' or 'dense'; got {method!r}")


def _simulate_dense(model: FractionalModel, u: np.ndarray, t_final: float) -> FloatArray:
    m = len(u)
    top = model.den_orders[0]
    eye = np.eye(m)

    def hwom(order):
        return eye if order == 0 else haar_fractional_integral(order, m, t_final)

    d = sum(a * hwom(top - o) for a, o in zip(model.den_coefficients, model.den_orders))
    n = sum(b * hwom(top - o) for b, o in zip(model.num_coefficients, model.num_orders))
    u_haar = u @ haar_matrix_inverse(m)                   # U^T = u_s Phi^-1
    rhs = u_haar @ haar_delay_matrix(model.delay, m, t_final) @ n
    y_haar = np.linalg.solve(d.T, rhs)                    # Y^T D = U^T E_H N
    return y_haar @ haar_matrix(m)                         # y(t_i) = Y^T H_M(t_i)
