"""
Grasps from one depth view of a table: segmentation, grasps that hold, clutter, speed.

Usage from the repository root (writes ``bench/results/clouds.md`` and ``clouds.json``)::

    python bench/bench_clouds.py [--scenes 24] [--trials 9] [--meshes DIR] [--out FILE]

Each scene (seed = its number) lays 1 to 5 objects, drawn from the shared meshes
(``../shared/meshes``, ``meshes.json``; the built-in objects when that folder is absent or
with ``--builtin``), out on a table in their most probable resting poses and renders a 640 x
480 depth image (``clouds.synthetic.render_scene``: 0.5-1.0 m, 30-70 degrees elevation,
Kinect noise, dropouts). ``clouds.planning.plan_cloud`` plans every object from the organised
cloud with robotiq_2f85 at friction 0.5 and 10 N per finger. Then, against the ground truth:
- segmentation (``cloud_truth``): objects with >= 500 visible points found, split, merged;
- every returned grasp: does its gripper (at the grasp, with the closing sweep, and along the
  approach path) meet the true table or a neighbour's full mesh;
- the best grasp of every found object: MuJoCo lift-and-shake on the object's full mesh in its
  true pose (``simulation.simulate_grasps``, ``--trials`` trials, gravity down the table's
  normal), held when the success rate is >= 0.5;
- the reference: the same object planned from its full mesh in the same pose, with the true
  table and the neighbours' full meshes (``plan_grasps``), its best grasp simulated the same
  way: what a perfect view would give;
- speed: the stages of ``plan_cloud`` per scene, on one core (the benchmark pins itself to one
  CPU and sets one thread for OpenMP and numba before importing them).
"""

import argparse
import json
import os
import pathlib
import platform
import sys
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('NUMBA_NUM_THREADS', '1')
if hasattr(os, 'sched_setaffinity'):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
# The source tree benchmarked (bench_cloud_speed.py times another one through this variable).
sys.path.insert(0, os.environ.get('QUADGRASP_BENCH_TREE', str(REPO_ROOT)))
sys.path.insert(0, str(REPO_ROOT / 'bench'))

from bench_physics import code_state, minimal_width  # noqa: E402, I100 (through the path above)
import cloud_truth  # noqa: E402
import numpy as np  # noqa: E402
from quadgrasp_core.clouds import synthetic  # noqa: E402
from quadgrasp_core.clouds.planning import plan_cloud  # noqa: E402
from quadgrasp_core.clouds.points import PointCloud  # noqa: E402
from quadgrasp_core.errors import QuadgraspError  # noqa: E402
from quadgrasp_core.grasping.approach import path_collides, pose_meets, standoff_of  # noqa
from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.grasping.selection.weight import STANDARD_GRAVITY  # noqa: E402
from quadgrasp_core.gripper import load_gripper  # noqa: E402
from quadgrasp_core.mass import mass_properties  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.presentation.rendering import gripper_boxes  # noqa: E402
from quadgrasp_core.scene import Obstacle, Scene, SupportPlane  # noqa: E402

SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'
FRICTION = 0.5
GRIP_FORCE = 10.0
# Built-in objects of the pool without shared meshes (the test primitives left out).
BUILTINS = ('duck', 'bottle', 'elliptic_bottle', 'can', 'box', 'mug')


def gripper():
    """Return the benchmark's gripper: robotiq_2f85 at friction 0.5 and 10 N per finger."""
    return load_gripper('robotiq_2f85').with_overrides(friction_coefficient=FRICTION,
                                                       grip_force=GRIP_FORCE)


def pool(meshes, builtin):
    """Return the objects to draw from: (name, vertices (n, 3) m, faces)."""
    out = []
    listing = pathlib.Path(meshes) / 'meshes.json'
    if not builtin and listing.is_file():
        for entry in json.loads(listing.read_text()):
            vertices, faces = synthetic.load_mesh(pathlib.Path(meshes) / entry['file'])[1:]
            out.append((entry['name'], vertices, faces))
    if not out:
        out = [(name, *shapes.builtin_object(name)) for name in BUILTINS]
    return out


def fits(hand, vertices, faces):
    """
    Return whether the gripper can hold the object at all (``bench_physics``'s rule).

    Its least width and the pre-grasp clearance on both sides are within the stroke, and its
    weight at the default density is at most 2 mu times the grip force (two pads, no help from
    the geometry).
    """
    mass = mass_properties(vertices, faces).mass
    return bool(minimal_width(vertices) + 2.0 * hand.pregrasp_clearance <= hand.max_opening
                and mass * STANDARD_GRAVITY <= 2.0 * FRICTION * GRIP_FORCE)


