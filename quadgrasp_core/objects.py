"""
The prepared object: what the stages ask about one object to grasp, whatever its source.

``GraspableObject`` exposes the queries of the stages: the surface (``mesh``, ``regions``,
``face_labels``, ``region_curvature``), the one ray scene (``scene``) shared by the pad closing
and collision queries (``geometry``) and the mesh contact model (``mesh_contact``), the mass
properties (``mass``, ``mass_at``) and the torque normalisation (``torque_reference``,
``torque_scale``). ``digest`` is the content hash of the source it was built from: the key
under which caches keep the object. A source is one constructor: ``from_mesh`` (a triangle
mesh, decomposed once; ``from_decomposition`` wraps an existing decomposition); another
source (points) is another classmethod, not a change to the stages.

Nothing here is global: the structures are built on first use, under a lock, and kept on the
instance (``caching``); an object no longer referenced takes them along.
"""

import numpy as np
from quadgrasp_core import caching, decomposition as decomposition_module, mass as mass_module
from quadgrasp_core.decomposition import Decomposition
from quadgrasp_core.decomposition.meshes import mesh_digest
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.mechanics.contact.mesh import MeshContact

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
        Content hash of the source as given (a mesh: ``decomposition.meshes.mesh_digest`` of
        its arrays).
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

        Raises ``MeshError`` when the mesh encloses no volume and has no usable hull.
        """
        return self._mass_at(float(density))

    @caching.keyed
    def _mass_at(self, density):
        return mass_module.mass_properties(self.mesh.vertices, self.mesh.faces, density=density)

    @property
    def torque_reference(self):
        """
        Return (3,) float64, metres: the point grasp torques are taken about.

        The volume centroid (the centre of mass at uniform density) of a closed mesh that
        encloses a volume; else the area centroid of the surface.
        """
        return self._torque[0]

    @property
    def torque_scale(self):
        """
        Return the length (m) grasp torques are divided by: the largest reference-vertex distance.

        GraspIt's convention; unlike a bounding box it does not change when the object is
        rotated, so qualities are invariant under rigid motions.
        """
        return self._torque[1]

    @caching.lazy
    def _torque(self):
        return torque_reference_and_scale(self.mesh)

    # ---- acceleration structures (built on first use) ----

    @caching.lazy
    def scene(self):
        """Return the object's one ray scene, a ``geometry.rays.RayScene``."""
        return RayScene.of_clean_mesh(self.mesh)

    @caching.lazy
    def geometry(self):
        """Return the pad-closing and collision queries (``geometry.collision``)."""
        return ObjectGeometry(self.scene)

    @caching.lazy
    def mesh_contact(self):
        """Return the mesh contact model (``mechanics.contact.mesh.MeshContact``)."""
        return MeshContact(self.scene)

    @caching.keyed
    def region_curvature(self, region_id):
        """
        Return the median largest principal curvature (1/m) of a region's fitted surface.

        Sampled at ``REGION_CURVATURE_SAMPLES`` faces spread evenly over the region's face
        list; ``inf`` when no sample has a finite curvature. Cached per region.
        """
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
        return value


def torque_reference_and_scale(mesh):
    """
    Return the torque reference point (3,) metres and the torque scale, metres, of a mesh.

    ``mesh`` has ``vertices (n, 3)``, ``faces (m, 3)``, ``face_areas (m,)`` and optionally an
    intake ``report`` (with ``boundary_edges``). The reference is the volume centroid
    (``mass.volume_centroid``) when the mesh is closed and encloses a volume (more than
    ``VOLUME_RELATIVE_MIN`` of its diagonal cubed), else the area centroid; the scale is the
    largest distance from it to a vertex.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    volume, centroid = mass_module.volume_centroid(vertices, faces)
    scale = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    report = getattr(mesh, 'report', None)
    closed = report is None or getattr(report, 'boundary_edges', 0) == 0
    if closed and volume > VOLUME_RELATIVE_MIN * scale ** 3:
        reference = centroid
    else:
        # Centred first, as the volume integral: no cancellation far from the origin.
        shift = vertices.mean(axis=0)
        areas = np.asarray(mesh.face_areas, dtype=np.float64)
        reference = (areas[:, None] * (vertices[faces] - shift).mean(axis=1)).sum(
            axis=0) / areas.sum() + shift
    radius = float(np.max(np.linalg.norm(vertices - reference, axis=1)))
    return reference, radius
