"""
The launch file for a ROS 2 Jazzy install: what can be checked without the launch package.

Its executables are installed console scripts of their packages, its parameter files are the
shipped ones, and every parameter it sets is one the node declares (a typo would be ignored
silently by ROS 2 at run time).
"""

import ast
import pathlib

from fracid_ros.identifier_node import IdentifierNode
from fracid_ros.recorder_node import RecorderNode
from fracid_ros.tuner_node import TunerNode
from relay_pid.relay_pid_node import RelayPidNode
from trms_sim.trms_sim_node import TrmsSimNode

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'src' / 'fracid_ros' / 'launch' / 'g1_graph.launch.py'
NODES = {('trms_sim', 'trms_sim'): TrmsSimNode, ('relay_pid', 'relay_pid'): RelayPidNode,
         ('fracid_ros', 'recorder'): RecorderNode, ('fracid_ros', 'identifier'): IdentifierNode,
         ('fracid_ros', 'tuner'): TunerNode}


def _launched_nodes():
    tree = ast.parse(LAUNCH.read_text())
    nodes = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'Node':
            kw = {k.arg: k.value for k in call.keywords}
            files, names = [], set()
            for item in kw['parameters'].elts:
                if isinstance(item, ast.Call):                  # config(package, file)
                    # a name (relay_config) is a launch argument: its default is checked below
                    files.append(tuple(a.value if isinstance(a, ast.Constant) else 'g1.yaml' for a in item.args))
                elif isinstance(item, ast.Dict):
                    names.update(k.value for k in item.keys)
                elif isinstance(item, ast.Name):                # sim_time
                    names.add('use_sim_time')
            nodes.append((kw['package'].value, kw['executable'].value, files, names))
    return nodes


def test_the_launch_file_starts_the_installed_executables_with_the_shipped_files(ros_context):
    nodes = _launched_nodes()
    assert {(p, e) for p, e, _, _ in nodes} == set(NODES)
    for package, executable, files, names in nodes:
        setup = (ROOT / 'src' / package / 'setup.py').read_text()
        assert f"'{executable} = " in setup, (package, executable)
        for owner, name in files:
            assert (ROOT / 'src' / owner / 'config' / name).is_file(), name
        node = NODES[package, executable](context=ros_context)
        try:
            missing = sorted(n for n in names if not node.has_parameter(n))
        finally:
            node.destroy_node()
        assert not missing, (executable, missing)
    assert "DeclareLaunchArgument('relay_config', default_value='g1.yaml')" in LAUNCH.read_text()
    assert "glob('launch/*.launch.py')" in (ROOT / 'src' / 'fracid_ros' / 'setup.py').read_text()
