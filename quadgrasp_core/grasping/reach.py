"""
Executable grasps: support plane, approach cone, approach path and stroke margin (no ROS).

Pure functions over arrays that decide whether a planned grasp can be executed by a robot
arm, beyond the grasp itself being stable and collision free at its pose (see
``docs/executable_grasps.md`` for the rules and their defaults).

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

The approach path is the straight translation along +z from the pre-grasp pose, ``standoff``
metres back along -z, to the grasp pose, with the gripper open at ``width + 2 * clearance``
(capped at ``max_opening``); at the grasp pose the fingers then close to ``width``.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError

__all__ = ['DEFAULT_APPROACH_CONE', 'DEFAULT_PREGRASP_CLEARANCE', 'DEFAULT_STANDOFF',
           'DEFAULT_SUPPORT_MARGIN', 'GRIPPER_PARTS', 'PATH_PARTS', 'Box', 'SupportPlane',
           'approach_angles', 'approach_direction_from_vector', 'approach_path_box_arrays',
           'approach_path_boxes', 'gripper_box_corners', 'lowest_support_plane',
           'path_collides', 'path_collisions',
           'path_support_clearances', 'stroke_ok', 'support_clearances', 'support_ok',
           'support_plane_from_coefficients', 'within_approach_cone']

#: Least clearance, metres, of every gripper corner above the support plane along the whole
#: motion (table-plane fit error of a depth camera plus arm positioning error: a few mm).
DEFAULT_SUPPORT_MARGIN = 0.005
#: Extra opening per side, metres, of the open gripper on the approach path (object pose error
#: of the perception plus arm path error); the pre-grasp opening is width + 2 * this.
DEFAULT_PREGRASP_CLEARANCE = 0.005
#: Distance, metres, of the pre-grasp pose behind the grasp pose along -z (the usual 10 cm
#: approach of pick pipelines: longer than the fingers, so the fingers start outside).
DEFAULT_STANDOFF = 0.10
#: Default half-angle, radians, of the approach cone about a requested approach direction.
DEFAULT_APPROACH_CONE = math.radians(45.0)

#: Part order of ``gripper_box_corners`` (axis 1 of its result).
GRIPPER_PARTS = ('pad_-y', 'pad_+y', 'finger_-y', 'finger_+y', 'palm')
#: Part order of ``approach_path_boxes``.
PATH_PARTS = ('finger_-y', 'finger_+y', 'palm')

# Corner k of a box has the bits (k >> 2, k >> 1, k) & 1 along (x, y, z): 0 = low, 1 = high.
_CORNER_BITS = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)],
                        dtype=np.float64)


# ---- input checks ------------------------------------------------------------------------

def _float_array(name, value):
    """Return ``value`` as a float64 array; raise ``ParameterError`` when it is not numeric."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ParameterError(f'{name} must be numeric, got {value!r}') from error


def _finite(name, array):
    """Raise ``ParameterError`` when ``array`` has a NaN or infinite entry."""
    if not np.all(np.isfinite(array)):
        raise ParameterError(f'{name} must be finite (no NaN or inf), got {array!r}')


def _scalar(name, value, minimum=0.0, maximum=math.inf):
    """Return ``value`` as a finite float in [minimum, maximum]."""
    array = _float_array(name, value)
    if array.shape != ():
        raise ParameterError(f'{name} must be a single number, got shape {array.shape}')
    number = float(array)
    if not math.isfinite(number) or not minimum <= number <= maximum:
        raise ParameterError(f'{name} must be a finite number in [{minimum}, {maximum}], '
                             f'got {value!r}')
    return number


def _vector3(name, value):
    """Return ``value`` as a finite (3,) float64 array."""
    array = _float_array(name, value)
    if array.shape != (3,):
        raise ParameterError(f'{name} must have shape (3,), got {array.shape}')
    _finite(name, array)
    return array


def _unit(name, value):
    """Return ``value`` (3,) divided by its length; raise for a zero vector."""
    vector = _vector3(name, value)
    scale = float(np.max(np.abs(vector)))
    if scale == 0.0:
        raise ParameterError(f'{name} must not be the zero vector: send a direction such as '
                             '(0, 0, -1)')
    vector = vector / scale
    return vector / math.sqrt(float(vector @ vector))


