"""
Does the planner depend on the object's frame? Plans of one resting object at 12 yaws.

Usage from the repository root (writes ``bench/results/yaw.md``)::

    python bench/bench_yaw.py [--objects bottle,capsule,...] [--steps 12] [--out FILE]
    python bench/bench_yaw.py --builtin-only        # without ../shared/meshes

Every object is put in its most probable lying resting pose (``clouds.resting.stable_poses``: the
resting facet on ``z = 0``, the centre of mass over the origin), then turned about the table
normal through the centre of mass in ``--steps`` equal steps (object, plane and gravity
together: the plane ``z = 0`` and gravity ``-z`` are unchanged by a yaw about z), plus one
seeded random rigid motion of everything (rotation and translation; plane and gravity
transformed with the mesh). Each pose is planned afresh (``GraspableObject.from_mesh``,
``Scene.of`` with the support plane, robotiq_2f85 at friction 0.5) at grip forces 10 N and
20 N. Per pose: the candidate-stage counts (postures, rejections per stage), the candidates,
the grasps and the best quality. A frame-free planner gives the same row at every yaw.
"""

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.clouds.resting import stable_poses  # noqa: E402
from quadgrasp_core.grasping.candidates.evaluate import evaluate_candidates  # noqa: E402
from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.selection.ranking import select_grasps  # noqa: E402
from quadgrasp_core.gripper import load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.scene import Scene, SupportPlane  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'
FRICTION = 0.5
GRIP_FORCES = (10.0, 20.0)
BUILTIN = ('bottle', 'elliptic_bottle', 'capsule', 'box', 'can')
# Shared meshes above this many faces are left out by default (minutes per pose).
MAX_FACES = 20000
# A resting pose is lying when its height is at most this fraction of its largest extent.
LYING_HEIGHT = 0.6
# Count keys shown per stage (the rest are summed in the JSON).
STAGES = ('rejected_opening', 'rejected_off_surface', 'rejected_collision', 'rejected_stroke',
          'rejected_path', 'rejected_curvature', 'rejected_quality', 'rejected_support',
          'rejected_grip_force')


def yaw_matrix(angle):
    """Return the (3, 3) rotation by ``angle`` radians about +z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_rotation(rng):
    """Return a uniformly random (3, 3) rotation drawn with ``rng``."""
    return Rotation.random(random_state=rng).as_matrix()


def rested(vertices, faces):
    """
    Return the vertices moved into their most probable lying pose (z = 0 table).

    The most probable stable pose (``clouds.resting.stable_poses``) whose height is at most
    ``LYING_HEIGHT`` of the object's largest extent (a bottle on its side), else the most
    probable one.
    """
    transforms, _ = stable_poses(vertices, faces)
    placed = [vertices @ t[:3, :3].T + t[:3, 3] for t in transforms]
    for moved in placed:
        extent = np.ptp(moved, axis=0)
        if extent[2] <= LYING_HEIGHT * extent.max():
            return moved
    return placed[0]


def objects(names, builtin_only):
    """Return ``[(name, vertices, faces)]`` in their resting poses."""
    out = []
    for name in BUILTIN:
        if names is None or name in names:
            vertices, faces = shapes.builtin_object(name)
            out.append((name, rested(vertices, faces), faces))
    listing = SHARED_MESHES / 'meshes.json'
    if builtin_only or not listing.is_file():
        return out
    import trimesh
    for entry in json.loads(listing.read_text()):
        if names is not None and entry['name'] not in names:
            continue
        if names is None and int(entry['faces']) > MAX_FACES:
            continue
        mesh = trimesh.load(str(SHARED_MESHES / entry['file']), force='mesh')
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        out.append((entry['name'], rested(vertices, faces), faces))
    return out


def plan_pose(vertices, faces, rotation, translation, grip_forces):
    """
    Return ``{grip force: plan}`` of the object moved by (rotation, translation).

    The support plane ``z = 0`` is moved alike and gravity is against it. The candidate
    stage does not depend on the grip force: it runs once, the selection once per force.
    """
    moved = vertices @ rotation.T + translation
    normal = rotation @ np.array([0.0, 0.0, 1.0])
    plane = SupportPlane(tuple(normal), -float(normal @ translation))
    scene = Scene.of(GraspableObject.from_mesh(moved, faces), plane)
    hands = [load_gripper('robotiq_2f85').with_overrides(friction_coefficient=FRICTION,
                                                         grip_force=force)
             for force in grip_forces]
    params = PlanParams()
    evaluated = evaluate_candidates(scene, hands[0], params)
    return {force: select_grasps(evaluated, hand, params)
            for force, hand in zip(grip_forces, hands)}


def row(plan):
    """Return the probe's numbers of one plan (a dict)."""
    counts = dict(plan.counts)
    best = plan.grasps[0].quality if plan.grasps else float('nan')
    epsilon = max((g.epsilon for g in plan.grasps), default=float('nan'))
    return {'regions': len(plan.graspable_regions), 'candidates': len(plan.candidates),
            'grasps': len(plan.grasps), 'best': float(best), 'epsilon': float(epsilon),
            'counts': {k: int(v) for k, v in counts.items() if v}}


