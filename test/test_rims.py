"""Tests of the rim postures and the pad-tilt model: cups held across the wall, pads that tilt."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.candidates import rims
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.selection import robustness, weight
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.mechanics import holding, patch_tilt
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.primitives import disk_rings, loft, Profile
from quadgrasp_core.scene import lowest_support_plane, Scene

# The procedural mug's defaults (shapes.mug): outer radius, wall, height.
OUTER, WALL, HEIGHT = 0.04, 0.005, 0.095
HAND = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5, grip_force=10.0)


def _yawed(vertices, degrees):
    a = math.radians(degrees)
    rotation = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                         [0.0, 0.0, 1.0]])
    return vertices @ rotation.T


def _plan(vertices, faces, plane=True):
    graspable = GraspableObject.from_mesh(vertices, faces)
    scene = Scene.of(graspable, lowest_support_plane(vertices)) if plane else Scene.of(graspable)
    return plan_grasps(scene, HAND, PlanParams(max_grasps=40))


@pytest.fixture(scope='module')
def mug_plan():
    vertices, faces = shapes.mug()
    return _plan(vertices, faces)


def test_upright_mug_gets_rim_grasps_one_pad_inside_one_outside(mug_plan):
    rim = [g for g in mug_plan.grasps if rims.is_rim_index(g.candidate_index)]
    assert len(rim) >= 4
    for grasp in rim:
        # From above, closing horizontally across the wall.
        np.testing.assert_allclose(grasp.rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
        assert abs(grasp.rotation[2, 1]) < 1e-9
        radii = sorted(float(np.hypot(*c.centroid[:2])) for c in grasp.contacts)
        # Pressure centroids on the inner and the outer wall (within the indentation).
        assert radii[0] == pytest.approx(OUTER - WALL, abs=HAND.indentation_depth)
        assert radii[1] == pytest.approx(OUTER, abs=HAND.indentation_depth)
        assert grasp.opening_width == pytest.approx(WALL, abs=2.0 * HAND.indentation_depth)
        # The pads lie wholly below the lip: top edge at least half a wall below the top.
        top_edge = float(grasp.position[2]) + 0.5 * HAND.pad_length
        assert top_edge <= HEIGHT - 0.5 * WALL + 1e-6
        assert top_edge >= HEIGHT - 0.5 * WALL - 0.005
        assert grasp.min_grip_force <= HAND.grip_force


def test_rim_grasps_follow_the_mug_not_its_yaw(mug_plan):
    vertices, faces = shapes.mug()
    turned = _plan(_yawed(vertices, 37.0), faces)
    count = sum(bool(rims.is_rim_index(g.candidate_index)) for g in mug_plan.grasps)
    assert count == sum(bool(rims.is_rim_index(g.candidate_index)) for g in turned.grasps)


def test_no_rim_postures_without_a_cavity_or_a_table():
    vertices, faces = shapes.can()  # closed top: no cavity open upwards, wall too thick
    plan = _plan(vertices, faces)
    assert not any(rims.is_rim_index(i) for _, i in plan.verdicts)
    vertices, faces = shapes.mug()
    plan = _plan(vertices, faces, plane=False)
    assert not any(rims.is_rim_index(i) for _, i in plan.verdicts)


def _recessed_can(radius=0.03, height=0.1, lip=0.0015, recess=0.004, segments=64):
    """Return a closed can whose lid lies ``recess`` below a lip ``lip`` thick (a real can)."""
    profile = Profile(2.0 * math.pi * radius / segments)
    profile.point(0.0, 0.0, 0.0)
    disk_rings(profile, radius, radius, 0.0, outward=True)
    profile.line(radius, radius, height)
    profile.line(radius - lip, radius - lip, height)
    profile.line(radius - lip, radius - lip, height - recess)
    disk_rings(profile, radius - lip, radius - lip, height - recess, outward=False)
    return loft(profile.array(), segments)


def test_no_rim_postures_on_a_can_lip_over_a_solid_body():
    # The lip is a thin wall with a cavity open upwards, but below it the can is solid.
    vertices, faces = _recessed_can()
    plan = _plan(vertices, faces)
    assert not any(rims.is_rim_index(i) for _, i in plan.verdicts)


def test_lying_bottle_gets_grasps_clear_of_the_table():
    vertices, faces = shapes.bottle()
    vertices = vertices @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T
    vertices = vertices - [0.0, 0.0, vertices[:, 2].min()]
    plan = _plan(vertices, faces)
    assert plan.grasps
    for grasp in plan.grasps:
        assert grasp.rotation[2, 2] <= 1e-9  # from above or from the side, never from below
        assert grasp.support_clearance >= HAND.support_clearance - 1e-9


# ---- the pad-tilt model

def _centroid_of_linear_pressure(alpha, beta, a, b, n=400):
    """Return the pressure centroid of p = 1 + alpha x / a + beta z / b on [-a, a] x [-b, b]."""
    x = (np.arange(n) + 0.5) / n * 2.0 * a - a
    z = (np.arange(n) + 0.5) / n * 2.0 * b - b
    xx, zz = np.meshgrid(x, z)
    p = 1.0 + alpha * xx / a + beta * zz / b
    assert p.min() >= -1e-12
    return np.array([(p * xx).sum(), (p * zz).sum()]) / p.sum()


def test_rectangle_kern_is_the_centroid_set_of_full_contact():
    a, b = 0.011, 0.0175
    kern = patch_tilt.kern_vertices([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]],
                                    a, b)[0]
    # Pressure on the edge of lift-off at two corners (alpha, beta on |alpha| + |beta| = 1):
    # the centroids are the kern's vertices and the points between them.
    for alpha, beta, vertex in ((1.0, 0.0, 0), (-1.0, 0.0, 1), (0.0, 1.0, 2), (0.0, -1.0, 3)):
        c = _centroid_of_linear_pressure(alpha, beta, a, b)
        np.testing.assert_allclose(c, kern[vertex][[0, 2]], atol=1e-7)
    c = _centroid_of_linear_pressure(0.5, 0.5, a, b)
    assert abs(c[0]) / a + abs(c[1]) / b == pytest.approx(1.0 / 3.0, abs=1e-4)


def test_circle_kern_quarter_radius():
    # Linear pressure 1 + x / r on the disc of radius r, zero at its edge: centroid at r / 4.
    r, n = 0.01, 800
    x = (np.arange(n) + 0.5) / n * 2.0 * r - r
    xx, yy = np.meshgrid(x, x)
    inside = xx ** 2 + yy ** 2 <= r ** 2
    p = np.where(inside, 1.0 + xx / r, 0.0)
    assert (p * xx).sum() / p.sum() == pytest.approx(patch_tilt.KERN_FRACTION_CIRCLE * r,
                                                     rel=2e-3)


@pytest.mark.parametrize('offset', [0.02, 0.04, 0.08])
def test_tilt_force_matches_the_rim_closed_form(offset):
    # Pads across a wall of width w along y, the weight W offset d along y, gravity -z: the
    # moment W d about x is held by friction along z (f_1 = mu F, f_2 = W - mu F, arm w / 2)
    # and the pads' centroids shifted by k = pad_length / 6 along z in opposite senses:
    # w / 2 (2 mu F - W) + 2 k F = W d, so F = W (d + w / 2) / (mu w + 2 k).
    w, mu, weight, length = 0.005, 0.5, 2.0, 0.035
    k = length / 6.0
    centres = np.array([[0.0, 0.5 * w, 0.0], [0.0, -0.5 * w, 0.0]])
    kerns = patch_tilt.kern_vertices(centres, [[1.0, 0.0, 0.0]] * 2, [[0.0, 0.0, 1.0]] * 2,
                                     0.011, 0.5 * length)
    normals = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    force = patch_tilt.min_grip_force_tilt(kerns, normals, [1.0, 0.0, 0.0], [1e-4, 1e-4], mu,
                                           weight, [0.0, offset, 0.0], [[0.0, 0.0, -1.0]])
    expected = weight * (offset + 0.5 * w) / (mu * w + 2.0 * k)
    assert weight <= 2.0 * mu * expected  # the closed form's regime
    assert force == pytest.approx(expected, rel=1e-6)


def test_tilt_force_without_a_kern_is_the_point_contact_force():
    rng = np.random.default_rng(3)
    points = np.array([[0.0, 0.02, 0.0], [0.0, -0.02, 0.0]]) + rng.normal(0, 0.002, (2, 3))
    normals = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    com = np.array([0.01, 0.03, -0.02])
    dirs = holding.gravity_directions((0.0, 0.0, -1.0), math.radians(10.0), samples=5)
    expected = holding.min_grip_force(points, normals, [0.004, 0.004], 0.5, 1.5, com, dirs,
                                      tangents=[1.0, 0.0, 0.0], coupled=True,
                                      method='lp').force
    kerns = points[:, None, :]  # a kern of one point: the pressure centroid fixed
    force = patch_tilt.min_grip_force_tilt(kerns, normals, [1.0, 0.0, 0.0], [0.004, 0.004],
                                           0.5, 1.5, com, dirs)
    assert force == pytest.approx(expected, rel=1e-6)
    # A kern can only help.
    wide = patch_tilt.kern_vertices(points, [[1.0, 0.0, 0.0]] * 2, [[0.0, 0.0, 1.0]] * 2,
                                    0.011, 0.0175)
    assert patch_tilt.min_grip_force_tilt(wide, normals, [1.0, 0.0, 0.0], [0.004, 0.004], 0.5,
                                          1.5, com, dirs) <= force * (1.0 + 1e-9)


def test_tilt_rejects_bad_input():
    with pytest.raises(ParameterError):
        patch_tilt.kern_vertices([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]],
                                 -0.01, 0.01)
    with pytest.raises(ParameterError):
        patch_tilt.min_grip_force_tilt(np.zeros((3, 1, 3)), np.eye(3)[:2], [0.0, 0.0, 1.0],
                                       [0.0, 0.0], 0.5, 1.0, [0.0, 0.0, 0.0],
                                       [[0.0, 0.0, -1.0]])


def test_unperturbed_robustness_samples_of_a_rim_grasp_need_its_own_force(mug_plan, monkeypatch):
    # A sample with no offset, turn or friction change closes the pads where the grasp has
    # them (from the pre-grasp opening, onto the wall: not across the whole mug), so it needs
    # the grasp's own pad-tilt force (within the samples' coarser 12 x 12 patches), not the
    # point-contact force, which is several times larger for a rim grasp.
    grasp = next(g for g in mug_plan.grasps if rims.is_rim_index(g.candidate_index))
    params = PlanParams(robust_samples=2)

    def still(grasp, params):
        return np.zeros((2, 3)), np.broadcast_to(np.eye(3), (2, 3, 3)), np.ones(2)

    monkeypatch.setattr(robustness, 'sample_perturbations', still)
    scene = mug_plan.scene
    context = weight.weight_context(scene.graspable, params, scene.support)
    forces = robustness.sample_grip_forces([grasp], scene, HAND, params, context)[0]
    point = weight.contact_grip_forces(*weight.contact_arrays([grasp], params.e_n_model),
                                       context, HAND, params)[0]
    assert point > 2.0 * grasp.min_grip_force
    np.testing.assert_allclose(forces, grasp.min_grip_force, rtol=0.1)
