"""
Exact area-weighted moments of triangles (Eq. 3-4 of the paper).

The Taubin matrices ``M = int p p^T dA`` and ``V = int Dp Dp^T dA`` of a surface region hold
monomials ``x^a y^b z^c`` of degree at most 4, so the 35 integrals ``int x^a y^b z^c dA``
with ``a + b + c <= 4`` determine both 10x10 matrices. A 6-point Dunavant rule, exact for
degree 4, gives them exactly per triangle. Moments of a union of triangles are sums, so a
region carries 35 numbers and a merge adds them.

Moments are taken in a centred and scaled frame ``x' = (x - origin) / scale`` for conditioning;
the integrals are then in units of ``scale^(2 + degree)`` and dimensionless.
"""

import numba
import numpy as np
from quadgrasp_core.errors import ParameterError


def _monomial_exponents():
    rows = []
    for degree in range(5):
        for a in range(degree, -1, -1):
            for b in range(degree - a, -1, -1):
                rows.append((a, b, degree - a - b))
    return np.array(rows, dtype=np.int64)


# (35, 3) exponents (a, b, c) of the monomials x^a y^b z^c, by degree then lexicographic;
# row 0 is the constant (its moment is the area).
MONOMIALS = _monomial_exponents()
N_MOMENTS = len(MONOMIALS)

# MONOMIAL_INDEX[a, b, c] is the row of x^a y^b z^c in MONOMIALS (-1 if degree > 4).
MONOMIAL_INDEX = np.full((5, 5, 5), -1, dtype=np.int64)
for _i, (_a, _b, _c) in enumerate(MONOMIALS):
    MONOMIAL_INDEX[_a, _b, _c] = _i

# Exponents of the Taubin monomial vector p = [x^2, y^2, z^2, xy, yz, zx, x, y, z, 1] (Eq. 1).
P_EXPONENTS = np.array([
    [2, 0, 0], [0, 2, 0], [0, 0, 2], [1, 1, 0], [0, 1, 1], [1, 0, 1],
    [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]], dtype=np.int64)


def _matrix_tables():
    m_index = np.zeros((10, 10), dtype=np.int64)
    # V_ij = sum_d coef * moment[index]; up to 3 terms (one per coordinate direction)
    v_coef = np.zeros((10, 10, 3), dtype=np.float64)
    v_index = np.zeros((10, 10, 3), dtype=np.int64)
    for i in range(10):
        for j in range(10):
            e = P_EXPONENTS[i] + P_EXPONENTS[j]
            m_index[i, j] = MONOMIAL_INDEX[e[0], e[1], e[2]]
            for d in range(3):
                ci, cj = P_EXPONENTS[i][d], P_EXPONENTS[j][d]
                if ci == 0 or cj == 0:
                    continue
                e = P_EXPONENTS[i] + P_EXPONENTS[j]
                e = e.copy()
                e[d] -= 2
                v_coef[i, j, d] = ci * cj
                v_index[i, j, d] = MONOMIAL_INDEX[e[0], e[1], e[2]]
    return m_index, v_coef, v_index


# M_ij = moment[M_INDEX[i, j]]; V_ij = sum_d V_COEF[i, j, d] * moment[V_INDEX[i, j, d]].
M_INDEX, V_COEF, V_INDEX = _matrix_tables()

# Dunavant's 6-point rule, exact for polynomials of degree 4 on a triangle: barycentric
# coordinates (6, 3) and weights (6,) summing to 1 (multiply by the triangle's area).
_A1, _B1 = 0.445948490915965, 0.091576213509771
DUNAVANT4_POINTS = np.array([
    [1.0 - 2.0 * _A1, _A1, _A1], [_A1, 1.0 - 2.0 * _A1, _A1], [_A1, _A1, 1.0 - 2.0 * _A1],
    [1.0 - 2.0 * _B1, _B1, _B1], [_B1, 1.0 - 2.0 * _B1, _B1], [_B1, _B1, 1.0 - 2.0 * _B1]])
DUNAVANT4_WEIGHTS = np.array([0.223381589678011] * 3 + [0.109951743655322] * 3)


@numba.njit(cache=True, nogil=True, inline='always')
def _accumulate_triangle(out, row, p0, p1, p2, weight_area, bary, wts, expo, px, py, pz):
    """
    Add the 35 moments of one triangle (points already in the scaled frame) to out[row].

    ``px``, ``py``, ``pz`` are (5, 6) float64 scratch: the powers 0..4 of x, y and z (z's
    times the quadrature weight) at the 6 points. Each moment is summed over the points in
    their order into out[row, k], one product ``px * py * pz`` per point, so the result is
    the same, bit for bit, as adding point by point; the loop over points is innermost so
    it vectorises.
    """
    for q in range(6):
        x = bary[q, 0] * p0[0] + bary[q, 1] * p1[0] + bary[q, 2] * p2[0]
        y = bary[q, 0] * p0[1] + bary[q, 1] * p1[1] + bary[q, 2] * p2[1]
        z = bary[q, 0] * p0[2] + bary[q, 1] * p1[2] + bary[q, 2] * p2[2]
        px[0, q] = 1.0
        py[0, q] = 1.0
        pz[0, q] = wts[q] * weight_area
        for k in range(1, 5):
            px[k, q] = px[k - 1, q] * x
            py[k, q] = py[k - 1, q] * y
            pz[k, q] = pz[k - 1, q] * z
    for k in range(35):
        a, b, c = expo[k, 0], expo[k, 1], expo[k, 2]
        s = out[row, k]
        for q in range(6):
            s += px[a, q] * py[b, q] * pz[c, q]
        out[row, k] = s


