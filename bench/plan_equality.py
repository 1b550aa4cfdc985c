"""
Plans of a source tree against those of a baseline commit: counts, order, values (issue 20).

Usage from the repository root::

    python bench/plan_equality.py [--baseline 08441fb] [--tree PATH] [--quick] [--out FILE]
                                  [--meshes DIR] [--dump FILE]

Every mesh of ``../shared/meshes`` (or ``--meshes``; skipped with a note when absent) and
every built-in object is decomposed once and planned with the robotiq_2f85 preset and the
default PlanParams in the settings of ``SETTINGS``: no support plane or the table under the
object (the plane through its lowest vertex, normal +z, as ``quadgrasp demo`` and
``--support-plane lowest`` build it), ranked by robustness (the default) or by the L1 epsilon
without robustness; three built-in objects also with a box obstacle beside them. ``--quick``:
the built-in objects and three shared meshes. One process per code, one core. The baseline
(exported with ``git archive``) is planned once and cached in ``CACHE`` (keyed by its commit,
the cases and ``RECORDER``); the tree under test (default: this repository) is planned on
every run (``--dump``: its records as JSON). Recorded (``RECORDER``): the counts, the grasps
in order (every numeric field, L-infinity epsilon of the first two, contact patches), the
candidates, verdicts, load and torque values, the warning. Equal: same keys, lengths, ints
and strings; floats with |a - b| <= 1e-12 max(1, |a|, |b|), NaN equal to NaN. Exit status 0
when every case is equal, 1 otherwise; ``--out``: the table as markdown.

The planner's API is called in one place, ``API`` (``prepare`` and ``plan_case``): when the
API changes, add a branch there for the new one and keep the older one below it.
"""

import argparse
import hashlib
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / 'shared' / 'meshes'
CACHE = pathlib.Path(tempfile.gettempdir()) / 'quadgrasp_plan_equality'
QUICK_MESHES = ('can_robosuite', 'lemon_robosuite', 'mug_pybullet')
OBSTACLE_OBJECTS = ('bottle', 'box', 'can')
RELATIVE = 1e-12
# label: (support plane under the object?, PlanParams fields, box obstacle beside it?)
SETTINGS = {
    'free robust': (False, {}, False),
    'free l1': (False, {'metric': 'l1', 'robust_candidates': 0}, False),
    'table robust': (True, {}, False),
    'table l1': (True, {'metric': 'l1', 'robust_candidates': 0}, False),
    'table obstacle': (True, {}, True),
}

# The planner's API, the only code of the worker that imports quadgrasp. Defines
# load_gripper(name), builtin_object(name) -> (vertices, faces),
# prepare(vertices, faces) -> the prepared (decomposed) object, and
# plan_case(graspable, vertices, gripper, support, fields, obstacles) -> PlanResult, where
# support: plan with the table under the object (plane through the lowest vertex, +z);
# fields: PlanParams fields; obstacles: list of (vertices, faces) arrays.
API = r"""
try:
    # A NEWER API GOES HERE: replace the next line by its imports and its prepare() and
    # plan_case() (e.g. a Scene holding the support plane and the obstacles). A tree without
    # its modules raises ImportError and falls back to the older API below.
    raise ImportError('no newer planner API known')
except ImportError:
    # The API of 08441fb: support plane and obstacles are PlanParams fields.
    from quadgrasp_core.grasping.planner import plan_grasps
    from quadgrasp_core.grasping.results import PlanParams
    from quadgrasp_core.grasping.support import lowest_support_plane
    from quadgrasp_core.gripper import load_gripper
    from quadgrasp_core.objects import GraspableObject
    from quadgrasp_core.presentation.shapes import builtin_object

    def prepare(vertices, faces):
        return GraspableObject.from_mesh(vertices, faces)

    def plan_case(graspable, vertices, gripper, support, fields, obstacles):
        if support:
            fields = dict(fields, support_plane=lowest_support_plane(vertices))
        if obstacles:
            fields = dict(fields, obstacles=list(obstacles))
        return plan_grasps(graspable, gripper, PlanParams(**fields))
"""

