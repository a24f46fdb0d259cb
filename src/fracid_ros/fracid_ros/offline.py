"""
Offline identification: records from bags and CSV, model files, known truths, comparisons.

What the ``fracid`` command does, without its argument parsing and printing, so it is usable
from Python and testable without a shell:

* :func:`load_data` reads a record from a rosbag2 directory, a bare ``.mcap`` file or a CSV
  (``docs/interfaces.md``), relay experiments and verification runs alike;
* :func:`read_model_json` reads a model JSON (``fracid identify --json``), checked against
  :func:`model_json_problems`;
* :func:`truth_models` gives the exact elements of a built-in plant (``trms_sim``) or of a
  model file;
* :func:`compare` computes the paper's comparison (Table 2): e_f (eq. 36) and the static-gain
  error per element for any set of models against the truth;
* :class:`ProgressLine` shows the stages of the global search on a terminal.

No rclpy is needed (bags are read with rosbags).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import json
import math
from pathlib import Path
import stat
import time
from typing import TextIO

from fracid_ros import bag_io
from fracid_ros.core.errors import FracidError
from fracid_ros.core.errors import InputTooLargeError
from fracid_ros.core.errors import InvalidModelError
from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import phase_crossover
from fracid_ros.core.metrics import static_gain_error
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.record import format_time
from fracid_ros.core.record import MAX_FILE_BYTES
from fracid_ros.core.record import MAX_SAMPLES
from fracid_ros.core.record import Record
from fracid_ros.core.record import read_csv
from fracid_ros.core.record import read_regular_file
import numpy as np

__all__ = ['BAG_SUFFIXES', 'Data', 'ELEMENTS', 'MAX_FILE_BYTES', 'MAX_SAMPLES', 'MAX_TERMS', 'MODEL_MAX_BYTES',
           'ProgressLine', 'PLANTS', 'compare', 'load_data', 'model_elements', 'model_json_problems', 'model_loops',
           'read_model_json',
           'truth_models']

ELEMENTS = ('g11', 'g12', 'g21', 'g22')
#: Files read as bags (anything else that is not a directory is read as CSV).
BAG_SUFFIXES = ('.mcap', '.db3')
#: Built-in plants with a known truth (``trms_sim.linear``).
PLANTS = ('G1', 'G2', 'F1')
#: The largest model JSON read (``fracid identify --json`` writes a few kB).
MODEL_MAX_BYTES = 2**20
#: The most terms a numerator or a denominator of a model file may have (fo2 has three).
MAX_TERMS = 16
#: How a caller raises each limit of :class:`InputTooLargeError` (the ``fracid`` options).
LIMIT_OPTIONS = {'bytes': '--max-file-size', 'samples': '--max-samples'}


class ModelFileError(FracidError, ValueError):
    """A model file that cannot be read or does not follow the model JSON of ``docs/interfaces.md``."""


# ------------------------------------------------------------------------------ records
@dataclass(frozen=True)
class Data:
    """
    A record read from a file, with where it came from.

    ``record`` is the relay record (None for a run without a relay switch, which only
    ``fracid validate`` accepts); ``t``, ``u``, ``y`` are the samples either way.
    """

    path: Path
    kind: str                        # 'bag' or 'csv'
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    t0: float | None
    record: Record | None = field(repr=False)
    topics: dict = field(default_factory=dict)      # bags: role -> topic read
    # n of each for a record of n loops (load_data: y1..yn and '' where a CSV or a bag states none)
    names: tuple = ('y1', 'y2')                     # the outputs' names (a bag's JointState names)
    output_units: tuple = ('', '')                  # units of y1, y2 ('' = not stated; a bag's custom_data)
    input_units: tuple = ('', '')                   # units of u1, u2

    @property
    def channels(self) -> int:
        """The loops of the record (its inputs, and its outputs): 2 for a TITO plant."""
        return int(self.u.shape[1])

    @property
    def units(self) -> tuple:
        """``(output_units, input_units)``, as the report's figures take them."""
        return self.output_units, self.input_units

    @property
    def sample_time(self) -> float:
        """Sample period, s."""
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))

    def describe(self) -> str:
        """One line: samples, sample time, span, t0 and, for a bag, the topics read."""
        text = (f'{self.path}: {len(self.t)} samples at {self.sample_time:g} s from {format_time(self.t[0])} s '
                f'to {self.t[-1]:g} s, ')
        text += f't0 = {format_time(self.t0)} s' if self.t0 is not None else 'no relay switch'
        if self.topics:
            text += ' (' + ', '.join(self.topics[r] for r in bag_io.TOPICS if r in self.topics) + ')'
        return text


