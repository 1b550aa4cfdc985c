"""Tests of Taubin and plane fitting (quadgrasp_core.decomposition.fitting)."""

import numpy as np
import pytest
from quadgrasp_core.decomposition import fitting
from quadgrasp_core.decomposition import moments
from quadgrasp_core.decomposition import shift_source, shift_unrolled, translation
import trimesh


def _moments(v, f, origin=(0.0, 0.0, 0.0), scale=1.0):
    return moments.face_moments(v, f, origin, scale).sum(axis=0)


def _scratch():
    return (np.zeros((10, 10)), np.zeros((10, 10)), np.zeros((9, 9)), np.zeros((9, 9)),
            np.zeros((9, 9)), np.zeros(9))


def test_sphere_fit_recovers_radius_and_centre():
    s = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    c = np.array([0.05, -0.02, 0.01])
    q = fitting.taubin_fit(_moments(s.vertices + c, s.faces))
    big_a, b, k = fitting.quadric_parts(q.coefficients)
    centre = -0.5 * np.linalg.solve(big_a, b)
    np.testing.assert_allclose(big_a / big_a[0, 0], np.eye(3), atol=1e-8)
    radius = np.sqrt(centre @ big_a @ centre / big_a[0, 0] - k / big_a[0, 0])
    np.testing.assert_allclose(centre, c, atol=1e-9)
    assert radius == pytest.approx(0.3, rel=5e-4)
    assert q.error < 1e-8
    assert q.rejected_plane_pairs == 0


def test_inverse_iteration_matches_lapack():
    rng = np.random.default_rng(3)
    s = trimesh.creation.icosphere(subdivisions=3)
    v = s.vertices * [1.0, 0.7, 0.4] + rng.normal(scale=0.02, size=s.vertices.shape)
    mom = _moments(v, s.faces)
    ref = fitting.taubin_fit(mom)
    x = np.zeros(9)
    a = np.zeros(10)
    lam, iterations = fitting.nb_taubin_smallest(mom, x, a, *_scratch())
    assert lam == pytest.approx(ref.error, rel=1e-6)
    cos = abs(a @ ref.coefficients) / np.linalg.norm(a) / np.linalg.norm(ref.coefficients)
    assert cos == pytest.approx(1.0, abs=1e-6)
    assert iterations <= 16


def test_plane_pair_is_rejected():
    # an L-shaped region: two faces of a box fit xz = 0 exactly, which must be rejected
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    sel = (box.face_normals[:, 0] > 0.5) | (box.face_normals[:, 2] > 0.5)
    mom = _moments(box.vertices, box.faces[sel])
    x = np.zeros(9)
    a = np.zeros(10)
    lam, _ = fitting.nb_taubin_smallest(mom, x, a, *_scratch())
    assert lam < 1e-12
    assert fitting.plane_pair_measure(a) < 1e-9
    q = fitting.taubin_fit(mom)
    assert q.rejected_plane_pairs >= 1
    assert q.error > 1e-3
    # a cylinder is not a plane pair: measure r^2 / 2^1.5 for x^2 + y^2 - r^2
    assert fitting.plane_pair_measure([1, 1, 0, 0, 0, 0, 0, 0, 0, -0.01]) == pytest.approx(
        0.01 / 2 ** 1.5, rel=1e-4)


def test_plane_fit_error_is_mean_squared_distance():
    # a planar grid lifted by a known height field: error = mean of h^2 about the mean plane
    n = 40
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            k = i * n + j
            f += [[k, k + 1, k + n + 1], [k, k + n + 1, k + n]]
    f = np.array(f)
    pf = fitting.plane_fit(_moments(v, f))
    assert pf.error == pytest.approx(0.0, abs=1e-14)
    assert abs(pf.normal[2]) == pytest.approx(1.0)
    n_out = np.zeros(3)
    p_out = np.zeros(3)
    err = fitting.nb_plane_fit(_moments(v, f), n_out, p_out)
    assert err == pytest.approx(0.0, abs=1e-14)
    # two parallel unit squares at z = +-d: plane error d^2
    d = 0.05
    v2 = np.vstack([v + [0, 0, d], v - [0, 0, d]])
    f2 = np.vstack([f, f + n * n])
    pf2 = fitting.plane_fit(_moments(v2, f2))
    assert pf2.error == pytest.approx(d * d, rel=1e-9)
    assert fitting.nb_plane_fit(_moments(v2, f2), n_out, p_out) == pytest.approx(d * d,
                                                                                 rel=1e-9)


def test_quadric_to_world_maps_surface():
    rng = np.random.default_rng(4)
    a = rng.normal(size=10)
    origin = rng.normal(size=3)
    scale = 0.37
    aw = fitting.quadric_to_world(a, origin, scale)
    pts = rng.normal(size=(20, 3))

    def f(coef, p):
        big_a, b, c = fitting.quadric_parts(coef)
        return np.einsum('ij,jk,ik->i', p, big_a, p) + p @ b + c

    ratio = f(aw, pts) / f(a, (pts - origin) / scale)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    assert np.linalg.norm(aw) == pytest.approx(1.0)


def test_unrolled_shift_is_the_generated_file_and_equals_the_table_loop_to_the_bit():
    # The checked-in kernels are what the generator writes from the current tables ...
    assert shift_source.TARGET.read_text() == shift_source.source()
    # ... and give the table loop's bits (the same sums in the same order), over moments and
    # offsets of many magnitudes, a unit scale (the clustering's merges) included.
    rng = np.random.default_rng(7)
    for trial in range(400):
        mom = rng.normal(size=35) * 10.0 ** rng.integers(-9, 3)
        g = rng.normal(size=3) * 10.0 ** rng.integers(-6, 1)
        scale = 1.0 if trial % 4 == 0 else float(np.exp(rng.normal()))
        for n_terms, kernel in ((translation.SHIFT_TERMS, shift_unrolled.nb_shift_all),
                                (translation.SHIFT_TERMS_LOW, shift_unrolled.nb_shift_low)):
            table, unrolled = np.full(35, 7.0), np.full(35, 7.0)
            translation.nb_shift_table(mom, g, scale, table, n_terms)
            kernel(mom, g, scale, unrolled)
            assert table.tobytes() == unrolled.tobytes()
            assert np.all(unrolled[10 if n_terms == translation.SHIFT_TERMS_LOW else 35:] == 7.0)


def test_shift_moments_equals_moments_in_shifted_frame():
    s = trimesh.creation.icosphere(subdivisions=2)
    v = s.vertices * [0.3, 0.2, 0.1] + [0.4, -0.1, 0.2]
    mom = _moments(v, s.faces)
    g = np.array([0.35, -0.05, 0.15])
    scale = 0.07
    out = np.zeros(35)
    translation.nb_shift_moments(mom, g, scale, out)
    ref = _moments(v, s.faces, g, scale)
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    centre = np.zeros(3)
    rms = fitting.nb_local_frame(mom, centre)
    area = moments.face_moments(v, s.faces)[:, 0]
    cent = v[s.faces].mean(axis=1)
    assert centre == pytest.approx((area[:, None] * cent).sum(0) / area.sum(), abs=1e-12)
    # RMS radius sqrt(int |x - g|^2 dA / area), integrated directly about the centroid (not
    # through the moment translation under test above)
    local = _moments(v, s.faces, centre, 1.0)
    second = sum(local[moments.MONOMIAL_INDEX[tuple(2 * np.eye(3, dtype=int)[d])]]
                 for d in range(3))
    assert rms == pytest.approx(np.sqrt(second / local[0]), rel=1e-9)
