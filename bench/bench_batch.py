"""
Throughput of ``quadgrasp batch``: objects per minute on 1 and 2 workers, and Ray's overhead.

Runs the batch over the shared meshes (``../shared/meshes`` or ``$QUADGRASP_SHARED_MESHES``)
and every built-in object, with three grippers, into fresh databases: in this process
(``--workers 1``), on the process pool (``--workers 2``), on a local Ray (2 CPUs) and on a
Ray cluster of separate processes on this machine (a head without CPUs and two worker nodes
of one CPU that cannot see the mesh folder, ``test/ray_cluster.py``; when ray and user
namespaces are available); then the node's answer from the database against a cold plan of
the same request. Writes ``bench/results/batch.md``. ``--cluster``: only the pool, the
cluster and the pool again, back to back; replaces the section ``CLUSTER_HEADING`` of that
file.

    .venv/bin/python bench/bench_batch.py [--cluster]
"""

import dataclasses
import math
import os
import pathlib
import platform
import sqlite3
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.serving.context import mesh_frame_context  # noqa: E402
from quadgrasp_core.serving.database import GraspDatabase, serve_from_database  # noqa: E402
from quadgrasp_core.serving.parameters import parameter_specs  # noqa: E402
from quadgrasp_core.serving.parameters import settings_from_values  # noqa: E402
from quadgrasp_core.serving.requests import Outcome, PlanOutcome, PlanRequest  # noqa: E402
from quadgrasp_core.serving.service import GraspService  # noqa: E402
from quadgrasp_ros import cli  # noqa: E402
from quadgrasp_ros.cli_io import load_mesh  # noqa: E402

GRIPPERS = ('robotiq_2f85', 'franka_hand', 'robotiq_2f140')
RESULTS = REPO / 'bench' / 'results' / 'batch.md'
CLUSTER_HEADING = '## A Ray cluster of two worker nodes against the pool'


def shared_meshes():
    """Return the folder of the shared meshes (or None)."""
    path = pathlib.Path(os.environ.get('QUADGRASP_SHARED_MESHES',
                                       REPO.parent / 'shared' / 'meshes'))
    return path if (path / 'meshes.json').is_file() else None


def run(inputs, out, *options):
    """Run one batch; return (seconds, records written, seconds to the first record)."""
    argv = ['batch', *inputs, '--out', str(out), '--no-progress', *options]
    for gripper in GRIPPERS:
        argv += ['--gripper', gripper]
    stamps = []
    write_plan = GraspDatabase.write_plan

    def timed(self, record):
        stamps.append(time.perf_counter())
        return write_plan(self, record)

    GraspDatabase.write_plan = timed
    started = time.perf_counter()
    try:
        status = cli.main(argv)
    finally:
        GraspDatabase.write_plan = write_plan
    seconds = time.perf_counter() - started
    assert status in (cli.EXIT_OK, cli.EXIT_NO_GRASP), status
    with sqlite3.connect(out) as connection:
        plans, = connection.execute('SELECT COUNT(*) FROM plans').fetchone()
    return seconds, plans, (stamps[0] - started if stamps else math.nan)


def _keys(path):
    """Return the sorted (digest, gripper, gripper hash, settings hash) of every stored plan."""
    with sqlite3.connect(path) as connection:
        return sorted(connection.execute(
            'SELECT digest, gripper, gripper_hash, settings_hash FROM plans').fetchall())


def run_on_cluster(inputs, folder, out, pool='two.sqlite'):
    """
    Run the batch on a local Ray cluster whose worker nodes cannot see ``folder``.

    Returns ``run``'s (seconds, records, first record) and whether the stored keys equal
    those of the pool's database ``pool`` next to ``out``; or the reason the cluster could not
    start.
    """
    sys.path.insert(0, str(REPO / 'test'))
    from ray_cluster import LocalCluster, Unavailable
    cluster = LocalCluster(tempfile.mkdtemp(prefix='qgray', dir='/tmp'),
                           [folder] if folder else [], REPO)
    try:
        cluster.start()
        timed = run(inputs, out, '--backend', 'ray', '--address', cluster.address)
    except Unavailable as error:
        return str(error)
    finally:
        cluster.stop()
    return (*timed, _keys(out) == _keys(out.with_name(pool)))


def _burn(n):
    """Return the seconds a pure-Python loop of ``n`` steps takes."""
    started = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - started


def cpu_scaling(n=20_000_000):
    """Return how many times one process's work two processes do in the same time."""
    import concurrent.futures
    alone = _burn(n)
    with concurrent.futures.ProcessPoolExecutor(2) as pool:
        started = time.perf_counter()
        list(pool.map(_burn, [n, n]))
        both = time.perf_counter() - started
    return 2 * alone / both


