"""
The ``grasp_planner`` node: mesh subscription, ``plan_grasps`` service, cluster markers.

Interfaces (names are parameters, shown with their defaults):

- subscribes ``mesh`` (``shape_msgs/Mesh``) with two reliable readers, one transient local (a
  latched publisher's last mesh is received) and one volatile (publishers with the default QoS,
  e.g. ``ros2 topic pub``, are received too); a message that reaches both is handled once, and
  each new mesh is decomposed once in the background and cached by content hash;
- serves ``plan_grasps`` (``quadgrasp_interfaces/srv/PlanGrasps``) on the request's inline mesh,
  the mesh cached under the request's ``object_id``, or the last mesh received;
- publishes ``clusters`` (``visualization_msgs/MarkerArray``, transient local): one triangle
  list per region (namespace ``regions``), the fitted shape of each graspable region
  (``surfaces``) and the gripper outline of the top grasps (``grasps``).

Concurrency: decompositions and plans run on daemon worker threads; callbacks only wait on
them, so a long plan does not stop the node from receiving meshes or answering other calls
when the node is spun by a ``MultiThreadedExecutor`` (as ``main`` does). Failed requests return
``success = false``, a RESULT_* code and a message; the node keeps running. On SIGINT ``main``
shuts ROS down and ends the process at once (no wait for a running decomposition).

Clients: with rmw_fastrtps every client's response reader receives the responses to all
clients of the service and drops the others' only when it takes them, so a client's QoS
history must hold all responses in flight to all clients at once: with the services default
(keep last 10), bursts of more than 10 concurrent calls lose responses without any error
(``bench/bench_node.py`` measures it); give such clients a deeper history (e.g. depth 100).
"""

import collections
import concurrent.futures
import dataclasses
import hashlib
import math
import os
import queue
import sys
import threading
import time
import traceback

from msg_adapters.markers import grasp_colors
from msg_adapters.markers import grasp_marker
from msg_adapters.markers import marker_array
from msg_adapters.markers import region_marker
from msg_adapters.markers import surface_marker
from msg_adapters.markers import triangle_points
from msg_adapters.meshes import mesh_arrays
from msg_adapters.meshes import mesh_arrays_from_cdr
from msg_adapters.meshes import mesh_digest
from msg_adapters.poses import pose_from_msg
from msg_adapters.poses import pose_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import transformed_poses
from msg_adapters.services import fill_response
from msg_adapters.services import request_gripper_overrides
from msg_adapters.services import request_min_quality
from msg_adapters.services import request_surface_types
from msg_adapters.services import request_timeout
from msg_adapters.services import RESULT_NAMES
import numpy as np
from quadgrasp_core import decomposition as core_decomposition
from quadgrasp_core import planner as core_planner
from quadgrasp_core.errors import GripperError
from quadgrasp_core.errors import MeshError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.errors import PlanningTimeout
from quadgrasp_core.gripper import DEFAULT_GRIPPER
from quadgrasp_core.gripper import Gripper
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.surfaces import SurfaceType
from quadgrasp_interfaces.srv import PlanGrasps
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSPolicyKind
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.utilities import get_default_context
from shape_msgs.msg import Mesh
from visualization_msgs.msg import MarkerArray

#: Name of the node (and of its executable).
NODE_NAME = 'grasp_planner'

# Threads that run decompositions: a new mesh is decomposed while others are planned on.
DECOMPOSITION_THREADS = 2
# Threads that run plans (the GIL interleaves them; numpy, numba and fcl release it).
PLANNING_THREADS = 4
# Executor threads of main(): callbacks only wait on the workers, so these are cheap.
EXECUTOR_THREADS = 16
# Depth of the service's request queue: concurrent calls beyond it would be dropped by DDS.
SERVICE_QUEUE_DEPTH = 1000
# A mesh may have at most this many vertices per allowed triangle (max_mesh_faces): a triangle
# soup has 3; more means unused vertices that would only cost conversion time.
MAX_VERTICES_PER_FACE = 3
# Messages remembered by the mesh readers to drop the second copy of a latched publisher's mesh
# (it reaches both the transient-local and the volatile reader).
SEEN_MESH_MESSAGES = 16
# Seconds main() waits, after shutdown, for executor threads to leave their callbacks (waiting
# callbacks notice the shutdown within WAIT_SLICE).
EXIT_WAIT = 1.0
# Slice, in seconds, in which a waiting callback checks whether the node is shutting down.
WAIT_SLICE = 0.05

