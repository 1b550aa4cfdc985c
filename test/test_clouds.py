"""Point clouds: files, the cloud type, segmentation, completion and planning per object."""

import math

from cloud_scenes import box_points, cylinder_points, sphere_points, table_points
from cloud_scenes import two_object_scene, VIEWPOINT
import numpy as np
import pytest
from quadgrasp_core.clouds import files
from quadgrasp_core.clouds.completion import complete
from quadgrasp_core.clouds.planning import plan_cloud, select_objects
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.clouds.segmentation import segment_cloud, SegmentationParams
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import CloudError, ParameterError
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.scene import SupportPlane
import trimesh

TABLE = SupportPlane.from_coefficients((0.0, 0.0, 1.0, 0.0))


# ---- the cloud type ----

def test_cloud_drops_non_finite_points_and_keeps_their_pixels():
    array = np.arange(2 * 3 * 3, dtype=np.float64).reshape(2, 3, 3) * 0.01
    array[0, 1, 2] = np.nan
    array[1, 2, 0] = np.inf
    cloud = PointCloud.from_array(array)
    assert cloud.organised and cloud.shape == (2, 3)
    assert cloud.dropped == 2 and len(cloud) == 4
    assert cloud.pixels.tolist() == [0, 2, 3, 4]
    assert np.array_equal(cloud.points[1], array[0, 2])


@pytest.mark.parametrize('array, message', [
    (np.zeros((0, 3)), 'empty'),
    (np.full((5, 3), np.nan), 'no finite point'),
    (np.zeros((5, 2)), 'shape'),
    (np.array([['a', 'b', 'c']]), 'numbers'),
    (np.full((2, 3), 1e40), 'metres'),
])
def test_bad_cloud_arrays_are_refused_with_the_reason(array, message):
    with pytest.raises(CloudError, match=message):
        PointCloud.from_array(array)


def test_cloud_above_the_point_cap_is_refused_naming_the_parameter():
    with pytest.raises(CloudError, match='max_points'):
        PointCloud.from_array(np.zeros((11, 3)), max_points=10)


@pytest.mark.parametrize('viewpoint', [(0.0, 0.0), (np.nan, 0.0, 0.0), 'here'])
def test_bad_viewpoint_is_refused(viewpoint):
    with pytest.raises(CloudError, match='viewpoint'):
        PointCloud.from_array(np.zeros((4, 3)), viewpoint)


# ---- files ----

@pytest.mark.parametrize('binary', [True, False])
def test_pcd_round_trip_keeps_points_nan_and_organisation(tmp_path, binary):
    rng = np.random.default_rng(3)
    array = rng.uniform(-1.0, 1.0, (4, 5, 3)).astype(np.float32)
    array[2, 3] = np.nan
    path = tmp_path / 'cloud.pcd'
    files.write_pcd(path, array, binary=binary)
    cloud = files.read_cloud(path)
    assert cloud.shape == (4, 5) and cloud.dropped == 1
    expected = array.reshape(-1, 3)[~np.isnan(array.reshape(-1, 3)).any(axis=1)]
    assert np.allclose(cloud.points, expected, atol=1e-6)


def test_pcd_with_extra_fields_reads_x_y_z(tmp_path):
    path = tmp_path / 'rgb.pcd'
    path.write_text('VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n'
                    'WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n'
                    '0.1 0.2 0.3 4.2e6\n-0.5 0.25 1.5 1.0\n')
    cloud = files.read_cloud(path)
    assert np.allclose(cloud.points, [[0.1, 0.2, 0.3], [-0.5, 0.25, 1.5]])


def test_pcd_without_xyz_fields_is_refused(tmp_path):
    path = tmp_path / 'bad.pcd'
    path.write_text('VERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n'
                    'WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n')
    with pytest.raises(CloudError, match='x, y and z'):
        files.read_cloud(path)


