"""
Taubin quadric fitting with Halir's reduction (Eq. 2-10) and plane fitting, from moments.

Both fit errors are area-weighted mean squared distances in the frame of the 35 moments, so
clustering compares them directly; fits that are a pair of planes are rejected. The numba
kernels (prefix ``nb_``) are shared with :mod:`decomposition.clustering`; the Python API
(``plane_fit``, ``taubin_fit``, ...) is the reference. Derivation: ``docs/decomposition.md``,
"Quadric and plane fits".
"""

import dataclasses

import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition.moments import M_INDEX, MONOMIAL_INDEX, N_MOMENTS
from quadgrasp_core.decomposition.moments import taubin_matrices
from quadgrasp_core.decomposition.moments import V_COEF, V_INDEX
import scipy.linalg

_I_X = MONOMIAL_INDEX[1, 0, 0]
_I_Y = MONOMIAL_INDEX[0, 1, 0]
_I_Z = MONOMIAL_INDEX[0, 0, 1]
_I_XX = MONOMIAL_INDEX[2, 0, 0]
_I_YY = MONOMIAL_INDEX[0, 2, 0]
_I_ZZ = MONOMIAL_INDEX[0, 0, 2]
_I_XY = MONOMIAL_INDEX[1, 1, 0]
_I_YZ = MONOMIAL_INDEX[0, 1, 1]
_I_ZX = MONOMIAL_INDEX[1, 0, 1]


@dataclasses.dataclass(frozen=True)
class PlaneFit:
    """
    Least-squares plane of a region, in the frame of its moments.

    Attributes
    ----------
    normal : (3,) float64, unit (sign arbitrary)
    point : (3,) float64, the area-weighted centroid (on the plane)
    error : float, area-weighted mean squared distance to the plane (length^2)
    covariance : (3, 3) float64, area-weighted second central moments (length^4)

    """

    normal: np.ndarray
    point: np.ndarray
    error: float
    covariance: np.ndarray


@dataclasses.dataclass(frozen=True)
class QuadricFit:
    """
    Taubin quadric of a region, in the frame of its moments.

    Attributes
    ----------
    coefficients : (10,) float64, ``[x2, y2, z2, xy, yz, zx, x, y, z, 1]`` coefficients,
        scaled so that the area-weighted mean squared gradient norm over the region is 1
        (so the quadric's value approximates signed distance near the region)
    error : float, Taubin error (smallest accepted generalized eigenvalue, length^2)
    rejected_plane_pairs : int, smaller eigenvalues skipped because their solution was a pair
        of planes

    """

    coefficients: np.ndarray
    error: float
    rejected_plane_pairs: int


def _matrix_terms():
    """Return the upper-triangle terms of M and the non-zero upper-triangle terms of V."""
    mi, mj, mk = [], [], []
    vi, vj, vc, vk = [], [], [], []
    for i in range(10):
        for j in range(i, 10):
            mi.append(i)
            mj.append(j)
            mk.append(M_INDEX[i, j])
            for d in range(3):
                if V_COEF[i, j, d] != 0.0:
                    vi.append(i)
                    vj.append(j)
                    vc.append(V_COEF[i, j, d])
                    vk.append(V_INDEX[i, j, d])
    as_int = (lambda x: np.array(x, dtype=np.int64))
    return (as_int(mi), as_int(mj), as_int(mk), as_int(vi), as_int(vj),
            np.array(vc, dtype=np.float64), as_int(vk))


# Upper-triangle terms: M[MI, MJ] = mom[MK]; V[VI, VJ] += VC * mom[VK] (55 and 40 terms).
M_TERM_I, M_TERM_J, M_TERM_K, V_TERM_I, V_TERM_J, V_TERM_C, V_TERM_K = _matrix_terms()


# The Cholesky shift of the reduced pencil is SHIFT_WEIGHT times a scalar: the coefficient
# norm |A|_F^2 + |b|^2 of x^T A x + b^T x in the weights of [x2, y2, z2, xy, yz, zx, x, y, z]
# (the xy coefficient is 2 A_xy), which a rotation about the frame's origin keeps; the scalar
# is CHOLESKY_SHIFT_RELATIVE of trace(W^-1 M~), which a rotation keeps too (W = SHIFT_WEIGHT).
SHIFT_WEIGHT = np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0])

# ---------------------------------------------------------------------------------------------
# numba kernels


