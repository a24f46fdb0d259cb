"""
How fast the recorder takes a stream, and what it loses when a loop runs faster than it.

A feeding node publishes state/command pairs at a fixed rate (what trms_sim and relay_pid do in
lockstep, without the loop), with the running status after 200 of them; the recorder executable
runs in its own process and records every pair from there on.  Printed per run: the pairs fed,
the states the bag holds, how many the recorder lost (its readers queue ``queue_depth``
messages; beyond that DDS drops the oldest), and how long after the last pair the dataset came
(the recorder's lag).

    python benchmarks/recorder_rate.py --rate 1000 2500 --seconds 6 --queue-depth 1000 20000
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
SAMPLE_TIME = 0.01
STATUS_AT = 200             # the pair after which 'running' is published (t0 = the next)


def _feed(rate: float, seconds: float, domain: int, bags: pathlib.Path, depth: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostic_msgs.msg import KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    n = int(rate * seconds)
    recorder = subprocess.Popen(
        [str(ROOT / 'install' / 'fracid_ros' / 'lib' / 'fracid_ros' / 'recorder'), '--ros-args',
         '-p', f'samples:={1 << (n - STATUS_AT - 1).bit_length() - 1}', '-p', 'pre_window:=1.0',
         '-p', f'queue_depth:={depth}', '-p', f'bag_directory:={bags}', '-p', 'stop_when_done:=false'],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain)), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('feed', context=context)
    try:
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        states = node.create_publisher(JointState, 'state', reliable)
        commands = node.create_publisher(Float64MultiArray, 'command', reliable)
        status = node.create_publisher(DiagnosticArray, 'experiment_status', QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        datasets = []
        node.create_subscription(Float64MultiArray, 'dataset', lambda m: datasets.append(time.monotonic()),
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not (states.get_subscription_count() and commands.get_subscription_count()
                                              and status.get_subscription_count()):
            executor.spin_once(timeout_sec=0.05)
        for _ in range(20):         # let the recorder's readers match too
            executor.spin_once(timeout_sec=0.05)
        needed = 1 << (n - STATUS_AT - 1).bit_length() - 1
        start = time.perf_counter()
        for k in range(n):
            while time.perf_counter() < start + k / rate:
                pass
            state = JointState(name=['y1', 'y2'], position=[0.001 * k, 0.2])
            t = k * SAMPLE_TIME
            state.header.stamp.sec = int(t)
            state.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
            states.publish(state)
            commands.publish(Float64MultiArray(data=[1.0 if (k // 50) % 2 else -1.0, 0.5]))
            if k == STATUS_AT:
                message = DiagnosticArray(status=[DiagnosticStatus(
                    name='relay_experiment', message='running',
                    values=[KeyValue(key='t0', value=repr((k + 1) * SAMPLE_TIME)),
                            KeyValue(key='relay_height', value='1.0')])])
                message.header.stamp = state.header.stamp
                status.publish(message)
        fed_in = time.perf_counter() - start
        last = time.monotonic()
        end = last + 60.0
        while not datasets and time.monotonic() < end and recorder.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        recorder.terminate()
        log = recorder.communicate(timeout=30)[0]
        bag = next(iter(sorted(bags.iterdir())), None)
        counts = {}
        if bag is not None and (bag / 'metadata.yaml').exists():
            info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
            counts = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
        recorded = counts.get('/state', 0)
        lost = [line for line in log.splitlines() if 'jumped ahead' in line or 'missing' in line]
        return {'rate': rate, 'depth': depth, 'fed': n, 'fed_in_s': fed_in, 'needed': needed,
                'bag_states': recorded, 'dataset': bool(datasets),
                'lag_s': (datasets[0] - last) if datasets else None,
                'lost': lost[0][:160] if lost else ''}
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        if recorder.poll() is None:
            recorder.kill()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, nargs='+', default=[1000.0, 2500.0], help='pairs per second')
    parser.add_argument('--seconds', type=float, default=6.0, help='seconds of feeding per run')
    parser.add_argument('--queue-depth', type=int, nargs='+', default=[1000, 20000],
                        help="the recorder's queue_depth")
    parser.add_argument('--domain', type=int, default=87)
    args = parser.parse_args(argv)
    print(f'{"pairs/s":>8} {"queue":>6} {"fed":>6} {"bag states":>10} {"dataset":>8} {"lag s":>6}  lost')
    for depth in args.queue_depth:
        for rate in args.rate:
            with tempfile.TemporaryDirectory() as bags:
                row = _feed(rate, args.seconds, args.domain, pathlib.Path(bags), depth)
            lag = f'{row["lag_s"]:.2f}' if row['lag_s'] is not None else '-'
            print(f'{rate:8.0f} {depth:6d} {row["fed"]:6d} {row["bag_states"]:10d} {str(row["dataset"]):>8} '
                  f'{lag:>6}  {row["lost"] or "none"}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
