"""
The graph across two hosts: two network namespaces joined by a veth pair, made by the test.

The simulator runs in one namespace, relay_pid, the recorder, the identifier and a client (which
starts the experiment and waits for the model) in the other, each a process; DDS goes over UDP
on the veth only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: shared memory would join the two
"hosts" through ``/dev/shm``) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``.  Then the same with
packet loss and delay on the link (``tc netem``).  Skipped, with the reason, where the kernel or
the sandbox refuses namespaces or netem.
"""

import contextlib
import json
import pathlib
import subprocess
import sys
import time
import uuid

from fracid_ros.core.identification import ELEMENTS
from fracid_ros.core.messages import models_from_values
from fracid_ros.core.metrics import frequency_error
import pytest
from trms_sim.linear import plant_spec

from test_executables import CONFIG   # the shipped G1 files and the executables' packages
from test_executables import INSTALL
from test_executables import PACKAGE
from lossy_link import LinkRefused
from lossy_link import UserspaceLink

ROOT = pathlib.Path(__file__).resolve().parents[1]
SAMPLES = 256
START_AT = 250.0
TIMEOUT = 240.0
E_F_LIMIT = 2.0
LOSS = 0.005        # of the frames on the link in user space, each way
DELAY = 0.001       # s added to each frame that crosses it

#: The client in the controller's namespace: start the experiment once the sim passed START_AT,
#: print the model's values as one JSON line.
CLIENT = r'''
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from rclpy.parameter import parameter_value_to_python
from rcl_interfaces.msg import ParameterEvent
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
ns, start_at, timeout = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = Node('client', namespace=ns)
seen = {'t': -1.0, 'model': None, 'aborted': None}
def on_status(m):
    s = m.status[0]
    if s.message == 'aborted':
        seen['aborted'] = {kv.key: kv.value for kv in s.values}.get('reason', '')
node.create_subscription(DiagnosticArray, 'experiment_status', on_status, QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
node.create_subscription(JointState, 'state',
                         lambda m: seen.__setitem__('t', m.header.stamp.sec + m.header.stamp.nanosec * 1e-9),
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
node.create_subscription(ParameterEvent, 'model', lambda m: seen.__setitem__('model', m), QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
start = node.create_client(Trigger, 'start_experiment')
end = time.monotonic() + timeout
up = False
while time.monotonic() < end and seen['model'] is None:
    rclpy.spin_once(node, timeout_sec=0.05)
    if start is None and seen['aborted'] is not None:
        print('aborted:', seen['aborted'], flush=True)
        sys.exit(4)
    if not up and node.count_subscribers('state') >= 2 and node.count_publishers('command') >= 1 \
            and node.count_subscribers('dataset') >= 1:
        up = True
        print('graph up', flush=True)
    if seen['t'] >= start_at and start is not None:
        future = start.call_async(Trigger.Request())
        while not future.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        print('start:', future.result().success, future.result().message, flush=True)
        start = None if future.result().success else start
if seen['model'] is None:
    print('no model', flush=True)
    sys.exit(3)
print(json.dumps({p.name: parameter_value_to_python(p.value) for p in seen['model'].new_parameters}), flush=True)
'''


def _run(*command):
    return subprocess.run(list(command), capture_output=True, text=True, timeout=30)


@contextlib.contextmanager
def _namespaces():
    """Two fresh network namespaces (their names and a tag for device names); removed afterwards."""
    tag = uuid.uuid4().hex[:6]
    made = []
    try:
        for ns in (f'fx_a_{tag}', f'fx_b_{tag}'):
            done = _run('ip', 'netns', 'add', ns)
            if done.returncode:
                pytest.skip(f'cannot create a network namespace here: {done.stderr.strip()}')
            made.append(ns)
        yield made[0], made[1], tag
    finally:
        for ns in made:
            _run('ip', 'netns', 'del', ns)


