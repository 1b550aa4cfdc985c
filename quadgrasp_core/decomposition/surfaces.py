"""
Surface regions: classification of fitted quadrics, canonical form and curvature.

A region's quadric ``f(x) = x^T A x + b^T x + c`` is brought to the canonical form of Eq. 11,
``u x'^2 + v y'^2 + w z'^2 = 1`` in the frame (center, rotation) of the principal axes, and
classified after Table I of the paper, with the other quadric types named rather than forced
into a graspable type.

Which coefficients are "zero" is decided geometrically, not by a bare ratio: with ``f``
scaled so that its gradient has unit RMS norm over the region (then ``f`` approximates the
signed distance), a term is negligible when it moves the surface by less than the fit
tolerance across the region's extent along that axis. An axis along which neither the
quadratic nor the linear term matters is the axis of a cylinder.
"""

import dataclasses
import enum
import math

import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition.fitting import plane_fit, quadric_from_parts, quadric_parts
from quadgrasp_core.decomposition.fitting import quadric_to_world, taubin_fit
from quadgrasp_core.errors import ParameterError


class SurfaceType(enum.IntEnum):
    """Quadric surface types (same numbers as the SURFACE_* constants of PlanGrasps.srv)."""

    OTHER = 0
    PLANE = 1
    ELLIPSOID = 2
    ELLIPTIC_CYLINDER = 3
    HYPERBOLOID_ONE_SHEET = 4
    HYPERBOLOID_TWO_SHEETS = 5
    ELLIPTIC_CONE = 6
    ELLIPTIC_PARABOLOID = 7
    HYPERBOLIC_PARABOLOID = 8
    PARABOLIC_CYLINDER = 9
    HYPERBOLIC_CYLINDER = 10


@dataclasses.dataclass(frozen=True, eq=False)
class Region:
    """
    A surface region of a decomposed mesh and its fitted quadric (world frame, SI).

    Attributes
    ----------
    id : int, index of the region in ``Decomposition.regions``
    surface_type : SurfaceType
    face_indices : (k,) int64, indices into ``CleanMesh.faces``
    area : float, square metres
    fit_error : float, RMS distance of the region to its surface relative to the object's
        bounding-box diagonal (dimensionless)
    centroid : (3,) float64, metres, area-weighted centroid of the faces
    coefficients : (10,) float64, quadric ``c0 x^2 + c1 y^2 + c2 z^2 + c3 xy + c4 yz + c5 zx +
        c6 x + c7 y + c8 z + c9 = 0`` in metres, unit norm, signed so that its gradient points
        along the region's outward normals
    center : (3,) float64, metres, origin of the canonical frame (see docs/design.md)
    rotation : (3, 3) float64, columns r1, r2, r3 = principal axes, right-handed
    uvw : (3,) float64, 1/m^2, canonical ``u x'^2 + v y'^2 + w z'^2 = 1``; zero along a
        cylinder's axis; all zero for planes; for a cone (right-hand side 0) the direction
        coefficients scaled to largest magnitude 1 / length^2
    semi_axes : (3,) float64, metres, ``1 / sqrt(|uvw|)`` (inf where uvw is 0); plane: half
        extents along r1, r2 and 0 along r3
    length : float, metres, cylinder: covered length along r3; others: extent along r3
    convex : bool, True when the outward normals point out of the quadric's interior
    curvature_range : (2,) float64, 1/m, least and largest principal curvature of the fitted
        surface over the region's vertices (positive = convex)

    """

    id: int  # noqa: A003 (field name fixed by docs/design.md)
    surface_type: SurfaceType
    face_indices: np.ndarray
    area: float
    fit_error: float
    centroid: np.ndarray
    coefficients: np.ndarray
    center: np.ndarray
    rotation: np.ndarray
    uvw: np.ndarray
    semi_axes: np.ndarray
    length: float
    convex: bool
    curvature_range: np.ndarray

    @property
    def face_count(self):
        """Return the number of faces of the region."""
        return int(len(self.face_indices))

    @property
    def graspable_type(self):
        """Return True for the types the paper plans grasps on (ellipsoid, elliptic cylinder)."""
        return self.surface_type in (SurfaceType.ELLIPSOID, SurfaceType.ELLIPTIC_CYLINDER)


