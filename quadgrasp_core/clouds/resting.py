"""
Stable resting poses of a closed mesh on a horizontal plane (the quasi-static model).

``stable_poses(vertices, faces)`` returns every pose in which the object rests on a facet of
its convex hull, most probable first, as transforms that put that facet on the plane ``z = 0``
(lowest point exactly at ``z = 0``) with the centre of mass over the origin; ``resting_pose``
returns the ``rank``-th of them. The model is Goldberg et al.'s quasi-static drop (the one
``trimesh.poses.compute_stable_poses`` implements, here without its networkx dependency and
with coplanar hull triangles merged into facets): an object dropped in a uniformly random
orientation first touches the table with the hull facet its centre of mass sees it through (a
probability equal to the facet's solid angle over 4 pi), then topples over the edge its centre
of mass projects beyond, until it reaches a facet containing that projection. Deterministic:
the same arrays give the same transforms bit for bit.
"""

import math

import numpy as np
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.mass import volume_centroid
import scipy.sparse
import scipy.sparse.csgraph
from scipy.spatial import ConvexHull, QhullError

__all__ = ['resting_pose', 'stable_poses']

# Two adjacent hull triangles belong to one facet when their unit normals differ by less than
# this (about 1e-4 rad) and their plane offsets by less than this many metres.
_COPLANAR_NORMAL = 1e-8
_COPLANAR_OFFSET = 1e-9


def _centre_of_mass(vertices, faces, hull):
    """
    Return the centre of mass (3,) m used for the poses: the mesh's volume centroid.

    When the mesh encloses no positive volume or its centroid is not strictly inside the hull
    (an open or inconsistently wound mesh), the centroid of the hull's volume is used instead.
    """
    volume, centroid = volume_centroid(vertices, faces)
    if volume > 0.0 and np.all(hull.equations[:, :3] @ centroid + hull.equations[:, 3] < 0.0):
        return centroid
    points = hull.points
    simplices = hull.simplices.copy()
    a, b, c = (points[simplices[:, k]] for k in range(3))
    flip = np.einsum('ij,ij->i', np.cross(b - a, c - a), hull.equations[:, :3]) < 0.0
    simplices[flip] = simplices[flip][:, ::-1]
    return volume_centroid(points, simplices)[1]


def _facets(hull):
    """Return the facet index of every hull triangle (coplanar neighbours merged)."""
    equations = hull.equations
    rows = np.repeat(np.arange(len(equations)), 3)
    cols = hull.neighbors.reshape(-1)
    same = ((np.einsum('ij,ij->i', equations[rows, :3], equations[cols, :3])
             > 1.0 - _COPLANAR_NORMAL)
            & (np.abs(equations[rows, 3] - equations[cols, 3]) < _COPLANAR_OFFSET))
    graph = scipy.sparse.coo_matrix((np.ones(int(same.sum())), (rows[same], cols[same])),
                                    shape=(len(equations),) * 2)
    return scipy.sparse.csgraph.connected_components(graph, directed=False)[1]


