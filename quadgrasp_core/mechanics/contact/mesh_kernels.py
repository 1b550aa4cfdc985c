"""
The numba kernels of the mesh contact model (``contact.mesh.MeshContact``).

``nb_pad_rays`` builds the rays of a grid of cells on each pad; ``nb_integrate_pads`` integrates
the sampled gaps of each pad into its patch (first touch, area, load, pressure centroid and
torsional moment), pad by pad with the operations of the array formulation they replaced
(``test_contact`` checks them against it); ``nb_integrate_pads_at_load`` presses each pad to a
given load instead of a given depth. Arrays are float64 and C-contiguous; lengths in m.
"""

import math

import numba
import numpy as np
from quadgrasp_core.mechanics.contact.depth_steps import DEPTH_ITERATIONS, LOAD_TOLERANCE
from quadgrasp_core.mechanics.contact.depth_steps import nb_bracketed, nb_first_depth
from quadgrasp_core.mechanics.contact.depth_steps import nb_next_depth

# Sub-cells per side of the pad cells that the boundary of a mesh patch crosses.
_EDGE_SUBCELLS = 4
# Block size of numpy's pairwise summation (``PW_BLOCKSIZE``), which ``_nb_pairwise_sum``
# reproduces so that the patch areas are the sums ``np.sum`` gives.
_PAIRWISE_BLOCK = 128
# Depth of ``_nb_pairwise_sum``'s stack: runs of up to 2^64 items (each level halves a run).
_PAIRWISE_STACK = 64


