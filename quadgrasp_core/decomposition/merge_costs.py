"""
The cost of merging two face clusters, computed in the union's own frame (numba kernels).

Every cluster carries its 35 moments about its own area centroid (in the object's frame of
unit diagonal) and that centroid. A merge cost is evaluated in the union's frame: its
centroid, scaled to its RMS radius; the children's moments are moved there exactly (binomial
translation), the fits are made there and the cost is brought back to the object's units. The
frame follows the clusters, not the mesh's axes or origin, so a rigid motion of the mesh
changes the costs by round-off of the clusters' own size only. The translations are
``fitting.nb_shift_moments``'s unrolled kernels (``shift_unrolled``). Derivation and
measurements: ``docs/decomposition.md``, "Frame-free merge costs".
"""

import math

import numba
import numpy as np
from quadgrasp_core.decomposition.fitting import nb_plane_fit, nb_plane_pair_measure
from quadgrasp_core.decomposition.fitting import nb_plane_residual, nb_quadric_residual
from quadgrasp_core.decomposition.fitting import nb_taubin_smallest
from quadgrasp_core.decomposition.moments import MONOMIAL_INDEX, MONOMIALS
from quadgrasp_core.decomposition.translation import nb_shift_moments
from quadgrasp_core.decomposition.translation import SHIFT_TERMS, SHIFT_TERMS_LOW

# Smallest merged cluster (faces) for which the quadric is solved: two triangles always lie
# exactly on the pair of their planes, which is rejected.
MIN_QUADRIC_FACES = 3

# Merge costs are rounded to this many steps per binary octave (relative 6e-8) before the heap
# compares them, so that merges of equal cost up to round-off (the mirror images of a
# symmetric mesh) tie exactly and go by edge id: the order then does not depend on the
# mesh's frame (docs/decomposition.md, "Frame-free scale and merge order").
COST_STEPS = 2 ** 24
# ... and to multiples of this below (a mean squared distance in the frame of unit diagonal:
# an RMS distance of 3e-7 of the diagonal), where round-off is larger than the relative step.
COST_FLOOR = 1e-13

_I_XX = MONOMIAL_INDEX[2, 0, 0]
_I_YY = MONOMIAL_INDEX[0, 2, 0]
_I_ZZ = MONOMIAL_INDEX[0, 0, 2]
# The moments of degree <= 2 (a plane fit's) come first.
LOW_MOMENTS = int(np.count_nonzero(MONOMIALS.sum(axis=1) <= 2))


@numba.njit(cache=True, nogil=True)
def opposed_sides(sides, a, b):
    """
    Return True when the union of clusters a and b covers both sides of a thin plate.

    ``sides`` rows per cluster: area-weighted normal sum (3), area, area-weighted normal
    second moments (xx, yy, zz, xy, yz, zx); the spare last row holds the two thresholds
    (see ``clustering.greedy_clustering``). With unit normals the second moment N has trace =
    area A and its largest eigenvalue L = sum A_i (n_i . e)^2 about the main normal direction
    e: normals mostly along +-e when L >= line * A; the area facing -e is then about
    (L - |S|) / 2 (S the normal sum), two-sided when that is at least ``side`` of A.
    """
    m = sides.shape[0] - 1
    area = sides[a, 3] + sides[b, 3]
    if area <= 0.0:
        return False
    s0 = sides[a, 0] + sides[b, 0]
    s1 = sides[a, 1] + sides[b, 1]
    s2 = sides[a, 2] + sides[b, 2]
    xx = sides[a, 4] + sides[b, 4]
    yy = sides[a, 5] + sides[b, 5]
    zz = sides[a, 6] + sides[b, 6]
    xy = sides[a, 7] + sides[b, 7]
    yz = sides[a, 8] + sides[b, 8]
    zx = sides[a, 9] + sides[b, 9]
    # largest eigenvalue of the symmetric 3x3 [[xx, xy, zx], [xy, yy, yz], [zx, yz, zz]]
    q = (xx + yy + zz) / 3.0
    p1 = xy * xy + yz * yz + zx * zx
    p2 = (xx - q) ** 2 + (yy - q) ** 2 + (zz - q) ** 2 + 2.0 * p1
    if p2 <= 0.0:
        return False  # isotropic normals (a sphere)
    p = math.sqrt(p2 / 6.0)
    b00 = (xx - q) / p
    b11 = (yy - q) / p
    b22 = (zz - q) / p
    b01 = xy / p
    b12 = yz / p
    b02 = zx / p
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))
    r = min(max(0.5 * det, -1.0), 1.0)
    largest = q + 2.0 * p * math.cos(math.acos(r) / 3.0)
    if largest < sides[m, 0] * area:
        return False
    return largest - math.sqrt(s0 * s0 + s1 * s1 + s2 * s2) >= 2.0 * sides[m, 1] * area


