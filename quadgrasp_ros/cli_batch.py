"""
The ``quadgrasp batch`` subcommand: plan many objects with several grippers into a database.

::

    quadgrasp batch INPUT... --out DB [--gripper G]... [--list FILE] [--workers N]
                    [--backend pool|ray] [--address ADDR] [--retry-failed] [--top N]
                    [--scale S] [--min-quality Q] [--timeout T] [--support-plane P|lowest]
                    [--approach X,Y,Z] [--max-approach-angle RAD] [--density KG_M3]
                    [--grip-force N] [--metric M] [--export FILE.parquet]

INPUT is a mesh file, a folder (searched recursively for ``MESH_SUFFIXES``), a built-in object
name, or ``@FILE``: a list file of such inputs, one per line (``#`` comments, blank lines
skipped, relative paths relative to the list file); ``--list FILE`` is the same. Every
(object, gripper) pair is planned with the core (``GraspableObject.from_mesh``, then
``plan_grasps``) and stored in the SQLite file DB (``quadgrasp_core.serving.database``; schema
in ``docs/batch.md``), one transaction per record, by this process only: workers return
records. A pair already stored for the same content hash, gripper and settings is skipped;
a pair that failed (unreadable mesh, intake error, timeout) is recorded in ``failures`` and
skipped on a rerun while its file is unchanged, unless ``--retry-failed``.

Backends: ``--workers 1`` plans in this process; ``--workers N`` (default: all cores) on a
process pool (forkserver), one job per object (decomposed once for all its grippers);
``--backend ray`` one Ray task per object (decomposed once for all its grippers, as in the
pool) on a local Ray (``--workers`` CPUs) or the cluster at ``--address``, whose nodes must
have quadgrasp installed.

``--export FILE.parquet`` writes, after the batch (or alone, without INPUT), every grasp the
database holds as one Parquet row with its object, gripper and settings columns
(``GraspDatabase.export_parquet``; needs pyarrow).

Exit status: 0 every pair stored; 3 some pair failed (see the summary and the ``failures``
table); 1 an error before any work (one line on stderr); 130 interrupted (the database holds
the records written so far; the same command finishes the rest).
"""

import math
import os
import pathlib
import signal
import subprocess
import sys
import time

from quadgrasp_ros.cli_io import CliError, EXIT_NO_GRASP, EXIT_OK, load_gripper_option
from quadgrasp_ros.cli_io import load_mesh, plural, Progress, progress_enabled
from quadgrasp_ros.cli_plan import add_plan_options, check_plan_options

#: Suffixes of the files a folder INPUT contributes (mesh formats trimesh reads).
MESH_SUFFIXES = ('.glb', '.gltf', '.obj', '.off', '.ply', '.stl')
#: Exit status of an interrupted batch (128 + SIGINT).
EXIT_INTERRUPTED = 130


