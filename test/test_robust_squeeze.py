"""The squeeze in the robust quality: squeeze margins and robust_squeeze_margin, closed forms."""

import math

import numpy as np
import pytest
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.squeeze import line_margins, squeeze_margins
from quadgrasp_core.grasping.candidates.squeeze import SQUEEZE_GRID
from quadgrasp_core.grasping.metrics import DEFAULT_METRIC, METRICS
from quadgrasp_core.grasping.metrics import robust_log_margin_values
from quadgrasp_core.grasping.metrics import robust_squeeze_margin_values
from quadgrasp_core.grasping.metrics import ROBUST_SQUEEZE_TIE_WEIGHT, squeeze_held_samples
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.results import Grasp
from quadgrasp_core.grasping.selection import robustness, weight
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation.shapes import builtin_object
from quadgrasp_core.primitives import elliptic_cylinder
from quadgrasp_core.scene import lowest_support_plane, Scene
from test_squeeze import _tapered_block as tapered_block

HAND = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5, grip_force=10.0)
# Gripper frame = mesh frame: x along the pad width, y closing, z approach.
POSE = np.eye(3)


def _tapered_block(taper):
    """
    Return test_squeeze's tapered block, 24 mm long: widest 1 mm beyond the pad's edge.

    Its widest part lies within the finger's width (27 mm) by less than the pad layer the
    collision check leaves, so perturbed samples keep their fingers clear of it.
    """
    return tapered_block(taper, half_length=0.012)


def _nominal_margin(taper, mu):
    vertices, faces = _tapered_block(taper)
    scene = RayScene(vertices, faces)
    hand = HAND.with_overrides(friction_coefficient=mu)
    closed = ObjectGeometry(scene).close_pads(hand, np.zeros((1, 3)), POSE[None])
    return squeeze_margins(scene, hand, closed['position'], POSE[None], closed['width'],
                           closed['touch_face'], mu)[0]


@pytest.mark.parametrize('degrees', [0.0, 10.0, 20.0, 28.0, 35.0])
@pytest.mark.parametrize('mu', [0.5, 0.6])
def test_the_squeeze_margin_of_a_tapered_block_is_mu_over_tan_taper(degrees, mu):
    # Closed form: the first touch lies on a side whose normal is `taper` from the closing
    # axis; within the friction cone (taper <= atan(mu)) nothing is spent: inf. Beyond it the
    # resultants lie along the side normals and their line along y, so the friction the
    # squeeze needs is tan(taper) and its margin mu / tan(taper).
    taper = math.radians(degrees)
    expected = math.inf if taper <= math.atan(mu) else mu / math.tan(taper)
    assert _nominal_margin(taper, mu) == pytest.approx(expected, rel=1e-9)


def _ellipse_reference(a, b, phi, hand, mu):
    """
    Return the line margin of pads closing along ``phi`` on the ellipse x^2/a^2 + y^2/b^2 = 1.

    Independent of the mesh: each ray of the pad's grid (the same offsets across the pad as
    ``squeeze._pressed_grids``) meets the exact ellipse where the quadratic along the ray has
    its first root; the penetration is the pad's ``indentation_depth`` past the first touch
    less the ray's distance beyond it; the resultant is the penetration-weighted centroid and
    the direction of the penetration-weighted inward normals (x / a^2, y / b^2), and the pad
    at +y mirrors the one at -y through the centre (the ellipse is centrally symmetric).
    """
    closing = np.array([math.cos(phi), math.sin(phi)])
    across = np.array([math.sin(phi), -math.cos(phi)])
    u = np.linspace(-0.5, 0.5, SQUEEZE_GRID) * hand.pad_width
    inverse = np.array([1.0 / a ** 2, 1.0 / b ** 2])
    quad_a = np.sum(closing ** 2 * inverse)
    quad_b = 2.0 * u * np.sum(across * closing * inverse)
    quad_c = u ** 2 * np.sum(across ** 2 * inverse) - 1.0
    disc = quad_b ** 2 - 4.0 * quad_a * quad_c
    meets = disc >= 0.0
    t = np.where(meets, (-quad_b - np.sqrt(np.where(meets, disc, 0.0))) / (2.0 * quad_a), np.inf)
    depth = np.where(meets, t.min() + hand.indentation_depth - t, 0.0).clip(min=0.0)
    points = u[:, None] * across + t[:, None] * closing
    inward = -points * inverse
    inward /= np.linalg.norm(inward, axis=1)[:, None]
    centroid = (depth[:, None] * np.where(meets[:, None], points, 0.0)).sum(axis=0) / depth.sum()
    normal = (depth[:, None] * np.where(meets[:, None], inward, 0.0)).sum(axis=0)
    cosine = (-centroid / np.linalg.norm(centroid)) @ (normal / np.linalg.norm(normal))
    return mu * cosine / math.sqrt(1.0 - cosine ** 2)


