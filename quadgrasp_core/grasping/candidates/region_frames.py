"""
Region frames: where a region that is not its own quadric is grasped from (no ROS).

A ``PlaneFrame`` lays the pad at -y on a nearly flat or coherent region of any type
(``flat_region_frame``, ``patch_frame``) or on the tangent plane of a locally ellipsoid-like
region (``local_ellipsoid_frame``); a ``CylinderFrame`` reads a near-cylindrical one-sheet
hyperboloid as a cylinder (``near_cylinder_frame``). ``postures`` generates the postures of
these frames (``flat_postures``, ``near_cylinder_postures``); its docstring has the rules.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at, SurfaceType

__all__ = ['CylinderFrame', 'FLAT_NORMAL_COHERENCE', 'FLAT_THICKNESS_RELATIVE',
           'LOCAL_ELLIPSOID_TYPES', 'LOCAL_NORMAL_AGREEMENT', 'PATCH_NORMAL_COHERENCE',
           'PlaneFrame', 'flat_region_frame', 'local_ellipsoid_frame', 'near_cylinder_frame',
           'patch_frame', 'region_axes', 'region_face_areas', 'region_vertices']

# A region is flat enough for plane postures when the length of its area-weighted mean face
# normal is at least this fraction of its area (its normals spread by less than about 11
# degrees).
FLAT_NORMAL_COHERENCE = 0.98
# ... and when its vertices spread along that normal by at most this fraction of the region's
# largest in-plane extent (or the indentation depth, when larger): a scanned carton's face
# bulging 7 mm over 200 mm passes, a quarter of a cylinder does not.
FLAT_THICKNESS_RELATIVE = 0.05
# A region takes patch postures (a pad laid on it along its mean normal, see patch_frame) when
# its area-weighted mean normal is at least this fraction of its area long (normals within
# about 25 degrees): a scanned box face fitted with a nearly flat quadric of another type, the
# flat side of a bottle fitted with part of a large ellipsoid.
PATCH_NORMAL_COHERENCE = 0.9
#: Convex quadric types that are locally like an ellipsoid where both principal curvatures
#: are positive (see ``local_ellipsoid_frame``).
LOCAL_ELLIPSOID_TYPES = frozenset(
    {SurfaceType.HYPERBOLOID_TWO_SHEETS, SurfaceType.ELLIPTIC_PARABOLOID})
# A local-ellipsoid region's area-weighted normals must agree with the quadric's outward normal
# at its centroid by at least this fraction of its area (normals on average within 60 degrees
# of it): the region is one side of the object around that normal, not a wrap.
LOCAL_NORMAL_AGREEMENT = 0.5


def region_face_areas(mesh, region):
    """
    Return a region's faces, their areas and the region's area.

    ``mesh`` is the decomposition's ``CleanMesh``, ``region`` a ``surfaces.Region``. Returns
    ``(faces (k,) int64, areas (k,) float64 m^2, total float m^2)``; ``total`` is 0.0 for a
    region without faces.
    """
    faces = np.asarray(region.face_indices, dtype=np.int64)
    if len(faces) == 0:
        return faces, np.zeros(0), 0.0
    areas = np.asarray(mesh.face_areas, dtype=np.float64)[faces]
    return faces, areas, float(areas.sum())


def region_vertices(mesh, region):
    """
    Return the vertices of a region's faces, (v, 3) float64 metres, in ascending index order.

    ``mesh`` is the decomposition's ``CleanMesh``, ``region`` a ``surfaces.Region`` (each
    vertex once; found with a mask over the mesh's vertices, not a sort).
    """
    used = np.zeros(len(mesh.vertices), dtype=bool)
    used[np.asarray(mesh.faces)[np.asarray(region.face_indices, dtype=np.int64)]] = True
    return np.asarray(mesh.vertices, dtype=np.float64)[np.flatnonzero(used)]


def region_axes(region):
    """Return the region's rotation re-orthonormalised (r1 and the handedness kept)."""
    rotation = np.asarray(region.rotation, dtype=np.float64)
    if rotation.shape != (3, 3) or not np.all(np.isfinite(rotation)):
        raise ValueError(f'region {region.id}: rotation must be a finite (3, 3) array')
    # Re-orthonormalise (fits come with round-off), keeping r1 and the handedness.
    q, r = np.linalg.qr(rotation)
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0.0:
        q[:, 2] = -q[:, 2]
    return q


@dataclasses.dataclass(frozen=True)
class PlaneFrame:
    """
    The plane frame of a nearly flat region of any type (``flat_region_frame``).

    Attributes
    ----------
    id : int
        Region id.
    surface_type : SurfaceType
        The region's own type.
    centroid : (3,) float64, metres
        Area-weighted centroid of the region's faces.
    center : (3,) float64, metres
        Middle of the region's extent in the plane.
    rotation : (3, 3) float64
        Columns r1, r2 (in-plane principal directions), r3 (outward normal).
    semi_axes : (3,) float64, metres
        Half extents along r1, r2; 0 along r3.
    thickness : float, metres
        Spread of the region's vertices along the normal.

    """

    id: int  # noqa: A003 (the field name of surfaces.Region)
    surface_type: SurfaceType
    centroid: np.ndarray
    center: np.ndarray
    rotation: np.ndarray
    semi_axes: np.ndarray
    thickness: float