def table_clearance(hand, grasp, plane):
    """Return the least signed distance (m) of the gripper's boxes at the grasp to a plane."""
    rotation = np.asarray(grasp.rotation)
    lowest = np.inf
    for box in np.concatenate([np.asarray(part).reshape(-1, 3)
                               for part in gripper_boxes(hand, grasp.opening_width)]):
        point = rotation @ box + grasp.position
        lowest = min(lowest, float(plane[:3] @ point + plane[3]))
    return lowest


def touches(hand, grasp, neighbours, plane):
    """Return what a returned grasp's gripper meets: 'table', 'neighbour' or ''."""
    if table_clearance(hand, grasp, plane) < 0.0:
        return 'table'
    standoff = standoff_of(hand, PlanParams())
    rotation = np.asarray(grasp.rotation)
    if pose_meets(neighbours, hand, grasp.position, rotation, grasp.opening_width, standoff):
        return 'neighbour'
    for geometry in neighbours:
        if path_collides(geometry.box_collides, hand, grasp.position, rotation,
                         grasp.opening_width):
            return 'neighbour'
    return ''


def world_frame(scene):
    """Return (rotation, translation) from the camera frame to the world (table z = 0)."""
    world_from_camera = np.linalg.inv(scene.camera_from_world)
    return world_from_camera[:3, :3], world_from_camera[:3, 3]


def held(simulate_grasps, vertices, faces, hand, grasp, rotation, translation, trials, seed):
    """Return the success rate of one grasp (camera frame) on a mesh in the world frame."""
    world_vertices = vertices @ rotation.T + translation
    position = rotation @ grasp.position + translation
    return float(simulate_grasps(
        world_vertices, faces, hand,
        [(position, rotation @ np.asarray(grasp.rotation), grasp.opening_width)],
        trials=trials, seed=seed, friction=FRICTION, grip_force=GRIP_FORCE)[0].success_rate)


def reference(scene, label, hand, trials, seed):
    """Plan one object from its full mesh in the scene; return (grasps, best success rate)."""
    from quadgrasp_core.simulation import simulate_grasps
    full = [GraspableObject.from_mesh(o.vertices, o.faces) for o in scene.objects]
    ordered = (full[label],) + tuple(g for i, g in enumerate(full) if i != label)
    result = plan_grasps(Scene(ordered, SupportPlane.from_coefficients(scene.support_plane)),
                         hand)
    if not result.grasps:
        return 0, None
    rotation, translation = world_frame(scene)
    truth = scene.objects[label]
    return len(result.grasps), held(simulate_grasps, truth.vertices, truth.faces, hand,
                                    result.grasps[0], rotation, translation, trials, seed)


def draw_objects(objects, rng):
    """Return the objects of the next scene: 1 to 5 of the pool, drawn with ``rng``."""
    count = int(rng.integers(1, 6))
    return [objects[i] for i in rng.choice(len(objects), size=count, replace=False)]


def run_scene(index, chosen, hand, trials):
    """Render, plan and judge scene ``index`` of the objects ``chosen``; return its record."""
    from quadgrasp_core.simulation import simulate_grasps
    scene = synthetic.render_scene(chosen, seed=index)
    cloud = PointCloud.from_array(scene.points)
    record = {'scene': index, 'objects': [o.name for o in scene.objects], 'plans': []}
    start, cpu = time.perf_counter(), time.process_time()
    try:
        planned = plan_cloud(cloud, hand)
    except QuadgraspError as error:
        record['error'] = str(error)
        return record
    record['seconds'] = time.perf_counter() - start
    record['cpu'] = time.process_time() - cpu
    record['timings'] = {k: float(v) for k, v in planned.timings.items()}
    points, _ = scene.cloud()
    segments = cloud_truth.segments_near_points(
        points, [item.points for item in planned.segmented.objects], radius=0.006)
    scores = cloud_truth.score_scene(scene, segments)
    record['segmentation'] = [{'name': s.name, 'visible': s.visible, 'found': s.found,
                               'split': s.split, 'merged': s.merged, 'segment': s.best}
                              for s in scores]
    truth_geometry = [Obstacle(o.vertices, o.faces).geometry for o in scene.objects]
    rotation, translation = world_frame(scene)
    plans = {plan.object.id: plan for plan in planned.plans}
    for label, score in enumerate(scores):
        if not score.found or score.best not in plans:
            continue
        plan = plans[score.best]
        truth = scene.objects[label]
        neighbours = [g for i, g in enumerate(truth_geometry) if i != label]
        contacts = [touches(hand, g, neighbours, scene.support_plane) for g in plan.grasps]
        entry = {'name': truth.name, 'object': score.best, 'grasps': len(plan.grasps),
                 'fits': fits(hand, truth.vertices, truth.faces),
                 'touching': [c for c in contacts if c], 'observed': plan.observed.tolist(),
                 'error': plan.error}
        if plan.grasps:
            rate = held(simulate_grasps, truth.vertices, truth.faces, hand, plan.grasps[0],
                        rotation, translation, trials, index)
            entry['success_rate'] = rate
            entry['held'] = bool(rate >= 0.5)
        entry['reference_grasps'], rate = reference(scene, label, hand, trials, index)
        entry['reference_held'] = None if rate is None else bool(rate >= 0.5)
        record['plans'].append(entry)
    return record


