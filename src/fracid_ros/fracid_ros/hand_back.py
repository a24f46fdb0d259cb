"""
Results of worker threads handed back to a node's executor, in the order they came.

A node that runs a long computation (the identifier's fit, the tuner's design) in a worker
thread must publish and change its parameters from the executor's thread only.  The worker
:meth:`HandBack.put` s its outcome; a guard condition wakes the executor, which calls the
node's callback with each outcome, oldest first.  A node destroyed while the worker ran drops
the outcome (the guard condition is gone).
"""

import threading

__all__ = ['HandBack']


class HandBack:
    """``HandBack(node, callback)``: :meth:`put` from any thread, ``callback(item)`` in the executor."""

    def __init__(self, node, callback):
        self._lock = threading.Lock()
        self._items = []
        self._callback = callback
        self._guard = node.create_guard_condition(self._drain)

    def put(self, item):
        """Queue ``item`` for the executor (any thread)."""
        with self._lock:
            self._items.append(item)
        try:
            self._guard.trigger()
        except Exception:  # noqa: B902 - the node was destroyed while the worker ran
            pass

    def _drain(self):
        with self._lock:
            items, self._items = self._items, []
        for item in items:
            self._callback(item)
