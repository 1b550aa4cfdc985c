"""Tests of the pad depth from the grip force (``PlanParams.contact_depth = 'force'``)."""

import dataclasses
import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.mechanics import contact
from quadgrasp_core.mechanics.contact import mesh_kernels
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_ros.cli_parser import build_parser
from quadgrasp_ros.cli_plan import plan_params_option
from scipy.optimize import brentq
from test_contact import _sphere_cap_reference as sphere_cap
import trimesh

DEPTH = 0.002  # m, the presets' indentation_depth
STIFFNESS = 2.5e8  # Pa/m
PAD = (0.022, 0.035)  # m, the Robotiq 2F-85 pad
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def _cap_depth(radius, force):
    """Return the depth at which an exact spherical cap carries ``force`` (cap volume)."""
    return brentq(lambda d: STIFFNESS * math.pi * d * d * (3 * radius - d) / 3 - force,
                  1e-9, radius, xtol=1e-16, rtol=1e-15)


@pytest.fixture(scope='module', params=[0.02, 0.04, 0.08])
def ball(request):
    radius = request.param
    mesh = trimesh.creation.icosphere(subdivisions=6, radius=radius)
    return radius, contact.MeshContact(RayScene(mesh.vertices, mesh.faces))


@pytest.mark.parametrize('force', [5.0, 20.0])
def test_sphere_pressed_to_a_force_matches_the_closed_forms(ball, force):
    radius, mc = ball
    # First touch between samples: the pad centre 0.3 mm / 0.2 mm off the pole, 1 mm away.
    arrays = mc.patch_arrays([[0.0003, -radius - 0.001, 0.0002]], [Y], [X], PAD, DEPTH,
                             STIFFNESS, force=force)
    depth = arrays.max_pressure[0] / STIFFNESS
    assert arrays.in_contact[0] and 0.0 < depth < DEPTH
    assert arrays.normal_force[0] == pytest.approx(force, rel=1e-6)
    # The exact sphere: the cap of volume F / k.
    exact = _cap_depth(radius, force)
    area, _, e_n = sphere_cap(radius, exact)
    assert depth == pytest.approx(exact, rel=0.01)
    assert arrays.area[0] == pytest.approx(area, rel=0.01)
    assert arrays.e_n[0] == pytest.approx(e_n, rel=0.01)
    # Its paraboloid: F = k pi R d^2, a = sqrt(2 R d), e_n = 8 a / 15; the paraboloid itself
    # is off the sphere by about d / R in the area (5.7 % at R = 20 mm, F = 20 N).
    para = math.sqrt(force / (STIFFNESS * math.pi * radius))
    a = math.sqrt(2 * radius * para)
    assert depth == pytest.approx(para, rel=0.02)
    assert arrays.e_n[0] == pytest.approx(8 * a / 15, rel=0.02)
    if para / radius < 0.03:
        assert arrays.area[0] == pytest.approx(math.pi * a * a, rel=0.02)
    # The patch comes from that depth: the fixed-depth integration at it (the depth read back
    # from the pressure to a rounding; bit for bit in the kernel's test below).
    fixed = mc.patch_arrays([[0.0003, -radius - 0.001, 0.0002]], [Y], [X], PAD, depth,
                            STIFFNESS)
    for field in dataclasses.fields(fixed):
        np.testing.assert_allclose(getattr(arrays, field.name), getattr(fixed, field.name),
                                   rtol=1e-12, atol=0)


def test_e_n_grows_as_the_quarter_power_of_the_force(ball):
    radius, mc = ball
    low = mc.patch([0, -radius - 0.001, 0], Y, X, PAD, DEPTH, STIFFNESS, force=4.0)
    high = mc.patch([0, -radius - 0.001, 0], Y, X, PAD, DEPTH, STIFFNESS, force=16.0)
    assert high.e_n / low.e_n == pytest.approx(math.sqrt(2.0), rel=0.02)


def test_cylinder_along_the_pad_matches_the_strip_closed_form():
    radius, force = 0.05, 10.0
    cyl = trimesh.creation.cylinder(radius=radius, height=0.2, sections=720)
    mc = contact.MeshContact(RayScene(cyl.vertices, cyl.faces))
    # Pad normal +x, width along y (across the axis z), length 35 mm along the axis.
    patch = mc.patch([-radius - 0.0005, 0.0003, 0.002], X, Y, PAD, DEPTH, STIFFNESS,
                     force=force)
    # F = k L (4/3) d sqrt(2 R d): d = (3 F / (4 k L sqrt(2 R)))^(2/3).
    length = PAD[1]
    depth = (3 * force / (4 * STIFFNESS * length * math.sqrt(2 * radius))) ** (2.0 / 3.0)
    half = math.sqrt(2 * radius * depth)
    assert patch.normal_force == pytest.approx(force, rel=1e-6)
    assert patch.max_pressure / STIFFNESS == pytest.approx(depth, rel=0.01)
    assert patch.area == pytest.approx(2 * half * length, rel=0.01)
    assert patch.e_n == pytest.approx(contact.e_n_rectangle(half, length / 2), rel=0.01)


