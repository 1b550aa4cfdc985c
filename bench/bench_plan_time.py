"""
Plan time of the 16k-face scans against a baseline commit, in the same run (issue 10).

Usage from the repository root (writes ``bench/results/plan_time.md``)::

    python bench/bench_plan_time.py [--baseline 792cdb2] [--repeat 3] [--out FILE]

The baseline's sources are exported (``git archive``) into a temporary directory. For every
16384-face mesh of ``../shared/meshes`` and every repeat, one fresh process per code (the
baseline's, then this tree's, alternating, so both see the same machine load) warms up on a
small built-in sphere (imports, numba kernels from their cache) and then times one cold plan
of the mesh from its arrays: decomposition and planning with the default gripper and
parameters, no support plane (the baseline has none). One core (BLAS and numba threads 1).
The table gives the median seconds of each and their ratio.
"""

import argparse
import json
import multiprocessing
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / 'shared' / 'meshes'
FACES = 16384

# Runs in the child with the code under test first on sys.path; prints one JSON line.
WORKER = r"""
import json, sys, time
import numpy as np
import trimesh
from quadgrasp_core.gripper import load_gripper
try:
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.grasping.planner import plan_grasps

    def plan(vertices, faces, gripper):
        return plan_grasps(GraspableObject.from_mesh(vertices, faces), gripper)

    from quadgrasp_core.presentation.shapes import sphere
except ImportError:
    from quadgrasp_core.planner import plan_grasps as _old
    from quadgrasp_core.shapes import sphere

    def plan(vertices, faces, gripper):
        return _old(vertices, faces, gripper)
gripper = load_gripper('robotiq_2f85')
plan(*sphere(radius=0.03, subdivisions=2), gripper)
mesh = trimesh.load(sys.argv[1], force='mesh')
vertices = np.asarray(mesh.vertices, dtype=np.float64)
faces = np.asarray(mesh.faces, dtype=np.int64)
start = time.perf_counter()
result = plan(vertices, faces, gripper)
seconds = time.perf_counter() - start
print(json.dumps({'seconds': seconds, 'grasps': len(result.grasps)}))
"""


def scans():
    """Return the (name, path) of the shared meshes with FACES faces."""
    entries = json.loads((SHARED_MESHES / 'meshes.json').read_text())
    return [(e['name'], SHARED_MESHES / e['file']) for e in entries if e['faces'] == FACES]


def export(commit, directory):
    """Write the sources of ``commit`` into ``directory``; return the full hash."""
    full = subprocess.run(['git', 'rev-parse', commit], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()
    archive = subprocess.run(['git', 'archive', full], cwd=REPO, check=True,
                             capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(directory)], input=archive, check=True)
    return full


def run_one(tree, path):
    """Return (seconds, grasps) of one cold plan of ``path`` with the code in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED='0')
    for name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS',
                 'NUMBA_NUM_THREADS'):
        env[name] = '1'
    # Run from a neutral directory, so nothing there shadows the code under test.
    out = subprocess.run([sys.executable, '-c', WORKER, str(path)], env=env, check=True,
                         capture_output=True, text=True, cwd=tempfile.gettempdir())
    row = json.loads(out.stdout.strip().splitlines()[-1])
    return row['seconds'], row['grasps']


def main(argv=None):
    """Run the comparison and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--baseline', default='792cdb2')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--out', default=str(REPO / 'bench' / 'results' / 'plan_time.md'))
    args = parser.parse_args(argv)
    head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'], cwd=REPO,
                           capture_output=True, text=True).stdout.strip()
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        baseline = export(args.baseline, directory)
        for name, path in scans():
            times = {'old': [], 'new': []}
            grasps = {}
            for _ in range(args.repeat):
                for label, tree in (('old', directory), ('new', REPO)):
                    seconds, count = run_one(tree, path)
                    times[label].append(seconds)
                    grasps[label] = count
            old, new = statistics.median(times['old']), statistics.median(times['new'])
            rows.append((name, old, new, new / old, grasps['old'], grasps['new']))
            print(f'{name}: {old:.3f} s -> {new:.3f} s ({new / old:.2f}x)', flush=True)
    total_old = sum(r[1] for r in rows)
    total_new = sum(r[2] for r in rows)
    lines = ['# Plan time of the 16k-face scans against a baseline (bench/bench_plan_time.py)',
             '', f'Machine: {platform.machine()}, {multiprocessing.cpu_count()} cores, Python '
             f'{platform.python_version()}, one core per plan. Baseline {baseline[:7]}; code '
             f'{head}{"+dirty" if dirty else ""}. Cold plan from the mesh arrays (decomposition '
             'and planning, default gripper and parameters, no support plane), one fresh '
             f'process per plan after a warm-up; median of {args.repeat}, the two codes '
             'alternating.', '',
             '| object | baseline s | this tree s | ratio | grasps (baseline / this) |',
             '|---|---:|---:|---:|---|']
    for name, old, new, ratio, g_old, g_new in rows:
        lines.append(f'| {name} | {old:.3f} | {new:.3f} | {ratio:.2f} | {g_old} / {g_new} |')
    lines.append(f'| all | {total_old:.3f} | {total_new:.3f} | {total_new / total_old:.2f} | |')
    lines.append('')
    text = '\n'.join(lines)
    pathlib.Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
