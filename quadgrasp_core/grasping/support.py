"""
The support plane: the table under the object and the gripper's clearance above it (no ROS).

Part of the executable-grasp rules (``reach`` gathers them; see
``docs/executable_grasps.md`` for the rules and their defaults). The plane itself is a scene
input (``scene.SupportPlane``); ``gripper_box_corners`` gives the corners of the pads, fingers
and palm of a grasp pose; ``support_clearances`` and ``path_support_clearances`` the height of
the lowest corner above the plane (at a pose, and exactly over the whole approach and
closing); ``support_ok`` the margin.

Conventions (those of ``gripper.py``): SI units; a grasp pose is ``position`` (3,) metres and
``rotation`` (3, 3) float64 whose columns are the gripper x, y, z axes in the object (mesh)
frame; +z is the approach direction (palm towards object), +y the closing direction (from the
pad at -y towards the pad at +y), x = y cross z. With an opening ``w`` (the distance between
the pad faces), in the gripper frame:

- pads: rectangles x in [-pad_width/2, pad_width/2], y = -+w/2, z in
  [-pad_length/2, pad_length/2];
- fingers: boxes x in [-finger_width/2, finger_width/2], y in [-(w/2 + finger_thickness), -w/2]
  (and the mirror image at +y), z in [palm_z, fingertip_z] with fingertip_z = pad_length/2 and
  palm_z = pad_length/2 - finger_depth;
- palm: box x in [-palm_depth/2, palm_depth/2], y in [-palm_width/2, palm_width/2], z in
  [palm_z - palm_thickness, palm_z].
"""

import numpy as np
from quadgrasp_core.arrays import per_grasp, poses, scalar
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.approach import DEFAULT_PREGRASP_CLEARANCE, DEFAULT_STANDOFF
from quadgrasp_core.scene import SupportPlane
from quadgrasp_core.vectors import check_finite, float_array

__all__ = ['DEFAULT_SUPPORT_MARGIN', 'GRIPPER_PARTS', 'gripper_box_corners',
           'path_support_clearances', 'support_clearances', 'support_ok']

#: Least clearance, metres, of every gripper corner above the support plane along the whole
#: motion (table-plane fit error of a depth camera plus arm positioning error: a few mm).
DEFAULT_SUPPORT_MARGIN = 0.005

#: Part order of ``gripper_box_corners`` (axis 1 of its result).
GRIPPER_PARTS = ('pad_-y', 'pad_+y', 'finger_-y', 'finger_+y', 'palm')

# Corner k of a box has the bits (k >> 2, k >> 1, k) & 1 along (x, y, z): 0 = low, 1 = high.
_CORNER_BITS = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)],
                        dtype=np.float64)


# ---- gripper corners and support clearance -----------------------------------------------

def _part_bounds(gripper, openings):
    """Return ``low, high`` (n, 5, 3): the part boxes of ``GRIPPER_PARTS`` in the gripper frame."""
    n = len(openings)
    half = 0.5 * openings
    low = np.empty((n, 5, 3))
    high = np.empty((n, 5, 3))
    tip, palm = gripper.fingertip_z, gripper.palm_z
    # Pads: rectangles on the inner finger faces (zero thickness along y).
    low[:, 0:2, 0], high[:, 0:2, 0] = -0.5 * gripper.pad_width, 0.5 * gripper.pad_width
    low[:, 0:2, 2], high[:, 0:2, 2] = -0.5 * gripper.pad_length, 0.5 * gripper.pad_length
    low[:, 0, 1] = high[:, 0, 1] = -half
    low[:, 1, 1] = high[:, 1, 1] = half
    # Fingers.
    low[:, 2:4, 0], high[:, 2:4, 0] = -0.5 * gripper.finger_width, 0.5 * gripper.finger_width
    low[:, 2:4, 2], high[:, 2:4, 2] = palm, tip
    low[:, 2, 1], high[:, 2, 1] = -(half + gripper.finger_thickness), -half
    low[:, 3, 1], high[:, 3, 1] = half, half + gripper.finger_thickness
    # Palm.
    low[:, 4] = (-0.5 * gripper.palm_depth, -0.5 * gripper.palm_width,
                 palm - gripper.palm_thickness)
    high[:, 4] = (0.5 * gripper.palm_depth, 0.5 * gripper.palm_width, palm)
    return low, high


