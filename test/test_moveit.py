"""Tests of the MoveIt interfaces: end effectors, moveit_msgs/Grasp, action and service."""

import os
import pathlib
import sys
import threading
import time
import types

import numpy as np
import pytest
from quadgrasp_core.end_effector import EndEffector, load_end_effector
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.gripper import GRIPPER_PRESETS, load_gripper
from quadgrasp_core.presentation import shapes
from scipy.spatial.transform import Rotation

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
INTERFACE_SOURCES = pathlib.Path(os.environ.get(
    'QUADGRASP_ROS_INTERFACES', REPO_ROOT.parent / 'shared' / 'ros-interfaces'))


def _interfaces_importable():
    try:
        import grasping_msgs.action  # noqa: F401
        import moveit_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True


def _why_not_installed():
    """Return why moveit_msgs / grasping_msgs are missing, as the set-up recorded it."""
    status = pathlib.Path(sys.prefix, '.quadgrasp', 'moveit_interfaces.status')
    recorded = status.read_text().strip() if status.is_file() else 'scripts/setup.sh not run'
    return (f'moveit_msgs / grasping_msgs not importable; set-up: {recorded} '
            '(docs/setup.md: where scripts/setup.sh gets them)')


needs_moveit = pytest.mark.skipif(not _interfaces_importable(), reason=_why_not_installed())


# ---- end effectors (no ROS messages) ----

def test_interfaces_are_built_when_their_sources_are_present():
    if not (INTERFACE_SOURCES / 'moveit_msgs' / 'package.xml').is_file():
        pytest.skip(f'no interface sources at {INTERFACE_SOURCES}')
    assert _interfaces_importable(), 'run scripts/setup.sh: it builds moveit_msgs'