def flat_region_frame(mesh, region, tolerance, coherence=FLAT_NORMAL_COHERENCE,
                      thickness_relative=FLAT_THICKNESS_RELATIVE):
    """
    Return the ``PlaneFrame`` of a region whose faces are flat within ``tolerance``, or None.

    ``mesh`` is the decomposition's ``CleanMesh`` (``vertices``, ``faces``, ``face_normals``,
    ``face_areas``). The region's area-weighted mean normal must be at least ``coherence`` of
    its area long, and the spread of its vertices along it at most ``tolerance`` (metres) or
    ``thickness_relative`` of its largest in-plane extent.
    This is how the planner grasps regions that the decomposition fitted with a nearly flat
    quadric of another type (a scanned box face, a bottle's flat side).
    """
    faces, areas, total = region_face_areas(mesh, region)
    if not total > 0.0:
        return None
    mean = (areas[:, None] * np.asarray(mesh.face_normals, dtype=np.float64)[faces]).sum(axis=0)
    if np.linalg.norm(mean) < coherence * total:
        return None
    normal = mean / np.linalg.norm(mean)
    corners = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)[faces]]
    centroid = (areas[:, None] * corners.mean(axis=1)).sum(axis=0) / total
    points = corners.reshape(-1, 3) - centroid
    along = points @ normal
    thickness = float(along.max() - along.min())
    flat = points - np.outer(along, normal)
    # Exact second moment of the region's area (projected on the plane) about its centroid:
    # per triangle A/12 (sum v v^T + s s^T), s = sum of its corners; independent of how the
    # region is triangulated.
    tri = flat.reshape(-1, 3, 3)
    corner_sum = tri.sum(axis=1)
    covariance = (np.einsum('t,tki,tkj->ij', areas, tri, tri)
                  + np.einsum('t,ti,tj->ij', areas, corner_sum, corner_sum)) / 12.0
    _, vectors = np.linalg.eigh(covariance)
    r1 = vectors[:, 2] - (vectors[:, 2] @ normal) * normal
    r1 /= np.linalg.norm(r1)
    # A deterministic sign for r1 (eigenvectors come with either): a fixed direction that
    # turns with the region, towards the farthest vertex.
    if (flat[np.argmax(np.abs(flat @ r1))] @ r1) < 0.0:
        r1 = -r1
    r2 = np.cross(normal, r1)
    rotation = np.column_stack([r1, r2, normal])
    local = flat @ rotation[:, :2]
    lo, hi = local.min(axis=0), local.max(axis=0)
    if thickness > max(tolerance, thickness_relative * float(np.max(hi - lo))):
        return None
    center = centroid + rotation[:, :2] @ (0.5 * (lo + hi))
    semi = np.array([0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.0])
    return PlaneFrame(id=int(region.id), surface_type=SurfaceType(int(region.surface_type)),
                      centroid=centroid, center=center, rotation=rotation, semi_axes=semi,
                      thickness=thickness)


def patch_frame(mesh, region):
    """
    Return the ``PlaneFrame`` of a region coherent enough for a pad laid on it, or None.

    ``flat_region_frame`` with ``PATCH_NORMAL_COHERENCE`` and no thickness limit: the region's
    normals spread by less than about 25 degrees, so a pad pressed along the mean normal at the
    centroid lands on it (curved patches touch the pad off its centre; the mesh contact model
    integrates whatever the pad presses).
    """
    return flat_region_frame(mesh, region, math.inf, coherence=PATCH_NORMAL_COHERENCE,
                             thickness_relative=math.inf)


