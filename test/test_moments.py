"""Tests of exact triangle moments (decomposition.moments) against independent integrals."""

import math
import types

import numpy as np
import pytest
from quadgrasp_core.decomposition import moments
from quadgrasp_core.errors import ParameterError
import trimesh


def _exact_triangle_moment(tri, exps):
    """Integrate x^a y^b z^c over a triangle by expanding in barycentric monomials."""
    area = 0.5 * np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0]))
    poly = {(0, 0, 0): 1.0}
    for d, e in enumerate(exps):
        for _ in range(e):
            new = {}
            for key, coef in poly.items():
                for t in range(3):
                    k = list(key)
                    k[t] += 1
                    new[tuple(k)] = new.get(tuple(k), 0.0) + coef * tri[t, d]
            poly = new
    total = 0.0
    for (p, q, r), coef in poly.items():
        total += coef * 2.0 * area * math.factorial(p) * math.factorial(q) * math.factorial(r) \
            / math.factorial(p + q + r + 2)
    return total


def test_tables():
    assert moments.N_MOMENTS == 35
    assert moments.MONOMIALS.sum(axis=1).max() == 4
    assert len({tuple(e) for e in moments.MONOMIALS}) == 35
    assert moments.DUNAVANT4_WEIGHTS.sum() == pytest.approx(1.0, abs=1e-12)


def test_triangle_moments_exact_degree_4():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(9, 3))
    f = np.arange(9).reshape(3, 3)
    origin = np.array([0.3, -0.2, 0.1])
    scale = 1.7
    got = moments.face_moments(v, f, origin, scale)
    for i in range(3):
        tri = (v[f[i]] - origin) / scale
        ref = np.array([_exact_triangle_moment(tri, e) for e in moments.MONOMIALS])
        np.testing.assert_allclose(got[i], ref, rtol=1e-12, atol=1e-14)


def test_local_face_moments_are_about_each_face():
    # Far from the frame's origin (10 m, faces of 1-3 cm): each face's moments about its own
    # centroid, integrated independently by the barycentric expansion
    rng = np.random.default_rng(11)
    corners = 10.0 + 0.02 * rng.normal(size=(5, 3, 3))
    vertices = corners.reshape(-1, 3)
    faces = np.arange(15, dtype=np.int64).reshape(5, 3)
    origin, scale = np.array([0.3, -0.2, 0.1]), 0.25
    mesh = types.SimpleNamespace(vertices=vertices, faces=faces)
    got, centroids = moments.clean_local_face_moments(mesh, origin, scale)
    for f, tri in enumerate(corners):
        centre = tri.mean(axis=0)
        np.testing.assert_allclose(centroids[f], (centre - origin) / scale, rtol=1e-14)
        local = (tri - centre) / scale
        want = [_exact_triangle_moment(local, e) for e in moments.MONOMIALS]
        np.testing.assert_allclose(got[f], want, rtol=1e-10, atol=1e-14 * abs(want[0]))


def test_region_moments_sum_faces_in_own_frames():
    rng = np.random.default_rng(2)
    v = rng.normal(size=(30, 3))
    f = rng.integers(0, 30, size=(20, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    labels = np.arange(len(f)) % 3
    origins = rng.normal(size=(3, 3))
    scales = np.array([0.5, 1.0, 2.0])
    got = moments.region_moments(v, f, labels, origins, scales)
    for r in range(3):
        ref = sum(np.array([_exact_triangle_moment((v[face] - origins[r]) / scales[r], e)
                            for e in moments.MONOMIALS]) for face in f[labels == r])
        np.testing.assert_allclose(got[r], ref, rtol=1e-11, atol=1e-13)


def _pointwise_moments(vertices, faces, labels, origins, scales):
    """Sum the moments point by point, monomial by monomial (as the kernels did before)."""
    out = np.zeros((len(origins), moments.N_MOMENTS))
    for f, r in enumerate(labels):
        inv = 1.0 / scales[r]
        p = [(vertices[faces[f, i]] - origins[r]) * inv for i in range(3)]
        u, w = p[1] - p[0], p[2] - p[0]
        cross = np.array([u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                          u[0] * w[1] - u[1] * w[0]])
        area = 0.5 * math.sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2])
        for bary, wt in zip(moments.DUNAVANT4_POINTS, moments.DUNAVANT4_WEIGHTS):
            x, y, z = (bary[0] * p[0][d] + bary[1] * p[1][d] + bary[2] * p[2][d]
                       for d in range(3))
            px, py, pz = [1.0], [1.0], [wt * area]
            for _ in range(4):
                px.append(px[-1] * x)
                py.append(py[-1] * y)
                pz.append(pz[-1] * z)
            for k, (a, b, c) in enumerate(moments.MONOMIALS):
                out[r, k] += px[a] * py[b] * pz[c]
    return out