@numba.njit(cache=True, nogil=True, inline='always')
def _scaled_triangle(vertices, faces, f, origin, inv, p0, p1, p2):
    """Write the corners of face f in the frame (x - origin) * inv; return its area there."""
    for d in range(3):
        p0[d] = (vertices[faces[f, 0], d] - origin[d]) * inv
        p1[d] = (vertices[faces[f, 1], d] - origin[d]) * inv
        p2[d] = (vertices[faces[f, 2], d] - origin[d]) * inv
    ux, uy, uz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    vx, vy, vz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


@numba.njit(cache=True, nogil=True)
def _triangle_scratch():
    """Return the scratch of ``_scaled_triangle`` (3 corners) and ``_accumulate_triangle``."""
    return (np.empty(3), np.empty(3), np.empty(3), np.empty((5, 6)), np.empty((5, 6)),
            np.empty((5, 6)))


@numba.njit(cache=True, nogil=True)
def _face_moments(vertices, faces, origin, scale, bary, wts, expo):
    m = faces.shape[0]
    out = np.zeros((m, 35))
    inv = 1.0 / scale
    p0, p1, p2, px, py, pz = _triangle_scratch()
    for f in range(m):
        area = _scaled_triangle(vertices, faces, f, origin, inv, p0, p1, p2)
        _accumulate_triangle(out, f, p0, p1, p2, area, bary, wts, expo, px, py, pz)
    return out


@numba.njit(cache=True, nogil=True)
def _local_face_moments(vertices, faces, origin, scale, bary, wts, expo):
    m = faces.shape[0]
    out = np.zeros((m, 35))
    cen = np.empty((m, 3))
    inv = 1.0 / scale
    centre = np.empty(3)
    p0, p1, p2, px, py, pz = _triangle_scratch()
    for f in range(m):
        for d in range(3):
            centre[d] = (vertices[faces[f, 0], d] + vertices[faces[f, 1], d]
                         + vertices[faces[f, 2], d]) / 3.0
            cen[f, d] = (centre[d] - origin[d]) * inv
        area = _scaled_triangle(vertices, faces, f, centre, inv, p0, p1, p2)
        _accumulate_triangle(out, f, p0, p1, p2, area, bary, wts, expo, px, py, pz)
    return out, cen


@numba.njit(cache=True, nogil=True)
def _region_moments(vertices, faces, labels, origins, scales, bary, wts, expo):
    n_regions = origins.shape[0]
    out = np.zeros((n_regions, 35))
    p0, p1, p2, px, py, pz = _triangle_scratch()
    for f in range(faces.shape[0]):
        r = labels[f]
        area = _scaled_triangle(vertices, faces, f, origins[r], 1.0 / scales[r], p0, p1, p2)
        _accumulate_triangle(out, r, p0, p1, p2, area, bary, wts, expo, px, py, pz)
    return out


def face_moments(vertices, faces, origin=(0.0, 0.0, 0.0), scale=1.0):
    """
    Return the 35 exact moments of every triangle in a centred, scaled frame.

    Parameters
    ----------
    vertices
        (n, 3) float64, metres
    faces
        (m, 3) int64, vertex indices
    origin
        (3,) float64, metres, subtracted from the vertices
    scale
        Float, metres, the vertices are divided by it after the shift

    Returns
    -------
    (m, 35) float64: ``int_T x'^a y'^b z'^c dA'`` for the rows of :data:`MONOMIALS`, with
    ``x' = (x - origin) / scale`` (column 0 is the triangle's area in the scaled frame).

    """
    v, f = _checked_mesh(vertices, faces)
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise ParameterError(f'origin must be a finite (3,) point in metres, got {origin!r}')
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0.0):
        raise ParameterError(f'scale must be finite and > 0 m, got {scale!r}')
    return _face_moments(v, f, o, scale, DUNAVANT4_POINTS, DUNAVANT4_WEIGHTS, MONOMIALS)


