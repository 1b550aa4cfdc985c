"""
Distinct grasps: half-turn twins, non-maximum suppression and contact pairs first (no ROS).

Grasps come in rank order (best first) as positions (n, 3) metres and rotations (n, 3, 3)
whose columns are the gripper x, y, z axes (``gripper.py``). Both selections are greedy in
rank order: a grasp is kept unless it matches a grasp already kept, so the result is
deterministic, independent of anything but the order, and always keeps grasp 0.

Orientation distance: the rotation angle of R_a^T R_b, computed from the chord
||R_a - R_b||_F = 2 sqrt(2) sin(angle / 2), which is accurate at small angles. A two-finger
gripper whose fingers are alike is symmetric under the half turn about its approach axis,
H = diag(-1, -1, 1) (x -> -x, y -> -y, z -> z): R and R H grasp the object the same way.
Grasps that share their centre and closing axis (y) press the pads on the same two places and
differ only in the approach about that axis: ``contact_pairs_first`` orders each such group's
best grasp before the repeats.

See ``docs/executable_grasps.md`` for the defaults and why.
"""

import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.arrays import poses, rotation_stack
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.vectors import float_array

__all__ = ['DEFAULT_NMS_ANGLE', 'DEFAULT_NMS_DISTANCE', 'DEFAULT_TWIN_ANGLE_TOLERANCE',
           'DEFAULT_TWIN_POSITION_TOLERANCE', 'DEFAULT_TWIN_WIDTH_TOLERANCE',
           'contact_pairs_first', 'half_turn_twins', 'non_maximum_suppression',
           'orientation_distances']

#: Twins: greatest distance between the two grasp centres, metres.
DEFAULT_TWIN_POSITION_TOLERANCE = 0.002
#: Twins: greatest rotation angle between R_b and R_a H, radians.
DEFAULT_TWIN_ANGLE_TOLERANCE = math.radians(5.0)
#: Twins: greatest difference of the openings, metres.
DEFAULT_TWIN_WIDTH_TOLERANCE = 0.002
#: Non-maximum suppression: grasp centres closer than this are near each other, metres.
DEFAULT_NMS_DISTANCE = 0.01
#: Non-maximum suppression: orientations closer than this are alike, radians.
DEFAULT_NMS_ANGLE = math.radians(15.0)

# Half turn about the approach axis, applied to the columns of a rotation.
_HALF_TURN_COLUMNS = np.array([-1.0, -1.0, 1.0])
# Rows of the pairwise similarity computed at a time (bounds memory to _BLOCK * n booleans).
_BLOCK = 256


def _tolerance(name, value, maximum, unit):
    """Return ``value`` as a float in [0, maximum]; raise ``ParameterError`` otherwise."""
    array = float_array(name, value)
    if array.shape != () or math.isnan(float(array)) or not 0.0 <= float(array) <= maximum:
        raise ParameterError(f'{name} must be a number in [0, {maximum}] {unit}, got {value!r}')
    return float(array)


def _trace_threshold(angle):
    """Return the least tr(R_a^T R_b) of two rotations at most ``angle`` radians apart."""
    return 1.0 + 2.0 * math.cos(angle) - tolerances.ROTATION_TRACE_SLACK


def orientation_distances(rotations_a, rotations_b, symmetric=False):
    """
    Return the rotation angle between corresponding rotations.

    Parameters
    ----------
    rotations_a : (n, 3, 3) float64
        Rotation matrices (gripper axes as columns).
    rotations_b : (n, 3, 3) float64
        Rotation matrices, compared with ``rotations_a`` row by row.
    symmetric : bool
        Also compare with ``rotations_b`` turned half a turn about their z axis, and return
        the smaller angle (a symmetric two-finger gripper).

    Returns
    -------
    (n,) float64, radians
        In [0, pi] (also when ``symmetric``: a half turn about x is pi from both R and R H).

    """
    rotations_a = rotation_stack('rotations_a', rotations_a)
    rotations_b = rotation_stack('rotations_b', rotations_b)
    if rotations_a.shape != rotations_b.shape:
        raise ParameterError(f'rotations_a {rotations_a.shape} and rotations_b '
                             f'{rotations_b.shape} must have the same shape')
    chord = np.linalg.norm((rotations_a - rotations_b).reshape(-1, 9), axis=1)
    if symmetric:
        turned = rotations_b * _HALF_TURN_COLUMNS
        chord = np.minimum(chord, np.linalg.norm((rotations_a - turned).reshape(-1, 9), axis=1))
    return 2.0 * np.arcsin(np.minimum(1.0, chord / math.sqrt(8.0)))


