"""
The node's MoveIt interfaces: the ``GraspPlanning`` action and service.

``attach`` offers, when ``moveit_msgs`` and ``grasping_msgs`` are importable (a log line says
which are missing otherwise), the action ``grasp_planning`` (``grasping_msgs``; feedback twice,
cancel stops the goal's planning, a failed goal is aborted with an empty list) and the service
``plan_moveit_grasps`` (``moveit_msgs``; ``movable_obstacles`` become scene obstacles,
``error_code`` tells the outcome). Both build a ``PlanRequest``
(``msg_adapters.moveit.plan_request``), call the same ``GraspService.plan`` as ``PlanGrasps``
with the node's settings, and return ``moveit_msgs/Grasp`` for the settings' end effector. A
goal object with neither meshes nor primitives is planned from its ``point_cluster``
(``serving.cloud_plans``, one object on its ``surface``).
Frames, fields, failures and cancel timing: ``docs/moveit.md``.
"""

import dataclasses
import threading
import time
import types

from msg_adapters.clouds import points_from_cloud2
import numpy as np
from quadgrasp_core.errors import CloudError
from quadgrasp_core.scene import lowest_support_plane, support_plane_from_coefficients
from quadgrasp_core.serving.cloud_plans import CloudInput, serve_cloud
from quadgrasp_core.serving.requests import PlanRequest

# Seconds between checks for a cancel request while a goal is planned.
CANCEL_POLL = 0.02
# Seconds a canceled goal waits for its plan to stop before it answers (it takes ~10 ms).
CANCEL_JOIN = 1.0

_MISSING_HINT = ('install ros-jazzy-moveit-msgs and ros-jazzy-grasping-msgs, or build them '
                 'from ../shared/ros-interfaces with scripts/setup.sh')


def attach(node, service_core):
    """
    Create the action server and the service on ``node``; return them, or None.

    ``service_core`` is the node's ``serving.service.GraspService``. Returns None (after an
    info log line naming the missing package) when the interfaces are not importable.
    """
    try:
        from grasping_msgs.action import GraspPlanning as GraspPlanningAction
        from moveit_msgs.srv import GraspPlanning as GraspPlanningService
    except ImportError as exc:
        node.get_logger().info(
            f'MoveIt interfaces not offered (no GraspPlanning action or service): {exc}; '
            f'{_MISSING_HINT}')
        return None
    return MoveItServers(node, service_core, GraspPlanningAction, GraspPlanningService)


def detach(servers):
    """Destroy the servers of ``attach`` (None: nothing to do)."""
    if servers is not None:
        servers.destroy()


