#!/usr/bin/env python3
"""
A seeded fuzz campaign of the offline command: how ``fracid`` ends on damaged and absurd input.

The cases are those of ``src/fracid_ros/test/fuzz_cases.py``: copies of the shipped G1 bag, of
its record as CSV and of its model JSON, each damaged in one way, absurd options, FIFOs and
devices.  Each case runs as its own ``fracid`` process under an address-space limit and a time
limit, and the summary counts how the runs ended: exit status, tracebacks, lines on stderr that
are not fracid's own (a numpy RuntimeWarning, a Python warning), errors of more than one line,
hangs (killed at the time limit) and the peak memory.  A run is good when it ends with 0, 1 or
2, without a traceback or a foreign line, and a status 2 says why in one line (argparse's usage
message for a bad option value counts as one).

    python benchmarks/fuzz_offline.py [--seed 2026] [--cases 300] [--jobs 2] [--timeout 120]
        [--memory 4096] [--json results.json]

The exit status is 0 when every run was good, 1 otherwise.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor
import json
import os
from pathlib import Path
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'src' / 'fracid_ros' / 'test'))

import fuzz_cases  # noqa: E402


def _limit(memory_bytes: int):
    def apply() -> None:
        # A damaged length that reaches an allocation fails at once instead of swapping.
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    return apply


def _run(command: list, directory: Path, timeout: float, memory_bytes: int) -> dict:
    out, err = directory / 'stdout', directory / 'stderr'
    started = time.perf_counter()
    with out.open('wb') as fo, err.open('wb') as fe:
        # start_new_session: a hang is killed with its children; stdin from /dev/null, so a
        # run that waits for input is a hang, not a read of the campaign's terminal.
        proc = subprocess.Popen(command, cwd=directory, stdin=subprocess.DEVNULL, stdout=fo, stderr=fe,
                                start_new_session=True, preexec_fn=_limit(memory_bytes))
        hang = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - started > timeout:
                hang = True
                os.killpg(proc.pid, signal.SIGKILL)
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)    # reaped here, not by Popen
    elapsed = time.perf_counter() - started
    stderr = err.read_text(errors='replace')
    return {'status': proc.returncode, 'hang': hang, 'seconds': elapsed,
            'peak_mb': usage.ru_maxrss / 1024, 'stderr': stderr}


def classify(result: dict) -> list:
    """What is wrong with a run (empty: good)."""
    problems = []
    stderr = result['stderr']
    lines = [line for line in stderr.splitlines() if line.strip()]
    usage = any(line.startswith('usage: fracid') for line in lines)
    if result['hang']:
        problems.append('hang')
    elif result['status'] not in (0, 1, 2):
        problems.append(f'status {result["status"]}')
    if 'Traceback (most recent call last)' in stderr:
        problems.append('traceback')
    if usage:
        lines = [line for line in lines if ': error: ' in line]
    foreign = [line for line in lines if not line.startswith('fracid')]
    if foreign:
        problems.append('foreign lines')
    if result['status'] == 2 and not result['hang']:
        errors = [line for line in lines if ': error: ' in line]
        if len(errors) != 1 or not lines or lines[-1] != errors[0]:
            problems.append('not one error line')
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seed', type=int, default=2026)
    parser.add_argument('--cases', type=int, default=300, help='drawn cases (the special files come on top)')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--timeout', type=float, default=120.0, help='s per run; beyond it the run is a hang')
    parser.add_argument('--memory', type=int, default=4096, help='address-space limit per run, MiB')
    parser.add_argument('--json', type=Path, help='write every run (case, status, time, memory, problems) here')
    parser.add_argument('--keep', action='store_true', help='keep the cases\' directories (printed)')
    args = parser.parse_args(argv)
    fracid = shutil.which('fracid')
    if fracid is None:
        parser.error('fracid is not on PATH: source tools/env.sh first')
    work = Path(tempfile.mkdtemp(prefix='fracid-fuzz-'))
    src = fuzz_cases.sources(work)
    cases = fuzz_cases.draw(args.seed, args.cases)
    memory = args.memory * 2**20
    started = time.perf_counter()

    def run(k_case):
        k, case = k_case
        directory = work / f'case{k:04d}'
        directory.mkdir()
        try:
            argv = case.make(directory, src)
        except OSError as exc:          # e.g. no FIFOs on this file system
            return {'case': case.name, 'skipped': str(exc)}
        result = _run([fracid] + argv, directory, args.timeout, memory)
        result.update(case=case.name, argv=argv, problems=classify(result))
        last = [line for line in result['stderr'].splitlines() if line.strip()]
        result['last_line'] = last[-1][:200] if last else ''
        del result['stderr']
        return result

    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(run, enumerate(cases)))
    wall = time.perf_counter() - started
    ran = [r for r in results if 'skipped' not in r]
    bad = [r for r in ran if r['problems']]
    by_status = {}
    for r in ran:
        key = 'hang' if r['hang'] else str(r['status'])
        by_status[key] = by_status.get(key, 0) + 1
    count = {p: sum(1 for r in ran if p in r['problems'])
             for p in ('traceback', 'foreign lines', 'not one error line', 'hang')}
    peaks = [r['peak_mb'] for r in ran]
    seconds = [r['seconds'] for r in ran]
    print(f'fracid fuzz campaign: seed {args.seed}, {len(cases)} cases ({args.cases} drawn + '
          f'{len(fuzz_cases.SPECIAL)} special files), {args.jobs} jobs, {args.timeout:g} s and '
          f'{args.memory} MiB per run, {wall:.0f} s')
    print(f'ran {len(ran)}, skipped {len(results) - len(ran)}; exit status: '
          + ', '.join(f'{k} {v}' for k, v in sorted(by_status.items())))
    print('problems: ' + ', '.join(f'{k} {v}' for k, v in count.items())
          + f'; runs with any problem: {len(bad)}')
    print(f'peak memory: max {max(peaks):.0f} MB, median {statistics.median(peaks):.0f} MB; '
          f'time: max {max(seconds):.1f} s, median {statistics.median(seconds):.1f} s')
    for r in sorted(ran, key=lambda r: -r['peak_mb'])[:3]:
        print(f'  most memory: {r["peak_mb"]:.0f} MB {r["seconds"]:.1f} s {r["case"]}')
    for r in sorted(ran, key=lambda r: -r['seconds'])[:3]:
        print(f'  slowest: {r["seconds"]:.1f} s {r["peak_mb"]:.0f} MB {r["case"]}')
    for r in bad:
        print(f'BAD {r["case"]}: {", ".join(r["problems"])}; status {r["status"]}; {r["last_line"]}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + '\n')
    if args.keep:
        print(f'cases kept in {work}')
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
