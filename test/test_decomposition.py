"""Tests of the quadric decomposition on meshes of known quadrics and composite objects."""

import numpy as np
import pytest
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition import decompose, DecompositionParams
from quadgrasp_core.decomposition.fitting import quadric_parts
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at, SurfaceType
from quadgrasp_core.errors import MeshError, ParameterError
from scipy.spatial.transform import Rotation
import trimesh


def _grid(nu, nv, closed_u=False):
    """Return faces of a (nu x nv) vertex grid, optionally closed in u."""
    faces = []
    cols = nu if closed_u else nu - 1
    for i in range(cols):
        i2 = (i + 1) % nu
        for j in range(nv - 1):
            a, b, c, d = i * nv + j, i2 * nv + j, i2 * nv + j + 1, i * nv + j + 1
            faces += [[a, b, c], [a, c, d]]
    return np.array(faces, dtype=np.int64)


def ellipsoid_mesh(a, b, c, subdivisions=4):
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return s.vertices * [a, b, c], np.asarray(s.faces, dtype=np.int64)


def elliptic_tube(a, b, length, nu=96, nv=40):
    t = np.linspace(0.0, 2 * np.pi, nu, endpoint=False)
    z = np.linspace(-length / 2, length / 2, nv)
    tt, zz = np.meshgrid(t, z, indexing='ij')
    v = np.stack([a * np.cos(tt).ravel(), b * np.sin(tt).ravel(), zz.ravel()], axis=1)
    return v, _grid(nu, nv, closed_u=True)


def plane_patch(w, h, n=30):
    x, y = np.meshgrid(np.linspace(-w / 2, w / 2, n), np.linspace(-h / 2, h / 2, n),
                       indexing='ij')
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    return v, _grid(n, n)


def _transform(v, seed, noise=0.0, size=1.0):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = rng.normal(scale=size, size=3)
    if noise:
        v = v + rng.normal(scale=noise, size=v.shape)
    return v @ rot.T + shift, rot, shift


def _angle_deg(u, w):
    c = abs(float(np.dot(u, w)) / np.linalg.norm(u) / np.linalg.norm(w))
    return np.degrees(np.arccos(min(c, 1.0)))


def _largest(dec):
    return max(dec.regions, key=lambda r: r.area)


def _check_partition(dec):
    labels = dec.face_labels
    assert labels.shape == (len(dec.mesh.faces),)
    seen = np.zeros(len(dec.mesh.faces), dtype=int)
    for i, r in enumerate(dec.regions):
        assert r.id == i
        seen[r.face_indices] += 1
        assert np.all(labels[r.face_indices] == i)
        assert r.rotation @ r.rotation.T == pytest.approx(np.eye(3), abs=1e-9)
        assert np.linalg.det(r.rotation) == pytest.approx(1.0)
        assert np.linalg.norm(r.coefficients) == pytest.approx(1.0)
    assert np.all(seen == 1)


SCALES = [0.001, 1.0]


def _decompose_moved(v, f, seed, noise, size):
    """Decompose ``v`` turned and shifted by ``_transform``; check the partition of the result."""
    vt, rot, shift = _transform(v, seed=seed, noise=noise, size=size)
    dec = decompose(vt, f)
    _check_partition(dec)
    return dec, vt, rot, shift


def _single_region(dec):
    """Return the only region of ``dec``, after checking that there is one."""
    assert len(dec.regions) == 1
    return dec.regions[0]


@pytest.mark.parametrize('scale', SCALES)
@pytest.mark.parametrize('noise', [0.0, 0.001])
def test_sphere(scale, noise):
    r = 0.8 * scale
    v, f = ellipsoid_mesh(r, r, r)
    dec, vt, rot, shift = _decompose_moved(v, f, seed=11, noise=noise * r, size=scale)
    reg = _single_region(dec)
    assert reg.surface_type == SurfaceType.ELLIPSOID
    np.testing.assert_allclose(reg.semi_axes, r, rtol=0.005)
    np.testing.assert_allclose(reg.center, shift, atol=0.005 * r)
    assert reg.convex
    k1, k2, d1, d2 = principal_curvatures_at(reg, vt[:50])
    np.testing.assert_allclose(k1, 1 / r, rtol=0.01)
    np.testing.assert_allclose(k2, 1 / r, rtol=0.01)


