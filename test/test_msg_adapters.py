"""Tests of msg_adapters: meshes, poses, markers and service messages."""

import math
import os
import subprocess
import sys
import types

from geometry_msgs.msg import Point
from geometry_msgs.msg import Pose
from geometry_msgs.msg import Quaternion
from msg_adapters.markers import delete_all_marker
from msg_adapters.markers import gripper_outline
from msg_adapters.markers import marker_array
from msg_adapters.markers import NS_GRASPS
from msg_adapters.markers import NS_REGIONS
from msg_adapters.markers import NS_SURFACES
from msg_adapters.markers import region_marker
from msg_adapters.markers import surface_marker
from msg_adapters.markers import triangle_points
from msg_adapters.meshes import mesh_arrays
from msg_adapters.meshes import mesh_arrays_from_cdr
from msg_adapters.meshes import mesh_cdr
from msg_adapters.meshes import mesh_msg
from msg_adapters.poses import pose_array_arrays
from msg_adapters.poses import pose_array_msg
from msg_adapters.poses import pose_from_msg
from msg_adapters.poses import quaternion_from_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import rotation_matrices
from msg_adapters.poses import transformed_poses
from msg_adapters.responses import fill_response
from msg_adapters.responses import response_arrays
from msg_adapters.services import duration_msg
from msg_adapters.services import plan_request
from msg_adapters.services import request_gripper_overrides
from msg_adapters.services import request_min_quality
from msg_adapters.services import request_surface_types
from msg_adapters.services import request_timeout
import numpy as np
import pytest
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import GripperError
from quadgrasp_core.errors import MeshError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_core.serving.requests import PlanOutcome
from quadgrasp_interfaces.srv import PlanGrasps
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation
from shape_msgs.msg import Mesh
from shape_msgs.msg import MeshTriangle
from std_msgs.msg import Header
from visualization_msgs.msg import Marker


def _tetrahedron():
    vertices = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return vertices, faces


def _random_mesh(n_vertices, n_faces, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_vertices, 3)), rng.integers(0, n_vertices, size=(n_faces, 3))


# ---- meshes ----

@pytest.mark.parametrize('n_faces', [1, 2, 7, 1000])
def test_mesh_cdr_equals_rclpy_serialization(n_faces):
    # The hand-built CDR bytes must be byte-identical to rclpy's own serializer (padding of the
    # vertex sequence differs for odd and even triangle counts).
    vertices, faces = _random_mesh(50, n_faces, seed=n_faces)
    msg = Mesh()
    msg.triangles = [MeshTriangle(vertex_indices=[int(i) for i in f]) for f in faces]
    msg.vertices = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices]
    reference = serialize_message(msg)
    ours = mesh_cdr(vertices, faces)
    assert len(ours) == len(reference)
    # Padding bytes are unspecified in CDR; compare everything else through the decoder.
    decoded = deserialize_message(ours, Mesh)
    np.testing.assert_array_equal(
        [(p.x, p.y, p.z) for p in decoded.vertices], vertices)
    np.testing.assert_array_equal([t.vertex_indices for t in decoded.triangles], faces)


@pytest.mark.parametrize('n_faces', [1, 2, 7, 1000])
def test_mesh_arrays_from_rclpy_bytes_and_objects(n_faces):
    vertices, faces = _random_mesh(60, n_faces, seed=10 + n_faces)
    msg = mesh_msg(vertices, faces)
    got_v, got_f = mesh_arrays(msg)
    np.testing.assert_array_equal(got_v, vertices)
    np.testing.assert_array_equal(got_f, faces)
    assert got_v.dtype == np.float64 and got_f.dtype == np.int64
    got_v, got_f = mesh_arrays_from_cdr(serialize_message(msg))
    np.testing.assert_array_equal(got_v, vertices)
    np.testing.assert_array_equal(got_f, faces)


def test_mesh_arrays_from_cdr_rejects_truncated_bytes():
    data = mesh_cdr(*_tetrahedron())
    for cut in (3, 11, 20, len(data) - 1):
        with pytest.raises(MeshError, match='truncated|at least 12 bytes'):
            mesh_arrays_from_cdr(data[:cut])


