"""
The package's executables, and the one way each of them runs its node.

Light on purpose (no rclpy, numpy or node module at import): the console script imports this
module, and :func:`run` takes SIGINT and SIGTERM over before the node's module and rclpy are
imported, so a Ctrl-C at any moment from then on ends the process the same way, with status 0.

Why not rclpy's own signal handling (the ros2/demos idiom): rclpy's handler shuts the context
down inside the signal and Python then raises KeyboardInterrupt wherever the main thread is.  A
callback that is publishing, or the executor between two rcl calls, then fails on the dead
context (RCLError, TypeError, InvalidHandle, ExternalShutdownException in odd places), or
``destroy_node`` is cut short, and the process exits 1 with a traceback, or without closing
what it had open.  Here the signal only sets a flag: the executor finishes the callback it is
in, the loop sees the flag within :data:`POLL_PERIOD`, the node is destroyed while the context
is still valid, then the context is shut down.  While the node's module and rclpy are still
being imported (seconds on a loaded machine) nothing is open yet, so a signal then cuts the
imports short.  A second signal raises KeyboardInterrupt, to get out of a shutdown that hangs
(status 130).  SIGUSR1 writes every thread's Python stack to stderr and the process goes on
(:mod:`faulthandler`): what a process that does not end is doing, before it is killed.

The executor: ``--executor single`` (rclpy's SingleThreadedExecutor, the default) or
``--executor events`` (``rclpy.experimental.EventsExecutor``, C++: less Python per message),
before ``--ros-args``.  In these wheels the EventsExecutor runs trms_sim and relay_pid; it does
not support guard conditions (the identifier's and the tuner's hand-back of a fit) nor raw
subscriptions with message info (the recorder's, which keep the serialized messages and their
reception stamps), so those three take ``single`` only.

Fast DDS: unless the environment names a profile file (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
``FASTDDS_DEFAULT_PROFILES_FILE``), the executables give Fast DDS one whose reliable writers
send a heartbeat every :data:`HEARTBEAT_PERIOD_NS` instead of every 3 s (:func:`use_fastdds_profile`).
A reader learns that it missed a sample from the next heartbeat, so on a link that loses packets
every lost state or command stalled a lockstep loop for up to 3 s (measured across a link in
user space that lost 0.5 % of the frames: relay_pid's 2 s watchdog tripped again and again, and
its safe commands disturbed the loops).  In the same profile every participant announces itself
every :data:`ANNOUNCEMENT_PERIOD_NS` instead of every 3 s.  A participant that starts late (the
demo's simulator, started last) often learns of those already running only from their next
announcement: measured on one host with four participants running, a fifth had matched all four
within 0.45 s in 5 of 8 starts, and only after 1.3-3.1 s in the other 3; with announcements
every 0.25 s, within 0.6 s in 10 of 10.

The same file is in each package (trms_sim, relay_pid, fracid_ros are installed separately);
only the entry functions at the end differ.
"""

import faulthandler
import hashlib
import importlib
import os
import signal
import sys
import tempfile
import threading

__all__ = ['relay_pid',  # the entry points (the rest is the same in each copy)
           'ANNOUNCEMENT_PERIOD_NS', 'DEFAULT_EXECUTOR', 'EXECUTORS', 'HEARTBEAT_PERIOD_NS', 'POLL_PERIOD',
           'executor_choice', 'fastdds_profile', 'run', 'use_fastdds_profile']

#: s: the longest the executor waits before the loop looks at the stop flag again
POLL_PERIOD = 0.1
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: the executors ``--executor`` chooses from
EXECUTORS = ('single', 'events')
DEFAULT_EXECUTOR = 'single'
#: ns between two heartbeats of a reliable writer (Fast DDS's default is 3 s)
HEARTBEAT_PERIOD_NS = 50_000_000
#: ns between two announcements of a participant (Fast DDS's default is 3 s)
ANNOUNCEMENT_PERIOD_NS = 250_000_000


def fastdds_profile(heartbeat_ns=HEARTBEAT_PERIOD_NS):
    """
    The Fast DDS profile (XML): reliable writers send a heartbeat every ``heartbeat_ns``.

    Participants announce themselves every :data:`ANNOUNCEMENT_PERIOD_NS`.
    """
    announce = ANNOUNCEMENT_PERIOD_NS
    return f'''<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="fracid_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>{announce // 1_000_000_000}</sec>
              <nanosec>{announce % 1_000_000_000}</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="fracid_reliable_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>{int(heartbeat_ns) // 1_000_000_000}</sec>
          <nanosec>{int(heartbeat_ns) % 1_000_000_000}</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
'''


_PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


class _Interrupted(BaseException):
    """A signal during the imports (BaseException: no ``except Exception`` in them stops it)."""