@pytest.mark.parametrize('scale', SCALES)
@pytest.mark.parametrize('noise', [0.0, 0.001])
def test_triaxial_ellipsoid(scale, noise):
    axes = np.array([1.0, 0.7, 0.45]) * scale
    v, f = ellipsoid_mesh(*axes, subdivisions=5)
    dec, vt, rot, shift = _decompose_moved(v, f, seed=12, noise=noise * axes[2], size=scale)
    reg = _largest(dec)
    assert reg.face_count == len(dec.mesh.faces)
    assert reg.surface_type == SurfaceType.ELLIPSOID
    np.testing.assert_allclose(reg.semi_axes, axes, rtol=0.005)
    for i in range(3):
        assert _angle_deg(reg.rotation[:, i], rot[:, i]) < 0.5
    np.testing.assert_allclose(reg.center, shift, atol=0.005 * axes[2])
    # curvature at the tip of the longest axis: k = a / b^2 and a / c^2 (closed form)
    tip = shift + rot[:, 0] * axes[0]
    k1, k2, d1, d2 = principal_curvatures_at(reg, tip[None, :])
    assert k1[0] == pytest.approx(axes[0] / axes[2] ** 2, rel=0.02)
    assert k2[0] == pytest.approx(axes[0] / axes[1] ** 2, rel=0.02)
    assert _angle_deg(d1[0], rot[:, 2]) < 1.0


@pytest.mark.parametrize('scale', SCALES)
@pytest.mark.parametrize('noise', [0.0, 0.001])
def test_elliptic_cylinder(scale, noise):
    a, b, length = 0.5 * scale, 0.3 * scale, 1.2 * scale
    v, f = elliptic_tube(a, b, length, nu=160, nv=60)
    dec, vt, rot, shift = _decompose_moved(v, f, seed=13, noise=noise * b, size=scale)
    reg = _single_region(dec)
    assert reg.surface_type == SurfaceType.ELLIPTIC_CYLINDER
    assert reg.semi_axes[0] == pytest.approx(a, rel=0.005)
    assert reg.semi_axes[1] == pytest.approx(b, rel=0.005)
    assert reg.semi_axes[2] == np.inf
    assert reg.uvw[2] == 0.0
    assert _angle_deg(reg.rotation[:, 2], rot[:, 2]) < 0.5
    assert _angle_deg(reg.rotation[:, 0], rot[:, 0]) < 0.5
    assert reg.length == pytest.approx(length, rel=0.01)
    np.testing.assert_allclose(reg.center, shift, atol=0.01 * b)
    assert reg.convex
    # along the axis the curvature is 0; across it, largest at the ends of the minor axis
    assert abs(reg.curvature_range[0]) < 1e-3 / b
    assert reg.curvature_range[1] == pytest.approx(a / b ** 2, rel=0.02)
    # at the end of the major axis the curvature across the axis is a / b^2 (closed form)
    k1, k2, d1, d2 = principal_curvatures_at(reg, shift + rot[:, 0] * a)
    assert k1[0] == pytest.approx(a / b ** 2, rel=0.02)
    assert _angle_deg(d2[0], rot[:, 2]) < 1.0


@pytest.mark.parametrize('scale', SCALES)
@pytest.mark.parametrize('noise', [0.0, 0.001])
def test_plane_patch(scale, noise):
    w, h = 1.0 * scale, 0.6 * scale
    v, f = plane_patch(w, h)
    dec, vt, rot, shift = _decompose_moved(v, f, seed=14, noise=noise * h, size=scale)
    reg = _single_region(dec)
    assert reg.surface_type == SurfaceType.PLANE
    # the patch's normal is +z of the grid (counter-clockwise faces)
    assert np.dot(reg.rotation[:, 2], rot[:, 2]) > 0
    assert _angle_deg(reg.rotation[:, 2], rot[:, 2]) < 0.5
    assert _angle_deg(reg.rotation[:, 0], rot[:, 0]) < 0.5
    np.testing.assert_allclose(reg.semi_axes[:2], [w / 2, h / 2], rtol=0.01)
    np.testing.assert_allclose(reg.center, shift, atol=0.01 * h)
    assert reg.area == pytest.approx(w * h, rel=0.01)


