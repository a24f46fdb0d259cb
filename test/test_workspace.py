"""The colcon workspace: every package manifest is valid XML that colcon reads as ament_python."""

import pathlib
import xml.etree.ElementTree as ElementTree

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (ROOT / 'src').glob('*/package.xml'))


@pytest.mark.parametrize('package', PACKAGES)
def test_the_package_manifest_parses_as_format_3_ament_python(package):
    # An invalid manifest (e.g. "--" inside an XML comment) makes colcon fall back to a plain
    # setuptools package: no ament index entry, so `ros2 run` and the demo cannot find it.
    root = ElementTree.parse(ROOT / 'src' / package / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == package
    assert root.find('export').findtext('build_type') == 'ament_python'
    depends = {e.text for e in root if e.tag.endswith('depend')}
    assert 'rclpy' in depends


def test_the_workspace_has_the_three_packages():
    assert PACKAGES == ['fracid_ros', 'relay_pid', 'trms_sim']


#: What the modules import, by import name, and the dependency of package.xml that provides it.
ROS_IMPORTS = {'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces', 'builtin_interfaces': 'builtin_interfaces',
               'std_msgs': 'std_msgs', 'std_srvs': 'std_srvs', 'sensor_msgs': 'sensor_msgs',
               'diagnostic_msgs': 'diagnostic_msgs', 'rosgraph_msgs': 'rosgraph_msgs',
               'ament_index_python': 'ament_index_python', 'numpy': 'python3-numpy', 'scipy': 'python3-scipy',
               'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib', 'trms_sim': 'trms_sim',
               'relay_pid': 'relay_pid'}


@pytest.mark.parametrize('package', PACKAGES)
def test_the_manifest_declares_what_the_package_imports(package):
    import ast
    root = ElementTree.parse(ROOT / 'src' / package / 'package.xml').getroot()
    declared = {e.text for e in root if e.tag in ('depend', 'exec_depend')}
    imported = set()
    for path in (ROOT / 'src' / package / package).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level
                     else [])
            imported.update(n.split('.')[0] for n in names)
    needed = {ROS_IMPORTS[name] for name in imported if name in ROS_IMPORTS and name != package}
    assert needed <= declared, sorted(needed - declared)


def test_the_three_executables_modules_differ_only_in_their_entry_points():
    # The same file is in each package (they are installed separately): keep the copies equal.
    texts = {}
    for package in PACKAGES:
        text = (ROOT / 'src' / package / package / 'executables.py').read_text()
        body = text.split('# ------------------------------------------------------------------ entry points')[0]
        texts[package] = '\n'.join(line for line in body.splitlines() if not line.startswith('__all__'))
    assert len(set(texts.values())) == 1, [p for p in PACKAGES if texts[p] != texts[PACKAGES[0]]]