def _greedy(n, similar_rows):
    """
    Return the indices kept by greedy suppression in rank order.

    ``similar_rows(r0, r1)`` returns the (r1 - r0, n - r0) booleans "grasp j matches grasp i"
    for i in [r0, r1), j in [r0, n).
    """
    removed = np.zeros(n, dtype=bool)
    kept = []
    start, block = 0, None
    for i in range(n):
        if removed[i]:
            continue
        kept.append(i)
        if block is None or i >= start + len(block):
            start = i
            block = similar_rows(start, min(n, start + _BLOCK))
        removed[start:] |= block[i - start]
    return np.array(kept, dtype=np.int64)


class _Centres:
    """Grasp centres prepared for blocks of pairwise "at most this far apart" tests."""

    def __init__(self, positions):
        """Keep the centres relative to their mean (smaller rounding) and their norms."""
        self.points = positions - positions.mean(axis=0) if len(positions) else positions
        self.transposed = np.ascontiguousarray(self.points.T)
        self.squared = np.einsum('ij,ij->i', self.points, self.points)
        # |a|^2 + |b|^2 - 2 a . b rounds to within a few eps of the largest |a|^2: identical
        # centres must match at a distance of 0 (about 1e-8 of the spread of the centres).
        largest = float(self.squared.max()) if len(positions) else 0.0
        self.slack = 8.0 * np.finfo(np.float64).eps * largest

    def close(self, r0, r1, distance):
        """Return (r1 - r0, n - r0) booleans: the centres at most ``distance`` apart."""
        squared = self.points[r0:r1] @ self.transposed[:, r0:]
        squared *= -2.0
        squared += self.squared[r0:r1, None]
        squared += self.squared[None, r0:]
        return squared <= distance * distance + self.slack


def _prepared(positions, rotations):
    """Return the centres, the rotations as rows (n, 9) and their half turns as columns."""
    n = len(positions)
    turned = np.ascontiguousarray((rotations * _HALF_TURN_COLUMNS).reshape(n, 9).T)
    return _Centres(positions), rotations.reshape(n, 9), turned


def half_turn_twins(positions, rotations, widths=None,
                    position_tolerance=DEFAULT_TWIN_POSITION_TOLERANCE,
                    angle_tolerance=DEFAULT_TWIN_ANGLE_TOLERANCE,
                    width_tolerance=DEFAULT_TWIN_WIDTH_TOLERANCE):
    """
    Return the indices of ranked grasps kept when each half-turn twin of a kept grasp is dropped.

    Grasp b is the twin of grasp a when it is a turned half a turn about its approach axis:
    centres at most ``position_tolerance`` apart, R_b within ``angle_tolerance`` of R_a H
    (H = diag(-1, -1, 1): x -> -x, y -> -y, z -> z) and openings within ``width_tolerance``.
    For a symmetric two-finger gripper the two are the same grasp with the pads swapped.
    Greedy in rank order: a grasp is dropped when it is the twin of a grasp kept before it,
    so of each pair the better ranked one stays. A grasp that merely repeats a kept grasp
    (without the half turn) is no twin and stays; ``non_maximum_suppression`` removes those.

    Parameters
    ----------
    positions : (n, 3) float64, metres
        Grasp centres, best ranked first.
    rotations : (n, 3, 3) float64
        Grasp rotations (gripper axes as columns), same order.
    widths : (n,) float64, metres, optional
        Openings (distance between the pad faces); None: not compared.
    position_tolerance : float, metres, >= 0
        Default ``DEFAULT_TWIN_POSITION_TOLERANCE`` (2 mm).
    angle_tolerance : float, radians in [0, pi / 2]
        Default ``DEFAULT_TWIN_ANGLE_TOLERANCE`` (5 deg). At most pi / 2: R_a and R_a H are
        pi apart, so no orientation is then within the tolerance of both.
    width_tolerance : float, metres, >= 0
        Default ``DEFAULT_TWIN_WIDTH_TOLERANCE`` (2 mm).

    Returns
    -------
    (k,) int64
        Indices of the kept grasps, increasing (rank order).

    """
    positions, rotations = poses(positions, rotations)
    n = len(positions)
    position_tolerance = _tolerance('position_tolerance', position_tolerance, math.inf, 'm')
    angle_tolerance = _tolerance('angle_tolerance', angle_tolerance, 0.5 * math.pi, 'rad')
    width_tolerance = _tolerance('width_tolerance', width_tolerance, math.inf, 'm')
    if widths is not None:
        widths = float_array('widths', widths)
        if widths.shape != (n,):
            raise ParameterError(f'widths must have shape ({n},), got {widths.shape}')
        if not np.all(np.isfinite(widths)):
            raise ParameterError('widths must be finite (no NaN or inf)')
    centres, flat, turned = _prepared(positions, rotations)
    threshold = _trace_threshold(angle_tolerance)

    def similar_rows(r0, r1):
        similar = centres.close(r0, r1, position_tolerance)
        similar &= flat[r0:r1] @ turned[:, r0:] >= threshold
        if widths is not None:  # on the few candidate pairs only
            rows, columns = np.nonzero(similar)
            far = np.abs(widths[r0 + rows] - widths[r0 + columns]) > width_tolerance
            similar[rows[far], columns[far]] = False
        return similar

    return _greedy(n, similar_rows)


