"""Closed-form tests of the weight-aware ranking and the robustness, through the planner."""

import dataclasses
import math

import numpy as np
import pytest
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.rejections import no_grasp_explanation
from quadgrasp_core.grasping.selection import robustness, weight
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.mechanics import holding
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import Scene

G = holding.STANDARD_GRAVITY
MU = 0.5
# The 8-edge polytope lies inside the elliptic limit surface and contains its ball of radius
# rho (holding.py): the polyhedral force is between the elliptic one and the elliptic one / rho
# when the contacts lie on their common normal line; along pure friction the ratio is at most
# 1 / cos(pi / 8).
RHO = holding.polytope_inradius(holding.DEFAULT_FRICTION_EDGES)
PURE_FRICTION = 1.0 / math.cos(math.pi / holding.DEFAULT_FRICTION_EDGES)
# All candidates, no thinning, so that a test can pick the grasp it reasons about.
ALL = {'max_grasps': 1000, 'keep_twins': True, 'min_separation': 0.0, 'robust_candidates': 0}


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85').with_overrides(friction_coefficient=MU,
                                                       grip_force=50.0)


@pytest.fixture(scope='module')
def sphere():
    return GraspableObject.from_mesh(*shapes.sphere(radius=0.03, subdivisions=4))


@pytest.fixture(scope='module')
def cylinder():
    return GraspableObject.from_mesh(*shapes.elliptic_cylinder(a=0.025, b=0.025, length=0.12))


@pytest.fixture(scope='module')
def box():
    return GraspableObject.from_mesh(*shapes.box((0.04, 0.06, 0.08)))


def _closing(grasp):
    return np.asarray(grasp.rotation)[:, 1]


def test_sphere_through_its_centre_needs_m_g_over_2_mu(sphere, gripper):
    mass = 0.3
    # A vertical lift: the gripper comes from above, so it closes horizontally.
    params = PlanParams(mass=mass, gravity_cone=0.0, metric='margin',
                        approach_direction=(0.0, 0.0, -1.0),
                        max_approach_angle=math.radians(5.0), **ALL)
    result = plan_grasps(sphere, gripper, params)
    assert result.grasps and result.mass == pytest.approx(mass)
    best = result.grasps[0]
    assert best.ranking_metric == 'margin' and best.rank == 1
    assert abs(_closing(best)[2]) < 0.01  # the meshed sphere's fitted frame
    # Friction holds the weight; no squeeze torque: the pads' centroids lie on the line
    # through the centre.
    elliptic = mass * G / (2.0 * MU)
    assert elliptic * (1.0 - 1e-3) <= best.min_grip_force <= elliptic * PURE_FRICTION
    assert best.weight_margin == pytest.approx(gripper.grip_force / best.min_grip_force)
    # Coupled fingers: a grasp closing along gravity (from the side) holds by unequal normal
    # forces, the lower finger carrying the weight: f1 - f2 = m g, f2 >= 0, mean m g / 2.
    side = plan_grasps(sphere, gripper, dataclasses.replace(
        params, approach_direction=None, max_approach_angle=math.pi))
    vertical = [g for g in side.grasps if abs(_closing(g)[2]) > 0.999]
    assert vertical
    for grasp in vertical:
        # Exactly m g / 2 for contacts on the vertical through the centre of mass; the meshed
        # sphere's pressure centroids miss it by a fraction of a millimetre.
        assert 0.5 * mass * G * (1.0 - 1e-9) <= grasp.min_grip_force
        assert grasp.min_grip_force == pytest.approx(0.5 * mass * G, rel=0.05)


def test_cylinder_with_offset_centre_of_mass_needs_the_torsional_closed_form(cylinder,
                                                                             gripper):
    axis = np.array([0.0, 0.0, 1.0])
    first = plan_grasps(cylinder, gripper, PlanParams(**ALL))
    across = [g for g in first.grasps if abs(_closing(g) @ axis) < 1e-6]
    assert across
    # The closed form below needs equal pads: the grasp whose two patches are most alike.
    grasp = min(across, key=lambda g: abs(g.contacts[0].e_n - g.contacts[1].e_n))
    middle = np.mean([c.centroid for c in grasp.contacts], axis=0)
    gravity = np.cross(axis, _closing(grasp))
    mass, offset = 0.2, 0.02
    params = PlanParams(mass=mass, center_of_mass=tuple(middle + offset * axis),
                        gravity=tuple(gravity), gravity_cone=0.0, **ALL)
    result = plan_grasps(cylinder, gripper, params)
    same = [g for g in result.grasps if (g.surface_id, g.candidate_index)
            == (grasp.surface_id, grasp.candidate_index)]
    assert len(same) == 1
    held = same[0]
    e_n = np.array([c.e_n for c in held.contacts])
    assert e_n[0] == pytest.approx(e_n[1], rel=1e-6)
    d = (np.asarray(params.center_of_mass) - middle) @ axis
    elliptic = mass * G / (2.0 * MU) * math.sqrt(1.0 + (d / e_n.mean()) ** 2)
    assert elliptic * (1.0 - 1e-9) <= held.min_grip_force <= elliptic / RHO
    # The same grasp with the centre of mass on the contact line needs only m g / (2 mu).
    centred = plan_grasps(cylinder, gripper, dataclasses.replace(
        params, center_of_mass=tuple(middle)))
    plain = [g for g in centred.grasps if (g.surface_id, g.candidate_index)
             == (grasp.surface_id, grasp.candidate_index)][0]
    assert plain.min_grip_force < held.min_grip_force
    assert plain.min_grip_force <= mass * G / (2.0 * MU) * PURE_FRICTION


