"""
Contact patches of a soft planar pad pressed into an object, with Winkler stress.

A pad is a rectangle that is brought into contact with the object along its normal until it
first touches the surface, then pressed ``indentation`` further. The pad is a Winkler elastic
foundation: the local pressure is ``stiffness * penetration`` (``stiffness`` in Pa/m), where the
penetration of a point of the pad is how far the undeformed object surface lies beyond the
pressed pad plane there. The patch is the part of the pad with positive penetration.

The quantities of a patch (Sec. VI of Uto et al.; ``docs/design.md``):

- ``area`` of the patch, ``normal_force`` = integral of the pressure,
- the pressure ``centroid`` and ``max_pressure``,
- the torsional eccentricity ``e_n`` = integral(r p) / integral(p) with r the distance from the
  pressure centroid: the ratio of the largest frictional torque about the pad normal to the
  largest tangential friction force (Eq. 13-14), so that the friction ellipsoid of Eq. 12 reads
  ``f_t^2 + tau_n^2 / e_n^2 <= mu^2 p^2``,
- ``e_n_ciocarlie`` = 8/15 sqrt(area / pi): Ciocarlie et al.'s value, which knows only the area
  (for an ellipse with semi-axes a, b it is 8/15 sqrt(a b)).

Two ways to get a patch, both kept:

- ``analytic_patch``: from the principal curvatures of the fitted quadric at the contact point.
  The surface is its second-order Taylor expansion there, so the penetration is
  ``d (1 - u^2/a^2 - v^2/b^2)`` with ``a = sqrt(2 R1 d)``, ``b = sqrt(2 R2 d)``: an ellipse
  (Eq. 15-17), a strip across a cylinder's axis (Eq. 18-19, with the corrected Eq. 19 of
  ``NOTES.md``) or the whole pad on a plane (uniform pressure). When the ideal patch sticks out of
  the finite pad (or out of the covered part of a cylinder), the closed forms do not hold and the
  clipped patch is integrated numerically (polar coordinates, closed-form radial integrals,
  Gauss-Legendre in the angle between the kinks of the boundary; accurate to about 1e-10).
- ``MeshContact`` / ``mesh_patch``: from the actual mesh, by casting rays along the pad normal
  from a grid on the pad and integrating the sampled penetration (sub-cell accurate area and force
  at the patch boundary). This covers any shape, clipping and imperfect quadric fits.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.meshes import validated_mesh_arrays
import scipy.special
import trimesh

__all__ = [
    'ContactPatch', 'MeshContact', 'analytic_patch', 'e_n_ciocarlie', 'e_n_ellipse_approx',
    'e_n_ellipse_exact', 'e_n_rectangle', 'e_n_rectangle_uniform', 'mesh_patch',
    'e_n_ciocarlie_from_area', 'DEFAULT_MESH_RESOLUTION', 'DEFAULT_SEARCH_DISTANCE',
    'MAX_MESH_CELLS',
]

#: Default number of pad cells (along the pad width, along the pad length) of ``mesh_patch``.
DEFAULT_MESH_RESOLUTION = (24, 24)
#: Most cells per pad of ``mesh_patch`` (one ray each): 1024 x 1024.
MAX_MESH_CELLS = 1 << 20
#: Default distance (m) behind and beyond the given pad plane searched for the surface.
DEFAULT_SEARCH_DISTANCE = 0.01

# Gauss-Legendre rule of the angular integration of clipped patches, per angular piece.
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(24)
# Sub-cells per side of the pad cells that the boundary of a mesh patch crosses.
_EDGE_SUBCELLS = 4
# Longest angular piece (rad) integrated with one Gauss-Legendre rule.
_MAX_PIECE = math.pi / 8.0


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


# ---------------------------------------------------------------------------------------------
# closed forms of e_n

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

    ``e_n = 8 / (15 pi) sqrt(4 (a - b)^2 + pi^2 a b)``, within 1.4 % of Eq. 16 (``NOTES.md``).

    Parameters
    ----------
    a, b : float or array_like float64, metres
        Semi-axes of the contact ellipse (any order), broadcast together, > 0.

    Returns
    -------
    float or ndarray float64, metres

    """
    a, b = _semi_axes(a, b, 'e_n_ellipse_approx')
    value = 8.0 / (15.0 * math.pi) * np.sqrt(4.0 * (a - b) ** 2 + math.pi ** 2 * a * b)
    return _scalar_or_array(value)


