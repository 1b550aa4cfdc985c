"""
One job of ``quadgrasp batch``: plan one object with its grippers and return the records.

A job runs in a worker (this process, a pool process or a Ray task) and writes nothing: the
driver (``cli_batch``) stores the plan and failure records ``run_job`` returns. A job reads its
mesh itself, or is given its arrays (``read_object`` in the driver: a Ray worker needs no
filesystem); the records are the same. Also the keys a job is stored under: the planner
version, the options hash of failures and the per-object support plane of its scene (its
lowest plane when asked).
"""

import pathlib
import subprocess
import time

import numpy as np
from quadgrasp_core.errors import deadline_scope, PlanningTimeout
from quadgrasp_ros.cli_io import CliError, load_mesh, LoadedMesh, time_left, Watchdog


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


def options_hash(base, lowest):
    """Return the hash of the options before a per-object plane (the key of failures)."""
    from quadgrasp_core.serving import plan_keys
    settings = plan_keys.settings_dict(base)  # without a support plane
    if lowest:
        settings['plan']['support_plane'] = 'lowest'
    return plan_keys.digest(settings)


def object_support(lowest, min_z):
    """Return the support plane of one object's scene: its lowest plane when asked, or None."""
    if not lowest:
        return None
    from quadgrasp_core.scene import SupportPlane
    return SupportPlane((0.0, 0.0, 1.0), -min_z)


def builtin_identity(name, scale):
    """Return ``(digest, lowest z)`` of a built-in object at ``scale``."""
    from quadgrasp_core.decomposition.meshes import mesh_digest
    mesh = load_mesh(name, scale)
    return mesh_digest(mesh.vertices, mesh.faces), float(mesh.vertices[:, 2].min())


def read_object(job):
    """
    Return the arrays of a job's object, read (or built) here: ``(vertices, faces)``.

    ``vertices : (n, 3) float64, m`` (after the job's scale) and ``faces : (m, 3) int``
    (vertex indices), as ``cli_io.load_mesh`` gives them. Raises ``CliError`` when the file
    cannot be read (the job's ``load`` failures, ``pair_failures(job, 'load', error)``).
    """
    mesh = load_mesh(job['item']['spec'], job['scale'])
    return mesh.vertices, mesh.faces


def run_job(job, arrays=None, raising=()):
    """
    Plan one object with one or more grippers; return a list of records and failures.

    ``job``: ``item`` (of ``collect_inputs``), ``scale``, ``grippers`` (list of (Gripper,
    hash)), ``base`` (PlanParams without the per-object plane), ``lowest``, ``timeout``,
    ``options`` (the plan JSON's ``params``), ``version``, ``failure_key``. Nothing here
    writes: the driver stores what this returns. The ``timeout`` is the budget of every (object,
    gripper): the first gripper's counts from the start of the job (reading and decomposition
    included), each other's from the end of the plan before; the job runs under a
    ``cli_io.Watchdog``. ``arrays``: the object's ``(vertices, faces)`` of ``read_object``
    (None: read here). ``raising``: exception types raised out of the job instead of recorded
    as failures (those a retry elsewhere may cure: ``cli_batch_ray.RETRIED_EXCEPTIONS``).
    """
    watchdog = Watchdog()
    started = time.perf_counter()
    watchdog.deadline(job['timeout'], started, 'reading')
    try:
        return watchdog.run(lambda: _run_job(job, arrays, raising, watchdog, started))
    except PlanningTimeout as error:  # the watchdog's: a step did not stop by itself
        return job_failure(job, f'timed out: {error}')


def _run_job(job, arrays, raising, watchdog, clock):
    """Run a job in the watchdog's worker thread, its budgets counted from ``clock``."""
    from quadgrasp_core.errors import QuadgraspError
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.scene import Scene
    from quadgrasp_core.serving import plan_keys
    from quadgrasp_core.serving.records import object_record, plan_record, plan_result_json
    from quadgrasp_ros.cli_plan import plan_summary
    item = job['item']
    deadline = watchdog.deadline(job['timeout'], clock, f'object {item["source"]}')

    def failure(stage, error, gripper_pair=None, digest=None):
        return pair_failures(job, stage, error, [gripper_pair] if gripper_pair else None,
                             digest)

    try:
        vertices, faces = read_object(job) if arrays is None else arrays
    except CliError as error:
        return failure('load', error)
    # Copies: arrays from Ray's object store are read-only views of shared memory.
    mesh = LoadedMesh(item['name'], item['source'], np.array(vertices), np.array(faces),
                      float(job['scale']))
    started = time.perf_counter()
    try:
        with deadline_scope(deadline):
            graspable = GraspableObject.from_mesh(mesh.vertices, mesh.faces, name=mesh.name)
    except PlanningTimeout as error:
        return failure('decompose', f'timed out: {error}')
    except QuadgraspError as error:
        return failure('decompose', error)
    except raising:
        raise
    except Exception as error:  # a bug: recorded, the batch goes on
        return failure('decompose', f'internal error: {type(error).__name__}: {error}')
    decomposition = graspable.decomposition
    seconds = time.perf_counter() - started
    params = job['base']
    support = object_support(job['lowest'], float(np.min(mesh.vertices[:, 2])))
    settings = plan_keys.settings_dict(params, support=support)
    settings['options'] = job['options']
    key = plan_keys.settings_hash(params, support=support)
    obj = object_record(graspable.digest, item['name'], mesh, decomposition, item['size'],
                        item['mtime_ns'])
    out = []
    for index, (gripper, gripper_digest) in enumerate(job['grippers']):
        if index:  # a later gripper's budget starts after the plan before
            deadline = watchdog.deadline(job['timeout'], time.perf_counter(),
                                         f'object {item["source"]}')
        try:
            with deadline_scope(deadline):
                result = plan_grasps(Scene.of(graspable, support), gripper, params=params,
                                     timeout=time_left(deadline, 'planning'))
        except PlanningTimeout as error:
            out += failure('plan', f'timed out: {error}', (gripper, gripper_digest),
                           graspable.digest)
            continue
        except raising:
            raise
        except Exception as error:  # QuadgraspError or a bug: recorded, the batch goes on
            prefix = '' if isinstance(error, QuadgraspError) else 'internal error: '
            out += failure('plan', f'{prefix}{type(error).__name__}: {error}',
                           (gripper, gripper_digest), graspable.digest)
            continue
        watchdog.clear()
        grasps = list(result.grasps)
        message, timings = plan_summary(result, gripper, params, seconds)
        out.append(plan_record(obj, settings, key, gripper, gripper_digest, plan_result_json(
            mesh, decomposition, result, message, timings, None, support),
            grasps, job['version']))
    return out


def pair_failures(job, stage, error, pairs=None, digest=None):
    """
    Return the failure records of a job's pairs at ``stage``.

    ``pairs``: the (Gripper, hash) pairs that failed (None: all of the job's); ``error``: an
    exception or a message (whitespace collapsed); ``digest``: the object's content hash, None
    when it was never read.
    """
    item = job['item']
    return [{'kind': 'failure', 'source': item['source'], 'object_id': item['name'],
             'digest': digest, 'gripper': g.name, 'gripper_hash': h,
             'settings_hash': job['failure_key'], 'stage': stage,
             'error': ' '.join(str(error).split()) or type(error).__name__,
             'planner_version': job['version'], 'file_size': item['size'],
             'file_mtime_ns': item['mtime_ns']} for g, h in pairs or job['grippers']]


def job_failure(job, error):
    """Return the failure records of a whole job lost in its worker (stage ``worker``)."""
    return pair_failures(job, 'worker', error)
