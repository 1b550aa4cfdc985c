"""
Why do returned grasps fail in the physics check? The planner's contact numbers per grasp.

Usage from the repository root (writes ``bench/results/failures.md``)::

    python bench/bench_failures.py [--objects mug,torus] [--trials 3] [--grasps 5] [--out FILE]

Plans as ``bench_physics.py`` does (robotiq_2f85, friction 0.5, grip_force 10 N, the object
on a table through ``scene.lowest_support_plane``), simulates the top ``--grasps`` grasps
``--trials`` times each and lists, per grasp: patch areas, patch shapes, e_n per pad, the
minimum grip force and the weight margin, the same force with the simulator's torsional
length on both pads (``simulator.DEFAULT_TORSIONAL_LENGTH``: the planner's statics with the
simulated pads' torsion), the lever of the weight about the closing axis (distance of the
centre of mass from the line through both pressure centroids) and along it, and the
simulated outcome.
"""

import argparse
import json
import pathlib
import subprocess
import sys

import bench_physics
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.grasping.selection import weight  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.scene import lowest_support_plane, Scene  # noqa: E402
from quadgrasp_core.simulation import simulate_grasps  # noqa: E402
from quadgrasp_core.simulation.simulator import DEFAULT_TORSIONAL_LENGTH  # noqa: E402

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
FAILING = ('ycb_scissors', 'chen_glue_bottle', 'torus', 'mug', 'box')
HELD = ('bottle', 'can', 'capsule', 'elliptic_cylinder', 'lemon_robosuite', 'can_robosuite')


def sources():
    """Return {name: source} of the benchmark objects (``bench_physics.objects``)."""
    return dict(bench_physics.objects())


def levers(grasp, com):
    """Return (about, along) metres: the centre of mass off the contact line and along it."""
    points = np.array([c.centroid for c in grasp.contacts])
    axis = points[1] - points[0]
    axis /= np.linalg.norm(axis)
    offset = com - 0.5 * (points[0] + points[1])
    along = float(offset @ axis)
    return float(np.linalg.norm(offset - along * axis)), along


def run(name, source, trials, count, planner_e_n=False):
    """
    Plan and simulate one object; return its rows (JSON-able).

    ``planner_e_n``: simulate each grasp with the mean e_n of its two patches as the pads'
    torsional length (as ``quadgrasp simulate`` does) instead of the simulator's default.
    """
    vertices, faces = bench_physics.load(name, source)
    hand = bench_physics.gripper()
    graspable = GraspableObject.from_mesh(vertices, faces, name=name)
    params = PlanParams(max_grasps=count)
    scene = Scene.of(graspable, lowest_support_plane(vertices))
    plan = plan_grasps(scene, hand, params)
    grasps = list(plan.grasps[:count])
    rows = []
    if not grasps:
        return {'name': name, 'mass': float(plan.mass), 'rows': rows,
                'counts': {k: v for k, v in plan.counts.items() if v}}
    context = weight.weight_context(graspable, params, scene.support)
    points, normals, e_n, tangents = weight.contact_arrays(grasps, params.e_n_model)
    sim_force = weight.contact_grip_forces(points, normals,
                                           np.full_like(e_n, DEFAULT_TORSIONAL_LENGTH),
                                           tangents, context, hand, params)
    point_force = weight.contact_grip_forces(points, normals, np.zeros_like(e_n), tangents,
                                             context, hand, params)
    simulated = grasps
    if planner_e_n:
        simulated = [(g.position, g.rotation, g.opening_width, float(np.mean(e_n[k])))
                     for k, g in enumerate(grasps)]
    results = simulate_grasps(vertices, faces, hand, simulated, mass=plan.mass,
                              center_of_mass=plan.center_of_mass, trials=trials, seed=0,
                              friction=bench_physics.FRICTION,
                              grip_force=bench_physics.GRIP_FORCE)
    for k, (grasp, result) in enumerate(zip(grasps, results)):
        about, along = levers(grasp, np.asarray(plan.center_of_mass))
        rows.append({
            'rank': k + 1, 'surface': int(grasp.surface_id),
            'type': grasp.surface_type.name.lower(),
            'opening_mm': 1e3 * float(grasp.opening_width),
            'area_mm2': [1e6 * float(c.area) for c in grasp.contacts],
            'shape': [c.shape for c in grasp.contacts],
            'e_n_mm': [1e3 * float(v) for v in e_n[k]],
            'min_force': float(grasp.min_grip_force), 'margin': float(grasp.weight_margin),
            'force_sim_e_n': float(sim_force[k]), 'force_point': float(point_force[k]),
            'lever_about_mm': 1e3 * about, 'lever_along_mm': 1e3 * along,
            'success': float(result.success_rate),
            'reasons': [t.reason for t in result.trials if not t.success]})
    return {'name': name, 'mass': float(plan.mass), 'rows': rows,
            'counts': {k: v for k, v in plan.counts.items() if v}}