def served_against_cold(db_path, spec):
    """Return (cold plan seconds, database answer seconds) of one request on ``spec``."""
    values = {s.name: s.default for s in parameter_specs()}
    values['grasp_database'] = str(db_path)
    settings = settings_from_values(values)
    mesh = load_mesh(spec)
    request = PlanRequest(vertices=mesh.vertices, faces=mesh.faces, n_faces=len(mesh.faces),
                          n_vertices=len(mesh.vertices))
    service = GraspService()
    try:
        started = time.perf_counter()
        live = service.plan(request, dataclasses.replace(settings, grasp_database=''))
        cold = time.perf_counter() - started
    finally:
        service.shutdown()
    params = dataclasses.replace(settings.plan_params,
                                 **mesh_frame_context(request, settings).changes)
    with GraspDatabase(db_path, readonly=True) as database:
        best = None
        for _ in range(20):
            outcome = PlanOutcome(Outcome.INTERNAL_ERROR, '')
            started = time.perf_counter()
            found = serve_from_database(database, request, settings, settings.gripper,
                                        params, outcome)
            seconds = time.perf_counter() - started
            assert found and len(outcome.result.grasps) == len(live.result.grasps)
            best = seconds if best is None else min(best, seconds)
    return cold, best


def batch_inputs():
    """Return the shared mesh folder (or None) and the batch's inputs: it and the built-ins."""
    folder = shared_meshes()
    return folder, ([str(folder)] if folder else []) + list(shapes.BUILTIN_OBJECTS)


def main():
    """Run the benchmark and write bench/results/batch.md."""
    scaling = cpu_scaling()
    folder, inputs = batch_inputs()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        one, records, one_first = run(inputs, tmp / 'one.sqlite', '--workers', '1')
        two, _, two_first = run(inputs, tmp / 'two.sqlite', '--workers', '2')
        ray_run = cluster_run = None
        try:
            import ray  # noqa: F401
            ray_run = run(inputs, tmp / 'ray.sqlite', '--backend', 'ray', '--workers', '2')
            cluster_run = run_on_cluster(inputs, folder, tmp / 'cluster.sqlite')
        except ImportError:
            pass
        resumed, _, _ = run(inputs, tmp / 'one.sqlite', '--workers', '2')
        with sqlite3.connect(tmp / 'one.sqlite') as connection:
            objects, = connection.execute('SELECT COUNT(*) FROM objects').fetchone()
            failures, = connection.execute('SELECT COUNT(*) FROM failures').fetchone()
            mean_faces, = connection.execute('SELECT AVG(faces) FROM objects').fetchone()
        big = str(folder / 'ycb_master_chef_can.obj') if folder else 'duck'
        cold, served = served_against_cold(tmp / 'one.sqlite', big)
    rows = [('1 (this process)', one, one_first), ('2 (process pool)', two, two_first)]
    ray_seconds = None
    if ray_run is not None:
        ray_seconds = ray_run[0]
        rows.append(('2 (local Ray, one task per object)', ray_seconds, ray_run[2]))
    if isinstance(cluster_run, tuple):
        rows.append(('2 (Ray cluster: 2 worker nodes of 1 CPU, by --address)', cluster_run[0],
                     cluster_run[2]))
    lines = [
        '# quadgrasp batch throughput',
        '',
        f'Machine: {platform.machine()}, {os.cpu_count()} cores, Python '
        f'{platform.python_version()}, {platform.system()}. `bench/bench_batch.py`, '
        f'{time.strftime("%Y-%m-%d")}.',
        '',
        f'CPU scaling of this machine during the run: two pure-Python processes together '
        f'do {scaling:.2f} times the work of one in the same time (2.0: two free cores). '
        + ('Below 1.5 the cores are shared with other load, and no backend can gain much; '
           'an earlier run under such load measured 0.9x for the pool.' if scaling < 1.5 else
           'Other load on the machine changes this (an earlier run under load measured 1.13 '
           'for this check and 0.90x for the pool).'),
        '',
        f'Inputs: {objects} objects ({"the shared meshes and " if folder else ""}'
        f'the {len(shapes.BUILTIN_OBJECTS)} built-in objects; mean {mean_faces:.0f} faces) x '
        f'{len(GRIPPERS)} grippers ({", ".join(GRIPPERS)}) = {records} records '
        f'({failures} failures), default plan settings, a fresh database per run. Wall time '
        'of the whole command (start-up of the pool or of Ray included; numba kernels '
        'cached by set-up).',
        '',
        '| workers | wall time (s) | objects/min | records/min | speed-up | first record '
        'after (s) | objects/min after the first record |',
        '|---|---|---|---|---|---|---|',
    ]
    steady_one = None
    for label, seconds, first in rows:
        steady = objects * (records - 1) / records / (seconds - first) * 60
        steady_one = steady_one or steady
        lines.append(f'| {label} | {seconds:.1f} | {objects / seconds * 60:.1f} | '
                     f'{records / seconds * 60:.1f} | {one / seconds:.2f} | {first:.1f} | '
                     f'{steady:.1f} ({steady / steady_one:.2f}x) |')
    lines += [
        '',
        f'Rerun over the complete database (every pair skipped): {resumed:.2f} s.',
        '',
        f'The node answering from the database (`serve_from_database`, best of 20) on '
        f'{pathlib.Path(big).stem}: {served * 1000:.2f} ms, against {cold * 1000:.0f} ms for '
        f'the cold plan of the same request ({cold / served:.0f} times faster).',
        '',
    ]
    if ray_seconds is not None:
        lines += [f'Ray against the pool on this machine: {ray_seconds - two:+.1f} s '
                  f'({(ray_seconds / two - 1) * 100:+.0f} %); its first record after '
                  f'{ray_run[2]:.1f} s against {two_first:.1f} s on the pool (the start of '
                  'the local Ray instance and of its workers). Ray runs one task per '
                  'object, which decomposes it once for all its grippers, like a pool '
                  'job.', '']
    if isinstance(cluster_run, tuple):
        lines += [f'The Ray cluster against the pool on this machine: '
                  f'{cluster_run[0] - two:+.1f} s ({(cluster_run[0] / two - 1) * 100:+.0f} %); '
                  f'its first record after {cluster_run[2]:.1f} s. The cluster (a head without '
                  'CPUs and two worker nodes of one CPU, each a `ray start` in its own '
                  'namespaces, the mesh folder hidden from the worker nodes) was started '
                  'before the timing; the batch connects by `--address`, reads every mesh '
                  'and sends its arrays through the object store; the records equal the '
                  f"pool's ({'same' if cluster_run[3] else 'NOT the same'} content, gripper "
                  'and settings hashes).', '']
    elif cluster_run:
        lines += [f'The Ray cluster run was skipped: {cluster_run}', '']
    # Core-seconds per record on the pool once its workers run (start-up excluded).
    per_record = (two - two_first) / (records - 1) * 2
    lines += [
        '## Extrapolation to 10,000 objects x 3 grippers',
        '',
        f'Assumptions: objects like these (mean {mean_faces:.0f} faces), the per-record '
        'cost measured on the pool '
        f'({per_record:.2f} core-seconds per record after the start-up), perfect scaling '
        'over cores (records are independent; the driver only writes them), no failures, '
        'start-up and Ray overhead neglected.',
        '',
        '| cores | hours for 30,000 records |',
        '|---|---|',
    ]
    for cores in (2, 16, 64, 256):
        lines.append(f'| {cores} | {30000 * per_record / cores / 3600:.2f} |')
    lines.append('')
    RESULTS.write_text('\n'.join(lines))
    print('\n'.join(lines))


