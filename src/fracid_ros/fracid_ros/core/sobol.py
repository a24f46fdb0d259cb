r"""
Scrambled Sobol points for the global screening of :mod:`fracid_ros.core.solver`.

Sobol's sequence in base 2 in Gray-code order (Antonov and Saleev 1979): point :math:`n` is
point :math:`n - 1` with the direction number :math:`v_c` added bitwise modulo 2, :math:`c` the
lowest zero bit of :math:`n - 1`.  Dimension 1 has :math:`v_k = 2^{-k}` (van der Corput's
sequence); dimension :math:`j > 1` takes a primitive polynomial of degree :math:`s` over GF(2)
with inner coefficients :math:`a_1 \dots a_{s-1}` and initial odd integers :math:`m_1 \dots m_s`,
and continues with

.. math::

    m_k = 2 a_1 m_{k-1} \oplus 2^2 a_2 m_{k-2} \oplus \dots \oplus 2^{s-1} a_{s-1} m_{k-s+1}
          \oplus 2^s m_{k-s} \oplus m_{k-s}, \qquad v_k = m_k / 2^k

(Bratley and Fox 1988), the polynomials and initial numbers of Joe and Kuo (2008, the table
``new-joe-kuo-6.21201``).  The points are scrambled by a random linear matrix scrambling (a
random lower-triangular binary matrix with a unit diagonal applied to each direction number's
digits, Matousek 1998) and a random digital shift, which keeps every block of :math:`2^m`
points a :math:`(t, m, s)`-net and makes each point uniform on the unit cube.

Its own module because scipy's generator lives in ``scipy.stats``, whose import took 0.35-0.55 s
of every process that identifies (the offline command, the identifier node) and nothing else of
``scipy.stats`` is needed there.
"""

from __future__ import annotations

import numpy as np

#: binary digits of each coordinate: at most 2^BITS points
BITS = 30

#: dimensions 2, 3, ...: (degree s, inner coefficients a as an integer, initial m_1 .. m_s)
_DIRECTIONS = (
    (1, 0, (1,)),
    (2, 1, (1, 3)),
    (3, 1, (1, 3, 1)),
    (3, 2, (1, 1, 1)),
    (4, 1, (1, 1, 3, 3)),
    (4, 4, (1, 3, 5, 13)),
    (5, 2, (1, 1, 5, 5, 17)),
    (5, 4, (1, 1, 5, 5, 5)),
    (5, 7, (1, 1, 7, 11, 19)),
    (5, 11, (1, 1, 5, 1, 1)),
    (5, 13, (1, 1, 1, 3, 11)),
    (5, 14, (1, 3, 5, 5, 31)),
)

MAX_DIMENSIONS = 1 + len(_DIRECTIONS)


def direction_numbers(dimensions: int) -> np.ndarray:
    """Integer direction numbers :math:`v_k 2^{BITS}`, shape (dimensions, BITS), from the recurrence above."""
    if not 1 <= dimensions <= MAX_DIMENSIONS:
        raise ValueError(f'Sobol points are tabulated for 1 to {MAX_DIMENSIONS} dimensions; got {dimensions}')
    v = np.zeros((dimensions, BITS), dtype=np.int64)
    v[0] = [1 << (BITS - 1 - k) for k in range(BITS)]
    for j, (s, a, m) in enumerate(_DIRECTIONS[:dimensions - 1], start=1):
        row = [m_i << (BITS - 1 - i) for i, m_i in enumerate(m)]
        for i in range(s, BITS):
            value = row[i - s] ^ (row[i - s] >> s)
            for k in range(1, s):
                if (a >> (s - 1 - k)) & 1:
                    value ^= row[i - k]
            row.append(value)
        v[j] = row
    return v


def _scrambled(v: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Direction numbers through a random linear matrix scrambling, and a random digital shift."""
    dimensions = v.shape[0]
    # digit r of each direction number, the most significant first: (dimensions, BITS numbers, BITS digits)
    weights = 1 << np.arange(BITS - 1, -1, -1, dtype=np.int64)
    digits = (v[:, :, None] // weights) & 1
    lower = np.tril(rng.integers(0, 2, size=(dimensions, BITS, BITS)), -1) + np.eye(BITS, dtype=np.int64)
    scrambled = np.einsum('jrc,jkc->jkr', lower, digits) & 1
    shift = rng.integers(0, 2, size=(dimensions, BITS)) @ weights
    return scrambled @ weights, shift


def sobol_points(dimensions: int, count: int, seed: int | None = None, scramble: bool = True) -> np.ndarray:
    """
    The first ``count`` points of the (scrambled) Sobol sequence in ``dimensions`` dimensions,
    shape (count, dimensions), in [0, 1).  Deterministic for a given ``seed``; a power of two
    ``count`` is a net, the sample the global screening wants.
    """
    count = int(count)
    if not 1 <= count <= 2 ** BITS:
        raise ValueError(f'count must be between 1 and 2^{BITS}; got {count}')
    v = direction_numbers(dimensions)
    shift = np.zeros(dimensions, dtype=np.int64)
    if scramble:
        v, shift = _scrambled(v, np.random.default_rng(seed))
    # Gray code: the direction number of point n is that of the lowest zero bit of n - 1
    n = np.arange(1, count, dtype=np.int64)
    lowest_zero = np.zeros(n.size, dtype=np.int64)
    rest = n - 1
    while np.any(rest & 1):
        ones = (rest & 1).astype(bool)
        lowest_zero += ones
        rest = np.where(ones, rest >> 1, rest)
    steps = v[:, lowest_zero].T                                  # (count - 1, dimensions)
    points = np.empty((count, dimensions), dtype=np.int64)
    points[0] = shift
    points[1:] = shift ^ np.bitwise_xor.accumulate(steps, axis=0)
    return points / float(1 << BITS)


def scale(points: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Points of the unit cube mapped onto the box [lower, upper]."""
    return np.asarray(lower) + points * (np.asarray(upper) - np.asarray(lower))
