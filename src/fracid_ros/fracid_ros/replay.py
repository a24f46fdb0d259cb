"""
``fracid replay BAG``: publish a recorded bag again, so that live nodes process it as a live run.

Every topic of the bag is published on its recorded name (``--namespace NS`` puts each under
``NS`` instead: ``/trms/state`` -> ``NS/state``), with its recorded type (the rclpy message class
of the bag's type name) and the raw CDR bytes as recorded.  The publishers offer the recorded QoS:
a topic recorded as transient local (``experiment_status``) is latched again (depth 1), the
others are reliable or best effort as recorded, with a deep history so that a reader that
matches late still gets every message.  ``/clock`` carries the stamp of each ``state`` just
before it (as the simulator does in lockstep), so nodes with ``use_sim_time`` follow the
recording.

Order and pace: messages go out in the order :func:`fracid_ros.bag_io.read_record` pairs them
(publish time, ties by log time), so a live recorder pairs each command with the same state as
the bag's record does; a command that the recorder received before its state is not sent before
it.  They are spaced as their log times (``--rate 1``, the recorded pace), ``--rate R`` times
faster, or with ``--rate 0`` back to back, each one once every matched reader has acknowledged
the previous one (the command then runs its writers with 1 ms heartbeats, unless
``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE`` names the user's own
profile: a reader in another process acknowledges when a heartbeat asks, every 3 s by
default).  An acknowledgement means the message is in the reader's queue, not that its node
took it: a node slower than the replay needs a queue deeper than the bag's messages on that
topic (the recorder: ``queue_depth``), or it loses the oldest (DDS discovery does not tell the
replay a reader's depth).  Latched messages before the first other one (the status in force
when the recording began, possibly logged long before) go out at once.  The replay first waits
up to ``--wait`` seconds for a subscriber on each topic (and a little more, so that the readers
match the publishers too).

The recorder records the replay like a live run (it starts at the ``running`` status); it then
calls ``stop_experiment``, which nobody serves during a replay: it says so in its log after a few
seconds and carries on (or run it with ``stop_when_done:=false``).

Exit status: 0 when everything was published; 2 for a bag that cannot be read or has no
topic with a known type; 130 on Ctrl-C.
"""

import argparse
import importlib
import sys
import time

from fracid_ros import bag_io
from fracid_ros.core.errors import InvalidRecordError

__all__ = ['add_arguments', 'main', 'message_class', 'remap', 'replay_bag', 'run']

DISCOVERY_SLACK = 0.5   # s after the publishers match, for the readers to match them too
ACK_TIMEOUT = 5.0       # s to wait for the readers' acknowledgements (--rate 0, and at the end)
STREAM_DEPTH = 1000     # history of the non-latched publishers (a late reader gets it all)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``replay`` options to ``parser``."""
    parser.add_argument('bag', help='rosbag2 directory (metadata.yaml + .mcap) or .mcap file')
    parser.add_argument('--namespace', metavar='NS', default=None,
                        help='publish every topic under NS (/trms/state -> NS/state); default: '
                        'the recorded names')
    parser.add_argument('--rate', metavar='R', type=_rate, default=1.0,
                        help='R times the recorded pace (log-time spacing); 0 = back to back, '
                        'as fast as the readers acknowledge (default 1)')
    parser.add_argument('--wait', metavar='S', type=float, default=10.0,
                        help='seconds to wait for a subscriber on each topic before the first '
                        'message (default 10)')
    parser.add_argument('--no-clock', action='store_true',
                        help='do not publish /clock from the state stamps')


def _rate(text):
    value = float(text)
    if not value >= 0.0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'the rate must be finite and >= 0; got {text}')
    return value