def _ellipse_pose(degrees):
    """Return the pose closing along ``degrees`` in the xy plane, approaching along z."""
    phi = math.radians(degrees)
    closing = np.array([math.cos(phi), math.sin(phi), 0.0])
    approach = np.array([0.0, 0.0, 1.0])
    return np.column_stack([np.cross(closing, approach), closing, approach])


@pytest.mark.parametrize('degrees', [20.0, 45.0, 70.0])
def test_pads_closing_off_the_axes_of_an_ellipse_spend_friction_on_the_squeeze(degrees):
    # Flat pads closing on an elliptic cylinder along a direction that is not an axis of the
    # ellipse first touch where the surface is parallel to them (inside any friction cone:
    # squeeze_margins gives inf), yet the two contacts do not face each other along the
    # closing axis: the squeeze turns the object unless friction holds it, and its line margin
    # is mu / tan of the angle between the resultants' line and their normals. Reference: the
    # exact ellipse at the same rays. Tolerance: the 512-sided mesh's facets tilt the face
    # normals up to pi / 512 x a / b = 0.5 degrees from the ellipse's, which is up to 5 % of
    # the 11 degree line angle at 20 degrees; their penetration-weighted mean is nearer (0.1-0.5
    # % at 512 sides, 2-3 % at 128 and 256, converging as the sides double): 2 %.
    a, b, mu = 0.03, 0.02, 0.5
    vertices, faces = elliptic_cylinder(a, b, 0.1, segments=512)
    scene = RayScene(vertices, faces)
    pose = _ellipse_pose(degrees)
    closed = ObjectGeometry(scene).close_pads(HAND, np.zeros((1, 3)), pose[None])
    args = (scene, HAND, closed['position'], pose[None], closed['width'])
    expected = _ellipse_reference(a, b, math.radians(degrees), HAND, mu)
    assert 1.0 < expected < 10.0  # inside the cone, with friction spent
    assert line_margins(*args, mu)[0] == pytest.approx(expected, rel=0.02)
    assert squeeze_margins(*args, closed['touch_face'], mu)[0] == math.inf


def test_the_samples_of_an_ellipse_grasp_off_its_axes_keep_the_nominal_twist():
    # The robustness samples of that grasp (45 degrees: a line margin of 1.24) first touch
    # inside their cones, yet each is bounded by the nominal line margin with its own friction
    # (the exact ellipse's, within 3 % for the 128-sided mesh as above), so the quality is at most
    # log(1.24 x the largest friction factor) / log(100), far below robust_log_margin.
    a, b = 0.03, 0.02
    vertices, faces = elliptic_cylinder(a, b, 0.03, segments=128)
    graspable = GraspableObject.from_mesh(vertices, faces)
    phi = math.radians(45.0)
    width = 2.0 * math.hypot(a * math.cos(phi), b * math.sin(phi))
    grasp = Grasp(rank=1, position=np.zeros(3), rotation=_ellipse_pose(45.0), quality=0.0,
                  opening_width=width, surface_id=0, surface_type=SurfaceType.ELLIPTIC_CYLINDER,
                  contacts=(), candidate_index=0)
    params = PlanParams(mass=0.02, robust_samples=16)
    context = weight.weight_context(graspable, params)
    outcomes = robustness.sample_outcomes([grasp], Scene.of(graspable), HAND, params, context)
    factors = robustness.sample_perturbations(grasp, params)[2]
    held = np.isfinite(outcomes.forces[0])
    assert held.sum() >= 12
    nominal = _ellipse_reference(a, b, phi, HAND, HAND.friction_coefficient)
    assert np.all(outcomes.squeeze[0][held] <= 1.03 * nominal * factors[held])
    force = weight.check_force(HAND, params)
    squeezed = robust_squeeze_margin_values(outcomes.forces, outcomes.squeeze, force,
                                            tie_weight=0.0)[0]
    assert squeezed <= math.log(1.03 * nominal * factors.max()) / math.log(100.0)
    assert squeezed < 0.5 * robust_log_margin_values(outcomes.forces, force)[0]


