"""
Random layouts of objects on a table top: resting poses, yaws, positions, clear footprints.

``place_objects(objects, rng)`` puts every object (``(name, vertices, faces)`` in metres) in a
stable resting pose (``clouds.resting``) on the plane ``z = 0``, turned by a random yaw about
z and moved to a random (x, y) inside a rectangle centred on the origin, so that the footprints
(convex hulls of the vertices projected on the table) stay a clearance apart. The argument
checks of a scene's objects (``checked_objects``, ``checked_ranks``, ``extent2``) live here
too, shared with ``clouds.synthetic``.
"""

import math

import numpy as np
from quadgrasp_core.arrays import scalar
from quadgrasp_core.clouds.resting import resting_pose
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from scipy.spatial import ConvexHull, QhullError

__all__ = ['DEFAULT_AREA', 'DEFAULT_CLEARANCE', 'checked_objects', 'checked_ranks', 'extent2',
           'place_objects']

# The area (x, y) in metres where objects are placed, centred on the table.
DEFAULT_AREA = (0.5, 0.4)
# Least distance between two objects' footprints, metres.
DEFAULT_CLEARANCE = 0.02
# Random placements tried per object in one layout, and layouts tried before giving up.
PLACEMENT_ATTEMPTS = 100
LAYOUT_ATTEMPTS = 10


def checked_objects(objects):
    """Return the objects as a list of (name, vertices, faces), checked."""
    try:
        objects = [tuple(item) for item in objects]
    except TypeError:
        raise ParameterError('objects must be a sequence of (name, vertices, faces)') from None
    if not objects:
        raise ParameterError('a scene needs at least one object, got none')
    checked = []
    for i, item in enumerate(objects):
        if len(item) != 3:
            raise ParameterError(f'object {i} must be (name, vertices, faces), got '
                                 f'{len(item)} items')
        vertices, faces = validated_mesh_arrays(item[1], item[2], all_vertices_finite=True)
        checked.append((str(item[0]), vertices, faces))
    return checked


def checked_ranks(ranks, count):
    """Return the resting-pose rank of every object (default 0)."""
    if ranks is None:
        return [0] * count
    ranks = list(ranks)
    if len(ranks) != count:
        raise ParameterError(f'ranks must give one rank per object ({count}), got {len(ranks)}')
    return ranks


def extent2(name, value):
    """Return a (2,) float64 of finite positive sizes."""
    try:
        values = [scalar(name, v, minimum=1e-9) for v in value]
    except TypeError:
        raise ParameterError(f'{name} must be two sizes (x, y) in metres, got {value!r}') \
            from None
    if len(values) != 2:
        raise ParameterError(f'{name} must be two sizes (x, y) in metres, got {value!r}')
    return np.array(values)


