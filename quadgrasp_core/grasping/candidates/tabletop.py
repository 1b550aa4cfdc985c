"""
Table postures: an object on a support plane grasped with a level closing axis.

``table_postures(region, gripper, mesh, plane)`` serves every graspable region when a support
plane is given. The region's faces whose outward normal is within ``TABLE_NORMAL_TILT`` of
level (a side a pad pressing horizontally can hold: a lying bottle's neck or cap, a duck's
head, a box's narrow side, a tool's handle) give at most ``TABLE_POINTS`` points, by
farthest-point sampling over their centroids half a pad width apart (the first nearest their
area centroid; extremes such as heads and necks come early). A point whose closing line lies
within half a pad width of an earlier one's (the far side of the same neck) is dropped. Each
point gets the level closing axis (the horizontal part of the inward normal) and the five
approaches of the surface postures (``postures.surface_approaches``: from above, turned 45 and
90 degrees about the closing axis, from the side), each raised until the fingers clear the
plane by the gripper's support clearance, then turned about the plane's normal to where the
squeeze would turn the object, the nearest least span under the pads (``settled``). The pads
close from outside the whole mesh, so the stroke spans the object's whole chord under the
pads; a pose whose chord (a ray grid over the pads) clearly exceeds the stroke is not
proposed, and the others must pass two squeeze tests (``squeeze_stable``).
Candidate indices ``TABLE_FIRST_INDEX + TABLE_DIRECTIONS * point + direction``. Rule and
measurements: docs/postures.md ("Table postures"). Casts: both pads' ray grids of a set of
poses go in one ``RayScene.surface_hits`` call; the faces the pads touch first (the friction
cone test) are found only for the poses the squeeze tests see.
"""

import math

import numba
import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.postures import Posture, raised_above
from quadgrasp_core.grasping.candidates.postures import surface_approaches
from quadgrasp_core.grasping.candidates.region_frames import region_face_areas
from quadgrasp_core.grasping.candidates.squeeze import friction_cosine
from quadgrasp_core.gripper import gripper_rotations

__all__ = ['SETTLE_LIMIT', 'SETTLE_STEP', 'TABLE_DIRECTIONS', 'TABLE_FIRST_INDEX',
           'TABLE_NORMAL_TILT', 'TABLE_POINTS', 'is_table_index', 'settled', 'table_applies',
           'table_points', 'table_postures']

#: First candidate index of the table postures (after the rim postures' 200..207).
TABLE_FIRST_INDEX = 300
#: Most points of one region that get table postures.
TABLE_POINTS = 12
#: Candidate indices per point (the five approaches of ``postures.surface_approaches``).
TABLE_DIRECTIONS = 5
#: Faces whose outward normal is within this angle of level (radians, 15 degrees) give points.
TABLE_NORMAL_TILT = math.radians(15.0)
# Two closing directions closer than this cosine (10 degrees) are parallel for the dedup.
_PARALLEL = math.cos(math.radians(10.0))
#: Turn of the pads about the approach axis in the squeeze test, radians.
SQUEEZE_TURN = math.radians(20.0)
#: A turned pair of pads may span this much less than the posture's and still count as no
#: narrower (metres: the faceting of a round body and ray round-off).
SQUEEZE_TOLERANCE = 0.001
#: Step and largest turn of a table posture about the plane's normal towards a least span.
SETTLE_STEP = math.radians(5.0)
SETTLE_LIMIT = math.radians(45.0)
# Rays per pad side in the squeeze test (a 7 x 3 grid over 90 % of the pad face).
_GRID = np.array([(u, v) for u in np.linspace(-0.45, 0.45, 7) for v in (-0.45, 0.0, 0.45)])
# Slack of the level test: a tessellation's facet at exactly TABLE_NORMAL_TILT (a 48-gon's
# every second facet is 15 degrees from the next level one) is level at every pose.
_LEVEL_SLACK = 1e-9
# Metres of slack on the proposal's stroke test: the pads' closing on the mesh decides (the
# ray grid may miss the widest point by a little), so it only drops clear misses.
_STROKE_SLACK = 0.002
# Relative tolerance of the sampling's ties (squared distances within 1e-9 of the extreme are
# equal, so a turned or scaled copy picks the same points).
_TIE = 1e-9


