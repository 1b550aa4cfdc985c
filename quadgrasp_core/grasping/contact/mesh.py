"""
Contact patches from the mesh itself: rays cast from a grid on the pad, Winkler integration.

This covers any shape, clipping by the pad and imperfect quadric fits (sub-cell accurate area
and force at the patch boundary). The rays go through the object's one ray scene
(``grasping.rays.RayScene``), shared with the pad closing of ``grasping.collision``.
"""

import dataclasses
import math

import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.grasping.contact.patches import ContactPatch, pad_dimensions, positive
from quadgrasp_core.grasping.rays import RayScene

#: Default number of pad cells (along the pad width, along the pad length) of ``mesh_patch``.
DEFAULT_MESH_RESOLUTION = (24, 24)
#: Most cells per pad of ``mesh_patch`` (one ray each): 1024 x 1024.
MAX_MESH_CELLS = 1 << 20
#: Default distance (m) behind and beyond the given pad plane searched for the surface.
DEFAULT_SEARCH_DISTANCE = 0.01
# Sub-cells per side of the pad cells that the boundary of a mesh patch crosses.
_EDGE_SUBCELLS = 4
#: Most rays of the pads handled in one group of ``MeshContact.patches`` (227 pads of 24 x 24
#: cells, 20-40 ms of casting and integration): the groups keep the arrays small.
CONTACT_BATCH_RAYS = 1 << 17
#: Rays of the first group of pads when a deadline is checked (16 pads of 24 x 24 cells, 1-2 ms);
#: later groups hold as many pads as took about ``errors.BATCH_SECONDS`` at the rate so far.
CONTACT_FIRST_RAYS = 1 << 13
# Block size of numpy's pairwise summation (``PW_BLOCKSIZE``), which ``_nb_pairwise_sum``
# reproduces so that the patch areas are the sums ``np.sum`` gives.
_PAIRWISE_BLOCK = 128
# Depth of ``_nb_pairwise_sum``'s stack: runs of up to 2^64 items (each level halves a run).
_PAIRWISE_STACK = 64


