"""
The four node executables end cleanly on SIGINT, whenever it comes.

Each executable takes SIGINT and SIGTERM over at the start of its entry module (``executables.py``
of its package), before rclpy and the node's module are imported.  The tests wait for that moment
(the process then catches SIGTERM, which Python alone does not: ``SigCgt`` in /proc), then send
SIGINT after a random delay: during the imports, ``rclpy.init``, the node's construction, the
spin, an experiment in full swing (the lockstep graph, a recording, a fit) or the shutdown of the
others.  Every process must exit with status 0, and a bag the recorder opened must be closed
(``metadata.yaml``) with every message it received.

``FRACID_SIGINT_ROUNDS`` sets the number of rounds (default 4; the graph test alternates
start-up and experiment rounds).
"""

import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import threading
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from fracid_ros import bag_io
import numpy as np
from processes import wait_or_kill
import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'
CONFIG = {'trms_sim': ROOT / 'src' / 'trms_sim' / 'config' / 'trms_sim_g1.yaml',
          'relay_pid': ROOT / 'src' / 'relay_pid' / 'config' / 'g1.yaml',
          'recorder': ROOT / 'src' / 'fracid_ros' / 'config' / 'recorder.yaml',
          'identifier': ROOT / 'src' / 'fracid_ros' / 'config' / 'identifier.yaml'}
PACKAGE = {'trms_sim': 'trms_sim', 'relay_pid': 'relay_pid', 'recorder': 'fracid_ros',
           'identifier': 'fracid_ros'}
ROUNDS = int(os.environ.get('FRACID_SIGINT_ROUNDS', '4'))
MAX_DELAY = 3.0         # s after the take-over (imports, init, spin) or the experiment's start
EXIT_TIMEOUT = 20.0     # s from SIGINT to the exit (the imports may still be running)
DISCOVERY_SLACK = 1.0   # s for the endpoints to match each other before the simulator starts
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def workspace_environment():
    """The environment ``. tools/env.sh`` gives (the venv, the colcon install, ROS settings)."""
    out = subprocess.run(['bash', '-c', '. tools/env.sh && env -0'], cwd=ROOT, check=True,
                         capture_output=True, timeout=30.0).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


@pytest.fixture(scope='module')
def environment():
    return workspace_environment()


def executable(name):
    path = INSTALL / PACKAGE[name] / 'lib' / PACKAGE[name] / name
    assert os.access(path, os.X_OK), f'{path}: not installed (run tools/setup)'
    return str(path)