@numba.njit(cache=True, nogil=True)
def nb_local_frame(mom, g):
    """Write the centroid of a region to g and return its RMS radius (moments of any frame)."""
    area = mom[0]
    g[0] = mom[_I_X] / area
    g[1] = mom[_I_Y] / area
    g[2] = mom[_I_Z] / area
    g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
    tr = (mom[_I_XX] + mom[_I_YY] + mom[_I_ZZ]) / area - g2
    if tr <= 0.0:
        tr = 0.0
    return np.sqrt(tr)


@numba.njit(cache=True, nogil=True, inline='always')
def nb_taubin_matrices(mom, big_m, big_v):
    """Fill the 10x10 Taubin matrices from 35 moments (in place)."""
    for t in range(M_TERM_I.shape[0]):
        i, j = M_TERM_I[t], M_TERM_J[t]
        x = mom[M_TERM_K[t]]
        big_m[i, j] = x
        big_m[j, i] = x
    for i in range(10):
        for j in range(10):
            big_v[i, j] = 0.0
    for t in range(V_TERM_I.shape[0]):
        big_v[V_TERM_I[t], V_TERM_J[t]] += V_TERM_C[t] * mom[V_TERM_K[t]]
    for i in range(10):
        for j in range(i + 1, 10):
            big_v[j, i] = big_v[i, j]


@numba.njit(cache=True, nogil=True)
def nb_plane_fit(mom, normal, point):
    """Return the plane fit error of moments; write unit normal and centroid (in place)."""
    area = mom[0]
    gx = mom[_I_X] / area
    gy = mom[_I_Y] / area
    gz = mom[_I_Z] / area
    point[0] = gx
    point[1] = gy
    point[2] = gz
    cxx = mom[_I_XX] - area * gx * gx
    cyy = mom[_I_YY] - area * gy * gy
    czz = mom[_I_ZZ] - area * gz * gz
    cxy = mom[_I_XY] - area * gx * gy
    cyz = mom[_I_YZ] - area * gy * gz
    czx = mom[_I_ZX] - area * gz * gx
    # smallest eigenvalue of the symmetric 3x3 matrix (trigonometric closed form)
    q = (cxx + cyy + czz) / 3.0
    p1 = cxy * cxy + cyz * cyz + czx * czx
    p2 = (cxx - q) ** 2 + (cyy - q) ** 2 + (czz - q) ** 2 + 2.0 * p1
    if p2 <= 0.0:
        lam = q
    else:
        p = np.sqrt(p2 / 6.0)
        bxx, byy, bzz = (cxx - q) / p, (cyy - q) / p, (czz - q) / p
        bxy, byz, bzx = cxy / p, cyz / p, czx / p
        det = (bxx * (byy * bzz - byz * byz) - bxy * (bxy * bzz - byz * bzx)
               + bzx * (bxy * byz - byy * bzx))
        r = det / 2.0
        if r <= -1.0:
            phi = np.pi / 3.0
        elif r >= 1.0:
            phi = 0.0
        else:
            phi = np.arccos(r) / 3.0
        lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    # eigenvector: largest cross product of two rows of (C - lam I)
    r0x, r0y, r0z = cxx - lam, cxy, czx
    r1x, r1y, r1z = cxy, cyy - lam, cyz
    r2x, r2y, r2z = czx, cyz, czz - lam
    ax, ay, az = r0y * r1z - r0z * r1y, r0z * r1x - r0x * r1z, r0x * r1y - r0y * r1x
    bx, by, bz = r0y * r2z - r0z * r2y, r0z * r2x - r0x * r2z, r0x * r2y - r0y * r2x
    cx, cy, cz = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
    na = ax * ax + ay * ay + az * az
    nbb = bx * bx + by * by + bz * bz
    nc = cx * cx + cy * cy + cz * cz
    if na >= nbb and na >= nc:
        nx, ny, nz, nn = ax, ay, az, na
    elif nbb >= nc:
        nx, ny, nz, nn = bx, by, bz, nbb
    else:
        nx, ny, nz, nn = cx, cy, cz, nc
    if nn <= 0.0:
        # rank <= 1 deviation matrix (a needle): any vector orthogonal to the largest row
        nx, ny, nz = -r0y, r0x, 0.0
        nn = nx * nx + ny * ny
        if nn <= 0.0:
            nx, ny, nz, nn = 0.0, 0.0, 1.0, 1.0
    s = 1.0 / np.sqrt(nn)
    nx, ny, nz = nx * s, ny * s, nz * s
    normal[0] = nx
    normal[1] = ny
    normal[2] = nz
    # Rayleigh quotient: accurate even when lam is tiny relative to the trace
    err = (nx * (cxx * nx + cxy * ny + czx * nz) + ny * (cxy * nx + cyy * ny + cyz * nz)
           + nz * (czx * nx + cyz * ny + czz * nz))
    if err < 0.0:
        err = 0.0
    return err / area


