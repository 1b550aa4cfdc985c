"""
Objects in their resting poses and vessels by their rims: which stage rejects the candidates.

Usage from the repository root (writes ``bench/results/resting.md``)::

    python bench/bench_resting.py [--trials 3] [--out FILE]
    python bench/bench_resting.py --forces 1,1.8,3,5,8   # writes bench/results/rim_forces.md

Placements: the built-in objects upright (as built) and lying (turned a quarter about x, the
bottles and the can on their sides), and every shared mesh (``../shared/meshes``) in its most
probable resting pose (``clouds.resting.resting_pose``) and as scanned, each on a table
(``scene.lowest_support_plane``, gravity against it), robotiq_2f85 at friction 0.5 and 10 N.
Per placement: the rejection counts, the feasible candidates by posture family (candidate
index ranges of docs/postures.md), and the MuJoCo lift-and-shake of the best grasp and of the
best three rim grasps (``--trials`` trials each, friction 0.5, 10 N); the rim grasps also with
the object split into finer convex pieces (``FINE_PIECES``: MuJoCo collides convex pieces, and
the default decomposition fills part of a mug's cavity next to the wall). ``--forces``: the
rim grasps of the two mugs simulated at those grip forces (finer pieces, 2 trials), beside the
forces the pad-tilt and the point-contact models ask.
"""

import argparse
import collections
import json
import pathlib
import sys

from bench_physics import code_state, minimal_width, provenance
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.clouds.resting import resting_pose  # noqa: E402
from quadgrasp_core.grasping.candidates.rims import is_rim_index  # noqa: E402
from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.grasping.selection import weight  # noqa: E402
from quadgrasp_core.gripper import load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.scene import lowest_support_plane, Scene  # noqa: E402

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'
FRICTION, GRIP_FORCE = 0.5, 10.0
BUILTIN = ('bottle', 'elliptic_bottle', 'can', 'box', 'mug', 'duck')
# Posture families by candidate index (docs/postures.md).
FAMILIES = ((0, 'quadric/frame'), (24, 'patch'), (40, 'support'), (64, 'surface'),
            (200, 'rim'), (300, 'table'))
# CoACD settings of the second simulation of rim grasps (the default: 0.08, 16 pieces).
FINE_PIECES = {'threshold': 0.03, 'max_convex_hull': 32}
QUARTER_X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def family(index):
    """Return the posture family of a candidate index."""
    return [name for start, name in FAMILIES if index >= start][-1]


def placements():
    """Return (name, pose, vertices, faces) of every placement."""
    out = []
    for name in BUILTIN:
        vertices, faces = shapes.builtin_object(name)
        out.append((name, 'upright', vertices, faces))
        if name != 'mug':
            out.append((name, 'lying', vertices @ QUARTER_X.T, faces))
    listing = SHARED_MESHES / 'meshes.json'
    if listing.is_file():
        import trimesh
        for entry in json.loads(listing.read_text()):
            mesh = trimesh.load(str(SHARED_MESHES / entry['file']), force='mesh')
            vertices = np.asarray(mesh.vertices, dtype=np.float64)
            faces = np.asarray(mesh.faces, dtype=np.int64)
            out.append((entry['name'], 'as scanned', vertices, faces))
            transform = resting_pose(vertices, faces)
            out.append((entry['name'], 'resting', vertices @ transform[:3, :3].T
                        + transform[:3, 3], faces))
    return out


def level_width(vertices, normal, steps=720):
    """
    Return the least width of the object's convex hull across directions level with the plane.

    ``vertices`` : (n, 3) float64, metres; ``normal`` : (3,) unit support normal. Directions
    every 0.25 degrees (the width of a 0.2 m footprint is then within 0.01 mm of its minimum).
    """
    from scipy.spatial import ConvexHull
    points = vertices[ConvexHull(vertices).vertices]
    normal = np.asarray(normal, dtype=np.float64)
    u = np.cross(normal, np.eye(3)[int(np.argmin(np.abs(normal)))])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    angles = np.arange(steps) * (np.pi / steps)
    directions = np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v
    projections = points @ directions.T
    return float((projections.max(axis=0) - projections.min(axis=0)).min())


