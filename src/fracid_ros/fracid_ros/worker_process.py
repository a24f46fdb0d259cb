"""
Run one long numerical call (a fit, a design) in a separate Python process.

The nodes run the core in a worker thread so that their executor stays responsive. In one
process, though, such a thread shares the interpreter lock with every callback of every node in
that process: measured with the five nodes of the autotune test in one process, the TRMS fit
took 144 s in a thread against 26 s in its own process, the lockstep simulator running on. A child
process has an interpreter of its own, so the fit runs on another core at its own speed.

The child is a fresh interpreter (``python -P -m fracid_ros.worker_process``, never a fork: the
parent holds DDS threads) with the parent's ``sys.path`` less the working directory (``-P`` and
the filter: a ``pickle.py`` planted where the node was started ran in the child); it reads the
pickled call on its stdin, imports only the function's module (numpy and scipy, no rclpy) and
writes the pickled result or exception on its stdout (what the call itself prints goes to
stderr).

The child's life is tied to its parent's: the parent holds the write end of a pipe whose read
end the child watches; when the parent ends, however it ends (a SIGKILL included), the pipe
closes and the child exits at once instead of fitting on for nobody.
"""

from __future__ import annotations

import importlib
import os
import pickle
import subprocess
import sys
import threading

__all__ = ['ProcessCall', 'WorkerProcessError']

_LIFELINE = 'FRACID_WORKER_LIFELINE'      # the fd of the read end of the parent's lifeline pipe


class WorkerProcessError(RuntimeError):
    """The child process ended without a result (killed, out of memory, unpicklable result)."""


def _watch_parent(fd: int) -> None:
    """Exit the child as soon as the parent's end of the lifeline closes (the parent is gone)."""
    try:
        while os.read(fd, 1):
            pass
    except OSError:
        pass
    os._exit(3)


def _serve() -> int:
    """The child: one call from stdin, its outcome to stdout."""
    lifeline = os.environ.get(_LIFELINE)
    if lifeline:
        threading.Thread(target=_watch_parent, args=(int(lifeline),), daemon=True).start()
    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    function, args, kwargs = pickle.load(sys.stdin.buffer)
    try:
        outcome = ('result', function(*args, **kwargs))
    except BaseException as exc:  # noqa: B902 - every failure goes back to the parent
        outcome = ('error', exc)
    try:
        data = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # noqa: B902 - an unpicklable result or exception
        # by its importable name: run with -m, this module is __main__ here, not in the parent
        error = importlib.import_module('fracid_ros.worker_process').WorkerProcessError
        data = pickle.dumps(('error', error(f'{type(exc).__name__} sending the outcome back: {exc}')))
    out.write(data)
    out.flush()
    return 0


class ProcessCall:
    """
    ``ProcessCall(function, *args, **kwargs).result()``: ``function(*args, **kwargs)`` in a child.

    ``function`` must be importable by name (a module-level function) and its arguments and
    result picklable. :meth:`result` blocks until the child answers and re-raises the child's
    exception; :meth:`terminate` ends the child (the waiting :meth:`result` then raises
    :class:`WorkerProcessError`). One call, one child: the start costs about a second (the
    imports), negligible against the fits this is for.
    """

    def __init__(self, function, *args, **kwargs) -> None:
        self._payload = pickle.dumps((function, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        self._process = None
        self._lock = threading.Lock()
        self._terminated = False

    def result(self):
        cwd = os.path.realpath(os.getcwd())
        path = [p for p in sys.path if p and os.path.realpath(p) != cwd]
        read_end, write_end = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(path), **{_LIFELINE: str(read_end)})
        try:
            with self._lock:
                if self._terminated:
                    raise WorkerProcessError('the call was terminated before it started')
                self._process = subprocess.Popen([sys.executable, '-P', '-m', __name__], stdin=subprocess.PIPE,
                                                 stdout=subprocess.PIPE, env=env, pass_fds=(read_end,))
            os.close(read_end)
            read_end = None
            try:
                data, _ = self._process.communicate(self._payload)
            except (BrokenPipeError, OSError):
                data = b''
                self._process.wait()
        finally:
            if read_end is not None:
                os.close(read_end)
            os.close(write_end)
        if self._process.returncode != 0 or not data:
            raise WorkerProcessError(f'the worker process ended without a result (exit code '
                                     f'{self._process.returncode})')
        try:
            kind, value = pickle.loads(data)
        except Exception as exc:  # noqa: B902 - e.g. a class the parent cannot import
            raise WorkerProcessError(f'the worker process answered what cannot be read: {exc}') from None
        if kind == 'error':
            raise value
        return value

    def terminate(self) -> None:
        """End the child if it runs (safe from any thread, before, during or after :meth:`result`)."""
        with self._lock:
            self._terminated = True
            process = self._process
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(2.0)
            except subprocess.TimeoutExpired:
                process.kill()


if __name__ == '__main__':
    sys.exit(_serve())
