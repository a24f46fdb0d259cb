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
import time
from typing import TextIO

from fracid_ros import bag_io
from fracid_ros.core.errors import FracidError
from fracid_ros.core.errors import InvalidModelError
from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.metrics import frequency_error
from fracid_ros.core.metrics import phase_crossover
from fracid_ros.core.metrics import static_gain_error
from fracid_ros.core.models import FractionalModel
from fracid_ros.core.record import Record
from fracid_ros.core.record import read_csv
import numpy as np

__all__ = ['BAG_SUFFIXES', 'Data', 'ELEMENTS', 'ProgressLine', 'PLANTS', 'compare', 'load_data',
           'model_json_problems', 'read_model_json', 'truth_models']

ELEMENTS = ('g11', 'g12', 'g21', 'g22')
#: Files read as bags (anything else that is not a directory is read as CSV).
BAG_SUFFIXES = ('.mcap', '.db3')
#: Built-in plants with a known truth (``trms_sim.linear``).
PLANTS = ('G1', 'G2', 'F1')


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

    @property
    def sample_time(self) -> float:
        """Sample period, s."""
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))

    def describe(self) -> str:
        """One line: samples, sample time, span, t0 and, for a bag, the topics read."""
        text = (f'{self.path}: {len(self.t)} samples at {self.sample_time:g} s from {self.t[0]:g} s '
                f'to {self.t[-1]:g} s, ')
        text += f't0 = {self.t0:g} s' if self.t0 is not None else 'no relay switch'
        if self.topics:
            text += ' (' + ', '.join(self.topics[r] for r in bag_io.TOPICS if r in self.topics) + ')'
        return text


def is_bag(path: Path) -> bool:
    """True for a directory or a file with a bag's suffix; the rest is read as CSV."""
    return path.is_dir() or path.suffix.lower() in BAG_SUFFIXES


def load_data(path: str | Path, *, namespace: str | None = None, topics: dict | None = None,
              t0: float | None = None, need_relay: bool = True) -> Data:
    """
    Read a record from a bag (directory or bare ``.mcap``) or a CSV.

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

    Raises
    ------
    InvalidRecordError
        The path does not exist, the file is no bag or CSV, the bag lacks topics, holds them
        twice or with the wrong type, is truncated or corrupt, there is no relay switch (with
        ``need_relay``), too few samples, or what :meth:`Record.from_arrays` refuses.

    """
    path = Path(path)
    if not path.exists():
        raise InvalidRecordError(f'{path}: no such file or directory; expected a rosbag2 directory, '
                                 'an .mcap file or a CSV')
    if is_bag(path):
        return _load_bag(path, namespace, topics, t0, need_relay)
    if namespace is not None or topics:
        raise InvalidRecordError(f'{path} is read as a CSV: the namespace and topic names apply to '
                                 'bags only (a directory, or a file ending in .mcap)')
    data, relay = read_csv(path)
    if not need_relay and t0 is None and (relay is None or not np.any(relay > 0.5)):
        t, u, y = _checked(path, data)
        return Data(path, 'csv', t, u, y, None, None)
    if relay is None and t0 is None:
        raise InvalidRecordError(f'{path} has no relay column; give the relay switch time t0 (--t0)')
    record = _as_record(path, lambda: Record.from_arrays(*data.T, relay=relay, t0=t0))
    return Data(path, 'csv', record.t, record.u, record.y, record.t0, record)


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
    record = _as_record(path, lambda: Record.from_arrays(*data.T, t0=t_last))
    return record.t, record.u, record.y


def _load_bag(path: Path, namespace, topics, t0, need_relay) -> Data:
    read = bag_io.bag_topics(path, namespace, topics, need_status=need_relay and t0 is None)
    if need_relay or t0 is not None:
        record = bag_io.read_record(path, namespace, topics=topics, t0=t0)
        return Data(path, 'bag', record.t, record.u, record.y, record.t0, record, read)
    samples, found_t0 = bag_io.read_signals(path, namespace, topics=topics)
    if found_t0 is not None:
        record = bag_io.record_from_samples(samples, found_t0, what=str(path))
        return Data(path, 'bag', record.t, record.u, record.y, record.t0, record, read)
    if len(samples) < 2:
        bag_io.record_from_samples(samples, 0.0, what=str(path))     # raises: too few samples
    data = np.column_stack([samples.t, samples.u, samples.y])
    t, u, y = _checked(path, data)
    return Data(path, 'bag', t, u, y, None, None, read)