def auto_best(graspable, plane, hand, vertices, faces, trials):
    """Plan with the grip force chosen per grasp; simulate the best at its force (a dict)."""
    from quadgrasp_core.simulation import simulate_grasps
    plan = plan_grasps(Scene.of(graspable, plane), hand,
                       PlanParams(max_grasps=20, auto_grip_force=True))
    out = {'grasps': len(plan.grasps)}
    if plan.grasps:
        best = plan.grasps[0]
        force = float(best.recommended_grip_force)
        if not np.isfinite(force):
            force = max(GRIP_FORCE, float(best.min_grip_force))
        result = simulate_grasps(vertices, faces, hand, [best], mass=plan.mass,
                                 center_of_mass=plan.center_of_mass, trials=trials, seed=0,
                                 friction=FRICTION, grip_force=force)[0]
        out.update(family=family(best.candidate_index), force=force,
                   reasons=[t.reason for t in result.trials])
    return out


def run(name, pose, vertices, faces, trials):
    """Plan one placement and simulate its best and rim grasps; return a dict."""
    from quadgrasp_core.simulation import CoacdParams, simulate_grasps
    from quadgrasp_core.simulation.simulator import GraspSimulator, unpack_grasp
    hand = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=FRICTION,
                                                       grip_force=GRIP_FORCE)
    graspable = GraspableObject.from_mesh(vertices, faces, name=name)
    plane = lowest_support_plane(vertices)
    plan = plan_grasps(Scene.of(graspable, plane), hand, PlanParams(max_grasps=20))
    feasible = collections.Counter(family(i) for (_, i), v in plan.verdicts.items()
                                   if v == 'feasible')
    rejected = collections.Counter(v for (_, i), v in plan.verdicts.items()
                                   if is_rim_index(i) and v != 'feasible')
    chosen = plan.grasps[:1] + [g for g in plan.grasps[1:] if is_rim_index(g.candidate_index)]
    chosen = chosen[:4]
    sims = []
    if chosen:
        results = simulate_grasps(vertices, faces, hand, chosen, mass=plan.mass,
                                  center_of_mass=plan.center_of_mass, trials=trials, seed=0,
                                  friction=FRICTION, grip_force=GRIP_FORCE)
        for grasp, result in zip(chosen, results):
            sims.append({'family': family(grasp.candidate_index),
                         'min_grip_force': float(grasp.min_grip_force),
                         'success_rate': float(result.success_rate),
                         'reasons': [t.reason for t in result.trials]})
    rim = [g for g in chosen if is_rim_index(g.candidate_index)]
    if rim:
        simulator = GraspSimulator(vertices, faces, hand, plan.mass,
                                   center_of_mass=plan.center_of_mass,
                                   coacd_params=CoacdParams(**FINE_PIECES), visual=False)
        for index, grasp in enumerate(rim):
            position, rotation, width, _ = unpack_grasp(grasp)
            seed = int(np.random.SeedSequence([0, index]).generate_state(1)[0])
            result = simulator.simulate(position, rotation, width, trials, seed, FRICTION,
                                        GRIP_FORCE)
            sims.append({'family': 'rim, fine pieces',
                         'min_grip_force': float(grasp.min_grip_force),
                         'success_rate': float(result.success_rate),
                         'reasons': [t.reason for t in result.trials]})
    return {'name': name, 'pose': pose, 'extent': (vertices.max(0) - vertices.min(0)).tolist(),
            'least': minimal_width(vertices), 'level': level_width(vertices, plane.normal),
            'auto': auto_best(graspable, plane, hand, vertices, faces, trials)
            if not plan.grasps else None,
            'mass': float(plan.mass), 'grasps': len(plan.grasps),
            'counts': {k: v for k, v in plan.counts.items() if v},
            'feasible': dict(feasible), 'rim_rejected': dict(rejected), 'sims': sims}


