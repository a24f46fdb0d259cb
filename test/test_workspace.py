"""The colcon workspace: valid package manifests, equal executables modules, one style in every source."""

import io
import pathlib
import re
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


def _sources():
    return sorted(p for d in ('src', 'test', 'benchmarks') for p in (ROOT / d).rglob('*.py')
                  if 'build' not in p.parts and 'install' not in p.parts)


def test_the_sources_pass_pyflakes():
    # unused imports and variables, undefined names, redefinitions: the checks of flake8's F codes
    from pyflakes.api import check
    from pyflakes.reporter import Reporter
    out, err = io.StringIO(), io.StringIO()
    reporter = Reporter(out, err)
    found = sum(check(path.read_text(), str(path.relative_to(ROOT)), reporter) for path in _sources())
    assert found == 0, out.getvalue() + err.getvalue()


def test_the_sources_keep_one_style():
    # lines within 120 characters, absolute imports, the builtin generics and X | None
    old_typing = re.compile(r'^from typing import .*\b(Optional|Union|Tuple|List|Dict)\b')
    problems = []
    for path in _sources():
        for number, line in enumerate(path.read_text().splitlines(), 1):
            where = f'{path.relative_to(ROOT)}:{number}'
            if len(line) > 120:
                problems.append(f'{where}: {len(line)} characters')
            if line.startswith('from .'):
                problems.append(f'{where}: a relative import')
            if old_typing.match(line):
                problems.append(f'{where}: {line.strip()}')
    assert not problems, '\n'.join(problems)
