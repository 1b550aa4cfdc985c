"""
The ``grasp_planner`` node: mesh subscription, ``plan_grasps`` service, cluster markers.

A thin rclpy shell around ``quadgrasp_core.serving.service.GraspService`` (object, candidate and
selection caches, worker threads): ``msg_adapters`` turns a request into a core
``PlanRequest`` and the ``PlanOutcome`` into the response. Interfaces (names are parameters):

- ``mesh`` (``shape_msgs/Mesh``): two reliable readers, transient local (a latched mesh) and
  volatile (default-QoS publishers); a message reaching both is handled once; each new mesh is
  prepared once in the background;
- ``points`` (``sensor_msgs/PointCloud2``, best effort): the last cloud of a table scene;
- ``plan_grasps`` (``quadgrasp_interfaces/srv/PlanGrasps``) on the inline mesh, the mesh cached
  under ``object_id``, the inline cloud (``serving.cloud_plans``: grasps per segmented object,
  ``object_ids``), or the newest of the last topic mesh and cloud; the MoveIt action and
  service of ``moveit_servers`` when their interfaces are installed;
- ``clusters`` (``visualization_msgs/MarkerArray``, transient local): regions, fitted surfaces
  and the top grasps; for a cloud, its objects, support plane and predicting quadrics.

Callbacks only wait on the workers, so a long plan does not block other calls under a
``MultiThreadedExecutor`` (as ``main`` spins). Clients making many concurrent calls need a
deeper response history than the services default (README, "ROS interface").
"""
import collections
import dataclasses
import hashlib
import os
import threading
import time

from msg_adapters.cloud_markers import cloud_markers
from msg_adapters.clouds import points_from_cloud2
from msg_adapters.markers import marker_array
from msg_adapters.markers import plan_markers
from msg_adapters.markers import region_point_lists
from msg_adapters.meshes import mesh_arrays_from_cdr
from msg_adapters.parameters import parameter_descriptor
from msg_adapters.responses import fill_response
from msg_adapters.responses import RESULT_NAMES
from msg_adapters.services import core_request
from msg_adapters.services import request_cloud
from msg_adapters.services import with_mesh
import numpy as np
from quadgrasp_core.errors import CloudError
from quadgrasp_core.errors import GripperError
from quadgrasp_core.errors import MeshError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.candidates.evaluate import graspable_regions
from quadgrasp_core.serving.cloud_plans import serve_cloud
from quadgrasp_core.serving.parameters import parameter_specs
from quadgrasp_core.serving.parameters import settings_from_values
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_core.serving.requests import PlanOutcome
from quadgrasp_core.serving.service import GraspService
from quadgrasp_core.warmup import freeze_heap
from quadgrasp_interfaces.srv import PlanGrasps
from quadgrasp_ros import moveit_servers
from quadgrasp_ros.lifecycle import end_process
from quadgrasp_ros.lifecycle import stop_node
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSPolicyKind
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from shape_msgs.msg import Mesh
from visualization_msgs.msg import MarkerArray

#: Name of the node (and of its executable).
NODE_NAME = 'grasp_planner'
# Seconds between two looks of main()'s spin loop at SIGINT / SIGTERM.
STOP_POLL = 0.05
# Executor threads of main(): callbacks only wait on the service's workers, so these are cheap.
EXECUTOR_THREADS = 16
# Depth of the service's request queue: concurrent calls beyond it would be dropped by DDS.
SERVICE_QUEUE_DEPTH = 1000
# Messages remembered by the mesh readers to drop the second copy of a latched publisher's mesh
# (it reaches both the transient-local and the volatile reader).
SEEN_MESH_MESSAGES = 16

# Log words for a request's object: from the cache, prepared for it, or not reached.
_CACHE_WORDS = {True: 'cached', False: 'decomposed', None: 'no decomposition'}