# Log words for a request's decomposition: from the cache, computed, or not reached.
_CACHE_WORDS = {True: 'cached', False: 'decomposed', None: 'no decomposition'}
_RESPONSE = PlanGrasps.Response

# Gripper fields that parameters gripper_overrides.<field> can set, with their upper bound
# (the bounds of quadgrasp_core.gripper, catching millimetres given as metres).
_GRIPPER_OVERRIDE_BOUNDS = {
    'min_opening': (2.0, 'm'),
    'max_opening': (2.0, 'm'),
    'pad_width': (2.0, 'm'),
    'pad_length': (2.0, 'm'),
    'finger_depth': (2.0, 'm'),
    'finger_thickness': (2.0, 'm'),
    'finger_width': (2.0, 'm'),
    'palm_width': (2.0, 'm'),
    'palm_depth': (2.0, 'm'),
    'palm_thickness': (2.0, 'm'),
    'indentation_depth': (2.0, 'm'),
    'friction_coefficient': (5.0, 'dimensionless'),
    'pad_stiffness': (1.0e13, 'Pa/m'),
    'max_grip_force': (1.0e5, 'N'),
}


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: name, default, description, range or choices."""

    name: str
    default: object
    description: str
    minimum: object = None
    maximum: object = None
    choices: tuple = ()
    read_only: bool = False

    def descriptor(self):
        """Return the ParameterDescriptor of this parameter."""
        types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                 float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
        descriptor = ParameterDescriptor(
            name=self.name, type=types[type(self.default)], description=self.description,
            read_only=self.read_only)
        if self.choices:
            descriptor.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if isinstance(self.default, float) and self.minimum is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.minimum), to_value=float(self.maximum), step=0.0)]
        elif isinstance(self.default, int) and not isinstance(self.default, bool) and (
                self.minimum is not None):
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.minimum), to_value=int(self.maximum), step=1)]
        return descriptor


def _plan_defaults():
    """Return the default PlanParams of the core planner, with explicit decomposition params."""
    plan = core_planner.PlanParams()
    if plan.decomposition is None:
        plan = dataclasses.replace(plan, decomposition=core_decomposition.DecompositionParams())
    return plan


def parameter_specs():
    """
    Return the specification of every node parameter, in declaration order.

    Defaults of the planning thresholds are those of ``quadgrasp_core.planner.PlanParams``;
    ``config/grasp_planner.yaml`` holds the same values.
    """
    plan = _plan_defaults()
    specs = [
        ParameterSpec('gripper', DEFAULT_GRIPPER,
                      'Gripper preset name (config/grippers/<name>.yaml) or a YAML file path.'),
    ]
    for field, (upper, unit) in _GRIPPER_OVERRIDE_BOUNDS.items():
        specs.append(ParameterSpec(
            f'gripper_overrides.{field}', 0.0,
            f"Override of the gripper preset's {field} ({unit}); 0.0 keeps the preset value.",
            0.0, upper))
    specs += [
        ParameterSpec('max_grasps', int(plan.max_grasps),
                      'Most grasps returned when a request asks for 0.', 1, 1000),
        ParameterSpec('min_quality', float(plan.min_quality),
                      'Smallest quality (epsilon, dimensionless) returned when a request sends '
                      '0.0.', 0.0, 10.0),
    ]
    specs += _planner_threshold_specs(plan)
    specs += _decomposition_specs(plan.decomposition)
    specs += [
        ParameterSpec('mesh_topic', 'mesh', 'Topic of shape_msgs/Mesh objects (reliable; '
                      'latched or volatile publishers).', read_only=True),
        ParameterSpec('markers_topic', 'clusters', 'Topic of the visualization_msgs/'
                      'MarkerArray of regions, fitted surfaces and grasps.', read_only=True),
        ParameterSpec('service_name', 'plan_grasps', 'Name of the PlanGrasps service.',
                      read_only=True),
        ParameterSpec('marker_frame', 'object', 'Frame of the markers of meshes received on '
                      "the mesh topic (a request's markers use its header.frame_id)."),
        ParameterSpec('publish_markers', True, 'Publish markers after each decomposition '
                      'and plan.'),
        ParameterSpec('marker_grasps', 5, 'Number of top grasps drawn as gripper outlines.',
                      0, 100),
        ParameterSpec('max_mesh_faces', 200000, 'Largest mesh accepted, in triangles; larger '
                      'ones get RESULT_MESH_TOO_LARGE.', 1, 10000000),
        ParameterSpec('default_timeout', 10.0, 'Time budget of a request that sends a zero '
                      'timeout, seconds.', 0.001, 3600.0),
        ParameterSpec('cache_size', 8, 'Number of decompositions kept in the cache.', 1, 256),
    ]
    return specs


def _planner_threshold_specs(plan):
    """Return the parameter specs of the planner's thresholds and model choices."""
    return [
        ParameterSpec('max_curvature', float(plan.max_curvature),
                      'Surfaces curved more than this (1/m) at a contact are skipped.',
                      1.0e-3, 1.0e6),
        ParameterSpec('metric', str(plan.metric), 'Quality metric used for ranking.',
                      choices=('l1', 'linf')),
        ParameterSpec('contact_model', str(plan.contact_model),
                      'Contact patch model: mesh (numeric, clipped to the pad) or analytic '
                      '(closed forms).', choices=('mesh', 'analytic')),
        ParameterSpec('e_n_model', str(plan.e_n_model),
                      'Torsional eccentricity e_n: stress (Winkler pressure, the paper) or '
                      'ciocarlie (8/15 sqrt(ab)).', choices=('stress', 'ciocarlie')),
        ParameterSpec('friction_edges', int(plan.friction_edges),
                      'Edges of the linearised friction ellipsoid per contact.', 3, 32),
    ]


