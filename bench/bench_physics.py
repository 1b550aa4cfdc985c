"""
Does the planner's ranking predict physical success? The planner against the MuJoCo check.

Usage from the repository root (writes ``bench/results/physics.md``)::

    python bench/bench_physics.py [--trials 4] [--grasps 10] [--jobs 2] [--out FILE]
                                  [--objects NAME ...] [--poses upright|resting]
                                  [--yaws N] [--grip-force 10|auto] [--safety-factor F]
                                  [--torsion fixed|plan] [--pad-model ellipsoid|grid]
    python bench/bench_physics.py --robust-cost      # cost of the robustness, 16k-face scan

For every shared mesh (``../shared/meshes``, ``meshes.json``) and every built-in object
(``shapes.BUILTIN_OBJECTS``): prepare it, plan on a table (``scene.lowest_support_plane``,
gravity against it) with robotiq_2f85 at friction 0.5 and grip_force 10 N, every candidate's
robustness scored; simulate the first ``--grasps`` grasps of the default ranking plus the
rank-1 grasp of every metric, ``--trials`` trials each (trial 0 without pose noise, then the
protocol's seeded noise), at friction 0.5 and 10 N, with the planner's mass and centre of
mass. Then per metric the Spearman rank correlation between its value and the success rate
over all simulated grasps, the ROC AUC of held against failed grasps, and whether each
metric's rank-1 grasp held (success rate >= 0.5).

``--poses resting --yaws N``: every object in its most probable resting pose
(``clouds.resting.resting_pose``, lowest point on ``z = 0``), turned about the table normal
through its centre of mass to N equal yaws (each a separate object row, ``name@yaw``).
``--grip-force auto``: the planner chooses the force per grasp (``PlanParams.auto_grip_force``)
and each grasp is simulated closing with its ``recommended_grip_force``. ``--safety-factor F``:
``PlanParams.safety_factor`` (default 1.5; 1.0 also returns the grasps that hold their static
weight with less margin, a wider set of grasps to judge the metrics' calibration on).
``--torsion``: the pads' torsional length in the simulation (MuJoCo's torsional friction is
mu e_n): ``fixed``, the simulator's default ``DEFAULT_TORSIONAL_LENGTH`` (5 mm) for every grasp,
or ``plan``, the mean e_n of the grasp's two contact patches, as ``quadgrasp plan --simulate``
does. ``--pad-model grid``: each pad a grid of sliding-friction points
(``Protocol.pad_model``, ``DEFAULT_PAD_GRID`` points) instead of one soft-finger ellipsoid, so
torsion comes from the simulated point forces and ``--torsion`` is not used.
``--contact-depth force``: ``PlanParams.contact_depth = 'force'``, each pad pressed only until
it carries the grip force (docs/contact_model.md, "Depth from the grip force"). Held-out
objects
(``HELD_OUT``: every third name in sorted order, fixed before the metrics were compared)
are summarised apart from the others.
"""

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import pathlib
import platform
import subprocess
import sys
import time

import numpy as np

# The source tree planned: this repository, or the one bench_cloud_speed.py times (its child
# sets the variable; imported through bench_clouds, this must not put this tree first).
sys.path.insert(0, os.environ.get('QUADGRASP_BENCH_TREE',
                                  str(pathlib.Path(__file__).resolve().parents[1])))

from quadgrasp_core.clouds.resting import resting_pose  # noqa: E402
from quadgrasp_core.errors import ParameterError  # noqa: E402
from quadgrasp_core.grasping import params as plan_params  # noqa: E402
from quadgrasp_core.grasping.approach import standoff_of  # noqa: E402
from quadgrasp_core.grasping.metrics import METRICS  # noqa: E402
from quadgrasp_core.grasping.params import PlanParams  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.grasping.selection import robustness  # noqa: E402
from quadgrasp_core.grasping.selection import weight  # noqa: E402
from quadgrasp_core.grasping.selection.ranking import SelectionContext  # noqa: E402
from quadgrasp_core.gripper import load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
from quadgrasp_core.presentation import shapes  # noqa: E402
from quadgrasp_core.scene import lowest_support_plane  # noqa: E402
from quadgrasp_core.scene import Scene  # noqa: E402
# The module, not its names: bench_cloud_speed imports this file (through bench_clouds) with
# older trees first on the path, which lack the constants of later options.
from quadgrasp_core.simulation import model as sim_model  # noqa: E402
from quadgrasp_core.simulation import protocol as sim_protocol  # noqa: E402

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_MESHES = pathlib.Path(
    os.environ.get('QUADGRASP_SHARED_MESHES', REPO_ROOT.parent / 'shared' / 'meshes'))