def rim_forces(name, vertices, faces, forces, trials=2):
    """Return markdown rows: each rim grasp's model forces and its trials at ``forces``."""
    from quadgrasp_core.simulation import CoacdParams
    from quadgrasp_core.simulation.simulator import GraspSimulator, unpack_grasp
    hand = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=FRICTION,
                                                       grip_force=GRIP_FORCE)
    graspable = GraspableObject.from_mesh(vertices, faces, name=name)
    scene = Scene.of(graspable, lowest_support_plane(vertices))
    params = PlanParams(max_grasps=20)
    plan = plan_grasps(scene, hand, params)
    rims = [g for g in plan.grasps if is_rim_index(g.candidate_index)][:4]
    context = weight.weight_context(graspable, params, scene.support)
    points = weight.contact_grip_forces(*weight.contact_arrays(rims, params.e_n_model),
                                        context, hand, params)
    simulator = GraspSimulator(vertices, faces, hand, plan.mass,
                               center_of_mass=plan.center_of_mass,
                               coacd_params=CoacdParams(**FINE_PIECES), visual=False)
    rows = []
    for index, (grasp, point) in enumerate(zip(rims, points)):
        position, rotation, width, _ = unpack_grasp(grasp)
        seed = int(np.random.SeedSequence([0, index]).generate_state(1)[0])
        cells = []
        for force in forces:
            result = simulator.simulate(position, rotation, width, trials, seed, FRICTION, force)
            cells.append(', '.join(t.reason for t in result.trials))
        rows.append(f'| {name} | {grasp.candidate_index} | {grasp.min_grip_force:.2f} | '
                    f'{point:.2f} | ' + ' | '.join(cells) + ' |')
    return rows


def fits(row, hand):
    """Return whether a width (m) plus the pre-grasp room is within the stroke."""
    return row + 2.0 * hand.pregrasp_clearance <= hand.max_opening


def best_held(row):
    """Return whether the placement's best grasp (at 10 N, else auto) held (>= 2 of 3)."""
    if row['grasps']:
        reasons = row['sims'][0]['reasons']
    elif row['auto'] and row['auto']['grasps']:
        reasons = row['auto']['reasons']
    else:
        return False
    return 2 * reasons.count('success') >= len(reasons)


def summary(rows):
    """Return the markdown lines of the target: lying and resting placements that fit."""
    hand = load_gripper('robotiq_2f85')
    lines = []
    for label, key in (('least width', 'least'), ('least level width', 'level')):
        chosen = [r for r in rows if r['pose'] in ('lying', 'resting') and fits(r[key], hand)]
        fixed = [r for r in chosen if r['grasps']]
        auto = [r for r in chosen if r['grasps'] or (r['auto'] and r['auto']['grasps'])]
        held = [r for r in auto if best_held(r)]
        lines.append(
            f'- {label} + 2 x {1000 * hand.pregrasp_clearance:g} mm within the '
            f'{1000 * hand.max_opening:g} mm stroke: {len(chosen)} lying/resting placements; '
            f'{len(fixed)} get grasps at {GRIP_FORCE:g} N, {len(auto)} with the grip force per '
            f'grasp where {GRIP_FORCE:g} N gives none ({100 * len(auto) / max(1, len(chosen)):.0f}'
            f' %); best held: {len(held)} ({100 * len(held) / max(1, len(chosen)):.0f} %). '
            'Missing: ' + (', '.join(f"{r['name']} {r['pose']}" for r in chosen
                                     if r not in held) or 'none') + '.')
    return lines


