"""
The squeeze on the true mesh: whether two pads closing on an object hold it where it is.

``squeeze_rejection`` is the rule of the pose check ``squeeze`` (``poses.PoseOptions.squeeze``,
off by default): a pose whose first touch (the closing grid's, ``touch_cosines``) lies inside
both pads' friction cones passes; otherwise each pad is pressed ``indentation_depth`` into the
true mesh (``pad_patch_points``, rays over the whole pad face), its Winkler resultant taken
(``squeeze_resultants``: pressure-weighted centroid and mean inward surface normal), and the
pose passes when the line through the two centroids lies within both friction cones
(``squeeze_line_cosines``: the two-contact equilibrium of a squeezed free body). Rule,
closed-form check and measurements: docs/holding.md ("The squeeze on the true mesh").
"""

import math

import numpy as np
from quadgrasp_core.grasping.rejections import Rejection

__all__ = ['SQUEEZE_GRID', 'friction_cosine', 'pad_patch_points', 'squeeze_line_cosines',
           'squeeze_rejection', 'squeeze_resultants', 'touch_cosines']

#: Rays per pad side of the pressed patches (15 x 15: 1.6 x 2.5 mm apart on a 22 x 35 mm pad).
SQUEEZE_GRID = 15
# Metres behind each pad's face at first touch where the patch rays start (the mesh may come a
# little nearer between the closing grid's rays than at its first touch).
_BACK = 0.005


def friction_cosine(gripper):
    """Return the cosine of the pads' friction cone half-angle, ``1 / sqrt(1 + mu^2)``."""
    return 1.0 / math.sqrt(1.0 + gripper.friction_coefficient ** 2)


def touch_cosines(mesh_normals, rotation, touch_face):
    """
    Return the cosines between each pad's normal and the face it first touches ((2,) float64).

    ``mesh_normals`` : (f, 3) float64, unit, outward face normals; ``rotation`` (3, 3) the
    pose; ``touch_face`` (2,) int64, pad at -y first (-1: no touch, cosine 1). 1: the face lies
    flat on the pad; below ``friction_cosine``: outside the pad's friction cone.
    """
    y_axis = np.asarray(rotation, dtype=np.float64)[:, 1]
    faces = np.asarray(touch_face, dtype=np.int64)
    normals = np.asarray(mesh_normals, dtype=np.float64)[np.maximum(faces, 0)]
    cosines = np.array([-normals[0] @ y_axis, normals[1] @ y_axis])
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
    rotation = np.asarray(rotation, dtype=np.float64)
    u = np.linspace(-0.5, 0.5, grid) * gripper.pad_width
    v = np.linspace(-0.5, 0.5, grid) * gripper.pad_length
    uu, vv = (a.ravel() for a in np.meshgrid(u, v, indexing='ij'))
    face_points = (np.asarray(position, dtype=np.float64) + uu[:, None] * rotation[:, 0]
                   + vv[:, None] * rotation[:, 2])
    normals = np.asarray(scene.mesh.face_normals, dtype=np.float64)
    depth = gripper.indentation_depth
    patches = []
    for sign in (-1.0, 1.0):
        closing = -sign * rotation[:, 1]
        origins = face_points - (0.5 * width + _BACK) * closing
        faces, dist = scene.first_hits(origins, np.broadcast_to(closing, origins.shape).copy(),
                                       stage='testing the squeeze')
        faces, dist = np.asarray(faces, dtype=np.int64), np.asarray(dist, dtype=np.float64)
        # Only the outsides of faces (a ray starting inside the material meets a back face).
        front = np.isfinite(dist) & (faces >= 0)
        front[front] = normals[faces[front]] @ closing < 0.0
        if not np.any(front):
            patches.append((np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)))
            continue
        pressed = front & (dist < dist[front].min() + depth)
        patches.append((origins[pressed] + dist[pressed, None] * closing,
                        -normals[faces[pressed]], dist[front].min() + depth - dist[pressed]))
    return patches


def squeeze_resultants(scene, gripper, position, rotation, width):
    """
    Return each pad's Winkler resultant on the true mesh, or None when a patch is empty.

    Per pad (at -y first) ``(centroid (3,) float64 m, normal (3,) float64 unit)``: the
    penetration-weighted centroid of ``pad_patch_points`` and the direction of the
    penetration-weighted sum of the inward surface normals (a frictionless pressure acts along
    the surface's normal). Arguments as ``pad_patch_points``.
    """
    out = []
    for points, normals, depths in pad_patch_points(scene, gripper, position, rotation, width):
        total = (depths[:, None] * normals).sum(axis=0)
        norm = float(np.linalg.norm(total))
        if not len(points) or not norm > 0.0:
            return None
        out.append(((depths[:, None] * points).sum(axis=0) / depths.sum(), total / norm))
    return out


def squeeze_line_cosines(scene, gripper, position, rotation, width):
    """
    Return the cosines between the resultants' line and each pad's resultant normal ((2,)).

    Squeezed between two pads and nothing else (gravity is no part of the squeeze), an object
    is in equilibrium only when both pad forces act along the line through their points of
    application, each within its friction cone: ``cos >= friction_cosine`` on both pads.
    Ones when a patch is empty (nothing to decide). Arguments as ``pad_patch_points``.
    """
    both = squeeze_resultants(scene, gripper, position, rotation, width)
    if both is None:
        return np.ones(2)
    (a_centroid, a_normal), (b_centroid, b_normal) = both
    line = b_centroid - a_centroid
    length = float(np.linalg.norm(line))
    if not length > 0.0:
        return np.ones(2)
    line = line / length
    return np.array([float(line @ a_normal), float(-line @ b_normal)])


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