def e_n_rectangle(a, b):
    """
    Return e_n of a strip contact on a cylinder, the corrected Eq. 19 of ``NOTES.md``.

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


# ---------------------------------------------------------------------------------------------
# numerical integration of the Winkler stress over a clipped patch

def _angles_of(points, origin):
    """Return the polar angles in [0, 2 pi) of ``points (p, 2)`` seen from ``origin (2,)``."""
    if len(points) == 0:
        return np.zeros(0)
    rel = np.asarray(points) - origin
    keep = np.hypot(rel[:, 0], rel[:, 1]) > 0.0
    return np.mod(np.arctan2(rel[keep, 1], rel[keep, 0]), 2.0 * math.pi)


def _boundary_kinks(quad, normals, offsets):
    """
    Return the points where the boundary of the clipped patch may have a kink.

    These are the pairwise intersections of the clipping lines ``normals @ w = offsets`` and the
    intersections of every clipping line with the conic ``w^T quad w = 1``. Extra points are
    harmless (they only split the angular integration).
    """
    points = []
    n = len(normals)
    for i in range(n):
        for j in range(i + 1, n):
            mat = np.array([normals[i], normals[j]])
            det = np.linalg.det(mat)
            if abs(det) > 1e-12:
                points.append(np.linalg.solve(mat, [offsets[i], offsets[j]]))
    for i in range(n):
        base = offsets[i] * normals[i]
        tangent = np.array([-normals[i][1], normals[i][0]])
        qa = tangent @ quad @ tangent
        qb = 2.0 * (base @ quad @ tangent)
        qc = base @ quad @ base - 1.0
        if abs(qa) > 1e-300:
            disc = qb * qb - 4.0 * qa * qc
            if disc >= 0.0:
                root = math.sqrt(disc)
                for s in ((-qb + root) / (2.0 * qa), (-qb - root) / (2.0 * qa)):
                    points.append(base + s * tangent)
        elif abs(qb) > 1e-300:
            points.append(base - qc / qb * tangent)
    return np.array(points).reshape(-1, 2)


def _angular_rule(angles):
    """Return Gauss-Legendre nodes and weights over [0, 2 pi) split at ``angles``."""
    cuts = np.unique(np.concatenate([[0.0, 2.0 * math.pi], np.asarray(angles, dtype=float)]))
    lo = cuts[:-1]
    span = np.diff(cuts)
    keep = span > 1e-14
    lo, span = lo[keep], span[keep]
    pieces = np.ceil(span / _MAX_PIECE).astype(int)
    owner = np.repeat(np.arange(len(lo)), pieces)
    index = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    width = (span / pieces)[owner]
    start = lo[owner] + index * width
    half = 0.5 * width
    nodes = (start + half)[:, None] + half[:, None] * _GAUSS_NODES[None, :]
    weights = half[:, None] * _GAUSS_WEIGHTS[None, :]
    return nodes.ravel(), weights.ravel()


def _radial_extent(quad, normals, offsets, origin, directions):
    """
    Return how far the patch reaches from ``origin`` along each unit direction.

    Returns ``(reach (q,), alpha, beta (q,), gamma (q,))`` where the normalised penetration along
    the ray ``origin + rho u`` is ``alpha - 2 beta rho - gamma rho^2``.
    """
    alpha = 1.0 - origin @ quad @ origin
    beta = directions @ (quad @ origin)
    gamma = np.einsum('qi,ij,qj->q', directions, quad, directions)
    with np.errstate(divide='ignore', invalid='ignore'):
        denom = beta + np.sqrt(np.maximum(beta * beta + alpha * gamma, 0.0))
        reach_conic = np.where(denom > 0.0, alpha / denom, np.inf)
        along = directions @ normals.T
        room = offsets - normals @ origin
        reach_lines = np.where(along > 0.0, room[None, :] / along, np.inf)
    reach = np.minimum(reach_conic, reach_lines.min(axis=1))
    return reach, alpha, beta, gamma


def _clipped_moments(quad, normals, offsets):
    """
    Integrate the normalised Winkler stress ``1 - w^T quad w`` over the clipped patch.

    The patch is ``{w : w^T quad w < 1, normals @ w <= offsets}`` in pad-plane coordinates with
    the first-touch point at the origin (``offsets > 0``). ``quad (2, 2)`` is positive
    semi-definite. The integrals are taken in polar coordinates: the radial ones in closed form,
    the angular one by Gauss-Legendre between the angles of the boundary's kinks.

    Returns
    -------
    area : float, m^2
    load : float, m^2
        Integral of the normalised stress (the normal force divided by stiffness * depth).
    centroid : (2,) float64, m
        Stress centroid.
    torsion : float, m^3
        Integral of the normalised stress times the distance from the centroid.

    """
    kinks = _boundary_kinks(quad, normals, offsets)
    origin = np.zeros(2)
    theta, weight = _angular_rule(_angles_of(kinks, origin))
    dirs = np.column_stack([np.cos(theta), np.sin(theta)])
    reach, _, _, gamma = _radial_extent(quad, normals, offsets, origin, dirs)
    if not np.all(np.isfinite(reach)):
        raise ParameterError('contact patch is unbounded: the clipping region must be bounded')
    area = float(weight @ (reach ** 2 / 2.0))
    load = float(weight @ (reach ** 2 / 2.0 - gamma * reach ** 4 / 4.0))
    first = (weight * (reach ** 3 / 3.0 - gamma * reach ** 5 / 5.0)) @ dirs
    centroid = first / load
    # Second pass about the centroid (inside the convex patch), for the torsional moment.
    theta, weight = _angular_rule(_angles_of(kinks, centroid))
    dirs = np.column_stack([np.cos(theta), np.sin(theta)])
    reach, alpha, beta, gamma = _radial_extent(quad, normals, offsets, centroid, dirs)
    torsion = float(weight @ (alpha * reach ** 3 / 3.0 - beta * reach ** 4 / 2.0
                              - gamma * reach ** 5 / 5.0))
    return area, load, centroid, torsion


# ---------------------------------------------------------------------------------------------
# analytic patch

def _vector3(value, name):
    """Return ``value`` as a finite (3,) float64 array."""
    vec = np.asarray(value, dtype=np.float64)
    if vec.shape != (3,):
        raise ParameterError(f'{name} must have shape (3,), got {vec.shape}')
    if not np.all(np.isfinite(vec)):
        raise ParameterError(f'{name} must be finite, got {vec!r}')
    return vec


def _unit3(value, name):
    """Return ``value`` as a unit (3,) float64 array."""
    vec = _vector3(value, name)
    norm = np.linalg.norm(vec)
    if norm < tolerances.ZERO_VECTOR_NORM:
        raise ParameterError(f'{name} must be a non-zero vector, got {vec!r}')
    return vec / norm


def _positive(value, name):
    """Return ``value`` as a finite float > 0."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(f'{name} must be finite and > 0, got {value!r}')
    return value


