"""
A Ray cluster of separate processes on this machine, for the tests of ``quadgrasp batch``.

``LocalCluster(root, hidden, repo_root)`` starts a head (``ray start --head --num-cpus 0``)
and worker nodes (``ray start --address ... --num-cpus 1``), each in its own user, PID and
mount namespaces (``unshare -rpfm``), the worker nodes with each of the ``hidden`` folders
covered by an empty tmpfs: their workers cannot see them. Every node has its own temp dir
under ``root`` and its own free ports, so it cannot meet another Ray of the machine.
``kill(i)`` kills worker node ``i`` (the namespace's init: every process of the node goes with
it); ``stop()`` kills them all and removes their files. ``Unavailable`` says why a cluster
cannot start here.
"""

import json
import os
import pathlib
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time

# Where the venv's ``ray`` command is: next to the running interpreter.
RAY = pathlib.Path(sys.executable).with_name('ray')
# Object store of each node, bytes (small: the test's meshes take a few MB).
OBJECT_STORE = 120 * 2 ** 20
# Seconds a node may take to start (the machine may be loaded).
START_TIMEOUT = 120.0
# Node death is noticed after about period x threshold (defaults: 3 s x 5 checks).
FAST_HEALTH_CHECKS = {'RAY_health_check_period_ms': '500',
                      'RAY_health_check_failure_threshold': '4',
                      'RAY_health_check_initial_delay_ms': '0',
                      'RAY_USAGE_STATS_ENABLED': '0'}

# Reports the alive nodes and what a task on each worker node sees of the hidden folders.
# The probe's report line starts with this (its fifth argument).
REPORT_MARK = 'ray-cluster-probe: '
_PROBE = """
import json, os, sys, time, ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False)
deadline = time.monotonic() + float(sys.argv[4])
while True:
    nodes = [n for n in ray.nodes() if n['Alive']]
    workers = [n for n in nodes if n['Resources'].get('CPU')]
    if len(workers) >= int(sys.argv[3]) or time.monotonic() > deadline:
        break
    time.sleep(0.2)
@ray.remote(num_cpus=1)
def look(paths):
    return (ray.get_runtime_context().get_node_id(), os.readlink('/proc/self/ns/pid'),
            [sorted(os.listdir(p)) for p in paths])
seen = ray.get([look.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
    n['NodeID'], soft=False)).remote(json.loads(sys.argv[2])) for n in workers])
print(sys.argv[5] + json.dumps({'nodes': [n['NodeID'] for n in nodes],
                  'workers': [n['NodeID'] for n in workers], 'seen': seen}), flush=True)
"""


class Unavailable(Exception):
    """A Ray cluster cannot start on this machine (the reason)."""