def principal_curvatures_at(region, points):
    """
    Return principal curvatures and directions of a region's surface at points.

    Each point is first moved onto the quadric by ``CURVATURE_NEWTON_STEPS`` Newton steps
    along the gradient.

    Parameters
    ----------
    region
        Region
    points
        (p, 3) float64, metres, on or near the region's quadric

    Returns
    -------
    (k1, k2, d1, d2): k1, k2 (p,) float64 in 1/m with k1 >= k2, positive where the surface
    bends away from the outward normal (convex); d1, d2 (p, 3) float64 unit principal
    directions (tangent to the surface). At a singular point of the quadric (a cone's apex)
    k1 = k2 = inf.

    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ParameterError(f'points must have shape (p, 3), got {np.shape(points)}')
    if not np.all(np.isfinite(pts)):
        raise ParameterError('points contain NaN or infinite coordinates')
    n = len(pts)
    if region.surface_type == SurfaceType.PLANE:
        r = region.rotation
        return (np.zeros(n), np.zeros(n), np.tile(r[:, 0], (n, 1)), np.tile(r[:, 1], (n, 1)))
    return _quadric_curvatures(region.coefficients, pts)


def _quadric_curvatures(coefficients, pts):
    """Return ``principal_curvatures_at``'s (k1, k2, d1, d2) of a quadric at points (p, 3)."""
    return _nb_quadric_curvatures(np.ascontiguousarray(coefficients, dtype=np.float64),
                                  np.ascontiguousarray(pts, dtype=np.float64),
                                  tolerances.CURVATURE_NEWTON_STEPS, tolerances.GRADIENT_EPSILON,
                                  True)


@numba.njit(cache=True, nogil=True)
def _nb_quadric_curvatures(coefficients, points, newton_steps, gradient_epsilon, directions):
    """
    Return the principal curvatures and directions of a quadric at points, point by point.

    Parameters
    ----------
    coefficients : (10,) float64
        The quadric, in metres (any consistent length unit).
    points : (p, 3) float64
        Points on or near the quadric, metres; each is moved onto it by ``newton_steps``
        Newton steps along the gradient.
    newton_steps : int
        ``tolerances.CURVATURE_NEWTON_STEPS``.
    gradient_epsilon : float
        Gradient norm, relative to the quadric's scale, at or below which a point is singular
        (``tolerances.GRADIENT_EPSILON``).
    directions : bool
        Whether to compute ``d1`` and ``d2`` (False: they are left unset).

    Returns
    -------
    k1, k2 : (p,) float64, 1/m
        ``k1 >= k2``, positive where the surface bends away from the outward normal; inf at
        a singular point (a cone's apex).
    d1, d2 : (p, 3) float64, unit
        The principal directions: t1 (orthogonal to the normal and to its least-aligned
        coordinate axis, the first on ties) and t2 = n x t1 turned by half the angle of the
        second fundamental form's off-diagonal term (the normal (0, 0, 1) at a singular point).

    """
    a00, a11, a22 = coefficients[0], coefficients[1], coefficients[2]
    a01, a12, a02 = 0.5 * coefficients[3], 0.5 * coefficients[4], 0.5 * coefficients[5]
    b0, b1, b2, c = coefficients[6], coefficients[7], coefficients[8], coefficients[9]
    norm_a = math.sqrt(a00 * a00 + a11 * a11 + a22 * a22
                       + 2.0 * (a01 * a01 + a12 * a12 + a02 * a02))
    norm_b = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    scale_ref = max(norm_a, norm_b, 1e-300)
    n_points = points.shape[0]
    k1s = np.empty(n_points)
    k2s = np.empty(n_points)
    d1 = np.empty((n_points, 3))
    d2 = np.empty((n_points, 3))
    for i in range(n_points):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for _ in range(newton_steps):
            ax = a00 * x + a01 * y + a02 * z
            ay = a01 * x + a11 * y + a12 * z
            az = a02 * x + a12 * y + a22 * z
            gx, gy, gz = 2.0 * ax + b0, 2.0 * ay + b1, 2.0 * az + b2
            fval = x * ax + y * ay + z * az + (x * b0 + y * b1 + z * b2) + c
            g2 = gx * gx + gy * gy + gz * gz
            if g2 > 0.0:
                t = fval / g2
                x, y, z = x - t * gx, y - t * gy, z - t * gz
        gx = 2.0 * (a00 * x + a01 * y + a02 * z) + b0
        gy = 2.0 * (a01 * x + a11 * y + a12 * z) + b1
        gz = 2.0 * (a02 * x + a12 * y + a22 * z) + b2
        gn = math.sqrt(gx * gx + gy * gy + gz * gz)
        singular = gn <= gradient_epsilon * scale_ref
        if singular:
            gn, nx, ny, nz = 1.0, 0.0, 0.0, 1.0
        else:
            nx, ny, nz = gx / gn, gy / gn, gz / gn
        # t1 orthogonal to the normal and to its least-aligned coordinate axis (first on ties)
        k = 0
        least = abs(nx)
        if abs(ny) < least:
            k = 1
            least = abs(ny)
        if abs(nz) < least:
            k = 2
        if k == 0:
            t1x, t1y, t1z = 0.0, nz, -ny
        elif k == 1:
            t1x, t1y, t1z = -nz, 0.0, nx
        else:
            t1x, t1y, t1z = ny, -nx, 0.0
        tn = math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
        t1x, t1y, t1z = t1x / tn, t1y / tn, t1z / tn
        t2x = ny * t1z - nz * t1y
        t2y = nz * t1x - nx * t1z
        t2z = nx * t1y - ny * t1x
        # second fundamental form with the Hessian 2 A
        h1x = 2.0 * (a00 * t1x + a01 * t1y + a02 * t1z)
        h1y = 2.0 * (a01 * t1x + a11 * t1y + a12 * t1z)
        h1z = 2.0 * (a02 * t1x + a12 * t1y + a22 * t1z)
        h2x = 2.0 * (a00 * t2x + a01 * t2y + a02 * t2z)
        h2y = 2.0 * (a01 * t2x + a11 * t2y + a12 * t2z)
        h2z = 2.0 * (a02 * t2x + a12 * t2y + a22 * t2z)
        s11 = (t1x * h1x + t1y * h1y + t1z * h1z) / gn
        s12 = (t1x * h2x + t1y * h2y + t1z * h2z) / gn
        s22 = (t2x * h2x + t2y * h2y + t2z * h2z) / gn
        mean = 0.5 * (s11 + s22)
        rad = math.sqrt((0.5 * (s11 - s22)) ** 2 + s12 ** 2)
        k1s[i] = np.inf if singular else mean + rad
        k2s[i] = np.inf if singular else mean - rad
        if not directions:
            continue
        theta = 0.5 * math.atan2(2.0 * s12, s11 - s22)
        ct, st = math.cos(theta), math.sin(theta)
        d1[i, 0] = ct * t1x + st * t2x
        d1[i, 1] = ct * t1y + st * t2y
        d1[i, 2] = ct * t1z + st * t2z
        d2[i, 0] = -st * t1x + ct * t2x
        d2[i, 1] = -st * t1y + ct * t2y
        d2[i, 2] = -st * t1z + ct * t2z
    return k1s, k2s, d1, d2


