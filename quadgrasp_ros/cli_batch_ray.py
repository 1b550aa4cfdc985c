"""
The Ray backend of ``quadgrasp batch``: one task per object, its mesh sent by the driver.

The driver reads each object (``cli_batch_job.read_object``) and puts its arrays in Ray's
object store, so worker nodes need no shared filesystem; at most ``WINDOW`` tasks per cluster
CPU are in flight, which bounds what the object store holds. A task returns its records with
the node it ran on and its worker's ``environment`` (quadgrasp's code digest, Python, the
planner's packages); the records of a worker whose environment or settings hash differs from
the driver's are not stored: they become ``worker`` failures naming the node and the
difference (the summary marks the node). A task lost with its worker process or its node is
retried (``MAX_RETRIES``), and so is one that ran out of memory (``RETRIED_EXCEPTIONS``: the
node may have been full of other work); the planner's other errors are records
(deterministic: a retry would fail alike). ``--ship-code`` sends the driver's quadgrasp
packages with the job (a runtime environment's ``py_modules``). On a cluster: docs/batch.md.
"""

import collections
import functools
import hashlib
import json
import math
import pathlib
import platform
import time

import quadgrasp_core
import quadgrasp_ros
from quadgrasp_ros.cli_batch_job import job_failure, options_hash, pair_failures
from quadgrasp_ros.cli_batch_job import planner_version, read_object, run_job
from quadgrasp_ros.cli_parser import CliError

#: Distributions whose versions can change a plan: a worker must have the driver's.
PLANNER_PACKAGES = ('numpy', 'scipy', 'trimesh', 'python-fcl', 'numba', 'embreex', 'rtree',
                    'manifold3d', 'PyYAML', 'ray')
#: Ray retries of a task whose worker process or node was lost (system failures only).
MAX_RETRIES = 3
#: Exceptions of a task retried like a lost worker (then recorded as ``worker`` failures).
RETRIED_EXCEPTIONS = (MemoryError,)
#: Tasks in flight per CPU of the cluster (each holds its mesh in the object store).
WINDOW = 2
# Seconds between two readings of the cluster's CPU count (it changes when nodes come and go).
_RESOURCES_PERIOD = 2.0
# The fields of ``environment`` a worker must share with the driver.
_COMPARED = ('code', 'python', 'packages')


def _package_roots():
    """Return the folders of the quadgrasp packages a worker imports."""
    return [pathlib.Path(module.__file__).resolve().parent
            for module in (quadgrasp_core, quadgrasp_ros)]


