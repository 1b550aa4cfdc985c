"""Completion of one view against known solids: footprint prism, cups, shallow fits, grasps."""

from types import SimpleNamespace

from cloud_scenes import box_points, cylinder_points, table_points, VIEWPOINT, visible
import numpy as np
import pytest
from quadgrasp_core.clouds import synthetic
from quadgrasp_core.clouds.completion import _interval, complete, predicted_solid
from quadgrasp_core.clouds.planning import neighbour_obstacles, plan_cloud
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.clouds.segmentation import SegmentationParams
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.presentation.rendering import gripper_boxes
from quadgrasp_core.scene import SupportPlane
import trimesh

TABLE = SupportPlane.from_coefficients((0.0, 0.0, 1.0, 0.0))
# The segmentation keeps points this far above the table (SegmentationParams.min_height).
MIN_HEIGHT = 0.008


def _inside(vertices, faces, points):
    return trimesh.Trimesh(vertices, faces, process=False).contains(points)


def test_a_flat_box_is_completed_to_its_footprint_not_to_its_shadow():
    # A box 80 x 30 x 15 mm lying on the table, seen from 45 degrees above its -y side: the
    # rays past its far top edge reach the table some 15 mm beyond its far side.
    rng = np.random.default_rng(11)
    size = np.array([0.08, 0.03, 0.015])
    points = box_points(rng, (0.0, 0.0), size, count=12000)
    completed = complete(points[points[:, 2] > 0.004], VIEWPOINT, TABLE)
    volume = abs(trimesh.Trimesh(completed.vertices, completed.faces, process=False).volume)
    # The solid is the box (its near foot below the lowest seen points aside), not the box
    # and the wedge of its shadow (a quarter more).
    assert volume == pytest.approx(np.prod(size), rel=0.1)
    behind = np.array([[x, size[1] / 2 + 0.006, 0.004] for x in (-0.03, 0.0, 0.03)])
    within = np.array([[x, size[1] / 2 - 0.003, 0.003] for x in (-0.03, 0.0, 0.03)])
    assert not _inside(completed.vertices, completed.faces, behind).any()
    assert _inside(completed.vertices, completed.faces, within).all()
    # As a neighbour it keeps the shadow: nothing unseen is free.
    assert _inside(completed.occupied, completed.faces, behind).all()
    obstacles = neighbour_obstacles(completed)
    assert len(obstacles) == 2
    prism = obstacles[1]
    # The prism is the box's footprint up to its top (closed form: the hull's volume).
    assert abs(trimesh.Trimesh(prism.vertices, prism.faces).volume) == pytest.approx(
        np.prod(size), rel=0.1)


def _cup(radius=0.04, inner=0.036, height=0.09, floor=0.006):
    wall = trimesh.creation.annulus(r_min=inner, r_max=radius, height=height - floor,
                                    sections=64)
    wall.apply_translation([0.0, 0.0, floor + (height - floor) / 2])
    bottom = trimesh.creation.cylinder(radius=radius, height=floor, sections=64)
    bottom.apply_translation([0.0, 0.0, floor / 2])
    cup = trimesh.util.concatenate([wall, bottom])
    return np.asarray(cup.vertices, dtype=np.float64), np.asarray(cup.faces, dtype=np.int64)


