"""
The squeeze on the true mesh: whether two pads closing on an object hold it where it is.

``squeeze_rejection`` is the rule of the pose check ``squeeze`` (``poses.PoseOptions.squeeze``,
off by default): a pose whose first touch (the closing grid's, ``touch_cosines``) lies inside
both pads' friction cones passes; otherwise each pad is pressed ``indentation_depth`` into the
true mesh (``pad_patch_points``, rays over the whole pad face; whatever
``PlanParams.contact_depth``, docs/contact_model.md "Depth from the grip force"), its Winkler
resultant taken (``squeeze_resultants``: pressure-weighted centroid and mean inward surface
normal), and the pose passes when the line through the two centroids lies within both friction
cones (``squeeze_line_cosines``: the two-contact equilibrium of a squeezed free body). Rule,
closed-form check and measurements: docs/holding.md ("The squeeze on the true mesh").
``squeeze_margins`` grades the same rule for many poses (the robustness samples): the factor
``mu / tan(theta)`` by which friction could shrink before the squeeze slides the object;
``line_margins`` is that factor wherever the first touches lie (the nominal grasp's own twist:
contacts that do not face each other along the closing axis) (docs/grasp_quality.md, "The
squeeze in the robust quality").
"""

import numpy as np
from quadgrasp_core.grasping.rejections import Rejection

__all__ = ['SQUEEZE_GRID', 'cone_cosine', 'friction_cosine', 'line_margins', 'pad_patch_points',
           'squeeze_line_cosines', 'squeeze_line_cosines_many', 'squeeze_margins',
           'squeeze_rejection', 'squeeze_resultants', 'touch_cosines']

#: Rays per pad side of the pressed patches (15 x 15: 1.6 x 2.5 mm apart on a 22 x 35 mm pad).
SQUEEZE_GRID = 15
# Metres behind each pad's face at first touch where the patch rays start (the mesh may come a
# little nearer between the closing grid's rays than at its first touch).
_BACK = 0.005


def cone_cosine(mu):
    """Return the cosine of a friction cone's half-angle, ``1 / sqrt(1 + mu^2)`` (array-wise)."""
    return 1.0 / np.sqrt(1.0 + np.square(mu))


def friction_cosine(gripper):
    """Return the cosine of the pads' friction cone half-angle (``cone_cosine``), a float."""
    return float(cone_cosine(gripper.friction_coefficient))