def test_npy_and_ply_clouds_read_and_a_ply_mesh_is_not_a_cloud(tmp_path):
    points = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.2], [0.1, 0.1, 1.1]])
    files.write_npy(tmp_path / 'c.npy', points)
    assert np.allclose(files.read_cloud(tmp_path / 'c.npy').points, points, atol=1e-7)
    trimesh.PointCloud(points).export(tmp_path / 'c.ply')
    assert files.is_cloud_file(tmp_path / 'c.ply')
    assert np.allclose(files.read_cloud(tmp_path / 'c.ply').points, points, atol=1e-7)
    trimesh.creation.box().export(tmp_path / 'm.ply')
    assert not files.is_cloud_file(tmp_path / 'm.ply')
    with pytest.raises(CloudError, match='faces'):
        files.read_cloud(tmp_path / 'm.ply')
    with pytest.raises(CloudError, match='no such'):
        files.read_cloud(tmp_path / 'missing.npy')


# ---- segmentation ----

def test_segmentation_finds_the_table_and_two_objects_nearest_first():
    points, truth = two_object_scene()
    segmented = segment_cloud(PointCloud.from_array(points, VIEWPOINT))
    a, b, c, d = segmented.support.coefficients
    # The table is z = 0 with normal +z (towards the viewpoint at z = 0.5).
    assert np.allclose([a, b, c], [0.0, 0.0, 1.0], atol=2e-3) and abs(d) < 1e-3
    assert len(segmented.objects) == 2
    distances = [np.linalg.norm(o.centroid - VIEWPOINT) for o in segmented.objects]
    assert distances == sorted(distances)
    sphere_centre, radius = truth['sphere']
    box_centre, size = truth['box']
    for item in segmented.objects:
        near_sphere = np.abs(np.linalg.norm(item.points - sphere_centre, axis=1) - radius)
        inside_box = np.all(np.abs(item.points - box_centre) <= size / 2 + 0.003, axis=1)
        # Each object is all sphere or all box: none split, none merged.
        assert np.all(near_sphere < 0.004) or np.all(inside_box)
        assert np.all(np.einsum('ij,ij->i', item.normals, VIEWPOINT - item.points) >= 0.0)


def test_segmentation_is_deterministic():
    points, _ = two_object_scene(seed=5)
    first = segment_cloud(PointCloud.from_array(points, VIEWPOINT))
    second = segment_cloud(PointCloud.from_array(points, VIEWPOINT))
    assert np.array_equal(first.support.coefficients, second.support.coefficients)
    assert all(np.array_equal(a.points, b.points)
               for a, b in zip(first.objects, second.objects))


def test_segmentation_errors_say_what_is_missing():
    rng = np.random.default_rng(1)
    with pytest.raises(CloudError, match='no support plane'):
        # Points spread through a 0.3 m cube: no 12 mm slab holds 200 of them.
        segment_cloud(PointCloud.from_array(rng.uniform(-0.15, 0.15, (2000, 3)), VIEWPOINT))
    with pytest.raises(CloudError, match='nothing stands'):
        segment_cloud(PointCloud.from_array(table_points(rng), VIEWPOINT))
    points, _ = two_object_scene()
    with pytest.raises(CloudError, match='workspace'):
        segment_cloud(PointCloud.from_array(points, VIEWPOINT),
                      SegmentationParams(max_range=0.1))
    with pytest.raises(CloudError, match='inside object'):
        segment_cloud(PointCloud.from_array(points, (-0.08, 0.0, 0.035)))
    with pytest.raises(ParameterError, match='voxel_size'):
        SegmentationParams(voxel_size=-1.0)


def test_a_given_support_plane_is_used_and_turned_towards_the_sensor():
    points, _ = two_object_scene()
    given = SupportPlane.from_coefficients((0.0, 0.0, -1.0, 0.0))
    segmented = segment_cloud(PointCloud.from_array(points, VIEWPOINT), support=given)
    assert np.allclose(segmented.support.coefficients, [0.0, 0.0, 1.0, 0.0])
    assert len(segmented.objects) == 2