@numba.njit(cache=True, nogil=True)
def _curvature_extremes(coefficients, points, newton_steps, gradient_epsilon):
    """
    Return the curvature summary of a quadric over points (``_nb_quadric_curvatures``).

    Parameters are those of ``_nb_quadric_curvatures`` (without the directions).

    Returns
    -------
    (kmin, kmax, ksum, count)
        Over the points where the curvatures are finite (not a singular point): the least
        k2 and the largest k1 (1/m), the sum of k1 + k2 (1/m), and how many such points there
        are (0: the other three are inf, -inf and 0).

    """
    k1s, k2s, _, _ = _nb_quadric_curvatures(coefficients, points, newton_steps,
                                            gradient_epsilon, False)
    kmin = np.inf
    kmax = -np.inf
    ksum = 0.0
    count = 0
    for i in range(points.shape[0]):
        k1, k2 = k1s[i], k2s[i]
        if not np.isfinite(k1):
            continue
        kmin = min(kmin, k2)
        kmax = max(kmax, k1)
        ksum += k1 + k2
        count += 1
    return kmin, kmax, ksum, count


def _right_handed(rot, keep_third=False):
    if np.linalg.det(rot) < 0.0:
        rot = rot.copy()
        if keep_third:
            rot[:, 1] = -rot[:, 1]
        else:
            rot[:, 2] = -rot[:, 2]
    return rot


