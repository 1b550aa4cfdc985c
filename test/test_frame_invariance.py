"""
Frame invariance of the planner: a resting object turned with its table plans alike.

The objects are built-in procedural ones (no ../shared) laid on their side in their most
probable lying resting pose, then turned about the table normal through the centre of mass
in 12 steps of 30 degrees, plus one seeded random rigid motion of object, plane and gravity
together. Every pose is planned from scratch (decomposition included). The shared meshes
(../shared/meshes, skipped when absent) are planned alike in their own resting poses.

Tolerances (docs/postures.md, "Frame-free postures"): the decomposition and the postures
follow the geometry, so the only differences left are checks decided within round-off of
their threshold (a pad grazing the mesh, a finger at the support clearance). Each such flip
is one candidate: measured 0-2 of 80 on the lying bottle, 0 on the others. The candidate
counts may therefore spread by ``max(2, 5 %)``, the grasp counts by one (a flipped candidate
may enter or leave the list), the best epsilon (friction pyramids and pad ray grids turn
with the pads) by 1e-3 relative, the best grasp's robust quality by one of its 16 perturbed
samples. The graspable regions are exact. Before the frames were anchored the lying bottle's
candidates spread 66-83 and its grasps 3-6 over the same poses; the lying elliptic bottle's
candidates 40-60.
"""

import json
import math
import os
import types

import numpy as np
import pytest
from quadgrasp_core.clouds.resting import stable_poses
from quadgrasp_core.decomposition import decompose
from quadgrasp_core.decomposition.meshes import clean_mesh
from quadgrasp_core.grasping.candidates.anchoring import anchored_rotation, Anchors
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.selection.robustness import sample_perturbations
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import Scene, SupportPlane
from scipy.spatial.transform import Rotation
import trimesh

YAWS = 12
SEED = 23
# Candidates may spread by this many, or this fraction of their median when larger.
CANDIDATE_SPREAD = 2
CANDIDATE_SPREAD_RELATIVE = 0.05
GRASP_SPREAD = 1
# The largest epsilon of the returned grasps. The lying bottle's first place is taken by one
# of two postures of the same hold across its body (a table posture and a quadric posture about
# a millimetre apart, epsilons 0.03096 and 0.03129): their continuous qualities tie to
# round-off, so which is returned flips with the frame (5 of 13 poses the one, 8 the other);
# measured 1.0e-2 apart, held to 1.5 %.
EPSILON_RELATIVE = 1.5e-2
# Shared meshes up to this many faces are tested (bunny_genesis, 85k, is left to the bench).
SCAN_FACES = 20000
# The yaws of the scan test, in steps of 360 / YAWS degrees (0, 30, 150, 240): a subset of
# the 12 to keep the test near a minute; all 12 when this environment variable is set (as
# bench/bench_yaw.py plans them).
SCAN_YAW_STEPS = (0, 1, 5, 8)
ALL_YAWS_VARIABLE = 'QUADGRASP_ALL_YAWS'
# Scan regions: counts may differ by this many and labels on at most this fraction of faces.
SCAN_REGION_SPREAD = 1
SCAN_RELABELLED = 0.01
# Scan epsilons: one and the same grasp pose of can_robosuite (its position and axes in the
# object's frame equal) scores 0.086519, 0.086417 and 0.086457 at 0, 60 and 90 degrees, 1.2e-3
# apart, in the epsilon's own computation (not its friction pyramid: 1.1e-3 with 32 edges
# instead of 8), not in the candidates; held to twice that.
SCAN_EPSILON_RELATIVE = 2.5e-3
# An object rests lying when its height is at most this fraction of its largest extent.
LYING_HEIGHT = 0.6


def _rotation(rng):
    return Rotation.random(random_state=rng).as_matrix()


def _yaw(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _lying(name):
    """Return the object's vertices in its most probable pose lower than 0.6 of its length."""
    vertices, faces = shapes.builtin_object(name)
    moved = _rested(vertices, faces)
    extent = np.ptp(moved, axis=0)
    if extent[2] > LYING_HEIGHT * extent.max():
        raise AssertionError(f'{name} has no lying resting pose')
    return moved, faces


def _rested(vertices, faces):
    """Return the vertices in the most probable lying resting pose, else the most probable."""
    transforms, _ = stable_poses(vertices, faces)
    placed = [vertices @ t[:3, :3].T + t[:3, 3] for t in transforms]
    for moved in placed:
        extent = np.ptp(moved, axis=0)
        if extent[2] <= LYING_HEIGHT * extent.max():
            return moved
    return placed[0]


def _scans(directory):
    """Return ``[(name, vertices, faces)]`` of the shared meshes, each in its resting pose."""
    out = []
    for entry in json.loads((directory / 'meshes.json').read_text()):
        if int(entry['faces']) > SCAN_FACES:
            continue
        mesh = trimesh.load(str(directory / entry['file']), force='mesh')
        faces = np.asarray(mesh.faces, dtype=np.int64)
        out.append((entry['name'], _rested(np.asarray(mesh.vertices, dtype=np.float64), faces),
                    faces))
    return out


def _poses():
    out = [(_yaw(2.0 * math.pi * k / YAWS), np.zeros(3)) for k in range(YAWS)]
    rng = np.random.default_rng(SEED)
    out.append((_rotation(rng), rng.uniform(-0.3, 0.3, size=3)))
    return out


def _plan(vertices, faces, rotation, translation):
    return _plan_object(GraspableObject.from_mesh(vertices @ rotation.T + translation, faces),
                        rotation, translation)


def _plan_object(graspable, rotation, translation):
    """Plan an object moved by (rotation, translation) on the table z = 0 moved alike."""
    normal = rotation @ np.array([0.0, 0.0, 1.0])
    plane = SupportPlane(tuple(normal), -float(normal @ translation))
    hand = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5,
                                                       grip_force=20.0)
    return plan_grasps(Scene.of(graspable, plane), hand, PlanParams())


