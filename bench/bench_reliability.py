"""
Reliability of the grasp_planner node under load (issue 13): memory, load, client QoS.

The node runs as its own process (``python -m quadgrasp_ros.grasp_planner`` with
``config/grasp_planner.yaml``), on a private ROS domain; clients are other processes.

- ``memory``: node RSS before, at the peak of, and after a refused 2,000,000-face request
  (RESULT_MESH_TOO_LARGE), and 3 s later.
- ``load``: 5 client processes x 100 calls mixing cached objects, new objects and hostile
  meshes (NaN, out-of-range indices, 1e100 coordinates, 5k-face triangle soups with a short
  timeout); answered, lost, p50 / p99 latency per kind, node RSS before and after.
- ``qos``: which client pattern loses answers at the services' default QoS (keep last 10):
  5 clients x 20 concurrent calls, spinning every 10 ms or spinning only after a pause.

Each mode writes its table into ``bench/results/reliability.md`` (between its markers).
Usage: ``.venv/bin/python bench/bench_reliability.py memory|load|qos|all``
"""

import argparse
import multiprocessing
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from bench_fuzz import write_section  # noqa: E402, I100
import numpy as np  # noqa: E402

# Seconds allowed for one call before it counts as lost.
CALL_TIMEOUT = 60.0


def _rss_mb(pid):
    """Return the resident set size of a process, MB."""
    for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def _peak_mb(pid):
    """Return the peak resident set size (VmHWM) of a process, MB."""
    for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def _reset_peak(pid):
    """Reset a process's VmHWM to its current RSS (Linux clear_refs 5)."""
    try:
        pathlib.Path(f'/proc/{pid}/clear_refs').write_text('5')
    except OSError:
        pass


class Node:
    """The planner node in its own process, on a private domain."""

    def __init__(self, domain, extra_args=()):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1',
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')])
        self.log_path = pathlib.Path(f'/tmp/quadgrasp_bench_node_{domain}.log')
        self._log = open(self.log_path, 'w')
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'quadgrasp_ros.grasp_planner', '--ros-args',
             '--params-file', str(REPO / 'config' / 'grasp_planner.yaml'), *extra_args],
            env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=tempfile.mkdtemp())
        self.pid = self.process.pid

    def stop(self):
        """Stop the node with SIGINT (kill after 10 s)."""
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._log.close()


