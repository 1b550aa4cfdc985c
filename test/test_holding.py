"""Tests of mechanics.holding: the minimum grip force of two soft contacts against a weight."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics import holding, statics
from scipy.spatial import ConvexHull

MASS = 0.5
WEIGHT = MASS * holding.STANDARD_GRAVITY
MU = 0.5
RADIUS = 0.04
E_N = 0.005
# Contacts at -+r along y, inward normals +-y: a grasp through the centre along y.
POINTS = np.array([[0.0, -RADIUS, 0.0], [0.0, RADIUS, 0.0]])
NORMALS = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
DOWN = np.array([[0.0, 0.0, -1.0]])
METHODS = ['closed_form', 'lp']


def _polygon_radius(angle, n_edges):
    """Return the radial function of the friction polygon (vertex at angle 0), unit circle."""
    step = 2.0 * math.pi / n_edges
    return math.cos(math.pi / n_edges) / math.cos(math.fmod(angle % step, step) - step / 2)


@pytest.mark.parametrize('n_edges', [3, 4, 6, 8, 12, 16])
def test_polytope_is_inscribed_with_the_stated_inradius(n_edges):
    vertices, normals, offsets = holding.friction_polytope(n_edges)
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 1.0, atol=1e-12)
    # Independent inradius: the hull's facet distances.
    hull = ConvexHull(vertices)
    rho = holding.polytope_inradius(n_edges)
    assert rho == pytest.approx(-hull.equations[:, 3].max(), rel=1e-12)
    assert rho == pytest.approx(offsets.min(), rel=1e-12)
    # Every facet keeps every vertex on its inner side.
    assert np.all(vertices @ normals.T <= offsets[None, :] + 1e-12)
    assert np.all(normals[:, 2] != 0.0)  # no vertical facet: alpha appears in every row


def test_polytope_inradius_values():
    assert holding.polytope_inradius(4) == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-12)
    assert holding.polytope_inradius(8) == pytest.approx(0.86286, abs=1e-5)
    assert holding.polytope_inradius(16) > holding.polytope_inradius(12) > 0.93


@pytest.mark.parametrize('method', METHODS)
def test_sphere_vertical_lift_is_weight_over_two_mu_along_a_generator(method):
    # Elliptic answer m g / (2 mu): each pad carries half the weight as friction. With t1 along
    # z a generator points along the load: the polytope answer is exact.
    result = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                    tangents=[0.0, 0.0, 1.0], method=method)
    assert result.force == pytest.approx(WEIGHT / (2 * MU), rel=1e-9)
    assert result.method == method
    assert result.max_forces[0] == math.inf
    assert result.binding_index == 0
    np.testing.assert_allclose(result.binding_direction, [0, 0, -1])


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('n_edges', [4, 8, 12])
def test_sphere_load_between_generators_is_within_the_polygon_bound(method, n_edges):
    exact = WEIGHT / (2 * MU)
    for turn in np.linspace(0.0, 2.0 * math.pi / n_edges, 5):
        # t1 turned by `turn` from z about the closing axis y.
        tangent = [math.sin(turn), 0.0, math.cos(turn)]
        force = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                       n_edges=n_edges, tangents=tangent, method=method).force
        assert exact * (1 - 1e-9) <= force <= exact / math.cos(math.pi / n_edges) * (1 + 1e-9)
        assert force == pytest.approx(exact / _polygon_radius(turn, n_edges), rel=1e-9)
    # Half a step: the load points at an edge midpoint, the bound is reached.
    tangent = [math.sin(math.pi / n_edges), 0.0, math.cos(math.pi / n_edges)]
    force = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                   n_edges=n_edges, tangents=tangent, method=method).force
    assert force == pytest.approx(exact / math.cos(math.pi / n_edges), rel=1e-9)


def _cylinder_exact(offset, e_n):
    """Elliptic minimum force of the cylinder grasp with the centre of mass offset on the axis."""
    return WEIGHT / (2 * MU) * math.sqrt(1.0 + (offset / e_n) ** 2)


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('offset', [0.0, 0.001, E_N * math.tan(math.pi / 8), E_N, 0.02, 0.1])
def test_cylinder_with_offset_centre_of_mass_couples_friction_and_torsion(method, offset):
    # Cylinder axis x, contacts at -+r along y, centre of mass at d along the axis, gravity -z.
    # Each pad carries m g / 2 tangentially and half the torque m g d as torsion:
    # (m g / 2)^2 + (m g d / 2)^2 / e^2 = mu^2 f^2.
    result = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [offset, 0, 0], DOWN,
                                    tangents=[0.0, 0.0, 1.0], method=method)
    exact = _cylinder_exact(offset, E_N)
    rho = holding.polytope_inradius(8)
    assert exact * (1 - 1e-9) <= result.force <= exact / rho * (1 + 1e-9)
    if offset in (0.0, E_N):
        # The load lies on a generator (latitude 0 or 45 degrees, longitude 0): exact.
        assert result.force == pytest.approx(exact, rel=1e-9)


def test_cylinder_converges_to_the_elliptic_force_with_more_edges():
    errors = []
    for n_edges in (4, 8, 16, 32):
        force = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0.013, 0, 0], DOWN,
                                       n_edges=n_edges).force
        exact = _cylinder_exact(0.013, E_N)
        assert exact * (1 - 1e-9) <= force <= exact / holding.polytope_inradius(n_edges)
        errors.append(force / exact - 1.0)
    assert errors == sorted(errors, reverse=True) and errors[-1] < 0.02


def test_equal_normal_forces_cannot_hold_a_load_along_the_closing_axis():
    # Opposed normals, equal normal forces: their sum along the axis is 0 and friction lies in
    # the tangent plane, so any axial component of the load is unbalanced at every force.
    dirs = holding.gravity_directions([0, 0, -1], math.radians(5.0), 5, reference=[0, 1, 0])
    for method in METHODS:
        result = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], dirs,
                                        method=method)
        assert result.forces[0] == pytest.approx(WEIGHT / (2 * MU), rel=1e-9)
        assert result.force == math.inf
        assert abs(result.binding_direction[1]) > 0.05  # tilted along the closing axis
        # Ring directions tilted along x only (psi = 90, 270 degrees) stay holdable.
        assert np.all(np.isfinite(result.forces[[2, 4]]))


@pytest.mark.parametrize('method', METHODS)
def test_coupled_fingers_hold_a_vertical_closing_axis_with_half_the_weight(method):
    # Closing axis z, gravity -z: the lower pad carries the weight, f_1 - f_2 = m g, f_2 >= 0.
    points = [[0.0, 0.0, -RADIUS], [0.0, 0.0, RADIUS]]
    normals = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    equal = holding.min_grip_force(points, normals, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                   method=method)
    assert equal.force == math.inf
    coupled = holding.min_grip_force(points, normals, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                     method=method, coupled=True)
    assert coupled.force == pytest.approx(WEIGHT / 2, rel=1e-9)


@pytest.mark.parametrize('n_edges', [8, 12])
def test_coupled_cone_of_gravity_raises_the_force_monotonically(n_edges):
    # Sphere grasp, ring on the cone of angle a, first direction towards the closing axis y.
    # Direction (psi): w (sin a sin psi, sin a cos psi, -cos a). The axial part shifts the normal
    # forces by +-(w / 2) sin a cos psi; each pad carries half the tangential part; the lighter
    # pad binds: f = (w / 2) |sin a cos psi| + |T| / (mu r), r the polygon's radial function.
    previous = 0.0
    tangent = np.array([0.0, 0.0, 1.0])  # t1 = z, t2 = n x t1 = x
    for angle in np.radians([0.0, 2.0, 5.0, 10.0, 15.0, 20.0]):
        dirs = holding.gravity_directions([0, 0, -1], angle, 9, reference=[0, 1, 0])
        results = [holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], dirs,
                                          n_edges=n_edges, tangents=tangent, coupled=True,
                                          method=method) for method in METHODS]
        for direction, f_cf, f_lp in zip(dirs, results[0].forces, results[1].forces):
            load = WEIGHT * direction
            tangential = -0.5 * np.array([load[2], load[0]])  # (t1, t2) components of T_i
            exact_t = np.linalg.norm(tangential)
            polygon = _polygon_radius(math.atan2(tangential[1], tangential[0]), n_edges)
            expected = 0.5 * abs(load[1]) + exact_t / (MU * polygon)
            assert f_cf == pytest.approx(expected, rel=1e-9)
            assert f_lp == pytest.approx(expected, rel=1e-6)
            elliptic = 0.5 * abs(load[1]) + exact_t / MU
            assert elliptic * (1 - 1e-9) <= f_cf
        force = results[0].force
        # Towards the axis (psi = 0): (w / 2) (cos a / mu + sin a), a generator along z.
        towards = results[0].forces[1 if angle > 0 else 0]
        assert towards == pytest.approx(WEIGHT / 2 * (math.cos(angle) / MU + math.sin(angle)),
                                        rel=1e-9)
        assert force == np.max(results[0].forces) == pytest.approx(results[1].force, rel=1e-6)
        assert force >= previous
        previous = force


def _random_grasp(rng, coupled, offset_range):
    """Return (points, normals, e_n, mu, weight, com, dirs) of a random opposed grasp."""
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    width = rng.uniform(0.02, 0.1)
    mu = rng.uniform(0.2, 1.0)
    offset = rng.normal(size=3)
    offset -= (offset @ n) * n
    offset *= rng.uniform(*offset_range) * mu * width / np.linalg.norm(offset)
    p1 = rng.normal(size=3) * 0.05
    p2 = p1 + width * n + offset
    com = 0.5 * (p1 + p2) + rng.normal(size=3) * 0.03
    e_n = rng.uniform(0.0, 0.01, size=2)
    if rng.uniform() < 0.2:
        e_n[rng.integers(2)] = 0.0
    dirs = rng.normal(size=(3, 3))
    if not coupled:
        dirs -= (dirs @ n)[:, None] * n  # axial loads are infeasible: test the rest
    return np.array([p1, p2]), np.array([n, -n]), e_n, mu, rng.uniform(0.5, 20.0), com, dirs


@pytest.mark.parametrize('coupled', [False, True])
@pytest.mark.parametrize('offset_range', [(0.0, 0.6), (0.5, 1.3)])
def test_closed_form_agrees_with_the_lp_on_random_grasps(coupled, offset_range):
    rng = np.random.default_rng(20240 + int(coupled) + int(10 * offset_range[1]))
    finite = 0
    for _ in range(40):
        grasp = _random_grasp(rng, coupled, offset_range)
        cf = holding.min_grip_force(*grasp, coupled=coupled, method='closed_form')
        lp = holding.min_grip_force(*grasp, coupled=coupled, method='lp')
        for a, b in ((cf.forces, lp.forces), (cf.max_forces, lp.max_forces)):
            np.testing.assert_array_equal(np.isinf(a), np.isinf(b))
            np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-6)
        finite += np.sum(np.isfinite(cf.forces))
        assert cf.force == lp.force or cf.force == pytest.approx(lp.force, rel=1e-6)
    assert finite > 20  # the comparison is not all infinities


def test_far_offset_contacts_have_a_bounded_holding_interval():
    # Points offset perpendicular to the normals by more than mu times the width: the squeeze
    # alone tips the object, so only forces within [f_min, f_max] hold (or none).
    points = np.array([[0.0, -RADIUS, 0.0], [0.0, RADIUS, 1.2 * MU * 2 * RADIUS]])
    for method in METHODS:
        for weight in (0.0, WEIGHT):
            result = holding.min_grip_force(points, NORMALS, E_N, MU, weight, [0, 0, 0.01],
                                            DOWN, method=method)
            assert result.force == math.inf or result.max_forces[0] < math.inf
    near = np.array([[0.0, -RADIUS, 0.0], [0.0, RADIUS, 0.2 * MU * 2 * RADIUS]])
    unloaded = holding.min_grip_force(near, NORMALS, E_N, MU, 0.0, [0, 0, 0.01], DOWN)
    assert unloaded.force == 0.0 and unloaded.max_forces[0] == math.inf


def test_batch_matches_single_grasps_and_scales_with_the_weight():
    rng = np.random.default_rng(7)
    grasps = [_random_grasp(rng, True, (0.0, 0.5)) for _ in range(12)]
    dirs = holding.gravity_directions([0, 0, -1], math.radians(10.0), 7)
    points = np.array([g[0] for g in grasps])
    normals = np.array([g[1] for g in grasps])
    # One grasp with normals 1 degree from opposed: solved by the LP inside the batch.
    tilt = math.radians(1.0)
    normals[3, 1] = -np.array([math.sin(tilt), *normals[3, 0, 1:]]) / np.linalg.norm(
        [math.sin(tilt), *normals[3, 0, 1:]])
    e_n = np.array([g[2] for g in grasps])
    mu = np.array([g[3] for g in grasps])
    weight = np.array([g[4] for g in grasps])
    com = np.array([g[5] for g in grasps])
    batch = holding.min_grip_force_batch(points, normals, e_n, mu, weight, com, dirs,
                                         coupled=True)
    assert batch.forces.shape == batch.max_forces.shape == (12, 7)
    for i in range(12):
        single = holding.min_grip_force(points[i], normals[i], e_n[i], mu[i], weight[i], com[i],
                                        dirs, coupled=True)
        assert single.method == ('lp' if i == 3 else 'closed_form')
        np.testing.assert_allclose(single.forces, batch.forces[i], rtol=1e-12)
        assert single.force == batch.force[i] and single.binding_index == batch.binding_index[i]
    double = holding.min_grip_force_batch(points, normals, e_n, mu, 2 * weight, com, dirs,
                                          coupled=True)
    np.testing.assert_allclose(double.force, 2 * batch.force, rtol=1e-6)


def test_weight_margin_and_max_force():
    force = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN).force
    assert holding.weight_margin(3 * force, force) == pytest.approx(3.0)
    np.testing.assert_allclose(holding.weight_margin([0.0, force], force), [0.0, 1.0])
    assert holding.weight_margin(10.0, math.inf) == 0.0
    assert holding.weight_margin(10.0, 0.0) == math.inf
    limited = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                                     max_force=0.9 * force)
    assert limited.force == math.inf
    # Holding three times the weight at three times the force (homogeneity).
    heavier = holding.min_grip_force(POINTS, NORMALS, E_N, MU, 3 * WEIGHT, [0.01, 0, 0], DOWN)
    base = holding.min_grip_force(POINTS, NORMALS, E_N, MU, WEIGHT, [0.01, 0, 0], DOWN)
    assert heavier.force == pytest.approx(3 * base.force, rel=1e-12)
    with pytest.raises(ParameterError):
        holding.weight_margin(-1.0, 2.0)
    with pytest.raises(ParameterError):
        holding.weight_margin(1.0, float('nan'))


def test_non_opposed_normals_use_the_lp():
    tilt = math.radians(3.0)
    normals = np.array([[0.0, 1.0, 0.0], [0.0, -math.cos(tilt), math.sin(tilt)]])
    result = holding.min_grip_force(POINTS, normals, E_N, MU, WEIGHT, [0, 0, 0], DOWN)
    assert result.method == 'lp'
    assert result.forces[0] <= result.max_forces[0] or result.force == math.inf
    with pytest.raises(ParameterError, match='opposed'):
        holding.min_grip_force(POINTS, normals, E_N, MU, WEIGHT, [0, 0, 0], DOWN,
                               method='closed_form')


def test_gravity_directions():
    nominal = np.array([0.0, 0.0, -1.0])
    np.testing.assert_array_equal(holding.gravity_directions(nominal, 0.0, 7), [nominal])
    np.testing.assert_array_equal(holding.gravity_directions(nominal, 0.3, 1), [nominal])
    dirs = holding.gravity_directions([0, 0, -2.0], 0.3, 7)
    assert dirs.shape == (7, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(dirs[0], nominal)
    np.testing.assert_allclose(np.arccos(dirs[1:] @ nominal), 0.3, atol=1e-12)
    np.testing.assert_allclose(dirs[1], [math.sin(0.3), 0.0, -math.cos(0.3)], atol=1e-12)
    np.testing.assert_array_equal(dirs, holding.gravity_directions(nominal, 0.3, 7))
    ring = holding.gravity_directions(nominal, 0.3, 5, reference=[0, 1, 0])
    np.testing.assert_allclose(ring[1], [0.0, math.sin(0.3), -math.cos(0.3)], atol=1e-12)
    np.testing.assert_allclose(ring[3], [0.0, -math.sin(0.3), -math.cos(0.3)], atol=1e-12)


@pytest.mark.parametrize('kwargs', [
    {'points': [[0, -0.04, 0], [0, 0.04, float('nan')]]},
    {'points': [[0, -0.04, 0], [0, 0.04, 0], [0, 0, 0]]},
    {'points': [0, 0.04, 0]},
    {'normals': [[0, 0, 0], [0, -1, 0]]},
    {'normals': [[0, 1, 0]]},
    {'normals': [[0, -1, 0], [0, 1, 0]]},  # contacts facing away from each other
    {'mu': -0.1},
    {'mu': float('nan')},
    {'mu': [0.5, 0.5]},
    {'e_n': -0.001},
    {'e_n': [0.001, 0.002, 0.003]},
    {'weight': -1.0},
    {'weight': float('inf')},
    {'center_of_mass': [0, 0]},
    {'center_of_mass': [0, 0, float('nan')]},
    {'gravity_dirs': [[0, 0, 0]]},
    {'gravity_dirs': [[0, 0, -1, 0]]},
    {'gravity_dirs': [[0, 0, float('nan')]]},
    {'n_edges': 2},
    {'n_edges': 8.5},
    {'max_force': 0.0},
    {'method': 'simplex'},
    {'tangents': [0, 1, 0]},  # parallel to the normals
])
def test_bad_inputs_raise_parameter_error(kwargs):
    args = {'points': POINTS, 'normals': NORMALS, 'e_n': E_N, 'mu': MU, 'weight': WEIGHT,
            'center_of_mass': [0, 0, 0], 'gravity_dirs': DOWN}
    args.update(kwargs)
    with pytest.raises(ParameterError):
        holding.min_grip_force(**args)


@pytest.mark.parametrize('args', [
    ([0, 0, 0], 0.1, 3), ([0, 0, -1], -0.1, 3), ([0, 0, -1], math.pi / 2, 3),
    ([0, 0, -1], 0.1, 0), ([0, 0, -1], 0.1, 2.5), ([0, 0, float('nan')], 0.1, 3),
])
def test_gravity_directions_bad_inputs(args):
    with pytest.raises(ParameterError):
        holding.gravity_directions(*args)


def test_batch_bad_shapes():
    with pytest.raises(ParameterError):
        holding.min_grip_force_batch(POINTS, NORMALS, E_N, MU, WEIGHT, [0, 0, 0], DOWN)
    with pytest.raises(ParameterError):
        holding.min_grip_force_batch(POINTS[None], NORMALS[None], [[E_N, E_N, E_N]], MU,
                                     WEIGHT, [0, 0, 0], DOWN)
    with pytest.raises(ParameterError):
        holding.min_grip_force_batch(POINTS[None], NORMALS[None], E_N, [MU, MU], WEIGHT,
                                     [0, 0, 0], DOWN)


# ---------------------------------------------------------------------------------------------
# the Fourier-Motzkin kernel against the array formulation it replaced: reference
# implementation, kept here on purpose to check the numba kernel against


def _reference_closed_form_intervals(points, axis, t1, t2, e_n, mu, weight, com, dirs, n_edges,
                                     coupled):
    """
    Solve the opposed-normal problem for b grasps and s directions (reference implementation).

    Reference implementation: the numpy array formulation (rows formed and eliminated by
    whole-array Fourier-Motzkin) that ``statics.closed_form_intervals`` and its numba kernel
    ``statics._nb_intervals`` replaced, kept on purpose to check them against; its load terms
    use ``np.cross`` where the production code uses ``statics._cross``. Returns the (b, s)
    minimum and maximum holding forces (inf, inf when none holds).
    """
    _, h, g = holding.friction_polytope(n_edges)
    up, down = h[:, 2] > 0.0, h[:, 2] < 0.0
    h_up, g_up, h_down, g_down = h[up], g[up], h[down], g[down]
    n = axis
    p1, p2 = points[:, 0], points[:, 1]
    r1 = p1 - com
    d = p1 - p2
    width = -np.einsum('bj,bj->b', d, n)
    delta = d + width[:, None] * n                                        # (b, 3)
    load = weight[:, None, None] * dirs[None, :, :]                       # (b, s, 3)
    axial = np.einsum('bsj,bj->bs', load, n)
    load_t = load - axial[..., None] * n[:, None, :]
    if coupled:
        shift = -0.5 * axial                                              # f_1 - f, (b, s)
        bad_axial = np.zeros(axial.shape, dtype=bool)
    else:
        shift = np.zeros_like(axial)
        bad_axial = (np.abs(axial)
                     > statics.AXIAL_LOAD_TOLERANCE * np.maximum(weight, 1e-300)[:, None])
    m_shift = shift[..., None] * np.cross(p1 + p2 - 2.0 * com, n)[:, None, :]
    q = np.cross(r1[:, None, :], load_t) - m_shift
    a2 = -np.cross(n[:, None, :], q) / width[:, None, None]               # (b, s, 3)
    b2 = delta / width[:, None]                                           # (b, 3)
    a1 = -load_t - a2
    b1 = -b2
    m0 = (np.einsum('bj,bsj->bs', n, np.cross(r1[:, None, :], load_t))
          + np.einsum('bj,bsj->bs', n, np.cross(delta[:, None, :], a2)))

    def frame(vector):
        """Return components along (t1, t2) of (b, 3) or (b, s, 3) vectors."""
        if vector.ndim == 2:
            return np.stack([np.sum(vector * t1, -1), np.sum(vector * t2, -1)], -1)
        return np.stack([np.einsum('bsj,bj->bs', vector, t1),
                         np.einsum('bsj,bj->bs', vector, t2)], -1)

    a1c, a2c, b1c, b2c = frame(a1), frame(a2), frame(b1), frame(b2)
    mu_ = mu[:, None]
    e1, e2 = e_n[:, 0], e_n[:, 1]
    soft1, soft2 = (e1 > 0.0)[:, None], (e2 > 0.0)[:, None]
    e1s, e2s = np.where(e1 > 0.0, e1, 1.0)[:, None], np.where(e2 > 0.0, e2, 1.0)[:, None]

    # Rows c f + d alpha <= r. alpha is the torsion of contact 1 about n; contact 2 carries
    # M_0 - alpha. Contact 1 rows: c = h12.b1 - mu g, d = h3 / e1, r = mu g shift - h12.a1.
    # Contact 2 rows: c = h12.b2 - mu g, d = -h3 / e2, r = -mu g shift - h12.a2 - h3 M_0 / e2.
    # A contact with e = 0 carries no torsion: its rows become alpha <= . and -alpha <= .
    def rows(hh, gg, bc, ac, e_safe, soft, sign, torsion):
        c = bc @ hh[:, :2].T - mu_ * gg[None, :]                          # (b, k)
        dd = sign * hh[None, :, 2] / e_safe                               # (b, k)
        r = (sign * mu_[:, :, None] * gg[None, None, :] * shift[..., None]
             - ac @ hh[:, :2].T)                                          # (b, s, k)
        if torsion:
            r = r - hh[None, None, :, 2] * m0[..., None] / e_safe[..., None]
        one = np.sign(dd)
        c = np.where(soft, c, 0.0)
        dd = np.where(soft, dd, one)
        bound = (m0[..., None] if torsion else np.zeros_like(m0)[..., None]) * one[:, None, :]
        r = np.where(soft[..., None], r, bound)
        return c, dd, r

    c1u, d1u, r1u = rows(h_up, g_up, b1c, a1c, e1s, soft1, 1.0, False)
    c1d, d1d, r1d = rows(h_down, g_down, b1c, a1c, e1s, soft1, 1.0, False)
    c2u, d2u, r2u = rows(h_up, g_up, b2c, a2c, e2s, soft2, -1.0, True)
    c2d, d2d, r2d = rows(h_down, g_down, b2c, a2c, e2s, soft2, -1.0, True)
    # Rows free of alpha: f >= 0, f_1, f_2 >= 0, each tangential force inside the friction
    # polygon (the projection of Q, redundant for a soft contact, the limit for e = 0).
    phi = 2.0 * math.pi * (np.arange(n_edges) + 0.5) / n_edges
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    gp = math.cos(math.pi / n_edges)
    cz = np.concatenate([np.full((len(points), 3), -1.0), b1c @ u.T - mu_ * gp,
                         b2c @ u.T - mu_ * gp], axis=-1)
    rz = np.concatenate([np.zeros_like(shift)[..., None], shift[..., None], -shift[..., None],
                         mu_[:, :, None] * gp * shift[..., None] - a1c @ u.T,
                         -mu_[:, :, None] * gp * shift[..., None] - a2c @ u.T], axis=-1)
    cz = np.broadcast_to(cz[:, None, :], rz.shape)
    # Fourier-Motzkin: an upper bound of alpha (d > 0: contact 1 up facets, contact 2 down
    # facets) and a lower one (d < 0) give (c_p (-d_q) + c_q d_p) f <= r_p (-d_q) + r_q d_p.
    # Pairs within one contact only say that its tangential force lies in the projection of
    # f_i mu Q, the friction polygon, already among the alpha-free rows: only the cross pairs
    # (contact 1 up with contact 2 up, contact 1 down with contact 2 down) are formed.
    b_, s_ = rz.shape[:2]
    cs, rs = [cz], [rz]
    zs = [np.abs(cz) <= statics._ZERO_RELATIVE * (np.abs(cz) + mu_[:, :, None])]
    r_ref = np.max(np.abs(rz), axis=-1)
    for cp, dp, rp, cn, dn, rn in ((c1u, d1u, r1u, c2u, d2u, r2u),
                                   (c2d, d2d, r2d, c1d, d1d, r1d)):
        pair_c = cp[:, :, None] * (-dn[:, None, :]) + cn[:, None, :] * dp[:, :, None]
        scale = np.abs(cp[:, :, None] * dn[:, None, :]) + np.abs(cn[:, None, :] * dp[:, :, None])
        pair_r = (rp[:, :, :, None] * (-dn[:, None, None, :])
                  + rn[:, :, None, :] * dp[:, None, :, None]).reshape(b_, s_, -1)
        r_ref = np.maximum(r_ref, np.max(np.abs(rp), axis=-1) * np.max(np.abs(dn), axis=-1)
                           [:, None] + np.max(np.abs(rn), axis=-1)
                           * np.max(np.abs(dp), axis=-1)[:, None])
        cs.append(np.broadcast_to(pair_c.reshape(b_, 1, -1), pair_r.shape))
        rs.append(pair_r)
        zero = np.abs(pair_c) <= statics._ZERO_RELATIVE * scale
        zs.append(np.broadcast_to(zero.reshape(b_, 1, -1), pair_r.shape))
    all_c = np.concatenate(cs, axis=-1)
    all_r = np.concatenate(rs, axis=-1)
    zero = np.concatenate(zs, axis=-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = all_r / np.where(zero, 1.0, all_c)
    lower = np.max(np.where(~zero & (all_c < 0.0), ratio, -np.inf), axis=-1)
    upper = np.min(np.where(~zero & (all_c > 0.0), ratio, np.inf), axis=-1)
    # A row 0 f <= R needs R >= 0 (up to rounding, relative to the problem's largest term).
    violated = np.any(zero & (all_r < -statics._VIOLATION_RELATIVE * r_ref[..., None]), axis=-1)
    lower = np.maximum(lower, 0.0)
    empty = (violated | bad_axial
             | (lower > upper + statics.INTERVAL_RELATIVE * np.maximum(np.abs(upper), 1e-300)))
    f_min = np.where(empty, np.inf, lower)
    f_max = np.where(empty, np.inf, np.maximum(upper, lower))
    return f_min, f_max


@pytest.mark.parametrize('n_edges', [3, 4, 8, 12])
def test_closed_form_kernel_matches_the_array_formulation(n_edges):
    rng = np.random.default_rng(5150 + n_edges)
    finite = bounded = hard = 0
    for trial in range(30):
        coupled = bool(trial % 2)
        grasps = [_random_grasp(rng, coupled, (0.0, 1.4)) for _ in range(int(rng.integers(1, 9)))]
        points = np.array([g[0] for g in grasps])
        axis = np.array([g[1][0] for g in grasps])
        e_n = np.array([g[2] for g in grasps])
        e_n[rng.uniform(size=e_n.shape) < 0.15] = 0.0
        mu = np.array([g[3] for g in grasps])
        weight = np.array([g[4] for g in grasps])
        weight[rng.uniform(size=len(grasps)) < 0.1] = 0.0
        com = np.array([g[5] for g in grasps])
        if trial % 4 == 1:
            # Points on their common normal line, the load through its middle: the normal-force
            # rows f_1, f_2 >= 0 bind for loads along the axis.
            width = np.einsum('bj,bj->b', points[:, 1] - points[:, 0], axis)
            points[:, 1] = points[:, 0] + width[:, None] * axis
            com = points.mean(axis=1)
        dirs = holding.gravity_directions(rng.normal(size=3), rng.uniform(0.0, 0.5), 9)
        if trial % 2:
            dirs = np.concatenate([dirs, axis[:1], -axis[:1]])   # axial loads
        t1, t2 = statics.tangent_frames(axis, rng.normal(size=(len(grasps), 3)))
        args = (points, axis, t1, t2, e_n, mu, weight, com, dirs, n_edges, coupled)
        f_min, f_max = statics.closed_form_intervals(*args)
        ref_min, ref_max = _reference_closed_form_intervals(*args)
        for got, expected in ((f_min, ref_min), (f_max, ref_max)):
            np.testing.assert_array_equal(np.isinf(got), np.isinf(expected))
            np.testing.assert_allclose(got[np.isfinite(got)], expected[np.isfinite(expected)],
                                       rtol=1e-12, atol=0.0)
        finite += np.sum(np.isfinite(f_min))
        bounded += np.sum(np.isfinite(f_max))
        hard += np.sum(e_n == 0.0)
    # Holding, tipping (bounded) and hard contacts all occur.
    assert finite > 100 and bounded > 10 and hard > 5


def test_cross_products_equal_numpys():
    rng = np.random.default_rng(77)
    for shape_a, shape_b in [((6, 3), (6, 3)), ((6, 1, 3), (6, 9, 3)), ((3,), (4, 3))]:
        a = rng.normal(size=shape_a) * 10.0 ** rng.uniform(-3.0, 3.0, shape_a)
        b = rng.normal(size=shape_b)
        np.testing.assert_array_equal(statics._cross(a, b), np.cross(a, b))
