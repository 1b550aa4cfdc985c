"""Tests of the candidate postures of Sec. V (and the plane extension)."""

import itertools
import types

import numpy as np
import pytest
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates.postures import postures_for_region
from quadgrasp_core.gripper import load_gripper


def _random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 2] = -q[:, 2]
    return q


def _region(surface_type, semi_axes, length=0.0, convex=True, seed=0):
    rotation = _random_rotation(seed)
    center = np.array([0.1, -0.2, 0.3])
    return types.SimpleNamespace(
        id=7, surface_type=surface_type, center=center, centroid=center + 0.001,
        rotation=rotation, semi_axes=np.asarray(semi_axes, float), length=length,
        convex=convex)


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


def _check_frames(postures):
    for posture in postures:
        rotation = posture.rotation
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(np.cross(rotation[:, 1], rotation[:, 2]), rotation[:, 0],
                                   atol=1e-12)


def _which_axis(vector, axes):
    """Return (index, sign) of the principal axis ``vector`` is, or fail."""
    dots = axes.T @ vector
    index = int(np.argmax(np.abs(dots)))
    assert abs(dots[index]) == pytest.approx(1.0, abs=1e-12)
    return index, int(np.sign(dots[index]))


def test_ellipsoid_has_24_postures_over_all_axis_pairs(gripper):
    semi = (0.05, 0.03, 0.02)
    region = _region(SurfaceType.ELLIPSOID, semi, seed=1)
    postures = postures_for_region(region, gripper)
    assert len(postures) == 24
    assert [p.index for p in postures] == list(range(24))
    _check_frames(postures)
    combos = set()
    for posture in postures:
        approach = _which_axis(posture.rotation[:, 2], region.rotation)
        closing = _which_axis(posture.rotation[:, 1], region.rotation)
        assert approach[0] != closing[0]
        combos.add((approach, closing))
        np.testing.assert_allclose(posture.position, region.center)
        assert posture.nominal_opening == pytest.approx(2 * semi[closing[0]])
        assert posture.both_pads_on_target
        assert posture.surface_id == 7
    # 6 approach directions times the 4 signed closing axes perpendicular to each: all distinct.
    expected = {((a, sa), (c, sc)) for a, c in itertools.permutations(range(3), 2)
                for sa in (1, -1) for sc in (1, -1)}
    assert combos == expected


def test_ellipsoid_closing_axes_are_90_degree_rotations(gripper):
    region = _region(SurfaceType.ELLIPSOID, (0.04, 0.03, 0.02), seed=2)
    postures = postures_for_region(region, gripper)
    for block in range(6):
        group = postures[4 * block:4 * block + 4]
        approach = group[0].rotation[:, 2]
        for k in range(4):
            np.testing.assert_allclose(group[k].rotation[:, 2], approach)
            a, b = group[k].rotation[:, 1], group[(k + 1) % 4].rotation[:, 1]
            # b is a turned by +90 degrees about the approach axis.
            np.testing.assert_allclose(b, np.cross(approach, a), atol=1e-12)


def test_cylinder_has_24_postures_at_three_heights(gripper):
    semi = (0.03, 0.02, np.inf)
    length = 0.12
    region = _region(SurfaceType.ELLIPTIC_CYLINDER, semi, length=length, seed=3)
    postures = postures_for_region(region, gripper)
    assert len(postures) == 24
    _check_frames(postures)
    axis = region.rotation[:, 2]
    heights = []
    combos = set()
    for posture in postures:
        approach = _which_axis(posture.rotation[:, 2], region.rotation)
        closing = _which_axis(posture.rotation[:, 1], region.rotation)
        assert approach[0] in (0, 1) and closing[0] == 1 - approach[0]
        assert posture.nominal_opening == pytest.approx(2 * semi[closing[0]])
        offset = posture.position - region.center
        heights.append(round(float(offset @ axis) / length, 9))
        np.testing.assert_allclose(offset, (offset @ axis) * axis, atol=1e-12)
        combos.add((approach, closing))
    assert sorted(set(heights)) == [-0.25, 0.0, 0.25]
    assert all(heights.count(h) == 8 for h in (-0.25, 0.0, 0.25))
    assert len(combos) == 8