class GraspPlannerNode(Node):
    """
    The rclpy node ``grasp_planner`` (see the module docstring for its interfaces).

    Keyword arguments go to ``rclpy.node.Node`` (``context``, ``parameter_overrides``,
    ``namespace``, ``cli_args``, ...). The constructor does not block; spin the node with a
    ``MultiThreadedExecutor`` so that callbacks can run while others wait for a plan.
    """

    def __init__(self, node_name=NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._marker_lock = threading.Lock()
        self._closing = threading.Event()
        self._region_points = (None, {})
        self._specs = {spec.name: spec for spec in parameter_specs()}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameters('', [
            (spec.name, spec.default, parameter_descriptor(spec))
            for spec in self._specs.values()])
        self._settings = settings_from_values(self._parameter_values())
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._service_core = GraspService(on_prepare=lambda label, n_faces, digest: (
            self.get_logger().info(f'decomposing {label} ({n_faces} faces, hash {digest[:8]}) '
                                   'in the background')))
        self._marker_worker = collections.deque()
        self._marker_event = threading.Event()
        threading.Thread(target=self._marker_loop, name='quadgrasp-markers', daemon=True).start()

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
        # The points topic: best effort, so that camera drivers (sensor-data QoS) and reliable
        # publishers both match; the last cloud is kept as received and read per request.
        self._topic_lock = threading.Lock()
        self._topic_cloud = None
        self._newest_topic = 'mesh'
        self._points_subscription = self.create_subscription(
            PointCloud2, self.get_parameter('points_topic').value, self._on_points,
            QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE),
            callback_group=MutuallyExclusiveCallbackGroup())
        self._service = self.create_service(
            PlanGrasps, self.get_parameter('service_name').value, self._on_plan_grasps,
            qos_profile=service_qos, callback_group=ReentrantCallbackGroup())
        self._moveit = moveit_servers.attach(self, self._service_core)  # MoveIt interfaces
        self.get_logger().info(
            f'ready: gripper {self._settings.gripper.name}, service '
            f'{self._service.srv_name}, mesh topic {self._mesh_subscription.topic_name}, '
            f'points topic {self._points_subscription.topic_name}, '
            f'markers on {self._marker_publisher.topic_name}')

    # ---- parameters ----

    def _parameter_values(self, changes=()):
        """Return the current parameter values, with some changed ones replacing them."""
        values = {name: (self.get_parameter(name).value if self.has_parameter(name)
                         else spec.default) for name, spec in self._specs.items()}
        values.update((parameter.name, parameter.value) for parameter in changes)
        return values

    def _on_set_parameters(self, parameters):
        """Accept a parameter change only when the resulting settings are valid."""
        for parameter in parameters:
            value = parameter.value
            if isinstance(value, float) and not np.isfinite(value):
                return SetParametersResult(
                    successful=False, reason=f'{parameter.name} must be finite')
        try:
            settings_from_values(self._parameter_values(parameters))
        except (GripperError, ParameterError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        """Rebuild the settings snapshot after an accepted change and shrink the caches."""
        self._settings = settings_from_values(self._parameter_values())
        self._service_core.shrink(self._settings)

    @property
    def settings(self):
        """Return the current Settings snapshot (gripper, planning parameters, limits)."""
        return self._settings

    def prepared_object(self, vertices, faces):
        """Return the node's prepared object of a mesh when it has one, else None."""
        return self._service_core.cached_object(vertices, faces, self._settings)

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
        """Keep a mesh received on the topic and start preparing it in the background."""
        key = self._mesh_message_key(data, info)
        if key in self._seen_meshes:
            return  # the same message, received by the other mesh reader
        self._seen_meshes.append(key)
        with self._topic_lock:
            self._newest_topic = 'mesh'
        settings = self._settings
        topic = self._mesh_subscription.topic_name
        try:
            vertices, faces = mesh_arrays_from_cdr(data)
        except MeshError as exc:
            return self._reject_topic_mesh(Outcome.INVALID_MESH, (
                f'the last mesh received on {topic} is invalid: {exc}; publish a valid one'))
        error = self._service_core.size_error(len(faces), len(vertices), settings.max_mesh_faces,
                                              f'the last mesh received on {topic}')
        if error:
            return self._reject_topic_mesh(Outcome.MESH_TOO_LARGE, error)
        entry, hit = self._service_core.receive_mesh(vertices, faces, settings)
        self.get_logger().info(
            f'mesh topic: {len(faces)} faces, {len(vertices)} vertices, {entry.label}'
            + (' (cached)' if hit else ', decomposing in the background'))
        if settings.publish_markers:
            entry.future.add_done_callback(
                lambda future: self._queue_markers(future, settings))

    def _on_points(self, msg):
        """Keep the last cloud of the points topic (read when a request plans on it)."""
        with self._topic_lock:
            self._topic_cloud = msg
            self._newest_topic = 'cloud'

    def _request_cloud(self, request, settings):
        """
        Return the ``CloudInput`` a request plans on, or None for a mesh plan.

        The request's own cloud; else, when the newest topic message is a cloud, the points
        topic's last cloud (its frame must be the request's, or the request's frame empty).
        Raises ``CloudError`` for an unreadable cloud.
        """
        cloud = request_cloud(request, settings.max_cloud_points, 'max_cloud_points')
        if cloud.points is None:
            with self._topic_lock:
                message = self._topic_cloud if self._newest_topic == 'cloud' else None
            if message is None:
                return None
            frame = request.header.frame_id
            if frame and message.header.frame_id and message.header.frame_id != frame:
                raise CloudError(
                    f'the last cloud of {self._points_subscription.topic_name} is in frame '
                    f'{message.header.frame_id!r}, the request in {frame!r}; send the '
                    "request in the cloud's frame or leave header.frame_id empty")
            cloud = dataclasses.replace(cloud, points=points_from_cloud2(
                message, settings.max_cloud_points, 'max_cloud_points'))
        return cloud

    def _reject_topic_mesh(self, code, message):
        """Forget the topic mesh: requests without a mesh get this code and message."""
        self._service_core.reject_topic_mesh(code, message)
        self.get_logger().error(f'mesh topic: {message}')

    def _queue_markers(self, future, settings):
        """Queue the region markers of a prepared topic mesh (no plan yet)."""
        if future.exception() is not None:
            return
        graspable = future.result()
        regions = graspable_regions(graspable, settings.plan_params, settings.gripper)
        self._submit_markers(self._build_and_publish_markers, graspable, regions,
                             settings.marker_frame, None, None, None, settings.gripper)

    # ---- service ----

    def _on_plan_grasps(self, request, response):
        """Serve one PlanGrasps request; never raises."""
        received = time.monotonic()  # the request's budget counts from here
        settings = self._settings
        cloud = None
        try:
            if len(request.mesh.triangles) == 0:
                cloud = self._request_cloud(request, settings)
            if cloud is None:
                core = dataclasses.replace(
                    with_mesh(core_request(request), request, settings.max_mesh_faces),
                    received=received)
            else:
                core = dataclasses.replace(core_request(request), received=received)
        except (GripperError, ParameterError) as exc:
            outcome = PlanOutcome(Outcome.INVALID_REQUEST, f'invalid request: {exc}')
        except CloudError as exc:
            outcome = PlanOutcome(Outcome.INVALID_CLOUD, f'invalid cloud: {exc}')
        except MeshError as exc:
            outcome = PlanOutcome(Outcome.INVALID_MESH, f'invalid mesh: {exc}')
        else:
            outcome = (self._service_core.plan(core, settings) if cloud is None
                       else serve_cloud(core, cloud, settings, settings.max_cloud_points))
        if outcome.code == Outcome.INTERNAL_ERROR and '\n' in outcome.message:
            self.get_logger().error(f'plan_grasps: {outcome.message}')
            outcome.message = outcome.message.split('\n', 1)[0]
        fill_response(response, outcome, request.header)
        counts = outcome.result.counts if outcome.result is not None else {}
        line = (f'plan_grasps: object {outcome.label}, {outcome.n_faces} faces, surfaces '
                f'{counts.get("surfaces_graspable", 0)}/{counts.get("surfaces_found", 0)} '
                f'graspable, {len(response.qualities)} grasps, {_CACHE_WORDS[outcome.cache_hit]}'
                f'{", plan cached" if outcome.plan_cache_hit else ""}, '
                f'{outcome.time_total:.3f} s, {RESULT_NAMES.get(int(outcome.code), outcome.code)}')
        # rclpy requires one severity per call site: two calls, not one with a variable level.
        if response.success:
            self.get_logger().info(line)
        else:
            self.get_logger().warning(f'{line}: {response.message}')
        if settings.publish_markers and outcome.cloud_plan is not None:
            self._submit_markers(self._publish_cloud_markers, outcome.cloud_plan,
                                 outcome.gripper, request.header.frame_id or
                                 settings.marker_frame, request.header.stamp)
        elif settings.publish_markers and outcome.result is not None:
            # A database answer has no decomposition (graspable None): its grasps only.
            self._submit_markers(
                self._build_and_publish_markers,
                outcome.result.graspable, outcome.result.graspable_regions,
                request.header.frame_id or settings.marker_frame, request.header.stamp,
                (outcome.translation, outcome.rotation),
                (outcome.result, settings.marker_grasps), outcome.gripper)
        return response

    # ---- markers ----

    def _submit_markers(self, build, *args):
        """Queue one marker publication, ``build(*args)``, for the marker thread."""
        self._marker_worker.append((build, args))
        self._marker_event.set()

    def _marker_loop(self):
        """Publish queued markers one at a time (daemon thread); log instead of raising."""
        while not self._closing.is_set():
            if not self._marker_event.wait(0.05):
                continue
            self._marker_event.clear()
            while self._marker_worker:
                build, args = self._marker_worker.popleft()
                try:
                    build(*args)
                except Exception:
                    if not self._closing.is_set():
                        self.get_logger().error('markers not published', throttle_duration_sec=1)

    def _publish_cloud_markers(self, cloud_plan, gripper, frame_id, stamp):
        """Publish a cloud plan's markers: objects, support plane, quadrics, best grasps."""
        if stamp is None:
            stamp = self.get_clock().now().to_msg()
        markers = cloud_markers(cloud_plan, gripper, frame_id, stamp)
        with self._marker_lock:
            if self.context.ok() and not self._closing.is_set():
                self._marker_publisher.publish(marker_array(markers))

    def _build_and_publish_markers(self, graspable, regions, frame_id, stamp, pose, plan,
                                   gripper):
        """
        Publish regions, fitted surfaces (of ``regions``) and the grasps of a plan.

        ``graspable`` None (a database answer): the grasps' gripper outlines alone.
        """
        if stamp is None:
            stamp = self.get_clock().now().to_msg()
        # Triangle corners of the regions, as Point objects, for the last object drawn only
        # (they cost about 100 bytes per corner).
        if graspable is not None and self._region_points[0] is not graspable:
            self._region_points = (graspable, region_point_lists(graspable.decomposition))
        markers = plan_markers(None if graspable is None else graspable.decomposition,
                               self._region_points[1], regions, frame_id, stamp, pose, plan,
                               gripper)
        with self._marker_lock:
            if self.context.ok() and not self._closing.is_set():
                self._marker_publisher.publish(marker_array(markers))

    # ---- shutdown ----

    def stop_workers(self):
        """Stop the worker threads: waiting requests answer "shutting down" at once."""
        self._closing.set()
        self._service_core.shutdown()

    def destroy_node(self):
        """Stop the worker threads, then destroy the node."""
        self.stop_workers()
        moveit_servers.detach(self._moveit)
        with self._marker_lock:
            return super().destroy_node()


def main(args=None):
    """Run the grasp_planner node until SIGINT, SIGTERM or shutdown, then end the process."""
    import signal
    from rclpy.signals import SignalHandlerOptions
    # The node's own signal handling: SIGINT and SIGTERM only ask the spin loop to stop, so the
    # context stays valid until the callbacks have left (see lifecycle.stop_node).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    node = None
    executor = MultiThreadedExecutor(num_threads=max(EXECUTOR_THREADS, os.cpu_count() or 1))
    try:
        # Built inside the try: a signal during start-up (the service may already be visible)
        # ends the process as cleanly as one while spinning.
        node = GraspPlannerNode()
        executor.add_node(node)
        # The objects of start-up (modules, the node) are not walked by later collections: a
        # full collection would otherwise pause every plan in flight for 25-90 ms.
        freeze_heap()
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop_node(node, executor)
    end_process(executor)


if __name__ == '__main__':
    main()