def _pad_axes(normal, pad_x):
    """Return the pad's in-plane unit axes (width, length) for pad normal ``normal``."""
    e1 = pad_x - (pad_x @ normal) * normal
    norm = np.linalg.norm(e1)
    if norm < tolerances.PAD_AXIS_PARALLEL:
        raise ParameterError('pad_x must not be parallel to the pad normal')
    e1 = e1 / norm
    e2 = np.cross(e1, normal)
    return e1, e2


def _pad_size(pad_size):
    """Return ``(width, length)`` of the pad, checked."""
    size = np.asarray(pad_size, dtype=np.float64)
    if size.shape != (2,) or not np.all(np.isfinite(size)) or np.any(size <= 0.0):
        raise ParameterError(
            f'pad_size must be (width, length) > 0 m, got {pad_size!r}')
    return float(size[0]), float(size[1])


def analytic_patch(k1, k2, d1, d2, point, normal, pad_center, pad_x, pad_size, indentation,
                   stiffness, d2_limits=None):
    """
    Return the contact patch of a pad pressed into a quadric, from the curvatures at the contact.

    The pad plane is the tangent plane at ``point`` (the first touch), pressed ``indentation``
    into the surface. Near the point the surface is its second-order expansion, so the
    penetration at in-plane offset ``w`` is ``d (1 - w^T Q w)``, ``Q = sum k_i/(2d) d_i d_i^T``:

    - ``k2 > 0``: an ellipse with semi-axes ``sqrt(2 d / k1)`` along ``d1`` and ``sqrt(2 d / k2)``
      along ``d2``; e_n by Eq. 16 (``e_n_ellipse_exact``).
    - ``k2 = 0 < k1`` (cylinder, axis ``d2``): a strip of half-width ``a_c = sqrt(2 R d)`` across
      the axis, bounded along the axis by the pad and by ``d2_limits``; e_n by the corrected
      Eq. 19 (``e_n_rectangle``).
    - ``k1 = k2 = 0`` (plane): the whole pad (clipped by ``d2_limits``) at uniform pressure.

    A curvature counts as zero when its sag over the pad is below
    ``tolerances.CONTACT_FLAT_SAG_RELATIVE`` of the indentation. When the ideal patch does not
    fit in the pad (or in ``d2_limits``), or the pad is not aligned with a strip's axis, the stress
    is integrated numerically over the clipped patch (``shape = 'clipped'``).

    Parameters
    ----------
    k1, k2 : float, 1/m
        Principal curvatures at ``point``, ``k1 >= k2 >= 0`` (convex; positive where the surface
        bends away from the outward normal, as ``surfaces.principal_curvatures_at`` returns).
    d1, d2 : (3,) float64, unit
        Principal directions of ``k1`` and ``k2`` (projected onto the pad plane here).
    point : (3,) float64, metres
        First-touch point on the surface (where the pad plane is tangent).
    normal : (3,) float64, unit
        Pad normal, pointing into the object (the inward surface normal at ``point``).
    pad_center : (3,) float64, metres
        Centre of the pad face (projected onto the tangent plane here).
    pad_x : (3,) float64
        Direction of the pad's width (gripper x); the length runs along ``pad_x x normal``.
    pad_size : (2,) float64, metres
        ``(pad_width, pad_length)``.
    indentation : float, metres
        Depth the pad is pressed in beyond first touch, > 0.
    stiffness : float, Pa/m
        Winkler modulus of the pad, > 0.
    d2_limits : (2,) float64, metres, optional
        ``(lo, hi)``, ``lo < 0 < hi``: where the surface ends along ``d2``, measured from
        ``point`` (for a cylinder: the ends of the covered part of its axis). None: unbounded.

    Returns
    -------
    ContactPatch
        ``method = 'analytic'``.

    Raises
    ------
    ParameterError
        On non-finite or out-of-range values, concave or saddle curvature (use ``mesh_patch``),
        or a first-touch point outside the pad or outside ``d2_limits``.

    """
    depth = _positive(indentation, 'indentation')
    stiffness = _positive(stiffness, 'stiffness')
    width, length = _pad_size(pad_size)
    point = _vector3(point, 'point')
    pad_center = _vector3(pad_center, 'pad_center')
    normal = _unit3(normal, 'normal')
    e1, e2 = _pad_axes(normal, _unit3(pad_x, 'pad_x'))
    try:
        k1 = float(k1)
        k2 = float(k2)
    except (TypeError, ValueError):
        raise ParameterError(f'k1, k2 must be numbers, got {k1!r}, {k2!r}') from None
    if not (math.isfinite(k1) and math.isfinite(k2)):
        raise ParameterError(f'curvatures must be finite, got k1={k1!r}, k2={k2!r}')
    d1 = _unit3(d1, 'd1')
    d2 = _unit3(d2, 'd2')
    # d2_limits are measured along the caller's d2, whatever the order of the curvatures.
    limit_dir = np.array([d2 @ e1, d2 @ e2])
    if d2_limits is not None and np.linalg.norm(limit_dir) < tolerances.PAD_AXIS_PARALLEL:
        raise ParameterError('d2_limits given, but d2 is (nearly) parallel to the pad normal')
    if k1 < k2:
        k1, k2, d1, d2 = k2, k1, d2, d1
    half_diag = 0.5 * math.hypot(width, length)
    flat = 2.0 * tolerances.CONTACT_FLAT_SAG_RELATIVE * depth / half_diag ** 2
    if k2 < -flat:
        raise ParameterError(
            f'analytic_patch needs a convex or flat surface at the contact, got principal '
            f'curvatures k1={k1!r}, k2={k2!r} 1/m: use mesh_patch for concave or saddle surfaces')
    k1 = 0.0 if k1 <= flat else k1
    k2 = 0.0 if k2 <= flat else k2

    # Principal directions in pad-plane coordinates (width, length), orthonormal. On a plane
    # they are arbitrary: take the pad's own axes.
    if k1 == 0.0:
        u1 = np.array([1.0, 0.0])
    else:
        u1 = np.array([d1 @ e1, d1 @ e2])
        if np.linalg.norm(u1) < tolerances.PAD_AXIS_PARALLEL:
            u1 = np.array([d2 @ e2, -(d2 @ e1)])
        u1 = u1 / np.linalg.norm(u1)
    u2 = np.array([-u1[1], u1[0]])
    quad = (k1 / (2.0 * depth)) * np.outer(u1, u1) + (k2 / (2.0 * depth)) * np.outer(u2, u2)

    # Clipping half-planes n . w <= h, w the in-plane offset from the first-touch point.
    offset = np.array([(pad_center - point) @ e1, (pad_center - point) @ e2])
    normals = [np.array([1.0, 0.0]), np.array([-1.0, 0.0]),
               np.array([0.0, 1.0]), np.array([0.0, -1.0])]
    offsets = [offset[0] + width / 2.0, width / 2.0 - offset[0],
               offset[1] + length / 2.0, length / 2.0 - offset[1]]
    if d2_limits is not None:
        lims = np.asarray(d2_limits, dtype=np.float64)
        if lims.shape != (2,) or not np.all(~np.isnan(lims)) or not lims[0] < lims[1]:
            raise ParameterError(f'd2_limits must be (lo, hi) with lo < hi, got {d2_limits!r}')
        # Limits along d2 as it lies in the pad plane (scaled if d2 is tilted against it).
        along = limit_dir / np.linalg.norm(limit_dir)
        stretch = np.linalg.norm(limit_dir)
        for sign, lim in ((1.0, lims[1]), (-1.0, -lims[0])):
            if np.isfinite(lim):
                normals.append(sign * along)
                offsets.append(float(lim) * stretch)
    normals = np.array(normals)
    offsets = np.array(offsets)
    if np.any(offsets <= 0.0):
        raise ParameterError(
            f'the first-touch point {point.tolist()} lies outside the pad (in-plane offset of '
            f'the pad centre {offset.tolist()} m, pad {width} x {length} m) or outside d2_limits')

    p_max = stiffness * depth
    closed = _closed_form(k1, k2, depth, u1, u2, normals, offsets)
    if closed is not None:
        shape, area, load, centroid2, e_n = closed
    else:
        area, load, centroid2, torsion = _clipped_moments(quad, normals, offsets)
        shape = 'clipped'
        e_n = torsion / load
    centroid = point + centroid2[0] * e1 + centroid2[1] * e2
    return ContactPatch(
        area=float(area), normal_force=float(p_max * load), e_n=float(e_n),
        e_n_ciocarlie=float(e_n_ciocarlie_from_area(area)), centroid=centroid, normal=normal,
        max_pressure=float(p_max), method='analytic', shape=shape, in_contact=True)