def non_maximum_suppression(positions, rotations, min_distance=DEFAULT_NMS_DISTANCE,
                            min_angle=DEFAULT_NMS_ANGLE, symmetric=True):
    """
    Return the indices of ranked grasps kept by greedy non-maximum suppression.

    In rank order, a grasp is kept unless a grasp kept before it is within ``min_distance``
    in position and within ``min_angle`` in orientation (both inclusive): the best grasp of
    each neighbourhood stays and suppresses its neighbours, and a suppressed grasp suppresses
    nothing. Orientation distance: the rotation angle of R_a^T R_b, with ``symmetric`` the
    smaller of that and the angle of R_a^T R_b H (H the half turn about z), so half-turn
    twins count as the same orientation.

    Parameters
    ----------
    positions, rotations
        As for ``half_turn_twins``.
    min_distance : float, metres, >= 0 (inf: position ignored)
        Default ``DEFAULT_NMS_DISTANCE`` (1 cm).
    min_angle : float, radians in [0, pi] (pi: orientation ignored)
        Default ``DEFAULT_NMS_ANGLE`` (15 deg).
    symmetric : bool
        Treat R and R H as the same orientation (a two-finger gripper with alike fingers);
        default True.

    Returns
    -------
    (k,) int64
        As for ``half_turn_twins``.

    """
    positions, rotations = poses(positions, rotations)
    n = len(positions)
    min_distance = _tolerance('min_distance', min_distance, math.inf, 'm')
    min_angle = _tolerance('min_angle', min_angle, math.pi, 'rad')
    centres, flat, turned = _prepared(positions, rotations)
    flat_t = np.ascontiguousarray(flat.T)
    threshold = _trace_threshold(min_angle)

    def similar_rows(r0, r1):
        similar = centres.close(r0, r1, min_distance)
        trace = flat[r0:r1] @ flat_t[:, r0:]
        if symmetric:
            np.maximum(trace, flat[r0:r1] @ turned[:, r0:], out=trace)
        similar &= trace >= threshold
        return similar

    return _greedy(n, similar_rows)


def contact_pairs_first(positions, rotations, min_distance=DEFAULT_NMS_DISTANCE,
                        min_angle=DEFAULT_NMS_ANGLE):
    """
    Return an order of ranked grasps with the best grasp of every contact pair first.

    Grasp b repeats the contact pair of grasp a when their centres are at most
    ``min_distance`` apart and their closing axes (the y columns, either sign: the pads may
    be swapped) at most ``min_angle``: the pads close on the same two places of the surface
    and the grasps differ only in the approach, a turn about the closing axis. Greedy in rank
    order, as ``non_maximum_suppression`` with the closing axis in place of the orientation:
    the grasps that repeat no earlier kept grasp come first, in rank order, then the repeats,
    in rank order. Nothing is dropped: a repeat is the same hold by another approach, kept
    for an arm that cannot reach the first.

    Parameters
    ----------
    positions, rotations
        As for ``half_turn_twins``.
    min_distance : float, metres, >= 0
        Default ``DEFAULT_NMS_DISTANCE`` (1 cm).
    min_angle : float, radians in [0, pi / 2]
        Default ``DEFAULT_NMS_ANGLE`` (15 deg).

    Returns
    -------
    (n,) int64
        A permutation of range(n): the first grasps of their contact pairs, then the repeats.

    """
    positions, rotations = poses(positions, rotations)
    n = len(positions)
    min_distance = _tolerance('min_distance', min_distance, math.inf, 'm')
    min_angle = _tolerance('min_angle', min_angle, 0.5 * math.pi, 'rad')
    centres = _Centres(positions)
    closing = np.ascontiguousarray(rotations[:, :, 1])
    closing_t = np.ascontiguousarray(closing.T)
    # |cos| of the angle between the axes; the slack keeps identical axes alike after rounding.
    threshold = math.cos(min_angle) - tolerances.ROTATION_TRACE_SLACK

    def similar_rows(r0, r1):
        similar = centres.close(r0, r1, min_distance)
        similar &= np.abs(closing[r0:r1] @ closing_t[:, r0:]) >= threshold
        return similar

    firsts = _greedy(n, similar_rows)
    repeats = np.ones(n, dtype=bool)
    repeats[firsts] = False
    return np.concatenate([firsts, np.flatnonzero(repeats)]).astype(np.int64)
