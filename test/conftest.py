"""
Launch-free rclpy tests of the workspace: the harness of trms_sim.testing.

A test marked ``slow`` (minutes of a nonlinear plant in lockstep and its fit, or tens of seconds
of what a benchmark measures more widely; BENCHMARKS.md cites what it measures) runs only with
``FRACID_SLOW=1`` in the environment, so that the default suite stays within the CI's time.
The hook sees every item of the session, the core packages' tests too.
"""

import os

import pytest

from trms_sim.testing import call
from trms_sim.testing import ros_context
from trms_sim.testing import spin
from trms_sim.testing import wait

__all__ = ['call', 'ros_context', 'spin', 'wait']     # the fixtures of these tests (trms_sim.testing)


def pytest_collection_modifyitems(config, items):
    if os.environ.get('FRACID_SLOW') == '1':
        return
    skip = pytest.mark.skip(reason='slow: run with FRACID_SLOW=1 (BENCHMARKS.md)')
    for item in items:
        if 'slow' in item.keywords:
            item.add_marker(skip)
