"""
The ray scene of one mesh: the one place where rays are cast on an object.

``RayScene`` holds one ray intersector of a triangle mesh (embree through trimesh when the
``embreex`` wheel is installed, else trimesh's pure-python intersector, a few hundred times
slower) and answers the queries the grasping stages ask:

- ``first_hits``: the first face each ray hits and the distance along the ray to the reported
  hit location (pad closing and collision, ``geometry.collision``);
- ``surface_distances``: the distance along each ray to the plane of the first face hit
  (mesh contact patches, ``mechanics.contact.mesh``: the plane of the hit face gives the
  distance without the intersector's location round-off, which matters for the sub-cell
  integration of the penetration field); ``surface_hits`` also returns those faces and takes
  one direction for a whole group of rays (the table postures' pad grids);
- ``first_faces``: the faces ``first_hits`` reports, without the distances.

With embree the scene calls trimesh's embree wrapper directly, with the arithmetic of
trimesh's ``intersects_id`` / ``intersects_first`` (the same rays reach embree, so the answers
are those of the trimesh calls), without their per-call overhead (a hash of the mesh on every
call, the unit directions of every ray).

A prepared object (``quadgrasp_core.objects.GraspableObject``) builds its scene once, on first
use, and hands the same scene to both stages.

Deadlines: both queries take ``deadline`` (None: the thread's ambient deadline, see
``errors.deadline_scope``) and cast in batches, checking it between them. A batch holds
``RAY_BATCH_FIRST`` rays, later ones as many as took about ``RAY_BATCH_SECONDS`` at the rate
measured so far, so a budget is honoured within about that much whatever a ray costs (on a
triangle soup, where thousands of triangles overlap, one ray costs 5-50 us, on a scan 0.5 us).
Batching does not change any result (every ray is cast independently).
"""


import numba
import numpy as np
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import in_batches, MeshError
import trimesh
from trimesh.intersections import planes_lines
from trimesh.util import unitize

# Rays in the first batch of a query with a deadline (a few ms on any mesh).
RAY_BATCH_FIRST = 1024
# Seconds one later batch should take, at the rate of the batches before it.
RAY_BATCH_SECONDS = 0.01
# Most rays of one batch (keeps one batch's arrays small).
RAY_BATCH_MAX = 1 << 18


def _batched(count, deadline, stage, cast):
    """
    Call ``cast(lo, hi)`` over ``[0, count)`` in batches, checking ``deadline`` between them.

    Without a deadline (none given and no ambient one) the rays go in one call.
    """
    in_batches(count, deadline, stage, cast, RAY_BATCH_FIRST, largest=RAY_BATCH_MAX,
               seconds=RAY_BATCH_SECONDS)


