"""Objects lying on a table get grasps from the table postures, clear of the table."""

import math

import numpy as np
import pytest
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.tabletop import is_table_index, squeeze_stable
from quadgrasp_core.grasping.candidates.tabletop import squeeze_widths
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import gripper_rotation, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.primitives import elliptic_cylinder
from quadgrasp_core.scene import lowest_support_plane, Scene

# A quarter turn about x: a bottle standing on z = 0 lies on its side (bench_resting.py).
QUARTER_X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
HAND = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5, grip_force=10.0)


def _finger_corners(gripper, grasp):
    """Return the 16 corners (16, 3) of both finger boxes of a grasp, metres (mesh frame)."""
    half = 0.5 * grasp.opening_width
    corners = []
    for side in (-1.0, 1.0):
        for y in (half, half + gripper.finger_thickness):
            for x in (-0.5 * gripper.finger_width, 0.5 * gripper.finger_width):
                # The fingertip end (pad centre + pad_length / 2 along the approach) and the
                # finger's root a finger depth back.
                for z in (0.5 * gripper.pad_length,
                          0.5 * gripper.pad_length - gripper.finger_depth):
                    corners.append(grasp.position + grasp.rotation @ np.array([x, side * y, z]))
    return np.array(corners)


def _lying(name):
    vertices, faces = shapes.builtin_object(name)
    return vertices @ QUARTER_X.T, faces


@pytest.mark.parametrize('name, auto', [('duck', False), ('elliptic_bottle', True)])
def test_lying_object_gets_table_grasps_clear_of_the_table(name, auto):
    # Without the table postures the lying duck got no grasp at 10 N (bench/results/resting.md);
    # the lying elliptic bottle's neck needs ~33 N against the weight's torque about the closing
    # axis, so it is planned with the grip force chosen per grasp.
    vertices, faces = _lying(name)
    plane = lowest_support_plane(vertices)
    graspable = GraspableObject.from_mesh(vertices, faces, name=name)
    plan = plan_grasps(Scene.of(graspable, plane), HAND,
                       PlanParams(max_grasps=10, auto_grip_force=auto))
    table = [g for g in plan.grasps if is_table_index(g.candidate_index)]
    assert table, plan.counts
    up = np.asarray(plane.normal)
    for grasp in plan.grasps:
        heights = _finger_corners(HAND, grasp) @ up + plane.offset
        assert heights.min() >= HAND.support_clearance - 1e-6
        assert grasp.opening_width + 2.0 * HAND.pregrasp_clearance <= HAND.max_opening + 1e-9
        # From above or from the side, never from below.
        assert float(grasp.rotation[:, 2] @ up) <= 1e-9
    for grasp in table:
        # A level closing axis, and both contacts between the pads (on the closing line's
        # pads within half a pad length along the approach of the pad centres).
        assert abs(float(grasp.rotation[:, 1] @ up)) < 1e-9
        for patch in grasp.contacts:
            local = grasp.rotation.T @ (patch.centroid - grasp.position)
            assert abs(local[2]) <= 0.5 * HAND.pad_length + 1e-6
            assert abs(abs(local[1]) - 0.5 * grasp.opening_width) <= HAND.indentation_depth
            assert float(patch.centroid @ up + plane.offset) >= 0.0


def _ellipse_scene(a, b):
    vertices, faces = elliptic_cylinder(a, b, 0.06, segments=256)
    return RayScene(vertices, faces)


def test_squeeze_widths_match_the_ellipse_width_function():
    # Pads wider than the ellipse: the span along a direction at angle t from the minor axis
    # is the support width 2 sqrt(a^2 sin^2 t + b^2 cos^2 t) (up to the 256-gon's faceting
    # and the ray grid over the pad).
    a, b = 0.04, 0.02
    wide = HAND.with_overrides(pad_width=0.1, finger_width=0.1, pad_length=0.01)
    scene = _ellipse_scene(a, b)
    angles = np.radians([0.0, 10.0, 20.0, 35.0, 90.0])
    rotations = np.array([gripper_rotation(np.array([math.sin(t), math.cos(t), 0.0]),
                                           np.array([0.0, 0.0, -1.0])) for t in angles])
    widths, _, _ = squeeze_widths(scene, wide, np.zeros((len(angles), 3)), rotations, 0.2)
    expected = 2.0 * np.sqrt(a ** 2 * np.sin(angles) ** 2 + b ** 2 * np.cos(angles) ** 2)
    # The grid's rays are 15 mm apart: the tangent point lies at most 7.5 mm from one, where
    # the ellipse falls back by at most x^2 / (2 rho_min), rho_min = b^2 / a = 10 mm.
    assert np.all(widths <= expected + 1e-6)
    assert np.all(widths >= expected - 2.0 * 0.0075 ** 2 / (2.0 * b ** 2 / a) - 1e-4)


def test_squeeze_is_stable_across_the_short_axis_only():
    # The diameter function's second derivative at a contact pair is rho_1 + rho_2 - w:
    # across the minor axis 2 a^2 / b - 2 b = 120 mm > 0 (stable), across the major axis
    # 2 b^2 / a - 2 a = -60 mm < 0 (the squeeze turns the ellipse away).
    a, b = 0.04, 0.02
    scene = _ellipse_scene(a, b)
    down = np.array([0.0, 0.0, -1.0])
    rotations = np.array([gripper_rotation(np.array([0.0, 1.0, 0.0]), down),
                          gripper_rotation(np.array([1.0, 0.0, 0.0]), down)])
    stable = squeeze_stable(scene, HAND, np.zeros((2, 3)), rotations, 0.2)
    assert stable.tolist() == [True, False]
    # A round section is neutral (w constant): it passes within the tolerance.
    round_scene = _ellipse_scene(0.03, 0.03)
    assert squeeze_stable(round_scene, HAND, np.zeros((2, 3)), rotations, 0.2).tolist() == [
        True, True]
