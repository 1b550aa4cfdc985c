"""
Candidate gripper postures per surface region (Sec. V of the paper, plus extensions).

A ``Posture`` is a nominal gripper pose (gripper frame of ``gripper.py``: origin midway between
the pad centres, +z approach, +y closing) before the pads are closed on the mesh
(``collision.py``). The families (ellipsoid, cylinder, plane, patch, local-ellipsoid,
near-cylinder, support and surface postures) and their candidate indices are described in
docs/postures.md; ``posture_generators`` lists them per region in index order. Indices are
stable: a posture keeps its index when others of its region are rejected.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates.region_frames import CylinderFrame, region_axes
from quadgrasp_core.grasping.candidates.region_frames import region_face_areas, region_vertices
from quadgrasp_core.gripper import gripper_rotation

#: Surface types with postures of their own quadric (``postures_for_region``).
QUADRIC_TYPES = frozenset(
    {SurfaceType.ELLIPSOID, SurfaceType.ELLIPTIC_CYLINDER, SurfaceType.PLANE})

# Clearance between the palm face and a plane region's near edge in the shallow plane
# posture, metres: the palm stops this far short of the edge.
PLANE_PALM_CLEARANCE = 0.005
# Two plane postures closer than this along the approach axis are one, metres.
PLANE_POSITION_MERGE = 0.001
# Candidate index of the first patch posture of an ellipsoid or cylinder region (after the
# paper's 24).
PATCH_FIRST_INDEX = 24
# An ellipsoid region whose quadric centre lies outside its extent along an axis is a band
# around that axis (the side of a rod, see covered_part_offsets) when the area-weighted mean
# |n . axis| of its faces is at most this (normals on average within about 12 degrees of
# perpendicular to the axis; a hemisphere reads 0.5, the cap at a long quadric's pole 0.6 and
# more, a marker's slightly tapered barrel about 0.01).
BAND_AXIAL_NORMAL = 0.2
#: First candidate index of the support postures (after the patch postures' 24..31).
SUPPORT_FIRST_INDEX = 40
# A principal axis whose direction is within this cosine of the support normal (20 degrees)
# gives no closing direction of the support postures: its projection onto the plane is short.
SUPPORT_VERTICAL_COSINE = math.cos(math.radians(20.0))
# Two closing directions of the support postures closer than this cosine (10 degrees) are one.
SUPPORT_SAME_DIRECTION = math.cos(math.radians(10.0))
# Metres added to the least fingertip height (support_clearance + pad_length / 2 above the
# plane) when a support posture is raised, so that rounding does not reject it.
SUPPORT_HEIGHT_MARGIN = 0.001
#: First candidate index of the surface postures (after the support postures' 40..).
SURFACE_FIRST_INDEX = 64
#: Most surface points of one region that get surface postures.
SURFACE_POINTS = 6
#: Candidate indices per surface point (four approach directions without a support plane,
#: five with one; each at the point and shallow).
SURFACE_DIRECTIONS = 10
# Turn of the tilted surface approaches about the closing axis from the most downward one,
# radians (45 degrees: between top-down and from the side).
SURFACE_TILT = math.radians(45.0)
# Metres inside the face that the thickness ray starts (clear of the face itself).
SURFACE_INSIDE = 1e-5
# Relative tolerance of the surface point sampling's ties (squared distances within 1e-9 of
# the extreme are equal, so a scaled or rotated copy picks the same points).
SURFACE_TIE = 1e-9


@dataclasses.dataclass(frozen=True)
class Posture:
    """
    One candidate gripper pose on a region, before the pads are closed on the mesh.

    Attributes
    ----------
    surface_id : int
        Id of the target region.
    surface_type : SurfaceType
        Type of the target region.
    index : int
        Candidate index within the region (see the module docstring).
    position : (3,) float64, metres
        Nominal grasp centre in the mesh frame.
    rotation : (3, 3) float64
        Columns: gripper x, y (closing), z (approach) in the mesh frame; right-handed.
    nominal_opening : float or None, metres
        Opening the quadric predicts (twice the semi-axis along the closing axis); None for
        planes, whose opposite side is not part of the region.
    both_pads_on_target : bool
        True when both pads must land on the target region (ellipsoid, cylinder); False when
        only the pad at -y must (plane).
    edge_contact : bool
        True for support postures: a pad may touch the target with part of its face, its
        centre passing beside the object (a low object lying on the table); False: the pad
        centre must land on the target.
    closing_reach : float or None, metres
        Where the pads start along the closing axis from ``position`` (the open gripper's
        half opening, surface postures); None: from outside the whole mesh.
    any_region : bool
        True for surface postures: the pads may touch any region (the mesh contact model
        integrates whatever they press on); False: the pads named by
        ``both_pads_on_target`` must touch the target region.

    """

    surface_id: int
    surface_type: SurfaceType
    index: int
    position: np.ndarray
    rotation: np.ndarray
    nominal_opening: object
    both_pads_on_target: bool
    edge_contact: bool = False
    closing_reach: object = None
    any_region: bool = False


def covered_part_offsets(mesh, region):
    """
    Return where an elongated ellipsoid region's postures go, as offsets along its axes, or None.

    ``mesh`` is the decomposition's ``CleanMesh``, ``region`` a convex ellipsoid
    ``surfaces.Region``. The result, (3,) float64 metres in the quadric's frame (the columns
    of its re-orthonormalised rotation), is non-zero only along the axes k where the quadric's
    centre lies outside the region's vertex extent [lo_k, hi_k] (the fit covers one part of a
    long body), there the middle (lo_k + hi_k) / 2 of that extent. None (the paper's postures
    at the centre) when the centre lies within the extent along every axis, when the region is
    not a band around each such axis (its area-weighted mean |n . r_k| exceeds
    ``BAND_AXIAL_NORMAL``: the cap at the quadric's pole, not the side of a rod), or when the
    point lies outside the quadric.
    """
    faces = np.asarray(region.face_indices, dtype=np.int64)
    if len(faces) == 0:
        return None
    axes = region_axes(region)
    center = np.asarray(region.center, dtype=np.float64)
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    points = region_vertices(mesh, region)
    local = (points - center) @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    outside = (lo > 0.0) | (hi < 0.0)
    if not np.any(outside):
        return None
    areas = np.asarray(mesh.face_areas, dtype=np.float64)[faces]
    if not float(areas.sum()) > 0.0:
        return None
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[faces]
    axial = (areas[:, None] * np.abs(normals @ axes)).sum(axis=0) / float(areas.sum())
    if np.any(axial[outside] > BAND_AXIAL_NORMAL):
        return None
    offsets = np.where(outside, 0.5 * (lo + hi), 0.0)
    if not float(np.sum((offsets / semi) ** 2)) < 1.0:
        return None
    return offsets


def _ellipsoid_postures(region, offsets=None):
    axes = region_axes(region)
    center = np.asarray(region.center, dtype=np.float64)
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    if offsets is None:
        offsets = np.zeros(3)
    # Half-chord of the ellipsoid along each axis through the posture centre (the semi-axes
    # when it is the quadric's centre).
    scaled = (np.asarray(offsets, dtype=np.float64) / semi) ** 2
    chords = semi * np.sqrt(np.maximum(0.0, 1.0 - (float(scaled.sum()) - scaled)))
    position = center + axes @ offsets
    postures = []
    index = 0
    for axis in range(3):
        for sign in (1.0, -1.0):
            approach = sign * axes[:, axis]
            first = (axis + 1) % 3
            y0 = axes[:, first]
            side = np.cross(approach, y0)
            for quarter in range(4):
                angle = 0.5 * math.pi * quarter
                closing = math.cos(angle) * y0 + math.sin(angle) * side
                closing_axis = first if quarter % 2 == 0 else 3 - axis - first
                postures.append(Posture(
                    surface_id=int(region.id), surface_type=SurfaceType.ELLIPSOID, index=index,
                    position=position.copy(), rotation=gripper_rotation(closing, approach),
                    nominal_opening=2.0 * float(chords[closing_axis]),
                    both_pads_on_target=True))
                index += 1
    return postures


def _cylinder_postures(region, surface_type=SurfaceType.ELLIPTIC_CYLINDER):
    axes = region_axes(region)
    center = np.asarray(region.center, dtype=np.float64)
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    length = float(region.length)
    offsets = (0.0, 0.25 * length, -0.25 * length)
    postures = []
    index = 0
    for axis in (0, 1):
        other = 1 - axis
        for sign in (1.0, -1.0):
            approach = sign * axes[:, axis]
            for closing_sign in (1.0, -1.0):
                closing = closing_sign * axes[:, other]
                rotation = gripper_rotation(closing, approach)
                for offset in offsets:
                    postures.append(Posture(
                        surface_id=int(region.id), surface_type=surface_type, index=index,
                        position=center + offset * axes[:, 2], rotation=rotation,
                        nominal_opening=2.0 * float(semi[other]), both_pads_on_target=True))
                    index += 1
    return postures


def _shallow_reach(gripper):
    """
    Return the deepest pad centre below a region's near edge, metres (plane and surface postures).

    The palm stops ``PLANE_PALM_CLEARANCE`` short of the edge, but the whole pad reaches past it.
    """
    return max(gripper.finger_depth - 0.5 * gripper.pad_length - PLANE_PALM_CLEARANCE,
               0.5 * gripper.pad_length)


def raised_above(plane, gripper, position, rotation, half_span):
    """
    Return ``(position, raised)``: a pose lifted along the normal until its fingers clear it.

    The lowest point of the fingers' tips (the tips' edge across the finger width, the outer
    finger face ``half_span`` metres from the centre along the closing axis) must be at least
    ``support_clearance + SUPPORT_HEIGHT_MARGIN`` above the plane; ``raised`` says whether the
    pose had to be lifted.
    """
    up = np.asarray(plane.normal, dtype=np.float64)
    lowest = (float(up @ position) + float(plane.offset)
              + gripper.fingertip_z * float(rotation[:, 2] @ up)
              - 0.5 * gripper.finger_width * abs(float(rotation[:, 0] @ up))
              - half_span * abs(float(rotation[:, 1] @ up)))
    least = gripper.support_clearance + SUPPORT_HEIGHT_MARGIN
    if lowest < least:
        return position + (least - lowest) * up, True
    return position, False


def _plane_postures(region, gripper, surface_type=SurfaceType.PLANE, first_index=0):
    axes = region_axes(region)
    centroid = np.asarray(region.centroid, dtype=np.float64)
    center = np.asarray(region.center, dtype=np.float64)
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    closing = -axes[:, 2]
    reach = _shallow_reach(gripper)
    postures = []
    index = first_index
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            approach = sign * axes[:, axis]
            rotation = gripper_rotation(closing, approach)
            half = float(semi[axis])
            # Along the approach: the region spans center +- half; the gripper comes from the
            # side of center - half * approach (its near edge).
            near_edge = float((center - centroid) @ approach) - half
            positions = [centroid]
            shallow = near_edge + min(reach, half)
            if shallow < -PLANE_POSITION_MERGE:
                positions.append(centroid + shallow * approach)
            for slot in range(2):
                if slot < len(positions):
                    postures.append(Posture(
                        surface_id=int(region.id), surface_type=surface_type, index=index,
                        position=positions[slot], rotation=rotation,
                        nominal_opening=None, both_pads_on_target=False))
                index += 1
    return postures


def near_cylinder_postures(frame):
    """Return the 24 cylinder postures (see the module docstring) of a ``CylinderFrame``."""
    return _cylinder_postures(frame, surface_type=frame.surface_type)


def flat_postures(frame, gripper, first_index=0):
    """Return the plane postures (see the module docstring) of a ``region_frames.PlaneFrame``."""
    return _plane_postures(frame, gripper, surface_type=frame.surface_type,
                           first_index=first_index)


def postures_for_region(region, gripper, mesh=None):
    """
    Return the candidate postures of one region (list of ``Posture``, in index order).

    ``region`` is a ``surfaces.Region``; ``gripper`` a ``gripper.Gripper`` (used by the plane
    postures' reach); ``mesh`` the decomposition's ``CleanMesh`` (None: ellipsoid postures
    at the quadric's centre always, without the covered-part placement of
    ``covered_part_offsets``). Regions of other types than ``QUADRIC_TYPES``, and ellipsoid
    or cylinder regions that are not convex (the inside of a mug's wall), give no postures.
    """
    surface_type = SurfaceType(int(region.surface_type))
    if surface_type not in QUADRIC_TYPES:
        return []
    if surface_type == SurfaceType.PLANE:
        return _plane_postures(region, gripper)
    if not bool(region.convex):
        return []
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    if surface_type == SurfaceType.ELLIPSOID:
        if not np.all(np.isfinite(semi)) or np.any(semi <= 0.0):
            return []
        offsets = None if mesh is None else covered_part_offsets(mesh, region)
        return _ellipsoid_postures(region, offsets)
    if not np.all(np.isfinite(semi[:2])) or np.any(semi[:2] <= 0.0):
        return []
    if not math.isfinite(float(region.length)) or float(region.length) < 0.0:
        return []
    return _cylinder_postures(region)


def support_postures(region, gripper, plane, mesh=None):
    """
    Return the top-down support postures of a region (see the module docstring).

    Parameters
    ----------
    region : surfaces.Region or CylinderFrame
        An ellipsoid or elliptic cylinder region, or a near-cylinder frame (other regions and
        frames give none).
    gripper : gripper.Gripper
        Pad length and support clearance (the least fingertip height).
    plane : scene.SupportPlane
        The support plane in the mesh frame (``normal`` into free space, ``offset``).
    mesh : decomposition.meshes.CleanMesh, optional
        For the covered-part placement of ellipsoid centres (``covered_part_offsets``).

    Returns
    -------
    list of Posture
        Indices from ``SUPPORT_FIRST_INDEX``; ``nominal_opening`` None (the pads' closing on
        the mesh gives the width).

    """
    surface_type = SurfaceType(int(region.surface_type))
    is_frame = isinstance(region, CylinderFrame)
    if not is_frame and (surface_type not in (SurfaceType.ELLIPSOID,
                                              SurfaceType.ELLIPTIC_CYLINDER)
                         or not bool(region.convex)):
        return []
    axes = np.asarray(region.rotation, dtype=np.float64)
    if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
        return []
    up = np.asarray(plane.normal, dtype=np.float64)
    center = np.asarray(region.center, dtype=np.float64)
    cylinder = is_frame or surface_type == SurfaceType.ELLIPTIC_CYLINDER
    if cylinder:
        length = float(region.length)
        if not math.isfinite(length):
            return []
        centres = [center + offset * axes[:, 2]
                   for offset in (0.0, 0.25 * length, -0.25 * length)]
        candidates = (0, 1)
    else:
        offsets = None if mesh is None else covered_part_offsets(mesh, region)
        centres = [center + (axes @ offsets if offsets is not None else 0.0)]
        candidates = (0, 1, 2)
    closings = []
    for axis in candidates:
        direction = axes[:, axis]
        if abs(float(direction @ up)) > SUPPORT_VERTICAL_COSINE:
            continue
        horizontal = direction - (direction @ up) * up
        horizontal /= np.linalg.norm(horizontal)
        if all(abs(float(horizontal @ other)) < SUPPORT_SAME_DIRECTION for other in closings):
            closings.append(horizontal)
    postures = []
    index = SUPPORT_FIRST_INDEX
    for closing in closings:
        rotation = gripper_rotation(closing, -up)
        for position in centres:
            # Top-down with a horizontal closing axis: the tips' height is the only term.
            position, _ = raised_above(plane, gripper, position, rotation,
                                       0.5 * gripper.max_opening + gripper.finger_thickness)
            postures.append(Posture(
                surface_id=int(region.id), surface_type=surface_type, index=index,
                position=np.asarray(position, dtype=np.float64).copy(), rotation=rotation,
                nominal_opening=None, both_pads_on_target=True, edge_contact=True))
            index += 1
    return postures


def surface_points(region, gripper, mesh, anchor=None):
    """
    Return the surface points of a region that get surface postures (see the module).

    ``region`` is a ``surfaces.Region``, ``gripper`` gives the spacing (``pad_width``),
    ``mesh`` is the decomposition's ``CleanMesh``, ``anchor`` (3,) float64 metres the
    object's centre of mass at uniform density (``GraspableObject.torque_reference``; None:
    none). Returns ``(points (k, 3) float64 metres, normals (k, 3) float64 unit outward)``,
    k <= ``SURFACE_POINTS``, in a deterministic order: the face centroid nearest the anchor
    (a pad there holds the weight with the least torque), the one nearest the region's area
    centroid, then farthest-point sampling, all at least a pad width apart.
    """
    empty = (np.zeros((0, 3)), np.zeros((0, 3)))
    faces, areas, total = region_face_areas(mesh, region)
    if not total > 0.0:
        return empty
    centroids = np.asarray(mesh.vertices, dtype=np.float64)[
        np.asarray(mesh.faces)[faces]].mean(axis=1)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[faces]
    lengths = np.linalg.norm(normals, axis=1)
    mean = (areas[:, None] * centroids).sum(axis=0) / total
    spacing = (gripper.pad_width) ** 2

    def squared(point):
        return ((centroids - point) ** 2).sum(axis=1)

    def nearest(point):
        # Ties (a symmetric region) go to the lowest face index, whatever the round-off: a
        # value within SURFACE_TIE of the extreme counts as the extreme.
        near = squared(point)
        return int(np.flatnonzero(near <= near.min() + SURFACE_TIE * (near.max() + 1e-300))[0])

    seeds = [mean] if anchor is None else [np.asarray(anchor, dtype=np.float64), mean]
    chosen = [nearest(seeds[0])]
    far = squared(centroids[chosen[0]])
    for seed in seeds[1:]:
        j = nearest(seed)
        if far[j] >= spacing:
            chosen.append(j)
            far = np.minimum(far, squared(centroids[j]))
    while len(chosen) < min(SURFACE_POINTS, len(faces)):
        j = int(np.flatnonzero(far >= far.max() * (1.0 - SURFACE_TIE))[0])
        if not far[j] >= spacing:
            break
        chosen.append(j)
        far = np.minimum(far, squared(centroids[j]))
    chosen = np.array([j for j in chosen if lengths[j] > 0.0], dtype=np.int64)
    if len(chosen) == 0:
        return empty
    return centroids[chosen], normals[chosen] / lengths[chosen, None]


def surface_thickness(scene, points, normals, deadline=None):
    """
    Return how far each closing line runs in the material from its surface point.

    ``scene`` is the object's ``rays.RayScene``; ``points`` (k, 3) float64 metres and
    ``normals`` (k, 3) float64 unit outward from ``surface_points``. Returns (k,) float64
    metres: the distance along the inward normal to the first face hit from just inside
    (``SURFACE_INSIDE``), ``inf`` when none is (an open mesh).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0)
    inward = -np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    _, distances = scene.first_hits(points + SURFACE_INSIDE * inward, inward,
                                    deadline=deadline, stage='measuring surface thickness')
    return np.asarray(distances, dtype=np.float64) + SURFACE_INSIDE


