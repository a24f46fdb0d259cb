"""Describing-function basics of relay feedback and oscillation metrics.

For a relay of height :math:`d` and hysteresis :math:`\\varepsilon` fed by a
sinusoid of amplitude :math:`a \\ge \\varepsilon`, the describing function
(first harmonic of the output over the input) is

.. math::

    N(a) = \\frac{4d}{\\pi a}\\left(\\sqrt{1 - (\\varepsilon/a)^2}
           - j\\,\\frac{\\varepsilon}{a}\\right)
         = \\frac{4d}{\\pi a^2}\\left(\\sqrt{a^2-\\varepsilon^2} - j\\varepsilon\\right).

The harmonic-balance condition :math:`1 + N(a) G(j\\omega) = 0` gives the
point identified by a sustained oscillation of amplitude :math:`a` and
period :math:`T_{osc}`:

.. math::

    G(j\\omega_{osc}) = -\\frac{1}{N(a)}
      = -\\frac{\\pi}{4d}\\left(\\sqrt{a^2-\\varepsilon^2} + j\\varepsilon\\right),
    \\qquad \\omega_{osc} = 2\\pi / T_{osc}.

Without hysteresis this point lies on the negative real axis, so it is the
ultimate point: :math:`k_u = 4d/(\\pi a)`, :math:`\\omega_u = \\omega_{osc}`.

Accuracy: the describing function keeps only the first harmonic, so it is
exact only for a plant that filters the square wave to a sinusoid.  Exact
relay oscillations are known in closed form for two reference plants (ideal
relay, K > 0):

* integrator plus delay :math:`K e^{-\\theta s}/s` - the output is a triangle,
  :math:`T_{osc} = 4\\theta` (exact :math:`\\omega_u`), :math:`a = K d\\theta`,
  so :math:`k_{u,DF} = 4/(\\pi K\\theta)` against the true
  :math:`\\pi/(2K\\theta)`: :math:`k_{u,DF}/k_u = 8/\\pi^2 \\approx 0.81`
  (-19 %);
* FOPDT :math:`K e^{-\\theta s}/(\\tau s+1)` - :math:`a = K d(1-e^{-\\theta/\\tau})`,
  half period :math:`\\theta + \\tau\\ln(2 - e^{-\\theta/\\tau})`; the
  :math:`k_u` error goes from -19 % (lag dominant) through -15 % at
  :math:`\\theta/\\tau = 0.5`, -11 % at 1 and -3 % at 2 to +27 %
  (:math:`4/\\pi`, pure delay); the frequency is over-estimated by at most
  about 5 % (+0.1 % at 0.01, +2.8 % at 0.5, +3.9 % at 1, +4.6 % at 2, +2.6 %
  at 10, exact for the two limits).

So: :math:`\\omega_u` within 5 %, :math:`k_u` within -20 %/+30 % for any
FOPDT with an ideal relay (the accuracy the tests hold the estimates to).

Sampling adds up to one sample of extra loop delay (the relay switches on
the sample grid), which matters when :math:`h` is not small against
:math:`\\theta`.

Note that in the closed-loop relay experiment (relay in parallel with a PID)
the relay sees the loop :math:`G/(1 + GC)` from its output to the error, so
:func:`ultimate_from_relay` then gives the ultimate point of that loop, not of
:math:`G` alone.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

__all__ = [
    'describing_function',
    'relay_point',
    'ultimate_from_relay',
    'OscillationMetrics',
    'oscillation_metrics',
]


def _positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a real number, got {value!r}') from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f'{name} must be finite and > 0, got {value!r}')
    return value


def _hysteresis(hysteresis, amplitude: float) -> float:
    try:
        eps = float(hysteresis)
    except (TypeError, ValueError):
        raise ValueError(f'hysteresis must be a real number, got {hysteresis!r}') from None
    if not math.isfinite(eps) or eps < 0.0:
        raise ValueError(f'hysteresis must be finite and >= 0, got {hysteresis!r}')
    if eps >= amplitude:
        raise ValueError(f'hysteresis={eps!r} must be smaller than the oscillation amplitude '
                         f'{amplitude!r} (no describing function otherwise)')
    return eps


def describing_function(relay_height: float, amplitude: float,
                        hysteresis: float = 0.0) -> complex:
    """Describing function :math:`N(a)` of a relay with hysteresis.

    Parameters
    ----------
    relay_height : float
        Relay height :math:`d > 0`.
    amplitude : float
        Input amplitude :math:`a > \\varepsilon`.
    hysteresis : float, default 0
        Hysteresis half-width :math:`\\varepsilon \\ge 0`.

    Returns
    -------
    complex
        :math:`\\frac{4d}{\\pi a^2}(\\sqrt{a^2-\\varepsilon^2} - j\\varepsilon)`.

    Examples
    --------
    >>> round(describing_function(1.0, 4 / math.pi).real, 12)
    1.0
    """
    d = _positive('relay_height', relay_height)
    a = _positive('amplitude', amplitude)
    eps = _hysteresis(hysteresis, a)
    return 4.0 * d / (math.pi * a * a) * complex(math.sqrt(a * a - eps * eps), -eps)


def relay_point(relay_height: float, oscillation_amplitude: float, period: float,
                hysteresis: float = 0.0) -> tuple[float, complex]:
    """Frequency-response point identified by a relay oscillation.

    Returns
    -------
    w : float
        :math:`\\omega_{osc} = 2\\pi/T_{osc}` [rad/s].
    g : complex
        :math:`G(j\\omega_{osc}) \\approx -1/N(a)`.
    """
    T = _positive('period', period)
    n = describing_function(relay_height, oscillation_amplitude, hysteresis)
    return 2.0 * math.pi / T, -1.0 / n


def ultimate_from_relay(relay_height: float, oscillation_amplitude: float, period: float,
                        hysteresis: float = 0.0) -> tuple[float, float]:
    """Ultimate gain and frequency from a relay oscillation (describing function).

    .. math::

        k_u = \\frac{4d}{\\pi\\sqrt{a^2 - \\varepsilon^2}}, \\qquad
        \\omega_u = \\frac{2\\pi}{T_{osc}}.

    Without hysteresis :math:`k_u = 4d/(\\pi a) = 1/|G(j\\omega_u)|`.  With
    hysteresis the oscillation sits at the phase
    :math:`-\\pi + \\arcsin(\\varepsilon/a)`, not at :math:`-\\pi`; the returned
    :math:`k_u` is the hysteresis-corrected value
    :math:`-1/\\mathrm{Re}\\,G(j\\omega_{osc})`, the gain that brings the
    identified point's real part to -1 (Yu, *Autotuning of PID
    Controllers*).  It is close to the true ultimate gain when
    :math:`\\varepsilon \\ll a`; use :func:`relay_point` for the full point.

    Parameters
    ----------
    relay_height : float
        Relay height :math:`d > 0` (half the peak-to-peak output swing).
    oscillation_amplitude : float
        Amplitude :math:`a > \\varepsilon` of the relay's input (the error),
        half its peak-to-peak swing.
    period : float
        Oscillation period :math:`T_{osc} > 0` [s].
    hysteresis : float, default 0
        Relay hysteresis half-width :math:`\\varepsilon \\ge 0`.

    Returns
    -------
    ku : float
        Ultimate gain estimate.
    wu : float
        Ultimate frequency estimate [rad/s].

    Raises
    ------
    ValueError
        For non-positive height, amplitude or period, or
        :math:`\\varepsilon \\ge a`.

    Examples
    --------
    >>> ku, wu = ultimate_from_relay(1.0, 4 / math.pi, 2 * math.pi)
    >>> round(ku, 12), round(wu, 12)
    (1.0, 1.0)
    """
    d = _positive('relay_height', relay_height)
    a = _positive('oscillation_amplitude', oscillation_amplitude)
    T = _positive('period', period)
    eps = _hysteresis(hysteresis, a)
    ku = 4.0 * d / (math.pi * math.sqrt(a * a - eps * eps))
    return ku, 2.0 * math.pi / T


@dataclass(frozen=True, eq=False)
class OscillationMetrics:
    """Period and amplitude of a sustained oscillation.

    Attributes
    ----------
    period : float
        Mean of the analysed cycle periods [s].
    amplitude : float
        Mean of the analysed cycles' half peak-to-peak swing.
    frequency : float
        :math:`2\\pi/\\mathrm{period}` [rad/s].
    periods, amplitudes : ndarray
        Per-cycle values (between consecutive upward crossings), oldest first.
    crossings : ndarray
        Interpolated upward crossing times of the centred signal.
    offset : float
        Level subtracted before finding crossings.
    period_spread : float
        ``std(periods) / period`` (relative; 0 for a perfect oscillation).
    """

    period: float
    amplitude: float
    frequency: float
    periods: np.ndarray
    amplitudes: np.ndarray
    crossings: np.ndarray
    offset: float
    period_spread: float

    @property
    def n_cycles(self) -> int:
        """Number of analysed cycles."""
        return int(self.periods.size)


def oscillation_metrics(t, e, center: str | float = 'mean', deadband: float = 0.0,
                        cycles: int | None = None) -> OscillationMetrics:
    """Period and amplitude of a sustained oscillation from its zero crossings.

    The signal is centred (``e - offset``), upward crossings are located by
    linear interpolation between samples, each pair of consecutive crossings
    is one cycle: its period is the crossing interval and its amplitude is
    half the peak-to-peak swing inside it, :math:`(\\max e - \\min e)/2`.

    Parameters
    ----------
    t, e : array_like, shape (N,)
        Sample times (strictly increasing) and the signal (e.g. a loop error).
    center : 'mean', 'median' or float, default 'mean'
        Level around which crossings are counted.
    deadband : float, default 0
        Schmitt-trigger band against noise: a new upward crossing counts only
        after the centred signal went below ``-deadband`` and it is confirmed
        when it exceeds ``+deadband``; its time is the last interpolated zero
        crossing before that.
    cycles : int, optional
        Use only the last ``cycles`` cycles (e.g. to skip the transient).

    Returns
    -------
    OscillationMetrics

    Raises
    ------
    ValueError
        For bad arrays, or fewer than one full cycle.

    Examples
    --------
    >>> t = np.arange(0.0, 20.0, 0.001)
    >>> m = oscillation_metrics(t, 2.0 * np.sin(np.pi * t) + 1.0)
    >>> round(m.period, 6), round(m.amplitude, 4)
    (2.0, 2.0)
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    e = np.asarray(e, dtype=float).reshape(-1)
    if t.size != e.size:
        raise ValueError(f't and e must have the same length, got {t.size} and {e.size}')
    if t.size < 3:
        raise ValueError(f'need at least 3 samples, got {t.size}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise ValueError('t and e must be finite')
    if np.any(np.diff(t) <= 0):
        raise ValueError('t must be strictly increasing')
    deadband = float(deadband)
    if not math.isfinite(deadband) or deadband < 0:
        raise ValueError(f'deadband must be finite and >= 0, got {deadband!r}')
    if center == 'mean':
        offset = float(np.mean(e))
    elif center == 'median':
        offset = float(np.median(e))
    else:
        try:
            offset = float(center)
        except (TypeError, ValueError):
            raise ValueError(f"center must be 'mean', 'median' or a number, got {center!r}") \
                from None
    x = e - offset

    # candidate zero crossings (x_k <= 0 < x_{k+1}), interpolated
    k = np.nonzero((x[:-1] <= 0.0) & (x[1:] > 0.0))[0]
    tc_all = t[k] + (t[k + 1] - t[k]) * (-x[k]) / (x[k + 1] - x[k])
    if deadband > 0.0:
        crossings, idx = [], []
        armed = False
        last_cross = None
        j = 0
        for i in range(x.size):
            while j < k.size and k[j] < i:
                last_cross = j
                j += 1
            if x[i] < -deadband:
                armed = True
            elif armed and x[i] > deadband and last_cross is not None:
                crossings.append(tc_all[last_cross])
                idx.append(k[last_cross])
                armed = False
        tc = np.asarray(crossings)
        ki = np.asarray(idx, dtype=int)
    else:
        tc, ki = tc_all, k
    if tc.size < 2:
        raise ValueError(f'found {tc.size} upward crossing(s): need at least one full cycle')
    periods = np.diff(tc)
    amps = np.array([(np.max(e[a:b + 2]) - np.min(e[a:b + 2])) / 2.0
                     for a, b in zip(ki[:-1], ki[1:])])
    if cycles is not None:
        cycles = int(cycles)
        if cycles < 1:
            raise ValueError(f'cycles must be >= 1, got {cycles!r}')
        periods, amps, tc = periods[-cycles:], amps[-cycles:], tc[-(cycles + 1):]
    period = float(np.mean(periods))
    return OscillationMetrics(
        period=period, amplitude=float(np.mean(amps)), frequency=2.0 * math.pi / period,
        periods=periods, amplitudes=amps, crossings=tc, offset=offset,
        period_spread=float(np.std(periods) / period))