def _closed_form(k1, k2, depth, u1, u2, normals, offsets):
    """
    Return ``(shape, area, load, centroid (2,), e_n)`` when a closed form holds, else None.

    ``load`` is the normal force divided by stiffness * depth.
    """
    if k2 > 0.0:
        a = math.sqrt(2.0 * depth / k1)
        b = math.sqrt(2.0 * depth / k2)
        support = np.sqrt((a * (normals @ u1)) ** 2 + (b * (normals @ u2)) ** 2)
        if np.all(support <= offsets):
            area = math.pi * a * b
            return 'ellipse', area, area / 2.0, np.zeros(2), e_n_ellipse_exact(a, b)
        return None
    # Strip or plane: closed forms need every clipping line along u1 or u2.
    along1 = normals @ u1
    along2 = normals @ u2
    tol = tolerances.CONTACT_ALIGNED_COSINE
    aligned = (np.abs(np.abs(along1) - 1.0) < tol) | (np.abs(np.abs(along2) - 1.0) < tol)
    if not np.all(aligned):
        return None
    hi1 = offsets[along1 > 0.5].min()
    lo1 = -offsets[along1 < -0.5].min()
    hi2 = offsets[along2 > 0.5].min()
    lo2 = -offsets[along2 < -0.5].min()
    half2 = 0.5 * (hi2 - lo2)
    mid2 = 0.5 * (hi2 + lo2)
    if k1 > 0.0:
        a_c = math.sqrt(2.0 * depth / k1)
        if hi1 < a_c or -lo1 < a_c:
            return None
        area = 4.0 * a_c * half2
        load = 8.0 / 3.0 * a_c * half2
        return 'strip', area, load, mid2 * u2, e_n_rectangle(a_c, half2)
    half1 = 0.5 * (hi1 - lo1)
    mid1 = 0.5 * (hi1 + lo1)
    area = 4.0 * half1 * half2
    return ('plane', area, area, mid1 * u1 + mid2 * u2,
            e_n_rectangle_uniform(half1, half2))


# ---------------------------------------------------------------------------------------------
# numeric patch from the mesh

def _limited_slope(backward, forward):
    """
    Return the monotonised-central limited slope of two one-sided differences (NaN-aware).

    In smooth parts this is the central difference (second order); at a step (a surface edge)
    the smaller side wins, so the step is not smeared over the neighbouring cells. Where one side
    is missing (pad border, a ray that missed) the other side is used.
    """
    back_ok = np.isfinite(backward)
    fwd_ok = np.isfinite(forward)
    both = back_ok & fwd_ok
    with np.errstate(invalid='ignore'):
        same_sign = (np.sign(backward) == np.sign(forward)) & both
        central = 0.5 * (backward + forward)
        limited = np.sign(central) * np.minimum(
            np.abs(central), 2.0 * np.minimum(np.abs(backward), np.abs(forward)))
        limited = np.where(same_sign, limited, 0.0)
    slope = np.where(both, limited, np.where(back_ok, backward, np.where(fwd_ok, forward, 0.0)))
    return np.where(np.isfinite(slope), slope, 0.0)


