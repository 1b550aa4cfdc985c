"""
Contact patches from the mesh itself: rays cast from a grid on the pad, Winkler integration.

This covers any shape, clipping by the pad and imperfect quadric fits (sub-cell accurate area
and force at the patch boundary). The rays go through the object's one ray scene
(``geometry.rays.RayScene``), shared with the pad closing of ``geometry.collision``.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.mechanics.contact.mesh_kernels import nb_integrate_pads
from quadgrasp_core.mechanics.contact.mesh_kernels import nb_integrate_pads_at_load, nb_pad_rays
from quadgrasp_core.mechanics.contact.patches import ContactPatch, pad_dimensions
from quadgrasp_core.vectors import positive

#: Default number of pad cells (along the pad width, along the pad length) of ``mesh_patch``.
DEFAULT_MESH_RESOLUTION = (24, 24)
#: Most cells per pad of ``mesh_patch`` (one ray each): 1024 x 1024.
MAX_MESH_CELLS = 1 << 20
#: Default distance (m) behind and beyond the given pad plane searched for the surface.
DEFAULT_SEARCH_DISTANCE = 0.01
#: Most rays of the pads handled in one group of ``MeshContact.patches`` (227 pads of 24 x 24
#: cells, 20-40 ms of casting and integration): the groups keep the arrays small.
CONTACT_BATCH_RAYS = 1 << 17
#: Rays of the first group of pads when a deadline is checked (16 pads of 24 x 24 cells, 1-2 ms);
#: later groups hold as many pads as took about ``errors.BATCH_SECONDS`` at the rate so far.
CONTACT_FIRST_RAYS = 1 << 13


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
        Stiffness times the indentation (the pad's own with a target force; 0 where not in
        contact).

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


def _integrate_pads(gap, gx, gz, hx, hz, depth, stiffness, centers, normals, e1, e2,
                    force=None):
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
        Indentation (m; with ``force`` the deepest) and Winkler modulus (Pa/m).
    centers, normals, e1, e2 : (k, 3) float64
        Pad centres (m), normals (unit, into the object) and in-plane axes (unit).
    force : float, newtons, optional
        Press each pad until its normal force is this (at most ``depth``:
        ``mesh_kernels.nb_integrate_pads_at_load``); None: press every pad ``depth``.

    Returns
    -------
    PatchArrays

    """
    arrays = (np.ascontiguousarray(gap, dtype=np.float64),
              np.ascontiguousarray(gx, dtype=np.float64),
              np.ascontiguousarray(gz, dtype=np.float64), float(hx), float(hz), float(depth))
    if force is None:
        touch, hit, area, load, cx, cz, torsion = nb_integrate_pads(*arrays)
    else:
        touch, hit, area, load, cx, cz, torsion, depth = nb_integrate_pads_at_load(
            *arrays, float(force) / stiffness)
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
    quadratic model for area, load, centroid and torsional moment. The rays are built and the
    integrals computed by the numba kernels of ``contact.mesh_kernels``, the ray distances by
    ``rays._nb_plane_distances``.

    Accuracy (tests): spheres of radius 10-80 mm meshed with 81920 faces, 2 mm indentation,
    24 x 24 cells: area, force and e_n within 1 % of the exact spherical-cap integrals (within
    0.3 % from radius 20 mm up); a linear penetration field (a plane, also inclined to the pad)
    is integrated exactly.

    Parameters
    ----------
    scene : geometry.rays.RayScene
        The object's ray scene (shared with the pad closing of ``geometry.collision``).

    """

    def __init__(self, scene):
        if not isinstance(scene, RayScene):
            raise ParameterError(
                f'MeshContact needs a geometry.rays.RayScene, got {type(scene).__name__}; build '
                'one with RayScene(vertices, faces)')
        self.scene = scene

    @property
    def backend(self):
        """Return the name of the ray intersector in use (``'embree'`` or ``'trimesh'``)."""
        return self.scene.backend

    def patches(self, pad_centers, pad_normals, pad_xs, pad_size, indentation, stiffness,
                resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
                deadline=None, force=None):
        """
        Return the contact patches of several pads as a list of ``ContactPatch``.

        The parameters are those of ``patch_arrays``; a pad touching nothing has
        ``in_contact = False``, zero area and force, NaN e_n and centroid.
        """
        return self.patch_arrays(pad_centers, pad_normals, pad_xs, pad_size, indentation,
                                 stiffness, resolution, search_distance, deadline,
                                 force).patches()

    def patch_arrays(self, pad_centers, pad_normals, pad_xs, pad_size, indentation, stiffness,
                     resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
                     deadline=None, force=None):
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
            Depth pressed in beyond first touch, > 0 (with ``force``: the deepest).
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
        force : float, newtons, optional
            > 0: press each pad only until its normal force is ``force`` (a depth in
            ``(0, indentation]`` solved per pad, docs/contact_model.md "Depth from the grip
            force"; a pad that ``indentation`` does not load that much keeps ``indentation``,
            its layer bottomed out). None: every pad is pressed ``indentation``.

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
        depth = positive('indentation', indentation)
        stiffness = positive('stiffness', stiffness)
        search = positive('search_distance', search_distance)
        if force is not None:
            force = positive('force', force)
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
            origins, dirs = nb_pad_rays(centers[part], normals[part], e1[part], e2[part], gx,
                                        gz, search)
            dist = self.scene.surface_distances(origins, dirs, deadline=deadline, stage=stage)
            gap = dist.reshape(-1, nx, nz) - search
            gap[gap > search] = np.inf
            result.append(_integrate_pads(gap, gx, gz, hx, hz, depth, stiffness,
                                          centers[part], normals[part], e1[part], e2[part],
                                          force))

        # Groups sized by time, so that the deadline is checked every few milliseconds however
        # long a pad takes (a loaded machine, a mesh whose rays are slow), at most
        # CONTACT_BATCH_RAYS rays each.
        largest = max(1, CONTACT_BATCH_RAYS // (nx * nz))
        in_batches(k, deadline, stage, group, max(1, CONTACT_FIRST_RAYS // (nx * nz)),
                   largest=largest, plain=largest)
        return PatchArrays.concatenate(result)

    def patch(self, pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
              resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
              force=None):
        """Return the contact patch of one pad (see ``patches`` for the parameters)."""
        return self.patches(np.asarray(pad_center, dtype=np.float64)[None],
                            np.asarray(pad_normal, dtype=np.float64)[None],
                            np.asarray(pad_x, dtype=np.float64)[None], pad_size, indentation,
                            stiffness, resolution, search_distance, force=force)[0]


def mesh_patch(mesh, pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
               resolution=DEFAULT_MESH_RESOLUTION, search_distance=DEFAULT_SEARCH_DISTANCE,
               force=None):
    """
    Return the contact patch of one pad pressed into a mesh (see ``MeshContact.patches``).

    ``mesh`` is a ``MeshContact`` (reused) or anything with ``vertices`` and ``faces`` (a
    ``MeshContact`` is built for this one call; build it once when calling repeatedly).
    """
    if not isinstance(mesh, MeshContact):
        mesh = MeshContact(RayScene(mesh.vertices, mesh.faces))
    return mesh.patch(pad_center, pad_normal, pad_x, pad_size, indentation, stiffness,
                      resolution, search_distance, force)