@numba.njit(cache=True, nogil=True, inline='always')
def rounded(cost):
    """Return a finite positive cost rounded to ``COST_STEPS`` steps per octave."""
    if not (cost > 0.0 and cost < np.inf):
        return cost
    _, exponent = math.frexp(cost)
    step = max(math.ldexp(1.0, exponent) / COST_STEPS, COST_FLOOR)
    return math.floor(cost / step + 0.5) * step


@numba.njit(cache=True, nogil=True)
def spread(mom):
    """Return the second moment ``int |x - c|^2 dA`` of moments taken about their centroid c."""
    return max(mom[_I_XX] + mom[_I_YY] + mom[_I_ZZ], 0.0)


@numba.njit(cache=True, nogil=True)
def union_frame(mom, cen, a, b, g):
    """
    Write the area centroid of clusters a and b to g (3,); return the union's RMS radius.

    ``mom`` (m, 35) are the clusters' moments about their centroids ``cen`` (m, 3); the
    radius follows from the children's second moments by the parallel-axis theorem.
    """
    area_a = mom[a, 0]
    area_b = mom[b, 0]
    area = area_a + area_b
    da = 0.0
    db = 0.0
    for d in range(3):
        g[d] = (area_a * cen[a, d] + area_b * cen[b, d]) / area
        da += (cen[a, d] - g[d]) ** 2
        db += (cen[b, d] - g[d]) ** 2
    # (summed per child, so that a and b give the same bits either way round)
    second = (spread(mom[a]) + area_a * da) + (spread(mom[b]) + area_b * db)
    return math.sqrt(second / area) if second > 0.0 else 1.0


@numba.njit(cache=True, nogil=True)
def quadric_in_frame(v, d, r, out):
    """
    Write the first 9 coefficients of quadric ``v`` (9,) of a frame y in the frame x, y = d + r x.

    ``v`` holds ``[x2, y2, z2, xy, yz, zx, x, y, z]`` (the constant does not enter them):
    A' = r^2 A and b' = r (2 A d + b).
    """
    r2 = r * r
    for k in range(6):
        out[k] = r2 * v[k]
    out[6] = r * (2.0 * v[0] * d[0] + v[3] * d[1] + v[5] * d[2] + v[6])
    out[7] = r * (v[3] * d[0] + 2.0 * v[1] * d[1] + v[4] * d[2] + v[7])
    out[8] = r * (v[5] * d[0] + v[4] * d[1] + 2.0 * v[2] * d[2] + v[8])


@numba.njit(cache=True, nogil=True)
def merge_cost(mom, cen, nfaces, vec, a, b, out_vec, scratch, plane_skip, plane_pair, counters,
               sides):
    """
    Return the rounded cost of merging clusters a and b; write the union's quadric to out_vec.

    The cost is the larger of the two parts' mean squared distances to the union's best fit
    (the Taubin quadric unless a plane pair, else the least-squares plane, whichever is less),
    in the object's frame of unit diagonal. ``vec`` (m, 9) holds every cluster's quadric in
    its own frame (centred, scaled to its RMS radius); ``out_vec`` (9,) receives the union's
    in the union's frame (the warm start of its next solve). ``scratch`` is
    :func:`cost_scratch`'s tuple.
    """
    return rounded(_exact_cost(mom, cen, nfaces, vec, a, b, out_vec, scratch, plane_skip,
                               plane_pair, counters, sides))


