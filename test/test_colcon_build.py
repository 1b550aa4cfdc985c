"""
Build both packages with colcon and run the installed node as a ROS user would.

The workspace is a temporary folder with the repository linked in as ``src/quadgrasp``. colcon
does not look inside a package folder for further packages, so the interface package is named
as a base path of its own:

    colcon build --base-paths src src/quadgrasp/quadgrasp_interfaces

The build runs against the environment of ``scripts/setup.sh`` (``AMENT_PREFIX_PATH`` and
``CMAKE_PREFIX_PATH`` pointing at the virtual environment that runs the tests). The test then
starts the INSTALLED ``install/quadgrasp_ros/lib/quadgrasp_ros/grasp_planner`` (where
``ros2 run`` looks) in its own process, in the environment of ``install/setup.bash`` and with the
installed ``share/quadgrasp_ros/config/grasp_planner.yaml`` as parameter file, calls its
``plan_grasps`` service from a second process over DDS, and stops it with SIGINT.

Deselect with ``-m 'not colcon'``.
"""

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.colcon

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
VENV = pathlib.Path(sys.prefix)
# Seconds allowed for the colcon build (about 15 s when the machine is idle).
BUILD_TIMEOUT = 900.0
# Seconds allowed for the client process: node start-up and discovery, then one plan.
CLIENT_TIMEOUT = 300.0
# Seconds within which SIGINT must stop the node.
STOP_TIMEOUT = 2.0

CLIENT = """
import json
import sys
import time

import msg_adapters
from msg_adapters.services import plan_request
import quadgrasp_core
from quadgrasp_core.presentation.shapes import builtin_object
from quadgrasp_interfaces.srv import PlanGrasps
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

context = Context()
rclpy.init(context=context)
node = rclpy.create_node('colcon_test_client', context=context)
client = node.create_client(PlanGrasps, 'plan_grasps')
executor = SingleThreadedExecutor(context=context)
executor.add_node(node)
start = time.monotonic()
while not client.wait_for_service(timeout_sec=0.5):
    if time.monotonic() - start > float(sys.argv[1]):
        print(json.dumps({'error': 'plan_grasps never appeared'}))
        sys.exit(1)
discovered = time.monotonic() - start
vertices, faces = builtin_object('can')
# A generous time budget: the installed copy compiles its numba kernels on first use.
request = plan_request(vertices, faces, frame_id='table', timeout=float(sys.argv[1]))
future = client.call_async(request)
executor.spin_until_future_complete(future, timeout_sec=float(sys.argv[1]))
if not future.done():
    print(json.dumps({'error': 'no answer'}))
    sys.exit(1)
response = future.result()
print(json.dumps({
    'discovered_after': discovered,
    'success': response.success,
    'result_code': response.result_code,
    'message': response.message,
    'frame_id': response.grasps.header.frame_id,
    'poses': [[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
              for p in response.grasps.poses],
    'qualities': list(response.qualities),
    'modules': [quadgrasp_core.__file__, msg_adapters.__file__],
}))
executor.shutdown(timeout_sec=2.0)
node.destroy_node()
rclpy.shutdown(context=context)
"""


def _run(command, log_path, timeout, **kwargs):
    """Run a command with its output in ``log_path``; fail with the log's end on error."""
    with open(log_path, 'w') as log:
        result = subprocess.run(
            command, stdout=log, stderr=subprocess.STDOUT, timeout=timeout, **kwargs)
    if result.returncode != 0:
        tail = '\n'.join(log_path.read_text().splitlines()[-60:])
        pytest.fail(f'{command[:3]} exited with {result.returncode}:\n{tail}')