FRICTION = 0.5
GRIP_FORCE = 10.0
# Display names of the built-in metrics (a registered one shows its name).
METRIC_NAMES = {'l1': 'L1 epsilon', 'linf': 'Linf epsilon', 'margin': 'weight margin',
                'robust': 'robustness', 'robust_margin': 'robust margin',
                'robust_log_margin': 'robust log margin',
                'robust_squeeze_margin': 'robust squeeze margin'}
# The objects held out of the choice of the default metric: every third name in sorted order
# of the upright set (shared meshes and built-ins), fixed before any metric was compared.
HELD_OUT = ('bottle', 'can', 'chen_glue_bottle', 'ellipsoid', 'lemon_robosuite', 'sphere',
            'ycb_cracker_box', 'ycb_scissors')


def gripper():
    """Return the benchmark's gripper: robotiq_2f85 at friction 0.5 and 10 N per finger."""
    return load_gripper('robotiq_2f85').with_overrides(friction_coefficient=FRICTION,
                                                       grip_force=GRIP_FORCE)


def objects():
    """Return the benchmark objects as (name, source): shared meshes, then built-ins."""
    out = []
    listing = SHARED_MESHES / 'meshes.json'
    if listing.is_file():
        for entry in json.loads(listing.read_text()):
            out.append((entry['name'], str(SHARED_MESHES / entry['file'])))
    out.extend((name, 'builtin') for name in shapes.BUILTIN_OBJECTS)
    return out


def load(name, source):
    """Return the vertices and faces of a benchmark object."""
    if source == 'builtin':
        return shapes.builtin_object(name)
    import trimesh
    mesh = trimesh.load(source, force='mesh')
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def minimal_width(vertices, directions=20000, seed=0):
    """
    Return the object's least width, metres.

    The least extent of its convex hull over directions: the hull's face normals and seeded
    random directions (the exact minimum lies within about 0.1 % of the best sampled one for
    these shapes). ``vertices`` : (n, 3) float64, metres.
    """
    from scipy.spatial import ConvexHull
    hull = ConvexHull(vertices)
    points = vertices[hull.vertices]
    rng = np.random.default_rng(seed)
    sampled = rng.normal(size=(directions, 3))
    sampled /= np.linalg.norm(sampled, axis=1)[:, None]
    normals = np.vstack([hull.equations[:, :3], sampled])
    projections = points @ normals.T
    return float((projections.max(axis=0) - projections.min(axis=0)).min())


def metric_value(grasp, metric):
    """Return a grasp's value of a ranking metric (larger is better)."""
    return grasp.metrics[metric]


