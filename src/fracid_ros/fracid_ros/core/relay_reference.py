r"""
The classic reference of decentralised relay autotuning: ultimate points, Ziegler-Nichols, BLT.

The classic relay autotuning of n loops (TITO: n = 2): ultimate gains and periods of the loops
(from the relay oscillation of the record, :func:`relay_ultimate`, or from the model), Ziegler-Nichols settings
:math:`K_{ZN} = K_u/2.2`, :math:`T_{ZN} = P_u/1.2`, detuned by the biggest log-modulus tuning
(Luyben, *Ind. Eng. Chem. Process Des. Dev.* 25, 1986): :math:`K_c = K_{ZN}/F`,
:math:`T_I = F\,T_{ZN}`, with :math:`F` such that

.. math::

    L_{cm}^{\max} = \max_\omega 20 \log_{10}\Bigl|\frac{W}{1 + W}\Bigr| = 2n\ \mathrm{dB}
    \ (= 4\ \mathrm{dB},\ n = 2),\qquad W = -1 + \det(I + G C),

evaluated on the model.  :math:`L_{cm}` grows as F falls (all gains up together), so F is the
root of :math:`L_{cm}^{\max}(F) = 2n` bracketed by doubling from 1 (Luyben's F >= 1: the
Ziegler-Nichols settings themselves when they already meet it).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import _finite
from fracid_ros.core.robustness import FrequencyData
from fracid_ros.core.robustness import _characteristic_time
from fracid_ros.core.robustness import _check_models
from fracid_ros.core.robustness import lcm_max
from fracid_ros.core.robustness import pid_frequency_response
from fracid_ros.core.robustness import sampled_frequency_response

__all__ = ['BltResult', 'blt', 'relay_ultimate', 'ultimate_from_model', 'ziegler_nichols']


def ultimate_from_model(model, h: float = 0.0, w_max: float | None = None,
                        sign: float | None = None) -> tuple[float, float]:
    """
    Ultimate gain and period of one element under proportional control.

    The first frequency where the phase lag of :math:`\\sigma G` reaches 180 degrees (the sampled
    :math:`G_d` for ``h > 0``): :math:`K_u = 1/G(j\\omega_u)` (real, of the sign :math:`\\sigma`),
    :math:`P_u = 2\\pi/\\omega_u`.  :math:`\\sigma` is ``sign`` (e.g. that of the running
    controller) or the sign of the static gain.

    Raises
    ------
    ValueError
        If the phase lag stays below 180 degrees, or :math:`\\sigma G(0) < 0` (the model
        contradicts the sign of the loop).
    """
    k0 = model.static_gain()
    sign = math.copysign(1.0, k0 if sign is None or sign == 0 else sign)
    if math.isfinite(k0) and k0 * sign < 0:
        raise ValueError(f'{model} has a static gain of sign {math.copysign(1, k0):+.0f}, the loop runs with '
                         f'gains of sign {sign:+.0f}: the model contradicts the loop')
    hi = w_max or (math.pi / h if h > 0 else 1e3 / max(_characteristic_time(model), 1e-9))
    w = np.logspace(math.log10(hi) - 6, math.log10(hi), 6001)
    g = sign * sampled_frequency_response(model, w, h)
    phase = np.unwrap(np.angle(g))
    below = np.flatnonzero(phase <= -math.pi)
    if below.size == 0 or below[0] == 0:
        raise ValueError(f'the phase lag of {model} does not reach 180 deg below {hi:.3g} rad/s: no ultimate point')
    k = below[0]

    def f(logw):
        ph = np.unwrap(np.angle(sign * sampled_frequency_response(model, np.array([w[k - 1], math.exp(logw)]), h)))
        return ph[-1] + math.pi
    wu = math.exp(optimize.brentq(f, math.log(w[k - 1]), math.log(w[k]), xtol=1e-13))
    gu = sampled_frequency_response(model, np.array([wu]), h)[0]
    return float(sign / abs(gu)), float(2.0 * math.pi / wu)


def _oscillation(t: np.ndarray, x: np.ndarray, skip: int = 1, deadband: float = 0.0) -> tuple[float, float, int]:
    """
    Mean period and half peak-to-peak amplitude of the cycles after the first ``skip``, and their count.

    The cycles are relay_pid's (:func:`relay_pid.relay_analysis.oscillation_metrics`: upward
    crossings of the mean, with its Schmitt trigger of half-width ``deadband``), so the offline
    reference and the node's own relay analysis count the same oscillation.  Imported here, not
    with the module: the tuning core and ``fracid tune`` work without relay_pid installed, and only
    the reference from a relay record needs its analysis.
    """
    from relay_pid.relay_analysis import oscillation_metrics
    metrics = oscillation_metrics(t, x, deadband=deadband)
    if metrics.n_cycles < 1 + skip:
        raise ValueError(f'found {metrics.n_cycles + 1} upward crossings: need at least {2 + skip} for '
                         f'{1 + skip} cycles')
    return (float(np.mean(metrics.periods[skip:])), float(np.mean(metrics.amplitudes[skip:])),
            int(metrics.n_cycles - skip))


def relay_ultimate(t: ArrayLike, y: ArrayLike, relay: ArrayLike, loops: LoopSettings, heights,
                   signs=None, window: float | None = None, skip: int = 1, deadband=None,
                   smooth=1) -> tuple:
    """
    Ultimate gain and period of each loop from a closed-loop relay record (describing function).

    The relay of loop i (height :math:`d_i`) in parallel with its running PID makes the loop
    oscillate where :math:`1 + (C_i + \\sigma_i K_u') G_i^{\\mathrm{eff}} = 0`, with
    :math:`K_u' = 4 d_i / (\\pi a_i)` (``relay_pid.relay_analysis.ultimate_from_relay``) and :math:`a_i`,
    :math:`P_i` the amplitude and period of the loop's measured output (half peak-to-peak and the
    mean interval of upward mean crossings, the first ``skip`` cycles left out:
    ``relay_pid.relay_analysis.oscillation_metrics``).  The ultimate gain of the loop (the other loop
    closed, as it was in the experiment) is then :math:`K_u = \\sigma_i |C_i(e^{j\\omega_i h}) +
    \\sigma_i K_u'|`: exactly :math:`k_p + \\sigma_i K_u'` for a P controller; for PI/PID the
    phase of :math:`C_i` at :math:`\\omega_i` is neglected.  :math:`\\sigma_i` is the sign of the
    loop's process gain.

    Parameters
    ----------
    t : array_like, shape (N,)
    y : array_like, shape (n, N)
        Measured outputs by output index.
    relay : array_like, shape (N,)
        1 where a relay was in.
    loops : LoopSettings
        The loops as they ran in the experiment (pairing, PIDs).
    heights, signs : sequence of n float
        Relay heights and process-gain signs by loop (signs default to +1).
    window : float, optional
        Analyse only this long from the first relay sample (s).
    deadband : sequence of n float, optional
        Schmitt-trigger band of the crossings by loop (0: none, the classic analysis); under
        measurement noise a few noise standard deviations, or noise crossings shorten the period.
    smooth : int or 'auto'
        Width (samples) of a centred moving average applied before the analysis (1: none); it
        keeps noise peaks out of the amplitude.  'auto': a twentieth of the period found without
        it (the fundamental then loses less than 0.5 %).

    Returns
    -------
    ((Ku1, Pu1), ..., (Kun, Pun))
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    on = np.asarray(relay) > 0.5
    if not np.any(on):
        raise ValueError('the record has no relay samples')
    k0 = int(np.flatnonzero(on)[0])
    sel = np.arange(t.size) >= k0
    sel &= on
    if window is not None:
        sel &= t < t[k0] + window
    n = loops.n
    signs = (1,) * n if signs is None else tuple(signs)
    deadband = (0.0,) * n if deadband is None else tuple(deadband)
    for name, values in (('heights', tuple(heights)), ('signs', signs), ('deadband', deadband)):
        if len(values) != n:
            raise ValueError(f'{name} needs {n} values (one per loop); got {values!r}')
    out = []
    for i in range(n):
        d = _finite('relay height', heights[i])
        if d <= 0:
            raise ValueError(f'relay heights must be > 0; got {heights!r}')
        sigma = 1.0 if signs[i] >= 0 else -1.0
        x = y[loops.pairing[i][0], sel]
        width = smooth
        if smooth == 'auto':
            width = int(round(_oscillation(t[sel], x, skip, float(deadband[i]))[0] / (20.0 * loops.sample_time)))
        if int(width) > 1:
            w = int(width)
            x = np.convolve(np.pad(x, (w // 2, w - 1 - w // 2), mode='edge'), np.ones(w) / w, 'valid')
        period, amp, _ = _oscillation(t[sel], x, skip, float(deadband[i]))
        ku_relay = 4.0 * d / (math.pi * amp)
        c = pid_frequency_response(loops.pids[i], np.array([2 * math.pi / period]), loops.sample_time)[0]
        out.append((float(sigma * abs(c + sigma * ku_relay)), float(period)))
    return tuple(out)


def ziegler_nichols(ku: float, pu: float, kind: str = 'pi') -> tuple[float, float, float]:
    """
    Ziegler-Nichols ultimate-cycle settings as parallel gains ``(kp, ki, kd)``.

    PI: :math:`K_c = K_u/2.2`, :math:`T_I = P_u/1.2`; PID: :math:`K_c = K_u/1.7`,
    :math:`T_I = P_u/2`, :math:`T_D = P_u/8`; :math:`k_i = K_c/T_I`, :math:`k_d = K_c T_D`.
    """
    if kind == 'pi':
        kc, ti, td = ku / 2.2, pu / 1.2, 0.0
    elif kind == 'pid':
        kc, ti, td = ku / 1.7, pu / 2.0, pu / 8.0
    else:
        raise ValueError(f"kind must be 'pi' or 'pid'; got {kind!r}")
    return kc, kc / ti, kc * td


@dataclass(frozen=True)
class BltResult:
    """BLT settings: the PIDs, the detuning factor F, the biggest log modulus there (dB), the ultimate points."""

    pids: tuple
    detuning: float
    lcm: float
    ultimate: tuple
    kind: str
    criterion: str
    continuous: bool = False

    def to_dict(self) -> dict:
        return {'pids': [p.as_dict() for p in self.pids], 'detuning': self.detuning, 'lcm_db': self.lcm,
                'ultimate': [list(u) for u in self.ultimate], 'kind': self.kind, 'criterion': self.criterion}


def _blt_pids(loops, ultimate, kind, f):
    pids = []
    for pid, (ku, pu) in zip(loops.pids, ultimate):
        kc, ki, kd = ziegler_nichols(ku, pu, kind)
        ti = kc / ki
        td = kd / kc
        kp = kc / f
        pids.append(pid.with_gains(kp, kp / (ti * f), kp * td / f if td else 0.0))
    return tuple(pids)


def blt(models, loops: LoopSettings, ultimate=None, kind: str = 'pi', detuning: float | None = None,
        lcm_target: float | None = None, continuous: bool = False, data: FrequencyData | None = None) -> BltResult:
    """
    Biggest-log-modulus tuning (Luyben 1986) of the n loops.

    Parameters
    ----------
    models : dict
        The n^2 elements (the criterion is evaluated on them).
    loops : LoopSettings
        Sample time, pairing and the law (weights, filter ratio) the settings are for.
    ultimate : ((Ku1, Pu1), ..., (Kun, Pun)), optional
        By loop, e.g. from :func:`relay_ultimate`; default: each paired element's own
        ultimate point (:func:`ultimate_from_model`, the other loops open, as Luyben).
    kind : {'pi', 'pid'}
        Ziegler-Nichols PI (Luyben's choice) or PID (:math:`T_D` divided by F as well).
    detuning : float, optional
        A fixed F instead of the log-modulus criterion.
    lcm_target : float, optional
        :math:`L_{cm}^{\\max}` in dB; default Luyben's :math:`2n` (4 dB for a 2 x 2 system, 6 dB
        for 3 x 3).
    continuous : bool
        Continuous loop (the literature's setting) instead of the sampled one.
    """
    models = _check_models(models, loops.n)
    h = 0.0 if continuous else loops.sample_time
    lcm_target = 2.0 * loops.n if lcm_target is None else _finite('lcm_target', lcm_target)
    if ultimate is None:
        pairs = [f'g{m + 1}{a + 1}' for m, a in loops.pairing]
        ultimate = tuple(ultimate_from_model(models[name], h, sign=pid.kp or None)
                         for name, pid in zip(pairs, loops.pids))
    elif len(ultimate) != loops.n:
        raise ValueError(f'ultimate needs {loops.n} (Ku, Pu) pairs (one per loop); got {ultimate!r}')
    if data is None:
        data = FrequencyData.build(models, loops.pairing, h)

    def lcm(f):
        return lcm_max(models, loops.with_pids(_blt_pids(loops, ultimate, kind, f)), data, continuous)
    if detuning is not None:
        f = _finite('detuning', detuning)
        if f <= 0:
            raise ValueError(f'detuning must be > 0; got {detuning!r}')
        criterion = 'fixed'
    else:
        criterion = 'lcm'
        if lcm(1.0) <= lcm_target:
            f = 1.0
        else:
            hi = 2.0
            while lcm(hi) > lcm_target:
                hi *= 2.0
                if hi > 1e4:
                    raise ValueError(f'no detuning factor below 1e4 brings L_cm down to {lcm_target} dB')
            f = optimize.brentq(lambda x: lcm(x) - lcm_target, hi / 2.0 if hi > 2 else 1.0, hi, xtol=1e-10)
    pids = _blt_pids(loops, ultimate, kind, f)
    return BltResult(pids, float(f), lcm(f), tuple(tuple(u) for u in ultimate), kind, criterion, continuous)
