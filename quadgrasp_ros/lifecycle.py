"""
How the ``grasp_planner`` process stops: the order that keeps the context valid, then a fast exit.

``main`` (in ``grasp_planner``) handles SIGINT and SIGTERM itself: they only ask its spin loop
to stop; ``stop_node`` then stops the workers, waits for the callbacks, destroys the node and
shuts the context down; ``end_process`` ends the process without the interpreter's teardown.
"""

import os
import sys

import rclpy
from rclpy.utilities import get_default_context

# Seconds to wait, after shutdown, for executor threads to leave their callbacks (waiting
# callbacks notice the shutdown within serving.workers.WAIT_SLICE).
EXIT_WAIT = 1.0


def end_process(executor):
    """
    End the process at once after a clean ROS shutdown, skipping the interpreter's teardown.

    By then the callbacks have left (``stop_node``), the node is destroyed (its service and topics
    leave the graph, so clients see the service go at once) and the context shut down; here
    the context is destroyed, output is flushed, and the process exits with status 0. What is
    skipped is the interpreter's teardown of the numerical modules (numba, scipy, fcl) and of a
    daemon worker that may be inside a long decomposition: 0.5 s on an idle machine, more than
    2 s on a loaded one (measured), which would break "SIGINT stops the node within 2 s".
    """
    executor.shutdown(timeout_sec=EXIT_WAIT)
    get_default_context().destroy()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def stop_node(node, executor):
    """
    Stop in the order that keeps the context valid while callbacks still log.

    The service's workers stop first (waiting callbacks answer "shutting down" within
    ``WAIT_SLICE`` and log their line), then up to ``EXIT_WAIT`` for the callbacks to leave,
    then the node is destroyed and the context shut down. (rclpy's own SIGTERM handler shut
    the context down first, so a callback's last log line found the rosout publisher's
    context invalid.)
    """
    if node is not None:
        node.stop_workers()
    executor.shutdown(timeout_sec=EXIT_WAIT)
    # rclpy 7.1's MultiThreadedExecutor.shutdown does not wait (it tests the flag it has just
    # set): wait on its work tracker, which counts the callbacks in progress.
    tracker = getattr(executor, '_work_tracker', None)
    if tracker is not None:
        tracker.wait(EXIT_WAIT)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