# ---------------------------------------------------------------------------------------------
# numba kernels of the patch integration (``_integrate_pads``)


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
def _nb_integrate_pads(gap, gx, gz, hx, hz, depth):
    """
    Return the touch offsets and the patch integrals of ``k`` pads (``_integrate_pads``).

    ``gap``, ``gx``, ``gz``, ``hx``, ``hz`` and ``depth`` are those of ``_integrate_pads``.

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
    n_sub = _EDGE_SUBCELLS * _EDGE_SUBCELLS
    sub = np.empty(_EDGE_SUBCELLS)
    for a in range(_EDGE_SUBCELLS):
        sub[a] = (a + 0.5) / _EDGE_SUBCELLS - 0.5
    touch = np.empty(k)
    hit_any = np.zeros(k, dtype=np.bool_)
    area = np.empty(k)
    total = np.empty(k)
    cx = np.empty(k)
    cz = np.empty(k)
    torsion = np.empty(k)
    field = np.empty((nx, nz))
    value = np.empty((nx, nz))
    slope_x = np.empty((nx, nz))
    slope_z = np.empty((nx, nz))
    frac = np.empty((nx, nz))
    mean = np.empty((nx, nz))
    sub_frac = np.empty(n_sub)
    sub_load = np.empty((nx, nz, n_sub))
    cell = hx * hz
    for pad in range(k):
        g = gap[pad]
        lift = _nb_refined_minimum(g)
        touch[pad] = lift
        for a in range(nx):
            for c in range(nz):
                if np.isfinite(g[a, c]):
                    hit_any[pad] = True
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
        area[pad] = _nb_pairwise_sum(frac.ravel(), 0, nx * nz) * cell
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
        total[pad] = sum_l
        cx[pad] = mx
        cz[pad] = mz
        torsion[pad] = moment
    return touch, hit_any, area, total, cx, cz, torsion


@numba.njit(cache=True, nogil=True)
def _nb_pad_rays(centers, normals, e1, e2, gx, gz, search):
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


@dataclasses.dataclass(frozen=True, eq=False)
class PatchArrays:
    """
    The contact patches of ``k`` pads as arrays (the fields of ``ContactPatch``, world frame).

    Attributes
    ----------
    in_contact : (k,) bool
        False where the pad touches nothing within the search range.
    area : (k,) float64, m^2
        Patch areas (0 where not in contact).
    normal_force : (k,) float64, N
        Winkler normal forces (0 where not in contact).
    e_n, e_n_ciocarlie : (k,) float64, metres
        Stress-based and Ciocarlie's torsional eccentricities (NaN where not in contact).
    centroid : (k, 3) float64, metres
        Pressure centroids on the pad planes at first touch (NaN where not in contact).
    normal : (k, 3) float64, unit
        Pad normals, into the object.
    max_pressure : (k,) float64, Pa
        Stiffness times the indentation (0 where not in contact).

    """

    in_contact: np.ndarray
    area: np.ndarray
    normal_force: np.ndarray
    e_n: np.ndarray
    e_n_ciocarlie: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    max_pressure: np.ndarray

    def __len__(self):
        """Return the number of pads."""
        return len(self.in_contact)

    @classmethod
    def concatenate(cls, parts):
        """Return the pads of ``parts`` (a sequence of PatchArrays) in order (none: no pads)."""
        if not parts:
            return cls(np.zeros(0, dtype=bool), *(np.zeros(0) for _ in range(4)),
                       np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
        if len(parts) == 1:
            return parts[0]
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts])
                     for f in dataclasses.fields(cls)))

    def patches(self):
        """Return the pads as a list of ``ContactPatch`` (``method = 'mesh'``)."""
        result = []
        nan3 = np.full(3, np.nan)
        for i, (touching, area, force, e_n, e_c, pressure) in enumerate(zip(
                self.in_contact.tolist(), self.area.tolist(), self.normal_force.tolist(),
                self.e_n.tolist(), self.e_n_ciocarlie.tolist(), self.max_pressure.tolist())):
            if touching:
                result.append(ContactPatch(
                    area=area, normal_force=force, e_n=e_n, e_n_ciocarlie=e_c,
                    centroid=self.centroid[i], normal=self.normal[i], max_pressure=pressure,
                    method='mesh', shape='mesh', in_contact=True))
            else:
                result.append(ContactPatch(
                    area=0.0, normal_force=0.0, e_n=math.nan, e_n_ciocarlie=math.nan,
                    centroid=nan3, normal=self.normal[i], max_pressure=0.0, method='mesh',
                    shape='none', in_contact=False))
        return result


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
    PatchArrays

    """
    touch, hit, area, load, cx, cz, torsion = _nb_integrate_pads(
        np.ascontiguousarray(gap, dtype=np.float64), np.ascontiguousarray(gx, dtype=np.float64),
        np.ascontiguousarray(gz, dtype=np.float64), float(hx), float(hz), float(depth))
    contact = hit & (load > 0.0) & (area > 0.0)
    nan = np.full(len(gap), np.nan)
    with np.errstate(invalid='ignore', divide='ignore'):
        centroid = (centers + touch[:, None] * normals + cx[:, None] * e1
                    + cz[:, None] * e2)
        e_n = torsion / load
    return PatchArrays(
        in_contact=contact, area=np.where(contact, area, 0.0),
        normal_force=np.where(contact, load * stiffness, 0.0),
        e_n=np.where(contact, e_n, nan),
        e_n_ciocarlie=np.where(contact, 8.0 / 15.0 * np.sqrt(area / math.pi), nan),
        centroid=np.where(contact[:, None], centroid, np.nan), normal=normals.copy(),
        max_pressure=np.where(contact, stiffness * depth, 0.0))


