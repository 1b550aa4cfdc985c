"""
Benchmark the MuJoCo physics check (prints a table; never run by the tests).

Usage from the repository root::

    python bench/bench_simulation.py                      # built-in cases
    python bench/bench_simulation.py --plan PLAN.json     # every mesh/grasp of a plan
    python bench/bench_simulation.py --trials 5 --markdown

Built-in cases: a 40 mm cube (procedural, convex hull, 0.2 kg, grasped from above) and, when
``../shared/meshes`` is present, the planner's rank-1 grasp of the 16k-face YCB screwdriver
scan (CoACD pieces). A plan (``quadgrasp plan --json``) runs each result's grasps on its mesh
(the ``source`` path, loaded with trimesh and its ``scale``). Per case: faces, convex pieces,
decomposition time cold (no cache) and warm (cached), model build time, and per trial the
mean wall time, simulated time and the outcomes. ``run_cases`` is the reusable part (the
planner benchmark calls it with its own cases).
"""

import argparse
import collections
import dataclasses
import json
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from quadgrasp_core.gripper import gripper_from_dict, load_gripper  # noqa: E402
from quadgrasp_core.simulation import convex, GraspSimulator, Protocol  # noqa: E402
import trimesh  # noqa: E402,I100

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO_ROOT.parent / 'shared' / 'meshes'
TOP_DOWN = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
SCREWDRIVER_RANK1 = (
    (0.02060496, 0.03122307, 0.01728092),
    np.array([[-0.45372458, 0.01284969, -0.89104932],
              [0.88871422, 0.08028144, -0.45137781],
              [0.06573466, -0.99668941, -0.04784537]]),
    0.03362)


@dataclasses.dataclass
class Case:
    """One mesh with its grasps (arrays in metres, the mesh frame)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    gripper: object
    grasps: list
    mass: float = None
    protocol: Protocol = None


def builtin_cases():
    """Return the built-in cases (the cube; the screwdriver scan when present)."""
    gripper = load_gripper('robotiq_2f85')
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    cases = [Case('cube_40mm', cube.vertices, cube.faces, gripper,
                  [((0.0, 0.0, 0.0), TOP_DOWN, 0.04)], mass=0.2)]
    path = SHARED_MESHES / 'ycb_phillips_screwdriver.obj'
    if path.is_file():
        mesh = trimesh.load(path, force='mesh')
        cases.append(Case('ycb_phillips_screwdriver', mesh.vertices, mesh.faces, gripper,
                          [SCREWDRIVER_RANK1], protocol=Protocol(clearance=0.003)))
    return cases


def _quaternion_matrix(q):
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def plan_cases(path, clearance=None):
    """Return the cases of a ``quadgrasp plan --json`` document."""
    document = json.loads(pathlib.Path(path).read_text())
    gripper = gripper_from_dict(dict(document['gripper']))
    protocol = Protocol() if clearance is None else Protocol(clearance=clearance)
    cases = []
    for entry in document['results']:
        source = str(entry['mesh']['source'])
        if source.startswith('builtin:'):
            print(f'skipping {source}: built-in objects need the CLI mesh loader',
                  file=sys.stderr)
            continue
        mesh = trimesh.load(source, force='mesh')
        scale = float(entry['mesh'].get('scale', 1.0))
        grasps = [(g['position'], _quaternion_matrix(g['quaternion_xyzw']), g['opening_width'])
                  for g in entry['grasps']]
        if grasps:
            cases.append(Case(entry['mesh']['name'], mesh.vertices * scale, mesh.faces,
                              gripper, grasps, protocol=protocol))
    return cases


def run_cases(cases, trials=1, grip_force=10.0):
    """Run every case; return one row (dict) per case with timings and outcomes."""
    rows = []
    for case in cases:
        with tempfile.TemporaryDirectory() as cache:
            started = time.perf_counter()
            pieces = convex.convex_pieces(case.vertices, case.faces, cache_dir=cache)
            cold = time.perf_counter() - started
            started = time.perf_counter()
            convex.convex_pieces(case.vertices, case.faces, cache_dir=cache)
            warm = time.perf_counter() - started
            started = time.perf_counter()
            simulator = GraspSimulator(case.vertices, case.faces, case.gripper, mass=case.mass,
                                       protocol=case.protocol, cache_dir=cache, visual=False)
            build = time.perf_counter() - started
        wall, simulated = [], []
        reasons = collections.Counter()
        for position, rotation, width in case.grasps:
            result = simulator.simulate(position, rotation, width, trials=trials,
                                        grip_force=grip_force)
            for trial in result.trials:
                wall.append(trial.wall_time)
                simulated.append(trial.sim_time)
                reasons[trial.reason] += 1
        rows.append({'case': case.name, 'faces': len(case.faces),
                     'pieces': len(pieces.vertices), 'method': pieces.method,
                     'decompose_cold': cold, 'decompose_warm': warm, 'build': build,
                     'trials': len(wall), 'trial_wall': float(np.mean(wall)),
                     'trial_wall_max': float(np.max(wall)),
                     'trial_sim': float(np.mean(simulated)),
                     'reasons': dict(sorted(reasons.items()))})
    return rows


def format_table(rows, markdown=False):
    """Return the rows as a plain or markdown table."""
    header = ['case', 'faces', 'pieces', 'decompose cold s', 'cached s', 'build s', 'trials',
              'wall s/trial', 'max s', 'sim s/trial', 'outcomes']
    lines = []
    for row in rows:
        outcomes = ', '.join(f'{k} {v}' for k, v in row['reasons'].items())
        lines.append([row['case'], str(row['faces']), f'{row["pieces"]} ({row["method"]})',
                      f'{row["decompose_cold"]:.2f}', f'{row["decompose_warm"]:.3f}',
                      f'{row["build"]:.2f}', str(row['trials']), f'{row["trial_wall"]:.3f}',
                      f'{row["trial_wall_max"]:.3f}', f'{row["trial_sim"]:.2f}', outcomes])
    if markdown:
        out = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
        out += ['| ' + ' | '.join(line) + ' |' for line in lines]
        return '\n'.join(out) + '\n'
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    out = ['  '.join(h.ljust(w) for h, w in zip(header, widths))]
    out += ['  '.join(c.ljust(w) for c, w in zip(line, widths)) for line in lines]
    return '\n'.join(out) + '\n'


def main(argv=None):
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--plan', help='a quadgrasp plan --json document')
    parser.add_argument('--trials', type=int, default=3, help='trials per grasp (default 3)')
    parser.add_argument('--force', type=float, default=10.0, help='grip force, N')
    parser.add_argument('--clearance', type=float, default=None, help='clearance, m')
    parser.add_argument('--markdown', action='store_true', help='print a markdown table')
    args = parser.parse_args(argv)
    cases = plan_cases(args.plan, args.clearance) if args.plan else builtin_cases()
    rows = run_cases(cases, trials=args.trials, grip_force=args.force)
    print(f'Machine: {platform.machine()}, {__import__("os").cpu_count()} cores, Python '
          f'{platform.python_version()}; one thread; {args.trials} trials per grasp, '
          f'{args.force:g} N.')
    sys.stdout.write(format_table(rows, markdown=args.markdown))
    return 0


if __name__ == '__main__':
    sys.exit(main())