@pytest.mark.parametrize('name', GRIPPER_PRESETS)
def test_presets_have_end_effectors_whose_joint_map_inverts(name):
    gripper = load_gripper(name)
    end_effector = load_end_effector(name)
    assert end_effector.parent_link and end_effector.finger_joints
    widths = np.linspace(0.0, gripper.max_opening, 7)
    positions = end_effector.joint_positions(widths)
    assert positions.shape == (7, len(end_effector.finger_joints))
    np.testing.assert_allclose(end_effector.widths(positions), widths, atol=1e-12)
    # The gripper frame's approach axis is the parent link's +z for all three presets.
    np.testing.assert_allclose(end_effector.tcp_rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_franka_fingers_are_half_the_width_each():
    end_effector = load_end_effector('franka_hand')
    assert end_effector.parent_link == 'panda_hand'
    assert end_effector.finger_joints == ('panda_finger_joint1', 'panda_finger_joint2')
    assert end_effector.tcp_translation == (0.0, 0.0, 0.1034)
    for width in (0.0, 0.013, 0.08):
        np.testing.assert_allclose(end_effector.joint_positions([width]), [[width / 2] * 2])


def test_robotiq_knuckle_runs_from_open_to_closed():
    end_effector = load_end_effector('robotiq_2f85')
    assert end_effector.finger_joints == ('robotiq_85_left_knuckle_joint',)
    np.testing.assert_allclose(end_effector.joint_positions([0.085, 0.0]), [[0.0], [0.8]],
                               atol=1e-12)
    assert end_effector.assumed


def test_end_effector_overrides_and_bad_values():
    end_effector = load_end_effector('franka_hand')
    moved = end_effector.with_overrides(
        parent_link='panda_link8',
        tcp_to_parent=[0.0, 0.0, 0.1034, 0.0, 0.0, -0.3826834, 0.9238795])
    assert moved.parent_link == 'panda_link8'
    np.testing.assert_allclose(moved.tcp_quaternion, [0.0, 0.0, -0.3826834, 0.9238795],
                               atol=1e-7)
    assert end_effector.with_overrides(tcp_to_parent=[0.0] * 7) is end_effector
    with pytest.raises(ParameterError, match='unit quaternion'):
        end_effector.with_overrides(tcp_to_parent=[0, 0, 0.1, 0, 0, 0, 2])
    with pytest.raises(ParameterError, match='joint_map'):
        end_effector.with_overrides(finger_joints=['a'], joint_map=[0.0, 1.0, 2.0])
    with pytest.raises(ParameterError, match='metres'):
        EndEffector(tcp_translation=(0.0, 0.0, 103.4))


# ---- moveit_msgs/Grasp ----

def _fake_outcome(gripper, translation, rotation, grasps):
    return types.SimpleNamespace(result=types.SimpleNamespace(grasps=grasps), gripper=gripper,
                                 translation=translation, rotation=rotation, label='x')


def _fake_grasp(rng, rank):
    return types.SimpleNamespace(
        rank=rank, position=rng.normal(size=3) * 0.05,
        rotation=Rotation.random(random_state=rng).as_matrix(), opening_width=0.03 + 0.01 * rank,
        pregrasp_distance=0.1, quality=1.0 / rank, min_grip_force=3.0, surface_id=rank + 3,
        candidate_index=10 * rank, recommended_grip_force=4.5 + rank)


@needs_moveit
@pytest.mark.parametrize('name', GRIPPER_PRESETS)
def test_grasp_pose_is_the_parent_link_by_an_independent_composition(name):
    from msg_adapters.moveit import grasp_msgs
    from std_msgs.msg import Header
    rng = np.random.default_rng(3)
    gripper, end_effector = load_gripper(name), load_end_effector(name)
    mesh_rotation = Rotation.random(random_state=rng)
    mesh_translation = rng.normal(size=3)
    grasps = [_fake_grasp(rng, rank) for rank in (1, 2, 3)]
    header = Header(frame_id='world')
    messages = grasp_msgs(_fake_outcome(gripper, mesh_translation, mesh_rotation.as_matrix(),
                                        grasps), header, end_effector, 'obj',
                          retreat=(0.0, 0.0, 1.0))
    tcp_rotation = Rotation.from_quat(end_effector.tcp_quaternion)
    tcp_translation = np.array(end_effector.tcp_translation)
    for grasp, msg in zip(grasps, messages):
        # world <- mesh <- gripper <- parent: T_FM T_MG T_PG^-1, with scipy's rotations.
        grasp_rotation = Rotation.from_matrix(grasp.rotation)
        gripper_in_world = mesh_rotation * grasp_rotation
        gripper_origin = mesh_rotation.apply(grasp.position) + mesh_translation
        parent_rotation = gripper_in_world * tcp_rotation.inv()
        parent_origin = gripper_origin + parent_rotation.apply(-tcp_translation)
        pose = msg.grasp_pose.pose
        np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z],
                                   parent_origin, atol=1e-12)
        got = Rotation.from_quat([pose.orientation.x, pose.orientation.y, pose.orientation.z,
                                  pose.orientation.w])
        assert (got.inv() * parent_rotation).magnitude() < 1e-9
        assert msg.grasp_pose.header.frame_id == 'world'
        assert msg.id == f'obj-{grasp.surface_id}-{grasp.candidate_index}'
        assert msg.grasp_quality == grasp.quality
        # The force to close with is each grasp's own recommended force.
        assert msg.max_contact_force == pytest.approx(grasp.recommended_grip_force)
        assert list(msg.allowed_touch_objects) == ['obj']
        approach = msg.pre_grasp_approach
        assert approach.direction.header.frame_id == end_effector.parent_link
        vector = [approach.direction.vector.x, approach.direction.vector.y,
                  approach.direction.vector.z]
        # The approach direction in the parent frame, turned into the world, is the gripper z.
        np.testing.assert_allclose(parent_rotation.apply(vector), gripper_in_world.apply(
            [0.0, 0.0, 1.0]), atol=1e-12)
        assert approach.desired_distance == pytest.approx(0.1)
        assert 0.0 < approach.min_distance <= approach.desired_distance
        assert msg.post_grasp_retreat.direction.vector.z == 1.0
        closed = np.array(msg.grasp_posture.points[0].positions)
        opened = np.array(msg.pre_grasp_posture.points[0].positions)
        assert list(msg.grasp_posture.joint_names) == list(end_effector.finger_joints)
        np.testing.assert_allclose(end_effector.widths(closed), [grasp.opening_width])
        np.testing.assert_allclose(end_effector.widths(opened),
                                   [grasp.opening_width + 2 * gripper.pregrasp_clearance])
        assert list(msg.grasp_posture.points[0].effort) == pytest.approx(
            [grasp.recommended_grip_force] * len(closed))