def local_ellipsoid_frame(mesh, region, max_curvature):
    """
    Return the ``PlaneFrame`` tangent to a convex region's quadric at its centroid, or None.

    ``mesh`` is the decomposition's ``CleanMesh``; ``region`` a ``surfaces.Region`` of a type in
    ``LOCAL_ELLIPSOID_TYPES``; ``max_curvature`` (1/m) the planner's curvature threshold. The
    frame is at the region's area centroid, with r1 = d1 (direction of the larger principal
    curvature k1), r2 = r3 x r1 and r3 the outward normal of the quadric at the point the
    centroid projects to. None when the region is not convex, k2 < 0 there (not locally
    ellipsoid-like), k1 exceeds ``max_curvature``, or the region's area-weighted normals agree
    with r3 by less than ``LOCAL_NORMAL_AGREEMENT`` of its area. ``semi_axes`` and ``center``
    give the region's extent along r1, r2; ``thickness`` its spread along r3.
    """
    if SurfaceType(int(region.surface_type)) not in LOCAL_ELLIPSOID_TYPES:
        return None
    if not bool(region.convex):
        return None
    faces, areas, total = region_face_areas(mesh, region)
    if not total > 0.0:
        return None
    corners = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)[faces]]
    centroid = (areas[:, None] * corners.mean(axis=1)).sum(axis=0) / total
    k1, k2, d1, d2 = principal_curvatures_at(region, centroid[None])
    k1, k2 = float(np.ravel(k1)[0]), float(np.ravel(k2)[0])
    if not (math.isfinite(k1) and math.isfinite(k2)) or k2 < 0.0 or k1 > max_curvature:
        return None
    r1 = np.asarray(d1, dtype=np.float64).reshape(3)
    normal = np.cross(r1, np.asarray(d2, dtype=np.float64).reshape(3))
    normal /= np.linalg.norm(normal)
    mean = (areas[:, None] * np.asarray(mesh.face_normals, dtype=np.float64)[faces]).sum(axis=0)
    if mean @ normal < 0.0:
        normal = -normal
    if mean @ normal < LOCAL_NORMAL_AGREEMENT * total:
        return None
    points = corners.reshape(-1, 3) - centroid
    along = points @ normal
    flat = points - np.outer(along, normal)
    r1 = r1 - (r1 @ normal) * normal
    r1 /= np.linalg.norm(r1)
    # A deterministic sign for r1 (principal directions come with either): towards the
    # farthest vertex along it.
    if (flat[np.argmax(np.abs(flat @ r1))] @ r1) < 0.0:
        r1 = -r1
    rotation = np.column_stack([r1, np.cross(normal, r1), normal])
    local = flat @ rotation[:, :2]
    lo, hi = local.min(axis=0), local.max(axis=0)
    return PlaneFrame(id=int(region.id), surface_type=SurfaceType(int(region.surface_type)),
                      centroid=centroid, center=centroid + rotation[:, :2] @ (0.5 * (lo + hi)),
                      rotation=rotation,
                      semi_axes=np.array([0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.0]),
                      thickness=float(along.max() - along.min()))


@dataclasses.dataclass(frozen=True)
class CylinderFrame:
    """
    The cylinder a near-cylindrical region is grasped as (``near_cylinder_frame``).

    Attributes
    ----------
    id, surface_type
        As for ``PlaneFrame``: the region's id and its own type.
    center : (3,) float64, metres
        On the axis, at the middle of the region's extent along it.
    rotation : (3, 3) float64
        Columns r1, r2 (the waist ellipse's axes, longer first), r3 (the axis); right-handed.
    semi_axes : (3,) float64, metres
        Waist semi-axes along r1, r2; inf along r3.
    length : float, metres
        The region's extent along the axis.

    """

    id: int  # noqa: A003 (the field name of surfaces.Region)
    surface_type: SurfaceType
    center: np.ndarray
    rotation: np.ndarray
    semi_axes: np.ndarray
    length: float


def near_cylinder_frame(mesh, region, gripper):
    """
    Return the ``CylinderFrame`` of a near-cylindrical one-sheet hyperboloid region, or None.

    ``mesh`` is the decomposition's ``CleanMesh``, ``region`` a ``surfaces.Region``,
    ``gripper`` a ``gripper.Gripper``. The region must be a convex one-sheet hyperboloid
    ``u x'^2 + v y'^2 + w z'^2 = 1`` (one of u, v, w negative: the axis) whose axial sag at
    the waist over half the pad width, ``r0 |w| (pad_width / 2)^2 / 2`` with r0 the larger
    waist semi-axis, is at most ``gripper.indentation_depth``: within the pad's indentation it
    is a cylinder (the pad lies along the axis in the cylinder postures).
    """
    if SurfaceType(int(region.surface_type)) != SurfaceType.HYPERBOLOID_ONE_SHEET:
        return None
    if not bool(region.convex):
        return None
    uvw = np.asarray(region.uvw, dtype=np.float64)
    if uvw.shape != (3,) or not np.all(np.isfinite(uvw)) or int(np.sum(uvw < 0.0)) != 1:
        return None
    axis = int(np.argmin(uvw))
    others = sorted((i for i in range(3) if i != axis), key=lambda i: uvw[i])
    semi = 1.0 / np.sqrt(uvw[others])
    sag = float(semi[0]) * abs(float(uvw[axis])) * (0.5 * gripper.pad_width) ** 2 / 2.0
    if sag > gripper.indentation_depth:
        return None
    rotation = region_axes(region)[:, others + [axis]]
    if np.linalg.det(rotation) < 0.0:
        rotation[:, 2] = -rotation[:, 2]
    faces = np.asarray(region.face_indices, dtype=np.int64)
    if len(faces) == 0:
        return None
    points = region_vertices(mesh, region)
    center = np.asarray(region.center, dtype=np.float64)
    along = (points - center) @ rotation[:, 2]
    lo, hi = float(along.min()), float(along.max())
    return CylinderFrame(id=int(region.id), surface_type=SurfaceType.HYPERBOLOID_ONE_SHEET,
                         center=center + 0.5 * (lo + hi) * rotation[:, 2], rotation=rotation,
                         semi_axes=np.array([semi[0], semi[1], np.inf]), length=hi - lo)
