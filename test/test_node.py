"""In-process tests of the grasp_planner node: private Context, executors, real planner."""

import threading
import time

from geometry_msgs.msg import Point
from msg_adapters.markers import NS_GRASPS
from msg_adapters.markers import NS_REGIONS
from msg_adapters.markers import NS_SURFACES
from msg_adapters.meshes import mesh_cdr
from msg_adapters.responses import response_arrays
from msg_adapters.services import plan_request
import numpy as np
import pytest
from quadgrasp_core import decomposition as core_decomposition
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.grasping import planner as core_planner
from quadgrasp_core.grasping.candidates import evaluate as candidate_stage
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.gripper import DEFAULT_GRIPPER
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation.shapes import builtin_object
from quadgrasp_core.presentation.shapes import sphere
from quadgrasp_core.tolerances import QUALITY_TIE_RELATIVE
from quadgrasp_interfaces.srv import PlanGrasps
from quadgrasp_ros.grasp_planner import GraspPlannerNode
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from scipy.spatial.transform import Rotation
from shape_msgs.msg import Mesh
from shape_msgs.msg import MeshTriangle
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

R = PlanGrasps.Response
# Object of the round-trip tests: small, with cylinder and plane regions, fast to plan.
OBJECT = 'can'
# Limits of the node under test (small, so that "too large" is cheap to provoke).
MAX_FACES = 20000
CALL_TIMEOUT = 120.0
# QoS of the burst test's clients. rmw_fastrtps has one reply topic per service: every client's
# response reader receives the responses to all clients of the service and drops the others'
# only when it takes them, so its history must hold the whole burst (50), not only its own 10.
# With the default services QoS (keep last 10) about 10 % of such a burst's responses are lost
# across participants (measured; the server sends them all), without any warning.
CLIENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Harness:
    """
    A private context with the planner node, a client node and a marker listener.

    Each harness has its own namespace: harnesses share the DDS domain, and a planner of one
    would otherwise also receive (and later answer, to clients long gone) the requests of
    another harness's clients, which rmw_fastrtps reports as "failed to send response".
    """

    count = 0

    def __init__(self, overrides=(), publish_first=None):
        Harness.count += 1
        self.namespace = f'/harness_{Harness.count}'
        self.context = Context()
        rclpy.init(context=self.context)
        self.client_node = rclpy.create_node('planner_test_client', context=self.context,
                                             namespace=self.namespace)
        self.mesh_publisher = self.client_node.create_publisher(Mesh, 'mesh', LATCHED)
        if publish_first is not None:
            # Published before the planner exists: only a transient-local reader gets it.
            self.mesh_publisher.publish(mesh_cdr(*publish_first))
        self.markers = []
        self._marker_event = threading.Condition()
        self.client_node.create_subscription(
            MarkerArray, 'clusters', self._on_markers, LATCHED)
        self.node = GraspPlannerNode(
            context=self.context, namespace=self.namespace,
            parameter_overrides=[Parameter('max_mesh_faces', value=MAX_FACES)] + list(overrides))
        self.client = self.client_node.create_client(PlanGrasps, 'plan_grasps')
        self.executor = MultiThreadedExecutor(num_threads=8, context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client_node)
        assert self.client.wait_for_service(timeout_sec=10.0)

    def _on_markers(self, msg):
        with self._marker_event:
            self.markers.append(msg)
            self._marker_event.notify_all()

    def call(self, request, client=None):
        """Send a request and spin until its response arrives."""
        future = (client or self.client).call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=CALL_TIMEOUT)
        assert future.done(), 'the service did not answer in time'
        return future.result()

    def spin_until(self, condition, timeout=30.0):
        """Spin until condition() is true; return whether it became true."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def close(self):
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        self.client_node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope='module')
def harness():
    h = Harness()
    yield h
    h.close()


@pytest.fixture(scope='module')
def mesh():
    return builtin_object(OBJECT)


def _homogeneous(position, rotation):
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, position
    return matrix


def test_round_trip_matches_the_core_planner_under_mesh_pose(harness, mesh):
    vertices, faces = mesh
    position = np.array([0.4, -0.1, 0.75])
    quaternion = Rotation.from_euler('zyx', [30.0, -20.0, 10.0], degrees=True).as_quat()
    response = harness.call(plan_request(
        vertices, faces, frame_id='table', mesh_position=position,
        mesh_quaternion=2.0 * quaternion))  # not unit: the node normalises it
    assert response.success, response.message
    assert response.result_code == R.RESULT_SUCCESS
    assert response.grasps.header.frame_id == 'table'
    # The node's gravity is -z of the header frame: in the mesh frame, R^T (0, 0, -1); the
    # weight (and so the default ranking by robustness) depends on it.
    rotation = Rotation.from_quat(quaternion).as_matrix()
    expected = core_planner.plan_grasps(
        GraspableObject.from_mesh(vertices, faces), load_gripper(DEFAULT_GRIPPER),
        PlanParams(gravity=rotation.T @ np.array([0.0, 0.0, -1.0])))
    assert len(expected.grasps) > 0
    got = response_arrays(response)
    assert len(got['qualities']) == len(expected.grasps)
    mesh_pose = _homogeneous(position, Rotation.from_quat(quaternion).as_matrix())
    for i, grasp in enumerate(expected.grasps):
        world = mesh_pose @ _homogeneous(grasp.position, grasp.rotation)
        np.testing.assert_allclose(got['positions'][i], world[:3, 3], atol=1e-12)
        np.testing.assert_allclose(got['rotations'][i], world[:3, :3], atol=1e-9)
        # The node turns gravity into the mesh frame itself: round-off of 1e-16 in it moves
        # the continuous quality by about as much (relative).
        assert got['qualities'][i] == pytest.approx(grasp.quality, rel=1e-9)
        assert got['opening_widths'][i] == grasp.opening_width
        assert got['surface_ids'][i] == grasp.surface_id
        assert got['surface_types'][i] == int(grasp.surface_type)
        np.testing.assert_array_equal(got['contact_areas'][i], [c.area for c in grasp.contacts])
    # Best first; qualities equal up to round-off are ties, ranked by (surface id, candidate).
    tie = QUALITY_TIE_RELATIVE * max(response.qualities)
    assert all(a >= b - tie for a, b in zip(response.qualities, response.qualities[1:]))
    assert response.surfaces_found == expected.counts['surfaces_found']
    assert response.candidates_generated == expected.counts['candidates_generated']


def test_second_call_uses_the_cache(harness, mesh, monkeypatch):
    vertices, faces = mesh
    calls = []
    real = core_decomposition.decompose

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(core_decomposition, 'decompose', counting)
    moved = vertices + np.array([0.0, 0.0, 1e-3])  # new content: not cached yet
    first = harness.call(plan_request(moved, faces, object_id='moved'))
    second = harness.call(plan_request(moved, faces))
    third = harness.call(plan_request(object_id='moved'))  # no mesh: the object_id's
    assert first.success and second.success and third.success, first.message
    assert len(calls) == 1
    assert not first.cache_hit and first.time_decomposition > 0.0
    assert second.cache_hit and second.time_decomposition == 0.0 and third.cache_hit
    for other in (second, third):
        assert list(other.qualities) == list(first.qualities)
        assert [(p.position.x, p.orientation.w) for p in other.grasps.poses] == [
            (p.position.x, p.orientation.w) for p in first.grasps.poses]


def _markers_in(harness, frame_id):
    """Spin until a MarkerArray in frame_id arrives (markers are published asynchronously)."""
    def find():
        return next((m for m in reversed(harness.markers)
                     if len(m.markers) > 1 and m.markers[1].header.frame_id == frame_id), None)
    assert harness.spin_until(lambda: find() is not None), f'no markers in {frame_id}'
    return find()


def test_markers_arrive_with_stable_namespaces(harness, mesh):
    vertices, faces = mesh
    response = harness.call(plan_request(vertices, faces, frame_id='markers_1'))
    assert response.success
    msg = _markers_in(harness, 'markers_1')
    assert msg.markers[0].action == Marker.DELETEALL
    by_ns = {}
    for marker in msg.markers[1:]:
        assert marker.header.frame_id == 'markers_1'
        by_ns.setdefault(marker.ns, []).append(marker.id)
    assert set(by_ns) == {NS_REGIONS, NS_SURFACES, NS_GRASPS}
    assert sorted(by_ns[NS_REGIONS]) == list(range(response.surfaces_found))
    assert len(by_ns[NS_GRASPS]) == min(5, len(response.qualities))
    assert sorted(by_ns[NS_GRASPS]) == list(range(len(by_ns[NS_GRASPS])))
    assert 1 <= len(by_ns[NS_SURFACES]) <= response.surfaces_graspable
    n_region_points = sum(len(m.points) for m in msg.markers if m.ns == NS_REGIONS)
    assert n_region_points == 3 * len(faces)  # every face in exactly one region
    harness.call(plan_request(vertices, faces, frame_id='markers_2'))
    again = _markers_in(harness, 'markers_2')
    assert [(m.ns, m.id) for m in again.markers] == [(m.ns, m.id) for m in msg.markers]


def test_request_fields_change_the_result(harness, mesh):
    vertices, faces = mesh
    full = harness.call(plan_request(vertices, faces))
    assert full.success and len(full.qualities) >= 2
    zero = harness.call(plan_request(vertices, faces, mesh_quaternion=(0.0, 0.0, 0.0, 0.0)))
    assert [(p.position.x, p.orientation.z) for p in zero.grasps.poses] == [
        (p.position.x, p.orientation.z) for p in full.grasps.poses]  # all zeros = identity
    two = harness.call(plan_request(vertices, faces, max_grasps=2))
    assert list(two.qualities) == list(full.qualities)[:2]
    # min_quality bounds the epsilon (qualities hold the ranking metric's values).
    best = max(full.epsilons)
    strict = harness.call(plan_request(vertices, faces, min_quality=best * 0.999))
    assert strict.success and all(q >= best * 0.999 for q in strict.epsilons)
    impossible = harness.call(plan_request(vertices, faces, min_quality=best * 2.0))
    assert not impossible.success
    assert impossible.result_code == R.RESULT_NO_FEASIBLE_GRASP, impossible.message
    assert impossible.rejected_quality > 0
    narrow = harness.call(plan_request(vertices, faces, max_opening=0.01))
    assert narrow.rejected_opening > full.rejected_opening
    only_planes = harness.call(plan_request(vertices, faces, surface_types=[R.SURFACE_PLANE]))
    assert all(t == R.SURFACE_PLANE for t in only_planes.surface_types)
    none = harness.call(plan_request(vertices, faces, surface_types=[R.SURFACE_ELLIPTIC_CONE]))
    assert none.result_code == R.RESULT_NO_SUITABLE_SURFACE, none.message


def test_parameters_change_the_result_and_bad_values_are_rejected(harness, mesh):
    vertices, faces = mesh
    node = harness.node
    baseline = harness.call(plan_request(vertices, faces))
    assert node.set_parameters([Parameter('max_grasps', value=1)])[0].successful
    try:
        one = harness.call(plan_request(vertices, faces))
        assert list(one.qualities) == list(baseline.qualities)[:1]
    finally:
        node.set_parameters([Parameter('max_grasps', value=10)])
    result = node.set_parameters([Parameter('gripper', value='no_such_gripper')])[0]
    assert not result.successful and 'unknown gripper preset' in result.reason
    result = node.set_parameters([Parameter('gripper_overrides.pad_width', value=0.5)])[0]
    assert not result.successful and 'finger_width' in result.reason
    result = node.set_parameters([Parameter('metric', value='l2')])[0]
    assert not result.successful
    result = node.set_parameters([Parameter('max_grasps', value=0)])[0]
    assert not result.successful
    assert node.get_parameter('gripper').value == DEFAULT_GRIPPER
    again = harness.call(plan_request(vertices, faces))
    assert list(again.qualities) == list(baseline.qualities)


def test_constructor_rejects_bad_overrides():
    context = Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(Exception, match='unknown gripper preset'):
            GraspPlannerNode(context=context,
                             parameter_overrides=[Parameter('gripper', value='nope')])
    finally:
        rclpy.shutdown(context=context)


def _bad_requests(vertices, faces):
    """Yield (name, request, expected result code) for each kind of bad input."""
    nan_mesh = vertices.copy()
    nan_mesh[5] = np.nan
    yield 'empty mesh, none received', plan_request(), R.RESULT_NO_MESH
    yield 'unknown object id', plan_request(object_id='never-sent'), R.RESULT_NO_MESH
    request = plan_request(vertices, faces)
    request.mesh.vertices[3].y = float('nan')
    yield 'NaN coordinate', request, R.RESULT_INVALID_MESH
    request = plan_request(vertices, faces)
    request.mesh.triangles[7].vertex_indices[1] = len(vertices) + 10
    yield 'index out of range', request, R.RESULT_INVALID_MESH
    request = plan_request(vertices, faces)
    request.mesh.vertices = request.mesh.vertices[:2]
    yield 'too few vertices', request, R.RESULT_INVALID_MESH
    big_v, big_f = builtin_object('sphere')
    big_f = np.tile(big_f, (MAX_FACES // len(big_f) + 1, 1))
    yield 'too large', plan_request(big_v, big_f), R.RESULT_MESH_TOO_LARGE
    request = plan_request(vertices, faces)
    request.mesh.vertices = request.mesh.vertices * (3 * MAX_FACES // len(vertices) + 1)
    yield 'too many vertices', request, R.RESULT_MESH_TOO_LARGE
    yield 'NaN override', plan_request(vertices, faces, pad_width=float('nan')), \
        R.RESULT_INVALID_REQUEST
    yield 'infinite override', plan_request(vertices, faces, max_opening=float('inf')), \
        R.RESULT_INVALID_REQUEST
    yield 'inconsistent override', plan_request(vertices, faces, pad_width=0.5), \
        R.RESULT_INVALID_REQUEST
    request = plan_request(vertices, faces)
    request.mesh_pose.orientation.x = float('nan')
    yield 'NaN quaternion', request, R.RESULT_INVALID_REQUEST
    request = plan_request(vertices, faces)
    request.surface_types = [42]
    yield 'unknown surface type', request, R.RESULT_INVALID_REQUEST
    yield 'negative min_quality', plan_request(vertices, faces, min_quality=-1.0), \
        R.RESULT_INVALID_REQUEST
    flat = np.column_stack([vertices[:, :2], np.zeros(len(vertices))])
    yield 'degenerate (flat) mesh', plan_request(flat[:, [0, 0, 2]], faces), \
        R.RESULT_INVALID_MESH


def test_every_bad_input_gets_its_result_code(mesh):
    vertices, faces = mesh
    harness = Harness()
    try:
        for name, request, code in _bad_requests(vertices, faces):
            response = harness.call(request)
            assert not response.success, name
            assert response.result_code == code, f'{name}: {response.message}'
            assert response.message, name
            assert len(response.grasps.poses) == 0
        good = harness.call(plan_request(vertices, faces))
        assert good.success, good.message
    finally:
        harness.close()


def test_the_cache_is_bounded(harness, mesh):
    vertices, faces = mesh
    node = harness.node
    # A cached plan keeps its object (and answers from it) after the object's own entry
    # is dropped: bound both.
    assert node.set_parameters([Parameter('cache_size', value=1),
                                Parameter('plan_cache_size', value=1)])[0].successful
    try:
        first, second = vertices * 1.02, vertices * 1.03
        assert not harness.call(plan_request(first, faces)).cache_hit
        assert harness.call(plan_request(first, faces)).cache_hit
        assert not harness.call(plan_request(second, faces)).cache_hit
        assert len(node._service_core._caches.objects) == 1
        assert not harness.call(plan_request(first, faces)).cache_hit  # evicted
    finally:
        node.set_parameters([Parameter('cache_size', value=8),
                             Parameter('plan_cache_size', value=64)])


def test_timeout_and_internal_error_keep_the_node_answering(harness, mesh, monkeypatch):
    vertices, faces = mesh
    fresh = vertices * 1.01  # not in the cache
    timed_out = harness.call(plan_request(fresh, faces, timeout=1e-6))
    assert timed_out.result_code == R.RESULT_TIMED_OUT, timed_out.message
    assert 'timeout' in timed_out.message

    def broken(*args, **kwargs):
        raise RuntimeError('simulated failure inside the planner')

    monkeypatch.setattr(candidate_stage, 'evaluate_candidates', broken)
    failed = harness.call(plan_request(vertices * 1.005, faces))  # not planned before
    assert failed.result_code == R.RESULT_INTERNAL_ERROR
    assert 'simulated failure inside the planner' in failed.message
    monkeypatch.undo()
    good = harness.call(plan_request(fresh, faces))
    assert good.success, good.message


def test_latched_topic_mesh_is_received_and_used(mesh):
    vertices, faces = mesh
    harness = Harness(publish_first=(vertices, faces))
    try:
        assert harness.spin_until(lambda: harness.node._service_core._topic_mesh is not None)
        response = harness.call(plan_request(frame_id='object'))
        assert response.success, response.message
        inline = harness.call(plan_request(vertices, faces, frame_id='object'))
        assert inline.cache_hit  # the topic mesh's decomposition was cached
        assert list(inline.qualities) == list(response.qualities)
        # Markers of the topic mesh (regions only) come in marker_frame.
        topic_markers = _markers_in(harness, 'object')
        assert {m.ns for m in topic_markers.markers[1:]} >= {NS_REGIONS}
    finally:
        harness.close()


def _next_topic_mesh(harness, previous, timeout=30.0):
    """Spin until the node stores a topic mesh other than the object previous; return it."""
    service = harness.node._service_core
    assert harness.spin_until(
        lambda: service._topic_mesh is not None and service._topic_mesh is not previous, timeout)
    return service._topic_mesh


def _no_new_topic_mesh(harness, current):
    """Return True when no other topic mesh is stored within a second (no second copy)."""
    service = harness.node._service_core
    return not harness.spin_until(lambda: service._topic_mesh is not current, timeout=1.0)


def test_default_qos_publishers_are_received_and_latched_copies_handled_once(mesh):
    vertices, faces = mesh
    other_v, other_f = builtin_object('ellipsoid')
    harness = Harness()
    try:
        # A publisher with the default QoS (volatile), as ros2 topic pub or most nodes use.
        plain = harness.client_node.create_publisher(Mesh, 'mesh', 10)
        assert harness.spin_until(lambda: plain.get_subscription_count() >= 1)
        plain.publish(mesh_cdr(other_v, other_f))
        first = _next_topic_mesh(harness, None)
        assert first.digest == mesh_digest(other_v, other_f)
        assert _no_new_topic_mesh(harness, first)
        from_topic = harness.call(plan_request())
        inline = harness.call(plan_request(other_v, other_f))
        assert from_topic.success and inline.cache_hit, from_topic.message
        assert list(from_topic.qualities) == list(inline.qualities)
        # A latched publisher's new mesh reaches both readers: it is handled once.
        assert harness.spin_until(lambda: harness.mesh_publisher.get_subscription_count() >= 2)
        harness.mesh_publisher.publish(mesh_cdr(vertices, faces))
        second = _next_topic_mesh(harness, first)
        assert second.digest == mesh_digest(vertices, faces)
        assert _no_new_topic_mesh(harness, second)
        # The same content published again (a new message) is the last mesh again, from
        # either publisher.
        plain.publish(mesh_cdr(other_v, other_f))
        third = _next_topic_mesh(harness, second)
        assert third.digest == first.digest
        harness.mesh_publisher.publish(mesh_cdr(other_v, other_f))
        fourth = _next_topic_mesh(harness, third)
        assert fourth.digest == first.digest
        assert _no_new_topic_mesh(harness, fourth)
        assert harness.call(plan_request()).cache_hit  # decomposed once, then cached
    finally:
        harness.close()


def test_bad_topic_meshes_are_reported_and_replaced(mesh):
    vertices, faces = mesh
    harness = Harness()
    try:
        bad = vertices.copy()
        bad[0, 2] = np.inf
        broken = Mesh()
        broken.triangles = [MeshTriangle(vertex_indices=[int(i) for i in f]) for f in faces]
        broken.vertices = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in bad]
        harness.mesh_publisher.publish(broken)
        service = harness.node._service_core
        assert harness.spin_until(lambda: service._topic_mesh is not None)
        response = harness.call(plan_request())
        assert response.result_code == R.RESULT_INVALID_MESH, response.message
        assert 'NaN or infinite' in response.message
        big_v, big_f = builtin_object('sphere')
        harness.mesh_publisher.publish(
            mesh_cdr(big_v, np.tile(big_f, (MAX_FACES // len(big_f) + 1, 1))))
        assert harness.spin_until(
            lambda: 'max_mesh_faces' in str(service._topic_error))
        response = harness.call(plan_request())
        assert response.result_code == R.RESULT_MESH_TOO_LARGE, response.message
        harness.mesh_publisher.publish(mesh_cdr(vertices, faces))
        assert harness.spin_until(lambda: harness.node._service_core._topic_mesh is not None)
        response = harness.call(plan_request())
        assert response.success, response.message
    finally:
        harness.close()


def test_a_long_decomposition_does_not_block_other_work(mesh, monkeypatch):
    vertices, faces = mesh
    slow_v, slow_f = sphere(radius=0.03)  # fits the 85 mm gripper with its stroke margin
    other_v, other_f = builtin_object('ellipsoid')
    release = threading.Event()
    real = core_decomposition.decompose

    def slow(v, f, params=None, **kwargs):
        # The sphere's decomposition "takes long": it waits until the test releases it.
        if len(v) == len(slow_v) and np.array_equal(v, slow_v):
            release.wait(CALL_TIMEOUT)
        return real(v, f, params, **kwargs)

    monkeypatch.setattr(core_decomposition, 'decompose', slow)
    harness = Harness()
    try:
        slow_call = harness.client.call_async(plan_request(slow_v, slow_f, timeout=CALL_TIMEOUT))
        objects = harness.node._service_core._caches.objects
        assert harness.spin_until(lambda: len(objects) == 1, timeout=10.0)
        # Another call is answered while the sphere is still decomposing ...
        response = harness.call(plan_request(vertices, faces))
        assert response.success, response.message
        # ... and a mesh published meanwhile is received, decomposed and used.
        harness.mesh_publisher.publish(mesh_cdr(other_v, other_f))
        assert harness.spin_until(lambda: harness.node._service_core._topic_mesh is not None)
        from_topic = harness.call(plan_request())
        assert from_topic.success, from_topic.message
        assert from_topic.surfaces_found == harness.call(
            plan_request(other_v, other_f)).surfaces_found
        assert not slow_call.done()
        release.set()
        harness.executor.spin_until_future_complete(slow_call, timeout_sec=CALL_TIMEOUT)
        assert slow_call.done() and slow_call.result().success, slow_call.result().message
    finally:
        release.set()
        harness.close()


def test_fifty_concurrent_calls_from_several_clients(harness, recwarn):
    objects = {name: builtin_object(name) for name in ('can', 'ellipsoid')}
    expected = {}
    for name, (vertices, faces) in objects.items():
        response = harness.call(plan_request(vertices, faces))
        assert response.success, response.message
        expected[name] = response_arrays(response)
    # The clients live in a second context (their own DDS participant, as client nodes of
    # other processes do), are created now and call right after wait_for_service(), with no
    # warm-up call; the planner is spun meanwhile by its own executor thread.
    stop = threading.Event()

    def spin_planner():
        while not stop.is_set():
            harness.executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin_planner, daemon=True)
    spinner.start()
    context = Context()
    rclpy.init(context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    clients, nodes = [], []
    try:
        for i in range(5):
            node = rclpy.create_node(f'concurrent_client_{i}', context=context,
                                     namespace=harness.namespace)
            nodes.append(node)
            executor.add_node(node)
            client = node.create_client(PlanGrasps, 'plan_grasps', qos_profile=CLIENT_QOS)
            assert client.wait_for_service(timeout_sec=10.0)
            clients.append(client)
        futures = []
        for k in range(50):
            name = ('can', 'ellipsoid')[k % 2]
            shift = np.array([0.01 * k, 0.0, 0.0])
            # A long budget: 50 calls queue on two cores; what is checked is that every one
            # is answered with the grasps of one call, not how fast (test_deadlines does).
            request = plan_request(*objects[name], mesh_position=shift, max_grasps=3,
                                   timeout=60.0)
            futures.append((name, shift, clients[k % 5].call_async(request)))
        end = time.monotonic() + CALL_TIMEOUT
        while time.monotonic() < end and not all(f.done() for _, _, f in futures):
            executor.spin_once(timeout_sec=0.05)
        done = sum(f.done() for _, _, f in futures)
        unsent = [str(w.message) for w in recwarn if 'failed to send response' in str(w.message)]
        assert done == len(futures), (
            f'{len(futures) - done} of {len(futures)} calls unanswered; rmw warnings: {unsent}')
        for name, shift, future in futures:
            got = response_arrays(future.result())
            reference = expected[name]
            np.testing.assert_allclose(got['positions'], reference['positions'][:3] + shift,
                                       atol=1e-12)
            np.testing.assert_array_equal(got['qualities'], reference['qualities'][:3])
    finally:
        stop.set()
        spinner.join(timeout=10.0)
        executor.shutdown(timeout_sec=5.0)
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)


def _triangle_soup(n_faces, seed):
    """Return a random triangle soup (issue 13): one plane region per face, costly rays."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(3 * n_faces, 3)) * 0.05, np.arange(3 * n_faces).reshape(-1, 3)


