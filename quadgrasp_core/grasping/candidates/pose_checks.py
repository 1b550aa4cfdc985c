"""
The built-in pose checks of the one pose evaluation (``poses.evaluate_poses``).

They are registered in ``rejections.POSE_CHECKS`` in the order they run. Each check reads a
``poses.PoseView`` and returns a ``Rejection`` or None per pose, with a batched version
(``*_rows``) where there is one; ``path_implied`` says when the grasp-pose collision check
already proves the approach path free. The checks and their order: docs/executable_grasps.md
("One pose evaluation").
"""

import numpy as np
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at
from quadgrasp_core.errors import in_batches
from quadgrasp_core.grasping import approach
from quadgrasp_core.grasping.candidates.squeeze import squeeze_rejection
from quadgrasp_core.grasping.rejections import POSE_CHECKS, PoseCheck, Rejection
from quadgrasp_core.grasping.support import path_support_clearances

# Poses of the first batch of collision checks when a deadline is checked (later batches as
# many as took about ``errors.BATCH_SECONDS``).
COLLISION_BATCH_FIRST = 64


def _off_surface(poses, i):
    """Reject a pose whose pad misses the object, or whose centre ray must hit but misses."""
    return _off_surface_rows(poses, [i])[0]


def _off_surface_rows(poses, rows):
    """Return ``_off_surface`` of the poses ``rows`` (list of Rejection or None)."""
    closed = poses.closed
    missed = ~np.isfinite(closed.offset[rows]).all(axis=1) | (
        ~poses.flags.edge_contact[rows] & (closed.center_face[rows] < 0).any(axis=1))
    return _reasons(missed, Rejection.OFF_SURFACE)


def _opening(poses, i):
    """Reject a touch width beyond the stroke, or below it once pressed on both sides."""
    return _opening_rows(poses, [i])[0]


def _opening_rows(poses, rows):
    """Return ``_opening`` of the poses ``rows`` (list of Rejection or None)."""
    width = poses.closed.width[rows]
    gripper = poses.gripper
    return _reasons((width > gripper.max_opening)
                    | (width - 2.0 * gripper.indentation_depth < gripper.min_opening),
                    Rejection.OPENING)


def _stroke(poses, i):
    """Reject a pose the gripper cannot approach open wider (``approach.stroke_ok``)."""
    return _stroke_rows(poses, [i])[0]


def _stroke_rows(poses, rows):
    """Return ``_stroke`` of the poses ``rows`` (list of Rejection or None)."""
    gripper = poses.gripper
    if not poses.options.stroke:
        return [None] * len(rows)
    return _reasons(~approach.stroke_ok(poses.closed.width[rows], gripper,
                                        gripper.pregrasp_clearance), Rejection.STROKE)


def _off_target(poses, i):
    """
    Reject a pose whose pad that must land on the target region does not.

    The pads that must (``both_pads_on_target``, else the pad at -y): a pose with
    ``edge_contact`` by its first touch, otherwise by its centre ray; a pad that first touches
    another surface more than the indentation before its centre touches would press there
    (a shoulder beside a short neck): a collision.
    """
    return _off_target_rows(poses, [i])[0]


def _off_target_rows(poses, rows):
    """Return ``_off_target`` of the poses ``rows`` (list of Rejection or None)."""
    flags, closed, labels = poses.flags, poses.closed, poses.labels
    target = flags.surface_id[rows][:, None]
    # The pads that must land on the target: (m, 2) bool.
    pads = np.stack([np.ones(len(target), dtype=bool), flags.both_pads_on_target[rows]],
                    axis=1)
    off_touch = ((labels[closed.touch_face[rows]] != target) & pads).any(axis=1)
    off_centre = ((labels[closed.center_face[rows]] != target) & pads).any(axis=1)
    shoulder = ((closed.center_gap[rows] > poses.gripper.indentation_depth)
                & (labels[closed.touch_face[rows]] != target) & pads).any(axis=1)
    edge = flags.edge_contact[rows]
    free = flags.any_region[rows]
    reasons = np.full(len(target), None, dtype=object)
    reasons[~free & edge & off_touch] = Rejection.OFF_SURFACE
    reasons[~free & ~edge & off_centre] = Rejection.OFF_SURFACE
    reasons[~free & ~edge & shoulder] = Rejection.COLLISION
    return reasons.tolist()


def _curvature(poses, i):
    """Reject a target sharper than ``max_curvature`` where a pad centre touches it."""
    return _curvature_rows(poses, [i])[0]


def _curvature_rows(poses, rows):
    """Return ``_curvature`` of the poses ``rows`` (list of Rejection or None)."""
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    reasons = [None] * len(rows)
    both = poses.flags.both_pads_on_target[rows]
    targets = poses.flags.surface_id[rows]
    # The pad centre hits of every pose on one region: one curvature call.
    for target in np.unique(targets[both]).tolist():
        picked = np.flatnonzero(both & (targets == target))
        k1 = np.asarray(principal_curvatures_at(
            poses.graspable.regions[target], poses.frames.points[rows[picked]].reshape(-1, 3))[0],
            dtype=np.float64).reshape(-1, 2)
        sharp = ~np.isfinite(k1).all(axis=1) | (k1 > poses.options.max_curvature).any(axis=1)
        for k in picked[sharp].tolist():
            reasons[k] = Rejection.CURVATURE
    return reasons