@needs_moveit
def test_a_grasp_without_a_recommended_force_closes_with_the_grip_force():
    from msg_adapters.moveit import grasp_msgs
    from std_msgs.msg import Header
    rng = np.random.default_rng(5)
    gripper, end_effector = load_gripper('robotiq_2f85'), load_end_effector('robotiq_2f85')
    grasps = [_fake_grasp(rng, 1), _fake_grasp(rng, 2)]
    grasps[1].recommended_grip_force = float('nan')
    first, second = grasp_msgs(_fake_outcome(gripper, np.zeros(3), np.eye(3), grasps),
                               Header(frame_id='world'), end_effector, 'obj',
                               retreat=(0.0, 0.0, 1.0))
    assert first.max_contact_force == pytest.approx(5.5)
    assert second.max_contact_force == pytest.approx(gripper.grip_force)
    effort = list(second.grasp_posture.points[0].effort)
    assert effort and effort == pytest.approx([gripper.grip_force] * len(effort))


@needs_moveit
def test_primitive_meshes_are_centred_as_the_message_defines():
    from msg_adapters.moveit import primitive_mesh
    from msg_adapters.moveit import UnsupportedShape
    from shape_msgs.msg import SolidPrimitive
    for kind, dims, extent in ((SolidPrimitive.BOX, [0.04, 0.06, 0.1], [0.04, 0.06, 0.1]),
                               (SolidPrimitive.SPHERE, [0.03], [0.06] * 3),
                               (SolidPrimitive.CYLINDER, [0.1, 0.02], [0.04, 0.04, 0.1]),
                               (SolidPrimitive.CONE, [0.1, 0.02], [0.04, 0.04, 0.1])):
        vertices, faces = primitive_mesh(SolidPrimitive(type=kind, dimensions=dims))
        lower, upper = vertices.min(axis=0), vertices.max(axis=0)
        np.testing.assert_allclose(upper - lower, extent, atol=2e-3)
        np.testing.assert_allclose((upper + lower) / 2, 0.0, atol=1e-9)
    with pytest.raises(UnsupportedShape, match='not supported'):
        primitive_mesh(SolidPrimitive(type=SolidPrimitive.PRISM, dimensions=[0.1]))
    with pytest.raises(ParameterError, match='dimensions'):
        primitive_mesh(SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.1, -1.0, 0.1]))


# ---- the servers, in process ----

@pytest.fixture
def ros():
    """Yield (node, client node, executor) on a private context, spun in a thread."""
    if not _interfaces_importable():
        pytest.skip(_why_not_installed())
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from quadgrasp_ros.grasp_planner import GraspPlannerNode
    context = Context()
    rclpy.init(context=context)
    node = GraspPlannerNode(context=context, parameter_overrides=[
        rclpy.parameter.Parameter('publish_markers', value=False),
        rclpy.parameter.Parameter('max_mesh_faces', value=400000)])
    client = rclpy.create_node('moveit_test_client', context=context)
    executor = MultiThreadedExecutor(num_threads=8, context=context)
    executor.add_node(node)
    executor.add_node(client)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node, client
    node.destroy_node()
    client.destroy_node()
    executor.shutdown(timeout_sec=2.0)
    rclpy.shutdown(context=context)


def _wait(future, seconds):
    deadline = time.monotonic() + seconds
    while not future.done():
        assert time.monotonic() < deadline, 'timed out waiting for the future'
        time.sleep(0.01)
    return future.result()


