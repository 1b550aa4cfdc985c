"""
MoveIt messages: planned grasps as ``moveit_msgs/Grasp``, objects from their shapes.

Needs the ``moveit_msgs`` interface package (not on PyPI: ``scripts/setup.sh`` builds it from
``../shared/ros-interfaces``; on a ROS install ``ros-jazzy-moveit-msgs``). Import this module
only when it is importable (``quadgrasp_ros.moveit_servers`` checks).

Frames (docs/moveit.md):

- mesh frame M: the frame the planner works in; a core ``Grasp`` gives the gripper frame G
  (origin midway between the pads, z approach, y closing) in M;
- request frame F (``header.frame_id``): ``T_FM`` is the mesh pose;
- parent link P of the end effector: ``T_PG`` is the preset's ``tcp_to_parent``.

``grasp_pose`` is ``T_FP = T_FM T_MG T_PG^-1``. The approach direction is the gripper's +z
expressed in P (``header.frame_id`` = the parent link), as MoveIt's pick pipeline reads it;
the retreat goes against gravity (or along the support plane normal) in F.
"""

import math

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Vector3
from moveit_msgs.msg import Grasp
from moveit_msgs.msg import GripperTranslation
from moveit_msgs.msg import MoveItErrorCodes
from msg_adapters.meshes import mesh_arrays
from msg_adapters.poses import pose_from_msg
from msg_adapters.poses import pose_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import transformed_poses
import numpy as np
from quadgrasp_core.errors import MeshError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.primitives import box
from quadgrasp_core.primitives import elliptic_cylinder
from quadgrasp_core.primitives import sphere
from quadgrasp_core.scene import Obstacle
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_core.serving.requests import PlanRequest
from quadgrasp_core.vectors import unit_vector3
from shape_msgs.msg import SolidPrimitive
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint
import trimesh

#: The shortest approach MoveIt may accept is this fraction of the checked approach path
#: (``pregrasp_distance``, the planner's standoff, checked collision-free over its length).
MIN_APPROACH_FRACTION = 0.5
#: Retreat (lift) after the grasp, against gravity: desired and least distance, metres.
RETREAT_DISTANCE = 0.1
MIN_RETREAT_DISTANCE = 0.05
#: ``time_from_start`` of the single point of the finger postures, seconds.
POSTURE_SECONDS = 0.5
#: Vertices around the circumference of cylinders and cones built from primitives.
PRIMITIVE_SEGMENTS = 48
#: Icosphere level of spheres built from primitives (1280 faces).
PRIMITIVE_SUBDIVISIONS = 3
#: Grid cells along the longest edge of boxes built from primitives.
PRIMITIVE_RESOLUTION = 24
#: The core's outcome codes as MoveItErrorCodes values.
ERROR_CODES = {
    Outcome.SUCCESS: MoveItErrorCodes.SUCCESS,
    Outcome.INVALID_MESH: MoveItErrorCodes.FAILURE,
    Outcome.NO_MESH: MoveItErrorCodes.FAILURE,
    Outcome.MESH_TOO_LARGE: MoveItErrorCodes.FAILURE,
    Outcome.INVALID_REQUEST: MoveItErrorCodes.FAILURE,
    Outcome.NO_SUITABLE_SURFACE: MoveItErrorCodes.PLANNING_FAILED,
    Outcome.NO_FEASIBLE_GRASP: MoveItErrorCodes.PLANNING_FAILED,
    Outcome.TIMED_OUT: MoveItErrorCodes.TIMED_OUT,
    Outcome.INTERNAL_ERROR: MoveItErrorCodes.FAILURE,
}
#: Source string of the error codes.
ERROR_SOURCE = 'quadgrasp'
_PRIMITIVE_NAMES = {SolidPrimitive.BOX: 'box', SolidPrimitive.SPHERE: 'sphere',
                    SolidPrimitive.CYLINDER: 'cylinder', SolidPrimitive.CONE: 'cone'}


class UnsupportedShape(ParameterError):
    """A primitive type that has no mesh here (MoveItErrorCodes.UNRECOGNIZED_GOAL_TYPE)."""