def _collision(poses, i):
    """Reject a finger (with its sweep) or the palm (with its corridor) meeting the mesh."""
    return _collision_rows(poses, [i])[0]


def _collision_rows(poses, rows):
    """Return ``_collision`` of the poses ``rows`` (list of Rejection or None), in batches."""
    geometry = poses.graspable.geometry
    options = poses.options
    clearance = (poses.gripper.indentation_depth if options.clearance is None
                 else options.clearance)
    length = geometry.diagonal if options.approach_length is None else options.approach_length
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    reasons = [None] * len(rows)

    def check(lo, hi):
        picked = rows[lo:hi]
        parts = geometry.collisions(poses.gripper, poses.closed.position[picked],
                                    poses.rotations[picked], poses.closed.width[picked],
                                    clearance, length)
        for k, (i, part) in enumerate(zip(picked.tolist(), parts), start=lo):
            if part:
                poses.collision[i] = part
                reasons[k] = Rejection.COLLISION

    in_batches(len(rows), poses.deadline, 'collision checking', check, COLLISION_BATCH_FIRST)
    return reasons


def _path(poses, i):
    """Reject an open gripper meeting the object on its approach (unless ``path_implied``)."""
    standoff = poses.options.path_standoff
    gripper = poses.gripper
    width = float(poses.closed.width[i])
    if standoff is None or path_implied(gripper, width):
        return None
    if approach.path_meets((poses.graspable.geometry,), gripper, poses.closed.position[i],
                           poses.rotations[i], width, clearance=gripper.pregrasp_clearance,
                           standoff=standoff, include_palm=False):
        return Rejection.PATH
    return None


def _squeeze(poses, i):
    """Reject pads whose squeeze pushes the object along them (``PoseOptions.squeeze``)."""
    if not poses.options.squeeze:
        return None
    return squeeze_rejection(poses.graspable.geometry.scene, poses.gripper,
                             poses.closed.position[i], poses.rotations[i],
                             float(poses.closed.width[i]), poses.closed.touch_face[i])


def _support(poses, i):
    """Reject a gripper coming within ``support_clearance`` of the support plane."""
    return _support_rows(poses, [i])[0]


def _support_rows(poses, rows):
    """
    Return ``_support`` of the poses ``rows`` (list of Rejection or None).

    ``support.path_support_clearances`` of the closed pose, the open pose and the pre-grasp
    pose ``PoseOptions.path_standoff`` back (the selection's ``rejected_support`` with the
    same arguments: a pose rejected here would be rejected there, its patches unpressed).
    """
    plane = poses.options.support
    if plane is None:
        return [None] * len(rows)
    gripper = poses.gripper
    standoff = poses.options.path_standoff
    clearances = path_support_clearances(
        plane, gripper, poses.closed.position[rows], poses.rotations[rows],
        poses.closed.width[rows], clearance=gripper.pregrasp_clearance,
        standoff=0.0 if standoff is None else standoff)
    return _reasons(clearances < gripper.support_clearance, Rejection.SUPPORT)


def _reasons(rejected, reason):
    """Return ``reason`` where ``rejected`` (m,) bool is True, else None (a list)."""
    return [reason if r else None for r in np.asarray(rejected, dtype=bool).tolist()]


# The built-in pose checks, in the order they run (``rejections.POSE_CHECKS``), with the
# versions of them that check many poses in one call where there is one.
for _name, _run, _rows in (
        ('off_surface', _off_surface, _off_surface_rows), ('opening', _opening, _opening_rows),
        ('stroke', _stroke, _stroke_rows), ('off_target', _off_target, _off_target_rows),
        ('curvature', _curvature, _curvature_rows), ('collision', _collision, _collision_rows),
        ('path', _path, None), ('squeeze', _squeeze, None),
        ('support', _support, _support_rows)):
    POSE_CHECKS.register(_name, PoseCheck('', _run, _run.__doc__.strip().split('\n')[0],
                                          rows=_rows))


def path_implied(gripper, width):
    """
    Return True when the grasp-pose collision check already proves the approach path free.

    True when ``pregrasp_clearance >= indentation_depth`` and the open fingers' cross-section
    (opening ``width + 2 pregrasp_clearance``) lies inside the palm's; the argument is in
    docs/executable_grasps.md ("Approach path").
    """
    if gripper.pregrasp_clearance < gripper.indentation_depth:
        return False
    opening = min(width + 2.0 * gripper.pregrasp_clearance, gripper.max_opening)
    return (gripper.finger_width <= gripper.palm_depth
            and 0.5 * opening + gripper.finger_thickness <= 0.5 * gripper.palm_width)