def _object(vertices=None, faces=None, primitives=(), frame='world', name='can',
            position=(0.3, -0.1, 0.02), quaternion=(0.0, 0.0, 0.3826834, 0.9238795)):
    from grasping_msgs.msg import Object
    from msg_adapters.meshes import mesh_msg
    from msg_adapters.poses import pose_msg
    obj = Object(name=name)
    obj.header.frame_id = frame
    if vertices is not None:
        obj.meshes = [mesh_msg(vertices, faces)]
        obj.mesh_poses = [pose_msg(position, quaternion)]
    for primitive in primitives:
        obj.primitives.append(primitive)
        obj.primitive_poses.append(pose_msg(position, quaternion))
    return obj


def _send(client, obj, feedback):
    from grasping_msgs.action import GraspPlanning
    from rclpy.action import ActionClient
    action = ActionClient(client, GraspPlanning, 'grasp_planning')
    assert action.wait_for_server(timeout_sec=10.0)
    goal = GraspPlanning.Goal(object=obj)
    handle = _wait(action.send_goal_async(
        goal, feedback_callback=lambda msg: feedback.append((time.monotonic(), msg))), 10.0)
    assert handle.accepted
    return action, handle


def test_action_grasps_are_ranked_and_equal_plan_grasps(ros):
    from msg_adapters.services import plan_request
    from msg_adapters.responses import response_arrays
    from quadgrasp_interfaces.srv import PlanGrasps
    node, client = ros
    vertices, faces = shapes.can()
    position, quaternion = (0.3, -0.1, 0.02), (0.0, 0.0, 0.3826834, 0.9238795)
    feedback = []
    _, handle = _send(client, _object(vertices, faces, position=position,
                                      quaternion=quaternion), feedback)
    response = _wait(handle.get_result_async(), 60.0)
    result_time = time.monotonic()
    grasps = response.result.grasps
    assert response.status == 4  # GoalStatus.STATUS_SUCCEEDED
    assert len(grasps) > 0
    assert feedback and feedback[0][0] <= result_time
    assert [g.id for g in feedback[-1][1].feedback.grasps] == [g.id for g in grasps]
    qualities = [g.grasp_quality for g in grasps]
    # Ranked best first (ties within the ranking's 1e-9 quantum of the best are broken by
    # epsilon and ids).
    assert all(a >= b - 1e-9 * qualities[0] for a, b in zip(qualities, qualities[1:]))
    assert len({g.id for g in grasps}) == len(grasps)

    service = client.create_client(PlanGrasps, 'plan_grasps')
    assert service.wait_for_service(timeout_sec=10.0)
    reference = _wait(service.call_async(plan_request(
        vertices, faces, frame_id='world', mesh_position=position,
        mesh_quaternion=quaternion)), 60.0)
    expected = response_arrays(reference)
    assert len(expected['positions']) == len(grasps)
    end_effector = node.settings.end_effector
    tcp = Rotation.from_quat(end_effector.tcp_quaternion)
    for i, grasp in enumerate(grasps):
        pose = grasp.grasp_pose.pose
        parent = Rotation.from_quat([pose.orientation.x, pose.orientation.y,
                                     pose.orientation.z, pose.orientation.w])
        origin = np.array([pose.position.x, pose.position.y, pose.position.z])
        # The parent link pose composed with the TCP transform is the PlanGrasps pose.
        np.testing.assert_allclose(origin + parent.apply(end_effector.tcp_translation),
                                   expected['positions'][i], atol=1e-9)
        gripper = parent * tcp
        reference_rotation = Rotation.from_quat(expected['quaternions'][i])
        assert (gripper.inv() * reference_rotation).magnitude() < 1e-7
        assert grasp.grasp_quality == pytest.approx(expected['qualities'][i])
        width = end_effector.widths(grasp.grasp_posture.points[0].positions)
        np.testing.assert_allclose(width, [expected['opening_widths'][i]], atol=1e-12)
        assert grasp.grasp_pose.header.frame_id == 'world'
    # The same mesh at the same pose: the PlanGrasps call reused the action's decomposition.
    assert reference.cache_hit


