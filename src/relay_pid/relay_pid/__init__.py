"""Two decentralised PID loops with a relay switched in parallel by a service call, for the single-run relay experiment.

The package core is ROS-free (NumPy only):

* :mod:`relay_pid.control` - :class:`PidGains`, :class:`PidController`,
  :class:`Relay`, :class:`TitoRelayPid`;
* :mod:`relay_pid.experiment` - :func:`run_relay_experiment`,
  :class:`ExperimentRecord`, setpoint profiles;
* :mod:`relay_pid.relay_analysis` - describing-function relations and
  :func:`oscillation_metrics`;
* :mod:`relay_pid.presets` - :data:`PRESETS` for the G1/G2 benchmarks and the TRMS.
"""

from .control import PidController, PidGains, Relay, TitoRelayPid
from .relay_analysis import (OscillationMetrics, describing_function, oscillation_metrics,
                                  relay_point, ultimate_from_relay)
from .experiment import (ExperimentRecord, gaussian_noise, mixed_sinusoid,
                         run_relay_experiment, step_setpoint)
from .presets import PRESETS, get_preset, make_controller, make_setpoint

__all__ = [
    'PidGains', 'PidController', 'Relay', 'TitoRelayPid',
    'ExperimentRecord', 'run_relay_experiment', 'step_setpoint', 'mixed_sinusoid',
    'gaussian_noise',
    'OscillationMetrics', 'oscillation_metrics', 'ultimate_from_relay', 'relay_point',
    'describing_function',
    'PRESETS', 'get_preset', 'make_controller', 'make_setpoint',
]
