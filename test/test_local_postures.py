"""Tests of the local-ellipsoid and near-cylinder postures on hyperboloid regions."""

import numpy as np
import pytest
from quadgrasp_core.decomposition import decompose
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates.postures import near_cylinder_postures
from quadgrasp_core.grasping.candidates.region_frames import local_ellipsoid_frame
from quadgrasp_core.grasping.candidates.region_frames import near_cylinder_frame
from quadgrasp_core.grasping.metrics import ROBUST_SQUEEZE_TIE_WEIGHT
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper
from quadgrasp_core.objects import GraspableObject
import trimesh

A, B, C = 0.02, 0.03, 0.02  # sheet z = C sqrt(1 + x^2/A^2 + y^2/B^2), metres


def _sheet(rings=40, segments=64, radius=0.03):
    """Return a cap of one sheet of a two-sheet hyperboloid (an open mesh, apex at z = C)."""
    r = np.linspace(0.0, radius, rings)[1:]
    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    rr, tt = np.meshgrid(r, t, indexing='ij')
    x, y = rr * np.cos(tt), rr * np.sin(tt)
    z = C * np.sqrt(1.0 + x ** 2 / A ** 2 + y ** 2 / B ** 2)
    vertices = np.vstack([[0.0, 0.0, C], np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)])
    faces = [[0, 1 + j, 1 + (j + 1) % segments] for j in range(segments)]
    for i in range(rings - 2):
        for j in range(segments):
            p, q = 1 + i * segments + j, 1 + i * segments + (j + 1) % segments
            faces += [[p, p + segments, q + segments], [p, q + segments, q]]
    return vertices, np.array(faces, dtype=np.int64)


def test_frame_is_tangent_at_the_apex():
    dec = decompose(*_sheet())
    assert len(dec.regions) == 1
    region = dec.regions[0]
    assert region.surface_type == SurfaceType.HYPERBOLOID_TWO_SHEETS
    # Closed form at the apex: k1 = C / A^2 = 50 1/m along x, k2 = C / B^2 = 22 1/m along y.
    frame = local_ellipsoid_frame(dec.mesh, region, max_curvature=60.0)
    assert frame is not None
    r1, r3 = frame.rotation[:, 0], frame.rotation[:, 2]
    assert abs(r3[2]) > 0.999  # the apex normal (the centroid lies on the z axis)
    mean = (dec.mesh.face_areas[:, None] * dec.mesh.face_normals).sum(axis=0)
    assert r3 @ mean > 0.0  # outward as the mesh's normals say
    assert abs(r1[0]) > 0.999  # the direction of the larger curvature
    np.testing.assert_allclose(frame.rotation.T @ frame.rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame.rotation) > 0.0
    # Curved more than the threshold: no frame.
    assert local_ellipsoid_frame(dec.mesh, region, max_curvature=40.0) is None


def _checked_scan_plan(path):
    """
    Plan on the scan at ``path``: feasible grasps that fit, the best of positive quality.

    Every grasp is force closure (epsilon > 0); the default quality of a later one may be 0
    or its tie term alone (its squeeze or weight margin below 1 in every robustness sample).
    """
    scan = trimesh.load(path, force='mesh', process=False)
    gripper = load_gripper(DEFAULT_GRIPPER)
    graspable = GraspableObject.from_mesh(np.asarray(scan.vertices), np.asarray(scan.faces))
    result = plan_grasps(graspable, gripper)
    assert result.counts['feasible'] >= 1
    assert result.grasps[0].quality > 0.0
    for grasp in result.grasps:
        assert grasp.epsilon > 0.0 and 0.0 <= grasp.quality <= 1.0 + ROBUST_SQUEEZE_TIE_WEIGHT
        assert grasp.opening_width <= gripper.max_opening
    return result


def test_glue_bottle_gets_grasps_on_its_hyperboloid_sides(shared_meshes_dir):
    result = _checked_scan_plan(shared_meshes_dir / 'chen_glue_bottle.obj')
    assert any(g.surface_type == SurfaceType.HYPERBOLOID_TWO_SHEETS for g in result.grasps)


def _flared_tube(a, b, c, half_height=0.02, segments=96, rings=40):
    """Return an open tube on x^2/a^2 + y^2/b^2 - z^2/c^2 = 1, |z| <= half_height."""
    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    z = np.linspace(-half_height, half_height, rings)
    tt, zz = np.meshgrid(t, z, indexing='ij')
    s = np.sqrt(1.0 + zz ** 2 / c ** 2)
    vertices = np.stack([(a * s * np.cos(tt)).ravel(), (b * s * np.sin(tt)).ravel(),
                         zz.ravel()], axis=1)
    faces = []
    for i in range(segments):
        i2 = (i + 1) % segments
        for j in range(rings - 1):
            p, q, r, w = i * rings + j, i2 * rings + j, i2 * rings + j + 1, i * rings + j + 1
            faces += [[p, q, r], [p, r, w]]
    return vertices, np.array(faces, dtype=np.int64)


def test_near_cylinder_frame_of_a_slowly_flaring_tube():
    gripper = load_gripper(DEFAULT_GRIPPER)
    # Axial sag at the waist over half the 22 mm pad: a / c^2 * (11 mm)^2 / 2.
    dec = decompose(*_flared_tube(0.01, 0.007, 0.03))  # sag 0.67 mm <= 2 mm
    assert len(dec.regions) == 1
    region = dec.regions[0]
    assert region.surface_type == SurfaceType.HYPERBOLOID_ONE_SHEET
    frame = near_cylinder_frame(dec.mesh, region, gripper)
    assert frame is not None
    assert abs(frame.rotation[2, 2]) > 0.999  # the axis is z
    np.testing.assert_allclose(frame.semi_axes[:2], [0.01, 0.007], rtol=0.02)
    assert frame.length == pytest.approx(0.04, rel=1e-6)
    np.testing.assert_allclose(frame.center, 0.0, atol=1e-4)
    assert np.linalg.det(frame.rotation) > 0.0
    postures = near_cylinder_postures(frame)
    assert len(postures) == 24
    assert [p.index for p in postures] == list(range(24))
    for posture in postures:
        assert posture.surface_type == SurfaceType.HYPERBOLOID_ONE_SHEET
        assert posture.both_pads_on_target
        # closing and approach across the axis
        assert abs(posture.rotation[:, 1] @ frame.rotation[:, 2]) < 1e-9
        assert abs(posture.rotation[:, 2] @ frame.rotation[:, 2]) < 1e-9
    dec = decompose(*_flared_tube(0.01, 0.007, 0.015))  # sag 2.7 mm > 2 mm
    assert dec.regions[0].surface_type == SurfaceType.HYPERBOLOID_ONE_SHEET
    assert near_cylinder_frame(dec.mesh, dec.regions[0], gripper) is None


def test_scissors_get_grasps(shared_meshes_dir):
    _checked_scan_plan(shared_meshes_dir / 'ycb_scissors.obj')