def test_a_cup_seen_over_its_rim_keeps_its_cavity_free():
    vertices, faces = _cup()
    scene = synthetic.render_scene([('cup', vertices, faces)], seed=3, distance=0.6,
                                   elevation=50.0, azimuth=0.0)
    points, labels = scene.cloud()
    support = SupportPlane.from_coefficients(scene.support_plane)
    cup = points[labels == 1].astype(np.float64)
    completed = complete(cup[support.signed_distances(cup) > MIN_HEIGHT], np.zeros(3), support)
    # The cup's axis in the camera frame: its footprint centre and the table's normal.
    placed = scene.objects[0].vertices
    up = support.normal_vector
    base = placed[np.argmin(support.signed_distances(placed))]
    centre = placed.mean(axis=0)
    centre = centre - up * float((centre - base) @ up)
    rng = np.random.default_rng(5)
    # Points of the upper half of the cavity, 6 mm clear of the inner wall.
    angle = rng.uniform(0.0, 2.0 * np.pi, 300)
    radial = 0.030 * np.sqrt(rng.uniform(0.0, 1.0, 300))
    heights = rng.uniform(0.05, 0.085, 300)
    first = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    first /= np.linalg.norm(first)
    second = np.cross(up, first)
    cavity = (centre + np.outer(radial * np.cos(angle), first)
              + np.outer(radial * np.sin(angle), second) + np.outer(heights, up))
    assert _inside(completed.vertices, completed.faces, cavity).mean() < 0.1
    # ... while the solid still holds the outer millimetre of the wall facing the sensor.
    toward = -centre - up * float(-centre @ up)
    toward /= np.linalg.norm(toward)
    wall = centre + 0.039 * toward + np.outer(np.linspace(0.03, 0.08, 6), up)
    assert _inside(completed.vertices, completed.faces, wall).mean() > 0.6


def _lying_cylinder_points(rng, radius, length, count=16000):
    """Return the visible points of a cylinder lying along x on z = 0 (side and ends)."""
    side = int(count * 0.85)
    angle = rng.uniform(0.0, 2.0 * np.pi, side)
    x = rng.uniform(-length / 2, length / 2, side)
    normals = np.stack([np.zeros(side), np.cos(angle), np.sin(angle)], axis=1)
    points = np.stack([x, radius * normals[:, 1], radius + radius * normals[:, 2]], axis=1)
    ends = count - side
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, ends))
    t = rng.uniform(0.0, 2.0 * np.pi, ends)
    sign = np.where(rng.uniform(size=ends) < 0.5, -1.0, 1.0)
    caps = np.stack([sign * length / 2, r * np.cos(t), radius + r * np.sin(t)], axis=1)
    cap_normals = np.stack([sign, np.zeros(ends), np.zeros(ends)], axis=1)
    return visible(np.concatenate([points, caps]), np.concatenate([normals, cap_normals]))


def test_a_lying_cylinder_gets_grasps_whose_far_pad_lies_on_its_hidden_side():
    rng = np.random.default_rng(8)
    radius, length = 0.018, 0.12
    body = _lying_cylinder_points(rng, radius, length)
    body = body[body[:, 2] > MIN_HEIGHT]
    table = table_points(rng)
    table = table[~((np.abs(table[:, 0]) < length / 2 + 0.004)
                    & (np.abs(table[:, 1]) < radius + 0.004))]
    cloud = PointCloud.from_array(np.concatenate([table, body]), VIEWPOINT)
    planned = plan_cloud(cloud, load_gripper())
    assert len(planned.plans) == 1
    plan = planned.plans[0]
    assert plan.grasps, plan.error or plan.result.counts
    axis_point = np.array([0.0, 0.0, radius])
    hidden = 0
    for grasp in plan.grasps:
        for contact in grasp.contacts:
            offset = np.asarray(contact.centroid) - axis_point
            # On the cylinder's side within the sampling error (points 2-3 mm apart after
            # the voxel grid), not on a shadow wall or inside the solid.
            assert abs(np.hypot(offset[1], offset[2]) - radius) < 0.003
            assert abs(offset[0]) < length / 2
            normal = np.array([0.0, offset[1], offset[2]]) / np.hypot(offset[1], offset[2])
            hidden += int(normal @ (VIEWPOINT - contact.centroid) < 0.0)
    # The far pads land on the side the sensor did not see, predicted by the fitted quadric.
    assert hidden >= len(plan.grasps) // 2


