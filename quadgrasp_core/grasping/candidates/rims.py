"""
Rim postures: a cup, mug or bowl standing on a table grasped across its wall near the rim.

``rim_postures(region, gripper, mesh, plane)`` serves a convex elliptic cylinder region (or a
near-cylinder frame) whose axis is within ``RIM_AXIS_COSINE`` of the support normal: the
outside of a vessel's wall. Around the axis, at ``RIM_AZIMUTHS`` turns from the direction of
the mesh vertex farthest from the axis (a handle; the rule follows the object, not the mesh
axes), rays find a rim (when no vertex lies near the axis within a pad length of the wall's
top: a lid or a neck): a wall at most ``rim_wall_limit`` thick, a cavity behind it wide enough
for a finger and open upwards, and the wall's top. The posture approaches against the support
normal, closes across the wall (one pad outside, one inside) with the pads' top edges
``RIM_TOP_MARGIN`` plus half the wall below the top (the rounded lip), so the whole pad lies
on the wall (``patch_tilt`` relies on it). Candidate indices from ``RIM_FIRST_INDEX``: one per
azimuth. Rules and their check: docs/postures.md ("Rim postures").
"""

import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.postures import Posture
from quadgrasp_core.grasping.candidates.region_frames import CylinderFrame, region_vertices
from quadgrasp_core.gripper import gripper_rotation

__all__ = ['RIM_AXIS_COSINE', 'RIM_AZIMUTHS', 'RIM_FIRST_INDEX', 'RIM_TOP_MARGIN',
           'is_rim_index', 'rim_applies', 'rim_postures', 'rim_wall_limit']

#: First candidate index of the rim postures (after the surface postures' 64..123).
RIM_FIRST_INDEX = 200
#: Azimuths around the vessel's axis that are tried (one posture each at most).
RIM_AZIMUTHS = 8
#: A region's axis within this cosine of the support normal (20 degrees) can be a vessel's.
RIM_AXIS_COSINE = math.cos(math.radians(20.0))
#: Metres between the wall's top and the pads' top edges, added to half the wall thickness
#: (a lip rounded over the wall's thickness is not flat under the pad).
RIM_TOP_MARGIN = 0.001
# Metres the rays start beyond the region's radius, and inside a face they leave from.
_OUTSIDE = 0.02
_INSIDE = 1e-5
# Vertices within this fraction of the wall's radius from the axis, near the top: no mouth.
_MOUTH = 0.5
# Metres below the region's top where the wall is first probed.
_PROBE_BELOW = 0.002
# A wall whose thickness at the pads' lower edge differs from that at the top by more than
# this fraction is not one wall (a rim over a thick body).
_WALL_CHANGE = 0.5


def is_rim_index(index):
    """Return whether candidate ``index`` (int or (k,) int array) is a rim posture's."""
    index = np.asarray(index)
    return (index >= RIM_FIRST_INDEX) & (index < RIM_FIRST_INDEX + RIM_AZIMUTHS)


def rim_wall_limit(gripper):
    """Return the thickest wall grasped across, metres: the stroke less the pre-grasp room."""
    return gripper.max_opening - 2.0 * gripper.pregrasp_clearance


def rim_applies(region, frame, plane):
    """Return whether the rim generator serves ``(region, frame)`` (see the module)."""
    if plane is None:
        return False
    if isinstance(frame, CylinderFrame):
        axes = np.asarray(frame.rotation, dtype=np.float64)
    elif (frame is None and SurfaceType(int(region.surface_type))
          == SurfaceType.ELLIPTIC_CYLINDER and bool(region.convex)):
        axes = np.asarray(region.rotation, dtype=np.float64)
    else:
        return False
    if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
        return False
    up = np.asarray(plane.normal, dtype=np.float64)
    return abs(float(axes[:, 2] @ up)) >= RIM_AXIS_COSINE


def _hits(scene, origins, directions):
    """Return the distance of each ray's first hit, metres (inf: none)."""
    _, distances = scene.first_hits(np.asarray(origins, dtype=np.float64).reshape(-1, 3),
                                    np.asarray(directions, dtype=np.float64).reshape(-1, 3),
                                    stage='finding rims')
    return np.asarray(distances, dtype=np.float64)


def _walls(scene, points, inward):
    """
    Return ``(entry, thickness, gap)`` of horizontal rays from ``points`` along ``inward``.

    ``entry`` (k, 3) metres: where each ray enters the material; ``thickness`` (k,) metres:
    how far it runs inside; ``gap`` (k,) metres: the free run beyond it (inf: none).
    """
    first = _hits(scene, points, inward)
    entry = points + np.where(np.isfinite(first), first, 0.0)[:, None] * inward
    thickness = _hits(scene, entry + _INSIDE * inward, inward) + _INSIDE
    thickness = np.where(np.isfinite(first), thickness, np.inf)
    leave = entry + np.where(np.isfinite(thickness), thickness, 0.0)[:, None] * inward
    gap = _hits(scene, leave + _INSIDE * inward, inward) + _INSIDE
    return entry, thickness, np.where(np.isfinite(thickness), gap, np.nan)


def _azimuths(mesh, centre, axis):
    """Return (RIM_AZIMUTHS, 3) horizontal unit directions, half a step off the farthest vertex."""
    offsets = np.asarray(mesh.vertices, dtype=np.float64) - centre
    radial = offsets - np.outer(offsets @ axis, axis)
    lengths = np.einsum('ij,ij->i', radial, radial)
    # The farthest vertex (ties to the lowest index within a relative 1e-9).
    far = radial[int(np.flatnonzero(lengths >= lengths.max() * (1.0 - 1e-9))[0])]
    u0 = far / np.linalg.norm(far)
    v0 = np.cross(axis, u0)
    angles = (np.arange(RIM_AZIMUTHS) + 0.5) * (2.0 * math.pi / RIM_AZIMUTHS)
    return np.cos(angles)[:, None] * u0 + np.sin(angles)[:, None] * v0


