"""Tests of the executable-grasp geometry: support plane, corners, approach cone, path, stroke."""

import dataclasses
import math

import fcl
import numpy as np
import pytest
from quadgrasp_core import scene
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping import approach
from quadgrasp_core.grasping import support
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.gripper import load_gripper
from scipy.spatial.transform import Rotation
import trimesh


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


def _rotation(x, y, z):
    return np.column_stack([x, y, z]).astype(np.float64)


# Top-down: approach -z of the world, closing along world x, gripper x = y cross z = world y.
TOP_DOWN = _rotation([0, 1, 0], [1, 0, 0], [0, 0, -1])
# Side grasp: approach along world +x, closing along world +z (pads below and above).
SIDE_VERTICAL_CLOSING = _rotation([0, 1, 0], [0, 0, 1], [1, 0, 0])


def _random_rotations(n, seed):
    return Rotation.random(n, random_state=seed).as_matrix()


# ---- support plane -----------------------------------------------------------------------

def test_plane_is_normalised_from_coefficients():
    plane = scene.SupportPlane.from_coefficients((0.0, 0.0, 2.0, -1.0))
    assert plane.normal == (0.0, 0.0, 1.0)
    assert plane.offset == pytest.approx(-0.5)
    np.testing.assert_allclose(plane.point, [0.0, 0.0, 0.5])
    np.testing.assert_allclose(plane.signed_distances([[1.0, 2.0, 0.75], [0.0, 0.0, 0.0]]),
                               [0.25, -0.5])
    tilted = scene.SupportPlane((3.0, 0.0, 4.0), 10.0)
    np.testing.assert_allclose(tilted.normal, (0.6, 0.0, 0.8))
    assert tilted.offset == pytest.approx(2.0)
    np.testing.assert_allclose(tilted.coefficients, [0.6, 0.0, 0.8, 2.0])
    # Huge coefficients do not overflow.
    big = scene.SupportPlane.from_coefficients((0.0, 1e300, 1e300, 1e300))
    np.testing.assert_allclose(big.normal, (0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert big.offset == pytest.approx(math.sqrt(0.5))


@pytest.mark.parametrize('coefficients', [
    (math.nan, 0.0, 1.0, 0.0), (0.0, 0.0, 1.0, math.inf), (0.0, 0.0, -math.inf, 0.0)])
def test_plane_rejects_non_finite(coefficients):
    with pytest.raises(ParameterError, match='finite'):
        scene.SupportPlane.from_coefficients(coefficients)
    with pytest.raises(ParameterError, match='finite'):
        scene.support_plane_from_coefficients(coefficients)


def test_zero_normal_with_offset_is_rejected_clearly():
    with pytest.raises(ParameterError, match=r'normal \(a, b, c\) is zero'):
        scene.SupportPlane.from_coefficients((0.0, 0.0, 0.0, 0.3))
    with pytest.raises(ParameterError, match='normal'):
        scene.support_plane_from_coefficients((0.0, 0.0, 0.0, -1.0))
    # Negligible next to d: a plane 1e12 m away is no table either.
    with pytest.raises(ParameterError, match='normal'):
        scene.SupportPlane.from_coefficients((0.0, 0.0, 1e-12, 1.0))


def test_all_zero_coefficients_mean_no_plane():
    assert scene.support_plane_from_coefficients((0.0, 0.0, 0.0, 0.0)) is None
    assert scene.support_plane_from_coefficients((-0.0, 0.0, 0.0, -0.0)) is None
    assert scene.support_plane_from_coefficients([]) is None
    with pytest.raises(ParameterError, match='all zero'):
        scene.SupportPlane.from_coefficients((0.0, 0.0, 0.0, 0.0))
    plane = scene.support_plane_from_coefficients((0, 0, 1, 0.1))
    assert plane == scene.SupportPlane((0.0, 0.0, 1.0), 0.1)


@pytest.mark.parametrize('coefficients', [(0.0, 0.0, 1.0), (0, 0, 1, 0, 0), [[0, 0, 1, 0]],
                                          ('a', 0, 1, 0)])
def test_plane_rejects_bad_shapes(coefficients):
    with pytest.raises(ParameterError):
        scene.support_plane_from_coefficients(coefficients)


def test_plane_transformed_by_a_known_rigid_motion():
    # Plane z = 0.1 (normal +z), rotated 90 deg about x (y -> z, z -> -y), then moved by t.
    plane = scene.SupportPlane((0.0, 0.0, 1.0), -0.1)
    rotation = _rotation([1, 0, 0], [0, 0, 1], [0, -1, 0])
    translation = np.array([1.0, 2.0, 3.0])
    moved = plane.transformed(translation, rotation)
    # By hand: the normal goes to -y; the point (0, 0, 0.1) goes to (1, 1.9, 3): -y + 1.9 = 0.
    np.testing.assert_allclose(moved.normal, (0.0, -1.0, 0.0), atol=1e-15)
    assert moved.offset == pytest.approx(1.9)
    # Points keep their signed distances under the motion.
    points = np.random.default_rng(0).normal(size=(20, 3))
    np.testing.assert_allclose(moved.signed_distances(points @ rotation.T + translation),
                               plane.signed_distances(points), atol=1e-12)


def test_plane_expressed_in_the_mesh_frame():
    # Table z = 0 in the header frame; the mesh frame sits at (0.2, 0, 0.05), turned about y.
    table = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    mesh_rotation = Rotation.from_euler('y', 30, degrees=True).as_matrix()
    mesh_position = np.array([0.2, 0.0, 0.05])
    in_mesh = table.expressed_in(mesh_position, mesh_rotation)
    # A mesh-frame point p sits at mesh_rotation p + mesh_position in the header frame.
    points = np.random.default_rng(1).normal(size=(10, 3))
    np.testing.assert_allclose(in_mesh.signed_distances(points),
                               (points @ mesh_rotation.T + mesh_position)[:, 2], atol=1e-12)
    # The mesh origin lies 0.05 m above the table.
    assert in_mesh.signed_distances([0.0, 0.0, 0.0]) == pytest.approx(0.05)
    back = in_mesh.transformed(mesh_position, mesh_rotation)
    np.testing.assert_allclose(back.coefficients, table.coefficients, atol=1e-12)


def test_plane_transform_rejects_non_rotations():
    plane = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    with pytest.raises(ParameterError, match='rotation'):
        plane.transformed([0, 0, 0], np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(ParameterError, match='rotation'):
        plane.transformed([0, 0, 0], 2.0 * np.eye(3))
    with pytest.raises(ParameterError, match='shape'):
        plane.transformed([0, 0], np.eye(3))


def test_lowest_support_plane():
    vertices = np.array([[0.0, 0.0, 0.3], [0.1, -0.2, -0.04], [0.5, 0.5, 0.2]])
    plane = scene.lowest_support_plane(vertices)
    assert plane.normal == (0.0, 0.0, 1.0)
    assert plane.offset == pytest.approx(0.04)
    np.testing.assert_allclose(plane.signed_distances(vertices), [0.34, 0.0, 0.24])
    # Another up direction: free space along +x, the lowest vertex along x is x = 0.
    sideways = scene.lowest_support_plane(vertices, up=(2.0, 0.0, 0.0))
    np.testing.assert_allclose(sideways.signed_distances(vertices), [0.0, 0.1, 0.5])
    with pytest.raises(ParameterError):
        scene.lowest_support_plane(np.zeros((0, 3)))
    with pytest.raises(ParameterError, match='zero vector'):
        scene.lowest_support_plane(vertices, up=(0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match='finite'):
        scene.lowest_support_plane([[0.0, 0.0, math.nan]])


# ---- gripper corners ---------------------------------------------------------------------

def test_corners_at_the_identity_pose_match_the_dimensions(gripper):
    width = 0.04
    corners = support.gripper_box_corners(gripper, np.zeros((1, 3)), np.eye(3)[None], [width])
    assert corners.shape == (1, 5, 8, 3)
    assert support.GRIPPER_PARTS == ('pad_-y', 'pad_+y', 'finger_-y', 'finger_+y', 'palm')
    # Bounds by hand from the 2F-85 preset (pad 22 x 35 mm, finger 27 x 15 mm x 60 mm deep,
    # palm 75 x 150 x 60 mm): fingertip z = 0.0175, palm face z = 0.0175 - 0.060 = -0.0425.
    expected = {
        'pad_-y': ([-0.011, -0.02, -0.0175], [0.011, -0.02, 0.0175]),
        'pad_+y': ([-0.011, 0.02, -0.0175], [0.011, 0.02, 0.0175]),
        'finger_-y': ([-0.0135, -0.035, -0.0425], [0.0135, -0.02, 0.0175]),
        'finger_+y': ([-0.0135, 0.02, -0.0425], [0.0135, 0.035, 0.0175]),
        'palm': ([-0.0375, -0.075, -0.1025], [0.0375, 0.075, -0.0425]),
    }
    for k, part in enumerate(support.GRIPPER_PARTS):
        low, high = expected[part]
        np.testing.assert_allclose(corners[0, k].min(axis=0), low, atol=1e-15, err_msg=part)
        np.testing.assert_allclose(corners[0, k].max(axis=0), high, atol=1e-15, err_msg=part)
    # Corner bits: corner 0 is the low end on every axis, corner 7 the high end, 5 = (1, 0, 1).
    np.testing.assert_allclose(corners[0, 4, 0], [-0.0375, -0.075, -0.1025])
    np.testing.assert_allclose(corners[0, 4, 7], [0.0375, 0.075, -0.0425])
    np.testing.assert_allclose(corners[0, 4, 5], [0.0375, -0.075, -0.0425])


def test_corners_follow_the_pose_and_the_approach_offset(gripper):
    rotations = _random_rotations(7, seed=2)
    positions = np.random.default_rng(2).normal(size=(7, 3)) * 0.1
    widths = np.linspace(0.0, 0.085, 7)
    offsets = np.linspace(0.0, 0.2, 7)
    local = support.gripper_box_corners(gripper, np.zeros((7, 3)), np.stack([np.eye(3)] * 7),
                                        widths)
    corners = support.gripper_box_corners(gripper, positions, rotations, widths, offsets)
    for i in range(7):
        # Moved back along the gripper's -z by the offset, then the grasp pose.
        shifted = local[i] - np.array([0.0, 0.0, offsets[i]])
        expected = shifted @ rotations[i].T + positions[i]
        np.testing.assert_allclose(corners[i], expected, atol=1e-14)


def test_corners_reject_bad_input(gripper):
    positions, rotations = np.zeros((2, 3)), np.stack([np.eye(3)] * 2)
    with pytest.raises(ParameterError, match='widths'):
        support.gripper_box_corners(gripper, positions, rotations, [0.02, -0.01])
    with pytest.raises(ParameterError, match='widths'):
        support.gripper_box_corners(gripper, positions, rotations, [0.02, math.nan])
    with pytest.raises(ParameterError, match='widths'):
        support.gripper_box_corners(gripper, positions, rotations, [0.02, 0.02, 0.02])
    with pytest.raises(ParameterError, match='approach_offsets'):
        support.gripper_box_corners(gripper, positions, rotations, 0.02, [0.0, -0.1])
    with pytest.raises(ParameterError, match='same number'):
        support.gripper_box_corners(gripper, positions[:1], rotations, 0.02)
    with pytest.raises(ParameterError, match=r'rotations\[1\]'):
        support.gripper_box_corners(gripper, positions, np.stack([np.eye(3), 1.1 * np.eye(3)]),
                                    0.02)
    with pytest.raises(ParameterError, match='shape'):
        support.gripper_box_corners(gripper, np.zeros(3), np.eye(3), 0.02)


# ---- support clearance -------------------------------------------------------------------

def test_top_down_grasp_lowest_corner_is_the_fingertip(gripper):
    # Centre 3 cm above the table z = 0, approaching straight down: the fingertips (0.0175 in
    # front of the centre) are lowest, at the grasp pose (the pre-grasp pose is higher).
    table = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    positions = np.array([[0.1, -0.2, 0.03]])
    clearance = support.path_support_clearances(table, gripper, positions, TOP_DOWN[None], [0.05])
    np.testing.assert_allclose(clearance, [0.03 - 0.0175], atol=1e-15)
    corners = support.gripper_box_corners(gripper, positions, TOP_DOWN[None], [0.05])
    np.testing.assert_allclose(support.support_clearances(table, corners), [0.0125], atol=1e-15)
    # 12.5 mm clear: accepted with the 5 mm margin, rejected with a 2 cm one.
    assert support.support_ok(clearance).tolist() == [True]
    assert support.support_ok(clearance, margin=0.02).tolist() == [False]


def test_side_grasp_lowest_corner_is_the_open_finger(gripper):
    # Closing vertical: the finger at -y points down. With a palm no wider than the stroke
    # the lowest corner is the outer face of the lower finger when open for the approach:
    # centre height - (width / 2 + clearance + finger_thickness).
    narrow = dataclasses.replace(gripper, palm_width=gripper.max_opening)
    table = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    positions = np.array([[0.0, 0.0, 0.1]])
    width, clearance = 0.05, 0.005
    got = support.path_support_clearances(table, narrow, positions,
                                          SIDE_VERTICAL_CLOSING[None], [width], clearance)
    np.testing.assert_allclose(got, [0.1 - (0.025 + 0.005 + 0.015)], atol=1e-15)
    # Closed at the grasp pose alone the palm (half width 0.0425) would be lowest.
    closed = support.support_clearances(table, support.gripper_box_corners(
        narrow, positions, SIDE_VERTICAL_CLOSING[None], [width]))
    np.testing.assert_allclose(closed, [0.1 - 0.0425], atol=1e-15)
    # The pre-grasp opening is capped at max_opening: 0.08 + 0.01 -> 0.085.
    got = support.path_support_clearances(table, narrow, positions,
                                          SIDE_VERTICAL_CLOSING[None], [0.08], clearance)
    np.testing.assert_allclose(got, [0.1 - (0.0425 + 0.015)], atol=1e-15)
    # With the preset's 150 mm palm, the palm is lowest: 0.1 - 0.075.
    got = support.path_support_clearances(table, gripper, positions,
                                          SIDE_VERTICAL_CLOSING[None], [width], clearance)
    np.testing.assert_allclose(got, [0.025], atol=1e-15)


def test_upward_approach_is_lowest_at_the_pre_grasp_pose(gripper):
    # Approaching upwards (+z of the world): backing off moves down, so the palm's back face
    # at the pre-grasp pose is lowest: centre + palm_z - palm_thickness - standoff.
    upward = _rotation([0, -1, 0], [1, 0, 0], [0, 0, 1])
    table = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    got = support.path_support_clearances(table, gripper, [[0.0, 0.0, 0.5]], upward[None],
                                          [0.03], standoff=0.12)
    np.testing.assert_allclose(got, [0.5 - 0.0425 - 0.06 - 0.12], atol=1e-14)


def _box_lowest(plane, centre, axes, half):
    """Height of the lowest point of a box: support function, no corners."""
    normal = plane.normal_vector
    return normal @ centre + plane.offset - np.sum(half * np.abs(axes.T @ normal))


def _reference_path_clearance(plane, gripper, position, rotation, width, clearance, standoff):
    """Least height over the path sampled densely, boxes by their support function."""
    opened = min(width + 2.0 * clearance, gripper.max_opening)
    tip, palm = gripper.fingertip_z, gripper.palm_z
    samples = [(opening, 0.0) for opening in np.linspace(width, opened, 11)]
    samples += [(opened, s) for s in np.linspace(0.0, standoff, 101)]
    best = math.inf
    for opening, back in samples:
        boxes = [
            ((0, -opening / 2, 0), (gripper.pad_width / 2, 0, gripper.pad_length / 2)),
            ((0, opening / 2, 0), (gripper.pad_width / 2, 0, gripper.pad_length / 2)),
            ((0, -(opening + gripper.finger_thickness) / 2, (tip + palm) / 2),
             (gripper.finger_width / 2, gripper.finger_thickness / 2, (tip - palm) / 2)),
            ((0, (opening + gripper.finger_thickness) / 2, (tip + palm) / 2),
             (gripper.finger_width / 2, gripper.finger_thickness / 2, (tip - palm) / 2)),
            ((0, 0, palm - gripper.palm_thickness / 2),
             (gripper.palm_depth / 2, gripper.palm_width / 2, gripper.palm_thickness / 2)),
        ]
        for local, half in boxes:
            centre = position + rotation @ (np.array(local) - np.array([0.0, 0.0, back]))
            best = min(best, _box_lowest(plane, centre, rotation, np.array(half)))
    return best


def test_path_clearance_matches_a_sampled_reference(gripper):
    rng = np.random.default_rng(5)
    n = 40
    rotations = _random_rotations(n, seed=5)
    positions = rng.normal(size=(n, 3)) * 0.1
    widths = rng.uniform(0.0, 0.085, n)
    plane = scene.SupportPlane.from_coefficients([*rng.normal(size=3), 0.05])
    got = support.path_support_clearances(plane, gripper, positions, rotations, widths,
                                          clearance=0.007, standoff=0.15)
    for i in range(n):
        expected = _reference_path_clearance(plane, gripper, positions[i], rotations[i],
                                             widths[i], 0.007, 0.15)
        # The samples include both ends, where the minimum lies: equal, not just bounded.
        assert got[i] == pytest.approx(expected, abs=1e-12)


def test_support_clearance_rejects_bad_input(gripper):
    table = scene.SupportPlane((0.0, 0.0, 1.0), 0.0)
    pose = (np.zeros((1, 3)), np.eye(3)[None])
    with pytest.raises(ParameterError, match='SupportPlane'):
        support.path_support_clearances((0, 0, 1, 0), gripper, *pose, [0.02])
    with pytest.raises(ParameterError, match='standoff'):
        support.path_support_clearances(table, gripper, *pose, [0.02], standoff=-0.1)
    with pytest.raises(ParameterError, match='clearance'):
        support.path_support_clearances(table, gripper, *pose, [0.02], clearance=math.nan)
    with pytest.raises(ParameterError, match='corners'):
        support.support_clearances(table, np.zeros((3, 2)))
    with pytest.raises(ParameterError, match='margin'):
        support.support_ok([0.01], margin=-0.001)
    assert support.path_support_clearances(table, gripper, np.zeros((0, 3)),
                                           np.zeros((0, 3, 3)), []).shape == (0,)


# ---- approach cone -----------------------------------------------------------------------

def test_approach_angle_of_known_rotations():
    angles = np.radians([0.0, 10.0, 45.0, 90.0, 135.0, 180.0])
    rotations = np.stack([Rotation.from_euler('x', a).as_matrix() for a in angles])
    # Turning about x by a takes z to (0, -sin a, cos a): its angle to +z is a.
    np.testing.assert_allclose(approach.approach_angles(rotations, (0, 0, 5.0)), angles,
                               atol=1e-12)
    # Top-down requested: the angle to -z is pi - a.
    np.testing.assert_allclose(approach.approach_angles(rotations, (0, 0, -1)), math.pi - angles,
                               atol=1e-12)
    # Small angles are exact (arctan2, not arccos).
    tiny = Rotation.from_euler('y', 1e-9).as_matrix()[None]
    assert approach.approach_angles(tiny, (0, 0, 1))[0] == pytest.approx(1e-9, rel=1e-6)


def test_pregrasp_positions_step_back_along_the_approach_axis():
    # Approach axis (gripper z) of a rotation by 90 deg about x is -y: the pre-grasp pose lies
    # the distance back along it, at +y; the identity approaches along +z.
    quarter = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    positions = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    got = approach.pregrasp_positions(positions, np.stack([quarter, np.eye(3)]), [0.05, 0.1])
    np.testing.assert_allclose(got, [[0.1, 0.25, 0.3], [0.0, 0.0, -0.1]], atol=1e-15)
    np.testing.assert_allclose(approach.pregrasp_positions(positions[:1], np.eye(3)[None], 0.1),
                               [[0.1, 0.2, 0.2]], atol=1e-15)
    assert np.all(np.isnan(approach.pregrasp_positions(positions[:1], np.eye(3)[None], math.nan)))
    with pytest.raises(ParameterError, match='distances'):
        approach.pregrasp_positions(positions, np.stack([np.eye(3)] * 2), [0.1, 0.1, 0.1])


def test_within_approach_cone():
    rotations = np.stack([Rotation.from_euler('x', a, degrees=True).as_matrix()
                          for a in (0.0, 30.0, 44.0, 46.0, 120.0)])
    assert approach.within_approach_cone(rotations, (0, 0, 1)).tolist() == [
        True, True, True, False, False]
    assert approach.within_approach_cone(rotations, (0, 0, 1), math.radians(30.5)).tolist() == [
        True, True, False, False, False]
    assert approach.within_approach_cone(rotations, None).tolist() == [True] * 5
    assert approach.within_approach_cone(rotations, (0, 0, 1), math.pi).tolist() == [True] * 5


def test_approach_direction_conventions_and_bad_input():
    assert approach.approach_direction_from_vector((0, 0, 0)) is None
    np.testing.assert_allclose(approach.approach_direction_from_vector((0, 3, 4)), (0, 0.6, 0.8))
    rotations = np.eye(3)[None]
    with pytest.raises(ParameterError, match='zero vector'):
        approach.approach_angles(rotations, (0, 0, 0))
    with pytest.raises(ParameterError, match='finite'):
        approach.approach_angles(rotations, (0, math.nan, 1))
    with pytest.raises(ParameterError, match='finite'):
        approach.approach_direction_from_vector((0, math.inf, 1))
    with pytest.raises(ParameterError, match='max_angle'):
        approach.within_approach_cone(rotations, (0, 0, 1), -0.1)
    with pytest.raises(ParameterError, match='max_angle'):
        approach.within_approach_cone(rotations, (0, 0, 1), 4.0)
    with pytest.raises(ParameterError, match='shape'):
        approach.approach_angles(np.eye(3), (0, 0, 1))


def test_plan_params_normalise_huge_and_reject_zero_approach_directions():
    # Huge components must not overflow the norm into a zero direction.
    assert PlanParams(approach_direction=(1e280, 0.0, 0.0)).approach_direction == (1.0, 0.0, 0.0)
    np.testing.assert_allclose(PlanParams(approach_direction=(0.0, -3e300, 4e300)
                                          ).approach_direction, (0.0, -0.6, 0.8), rtol=1e-15)
    np.testing.assert_allclose(PlanParams(approach_direction=(0.0, 3e-3, 4e-3)
                                          ).approach_direction, (0.0, 0.6, 0.8), rtol=1e-15)
    with pytest.raises(ParameterError, match='non-zero'):
        PlanParams(approach_direction=(0.0, 0.0, 0.0))


# ---- approach path -----------------------------------------------------------------------

def test_path_boxes_at_the_identity_pose(gripper):
    boxes = approach.approach_path_boxes(gripper, [0.0, 0.0, 0.0], np.eye(3), 0.04,
                                         clearance=0.005, standoff=0.1)
    assert [box.part for box in boxes] == list(approach.PATH_PARTS)
    finger_m, finger_p, palm = boxes
    # Open at 0.05: finger at -y over y in [-0.04, -0.025]; z from -0.0425 - 0.1 to 0.0175.
    np.testing.assert_allclose(finger_m.half_extents, [0.0135, 0.0075, 0.08])
    np.testing.assert_allclose(finger_m.centre, [0.0, -0.0325, -0.0625])
    np.testing.assert_allclose(finger_p.centre, [0.0, 0.0325, -0.0625])
    # Palm: z from -0.0425 - 0.06 - 0.1 = -0.2025 to -0.0425.
    np.testing.assert_allclose(palm.half_extents, [0.0375, 0.075, 0.08])
    np.testing.assert_allclose(palm.centre, [0.0, 0.0, -0.1225])
    np.testing.assert_allclose(palm.rotation, np.eye(3))
    # Capped at max_opening: 0.08 + 0.01 -> 0.085, finger centre at 0.0425 + 0.0075.
    capped = approach.approach_path_boxes(gripper, [0, 0, 0], np.eye(3), 0.08, 0.005, 0.1)
    np.testing.assert_allclose(capped[1].centre, [0.0, 0.05, -0.0625])


def test_path_boxes_follow_the_pose_and_agree_with_the_batch(gripper):
    rotations = _random_rotations(5, seed=7)
    positions = np.random.default_rng(7).normal(size=(5, 3))
    widths = np.array([0.0, 0.02, 0.04, 0.07, 0.085])
    half, centres = approach.approach_path_box_arrays(gripper, positions, rotations, widths,
                                                      0.004, 0.08)
    for i in range(5):
        local = approach.approach_path_boxes(gripper, [0, 0, 0], np.eye(3), widths[i], 0.004, 0.08)
        posed = approach.approach_path_boxes(gripper, positions[i], rotations[i], widths[i],
                                             0.004, 0.08)
        for k, (a, b) in enumerate(zip(local, posed)):
            np.testing.assert_allclose(b.centre, positions[i] + rotations[i] @ a.centre,
                                       atol=1e-14)
            np.testing.assert_allclose(b.half_extents, a.half_extents)
            np.testing.assert_allclose(centres[i, k], b.centre, atol=1e-14)
            np.testing.assert_allclose(half[i, k], b.half_extents)


def test_path_boxes_contain_the_swept_open_gripper(gripper):
    # Every corner of the open fingers and palm at any point of the path lies in its box.
    position = np.array([0.01, 0.02, 0.03])
    rotation = _random_rotations(1, seed=9)[0]
    width, clearance, standoff = 0.03, 0.006, 0.09
    boxes = approach.approach_path_boxes(gripper, position, rotation, width, clearance, standoff)
    for back in (0.0, 0.03, 0.09):
        corners = support.gripper_box_corners(gripper, position[None], rotation[None],
                                              [width + 2 * clearance], [back])[0]
        for k, part in ((2, 0), (3, 1), (4, 2)):
            box = boxes[part]
            local = (corners[k] - box.centre) @ box.rotation
            assert np.all(np.abs(local) <= box.half_extents + 1e-12)
    # ... and the boxes are no larger: their corners are corners of the two ends.
    ends = np.concatenate([support.gripper_box_corners(
        gripper, position[None], rotation[None], [width + 2 * clearance], [back])[0]
        for back in (0.0, standoff)], axis=1)
    for k, box in zip((2, 3, 4), boxes):
        local = (ends[k] - box.centre) @ box.rotation
        np.testing.assert_allclose(np.abs(local).max(axis=0), box.half_extents, atol=1e-12)


def _fcl_box_collides(obstacles):
    """Return an exact box-vs-boxes query with fcl (the object: union of axis-aligned boxes)."""
    objects = [fcl.CollisionObject(fcl.Box(*size), fcl.Transform(np.asarray(centre, float)))
               for size, centre in obstacles]

    def box_collides(half, centre, rotation):
        box = fcl.CollisionObject(fcl.Box(*(2.0 * np.asarray(half))),
                                  fcl.Transform(np.asarray(rotation), np.asarray(centre)))
        return any(fcl.collide(box, other, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
                   for other in objects)
    return box_collides


def test_path_collides_with_an_overhang_above_the_grasp(gripper):
    # A 4 cm stem (z in [0, 0.1]) grasped from the side at z = 0.05, approach along +x, and
    # a 12 cm wide wall behind it at x in [-0.1, -0.08] (the object: the union of both).
    stem = ((0.04, 0.04, 0.1), (0.0, 0.0, 0.05))
    wall = ((0.02, 0.12, 0.12), (-0.09, 0.0, 0.05))
    collides = _fcl_box_collides([stem, wall])
    rotation = _rotation([0, 0, -1], [0, 1, 0], [1, 0, 0])  # closing y, approach +x
    position = np.array([0.0, 0.0, 0.05])
    # Fingertips at x = 0.0175, palm face at -0.0425, the preset's palm back at -0.1025: its
    # sweep meets the wall (the open fingers' reach back only to -0.0625); with a 1 cm palm
    # the fingers decide.
    assert approach.path_collides(collides, gripper, position, rotation, 0.04, 0.005,
                                  0.02) == 'palm'
    short = dataclasses.replace(gripper, palm_thickness=0.01)
    # Standoff 2 cm: the fingers reach back to x = -0.0625, the palm to -0.0725: free.
    assert approach.path_collides(collides, short, position, rotation, 0.04, 0.005, 0.02) == ''
    # Standoff 5 cm: the fingers' sweep reaches x = -0.0925 and meets the wall.
    assert approach.path_collides(collides, short, position, rotation, 0.04, 0.005,
                                  0.05) == 'finger_-y'
    # Open by less than the stem is wide, the fingers sweep through it.
    assert approach.path_collides(collides, short, position, rotation, 0.03, 0.004,
                                  0.02) == 'finger_-y'
    # Batch: same answers.
    got = approach.path_collisions(collides, short, np.stack([position] * 2),
                                   np.stack([rotation] * 2), [0.04, 0.04], 0.005, 0.05)
    assert got == ['finger_-y', 'finger_-y']


def test_path_collides_order_and_palm_switch(gripper):
    calls = []

    def only_palm(half, centre, rotation):
        calls.append(tuple(np.round(half, 6)))
        return half[1] > 0.05  # only the palm is that wide along y

    part = approach.path_collides(only_palm, gripper, [0, 0, 0], np.eye(3), 0.03)
    assert part == 'palm' and len(calls) == 3
    calls.clear()
    assert approach.path_collides(only_palm, gripper, [0, 0, 0], np.eye(3), 0.03,
                                  include_palm=False) == ''
    assert len(calls) == 2


def test_path_boxes_reject_bad_input(gripper):
    with pytest.raises(ParameterError, match='width'):
        approach.approach_path_boxes(gripper, [0, 0, 0], np.eye(3), -0.01)
    with pytest.raises(ParameterError, match='standoff'):
        approach.approach_path_boxes(gripper, [0, 0, 0], np.eye(3), 0.02, 0.005, -1.0)
    with pytest.raises(ParameterError, match='clearance'):
        approach.approach_path_boxes(gripper, [0, 0, 0], np.eye(3), 0.02, math.inf)
    with pytest.raises(ParameterError, match='rotation'):
        approach.approach_path_boxes(gripper, [0, 0, 0], np.ones((3, 3)), 0.02)
    with pytest.raises(ParameterError, match='position'):
        approach.approach_path_boxes(gripper, [0, 0, math.nan], np.eye(3), 0.02)


# ---- stroke margin -----------------------------------------------------------------------

def test_stroke_ok(gripper):
    # max_opening 0.085: room for 2 x 5 mm up to a width of 0.075.
    widths = np.array([0.0, 0.07, 0.075, 0.0751, 0.085])
    assert approach.stroke_ok(widths, gripper).tolist() == [True, True, True, False, False]
    assert approach.stroke_ok(widths, gripper, clearance=0.0).tolist() == [True] * 5
    assert approach.stroke_ok(0.085 - 2 * 0.0123, gripper, 0.0123)
    with pytest.raises(ParameterError, match='widths'):
        approach.stroke_ok([0.02, math.nan], gripper)
    with pytest.raises(ParameterError, match='widths'):
        approach.stroke_ok([-0.02], gripper)
    with pytest.raises(ParameterError, match='clearance'):
        approach.stroke_ok([0.02], gripper, clearance=-0.001)


def _fcl_mesh_collides(vertices, faces):
    """Return ``box_collides(half, centre, rotation)`` of fcl against a whole triangle mesh."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(vertices), len(faces))
    bvh.addSubModel(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32))
    bvh.endModel()
    mesh = fcl.CollisionObject(bvh, fcl.Transform())

    def box_collides(half, centre, rotation):
        box = fcl.CollisionObject(fcl.Box(*(2.0 * np.asarray(half))),
                                  fcl.Transform(np.asarray(rotation), np.asarray(centre)))
        return fcl.collide(box, mesh, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
    return box_collides


def test_grasps_meet_is_the_pose_or_the_path_of_each_grasp(gripper):
    # Two 4 cm cubes as obstacles and 300 random grasps around them: a grasp meets them when
    # one of its grasp-pose boxes (fingers with their sweep, the palm with a corridor of the
    # standoff) or of its approach-path boxes meets either cube, each box tested by fcl
    # against the whole mesh.
    cubes = [trimesh.creation.box((0.04, 0.04, 0.04)) for _ in range(2)]
    cubes[1].apply_translation((0.0, 0.09, 0.0))
    geometries = [ObjectGeometry(RayScene(c.vertices, c.faces)) for c in cubes]
    references = [_fcl_mesh_collides(c.vertices, c.faces) for c in cubes]
    rng = np.random.default_rng(5)
    n = 300
    positions = rng.uniform(-0.12, 0.2, (n, 3)) * (0.6, 1.0, 0.6)
    rotations = _random_rotations(n, 6)
    widths = rng.uniform(0.0, gripper.max_opening - 2.0 * gripper.pregrasp_clearance, n)
    standoff, clearance = 0.07, gripper.pregrasp_clearance
    got = approach.grasps_meet(geometries, gripper, positions, rotations, widths, standoff,
                               clearance)
    expected = []
    for position, rotation, width in zip(positions, rotations, widths):
        boxes = [(half, centre) for _, half, centre in geometries[0].gripper_boxes(
            gripper, position, rotation, width, 0.0, standoff)]
        boxes += [(box.half_extents, box.centre) for box in approach.approach_path_boxes(
            gripper, position, rotation, width, clearance, standoff)]
        expected.append(any(collides(half, centre, rotation) for collides in references
                            for half, centre in boxes))
    assert got.tolist() == expected
    assert 30 < sum(expected) < n - 30
    # The grasp-pose half alone is ``poses_meet``, whose boxes are those of gripper_boxes.
    alone = approach.poses_meet(geometries, gripper, positions, rotations, widths, standoff)
    assert alone.tolist() == [approach.pose_meets(geometries, gripper, p, r, w, standoff)
                              for p, r, w in zip(positions, rotations, widths)]
    assert np.all(got[alone])
    assert approach.grasps_meet([], gripper, positions, rotations, widths, standoff).sum() == 0


def test_pose_boxes_are_those_of_gripper_boxes(gripper):
    # The boxes of all poses at once hold the numbers of ObjectGeometry.gripper_boxes, pose by
    # pose (the same arithmetic), for a given corridor and for the mesh diagonal's.
    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    geometry = ObjectGeometry(RayScene(cube.vertices, cube.faces))
    rng = np.random.default_rng(7)
    n = 500
    positions = rng.normal(0.0, 0.1, (n, 3))
    rotations = _random_rotations(n, 8)
    widths = rng.uniform(0.0, gripper.max_opening, n)
    for standoff in (0.1, None):
        parts, halves, centres, turns = approach._pose_boxes(geometry, gripper, positions,
                                                             rotations, widths, standoff)
        for i in range(n):
            boxes = geometry.gripper_boxes(gripper, positions[i], rotations[i], widths[i], 0.0,
                                           standoff)
            assert parts == [part for part, _, _ in boxes]
            assert np.array_equal(halves[i], [half for _, half, _ in boxes])
            assert np.array_equal(centres[i], [centre for _, _, centre in boxes])
            assert np.array_equal(turns[i], rotations[i])
