"""
Damaged and absurd inputs of ``fracid``, drawn from a seed: the cases of ``test_cli_fuzz.py`` and
of ``benchmarks/fuzz_offline.py``.

Every case starts from one of three valid inputs, the shipped G1 bag, the record it holds as a
CSV, and the bag's model JSON, and changes one thing: bytes of the MCAP flipped, cut or set to a
huge length, a line of ``metadata.yaml``, a cell or the shape of the CSV, a value or the shape of
the model JSON, one option set to an absurd value, or a path that is no regular file (a FIFO,
``/dev/zero``).  ``case.make(directory, sources)`` writes the case's files into ``directory`` (a
fresh one per case) and returns the arguments of ``fracid``; the same seed draws the same cases,
and drawing them reads nothing but the shipped model JSON.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import random
import re
import shutil
import struct
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parents[3]
BAG = REPO / 'bags' / 'sample_g1_20261213_103006'
MODEL = REPO / 'bags' / 'sample_g1_20261213_103006.model.json'
#: Options that keep a run that reaches the fit short (one structure, the relay window only).
FAST = ['--structure', 'fo1', '--transient', 'off']


@dataclass(frozen=True)
class Case:
    """One run of ``fracid``: ``make(directory, sources)`` writes its files and returns its arguments."""

    name: str
    make: Callable[[Path, 'Sources'], list]


@dataclass(frozen=True)
class Sources:
    """The valid inputs the cases damage."""

    bag: Path
    model: Path
    csv_text: str


def sources(work: Path) -> Sources:
    """Read the shipped G1 bag once and keep its record as CSV text (written under ``work``)."""
    import warnings

    from fracid_ros.bag_io import read_record
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        record = read_record(BAG)
    path = Path(work) / 'g1.csv'
    record.to_csv(path)
    return Sources(BAG, MODEL, path.read_text())


# ------------------------------------------------------------------------------ helpers
def _copy_bag(src: Sources, directory: Path, bare: bool) -> tuple[Path, Path]:
    """The bag copied into ``directory``: (what to name on the command line, its .mcap file)."""
    (mcap,) = src.bag.glob('*.mcap')
    if bare:
        target = directory / 'run.mcap'
        shutil.copyfile(mcap, target)
        return target, target
    target = directory / 'bag'
    shutil.copytree(src.bag, target)
    return target, target / mcap.name


def _position(rng: random.Random, size: int, region: str) -> int:
    # The MCAP header, schemas and channels are at the start, the summary and footer at the end:
    # most of the lengths a reader trusts are there.
    if region == 'head':
        return rng.randrange(min(size, 2048))
    if region == 'tail':
        return size - 1 - rng.randrange(min(size, 8192))
    return rng.randrange(size)


def _command(rng: random.Random, target: Path, src: Sources, directory: Path) -> list:
    """identify (fast options) or validate with the bag's model, on ``target``."""
    if rng.random() < 0.6:
        return ['identify', str(target)] + FAST
    model = directory / 'model.json'
    shutil.copyfile(src.model, model)
    return ['validate', str(model), str(target)]


def _write_csv(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, newline='')
    return path


# ------------------------------------------------------------------------------ bags
def bag_flip(rng: random.Random) -> Case:
    flips = rng.choice([1, 2, 4, 16, 64, 256])
    region = rng.choice(['any', 'head', 'tail'])
    bare = rng.random() < 0.3
    seed = rng.randrange(2**32)

    def make(directory: Path, src: Sources) -> list:
        r = random.Random(seed)
        target, mcap = _copy_bag(src, directory, bare)
        data = bytearray(mcap.read_bytes())
        for _ in range(flips):
            data[_position(r, len(data), region)] ^= 1 << r.randrange(8)
        mcap.write_bytes(bytes(data))
        return _command(r, target, src, directory)
    return Case(f'bag-flip-{flips}-{region}{"-bare" if bare else ""}', make)


def bag_cut(rng: random.Random) -> Case:
    fraction = rng.random()
    bare = rng.random() < 0.3
    seed = rng.randrange(2**32)

    def make(directory: Path, src: Sources) -> list:
        target, mcap = _copy_bag(src, directory, bare)
        data = mcap.read_bytes()
        mcap.write_bytes(data[:int(fraction * len(data))])
        return _command(random.Random(seed), target, src, directory)
    return Case(f'bag-cut-{fraction:.3f}{"-bare" if bare else ""}', make)


