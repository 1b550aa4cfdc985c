"""
Evaluate the planner on every real mesh of ../shared/meshes with the default gripper.

Writes ``bench/results/real_meshes.md`` (a Markdown table in the spirit of Fig. 10 of the
paper) and prints it: object, faces, surfaces by type, candidates, rejections, feasible grasps,
best epsilon, the best grasp's contact areas, and wall time per stage. Runs single-threaded
(the BLAS thread variables are set before numpy is imported) so the times are one-core times.
Times are also given as ratios to a fixed numpy reference workload run in the same process,
so runs on different machines compare.

Usage::

    python bench/evaluate_real_meshes.py [--meshes DIR] [--gripper NAME] [--out FILE]
        [--repeat N] [--only NAME ...] [--support-plane lowest|A,B,C,D]

Every mesh is planned twice: with the default ``PlanParams`` (no support plane), whose
columns are the main table, and with the support plane (default ``lowest``: the horizontal
plane through the mesh's lowest vertex, normal +z), whose rejections and grasps are the
``table`` columns.
"""

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import time

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMBA_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import numpy as np  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quadgrasp_core.decomposition.surfaces import SurfaceType  # noqa: E402
from quadgrasp_core.errors import QuadgraspError  # noqa: E402
from quadgrasp_core.grasping import support  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.grasping.results import PlanParams  # noqa: E402
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
import trimesh  # noqa: E402

_SHORT = {SurfaceType.PLANE: 'P', SurfaceType.ELLIPSOID: 'E',
          SurfaceType.ELLIPTIC_CYLINDER: 'C'}


def reference_seconds(repeat=5):
    """Return the best time of a fixed numpy workload (sort 1e6 doubles + 300^3 matmul)."""
    rng = np.random.default_rng(0)
    data = rng.random(1_000_000)
    a = rng.random((300, 300))
    best = float('inf')
    for _ in range(repeat):
        start = time.perf_counter()
        np.sort(data)
        a @ a
        best = min(best, time.perf_counter() - start)
    return best


def source_revision():
    """Return the git commit of the code evaluated (with ``+dirty`` for uncommitted changes)."""
    try:
        commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO, check=True,
                                capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', 'quadgrasp_core'],
                               cwd=REPO, check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return commit + ('+dirty' if dirty.strip() else '')


def load_mesh(path):
    """Return (vertices (n, 3) float64 m, faces (m, 3) int64) of an OBJ file, as stored."""
    mesh = trimesh.load(str(path), force='mesh', process=False)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def surfaces_by_type(decomposition):
    """Return a compact count of the regions by type, e.g. ``P3 E2 C1 o5``."""
    counts = {}
    for region in decomposition.regions:
        key = _SHORT.get(SurfaceType(int(region.surface_type)), 'o')
        counts[key] = counts.get(key, 0) + 1
    return ' '.join(f'{key}{counts[key]}' for key in ('P', 'E', 'C', 'o') if key in counts)


def support_plane(option, vertices):
    """Return the ``SupportPlane`` of the ``--support-plane`` option for a mesh."""
    if option == 'lowest':
        return support.lowest_support_plane(vertices)
    return support.support_plane_from_coefficients([float(v) for v in option.split(',')])


def evaluate(path, gripper, repeat, plane_option='lowest'):
    """Plan on one mesh ``repeat`` times; return a dict of table values (best-time run)."""
    vertices, faces = load_mesh(path)
    best = best_timings = None
    for _ in range(repeat):
        # End to end, as a client sees it: the object's intake and decomposition, then the plan.
        start = time.perf_counter()
        graspable = GraspableObject.from_mesh(vertices, faces, name=path.stem)
        prepared = time.perf_counter() - start
        result = plan_grasps(graspable, gripper)
        timings = {'decomposition': prepared, **result.timings,
                   'total': prepared + result.timings['total']}
        if best is None or timings['total'] < best_timings['total']:
            best, best_timings = result, timings
    row = {'object': path.stem, 'faces': len(faces),
           'surfaces': surfaces_by_type(best.decomposition), 'counts': best.counts,
           'timings': best_timings, 'torque_scale': best.torque_scale,
           'returned': len(best.grasps)}
    table = plan_grasps(best.graspable, gripper,
                        PlanParams(support_plane=support_plane(plane_option, vertices)))
    row['table_counts'] = table.counts
    row['table_returned'] = len(table.grasps)
    if best.grasps:
        grasp = best.grasps[0]
        row['best'] = {
            'epsilon': grasp.quality_l1, 'epsilon_linf': grasp.quality_linf,
            'robustness': grasp.robustness,
            'areas_mm2': [c.area * 1e6 for c in grasp.contacts],
            'e_n_mm': [c.e_n * 1e3 for c in grasp.contacts],
            'width_mm': grasp.opening_width * 1e3,
            'surface': f'{grasp.surface_id} {SurfaceType(grasp.surface_type).name.lower()}'}
    extents = vertices.max(axis=0) - vertices.min(axis=0)
    row['extents_mm'] = [float(e) * 1e3 for e in extents]
    return row


