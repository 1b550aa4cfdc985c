"""Objects lying on a table get grasps from the table postures, clear of the table."""

import math

import numpy as np
import pytest
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.regions import graspable_frames
from quadgrasp_core.grasping.candidates.tabletop import is_table_index, SETTLE_LIMIT, SETTLE_STEP
from quadgrasp_core.grasping.candidates.tabletop import settled, squeeze_stable, squeeze_widths
from quadgrasp_core.grasping.candidates.tabletop import table_points, table_postures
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


def _level_closing(t):
    """Return the top-down gripper frame (3, 3) closing at angle ``t`` (radians) from +y."""
    return gripper_rotation(np.array([math.sin(t), math.cos(t), 0.0]),
                            np.array([0.0, 0.0, -1.0]))


def test_settled_turns_to_the_least_span_of_the_ellipse():
    # Pads wider than the ellipse see its support width 2 sqrt(a^2 sin^2 t + b^2 cos^2 t),
    # least across the minor axis (t = 0) and growing monotonically to the major axis: a pose
    # off by a multiple of the step walks down to t = 0; from the major axis (a maximum) it
    # walks the limit; on the axis, and on a round section, it stays.
    a, b = 0.04, 0.03
    wide = HAND.with_overrides(pad_width=0.1, finger_width=0.1, pad_length=0.01)
    up = np.array([0.0, 0.0, 1.0])
    starts = np.radians([30.0, -20.0, 40.0, 0.0, 90.0])
    rotations = np.array([_level_closing(t) for t in starts])
    positions, turned_rotations, turned = settled(_ellipse_scene(a, b), wide,
                                                  np.zeros((len(starts), 3)), rotations, 0.2, up)
    assert turned.tolist() == [True, True, True, False, True]
    closings = turned_rotations[:, :, 1]
    angles = np.arctan2(closings[:, 0], closings[:, 1])
    expected = np.array([0.0, 0.0, 0.0, 0.0, 0.5 * math.pi - SETTLE_LIMIT])
    # Closing axes are lines: compare modulo a half turn.
    gap = np.abs((angles - expected + 0.5 * math.pi) % math.pi - 0.5 * math.pi)
    assert np.all(gap < 1e-9)
    # The turn keeps the closing axis level and the approach, and turns about the middle of
    # the touches (the centre, by symmetry).
    assert np.allclose(closings[:, 2], 0.0, atol=1e-12)
    assert np.allclose(turned_rotations[:, :, 2], rotations[:, :, 2], atol=1e-12)
    assert np.allclose(positions, 0.0, atol=1e-6)
    round_scene = _ellipse_scene(0.03, 0.03)
    _, _, round_turned = settled(round_scene, wide, np.zeros((len(starts), 3)), rotations, 0.2,
                                 up)
    assert not round_turned.any()


def test_table_postures_close_across_the_least_span_from_most_points():
    # An oval box standing on the table (100 x 72 mm, only its minor width fits the stroke)
    # turned 17 degrees about the normal. Its level side gives TABLE_POINTS points all around;
    # a point's inward normal is off the minor axis except near its ends, and flat pads closed
    # there turn the oval until they lie across it. The postures are turned likewise, and most
    # points get some (without the turn only those near the ends of the minor axis, 4 of 12,
    # passed the squeeze test). Each closes near the minor axis (closed form: the oval's least
    # support width): a posture is left where a further step narrows the span under its pads
    # by less than SQUEEZE_TOLERANCE (1 mm), which the support width 2 sqrt(b^2 + (a^2 - b^2)
    # sin^2 t) does up to t = 10 degrees; plus one step.
    a, b, yaw = 0.05, 0.036, math.radians(17.0)
    vertices, faces = elliptic_cylinder(a, b, 0.06, segments=128)
    turn = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0],
                     [0.0, 0.0, 1.0]])
    vertices = vertices @ turn.T
    minor = turn @ np.array([0.0, 1.0, 0.0])
    graspable = GraspableObject.from_mesh(vertices, faces, name='oval')
    plane = lowest_support_plane(vertices)
    params = PlanParams()
    points, with_postures = 0, set()
    for region, _ in graspable_frames(graspable, params.surface_types, params.max_curvature,
                                      HAND):
        points += len(table_points(region, HAND, graspable.mesh, plane)[0])
        for posture in table_postures(region, HAND, graspable.mesh, plane, graspable.scene):
            cosine = abs(float(posture.rotation[:, 1] @ minor))
            assert cosine >= math.cos(math.radians(10.0) + SETTLE_STEP)
            with_postures.add((region.id, (posture.index - 300) // 5))
    assert points >= 8
    assert len(with_postures) >= 0.75 * points