def test_a_burst_of_expensive_requests_does_not_lock_out_cheap_ones(mesh):
    harness = Harness()
    try:
        vertices, faces = mesh
        assert harness.call(plan_request(vertices, faces)).success  # object cached
        soups = [_triangle_soup(5000, seed) for seed in range(4)]
        # The soups' decompositions first (cached even though these calls time out).
        for soup in soups:
            response = harness.call(plan_request(*soup, timeout=0.01))
            assert response.result_code == R.RESULT_TIMED_OUT, response.message
        objects = harness.node._service_core._caches.objects
        assert harness.spin_until(
            lambda: all(entry.future.done() for entry in objects.values()), timeout=60.0)
        # The burst: four plans of about 12 s each, with a 1.5 s budget.
        burst = [harness.client.call_async(plan_request(*soup, timeout=1.5)) for soup in soups]
        during = harness.client.call_async(plan_request(vertices, faces, min_quality=4e-6))
        end = time.monotonic() + CALL_TIMEOUT
        while time.monotonic() < end and not all(f.done() for f in burst + [during]):
            harness.executor.spin_once(timeout_sec=0.01)
        assert all(f.done() for f in burst + [during])
        assert during.result().success, during.result().message
        for future in burst:
            assert future.result().result_code == R.RESULT_TIMED_OUT, future.result().message
        # The burst's plans have stopped with their answers (within the planner's deadline
        # checks): every planning thread is free again, so nothing left over competes with the
        # next request. (No timing is asserted: CI machines are shared.)
        service = harness.node._service_core
        assert harness.spin_until(lambda: service._planners.idle == 4, timeout=1.0)
        # Right after the burst: a cheap request is planned anew and answered.
        response = harness.call(plan_request(vertices, faces, min_quality=5e-6))
        assert response.success, response.message
    finally:
        harness.close()


def test_sigterm_during_a_decomposition_exits_cleanly(repo_root, tmp_path):
    # Issue 13: rclpy's SIGTERM handler shut the context down while a callback was still to log
    # its answer ("Failed to publish log message to rosout: publisher's context is invalid").
    import signal
    from test_node_process import slow_node_decomposing, STOP_TIMEOUT
    process = slow_node_decomposing(repo_root, tmp_path)
    try:
        start = time.monotonic()
        process.process.send_signal(signal.SIGTERM)
        process.process.wait(timeout=STOP_TIMEOUT + 3.0)
        assert time.monotonic() - start < STOP_TIMEOUT, process.log()
        assert process.process.returncode == 0, process.log()
        log = process.log()
        assert 'the node is shutting down' in log, log  # the waiting call was answered
        assert 'Failed to publish' not in log and 'context is invalid' not in log, log
    finally:
        process.close()