class MoveItServers:
    """The ``GraspPlanning`` action server and service of one node (see the module)."""

    def __init__(self, node, service_core, action_type, service_type):
        from msg_adapters import moveit
        from rclpy.action import ActionServer
        from rclpy.action import CancelResponse
        from rclpy.action import GoalResponse
        from rclpy.callback_groups import ReentrantCallbackGroup
        self._moveit = moveit
        self._node = node
        self._core = service_core
        self._action_type = action_type
        self._closing = threading.Event()
        group = ReentrantCallbackGroup()
        self._action = ActionServer(
            node, action_type, node.get_parameter('moveit.action_name').value,
            execute_callback=self._execute, goal_callback=lambda goal: GoalResponse.ACCEPT,
            cancel_callback=lambda goal_handle: CancelResponse.ACCEPT, callback_group=group)
        self._service = node.create_service(
            service_type, node.get_parameter('moveit.service_name').value, self._on_service,
            callback_group=group)
        end_effector = node.settings.end_effector
        node.get_logger().info(
            f'MoveIt: action {node.get_parameter("moveit.action_name").value} '
            f'(grasping_msgs/action/GraspPlanning), service {self._service.srv_name} '
            f'(moveit_msgs/srv/GraspPlanning); grasp poses of link '
            f'{end_effector.parent_link or "(none: the TCP)"}, finger joints '
            f'{", ".join(end_effector.finger_joints) or "(none)"}')

    # ---- common ----

    def _request(self, shapes, object_id, pose=None):
        """Return (PlanRequest, None) of an object's shapes, or (None, (code, message))."""
        moveit = self._moveit
        settings = self._node.settings
        try:
            parts = moveit.object_parts(*shapes, settings.max_mesh_faces)
            translation, rotation = (None, None) if pose is None else (
                moveit.pose_from_msg(pose))
            return moveit.plan_request(parts, translation, rotation,
                                       object_id=object_id), None
        except moveit.UnsupportedShape as exc:
            return None, (moveit.MoveItErrorCodes.UNRECOGNIZED_GOAL_TYPE, f'invalid object: {exc}')
        except (moveit.MeshError, moveit.ParameterError, ValueError) as exc:
            return None, (moveit.MoveItErrorCodes.FAILURE, f'invalid object: {exc}')

    def _with_obstacles(self, core, obstacles, frame_id, settings):
        """Return (the request with the obstacles in its mesh frame, None) or (None, error)."""
        moveit = self._moveit
        try:
            meshes = moveit.obstacle_meshes(obstacles, frame_id, core.translation,
                                            core.rotation, settings.max_mesh_faces)
        except moveit.UnsupportedShape as exc:
            return None, (moveit.MoveItErrorCodes.UNRECOGNIZED_GOAL_TYPE,
                          f'invalid movable_obstacles: {exc}')
        except (moveit.MeshError, moveit.ParameterError, ValueError) as exc:
            return None, (moveit.MoveItErrorCodes.FAILURE, f'invalid movable_obstacles: {exc}')
        return dataclasses.replace(core, obstacles=meshes), None

    def _messages(self, outcome, header, object_id, settings):
        """Return the ``moveit_msgs/Grasp`` list of an outcome."""
        moveit = self._moveit
        return moveit.grasp_msgs(outcome, header, settings.end_effector,
                                 object_id or outcome.label, moveit.retreat_direction(settings))

    def _log(self, what, outcome, count):
        """Log one line per served call (warning when it failed)."""
        line = (f'{what}: object {outcome.label}, {outcome.n_faces} faces, {count} grasps, '
                f'{outcome.time_total:.3f} s, {outcome.code.name}')
        if count:
            self._node.get_logger().info(line)
        else:
            self._node.get_logger().warning(f'{line}: {outcome.message.splitlines()[0]}')

    def _cluster_request(self, obj, settings):
        """
        Return the request of an object given as its point cluster.

        ``(PlanRequest, CloudInput, None)``, or ``(None, None, (code, message))`` when the
        cluster is unusable.

        The object's ``surface`` is the support plane when set, else the plane under the
        cluster's lowest point against the node's ``gravity``; the sensor origin is the
        parameter ``moveit.cluster_viewpoint`` (in the object's frame).
        """
        moveit = self._moveit
        try:
            cluster = obj.point_cluster
            frame = obj.header.frame_id
            if cluster.header.frame_id and frame and cluster.header.frame_id != frame:
                raise CloudError(f'point_cluster is in frame {cluster.header.frame_id!r}, the '
                                 f'object in {frame!r}; send both in one frame')
            points = points_from_cloud2(cluster, settings.max_cloud_points, 'max_cloud_points')
            coefficients = [obj.surface.coef[i] for i in range(4)]
            if any(coefficients):
                support = support_plane_from_coefficients(coefficients)
            else:
                finite = points.reshape(-1, 3)[np.isfinite(points.reshape(-1, 3)).all(axis=1)]
                if len(finite) == 0:
                    raise CloudError('point_cluster has no finite point')
                support = lowest_support_plane(finite, up=-np.asarray(settings.gravity))
            viewpoint = np.asarray(settings.cluster_viewpoint, dtype=np.float64)
            request = PlanRequest(object_id=obj.name, support_plane=support)
            return request, CloudInput(points, viewpoint, one_object=True), None
        except (CloudError, moveit.ParameterError, ValueError) as exc:
            return None, None, (moveit.MoveItErrorCodes.FAILURE, f'invalid point_cluster: {exc}')

    # ---- action ----

    def _execute(self, goal_handle):
        """Plan one GraspPlanning goal; feedback, then the ranked result (never raises)."""
        received = time.monotonic()  # the goal's budget counts from here
        action = self._action_type
        settings = self._node.settings
        obj = goal_handle.request.object
        shapes = (obj.meshes, obj.mesh_poses, obj.primitives, obj.primitive_poses)
        cloud = None
        if not obj.meshes and not obj.primitives and (
                obj.point_cluster.width * obj.point_cluster.height or obj.point_cluster.data):
            # simple_grasping's convention: an object without shapes is its point cluster.
            request, cloud, error = self._cluster_request(obj, settings)
        else:
            request, error = self._request(shapes, obj.name)
        if error is not None:
            self._node.get_logger().error(f'grasp_planning: goal aborted: {error[1]}')
            goal_handle.abort()
            return action.Result()
        done = threading.Event()
        cancel = threading.Event()
        box = {}

        def candidates(evaluated, gripper):
            # First feedback: the candidates that passed the object-frame checks, best epsilon
            # first (not yet checked against the support plane, approach cone and weight).
            if cancel.is_set():
                return
            limit = request.max_grasps or settings.plan_params.max_grasps
            partial = types.SimpleNamespace(
                result=types.SimpleNamespace(grasps=list(evaluated.candidates)[:limit]),
                gripper=gripper, translation=request.translation, rotation=request.rotation,
                label=request.object_id)
            found = self._messages(partial, obj.header, obj.name, settings)
            if found:
                goal_handle.publish_feedback(action.Feedback(grasps=found))

        request = dataclasses.replace(request, cancel=cancel, on_candidates=candidates,
                                      received=received)

        def plan():
            box['outcome'] = (self._core.plan(request, settings) if cloud is None else
                              serve_cloud(request, cloud, settings, settings.max_cloud_points))
            done.set()

        threading.Thread(target=plan, name='quadgrasp-moveit-goal', daemon=True).start()
        while not done.wait(CANCEL_POLL):
            if goal_handle.is_cancel_requested or self._closing.is_set():
                cancel.set()  # the plan stops at its next check and frees its thread
                done.wait(CANCEL_JOIN)
                goal_handle.canceled()
                self._node.get_logger().info(
                    f'grasp_planning: goal {bytes(goal_handle.goal_id.uuid).hex()[:8]} '
                    'canceled: its planning stopped (a running decomposition finishes in the '
                    'background and stays cached)')
                return action.Result()
        outcome = box['outcome']
        grasps = self._messages(outcome, obj.header, obj.name, settings)
        self._log('grasp_planning', outcome, len(grasps))
        if not grasps:
            goal_handle.abort()
            return action.Result()
        goal_handle.publish_feedback(action.Feedback(grasps=grasps))  # the final grasps
        goal_handle.succeed()
        return action.Result(grasps=grasps)

    # ---- service ----

    def _on_service(self, request, response):
        """Serve one moveit_msgs/srv/GraspPlanning call (never raises)."""
        received = time.monotonic()  # the call's budget counts from here
        moveit = self._moveit
        settings = self._node.settings
        target = request.target
        shapes = (target.meshes, target.mesh_poses, target.primitives, target.primitive_poses)
        core, error = self._request(shapes, target.id, target.pose)
        if error is None and request.movable_obstacles:
            core, error = self._with_obstacles(core, request.movable_obstacles,
                                               target.header.frame_id, settings)
        if error is not None:
            response.error_code = moveit.error_code_msg(*error)
            self._node.get_logger().warning(f'plan_moveit_grasps: {error[1]}')
            return response
        outcome = self._core.plan(dataclasses.replace(core, received=received), settings)
        response.grasps = self._messages(outcome, target.header, target.id, settings)
        message = outcome.message.splitlines()[0] if outcome.message else ''
        if request.movable_obstacles and outcome.result is not None:
            message += (f'; {len(request.movable_obstacles)} movable_obstacles checked: '
                        f'{outcome.result.counts.get("rejected_obstacle", 0)} candidates '
                        'rejected')
        response.error_code = moveit.error_code_msg(outcome.code, message)
        self._log('plan_moveit_grasps', outcome, len(response.grasps))
        return response

    def destroy(self):
        """Stop answering: running goals end as canceled; destroy the server and service."""
        self._closing.set()
        self._action.destroy()
        self._node.destroy_service(self._service)