def is_bag(path: Path) -> bool:
    """True for a directory or a file with a bag's suffix; the rest is read as CSV."""
    return path.is_dir() or path.suffix.lower() in BAG_SUFFIXES


def load_data(path: str | Path, *, namespace: str | None = None, topics: dict | None = None,
              t0: float | None = None, need_relay: bool = True, max_samples: int = MAX_SAMPLES,
              max_bytes: int = MAX_FILE_BYTES) -> Data:
    """
    Read a record from a bag (directory or bare ``.mcap``) or a CSV.

    A record of n loops (n = 2 for a TITO plant) comes from a bag of n-position states and
    n-long commands, or from a CSV with the columns t, u1..un, y1..yn; ``names`` and the units
    of the :class:`Data` then hold n entries each.

    Parameters
    ----------
    path : str or Path
    namespace, topics
        Bags only: the rig's namespace and other topic names (see :func:`fracid_ros.bag_io.read_record`).
    t0 : float, optional
        The relay switch time, s: needed for a CSV without a ``relay`` column and for a bag
        without ``experiment_status``; it overrides the bag's statuses.
    need_relay : bool
        False accepts a run without a relay switch (a verification run).
    max_samples : int
        The most samples the record may hold (a CSV's lines, a bag's states), checked before
        they are read where the file tells (:data:`fracid_ros.core.record.MAX_SAMPLES`).
    max_bytes : int
        The largest file read: a CSV, a bare ``.mcap``, the files of a bag directory together
        (:data:`fracid_ros.core.record.MAX_FILE_BYTES`).

    Raises
    ------
    InvalidRecordError
        The path does not exist, the file is no bag or CSV, is a FIFO or a device, the bag lacks
        topics, holds them twice or with the wrong type, is truncated or corrupt, there is no
        relay switch (with ``need_relay``), too few samples, or what :meth:`Record.from_signals`
        refuses.
    InputTooLargeError
        Beyond ``max_bytes`` or ``max_samples`` (an :class:`InvalidRecordError` too).

    """
    path = Path(path)
    if not path.exists():
        raise InvalidRecordError(f'{path}: no such file or directory; expected a rosbag2 directory, '
                                 'an .mcap file or a CSV')
    try:
        if is_bag(path):
            data = _load_bag(path, namespace, topics, t0, need_relay, max_samples, max_bytes)
        elif namespace is not None or topics:
            raise InvalidRecordError(f'{path} is read as a CSV: the namespace and topic names apply to '
                                     'bags only (a directory, or a file ending in .mcap)')
        else:
            data = _load_csv(path, t0, need_relay, max_samples, max_bytes)
        if len(data.t) > max_samples:
            raise InputTooLargeError(f'{path}: the record holds {len(data.t)} samples; at most {max_samples} '
                                     'are identified', 'samples')
    except InputTooLargeError as exc:
        raise InputTooLargeError(f'{exc} ({LIMIT_OPTIONS[exc.limit]} raises the limit)', exc.limit) from None
    return data


def _load_csv(path: Path, t0, need_relay, max_samples, max_bytes) -> Data:
    data, relay = read_csv(path, max_bytes=max_bytes, max_rows=max_samples)
    if not need_relay and t0 is None and (relay is None or not np.any(relay > 0.5)):
        t, u, y = _checked(path, data)
        return Data(path, 'csv', t, u, y, None, None, **_signals(u.shape[1]))
    if relay is None and t0 is None:
        raise InvalidRecordError(f'{path} has no relay column; give the relay switch time t0 (--t0)')
    record = _as_record(path, lambda: Record.from_table(data, relay=relay, t0=t0))
    return Data(path, 'csv', record.t, record.u, record.y, record.t0, record, **_signals(record.channels))


def _signals(channels: int, names=None, output_units=None, input_units=None) -> dict:
    """The names and units of :class:`Data` for a record of ``channels`` loops (defaults: y1..yn, '')."""
    return {'names': tuple(names) if names else tuple(f'y{i + 1}' for i in range(channels)),
            'output_units': tuple(output_units) if output_units else ('',) * channels,
            'input_units': tuple(input_units) if input_units else ('',) * channels}


def _as_record(path: Path, build) -> Record:
    # Record's messages name the problem but not the file: prefix the file, once.
    try:
        return build()
    except InvalidRecordError as exc:
        text = str(exc)
        raise InvalidRecordError(text if text.startswith(str(path)) else f'{path}: {text}') from None


