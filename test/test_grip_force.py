"""The grip force per grasp and the robust margin: closed forms, the cap, auto mode, outputs."""

import dataclasses
import json
import math

import numpy as np
import pytest
from quadgrasp_core.grasping.metrics import ROBUST_MARGIN_SATURATION, robust_margin_values
from quadgrasp_core.grasping.metrics import robust_margins
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.selection import weight
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.mechanics import holding
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.serving import plan_keys, records
from quadgrasp_core.serving.database import GraspDatabase
from quadgrasp_ros.cli_io import load_mesh
from quadgrasp_ros.cli_parser import build_parser, CliError
from quadgrasp_ros.cli_plan import fixed_grip_force, plan_params_option

G = holding.STANDARD_GRAVITY
MU = 0.5
FACTOR = weight.GRIP_FORCE_SAFETY_FACTOR
RHO = holding.polytope_inradius(holding.DEFAULT_FRICTION_EDGES)


@pytest.fixture(scope='module')
def gripper():
    # No least force: the recommendation is the factor times the need (the floor is tested
    # on its own below).
    return dataclasses.replace(load_gripper('robotiq_2f85').with_overrides(
        friction_coefficient=MU, grip_force=10.0), min_grip_force=0.0)


def _horizontal_grasp(mass, cone, half_width=0.03):
    """Return contact arrays and the load of a grasp closing along y through the centre."""
    directions = holding.gravity_directions((0.0, 0.0, -1.0), cone,
                                            samples=weight.GRAVITY_SAMPLES)
    context = weight.WeightContext(mass=mass, center_of_mass=np.zeros(3),
                                   gravity=np.array([0.0, 0.0, -1.0]), directions=directions)
    points = np.array([[[0.0, -half_width, 0.0], [0.0, half_width, 0.0]]])
    normals = np.array([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    e_n = np.full((1, 2), 0.004)
    tangents = np.array([[1.0, 0.0, 0.0]])
    return (points, normals, e_n, tangents), context


def test_a_horizontal_grasp_needs_m_g_over_2_mu_and_is_recommended_times_the_factor(gripper):
    # Gravity along the pads, the centre of mass on the contact line: each pad carries m g / 2
    # by friction, no torsion, so F_min = m g / (2 mu); the 8-edge polytope has a generator
    # along z (a vertex: exact).
    mass = 0.8
    arrays, context = _horizontal_grasp(mass, 0.0)
    force, = weight.contact_grip_forces(*arrays, context, gripper, PlanParams(gravity_cone=0.0))
    assert force == pytest.approx(mass * G / (2.0 * MU), rel=1e-9)
    recommended, = weight.recommended_grip_forces([force], gripper)
    assert recommended == pytest.approx(1.5 * mass * G / (2.0 * MU), rel=1e-9)


def test_the_recommendation_is_at_least_the_grippers_least_setting():
    # The 2F-85's published range starts at 20 N: 0.8 kg needs m g / (2 mu) = 7.85 N, 1.5
    # times that (11.8 N) is no setting, so 20 N; 2 kg needs 19.6 N, recommended 29.4 N.
    preset = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=MU)
    assert preset.min_grip_force == 20.0
    needed = np.array([0.8, 2.0]) * G / (2.0 * MU)
    np.testing.assert_allclose(weight.recommended_grip_forces(needed, preset),
                               [20.0, 1.5 * 2.0 * G / (2.0 * MU)], rtol=1e-12)
    assert np.isnan(weight.recommended_grip_forces([np.inf], preset)[0])


def _yawed(arrays, com, degrees):
    """Return contact arrays and a centre of mass turned about the vertical (gravity) axis."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    points, normals, e_n, tangents = arrays
    return (points @ turn.T, normals @ turn.T, e_n, tangents @ turn.T), com @ turn.T


def test_the_force_of_a_grasp_does_not_depend_on_its_yaw(gripper):
    # A grasp whose closing axis is 30 deg off world x and whose centre of mass lies off the
    # contact line: the cone's worst direction depends on the grasp, so a ring that starts at
    # world x (holding.gravity_directions) gives another force at each yaw; the ring turned to
    # the grasp (WeightContext.rings) gives one force. Gravity is the yaw axis: the yawed
    # problem is the same physical problem, so the forces must agree to round-off.
    cone = math.radians(10.0)
    (points, normals, e_n, tangents), context = _horizontal_grasp(0.4, cone)
    turn = _yawed((points, normals, e_n, tangents), np.zeros(3), 30.0)[0]
    com = np.array([0.012, 0.004, -0.02])
    params = PlanParams(gravity_cone=cone)
    forces, fixed = [], []
    for degrees in (0.0, 7.0, 22.5, 45.0, 100.0):
        arrays, moved = _yawed(turn, com, degrees)
        load = dataclasses.replace(context, center_of_mass=moved)
        forces.append(weight.contact_grip_forces(*arrays, load, gripper, params)[0])
        shared = holding.min_grip_force_batch(
            arrays[0], arrays[1], arrays[2], MU, load.weight, moved, context.directions,
            max_force=gripper.max_grip_force, tangents=arrays[3], coupled=True)
        fixed.append(float(shared.force[0]))
    assert np.ptp(forces) <= 1e-9 * forces[0], forces
    assert np.ptp(fixed) > 1e-4 * fixed[0], fixed  # the world-fixed ring does depend on it
    # Both sample the same cone: they agree within the ring's sampling error.
    assert max(fixed) == pytest.approx(forces[0], rel=0.05)


def test_rings_are_the_cone_turned_to_each_closing_axis():
    nominal, cone = np.array([0.0, 0.0, -1.0]), math.radians(10.0)
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.3], [0.0, 0.0, 1.0]])
    fallbacks = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    rings = holding.gravity_rings(nominal, cone, 9, axes, fallbacks)
    assert rings.shape == (3, 9, 3)
    assert np.allclose(np.linalg.norm(rings, axis=2), 1.0)
    assert np.allclose(rings[:, 0], nominal)
    assert np.allclose(rings[:, 1:] @ nominal, math.cos(cone))  # on the cone
    # The first ring direction tilts towards the closing axis (projected), or the fallback
    # where the axis is along gravity; the others follow every 45 deg.
    first = rings[:, 1] - math.cos(cone) * nominal
    towards = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0] / np.sqrt(2.0)])
    assert np.allclose(first / math.sin(cone), towards)
    assert np.allclose(holding.gravity_rings(nominal, cone, 9, axes[:1], fallbacks[:1])[0],
                       holding.gravity_directions(nominal, cone, 9, reference=axes[0]))


def test_the_gravity_cone_factor_of_coupled_fingers(gripper):
    # Gravity tilted by a towards the closing axis: the coupled fingers' normal forces differ
    # by m g sin a, the lighter one, f - m g sin(a) / 2, carries half of m g cos a by friction:
    # f = (m g / 2)(cos a / mu + sin a), i.e. m g / (2 mu) times the cone factor
    # cos a + mu sin a (larger than the tilt across the axis needs). The polytope's value
    # lies between that and it / rho.
    mass, cone = 0.8, math.radians(10.0)
    arrays, context = _horizontal_grasp(mass, cone)
    force, = weight.contact_grip_forces(*arrays, context, gripper, PlanParams(gravity_cone=cone))
    exact = mass * G / (2.0 * MU) * (math.cos(cone) + MU * math.sin(cone))
    assert exact * (1.0 - 1e-9) <= force <= exact / RHO
    assert force > mass * G / (2.0 * MU)


def test_the_force_is_linear_in_the_mass_and_the_recommendation_is_monotone_and_capped(
        gripper):
    masses = np.array([0.1, 0.5, 2.0, 8.0, 18.0, 40.0])
    forces = []
    for mass in masses:
        arrays, context = _horizontal_grasp(float(mass), 0.0)
        forces.append(weight.contact_grip_forces(*arrays, context, gripper,
                                                 PlanParams(gravity_cone=0.0))[0])
    forces = np.array(forces)
    finite = np.isfinite(forces)
    np.testing.assert_allclose(forces[finite], masses[finite] * G / (2.0 * MU), rtol=1e-9)
    # Beyond max_grip_force no force holds: inf, and no recommendation (NaN).
    assert not finite[-1] and masses[-1] * G / (2.0 * MU) > gripper.max_grip_force
    recommended = weight.recommended_grip_forces(forces, gripper)
    assert np.isnan(recommended[-1])
    assert np.all(np.diff(recommended[finite]) >= 0.0)
    np.testing.assert_allclose(recommended[finite], np.minimum(
        FACTOR * forces[finite], gripper.max_grip_force), rtol=1e-12)
    # 18 kg needs 177 N: 1.5 times that is above the 2F-85's 235 N, so it is capped.
    assert recommended[finite][-1] == gripper.max_grip_force < FACTOR * forces[finite][-1]


def test_check_force_is_the_grip_force_or_max_over_the_factor(gripper):
    assert weight.check_force(gripper, PlanParams()) == gripper.grip_force
    assert weight.check_force(gripper, PlanParams(auto_grip_force=True)) == pytest.approx(
        235.0 / FACTOR)


def test_the_robust_margin_saturates_at_the_safety_factor():
    assert ROBUST_MARGIN_SATURATION == FACTOR
    forces = np.array([[2.0] * 16, [1.0] * 16, [8.0] * 16, [8.0] * 15 + [np.inf],
                       [8.0] * 2 + [np.inf] * 14])
    values = robust_margin_values(forces, [0.02, 0.01, 0.03, 0.03, 0.04], 10.0)
    # 5 and 10 times the weight saturate at 1.5: the epsilon orders them; 1.25 times stays
    # below, one failing sample of 16 scales it by 15/16; with most samples failing the
    # quartile is 0 and the surviving fraction still counts (half of it).
    middle = (1.0 + 1.25 / 1.5) / 2.0
    np.testing.assert_allclose(values, [1.0 + 2e-5, 1.0 + 1e-5, middle + 3e-5,
                                        15.0 / 16.0 * middle + 3e-5, 1.0 / 16.0 + 4e-5],
                               rtol=1e-12)


def test_with_the_force_chosen_per_grasp_the_margins_are_against_the_nominal_force():
    # Checked at 157 N, grasps needing 15 N and 20 N hold every sample; against 157 N both
    # margins saturate (10.5 and 7.9 times), against the nominal 20 N they do not (1.33, 1).
    forces = np.array([[15.0] * 16, [20.0] * 16])
    saturated = robust_margin_values(forces, [0.0, 0.0], 157.0)
    np.testing.assert_allclose(saturated, [1.0, 1.0])
    nominal = robust_margin_values(forces, [0.0, 0.0], 157.0, margin_force=20.0)
    np.testing.assert_allclose(nominal, [(1.0 + (20.0 / 15.0) / 1.5) / 2.0,
                                         (1.0 + 1.0 / 1.5) / 2.0], rtol=1e-12)


def test_robust_margins_against_order_statistics():
    rng = np.random.default_rng(7)
    forces = rng.uniform(1.0, 20.0, (5, 16))
    forces[1, :3] = np.inf  # three failing samples: margin 0
    forces[2, :] = np.inf
    values = robust_margins(forces, 10.0, quantile=0.25)
    for row, value in zip(forces, values):
        margins = np.sort(np.where(np.isfinite(row), 10.0 / row, 0.0))
        # The 0.25 quantile of 16 order statistics: 3/4 of the way from the 4th to the 5th.
        assert value == pytest.approx(margins[3] + 0.75 * (margins[4] - margins[3]), rel=1e-12)
    assert values[2] == 0.0
    # Monotone: a sample needing less force never lowers the value; one more failure never
    # raises it.
    easier = forces.copy()
    easier[0, 5] *= 0.5
    assert robust_margins(easier, 10.0)[0] >= values[0]
    harder = forces.copy()
    harder[0, 6] = np.inf
    assert robust_margins(harder, 10.0)[0] <= values[0]


@pytest.fixture(scope='module')
def sphere():
    return GraspableObject.from_mesh(*shapes.sphere(radius=0.03, subdivisions=3))


SMALL = {'max_grasps': 3, 'robust_candidates': 3, 'robust_samples': 8}


def test_auto_mode_grasps_a_heavy_object_that_10_newtons_reject(sphere, gripper):
    # Two contacts with normal forces f_1 + f_2 = 2 f transmit at most 2 f sqrt(1 + mu^2), so
    # 2.5 kg needs f >= m g / (2 sqrt(1 + mu^2)) = 11.0 N whatever the grasp: no grasp at 10 N;
    # auto mode chooses up to 235 N / 1.5 = 157 N.
    params = PlanParams(mass=2.5, **SMALL)
    fixed = plan_grasps(sphere, gripper, params)
    assert not fixed.grasps and fixed.counts['rejected_grip_force'] > 0
    auto = plan_grasps(sphere, gripper, dataclasses.replace(params, auto_grip_force=True))
    assert auto.grasps
    limit = gripper.max_grip_force / FACTOR
    for grasp in auto.grasps:
        assert 2.5 * G / (2.0 * math.hypot(1.0, MU)) <= grasp.min_grip_force <= limit
        forces = np.asarray(grasp.sample_grip_forces)
        assert forces.shape == (SMALL['robust_samples'],)
        surviving = forces[forces <= limit]
        assert grasp.robustness == pytest.approx(len(surviving) / len(forces))
        needed = max(grasp.min_grip_force, surviving.max(initial=0.0))
        assert grasp.recommended_grip_force == pytest.approx(
            min(FACTOR * needed, gripper.max_grip_force), rel=1e-12)
        assert grasp.weight_margin == pytest.approx(limit / grasp.min_grip_force)
    # Auto mode rejects the grasps needing more than max_grip_force / 1.5, and so does a fixed
    # grip_force of max_grip_force (the same safety factor); with a factor of 1.0 the fixed
    # force keeps those needing up to max_grip_force: at 20 kg some candidates lie between.
    heavy = dataclasses.replace(params, mass=20.0, auto_grip_force=True)
    chosen = plan_grasps(sphere, gripper, heavy)
    strong = gripper.with_overrides(grip_force=gripper.max_grip_force)
    fixed = plan_grasps(sphere, strong, dataclasses.replace(heavy, auto_grip_force=False))
    bare = plan_grasps(sphere, strong, dataclasses.replace(heavy, auto_grip_force=False,
                                                           safety_factor=1.0))
    assert all(g.min_grip_force <= limit for g in chosen.grasps + fixed.grasps)
    assert fixed.counts['rejected_grip_force'] == chosen.counts['rejected_grip_force']
    assert fixed.counts['feasible'] == chosen.counts['feasible']
    assert any(limit < g.min_grip_force <= gripper.max_grip_force for g in bare.grasps)
    assert chosen.counts['rejected_grip_force'] > bare.counts['rejected_grip_force']


def test_a_fixed_force_returns_only_grasps_it_holds_with_the_safety_factor(sphere, gripper):
    # At a fixed 30 N, the grasps of a 2.5 kg sphere returned with the factor 1.5 are exactly
    # those returned with the factor 1.0 (every grasp needing at most 30 N) that need at most
    # 30 / 1.5 = 20 N; each needs at least m g / (2 sqrt(1 + mu^2)) = 11.0 N. No ranking by
    # robustness and no suppression, so both runs return every feasible grasp.
    force = 30.0
    hand = gripper.with_overrides(grip_force=force)
    params = PlanParams(mass=2.5, metric='margin', robust_candidates=0, max_grasps=1000,
                        keep_twins=True, min_separation=0.0)
    safe = plan_grasps(sphere, hand, params)
    bare = plan_grasps(sphere, hand, dataclasses.replace(params, safety_factor=1.0))

    def key(grasp):
        return grasp.surface_id, grasp.candidate_index

    expected = {key(g) for g in bare.grasps if FACTOR * g.min_grip_force <= force}
    assert 0 < len(expected) < len(bare.grasps)
    assert {key(g) for g in safe.grasps} == expected
    bound = 2.5 * G / (2.0 * math.hypot(1.0, MU))
    assert all(bound <= g.min_grip_force <= force for g in bare.grasps)
    assert all(g.weight_margin >= FACTOR and g.weight_margin == pytest.approx(
        force / g.min_grip_force) for g in safe.grasps)
    assert safe.counts['rejected_grip_force'] == (
        bare.counts['rejected_grip_force'] + len(bare.grasps) - len(expected))


def test_fixed_mode_recommends_from_the_nominal_and_the_surviving_samples(sphere, gripper):
    result = plan_grasps(sphere, gripper, PlanParams(mass=0.3, **SMALL))
    assert result.grasps
    for grasp in result.grasps:
        forces = np.asarray(grasp.sample_grip_forces)
        surviving = forces[forces <= gripper.grip_force]
        needed = max(grasp.min_grip_force, surviving.max(initial=0.0))
        assert grasp.recommended_grip_force == pytest.approx(FACTOR * needed, rel=1e-12)
        # The surviving fraction, scaled by the saturated lower-quartile margin, the epsilon.
        margins = np.sort(np.where(np.isfinite(forces), gripper.grip_force / forces, 0.0))
        quartile = margins[1] + 0.75 * (margins[2] - margins[1])  # 8 samples: at 1.75
        assert grasp.metrics['robust_margin'] == pytest.approx(
            grasp.robustness * (1.0 + min(quartile, 1.5) / 1.5) / 2.0 + 1e-3 * grasp.epsilon,
            rel=1e-12)
    # Without robustness (another metric, none scored): the nominal force times the factor.
    plain = plan_grasps(sphere, gripper, PlanParams(mass=0.3, metric='l1', max_grasps=3,
                                                    robust_candidates=0))
    for grasp in plain.grasps:
        assert grasp.sample_grip_forces is None and math.isnan(grasp.robustness)
        assert grasp.recommended_grip_force == pytest.approx(FACTOR * grasp.min_grip_force)


def test_the_json_and_the_database_carry_the_recommended_force(gripper, tmp_path):
    mesh = load_mesh('sphere', 0.75)  # 60 mm across: within the 85 mm stroke
    graspable = GraspableObject.from_mesh(mesh.vertices, mesh.faces)
    params = PlanParams(mass=0.3, **SMALL)
    result = plan_grasps(graspable, gripper, params)
    assert result.grasps
    entry = records.plan_result_json(mesh, graspable.decomposition, result, 'grasps',
                                     result.timings)
    for document, grasp in zip(entry['grasps'], result.grasps):
        assert document['recommended_grip_force'] == grasp.recommended_grip_force
    json.dumps(entry, allow_nan=False)
    key = plan_keys.settings_hash(params)
    record = records.plan_record(
        records.object_record(graspable.digest, 'sphere', mesh, graspable.decomposition),
        plan_keys.settings_dict(params), key, gripper, plan_keys.gripper_hash(gripper), entry,
        result.grasps, 'test')
    with GraspDatabase(tmp_path / 'grasps.sqlite') as database:
        plan_id = database.write_plan(record)
        rows = database.query('SELECT recommended_grip_force FROM grasps WHERE plan_id = ? '
                              'ORDER BY rank', (plan_id,))
        stored = database.lookup(graspable.digest, gripper, key)
    assert [value for value, in rows] == [g.recommended_grip_force for g in result.grasps]
    assert [g.recommended_grip_force for g in stored.grasps] == [
        g.recommended_grip_force for g in result.grasps]


def test_auto_mode_leaves_the_settings_hash_of_fixed_plans_alone():
    fixed = plan_keys.settings_dict(PlanParams())
    assert 'auto_grip_force' not in fixed['plan']
    auto = plan_keys.settings_dict(PlanParams(auto_grip_force=True))
    assert auto['plan']['auto_grip_force'] is True
    assert plan_keys.digest(fixed) != plan_keys.digest(auto)


def test_the_cli_reads_grip_force_auto_and_newtons():
    parser = build_parser()
    auto = parser.parse_args(['plan', 'sphere', '--grip-force', 'auto'])
    assert fixed_grip_force(auto) is None and plan_params_option(auto).auto_grip_force
    fixed = parser.parse_args(['plan', 'sphere', '--grip-force', '12.5'])
    assert fixed_grip_force(fixed) == 12.5 and not plan_params_option(fixed).auto_grip_force
    plain = parser.parse_args(['plan', 'sphere'])
    assert fixed_grip_force(plain) is None and not plan_params_option(plain).auto_grip_force
    for bad in ('automatic', '-3', 'nan'):
        with pytest.raises(CliError, match='--grip-force'):
            fixed_grip_force(parser.parse_args(['plan', 'sphere', '--grip-force', bad]))
    assert plan_params_option(plain).safety_factor == 1.5
    bare = parser.parse_args(['plan', 'sphere', '--safety-factor', '1'])
    assert plan_params_option(bare).safety_factor == 1.0
    for bad in ('0.5', 'inf'):
        with pytest.raises(CliError, match='safety_factor'):
            plan_params_option(parser.parse_args(['plan', 'sphere', '--safety-factor', bad]))