def touch_cosines(mesh_normals, rotation, touch_face):
    """
    Return the cosines between each pad's normal and the face it first touches.

    ``mesh_normals`` : (f, 3) float64, unit, outward face normals; ``rotation`` (3, 3) or
    (n, 3, 3) the poses; ``touch_face`` (2,) or (n, 2) int64, pad at -y first (-1: no touch,
    cosine 1). Returns (2,) or (n, 2) float64: 1 where the face lies flat on the pad, below
    ``friction_cosine`` outside the pad's friction cone.
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    faces = np.asarray(touch_face, dtype=np.int64)
    y_axis = rotation[..., :, 1]
    normals = np.asarray(mesh_normals, dtype=np.float64)[np.maximum(faces, 0)]
    along = np.einsum('...kj,...j->...k', normals, y_axis)
    cosines = np.stack([-along[..., 0], along[..., 1]], axis=-1)
    return np.where(faces >= 0, cosines, 1.0)


def pad_patch_points(scene, gripper, position, rotation, width, grid=SQUEEZE_GRID):
    """
    Return each pad's patch on the true mesh, pressed ``indentation_depth`` past first touch.

    Parameters
    ----------
    scene : geometry.rays.RayScene
        The object's ray scene.
    gripper : gripper.Gripper
        Pad size and ``indentation_depth``.
    position : (3,) float64, metres
        Grasp centre, midway between the pad faces at first touch.
    rotation : (3, 3) float64
        Columns gripper x, y (closing), z (approach).
    width : float, metres
        Touch width.
    grid : int
        Rays per pad side over the whole pad face.

    Returns
    -------
    list of two (points, normals, depths)
        Pad at -y first: ``points`` (k, 3) float64 metres where its rays meet the mesh within
        ``indentation_depth`` of its first touch, ``normals`` (k, 3) float64 the faces' unit
        normals into the object, ``depths`` (k,) float64 metres the pad's penetration there
        (> 0). k = 0 when no ray meets the outside of a face.

    """
    points, normals, depths = _pressed_grids(scene, gripper, np.reshape(position, (1, 3)),
                                             np.reshape(rotation, (1, 3, 3)), [width], grid)
    return [(points[0, side][depths[0, side] > 0.0], normals[0, side][depths[0, side] > 0.0],
             depths[0, side][depths[0, side] > 0.0]) for side in (0, 1)]


def _pressed_grids(scene, gripper, positions, rotations, widths, grid):
    """
    Return the pads' rays of n poses pressed into the mesh, zero depth where not pressed.

    ``points`` (n, 2, g, 3) and ``normals`` (n, 2, g, 3) (inward) float64, ``depths``
    (n, 2, g) float64 metres, g = ``grid`` squared, pad at -y first; arguments as
    ``pad_patch_points`` for (n, 3) positions, (n, 3, 3) rotations and (n,) widths.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    widths = np.asarray(widths, dtype=np.float64).reshape(-1)
    n = len(positions)
    u = np.linspace(-0.5, 0.5, grid) * gripper.pad_width
    v = np.linspace(-0.5, 0.5, grid) * gripper.pad_length
    uu, vv = (a.ravel() for a in np.meshgrid(u, v, indexing='ij'))
    face_points = (positions[:, None, :] + uu[None, :, None] * rotations[:, None, :, 0]
                   + vv[None, :, None] * rotations[:, None, :, 2])
    mesh_normals = np.asarray(scene.mesh.face_normals, dtype=np.float64)
    depth = gripper.indentation_depth
    points = np.zeros((n, 2) + face_points.shape[1:])
    normals = np.zeros_like(points)
    depths = np.zeros((n, 2, len(uu)))
    for side, sign in enumerate((-1.0, 1.0)):
        closing = np.broadcast_to(-sign * rotations[:, None, :, 1], face_points.shape)
        origins = face_points - (0.5 * widths + _BACK)[:, None, None] * closing
        faces, dist = scene.first_hits(origins.reshape(-1, 3), closing.reshape(-1, 3).copy(),
                                       stage='testing the squeeze')
        faces = np.asarray(faces, dtype=np.int64).reshape(n, -1)
        dist = np.asarray(dist, dtype=np.float64).reshape(n, -1)
        # Only the outsides of faces (a ray starting inside the material meets a back face).
        hit = mesh_normals[np.maximum(faces, 0)]
        front = (np.isfinite(dist) & (faces >= 0)
                 & (np.einsum('nkj,nkj->nk', hit, closing) < 0.0))
        nearest = np.where(front, dist, np.inf).min(axis=1, initial=np.inf)
        pressed = front & (dist < nearest[:, None] + depth)
        depths[:, side] = np.where(pressed, nearest[:, None] + depth - dist, 0.0)
        points[:, side] = origins + np.where(pressed, dist, 0.0)[:, :, None] * closing
        normals[:, side] = -hit
    return points, normals, depths


def squeeze_resultants(scene, gripper, position, rotation, width):
    """
    Return each pad's Winkler resultant on the true mesh, or None when a patch is empty.

    Per pad (at -y first) ``(centroid (3,) float64 m, normal (3,) float64 unit)``: the
    penetration-weighted centroid of ``pad_patch_points`` and the direction of the
    penetration-weighted sum of the inward surface normals (a frictionless pressure acts along
    the surface's normal). Arguments as ``pad_patch_points``.
    """
    centroids, normals, found = _resultants(*_pressed_grids(
        scene, gripper, np.reshape(position, (1, 3)), np.reshape(rotation, (1, 3, 3)), [width],
        SQUEEZE_GRID))
    if not found[0]:
        return None
    return [(centroids[0, side], normals[0, side]) for side in (0, 1)]


def _resultants(points, normals, depths):
    """
    Return the resultants of ``_pressed_grids``: centroids, unit normals (n, 2, 3), found (n,).

    ``found`` False where a pad's patch is empty or its normals cancel (its rows are NaN).
    """
    weights = depths.sum(axis=2)
    total = np.einsum('nsk,nskj->nsj', depths, normals)
    norm = np.linalg.norm(total, axis=2)
    found = np.all((weights > 0.0) & (norm > 0.0), axis=1)
    with np.errstate(invalid='ignore', divide='ignore'):
        centroids = np.einsum('nsk,nskj->nsj', depths, points) / weights[:, :, None]
        units = total / norm[:, :, None]
    centroids[~found] = np.nan
    units[~found] = np.nan
    return centroids, units, found


def squeeze_line_cosines(scene, gripper, position, rotation, width):
    """
    Return the cosines between the resultants' line and each pad's resultant normal ((2,)).

    Squeezed between two pads and nothing else (gravity is no part of the squeeze), an object
    is in equilibrium only when both pad forces act along the line through their points of
    application, each within its friction cone: ``cos >= friction_cosine`` on both pads.
    Ones when a patch is empty (nothing to decide). Arguments as ``pad_patch_points``.
    """
    return squeeze_line_cosines_many(scene, gripper, np.reshape(position, (1, 3)),
                                     np.reshape(rotation, (1, 3, 3)), [width])[0]


