"""
Synthetic table scenes (quadgrasp_core.clouds: synthetic, layout, resting) against closed forms.

Resting poses of a box against the solid angles of its faces; rendered points against the
analytic sphere, box and table plane; pixel counts against the projected disc; the noise
against the Kinect model written out here; layouts against brute-force footprint distances;
the segmentation scores of bench/cloud_truth.py on hand-made label arrays.
"""

import importlib.util
import math
import pathlib

import numpy as np
import pytest
from quadgrasp_core.clouds import layout
from quadgrasp_core.clouds.layout import place_objects
from quadgrasp_core.clouds.resting import resting_pose, stable_poses
from quadgrasp_core.clouds.synthetic import camera_from_world_pose, DepthCamera, load_mesh
from quadgrasp_core.clouds.synthetic import render, render_scene
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.primitives import box, ellipsoid, elliptic_cylinder, sphere
from scipy.spatial import cKDTree, ConvexHull, Delaunay
import trimesh

EXACT = {'noise_scale': 0.0, 'dropout_fraction': 0.0, 'max_incidence': 90.0}
SMALL = {'width': 160, 'height': 120, 'fx': 131.25, 'fy': 131.25, 'cx': 79.5, 'cy': 59.5}
BOX_SIZE = (0.06, 0.08, 0.12)


def _rays(scene):
    """Return unit pixel rays (H, W, 3) from the intrinsics, written out independently."""
    k = scene.intrinsics
    h, w = scene.labels.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones((h, w))], -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def _translation(x, y, z, yaw=0.0):
    pose = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [x, y, z]
    return pose


def _sphere_scene(camera, radius=0.05, distance=0.6):
    v, f = sphere(radius, 4)
    centre = np.array([0.0, 0.0, radius])
    view = camera_from_world_pose(distance, 50.0, 30.0, target=centre)
    scene = render([('ball', v, f)], [_translation(*centre)], view,
                   np.random.default_rng(0), camera)
    return scene, view[:3, :3] @ centre + view[:3, 3]


def _table_depth(scene):
    """Return the depth (H, W) at which each pixel's ray meets the support plane."""
    rays = _rays(scene)
    n, d = scene.support_plane[:3], scene.support_plane[3]
    return -d / (rays @ n) * rays[..., 2]