def markdown(rows, gripper, ref, machine, revision='unknown',
             plane_label='through the lowest vertex, normal +z', notes=()):
    """Return the Markdown report of the evaluated rows."""
    lines = [
        '# Planner on the real meshes of ../shared/meshes',
        '',
        f'Gripper `{gripper.name}` (opening {gripper.min_opening * 1e3:g}-'
        f'{gripper.max_opening * 1e3:g} mm, pad {gripper.pad_width * 1e3:g} x '
        f'{gripper.pad_length * 1e3:g} mm, mu {gripper.friction_coefficient:g}, '
        f'indentation {gripper.indentation_depth * 1e3:g} mm, pre-grasp clearance '
        f'{gripper.pregrasp_clearance * 1e3:g} mm, support clearance '
        f'{gripper.support_clearance * 1e3:g} mm, grip force {gripper.grip_force:g} N), '
        'default `PlanParams` (mesh contact model, stress-based e_n, L1 epsilon, ranked by '
        'robustness, no support plane, half-turn twins dropped, suppression within 10 mm and '
        '15 deg, surface postures). The best grasp: the first of that ranking. One core. '
        f'Machine: {machine}; reference workload {ref * 1e3:.1f} ms (times / ref in brackets). '
        f'Code: commit {revision} (quadgrasp_core).',
        '',
        'Surfaces: P plane, E ellipsoid, C elliptic cylinder, o other types. Rejections: '
        'open(ing), coll(ision), off (surface), curv(ature), qual(ity), stroke (width + 2 x '
        'pre-grasp clearance > max opening), path (the open gripper hits the object on its '
        'approach), grip (grip force too small for the weight, density 500 kg/m^3); supp(ressed): '
        'half-turn twins and near duplicates; feasible: passed every check; ret(urned): the '
        'first 10 distinct. table: the same with the support plane '
        f'{plane_label} (support: a gripper part within the support clearance of it). '
        "best robust: the best grasp's robustness (fraction of 16 perturbed samples that "
        "hold). Areas: the best grasp's two pads. "
        'Times in ms: decomposition, postures + collision, '
        'contact + quality, selection (weight, robustness of the 10 leading, distinct grasps), '
        'total.',
        '',
        '| object | faces | size mm | surfaces | cand | open | coll | off | curv | qual '
        '| stroke | path | grip | supp | feasible | ret | table: support | table: grip '
        '| table: ret | best robust | best eps (L1 / Linf) | areas mm^2 | width mm | target '
        '| t dec | t pos | t qual | t sel | t total (x ref) |',
        '|' + '---|' * 30,
    ]
    for row in rows:
        if 'error' in row:
            lines.append(f"| {row['object']} | {row.get('faces', '')} | | error: "
                         f"{row['error']} |" + ' |' * 26)
            continue
        c, t = row['counts'], row['timings']
        size = ' x '.join(f'{e:.0f}' for e in row['extents_mm'])
        if 'best' in row:
            b = row['best']
            best = (f"{b['robustness']:.2f} | {b['epsilon']:.4f} / "
                    f"{b['epsilon_linf']:.4f}")
            areas = ' / '.join(f'{a:.0f}' for a in b['areas_mm2'])
            width = f"{b['width_mm']:.1f}"
            target = b['surface']
        else:
            best, areas, width, target = 'none | none', '', '', ''
        lines.append(
            f"| {row['object']} | {row['faces']} | {size} | {row['surfaces']} | "
            f"{c['candidates_generated']} | {c['rejected_opening']} | "
            f"{c['rejected_collision']} | {c['rejected_off_surface']} | "
            f"{c['rejected_curvature']} | {c['rejected_quality']} | {c['rejected_stroke']} | "
            f"{c['rejected_path']} | {c['rejected_grip_force']} | {c['suppressed']} | "
            f"{c['feasible']} | {row['returned']} | {row['table_counts']['rejected_support']} | "
            f"{row['table_counts']['rejected_grip_force']} | {row['table_returned']} | {best} | "
            f"{areas} | {width} | {target} | {t['decomposition'] * 1e3:.0f} | "
            f"{t['postures'] * 1e3:.0f} | {t['quality'] * 1e3:.0f} | "
            f"{t.get('selection', 0.0) * 1e3:.0f} | "
            f"{t['total'] * 1e3:.0f} ({t['total'] / ref:.0f}) |")
    lines.extend(notes)
    return '\n'.join(lines) + '\n'


def main(argv=None):
    """Run the evaluation and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--meshes', type=pathlib.Path,
                        default=pathlib.Path(os.environ.get(
                            'QUADGRASP_SHARED_MESHES', REPO.parent / 'shared' / 'meshes')))
    parser.add_argument('--gripper', default=DEFAULT_GRIPPER)
    parser.add_argument('--out', type=pathlib.Path,
                        default=REPO / 'bench' / 'results' / 'real_meshes.md')
    parser.add_argument('--repeat', type=int, default=2, help='runs per mesh (best time kept)')
    parser.add_argument('--only', nargs='*', help='object names to evaluate (default: all)')
    parser.add_argument('--support-plane', default='lowest',
                        help="plane of the table columns: 'lowest' (through the lowest vertex, "
                             'normal +z) or A,B,C,D of a x + b y + c z + d = 0 (mesh frame)')
    parser.add_argument('--notes', type=pathlib.Path,
                        help='a Markdown file appended to the table (the comparison notes)')
    args = parser.parse_args(argv)
    catalogue = json.loads((args.meshes / 'meshes.json').read_text())
    gripper = load_gripper(args.gripper)
    ref = reference_seconds()
    machine = f'{platform.processor() or platform.machine()}, {os.cpu_count()} cores, ' \
              f'Python {platform.python_version()}'
    rows = []
    for entry in catalogue:
        name = entry['name']
        if args.only and name not in args.only:
            continue
        path = args.meshes / entry['file']
        try:
            rows.append(evaluate(path, gripper, args.repeat, args.support_plane))
        except QuadgraspError as error:
            rows.append({'object': name, 'faces': entry.get('faces'), 'error': str(error)})
        print(f'{name}: done', file=sys.stderr)
    label = ('through the lowest vertex, normal +z' if args.support_plane == 'lowest'
             else f'({args.support_plane})')
    notes = ['', *args.notes.read_text().splitlines()] if args.notes else []
    text = markdown(rows, gripper, ref, machine, source_revision(), label, notes)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