def cluster_comparison():
    """Time the pool, the 2-node cluster and the pool again; write the section."""
    scaling = cpu_scaling()
    folder, inputs = batch_inputs()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        before = run(inputs, tmp / 'before.sqlite', '--workers', '2')
        cluster_run = run_on_cluster(inputs, folder, tmp / 'cluster.sqlite', 'before.sqlite')
        after = run(inputs, tmp / 'after.sqlite', '--workers', '2')
    lines = [CLUSTER_HEADING, '']
    if not isinstance(cluster_run, tuple):
        lines += [f'Not measured: {cluster_run}', '']
    else:
        pool = (before[0] + after[0]) / 2
        lines += [
            f'`bench/bench_batch.py --cluster`, {time.strftime("%Y-%m-%d")}: the inputs above '
            f'({before[1]} records), the process pool (2 workers), then a Ray cluster on this '
            'machine, then the pool again, back to back. The cluster (`test/ray_cluster.py`): '
            'a head without CPUs and two worker nodes of one CPU, each a `ray start` in its '
            'own user, PID and mount namespaces, the shared mesh folder hidden from the worker '
            'nodes; it is started before the timing, and the batch connects by `--address`, '
            'reads every mesh in the driver and sends its arrays through the object store. '
            f'CPU scaling check during the run: {scaling:.2f} (2.0: two free cores).',
            '',
            '| run | wall time (s) | records/min | first record after (s) |',
            '|---|---|---|---|',
            f'| pool, 2 workers (before) | {before[0]:.1f} | {before[1] / before[0] * 60:.1f} '
            f'| {before[2]:.1f} |',
            f'| Ray cluster, 2 worker nodes | {cluster_run[0]:.1f} | '
            f'{cluster_run[1] / cluster_run[0] * 60:.1f} | {cluster_run[2]:.1f} |',
            f'| pool, 2 workers (after) | {after[0]:.1f} | {after[1] / after[0] * 60:.1f} | '
            f'{after[2]:.1f} |',
            '',
            f'The cluster against the mean of the two pool runs: {cluster_run[0] - pool:+.1f} s '
            f'({(cluster_run[0] / pool - 1) * 100:+.0f} %). Its records have the content, '
            "gripper and settings hashes of the pool's: "
            f'{"yes" if cluster_run[3] else "NO"}. The two pool runs differ by '
            f'{abs(before[0] - after[0]):.1f} s'
            + (': with other load on the machine (the CPU scaling check below 1.5), '
               'differences of that size are noise here; rerun on an idle machine before '
               'relying on the comparison.' if scaling < 1.5 else '.'), '']
    text = RESULTS.read_text() if RESULTS.is_file() else ''
    text = text.split(CLUSTER_HEADING)[0].rstrip('\n') + '\n\n'
    RESULTS.write_text(text + '\n'.join(lines))
    print('\n'.join(lines))


if __name__ == '__main__':
    if sys.argv[1:] == ['--cluster']:
        cluster_comparison()
    else:
        main()