# ------------------------------------------------------------------------------ model files
def _numbers(value) -> bool:
    return isinstance(value, list) and len(value) > 0 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)


def _number(value, allow_null: bool = False) -> bool:
    if value is None:
        return allow_null
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def model_json_problems(data) -> list:
    """
    Return what in ``data`` does not follow the model JSON of ``docs/interfaces.md`` (empty: valid).

    Required: ``g11``, ``g12``, ``g21``, ``g22``, each with ``num_coefficients``,
    ``num_orders``, ``den_coefficients``, ``den_orders`` (non-empty lists of numbers) and
    ``delay`` (a number).  When present, ``fit`` maps ``y1``/``y2`` to ``cost`` and ``e_t``
    (numbers or null), ``samples`` is an integer, ``sample_time`` a number, ``structure`` a
    string and ``warnings`` a list of strings.
    """
    if not isinstance(data, dict):
        return [f'the file holds a JSON {type(data).__name__}; expected an object with g11, g12, g21, g22']
    problems = []
    for g in ELEMENTS:
        element = data.get(g)
        if not isinstance(element, dict):
            problems.append(f'{g} is missing' if element is None else f'{g} is not an object')
            continue
        for key in ('num_coefficients', 'num_orders', 'den_coefficients', 'den_orders'):
            if key not in element:
                problems.append(f'{g}.{key} is missing')
            elif not _numbers(element[key]):
                problems.append(f'{g}.{key} is {element[key]!r:.40}; expected a list of numbers')
        if 'delay' not in element:
            problems.append(f'{g}.delay is missing')
        elif not _number(element['delay']):
            problems.append(f'{g}.delay is {element["delay"]!r:.40}; expected a number')
    fit = data.get('fit')
    if fit is not None:
        if not isinstance(fit, dict):
            problems.append('fit is not an object')
        else:
            for out, values in fit.items():
                if not isinstance(values, dict) or not all(
                        _number(values.get(k), allow_null=True) for k in ('cost', 'e_t')):
                    problems.append(f'fit.{out} must hold the numbers cost and e_t')
    if 'samples' in data and (not isinstance(data['samples'], int) or isinstance(data['samples'], bool)):
        problems.append(f'samples is {data["samples"]!r:.40}; expected an integer')
    if 'sample_time' in data and not _number(data['sample_time']):
        problems.append(f'sample_time is {data["sample_time"]!r:.40}; expected a number')
    if 'structure' in data and not isinstance(data['structure'], str):
        problems.append(f'structure is {data["structure"]!r:.40}; expected a string')
    if 'warnings' in data and not (isinstance(data['warnings'], list)
                                   and all(isinstance(w, str) for w in data['warnings'])):
        problems.append('warnings must be a list of strings')
    return problems


def read_model_json(path: str | Path) -> dict:
    """
    Read the four models of a model JSON (``fracid identify --json``, ``docs/interfaces.md``).

    :raises ModelFileError: the file is missing, is not JSON, does not follow the schema
        (:func:`model_json_problems`, the first problems named), or holds an invalid model.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ModelFileError(f'{path}: no such model file; expected the JSON that fracid identify '
                             '--json writes') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f'cannot read the model file {path}: {exc}') from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f'{path} is not JSON ({exc.msg} at line {exc.lineno}, column '
                             f'{exc.colno}); expected a model JSON') from None
    problems = model_json_problems(data)
    if problems:
        more = f' (and {len(problems) - 3} more)' if len(problems) > 3 else ''
        raise ModelFileError(f'{path} is not a model JSON: {"; ".join(problems[:3])}{more}')
    models = {}
    for g in ELEMENTS:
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
