"""
Build ``quadgrasp_interfaces/srv/PlanGrasps`` requests and read them into core types.

``plan_request`` turns numpy arrays into a request (for clients such as ``quadgrasp demo``);
``core_request`` turns a request into the core's ``serving.requests.PlanRequest`` (the
``request_*`` functions read and check its fields; ``request_cloud`` its point cloud part).
The response side is ``msg_adapters.responses``.
"""

import array
import dataclasses
import math

from builtin_interfaces.msg import Duration
from msg_adapters.clouds import cloud2_from_points
from msg_adapters.clouds import points_from_cloud2
from msg_adapters.meshes import mesh_arrays
from msg_adapters.meshes import mesh_msg
from msg_adapters.poses import pose_from_msg
from msg_adapters.poses import pose_msg
import numpy as np
from quadgrasp_core.clouds.planning import ALL_OBJECTS
from quadgrasp_core.clouds.points import MAX_POINTS
from quadgrasp_core.errors import CloudError
from quadgrasp_core.errors import GripperError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.metrics import METRICS
from quadgrasp_core.scene import support_plane_from_coefficients
from quadgrasp_core.serving.cloud_plans import CloudInput
from quadgrasp_core.serving.requests import PlanRequest
from quadgrasp_core.serving.service import GraspService
from quadgrasp_interfaces.srv import PlanGrasps

#: Gripper fields a request can override (a value <= 0 keeps the node's gripper value).
REQUEST_GRIPPER_FIELDS = ('max_opening', 'pad_width', 'pad_length', 'finger_depth',
                          'indentation_depth', 'friction_coefficient', 'grip_force')
#: Largest SURFACE_* number of the service definition.
MAX_SURFACE_TYPE = PlanGrasps.Response.SURFACE_HYPERBOLIC_CYLINDER


def duration_msg(seconds):
    """
    Return a ``builtin_interfaces/Duration`` of a number of seconds.

    Parameters
    ----------
    seconds : float
        Non-negative, finite duration in seconds.

    Returns
    -------
    builtin_interfaces.msg.Duration

    """
    seconds = float(seconds)
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ParameterError(f'a duration must be finite and >= 0 s, got {seconds!r}')
    whole = int(math.floor(seconds))
    nanoseconds = min(int(round((seconds - whole) * 1e9)), 999_999_999)
    return Duration(sec=whole, nanosec=nanoseconds)