class RayScene:
    """
    A triangle mesh prepared for batched ray casts.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex coordinates (all finite).
    faces : (m, 3) integer
        Triangles, indices into ``vertices``.
    use_embree : bool
        Use embree when the ``embreex`` wheel is installed (False: always trimesh's own, much
        slower, intersector; ``backend`` tells which one is in use).

    Raises
    ------
    MeshError
        Empty mesh, wrong shapes, non-integer faces, non-finite coordinates or indices out of
        range (the checks of ``decomposition.meshes.validated_mesh_arrays``). A cleaned mesh
        passes them by construction: ``RayScene.of_clean_mesh`` skips them.

    """

    def __init__(self, vertices, faces, use_embree=True):
        if np.asarray(faces).dtype.kind not in 'iu':
            raise MeshError(
                f'faces must be integer vertex indices, got dtype {np.asarray(faces).dtype}; '
                f'pass the faces of a cleaned mesh (int64)')
        vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
        self._build(vertices, faces, use_embree)

    @classmethod
    def of_clean_mesh(cls, mesh, use_embree=True):
        """
        Return the scene of a cleaned mesh (``decomposition.meshes.CleanMesh``), unchecked.

        The intake has validated the arrays already (finite float64 vertices, int64 faces in
        range), so they are not checked a second time.
        """
        scene = cls.__new__(cls)
        scene._build(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
                     np.ascontiguousarray(mesh.faces, dtype=np.int64), use_embree)
        return scene

    def _build(self, vertices, faces, use_embree):
        self.vertices = np.ascontiguousarray(vertices)
        self.faces = np.ascontiguousarray(faces)
        self.bounds = np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        self.center = self.bounds.mean(axis=0)
        self.diagonal = float(np.linalg.norm(self.bounds[1] - self.bounds[0]))
        self.mesh = trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False,
                                    validate=False)
        self._plane_points = np.ascontiguousarray(self.mesh.triangles[:, 0, :], dtype=np.float64)
        self._plane_normals = np.ascontiguousarray(self.mesh.face_normals, dtype=np.float64)
        #: (m, 3) float64, unit: the faces' outward normals (trimesh's ``face_normals``).
        self.face_normals = self._plane_normals
        self._intersector = None
        self._embree = None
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

    def __getstate__(self):
        """Return the state to pickle: the embree wrapper is rebuilt on first use."""
        state = self.__dict__.copy()
        state['_embree'] = None
        return state

    def first_hits(self, origins, directions, deadline=None, stage='casting rays'):
        """
        Return the first face each ray hits and the distance to the hit location.

        Parameters
        ----------
        origins : (r, 3) float64, metres
            Ray origins.
        directions : (r, 3) float64, unit
            Ray directions.
        deadline : float or object with ``check(stage)``, optional
            Absolute ``time.perf_counter()`` seconds (or a deadline object) checked between
            batches of rays; None: the thread's ambient deadline, if any (see the module).
        stage : str
            Names the work in the ``PlanningTimeout`` message.

        Returns
        -------
        faces : (r,) int64
            Face index, -1 for a miss.
        distances : (r,) float64, metres
            Along the ray to the reported hit, ``inf`` for a miss.

        Raises
        ------
        PlanningTimeout
            The deadline passed (checked between batches).

        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        faces = np.full(len(origins), -1, dtype=np.int64)
        distances = np.full(len(origins), np.inf)
        if len(origins) == 0:
            return faces, distances

        def cast(lo, hi):
            o, d = origins[lo:hi], directions[lo:hi]
            tri, ray, locations = self._nearest_hits(o, d)
            if len(tri):
                tri = np.asarray(tri, dtype=np.int64)
                ray = np.asarray(ray, dtype=np.int64)
                dist = np.einsum('ij,ij->i', np.asarray(locations) - o[ray], d[ray])
                # Keep the nearest hit per ray (a backend may report more than one).
                order = np.lexsort((dist, ray))
                ray, tri, dist = ray[order], tri[order], dist[order]
                first = np.ones(len(ray), dtype=bool)
                first[1:] = ray[1:] != ray[:-1]
                faces[lo + ray[first]] = tri[first]
                distances[lo + ray[first]] = dist[first]

        _batched(len(origins), deadline, stage, cast)
        return faces, distances

    def first_faces(self, origins, directions):
        """
        Return the faces ``first_hits`` reports for these rays, without the distances.

        Parameters
        ----------
        origins, directions
            As for ``first_hits`` (one cast: no deadline checks, for a few rays).

        Returns
        -------
        (r,) int64
            Face index, -1 for a miss (or a hit whose face plane is parallel to the ray within
            1e-5, which ``first_hits`` does not report either).

        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        faces = np.full(len(origins), -1, dtype=np.int64)
        if len(origins):
            tri, ray, _ = self._nearest_hits(origins, directions)
            faces[ray] = tri
        return faces

    def surface_distances(self, origins, directions, deadline=None, stage='casting rays'):
        """
        Return the distance along each ray to the plane of the first face it hits.

        Parameters
        ----------
        origins, directions, deadline, stage
            As for ``first_hits``.

        Returns
        -------
        (r,) float64, metres
            ``inf`` on a miss (or a hit whose face plane lies behind the origin).

        """
        return self.surface_hits(origins, directions, deadline, stage)[1]

    def surface_hits(self, origins, directions, deadline=None, stage='casting rays'):
        """
        Return the first face each ray hits and the distance along the ray to its plane.

        Parameters
        ----------
        origins : (..., 3) float64, metres
            Ray origins.
        directions : (..., 3) float64, unit
            Ray directions, broadcast against ``origins`` (one row may serve a group of rays).
        deadline, stage
            As for ``first_hits``.

        Returns
        -------
        faces : (r,) int64
            The first face hit (-1 for a miss), r the rays of the broadcast shape, in C order.
        distances : (r,) float64, metres
            As ``surface_distances``.

        """
        origins = np.asarray(origins, dtype=np.float64)
        directions = np.asarray(directions, dtype=np.float64)
        units = None
        if directions.shape != origins.shape:
            shape = np.broadcast_shapes(origins.shape, directions.shape)
            # trimesh's ``intersects_first`` arithmetic, once per given direction row.
            units = np.broadcast_to(unitize(directions.astype(np.float32).reshape(-1, 3))
                                    .reshape(directions.shape).astype(np.float32),
                                    shape).reshape(-1, 3)
            origins = np.broadcast_to(origins, shape)
            directions = np.broadcast_to(directions, shape)
        origins = np.ascontiguousarray(origins).reshape(-1, 3)
        directions = np.ascontiguousarray(directions).reshape(-1, 3)
        tri = np.full(len(origins), -1, dtype=np.int64)

        def cast(lo, hi):
            tri[lo:hi] = self._first_faces(origins[lo:hi], directions[lo:hi],
                                           None if units is None else units[lo:hi])

        if len(origins):
            _batched(len(origins), deadline, stage, cast)
        return tri, _nb_plane_distances(tri, origins, directions, self._plane_points,
                                        self._plane_normals)

    def _wrapper(self):
        """Return trimesh's embree scene wrapper (``run``), None for the other backend."""
        if self._embree is None and self.backend == 'embree':
            self._embree = self._intersector._scene
        return self._embree

    def _first_faces(self, origins, directions, units=None):
        """
        Return ``intersects_first`` of the rays: the first face (int, -1 for a miss).

        ``units``: the unit directions as ``intersects_first`` computes them, when known.
        """
        wrapper = self._wrapper()
        if wrapper is None:
            return self._intersector.intersects_first(origins, directions)
        if units is None:
            units = unitize(np.array(directions, dtype=np.float32))
        return wrapper.run(np.array(origins, dtype=np.float32), units)

    def _nearest_hits(self, origins, directions):
        """
        Return ``intersects_id(multiple_hits=False, return_locations=True)`` of the rays.

        Returns
        -------
        faces, rays : (h,) int64
            The face each hitting ray hits first, and the ray's row.
        locations : (h, 3) float64, metres
            Where the ray meets that face's plane.

        """
        wrapper = self._wrapper()
        if wrapper is None:
            return self._intersector.intersects_id(origins, directions, multiple_hits=False,
                                                   return_locations=True)
        origins = np.array(origins, dtype=np.float64)
        units = unitize(np.array(directions, dtype=np.float64))
        query = np.asarray(wrapper.run(origins, units))
        rays = np.flatnonzero(query != -1)
        faces = query[rays].astype(np.int64)
        # Rays nearly parallel to the face's plane are dropped, as trimesh does.
        locations, valid = planes_lines(self._plane_points[faces], self._plane_normals[faces],
                                        origins[rays], units[rays])
        return faces[valid], rays[valid], locations