@numba.njit(cache=True, nogil=True)
def nb_plane_residual(mom, normal, point):
    """Return the mean squared distance of a region (moments) to a given plane."""
    area = mom[0]
    nx, ny, nz = normal[0], normal[1], normal[2]
    d = -(nx * point[0] + ny * point[1] + nz * point[2])
    # int (n.x + d)^2 = n^T S n + 2 d n.m1 + d^2 area
    s = (nx * nx * mom[_I_XX] + ny * ny * mom[_I_YY] + nz * nz * mom[_I_ZZ]
         + 2.0 * (nx * ny * mom[_I_XY] + ny * nz * mom[_I_YZ] + nz * nx * mom[_I_ZX]))
    s += 2.0 * d * (nx * mom[_I_X] + ny * mom[_I_Y] + nz * mom[_I_Z]) + d * d * area
    if s < 0.0:
        s = 0.0
    return s / area


@numba.njit(cache=True, nogil=True)
def nb_quadric_residual(mom, a):
    """Return the Taubin ratio a^T M a / a^T V a of a region (moments) for quadric a (10,)."""
    num = 0.0
    den = 0.0
    for t in range(M_TERM_I.shape[0]):
        i, j = M_TERM_I[t], M_TERM_J[t]
        w = 1.0 if i == j else 2.0
        num += w * a[i] * a[j] * mom[M_TERM_K[t]]
    for t in range(V_TERM_I.shape[0]):
        i, j = V_TERM_I[t], V_TERM_J[t]
        w = 1.0 if i == j else 2.0
        den += w * a[i] * a[j] * V_TERM_C[t] * mom[V_TERM_K[t]]
    if num < 0.0:
        num = 0.0
    if den <= 0.0:
        return np.inf
    return num / den


@numba.njit(cache=True, nogil=True)
def nb_plane_pair_measure(a):
    """Return ||adj(Q)||_F / ||Q||_F^3 of the 4x4 matrix of quadric a (10,): 0 for plane pairs."""
    q = np.empty((4, 4))
    q[0, 0] = a[0]
    q[1, 1] = a[1]
    q[2, 2] = a[2]
    q[0, 1] = q[1, 0] = 0.5 * a[3]
    q[1, 2] = q[2, 1] = 0.5 * a[4]
    q[0, 2] = q[2, 0] = 0.5 * a[5]
    q[0, 3] = q[3, 0] = 0.5 * a[6]
    q[1, 3] = q[3, 1] = 0.5 * a[7]
    q[2, 3] = q[3, 2] = 0.5 * a[8]
    q[3, 3] = a[9]
    norm2 = 0.0
    for i in range(4):
        for j in range(4):
            norm2 += q[i, j] * q[i, j]
    if norm2 <= 0.0:
        return 0.0
    adj2 = 0.0
    rows = np.empty(3, dtype=np.int64)
    cols = np.empty(3, dtype=np.int64)
    for i in range(4):
        k = 0
        for r in range(4):
            if r != i:
                rows[k] = r
                k += 1
        for j in range(i, 4):
            k = 0
            for c in range(4):
                if c != j:
                    cols[k] = c
                    k += 1
            r0, r1, r2 = rows[0], rows[1], rows[2]
            c0, c1, c2 = cols[0], cols[1], cols[2]
            det = (q[r0, c0] * (q[r1, c1] * q[r2, c2] - q[r1, c2] * q[r2, c1])
                   - q[r0, c1] * (q[r1, c0] * q[r2, c2] - q[r1, c2] * q[r2, c0])
                   + q[r0, c2] * (q[r1, c0] * q[r2, c1] - q[r1, c1] * q[r2, c0]))
            w = 1.0 if i == j else 2.0
            adj2 += w * det * det
    return np.sqrt(adj2) / norm2 ** 1.5


