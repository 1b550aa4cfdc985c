"""Tests of scripts/interface_subset.py: the MoveIt types the set-up builds and their packages."""

import importlib.util
import os
import pathlib
import re
import subprocess
import sys

import pytest
from rosidl_adapter.parser import parse_action_file
from rosidl_adapter.parser import parse_message_file
from rosidl_adapter.parser import parse_service_file

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = REPO_ROOT / 'scripts' / 'interface_subset.py'
SOURCES = pathlib.Path(os.environ.get(
    'QUADGRASP_ROS_INTERFACES', REPO_ROOT.parent / 'shared' / 'ros-interfaces'))
PACKAGES = ('octomap_msgs', 'object_recognition_msgs', 'moveit_msgs', 'grasping_msgs')
IMPORTED = re.compile(r'from (moveit_msgs|grasping_msgs)\.(msg|srv|action) import (\w+)')

_spec = importlib.util.spec_from_file_location('interface_subset', SCRIPT)
interface_subset = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(interface_subset)

needs_sources = pytest.mark.skipif(not (SOURCES / 'moveit_msgs' / 'package.xml').is_file(),
                                   reason=f'no interface sources at {SOURCES}')


def rosidl_closure(roots):
    """Walk the roots' references with rosidl's own parser; return the set of type names."""
    parsers = {'msg': parse_message_file, 'srv': parse_service_file,
               'action': parse_action_file}
    found, pending = set(), list(roots)
    while pending:
        name = pending.pop()
        if name in found:
            continue
        found.add(name)
        package, kind, short = name.split('/')
        spec = parsers[kind](package, str(SOURCES / package / kind / f'{short}.{kind}'))
        parts = {'msg': lambda s: [s], 'srv': lambda s: [s.request, s.response],
                 'action': lambda s: [s.goal, s.result, s.feedback]}[kind](spec)
        for part in parts:
            for field in part.fields:
                if not field.type.is_primitive_type() and field.type.pkg_name in PACKAGES:
                    pending.append(f'{field.type.pkg_name}/msg/{field.type.type}')
    return found


@needs_sources
def test_closure_is_the_one_rosidls_parser_walks():
    roots = interface_subset.read_types()
    found = interface_subset.closure(SOURCES, roots, PACKAGES)['types']
    ours = {f'{package}/{name}' for package, names in found.items() for name in names}
    assert ours == rosidl_closure(roots)
    # References outside the four packages end the walk: nothing of octomap_msgs is needed.
    assert not found['octomap_msgs']


@needs_sources
def test_every_type_the_code_imports_is_built():
    roots = interface_subset.read_types()
    found = interface_subset.closure(SOURCES, roots, PACKAGES)['types']
    imported = set()
    for folder in ('quadgrasp_ros', 'msg_adapters', 'test', 'bench'):
        for path in (REPO_ROOT / folder).rglob('*.py'):
            imported.update(IMPORTED.findall(path.read_text()))
    assert imported, 'no import of moveit_msgs or grasping_msgs found'
    for package, kind, short in imported:
        assert f'{kind}/{short}' in found[package], f'{package}/{kind}/{short}'


@needs_sources
def test_written_packages_hold_the_upstream_files_and_nothing_else(tmp_path):
    answer = subprocess.run([sys.executable, '-I', '-S', str(SCRIPT), str(SOURCES),
                             str(tmp_path), *PACKAGES], capture_output=True, text=True)
    assert answer.returncode == 0, answer.stderr
    written = answer.stdout.split()
    assert written == ['object_recognition_msgs', 'moveit_msgs', 'grasping_msgs']
    roots = interface_subset.read_types()
    expected = rosidl_closure(roots)
    for package in written:
        target = tmp_path / package
        assert (target / 'package.xml').read_bytes() == \
            (SOURCES / package / 'package.xml').read_bytes()
        files = sorted(path.relative_to(target).as_posix() for path in target.rglob('*.*')
                       if path.suffix in ('.msg', '.srv', '.action'))
        assert {f'{package}/{name.rsplit(".", 1)[0]}' for name in files} == \
            {name for name in expected if name.startswith(f'{package}/')}
        cmake = (target / 'CMakeLists.txt').read_text()
        for name in files:
            assert (target / name).read_bytes() == (SOURCES / package / name).read_bytes()
            assert f'"{name}"' in cmake
        assert f'project({package})' in cmake


def test_a_malformed_or_unknown_type_is_an_error(tmp_path):
    types = tmp_path / 'types'
    types.write_text('moveit_msgs/Grasp\n')
    with pytest.raises(interface_subset.SubsetError, match='expected package/msg'):
        interface_subset.read_types(types)
    (tmp_path / 'src' / 'alpha_msgs' / 'msg').mkdir(parents=True)
    (tmp_path / 'src' / 'alpha_msgs' / 'msg' / 'A.msg').write_text(
        '# a comment\nstring<=4 name\nB[] items\nint32 LIMIT=3\ngeometry_msgs/Pose pose\n')
    with pytest.raises(interface_subset.SubsetError, match='alpha_msgs/msg/B: no '):
        interface_subset.closure(tmp_path / 'src', ['alpha_msgs/msg/A'], ['alpha_msgs'])
    (tmp_path / 'src' / 'alpha_msgs' / 'msg' / 'B.msg').write_text('float64[3] x\n')
    found = interface_subset.closure(tmp_path / 'src', ['alpha_msgs/msg/A'], ['alpha_msgs'])
    assert found['types'] == {'alpha_msgs': {'msg/A', 'msg/B'}}
    assert found['dependencies'] == {'alpha_msgs': {'geometry_msgs'}}