def test_too_heavy_for_the_grip_force_gets_no_grasp_and_says_why(sphere, gripper):
    weak = gripper.with_overrides(grip_force=5.0)
    result = plan_grasps(sphere, weak, PlanParams(mass=20.0))
    assert result.grasps == []
    assert result.counts['rejected_grip_force'] > 0
    text = no_grasp_explanation(result.counts, weak.max_opening, 200.0, 0.0)
    assert 'grip_force' in text and 'raise grip_force' in text


def test_open_mesh_without_mass_takes_the_hull_fallback_and_warns(gripper):
    vertices, faces = shapes.elliptic_cylinder(a=0.025, b=0.025, length=0.12)
    top = np.flatnonzero(np.all(vertices[faces][:, :, 2] > 0.0599, axis=1))
    assert len(top) > 0
    opened = np.delete(faces, top[:1], axis=0)
    graspable = GraspableObject.from_mesh(vertices, opened)
    result = plan_grasps(graspable, gripper, PlanParams(density=500.0))
    assert 'not closed' in result.warning and 'convex hull' in result.warning
    hull = 500.0 * math.pi * 0.025 ** 2 * 0.12
    assert result.mass == pytest.approx(hull, rel=0.02)
    given = plan_grasps(graspable, gripper, PlanParams(mass=0.1))
    assert given.warning == '' and given.mass == 0.1


def _context(graspable, params):
    return weight.weight_context(graspable, params)


def test_robustness_is_seeded_bounded_and_order_free(sphere, gripper):
    params = PlanParams(mass=0.3, robust_samples=8, position_sigma=0.004, **ALL)
    grasps = plan_grasps(sphere, gripper, params).grasps[:6]
    context = _context(sphere, params)
    first = robustness.robustness(grasps, Scene.of(sphere), gripper, params, context)
    again = robustness.robustness(grasps, Scene.of(sphere), gripper, params, context)
    reverse = robustness.robustness(grasps[::-1], Scene.of(sphere), gripper, params, context)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, reverse[::-1])
    assert first.shape == (6,) and np.all((first >= 0.0) & (first <= 1.0))
    assert np.all(np.isin(first * params.robust_samples, np.arange(9)))
    other = robustness.robustness(grasps, Scene.of(sphere), gripper,
                                  dataclasses.replace(params, seed=1), context)
    assert np.all((other >= 0.0) & (other <= 1.0))
    with pytest.raises(Exception, match='robustness'):
        robustness.robustness(grasps, Scene.of(sphere), gripper, params, context, deadline=0.0)


def test_well_centred_sphere_grasp_is_fully_robust(sphere, gripper):
    params = PlanParams(mass=0.1, gravity_cone=0.0, metric='robust', robust_candidates=50,
                        position_sigma=1e-5, angle_sigma=1e-5, friction_sigma=0.0)
    result = plan_grasps(sphere, gripper, params)
    best = result.grasps[0]
    assert best.ranking_metric == 'robust' and best.robustness == 1.0
    assert best.quality == 1.0


def _box_edge_grasps(box, gripper, params, overlaps):
    """
    Return a box grasp and its copies moved along the pad width until ``overlaps`` overlap.

    The grasp closes across the 40 mm side with its pads on the large faces, pad width along
    x; each copy keeps that many metres of the pad (22 mm wide) on the box.
    """
    grasps = plan_grasps(box, gripper, params).grasps
    grasp = next(g for g in grasps if abs(_closing(g)[0]) > 0.999
                 and abs(np.asarray(g.rotation)[2, 0]) > 0.999)
    x_axis = np.asarray(grasp.rotation)[:, 0]
    vertices = box.mesh.vertices
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    half_extent = 0.5 * np.ptp(vertices, axis=0) @ np.abs(x_axis)
    shifted = []
    for overlap in overlaps:
        target = half_extent + 0.5 * gripper.pad_width - overlap
        shifted.append(dataclasses.replace(grasp, position=grasp.position + (
            target - (grasp.position - centre) @ x_axis) * x_axis))
    return grasp, shifted