def _grasp(vertices):
    """Return a grasp of a block at the origin, closing along y, approaching along z."""
    width = float(np.ptp(vertices[:, 1]))
    return Grasp(rank=1, position=np.zeros(3), rotation=POSE, quality=0.0,
                 opening_width=width, surface_id=0, surface_type=SurfaceType.PLANE,
                 contacts=(), candidate_index=0)


def _outcomes(taper, params):
    vertices, faces = _tapered_block(taper)
    graspable = GraspableObject.from_mesh(vertices, faces)
    grasp = _grasp(vertices)
    context = weight.weight_context(graspable, params)
    outcomes = robustness.sample_outcomes([grasp], Scene.of(graspable), HAND, params, context)
    return outcomes, robustness.sample_perturbations(grasp, params)[2]


def test_a_grasp_whose_closing_pushes_the_object_loses_its_robust_quality():
    # Offsets of 0.5 mm per axis: a pad moved further along x leaves the strip at its edge and
    # its finger meets the wider part of the block (a collision, not the squeeze).
    params = PlanParams(mass=0.02, robust_samples=16, position_sigma=0.0005)
    # Squarely: the sides lie flat on the pads, every sample's first touch is within its cone.
    square, _ = _outcomes(0.0, params)
    assert np.all(np.isinf(square.squeeze))
    # Tapered by 40 degrees: each sample turns the pads by a few degrees (2 per axis), its
    # friction by 10 % per sigma; its squeeze margin mu_i / tan(theta_i) has theta_i within
    # 4 angle sigmas of the taper, so it is below (1.5 mu) / tan(40 - 8 degrees) = 1.2 ...
    taper = math.radians(40.0)
    tapered, factors = _outcomes(taper, params)
    mu = HAND.friction_coefficient * factors
    q = tapered.squeeze[0]
    held = np.isfinite(tapered.forces[0])
    assert held.sum() >= 12
    theta = np.arctan(mu[held] / q[held])
    assert np.all(np.abs(theta - taper) < 4.0 * params.angle_sigma)
    # ... and the planner's statics (pad normals) hold the weight in those samples anyway.
    force = weight.check_force(HAND, params)
    log_margin = robust_log_margin_values(tapered.forces, force)[0]
    squeezed = robust_squeeze_margin_values(tapered.forces, tapered.squeeze, force,
                                            tie_weight=0.0)[0]
    square_value = robust_squeeze_margin_values(square.forces, square.squeeze, force,
                                                tie_weight=0.0)[0]
    assert log_margin > 0.3 and square_value > 0.3
    # The quality of the squeezed grasp counts each sample at min(m_i, q_i) < 1.2: at most
    # log(1.2) / log(100) = 0.04, below a tenth of the square grasp's.
    assert squeezed <= math.log(1.2) / math.log(100.0) + 1e-12
    assert squeezed < 0.1 * square_value
    assert square_value == pytest.approx(robust_log_margin_values(square.forces, force)[0])


def test_the_metric_in_closed_form():
    # Margins against 10 N: 10, 5, 0 (fails), 2; squeeze margins inf, 4, inf, 0.5. The
    # samples count at 10, 4, 0 and 0.5: log(10) / log(100) = 1/2, log(4) / log(100), 0, 0.
    forces = [[1.0, 2.0, math.inf, 5.0]]
    squeeze = [[math.inf, 4.0, math.inf, 0.5]]
    expected = (0.5 + math.log(4.0) / math.log(100.0)) / 4.0
    assert robust_squeeze_margin_values(forces, squeeze, 10.0, tie_weight=0.0)[0] == (
        pytest.approx(expected))
    # The default adds 0.01 robust_log_margin: the samples at 10, 5, 0 and 2.
    log_margin = (0.5 + math.log(5.0) / math.log(100.0) + math.log(2.0) / math.log(100.0)) / 4.0
    assert ROBUST_SQUEEZE_TIE_WEIGHT == 0.01
    assert robust_squeeze_margin_values(forces, squeeze, 10.0)[0] == pytest.approx(
        expected + 0.01 * log_margin)
    # Without a squeeze to spend it is robust_log_margin (times 1.01).
    assert robust_squeeze_margin_values(forces, [[math.inf] * 4], 10.0)[0] == pytest.approx(
        1.01 * robust_log_margin_values(forces, 10.0)[0])
    assert robust_log_margin_values(forces, 10.0)[0] == pytest.approx(log_margin)
    with pytest.raises(ParameterError, match='squeeze'):
        robust_squeeze_margin_values(forces, [[1.0]], 10.0)
    with pytest.raises(ParameterError, match='saturation'):
        robust_squeeze_margin_values(forces, squeeze, 10.0, saturation=1.0)


