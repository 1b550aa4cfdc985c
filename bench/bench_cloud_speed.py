"""
Speed of the point-cloud planner per stage, on one core, against another source tree.

Usage from the repository root (writes ``bench/results/clouds_speed.md`` and ``.json``)::

    python bench/bench_cloud_speed.py [--baseline TREE] [--rounds 2] [--repeats 3]

The cases are those of issue 21's targets: the 4-object scenes among the 24 scenes of
``bench_clouds.py`` (the same draws and seeds: 640 x 480 organised clouds, every object
planned) and single objects' clusters of about 20k points (rendered alone, the plane given,
``one_object``, as a ``grasping_msgs`` point cluster is planned). Each tree is timed in a
child process of its own (``--child``: this file with that tree first on ``sys.path``), the
trees taking turns ``--rounds`` times, so that both see the same load; a tree's figure is the
least of its rounds. In a child, every case is planned once to warm up, then ``--repeats``
times: the median whole-call wall and CPU seconds (``time.process_time``: the process runs
on one CPU, one thread for OpenMP and numba); then once more with the stage clocks on, which
split the CPU time of the call exclusively (a stage's time excludes the stages it calls):
- segmentation: ``segmentation.segment_cloud``;
- completion: ``completion.complete`` (the visible side, the quadrics' backs), less the
  decomposition it calls;
- decomposition: ``decomposition.decompose`` (of the visible sides and the completed meshes);
- candidates: ``evaluate_candidates``, less collision and decomposition;
- collision: ``collision.ObjectGeometry.collides``, ``box_collides`` and, where the tree has
  them, ``first_collision`` / ``first_collisions`` (gripper boxes against the target and the
  obstacles, wherever they are asked; the clouds_speed.md of 249acd3 ran before they were
  counted, its obstacle checks fall in candidates and selection);
- selection: ``select_grasps`` (robustness samples included), less collision;
- other: the rest of ``plan_cloud`` (objects prepared, provenance, re-ranking).
The load average (1 min) is noted before and after every child.
"""

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('NUMBA_NUM_THREADS', '1')
if hasattr(os, 'sched_setaffinity'):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
# The tree timed: a child gets it in this variable (its quadgrasp_core is imported).
TREE = pathlib.Path(os.environ.get('QUADGRASP_BENCH_TREE', str(REPO_ROOT)))
sys.path.insert(0, str(TREE))
sys.path.insert(0, str(REPO_ROOT / 'bench'))

import bench_clouds  # noqa: E402, I100 (found through the path above)
import numpy as np  # noqa: E402
from quadgrasp_core import decomposition  # noqa: E402
from quadgrasp_core.clouds import planning, synthetic  # noqa: E402
from quadgrasp_core.clouds.points import PointCloud  # noqa: E402
from quadgrasp_core.geometry.collision import ObjectGeometry  # noqa: E402
from quadgrasp_core.grasping import planner  # noqa: E402
from quadgrasp_core.scene import SupportPlane  # noqa: E402

STAGES = ('segmentation', 'completion', 'decomposition', 'candidates', 'collision',
          'selection', 'other')
# Objects rendered alone for the cluster cases, and the camera distance (m) that gives them
# about 20k points (their clusters at 0.5 m: 16.4k, 9.7k).
CLUSTERS = (('ycb_master_chef_can', 0.45), ('mug_pybullet', 0.35))
SCENE_OBJECTS = 4


class StageClock:
    """Exclusive CPU seconds per stage of the functions it wraps (see the module docstring)."""

    def __init__(self):
        self.totals = dict.fromkeys(STAGES, 0.0)
        self.stack = []
        self.on = False

    def wrap(self, owner, name, stage):
        """Replace ``owner.name`` by a wrapper that charges its time to ``stage``."""
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            if not self.on:
                return original(*args, **kwargs)
            frame = [time.process_time(), 0.0]
            self.stack.append(frame)
            try:
                return original(*args, **kwargs)
            finally:
                self.stack.pop()
                spent = time.process_time() - frame[0]
                self.totals[stage] += spent - frame[1]
                if self.stack:
                    self.stack[-1][1] += spent

        setattr(owner, name, timed)


