"""
Build ``quadgrasp_interfaces/srv/PlanGrasps`` requests and read and fill its responses.

``plan_request`` turns numpy arrays into a request (for clients such as ``quadgrasp demo``);
``core_request`` turns a request into the core's ``serving.requests.PlanRequest`` (the
``request_*`` functions read and check its fields); ``fill_response`` writes a core
``PlanOutcome`` into a response, applying the mesh pose; ``response_arrays`` reads a response
back into numpy arrays.
"""

import array
import dataclasses
import math

from builtin_interfaces.msg import Duration
from msg_adapters.meshes import mesh_arrays
from msg_adapters.meshes import mesh_msg
from msg_adapters.poses import pose_array_arrays
from msg_adapters.poses import pose_array_msg
from msg_adapters.poses import pose_from_msg
from msg_adapters.poses import pose_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import rotation_matrices
from msg_adapters.poses import transformed_poses
import numpy as np
from quadgrasp_core.errors import GripperError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.rejections import COUNT_KEYS
from quadgrasp_core.serving.requests import PlanRequest
from quadgrasp_interfaces.srv import PlanGrasps

#: Gripper fields a request can override (a value <= 0 keeps the node's gripper value).
REQUEST_GRIPPER_FIELDS = ('max_opening', 'pad_width', 'pad_length', 'finger_depth',
                          'indentation_depth', 'friction_coefficient')
#: Largest SURFACE_* number of the service definition.
MAX_SURFACE_TYPE = PlanGrasps.Response.SURFACE_HYPERBOLIC_CYLINDER
#: Names of the RESULT_* codes, by value (for log lines).
RESULT_NAMES = {
    getattr(PlanGrasps.Response, name): name[len('RESULT_'):]
    for name in dir(PlanGrasps.Response) if name.startswith('RESULT_')
}
# Count fields shared by the response and ``PlanResult.counts`` (all but ``feasible``).
_COUNT_FIELDS = tuple(key for key in COUNT_KEYS if key != 'feasible')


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
                 **gripper_overrides):
    """
    Return a ``PlanGrasps`` request for a mesh given as arrays.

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
    **gripper_overrides : float
        Any of ``REQUEST_GRIPPER_FIELDS`` (metres, friction dimensionless).

    Returns
    -------
    quadgrasp_interfaces.srv.PlanGrasps.Request

    Raises
    ------
    MeshError
        When vertices and faces are not a valid mesh.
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
    request.mesh_pose = pose_msg(mesh_position, mesh_quaternion)
    request.max_grasps = int(max_grasps)
    request.min_quality = float(min_quality)
    request.surface_types = array.array('B', [int(t) for t in surface_types])
    request.timeout = duration_msg(timeout)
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
        timeout=request_timeout(request), n_faces=n_faces, n_vertices=n_vertices)


def with_mesh(core, request, max_faces):
    """
    Return ``core`` with the request's inline mesh converted to arrays, when it has one.

    A mesh over ``max_faces`` triangles (or 3 vertices per allowed triangle) is not converted:
    the service refuses it by its announced size.
    """
    if core.n_faces == 0 or core.n_faces > max_faces or core.n_vertices > 3 * max_faces:
        if core.n_faces == 0:
            return core
        return dataclasses.replace(core, vertices=np.zeros((0, 3)), faces=np.zeros((0, 3)))
    vertices, faces = mesh_arrays(request.mesh)
    return dataclasses.replace(core, vertices=vertices, faces=faces)


def fill_response(response, outcome, header):
    """
    Write a core ``PlanOutcome`` into a ``PlanGrasps`` response.

    Parameters
    ----------
    response : PlanGrasps.Response
        Filled in place: success, code, message, grasps (the outcome's mesh pose applied),
        aligned arrays, counts, cache flag and timings.
    outcome : quadgrasp_core.serving.requests.PlanOutcome
        What the request came to; its ``result`` holds the grasps in the mesh frame.
    header : std_msgs.msg.Header
        Header of the returned pose array (the request's).

    Returns
    -------
    PlanGrasps.Response
        The same response.

    """
    result = outcome.result
    grasps = list(result.grasps) if result is not None else []
    if grasps:
        positions = np.array([g.position for g in grasps], dtype=np.float64)
        rotations = np.array([g.rotation for g in grasps], dtype=np.float64)
        positions, rotations = transformed_poses(positions, rotations, outcome.translation,
                                                 outcome.rotation)
        quaternions = quaternions_from_matrices(rotations)
    else:
        positions, quaternions = np.zeros((0, 3)), np.zeros((0, 4))
    response.success = bool(outcome.success)
    response.result_code = int(outcome.code)
    response.message = outcome.message
    response.grasps = pose_array_msg(positions, quaternions, header)
    response.qualities = array.array('d', [float(g.quality) for g in grasps])
    response.opening_widths = array.array('d', [float(g.opening_width) for g in grasps])
    response.surface_ids = array.array('I', [int(g.surface_id) for g in grasps])
    response.surface_types = array.array('B', [int(g.surface_type) for g in grasps])
    response.contact_areas = array.array(
        'd', [float(c.area) for g in grasps for c in g.contacts])
    e_n_field = 'e_n_ciocarlie' if outcome.e_n_model == 'ciocarlie' else 'e_n'
    response.eccentricities = array.array(
        'd', [float(getattr(c, e_n_field)) for g in grasps for c in g.contacts])
    counts = result.counts if result is not None else {}
    for name in _COUNT_FIELDS:
        setattr(response, name, int(counts.get(name, 0)))
    timings = result.timings if result is not None else {}
    response.cache_hit = bool(outcome.cache_hit)
    response.time_decomposition = float(outcome.time_decomposition)
    response.time_postures = float(timings.get('postures', 0.0))
    response.time_quality = float(timings.get('quality', 0.0))
    response.time_total = float(outcome.time_total)
    return response


def response_arrays(response):
    """
    Return the grasps of a response as numpy arrays.

    Parameters
    ----------
    response : PlanGrasps.Response
        A response.

    Returns
    -------
    dict
        ``positions (k, 3) float64 m``, ``quaternions (k, 4) float64 (x, y, z, w)``,
        ``rotations (k, 3, 3) float64``, ``qualities (k,)``, ``opening_widths (k,) m``,
        ``surface_ids (k,) int64``, ``surface_types (k,) int64``,
        ``contact_areas (k, 2) m^2``, ``eccentricities (k, 2) m``.

    """
    positions, quaternions = pose_array_arrays(response.grasps)
    return {
        'positions': positions,
        'quaternions': quaternions,
        'rotations': rotation_matrices(quaternions).reshape(-1, 3, 3),
        'qualities': np.array(response.qualities, dtype=np.float64),
        'opening_widths': np.array(response.opening_widths, dtype=np.float64),
        'surface_ids': np.array(response.surface_ids, dtype=np.int64),
        'surface_types': np.frombuffer(bytes(response.surface_types), dtype=np.uint8).astype(
            np.int64),
        'contact_areas': np.array(response.contact_areas, dtype=np.float64).reshape(-1, 2),
        'eccentricities': np.array(response.eccentricities, dtype=np.float64).reshape(-1, 2),
    }