def error_code_msg(code, message=''):
    """Return a ``moveit_msgs/MoveItErrorCodes`` of an ``Outcome`` (or a MoveIt value)."""
    value = ERROR_CODES.get(code, code) if isinstance(code, Outcome) else int(code)
    return MoveItErrorCodes(val=int(value), message=str(message), source=ERROR_SOURCE)


def _dimensions(primitive, count, names):
    """Return the first ``count`` dimensions of a primitive as positive finite floats."""
    values = np.asarray(primitive.dimensions, dtype=np.float64)
    kind = _PRIMITIVE_NAMES[primitive.type]
    if len(values) < count:
        raise ParameterError(f'a {kind} primitive needs {count} dimensions ({", ".join(names)}, '
                             f'metres), got {values.tolist()}')
    values = values[:count]
    if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
        raise ParameterError(f'{kind} dimensions ({", ".join(names)}) must be finite and > 0 m, '
                             f'got {values.tolist()}')
    return values


def primitive_mesh(primitive):
    """
    Return the mesh of a ``shape_msgs/SolidPrimitive``, centred as the message defines it.

    Box (``BOX_X, BOX_Y, BOX_Z``), sphere (``SPHERE_RADIUS``), cylinder (``CYLINDER_HEIGHT``,
    ``CYLINDER_RADIUS``, axis z) and cone (``CONE_HEIGHT``, ``CONE_RADIUS``, tip up): their
    bounding boxes centred on the origin. Box, sphere and cylinder come from
    ``quadgrasp_core.primitives``, the cone from ``trimesh.creation.cone``.

    Returns
    -------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64, outward

    Raises
    ------
    UnsupportedShape
        For PRISM and unknown types.
    ParameterError
        For missing, non-finite or non-positive dimensions.

    """
    kind = int(primitive.type)
    if kind == SolidPrimitive.BOX:
        size = _dimensions(primitive, 3, ('x', 'y', 'z'))
        vertices, faces = box(size, resolution=PRIMITIVE_RESOLUTION)
        return vertices - np.array([0.0, 0.0, size[2] / 2]), faces
    if kind == SolidPrimitive.SPHERE:
        (radius,) = _dimensions(primitive, 1, ('radius',))
        return sphere(radius, subdivisions=PRIMITIVE_SUBDIVISIONS)
    if kind == SolidPrimitive.CYLINDER:
        height, radius = _dimensions(primitive, 2, ('height', 'radius'))
        return elliptic_cylinder(radius, radius, height, segments=PRIMITIVE_SEGMENTS)
    if kind == SolidPrimitive.CONE:
        height, radius = _dimensions(primitive, 2, ('height', 'radius'))
        cone = trimesh.creation.cone(radius, height, sections=PRIMITIVE_SEGMENTS)
        vertices = np.asarray(cone.vertices, dtype=np.float64) - np.array([0, 0, height / 2])
        return vertices, np.asarray(cone.faces, dtype=np.int64)
    raise UnsupportedShape(
        f'solid primitive type {kind} is not supported; send a box ({SolidPrimitive.BOX}), '
        f'sphere ({SolidPrimitive.SPHERE}), cylinder ({SolidPrimitive.CYLINDER}) or cone '
        f'({SolidPrimitive.CONE}), or the shape as a mesh')


