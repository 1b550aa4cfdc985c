"""
The contact patches of both pads of checked gripper poses (``poses.evaluate_poses``).

``pose_contacts`` presses both pads of each pose ``indentation_depth`` into the object (or, with
``PoseOptions.contact_force``, only until each carries that force, at most that deep): the
mesh model (``MeshContact``) or the analytic one (the region's quadric, ``analytic_patch``; the
mesh where the closed forms do not apply), as ``ContactPatch`` pairs computed once per pad
placement (a posture and its half-turn twin press the same spots), or the mesh patches as
arrays only (the robustness samples). Each pose's pads are usable or not
(``patches.usable_pairs``).
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at, SurfaceType
from quadgrasp_core.errors import check_deadline, ParameterError
from quadgrasp_core.grasping.candidates.posture_generators import GRASPABLE_TYPES
from quadgrasp_core.mechanics.contact import analytic_patch
from quadgrasp_core.mechanics.contact.patches import e_n_field, usable_pairs


@dataclasses.dataclass(frozen=True, eq=False)
class PoseContacts:
    """
    The contact patches of both pads of the m poses that passed every check.

    Attributes
    ----------
    rows : (m,) int64
        The poses (indices into the evaluation).
    usable : (m,) bool
        Both pads in contact with a positive area and a finite, positive e_n
        (``patches.usable_pairs``); a pose that is not is rejected ``QUALITY``.
    e_n : (m, 2) float64, metres
        The pads' e_n of ``PoseOptions.e_n_model``.
    centroid : (m, 2, 3) float64, metres
        Pressure centroids (NaN: not in contact).
    normal : (m, 2, 3) float64, unit
        Patch normals, into the object.
    pairs : tuple of (ContactPatch, ContactPatch) or None
        Per pose, with ``PoseOptions.patch_objects``; poses with one ``keys`` entry share theirs.
    keys : tuple or None
        Per pose its ``PadFrames.key``, with ``patch_objects``.

    """

    rows: np.ndarray
    usable: np.ndarray
    e_n: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    pairs: object = None
    keys: object = None


def pose_contacts(poses, rows, deadline):
    """
    Return the ``PoseContacts`` of the poses ``rows`` (m,) int64.

    ``poses``: what ``poses.evaluate_poses`` read and made (``graspable``, ``gripper``,
    ``options``, ``closed``, ``frames``, ``labels``).
    """
    gripper, options, frames = poses.gripper, poses.options, poses.frames
    field = e_n_field(options.e_n_model)
    m = len(rows)
    if not m:
        return PoseContacts(rows=rows, usable=np.zeros(0, bool), e_n=np.zeros((0, 2)),
                            centroid=np.zeros((0, 2, 3)), normal=np.zeros((0, 2, 3)),
                            pairs=() if options.patch_objects else None,
                            keys=() if options.patch_objects else None)
    if not options.patch_objects:
        arrays = poses.graspable.mesh_contact.patch_arrays(
            frames.centres[rows].reshape(-1, 3), frames.normals[rows].reshape(-1, 3),
            frames.xs[rows].reshape(-1, 3), (gripper.pad_width, gripper.pad_length),
            gripper.indentation_depth, gripper.pad_stiffness, resolution=options.resolution,
            deadline=deadline, force=options.contact_force)
        e_n = getattr(arrays, field).reshape(-1, 2)
        check_deadline(deadline, 'contact modelling')
        return PoseContacts(rows=rows, usable=usable_pairs(arrays.in_contact, arrays.area, e_n),
                            e_n=e_n, centroid=arrays.centroid.reshape(-1, 2, 3),
                            normal=arrays.normal.reshape(-1, 2, 3))
    # Poses that press the same pads on the same spots (a posture and the one approaching from
    # the opposite side, the pad rectangles turned half a turn about their normals) share
    # their contact patches: computed once.
    keys = frames.keys(rows)
    first = {}
    for k, key in enumerate(keys):
        first.setdefault(key, k)
    unique = rows[sorted(first.values())]
    closed = poses.closed
    computed = _pad_patches(poses, frames.centres[unique].reshape(-1, 3),
                            frames.normals[unique].reshape(-1, 3),
                            frames.xs[unique].reshape(-1, 3),
                            frames.points[unique].reshape(-1, 3),
                            np.where(closed.center_face[unique] >= 0, closed.center_face[unique],
                                     closed.touch_face[unique]).reshape(-1), deadline)
    slot = {k: j for j, k in enumerate(sorted(first.values()))}
    check_deadline(deadline, 'contact modelling')
    pairs = tuple(tuple(computed[2 * slot[first[key]]:2 * slot[first[key]] + 2])
                  for key in keys)
    e_n = np.array([getattr(p, field) for pair in pairs for p in pair],
                   dtype=np.float64).reshape(-1, 2)
    usable = usable_pairs([p.in_contact for pair in pairs for p in pair],
                          [p.area for pair in pairs for p in pair], e_n)
    return PoseContacts(
        rows=rows, usable=usable, e_n=e_n,
        centroid=np.array([p.centroid for pair in pairs for p in pair]).reshape(-1, 2, 3),
        normal=np.array([p.normal for pair in pairs for p in pair]).reshape(-1, 2, 3),
        pairs=pairs, keys=tuple(keys))


def _d2_limits(region, point, d2):
    """Return where a cylinder region ends along ``d2`` from ``point`` (lo < 0 < hi) or None."""
    if SurfaceType(int(region.surface_type)) != SurfaceType.ELLIPTIC_CYLINDER:
        return None
    if not math.isfinite(float(region.length)) or float(region.length) <= 0.0:
        return None
    axis = np.asarray(region.rotation, dtype=np.float64)[:, 2]
    ends = np.asarray(region.center, dtype=np.float64) + np.outer(
        [-0.5 * region.length, 0.5 * region.length], axis)
    along = (ends - point) @ d2
    lo, hi = float(along.min()), float(along.max())
    if not lo < 0.0 < hi:
        return None
    return (lo, hi)


def _pad_patches(poses, centres, normals, xs, points, faces, deadline):
    """
    Return one ``ContactPatch`` per pad, of ``PoseOptions.contact_model``.

    ``centres``, ``normals`` (into the object), ``xs``: (k, 3) pad faces at first touch,
    metres; ``points`` (k, 3) metres where the pad centre rays hit the mesh; ``faces`` (k,)
    the faces hit there. The analytic model falls back to the mesh for a pad on a region
    whose quadric does not suit the closed forms.
    """
    gripper, options, graspable = poses.gripper, poses.options, poses.graspable
    pad_size = (gripper.pad_width, gripper.pad_length)

    def mesh_patches(rows):
        return graspable.mesh_contact.patches(
            centres[rows], normals[rows], xs[rows], pad_size, gripper.indentation_depth,
            gripper.pad_stiffness, resolution=options.resolution, deadline=deadline,
            force=options.contact_force)

    if options.contact_model == 'mesh':
        return mesh_patches(slice(None))
    result = [None] * len(centres)
    fallback = []
    for i in range(len(centres)):
        region = graspable.regions[int(poses.labels[faces[i]])]
        surface_type = SurfaceType(int(region.surface_type))
        if surface_type not in GRASPABLE_TYPES or (
                surface_type != SurfaceType.PLANE and not bool(region.convex)):
            fallback.append(i)
            continue
        k1, k2, d1, d2 = principal_curvatures_at(region, points[i][None])
        k1, k2 = float(np.ravel(k1)[0]), float(np.ravel(k2)[0])
        d1, d2 = np.asarray(d1).reshape(3), np.asarray(d2).reshape(3)
        if surface_type == SurfaceType.PLANE:
            k1 = k2 = 0.0
        if not (math.isfinite(k1) and math.isfinite(k2)) or k2 < 0.0:
            fallback.append(i)
            continue
        try:
            result[i] = analytic_patch(
                k1, k2, d1, d2, points[i], normals[i], centres[i], xs[i], pad_size,
                gripper.indentation_depth, gripper.pad_stiffness,
                d2_limits=_d2_limits(region, points[i], d2), force=options.contact_force)
        except ParameterError:
            # The quadric's local frame does not suit the closed forms here (a direction
            # along the pad normal, say): integrate the mesh instead.
            fallback.append(i)
    if fallback:
        for i, patch in zip(fallback, mesh_patches(fallback)):
            result[i] = patch
    return result