def _solid_angles(points, simplices, centre):
    """Return the solid angle (sr) of every triangle seen from ``centre`` (Van Oosterom)."""
    a, b, c = (points[simplices[:, k]] - centre for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    numerator = np.abs(np.einsum('ij,ij->i', a, np.cross(b, c)))
    denominator = (la * lb * lc + np.einsum('ij,ij->i', a, b) * lc
                   + np.einsum('ij,ij->i', a, c) * lb + np.einsum('ij,ij->i', b, c) * la)
    return 2.0 * np.arctan2(numerator, denominator)


def _first_per_group(groups, keys, count):
    """Return, for every group 0..count-1, the index of its member of smallest key (-1: none)."""
    order = np.lexsort((keys, groups))
    first = np.ones(len(order), dtype=bool)
    first[1:] = groups[order][1:] != groups[order][:-1]
    chosen = np.full(count, -1)
    chosen[groups[order][first]] = order[first]
    return chosen


def _topple_targets(hull, facet, normals, offsets, centre):
    """
    Return, for every facet, the facet it topples to (itself when it is stable).

    A facet is stable when the centre's projection on its plane lies inside it (on the inner
    side of every boundary edge); otherwise the object rolls over the boundary edge that the
    ray from the facet's centre (the mean of its boundary edges' midpoints) to the projection
    leaves through.
    """
    points = hull.points
    count = len(normals)
    # Boundary edges: edge k of triangle i (opposite its vertex k) whose neighbour is in
    # another facet.
    tri = np.repeat(np.arange(len(hull.simplices)), 3)
    k = np.tile(np.arange(3), len(hull.simplices))
    other = facet[hull.neighbors[tri, k]]
    boundary = other != facet[tri]
    tri, k, other = tri[boundary], k[boundary], other[boundary]
    ends = hull.simplices[tri][:, [[1, 2], [2, 0], [0, 1]]][np.arange(len(tri)), k]
    own = facet[tri]
    a, b = points[ends[:, 0]], points[ends[:, 1]]
    edges = np.bincount(own, minlength=count)[:, None]
    middle = np.stack([np.bincount(own, weights=(a + b)[:, j] / 2.0, minlength=count)
                       for j in range(3)], axis=1) / np.maximum(edges, 1)
    projection = centre - (normals @ centre + offsets)[:, None] * normals
    n = normals[own]
    outward = np.cross(b - a, n)
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    outward *= np.sign(np.einsum('ij,ij->i', outward, a - middle[own]))[:, None]
    beyond = np.einsum('ij,ij->i', outward, projection[own] - a) > 0.0
    along = np.einsum('ij,ij->i', outward, projection[own] - middle[own])
    reach = np.full(len(a), np.inf)
    ahead = along > 0.0
    reach[ahead] = np.einsum('ij,ij->i', outward[ahead],
                             a[ahead] - middle[own][ahead]) / along[ahead]
    exit_edge = _first_per_group(own, reach, count)
    target = np.arange(count)
    unstable = np.bincount(own, weights=beyond, minlength=count) > 0
    target[unstable] = other[exit_edge[unstable]]
    return target


def _placing_transform(normal, vertices, centre):
    """Return the (4, 4) transform putting the plane of outward ``normal`` on z = 0."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(normal, down)
    sine, cosine = np.linalg.norm(axis), float(normal @ down)
    if sine < 1e-12:
        rotation = np.eye(3) if cosine > 0.0 else np.diag([1.0, -1.0, -1.0])
    else:
        axis /= sine
        angle = math.atan2(sine, cosine)
        cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                          [-axis[1], axis[0], 0.0]])
        rotation = np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross
    transform = np.eye(4)
    transform[:3, :3] = rotation
    moved_centre = rotation @ centre
    lowest = (vertices @ rotation.T)[:, 2].min()
    transform[:3, 3] = [-moved_centre[0], -moved_centre[1], -lowest]
    return transform


def _resting_facets(vertices, faces):
    """
    Return the stable facets of the mesh's hull, most probable first.

    Returns the checked vertices (n, 3) float64, the facets' outward unit normals (k, 3),
    their probabilities (k,) summing to 1, and the centre of mass (3,) m.
    """
    vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
    try:
        hull = ConvexHull(vertices)
    except QhullError as error:
        raise MeshError(f'the mesh has no 3-D convex hull (flat or degenerate): {error}') \
            from None
    centre = _centre_of_mass(vertices, faces, hull)
    facet = _facets(hull)
    count = int(facet.max()) + 1
    angles = _solid_angles(hull.points, hull.simplices, centre)
    probability = np.bincount(facet, weights=angles, minlength=count) / (4.0 * math.pi)
    area = np.linalg.norm(np.cross(
        hull.points[hull.simplices[:, 1]] - hull.points[hull.simplices[:, 0]],
        hull.points[hull.simplices[:, 2]] - hull.points[hull.simplices[:, 0]]), axis=1)
    largest = _first_per_group(facet, -area, count)  # a facet's plane: its largest triangle's
    normals, offsets = hull.equations[largest, :3], hull.equations[largest, 3]
    target = _topple_targets(hull, facet, normals, offsets, centre)
    for _ in range(count.bit_length()):  # pointer jumping: 2^k steps after k rounds
        target = target[target]
    if np.any(target[target] != target):
        raise MeshError('the resting poses of the mesh do not converge (toppling cycle)')
    rest = np.bincount(target, weights=probability, minlength=count)
    stable = np.flatnonzero(rest > 0.0)
    order = stable[np.argsort(-rest[stable], kind='stable')]
    return vertices, normals[order], rest[order] / rest.sum(), centre


def stable_poses(vertices, faces):
    """
    Return the stable resting poses of a closed mesh and their probabilities.

    Parameters
    ----------
    vertices : (n, 3) float64, m
        The mesh in its own frame.
    faces : (m, 3) int
        Triangles, indices into ``vertices`` (outward winding; the centre of mass is the
        volume centroid, or the hull's when the mesh encloses no volume).

    Returns
    -------
    transforms : (k, 4, 4) float64
        Rigid transforms (world from mesh), most probable pose first: the resting facet on
        the plane ``z = 0`` (the lowest vertex exactly at ``z = 0``, the object above it), the
        centre of mass over the origin (x = y = 0).
    probabilities : (k,) float64
        The probability of each pose in the quasi-static drop model; they sum to 1.

    Raises
    ------
    MeshError
        Malformed arrays, or a flat or degenerate mesh (no 3-D convex hull).

    """
    vertices, normals, probabilities, centre = _resting_facets(vertices, faces)
    transforms = np.array([_placing_transform(n, vertices, centre) for n in normals])
    return transforms, probabilities


def resting_pose(vertices, faces, rank=0):
    """
    Return the (4, 4) float64 transform placing the mesh in its ``rank``-th resting pose.

    ``rank`` 0 is the most probable pose (see ``stable_poses``); the mesh's lowest point is at
    ``z = 0`` and its centre of mass over the origin. ``ParameterError`` when the mesh has
    fewer than ``rank + 1`` stable poses.
    """
    if isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 0:
        raise ParameterError(f'rank must be an integer >= 0, got {rank!r}')
    vertices, normals, _, centre = _resting_facets(vertices, faces)
    if rank >= len(normals):
        raise ParameterError(f'rank {rank} asked for, but the mesh has only {len(normals)} '
                             f'stable resting poses (ranks 0 to {len(normals) - 1})')
    return _placing_transform(normals[rank], vertices, centre)