def plan_request(vertices=None, faces=None, *, frame_id='', stamp=None, object_id='',
                 mesh_position=(0.0, 0.0, 0.0), mesh_quaternion=(0.0, 0.0, 0.0, 1.0),
                 max_grasps=0, min_quality=0.0, surface_types=(), timeout=0.0,
                 support_plane=None, approach_direction=None, max_approach_angle=0.0,
                 mass=0.0, center_of_mass=None, gravity=None, metric='',
                 cloud_points=None, viewpoint=None, object_index=-1, target_point=None,
                 **gripper_overrides):
    """
    Return a ``PlanGrasps`` request for a mesh or a point cloud given as arrays.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, metres, optional
        Mesh vertices in the object's frame; omit (with faces) to plan on the node's last
        received mesh, or on the mesh cached under ``object_id``.
    faces : (m, 3) array_like of int, optional
        Vertex indices of each triangle.
    frame_id : str
        Frame of ``mesh_position``/``mesh_quaternion`` and of the returned poses.
    stamp : builtin_interfaces.msg.Time, optional
        Stamp copied into the returned poses' header.
    object_id : str
        Cache key of the object (empty: the mesh content hash).
    mesh_position : (3,) float, metres
        Origin of the mesh frame in ``frame_id``.
    mesh_quaternion : (4,) float
        Orientation ``(x, y, z, w)`` of the mesh frame in ``frame_id``.
    max_grasps : int
        Most grasps returned; 0: the node's parameter.
    min_quality : float
        Smallest quality returned; 0.0: the node's parameter.
    surface_types : sequence of int
        SURFACE_* numbers to plan on; empty: all graspable types.
    timeout : float
        Time budget in seconds; 0.0: the node's parameter ``default_timeout``.
    support_plane : (4,) float, optional
        Plane coefficients a, b, c, d in ``frame_id`` (normal into free space); None: the
        node's parameter.
    approach_direction, gravity : (3,) float, optional
        Directions in ``frame_id``; None: the node's parameters.
    max_approach_angle : float, radians
        0.0: the node's parameter.
    mass : float, kg
        0.0: volume x density.
    center_of_mass : (3,) float, metres, optional
        In the mesh's own frame; None: the volume centroid.
    metric : str
        Ranking metric; '': the node's parameter.
    cloud_points : (n, 3) or (h, w, 3) array_like of float, metres, optional
        A point cloud in ``frame_id`` (NaN: no return), sent as ``cloud`` (float32); for a
        cloud plan, leave ``vertices`` and ``faces`` out.
    viewpoint : (3,) float, metres, optional
        Sensor origin in ``frame_id``; None: 0, 0, 0.
    object_index : int
        -1: all segmented objects; >= 0: that one (nearest the viewpoint first).
    target_point : (3,) float, metres, optional
        Plan for the object nearest this point (overrides ``object_index``).
    **gripper_overrides : float
        Any of ``REQUEST_GRIPPER_FIELDS`` (metres, friction dimensionless).

    Returns
    -------
    quadgrasp_interfaces.srv.PlanGrasps.Request

    Raises
    ------
    MeshError
        When vertices and faces are not a valid mesh.
    CloudError
        When cloud_points is not an (n, 3) or (h, w, 3) array.
    ParameterError
        For an unknown override name or a negative timeout.

    """
    request = PlanGrasps.Request()
    request.header.frame_id = frame_id
    if stamp is not None:
        request.header.stamp = stamp
    request.object_id = object_id
    if vertices is not None or faces is not None:
        request.mesh = mesh_msg(vertices, faces)
    if cloud_points is not None:
        request.cloud = cloud2_from_points(cloud_points, frame_id, stamp)
    request.object_index = int(object_index)
    for name, value in (('viewpoint', viewpoint), ('target_point', target_point)):
        if value is not None:
            point = getattr(request, name)
            point.x, point.y, point.z = (float(v) for v in value)
    request.use_target_point = target_point is not None
    request.mesh_pose = pose_msg(mesh_position, mesh_quaternion)
    request.max_grasps = int(max_grasps)
    request.min_quality = float(min_quality)
    request.surface_types = array.array('B', [int(t) for t in surface_types])
    request.timeout = duration_msg(timeout)
    if support_plane is not None:
        request.support_plane.coef = np.asarray(support_plane, dtype=np.float64).reshape(4)
    for name, value in (('approach_direction', approach_direction), ('gravity', gravity)):
        if value is not None:
            x, y, z = (float(v) for v in value)
            vector = getattr(request, name)
            vector.x, vector.y, vector.z = x, y, z
    request.max_approach_angle = float(max_approach_angle)
    request.mass = float(mass)
    if center_of_mass is not None:
        x, y, z = (float(v) for v in center_of_mass)
        request.center_of_mass.x, request.center_of_mass.y, request.center_of_mass.z = x, y, z
        request.use_center_of_mass = True
    request.metric = str(metric)
    unknown = sorted(set(gripper_overrides) - set(REQUEST_GRIPPER_FIELDS))
    if unknown:
        raise ParameterError(
            f'unknown gripper override(s) {unknown}; a request can set {REQUEST_GRIPPER_FIELDS}')
    for name, value in gripper_overrides.items():
        setattr(request, name, float(value))
    return request


def request_gripper_overrides(request):
    """
    Return the gripper overrides of a request as a dict of the fields set (> 0).

    Parameters
    ----------
    request : PlanGrasps.Request
        The request.

    Returns
    -------
    dict of str to float
        Field name to value (metres, friction dimensionless); fields <= 0 are left out.

    Raises
    ------
    GripperError
        When a value is NaN or infinite.

    """
    overrides = {}
    for name in REQUEST_GRIPPER_FIELDS:
        value = float(getattr(request, name))
        if not math.isfinite(value):
            raise GripperError(
                f'gripper override {name} = {value!r} is not finite; send a positive value in '
                "SI units, or 0.0 to keep the node's gripper value")
        if value > 0.0:
            overrides[name] = value
    return overrides


