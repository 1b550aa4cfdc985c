"""
Contact patches from the mesh itself: rays cast from a grid on the pad, Winkler integration.

This covers any shape, clipping by the pad and imperfect quadric fits (sub-cell accurate area
and force at the patch boundary). The rays go through the object's one ray scene
(``grasping.rays.RayScene``), shared with the pad closing of ``grasping.collision``.
"""

import math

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
    quadratic model for area, load, centroid and torsional moment.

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
        Return the contact patches of several pads, their rays cast in batches.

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
        stage = 'contact modelling'
        result = []

        def group(lo, hi):
            # rays built, cast and integrated per group of pads (every pad is independent)
            part = slice(lo, hi)
            plane_pts = (centers[part, None, None, :]
                         + gx[None, :, :, None] * e1[part, None, None, :]
                         + gz[None, :, :, None] * e2[part, None, None, :])
            origins = plane_pts - search * normals[part, None, None, :]
            dirs = np.broadcast_to(normals[part, None, None, :], origins.shape)
            dist = self.scene.surface_distances(origins.reshape(-1, 3), dirs.reshape(-1, 3),
                                                deadline=deadline, stage=stage)
            gap = dist.reshape(-1, nx, nz) - search
            gap[gap > search] = np.inf
            result.extend(_integrate_pads(gap, gx, gz, hx, hz, depth, stiffness,
                                          centers[part], normals[part], e1[part], e2[part]))

        # Groups sized by time, so that the deadline is checked every few milliseconds however
        # long a pad takes (a loaded machine, a mesh whose rays are slow), at most
        # CONTACT_BATCH_RAYS rays each.
        largest = max(1, CONTACT_BATCH_RAYS // (nx * nz))
        in_batches(k, deadline, stage, group, max(1, CONTACT_FIRST_RAYS // (nx * nz)),
                   largest=largest, plain=largest)
        return result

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