@numba.njit(cache=True, nogil=True)
def nb_taubin_smallest(mom, x, a_out, big_m, big_v, mr, vr, chol, work):
    """
    Return (lambda, iterations) of the smallest Taubin eigenvalue by inverse iteration.

    ``x`` (9,) is the start vector (a warm start from a child region) and is overwritten with
    the eigenvector of Eq. 10; ``a_out`` (10,) receives the full coefficient vector. The other
    arguments are scratch arrays: (10, 10), (10, 10), (9, 9), (9, 9), (9, 9), (9,).
    Returns lambda = inf when the region has no area.
    """
    nb_taubin_matrices(mom, big_m, big_v)
    m3 = big_m[9, 9]
    if m3 <= 0.0:
        return np.inf, 0
    trace = 0.0
    for i in range(9):
        for j in range(9):
            mr[i, j] = big_m[i, j] - big_m[i, 9] * big_m[j, 9] / m3
            vr[i, j] = big_v[i, j]
        trace += mr[i, i] / SHIFT_WEIGHT[i]
    if not trace > 0.0:
        return np.inf, 0
    shift = tolerances.CHOLESKY_SHIFT_RELATIVE * trace
    ok = False
    for attempt in range(6):
        ok = True
        for j in range(9):
            s = mr[j, j] + shift * SHIFT_WEIGHT[j]
            for k in range(j):
                s -= chol[j, k] * chol[j, k]
            if s <= 0.0:
                ok = False
                break
            d = np.sqrt(s)
            chol[j, j] = d
            for i in range(j + 1, 9):
                t = mr[i, j]
                for k in range(j):
                    t -= chol[i, k] * chol[j, k]
                chol[i, j] = t / d
        if ok:
            break
        shift *= 100.0
    if not ok:
        return np.inf, 0
    nrm = 0.0
    for i in range(9):
        nrm += x[i] * x[i]
    if nrm <= 0.0:
        for i in range(9):
            x[i] = 1.0 if i < 3 else 0.0
    nrm = 0.0
    for i in range(9):
        nrm += x[i] * x[i]
    nrm = 1.0 / np.sqrt(nrm)
    for i in range(9):
        x[i] *= nrm
    lam_prev = np.inf
    lam = np.inf
    it = 0
    for it in range(1, tolerances.EIGEN_MAX_ITERATIONS + 1):
        # Rayleigh quotient of the current x: den = x^T Vr x (work = Vr x is reused below),
        # num = x^T Mr x = |L^T x|^2 - shift x^T W x (L L^T = Mr + shift W)
        den = 0.0
        penalty = 0.0
        for i in range(9):
            s = 0.0
            for j in range(9):
                s += vr[i, j] * x[j]
            work[i] = s
            den += x[i] * s
            penalty += SHIFT_WEIGHT[i] * x[i] * x[i]
        num = 0.0
        for i in range(9):
            t = 0.0
            for k in range(i, 9):
                t += chol[k, i] * x[k]
            num += t * t
        num -= shift * penalty
        if not den > 0.0:
            return np.inf, it
        lam = max(num, 0.0) / den
        if abs(lam_prev - lam) <= tolerances.EIGEN_RELATIVE_CHANGE * lam:
            break
        lam_prev = lam
        # inverse iteration step: x = (L L^T)^-1 Vr x
        for i in range(9):
            s = work[i]
            for k in range(i):
                s -= chol[i, k] * work[k]
            work[i] = s / chol[i, i]
        for i in range(8, -1, -1):
            s = work[i]
            for k in range(i + 1, 9):
                s -= chol[k, i] * x[k]
            x[i] = s / chol[i, i]
        nrm = 0.0
        for i in range(9):
            nrm += x[i] * x[i]
        if not nrm > 0.0 or not np.isfinite(nrm):
            return np.inf, it
        nrm = 1.0 / np.sqrt(nrm)
        for i in range(9):
            x[i] *= nrm
    s = 0.0
    for i in range(9):
        a_out[i] = x[i]
        s += big_m[9, i] * x[i]
    a_out[9] = -s / m3
    return lam, it


# ---------------------------------------------------------------------------------------------
# Python API


def plane_fit(moments):
    """
    Return the least-squares ``PlaneFit`` of a region from its 35 moments.

    ``moments`` is (35,) float64 (:mod:`quadgrasp_core.decomposition.moments`); the fit is in
    their frame.
    """
    mom = np.asarray(moments, dtype=np.float64)
    if mom.shape != (N_MOMENTS,):
        raise ValueError(f'moments must have shape ({N_MOMENTS},), got {mom.shape}')
    area = mom[0]
    if not area > 0.0:
        raise ValueError(f'region has no area (moment 0 = {area})')
    g = np.array([mom[_I_X], mom[_I_Y], mom[_I_Z]]) / area
    s = np.array([
        [mom[_I_XX], mom[_I_XY], mom[_I_ZX]],
        [mom[_I_XY], mom[_I_YY], mom[_I_YZ]],
        [mom[_I_ZX], mom[_I_YZ], mom[_I_ZZ]]])
    cov = s - area * np.outer(g, g)
    w, vecs = np.linalg.eigh(cov)
    n = vecs[:, 0]
    err = max(float(n @ cov @ n), 0.0) / area
    return PlaneFit(normal=n, point=g, error=err, covariance=cov)