def request_surface_types(request):
    """
    Return the requested surface types, or None when the request names none (all types).

    Parameters
    ----------
    request : PlanGrasps.Request
        The request.

    Returns
    -------
    frozenset of int or None
        SURFACE_* numbers.

    Raises
    ------
    ParameterError
        When a number is not a SURFACE_* constant.

    """
    values = bytes(request.surface_types)
    if not values:
        return None
    bad = sorted({v for v in values if v > MAX_SURFACE_TYPE})
    if bad:
        raise ParameterError(
            f'unknown surface type(s) {bad}; use the SURFACE_* constants 0..{MAX_SURFACE_TYPE}')
    return frozenset(values)


def request_timeout(request):
    """
    Return the time budget of a request in seconds, or None when it is zero (use the default).

    Parameters
    ----------
    request : PlanGrasps.Request
        The request.

    Returns
    -------
    float or None
        Seconds.

    Raises
    ------
    ParameterError
        When the duration is negative.

    """
    seconds = request.timeout.sec + request.timeout.nanosec * 1e-9
    if seconds < 0.0:
        raise ParameterError(
            f'timeout {seconds} s is negative; send a positive duration, or zero for the '
            "node's default_timeout")
    return seconds if seconds > 0.0 else None


def request_min_quality(request):
    """
    Return the minimum quality of a request, or None when it is zero (use the default).

    Parameters
    ----------
    request : PlanGrasps.Request
        The request.

    Returns
    -------
    float or None
        Dimensionless epsilon.

    Raises
    ------
    ParameterError
        When the value is negative, NaN or infinite.

    """
    value = float(request.min_quality)
    if not math.isfinite(value) or value < 0.0:
        raise ParameterError(
            f'min_quality = {value!r} must be finite and >= 0 (a dimensionless epsilon), or '
            "0.0 for the node's min_quality parameter")
    return value if value > 0.0 else None


def core_request(request):
    """
    Return the core's ``PlanRequest`` of a ``PlanGrasps`` request (fields read and checked).

    The inline mesh is not converted here (``with_mesh`` does it, after the size check, so a
    huge message is refused before its arrays are built); ``n_faces`` and ``n_vertices`` give
    its announced size. Raises ``GripperError`` or ``ParameterError`` for a bad field (the
    caller answers RESULT_INVALID_REQUEST).
    """
    translation, rotation = pose_from_msg(request.mesh_pose)
    n_faces, n_vertices = len(request.mesh.triangles), len(request.mesh.vertices)
    surface_types = request_surface_types(request)
    return PlanRequest(
        object_id=request.object_id, translation=translation, rotation=rotation,
        max_grasps=int(request.max_grasps), min_quality=request_min_quality(request),
        surface_types=surface_types, gripper_overrides=request_gripper_overrides(request),
        timeout=request_timeout(request), n_faces=n_faces, n_vertices=n_vertices,
        **request_execution(request))


def _finite_vector(values, name):
    """Return a tuple of finite floats, or ParameterError naming the field."""
    vector = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in vector):
        raise ParameterError(f'{name} = {list(vector)} must be finite')
    return vector