def code_digest():
    """Return the BLAKE2b (16 bytes, hex) of every Python file of the quadgrasp packages."""
    digest = hashlib.blake2b(digest_size=16)
    for root in _package_roots():
        for path in sorted(root.rglob('*.py')):
            digest.update(f'{root.name}/{path.relative_to(root).as_posix()}\0'.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


@functools.cache
def environment():
    """
    Return what this process plans with: ``code``, ``python``, ``packages``, ``version``.

    ``code``: ``code_digest()``; ``packages``: the installed version of each of
    ``PLANNER_PACKAGES`` (None: missing); ``version``: ``planner_version()`` (with the git
    description where the code is a checkout: named in a refusal, not compared).
    """
    from importlib.metadata import PackageNotFoundError, version
    packages = {}
    for name in PLANNER_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {'code': code_digest(), 'python': platform.python_version(), 'packages': packages,
            'version': planner_version()}


def environment_difference(driver, worker):
    """Return how a worker's ``environment`` differs from the driver's ('' when it does not)."""
    parts = []
    for field in _COMPARED:
        ours, theirs = driver[field], worker.get(field)
        if field == 'packages':
            theirs = theirs or {}
            parts += [f'{name} {theirs.get(name)} (driver {ours[name]})'
                      for name in ours if theirs.get(name) != ours[name]]
        elif theirs != ours:
            parts.append(f'{"quadgrasp code" if field == "code" else field} {theirs} '
                         f'(driver {ours})')
    return ', '.join(parts)


def ray_job(job, arrays):
    """
    Run one job in a Ray worker; return its records with where and how they were made.

    ``arrays``: the object's ``(vertices, faces)`` from the object store. Returns a dict:
    ``records`` (``run_job``'s), ``node`` (the Ray node id), ``address`` (the node's IP),
    ``environment`` (this worker's) and ``settings`` (the job's options hash computed here).
    """
    import ray
    context = ray.get_runtime_context()
    return {'records': run_job(job, arrays, RETRIED_EXCEPTIONS), 'node': context.get_node_id(),
            'address': ray.util.get_node_ip_address(), 'environment': environment(),
            'settings': options_hash(job['base'], job['lowest'])}


def runtime_env_option(text, ship_code):
    """
    Return the runtime environment of ``--runtime-env`` and ``--ship-code`` (or None).

    ``text``: a JSON object, or the path of a ``.json`` / ``.yaml`` file holding one (None:
    none); ``ship_code``: add the driver's quadgrasp packages to its ``py_modules``.
    """
    env = {}
    if text:
        path = pathlib.Path(text)
        try:
            if path.is_file():
                if path.suffix.lower() in ('.yaml', '.yml'):
                    import yaml
                    env = yaml.safe_load(path.read_text(encoding='utf-8'))
                else:
                    env = json.loads(path.read_text(encoding='utf-8'))
            else:
                env = json.loads(text)
        except (OSError, ValueError) as error:  # yaml.YAMLError is a ValueError
            raise CliError(f'--runtime-env {text}: not a JSON object nor a JSON/YAML file of '
                           f'one: {error}') from error
        if not isinstance(env, dict):
            raise CliError(f'--runtime-env {text}: a JSON/YAML object expected, got '
                           f'{type(env).__name__}')
    if ship_code:
        env['py_modules'] = list(env.get('py_modules', [])) + [
            str(root) for root in _package_roots()]
    return env or None


def node_label(node, address):
    """Return how progress and summary name a node: its id's first 8 digits and its IP."""
    return f'{node[:8]}@{address}'


class RayBackend:
    """
    One Ray task per job (one object and all its grippers, as in the pool); see the module.

    ``nodes``: {label: {'records': int, 'difference': str}}, the records each node produced
    (and, for a node whose environment differs, how); ``cpus``: the cluster's CPUs when last
    read.
    """

    def __init__(self, workers, address, runtime_env=None):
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
            if runtime_env:
                options['runtime_env'] = runtime_env
            try:
                ray.init(**options)
            except Exception as error:
                raise CliError(f'cannot start or reach Ray ({address or "local"}): '
                               f'{error}') from error
        self.task = ray.remote(max_retries=MAX_RETRIES,
                               retry_exceptions=list(RETRIED_EXCEPTIONS))(ray_job)
        self.driver = environment()
        self.nodes = {}
        self.pending = []
        self.cpus, self._read = 1, -math.inf

    def _cluster_cpus(self):
        """Return the CPUs of the cluster now (read at most every ``_RESOURCES_PERIOD``)."""
        if time.monotonic() - self._read > _RESOURCES_PERIOD:
            self.cpus = max(1, int(self.ray.cluster_resources().get('CPU', 1)))
            self._read = time.monotonic()
        return self.cpus

    def run(self, jobs):
        """
        Read and submit the jobs (``WINDOW`` per CPU in flight); yield (job, records, node).

        ``node``: where the records were made and how many that node made so far
        (``'4bb08898@10.0.0.5 (12 records)'``), None for the driver's load failures.
        """
        ray = self.ray
        waiting, refs = collections.deque(jobs), {}
        while waiting or refs:
            while waiting and len(refs) < WINDOW * self._cluster_cpus():
                job = waiting.popleft()
                try:
                    arrays = read_object(job)
                except CliError as error:  # read in the driver: a load failure, as in a worker
                    yield job, pair_failures(job, 'load', error), None
                    continue
                refs[self.task.remote(job, ray.put(arrays))] = job
            self.pending = list(refs)
            if not refs:
                continue
            done, _ = ray.wait(self.pending, num_returns=1)
            job = refs.pop(done[0])
            self.pending = list(refs)
            try:
                reply = ray.get(done[0])
            except Exception as error:  # retries exhausted, or the task could not run
                yield job, job_failure(job, f'ray task failed: {type(error).__name__}: '
                                            f'{" ".join(str(error).split())[:500]}'), None
                continue
            yield (job, *self._checked(job, reply))

    def _checked(self, job, reply):
        """Return (records, node) of a task's reply (see ``run``); refuse another environment's."""
        label = node_label(reply['node'], reply['address'])
        node = self.nodes.setdefault(label, {'records': 0, 'difference': ''})
        difference = environment_difference(self.driver, reply['environment'])
        if not difference and reply['settings'] != job['failure_key']:
            difference = f'settings hash {reply["settings"]} (driver {job["failure_key"]})'
        records = reply['records']
        if difference:
            node['difference'] = difference
            version = reply['environment'].get('version')
            records = pair_failures(job, 'worker', f'node {label} ({version}) runs another '
                                    f'environment, its records are not stored: {difference}')
        node['records'] += len(records)
        return records, f'{label} ({node["records"]} records)'

    def summary(self):
        """Return the summary's description of the nodes and the records each produced."""
        return ', '.join(
            f'{label} {info["records"]} records'
            + (f' (refused: {info["difference"]})' if info['difference'] else '')
            for label, info in sorted(self.nodes.items())) or 'none'

    def close(self, now=False):
        """Cancel the pending tasks (not on an interrupt) and stop the Ray this backend started."""
        # On an interrupt (``now``) nothing is cancelled: cancelling tasks whose replies are in
        # flight crashed the driver inside Ray (task_manager.cc "Check failed: it !=
        # submissible_tasks_.end()"), exit status 1 instead of 130, with force=True and, more
        # rarely, without; the driver's exit ends its job, and Ray stops the job's tasks.
        if not now:
            for ref in self.pending:
                self.ray.cancel(ref)
        if self.owned:
            self.ray.shutdown()
