"""
The node fuzz campaign: every node under seeded malformed input, then asked to do its job.

Runs ``test/test_node_fuzz.py`` (what ``tools/test`` runs with one seed of 300 messages) with
more seeds and messages, and prints the counts per node: runs, passed, failed (an exception out
of a callback, an unanswered service call, or the node not doing its job afterwards).

    python benchmarks/fuzz_nodes.py --seeds 20 --messages 800
"""

import argparse
import collections
import os
import pathlib
import re
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--messages', type=int, default=800)
    args = parser.parse_args(argv)
    env = dict(os.environ, FRACID_FUZZ_SEEDS=str(args.seeds), FRACID_FUZZ_MESSAGES=str(args.messages))
    began = time.monotonic()
    done = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '-rA',
                           str(ROOT / 'test' / 'test_node_fuzz.py')], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    counts = collections.defaultdict(collections.Counter)
    for outcome, name in re.findall(r'^(PASSED|FAILED|ERROR) \S+::test_(\w+?)_survives', done.stdout, re.M):
        counts[name][outcome] += 1
    print(f'{args.seeds} seeds x {args.messages} messages per node, {time.monotonic() - began:.0f} s')
    for name, c in sorted(counts.items()):
        print(f'  {name}: {sum(c.values())} runs, {c["PASSED"]} passed, {c["FAILED"] + c["ERROR"]} failed')
    if done.returncode:
        print(done.stdout[-4000:])
    return done.returncode


if __name__ == '__main__':
    sys.exit(main())