@pytest.mark.parametrize('seed', [3, 4, 5])
def test_kernels_equal_pointwise_sums_bit_for_bit(seed):
    # the vectorised accumulation keeps each moment's order of additions: the clustering's
    # merge order depends on the face moments to the last bit
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(40, 3)) * 0.05 + rng.normal(size=3)
    f = rng.integers(0, 40, size=(60, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    origin = rng.normal(size=3)
    got = moments.face_moments(v, f, origin, 0.3)
    ref = np.concatenate([_pointwise_moments(v, f[i:i + 1], [0], origin[None], [0.3])
                          for i in range(len(f))])
    assert np.array_equal(got, ref)
    labels = rng.integers(0, 4, size=len(f))
    origins = rng.normal(size=(4, 3))
    scales = rng.uniform(0.1, 2.0, size=4)
    got = moments.region_moments(v, f, labels, origins, scales)
    assert np.array_equal(got, _pointwise_moments(v, f, labels, origins, scales))


@pytest.mark.parametrize('call, words', [
    (lambda v, f: moments.face_moments(v, f + 1), 'face indices'),
    (lambda v, f: moments.face_moments(v[:, :2], f), r'shape \(n, 3\)'),
    (lambda v, f: moments.face_moments(v, f, scale=0.0), 'scale'),
    (lambda v, f: moments.face_moments(v, f, origin=(0.0, np.nan, 0.0)), 'origin'),
    (lambda v, f: moments.region_moments(v, f, [0, 2], np.zeros((2, 3)), np.ones(2)),
     'labels must lie'),
    (lambda v, f: moments.region_moments(v, f, [0], np.zeros((1, 3)), np.ones(1)),
     'one per face'),
    (lambda v, f: moments.region_moments(v, f, [0, 0], np.zeros((1, 3)), -np.ones(1)),
     'scales'),
])
def test_out_of_range_input_is_rejected_before_the_kernels(call, words):
    # the numba kernels do not check bounds: bad indices must never reach them
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    with pytest.raises(ParameterError, match=words):
        call(v, f)


def test_taubin_matrices_match_quadrature_of_p_and_gradient():
    # M = int p p^T, V = int Dp Dp^T over a triangle by the 6-point rule directly
    tri = np.array([[0.1, 0.2, 0.3], [0.9, -0.1, 0.4], [0.2, 0.8, -0.5]])
    mom = moments.face_moments(tri, np.array([[0, 1, 2]]))[0]
    big_m, big_v = moments.taubin_matrices(mom)
    area = 0.5 * np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0]))
    ref_m = np.zeros((10, 10))
    ref_v = np.zeros((10, 10))
    for bary, w in zip(moments.DUNAVANT4_POINTS, moments.DUNAVANT4_WEIGHTS):
        x, y, z = bary @ tri
        p = np.array([x * x, y * y, z * z, x * y, y * z, z * x, x, y, z, 1.0])
        dp = np.array([
            [2 * x, 0, 0, y, 0, z, 1, 0, 0, 0],
            [0, 2 * y, 0, x, z, 0, 0, 1, 0, 0],
            [0, 0, 2 * z, 0, y, x, 0, 0, 1, 0]]).T
        ref_m += w * area * np.outer(p, p)
        ref_v += w * area * dp @ dp.T
    np.testing.assert_allclose(big_m, ref_m, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(big_v, ref_v, rtol=1e-12, atol=1e-15)
    assert big_v[9].max() == 0.0


def test_sphere_surface_integrals_converge_to_closed_form():
    # int x^2 dA over a sphere of radius r is 4 pi r^4 / 3; int 1 dA = 4 pi r^2
    r = 0.7
    s = trimesh.creation.icosphere(subdivisions=6, radius=r)
    mom = moments.face_moments(s.vertices, s.faces).sum(axis=0)
    i_xx = moments.MONOMIAL_INDEX[2, 0, 0]
    i_xxyy = moments.MONOMIAL_INDEX[2, 2, 0]
    assert mom[0] == pytest.approx(4 * np.pi * r ** 2, rel=2e-4)
    assert mom[i_xx] == pytest.approx(4 * np.pi * r ** 4 / 3, rel=4e-4)
    # int x^2 y^2 dA = 4 pi r^6 / 15
    assert mom[i_xxyy] == pytest.approx(4 * np.pi * r ** 6 / 15, rel=6e-4)
