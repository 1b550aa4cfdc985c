"""
Analytic contact patches from the principal curvatures of the fitted quadric.

The surface is its second-order Taylor expansion at the contact point, so a plane pad pressed
``d`` into it penetrates ``d (1 - u^2/a^2 - v^2/b^2)`` with ``a = sqrt(2 R1 d)`` and
``b = sqrt(2 R2 d)``: an ellipse (Eq. 15-17), a strip across a cylinder's axis (Eq. 18-19,
corrected) or the whole pad on a plane (uniform pressure). When the ideal patch sticks out of
the finite pad (or out of the covered part of a cylinder), the closed forms do not hold and the
clipped patch is integrated numerically: polar coordinates about the pressure peak, closed-form
radial integrals, Gauss-Legendre in the angle between the kinks of the boundary (accurate to
about 1e-10).
"""

import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics.contact.closed_forms import e_n_ciocarlie_from_area
from quadgrasp_core.mechanics.contact.closed_forms import e_n_ellipse_exact, e_n_rectangle
from quadgrasp_core.mechanics.contact.closed_forms import e_n_rectangle_uniform
from quadgrasp_core.mechanics.contact.depth_steps import DEPTH_ITERATIONS, LOAD_TOLERANCE
from quadgrasp_core.mechanics.contact.depth_steps import nb_bracketed, nb_first_depth
from quadgrasp_core.mechanics.contact.depth_steps import nb_next_depth
from quadgrasp_core.mechanics.contact.patches import ContactPatch, pad_axes, pad_dimensions
from quadgrasp_core.vectors import positive, unit_vector3, vector3

# Gauss-Legendre rule of the angular integration of clipped patches, per angular piece.
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(24)
# Longest angular piece (rad) integrated with one Gauss-Legendre rule.
_MAX_PIECE = math.pi / 8.0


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


def analytic_patch(k1, k2, d1, d2, point, normal, pad_center, pad_x, pad_size, indentation,
                   stiffness, d2_limits=None, force=None):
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
    force : float, newtons, optional
        > 0: press the pad only until its normal force is ``force``, at most ``indentation``
        (``force_pressed``; docs/contact_model.md "Depth from the grip force"). None: press it
        ``indentation``.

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
    depth = positive('indentation', indentation)
    stiffness = positive('stiffness', stiffness)
    if force is not None:
        return force_pressed(lambda d: analytic_patch(
            k1, k2, d1, d2, point, normal, pad_center, pad_x, pad_size, d, stiffness,
            d2_limits), depth, positive('force', force))
    width, length = pad_dimensions(pad_size)
    point = vector3('point', point)
    pad_center = vector3('pad_center', pad_center)
    normal = unit_vector3('normal', normal)
    e1, e2 = pad_axes(normal, unit_vector3('pad_x', pad_x))
    try:
        k1 = float(k1)
        k2 = float(k2)
    except (TypeError, ValueError):
        raise ParameterError(f'k1, k2 must be numbers, got {k1!r}, {k2!r}') from None
    if not (math.isfinite(k1) and math.isfinite(k2)):
        raise ParameterError(f'curvatures must be finite, got k1={k1!r}, k2={k2!r}')
    d1 = unit_vector3('d1', d1)
    d2 = unit_vector3('d2', d2)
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


def force_pressed(patch_at, max_depth, force):
    """
    Return the patch of a pad pressed until its normal force is ``force`` (newtons).

    ``patch_at(depth)`` gives the ``ContactPatch`` at an indentation (metres) in
    ``(0, max_depth]``. The rule of ``mesh_kernels.nb_integrate_pads_at_load``: Newton's method
    on the depth (the force's derivative in the depth is the stiffness times the area) inside a
    shrinking bracket, from the power-law guess at ``max_depth``, until the force is within
    ``LOAD_TOLERANCE`` of ``force``; the patch at ``max_depth`` when that carries at most
    ``force`` (the layer bottoms out).
    """
    patch = patch_at(max_depth)
    if not (patch.in_contact and patch.normal_force > force and patch.area > 0.0):
        return patch
    best = patch
    lo, hi = 0.0, max_depth
    # The force's derivative in the depth: the stiffness (the largest pressure over the
    # depth) times the area.
    slope = patch.area * patch.max_pressure / max_depth
    step = nb_first_depth(max_depth, slope, patch.normal_force, force)
    for _ in range(DEPTH_ITERATIONS):
        step = nb_bracketed(step, lo, hi)
        if not lo < step < hi:
            break
        patch = patch_at(step)
        if abs(patch.normal_force - force) < abs(best.normal_force - force):
            best = patch
        if abs(patch.normal_force - force) <= LOAD_TOLERANCE * force:
            break
        slope = patch.area * patch.max_pressure / step
        lo, hi, step = nb_next_depth(step, slope, patch.normal_force, force, lo, hi)
    return best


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
