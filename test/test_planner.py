"""Tests of plan_grasps: rejections, invariance, determinism, parameters, prepared objects."""

import collections
import dataclasses
import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from quadgrasp_core.decomposition import decompose, Decomposition
from quadgrasp_core.decomposition.meshes import clean_mesh
from quadgrasp_core.decomposition.surfaces import Region, SurfaceType
from quadgrasp_core.errors import MeshError, ParameterError, PlanningTimeout
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.evaluate import graspable_regions
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.rejections import COUNT_KEYS, success_message
from quadgrasp_core.grasping.results import Grasp, ranking_key
from quadgrasp_core.grasping.results import TIMING_KEYS
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject, torque_reference_and_scale
from quadgrasp_core.presentation import shapes

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]


def _plan(vertices, faces, gripper, **kwargs):
    """Return plan_grasps on the prepared object of a mesh."""
    return plan_grasps(GraspableObject.from_mesh(vertices, faces), gripper, **kwargs)


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


def _approach(grasp):
    return grasp.rotation[:, 2]


def _check_counts(result, max_grasps=10):
    counts = result.counts
    assert set(COUNT_KEYS) <= set(counts)
    rejected = sum(counts[k] for k in COUNT_KEYS if k.startswith('rejected_'))
    assert rejected + counts['feasible'] == counts['candidates_generated']
    assert len(result.verdicts) == counts['candidates_generated']
    assert len(result.grasps) == min(counts['feasible'] - counts['suppressed'], max_grasps)


def test_box_grasps_close_across_the_only_side_that_fits(gripper):
    size = (0.05, 0.1, 0.12)
    vertices, faces = shapes.box(size)
    result = _plan(vertices, faces, gripper)
    _check_counts(result)
    assert result.grasps
    for grasp in result.grasps:
        # Only the 50 mm side fits the 85 mm opening: closing along x, width 50 mm.
        assert abs(grasp.rotation[0, 1]) == pytest.approx(1.0, abs=1e-6)
        assert grasp.opening_width == pytest.approx(size[0], abs=1e-5)
        assert grasp.quality > 0.0
        assert all(contact.area > 0.0 for contact in grasp.contacts)
        # Grasp centre on the box's mid-plane x = 0.
        assert grasp.position[0] == pytest.approx(0.0, abs=1e-5)
    assert result.counts['rejected_opening'] > 0


def test_box_wider_than_the_opening_gives_no_grasp(gripper):
    vertices, faces = shapes.box((0.09, 0.1, 0.12))
    graspable = GraspableObject.from_mesh(vertices, faces)
    result = plan_grasps(graspable, gripper)
    _check_counts(result)
    assert result.grasps == []
    assert result.counts['candidates_generated'] > 0
    assert result.counts['rejected_opening'] == result.counts['candidates_generated']
    # The same box fits the 140 mm Robotiq 2F-140, across any of its sides.
    wide = plan_grasps(graspable, load_gripper('robotiq_2f140'))
    assert wide.decomposition is result.decomposition
    assert wide.grasps
    for grasp in wide.grasps:
        assert min(abs(grasp.opening_width - s) for s in (0.09, 0.1, 0.12)) < 1e-5


def _documented_boxes(gripper, width, clearance, approach_length):
    """
    Return the gripper's collision boxes as ``{part: (low (3,), high (3,))}`` in its frame.

    Written here from the documented geometry, not from ``collision.py``'s code: the gripper
    frame and dimensions of ``gripper.py``'s docstring (fingertips at z = pad_length / 2, palm
    face at z = pad_length / 2 - finger_depth, fingers ``finger_width`` along x behind the
    pads), with the swept finger volume and the palm's approach corridor of the collision
    model (``geometry/collision.py``'s docstring): a finger covers y from its fully open
    position (max_opening / 2 + finger_thickness) in to the pad face at the touch width
    plus ``clearance``; the palm runs ``palm_thickness`` plus ``approach_length`` back from
    its face.
    """
    tip = 0.5 * gripper.pad_length
    palm_face = tip - gripper.finger_depth
    x_finger = 0.5 * gripper.finger_width
    inner = 0.5 * width + clearance
    outer = 0.5 * gripper.max_opening + gripper.finger_thickness
    boxes = {
        'finger_-y': (np.array([-x_finger, -outer, palm_face]),
                      np.array([x_finger, -inner, tip])),
        'finger_+y': (np.array([-x_finger, inner, palm_face]),
                      np.array([x_finger, outer, tip])),
        'palm': (np.array([-0.5 * gripper.palm_depth, -0.5 * gripper.palm_width,
                           palm_face - gripper.palm_thickness - approach_length]),
                 np.array([0.5 * gripper.palm_depth, 0.5 * gripper.palm_width, palm_face])),
    }
    return boxes


