"""Point clouds, what keeps them fast: thinning, edge keys, row order, obstacles of one request."""

import dataclasses

from cloud_scenes import two_object_scene, VIEWPOINT
import numpy as np
import pytest
from quadgrasp_core.clouds import visible
from quadgrasp_core.clouds.planning import facing, plan_cloud
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.clouds.segmentation import sorted_rows
from quadgrasp_core.decomposition import extent
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Obstacle
from quadgrasp_core.tolerances import FACING_NORMAL_RADIUS
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
import trimesh


def _plane_grid(count, spacing, seed):
    rng = np.random.default_rng(seed)
    axis = np.arange(count) * spacing
    x, y = np.meshgrid(axis, axis)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, 0.6)], axis=1)
    points[:, :2] += rng.uniform(-0.3, 0.3, (len(points), 2)) * spacing
    return points


def test_thinning_leaves_small_objects_and_caps_large_ones_near_their_points():
    small = _plane_grid(40, 0.004, seed=1)  # 1,600 points: under the cap
    assert visible.thinned(small, 2000) is small or np.array_equal(
        visible.thinned(small, 2000), small)
    dense = _plane_grid(150, 0.001, seed=2)  # 22,500 points 1 mm apart on 15 cm x 15 cm
    kept = visible.thinned(dense, 2000)
    assert 1000 < len(kept) <= 2000
    # Voxel means: every kept point lies within a few millimetres of the points it stands
    # for and inside their extent; together they still cover the whole patch.
    assert cKDTree(dense).query(kept)[0].max() < 0.004
    assert np.all(kept.min(axis=0) >= dense.min(axis=0) - 1e-12)
    assert np.all(kept.max(axis=0) <= dense.max(axis=0) + 1e-12)
    assert cKDTree(kept).query(dense)[0].max() < 0.01
    assert np.array_equal(visible.thinned(dense, 2000), kept)


def test_edge_keys_number_edges_as_the_sorted_vertex_pairs_do():
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 50, (300, 3))
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    by_pairs = {pair: rank for rank, pair in enumerate(sorted(set(map(tuple, np.sort(
        pairs, axis=1).tolist()))))}
    expected = [by_pairs[tuple(sorted(pair))] for pair in pairs.tolist()]
    _, inverse = np.unique(visible.edge_keys(faces), return_inverse=True)
    assert inverse.tolist() == expected


def test_sorted_rows_are_in_lexicographic_order_with_and_without_ties():
    rng = np.random.default_rng(4)
    distinct = rng.normal(size=(500, 3))
    tied = np.round(rng.normal(size=(500, 3)), 1)  # many equal x, some equal (x, y)
    for points in (distinct, tied):
        expected = sorted(map(tuple, points.tolist()))
        assert list(map(tuple, sorted_rows(points).tolist())) == expected


def test_one_object_request_plans_its_neighbours_as_obstacles_with_the_same_grasps():
    points, _ = two_object_scene()
    cloud = PointCloud.from_array(points, VIEWPOINT)
    gripper = load_gripper()
    every = plan_cloud(cloud, gripper)
    for index in range(2):
        one = plan_cloud(cloud, gripper, selection=index)
        plan = one.plans[0]
        assert plan.object.id == index
        scene = plan.result.scene
        # The neighbour is obstacles (its cautious solid and its footprint prism), not a
        # prepared object.
        assert len(scene.objects) == 1 and isinstance(scene.objects[0], GraspableObject)
        other = every.plans[1 - index].completed
        assert scene.obstacles == (Obstacle(other.occupied, other.faces),
                                   Obstacle(*other.footprint))
        assert [g.position.tolist() for g in plan.grasps] == \
            [g.position.tolist() for g in every.plans[index].grasps]
        assert plan.grasps


def _frame_diagonals(vertices, faces, areas):
    """Return the box diagonal of ``vertices`` in each frame of the box grid (brute force)."""
    moment, _ = extent.surface_moment(vertices, faces, areas)
    _, axes = np.linalg.eigh(moment)
    out = []
    for turn in Rotation.from_rotvec(extent.BOX_GRID).as_matrix():
        along = vertices @ (axes @ turn)
        out.append(float(np.linalg.norm(along.max(axis=0) - along.min(axis=0))))
    return np.array(out)


def test_least_box_diagonal_is_the_least_frame_of_the_grid():
    # A noisy ellipsoid turned off its axes: under BOX_SAMPLE vertices every frame is ranked
    # on all of them (the least of all frames); over it, on a sample (one frame's diagonal,
    # at least the least).
    rng = np.random.default_rng(5)
    turn = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    for sections in (24, 96):
        mesh = trimesh.creation.uv_sphere(count=(sections, sections))
        vertices = (mesh.vertices * [0.05, 0.03, 0.02]
                    + rng.normal(scale=5e-4, size=mesh.vertices.shape)) @ turn.T
        faces = np.asarray(mesh.faces, dtype=np.int64)
        areas = trimesh.Trimesh(vertices, faces, process=False).area_faces
        found = extent.least_box_diagonal(vertices, faces, areas)
        every = _frame_diagonals(vertices, faces, areas)
        if len(vertices) <= extent.BOX_SAMPLE:
            assert found == pytest.approx(every.min(), rel=1e-12)
        else:
            assert found >= every.min() * (1.0 - 1e-12)
            assert np.min(np.abs(every - found)) <= 1e-12 * found


def test_selection_is_given_only_candidates_the_reranking_can_keep():
    # The shadow and facing rules run before the selection (so it scores robustness only on
    # grasps that can be returned): every grasp returned still has a contact off the shadow and
    # faces its pads at the seen points (measured normals at the facing radius), and the plan
    # keeps every candidate of the object.
    points, _ = two_object_scene()
    gripper = load_gripper()
    cloud = PointCloud.from_array(points, VIEWPOINT)
    for plan in plan_cloud(cloud, gripper).plans:
        assert plan.grasps
        assert np.all(plan.shadow < 1.0)
        normals = dataclasses.replace(plan.object, normal_radius=FACING_NORMAL_RADIUS).normals
        assert facing(plan.grasps, plan.object.points, normals,
                      gripper.friction_coefficient).all()
        candidates = {(c.surface_id, c.candidate_index) for c in plan.result.candidates}
        assert {(g.surface_id, g.candidate_index) for g in plan.grasps} <= candidates
        assert len(plan.result.candidates) >= len(plan.grasps)


def test_object_tree_is_built_once_and_answers_as_a_fresh_tree():
    points, _ = two_object_scene()
    cloud = PointCloud.from_array(points, VIEWPOINT)
    item = plan_cloud(cloud, load_gripper(), selection=0).segmented.objects[0]
    assert item.tree is item.tree
    queries = np.random.default_rng(6).uniform(item.bounds[0], item.bounds[1], (200, 3))
    distances, indices = item.tree.query(queries)
    fresh = cKDTree(item.points).query(queries)
    assert np.array_equal(distances, fresh[0]) and np.array_equal(indices, fresh[1])
    # ... and against brute force.
    brute = np.linalg.norm(queries[:, None, :] - item.points[None, :, :], axis=2)
    assert np.allclose(distances, brute.min(axis=1), rtol=0.0, atol=1e-12)