def test_grasps_the_squeeze_zeroes_are_ordered_by_their_weight_margins():
    # Every sample of both grasps is squeezed out of the cone (q = 0.8): the squeeze part is 0
    # for both, and the term 0.01 robust_log_margin ranks the one holding 20 times its weight
    # (0.01 log 20 / log 100) above the one holding 2 times it (0.01 log 2 / log 100).
    forces = [[0.5] * 4, [5.0] * 4]
    squeeze = [[0.8] * 4, [0.8] * 4]
    values = robust_squeeze_margin_values(forces, squeeze, 10.0)
    assert values == pytest.approx([0.01 * math.log(20.0) / math.log(100.0),
                                    0.01 * math.log(2.0) / math.log(100.0)])
    with pytest.raises(ParameterError, match='tie_weight'):
        robust_squeeze_margin_values(forces, squeeze, 10.0, tie_weight=-1.0)


def test_it_is_the_default_and_the_old_metrics_stay_selectable():
    assert DEFAULT_METRIC == 'robust_squeeze_margin' == PlanParams().metric
    for name in ('l1', 'linf', 'margin', 'robust', 'robust_margin', 'robust_log_margin'):
        assert name in METRICS.names()
        assert PlanParams(metric=name).metric == name


def test_the_samples_that_hold_are_those_with_a_margin_above_one():
    # The closed-form case above: margins 10, 5, 0 (fails), 2 against squeeze inf, 4, inf, 0.5:
    # the first two hold, the third fails its weight, the fourth is squeezed out.
    forces = [[1.0, 2.0, math.inf, 5.0]]
    squeeze = [[math.inf, 4.0, math.inf, 0.5]]
    assert squeeze_held_samples(forces, squeeze, 10.0).tolist() == [[True, True, False, False]]
    # Exactly the weight (margin 1) is not more than it: that sample's term is 0.
    assert squeeze_held_samples([[10.0]], [[math.inf]], 10.0).tolist() == [[False]]
    with pytest.raises(ParameterError, match='squeeze'):
        squeeze_held_samples(forces, [[1.0]], 10.0)


def holds_some_sample(grasp, grip_force):
    """
    Return whether a sample holds: its force within grip_force, min(margin, squeeze) > 1.

    True for a grasp whose samples were not drawn (nothing predicts it to fail).
    """
    if grasp.sample_grip_forces is None:
        return True
    forces = np.asarray(grasp.sample_grip_forces, dtype=np.float64)
    margins = np.where(forces <= grip_force, grip_force / forces, 0.0)
    return bool(np.any(np.minimum(margins, grasp.sample_squeeze_margins) > 1.0))


def test_no_grasp_that_no_sample_holds_is_ranked_before_one_that_a_sample_holds():
    # The built-in duck on its table, 17 grasps at safety factor 1: among them are grasps no
    # robustness sample holds (squeezed out or too heavy in every sample); the contact pairs
    # first ordering used to put one of them, a new contact pair, before a repeat that holds.
    vertices, faces = builtin_object('duck')
    scene = Scene.of(GraspableObject.from_mesh(vertices, faces), lowest_support_plane(vertices))
    result = plan_grasps(scene, HAND, PlanParams(max_grasps=17, safety_factor=1.0))
    holds = [holds_some_sample(g, HAND.grip_force) for g in result.grasps]
    assert len(holds) == 17 and holds[0] and not all(holds)
    first_failure = holds.index(False)
    assert not any(holds[first_failure:])
    # Within each part the metric's order stands, but for the contact pairs first.
    assert result.grasps[0].quality == max(g.quality for g in result.grasps)
