"""
Does a two-finger soft-contact grasp hold the object's weight: the minimum grip force.

``min_grip_force`` / ``min_grip_force_batch`` check the contacts (points, inward normals,
torsional eccentricities, friction) and the load (weight at the centre of mass over gravity
directions) and return the least grip force that holds every direction within the
linearised soft-finger limit surface (``limit_surface``; conservative), inf when none does.
Equal normal forces by default, ``coupled=True`` for mechanically coupled fingers. Opposed
normals use the exact closed form of ``statics`` (``method='closed_form'``), others the
reference LP (``method='lp'``). Model, bounds and reduction: ``docs/holding.md``.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics.limit_surface import DEFAULT_FRICTION_EDGES, friction_edges
from quadgrasp_core.mechanics.limit_surface import friction_polytope, polytope_inradius
from quadgrasp_core.mechanics.statics import AXIAL_LOAD_TOLERANCE, closed_form_intervals
from quadgrasp_core.mechanics.statics import INTERVAL_RELATIVE, lp_interval, tangent_frames
from quadgrasp_core.vectors import unit_vector3

__all__ = ['ANTIPARALLEL_TOLERANCE', 'AXIAL_LOAD_TOLERANCE', 'BatchHoldingResult',
           'DEFAULT_FRICTION_EDGES', 'HoldingResult', 'STANDARD_GRAVITY', 'friction_polytope',
           'gravity_directions', 'gravity_rings', 'min_grip_force', 'min_grip_force_batch',
           'polytope_inradius', 'weight_margin']

#: Standard acceleration of gravity, m/s^2 (weight = mass * STANDARD_GRAVITY).
STANDARD_GRAVITY = 9.80665
#: Normals with |n_1 + n_2| below this (about the angle in radians by which they miss being
#: opposed) take the closed form, with the closing axis n = (n_1 - n_2) / |n_1 - n_2|.
ANTIPARALLEL_TOLERANCE = 1e-6


@dataclasses.dataclass(frozen=True)
class HoldingResult:
    """
    Minimum grip force of one grasp over a set of gravity directions.

    Attributes
    ----------
    force : float, newtons
        Smallest per-finger normal force that holds the weight along every direction (the
        largest of ``forces``); inf when no force up to ``max_force`` does.
    binding_index : int
        Index of the direction that sets ``force`` (the first infeasible one when inf).
    binding_direction : (3,) float64, unit
        That direction.
    forces : (s,) float64, newtons
        Minimum force for each direction (inf: cannot be held at any force up to max_force).
    max_forces : (s,) float64, newtons
        Largest force that still holds each direction (inf: any larger force holds too; inf
        also where ``forces`` is inf).
    directions : (s, 3) float64, unit
        The gravity directions, normalised.
    method : str
        'closed_form' or 'lp'.

    """

    force: float
    binding_index: int
    binding_direction: np.ndarray
    forces: np.ndarray
    max_forces: np.ndarray
    directions: np.ndarray
    method: str


@dataclasses.dataclass(frozen=True)
class BatchHoldingResult:
    """
    Minimum grip forces of b grasps over s gravity directions (``min_grip_force_batch``).

    Attributes
    ----------
    force : (b,) float64, newtons
        Per grasp, as ``HoldingResult.force``.
    binding_index : (b,) int64
        Per grasp, as ``HoldingResult.binding_index``.
    forces : (b, s) float64, newtons
        Minimum force per grasp and direction.
    max_forces : (b, s) float64, newtons
        Largest holding force per grasp and direction.

    """

    force: np.ndarray
    binding_index: np.ndarray
    forces: np.ndarray
    max_forces: np.ndarray


def gravity_directions(nominal=(0.0, 0.0, -1.0), cone_angle=0.0, samples=7, reference=None):
    """
    Return the nominal gravity direction and a ring of directions on the cone around it.

    The first row is the nominal direction; the other ``samples - 1`` lie on the cone of
    half-angle ``cone_angle`` about it, equally spaced in azimuth, the first towards
    ``reference`` (projected perpendicular to the nominal; default: the world axis least
    aligned with the nominal, x for a vertical nominal). Pass the closing axis as reference to
    put the worst directions of a parallel grasp, the ones tilted along the axis, on the ring
    (with an even number of ring directions both senses are in it). The minimum force is a
    convex, positively homogeneous function of the load, so over the whole cone it exceeds
    its largest value on the boundary circle by at most the factor 1 / cos(cone_angle); the
    ring samples that circle.

    Parameters
    ----------
    nominal : (3,) float64
        Nominal gravity direction (normalised here), default -z.
    cone_angle : float, radians
        Half-angle of the cone, in [0, pi/2). 0 returns the nominal direction alone.
    samples : int
        Number of directions returned when cone_angle > 0, >= 1 (1: the nominal alone).
    reference : (3,) float64, optional
        Azimuth of the first ring direction (not parallel to nominal).

    Returns
    -------
    (s, 3) float64, unit
        s = 1 when cone_angle == 0 or samples == 1, else samples.

    """
    nominal = unit_vector3('nominal', nominal)
    try:
        cone_angle = float(cone_angle)
    except (TypeError, ValueError):
        raise ParameterError(f'cone_angle must be a number (radians), got {cone_angle!r}') \
            from None
    if not (0.0 <= cone_angle < math.pi / 2.0):
        raise ParameterError(f'cone_angle must be in [0, pi/2) radians, got {cone_angle!r}')
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ParameterError(f'samples must be an integer >= 1, got {samples!r}')
    if cone_angle == 0.0 or samples == 1:
        return nominal[None, :].copy()
    if reference is None:
        axis = np.eye(3)[int(np.argmin(np.abs(nominal)))]
    else:
        axis = unit_vector3('reference', reference)
    u = axis - (axis @ nominal) * nominal
    if np.linalg.norm(u) < 1e-9:
        raise ParameterError(f'reference must not be parallel to nominal, got {reference!r}')
    u /= np.linalg.norm(u)
    return _rings(nominal, cone_angle, samples, u[None, :])[0]


def _rings(nominal, cone_angle, samples, starts):
    """
    Return (b, samples, 3): the nominal and a ring on the cone starting at each unit start.

    ``starts`` (b, 3): unit vectors perpendicular to the unit ``nominal``, the azimuth of
    each ring's first direction.
    """
    v = np.cross(nominal, starts)
    psi = 2.0 * math.pi * np.arange(samples - 1) / (samples - 1)
    ring = (math.cos(cone_angle) * nominal
            + math.sin(cone_angle) * (np.cos(psi)[None, :, None] * starts[:, None, :]
                                      + np.sin(psi)[None, :, None] * v[:, None, :]))
    ring /= np.linalg.norm(ring, axis=2)[..., None]
    return np.concatenate([np.broadcast_to(nominal, (len(starts), 1, 3)), ring], axis=1)


def gravity_rings(nominal, cone_angle, samples, references, fallbacks):
    """
    Return per grasp the nominal gravity direction and a ring on the cone, turned with the grasp.

    As ``gravity_directions`` with ``reference`` per grasp: the first ring direction of grasp
    i lies towards ``references[i]`` (its closing axis), or towards ``fallbacks[i]`` where the
    reference is within 1e-6 of parallel to the nominal. The ring follows the grasp, not the
    world axes, so the force a grasp needs does not change when object, plane and gravity
    turn together.

    Parameters
    ----------
    nominal : (3,) float64
        Nominal gravity direction (normalised here).
    cone_angle : float, radians
        Half-angle of the cone, in [0, pi/2); 0 returns the nominal direction alone.
    samples : int
        Directions per grasp when cone_angle > 0, >= 1.
    references, fallbacks : (b, 3) float64
        Azimuth of each grasp's first ring direction, and the one used where it is parallel to
        the nominal (fallbacks must not be).

    Returns
    -------
    (b, s, 3) float64, unit
        s as for ``gravity_directions``.

    """
    base = gravity_directions(nominal, cone_angle, samples)
    references = np.asarray(references, dtype=np.float64).reshape(-1, 3)
    fallbacks = np.asarray(fallbacks, dtype=np.float64).reshape(-1, 3)
    b = len(references)
    if len(base) == 1:
        return np.broadcast_to(base, (b, 1, 3)).copy()
    g = base[0]
    u = references - (references @ g)[:, None] * g
    norm = np.linalg.norm(u, axis=1)
    parallel = norm < 1e-6 * np.maximum(np.linalg.norm(references, axis=1), 1e-300)
    if np.any(parallel):
        other = fallbacks[parallel] - (fallbacks[parallel] @ g)[:, None] * g
        u[parallel] = other
        norm[parallel] = np.linalg.norm(other, axis=1)
    if np.any(norm <= 0.0) or not np.all(np.isfinite(u)):
        raise ParameterError('a ring reference and its fallback are both parallel to gravity')
    u /= norm[:, None]
    return _rings(g, cone_angle, samples, u)


def weight_margin(force, min_force):
    """
    Return how many times its weight the grasp holds at grip force ``force``.

    The statics are linear and homogeneous: if grip force f holds the load W, then t f holds
    t W for any t > 0. So at grip force F the heaviest multiple of the weight held is
    F / min_force (margin >= 1: the weight is held with that safety factor; < 1: it slips).
    When the holding interval is bounded (``max_forces`` finite, offset contacts) F also
    needs to stay below the correspondingly scaled maximum, which this ratio does not check.

    Parameters
    ----------
    force : float or array, newtons
        Grip force applied per finger, >= 0.
    min_force : float or array, newtons
        ``HoldingResult.force`` (> 0; inf gives 0, 0 gives inf).

    Returns
    -------
    float or ndarray
        force / min_force, broadcast.

    """
    force = np.asarray(force, dtype=np.float64)
    min_force = np.asarray(min_force, dtype=np.float64)
    if np.any(np.isnan(force)) or np.any(force < 0.0) or np.any(np.isinf(force)):
        raise ParameterError(f'force must be finite and >= 0 N, got {force!r}')
    if np.any(np.isnan(min_force)) or np.any(min_force < 0.0):
        raise ParameterError(f'min_force must be >= 0 N (inf allowed), got {min_force!r}')
    safe = np.where(min_force == 0.0, 1.0, min_force)
    margin = np.where(min_force == 0.0, np.inf, force / safe)
    margin = np.where(np.isinf(min_force), 0.0, margin)
    return float(margin) if margin.ndim == 0 else margin


# --------------------------------------------------------------------------- input checks


def _array(value, name, shape, what):
    """Return value as float64 broadcast to ``shape``, finite, or raise ParameterError."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be {what}, got {value!r}') from None
    try:
        array = np.broadcast_to(array, shape)
    except ValueError:
        raise ParameterError(f'{name} must be {what} (shape {shape}), got shape '
                             f'{array.shape}') from None
    if not np.all(np.isfinite(array)):
        raise ParameterError(f'{name} must be finite, got {value!r}')
    return array


