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
from quadgrasp_core import shapes
from quadgrasp_core.shapes import builtin_object
from quadgrasp_interfaces.srv import PlanGrasps
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

# Seconds allowed for the node process to start (imports, numba caches) and be discovered.
START_TIMEOUT = 90.0
# Seconds within which SIGINT must stop the node.
STOP_TIMEOUT = 2.0


def _command():
    """Return the installed console script when there is one, else ``python -m``."""
    script = pathlib.Path(sys.executable).with_name('grasp_planner')
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which('grasp_planner')
    if found:
        return [found]
    return [sys.executable, '-m', 'quadgrasp_ros.grasp_planner']


class NodeProcess:
    """The planner node as a subprocess, plus a client in this process."""

    def __init__(self, repo_root, tmp_path):
        env = dict(os.environ)
        env['PYTHONPATH'] = os.pathsep.join(
            [str(repo_root)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        env['PYTHONUNBUFFERED'] = '1'
        self.log_path = tmp_path / 'grasp_planner.log'
        self._log = open(self.log_path, 'w')
        # The working directory is elsewhere: the node must not depend on it.
        params = repo_root / 'config' / 'grasp_planner.yaml'
        self.process = subprocess.Popen(
            _command() + ['--ros-args', '--params-file', str(params)], cwd=tmp_path, env=env,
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
        # A response sent before the service matched our response reader is dropped by
        # rmw_fastrtps: retry a cheap call until one is answered.
        while True:
            future = self.client.call_async(plan_request(object_id='warm-up'))
            self.executor.spin_until_future_complete(future, timeout_sec=1.0)
            if future.done():
                break
            assert time.monotonic() < end, f'no answer to the warm-up call:\n{self.log()}'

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


def test_sigint_during_a_long_request_stops_within_two_seconds(planner_process):
    # An 82k-face sphere: its decomposition takes far longer than the 2 s allowed to stop.
    vertices, faces = shapes.sphere(radius=0.05, subdivisions=6)
    future = planner_process.call_async(plan_request(vertices, faces, timeout=600.0))
    # Give the request time to arrive and the decomposition to start.
    end = time.monotonic() + 30.0
    while 'decompos' not in planner_process.log() and time.monotonic() < end:
        planner_process.executor.spin_once(timeout_sec=0.1)
        if future.done():
            break
    time.sleep(1.0)
    assert 'decomposing' in planner_process.log() and not future.done(), planner_process.log()
    seconds = planner_process.interrupt()
    assert seconds is not None and seconds < STOP_TIMEOUT, planner_process.log()
    assert planner_process.process.returncode == 0, planner_process.log()
