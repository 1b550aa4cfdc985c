"""Tests of ``quadgrasp batch`` and of the grasp database the node serves from."""

import dataclasses
import inspect
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from quadgrasp_core.presentation.shapes import builtin_object
from quadgrasp_core.serving import plan_keys
from quadgrasp_core.serving.context import mesh_frame_context
from quadgrasp_core.serving.database import GraspDatabase, serve_from_database
from quadgrasp_core.serving.parameters import parameter_specs, settings_from_values
from quadgrasp_core.serving.plan_keys import plan_key
from quadgrasp_core.serving.requests import Outcome, PlanOutcome, PlanRequest
from quadgrasp_core.serving.service import GraspService
from quadgrasp_ros import cli
from quadgrasp_ros.cli_batch_ray import environment, environment_difference
from quadgrasp_ros.cli_batch_ray import runtime_env_option
from quadgrasp_ros.cli_io import load_mesh
from quadgrasp_ros.cli_parser import CliError
from quadgrasp_ros.cli_plan import plan_params_option
from timing import served_heap

OBJECTS = ('box', 'can', 'duck')
GRIPPERS = ('robotiq_2f85', 'franka_hand')
# Fields of a stored record that legitimately differ between runs (wall times).
TIMING_FIELDS = ('timings', 'decomposition_timings')


def write_meshes(folder, names):
    """Write the built-in shapes ``names`` as OBJ files and one broken file; return ``folder``."""
    import trimesh
    for name in names:
        vertices, faces = builtin_object(name)
        trimesh.Trimesh(vertices, faces, process=False).export(str(folder / f'{name}.obj'))
    (folder / 'broken.obj').write_text('this is not a mesh\n')
    return folder


@pytest.fixture(scope='module')
def mesh_dir(tmp_path_factory):
    """Return a folder with the three built-in shapes as OBJ files and one broken file."""
    return write_meshes(tmp_path_factory.mktemp('meshes'), OBJECTS)


def _batch(mesh_dir, out, *options):
    argv = ['batch', str(mesh_dir), '--out', str(out), '--no-progress']
    for gripper in GRIPPERS:
        argv += ['--gripper', gripper]
    return cli.main(argv + list(options))


@pytest.fixture(scope='module')
def batch_db(mesh_dir, tmp_path_factory):
    """Return the database of a one-worker batch over the folder with two grippers."""
    out = tmp_path_factory.mktemp('db') / 'grasps.sqlite'
    assert _batch(mesh_dir, out, '--workers', '1') == cli.EXIT_NO_GRASP  # the broken file
    return out


def _settings(args_top=10):
    """Return the settings hash of the default plan options (what batch uses)."""
    class Options:
        top, min_quality, support_plane, approach = args_top, None, None, None
        max_approach_angle = mass = density = metric = None
    return plan_keys.settings_hash(plan_params_option(Options()))


def records(path):
    """Return every stored plan as {(object_id, gripper): result JSON without timings}."""
    out = {}
    with GraspDatabase(path) as db:
        for object_id, gripper, settings in db.query(
                'SELECT object_id, gripper, settings_hash FROM plans'):
            document = db.plan_document(object_id, gripper, settings)
            result = document['results'][0]
            for field in TIMING_FIELDS:
                result.pop(field)
            out[object_id, gripper] = (document['gripper'], result)
    return out


def test_database_holds_every_pair_and_the_failure(batch_db, mesh_dir):
    with GraspDatabase(batch_db) as db:
        assert db.counts()['objects'] == 3
        assert db.counts()['plans'] == 6
        failures = db.query('SELECT source, gripper, stage, error FROM failures')
        plans = db.query('SELECT object_id, gripper, n_grasps, planner_version FROM plans')
        grasps = db.query('SELECT COUNT(*) FROM grasps')[0][0]
        indexes = {row[0] for row in db.query(
            'SELECT name FROM sqlite_master WHERE type = ?', ('index',))}
    assert {(p[0], p[1]) for p in plans} == {(o, g) for o in OBJECTS for g in GRIPPERS}
    assert grasps == sum(p[2] for p in plans) > 0
    assert all(p[3].startswith('quadgrasp_ros ') for p in plans)
    assert sorted((f[1], f[2]) for f in failures) == sorted((g, 'load') for g in GRIPPERS)
    assert all(f[0] == str(mesh_dir / 'broken.obj') and 'no triangles' in f[3]
               for f in failures)
    assert {'objects_object_id', 'plans_digest', 'plans_object_id'} <= indexes