def add_batch_parser(subparsers):
    """
    Add the ``batch`` subcommand to an argparse subparsers object and return its parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    """
    parser = subparsers.add_parser(
        'batch', help='plan many objects with several grippers into a grasp database',
        description='Plan every (object, gripper) pair and store the ranked grasps in an '
                    'SQLite grasp database (docs/batch.md); resumable: stored pairs are '
                    'skipped. INPUT: mesh files, folders (searched recursively), built-in '
                    'object names, or @FILE (a list of inputs, one per line).')
    parser.add_argument('inputs', metavar='INPUT', nargs='*')
    parser.add_argument('--list', dest='lists', action='append', default=[], metavar='FILE',
                        help='a file listing inputs, one per line (same as @FILE)')
    parser.add_argument('--out', required=True, metavar='DB',
                        help='the grasp database (SQLite file; created when missing)')
    parser.add_argument('--gripper', dest='grippers', action='append', default=None,
                        metavar='PRESET|YAML',
                        help='gripper preset or YAML file; repeat for several (default '
                             'robotiq_2f85)')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help='parallel workers (default: all cores; 1: in this process)')
    parser.add_argument('--backend', choices=('pool', 'ray'), default='pool',
                        help='pool: local process pool (default); ray: one Ray task per '
                             'object')
    parser.add_argument('--address', default=None, metavar='ADDR',
                        help='Ray cluster address (default: start a local Ray)')
    parser.add_argument('--retry-failed', action='store_true',
                        help='plan again the pairs recorded as failed')
    parser.add_argument('--top', type=int, default=10, metavar='N',
                        help='grasps stored per pair (default 10)')
    parser.add_argument('--scale', type=float, default=1.0, metavar='S',
                        help='multiply coordinates by S to get metres (0.001 for millimetres)')
    add_plan_options(parser, what='(object, gripper)', mass=False)
    parser.add_argument('--export', default=None, metavar='FILE.parquet',
                        help='after the batch, write every grasp of the database as one '
                             'Parquet row (needs pyarrow); without INPUT: export only')
    parser.add_argument('--progress', dest='progress', action='store_true', default=None,
                        help='always draw the progress bar on stderr')
    parser.add_argument('--no-progress', dest='progress', action='store_false',
                        help='never draw the progress bar')
    parser.set_defaults(func=cmd_batch, mass=None)
    return parser


# ---- inputs ----

def _list_file(path):
    """Return the inputs of a list file (relative paths made relative to its folder)."""
    path = pathlib.Path(path)
    try:
        lines = path.read_text(encoding='utf-8').splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise CliError(f'cannot read list file {path}: {error}') from error
    entries = []
    for line in lines:
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        candidate = pathlib.Path(line)
        if not candidate.is_absolute() and (path.parent / candidate).exists():
            candidate = path.parent / candidate
        entries.append(str(candidate) if candidate.exists() else line)
    return entries