def _checked(arrays):
    """Return message arrays through the core's intake check (the node's one validation)."""
    return validated_mesh_arrays(*arrays, all_vertices_finite=True)


def test_mesh_validation_messages():
    vertices, faces = _tetrahedron()
    with pytest.raises(MeshError, match='no triangles'):
        _checked(mesh_arrays(Mesh()))
    with pytest.raises(MeshError, match='no triangles'):
        mesh_cdr(vertices, np.zeros((0, 3), dtype=int))
    bad = vertices.copy()
    bad[2, 1] = np.nan
    with pytest.raises(MeshError, match='1 mesh vertices have NaN or infinite.*vertex 2'):
        _checked(mesh_arrays(mesh_msg_unchecked(bad, faces)))
    bad[2, 1] = np.inf
    with pytest.raises(MeshError, match='NaN or infinite'):
        _checked(mesh_arrays_from_cdr(serialize_message(mesh_msg_unchecked(bad, faces))))
    out_of_range = faces.copy()
    out_of_range[3, 2] = 4
    with pytest.raises(MeshError, match=r'triangle 3 = \[1, 2, 4\]'):
        _checked(mesh_arrays(mesh_msg_unchecked(vertices, out_of_range)))
    with pytest.raises(MeshError, match=r'shape \(n, 3\)'):
        mesh_cdr(vertices[:, :2], faces)
    with pytest.raises(MeshError, match='integer'):
        mesh_cdr(vertices, faces + 0.5)


def mesh_msg_unchecked(vertices, faces):
    """Return a Mesh message without validation (to build malformed messages)."""
    msg = Mesh()
    msg.triangles = [MeshTriangle(vertex_indices=[int(i) for i in f]) for f in faces]
    msg.vertices = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices]
    return msg


def test_mesh_digest_depends_on_content():
    vertices, faces = _tetrahedron()
    assert mesh_digest(vertices, faces) == mesh_digest(vertices.copy(), faces.copy())
    moved = vertices.copy()
    moved[0, 0] += 1e-12
    assert mesh_digest(moved, faces) != mesh_digest(vertices, faces)
    assert mesh_digest(vertices, faces[:, ::-1]) != mesh_digest(vertices, faces)


# ---- poses ----

def test_rotations_match_scipy_both_ways():
    q = Rotation.random(200, random_state=3).as_quat()  # (x, y, z, w)
    np.testing.assert_allclose(rotation_matrices(q), Rotation.from_quat(q).as_matrix(),
                               atol=1e-14)
    got = quaternions_from_matrices(Rotation.from_quat(q).as_matrix())
    expected = q * np.where(q[:, 3:] < 0, -1.0, 1.0)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # Rotations by 180 degrees (w = 0) exercise the x, y and z branches.
    for axis in np.eye(3):
        matrix = Rotation.from_rotvec(np.pi * axis).as_matrix()
        np.testing.assert_allclose(rotation_matrices(quaternions_from_matrices(matrix)), matrix,
                                   atol=1e-14)


