"""Tests of quadgrasp_core.mass: exact mass properties of closed triangle meshes."""

import math

import numpy as np
import pytest
from quadgrasp_core import mass
from quadgrasp_core.errors import MeshError, ParameterError
import trimesh

SIZE = np.array([0.1, 0.06, 0.03])


def _box(size=SIZE):
    """Return an outward-oriented box (8 vertices, 12 faces) centred on the origin."""
    box = trimesh.creation.box(extents=size)
    return np.asarray(box.vertices), np.asarray(box.faces)


def _box_inertia(m, size):
    """Return the closed-form inertia of a solid box about its centre."""
    a, b, c = size
    return m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def test_box_closed_forms():
    vertices, faces = _box()
    props = mass.mass_properties(vertices, faces, density=800.0)
    volume = np.prod(SIZE)
    assert props.closed and props.warning == ''
    assert props.volume == pytest.approx(volume, rel=1e-12)
    assert props.mass == pytest.approx(800.0 * volume, rel=1e-12)
    np.testing.assert_allclose(props.center_of_mass, 0.0, atol=1e-15)
    np.testing.assert_allclose(props.inertia, _box_inertia(props.mass, SIZE), rtol=1e-12,
                               atol=1e-15)


def test_default_density_and_given_mass():
    vertices, faces = _box()
    default = mass.mass_properties(vertices, faces)
    assert default.mass == pytest.approx(mass.DEFAULT_DENSITY * np.prod(SIZE), rel=1e-12)
    given = mass.mass_properties(vertices, faces, mass=2.0)
    assert given.mass == 2.0
    np.testing.assert_allclose(given.inertia, _box_inertia(2.0, SIZE), rtol=1e-12, atol=1e-18)


def test_translated_rotated_box_far_from_the_origin():
    vertices, faces = _box()
    rotation = trimesh.transformations.random_rotation_matrix(np.random.default_rng(3).random(3))
    r = rotation[:3, :3]
    shift = np.array([120.0, -45.0, 300.0])  # far away: the centring matters
    moved = vertices @ r.T + shift
    props = mass.mass_properties(moved, faces, mass=1.5)
    assert props.volume == pytest.approx(np.prod(SIZE), rel=1e-9)
    np.testing.assert_allclose(props.center_of_mass, shift, rtol=0, atol=1e-9)
    np.testing.assert_allclose(props.inertia, r @ _box_inertia(1.5, SIZE) @ r.T, rtol=0,
                               atol=1e-9 * np.max(_box_inertia(1.5, SIZE)))


@pytest.mark.parametrize('subdivisions', [1, 2, 3, 4])
def test_sphere_mesh_matches_its_own_polyhedron_exactly(subdivisions):
    radius = 0.05
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    sphere.apply_translation([0.3, -0.2, 0.1])
    props = mass.mass_properties(sphere.vertices, sphere.faces, density=1000.0)
    # trimesh integrates the same polyhedron independently (its own moment formulas).
    sphere.density = 1000.0
    assert props.volume == pytest.approx(sphere.volume, rel=1e-10)
    np.testing.assert_allclose(props.center_of_mass, sphere.center_mass, atol=1e-12)
    np.testing.assert_allclose(props.inertia, sphere.moment_inertia, rtol=1e-9,
                               atol=1e-12 * np.max(sphere.moment_inertia))


def test_sphere_mesh_converges_to_two_fifths_m_r_squared():
    radius = 0.05
    errors = []
    for subdivisions in (1, 2, 3, 4, 5):
        sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
        props = mass.mass_properties(sphere.vertices, sphere.faces, mass=1.0)
        exact = 0.4 * 1.0 * radius ** 2
        np.testing.assert_allclose(np.diag(props.inertia), np.diag(props.inertia)[0],
                                   rtol=1e-9)
        np.testing.assert_allclose(props.inertia - np.diag(np.diag(props.inertia)), 0.0,
                                   atol=1e-12 * exact)
        errors.append(abs(props.inertia[0, 0] / exact - 1.0))
        volume_error = abs(props.volume / (4.0 / 3.0 * math.pi * radius ** 3) - 1.0)
        assert volume_error < 0.2
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < 1e-3