class MeshContact:
    """
    Mesh-based contact patches of pads pressed into one mesh, queried in batches.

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
    quadratic model for area, load, centroid and torsional moment. The rays are built and their
    distances and the integrals computed by numba kernels (``_nb_pad_rays``,
    ``rays._nb_plane_distances``, ``_nb_integrate_pads``), pad by pad with the operations of
    the array formulation they replaced (the same values; ``test_contact``).

    Accuracy (tests): spheres of radius 10-80 mm meshed with 81920 faces, 2 mm indentation,
    24 x 24 cells: area, force and e_n within 1 % of the exact spherical-cap integrals (within
    0.3 % from radius 20 mm up); a linear penetration field (a plane, also inclined to the pad)
    is integrated exactly.

    Parameters
    ----------
    scene : grasping.rays.RayScene
        The object's ray scene (shared with the pad closing of ``grasping.collision``).

    """

    def __init__(self, scene):
        if not isinstance(scene, RayScene):
            raise ParameterError(
                f'MeshContact needs a grasping.rays.RayScene, got {type(scene).__name__}; build '
                'one with RayScene(vertices, faces)')
        self.scene = scene

    @property
    def backend(self):
        """Return the name of the ray intersector in use (``'embree'`` or ``'trimesh'``)."""
        return self.scene.backend

    def patches(self, pad_centers, pad_normals, pad_xs, pad_size, indentation, stiffness,
                resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
                deadline=None):
        """
        Return the contact patches of several pads as a list of ``ContactPatch``.

        The parameters are those of ``patch_arrays``; a pad touching nothing has
        ``in_contact = False``, zero area and force, NaN e_n and centroid.
        """
        return self.patch_arrays(pad_centers, pad_normals, pad_xs, pad_size, indentation,
                                 stiffness, resolution, search_distance, deadline).patches()

    def patch_arrays(self, pad_centers, pad_normals, pad_xs, pad_size, indentation, stiffness,
                     resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
                     deadline=None):
        """
        Return the contact patches of several pads as ``PatchArrays``, rays cast in batches.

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
        deadline : float or object with ``check(stage)``, optional
            Checked between groups of pads (sized to take about ``errors.BATCH_SECONDS``
            each, at most ``CONTACT_BATCH_RAYS`` rays) and between batches of rays
            (``PlanningTimeout``); None: the thread's ambient deadline, if any. The patches
            do not depend on the grouping.

        Returns
        -------
        PatchArrays
            A pad touching nothing has ``in_contact = False``, zero area and force, NaN e_n and
            centroid.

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
        width, length = pad_dimensions(pad_size)
        depth = positive(indentation, 'indentation')
        stiffness = positive(stiffness, 'stiffness')
        search = positive(search_distance, 'search_distance')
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
            return PatchArrays.concatenate([])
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
        gx, gz = (np.ascontiguousarray(g) for g in np.meshgrid(sx, sz, indexing='ij'))
        centers = np.ascontiguousarray(centers)
        e1 = np.ascontiguousarray(e1)
        e2 = np.ascontiguousarray(e2)
        stage = 'contact modelling'
        result = []

        def group(lo, hi):
            # rays built, cast and integrated per group of pads (every pad is independent)
            part = slice(lo, hi)
            origins, dirs = _nb_pad_rays(centers[part], normals[part], e1[part], e2[part], gx,
                                         gz, search)
            dist = self.scene.surface_distances(origins, dirs, deadline=deadline, stage=stage)
            gap = dist.reshape(-1, nx, nz) - search
            gap[gap > search] = np.inf
            result.append(_integrate_pads(gap, gx, gz, hx, hz, depth, stiffness,
                                          centers[part], normals[part], e1[part], e2[part]))

        # Groups sized by time, so that the deadline is checked every few milliseconds however
        # long a pad takes (a loaded machine, a mesh whose rays are slow), at most
        # CONTACT_BATCH_RAYS rays each.
        largest = max(1, CONTACT_BATCH_RAYS // (nx * nz))
        in_batches(k, deadline, stage, group, max(1, CONTACT_FIRST_RAYS // (nx * nz)),
                   largest=largest, plain=largest)
        return PatchArrays.concatenate(result)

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
        mesh = MeshContact(RayScene(mesh.vertices, mesh.faces))
    return mesh.patch(pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
                      resolution, search_distance)