def _box_goal(client, name):
    """Send a goal of a 0.05 x 0.06 x 0.1 m box primitive; return (result, feedback list)."""
    from shape_msgs.msg import SolidPrimitive
    box = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.05, 0.06, 0.1])
    feedback = []
    _, handle = _send(client, _object(primitives=[box], name=name), feedback)
    return _wait(handle.get_result_async(), 60.0), feedback


def test_a_box_primitive_goal_gets_grasps(ros):
    _, client = ros
    response, feedback = _box_goal(client, 'box')
    assert response.status == 4
    assert response.result.grasps and feedback
    assert response.result.grasps[0].id.startswith('box-')


def _bumpy_spheres(count):
    """Return ``count`` wavy 81920-face spheres side by side (a long decomposition)."""
    blocks, faces, offset = [], [], 0
    for i in range(count):
        v, f = shapes.sphere(0.04, subdivisions=6)
        d = v / np.linalg.norm(v, axis=1, keepdims=True)
        r = 0.04 * (1 + 0.2 * np.sin(25 * d[:, 0]) * np.sin(25 * d[:, 1] + i) * np.sin(
            25 * d[:, 2]))
        blocks.append(d * r[:, None] + [0.1 * i, 0.0, 0.0])
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(blocks), np.concatenate(faces)


def _planners_idle(node):
    core = node._service_core
    return (core._planners.idle == core._planners.count
            and core._quick.idle == core._quick.count)


def test_a_cancelled_goal_stops_its_candidate_evaluation(ros):
    from rclpy.parameter import Parameter
    node, client = ros
    core = node._service_core
    vertices, faces = _bumpy_spheres(1)
    obj = _object(vertices * 0.5, faces, name='bumpy')
    _, handle = _send(client, obj, [])
    assert _wait(handle.get_result_async(), 60.0).status == 4  # decomposition now cached
    plans = len(core._caches.plans)
    # New candidate parameters: the next goal evaluates the candidates again (0.3-1 s).
    assert node.set_parameters([Parameter('friction_edges', value=12)])[0].successful
    _, handle = _send(client, obj, [])
    deadline = time.monotonic() + 5.0
    while _planners_idle(node):  # wait until its evaluation runs on a planning thread
        assert time.monotonic() < deadline, 'the evaluation never started'
        time.sleep(0.002)
    time.sleep(0.03)
    start = time.monotonic()
    _wait(handle.cancel_goal_async(), 10.0)
    response = _wait(handle.get_result_async(), 10.0)
    assert response.status == 5 and not response.result.grasps  # GoalStatus.STATUS_CANCELED
    while not _planners_idle(node):
        assert time.monotonic() - start < 0.25, 'the cancelled evaluation kept its thread'
        time.sleep(0.002)
    # The evaluation stopped (a finished one would be cached as a plan).
    assert len(core._caches.plans) == plans


def test_a_cancelled_goal_stops_early(ros):
    node, client = ros
    vertices, faces = _bumpy_spheres(4)
    feedback = []
    _, handle = _send(client, _object(vertices, faces, name='big'), feedback)
    time.sleep(0.5)
    start = time.monotonic()
    _wait(handle.cancel_goal_async(), 10.0)
    response = _wait(handle.get_result_async(), 10.0)
    assert time.monotonic() - start < 2.0
    assert response.status == 5  # GoalStatus.STATUS_CANCELED
    assert not response.result.grasps and not feedback


def test_feedback_comes_before_and_after_the_selection(ros):
    node, client = ros
    response, feedback = _box_goal(client, 'fb')
    assert response.status == 4 and len(feedback) == 2
    final = [g.id for g in response.result.grasps]
    assert [g.id for g in feedback[-1][1].feedback.grasps] == final
    # The first: the evaluated candidates before the selection (as many as max_grasps).
    assert 0 < len(feedback[0][1].feedback.grasps) <= node.settings.plan_params.max_grasps