def catches_sigterm(pid):
    """True once the process has its own SIGTERM handler (its entry module took over)."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('SigCgt:'):
                    return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    except OSError:
        pass
    return False


class Process:
    """An executable, its log, and the SIGINT sent to it at a chosen delay after take-over."""

    def __init__(self, name, args, env, log_dir):
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen([executable(name), *args], env=env, cwd=log_dir,
                                     stdout=self._log, stderr=subprocess.STDOUT)
        self.started = time.monotonic()
        self.ready_at = None
        self.signalled_at = None
        self.exited_at = None

    def wait_ready(self, timeout=30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.proc.poll() is None:
            if catches_sigterm(self.proc.pid):
                self.ready_at = time.monotonic()
                return True
            time.sleep(0.002)
        return False

    def interrupt(self):
        self.signalled_at = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=EXIT_TIMEOUT)
            self.exited_at = time.monotonic()
        except subprocess.TimeoutExpired:
            pass

    def finish(self):
        code = wait_or_kill(self.proc, 1.0 if self.signalled_at else EXIT_TIMEOUT)
        self._log.close()
        return code

    def exit_time(self):
        """Seconds from SIGINT to the exit."""
        return self.exited_at - self.signalled_at if self.exited_at else float('nan')

    def tail(self):
        return f'--- {self.name}:\n' + self.log_path.read_text()[-2000:]


def interrupt_after(process, delay, anchor=None):
    """
    In a thread: SIGINT ``delay`` seconds after the take-over (or after ``anchor`` is set, an
    Event), then wait for the exit.
    """
    def target():
        if process.wait_ready() and (anchor is None or anchor.wait(60.0)):
            time.sleep(delay)
        if process.proc.poll() is None:
            process.interrupt()
    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


class Starter(Node):
    """Starts the experiment once the simulator is past ``START_AT`` (the recorder has a window)."""

    START_AT = 50.0     # s of sim time

    def __init__(self, context, namespace):
        super().__init__('starter', context=context, namespace=namespace)
        self.client = self.create_client(Trigger, 'start_experiment')
        self.answers = []
        self.started = threading.Event()
        self.sim_time = -1.0
        self.create_subscription(JointState, 'state', self._on_state, RELIABLE)
        self.create_timer(0.05, self._try)
        self._pending = None

    def _on_state(self, msg):
        self.sim_time = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def _try(self):
        if (self._pending is None and not self.answers and self.sim_time >= self.START_AT
                and self.client.service_is_ready()):
            self._pending = self.client.call_async(Trigger.Request())
            self._pending.add_done_callback(self._done)

    def _done(self, future):
        self._pending = None
        try:
            answer = future.result()
        except Exception:   # noqa: B902 - relay_pid went away in the middle of the call
            return
        if answer.success:
            self.answers.append(answer)
            self.started.set()


def states_of(bag):
    """Stamps (s) of the states in a bag, in log-time order."""
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic.endswith('/state')]
        return [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
                for m in (reader.deserialize(raw, c.msgtype)
                          for c, _, raw in reader.messages(connections=conns))]


def assert_closed_and_whole(bags, h):
    """Every bag is closed, readable, and its states follow each other one sample apart."""
    for bag in bags:
        assert (bag / 'metadata.yaml').is_file(), f'{bag}: not closed'
        bag_io.bag_summary(bag)
        stamps = np.array(sorted(set(states_of(bag))))
        if len(stamps) > 1:
            steps = np.diff(stamps)
            assert np.allclose(steps, h, rtol=0, atol=1e-6), (bag, steps[~np.isclose(steps, h)])


def graph_is_up(node):
    """relay_pid, the recorder and the identifier are up, as ``node`` sees them."""
    return (node.count_subscribers('state') >= 3 and node.count_publishers('command') >= 1
            and node.count_subscribers('command') >= 1
            and node.count_subscribers('experiment_status') >= 1
            and node.count_subscribers('dataset') >= 1)


def test_sigint_at_random_moments_ends_each_executable_of_a_running_graph_with_status_0(
        ros_context, spin, wait, tmp_path, environment):
    # The G1 graph in lockstep, as in the separate-process graph test, but with the settle check
    # off and the experiment started at once.  Even rounds: each process gets its SIGINT within
    # MAX_DELAY of its take-over (mostly while it starts up, the others still importing); odd
    # rounds: within MAX_DELAY of the experiment's start (lockstep at full speed, the recorder
    # recording, the identifier fitting, the others going away).
    rng = random.Random(20251213)
    env = {**environment, 'ROS_DOMAIN_ID': str(ros_context.get_domain_id()),
           'PYTHONUNBUFFERED': '1', 'ROS_LOG_DIR': str(tmp_path / 'ros_log')}
    report = []
    for round_ in range(ROUNDS):
        namespace = f'/sigint_{uuid.uuid4().hex[:8]}'
        run_dir = tmp_path / f'round_{round_}'
        run_dir.mkdir()
        extra = {'relay_pid': ['-p', 'settle.check:=false'],
                 'recorder': ['-p', 'samples:=256', '-p', f'bag_directory:={run_dir / "bags"}'],
                 'identifier': ['-p', 'structure:=fo1'],
                 # relay_pid, the recorder and the starter
                 'trms_sim': ['-p', 'lockstep_subscribers:=3', '-p', 'lockstep_start_hold:=1.0']}
        starter = Starter(ros_context, namespace)
        processes = {}
        anchor = starter.started if round_ % 2 else None
        delays = {name: rng.uniform(0.0, MAX_DELAY) for name in CONFIG}
        threads = []
        with spin(ros_context, [starter]):
            for name in ('identifier', 'recorder', 'relay_pid', 'trms_sim'):
                if name == 'trms_sim' and anchor is not None:
                    # the simulator last, once the others are matched (as the graph test does):
                    # lockstep starts as soon as a controller is there
                    wait(lambda: graph_is_up(starter), 30.0)
                    time.sleep(DISCOVERY_SLACK)
                processes[name] = Process(
                    name, ['--ros-args', '-r', f'__ns:={namespace}', '--params-file',
                           str(CONFIG[name]), *extra[name]], env, run_dir)
                threads.append(interrupt_after(processes[name], delays[name], anchor))
            for thread in threads:
                thread.join(timeout=60.0)
            codes = {name: p.finish() for name, p in processes.items()}
        tails = '\n'.join(p.tail() for p in processes.values())
        assert codes == dict.fromkeys(processes, 0), f'round {round_}: {codes}\n{tails}'
        assert anchor is None or anchor.is_set(), f'round {round_}: no experiment\n{tails}'
        bags = sorted((run_dir / 'bags').glob('*')) if (run_dir / 'bags').exists() else []
        assert_closed_and_whole(bags, 0.25)
        report.append(', '.join(
            f'{n} at {p.ready_at - p.started:.2f}+{delays[n]:.2f} s, exit in '
            f'{p.exit_time():.2f} s' for n, p in processes.items()
            if p.ready_at is not None) + f'; {"after the start" if anchor else "from take-over"}'
            f', experiment started: {starter.started.is_set()}, bags {len(bags)}')
    print('\n' + '\n'.join(report))


class Rig(Node):
    """Publishes a G1-like stream of samples (state, then its command) from a thread."""

    H = 0.25

    def __init__(self, context, namespace):
        super().__init__('rig', context=context, namespace=namespace)
        self.state_pub = self.create_publisher(JointState, 'state', RELIABLE)
        self.command_pub = self.create_publisher(Float64MultiArray, 'command', RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticArray, 'experiment_status', LATCHED)
        self.sent = []          # (wall time, k) of each state published
        self._stop = threading.Event()
        self._thread = None

    def matched(self):
        return (self.state_pub.get_subscription_count() > 0
                and self.command_pub.get_subscription_count() > 0
                and self.status_pub.get_subscription_count() > 0)

    def status(self, message, t0):
        self.status_pub.publish(DiagnosticArray(status=[DiagnosticStatus(
            name='relay_experiment', message=message,
            values=[KeyValue(key='t0', value=repr(float(t0)))])]))

    def sample(self, k):
        t = k * self.H
        msg = JointState(name=['y1', 'y2'], position=[0.01 * k, -0.02 * k])
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = round((t - int(t)) * 1e9)
        self.state_pub.publish(msg)
        self.sent.append((time.monotonic(), k))
        self.command_pub.publish(Float64MultiArray(data=[float(k), -float(k)]))

    def start(self, period=0.005, t0_sample=200):
        # t0 a second after the first sample: discovery is not symmetric, so the recorder may
        # match the state publisher later than the rig sees its subscription, and the samples
        # before that are not delivered; the pre-window (2 s = 8 samples) must still be there.
        def loop():
            k = 0
            while not self._stop.is_set():
                self.sample(k)
                if k == t0_sample:
                    self.status('running', k * self.H)
                k += 1
                time.sleep(period)
        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def test_sigint_while_recording_closes_the_bag_with_every_message_received(
        ros_context, spin, wait, tmp_path, environment):
    rng = random.Random(1213)
    env = {**environment, 'ROS_DOMAIN_ID': str(ros_context.get_domain_id()),
           'PYTHONUNBUFFERED': '1', 'ROS_LOG_DIR': str(tmp_path / 'ros_log')}
    report = []
    for round_ in range(ROUNDS):
        namespace = f'/sigint_rec_{uuid.uuid4().hex[:8]}'
        bags = tmp_path / f'bags_{round_}'
        rig = Rig(ros_context, namespace)
        with spin(ros_context, [rig]):
            recorder = Process('recorder', [
                '--ros-args', '-r', f'__ns:={namespace}', '-p', 'samples:=1048576',
                '-p', 'pre_window:=2.0', '-p', f'bag_directory:={bags}'], env, tmp_path)
            try:
                assert wait(rig.matched, 30.0), recorder.tail()
                rig.start()
                assert wait(lambda: bags.exists() and any(bags.iterdir()), 10.0), \
                    recorder.tail()
                time.sleep(rng.uniform(0.0, 1.5))
                recorder.interrupt()
            finally:
                rig.stop()
            code = recorder.finish()
        assert code == 0, recorder.tail()
        (bag,) = list(bags.iterdir())
        assert_closed_and_whole([bag], Rig.H)
        stamps = states_of(bag)
        last = round(max(stamps) / Rig.H)
        # Everything the recorder received is in the bag: at least every state published
        # 0.5 s before the signal (DDS latency and reorder_delay = 0.1 s, with a loaded CPU).
        due = max((k for at, k in rig.sent if at < recorder.signalled_at - 0.5), default=-1)
        assert last >= due, (last, due)
        report.append(f'{len(stamps)} states to k = {last}, {due} due; exit in '
                      f'{recorder.exit_time():.2f} s')
    print('\n' + '\n'.join(report))


def test_a_recorder_killed_while_recording_leaves_a_bag_that_fracid_recover_rebuilds(
        ros_context, spin, wait, tmp_path, environment):
    # SIGKILL: no handler runs, the bag keeps what was pushed to the file (every flush_period).
    env = {**environment, 'ROS_DOMAIN_ID': str(ros_context.get_domain_id()),
           'PYTHONUNBUFFERED': '1', 'ROS_LOG_DIR': str(tmp_path / 'ros_log')}
    namespace = f'/killed_rec_{uuid.uuid4().hex[:8]}'
    bags = tmp_path / 'bags'
    rig = Rig(ros_context, namespace)
    with spin(ros_context, [rig]):
        recorder = Process('recorder', [
            '--ros-args', '-r', f'__ns:={namespace}', '-p', 'samples:=1048576',
            '-p', 'pre_window:=2.0', '-p', 'flush_period:=0.2', '-p', f'bag_directory:={bags}'],
            env, tmp_path)
        try:
            assert wait(rig.matched, 30.0), recorder.tail()
            rig.start()
            assert wait(lambda: bags.exists() and any(bags.iterdir()), 10.0), recorder.tail()
            time.sleep(1.5)
            killed_at = time.monotonic()
            recorder.proc.kill()
            recorder.proc.wait(timeout=10.0)
        finally:
            rig.stop()
    (bag,) = list(bags.iterdir())
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(bag_io.InvalidRecordError, match='fracid recover'):
        bag_io.read_record(bag)
    recovery = bag_io.recover_bag(bag)
    record = bag_io.read_record(recovery.path)
    # what the recorder had pushed: at least the states published up to a flush period and the
    # reorder delay before the kill (0.2 s + 0.1 s, with slack for a loaded machine)
    due = max(k for at, k in rig.sent if at < killed_at - 1.0)
    assert record.t[0] == 200 * Rig.H - 2.0 and round(record.t[-1] / Rig.H) >= due, \
        (record.t[[0, -1]], due, recovery.describe())
    assert np.allclose(np.diff(record.t), Rig.H)


def test_sigusr1_writes_the_stacks_of_a_running_executable_and_it_goes_on(
        ros_context, tmp_path, environment):
    # What the tests send a process that does not end before they kill it (processes.py).
    env = {**environment, 'PYTHONUNBUFFERED': '1', 'ROS_LOG_DIR': str(tmp_path / 'ros_log'),
           'ROS_DOMAIN_ID': str(ros_context.get_domain_id())}
    recorder = Process('recorder', ['--ros-args', '-r', f'__ns:=/usr1_{uuid.uuid4().hex[:8]}',
                                    '-p', f'bag_directory:={tmp_path / "bags"}'], env, tmp_path)
    try:
        assert recorder.wait_ready(), recorder.tail()
        _stacks_are_written_and_it_goes_on(recorder)
    finally:
        recorder.interrupt()
    assert recorder.finish() == 0, recorder.tail()


def _stacks_are_written_and_it_goes_on(recorder):
    def logged(text, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and text not in recorder.log_path.read_text():
            time.sleep(0.05)
        return text in recorder.log_path.read_text()
    assert logged('waiting for an experiment', 30.0), recorder.tail()     # the node is up and spinning
    recorder.proc.send_signal(signal.SIGUSR1)
    assert logged('in _run', 10.0), recorder.tail()
    assert recorder.proc.poll() is None, recorder.tail()
    log = recorder.log_path.read_text()
    assert 'most recent call first' in log and 'executables.py' in log, log


def test_the_executor_option_is_taken_before_ros_args_and_checked():
    from fracid_ros.executables import executor_choice
    assert executor_choice(['x', '--ros-args', '-p', 'a:=1']) == (['x', '--ros-args', '-p', 'a:=1'], 'single')
    assert executor_choice(['x', '--executor', 'events', '--ros-args', '-r', '__ns:=/a']) == \
        (['x', '--ros-args', '-r', '__ns:=/a'], 'events')
    assert executor_choice(['x', '--executor=single']) == (['x'], 'single')
    # after --ros-args it is not the option (rcl then refuses it as a ROS argument)
    assert executor_choice(['x', '--ros-args', '--executor', 'events'])[1] == 'single'
    with pytest.raises(ValueError, match='--executor threads: expected single or events'):
        executor_choice(['x', '--executor', 'threads'])
    with pytest.raises(ValueError, match='needs a value'):
        executor_choice(['x', '--executor'])
    with pytest.raises(ValueError, match='--executor events: expected single'):
        executor_choice(['x', '--executor', 'events'], ('single',))


def test_the_executables_give_fast_dds_a_fast_heartbeat_unless_the_environment_names_a_profile(tmp_path):
    import xml.etree.ElementTree as ElementTree
    from fracid_ros.executables import HEARTBEAT_PERIOD_NS
    from fracid_ros.executables import use_fastdds_profile
    environ = {}
    path = use_fastdds_profile(environ, directory=str(tmp_path))
    assert environ == {'FASTRTPS_DEFAULT_PROFILES_FILE': path, 'FASTDDS_DEFAULT_PROFILES_FILE': path}
    root = ElementTree.parse(path).getroot()
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    writer = root.find('f:profiles/f:data_writer', ns)
    assert writer.get('is_default_profile') == 'true'
    period = writer.find('f:times/f:heartbeatPeriod', ns)
    assert (int(period.find('f:sec', ns).text), int(period.find('f:nanosec', ns).text)) == (0, HEARTBEAT_PERIOD_NS)
    assert HEARTBEAT_PERIOD_NS == 50_000_000
    fast = use_fastdds_profile({}, directory=str(tmp_path), heartbeat_ns=1_000_000)      # the replay's
    period = ElementTree.parse(fast).getroot().find('f:profiles/f:data_writer/f:times/f:heartbeatPeriod', ns)
    assert fast != path and int(period.find('f:nanosec', ns).text) == 1_000_000
    # the same file again, not another one; a user's own profile is kept
    assert use_fastdds_profile({}, directory=str(tmp_path)) == path and len(list(tmp_path.iterdir())) == 2
    own = {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    assert use_fastdds_profile(own, directory=str(tmp_path)) is None
    assert own == {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}


@pytest.mark.parametrize('name', ['identifier', 'recorder'])
def test_a_node_that_cannot_run_on_the_events_executor_refuses_it_with_status_1(name, tmp_path, environment):
    done = subprocess.run([executable(name), '--executor', 'events', '--ros-args', '-r', '__ns:=/refuse'],
                          env={**environment, 'ROS_LOG_DIR': str(tmp_path)}, capture_output=True,
                          text=True, timeout=60.0)
    assert done.returncode == 1, done.stdout + done.stderr
    assert f'{name}: error: --executor events: expected single' in done.stderr, done.stderr


# A participant that starts while others run (the demo's simulator, started last), in a process of
# its own (Fast DDS reads the profile file once per process), with the profile of the executables.
LATE_JOINER = '''
import json, sys, time
from fracid_ros.executables import use_fastdds_profile
use_fastdds_profile()
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from std_msgs.msg import Float64

def node(name):
    context = Context()
    rclpy.init(context=context)
    return context, Node(name, context=context)

running = [node(f'running_{i}') for i in range(3)]
for _, n in running:
    n.create_subscription(Float64, '/late_joiner', lambda msg: None, 10)
time.sleep(1.0)
matched = []
for trial in range(5):
    began = time.monotonic()
    context, n = node(f'late_{trial}')
    publisher = n.create_publisher(Float64, '/late_joiner', 10)
    while publisher.get_subscription_count() < len(running) and time.monotonic() - began < 5.0:
        time.sleep(0.005)
    matched.append((publisher.get_subscription_count(), time.monotonic() - began))
    n.destroy_node()
    rclpy.shutdown(context=context)
print(json.dumps(matched))
'''


def test_a_participant_that_starts_late_matches_the_running_ones_within_a_second(ros_context, environment):
    # With Fast DDS's 3 s announcements the late one often waited for the next announcement of
    # the running ones: 2.1, 3.0, 0.09, 0.11, 0.10 and 2.5 s in six starts next to three running
    # participants; with the executables' 0.25 s, 0.09-0.32 s.
    env = {k: v for k, v in environment.items() if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                               'FASTDDS_DEFAULT_PROFILES_FILE')}
    env['ROS_DOMAIN_ID'] = str(ros_context.get_domain_id())
    done = subprocess.run([sys.executable, '-c', LATE_JOINER], env=env, capture_output=True, text=True,
                          timeout=60.0)
    assert done.returncode == 0, done.stderr[-2000:]
    matched = json.loads(done.stdout.splitlines()[-1])
    assert all(count == 3 for count, _ in matched), matched
    assert max(elapsed for _, elapsed in matched) < 1.5, matched


def test_a_signal_inside_an_extension_modules_initialisation_ends_the_start_with_status_0(tmp_path):
    # A C extension's initialisation turns the exception that the signal handler raises into its
    # own ImportError ("initialization failed"); the start was cut short by the signal all the
    # same.  An ImportError without a signal stays an error.
    (tmp_path / 'interrupted_node.py').write_text(
        'import os, signal, time\n'
        'try:\n'
        '    os.kill(os.getpid(), signal.SIGINT)\n'
        '    time.sleep(5.0)\n'
        'except BaseException:\n'
        '    raise ImportError("initialization failed")\n'
        'Node = object\n')
    (tmp_path / 'broken_node.py').write_text('raise ImportError("initialization failed")\n')
    env = {**os.environ, 'PYTHONPATH': f'{tmp_path}{os.pathsep}{os.environ.get("PYTHONPATH", "")}'}
    for module, expected in (('interrupted_node', 0), ('broken_node', 1)):
        code = f'import sys; from fracid_ros.executables import run; sys.exit(run("{module}:Node", "x", ["x"]))'
        done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
        assert done.returncode == expected, (module, done.returncode, done.stderr[-2000:])
    assert 'initialization failed' in done.stderr
