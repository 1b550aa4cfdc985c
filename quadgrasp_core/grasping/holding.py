"""
Does a two-finger soft-contact grasp hold the object's weight: the minimum grip force.

Model (``docs/holding.md`` has the derivations). Contact i of a parallel gripper has a point
p_i, an inward unit normal n_i, a torsional eccentricity e_i and the friction coefficient mu.
It applies a normal force f_i n_i, a tangential force T_i (perpendicular to n_i) and a torsional
moment tau_i about n_i, inside the elliptic soft-finger limit surface::

    |T_i|^2 + tau_i^2 / e_i^2 <= mu^2 f_i^2

The load is the weight w (N) acting at the centre of mass c along a unit gravity direction g:
the wrench (w g, 0) about c. The grasp holds it at grip force f when some contact forces within
the limit surfaces balance it (rigid-body statics)::

    sum_i (f_i n_i + T_i) + w g = 0
    sum_i ((p_i - c) x (f_i n_i + T_i) + tau_i n_i) = 0

Normal forces: ``coupled=False`` (the default) is the brief's model, both pads squeeze with the
same force, f_1 = f_2 = f. With opposed normals (n_2 = -n_1) the normal forces then cancel
along the closing axis and the tangential forces have no component along it, so a load with a
component along the closing axis cannot be held at any force (the result is inf): friction
cannot help there. ``coupled=True`` models a gripper whose fingers are mechanically coupled
(rack and pinion, linkage, belt): the actuator sets the mean f = (f_1 + f_2) / 2 and the
mechanism takes the difference, f_1 - f_2 = -w g . n_1 (each >= 0), so an axial load is held by
unequal normal forces.

Linearisation. At unit normal force the admissible ``(T . t1, T . t2, tau / e) / mu`` form the
unit ball. It is replaced by an inscribed polytope Q (``friction_polytope``): ``n_edges``
tangential directions on each of the latitudes ``j pi / (2 m)``, ``|j| < m``,
``m = max(1, round(n_edges / 4))``, all rings aligned, plus the two poles (8 edges: the
equator, +-45 degrees and the poles, 26 vertices). Q lies inside the ball, so the force is
conservative (>= the elliptic answer). It contains the ball of radius ``rho = polytope_inradius
(n_edges)`` (0.8629 for 8 edges), so the force is at most the elliptic answer at friction
``rho mu``; when the contact points lie on the common normal line (no squeeze torque) the
problem is homogeneous in mu and that is the elliptic answer divided by rho. Along pure
friction the ratio is cos(pi / n_edges) (0.924 for 8), along a generator 1.

Reduction (the fast path, ``method='closed_form'``). With opposed normals n_2 = -n_1 = -n the
statics split: the force along n fixes f_1 - f_2 (0 or -w g . n, see above), the force in the
tangent plane and the torque perpendicular to n are four equations in the four tangential
unknowns T_1, T_2 and give them in closed form, affine in f::

    L = n . (p_2 - p_1) > 0                 (the grasp width)
    delta = (p_1 - p_2) + L n               (offset of the points, perpendicular to n)
    T_2 = -n x ((p_1 - c) x W_t - m_d) / L + f delta / L,    T_1 = -W_t - T_2

with W_t the tangential part of the load and m_d = (f_1 - f) (p_1 + p_2 - 2 c) x n the torque of
the unequal normal forces. The torque about n fixes only the sum of the two torsions,
tau_1 - tau_2 = M_0 = n . ((p_1 - c) x W_t + delta x T_2(0)), independent of f (the
squeeze's own torque has no component along n). One unknown is left, the split alpha of M_0
between the contacts: the grasp holds at f iff some alpha puts both contacts inside f_i mu Q,
a linear program in the two variables (f, alpha). It is solved exactly by Fourier-Motzkin
elimination of alpha: every pair of facet inequalities with opposite alpha coefficients gives a
bound on f. The holding set of f is an interval [f_min, f_max] (a ray meets a convex set in a
segment); f_max is inf unless the points are so far offset (|delta| / L above the friction
available) that the squeeze itself tips the object, and then too high a force loses the grasp.

Contacts whose normals are not opposed (|n_1 + n_2| > ``ANTIPARALLEL_TOLERANCE``) are solved by
the reference LP (``method='lp'``, ``scipy.optimize.linprog`` with HiGHS, about a millisecond
per gravity direction). Note that two soft contacts with non-parallel normals have only five
independent friction wrenches: with equal normal forces the grip force is then generally fixed
by the load (a single holding value, f_min = f_max), a property of rigid-body statics worth
avoiding by passing the pads' normals (the closing axis) for a parallel gripper.
"""

