"""Tests of msg_adapters.clouds (PointCloud2 <-> arrays) and the cloud part of PlanGrasps."""

import struct

from geometry_msgs.msg import Pose
from msg_adapters.clouds import cloud2_from_points
from msg_adapters.clouds import points_from_cloud2
from msg_adapters.responses import fill_object_ids
from msg_adapters.responses import fill_response
from msg_adapters.responses import response_arrays
from msg_adapters.services import plan_request
from msg_adapters.services import request_cloud
import numpy as np
import pytest
from quadgrasp_core.clouds.planning import ALL_OBJECTS
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.errors import CloudError
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_core.serving.requests import PlanOutcome
from quadgrasp_interfaces.srv import PlanGrasps
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from shape_msgs.msg import Mesh
from std_msgs.msg import Header

F32, F64 = PointField.FLOAT32, PointField.FLOAT64


def _field(name, offset, datatype=F32, count=1):
    return PointField(name=name, offset=offset, datatype=datatype, count=count)


def _packed_cloud(rows, fields, point_step, pack, row_padding=0, big_endian=False):
    """Return a PointCloud2 whose data is ``pack(*point)`` per point, rows padded by bytes."""
    data = b''.join(b''.join(pack(*point) for point in row) + b'\xee' * row_padding
                    for row in rows)
    msg = PointCloud2()
    msg.header.frame_id = 'camera'
    msg.height, msg.width = len(rows), len(rows[0])
    msg.fields = fields
    msg.point_step = point_step
    msg.row_step = point_step * len(rows[0]) + row_padding
    msg.is_bigendian = big_endian
    msg.data = data
    return msg


def _xyz_cloud(n=4, big_endian=False):
    # Points whose coordinates are exact in float32.
    rows = [[(0.25 * i, -0.5 * i, 1.0 + 0.125 * i) for i in range(n)]]
    order = '>' if big_endian else '<'
    return rows, _packed_cloud(rows, [_field('x', 0), _field('y', 4), _field('z', 8)], 12,
                               struct.Struct(order + 'fff').pack, big_endian=big_endian)


# ---- reading and building ----

def test_round_trip_unorganised():
    rng = np.random.default_rng(21)
    points = rng.normal(scale=0.5, size=(50, 3))
    msg = cloud2_from_points(points, 'camera')
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 50, 12, 600)
    assert len(msg.data) == 600 and not msg.is_bigendian and msg.is_dense
    assert msg.header.frame_id == 'camera'
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ('x', 0, F32, 1), ('y', 4, F32, 1), ('z', 8, F32, 1)]
    # The bytes of point 7 are its three float32 values, little endian.
    assert struct.unpack_from('<fff', bytes(msg.data), 7 * 12) == tuple(
        float(np.float32(v)) for v in points[7])
    got = points_from_cloud2(msg)
    assert got.shape == (50, 3) and got.dtype == np.float64
    np.testing.assert_array_equal(got, points.astype(np.float32).astype(np.float64))


def test_round_trip_organised_keeps_nan_pixels():
    points = np.arange(4 * 5 * 3, dtype=np.float64).reshape(4, 5, 3) * 0.01
    points[1, 2] = np.nan
    points[3, 0, 2] = np.nan  # one coordinate missing: the whole point is no return
    msg = cloud2_from_points(points, 'camera')
    assert (msg.height, msg.width, msg.row_step) == (4, 5, 60) and not msg.is_dense
    got = points_from_cloud2(msg)
    assert got.shape == (4, 5, 3)
    nan = np.zeros((4, 5), dtype=bool)
    nan[1, 2] = nan[3, 0] = True
    np.testing.assert_array_equal(np.isnan(got).any(axis=-1), nan)
    assert np.isnan(got[nan]).all()
    np.testing.assert_allclose(got[~nan], points[~nan], rtol=1e-7)