def _surface_samples(vertices, faces, spacing, seed):
    """Return the vertices and uniform random points, about one per spacing^2, on the faces."""
    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    counts = rng.poisson(areas / spacing ** 2) + 1
    which = np.repeat(np.arange(len(faces)), counts)
    u, v = rng.random((2, len(which)))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[which]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return np.vstack([vertices[np.unique(faces)], points])


def _parts_meeting(samples, gripper, position, rotation, width, approach_length):
    """Return the parts of the documented gripper at a grasp pose that contain a sample."""
    local = (samples - position) @ rotation  # gripper-frame coordinates
    margin = 1e-9  # points on a box face are no evidence either way
    return [part for part, (low, high) in _documented_boxes(
        gripper, width, gripper.indentation_depth, approach_length).items()
        if np.any(np.all((local > low + margin) & (local < high - margin), axis=1))]


def test_mug_handle_never_inside_a_returned_gripper(gripper):
    # A 70 mm mug: the default 80 mm one leaves no stroke margin on the 85 mm gripper.
    vertices, faces = shapes.mug(outer_radius=0.035)
    graspable = GraspableObject.from_mesh(vertices, faces)
    result = plan_grasps(graspable, gripper, params=PlanParams(max_grasps=100))
    _check_counts(result, 100)
    assert result.grasps
    assert result.counts['rejected_collision'] > 0
    mesh = graspable.mesh
    corridor = float(np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)))
    # About 30 points per cm^2: far denser than the smallest box (a finger, 27 mm across).
    samples = _surface_samples(mesh.vertices, mesh.faces, 0.002, seed=4)
    assert len(samples) > 5000
    # The independent check sees the handle: palm from the handle side (+x, approaching -x)
    # meets it, from the other side it does not; too narrow a width puts a finger in the wall.
    centre = np.array([0.0, 0.0, 0.095 / 2])
    from_handle = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    from_opposite = from_handle @ np.diag([-1.0, 1.0, -1.0])  # x = y cross z again
    assert _parts_meeting(samples, gripper, centre, from_handle, 0.07, corridor) == ['palm']
    assert _parts_meeting(samples, gripper, centre, from_opposite, 0.07, corridor) == []
    assert _parts_meeting(samples, gripper, centre, from_opposite, 0.06, corridor) == [
        'finger_-y', 'finger_+y']
    for grasp in result.grasps:
        assert _parts_meeting(samples, gripper, grasp.position, grasp.rotation,
                              grasp.opening_width, corridor) == [], grasp.rank
    # Grasps on the outer wall exist only with the palm away from the handle.
    wall = [g for g in result.grasps if g.surface_type == SurfaceType.ELLIPTIC_CYLINDER]
    assert wall
    assert all(_approach(g)[0] > -0.5 for g in wall)


