"""Tests of mechanics.contact: e_n closed forms, analytic and mesh-based Winkler patches."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.geometry import rays
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.mechanics import contact
from quadgrasp_core.mechanics.contact import mesh as contact_mesh, mesh_kernels
from scipy.integrate import dblquad, quad
import trimesh

DEPTH = 0.002  # m, the paper's indentation
STIFFNESS = 2.5e8  # Pa/m


# ---------------------------------------------------------------------------------------------
# independent references: 2-D numerical integration of r * s / integral of s

def _ellipse_e_n_numeric(a, b):
    """Return e_n of the paraboloid stress on an ellipse by dblquad in elliptic polar coords."""
    def weight(rho, t):
        return (1.0 - rho * rho) * a * b * rho

    def moment(rho, t):
        x = a * rho * math.cos(t)
        y = b * rho * math.sin(t)
        return math.hypot(x, y) * weight(rho, t)

    opts = {'epsabs': 0.0, 'epsrel': 1e-12}
    num = dblquad(moment, 0.0, math.pi / 2.0, 0.0, 1.0, **opts)[0]
    den = dblquad(weight, 0.0, math.pi / 2.0, 0.0, 1.0, **opts)[0]
    return num / den


def _rectangle_e_n_numeric(a, b, uniform=False):
    """Return e_n of the stress 1 - x^2/a^2 (or uniform) on [-a, a] x [-b, b] by dblquad."""
    def stress(y, x):
        return 1.0 if uniform else 1.0 - (x / a) ** 2

    opts = {'epsabs': 0.0, 'epsrel': 1e-12}
    num = dblquad(lambda y, x: math.hypot(x, y) * stress(y, x), 0.0, a, 0.0, b, **opts)[0]
    den = dblquad(stress, 0.0, a, 0.0, b, **opts)[0]
    return num / den


ELLIPSES = [(1.0, 1.0), (2.0, 1.0), (1.0, 2.0), (4.0, 1.0), (8.0, 1.0), (16.0, 1.0),
            (0.011, 0.011), (0.02, 0.0025), (0.00125, 0.02)]
RECTANGLES = [(1.0, 1.0), (1.0, 2.0), (2.0, 1.0), (0.5, 3.0), (3.0, 0.2), (1.0, 16.0),
              (0.0045, 0.0175), (0.011, 0.002),
              # thin strips on both sides of the series switch at a / b = 0.05, and extremes
              (0.049, 1.0), (0.051, 1.0), (0.001, 1.0), (1.0, 0.001)]


@pytest.mark.parametrize('a, b', ELLIPSES)
def test_e_n_ellipse_exact_matches_numerical_integration(a, b):
    assert contact.e_n_ellipse_exact(a, b) == pytest.approx(_ellipse_e_n_numeric(a, b),
                                                            rel=1e-9)


@pytest.mark.parametrize('a, b', ELLIPSES)
def test_e_n_ellipse_approx_is_eq17_within_its_error(a, b):
    numeric = _ellipse_e_n_numeric(a, b)
    approx = contact.e_n_ellipse_approx(a, b)
    # Eq. 17 is an approximation: within 1.4 % of the exact value, exact for circles
    # (docs/contact_model.md).
    assert approx == pytest.approx(numeric, rel=0.014)
    if a == b:
        assert approx == pytest.approx(numeric, rel=1e-9)


def test_e_n_ellipse_approx_as_printed():
    # Eq. 17 literally: 8 / (15 pi) sqrt(4 (a - b)^2 + pi^2 a b), symmetric in a, b.
    a, b = 4.0, 0.25
    expected = 8.0 / (15.0 * math.pi) * math.sqrt(4.0 * 3.75 ** 2 + math.pi ** 2 * 1.0)
    assert contact.e_n_ellipse_approx(a, b) == pytest.approx(expected, rel=1e-14)
    assert contact.e_n_ellipse_approx(b, a) == pytest.approx(expected, rel=1e-14)
    ratios = np.linspace(1.0, 16.0, 301)
    err = np.abs(contact.e_n_ellipse_approx(ratios, 1.0) / contact.e_n_ellipse_exact(ratios, 1.0)
                 - 1.0)
    assert err.max() < 0.014
    assert 4.5 < ratios[np.argmax(err)] < 6.5  # worst near a/b = 5.5


@pytest.mark.parametrize('a, b', RECTANGLES)
def test_e_n_rectangle_matches_numerical_integration(a, b):
    assert contact.e_n_rectangle(a, b) == pytest.approx(_rectangle_e_n_numeric(a, b), rel=1e-8)


@pytest.mark.parametrize('a, b', RECTANGLES)
def test_e_n_rectangle_uniform_matches_numerical_integration(a, b):
    assert contact.e_n_rectangle_uniform(a, b) == pytest.approx(
        _rectangle_e_n_numeric(a, b, uniform=True), rel=1e-8)


def test_eq19_as_printed_is_wrong_and_corrected_form_is_not():
    # The printed Eq. 19 has 8 a^2 where 8 a^5 belongs: it disagrees with the integral.
    a, b = 0.5, 3.0
    r = math.hypot(a, b)
    printed = (a * b * (22 * a * a - 3 * b * b) * r + 8 * a ** 2 * math.log((b + r) / a)
               + b ** 3 * (20 * a * a + 3 * b * b) * math.log((a + r) / b)) / (80 * a ** 3 * b)
    numeric = _rectangle_e_n_numeric(a, b)
    assert abs(printed / numeric - 1.0) > 0.01
    assert contact.e_n_rectangle(a, b) == pytest.approx(numeric, rel=1e-8)


def test_e_n_ciocarlie_and_the_papers_claim():
    assert contact.e_n_ciocarlie(2.0, 0.5) == pytest.approx(8.0 / 15.0, rel=1e-15)
    # Circle: all models agree on 8 a / 15.
    circle = contact.e_n_ellipse_exact(0.01, 0.01)
    assert contact.e_n_ciocarlie(0.01, 0.01) == pytest.approx(circle)
    # Elongated ellipses with a b = 1 (the paper's Fig. 8): the stress-based e_n grows with a/b,
    # Ciocarlie's stays 8/15; at a/b = 16 it is 0.39 of the exact value (docs/contact_model.md).
    ratio = np.array([1.0, 4.0, 16.0, 64.0])
    a, b = np.sqrt(ratio), 1.0 / np.sqrt(ratio)
    exact = contact.e_n_ellipse_exact(a, b)
    cio = contact.e_n_ciocarlie(a, b)
    assert np.all(np.diff(exact) > 0.0)
    assert np.allclose(cio, 8.0 / 15.0)
    assert cio[2] / exact[2] == pytest.approx(0.39, abs=0.005)
    assert contact.e_n_ciocarlie_from_area(math.pi * 3.0 * 0.5) == pytest.approx(
        contact.e_n_ciocarlie(3.0, 0.5))


def test_closed_forms_are_vectorised():
    a = np.array([[1.0, 2.0], [3.0, 0.5]])
    b = np.array([0.5, 1.5])
    for fn in (contact.e_n_ellipse_exact, contact.e_n_ellipse_approx, contact.e_n_rectangle,
               contact.e_n_rectangle_uniform, contact.e_n_ciocarlie):
        out = fn(a, b)
        assert out.shape == (2, 2)
        for i in range(2):
            for j in range(2):
                assert out[i, j] == pytest.approx(fn(a[i, j], b[j]), rel=1e-15)
        assert isinstance(fn(1.0, 2.0), float)


@pytest.mark.parametrize('a, b', [(-1.0, 1.0), (0.0, 1.0), (1.0, math.nan), (math.inf, 1.0),
                                  ('x', 1.0)])
def test_closed_forms_reject_bad_semi_axes(a, b):
    for fn in (contact.e_n_ellipse_exact, contact.e_n_ellipse_approx, contact.e_n_rectangle,
               contact.e_n_rectangle_uniform, contact.e_n_ciocarlie):
        with pytest.raises(ParameterError):
            fn(a, b)


# ---------------------------------------------------------------------------------------------
# analytic patches

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def _brute_force(quad_form, in_pad, half_w, half_l, center=(0.0, 0.0), n=1500):
    """
    Integrate the Winkler stress d (1 - w^T Q w)+ over a pad by a fine midpoint grid.

    The pad is [cx - half_w, cx + half_w] x [cz - half_l, cz + half_l] in pad coordinates
    (first touch at the origin); ``in_pad(x, z)`` masks further clipping. Returns area, load
    (integral of the stress / (stiffness depth)), centroid, e_n.
    """
    cx, cz = center
    xs = cx - half_w + (np.arange(n) + 0.5) * (2 * half_w / n)
    zs = cz - half_l + (np.arange(n) + 0.5) * (2 * half_l / n)
    gx, gz = np.meshgrid(xs, zs, indexing='ij')
    cell = (2 * half_w / n) * (2 * half_l / n)
    form = quad_form[0, 0] * gx ** 2 + 2 * quad_form[0, 1] * gx * gz + quad_form[1, 1] * gz ** 2
    stress = np.clip(1.0 - form, 0.0, None) * in_pad(gx, gz)
    area = float(np.count_nonzero(stress > 0.0) * cell)
    load = float(stress.sum() * cell)
    centroid = np.array([(stress * gx).sum(), (stress * gz).sum()]) * cell / load
    torsion = float((stress * np.hypot(gx - centroid[0], gz - centroid[1])).sum() * cell)
    return area, load, centroid, torsion / load


def _everywhere(gx, gz):
    return np.ones_like(gx)


def test_analytic_sphere_patch_is_the_contact_ellipse():
    radius = 0.04
    patch = contact.analytic_patch(1 / radius, 1 / radius, X, Z, [0, -radius, 0], Y,
                                   [0, -radius, 0], X, (0.04, 0.05), DEPTH, STIFFNESS)
    a = math.sqrt(2 * radius * DEPTH)
    assert patch.shape == 'ellipse' and patch.method == 'analytic' and patch.in_contact
    assert patch.area == pytest.approx(math.pi * a * a, rel=1e-12)
    # Paraboloid pressure: force = volume = p_max * area / 2.
    assert patch.normal_force == pytest.approx(STIFFNESS * DEPTH * math.pi * a * a / 2, rel=1e-12)
    assert patch.max_pressure == pytest.approx(STIFFNESS * DEPTH)
    assert patch.e_n == pytest.approx(_ellipse_e_n_numeric(a, a), rel=1e-9)
    assert patch.e_n_ciocarlie == pytest.approx(8 / 15 * a, rel=1e-12)
    np.testing.assert_allclose(patch.centroid, [0, -radius, 0], atol=1e-15)
    np.testing.assert_allclose(patch.normal, Y)


def test_analytic_ellipsoid_patch_any_orientation():
    # Principal directions at 30 degrees to the pad axes: same ellipse, same values.
    k1, k2 = 1 / 0.01, 1 / 0.08
    th = math.radians(30)
    d1 = np.array([math.cos(th), 0, math.sin(th)])
    d2 = np.array([-math.sin(th), 0, math.cos(th)])
    patch = contact.analytic_patch(k2, k1, d2, d1, [0, 0, 0], Y, [0, 0, 0], X, (0.05, 0.05),
                                   DEPTH, STIFFNESS)  # arguments in either order
    a, b = math.sqrt(2 * 0.01 * DEPTH), math.sqrt(2 * 0.08 * DEPTH)
    assert patch.shape == 'ellipse'
    assert patch.area == pytest.approx(math.pi * a * b, rel=1e-12)
    assert patch.e_n == pytest.approx(_ellipse_e_n_numeric(a, b), rel=1e-9)
    assert patch.e_n > patch.e_n_ciocarlie


def test_analytic_clipped_ellipse_matches_brute_force():
    # A flat ellipsoid whose contact ellipse (a = 8.9 mm, b = 22.6 mm) overflows a 22 x 35 mm pad
    # placed off-centre and rotated: the closed form no longer holds.
    k1, k2 = 1 / 0.02, 1 / 0.128
    th = math.radians(20)
    d1 = np.array([math.cos(th), 0, math.sin(th)])
    d2 = np.array([-math.sin(th), 0, math.cos(th)])
    center = np.array([0.003, 0, -0.004])
    patch = contact.analytic_patch(k1, k2, d1, d2, [0, 0, 0], Y, center, X, (0.022, 0.035),
                                   DEPTH, STIFFNESS)
    assert patch.shape == 'clipped'
    # Pad coordinates: width along x, length along x cross normal = x cross y = z.
    u1 = np.array([d1 @ X, d1 @ Z])
    u2 = np.array([d2 @ X, d2 @ Z])
    form = (k1 * np.outer(u1, u1) + k2 * np.outer(u2, u2)) / (2 * DEPTH)
    area, load, centroid, e_n = _brute_force(form, _everywhere, 0.011, 0.0175,
                                             center=(0.003, -0.004))
    assert patch.area == pytest.approx(area, rel=2e-4)
    assert patch.normal_force == pytest.approx(STIFFNESS * DEPTH * load, rel=2e-5)
    np.testing.assert_allclose(patch.centroid[[0, 2]], centroid, atol=2e-6)
    assert patch.e_n == pytest.approx(e_n, rel=2e-5)
    assert patch.e_n_ciocarlie == pytest.approx(8 / 15 * math.sqrt(patch.area / math.pi))


def test_analytic_cylinder_strip_is_eq19():
    radius = 0.005
    patch = contact.analytic_patch(1 / radius, 0.0, X, Z, [0, -radius, 0], Y, [0, -radius, 0],
                                   X, (0.022, 0.035), DEPTH, STIFFNESS)
    a_c = math.sqrt(2 * radius * DEPTH)  # across the axis
    b_c = 0.0175  # along the axis: the pad's half-length
    assert patch.shape == 'strip'
    assert patch.area == pytest.approx(4 * a_c * b_c, rel=1e-12)
    assert patch.normal_force == pytest.approx(STIFFNESS * DEPTH * 8 / 3 * a_c * b_c, rel=1e-12)
    assert patch.e_n == pytest.approx(_rectangle_e_n_numeric(a_c, b_c), rel=1e-8)
    # The elongated strip resists torsion far better than its area alone says.
    assert patch.e_n > 1.5 * patch.e_n_ciocarlie


def test_analytic_strip_bounded_by_the_covered_length():
    radius = 0.005
    patch = contact.analytic_patch(1 / radius, 0.0, X, Z, [0, 0, 0], Y, [0, 0, 0], X,
                                   (0.022, 0.035), DEPTH, STIFFNESS, d2_limits=(-0.004, 0.03))
    a_c = math.sqrt(2 * radius * DEPTH)
    # Along the axis: from -4 mm (end of the cylinder) to +17.5 mm (end of the pad).
    b_c = (0.0175 + 0.004) / 2
    assert patch.shape == 'strip'
    assert patch.area == pytest.approx(4 * a_c * b_c, rel=1e-12)
    assert patch.e_n == pytest.approx(_rectangle_e_n_numeric(a_c, b_c), rel=1e-8)
    np.testing.assert_allclose(patch.centroid, [0, 0, (0.0175 - 0.004) / 2], atol=1e-15)


def test_analytic_strip_under_a_rotated_pad_matches_brute_force():
    radius = 0.008
    th = math.radians(35)
    pad_x = np.array([math.cos(th), 0, math.sin(th)])
    patch = contact.analytic_patch(1 / radius, 0.0, X, Z, [0, 0, 0], Y, [0, 0, 0], pad_x,
                                   (0.022, 0.035), DEPTH, STIFFNESS, d2_limits=(-0.01, 0.012))
    assert patch.shape == 'clipped'
    e1 = pad_x
    e2 = np.cross(pad_x, Y)
    u1 = np.array([X @ e1, X @ e2])
    u2 = np.array([Z @ e1, Z @ e2])
    form = np.outer(u1, u1) / (radius * 2 * DEPTH)

    def covered(gx, gz):
        along = gx * u2[0] + gz * u2[1]
        return ((along >= -0.01) & (along <= 0.012)).astype(float)

    area, load, centroid, e_n = _brute_force(form, covered, 0.011, 0.0175)
    assert patch.area == pytest.approx(area, rel=5e-4)
    assert patch.normal_force == pytest.approx(STIFFNESS * DEPTH * load, rel=5e-4)
    assert patch.e_n == pytest.approx(e_n, rel=5e-4)
    got = np.array([patch.centroid @ e1, patch.centroid @ e2])
    np.testing.assert_allclose(got, centroid, atol=5e-6)


def test_analytic_plane_is_the_whole_pad_at_uniform_pressure():
    patch = contact.analytic_patch(0.0, 0.0, X, Z, [0, 0, 0], Y, [0.002, 0, 0.001], X,
                                   (0.022, 0.035), DEPTH, STIFFNESS)
    assert patch.shape == 'plane'
    assert patch.area == pytest.approx(0.022 * 0.035, rel=1e-12)
    assert patch.normal_force == pytest.approx(STIFFNESS * DEPTH * 0.022 * 0.035, rel=1e-12)
    assert patch.e_n == pytest.approx(_rectangle_e_n_numeric(0.011, 0.0175, uniform=True),
                                      rel=1e-8)
    np.testing.assert_allclose(patch.centroid, [0.002, 0, 0.001], atol=1e-15)


def test_analytic_nearly_flat_curvature_is_continuous():
    # A tiny curvature uses the numerical path and must agree with the plane's closed form.
    flat = contact.analytic_patch(0.0, 0.0, X, Z, [0, 0, 0], Y, [0, 0, 0], X, (0.02, 0.03),
                                  DEPTH, STIFFNESS)
    curved = contact.analytic_patch(0.05, 0.02, X, Z, [0, 0, 0], Y, [0, 0, 0], X, (0.02, 0.03),
                                    DEPTH, STIFFNESS)
    assert curved.shape == 'clipped'
    assert curved.area == pytest.approx(flat.area, rel=1e-12)
    assert curved.e_n == pytest.approx(flat.e_n, rel=1e-3)
    assert curved.normal_force < flat.normal_force


@pytest.mark.parametrize('kwargs, message', [
    ({'k1': -10.0, 'k2': -20.0}, 'convex or flat'),
    ({'k1': 10.0, 'k2': -20.0}, 'convex or flat'),
    ({'indentation': 0.0}, 'indentation'),
    ({'stiffness': -1.0}, 'stiffness'),
    ({'pad_size': (0.02, -0.01)}, 'pad_size'),
    ({'point': [0, 0, 0.05]}, 'outside the pad'),
    ({'normal': [0, 0, 0]}, 'normal'),
    ({'pad_x': [0, 1, 0]}, 'parallel'),
    ({'k1': math.nan}, 'finite'),
    ({'d2_limits': (0.01, -0.01)}, 'd2_limits'),
])
def test_analytic_patch_rejects_bad_input(kwargs, message):
    args = {'k1': 50.0, 'k2': 20.0, 'd1': X, 'd2': Z, 'point': [0, 0, 0], 'normal': Y,
            'pad_center': [0, 0, 0], 'pad_x': X, 'pad_size': (0.02, 0.03),
            'indentation': DEPTH, 'stiffness': STIFFNESS}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=message):
        contact.analytic_patch(**args)


# ---------------------------------------------------------------------------------------------
# mesh patches


@pytest.fixture(scope='module')
def sphere():
    """Return a finely meshed sphere of radius 0.08 m (81920 faces) centred at the origin."""
    return trimesh.creation.icosphere(subdivisions=6, radius=0.08)


@pytest.fixture(scope='module')
def sphere_contact(sphere):
    return contact.MeshContact(RayScene(sphere.vertices, sphere.faces))


def _sphere_cap_reference(radius, depth):
    """Return area, load, e_n of a plane pressed ``depth`` into an exact sphere (1-D quad)."""
    r0 = math.sqrt(2 * radius * depth - depth * depth)

    def pen(r):
        return depth - (radius - math.sqrt(radius * radius - r * r))

    load = quad(lambda r: pen(r) * 2 * math.pi * r, 0, r0, epsabs=0, epsrel=1e-12)[0]
    torsion = quad(lambda r: pen(r) * 2 * math.pi * r * r, 0, r0, epsabs=0, epsrel=1e-12)[0]
    return math.pi * r0 * r0, load, torsion / load


def test_mesh_sphere_patch_matches_analytic(sphere_contact):
    radius = 0.08
    pad = (0.05, 0.05)
    # The pad starts 1 mm off the surface, slightly off-centre: first touch is found by the rays.
    mesh = sphere_contact.patch([0.0004, -radius - 0.001, -0.0007], Y, X, pad, DEPTH, STIFFNESS,
                                resolution=(32, 32))
    analytic = contact.analytic_patch(1 / radius, 1 / radius, X, Z, [0, -radius, 0], Y,
                                      [0.0004, -radius, -0.0007], X, pad, DEPTH, STIFFNESS)
    assert analytic.shape == 'ellipse'
    assert mesh.method == 'mesh' and mesh.in_contact
    assert mesh.area == pytest.approx(analytic.area, rel=0.03)
    assert mesh.e_n == pytest.approx(analytic.e_n, rel=0.03)
    assert mesh.normal_force == pytest.approx(analytic.normal_force, rel=0.03)
    np.testing.assert_allclose(mesh.centroid, [0, -radius, 0], atol=2e-4)
    # Against the exact sphere (not its paraboloid), tighter.
    area, load, e_n = _sphere_cap_reference(radius, DEPTH)
    assert mesh.area == pytest.approx(area, rel=0.005)
    assert mesh.normal_force == pytest.approx(STIFFNESS * load, rel=0.005)
    assert mesh.e_n == pytest.approx(e_n, rel=0.005)


@pytest.mark.parametrize('radius', [0.01, 0.02])
def test_mesh_small_sphere_patch_matches_the_exact_cap(radius):
    # A patch only a few cells across (a = 6.3 mm on 0.9 x 1.5 mm cells for r = 10 mm), at
    # several offsets of the first touch between samples.
    ball = trimesh.creation.icosphere(subdivisions=6, radius=radius)
    mc = contact.MeshContact(RayScene(ball.vertices, ball.faces))
    area, load, e_n = _sphere_cap_reference(radius, DEPTH)
    offsets = np.linspace(0.0, 0.001, 4)
    centres = np.column_stack([offsets, np.full(4, -radius - 0.001), 0.7 * offsets])
    for patch in mc.patches(centres, [Y] * 4, [X] * 4, (0.022, 0.035), DEPTH, STIFFNESS):
        assert patch.area == pytest.approx(area, rel=0.01)
        assert patch.normal_force == pytest.approx(STIFFNESS * load, rel=0.01)
        assert patch.e_n == pytest.approx(e_n, rel=0.01)


def test_mesh_clipped_sphere_patch_matches_analytic_clipped(sphere_contact):
    radius = 0.08
    pad = (0.022, 0.035)  # the ideal 17.9 mm contact circle overflows the 22 mm pad width
    mesh = sphere_contact.patch([0, -radius - 0.001, 0], Y, X, pad, DEPTH, STIFFNESS)
    analytic = contact.analytic_patch(1 / radius, 1 / radius, X, Z, [0, -radius, 0], Y,
                                      [0, -radius, 0], X, pad, DEPTH, STIFFNESS)
    assert analytic.shape == 'clipped'
    assert mesh.area == pytest.approx(analytic.area, rel=0.03)
    assert mesh.e_n == pytest.approx(analytic.e_n, rel=0.03)


def test_mesh_cylinder_strip_matches_analytic():
    radius = 0.05
    cyl = trimesh.creation.cylinder(radius=radius, height=0.2, sections=720)
    mc = contact.MeshContact(RayScene(cyl.vertices, cyl.faces))
    pad = (0.04, 0.03)  # wider than the strip (2 a_c = 28 mm); along the axis the pad bounds it
    mesh = mc.patch([-radius - 0.0005, 0.001, 0.002], X, Y, pad, DEPTH, STIFFNESS)
    # Pad normal +x, width along y (across the axis z), length along y cross x = -z.
    analytic = contact.analytic_patch(1 / radius, 0.0, Y, Z, [-radius, 0, 0], X,
                                      [-radius, 0.001, 0.002], Y, pad, DEPTH, STIFFNESS)
    assert analytic.shape == 'strip'
    assert mesh.area == pytest.approx(analytic.area, rel=0.03)
    assert mesh.e_n == pytest.approx(analytic.e_n, rel=0.03)
    assert mesh.normal_force == pytest.approx(analytic.normal_force, rel=0.03)


def test_mesh_box_face_and_edge():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    mc = contact.MeshContact(RayScene(box.vertices, box.faces))
    pad = (0.02, 0.03)
    inside, over_edge = mc.patches([[0, -0.06, 0], [0.045, -0.06, 0]], [Y, Y], [X, X], pad,
                                   DEPTH, STIFFNESS, resolution=(16, 24))
    assert inside.area == pytest.approx(0.02 * 0.03, rel=1e-9)
    assert inside.normal_force == pytest.approx(STIFFNESS * DEPTH * 0.02 * 0.03, rel=1e-9)
    assert inside.e_n == pytest.approx(contact.e_n_rectangle_uniform(0.01, 0.015), rel=0.01)
    np.testing.assert_allclose(inside.centroid, [0, -0.05, 0], atol=1e-9)
    # Pad from x = 0.035 to 0.055 over a face ending at x = 0.05: 15 of 20 mm in contact.
    assert over_edge.area == pytest.approx(0.015 * 0.03, rel=0.02)
    assert over_edge.e_n == pytest.approx(contact.e_n_rectangle_uniform(0.0075, 0.015),
                                          rel=0.02)
    assert over_edge.centroid[0] == pytest.approx(0.0425, abs=2e-4)


def test_mesh_patches_batch_equals_single_and_misses(sphere_contact):
    radius = 0.08
    centers = np.array([[0, -radius - 0.001, 0], [0, radius + 0.002, 0], [0.5, 0.5, 0.5]])
    normals = np.array([Y, -Y, Y])
    batch = sphere_contact.patches(centers, normals, [X, X, X], (0.02, 0.03), DEPTH, STIFFNESS)
    single = sphere_contact.patch(centers[1], normals[1], X, (0.02, 0.03), DEPTH, STIFFNESS)
    assert batch[1].area == single.area and batch[1].e_n == single.e_n
    # Both sides of the sphere give the same patch (by symmetry, up to the mesh).
    assert batch[0].area == pytest.approx(batch[1].area, rel=0.01)
    assert batch[1].centroid[1] == pytest.approx(radius, abs=1e-4)
    miss = batch[2]
    assert not miss.in_contact and miss.shape == 'none'
    assert miss.area == 0.0 and miss.normal_force == 0.0 and math.isnan(miss.e_n)


def test_mesh_patch_function_and_rigid_motion(sphere):
    rng = np.random.default_rng(7)
    rot = trimesh.transformations.random_rotation_matrix(rng.random(3))
    rot[:3, 3] = [0.3, -0.2, 0.1]
    moved = sphere.copy()
    moved.apply_transform(rot)
    center = np.array([0, -0.0815, 0.003])
    base = contact.mesh_patch(sphere, center, Y, X, (0.02, 0.03), DEPTH, STIFFNESS)
    r = rot[:3, :3]
    other = contact.mesh_patch(moved, r @ center + rot[:3, 3], r @ Y, r @ X, (0.02, 0.03),
                               DEPTH, STIFFNESS)
    assert other.area == pytest.approx(base.area, rel=1e-4)
    # Up to which facet a ray near an edge reports (float32 in embree): 1e-4.
    assert other.e_n == pytest.approx(base.e_n, rel=1e-4)
    np.testing.assert_allclose(other.centroid, r @ base.centroid + rot[:3, 3], atol=1e-7)


@pytest.mark.parametrize('vertices, faces', [
    (np.zeros((0, 3)), np.zeros((0, 3), dtype=int)),
    (np.array([[0, 0, 0], [1, 0, 0], [0, math.nan, 0]]), np.array([[0, 1, 2]])),
    (np.eye(3), np.array([[0, 1, 3]])),
    (np.eye(3), np.array([[0.0, 1.0, 2.0]])),
])
def test_mesh_contact_rejects_bad_meshes(vertices, faces):
    with pytest.raises(MeshError):
        contact.MeshContact(RayScene(vertices, faces))


def test_mesh_patches_reject_bad_parameters(sphere_contact):
    good = {'pad_centers': [[0, -0.081, 0]], 'pad_normals': [Y], 'pad_xs': [X],
            'pad_size': (0.02, 0.03), 'indentation': DEPTH, 'stiffness': STIFFNESS}
    for bad in ({'pad_centers': [[0, 0]]}, {'pad_normals': [[0, 0, 0]]},
                {'indentation': -1.0}, {'resolution': (1, 8)}, {'search_distance': 0.001},
                {'pad_xs': [[math.inf, 0, 0]]}, {'resolution': (10 ** 5, 10 ** 5)}):
        with pytest.raises(ParameterError):
            sphere_contact.patches(**{**good, **bad})


def test_mesh_patch_on_an_inclined_plane_touches_with_the_pad_edge():
    # A box face inclined 5 degrees about the pad's width axis: the pad first touches with its
    # edge, the penetration falls off linearly, and the patch ends l = d / tan(5 deg) = 22.9 mm
    # from the edge, inside the 35 mm pad.
    tilt = math.radians(5.0)
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    rot = trimesh.transformations.rotation_matrix(tilt, X)
    box.apply_transform(rot)
    width, length = 0.022, 0.035
    # Pad normal +y below the box's -y face; length along x cross y = z.
    surface_y = -0.1 / math.cos(tilt)
    mc = contact.MeshContact(RayScene(box.vertices, box.faces))
    patch = mc.patch([0, surface_y - 0.004, 0], Y, X, (width, length), DEPTH, STIFFNESS)
    # Penetration d - tan(t) s at distance s from the touching edge, over the pad's width.
    reach = DEPTH / math.tan(tilt)
    assert reach < length

    def stress(y, x):
        return max(0.0, DEPTH - math.tan(tilt) * y)

    opts = {'epsabs': 0.0, 'epsrel': 1e-10}
    load = dblquad(stress, -width / 2, width / 2, 0.0, reach, **opts)[0]
    cy = dblquad(lambda y, x: y * stress(y, x), -width / 2, width / 2, 0.0, reach, **opts)[0]
    cy /= load
    torsion = dblquad(lambda y, x: math.hypot(x, y - cy) * stress(y, x), -width / 2, width / 2,
                      0.0, reach, **opts)[0]
    assert patch.area == pytest.approx(width * reach, rel=0.01)
    assert patch.normal_force == pytest.approx(STIFFNESS * load, rel=0.01)
    assert patch.e_n == pytest.approx(torsion / load, rel=0.01)


def test_trimesh_fallback_intersector_gives_the_same_patch():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    fast = contact.MeshContact(RayScene(ball.vertices, ball.faces))
    slow = contact.MeshContact(RayScene(ball.vertices, ball.faces, use_embree=False))
    assert slow.backend == 'trimesh'
    args = ([0.001, -0.051, 0.0], Y, X, (0.02, 0.03), DEPTH, STIFFNESS)
    a = fast.patch(*args, resolution=(8, 8))
    b = slow.patch(*args, resolution=(8, 8))
    assert b.area == pytest.approx(a.area, rel=1e-6)
    assert b.e_n == pytest.approx(a.e_n, rel=1e-6)
    np.testing.assert_allclose(b.centroid, a.centroid, atol=1e-9)


def test_contact_patch_vectors_are_read_only():
    patch = contact.analytic_patch(50.0, 20.0, X, Z, [0, 0, 0], Y, [0, 0, 0], X, (0.05, 0.05),
                                   DEPTH, STIFFNESS)
    with pytest.raises(ValueError):
        patch.centroid[0] = 1.0
    assert patch.normal.shape == (3,) and patch.normal.dtype == np.float64


@pytest.mark.parametrize('d2, covered_axis', [(Z, 2), (X, 0)])
def test_analytic_d2_limits_follow_the_callers_d2(d2, covered_axis):
    # A plane clipped by d2_limits (-4 mm, +10 mm) along d2: the patch spans 14 mm along d2.
    d1 = np.cross(Y, d2)
    patch = contact.analytic_patch(0.0, 0.0, d1, d2, [0, 0, 0], Y, [0, 0, 0], X,
                                   (0.022, 0.035), DEPTH, STIFFNESS, d2_limits=(-0.004, 0.01))
    other = 0.035 if covered_axis == 0 else 0.022
    assert patch.shape == 'plane'
    assert patch.area == pytest.approx(0.014 * other, rel=1e-12)
    assert patch.centroid[covered_axis] == pytest.approx(0.003, abs=1e-15)
    # A cylinder given in swapped order (k1 = 0 along the caller's d1, the axis; k2 = 1/R): the
    # limits stay on the caller's d2, across the axis, and cut the strip at -3 mm.
    strip = contact.analytic_patch(0.0, 1 / 0.005, d2, d1, [0, 0, 0], Y, [0, 0, 0], X,
                                   (0.022, 0.035), DEPTH, STIFFNESS, d2_limits=(-0.003, 0.02))
    a_c = math.sqrt(2 * 0.005 * DEPTH)
    axis_length = 0.035 if covered_axis == 2 else 0.022
    assert strip.shape == 'clipped'
    assert strip.area == pytest.approx((0.003 + a_c) * axis_length, rel=1e-9)


def test_mesh_patches_are_deterministic(sphere_contact):
    rng = np.random.default_rng(4)
    centres = np.array([0, -0.081, 0]) + rng.normal(0, 0.002, (6, 3))
    first = sphere_contact.patches(centres, [Y] * 6, [X] * 6, (0.02, 0.03), DEPTH, STIFFNESS)
    again = sphere_contact.patches(centres, [Y] * 6, [X] * 6, (0.02, 0.03), DEPTH, STIFFNESS)
    for a, b in zip(first, again):
        assert (a.area, a.normal_force, a.e_n) == (b.area, b.normal_force, b.e_n)
        assert np.array_equal(a.centroid, b.centroid)


# ---------------------------------------------------------------------------------------------
# the patch integration kernel against the array formulation it replaced: reference
# implementation, kept here on purpose to check the numba kernel against

_REFERENCE_SUBCELLS = 4


def _reference_limited_slope(backward, forward):
    """
    Return the monotonised-central limited slope of two one-sided differences (NaN-aware).

    In smooth parts this is the central difference (second order); at a step (a surface edge)
    the smaller side wins, so the step is not smeared over the neighbouring cells. Where one side
    is missing (pad border, a ray that missed) the other side is used.
    """
    back_ok = np.isfinite(backward)
    fwd_ok = np.isfinite(forward)
    both = back_ok & fwd_ok
    with np.errstate(invalid='ignore'):
        same_sign = (np.sign(backward) == np.sign(forward)) & both
        central = 0.5 * (backward + forward)
        limited = np.sign(central) * np.minimum(
            np.abs(central), 2.0 * np.minimum(np.abs(backward), np.abs(forward)))
        limited = np.where(same_sign, limited, 0.0)
    slope = np.where(both, limited, np.where(back_ok, backward, np.where(fwd_ok, forward, 0.0)))
    return np.where(np.isfinite(slope), slope, 0.0)


def _reference_one_sided_differences(field, axis):
    """Return the backward and forward differences (per cell, NaN past the border)."""
    diff = np.diff(field, axis=axis)
    pad = [(0, 0)] * field.ndim
    pad[axis] = (1, 0)
    backward = np.pad(diff, pad, constant_values=np.nan)
    pad[axis] = (0, 1)
    forward = np.pad(diff, pad, constant_values=np.nan)
    return backward, forward


def _reference_cell_slopes(field, axis):
    """Return limited differences (per cell) of ``field (k, nx, nz)`` along ``axis``."""
    return _reference_limited_slope(*_reference_one_sided_differences(field, axis))


def _reference_cell_curvatures(field, axis):
    """
    Return second differences (per cell) of ``field (k, nx, nz)`` along ``axis`` where smooth.

    Used only where both one-sided differences exist, have the same sign and differ by less
    than a factor of four (a smooth slope); zero elsewhere (pad border, misses, steps at
    surface edges, extrema).
    """
    backward, forward = _reference_one_sided_differences(field, axis)
    with np.errstate(invalid='ignore'):
        small = np.minimum(np.abs(backward), np.abs(forward))
        large = np.maximum(np.abs(backward), np.abs(forward))
        smooth = (np.sign(backward) == np.sign(forward)) & (4.0 * small >= large)
        curvature = np.where(smooth, forward - backward, 0.0)
    return np.where(np.isfinite(curvature), curvature, 0.0)


def _reference_box_positive_part(value, half_x, half_z):
    """
    Return the cell fraction where a linear field is positive, and the mean of its positive part.

    The field over a cell is ``value + X + Z`` with X, Z uniform on ``[-half_x, half_x]`` and
    ``[-half_z, half_z]`` (half the change across the cell along each side). Cells entirely
    above zero get (1, value), cells entirely below (0, 0); for the cells the zero line crosses
    the result is exact for a linear field: the mixed second difference of ``max(0, t)^2 / 2``
    and ``max(0, t)^3 / 6`` over the cell's corners.
    """
    value = np.asarray(value, dtype=np.float64)
    half_x = np.broadcast_to(half_x, value.shape)
    half_z = np.broadcast_to(half_z, value.shape)
    spread = half_x + half_z
    frac = (value - spread >= 0.0).astype(np.float64)
    mean = np.where(frac > 0.0, value, 0.0)
    cross = (value - spread < 0.0) & (value + spread > 0.0)
    if not np.any(cross):
        return frac, mean
    v = value[cross]
    scale = np.abs(v) + spread[cross]
    hx = np.maximum(half_x[cross], 1e-4 * scale)
    hz = np.maximum(half_z[cross], 1e-4 * scale)
    f2 = np.zeros_like(v)
    f3 = np.zeros_like(v)
    for sign, shift in ((1.0, hx + hz), (-1.0, hx - hz), (-1.0, hz - hx), (1.0, -hx - hz)):
        t = np.maximum(v + shift, 0.0)
        t2 = t * t
        f2 += sign * t2
        f3 += sign * (t2 * t)
    norm = 4.0 * hx * hz
    frac[cross] = np.clip(f2 / (2.0 * norm), 0.0, 1.0)
    mean[cross] = np.maximum(f3 / (6.0 * norm), 0.0)
    return frac, mean


def _reference_curvature_correction(field, frac):
    """
    Return the second-order correction of the cell means of a fully penetrated field.

    The mean of a quadratic over a cell exceeds its centre value by (f_xx h_x^2 + f_zz h_z^2) / 24,
    i.e. a twenty-fourth of the second differences. Applied along an axis only where the cell and
    both neighbours along it are fully in contact, so steps at surface edges are left alone.
    """
    full = frac >= 1.0
    correction = np.zeros_like(frac)
    for axis in (frac.ndim - 2, frac.ndim - 1):
        lo = [slice(None)] * frac.ndim
        mid = [slice(None)] * frac.ndim
        hi = [slice(None)] * frac.ndim
        lo[axis] = slice(0, -2)
        mid[axis] = slice(1, -1)
        hi[axis] = slice(2, None)
        lo, mid, hi = tuple(lo), tuple(mid), tuple(hi)
        ok = full[lo] & full[mid] & full[hi]
        second = field[lo] - 2.0 * field[mid] + field[hi]
        correction[mid] += np.where(ok, second / 24.0, 0.0)
    return correction


def _reference_refined_minima(gap):
    """
    Return the smallest gap of each pad, refined between samples.

    The first touch of a curved surface usually falls between sample centres, where the sampled
    minimum overestimates it by up to ``k h^2 / 4``. A quadratic through the 3 x 3 samples around
    the smallest one gives the minimum between them (kept within that sample's cell). At the pad
    border the gap is extrapolated linearly to the pad's edge (a pad tilted against the surface
    first touches with its edge). Next to a miss, or where the quadratic is not convex, the
    sampled minimum is used.

    Parameters
    ----------
    gap : (k, nx, nz) float64, metres
        Sampled gaps of ``k`` pads (inf: no surface).

    Returns
    -------
    (k,) float64, metres
        Refined smallest gap per pad (0.0 for a pad without any hit).

    """
    k, nx, nz = gap.shape
    flat = np.where(np.isfinite(gap), gap, np.inf)
    i, j = np.unravel_index(np.argmin(flat.reshape(k, -1), axis=1), (nx, nz))
    rows = np.arange(k)
    g0 = flat[rows, i, j]
    padded = np.pad(flat, ((0, 0), (1, 1), (1, 1)), constant_values=np.inf)
    offsets = np.arange(3)
    nb = padded[rows[:, None, None], i[:, None, None] + offsets[None, :, None],
                j[:, None, None] + offsets[None, None, :]]  # (k, 3, 3), centre nb[:, 1, 1]
    value = g0.copy()
    # Border samples: extrapolate half a cell outwards along each border axis.
    with np.errstate(invalid='ignore'):
        for at_border, inner in ((i == 0, nb[:, 2, 1]), (i == nx - 1, nb[:, 0, 1]),
                                 (j == 0, nb[:, 1, 2]), (j == nz - 1, nb[:, 1, 0])):
            rise = inner - g0
            value -= np.where(at_border & np.isfinite(rise) & (rise > 0.0), 0.5 * rise, 0.0)
    # Interior samples: the vertex of the quadratic through the 3 x 3 neighbourhood.
    interior = (i > 0) & (i < nx - 1) & (j > 0) & (j < nz - 1)
    interior &= np.all(np.isfinite(nb.reshape(k, -1)), axis=1)
    if np.any(interior):
        q = nb[interior]
        c = g0[interior]
        gx = 0.5 * (q[:, 2, 1] - q[:, 0, 1])
        gz = 0.5 * (q[:, 1, 2] - q[:, 1, 0])
        hxx = q[:, 2, 1] - 2.0 * c + q[:, 0, 1]
        hzz = q[:, 1, 2] - 2.0 * c + q[:, 1, 0]
        hxz = 0.25 * (q[:, 2, 2] - q[:, 2, 0] - q[:, 0, 2] + q[:, 0, 0])
        det = hxx * hzz - hxz * hxz
        convex = (hxx > 0.0) & (det > 0.0)
        safe = np.where(convex, det, 1.0)
        step_x = np.clip(-(hzz * gx - hxz * gz) / safe, -0.5, 0.5)
        step_z = np.clip(-(hxx * gz - hxz * gx) / safe, -0.5, 0.5)
        vertex = (c + gx * step_x + gz * step_z
                  + 0.5 * (hxx * step_x ** 2 + 2.0 * hxz * step_x * step_z + hzz * step_z ** 2))
        value[interior] = np.where(convex, np.minimum(c, vertex), c)
    return np.where(np.isfinite(value), value, 0.0)


def _reference_no_contact(normal):
    """Return the patch of a pad that touches nothing."""
    nan3 = np.full(3, np.nan)
    return contact.ContactPatch(area=0.0, normal_force=0.0, e_n=math.nan,
                                e_n_ciocarlie=math.nan, centroid=nan3, normal=normal,
                                max_pressure=0.0, method='mesh', shape='none',
                                in_contact=False)


def _reference_integrate_pads(gap, gx, gz, hx, hz, depth, stiffness, centers, normals, e1, e2):
    """
    Integrate sampled gaps of ``k`` pads into a list of ContactPatch (reference implementation).

    Reference implementation: the numpy array formulation that the numba kernel of
    ``contact.mesh._integrate_pads`` replaced, kept on purpose to check the kernel against
    (same arguments as ``_integrate_pads``; whole-array operations instead of a loop per cell).
    """
    k = len(gap)
    hit = np.isfinite(gap)
    touch = _reference_refined_minima(gap)
    field = np.where(hit, depth - (gap - touch[:, None, None]), np.nan)
    slope_x = _reference_cell_slopes(field, 1)
    slope_z = _reference_cell_slopes(field, 2)
    value = np.where(hit, field, -1.0)
    frac, mean = _reference_box_positive_part(value, 0.5 * np.abs(slope_x), 0.5 * np.abs(slope_z))
    frac = np.where(hit, frac, 0.0)
    mean = np.where(hit, mean, 0.0)
    mean = mean + _reference_curvature_correction(field, frac)
    cell = hx * hz
    # Cells the patch boundary crosses: split into sub-cells of the field's quadratic model
    # (slope plus smooth second differences), so that their area and load follow the curved
    # boundary and their load sits where the penetration is, not at the cell centre.
    edge = hit & (frac > 0.0) & (frac < 1.0)
    inner = ~edge & (mean > 0.0)
    sub = (np.arange(_REFERENCE_SUBCELLS) + 0.5) / _REFERENCE_SUBCELLS - 0.5
    ox, oz = (o.ravel() for o in np.meshgrid(sub, sub, indexing='ij'))
    pad_of = np.broadcast_to(np.arange(k)[:, None, None], gap.shape)
    gxk = np.broadcast_to(gx, gap.shape)
    gzk = np.broadcast_to(gz, gap.shape)
    sx_e = slope_x[edge][:, None]
    sz_e = slope_z[edge][:, None]
    cxx = _reference_cell_curvatures(field, 1)[edge][:, None]
    czz = _reference_cell_curvatures(field, 2)[edge][:, None]
    f_sub = (value[edge][:, None] + sx_e * ox[None] + sz_e * oz[None]
             + 0.5 * (cxx * ox[None] ** 2 + czz * oz[None] ** 2))
    frac_sub, m_sub = _reference_box_positive_part(
        f_sub, 0.5 * np.abs(sx_e + cxx * ox[None]) / _REFERENCE_SUBCELLS,
        0.5 * np.abs(sz_e + czz * oz[None]) / _REFERENCE_SUBCELLS)
    n_sub = len(ox)
    frac[edge] = frac_sub.mean(axis=1)
    area = frac.reshape(k, -1).sum(axis=1) * cell
    load = np.concatenate([mean[inner], (m_sub / n_sub).ravel()]) * cell
    px = np.concatenate([gxk[inner], (gxk[edge][:, None] + hx * ox[None]).ravel()])
    pz = np.concatenate([gzk[inner], (gzk[edge][:, None] + hz * oz[None]).ravel()])
    owner = np.concatenate([pad_of[inner], np.repeat(pad_of[edge], n_sub)])
    total = np.bincount(owner, load, minlength=k)
    with np.errstate(invalid='ignore', divide='ignore'):
        cx = np.bincount(owner, load * px, minlength=k) / total
        cz = np.bincount(owner, load * pz, minlength=k) / total
    torsion = np.bincount(owner, load * np.hypot(px - cx[owner], pz - cz[owner]), minlength=k)
    result = []
    for i in range(k):
        if not (np.any(hit[i]) and total[i] > 0.0 and area[i] > 0.0):
            result.append(_reference_no_contact(normals[i]))
            continue
        centroid = centers[i] + touch[i] * normals[i] + cx[i] * e1[i] + cz[i] * e2[i]
        result.append(contact.ContactPatch(
            area=float(area[i]), normal_force=float(total[i] * stiffness),
            e_n=float(torsion[i] / total[i]),
            e_n_ciocarlie=float(8.0 / 15.0 * math.sqrt(area[i] / math.pi)), centroid=centroid,
            normal=normals[i].copy(), max_pressure=float(stiffness * depth), method='mesh',
            shape='mesh', in_contact=True))
    return result


def _gap_fields(rng, k, nx, nz, hx, hz):
    """Return (k, nx, nz) random gap fields: quadrics, tilts, steps and misses, metres."""
    x = (np.arange(nx) + 0.5 - nx / 2.0) * hx
    z = (np.arange(nz) + 0.5 - nz / 2.0) * hz
    gx, gz = np.meshgrid(x, z, indexing='ij')
    gaps = np.empty((k, nx, nz))
    for i in range(k):
        curvature = rng.choice([0.0, 1.0, 10.0, 60.0]) * rng.uniform(-0.3, 1.0, 3)
        slope = rng.choice([0.0, 0.02, 0.2]) * rng.normal(size=2)
        gap = (rng.uniform(-0.003, 0.004) + slope[0] * gx + slope[1] * gz
               + 0.5 * (curvature[0] * gx ** 2 + 2.0 * curvature[1] * gx * gz
                        + curvature[2] * gz ** 2))
        if rng.uniform() < 0.4:
            # A step (a surface edge across the pad).
            side = rng.normal(size=2) @ np.array([gx.ravel(), gz.ravel()])
            gap = gap + rng.uniform(-0.003, 0.003) * (side.reshape(nx, nz) > 0.0)
        if rng.uniform() < 0.4:
            # Misses: the surface ends inside the pad, or scattered rays that find nothing.
            if rng.uniform() < 0.5:
                gap = np.where(gx + rng.uniform(-0.5, 0.5) * hx * nx > 0.0, gap, np.inf)
            else:
                gap = np.where(rng.uniform(size=gap.shape) < 0.15, np.inf, gap)
        if rng.uniform() < 0.05:
            gap = np.full_like(gap, np.inf)
        gaps[i] = gap
    return gaps, gx, gz


@pytest.mark.parametrize('nx, nz', [(12, 12), (24, 24), (2, 3), (5, 17)])
def test_mesh_patch_kernel_matches_the_array_formulation(nx, nz):
    rng = np.random.default_rng(1000 * nx + nz)
    k = 120
    width, length = 0.022, 0.035
    hx, hz = width / nx, length / nz
    gap, gx, gz = _gap_fields(rng, k, nx, nz, hx, hz)
    centres = rng.normal(size=(k, 3)) * 0.05
    normals = rng.normal(size=(k, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    e1 = np.cross(normals, rng.normal(size=(k, 3)))
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(e1, normals)
    got = contact_mesh._integrate_pads(gap, gx, gz, hx, hz, DEPTH, STIFFNESS, centres, normals,
                                       e1, e2)
    expected = _reference_integrate_pads(gap, gx, gz, hx, hz, DEPTH, STIFFNESS, centres,
                                         normals, e1, e2)
    assert isinstance(got, contact.PatchArrays) and len(got) == k
    assert got.in_contact.tolist() == [p.in_contact for p in expected]
    # The fields are mixed: full contact, boundary cells, steps, misses and no contact.
    assert 0 < np.sum(got.in_contact) < k
    for name in ('area', 'normal_force', 'e_n', 'e_n_ciocarlie', 'max_pressure'):
        np.testing.assert_allclose(getattr(got, name), [getattr(p, name) for p in expected],
                                   rtol=1e-12, atol=0.0, err_msg=name)
    for name in ('centroid', 'normal'):
        np.testing.assert_allclose(getattr(got, name), [getattr(p, name) for p in expected],
                                   rtol=1e-12, atol=1e-15, err_msg=name)
    # The list form carries the same values.
    for a, b in zip(got.patches(), expected):
        assert (a.shape, a.method, a.in_contact) == (b.shape, b.method, b.in_contact)
        assert a.area == pytest.approx(b.area, rel=1e-12, abs=0.0)


def test_pairwise_sum_kernel_sums_in_numpys_order():
    rng = np.random.default_rng(11)
    for n in [0, 1, 7, 8, 9, 127, 128, 129, 144, 576, 1000, 4099, 1 << 16]:
        values = rng.normal(size=n + 5) * rng.uniform(0.0, 1e3, n + 5)
        # numpy's pairwise summation is a fixed order: the kernel reproduces it exactly.
        assert mesh_kernels._nb_pairwise_sum(values, 5, n) == values[5:].sum()
        assert mesh_kernels._nb_pairwise_sum(values, 0, n) == values[:n].sum()


def test_patch_arrays_equal_the_patch_list(sphere_contact):
    rng = np.random.default_rng(12)
    centres = np.array([0.0, -0.081, 0.0]) + rng.normal(0.0, 0.004, (9, 3))
    centres[4] = [0.0, -0.2, 0.0]   # touches nothing
    arrays = sphere_contact.patch_arrays(centres, [Y] * 9, [X] * 9, (0.02, 0.03), DEPTH,
                                         STIFFNESS)
    listed = sphere_contact.patches(centres, [Y] * 9, [X] * 9, (0.02, 0.03), DEPTH, STIFFNESS)
    assert arrays.in_contact.tolist() == [p.in_contact for p in listed] == [True] * 4 + [
        False] + [True] * 4
    for name in ('area', 'normal_force', 'e_n', 'e_n_ciocarlie', 'max_pressure'):
        np.testing.assert_array_equal(getattr(arrays, name), [getattr(p, name) for p in listed])
    np.testing.assert_array_equal(arrays.centroid, [p.centroid for p in listed])
    np.testing.assert_array_equal(arrays.normal, [p.normal for p in listed])
    empty = sphere_contact.patch_arrays(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                                        (0.02, 0.03), DEPTH, STIFFNESS)
    assert len(empty) == 0 and empty.centroid.shape == (0, 3)


def test_surface_distances_kernel_matches_the_array_formulation(sphere):
    scene = RayScene(sphere.vertices, sphere.faces)
    rng = np.random.default_rng(13)
    origins = rng.normal(size=(5000, 3)) * 0.1
    directions = rng.normal(size=(5000, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    faces = rng.integers(-1, len(sphere.faces), 5000)
    faces[:10] = -1
    got = rays._nb_plane_distances(
        faces, origins, directions, scene._plane_points, scene._plane_normals)
    # The reference: the plane of each hit face, by einsum, behind-origin planes missed.
    hit = faces >= 0
    n = sphere.face_normals[faces[hit]]
    t = (np.einsum('ij,ij->i', sphere.triangles[faces[hit], 0] - origins[hit], n)
         / np.einsum('ij,ij->i', directions[hit], n))
    expected = np.full(5000, np.inf)
    expected[hit] = np.where(t >= 0.0, t, np.inf)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=0.0)
    assert 1000 < np.sum(np.isfinite(got)) < 4000
    # Through the scene: rays from outside at the centre hit the sphere 0.08 m in.
    outside = np.array([[0.2, 0.0, 0.0], [0.0, -0.3, 0.0], [0.2, 0.5, 0.0]])
    inward = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(scene.surface_distances(outside, inward)[:2], [0.12, 0.22],
                               atol=1e-4)
    assert scene.surface_distances(outside, inward)[2] == np.inf


def test_pad_rays_kernel_matches_the_broadcast_formulation():
    rng = np.random.default_rng(14)
    k, nx, nz = 7, 5, 9
    centres, normals, e1, e2 = rng.normal(size=(4, k, 3))
    gx, gz = rng.normal(size=(2, nx, nz))
    origins, directions = mesh_kernels.nb_pad_rays(centres, normals, e1, e2, gx, gz, 0.01)
    plane = (centres[:, None, None, :] + gx[None, :, :, None] * e1[:, None, None, :]
             + gz[None, :, :, None] * e2[:, None, None, :])
    np.testing.assert_allclose(origins, (plane - 0.01 * normals[:, None, None, :]).reshape(-1, 3),
                               rtol=1e-15, atol=1e-16)
    np.testing.assert_array_equal(directions, np.repeat(normals, nx * nz, axis=0))


def test_usable_pairs_needs_both_pads_in_contact_with_area_and_a_positive_e_n():
    from quadgrasp_core.mechanics.contact.patches import e_n_field, usable_pairs
    good = ([True, True], [1e-4, 2e-4], [0.003, 0.004])
    cases = [good,
             ([True, False], [1e-4, 2e-4], [0.003, 0.004]),
             ([True, True], [1e-4, 0.0], [0.003, 0.004]),
             ([True, True], [math.nan, 2e-4], [0.003, 0.004]),
             ([True, True], [1e-4, 2e-4], [0.003, math.nan]),
             ([True, True], [1e-4, 2e-4], [0.0, 0.004]),
             ([True, True], [1e-4, 2e-4], [math.inf, 0.004])]
    in_contact, area, e_n = (np.array([case[i] for case in cases]) for i in range(3))
    assert usable_pairs(in_contact, area, e_n).tolist() == [True] + [False] * 6
    assert (e_n_field('stress'), e_n_field('ciocarlie')) == ('e_n', 'e_n_ciocarlie')