def squeeze_line_cosines_many(scene, gripper, positions, rotations, widths):
    """
    Return ``squeeze_line_cosines`` of n poses, (n, 2) float64.

    ``positions`` (n, 3) metres (grasp centres at first touch), ``rotations`` (n, 3, 3),
    ``widths`` (n,) metres (touch widths); the pads' rays are cast in one call per side.
    """
    centroids, normals, found = _resultants(*_pressed_grids(scene, gripper, positions,
                                                            rotations, widths, SQUEEZE_GRID))
    line = centroids[:, 1] - centroids[:, 0]
    length = np.linalg.norm(line, axis=1)
    found &= length > 0.0
    with np.errstate(invalid='ignore', divide='ignore'):
        line = line / length[:, None]
    cosines = np.stack([np.einsum('nj,nj->n', line, normals[:, 0]),
                        -np.einsum('nj,nj->n', line, normals[:, 1])], axis=1)
    return np.where(found[:, None], cosines, 1.0)


def squeeze_margins(scene, gripper, positions, rotations, widths, touch_faces, friction):
    """
    Return (n,) float64: the friction margin of each pose's squeeze (inf: nothing to spend).

    ``mu / tan(theta)``: ``mu`` the pose's ``friction`` coefficient ((n,) or a number),
    ``theta`` the larger angle between the resultants' line and a resultant normal
    (``squeeze_line_cosines_many``), taken where a first touch (``touch_faces`` (n, 2) int64,
    ``touch_cosines``) lies outside that friction cone; inf where both lie inside it (the
    squeeze check would pass the pose at once), 0 where the line points out of a pad. The
    factor by which friction could shrink before the squeeze alone slides the object along
    the pads: below 1 the squeeze check rejects the pose (docs/grasp_quality.md, "The squeeze
    in the robust quality"). Other arguments as ``squeeze_line_cosines_many``.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    n = len(positions)
    mu = np.broadcast_to(np.asarray(friction, dtype=np.float64), (n,))
    cone = cone_cosine(mu)
    out = np.full(n, np.inf)
    touch = touch_cosines(scene.mesh.face_normals, rotations, touch_faces)
    rows = np.flatnonzero(np.any(touch < cone[:, None], axis=1))
    if len(rows):
        out[rows] = line_margins(scene, gripper, positions[rows], rotations[rows],
                                 np.asarray(widths, dtype=np.float64)[rows], mu[rows])
    return out


def line_margins(scene, gripper, positions, rotations, widths, friction):
    """
    Return (n,) float64: ``mu / tan(theta)`` of each pose, wherever its first touches lie.

    ``theta`` the larger angle between the pressed resultants' line and a resultant normal
    (``squeeze_line_cosines_many``): the friction the two-contact equilibrium spends, inf where
    the line runs along both normals, 0 where it points out of a pad. ``friction``: (n,) or a
    number. ``squeeze_margins`` is this where a first touch leaves its friction cone (inf
    elsewhere); taken at a grasp's nominal pose it is the twist of its own contacts, such as
    flat pads closing on an ellipse off its axes (docs/grasp_quality.md, "The squeeze in the
    robust quality"). Other arguments as ``squeeze_line_cosines_many``.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    mu = np.broadcast_to(np.asarray(friction, dtype=np.float64), (len(positions),))
    if not len(positions):
        return np.full(0, np.inf)
    cosines = np.clip(squeeze_line_cosines_many(scene, gripper, positions, rotations, widths)
                      .min(axis=1), -1.0, 1.0)
    with np.errstate(divide='ignore'):
        tangent = np.sqrt(1.0 - cosines ** 2) / cosines
        return np.where(cosines > 0.0, mu / tangent, 0.0)


def squeeze_rejection(scene, gripper, position, rotation, width, touch_face):
    """
    Return ``Rejection.QUALITY`` when the pads squeeze the object out of place, else None.

    ``touch_face`` (2,) int64: the faces the closing grid's first touches hit (pad at -y
    first); a pose whose both first touches lie within the friction cone passes at once,
    otherwise the resultants' line decides (``squeeze_line_cosines``). Other arguments as
    ``pad_patch_points``.
    """
    cone = friction_cosine(gripper)
    if np.all(touch_cosines(scene.mesh.face_normals, rotation, touch_face) >= cone):
        return None
    if np.all(squeeze_line_cosines(scene, gripper, position, rotation, width) >= cone):
        return None
    return Rejection.QUALITY
