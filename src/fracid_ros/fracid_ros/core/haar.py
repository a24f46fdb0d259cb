"""
Haar wavelets and the operational matrices of fractional integration and delay.

The window :math:`[0, T_f)` is cut into :math:`M = 2^J` blocks of width :math:`h = T_f / M`
with collocation points :math:`t_i = (2i - 1) T_f / (2M)`, :math:`i = 1 \\dots M`
(paper, eqs. 5-8).  A signal is a row vector of its block values :math:`f_s`, or of its Haar
coefficients :math:`c^T = f_s \\Phi^{-1}`, so that :math:`f(t) \\approx c^T H_M(t)`.

Two representations of every operator live here:

* the dense Haar wavelet operational matrices (HWOM) exactly as the paper writes them,
  :math:`P^\\alpha = \\Phi F^\\alpha \\Phi^{-1}` (eq. 9) and :math:`E_H = \\Phi E \\Phi^{-1}`
  (eq. 13), kept as the reference implementation;
* the first rows of the block-pulse matrices :math:`F^\\alpha` (eq. 10) and :math:`E` (eqs. 11-12).
  Both are upper-triangular Toeplitz, so products, inverses and the action on a row vector are
  truncated causal convolutions of their first rows.  At the collocation points the Haar
  matrices cancel, :math:`U^T E_H N D^{-1} \\Phi = u_s E N_F D_F^{-1}`, which is what makes the
  fast path of :mod:`fracid_ros.core.models` exact rather than an approximation of the dense one.
"""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike
from numpy.typing import NDArray
from scipy import fft as _fft
from scipy.special import digamma
from scipy.special import gammaln

FloatArray = NDArray[np.float64]


def check_resolution(m: object) -> int:
    """
    Return ``m`` as an int after checking that it is a power of two of at least 2.

    Raises
    ------
    TypeError
        If ``m`` is not an integer (``bool`` and ``float`` are refused).
    ValueError
        If ``m`` is not a power of two >= 2.

    """
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)):
        raise TypeError(f'resolution M must be an int; got {m!r} ({type(m).__name__})')
    m = int(m)
    if m < 2 or m & (m - 1):
        raise ValueError(f'resolution M must be a power of two >= 2; got {m}')
    return m


def collocation_points(m: int, t_final: float = 1.0) -> FloatArray:
    """
    Collocation points :math:`t_i = (2i - 1) T_f / (2M)`, the block midpoints (paper, eq. 8).

    Returns
    -------
    ndarray, shape (m,)

    """
    m = check_resolution(m)
    return (np.arange(m) + 0.5) * (float(t_final) / m)


def haar_matrix(m: int) -> FloatArray:
    """
    Haar matrix :math:`\\Phi`: column :math:`i` is :math:`H_M(t_i)` (paper, eqs. 5-7).

    Row 0 is :math:`h_0 = 1`; row :math:`m = 2^j + k` is the mother wavelet
    :math:`h_1(2^j t - k)` (values +1, -1 and 0, not normalised, as in the paper), so
    :math:`\\Phi \\Phi^T = \\mathrm{diag}(M, M, M/2, M/2, M/4, \\dots)`.

    """
    m = check_resolution(m)
    phi = np.zeros((m, m))
    phi[0] = 1.0
    level = 0
    while (1 << level) < m:
        width = m >> level            # collocation points under one wavelet of this level
        half = width // 2
        for k in range(1 << level):
            row = (1 << level) + k
            phi[row, k * width:k * width + half] = 1.0
            phi[row, k * width + half:(k + 1) * width] = -1.0
        level += 1
    return phi


def haar_matrix_inverse(m: int) -> FloatArray:
    """
    Inverse of :func:`haar_matrix`: :math:`\\Phi^{-1} = \\Phi^T \\mathrm{diag}(\\Phi \\Phi^T)^{-1}`.

    The rows of :math:`\\Phi` are orthogonal, so the inverse is exact and needs no solve.

    """
    phi = haar_matrix(m)
    return phi.T / np.sum(phi * phi, axis=1)