def table(rows):
    """Return the markdown lines of the results."""
    lines = ['| object | pose | extent mm | least / level width mm | g | grasps | '
             'feasible by family | rim rejected | simulated (family: held trials, N needed) | '
             'auto grip force: grasps, best (family, N: held trials) |', '|' + '---|' * 10]
    for r in rows:
        ext = ' x '.join(f'{1000 * e:.0f}' for e in r['extent'])
        fam = ', '.join(f'{k} {v}' for k, v in sorted(r['feasible'].items())) or '-'
        rim = ', '.join(f'{k[9:]} {v}' for k, v in sorted(r['rim_rejected'].items())) or '-'
        sims = '; '.join(f"{s['family']}: {s['reasons'].count('success')}/{len(s['reasons'])}"
                         f" ({s['min_grip_force']:.1f})" for s in r['sims']) or '-'
        auto = '-'
        if r['auto'] is not None:
            a = r['auto']
            auto = f"{a['grasps']}" + (
                f", {a['family']}, {a['force']:.1f}: {a['reasons'].count('success')}/"
                f"{len(a['reasons'])}" if a['grasps'] else '')
        lines.append(f"| {r['name']} | {r['pose']} | {ext} | {1000 * r['least']:.0f} / "
                     f"{1000 * r['level']:.0f} | {1000 * r['mass']:.0f} | "
                     f"{r['grasps']} | {fam} | {rim} | {sims} | {auto} |")
    return lines


def main():
    """Run every placement and write the markdown report."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--trials', type=int, default=3)
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' / 'resting.md'))
    parser.add_argument('--forces', default='',
                        help='comma-separated grip forces, N: only the rim-force sweep')
    args = parser.parse_args()
    code = code_state()
    if args.forces:
        forces = [float(f) for f in args.forces.split(',')]
        lines = ['# Rim grasps at lower grip forces (bench/bench_resting.py --forces)', '',
                 f'robotiq_2f85, friction {FRICTION}; MuJoCo lift-and-shake, 2 trials per '
                 f'grasp and force (seed 0), convex pieces {FINE_PIECES}. Model forces: the '
                 'pad-tilt model (the planner) and the point-contact model, N.', '',
                 '| object | candidate | pad tilt N | point contacts N | '
                 + ' | '.join(f'{f:g} N' for f in forces) + ' |',
                 '|' + '---|' * (4 + len(forces))]
        for name, pose, vertices, faces in placements():
            if name in ('mug', 'mug_pybullet') and pose != 'resting':
                lines.extend(rim_forces(name, vertices, faces, forces))
                print(lines[-1], flush=True)
        out = REPO_ROOT / 'bench' / 'results' / 'rim_forces.md'
        out.write_text('\n'.join(lines) + '\n')
        return
    rows = []
    for name, pose, vertices, faces in placements():
        rows.append(run(name, pose, vertices, faces, args.trials))
        print(table(rows[-1:])[-1], flush=True)
    lines = []
    for name in ('rim', 'rim, fine pieces'):
        held = [s for r in rows for s in r['sims'] if s['family'] == name]
        trials = [t for s in held for t in s['reasons']]
        lines.append(f'- {name}: {len(held)} grasps simulated, '
                     f"{sum(s['success_rate'] >= 0.5 for s in held)} held (success rate >= 0.5); "
                     f"{trials.count('success')} of {len(trials)} trials; failures: "
                     f"{dict(collections.Counter(t for t in trials if t != 'success'))}.")
    text = ['# Resting poses and rim grasps (bench/bench_resting.py)', '',
            f'robotiq_2f85, friction {FRICTION}, {GRIP_FORCE:g} N; MuJoCo lift-and-shake, '
            f'{args.trials} trials per simulated grasp (seed 0).', provenance(code), '',
            'Resting placements:'] + summary(rows) + ['', 'Rim grasps:'] + lines + [''] + table(
                rows)
    pathlib.Path(args.out).write_text('\n'.join(text) + '\n')


if __name__ == '__main__':
    main()
