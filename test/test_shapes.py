"""Tests of the procedural objects in quadgrasp_core.presentation.shapes against closed forms."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.presentation import shapes
from scipy import integrate, special
import trimesh


def _mesh(vertices, faces):
    return trimesh.Trimesh(vertices, faces, process=False)


def _signed_volume(vertices, faces):
    """Return the divergence-theorem volume, computed independently of trimesh."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum('ij,ij->i', a, np.cross(b, c)).sum() / 6.0)


def _polygon_factor(n):
    """Return the area of the inscribed regular n-gon divided by the circle's area."""
    return n / (2.0 * math.pi) * math.sin(2.0 * math.pi / n)


@pytest.mark.parametrize('name', shapes.BUILTIN_OBJECTS)
def test_builtin_objects_are_closed_outward_and_deterministic(name):
    vertices, faces = shapes.builtin_object(name)
    assert vertices.dtype == np.float64 and vertices.ndim == 2 and vertices.shape[1] == 3
    assert faces.dtype == np.int64 and faces.ndim == 2 and faces.shape[1] == 3
    assert 1000 <= len(faces) <= 10000
    assert faces.min() == 0 and faces.max() == len(vertices) - 1
    mesh = _mesh(vertices, faces)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert len(mesh.split(only_watertight=False)) == 1
    genus_one = name in ('mug', 'torus')
    assert mesh.euler_number == (0 if genus_one else 2)
    assert _signed_volume(vertices, faces) > 0.0
    # Outward, locally: just outside each sampled face is outside the solid, just inside is in.
    # Faces of a union's crease (duck's neck, mug's handle joints) have the other part's surface
    # within the offset, so a few of those may be counted inside.
    rng = np.random.default_rng(7)
    pick = rng.choice(len(faces), size=400, replace=False)
    centres = mesh.triangles_center[pick]
    normals = mesh.face_normals[pick]
    allowed = 8 if name in ('duck', 'mug') else 0
    assert mesh.contains(centres + 2e-4 * normals).sum() <= allowed
    assert mesh.contains(centres - 2e-4 * normals).all()
    again_v, again_f = shapes.builtin_object(name)
    assert np.array_equal(again_v, vertices) and np.array_equal(again_f, faces)


def test_builtin_objects_stand_on_the_ground():
    for name in shapes.BUILTIN_OBJECTS[:6]:
        vertices, _ = shapes.builtin_object(name)
        assert vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12), name
        # Centred on the z axis (the mug's handle and the duck's head are on +x only).
        assert vertices[:, 1].min() == pytest.approx(-vertices[:, 1].max(), abs=1e-9), name


def test_sphere_vertices_volume_and_area():
    r = 0.037
    vertices, faces = shapes.sphere(r, subdivisions=4)
    assert np.allclose(np.linalg.norm(vertices, axis=1), r, rtol=0, atol=1e-15)
    volume = _signed_volume(vertices, faces)
    assert volume == pytest.approx(4.0 / 3.0 * math.pi * r ** 3, rel=3e-3)
    assert volume < 4.0 / 3.0 * math.pi * r ** 3  # inscribed polyhedron
    assert _mesh(vertices, faces).area == pytest.approx(4.0 * math.pi * r ** 2, rel=3e-3)


def test_ellipsoid_volume_and_area_against_legendre_form():
    a, b, c = 0.05, 0.035, 0.02
    vertices, faces = shapes.ellipsoid(a, b, c, subdivisions=4)
    assert np.allclose((vertices ** 2 / np.array([a, b, c]) ** 2).sum(axis=1), 1.0, atol=1e-12)
    assert _signed_volume(vertices, faces) == pytest.approx(4.0 / 3.0 * math.pi * a * b * c,
                                                            rel=4e-3)
    # Surface area with incomplete elliptic integrals (a >= b >= c).
    phi = math.acos(c / a)
    m = a ** 2 * (b ** 2 - c ** 2) / (b ** 2 * (a ** 2 - c ** 2))
    area = 2 * math.pi * c ** 2 + 2 * math.pi * a * b / math.sin(phi) * (
        special.ellipeinc(phi, m) * math.sin(phi) ** 2
        + special.ellipkinc(phi, m) * math.cos(phi) ** 2)
    assert _mesh(vertices, faces).area == pytest.approx(area, rel=4e-3)