def plane_pair_measure(coefficients):
    """
    Return ``||adj(Q)||_F / ||Q||_F^3`` of a quadric's 4x4 matrix Q: 0 for plane pairs.

    ``coefficients`` is (10,) float64, ``[x2, y2, z2, xy, yz, zx, x, y, z, 1]``.
    """
    a = np.asarray(coefficients, dtype=np.float64).reshape(10)
    return float(nb_plane_pair_measure(a))


def taubin_fit(moments, plane_pair_threshold=tolerances.PLANE_PAIR_ADJUGATE):
    """
    Return the Taubin quadric fit of a region from its 35 moments (Eq. 2-10).

    Parameters
    ----------
    moments
        (35,) float64, region moments in a centred and scaled frame
    plane_pair_threshold : float, solutions with :func:`plane_pair_measure` below it are
        rejected

    Returns
    -------
    QuadricFit, in the frame of the moments; ``error`` inf when every solution is a plane pair.

    """
    big_m, big_v = taubin_matrices(moments)
    m3 = big_m[9, 9]
    if not m3 > 0.0:
        raise ValueError(f'region has no area (moment 0 = {m3})')
    m2 = big_m[:9, 9]
    mr = big_m[:9, :9] - np.outer(m2, m2) / m3
    vr = big_v[:9, :9]
    shift = tolerances.CHOLESKY_SHIFT_RELATIVE * max(float(np.diag(mr) @ (1.0 / SHIFT_WEIGHT)),
                                                     1e-300)
    # V~ a = mu (M~' + shift W) a, mu = 1 / lambda: well posed even when V~ is singular
    for _ in range(6):
        try:
            mu, vecs = scipy.linalg.eigh(vr, mr + shift * np.diag(SHIFT_WEIGHT))
            break
        except np.linalg.LinAlgError:
            shift *= 100.0   # rounding made the nearly singular M~' indefinite
    else:
        return QuadricFit(coefficients=np.full(10, np.nan), error=np.inf,
                          rejected_plane_pairs=0)
    rejected = 0
    for k in range(8, -1, -1):
        if not mu[k] > 0.0:
            break
        at = vecs[:, k]
        a = np.append(at, -(m2 @ at) / m3)
        if nb_plane_pair_measure(a) < plane_pair_threshold:
            rejected += 1
            continue
        den = float(a @ big_v @ a)
        lam = max(float(a @ big_m @ a), 0.0) / den
        a = a * np.sqrt(m3 / den)
        return QuadricFit(coefficients=a, error=lam, rejected_plane_pairs=rejected)
    return QuadricFit(coefficients=np.full(10, np.nan), error=np.inf,
                      rejected_plane_pairs=rejected)


def quadric_to_world(coefficients, origin, scale):
    """
    Return quadric coefficients in world coordinates from those of a scaled frame.

    Parameters
    ----------
    coefficients
        (10,) float64, quadric in the frame ``x' = (x - origin) / scale``
    origin
        (3,) float64, m
    scale
        float, m

    Returns
    -------
    (10,) float64, the same surface in metres, normalised to unit Euclidean norm (sign kept).

    """
    a = np.asarray(coefficients, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    s = float(scale)
    big_a, b, c = quadric_parts(a)
    a_w = big_a / (s * s)
    b_w = b / s - 2.0 * a_w @ o
    c_w = float(o @ a_w @ o - (b @ o) / s + c)
    out = quadric_from_parts(a_w, b_w, c_w)
    return out / np.linalg.norm(out)


def quadric_parts(coefficients):
    """Return (A (3, 3), b (3,), c) with f(x) = x^T A x + b^T x + c for a coefficient vector."""
    a = np.asarray(coefficients, dtype=np.float64)
    big_a = np.array([
        [a[0], 0.5 * a[3], 0.5 * a[5]],
        [0.5 * a[3], a[1], 0.5 * a[4]],
        [0.5 * a[5], 0.5 * a[4], a[2]]])
    return big_a, a[6:9].copy(), float(a[9])


def quadric_from_parts(big_a, b, c):
    """Return the (10,) coefficient vector of f(x) = x^T A x + b^T x + c."""
    return np.array([
        big_a[0, 0], big_a[1, 1], big_a[2, 2], 2.0 * big_a[0, 1], 2.0 * big_a[1, 2],
        2.0 * big_a[0, 2], b[0], b[1], b[2], c], dtype=np.float64)