def _count_types(dec, min_faces=1):
    out = {}
    for r in dec.regions:
        if r.face_count >= min_faces:
            out[r.surface_type] = out.get(r.surface_type, 0) + 1
    return out


def capsule_mesh():
    cap = trimesh.creation.capsule(height=0.1, radius=0.03, count=[64, 64])
    return np.asarray(cap.vertices), np.asarray(cap.faces, dtype=np.int64)


def test_capsule():
    v, f = capsule_mesh()
    dec = decompose(*_transform(v, seed=21, size=0.1)[:1], f)
    _check_partition(dec)
    assert _count_types(dec) == {SurfaceType.ELLIPSOID: 2, SurfaceType.ELLIPTIC_CYLINDER: 1}
    for r in dec.regions:
        np.testing.assert_allclose(r.semi_axes[:2], 0.03, rtol=0.005)
        if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER:
            assert r.length == pytest.approx(0.1, rel=0.01)


def bottle_mesh(sections=96):
    """Revolve a profile: bottom disc, body, conical shoulder, neck, top disc."""
    body_r, neck_r = 0.035, 0.012
    prof = [(0.0, 0.0)]
    prof += [(body_r * t, 0.0) for t in np.linspace(0.1, 1.0, 10)]
    prof += [(body_r, z) for z in np.linspace(0.0, 0.14, 36)[1:]]
    prof += [(body_r + (neck_r - body_r) * t, 0.14 + 0.04 * t) for t in np.linspace(0, 1, 14)[1:]]
    prof += [(neck_r, z) for z in np.linspace(0.18, 0.22, 12)[1:]]
    prof += [(neck_r * t, 0.22) for t in np.linspace(1.0, 0.0, 6)[1:]]
    prof = np.array(prof)
    mesh = trimesh.creation.revolve(prof, sections=sections)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)


def test_bottle():
    v, f = bottle_mesh()
    dec = decompose(v, f)
    _check_partition(dec)
    assert _count_types(dec) == {SurfaceType.PLANE: 2, SurfaceType.ELLIPTIC_CYLINDER: 2,
                                 SurfaceType.ELLIPTIC_CONE: 1}
    radii = sorted(r.semi_axes[0] for r in dec.regions
                   if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER)
    np.testing.assert_allclose(radii, [0.012, 0.035], rtol=0.005)


def test_box():
    box = trimesh.creation.box((0.06, 0.08, 0.12)).subdivide().subdivide()
    v, rot, shift = _transform(np.asarray(box.vertices), seed=22, size=0.1)
    dec = decompose(v, box.faces)
    _check_partition(dec)
    assert _count_types(dec) == {SurfaceType.PLANE: 6}
    normals = np.array([r.rotation[:, 2] for r in dec.regions])
    cent = np.array([r.centroid for r in dec.regions]) - shift
    assert np.all(np.einsum('ij,ij->i', normals, cent) > 0)   # outward


def duck_mesh(subdivisions=5):
    """Union of a body and a head ellipsoid: each keeps the faces outside the other."""
    bv, bf = ellipsoid_mesh(0.05, 0.035, 0.03, subdivisions=subdivisions)
    hv, hf = ellipsoid_mesh(0.022, 0.02, 0.02, subdivisions=subdivisions)
    hc = np.array([0.035, 0.0, 0.035])
    hv = hv + hc

    def inside(p, axes, c):
        return (((p - c) / axes) ** 2).sum(axis=1) < 1.0

    keep_b = ~inside(bv[bf].mean(axis=1), np.array([0.022, 0.02, 0.02]), hc)
    keep_h = ~inside(hv[hf].mean(axis=1), np.array([0.05, 0.035, 0.03]), 0.0)
    v = np.vstack([bv, hv])
    f = np.vstack([bf[keep_b], hf[keep_h] + len(bv)])
    return v, f