def _yaw(angle):
    """Return the (3, 3) rotation by ``angle`` radians about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _footprint(points):
    """Return the convex hull of (n, 2) points as its (k, 2) vertices, counter-clockwise."""
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        raise MeshError('an object has a degenerate footprint (all its vertices project onto '
                        'a line)') from None


def _polygon_distance(p, q):
    """
    Return the distance between two convex polygons ((k, 2) vertices in order), 0 if they meet.

    They are disjoint when the projections on some edge normal of either do not overlap
    (separating axis); then the distance is the least from a vertex of one to an edge of the
    other.
    """
    gap = -math.inf
    for polygon in (p, q):
        edges = np.roll(polygon, -1, axis=0) - polygon
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        normals /= np.linalg.norm(normals, axis=1)[:, None]
        along_p, along_q = p @ normals.T, q @ normals.T
        gap = max(gap, float(np.max(along_q.min(axis=0) - along_p.max(axis=0))),
                  float(np.max(along_p.min(axis=0) - along_q.max(axis=0))))
    if gap <= 0.0:
        return 0.0
    best = math.inf
    for a, b in ((p, q), (q, p)):
        start, edge = b, np.roll(b, -1, axis=0) - b
        s = np.einsum('ijk,jk->ij', a[:, None, :] - start[None], edge) / np.einsum(
            'ij,ij->i', edge, edge)
        nearest = start[None] + np.clip(s, 0.0, 1.0)[..., None] * edge[None]
        best = min(best, float(np.linalg.norm(a[:, None, :] - nearest, axis=2).min()))
    return best


def place_objects(objects, rng, ranks=None, area=DEFAULT_AREA, clearance=DEFAULT_CLEARANCE):
    """
    Return the world poses of objects laid out at random on the table top.

    Each object rests in its ``ranks[i]``-th resting pose, turned by a random yaw about the
    world z axis and moved to a random (x, y) so that its footprint (the convex hull of its
    vertices projected on the table) lies inside the ``area`` rectangle centred on the origin
    and at least ``clearance`` from the footprints placed before it, the largest footprint
    first; when an object finds no room in ``PLACEMENT_ATTEMPTS`` draws, the layout starts
    again (at most ``LAYOUT_ATTEMPTS`` times).

    Parameters
    ----------
    objects : sequence of (name, vertices (n, 3) float64 m, faces (m, 3) int)
        The meshes, each in its own frame.
    rng : numpy.random.Generator or int
        The generator (or a seed for one) that draws, per object and attempt: the yaw, then
        (when the turned footprint fits in the area) x and y.
    ranks : sequence of int, optional
        Resting-pose rank per object (default all 0, the most probable).
    area : (2,) float, m
        Extent along world x and y of the placement rectangle.
    clearance : float, m
        Least distance between two footprints (>= 0).

    Returns
    -------
    (k, 4, 4) float64
        World from object, one per object in order.

    Raises
    ------
    ParameterError
        An object does not fit in the area at any yaw, or no layout was found (use a larger
        area, fewer objects or a smaller clearance).

    """
    objects = checked_objects(objects)
    ranks = checked_ranks(ranks, len(objects))
    half = extent2('area', area) / 2.0
    clearance = scalar('clearance', clearance)
    rng = np.random.default_rng(rng)
    rests = [resting_pose(v, f, rank) for (_, v, f), rank in zip(objects, ranks)]
    footprints = [_footprint(v @ rest[:2, :3].T + rest[:2, 3])
                  for (_, v, _), rest in zip(objects, rests)]
    sizes = [ConvexHull(footprint).volume for footprint in footprints]
    order = np.argsort(-np.array(sizes), kind='stable')  # the largest footprint first
    for _ in range(LAYOUT_ATTEMPTS):
        turns = _try_layout([footprints[i] for i in order], rng, half, clearance)
        if isinstance(turns, list):
            break
        if turns >= 0 and not _fits_somehow(footprints[order[turns]], half):
            raise ParameterError(
                f'object {objects[order[turns]][0]!r} (footprint '
                f'{np.ptp(footprints[order[turns]], axis=0)} m in its resting pose) does not '
                f'fit in the placement area {2.0 * half} m')
    else:
        raise ParameterError(
            f'no room for the {len(objects)} objects after {LAYOUT_ATTEMPTS} random layouts '
            f'({PLACEMENT_ATTEMPTS} placements per object each) in the area {2.0 * half} m '
            f'with clearance {clearance} m: use a larger area, fewer objects or a smaller '
            f'clearance')
    poses = [None] * len(objects)
    for i, turn in zip(order, turns):
        poses[i] = turn @ rests[i]
    return np.array(poses)


def _fits_somehow(footprint, half):
    """Return True when the footprint fits in the area at some yaw (1-degree steps)."""
    for angle in np.radians(np.arange(0.0, 180.0, 1.0)):
        turned = footprint @ _yaw(angle)[:2, :2].T
        if np.all(np.ptp(turned, axis=0) <= 2.0 * half):
            return True
    return False


def _try_layout(footprints, rng, half, clearance):
    """
    Place the footprints one after another at random; return their (4, 4) turns or a failure.

    Each gets up to ``PLACEMENT_ATTEMPTS`` draws (yaw, x, y); a draw whose footprint leaves the
    area or comes closer than ``clearance`` to an earlier one is rejected. Returns the list of
    transforms (yaw about z and (x, y) shift), or the index of the footprint that found no room.
    """
    placed, turns = [], []
    for index, footprint in enumerate(footprints):
        for _ in range(PLACEMENT_ATTEMPTS):
            yaw = _yaw(rng.uniform(0.0, 2.0 * math.pi))
            turned = footprint @ yaw[:2, :2].T
            low, high = -half - turned.min(axis=0), half - turned.max(axis=0)
            if np.any(low > high):
                continue
            shift = np.array([rng.uniform(low[0], high[0]), rng.uniform(low[1], high[1])])
            moved = turned + shift
            if all(_polygon_distance(moved, other) >= clearance for other in placed):
                break
        else:
            return index
        placed.append(moved)
        turn = np.eye(4)
        turn[:3, :3] = yaw
        turn[:2, 3] = shift
        turns.append(turn)
    return turns
