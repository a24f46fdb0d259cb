r"""
The sampled plant: each path's pulse response from its operational-matrix kernel.

Each path's response to the held input is, at the sample instants, a causal convolution with
its sampled pulse response :math:`p[m] = S(mh - L) - S((m-1)h - L)`, where :math:`S` is the
delay-free step response.  :math:`S` comes from the operational matrices: the block-pulse kernel
of :func:`fracid_ros.core.models.model_kernel` (the first row of :math:`N_F D_F^{-1}`) on blocks
of :math:`h/8`, summed to block averages of the step response and interpolated to points.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import math

import numpy as np
from numpy.typing import ArrayLike

from fracid_ros.core.haar import causal_convolve
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.models import model_kernel
from fracid_ros.core.robustness import _check_models
from fracid_ros.core.robustness import model_size

__all__ = ['OVERSAMPLE', 'SampledPlant', 'step_response_points']

#: Kernel sub-blocks per sample of the closed-loop simulation.
OVERSAMPLE = 8


def _next_pow2(n: int) -> int:
    return 1 << max(1, int(n - 1).bit_length())


def step_response_points(model: FractionalModel, t: ArrayLike, h: float, oversample: int = OVERSAMPLE) -> np.ndarray:
    """
    Step response :math:`S(t)` of ``model`` (delay included) at the times ``t``, from its kernel.

    The block-pulse kernel on blocks of :math:`\\delta = h/` ``oversample`` gives block averages
    :math:`\\bar S_q` of the delay-free step response; the values at the block boundaries follow
    from the fourth-order reconstruction
    :math:`S(q\\delta) = (-\\bar S_{q-2} + 7\\bar S_{q-1} + 7\\bar S_q - \\bar S_{q+1})/12`
    (the mean of the two neighbours next to :math:`t = 0`, where a fractional response is not
    smooth; :math:`S(0) = 0`), and other times are interpolated linearly between boundaries.
    """
    t = np.asarray(t, dtype=float)
    if model.num_orders[0] >= model.den_orders[0]:
        raise ValueError(f'{model} is not strictly proper; the sampled loop needs strictly proper elements')
    tau = t - model.delay
    span = max(float(np.max(tau, initial=0.0)), h)
    delta = h / oversample
    m = _next_pow2(int(math.ceil(span / delta)) + 2)
    free = replace(model, delay=0.0)
    avg = np.cumsum(model_kernel(free, m, delta))
    edge = np.zeros(m + 1)
    edge[1:m] = 0.5 * (avg[:-1] + avg[1:])
    edge[m] = avg[-1]
    edge[2:m - 1] = (-avg[:-3] + 7.0 * avg[1:-2] + 7.0 * avg[2:-1] - avg[3:]) / 12.0
    return np.where(tau > 0, np.interp(tau, np.arange(m + 1) * delta, edge), 0.0)


@dataclass(frozen=True, eq=False)
class SampledPlant:
    """
    The n x n plant at the sample rate: ``pulses[o, i, m]`` is output o's response at :math:`t_m` to a
    unit input i held on :math:`[0, h)` (``pulses[..., 0] = 0``: strictly proper, sampled before
    the input of the same instant acts).
    """

    pulses: np.ndarray
    h: float

    @classmethod
    def from_models(cls, models, h: float, samples: int, oversample: int = OVERSAMPLE) -> 'SampledPlant':
        """Pulse responses :math:`p[m] = S(mh - L) - S((m-1)h - L)` from the kernels of the n^2 models."""
        models = _check_models(models)
        n = model_size(models)
        t = np.arange(samples + 1) * h
        pulses = np.zeros((n, n, samples))
        for o in range(n):
            for i in range(n):
                s = step_response_points(models[f'g{o + 1}{i + 1}'], t, h, oversample)
                pulses[o, i, 1:] = np.diff(s)[:samples - 1]
        return cls(pulses, float(h))

    @classmethod
    def from_step_responses(cls, steps, h: float, samples: int) -> 'SampledPlant':
        """From step responses ``steps[o][i](t)`` (callables, delay included, n x n) at the sample instants."""
        t = np.arange(samples) * h
        n = len(steps)
        pulses = np.zeros((n, n, samples))
        for o in range(n):
            for i in range(n):
                s = np.asarray(steps[o][i](t), dtype=float)
                pulses[o, i] = np.concatenate([[s[0]], np.diff(s)])
        return cls(pulses, float(h))

    @property
    def n(self) -> int:
        """Inputs (= outputs) of the plant."""
        return int(self.pulses.shape[0])

    @property
    def samples(self) -> int:
        return int(self.pulses.shape[-1])

    def truncated(self, samples: int) -> 'SampledPlant':
        return SampledPlant(self.pulses[:, :, :samples], self.h)

    def loop_order(self, pairing) -> np.ndarray:
        """(n, n, N) pulses in loop order."""
        n = len(pairing)
        if n != self.n:
            raise ValueError(f'the plant has {self.n} inputs and outputs, the pairing {n} loops')
        return np.array([[self.pulses[pairing[i][0], pairing[j][1]] for j in range(n)] for i in range(n)])

    def respond(self, u: ArrayLike) -> np.ndarray:
        """Open-loop outputs (n, N) for inputs ``u`` (n, N), by input index."""
        u = np.asarray(u, dtype=float)
        n = u.shape[-1]
        size = self.n
        return np.array([sum(causal_convolve(self.pulses[o, i, :n], u[i], n) for i in range(size))
                         for o in range(size)])