def block_pulse_integral_row(alpha: ArrayLike, m: int, h: float) -> FloatArray:
    """
    First row of the block-pulse fractional integration matrix :math:`F^\\alpha` (paper, eq. 10).

    .. math::

        F^\\alpha = \\frac{h^\\alpha}{\\Gamma(\\alpha + 2)}
        \\begin{bmatrix} f_1 & f_2 & \\cdots & f_M \\\\ & f_1 & \\cdots & f_{M-1}
        \\\\ & & \\ddots & \\vdots \\\\ & & & f_1 \\end{bmatrix},\\quad
        f_1 = 1,\\quad f_q = q^{\\alpha+1} - 2(q-1)^{\\alpha+1} + (q-2)^{\\alpha+1}.

    Entry :math:`q` is the average over block :math:`q` of the Riemann-Liouville integral of order
    :math:`\\alpha` of a unit pulse on block 1, so :math:`F^\\alpha` maps the block averages of a
    piecewise-constant signal exactly to the block averages of its fractional integral.
    Order 0 gives the identity's row, order 1 ordinary integration.

    Parameters
    ----------
    alpha : float or array_like, shape (p,)
        Orders (>= 0).  An array gives a batch of rows.
    m : int
        Number of blocks.
    h : float
        Block width.

    Returns
    -------
    ndarray, shape (m,) or (p, m)

    """
    a = np.asarray(alpha, dtype=float)
    if np.any(~np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f'integration orders must be finite and >= 0; got {alpha!r}')
    # f_q is the second difference of p_q = q^(a+1) with p_0 = p_(-1) = 0 (the textbook's
    # (q-2)^(a+1) at q = 1 stands for a block before the pulse, where the integral is zero).
    q = np.arange(1, m + 1, dtype=float)
    p = np.exp((a[..., None] + 1.0) * np.log(q))
    f = p.copy()
    f[..., 1:] -= 2.0 * p[..., :-1]
    f[..., 2:] += p[..., :-2]
    f[a == 0, 1:] = 0.0                     # order 0 is the identity, exactly
    scale = np.exp(a * np.log(h) - gammaln(a + 2.0))
    row = scale[..., None] * f
    return row


def block_pulse_integral_row_derivative(alpha: ArrayLike, m: int, h: float) -> tuple[FloatArray, FloatArray]:
    r"""
    The row of :func:`block_pulse_integral_row` and its derivative with respect to the order.

    .. math::

        \frac{\partial}{\partial\alpha}\Big[\frac{h^\alpha}{\Gamma(\alpha+2)} f_q\Big]
        = \frac{h^\alpha}{\Gamma(\alpha+2)}\Big[(\ln h - \psi(\alpha+2)) f_q
          + \Delta^2 (q^{\alpha+1} \ln q)\Big]

    with :math:`\psi` the digamma function and :math:`\Delta^2` the second difference that
    makes :math:`f_q` out of :math:`q^{\alpha+1}`.  The identifier's Jacobian uses it, so the
    fit needs no finite differences in the orders.
    """
    a = np.asarray(alpha, dtype=float)
    row = block_pulse_integral_row(a, m, h)
    q = np.arange(1, m + 1, dtype=float)
    lq = np.log(q)
    p = np.exp((a[..., None] + 1.0) * lq) * lq
    df = p.copy()
    df[..., 1:] -= 2.0 * p[..., :-1]
    df[..., 2:] += p[..., :-2]
    scale = np.exp(a * np.log(h) - gammaln(a + 2.0))
    drow = row * (np.log(h) - digamma(a + 2.0))[..., None] + scale[..., None] * df
    return row, drow


def held_input_integral_row(alpha: ArrayLike, m: int, h: float, delay: ArrayLike = 0.0) -> FloatArray:
    r"""
    First row of the operational matrix that takes a held input to samples of its fractional integral.

    For :math:`u` held at :math:`u_k` on :math:`[kh, (k+1)h)` and delayed by :math:`L = s h`,
    exactly

    .. math::

        (I^\alpha u(\cdot - L))((k+1)h) = \sum_{q=0}^{k} p_q\, u_{k-q}, \qquad
        p_q = \frac{h^\alpha}{\Gamma(\alpha + 1)} \big[(q+1-s)_+^\alpha - (q-s)_+^\alpha\big].

    This is the input side of eq. 23 with the delay of eqs. 11-13 in it, exact for any
    delay (the paper's :math:`E` shifts by whole blocks only; a delayed held input is still
    held, between instants shifted by :math:`L`).  Its companion for the output is
    :func:`block_pulse_integral_row` read on samples: the entries :math:`f_q` of eq. 10 are
    also the weights of the product trapezoidal rule, so :math:`F^\alpha` maps the samples
    :math:`y(h), \dots, y(Mh)` of a piecewise linear :math:`y` with :math:`y(0) = 0` exactly to
    the samples of :math:`I^\alpha y`.  Together they give the model's samples at the sample
    instants, the input exact and the output second-order (``paper-method.md``, facts 2, 3, 10).

    ``alpha`` and ``delay`` broadcast over a leading batch axis; the result is ``(..., m)``.
    """
    return _held_rows(alpha, m, h, delay, derivatives=False)