def test_elliptic_cylinder_is_an_exact_polygonal_prism():
    a, b, length, n = 0.03, 0.018, 0.09, 40
    vertices, faces = shapes.elliptic_cylinder(a, b, length, segments=n)
    side = np.abs(vertices[:, 2]) < length / 2 - 1e-12
    assert np.allclose((vertices[side, 0] / a) ** 2 + (vertices[side, 1] / b) ** 2, 1.0)
    assert vertices[:, 2].min() == pytest.approx(-length / 2)
    assert vertices[:, 2].max() == pytest.approx(length / 2)
    # Inscribed n-gon of an ellipse: area (n / 2) a b sin(2 pi / n), exactly.
    polygon_area = n / 2 * a * b * math.sin(2 * math.pi / n)
    assert _signed_volume(vertices, faces) == pytest.approx(polygon_area * length, rel=1e-12)
    smooth = math.pi * a * b * length
    assert _signed_volume(vertices, faces) == pytest.approx(smooth, rel=5e-3)
    perimeter = 4 * a * special.ellipe(1 - (b / a) ** 2)
    area = _mesh(vertices, faces).area
    assert area == pytest.approx(2 * math.pi * a * b + perimeter * length, rel=5e-3)


def test_can_volume_and_area():
    r, h, n = 0.033, 0.115, 48
    vertices, faces = shapes.can(r, h, segments=n)
    volume = _signed_volume(vertices, faces)
    assert volume == pytest.approx(math.pi * r * r * h * _polygon_factor(n), rel=1e-12)
    assert _mesh(vertices, faces).area == pytest.approx(2 * math.pi * r * (r + h), rel=5e-3)


def test_box_is_exact():
    size = (0.05, 0.07, 0.11)
    vertices, faces = shapes.box(size, resolution=11)
    mesh = _mesh(vertices, faces)
    assert _signed_volume(vertices, faces) == pytest.approx(np.prod(size), rel=1e-12)
    assert mesh.area == pytest.approx(2 * (0.05 * 0.07 + 0.07 * 0.11 + 0.11 * 0.05), rel=1e-12)
    assert np.allclose(np.abs(mesh.face_normals).max(axis=1), 1.0)
    assert np.allclose(mesh.bounds, [[-0.025, -0.035, 0.0], [0.025, 0.035, 0.11]])


def test_capsule_volume_and_area():
    r, length = 0.02, 0.07
    vertices, faces = shapes.capsule(r, length, segments=64)
    assert np.allclose(np.ptp(vertices, axis=0), [2 * r, 2 * r, length + 2 * r], atol=1e-12)
    volume = math.pi * r * r * length + 4.0 / 3.0 * math.pi * r ** 3
    assert _signed_volume(vertices, faces) == pytest.approx(volume, rel=5e-3)
    area = 2 * math.pi * r * length + 4 * math.pi * r * r
    assert _mesh(vertices, faces).area == pytest.approx(area, rel=5e-3)


def test_torus_vertices_volume_and_area():
    big, small = 0.04, 0.01
    vertices, faces = shapes.torus(big, small, segments=64, tube_segments=32)
    rho = np.hypot(vertices[:, 0], vertices[:, 1])
    assert np.allclose((rho - big) ** 2 + vertices[:, 2] ** 2, small ** 2, rtol=0, atol=1e-15)
    assert _signed_volume(vertices, faces) == pytest.approx(2 * math.pi ** 2 * big * small ** 2,
                                                            rel=1e-2)
    assert _mesh(vertices, faces).area == pytest.approx(4 * math.pi ** 2 * big * small, rel=1e-2)


def test_plane_patch_is_flat_and_faces_up():
    vertices, faces = shapes.plane_patch(0.1, 0.06, resolution=10)
    mesh = _mesh(vertices, faces)
    assert mesh.area == pytest.approx(0.006, rel=1e-12)
    assert np.allclose(mesh.face_normals, [0.0, 0.0, 1.0])
    assert not mesh.is_watertight


def _revolved_volume(rx, ry, z0, z1):
    return integrate.quad(lambda z: math.pi * rx(z) * ry(z), z0, z1, limit=200)[0]


def _bottle_section(body_a, body_b, body_h, shoulder_h, neck_r, neck_h, fillet):
    """Return rx(z), ry(z), top of the smooth bottle profile, written out independently."""
    def offset(z):
        if z < fillet:
            return fillet - math.sqrt(max(0.0, fillet ** 2 - (fillet - z) ** 2))
        return 0.0

    def section(z, body):
        if z <= body_h:
            return body - offset(z)
        if z <= body_h + shoulder_h:
            s = (z - body_h) / shoulder_h
            return body + (neck_r - body) * (3 * s * s - 2 * s ** 3)
        return neck_r

    return (lambda z: section(z, body_a)), (lambda z: section(z, body_b)), (
        body_h + shoulder_h + neck_h)