def object_parts(meshes, mesh_poses, primitives, primitive_poses, max_faces):
    """
    Return the shapes of an object as ``[(vertices, faces, translation, rotation), ...]``.

    Parameters
    ----------
    meshes, primitives : sequences of shape_msgs Mesh / SolidPrimitive
        The object's shapes.
    mesh_poses, primitive_poses : sequences of geometry_msgs/Pose
        One pose per shape in the object's frame; missing poses are the identity.
    max_faces : int
        Largest total number of triangles (the node's ``max_mesh_faces``).

    Returns
    -------
    list of tuple
        ``vertices (n, 3) float64 m`` in the shape's own frame, ``faces (m, 3) int64``,
        ``translation (3,) m`` and ``rotation (3, 3)`` of the shape in the object's frame.

    Raises
    ------
    MeshError
        No shape, or more than ``max_faces`` triangles (checked before conversion).
    ParameterError
        A NaN pose or bad primitive dimensions; ``UnsupportedShape`` an unknown type.

    """
    if not meshes and not primitives:
        raise MeshError('the object has no meshes and no primitives: send its shape as '
                        'shape_msgs/Mesh or SolidPrimitive (box, sphere, cylinder, cone)')
    total = sum(len(mesh.triangles) for mesh in meshes)
    if total > max_faces:
        raise MeshError(f'the object has {total} triangles, more than max_mesh_faces = '
                        f'{max_faces}: simplify it or raise the parameter max_mesh_faces')
    parts = []
    for shapes_, poses, build in ((meshes, mesh_poses, mesh_arrays),
                                  (primitives, primitive_poses, primitive_mesh)):
        for i, shape in enumerate(shapes_):
            translation, rotation = (pose_from_msg(poses[i]) if i < len(poses)
                                     else (np.zeros(3), np.eye(3)))
            vertices, faces = build(shape)
            parts.append((vertices, faces, translation, rotation))
    return parts


def plan_request(parts, object_translation=None, object_rotation=None, **fields):
    """
    Return the core ``PlanRequest`` of an object's shapes (one mesh, posed by its first shape).

    The mesh frame is the first shape's frame: its pose (composed with the object's pose in
    the request frame) is the request's mesh pose, and the other shapes are expressed in it.
    A single-shape object that moves keeps its mesh (and the node's cached decomposition).

    Parameters
    ----------
    parts : list of tuple
        ``object_parts`` output (shape poses in the object's frame).
    object_translation : (3,) float64, metres, optional
        Object frame origin in the request frame (``CollisionObject.pose``); default zero.
    object_rotation : (3, 3) float64, optional
        Object frame orientation in the request frame; default identity.
    **fields
        Further ``PlanRequest`` fields (``object_id``, ``timeout``, ...).

    Returns
    -------
    quadgrasp_core.serving.requests.PlanRequest

    """
    t_obj = np.zeros(3) if object_translation is None else np.asarray(object_translation, float)
    r_obj = np.eye(3) if object_rotation is None else np.asarray(object_rotation, float)
    _, _, t0, r0 = parts[0]
    vertex_blocks, face_blocks, offset = [], [], 0
    for i, (vertices, faces, translation, rotation) in enumerate(parts):
        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        if i > 0:  # the first shape's vertices stay bit-identical (same content hash)
            # Shape frame -> object frame -> first shape's frame: r0^T (R v + t - t0).
            vertices = vertices @ (r0.T @ rotation).T + r0.T @ (translation - t0)
        vertex_blocks.append(vertices)
        face_blocks.append(np.asarray(faces, dtype=np.int64).reshape(-1, 3) + offset)
        offset += len(vertices)
    vertices = np.concatenate(vertex_blocks)
    faces = np.concatenate(face_blocks)
    return PlanRequest(vertices=vertices, faces=faces, translation=r_obj @ t0 + t_obj,
                       rotation=r_obj @ r0, n_faces=len(faces), n_vertices=len(vertices),
                       **fields)


