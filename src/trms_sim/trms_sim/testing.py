"""
The launch-free test harness of the graph's packages: a private rclpy context on a private DDS
domain per test, nodes spun on their own executors, bounded waits, parameter files.

It ships with trms_sim (the package every other one depends on) so that each package's tests
run under ``colcon test --packages-select`` alone, and the workspace's own tests use the same
one.  A ``conftest.py`` takes the fixtures by importing them::

    from trms_sim.testing import call, ros_context, spin, wait  # the fixtures of these tests

``domain_coordinator`` reserves a domain id machine-wide (it binds a port per id), so tests and
suites running at the same time never see each other's traffic.  Nodes are spun by one
SingleThreadedExecutor per thread (MultiThreadedExecutor busy-spins in the Jazzy wheels).
Importing this module needs pytest and domain_coordinator (test dependencies).
"""

import pathlib
import threading
import time

import domain_coordinator
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
import yaml

__all__ = ['Spinner', 'call', 'call_service', 'flat_parameters', 'ros_context', 'spin', 'wait', 'wait_until']


@pytest.fixture
def ros_context():
    """An initialised rclpy Context on a reserved domain; shut down after the test."""
    with domain_coordinator.domain_id() as domain:
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            yield context
        finally:
            rclpy.try_shutdown(context=context)


class Spinner:
    """Spin nodes on their own SingleThreadedExecutor threads (one per node) inside a with-block."""

    def __init__(self, context, nodes, per_node_threads=True):
        groups = [[n] for n in nodes] if per_node_threads else [list(nodes)]
        # Kept here: Executor.shutdown() forgets its nodes, and nodes left alive would carry
        # latched messages into the next test that gets the same domain id.
        self.nodes = list(nodes)
        self.executors = []
        self.threads = []
        for group in groups:
            executor = SingleThreadedExecutor(context=context)
            for node in group:
                executor.add_node(node)
            self.executors.append(executor)
            self.threads.append(threading.Thread(target=self._spin, args=(executor,), daemon=True))

    @staticmethod
    def _spin(executor):
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    def __enter__(self):
        for thread in self.threads:
            thread.start()
        return self

    def __exit__(self, *exc):
        for executor in self.executors:
            executor.shutdown(timeout_sec=2.0)
        for thread in self.threads:
            thread.join(timeout=5.0)
        alive = [t for t in self.threads if t.is_alive()]
        for node in self.nodes:
            node.destroy_node()
        assert not alive, 'an executor thread did not stop'


@pytest.fixture
def spin():
    """``with spin(context, [node_a, node_b]):`` spins the nodes until the block ends."""
    return Spinner


def wait_until(predicate, timeout=5.0, period=0.01):
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass; return its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())


@pytest.fixture
def wait():
    return wait_until


def call_service(client, request, timeout=5.0):
    """Call a service from the test thread while the node spins elsewhere; return the response."""
    if not client.wait_for_service(timeout_sec=timeout):
        raise TimeoutError(f'service {client.srv_name} not available within {timeout} s')
    event = threading.Event()
    future = client.call_async(request)
    future.add_done_callback(lambda _f: event.set())
    if not event.wait(timeout):
        raise TimeoutError(f'service {client.srv_name} did not answer within {timeout} s')
    return future.result()


@pytest.fixture
def call():
    return call_service


def flat_parameters(path):
    """The ros__parameters of a parameter file (one node key), flattened to dotted names."""
    (params,) = [v['ros__parameters'] for v in yaml.safe_load(pathlib.Path(path).read_text()).values()]
    flat = {}

    def walk(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(f'{prefix}{k}.', v)
            else:
                flat[prefix + k] = v
    walk('', params)
    return flat