class Client:
    """A client of the node's service in this process (its own context)."""

    def __init__(self, domain, depth=100, name='bench_client'):
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        import rclpy
        from quadgrasp_interfaces.srv import PlanGrasps
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.client = self.node.create_client(
            PlanGrasps, 'plan_grasps',
            qos_profile=QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        end = time.monotonic() + 120.0
        while not self.client.wait_for_service(timeout_sec=0.5):
            if time.monotonic() > end:
                raise RuntimeError('the node never offered its service')

    def call(self, request, timeout=CALL_TIMEOUT):
        """Return ``(response or None, seconds)``."""
        start = time.monotonic()
        future = self.client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        seconds = time.monotonic() - start
        if not future.done():
            self.client.remove_pending_request(future)
            return None, seconds
        return future.result(), seconds

    def close(self):
        """Destroy the client and its context."""
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def raw_request(vertices, faces, **fields):
    """Return a PlanGrasps request with a mesh copied as given (no validation)."""
    from geometry_msgs.msg import Point
    from msg_adapters.services import plan_request
    from shape_msgs.msg import MeshTriangle
    request = plan_request(**fields)
    request.mesh.vertices = [Point(x=float(x), y=float(y), z=float(z))
                             for x, y, z in np.asarray(vertices, dtype=np.float64).tolist()]
    request.mesh.triangles = [MeshTriangle(vertex_indices=[int(i) % 2 ** 32 for i in row])
                              for row in np.asarray(faces).tolist()]
    return request


# ---- memory ------------------------------------------------------------------------------------

def _huge_request(n_faces):
    """Return a PlanGrasps request of a sphere-like soup with ``n_faces`` triangles."""
    from geometry_msgs.msg import Point
    from msg_adapters.services import plan_request
    from shape_msgs.msg import MeshTriangle
    rng = np.random.default_rng(0)
    n_vertices = n_faces // 2 + 2
    vertices = rng.normal(size=(n_vertices, 3)) * 0.05
    faces = rng.integers(0, n_vertices, size=(n_faces, 3))
    request = plan_request()
    request.mesh.vertices = [Point(x=x, y=y, z=z) for x, y, z in vertices.tolist()]
    request.mesh.triangles = [MeshTriangle(vertex_indices=row) for row in faces.tolist()]
    return request


def memory(domain, n_faces=2_000_000, repeats=2):
    """Measure node RSS around refused huge requests; return the markdown section."""
    from msg_adapters.services import plan_request
    from quadgrasp_core.presentation.shapes import builtin_object
    node = Node(domain)
    rows = []
    try:
        client = Client(domain)
        response, _ = client.call(plan_request(*builtin_object('can')))
        assert response is not None and response.success, response
        time.sleep(1.0)
        print('building the request ...', flush=True)
        request = _huge_request(n_faces)
        for k in range(repeats):
            before = _rss_mb(node.pid)
            _reset_peak(node.pid)
            response, seconds = client.call(request, timeout=300.0)
            after = _rss_mb(node.pid)
            time.sleep(3.0)
            later = _rss_mb(node.pid)
            rows.append((k + 1, before, _peak_mb(node.pid), after, later,
                         response.result_code if response else None, seconds))
            print(rows[-1], flush=True)
        client.close()
    finally:
        node.stop()
    lines = ['<!-- memory:start -->', '## Memory: a refused 2,000,000-face request',
             '', f'bench/bench_reliability.py memory: the node process with '
             f'config/grasp_planner.yaml (max_mesh_faces 200000), one client process; a '
             f'{n_faces}-face request (CDR {(n_faces * 12 + (n_faces // 2) * 24) / 1e6:.0f} MB) '
             'sent twice after a warm-up call. RSS of the node process (VmRSS, VmHWM).', '',
             '| call | RSS before (MB) | peak (MB) | RSS at the answer (MB) | RSS 3 s later (MB) '
             '| result code | seconds |', '|---:|---:|---:|---:|---:|---:|---:|']
    for row in rows:
        lines.append('| {} | {:.0f} | {:.0f} | {:.0f} | {:.0f} | {} | {:.1f} |'.format(*row))
    lines += ['', '<!-- memory:end -->']
    return '\n'.join(lines)


# ---- load --------------------------------------------------------------------------------------

def _load_client(domain, index, calls, queue):
    """One load client process: ``calls`` calls of mixed kinds; put its records on queue."""
    from msg_adapters.services import plan_request
    from quadgrasp_core.presentation import shapes
    rng = np.random.default_rng(100 + index)
    client = Client(domain, name=f'load_client_{index}')
    cached = {name: shapes.builtin_object(name) for name in ('can', 'ellipsoid')}
    records = []
    for k in range(calls):
        kind = ('cached', 'cached', 'new', 'hostile')[k % 4]
        if kind == 'cached':
            name = ('can', 'ellipsoid')[k % 2]
            request = plan_request(*cached[name], mesh_position=(0.01 * k, 0.0, 0.0))
        elif kind == 'new':
            radius = float(rng.uniform(0.02, 0.035))
            request = plan_request(*shapes.sphere(radius=radius, subdivisions=3))
        else:
            which = k // 4 % 4
            vertices, faces = shapes.sphere(radius=0.03, subdivisions=2)
            if which == 0:
                vertices = vertices.copy()
                vertices[3] = np.nan
                request = raw_request(vertices, faces)
            elif which == 1:
                request = raw_request(vertices, np.where(faces == 5, 10 ** 6, faces))
            elif which == 2:
                request = raw_request(vertices * 1e100, faces)
            else:
                soup = rng.normal(size=(15000, 3)) * 0.05
                request = raw_request(soup, np.arange(15000).reshape(-1, 3), timeout=1.0)
        response, seconds = client.call(request)
        records.append((kind, None if response is None else int(response.result_code),
                        seconds))
    client.close()
    queue.put(records)


def _warm_up(domain, name):
    """Plan two built-in objects through the node (kernels, caches), then let it settle."""
    from msg_adapters.services import plan_request
    from quadgrasp_core.presentation import shapes
    warm = Client(domain, name=name)
    for shape in ('can', 'ellipsoid'):
        warm.call(plan_request(*shapes.builtin_object(shape)))
    warm.close()
    time.sleep(1.0)


def _load_round(domain, clients, calls):
    """Return the records of one round: ``clients`` processes of ``calls`` load calls each."""
    context = multiprocessing.get_context('spawn')
    queue = context.Queue()
    workers = [context.Process(target=_load_client, args=(domain, i, calls, queue))
               for i in range(clients)]
    for worker in workers:
        worker.start()
    records = [r for _ in workers for r in queue.get(timeout=3600)]
    for worker in workers:
        worker.join()
    return records


def load(domain, clients=5, calls=100):
    """Run the load benchmark; return the markdown section."""
    node = Node(domain)
    try:
        _warm_up(domain, 'load_warmup')
        before = _rss_mb(node.pid)
        _reset_peak(node.pid)
        start = time.monotonic()
        records = _load_round(domain, clients, calls)
        wall = time.monotonic() - start
        peak = _peak_mb(node.pid)
        after = _rss_mb(node.pid)
        time.sleep(3.0)
        later = _rss_mb(node.pid)
    finally:
        node.stop()
    lines = ['<!-- load:start -->', '## Load: 5 client processes x 100 calls', '',
             f'bench/bench_reliability.py load: {clients} client processes, each {calls} calls '
             'one after the other (so 5 in flight), a quarter each: cached can, cached '
             'ellipsoid (both at a new mesh_pose), a new sphere (new radius: decomposed), a '
             'hostile mesh (NaN vertex, index out of range, 1e100 m coordinates, 5k-face '
             f'triangle soup with a 1 s timeout, in turn). {wall:.0f} s in all on '
             f'{os.cpu_count()} cores. Node RSS before {before:.0f} MB, peak {peak:.0f} MB, '
             f'after {after:.0f} MB, 3 s later {later:.0f} MB.', '',
             '| kind | calls | answered | lost | result codes | p50 (s) | p99 (s) |',
             '|---|---:|---:|---:|---|---:|---:|']
    for kind in ('cached', 'new', 'hostile', 'all'):
        rows = [r for r in records if kind == 'all' or r[0] == kind]
        answered = [r for r in rows if r[1] is not None]
        codes = {}
        for r in answered:
            codes[r[1]] = codes.get(r[1], 0) + 1
        seconds = np.array([r[2] for r in answered]) if answered else np.zeros(1)
        lines.append(f'| {kind} | {len(rows)} | {len(answered)} | {len(rows) - len(answered)} | '
                     + ', '.join(f'{c}: {n}' for c, n in sorted(codes.items()))
                     + f' | {np.percentile(seconds, 50):.3f} | {np.percentile(seconds, 99):.3f} |')
    lines += ['', '<!-- load:end -->']
    return '\n'.join(lines)


def soak(domain, seconds=600.0, clients=5, calls=20):
    """Run rounds of the load mix for ``seconds``; return the markdown section (RSS per round)."""
    node = Node(domain)
    rows = []
    try:
        _warm_up(domain, 'soak_warmup')
        first = _rss_mb(node.pid)
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            records = _load_round(domain, clients, calls)
            answered = sum(r[1] is not None for r in records)
            rows.append((time.monotonic() - start, len(records), answered, _rss_mb(node.pid)))
    finally:
        node.stop()
    rss = np.array([r[3] for r in rows])
    half = len(rss) // 2
    lines = ['<!-- soak:start -->', f'## Soak: {seconds / 60:.0f} minutes of the load mix', '',
             f'bench/bench_reliability.py soak: rounds of {clients} client processes x {calls} '
             f'calls of the load mix (cached, new, hostile), {len(rows)} rounds, '
             f'{sum(r[1] for r in rows)} calls, {sum(r[2] for r in rows)} answered. Node RSS '
             f'after warm-up {first:.0f} MB; after the first round {rss[0]:.0f} MB; mean over '
             f'the first half of the rounds {rss[:max(half, 1)].mean():.0f} MB, over the second '
             f'half {rss[half:].mean():.0f} MB; last {rss[-1]:.0f} MB, largest '
             f'{rss.max():.0f} MB.',
             '', '| minute | calls | answered | node RSS (MB) |', '|---:|---:|---:|---:|']
    for elapsed, total, answered, mb in rows[::max(1, len(rows) // 12)]:
        lines.append(f'| {elapsed / 60:.1f} | {total} | {answered} | {mb:.0f} |')
    lines += ['', '<!-- soak:end -->']
    return '\n'.join(lines)


# ---- client QoS --------------------------------------------------------------------------------

def _qos_client(domain, index, calls, pattern, depth, queue):
    """One client process: a burst of ``calls`` concurrent calls, spun by ``pattern``."""
    from msg_adapters.services import plan_request
    from quadgrasp_core.presentation import shapes
    client = Client(domain, depth=depth, name=f'qos_client_{index}')
    request = plan_request(*shapes.builtin_object('can'), max_grasps=1)
    client.call(request)  # warm: the object and plan are cached
    futures = [client.client.call_async(request) for _ in range(calls)]
    end = time.monotonic() + 30.0
    if pattern == 'pause':
        time.sleep(3.0)  # busy elsewhere while the answers arrive
    while time.monotonic() < end and not all(f.done() for f in futures):
        client.executor.spin_once(timeout_sec=0.01)
    queue.put(sum(f.done() for f in futures))
    client.close()


def qos(domain, clients=5, calls=20):
    """Measure answers lost per client pattern; return the markdown section."""
    node = Node(domain)
    rows = []
    try:
        warm = Client(domain, name='qos_warmup')
        from msg_adapters.services import plan_request
        from quadgrasp_core.presentation import shapes
        warm.call(plan_request(*shapes.builtin_object('can'), max_grasps=1))
        warm.close()
        context = multiprocessing.get_context('spawn')
        for pattern, depth in (('spin every 10 ms', 10), ('pause 3 s, then spin', 10),
                               ('pause 3 s, then spin', 100)):
            queue = context.Queue()
            workers = [context.Process(target=_qos_client, args=(
                domain, i, calls, 'pause' if 'pause' in pattern else 'spin', depth, queue))
                for i in range(clients)]
            for worker in workers:
                worker.start()
            answered = sum(queue.get(timeout=300) for _ in workers)
            for worker in workers:
                worker.join()
            rows.append((pattern, depth, clients * calls, answered))
            print(rows[-1], flush=True)
    finally:
        node.stop()
    lines = ['<!-- qos:start -->', '## Client QoS: which pattern loses answers', '',
             f'bench/bench_reliability.py qos: {clients} client processes each send {calls} '
             'calls at once (a cached object and plan: answered in milliseconds) and then '
             'either spin every 10 ms, or do something else for 3 s before spinning.', '',
             '| client pattern | history depth | calls | answered | lost |',
             '|---|---:|---:|---:|---:|']
    for pattern, depth, total, answered in rows:
        lines.append(f'| {pattern} | {depth} | {total} | {answered} | {total - answered} |')
    lines += ['', '<!-- qos:end -->']
    return '\n'.join(lines)


# ---- lock-out ----------------------------------------------------------------------------------

def lockout(domain, soups=4, soup_faces=5000, budget=1.5):
    """
    Time a cheap request before, during and after a burst of expensive ones; return markdown.

    Cheap: the cached built-in can with a new ``min_quality`` (its candidates evaluated anew).
    Expensive: ``soups`` triangle soups of ``soup_faces`` faces (decomposed first, then
    planned at once with a ``budget`` s timeout; a full plan would take about 12 s each).
    """
    from msg_adapters.services import plan_request
    from quadgrasp_core.presentation import shapes
    node = Node(domain)
    try:
        _warm_up(domain, 'lockout_warmup')
        client = Client(domain, name='lockout')
        can = shapes.builtin_object('can')
        quality = iter(np.arange(1, 100) * 1e-6)
        client.call(plan_request(*can))
        normal = [client.call(plan_request(*can, min_quality=next(quality)))[1]
                  for _ in range(3)]
        rng = np.random.default_rng(0)
        meshes = [(rng.normal(size=(3 * soup_faces, 3)) * 0.05,
                   np.arange(3 * soup_faces).reshape(-1, 3)) for _ in range(soups)]
        for vertices, faces in meshes:  # decompositions first (kept while these time out)
            client.call(plan_request(vertices, faces, timeout=0.01))
        time.sleep(5.0)
        start = time.monotonic()
        burst = [client.client.call_async(plan_request(v, f, timeout=budget)) for v, f in meshes]
        during = client.client.call_async(plan_request(*can, min_quality=next(quality)))
        during_seconds = None
        end = time.monotonic() + CALL_TIMEOUT
        while time.monotonic() < end and not all(f.done() for f in burst + [during]):
            client.executor.spin_once(timeout_sec=0.005)
            if during_seconds is None and during.done():
                during_seconds = time.monotonic() - start
        burst_seconds = time.monotonic() - start
        codes = [f.result().result_code if f.done() else None for f in burst]
        after = [client.call(plan_request(*can, min_quality=next(quality)))[1]
                 for _ in range(3)]
        client.close()
    finally:
        node.stop()
    typical = float(np.median(normal))
    lines = ['<!-- lockout:start -->', '## Lock-out: a cheap request after a burst', '',
             f'bench/bench_reliability.py lockout: the node process with config/grasp_planner'
             f'.yaml; one client. Cheap: the cached built-in can with a new min_quality (its '
             f'candidates evaluated anew). Burst: {soups} triangle soups of {soup_faces} faces '
             f'(decomposed first), planned at once with a {budget:g} s timeout (a full plan '
             f'takes about 12 s each), and one cheap request sent with them.', '',
             '| cheap request | seconds | / normal |', '|---|---:|---:|',
             f'| normal (median of 3, idle node) | {typical:.3f} | 1.00 |',
             f'| sent with the burst | {during_seconds or float("nan"):.3f} | '
             f'{(during_seconds or float("nan")) / typical:.2f} |']
    for k, seconds in enumerate(after, start=1):
        lines.append(f'| after the burst, call {k} | {seconds:.3f} | {seconds / typical:.2f} |')
    lines += ['', f'Burst answered in {burst_seconds:.2f} s, result codes {codes} '
              f'(7: timed out).', '', '<!-- lockout:end -->']
    return '\n'.join(lines)


def main():
    """Run the chosen benchmarks and write their sections."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', choices=['memory', 'load', 'qos', 'soak', 'lockout', 'all'])
    parser.add_argument('--seconds', type=float, default=600.0, help='soak duration')
    parser.add_argument('--domain', type=int, default=77)
    parser.add_argument('--faces', type=int, default=2_000_000)
    args = parser.parse_args()
    # In the order 'all' runs them (the soak only when asked for by name).
    runs = {'memory': lambda: memory(args.domain, args.faces), 'load': lambda: load(args.domain),
            'soak': lambda: soak(args.domain, args.seconds),
            'lockout': lambda: lockout(args.domain), 'qos': lambda: qos(args.domain)}
    for mode, run in runs.items():
        if args.mode == mode or (args.mode == 'all' and mode != 'soak'):
            section = run()
            write_section(section, f'<!-- {mode}:start -->', f'<!-- {mode}:end -->')
            print(section)


if __name__ == '__main__':
    main()