def _neck_decomposition(vertices, faces, radius, z_range):
    """Return a decomposition whose region 0 is the exact neck cylinder, the rest region 1."""
    mesh = clean_mesh(vertices, faces)
    centres = mesh.vertices[mesh.faces].mean(axis=1)
    on_neck = ((np.abs(np.hypot(centres[:, 0], centres[:, 1]) - radius) < 5e-4)
               & (centres[:, 2] > z_range[0]) & (centres[:, 2] < z_range[1])
               & (np.abs(mesh.face_normals[:, 2]) < 0.2))
    labels = np.where(on_neck, 0, 1).astype(np.int64)
    coefficients = np.array([1.0, 1.0, 0, 0, 0, 0, 0, 0, 0, -radius ** 2])
    common = {'fit_error': 0.0, 'uvw': np.array([radius ** -2, radius ** -2, 0.0])}
    neck_faces = np.flatnonzero(on_neck)
    neck = Region(
        id=0, surface_type=SurfaceType.ELLIPTIC_CYLINDER, face_indices=neck_faces,
        area=float(mesh.face_areas[neck_faces].sum()), centroid=centres[neck_faces].mean(axis=0),
        coefficients=coefficients / np.linalg.norm(coefficients),
        center=np.array([0.0, 0.0, 0.5 * (z_range[0] + z_range[1])]), rotation=np.eye(3),
        semi_axes=np.array([radius, radius, np.inf]), length=z_range[1] - z_range[0],
        convex=True, curvature_range=np.array([0.0, 1.0 / radius]), **common)
    rest_faces = np.flatnonzero(~on_neck)
    rest = Region(
        id=1, surface_type=SurfaceType.OTHER, face_indices=rest_faces,
        area=float(mesh.face_areas[rest_faces].sum()), centroid=centres[rest_faces].mean(axis=0),
        coefficients=np.eye(10)[9], center=np.zeros(3), rotation=np.eye(3),
        semi_axes=np.full(3, np.inf), length=0.0, convex=False,
        curvature_range=np.zeros(2), **common)
    return Decomposition(mesh=mesh, regions=[neck, rest], face_labels=labels, hierarchy=None,
                         params=None, timings={})


def test_bottle_neck_shorter_than_the_pad_is_rejected(gripper):
    # Pad width 22 mm lies along the bottle's axis: a 14 mm neck cannot take it, the shoulder
    # stops the pad first (far more than the indentation depth before the pad centre touches
    # the neck); a 50 mm neck can. The neck region is given exactly (so the test
    # does not depend on how the decomposition splits a short neck).
    verdicts = {}
    radius = 0.012
    for neck_height in (0.014, 0.05):
        # A steep 4 mm shoulder: the radius grows from 12 to 33 mm just below the neck.
        vertices, faces = shapes.bottle(neck_radius=radius, neck_height=neck_height,
                                        shoulder_height=0.004, body_height=0.13)
        z0 = 0.13 + 0.004
        decomposition = _neck_decomposition(vertices, faces, radius, (z0, z0 + neck_height))
        assert len(decomposition.regions[0].face_indices) > 50
        result = plan_grasps(GraspableObject.from_decomposition(decomposition), gripper,
                             params=PlanParams(max_grasps=100, surface_postures=False))
        _check_counts(result, 100)
        assert result.counts['candidates_generated'] == 24
        verdicts[neck_height] = list(result.verdicts.values())
    short, long = verdicts[0.014], verdicts[0.05]
    assert 'feasible' not in short
    assert short.count('rejected_collision') >= 8
    assert long.count('feasible') >= 8


def _rigid(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 2] = -q[:, 2]
    return q, np.array([0.3, -0.7, 1.1])


def _moved_decomposition(decomposition, rotation, translation):
    """Return the decomposition of the rigidly moved mesh: every region moved exactly."""
    mesh = decomposition.mesh
    moved_mesh = dataclasses.replace(
        mesh, vertices=mesh.vertices @ rotation.T + translation,
        face_normals=mesh.face_normals @ rotation.T)
    regions = []
    for region in decomposition.regions:
        c = region.coefficients
        a = np.array([[c[0], c[3] / 2, c[5] / 2], [c[3] / 2, c[1], c[4] / 2],
                      [c[5] / 2, c[4] / 2, c[2]]])
        b = np.asarray(c[6:9])
        # q(x) = x'A x + b'x + c9 with x = R^T (y - t).
        a2 = rotation @ a @ rotation.T
        b2 = rotation @ b - 2.0 * a2 @ translation
        c2 = c[9] - b @ rotation.T @ translation + translation @ a2 @ translation
        coefficients = np.array([a2[0, 0], a2[1, 1], a2[2, 2], 2 * a2[0, 1], 2 * a2[1, 2],
                                 2 * a2[0, 2], *b2, c2])
        regions.append(dataclasses.replace(
            region, centroid=rotation @ region.centroid + translation,
            center=rotation @ region.center + translation, rotation=rotation @ region.rotation,
            coefficients=coefficients / np.linalg.norm(coefficients)))
    return dataclasses.replace(decomposition, mesh=moved_mesh, regions=regions)