def obstacle_meshes(obstacles, frame_id, mesh_translation, mesh_rotation, max_faces):
    """
    Return ``moveit_msgs/CollisionObject`` obstacles as meshes in the target's mesh frame.

    Parameters
    ----------
    obstacles : sequence of moveit_msgs/CollisionObject
        Each posed by its ``pose`` (meshes and primitives relative to it) in
        ``header.frame_id``, which must be the request frame ``frame_id`` or empty (no tf here).
    frame_id : str
        The request frame (the target's ``header.frame_id``).
    mesh_translation : (3,) float64, metres
        The target's mesh origin in the request frame (``PlanRequest.translation``).
    mesh_rotation : (3, 3) float64
        The target's mesh orientation in the request frame (``PlanRequest.rotation``).
    max_faces : int
        Largest number of triangles of all obstacles together.

    Returns
    -------
    tuple of scene.Obstacle
        One mesh per shape, in the mesh frame (``PlanRequest.obstacles``).

    Raises
    ------
    ParameterError, MeshError, UnsupportedShape
        As ``object_parts`` (with the obstacle's id), or a frame other than the target's.

    """
    t_mesh = np.asarray(mesh_translation, dtype=np.float64)
    r_mesh = np.asarray(mesh_rotation, dtype=np.float64)
    meshes, total = [], 0
    for obstacle in obstacles:
        name = obstacle.id or '(no id)'
        if obstacle.header.frame_id and frame_id and obstacle.header.frame_id != frame_id:
            raise ParameterError(
                f'obstacle {name} is in frame {obstacle.header.frame_id!r}, the target in '
                f"{frame_id!r}: send the obstacles in the target's frame")
        try:
            parts = object_parts(obstacle.meshes, obstacle.mesh_poses, obstacle.primitives,
                                 obstacle.primitive_poses, max_faces - total)
            t_obj, r_obj = pose_from_msg(obstacle.pose)
        except (MeshError, ParameterError) as exc:
            raise type(exc)(f'obstacle {name}: {exc}') from None
        for vertices, faces, translation, rotation in parts:
            # Shape -> obstacle -> request frame -> mesh frame: R_M^T (R_O (R v + t) + t_O - t_M).
            rotation_ = r_mesh.T @ r_obj @ rotation
            offset = r_mesh.T @ (r_obj @ translation + t_obj - t_mesh)
            vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
            try:
                meshes.append(Obstacle(vertices @ rotation_.T + offset,
                                       np.asarray(faces, dtype=np.int64).reshape(-1, 3)))
            except ParameterError as exc:
                raise ParameterError(f'obstacle {name}: {exc}') from None
            total += len(faces)
    return tuple(meshes)


def retreat_direction(settings):
    """
    Return the unit retreat direction (3,) in the request frame: along the support normal.

    The node's ``support_plane`` normal when it has one, else against its ``gravity``.
    """
    if settings.support_plane is not None:
        direction = np.asarray(settings.support_plane.normal, dtype=np.float64)
    else:
        direction = -np.asarray(settings.gravity, dtype=np.float64)
    return unit_vector3('retreat direction', direction)


def _duration(seconds):
    """Return a ``builtin_interfaces/Duration`` of a non-negative number of seconds."""
    whole = int(seconds)
    return Duration(sec=whole, nanosec=int(round((seconds - whole) * 1e9)))


def _posture(names, positions, efforts=None):
    """Return a one-point ``JointTrajectory`` of the finger joints."""
    point = JointTrajectoryPoint(positions=[float(p) for p in positions],
                                 time_from_start=_duration(POSTURE_SECONDS))
    if efforts is not None:
        point.effort = [float(e) for e in efforts]
    return JointTrajectory(joint_names=list(names), points=[point] if len(names) else [])


def grasp_arrays(grasps, translation, rotation, gripper, end_effector):
    """
    Return the parent link poses and finger positions of core grasps, vectorised.

    Parameters
    ----------
    grasps : sequence of quadgrasp_core.grasping.results.Grasp
        ``position (3,) m`` and ``rotation (3, 3)`` (columns gripper x, y, z) in the mesh
        frame, ``opening_width`` m.
    translation : (3,) float64, metres
        Origin of the mesh frame in the request frame.
    rotation : (3, 3) float64
        Orientation of the mesh frame in the request frame.
    gripper : quadgrasp_core.gripper.Gripper
        The gripper planned with (its ``pregrasp_clearance``).
    end_effector : quadgrasp_core.end_effector.EndEffector
        Parent link transform and finger joint map.

    Returns
    -------
    dict
        ``positions (k, 3) m`` and ``quaternions (k, 4) (x, y, z, w)`` of the parent link in
        the request frame; ``open (k, j)`` and ``closed (k, j)`` finger joint positions (open:
        width + 2 x pregrasp_clearance, closed: the width).

    """
    positions = np.array([g.position for g in grasps], dtype=np.float64).reshape(-1, 3)
    rotations = np.array([g.rotation for g in grasps], dtype=np.float64).reshape(-1, 3, 3)
    positions, rotations = transformed_poses(positions, rotations, translation, rotation)
    positions, rotations = end_effector.parent_poses(positions, rotations)
    widths = np.array([g.opening_width for g in grasps], dtype=np.float64)
    return {
        'positions': positions,
        'quaternions': quaternions_from_matrices(rotations).reshape(-1, 4),
        'open': end_effector.joint_positions(widths + 2.0 * gripper.pregrasp_clearance),
        'closed': end_effector.joint_positions(widths),
    }


