"""The node on point clouds: a PointCloud2 in the request, the points topic, bad clouds."""

from cloud_scenes import two_object_scene, VIEWPOINT
from msg_adapters.cloud_markers import NS_OBJECTS
from msg_adapters.clouds import cloud2_from_points
from msg_adapters.responses import response_arrays
from msg_adapters.services import plan_request
import numpy as np
import pytest
from quadgrasp_core.clouds.planning import plan_cloud
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.gripper import DEFAULT_GRIPPER
from quadgrasp_core.gripper import load_gripper
from quadgrasp_interfaces.srv import PlanGrasps
from sensor_msgs.msg import PointCloud2
from test_node import Harness

R = PlanGrasps.Response


@pytest.fixture(scope='module')
def harness():
    h = Harness()
    yield h
    h.close()


@pytest.fixture(scope='module')
def scene():
    points, truth = two_object_scene()
    return points, truth


def _cloud_request(points, **fields):
    request = plan_request(frame_id='table', cloud_points=points, **fields)
    request.viewpoint.x, request.viewpoint.y, request.viewpoint.z = VIEWPOINT.tolist()
    return request


def test_a_cloud_request_returns_grasps_with_object_ids_as_the_core_plans(harness, scene):
    points, _ = scene
    response = harness.call(_cloud_request(points, max_grasps=3))
    assert response.success, response.message
    assert response.result_code == R.RESULT_SUCCESS
    assert response.objects_found == 2
    ids = np.array(response.object_ids)
    assert set(ids.tolist()) == {0, 1} and len(ids) == len(response.grasps.poses)
    # Listed object by object, nearest first; each object's grasps ranked within it.
    assert ids.tolist() == sorted(ids.tolist())
    # The same plan as the core's on the float32 cloud the message carries.
    expected = plan_cloud(PointCloud.from_array(points.astype(np.float32), VIEWPOINT),
                          load_gripper(DEFAULT_GRIPPER), PlanParams(max_grasps=3))
    positions = np.concatenate([[g.position for g in plan.grasps] for plan in expected.plans])
    np.testing.assert_allclose(response_arrays(response)['positions'], positions, atol=1e-9)
    assert response.grasps.header.frame_id == 'table'
    assert harness.spin_until(lambda: any(
        m.ns == NS_OBJECTS for array in harness.markers for m in array.markers))


def test_one_object_by_index_and_by_target_point(harness, scene):
    points, truth = scene
    one = harness.call(_cloud_request(points, object_index=1, max_grasps=2))
    assert one.success and set(one.object_ids) == {1}
    request = _cloud_request(points, max_grasps=2, target_point=truth['sphere'][0])
    near = harness.call(request)
    assert near.success and len(set(near.object_ids)) == 1


def test_bad_clouds_fail_clearly_and_the_node_keeps_answering(harness, scene):
    points, _ = scene
    bad = _cloud_request(points)
    bad.cloud.fields = [f for f in bad.cloud.fields if f.name != 'z']
    response = harness.call(bad)
    assert not response.success and response.result_code == R.RESULT_INVALID_CLOUD
    assert 'z' in response.message
    table_only = _cloud_request(points[np.abs(points[:, 2]) < 0.002])
    response = harness.call(table_only)
    assert response.result_code == R.RESULT_INVALID_CLOUD
    assert 'nothing stands' in response.message
    wrong_frame = _cloud_request(points)
    wrong_frame.cloud.header.frame_id = 'camera'
    assert harness.call(wrong_frame).result_code == R.RESULT_INVALID_CLOUD
    assert harness.call(_cloud_request(points, max_grasps=1)).success


def test_a_request_without_mesh_or_cloud_plans_on_the_points_topic(harness, scene):
    points, _ = scene
    publisher = harness.client_node.create_publisher(PointCloud2, 'points', 1)
    message = cloud2_from_points(points, 'table')
    assert harness.spin_until(lambda: publisher.get_subscription_count() > 0)
    publisher.publish(message)
    harness.spin_until(lambda: harness.node._topic_cloud is not None, timeout=10.0)
    request = plan_request(frame_id='table', max_grasps=2)
    request.viewpoint.x, request.viewpoint.y, request.viewpoint.z = VIEWPOINT.tolist()
    response = harness.call(request)
    assert response.success, response.message
    assert response.objects_found == 2