def _rotation_stack(name, rotations):
    """Return finite proper rotations (n, 3, 3); raise ``ParameterError`` otherwise."""
    rotations = _float_array(name, rotations)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
        raise ParameterError(f'{name} must have shape (n, 3, 3), got {rotations.shape}')
    _finite(name, rotations)
    if len(rotations):
        gram = np.matmul(rotations.transpose(0, 2, 1), rotations)
        error = np.abs(gram - np.eye(3)).max(axis=(1, 2))
        tolerance = tolerances.ROTATION_ORTHONORMAL
        bad = np.flatnonzero((error > tolerance) | (np.linalg.det(rotations) <= 0.0))
        if len(bad):
            raise ParameterError(
                f'{name}[{bad[0]}] is not a rotation matrix (orthonormal columns x, y, z with '
                f'det +1, within {tolerance}): {rotations[bad[0]].tolist()}')
    return rotations


def _rotation(name, rotation):
    """Return one finite proper rotation (3, 3)."""
    rotation = _float_array(name, rotation)
    if rotation.shape != (3, 3):
        raise ParameterError(f'{name} must have shape (3, 3), got {rotation.shape}')
    return _rotation_stack(name, rotation[None])[0]


def _poses(positions, rotations):
    """Return ``positions (n, 3)`` and ``rotations (n, 3, 3)``, checked and consistent."""
    positions = _float_array('positions', positions)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ParameterError(f'positions must have shape (n, 3), got {positions.shape}')
    _finite('positions', positions)
    rotations = _rotation_stack('rotations', rotations)
    if len(rotations) != len(positions):
        raise ParameterError(f'positions ({len(positions)}) and rotations ({len(rotations)}) '
                             'must have the same number of grasps')
    return positions, rotations


def _per_grasp(name, value, n, minimum=0.0):
    """Return ``value`` as finite (n,) float64 >= minimum; a single number is broadcast."""
    array = _float_array(name, value)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ParameterError(f'{name} must be one number or have shape ({n},), '
                             f'got {array.shape}')
    _finite(name, array)
    if n and array.min() < minimum:
        raise ParameterError(f'{name} must be >= {minimum} m, got {array.min()!r} '
                             f'at index {int(np.argmin(array))}')
    return array


# ---- support plane -----------------------------------------------------------------------

def _plane_coefficients(coefficients):
    """Return checked (4,) coefficients and whether they are all zero."""
    array = _float_array('support plane coefficients', coefficients)
    if array.shape != (4,):
        raise ParameterError('support plane coefficients must be (a, b, c, d) of '
                             f'a x + b y + c z + d = 0, shape (4,), got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ParameterError(f'support plane coefficients {tuple(array.tolist())} must be '
                             'finite (no NaN or inf)')
    return array, not np.any(array)


