"""
Linearised contact wrench sets: soft-finger contacts (Eq. 12) and plain point contacts.

``soft_finger_wrenches`` replaces each contact's friction ellipsoid
``f_t^2 + tau_n^2 / e_n^2 <= mu^2 p^2`` at unit normal force by ``wrenches_per_contact``
points on its boundary (``n_edges`` directions on ``torsion_levels`` latitudes plus the two
poles; inscribed, so the quality is conservative); ``point_contact_wrenches`` gives friction
cones without torsion. Each wrench is ``(f, tau / torque_scale)``, torques about the reference
point, so the quality is dimensionless. Linearisation and its accuracy:
``docs/grasp_quality.md``, "Linearised soft-finger wrench sets".
"""

import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError

__all__ = ['DEFAULT_FRICTION_EDGES', 'DEFAULT_TORSION_LEVELS', 'contact_slices',
           'point_contact_wrenches', 'soft_finger_wrenches', 'tangent_frames',
           'wrenches_per_contact']

#: Default number of tangential friction directions per contact.
DEFAULT_FRICTION_EDGES = 8
#: Default number of torsional latitudes of the friction ellipsoid (1: the equator only).
DEFAULT_TORSION_LEVELS = 1


def wrenches_per_contact(n_edges, torsion_levels=DEFAULT_TORSION_LEVELS):
    """Return the number of wrenches ``soft_finger_wrenches`` makes per contact."""
    return int(n_edges) * int(torsion_levels) + 2


def contact_slices(n_contacts, per_contact):
    """
    Return the row slices of each contact in a stacked wrench array.

    Parameters
    ----------
    n_contacts : int
        Number of contacts.
    per_contact : int
        Wrenches per contact (``wrenches_per_contact(...)``).

    Returns
    -------
    list of slice

    """
    return [slice(i * per_contact, (i + 1) * per_contact) for i in range(int(n_contacts))]


