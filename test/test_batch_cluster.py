"""
``quadgrasp batch`` on a Ray cluster of separate processes that cannot see the input meshes.

A head without CPUs and two worker nodes of one CPU each (``ray_cluster.LocalCluster``, each
node in its own namespaces, the mesh folder covered on the worker nodes), the batch connecting
by ``--address``: the records equal the process pool's and the worker nodes made them; a
worker node killed mid-run is survived with the same records; an interrupted driver resumes;
a driver whose quadgrasp code differs from the workers' has its records refused, unless it
ships its code. Skipped, with the reason, where Ray or user namespaces cannot start. Marked
``cluster`` (``-m 'not cluster'`` deselects it); 2-3 minutes on 2 loaded cores.
"""

import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time

import pytest
from quadgrasp_ros import cli
from ray_cluster import LocalCluster, Unavailable
from test_batch import default_sigint, records, write_meshes

OBJECTS = ('box', 'can', 'duck', 'sphere', 'torus', 'capsule')
GRIPPERS = ('robotiq_2f85', 'franka_hand')
PAIRS = len(OBJECTS) * len(GRIPPERS)
# Seconds a batch on the cluster may take (it takes 10-40 s).
BATCH_TIMEOUT = 300

pytestmark = pytest.mark.cluster


@pytest.fixture(scope='module')
def meshes(tmp_path_factory):
    """Return a folder of built-in shapes as OBJ files and one broken file."""
    return write_meshes(tmp_path_factory.mktemp('cluster_meshes'), OBJECTS)


def _argv(inputs, out, *options):
    argv = ['batch', *map(str, inputs), '--out', str(out), '--no-progress', *options]
    for gripper in GRIPPERS:
        argv += ['--gripper', gripper]
    return argv


@pytest.fixture(scope='module')
def pool_db(meshes, tmp_path_factory):
    """Return the database of the process pool (2 workers) over the folder."""
    out = tmp_path_factory.mktemp('pool') / 'pool.sqlite'
    assert cli.main(_argv([meshes], out, '--workers', '2')) == cli.EXIT_NO_GRASP
    return out


@pytest.fixture(scope='module')
def driver_only(tmp_path_factory):
    """Return a folder that the worker nodes cannot see either (for code of the driver)."""
    return tmp_path_factory.mktemp('driver_only')


@pytest.fixture(scope='module')
def cluster(meshes, driver_only, repo_root):
    """Yield a started ``LocalCluster`` whose worker nodes see neither folder."""
    pytest.importorskip('ray')
    # A short root: Ray's socket paths live under it.
    cluster = LocalCluster(tempfile.mkdtemp(prefix='qgray', dir='/tmp'),
                           [meshes, driver_only], repo_root)
    try:
        cluster.report = cluster.start()
    except Unavailable as error:
        cluster.stop()
        pytest.skip(f'no Ray cluster on this machine: {error}')
    except BaseException:
        cluster.stop()
        raise
    yield cluster
    cluster.stop()


def _run(cwd, argv):
    """Start ``quadgrasp`` with ``argv`` in a subprocess importing from ``cwd``; return it."""
    env = {key: value for key, value in os.environ.items() if key != 'PYTHONPATH'}
    return subprocess.Popen([sys.executable, '-m', 'quadgrasp_ros.cli', *argv], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)


def _finish(process):
    """Return (exit status, stdout, stderr) of a batch, killed after ``BATCH_TIMEOUT``."""
    try:
        stdout, stderr = process.communicate(timeout=BATCH_TIMEOUT)
    except subprocess.TimeoutExpired:
        process.kill()
        stdout, stderr = process.communicate()
    return process.returncode, stdout, stderr


def _nodes(stdout):
    """Return {node id prefix: records} of the summary's ``nodes`` row."""
    row = next(line for line in stdout.splitlines() if line.strip().startswith('nodes'))
    return {node: int(count) for node, count in re.findall(r'(\w{8})@\S+ (\d+) records', row)}


def _plans(path):
    with sqlite3.connect(path) as connection:
        return connection.execute('SELECT COUNT(*) FROM plans').fetchone()[0]


def test_worker_nodes_cannot_see_the_meshes(cluster, meshes, driver_only):
    assert len(list(meshes.iterdir())) == len(OBJECTS) + 1
    assert len(cluster.report['workers']) == 2
    assert len(cluster.report['nodes']) == 3  # with the head, which has no CPU
    assert [seen for _, _, seen in cluster.report['seen']] == [[[], []], [[], []]]
    assert sorted(cluster.node_ids) == sorted(cluster.report['workers'])