def fit_region(region_id, mesh, face_indices, moments, origin, scale, fit_tolerance,
               plane_tolerance, face_centroids=None):
    """
    Fit, classify and bring to canonical form one region of a cleaned mesh.

    Parameters
    ----------
    region_id
        Int
    mesh
        CleanMesh
    face_indices
        (k,) int64, the region's faces in ``mesh.faces``
    moments
        (35,) float64, the region's moments in the frame ``(x - origin) / scale``
    origin
        (3,) float64, metres, the region's area-weighted centroid
    scale
        Float, metres, the region's frame scale (its RMS radius)
    fit_tolerance : float, RMS distance relative to the object's diagonal: sets which
        canonical terms are negligible
    plane_tolerance : float, RMS plane distance relative to the diagonal under which the
        region is a plane
    face_centroids : (k, 3) float64, metres, optional: the centroids (mean of the three
        corners) of the region's faces, in the order of ``face_indices``, when the caller has
        them; None: computed here

    Returns
    -------
    Region

    """
    obj = mesh.scale
    fi = np.asarray(face_indices, dtype=np.int64)
    faces = mesh.faces[fi]
    used = np.zeros(len(mesh.vertices), dtype=bool)
    used[faces.ravel()] = True
    verts_idx = np.flatnonzero(used)
    vl = (mesh.vertices[verts_idx] - origin) / scale
    areas = mesh.face_areas[fi]
    area = float(areas.sum())
    normals = mesh.face_normals[fi]
    cent = mesh.vertices[faces].mean(axis=1) if face_centroids is None else face_centroids
    cent_l = (cent - origin) / scale
    tol_local = fit_tolerance * obj / scale
    z_tol = tolerances.CANONICAL_ZERO_FACTOR * tol_local

    pf = plane_fit(moments)
    plane_rms = np.sqrt(pf.error) * scale / obj
    qf = None
    if plane_rms > plane_tolerance and len(fi) >= 3:
        qf = taubin_fit(moments)
        if not np.isfinite(qf.error):
            qf = None
    if qf is None:
        return _plane_region(region_id, fi, areas, normals, cent, pf, origin, scale, vl,
                             plane_rms, area, plane_rms <= plane_tolerance)

    a = qf.coefficients.copy()
    big_a, b, c = quadric_parts(a)
    grad = 2.0 * cent_l @ big_a + b
    orient = float(np.sum(areas * np.einsum('ij,ij->i', grad, normals)))
    if orient < 0.0:
        a = -a
        big_a, b, c = -big_a, -b, -c
    fit_error = float(np.sqrt(qf.error) * scale / obj)

    lam, rot = np.linalg.eigh(big_a)
    beta = rot.T @ b
    y = vl @ rot
    ymax = np.max(np.abs(y), axis=0)
    lo, hi = y.min(axis=0), y.max(axis=0)
    quad_term = np.abs(lam) * ymax ** 2
    lin_term = np.abs(beta) * ymax
    extr_score = quad_term + lin_term
    axis = int(np.argmin(extr_score))
    extruded = extr_score[axis] <= z_tol
    lam_scale = max(float(np.max(np.abs(lam))), 1e-300)

    stype = SurfaceType.OTHER
    center_y = 0.5 * (lo + hi)
    uvw = np.zeros(3)
    if extruded:
        others = [i for i in range(3) if i != axis]
        zero_q = [quad_term[i] <= z_tol for i in others]
        if any(zero_q):
            stype = SurfaceType.PARABOLIC_CYLINDER if not all(zero_q) else SurfaceType.OTHER
            for i in others:
                if quad_term[i] > z_tol:
                    center_y[i] = -beta[i] / (2.0 * lam[i])
                    uvw[i] = lam[i] / lam_scale
        else:
            k = c
            for i in others:
                center_y[i] = -beta[i] / (2.0 * lam[i])
                k -= beta[i] ** 2 / (4.0 * lam[i])
            if abs(k) <= z_tol:
                stype = SurfaceType.OTHER  # pair of planes or a line
                for i in others:
                    uvw[i] = lam[i] / lam_scale
            else:
                for i in others:
                    uvw[i] = -lam[i] / k
                pos = int(np.sum(uvw[others] > 0.0))
                stype = {2: SurfaceType.ELLIPTIC_CYLINDER, 1: SurfaceType.HYPERBOLIC_CYLINDER,
                         0: SurfaceType.OTHER}[pos]
        center_y[axis] = 0.5 * (lo[axis] + hi[axis])
    else:
        numeric_zero = np.abs(lam) <= tolerances.EIGENVALUE_ZERO_RELATIVE * lam_scale
        if numeric_zero.any():
            nz = ~numeric_zero
            signs = np.sign(lam[nz])
            for i in np.flatnonzero(nz):
                center_y[i] = -beta[i] / (2.0 * lam[i])
                uvw[i] = lam[i] / lam_scale
            if int(nz.sum()) == 2:
                stype = (SurfaceType.ELLIPTIC_PARABOLOID if signs[0] == signs[1]
                         else SurfaceType.HYPERBOLIC_PARABOLOID)
            else:
                stype = SurfaceType.PARABOLIC_CYLINDER
        else:
            center_y = -beta / (2.0 * lam)
            k = c - float(np.sum(beta ** 2 / (4.0 * lam)))
            if abs(k) <= z_tol:
                uvw = lam / lam_scale
                mixed = np.any(lam > 0) and np.any(lam < 0)
                stype = SurfaceType.ELLIPTIC_CONE if mixed else SurfaceType.OTHER
            else:
                uvw = -lam / k
                pos = int(np.sum(uvw > 0.0))
                stype = {3: SurfaceType.ELLIPSOID, 2: SurfaceType.HYPERBOLOID_ONE_SHEET,
                         1: SurfaceType.HYPERBOLOID_TWO_SHEETS, 0: SurfaceType.OTHER}[pos]

    # order the axes: cylinder axis last; otherwise by semi-axis, longest first
    with np.errstate(divide='ignore'):
        semi = np.where(uvw != 0.0, 1.0 / np.sqrt(np.abs(uvw)), np.inf)
    if stype == SurfaceType.ELLIPTIC_CYLINDER or (extruded and stype in (
            SurfaceType.HYPERBOLIC_CYLINDER, SurfaceType.PARABOLIC_CYLINDER)):
        others = [i for i in range(3) if i != axis]
        others.sort(key=lambda i: -semi[i])
        order = others + [axis]
    else:
        order = list(np.argsort(-semi, kind='stable'))
    rot = rot[:, order]
    uvw = uvw[order]
    semi = semi[order]
    center_y = center_y[order]
    lo, hi = lo[order], hi[order]
    rot_h = _right_handed(rot)
    center_l = rot @ center_y
    cyl = stype == SurfaceType.ELLIPTIC_CYLINDER
    length = float((hi[2] - lo[2]) * scale)
    if cyl:
        semi[2] = np.inf
        uvw[2] = 0.0

    coeffs = quadric_to_world(a, origin, scale)
    center = origin + scale * center_l
    uvw_world = uvw / scale ** 2
    semi_world = semi * scale
    region = Region(
        id=int(region_id), surface_type=stype, face_indices=fi, area=area,
        fit_error=fit_error, centroid=_centroid(cent, areas), coefficients=coeffs,
        center=center, rotation=rot_h, uvw=uvw_world, semi_axes=semi_world, length=length,
        convex=True, curvature_range=np.zeros(2))
    kmin, kmax, ksum, count = _curvature_extremes(
        coeffs, np.ascontiguousarray(mesh.vertices[verts_idx]),
        tolerances.CURVATURE_NEWTON_STEPS, tolerances.GRADIENT_EPSILON)
    if count:
        krange = np.array([kmin, kmax])
        convex = bool(ksum / count >= 0.0)
    else:
        krange = np.array([np.inf, np.inf])
        convex = True
    return dataclasses.replace(region, convex=convex, curvature_range=krange)