def is_table_index(index):
    """Return whether candidate ``index`` (int or (k,) int array) is a table posture's."""
    index = np.asarray(index)
    return (index >= TABLE_FIRST_INDEX) & (
        index < TABLE_FIRST_INDEX + TABLE_DIRECTIONS * TABLE_POINTS)


def table_applies(region, frame, plane):
    """Return whether the table generator serves ``(region, frame)``: with a support plane."""
    return plane is not None


def _farthest(centroids, first, spacing, count):
    """Return up to ``count`` row indices by farthest-point sampling from row ``first``."""
    return _nb_farthest(np.ascontiguousarray(centroids, dtype=np.float64), int(first),
                        float(spacing) ** 2, int(count), _TIE).tolist()


@numba.njit(cache=True, nogil=True)
def _nb_farthest(centroids, first, least, count, tie):
    """
    Return ``_farthest``'s rows (k,) int64; ``least`` the squared spacing, metres^2.

    The next row is the first whose squared distance to the chosen ones is within ``tie``
    (relative) of the largest; the sampling stops below ``least``. Squared distances add
    their terms as ``((c - p) ** 2).sum(axis=1)`` does (x + y, then z).
    """
    m = centroids.shape[0]
    far = np.empty(m)
    for r in range(m):
        dx, dy = centroids[r, 0] - centroids[first, 0], centroids[r, 1] - centroids[first, 1]
        dz = centroids[r, 2] - centroids[first, 2]
        far[r] = (dx * dx + dy * dy) + dz * dz
    chosen = np.empty(max(min(count, m), 1), dtype=np.int64)
    chosen[0] = first
    k = 1
    while k < min(count, m):
        bound = far.max() * (1.0 - tie)
        j = 0
        while not far[j] >= bound:
            j += 1
        if not far[j] >= least:
            break
        chosen[k] = j
        k += 1
        for r in range(m):
            dx, dy = centroids[r, 0] - centroids[j, 0], centroids[r, 1] - centroids[j, 1]
            dz = centroids[r, 2] - centroids[j, 2]
            far[r] = min(far[r], (dx * dx + dy * dy) + dz * dz)
    return chosen[:k]