def _unit_rows(array, name):
    """Return rows of ``(..., 3)`` normalised; zero rows raise ParameterError."""
    norm = np.linalg.norm(array, axis=-1)
    if np.any(norm < 1e-12):
        raise ParameterError(f'{name} must be non-zero vectors, got {array!r}')
    return array / norm[..., None]


def _inputs(points, normals, e_n, mu, weight, center_of_mass, gravity_dirs, n_edges, max_force,
            tangents):
    """Check and broadcast the inputs of the batched problem."""
    try:
        points = np.asarray(points, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError('points and normals must be (b, 2, 3) arrays of numbers') from None
    if points.ndim != 3 or points.shape[1:] != (2, 3) or len(points) == 0:
        raise ParameterError(f'points must have shape (b, 2, 3) (two contacts per grasp), got '
                             f'{points.shape}')
    if normals.shape != points.shape:
        raise ParameterError(f'normals must have the shape of points {points.shape}, got '
                             f'{normals.shape}')
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ParameterError('contact points and normals must be finite (got NaN or inf)')
    normals = _unit_rows(normals, 'contact normals')
    b = len(points)
    e_n = _array(e_n, 'e_n', (b, 2), 'a number, a (2,) pair or a (b, 2) array, metres')
    if np.any(e_n < 0.0):
        raise ParameterError(f'e_n must be >= 0 m (0: no torsional friction), got {e_n!r}')
    mu = _array(mu, 'mu', (b,), 'a number or (b,) array')
    if np.any(mu < 0.0):
        raise ParameterError(f'friction coefficient mu must be >= 0, got {mu!r}')
    weight = _array(weight, 'weight', (b,), 'a number or (b,) array, newtons (mass * g)')
    if np.any(weight < 0.0):
        raise ParameterError(f'weight must be >= 0 N, got {weight!r}')
    com = _array(center_of_mass, 'center_of_mass', (b, 3), 'a (3,) or (b, 3) array, metres')
    try:
        dirs = np.asarray(gravity_dirs, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f'gravity_dirs must be an (s, 3) array, got {gravity_dirs!r}') \
            from None
    if dirs.shape == (3,):
        dirs = dirs[None, :]
    per_grasp = dirs.ndim == 3 and dirs.shape[0] == b and dirs.shape[2] == 3
    if not per_grasp and (dirs.ndim != 2 or dirs.shape[1] != 3) or dirs.shape[-2] == 0:
        raise ParameterError(f'gravity_dirs must have shape (s, 3) or ({b}, s, 3), s > 0, got '
                             f'{dirs.shape}')
    if not np.all(np.isfinite(dirs)):
        raise ParameterError('gravity_dirs must be finite')
    dirs = _unit_rows(dirs.reshape(-1, 3), 'gravity_dirs').reshape(dirs.shape)
    n_edges = friction_edges(n_edges)
    try:
        max_force = float(max_force)
    except (TypeError, ValueError):
        raise ParameterError(f'max_force must be a number (N), got {max_force!r}') from None
    if math.isnan(max_force) or max_force <= 0.0:
        raise ParameterError(f'max_force must be > 0 N (inf: no limit), got {max_force!r}')
    if tangents is not None:
        tangents = _array(tangents, 'tangents', (b, 3), 'a (3,) or (b, 3) array')
    width = np.einsum('bj,bj->b', points[:, 1] - points[:, 0], normals[:, 0])
    if np.any(width <= 0.0):
        raise ParameterError(
            'the contacts must face each other: contact 2 must lie on the side of contact 1 '
            f'its normal points to, n_1 . (p_2 - p_1) > 0; got {width!r} m')
    return points, normals, e_n, mu, weight, com, dirs, n_edges, max_force, tangents


def _combine(f_min, f_max, max_force):
    """Apply max_force and reduce over directions: (force, binding, forces, max_forces)."""
    f_min = np.where(f_min > max_force, np.inf, f_min)
    f_max = np.where(np.isinf(f_min), np.inf, f_max)
    force = np.max(f_min, axis=-1)
    binding = np.argmax(f_min, axis=-1)
    # One force must hold every direction: the intervals must share a point.
    common = np.min(f_max, axis=-1)
    force = np.where(force > common * (1.0 + INTERVAL_RELATIVE), np.inf, force)
    return force, binding, f_min, f_max


def min_grip_force_batch(points, normals, e_n, mu, weight, center_of_mass, gravity_dirs,
                         n_edges=DEFAULT_FRICTION_EDGES, max_force=math.inf, tangents=None,
                         coupled=False):
    """
    Return the minimum grip forces of b two-finger grasps (vectorised ``min_grip_force``).

    Grasps with opposed normals are solved together by the closed form (about 12 us per grasp
    for 7 directions at 8 edges, 200 grasps in 2.4 ms); the others one direction at a time by
    the LP (about 3 ms per direction).

    Parameters
    ----------
    points : (b, 2, 3) float64, metres
        Contact points of each grasp.
    normals : (b, 2, 3) float64
        Inward contact normals (normalised here).
    e_n : float, (2,) or (b, 2) float64, metres
        Torsional eccentricities, >= 0.
    mu : float or (b,) float64
        Friction coefficients, >= 0.
    weight : float or (b,) float64, newtons
        Weights (mass * g), >= 0.
    center_of_mass : (3,) or (b, 3) float64, metres
        Centres of mass.
    gravity_dirs : (s, 3) or (b, s, 3) float64
        Gravity directions (normalised here), shared by all grasps or per grasp
        (``gravity_rings``).
    n_edges, max_force, tangents, coupled
        As in ``min_grip_force``; tangents (3,) or (b, 3).

    Returns
    -------
    BatchHoldingResult

    """
    (points, normals, e_n, mu, weight, com, dirs, n_edges, max_force,
     tangents) = _inputs(points, normals, e_n, mu, weight, center_of_mass, gravity_dirs,
                         n_edges, max_force, tangents)
    b = len(points)
    per_grasp = dirs.ndim == 3
    f_min = np.empty((b, dirs.shape[-2]))
    f_max = np.empty((b, dirs.shape[-2]))
    opposed = np.linalg.norm(normals[:, 0] + normals[:, 1], axis=1) <= ANTIPARALLEL_TOLERANCE
    if np.any(opposed):
        axis = normals[opposed, 0] - normals[opposed, 1]
        axis /= np.linalg.norm(axis, axis=1)[:, None]
        t1, t2 = tangent_frames(axis, None if tangents is None else tangents[opposed])
        f_min[opposed], f_max[opposed] = closed_form_intervals(
            points[opposed], axis, t1, t2, e_n[opposed], mu[opposed], weight[opposed],
            com[opposed], dirs[opposed] if per_grasp else dirs, n_edges, coupled)
    for i in np.flatnonzero(~opposed):
        t1, t2 = tangent_frames(normals[i], None if tangents is None else tangents[i])
        for k, direction in enumerate(dirs[i] if per_grasp else dirs):
            f_min[i, k], f_max[i, k] = lp_interval(points[i], normals[i], t1, t2, e_n[i],
                                                   float(mu[i]), float(weight[i]), com[i],
                                                   direction, n_edges, coupled)
    force, binding, f_min, f_max = _combine(f_min, f_max, max_force)
    return BatchHoldingResult(force=force, binding_index=binding, forces=f_min,
                              max_forces=f_max)


def min_grip_force(points, normals, e_n, mu, weight, center_of_mass, gravity_dirs,
                   n_edges=DEFAULT_FRICTION_EDGES, max_force=math.inf, tangents=None,
                   coupled=False, method='auto'):
    """
    Return the smallest per-finger grip force that holds the weight along every direction.

    See the module docstring for the model, the linearisation and the reduction.

    Parameters
    ----------
    points : (2, 3) float64, metres
        Contact points (pressure centroids) of the two pads.
    normals : (2, 3) float64
        Inward contact normals (into the object, normalised here); the pads face each other,
        n_1 . (p_2 - p_1) > 0.
    e_n : float or (2,) float64, metres
        Torsional eccentricity of each contact, >= 0 (0: a point contact, no torsion).
    mu : float
        Friction coefficient, >= 0.
    weight : float, newtons
        Weight of the object, mass * g (``STANDARD_GRAVITY``), >= 0.
    center_of_mass : (3,) float64, metres
        Where the weight acts; torques are taken about it.
    gravity_dirs : (s, 3) or (3,) float64
        Gravity directions to hold (``gravity_directions``), normalised here.
    n_edges : int
        Tangential directions of the linearised limit surface (``friction_polytope``), >= 3.
    max_force : float, newtons
        Largest grip force of the gripper, > 0: a larger minimum counts as not holding (inf).
    tangents : (3,) float64, optional
        First tangent direction t1 of the linearisation (projected onto the tangent planes),
        e.g. the gripper's x axis; default the world axis least aligned with the normal.
    coupled : bool
        False: both normal forces equal f. True: their mean is f and their difference holds
        the load along the closing axis (mechanically coupled fingers).
    method : str
        'auto' (closed form for opposed normals, else LP), 'closed_form' (opposed normals
        only) or 'lp' (reference, any normals).

    Returns
    -------
    HoldingResult

    Raises
    ------
    ParameterError
        Wrong shapes, non-finite values, zero normals, negative mu, e_n or weight, contacts
        that do not face each other, 'closed_form' on normals that are not opposed.

    """
    points = np.asarray(points, dtype=np.float64) if _numeric(points) else points
    normals = np.asarray(normals, dtype=np.float64) if _numeric(normals) else normals
    if np.shape(points) != (2, 3) or np.shape(normals) != (2, 3):
        raise ParameterError(f'points and normals must have shape (2, 3), got '
                             f'{np.shape(points)} and {np.shape(normals)}')
    if np.shape(e_n) not in ((), (2,)):
        raise ParameterError(f'e_n must be a number or a (2,) pair, got shape {np.shape(e_n)}')
    if np.shape(mu) != () or np.shape(weight) != ():
        raise ParameterError(f'mu and weight must be numbers, got {mu!r}, {weight!r}')
    if np.shape(center_of_mass) != (3,):
        raise ParameterError(f'center_of_mass must be a (3,) point, got {center_of_mass!r}')
    if method not in ('auto', 'closed_form', 'lp'):
        raise ParameterError(f"method must be 'auto', 'closed_form' or 'lp', got {method!r}")
    e_pair = np.broadcast_to(np.asarray(e_n, dtype=np.float64), (2,))[None, :]
    (pts, nrm, e_b, mu_b, w_b, com, dirs, n_edges, max_force,
     tan) = _inputs(points[None], normals[None], e_pair, mu, weight, center_of_mass,
                    gravity_dirs, n_edges, max_force, tangents)
    opposed = np.linalg.norm(nrm[0, 0] + nrm[0, 1]) <= ANTIPARALLEL_TOLERANCE
    if method == 'closed_form' and not opposed:
        raise ParameterError(
            'the closed form needs opposed normals (|n_1 + n_2| <= '
            f'{ANTIPARALLEL_TOLERANCE}), got |n_1 + n_2| = {np.linalg.norm(nrm[0].sum(0))}; '
            "use method='lp' or 'auto'")
    if method == 'lp' or not opposed:
        t1, t2 = tangent_frames(nrm[0], None if tan is None else tan[0])
        f_min = np.empty((1, len(dirs)))
        f_max = np.empty((1, len(dirs)))
        for k, direction in enumerate(dirs):
            f_min[0, k], f_max[0, k] = lp_interval(pts[0], nrm[0], t1, t2, e_b[0],
                                                   float(mu_b[0]), float(w_b[0]), com[0],
                                                   direction, n_edges, coupled)
        used = 'lp'
    else:
        axis = (nrm[:, 0] - nrm[:, 1]) / np.linalg.norm(nrm[:, 0] - nrm[:, 1], axis=1)[:, None]
        t1, t2 = tangent_frames(axis, tan)
        f_min, f_max = closed_form_intervals(pts, axis, t1, t2, e_b, mu_b, w_b, com, dirs,
                                             n_edges, coupled)
        used = 'closed_form'
    force, binding, f_min, f_max = _combine(f_min, f_max, max_force)
    binding_direction = dirs[int(binding[0])].copy()
    for array in (binding_direction, f_min, f_max, dirs):
        array.setflags(write=False)
    return HoldingResult(force=float(force[0]), binding_index=int(binding[0]),
                         binding_direction=binding_direction, forces=f_min[0],
                         max_forces=f_max[0], directions=dirs, method=used)


def _numeric(value):
    """Return whether value converts to a float array."""
    try:
        np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return True
