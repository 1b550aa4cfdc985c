"""
One job of ``quadgrasp batch``: plan one object with its grippers and return the records.

A job runs in a worker (this process, a pool process or a Ray task) and writes nothing: the
driver (``cli_batch``) stores the plan and failure records ``run_job`` returns. Also the keys a
job is stored under: the planner version, the options hash of failures and the per-object
PlanParams (with its lowest support plane when asked).
"""

import pathlib
import subprocess
import time

from quadgrasp_ros.cli_io import CliError, load_mesh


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
    settings = plan_keys.settings_dict(base)
    if lowest:
        settings['plan']['support_plane'] = 'lowest'
    return plan_keys.digest(settings)


def object_params(base, lowest, min_z):
    """Return the PlanParams of one object: ``base`` with its lowest plane when asked."""
    import dataclasses
    if not lowest:
        return base
    from quadgrasp_core.grasping.support import SupportPlane
    return dataclasses.replace(base, support_plane=SupportPlane((0.0, 0.0, 1.0), -min_z))


def builtin_identity(name, scale):
    """Return ``(digest, lowest z)`` of a built-in object at ``scale``."""
    from quadgrasp_core.decomposition.meshes import mesh_digest
    mesh = load_mesh(name, scale)
    return mesh_digest(mesh.vertices, mesh.faces), float(mesh.vertices[:, 2].min())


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
    from quadgrasp_ros.cli_plan import plan_summary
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
    params = object_params(job['base'], job['lowest'], float(np.min(mesh.vertices[:, 2])))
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
        message, timings = plan_summary(result, gripper, params, seconds)
        out.append(plan_record(obj, settings, key, gripper, gripper_digest, plan_result_json(
            mesh, decomposition, result, message, timings, None, params.support_plane),
            grasps, job['version']))
    return out


def job_failure(job, error):
    """Return the failure records of a whole job."""
    item = job['item']
    return [{'kind': 'failure', 'source': item['source'], 'object_id': item['name'],
             'digest': None, 'gripper': g.name, 'gripper_hash': h,
             'settings_hash': job['failure_key'], 'stage': 'worker', 'error': error,
             'planner_version': job['version'], 'file_size': item['size'],
             'file_mtime_ns': item['mtime_ns']} for g, h in job['grippers']]