def test_duck_of_two_ellipsoids():
    v, f = duck_mesh()
    dec = decompose(v, f)
    _check_partition(dec)
    assert _count_types(dec) == {SurfaceType.ELLIPSOID: 2}
    axes = sorted((tuple(np.round(r.semi_axes, 4)) for r in dec.regions), reverse=True)
    np.testing.assert_allclose(axes[0], [0.05, 0.035, 0.03], rtol=0.005)
    np.testing.assert_allclose(axes[1], [0.022, 0.02, 0.02], rtol=0.005)


def test_inverted_mesh_gives_same_regions():
    v, f = capsule_mesh()
    dec = decompose(v, f[:, ::-1])
    assert dec.mesh.report.flipped_components == 1
    assert _count_types(dec) == {SurfaceType.ELLIPSOID: 2, SurfaceType.ELLIPTIC_CYLINDER: 1}
    assert all(r.convex for r in dec.regions)


def test_concave_inner_wall_is_not_convex():
    # a tube wall joined by a rim at the top, open at the bottom: the inner face of the wall
    # faces the axis (the inside of a mug)
    nu, nv = 96, 40
    outer, f_grid = elliptic_tube(0.04, 0.04, 0.1, nu, nv)
    inner = elliptic_tube(0.03, 0.03, 0.1, nu, nv)[0]
    v_all = np.vstack([outer, inner])
    rim = []
    for i in range(nu):
        i2 = (i + 1) % nu
        o1, o2 = i * nv + nv - 1, i2 * nv + nv - 1
        rim += [[o1, o2, o2 + len(outer)], [o1, o2 + len(outer), o1 + len(outer)]]
    f_all = np.vstack([f_grid, f_grid[:, ::-1] + len(outer), np.array(rim)])
    dec = decompose(v_all, f_all)
    assert dec.mesh.report.components == 1
    assert dec.mesh.report.flipped_components == 0
    cyl = [r for r in dec.regions if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER]
    assert len(cyl) == 2
    inner_r = min(cyl, key=lambda r: r.semi_axes[0])
    outer_r = max(cyl, key=lambda r: r.semi_axes[0])
    assert inner_r.semi_axes[0] == pytest.approx(0.03, rel=0.005)
    assert not inner_r.convex
    assert outer_r.convex
    assert inner_r.curvature_range[0] == pytest.approx(-1 / 0.03, rel=0.02)


def test_hierarchy_recut_matches_fresh_clustering():
    v, f = bottle_mesh()
    dec = decompose(v, f, DecompositionParams(fit_tolerance=0.004, hierarchy_factor=8.0))
    coarse = dec.hierarchy.cut(0.02)
    fresh = decompose(v, f, DecompositionParams(fit_tolerance=0.02, hierarchy_factor=1.0))
    assert np.array_equal(coarse, fresh.face_labels)
    assert coarse.max() + 1 <= len(dec.regions)
    again = dec.recut(0.02)
    assert len(again.regions) == coarse.max() + 1
    with pytest.raises(ParameterError, match='ceiling'):
        dec.hierarchy.cut(0.5)
    for bad in (0.0, -0.01, float('nan'), 'x'):
        with pytest.raises(ParameterError, match='fit_tolerance'):
            dec.recut(bad)
    with pytest.raises(ParameterError, match='ceiling'):
        dec.recut(0.05)


def test_clustering_ceiling_zero_and_bad_sweep_levels():
    # a ceiling of 0 used to loop for ever building the refresh ladder; it merges only
    # clusters that fit exactly (the coplanar faces of a box's sides)
    from quadgrasp_core.decomposition.clustering import greedy_clustering
    from quadgrasp_core.decomposition.meshes import clean_mesh
    from quadgrasp_core.decomposition.moments import face_moments
    box = trimesh.creation.box((0.06, 0.08, 0.12)).subdivide()
    mesh = clean_mesh(box.vertices, box.faces)
    moms = face_moments(mesh.vertices, mesh.faces, mesh.bounds.mean(axis=0), mesh.scale)
    tree = greedy_clustering(moms, mesh.face_adjacency, 0.0)
    labels = tree.cut(0.0)
    assert labels.max() + 1 >= 6
    for k in range(labels.max() + 1):
        normals = mesh.face_normals[labels == k]
        assert np.allclose(normals, normals[0], atol=1e-12)  # never across an edge of the box
    for bad in (float('nan'), -1.0, 0.0):
        with pytest.raises(ParameterError, match='sweep_at'):
            greedy_clustering(moms, mesh.face_adjacency, 0.01, sweep_at=bad)