def request_execution(request):
    """
    Return the execution and weight fields of a request as ``PlanRequest`` keyword values.

    Zero or empty fields become None (the node's settings apply). Raises ``ParameterError``
    for non-finite values, a support plane whose normal is zero while d is not, a negative or
    too large approach angle, a negative mass or an unknown metric.
    """
    plane = support_plane_from_coefficients(  # None for all zeros; the core's words
        _finite_vector(request.support_plane.coef, 'support_plane.coef'))
    approach = _finite_vector((request.approach_direction.x, request.approach_direction.y,
                               request.approach_direction.z), 'approach_direction')
    gravity = _finite_vector((request.gravity.x, request.gravity.y, request.gravity.z),
                             'gravity')
    angle = float(request.max_approach_angle)
    if not math.isfinite(angle) or not 0.0 <= angle <= math.pi:
        raise ParameterError(f'max_approach_angle = {angle!r} must be in [0, pi] radians '
                             "(0.0: the node's parameter)")
    mass = float(request.mass)
    if not math.isfinite(mass):
        raise ParameterError(f'mass = {mass!r} must be finite (kilograms; <= 0.0: volume x '
                             'density)')
    com = None
    if request.use_center_of_mass:
        com = _finite_vector((request.center_of_mass.x, request.center_of_mass.y,
                              request.center_of_mass.z), 'center_of_mass')
    metric = request.metric.strip()
    if metric and metric not in METRICS:
        raise ParameterError(f'metric {metric!r} is not one of {METRICS.names()} (empty: the '
                             "node's parameter)")
    return {'support_plane': plane,
            'approach_direction': approach if any(approach) else None,
            'max_approach_angle': angle if angle > 0.0 else None,
            'mass': mass if mass > 0.0 else None, 'center_of_mass': com,
            'gravity': gravity if any(gravity) else None, 'metric': metric or None}


def with_mesh(core, request, max_faces):
    """
    Return ``core`` with the request's inline mesh converted to arrays, when it has one.

    A mesh over the service's size limits (``GraspService.size_error``: ``max_faces``
    triangles, ``MAX_VERTICES_PER_FACE`` vertices per allowed triangle) is not converted: the
    service refuses it by its announced size.
    """
    if core.n_faces == 0:
        return core
    if GraspService.size_error(core.n_faces, core.n_vertices, max_faces):
        return dataclasses.replace(core, vertices=np.zeros((0, 3)), faces=np.zeros((0, 3)))
    vertices, faces = mesh_arrays(request.mesh)
    return dataclasses.replace(core, vertices=vertices, faces=faces)


def request_cloud(request, max_points=MAX_POINTS, max_points_name='max_points'):
    """
    Return the point cloud part of a ``PlanGrasps`` request (cloud read, fields checked).

    Parameters
    ----------
    request : PlanGrasps.Request
        The request; its cloud counts as absent when it has no points and no data.
    max_points : int
        Most points accepted (``clouds.points_from_cloud2``).
    max_points_name : str
        Name of the parameter behind ``max_points``, for the message.

    Returns
    -------
    quadgrasp_core.serving.cloud_plans.CloudInput
        Its ``points`` None when the request has no cloud; ``selection`` ``ALL_OBJECTS``
        (object_index -1), an object index >= 0, or the (3,) float64 target point (m).

    Raises
    ------
    CloudError
        When the cloud cannot be read (``clouds.points_from_cloud2``) or its frame is neither
        empty nor the request's ``header.frame_id``.
    ParameterError
        For a non-finite viewpoint or target point, or an object_index below -1.

    """
    cloud = request.cloud
    points = None
    if cloud.width * cloud.height > 0 or len(cloud.data) > 0:
        frame = cloud.header.frame_id
        if frame and frame != request.header.frame_id:
            raise CloudError(
                f"the cloud's frame {frame!r} is not the request's header.frame_id "
                f'{request.header.frame_id!r}; transform the cloud into header.frame_id, or '
                'leave cloud.header.frame_id empty')
        points = points_from_cloud2(cloud, max_points, max_points_name)
    viewpoint = np.array(_finite_vector(
        (request.viewpoint.x, request.viewpoint.y, request.viewpoint.z), 'viewpoint'))
    index = int(request.object_index)
    if index < -1:
        raise ParameterError(f'object_index = {index} must be -1 (all objects) or the index '
                             '(>= 0) of an object, nearest the viewpoint first')
    if request.use_target_point:
        target = request.target_point
        selection = np.array(_finite_vector((target.x, target.y, target.z), 'target_point'))
    else:
        selection = ALL_OBJECTS if index == -1 else index
    return CloudInput(points=points, viewpoint=viewpoint, selection=selection)