def poses(steps, seed):
    """Return ``[(label, rotation, translation)]``: the yaws, then one random rigid motion."""
    out = [(f'{360.0 * k / steps:.0f}', yaw_matrix(2.0 * math.pi * k / steps), np.zeros(3))
           for k in range(steps)]
    rng = np.random.default_rng(seed)
    out.append(('rigid', random_rotation(rng), rng.uniform(-0.5, 0.5, size=3)))
    return out


def spread(values):
    """Return 'min-max' of a list of numbers."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return '-'
    lo, hi = min(finite), max(finite)
    return f'{lo:.4g}' if lo == hi else f'{lo:.4g}-{hi:.4g}'


def comparison(results, baseline, label):
    """Return the markdown lines of spreads here against ``baseline`` (a JSON of this probe)."""
    lines = [f'## Spread over the poses: {label} -> this tree', '',
             '| object | force | regions | candidates | grasps | best | epsilon |',
             '|---|---|---|---|---|---|---|']
    for name, by_force in results.items():
        for force, rows in by_force.items():
            before = baseline.get(name, {}).get(str(force))
            cells = []
            for key in ('regions', 'candidates', 'grasps', 'best', 'epsilon'):
                now = spread([r[key] for r in rows.values()])
                old = '?' if before is None else spread([r[key] for r in before.values()])
                cells.append(f'{old} -> {now}')
            lines.append(f'| {name} | {force:.0f} N | ' + ' | '.join(cells) + ' |')
    return lines + ['']


def markdown(results, args, seconds, baseline=None):
    """Return the report (a markdown string)."""
    lines = ['# Frame invariance: one resting object at several yaws', '',
             f'`python bench/bench_yaw.py` ({args.steps} yaws of {360 // args.steps} deg about '
             'the table normal through the centre of mass, then one seeded random rigid motion '
             f'"rigid" (seed {args.seed}); robotiq_2f85, friction {FRICTION}; '
             + (f'{seconds:.0f} s).' if args.rewrite is None
                else f'report rewritten from `{pathlib.Path(args.rewrite).name}`).'), '',
             'Per object and grip force: candidates, grasps and best quality per pose; '
             '"best" is the quality of the first grasp (default metric), "epsilon" the largest '
             'epsilon among the grasps; "spread" is min-max over the poses. Stage counts per '
             'pose are in the JSON '
             f'(`{pathlib.Path(args.out).with_suffix(".json").name}`).', '']
    if baseline is not None:
        lines.extend(comparison(results, baseline, args.baseline_label))
    for name, by_force in results.items():
        for force, rows in by_force.items():
            lines.append(f'## {name}, {force:.0f} N')
            lines.append('')
            labels = list(rows)
            lines.append('| | ' + ' | '.join(labels) + ' | spread |')
            lines.append('|' + '---|' * (len(labels) + 2))
            for key, fmt in (('regions', '{:d}'), ('candidates', '{:d}'), ('grasps', '{:d}'),
                             ('best', '{:.4f}'), ('epsilon', '{:.4f}')):
                values = [rows[label][key] for label in labels]
                lines.append(f'| {key} | ' + ' | '.join(fmt.format(v) for v in values)
                             + f' | {spread(values)} |')
            for stage in STAGES:
                values = [rows[label]['counts'].get(stage, 0) for label in labels]
                if any(values):
                    lines.append(f'| {stage[9:]} | ' + ' | '.join(str(v) for v in values)
                                 + f' | {spread(values)} |')
            lines.append('')
    return '\n'.join(lines) + '\n'


def main(argv=None):
    """Run the probe and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--objects', default=None, help='comma-separated names')
    parser.add_argument('--steps', type=int, default=12)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--builtin-only', action='store_true')
    parser.add_argument('--forces', default=','.join(str(f) for f in GRIP_FORCES))
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' / 'yaw.md'))
    parser.add_argument('--baseline', default=None,
                        help='JSON of this probe on another tree: adds a table of spreads')
    parser.add_argument('--baseline-label', default='baseline')
    parser.add_argument('--rewrite', default=None,
                        help='JSON of this probe: write its report again without planning')
    args = parser.parse_args(argv)
    names = None if args.objects is None else set(args.objects.split(','))
    forces = [float(f) for f in args.forces.split(',')]
    baseline = None if args.baseline is None else json.loads(
        pathlib.Path(args.baseline).read_text())
    start = time.perf_counter()
    results = {}
    if args.rewrite is not None:
        stored = json.loads(pathlib.Path(args.rewrite).read_text())
        results = {name: {float(f): rows for f, rows in by.items()}
                   for name, by in stored.items()}
    for name, vertices, faces in ([] if args.rewrite else objects(names, args.builtin_only)):
        results[name] = {force: {} for force in forces}
        for label, rotation, translation in poses(args.steps, args.seed):
            plans = plan_pose(vertices, faces, rotation, translation, forces)
            for force in forces:
                results[name][force][label] = row(plans[force])
        for force in forces:
            rows = results[name][force]
            summary = {k: spread([r[k] for r in rows.values()])
                       for k in ('candidates', 'grasps', 'best', 'epsilon')}
            print(name, force, summary, flush=True)
    seconds = time.perf_counter() - start
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(results, args, seconds, baseline))
    out.with_suffix('.json').write_text(json.dumps(
        {name: {str(f): rows for f, rows in by.items()} for name, by in results.items()},
        separators=(',', ':')) + '\n')
    print(f'wrote {out}')


if __name__ == '__main__':
    main()