def _decomposition_specs(params):
    """Return the parameter specs of the decomposition thresholds (decomposition.<field>)."""
    return [
        ParameterSpec('decomposition.fit_tolerance', float(params.fit_tolerance),
                      'Merging stops when the least merge cost (RMS distance to the fitted '
                      'quadric, relative to the bounding-box diagonal) exceeds this.', 1e-9, 0.1),
        ParameterSpec('decomposition.plane_tolerance', float(params.plane_tolerance),
                      'A region whose RMS distance to its best plane (relative to the '
                      'diagonal) is at most this is a plane.', 1e-9, 0.1),
        ParameterSpec('decomposition.hierarchy_factor', float(params.hierarchy_factor),
                      'The merge hierarchy is built up to fit_tolerance times this.',
                      1.0, 100.0),
        ParameterSpec('decomposition.plane_skip', float(params.plane_skip),
                      'Speed shortcut: unions closer than this to a plane are costed as planes '
                      '(0 disables it; at most plane_tolerance).', 0.0, 0.1),
    ]


@dataclasses.dataclass(frozen=True)
class Settings:
    """A consistent snapshot of the node's parameters, built and validated together."""

    gripper: Gripper
    plan_params: object
    decomposition_key: str
    e_n_model: str
    max_mesh_faces: int
    default_timeout: float
    cache_size: int
    marker_frame: str
    publish_markers: bool
    marker_grasps: int


def settings_from_values(values):
    """
    Return validated Settings from a mapping of parameter names to values.

    Raises ``GripperError`` or ``ParameterError`` (with a message naming the parameter) when a
    value or a combination is invalid.
    """
    for spec in parameter_specs():
        if spec.choices and values[spec.name] not in spec.choices:
            raise ParameterError(
                f'parameter {spec.name} = {values[spec.name]!r} must be one of {spec.choices}')
    gripper = load_gripper(values['gripper'])
    overrides = {field: values[f'gripper_overrides.{field}'] for field in _GRIPPER_OVERRIDE_BOUNDS}
    gripper = gripper.with_overrides(**overrides)
    plan = _plan_defaults()
    decomposition = dataclasses.replace(plan.decomposition, **{
        name[len('decomposition.'):]: value for name, value in values.items()
        if name.startswith('decomposition.')})
    plan_params = core_planner.PlanParams(
        max_grasps=values['max_grasps'], min_quality=values['min_quality'],
        max_curvature=values['max_curvature'], metric=values['metric'],
        contact_model=values['contact_model'], e_n_model=values['e_n_model'],
        friction_edges=values['friction_edges'], decomposition=decomposition)
    return Settings(
        gripper=gripper, plan_params=plan_params, decomposition_key=repr(decomposition),
        e_n_model=values['e_n_model'], max_mesh_faces=values['max_mesh_faces'],
        default_timeout=values['default_timeout'], cache_size=values['cache_size'],
        marker_frame=values['marker_frame'], publish_markers=values['publish_markers'],
        marker_grasps=values['marker_grasps'])