def _checked(path: Path, data: np.ndarray) -> tuple:
    """Validate samples as a record (uniform time, finite, enough) when no relay switch is known."""
    # Record checks everything but needs a switch time: the last instant is always a valid one,
    # and the relay flags are not used here.
    t_last = float(data[-1, 0]) if len(data) else 0.0
    record = _as_record(path, lambda: Record.from_table(data, t0=t_last))
    return record.t, record.u, record.y


def _bag_bytes(path: Path) -> int:
    """The bytes of a bare .mcap, or of the regular files of a bag directory together."""
    total = 0
    for file in (path.iterdir() if path.is_dir() else [path]):
        try:
            info = file.stat()
        except OSError:
            continue            # gone or unreadable: the bag's reader says so
        if stat.S_ISREG(info.st_mode):
            total += info.st_size   # a FIFO or a device has no size: the bag's reader refuses it
    return total


def _load_bag(path: Path, namespace, topics, t0, need_relay, max_samples, max_bytes) -> Data:
    size = _bag_bytes(path)
    if size > max_bytes:
        raise InputTooLargeError(f'{path}: the bag is {size / 2**20:.4g} MiB; at most {max_bytes / 2**20:.4g} MiB '
                                 'is read', 'bytes')
    read = bag_io.bag_topics(path, namespace, topics, need_status=need_relay and t0 is None)
    # The bag's index tells how many states it holds: a longer record is refused before its
    # messages are read (a damaged index that tells less is caught once they are).
    try:
        states = int(bag_io.bag_summary(path).get(read[bag_io.STATE], ('', 0))[1])
    except (TypeError, ValueError):
        states = 0              # a damaged count: the messages tell
    if states > max_samples:
        raise InputTooLargeError(f'{path}: {read[bag_io.STATE]} holds {states} states; a record of at most '
                                 f'{max_samples} samples is read', 'samples')
    def signals(channels):
        # The names and units are for as many outputs and inputs as the record has loops.
        names = bag_io.output_names(path, namespace, topics=topics, channels=channels)
        return _signals(channels, names, *bag_io.signal_units(path, channels))

    if need_relay or t0 is not None:
        record = bag_io.read_record(path, namespace, topics=topics, t0=t0)
        return Data(path, 'bag', record.t, record.u, record.y, record.t0, record, read, **signals(record.channels))
    samples, found_t0 = bag_io.read_signals(path, namespace, topics=topics)
    if found_t0 is not None:
        record = bag_io.record_from_samples(samples, found_t0, what=str(path))
        return Data(path, 'bag', record.t, record.u, record.y, record.t0, record, read, **signals(record.channels))
    if len(samples) < 2:
        bag_io.record_from_samples(samples, 0.0, what=str(path))     # raises: too few samples
    data = np.column_stack([samples.t, samples.u, samples.y])
    t, u, y = _checked(path, data)
    return Data(path, 'bag', t, u, y, None, None, read, **signals(u.shape[1]))


# ------------------------------------------------------------------------------ model files
def _finite(value) -> bool:
    # A JSON integer can be any size (10**400 is no float); NaN and Infinity parse as floats.
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _list_problem(value) -> str | None:
    """What is wrong with a list of coefficients or orders (None: nothing)."""
    if not (isinstance(value, list) and value and all(_is_number(v) for v in value)):
        return f'is {_short(value)}; expected a list of numbers'
    if len(value) > MAX_TERMS:
        return f'holds {len(value)} terms; expected at most {MAX_TERMS}'
    bad = next((v for v in value if not _finite(v)), None)
    if bad is not None:
        return f'holds {_short(bad)}; expected finite numbers'
    return None


def _number_problem(value, allow_null: bool = False) -> str | None:
    """What is wrong with a number of the model JSON (None: nothing)."""
    if value is None and allow_null:
        return None
    if not _is_number(value):
        return f'is {_short(value)}; expected a number'
    if not _finite(value):
        return f'is {_short(value)}; expected a finite number'
    return None


def model_loops(data: dict) -> int:
    """The loops n of a model JSON object: the largest index of its element keys ``gij`` (2 when it has none)."""
    indices = [int(d) for key in data if isinstance(key, str) and len(key) == 3 and key[0] == 'g'
               and key[1] in '123456789' and key[2] in '123456789' for d in key[1:]]
    return max(indices, default=2)


def model_elements(data: dict) -> tuple:
    """The element keys a model JSON object must hold: g11, g12, g21, g22, or g11 .. gnn of n loops."""
    n = model_loops(data)
    return tuple(f'g{i + 1}{j + 1}' for i in range(n) for j in range(n))


