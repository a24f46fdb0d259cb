"""Launch-free rclpy tests of the workspace: the harness of trms_sim.testing."""

from trms_sim.testing import call
from trms_sim.testing import ros_context
from trms_sim.testing import spin
from trms_sim.testing import wait

__all__ = ['call', 'ros_context', 'spin', 'wait']     # the fixtures of these tests (trms_sim.testing)
