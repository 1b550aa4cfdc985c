"""
Executable grasps, checked from outside the planner's own model.

The support plane, the approach cone, the stroke margin, the half-turn twins and the approach
path of the returned grasps are checked here with a box model of the gripper and geometry
written in this file from the gripper's dimensions (not with ``grasping.support``), on the real
meshes of ../shared/meshes (skipped when absent) and on the built-in objects.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping import approach
from quadgrasp_core.grasping.candidates import pose_checks
from quadgrasp_core.grasping.candidates.postures import SURFACE_FIRST_INDEX
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import lowest_support_plane, Scene, support_plane_from_coefficients
from quadgrasp_core.scene import SupportPlane
from test_robust_squeeze import holds_some_sample
import trimesh

GRIPPER = load_gripper(DEFAULT_GRIPPER)

# Objects that do not fit the default gripper (85 mm stroke, 5 mm pre-grasp clearance per side,
# so at most 75 mm across at the grasp) where it could hold them: no grasp is expected.
TOO_WIDE = {
    'ycb_master_chef_can': '103 mm across',
    'sphere': '80 mm across',
}
# (mug_pybullet, 82 mm across, is grasped by its rim: candidates/rims.py.)

# Objects that fit the stroke but that no grasp holds at the default grip force (20 N per
# finger) at the planner's mass (volume x 500 kg/m^3): the planner says so
# (rejected_grip_force) and plans them at 60 N.
TOO_HEAVY = {
    'ycb_cracker_box': '1.09 kg: the best grasp, top-down above the centre of mass, needs 27 N',
}


def _load(directory, name):
    # As test_real_meshes.py: the OBJ as stored.
    mesh = trimesh.load(directory / f'{name}.obj', process=False, force='mesh')
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _real_names(directory):
    # The real meshes test_real_meshes.py decomposes (the 85k-face bunny left out).
    return [e['name'] for e in json.loads((directory / 'meshes.json').read_text())
            if e['name'] != 'bunny_genesis']


def _part_boxes(gripper, opening):
    """
    Return the gripper's boxes (low (3,), high (3,)) in its own frame at ``opening``.

    Gripper frame of gripper.py: pads centred on z = 0 over z in [-pad_length/2, pad_length/2],
    their faces at y = -+opening/2; fingers from the fingertips at z = pad_length/2 back by
    finger_depth to the palm face; the palm behind it, palm_thickness deep.
    """
    tip = 0.5 * gripper.pad_length
    palm = tip - gripper.finger_depth
    half = 0.5 * opening
    boxes = []
    for sign in (-1.0, 1.0):
        pad_y = sign * half
        boxes.append((np.array([-0.5 * gripper.pad_width, pad_y, -tip]),
                      np.array([0.5 * gripper.pad_width, pad_y, tip])))
        outer = sign * (half + gripper.finger_thickness)
        boxes.append((np.array([-0.5 * gripper.finger_width, min(pad_y, outer), palm]),
                      np.array([0.5 * gripper.finger_width, max(pad_y, outer), tip])))
    boxes.append((np.array([-0.5 * gripper.palm_depth, -0.5 * gripper.palm_width,
                            palm - gripper.palm_thickness]),
                  np.array([0.5 * gripper.palm_depth, 0.5 * gripper.palm_width, palm])))
    return boxes


def _corners(low, high):
    return np.array([[(high if k & 4 else low)[0], (high if k & 2 else low)[1],
                      (high if k & 1 else low)[2]] for k in range(8)])


def _lowest_height(grasp, gripper, plane_point, plane_normal, steps=11):
    """Return the least height above the plane of any gripper corner along the motion."""
    rotation, position = grasp.rotation, grasp.position
    width = grasp.opening_width
    opened = min(width + 2.0 * gripper.pregrasp_clearance, gripper.max_opening)
    configurations = [(width, 0.0)]
    # The open gripper at the pre-grasp pose, along the approach and at the grasp pose.
    configurations += [(opened, s) for s in np.linspace(0.0, grasp.pregrasp_distance, steps)]
    least = math.inf
    for opening, back in configurations:
        for low, high in _part_boxes(gripper, opening):
            local = _corners(low, high) - np.array([0.0, 0.0, back])
            world = position + local @ rotation.T
            least = min(least, float(np.min((world - plane_point) @ plane_normal)))
    return least


def _objects(directory=None):
    objects = [(name, *shapes.builtin_object(name)) for name in shapes.BUILTIN_OBJECTS]
    if directory is not None:
        objects += [(name, *_load(directory, name)) for name in _real_names(directory)]
    return objects


@pytest.fixture(scope='module')
def table_plans(request):
    """Return {name: (vertices, plan)} with the support plane through the lowest vertex."""
    try:
        directory = request.getfixturevalue('shared_meshes_dir')
    except pytest.skip.Exception:
        directory = None
    plans = {}
    for name, vertices, faces in _objects(directory):
        graspable = GraspableObject.from_mesh(vertices, faces, name=name)
        scene = Scene.of(graspable, lowest_support_plane(vertices))
        plans[name] = (vertices, plan_grasps(scene, GRIPPER, PlanParams(robust_candidates=0)))
    return plans


def test_no_gripper_part_below_the_table(table_plans):
    up = np.array([0.0, 0.0, 1.0])
    for name, (vertices, result) in table_plans.items():
        floor = np.array([0.0, 0.0, float(vertices[:, 2].min())])
        for grasp in result.grasps:
            assert grasp.pregrasp_distance >= GRIPPER.finger_depth
            height = _lowest_height(grasp, GRIPPER, floor, up)
            assert height >= GRIPPER.support_clearance - 1e-9, (name, grasp.rank, height)
            assert grasp.support_clearance == pytest.approx(height, abs=1e-9)


def test_objects_that_fit_still_get_grasps_on_the_table(table_plans):
    for name, (_, result) in table_plans.items():
        if name in TOO_WIDE or name in TOO_HEAVY:
            continue
        assert result.grasps, (name, result.counts)


@pytest.mark.parametrize('name', sorted(TOO_HEAVY))
def test_heavy_objects_are_refused_for_their_weight_and_planned_with_more_force(
        table_plans, name):
    if name not in table_plans:
        pytest.skip('real meshes absent')
    vertices, result = table_plans[name]
    assert not result.grasps and result.counts['rejected_grip_force'] > 0, result.counts
    strong = plan_grasps(Scene.of(result.graspable, lowest_support_plane(vertices)),
                         GRIPPER.with_overrides(grip_force=60.0),
                         PlanParams(robust_candidates=0))
    assert strong.grasps, strong.counts
    assert all(g.min_grip_force <= 60.0 for g in strong.grasps)


def _rotation_angle(a, b):
    cosine = 0.5 * (np.trace(a.T @ b) - 1.0)
    return math.acos(max(-1.0, min(1.0, cosine)))


def _assert_no_twins(grasps, label):
    half_turn = np.diag([-1.0, -1.0, 1.0])
    for i, a in enumerate(grasps):
        for b in grasps[i + 1:]:
            turned = b.rotation @ half_turn  # b rotated 180 deg about its own approach axis
            same = (np.linalg.norm(a.position - b.position) <= 0.002
                    and abs(a.opening_width - b.opening_width) <= 0.002
                    and _rotation_angle(a.rotation, turned) <= math.radians(5.0))
            assert not same, (label, a.rank, b.rank)


def test_no_half_turn_twins_among_returned_grasps(table_plans):
    for name, (_, result) in table_plans.items():
        _assert_no_twins(result.grasps, name)


@pytest.mark.parametrize('name', ['bottle', 'can', 'capsule', 'elliptic_cylinder'])
def test_no_half_turn_twins_without_support_plane(name):
    vertices, faces = shapes.builtin_object(name)
    result = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER,
                         PlanParams(max_grasps=50, robust_candidates=0))
    assert len(result.grasps) >= 2
    _assert_no_twins(result.grasps, name)
    kept = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER,
                       PlanParams(max_grasps=50, robust_candidates=0, keep_twins=True,
                                  min_separation=0.0))
    assert len(kept.grasps) > len(result.grasps)  # the twins are there to be dropped


def _same_contacts(a, b):
    """Whether two grasps close on the same two places: centres and closing axes alike."""
    cosine = abs(float(a.rotation[:, 1] @ b.rotation[:, 1]))
    return (np.linalg.norm(a.position - b.position) <= 0.01
            and math.acos(min(1.0, cosine)) <= math.radians(15.0))


def _repeats(grasps):
    """Return, per grasp in rank order, whether it repeats the contacts of a better one."""
    firsts, flags = [], []
    for grasp in grasps:
        repeat = any(_same_contacts(first, grasp) for first in firsts)
        flags.append(repeat)
        if not repeat:
            firsts.append(grasp)
    return flags


def test_returned_grasps_give_every_contact_pair_before_its_repeats(table_plans):
    for name, (_, result) in table_plans.items():
        holds = [holds_some_sample(g, GRIPPER.grip_force) for g in result.grasps]
        # The grasps no robustness sample holds come last ...
        assert holds == sorted(holds, reverse=True), (name, holds)
        # ... and in each part, once a repeat appears, only repeats follow.
        for part in (True, False):
            flags = _repeats([g for g, h in zip(result.grasps, holds) if h == part])
            assert flags == sorted(flags), (name, part, flags)


@pytest.mark.parametrize('name', ['duck', 'can', 'bottle'])
def test_contact_pairs_first_only_reorders(name):
    vertices, faces = shapes.builtin_object(name)
    graspable = GraspableObject.from_mesh(vertices, faces)
    scene = Scene.of(graspable, lowest_support_plane(vertices))
    params = PlanParams(max_grasps=200, robust_candidates=0, metric='l1')
    first = plan_grasps(scene, GRIPPER, params).grasps
    plain = plan_grasps(scene, GRIPPER,
                        dataclasses.replace(params, contact_pairs_first=False)).grasps
    assert _repeats(plain) != sorted(_repeats(plain))  # the plain ranking mixes them
    key = [(tuple(g.position), g.surface_id, g.candidate_index) for g in first]
    assert sorted(key) == sorted((tuple(g.position), g.surface_id, g.candidate_index)
                                 for g in plain)
    qualities = np.array([g.quality for g in plain])
    assert np.all(np.diff(qualities) <= 1e-12)  # by quality only (ties within rounding)
    flags = _repeats(first)
    assert flags == sorted(flags) and any(flags)


def test_stroke_margin(table_plans):
    for name, (_, result) in table_plans.items():
        for grasp in result.grasps:
            assert (grasp.opening_width + 2.0 * GRIPPER.pregrasp_clearance
                    <= GRIPPER.max_opening + 1e-12), (name, grasp.rank)
    # A box 78 mm wide: the gripper closes on it (78 < 85 mm) but cannot open 5 mm wider.
    vertices, faces = shapes.box(size=(0.078, 0.05, 0.12))
    result = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER,
                         PlanParams(max_grasps=100, robust_candidates=0))
    assert result.counts['rejected_stroke'] > 0
    assert result.grasps  # across the 50 mm side
    assert all(g.opening_width < 0.07 for g in result.grasps)
    wide = GRIPPER.with_overrides(pregrasp_clearance=0.001)
    assert any(g.opening_width > 0.075 for g in plan_grasps(
        GraspableObject.from_mesh(vertices, faces), wide,
        PlanParams(max_grasps=100, robust_candidates=0)).grasps)


def test_approach_cone_top_down():
    down = np.array([0.0, 0.0, -1.0])
    params = PlanParams(approach_direction=tuple(down), max_approach_angle=math.radians(30.0),
                        max_grasps=50, robust_candidates=0)
    returned = 0
    for name in ('box', 'bottle', 'can', 'duck', 'elliptic_bottle'):
        vertices, faces = shapes.builtin_object(name)
        result = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER, params)
        for grasp in result.grasps:
            # atan2 of |a x d| and a . d: accurate at 0 deg, where acos of the dot is not.
            z = grasp.rotation[:, 2]
            angle = math.degrees(math.atan2(np.linalg.norm(np.cross(z, down)), float(z @ down)))
            assert angle <= 30.0 + 1e-6, (name, grasp.rank, angle)
            assert math.degrees(grasp.approach_angle) == pytest.approx(angle, abs=1e-6)
        returned += len(result.grasps)
        assert result.counts['rejected_approach'] > 0 or not result.candidates
    assert returned > 0


def test_approach_path_of_the_open_fingers():
    # A palm thinner than the fingers, so the open fingers' sweep behind the palm face is not
    # covered by the grasp-pose check and the planner queries the path: no mesh vertex may lie
    # in the box an open finger sweeps from the standoff to the grasp pose.
    gripper = GRIPPER.with_overrides(palm_depth=0.015)
    for name in ('duck', 'mug', 'bottle', 'box'):
        vertices, faces = shapes.builtin_object(name)
        result = plan_grasps(GraspableObject.from_mesh(vertices, faces), gripper,
                             PlanParams(max_grasps=50, robust_candidates=0))
        for grasp in result.grasps:
            opened = grasp.opening_width + 2.0 * gripper.pregrasp_clearance
            local = (vertices - grasp.position) @ grasp.rotation
            tip = 0.5 * gripper.pad_length
            back = tip - gripper.finger_depth - grasp.pregrasp_distance
            inside = ((np.abs(local[:, 0]) <= 0.5 * gripper.finger_width)
                      & (np.abs(local[:, 1]) >= 0.5 * opened)
                      & (np.abs(local[:, 1]) <= 0.5 * opened + gripper.finger_thickness)
                      & (local[:, 2] >= back) & (local[:, 2] <= tip))
            assert not inside.any(), (name, grasp.rank)


@pytest.mark.parametrize('name', ['duck', 'bottle', 'box', 'mug', 'can'])
def test_path_implied_by_the_grasp_pose_check(monkeypatch, name):
    # For the 2F-85 (fingers inside the palm's cross-section, clearance above the indentation)
    # the planner skips the path queries as implied; querying them anyway changes nothing.
    vertices, faces = shapes.builtin_object(name)
    params = PlanParams(max_grasps=100, robust_candidates=0)
    skipped = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER, params)
    assert pose_checks.path_implied(GRIPPER, 0.05)
    monkeypatch.setattr(pose_checks, 'path_implied', lambda gripper, width: False)
    queried = plan_grasps(GraspableObject.from_mesh(vertices, faces), GRIPPER, params)
    assert queried.counts == skipped.counts
    assert [(g.surface_id, g.candidate_index) for g in queried.grasps] == [
        (g.surface_id, g.candidate_index) for g in skipped.grasps]


def _pen(radius=0.0096, semi=0.385, centre=-0.10, length=0.12, tip=0.012, segments=48):
    """Return a marker-like rod: a slice of a long ellipsoid, a flat end and a conical tip."""
    def r(z):
        return radius * math.sqrt(1.0 - ((z - centre) / semi) ** 2)
    rows = [(0.0, 0.0, 0.0)] + [(f * r(0.0), f * r(0.0), 0.0) for f in (0.25, 0.5, 0.75, 1.0)]
    body = length - tip
    rows += [(r(z), r(z), z) for z in np.linspace(0.0, body, 55)[1:]]
    rows += [(f * r(body), f * r(body), body + (1.0 - f) * tip) for f in (0.8, 0.6, 0.4, 0.2)]
    rows.append((0.0, 0.0, length))
    rings = np.array(rows)
    theta = 2.0 * np.pi * np.arange(segments) / segments
    vertices, faces, index = [], [], []
    for rx, ry, z in rings:
        if rx == 0.0:
            index.append(np.full(segments, len(vertices)))
            vertices.append((0.0, 0.0, z))
        else:
            index.append(len(vertices) + np.arange(segments))
            vertices.extend(zip(rx * np.cos(theta), ry * np.sin(theta), np.full(segments, z)))
    for a, b in zip(index[:-1], index[1:]):
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        faces.append(np.column_stack([a, a1, b1]))
        faces.append(np.column_stack([a, b1, b]))
    faces = np.concatenate(faces)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                  & (faces[:, 2] != faces[:, 0])]
    return np.array(vertices, dtype=np.float64), faces.astype(np.int64)


def test_pen_gets_grasps_around_its_barrel():
    vertices, faces = _pen()
    extent = np.ptp(vertices, axis=0)
    assert 0.015 <= extent[0] <= 0.02 and extent[2] == pytest.approx(0.12)
    graspable = GraspableObject.from_mesh(vertices, faces)
    # The barrel is fitted as an elongated ellipsoid whose centre lies beyond the rod's end.
    barrel = max(graspable.regions, key=lambda r: r.area)
    assert SurfaceType(int(barrel.surface_type)) == SurfaceType.ELLIPSOID
    assert max(barrel.semi_axes) > 5.0 * min(barrel.semi_axes)
    assert barrel.center[2] < vertices[:, 2].min()
    result = plan_grasps(graspable, GRIPPER, PlanParams(robust_candidates=0, max_grasps=100))
    # The barrel's own ellipsoid postures (not the surface postures, which grasp the rod
    # wherever a pad lies on it, from its end too).
    around = [g for g in result.grasps
              if g.surface_id == barrel.id and g.candidate_index < SURFACE_FIRST_INDEX]
    assert len(around) >= 2, result.counts
    axis = np.array([0.0, 0.0, 1.0])
    for grasp in around:
        # Across the barrel: closing and approach perpendicular to the rod, centre on it.
        assert abs(grasp.rotation[:, 1] @ axis) < 0.05
        assert abs(grasp.rotation[:, 2] @ axis) < 0.05
        assert np.hypot(*grasp.position[:2]) < 0.002
        assert 0.02 < grasp.position[2] < 0.1
        assert 0.015 < grasp.opening_width < 0.02


@pytest.mark.parametrize('make', [
    lambda: SupportPlane((math.nan, 0.0, 1.0), 0.0),
    lambda: SupportPlane((0.0, 0.0, 1.0), math.inf),
    lambda: SupportPlane((0.0, 0.0, 0.0), 0.5),
    lambda: SupportPlane.from_coefficients((0.0, 0.0, 0.0, 0.5)),
    lambda: support_plane_from_coefficients((math.nan, 0.0, 1.0, 0.0)),
    lambda: support_plane_from_coefficients((0.0, 0.0, 0.0, -1.0)),
    lambda: PlanParams(max_approach_angle=-0.1),
    lambda: PlanParams(max_approach_angle=math.nan),
    lambda: PlanParams(min_separation_angle=-0.01),
    lambda: PlanParams(min_separation=-0.001),
    lambda: PlanParams(approach_direction=(0.0, 0.0, 0.0)),
    lambda: PlanParams(approach_direction=(math.nan, 0.0, -1.0)),
    lambda: PlanParams(standoff=-0.1),
    lambda: approach.within_approach_cone(np.eye(3)[None], (0.0, 0.0, -1.0), max_angle=-0.1),
])
def test_bad_values_are_rejected(make):
    with pytest.raises(ParameterError) as error:
        make()
    assert str(error.value)


def test_all_zero_plane_is_no_plane():
    assert support_plane_from_coefficients((0.0, 0.0, 0.0, 0.0)) is None
    plane = support_plane_from_coefficients((0.0, 0.0, 2.0, -0.2))
    assert plane.normal == (0.0, 0.0, 1.0) and plane.offset == pytest.approx(-0.1)