@pytest.fixture
def hosts():
    """Two network namespaces, 10.231.x.1 and .2 on a veth pair; removed afterwards."""
    with _namespaces() as (a, b, tag):
        va, vb = f'fxa{tag}', f'fxb{tag}'
        steps = [('ip', 'link', 'add', va, 'type', 'veth', 'peer', 'name', vb),
                 ('ip', 'link', 'set', va, 'netns', a), ('ip', 'link', 'set', vb, 'netns', b)]
        for ns, dev, addr in ((a, va, '10.231.0.1/24'), (b, vb, '10.231.0.2/24')):
            steps += [('ip', '-n', ns, 'link', 'set', 'lo', 'up'),
                      ('ip', '-n', ns, 'addr', 'add', addr, 'dev', dev),
                      ('ip', '-n', ns, 'link', 'set', dev, 'multicast', 'on', 'up'),
                      ('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)]
        for step in steps:
            done = _run(*step)
            if done.returncode:
                pytest.skip(f'cannot join two network namespaces ({" ".join(step)}): {done.stderr.strip()}')
        yield {'sim': (a, va), 'controller': (b, vb)}


@pytest.fixture
def lossy_hosts():
    """Two namespaces joined by a link in user space that loses LOSS of the frames and delays them DELAY s."""
    with _namespaces() as (a, b, tag):
        ends = {a: (f'fxa{tag}', '10.232.0.1/24'), b: (f'fxb{tag}', '10.232.0.2/24')}
        try:
            link = UserspaceLink(ends, loss=LOSS, delay=DELAY, seed=7).__enter__()
        except LinkRefused as exc:
            pytest.skip(f'cannot join two network namespaces through TAP devices: {exc}')
        try:
            yield {'sim': (a, ends[a][0]), 'controller': (b, ends[b][0]), 'link': link}
        finally:
            link.__exit__(None, None, None)


def _environment(tmp_path, domain):
    out = subprocess.run(['bash', '-c', '. tools/env.sh && env -0'], cwd=ROOT, check=True,
                         capture_output=True, timeout=30).stdout
    env = dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4', PYTHONUNBUFFERED='1', ROS_LOG_DIR=str(tmp_path / 'ros_log'))
    env.pop('ROS_STATIC_PEERS', None)
    for name in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        env.pop(name, None)         # the executables' own profile (a heartbeat every 50 ms)
    return env


def _experiment(hosts, tmp_path, domain, during=None):
    """
    Run the graph across the two namespaces; return (model values or None, logs).

    ``during(client_log_text)`` is called every 0.1 s while the client runs.
    """
    env = _environment(tmp_path, domain)
    namespace = '/across'
    ros = ['--ros-args', '-r', f'__ns:={namespace}', '--params-file']
    extra = {'identifier': ['-p', 'structure:=fo1'],
             'recorder': ['-p', f'samples:={SAMPLES}', '-p', f'bag_directory:={tmp_path / "bags"}'],
             'relay_pid': [], 'trms_sim': ['-p', 'lockstep_subscribers:=2',
                                                 '-p', 'lockstep_start_hold:=1.0']}
    procs, logs = {}, {}

    def start(name, ns, command):
        logs[name] = open(tmp_path / f'{name}.log', 'w')
        procs[name] = subprocess.Popen(['ip', 'netns', 'exec', ns, *command], env=env, cwd=tmp_path,
                                       stdout=logs[name], stderr=subprocess.STDOUT)

    def executable(name):
        return str(INSTALL / PACKAGE[name] / 'lib' / PACKAGE[name] / name)

    def tail():
        return '\n'.join(f'--- {n} (exit {p.poll()}):\n' + (tmp_path / f'{n}.log').read_text()[-1200:]
                         for n, p in procs.items())

    controller, sim = hosts['controller'][0], hosts['sim'][0]
    try:
        for name in ('identifier', 'recorder', 'relay_pid'):
            start(name, controller, [executable(name), *ros, str(CONFIG[name]), *extra[name]])
        start('client', controller, [sys.executable, '-c', CLIENT, namespace, str(START_AT), str(TIMEOUT)])
        # The controller's side discovers itself before the simulator comes: the lockstep waits
        # for the simulator's own readers only, and a recorder that matched relay_pid's command
        # publisher late had no commands for the first 1000 states (measured once in three runs).
        end = time.monotonic() + 60.0
        while 'graph up' not in (tmp_path / 'client.log').read_text() and time.monotonic() < end:
            time.sleep(0.1)
        time.sleep(1.0)
        start('trms_sim', sim, [executable('trms_sim'), *ros, str(CONFIG['trms_sim']), *extra['trms_sim']])
        end = time.monotonic() + TIMEOUT + 30.0
        while procs['client'].poll() is None and time.monotonic() < end:
            if during is not None:
                during((tmp_path / 'client.log').read_text())
            time.sleep(0.1)
        text = (tmp_path / 'client.log').read_text()
        lines = [line for line in text.splitlines() if line.startswith('{')]
        return (json.loads(lines[-1]) if lines else None), tail()
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in procs.values():
            try:
                proc.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
        for log in logs.values():
            log.close()


def _errors(values):
    truth = plant_spec('g1').elements
    models = models_from_values(values)
    return {g: frequency_error(models[g], truth[int(g[1]) - 1][int(g[2]) - 1]) for g in ELEMENTS}


def test_the_graph_identifies_g1_with_the_simulator_on_another_host(hosts, tmp_path, ros_context):
    values, logs = _experiment(hosts, tmp_path, ros_context.get_domain_id())
    assert values is not None, logs
    errors = _errors(values)
    assert values['samples'] == SAMPLES and max(errors.values()) <= E_F_LIMIT, (errors, logs)
    print('\nacross two hosts, e_f (%): ' + ', '.join(f'{g} {e:.3f}' for g, e in errors.items()))


def test_the_graph_identifies_g1_across_a_link_that_loses_and_delays_packets(hosts, tmp_path, ros_context):
    for ns, dev in hosts.values():
        done = _run('ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'add', 'dev', dev, 'root', 'netem',
                    'loss', '0.5%', 'delay', '1ms')
        if done.returncode:
            pytest.skip(f'tc netem is not available here: {done.stderr.strip()}')
    values, logs = _experiment(hosts, tmp_path, ros_context.get_domain_id())
    # Reliable topics resend what the link lost; lockstep waits for it: nothing is lost.
    assert values is not None, logs
    errors = _errors(values)
    assert max(errors.values()) <= E_F_LIMIT, (errors, logs)
    print('\nacross a lossy link (0.5 %, 1 ms), e_f (%): ' + ', '.join(f'{g} {e:.3f}' for g, e in errors.items()))


def test_the_graph_identifies_g1_across_a_link_in_user_space_that_loses_and_delays_frames(
        lossy_hosts, tmp_path, ros_context):
    values, logs = _experiment(lossy_hosts, tmp_path, ros_context.get_domain_id())
    counts = lossy_hosts['link'].counts
    dropped = sum(c['dropped'] for c in counts.values())
    assert dropped > 0 and all(c['forwarded'] > 0 for c in counts.values()), counts
    assert values is not None, (counts, logs)
    errors = _errors(values)
    assert max(errors.values()) <= E_F_LIMIT, (errors, logs)
    recorder = (tmp_path / 'recorder.log').read_text()
    # The writers keep STREAM_HISTORY samples, so the reliable protocol resends every frame the
    # link lost, to the recorder too (with a history of 10, the lockstep loop had moved on and
    # the record had holes, filled at a relay switch with the wrong input: e_f up to 4.8 %).
    assert 'missing sample' not in recorder, recorder[-3000:]
    print(f'\nacross a link that lost {dropped} of {dropped + sum(c["forwarded"] for c in counts.values())} '
          f'frames ({100 * LOSS:g} %, {1e3 * DELAY:g} ms), e_f (%): '
          + ', '.join(f'{g} {e:.3f}' for g, e in errors.items()))
    print('the recorder on the samples lost: ' + ('; '.join(line for line in recorder.splitlines()
                                                         if 'missing sample' in line) or 'none'))


def test_an_outage_of_the_link_mid_experiment_aborts_it_with_the_reason_and_publishes_no_model(
        lossy_hosts, tmp_path, ros_context):
    # Too much lost: the link drops everything for 3 s, 5 s of wall time after the start (the
    # relay runs for about 1 s of wall time per 100 s of sim); relay_pid's 2 s watchdog aborts.
    link = lossy_hosts['link']
    cut = {}

    def during(client_log):
        if 'start: True' in client_log and not cut:
            cut['at'] = time.monotonic()
            link.drop_all(3.0)
    values, logs = _experiment(lossy_hosts, tmp_path, ros_context.get_domain_id(), during)
    client = (tmp_path / 'client.log').read_text()
    recorder = (tmp_path / 'recorder.log').read_text()
    assert cut and values is None, (values, logs)
    assert 'aborted: watchdog: no valid state for' in client, logs
    assert "experiment_status became 'aborted' (watchdog: no valid state" in recorder, recorder[-2000:]
    assert not [line for line in recorder.splitlines() if 'dataset published' in line]
    print('\n' + next(line for line in client.splitlines() if line.startswith('aborted')))
