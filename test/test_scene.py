"""scene.Scene, Obstacle and SupportPlane: validation, content keys, obstacles in the samples."""

import dataclasses
import math
import time
import types

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError, PlanningTimeout
from quadgrasp_core.grasping import approach
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.selection import ranking, robustness, weight
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import Obstacle, Scene, SupportPlane
import trimesh

GRIPPER = load_gripper('robotiq_2f85')
TABLE = SupportPlane((0.0, 0.0, 1.0), 0.0)


@pytest.fixture(scope='module')
def box():
    return GraspableObject.from_mesh(*shapes.box((0.04, 0.12, 0.12)), name='box')


def _cube(centre, size):
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation(centre)
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


@pytest.mark.parametrize('make, words', [
    (lambda g: Scene(()), 'at least one object'),
    (lambda g: Scene((g, 'mesh')), 'scene object 1 must be an objects.GraspableObject'),
    (lambda g: Scene.of(np.zeros((3, 3))), 'GraspableObject'),
    (lambda g: Scene.of(g, support=(0.0, 0.0, 1.0, 0.0)), 'SupportPlane or None'),
    (lambda g: Scene.of(g, support=SupportPlane((0.0, 0.0, 0.0), 0.5)), 'normal'),
    (lambda g: Scene.of(g, support=SupportPlane((math.nan, 0.0, 1.0), 0.0)), 'finite'),
    (lambda g: Scene.of(g, obstacles=[(np.full((3, 3), np.nan), [[0, 1, 2]])]),
     'obstacle mesh: .*NaN'),
    (lambda g: Scene.of(g, obstacles=[(np.eye(3), [[0, 1, 5]])]), 'obstacle mesh: .*range'),
    (lambda g: Scene.of(g, obstacles=[(np.eye(3)[:, :2], [[0, 1, 2]])]),
     'obstacle mesh: .*shape'),
    (lambda g: Scene.of(g, obstacles=[np.eye(3)]), 'obstacle 0 must be an Obstacle'),
    (lambda g: Scene.of(g, obstacles=Obstacle(np.eye(3), [[0, 1, 2]])), 'a sequence'),
    (lambda g: Scene((g,), target=1), 'target must be an index in \\[0, 0\\]'),
    (lambda g: Scene((g,), target=True), 'target'),
])
def test_bad_scenes_are_rejected_with_the_reason(box, make, words):
    with pytest.raises(ParameterError, match=words):
        make(box)


def test_the_key_is_the_content(box):
    wall = _cube((0.1, 0.0, 0.06), (0.01, 0.1, 0.1))
    again = GraspableObject.from_mesh(*shapes.box((0.04, 0.12, 0.12)))
    assert again is not box and again.digest == box.digest
    scene = Scene.of(box, TABLE, [wall])
    same = Scene.of(again, SupportPlane((0.0, 0.0, 2.0), 0.0), (Obstacle(*wall),))
    assert scene == same and hash(scene) == hash(same) and scene.key == same.key
    assert scene.obstacles == (Obstacle(*wall),) and scene.graspable is box
    assert scene != Scene.of(box, obstacles=[wall])
    assert scene != Scene.of(box, TABLE)
    moved = (wall[0] + [0.001, 0.0, 0.0], wall[1])
    assert scene != Scene.of(box, TABLE, [moved])


def test_the_other_objects_are_obstacles_of_the_target(box):
    other = GraspableObject.from_mesh(*shapes.sphere())
    wall = Obstacle(*_cube((0.1, 0.0, 0.06), (0.01, 0.1, 0.1)))
    scene = Scene((box, other), obstacles=(wall,))
    assert scene.graspable is box
    assert scene.collision_geometries() == (wall.geometry, other.geometry)
    assert Scene((box, other), target=1).collision_geometries() == (box.geometry,)
    assert Scene.of(box).collision_geometries() == ()


def _finger_side_obstacle(grasp, gap):
    """
    Return a box beside the +y finger of ``grasp``, ``gap`` metres beyond its +x side.

    Gripper frame: x from finger_width / 2 + gap, 5 mm thick; y over the finger (outside the
    object, whose face the pad touches at opening / 2); z from 15 mm above the palm face past
    the fingertip, so neither the palm nor the approach corridor reaches it.
    """
    half = 0.5 * grasp.opening_width
    lo = np.array([0.5 * GRIPPER.finger_width + gap, half + 0.0005, GRIPPER.palm_z + 0.015])
    hi = np.array([lo[0] + 0.005, half + GRIPPER.finger_thickness + 0.01,
                   GRIPPER.fingertip_z + 0.01])
    vertices, faces = _cube(0.5 * (lo + hi), hi - lo)
    rotation = np.asarray(grasp.rotation)
    return Obstacle(vertices @ rotation.T + grasp.position, faces)