def _expected_methods(decomposition, gripper, grasps):
    """Return the contact model each pad of each grasp must use with contact_model analytic."""
    mesh = decomposition.mesh
    closed = ObjectGeometry(RayScene(mesh.vertices, mesh.faces)).close_pads(
        gripper, np.array([g.position for g in grasps]), np.array([g.rotation for g in grasps]))
    expected = []
    for faces in closed['center_face']:
        methods = []
        for face in faces:
            region = decomposition.regions[int(decomposition.face_labels[face])]
            # The closed forms need a plane or a convex ellipsoid or cylinder under the pad
            # centre; elsewhere (a saddle, another quadric) the planner integrates the mesh.
            analytic = region.surface_type == SurfaceType.PLANE or (
                region.surface_type in (SurfaceType.ELLIPSOID, SurfaceType.ELLIPTIC_CYLINDER)
                and region.convex)
            methods.append('analytic' if analytic else 'mesh')
        expected.append(tuple(methods))
    return expected


@pytest.mark.parametrize('model, rel, mesh_rel, surface', [
    ('analytic', 1e-6, 2e-2, True), ('mesh', 2e-2, 2e-2, False), ('mesh', 1e-1, 1e-1, True)])
def test_rigid_motion_moves_the_poses_and_keeps_the_qualities(gripper, model, rel, mesh_rel,
                                                              surface):
    # The mesh contact model samples the surface with float32 rays: on the elliptic bottle's
    # sharply curved narrow end its areas vary by up to about 0.6 % with the pose. With the
    # analytic model, pads on regions without a closed form fall back to the mesh model
    # (recorded as the patch's method), and their grasps get the mesh model's tolerance.
    # Surface postures lay pads anywhere on a region, also where only part of the pad
    # touches a sharply curved end: there the mesh model's area varies up to 7 % with the
    # pose (measured), so with them the mesh model gets a looser tolerance.
    vertices, faces = shapes.elliptic_bottle()
    # The decomposition of the moved mesh is the moved decomposition (computed exactly here,
    # so the test checks the planner alone). Both poses are generic: rays of an axis-aligned
    # mesh run exactly through its edges, where ray casting in float32 is not watertight.
    # Gravity moves with the object (the weight stage holds the same load in both).
    first, shift = _rigid(5)
    decomposition = _moved_decomposition(decompose(vertices, faces), first, shift)
    # A light object (10 g): no candidate's least grip force, which follows the mesh model's
    # pose-dependent e_n, lies near the gripper's grip force and flips with the pose.
    params = PlanParams(max_grasps=1000, contact_model=model, robust_candidates=0,
                        gravity=first @ np.array([0.0, 0.0, -1.0]), mass=0.01,
                        surface_postures=surface, metric='l1')
    base = plan_grasps(GraspableObject.from_decomposition(decomposition), gripper,
                       params=params)
    rotation, translation = _rigid(11)
    moved_decomposition = _moved_decomposition(decomposition, rotation, translation)
    moved_params = dataclasses.replace(params, gravity=rotation @ np.asarray(params.gravity))
    moved = plan_grasps(GraspableObject.from_decomposition(moved_decomposition), gripper,
                        params=moved_params)
    assert len(base.grasps) >= 10
    assert moved.counts == base.counts
    assert moved.torque_scale == pytest.approx(base.torque_scale, rel=1e-9)
    np.testing.assert_allclose(moved.torque_reference, rotation @ base.torque_reference
                               + translation, atol=1e-9)
    # Same candidates (the postures follow the regions' frames). With the analytic model in the
    # same order (qualities equal up to round-off tie, and ties go by surface id and candidate
    # index); the mesh model's qualities vary with the pose, which may reorder close ones.
    keys = [(g.surface_id, g.candidate_index) for g in base.grasps]
    by_key = {(g.surface_id, g.candidate_index): g for g in moved.grasps}
    assert set(by_key) == set(keys)
    if model == 'analytic':
        expected = _expected_methods(moved_decomposition, gripper, moved.grasps)
        assert sum(m == ('analytic', 'analytic') for m in expected) >= 5
        # Grasps whose pads both use the closed forms keep their order; grasps with a pad on
        # the mesh fallback (the near-cylinder postures of the neck's one-sheet hyperboloid)
        # carry the mesh model's pose dependence and may swap with close neighbours.
        closed_form = {(g.surface_id, g.candidate_index) for g, m in zip(moved.grasps, expected)
                       if m == ('analytic', 'analytic')}
        assert ([(g.surface_id, g.candidate_index) for g in moved.grasps
                 if (g.surface_id, g.candidate_index) in closed_form]
                == [k for k in keys if k in closed_form])
    else:
        expected = [('mesh', 'mesh')] * len(moved.grasps)
    for b, methods in zip(moved.grasps, expected):
        a = next(g for g in base.grasps
                 if (g.surface_id, g.candidate_index) == (b.surface_id, b.candidate_index))
        assert tuple(p.method for p in b.contacts) == methods
        assert tuple(p.method for p in a.contacts) == methods
        tol = rel if methods == ('analytic', 'analytic') else mesh_rel
        np.testing.assert_allclose(b.position, rotation @ a.position + translation, atol=1e-6)
        np.testing.assert_allclose(b.rotation, rotation @ a.rotation, atol=1e-9)
        # Relative to the quality, or to 0.01 (a typical epsilon of this object is 0.02 to
        # 0.05) for a grasp near the edge of force closure, whose small epsilon varies more
        # in relative terms (measured: 0.0044 varying 2.4 % with the mesh model).
        assert b.quality == pytest.approx(a.quality, rel=tol, abs=0.01 * tol)
        assert b.quality_linf == pytest.approx(a.quality_linf, rel=tol, abs=0.01 * tol)
        assert b.opening_width == pytest.approx(a.opening_width, abs=1e-7)
        for pa, pb in zip(a.contacts, b.contacts):
            contact_tol = rel if pb.method == 'analytic' else mesh_rel
            assert pb.area == pytest.approx(pa.area, rel=contact_tol)
            assert pb.e_n == pytest.approx(pa.e_n, rel=contact_tol)
            np.testing.assert_allclose(pb.centroid, rotation @ pa.centroid + translation,
                                       atol=max(1e-7, 5e-3 * contact_tol))


