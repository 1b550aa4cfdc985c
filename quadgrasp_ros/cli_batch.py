"""
The ``quadgrasp batch`` subcommand: plan many objects with several grippers into a database.

``quadgrasp batch INPUT... --out DB [--gripper G]... [--workers N] [--backend pool|ray] ...``
plans every (object, gripper) pair with the core and stores it in the SQLite grasp database
(``quadgrasp_core.serving.database``), one transaction per record, written by this process
only (workers return records); stored pairs and unchanged failures are skipped on a rerun.
``--export FILE.parquet`` writes every stored grasp as a Parquet row. Exit status: 0 all
stored, 3 some pair failed, 1 an error before any work, 130 interrupted. Inputs, backends,
resuming and schema: ``docs/batch.md``.
"""

import math
import os
import pathlib
import signal
import sys
import time

from quadgrasp_ros.cli_batch_backends import PoolBackend, run_inline
from quadgrasp_ros.cli_batch_inputs import collect_inputs
from quadgrasp_ros.cli_batch_job import builtin_identity, object_support, options_hash
from quadgrasp_ros.cli_batch_job import planner_version
from quadgrasp_ros.cli_batch_ray import RayBackend, runtime_env_option
from quadgrasp_ros.cli_io import CliError, load_gripper_option
from quadgrasp_ros.cli_io import plural, Progress, progress_enabled
from quadgrasp_ros.cli_parser import EXIT_INTERRUPTED, EXIT_NO_GRASP, EXIT_OK
from quadgrasp_ros.cli_plan import check_plan_options, fixed_grip_force


def _grippers(args):
    """Return the distinct grippers of the options as (Gripper, hash) pairs."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.serving.plan_keys import gripper_hash
    pairs = []
    for spec in args.grippers or ['robotiq_2f85']:
        gripper = load_gripper_option(spec)
        if fixed_grip_force(args) is not None:
            try:
                gripper = gripper.with_overrides(grip_force=fixed_grip_force(args))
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
    for given, option in ((args.address, '--address'), (args.runtime_env, '--runtime-env'),
                          (args.ship_code, '--ship-code')):
        if given and args.backend != 'ray':
            raise CliError(f'{option} needs --backend ray')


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


def _backend_text(args, backend, workers, jobs):
    """Return the summary's backend: 'this process', the pool's workers or Ray's CPUs."""
    if isinstance(backend, RayBackend):
        return f'ray at {args.address}, {backend.cpus} CPUs' if args.address else \
            f'ray, {workers} workers'
    if args.backend == 'ray':
        return 'ray (nothing to do)'
    return f'{args.backend}, {workers} workers' if workers > 1 and jobs > 1 else 'this process'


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
    failure_key = options_hash(base, lowest)
    options = {'top': args.top, 'min_quality': args.min_quality, 'timeout': args.timeout,
               'scale': args.scale}
    jobs, skipped = [], 0
    for item in items:
        if item['size'] is not None:
            known = database.known_file(item['source'], args.scale, item['size'],
                                        item['mtime_ns'])
        else:  # a built-in object: generated in milliseconds, hashed here
            known = builtin_identity(item['spec'], args.scale)
        todo = []
        for gripper, digest in grippers:
            if known is not None:
                key = settings_hash(base, support=object_support(lowest, known[1]))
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
            backend = RayBackend(workers, args.address,
                                 runtime_env_option(args.runtime_env, args.ship_code))
            stream = backend.run(jobs)
        elif workers == 1 or len(jobs) == 1:
            stream = run_inline(jobs)
        else:
            backend = PoolBackend(min(workers, len(jobs)))
            stream = backend.run(jobs)
        done_pairs = 0
        for job, records, node in stream:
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
            progress.stage(f'{rate:.2f} pairs/s, ETA {_eta(eta)}: {job["item"]["name"]}'
                           + (f' on {node}' if node else ''))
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
            ('backend', _backend_text(args, backend, workers, len(jobs))),
            ('records', f'{written} written, {skipped + duplicate} skipped, {failed} failed'
             + (f', {pairs - written - duplicate - failed} left (interrupted)'
                if interrupted else '')),
            ('grasps', f'{grasps} written'),
            *([('nodes', backend.summary())] if isinstance(backend, RayBackend) else []),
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