def test_plane_postures_close_along_the_inward_normal(gripper):
    region = _region(SurfaceType.PLANE, (0.1, 0.03, 0.0), seed=4)
    postures = postures_for_region(region, gripper)
    _check_frames(postures)
    normal = region.rotation[:, 2]
    assert 4 <= len(postures) <= 8
    for posture in postures:
        np.testing.assert_allclose(posture.rotation[:, 1], -normal, atol=1e-12)
        assert abs(posture.rotation[:, 2] @ normal) < 1e-12
        assert posture.nominal_opening is None
        assert not posture.both_pads_on_target
    # Along r1 (half extent 0.1 m) the fingers cannot reach the centroid with the palm clear:
    # a shallow posture exists whose palm stops PLANE_PALM_CLEARANCE short of the near edge.
    approach = region.rotation[:, 0]
    along = [p for p in postures if np.allclose(p.rotation[:, 2], approach)]
    assert len(along) == 2
    shallow = along[1]
    depth_from_edge = (shallow.position - (region.center - 0.1 * approach)) @ approach
    palm_to_edge = depth_from_edge - (gripper.finger_depth - gripper.pad_length / 2)
    assert palm_to_edge == pytest.approx(-0.005)
    # Along r2 (0.03 m) the centroid is within reach: one posture only.
    across = [p for p in postures if np.allclose(p.rotation[:, 2], region.rotation[:, 1])]
    assert len(across) == 1


def test_concave_and_other_regions_give_no_postures(gripper):
    assert postures_for_region(
        _region(SurfaceType.ELLIPSOID, (0.05, 0.04, 0.03), convex=False), gripper) == []
    assert postures_for_region(
        _region(SurfaceType.HYPERBOLOID_ONE_SHEET, (0.05, 0.04, 0.03)), gripper) == []
    assert postures_for_region(
        _region(SurfaceType.ELLIPSOID, (0.05, np.nan, 0.03)), gripper) == []


def _mesh_of(vertices, faces):
    from quadgrasp_core.decomposition.meshes import clean_mesh
    return clean_mesh(vertices, faces)


def test_flat_region_frame_of_a_box_face_and_of_cylinder_arcs():
    from quadgrasp_core.presentation import shapes
    from quadgrasp_core.grasping.candidates.region_frames import flat_region_frame, patch_frame
    mesh = _mesh_of(*shapes.box((0.05, 0.07, 0.1)))
    top = np.flatnonzero(mesh.face_normals[:, 2] > 0.99)
    region = types.SimpleNamespace(id=3, surface_type=SurfaceType.OTHER, face_indices=top)
    frame = flat_region_frame(mesh, region, 0.002)
    np.testing.assert_allclose(frame.rotation[:, 2], [0, 0, 1], atol=1e-12)
    # In-plane principal directions: the 70 mm side first.
    assert abs(frame.rotation[1, 0]) == pytest.approx(1.0)
    np.testing.assert_allclose(frame.semi_axes, [0.035, 0.025, 0.0], atol=1e-12)
    np.testing.assert_allclose(frame.center, [0.0, 0.0, 0.1], atol=1e-12)
    assert frame.thickness == pytest.approx(0.0, abs=1e-12)
    assert frame.surface_type == SurfaceType.OTHER
    # Arcs of a cylinder of radius 30 mm: 60 degrees is a patch (mean normal 0.955 of the
    # area) but not flat; 120 degrees is neither (0.827).
    mesh = _mesh_of(*shapes.elliptic_cylinder(0.03, 0.03, 0.1, segments=96))
    angle = np.arctan2(mesh.face_normals[:, 1], mesh.face_normals[:, 0])
    side = np.abs(mesh.face_normals[:, 2]) < 0.1
    for half, is_patch in ((np.pi / 6, True), (np.pi / 3, False)):
        faces = np.flatnonzero(side & (np.abs(angle) < half))
        arc = types.SimpleNamespace(id=0, surface_type=SurfaceType.OTHER, face_indices=faces)
        assert flat_region_frame(mesh, arc, 0.002) is None
        frame = patch_frame(mesh, arc)
        assert (frame is not None) == is_patch
        if is_patch:
            np.testing.assert_allclose(frame.rotation[:, 2], [1, 0, 0], atol=1e-6)