def _assert_alike(plans, name, region_spread=0, epsilon_relative=EPSILON_RELATIVE):
    """Assert the plans of one object's poses agree within the module's tolerances."""
    regions = [len(p.graspable_regions) for p in plans]
    assert max(regions) - min(regions) <= region_spread, (name, regions)
    candidates = [len(p.candidates) for p in plans]
    allowed = max(CANDIDATE_SPREAD, CANDIDATE_SPREAD_RELATIVE * float(np.median(candidates)))
    assert max(candidates) - min(candidates) <= allowed, (name, candidates)
    grasps = [len(p.grasps) for p in plans]
    assert max(grasps) - min(grasps) <= GRASP_SPREAD, (name, grasps)
    if not all(grasps):
        assert not any(grasps), (name, grasps)
        return
    epsilon = [max(g.epsilon for g in p.grasps) for p in plans]
    assert max(epsilon) - min(epsilon) <= epsilon_relative * max(epsilon), (name, epsilon)
    best = [p.grasps[0].quality for p in plans]
    assert max(best) - min(best) <= 1.0 / PlanParams().robust_samples + 1e-12, (name, best)


@pytest.mark.parametrize('name', ['bottle', 'elliptic_bottle'])
def test_plans_do_not_depend_on_yaw_or_rigid_motion(name):
    vertices, faces = _lying(name)
    _assert_alike([_plan(vertices, faces, r, t) for r, t in _poses()], name)


def test_noisy_surface_merges_alike_in_any_frame():
    # A noisy ellipsoid (5120 faces, 0.2 mm noise: as rough as a scan) clusters the same,
    # merge for merge, after three random rigid motions: the merge costs are computed in each
    # union's own frame (docs/decomposition.md, "Frame-free merge costs"). With the moments
    # summed about the object's centre the trees parted at merge 259-323 of 5119.
    sphere = trimesh.creation.icosphere(subdivisions=4)
    rng = np.random.default_rng(SEED)
    vertices = sphere.vertices * [0.05, 0.03, 0.02]
    vertices = vertices + rng.normal(scale=2e-4, size=vertices.shape)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    first = decompose(vertices, faces).hierarchy
    for _ in range(3):
        moved = vertices @ _rotation(rng).T + rng.uniform(-1.0, 1.0, size=3)
        tree = decompose(moved, faces).hierarchy
        np.testing.assert_array_equal(tree.left, first.left)
        np.testing.assert_array_equal(tree.right, first.right)
        np.testing.assert_allclose(tree.cost, first.cost, rtol=1e-6)


def test_scan_plans_do_not_depend_on_yaw(shared_meshes_dir):
    """
    Plan every shared mesh in its resting pose at 4 of the 12 yaws and after a rigid motion.

    All 12 yaws with ``QUADGRASP_ALL_YAWS=1``. The decomposition first: its merge costs are
    computed in each union's own frame (docs/decomposition.md, "Frame-free merge costs"), so
    they differ between frames only by round-off relative to the clusters' own moments (about
    1e-15), against the rounding of the costs to steps of 6e-8: a cost crosses a step with
    probability about 3e-8 per evaluation, 2e-3 per 16k-face clustering. Measured: the same
    merge tree at all 12 yaws and the rigid motion for all 11 meshes. A crossing would reorder
    two merges of equal cost up to 6e-8, which changes which of two clusters takes the faces
    along one seam: the region counts may differ by one and the labels on 1 % of the faces.
    With the moments summed about the object's centre, ycb_master_chef_can had 13-16 regions
    over these 5 poses (the trees parting at merge 120-260 of 16378). On the same regions the
    candidates, grasps and qualities are held to the tolerances of the built-in objects (the
    module docstring: flips of checks at their thresholds, one robust sample of 16), the
    epsilons to ``SCAN_EPSILON_RELATIVE`` (a frame dependence in the metric). Measured
    over all 12 yaws and the rigid motion (bench/results/yaw.md, 10 and 20 N): the candidates
    and the best quality of every mesh did not move; the grasps moved only on ycb_scissors at
    10 N (1-2: the grip-force check drops one at 4 poses).
    """
    steps = range(YAWS) if os.environ.get(ALL_YAWS_VARIABLE) else SCAN_YAW_STEPS
    poses = [p for k, p in enumerate(_poses()) if k in steps or k == YAWS]
    for name, vertices, faces in _scans(shared_meshes_dir):
        labels, plans = [], []
        for rotation, translation in poses:
            graspable = GraspableObject.from_mesh(vertices @ rotation.T + translation, faces)
            labels.append(graspable.decomposition.face_labels)
            plans.append(_plan_object(graspable, rotation, translation))
        counts = [int(lab.max()) + 1 for lab in labels]
        assert max(counts) - min(counts) <= SCAN_REGION_SPREAD, (name, counts)
        for other in labels[1:]:
            assert np.mean(other != labels[0]) <= SCAN_RELABELLED, name
        _assert_alike(plans, name, SCAN_REGION_SPREAD, SCAN_EPSILON_RELATIVE)