def markdown(out, args):
    """Return the table as markdown."""
    head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO_ROOT,
                          capture_output=True, text=True).stdout.strip()
    lines = ["# Failed returned grasps and the planner's contact numbers "
             '(bench/bench_failures.py)', '',
             f'Code: working tree on top of {head}. robotiq_2f85, friction '
             f'{bench_physics.FRICTION}, {bench_physics.GRIP_FORCE:g} N per finger, on a table; '
             f'top {args.grasps} grasps, {args.trials} trials each (trial 0 without noise). '
             "F: the planner's minimum grip force; F(sim e_n): the same statics with e_n = "
             f"{DEFAULT_TORSIONAL_LENGTH * 1e3:g} mm on both pads (the simulated pads' "
             'torsional length); F(point): e_n = 0. Lever about: distance of the centre of '
             'mass from the line through the pressure centroids; along: its offset along it.',
             '']
    held = total = 0
    for o in out:
        lines.append(f'## {o["name"]} ({o["mass"]:.3f} kg)')
        lines.append('')
        if not o['rows']:
            lines += [f'no grasp: {o["counts"]}', '']
            continue
        lines += ['| rank | surface | opening mm | areas mm^2 | shapes | e_n mm | F N | margin '
                  '| F(sim e_n) N | F(point) N | lever about / along mm | success | failures |',
                  '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
        for r in o['rows']:
            total += 1
            held += r['success'] >= 0.5
            reasons = ', '.join(sorted(set(r['reasons']))) or '-'
            lines.append(
                f'| {r["rank"]} | {r["surface"]} {r["type"]} | {r["opening_mm"]:.1f} | '
                f'{r["area_mm2"][0]:.0f} / {r["area_mm2"][1]:.0f} | '
                f'{r["shape"][0]} / {r["shape"][1]} | '
                f'{r["e_n_mm"][0]:.2f} / {r["e_n_mm"][1]:.2f} | {r["min_force"]:.2f} | '
                f'{r["margin"]:.2f} | {r["force_sim_e_n"]:.2f} | {r["force_point"]:.2f} | '
                f'{r["lever_about_mm"]:.1f} / {r["lever_along_mm"]:.1f} | '
                f'{r["success"]:.2f} | {reasons} |')
        lines.append('')
    lines.insert(4, f'Held (success >= 0.5): {held} / {total} returned grasps.')
    lines.insert(5, '')
    return '\n'.join(lines)


def main(argv=None):
    """Run and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--objects', default=','.join(FAILING + HELD))
    parser.add_argument('--trials', type=int, default=3)
    parser.add_argument('--grasps', type=int, default=5)
    parser.add_argument('--planner-e-n', action='store_true',
                        help="simulate with the mean of each grasp's patch e_n")
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' / 'failures.md'))
    args = parser.parse_args(argv)
    known = sources()
    out = []
    for name in args.objects.split(','):
        out.append(run(name, known[name], args.trials, args.grasps, args.planner_e_n))
        print(name, [(r['rank'], round(r['success'], 2), round(r['min_force'], 2))
                     for r in out[-1]['rows']], flush=True)
    text = markdown(out, args)
    pathlib.Path(args.out).write_text(text)
    pathlib.Path(args.out).with_suffix('.json').write_text(json.dumps(out, indent=1))
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