def rim_postures(region, gripper, mesh, plane, frame=None):
    """
    Return the rim postures of a vessel's outer wall (see the module docstring).

    Parameters
    ----------
    region : surfaces.Region
        The outer wall (``rim_applies`` true); its id and type name the postures.
    gripper : gripper.Gripper
        Stroke, pre-grasp clearance, pad length and finger thickness.
    mesh : decomposition.meshes.CleanMesh
        The object's cleaned mesh (the rays are cast on it).
    plane : scene.SupportPlane
        The support plane in the mesh frame (the approach is against its normal).
    frame : CylinderFrame, optional
        The region's near-cylinder frame (its axis and centre), None: the region's quadric.

    Returns
    -------
    list of Posture
        At most ``RIM_AZIMUTHS``, indices ``RIM_FIRST_INDEX + azimuth``; ``closing_reach``
        half the wall plus the pre-grasp clearance (the inner pad starts in the cavity).

    """
    quadric = region if frame is None else frame
    axes = np.asarray(quadric.rotation, dtype=np.float64)
    up = np.asarray(plane.normal, dtype=np.float64)
    axis = axes[:, 2] if float(axes[:, 2] @ up) > 0.0 else -axes[:, 2]
    centre = np.asarray(quadric.center, dtype=np.float64)
    vertices = region_vertices(mesh, region)
    heights = (vertices - centre) @ axis
    radii = np.linalg.norm((vertices - centre) - np.outer(heights, axis), axis=1)
    if len(vertices) == 0 or not np.all(np.isfinite(radii)):
        return []
    top = float(heights.max())
    reach = float(radii.max()) + _OUTSIDE
    # A vessel's mouth is empty: mesh vertices near the axis within a pad length of the top
    # (a lid, a neck) rule the region out before any ray is cast.
    offsets = np.asarray(mesh.vertices, dtype=np.float64) - centre
    along = offsets @ axis
    near = (along >= top - gripper.pad_length) & (np.linalg.norm(
        offsets - np.outer(along, axis), axis=1) <= _MOUTH * float(radii.max()))
    if np.any(near):
        return []
    scene = RayScene.of_clean_mesh(mesh)
    directions = _azimuths(mesh, centre, axis)
    inward = -directions
    k = len(directions)
    probe = centre + (top - _PROBE_BELOW) * axis + reach * directions
    entry, thickness, gap = _walls(scene, probe, inward)
    limit = rim_wall_limit(gripper)
    room = gripper.finger_thickness + 2.0 * gripper.pregrasp_clearance
    # The wall's top: a ray down through the middle of the wall from above the object.
    middle = entry + 0.5 * np.where(np.isfinite(thickness), thickness, 0.0)[:, None] * inward
    height = float(np.max((np.asarray(mesh.vertices) - centre) @ axis)) - top + _OUTSIDE
    down = _hits(scene, middle + height * axis, np.tile(-axis, (k, 1)))
    wall_top = (top - _PROBE_BELOW) + height - down  # along the axis, from the centre
    # The cavity is open upwards: nothing above its middle.
    cavity = entry + (np.where(np.isfinite(thickness), thickness, 0.0)
                      + 0.5 * np.where(np.isfinite(gap), gap, 0.0))[:, None] * inward
    above = _hits(scene, cavity, np.tile(axis, (k, 1)))
    ok = ((thickness <= limit) & (gap >= room) & np.isfinite(gap) & np.isfinite(down)
          & ~np.isfinite(above))
    pad_centre = wall_top - (0.5 * gripper.pad_length + RIM_TOP_MARGIN + 0.5 * thickness)
    pad_bottom = pad_centre - 0.5 * gripper.pad_length + 0.001
    rows = np.flatnonzero(ok & np.isfinite(pad_centre))
    if len(rows) == 0:
        return []
    at_centre = _walls(scene, centre + pad_centre[rows, None] * axis
                       + reach * directions[rows], inward[rows])
    at_bottom = _walls(scene, centre + pad_bottom[rows, None] * axis
                       + reach * directions[rows], inward[rows])
    postures = []
    for j, i in enumerate(rows.tolist()):
        t_c, t_b = float(at_centre[1][j]), float(at_bottom[1][j])
        gaps = np.array([at_centre[2][j], at_bottom[2][j]])
        # One wall from the top to the pads' lower edge, with the cavity behind it.
        walls = np.array([thickness[i], t_c, t_b])
        if not (np.all(np.isfinite(gaps)) and np.all(gaps >= room) and np.all(walls <= limit)
                and walls.max() - walls.min() <= _WALL_CHANGE * walls.max()):
            continue
        position = at_centre[0][j] + 0.5 * t_c * inward[i]
        # Approach against the support normal; the closing axis its horizontal inward part.
        closing = inward[i] - float(inward[i] @ up) * up
        closing /= np.linalg.norm(closing)
        postures.append(Posture(
            surface_id=int(region.id), surface_type=SurfaceType(int(region.surface_type)),
            index=RIM_FIRST_INDEX + i, position=np.asarray(position, dtype=np.float64),
            rotation=gripper_rotation(closing, -up), nominal_opening=None,
            both_pads_on_target=False, closing_reach=0.5 * t_c + gripper.pregrasp_clearance,
            any_region=True))
    return postures
