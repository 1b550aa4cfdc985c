"""
The prepared object: the one currency of the pipeline, from mesh intake to ranked grasps.

``GraspableObject.from_mesh(vertices, faces)`` validates and cleans the mesh once (the intake of
``decomposition.meshes``), decomposes it into quadric regions and keeps everything later stages
ask about the object:

- ``decomposition`` (cleaned mesh, regions, face labels, merge hierarchy) and ``digest``, the
  content hash of the mesh as given (the key under which caches keep the object);
- ``mass``: volume, centre of mass and inertia of the closed mesh (``quadgrasp_core.mass``), and
  ``torque_reference`` / ``torque_scale``, the point and length the grasp wrenches use;
- acceleration structures built on first use and owned by the object: the one ray scene
  (``grasping.rays.RayScene``) that the pad closing (``grasping.collision.ObjectGeometry``)
  and the mesh contact model (``grasping.contact.mesh.MeshContact``) share, and the median
  principal curvature of every region (the curvature queries of the graspable-region test).

Nothing here is global: two objects never share state, and an object that is no longer
referenced takes its structures with it. The object is immutable once built (its lazy parts
are computed under a lock, so threads can plan on one object at the same time).
"""

import threading

import numpy as np
from quadgrasp_core import decomposition as decomposition_module
from quadgrasp_core import mass as mass_module
from quadgrasp_core.decomposition import Decomposition
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.collision import ObjectGeometry
from quadgrasp_core.grasping.contact.mesh import MeshContact
from quadgrasp_core.grasping.rays import RayScene

# A closed mesh whose signed volume is below this fraction of its diagonal cubed has no usable
# volume centroid (a flat or inside-out shell); the area centroid is used instead.
VOLUME_RELATIVE_MIN = 1e-9
# Faces sampled per region (evenly over its face list) for the region-level curvature test.
REGION_CURVATURE_SAMPLES = 64