def model_json_problems(data) -> list:
    """
    Return what in ``data`` does not follow the model JSON of ``docs/interfaces.md`` (empty: valid).

    Required: ``g11``, ``g12``, ``g21``, ``g22`` (for a model of n loops, told by its element
    keys: ``g11`` ... ``gnn``, ``g11`` alone for one loop), each with ``num_coefficients``,
    ``num_orders``, ``den_coefficients``, ``den_orders`` (lists of 1 to :data:`MAX_TERMS`
    numbers) and ``delay`` (a number).  When present, ``fit`` maps ``y1``/``y2`` to ``cost``
    and ``e_t`` (numbers or null), ``samples`` is an integer, ``sample_time`` a number,
    ``structure`` a string and ``warnings`` a list of strings.  Every number is finite as a
    float (NaN, Infinity and integers like 10**400 are refused).
    """
    if not isinstance(data, dict):
        return [f'the file holds a JSON {type(data).__name__}; expected an object with g11, g12, g21, g22']
    problems = []
    for g in model_elements(data):
        element = data.get(g)
        if not isinstance(element, dict):
            problems.append(f'{g} is missing' if element is None else f'{g} is not an object')
            continue
        for key in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders'):
            if key not in element:
                problems.append(f'{g}.{key} is missing')
            elif (problem := _list_problem(element[key])) is not None:
                problems.append(f'{g}.{key} {problem}')
        if 'delay' not in element:
            problems.append(f'{g}.delay is missing')
        elif (problem := _number_problem(element['delay'])) is not None:
            problems.append(f'{g}.delay {problem}')
    fit = data.get('fit')
    if fit is not None:
        if not isinstance(fit, dict):
            problems.append('fit is not an object')
        else:
            for out, values in fit.items():
                if not isinstance(values, dict) or any(
                        _number_problem(values.get(k), allow_null=True) for k in ('cost', 'e_t')):
                    problems.append(f'fit.{out} must hold the numbers cost and e_t')
    if 'samples' in data and (not isinstance(data['samples'], int) or isinstance(data['samples'], bool)):
        problems.append(f'samples is {_short(data["samples"])}; expected an integer')
    if 'sample_time' in data and (problem := _number_problem(data['sample_time'])) is not None:
        problems.append(f'sample_time {problem}')
    if 'structure' in data and not isinstance(data['structure'], str):
        problems.append(f'structure is {data["structure"]!r:.40}; expected a string')
    if 'warnings' in data and not (isinstance(data['warnings'], list)
                                   and all(isinstance(w, str) for w in data['warnings'])):
        problems.append('warnings must be a list of strings')
    return problems


def _short(value) -> str:
    # repr() of a 5000-digit integer raises ValueError (Python's limit on int-to-str digits).
    try:
        text = repr(value)
    except ValueError:
        return 'an integer of more than 4300 digits'
    return text if len(text) <= 40 else text[:37] + '...'


def read_model_json(path: str | Path) -> dict:
    """
    Read the models of a model JSON (``fracid identify --json``, ``docs/interfaces.md``): g11, g12,
    g21, g22, or g11 .. gnn of a model of n loops (one loop: g11).

    :raises ModelFileError: the file is missing, is not a regular file, is larger than
        :data:`MODEL_MAX_BYTES`, is not JSON (or nested too deeply to parse), does not follow the
        schema (:func:`model_json_problems`, the first problems named), or holds an invalid model.
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f'{path}: no such model file; expected the JSON that fracid identify '
                             '--json writes')
    try:
        raw = read_regular_file(path, MODEL_MAX_BYTES, 'a model JSON')
        text = raw.decode('utf-8')
    except InvalidRecordError as exc:
        raise ModelFileError(str(exc)) from None
    except UnicodeDecodeError as exc:
        raise ModelFileError(f'cannot read the model file {path}: it is not UTF-8 text ({exc})') from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f'{path} is not JSON ({exc.msg} at line {exc.lineno}, column '
                             f'{exc.colno}); expected a model JSON') from None
    except RecursionError:
        raise ModelFileError(f'{path}: its JSON is nested too deeply to read; expected a model JSON') from None
    except ValueError:              # Python reads integers of at most 4300 digits
        raise ModelFileError(f'{path} is not a model JSON: it holds an integer of more than 4300 digits') from None
    problems = model_json_problems(data)
    if problems:
        more = f' (and {len(problems) - 3} more)' if len(problems) > 3 else ''
        raise ModelFileError(f'{path} is not a model JSON: {"; ".join(problems[:3])}{more}')
    models = {}
    for g in model_elements(data):
        try:
            models[g] = FractionalModel.from_dict(data[g])
        except InvalidModelError as exc:
            raise ModelFileError(f'{path}: {g}: {exc}') from None
    return models


def model_json(models: dict) -> dict:
    """The four elements as the model JSON's element objects."""
    return {g: models[g].to_dict() for g in ELEMENTS}