def _centroid(face_centroids, areas):
    """Return the area-weighted centroid (3,) m of faces: centroids (k, 3) m, areas (k,) m^2."""
    return (areas[:, None] * face_centroids).sum(axis=0) / areas.sum()


def _plane_region(region_id, fi, areas, normals, cent, pf, origin, scale, vl, plane_rms,
                  area, is_plane):
    n = pf.normal.copy()
    if float(np.sum(areas[:, None] * normals, axis=0) @ n) < 0.0:
        n = -n
    w, vecs = np.linalg.eigh(pf.covariance)
    r1 = vecs[:, 2] - (vecs[:, 2] @ n) * n
    r1 /= np.linalg.norm(r1)
    r2 = np.cross(n, r1)
    rot = np.stack([r1, r2, n], axis=1)
    y = (vl - pf.point) @ rot
    lo, hi = y.min(axis=0), y.max(axis=0)
    mid = 0.5 * (lo + hi)
    mid[2] = 0.0
    center = origin + scale * (pf.point + rot @ mid)
    semi = np.array([0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.0]) * scale
    # plane n.x + d = 0 in world coordinates
    d = -float(n @ center)
    coeffs = quadric_from_parts(np.zeros((3, 3)), n, d)
    coeffs /= np.linalg.norm(coeffs)
    return Region(
        id=int(region_id),
        surface_type=SurfaceType.PLANE if is_plane else SurfaceType.OTHER,
        face_indices=fi, area=area, fit_error=float(plane_rms),
        centroid=_centroid(cent, areas), coefficients=coeffs, center=center,
        rotation=rot, uvw=np.zeros(3), semi_axes=semi, length=float((hi[2] - lo[2]) * scale),
        convex=True, curvature_range=np.zeros(2))
