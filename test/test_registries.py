"""A metric, a selection check, a pose check and a posture generator registered here, in plans."""

import json
import math
import sqlite3

from msg_adapters.responses import fill_response
import numpy as np
import pytest
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates import posture_generators
from quadgrasp_core.grasping.candidates.evaluate import evaluate_candidates
from quadgrasp_core.grasping.metrics import Metric, METRICS
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.grasping.rejections import Check, CHECKS, count_keys, no_grasp_explanation
from quadgrasp_core.grasping.rejections import POSE_CHECKS, PoseCheck
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Scene
from quadgrasp_core.serving import plan_keys, records
from quadgrasp_core.serving.database import DatabaseError, GraspDatabase
from quadgrasp_core.serving.database_schema import SCHEMA_VERSION
from quadgrasp_core.serving.requests import Outcome, PlanOutcome
from quadgrasp_interfaces.srv import PlanGrasps
from quadgrasp_ros import cli
from quadgrasp_ros.cli_io import load_mesh
from std_msgs.msg import Header

OBJECT = 'bottle'
# Height scale of the test metric, metres: value exp(-z / HEIGHT_SCALE), positive and larger
# for lower grasps (metric values are >= 0, larger is better).
HEIGHT_SCALE = 0.05
# The test check rejects grasps whose approach axis (gripper z) has a world z component above
# this: they approach from below, pointing up.
UP = 0.5
KEY = 'rejected_upward'


def _lowest(grasps, context):
    """Return exp(-z / HEIGHT_SCALE) of each grasp centre's height (the test metric)."""
    return np.exp(-np.array([g.position[2] for g in grasps]) / HEIGHT_SCALE)


def _upward(grasps, context):
    """Reject the grasps that approach from below (the test check); keep them unchanged."""
    return grasps, np.array([np.asarray(g.rotation)[2, 2] > UP for g in grasps])


def _approaches_up(grasp):
    return float(np.asarray(grasp.rotation)[2, 2]) > UP


@pytest.fixture(scope='module')
def registered():
    """Register the test metric and check for this module's tests; unregister afterwards."""
    METRICS.register('lowest', Metric('exp(-height / 5 cm) of the grasp centre', '1',
                                      compute=_lowest))
    CHECKS.register('upward', Check(KEY, _upward, 'the approach axis points up',
                                    'approach from above'))
    yield
    METRICS.unregister('lowest')
    CHECKS.unregister('upward')


@pytest.fixture(scope='module')
def plan(registered):
    mesh = load_mesh(OBJECT)
    graspable = GraspableObject.from_mesh(mesh.vertices, mesh.faces, name=OBJECT)
    gripper = load_gripper('robotiq_2f85')
    params = PlanParams(metric='lowest', max_grasps=6)
    return mesh, graspable, gripper, params, plan_grasps(graspable, gripper, params)


def _expected(grasp):
    return math.exp(-float(grasp.position[2]) / HEIGHT_SCALE)


def test_the_ranking_follows_the_registered_metric(plan):
    _, _, _, _, result = plan
    assert result.grasps
    for grasp in result.grasps:
        assert grasp.ranking_metric == 'lowest'
        assert grasp.quality == pytest.approx(_expected(grasp), rel=1e-12)
        assert grasp.metrics['lowest'] == pytest.approx(_expected(grasp), rel=1e-12)
        assert set(grasp.metrics) == set(METRICS.names())
    heights = [float(g.position[2]) for g in result.grasps]
    assert heights == sorted(heights)  # best (lowest) first; thinning keeps the order
    # The best grasp is the lowest of all that passed every check (sorted here, by height).
    feasible = [c for c in result.candidates
                if result.verdicts[(c.surface_id, c.candidate_index)] == 'feasible']
    assert len(feasible) == result.counts['feasible']
    lowest = sorted(feasible, key=lambda c: float(c.position[2]))[0]
    assert float(result.grasps[0].position[2]) == pytest.approx(float(lowest.position[2]),
                                                                abs=1e-12)


