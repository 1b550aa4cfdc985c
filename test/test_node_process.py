"""Cross-process tests: the grasp_planner executable in its own process, called over DDS."""

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

from msg_adapters.services import plan_request
import pytest
from quadgrasp_core.presentation.shapes import builtin_object
from quadgrasp_interfaces.srv import PlanGrasps
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

# Seconds allowed for the node process to start (imports, numba caches) and be discovered.
START_TIMEOUT = 90.0
# Seconds within which SIGINT must stop the node.
STOP_TIMEOUT = 2.0
# Seconds within which a stopped node's service must leave a client's graph (a node that does
# not say goodbye stays for Fast DDS's 20 s participant lease).
GONE_TIMEOUT = 5.0


def _command():
    """Return the installed console script when there is one, else ``python -m``."""
    script = pathlib.Path(sys.executable).with_name('grasp_planner')
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which('grasp_planner')
    if found:
        return [found]
    return [sys.executable, '-m', 'quadgrasp_ros.grasp_planner']


# Started instead of the executable by the SIGINT test: the node's main() with a decomposition
# that lasts long whatever the speed of the core (the real decomposition, repeated for up to
# LONG_DECOMPOSITION seconds), so the request is surely still running when SIGINT comes.
LONG_DECOMPOSITION = 120.0
SLOW_NODE = f"""
import time

from quadgrasp_core import decomposition
from quadgrasp_ros import grasp_planner

real_decompose = decomposition.decompose


def slow_decompose(vertices, faces, params=None, **kwargs):
    end = time.monotonic() + {LONG_DECOMPOSITION}
    result = real_decompose(vertices, faces, params)
    while time.monotonic() < end:
        result = real_decompose(vertices, faces, params)
    return result


decomposition.decompose = slow_decompose
grasp_planner.main()
"""


class NodeProcess:
    """The planner node as a subprocess, plus a client in this process."""

    def __init__(self, repo_root, tmp_path, command=None):
        env = dict(os.environ)
        env['PYTHONPATH'] = os.pathsep.join(
            [str(repo_root)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        env['PYTHONUNBUFFERED'] = '1'
        self.log_path = tmp_path / 'grasp_planner.log'
        self._log = open(self.log_path, 'w')
        # The working directory is elsewhere: the node must not depend on it.
        params = repo_root / 'config' / 'grasp_planner.yaml'
        self.process = subprocess.Popen(
            (command or _command()) + ['--ros-args', '--params-file', str(params)],
            cwd=tmp_path, env=env,
            stdout=self._log, stderr=subprocess.STDOUT)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('process_test_client', context=self.context)
        self.client = self.node.create_client(PlanGrasps, 'plan_grasps')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        end = time.monotonic() + START_TIMEOUT
        while not self.client.wait_for_service(timeout_sec=0.5):
            assert self.process.poll() is None, f'node exited early:\n{self.log()}'
            assert time.monotonic() < end, f'service never appeared:\n{self.log()}'

    def log(self):
        self._log.flush()
        return self.log_path.read_text()

    def call_async(self, request):
        return self.client.call_async(request)

    def call(self, request, timeout=120.0):
        future = self.client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f'no answer in {timeout} s:\n{self.log()}'
        return future.result()

    def service_gone_within(self, timeout):
        """Return whether the service leaves this client's graph within timeout seconds."""
        end = time.monotonic() + timeout
        while self.client.service_is_ready():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def interrupt(self):
        """Send SIGINT and return the seconds until the process exited (or None)."""
        start = time.monotonic()
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=STOP_TIMEOUT + 3.0)
        except subprocess.TimeoutExpired:
            return None
        return time.monotonic() - start

    def close(self):
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10.0)
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self._log.close()


@pytest.fixture
def planner_process(repo_root, tmp_path):
    process = NodeProcess(repo_root, tmp_path)
    yield process
    process.close()


def test_process_answers_over_dds_and_stops_on_sigint(planner_process):
    vertices, faces = builtin_object('can')
    response = planner_process.call(plan_request(vertices, faces, frame_id='table'))
    assert response.success, response.message
    assert len(response.grasps.poses) > 0 and response.grasps.header.frame_id == 'table'
    bad = planner_process.call(plan_request())
    assert bad.result_code == PlanGrasps.Response.RESULT_NO_MESH
    seconds = planner_process.interrupt()
    assert seconds is not None and seconds < STOP_TIMEOUT, planner_process.log()
    assert planner_process.process.returncode == 0, planner_process.log()
    assert 'plan_grasps: object' in planner_process.log()
    # The node left the graph on exit (a killed one stays for the DDS lease, 20 s).
    assert planner_process.service_gone_within(GONE_TIMEOUT), planner_process.log()


def test_sigint_right_after_the_service_appears_exits_cleanly(planner_process):
    # The service appears while the node is still starting: SIGINT then must be clean too.
    seconds = planner_process.interrupt()
    assert seconds is not None and seconds < STOP_TIMEOUT, planner_process.log()
    assert planner_process.process.returncode == 0, planner_process.log()
    assert 'Traceback' not in planner_process.log(), planner_process.log()


def slow_node_decomposing(repo_root, tmp_path):
    """
    Start ``SLOW_NODE``, send it a request and return the NodeProcess once it decomposes.

    The caller closes the process; it is closed here when the request does not get that far.
    """
    script = tmp_path / 'slow_grasp_planner.py'
    script.write_text(SLOW_NODE)
    process = NodeProcess(repo_root, tmp_path, command=[sys.executable, str(script)])
    try:
        vertices, faces = builtin_object('can')
        future = process.call_async(plan_request(vertices, faces, timeout=600.0))
        # Start-up and the request's arrival may be slow on a loaded machine: wait generously.
        end = time.monotonic() + START_TIMEOUT
        while 'decomposing' not in process.log() and time.monotonic() < end:
            process.executor.spin_once(timeout_sec=0.1)
        process.executor.spin_once(timeout_sec=0.5)
        assert 'decomposing' in process.log() and not future.done(), process.log()
    except BaseException:
        process.close()
        raise
    return process


def test_sigint_during_a_long_request_stops_within_two_seconds(repo_root, tmp_path):
    process = slow_node_decomposing(repo_root, tmp_path)
    try:
        # The 2 s are measured from SIGINT to the exit of the process.
        seconds = process.interrupt()
        assert seconds is not None and seconds < STOP_TIMEOUT, (seconds, process.log())
        assert process.process.returncode == 0, process.log()
    finally:
        process.close()