# Plans the duck with the default gripper and prints everything a client sees, floats in
# repr precision (json writes the shortest repr that reads back to the same double).
_PLAN_SCRIPT = """
import json
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
vertices, faces = shapes.builtin_object('duck')
result = plan_grasps(GraspableObject.from_mesh(vertices, faces), load_gripper(DEFAULT_GRIPPER))
print(json.dumps({
    'counts': result.counts,
    'verdicts': sorted([*key, value] for key, value in result.verdicts.items()),
    'grasps': [{'rank': g.rank, 'surface_id': g.surface_id, 'index': g.candidate_index,
                'position': [repr(float(x)) for x in g.position],
                'quaternion': [repr(float(x)) for x in g.quaternion_xyzw],
                'quality': repr(g.quality), 'quality_linf': repr(g.quality_linf),
                'width': repr(g.opening_width),
                'areas': [repr(float(c.area)) for c in g.contacts]}
               for g in result.grasps]}))
"""


def _plan_in_subprocess(hash_seed):
    env = dict(os.environ, PYTHONHASHSEED=str(hash_seed), PYTHONPATH=str(REPO_ROOT))
    done = subprocess.run([sys.executable, '-c', _PLAN_SCRIPT], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_same_input_same_output_across_processes_and_hash_seeds():
    # Two fresh interpreters with different string hashing (set and dict orders of names
    # differ): nothing may depend on the process, its hash seed or memory addresses.
    first = _plan_in_subprocess(0)
    second = _plan_in_subprocess(12345)
    assert json.loads(first)['grasps'], 'the duck must give grasps for the test to mean much'
    assert first == second


def _assert_by_quality_then_surface_then_index(grasps):
    best = grasps[0].quality
    for a, b in zip(grasps, grasps[1:]):
        # Qualities within 1e-9 of the best tie; then the lower (surface, index) comes first.
        if abs(a.quality - b.quality) > 1e-9 * best:
            assert a.quality > b.quality
        else:
            assert (a.surface_id, a.candidate_index) < (b.surface_id, b.candidate_index)


@pytest.mark.parametrize('pairs_first', [False, True])
def test_ranking_is_by_quality_then_surface_then_index(gripper, pairs_first):
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    result = _plan(vertices, faces, gripper, params=PlanParams(
        max_grasps=100, metric='l1', contact_pairs_first=pairs_first))
    assert [g.rank for g in result.grasps] == list(range(1, len(result.grasps) + 1))
    if not pairs_first:
        _assert_by_quality_then_surface_then_index(result.grasps)
    else:
        # The first grasp of every contact pair, then the repeats: each part in that order.
        cosine = np.array([[abs(float(a.rotation[:, 1] @ b.rotation[:, 1]))
                            for b in result.grasps] for a in result.grasps])
        firsts, repeats = [], []
        for i, grasp in enumerate(result.grasps):
            if any(np.linalg.norm(grasp.position - result.grasps[k].position) <= 0.01
                   and cosine[k, i] >= math.cos(math.radians(15.0)) for k in firsts):
                repeats.append(i)
            else:
                assert not repeats, 'a first grasp of its contacts after a repeat'
                firsts.append(i)
        assert firsts and repeats
        for part in (firsts, repeats):
            _assert_by_quality_then_surface_then_index([result.grasps[i] for i in part])
    for grasp in result.grasps:
        quat = grasp.quaternion_xyzw
        assert np.linalg.norm(quat) == pytest.approx(1.0)
        assert quat[3] >= 0.0
        assert grasp.quality_linf > 0.0
        assert grasp.quality_l1 == grasp.quality


def test_ranking_key_ties_qualities_equal_up_to_round_off():
    Item = collections.namedtuple('Item', 'quality surface_id candidate_index')
    items = [Item(0.04 * (1.0 + 3e-16), 2, 9), Item(0.04, 2, 3), Item(0.04 * (1.0 - 2e-16), 1, 7),
             Item(0.05, 3, 0), Item(0.04 * (1.0 - 1e-6), 0, 0), Item(0.0, 0, 1)]
    ordered = sorted(items, key=ranking_key([i.quality for i in items]))
    assert [(i.surface_id, i.candidate_index) for i in ordered] == [
        (3, 0), (1, 7), (2, 3), (2, 9), (0, 0), (0, 1)]
    # A common factor (another unit, say) does not change the order.
    scaled = [i._replace(quality=i.quality * 1e-3) for i in items]
    assert sorted(scaled, key=ranking_key([i.quality for i in scaled])) == [
        i._replace(quality=i.quality * 1e-3) for i in ordered]


def test_min_quality_max_grasps_and_surface_types_filter(gripper):
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    graspable = GraspableObject.from_mesh(vertices, faces)
    full = plan_grasps(graspable, gripper, params=PlanParams(max_grasps=100))
    assert len(full.grasps) >= 3
    # The plan times its own stages; the object was decomposed when it was prepared.
    assert set(full.timings) == set(TIMING_KEYS)
    assert full.graspable is graspable and full.decomposition is graspable.decomposition
    middle = full.grasps[len(full.grasps) // 2].quality
    some = plan_grasps(graspable, gripper, params=PlanParams(max_grasps=100, min_quality=middle))
    assert all(g.quality >= middle for g in some.grasps)
    assert some.counts['rejected_quality'] == sum(g.epsilon < middle for g in full.candidates)
    two = plan_grasps(graspable, gripper, params=PlanParams(max_grasps=2))
    assert [g.quality for g in two.grasps] == [g.quality for g in full.grasps[:2]]
    none = plan_grasps(graspable, gripper,
                       params=PlanParams(surface_types={SurfaceType.ELLIPSOID}))
    assert none.grasps == [] and none.counts['surfaces_graspable'] == 0
    assert graspable_regions(graspable, PlanParams(surface_types=[1]), gripper)


def test_analytic_contact_model_on_a_sphere(gripper):
    radius = 0.035
    vertices, faces = shapes.sphere(radius, subdivisions=4)
    result = _plan(vertices, faces, gripper, params=PlanParams(contact_model='analytic'))
    assert result.grasps
    d = gripper.indentation_depth
    for grasp in result.grasps:
        for contact in grasp.contacts:
            assert contact.method == 'analytic'
            # Hertz-like Winkler contact of a plane on a sphere: a circle of radius
            # sqrt(2 R d) (R from the fitted quadric, within 1 %).
            assert contact.area == pytest.approx(np.pi * 2 * radius * d, rel=0.03)


def test_torque_scale_of_a_box_is_half_its_diagonal():
    size = np.array([0.05, 0.07, 0.1])
    vertices, faces = shapes.box(tuple(size))
    reference, scale = torque_reference_and_scale(clean_mesh(vertices, faces))
    np.testing.assert_allclose(reference, [0.0, 0.0, 0.05], atol=1e-12)
    assert scale == pytest.approx(0.5 * np.linalg.norm(size))


def test_timeout_and_bad_parameters(gripper):
    vertices, faces = shapes.sphere(0.03, subdivisions=2)
    graspable = GraspableObject.from_mesh(vertices, faces)
    with pytest.raises(PlanningTimeout, match='budget'):
        plan_grasps(graspable, gripper, timeout=1e-9)
    for bad in ({'max_grasps': 0}, {'min_quality': -1.0}, {'min_quality': float('nan')},
                {'max_curvature': 0.0}, {'metric': 'l2'}, {'contact_model': 'fem'},
                {'e_n_model': 'hertz'}, {'friction_edges': 2}, {'surface_types': ['x']}):
        with pytest.raises(ParameterError):
            PlanParams(**bad)
    with pytest.raises(ParameterError, match='timeout'):
        plan_grasps(graspable, gripper, timeout=-1.0)
    with pytest.raises(ParameterError, match='gripper'):
        plan_grasps(graspable, dataclasses.asdict(gripper))
    with pytest.raises(ParameterError, match='params'):
        plan_grasps(graspable, gripper, params={'max_grasps': 3})
    # Meshes go through the object's intake, not the planner.
    with pytest.raises(ParameterError, match='GraspableObject'):
        plan_grasps(vertices, faces, gripper)
    with pytest.raises(ParameterError, match='GraspableObject'):
        plan_grasps(graspable.decomposition, gripper)
    for bad_vertices, bad_faces in ((np.zeros((0, 3)), np.zeros((0, 3), int)),
                                    (np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]),
                                     np.array([[0, 1, 2]])),
                                    (vertices, faces + len(vertices))):
        with pytest.raises(MeshError):
            GraspableObject.from_mesh(bad_vertices, bad_faces)


