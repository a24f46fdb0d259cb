"""Ending the executables a test started (a module of its own: two conftest.py files exist)."""

import signal
import subprocess
import time


def wait_or_kill(proc, timeout):
    """
    The exit status of ``proc`` within ``timeout`` s, or, when it hangs, a description.

    A process that has not ended gets SIGUSR1 first: the executables then write every thread's
    Python stack to stderr (their log in the tests), so the failure says where it hung.  Then
    it is killed.
    """
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    proc.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    proc.kill()
    return f'killed ({proc.wait()}) after {timeout:g} s; its stacks are at the end of its log'
