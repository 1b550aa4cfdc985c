"""
The ray scene of one mesh: the one place where rays are cast on an object.

``RayScene`` holds one ray intersector of a triangle mesh (embree through trimesh when the
``embreex`` wheel is installed, else trimesh's pure-python intersector, a few hundred times
slower) and answers the two queries the grasping stages ask:

- ``first_hits``: the first face each ray hits and the distance along the ray to the reported
  hit location (pad closing and collision, ``grasping.collision``);
- ``surface_distances``: the distance along each ray to the plane of the first face hit
  (mesh contact patches, ``grasping.contact.mesh``: the plane of the hit face gives the
  distance without the intersector's location round-off, which matters for the sub-cell
  integration of the penetration field).

A prepared object (``quadgrasp_core.objects.GraspableObject``) builds its scene once, on first
use, and hands the same scene to both stages.
"""

import numpy as np
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import MeshError
import trimesh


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
        self._plane_points = self.mesh.triangles[:, 0, :]
        self._plane_normals = self.mesh.face_normals
        self._intersector = None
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

    def first_hits(self, origins, directions):
        """
        Return the first face each ray hits and the distance to the hit location.

        Parameters
        ----------
        origins : (r, 3) float64, metres
            Ray origins.
        directions : (r, 3) float64, unit
            Ray directions.

        Returns
        -------
        faces : (r,) int64
            Face index, -1 for a miss.
        distances : (r,) float64, metres
            Along the ray to the reported hit, ``inf`` for a miss.

        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        faces = np.full(len(origins), -1, dtype=np.int64)
        distances = np.full(len(origins), np.inf)
        if len(origins) == 0:
            return faces, distances
        tri, ray, locations = self._intersector.intersects_id(
            origins, directions, multiple_hits=False, return_locations=True)
        if len(tri):
            tri = np.asarray(tri, dtype=np.int64)
            ray = np.asarray(ray, dtype=np.int64)
            dist = np.einsum('ij,ij->i', np.asarray(locations) - origins[ray], directions[ray])
            # Keep the nearest hit per ray (a backend may report more than one).
            order = np.lexsort((dist, ray))
            ray, tri, dist = ray[order], tri[order], dist[order]
            first = np.ones(len(ray), dtype=bool)
            first[1:] = ray[1:] != ray[:-1]
            faces[ray[first]] = tri[first]
            distances[ray[first]] = dist[first]
        return faces, distances

    def surface_distances(self, origins, directions):
        """
        Return the distance along each ray to the plane of the first face it hits.

        Parameters
        ----------
        origins : (r, 3) float64, metres
            Ray origins.
        directions : (r, 3) float64, unit
            Ray directions.

        Returns
        -------
        (r,) float64, metres
            ``inf`` on a miss (or a hit whose face plane lies behind the origin).

        """
        origins = np.ascontiguousarray(origins, dtype=np.float64)
        directions = np.ascontiguousarray(directions, dtype=np.float64)
        tri = np.asarray(self._intersector.intersects_first(origins, directions))
        dist = np.full(len(origins), np.inf)
        hit = tri >= 0
        if np.any(hit):
            n = self._plane_normals[tri[hit]]
            along = np.einsum('ij,ij->i', directions[hit], n)
            to_plane = np.einsum('ij,ij->i', self._plane_points[tri[hit]] - origins[hit], n)
            with np.errstate(divide='ignore', invalid='ignore'):
                t = to_plane / along
            dist[hit] = np.where(np.isfinite(t) & (t >= 0.0), t, np.inf)
        return dist