def yaw_matrix(degrees):
    """Return the (3, 3) rotation by ``degrees`` about +z."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def posed(vertices, faces, yaw):
    """
    Return ``(rotation (3, 3), translation (3,) m)``: the most probable resting pose, turned.

    ``clouds.resting.resting_pose`` puts the resting facet on ``z = 0`` with the centre of mass
    over the origin; the yaw (degrees) turns about +z through it (the plane z = 0 and gravity
    -z unchanged). The posed vertices are ``vertices @ rotation.T + translation``.
    """
    transform = resting_pose(vertices, faces)
    return yaw_matrix(yaw) @ transform[:3, :3], yaw_matrix(yaw) @ transform[:3, 3]


def with_metrics(grasps, scene, hand, params, plan):
    """
    Return ``grasps`` with robustness and every computed metric filled in where missing.

    The samples' forces as the selection computes them; the computed metrics
    (``Metric.compute``) from a ``SelectionContext`` of this plan.
    """
    context = weight.weight_context(scene.graspable, params, scene.support)
    force = weight.check_force(hand, params)
    missing = [i for i, g in enumerate(grasps)
               if g.sample_grip_forces is None or g.sample_squeeze_margins is None]
    grasps = list(grasps)
    if missing:
        outcomes = robustness.sample_outcomes([grasps[i] for i in missing], scene, hand,
                                              params, context)
        scores = robustness.surviving_fraction(outcomes.forces, force)
        for row, i in enumerate(missing):
            grasps[i] = dataclasses.replace(grasps[i], robustness=float(scores[row]),
                                            sample_grip_forces=outcomes.forces[row],
                                            sample_squeeze_margins=outcomes.squeeze[row])
    stage = SelectionContext(plan, scene, hand, params, standoff_of(hand, params), context,
                             math.inf, force)
    for name in METRICS.names():
        compute = METRICS[name].compute
        if compute is None:
            continue
        values = np.asarray(compute(grasps, stage), dtype=np.float64)
        grasps = [dataclasses.replace(g, metric_values={**g.metric_values, name: float(v)})
                  for g, v in zip(grasps, values)]
    return grasps


def run_object(job):
    """Plan and simulate one object; return a JSON-able dict of its rows."""
    name, source, trials, count, yaw, auto, factor, torsion, pad_model, depth, grid = job
    from quadgrasp_core.simulation import GraspSimulator, Protocol
    vertices, faces = load(name, source)
    # The simulation runs in the mesh's own frame (its convex pieces decomposed and cached
    # once per mesh, not per pose), the planned grasps and gravity expressed in it.
    mesh_vertices, turn, shift = vertices, np.eye(3), np.zeros(3)
    if yaw is not None:
        turn, shift = posed(vertices, faces, yaw)
        vertices = vertices @ turn.T + shift
        name = f'{name}@{yaw:g}'
    hand = gripper()
    graspable = GraspableObject.from_mesh(vertices, faces, name=name)
    # The ranking under test is the default one (PlanParams defaults, robust_candidates
    # included); the robustness of every simulated grasp is then computed for the Spearman.
    base = PlanParams(max_grasps=count, auto_grip_force=auto, safety_factor=factor,
                      contact_depth=depth)
    scene = Scene.of(graspable, lowest_support_plane(vertices))
    start = time.perf_counter()
    plans = {}
    for metric in METRICS.names():
        plans[metric] = plan_grasps(scene, hand, dataclasses.replace(base, metric=metric))
    plan_seconds = (time.perf_counter() - start) / len(METRICS.names())
    default = plans[PlanParams().metric]
    counts = default.counts
    width = minimal_width(vertices)
    fits = (width + 2.0 * hand.pregrasp_clearance <= hand.max_opening
            and default.mass * weight.STANDARD_GRAVITY
            <= 2.0 * FRICTION * weight.check_force(hand, base))
    chosen = {}
    for grasp in default.grasps[:count]:
        chosen[(grasp.surface_id, grasp.candidate_index)] = grasp
    best = {}
    for metric, plan in plans.items():
        if plan.grasps:
            top = plan.grasps[0]
            key = (top.surface_id, top.candidate_index)
            chosen.setdefault(key, top)
            best[metric] = list(key)
    grasps = with_metrics(list(chosen.values()), scene, hand, base, default)
    rows = []
    sim_seconds = 0.0
    if grasps:
        start = time.perf_counter()
        protocol = Protocol(gravity=tuple(turn.T @ np.array([0.0, 0.0, -1.0])),
                            pad_model=pad_model, pad_grid=grid)
        simulator = GraspSimulator(mesh_vertices, faces, hand, default.mass,
                                   center_of_mass=turn.T @ (default.center_of_mass - shift),
                                   protocol=protocol, visual=False)
        results = []
        for index, grasp in enumerate(grasps):
            # As simulate_grasps: grasp i uses the seed sequence [0, i].
            seed = int(np.random.SeedSequence([0, index]).generate_state(1)[0])
            force = grasp.recommended_grip_force if auto else GRIP_FORCE
            length = None  # the simulator's default
            if torsion == 'plan':
                lengths = [c.e_n for c in grasp.contacts if c.e_n > 0.0]
                length = float(np.mean(lengths)) if lengths else None
            results.append(simulator.simulate(turn.T @ (grasp.position - shift),
                                              turn.T @ grasp.rotation, grasp.opening_width,
                                              trials, seed, FRICTION, force,
                                              torsional_length=length))
        sim_seconds = time.perf_counter() - start
        for grasp, result in zip(grasps, results):
            reasons = [t.reason for t in result.trials if not t.success]
            rows.append({'key': [grasp.surface_id, grasp.candidate_index],
                         'values': {m: float(metric_value(grasp, m)) for m in METRICS.names()},
                         'min_grip_force': float(grasp.min_grip_force),
                         'grip_force': float(grasp.recommended_grip_force if auto
                                             else GRIP_FORCE),
                         'sample_forces': [float(f) for f in grasp.sample_grip_forces],
                         'sample_squeeze': [float(q) for q in grasp.sample_squeeze_margins],
                         'success_rate': float(result.success_rate), 'reasons': reasons})
    return {'name': name, 'faces': int(len(faces)), 'mass': float(default.mass),
            'width': width,
            'warning': default.warning, 'fits': bool(fits), 'counts': dict(counts),
            'plan_seconds': plan_seconds, 'sim_seconds': sim_seconds,
            'trials': trials * len(rows), 'best': best, 'rows': rows,
            'default_count': min(count, len(default.grasps))}


def robust_cost(name='ycb_phillips_screwdriver', candidates=10, samples=16, repeats=5):
    """
    Return seconds (median of ``repeats``) of the robustness of the leading candidates.

    As the selection computes it: the samples' forces and their squeeze margins
    (``robustness.sample_outcomes``).
    """
    vertices, faces = load(name, str(SHARED_MESHES / f'{name}.obj'))
    hand = gripper()
    graspable = GraspableObject.from_mesh(vertices, faces)
    params = PlanParams(max_grasps=100, robust_candidates=0, robust_samples=samples)
    plan = plan_grasps(graspable, hand, params)
    grasps = plan.candidates[:candidates]
    context = weight.weight_context(graspable, params)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        robustness.sample_outcomes(grasps, Scene.of(graspable), hand, params, context)
        times.append(time.perf_counter() - start)
    return len(faces), len(grasps), samples, float(np.median(times))


def held_auc(values, success):
    """
    Return the ROC AUC of a metric's values for held (success rate >= 0.5) against failed.

    The Mann-Whitney U of held against failed over n_held n_failed (ties count a half): the
    probability that a held grasp scores above a failed one. NaN without both kinds.
    """
    from scipy.stats import mannwhitneyu
    values = np.asarray(values, dtype=np.float64)
    held = np.asarray(success) >= 0.5
    if held.all() or not held.any():
        return math.nan
    u = mannwhitneyu(values[held], values[~held], alternative='two-sided').statistic
    return float(u) / (held.sum() * (~held).sum())


def held_out(name):
    """Return whether an object row (``name`` or ``name@yaw``) is of a held-out object."""
    return name.split('@')[0] in HELD_OUT


def correlations(objects_out, metric):
    """Return (Spearman, p, ROC AUC) of a metric over the simulated grasps of objects."""
    from scipy.stats import spearmanr
    rows = [r for o in objects_out for r in o['rows']]
    if len(rows) < 3:
        return math.nan, math.nan, math.nan
    success = np.array([r['success_rate'] for r in rows])
    if metric is None:
        # The ceiling of a tie-free score: the success rate, its ties broken by seeded noise.
        values = success + 1e-6 * np.random.default_rng(0).random(len(rows))
    else:
        values = np.array([r['values'][metric] for r in rows], dtype=np.float64)
        finite = np.isfinite(values)
        values = np.where(finite, values, np.max(values[finite]) * 10.0 if finite.any()
                          else 0.0)
    rho, p = spearmanr(values, success)
    return float(rho), float(p), held_auc(values, success)


def summarise(objects_out):
    """Return per-metric correlations and best-grasp successes."""
    rows = [r for o in objects_out for r in o['rows']]
    table = {}
    for metric in METRICS.names():
        rho, p, auc = correlations(objects_out, metric)
        tuned = correlations([o for o in objects_out if not held_out(o['name'])], metric)
        kept = correlations([o for o in objects_out if held_out(o['name'])], metric)
        held = []
        for o in objects_out:
            key = o['best'].get(metric)
            if key is None:
                continue
            row = next(r for r in o['rows'] if r['key'] == key)
            held.append(row['success_rate'] >= 0.5)
        fitting = [o for o in objects_out if o['fits']]
        held_fit = 0
        for o in fitting:
            key = o['best'].get(metric)
            row = next((r for r in o['rows'] if r['key'] == key), None)
            held_fit += int(row is not None and row['success_rate'] >= 0.5)
        table[metric] = {'spearman': float(rho), 'p': float(p), 'auc': auc,
                         'spearman_tuned': tuned[0], 'auc_tuned': tuned[2],
                         'spearman_held_out': kept[0], 'auc_held_out': kept[2],
                         'held': int(sum(held)),
                         'objects': len(held), 'held_fit': held_fit, 'fit': len(fitting)}
    return table, len(rows)


def failed_grasps(objects_out, top=5):
    """Return the lines of the returned top-``top`` tally and of every failed grasp."""
    def tally(chosen):
        returned = [r for o in chosen for r in o['rows'][:min(top, o['default_count'])]]
        return sum(r['success_rate'] >= 0.5 for r in returned), len(returned)

    held, returned = tally(objects_out)
    kept = tally([o for o in objects_out if held_out(o['name'])])
    tuned = tally([o for o in objects_out if not held_out(o['name'])])
    lines = ['', '## Returned grasps that failed', '',
             f'Of the first {top} grasps of the default ranking ({PlanParams().metric}) on '
             f'every object, {held} of {returned} held ({tuned[0]} of {tuned[1]} on the '
             f'objects tuned on, {kept[0]} of {kept[1]} on the held-out ones). Every '
             'simulated grasp that failed (success rate < 0.5; rank: in the default ranking, '
             '"-" when only another metric\'s rank-1; force: the simulated grip force):', '',
             '| object | rank | success | reasons | min grip force N | force N | '
             + ' | '.join(METRICS.names()) + ' |',
             '|---|---|---|---|---|---|' + '---|' * len(METRICS.names())]
    for o in objects_out:
        for index, r in enumerate(o['rows']):
            if r['success_rate'] >= 0.5:
                continue
            rank = str(index + 1) if index < o['default_count'] else '-'
            reasons = ', '.join(sorted(set(r['reasons'])))
            values = ' | '.join(f'{r["values"][m]:.3g}' for m in METRICS.names())
            lines.append(f'| {o["name"]} | {rank} | {r["success_rate"]:.2f} | {reasons} | '
                         f'{r["min_grip_force"]:.2f} | {r["grip_force"]:.1f} | {values} |')
    return lines


def head_commit():
    """Return the short hash of this repository's HEAD."""
    return subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO_ROOT,
                          capture_output=True, text=True).stdout.strip()