def test_a_thin_flat_box_stands_straight_down_from_what_is_seen_of_it():
    # A box 80 x 20 x 15 mm lying on the table, seen from 45 degrees above its -y side, as the
    # segmentation leaves it: nothing below 8 mm. Along the lines of sight the unseen foot of
    # the near side would be cut away (the wall from the lowest seen points, 8 mm up, slants
    # 8 mm in under the box); the box stands straight down to the table instead.
    rng = np.random.default_rng(12)
    size = np.array([0.08, 0.02, 0.015])
    points = box_points(rng, (0.0, 0.0), size, count=12000)
    completed = complete(points[points[:, 2] > MIN_HEIGHT], VIEWPOINT, TABLE)
    mesh = trimesh.Trimesh(completed.vertices, completed.faces, process=False)
    assert abs(mesh.volume) == pytest.approx(np.prod(size), rel=0.1)
    xs = (-0.03, -0.01, 0.01, 0.03)
    for y in (-1.0, 1.0):
        foot = np.array([[x, y * (size[1] / 2 - 0.002), 0.002] for x in xs])
        beside = np.array([[x, y * (size[1] / 2 + 0.003), 0.002] for x in xs])
        assert _inside(completed.vertices, completed.faces, foot).all()
        assert not _inside(completed.vertices, completed.faces, beside).any()
    # Its long sides are walls a level pad can press: faces within 15 degrees of vertical
    # cover the seen sides' area, 2 x 80 x 15 mm, within a quarter.
    level = np.abs(mesh.face_normals[:, 2]) < np.sin(np.radians(15.0))
    sides = np.abs(mesh.face_normals[:, 1]) > 0.9
    assert mesh.area_faces[level & sides].sum() == pytest.approx(
        2.0 * size[0] * size[2], rel=0.25)


def test_a_thin_flat_box_seen_from_above_gets_grasps_across_it_clear_of_the_table():
    # The sensor 0.6 m straight above sees the box's top alone (its sides edge-on): the pads
    # land on unseen sides, next to the seen top, whose normals point up, at 90 degrees to
    # the pads' push.
    rng = np.random.default_rng(13)
    size = np.array([0.08, 0.02, 0.015])
    viewpoint = np.array([0.0, 0.0, 0.6])
    body = box_points(rng, (0.0, 0.0), size, count=12000)
    body = body[body[:, 2] > size[2] - 1e-9]
    table = table_points(rng)
    table = table[~((np.abs(table[:, 0]) < size[0] / 2 + 0.004)
                    & (np.abs(table[:, 1]) < size[1] / 2 + 0.004))]
    gripper = load_gripper('robotiq_2f85')
    planned = plan_cloud(PointCloud.from_array(np.concatenate([table, body]), viewpoint),
                         gripper)
    plan = planned.plans[0]
    assert plan.grasps, plan.error or plan.result.counts
    for grasp in plan.grasps:
        rotation = np.asarray(grasp.rotation)
        # Every part of the gripper at the grasp lies above the table z = 0.
        corners = np.concatenate([np.asarray(part).reshape(-1, 3) for part in
                                  gripper_boxes(gripper, grasp.opening_width)])
        assert (corners @ rotation.T + grasp.position)[:, 2].min() >= 0.0
        # The pads close across the box's 20 mm (not along its 80 mm), on its long sides; the
        # visible side's smoothing pulls its open border in by 1-2 mm (docs/clouds.md).
        assert abs(rotation[1, 1]) > 0.9
        assert size[1] - 0.0045 < grasp.opening_width < size[1] + 0.002
        for contact in grasp.contacts:
            assert abs(abs(contact.centroid[1]) - size[1] / 2) < 0.003
            assert 0.0 < contact.centroid[2] < size[2]