def test_flat_regions_of_other_types_are_planned_as_planes(gripper):
    vertices, faces = shapes.box((0.05, 0.1, 0.12))
    decomposition = decompose(vertices, faces)
    assert all(r.surface_type == SurfaceType.PLANE for r in decomposition.regions)
    # The same faces, as if the decomposition had fitted them with some other quadric type.
    others = dataclasses.replace(decomposition, regions=[
        dataclasses.replace(r, surface_type=SurfaceType.OTHER) for r in decomposition.regions])
    planes = plan_grasps(GraspableObject.from_decomposition(decomposition), gripper)
    as_others = GraspableObject.from_decomposition(others)
    patches = plan_grasps(as_others, gripper)
    assert patches.grasps
    assert all(g.surface_type == SurfaceType.OTHER for g in patches.grasps)
    assert [g.quality for g in patches.grasps] == pytest.approx(
        [g.quality for g in planes.grasps], rel=1e-6)
    assert all(g.opening_width == pytest.approx(0.05, abs=1e-5) for g in patches.grasps)
    no_planes = plan_grasps(as_others, gripper,
                            params=PlanParams(surface_types={SurfaceType.ELLIPSOID}))
    assert no_planes.grasps == []


def test_contacts_sharper_than_the_threshold_are_rejected(gripper):
    # Ellipsoid 80 x 20 x 20 mm: at the ends of its long axis the largest curvature is
    # a / b^2 = 400 1/m, at the ends of the short axes b / c^2 = 100 1/m.
    vertices, faces = shapes.ellipsoid(0.04, 0.01, 0.01, subdivisions=4)
    graspable = GraspableObject.from_mesh(vertices, faces)
    # 1 mm of pre-grasp clearance, so the stroke margin leaves the 80 mm closing to the
    # curvature check (80 + 2 <= 85 mm).
    gripper = gripper.with_overrides(pregrasp_clearance=0.001)
    strict = plan_grasps(graspable, gripper,
                         params=PlanParams(max_grasps=100, max_curvature=200.0))
    loose = plan_grasps(graspable, gripper, params=PlanParams(max_grasps=100, max_curvature=500.0))
    assert strict.counts['rejected_curvature'] >= 8
    assert strict.grasps
    assert all(g.opening_width == pytest.approx(0.02, abs=1e-3) for g in strict.grasps)
    assert loose.counts['rejected_curvature'] == 0
    assert any(g.opening_width == pytest.approx(0.08, abs=1e-3) for g in loose.grasps)
    # A region curved more than the threshold everywhere is skipped as a whole.
    none = plan_grasps(graspable, gripper, params=PlanParams(max_curvature=50.0))
    assert none.counts['surfaces_graspable'] == 0