def free_port():
    """Return a TCP port free on this machine now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def namespaces_work():
    """Return '' when ``unshare -rpfm`` can cover a folder here, else the reason."""
    if shutil.which('unshare') is None:
        return 'no unshare command'
    result = subprocess.run(['unshare', '-rpfm', '--mount-proc', 'sh', '-c',
                             'mount -t tmpfs none /mnt && echo ok'],
                            capture_output=True, text=True, timeout=30)
    if result.returncode != 0 or 'ok' not in result.stdout:
        return ('user, PID and mount namespaces are not available to this user '
                f'(unshare -rpfm: {result.stderr.strip() or result.returncode})')
    return ''


class LocalCluster:
    """A head and ``workers`` worker nodes that cannot see the ``hidden`` folders."""

    def __init__(self, root, hidden, repo_root, workers=2):
        self.root = pathlib.Path(root)
        self.hidden = [str(pathlib.Path(folder)) for folder in hidden]
        self.port = free_port()
        self.address = f'127.0.0.1:{self.port}'
        # The workers import quadgrasp from the checkout under test, as the driver does.
        self.env = dict(os.environ, PYTHONPATH=str(repo_root), **FAST_HEALTH_CHECKS)
        self.count = workers
        self.processes = []  # the head, then the worker nodes
        self.node_ids = []  # the worker nodes' Ray ids, in the order of ``processes[1:]``

    def _node(self, name, arguments, cover):
        """Start one node in its namespaces; return its process."""
        ports = ['--node-manager-port', '--object-manager-port', '--metrics-export-port',
                 '--dashboard-agent-listen-port', '--dashboard-agent-grpc-port',
                 '--runtime-env-agent-port']
        command = [str(RAY), 'start', *arguments, '--temp-dir', str(self.root / name),
                   '--object-store-memory', str(OBJECT_STORE), '--disable-usage-stats',
                   '--block']
        for option in ports:
            command += [option, str(free_port())]
        script = shlex.join(command)
        if cover:
            script = ''.join(f'mount -t tmpfs none {shlex.quote(folder)} && '
                             for folder in self.hidden) + f'exec {script}'
        log = open(self.root / f'{name}.log', 'w')
        with log:
            return subprocess.Popen(
                ['unshare', '-rpfm', '--mount-proc', 'sh', '-c', script], env=self.env,
                cwd=self.root, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def start(self):
        """
        Start the head and the worker nodes; return the probe's report (see ``_PROBE``).

        ``seen``: for each worker node, (its Ray id, its PID namespace, the listing of each
        hidden folder by a task there); ``node_ids`` is set.
        """
        reason = namespaces_work()
        if reason:
            raise Unavailable(reason)
        self.processes.append(self._node('head', [
            '--head', '--port', str(self.port), '--num-cpus', '0',
            '--include-dashboard', 'false'], cover=False))
        deadline = time.monotonic() + START_TIMEOUT
        while not _listening(self.port):
            if self.processes[0].poll() is not None or time.monotonic() > deadline:
                raise Unavailable(f'the Ray head did not start: {self.log("head")}')
            time.sleep(0.2)
        for index in range(self.count):
            self.processes.append(self._node(f'worker{index}', [
                '--address', self.address, '--num-cpus', '1'], cover=True))
        result = subprocess.run(
            [sys.executable, '-c', _PROBE, self.address, json.dumps(self.hidden), str(self.count),
             str(START_TIMEOUT), REPORT_MARK], env=self.env, cwd=self.root, capture_output=True,
            text=True, timeout=2 * START_TIMEOUT)
        if result.returncode != 0:
            raise Unavailable(f'the Ray nodes did not start: {result.stderr[-1500:]}')
        # Ray may print its own lines after the report (a log deduplication notice did).
        lines = [line for line in result.stdout.splitlines() if line.startswith(REPORT_MARK)]
        if not lines:
            raise RuntimeError(f'the Ray probe printed no report: {result.stdout[-1500:]}')
        report = json.loads(lines[-1][len(REPORT_MARK):])
        if len(report['workers']) < self.count:
            raise Unavailable(f'{len(report["workers"])} of {self.count} worker nodes joined: '
                              + ' | '.join(self.log(f'worker{i}') for i in range(self.count)))
        # Which Ray node each worker process is: the PID namespace its tasks ran in.
        by_namespace = {namespace: node for node, namespace, _ in report['seen']}
        self.node_ids = [by_namespace.get(_pid_namespace(process))
                         for process in self.processes[1:]]
        return report

    def log(self, name):
        """Return the end of the log of node ``name`` (for messages)."""
        try:
            return (self.root / f'{name}.log').read_text()[-800:]
        except OSError:
            return '(no log)'

    def busy(self, index):
        """Return whether worker node ``index`` runs a task of ``quadgrasp batch`` now."""
        namespace = _pid_namespace(self.processes[1 + index])
        for entry in pathlib.Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:  # workers have process groups of their own, but the node's PID namespace
                if os.readlink(entry / 'ns' / 'pid') != namespace:
                    continue
                title = (entry / 'cmdline').read_bytes()
            except OSError:
                continue
            if title.startswith(b'ray::ray_job'):
                return True
        return False

    def kill(self, index):
        """Kill every process of worker node ``index`` (SIGKILL to its process group)."""
        _kill(self.processes[1 + index])

    def stop(self):
        """Kill every node and remove their files."""
        for process in self.processes:
            _kill(process)
        shutil.rmtree(self.root, ignore_errors=True)


def _kill(process):
    """Kill a node's process group and reap it (its PID namespace takes every process)."""
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pass


def _pid_namespace(process):
    """Return the PID namespace of a node: that of the ``unshare`` process's child."""
    for entry in pathlib.Path('/proc').iterdir():
        try:
            # /proc/PID/stat: 'pid (command) state ppid ...'; the command may hold spaces.
            parent = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            if entry.name.isdigit() and parent == process.pid:
                return os.readlink(entry / 'ns' / 'pid')
        except (OSError, ValueError, IndexError):
            continue
    raise Unavailable(f'node process {process.pid} has no child (it ended)')


def _listening(port):
    """Return whether something accepts TCP connections on ``port`` of this machine."""
    with socket.socket() as probe:
        probe.settimeout(0.5)
        return probe.connect_ex(('127.0.0.1', port)) == 0