def test_grasp_hanging_over_a_box_edge_is_less_robust(box, gripper):
    # A pre-grasp clearance of 20 mm per side: no sample offset (5 mm per axis) puts an open
    # finger into the box, so only the pad's overlap decides.
    gripper = gripper.with_overrides(pregrasp_clearance=0.02)
    params = PlanParams(mass=0.05, **ALL)
    # Only 3 mm of the 22 mm pad overlaps the box.
    grasp, (shifted,) = _box_edge_grasps(box, gripper, params, (0.003,))
    loose = dataclasses.replace(params, robust_samples=64, position_sigma=0.005,
                                angle_sigma=math.radians(2.0), friction_sigma=0.2)
    context = _context(box, loose)
    centred, edgy = robustness.robustness([grasp, shifted], Scene.of(box), gripper, loose,
                                          context)
    assert centred > 0.9
    # The pad leaves the box once the object is 3 mm further out (P = 0.27 per axis sample).
    assert 0.0 < edgy < 0.9 and edgy < centred


@pytest.mark.parametrize('e_n_model', ['stress', 'ciocarlie'])
def test_robustness_sample_passes_while_both_pads_overlap_the_box(
        box, gripper, e_n_model, monkeypatch):
    # Samples moved along the pad width only (no turn, nominal friction) from a grasp keeping
    # 3 mm of the pad on the box: a sample moved t outwards keeps 3 mm - t. A light load holds
    # on any overlap of a few millimetres, so a sample passes exactly when both pads still
    # overlap the box (the contact patches of 12 cells across the pad resolve 2 mm).
    params = PlanParams(mass=0.01, e_n_model=e_n_model, **ALL)
    grasp, (shifted,) = _box_edge_grasps(box, gripper, params, (0.003,))
    moves = np.array([-0.004, -0.001, 0.0, 0.001, 0.005, 0.009])
    overlap = 0.003 - moves
    outwards = np.asarray(shifted.rotation)[:, 0]
    centre = 0.5 * (box.mesh.vertices.min(axis=0) + box.mesh.vertices.max(axis=0))
    if (shifted.position - centre) @ outwards < 0.0:
        outwards = -outwards

    def moved(grasp, params):
        return (moves[:, None] * outwards, np.broadcast_to(np.eye(3), (len(moves), 3, 3)),
                np.ones(len(moves)))

    monkeypatch.setattr(robustness, 'sample_perturbations', moved)
    samples = dataclasses.replace(params, robust_samples=len(moves))
    got = robustness.sample_grip_forces([shifted, grasp], Scene.of(box), gripper, samples,
                                        _context(box, samples)) <= gripper.grip_force
    np.testing.assert_array_equal(got[0], overlap > 0.0)
    # The centred grasp keeps its whole pad on the box for every move.
    assert got[1].all()


def test_robustness_sample_fails_where_the_open_finger_starts_in_the_box(
        box, gripper, monkeypatch):
    # Samples moved along the closing axis only from a centred grasp across the box: the pads
    # start closing from the pre-grasp opening around the moved pose, so the pad on the side
    # moved towards starts pregrasp_clearance - |t| outside its face. Beyond the clearance it
    # starts inside the box and the sample fails; within it the pads close onto the same faces
    # and the sample holds (closed form: passes exactly when |t| < pregrasp_clearance).
    params = PlanParams(mass=0.01, **ALL)
    grasp, _ = _box_edge_grasps(box, gripper, params, ())
    clearance = gripper.pregrasp_clearance
    moves = np.array([-1.4, -0.8, 0.0, 0.5, 0.9, 1.2]) * clearance
    closing = np.asarray(grasp.rotation)[:, 1]

    def moved(grasp, params):
        return (moves[:, None] * closing, np.broadcast_to(np.eye(3), (len(moves), 3, 3)),
                np.ones(len(moves)))

    monkeypatch.setattr(robustness, 'sample_perturbations', moved)
    samples = dataclasses.replace(params, robust_samples=len(moves))
    got = robustness.sample_grip_forces([grasp], Scene.of(box), gripper, samples,
                                        _context(box, samples))[0] <= gripper.grip_force
    np.testing.assert_array_equal(got, np.abs(moves) < clearance)


@pytest.mark.parametrize('metric', ['robust_margin', 'robust'])
def test_fewer_grasps_are_the_first_grasps_of_more(gripper, metric):
    # Asking for fewer grasps returns the first ones of a longer list: the re-ranking of the
    # places whose robustness is scored late does not depend on max_grasps. The built-in can
    # brought a candidate from outside the leading ten into the first places when this was
    # broken (max_grasps 2 ranked another grasp first).
    vertices, faces = shapes.builtin_object('can')
    can = GraspableObject.from_mesh(vertices, faces)
    many = plan_grasps(can, gripper, PlanParams(metric=metric, max_grasps=10)).grasps
    assert len(many) >= 5
    for count in (1, 2, 5):
        few = plan_grasps(can, gripper, PlanParams(metric=metric, max_grasps=count)).grasps
        assert [(g.surface_id, g.candidate_index) for g in few] == [
            (g.surface_id, g.candidate_index) for g in many[:count]]
        assert [g.quality for g in few] == [g.quality for g in many[:count]]