# ---- obstacles ----

def test_obstacles_are_validated_hashable_and_reject_grasps():
    from quadgrasp_core.grasping.candidates import evaluate
    from quadgrasp_core.grasping.selection import ranking
    from quadgrasp_core.grasping.params import PlanParams
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.scene import Obstacle, Scene
    vertices, faces = shapes.box((0.05, 0.06, 0.1))
    wall = shapes.box((0.04, 0.3, 0.3))
    wall = (wall[0] + [0.05, 0.0, -0.05], wall[1])  # 5 mm beside the +x face
    graspable = GraspableObject.from_mesh(vertices, faces)
    scene = Scene.of(graspable, obstacles=[wall])
    assert isinstance(scene.obstacles[0], Obstacle)
    assert hash(scene) == hash(Scene.of(graspable, obstacles=(Obstacle(*wall),)))
    for bad in ([(np.full((3, 3), np.nan), [[0, 1, 2]])], [(np.eye(3), [[0, 1, 5]])],
                [(np.eye(3)[:, :2], [[0, 1, 2]])], [np.eye(3)]):
        with pytest.raises(ParameterError, match='obstacle'):
            Scene.of(graspable, obstacles=bad)
    gripper = load_gripper('franka_hand')
    evaluated = evaluate.evaluate_candidates(Scene.of(graspable), gripper)
    many = PlanParams(max_grasps=1000)
    free = ranking.select_grasps(evaluated, gripper, many)
    blocked = ranking.select_grasps(evaluated, gripper, many, scene=scene)
    assert blocked.counts['rejected_obstacle'] > 0 and free.counts['rejected_obstacle'] == 0
    assert 0 < len(blocked.grasps) < len(free.grasps)
    assert all(g.rotation[0, 2] > -0.5 for g in blocked.grasps)  # none comes from +x
    far = ranking.select_grasps(evaluated, gripper, many, scene=Scene.of(
        graspable, obstacles=[(wall[0] + [1.0, 0.0, 0.0], wall[1])]))
    assert [g.candidate_index for g in far.grasps] == [g.candidate_index for g in free.grasps]


def _gripper_points(gripper, width, standoff):
    """Return points (k, 3) filling the fingers and palm on the approach (gripper frame)."""
    grid = np.linspace(0.0, 1.0, 5)
    points = []
    for lo, hi in (((-gripper.finger_width / 2, width / 2, gripper.palm_z),
                    (gripper.finger_width / 2, width / 2 + gripper.finger_thickness,
                     gripper.fingertip_z)),
                   ((-gripper.palm_depth / 2, -gripper.palm_width / 2,
                     gripper.palm_z - gripper.palm_thickness),
                    (gripper.palm_depth / 2, gripper.palm_width / 2, gripper.palm_z))):
        lo, hi = np.array(lo), np.array(hi)
        cube = np.stack(np.meshgrid(grid, grid, grid), -1).reshape(-1, 3)
        box = lo + cube * (hi - lo)
        points += [box, box * [1.0, -1.0, 1.0]]
    points = np.concatenate(points)
    # Along the approach: the same points moved back up to the standoff.
    return np.concatenate([points - [0.0, 0.0, s] for s in np.linspace(0.0, standoff, 11)])