@numba.njit(cache=True, nogil=True, error_model='numpy')
def _nb_plane_distances(faces, origins, directions, plane_points, plane_normals):
    """
    Return the distance along each ray to the plane of the face it hit.

    Parameters
    ----------
    faces : (r,) int64
        Face hit by each ray, -1 for a miss.
    origins, directions : (r, 3) float64
        Ray origins (metres) and unit directions.
    plane_points, plane_normals : (m, 3) float64
        A vertex (metres) and the unit normal of every face.

    Returns
    -------
    (r,) float64, metres
        ``(p - o) . n / (d . n)``; ``inf`` for a miss or a plane behind the origin (or
        parallel to the ray). The dot products add their terms in the order of
        ``np.einsum('ij,ij->i', ...)`` (x + z, then y), which this replaces.

    """
    dist = np.full(len(faces), np.inf)
    for r in range(len(faces)):
        f = faces[r]
        if f < 0:
            continue
        n0, n1, n2 = plane_normals[f, 0], plane_normals[f, 1], plane_normals[f, 2]
        along = (directions[r, 0] * n0 + directions[r, 2] * n2) + directions[r, 1] * n1
        to_plane = (((plane_points[f, 0] - origins[r, 0]) * n0
                     + (plane_points[f, 2] - origins[r, 2]) * n2)
                    + (plane_points[f, 1] - origins[r, 1]) * n1)
        t = to_plane / along
        if np.isfinite(t) and t >= 0.0:
            dist[r] = t
    return dist