def test_lazy_and_exact_greedy_agree():
    # the lazy order partitions the test objects like Garland's exact greedy order
    box = trimesh.creation.box((0.06, 0.08, 0.12)).subdivide().subdivide()
    sphere = ellipsoid_mesh(0.05, 0.05, 0.05, subdivisions=3)
    tube = elliptic_tube(0.05, 0.03, 0.12)
    # (the exact order is slow on the smooth duck: 28 s at 37k faces, so a coarser one)
    for v, f in ((np.asarray(box.vertices), box.faces), sphere, tube,
                 duck_mesh(subdivisions=4)):
        lazy = decompose(v, f)
        exact = decompose(v, f, DecompositionParams(exact_greedy=True))
        assert np.array_equal(lazy.face_labels, exact.face_labels)
    # the bottle: the exact order may join the conical shoulder and the neck into one
    # hyperboloid of one sheet (_check_shoulder_and_neck); every other region is the same,
    # so the exact partition is the lazy one with at most one pair of regions joined
    lazy = decompose(*bottle_mesh())
    exact = decompose(*bottle_mesh(), DecompositionParams(exact_greedy=True))
    pairs = set(zip(lazy.face_labels.tolist(), exact.face_labels.tolist()))
    assert len(pairs) == len(lazy.regions)  # every lazy region lies in one exact region
    assert len(lazy.regions) - len(exact.regions) in (0, 1)
    # the capsule: same regions, up to a few faces on the seams
    lazy = decompose(*capsule_mesh())
    exact = decompose(*capsule_mesh(), DecompositionParams(exact_greedy=True))
    assert len(lazy.regions) == len(exact.regions) == 3
    assert np.mean(lazy.face_labels == exact.face_labels) > 0.99


def _check_shoulder_and_neck(dec):
    """
    Check the bottle's regions: base and top planes, body, and a shoulder and neck.

    The shoulder (a cone from radius 35 to 12 mm over z 0.14-0.18 m) and the neck (a 12 mm
    cylinder up to z 0.22) are a cone and a cylinder, or one hyperboloid of one sheet over
    both: its parts are within the tolerance of it (0.0024 of the diagonal RMS), so whether
    the greedy order joins them depends on the order of merges around the seam (the lazy
    order keeps them apart; Garland's exact order, with costs exact to round-off, joins them).
    """
    types = _count_types(dec)
    if SurfaceType.HYPERBOLOID_ONE_SHEET in types:
        assert types == {SurfaceType.PLANE: 2, SurfaceType.ELLIPTIC_CYLINDER: 1,
                         SurfaceType.HYPERBOLOID_ONE_SHEET: 1}
        (joined,) = [r for r in dec.regions
                     if r.surface_type == SurfaceType.HYPERBOLOID_ONE_SHEET]
        z = dec.mesh.vertices[dec.mesh.faces[dec.face_labels == joined.id]][..., 2]
        assert z.min() == pytest.approx(0.14, abs=2e-3)
        assert z.max() == pytest.approx(0.22, abs=1e-9)
        radii = [r.semi_axes[0] for r in dec.regions
                 if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER]
    else:
        assert types == {SurfaceType.PLANE: 2, SurfaceType.ELLIPTIC_CYLINDER: 2,
                         SurfaceType.ELLIPTIC_CONE: 1}
        radii = sorted(r.semi_axes[0] for r in dec.regions
                       if r.surface_type == SurfaceType.ELLIPTIC_CYLINDER)
        np.testing.assert_allclose(radii[0], 0.012, rtol=0.005)
        radii = radii[1:]
    np.testing.assert_allclose(radii, [0.035], rtol=0.005)