@numba.njit(cache=True, nogil=True, inline='always')
def _nb_sign(x):
    """Return -1.0, 0.0 or 1.0 by the sign of ``x`` (NaN for NaN, as ``np.sign``)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return math.nan


@numba.njit(cache=True, nogil=True, inline='always')
def _nb_limited_slope(backward, forward):
    """
    Return the monotonised-central limited slope of two one-sided differences (NaN-aware).

    In smooth parts this is the central difference (second order); at a step (a surface edge)
    the smaller side wins, so the step is not smeared over the neighbouring cells. Where one side
    is missing (NaN: pad border, a ray that missed) the other side is used; neither: 0.
    """
    back_ok = np.isfinite(backward)
    fwd_ok = np.isfinite(forward)
    if back_ok and fwd_ok:
        if _nb_sign(backward) == _nb_sign(forward):
            central = 0.5 * (backward + forward)
            slope = _nb_sign(central) * min(abs(central),
                                            2.0 * min(abs(backward), abs(forward)))
        else:
            slope = 0.0
    elif back_ok:
        slope = backward
    elif fwd_ok:
        slope = forward
    else:
        slope = 0.0
    return slope if np.isfinite(slope) else 0.0


@numba.njit(cache=True, nogil=True, inline='always')
def _nb_curvature(backward, forward):
    """
    Return the second difference of a cell from its one-sided differences where smooth.

    Used only where both one-sided differences exist, have the same sign and differ by less
    than a factor of four (a smooth slope); zero elsewhere (pad border, misses, steps at
    surface edges, extrema).
    """
    if not (np.isfinite(backward) and np.isfinite(forward)):
        return 0.0
    small = min(abs(backward), abs(forward))
    large = max(abs(backward), abs(forward))
    if _nb_sign(backward) == _nb_sign(forward) and 4.0 * small >= large:
        curvature = forward - backward
        return curvature if np.isfinite(curvature) else 0.0
    return 0.0


@numba.njit(cache=True, nogil=True)
def _nb_box_positive_part(value, half_x, half_z):
    """
    Return the cell fraction where a linear field is positive, and the mean of its positive part.

    The field over a cell is ``value + X + Z`` with X, Z uniform on ``[-half_x, half_x]`` and
    ``[-half_z, half_z]`` (half the change across the cell along each side). Cells entirely
    above zero get (1, value), cells entirely below (0, 0); for the cells the zero line crosses
    the result is exact for a linear field: the mixed second difference of ``max(0, t)^2 / 2``
    and ``max(0, t)^3 / 6`` over the cell's corners.
    """
    spread = half_x + half_z
    if value - spread >= 0.0:
        return 1.0, value
    if not (value + spread > 0.0):
        return 0.0, 0.0
    scale = abs(value) + spread
    hx = max(half_x, 1e-4 * scale)
    hz = max(half_z, 1e-4 * scale)
    f2 = 0.0
    f3 = 0.0
    for corner in range(4):
        if corner == 0:
            sign, shift = 1.0, hx + hz
        elif corner == 1:
            sign, shift = -1.0, hx - hz
        elif corner == 2:
            sign, shift = -1.0, hz - hx
        else:
            sign, shift = 1.0, -hx - hz
        t = max(value + shift, 0.0)
        t2 = t * t
        f2 += sign * t2
        f3 += sign * (t2 * t)
    norm = 4.0 * hx * hz
    return min(max(f2 / (2.0 * norm), 0.0), 1.0), max(f3 / (6.0 * norm), 0.0)


@numba.njit(cache=True, nogil=True)
def _nb_block_sum(values, lo, n):
    """Return the sum of ``values[lo:lo + n]``, n <= ``_PAIRWISE_BLOCK``, in numpy's order."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += values[lo + i]
        return total
    r0, r1, r2, r3 = values[lo], values[lo + 1], values[lo + 2], values[lo + 3]
    r4, r5, r6, r7 = values[lo + 4], values[lo + 5], values[lo + 6], values[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += values[lo + i]
        r1 += values[lo + i + 1]
        r2 += values[lo + i + 2]
        r3 += values[lo + i + 3]
        r4 += values[lo + i + 4]
        r5 += values[lo + i + 5]
        r6 += values[lo + i + 6]
        r7 += values[lo + i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += values[lo + i]
        i += 1
    return total


@numba.njit(cache=True, nogil=True)
def _nb_pairwise_sum(values, lo, n):
    """
    Return the sum of ``values[lo:lo + n]`` in numpy's pairwise order (``np.sum``).

    numpy splits a run longer than ``_PAIRWISE_BLOCK`` in two (the first part a multiple of 8)
    and adds the parts' sums; the recursion is unrolled on a stack here (numba's cached
    machine code does not link self-recursive functions reliably).
    """
    if n <= _PAIRWISE_BLOCK:
        return _nb_block_sum(values, lo, n)
    depth = _PAIRWISE_STACK
    starts = np.empty(depth, dtype=np.int64)
    sizes = np.empty(depth, dtype=np.int64)
    states = np.empty(depth, dtype=np.int64)   # 0: left to do, 1: right to do, 2: both done
    lefts = np.empty(depth)
    top = 0
    starts[0], sizes[0], states[0] = lo, n, 0
    result = 0.0
    while top >= 0:
        start, size = starts[top], sizes[top]
        if size <= _PAIRWISE_BLOCK:
            result = _nb_block_sum(values, start, size)
            top -= 1
            continue
        half = size // 2
        half -= half % 8
        if states[top] == 0:
            states[top] = 1
            top += 1
            starts[top], sizes[top], states[top] = start, half, 0
        elif states[top] == 1:
            lefts[top] = result
            states[top] = 2
            top += 1
            starts[top], sizes[top], states[top] = start + half, size - half, 0
        else:
            result = lefts[top] + result
            top -= 1
    return result


@numba.njit(cache=True, nogil=True)
def _nb_refined_minimum(gap):
    """
    Return the smallest gap of one pad, refined between samples.

    The first touch of a curved surface usually falls between sample centres, where the sampled
    minimum overestimates it by up to ``k h^2 / 4``. A quadratic through the 3 x 3 samples around
    the smallest one gives the minimum between them (kept within that sample's cell). At the pad
    border the gap is extrapolated linearly to the pad's edge (a pad tilted against the surface
    first touches with its edge). Next to a miss, or where the quadratic is not convex, the
    sampled minimum is used.

    Parameters
    ----------
    gap : (nx, nz) float64, metres
        Sampled gaps of one pad (inf: no surface).

    Returns
    -------
    float, metres
        Refined smallest gap (0.0 for a pad without any hit).

    """
    nx, nz = gap.shape
    best = math.inf
    i = 0
    j = 0
    for a in range(nx):
        for c in range(nz):
            if np.isfinite(gap[a, c]) and gap[a, c] < best:
                best = gap[a, c]
                i = a
                j = c
    g0 = best

    def near(da, dc):
        a, c = i + da, j + dc
        if a < 0 or a >= nx or c < 0 or c >= nz or not np.isfinite(gap[a, c]):
            return math.inf
        return gap[a, c]

    value = g0
    # Border samples: extrapolate half a cell outwards along each border axis.
    for side in range(4):
        if side == 0:
            at_border, inner = i == 0, near(1, 0)
        elif side == 1:
            at_border, inner = i == nx - 1, near(-1, 0)
        elif side == 2:
            at_border, inner = j == 0, near(0, 1)
        else:
            at_border, inner = j == nz - 1, near(0, -1)
        rise = inner - g0
        if at_border and np.isfinite(rise) and rise > 0.0:
            value -= 0.5 * rise
    # Interior samples: the vertex of the quadratic through the 3 x 3 neighbourhood.
    interior = 0 < i < nx - 1 and 0 < j < nz - 1
    if interior:
        for da in range(-1, 2):
            for dc in range(-1, 2):
                if not np.isfinite(near(da, dc)):
                    interior = False
    if interior:
        c = g0
        gx = 0.5 * (near(1, 0) - near(-1, 0))
        gz = 0.5 * (near(0, 1) - near(0, -1))
        hxx = near(1, 0) - 2.0 * c + near(-1, 0)
        hzz = near(0, 1) - 2.0 * c + near(0, -1)
        hxz = 0.25 * (near(1, 1) - near(1, -1) - near(-1, 1) + near(-1, -1))
        det = hxx * hzz - hxz * hxz
        if hxx > 0.0 and det > 0.0:
            step_x = min(max(-(hzz * gx - hxz * gz) / det, -0.5), 0.5)
            step_z = min(max(-(hxx * gz - hxz * gx) / det, -0.5), 0.5)
            vertex = (c + gx * step_x + gz * step_z
                      + 0.5 * (hxx * (step_x * step_x) + 2.0 * hxz * step_x * step_z
                               + hzz * (step_z * step_z)))
            value = vertex if math.isnan(vertex) else min(c, vertex)
        else:
            value = c
    return value if np.isfinite(value) else 0.0


@numba.njit(cache=True, nogil=True, error_model='numpy')
def _nb_integrate_pad(g, lift, gx, gz, hx, hz, depth, sub, work, sub_frac, sub_load):
    """
    Return ``(hit, area, load, cx, cz, torsion)`` of one pad pressed ``depth`` past first touch.

    ``g`` (nx, nz) are the pad's gaps, ``lift`` its refined smallest gap
    (``_nb_refined_minimum``); ``sub``, ``work`` (6, nx, nz), ``sub_frac`` and ``sub_load``
    are scratch arrays (``nb_integrate_pads``). The outputs are those of ``nb_integrate_pads``
    for the pad.
    """
    nx, nz = g.shape
    n_sub = _EDGE_SUBCELLS * _EDGE_SUBCELLS
    field = work[0]
    value = work[1]
    slope_x = work[2]
    slope_z = work[3]
    frac = work[4]
    mean = work[5]
    cell = hx * hz
    hit = False
    for a in range(nx):
        for c in range(nz):
            if np.isfinite(g[a, c]):
                hit = True
                field[a, c] = depth - (g[a, c] - lift)
                value[a, c] = field[a, c]
            else:
                field[a, c] = math.nan
                value[a, c] = -1.0
    for a in range(nx):
        for c in range(nz):
            f = field[a, c]
            back = f - field[a - 1, c] if a > 0 else math.nan
            fwd = field[a + 1, c] - f if a < nx - 1 else math.nan
            slope_x[a, c] = _nb_limited_slope(back, fwd)
            back = f - field[a, c - 1] if c > 0 else math.nan
            fwd = field[a, c + 1] - f if c < nz - 1 else math.nan
            slope_z[a, c] = _nb_limited_slope(back, fwd)
            if np.isfinite(g[a, c]):
                frac[a, c], mean[a, c] = _nb_box_positive_part(
                    value[a, c], 0.5 * abs(slope_x[a, c]), 0.5 * abs(slope_z[a, c]))
            else:
                frac[a, c] = 0.0
                mean[a, c] = 0.0
    # Second-order correction of the cell means of a fully penetrated field: the mean of a
    # quadratic over a cell exceeds its centre value by (f_xx h_x^2 + f_zz h_z^2) / 24,
    # applied along an axis only where the cell and both neighbours along it are full.
    for a in range(nx):
        for c in range(nz):
            correction = 0.0
            if 0 < a < nx - 1:
                if frac[a - 1, c] >= 1.0 and frac[a, c] >= 1.0 and frac[a + 1, c] >= 1.0:
                    correction += (field[a - 1, c] - 2.0 * field[a, c]
                                   + field[a + 1, c]) / 24.0
            if 0 < c < nz - 1:
                if frac[a, c - 1] >= 1.0 and frac[a, c] >= 1.0 and frac[a, c + 1] >= 1.0:
                    correction += (field[a, c - 1] - 2.0 * field[a, c]
                                   + field[a, c + 1]) / 24.0
            mean[a, c] = mean[a, c] + correction
    # Cells the patch boundary crosses: sub-cells of the field's quadratic model (slope
    # plus smooth second differences) for their area and load.
    for a in range(nx):
        for c in range(nz):
            if not (np.isfinite(g[a, c]) and 0.0 < frac[a, c] < 1.0):
                continue
            f = field[a, c]
            cxx = _nb_curvature(f - field[a - 1, c] if a > 0 else math.nan,
                                field[a + 1, c] - f if a < nx - 1 else math.nan)
            czz = _nb_curvature(f - field[a, c - 1] if c > 0 else math.nan,
                                field[a, c + 1] - f if c < nz - 1 else math.nan)
            sx = slope_x[a, c]
            sz = slope_z[a, c]
            for p in range(_EDGE_SUBCELLS):
                ox = sub[p]
                for q in range(_EDGE_SUBCELLS):
                    oz = sub[q]
                    f_sub = (value[a, c] + sx * ox + sz * oz
                             + 0.5 * (cxx * (ox * ox) + czz * (oz * oz)))
                    part, m = _nb_box_positive_part(
                        f_sub, 0.5 * abs(sx + cxx * ox) / _EDGE_SUBCELLS,
                        0.5 * abs(sz + czz * oz) / _EDGE_SUBCELLS)
                    sub_frac[p * _EDGE_SUBCELLS + q] = part
                    sub_load[a, c, p * _EDGE_SUBCELLS + q] = m / n_sub * cell
            frac[a, c] = _nb_pairwise_sum(sub_frac, 0, n_sub) / n_sub
            mean[a, c] = math.nan  # marks an edge cell for the sums below
    area = _nb_pairwise_sum(frac.ravel(), 0, nx * nz) * cell
    # Load and its first moments: the inner cells, then the edge cells' sub-cells.
    sum_l = 0.0
    sum_x = 0.0
    sum_z = 0.0
    for sweep in range(2):
        for a in range(nx):
            for c in range(nz):
                if sweep == 0 and mean[a, c] > 0.0:
                    load = mean[a, c] * cell
                    sum_l += load
                    sum_x += load * gx[a, c]
                    sum_z += load * gz[a, c]
                elif sweep == 1 and math.isnan(mean[a, c]):
                    for p in range(_EDGE_SUBCELLS):
                        px = gx[a, c] + hx * sub[p]
                        for q in range(_EDGE_SUBCELLS):
                            load = sub_load[a, c, p * _EDGE_SUBCELLS + q]
                            sum_l += load
                            sum_x += load * px
                            sum_z += load * (gz[a, c] + hz * sub[q])
    mx = sum_x / sum_l
    mz = sum_z / sum_l
    moment = 0.0
    for sweep in range(2):
        for a in range(nx):
            for c in range(nz):
                if sweep == 0 and mean[a, c] > 0.0:
                    moment += mean[a, c] * cell * math.hypot(gx[a, c] - mx, gz[a, c] - mz)
                elif sweep == 1 and math.isnan(mean[a, c]):
                    for p in range(_EDGE_SUBCELLS):
                        px = gx[a, c] + hx * sub[p]
                        for q in range(_EDGE_SUBCELLS):
                            pz = gz[a, c] + hz * sub[q]
                            moment += (sub_load[a, c, p * _EDGE_SUBCELLS + q]
                                       * math.hypot(px - mx, pz - mz))
    return hit, area, sum_l, mx, mz, moment


@numba.njit(cache=True, nogil=True)
def _nb_pad_outputs(k):
    """Return the per-pad output arrays of the integration kernels (``nb_integrate_pads``)."""
    return (np.empty(k), np.zeros(k, dtype=np.bool_), np.empty(k), np.empty(k), np.empty(k),
            np.empty(k), np.empty(k))


@numba.njit(cache=True, nogil=True, error_model='numpy')
def nb_integrate_pads(gap, gx, gz, hx, hz, depth):
    """
    Return the touch offsets and the patch integrals of ``k`` pads (``mesh._integrate_pads``).

    ``gap``, ``gx``, ``gz``, ``hx``, ``hz`` and ``depth`` are those of ``mesh._integrate_pads``.

    Returns
    -------
    touch : (k,) float64, metres
        Refined smallest gap (the pad's advance to first touch).
    hit : (k,) bool
        Whether any ray of the pad met the surface.
    area : (k,) float64, m^2
        Patch area.
    load : (k,) float64, m^3
        Integral of the penetration (the normal force over the stiffness).
    cx, cz : (k,) float64, metres
        Pressure centroid in the pad's (width, length) coordinates (NaN for zero load).
    torsion : (k,) float64, m^4
        Integral of the penetration times the distance from the centroid.

    The cells are processed in the order and with the operations of the array formulation
    it replaced (``test_contact`` keeps it as the reference), so the results are the same (bit
    for bit on the shared scans): loads accumulate over the pad's fully inner cells in
    row-major order, then over the sub-cells of the cells the patch boundary crosses; the
    areas are summed in numpy's pairwise order.

    """
    k, nx, nz = gap.shape
    sub, work, sub_frac, sub_load = _nb_scratch(nx, nz)
    touch, hit_any, area, total, cx, cz, torsion = _nb_pad_outputs(k)
    for pad in range(k):
        g = gap[pad]
        lift = _nb_refined_minimum(g)
        touch[pad] = lift
        (hit_any[pad], area[pad], total[pad], cx[pad], cz[pad],
         torsion[pad]) = _nb_integrate_pad(g, lift, gx, gz, hx, hz, depth, sub, work,
                                           sub_frac, sub_load)
    return touch, hit_any, area, total, cx, cz, torsion


@numba.njit(cache=True, nogil=True, error_model='numpy')
def nb_integrate_pads_at_load(gap, gx, gz, hx, hz, max_depth, target):
    """
    Return the patch integrals of ``k`` pads each pressed until its load is ``target``.

    ``gap``, ``gx``, ``gz``, ``hx``, ``hz`` are those of ``nb_integrate_pads``; ``max_depth``
    (m) is the deepest a pad is pressed, ``target`` (m^3) the load sought (the normal force
    over the stiffness). Per pad the depth ``d`` in ``(0, max_depth]`` with ``load(d) =
    target`` is found by Newton's method on the integration itself (the load's derivative in
    the depth is the patch area), kept inside a shrinking bracket (bisection where a step
    leaves it), from the power-law guess of the load and area at ``max_depth``; it stops at a
    relative load error of ``LOAD_TOLERANCE``. A pad whose load at ``max_depth`` is at most
    ``target`` (the layer bottoms out) keeps ``max_depth``.

    Returns
    -------
    touch, hit, area, load, cx, cz, torsion
        As ``nb_integrate_pads``, at each pad's depth.
    depth : (k,) float64, metres
        The depth of each pad.

    """
    k, nx, nz = gap.shape
    sub, work, sub_frac, sub_load = _nb_scratch(nx, nz)
    touch, hit_any, area, total, cx, cz, torsion = _nb_pad_outputs(k)
    depths = np.empty(k)
    for pad in range(k):
        g = gap[pad]
        lift = _nb_refined_minimum(g)
        touch[pad] = lift
        d = max_depth
        hit, a, load, mx, mz, moment = _nb_integrate_pad(g, lift, gx, gz, hx, hz, d, sub,
                                                         work, sub_frac, sub_load)
        if hit and load > target and a > 0.0:
            lo = 0.0
            hi = max_depth
            best = (abs(load - target), d, a, load, mx, mz, moment)
            # The load's derivative in the depth is the patch area.
            step = nb_first_depth(d, a, load, target)
            for _ in range(DEPTH_ITERATIONS):
                step = nb_bracketed(step, lo, hi)
                if not (lo < step < hi):
                    break
                d = step
                hit, a, load, mx, mz, moment = _nb_integrate_pad(
                    g, lift, gx, gz, hx, hz, d, sub, work, sub_frac, sub_load)
                error = abs(load - target)
                if error < best[0]:
                    best = (error, d, a, load, mx, mz, moment)
                if error <= LOAD_TOLERANCE * target:
                    break
                lo, hi, step = nb_next_depth(d, a, load, target, lo, hi)
            _, d, a, load, mx, mz, moment = best
        hit_any[pad] = hit
        depths[pad] = d
        area[pad] = a
        total[pad] = load
        cx[pad] = mx
        cz[pad] = mz
        torsion[pad] = moment
    return touch, hit_any, area, total, cx, cz, torsion, depths


@numba.njit(cache=True, nogil=True)
def _nb_scratch(nx, nz):
    """Return the scratch arrays of ``_nb_integrate_pad`` for pads of nx x nz cells."""
    n_sub = _EDGE_SUBCELLS * _EDGE_SUBCELLS
    sub = np.empty(_EDGE_SUBCELLS)
    for a in range(_EDGE_SUBCELLS):
        sub[a] = (a + 0.5) / _EDGE_SUBCELLS - 0.5
    return sub, np.empty((6, nx, nz)), np.empty(n_sub), np.empty((nx, nz, n_sub))


@numba.njit(cache=True, nogil=True)
def nb_pad_rays(centers, normals, e1, e2, gx, gz, search):
    """
    Return the rays of ``k`` pads: origins and directions (k nx nz, 3), one per cell.

    Parameters
    ----------
    centers, normals, e1, e2 : (k, 3) float64
        Pad centres (m), normals (unit, into the object) and in-plane axes (unit).
    gx, gz : (nx, nz) float64, metres
        Cell-centre coordinates along the pad's width and length axes.
    search : float, metres
        The rays start this far behind the pad plane.

    Returns
    -------
    origins : (k nx nz, 3) float64, metres
        ``centre + gx e1 + gz e2 - search normal``, pad by pad, cells in row-major order.
    directions : (k nx nz, 3) float64, unit
        The pad normals.

    """
    k = centers.shape[0]
    nx, nz = gx.shape
    origins = np.empty((k * nx * nz, 3))
    directions = np.empty((k * nx * nz, 3))
    ray = 0
    for pad in range(k):
        for a in range(nx):
            for c in range(nz):
                for j in range(3):
                    origins[ray, j] = ((centers[pad, j] + gx[a, c] * e1[pad, j]
                                        + gz[a, c] * e2[pad, j]) - search * normals[pad, j])
                    directions[ray, j] = normals[pad, j]
                ray += 1
    return origins, directions