def test_a_clipped_depth_keeps_the_seen_side_of_the_fit():
    # A sphere of radius r seen from one side: the fit of its visible cap is an ellipsoid as
    # wide but 1.5 r deep along the line of sight, whose near side lies on the cap (the depth
    # is what one view fixes badly). The prediction clips the unseen depth to r; the solid must
    # then be the sphere: its near side still on the seen cap, its far side at the sphere's.
    radius, depth = 0.036, 0.054
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    center = np.array([0.0, 0.0, radius])
    view = center - VIEWPOINT
    distance = float(np.linalg.norm(view))
    view /= distance
    normals = np.asarray(sphere.face_normals)
    cap = np.flatnonzero(normals @ -view > np.cos(np.radians(50.0)))
    mesh = SimpleNamespace(vertices=np.asarray(sphere.vertices) + center,
                           faces=np.asarray(sphere.faces))
    side = np.cross(view, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    rotation = np.column_stack([view, side, np.cross(view, side)])
    region = SimpleNamespace(surface_type=SurfaceType.ELLIPSOID, face_indices=cap,
                             semi_axes=np.array([depth, radius, radius]), rotation=rotation,
                             center=center + view * (depth - radius))
    solid = predicted_solid(region, mesh, view)
    assert solid[0] == pytest.approx([radius, radius, radius])
    entry, exit_ = _interval(region, *solid, VIEWPOINT, view[None, :])
    assert entry[0] == pytest.approx(distance - radius, abs=1e-9)
    assert exit_[0] == pytest.approx(distance + radius, abs=1e-9)


def _rounded_plate(length, width, height, radius):
    """Return (vertices, faces) of a plate whose edges are rounded by ``radius`` (m)."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=radius).vertices
    centres = [(sx * (length / 2 - radius), sy * (width / 2 - radius), z)
               for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for z in (radius, height - radius)]
    hull = trimesh.convex.convex_hull(np.concatenate([ball + c for c in centres]))
    return np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64)


@pytest.mark.parametrize('seed', [1, 4])
def test_a_thin_plate_with_rounded_edges_keeps_its_foot_and_gets_level_grasps(seed):
    from quadgrasp_core.presentation.rendering import gripper_boxes
    # A plate 100 x 20 x 12 mm whose long edges are rounded by 5 mm (a blade's or a handle's
    # section) lying on the table: its vertical sides span 5-7 mm above it, below the
    # segmentation's min_height (8 mm). Cut there, it was seen 14-19 mm wide and its normals
    # within 8 mm of every contact blended the top with the sides: no grasp held it.
    vertices, faces = _rounded_plate(0.1, 0.02, 0.012, 0.005)
    scene = synthetic.render_scene([('plate', vertices, faces)], seed=seed)
    support = SupportPlane.from_coefficients(scene.support_plane)
    gripper = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5,
                                                          grip_force=10.0)
    planned = plan_cloud(PointCloud.from_array(scene.points), gripper)
    assert len(planned.plans) == 1
    plan = planned.plans[0]
    truth = trimesh.Trimesh(scene.objects[0].vertices, scene.objects[0].faces, process=False)
    points = plan.object.points
    heights = support.signed_distances(points)
    # The foot band (4-8 mm) joined the plate: its seen points there lie on the plate (within
    # the voxel's half diagonal and the depth noise), none on the table beside it.
    foot = heights < MIN_HEIGHT
    assert foot.sum() >= 10
    assert np.abs(trimesh.proximity.signed_distance(truth, points[foot])).max() < 0.004
    assert heights.min() >= SegmentationParams().foot_height
    assert plan.grasps, plan.error or plan.result.counts
    # The plate's long axis and the table's normal in the camera frame.
    placed = scene.objects[0].vertices
    spread = placed - placed.mean(axis=0)
    long_axis = np.linalg.svd(spread, full_matrices=False)[2][0]
    up = support.normal_vector
    best = plan.grasps[0]
    rotation = np.asarray(best.rotation)
    closing = rotation[:, 1]
    # The pads close level, across the 20 mm (not along the 100 mm), on its sides: the first
    # touch spans the plate's width at the pads' height (15-20 mm on the rounded section).
    assert abs(closing @ up) < np.sin(np.radians(20.0))
    assert abs(closing @ long_axis) < 0.5
    assert 0.014 < best.opening_width < 0.022
    for grasp in plan.grasps:
        corners = np.concatenate([np.asarray(part).reshape(-1, 3) for part in
                                  gripper_boxes(gripper, grasp.opening_width)])
        assert support.signed_distances(corners @ np.asarray(grasp.rotation).T
                                        + grasp.position).min() >= 0.0
    with pytest.raises(ParameterError, match='foot_height'):
        SegmentationParams(foot_height=0.009)


def test_a_cylinder_seen_grazing_at_its_silhouette_casts_no_shadow_as_a_neighbour():
    # An upright cylinder of 40 mm radius with 1 mm of sensor noise: the points at its
    # silhouette (its sides as the sensor sees them, its far rim over the cap) lie a little
    # outside the fitted cylinder, their rays missing it. The solid ends at them: as a
    # neighbour the cylinder occupies its own volume, not wedges of shadow down to the table
    # behind each of those points (which took 11-17 cm behind it, where the grasps of an
    # object it half hides reach).
    rng = np.random.default_rng(1)
    radius, height = 0.04, 0.12
    points = cylinder_points(rng, (0.0, 0.0), radius, height, count=16000)
    points = points + rng.normal(0.0, 0.001, points.shape)
    completed = complete(points[points[:, 2] > MIN_HEIGHT], VIEWPOINT, TABLE)
    assert [r.surface_type for r in completed.confident] == [SurfaceType.ELLIPTIC_CYLINDER]
    occupied = completed.occupied
    # Distance outside the true solid (closed form for an upright cylinder on z = 0).
    outside = (np.maximum(np.hypot(occupied[:, 0], occupied[:, 1]) - radius, 0.0)
               + np.maximum(occupied[:, 2] - height, 0.0))
    assert outside.max() < 0.005
    # Beside a box (nothing predicts its far side) the shadow stays occupied: see
    # test_a_flat_box_is_completed_to_its_footprint_not_to_its_shadow.


def _lying_frustum_points(rng, small, large, length, count=16000, noise=0.0005):
    """Return the visible points of a frustum lying along x, axis at z = large (side, ends)."""
    side = int(count * 0.85)
    angle = rng.uniform(0.0, 2.0 * np.pi, side)
    x = rng.uniform(-length / 2, length / 2, side)
    radius = small + (large - small) * (x / length + 0.5)
    normals = np.stack([np.full(side, (small - large) / length), np.cos(angle),
                        np.sin(angle)], axis=1)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    points = np.stack([x, radius * np.cos(angle), large + radius * np.sin(angle)], axis=1)
    ends = count - side
    sign = np.where(rng.uniform(size=ends) < 0.5, -1.0, 1.0)
    r = np.where(sign < 0.0, small, large) * np.sqrt(rng.uniform(0.0, 1.0, ends))
    t = rng.uniform(0.0, 2.0 * np.pi, ends)
    caps = np.stack([sign * length / 2, r * np.cos(t), large + r * np.sin(t)], axis=1)
    cap_normals = np.stack([sign, np.zeros(ends), np.zeros(ends)], axis=1)
    points = np.concatenate([points, caps])
    points += rng.normal(0.0, noise, points.shape)
    return visible(points, np.concatenate([normals, cap_normals]))


def test_a_lying_slightly_tapered_cylinder_predicts_its_far_side_as_a_cylinder():
    # A frustum of radii 30 and 33 mm, 100 mm long, lying across the line of sight (seen
    # from 45 degrees): its visible side fits an ellipsoid some 1.7 m long (or a
    # hyperboloid), which no rule lets predict; its cross-sections change by 0.02 mm along
    # the seen part, so it is the cylinder it approximates, of the circle through the seen
    # side. The far side, which stood straight down from the far silhouette (9 mm inside the
    # true surface at the axis' height, 0.29 r), is then predicted.
    rng = np.random.default_rng(0)
    small, large, length = 0.030, 0.033, 0.1
    points = _lying_frustum_points(rng, small, large, length)
    completed = complete(points[points[:, 2] > MIN_HEIGHT], VIEWPOINT, TABLE)
    assert [r.surface_type for r in completed.confident] == [SurfaceType.ELLIPTIC_CYLINDER]
    radius = completed.confident[0].semi_axes[0]
    assert small - 0.002 < radius < large + 0.002
    x = np.linspace(-0.03, 0.03, 7)
    far = small + (large - small) * (x / length + 0.5)
    # At the axis' height on the hidden far side: 4 mm inside the surface is solid, 6 mm
    # outside it is not (closed form of the frustum).
    inner = np.stack([x, far - 0.004, np.full(7, large)], axis=1)
    outer = np.stack([x, far + 0.006, np.full(7, large)], axis=1)
    assert _inside(completed.vertices, completed.faces, inner).all()
    assert not _inside(completed.vertices, completed.faces, outer).any()
    volume = np.pi / 3.0 * length * (small ** 2 + small * large + large ** 2)
    assert abs(trimesh.Trimesh(completed.vertices, completed.faces, process=False).volume) \
        == pytest.approx(volume, rel=0.06)


def _recessed_can_points(rng, radius, length, depth, centre_x, count=20000, noise=0.0005):
    """Return the visible points of a can lying along x whose +x lid is sunk by ``depth``."""
    side = int(count * 0.75)
    angle = rng.uniform(0.0, 2.0 * np.pi, side)
    x = centre_x + rng.uniform(-length / 2, length / 2, side)
    normals = [np.stack([np.zeros(side), np.cos(angle), np.sin(angle)], axis=1)]
    points = [np.stack([x, radius * np.cos(angle), radius + radius * np.sin(angle)], axis=1)]
    inner, end = radius - 0.003, centre_x + length / 2
    lid = (count - side) // 2
    r = inner * np.sqrt(rng.uniform(0.0, 1.0, lid))
    t = rng.uniform(0.0, 2.0 * np.pi, lid)
    points.append(np.stack([np.full(lid, end - depth), r * np.cos(t), radius + r * np.sin(t)],
                           axis=1))
    normals.append(np.tile([1.0, 0.0, 0.0], (lid, 1)))
    wall = count - side - lid
    t = rng.uniform(0.0, 2.0 * np.pi, wall)
    points.append(np.stack([rng.uniform(end - depth, end, wall), inner * np.cos(t),
                            radius + inner * np.sin(t)], axis=1))
    normals.append(-np.stack([np.zeros(wall), np.cos(t), np.sin(t)], axis=1))
    points = np.concatenate(points)
    points += rng.normal(0.0, noise, points.shape)
    return visible(points, np.concatenate(normals))


def test_a_lying_can_with_a_sunk_lid_keeps_its_solid_behind_the_side():
    # A can of 33 mm radius lying across the line of sight, its lid sunk 4 mm inside the rim
    # and turned towards the sensor: the lid's points lie deep inside the fitted cylinder, so
    # it is hollow, its cavity the 4 mm behind the rim. A ray through the side nearly
    # perpendicular to the axis meets the cavity's cylinder but not its slab: it does not
    # enter it. Taking that ray's entry into the cylinder for one into the cavity cut most
    # of the backs short (16-28 % of the volume was left).
    rng = np.random.default_rng(0)
    radius, length = 0.033, 0.1
    points = _recessed_can_points(rng, radius, length, 0.004, -0.09)
    completed = complete(points[points[:, 2] > MIN_HEIGHT], VIEWPOINT, TABLE)
    assert [r.surface_type for r in completed.confident] == [SurfaceType.ELLIPTIC_CYLINDER]
    volume = abs(trimesh.Trimesh(completed.vertices, completed.faces, process=False).volume)
    assert volume == pytest.approx(np.pi * radius ** 2 * length, rel=0.15)
    # Its middle, on the axis, is solid.
    assert _inside(completed.vertices, completed.faces, [[-0.09, 0.0, radius]]).all()
