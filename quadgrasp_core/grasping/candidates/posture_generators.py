"""
The posture generators by surface type (``GENERATORS``), in the order their postures are listed.

A ``PostureGenerator`` says which (region, frame) pairs of ``regions.graspable_frames`` it
serves and makes their postures (``postures.py``; families described in docs/postures.md).
``region_postures`` concatenates, for one pair, the postures of every generator that applies,
in registration order: the candidate indices and order of a plan follow from it. The region
types with postures of their own quadric (``graspable_types()``) are the union of the
generators' ``surface_types``.
"""

import dataclasses

from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates import postures, rims, tabletop
from quadgrasp_core.grasping.candidates.region_frames import CylinderFrame
from quadgrasp_core.registry import Registry

__all__ = ['GENERATORS', 'GRASPABLE_TYPES', 'graspable_types', 'PostureGenerator',
           'region_postures']


@dataclasses.dataclass(frozen=True)
class PostureGenerator:
    """
    One family of candidate postures.

    Attributes
    ----------
    applies : callable
        ``applies(region, frame, plane) -> bool``: whether it serves this region (``frame``:
        None, a ``PlaneFrame`` or a ``CylinderFrame``; ``plane``: the support plane or None).
    generate : callable
        ``generate(region, frame, gripper, mesh, plane) -> list of postures.Posture``.
    surface_types : frozenset of SurfaceType
        The region types it plans on with their own quadric (empty for frame-based ones).
    rays : bool
        True: ``generate`` takes the object's ray scene as a sixth argument
        (``geometry.rays.RayScene`` or None: the generator builds one).

    """

    applies: object
    generate: object
    surface_types: frozenset = frozenset()
    rays: bool = False


#: The posture generators, in the order their postures are listed for a region.
GENERATORS = Registry('posture generator')


def graspable_types():
    """Return the region types that have postures of their own quadric (a frozenset)."""
    return frozenset().union(*(GENERATORS[name].surface_types for name in GENERATORS))


def _own_type(region):
    return SurfaceType(int(region.surface_type)) in graspable_types()


def region_postures(region, frame, gripper, mesh, plane, scene=None):
    """
    Return the postures of every generator that applies to ``(region, frame)``, in order.

    ``scene``: the object's ``geometry.rays.RayScene`` for the generators that cast rays
    (None: they build their own).
    """
    out = []
    for name in GENERATORS:
        generator = GENERATORS[name]
        if generator.applies(region, frame, plane):
            extra = (scene,) if generator.rays else ()
            out.extend(generator.generate(region, frame, gripper, mesh, plane, *extra))
    return out


# ---- the built-in generators, in the order of their candidate indices

def _quadric_applies(region, frame, plane):
    return SurfaceType(int(region.surface_type)) in postures.QUADRIC_TYPES


def _quadric(region, frame, gripper, mesh, plane):
    return postures.postures_for_region(region, gripper, mesh)


def _patch_applies(region, frame, plane):
    return _own_type(region) and frame is not None


def _patch(region, frame, gripper, mesh, plane):
    return postures.flat_postures(frame, gripper, postures.PATCH_FIRST_INDEX)


def _near_cylinder_applies(region, frame, plane):
    return not _own_type(region) and isinstance(frame, CylinderFrame)


def _near_cylinder(region, frame, gripper, mesh, plane):
    return postures.near_cylinder_postures(frame)


def _frame_applies(region, frame, plane):
    return not _own_type(region) and not isinstance(frame, CylinderFrame)


def _frame(region, frame, gripper, mesh, plane):
    return postures.flat_postures(frame, gripper)


def _support_applies(region, frame, plane):
    return plane is not None and (_own_type(region) or isinstance(frame, CylinderFrame))


def _support(region, frame, gripper, mesh, plane):
    if _own_type(region):
        return postures.support_postures(region, gripper, plane, mesh)
    return postures.support_postures(frame, gripper, plane)


GENERATORS.register('quadric', PostureGenerator(_quadric_applies, _quadric,
                                                surface_types=postures.QUADRIC_TYPES))
GENERATORS.register('patch', PostureGenerator(_patch_applies, _patch))
GENERATORS.register('near_cylinder', PostureGenerator(_near_cylinder_applies, _near_cylinder))
GENERATORS.register('flat_frame', PostureGenerator(_frame_applies, _frame))
GENERATORS.register('support', PostureGenerator(_support_applies, _support))
GENERATORS.register('rim', PostureGenerator(
    rims.rim_applies, lambda region, frame, gripper, mesh, plane: rims.rim_postures(
        region, gripper, mesh, plane, frame)))
GENERATORS.register('table', PostureGenerator(
    tabletop.table_applies, lambda region, frame, gripper, mesh, plane, scene: (
        tabletop.table_postures(region, gripper, mesh, plane, scene)), rays=True))

#: The region types of the built-in generators (``graspable_types()`` follows registrations).
GRASPABLE_TYPES = graspable_types()