def test_quaternion_conventions():
    np.testing.assert_array_equal(
        quaternion_from_msg(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)), [0, 0, 0, 1])
    np.testing.assert_allclose(
        quaternion_from_msg(Quaternion(x=0.0, y=0.0, z=2.0, w=2.0)),
        [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    with pytest.raises(ParameterError, match='NaN or infinite'):
        quaternion_from_msg(Quaternion(x=float('nan'), y=0.0, z=0.0, w=1.0))
    pose = Pose()
    pose.position.y = float('inf')
    with pytest.raises(ParameterError, match='position'):
        pose_from_msg(pose)


def test_transformed_poses_match_homogeneous_matrices():
    rng = np.random.default_rng(5)
    positions = rng.normal(size=(6, 3))
    rotations = Rotation.random(6, random_state=6).as_matrix()
    translation = np.array([0.3, -0.2, 1.1])
    rotation = Rotation.from_euler('zyx', [0.4, -0.3, 1.2]).as_matrix()
    parent = np.eye(4)
    parent[:3, :3], parent[:3, 3] = rotation, translation
    got_p, got_r = transformed_poses(positions, rotations, translation, rotation)
    for p, r, gp, gr in zip(positions, rotations, got_p, got_r):
        child = np.eye(4)
        child[:3, :3], child[:3, 3] = r, p
        expected = parent @ child
        np.testing.assert_allclose(gp, expected[:3, 3], atol=1e-14)
        np.testing.assert_allclose(gr, expected[:3, :3], atol=1e-14)


def test_pose_array_round_trip():
    positions = np.array([[0.1, 0.2, 0.3], [-1.0, 0.0, 2.5]])
    quaternions = Rotation.random(2, random_state=2).as_quat()
    header = Header(frame_id='table')
    msg = pose_array_msg(positions, quaternions, header)
    assert msg.header.frame_id == 'table'
    got_p, got_q = pose_array_arrays(msg)
    np.testing.assert_array_equal(got_p, positions)
    np.testing.assert_array_equal(got_q, quaternions)


# ---- markers ----

def _ellipsoid_region():
    rotation = Rotation.from_euler('xyz', [0.3, 0.2, -0.5]).as_matrix()
    return types.SimpleNamespace(
        id=4, surface_type=2, center=np.array([0.01, 0.02, 0.03]), rotation=rotation,
        semi_axes=np.array([0.05, 0.03, 0.02]), length=0.04)


def test_surface_marker_of_ellipsoid_and_cylinder():
    region = _ellipsoid_region()
    translation = np.array([1.0, 0.0, 0.5])
    mesh_rotation = Rotation.from_euler('z', 90, degrees=True).as_matrix()
    marker = surface_marker(region, 'world', None, translation, mesh_rotation)
    assert (marker.ns, marker.id, marker.type) == (NS_SURFACES, 4, Marker.SPHERE)
    np.testing.assert_allclose([marker.scale.x, marker.scale.y, marker.scale.z],
                               [0.1, 0.06, 0.04])
    # The marker's axes are the region's principal axes seen from the parent frame.
    q = [marker.pose.orientation.x, marker.pose.orientation.y, marker.pose.orientation.z,
         marker.pose.orientation.w]
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), mesh_rotation @ region.rotation,
                               atol=1e-12)
    np.testing.assert_allclose(
        [marker.pose.position.x, marker.pose.position.y, marker.pose.position.z],
        mesh_rotation @ region.center + translation, atol=1e-15)
    cylinder = types.SimpleNamespace(
        id=1, surface_type=3, center=np.zeros(3), rotation=np.eye(3),
        semi_axes=np.array([0.03, 0.02, np.inf]), length=0.1)
    marker = surface_marker(cylinder, 'world')
    assert marker.type == Marker.CYLINDER
    np.testing.assert_allclose([marker.scale.x, marker.scale.y, marker.scale.z],
                               [0.06, 0.04, 0.1])
    other = types.SimpleNamespace(id=2, surface_type=0, center=np.zeros(3), rotation=np.eye(3),
                                  semi_axes=np.ones(3), length=1.0)
    assert surface_marker(other, 'world') is None


def test_region_marker_and_array():
    vertices, faces = _tetrahedron()
    points = triangle_points(vertices, faces, np.array([1, 3]))
    assert len(points) == 6
    np.testing.assert_array_equal([points[3].x, points[3].y, points[3].z], vertices[faces[3, 0]])
    marker = region_marker(7, 3, points, 'object')
    assert (marker.ns, marker.id, marker.type) == (NS_REGIONS, 7, Marker.TRIANGLE_LIST)
    assert marker.pose.orientation.w == 1.0
    array = marker_array([marker, None])
    assert [m.action for m in array.markers] == [Marker.DELETEALL, Marker.ADD]
    assert array.markers[0].header.frame_id == 'object'
    assert delete_all_marker('f').action == Marker.DELETEALL


def test_gripper_outline_touches_the_pads():
    gripper = load_gripper('robotiq_2f85')
    segments = gripper_outline(gripper, 0.04)
    points = segments.reshape(-1, 3)
    # Pads are drawn at y = -+opening/2 with the pad's extent in x and z.
    on_pad = np.isclose(np.abs(points[:, 1]), 0.02) & (np.abs(points[:, 0]) > 0)
    assert np.allclose(np.abs(points[on_pad, 0]), gripper.pad_width / 2)
    assert np.allclose(np.abs(points[on_pad, 2]), gripper.pad_length / 2)
    # Nothing reaches beyond the fingertip, and the palm lies finger_depth behind it.
    assert points[:, 2].max() == pytest.approx(gripper.pad_length / 2)
    palm_z = gripper.pad_length / 2 - gripper.finger_depth
    assert np.any(np.isclose(points[:, 2], palm_z))
    assert NS_GRASPS == 'grasps'