def grasp_msgs(outcome, header, end_effector, object_id, retreat=(0.0, 0.0, 1.0)):
    """
    Return the ``moveit_msgs/Grasp`` messages of a plan outcome, best first.

    Parameters
    ----------
    outcome : quadgrasp_core.serving.requests.PlanOutcome
        Its ``result.grasps`` (mesh frame), mesh pose and ``gripper``.
    header : std_msgs.msg.Header
        The request frame and stamp (of ``grasp_pose`` and of the retreat direction).
    end_effector : quadgrasp_core.end_effector.EndEffector
        Parent link, TCP transform and finger joints.
    object_id : str
        The object's name: ``allowed_touch_objects`` and the prefix of each ``id``
        (``'<object_id>-<surface_id>-<candidate_index>'``, stable for the same object).
    retreat : (3,) float
        Unit retreat direction in the request frame (``retreat_direction``).

    Returns
    -------
    list of moveit_msgs.msg.Grasp
        ``grasp_quality`` = the ranking metric's value; ``pre_grasp_approach``: +z of the
        gripper in the parent link frame, ``desired_distance`` = the checked approach length
        (``pregrasp_distance``), ``min_distance`` = ``MIN_APPROACH_FRACTION`` of it;
        ``post_grasp_retreat``: ``retreat`` in the request frame, ``RETREAT_DISTANCE`` /
        ``MIN_RETREAT_DISTANCE``; postures open to width + 2 x pregrasp_clearance and closed
        to the width with effort = the grasp's ``recommended_grip_force`` (N; the gripper's
        ``grip_force`` where it is NaN) per joint; ``max_contact_force`` = the same force.

    """
    result = outcome.result
    grasps = list(result.grasps) if result is not None else []
    if not grasps:
        return []
    gripper = outcome.gripper
    arrays = grasp_arrays(grasps, outcome.translation, outcome.rotation, gripper, end_effector)
    parent_frame = end_effector.parent_link
    if parent_frame:
        approach_vector = end_effector.tcp_rotation[:, 2]
    retreat_vector = Vector3(x=float(retreat[0]), y=float(retreat[1]), z=float(retreat[2]))
    names = end_effector.finger_joints
    messages = []
    for i, grasp in enumerate(grasps):
        force = float(grasp.recommended_grip_force)
        if not math.isfinite(force):
            force = float(gripper.grip_force)
        msg = Grasp()
        msg.id = f'{object_id}-{int(grasp.surface_id)}-{int(grasp.candidate_index)}'
        msg.pre_grasp_posture = _posture(names, arrays['open'][i])
        msg.grasp_posture = _posture(names, arrays['closed'][i], [force] * len(names))
        msg.grasp_pose = PoseStamped(header=header, pose=pose_msg(arrays['positions'][i],
                                                                  arrays['quaternions'][i]))
        msg.grasp_quality = float(grasp.quality)
        approach = msg.pre_grasp_approach
        if parent_frame:
            approach.direction.header.frame_id = parent_frame
            vector = approach_vector
        else:  # no parent link: the TCP's approach axis in the request frame
            approach.direction.header = header
            vector = np.asarray(outcome.rotation) @ np.asarray(grasp.rotation)[:, 2]
        approach.direction.header.stamp = header.stamp
        approach.direction.vector = Vector3(x=float(vector[0]), y=float(vector[1]),
                                            z=float(vector[2]))
        approach.desired_distance = float(grasp.pregrasp_distance)
        approach.min_distance = float(MIN_APPROACH_FRACTION * grasp.pregrasp_distance)
        msg.post_grasp_retreat = GripperTranslation(
            desired_distance=RETREAT_DISTANCE, min_distance=MIN_RETREAT_DISTANCE)
        msg.post_grasp_retreat.direction.header = header
        msg.post_grasp_retreat.direction.vector = retreat_vector
        msg.max_contact_force = force
        msg.allowed_touch_objects = [object_id] if object_id else []
        messages.append(msg)
    return messages
