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
3. Responses lost in bursts of 50 calls from 5 new client nodes in another participant, by the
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
from rclpy.serialization import deserialize_message  # noqa: E402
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


def round_trip_table(vertices, faces, name, repeats):
    """Print the service round trip over the core planner's own time (medians, same process)."""
    gripper = load_gripper()
    params = core_planner.PlanParams()
    # Warm up (numba caches, imports) on other content, so neither side pays it.
    core_planner.plan_grasps(vertices * 1.5, faces, gripper, params)

    # As in deployment: the node spun by main()'s MultiThreadedExecutor (here in a thread),
    # the client on its own SingleThreadedExecutor.
    context = Context()
    rclpy.init(context=context)
    node = GraspPlannerNode(context=context, parameter_overrides=[
        Parameter('publish_markers', value=False)])
    # Baseline: a PlanGrasps service that answers at once, on the node's executor.
    noop_node = rclpy.create_node('bench_noop', context=context)
    noop_node.create_service(PlanGrasps, 'noop_plan_grasps', lambda request, response: response,
                             callback_group=ReentrantCallbackGroup())
    server_executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS, context=context)
    server_executor.add_node(node)
    server_executor.add_node(noop_node)
    server_thread = threading.Thread(target=server_executor.spin, daemon=True)
    server_thread.start()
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
            result = core_planner.plan_grasps(shifted, faces, gripper, params)
            record('core cold', time.perf_counter() - start)
            shifted = vertices + (k + 1) * 2e-9
            request = plan_request(shifted, faces, timeout=600.0)
            start = time.perf_counter()
            response = call(request)
            record('rt cold', time.perf_counter() - start)
            record('node cold', response.time_total)
            assert response.success and not response.cache_hit, response.message
        decomposition = result.decomposition
        start = time.perf_counter()
        request = plan_request(vertices, faces, object_id='bench', timeout=600.0)
        record('build', time.perf_counter() - start)
        call(request)
        by_id = plan_request(object_id='bench', timeout=600.0)
        for _ in range(repeats):
            start = time.perf_counter()
            core_planner.plan_grasps(vertices, faces, gripper, params,
                                     decomposition=decomposition)
            record('core cached', time.perf_counter() - start)
            start = time.perf_counter()
            call(by_id, noop)
            record('rt noop', time.perf_counter() - start)
            start = time.perf_counter()
            data = serialize_message(request)
            record('serialize', time.perf_counter() - start)
            start = time.perf_counter()
            deserialize_message(data, PlanGrasps.Request)
            record('deserialize', time.perf_counter() - start)
            for key, req in (('mesh', request), ('id', by_id)):
                start = time.perf_counter()
                response = call(req)
                record(f'rt {key}', time.perf_counter() - start)
                record(f'node {key}', response.time_total)
                record(f'plan {key}', response.time_postures + response.time_quality)
                assert response.cache_hit and response.success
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
        ('core: plan_grasps() cold (decomposition inside)', med['core cold']),
        ('core: plan_grasps() with the cached decomposition', med['core cached']),
        ('client: build the request (arrays -> Mesh object)', med['build']),
        ('round trip cold (new mesh, decomposition included)', med['rt cold']),
        ('round trip cached, mesh in the request', med['rt mesh']),
        ('round trip cached, by object_id (no mesh sent)', med['rt id']),
        ('  of which planner (time_postures + time_quality)', med['plan id']),
        ('  of which node callback outside the planner', med['node id'] - med['plan id']),
        ('  of which transport + executor (round trip - time_total)',
         med['rt id'] - med['node id']),
        ('baseline: round trip of a no-op PlanGrasps service', med['rt noop']),
        ('ROS layer, by object_id (round trip - planner)', med['rt id'] - med['plan id']),
        ('ROS layer over the no-op baseline (by object_id)',
         med['rt id'] - med['plan id'] - med['rt noop']),
        ('rclpy: serialize the request with mesh (client side)', med['serialize']),
        ('rclpy: deserialize the request with mesh (node side)', med['deserialize']),
        ('ROS layer + mesh conversion/transport (mesh in request)',
         med['rt mesh'] - med['plan mesh']),
        ('ROS layer cold (round trip cold - core cold)', med['rt cold'] - med['core cold']),
    ]
    for label, seconds in table:
        print(f'{label:62s} {seconds:9.4f}')
    print(f'ratio round trip / core: cold {med["rt cold"] / med["core cold"]:.3f}, cached by '
          f'object_id {med["rt id"] / med["core cached"]:.3f}, cached with mesh '
          f'{med["rt mesh"] / med["core cached"]:.3f}')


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
    if args.burst_rounds > 0:
        burst_table(args.burst_rounds)


if __name__ == '__main__':
    main()