def table_points(region, gripper, mesh, plane):
    """
    Return the points of a region that get table postures, with their level closing axes.

    Parameters
    ----------
    region : surfaces.Region
        Its ``face_indices`` on ``mesh``.
    gripper : gripper.Gripper
        ``pad_width``: half of it the least spacing of the points and the least distance
        between two closing lines.
    mesh : decomposition.meshes.CleanMesh
        The object's cleaned mesh.
    plane : scene.SupportPlane
        The support plane in the mesh frame (``normal`` into free space).

    Returns
    -------
    points : (k, 3) float64, metres
        Face centroids, k <= ``TABLE_POINTS``, in sampling order.
    closings : (k, 3) float64, unit
        The horizontal part of each face's inward normal, normalised.

    """
    empty = (np.zeros((0, 3)), np.zeros((0, 3)))
    faces, areas, _ = region_face_areas(mesh, region)
    if len(faces) == 0:
        return empty
    up = np.asarray(plane.normal, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[faces]
    level = (np.abs(normals @ up) <= math.sin(TABLE_NORMAL_TILT) + _LEVEL_SLACK) & (areas > 0.0)
    if not np.any(level):
        return empty
    faces, areas, normals = faces[level], areas[level], normals[level]
    centroids = np.asarray(mesh.vertices, dtype=np.float64)[
        np.asarray(mesh.faces)[faces]].mean(axis=1)
    mean = (areas[:, None] * centroids).sum(axis=0) / float(areas.sum())
    near = ((centroids - mean) ** 2).sum(axis=1)
    first = int(np.flatnonzero(near <= near.min() + _TIE * (near.max() + 1e-300))[0])
    points, closings = [], []
    for j in _farthest(centroids, first, 0.5 * gripper.pad_width, 4 * TABLE_POINTS):
        closing = -(normals[j] - float(normals[j] @ up) * up)
        closing /= np.linalg.norm(closing)
        duplicate = False
        for point, other in zip(points, closings):
            offset = centroids[j] - point
            across = offset - float(offset @ other) * other
            if (abs(float(closing @ other)) >= _PARALLEL
                    and float(np.linalg.norm(across)) < 0.5 * gripper.pad_width):
                duplicate = True
                break
        if not duplicate:
            points.append(centroids[j])
            closings.append(closing)
        if len(points) == TABLE_POINTS:
            break
    if not points:
        return empty
    return np.array(points), np.array(closings)


def _turns(axes, angle):
    """Return the turns (n, 3, 3) by ``angle`` (radians) about each unit row of ``axes``."""
    k = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    c, s = math.cos(angle), math.sin(angle)
    cross = np.zeros((len(k), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2] = -k[:, 2], k[:, 1]
    cross[:, 1, 0], cross[:, 1, 2] = k[:, 2], -k[:, 0]
    cross[:, 2, 0], cross[:, 2, 1] = -k[:, 1], k[:, 0]
    # Times the identity, as a turn of a frame (it makes the zeros' signs those of a product).
    return (c * np.eye(3) + s * cross + (1.0 - c) * (k[:, :, None] * k[:, None, :])) @ np.eye(3)


def _squeeze(scene, gripper, positions, rotations, reach, touches=True):
    """
    Cast both pads' ray grids of each pose at once (see ``squeeze_widths``).

    Returns
    -------
    widths : (n,) float64, metres
        As ``squeeze_widths``.
    middles : (n, 3) float64, metres, or None (``touches`` False)
        As ``squeeze_widths``.
    rays : tuple or None (``touches`` False)
        ``(starts, closings, touched)``: the origin (2, n, 3) of each pad's ray that touched
        first and its direction (2, n, 3), and whether it touched (2, n) bool; pad 0 the one
        at ``-reach`` along y (``_cosines`` finds the faces touched).

    """
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.ascontiguousarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    origins, closings = _nb_pad_rays(positions, rotations, _GRID, float(gripper.pad_width),
                                     float(gripper.pad_length), float(reach))
    _, hits = scene.surface_hits(origins, closings[:, None], stage='testing table postures')
    widths, middles, starts, touched = _nb_first_touches(hits.reshape(2, len(_GRID), -1),
                                                         origins, closings, float(reach))
    if not touches:
        return widths, None, None
    return widths, middles, (starts, closings, touched)


@numba.njit(cache=True, nogil=True)
def _nb_pad_rays(positions, rotations, grid, pad_width, pad_length, reach):
    """
    Return the pads' ray origins (2, g, n, 3) and closing directions (2, n, 3).

    Pad 0 at ``-reach`` along each frame's y, pad 1 at ``+reach``, each closing towards the
    other; grid point ``(u, v)`` at ``u pad_width`` along x and ``v pad_length`` along z.
    Each coordinate is ``(p + ((u w) x + (v l) z)) + (side reach) y``, the order of the
    array expression this replaces.
    """
    n, g = positions.shape[0], grid.shape[0]
    origins = np.empty((2, g, n, 3))
    closings = np.empty((2, n, 3))
    for s in range(2):
        side = -1.0 if s == 0 else 1.0
        far = side * reach
        for i in range(n):
            for k in range(3):
                closings[s, i, k] = -side * rotations[i, k, 1]
        for j in range(g):
            across, along = grid[j, 0] * pad_width, grid[j, 1] * pad_length
            for i in range(n):
                for k in range(3):
                    origins[s, j, i, k] = ((positions[i, k] + (across * rotations[i, k, 0]
                                                               + along * rotations[i, k, 2]))
                                           + far * rotations[i, k, 1])
    return origins, closings


@numba.njit(cache=True, nogil=True)
def _nb_first_touches(hits, origins, closings, reach):
    """
    Return each pose's span, touches' middle, and each pad's first-touching ray.

    ``hits`` (2, g, n): the distances along the rays (``inf`` for a miss). Returns widths
    (n,) (NaN where a pad misses), middles (n, 3) (NaN likewise), the origins (2, n, 3) of the
    first ray of each pad to touch (the first of the nearest) and whether it touched (2, n).
    """
    g, n = hits.shape[1], hits.shape[2]
    starts = np.empty((2, n, 3))
    touch = np.empty((2, n))
    touched = np.empty((2, n), dtype=np.bool_)
    points = np.empty((2, n, 3))
    for s in range(2):
        for i in range(n):
            best, first = hits[s, 0, i], 0
            for j in range(1, g):
                if hits[s, j, i] < best:
                    best, first = hits[s, j, i], j
            touch[s, i] = best
            touched[s, i] = np.isfinite(best)
            t = best if touched[s, i] else np.nan
            for k in range(3):
                starts[s, i, k] = origins[s, first, i, k]
                points[s, i, k] = starts[s, i, k] + t * closings[s, i, k]
    widths = np.empty(n)
    middles = np.empty((n, 3))
    for i in range(n):
        width = 2.0 * reach - touch[0, i] - touch[1, i]
        widths[i] = width if np.isfinite(width) else np.nan
        for k in range(3):
            middles[i, k] = 0.5 * (points[0, i, k] + points[1, i, k])
    return widths, middles, starts, touched


def _cosines(scene, rays):
    """
    Return the lesser cosine of the two touched faces of each pose (see ``squeeze_widths``).

    ``rays``: the third result of ``_squeeze``; the faces are those ``first_hits`` reports for
    the rays that touched first.
    """
    starts, closings, touched = rays
    closings = closings.reshape(-1, 3)
    face = scene.first_faces(starts.reshape(-1, 3), closings)
    face = np.where(touched.reshape(-1), face, -1)
    cosine = -np.einsum('ij,ij->i', scene.face_normals[np.maximum(face, 0)], closings)
    cosine = np.where(face >= 0, cosine, np.nan).reshape(touched.shape)
    return np.minimum(cosine[0], cosine[1])


def squeeze_widths(scene, gripper, positions, rotations, reach, touches=True):
    """
    Return the span of the object between two pads closed along each pose's y axis.

    Parameters
    ----------
    scene : geometry.rays.RayScene
        The object's ray scene.
    gripper : gripper.Gripper
        ``pad_width`` (along x) and ``pad_length`` (along z) of the pad faces.
    positions : (n, 3) float64, metres
        Pad-face centres' midpoint.
    rotations : (n, 3, 3) float64
        Gripper frames (columns x, y closing, z approach).
    reach : float, metres
        Where the pads start along y from ``positions``, beyond the whole object.
    touches : bool
        False: the widths alone (``middles`` and ``cosines`` None; a cheaper ray query).

    Returns
    -------
    widths : (n,) float64, metres
        ``2 reach`` less the first touch of each pad (the nearest of a 7 x 3 grid of rays
        over the pad face); NaN where a pad's rays all miss.
    middles : (n, 3) float64, metres
        Midpoint of the two pads' first touches (NaN where a pad's rays all miss).
    cosines : (n,) float64
        The lesser of the two touched faces' cosines between the outward normal and the
        pad's normal (1: the face lies flat on the pad; NaN where a pad's rays all miss).

    """
    widths, middles, rays = _squeeze(scene, gripper, positions, rotations, reach, touches)
    if not touches:
        return widths, None, None
    return widths, middles, _cosines(scene, rays)


def squeeze_stable(scene, gripper, positions, rotations, reach, base=None):
    """
    Return which poses the squeeze leaves where they are (bool (n,)).

    Each pad's first touch must be on a face whose normal lies within the friction cone
    (``friction_coefficient``) of the pad's normal: a pad touching a slanted face with its
    edge (a chord of a round body off its middle) pushes the object along the pad. And
    force-closed flat pads turn the object until the span between them is least (the
    diameter function of a parallel-jaw squeeze: stable where its second derivative
    ``rho_1 + rho_2 - w`` is positive, rho the radii of curvature at the contacts, w the
    span). A pose passes when the pads turned by +-``SQUEEZE_TURN`` about the approach axis
    through the midpoint of their first touches span no less than they do, within
    ``SQUEEZE_TOLERANCE`` (a beak's tip against the back of a head, an ellipse across its long
    axis fail; flat sides, a round body pass). Arguments as ``squeeze_widths``; ``base``: its
    result for these poses, when already computed. A pose whose pads miss, and turned pads
    that miss on one side, do not count against it.
    """
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(rotations) == 0:
        return np.zeros(0, dtype=bool)
    if base is None:
        base = squeeze_widths(scene, gripper, positions, rotations, reach)
    widths, middles, cosines = base
    middles = np.where(np.isfinite(middles), middles, positions)
    cone = friction_cosine(gripper)
    narrower = np.nan_to_num(cosines, nan=1.0) < cone
    rows = np.flatnonzero(~narrower)
    # Both turns of every pose in one cast.
    axes = rotations[rows][:, :, 2]
    turns = np.concatenate([_turns(axes, SQUEEZE_TURN), _turns(axes, -SQUEEZE_TURN)])
    turned = np.einsum('nij,njk->nik', turns, np.concatenate([rotations[rows]] * 2))
    pivots = np.concatenate([middles[rows]] * 2)
    moved = pivots + np.einsum('nij,nj->ni', turns,
                               np.concatenate([positions[rows] - middles[rows]] * 2))
    spans, _, _ = _squeeze(scene, gripper, moved, turned, reach, touches=False)
    for span in spans.reshape(2, len(rows)):
        narrower[rows] |= np.nan_to_num(span - widths[rows] + SQUEEZE_TOLERANCE, nan=1.0) < 0.0
    return ~narrower


def settled(scene, gripper, positions, rotations, reach, up, base=None):
    """
    Return table poses turned about the plane's normal to the nearest least span.

    Flat pads closing on a body that is not at a least span under them turn it (on the
    table: about the normal) until the span is least (``squeeze_stable``). Each pose is
    turned about the normal through the midpoint of its pads' first touches in steps of
    ``SETTLE_STEP``, first towards the narrower of its two neighbours, then on as long as the
    span decreases, at most ``SETTLE_LIMIT``; it is kept where that walk ends when the span
    there is more than ``SQUEEZE_TOLERANCE`` less (else unturned: a round or flat section). A
    turn about the normal keeps a level closing axis level and the fingers' height above the
    plane.

    Parameters
    ----------
    scene, gripper, positions, rotations, reach :
        As ``squeeze_widths``.
    up : (3,) float64, unit
        The support plane's normal.
    base : tuple, optional
        ``squeeze_widths`` of these poses, when already computed.

    Returns
    -------
    positions : (n, 3) float64, metres
    rotations : (n, 3, 3) float64
    turned : (n,) bool
        Which poses were turned.

    """
    if base is None:
        base = squeeze_widths(scene, gripper, positions, rotations, reach)
    return _settle(scene, gripper, positions, rotations, reach, up, base[0], base[1])[:3]


def _settle(scene, gripper, positions, rotations, reach, up, widths, middles):
    """
    Return ``settled``'s three results and ``_squeeze``'s of the turned poses.

    The last: ``(widths, middles, rays)`` of the poses ``turned`` marks, in their order, from
    the cast of the step each walk ended on.
    """
    positions = np.array(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.array(rotations, dtype=np.float64).reshape(-1, 3, 3)
    rows = np.flatnonzero(np.isfinite(widths))
    turned = np.zeros(len(positions), dtype=bool)
    if len(rows) == 0:
        return positions, rotations, turned, None
    pivots = middles[rows]

    spans = widths[rows].copy()
    pos, rot = positions[rows].copy(), rotations[rows].copy()
    # One step either way about the normal: the same two turns for every pose.
    forward = {sign: _turns(up, sign * SETTLE_STEP)[0] for sign in (1.0, -1.0)}
    # The first step: both neighbours of every pose.
    steps = np.concatenate([np.broadcast_to(forward[1.0], (len(rows), 3, 3)),
                            np.broadcast_to(forward[-1.0], (len(rows), 3, 3))])
    tiled = np.concatenate([pivots, pivots])
    moved = tiled + np.einsum('nij,nj->ni', steps, np.concatenate([pos, pos]) - tiled)
    frames = np.einsum('nij,njk->nik', steps, np.concatenate([rot, rot]))
    first, mids, rays = _squeeze(scene, gripper, moved, frames, reach)
    first = np.where(np.isfinite(first), first, np.inf).reshape(2, len(rows))
    side = np.argmin(first, axis=0)
    columns = np.arange(len(rows))
    active = first[side, columns] < spans
    signs = np.where(side == 0, 1.0, -1.0)
    pick = side * len(rows) + columns
    pos[active], rot[active] = moved[pick[active]], frames[pick[active]]
    spans[active] = first[side, columns][active]
    # The touches where each walk stands (meaningful where it moved).
    mid, (starts, closings, touched) = mids[pick], (part[:, pick] for part in rays)
    # Then one step at a time in that direction while the span decreases.
    for _ in range(int(round(SETTLE_LIMIT / SETTLE_STEP)) - 1):
        walking = np.flatnonzero(active)
        if len(walking) == 0:
            break
        steps = np.where(signs[walking, None, None] > 0.0, forward[1.0], forward[-1.0])
        moved = pivots[walking] + np.einsum('nij,nj->ni', steps,
                                            pos[walking] - pivots[walking])
        frames = np.einsum('nij,njk->nik', steps, rot[walking])
        ahead, mids, rays = _squeeze(scene, gripper, moved, frames, reach)
        better = np.isfinite(ahead) & (ahead < spans[walking])
        keep = walking[better]
        pos[keep], rot[keep], spans[keep] = moved[better], frames[better], ahead[better]
        mid[keep] = mids[better]
        starts[:, keep], closings[:, keep] = rays[0][:, better], rays[1][:, better]
        touched[:, keep] = rays[2][:, better]
        active[walking[~better]] = False
    narrower = spans < widths[rows] - SQUEEZE_TOLERANCE
    positions[rows[narrower]], rotations[rows[narrower]] = pos[narrower], rot[narrower]
    turned[rows[narrower]] = True
    last = (spans[narrower], mid[narrower],
            (starts[:, narrower], closings[:, narrower], touched[:, narrower]))
    return positions, rotations, turned, last


def table_postures(region, gripper, mesh, plane, scene=None):
    """
    Return the table postures of one region (see the module docstring).

    Parameters
    ----------
    region : surfaces.Region
        Any graspable region; its id and type name the postures.
    gripper : gripper.Gripper
        Pad width, finger sizes and ``support_clearance``.
    mesh : decomposition.meshes.CleanMesh
        The object's cleaned mesh.
    plane : scene.SupportPlane
        The support plane in the mesh frame.
    scene : geometry.rays.RayScene, optional
        The object's ray scene (of ``mesh``); None: one is built.

    Returns
    -------
    list of Posture
        Indices ``TABLE_FIRST_INDEX + TABLE_DIRECTIONS * point + direction``; the pads close
        from outside the whole mesh (``closing_reach`` None) and may touch any region.

    """
    points, closings = table_points(region, gripper, mesh, plane)
    surface_type = SurfaceType(int(region.surface_type))
    # The outer finger face of the open gripper, for the raise (level closing: no term).
    half_span = 0.5 * gripper.max_opening + gripper.finger_thickness
    frames = [(k, d, approach) for k in range(len(points))
              for d, approach in enumerate(surface_approaches(closings[k], closings[k], plane))]
    if not frames:
        return []
    rows = np.array([k for k, _, _ in frames])
    poses = []
    rotations = gripper_rotations(closings[rows], np.array([a for _, _, a in frames]))
    for (k, d, _), rotation in zip(frames, rotations):
        position, raised = raised_above(plane, gripper, points[k], rotation, half_span)
        poses.append((TABLE_FIRST_INDEX + TABLE_DIRECTIONS * k + d, position, rotation, raised))
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    reach = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))) + 0.01
    if scene is None:
        scene = RayScene.of_clean_mesh(mesh)
    positions = np.array([p[1] for p in poses])
    # Each pose turned to where the squeeze would turn the object (a least span), then: a
    # chord under the pads that the open gripper cannot span is not proposed (the stroke
    # check would reject it after the costlier pad closing); the rest get the squeeze tests.
    widths, middles, rays = _squeeze(scene, gripper, positions, rotations, reach)
    positions, rotations, turned, last = _settle(
        scene, gripper, positions, rotations, reach, np.asarray(plane.normal, dtype=np.float64),
        widths, middles)
    # An unturned pose keeps its spans; a turned one those of its walk's last step.
    moved = np.flatnonzero(turned)
    if len(moved):
        widths[moved], middles[moved] = last[0], last[1]
        for part, turned_part in zip(rays, last[2]):
            part[:, moved] = turned_part
    stable = np.zeros(len(poses), dtype=bool)
    fit = np.flatnonzero(np.isfinite(widths) & (
        widths + 2.0 * gripper.pregrasp_clearance <= gripper.max_opening + _STROKE_SLACK))
    # The touched faces only of the poses the squeeze tests look at.
    cosines = _cosines(scene, tuple(part[:, fit] for part in rays))
    stable[fit] = squeeze_stable(scene, gripper, positions[fit], rotations[fit], reach,
                                 base=(widths[fit], middles[fit], cosines))
    postures = []
    kept = zip(poses, positions, rotations, stable.tolist())
    for (index, _, _, raised), position, rotation, keep in kept:
        if keep:
            postures.append(Posture(
                surface_id=int(region.id), surface_type=surface_type,
                index=index, position=np.asarray(position, dtype=np.float64).copy(),
                rotation=rotation.copy(), nominal_opening=None, both_pads_on_target=False,
                edge_contact=raised, any_region=True))
    return postures
