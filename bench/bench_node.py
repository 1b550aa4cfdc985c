"""
Benchmark the ROS layer of quadgrasp: message conversion and the service round trip.

Prints three tables:

1. Mesh conversion for a 100k-face mesh: message objects and serialized CDR bytes, both ways,
   against the per-element Python loop they replace (the baseline, same process).
2. The PlanGrasps round trip in one process (private Context; the node on a
   MultiThreadedExecutor spinning in a thread as in main(), the client node on a
   SingleThreadedExecutor) on a 16k-face real mesh (``ycb_tomato_soup_can`` from
   /work/shared/meshes, or a built-in object when absent), cold (decomposition included) and
   cached, over the core planner's own time for the same work (``plan_grasps`` with and
   without a decomposition), and over a no-op PlanGrasps service on the same executors.
3. 100 re-plans of the cached object at new mesh poses from 5 client processes at once: how
   many are answered and when the last answer arrives.
4. Responses lost in bursts of 50 calls from 5 new client nodes in another participant, by the
   clients' QoS history depth (10, the services default, and 100).

Usage: ``python bench/bench_node.py [--repeats N] [--mesh PATH] [--skip-conversion]
[--skip-round-trip] [--burst-rounds N]``.
"""

import argparse
import os
import pathlib
import platform
import statistics
import sys
import threading
import time
import warnings

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from geometry_msgs.msg import Point  # noqa: E402
from msg_adapters.meshes import mesh_arrays  # noqa: E402
from msg_adapters.meshes import mesh_arrays_from_cdr  # noqa: E402
from msg_adapters.meshes import mesh_cdr  # noqa: E402
from msg_adapters.meshes import mesh_msg  # noqa: E402
from msg_adapters.services import plan_request  # noqa: E402
import numpy as np  # noqa: E402
from quadgrasp_core.grasping import planner as core_planner  # noqa: E402
from quadgrasp_core.gripper import load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation.shapes import builtin_object  # noqa: E402
from quadgrasp_interfaces.srv import PlanGrasps  # noqa: E402
from quadgrasp_ros.grasp_planner import EXECUTOR_THREADS  # noqa: E402
from quadgrasp_ros.grasp_planner import GraspPlannerNode  # noqa: E402
import rclpy  # noqa: E402
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from shape_msgs.msg import Mesh  # noqa: E402
from shape_msgs.msg import MeshTriangle  # noqa: E402

SHARED_MESH = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'meshes' / (
    'ycb_tomato_soup_can.obj')


