r"""
Decentralised PID tuning of an n x n process (n = 1 .. 9; TITO: n = 2) from its identified fractional elements.

Everything here works on the fractional models exactly where they allow it: their frequency
responses (robustness) and their operational-matrix kernels (closed-loop simulation).  The
controller is the discrete law of ``relay_pid.control.PidController``, replicated in
:class:`DiscretePid` (this module imports neither ROS nor relay_pid; a test drives both with the
same signals and holds them equal to round-off).

The modules, one concept each (this one keeps every public name importable from here, and holds
the graph's names):

* :mod:`fracid_ros.core.pid`: controller settings, the n loops, the discrete PID law;
* :mod:`fracid_ros.core.robustness`: frequency responses of the sampled loops, Ms, stability, and the
  worst-case Ms over the model's uncertainty bands;
* :mod:`fracid_ros.core.sampled_plant`: the pulse responses from the operational-matrix kernels;
* :mod:`fracid_ros.core.closed_loop`: the closed loops simulated at the sample instants;
* :mod:`fracid_ros.core.performance`: setpoint-step sequences and their performance;
* :mod:`fracid_ros.core.relay_reference`: ultimate points, Ziegler-Nichols, BLT;
* :mod:`fracid_ros.core.design`: the evaluation of a set of PIDs and their joint design.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fracid_ros.core.closed_loop import ClosedLoopResponse
from fracid_ros.core.closed_loop import simulate_loops
from fracid_ros.core.design import DesignOptions
from fracid_ros.core.design import Evaluation
from fracid_ros.core.design import TuningResult
from fracid_ros.core.design import design
from fracid_ros.core.design import evaluate
from fracid_ros.core.performance import IaeInterval
from fracid_ros.core.performance import Performance
from fracid_ros.core.performance import StepSequence
from fracid_ros.core.performance import iae_interval
from fracid_ros.core.performance import performance
from fracid_ros.core.performance import performance_arrays
from fracid_ros.core.pid import ANTI_WINDUP_MODES
from fracid_ros.core.pid import DiscretePid
from fracid_ros.core.pid import LoopSettings
from fracid_ros.core.pid import MAX_LOOPS
from fracid_ros.core.pid import PidSettings
from fracid_ros.core.relay_reference import BltResult
from fracid_ros.core.relay_reference import blt
from fracid_ros.core.relay_reference import relay_ultimate
from fracid_ros.core.relay_reference import ultimate_from_model
from fracid_ros.core.relay_reference import ziegler_nichols
from fracid_ros.core.robustness import ALIAS_TERMS
from fracid_ros.core.robustness import ELEMENTS
from fracid_ros.core.robustness import FrequencyData
from fracid_ros.core.robustness import Robustness
from fracid_ros.core.robustness import UncertaintyBands
from fracid_ros.core.robustness import WorstCase
from fracid_ros.core.robustness import element_names
from fracid_ros.core.robustness import frequency_grid
from fracid_ros.core.robustness import lcm_max
from fracid_ros.core.robustness import loop_sensitivities
from fracid_ros.core.robustness import model_size
from fracid_ros.core.robustness import pid_frequency_response
from fracid_ros.core.robustness import robustness
from fracid_ros.core.robustness import sampled_frequency_response
from fracid_ros.core.robustness import sensitivity_curves
from fracid_ros.core.robustness import worst_case
from fracid_ros.core.robustness import worst_case_sensitivities
from fracid_ros.core.sampled_plant import OVERSAMPLE
from fracid_ros.core.sampled_plant import SampledPlant
from fracid_ros.core.sampled_plant import step_response_points

__all__ = [
    'ALIAS_TERMS', 'ANTI_WINDUP_MODES', 'BltResult', 'ClosedLoopResponse', 'DesignOptions', 'DiscretePid',
    'ELEMENTS', 'Evaluation', 'FrequencyData', 'IaeInterval', 'LoopSettings', 'MAX_LOOPS', 'OVERSAMPLE',
    'Performance', 'PidSettings', 'Robustness', 'SampledPlant', 'StepSequence', 'TuningResult', 'UncertaintyBands',
    'WorstCase', 'blt', 'design', 'element_names', 'evaluate', 'frequency_grid', 'iae_interval', 'lcm_max',
    'loop_sensitivities', 'model_size',
    'models_from_parameters', 'performance', 'performance_arrays',
    'performance_from_record', 'pid_frequency_response', 'relay_pid_parameters', 'relay_ultimate',
    'robustness', 'sampled_frequency_response', 'sensitivity_curves', 'simulate_loops', 'step_response_points',
    'ultimate_from_model', 'worst_case', 'worst_case_sensitivities', 'ziegler_nichols',
]


# --------------------------------------------------------------------------------------------
# The graph's names (pure: the node converts messages to and from these dicts)

def models_from_parameters(values: dict) -> dict:
    """The four elements from the ``model`` message's values (:func:`fracid_ros.core.messages.models_from_values`)."""
    from fracid_ros.core.messages import models_from_values
    return models_from_values(values)


def relay_pid_parameters(pids) -> dict:
    """relay_pid's gain parameters of the PIDs (:func:`fracid_ros.core.messages.relay_pid_values`)."""
    from fracid_ros.core.messages import relay_pid_values
    return relay_pid_values(pids)


def performance_from_record(t: ArrayLike, y: ArrayLike, u: ArrayLike, loops: LoopSettings, steps: StepSequence,
                            t_first_step: float, y_operating=None) -> Performance:
    """
    The :class:`Performance` of a measured verification run, with the definitions of the prediction.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times of the run, at the loops' sample time.
    y, u : array_like, shape (n, N)
        Measured outputs and applied inputs, by output and input index (as the ``state`` and
        ``command`` topics carry them).
    loops : LoopSettings
        Pairing and limits (``u_operating``: the inputs before the first step, by loop).
    steps : StepSequence
        The steps that were applied: loop 1's at ``t_first_step``, each next loop's one segment later.
    t_first_step : float
        Time of loop 1's step (the first sample with the new setpoint).
    y_operating : sequence of n float, optional
        The loops' setpoints before the step, by loop; default: the measured outputs at the
        sample before the step.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    h = loops.sample_time
    idx = steps.indices(h)
    k1, n = idx[0], idx[-1]
    start = int(np.searchsorted(t, t_first_step - (k1 + 0.5) * h))     # k1 samples before the step
    if start + n > t.size:
        raise ValueError(f'the run holds {t.size - start} samples from the start of the sequence; the steps need {n}')
    sel = slice(start, start + n)
    yl = np.array([y[m, sel] for m, _ in loops.pairing])
    ul = np.array([u[a, sel] for _, a in loops.pairing])
    y0 = yl[:, k1 - 1] if y_operating is None else np.asarray(y_operating, dtype=float)
    u0 = np.asarray(loops.u_operating, dtype=float)
    resp = ClosedLoopResponse(t[sel] - t[start], steps.setpoints(h), yl - y0[:, None], ul - u0[:, None],
                              np.array([True]))
    return performance(resp, steps, loops)