# ---- services ----

def test_plan_request_and_field_readers():
    vertices, faces = _tetrahedron()
    request = plan_request(
        vertices, faces, frame_id='table', object_id='tet', mesh_position=(0.1, 0.0, 0.0),
        max_grasps=3, min_quality=0.01, surface_types=(2, 3), timeout=1.25,
        max_opening=0.05, friction_coefficient=0.8)
    assert request.header.frame_id == 'table' and request.object_id == 'tet'
    np.testing.assert_array_equal(mesh_arrays(request.mesh)[1], faces)
    assert request.max_grasps == 3 and request_min_quality(request) == 0.01
    assert request_surface_types(request) == frozenset({2, 3})
    assert request_timeout(request) == pytest.approx(1.25)
    assert (request.timeout.sec, request.timeout.nanosec) == (1, 250000000)
    assert request_gripper_overrides(request) == {'max_opening': 0.05,
                                                  'friction_coefficient': 0.8}
    empty = plan_request()
    assert len(empty.mesh.triangles) == 0
    assert request_timeout(empty) is None and request_min_quality(empty) is None
    assert request_surface_types(empty) is None and request_gripper_overrides(empty) == {}
    with pytest.raises(ParameterError, match='unknown gripper override'):
        plan_request(palm_width=0.1)
    with pytest.raises(ParameterError):
        duration_msg(-1.0)


def test_request_readers_reject_bad_values():
    request = PlanGrasps.Request()
    request.surface_types = [2, 11]
    with pytest.raises(ParameterError, match=r'unknown surface type\(s\) \[11\]'):
        request_surface_types(request)
    request = PlanGrasps.Request()
    request.pad_width = float('nan')
    with pytest.raises(GripperError, match='pad_width'):
        request_gripper_overrides(request)
    request = PlanGrasps.Request()
    request.min_quality = -0.1
    with pytest.raises(ParameterError, match='min_quality'):
        request_min_quality(request)
    request = PlanGrasps.Request()
    request.timeout.sec = -2
    with pytest.raises(ParameterError, match='negative'):
        request_timeout(request)