def test_the_registered_check_counts_and_removes_its_grasps(plan):
    _, _, _, _, result = plan
    assert KEY in count_keys()
    # It runs after the built-in checks: of the candidates they passed (no support plane,
    # obstacle or approach cone here: all but those the grip force rejected), it rejects
    # exactly those approaching from below.
    reached = [c for c in result.candidates
               if result.verdicts[(c.surface_id, c.candidate_index)] != 'rejected_grip_force']
    upward = [c for c in reached if _approaches_up(c)]
    assert len(upward) > 0
    assert result.counts[KEY] == len(upward)
    for c in upward:
        assert result.verdicts[(c.surface_id, c.candidate_index)] == KEY
    assert not any(_approaches_up(g) for g in result.grasps)
    rejected = sum(v for k, v in result.counts.items() if k.startswith('rejected_'))
    assert rejected + result.counts['feasible'] == result.counts['candidates_generated']
    text = no_grasp_explanation(result.counts, 0.085, 200.0, 0.0)
    assert f'{len(upward)} upward' in text


def test_the_cli_json_carries_the_registered_metric_and_count(plan, tmp_path):
    _, _, _, _, result = plan
    path = tmp_path / 'plan.json'
    assert cli.main(['plan', OBJECT, '--metric', 'lowest', '--top', '6', '--json', str(path),
                     '--no-progress']) == cli.EXIT_OK
    (entry,) = json.loads(path.read_text())['results']
    assert entry['counts'][KEY] == result.counts[KEY]
    assert len(entry['grasps']) == len(result.grasps)
    for document in entry['grasps']:
        assert document['ranking_metric'] == 'lowest'
        assert list(document['metrics']) == list(METRICS.names())
        assert document['metrics']['lowest'] == pytest.approx(
            math.exp(-document['position'][2] / HEIGHT_SCALE), rel=1e-12)
        assert document['metrics']['l1'] == document['quality_l1']  # the old keys stay
        assert document['metrics']['robust'] == document['robustness']


def test_the_database_stores_every_registered_metric(plan, tmp_path):
    mesh, graspable, gripper, params, result = plan
    decomposition = graspable.decomposition
    entry = records.plan_result_json(mesh, decomposition, result, 'grasps', result.timings)
    key = plan_keys.settings_hash(params)
    record = records.plan_record(
        records.object_record(graspable.digest, OBJECT, mesh, decomposition),
        plan_keys.settings_dict(params), key, gripper, plan_keys.gripper_hash(gripper), entry,
        result.grasps, 'test')
    with GraspDatabase(tmp_path / 'grasps.sqlite') as database:
        plan_id = database.write_plan(record)
        rows = database.query('SELECT rank, value FROM grasp_metrics WHERE plan_id = ? AND '
                              "metric = 'lowest' ORDER BY rank", (plan_id,))
        stored = database.lookup(graspable.digest, gripper, key)
    assert [rank for rank, _ in rows] == [g.rank for g in result.grasps]
    for (_, value), grasp, back in zip(rows, result.grasps, stored.grasps):
        assert value == pytest.approx(_expected(grasp), rel=1e-12)
        assert back.metrics['lowest'] == pytest.approx(_expected(grasp), rel=1e-12)
        assert back.metrics['margin'] == pytest.approx(grasp.weight_margin, rel=1e-12)


def test_a_schema_1_database_is_migrated_on_a_writable_open(plan, tmp_path):
    mesh, graspable, gripper, params, result = plan
    decomposition = graspable.decomposition
    key = plan_keys.settings_hash(params)
    record = records.plan_record(
        records.object_record(graspable.digest, OBJECT, mesh, decomposition),
        plan_keys.settings_dict(params), key, gripper, plan_keys.gripper_hash(gripper),
        records.plan_result_json(mesh, decomposition, result, 'grasps', result.timings),
        result.grasps, 'test')
    path = tmp_path / 'old.sqlite'
    with GraspDatabase(path) as database:
        database.write_plan(record)
    # Make it a version 1 file: no grasp_metrics table, grasp documents without 'metrics'.
    with sqlite3.connect(path) as old:
        old.execute('DROP TABLE grasp_metrics')
        for rank, text in old.execute('SELECT rank, grasp_json FROM grasps').fetchall():
            document = json.loads(text)
            del document['metrics']
            old.execute('UPDATE grasps SET grasp_json = ? WHERE rank = ?',
                        (json.dumps(document), rank))
        old.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    old.close()
    with pytest.raises(DatabaseError, match='migrate'):
        GraspDatabase(path, readonly=True)
    with GraspDatabase(path) as database:
        stored = database.lookup(graspable.digest, gripper, key)
        version = database.query("SELECT value FROM meta WHERE key = 'schema_version'")
    assert version == [(str(SCHEMA_VERSION),)]
    for grasp, back in zip(result.grasps, stored.grasps):
        assert back.metrics['margin'] == pytest.approx(grasp.weight_margin, rel=1e-12)
        assert back.metrics['l1'] == pytest.approx(grasp.quality_l1, rel=1e-12)
        assert 'lowest' not in back.metrics  # an old record never had it