def test_extra_fields_and_padding():
    # PCL's PointXYZRGB-like layout with intensity: x y z, 4 pad bytes, rgb, intensity, 8 pad
    # bytes (point_step 32), fields listed out of order, 8 bytes of padding after each row.
    pack = struct.Struct('<fff4xfI8x').pack
    rows = [[(0.1 * c + r, -0.2 * c, 0.5 + r, 7.5, 0xff00ff) for c in range(3)]
            for r in range(2)]
    fields = [_field('rgb', 16), _field('intensity', 20, PointField.UINT32), _field('z', 8),
              _field('x', 0), _field('y', 4)]
    msg = _packed_cloud(rows, fields, 32, pack, row_padding=8)
    got = points_from_cloud2(msg)
    assert got.shape == (2, 3, 3)
    expected = np.array([[point[:3] for point in row] for row in rows], dtype=np.float32)
    np.testing.assert_array_equal(got, expected.astype(np.float64))


def test_float64_and_mixed_fields():
    rows = [[(0.1, 0.2, 0.3), (1e-9, -2.5, 1.0 / 3.0)]]
    msg = _packed_cloud(rows, [_field('x', 0, F64), _field('y', 8, F64), _field('z', 16, F64)],
                        24, struct.Struct('<ddd').pack)
    np.testing.assert_array_equal(points_from_cloud2(msg), np.array(rows[0]))  # exact
    mixed = _packed_cloud(rows, [_field('x', 0, F64), _field('y', 8), _field('z', 12, F64)],
                          20, struct.Struct('<dfd').pack)
    got = points_from_cloud2(mixed)
    np.testing.assert_array_equal(got[:, [0, 2]], np.array(rows[0])[:, [0, 2]])
    np.testing.assert_array_equal(got[:, 1], np.float32([0.2, -2.5]))


def test_big_endian_reads_equal_to_little_endian():
    rows, little = _xyz_cloud(6)
    _, big = _xyz_cloud(6, big_endian=True)
    assert bytes(big.data) != bytes(little.data)
    np.testing.assert_array_equal(points_from_cloud2(big), np.array(rows[0]))
    np.testing.assert_array_equal(points_from_cloud2(big), points_from_cloud2(little))
    rows64 = [[(0.1, -0.7, 2.0)]]
    big64 = _packed_cloud(rows64, [_field('x', 0, F64), _field('y', 8, F64),
                                   _field('z', 16, F64)], 24, struct.Struct('>ddd').pack,
                          big_endian=True)
    np.testing.assert_array_equal(points_from_cloud2(big64), np.array(rows64[0]))


def test_non_finite_points_come_through_as_nan():
    inf, nan = float('inf'), float('nan')
    rows = [[(0.0, 0.0, 1.0), (inf, 0.0, 1.0), (0.0, -inf, 1.0), (0.0, 0.0, nan),
             (2.0, 3.0, 4.0)]]
    msg = _packed_cloud(rows, [_field('x', 0), _field('y', 4), _field('z', 8)], 12,
                        struct.Struct('<fff').pack)
    got = points_from_cloud2(msg)
    np.testing.assert_array_equal(np.isnan(got).all(axis=1), [False, True, True, True, False])
    assert not np.isinf(got).any()
    np.testing.assert_array_equal(got[[0, 4]], [[0.0, 0.0, 1.0], [2.0, 3.0, 4.0]])


def test_organised_cloud_reaches_the_core_with_its_pixels():
    points = np.full((3, 4, 3), 0.5)
    points[0, 1] = np.nan
    points[2, 3, 0] = np.inf
    cloud = PointCloud.from_array(points_from_cloud2(cloud2_from_points(points, 'camera')))
    assert cloud.shape == (3, 4) and cloud.dropped == 2
    np.testing.assert_array_equal(cloud.pixels, [0, 2, 3, 4, 5, 6, 7, 8, 9, 10])


def test_cloud2_from_points_rejects_bad_arrays():
    for bad in (np.zeros((4, 2)), np.zeros(3), np.zeros((2, 2, 4)), [['a', 'b', 'c']]):
        with pytest.raises(CloudError, match='points must'):
            cloud2_from_points(bad, 'camera')


# ---- bad messages: CloudError with the documented words, nothing else ----

def _set(**values):
    def change(msg):
        for name, value in values.items():
            setattr(msg, name, value)
    return change


def _set_field(index, **values):
    def change(msg):
        fields = list(msg.fields)
        for name, value in values.items():
            setattr(fields[index], name, value)
        msg.fields = fields
    return change


