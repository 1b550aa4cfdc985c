"""
Shared pytest fixtures, per-run ROS isolation and the ROS-free core suite (``--core``).

With ``--core`` (the environment of scripts/setup_core.sh, Python 3.12 without ROS), a test
module or test that fails to import a ROS 2 module (rclpy, message packages, the interface
packages, the ament linters, colcon) is skipped with the missing module as the reason, and the
tests marked ``colcon`` or named in ``CORE_SKIPPED`` are skipped; any other failure, a missing
non-ROS package included, still fails. Without ``--core`` nothing is skipped for want of ROS.
"""

import os
import pathlib
import re

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'

# Keep DDS traffic of this test run on this machine and away from other runs: a domain id
# derived from the process id, unless the caller chose one.
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

# Top-level modules of ROS 2 and of what is built with it: rclpy and the rcl* packages, message
# and interface packages (*_msgs, *_srvs, *_interfaces, quadgrasp_interfaces), rosidl, ament
# and colcon.
ROS_MODULE = re.compile(r'(rclpy|rcl_.*|rosidl_.*|ament_.*|colcon_.*|.*_msgs|.*_srvs'
                        r'|.*_interfaces)$')
CORE_REASON = 'core suite (--core): {} needs ROS 2 (no module named {!r})'
# Tests that need ROS 2 but take its absence for a failure of their own (no ImportError reaches
# pytest): skipped by name in the core suite.
CORE_SKIPPED = {
    'test/test_cli.py::test_demo_runs_start_to_finish':
        'the demo runs the ROS node (the CLI turns the missing rclpy into its own error)',
    'test/test_moveit.py::test_interfaces_are_built_when_their_sources_are_present':
        'scripts/setup.sh builds moveit_msgs into the ROS 2 environment',
}


def pytest_addoption(parser):
    """Add ``--core``: skip what needs ROS 2 (the core suite under Python 3.12)."""
    parser.addoption('--core', action='store_true',
                     help='run the ROS-free core suite: skip the test modules and tests that '
                          'import a missing ROS 2 module, and the colcon tests')


def pytest_report_header(config):
    """Say when the run is the core suite."""
    if config.getoption('core'):
        return ['core suite: tests that need ROS 2 (rclpy, messages, ament, colcon) skip']
    return []


def _missing_ros_module(error):
    """Return the ROS 2 module whose absence raised ``error``, or '' for any other error."""
    while error is not None:
        if isinstance(error, ModuleNotFoundError) and error.name:
            top = error.name.split('.')[0]
            return top if ROS_MODULE.match(top) else ''
        error = error.__cause__
    return ''


class _CoreModule(pytest.Module):
    """A test module that is skipped, not failed, when a ROS 2 module is missing."""

    def _getobj(self):
        try:
            return super()._getobj()
        except self.CollectError as error:
            missing = _missing_ros_module(error.__cause__)
            if missing:
                pytest.skip(CORE_REASON.format(self.path.name, missing),
                            allow_module_level=True)
            raise


@pytest.hookimpl(tryfirst=True)
def pytest_pycollect_makemodule(module_path, parent):
    """Collect test modules as ``_CoreModule`` in the core suite."""
    if parent.config.getoption('core') and module_path.name != '__init__.py':
        return _CoreModule.from_parent(parent, path=module_path)
    return None


def pytest_collection_modifyitems(config, items):
    """Skip the colcon tests and those of ``CORE_SKIPPED`` in the core suite."""
    if not config.getoption('core'):
        return
    for item in items:
        if item.get_closest_marker('colcon'):
            reason = 'needs colcon'
        elif item.nodeid.split('[')[0] in CORE_SKIPPED:
            reason = CORE_SKIPPED[item.nodeid.split('[')[0]]
        else:
            continue
        item.add_marker(pytest.mark.skip(reason=f'core suite (--core): {reason}'))


def _skip_if_ros_missing(item):
    """Turn an ImportError of a missing ROS 2 module into a skip in the core suite."""
    try:
        return (yield)
    except ImportError as error:
        missing = _missing_ros_module(error)
        if missing and item.config.getoption('core'):
            pytest.skip(CORE_REASON.format(item.nodeid, missing))
        raise


pytest_runtest_setup = pytest.hookimpl(wrapper=True)(_skip_if_ros_missing)
pytest_runtest_call = pytest.hookimpl(wrapper=True)(_skip_if_ros_missing)


@pytest.fixture(scope='session')
def repo_root():
    """Return the repository root directory."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def shared_meshes_dir():
    """Return the directory of real meshes beside the clone, or skip when it is absent."""
    env = os.environ.get('QUADGRASP_SHARED_MESHES')
    path = pathlib.Path(env) if env else SHARED_MESHES
    if not (path / 'meshes.json').is_file():
        pytest.skip(f'real meshes not found at {path} (set QUADGRASP_SHARED_MESHES)')
    return path