def test_records_equal_quadgrasp_plan_json(batch_db, mesh_dir, tmp_path, capsys):
    stored = records(batch_db)
    for name in OBJECTS:
        for gripper in GRIPPERS:
            out = tmp_path / f'{name}_{gripper}.json'
            assert cli.main(['plan', str(mesh_dir / f'{name}.obj'), '--gripper', gripper,
                             '--json', str(out), '--no-progress']) == cli.EXIT_OK
            document = json.loads(out.read_text())
            result = document['results'][0]
            for field in TIMING_FIELDS:
                result.pop(field)
            assert stored[name, gripper] == (document['gripper'], result), (name, gripper)
    capsys.readouterr()


def test_plan_document_has_the_plan_json_format(batch_db):
    with GraspDatabase(batch_db) as db:
        document = db.plan_document('duck', 'robotiq_2f85', _settings())
        row = db.query('SELECT quality, x, y, z, qx, qy, qz, qw FROM grasps JOIN plans USING '
                       "(plan_id) WHERE object_id = 'duck' AND gripper = 'robotiq_2f85' AND "
                       'rank = 1')[0]
    assert document['format'] == 'quadgrasp-plan'
    assert document['params'] == {'top': 10, 'min_quality': None, 'timeout': None,
                                  'scale': 1.0}
    best = document['results'][0]['grasps'][0]
    assert row == (best['quality'], *best['position'], *best['quaternion_xyzw'])


def test_rerun_skips_everything(batch_db, mesh_dir, capsys):
    before = records(batch_db)
    capsys.readouterr()
    assert _batch(mesh_dir, batch_db, '--workers', '1') == cli.EXIT_OK
    out = capsys.readouterr().out
    assert '0 written, 8 skipped, 0 failed' in out
    assert records(batch_db) == before


def test_two_workers_give_the_records_of_one(batch_db, mesh_dir, tmp_path, capsys):
    out = tmp_path / 'pool.sqlite'
    assert _batch(mesh_dir, out, '--workers', '2') == cli.EXIT_NO_GRASP
    assert 'pool, 2 workers' in capsys.readouterr().out
    assert records(out) == records(batch_db)