def time_clusters(objects, hand, repeats=3):
    """
    Time ``plan_cloud`` on single objects' clusters (one object rendered alone at 0.5 m).

    Returns rows (name, points in the cluster, median seconds over ``repeats`` after one warm
    call): the object's own pixels only, its table plane given (``one_object``), as a
    ``grasping_msgs`` point cluster is planned.
    """
    from quadgrasp_core.scene import SupportPlane
    rows = []
    for name, vertices, faces in objects:
        scene = synthetic.render_scene([(name, vertices, faces)], seed=0, distance=0.5,
                                       elevation=50.0)
        points, labels = scene.cloud()
        cluster = PointCloud.from_array(points[labels == 1])
        support = SupportPlane.from_coefficients(scene.support_plane)
        plan_cloud(cluster, hand, support=support, one_object=True)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            plan_cloud(cluster, hand, support=support, one_object=True)
            times.append(time.perf_counter() - start)
        rows.append((name, len(cluster), float(np.median(times))))
    return rows


def report(records, args):
    """Return the markdown of the results."""
    scores = [s for r in records for s in r.get('segmentation', [])]
    counted = [s for s in scores if s['visible'] >= 500]
    found = sum(s['found'] for s in counted)
    scenes_clean = sum(all(not (s['split'] or s['merged']) for s in r.get('segmentation', []))
                       for r in records)
    plans = [p for r in records for p in r['plans']]
    with_grasp = [p for p in plans if p['grasps']]
    held = sum(p.get('held', False) for p in with_grasp)
    reference_held = sum(bool(p.get('reference_held')) for p in plans)
    reference_with = sum(p.get('reference_grasps', 0) > 0 for p in plans)
    fitting = [p for p in plans if p['fits']]
    held_fitting = sum(p.get('held', False) for p in fitting)
    graspable = [p for p in plans if p.get('reference_held')]
    held_graspable = sum(p.get('held', False) for p in graspable)
    returned = sum(p['grasps'] for p in plans)
    touching = sum(len(p['touching']) for p in plans)
    timed = [r for r in records if 'seconds' in r]
    lines = [
        '# Grasps from one depth view (bench/bench_clouds.py)', '',
        f'Machine: {platform.machine()}, {os.cpu_count()} cores (the benchmark runs on one), '
        f'Python {platform.python_version()}; {len(records)} scenes (seeds 0-{len(records) - 1}),'
        f' {args.trials} trials per best grasp, friction {FRICTION}, {GRIP_FORCE:g} N per '
        f'finger, robotiq_2f85. Objects: {args.pool}.', '',
        f'Code: {args.code}.', '',
        '| measure | value | target |', '|---|---|---|',
        f'| objects with >= 500 visible points found | {found} / {len(counted)} '
        f'({found / max(len(counted), 1):.0%}) | >= 95 % |',
        f'| scenes with no object split or merged | {scenes_clean} / {len(records)} '
        f'({scenes_clean / max(len(records), 1):.0%}) | >= 95 % |',
        f'| found objects with a grasp | {len(with_grasp)} / {len(plans)} | |',
        f'| best grasp holds (MuJoCo), all found objects | {held} / {len(plans)} '
        f'({held / max(len(plans), 1):.0%}) | >= 90 % |',
        f'| best grasp holds, found objects the gripper can hold at all (least width + '
        f'clearances within the stroke, m g <= 2 mu F) | {held_fitting} / {len(fitting)} '
        f'({held_fitting / max(len(fitting), 1):.0%}) | |',
        f'| returned grasps touching the table or a neighbour | {touching} / {returned} | 0 |',
        f'| reference (full mesh, same pose): objects with a grasp | {reference_with} / '
        f'{len(plans)} | |',
        f'| reference: best grasp holds | {reference_held} / {len(plans)} | |',
        f'| from the cloud, of the objects whose full-mesh best grasp holds | {held_graspable} / '
        f'{len(graspable)} ({held_graspable / max(len(graspable), 1):.0%}) | |',
    ]
    if timed:
        seconds = np.array([r['seconds'] for r in timed])
        lines += ['', '## Time per scene, one core (seconds)', '',
                  '| stage | median | max |', '|---|---|---|']
        for key in ('segment', 'complete', 'prepare', 'plan', 'total'):
            values = np.array([r['timings'][key] for r in timed])
            lines.append(f'| {key} | {np.median(values):.3f} | {values.max():.3f} |')
        lines.append(f'| whole call | {np.median(seconds):.3f} | {seconds.max():.3f} |')
        cpu = np.array([r.get('cpu', np.nan) for r in timed])
        lines.append(f'| whole call, CPU seconds | {np.median(cpu):.3f} | {cpu.max():.3f} |')
        lines += ['', f'Load average (1 min) at the start and the end of the run: '
                  f'{args.load[0]:.2f}, {args.load[1]:.2f} (the stages above are wall seconds; '
                  'bench_cloud_speed.py times the 4-object scenes and 20k clusters per stage).']
    lines += ['', '## Per object', '',
              '| scene | object | fits | grasps | best holds | success | observed (best) | '
              'touching | full mesh: grasps | full mesh: best holds |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for record in records:
        if 'error' in record:
            lines.append(f'| {record["scene"]} | {", ".join(record["objects"])} | error: '
                         f'{record["error"]} | | | | |')
        for plan in record['plans']:
            observed = f'{plan["observed"][0]:.1f}' if plan['observed'] else ''
            lines.append(f'| {record["scene"]} | {plan["name"]} | {_yes(plan["fits"])} | '
                         f'{plan["grasps"]} | '
                         f'{"yes" if plan.get("held") else "no"} | '
                         f'{plan.get("success_rate", float("nan")):.2f} | {observed} | '
                         f'{len(plan["touching"])} | {plan.get("reference_grasps", "")} | '
                         f'{_yes(plan.get("reference_held"))} |')
    if args.clusters:
        lines += ['', '## One object cluster, one core (`plan_cloud(..., one_object=True)`, '
                  'rendered alone at 0.5 m, median of 3)', '',
                  '| object | cluster points | seconds |', '|---|---|---|']
        lines += [f'| {name} | {count} | {seconds:.3f} |' for name, count, seconds in
                  args.clusters]
    missed = [(r['scene'], s['name'], s['visible']) for r in records
              for s in r.get('segmentation', []) if not s['found'] and s['visible'] >= 500]
    if missed:
        lines += ['', 'Not found: ' + '; '.join(f'scene {a} {b} ({c} points)'
                                                for a, b, c in missed)]
    return '\n'.join(lines) + '\n'


def _yes(value):
    return '' if value is None else ('yes' if value else 'no')


def main(argv=None):
    """Run the benchmark; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenes', type=int, default=24)
    parser.add_argument('--trials', type=int, default=9)
    parser.add_argument('--meshes', default=str(SHARED_MESHES))
    parser.add_argument('--builtin', action='store_true', help='built-in objects only')
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' / 'clouds.md'))
    parser.add_argument('--only', type=int, nargs='+', metavar='INDEX',
                        help='run only these scenes (same objects as in the whole run); '
                             'prints them and writes no table')
    args = parser.parse_args(argv)
    args.code = code_state()
    objects = pool(args.meshes, args.builtin)
    args.pool = ', '.join(name for name, _, _ in objects)
    hand = gripper()
    rng = np.random.default_rng(0)
    records = []
    args.load = [os.getloadavg()[0]]
    for index in range(args.scenes):
        chosen = draw_objects(objects, rng)
        if args.only and index not in args.only:
            continue
        record = run_scene(index, chosen, hand, args.trials)
        records.append(record)
        held = [p.get('held') for p in record['plans']]
        print(f'scene {index}: {", ".join(record["objects"])}: '
              f'{record.get("seconds", float("nan")):.2f} s, held {held}'
              + (f' error {record["error"]}' if 'error' in record else ''), flush=True)
    if args.only:
        print(json.dumps(records, indent=1))
        return 0
    args.clusters = time_clusters(objects, hand)
    args.load.append(os.getloadavg()[0])
    text = report(records, args)
    pathlib.Path(args.out).write_text(text)
    pathlib.Path(args.out).with_suffix('.json').write_text(json.dumps(records, indent=1) + '\n')
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