def best_of(function, repeats):
    """Return (best, median) wall time of ``function()`` in seconds, and its last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times), result


def machine():
    """Return a one-line description of this machine."""
    return (f'{platform.node()}: {platform.processor() or platform.machine()}, '
            f'{os.cpu_count()} cpus, Python {platform.python_version()}, numpy {np.__version__}')


def conversion_table(repeats):
    """Print the mesh conversion table (100k faces, 50k vertices)."""
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(50000, 3))
    faces = rng.integers(0, 50000, size=(100000, 3))
    msg = mesh_msg(vertices, faces)
    data = serialize_message(msg)

    def loop_read():
        v = np.array([[p.x, p.y, p.z] for p in msg.vertices])
        f = np.array([list(t.vertex_indices) for t in msg.triangles])
        return v, f

    def loop_build():
        out = Mesh()
        out.triangles = [MeshTriangle(vertex_indices=[int(i) for i in f]) for f in faces]
        out.vertices = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices]
        return out

    rows = [
        ('Mesh object -> arrays (node, service)', lambda: mesh_arrays(msg), loop_read),
        ('arrays -> Mesh object (client request)', lambda: mesh_msg(vertices, faces),
         loop_build),
        ('CDR bytes -> arrays (node, raw subscription)', lambda: mesh_arrays_from_cdr(data),
         loop_read),
        ('arrays -> CDR bytes (raw publish)', lambda: mesh_cdr(vertices, faces),
         lambda: serialize_message(loop_build())),
    ]
    print(f'\nMesh conversion, 100000 faces / 50000 vertices, best of {repeats}')
    print(f'{"conversion":46s} {"ours ms":>9s} {"baseline ms":>12s} {"ratio":>7s}')
    for name, ours, baseline in rows:
        t_ours = best_of(ours, repeats)[0]
        t_base = best_of(baseline, max(1, repeats // 2))[0]
        print(f'{name:46s} {t_ours * 1e3:9.2f} {t_base * 1e3:12.2f} {t_ours / t_base:7.3f}')
    print('baselines: a Python loop per element; for raw publish, build + serialize_message')


def load_mesh(path):
    """Return (vertices, faces, name) of the benchmark mesh."""
    if path is not None and pathlib.Path(path).is_file():
        import trimesh
        mesh = trimesh.load(path, force='mesh', process=False)
        return (np.asarray(mesh.vertices, dtype=np.float64),
                np.asarray(mesh.faces, dtype=np.int64), pathlib.Path(path).stem)
    vertices, faces = builtin_object('bottle')
    return vertices, faces, 'builtin bottle'


def _start_node(context, **overrides):
    """Return (node, executor, thread) of a grasp_planner spun as main() spins it."""
    node = GraspPlannerNode(context=context, parameter_overrides=[
        Parameter('publish_markers', value=False)] + [
        Parameter(key, value=value) for key, value in overrides.items()])
    executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS, context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return node, executor, thread


def _pose(k):
    """Return (position, quaternion) of the k-th re-plan pose: a walk with turns about z."""
    angle = 0.37 * k
    return ((0.3 + 0.01 * k, -0.2 + 0.005 * k, 0.75),
            (0.0, 0.0, float(np.sin(angle / 2.0)), float(np.cos(angle / 2.0))))


def round_trip_table(vertices, faces, name, repeats):
    """Print the service round trip over the core planner's own time (medians, same process)."""
    gripper = load_gripper()
    # Warm up (numba caches, imports) on other content, so neither side pays it.
    core_planner.plan_grasps(GraspableObject.from_mesh(vertices * 1.5, faces), gripper)
    context = Context()
    rclpy.init(context=context)
    node, server_executor, server_thread = _start_node(context)
    noop_node = rclpy.create_node('bench_noop', context=context)
    noop_node.create_service(PlanGrasps, 'noop_plan_grasps', lambda request, response: response,
                             callback_group=ReentrantCallbackGroup())
    server_executor.add_node(noop_node)
    client_node = rclpy.create_node('bench_client', context=context)
    client = client_node.create_client(PlanGrasps, 'plan_grasps')
    noop = client_node.create_client(PlanGrasps, 'noop_plan_grasps')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    assert client.wait_for_service(timeout_sec=10.0)
    assert noop.wait_for_service(timeout_sec=10.0)

    def call(request, service=client):
        future = service.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=600.0)
        return future.result()

    rows = {}

    def record(key, seconds):
        rows.setdefault(key, []).append(seconds)

    try:
        call(plan_request(object_id='warm-up'))
        call(PlanGrasps.Request(), noop)
        n_cold = max(2, repeats // 2)
        for k in range(n_cold):
            # Fresh content each time (a 1 nm shift): nothing cached on either side.
            shifted = vertices + (k + 1) * 1e-9
            start = time.perf_counter()
            graspable = GraspableObject.from_mesh(shifted, faces)
            core_planner.plan_grasps(graspable, gripper)
            record('core cold', time.perf_counter() - start)
            request = plan_request(vertices + (k + 1) * 2e-9, faces, timeout=600.0)
            start = time.perf_counter()
            response = call(request)
            record('rt cold', time.perf_counter() - start)
            record('node cold', response.time_total)
            assert response.success and not response.cache_hit, response.message
        start = time.perf_counter()
        request = plan_request(vertices, faces, object_id='bench', timeout=600.0)
        record('build', time.perf_counter() - start)
        call(request)
        for k in range(repeats):
            start = time.perf_counter()
            core_planner.plan_grasps(graspable, gripper)
            record('core cached', time.perf_counter() - start)
            start = time.perf_counter()
            call(PlanGrasps.Request(), noop)
            record('rt noop', time.perf_counter() - start)
            position, quaternion = _pose(k)
            moved = plan_request(object_id='bench', timeout=600.0, mesh_position=position,
                                 mesh_quaternion=quaternion)
            for key, req in (('mesh', request), ('moved', moved)):
                start = time.perf_counter()
                response = call(req)
                record(f'rt {key}', time.perf_counter() - start)
                record(f'node {key}', response.time_total)
                assert response.cache_hit and response.success, response.message
    finally:
        executor.shutdown(timeout_sec=5.0)
        server_executor.shutdown(timeout_sec=5.0)
        server_thread.join(timeout=5.0)
        node.destroy_node()
        noop_node.destroy_node()
        client_node.destroy_node()
        rclpy.shutdown(context=context)

    med = {key: statistics.median(values) for key, values in rows.items()}
    print(f'\nPlanGrasps round trip, {name}: {len(faces)} faces, {len(vertices)} vertices, '
          f'{len(response.qualities)} grasps; medians of {n_cold} cold / {repeats} cached runs')
    print(f'{"quantity":62s} {"seconds":>9s}')
    table = [
        ('core: prepare + plan_grasps() cold', med['core cold']),
        ('core: plan_grasps() on the prepared object', med['core cached']),
        ('client: build the request (arrays -> Mesh object)', med['build']),
        ('round trip cold (new mesh, decomposition and plan)', med['rt cold']),
        ('round trip, cached object, mesh in the request', med['rt mesh']),
        ('round trip, re-plan at a new mesh_pose (by object_id)', med['rt moved']),
        ('  of which node callback (time_total)', med['node moved']),
        ('baseline: round trip of a no-op PlanGrasps service', med['rt noop']),
    ]
    for label, seconds in table:
        print(f'{label:62s} {seconds:9.4f}')
    print(f'ratio re-plan at a new pose / cold round trip: {med["rt moved"] / med["rt cold"]:.4f}'
          f' (target <= 0.05); re-plan / no-op: {med["rt moved"] / med["rt noop"]:.2f}')


_CLIENT_SCRIPT = """
import json, os, sys, time
sys.path.insert(0, {repo!r})
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from msg_adapters.services import plan_request
from quadgrasp_interfaces.srv import PlanGrasps
import numpy as np
index, calls, go = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
context = Context()
rclpy.init(context=context)
node = rclpy.create_node(f'replan_client_{{index}}', context=context)
client = node.create_client(PlanGrasps, 'plan_grasps', qos_profile=QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE))
executor = SingleThreadedExecutor(context=context)
executor.add_node(node)
assert client.wait_for_service(timeout_sec=30.0)
print('ready', flush=True)
while not os.path.exists(go):
    time.sleep(0.001)
futures, sent = [], []
for k in range(calls):
    angle = 0.37 * (index * calls + k)
    request = plan_request(object_id='replan', timeout=60.0,
                           mesh_position=(0.3 + 0.001 * k, 0.01 * index, 0.75),
                           mesh_quaternion=(0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)))
    sent.append(time.time())
    futures.append(client.call_async(request))
end = time.monotonic() + 30.0
while time.monotonic() < end and not all(f.done() for f in futures):
    executor.spin_once(timeout_sec=0.01)
done = [f.done() and f.result().success for f in futures]
print(json.dumps({{'answered': sum(done), 'calls': calls, 'last': time.time()}}), flush=True)
node.destroy_node()
rclpy.shutdown(context=context)
"""


def replan_burst_table(vertices, faces, name, n_clients=5, calls=20):
    """Print 100 re-plans at new mesh poses from 5 client processes of a cached object."""
    import json
    import subprocess
    import tempfile
    repo = str(pathlib.Path(__file__).resolve().parents[1])
    context = Context()
    rclpy.init(context=context)
    node, server_executor, server_thread = _start_node(context)
    client_node = rclpy.create_node('replan_warm', context=context)
    client = client_node.create_client(PlanGrasps, 'plan_grasps')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(plan_request(vertices, faces, object_id='replan', timeout=600.0))
    executor.spin_until_future_complete(future, timeout_sec=600.0)
    cold = future.result()
    assert cold.success, cold.message
    with tempfile.TemporaryDirectory() as folder:
        go = os.path.join(folder, 'go')
        processes = [subprocess.Popen(
            [sys.executable, '-c', _CLIENT_SCRIPT.format(repo=repo), str(i), str(calls), go],
            stdout=subprocess.PIPE, text=True) for i in range(n_clients)]
        for process in processes:
            assert process.stdout.readline().strip() == 'ready'
        start = time.time()
        pathlib.Path(go).touch()
        reports = [json.loads(process.stdout.readline()) for process in processes]
        for process in processes:
            process.wait(timeout=60.0)
    executor.shutdown(timeout_sec=5.0)
    server_executor.shutdown(timeout_sec=5.0)
    server_thread.join(timeout=5.0)
    client_node.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=context)
    answered = sum(r['answered'] for r in reports)
    total = max(r['last'] for r in reports) - start
    print(f'\nRe-plans of a cached object at new mesh poses, {name} ({len(faces)} faces): '
          f'{n_clients} client processes x {calls} concurrent calls (client QoS depth 100)')
    print(f'cold plan (node time) {cold.time_total:.3f} s; {answered}/{n_clients * calls} '
          f'answered with grasps; all answered {total:.3f} s after the start (target <= 2 s)')