class _StopRequest:
    """SIGINT and SIGTERM set :attr:`signal`; a second one raises KeyboardInterrupt."""

    def __init__(self):
        self.signal = None
        self.importing = True   # until the node's module and rclpy are in
        self._previous = {}

    def __enter__(self):
        # Python handlers can only be set from the main thread; elsewhere (a test calling main()
        # in a thread) the process keeps its handlers.
        if threading.current_thread() is threading.main_thread():
            for signum in _SIGNALS:
                self._previous[signum] = signal.signal(signum, self._on_signal)
        return self

    def __exit__(self, *exc):
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _on_signal(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum
        if self.importing:
            raise _Interrupted


def _fail(name, error):
    print(f'{name}: error: ' + ' '.join(str(error).split()), file=sys.stderr)
    return 1


def use_fastdds_profile(environ=os.environ, directory=None, heartbeat_ns=HEARTBEAT_PERIOD_NS):
    """
    Point Fast DDS at :func:`fastdds_profile` unless ``environ`` names a profile file; return its path.

    The file is written once into ``directory`` (the temporary directory by default) under a
    name that holds its content's hash, by a rename, so processes starting together never read
    half a file.  Returns None when the environment had a profile of its own (kept as it is).
    """
    if any(environ.get(name) for name in _PROFILE_VARIABLES):
        return None
    profile = fastdds_profile(heartbeat_ns)
    digest = hashlib.sha256(profile.encode()).hexdigest()[:12]
    path = os.path.join(directory or tempfile.gettempdir(), f'fracid-fastdds-{digest}.xml')
    if not os.path.exists(path):
        partial = f'{path}.{os.getpid()}'
        with open(partial, 'w', encoding='utf-8') as out:
            out.write(profile)
        os.replace(partial, path)
    for name in _PROFILE_VARIABLES:
        environ[name] = path
    return path


def executor_choice(argv, executors=EXECUTORS):
    """
    ``argv`` without the ``--executor`` option (before ``--ros-args``), and the executor named.

    :raises ValueError: an executor not in ``executors``, or the option without a value.
    """
    argv = list(argv)
    end = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    choice = DEFAULT_EXECUTOR
    rest = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if i < end and (arg == '--executor' or arg.startswith('--executor=')):
            if '=' in arg:
                choice = arg.split('=', 1)[1]
            elif i + 1 < end:
                choice = argv[i + 1]
                i += 1
            else:
                raise ValueError('--executor needs a value: ' + ' or '.join(executors))
        else:
            rest.append(arg)
        i += 1
    if choice not in executors:
        raise ValueError(f'--executor {choice}: expected ' + ' or '.join(executors))
    return rest, choice


def _node_class(node):
    if isinstance(node, str):
        module, _, attr = node.partition(':')
        return getattr(importlib.import_module(module), attr)
    return node


def run(node, name, args=None, executors=EXECUTORS):
    """
    Run a node until SIGINT, SIGTERM or an external shutdown; return the exit status.

    :param node: the node class (called without arguments; it reads its parameters), or
        ``'module:Class'`` to import once the signals are taken over.
    :param name: the executable's name, for the one-line error message.
    :param args: command-line arguments for ``rclpy.init`` (None: ``sys.argv``), with
        ``--executor single|events`` before ``--ros-args`` if wanted.
    :param executors: the executors this node can run on.
    :returns: 0 after a signal or an external shutdown; 1 when rcl cannot start (an unreadable
        ``--params-file``) or the node refuses its parameters (ValueError, ParameterException),
        with ``<name>: error: <reason>`` on stderr; 130 after a second signal.
    """
    if hasattr(signal, 'SIGUSR1') and threading.current_thread() is threading.main_thread():
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    with _StopRequest() as stop:
        try:
            return _run(stop, node, name, args, executors)
        except _Interrupted:
            return 0
        except KeyboardInterrupt:
            print(f'{name}: interrupted again: exiting without a clean shutdown', file=sys.stderr)
            return 130
        except ImportError:
            # The signal's _Interrupted raised inside an extension module's initialisation comes
            # out as that module's ImportError ("initialization failed": scipy's HiGHS wrapper,
            # measured under a SIGINT at a random moment of the recorder's start): the start was
            # cut short by the signal, as asked.
            if stop.importing and stop.signal is not None:
                return 0
            raise


def _run(stop, node, name, args, executors):
    try:
        args, executor_name = executor_choice(sys.argv if args is None else args, executors)
    except ValueError as error:
        return _fail(name, error)
    node_class = _node_class(node)
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop.importing = False
    if stop.signal is not None:
        return 0
    # Discovery stays on this host unless the user widens it (ROS_AUTOMATIC_DISCOVERY_RANGE=
    # SUBNET, or ROS_STATIC_PEERS): anyone on the DDS domain can call the nodes' services and
    # set their parameters, and these wheels have no DDS security.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        use_fastdds_profile()
    except OSError as error:        # a read-only temporary directory: Fast DDS's defaults
        print(f'{name}: the Fast DDS profile could not be written ({error}); using its defaults',
              file=sys.stderr)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as error:   # rcl's RCLError, e.g. an unreadable --params-file
        return _fail(name, error)
    instance = executor = None
    try:
        try:
            instance = node_class()
        except (ValueError, ParameterException) as error:
            return _fail(name, error)
        if executor_name == 'events':
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(instance)
        while stop.signal is None and rclpy.ok():
            executor.spin_once(timeout_sec=POLL_PERIOD)
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if instance is not None:
            instance.destroy_node()
        rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------ entry points
def relay_pid(args=None):
    """``relay_pid``: the controller node (:mod:`relay_pid.relay_pid_node`)."""
    return run('relay_pid.relay_pid_node:RelayPidNode', 'relay_pid', args)
