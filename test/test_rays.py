"""The ray scene's direct embree casts answer as trimesh's own ray queries do."""

import numpy as np
import pytest
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.presentation import shapes
from trimesh.ray import ray_triangle


@pytest.fixture(scope='module')
def duck():
    vertices, faces = shapes.builtin_object('duck')
    return RayScene(vertices, faces)


def _rays(scene, count, seed):
    """Return rays (count, 3) from a sphere around the mesh towards points near its centre."""
    rng = np.random.default_rng(seed)
    origins = rng.normal(size=(count, 3))
    origins *= scene.diagonal / np.linalg.norm(origins, axis=1)[:, None]
    origins += scene.center
    targets = scene.center + 0.3 * scene.diagonal * rng.uniform(-1.0, 1.0, size=(count, 3))
    directions = targets - origins
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    return origins, directions


def test_faces_and_distances_are_those_of_the_trimesh_queries(duck):
    if duck.backend != 'embree':
        pytest.skip('no embree: the scene casts through trimesh itself')
    origins, directions = _rays(duck, 4000, 3)
    tri, ray, locations = duck._intersector.intersects_id(origins, directions,
                                                          multiple_hits=False,
                                                          return_locations=True)
    faces, distances = duck.first_hits(origins, directions)
    assert 1000 < len(ray) < 4000  # hits and misses
    expected = np.full(len(origins), -1)
    expected[ray] = tri
    assert np.array_equal(faces, expected)
    assert np.array_equal(duck.first_faces(origins, directions), expected)
    along = np.einsum('ij,ij->i', locations - origins[ray], directions[ray])
    assert np.array_equal(distances[ray], along)
    first = duck._intersector.intersects_first(origins, directions)
    hit_faces, plane_distances = duck.surface_hits(origins, directions)
    assert np.array_equal(hit_faces, first)
    assert np.array_equal(plane_distances, duck.surface_distances(origins, directions))


def test_surface_hits_agree_with_the_pure_python_intersector(duck):
    # Independent of embree: trimesh's own ray-triangle test, and the plane distance of the
    # face it reports (the faces may differ only on an edge shared by two faces).
    origins, directions = _rays(duck, 500, 4)
    reference = ray_triangle.RayMeshIntersector(duck.mesh)
    expected = reference.intersects_first(origins, directions)
    faces, distances = duck.surface_hits(origins, directions)
    assert np.mean(faces == expected) > 0.99
    same = (faces == expected) & (faces >= 0)
    normals = duck.mesh.face_normals[faces[same]]
    points = duck.mesh.triangles[faces[same], 0]
    along = np.einsum('ij,ij->i', points - origins[same], normals) / np.einsum(
        'ij,ij->i', directions[same], normals)
    np.testing.assert_allclose(distances[same], along, rtol=0.0, atol=1e-12)
    assert np.all(np.isinf(distances[faces < 0]))


def test_one_direction_serves_a_group_of_rays(duck):
    origins, directions = _rays(duck, 60, 5)
    # Five origins per direction: shifted copies of each ray.
    shifts = np.linspace(-0.01, 0.01, 5)[:, None, None] * np.array([1.0, -0.5, 0.25])
    grouped = origins[None] + shifts
    faces, distances = duck.surface_hits(grouped, directions[None])
    full = np.broadcast_to(directions, grouped.shape).reshape(-1, 3)
    every_faces, every_distances = duck.surface_hits(grouped.reshape(-1, 3), full)
    assert faces.shape == (300,)
    assert np.array_equal(faces, every_faces)
    assert np.array_equal(distances, every_distances)
