"""
Executable grasps: support plane, approach cone, approach path and stroke margin (no ROS).

Pure functions over arrays that decide whether a planned grasp can be executed by a robot
arm, beyond the grasp itself being stable and collision free at its pose (see
``docs/executable_grasps.md`` for the rules and their defaults).

Conventions (those of ``gripper.py``): SI units; a grasp pose is ``position`` (3,) metres and
``rotation`` (3, 3) float64 whose columns are the gripper x, y, z axes in the object (mesh)
frame; +z is the approach direction (palm towards object), +y the closing direction (from the
pad at -y towards the pad at +y), x = y cross z. The boxes of the pads, fingers and palm in the
gripper frame are listed in ``support``.

The rules live in ``support`` (the gripper's clearance above the support plane,
``scene.SupportPlane``) and ``approach`` (approach cone, approach path, stroke margin); this
module gathers their names.

The approach path is the straight translation along +z from the pre-grasp pose, ``standoff``
metres back along -z, to the grasp pose, with the gripper open at ``width + 2 * clearance``
(capped at ``max_opening``); at the grasp pose the fingers then close to ``width``.
"""

from quadgrasp_core.grasping.approach import (
    approach_angles, approach_direction_from_vector, approach_path_box_arrays,
    approach_path_boxes, Box, DEFAULT_APPROACH_CONE, DEFAULT_PREGRASP_CLEARANCE,
    DEFAULT_STANDOFF, path_collides, path_collisions, PATH_PARTS, stroke_ok,
    within_approach_cone)
from quadgrasp_core.grasping.support import (
    DEFAULT_SUPPORT_MARGIN, gripper_box_corners, GRIPPER_PARTS, path_support_clearances,
    support_clearances, support_ok)
from quadgrasp_core.scene import lowest_support_plane, support_plane_from_coefficients
from quadgrasp_core.scene import SupportPlane

__all__ = ['DEFAULT_APPROACH_CONE', 'DEFAULT_PREGRASP_CLEARANCE', 'DEFAULT_STANDOFF',
           'DEFAULT_SUPPORT_MARGIN', 'GRIPPER_PARTS', 'PATH_PARTS', 'Box', 'SupportPlane',
           'approach_angles', 'approach_direction_from_vector', 'approach_path_box_arrays',
           'approach_path_boxes', 'gripper_box_corners', 'lowest_support_plane',
           'path_collides', 'path_collisions',
           'path_support_clearances', 'stroke_ok', 'support_clearances', 'support_ok',
           'support_plane_from_coefficients', 'within_approach_cone']