def _one_sided_differences(field, axis):
    """Return the backward and forward differences (per cell, NaN past the border)."""
    diff = np.diff(field, axis=axis)
    pad = [(0, 0)] * field.ndim
    pad[axis] = (1, 0)
    backward = np.pad(diff, pad, constant_values=np.nan)
    pad[axis] = (0, 1)
    forward = np.pad(diff, pad, constant_values=np.nan)
    return backward, forward


def _cell_slopes(field, axis):
    """Return limited differences (per cell) of ``field (k, nx, nz)`` along ``axis``."""
    return _limited_slope(*_one_sided_differences(field, axis))


def _cell_curvatures(field, axis):
    """
    Return second differences (per cell) of ``field (k, nx, nz)`` along ``axis`` where smooth.

    Used only where both one-sided differences exist, have the same sign and differ by less
    than a factor of four (a smooth slope); zero elsewhere (pad border, misses, steps at
    surface edges, extrema).
    """
    backward, forward = _one_sided_differences(field, axis)
    with np.errstate(invalid='ignore'):
        small = np.minimum(np.abs(backward), np.abs(forward))
        large = np.maximum(np.abs(backward), np.abs(forward))
        smooth = (np.sign(backward) == np.sign(forward)) & (4.0 * small >= large)
        curvature = np.where(smooth, forward - backward, 0.0)
    return np.where(np.isfinite(curvature), curvature, 0.0)


def _box_positive_part(value, half_x, half_z):
    """
    Return the cell fraction where a linear field is positive, and the mean of its positive part.

    The field over a cell is ``value + X + Z`` with X, Z uniform on ``[-half_x, half_x]`` and
    ``[-half_z, half_z]`` (half the change across the cell along each side). Cells entirely
    above zero get (1, value), cells entirely below (0, 0); for the cells the zero line crosses
    the result is exact for a linear field: the mixed second difference of ``max(0, t)^2 / 2``
    and ``max(0, t)^3 / 6`` over the cell's corners.
    """
    value = np.asarray(value, dtype=np.float64)
    half_x = np.broadcast_to(half_x, value.shape)
    half_z = np.broadcast_to(half_z, value.shape)
    spread = half_x + half_z
    frac = (value - spread >= 0.0).astype(np.float64)
    mean = np.where(frac > 0.0, value, 0.0)
    cross = (value - spread < 0.0) & (value + spread > 0.0)
    if not np.any(cross):
        return frac, mean
    v = value[cross]
    scale = np.abs(v) + spread[cross]
    hx = np.maximum(half_x[cross], 1e-4 * scale)
    hz = np.maximum(half_z[cross], 1e-4 * scale)
    f2 = np.zeros_like(v)
    f3 = np.zeros_like(v)
    for sign, shift in ((1.0, hx + hz), (-1.0, hx - hz), (-1.0, hz - hx), (1.0, -hx - hz)):
        t = np.maximum(v + shift, 0.0)
        t2 = t * t
        f2 += sign * t2
        f3 += sign * (t2 * t)
    norm = 4.0 * hx * hz
    frac[cross] = np.clip(f2 / (2.0 * norm), 0.0, 1.0)
    mean[cross] = np.maximum(f3 / (6.0 * norm), 0.0)
    return frac, mean


def _curvature_correction(field, frac):
    """
    Return the second-order correction of the cell means of a fully penetrated field.

    The mean of a quadratic over a cell exceeds its centre value by (f_xx h_x^2 + f_zz h_z^2) / 24,
    i.e. a twenty-fourth of the second differences. Applied along an axis only where the cell and
    both neighbours along it are fully in contact, so steps at surface edges are left alone.
    """
    full = frac >= 1.0
    correction = np.zeros_like(frac)
    for axis in (frac.ndim - 2, frac.ndim - 1):
        lo = [slice(None)] * frac.ndim
        mid = [slice(None)] * frac.ndim
        hi = [slice(None)] * frac.ndim
        lo[axis] = slice(0, -2)
        mid[axis] = slice(1, -1)
        hi[axis] = slice(2, None)
        lo, mid, hi = tuple(lo), tuple(mid), tuple(hi)
        ok = full[lo] & full[mid] & full[hi]
        second = field[lo] - 2.0 * field[mid] + field[hi]
        correction[mid] += np.where(ok, second / 24.0, 0.0)
    return correction