def test_cluster_records_equal_the_pool_and_the_worker_nodes_made_them(
        cluster, meshes, pool_db, tmp_path, repo_root):
    out = tmp_path / 'cluster.sqlite'
    status, stdout, stderr = _finish(_run(repo_root, _argv(
        [meshes], out, '--backend', 'ray', '--address', cluster.address)))
    assert status == cli.EXIT_NO_GRASP, stderr  # the broken file, read by the driver
    assert f'{PAIRS} written, 0 skipped, 2 failed' in stdout
    nodes = _nodes(stdout)
    workers = {node[:8] for node in cluster.node_ids}
    assert set(nodes) == workers and all(count > 0 for count in nodes.values())
    assert sum(nodes.values()) == PAIRS
    assert records(out) == records(pool_db)
    with sqlite3.connect(out) as connection:
        stages = connection.execute('SELECT stage, error FROM failures').fetchall()
    assert [stage for stage, _ in stages] == ['load', 'load']
    assert all('no triangles' in error for _, error in stages)


def test_other_code_on_the_workers_is_refused_unless_shipped(cluster, meshes, driver_only,
                                                             tmp_path, repo_root):
    # Ray gives the workers the driver's sys.path: the copy must be out of their sight.
    code = driver_only / 'code'
    for package in ('quadgrasp_core', 'quadgrasp_ros', 'config'):
        shutil.copytree(repo_root / package, code / package)
    with open(code / 'quadgrasp_ros' / 'cli_batch_job.py', 'a', encoding='utf-8') as file:
        file.write('# a change the worker nodes do not have\n')
    box = meshes / 'box.obj'
    status, stdout, stderr = _finish(_run(code, _argv(
        [box], tmp_path / 'refused.sqlite', '--backend', 'ray', '--address', cluster.address)))
    assert status == cli.EXIT_NO_GRASP
    assert '0 written, 0 skipped, 2 failed' in stdout
    assert 'runs another environment' in stderr and 'quadgrasp code' in stderr
    assert 'refused: quadgrasp code' in stdout
    status, stdout, stderr = _finish(_run(code, _argv(
        [box], tmp_path / 'shipped.sqlite', '--backend', 'ray', '--address', cluster.address,
        '--ship-code')))
    assert status == cli.EXIT_OK, stderr
    assert '2 written, 0 skipped, 0 failed' in stdout
    assert sum(_nodes(stdout).values()) == 2


def _first_record(out, process, ready=lambda: True):
    """Wait until ``out`` holds a plan and ``ready()``; return False if the batch ended first."""
    deadline = time.monotonic() + BATCH_TIMEOUT
    while time.monotonic() < deadline and process.poll() is None:
        try:
            first = out.exists() and _plans(out) >= 1
        except sqlite3.OperationalError:  # the schema is being created
            first = False
        if first and ready():
            return True
        time.sleep(0.05)
    return False


def test_an_interrupted_driver_resumes_with_the_same_records(cluster, meshes, pool_db,
                                                             tmp_path, repo_root):
    out = tmp_path / 'interrupted.sqlite'
    argv = _argv([meshes], out, '--backend', 'ray', '--address', cluster.address)
    process = _run(repo_root, argv)
    try:
        reached = _first_record(out, process)
        if reached:
            process.send_signal(signal.SIGINT)
    finally:
        status, stdout, stderr = _finish(process)
    assert reached, f'the batch ended before it was interrupted: {stderr}'
    assert status == 130, stderr
    written = _plans(out)
    assert 1 <= written < PAIRS
    status, stdout, stderr = _finish(_run(repo_root, argv))
    # The broken file's failures were stored before the interrupt (the driver reads it at
    # once): the rerun skips them.
    assert status == cli.EXIT_OK, stderr
    assert f'{PAIRS - written} written, {written + 2} skipped, 0 failed' in stdout
    assert records(out) == records(pool_db)


def test_a_worker_node_killed_mid_run_loses_nothing(
        cluster, meshes, pool_db, tmp_path, repo_root):
    out = tmp_path / 'killed.sqlite'
    process = _run(repo_root, _argv([meshes], out, '--backend', 'ray', '--address',
                                    cluster.address))
    victim = 1
    try:
        killed = _first_record(out, process, lambda: cluster.busy(victim))
        if killed:
            cluster.kill(victim)
    finally:
        status, stdout, stderr = _finish(process)
    assert killed, f'worker node {victim} was never seen busy after the first record: {stderr}'
    assert status == cli.EXIT_NO_GRASP, stderr
    assert f'{PAIRS} written, 0 skipped, 2 failed' in stdout
    nodes = _nodes(stdout)
    assert sum(nodes.values()) == PAIRS
    assert nodes[cluster.node_ids[1 - victim][:8]] > PAIRS / 2
    assert records(out) == records(pool_db)
