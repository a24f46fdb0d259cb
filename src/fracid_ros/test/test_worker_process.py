"""The child-process call the nodes run their fits in."""

import math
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