def test_box_poses_are_its_faces_with_solid_angle_probabilities():
    v, f = box(BOX_SIZE)
    transforms, probabilities = stable_poses(v, f)

    def solid_angle(a, b, d):  # of an a x b rectangle seen from distance d over its centre
        return 4.0 * math.atan(a * b / (2.0 * d * math.sqrt(4 * d * d + a * a + b * b)))

    x, y, z = BOX_SIZE
    expected = sorted([solid_angle(y, z, x / 2), solid_angle(x, z, y / 2),
                       solid_angle(x, y, z / 2)] * 2, reverse=True)
    assert np.allclose(probabilities, np.array(expected) / (4 * math.pi), rtol=1e-9)
    corners = np.array([[sx * x / 2, sy * y / 2, z / 2 + sz * z / 2]
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    heights = []
    for t in transforms:
        assert np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-12)
        placed = corners @ t[:3, :3].T + t[:3, 3]
        lowest = np.sort(placed[:, 2])
        assert np.all(np.abs(lowest[:4]) < 1e-12) and np.all(lowest[4:] > 0.05)
        centre = t[:3, :3] @ [0.0, 0.0, z / 2] + t[:3, 3]
        assert np.allclose(centre[:2], 0.0, atol=1e-12)
        heights.append(lowest[-1])
    # Most probable first: on the largest face (the box lies flat), then the middle one.
    assert np.allclose(heights, [x, x, y, y, z, z])
    assert np.array_equal(resting_pose(v, f, 2), transforms[2])
    with pytest.raises(ParameterError, match='only 6 stable'):
        resting_pose(v, f, 6)


@pytest.mark.parametrize('shape', ['box', 'cylinder', 'ellipsoid'])
def test_resting_poses_agree_with_trimesh(shape):
    pytest.importorskip('networkx', reason='trimesh.poses needs networkx (not installed)')
    v, f = {'box': box(BOX_SIZE), 'cylinder': elliptic_cylinder(0.03, 0.02, 0.1),
            'ellipsoid': ellipsoid(0.05, 0.035, 0.025, 2)}[shape]
    transforms, probabilities = stable_poses(v, f)
    mesh = trimesh.Trimesh(v, f, process=False)
    theirs, their_probabilities = trimesh.poses.compute_stable_poses(
        mesh, center_mass=mesh.center_mass)
    assert np.allclose(np.sort(probabilities), np.sort(their_probabilities), atol=1e-12)
    # The same resting facets: the object-frame direction that points down, pose by pose.
    down, their_down = transforms[:, 2, :3], theirs[:, 2, :3]
    assert np.all(np.abs(down @ their_down.T).max(axis=1) > 1.0 - 1e-9)


def test_sphere_pixels_lie_on_the_sphere_and_fill_the_projected_disc():
    camera = DepthCamera(**EXACT)
    scene, centre = _sphere_scene(camera)
    radius, distance = 0.05, 0.6
    mine = scene.labels == 1
    points = scene.points[mine].astype(np.float64)
    # The icosphere is inscribed: its faces lie between the inradius and the radius.
    v, f = sphere(radius, 4)
    triangles = v[f]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    inradius = np.min(np.abs(np.einsum('ij,ij->i', triangles[:, 0], normals))
                      / np.linalg.norm(normals, axis=1))
    r = np.linalg.norm(points - centre, axis=1)
    assert np.all(r >= inradius - 1e-6) and np.all(r <= radius + 1e-6)
    sample = points[np.random.default_rng(1).choice(len(points), 200, replace=False)]
    mesh = trimesh.Trimesh(scene.objects[0].vertices, scene.objects[0].faces, process=False)
    assert trimesh.proximity.closest_point(mesh, sample)[1].max() < 1e-6
    # On the optical axis the sphere's outline is a disc of radius f r / sqrt(D^2 - r^2).
    disc = math.pi * (525.0 * radius) ** 2 / (distance ** 2 - radius ** 2)
    assert mine.sum() == pytest.approx(disc, rel=0.02)
    # Labels agree with the geometry: rays through the inscribed ball see the object, rays
    # missing the circumscribed one see the table or nothing.
    rays = _rays(scene)
    along = rays @ centre
    miss = np.sqrt(np.maximum(centre @ centre - along ** 2, 0.0))
    assert np.all(scene.labels[miss < inradius - 1e-4] == 1)
    assert not np.any(scene.labels[miss > radius + 1e-4] == 1)


def test_the_nearer_object_hides_the_one_behind_it():
    camera = DepthCamera(**EXACT, **SMALL)
    radius = 0.04
    v, f = sphere(radius, 4)
    view = camera_from_world_pose(0.6, 20.0, 0.0, target=(0.0, 0.0, radius))
    poses = [_translation(0.0, 0.0, radius), _translation(-0.12, 0.03, radius)]
    scene = render([('front', v, f), ('back', v, f)], poses, view, 0, camera)
    rays = _rays(scene)

    def through(centre, r):  # rays passing within r of the centre (camera frame)
        centre = view[:3, :3] @ centre + view[:3, 3]
        along = rays @ centre
        return centre @ centre - along ** 2 < r * r

    inner = radius * 0.995  # inside every face of the subdivided icosphere
    front, back = [0.0, 0.0, radius], [-0.12, 0.03, radius]
    both = through(front, inner) & through(back, inner)
    assert both.sum() > 50 and np.all(scene.labels[both] == 1)
    only_back = through(back, inner) & ~through(front, radius * 1.001)
    assert only_back.sum() > 50 and np.all(scene.labels[only_back] == 2)


def test_table_points_satisfy_the_plane_and_lie_on_the_table():
    scene, _ = _sphere_scene(DepthCamera(**EXACT, **SMALL))
    table = scene.points[scene.labels == 0].astype(np.float64)
    plane = scene.support_plane
    assert len(table) > 1000
    assert np.linalg.norm(plane[:3]) == pytest.approx(1.0, abs=1e-12) and plane[3] > 0.0
    assert np.abs(table @ plane[:3] + plane[3]).max() < 1e-6
    world_from_camera = np.linalg.inv(scene.camera_from_world)
    world = table @ world_from_camera[:3, :3].T + world_from_camera[:3, 3]
    assert np.abs(world[:, 2]).max() < 1e-6
    assert np.all(np.abs(world[:, :2]) <= np.array([0.5, 0.4]) + 1e-6)
    # The camera sits at the support plane's d above the table, at the origin of its frame.
    assert world_from_camera[2, 3] == pytest.approx(plane[3], abs=1e-12)
    assert np.array_equal(scene.viewpoint, np.zeros(3))
    # A pixel with no return is -1 and NaN; every labelled pixel has a finite point.
    assert np.all(np.isnan(scene.points[scene.labels < 0]))
    assert np.all(np.isfinite(scene.points[scene.labels >= 0]))


def test_box_pixels_lie_on_the_box_surface():
    camera = DepthCamera(**EXACT, **SMALL)
    v, f = box(BOX_SIZE)
    pose = _translation(0.03, -0.02, 0.0, yaw=0.4)
    view = camera_from_world_pose(0.5, 40.0, 200.0, target=(0.03, -0.02, 0.06))
    scene = render([('box', v, f)], [pose], view, np.random.default_rng(0), camera)
    points = scene.points[scene.labels == 1].astype(np.float64)
    assert len(points) > 500
    box_from_camera = np.linalg.inv(view @ pose)
    local = points @ box_from_camera[:3, :3].T + box_from_camera[:3, 3]
    half = np.array(BOX_SIZE) / 2
    scaled = np.abs(local - [0.0, 0.0, half[2]]) / half
    assert np.abs(scaled.max(axis=1) - 1.0).max() < 1e-5


def test_camera_looks_at_its_target_with_x_right_y_down():
    target = np.array([0.1, -0.05, 0.02])
    view = camera_from_world_pose(0.8, 45.0, 120.0, target=target)
    assert np.allclose(view[:3, :3] @ target + view[:3, 3], [0.0, 0.0, 0.8], atol=1e-12)
    position = -view[:3, :3].T @ view[:3, 3]
    assert position[2] - target[2] == pytest.approx(0.8 * math.sin(math.radians(45)))
    assert abs(view[0, 2]) < 1e-12  # image x is horizontal
    assert view[1, 2] < 0.0  # image y points down in the world


def _objects(count):
    shapes = [box((0.05, 0.07, 0.1)), elliptic_cylinder(0.03, 0.03, 0.12),
              box((0.04, 0.04, 0.04)), elliptic_cylinder(0.04, 0.02, 0.08), sphere(0.03, 2)]
    return [(f'object{i}', v, f) for i, (v, f) in enumerate(shapes[:count])]


def test_same_seed_same_scene_other_seed_other_scene():
    camera = DepthCamera(**SMALL)
    a = render_scene(_objects(3), seed=7, camera=camera)
    b = render_scene(_objects(3), seed=7, camera=camera)
    c = render_scene(_objects(3), seed=8, camera=camera)
    assert np.array_equal(a.points, b.points, equal_nan=True)
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(a.camera_from_world, b.camera_from_world)
    assert all(np.array_equal(p.world_from_object, q.world_from_object)
               for p, q in zip(a.objects, b.objects))
    assert not np.array_equal(a.points, c.points, equal_nan=True)
    points, labels = a.cloud()
    assert points.dtype == np.float32 and labels.dtype == np.int32
    assert len(points) == np.count_nonzero(a.labels >= 0) and not np.any(np.isnan(points))
    assert np.array_equal(labels, a.labels[a.labels >= 0])


def _boundary(polygon, spacing=5e-4):
    out = []
    for p, q in zip(polygon, np.roll(polygon, -1, axis=0)):
        steps = max(1, int(np.ceil(np.linalg.norm(q - p) / spacing)))
        out.append(p + np.linspace(0.0, 1.0, steps, endpoint=False)[:, None] * (q - p))
    return np.concatenate(out)


@pytest.mark.parametrize('seed', [1, 2])
def test_layout_footprints_keep_their_clearance(seed):
    objects = _objects(5)  # a crowded area: some gaps come close to the clearance
    poses = place_objects(objects, np.random.default_rng(seed), area=(0.3, 0.22),
                          clearance=0.02)
    hulls = []
    for (_, v, _), pose in zip(objects, poses):
        world = v @ pose[:3, :3].T + pose[:3, 3]
        assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        assert np.all(np.abs(world[:, :2]) <= np.array([0.15, 0.11]) + 1e-9)
        hulls.append(world[ConvexHull(world[:, :2]).vertices, :2])
    for i in range(len(hulls)):
        for j in range(i + 1, len(hulls)):
            assert np.all(Delaunay(hulls[i]).find_simplex(hulls[j]) < 0)
            gaps, _ = cKDTree(_boundary(hulls[i])).query(_boundary(hulls[j]))
            assert gaps.min() >= 0.02 - 1e-9


def test_footprint_distance_of_crossing_and_diagonal_squares():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    bar = np.array([[-1.0, 0.4], [2.0, 0.4], [2.0, 0.6], [-1.0, 0.6]])  # no corner inside
    assert layout._polygon_distance(square, bar) == 0.0
    assert layout._polygon_distance(square, square + [1.3, 1.4]) == pytest.approx(
        math.hypot(0.3, 0.4))
    assert layout._polygon_distance(square, square + [1.5, 0.5]) == pytest.approx(0.5)


def test_no_room_and_bad_arguments_are_refused():
    with pytest.raises(ParameterError, match='no room'):
        place_objects(_objects(5), np.random.default_rng(0), area=(0.2, 0.2))
    with pytest.raises(ParameterError, match='does not fit'):
        place_objects(_objects(1), np.random.default_rng(0), area=(0.05, 0.05))
    with pytest.raises(ParameterError, match='at least one object'):
        render_scene([])
    with pytest.raises(ParameterError, match='must fit on the table'):
        render_scene(_objects(1), area=(1.2, 0.5))
    with pytest.raises(ParameterError, match='dropout_fraction'):
        DepthCamera(dropout_fraction=1.5)
    view = camera_from_world_pose(0.5, 45.0, 0.0)
    below = view @ np.diag([1.0, 1.0, -1.0, 1.0])  # mirrored: the camera under the table
    v, f = sphere(0.03, 2)
    with pytest.raises(ParameterError, match='above the table'):
        render([('ball', v, f)], [_translation(0, 0, 0.03)], below, np.random.default_rng(0))


def test_depth_noise_follows_the_kinect_model():
    camera = DepthCamera(noise_scale=1.0, dropout_fraction=0.0, max_incidence=90.0)
    v, f = sphere(0.02, 2)
    view = camera_from_world_pose(1.0, 60.0, 10.0, target=(0.0, 0.0, 0.0))
    scene = render([('ball', v, f)], [_translation(0.0, 0.0, 0.02)], view,
                   np.random.default_rng(5), camera)
    table = scene.labels == 0
    truth = _table_depth(scene)[table]
    measured = scene.points[..., 2][table].astype(np.float64)
    sigma = 0.0012 + 0.0019 * (truth - 0.4) ** 2
    # The noise moves a point along its ray: off the plane by (dz / d_z) |n . d|, within 6 sigma.
    rays = _rays(scene)[table]
    off_plane = scene.points[table].astype(np.float64) @ scene.support_plane[:3]
    off_plane += scene.support_plane[3]
    assert np.all(np.abs(off_plane) <= 6.0 * sigma * np.abs(rays @ scene.support_plane[:3])
                  / rays[:, 2] + 1e-6)
    for band in (truth < np.quantile(truth, 0.2), truth > np.quantile(truth, 0.8)):
        assert band.sum() > 20000
        residual = measured[band] - truth[band]
        assert np.std(residual) == pytest.approx(np.sqrt(np.mean(sigma[band] ** 2)), rel=0.1)
        assert abs(np.mean(residual)) < 3 * np.std(residual) / math.sqrt(band.sum())


def test_random_dropouts_are_one_percent_of_the_returns():
    reference, _ = _sphere_scene(DepthCamera(**EXACT))
    scene, _ = _sphere_scene(DepthCamera(**dict(EXACT, dropout_fraction=0.01)))
    seen = reference.labels >= 0
    kept = scene.labels >= 0
    assert not np.any(kept & ~seen)
    assert np.array_equal(scene.points[kept], reference.points[kept])
    assert (seen & ~kept).sum() / seen.sum() == pytest.approx(0.01, abs=0.001)


def test_oblique_pixels_return_nothing():
    camera = DepthCamera(**dict(EXACT, max_incidence=55.0), **SMALL)
    v, f = sphere(0.02, 2)
    view = camera_from_world_pose(0.8, 30.0, 0.0, target=(0.0, 0.0, 0.0))
    scene = render([('ball', v, f)], [_translation(0.0, 0.0, 0.02)], view,
                   np.random.default_rng(0), camera)
    rays = _rays(scene)
    incidence = np.degrees(np.arccos(np.abs(rays @ scene.support_plane[:3])))
    depth = _table_depth(scene)
    world_from_camera = np.linalg.inv(view)
    hits = (rays * (depth / rays[..., 2])[..., None]) @ world_from_camera[:3, :3].T
    hits += world_from_camera[:3, 3]
    on_table = (depth > 0) & np.all(np.abs(hits[..., :2]) <= [0.5, 0.4], axis=-1)
    table = scene.labels == 0
    assert np.all(on_table[table]) and np.all(incidence[table] <= 55.0 + 1e-6)
    assert np.all(table[on_table & (incidence < 54.9) & (scene.labels != 1)])
    assert np.count_nonzero(on_table & (incidence > 55.1)) > 1000


def test_shared_meshes_render_on_their_surfaces(shared_meshes_dir):
    names = ['ycb_cracker_box', 'can_robosuite', 'duck_pybullet']
    objects = [load_mesh(shared_meshes_dir / f'{name}.obj') for name in names]
    assert [o[0] for o in objects] == names
    camera = DepthCamera(**EXACT, **SMALL)
    scene = render_scene(objects, seed=2, camera=camera)
    for i, placed in enumerate(scene.objects, start=1):
        world = placed.world_from_object
        v = objects[i - 1][1] @ world[:3, :3].T + world[:3, 3]
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        mine = scene.points[scene.labels == i].astype(np.float64)
        if len(mine):
            mesh = trimesh.Trimesh(placed.vertices, placed.faces, process=False)
            assert trimesh.proximity.closest_point(mesh, mine[:100])[1].max() < 1e-6


def _cloud_truth():
    """Return the bench module scoring segmentations (bench/ is not a package)."""
    path = pathlib.Path(__file__).resolve().parents[1] / 'bench' / 'cloud_truth.py'
    spec = importlib.util.spec_from_file_location('cloud_truth', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# Hand-made ground truth: 20 table points, objects 1, 2, 3 of 100, 100 and 50 points, 5 lost.
TRUTH = np.array([0] * 20 + [1] * 100 + [2] * 100 + [3] * 50 + [-1] * 5)
OBJECT = {i: np.flatnonzero(TRUTH == i) for i in range(4)}


def _scores(segments):
    truth = _cloud_truth()
    return truth.score_segmentation(
        TRUTH, truth.segment_of_points(len(TRUTH), segments), ['a', 'b', 'c'])


def test_perfect_segmentation_finds_every_object():
    scores = _scores([OBJECT[1], OBJECT[2], OBJECT[3]])
    assert [(s.name, s.visible, s.segments, s.found, s.split, s.merged) for s in scores] == [
        ('a', 100, (0,), True, False, False), ('b', 100, (1,), True, False, False),
        ('c', 50, (2,), True, False, False)]


def test_split_merged_and_impure_segments():
    one = OBJECT[1]
    # a: 60 / 40 over two segments; b and c in one segment; the table alone in a fourth.
    a, b, c = _scores([one[:60], one[60:], np.concatenate([OBJECT[2], OBJECT[3]]), OBJECT[0]])
    assert a.found and a.split and not a.merged and a.segments == (0, 1)
    assert a.best_fraction == pytest.approx(0.6)
    assert b.found and b.merged and not b.split and b.purity == pytest.approx(100 / 150)
    assert not c.found and c.merged and c.purity == pytest.approx(50 / 150)
    # An object buried in table points is not found; 10 % of an object holds no part of it.
    a, b, c = _scores([np.concatenate([one, OBJECT[0], OBJECT[2][:90]]), OBJECT[3][:5]])
    assert not a.found and a.purity == pytest.approx(100 / 210) and a.merged
    assert not c.found and c.segments == () and c.best == 1 and c.best_fraction == 0.1
    summary = _cloud_truth().summary([a, b, c], min_points=60)
    assert summary == {'objects': 2, 'found': 0, 'found_fraction': 0.0, 'split': 0, 'merged': 2}


def test_overlapping_segments_are_refused():
    with pytest.raises(ValueError, match='shares points'):
        _scores([OBJECT[1], OBJECT[1][:3]])
    with pytest.raises(ValueError, match='outside the cloud'):
        _scores([[len(TRUTH)]])


def test_downsampled_segments_claim_the_points_they_stand_for():
    truth = _cloud_truth()
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10), [0]), -1).reshape(-1, 3) * 0.002
    left, right = grid[grid[:, 0] < 0.009], grid[grid[:, 0] > 0.009]
    coarse = [left[::4] + 0.0005, right[::4] + 0.0005]  # a 4x sparser set, shifted
    indices = truth.segments_near_points(grid, coarse, radius=0.01)
    assert np.array_equal(np.sort(np.concatenate(indices)), np.arange(100))
    assert np.all(grid[indices[0], 0] < 0.0105) and np.all(grid[indices[1], 0] > 0.0075)
    far = truth.segments_near_points(grid, [grid[:1] + [0.0, 0.0, 0.05]], radius=0.01)
    assert len(far[0]) == 0


def test_rendered_labels_score_as_a_perfect_segmentation():
    scene = render_scene(_objects(3), seed=4, camera=DepthCamera(**SMALL))
    _, labels = scene.cloud()
    truth = _cloud_truth()
    scores = truth.score_scene(scene, [np.flatnonzero(labels == i) for i in (1, 2, 3)])
    assert [s.name for s in scores] == ['object0', 'object1', 'object2']
    assert all(s.found and not s.split and not s.merged for s in scores if s.visible)
    assert sum(s.visible for s in scores) == np.count_nonzero(scene.labels > 0)
