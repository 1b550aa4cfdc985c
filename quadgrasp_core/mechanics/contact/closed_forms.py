"""
Closed forms of the torsional eccentricity e_n of Winkler pressure distributions.

e_n = integral(r p) / integral(p) over the patch, r measured from the pressure centroid
(``docs/contact_model.md`` derives each form and records how it was checked):

- ``e_n_ellipse_exact``: paraboloidal pressure on an ellipse (Eq. 16 of the paper, exact);
- ``e_n_ellipse_approx``: the paper's Eq. 17 approximation of it (within 1.4 %);
- ``e_n_rectangle``: pressure falling off parabolically across a rectangle, the strip a plane
  pad presses into a cylinder (Eq. 19, in its corrected form: the printed one is wrong);
- ``e_n_rectangle_uniform``: uniform pressure on a rectangle (a pad flat on a plane);
- ``e_n_ciocarlie`` / ``e_n_ciocarlie_from_area``: Ciocarlie et al.'s area-only 8/15 sqrt(ab).
"""

import math

import numpy as np
from quadgrasp_core.errors import ParameterError
import scipy.special


def _semi_axes(a, b, name):
    """Return ``a`` and ``b`` as broadcast float arrays, checked finite and positive."""
    try:
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f'{name}: semi-axes must be numbers (metres), got {a!r}, {b!r}') \
            from None
    try:
        a, b = np.broadcast_arrays(a, b)
    except ValueError:
        raise ParameterError(
            f'{name}: a and b must broadcast, got shapes {a.shape} and {b.shape}') from None
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ParameterError(f'{name}: semi-axes must be finite, got a={a!r}, b={b!r}')
    if np.any(a <= 0.0) or np.any(b <= 0.0):
        raise ParameterError(f'{name}: semi-axes must be > 0 m, got a={a!r}, b={b!r}')
    return a, b


def _scalar_or_array(value):
    """Return a Python float for 0-d results, the array otherwise."""
    return float(value) if np.ndim(value) == 0 else value


def e_n_ellipse_exact(a, b):
    """
    Return e_n of an elliptic contact with Winkler (paraboloid) stress, Eq. 16.

    ``e_n = 16 a E(m) / (15 pi)`` with ``a >= b`` (the arguments are swapped when needed), E the
    complete elliptic integral of the second kind and parameter ``m = 1 - (b/a)^2``.

    Parameters
    ----------
    a, b : float or array_like float64, metres
        Semi-axes of the contact ellipse (any order), broadcast together, > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    a, b = _semi_axes(a, b, 'e_n_ellipse_exact')
    major = np.maximum(a, b)
    minor = np.minimum(a, b)
    m = 1.0 - (minor / major) ** 2
    return _scalar_or_array(16.0 * major * scipy.special.ellipe(m) / (15.0 * math.pi))


def e_n_ellipse_approx(a, b):
    """
    Return the paper's approximation of Eq. 16, Eq. 17 as printed.

    ``e_n = 8 / (15 pi) sqrt(4 (a - b)^2 + pi^2 a b)``, within 1.4 % of Eq. 16
    (``docs/contact_model.md``). Parameters and result as for ``e_n_ellipse_exact``.
    """
    a, b = _semi_axes(a, b, 'e_n_ellipse_approx')
    value = 8.0 / (15.0 * math.pi) * np.sqrt(4.0 * (a - b) ** 2 + math.pi ** 2 * a * b)
    return _scalar_or_array(value)


def e_n_rectangle(a, b):
    """
    Return e_n of a strip contact on a cylinder: Eq. 19 as corrected in docs/contact_model.md.

    The contact is the rectangle ``[-a, a] x [-b, b]`` with stress ``p_max (1 - x^2 / a^2)``:
    ``a`` is the half-width across the cylinder's axis (``a_c = sqrt(2 R d)``), ``b`` the
    half-length along the axis. With ``r = sqrt(a^2 + b^2)``::

        e_n = (a b (22 a^2 - 3 b^2) r + 8 a^5 ln((b + r) / a)
               + b^3 (20 a^2 + 3 b^2) ln((a + r) / b)) / (80 a^3 b)

    Parameters
    ----------
    a : float or array_like float64, metres
        Half-width across the axis (the direction the stress falls off in), > 0.
    b : float or array_like float64, metres
        Half-length along the axis (constant stress), > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    a, b = _semi_axes(a, b, 'e_n_rectangle')
    r = np.hypot(a, b)
    # ln((b + r) / a) = asinh(b / a). The terms -3 a b^3 r + 3 b^5 asinh(a / b) cancel to
    # 3 b^5 f(a / b), f(t) = asinh(t) - t sqrt(1 + t^2) = -2 int_0^t s^2 / sqrt(1 + s^2) ds,
    # taken from its series for thin strips (t < 0.05) where the difference loses digits.
    t = a / b
    series = t ** 3 * (-2.0 / 3.0 + t ** 2 * (1.0 / 5.0 + t ** 2 * (-3.0 / 28.0 + t ** 2 * (
        5.0 / 72.0 - t ** 2 * 35.0 / 704.0))))
    thin = np.where(t < 0.05, series, np.arcsinh(t) - t * np.sqrt(1.0 + t * t))
    value = (22.0 * a ** 3 * b * r + 8.0 * a ** 5 * np.arcsinh(b / a)
             + 20.0 * a ** 2 * b ** 3 * np.arcsinh(t) + 3.0 * b ** 5 * thin) / (80.0 * a ** 3 * b)
    return _scalar_or_array(value)


def e_n_rectangle_uniform(a, b):
    """
    Return e_n of a rectangle ``[-a, a] x [-b, b]`` under uniform pressure (a plane on a plane).

    The mean distance from the centre: ``(2 a b r + a^3 ln((b + r)/a) + b^3 ln((a + r)/b))
    / (6 a b)`` with ``r = sqrt(a^2 + b^2)``.

    Parameters
    ----------
    a, b : float or array_like float64, metres
        Half-sides of the rectangle, broadcast together, > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    a, b = _semi_axes(a, b, 'e_n_rectangle_uniform')
    r = np.hypot(a, b)
    value = (2.0 * a * b * r + a ** 3 * np.arcsinh(b / a)
             + b ** 3 * np.arcsinh(a / b)) / (6.0 * a * b)
    return _scalar_or_array(value)


def e_n_ciocarlie(a, b):
    """
    Return Ciocarlie et al.'s e_n = 8/15 sqrt(a b) of an elliptic contact.

    Parameters
    ----------
    a, b : float or array_like float64, metres
        Semi-axes of the contact ellipse, broadcast together, > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    a, b = _semi_axes(a, b, 'e_n_ciocarlie')
    return _scalar_or_array(8.0 / 15.0 * np.sqrt(a * b))


def e_n_ciocarlie_from_area(area):
    """
    Return Ciocarlie's e_n of a patch known only by its area: 8/15 sqrt(area / pi).

    This is 8/15 sqrt(a b) for an ellipse of the same area; it is how the area-only model of
    Ciocarlie et al. rates any patch (strips, clipped and mesh patches).

    Parameters
    ----------
    area : float or array_like float64, m^2
        Patch area, > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    try:
        area = np.asarray(area, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f'e_n_ciocarlie_from_area: area must be a number, got {area!r}') \
            from None
    if not np.all(np.isfinite(area)) or np.any(area <= 0.0):
        raise ParameterError(f'e_n_ciocarlie_from_area: area must be finite and > 0, got {area!r}')
    return _scalar_or_array(8.0 / 15.0 * np.sqrt(area / math.pi))