def test_service_movable_obstacles_keep_the_gripper_off_them(ros):
    from moveit_msgs.msg import CollisionObject
    from moveit_msgs.msg import MoveItErrorCodes
    from moveit_msgs.srv import GraspPlanning
    from msg_adapters.poses import pose_msg
    from shape_msgs.msg import SolidPrimitive
    import re
    node, client = ros
    service = client.create_client(GraspPlanning, 'plan_moveit_grasps')
    assert service.wait_for_service(timeout_sec=10.0)
    # The target turned 90 degrees about z: its 0.06 m side along world x, 0.3 <= x <= 0.33.
    target = CollisionObject(id='box', primitives=[
        SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.05, 0.06, 0.1])])
    target.header.frame_id = 'table'
    target.pose = pose_msg((0.3, 0.1, 0.05), (0.0, 0.0, 0.7071068, 0.7071068))
    wall_size = np.array([0.04, 0.3, 0.3])
    wall_centre = np.array([0.3 + 0.03 + 0.005 + 0.02, 0.1, 0.1])  # 5 mm beside, on +x

    def wall(centre):
        obstacle = CollisionObject(id='wall', primitives=[
            SolidPrimitive(type=SolidPrimitive.BOX, dimensions=wall_size.tolist())])
        obstacle.header.frame_id = 'table'
        obstacle.pose = pose_msg(centre, (0.0, 0.0, 0.0, 1.0))
        return obstacle

    def call(obstacles):
        answer = _wait(service.call_async(GraspPlanning.Request(
            target=target, movable_obstacles=obstacles)), 60.0)
        assert answer.error_code.val == MoveItErrorCodes.SUCCESS, answer.error_code.message
        return answer

    free = call([])
    near = call([wall(wall_centre)])
    far = call([wall(wall_centre + [1.0, 0.0, 0.0])])
    rejected = int(re.search(r'(\d+) candidates rejected', near.error_code.message).group(1))
    assert rejected > 0
    # Both lists are full (max_grasps): the wall replaces the grasps it blocks by others.
    assert 0 < len(near.grasps) <= len(free.grasps)
    assert [g.id for g in near.grasps] != [g.id for g in free.grasps]
    assert [g.id for g in far.grasps] == [g.id for g in free.grasps]
    end_effector = node.settings.end_effector
    gripper = node.settings.gripper
    tcp = Rotation.from_quat(end_effector.tcp_quaternion)
    lower, upper = wall_centre - wall_size / 2, wall_centre + wall_size / 2
    for grasp in near.grasps:
        pose = grasp.grasp_pose.pose
        parent = Rotation.from_quat([pose.orientation.x, pose.orientation.y,
                                     pose.orientation.z, pose.orientation.w])
        origin = np.array([pose.position.x, pose.position.y, pose.position.z])
        rotation = parent * tcp
        position = origin + parent.apply(end_effector.tcp_translation)
        assert rotation.apply([0.0, 0.0, 1.0])[0] > -0.5  # not approaching from the wall
        width = float(end_effector.widths(grasp.grasp_posture.points[0].positions)[0])
        points = position + rotation.apply(_gripper_points(
            gripper, width, grasp.pre_grasp_approach.desired_distance))
        inside = np.all((points > lower) & (points < upper), axis=1)
        assert not inside.any(), f'{grasp.id}: {inside.sum()} gripper points in the wall'


def test_service_error_codes_and_the_node_keeps_serving(ros):
    from moveit_msgs.msg import CollisionObject
    from moveit_msgs.msg import MoveItErrorCodes
    from moveit_msgs.srv import GraspPlanning
    from shape_msgs.msg import SolidPrimitive
    _, client = ros
    service = client.create_client(GraspPlanning, 'plan_moveit_grasps')
    assert service.wait_for_service(timeout_sec=10.0)

    def call(target):
        return _wait(service.call_async(GraspPlanning.Request(target=target)), 60.0)

    empty = call(CollisionObject(id='nothing'))
    assert empty.error_code.val == MoveItErrorCodes.FAILURE
    assert 'no meshes and no primitives' in empty.error_code.message and not empty.grasps
    prism = CollisionObject(id='prism', primitives=[SolidPrimitive(type=SolidPrimitive.PRISM,
                                                                   dimensions=[0.1])])
    assert call(prism).error_code.val == MoveItErrorCodes.UNRECOGNIZED_GOAL_TYPE
    box = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.05, 0.06, 0.1])
    bad_pose = CollisionObject(id='nan', primitives=[box])
    bad_pose.pose.position.x = float('nan')
    nan = call(bad_pose)
    assert nan.error_code.val == MoveItErrorCodes.FAILURE and 'NaN' in nan.error_code.message
    good = CollisionObject(id='box', primitives=[box])
    good.header.frame_id = 'table'
    good.pose.position.z = 0.05
    answer = call(good)
    assert answer.error_code.val == MoveItErrorCodes.SUCCESS and answer.grasps
    assert answer.grasps[0].grasp_pose.header.frame_id == 'table'
    assert answer.error_code.source == 'quadgrasp'


