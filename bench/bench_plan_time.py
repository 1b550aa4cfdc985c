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
This tree runs in three settings (``RUNS``): the defaults, ranked by the L1 epsilon without
robustness, and that without the surface postures. The table gives the median seconds and
the ratio to the baseline.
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
    try:
        from quadgrasp_core.grasping.params import PlanParams
    except ImportError:  # before the Scene of issue 20: PlanParams lived in results
        from quadgrasp_core.grasping.results import PlanParams

    def plan(vertices, faces, gripper):
        return plan_grasps(GraspableObject.from_mesh(vertices, faces), gripper,
                           PlanParams(**json.loads(sys.argv[2])))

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


# label: (baseline tree?, PlanParams fields of this tree's run, what the run is)
RUNS = {
    'baseline': (True, None, 'the baseline commit with its defaults'),
    'default': (False, {}, 'PlanParams defaults (ranked by robustness, 10 leading candidates '
                           'x 16 samples)'),
    'epsilon ranking': (False, {'metric': 'l1', 'robust_candidates': 0},
                        'ranked by the L1 epsilon, no robustness (the work of the baseline '
                        'plus the surface postures, the weight stage and the executable-grasp '
                        'checks)'),
    'paper postures': (False, {'metric': 'l1', 'robust_candidates': 0,
                               'surface_postures': False},
                       'as epsilon ranking without the surface postures'),
}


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


def run_one(tree, path, cwd, params=None):
    """
    Return (seconds, grasps) of one cold plan of ``path`` with the code in ``tree``.

    ``params``: PlanParams fields (this tree only; the baseline plans with its defaults).
    """
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED='0')
    for name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS',
                 'NUMBA_NUM_THREADS'):
        env[name] = '1'
    # Run from an empty directory, so nothing there shadows the code under test or the
    # standard library.
    out = subprocess.run([sys.executable, '-c', WORKER, str(path), json.dumps(params or {})],
                         env=env,
                         capture_output=True, text=True, cwd=cwd)
    if out.returncode != 0:
        raise RuntimeError(f'the plan of {path} with {tree} failed:\n{out.stderr}')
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
    with tempfile.TemporaryDirectory() as directory, tempfile.TemporaryDirectory() as empty:
        baseline = export(args.baseline, directory)
        for name, path in scans():
            times = {label: [] for label in RUNS}
            grasps = {}
            for _ in range(args.repeat):
                for label, (baseline_tree, params, _) in RUNS.items():
                    tree = directory if baseline_tree else REPO
                    seconds, count = run_one(tree, path, empty, params)
                    times[label].append(seconds)
                    grasps[label] = count
            medians = {label: statistics.median(values) for label, values in times.items()}
            rows.append((name, medians, grasps))
            print(name, {k: round(v, 3) for k, v in medians.items()}, flush=True)
    lines = ['# Plan time of the 16k-face scans against a baseline (bench/bench_plan_time.py)',
             '', f'Machine: {platform.machine()}, {multiprocessing.cpu_count()} cores, Python '
             f'{platform.python_version()}, one core per plan. Baseline {baseline[:7]}; code '
             f'{head}{"+dirty" if dirty else ""}. Cold plan from the mesh arrays (decomposition '
             'and planning, default gripper and parameters, no support plane), one fresh '
             f'process per plan after a warm-up; median of {args.repeat}, the two codes '
             'alternating.', '',
             'Runs of this tree: ' + '; '.join(
                 f'{label}: {note}' for label, (_, _, note) in RUNS.items()
                 if label != 'baseline') + '.',
             '', 'Seconds, and in brackets the ratio to the baseline.', '',
             '| object | ' + ' | '.join(RUNS) + ' | grasps (' + ' / '.join(RUNS) + ') |',
             '|---|' + '---:|' * len(RUNS) + '---|']
    totals = {label: sum(r[1][label] for r in rows) for label in RUNS}
    for name, medians, grasps in rows:
        cells = [f'{medians[label]:.3f} ({medians[label] / medians["baseline"]:.2f})'
                 for label in RUNS]
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' | '
                     + ' / '.join(str(grasps[label]) for label in RUNS) + ' |')
    lines.append('| all | ' + ' | '.join(
        f'{totals[label]:.3f} ({totals[label] / totals["baseline"]:.2f})' for label in RUNS)
        + ' | |')
    lines.append('')
    text = '\n'.join(lines)
    pathlib.Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
