"""
The contact patch of one pad, and the argument checks the contact models share.

``ContactPatch`` holds what both contact models (``analytic``, ``mesh``) return for a pad:
area, Winkler normal force, pressure centroid, torsional eccentricity e_n (stress-based and
Ciocarlie's), normal and peak pressure.
"""

import dataclasses

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError


@dataclasses.dataclass(frozen=True, eq=False)
class ContactPatch:
    """
    Contact patch of one pad pressed into the object (SI units, world frame of the mesh).

    Attributes
    ----------
    area : float, m^2
        Area of the patch (pad points with positive penetration).
    normal_force : float, N
        Integral of the Winkler pressure over the patch.
    e_n : float, m
        Stress-based torsional eccentricity: integral(r p) / integral(p), r measured from the
        pressure centroid. NaN when ``in_contact`` is False.
    e_n_ciocarlie : float, m
        Ciocarlie's area-only value 8/15 sqrt(area / pi). NaN when ``in_contact`` is False.
    centroid : (3,) float64, m
        Pressure centroid, on the pad plane at first touch. NaN when not in contact.
    normal : (3,) float64, unit
        Pad normal, pointing into the object (the direction of the pad's force on it).
    max_pressure : float, Pa
        Largest pressure on the patch (stiffness times the largest penetration).
    method : str
        ``'analytic'`` (from the quadric's curvatures) or ``'mesh'`` (ray-sampled mesh).
    shape : str
        How the values were obtained: ``'ellipse'`` (Eq. 16), ``'strip'`` (corrected Eq. 19),
        ``'plane'`` (uniform pressure on a rectangle), ``'clipped'`` (analytic stress integrated
        numerically over the patch clipped by the pad or the surface), ``'mesh'``, or ``'none'``.
    in_contact : bool
        False when the pad touches nothing within the search range (mesh patches only).

    """

    area: float
    normal_force: float
    e_n: float
    e_n_ciocarlie: float
    centroid: np.ndarray
    normal: np.ndarray
    max_pressure: float
    method: str
    shape: str = 'ellipse'
    in_contact: bool = True

    def __post_init__(self):
        """Store ``centroid`` and ``normal`` as read-only (3,) float64 copies."""
        for name in ('centroid', 'normal'):
            vec = np.array(getattr(self, name), dtype=np.float64).reshape(3)
            vec.flags.writeable = False
            object.__setattr__(self, name, vec)


def pad_axes(normal, pad_x):
    """Return the pad's in-plane unit axes (width, length) for pad normal ``normal``."""
    e1 = pad_x - (pad_x @ normal) * normal
    norm = np.linalg.norm(e1)
    if norm < tolerances.PAD_AXIS_PARALLEL:
        raise ParameterError('pad_x must not be parallel to the pad normal')
    e1 = e1 / norm
    e2 = np.cross(e1, normal)
    return e1, e2


def pad_dimensions(pad_size):
    """Return ``(width, length)`` of the pad, checked."""
    size = np.asarray(pad_size, dtype=np.float64)
    if size.shape != (2,) or not np.all(np.isfinite(size)) or np.any(size <= 0.0):
        raise ParameterError(
            f'pad_size must be (width, length) > 0 m, got {pad_size!r}')
    return float(size[0]), float(size[1])


def e_n_field(model):
    """
    Return the patch field holding the torsional eccentricity of an e_n model.

    ``model``: ``'stress'`` (``e_n``, the stress-based value) or ``'ciocarlie'``
    (``e_n_ciocarlie``), the values of ``PlanParams.e_n_model``. The name is that of a
    ``ContactPatch`` attribute and of a ``mesh.PatchArrays`` array.
    """
    return 'e_n_ciocarlie' if model == 'ciocarlie' else 'e_n'


def usable_pairs(in_contact, area, e_n):
    """
    Return which pad pairs can carry a grasp (both pads usable).

    A pad is usable when it is in contact, with a positive area and a finite, positive e_n.
    ``in_contact`` (p, 2) bool, ``area`` (p, 2) float64 m^2, ``e_n`` (p, 2) float64 metres
    (of the model in use, ``e_n_field``). Returns (p,) bool.
    """
    in_contact = np.asarray(in_contact, dtype=bool).reshape(-1, 2)
    area = np.asarray(area, dtype=np.float64).reshape(-1, 2)
    e_n = np.asarray(e_n, dtype=np.float64).reshape(-1, 2)
    return np.all(in_contact & (area > 0.0) & np.isfinite(e_n) & (e_n > 0.0), axis=1)
