"""
The graph's samples as the recorder and the bag reader see them: message checks and pairing.

The three topics (``state``, ``command``, ``experiment_status``) are described in
:mod:`fracid_ros.bag_io` and ``docs/interfaces.md``.  A command has no stamp: it belongs to the
latest state published before it, one command per state.

Each message has two times: when its reader received it (the recorder's clock) and when its
publisher sent it (DDS's source timestamp).  States and commands are paired in publish-time
order, ties broken by receive time (:func:`pairing_order`); see :mod:`fracid_ros.bag_io` for
why, and for the clocks across hosts.

No rclpy and no rosbags here: the checks (:func:`state_sample`, :func:`command_sample`,
:func:`relay_status`) take any object with the message's fields, so the recorder node applies
them to rclpy messages and :func:`fracid_ros.bag_io.read_record` to rosbags' ones, and the two
cannot disagree.
"""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Mapping
from dataclasses import dataclass
import math
import warnings

from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.record import MIN_SAMPLES
from fracid_ros.core.record import Record
from fracid_ros.core.record import relay_pairing_shift
from fracid_ros.core.stamps import bridge_gaps
from fracid_ros.core.stamps import Bridging
import numpy as np

__all__ = ['BadMessageError', 'COMMAND', 'MSGTYPES', 'NoRelaySwitchError', 'PAIRING_CLOCKS',
           'PAIRING_LOSS_LIMIT', 'STATE', 'STATUS', 'STATUS_NAME', 'Samples', 'TOPICS', 'bridged',
           'checked_record', 'command_sample', 'pair_samples', 'pairing_key', 'pairing_order',
           'record_from_samples', 'relay_status', 'state_sample', 'status_time']

STATE = 'state'
COMMAND = 'command'
STATUS = 'experiment_status'
#: The topics of a bag, by their name relative to the rig's namespace.
TOPICS = (STATE, COMMAND, STATUS)
MSGTYPES = {
    STATE: 'sensor_msgs/msg/JointState',
    COMMAND: 'std_msgs/msg/Float64MultiArray',
    STATUS: 'diagnostic_msgs/msg/DiagnosticArray',
}
STATUS_NAME = 'relay_experiment'


class BadMessageError(InvalidRecordError):
    """A state or command that cannot be a sample (wrong length, non-finite values)."""


class NoRelaySwitchError(InvalidRecordError):
    """
    The bag holds samples but no status gives the relay switch time t0.

    ``samples`` holds the paired samples, for uses that need no t0 (verification runs).
    """

    def __init__(self, message: str, samples: 'Samples') -> None:
        super().__init__(message)
        self.samples = samples


# ------------------------------------------------------------------------------ messages
def _stamp_seconds(stamp) -> float:
    # The formula relay_pid uses for t0, so that t0 compares equal to the sample's stamp.
    return stamp.sec + stamp.nanosec * 1e-9


def state_sample(msg) -> tuple[float, float, float]:
    """
    Return ``(t, y1, y2)`` of a ``state`` message (t in s from ``header.stamp``).

    :raises BadMessageError: ``position`` does not hold two finite values.
    """
    pos = msg.position
    if len(pos) != 2:
        raise BadMessageError(f'a state has {len(pos)} positions; expected 2 ([y1, y2])')
    y1 = float(pos[0])
    y2 = float(pos[1])
    if not (math.isfinite(y1) and math.isfinite(y2)):
        raise BadMessageError(f'a state has non-finite positions [{y1}, {y2}]')
    return _stamp_seconds(msg.header.stamp), y1, y2


def command_sample(msg) -> tuple[float, float]:
    """
    Return ``(u1, u2)`` of a ``command`` message.

    :raises BadMessageError: ``data`` does not hold two finite values.
    """
    data = msg.data
    if len(data) != 2:
        raise BadMessageError(f'a command has {len(data)} values; expected 2 ([u1, u2])')
    u1 = float(data[0])
    u2 = float(data[1])
    if not (math.isfinite(u1) and math.isfinite(u2)):
        raise BadMessageError(f'a command has non-finite values [{u1}, {u2}]')
    return u1, u2


def relay_status(msg) -> tuple[str, dict[str, str]] | None:
    """Return ``(message, values)`` of the ``relay_experiment`` status; None if there is none."""
    for status in msg.status:
        if status.name == STATUS_NAME:
            return status.message, {kv.key: kv.value for kv in status.values}
    return None


