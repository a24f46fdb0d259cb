"""
``fracid`` on damaged and absurd input: a status of 0, 1 or 2, no traceback, in bounded time.

The cases are a seeded draw of ``fuzz_cases`` (the shipped G1 bag with bytes flipped, cut or set
to huge lengths, its metadata.yaml changed, its record as CSV and its model JSON damaged, absurd
options) and every special file (FIFOs, devices, directories, links).  Each runs in-process
through :func:`fracid_ros.cli.main` under a time limit: SIGALRM also interrupts an ``open`` that
blocks on a FIFO.  A status 2 says why in one line (argparse's usage and error for a bad option
value), and no other line on stderr is foreign to fracid (a numpy RuntimeWarning, say).
``benchmarks/fuzz_offline.py`` runs a larger draw, each case in its own process.
"""

import contextlib
import errno
import io
import re
import signal

from fracid_ros.cli import main
import fuzz_cases
import numpy as np
import pytest

SEED = 2026
DRAWN = 48
#: s per run, at most: a damaged bag that still reads runs the fast fit (about 2 s here).
CASE_SECONDS = 20
CASES = fuzz_cases.draw(SEED, DRAWN)


class _TooSlow(BaseException):
    """Raised by SIGALRM in the run (BaseException: fracid's handlers must not take it)."""


@contextlib.contextmanager
def _time_limit(seconds):
    def expire(signum, frame):
        raise _TooSlow
    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    return fuzz_cases.sources(tmp_path_factory.mktemp('fuzz'))


def _status(argv):
    try:
        return main(argv)
    except SystemExit as exc:       # argparse's usage errors
        return exc.code


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_a_damaged_input_ends_with_a_status_and_at_most_one_error_line(case, sources, tmp_path, capsys):
    try:
        argv = case.make(tmp_path, sources)
    except OSError as exc:          # e.g. a file system without FIFOs
        pytest.skip(f'cannot make the case: {exc}')
    try:
        with _time_limit(CASE_SECONDS):
            status = _status(argv)
    except _TooSlow:
        pytest.fail(f'fracid {" ".join(argv)} ran longer than {CASE_SECONDS} s')
    err = capsys.readouterr().err
    assert status in (0, 1, 2), err
    assert 'Traceback' not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    if any(line.startswith('usage: fracid') for line in lines):
        lines = lines[-1:]          # argparse: the usage, then one error line
    assert all(line.startswith('fracid') for line in lines), err
    if status == 2:
        errors = [line for line in lines if ': error: ' in line]
        assert len(errors) == 1 and lines[-1] == errors[0], err
        # A bound refuses what would not fit before it is allocated; running out of memory
        # means a bound is missing.
        assert 'out of memory' not in err, err


def test_the_draw_is_the_same_for_the_same_seed():
    assert [c.name for c in fuzz_cases.draw(SEED, DRAWN)] == [c.name for c in CASES]
    assert [c.name for c in fuzz_cases.draw(SEED + 1, DRAWN)] != [c.name for c in CASES]


# --------------------------------------------------------------------------- the bounds, one by one
def _one_error_line(capsys):
    err = capsys.readouterr().err
    assert err.startswith('fracid: error: ') and err.count('\n') == 1, err
    return err


@pytest.fixture
def g1_csv(tmp_path, sources):
    path = tmp_path / 'g1.csv'
    path.write_text(sources.csv_text)
    return path


def test_samples_beyond_max_samples_are_refused_before_the_fit(g1_csv, capsys):
    assert main(['identify', str(g1_csv), '--samples', str(2**40)]) == 2
    assert 'fracid: error: --samples 1099511627776 is more than --max-samples 65536' in _one_error_line(capsys)


@pytest.mark.parametrize('value', ['1073741824', '8192', '3', '1', 'x'])
def test_candidates_must_be_a_power_of_two_up_to_4096(g1_csv, capsys, value):
    assert _status(['identify', str(g1_csv), '--candidates', value]) == 2
    assert 'expected a power of two from 2 to 4096' in capsys.readouterr().err


def test_a_record_longer_than_max_samples_is_refused_before_it_is_parsed(g1_csv, capsys):
    assert main(['identify', str(g1_csv), '--max-samples', '1000']) == 2
    assert 'holds 1720 lines after its header; a record of at most 1000 samples is read (--max-samples raises ' \
           'the limit)' in _one_error_line(capsys)


def test_a_bag_with_more_states_than_max_samples_is_refused_from_its_index(sources, capsys):
    assert main(['identify', str(sources.bag), '--max-samples', '1000']) == 2
    assert '/g1/state holds 1720 states; a record of at most 1000 samples is read' in _one_error_line(capsys)


@pytest.mark.parametrize('kind', ['csv', 'bag'])
def test_a_file_larger_than_max_file_size_is_refused_unread(g1_csv, sources, capsys, kind):
    data = g1_csv if kind == 'csv' else sources.bag
    assert main(['identify', str(data), '--max-file-size', '0.01']) == 2
    assert re.search(r'MiB; at most 0.01 MiB is read.* \(--max-file-size raises the limit\)$', _one_error_line(capsys))


def test_permission_denied_is_reported_as_such(g1_csv, sources, capsys, monkeypatch):
    # As root every file is readable: the refusal the kernel gives a user is simulated.
    from fracid_ros import bag_io
    from fracid_ros.core import record

    def denied(path, *args, **kwargs):
        raise PermissionError(errno.EACCES, 'Permission denied', str(path))
    monkeypatch.setattr(record.os, 'open', denied)
    assert main(['identify', str(g1_csv)]) == 2
    assert f'cannot read {g1_csv}: permission denied' in _one_error_line(capsys)
    assert main(['validate', str(sources.model), str(g1_csv)]) == 2
    assert f'cannot read {sources.model}: permission denied' in _one_error_line(capsys)
    monkeypatch.setattr(bag_io.Reader, 'open', lambda self: denied(self.path / 'metadata.yaml'))
    assert main(['identify', str(sources.bag)]) == 2
    err = _one_error_line(capsys)
    assert f'cannot read {sources.bag}/metadata.yaml: permission denied' in err and 'corrupt' not in err


def test_numpy_runtime_warnings_do_not_precede_the_error_line(g1_csv, capsys, monkeypatch):
    from fracid_ros import offline

    def load(*args, **kwargs):
        np.exp(np.array([1e308]))          # RuntimeWarning: overflow encountered in exp
        raise offline.InvalidRecordError('the record is refused')
    monkeypatch.setattr(offline, 'load_data', load)
    assert main(['identify', str(g1_csv)]) == 2
    assert capsys.readouterr().err == 'fracid: error: the record is refused\n'


def test_the_vectorised_csv_reader_reads_what_the_line_reader_reads(g1_csv):
    from fracid_ros.core import record
    text = g1_csv.read_text()
    header, _, body = text.partition('\n')
    idx = list(range(6))
    fast = record._numbers_fast(body, idx)
    slow = record._numbers_by_line(g1_csv, io.StringIO(body, newline=''), header.split(','), idx, 2)
    np.testing.assert_array_equal(fast, slow)
    # what only float() takes still reads, through the line reader
    g1_csv.write_text(text.replace('\n0.25,', '\n"0.25",', 1).replace('\n300.0,', '\n3_00.0,', 1))
    data, relay = record.read_csv(g1_csv)
    np.testing.assert_array_equal(data, slow[:, :5])
