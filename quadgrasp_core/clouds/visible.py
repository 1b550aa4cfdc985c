"""
The visible side of one object's points: thinned to a size, triangulated as the sensor sees it.

``thinned`` keeps at most a given number of points (a voxel grid, Open3D); ``visible_side``
triangulates them in the image plane of the viewpoint (Delaunay, scipy) and drops what is no
surface: triangles across depth jumps, long edges and edge-on slivers at the border.
``edge_keys`` numbers a triangle mesh's undirected edges. ``completion.complete`` closes the
visible side into a solid; the rule is in docs/clouds.md.
"""

import math

import numpy as np
from quadgrasp_core.clouds import backend
from quadgrasp_core.clouds.segmentation import sorted_rows
from quadgrasp_core.errors import CloudError
from scipy.spatial import cKDTree, Delaunay, QhullError
import trimesh

# Visible-side triangles whose normal is within this cosine of perpendicular to the line of
# sight (about 85 degrees) are dropped: seen edge-on, their winding is noise.
MIN_FACING = 0.087
# The thinning voxel's edge grows by this factor until at most max_points are left.
THINNING_STEP = 1.1


def thinned(points, max_points):
    """
    Return at most ``max_points`` of ``points`` ((n, 3) float64 m), thinned by a voxel grid.

    ``points`` itself when it has no more; else the voxel means of the least edge
    ``THINNING_STEP ** k`` times the median nearest-neighbour spacing (from an estimate
    ``sqrt(n / max_points)`` times the spacing up), in lexicographic order.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) <= max_points:
        return points
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    edge = max(spacing, 1e-6) * math.sqrt(len(points) / max_points)
    while True:
        kept = sorted_rows(np.asarray(backend.point_cloud(points).voxel_down_sample(
            edge).points))
        if len(kept) <= max_points:
            return kept
        edge *= THINNING_STEP


def visible_side(points, viewpoint, params):
    """
    Return the visible side of ``points`` as (vertices (n, 3) float64 m, faces (m, 3) int64).

    Faces are wound so that their normals point towards the viewpoint.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 4:
        raise CloudError(f'an object needs at least 4 points to span a surface, got '
                         f'{len(points)}')
    rays = points - viewpoint
    axis = rays.mean(axis=0)
    axis /= np.linalg.norm(axis)
    first = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
    first /= np.linalg.norm(first)
    second = np.cross(axis, first)
    depth = rays @ axis
    if np.any(depth <= 0.0):
        raise CloudError('an object surrounds the viewpoint (points on both sides of it): '
                         'give the sensor origin (--viewpoint / viewpoint)')
    plane = np.stack([rays @ first, rays @ second], axis=1) / depth[:, None]
    try:
        faces = Delaunay(plane).simplices.astype(np.int64)
    except QhullError:
        raise CloudError(f'the {len(points)} points of an object lie on one line as seen '
                         'from the viewpoint: they span no surface') from None
    # One winding for all: counter-clockwise in the image plane (the projection is one to one,
    # so this is consistent across the sheet), then all flipped if that faces away.
    corners = plane[faces]
    first_edge, second_edge = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    signed = first_edge[:, 0] * second_edge[:, 1] - first_edge[:, 1] * second_edge[:, 0]
    faces[signed < 0.0] = faces[signed < 0.0][:, ::-1]
    # Bad triangles: an edge longer than max_edge (a gap or a depth jump) or seen edge-on (a
    # sliver whose winding noise decides). Only those reachable from the outside are peeled
    # off: a hole inside the silhouette (dropouts) stays covered, so the closed surface has no
    # tunnel through the object.
    edges = points[faces] - points[np.roll(faces, 1, axis=1)]
    long_edge = np.einsum('fij,fij->fi', edges, edges).max(axis=1) > params.max_edge ** 2
    normals = np.cross(points[faces[:, 1]] - points[faces[:, 0]],
                       points[faces[:, 2]] - points[faces[:, 0]])
    sight = (viewpoint - points[faces].mean(axis=1))
    facing = np.abs(np.einsum('ij,ij->i', normals, sight)) / np.maximum(
        np.linalg.norm(normals, axis=1) * np.linalg.norm(sight, axis=1), 1e-300)
    # A triangle whose corners lie more than max_edge apart along the line of sight spans a
    # depth jump (an occluding edge, a cup's rim over its far wall): it is dropped wherever it
    # lies, the space between the two sides is seen through, not surface.
    distances = np.linalg.norm(rays, axis=1)[faces]
    jump = distances.max(axis=1) - distances.min(axis=1) > params.max_edge
    keep = _peeled(faces, long_edge | (facing <= MIN_FACING)) & ~jump
    faces, normals = faces[keep], normals[keep]
    if len(faces) == 0:
        raise CloudError(f'no triangle of an object has all edges within max_edge = '
                         f'{params.max_edge} m and faces the sensor: it is too sparse or seen '
                         'edge-on')
    if np.einsum('ij,ij->i', normals, viewpoint - points[faces[:, 0]]).sum() < 0.0:
        faces = faces[:, ::-1]
    used = np.unique(faces)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices, faces = points[used], remap[faces]
    if params.smoothing_iterations:
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        trimesh.smoothing.filter_taubin(mesh, iterations=params.smoothing_iterations)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
    return vertices, faces


def _peeled(faces, bad):
    """Return the mask of faces kept when bad faces are peeled off from the border inwards."""
    _, edge_ids = np.unique(edge_keys(faces), return_inverse=True)
    face_edges = edge_ids.reshape(3, -1).T
    keep = np.ones(len(faces), dtype=bool)
    while True:
        uses = np.bincount(face_edges[keep].ravel(), minlength=int(edge_ids.max()) + 1)
        drop = keep & bad & (uses[face_edges] == 1).any(axis=1)
        if not drop.any():
            return keep
        keep &= ~drop


def edge_keys(faces):
    """
    Return (3m,) int64: one key per edge of ``faces`` (m, 3), the same for both directions.

    Edges 01 of every face, then 12, then 20; the keys sort as the (lower, higher) vertex
    pairs do, so ``np.unique`` numbers the edges as it would number those pairs.
    """
    first = faces.T.ravel()
    second = np.roll(faces, -1, axis=1).T.ravel()
    span = int(faces.max()) + 1
    return np.minimum(first, second) * span + np.maximum(first, second)