def _sourced_environment(setup_bash, env):
    """Return the environment after ``source setup_bash`` in bash."""
    output = subprocess.run(
        ['bash', '-c', f'source "{setup_bash}" > /dev/null && env -0'],
        env=env, check=True, capture_output=True, timeout=60).stdout
    pairs = (item.split('=', 1) for item in output.decode().split('\0') if '=' in item)
    return dict(pairs)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build both packages with colcon into a temporary workspace; return its path and env."""
    colcon = VENV / 'bin' / 'colcon'
    if not colcon.is_file():
        pytest.skip(f'colcon is not installed in {VENV} (run scripts/setup.sh)')
    if shutil.which('cmake') is None:
        pytest.skip('cmake is not installed')
    ws = tmp_path_factory.mktemp('colcon_ws')
    (ws / 'src').mkdir()
    (ws / 'src' / 'quadgrasp').symlink_to(REPO_ROOT, target_is_directory=True)
    env = dict(os.environ)
    env.update({
        'AMENT_PREFIX_PATH': str(VENV),
        'CMAKE_PREFIX_PATH': str(VENV),
        'PATH': os.pathsep.join([str(VENV / 'bin'), env.get('PATH', '')]),
        'PYTHONDONTWRITEBYTECODE': '1',
    })
    env.pop('PYTHONPATH', None)
    env.pop('COLCON_PREFIX_PATH', None)
    _run([str(colcon), '--log-base', 'log', 'build',
          '--base-paths', 'src', 'src/quadgrasp/quadgrasp_interfaces',
          '--event-handlers', 'console_direct+',
          '--cmake-args', '-DBUILD_TESTING=OFF', f'-DPython3_EXECUTABLE={sys.executable}'],
         ws / 'colcon_build.log', BUILD_TIMEOUT, cwd=ws, env=env)
    return ws, _sourced_environment(ws / 'install' / 'setup.bash', env)


def test_colcon_installs_both_packages_where_ros_looks(workspace):
    ws, _ = workspace
    install = ws / 'install'
    executable = install / 'quadgrasp_ros' / 'lib' / 'quadgrasp_ros' / 'grasp_planner'
    assert executable.is_file() and os.access(executable, os.X_OK)
    assert os.access(install / 'quadgrasp_ros' / 'lib' / 'quadgrasp_ros' / 'quadgrasp', os.X_OK)
    share = install / 'quadgrasp_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'quadgrasp_ros').is_file()
    assert (share / 'quadgrasp_ros' / 'package.xml').is_file()
    for name in ['grasp_planner.yaml', 'grippers/franka_hand.yaml']:
        assert (share / 'quadgrasp_ros' / 'config' / name).read_bytes() == \
            (REPO_ROOT / 'config' / name).read_bytes()
    interfaces = install / 'quadgrasp_interfaces'
    assert (interfaces / 'share' / 'quadgrasp_interfaces' / 'srv' / 'PlanGrasps.srv').is_file()
    assert list(interfaces.glob('lib/python3*/site-packages/quadgrasp_interfaces/srv/*.py'))


def test_installed_node_answers_another_process_and_stops_on_sigint(workspace, tmp_path):
    ws, env = workspace
    install = ws / 'install'
    env = dict(env, PYTHONUNBUFFERED='1')
    executable = install / 'quadgrasp_ros' / 'lib' / 'quadgrasp_ros' / 'grasp_planner'
    node_log_path = tmp_path / 'grasp_planner.log'
    client_path = tmp_path / 'client.py'
    client_path.write_text(CLIENT)
    params = install / 'quadgrasp_ros' / 'share' / 'quadgrasp_ros' / 'config'
    params = params / 'grasp_planner.yaml'
    with open(node_log_path, 'w') as node_log:
        # Its own process, started from elsewhere than the repository, with the installed
        # parameter file (as `ros2 run quadgrasp_ros grasp_planner --ros-args --params-file`).
        node = subprocess.Popen(
            [str(executable), '--ros-args', '--params-file', str(params)], cwd=tmp_path,
            env=env, stdout=node_log, stderr=subprocess.STDOUT)
        try:
            client = subprocess.run(
                [sys.executable, str(client_path), str(CLIENT_TIMEOUT)], cwd=tmp_path, env=env,
                capture_output=True, text=True, timeout=2 * CLIENT_TIMEOUT + 60)
            assert node.poll() is None, f'node exited early:\n{node_log_path.read_text()}'
            start = time.monotonic()
            node.send_signal(signal.SIGINT)
            try:
                node.wait(timeout=STOP_TIMEOUT + 5.0)
            except subprocess.TimeoutExpired:
                pass
            stop_seconds = time.monotonic() - start
        finally:
            if node.poll() is None:
                node.kill()
                node.wait(timeout=10.0)
    node_output = node_log_path.read_text()
    assert client.returncode == 0, f'{client.stdout}\n{client.stderr}\n{node_output}'
    answer = json.loads(client.stdout.strip().splitlines()[-1])
    # The client imported the installed copies, not the source tree.
    for module in answer['modules']:
        assert pathlib.Path(module).is_relative_to(install), module
    assert answer['success'], answer['message']
    assert answer['result_code'] == 0 and answer['frame_id'] == 'table'
    assert len(answer['poses']) > 0 and len(answer['qualities']) == len(answer['poses'])
    assert all(quality > 0.0 for quality in answer['qualities'])
    # Best first; qualities equal to 1e-9 of the best are ties, ordered by the planner's
    # (surface id, candidate index) rule, so they may differ in the last bits either way.
    tie = 1e-9 * answer['qualities'][0]
    assert all(a >= b - tie for a, b in zip(answer['qualities'], answer['qualities'][1:]))
    for quaternion in answer['poses']:
        assert abs(sum(q * q for q in quaternion) - 1.0) < 1e-6
    assert stop_seconds < STOP_TIMEOUT, f'{stop_seconds:.2f} s to stop:\n{node_output}'
    assert node.returncode == 0, node_output