def test_flat_face_keeps_the_whole_pad_and_its_e_n():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    mc = contact.MeshContact(RayScene(box.vertices, box.faces))
    fixed = mc.patch([0, -0.06, 0], Y, X, PAD, DEPTH, STIFFNESS)
    pressed = mc.patch([0, -0.06, 0], Y, X, PAD, DEPTH, STIFFNESS, force=10.0)
    assert pressed.normal_force == pytest.approx(10.0, rel=1e-9)
    assert pressed.max_pressure == pytest.approx(10.0 / (PAD[0] * PAD[1]), rel=1e-9)
    assert pressed.area == pytest.approx(PAD[0] * PAD[1], rel=1e-12)
    assert pressed.e_n == pytest.approx(fixed.e_n, rel=1e-12)
    assert pressed.e_n == pytest.approx(contact.e_n_rectangle_uniform(0.011, 0.0175), rel=0.01)
    np.testing.assert_allclose(pressed.centroid, fixed.centroid, rtol=0, atol=1e-15)


def test_a_force_beyond_the_full_depth_keeps_the_full_depth():
    radius = 0.02
    ball = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    mc = contact.MeshContact(RayScene(ball.vertices, ball.faces))
    centres = [[0.0, -radius - 0.001, 0.0], [0.0004, -radius - 0.002, 0.0]]
    fixed = mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS)
    # 2 mm into a 20 mm sphere carries k pi R d^2 (1 - d / 3R) = 61 N: 100 N bottoms out.
    assert np.all(fixed.normal_force < 100.0)
    deep = mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS, force=100.0)
    for field in dataclasses.fields(fixed):
        np.testing.assert_array_equal(getattr(deep, field.name), getattr(fixed, field.name))


def test_off_is_the_fixed_depth_and_misses_stay_misses():
    radius = 0.02
    ball = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    mc = contact.MeshContact(RayScene(ball.vertices, ball.faces))
    centres = [[0.0, -radius - 0.001, 0.0], [0.5, 0.5, 0.5]]
    plain = mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS)
    off = mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS, force=None)
    for field in dataclasses.fields(plain):
        np.testing.assert_array_equal(getattr(off, field.name), getattr(plain, field.name))
    pressed = mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS, force=5.0)
    assert pressed.in_contact.tolist() == [True, False]
    assert pressed.normal_force[1] == 0.0 and math.isnan(pressed.e_n[1])
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match='force'):
            mc.patch_arrays(centres, [Y, Y], [X, X], PAD, DEPTH, STIFFNESS, force=bad)


def test_kernel_depths_load_the_pads_to_the_target():
    # Random smooth gap fields (bowls of random curvature and tilt): every solved depth
    # carries the target, to the tolerance or to the load's own steps (a cell switching from
    # the sub-cell to the whole-cell integration moves the load by up to a few 1e-5), and the
    # fixed kernel at that depth agrees bit for bit.
    rng = np.random.default_rng(7)
    nx, nz, hx, hz = 12, 18, 0.022 / 12, 0.035 / 18
    gx, gz = np.meshgrid((np.arange(nx) + 0.5) * hx - 0.011, (np.arange(nz) + 0.5) * hz - 0.0175,
                         indexing='ij')
    k = 20
    curv = rng.uniform(5.0, 1000.0, (k, 2))
    tilt = rng.uniform(-0.02, 0.02, (k, 2))
    gap = (0.5 * curv[:, 0, None, None] * gx ** 2 + 0.5 * curv[:, 1, None, None] * gz ** 2
           + tilt[:, 0, None, None] * gx + tilt[:, 1, None, None] * gz + 0.001)
    target = 10.0 / STIFFNESS
    out = mesh_kernels.nb_integrate_pads_at_load(gap, gx, gz, hx, hz, DEPTH, target)
    full = mesh_kernels.nb_integrate_pads(gap, gx, gz, hx, hz, DEPTH)
    depths = out[7]
    reached = full[3] > target
    assert reached.any() and (~reached).any()
    np.testing.assert_allclose(out[3][reached], target, rtol=1e-4)
    assert np.mean(np.abs(out[3][reached] / target - 1) <= mesh_kernels.LOAD_TOLERANCE) > 0.5
    assert np.all(depths[~reached] == DEPTH) and np.all(depths[reached] < DEPTH)
    for pad in np.flatnonzero(reached):
        again = mesh_kernels.nb_integrate_pads(gap[pad:pad + 1], gx, gz, hx, hz, depths[pad])
        for got, want in zip(out[:7], again):
            assert got[pad] == want[0]