@pytest.mark.parametrize('name', ['bottle', 'elliptic_bottle'])
def test_bottle_volumes_against_integrated_profile(name):
    if name == 'bottle':
        args = (0.033, 0.033, 0.13, 0.04, 0.013, 0.025, 0.005)
        vertices, faces = shapes.bottle()
    else:
        args = (0.04, 0.022, 0.12, 0.035, 0.012, 0.022, 0.004)
        vertices, faces = shapes.elliptic_bottle()
    rx, ry, top = _bottle_section(*args)
    assert vertices[:, 2].max() == pytest.approx(top)
    assert vertices[:, 0].max() == pytest.approx(args[0])
    assert vertices[:, 1].max() == pytest.approx(args[1], rel=1e-2)
    expected = _revolved_volume(rx, ry, 0.0, top) * _polygon_factor(shapes.DEFAULT_SEGMENTS)
    assert _signed_volume(vertices, faces) == pytest.approx(expected, rel=2e-3)


def test_mug_volume_and_handle():
    r, h, wall, base, rh, th = 0.04, 0.095, 0.005, 0.008, 0.025, 0.0055
    vertices, faces = shapes.mug()
    assert vertices[:, 0].max() == pytest.approx(r + rh + th, rel=1e-3)
    assert vertices[:, 0].min() == pytest.approx(-r, rel=1e-9)
    # Cup by integration of the wall's cross-section (fillets of 4 mm outside, 3 mm inside,
    # rim a half disc), plus the handle outside the wall: a half torus and two stubs.
    ri, fo, fi = r - wall, 0.004, 0.003
    # A fillet removes (outside) or adds (inside) the corner square minus a quarter disc, whose
    # centroid lies (10 - 3 pi) / (12 - 3 pi) of the fillet radius from the corner (Pappus).
    spandrel = 1 - math.pi / 4
    offset = (10 - 3 * math.pi) / (12 - 3 * math.pi)
    cup = (math.pi * r * r * (h - wall / 2)
           - spandrel * fo * fo * 2 * math.pi * (r - offset * fo)
           + math.pi * (wall / 2) ** 2 / 2 * 2 * math.pi * (r - wall / 2)
           - math.pi * ri * ri * (h - wall / 2 - base)
           + spandrel * fi * fi * 2 * math.pi * (ri - offset * fi))
    handle = math.pi * th * th * _polygon_factor(shapes.DEFAULT_SEGMENTS // 3) * math.pi * rh
    expected = cup * _polygon_factor(shapes.DEFAULT_SEGMENTS) + handle
    assert _signed_volume(vertices, faces) == pytest.approx(expected, rel=1e-2)


def test_duck_volume_against_monte_carlo_union_of_ellipsoids():
    parts = [((0.0, 0.0, 0.026), (0.046, 0.033, 0.026)),
             ((0.024, 0.0, 0.064), (0.019, 0.018, 0.018)),
             ((0.046, 0.0, 0.061), (0.012, 0.009, 0.004))]
    vertices, faces = shapes.duck()
    low, high = np.array([-0.05, -0.035, 0.0]), np.array([0.06, 0.035, 0.085])
    rng = np.random.default_rng(11)
    points = low + (high - low) * rng.random((400000, 3))
    inside = np.zeros(len(points), dtype=bool)
    for centre, axes in parts:
        inside |= (((points - centre) / axes) ** 2).sum(axis=1) <= 1.0
    estimate = inside.mean() * np.prod(high - low)
    # Standard error of the estimate is about 0.25 %; the faceting loses about 0.3 %.
    assert _signed_volume(vertices, faces) == pytest.approx(estimate, rel=1.5e-2)
    assert np.allclose(vertices.min(axis=0), [-0.046, -0.033, 0.0], atol=5e-4)
    assert np.allclose(vertices.max(axis=0), [0.058, 0.033, 0.082], atol=5e-4)


@pytest.mark.parametrize('call', [
    lambda: shapes.sphere(-1.0),
    lambda: shapes.sphere(float('nan')),
    lambda: shapes.ellipsoid(0.1, 0.0, 0.1),
    lambda: shapes.sphere(0.1, subdivisions=9),
    lambda: shapes.can(0.03, 0.1, segments=2),
    lambda: shapes.torus(0.01, 0.02),
    lambda: shapes.box((0.1, 0.1)),
    lambda: shapes.box(('a', 0.1, 0.1)),
    lambda: shapes.elliptic_bottle(fillet=0.03),
    lambda: shapes.elliptic_bottle(neck_radius=0.05),
    lambda: shapes.mug(wall=0.039),
])
def test_bad_parameters_raise_parameter_error(call):
    with pytest.raises(ParameterError):
        call()


def test_unknown_builtin_name_lists_the_known_ones():
    with pytest.raises(ParameterError, match='duck'):
        shapes.builtin_object('teapot')