class GraspableObject:
    """
    A mesh prepared for grasp planning (build with ``from_mesh`` or ``from_decomposition``).

    Attributes
    ----------
    decomposition : decomposition.Decomposition
        The quadric decomposition; its ``mesh`` (a ``CleanMesh``) is the object's surface and
        every face index of the pipeline refers to it.
    digest : str
        Content hash of the mesh arrays as given (``decomposition.meshes.mesh_digest``).
    name : str
        A label for messages and pictures (file stem, object id, or the digest's start).

    """

    def __init__(self, decomposition, digest, name=''):
        if not isinstance(decomposition, Decomposition):
            raise ParameterError(
                f'decomposition must be a decomposition.Decomposition, got '
                f'{type(decomposition).__name__}; build objects with GraspableObject.from_mesh')
        if not isinstance(digest, str) or not digest:
            raise ParameterError(f'digest must be a non-empty string, got {digest!r}')
        self.decomposition = decomposition
        self.digest = digest
        self.name = str(name) if name else digest[:8]
        self._lock = threading.Lock()
        self._scene = None
        self._geometry = None
        self._contact = None
        self._masses = {}
        self._torque_values = None
        self._curvatures = {}

    @classmethod
    def from_mesh(cls, vertices, faces, params=None, name='', all_vertices_finite=False):
        """
        Return the prepared object of a triangle mesh (intake and decomposition, once).

        Parameters
        ----------
        vertices : (n, 3) float64, metres
            Vertex coordinates.
        faces : (m, 3) integer
            Triangles, indices into ``vertices``.
        params : decomposition.DecompositionParams, optional
            Decomposition thresholds; None: their defaults.
        name : str, optional
            Label of the object.
        all_vertices_finite : bool
            True: a NaN or infinite vertex is an error even when no face uses it (a malformed
            message); False: unused vertices are dropped at intake whatever they hold.

        Raises
        ------
        MeshError
            The mesh is unusable (shapes, indices, non-finite coordinates, degenerate).
        ParameterError
            ``params`` is not a DecompositionParams.

        """
        decomposition = decomposition_module.decompose(
            vertices, faces, params, all_vertices_finite=all_vertices_finite)
        return cls(decomposition, mesh_digest(vertices, faces), name)

    @classmethod
    def from_decomposition(cls, decomposition, name=''):
        """Return the prepared object of an existing decomposition (digest of its clean mesh)."""
        if not isinstance(decomposition, Decomposition):
            raise ParameterError(
                f'decomposition must be a decomposition.Decomposition, got '
                f'{type(decomposition).__name__}')
        mesh = decomposition.mesh
        return cls(decomposition, mesh_digest(mesh.vertices, mesh.faces), name)

    # ---- the surface ----

    @property
    def mesh(self):
        """Return the cleaned mesh, a ``decomposition.meshes.CleanMesh``."""
        return self.decomposition.mesh

    @property
    def regions(self):
        """Return the regions of the decomposition (region i has id i)."""
        return self.decomposition.regions

    @property
    def face_labels(self):
        """Return (m,) int64: the region id of every face of ``mesh``."""
        return self.decomposition.face_labels

    # ---- mass properties ----

    @property
    def mass(self):
        """
        Return the mass properties at the default density (``mass.MassProperties``).

        Exact for a closed mesh; for an open one the documented fallback of
        ``mass.mass_properties`` (its ``warning`` says so).
        """
        return self.mass_at(mass_module.DEFAULT_DENSITY)

    def mass_at(self, density):
        """
        Return the mass properties at ``density`` (kg/m^3), computed once per density.

        Raises ``ParameterError`` when the mesh encloses no volume and has no usable hull.
        """
        key = float(density)
        with self._lock:
            value = self._masses.get(key)
        if value is None:
            value = mass_module.mass_properties(self.mesh.vertices, self.mesh.faces,
                                                density=key)
            with self._lock:
                self._masses[key] = value
        return value

    @property
    def torque_reference(self):
        """
        Return (3,) float64, metres: the point grasp torques are taken about.

        The volume centroid (the centre of mass at uniform density) of a closed mesh that
        encloses a volume; else the area centroid of the surface.
        """
        return self._torque()[0]

    @property
    def torque_scale(self):
        """
        Return the length (m) grasp torques are divided by: the largest reference-vertex distance.

        GraspIt's convention; unlike a bounding box it does not change when the object is
        rotated, so qualities are invariant under rigid motions.
        """
        return self._torque()[1]

    def _torque(self):
        with self._lock:
            if self._torque_values is None:
                self._torque_values = torque_reference_and_scale(self.mesh)
            return self._torque_values

    # ---- acceleration structures (built on first use) ----

    @property
    def scene(self):
        """Return the object's one ray scene, a ``grasping.rays.RayScene``."""
        with self._lock:
            if self._scene is None:
                self._scene = RayScene.of_clean_mesh(self.mesh)
            return self._scene

    @property
    def geometry(self):
        """Return the pad-closing and collision queries (``grasping.collision``)."""
        scene = self.scene
        with self._lock:
            if self._geometry is None:
                self._geometry = ObjectGeometry(scene)
            return self._geometry

    @property
    def mesh_contact(self):
        """Return the mesh contact model (``grasping.contact.mesh.MeshContact``)."""
        scene = self.scene
        with self._lock:
            if self._contact is None:
                self._contact = MeshContact(scene)
            return self._contact

    def region_curvature(self, region_id):
        """
        Return the median largest principal curvature (1/m) of a region's fitted surface.

        Sampled at ``REGION_CURVATURE_SAMPLES`` faces spread evenly over the region's face
        list; ``inf`` when no sample has a finite curvature. Cached per region.
        """
        with self._lock:
            value = self._curvatures.get(region_id)
        if value is not None:
            return value
        region = self.regions[int(region_id)]
        faces = np.asarray(region.face_indices, dtype=np.int64)
        value = np.inf
        if len(faces):
            step = max(1, len(faces) // REGION_CURVATURE_SAMPLES)
            mesh = self.mesh
            points = mesh.vertices[mesh.faces[faces[::step]]].mean(axis=1)
            k1 = np.asarray(principal_curvatures_at(region, points)[0], dtype=np.float64)
            k1 = k1[np.isfinite(k1)]
            if len(k1):
                value = float(np.median(k1))
        with self._lock:
            self._curvatures[region_id] = value
        return value


def torque_reference_and_scale(mesh):
    """
    Return the torque reference point (3,) metres and the torque scale, metres, of a mesh.

    ``mesh`` has ``vertices (n, 3)``, ``faces (m, 3)``, ``face_areas (m,)`` and optionally an
    intake ``report`` (with ``boundary_edges``). The reference is the volume centroid when the
    mesh is closed and encloses a volume (more than ``VOLUME_RELATIVE_MIN`` of its diagonal
    cubed), else the area centroid; the scale is the largest distance from it to a vertex.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    tri = vertices[faces]
    # Centre first, so the signed volumes do not cancel badly for objects far from the origin.
    shift = vertices.mean(axis=0)
    tri = tri - shift
    volumes = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = volumes.sum()
    scale = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    report = getattr(mesh, 'report', None)
    closed = report is None or getattr(report, 'boundary_edges', 0) == 0
    if closed and volume > VOLUME_RELATIVE_MIN * scale ** 3:
        reference = (volumes[:, None] * tri.sum(axis=1)).sum(axis=0) / (4.0 * volume)
    else:
        areas = np.asarray(mesh.face_areas, dtype=np.float64)
        reference = (areas[:, None] * tri.mean(axis=1)).sum(axis=0) / areas.sum()
    reference = reference + shift
    radius = float(np.max(np.linalg.norm(vertices - reference, axis=1)))
    return reference, radius
