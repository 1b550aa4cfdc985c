"""
The graspable regions of a prepared object, and the posture frames planned on them.

Ellipsoids and elliptic cylinders that are convex (the paper), plus planes (an extension, see
``postures.py``), of the requested types, whose median largest principal curvature over the
region is at most ``max_curvature`` (Sec. V: "surfaces curved more than a threshold are
skipped"). Of the other types: when planes are requested, regions whose normals are coherent
(``region_frames.patch_frame``: a scanned box face fitted with a nearly flat quadric); when
ellipsoids are requested, convex two-sheet hyperboloids and elliptic paraboloids that are
locally convex at their centroid (``region_frames.local_ellipsoid_frame``); when elliptic cylinders
are requested, convex one-sheet hyperboloids that the gripper's pad sees as cylinders
(``region_frames.near_cylinder_frame``). Grasps on them report the region's own type.
"""

from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import check_deadline
from quadgrasp_core.grasping.candidates.posture_generators import graspable_types
from quadgrasp_core.grasping.candidates.region_frames import local_ellipsoid_frame
from quadgrasp_core.grasping.candidates.region_frames import near_cylinder_frame, patch_frame

# Regions between two deadline checks while selecting the graspable regions and making their
# surface postures: a soup region costs about 1 ms, a check about 1 us, so a check every 4
# regions keeps the gap far below a budget's 50 ms slack even on a loaded machine (at 64 the
# gaps reached 64-94 ms and a 0.6 s budget was overrun by 126 ms under CI load).
CHECK_EVERY = 4


def graspable_frames(graspable, surface_types, max_curvature, gripper, deadline=None):
    """
    Return ``[(region, frame_or_None)]`` of the regions postures are made for, in id order.

    ``graspable``: an ``objects.GraspableObject``; ``surface_types``: frozenset of SurfaceType
    or None (all graspable types); ``max_curvature``: 1/m; ``gripper``: ``gripper.Gripper``
    (the near-cylinder test compares the region's sag over the pad with the indentation).
    The frame is None for the paper's own postures, a ``region_frames.PlaneFrame`` (patch or
    local-ellipsoid postures) or a ``region_frames.CylinderFrame`` (near-cylinder postures).
    ``deadline``: checked every ``CHECK_EVERY`` regions (``errors.check_deadline``; None: the
    thread's ambient deadline, if any), since a triangle soup has thousands of regions.
    """
    own = graspable_types()
    allowed = own if surface_types is None else own & surface_types
    mesh = graspable.mesh
    selected = []
    for count, region in enumerate(graspable.regions):
        if count % CHECK_EVERY == 0:
            check_deadline(deadline, 'selecting the graspable regions')
        surface_type = SurfaceType(int(region.surface_type))
        if surface_type not in own:
            frame = None
            if SurfaceType.PLANE in allowed:
                frame = patch_frame(mesh, region)
            if frame is None and SurfaceType.ELLIPSOID in allowed:
                frame = local_ellipsoid_frame(mesh, region, max_curvature)
            if (frame is None and SurfaceType.ELLIPTIC_CYLINDER in allowed
                    and graspable.region_curvature(region.id) <= max_curvature):
                frame = near_cylinder_frame(mesh, region, gripper)
            if frame is not None:
                selected.append((region, frame))
            continue
        if surface_type not in allowed:
            continue
        frame = None
        if surface_type != SurfaceType.PLANE:
            if not bool(region.convex):
                continue
            if graspable.region_curvature(region.id) > max_curvature:
                continue
            frame = patch_frame(mesh, region)
        selected.append((region, frame))
    return selected