def message_class(msgtype: str):
    """
    Return the rclpy message class of a type name such as ``'sensor_msgs/msg/JointState'``.

    :raises ValueError: not a ``package/msg/Name`` name, or no such message installed.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'{msgtype!r} is not a message type name (package/msg/Name)')
    package, kind, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'no message type {msgtype} is installed ({exc})') from exc


def remap(topic: str, namespace: str | None) -> str:
    """``topic`` under ``namespace`` (its last name part), or unchanged when it is None."""
    if namespace is None:
        return topic
    base = topic.rpartition('/')[2]
    ns = '/' + namespace.strip('/')
    return f'/{base}' if ns == '/' else f'{ns}/{base}'


def _qos(topic: bag_io.BagTopic):
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import HistoryPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if topic.latched else max(topic.depth, STREAM_DEPTH),
        reliability=ReliabilityPolicy.RELIABLE if topic.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE)


def replay_bag(node, topics, messages, *, namespace=None, rate=1.0, clock=True, wait=10.0,
               log=None) -> dict:
    """
    Publish ``messages`` of a bag from ``node`` (which needs no spinning).

    :param topics: name -> :class:`~fracid_ros.bag_io.BagTopic`, and
    :param messages: ``(topic, log time, publish time, raw)`` in order, as
        :func:`fracid_ros.bag_io.read_messages` gives them.
    :param namespace: see :func:`remap`.
    :param rate: R times the recorded pace; 0 = back to back, each after the acknowledgements.
    :param clock: also publish ``/clock`` from the ``state`` stamps.
    :param wait: seconds to wait for a subscriber on each topic.
    :param log: ``log(text)`` for what the replay has to say (default: the node's logger).
    :returns: messages published, by published topic name.
    :raises ValueError: no topic of the bag has a known message type.
    """
    from builtin_interfaces.msg import Time
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    say = log or node.get_logger().info
    publishers, states = {}, {}
    for name, topic in topics.items():
        try:
            kind = message_class(topic.msgtype)
        except ValueError as exc:
            say(f'{name} is not replayed: {exc}')
            continue
        publishers[name] = node.create_publisher(kind, remap(name, namespace), _qos(topic))
        if name.rpartition('/')[2] == bag_io.STATE:
            states[name] = kind
    if not publishers:
        raise ValueError('no topic of the bag has an installed message type')
    clock_pub = (node.create_publisher(Clock, '/clock', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE)) if clock and states else None)

    end = time.monotonic() + wait
    while time.monotonic() < end and any(p.get_subscription_count() == 0
                                         for p in publishers.values()):
        time.sleep(0.01)
    alone = sorted(p.topic_name for p in publishers.values() if p.get_subscription_count() == 0)
    if alone:
        say(f'no subscriber after {wait:g} s on {", ".join(alone)}: replaying anyway')
    time.sleep(DISCOVERY_SLACK)

    acked = Duration(seconds=ACK_TIMEOUT)
    counts = dict.fromkeys((p.topic_name for p in publishers.values()), 0)
    start = first_log = None
    last_stamp = None
    clock_msg = Clock(clock=Time())
    for name, log_ns, _, raw in messages:
        publisher = publishers.get(name)
        if publisher is None:
            continue
        if first_log is None and not topics[name].latched:
            first_log, start = log_ns, time.monotonic()
        if first_log is not None and rate > 0.0:
            delay = start + (log_ns - first_log) * 1e-9 / rate - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
        if clock_pub is not None and name in states:
            stamp = deserialize_message(raw, states[name]).header.stamp
            if last_stamp is None or (stamp.sec, stamp.nanosec) > last_stamp:
                last_stamp = (stamp.sec, stamp.nanosec)
                clock_msg.clock = stamp
                clock_pub.publish(clock_msg)
        publisher.publish(raw)
        counts[publisher.topic_name] += 1
        if rate == 0.0:
            publisher.wait_for_all_acked(acked)
    # Keep the publishers until the readers have it all (the latched status stays with them).
    for publisher in publishers.values():
        publisher.wait_for_all_acked(acked)
    return counts


#: Heartbeat period (ns) of the replay's writers at ``--rate 0``: a reader in another process
#: acknowledges a message when the writer's heartbeat asks (every 3 s by default), and the
#: replay waits for each acknowledgement; 1 ms heartbeats make that wait about a millisecond.
REPLAY_HEARTBEAT_NS = 1_000_000


def run(args) -> int:
    """Replay ``args.bag`` (the options of :func:`add_arguments`); return the exit status."""
    try:
        topics, messages = bag_io.read_messages(args.bag)
    except InvalidRecordError as exc:
        print(f'fracid: error: {exc}', file=sys.stderr)
        return 2
    if args.rate == 0.0:
        from fracid_ros.executables import use_fastdds_profile
        use_fastdds_profile(heartbeat_ns=REPLAY_HEARTBEAT_NS)     # unless the user names a profile
    import os
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # as the nodes do
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # rclpy's own handler would shut the context down under a publish; Ctrl-C is a plain
    # KeyboardInterrupt here (no executor runs: the replay only publishes).
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node('replay')
        started = time.monotonic()
        counts = replay_bag(node, topics, messages, namespace=args.namespace, rate=args.rate,
                            clock=not args.no_clock, wait=args.wait,
                            log=lambda text: print(f'# {text}', file=sys.stderr))
        print(f'# {args.bag}: {sum(counts.values())} messages on {len(counts)} topics in '
              f'{time.monotonic() - started:.2f} s ('
              + ', '.join(f'{n} {t}' for t, n in counts.items()) + ')', file=sys.stderr)
        return 0
    except ValueError as exc:
        print(f'fracid: error: {args.bag}: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    """``python -m fracid_ros.replay BAG [options]``."""
    parser = argparse.ArgumentParser(prog='fracid replay',
                                     description=__doc__.strip().split('\n\n')[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