def test_fill_response_carries_every_registered_metric(plan):
    _, _, _, _, result = plan
    response = PlanGrasps.Response()
    outcome = PlanOutcome(Outcome.SUCCESS, 'grasps', result=result)
    fill_response(response, outcome, Header(frame_id='base'))
    names = list(response.metric_names)
    assert names == list(METRICS.names()) and names[-1] == 'lowest'
    values = np.array(response.metric_values).reshape(len(result.grasps), len(names))
    for row, grasp in zip(values, result.grasps):
        assert row[names.index('lowest')] == pytest.approx(_expected(grasp), rel=1e-12)
        assert row[names.index('margin')] == pytest.approx(grasp.weight_margin, rel=1e-12)
        assert row[names.index('l1')] == pytest.approx(grasp.quality_l1, rel=1e-12)


def test_a_registered_posture_generator_adds_its_postures_after_the_built_ins(plan):
    _, graspable, gripper, _, _ = plan
    region = next(r for r in graspable.regions
                  if SurfaceType(int(r.surface_type)) == SurfaceType.PLANE)
    built_in = posture_generators.region_postures(region, None, gripper, graspable.mesh, None)
    assert built_in
    extra = built_in[0]

    def applies(region, frame, plane):
        return SurfaceType(int(region.surface_type)) == SurfaceType.PLANE

    posture_generators.GENERATORS.register('test_extra', posture_generators.PostureGenerator(
        applies, lambda region, frame, gripper, mesh, plane: [extra]))
    try:
        listed = posture_generators.region_postures(region, None, gripper, graspable.mesh,
                                                    None)
    finally:
        posture_generators.GENERATORS.unregister('test_extra')
    assert len(listed) == len(built_in) + 1 and listed[-1] is extra
    assert [_posture_key(p) for p in listed[:-1]] == [_posture_key(p) for p in built_in]
    again = posture_generators.region_postures(region, None, gripper, graspable.mesh, None)
    assert [_posture_key(p) for p in again] == [_posture_key(p) for p in built_in]


def _posture_key(posture):
    return (posture.surface_id, posture.index, tuple(np.asarray(posture.position).tolist()),
            tuple(np.asarray(posture.rotation).ravel().tolist()))


# ---- a candidate-stage (pose) check registered here

NARROW_KEY = 'rejected_narrow'
# The test pose check rejects closed poses whose touch width is below this, metres.
NARROW = 0.03


def _narrow(poses, i):
    """Reject a pose whose pads touch less than NARROW apart (the test pose check)."""
    return NARROW_KEY if float(poses.closed.width[i]) < NARROW else None


def test_a_registered_pose_check_counts_and_removes_its_candidates():
    mesh = load_mesh(OBJECT)
    graspable = GraspableObject.from_mesh(mesh.vertices, mesh.faces, name=OBJECT)
    gripper = load_gripper('robotiq_2f85')
    scene = Scene.of(graspable)
    before = evaluate_candidates(scene, gripper)
    narrow = [c for c in before.candidates if c.opening_width < NARROW]
    assert narrow, 'the bottle needs candidates narrower than the test threshold'
    POSE_CHECKS.register('narrow', PoseCheck(NARROW_KEY, _narrow, 'the pads touch too close'))
    try:
        assert NARROW_KEY in count_keys()
        after = evaluate_candidates(scene, gripper)
    finally:
        POSE_CHECKS.unregister('narrow')
    assert NARROW_KEY not in count_keys()
    assert all(c.opening_width >= NARROW for c in after.candidates)

    def keys(grasps):
        return [(g.surface_id, g.candidate_index) for g in grasps]
    # The wide candidates are untouched (same keys, same order); the narrow ones it rejected
    # (it runs after the built-in pose checks, before the quality).
    assert keys(after.candidates) == keys(c for c in before.candidates
                                          if c.opening_width >= NARROW)
    assert after.counts[NARROW_KEY] >= len(narrow)
    for c in narrow:
        assert after.verdicts[(c.surface_id, c.candidate_index)] == NARROW_KEY
    rejected = sum(v for k, v in after.counts.items() if k.startswith('rejected_'))
    assert rejected + after.counts['feasible'] == after.counts['candidates_generated']