import dataclasses
import functools
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

__all__ = ['ANTIPARALLEL_TOLERANCE', 'AXIAL_LOAD_TOLERANCE', 'BatchHoldingResult',
           'DEFAULT_FRICTION_EDGES', 'HoldingResult', 'STANDARD_GRAVITY', 'friction_polytope',
           'gravity_directions', 'min_grip_force', 'min_grip_force_batch', 'polytope_inradius',
           'weight_margin']

#: Standard acceleration of gravity, m/s^2 (weight = mass * STANDARD_GRAVITY).
STANDARD_GRAVITY = 9.80665
#: Default number of tangential directions of the linearised limit surface.
DEFAULT_FRICTION_EDGES = 8
#: Normals with |n_1 + n_2| below this (about the angle in radians by which they miss being
#: opposed) take the closed form, with the closing axis n = (n_1 - n_2) / |n_1 - n_2|.
ANTIPARALLEL_TOLERANCE = 1e-6
#: With equal normal forces and opposed normals, a load whose component along the closing axis
#: exceeds this fraction of the weight cannot be held (inf).
AXIAL_LOAD_TOLERANCE = 1e-9
# Relative size (to its terms) under which a Fourier-Motzkin coefficient of f counts as zero.
_ZERO_RELATIVE = 1e-11
# A bound 0 f <= R with R below minus this fraction of the largest term is violated.
_VIOLATION_RELATIVE = 1e-9
# Relative slack when comparing the two ends of a holding interval.
_INTERVAL_RELATIVE = 1e-9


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