#: Lengths a damaged file may claim: beyond any file, beyond memory, beyond a signed 64-bit int.
HUGE = (2**31 - 1, 2**32 - 1, 2**40, 6 * 2**30, 2**62, 2**63 - 1, 2**64 - 1)


def bag_length(rng: random.Random) -> Case:
    value = rng.choice(HUGE)
    width = 8 if value >= 2**32 or rng.random() < 0.5 else 4
    region = rng.choice(['any', 'head', 'tail'])
    bare = rng.random() < 0.3
    seed = rng.randrange(2**32)

    def make(directory: Path, src: Sources) -> list:
        r = random.Random(seed)
        target, mcap = _copy_bag(src, directory, bare)
        data = bytearray(mcap.read_bytes())
        at = min(_position(r, len(data), region), len(data) - width)
        data[at:at + width] = struct.pack('<Q' if width == 8 else '<I', value)
        mcap.write_bytes(bytes(data))
        return _command(r, target, src, directory)
    return Case(f'bag-length-{value:#x}-{width}-{region}{"-bare" if bare else ""}', make)


#: Changes of metadata.yaml: (name, pattern, replacement) applied with re.sub, count 1.
METADATA_EDITS = [
    ('zstd-file', r"compression_format: ''\n  compression_mode: ''",
     'compression_format: zstd\n  compression_mode: file'),
    ('zstd-message', r"compression_format: ''\n  compression_mode: ''",
     'compression_format: zstd\n  compression_mode: message'),
    ('lz4', r"compression_format: ''\n  compression_mode: ''", 'compression_format: lz4\n  compression_mode: file'),
    ('sqlite3', r'storage_identifier: mcap', 'storage_identifier: sqlite3'),
    ('storage-x', r'storage_identifier: mcap', 'storage_identifier: x'),
    ('version-99', r'version: 9', 'version: 99'),
    ('version-text', r'version: 9', 'version: nine'),
    ('count-negative', r'message_count: 1720', 'message_count: -5'),
    ('count-huge', r'message_count: 1720', 'message_count: 1000000000000000000000000000000'),
    ('count-text', r'message_count: 1720', 'message_count: many'),
    ('missing-file', r'relative_file_paths:\n  - ', 'relative_file_paths:\n  - nope_'),
    ('escaping-file', r'relative_file_paths:\n  - \S+', 'relative_file_paths:\n  - ../../../../etc/passwd'),
    ('type-x', r'type: sensor_msgs/msg/JointState', 'type: x/msg/Y'),
    ('depth-negative', r'depth: 10', 'depth: -1'),
    ('depth-huge', r'depth: 10', 'depth: 100000000000000000000000'),
    ('pairing-clock', r'fracid.pairing_clock: publish', 'fracid.pairing_clock: sundial'),
    ('serialization', r'serialization_format: cdr', 'serialization_format: json'),
    ('duration-text', r'nanoseconds: \d+', 'nanoseconds: x'),
    ('no-topics', r'topics_with_message_count:', 'topics_with_message_cunt:'),
    ('empty', r'(?s).*', ''),
    ('garbage', r'(?s).*', '\x00\x01\x02 ::: [ {'),
    ('deep', r'(?s).*', '[' * 100_000),
    ('aliases', r'(?s).*', 'a: &a ["x","x","x","x","x","x","x","x","x"]\n' + ''.join(
        f'{c}: &{c} [{",".join(["*" + p] * 9)}]\n' for p, c in zip('abcdefgh', 'bcdefghi'))),
    ('tabs', r'\n  ', '\n\t'),
]


def bag_metadata(rng: random.Random) -> Case:
    name, pattern, replacement = rng.choice(METADATA_EDITS)
    seed = rng.randrange(2**32)

    def make(directory: Path, src: Sources) -> list:
        target, _ = _copy_bag(src, directory, bare=False)
        meta = target / 'metadata.yaml'
        meta.write_text(re.sub(pattern, lambda m: replacement, meta.read_text(), count=1))
        return _command(random.Random(seed), target, src, directory)
    return Case(f'bag-metadata-{name}', make)