def default_sigint():
    """
    Give a child process SIGINT's default action (``preexec_fn`` of its ``Popen``).

    A harness that starts the tests as a background job leaves SIGINT ignored, the children
    inherit that, and Python then never raises KeyboardInterrupt: the batch would run to its
    end instead of stopping.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_leaves_a_consistent_database_and_the_rerun_finishes(
        batch_db, mesh_dir, tmp_path, repo_root):
    out = tmp_path / 'interrupted.sqlite'
    argv = [sys.executable, '-m', 'quadgrasp_ros.cli', 'batch', str(mesh_dir), '--out',
            str(out), '--workers', '1', '--no-progress']
    for gripper in GRIPPERS:
        argv += ['--gripper', gripper]
    process = subprocess.Popen(argv, cwd=repo_root, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    deadline = time.monotonic() + 60.0
    plans = 0
    while time.monotonic() < deadline and process.poll() is None:
        if out.exists():
            try:
                with sqlite3.connect(out) as connection:
                    plans = connection.execute('SELECT COUNT(*) FROM plans').fetchone()[0]
            except sqlite3.OperationalError:  # the schema is being created
                plans = 0
            if plans >= 1:
                break
        time.sleep(0.01)
    assert plans >= 1 and process.poll() is None, 'the batch ended before it was interrupted'
    os.kill(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert 'interrupted' in stdout
    with sqlite3.connect(out) as connection:
        assert connection.execute('PRAGMA integrity_check').fetchone() == ('ok',)
        written, = connection.execute('SELECT COUNT(*) FROM plans').fetchone()
        stored, expected = connection.execute(
            'SELECT (SELECT COUNT(*) FROM grasps), (SELECT SUM(n_grasps) FROM plans)'
        ).fetchone()
    assert 1 <= written < 6 and stored == expected
    result = subprocess.run(argv, cwd=repo_root, capture_output=True, text=True, timeout=120)
    assert result.returncode in (cli.EXIT_OK, cli.EXIT_NO_GRASP), result.stderr
    assert f'{6 - written} written' in result.stdout
    assert records(out) == records(batch_db)


def test_ray_gives_the_records_of_the_pool(batch_db, mesh_dir, tmp_path, capsys):
    ray = pytest.importorskip('ray')
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / 'ray.sqlite'
        assert _batch(mesh_dir, out, '--backend', 'ray') == cli.EXIT_NO_GRASP
    finally:
        ray.shutdown()
    assert records(out) == records(batch_db)
    capsys.readouterr()


def test_export_to_parquet_holds_every_grasp_of_the_database(batch_db, mesh_dir, tmp_path,
                                                             capsys):
    parquet = pytest.importorskip('pyarrow.parquet')
    alone = tmp_path / 'alone.parquet'
    assert cli.main(['batch', '--out', str(batch_db), '--export', str(alone)]) == cli.EXIT_OK
    assert 'exported' in capsys.readouterr().out
    after = tmp_path / 'after.parquet'  # with INPUTs: what the database holds after the batch
    assert _batch(mesh_dir, batch_db, '--workers', '1', '--export', str(after)) == cli.EXIT_OK
    capsys.readouterr()
    with GraspDatabase(batch_db) as db:
        stored = db.query(
            'SELECT p.object_id, o.digest, p.gripper, p.settings_hash, g.rank, g.quality, '
            'g.epsilon, g.opening_width, g.surface_id, g.surface_type, g.x, g.y, g.z, g.qx, '
            'g.qy, g.qz, g.qw, g.min_grip_force, g.weight_margin, g.robustness, g.grasp_json '
            'FROM grasps AS g JOIN plans AS p USING (plan_id) JOIN objects AS o ON '
            'o.digest = p.digest')
    names = ('object_id', 'digest', 'gripper', 'settings_hash', 'rank', 'quality', 'epsilon',
             'opening_width', 'surface_id', 'surface_type', 'x', 'y', 'z', 'qx', 'qy', 'qz',
             'qw', 'min_grip_force', 'weight_margin', 'robustness', 'grasp_json')
    for path in (alone, after):
        table = parquet.read_table(path)
        assert table.num_rows == len(stored) > 0
        assert table.schema.field('rank').type == 'int64'
        assert table.schema.field('quality').type == 'double'
        rows = table.to_pylist()
        exported = sorted(tuple(row[name] for name in names) for row in rows)
        assert exported == sorted(tuple(row) for row in stored)
        for row in rows:  # the JSON column is the whole plan JSON grasp
            grasp = json.loads(row['grasp_json'])
            assert (grasp['rank'], grasp['quality'], grasp['position']) == (
                row['rank'], row['quality'], [row['x'], row['y'], row['z']])
        assert {row['object_id'] for row in rows} == set(OBJECTS)
        assert {row['gripper'] for row in rows} == set(GRIPPERS)


def test_export_needs_an_existing_database(tmp_path, capsys):
    pytest.importorskip('pyarrow')
    assert cli.main(['batch', '--out', str(tmp_path / 'missing.sqlite'), '--export',
                     str(tmp_path / 'x.parquet')]) == cli.EXIT_ERROR
    assert 'no such grasp database' in capsys.readouterr().err
    assert not (tmp_path / 'missing.sqlite').exists()


def test_list_file_and_builtin_inputs(mesh_dir, tmp_path, capsys):
    listing = tmp_path / 'list.txt'
    listing.write_text(f'# two objects\n{mesh_dir / "duck.obj"}\n\nsphere\n')
    out = tmp_path / 'listed.sqlite'
    assert cli.main(['batch', f'@{listing}', '--out', str(out), '--workers', '1',
                     '--no-progress']) == cli.EXIT_OK
    with GraspDatabase(out) as db:
        assert sorted(r[0] for r in db.query('SELECT object_id FROM objects')) == [
            'duck', 'sphere']
    capsys.readouterr()


def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    assert cli.main(['batch', str(tmp_path / 'missing.obj'), '--out',
                     str(tmp_path / 'x.sqlite')]) == cli.EXIT_ERROR
    assert 'no such file' in capsys.readouterr().err
    not_a_db = tmp_path / 'text.sqlite'
    not_a_db.write_text('hello\n' * 100)
    assert cli.main(['batch', 'box', '--out', str(not_a_db)]) == cli.EXIT_ERROR
    assert 'not a grasp database' in capsys.readouterr().err
    for option in (['--ship-code'], ['--runtime-env', '{}']):
        assert cli.main(['batch', 'box', '--out', str(tmp_path / 'y.sqlite'),
                         *option]) == cli.EXIT_ERROR
        assert f'{option[0]} needs --backend ray' in capsys.readouterr().err


def test_runtime_env_from_json_yaml_and_shipped_code(tmp_path, repo_root):
    assert runtime_env_option(None, False) is None
    assert runtime_env_option('{"env_vars": {"A": "1"}}', False) == {'env_vars': {'A': '1'}}
    (tmp_path / 'env.yaml').write_text('pip: [numpy]\npy_modules: [/opt/extra]\n')
    shipped = runtime_env_option(str(tmp_path / 'env.yaml'), True)
    assert shipped == {'pip': ['numpy'], 'py_modules': [
        '/opt/extra', str(repo_root / 'quadgrasp_core'), str(repo_root / 'quadgrasp_ros')]}
    for bad in ('[1, 2]', '{not json', str(tmp_path)):
        with pytest.raises(CliError, match='--runtime-env'):
            runtime_env_option(bad, False)


def test_a_worker_environment_that_differs_is_named():
    ours = environment()
    assert ours['python'] == '.'.join(map(str, sys.version_info[:3]))
    assert len(ours['code']) == 32 and ours['packages']['numpy'] == np.__version__
    assert environment_difference(ours, dict(ours)) == ''
    other = dict(ours, code='0' * 32, packages=dict(ours['packages'], numpy='1.0.0'))
    difference = environment_difference(ours, other)
    assert f'quadgrasp code {"0" * 32} (driver {ours["code"]})' in difference
    assert f'numpy 1.0.0 (driver {np.__version__})' in difference
    assert 'python' not in difference


def test_a_memory_error_is_raised_for_ray_to_retry_and_recorded_by_the_pool(monkeypatch):
    from quadgrasp_core.gripper import load_gripper
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_ros.cli_batch_job import run_job
    from quadgrasp_ros.cli_batch_ray import RETRIED_EXCEPTIONS

    def exhausted(*args, **kwargs):
        raise MemoryError('no room')

    monkeypatch.setattr(GraspableObject, 'from_mesh', exhausted)
    gripper = load_gripper('robotiq_2f85')
    job = {'item': {'spec': 'box', 'source': 'builtin:box', 'name': 'box', 'size': None,
                    'mtime_ns': None},
           'scale': 1.0, 'grippers': [(gripper, plan_keys.gripper_hash(gripper))],
           'base': None, 'lowest': False, 'timeout': None, 'options': {}, 'version': 'v',
           'failure_key': 'k'}
    records = run_job(job)
    assert [(r['kind'], r['stage']) for r in records] == [('failure', 'decompose')]
    assert 'MemoryError: no room' in records[0]['error']
    with pytest.raises(MemoryError, match='no room'):
        run_job(job, raising=RETRIED_EXCEPTIONS)


# ---- the node's side: serving a request from the database ----

def _node_settings(path):
    values = {spec.name: spec.default for spec in parameter_specs()}
    values['grasp_database'] = str(path)
    return settings_from_values(values)


def _request(mesh_dir, name):
    mesh = load_mesh(str(mesh_dir / f'{name}.obj'))
    return PlanRequest(vertices=mesh.vertices, faces=mesh.faces, n_faces=len(mesh.faces),
                       n_vertices=len(mesh.vertices))


def _grasp_values(result):
    return [(g.rank, tuple(np.asarray(g.position).tolist()),
             tuple(np.asarray(g.rotation).ravel().tolist()), g.quality, g.epsilon,
             g.opening_width, g.surface_id, int(g.surface_type),
             tuple((c.area, c.e_n, c.e_n_ciocarlie) for c in g.contacts),
             g.pregrasp_distance, g.min_grip_force, g.weight_margin,
             np.nan_to_num(g.robustness, nan=-1.0)) for g in result.grasps]


def test_database_answer_matches_the_live_plan_in_milliseconds(batch_db, mesh_dir):
    settings = _node_settings(batch_db)
    request = _request(mesh_dir, 'can')
    service = GraspService()
    try:
        started = time.perf_counter()
        live = service.plan(request, dataclasses.replace(settings, grasp_database=''))
        cold = time.perf_counter() - started
    finally:
        service.shutdown()
    assert live.code == Outcome.SUCCESS
    # The gripper, PlanParams and support plane GraspService._plan builds for this request.
    context = mesh_frame_context(request, settings)
    params = dataclasses.replace(settings.plan_params, **context.changes)
    assert plan_key(params, settings.gripper, support=context.support)[2] == _settings()
    with GraspDatabase(batch_db, readonly=True) as db:
        outcome = PlanOutcome(Outcome.INTERNAL_ERROR, '')
        with served_heap():
            started = time.perf_counter()
            assert serve_from_database(db, request, settings, settings.gripper, params,
                                       outcome)
            served = time.perf_counter() - started
        by_name = PlanOutcome(Outcome.INTERNAL_ERROR, '')
        named = dataclasses.replace(request, vertices=None, faces=None, object_id='can')
        assert serve_from_database(db, named, settings, settings.gripper, params, by_name)
        other = dataclasses.replace(params, max_grasps=3)
        assert not serve_from_database(db, request, settings, settings.gripper, other,
                                       PlanOutcome(Outcome.INTERNAL_ERROR, ''))
    assert outcome.code == Outcome.SUCCESS and outcome.message.endswith('(from database)')
    assert outcome.cache_hit is True
    assert _grasp_values(outcome.result) == _grasp_values(live.result)
    assert _grasp_values(by_name.result) == _grasp_values(live.result)
    assert outcome.result.counts == {k: int(v) for k, v in live.result.counts.items()}
    assert served < 0.05 and served < cold / 20, (served, cold)


@pytest.mark.skipif('grasp_database' not in inspect.getsource(GraspService),
                    reason='GraspService._plan does not consult settings.grasp_database yet '
                           '(the hook of docs/batch.md, "The node")')
def test_service_answers_from_the_database(batch_db, mesh_dir):
    settings = _node_settings(batch_db)
    request = _request(mesh_dir, 'duck')
    live_settings = dataclasses.replace(settings, grasp_database='')
    service = GraspService()
    try:
        live = service.plan(request, live_settings)
        with served_heap():
            started = time.perf_counter()
            stored = service.plan(request, settings)
            served = time.perf_counter() - started
    finally:
        service.shutdown()
    assert stored.code == live.code == Outcome.SUCCESS
    assert stored.message.endswith('(from database)') and stored.cache_hit is True
    assert _grasp_values(stored.result) == _grasp_values(live.result)
    assert served < 0.05


@pytest.mark.skipif('grasp_database' not in inspect.getsource(GraspService),
                    reason='GraspService._plan does not consult settings.grasp_database yet')
def test_node_answers_from_the_database_with_grasp_markers(batch_db, mesh_dir):
    rclpy = pytest.importorskip('rclpy')
    from msg_adapters.markers import NS_GRASPS
    from msg_adapters.services import plan_request
    from quadgrasp_interfaces.srv import PlanGrasps
    from quadgrasp_ros.grasp_planner import GraspPlannerNode
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    context = Context()
    rclpy.init(context=context)
    namespace = '/batch_database_node'
    client_node = rclpy.create_node('batch_test_client', context=context, namespace=namespace)
    arrays = []
    client_node.create_subscription(MarkerArray, 'clusters', arrays.append, latched)
    node = GraspPlannerNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('grasp_database', value=str(batch_db))])
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    try:
        client = client_node.create_client(PlanGrasps, 'plan_grasps')
        assert client.wait_for_service(timeout_sec=10.0)
        request = _request(mesh_dir, 'duck')
        future = client.call_async(plan_request(request.vertices, request.faces,
                                                frame_id='from_database'))
        executor.spin_until_future_complete(future, timeout_sec=60.0)
        response = future.result()
        assert response.success and response.cache_hit, response.message
        assert response.message.endswith('(from database)')

        def found():
            return next((a for a in arrays if len(a.markers) > 1
                         and a.markers[1].header.frame_id == 'from_database'), None)

        deadline = time.monotonic() + 30.0
        while found() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        markers = found()
        assert markers is not None, 'no markers for the database answer'
        assert {m.ns for m in markers.markers[1:]} == {NS_GRASPS}
        drawn = min(len(response.qualities), node.settings.marker_grasps)
        assert len(markers.markers) - 1 == drawn > 0
    finally:
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
        client_node.destroy_node()
        rclpy.shutdown(context=context)