def _refined_minima(gap):
    """
    Return the smallest gap of each pad, refined between samples.

    The first touch of a curved surface usually falls between sample centres, where the sampled
    minimum overestimates it by up to ``k h^2 / 4``. A quadratic through the 3 x 3 samples around
    the smallest one gives the minimum between them (kept within that sample's cell). At the pad
    border the gap is extrapolated linearly to the pad's edge (a pad tilted against the surface
    first touches with its edge). Next to a miss, or where the quadratic is not convex, the
    sampled minimum is used.

    Parameters
    ----------
    gap : (k, nx, nz) float64, metres
        Sampled gaps of ``k`` pads (inf: no surface).

    Returns
    -------
    (k,) float64, metres
        Refined smallest gap per pad (0.0 for a pad without any hit).

    """
    k, nx, nz = gap.shape
    flat = np.where(np.isfinite(gap), gap, np.inf)
    i, j = np.unravel_index(np.argmin(flat.reshape(k, -1), axis=1), (nx, nz))
    rows = np.arange(k)
    g0 = flat[rows, i, j]
    padded = np.pad(flat, ((0, 0), (1, 1), (1, 1)), constant_values=np.inf)
    offsets = np.arange(3)
    nb = padded[rows[:, None, None], i[:, None, None] + offsets[None, :, None],
                j[:, None, None] + offsets[None, None, :]]  # (k, 3, 3), centre nb[:, 1, 1]
    value = g0.copy()
    # Border samples: extrapolate half a cell outwards along each border axis.
    with np.errstate(invalid='ignore'):
        for at_border, inner in ((i == 0, nb[:, 2, 1]), (i == nx - 1, nb[:, 0, 1]),
                                 (j == 0, nb[:, 1, 2]), (j == nz - 1, nb[:, 1, 0])):
            rise = inner - g0
            value -= np.where(at_border & np.isfinite(rise) & (rise > 0.0), 0.5 * rise, 0.0)
    # Interior samples: the vertex of the quadratic through the 3 x 3 neighbourhood.
    interior = (i > 0) & (i < nx - 1) & (j > 0) & (j < nz - 1)
    interior &= np.all(np.isfinite(nb.reshape(k, -1)), axis=1)
    if np.any(interior):
        q = nb[interior]
        c = g0[interior]
        gx = 0.5 * (q[:, 2, 1] - q[:, 0, 1])
        gz = 0.5 * (q[:, 1, 2] - q[:, 1, 0])
        hxx = q[:, 2, 1] - 2.0 * c + q[:, 0, 1]
        hzz = q[:, 1, 2] - 2.0 * c + q[:, 1, 0]
        hxz = 0.25 * (q[:, 2, 2] - q[:, 2, 0] - q[:, 0, 2] + q[:, 0, 0])
        det = hxx * hzz - hxz * hxz
        convex = (hxx > 0.0) & (det > 0.0)
        safe = np.where(convex, det, 1.0)
        step_x = np.clip(-(hzz * gx - hxz * gz) / safe, -0.5, 0.5)
        step_z = np.clip(-(hxx * gz - hxz * gx) / safe, -0.5, 0.5)
        vertex = (c + gx * step_x + gz * step_z
                  + 0.5 * (hxx * step_x ** 2 + 2.0 * hxz * step_x * step_z + hzz * step_z ** 2))
        value[interior] = np.where(convex, np.minimum(c, vertex), c)
    return np.where(np.isfinite(value), value, 0.0)


def _no_contact(normal):
    """Return the patch of a pad that touches nothing."""
    nan3 = np.full(3, np.nan)
    return ContactPatch(area=0.0, normal_force=0.0, e_n=math.nan, e_n_ciocarlie=math.nan,
                        centroid=nan3, normal=normal, max_pressure=0.0, method='mesh',
                        shape='none', in_contact=False)


def _integrate_pads(gap, gx, gz, hx, hz, depth, stiffness, centers, normals, e1, e2):
    """
    Integrate sampled gaps of ``k`` pads into contact patches.

    Parameters
    ----------
    gap : (k, nx, nz) float64, metres
        Gap from the given pad plane to the surface at each cell centre (inf: no surface).
    gx, gz : (nx, nz) float64, metres
        Cell-centre coordinates along the pad's width and length axes.
    hx, hz : float, metres
        Cell sizes.
    depth, stiffness : float
        Indentation (m) and Winkler modulus (Pa/m).
    centers, normals, e1, e2 : (k, 3) float64
        Pad centres (m), normals (unit, into the object) and in-plane axes (unit).

    Returns
    -------
    list of ContactPatch

    """
    k = len(gap)
    hit = np.isfinite(gap)
    touch = _refined_minima(gap)
    field = np.where(hit, depth - (gap - touch[:, None, None]), np.nan)
    slope_x = _cell_slopes(field, 1)
    slope_z = _cell_slopes(field, 2)
    value = np.where(hit, field, -1.0)
    frac, mean = _box_positive_part(value, 0.5 * np.abs(slope_x), 0.5 * np.abs(slope_z))
    frac = np.where(hit, frac, 0.0)
    mean = np.where(hit, mean, 0.0)
    mean = mean + _curvature_correction(field, frac)
    cell = hx * hz
    # Cells the patch boundary crosses: split into sub-cells of the field's quadratic model
    # (slope plus smooth second differences), so that their area and load follow the curved
    # boundary and their load sits where the penetration is, not at the cell centre.
    edge = hit & (frac > 0.0) & (frac < 1.0)
    inner = ~edge & (mean > 0.0)
    sub = (np.arange(_EDGE_SUBCELLS) + 0.5) / _EDGE_SUBCELLS - 0.5
    ox, oz = (o.ravel() for o in np.meshgrid(sub, sub, indexing='ij'))
    pad_of = np.broadcast_to(np.arange(k)[:, None, None], gap.shape)
    gxk = np.broadcast_to(gx, gap.shape)
    gzk = np.broadcast_to(gz, gap.shape)
    sx_e = slope_x[edge][:, None]
    sz_e = slope_z[edge][:, None]
    cxx = _cell_curvatures(field, 1)[edge][:, None]
    czz = _cell_curvatures(field, 2)[edge][:, None]
    f_sub = (value[edge][:, None] + sx_e * ox[None] + sz_e * oz[None]
             + 0.5 * (cxx * ox[None] ** 2 + czz * oz[None] ** 2))
    frac_sub, m_sub = _box_positive_part(
        f_sub, 0.5 * np.abs(sx_e + cxx * ox[None]) / _EDGE_SUBCELLS,
        0.5 * np.abs(sz_e + czz * oz[None]) / _EDGE_SUBCELLS)
    n_sub = len(ox)
    frac[edge] = frac_sub.mean(axis=1)
    area = frac.reshape(k, -1).sum(axis=1) * cell
    load = np.concatenate([mean[inner], (m_sub / n_sub).ravel()]) * cell
    px = np.concatenate([gxk[inner], (gxk[edge][:, None] + hx * ox[None]).ravel()])
    pz = np.concatenate([gzk[inner], (gzk[edge][:, None] + hz * oz[None]).ravel()])
    owner = np.concatenate([pad_of[inner], np.repeat(pad_of[edge], n_sub)])
    total = np.bincount(owner, load, minlength=k)
    with np.errstate(invalid='ignore', divide='ignore'):
        cx = np.bincount(owner, load * px, minlength=k) / total
        cz = np.bincount(owner, load * pz, minlength=k) / total
    torsion = np.bincount(owner, load * np.hypot(px - cx[owner], pz - cz[owner]), minlength=k)
    result = []
    for i in range(k):
        if not (np.any(hit[i]) and total[i] > 0.0 and area[i] > 0.0):
            result.append(_no_contact(normals[i]))
            continue
        centroid = centers[i] + touch[i] * normals[i] + cx[i] * e1[i] + cz[i] * e2[i]
        result.append(ContactPatch(
            area=float(area[i]), normal_force=float(total[i] * stiffness),
            e_n=float(torsion[i] / total[i]),
            e_n_ciocarlie=float(8.0 / 15.0 * math.sqrt(area[i] / math.pi)), centroid=centroid,
            normal=normals[i].copy(), max_pressure=float(stiffness * depth), method='mesh',
            shape='mesh', in_contact=True))
    return result