def held_input_integral_row_derivative(alpha: ArrayLike, m: int, h: float,
                                       delay: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""
    The row of :func:`held_input_integral_row` and its derivatives in the order and the delay,

    .. math::

        \frac{\partial p_q}{\partial\alpha} = (\ln h - \psi(\alpha+1))\, p_q
        + \frac{h^\alpha}{\Gamma(\alpha+1)}\big[x_1^\alpha \ln x_1 - x_0^\alpha \ln x_0\big],
        \qquad
        \frac{\partial p_q}{\partial L} = -\frac{\alpha h^{\alpha - 1}}{\Gamma(\alpha+1)}
        \big[x_1^{\alpha-1} - x_0^{\alpha-1}\big],

    with :math:`x_1 = (q + 1 - s)_+`, :math:`x_0 = (q - s)_+` (terms at :math:`x = 0` are 0; the
    delay derivative's :math:`x^{\alpha-1}` is taken at :math:`x \ge 10^{-3}`: for orders below
    1 it is unbounded where a sample meets the delayed switch).
    """
    return _held_rows(alpha, m, h, delay, derivatives=True)


def _held_rows(alpha, m, h, delay, derivatives):
    a = np.asarray(alpha, dtype=float)
    if np.any(~np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f'integration orders must be finite and >= 0; got {alpha!r}')
    s = np.broadcast_to(np.asarray(delay, dtype=float) / h, a.shape)
    if np.any(~np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f'delays must be finite and >= 0; got {delay!r}')
    # x0 at q is x1 at q - 1 (and 0 at q = 0, where (-s)_+ = 0): each power is taken once, on
    # x1, and the x0 terms are the same numbers one place on (bit for bit: q - s = (q - 1) + 1 - s).
    q = np.arange(m, dtype=float)
    x1 = np.clip(q + 1.0 - s[..., None], 0.0, None)
    aa = a[..., None]
    positive = x1 > 0
    with np.errstate(divide='ignore', invalid='ignore'):
        p1 = np.where(positive, np.power(x1, aa), 0.0)
    scale = np.exp(a * np.log(h) - gammaln(a + 1.0))[..., None]
    row = scale * _first_difference(p1)
    if not derivatives:
        return row
    with np.errstate(divide='ignore', invalid='ignore'):
        l1 = np.where(positive, p1 * np.log(np.where(positive, x1, 1.0)), 0.0)
        d1 = np.where(positive, np.power(np.maximum(x1, 1e-3), aa - 1.0), 0.0)
    d_alpha = row * (np.log(h) - digamma(a + 1.0))[..., None] + scale * _first_difference(l1)
    d_delay = -aa / h * scale * _first_difference(d1)
    return row, d_alpha, d_delay


def _first_difference(v: FloatArray) -> FloatArray:
    """``v[q] - v[q - 1]`` along the last axis, with ``v[-1] = 0``."""
    out = v.copy()
    out[..., 1:] -= v[..., :-1]
    return out


def delay_row(delay: float, m: int, h: float) -> FloatArray:
    """
    First row of the delay matrix :math:`E` for a delay of :math:`L = (n + \\varphi) h` (eqs. 11-12).

    The paper's :math:`E` shifts by whole blocks, which makes the criterion piecewise constant in
    :math:`L`.  Here the shift is :math:`(1 - \\varphi) S^n + \\varphi S^{n+1}` with :math:`S` the
    one-block shift: for a signal that is piecewise constant on the blocks this is the exact block
    average of :math:`u(t - L)`, and it is continuous and piecewise linear in :math:`L`.

    """
    if not np.isfinite(delay) or delay < 0:
        raise ValueError(f'delay must be finite and >= 0; got {delay!r}')
    shift = delay / h
    n = int(np.floor(shift))
    frac = shift - n
    row = np.zeros(m)
    if n < m:
        row[n] = 1.0 - frac
    if n + 1 < m:
        row[n + 1] = frac
    return row


def toeplitz_from_row(row: ArrayLike) -> FloatArray:
    """Upper-triangular Toeplitz matrix whose first row is ``row``."""
    r = np.asarray(row, dtype=float)
    m = r.shape[-1]
    idx = np.arange(m)
    lag = idx[None, :] - idx[:, None]
    out = np.where(lag >= 0, r[np.clip(lag, 0, m - 1)], 0.0)
    return out


def block_pulse_fractional_integral(alpha: float, m: int, t_final: float = 1.0) -> FloatArray:
    """Dense block-pulse fractional integration matrix :math:`F^\\alpha` (paper, eq. 10)."""
    m = check_resolution(m)
    return toeplitz_from_row(block_pulse_integral_row(alpha, m, t_final / m))


def haar_fractional_integral(alpha: float, m: int, t_final: float = 1.0) -> FloatArray:
    """HWOM of fractional integration :math:`P^\\alpha = \\Phi F^\\alpha \\Phi^{-1}` (paper, eq. 9)."""
    m = check_resolution(m)
    return haar_matrix(m) @ block_pulse_fractional_integral(alpha, m, t_final) @ haar_matrix_inverse(m)


def delay_matrix(delay: float, m: int, t_final: float = 1.0) -> FloatArray:
    """Dense block-pulse delay matrix :math:`E` (eqs. 11-12) with a sub-block delay, see :func:`delay_row`."""
    m = check_resolution(m)
    return toeplitz_from_row(delay_row(delay, m, t_final / m))


def haar_delay_matrix(delay: float, m: int, t_final: float = 1.0) -> FloatArray:
    """Haar delay operational matrix :math:`E_H = \\Phi E \\Phi^{-1}` (paper, eq. 13)."""
    m = check_resolution(m)
    return haar_matrix(m) @ delay_matrix(delay, m, t_final) @ haar_matrix_inverse(m)


def _fft_size(n: int) -> int:
    """
    The shortest transform length of at least ``n`` whose factors are small primes.

    Not the next power of two: a record's grid rarely is one, and pocketfft is as fast per point
    on lengths of factors 2, 3 and 5 (measured in the fit of the TRMS sample bag, 11 396 blocks:
    23 040 points instead of 32 768, the transforms' time 18.1 s instead of 27.0).
    """
    return _fft.next_fast_len(max(2, int(n)), real=True)


#: threads for a batch of transforms (scipy.fft's ``workers``; ``FRACID_FFT_WORKERS`` sets it).
#: One by default: two made the Jacobian of a 16 384-block fit 1.4 times faster in wall time,
#: but the identification tests 1.2 times slower (most batches are small, and the threads'
#: hand-offs cost more than they save on two cores).
FFT_WORKERS = max(1, int(os.environ.get('FRACID_FFT_WORKERS', '1')))


def convolution_size(m: int) -> int:
    """The transform length for causal convolutions of two length-``m`` rows (no wrap-around)."""
    return _fft_size(2 * m - 1)


def spectrum(a: ArrayLike, n: int) -> NDArray:
    """The real transform of the last axis of ``a`` zero-padded to ``n``: one factor of a convolution."""
    return _fft.rfft(np.asarray(a, dtype=float), n, workers=FFT_WORKERS)


def convolve_spectra(fa: NDArray, fb: NDArray, n: int, m: int) -> FloatArray:
    """
    First ``m`` terms of the causal convolution of the rows whose spectra (:func:`spectrum`, length
    ``n``) are ``fa`` and ``fb``; leading axes broadcast.  A spectrum used in several products is
    computed once.
    """
    with np.errstate(over='ignore', invalid='ignore'):
        return _fft.irfft(fa * fb, n, workers=FFT_WORKERS)[..., :m]


def causal_convolve(a: ArrayLike, b: ArrayLike, m: int | None = None) -> FloatArray:
    """
    First ``m`` terms of the causal convolution of the last axes of ``a`` and ``b`` (by FFT).

    This is the product of two upper-triangular Toeplitz matrices given by their first rows, or
    the action of such a matrix on a row vector.  Leading axes broadcast.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if m is None:
        m = max(a.shape[-1], b.shape[-1])
    n = _fft_size(a.shape[-1] + b.shape[-1] - 1)
    # Candidates of the global search may diverge; their overflow is detected downstream
    # (kernel_diverges), not an error here (convolve_spectra keeps numpy quiet about it).
    return convolve_spectra(spectrum(a, n), spectrum(b, n), n, m)


def series_inverse(d: ArrayLike) -> FloatArray:
    """
    First row of the inverse of the upper-triangular Toeplitz matrix with first row ``d``.

    Newton's iteration on power series, :math:`g \\leftarrow g (2 - d g) \\bmod x^{2n}`, doubles the
    number of correct terms each step: :math:`O(M \\log M)`.  Leading axes are a batch.

    With :math:`g` right to :math:`n` terms, :math:`e = 1 - d g` starts at :math:`x^n`, so a step
    to :math:`n_2 = \\min(2n, M)` terms only appends :math:`(g\\,e_{[n, n_2)})_{[0, n_2 - n)}`.  Both
    products are cyclic convolutions of length :math:`N \\ge n_2`: what wraps around in :math:`d g`
    lands below :math:`x^n`, which is not used, and the second product does not reach :math:`N`
    (five transforms of about :math:`2n` points a step instead of six of :math:`3n`).
    """
    d = np.asarray(d, dtype=float)
    m = d.shape[-1]
    if np.any(d[..., 0] == 0):
        raise ZeroDivisionError('the Toeplitz matrix is singular: its diagonal is zero')
    g = (1.0 / d[..., :1])
    n = 1
    while n < m:
        n2 = min(2 * n, m)
        size = _fft_size(n2)
        g_hat = spectrum(g, size)
        dg_high = convolve_spectra(spectrum(d[..., :n2], size), g_hat, size, n2)[..., n:]   # -e on [n, n2)
        g = np.concatenate([g, -convolve_spectra(g_hat, spectrum(dg_high, size), size, n2 - n)], axis=-1)
        n = n2
    return g