def test_scale_is_the_box_diagonal_in_any_frame():
    # A box's surface has its principal axes along its edges: the scale is its diagonal
    # sqrt(a^2 + b^2 + c^2) however it is turned (the axis-aligned box of a turned box is
    # larger).
    vertices, faces = shapes.box()
    extent = np.ptp(vertices, axis=0)
    rotation = _rotation(np.random.default_rng(SEED))
    mesh = clean_mesh(vertices @ rotation.T + 0.1, faces)
    assert mesh.scale == pytest.approx(float(np.linalg.norm(extent)), rel=1e-9)
    assert np.linalg.norm(np.ptp(mesh.vertices, axis=0)) > 1.05 * mesh.scale


@pytest.mark.parametrize('start', [0.0, 0.3, 1.1, 2.5])
def test_round_section_axes_turn_onto_the_support_normal(start):
    # A lying round cylinder along x: whatever angle the fit's section axes start at, r1
    # becomes the table normal and r2 = r3 x r1 the horizontal across the axis.
    axis = np.array([1.0, 0.0, 0.0])
    c, s = math.cos(start), math.sin(start)
    r1 = np.array([0.0, c, s])
    rotation = np.column_stack([r1, np.cross(axis, r1), axis])
    up = np.array([0.0, 0.0, 1.0])
    anchors = Anchors(up=up, axes=(), signed=())
    out = anchored_rotation(rotation, np.array([0.02, 0.0201, np.inf]), anchors.directions())
    assert np.allclose(out[:, 0], up, atol=1e-12)
    assert np.allclose(np.abs(out[:, 2]), axis, atol=1e-12)
    assert np.allclose(np.abs(out[:, 1]), [0.0, 1.0, 0.0], atol=1e-12)
    assert np.linalg.det(out) == pytest.approx(1.0)


def test_distinct_axes_only_take_a_sign():
    # Semi-axes 20 % apart are the fit's own axes: anchoring keeps them, up to sign.
    rotation = _rotation(np.random.default_rng(SEED + 1))
    anchors = Anchors(up=np.array([0.0, 0.0, 1.0]), axes=(), signed=())
    out = anchored_rotation(rotation, np.array([0.03, 0.025, 0.02]), anchors.directions())
    assert np.allclose(np.abs(np.sum(out * rotation, axis=0)), 1.0, atol=1e-12)
    assert out[2, 0] >= 0.0 and out[2, 1] >= 0.0


def test_robustness_samples_turn_with_the_grasp():
    # The same grasp in a turned frame (its axes Q R) gets the same samples expressed in its
    # own axes: offsets o' = Q o and rotations Q T Q^T.
    axes = Rotation.from_euler('xyz', [0.3, -1.1, 2.0]).as_matrix()
    grasp = types.SimpleNamespace(surface_id=3, candidate_index=17, rotation=axes)
    turn = Rotation.from_euler('zyx', [0.7, 0.2, -0.4]).as_matrix()
    turned = types.SimpleNamespace(surface_id=3, candidate_index=17,
                                   rotation=turn @ grasp.rotation)
    params = PlanParams(robust_samples=32)
    offsets, rotations, factors = sample_perturbations(grasp, params)
    offsets2, rotations2, factors2 = sample_perturbations(turned, params)
    np.testing.assert_allclose(offsets2, offsets @ turn.T, atol=1e-15)
    np.testing.assert_allclose(rotations2, turn @ rotations @ turn.T, atol=1e-12)
    np.testing.assert_array_equal(factors2, factors)
    # Still the requested spread: sigma per axis of the grasp frame (32 samples, loose bound).
    local = offsets @ grasp.rotation
    assert np.all(np.abs(local.std(axis=0) / params.position_sigma - 1.0) < 0.5)
