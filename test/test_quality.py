"""Tests of mechanics.quality: the Ferrari-Canny epsilon against brute-force references."""

import itertools
import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.mechanics import contact, quality, wrenches
from scipy.optimize import minimize
from scipy.spatial import ConvexHull
import trimesh

MU = 0.5
DEPTH = 0.002
STIFFNESS = 2.5e8
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------------
# independent references

def _brute_force_epsilon(points):
    """
    Return the smallest origin-facet distance by enumerating every 6-subset of the points.

    A hyperplane through six affinely independent points that has all points on one side is a
    facet hyperplane; the origin's distance to the nearest one is epsilon (0 when the origin is
    outside or on the boundary).
    """
    best = math.inf
    found = False
    subsets = np.array(list(itertools.combinations(range(len(points)), 6)))
    base = points[subsets[:, 0]]
    edges = points[subsets[:, 1:]] - base[:, None, :]  # (s, 5, 6)
    # Generalised cross product: the normal's components are signed 5x5 minors.
    normal = np.empty((len(subsets), 6))
    for col in range(6):
        keep = [c for c in range(6) if c != col]
        normal[:, col] = (-1) ** col * np.linalg.det(edges[:, :, keep])
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-12 * np.max(norm)
    normal = normal[ok] / norm[ok, None]
    offset = np.einsum('ij,ij->i', normal, base[ok])
    side = points @ normal.T - offset  # (n, s)
    tol = 1e-10
    below = np.all(side <= tol, axis=0)
    above = np.all(side >= -tol, axis=0)
    for distance in np.concatenate([offset[below], -offset[above]]):
        found = True
        best = min(best, distance)
    if not found or best <= 1e-9:
        return 0.0
    return best


def _support_sum(directions, sets):
    """Return sum over contacts of max(0, max_j u . w_ij) for each direction (L-inf support)."""
    return sum(np.maximum(0.0, (directions @ s.T).max(axis=1)) for s in sets)


def _minimise_support(sets, with_origin, rng, n_random=20000, n_starts=8):
    """
    Return (refined, sampled) minima over unit u of sum_i max_j u . w_ij.

    ``sets`` is a list of (m_i, 6) wrench arrays (one set for the L1 hull of the union, one per
    contact for the L-inf Minkowski sum, whose sets include the origin: ``with_origin``).
    Sampled: the smallest value over random directions. Refined: SLSQP on the epigraph
    ``min sum s_i  s.t.  s_i >= u . w_ij, |u| = 1`` from the best random directions.
    """
    if with_origin:
        sets = [np.vstack([np.zeros((1, 6)), s]) for s in sets]
    u = rng.normal(size=(n_random, 6))
    u /= np.linalg.norm(u, axis=1)[:, None]
    values = _support_sum(u, sets)
    cons = [{'type': 'eq', 'fun': lambda v: v[:6] @ v[:6] - 1.0}]
    for i, s in enumerate(sets):
        cons.append({'type': 'ineq', 'fun': lambda v, s=s, i=i: v[6 + i] - s @ v[:6]})
    best = math.inf
    for start in u[np.argsort(values)[:n_starts]]:
        x0 = np.concatenate([start, [float((s @ start).max()) for s in sets]])
        res = minimize(lambda v: v[6:].sum(), x0, method='SLSQP', constraints=cons,
                       options={'ftol': 1e-15, 'maxiter': 500})
        v = res.x[:6] / np.linalg.norm(res.x[:6])
        best = min(best, float(_support_sum(v[None], sets)[0]))
    return best, float(values.min())


def _antipodal_sphere(radius=0.03, n_edges=8, levels=1, e_n=None):
    """Return wrenches, slices of two antipodal soft contacts on a sphere with analytic e_n."""
    if e_n is None:
        patch = contact.analytic_patch(1 / radius, 1 / radius, X, Z, [0, -radius, 0], Y,
                                       [0, -radius, 0], X, (0.025, 0.035), DEPTH, STIFFNESS)
        e_n = patch.e_n
    points = np.array([[0, -radius, 0], [0, radius, 0.0]])
    normals = np.array([Y, -Y])
    rows = wrenches.soft_finger_wrenches(points, normals, [e_n, e_n], MU, 0.05, n_edges,
                                         np.zeros(3), torsion_levels=levels, tangents=X)
    per = wrenches.wrenches_per_contact(n_edges, levels)
    return rows, wrenches.contact_slices(2, per)