def _drop_data_bytes(count):
    def change(msg):
        msg.data = bytes(msg.data)[:len(msg.data) - count]
    return change


BAD_MESSAGES = {
    'no z': (lambda msg: setattr(msg, 'fields', list(msg.fields)[:2]),
             r'no field z .*send x, y and z as FLOAT32 or FLOAT64'),
    'no fields': (_set(fields=[]), r'no field x, y, z \(its fields: none\)'),
    'int16 x': (_set_field(0, datatype=PointField.INT16),
                r"field 'x' is INT16; x, y and z must be FLOAT32 or FLOAT64"),
    'uint8 y': (_set_field(1, datatype=PointField.UINT8), r"field 'y' is UINT8"),
    'unknown datatype': (_set_field(2, datatype=0), r"field 'z' is datatype 0"),
    'count 2': (_set_field(1, count=2), r"field 'y' has count 2; .*count 1"),
    'count 0': (_set_field(2, count=0), r"field 'z' has count 0"),
    'offset overflow': (_set_field(2, offset=10),
                        r"field 'z' .* ends at byte 14, beyond point_step 12"),
    'small point_step': (_set(point_step=8, row_step=32),
                         r"field 'z' .* ends at byte 12, beyond point_step 8"),
    'overlap': (_set_field(1, offset=0), r"fields 'x' and 'y' overlap"),
    'duplicate x': (lambda msg: setattr(msg, 'fields', list(msg.fields) + [_field('x', 0)]),
                    r"two fields named 'x'"),
    'small row_step': (_set(row_step=47),
                       r'row_step 47 is smaller than width 4 x point_step 12 = 48'),
    'short data': (_drop_data_bytes(1),
                   r'data is too short: 47 bytes, row_step 48 x height 1 = 48 expected'),
    'no data': (_set(data=b''), r'data is too short: 0 bytes'),
    'long data': (lambda msg: setattr(msg, 'data', bytes(msg.data) + b'\x00'),
                  r'data is too long: 49 bytes'),
    'long row_step': (_set(row_step=52), r'too short: 48 bytes, row_step 52 x height 1 = 52'),
    'width 0': (_set(width=0), r'the point cloud is empty \(width 0 x height 1\)'),
    'height 0': (_set(height=0), r'the point cloud is empty \(width 4 x height 0\)'),
}


@pytest.mark.parametrize('case', sorted(BAD_MESSAGES))
def test_bad_message_gives_its_error(case):
    change, words = BAD_MESSAGES[case]
    _, msg = _xyz_cloud(4)
    points_from_cloud2(msg)  # valid before the change
    change(msg)
    with pytest.raises(CloudError, match=words) as error:
        points_from_cloud2(msg)
    assert type(error.value) is CloudError


def test_point_cap_names_its_parameter():
    _, msg = _xyz_cloud(11)
    assert points_from_cloud2(msg, max_points=11).shape == (11, 3)
    with pytest.raises(CloudError,
                       match=r'11 points .*more than max_points = 10.*raise max_points'):
        points_from_cloud2(msg, max_points=10)
    with pytest.raises(CloudError, match='more than max_cloud_points = 5'):
        points_from_cloud2(msg, max_points=5, max_points_name='max_cloud_points')
    # Refused by its announced size, before its bytes are looked at.
    msg.width, msg.height = 100_000, 100_000
    with pytest.raises(CloudError, match='10000000000 points'):
        points_from_cloud2(msg)
    for bad in (0, -3, 2.5, 'many', None):
        with pytest.raises(ParameterError, match='max_points'):
            points_from_cloud2(msg, max_points=bad)


def test_not_a_cloud():
    with pytest.raises(CloudError, match='expected a sensor_msgs/PointCloud2, got Mesh'):
        points_from_cloud2(Mesh())


# ---- the cloud part of PlanGrasps ----