def test_analytic_patch_pressed_to_a_force_is_the_closed_form():
    radius, force = 0.03, 12.0
    patch = contact.analytic_patch(1 / radius, 1 / radius, X, Z, [0, -radius, 0], Y,
                                   [0, -radius, 0], X, PAD, DEPTH, STIFFNESS, force=force)
    depth = math.sqrt(force / (STIFFNESS * math.pi * radius))
    a = math.sqrt(2 * radius * depth)
    assert patch.shape == 'ellipse'
    assert patch.normal_force == pytest.approx(force, rel=1e-6)
    assert patch.max_pressure / STIFFNESS == pytest.approx(depth, rel=1e-6)
    assert patch.e_n == pytest.approx(8 * a / 15, rel=1e-6)
    plane = contact.analytic_patch(0.0, 0.0, X, Z, [0, -radius, 0], Y, [0, -radius, 0], X,
                                   PAD, DEPTH, STIFFNESS, force=force)
    assert plane.normal_force == pytest.approx(force, rel=1e-12)
    assert plane.area == pytest.approx(PAD[0] * PAD[1], rel=1e-12)


def test_plan_params_contact_depth_and_its_force():
    hand = load_gripper('robotiq_2f85')
    assert PlanParams().contact_depth == 'fixed' and PlanParams().contact_force(hand) is None
    assert PlanParams(contact_depth='force').contact_force(hand) == hand.grip_force
    auto = PlanParams(contact_depth='force', auto_grip_force=True)
    assert auto.contact_force(hand) == hand.min_grip_force == 20.0
    unbounded = hand.with_overrides(min_grip_force=0.0)
    assert auto.contact_force(unbounded) == hand.grip_force
    assert PlanParams().candidate_key() != PlanParams(contact_depth='force').candidate_key()
    assert auto.candidate_key() != PlanParams(contact_depth='force').candidate_key()
    with pytest.raises(ParameterError, match='contact_depth'):
        PlanParams(contact_depth='deep')


@pytest.fixture(scope='module')
def sphere_plans():
    graspable = GraspableObject.from_mesh(*shapes.sphere(radius=0.03, subdivisions=4))
    hand = load_gripper('robotiq_2f85')
    # The centre of mass off the centre: gravity twists most grasps about their closing axis.
    params = PlanParams(max_grasps=200, robust_candidates=0, mass=0.3, min_separation=0.0,
                        keep_twins=True, center_of_mass=(0.0, 0.0, 0.015))
    return {depth: plan_grasps(graspable, hand, dataclasses.replace(params,
                                                                    contact_depth=depth))
            for depth in ('fixed', 'force')}, hand, params, graspable


def test_force_depth_lowers_e_n_and_raises_the_grip_force_on_a_sphere(sphere_plans):
    plans, hand, _, _ = sphere_plans
    fixed = {(g.surface_id, g.candidate_index): g for g in plans['fixed'].grasps}
    force = {(g.surface_id, g.candidate_index): g for g in plans['force'].grasps}
    common = sorted(set(fixed) & set(force))
    assert len(common) >= 10
    radius = 0.03
    # 20 N into a 30 mm sphere: d = sqrt(F / (k pi R)), e_n = 8/15 sqrt(2 R d).
    e_n = 8 / 15 * math.sqrt(2 * radius * math.sqrt(hand.grip_force
                                                    / (STIFFNESS * math.pi * radius)))
    ratios = []
    for key in common:
        for before, after in zip(fixed[key].contacts, force[key].contacts):
            assert after.normal_force == pytest.approx(hand.grip_force, rel=1e-4)
            assert before.normal_force > 3 * hand.grip_force
            assert after.e_n < 0.75 * before.e_n
            assert after.e_n == pytest.approx(e_n, rel=0.03)
        ratios.append(force[key].min_grip_force / fixed[key].min_grip_force)
    # Less torsional friction: no grasp needs less force (to the solver's tolerance), some
    # need clearly more.
    assert min(ratios) > 1.0 - 1e-3
    assert max(ratios) > 1.02


def test_fixed_depth_plans_are_those_of_the_default(sphere_plans):
    plans, hand, params, graspable = sphere_plans
    default = plan_grasps(graspable, hand, params)
    assert len(default.grasps) == len(plans['fixed'].grasps)
    for a, b in zip(default.grasps, plans['fixed'].grasps):
        assert a.min_grip_force == b.min_grip_force
        assert [c.e_n for c in a.contacts] == [c.e_n for c in b.contacts]
        np.testing.assert_array_equal(a.position, b.position)


def test_analytic_model_presses_to_the_force_too(sphere_plans):
    _, hand, params, graspable = sphere_plans
    plan = plan_grasps(graspable, hand, dataclasses.replace(
        params, max_grasps=5, contact_model='analytic', contact_depth='force'))
    assert plan.grasps
    for grasp in plan.grasps:
        for patch in grasp.contacts:
            assert patch.normal_force == pytest.approx(hand.grip_force, rel=1e-6)
            assert patch.max_pressure < hand.pad_stiffness * hand.indentation_depth


def test_cli_option_sets_the_plan_param():
    parser = build_parser()
    assert plan_params_option(parser.parse_args(['plan', 'sphere'])).contact_depth == 'fixed'
    args = parser.parse_args(['plan', 'sphere', '--contact-depth', 'force'])
    assert plan_params_option(args).contact_depth == 'force'
    with pytest.raises(SystemExit):
        parser.parse_args(['plan', 'sphere', '--contact-depth', 'deep'])