# ---------------------------------------------------------------------------------------------
# epsilon against brute force

def test_epsilon_l1_antipodal_sphere_matches_facet_enumeration():
    rows, slices = _antipodal_sphere()
    eps = quality.epsilon_l1(rows, slices)
    assert eps > 0.0
    assert eps == pytest.approx(_brute_force_epsilon(rows), rel=1e-9)


def test_epsilon_l1_asymmetric_grasp_matches_facet_enumeration():
    # Slightly off-axis contacts with different e_n: no symmetry to hide behind.
    points = np.array([[0.004, -0.03, 0.002], [-0.002, 0.028, 0.001]])
    normals = np.array([[0.05, 1.0, 0.02], [0.0, -1.0, 0.04]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    rows = wrenches.soft_finger_wrenches(points, normals, [0.006, 0.004], MU, 0.05, 6,
                                         np.array([0.001, 0.0, -0.002]))
    eps = quality.epsilon_l1(rows, wrenches.contact_slices(2, 8))
    assert eps > 0.0
    assert eps == pytest.approx(_brute_force_epsilon(rows), rel=1e-9)


def test_epsilon_l1_is_the_minimum_of_the_support_function():
    rows, slices = _antipodal_sphere(levels=3)
    eps = quality.epsilon_l1(rows, slices)
    rng = np.random.default_rng(11)
    refined, sampled = _minimise_support([rows], False, rng)
    assert sampled >= eps - 1e-12  # the ball of radius eps lies inside the hull
    assert refined == pytest.approx(eps, rel=1e-6)


def test_epsilon_linf_is_the_minimum_of_the_summed_support_functions():
    rows, slices = _antipodal_sphere()
    eps = quality.epsilon_linf(rows, slices)
    sets = [rows[s] for s in slices]
    rng = np.random.default_rng(5)
    refined, sampled = _minimise_support(sets, True, rng)
    assert eps > 0.0
    assert sampled >= eps - 1e-12
    assert refined == pytest.approx(eps, rel=1e-6)
    # The L-inf wrench space contains the L1 one.
    assert eps >= quality.epsilon_l1(rows, slices)


def _minkowski_epsilon(sets):
    """Return epsilon of the hull of the explicit Minkowski sum of hull(0, set_i)."""
    total = np.zeros((1, 6))
    for rows in sets:
        with_origin = np.vstack([np.zeros((1, 6)), rows])
        total = (total[:, None, :] + with_origin[None, :, :]).reshape(-1, 6)
    hull = ConvexHull(total)
    return float(-hull.equations[:, -1].max())


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_epsilon_linf_matches_the_explicit_minkowski_sum(seed):
    # Random force-closure grasps, two and three contacts: the polar computation of the module
    # against qhull over every sum of one wrench (or the origin) per contact.
    rng = np.random.default_rng(seed)
    k = 2 if seed < 3 else 3
    angles = np.linspace(0, 2 * math.pi, k, endpoint=False) + rng.normal(0, 0.1, k)
    points = np.column_stack([0.03 * np.cos(angles), 0.03 * np.sin(angles),
                              rng.normal(0, 0.003, k)])
    normals = -points / np.linalg.norm(points, axis=1)[:, None] + rng.normal(0, 0.05, (k, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    e_n = rng.uniform(0.002, 0.008, k)
    n_edges = 6 if k == 2 else 4
    rows = wrenches.soft_finger_wrenches(points, normals, e_n, MU, 0.05, n_edges,
                                         rng.normal(0, 0.002, 3))
    slices = wrenches.contact_slices(k, wrenches.wrenches_per_contact(n_edges))
    eps = quality.epsilon_linf(rows, slices)
    assert eps > 0.0
    assert eps == pytest.approx(_minkowski_epsilon([rows[s] for s in slices]), rel=1e-9)


def test_epsilon_grows_with_torsional_eccentricity():
    # Torsion about the grasp axis is the weak direction of a two-finger grasp.
    values = [quality.epsilon_l1(*_antipodal_sphere(e_n=e)) for e in (0.002, 0.004, 0.008)]
    assert values[0] < values[1] < values[2]


def _random_grasp_wrenches(rng):
    """Return the soft-finger wrench rows of a random, roughly opposed two-contact grasp."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    half = rng.uniform(0.005, 0.04)
    points = np.array([-half * axis, half * axis]) + rng.normal(scale=0.01, size=(2, 3))
    normals = np.array([axis, -axis]) + rng.normal(scale=0.15, size=(2, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    tangent = np.cross(axis, rng.normal(size=3))
    e_n = rng.uniform(0.0005, 0.01, size=2)
    return wrenches.soft_finger_wrenches(points, normals, e_n, MU, 0.05, 8,
                                         rng.normal(scale=0.01, size=3), tangents=tangent)


def test_fast_epsilon_equals_the_exact_hull_and_facet_enumeration(monkeypatch):
    # The joggled hull with exact re-fit (the fast path) against qhull's exact hull on 300
    # random grasps (force closure or not), and against brute-force facet enumeration on some.
    rng = np.random.default_rng(11)
    sets = [_random_grasp_wrenches(rng) for _ in range(300)]
    exact = np.array([quality._epsilon_of_exact_hull(rows) for rows in sets])
    calls = []
    original = quality._epsilon_of_exact_hull
    monkeypatch.setattr(quality, '_epsilon_of_exact_hull',
                        lambda rows: calls.append(1) or original(rows))
    fast = np.array([quality._epsilon_of_hull(rows) for rows in sets])
    closure = exact > 0.0
    assert 100 < np.count_nonzero(closure) < 300  # both kinds are tested
    np.testing.assert_allclose(fast, exact, rtol=1e-12, atol=0.0)
    # The fast path decided (nearly) all of them, force closure or not: none of these grasps
    # lies within 1e-8 of the force-closure boundary.
    assert len(calls) <= 3
    for rows, value in list(zip(sets, fast))[:6]:
        assert value == pytest.approx(_brute_force_epsilon(rows), rel=1e-9, abs=1e-12)


def test_fast_epsilon_of_degenerate_and_boundary_sets_is_zero():
    rng = np.random.default_rng(12)
    # Wrenches in a 5-D subspace (the joggle makes them full-dimensional, but flat).
    flat = rng.normal(size=(20, 6))
    flat[:, 5] = 0.0
    assert quality._epsilon_of_hull(flat) == 0.0
    # The origin on the hull's boundary: a symmetric set with a facet through the origin.
    box = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    box[:, 0] = np.abs(box[:, 0])
    assert quality._epsilon_of_hull(box) == 0.0
    # A cube about the origin: every facet at distance 1.
    assert quality._epsilon_of_hull(np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
                                    ) == pytest.approx(1.0, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# not force closure

def test_not_force_closure_when_normals_leave_the_friction_cone():
    # Both normals tilted 40 degrees (friction cone half-angle atan(0.5) = 26.6 degrees) towards
    # +x: every contact force pushes the object along +x, nothing can pull it back.
    tilt = math.radians(40)
    points = np.array([[0, -0.03, 0], [0, 0.03, 0.0]])
    normals = np.array([[math.sin(tilt), math.cos(tilt), 0], [math.sin(tilt), -math.cos(tilt), 0]])
    rows = wrenches.soft_finger_wrenches(points, normals, [0.005, 0.005], MU, 0.05, 8,
                                         np.zeros(3))
    slices = wrenches.contact_slices(2, 10)
    assert quality.epsilon_l1(rows, slices) == 0.0
    assert quality.epsilon_linf(rows, slices) == 0.0
    # Within the cone (20 degrees) the same grasp holds.
    tilt = math.radians(20)
    normals = np.array([[math.sin(tilt), math.cos(tilt), 0],
                        [-math.sin(tilt), -math.cos(tilt), 0]])
    rows = wrenches.soft_finger_wrenches(points, normals, [0.005, 0.005], MU, 0.05, 8,
                                         np.zeros(3))
    assert quality.epsilon_l1(rows, slices) > 0.0


def test_not_force_closure_for_point_contacts_and_zero_torsion():
    points = np.array([[0, -0.03, 0], [0, 0.03, 0.0]])
    normals = np.array([Y, -Y])
    rows = wrenches.point_contact_wrenches(points, normals, MU, 0.05, 8, np.zeros(3))
    slices = wrenches.contact_slices(2, 8)
    assert quality.epsilon_l1(rows, slices) == 0.0
    assert quality.epsilon_linf(rows, slices) == 0.0
    rows = wrenches.soft_finger_wrenches(points, normals, [0.0, 0.0], MU, 0.05, 8, np.zeros(3))
    assert quality.epsilon_l1(rows, wrenches.contact_slices(2, 10)) == 0.0


def test_not_force_closure_for_contacts_pushing_the_same_way():
    points = np.array([[0, -0.03, 0], [0.01, -0.03, 0.0]])
    rows = wrenches.soft_finger_wrenches(points, np.array([Y, Y]), [0.005, 0.005], MU, 0.05, 8,
                                         np.zeros(3))
    assert quality.epsilon_l1(rows, wrenches.contact_slices(2, 10)) == 0.0
    assert quality.epsilon_linf(rows, wrenches.contact_slices(2, 10)) == 0.0


def test_too_few_wrenches_are_not_force_closure():
    assert quality.epsilon_l1(np.eye(6)[:5]) == 0.0


# ---------------------------------------------------------------------------------------------
# invariance, signature, errors

def test_epsilon_is_invariant_under_a_rigid_motion_of_the_object():
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    shift = np.array([0.5, -0.3, 0.2])
    points = np.array([[0.004, -0.03, 0.002], [-0.002, 0.028, 0.001]])
    normals = np.array([[0.05, 1.0, 0.02], [0.0, -1.0, 0.04]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    ref = np.array([0.001, 0.0, -0.002])
    tangents = np.array([X, X])  # the gripper's x axis moves with the grasp
    slices = wrenches.contact_slices(2, 10)
    base = wrenches.soft_finger_wrenches(points, normals, [0.006, 0.004], MU, 0.05, 8, ref,
                                         tangents=tangents)
    moved = wrenches.soft_finger_wrenches(points @ rot.T + shift, normals @ rot.T, [0.006, 0.004],
                                          MU, 0.05, 8, rot @ ref + shift,
                                          tangents=tangents @ rot.T)
    for metric in (quality.epsilon_l1, quality.epsilon_linf):
        assert metric(base, slices) > 0.0
        assert metric(moved, slices) == pytest.approx(metric(base, slices), rel=1e-9)


def test_metrics_share_one_signature():
    rows, slices = _antipodal_sphere()
    for name, metric in quality.METRICS.items():
        assert quality.metric_by_name(name) is metric
        assert isinstance(metric(rows, slices), float)
    # Index arrays work like slices.
    index = [np.arange(0, 10), np.arange(10, 20)]
    assert quality.epsilon_linf(rows, index) == quality.epsilon_linf(rows, slices)
    assert quality.epsilon_l1(rows, index) == quality.epsilon_l1(rows)


@pytest.mark.parametrize('call', [
    lambda: quality.epsilon_l1(np.zeros((10, 5))),
    lambda: quality.epsilon_l1(np.full((10, 6), math.nan)),
    lambda: quality.epsilon_linf(np.zeros((10, 6)), None),
    lambda: quality.epsilon_linf(np.zeros((10, 6))),  # the shared signature's default
    lambda: quality.epsilon_l1([['a'] * 6] * 10),
    lambda: quality.epsilon_linf(np.zeros((10, 6)), [np.array([0, 11])]),
    lambda: quality.epsilon_linf(np.zeros((10, 6)), [slice(10, 12)]),
    lambda: quality.metric_by_name('l2'),
])
def test_metrics_reject_bad_input(call):
    with pytest.raises(ParameterError):
        call()


# ---------------------------------------------------------------------------------------------
# the paper's claim: the stress-based e_n can change the ranking

def test_stress_based_e_n_changes_the_ranking_of_two_grasps():
    """
    Compare an edge grasp with a round-patch grasp of the same opening on one object.

    Grasp A presses the pads on the sharp sides of an elliptic cylinder (semi-axes 30 mm and
    12 mm, axis z): radius of curvature 4.8 mm across the axis, so the contact is a long thin
    strip along the pad. Grasp B presses them on a sphere-like part of radius 30 mm: a round
    patch of larger area. Same opening (60 mm), same friction, same torque scale.
    """
    pad = (0.025, 0.035)
    semi_major, semi_minor = 0.03, 0.012
    r_edge = semi_minor ** 2 / semi_major
    # Pad normal +x at (-30 mm, 0, 0): width along y (across the axis), length along z.
    strip = contact.analytic_patch(1 / r_edge, 0.0, Y, Z, [-semi_major, 0, 0], X,
                                   [-semi_major, 0, 0], Y, pad, DEPTH, STIFFNESS)
    ball = contact.analytic_patch(1 / 0.03, 1 / 0.03, Y, Z, [-0.03, 0, 0], X, [-0.03, 0, 0], Y,
                                  pad, DEPTH, STIFFNESS)
    assert strip.shape == 'strip' and ball.shape == 'ellipse'
    assert ball.area > strip.area  # the round patch is larger ...
    assert strip.e_n > ball.e_n  # ... but the strip resists torsion better (stress model)
    assert strip.e_n_ciocarlie < ball.e_n_ciocarlie  # area-only model: the other way round

    points = np.array([[-0.03, 0, 0], [0.03, 0, 0.0]])
    normals = np.array([X, -X])
    slices = wrenches.contact_slices(2, wrenches.wrenches_per_contact(8))

    def epsilon(e_n):
        rows = wrenches.soft_finger_wrenches(points, normals, [e_n, e_n], MU, 0.05, 8,
                                             np.zeros(3), tangents=Y)
        return quality.epsilon_l1(rows, slices)

    stress = (epsilon(strip.e_n), epsilon(ball.e_n))
    ciocarlie = (epsilon(strip.e_n_ciocarlie), epsilon(ball.e_n_ciocarlie))
    assert stress[0] > stress[1]  # stress model ranks the edge grasp first
    assert ciocarlie[0] < ciocarlie[1]  # Ciocarlie's ranks the round patch first


def test_stress_based_ranking_flip_holds_for_mesh_patches():
    """Repeat the edge-versus-round comparison with patches ray-sampled from meshes."""
    pad = (0.025, 0.035)
    edge = trimesh.creation.cylinder(radius=0.03, height=0.2, sections=720)
    edge.apply_scale([1.0, 0.4, 1.0])  # elliptic cylinder, semi-axes 30 mm (x) and 12 mm (y)
    ball = trimesh.creation.icosphere(subdivisions=6, radius=0.03)
    centres = np.array([[-0.031, 0, 0], [0.031, 0, 0.0]])
    normals = np.array([X, -X])
    xs = np.array([Y, Y])
    patches = {}
    for name, mesh in (('edge', edge), ('ball', ball)):
        patches[name] = contact.MeshContact(RayScene(mesh.vertices, mesh.faces)).patches(
            centres, normals, xs, pad, DEPTH, STIFFNESS)
    assert patches['ball'][0].area > patches['edge'][0].area
    assert patches['edge'][0].e_n > patches['ball'][0].e_n
    assert patches['edge'][0].e_n_ciocarlie < patches['ball'][0].e_n_ciocarlie
    slices = wrenches.contact_slices(2, wrenches.wrenches_per_contact(8))

    def epsilon(found, field):
        rows = wrenches.soft_finger_wrenches(
            np.array([p.centroid for p in found]), np.array([p.normal for p in found]),
            [getattr(p, field) for p in found], MU, 0.05, 8, np.zeros(3), tangents=Y)
        return quality.epsilon_l1(rows, slices)

    assert epsilon(patches['edge'], 'e_n') > epsilon(patches['ball'], 'e_n')
    assert epsilon(patches['edge'], 'e_n_ciocarlie') < epsilon(patches['ball'], 'e_n_ciocarlie')