def _corners(gripper, positions, rotations, openings, offsets):
    """Return the (n, 5, 8, 3) corners of checked inputs (see ``gripper_box_corners``)."""
    low, high = _part_bounds(gripper, openings)
    low[:, :, 2] -= offsets[:, None]
    high[:, :, 2] -= offsets[:, None]
    local = low[:, :, None, :] + (high - low)[:, :, None, :] * _CORNER_BITS
    n = len(positions)
    world = np.matmul(local.reshape(n, 40, 3), rotations.transpose(0, 2, 1))
    world += positions[:, None, :]
    return world.reshape(n, 5, 8, 3)


def gripper_box_corners(gripper, positions, rotations, widths, approach_offsets=None):
    """
    Return the corners of the pads, fingers and palm of each grasp pose, object frame.

    Parameters
    ----------
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions.
    positions : (n, 3) float64, metres
        Grasp centres (midway between the pad centres).
    rotations : (n, 3, 3) float64
        Gripper axes x, y, z as columns.
    widths : (n,) float64, metres, >= 0 (or one number for all)
        Opening: distance between the pad faces (not capped at ``max_opening``).
    approach_offsets : (n,) float64, metres, >= 0 (or one number), optional
        Distance the gripper is moved back along its -z axis (0: at the grasp pose; the
        standoff: at the pre-grasp pose). Default 0.

    Returns
    -------
    (n, 5, 8, 3) float64, metres
        Axis 1: the parts in the order of ``GRIPPER_PARTS``: pad at -y, pad at +y, finger at
        -y, finger at +y, palm (module docstring for their boxes). The pads are rectangles:
        boxes of zero thickness along y, so their corners come in equal pairs. Axis 2: corner k
        lies at the low (0) or high (1) end of the box along gripper x, y, z according to the
        bits (k >> 2 & 1, k >> 1 & 1, k & 1).

    """
    positions, rotations = poses(positions, rotations)
    n = len(positions)
    widths = per_grasp('widths', widths, n)
    offsets = per_grasp('approach_offsets', 0.0 if approach_offsets is None
                        else approach_offsets, n)
    return _corners(gripper, positions, rotations, widths, offsets)


def support_clearances(plane, corners):
    """
    Return the signed height of each grasp's lowest corner above the support plane.

    Parameters
    ----------
    plane : SupportPlane
        In the frame of the corners.
    corners : (n, ..., 3) float64, metres
        Corners per grasp, any number of them (e.g. ``gripper_box_corners`` (n, 5, 8, 3), or
        several gripper configurations stacked as (n, m, 5, 8, 3)).

    Returns
    -------
    (n,) float64, metres
        Least signed distance over each grasp's corners; negative below the plane.

    """
    if not isinstance(plane, SupportPlane):
        raise ParameterError(f'plane must be a SupportPlane, got {type(plane).__name__}')
    corners = float_array('corners', corners)
    if corners.ndim < 2 or corners.shape[-1] != 3:
        raise ParameterError(f'corners must have shape (n, ..., 3), got {corners.shape}')
    check_finite('corners', corners)
    n = corners.shape[0]
    if n == 0:
        return np.zeros(0)
    heights = corners.reshape(n, -1, 3) @ plane.normal_vector
    return heights.min(axis=1) + plane.offset