# What is recorded of a PlanResult (only attributes meant to stay); runs after API.
RECORDER = r"""
import json, math, sys
import numpy as np
import trimesh


def num(x):
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def vec(x):
    return [num(v) for v in np.asarray(x, dtype=np.float64).ravel()]


def grasp(g, linf):
    out = {'rank': int(g.rank), 'surface_id': int(g.surface_id),
           'surface_type': int(g.surface_type), 'candidate_index': int(g.candidate_index),
           'position': vec(g.position), 'rotation': vec(g.rotation),
           'quality_l1': num(g.quality_l1)}
    for name in ('quality', 'epsilon', 'opening_width', 'pregrasp_distance',
                 'approach_angle', 'support_clearance', 'min_grip_force', 'weight_margin',
                 'robustness'):
        out[name] = num(getattr(g, name))
    if linf:
        out['quality_linf'] = num(g.quality_linf)
    out['contacts'] = [{'area': num(c.area), 'normal_force': num(c.normal_force),
                        'e_n': num(c.e_n), 'centroid': vec(c.centroid)} for c in g.contacts]
    return out


def record(result):
    return {'counts': {k: int(v) for k, v in result.counts.items()},
            'grasps': [grasp(g, i < 2) for i, g in enumerate(result.grasps)],
            'candidates': [[int(c.surface_id), int(c.candidate_index), num(c.epsilon)]
                           for c in result.candidates],
            'verdicts': sorted([int(k[0]), int(k[1]), str(v)]
                               for k, v in result.verdicts.items()),
            'mass': num(result.mass), 'center_of_mass': vec(result.center_of_mass),
            'torque_scale': num(result.torque_scale),
            'torque_reference': vec(result.torque_reference), 'warning': str(result.warning)}


def obstacle_beside(vertices):
    # A box 2 cm thick at 2 cm from the object's +x side, as wide (y) and half as tall: it
    # blocks the grasps from +x and some from above, not all.
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    size = (0.02, hi[1] - lo[1], 0.5 * (hi[2] - lo[2]))
    box = trimesh.creation.box(extents=size)
    box.apply_translation([hi[0] + 0.03, 0.5 * (lo[1] + hi[1]), lo[2] + 0.5 * size[2]])
    return np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64)


def load(item):
    if item['builtin']:
        vertices, faces = builtin_object(item['name'])
    else:
        mesh = trimesh.load(item['path'], force='mesh')
        vertices, faces = mesh.vertices, mesh.faces
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)


cases = json.loads(open(sys.argv[1]).read())
gripper = load_gripper('robotiq_2f85')
out = {}
for item in cases:
    vertices, faces = load(item)
    graspable = prepare(vertices, faces)
    for label, (support, fields, obstacle) in item['settings'].items():
        obstacles = [obstacle_beside(vertices)] if obstacle else []
        result = plan_case(graspable, vertices, gripper, support, fields, obstacles)
        out[item['name'] + ' / ' + label] = record(result)
    print(item['name'], file=sys.stderr, flush=True)
open(sys.argv[2], 'w').write(json.dumps(out))
"""


def case_set(quick, meshes):
    """Return (cases, notes): the objects to plan with their settings, and what was skipped."""
    from quadgrasp_core.presentation.shapes import BUILTIN_OBJECTS
    plain = {k: v for k, v in SETTINGS.items() if not v[2]}
    cases = [{'name': name, 'builtin': True, 'path': None,
              'settings': SETTINGS if name in OBSTACLE_OBJECTS else plain}
             for name in BUILTIN_OBJECTS]
    notes = []
    index = meshes / 'meshes.json'
    if not index.exists():
        notes.append(f'no shared meshes ({meshes} is absent): skipped')
        return cases, notes
    for entry in json.loads(index.read_text()):
        if quick and entry['name'] not in QUICK_MESHES:
            continue
        path = meshes / entry['file']
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        cases.append({'name': entry['name'], 'builtin': False, 'path': str(path),
                      'sha256': digest, 'settings': plain})
    return cases, notes


