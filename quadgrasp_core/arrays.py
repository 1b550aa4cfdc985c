"""
Checks of the array arguments of the grasping functions (no ROS).

One place for the checks of grasp poses and their per-grasp values, shared by ``support``,
``approach`` and ``selection`` so that the same bad input gets the same message everywhere
(numbers and vectors: ``quadgrasp_core.vectors``).
Every check raises ``quadgrasp_core.errors.ParameterError`` naming the argument.

Conventions (those of ``gripper.py``): a grasp pose is ``position`` (3,) metres and
``rotation`` (3, 3) float64 whose columns are the gripper x, y, z axes.
"""

import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.vectors import check_finite, float_array

__all__ = ['one_rotation', 'per_grasp', 'poses', 'rotation_stack', 'scalar']


def scalar(name, value, minimum=0.0, maximum=math.inf):
    """Return ``value`` as a finite float in [minimum, maximum]."""
    array = float_array(name, value)
    if array.shape != ():
        raise ParameterError(f'{name} must be a single number, got shape {array.shape}')
    number = float(array)
    if not math.isfinite(number) or not minimum <= number <= maximum:
        raise ParameterError(f'{name} must be a finite number in [{minimum}, {maximum}], '
                             f'got {value!r}')
    return number


def rotation_stack(name, rotations):
    """Return finite proper rotations (n, 3, 3); raise ``ParameterError`` otherwise."""
    rotations = float_array(name, rotations)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
        raise ParameterError(f'{name} must have shape (n, 3, 3), got {rotations.shape}')
    check_finite(name, rotations)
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


def one_rotation(name, rotation):
    """Return one finite proper rotation (3, 3)."""
    rotation = float_array(name, rotation)
    if rotation.shape != (3, 3):
        raise ParameterError(f'{name} must have shape (3, 3), got {rotation.shape}')
    return rotation_stack(name, rotation[None])[0]


def poses(positions, rotations):
    """Return ``positions (n, 3)`` and ``rotations (n, 3, 3)``, checked and consistent."""
    positions = float_array('positions', positions)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ParameterError(f'positions must have shape (n, 3), got {positions.shape}')
    check_finite('positions', positions)
    rotations = rotation_stack('rotations', rotations)
    if len(rotations) != len(positions):
        raise ParameterError(f'positions ({len(positions)}) and rotations ({len(rotations)}) '
                             'must have the same number of grasps')
    return positions, rotations


def per_grasp(name, value, n, minimum=0.0):
    """Return ``value`` as finite (n,) float64 >= minimum; a single number is broadcast."""
    array = float_array(name, value)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ParameterError(f'{name} must be one number or have shape ({n},), '
                             f'got {array.shape}')
    check_finite(name, array)
    if n and array.min() < minimum:
        raise ParameterError(f'{name} must be >= {minimum} m, got {array.min()!r} '
                             f'at index {int(np.argmin(array))}')
    return array