def code_state():
    """
    Return the code a run is made with: HEAD's hash, and the tracked files changed on top of it.

    Taken when the run starts (the tree may move on while it runs): ``'1a2f7f7'``, or
    ``'1a2f7f7 with uncommitted changes to bench/bench_physics.py'``.
    """
    changed = subprocess.run(['git', 'diff', '--name-only', 'HEAD'], cwd=REPO_ROOT,
                             capture_output=True, text=True).stdout.split()
    commit = head_commit()
    return commit + (f' with uncommitted changes to {", ".join(changed)}' if changed else '')


def provenance(code):
    """Return the line that names the machine and ``code`` (``code_state`` at the start)."""
    return (f'Machine: {platform.machine()}, {multiprocessing.cpu_count()} cores, Python '
            f'{platform.python_version()}; code: {code}.')


def pad_grid(text):
    """Return the (across, along) points of ``--pad-grid`` ('ACROSS,ALONG'), as Protocol takes."""
    try:
        across, along = (int(part) for part in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected two integers ACROSS,ALONG, got {text!r}')
    try:
        sim_protocol.Protocol(pad_model='grid', pad_grid=(across, along))
    except ParameterError as error:
        raise argparse.ArgumentTypeError(str(error))
    return across, along


def pad_text(args):
    """Return the settings clause that says which pad model and torsion the run used."""
    if args.pad_model == 'grid':
        across, along = args.pad_grid
        return (f'; pads in the simulation: a grid of {across} x {along} sliding-friction '
                f'points each (`--pad-model grid --pad-grid {across},{along}`), torsion and '
                'tilting from the point forces, no torsional length, MuJoCo impratio '
                f'{sim_model.GRID_IMPRATIO:g}')
    return ('; pads in the simulation: one soft-finger ellipsoid each (`--pad-model '
            'ellipsoid`), torsional length '
            + ('the mean e_n of the two contacts (`--torsion plan`, as `quadgrasp plan '
               '--simulate`)' if args.torsion == 'plan'
               else '5 mm for every grasp (`--torsion fixed`, `DEFAULT_TORSIONAL_LENGTH`)')
            + f', MuJoCo impratio {sim_model.IMPRATIO:g}')


def markdown(objects_out, table, n_rows, args, seconds_per_trial, cost):
    """Return the results table as markdown."""
    title = '# Physics check of the ranking (bench/bench_physics.py)'
    if args.safety_factor != PlanParams().safety_factor:
        title += (f', safety factor {args.safety_factor:g}: a wider set of grasps to judge the '
                  'calibration on')
    if args.pad_model == 'grid':
        title += ', grid pads (torsion from the simulated point forces)'
    elif args.torsion == 'plan':
        title += ", the pads' torsional length from the plan"
    if args.contact_depth != PlanParams().contact_depth:
        title += f', contact depth {args.contact_depth}'
    lines = [title, '', provenance(args.code), '',
             f'Settings: robotiq_2f85, friction {FRICTION}, grip_force '
             + ('auto (`PlanParams.auto_grip_force`; each grasp simulated at its '
                '`recommended_grip_force`)' if args.grip_force == 'auto' else
                f'{GRIP_FORCE:g} N per finger (planner and simulation)')
             + f'; safety factor {args.safety_factor:g} (`PlanParams.safety_factor`)'
             + f'; contact depth {args.contact_depth} (`PlanParams.contact_depth`: '
             + ('each pad pressed until it carries the grip force' if args.contact_depth == 'force'
                else "every pad pressed the gripper's indentation_depth") + ')'
             + pad_text(args)
             + '; objects on a table ('
             + ('standing as the mesh is, `scene.lowest_support_plane`' if args.poses == 'upright'
                else f'in the most probable resting pose, `clouds.resting.resting_pose`, at '
                f'{args.yaws} yaws about the table normal')
             + ', gravity -z, 10 deg cone); mass and centre of mass '
             "the planner's (`PlanResult.mass`: volume x 500 kg/m^3); PlanParams defaults "
             f'otherwise (robustness {PlanParams().robust_samples} samples, 2 mm, 2 deg, 10 % '
             f'friction, of the {PlanParams().robust_candidates} leading candidates by margin '
             'when it ranks, and computed for every simulated grasp for the correlation); '
             'simulated: the first '
             f"{args.grasps} grasps of the default ranking plus each metric's rank-1 grasp, "
             f"{args.trials} trials each (trial 0 without noise, then the protocol's seeded "
             'pose noise), default `Protocol` (lift 10 cm, hold, shake). A grasp "holds" when '
             'its success rate is >= 0.5.', '',
             '## Per metric', '',
             f'Spearman rank correlation between the metric value and the trial success rate '
             f'over all {n_rows} simulated grasps; rank-1 grasp held on objects with a grasp, '
             'and on the objects that fit (an object that fits but gets no grasp counts as '
             'not held). Fits: the least width of the object (of its convex hull) plus twice '
             'the pre-grasp clearance is within the stroke, and m g <= 2 mu grip_force (no two '
             'friction contacts hold more at that force).',
             'ROC AUC: the probability that a held grasp (success rate >= 0.5) scores above a '
             'failed one (Mann-Whitney U / (n_held n_failed)).',
             f'Tuned on / held out: the same over the objects the choice of the default metric '
             f'looked at, and over the held-out objects ({", ".join(HELD_OUT)}). Ceiling: a '
             'tie-free score that orders the grasps exactly by their success rate (ties broken '
             'at random): with few failures the Spearman of any continuous score is bounded '
             'by it (about sqrt(3 f (1 - f)) for a fraction f of failures).',
             '', '| metric | Spearman | p | ROC AUC | Spearman / AUC tuned on | Spearman / AUC '
             'held out | rank-1 held (with a grasp) | rank-1 held (fit) |',
             '|---|---|---|---|---|---|---|---|']
    for metric, row in table.items():
        lines.append(f'| {METRIC_NAMES.get(metric, metric)} (`{metric}`) | '
                     f'{row["spearman"]:.2f} | {row["p"]:.3g} | {row["auc"]:.2f} | '
                     f'{row["spearman_tuned"]:.2f} / {row["auc_tuned"]:.2f} | '
                     f'{row["spearman_held_out"]:.2f} / {row["auc_held_out"]:.2f} | '
                     f'{row["held"]} / {row["objects"]} | {row["held_fit"]} / {row["fit"]} |')
    ceiling = [correlations(chosen, None)[0] for chosen in (
        objects_out, [o for o in objects_out if not held_out(o['name'])],
        [o for o in objects_out if held_out(o['name'])])]
    lines.append(f'| ceiling (tie-free) | {ceiling[0]:.2f} | | 1 | {ceiling[1]:.2f} / 1 | '
                 f'{ceiling[2]:.2f} / 1 | | |')
    lines += ['', '## Per object', '',
              '| object | faces | kg | least width mm | fits | grasps sim. | mean success '
              '| rank-1 held '
              f'({" / ".join(METRICS.names())}) | failures | no-grasp reasons |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for o in objects_out:
        held = []
        for metric in METRICS.names():
            key = o['best'].get(metric)
            row = next((r for r in o['rows'] if r['key'] == key), None)
            held.append('-' if row is None else f'{row["success_rate"]:.2f}')
        reasons = {}
        for r in o['rows']:
            for reason in r['reasons']:
                reasons[reason] = reasons.get(reason, 0) + 1
        fails = ', '.join(f'{k} {v}' for k, v in sorted(reasons.items())) or '-'
        rejected = ''
        if not o['rows']:
            top = sorted(((v, k[9:]) for k, v in o['counts'].items()
                          if k.startswith('rejected_') and v), reverse=True)[:3]
            rejected = ', '.join(f'{k} {v}' for v, k in top)
        mean = (f'{np.mean([r["success_rate"] for r in o["rows"]]):.2f}' if o['rows']
                else '-')
        lines.append(f'| {o["name"]} | {o["faces"]} | {o["mass"]:.3f} | '
                     f'{o["width"] * 1e3:.1f} | {"yes" if o["fits"] else "no"} | '
                     f'{len(o["rows"])} | {mean} | '
                     f'{" / ".join(held)} | {fails} | {rejected or "-"} |')
    lines += failed_grasps(objects_out)
    lines += ['', f'Time per trial: {seconds_per_trial:.3f} s wall (model build and CoACD '
              f'included, one core per object, {args.jobs} object(s) at a time).', '',
              f'Robustness cost: {cost[1]} candidates x {cost[2]} samples on a {cost[0]}-face '
              f'scan (ycb_phillips_screwdriver): {cost[3] * 1e3:.0f} ms (median of 5).', '']
    return '\n'.join(lines)


def main(argv=None):
    """Run the benchmark and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--trials', type=int, default=4)
    parser.add_argument('--grasps', type=int, default=10)
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--out', default=str(REPO_ROOT / 'bench' / 'results' / 'physics.md'))
    parser.add_argument('--robust-cost', action='store_true')
    parser.add_argument('--objects', nargs='*', default=None,
                        help='names of the objects to run (default: all)')
    parser.add_argument('--poses', choices=('upright', 'resting'), default='upright',
                        help='upright as the mesh stands (default) or the most probable '
                        'resting pose')
    parser.add_argument('--yaws', type=int, default=1,
                        help='resting poses: this many equal yaws about the table normal')
    parser.add_argument('--grip-force', choices=(f'{GRIP_FORCE:g}', 'auto'),
                        default=f'{GRIP_FORCE:g}',
                        help='the fixed force (default) or auto: chosen per grasp')
    parser.add_argument('--safety-factor', type=float, default=PlanParams().safety_factor,
                        help='PlanParams.safety_factor (default %(default)s)')
    parser.add_argument('--contact-depth', choices=plan_params.CONTACT_DEPTHS,
                        default=PlanParams().contact_depth,
                        help="PlanParams.contact_depth: the gripper's indentation_depth "
                        '(default %(default)s) or the depth the grip force presses the pads')
    parser.add_argument('--pad-model', choices=sim_model.PAD_MODELS, default='ellipsoid',
                        help='the simulated pads: one soft-finger ellipsoid (default) or a grid '
                        'of sliding-friction points (torsion from their forces)')
    parser.add_argument('--torsion', choices=('fixed', 'plan'), default='fixed',
                        help="the pads' torsional length in the simulation: 5 mm (default) or "
                        "the mean e_n of the grasp's contacts")
    parser.add_argument('--pad-grid', type=pad_grid, default=sim_model.DEFAULT_PAD_GRID,
                        metavar='ACROSS,ALONG',
                        help='grid pads: points across and along each pad (default %s,%s)'
                        % sim_model.DEFAULT_PAD_GRID)
    args = parser.parse_args(argv)
    if args.yaws < 1:
        parser.error('--yaws must be >= 1')
    args.code = code_state()
    cost = robust_cost()
    if args.robust_cost:
        print(f'{cost[1]} x {cost[2]} samples on {cost[0]} faces: {cost[3] * 1e3:.1f} ms')
        return 0
    yaws = ([None] if args.poses == 'upright'
            else [360.0 * k / args.yaws for k in range(args.yaws)])
    jobs = [(name, source, args.trials, args.grasps, yaw, args.grip_force == 'auto',
             args.safety_factor, args.torsion, args.pad_model, args.contact_depth,
             args.pad_grid)
            for name, source in objects() if args.objects is None or name in args.objects
            for yaw in yaws]
    with multiprocessing.get_context('spawn').Pool(args.jobs) as pool:
        out = []
        for result in pool.imap(run_object, jobs):
            print(result['name'], len(result['rows']), 'grasps',
                  [round(r['success_rate'], 2) for r in result['rows']], flush=True)
            out.append(result)
    table, n_rows = summarise(out)
    trials = sum(o['trials'] for o in out)
    per_trial = sum(o['sim_seconds'] for o in out) / max(trials, 1)
    text = markdown(out, table, n_rows, args, per_trial, cost)
    pathlib.Path(args.out).write_text(text)
    pathlib.Path(args.out).with_suffix('.json').write_text(json.dumps(
        {'objects': out, 'metrics': table}, indent=1, default=float))
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