def test_a_prepared_object_owns_one_ray_scene_and_reuses_it(gripper, monkeypatch):
    builds = []
    build = RayScene._build

    def counted_build(scene, *args, **kwargs):
        builds.append(scene)
        build(scene, *args, **kwargs)

    monkeypatch.setattr(RayScene, '_build', counted_build)
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    graspable = GraspableObject.from_mesh(vertices, faces)
    assert builds == []  # built on first use only
    # Pad closing and mesh contact cast their rays through the same scene.
    assert graspable.geometry.scene is graspable.mesh_contact.scene
    assert graspable.scene is graspable.geometry.scene
    assert builds == [graspable.scene]
    # Two objects of the same mesh share nothing (same digest, own scenes).
    other = GraspableObject.from_mesh(vertices.copy(), faces.copy())
    assert other.digest == graspable.digest
    assert other.scene is not graspable.scene
    assert other.geometry is not graspable.geometry
    assert other.mesh_contact is not graspable.mesh_contact
    assert len(builds) == 2
    with pytest.raises(ParameterError, match='GraspableObject'):
        plan_grasps(object(), gripper)
    # Planning twice: identical grasps, and the second plan builds nothing new.
    fresh = GraspableObject.from_mesh(vertices, faces)
    first = plan_grasps(fresh, gripper, params=PlanParams(max_grasps=100))
    assert len(builds) == 3
    scene, geometry, mesh_contact = fresh.scene, fresh.geometry, fresh.mesh_contact
    assert geometry.scene is scene and mesh_contact.scene is scene
    second = plan_grasps(fresh, gripper, params=PlanParams(max_grasps=100))
    assert len(builds) == 3
    assert fresh.scene is scene and fresh.geometry is geometry
    assert fresh.mesh_contact is mesh_contact
    assert first.graspable is second.graspable is fresh
    assert first.grasps
    assert first.counts == second.counts and first.verdicts == second.verdicts
    assert len(first.grasps) == len(second.grasps)
    for a, b in zip(first.grasps, second.grasps):
        assert (a.rank, a.surface_id, a.candidate_index) == (b.rank, b.surface_id,
                                                             b.candidate_index)
        assert a.quality == b.quality and a.opening_width == b.opening_width
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.rotation, b.rotation)
        for pa, pb in zip(a.contacts, b.contacts):
            assert (pa.area, pa.e_n) == (pb.area, pb.e_n)