def test_open_mesh_falls_back_to_the_convex_hull():
    vertices, faces = _box()
    open_faces = faces[2:]  # two triangles (one side) removed
    props = mass.mass_properties(vertices, open_faces, mass=1.0)
    assert not props.closed
    assert 'not closed' in props.warning and 'convex hull' in props.warning
    assert 'give the mass' in props.warning
    assert props.volume == pytest.approx(np.prod(SIZE), rel=1e-12)
    np.testing.assert_allclose(props.inertia, _box_inertia(1.0, SIZE), rtol=1e-12, atol=1e-18)


def test_inward_faces_are_read_as_outward():
    vertices, faces = _box()
    props = mass.mass_properties(vertices, faces[:, ::-1], density=800.0)
    assert props.closed and 'inward' in props.warning
    assert props.volume == pytest.approx(np.prod(SIZE), rel=1e-12)
    np.testing.assert_allclose(props.inertia, _box_inertia(props.mass, SIZE), rtol=1e-12,
                               atol=1e-18)


def test_inconsistent_orientation_falls_back():
    vertices, faces = _box()
    faces = faces.copy()
    faces[0] = faces[0, ::-1]
    props = mass.mass_properties(vertices, faces)
    assert props.closed and 'consistently oriented' in props.warning
    assert props.volume == pytest.approx(np.prod(SIZE), rel=1e-12)


def _brute_force_topology(faces):
    """Return (closed, consistent, bad edges) by counting every edge's uses in a dict."""
    uses = {}
    directed = set()
    repeated = False
    for face in faces.tolist():
        for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
            uses[frozenset((a, b))] = uses.get(frozenset((a, b)), 0) + 1
            repeated |= (a, b) in directed
            directed.add((a, b))
    bad = sum(1 for count in uses.values() if count != 2)
    return bad == 0, bad == 0 and not repeated, bad


def test_topology_matches_an_edge_count():
    rng = np.random.default_rng(5)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    base = np.asarray(sphere.faces, dtype=np.int64)
    cases = [base]
    for _ in range(12):
        faces = base.copy()
        flip = rng.choice(len(faces), size=int(rng.integers(1, 4)), replace=False)
        faces[flip] = faces[flip][:, ::-1]
        cases.append(faces)
        cases.append(np.delete(base, rng.choice(len(base), size=int(rng.integers(1, 5)),
                                                replace=False), axis=0))
    cases.append(np.vstack([base, base[:3]]))  # edges used three or four times
    for faces in cases:
        assert mass._topology(faces) == _brute_force_topology(faces)
    assert mass._topology(base) == (True, True, 0)


def test_result_is_read_only():
    props = mass.mass_properties(*_box())
    with pytest.raises(ValueError):
        props.inertia[0, 0] = 1.0
    with pytest.raises(AttributeError):
        props.mass = 3.0


@pytest.mark.parametrize('kwargs, error', [
    ({'density': 500.0, 'mass': 1.0}, ParameterError),
    ({'density': -1.0}, ParameterError),
    ({'density': float('nan')}, ParameterError),
    ({'mass': 0.0}, ParameterError),
    ({'mass': 'heavy'}, ParameterError),
])
def test_bad_parameters(kwargs, error):
    with pytest.raises(error):
        mass.mass_properties(*_box(), **kwargs)


def test_bad_meshes():
    vertices, faces = _box()
    bad = vertices.copy()
    bad[0, 0] = np.nan
    with pytest.raises(MeshError):
        mass.mass_properties(bad, faces)
    with pytest.raises(MeshError):
        mass.mass_properties(vertices, faces + 100)
    with pytest.raises(MeshError):
        mass.mass_properties(vertices[:, :2], faces)
    with pytest.raises(MeshError):
        mass.mass_properties(vertices, faces[:, :2])
    with pytest.raises(MeshError):
        mass.mass_properties(vertices, faces + 0.5)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    with pytest.raises(MeshError):
        mass.mass_properties(flat, [[0, 1, 2], [1, 3, 2]])  # open and flat: no volume
    assert issubclass(MeshError, ValueError) and issubclass(ParameterError, ValueError)