def surface_approaches(closing, reference, plane):
    """Return the approach directions of one surface point (list of (3,) unit vectors)."""
    if plane is None:
        t1 = reference - (reference @ closing) * closing
        if np.linalg.norm(t1) < 0.1:
            t1 = np.eye(3)[int(np.argmin(np.abs(closing)))]
            t1 = t1 - (t1 @ closing) * closing
        t1 = t1 / np.linalg.norm(t1)
        t2 = np.cross(closing, t1)
        return [t1, -t1, t2, -t2]
    up = np.asarray(plane.normal, dtype=np.float64)
    down = -up - float(-up @ closing) * closing
    if abs(float(up @ closing)) > SUPPORT_VERTICAL_COSINE:
        return []  # the closing axis within 20 degrees of the normal: a finger below
    down = down / np.linalg.norm(down)
    side = np.cross(closing, down)
    return [down] + [math.cos(a) * down + math.sin(a) * side
                     for a in (SURFACE_TILT, -SURFACE_TILT, 2.0 * SURFACE_TILT,
                               -2.0 * SURFACE_TILT)]


def surface_postures(region, gripper, points, normals, thickness, plane=None, mesh=None):
    """
    Return the surface postures of one region (see the module docstring).

    Parameters
    ----------
    region : surfaces.Region or region frame
        The region (``id``, ``surface_type``, ``rotation`` for the reference direction).
    gripper : gripper.Gripper
        ``max_opening``, pad and finger sizes, ``support_clearance``.
    points, normals : (k, 3) float64, metres and unit outward
        From ``surface_points``.
    thickness : (k,) float64, metres
        From ``surface_thickness``.
    plane : scene.SupportPlane, optional
        The support plane in the mesh frame; None: the four tangent approaches.
    mesh : decomposition.meshes.CleanMesh, optional
        For the shallow variants: the region's vertices give its near edge along each
        approach. None: no shallow variants.

    Returns
    -------
    list of Posture
        Indices ``SURFACE_FIRST_INDEX + SURFACE_DIRECTIONS * point + 2 * direction + slot``
        (slot 0 at the point, 1 the shallow variant).

    """
    surface_type = SurfaceType(int(region.surface_type))
    rotation = np.asarray(region.rotation, dtype=np.float64)
    reference = rotation[:, 0] if rotation.shape == (3, 3) and np.all(
        np.isfinite(rotation)) else np.array([1.0, 0.0, 0.0])
    half_open = 0.5 * gripper.max_opening
    vertices = None
    if mesh is not None and hasattr(region, 'face_indices'):
        vertices = region_vertices(mesh, region)
    reach = _shallow_reach(gripper)
    postures = []
    for k in range(len(points)):
        depth = float(thickness[k])
        if not depth < gripper.max_opening:
            continue
        closing = -np.asarray(normals[k], dtype=np.float64)
        centre = np.asarray(points[k], dtype=np.float64) + 0.5 * depth * closing
        offsets = None if vertices is None else vertices - points[k]
        for d, approach_dir in enumerate(surface_approaches(closing, reference, plane)):
            rotation = gripper_rotation(closing, approach_dir)
            starts = [centre]
            if offsets is not None:
                near_edge = float(np.min(offsets @ approach_dir))
                if near_edge + reach < -PLANE_POSITION_MERGE:
                    starts.append(centre + (near_edge + reach) * approach_dir)
            for slot, start in enumerate(starts):
                raised = False
                if plane is not None:
                    # The outer finger face of the gripper opened by the pre-grasp clearance.
                    start, raised = raised_above(
                        plane, gripper, start, rotation,
                        0.5 * depth + gripper.pregrasp_clearance + gripper.finger_thickness)
                postures.append(Posture(
                    surface_id=int(region.id), surface_type=surface_type,
                    index=SURFACE_FIRST_INDEX + SURFACE_DIRECTIONS * k + 2 * d + slot,
                    position=np.asarray(start, dtype=np.float64).copy(), rotation=rotation,
                    nominal_opening=None, both_pads_on_target=False, edge_contact=raised,
                    closing_reach=half_open, any_region=True))
    return postures