def test_fill_response_applies_the_mesh_pose():
    rotations = Rotation.random(2, random_state=8).as_matrix()
    positions = np.array([[0.01, 0.0, 0.02], [0.0, -0.03, 0.0]])

    def contact(area, e_n):
        return types.SimpleNamespace(area=area, e_n=e_n, e_n_ciocarlie=e_n / 2)

    grasps = [types.SimpleNamespace(
        position=positions[i], rotation=rotations[i], quality=0.05 - 0.01 * i,
        opening_width=0.03 + i * 0.01, surface_id=i + 2, surface_type=2 + i,
        contacts=(contact(1e-4, 0.002), contact(2e-4, 0.003)), ranking_metric='margin',
        epsilon=0.04 - 0.01 * i, pregrasp_distance=0.1 + 0.01 * i, approach_angle=0.2 * i,
        support_clearance=0.01 * (i + 1), min_grip_force=2.0 + i, weight_margin=5.0 - i,
        robustness=0.75, recommended_grip_force=4.5 + 1.5 * i,
        known_metrics={'l1': 0.04 - 0.01 * i, 'margin': 5.0 - i, 'robust': 0.75})
        for i in range(2)]
    counts = {'surfaces_found': 5, 'surfaces_graspable': 2, 'candidates_generated': 48,
              'rejected_opening': 1, 'rejected_collision': 2, 'rejected_off_surface': 3,
              'rejected_curvature': 4, 'rejected_quality': 5}
    result = types.SimpleNamespace(grasps=grasps, counts=counts, mass=0.25,
                                   timings={'postures': 0.1, 'quality': 0.2})
    translation = np.array([0.5, 0.25, -0.1])
    rotation = Rotation.from_euler('y', 30, degrees=True).as_matrix()
    outcome = PlanOutcome(Outcome.SUCCESS, '2 grasps', result=result, translation=translation,
                          rotation=rotation)
    response = fill_response(PlanGrasps.Response(), outcome, Header(frame_id='base'))
    assert response.success and response.result_code == PlanGrasps.Response.RESULT_SUCCESS
    # Pre-grasp poses: the grasp pose moved back along its approach axis (gripper z) by the
    # distance, in the request frame; orientation unchanged.
    pre_positions, pre_quaternions = pose_array_arrays(response.pregrasps)
    for i in range(2):
        grasp_world = rotation @ positions[i] + translation
        approach_world = rotation @ rotations[i][:, 2]
        np.testing.assert_allclose(pre_positions[i],
                                   grasp_world - (0.1 + 0.01 * i) * approach_world, atol=1e-12)
    np.testing.assert_allclose(np.array(response.pregrasp_distances), [0.1, 0.11])
    np.testing.assert_allclose(np.array(response.epsilons), [0.04, 0.03])
    np.testing.assert_allclose(np.array(response.min_grip_forces), [2.0, 3.0])
    np.testing.assert_allclose(np.array(response.weight_margins), [5.0, 4.0])
    np.testing.assert_allclose(np.array(response.recommended_grip_forces), [4.5, 6.0])
    assert response.ranking_metric == 'margin'
    # Every registered metric per grasp, row-major; NaN where a grasp has no value (linf).
    names = list(response.metric_names)
    assert names == list(METRICS.names())
    values = np.array(response.metric_values).reshape(2, len(names))
    for i in range(2):
        assert values[i, names.index('l1')] == pytest.approx(0.04 - 0.01 * i)
        assert values[i, names.index('margin')] == 5.0 - i
        assert math.isnan(values[i, names.index('linf')])
    arrays = response_arrays(response)
    assert response.grasps.header.frame_id == 'base'
    np.testing.assert_allclose(arrays['positions'], positions @ rotation.T + translation,
                               atol=1e-15)
    np.testing.assert_allclose(arrays['rotations'], rotation @ rotations, atol=1e-12)
    np.testing.assert_allclose(arrays['qualities'], [0.05, 0.04])
    np.testing.assert_array_equal(arrays['surface_types'], [2, 3])
    np.testing.assert_array_equal(arrays['surface_ids'], [2, 3])
    np.testing.assert_allclose(arrays['contact_areas'], [[1e-4, 2e-4]] * 2)
    np.testing.assert_allclose(arrays['eccentricities'], [[0.002, 0.003]] * 2)
    np.testing.assert_array_equal(arrays['object_ids'], [-1, -1])  # a mesh request
    assert response.objects_found == 0
    assert response.rejected_curvature == 4 and response.candidates_generated == 48
    assert response.time_quality == 0.2
    outcome.e_n_model = 'ciocarlie'
    ciocarlie = fill_response(PlanGrasps.Response(), outcome, Header())
    np.testing.assert_allclose(list(ciocarlie.eccentricities), [0.001, 0.0015] * 2)


def test_markers_and_pictures_share_one_palette_without_matplotlib(repo_root):
    from quadgrasp_core.presentation import palette
    from quadgrasp_core.decomposition.surfaces import SurfaceType
    assert len(palette.SURFACE_COLORS) == len(SurfaceType)
    assert len(set(palette.SURFACE_COLORS)) == len(SurfaceType)  # types are distinguishable
    for surface_type in SurfaceType:
        marker = region_marker(0, int(surface_type), [], 'object')
        np.testing.assert_allclose(
            [marker.color.r, marker.color.g, marker.color.b],
            palette.SURFACE_COLORS[surface_type], atol=1e-7)  # ColorRGBA is float32
    # The ROS side must not pull in matplotlib (the pictures' dependency) with the palette.
    code = ('import sys, msg_adapters.markers, msg_adapters.services; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] == "matplotlib"))')
    env = dict(os.environ, PYTHONPATH=str(repo_root))
    out = subprocess.run([sys.executable, '-c', code], cwd=repo_root.parent, env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == '[]', out.stdout + out.stderr