# ------------------------------------------------------------------------------ CSV
#: Values a cell may hold instead of a number.
CELLS = ['', 'x', 'nan', 'inf', '-inf', '1e400', '-1e400', '1e-400', '1e308', '-1e308', '0x10', '1_000',
         ' 1.5 ', '"1.5"', '\u0661', '9' * 5000, 'True', '1,5', '1;5', '\t', '\x00', '\ufeff1']


def csv_cell(rng: random.Random) -> Case:
    value = rng.choice(CELLS)
    where = rng.random()
    column = rng.randrange(6)

    def make(directory: Path, src: Sources) -> list:
        lines = src.csv_text.split('\n')
        row = 1 + int(where * (len(lines) - 2))
        cells = lines[row].split(',')
        cells[column] = value
        lines[row] = ','.join(cells)
        path = _write_csv(directory / 'run.csv', '\n'.join(lines))
        return ['identify', str(path)] + FAST
    return Case(f'csv-cell-{where:.3f}-{column}-{value[:12]!r}', make)


def csv_flip(rng: random.Random) -> Case:
    flips = rng.choice([1, 4, 32, 512])
    seed = rng.randrange(2**32)

    def make(directory: Path, src: Sources) -> list:
        r = random.Random(seed)
        data = bytearray(src.csv_text.encode())
        for _ in range(flips):
            data[r.randrange(len(data))] ^= 1 << r.randrange(8)
        path = _write_csv(directory / 'run.csv', bytes(data))
        return ['identify', str(path)] + FAST
    return Case(f'csv-flip-{flips}', make)


def csv_cut(rng: random.Random) -> Case:
    fraction = rng.random()

    def make(directory: Path, src: Sources) -> list:
        text = src.csv_text
        path = _write_csv(directory / 'run.csv', text[:int(fraction * len(text))])
        return ['identify', str(path)] + FAST
    return Case(f'csv-cut-{fraction:.3f}', make)