class MeshContact:
    """
    Mesh-based contact patches: the ray intersector of one mesh, built once, queried in batches.

    Each pad is sampled at the centres of a grid of ``resolution`` cells. Rays start
    ``search_distance`` behind the given pad plane and run along the pad normal; the first hit
    gives the gap between the pad plane and the surface at each sample (surfaces are two-sided,
    so open meshes work). The pad is advanced until the smallest gap closes (first touch), then
    pressed ``indentation`` further: penetration = max(0, indentation - (gap - smallest gap)).
    The smallest gap is refined between samples (quadratic through the 3 x 3 samples around the
    smallest one; linear extrapolation to the pad's edge at its border). Per cell, area and
    force are integrated exactly for the penetration field's linear model (monotonised-central
    slopes, so steps at surface edges stay sharp), with a second-difference correction inside
    the patch; cells the patch boundary crosses are split into 4 x 4 sub-cells of the field's
    quadratic model for area, load, centroid and torsional moment.

    Accuracy (tests): spheres of radius 10-80 mm meshed with 81920 faces, 2 mm indentation,
    24 x 24 cells: area, force and e_n within 1 % of the exact spherical-cap integrals (within
    0.3 % from radius 20 mm up); a linear penetration field (a plane, also inclined to the pad)
    is integrated exactly.

    Uses embree (``embreex``) when available, else trimesh's pure-python intersector (a few
    hundred times slower).
    """

    def __init__(self, vertices, faces, use_embree=True):
        """
        Build the ray intersector of a triangle mesh.

        Parameters
        ----------
        vertices : (n, 3) float64, metres
            Mesh vertices.
        faces : (m, 3) integer
            Triangles, indices into ``vertices``.
        use_embree : bool
            Use embree when the ``embreex`` wheel is installed (False: always trimesh's own,
            much slower, intersector; ``backend`` tells which one is in use).

        Raises
        ------
        MeshError
            Empty mesh, wrong shapes, non-finite coordinates or indices out of range.

        """
        if np.asarray(faces).dtype.kind not in 'iu':
            raise MeshError(
                f'faces must be integer vertex indices, got dtype {np.asarray(faces).dtype}; '
                f'pass the faces of a cleaned mesh (int64)')
        vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
        self.mesh = trimesh.Trimesh(vertices=vertices, faces=faces,
                                    process=False, validate=False)
        normals = self.mesh.face_normals
        self._plane_points = self.mesh.triangles[:, 0, :]
        self._plane_normals = normals
        self._intersector = None
        if use_embree:
            try:
                from trimesh.ray import ray_pyembree
                self._intersector = ray_pyembree.RayMeshIntersector(self.mesh)
                self.backend = 'embree'
            except (ImportError, AttributeError):  # pragma: no cover - no embreex wheel
                self._intersector = None
        if self._intersector is None:
            from trimesh.ray import ray_triangle
            self._intersector = ray_triangle.RayMeshIntersector(self.mesh)
            self.backend = 'trimesh'

    @classmethod
    def from_mesh(cls, mesh):
        """Build from any object with ``vertices`` and ``faces`` (trimesh, ``CleanMesh``)."""
        return cls(mesh.vertices, mesh.faces)

    @property
    def intersector(self):
        """Return the trimesh ray caster of the mesh (shared with ``collision.ObjectGeometry``)."""
        return self._intersector

    def ray_distances(self, origins, directions):
        """
        Return the distance to the first surface hit along each ray (inf on a miss).

        Parameters
        ----------
        origins : (r, 3) float64, metres
            Ray origins.
        directions : (r, 3) float64, unit
            Ray directions.

        Returns
        -------
        (r,) float64, metres

        """
        origins = np.ascontiguousarray(origins, dtype=np.float64)
        directions = np.ascontiguousarray(directions, dtype=np.float64)
        tri = np.asarray(self._intersector.intersects_first(origins, directions))
        dist = np.full(len(origins), np.inf)
        hit = tri >= 0
        if np.any(hit):
            n = self._plane_normals[tri[hit]]
            along = np.einsum('ij,ij->i', directions[hit], n)
            to_plane = np.einsum('ij,ij->i', self._plane_points[tri[hit]] - origins[hit], n)
            with np.errstate(divide='ignore', invalid='ignore'):
                t = to_plane / along
            dist[hit] = np.where(np.isfinite(t) & (t >= 0.0), t, np.inf)
        return dist

    def patches(self, pad_centers, pad_normals, pad_xs, pad_size, indentation, stiffness,
                resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE):
        """
        Return the contact patches of several pads, all rays cast in one batch.

        Parameters
        ----------
        pad_centers : (k, 3) float64, metres
            Centre of each pad face, near first touch (within ``search_distance``).
        pad_normals : (k, 3) float64, unit
            Pad normals, pointing into the object.
        pad_xs : (k, 3) float64
            Width direction of each pad (gripper x); the length runs along ``x cross normal``.
        pad_size : (2,) float64, metres
            ``(pad_width, pad_length)``, shared by all pads.
        indentation : float, metres
            Depth pressed in beyond first touch, > 0.
        stiffness : float, Pa/m
            Winkler modulus, > 0.
        resolution : (2,) int
            Cells along the pad width and length, each >= 2.
        search_distance : float, metres
            Rays start this far behind the pad plane (which must be outside the object there)
            and surfaces more than this far beyond it are not in contact; > ``indentation``.
            Keep it below the finger thickness: then anything the rays meet behind the pad
            plane lies inside the finger, a collision the posture checks reject anyway.

        Returns
        -------
        list of ContactPatch
            ``method = 'mesh'``; a pad touching nothing has ``in_contact = False``, zero area and
            force, NaN e_n and centroid.

        """
        centers = np.asarray(pad_centers, dtype=np.float64)
        normals = np.asarray(pad_normals, dtype=np.float64)
        xs = np.asarray(pad_xs, dtype=np.float64)
        if centers.ndim != 2 or centers.shape[1] != 3:
            raise ParameterError(f'pad_centers must have shape (k, 3), got {centers.shape}')
        if normals.shape != centers.shape or xs.shape != centers.shape:
            raise ParameterError(
                f'pad_normals and pad_xs must have the shape of pad_centers {centers.shape}, '
                f'got {normals.shape} and {xs.shape}')
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(normals))
                and np.all(np.isfinite(xs))):
            raise ParameterError('pad centres, normals and x axes must be finite')
        width, length = _pad_size(pad_size)
        depth = _positive(indentation, 'indentation')
        stiffness = _positive(stiffness, 'stiffness')
        search = _positive(search_distance, 'search_distance')
        if search <= depth:
            raise ParameterError(
                f'search_distance ({search} m) must exceed the indentation ({depth} m)')
        res = np.asarray(resolution)
        if res.shape != (2,) or not np.issubdtype(res.dtype, np.integer) or np.any(res < 2):
            raise ParameterError(f'resolution must be two integers >= 2, got {resolution!r}')
        nx, nz = int(res[0]), int(res[1])
        if nx * nz > MAX_MESH_CELLS:
            raise ParameterError(
                f'resolution {nx} x {nz} has more than MAX_MESH_CELLS = {MAX_MESH_CELLS} cells '
                f'per pad; use fewer (the default is {DEFAULT_MESH_RESOLUTION})')
        k = len(centers)
        if k == 0:
            return []
        norms = np.linalg.norm(normals, axis=1)
        if np.any(norms < tolerances.ZERO_VECTOR_NORM):
            raise ParameterError('pad normals must be non-zero')
        normals = normals / norms[:, None]
        e1 = xs - np.einsum('ij,ij->i', xs, normals)[:, None] * normals
        e1_norm = np.linalg.norm(e1, axis=1)
        x_len = np.maximum(np.linalg.norm(xs, axis=1), 1e-300)
        if np.any(e1_norm < tolerances.PAD_AXIS_PARALLEL * x_len) or np.any(e1_norm == 0.0):
            raise ParameterError(
                'pad_xs must not be parallel to the pad normals: give each pad its width '
                'direction (gripper x), orthogonal to its normal')
        e1 = e1 / e1_norm[:, None]
        e2 = np.cross(e1, normals)

        hx = width / nx
        hz = length / nz
        sx = (np.arange(nx) + 0.5) * hx - width / 2.0
        sz = (np.arange(nz) + 0.5) * hz - length / 2.0
        gx, gz = np.meshgrid(sx, sz, indexing='ij')
        plane_pts = (centers[:, None, None, :] + gx[None, :, :, None] * e1[:, None, None, :]
                     + gz[None, :, :, None] * e2[:, None, None, :])
        origins = plane_pts - search * normals[:, None, None, :]
        dirs = np.broadcast_to(normals[:, None, None, :], origins.shape)
        dist = self.ray_distances(origins.reshape(-1, 3), dirs.reshape(-1, 3))
        gap = dist.reshape(k, nx, nz) - search
        gap[gap > search] = np.inf

        return _integrate_pads(gap, gx, gz, hx, hz, depth, stiffness, centers, normals, e1, e2)

    def patch(self, pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
              resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE):
        """Return the contact patch of one pad (see ``patches`` for the parameters)."""
        return self.patches(np.asarray(pad_center, dtype=np.float64)[None],
                            np.asarray(pad_normal, dtype=np.float64)[None],
                            np.asarray(pad_x, dtype=np.float64)[None], pad_size, indentation,
                            stiffness, resolution, search_distance)[0]


def mesh_patch(mesh, pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
               resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE):
    """
    Return the contact patch of one pad pressed into a mesh (see ``MeshContact.patches``).

    ``mesh`` is a ``MeshContact`` (reused) or anything with ``vertices`` and ``faces`` (a
    ``MeshContact`` is built for this one call; build it once when calling repeatedly).
    """
    if not isinstance(mesh, MeshContact):
        mesh = MeshContact.from_mesh(mesh)
    return mesh.patch(pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
                      resolution, search_distance)