@pytest.mark.parametrize('exact', [False, True])
def test_greedy_orders_on_capsule_and_bottle(exact):
    params = DecompositionParams(exact_greedy=exact)
    dec = decompose(*capsule_mesh(), params)
    assert _count_types(dec) == {SurfaceType.ELLIPSOID: 2, SurfaceType.ELLIPTIC_CYLINDER: 1}
    _check_shoulder_and_neck(decompose(*bottle_mesh(), params))


def test_deterministic():
    v, f = duck_mesh()
    a = decompose(v, f)
    b = decompose(v, f)
    assert np.array_equal(a.face_labels, b.face_labels)
    for ra, rb in zip(a.regions, b.regions):
        assert np.array_equal(ra.coefficients, rb.coefficients)


@pytest.mark.parametrize('kwargs', [
    {'fit_tolerance': 0.0}, {'fit_tolerance': -1.0}, {'fit_tolerance': float('nan')},
    {'plane_tolerance': 1.0}, {'hierarchy_factor': 0.5}, {'plane_skip': 0.5},
    {'fit_tolerance': 'x'}, {'exact_greedy': 'yes'},
])
def test_bad_params(kwargs):
    with pytest.raises(ParameterError):
        DecompositionParams(**kwargs)


def test_bad_input():
    with pytest.raises(MeshError):
        decompose(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(ParameterError):
        decompose(*capsule_mesh(), params={'fit_tolerance': 0.1})


def _numpy_quadric_curvatures(coefficients, pts):
    """Return (k1, k2, d1, d2) by the array formulation the numba kernel replaced."""
    big_a, b, c = quadric_parts(coefficients)
    p = pts.copy()
    for _ in range(tolerances.CURVATURE_NEWTON_STEPS):
        g = 2.0 * p @ big_a + b
        fval = np.einsum('ij,jk,ik->i', p, big_a, p) + p @ b + c
        g2 = np.einsum('ij,ij->i', g, g)
        ok = g2 > 0.0
        step = np.zeros_like(p)
        step[ok] = (fval[ok] / g2[ok])[:, None] * g[ok]
        p = p - step
    g = 2.0 * p @ big_a + b
    gn = np.linalg.norm(g, axis=1)
    scale_ref = max(float(np.linalg.norm(big_a)), float(np.linalg.norm(b)), 1e-300)
    singular = gn <= tolerances.GRADIENT_EPSILON * scale_ref
    gn_safe = np.where(singular, 1.0, gn)
    nrm = g / gn_safe[:, None]
    nrm[singular] = np.array([0.0, 0.0, 1.0])
    # tangent basis: t1 orthogonal to the normal and to its least-aligned coordinate axis
    k = np.argmin(np.abs(nrm), axis=1)
    e = np.zeros_like(nrm)
    e[np.arange(len(nrm)), k] = 1.0
    t1 = np.cross(nrm, e)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(nrm, t1)
    h = 2.0 * big_a
    s11 = np.einsum('ij,jk,ik->i', t1, h, t1) / gn_safe
    s12 = np.einsum('ij,jk,ik->i', t1, h, t2) / gn_safe
    s22 = np.einsum('ij,jk,ik->i', t2, h, t2) / gn_safe
    mean = 0.5 * (s11 + s22)
    rad = np.sqrt((0.5 * (s11 - s22)) ** 2 + s12 ** 2)
    k1 = mean + rad
    k2 = mean - rad
    theta = 0.5 * np.arctan2(2.0 * s12, s11 - s22)
    ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
    d1 = ct * t1 + st * t2
    d2 = -st * t1 + ct * t2
    k1[singular] = np.inf
    k2[singular] = np.inf
    return k1, k2, d1, d2


def _reference_curvature_summary(coefficients, points):
    """Return (count, krange, convex) as fit_region made them with the array formulation."""
    k1, k2, _, _ = _numpy_quadric_curvatures(coefficients, points)
    finite = np.isfinite(k1)
    if not finite.any():
        return 0, np.array([np.inf, np.inf]), True
    return (int(finite.sum()), np.array([np.min(k2[finite]), np.max(k1[finite])]),
            bool(np.mean(k1[finite] + k2[finite]) >= 0.0))


def _random_quadric(seed):
    """
    Return seeded unit quadric coefficients (10,) and 500 points (500, 3) around the origin.

    Seed 5 is a cone; the first three points are at the origin (the cone's singular apex).
    """
    rng = np.random.default_rng(seed)
    coeffs = rng.normal(size=10)
    if seed == 5:
        coeffs[:] = [1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    coeffs /= np.linalg.norm(coeffs)
    points = rng.normal(size=(500, 3)) * 0.05
    points[:3] = 0.0
    return coeffs, points


@pytest.mark.parametrize('seed', range(6))
def test_curvature_extremes_match_numpy_curvatures(seed):
    from quadgrasp_core.decomposition.surfaces import _curvature_extremes
    coeffs, points = _random_quadric(seed)
    kmin, kmax, ksum, count = _curvature_extremes(
        coeffs, points, tolerances.CURVATURE_NEWTON_STEPS, tolerances.GRADIENT_EPSILON)
    ref_count, krange, convex = _reference_curvature_summary(coeffs, points)
    assert count == ref_count > 0
    np.testing.assert_allclose([kmin, kmax], krange, rtol=1e-9)
    assert (ksum / count >= 0.0) == convex


@pytest.mark.parametrize('seed', range(6))
def test_principal_curvatures_match_the_array_formulation(seed):
    from quadgrasp_core.decomposition.surfaces import _quadric_curvatures
    coeffs, points = _random_quadric(seed)
    got = _quadric_curvatures(coeffs, points)
    ref = _numpy_quadric_curvatures(coeffs, points)
    np.testing.assert_array_equal(np.isfinite(got[0]), np.isfinite(ref[0]))
    finite = np.isfinite(ref[0])
    for g, r in zip(got[:2], ref[:2]):
        np.testing.assert_allclose(g[finite], r[finite], rtol=1e-9, atol=1e-9)
    # Directions up to sign where the curvatures are distinct (else any tangent pair).
    k1, k2 = np.where(finite, ref[0], 0.0), np.where(finite, ref[1], 0.0)
    distinct = np.abs(k1 - k2) > 1e-6 * np.maximum(np.abs(k1), 1.0)
    for g, r in zip(got[2:], ref[2:]):
        dots = np.abs(np.einsum('ij,ij->i', g, r))
        np.testing.assert_allclose(dots[distinct], 1.0, atol=1e-9)
    assert np.count_nonzero(distinct) > 100


def test_curvature_extremes_without_regular_points():
    from quadgrasp_core.decomposition.surfaces import _curvature_extremes
    cone = np.array([1.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    kmin, kmax, ksum, count = _curvature_extremes(cone, np.zeros((4, 3)), 2, 1e-12)
    assert count == 0 and kmin == np.inf and kmax == -np.inf and ksum == 0.0


def test_fit_region_with_given_face_centroids_is_the_same():
    from quadgrasp_core.decomposition.moments import region_moments
    from quadgrasp_core.decomposition.surfaces import fit_region
    d = decompose(*ellipsoid_mesh(0.04, 0.03, 0.02, subdivisions=3))
    mesh, fi = d.mesh, d.regions[0].face_indices
    origin, scale = d.regions[0].centroid, 0.05
    mom = region_moments(mesh.vertices, mesh.faces[fi], np.zeros(len(fi), np.int64),
                         origin[None], np.array([scale]))[0]
    a = fit_region(0, mesh, fi, mom, origin, scale, 0.004, 0.002)
    b = fit_region(0, mesh, fi, mom, origin, scale, 0.004, 0.002,
                   face_centroids=mesh.vertices[mesh.faces[fi]].mean(axis=1))
    for name in ('coefficients', 'center', 'rotation', 'centroid', 'curvature_range'):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.surface_type == b.surface_type == SurfaceType.ELLIPSOID
