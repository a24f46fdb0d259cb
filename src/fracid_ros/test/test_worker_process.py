"""The child-process call the nodes run their fits in."""

import math
import os
import threading
import time

from fracid_ros.core.errors import IdentificationError
from fracid_ros.core.models import FractionalModel
from fracid_ros.worker_process import ProcessCall
from fracid_ros.worker_process import WorkerProcessError
import pytest


def test_a_call_returns_the_functions_result_computed_in_another_process():
    model = ProcessCall(FractionalModel.single_pole, 2.0, 3.0, 0.8, 1.0, 0.5).result()
    assert model == FractionalModel.single_pole(2.0, 3.0, 0.8, 1.0, 0.5)
    assert ProcessCall(math.hypot, 3.0, 4.0).result() == 5.0


def test_what_the_call_prints_does_not_corrupt_the_answer(capfd):
    assert ProcessCall(print, 'a line the child prints').result() is None
    assert 'a line the child prints' in capfd.readouterr().err


def test_the_childs_exception_is_raised_again_with_its_type_and_message():
    with pytest.raises(ValueError, match='math domain error'):
        ProcessCall(math.sqrt, -1.0).result()
    with pytest.raises(IdentificationError, match='the message'):
        ProcessCall(_raise, 'the message').result()


def _raise(message):
    raise IdentificationError(message)


def test_a_terminated_call_raises_worker_process_error_at_once():
    call = ProcessCall(time.sleep, 60.0)
    outcome = {}

    def wait():
        try:
            call.result()
        except WorkerProcessError as exc:
            outcome['error'] = str(exc)
    worker = threading.Thread(target=wait)
    worker.start()
    time.sleep(1.5)
    began = time.monotonic()
    call.terminate()
    worker.join(10.0)
    assert not worker.is_alive() and time.monotonic() - began < 5.0
    assert 'ended without a result' in outcome['error']
    with pytest.raises(WorkerProcessError, match='terminated before it started'):
        call.result()


PARENT = '''
import os, sys, time
from fracid_ros.worker_process import ProcessCall
call = ProcessCall(time.sleep, 60.0)
import threading
threading.Thread(target=call.result, daemon=True).start()
while call._process is None:
    time.sleep(0.01)
print(call._process.pid, flush=True)
time.sleep(60.0)
'''


def test_the_child_ends_when_its_parent_is_killed(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    parent = subprocess.Popen([sys.executable, '-P', '-c', PARENT], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        child = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            # a zombie reparented to init is reaped by it; one still running is the failure
            with open(f'/proc/{child}/stat') as f:
                if f.read().split(')')[-1].split()[0] == 'Z':
                    break
            time.sleep(0.05)
        else:
            os.kill(child, signal.SIGKILL)
            raise AssertionError('the child outlived its killed parent by 5 s')
    finally:
        if parent.poll() is None:
            parent.kill()


def test_the_child_does_not_import_from_the_working_directory(tmp_path, monkeypatch):
    marker = tmp_path / 'planted_ran'
    (tmp_path / 'pickle.py').write_text(f'open({str(marker)!r}, "w").close()\nraise ImportError("planted")\n')
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert ProcessCall(sum, [1, 2, 3]).result() == 6
    assert not marker.exists()