def _contacts(points, normals, reference_point, torque_scale, mu):
    """Check and return ``points (k, 3)``, unit ``normals (k, 3)``, reference, scale, mu."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ParameterError(f'points must have shape (k, 3), k > 0, got {points.shape}')
    if normals.shape != points.shape:
        raise ParameterError(
            f'normals must have the shape of points {points.shape}, got {normals.shape}')
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ParameterError('contact points and normals must be finite')
    norms = np.linalg.norm(normals, axis=1)
    if np.any(norms < tolerances.ZERO_VECTOR_NORM):
        raise ParameterError('contact normals must be non-zero')
    reference = np.asarray(reference_point, dtype=np.float64)
    if reference.shape != (3,) or not np.all(np.isfinite(reference)):
        raise ParameterError(
            f'reference_point must be a finite (3,) point, got {reference_point!r}')
    try:
        torque_scale = float(torque_scale)
        mu = float(mu)
    except (TypeError, ValueError):
        raise ParameterError(
            f'torque_scale and mu must be numbers, got {torque_scale!r}, {mu!r}') from None
    if not math.isfinite(torque_scale) or torque_scale <= 0.0:
        raise ParameterError(f'torque_scale must be finite and > 0 m, got {torque_scale!r}')
    if not math.isfinite(mu) or mu < 0.0:
        raise ParameterError(f'friction coefficient mu must be finite and >= 0, got {mu!r}')
    return points, normals / norms[:, None], reference, torque_scale, mu


def tangent_frames(normals, tangents=None):
    """
    Return unit tangent pairs ``(t1, t2)`` orthogonal to each normal, ``t1 x t2 = n``.

    Parameters
    ----------
    normals : (k, 3) float64, unit
        Contact normals.
    tangents : (k, 3) or (3,) float64, optional
        Preferred first tangents (projected onto each tangent plane). Pass a direction fixed to
        the gripper (its x axis) to make the linearisation move with the grasp; without it, t1 is
        built from the world axis least aligned with the normal.

    Returns
    -------
    t1, t2 : (k, 3) float64, unit

    """
    normals = np.asarray(normals, dtype=np.float64)
    if normals.ndim != 2 or normals.shape[1] != 3 or not np.all(np.isfinite(normals)):
        raise ParameterError(
            f'normals must be a finite (k, 3) array of unit vectors, got shape {normals.shape}')
    if tangents is None:
        axis = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
    else:
        try:
            axis = np.broadcast_to(np.asarray(tangents, dtype=np.float64), normals.shape)
        except ValueError:
            raise ParameterError(
                f'tangents must have shape (3,) or {normals.shape} (one per contact), got '
                f'{np.shape(tangents)}') from None
        if not np.all(np.isfinite(axis)):
            raise ParameterError('tangents must be finite')
    t1 = axis - np.einsum('ij,ij->i', axis, normals)[:, None] * normals
    norm = np.linalg.norm(t1, axis=1)
    if np.any(norm < tolerances.TANGENT_PARALLEL):
        raise ParameterError('tangents must not be parallel to the contact normals')
    t1 = t1 / norm[:, None]
    t2 = np.cross(normals, t1)
    return t1, t2


def _check_edges(n_edges, torsion_levels):
    """Return the edge and level counts as ints, checked."""
    def whole(value, minimum):
        try:
            return (not isinstance(value, bool) and math.isfinite(value)
                    and int(value) == value and value >= minimum)
        except (TypeError, ValueError):
            return False

    if not whole(n_edges, 3):
        raise ParameterError(f'n_edges must be an integer >= 3, got {n_edges!r}')
    if not whole(torsion_levels, 1):
        raise ParameterError(f'torsion_levels must be an integer >= 1, got {torsion_levels!r}')
    return int(n_edges), int(torsion_levels)


def soft_finger_wrenches(points, normals, e_n, mu, torque_scale, n_edges, reference_point,
                         torsion_levels=DEFAULT_TORSION_LEVELS, tangents=None):
    """
    Return the linearised soft-finger wrench sets of several contacts at unit normal force.

    Parameters
    ----------
    points : (k, 3) float64, metres
        Contact points (pressure centroids).
    normals : (k, 3) float64, unit
        Contact normals pointing into the object (the direction the finger pushes).
    e_n : (k,) float64, metres
        Torsional eccentricity of each contact, finite and >= 0 (0: no torsional friction).
    mu : float
        Coulomb friction coefficient, >= 0.
    torque_scale : float, metres
        Characteristic object length the torques are divided by, > 0.
    n_edges : int
        Tangential directions per torsional level, >= 3.
    reference_point : (3,) float64, metres
        Point the torques are taken about (the object's centroid).
    torsion_levels : int
        Latitudes of the friction ellipsoid sampled, >= 1 (see the module docstring).
    tangents : (k, 3) or (3,) float64, optional
        First tangent direction of each contact (see ``tangent_frames``).

    Returns
    -------
    (k * wrenches_per_contact(n_edges, torsion_levels), 6) float64
        Rows ``(f_x, f_y, f_z, tau_x / L, tau_y / L, tau_z / L)``, contact after contact.

    """
    points, normals, reference, scale, mu = _contacts(points, normals, reference_point,
                                                      torque_scale, mu)
    try:
        e_n = np.broadcast_to(np.asarray(e_n, dtype=np.float64), (len(points),))
    except ValueError:
        raise ParameterError(
            f'e_n must be a number or have shape ({len(points)},) (one per contact), got '
            f'{np.shape(e_n)}') from None
    if not np.all(np.isfinite(e_n)) or np.any(e_n < 0.0):
        raise ParameterError(f'e_n must be finite and >= 0 m for every contact, got {e_n!r}')
    n_edges, levels = _check_edges(n_edges, torsion_levels)
    t1, t2 = tangent_frames(normals, tangents)
    # Unit-sphere samples (c1, c2, s): tangential components and the torsional one.
    samples = []
    for j in range(levels):
        lat = math.pi * (j + 1) / (levels + 1) - math.pi / 2.0
        phase = 0.5 * j * 2.0 * math.pi / n_edges
        phi = phase + 2.0 * math.pi * np.arange(n_edges) / n_edges
        samples.append(np.column_stack([math.cos(lat) * np.cos(phi),
                                        math.cos(lat) * np.sin(phi),
                                        np.full(n_edges, math.sin(lat))]))
    samples.append(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    samples = np.concatenate(samples)
    force = (normals[:, None, :] + mu * (samples[None, :, 0, None] * t1[:, None, :]
                                         + samples[None, :, 1, None] * t2[:, None, :]))
    arm = (points - reference)[:, None, :]
    torque = np.cross(arm, force) + (mu * e_n[:, None, None] * samples[None, :, 2, None]
                                     * normals[:, None, :])
    return np.concatenate([force, torque / scale], axis=2).reshape(-1, 6)


def point_contact_wrenches(points, normals, mu, torque_scale, n_edges, reference_point,
                           tangents=None):
    """
    Return linearised Coulomb friction cones of point contacts (no torsion) at unit normal force.

    Parameters are those of ``soft_finger_wrenches``; each contact contributes ``n_edges``
    wrenches (the cone's edges). Two such contacts span at most five wrench dimensions, so
    their epsilon is 0: the torsional term is what makes a two-finger grasp force closure.

    Returns
    -------
    (k * n_edges, 6) float64

    """
    points, normals, reference, scale, mu = _contacts(points, normals, reference_point,
                                                      torque_scale, mu)
    n_edges, _ = _check_edges(n_edges, 1)
    t1, t2 = tangent_frames(normals, tangents)
    phi = 2.0 * math.pi * np.arange(n_edges) / n_edges
    force = normals[:, None, :] + mu * (np.cos(phi)[None, :, None] * t1[:, None, :]
                                        + np.sin(phi)[None, :, None] * t2[:, None, :])
    torque = np.cross((points - reference)[:, None, :], force)
    return np.concatenate([force, torque / scale], axis=2).reshape(-1, 6)
