"""
The approach: cone of approach directions, approach-path boxes and stroke margin (no ROS).

Part of the executable-grasp rules (``reach`` gathers them; see
``docs/executable_grasps.md`` for the rules and their defaults).

The approach path is the straight translation along +z from the pre-grasp pose, ``standoff``
metres back along -z, to the grasp pose, with the gripper open at ``width + 2 * clearance``
(capped at ``max_opening``); at the grasp pose the fingers then close to ``width``.

Conventions (those of ``gripper.py``): SI units; a grasp pose is ``position`` (3,) metres and
``rotation`` (3, 3) float64 whose columns are the gripper x, y, z axes in the object (mesh)
frame; +z is the approach direction (palm towards object), +y the closing direction.
"""

import math
from typing import NamedTuple

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.arrays import one_rotation, per_grasp, poses, rotation_stack, scalar
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.vectors import check_finite, float_array, unit_vector3, vector3

__all__ = ['DEFAULT_APPROACH_CONE', 'DEFAULT_PREGRASP_CLEARANCE', 'DEFAULT_STANDOFF',
           'PATH_PARTS', 'Box', 'approach_angles', 'approach_direction_from_vector',
           'approach_path_box_arrays', 'approach_path_boxes', 'grasps_meet', 'path_collides',
           'path_collisions', 'path_meets', 'poses_meet',
           'pregrasp_positions', 'standoff_of', 'stroke_ok', 'within_approach_cone']

#: Extra opening per side, metres, of the open gripper on the approach path (object pose error
#: of the perception plus arm path error); the pre-grasp opening is width + 2 * this.
DEFAULT_PREGRASP_CLEARANCE = 0.005
#: Distance, metres, of the pre-grasp pose behind the grasp pose along -z (the usual 10 cm
#: approach of pick pipelines: longer than the fingers, so the fingers start outside).
DEFAULT_STANDOFF = 0.10
#: Default half-angle, radians, of the approach cone about a requested approach direction.
DEFAULT_APPROACH_CONE = math.radians(45.0)

#: Part order of ``approach_path_boxes``.
PATH_PARTS = ('finger_-y', 'finger_+y', 'palm')


def standoff_of(gripper, params):
    """Return the approach standoff (m): ``params.standoff`` or the default for the gripper."""
    if params.standoff is not None:
        return float(params.standoff)
    return max(DEFAULT_STANDOFF, gripper.finger_depth)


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
    vector = vector3('approach direction', vector)
    if not np.any(vector):
        return None
    return unit_vector3('approach direction', vector)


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
    rotations = rotation_stack('rotations', rotations)
    direction = unit_vector3('approach direction', direction)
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
    max_angle = scalar('max_angle', max_angle, 0.0, math.pi)
    if direction is None:
        return np.ones(len(rotation_stack('rotations', rotations)), dtype=bool)
    return approach_angles(rotations, direction) <= max_angle


# ---- approach path -----------------------------------------------------------------------

def pregrasp_positions(positions, rotations, distances):
    """
    Return the pre-grasp positions: each grasp position moved back along its approach axis.

    Parameters
    ----------
    positions : (n, 3) float64, metres
        Grasp centres.
    rotations : (n, 3, 3) float64
        Grasp rotations (gripper axes as columns, the approach axis +z), frame of ``positions``.
    distances : (n,) float64 or float, metres
        How far back each pre-grasp pose lies (``Grasp.pregrasp_distance``); NaN gives NaN.

    Returns
    -------
    (n, 3) float64, metres
        ``position - distance * rotation[:, 2]`` for each grasp.

    """
    positions, rotations = poses(positions, rotations)
    distances = float_array('distances', distances)
    if distances.ndim == 0:
        distances = np.full(len(positions), float(distances))
    if distances.shape != (len(positions),):
        raise ParameterError(f'distances must be one number or have shape ({len(positions)},), '
                             f'got {distances.shape}')
    return positions - distances[:, None] * rotations[:, :, 2]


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
    positions, rotations = poses(positions, rotations)
    widths = per_grasp('widths', widths, len(positions))
    return _path_box_arrays(gripper, positions, rotations, widths,
                            scalar('clearance', clearance), scalar('standoff', standoff))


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
    position = vector3('position', position)
    rotation = one_rotation('rotation', rotation)
    half_extents, centres = _path_box_arrays(
        gripper, position[None], rotation[None], np.array([scalar('width', width)]),
        scalar('clearance', clearance), scalar('standoff', standoff))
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


def pose_meets(geometries, gripper, position, rotation, width, standoff):
    """
    Return True when the gripper at a grasp pose meets one of ``geometries``.

    ``geometries``: ``collision.ObjectGeometry`` of what no gripper part may touch (an
    obstacle is no soft contact: no pad clearance); the fingers at ``width`` with their
    closing sweep, the palm with a corridor of ``standoff`` (m) behind it
    (``ObjectGeometry.collides``).
    """
    return bool(poses_meet(geometries, gripper, [position], [rotation], [width], standoff)[0])