def clean_face_moments(mesh, origin, scale):
    """
    Return :func:`face_moments` of a cleaned mesh, whose arrays the intake has checked.

    ``mesh`` : ``meshes.CleanMesh`` (float64 vertices, int64 faces in range, by construction);
    ``origin`` (3,) float64 metres and ``scale`` (float, metres > 0) as the decomposition's
    normalised frame gives them.
    """
    return _face_moments(np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces),
                         np.asarray(origin, dtype=np.float64),
                         float(scale), DUNAVANT4_POINTS, DUNAVANT4_WEIGHTS, MONOMIALS)


def clean_local_face_moments(mesh, origin, scale):
    """
    Return every face's 35 moments about its own centroid, and the centroids.

    ``mesh`` : ``meshes.CleanMesh``; ``origin`` (3,) float64 metres and ``scale`` (float,
    metres > 0): the normalised frame ``x' = (x - origin) / scale``. Returns ``(moments (m,
    35) float64, centroids (m, 3) float64)``: row f holds ``int_T (x' - c'_f)^a ... dA'``
    (dimensionless, as :func:`face_moments`), ``c'_f`` the face's centroid in that frame.
    Taken about the face itself, the moments keep their digits however far the face lies
    from the origin (``clustering.greedy_clustering``'s ``centroids``).
    """
    return _local_face_moments(np.ascontiguousarray(mesh.vertices),
                               np.ascontiguousarray(mesh.faces),
                               np.asarray(origin, dtype=np.float64), float(scale),
                               DUNAVANT4_POINTS, DUNAVANT4_WEIGHTS, MONOMIALS)


def clean_region_moments(mesh, labels, origins, scales):
    """
    Return :func:`region_moments` of a cleaned mesh with labels the decomposition made.

    ``labels`` (m,) int64 in ``[0, R)``, ``origins`` (R, 3) float64 metres, ``scales`` (R,)
    float64 metres > 0: the region frames of ``decomposition.fit_regions``.
    """
    return _region_moments(np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces),
                           np.ascontiguousarray(labels, np.int64),
                           np.ascontiguousarray(origins, np.float64),
                           np.ascontiguousarray(scales, np.float64), DUNAVANT4_POINTS,
                           DUNAVANT4_WEIGHTS, MONOMIALS)


def _checked_mesh(vertices, faces):
    """Return contiguous float64 vertices and int64 faces, checked so the kernels stay in range."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ParameterError(f'vertices must have shape (n, 3), got {v.shape}')
    if f.ndim != 2 or f.shape[1] != 3:
        raise ParameterError(f'faces must have shape (m, 3), got {f.shape}')
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ParameterError(
            f'face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]; pass the '
            f'faces of these vertices (e.g. of a CleanMesh)')
    return v, f


def region_moments(vertices, faces, labels, origins, scales):
    """
    Return the summed moments of face groups, each in its own centred, scaled frame.

    Parameters
    ----------
    vertices
        (n, 3) float64, metres
    faces
        (m, 3) int64
    labels
        (m,) int64, group of every face, 0 <= label < R
    origins
        (R, 3) float64, metres, frame origin of every group
    scales
        (R,) float64, metres, frame scale of every group

    Returns
    -------
    (R, 35) float64, moments as in :func:`face_moments`, summed per group.

    """
    v, f = _checked_mesh(vertices, faces)
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    org = np.ascontiguousarray(origins, dtype=np.float64)
    sca = np.ascontiguousarray(scales, dtype=np.float64)
    if org.ndim != 2 or org.shape[1] != 3 or sca.shape != (len(org),):
        raise ParameterError(
            f'origins must have shape (R, 3) and scales (R,), got {org.shape} and {sca.shape}')
    if lab.shape != (len(f),):
        raise ParameterError(f'labels must have shape ({len(f)},) (one per face), got {lab.shape}')
    if lab.size and (lab.min() < 0 or lab.max() >= len(org)):
        raise ParameterError(
            f'labels must lie in [0, {len(org)}) (one origin and scale per group), got '
            f'[{lab.min()}, {lab.max()}]')
    if not (np.all(np.isfinite(org)) and np.all(np.isfinite(sca)) and np.all(sca > 0.0)):
        raise ParameterError('origins must be finite and scales finite and > 0 m')
    return _region_moments(v, f, lab, org, sca, DUNAVANT4_POINTS, DUNAVANT4_WEIGHTS, MONOMIALS)


def taubin_matrices(moments):
    """
    Return the Taubin matrices of Eq. 3-4 built from 35 moments.

    Parameters
    ----------
    moments
        (35,) float64, as returned by :func:`face_moments` (summed over a region)

    Returns
    -------
    (M, V): two (10, 10) float64 symmetric matrices, ``M = int p p^T dA`` and
    ``V = int Dp Dp^T dA`` in the frame of the moments.

    """
    mom = np.asarray(moments, dtype=np.float64)
    if mom.shape != (N_MOMENTS,):
        raise ValueError(f'moments must have shape ({N_MOMENTS},), got {mom.shape}')
    big_m = mom[M_INDEX]
    big_v = np.einsum('ijd,ijd->ij', V_COEF, mom[V_INDEX])
    return big_m, big_v