@functools.lru_cache(maxsize=32)
def friction_polytope(n_edges=DEFAULT_FRICTION_EDGES):
    """
    Return the inscribed polytope Q of the unit ball used for the limit surface.

    Coordinates are ``(T . t1, T . t2, tau / e) / (mu f_n)``. The vertices are ``n_edges``
    directions ``phi_k = 2 pi k / n_edges`` on each latitude ``theta_j = j pi / (2 m)``,
    ``|j| < m``, ``m = max(1, round(n_edges / 4))``, and the poles ``(0, 0, +-1)``.

    Parameters
    ----------
    n_edges : int
        Tangential directions per latitude, >= 3.

    Returns
    -------
    vertices : (v, 3) float64, unit
        Vertices (the generators of the LP), on the unit sphere.
    facet_normals : (k, 3) float64, unit
        Outward facet normals h.
    facet_offsets : (k,) float64
        Offsets g > 0: Q = {y : h . y <= g for every facet}.

    """
    n_edges = _check_edges(n_edges)
    m = max(1, int(round(n_edges / 4.0)))
    phi = 2.0 * math.pi * np.arange(n_edges) / n_edges
    rings = []
    for j in range(-m + 1, m):
        theta = j * math.pi / (2.0 * m)
        rings.append(np.column_stack([math.cos(theta) * np.cos(phi),
                                      math.cos(theta) * np.sin(phi),
                                      np.full(n_edges, math.sin(theta))]))
    rings.append(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    vertices = np.concatenate(rings)
    hull = ConvexHull(vertices)
    # Qhull triangulates the planar quadrilaterals: keep one row per plane.
    equations = np.unique(np.round(hull.equations, 12), axis=0)
    normals = equations[:, :3] / np.linalg.norm(equations[:, :3], axis=1)[:, None]
    offsets = -equations[:, 3] / np.linalg.norm(equations[:, :3], axis=1)
    for array in (vertices, normals, offsets):
        array.setflags(write=False)
    return vertices, normals, offsets


def polytope_inradius(n_edges=DEFAULT_FRICTION_EDGES):
    """
    Return rho, the radius of the largest ball about the origin inside ``friction_polytope``.

    The facets are the trapezoids between consecutive latitudes a < b (triangles at the poles),
    symmetric about their mid meridian. The plane of such a facet contains its horizontal edges,
    perpendicular to the mid meridian plane, so its distance to the origin is the distance of
    the line through the edge midpoints ``(c cos a, sin a)`` and ``(c cos b, sin b)``,
    ``c = cos(pi / n_edges)``, in that plane::

        rho = min over bands of  c sin(b - a) / sqrt(c^2 (cos b - cos a)^2 + (sin b - sin a)^2)

    Parameters
    ----------
    n_edges : int
        Tangential directions per latitude, >= 3.

    Returns
    -------
    float
        0.5774 for 4 edges (octahedron), 0.8629 for 8, 0.9351 for 12, 0.9626 for 16.

    """
    n_edges = _check_edges(n_edges)
    m = max(1, int(round(n_edges / 4.0)))
    c = math.cos(math.pi / n_edges)
    best = math.inf
    for j in range(m):
        a, b = j * math.pi / (2.0 * m), (j + 1) * math.pi / (2.0 * m)
        distance = c * math.sin(b - a) / math.hypot(c * (math.cos(b) - math.cos(a)),
                                                    math.sin(b) - math.sin(a))
        best = min(best, distance)
    return best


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
    nominal = _unit_vector(nominal, 'nominal')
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
        axis = _unit_vector(reference, 'reference')
    u = axis - (axis @ nominal) * nominal
    if np.linalg.norm(u) < 1e-9:
        raise ParameterError(f'reference must not be parallel to nominal, got {reference!r}')
    u /= np.linalg.norm(u)
    v = np.cross(nominal, u)
    psi = 2.0 * math.pi * np.arange(samples - 1) / (samples - 1)
    ring = (math.cos(cone_angle) * nominal[None, :]
            + math.sin(cone_angle) * (np.cos(psi)[:, None] * u + np.sin(psi)[:, None] * v))
    ring /= np.linalg.norm(ring, axis=1)[:, None]
    return np.concatenate([nominal[None, :], ring])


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


def _check_edges(n_edges):
    """Return n_edges as an int >= 3."""
    if isinstance(n_edges, bool) or not isinstance(n_edges, (int, np.integer)) or n_edges < 3:
        raise ParameterError(f'n_edges must be an integer >= 3, got {n_edges!r}')
    return int(n_edges)


def _unit_vector(value, name):
    """Return a finite non-zero (3,) vector, normalised."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a (3,) vector, got {value!r}') from None
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ParameterError(f'{name} must be a finite (3,) vector, got {value!r}')
    norm = np.linalg.norm(array)
    if norm < 1e-12:
        raise ParameterError(f'{name} must be non-zero, got {value!r}')
    return array / norm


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
    if dirs.ndim != 2 or dirs.shape[1] != 3 or len(dirs) == 0:
        raise ParameterError(f'gravity_dirs must have shape (s, 3), s > 0, got {dirs.shape}')
    if not np.all(np.isfinite(dirs)):
        raise ParameterError('gravity_dirs must be finite')
    dirs = _unit_rows(dirs, 'gravity_dirs')
    n_edges = _check_edges(n_edges)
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


def _frames(normals, tangents):
    """Return unit tangents t1 (projected tangents or least-aligned axis) and t2 = n x t1."""
    if tangents is None:
        axis = np.eye(3)[np.argmin(np.abs(normals), axis=-1)]
    else:
        axis = np.broadcast_to(tangents, normals.shape)
    t1 = axis - np.sum(axis * normals, axis=-1)[..., None] * normals
    norm = np.linalg.norm(t1, axis=-1)
    if np.any(norm < 1e-9):
        raise ParameterError('tangents must not be parallel to the contact normals')
    t1 = t1 / norm[..., None]
    return t1, np.cross(normals, t1)


# ----------------------------------------------------------------------------- closed form


def _closed_form(points, axis, t1, t2, e_n, mu, weight, com, dirs, n_edges, coupled):
    """
    Solve the opposed-normal problem exactly for b grasps and s directions.

    Returns the (b, s) minimum and maximum holding forces (inf, inf when none holds).
    """
    _, h, g = friction_polytope(n_edges)
    up, down = h[:, 2] > 0.0, h[:, 2] < 0.0
    h_up, g_up, h_down, g_down = h[up], g[up], h[down], g[down]
    n = axis
    p1, p2 = points[:, 0], points[:, 1]
    r1 = p1 - com
    d = p1 - p2
    width = -np.einsum('bj,bj->b', d, n)
    delta = d + width[:, None] * n                                        # (b, 3)
    load = weight[:, None, None] * dirs[None, :, :]                       # (b, s, 3)
    axial = np.einsum('bsj,bj->bs', load, n)
    load_t = load - axial[..., None] * n[:, None, :]
    if coupled:
        shift = -0.5 * axial                                              # f_1 - f, (b, s)
        bad_axial = np.zeros(axial.shape, dtype=bool)
    else:
        shift = np.zeros_like(axial)
        bad_axial = np.abs(axial) > AXIAL_LOAD_TOLERANCE * np.maximum(weight, 1e-300)[:, None]
    m_shift = shift[..., None] * np.cross(p1 + p2 - 2.0 * com, n)[:, None, :]
    q = np.cross(r1[:, None, :], load_t) - m_shift
    a2 = -np.cross(n[:, None, :], q) / width[:, None, None]               # (b, s, 3)
    b2 = delta / width[:, None]                                           # (b, 3)
    a1 = -load_t - a2
    b1 = -b2
    m0 = (np.einsum('bj,bsj->bs', n, np.cross(r1[:, None, :], load_t))
          + np.einsum('bj,bsj->bs', n, np.cross(delta[:, None, :], a2)))

    def frame(vector):
        """Return components along (t1, t2) of (b, 3) or (b, s, 3) vectors."""
        if vector.ndim == 2:
            return np.stack([np.sum(vector * t1, -1), np.sum(vector * t2, -1)], -1)
        return np.stack([np.einsum('bsj,bj->bs', vector, t1),
                         np.einsum('bsj,bj->bs', vector, t2)], -1)

    a1c, a2c, b1c, b2c = frame(a1), frame(a2), frame(b1), frame(b2)
    mu_ = mu[:, None]
    e1, e2 = e_n[:, 0], e_n[:, 1]
    soft1, soft2 = (e1 > 0.0)[:, None], (e2 > 0.0)[:, None]
    e1s, e2s = np.where(e1 > 0.0, e1, 1.0)[:, None], np.where(e2 > 0.0, e2, 1.0)[:, None]

    # Rows c f + d alpha <= r. alpha is the torsion of contact 1 about n; contact 2 carries
    # M_0 - alpha. Contact 1 rows: c = h12.b1 - mu g, d = h3 / e1, r = mu g shift - h12.a1.
    # Contact 2 rows: c = h12.b2 - mu g, d = -h3 / e2, r = -mu g shift - h12.a2 - h3 M_0 / e2.
    # A contact with e = 0 carries no torsion: its rows become alpha <= . and -alpha <= .
    def rows(hh, gg, bc, ac, e_safe, soft, sign, torsion):
        c = bc @ hh[:, :2].T - mu_ * gg[None, :]                          # (b, k)
        dd = sign * hh[None, :, 2] / e_safe                               # (b, k)
        r = (sign * mu_[:, :, None] * gg[None, None, :] * shift[..., None]
             - ac @ hh[:, :2].T)                                          # (b, s, k)
        if torsion:
            r = r - hh[None, None, :, 2] * m0[..., None] / e_safe[..., None]
        one = np.sign(dd)
        c = np.where(soft, c, 0.0)
        dd = np.where(soft, dd, one)
        bound = (m0[..., None] if torsion else np.zeros_like(m0)[..., None]) * one[:, None, :]
        r = np.where(soft[..., None], r, bound)
        return c, dd, r

    c1u, d1u, r1u = rows(h_up, g_up, b1c, a1c, e1s, soft1, 1.0, False)
    c1d, d1d, r1d = rows(h_down, g_down, b1c, a1c, e1s, soft1, 1.0, False)
    c2u, d2u, r2u = rows(h_up, g_up, b2c, a2c, e2s, soft2, -1.0, True)
    c2d, d2d, r2d = rows(h_down, g_down, b2c, a2c, e2s, soft2, -1.0, True)
    # Rows free of alpha: f >= 0, f_1, f_2 >= 0, each tangential force inside the friction
    # polygon (the projection of Q, redundant for a soft contact, the limit for e = 0).
    phi = 2.0 * math.pi * (np.arange(n_edges) + 0.5) / n_edges
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    gp = math.cos(math.pi / n_edges)
    cz = np.concatenate([np.full((len(points), 3), -1.0), b1c @ u.T - mu_ * gp,
                         b2c @ u.T - mu_ * gp], axis=-1)
    rz = np.concatenate([np.zeros_like(shift)[..., None], shift[..., None], -shift[..., None],
                         mu_[:, :, None] * gp * shift[..., None] - a1c @ u.T,
                         -mu_[:, :, None] * gp * shift[..., None] - a2c @ u.T], axis=-1)
    cz = np.broadcast_to(cz[:, None, :], rz.shape)
    # Fourier-Motzkin: an upper bound of alpha (d > 0: contact 1 up facets, contact 2 down
    # facets) and a lower one (d < 0) give (c_p (-d_q) + c_q d_p) f <= r_p (-d_q) + r_q d_p.
    # Pairs within one contact only say that its tangential force lies in the projection of
    # f_i mu Q, the friction polygon, already among the alpha-free rows: only the cross pairs
    # (contact 1 up with contact 2 up, contact 1 down with contact 2 down) are formed.
    b_, s_ = rz.shape[:2]
    cs, rs, zs = [cz], [rz], [np.abs(cz) <= _ZERO_RELATIVE * (np.abs(cz) + mu_[:, :, None])]
    r_ref = np.max(np.abs(rz), axis=-1)
    for cp, dp, rp, cn, dn, rn in ((c1u, d1u, r1u, c2u, d2u, r2u),
                                   (c2d, d2d, r2d, c1d, d1d, r1d)):
        pair_c = cp[:, :, None] * (-dn[:, None, :]) + cn[:, None, :] * dp[:, :, None]
        scale = np.abs(cp[:, :, None] * dn[:, None, :]) + np.abs(cn[:, None, :] * dp[:, :, None])
        pair_r = (rp[:, :, :, None] * (-dn[:, None, None, :])
                  + rn[:, :, None, :] * dp[:, None, :, None]).reshape(b_, s_, -1)
        r_ref = np.maximum(r_ref, np.max(np.abs(rp), axis=-1) * np.max(np.abs(dn), axis=-1)
                           [:, None] + np.max(np.abs(rn), axis=-1)
                           * np.max(np.abs(dp), axis=-1)[:, None])
        cs.append(np.broadcast_to(pair_c.reshape(b_, 1, -1), pair_r.shape))
        rs.append(pair_r)
        zs.append(np.broadcast_to((np.abs(pair_c) <= _ZERO_RELATIVE * scale).reshape(b_, 1, -1),
                                  pair_r.shape))
    all_c = np.concatenate(cs, axis=-1)
    all_r = np.concatenate(rs, axis=-1)
    zero = np.concatenate(zs, axis=-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = all_r / np.where(zero, 1.0, all_c)
    lower = np.max(np.where(~zero & (all_c < 0.0), ratio, -np.inf), axis=-1)
    upper = np.min(np.where(~zero & (all_c > 0.0), ratio, np.inf), axis=-1)
    # A row 0 f <= R needs R >= 0 (up to rounding, relative to the problem's largest term).
    violated = np.any(zero & (all_r < -_VIOLATION_RELATIVE * r_ref[..., None]), axis=-1)
    lower = np.maximum(lower, 0.0)
    empty = (violated | bad_axial
             | (lower > upper + _INTERVAL_RELATIVE * np.maximum(np.abs(upper), 1e-300)))
    f_min = np.where(empty, np.inf, lower)
    f_max = np.where(empty, np.inf, np.maximum(upper, lower))
    return f_min, f_max


# ------------------------------------------------------------------------------ reference LP


def _lp_one(points, normals, t1, t2, e_n, mu, weight, com, direction, n_edges, coupled):
    """Return (f_min, f_max) of one grasp and direction by linprog over the generators."""
    vertices, _, _ = friction_polytope(n_edges)
    nv = len(vertices)
    length = max(np.linalg.norm(points - com, axis=1).max(),
                 np.linalg.norm(points[1] - points[0]), 1e-12)
    columns = []
    for i in range(2):
        force = (normals[i][None, :] + mu * (vertices[:, :1] * t1[i] + vertices[:, 1:2] * t2[i]))
        torque = (np.cross(points[i] - com, force)
                  + mu * e_n[i] * vertices[:, 2:3] * normals[i][None, :])
        columns.append(np.concatenate([force, torque / length], axis=1).T)        # (6, nv)
    scale = weight if weight > 0.0 else 1.0
    extra = 2 if coupled else 1
    a_eq = np.zeros((8, 2 * nv + extra))
    a_eq[:6, :nv] = columns[0]
    a_eq[:6, nv:2 * nv] = columns[1]
    a_eq[6, :nv] = 1.0
    a_eq[7, nv:2 * nv] = 1.0
    a_eq[6:8, 2 * nv] = -1.0
    if coupled:
        a_eq[6, 2 * nv + 1] = -1.0     # f_1 = f + shift
        a_eq[7, 2 * nv + 1] = 1.0      # f_2 = f - shift
    b_eq = np.zeros(8)
    b_eq[:3] = -weight * direction / scale
    bounds = [(0.0, None)] * (2 * nv + 1) + ([(None, None)] if coupled else [])
    cost = np.zeros(2 * nv + extra)
    cost[2 * nv] = 1.0
    low = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    if low.status == 2:
        return math.inf, math.inf
    if low.status != 0:
        raise RuntimeError(f'linprog failed: {low.message}')
    high = linprog(-cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    f_max = math.inf if high.status == 3 else -high.fun * scale
    return low.fun * scale, f_max


def _combine(f_min, f_max, max_force):
    """Apply max_force and reduce over directions: (force, binding, forces, max_forces)."""
    f_min = np.where(f_min > max_force, np.inf, f_min)
    f_max = np.where(np.isinf(f_min), np.inf, f_max)
    force = np.max(f_min, axis=-1)
    binding = np.argmax(f_min, axis=-1)
    # One force must hold every direction: the intervals must share a point.
    common = np.min(f_max, axis=-1)
    force = np.where(force > common * (1.0 + _INTERVAL_RELATIVE), np.inf, force)
    return force, binding, f_min, f_max


def min_grip_force_batch(points, normals, e_n, mu, weight, center_of_mass, gravity_dirs,
                         n_edges=DEFAULT_FRICTION_EDGES, max_force=math.inf, tangents=None,
                         coupled=False):
    """
    Return the minimum grip forces of b two-finger grasps (vectorised ``min_grip_force``).

    Grasps with opposed normals are solved together by the closed form (about 0.1 ms per grasp
    for 7 directions at 8 edges, 200 grasps in 20 ms); the others one direction at a time by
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
    gravity_dirs : (s, 3) float64
        Gravity directions (normalised here), shared by all grasps.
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
    f_min = np.empty((b, len(dirs)))
    f_max = np.empty((b, len(dirs)))
    opposed = np.linalg.norm(normals[:, 0] + normals[:, 1], axis=1) <= ANTIPARALLEL_TOLERANCE
    if np.any(opposed):
        axis = normals[opposed, 0] - normals[opposed, 1]
        axis /= np.linalg.norm(axis, axis=1)[:, None]
        t1, t2 = _frames(axis, None if tangents is None else tangents[opposed])
        f_min[opposed], f_max[opposed] = _closed_form(
            points[opposed], axis, t1, t2, e_n[opposed], mu[opposed], weight[opposed],
            com[opposed], dirs, n_edges, coupled)
    for i in np.flatnonzero(~opposed):
        t1, t2 = _frames(normals[i], None if tangents is None else tangents[i])
        for k, direction in enumerate(dirs):
            f_min[i, k], f_max[i, k] = _lp_one(points[i], normals[i], t1, t2, e_n[i],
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
        t1, t2 = _frames(nrm[0], None if tan is None else tan[0])
        f_min = np.empty((1, len(dirs)))
        f_max = np.empty((1, len(dirs)))
        for k, direction in enumerate(dirs):
            f_min[0, k], f_max[0, k] = _lp_one(pts[0], nrm[0], t1, t2, e_b[0], float(mu_b[0]),
                                               float(w_b[0]), com[0], direction, n_edges,
                                               coupled)
        used = 'lp'
    else:
        axis = (nrm[:, 0] - nrm[:, 1]) / np.linalg.norm(nrm[:, 0] - nrm[:, 1], axis=1)[:, None]
        t1, t2 = _frames(axis, tan)
        f_min, f_max = _closed_form(pts, axis, t1, t2, e_b, mu_b, w_b, com, dirs, n_edges,
                                    coupled)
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