class _Workers:
    """
    A pool of daemon threads running submitted functions, returning futures.

    Daemon threads (unlike ``concurrent.futures.ThreadPoolExecutor``'s) do not delay the exit of
    the process after SIGINT while a long decomposition is still running.
    """

    def __init__(self, count, name):
        self._queue = queue.SimpleQueue()
        self._threads = [
            threading.Thread(target=self._run, name=f'{name}-{i}', daemon=True)
            for i in range(count)]
        for thread in self._threads:
            thread.start()

    def submit(self, function, *args):
        """Return a future of ``function(*args)`` run on a worker thread."""
        future = concurrent.futures.Future()
        self._queue.put((future, function, args))
        return future

    def shutdown(self):
        """Stop the threads after their current and queued jobs (daemon: exit does not wait)."""
        for _ in self._threads:
            self._queue.put(None)

    def _run(self):
        while True:
            job = self._queue.get()
            if job is None:
                return
            future, function, args = job
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(function(*args))
            except BaseException as exc:  # handed to the waiting caller
                future.set_exception(exc)


class _RequestFailure(Exception):
    """A request that cannot be served, with its RESULT_* code and message."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


@dataclasses.dataclass
class _Entry:
    """A cached decomposition (possibly still running) of one mesh."""

    digest: str
    vertices: np.ndarray
    faces: np.ndarray
    future: concurrent.futures.Future
    seconds: float = 0.0


@dataclasses.dataclass(frozen=True)
class _MeshSource:
    """A mesh to plan on: arrays, content hash and a label for log lines."""

    vertices: np.ndarray
    faces: np.ndarray
    digest: str
    label: str


class GraspPlannerNode(Node):
    """
    The rclpy node ``grasp_planner`` (see the module docstring for its interfaces).

    Keyword arguments go to ``rclpy.node.Node`` (``context``, ``parameter_overrides``,
    ``namespace``, ``cli_args``, ...). The constructor does not block; spin the node with a
    ``MultiThreadedExecutor`` so that callbacks can run while others wait for a plan.
    """

    def __init__(self, node_name=NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._lock = threading.Lock()
        self._marker_lock = threading.Lock()
        self._closing = threading.Event()
        self._cache = collections.OrderedDict()
        self._aliases = collections.OrderedDict()
        self._topic_mesh = None
        self._topic_error = None
        self._region_points = (None, {})
        self._specs = {spec.name: spec for spec in parameter_specs()}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameters('', [
            (spec.name, spec.default, spec.descriptor()) for spec in self._specs.values()])
        self._settings = settings_from_values(self._parameter_values())
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._decomposers = _Workers(DECOMPOSITION_THREADS, 'quadgrasp-decompose')
        self._planners = _Workers(PLANNING_THREADS, 'quadgrasp-plan')
        self._marker_worker = _Workers(1, 'quadgrasp-markers')

        latched = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        volatile = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        service_qos = QoSProfile(depth=SERVICE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
        self._marker_publisher = self.create_publisher(
            MarkerArray, self.get_parameter('markers_topic').value, latched)
        # Two readers of the mesh topic: a transient-local one receives a latched publisher's
        # last mesh (a volatile reader would miss it), a volatile one receives publishers with
        # the default QoS (incompatible with a transient-local reader). A latched publisher's
        # new meshes reach both; _on_mesh drops the second copy. One mutually exclusive group:
        # the copies are handled one after the other, so the duplicate check cannot race.
        mesh_group = MutuallyExclusiveCallbackGroup()
        mesh_topic = self.get_parameter('mesh_topic').value
        self._mesh_subscriptions = tuple(
            self.create_subscription(
                Mesh, mesh_topic, self._on_mesh, qos, callback_group=mesh_group, raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    incompatible_qos=self._on_incompatible_mesh_publisher))
            for qos in (latched, volatile))
        self._mesh_subscription = self._mesh_subscriptions[0]
        self._seen_meshes = collections.deque(maxlen=SEEN_MESH_MESSAGES)
        self._service = self.create_service(
            PlanGrasps, self.get_parameter('service_name').value, self._on_plan_grasps,
            qos_profile=service_qos, callback_group=ReentrantCallbackGroup())
        self.get_logger().info(
            f'ready: gripper {self._settings.gripper.name}, service '
            f'{self._service.srv_name}, mesh topic {self._mesh_subscription.topic_name}, '
            f'markers on {self._marker_publisher.topic_name}')

    # ---- parameters ----

    def _parameter_values(self, changes=()):
        """Return the current parameter values, with some changed ones replacing them."""
        values = {}
        for name, spec in self._specs.items():
            if self.has_parameter(name):
                values[name] = self.get_parameter(name).value
            else:
                values[name] = spec.default
        for parameter in changes:
            values[parameter.name] = parameter.value
        return values

    def _on_set_parameters(self, parameters):
        """Accept a parameter change only when the resulting settings are valid."""
        for parameter in parameters:
            spec = self._specs.get(parameter.name)
            if spec is None:
                continue
            if isinstance(spec.default, float) and parameter.type_ == Parameter.Type.DOUBLE:
                if not math.isfinite(parameter.value):
                    return SetParametersResult(
                        successful=False, reason=f'{parameter.name} must be finite')
        try:
            settings_from_values(self._parameter_values(parameters))
        except (GripperError, ParameterError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        """Rebuild the settings snapshot after an accepted change and shrink the cache."""
        settings = settings_from_values(self._parameter_values())
        with self._lock:
            self._settings = settings
            self._evict(settings.cache_size)

    @property
    def settings(self):
        """Return the current Settings snapshot (gripper, planning parameters, limits)."""
        return self._settings

    # ---- cache ----

    def _evict(self, size):
        """Drop the least recently used decompositions beyond ``size`` (caller holds lock)."""
        while len(self._cache) > size:
            self._cache.popitem(last=False)
        while len(self._aliases) > size:
            self._aliases.popitem(last=False)

    def _entry(self, source, settings):
        """
        Return the cache entry of a mesh, starting its decomposition when it has none.

        Returns ``(entry, hit)``; ``hit`` is True when the decomposition was already finished.
        """
        key = (source.digest, settings.decomposition_key)
        with self._lock:
            entry = self._cache.get(key)
            if entry is not None:
                failed = entry.future.done() and entry.future.exception() is not None and (
                    not isinstance(entry.future.exception(), MeshError))
                if not failed:
                    self._cache.move_to_end(key)
                    return entry, entry.future.done()
            entry = _Entry(source.digest, source.vertices, source.faces, None)
            entry.future = self._decomposers.submit(
                self._decompose, entry, settings.plan_params.decomposition)
            self._cache[key] = entry
            self._evict(settings.cache_size)
        self.get_logger().info(
            f'decomposing {source.label} ({len(source.faces)} faces, hash '
            f'{source.digest[:8]}) in the background')
        return entry, False

    @staticmethod
    def _decompose(entry, params):
        """Decompose the mesh of a cache entry (runs on a worker thread)."""
        start = time.perf_counter()
        try:
            return core_decomposition.decompose(entry.vertices, entry.faces, params)
        finally:
            entry.seconds = time.perf_counter() - start

    def _wait(self, future, deadline, what):
        """Return a future's result, raising PlanningTimeout at the deadline or at shutdown."""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise PlanningTimeout(what)
            if self._closing.is_set():
                raise _RequestFailure(_RESPONSE.RESULT_INTERNAL_ERROR,
                                      'the node is shutting down; call again after restart')
            try:
                return future.result(timeout=min(remaining, WAIT_SLICE))
            except concurrent.futures.TimeoutError:
                continue

    # ---- mesh topic ----

    def _on_incompatible_mesh_publisher(self, event):
        """Log a mesh publisher that neither mesh reader can receive from."""
        kind = int(getattr(event.last_policy_kind, 'value', event.last_policy_kind))
        if kind == QoSPolicyKind.DURABILITY.value:
            # A volatile publisher and the transient-local reader: the volatile reader gets it.
            self.get_logger().debug('mesh topic: a volatile publisher is read by the volatile '
                                    'reader only')
            return
        self.get_logger().warning(
            f'mesh topic: a publisher on {self._mesh_subscription.topic_name} offers a QoS '
            f'that no mesh reader accepts (policy {QoSPolicyKind(kind).name}); publish meshes '
            'reliable (transient local to latch them)')

    @staticmethod
    def _mesh_message_key(data, info):
        """Return what identifies one published message (both readers get a latched one)."""
        # Message info has no publisher id: the source time stamp (ns) and the publisher's
        # sequence number tell two publishers' messages apart, the digest their contents.
        digest = hashlib.blake2b(data, digest_size=16).digest()
        return (info.get('source_timestamp'), info.get('publication_sequence_number'), digest)

    def _on_mesh(self, data, info):
        """Store a mesh received on the topic and start its decomposition in the background."""
        key = self._mesh_message_key(data, info)
        if key in self._seen_meshes:
            return  # the same message, received by the other mesh reader
        self._seen_meshes.append(key)
        settings = self._settings
        topic = self._mesh_subscription.topic_name
        try:
            vertices, faces = mesh_arrays_from_cdr(data)
        except MeshError as exc:
            self._reject_topic_mesh(_RESPONSE.RESULT_INVALID_MESH, (
                f'the last mesh received on {topic} is invalid: {exc}; publish a valid one'))
            return
        if len(faces) > settings.max_mesh_faces or (
                len(vertices) > MAX_VERTICES_PER_FACE * settings.max_mesh_faces):
            self._reject_topic_mesh(_RESPONSE.RESULT_MESH_TOO_LARGE, (
                f'the last mesh received on {topic} has {len(faces)} triangles and '
                f'{len(vertices)} vertices, more than max_mesh_faces = '
                f'{settings.max_mesh_faces} allows: simplify it or raise the parameter '
                'max_mesh_faces'))
            return
        digest = mesh_digest(vertices, faces)
        source = _MeshSource(vertices, faces, digest, f'topic mesh {digest[:8]}')
        with self._lock:
            self._topic_mesh = source
            self._topic_error = None
        entry, hit = self._entry(source, settings)
        self.get_logger().info(
            f'mesh topic: {len(faces)} faces, {len(vertices)} vertices, hash {digest[:8]}'
            + (' (cached)' if hit else ', decomposing in the background'))
        if settings.publish_markers:
            frame = settings.marker_frame
            entry.future.add_done_callback(
                lambda future: self._marker_worker.submit(
                    self._publish_markers, entry, frame, None, None, None,
                    settings.plan_params, settings.gripper))

    def _reject_topic_mesh(self, code, message):
        """Forget the topic mesh: requests without a mesh get this code and message."""
        with self._lock:
            self._topic_mesh = None
            self._topic_error = (code, message)
        self.get_logger().error(f'mesh topic: {message}')

    # ---- service ----

    def _on_plan_grasps(self, request, response):
        """Serve one PlanGrasps request; never raises."""
        start = time.perf_counter()
        settings = self._settings
        label, n_faces, hit = request.object_id or '?', len(request.mesh.triangles), None
        response.grasps.header = request.header
        try:
            label, n_faces, hit = self._plan(request, response, settings, start)
        except _RequestFailure as exc:
            self._fail(response, exc.code, str(exc))
        except MeshError as exc:
            self._fail(response, _RESPONSE.RESULT_INVALID_MESH,
                       f'invalid mesh: {exc}')
        except (GripperError, ParameterError) as exc:
            self._fail(response, _RESPONSE.RESULT_INVALID_REQUEST, f'invalid request: {exc}')
        except PlanningTimeout as exc:
            self._fail(response, _RESPONSE.RESULT_TIMED_OUT,
                       f'timed out: {exc}; send a larger timeout (or raise default_timeout); '
                       'a finished decomposition stays cached for the next call')
        except Exception as exc:
            self.get_logger().error(f'plan_grasps: internal error\n{traceback.format_exc()}')
            self._fail(response, _RESPONSE.RESULT_INTERNAL_ERROR,
                       f'internal error: {type(exc).__name__}: {exc}')
        response.time_total = time.perf_counter() - start
        line = (f'plan_grasps: object {label}, {n_faces} faces, surfaces '
                f'{response.surfaces_graspable}/{response.surfaces_found} graspable, '
                f'{len(response.qualities)} grasps, '
                f'{_CACHE_WORDS[hit]}, {response.time_total:.3f} s, '
                f'{RESULT_NAMES.get(response.result_code, response.result_code)}')
        # rclpy requires one severity per call site: two calls, not one with a variable level.
        if response.success:
            self.get_logger().info(line)
        else:
            self.get_logger().warning(f'{line}: {response.message}')
        return response

    @staticmethod
    def _fail(response, code, message):
        """Mark a response as failed with a code and a message."""
        response.success = False
        response.result_code = code
        response.message = message

    def _source(self, request, settings):
        """Return the mesh a request plans on (inline, by object_id, or the topic's)."""
        object_id = request.object_id
        n_faces = len(request.mesh.triangles)
        if n_faces > 0:
            if n_faces > settings.max_mesh_faces:
                raise _RequestFailure(
                    _RESPONSE.RESULT_MESH_TOO_LARGE,
                    f'the mesh has {n_faces} triangles, more than max_mesh_faces = '
                    f'{settings.max_mesh_faces}: simplify it (e.g. quadric decimation) or '
                    'raise the parameter max_mesh_faces')
            n_vertices = len(request.mesh.vertices)
            if n_vertices > MAX_VERTICES_PER_FACE * settings.max_mesh_faces:
                raise _RequestFailure(
                    _RESPONSE.RESULT_MESH_TOO_LARGE,
                    f'the mesh has {n_vertices} vertices, more than {MAX_VERTICES_PER_FACE} '
                    f'per allowed triangle (max_mesh_faces = {settings.max_mesh_faces}): '
                    'drop unused vertices or raise max_mesh_faces')
            vertices, faces = mesh_arrays(request.mesh)
            digest = mesh_digest(vertices, faces)
            source = _MeshSource(vertices, faces, digest, object_id or digest[:8])
        else:
            topic_error = None
            with self._lock:
                source = self._aliases.get(object_id) if object_id else None
                if source is not None:
                    self._aliases.move_to_end(object_id)
                else:
                    source = self._topic_mesh
                    topic_error = self._topic_error
            if source is None and topic_error is not None:
                raise _RequestFailure(*topic_error)
            if source is None:
                named = f'no mesh is cached under object_id {object_id!r}, ' if object_id else ''
                raise _RequestFailure(
                    _RESPONSE.RESULT_NO_MESH,
                    f'the request has no mesh, {named}and no mesh was received on '
                    f'{self._mesh_subscription.topic_name}: send the mesh in the request or '
                    'publish it on the mesh topic')
            if object_id:
                source = dataclasses.replace(source, label=object_id)
        if object_id:
            with self._lock:
                self._aliases[object_id] = source
                self._aliases.move_to_end(object_id)
                self._evict(settings.cache_size)
        return source

    def _plan(self, request, response, settings, start):
        """Plan for a request; fill the response; return (label, faces, cache hit)."""
        translation, rotation = pose_from_msg(request.mesh_pose)
        overrides = request_gripper_overrides(request)
        gripper = settings.gripper.with_overrides(**overrides)
        surface_types = request_surface_types(request)
        timeout = request_timeout(request) or settings.default_timeout
        min_quality = request_min_quality(request)
        deadline = time.monotonic() + timeout
        changes = {}
        if request.max_grasps > 0:
            changes['max_grasps'] = int(request.max_grasps)
        if min_quality is not None:
            changes['min_quality'] = min_quality
        if surface_types is not None:
            changes['surface_types'] = {SurfaceType(t) for t in surface_types}
        params = dataclasses.replace(settings.plan_params, **changes)

        source = self._source(request, settings)
        entry, hit = self._entry(source, settings)
        decomposition = self._wait(
            entry.future, deadline,
            f'the decomposition of the {len(source.faces)}-face mesh took more than '
            f'{timeout:g} s')
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise PlanningTimeout(f'no time left for planning after the decomposition '
                                  f'(budget {timeout:g} s)')
        job = self._planners.submit(
            self._run_plan, source, gripper, params, decomposition, deadline)
        result = self._wait(job, deadline + 1.0, f'planning took more than {timeout:g} s')

        fill_response(response, result, translation, rotation, request.header,
                      e_n_model=params.e_n_model)
        response.cache_hit = hit
        response.time_decomposition = 0.0 if hit else float(entry.seconds)
        n_grasps = len(result.grasps)
        counts = result.counts
        if n_grasps:
            response.success = True
            response.result_code = _RESPONSE.RESULT_SUCCESS
            response.message = (
                f'{n_grasps} grasps on {counts.get("surfaces_graspable", 0)} graspable of '
                f'{counts.get("surfaces_found", 0)} surfaces')
        elif counts.get('surfaces_graspable', 0) == 0:
            self._fail(response, _RESPONSE.RESULT_NO_SUITABLE_SURFACE,
                       self._no_surface_message(decomposition, surface_types, params))
        else:
            self._fail(response, _RESPONSE.RESULT_NO_FEASIBLE_GRASP,
                       self._no_grasp_message(counts, gripper, params))
        if settings.publish_markers:
            frame = request.header.frame_id or settings.marker_frame
            self._marker_worker.submit(
                self._publish_markers, entry, frame, request.header.stamp,
                (translation, rotation), (result, settings.marker_grasps), params, gripper)
        return source.label, len(source.faces), hit

    @staticmethod
    def _run_plan(source, gripper, params, decomposition, deadline):
        """Run the core planner with the time left before the deadline (worker thread)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise PlanningTimeout('the request waited for a free planner past its deadline')
        return core_planner.plan_grasps(
            source.vertices, source.faces, gripper, params=params,
            decomposition=decomposition, timeout=remaining)

    @staticmethod
    def _no_surface_message(decomposition, surface_types, params):
        """Explain RESULT_NO_SUITABLE_SURFACE: what was found and what to change."""
        found = collections.Counter(
            SurfaceType(region.surface_type).name.lower() for region in decomposition.regions)
        found_text = ', '.join(f'{count} {name}' for name, count in sorted(found.items()))
        wanted = (' of the requested types ' + ', '.join(
            SurfaceType(t).name.lower() for t in sorted(surface_types))) if surface_types else ''
        return (f'no graspable surface{wanted}: the decomposition found '
                f'{len(decomposition.regions)} regions ({found_text or "none"}); request other '
                f'surface types, raise max_curvature (now {params.max_curvature:g} 1/m), or '
                'check that the mesh is in metres')

    @staticmethod
    def _no_grasp_message(counts, gripper, params):
        """Explain RESULT_NO_FEASIBLE_GRASP: where the candidates were rejected."""
        rejected = ', '.join(
            f'{counts.get(key, 0)} {key[len("rejected_"):].replace("_", " ")}'
            for key in ('rejected_opening', 'rejected_collision', 'rejected_off_surface',
                        'rejected_curvature', 'rejected_quality'))
        return (f'none of {counts.get("candidates_generated", 0)} candidate grasps is feasible '
                f'(rejected: {rejected}); for opening rejections use a gripper with a larger '
                f'max_opening (now {gripper.max_opening:g} m), for quality ones lower '
                f'min_quality (now {params.min_quality:g})')

    # ---- markers ----

    def _publish_markers(self, *args):
        """Publish markers (see ``_build_and_publish_markers``); log instead of raising."""
        try:
            self._build_and_publish_markers(*args)
        except Exception:
            if not self._closing.is_set():
                self.get_logger().error(f'markers not published:\n{traceback.format_exc()}')

    def _build_and_publish_markers(self, entry, frame_id, stamp, pose, plan, params, gripper):
        """Publish regions, fitted surfaces and (optionally) grasps of a decomposition."""
        if entry.future.exception(timeout=0.0) is not None:
            return
        decomposition = entry.future.result(timeout=0.0)
        if stamp is None:
            stamp = self.get_clock().now().to_msg()
        translation, rotation = pose if pose is not None else (np.zeros(3), np.eye(3))
        region_pose = pose_msg(translation, quaternions_from_matrices(rotation))
        mesh = decomposition.mesh
        markers = []
        # Triangle corners of the regions, as Point objects, for the last decomposition drawn
        # only (they cost about 100 bytes per corner).
        if self._region_points[0] is not decomposition:
            self._region_points = (decomposition, {
                region.id: triangle_points(mesh.vertices, mesh.faces, region.face_indices)
                for region in decomposition.regions})
        region_points = self._region_points[1]
        for region in decomposition.regions:
            points = region_points[region.id]
            markers.append(region_marker(
                region.id, region.surface_type, points, frame_id, stamp, region_pose))
        for region in core_planner.graspable_regions(decomposition, params, gripper):
            markers.append(surface_marker(region, frame_id, stamp, translation, rotation))
        if plan is not None:
            result, count = plan
            grasps = list(result.grasps)[:count]
            colors = grasp_colors(len(grasps))
            if grasps:
                positions, rotations = transformed_poses(
                    np.array([g.position for g in grasps]), np.array([g.rotation for g in grasps]),
                    translation, rotation)
                for rank, grasp in enumerate(grasps):
                    markers.append(grasp_marker(
                        rank, positions[rank], rotations[rank], gripper, grasp.opening_width,
                        frame_id, stamp, colors[rank]))
        with self._marker_lock:
            if self.context.ok() and not self._closing.is_set():
                self._marker_publisher.publish(marker_array(markers))

    # ---- shutdown ----

    def destroy_node(self):
        """Stop the worker threads, then destroy the node."""
        self._closing.set()
        self._decomposers.shutdown()
        self._planners.shutdown()
        self._marker_worker.shutdown()
        with self._marker_lock:
            return super().destroy_node()


def _end_process(executor):
    """
    End the process at once after a clean ROS shutdown, skipping the interpreter's teardown.

    By then the node is destroyed (its service and topics leave the graph, so clients see the
    service go at once) and the context shut down; here the executor's threads are joined, the
    context is destroyed, output is flushed, and the process exits with status 0. What is skipped
    is the interpreter's teardown of the numerical modules (numba, scipy, fcl) and of a daemon
    worker that may be inside a long decomposition: 0.5 s on an idle machine, more than 2 s on
    a loaded one (measured), which would break "SIGINT stops the node within 2 s".
    """
    executor.shutdown(timeout_sec=EXIT_WAIT)
    get_default_context().destroy()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def main(args=None):
    """Run the grasp_planner node until SIGINT or shutdown, then end the process."""
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor(num_threads=max(EXECUTOR_THREADS, os.cpu_count() or 1))
    try:
        # Built inside the try: a SIGINT during start-up (the service may already be visible)
        # ends the process as cleanly as one while spinning.
        node = GraspPlannerNode()
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    _end_process(executor)


if __name__ == '__main__':
    main()