@numba.njit(cache=True, nogil=True)
def cost_scratch():
    """Return the scratch arrays of :func:`merge_cost` (a tuple)."""
    return (np.empty(35), np.empty(35), np.empty(35), np.empty(3), np.empty(3), np.empty(3),
            np.empty(10), np.empty((10, 10)), np.empty((10, 10)), np.empty((9, 9)),
            np.empty((9, 9)), np.zeros((9, 9)), np.empty(9))


@numba.njit(cache=True, nogil=True)
def _exact_cost(mom, cen, nfaces, vec, a, b, out_vec, scratch, plane_skip, plane_pair, counters,
                sides):
    work_a, work_b, work_u, g, normal, point, coef, big_m, big_v, mr, vr, chol, work = scratch
    big = a if nfaces[a] >= nfaces[b] else b
    if opposed_sides(sides, a, b):
        for k in range(9):
            out_vec[k] = vec[big, k]
        return np.inf
    s = union_frame(mom, cen, a, b, g)
    quadric = nfaces[a] + nfaces[b] >= MIN_QUADRIC_FACES
    n_terms = SHIFT_TERMS if quadric else SHIFT_TERMS_LOW
    for k in range(3):
        point[k] = g[k] - cen[a, k]
    nb_shift_moments(mom[a], point, s, work_a, n_terms)
    for k in range(3):
        point[k] = g[k] - cen[b, k]
    nb_shift_moments(mom[b], point, s, work_b, n_terms)
    for k in range(35 if quadric else LOW_MOMENTS):
        work_u[k] = work_a[k] + work_b[k]
    counters[0] += 1
    s2 = s * s
    ep = nb_plane_fit(work_u, normal, point) * s2
    ra = nb_plane_residual(work_a, normal, point)
    rb = nb_plane_residual(work_b, normal, point)
    cost = (ra if ra > rb else rb) * s2
    # the larger child's quadric, moved into the union's frame: the solve's warm start
    r_big = math.sqrt(spread(mom[big]) / mom[big, 0])
    if not r_big > 0.0:
        r_big = s
    for k in range(3):
        point[k] = (g[k] - cen[big, k]) / r_big
    quadric_in_frame(vec[big], point, s / r_big, out_vec)
    if not quadric or ep <= plane_skip:
        return cost
    counters[1] += 1
    lam, it = nb_taubin_smallest(work_u, out_vec, coef, big_m, big_v, mr, vr, chol, work)
    counters[2] += it
    if not np.isfinite(lam):
        quadric_in_frame(vec[big], point, s / r_big, out_vec)
        return cost
    # plane-pair test in the union's frame (centred, unit RMS radius), where it does not
    # depend on where the union lies in the object
    if nb_plane_pair_measure(coef) < plane_pair:
        return cost
    qa = nb_quadric_residual(work_a, coef)
    qb = nb_quadric_residual(work_b, coef)
    q = (qa if qa > qb else qb) * s2
    return q if q < cost else cost


@numba.njit(cache=True, nogil=True)
def merge_into(mom, cen, a, b, g, offset, work_a, work_b):
    """Replace cluster a's moments (about its centroid) and centroid by those of a and b."""
    union_frame(mom, cen, a, b, g)
    for k in range(3):
        offset[k] = g[k] - cen[a, k]
    nb_shift_moments(mom[a], offset, 1.0, work_a)
    for k in range(3):
        offset[k] = g[k] - cen[b, k]
    nb_shift_moments(mom[b], offset, 1.0, work_b)
    for k in range(35):
        mom[a, k] = work_a[k] + work_b[k]
    for k in range(3):
        cen[a, k] = g[k]