def test_request_cloud_reads_points_viewpoint_and_selection():
    points = np.array([[0.0, 0.1, 0.8], [0.05, -0.1, 0.9], [np.nan, 0.0, 1.0]])
    request = plan_request(cloud_points=points, frame_id='camera', viewpoint=(0.0, 0.0, 0.1),
                           object_index=2)
    assert request.cloud.header.frame_id == 'camera' and len(request.mesh.triangles) == 0
    part = request_cloud(request)
    assert part.selection == 2
    np.testing.assert_array_equal(part.viewpoint, [0.0, 0.0, 0.1])
    np.testing.assert_array_equal(np.isnan(part.points).any(axis=1), [False, False, True])
    np.testing.assert_allclose(part.points[:2], points[:2], rtol=1e-7)
    every = request_cloud(plan_request(cloud_points=points, frame_id='camera'))
    assert every.selection == ALL_OBJECTS
    np.testing.assert_array_equal(every.viewpoint, np.zeros(3))
    target = request_cloud(plan_request(cloud_points=points, frame_id='camera',
                                        object_index=1, target_point=(0.1, 0.2, 0.3)))
    np.testing.assert_array_equal(target.selection, [0.1, 0.2, 0.3])  # overrides the index
    organised = request_cloud(plan_request(cloud_points=np.zeros((2, 3, 3)), frame_id='c'))
    assert organised.points.shape == (2, 3, 3)


def test_request_cloud_without_cloud_and_frames():
    assert PlanGrasps.Request().object_index == -1  # the default: every object
    empty = request_cloud(PlanGrasps.Request())
    assert empty.points is None and empty.selection == ALL_OBJECTS
    request = plan_request(cloud_points=np.ones((3, 3)), frame_id='camera')
    request.cloud.header.frame_id = ''  # an empty cloud frame means header.frame_id
    assert request_cloud(request).points.shape == (3, 3)
    request.cloud.header.frame_id = 'base_link'
    with pytest.raises(CloudError, match="cloud's frame 'base_link' is not the request's "
                       "header.frame_id 'camera'"):
        request_cloud(request)


def test_request_cloud_rejects_bad_fields():
    points = np.ones((3, 3))
    with pytest.raises(ParameterError, match='object_index = -2'):
        request_cloud(plan_request(cloud_points=points, object_index=-2))
    with pytest.raises(ParameterError, match='viewpoint'):
        request_cloud(plan_request(cloud_points=points, viewpoint=(0.0, float('nan'), 0.0)))
    with pytest.raises(ParameterError, match='target_point'):
        request_cloud(plan_request(cloud_points=points, target_point=(float('inf'), 0, 0)))
    with pytest.raises(CloudError, match='more than max_cloud_points = 2'):
        request_cloud(plan_request(cloud_points=points), max_points=2,
                      max_points_name='max_cloud_points')
    request = plan_request(cloud_points=points)
    request.cloud.row_step = 1
    with pytest.raises(CloudError, match='row_step 1 is smaller'):
        request_cloud(request)
    request = PlanGrasps.Request()
    request.cloud.data = b'\x00' * 12  # bytes but no points
    with pytest.raises(CloudError, match='empty'):
        request_cloud(request)


def _response_with_grasps(count):
    response = PlanGrasps.Response()
    response.grasps.poses = [Pose() for _ in range(count)]
    return response


def test_fill_object_ids():
    response = fill_object_ids(_response_with_grasps(4), [2, 0, 2, 1], 3)
    assert list(response.object_ids) == [2, 0, 2, 1] and response.objects_found == 3
    np.testing.assert_array_equal(response_arrays(response)['object_ids'], [2, 0, 2, 1])
    assert list(fill_object_ids(_response_with_grasps(0), [], 2).object_ids) == []
    for ids, found, words in (([0, 1], 2, '2 object ids for 4 grasps'),
                              ([0, 1, 2, 3], 3, r'\[0, 1, 2, 3\] must be .* = 3'),
                              ([0, -2, 0, 0], 1, '-2'),
                              ([0, 0, 0, 0], -1, 'objects_found = -1')):
        with pytest.raises(ParameterError, match=words):
            fill_object_ids(_response_with_grasps(4), ids, found)


def test_fill_response_of_a_failed_mesh_request_has_no_object_ids():
    outcome = PlanOutcome(Outcome.NO_MESH, 'no mesh', result=None,
                          translation=np.zeros(3), rotation=np.eye(3))
    response = fill_response(PlanGrasps.Response(), outcome, Header())
    assert list(response.object_ids) == [] and response.objects_found == 0