def collect_inputs(inputs, lists=()):
    """
    Return the objects of the INPUT arguments: a list of dicts, one per distinct source.

    Each has ``spec`` (what ``cli_io.load_mesh`` reads), ``source`` (the path as found, or
    ``builtin:<name>``), ``name`` (the file stem; for stems found twice, the path relative to
    its folder INPUT without suffix), ``size`` and ``mtime_ns`` (None for built-ins).
    """
    from quadgrasp_core.presentation import shapes
    specs = list(inputs)
    for path in lists:
        specs += _list_file(path)
    found, seen = [], set()
    while specs:
        spec = specs.pop(0)
        if spec.startswith('@'):
            specs = _list_file(spec[1:]) + specs
            continue
        path = pathlib.Path(spec)
        if path.is_dir():
            files = sorted(p for p in path.rglob('*')
                           if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
            entries = [(str(p), p.relative_to(path).with_suffix('').as_posix()) for p in files]
        elif path.is_file():
            entries = [(spec, path.with_suffix('').as_posix())]
        elif spec in shapes.BUILTIN_OBJECTS:
            entries = [(spec, spec)]
        else:
            raise CliError(f'input {spec}: no such file or folder, and not a built-in object '
                           f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
        for file_spec, relative in entries:
            builtin = not pathlib.Path(file_spec).is_file()
            source = f'builtin:{file_spec}' if builtin else file_spec
            if source in seen:
                continue
            seen.add(source)
            stat = None if builtin else os.stat(file_spec)
            found.append({'spec': file_spec, 'source': source,
                          'stem': file_spec if builtin else pathlib.Path(file_spec).stem,
                          'relative': relative,
                          'size': None if stat is None else int(stat.st_size),
                          'mtime_ns': None if stat is None else int(stat.st_mtime_ns)})
    stems = {}
    for item in found:
        stems[item['stem']] = stems.get(item['stem'], 0) + 1
    for item in found:
        item['name'] = item['stem'] if stems[item['stem']] == 1 else item.pop('relative')
        item.pop('relative', None)
        item.pop('stem')
    return found


# ---- settings ----

def planner_version():
    """Return the planner's version: the package version and the git description if any."""
    try:
        from importlib.metadata import version
        text = f'quadgrasp_ros {version("quadgrasp_ros")}'
    except Exception:  # not installed: the source tree only
        text = 'quadgrasp_ros'
    root = pathlib.Path(__file__).resolve().parents[1]
    if (root / '.git').exists():
        try:
            described = subprocess.run(
                ['git', '-C', str(root), 'describe', '--always', '--dirty'],
                capture_output=True, text=True, timeout=10, check=True).stdout.strip()
            text += f' ({described})'
        except (OSError, subprocess.SubprocessError):
            pass
    return text


def _options_hash(base, lowest):
    """Return the hash of the options before a per-object plane (the key of failures)."""
    from quadgrasp_core.serving import plan_keys
    settings = plan_keys.settings_dict(base)
    if lowest:
        settings['plan']['support_plane'] = 'lowest'
    return plan_keys.digest(settings)


def _object_params(base, lowest, min_z):
    """Return the PlanParams of one object: ``base`` with its lowest plane when asked."""
    import dataclasses
    if not lowest:
        return base
    from quadgrasp_core.grasping.support import SupportPlane
    return dataclasses.replace(base, support_plane=SupportPlane((0.0, 0.0, 1.0), -min_z))


def _builtin_identity(name, scale):
    """Return ``(digest, lowest z)`` of a built-in object at ``scale``."""
    from quadgrasp_core.decomposition.meshes import mesh_digest
    mesh = load_mesh(name, scale)
    return mesh_digest(mesh.vertices, mesh.faces), float(mesh.vertices[:, 2].min())


# ---- one job (runs in a worker) ----

def run_job(job):
    """
    Plan one object with one or more grippers; return a list of records and failures.

    ``job``: ``item`` (of ``collect_inputs``), ``scale``, ``grippers`` (list of (Gripper,
    hash)), ``base`` (PlanParams without the per-object plane), ``lowest``, ``timeout``,
    ``options`` (the plan JSON's ``params``), ``version``, ``failure_key``. Nothing here
    writes: the driver stores what this returns.
    """
    import numpy as np
    from quadgrasp_core.errors import PlanningTimeout, QuadgraspError
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.serving import plan_keys
    from quadgrasp_core.serving.records import object_record, plan_record, plan_result_json
    from quadgrasp_ros.cli_plan import no_grasp_message
    item = job['item']

    def failure(stage, error, gripper_pair=None, digest=None):
        pairs = [gripper_pair] if gripper_pair else job['grippers']
        return [{'kind': 'failure', 'source': item['source'], 'object_id': item['name'],
                 'digest': digest, 'gripper': g.name, 'gripper_hash': h,
                 'settings_hash': job['failure_key'], 'stage': stage,
                 'error': ' '.join(str(error).split()) or type(error).__name__,
                 'planner_version': job['version'], 'file_size': item['size'],
                 'file_mtime_ns': item['mtime_ns']} for g, h in pairs]

    try:
        mesh = load_mesh(item['spec'], job['scale'])
    except CliError as error:
        return failure('load', error)
    mesh.name = item['name']
    mesh.source = item['source']
    started = time.perf_counter()
    try:
        graspable = GraspableObject.from_mesh(mesh.vertices, mesh.faces, name=mesh.name)
    except QuadgraspError as error:
        return failure('decompose', error)
    except Exception as error:  # a bug: recorded, the batch goes on
        return failure('decompose', f'internal error: {type(error).__name__}: {error}')
    decomposition = graspable.decomposition
    seconds = time.perf_counter() - started
    params = _object_params(job['base'], job['lowest'], float(np.min(mesh.vertices[:, 2])))
    settings = plan_keys.settings_dict(params)
    settings['options'] = job['options']
    key = plan_keys.settings_hash(params)
    obj = object_record(graspable.digest, item['name'], mesh, decomposition, item['size'],
                        item['mtime_ns'])
    out = []
    for gripper, gripper_digest in job['grippers']:
        try:
            result = plan_grasps(graspable, gripper, params=params, timeout=job['timeout'])
        except PlanningTimeout as error:
            out += failure('plan', f'timed out: {error}', (gripper, gripper_digest),
                           graspable.digest)
            continue
        except Exception as error:  # QuadgraspError or a bug: recorded, the batch goes on
            prefix = '' if isinstance(error, QuadgraspError) else 'internal error: '
            out += failure('plan', f'{prefix}{type(error).__name__}: {error}',
                           (gripper, gripper_digest), graspable.digest)
            continue
        grasps = list(result.grasps)
        message = (plural(len(grasps), 'grasp') if grasps
                   else no_grasp_message(result, gripper, params))
        timings = dict(result.timings)
        timings['decomposition'] = seconds
        timings['total'] = seconds + float(result.timings.get('total', 0.0))
        out.append(plan_record(obj, settings, key, gripper, gripper_digest, plan_result_json(
            mesh, decomposition, result, message, timings, None, params.support_plane),
            grasps, job['version']))
    return out


def _ignore_sigint():
    """Make a pool worker ignore SIGINT: the driver alone decides what an interrupt stops."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ---- backends: each yields (job, records) as jobs finish ----

def _inline(jobs):
    for job in jobs:
        yield job, run_job(job)


class _Pool:
    """A forkserver process pool; ``close(now)`` terminates the workers on an interrupt."""

    def __init__(self, workers):
        import concurrent.futures
        import multiprocessing
        self.executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context('forkserver'),
            initializer=_ignore_sigint)

    def run(self, jobs):
        import concurrent.futures
        futures = {self.executor.submit(run_job, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            job = futures.pop(future)
            try:
                records = future.result()
            except Exception as error:  # a worker died (out of memory, a crash)
                records = _job_failure(job, f'worker failed: {type(error).__name__}: {error}')
            yield job, records

    def close(self, now=False):
        if now:
            # Running jobs are abandoned: their records are not written, the rerun redoes them.
            for process in list(getattr(self.executor, '_processes', {}).values()):
                process.terminate()
        self.executor.shutdown(wait=not now, cancel_futures=True)


class _Ray:
    """One Ray task per job (one object and all its grippers to plan, as in the pool)."""

    def __init__(self, workers, address):
        try:
            import ray
        except ImportError as error:
            raise CliError('--backend ray needs the ray package: pip install ray==2.61.0 '
                           f'({error})') from error
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            options = {'include_dashboard': False, 'log_to_driver': False}
            if address:
                options['address'] = address
            else:
                options['num_cpus'] = workers
            try:
                ray.init(**options)
            except Exception as error:
                raise CliError(f'cannot start or reach Ray ({address or "local"}): '
                               f'{error}') from error
        self.task = ray.remote(run_job)
        self.pending = []

    def run(self, jobs):
        ray = self.ray
        refs = {self.task.remote(job): job for job in jobs}
        self.pending = list(refs)
        while self.pending:
            done, self.pending = ray.wait(self.pending, num_returns=1)
            job = refs.pop(done[0])
            try:
                records = ray.get(done[0])
            except Exception as error:  # the task or its worker failed
                records = _job_failure(job, f'ray task failed: {type(error).__name__}: '
                                            f'{" ".join(str(error).split())[:500]}')
            yield job, records

    def close(self, now=False):
        for ref in self.pending:
            self.ray.cancel(ref, force=True)
        if self.owned:
            self.ray.shutdown()


def _job_failure(job, error):
    """Return the failure records of a whole job."""
    item = job['item']
    return [{'kind': 'failure', 'source': item['source'], 'object_id': item['name'],
             'digest': None, 'gripper': g.name, 'gripper_hash': h,
             'settings_hash': job['failure_key'], 'stage': 'worker', 'error': error,
             'planner_version': job['version'], 'file_size': item['size'],
             'file_mtime_ns': item['mtime_ns']} for g, h in job['grippers']]


# ---- the command ----

def _grippers(args):
    """Return the distinct grippers of the options as (Gripper, hash) pairs."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.serving.plan_keys import gripper_hash
    pairs = []
    for spec in args.grippers or ['robotiq_2f85']:
        gripper = load_gripper_option(spec)
        if args.grip_force is not None:
            try:
                gripper = gripper.with_overrides(grip_force=args.grip_force)
            except QuadgraspError as error:
                raise CliError(f'--grip-force: {error}') from error
        digest = gripper_hash(gripper)
        if all(digest != d or gripper.name != g.name for g, d in pairs):
            pairs.append((gripper, digest))
    return pairs


def _check_options(args):
    """Raise CliError for option values out of range."""
    check_plan_options(args)
    if not (math.isfinite(args.scale) and args.scale > 0.0):
        raise CliError(f'--scale must be a finite number > 0, got {args.scale!r}')
    if args.workers is not None and args.workers < 1:
        raise CliError(f'--workers must be >= 1, got {args.workers}')
    if args.address and args.backend != 'ray':
        raise CliError('--address needs --backend ray')


def _eta(seconds):
    """Return a duration as '1h02m', '3m05s' or '12s'."""
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f'{seconds // 3600}h{seconds % 3600 // 60:02d}m'
    if seconds >= 60:
        return f'{seconds // 60}m{seconds % 60:02d}s'
    return f'{seconds}s'


def _write_atomically(write):
    """Run a database write with SIGINT held back, so an interrupt never splits it."""
    blockable = hasattr(signal, 'pthread_sigmask')
    if blockable:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return write()
    finally:
        if blockable:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def summary_table(rows):
    """Return the two-column summary table printed at the end of a batch."""
    width = max(len(name) for name, _ in rows)
    return ''.join(f'  {name:<{width}s}  {value}\n' for name, value in rows)


def _check_pyarrow():
    """Raise CliError when pyarrow (the Parquet export's optional extra) is missing."""
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError as error:
        raise CliError('--export needs the pyarrow package: pip install pyarrow==26.0.1 '
                       f'({error})') from error


def export_database(path, export):
    """Write every grasp of the database ``path`` to the Parquet file ``export``; return 0."""
    from quadgrasp_core.serving.database import DatabaseError, GraspDatabase
    _check_pyarrow()
    if not pathlib.Path(path).is_file():
        raise CliError(f'--out {path}: no such grasp database to export')
    try:
        with GraspDatabase(path, readonly=True) as database:
            rows = database.export_parquet(export)
    except (DatabaseError, OSError) as error:
        raise CliError(f'--export {export}: {error}') from error
    print(f'quadgrasp batch: exported {plural(rows, "grasp")} of {path} to {export}')
    return EXIT_OK


def cmd_batch(args):
    """Run ``quadgrasp batch``; return the exit status."""
    from quadgrasp_core.serving.database import DatabaseError, GraspDatabase
    from quadgrasp_core.serving.plan_keys import settings_hash
    from quadgrasp_ros.cli_plan import plan_params_option
    _check_options(args)
    if args.export is not None and not args.inputs and not args.lists:
        return export_database(args.out, args.export)
    started = time.perf_counter()
    grippers = _grippers(args)
    base = plan_params_option(args)  # validates the planning options once
    lowest = args.support_plane == 'lowest'
    items = collect_inputs(args.inputs, args.lists)
    if not items:
        raise CliError('no input meshes: give mesh files, folders or @LIST files')
    if args.export is not None:
        _check_pyarrow()
    try:
        database = GraspDatabase(args.out)
    except (DatabaseError, OSError) as error:
        raise CliError(f'--out {args.out}: {error}') from error
    version = planner_version()
    failure_key = _options_hash(base, lowest)
    options = {'top': args.top, 'min_quality': args.min_quality, 'timeout': args.timeout,
               'scale': args.scale}
    jobs, skipped = [], 0
    for item in items:
        if item['size'] is not None:
            known = database.known_file(item['source'], args.scale, item['size'],
                                        item['mtime_ns'])
        else:  # a built-in object: generated in milliseconds, hashed here
            known = _builtin_identity(item['spec'], args.scale)
        todo = []
        for gripper, digest in grippers:
            if known is not None:
                key = settings_hash(_object_params(base, lowest, known[1]))
                if database.has_plan(known[0], gripper.name, digest, key):
                    skipped += 1
                    continue
            if not args.retry_failed and database.has_failure(
                    item['source'], gripper.name, digest, failure_key, item['size'],
                    item['mtime_ns']):
                skipped += 1
                continue
            todo.append((gripper, digest))
        job = {'item': item, 'scale': args.scale, 'base': base, 'lowest': lowest,
               'timeout': args.timeout, 'options': options, 'version': version,
               'failure_key': failure_key}
        if todo:
            jobs.append(dict(job, grippers=todo))
    workers = args.workers or os.cpu_count() or 1
    pairs = sum(len(job['grippers']) for job in jobs)
    written = duplicate = failed = grasps = 0
    objects = set()
    progress = Progress(pairs, progress_enabled(args))
    backend = None
    interrupted = False
    try:
        if not jobs:
            stream = iter(())
        elif args.backend == 'ray':
            backend = _Ray(workers, args.address)
            stream = backend.run(jobs)
        elif workers == 1 or len(jobs) == 1:
            stream = _inline(jobs)
        else:
            backend = _Pool(min(workers, len(jobs)))
            stream = backend.run(jobs)
        done_pairs = 0
        for job, records in stream:
            for record in records:
                if record['kind'] == 'plan':
                    plan_id = _write_atomically(lambda: database.write_plan(record))
                    if plan_id is None:
                        duplicate += 1
                    else:
                        written += 1
                        grasps += len(record['result']['grasps'])
                        objects.add(record['object']['digest'])
                else:
                    _write_atomically(lambda: database.write_failure(record))
                    failed += 1
                    print(f'quadgrasp batch: {record["source"]} [{record["gripper"]}]: '
                          f'{record["stage"]} failed: {record["error"]}', file=sys.stderr)
                done_pairs += 1
                progress.advance()
            elapsed = time.perf_counter() - started
            rate = done_pairs / elapsed if elapsed > 0 else 0.0
            eta = (pairs - done_pairs) / rate if rate > 0 else 0.0
            progress.stage(f'{rate:.2f} pairs/s, ETA {_eta(eta)}: {job["item"]["name"]}')
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()
        if backend is not None:
            backend.close(now=interrupted)
        database.close()
    elapsed = time.perf_counter() - started
    rows = [('objects', f'{len(items)} ({len(objects)} planned now)'),
            ('grippers', ', '.join(g.name for g, _ in grippers)),
            ('backend', f'{args.backend}, {workers} workers' if args.backend == 'ray' or (
                workers > 1 and len(jobs) > 1) else 'this process'),
            ('records', f'{written} written, {skipped + duplicate} skipped, {failed} failed'
             + (f', {pairs - written - duplicate - failed} left (interrupted)'
                if interrupted else '')),
            ('grasps', f'{grasps} written'),
            ('time', f'{elapsed:.1f} s' + (
                f', {written / elapsed * 60:.1f} records/min' if written and elapsed > 0
                else '')),
            ('database', args.out)]
    print(f'quadgrasp batch: {plural(len(items), "object")} x {plural(len(grippers), "gripper")}'
          + (' (interrupted: run the same command to finish)' if interrupted else ''))
    sys.stdout.write(summary_table(rows))
    sys.stdout.flush()
    if interrupted:
        return EXIT_INTERRUPTED
    if args.export is not None:
        export_database(args.out, args.export)
    return EXIT_NO_GRASP if failed else EXIT_OK