def _long_csv(rows: int) -> str:
    # A valid record: steps in both inputs, the relay in at the middle.
    t = np.arange(rows) * 0.25
    u = np.where((np.arange(rows) // 50) % 2 == 0, 1.0, -1.0)
    relay = (np.arange(rows) >= rows // 2).astype(int)
    table = np.column_stack([t, u, -u, np.cumsum(u) * 0.01, np.cumsum(-u) * 0.01, relay])
    body = '\n'.join(','.join(repr(float(v)) for v in row[:5]) + f',{int(row[5])}' for row in table)
    return 't,u1,u2,y1,y2,relay\n' + body + '\n'


def _lines(text: str) -> tuple[str, list]:
    header, _, body = text.partition('\n')
    return header, [line for line in body.split('\n') if line]


def _with_header(header: str, lines: list) -> str:
    return header + '\n' + '\n'.join(lines) + '\n'


def _after_line(text: str, k: int, extra: str) -> str:
    """``text`` with ``extra`` at the end of its line ``k`` (0: the header)."""
    lines = text.split('\n')
    lines[k] += extra
    return '\n'.join(lines)


#: Shapes of a CSV: name -> the CSV text made from the valid one (bytes where it is no text).
CSV_SHAPES = {
    'empty': lambda text: '',
    'header-only': lambda text: _lines(text)[0] + '\n',
    'no-header': lambda text: text.partition('\n')[2],
    'duplicate-column': lambda text: _with_header(_lines(text)[0] + ',t', [v + ',0' for v in _lines(text)[1]]),
    'missing-column': lambda text: text.replace('u2', 'u3', 1),
    'extra-columns': lambda text: _with_header(_lines(text)[0] + ',note,more', [v + ',x,' for v in _lines(text)[1]]),
    'reordered': lambda text: '\n'.join(','.join(v.split(',')[::-1]) for v in text.split('\n')),
    'bom': lambda text: '\ufeff' + text,
    'crlf': lambda text: text.replace('\n', '\r\n'),
    'cr': lambda text: text.replace('\n', '\r'),
    'blank-lines': lambda text: text.replace('\n', '\n\n', 40),
    'whitespace-line': lambda text: text.replace('\n', '\n \n', 1),
    'trailing-comma': lambda text: _with_header(_lines(text)[0], [v + ',' for v in _lines(text)[1]]),
    'short-row': lambda text: _after_line(text, 30, '\n1,2'),
    'long-row': lambda text: _after_line(text, 1, ',' * 1_000_000),
    'wide-header': lambda text: _after_line(text, 0, ',' + ','.join(f'c{k}' for k in range(100_000))),
    'semicolons': lambda text: text.replace(',', ';'),
    'tabs': lambda text: text.replace(',', '\t'),
    'quoted': lambda text: '\n'.join(','.join(f'"{c}"' for c in v.split(',')) for v in text.split('\n')),
    'comment': lambda text: '# a comment\n' + text,
    'reversed-time': lambda text: _with_header(_lines(text)[0], _lines(text)[1][::-1]),
    'repeated-rows': lambda text: _with_header(_lines(text)[0], [w for v in _lines(text)[1] for w in (v, v)]),
    'huge-times': lambda text: _with_header(_lines(text)[0], ['1e300' + v[v.index(','):] for v in _lines(text)[1]]),
    'nul-bytes': lambda text: text.replace('\n', '\x00\n', 10),
    'latin-1': lambda text: text.replace('u1', 'u\xb5', 1).encode('latin-1') + b'\xe9\xff\n',
    'utf-16': lambda text: text.encode('utf-16'),
    'binary': lambda text: random.Random(len(text)).randbytes(100_000),
    'many-rows': lambda text: _long_csv(200_000),
}


def csv_shape(rng: random.Random) -> Case:
    shape = rng.choice(sorted(CSV_SHAPES))

    def make(directory: Path, src: Sources) -> list:
        path = _write_csv(directory / 'run.csv', CSV_SHAPES[shape](src.csv_text))
        return ['identify', str(path)] + FAST
    return Case(f'csv-shape-{shape}', make)


# ------------------------------------------------------------------------------ model JSON
#: Values a model JSON's number may be replaced with (as JSON text).
JSON_VALUES = ['1' + '0' * 400, '1e400', '-1e400', 'NaN', 'Infinity', '-Infinity', '1e308', '-1e308', '0',
               '-0.0', '1e-320', '"x"', 'null', 'true', '[]', '{}', '[' + ','.join(['1.0'] * 100_000) + ']',
               '9' * 5000, '1e300', '-1']


def _numbers_of(data, path=()):
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _numbers_of(v, path + (k,))
    elif isinstance(data, list):
        for k, v in enumerate(data):
            yield from _numbers_of(v, path + (k,))
    elif isinstance(data, (int, float)) and not isinstance(data, bool):
        yield path


def model_value(rng: random.Random) -> Case:
    data = json.loads(MODEL.read_text())
    paths = [p for p in _numbers_of(data) if p[0] in ('g11', 'g12', 'g21', 'g22')]
    where = rng.choice(paths)
    value = rng.choice(JSON_VALUES)
    use = rng.choice(['validate', 'compare-model', 'compare-truth'])

    def make(directory: Path, src: Sources) -> list:
        doc = json.loads(src.model.read_text())
        node = doc
        for key in where[:-1]:
            node = node[key]
        marker = '"@@value@@"'
        node[where[-1]] = '@@value@@'
        path = directory / 'model.json'
        path.write_text(json.dumps(doc).replace(marker, value))
        return _model_argv(use, path, src, directory)
    return Case(f'model-value-{".".join(map(str, where))}-{value[:12]}-{use}', make)


def _model_argv(use: str, path: Path, src: Sources, directory: Path) -> list:
    csv = _write_csv(directory / 'run.csv', src.csv_text)
    if use == 'validate':
        return ['validate', str(path), str(csv)]
    if use == 'compare-model':
        return ['compare', str(csv), '--plant', 'g1', '--model', str(path)] + FAST
    return ['compare', str(csv), '--truth', str(path), '--model', str(src.model)] + FAST


MODEL_SHAPES = {
    'deep-list': '[' * 200_000 + ']' * 200_000,
    'deep-object': '{"a":' * 200_000 + '1' + '}' * 200_000,
    'list': '[1, 2, 3]',
    'empty': '',
    'not-json': 'g11: 1\n',
    'huge-int': '{"g11": ' + '9' * 5000 + '}',
    'utf-16': None,
    'truncated': None,
    'missing-element': None,
    'duplicate-keys': None,
    'many-terms': None,
}


def model_shape(rng: random.Random) -> Case:
    shape = rng.choice(sorted(MODEL_SHAPES))
    use = rng.choice(['validate', 'compare-model', 'compare-truth'])

    def make(directory: Path, src: Sources) -> list:
        text = src.model.read_text()
        path = directory / 'model.json'
        if shape == 'utf-16':
            path.write_bytes(text.encode('utf-16'))
        elif shape == 'truncated':
            path.write_text(text[:len(text) // 2])
        elif shape == 'missing-element':
            doc = json.loads(text)
            del doc['g21']
            path.write_text(json.dumps(doc))
        elif shape == 'duplicate-keys':
            path.write_text(text.replace('{', '{"g11": 1, ', 1))
        elif shape == 'many-terms':
            doc = json.loads(text)
            n = 20_000
            doc['g11']['den_coefficients'] = [1.0] * n
            doc['g11']['den_orders'] = [float(n - k) for k in range(n)]
            path.write_text(json.dumps(doc))
        else:
            path.write_text(MODEL_SHAPES[shape])
        return _model_argv(use, path, src, directory)
    return Case(f'model-shape-{shape}-{use}', make)


# ------------------------------------------------------------------------------ options
#: (option, values) of identify: each value absurd in some way.
OPTIONS = {
    '--samples': ['1099511627776', '4194304', '1073741824', '0', '-1', '15', '16', '17', '99999999999999999999'],
    '--candidates': ['1073741824', '0', '1', '3', '-2', '65536', '4096', '2'],
    '--local-starts': ['0', '-1', '1000000', '1'],
    '--seed': ['-1', '18446744073709551616', '1' + '0' * 40],
    '--window': ['0', '-1', '1e-300', '1e300', 'nan', 'inf', '5'],
    '--start': ['-1e300', '1e300', 'nan', '-inf', '-299'],
    '--t0': ['nan', 'inf', '-1e300', '1e300', '0', '428'],
    '--steady-window': ['-1', '0', '1e-300', '1e300', 'nan'],
    '--order-bounds': ['2,1', '0,0', '-1,5', 'nan,1', '1e-300,1e300', '1,1'],
    '--delay-bounds': ['5,1', '-1,1', '0,1e300', 'nan,nan', '0,0'],
    '--tau-bounds': ['0,1', '1e-300,1e300', '5,1', '-1,-0.5'],
    '--fixed-delay': ['g21=1e300', 'g21=-1', 'g99=1', 'g21=nan', 'g21=1e-300'],
    '--rest-before': ['nan,0,0,0', '1e308,1e308,1e308,1e308', '0,0,0', '1,2,3,4,5'],
    '--namespace': ['', '//', '/nope', '/g1/state'],
    '--state-topic': ['', '/', 'a//b', '/g1/command'],
    '--max-samples': ['0', '-1', '15', '1000'],
    '--max-file-size': ['0', '-1', 'nan', '0.001'],
}
#: validate's own options.
VALIDATE_OPTIONS = {
    '--window': ['5,1', 'a,b', '1e300,', ',-1e300', 'nan,1', '0,1e-300'],
    '--rest': ['0', '-1', '1e-300', '1e300', 'nan', 'inf'],
}


def option(rng: random.Random) -> Case:
    validate = rng.random() < 0.25
    table = VALIDATE_OPTIONS if validate else OPTIONS
    name = rng.choice(sorted(table))
    value = rng.choice(table[name])
    on_bag = rng.random() < 0.5

    def make(directory: Path, src: Sources) -> list:
        if on_bag or name in ('--namespace', '--state-topic'):
            data = directory / 'bag'
            shutil.copytree(src.bag, data)
        else:
            data = _write_csv(directory / 'run.csv', src.csv_text)
        if validate:
            return ['validate', str(src.model), str(data), f'{name}={value}']
        fast = [a for a in FAST if name not in ('--structure', '--transient')]
        return ['identify', str(data), f'{name}={value}'] + fast
    return Case(f'option-{"validate" if validate else "identify"}{name}={value[:16]}-{"bag" if on_bag else "csv"}',
                make)


# ------------------------------------------------------------------------------ special files
def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _link(path: Path, to: str) -> Path:
    path.symlink_to(to)
    return path


def _bag_with(src: Sources, directory: Path, name: str, make) -> Path:
    bag = directory / 'bag'
    shutil.copytree(src.bag, bag)
    target = bag / name
    if name == 'metadata.yaml':
        target.unlink()
    else:
        (mcap,) = bag.glob('*.mcap')
        mcap.unlink()
        target = mcap
    make(target)
    return bag


SPECIAL = {
    'fifo-csv': lambda d, s: ['identify', str(_fifo(d / 'run.csv'))],
    'fifo-mcap': lambda d, s: ['identify', str(_fifo(d / 'run.mcap'))],
    'fifo-metadata': lambda d, s: ['identify', str(_bag_with(s, d, 'metadata.yaml', _fifo))],
    'fifo-in-bag': lambda d, s: ['identify', str(_bag_with(s, d, 'mcap', _fifo))],
    'fifo-model': lambda d, s: ['validate', str(_fifo(d / 'model.json')), str(s.bag)],
    'fifo-truth': lambda d, s: ['compare', str(s.bag), '--truth', str(_fifo(d / 'truth.json'))],
    'dev-zero-csv': lambda d, s: ['identify', '/dev/zero'],
    'dev-zero-link-csv': lambda d, s: ['identify', str(_link(d / 'zero.csv', '/dev/zero'))],
    'dev-zero-mcap': lambda d, s: ['identify', str(_link(d / 'zero.mcap', '/dev/zero'))],
    'dev-zero-in-bag': lambda d, s: ['identify', str(_bag_with(s, d, 'mcap', lambda p: _link(p, '/dev/zero')))],
    'dev-zero-model': lambda d, s: ['validate', '/dev/zero', str(s.bag)],
    'dev-null-csv': lambda d, s: ['identify', '/dev/null'],
    'dev-urandom-mcap': lambda d, s: ['identify', str(_link(d / 'random.mcap', '/dev/urandom'))],
    'directory-model': lambda d, s: ['validate', str(d), str(s.bag)],
    'directory-csv-name': lambda d, s: ['identify', str(d)],
    'link-loop': lambda d, s: ['identify', str(_link(d / 'loop.csv', str(d / 'loop.csv')))],
    'dangling-link': lambda d, s: ['identify', str(_link(d / 'gone.csv', str(d / 'nothing')))],
    'long-name': lambda d, s: ['identify', str(d / ('x' * 300 + '.csv'))],
    'json-to-dev-full': lambda d, s: ['identify', str(s.bag), '--json', '/dev/full'] + FAST,
    'json-into-missing-dir': lambda d, s: ['identify', str(s.bag), '--json', str(d / 'no' / 'm.json')] + FAST,
    'report-onto-file': lambda d, s: ['identify', str(s.bag), '--report', str(s.model)] + FAST,
}


def special(name: str) -> Case:
    """The case of :data:`SPECIAL` called ``name``."""
    return Case(f'special-{name}', SPECIAL[name])


# ------------------------------------------------------------------------------ drawing
#: Families and their weights in a draw.
FAMILIES = [(bag_flip, 6), (bag_cut, 2), (bag_length, 4), (bag_metadata, 3), (csv_cell, 3), (csv_flip, 2),
            (csv_cut, 1), (csv_shape, 3), (model_value, 3), (model_shape, 2), (option, 5)]


def draw(seed: int, count: int, *, specials: bool = True) -> list:
    """
    ``count`` cases drawn with ``seed`` from the weighted families, then every special case.

    The same seed and count give the same cases (each is drawn from its own generator).
    """
    rng = random.Random(seed)
    families = [f for f, w in FAMILIES for _ in range(w)]
    cases = []
    for k in range(count):
        family = rng.choice(families)
        cases.append(family(random.Random(rng.randrange(2**63) + k)))
    if specials:
        cases += [special(name) for name in SPECIAL]
    return cases