def path_support_clearances(plane, gripper, positions, rotations, widths,
                            clearance=DEFAULT_PREGRASP_CLEARANCE, standoff=DEFAULT_STANDOFF):
    """
    Return each grasp's least corner height above the support plane over its whole motion.

    The motion: the gripper, open at ``o = min(width + 2 clearance, max_opening)``, translates
    along +z from the pre-grasp pose (``standoff`` back along -z) to the grasp pose, then
    closes to ``width``. The result is exact, from three configurations: open at the
    pre-grasp pose, open at the grasp pose, closed at the grasp pose.

    Why three suffice. Along the approach, at path parameter t in [0, 1] every point of the
    gripper is ``q - t s z`` for its point ``q`` at the grasp pose, so the height of corner k
    above the plane is ``h_k(t) = h_k(0) - t s (n . z)``: affine in t. The height of the
    lowest point of the gripper is the least over its corners (each part is a box: a linear
    function over a box is least at a corner), ``m(t) = min_k h_k(t)``, a minimum of affine
    functions, hence concave; a concave function on an interval is least at one of its ends,
    t = 0 or t = 1. While closing at the grasp pose, the corners' y coordinates are affine in
    the opening, so the same argument puts the least height at the opening ``o`` or ``width``.
    The lowest point of the whole motion is therefore the least corner of those three
    configurations. (Nothing is assumed about n . z: approaching downwards, the grasp pose
    is the lowest; upwards, the pre-grasp pose.)

    Parameters
    ----------
    plane : SupportPlane
        In the frame of the poses (the mesh frame).
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions.
    positions : (n, 3) float64, metres
        Grasp centres.
    rotations : (n, 3, 3) float64
        Grasp rotations (gripper axes as columns).
    widths : (n,) float64, metres, >= 0 (or one number)
        Opening of each grasp (distance between the pad faces at contact).
    clearance : float, metres, >= 0
        Extra opening per side on the path; default ``DEFAULT_PREGRASP_CLEARANCE`` (5 mm).
    standoff : float, metres, >= 0
        Pre-grasp distance behind the grasp pose; default ``DEFAULT_STANDOFF`` (0.1 m).

    Returns
    -------
    (n,) float64, metres
        Signed height of the lowest gripper corner above the plane (negative: below it).
        Compare with ``support_ok``.

    """
    if not isinstance(plane, SupportPlane):
        raise ParameterError(f'plane must be a SupportPlane, got {type(plane).__name__}')
    positions, rotations = poses(positions, rotations)
    n = len(positions)
    widths = per_grasp('widths', widths, n)
    clearance = scalar('clearance', clearance)
    standoff = scalar('standoff', standoff)
    if n == 0:
        return np.zeros(0)
    opened = np.minimum(widths + 2.0 * clearance, gripper.max_opening)
    # The plane normal in each gripper frame: the height of a gripper-frame point q is
    # base + local . q, so a box's lowest corner takes the smaller end along each axis.
    local = np.matmul(plane.normal_vector, rotations)  # (n, 3): n . x, n . y, n . z
    base = positions @ plane.normal_vector + plane.offset
    lowest = np.full(n, np.inf)
    for openings, offset in ((widths, 0.0), (opened, 0.0), (opened, standoff)):
        low, high = _part_bounds(gripper, openings)
        along = local[:, None, :]
        least = np.minimum(low * along, high * along).sum(axis=2).min(axis=1)
        lowest = np.minimum(lowest, least - offset * local[:, 2])
    return base + lowest


def support_ok(clearances, margin=DEFAULT_SUPPORT_MARGIN):
    """
    Return which grasps keep every gripper corner at least ``margin`` above the support plane.

    Parameters
    ----------
    clearances : (n,) float64, metres
        From ``path_support_clearances`` (or ``support_clearances``).
    margin : float, metres, >= 0
        Least accepted clearance; default ``DEFAULT_SUPPORT_MARGIN`` (5 mm).

    Returns
    -------
    (n,) bool
        ``clearances >= margin``.

    """
    clearances = float_array('clearances', clearances)
    if clearances.ndim != 1:
        raise ParameterError(f'clearances must have shape (n,), got {clearances.shape}')
    check_finite('clearances', clearances)
    return clearances >= scalar('margin', margin)