@dataclasses.dataclass(frozen=True)
class SupportPlane:
    """
    The plane the object rests on (a table): points p with ``normal . p + offset = 0``.

    Build it with ``SupportPlane(normal, offset)`` or ``SupportPlane.from_coefficients``; the
    normal is made unit length (and the offset divided by the same length) on creation.

    Attributes
    ----------
    normal : tuple of 3 float, unit
        Plane normal, pointing into free space (away from the table, e.g. (0, 0, 1)).
    offset : float, metres
        ``d`` of the unit-normal equation: the plane is at distance ``-offset`` from the
        origin along ``normal``.

    """

    normal: tuple
    offset: float

    def __post_init__(self):
        """Check and normalise the coefficients; raise ``ParameterError`` for bad ones."""
        normal = _float_array('support plane normal', self.normal)
        if normal.shape != (3,):
            raise ParameterError(
                f'support plane normal must have shape (3,), got {normal.shape}')
        offset = _float_array('support plane offset', self.offset)
        if offset.shape != ():
            raise ParameterError(
                f'support plane offset must be a single number, got shape {offset.shape}')
        coefficients, all_zero = _plane_coefficients(np.append(normal, offset))
        if all_zero:
            raise ParameterError(
                'support plane coefficients are all zero: that is no plane; send the normal '
                '(a, b, c) pointing into free space and d, e.g. (0, 0, 1, -table_height), or '
                'use support_plane_from_coefficients, which reads all zeros as "no plane"')
        scaled = coefficients / np.max(np.abs(coefficients))  # no overflow for huge values
        length = math.sqrt(float(scaled[:3] @ scaled[:3]))
        if length < tolerances.PLANE_MIN_RELATIVE_NORMAL:
            raise ParameterError(
                f'support plane coefficients {tuple(coefficients.tolist())}: the normal '
                '(a, b, c) is zero (or negligible next to d), so a x + b y + c z + d = 0 has no '
                'point; send the normal pointing into free space, e.g. (0, 0, 1, '
                '-table_height), or all zeros for no support plane')
        scaled = scaled / length
        object.__setattr__(self, 'normal', tuple(float(v) for v in scaled[:3]))
        object.__setattr__(self, 'offset', float(scaled[3]))

    @classmethod
    def from_coefficients(cls, coefficients):
        """
        Return the plane a x + b y + c z + d = 0 of ``coefficients`` (a, b, c, d).

        (a, b, c) is the normal pointing into free space (any non-zero length). Raises
        ``ParameterError`` for NaN or inf, for all zeros (see
        ``support_plane_from_coefficients``) and for a zero normal with non-zero d.
        """
        array, _ = _plane_coefficients(coefficients)
        return cls(tuple(array[:3].tolist()), float(array[3]))

    @property
    def normal_vector(self):
        """Return the unit normal as a (3,) float64 array (a copy)."""
        return np.array(self.normal, dtype=np.float64)

    @property
    def coefficients(self):
        """Return (a, b, c, d) with unit (a, b, c) as a (4,) float64 array."""
        return np.array(self.normal + (self.offset,), dtype=np.float64)

    @property
    def point(self):
        """Return the point of the plane nearest the origin, (3,) float64, metres."""
        return -self.offset * self.normal_vector

    def signed_distances(self, points):
        """
        Return the signed distances of points above the plane (positive in free space).

        Parameters
        ----------
        points : (..., 3) float64, metres
            Points in the frame of the plane.

        Returns
        -------
        (...) float64, metres

        """
        points = _float_array('points', points)
        if points.ndim == 0 or points.shape[-1] != 3:
            raise ParameterError(f'points must have shape (..., 3), got {points.shape}')
        return points @ self.normal_vector + self.offset

    def transformed(self, translation, rotation):
        """
        Return this plane moved by the rigid motion p' = rotation @ p + translation.

        Use it to change frames: when the plane is given in frame A and ``rotation``,
        ``translation`` map A coordinates to B coordinates, the result is the plane in B.
        With the mesh pose (t, R) in the header frame (p_header = R p_mesh + t) the plane of
        the header frame goes to the mesh frame with ``expressed_in(t, R)``, which is
        ``transformed(-R.T @ t, R.T)``.

        Parameters
        ----------
        translation : (3,) float64, metres
            Where the motion takes the origin.
        rotation : (3, 3) float64
            Proper rotation matrix of the motion.

        Returns
        -------
        SupportPlane
            Normal ``rotation @ n``, offset ``d - (rotation @ n) . translation``.

        """
        translation = _vector3('translation', translation)
        rotation = _rotation('rotation', rotation)
        normal = rotation @ self.normal_vector
        return SupportPlane(tuple(normal.tolist()), self.offset - float(normal @ translation))

    def expressed_in(self, frame_position, frame_rotation):
        """
        Return this plane in the coordinates of a frame whose pose in the current frame is given.

        Parameters
        ----------
        frame_position : (3,) float64, metres
            Origin of the new frame in the current frame (e.g. the mesh position in the
            header frame).
        frame_rotation : (3, 3) float64
            Axes of the new frame as columns, in the current frame.

        Returns
        -------
        SupportPlane

        """
        frame_position = _vector3('frame_position', frame_position)
        frame_rotation = _rotation('frame_rotation', frame_rotation)
        return self.transformed(-frame_rotation.T @ frame_position, frame_rotation.T)


def support_plane_from_coefficients(coefficients):
    """
    Return the ``SupportPlane`` of (a, b, c, d), or None when the coefficients mean "no plane".

    All four zero, or an empty sequence (an unset message field or ROS parameter), mean no
    support plane. Otherwise as ``SupportPlane.from_coefficients``: NaN, inf and a zero normal
    with non-zero d raise ``ParameterError``.

    Parameters
    ----------
    coefficients : (4,) or (0,) float64
        a x + b y + c z + d = 0, (a, b, c) pointing into free space, metres for d / |(a, b, c)|.

    Returns
    -------
    SupportPlane or None

    """
    array = _float_array('support plane coefficients', coefficients)
    if array.shape == (0,):
        return None
    array, all_zero = _plane_coefficients(array)
    if all_zero:
        return None
    return SupportPlane.from_coefficients(array)