def test_success_message_counts_grasps_and_surfaces():
    counts = {'surfaces_found': 7, 'surfaces_graspable': 4}
    assert success_message(3, counts) == '3 grasps on 4 graspable of 7 surfaces'
    assert (success_message(1, counts, warning='open mesh')
            == '1 grasps on 4 graspable of 7 surfaces; warning: open mesh')
    assert success_message(2, {}) == '2 grasps on 0 graspable of 0 surfaces'


def test_a_half_turn_has_one_quaternion_whatever_the_round_off():
    # A half turn about (1, 0, 1) / sqrt(2): w is 0, and round-off gives it either sign; the
    # quaternion must still come out with the same four numbers (q and -q are one rotation).
    axis = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    exact = 2.0 * np.outer(axis, axis) - np.eye(3)
    quaternions = []
    for wobble in (0.0, 1e-15, -1e-15):
        turn = exact + wobble * np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        grasp = Grasp(rank=1, position=np.zeros(3), rotation=turn, quality=1.0,
                      opening_width=0.05, surface_id=0, surface_type=SurfaceType.PLANE,
                      contacts=())
        quaternions.append(grasp.quaternion_xyzw)
    for quat in quaternions:
        assert np.allclose(quat, [axis[0], 0.0, axis[2], 0.0], atol=1e-12)