def run_worker(tree, cases, empty):
    """Return the records of ``cases`` planned with the code in ``tree`` and its seconds."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED='0')
    for name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS',
                 'NUMBA_NUM_THREADS'):
        env[name] = '1'
    cases_file, out_file = pathlib.Path(empty) / 'cases.json', pathlib.Path(empty) / 'out.json'
    cases_file.write_text(json.dumps(cases))
    start = time.perf_counter()
    # From an empty directory, so nothing there shadows the code under test.
    done = subprocess.run([sys.executable, '-c', API + RECORDER, str(cases_file), str(out_file)],
                          env=env, cwd=empty, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f'planning with {tree} failed:\n{done.stderr}')
    return json.loads(out_file.read_text()), time.perf_counter() - start


def baseline_records(commit, cases, empty):
    """Return (full hash, records, seconds or None when cached) of the baseline commit."""
    full = subprocess.run(['git', 'rev-parse', commit], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()
    # Keyed by what is planned and recorded (the meshes by content, not by path).
    content = [{k: v for k, v in case.items() if k != 'path'} for case in cases]
    key = hashlib.sha256(json.dumps([content, RECORDER], sort_keys=True).encode()).hexdigest()
    path = CACHE / f'{full}-{key[:16]}.json'
    if path.exists():
        return full, json.loads(path.read_text()), None
    with tempfile.TemporaryDirectory() as directory:
        archive = subprocess.run(['git', 'archive', full], cwd=REPO, check=True,
                                 capture_output=True).stdout
        subprocess.run(['tar', '-x', '-C', directory], input=archive, check=True)
        records, seconds = run_worker(directory, cases, empty)
    CACHE.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(records))
    return full, records, seconds


def compare(a, b, where, diffs, worst):
    """Append to ``diffs`` where ``a`` and ``b`` differ; raise ``worst`` [abs, scaled]."""
    if isinstance(a, dict) and isinstance(b, dict):
        if sorted(a) != sorted(b):
            diffs.append(f'{where}: keys {sorted(set(a) ^ set(b))} in one only')
        for key in [key for key in a if key in b]:  # in the record's order
            compare(a[key], b[key], f'{where}.{key}', diffs, worst)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            diffs.append(f'{where}: length {len(a)} != {len(b)}')
        for i, (x, y) in enumerate(zip(a, b)):
            compare(x, y, f'{where}[{i}]', diffs, worst)
    elif (isinstance(a, float) or a in ('nan', 'inf', '-inf')) and (
            isinstance(b, float) or b in ('nan', 'inf', '-inf')):
        x, y = float(a), float(b)  # 'nan', 'inf', '-inf' too
        if math.isnan(x) and math.isnan(y) or x == y:
            return
        # Different non-finite values, or a non-finite and a finite one, differ by inf.
        finite = math.isfinite(x) and math.isfinite(y)
        gap = abs(x - y) if finite else math.inf
        worst[0] = max(worst[0], gap)
        scaled = gap / max(1.0, abs(x), abs(y)) if finite else math.inf
        worst[1] = max(worst[1], scaled)
        if not scaled <= RELATIVE:
            diffs.append(f'{where}: {a!r} != {b!r}')
    elif type(a) is not type(b) or a != b:
        diffs.append(f'{where}: {a!r} != {b!r}')


def main(argv=None):
    """Plan with the baseline and the tree, compare, print the table; return the status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--baseline', default='08441fb')
    parser.add_argument('--tree', default=str(REPO))
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--meshes', default=str(SHARED_MESHES))
    parser.add_argument('--out', default=None, help='write the table (markdown) there')
    parser.add_argument('--dump', default=None, help="write the tree's records (JSON) there")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    cases, notes = case_set(args.quick, pathlib.Path(args.meshes).resolve())
    with tempfile.TemporaryDirectory() as empty:
        full, base, base_seconds = baseline_records(args.baseline, cases, empty)
        tree, tree_seconds = run_worker(pathlib.Path(args.tree).resolve(), cases, empty)
    if args.dump:
        pathlib.Path(args.dump).write_text(json.dumps(tree, indent=1))
    for name in OBSTACLE_OBJECTS:
        counts = base.get(f'{name} / table obstacle', {}).get('counts', {})
        if counts.get('rejected_obstacle', 0) == 0:
            notes.append(f'the obstacle beside {name} rejects no grasp in the baseline')
    lines = [f'# Plans of {args.tree} against {full[:7]} (bench/plan_equality.py)', '',
             f'Baseline: {"cached" if base_seconds is None else f"{base_seconds:.0f} s"}; '
             f'tree: {tree_seconds:.0f} s. Floats equal when |a - b| <= {RELATIVE:g} max(1, |a|, '
             '|b|) (the scaled difference); NaN equals NaN.', '']
    lines += [f'Note: {note}' for note in notes] + ([''] if notes else [])
    lines += ['| case | grasps | candidates | max abs diff | max scaled diff | result |',
              '|---|---:|---:|---:|---:|---|']
    failures = {}
    for name in list(base) + [name for name in tree if name not in base]:
        diffs, worst = [], [0.0, 0.0]
        if name not in base or name not in tree:
            diffs.append(f'{name}: only in the {"tree" if name in tree else "baseline"}')
        else:
            compare(base[name], tree[name], name, diffs, worst)
        b = tree.get(name, base.get(name))
        lines.append(f'| {name} | {len(b["grasps"])} | {len(b["candidates"])} | '
                     f'{worst[0]:.1e} | {worst[1]:.1e} | {"DIFF" if diffs else "OK"} |')
        if diffs:
            failures[name] = diffs
    lines += ['', f'{len(failures)} of {len(base)} cases differ.' if failures
              else f'All {len(base)} cases equal.']
    # The first differing fields of every differing case (at most 3 each, 60 in all).
    shown = [d for diffs in failures.values() for d in diffs[:3]][:60]
    omitted = sum(len(diffs) for diffs in failures.values()) - len(shown)
    lines += [f'- {d}' for d in shown] + ([f'- ... and {omitted} more'] if omitted else [])
    text = '\n'.join(lines) + '\n'
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text)
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