def test_obstacles_reach_the_robustness_samples(box):
    # Only position noise: a sample moves the gripper rigidly (re-centred along its closing
    # axis y only), so its +y finger meets the obstacle exactly when the sample's offset along
    # the gripper's x axis exceeds the gap (the obstacle covers the finger in y and z).
    params = PlanParams(mass=0.05, robust_samples=64, position_sigma=0.002, angle_sigma=0.0,
                        friction_sigma=0.0, gravity_cone=0.0, robust_candidates=0,
                        max_grasps=1000, keep_twins=True, min_separation=0.0)
    grasps = plan_grasps(box, GRIPPER, params).grasps
    grasp = next(g for g in grasps if abs(np.asarray(g.rotation)[0, 1]) > 0.999
                 and abs(np.asarray(g.rotation)[2, 2]) > 0.999)  # across x, from above
    gap = 0.001
    scene = Scene.of(box, obstacles=[_finger_side_obstacle(grasp, gap)])
    context = weight.weight_context(box, params)
    standoff = approach.standoff_of(GRIPPER, params)
    # The nominal grasp is clear of the obstacle: the selection keeps it.
    assert not approach.grasps_meet(scene.collision_geometries(), GRIPPER, [grasp.position],
                                    [grasp.rotation], [grasp.opening_width], standoff,
                                    GRIPPER.pregrasp_clearance)[0]
    free, = robustness.robustness([grasp], Scene.of(box), GRIPPER, params, context)
    near, = robustness.robustness([grasp], scene, GRIPPER, params, context)
    far_scene = Scene.of(box, obstacles=[_finger_side_obstacle(grasp, 1.0)])
    far, = robustness.robustness([grasp], far_scene, GRIPPER, params, context)
    offsets = robustness.sample_perturbations(grasp, params)[0]
    along = offsets @ np.asarray(grasp.rotation)[:, 0]
    assert free == 1.0 and far == 1.0
    # Samples within 0.2 mm of the boundary may go either way (the finger box's round-off).
    hits = len(along) * (1.0 - near)
    assert np.sum(along > gap + 2e-4) <= hits <= np.sum(along > gap - 2e-4)
    assert 0.1 < 1.0 - near < 0.5  # P(offset > sigma / 2) = 0.31


def test_obstacle_check_batches_answer_as_one_call_and_honour_the_deadline(box):
    # The selection's obstacle check runs approach.grasps_meet in batches (errors.in_batches);
    # whatever the batches, each grasp gets the answer of one call over all of them, and a
    # deadline already passed stops it with the stage named.
    params = PlanParams(mass=0.05, robust_candidates=0, max_grasps=1000, keep_twins=True,
                        min_separation=0.0)
    found = plan_grasps(box, GRIPPER, params).candidates  # every feasible candidate
    # ... and the same poses 2 cm higher and lower: more grasps than two batches.
    grasps = [dataclasses.replace(g, position=np.asarray(g.position) + (0.0, 0.0, dz))
              for dz in (-0.02, 0.0, 0.02) for g in found]
    wall = Obstacle(*_cube((0.0, 0.0, 0.075), (0.2, 0.2, 0.01)))  # a lid 1.5 cm over the top
    scene = Scene.of(box, obstacles=[wall])
    standoff = approach.standoff_of(GRIPPER, params)
    positions = np.array([g.position for g in grasps])
    rotations = np.array([g.rotation for g in grasps])
    widths = np.array([g.opening_width for g in grasps])
    expected = approach.grasps_meet(scene.collision_geometries(), GRIPPER, positions, rotations,
                                    widths, standoff, GRIPPER.pregrasp_clearance)
    assert len(grasps) > 2 * ranking.OBSTACLE_BATCH
    assert 0 < expected.sum() < len(grasps)  # the top-down grasps meet the lid
    for end in (math.inf, time.perf_counter() + 1e3):
        stage = types.SimpleNamespace(scene=scene, gripper=GRIPPER, standoff=standoff, end=end)
        kept, met = ranking._obstacle_check(grasps, stage)
        assert kept is grasps and met.tolist() == expected.tolist()
    stage = types.SimpleNamespace(scene=scene, gripper=GRIPPER, standoff=standoff,
                                  end=time.perf_counter() - 1.0)
    with pytest.raises(PlanningTimeout, match='obstacle check'):
        ranking._obstacle_check(grasps, stage)
