"""
Checks of numeric and vector arguments: the one rule of each, shared by every core module.

``float_array`` (numeric), ``check_finite`` (no NaN or inf), ``positive`` (a finite number
> 0), ``vector3`` (a finite (3,)
vector) and ``unit_vector3`` (a direction of any length, returned with length 1; shorter than
``tolerances.ZERO_VECTOR_NORM`` is refused). Arguments are ``(name, value)``; every check
raises ``quadgrasp_core.errors.ParameterError`` naming the argument.
"""

import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError

__all__ = ['check_finite', 'float_array', 'positive', 'unit_vector3', 'vector3']


def float_array(name, value):
    """Return ``value`` as a float64 array; raise ``ParameterError`` when it is not numeric."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ParameterError(f'{name} must be numeric, got {value!r}') from error


def check_finite(name, array):
    """Raise ``ParameterError`` when ``array`` has a NaN or infinite entry."""
    if not np.all(np.isfinite(array)):
        raise ParameterError(f'{name} must be finite (no NaN or inf), got {array!r}')


def positive(name, value):
    """Return ``value`` as a finite float > 0."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(f'{name} must be finite and > 0, got {value!r}')
    return value


def vector3(name, value):
    """Return ``value`` as a finite (3,) float64 array."""
    array = float_array(name, value)
    if array.shape != (3,):
        raise ParameterError(f'{name} must have shape (3,), got {array.shape}')
    check_finite(name, array)
    return array


def unit_vector3(name, value):
    """
    Return the direction ``value`` (3,) divided by its length, (3,) float64.

    The length is taken of the vector scaled by its largest component, so huge components do
    not overflow; a vector shorter than ``tolerances.ZERO_VECTOR_NORM`` raises.
    """
    vector = vector3(name, value)
    largest = float(np.max(np.abs(vector)))
    scaled = vector / largest if largest > 0.0 else vector
    length = math.sqrt(float(scaled @ scaled))
    if largest * length < tolerances.ZERO_VECTOR_NORM:
        raise ParameterError(f'{name} must be a non-zero vector (length >= '
                             f'{tolerances.ZERO_VECTOR_NORM:g}), got {vector.tolist()}: send a '
                             'direction such as (0, 0, -1)')
    return scaled / length
