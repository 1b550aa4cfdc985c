"""Surface postures: sampled points, thickness rays, pads closing from the open gripper."""

import numpy as np
import pytest
from quadgrasp_core.grasping.candidates import postures
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import gripper_rotation, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import lowest_support_plane, Scene

GRIPPER = load_gripper('robotiq_2f85')
MAJOR, MINOR = 0.04, 0.012  # the built-in torus: tube centre circle and tube radius, metres


def test_thickness_is_the_chord_of_the_material():
    # A box 60 x 80 x 120 mm: from a face's centroid inward the material is the box's size
    # along that face's normal; a sphere of radius r: 2 r through the centre.
    box = GraspableObject.from_mesh(*shapes.box((0.06, 0.08, 0.12)))
    mesh = box.mesh
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = mesh.face_normals / np.linalg.norm(mesh.face_normals, axis=1)[:, None]
    depth = postures.surface_thickness(box.scene, centroids, normals)
    expected = np.abs(normals) @ np.array([0.06, 0.08, 0.12])
    np.testing.assert_allclose(depth, expected, atol=1e-6)
    radius = 0.03
    ball = GraspableObject.from_mesh(*shapes.sphere(radius=radius, subdivisions=4))
    top = np.array([[0.0, 0.0, ball.mesh.vertices[:, 2].max()]])
    chord = postures.surface_thickness(ball.scene, top, np.array([[0.0, 0.0, 1.0]]))
    assert chord[0] == pytest.approx(2.0 * top[0, 2], abs=1e-6)


def test_surface_points_start_nearest_the_anchor_and_stay_a_pad_width_apart():
    graspable = GraspableObject.from_mesh(*shapes.builtin_object('can'))
    mesh = graspable.mesh
    anchor = graspable.torque_reference
    for region in graspable.regions:
        points, normals = postures.surface_points(region, GRIPPER, mesh, anchor)
        assert 1 <= len(points) <= postures.SURFACE_POINTS
        centroids = mesh.vertices[mesh.faces[np.asarray(region.face_indices)]].mean(axis=1)
        # The first point is the region's face centroid nearest the anchor (brute force).
        nearest = centroids[np.argmin(np.linalg.norm(centroids - anchor, axis=1))]
        assert np.linalg.norm(points[0] - anchor) == pytest.approx(
            np.linalg.norm(nearest - anchor), abs=1e-12)
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2)
        assert np.all(gaps[np.triu_indices(len(points), 1)] >= GRIPPER.pad_width - 1e-12)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)


def test_pads_from_the_open_gripper_close_on_the_tube_of_a_ring():
    # The closing line through the ring's outer equator runs through the tube (24 mm), the
    # hole (56 mm) and the other side of the ring: from outside the whole mesh the far pad
    # lands on the far side (104 mm apart); from the open gripper centred on the tube, on
    # the tube's inner side. That side is concave across the pad (its width runs along the
    # ring), so the flat pad touches it at its edges, half a pad width off the line:
    # width (R + r) - sqrt((R - r)^2 - (pad_width / 2)^2) = 26.2 mm.
    graspable = GraspableObject.from_mesh(*shapes.torus())
    geometry = graspable.geometry
    closing = np.array([-1.0, 0.0, 0.0])
    rotation = gripper_rotation(closing, np.array([0.0, 0.0, -1.0]))
    centre = np.array([[MAJOR, 0.0, 0.0]])
    far = geometry.close_pads(GRIPPER, centre, rotation[None])
    near = geometry.close_pads(GRIPPER, centre, rotation[None],
                               reaches=[0.5 * GRIPPER.max_opening])
    assert far['width'][0] == pytest.approx(2.0 * (MAJOR + MINOR), abs=1e-3)
    inner = np.sqrt((MAJOR - MINOR) ** 2 - (0.5 * GRIPPER.pad_width) ** 2)
    assert near['width'][0] == pytest.approx(MAJOR + MINOR - inner, abs=5e-4)


def test_the_ring_on_a_table_is_grasped_across_its_tube_from_above():
    vertices, faces = shapes.torus()
    graspable = GraspableObject.from_mesh(vertices, faces)
    plane = lowest_support_plane(vertices)
    result = plan_grasps(Scene.of(graspable, plane), GRIPPER)
    assert result.grasps, result.counts
    for grasp in result.grasps:
        # Across the tube (its diameter, up to the 2.2 mm by which the concave inner side
        # comes closer at the pad's edges) with the grasp centre over the tube's centre
        # circle, one finger in the hole.
        assert 2.0 * MINOR - 1e-3 <= grasp.opening_width <= 2.0 * MINOR + 3e-3
        assert np.hypot(*grasp.position[:2]) == pytest.approx(MAJOR, abs=0.004)
        pads = [grasp.position + s * 0.5 * grasp.opening_width * grasp.rotation[:, 1]
                for s in (-1.0, 1.0)]
        radii = sorted(np.hypot(*p[:2]) for p in pads)
        assert radii[0] == pytest.approx(MAJOR - MINOR, abs=0.004)
        assert radii[1] == pytest.approx(MAJOR + MINOR, abs=0.004)
        # From above: top-down or tilted 45 degrees (from the most downward direction
        # perpendicular to a closing axis a few degrees off horizontal).
        assert grasp.rotation[2, 2] <= -np.cos(np.radians(50.0))
        assert grasp.support_clearance >= GRIPPER.support_clearance - 1e-9


def test_without_surface_postures_the_ring_gets_no_grasp():
    # The paper's postures sit at the torus's centre, in its hole: none closes on the tube.
    graspable = GraspableObject.from_mesh(*shapes.torus())
    result = plan_grasps(graspable, GRIPPER, PlanParams(surface_postures=False))
    assert result.grasps == []
    assert plan_grasps(graspable, GRIPPER).grasps