def poses_meet(geometries, gripper, positions, rotations, widths, standoff):
    """
    Return ``pose_meets`` of n poses, (n,) bool.

    ``positions`` (n, 3) metres, ``rotations`` (n, 3, 3), ``widths`` (n,) metres. The boxes
    are built once (with ``standoff`` None, each geometry's corridor is its own diagonal: once
    per geometry), and each geometry culls those of the poses not yet met in one call.
    """
    met = np.zeros(len(positions), dtype=bool)
    boxes = None
    for geometry in geometries:
        rows = np.flatnonzero(~met)
        if not len(rows):
            break
        if boxes is None or standoff is None:
            boxes = _pose_boxes(geometry, gripper, positions, rotations, widths, standoff)
        parts, halves, centres, turns = boxes
        met[rows] = [bool(part) for part in geometry.first_collisions(
            parts, halves[rows], centres[rows], turns[rows])]
    return met


def grasps_meet(geometries, gripper, positions, rotations, widths, standoff,
                clearance=DEFAULT_PREGRASP_CLEARANCE):
    """
    Return per grasp whether the gripper meets one of ``geometries`` at the pose or on the path.

    (n,) bool: ``pose_meets`` (``standoff`` m, a float) or ``path_meets`` (``clearance`` and
    ``standoff``, palm included) of each grasp; ``positions`` (n, 3) metres, ``rotations``
    (n, 3, 3), ``widths`` (n,) metres. The boxes of both are built once for all grasps, and
    each geometry culls those of the grasps not yet met in one call.
    """
    positions, rotations = poses(positions, rotations)
    widths = per_grasp('widths', widths, len(positions))
    standoff = scalar('standoff', standoff)
    met = np.zeros(len(positions), dtype=bool)
    geometries = list(geometries)
    if not geometries or not len(positions):
        return met
    parts, halves, centres, turns = _pose_boxes(geometries[0], gripper, positions, rotations,
                                                widths, standoff)
    path_halves, path_centres = _path_box_arrays(gripper, positions, turns, widths,
                                                 scalar('clearance', clearance), standoff)
    parts = parts + list(PATH_PARTS)
    halves = np.ascontiguousarray(np.concatenate([halves, path_halves], axis=1))
    centres = np.ascontiguousarray(np.concatenate([centres, path_centres], axis=1))
    for geometry in geometries:
        rows = np.flatnonzero(~met)
        if not len(rows):
            break
        met[rows] = [bool(part) for part in geometry.first_collisions(
            parts, halves[rows], centres[rows], turns[rows])]
    return met


def _pose_boxes(geometry, gripper, positions, rotations, widths, standoff):
    """
    Return the ``ObjectGeometry.first_collisions`` arguments of poses (and the parts).

    The boxes of ``ObjectGeometry.gripper_box_arrays`` (no pad clearance; bit for bit those of
    ``gripper_boxes``): the fingers and the palm when every pose has finger boxes, else the
    palm alone.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.ascontiguousarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    widths = np.asarray(widths, dtype=np.float64).reshape(-1)
    halves, centres, fingers = geometry.gripper_box_arrays(gripper, positions, rotations,
                                                           widths, 0.0, standoff)
    if len(widths) and fingers.any() and not fingers.all():
        raise ParameterError('the poses must all have finger boxes or none (widths up to '
                             'max_opening)')
    first = 0 if len(widths) and fingers.all() else len(PATH_PARTS) - 1
    return (list(PATH_PARTS[first:]), np.ascontiguousarray(halves[:, first:]),
            np.ascontiguousarray(centres[:, first:]), rotations)


def path_meets(geometries, gripper, position, rotation, width,
               clearance=DEFAULT_PREGRASP_CLEARANCE, standoff=DEFAULT_STANDOFF,
               include_palm=True):
    """
    Return True when the approach path meets one of ``geometries`` (``path_collides`` of each).

    ``geometries``: ``collision.ObjectGeometry`` (``first_collision``); the other arguments as
    ``path_collides``. The boxes are built once for all of them.
    """
    geometries = list(geometries)
    if not geometries:
        return False
    halves, centres = approach_path_box_arrays(gripper, [position], [rotation], [width],
                                               clearance, standoff)
    count = len(PATH_PARTS) if include_palm else PATH_PARTS.index('palm')  # the palm is last
    return any(geometry.first_collision(
        list(PATH_PARTS[:count]), np.ascontiguousarray(halves[0, :count]),
        np.ascontiguousarray(centres[0, :count]), one_rotation('rotation', rotation))
        for geometry in geometries)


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
    widths = float_array('widths', widths)
    check_finite('widths', widths)
    if widths.size and widths.min() < 0.0:
        raise ParameterError(f'widths must be >= 0 m, got {widths.min()!r}')
    clearance = scalar('clearance', clearance)
    return widths + 2.0 * clearance <= gripper.max_opening + tolerances.STROKE_SLACK