# ---- completion ----

def _volume(completed):
    mesh = trimesh.Trimesh(completed.vertices, completed.faces, process=False)
    return abs(mesh.volume)


def test_completion_of_a_sphere_predicts_its_hidden_half():
    rng = np.random.default_rng(2)
    radius, centre = 0.04, np.array([0.0, 0.0, 0.04])
    points = sphere_points(rng, centre, radius, count=5000)
    points = points[points[:, 2] > 0.008]
    completed = complete(points, VIEWPOINT, TABLE)
    assert [r.surface_type for r in completed.confident] == [SurfaceType.ELLIPSOID]
    assert np.allclose(completed.confident[0].semi_axes, radius, rtol=0.05)
    # The back lies on the sphere: every back vertex a quadric placed is at the radius.
    back = completed.vertices[len(completed.vertices) // 2:]
    assert np.median(np.abs(np.linalg.norm(back - centre, axis=1) - radius)) < 0.002
    # Volume: the sphere less the cap below 8 mm that nothing saw (closed form).
    cap = math.pi * 0.008 ** 2 * (3 * radius - 0.008) / 3
    assert _volume(completed) == pytest.approx(4 / 3 * math.pi * radius ** 3 - cap, rel=0.08)
    assert completed.predicted_fraction > 0.8
    assert completed.observed.sum() < len(completed.faces) / 2


def test_completion_of_a_cylinder_predicts_its_far_side():
    rng = np.random.default_rng(4)
    radius, height = 0.03, 0.12
    points = cylinder_points(rng, (0.0, 0.0), radius, height)
    completed = complete(points[points[:, 2] > 0.008], VIEWPOINT, TABLE)
    types = [r.surface_type for r in completed.confident]
    assert SurfaceType.ELLIPTIC_CYLINDER in types
    assert _volume(completed) == pytest.approx(math.pi * radius ** 2 * height, rel=0.1)


def test_completion_without_a_quadric_fills_the_shadow_to_the_table():
    rng = np.random.default_rng(6)
    size = np.array([0.05, 0.04, 0.09])
    points = box_points(rng, (0.0, 0.0), size)
    completed = complete(points[points[:, 2] > 0.008], VIEWPOINT, TABLE)
    # Nothing predicts a box's far side: the unseen space is occupied, so the completed solid
    # holds the whole box (conservative for collision) and is larger than it.
    mesh = trimesh.Trimesh(completed.vertices, completed.faces)
    assert completed.predicted_fraction < 0.2
    assert _volume(completed) > 0.9 * np.prod(size)
    inner = (rng.uniform(-0.5, 0.5, (200, 3)) * (size - 0.01)) + [0.0, 0.0, size[2] / 2]
    assert mesh.contains(inner).mean() > 0.9


def test_too_few_points_are_refused():
    with pytest.raises(CloudError, match='at least 4'):
        complete(np.zeros((3, 3)) + [0.0, 0.0, 0.05], VIEWPOINT, TABLE)


# ---- planning ----

@pytest.fixture(scope='module')
def planned():
    points, truth = two_object_scene()
    cloud = PointCloud.from_array(points, VIEWPOINT)
    return plan_cloud(cloud, load_gripper()), truth, cloud


def test_every_object_gets_grasps_on_itself_clear_of_the_table(planned):
    result, truth, _ = planned
    assert len(result.plans) == 2
    for plan in result.plans:
        assert plan.grasps, plan.error or plan.result.counts
        assert len(plan.observed) == len(plan.grasps)
        assert np.all((plan.observed >= 0.0) & (plan.observed <= 1.0))
        centre = plan.object.centroid
        for grasp in plan.grasps:
            # The grasp centre lies within the object's own extent, not at the neighbour.
            assert np.linalg.norm(grasp.position[:2] - centre[:2]) < 0.06
            assert grasp.support_clearance >= 0.0
        ranks = [g.rank for g in plan.grasps]
        assert ranks == list(range(1, len(ranks) + 1))


def test_planning_is_deterministic(planned):
    result, _, cloud = planned
    again = plan_cloud(cloud, load_gripper())
    for first, second in zip(result.plans, again.plans):
        assert [g.position.tolist() for g in first.grasps] == \
            [g.position.tolist() for g in second.grasps]


def test_object_selection_by_id_and_by_point(planned):
    result, truth, _ = planned
    objects = result.segmented.objects
    assert select_objects(objects, 'all') == [0, 1]
    assert select_objects(objects, 1) == [1]
    box_centre = truth['box'][0]
    nearest = [np.min(np.linalg.norm(o.points - box_centre, axis=1)) for o in objects]
    expected = objects[int(np.argmin(nearest))].id
    assert select_objects(objects, box_centre) == [expected]
    with pytest.raises(CloudError, match='2 objects'):
        select_objects(objects, 2)
    with pytest.raises(ParameterError, match='selection'):
        select_objects(objects, 'some')


def test_rerank_prefers_seen_contact_and_drops_grasps_on_the_shadow():
    from quadgrasp_core.clouds.planning import rerank
    from quadgrasp_core.grasping.results import Grasp, PlanResult
    from quadgrasp_core.decomposition.surfaces import SurfaceType as Type

    def grasp(quality, margin):
        return Grasp(rank=0, position=np.zeros(3), rotation=np.eye(3), quality=quality,
                     opening_width=0.05, surface_id=0, surface_type=Type.PLANE, contacts=(),
                     weight_margin=margin)

    grasps = [grasp(1.0, 3.0), grasp(1.0, 1.3), grasp(0.9, 5.0), grasp(1.0, 9.0)]
    result = PlanResult(grasps, [], None, [], {}, {}, 1.0, np.zeros(3))
    observed = np.array([1.0, 1.0, 1.0, 0.0])
    shadow = np.array([0.0, 0.0, 0.0, 1.0])
    ranked, order = rerank(result, observed, shadow, 3)
    # Both pads on the shadow: dropped; equal scores: the selection's order; then 0.9.
    assert order.tolist() == [0, 1, 2]
    assert [g.rank for g in ranked.grasps] == [1, 2, 3]
    # One pad predicted (weight 0.75): 1.0 x 0.875 < 0.9 x 1.
    ranked, order = rerank(result, np.array([0.5, 1.0, 1.0, 1.0]), np.zeros(4), 4)
    assert order.tolist() == [1, 3, 2, 0]
    # A grasp whose seen contact does not face its pad is dropped like one on the shadow.
    ranked, order = rerank(result, observed, shadow, 3, np.array([True, False, True, True]))
    assert order.tolist() == [0, 2]


def _tilted_grasp(centroid, push, far):
    from quadgrasp_core.mechanics.contact.patches import ContactPatch
    from quadgrasp_core.grasping.results import Grasp
    from quadgrasp_core.decomposition.surfaces import SurfaceType as Type

    def pad(point, normal):
        return ContactPatch(area=1e-4, normal_force=10.0, e_n=0.001, e_n_ciocarlie=0.001,
                            centroid=point, normal=normal, max_pressure=1e5, method='mesh')

    return Grasp(rank=0, position=(centroid + far) / 2, rotation=np.eye(3), quality=1.0,
                 opening_width=float(np.linalg.norm(far - centroid)), surface_id=0,
                 surface_type=Type.ELLIPSOID, contacts=(pad(centroid, push), pad(far, -push)))


@pytest.mark.parametrize('friction', [0.5, 1.0])
def test_a_seen_contact_must_face_its_pad_within_the_friction_cone(friction):
    from quadgrasp_core.clouds.planning import facing
    from quadgrasp_core.clouds.segmentation import CloudObject
    from quadgrasp_core.tolerances import FACING_NORMAL_RADIUS, FACING_SLACK_DEGREES
    rng = np.random.default_rng(21)
    radius, height = 0.025, 0.08
    points = cylinder_points(rng, (0.0, 0.0), radius, height)
    # Depth noise along the lines of sight, 0.5 mm.
    rays = points - VIEWPOINT
    points = points + rays / np.linalg.norm(rays, axis=1)[:, None] * rng.normal(
        0.0, 0.0005, (len(points), 1))
    item = CloudObject(0, points, points.mean(axis=0),
                       np.stack([points.min(axis=0), points.max(axis=0)]), VIEWPOINT,
                       FACING_NORMAL_RADIUS)
    # The near pad on the seen side (outward normal -y) at mid-height pushes along +y tilted
    # up by `tilt`: the angle between its push and the inward normal is the tilt itself. The
    # far pad lies on the unseen side, farther than 6 mm from every seen point.
    near = np.array([0.0, -radius, height / 2])
    tilts = (0.0, 15.0, 25.0, 45.0, 60.0)
    grasps = []
    for tilt in tilts:
        push = np.array([0.0, math.cos(math.radians(tilt)), math.sin(math.radians(tilt))])
        far = near + push * 2.0 * radius / push[1]
        assert np.min(np.linalg.norm(points - far, axis=1)) > 0.006
        grasps.append(_tilted_grasp(near, push, far))
    # A pad just beside the seen top (9 mm above it) pushing sideways: its seen neighbours
    # belong to another face and are not asked.
    beside = np.array([0.0, 0.0, height + 0.009])
    grasps.append(_tilted_grasp(beside, np.array([0.0, 1.0, 0.0]), beside + [0.0, 0.05, 0.0]))
    limit = math.degrees(math.atan(friction)) + FACING_SLACK_DEGREES
    expected = [tilt <= limit for tilt in tilts] + [True]
    assert facing(grasps, item.points, item.normals, friction).tolist() == expected
    assert expected[:3] == [True] * 3 and expected[4] is False


def test_a_pad_on_the_unseen_side_of_a_flat_box_is_not_judged_by_its_seen_top():
    from quadgrasp_core.clouds.planning import facing
    from quadgrasp_core.clouds.segmentation import CloudObject
    from quadgrasp_core.tolerances import FACING_NORMAL_RADIUS
    rng = np.random.default_rng(23)
    size = np.array([0.08, 0.02, 0.015])
    points = box_points(rng, (0.0, 0.0), size, count=12000)
    points = points[points[:, 2] > 0.008]
    item = CloudObject(0, points, points.mean(axis=0),
                       np.stack([points.min(axis=0), points.max(axis=0)]), VIEWPOINT,
                       FACING_NORMAL_RADIUS)
    # The far side (y = +10 mm, facing away from the sensor) is unseen; a pad on it 4 mm
    # below the top edge lies within 6 mm of the seen top, whose normals point up: at 90
    # degrees to the pad's push the top is a face the pad slides along, not the one it
    # presses. Pushing level (-y) onto that side holds; pushing 45 degrees down onto the top's
    # edge does not face the top (45 degrees off its normal, beyond the cone at mu 0.5).
    far = np.array([0.0, size[1] / 2, size[2] - 0.004])
    near = np.array([0.0, -size[1] / 2, size[2] - 0.004])
    assert np.min(np.linalg.norm(points - far, axis=1)) < 0.006
    level = _tilted_grasp(far, np.array([0.0, -1.0, 0.0]), near)
    down = np.array([0.0, -1.0, -1.0]) / math.sqrt(2.0)
    edge = np.array([0.0, size[1] / 2 - 0.002, size[2]])
    pressing = _tilted_grasp(edge, down, edge - 0.02 * down)
    assert facing([level, pressing], item.points, item.normals, 0.5).tolist() == [True, False]
