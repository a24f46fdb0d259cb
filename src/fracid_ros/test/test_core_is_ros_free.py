"""The numerical core must import without ROS: nodes are thin adapters over it."""

import subprocess
import sys


def test_core_imports_without_rclpy():
    code = ('import sys, fracid_ros.core, fracid_ros.core.metrics, fracid_ros.cli; '
            'bad = [m for m in sys.modules if m.split(".")[0] in ("rclpy", "rosbags", "mcap")]; '
            'assert not bad, bad')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_importing_the_core_does_not_import_scipy_stats():
    # 0.35-0.55 s of every process's start (BENCHMARKS.md section 2): only the screening of a fit needs it
    code = ('import sys, fracid_ros.core, fracid_ros.core.identification, fracid_ros.core.tuning, fracid_ros.cli; '
            'assert "scipy.stats" not in sys.modules, "scipy.stats imported"')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