def burst_table(rounds, calls=50, n_clients=5):
    """
    Print how many responses of a burst of calls arrive, by the clients' QoS history depth.

    The node has its own context (participant); each round creates ``n_clients`` client nodes
    in a second context, each calls right after ``wait_for_service()`` (no warm-up), and the
    ``calls`` calls (cheap ones: no mesh, answered at once with RESULT_NO_MESH) are spread over
    them. A call unanswered 5 s after the others is lost.
    """
    server_context, client_context = Context(), Context()
    rclpy.init(context=server_context)
    rclpy.init(context=client_context)
    node = GraspPlannerNode(context=server_context, parameter_overrides=[
        Parameter('publish_markers', value=False)])
    server_executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS,
                                            context=server_context)
    server_executor.add_node(node)
    server_thread = threading.Thread(target=server_executor.spin, daemon=True)
    server_thread.start()
    executor = MultiThreadedExecutor(num_threads=4, context=client_context)
    rows = []
    try:
        for depth in (10, 100):
            lost = sent = unsent = 0
            for round_index in range(rounds):
                nodes, clients = [], []
                for i in range(n_clients):
                    client_node = rclpy.create_node(f'burst_{depth}_{round_index}_{i}',
                                                    context=client_context)
                    executor.add_node(client_node)
                    client = client_node.create_client(
                        PlanGrasps, 'plan_grasps', qos_profile=QoSProfile(
                            depth=depth, reliability=ReliabilityPolicy.RELIABLE))
                    assert client.wait_for_service(timeout_sec=10.0)
                    nodes.append(client_node)
                    clients.append(client)
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter('always')
                    futures = [clients[k % n_clients].call_async(plan_request(object_id='x'))
                               for k in range(calls)]
                    end = time.monotonic() + 5.0
                    while time.monotonic() < end and not all(f.done() for f in futures):
                        executor.spin_once(timeout_sec=0.05)
                unsent += sum('failed to send response' in str(w.message) for w in caught)
                sent += calls
                lost += sum(not f.done() for f in futures)
                for client_node in nodes:
                    executor.remove_node(client_node)
                    client_node.destroy_node()
            rows.append((depth, sent, lost, unsent))
    finally:
        executor.shutdown(timeout_sec=5.0)
        server_executor.shutdown(timeout_sec=5.0)
        server_thread.join(timeout=5.0)
        node.destroy_node()
        rclpy.shutdown(context=client_context)
        rclpy.shutdown(context=server_context)
    print(f'\nBurst of {calls} calls from {n_clients} new clients in another participant '
          f'(the reader of every client receives the responses to all clients), {rounds} rounds')
    print(f'{"client QoS depth":>16s} {"calls":>7s} {"lost":>6s} {"lost %":>7s} '
          f'{"rmw send timeouts":>18s}')
    for depth, sent, lost, unsent in rows:
        print(f'{depth:16d} {sent:7d} {lost:6d} {100.0 * lost / sent:7.1f} {unsent:18d}')


def main():
    """Run the benchmark and print its tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--mesh', default=str(SHARED_MESH))
    parser.add_argument('--skip-conversion', action='store_true')
    parser.add_argument('--skip-round-trip', action='store_true')
    parser.add_argument('--burst-rounds', type=int, default=5,
                        help='rounds of the burst table per QoS depth (0 skips it)')
    args = parser.parse_args()
    print(machine())
    if not args.skip_conversion:
        conversion_table(args.repeats)
    if not args.skip_round_trip:
        vertices, faces, name = load_mesh(args.mesh)
        round_trip_table(vertices, faces, name, args.repeats)
        replan_burst_table(vertices, faces, name)
    if args.burst_rounds > 0:
        burst_table(args.burst_rounds)


if __name__ == '__main__':
    main()