def status_time(values: Mapping[str, str], key: str = 't0') -> float | None:
    """Return the finite time ``values[key]`` (s); None if it is missing, nan or not a number."""
    try:
        value = float(values[key])
    except (KeyError, TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


# ------------------------------------------------------------------------------ pairing
@dataclass(frozen=True)
class Samples:
    """
    States paired with their commands.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Stamps of the paired states, s.
    u, y : ndarray, shape (n, 2)
        The command answering each state, and the state's positions.
    unanswered : int
        States no command answered before the next state came (superseded: a re-published
        sample, or a state the controller dropped).
    extra : int
        Commands that found no unanswered state before them.
    pending : bool
        The last state has no command yet.
    leading : int
        States before the first command: the command topic came later than the state topic
        (its publisher matched the reader later, or it started later); not counted in
        ``unanswered``.

    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    unanswered: int = 0
    extra: int = 0
    pending: bool = False
    leading: int = 0

    def __len__(self) -> int:
        return len(self.t)

    def head(self, n: int) -> 'Samples':
        """Return the first ``n`` samples (the counts are kept)."""
        return Samples(self.t[:n], self.u[:n], self.y[:n], self.unanswered, self.extra,
                       self.pending, self.leading)


#: How messages are ordered for pairing: by publish time (ties by receive time), or by receive
#: time alone (see the module's docstring).
PAIRING_CLOCKS = ('publish', 'receive')


def pairing_key(publish_ns: int | None, receive_ns: int, clock: str = 'publish') -> tuple[int, int]:
    """
    Return the sort key of a message for pairing: ``(publish, receive)`` or ``(receive, receive)``.

    :param publish_ns: the publish time (ns; DDS source timestamp, MCAP ``publish_time``), None
        or 0 when unknown (then the receive time stands in).
    :param receive_ns: the receive time (ns; MCAP ``log_time``).
    :param clock: ``'publish'`` or ``'receive'``.
    :raises ValueError: an unknown ``clock``.
    """
    if clock not in PAIRING_CLOCKS:
        raise ValueError(f"pairing clock must be one of {', '.join(PAIRING_CLOCKS)}; got {clock!r}")
    if clock == 'publish' and publish_ns:
        return int(publish_ns), int(receive_ns)
    return int(receive_ns), int(receive_ns)


def pairing_order(events: Iterable[tuple[int | None, int, str, object]],
                  clock: str = 'publish') -> list[tuple[str, object]]:
    """
    Sort ``(publish_ns, receive_ns, topic, value)`` events for :func:`pair_samples`.

    By :func:`pairing_key`; events with equal keys keep their order.  Returns ``(topic, value)``.
    """
    keyed = sorted(((pairing_key(p, r, clock), i, topic, value)
                    for i, (p, r, topic, value) in enumerate(events)))
    return [(topic, value) for _, _, topic, value in keyed]


def pair_samples(events: Iterable[tuple[str, object]]) -> Samples:
    """
    Pair each command with the latest state before it, one command per state.

    ``events`` are ``(topic, value)`` in pairing order (:func:`pairing_order`: publish time,
    ties by receive time): ``topic`` is ``'state'`` with the value of :func:`state_sample`, or
    ``'command'`` with that of :func:`command_sample`; a value of None (a bad message) and any
    other topic are skipped.  A state followed by another state before any command (e.g. a
    re-published sample) is superseded; a second command after a state (e.g. a watchdog's safe
    command) finds no state and is dropped.  The states before the first command are counted
    apart (``leading``): a reader matches each publisher on its own, so the command topic may
    start later than the state topic (measured: 186 states, 1 s of a lockstep run, when the
    controller's host discovered the recorder later than the simulator's did).
    """
    t: list[float] = []
    u: list[tuple[float, float]] = []
    y: list[tuple[float, float]] = []
    pending = None
    unanswered = 0
    extra = 0
    leading = 0
    for topic, value in events:
        if value is None:
            continue
        if topic == STATE:
            if pending is not None:
                if t:
                    unanswered += 1
                else:
                    leading += 1
            pending = value
        elif topic == COMMAND:
            if pending is None:
                extra += 1
                continue
            t.append(pending[0])
            y.append((pending[1], pending[2]))
            u.append(value)
            pending = None
    return Samples(np.array(t, dtype=float), np.array(u, dtype=float).reshape(-1, 2),
                   np.array(y, dtype=float).reshape(-1, 2), unanswered, extra,
                   pending is not None, leading)


def bridged(samples: Samples, *, what: str = 'the record') -> tuple[Samples, Bridging]:
    """
    The samples with their stamps cleaned and their gaps filled (:func:`fracid_ros.core.stamps.bridge_gaps`).

    Repeated stamps and samples stamped outside the stream are dropped, a new stream (the
    stamps began again) keeps only its own samples, and each gap of a few lost or bad samples
    is filled (inputs held, outputs linear).  Returns the samples and what was done.

    :raises InvalidRecordError: more samples missing than :func:`bridge_gaps` fills.
    """
    t, u, y, bridging = bridge_gaps(samples.t, samples.u, samples.y, what=what)
    return Samples(t, u, y, samples.unanswered, samples.extra, samples.pending, samples.leading), bridging


def record_from_samples(samples: Samples, t0: float, *, what: str = 'the record',
                        bridge: bool = True) -> Record:
    """
    Validate the paired samples as a :class:`Record` with the relay in from ``t0``.

    With ``bridge`` the samples first go through :func:`bridged`, and what it did is said in
    a ``UserWarning``.

    :raises InvalidRecordError: too few samples, too many lost, or what
        :meth:`Record.from_arrays` refuses (t0 outside the record, ...).
    """
    if bridge:
        samples, bridging = bridged(samples, what=what)
        if bridging:
            warnings.warn(f'{what}: {bridging.describe()}', stacklevel=2)
    n = len(samples)
    if n < MIN_SAMPLES:
        raise InvalidRecordError(
            f'{what} has {n} samples (a state with the command that answers it); at least '
            f'{MIN_SAMPLES} are needed')
    return Record.from_arrays(samples.t, samples.u[:, 0], samples.u[:, 1], samples.y[:, 0],
                              samples.y[:, 1], t0=t0)


#: Commands without a state or states without a command, as a fraction of the pairs, beyond
#: which the two topics do not pair one to one (another rate, a lossy link): refused.
PAIRING_LOSS_LIMIT = 0.05


def checked_record(samples: Samples, t0: float, *, what: str, clock: str) -> Record:
    """
    The record of paired samples, after checking the pairing: counts, then the relay switches.

    * Commands that found no state, or states that no command answered, beyond
      :data:`PAIRING_LOSS_LIMIT` of the pairs: the topics do not pair one to one (a state topic
      at another rate than the commands, or a pairing clock that puts commands before their
      states): refused, with the counts.  Fewer: a ``UserWarning`` with the counts.
    * The relay switches (:func:`fracid_ros.core.record.relay_pairing_shift`): when only a
      pairing one state off explains them all, every command is moved to the state it answered
      (a bag with log times only, whose commands were logged just before their states, pairs
      each command with the state before), with a ``UserWarning`` that says so.
    """
    n = len(samples)
    lost = max(samples.extra, samples.unanswered)
    if n and lost > PAIRING_LOSS_LIMIT * n:
        raise InvalidRecordError(
            f'{what}: commands and states do not pair one to one: {samples.extra} command(s) found no state '
            f'and {samples.unanswered} state(s) no command, against {n} pairs (pairing by {clock} time): the '
            f'state and command topics run at different rates, or their order is lost'
            + (' (log times only: commands logged before their states; record publish times)'
               if clock == 'receive' else ''))
    if lost:
        warnings.warn(f'{what}: {samples.extra} command(s) found no state and {samples.unanswered} state(s) '
                      f'no command ({n} pairs, pairing by {clock} time)', stacklevel=3)
    if samples.leading:
        warnings.warn(f'{what}: the first {samples.leading} state(s) came before the first command (the command '
                      'topic started later): the record starts at the first state with its command', stacklevel=3)
    try:
        record = record_from_samples(samples, t0, what=what)
    except InvalidRecordError as exc:
        if lost:
            raise InvalidRecordError(f'{exc} (the pairing left {samples.extra} command(s) without a state '
                                     f'and {samples.unanswered} state(s) without a command)') from None
        raise
    check = relay_pairing_shift(record)
    shift = check['shift']
    if shift in (-1, 1) and n > 2:
        # shift +1: row k holds the command that answered state k + 1 (commands logged early)
        if shift == 1:
            moved = Samples(samples.t[1:], samples.u[:-1], samples.y[1:], samples.unanswered, samples.extra,
                            samples.pending, samples.leading)
            how = 'each command sat beside the state before the one it answered (logged ahead of its state)'
        else:
            moved = Samples(samples.t[:-1], samples.u[1:], samples.y[:-1], samples.unanswered, samples.extra,
                            samples.pending, samples.leading)
            how = 'each command sat beside the state after the one it answered'
        record = record_from_samples(moved, t0, what=what)
        warnings.warn(
            f'{what}: re-paired by one sample: {how}; the relay switches show it ({check["switches"]} switches, '
            f'{100 * check["explained"][shift]:.0f} % explained so, {100 * check["explained"][0]:.0f} % as '
            f'paired by {clock} time)', stacklevel=3)
    return record