# ------------------------------------------------------------------------------ truth
def plant_name(name: str) -> str:
    """Normalise a built-in plant's name (``g1`` -> ``G1``); raise naming the choices."""
    key = str(name).upper()
    if key not in PLANTS:
        raise InvalidModelError(f'unknown plant {name!r}; expected one of {", ".join(p.lower() for p in PLANTS)}')
    return key


def truth_models(plant: str | None = None, truth: str | Path | None = None) -> dict | None:
    """
    The exact elements of a built-in plant (``trms_sim``), or the models of a model file.

    Returns None when neither is given.
    """
    if plant is not None:
        # trms_sim is imported here only: the rest of the offline tools need no plant library.
        from trms_sim.linear import plant_spec
        elements = plant_spec(plant_name(plant)).elements
        return {f'g{i + 1}{j + 1}': FractionalModel(e.num_coefficients, e.num_orders, e.den_coefficients,
                                                    e.den_orders, e.delay)
                for i, row in enumerate(elements) for j, e in enumerate(row)}
    if truth is not None:
        return read_model_json(truth)
    return None


# ------------------------------------------------------------------------------ comparison
def crossover(model) -> float | None:
    """w_c of eq. 36 for ``model`` (its phase crossover), None when its lag never reaches 180 deg."""
    try:
        return phase_crossover(model)
    except ValueError:
        return None


def compare(candidates: dict, truth: dict) -> dict:
    r"""
    The paper's comparison (Table 2): e_f and the static-gain error per element.

    Parameters
    ----------
    candidates : dict
        Method name -> {element -> model}.
    truth : dict
        Element -> true model.

    Returns
    -------
    dict
        ``{'w_c': {g: w}, 'e_f': {method: {g: %}}, 'static_gain_error': {method: {g: %}}}``:
        :math:`e_f = \max_{\omega \le \omega_c} |\hat G - G| / |G| \cdot 100` (eq. 36) with
        :math:`\omega_c` the phase crossover of the true element (this project's definition,
        ``paper-method.md`` fact 8), and :math:`|\hat G(0) - G(0)| / |G(0)| \cdot 100`.

    """
    w_c = {g: crossover(truth[g]) for g in ELEMENTS}
    e_f, gain = {}, {}
    for method, models in candidates.items():
        e_f[method] = {g: (frequency_error(models[g], truth[g], w_c[g]) if w_c[g] is not None else math.nan)
                       for g in ELEMENTS}
        gain[method] = {g: static_gain_error(models[g], truth[g]) for g in ELEMENTS}
    return {'w_c': w_c, 'e_f': e_f, 'static_gain_error': gain}


# ------------------------------------------------------------------------------ progress
class ProgressLine:
    """
    ``identify(..., progress=ProgressLine(sys.stderr))``: the stage and a bar on one line.

    On a terminal (``live``) the line is redrawn in place and cleared at the end; otherwise each
    stage is one line, so a log shows them in order.
    """

    WIDTH = 24

    def __init__(self, stream: TextIO, live: bool | None = None) -> None:
        self.stream = stream
        self.live = stream.isatty() if live is None else live
        self.started = time.perf_counter()
        self._shown = 0

    def __call__(self, stage: str, fraction: float) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        elapsed = time.perf_counter() - self.started
        if self.live:
            done = int(round(self.WIDTH * fraction))
            bar = '#' * done + '.' * (self.WIDTH - done)
            text = f'fracid: [{bar}] {100 * fraction:3.0f} % {stage} ({elapsed:.1f} s)'
            self.stream.write('\r' + text.ljust(self._shown))
            self._shown = len(text)
        else:
            self.stream.write(f'fracid: {100 * fraction:3.0f} % {stage} ({elapsed:.1f} s)\n')
        self.stream.flush()

    def close(self) -> None:
        """Clear the live line (a log keeps its lines)."""
        if self.live and self._shown:
            self.stream.write('\r' + ' ' * self._shown + '\r')
            self.stream.flush()
            self._shown = 0