def cases(objects):
    """Return the cases: (name, cloud, plan_cloud keywords, description)."""
    out = []
    rng = np.random.default_rng(0)
    for index in range(24):  # the draws of bench_clouds.main
        chosen = bench_clouds.draw_objects(objects, rng)
        if len(chosen) == SCENE_OBJECTS:
            scene = synthetic.render_scene(chosen, seed=index)
            out.append((f'scene {index}', PointCloud.from_array(scene.points), {},
                        ', '.join(o.name for o in scene.objects)))
    by_name = {name: (name, vertices, faces) for name, vertices, faces in objects}
    for name, distance in CLUSTERS:
        if name not in by_name:
            continue
        scene = synthetic.render_scene([by_name[name]], seed=0, distance=distance,
                                       elevation=50.0)
        points, labels = scene.cloud()
        out.append((f'{name} cluster', PointCloud.from_array(points[labels == 1]),
                    {'support': SupportPlane.from_coefficients(scene.support_plane),
                     'one_object': True}, f'alone at {distance} m'))
    return out


def child(args):
    """Time every case on this tree; print one JSON line."""
    source = pathlib.Path(planning.__file__).resolve()
    if not source.is_relative_to(TREE.resolve()):
        raise SystemExit(f'would time {source}, not the tree {TREE}')
    clock = StageClock()
    clock.wrap(planning, 'segment_cloud', 'segmentation')
    clock.wrap(planning, 'complete', 'completion')
    clock.wrap(decomposition, 'decompose', 'decomposition')
    for owner in (planner, planning):  # the cloud planner may call the two stages itself
        for name, stage in (('evaluate_candidates', 'candidates'),
                            ('select_grasps', 'selection')):
            if hasattr(owner, name):
                clock.wrap(owner, name, stage)
    clock.wrap(ObjectGeometry, 'collides', 'collision')
    clock.wrap(ObjectGeometry, 'box_collides', 'collision')
    for name in ('first_collision', 'first_collisions'):  # the boxes culled in one call
        if hasattr(ObjectGeometry, name):
            clock.wrap(ObjectGeometry, name, 'collision')
    clock.wrap(planning, 'plan_cloud', 'other')
    hand = bench_clouds.gripper()
    rows = []
    load = [os.getloadavg()[0]]
    for name, cloud, keywords, description in cases(bench_clouds.pool(args.meshes, False)):
        plan = planning.plan_cloud(cloud, hand, **keywords)
        walls, cpus = [], []
        for _ in range(args.repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            plan = planning.plan_cloud(cloud, hand, **keywords)
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
        clock.totals = dict.fromkeys(STAGES, 0.0)
        clock.on = True
        planning.plan_cloud(cloud, hand, **keywords)
        clock.on = False
        rows.append({'case': name, 'description': description, 'points': len(cloud),
                     'objects': len(plan.segmented.objects),
                     'grasps': [len(p.grasps) for p in plan.plans],
                     'best': [round(p.grasps[0].quality, 6) if p.grasps else None
                              for p in plan.plans],
                     'wall': float(np.median(walls)), 'cpu': float(np.median(cpus)),
                     'stages': clock.totals})
    load.append(os.getloadavg()[0])
    source = str(pathlib.Path(planning.__file__).resolve())
    print(json.dumps({'tree': str(TREE), 'source': source, 'load': load, 'rows': rows}))


def run_tree(tree, args):
    """Run a child on ``tree``; return its JSON record."""
    env = dict(os.environ, QUADGRASP_BENCH_TREE=str(tree))
    done = subprocess.run(
        [sys.executable, __file__, '--child', '--repeats', str(args.repeats), '--meshes',
         args.meshes], env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def best_of(records):
    """Return per case the least wall and CPU over the rounds, with that round's stages."""
    out = {}
    for record in records:
        for row in record['rows']:
            kept = out.get(row['case'])
            if kept is None or row['cpu'] < kept['cpu']:
                out[row['case']] = dict(row, wall=min(row['wall'], kept['wall'])
                                        if kept else row['wall'])
            else:
                kept['wall'] = min(kept['wall'], row['wall'])
    return out


def report(mine, base, args):
    """Return the markdown of the speed tables."""
    loads = [f'{a:.2f}-{b:.2f}' for r in mine['records'] + (base or {}).get('records', [])
             for a, b in [r['load']]]
    lines = [
        '# Speed of the point-cloud planner (bench/bench_cloud_speed.py)', '',
        f'Machine: {platform.machine()}, {os.cpu_count()} cores (each child runs on one, one '
        f'thread), Python {platform.python_version()}; {args.rounds} rounds per tree, trees '
        f'in turn; per round the median of {args.repeats} calls after one warm call; a '
        "tree's figure is its best round. Load average (1 min) at the start and end of each "
        f'child: {", ".join(loads)}. Timed: `{mine["tree"]}`'
        + (f'; baseline `{base["tree"]}`' if base else '') + '.', '',
        '## Whole call, organised cloud (or cluster) to ranked grasps (seconds)', '',
        '| case | points | objects | grasps per object | wall | CPU |'
        + (' baseline wall | baseline CPU | CPU ratio |' if base else ''),
        '|---|---|---|---|---|---|' + ('---|---|---|' if base else '')]
    for name, row in mine['best'].items():
        line = (f'| {name} ({row["description"]}) | {row["points"]} | {row["objects"]} | '
                f'{row["grasps"]} | {row["wall"]:.3f} | {row["cpu"]:.3f} |')
        if base and name in base['best']:
            other = base['best'][name]
            line += (f' {other["wall"]:.3f} | {other["cpu"]:.3f} | '
                     f'{row["cpu"] / other["cpu"]:.2f} |')
        lines.append(line)
    for label, record in (('this tree', mine), ('baseline', base)):
        if not record:
            continue
        lines += ['', f'## CPU seconds per stage, {label} (one call with the stage clocks)', '',
                  '| case | ' + ' | '.join(STAGES) + ' | sum |',
                  '|---|' + '---|' * (len(STAGES) + 1)]
        for name, row in record['best'].items():
            values = [row['stages'][s] for s in STAGES]
            lines.append(f'| {name} | ' + ' | '.join(f'{v:.3f}' for v in values)
                         + f' | {sum(values):.3f} |')
    return '\n'.join(lines) + '\n'


def main(argv=None):
    """Run the benchmark (or, with ``--child``, time this tree); return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--baseline', help='another source tree to time in turn')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--meshes', default=str(bench_clouds.SHARED_MESHES))
    parser.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' /
                                             'clouds_speed.md'))
    args = parser.parse_args(argv)
    if args.child:
        child(args)
        return 0
    mine = {'tree': str(REPO_ROOT), 'records': []}
    base = {'tree': str(pathlib.Path(args.baseline).resolve()), 'records': []} \
        if args.baseline else None
    for round_ in range(args.rounds):
        for record in ([mine, base] if round_ % 2 == 0 else [base, mine]):
            if record is not None:
                record['records'].append(run_tree(record['tree'], args))
                print(f'round {round_}: {record["tree"]} done, load '
                      f'{record["records"][-1]["load"]}', flush=True)
    for record in (mine, base):
        if record is not None:
            record['best'] = best_of(record['records'])
    text = report(mine, base, args)
    pathlib.Path(args.out).write_text(text)
    pathlib.Path(args.out).with_suffix('.json').write_text(
        json.dumps({'mine': mine, 'baseline': base}, indent=1) + '\n')
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