def test_end_effector_parameters_reach_the_grasps(ros):
    from moveit_msgs.msg import CollisionObject
    from moveit_msgs.srv import GraspPlanning
    from rclpy.parameter import Parameter
    from shape_msgs.msg import SolidPrimitive
    node, client = ros
    result = node.set_parameters_atomically([
        Parameter('end_effector.parent_link', value='tool0'),
        Parameter('end_effector.tcp_to_parent', value=[0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]),
        Parameter('end_effector.finger_joints', value='a, b'),
        Parameter('end_effector.joint_map', value=[0.0, 0.5, 0.0, -0.5])])
    assert result.successful, result.reason
    bad = node.set_parameters([Parameter('end_effector.tcp_to_parent', value=[1.0] * 7)])[0]
    assert not bad.successful and 'unit quaternion' in bad.reason
    service = client.create_client(GraspPlanning, 'plan_moveit_grasps')
    assert service.wait_for_service(timeout_sec=10.0)
    box = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.05, 0.06, 0.1])
    answer = _wait(service.call_async(GraspPlanning.Request(
        target=CollisionObject(id='box', primitives=[box]))), 60.0)
    grasp = answer.grasps[0]
    assert grasp.pre_grasp_approach.direction.header.frame_id == 'tool0'
    assert list(grasp.grasp_posture.joint_names) == ['a', 'b']
    a, b = grasp.grasp_posture.points[0].positions
    assert a == pytest.approx(-b) and a > 0.0


def test_an_object_given_by_its_point_cluster_gets_grasps_on_its_surface(ros):
    # simple_grasping's convention: no shapes, the object's points and its support surface.
    from cloud_scenes import sphere_points, VIEWPOINT
    from msg_adapters.clouds import cloud2_from_points
    from rclpy.parameter import Parameter
    node, client = ros
    rng = np.random.default_rng(7)
    centre, radius = np.array([0.0, 0.0, 0.035]), 0.035
    obj = _object(name='ball')
    points = sphere_points(rng, centre, radius)
    obj.point_cluster = cloud2_from_points(points[points[:, 2] > 0.004], 'world')
    obj.surface.coef = [0.0, 0.0, 1.0, 0.0]
    assert node.set_parameters([Parameter('moveit.cluster_viewpoint',
                                          value=VIEWPOINT.tolist())])[0].successful
    feedback = []
    _, handle = _send(client, obj, feedback)
    response = _wait(handle.get_result_async(), 60.0)
    assert response.status == 4, 'the point cluster goal did not succeed'
    grasps = response.result.grasps
    assert grasps
    end_effector = node.settings.end_effector
    for grasp in grasps:
        pose = grasp.grasp_pose.pose
        parent = Rotation.from_quat([pose.orientation.x, pose.orientation.y,
                                     pose.orientation.z, pose.orientation.w])
        tcp = np.array([pose.position.x, pose.position.y, pose.position.z]) + parent.apply(
            end_effector.tcp_translation)
        # The gripper centre lies inside the ball (closing across it), not beside it.
        assert np.linalg.norm(tcp - centre) < radius
    # An empty cluster is refused, and the goal aborted.
    empty = _object(name='nothing')
    empty.point_cluster = cloud2_from_points(np.full((4, 3), np.nan), 'world')
    _, handle = _send(client, empty, [])
    assert _wait(handle.get_result_async(), 30.0).status == 6  # GoalStatus.STATUS_ABORTED