def lowest_support_plane(vertices, up=(0.0, 0.0, 1.0)):
    """
    Return the plane normal to ``up`` through the lowest vertex: the object resting on a table.

    Parameters
    ----------
    vertices : (n, 3) float64, metres, n >= 1
        Object vertices (mesh frame).
    up : (3,) float64
        Direction of free space, any non-zero length; default +z (a horizontal table under a
        z-up mesh).

    Returns
    -------
    SupportPlane
        Normal ``up`` (unit), touching the vertex with the least ``vertex . up``.

    """
    vertices = _float_array('vertices', vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ParameterError(f'vertices must have shape (n, 3), n >= 1, got {vertices.shape}')
    _finite('vertices', vertices)
    up = _unit('up', up)
    return SupportPlane(tuple(up.tolist()), -float((vertices @ up).min()))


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
    positions, rotations = _poses(positions, rotations)
    n = len(positions)
    widths = _per_grasp('widths', widths, n)
    offsets = _per_grasp('approach_offsets', 0.0 if approach_offsets is None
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
    corners = _float_array('corners', corners)
    if corners.ndim < 2 or corners.shape[-1] != 3:
        raise ParameterError(f'corners must have shape (n, ..., 3), got {corners.shape}')
    _finite('corners', corners)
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
    positions, rotations = _poses(positions, rotations)
    n = len(positions)
    widths = _per_grasp('widths', widths, n)
    clearance = _scalar('clearance', clearance)
    standoff = _scalar('standoff', standoff)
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
    clearances = _float_array('clearances', clearances)
    if clearances.ndim != 1:
        raise ParameterError(f'clearances must have shape (n,), got {clearances.shape}')
    _finite('clearances', clearances)
    return clearances >= _scalar('margin', margin)


# ---- approach cone -----------------------------------------------------------------------

def approach_direction_from_vector(vector):
    """
    Return the unit approach direction of ``vector``, or None for the zero vector (no request).

    Parameters
    ----------
    vector : (3,) float64
        Requested direction of gripper travel (the sense of the gripper's +z axis, e.g.
        (0, 0, -1) for top-down grasps under a z-up frame), any length; all zero: none.

    Returns
    -------
    (3,) float64 unit, or None

    """
    vector = _vector3('approach direction', vector)
    if not np.any(vector):
        return None
    return _unit('approach direction', vector)


def approach_angles(rotations, direction):
    """
    Return the angle between each grasp's approach axis and a requested approach direction.

    Parameters
    ----------
    rotations : (n, 3, 3) float64
        Grasp rotations; their +z columns are the approach axes.
    direction : (3,) float64
        Requested direction of travel, same frame as ``rotations``, any non-zero length (a
        zero vector raises ``ParameterError``; see ``approach_direction_from_vector`` for
        turning an unset all-zero field into None).

    Returns
    -------
    (n,) float64, radians in [0, pi]
        0: approaching exactly along ``direction``; pi: exactly against it.

    """
    rotations = _rotation_stack('rotations', rotations)
    direction = _unit('approach direction', direction)
    approach = rotations[:, :, 2]
    cosine = approach @ direction
    sine = np.linalg.norm(np.cross(approach, direction), axis=1)
    return np.arctan2(sine, cosine)  # accurate near 0 and pi, unlike arccos


def within_approach_cone(rotations, direction, max_angle=DEFAULT_APPROACH_CONE):
    """
    Return which grasps approach within ``max_angle`` of ``direction``.

    Parameters
    ----------
    rotations : (n, 3, 3) float64
        Grasp rotations; their +z columns are the approach axes.
    direction : (3,) float64 or None
        Requested direction of travel (``approach_angles``); None: no request, every grasp
        is within.
    max_angle : float, radians in [0, pi]
        Half-angle of the cone (inclusive); default ``DEFAULT_APPROACH_CONE`` (45 deg).

    Returns
    -------
    (n,) bool

    """
    max_angle = _scalar('max_angle', max_angle, 0.0, math.pi)
    if direction is None:
        return np.ones(len(_rotation_stack('rotations', rotations)), dtype=bool)
    return approach_angles(rotations, direction) <= max_angle


# ---- approach path -----------------------------------------------------------------------

class Box(NamedTuple):
    """An oriented box of the approach path (``approach_path_boxes``)."""

    #: Part name, one of ``PATH_PARTS``.
    part: str
    #: (3,) float64, metres: half extents along the box axes.
    half_extents: np.ndarray
    #: (3,) float64, metres: centre, object frame.
    centre: np.ndarray
    #: (3, 3) float64: box axes as columns, object frame (the grasp rotation).
    rotation: np.ndarray


def approach_path_box_arrays(gripper, positions, rotations, widths,
                             clearance=DEFAULT_PREGRASP_CLEARANCE, standoff=DEFAULT_STANDOFF):
    """
    Return the approach-path boxes of many grasps as arrays (see ``approach_path_boxes``).

    Parameters
    ----------
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions.
    positions : (n, 3) float64, metres
        Grasp centres, object frame.
    rotations : (n, 3, 3) float64
        Grasp rotations (gripper axes as columns); also the axes of every box of that grasp.
    widths : (n,) float64, metres, >= 0 (or one number)
        Opening of each grasp (distance between the pad faces at contact).
    clearance : float, metres, >= 0
        Extra opening per side; default ``DEFAULT_PREGRASP_CLEARANCE`` (5 mm).
    standoff : float, metres, >= 0
        Pre-grasp distance; default ``DEFAULT_STANDOFF`` (0.1 m).

    Returns
    -------
    half_extents : (n, 3, 3) float64, metres
        Per grasp, per part of ``PATH_PARTS``, the half extents along the box axes.
    centres : (n, 3, 3) float64, metres
        Per grasp, per part, the box centre in the object frame.

    """
    positions, rotations = _poses(positions, rotations)
    widths = _per_grasp('widths', widths, len(positions))
    return _path_box_arrays(gripper, positions, rotations, widths,
                            _scalar('clearance', clearance), _scalar('standoff', standoff))


def _path_box_arrays(gripper, positions, rotations, widths, clearance, standoff):
    """Return ``approach_path_box_arrays`` of checked inputs."""
    n = len(positions)
    half_open = 0.5 * np.minimum(widths + 2.0 * clearance, gripper.max_opening)
    tip, palm = gripper.fingertip_z, gripper.palm_z
    half_extents = np.empty((n, 3, 3))
    half_extents[:, 0:2] = (0.5 * gripper.finger_width, 0.5 * gripper.finger_thickness,
                            0.5 * (tip - palm + standoff))
    half_extents[:, 2] = (0.5 * gripper.palm_depth, 0.5 * gripper.palm_width,
                          0.5 * (gripper.palm_thickness + standoff))
    local = np.zeros((n, 3, 3))
    finger_y = half_open + 0.5 * gripper.finger_thickness
    local[:, 0, 1], local[:, 1, 1] = -finger_y, finger_y
    local[:, 0:2, 2] = 0.5 * (tip + palm - standoff)
    local[:, 2, 2] = palm - half_extents[:, 2, 2]
    centres = positions[:, None, :] + np.matmul(local, rotations.transpose(0, 2, 1))
    return half_extents, centres


def approach_path_boxes(gripper, position, rotation, width, clearance=DEFAULT_PREGRASP_CLEARANCE,
                        standoff=DEFAULT_STANDOFF):
    """
    Return the boxes the open gripper sweeps from the pre-grasp pose to the grasp pose.

    The gripper is open at ``o = min(width + 2 clearance, max_opening)`` and translates along
    its +z axis from ``standoff`` behind the grasp pose to it. A box translated along one of its
    own axes sweeps exactly a longer box, so each part gives one box: the fingers (pads
    included: on the path the open pads must not touch the object at all) over
    y in [-(o/2 + finger_thickness), -o/2] (mirrored at +y), z in
    [palm_z - standoff, fingertip_z]; the palm over z in
    [palm_z - palm_thickness - standoff, palm_z]. The closing at the grasp pose is not part
    of the path (the collision check at the grasp pose sweeps the fingers across it).

    Parameters
    ----------
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions.
    position : (3,) float64, metres
        Grasp centre, object frame.
    rotation : (3, 3) float64
        Grasp rotation (gripper axes as columns).
    width : float, metres, >= 0
        Opening of the grasp (distance between the pad faces at contact).
    clearance : float, metres, >= 0
        Extra opening per side; default ``DEFAULT_PREGRASP_CLEARANCE`` (5 mm).
    standoff : float, metres, >= 0
        Pre-grasp distance; default ``DEFAULT_STANDOFF`` (0.1 m).

    Returns
    -------
    list of Box
        In the order of ``PATH_PARTS`` (finger at -y, finger at +y, palm); the boxes' axes are
        the columns of ``rotation``.

    """
    position = _vector3('position', position)
    rotation = _rotation('rotation', rotation)
    half_extents, centres = _path_box_arrays(
        gripper, position[None], rotation[None], np.array([_scalar('width', width)]),
        _scalar('clearance', clearance), _scalar('standoff', standoff))
    return [Box(part, half_extents[0, k], centres[0, k], rotation.copy())
            for k, part in enumerate(PATH_PARTS)]


def _first_collision(box_collides, half_extents, centres, rotation, include_palm):
    """Return the first part of one grasp whose box collides, or ''."""
    for k, part in enumerate(PATH_PARTS):
        if part == 'palm' and not include_palm:
            continue
        if box_collides(half_extents[k], centres[k], rotation):
            return part
    return ''


def path_collides(box_collides, gripper, position, rotation, width,
                  clearance=DEFAULT_PREGRASP_CLEARANCE, standoff=DEFAULT_STANDOFF,
                  include_palm=True):
    """
    Return the first part whose approach-path box meets the object, or '' when none does.

    Parameters
    ----------
    box_collides : callable
        ``box_collides(half_extents (3,), centre (3,), rotation (3, 3)) -> bool``: the solid
        box meets the object (``ObjectGeometry.box_collides``).
    gripper, position, rotation, width, clearance, standoff
        As ``approach_path_boxes``.
    include_palm : bool
        Also test the palm's sweep. The grasp-pose check already tests a palm corridor of
        ``approach_length`` behind the palm, which contains this box when
        ``approach_length >= standoff``; pass False then to save one query.

    Returns
    -------
    str
        One of ``PATH_PARTS`` (fingers first), or '' (falsy) when the path is free.

    """
    boxes = approach_path_boxes(gripper, position, rotation, width, clearance, standoff)
    half_extents = [box.half_extents for box in boxes]
    centres = [box.centre for box in boxes]
    return _first_collision(box_collides, half_extents, centres, boxes[0].rotation,
                            include_palm)


def path_collisions(box_collides, gripper, positions, rotations, widths,
                    clearance=DEFAULT_PREGRASP_CLEARANCE, standoff=DEFAULT_STANDOFF,
                    include_palm=True):
    """
    Return ``path_collides`` of many grasps (inputs checked once).

    Parameters
    ----------
    box_collides : callable
        As ``path_collides``.
    gripper, positions, rotations, widths, clearance, standoff
        As ``approach_path_box_arrays``.
    include_palm : bool
        As ``path_collides``.

    Returns
    -------
    list of str, length n
        Per grasp the first colliding part of ``PATH_PARTS``, or ''.

    """
    half_extents, centres = approach_path_box_arrays(gripper, positions, rotations, widths,
                                                     clearance, standoff)
    rotations = np.asarray(rotations, dtype=np.float64)
    return [_first_collision(box_collides, half_extents[i], centres[i], rotations[i],
                             include_palm) for i in range(len(centres))]


# ---- stroke margin -----------------------------------------------------------------------

def stroke_ok(widths, gripper, clearance=DEFAULT_PREGRASP_CLEARANCE):
    """
    Return which grasps leave the gripper room to open ``clearance`` wider per side.

    Parameters
    ----------
    widths : (n,) float64, metres, >= 0 (any shape)
        Opening of each grasp (distance between the pad faces at contact).
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions (``max_opening``).
    clearance : float, metres, >= 0
        Extra opening per side of the pre-grasp; default ``DEFAULT_PREGRASP_CLEARANCE``.

    Returns
    -------
    bool array of the shape of ``widths``
        ``width + 2 clearance <= max_opening`` (up to 1e-12 m of rounding).

    """
    widths = _float_array('widths', widths)
    _finite('widths', widths)
    if widths.size and widths.min() < 0.0:
        raise ParameterError(f'widths must be >= 0 m, got {widths.min()!r}')
    clearance = _scalar('clearance', clearance)
    return widths + 2.0 * clearance <= gripper.max_opening + tolerances.STROKE_SLACK
