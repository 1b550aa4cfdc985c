"""
The selection stage: from evaluated candidates to the grasps a robot can execute, ranked.

``select_grasps(evaluated, gripper, params, scene=None)`` takes the object-frame candidates of
``grasping.candidates.evaluate.evaluate_candidates`` and, for one request's scene and settings
(mesh frame): runs the checks of ``rejections.CHECKS`` in order, counting rejections per key
(the built-ins ``rejected_support``, ``rejected_obstacle``, ``rejected_approach`` and
``rejected_grip_force`` are registered at the end of this module); ranks the rest by
``params.metric`` (``metrics.METRICS``; robustness only for the leading ``robust_candidates``);
keeps distinct grasps (twins, non-maximum suppression, counted in ``suppressed``); orders the
grasps the metric predicts to fail (``Metric.viable``) after the others and, within each
part, the best grasp of every contact pair before its repeats; returns the first
``max_grasps``, ranked 1, 2, ... The steps in full: ``docs/executable_grasps.md``, "The
selection stage".
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import check_deadline, in_batches, ParameterError, PlanningTimeout
from quadgrasp_core.grasping.approach import approach_angles, grasps_meet
from quadgrasp_core.grasping.approach import standoff_of
from quadgrasp_core.grasping.metrics import metric_values, METRICS
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.rejections import Check, CHECKS, Rejection
from quadgrasp_core.grasping.results import PlanResult
from quadgrasp_core.grasping.selection import distinct, robustness, weight
from quadgrasp_core.grasping.support import path_support_clearances
from quadgrasp_core.gripper import Gripper
from quadgrasp_core.mechanics import holding
from quadgrasp_core.scene import Scene

# The stage named by the deadline checks between the steps of ``select_grasps``.
STAGE = 'selecting grasps'
#: Grasps whose obstacle boxes are checked in the first call (the deadline is checked between
#: calls; without one, every call takes this many).
OBSTACLE_BATCH = 64


def _poses(grasps):
    positions = np.array([g.position for g in grasps], dtype=np.float64).reshape(-1, 3)
    rotations = np.array([g.rotation for g in grasps], dtype=np.float64).reshape(-1, 3, 3)
    widths = np.array([g.opening_width for g in grasps], dtype=np.float64)
    return positions, rotations, widths


@dataclasses.dataclass(frozen=True)
class SelectionContext:
    """
    What the checks and metrics of one selection see (all in the mesh frame).

    ``evaluated``: the ``PlanResult`` of the candidate stage; ``scene``: the request's
    ``scene.Scene`` (its ``support`` and obstacles, ``collision_geometries``); ``gripper``;
    ``params``: the request's ``PlanParams``; ``standoff``: metres (``standoff_of``);
    ``weight``: the ``weight.weight_context`` of the load; ``end``: the
    ``time.perf_counter()`` deadline; ``grip_force``: newtons, the force the grasps are
    checked and scored at (``weight.check_force``).
    """

    evaluated: object
    scene: object
    gripper: object
    params: object
    standoff: float
    weight: object
    end: float
    grip_force: float


def _with_metric_values(grasps, context):
    """Return ``grasps`` with the values of the computed metrics (``Metric.compute``) kept."""
    computed = [(name, METRICS[name].compute) for name in METRICS
                if METRICS[name].compute is not None]
    if not grasps or not computed:
        return grasps
    columns = [(name, np.asarray(compute(grasps, context), dtype=np.float64).reshape(-1))
               for name, compute in computed]
    for name, column in columns:
        if len(column) != len(grasps):
            raise ParameterError(f'the ranking metric {name!r} returned {len(column)} values '
                                 f'for {len(grasps)} grasps')
    return [dataclasses.replace(g, metric_values={
        **g.metric_values, **{name: float(column[i]) for name, column in columns}})
        for i, g in enumerate(grasps)]


def _order(grasps, values):
    """Return the rank order: value (quantised), then epsilon, surface id, candidate index."""
    finite = np.where(np.isfinite(values), values, -1.0)
    best = float(np.max(finite, initial=0.0))
    step = tolerances.QUALITY_TIE_RELATIVE * best if best > 0.0 else 1.0
    epsilons = np.array([g.epsilon for g in grasps])
    best_eps = float(np.max(epsilons, initial=0.0))
    eps_step = tolerances.QUALITY_TIE_RELATIVE * best_eps if best_eps > 0.0 else 1.0
    keys = [(-round(float(finite[i]) / step), -round(float(epsilons[i]) / eps_step),
             int(g.surface_id), int(g.candidate_index)) for i, g in enumerate(grasps)]
    return sorted(range(len(grasps)), key=keys.__getitem__)


def _contact_pairs_first(ranked, params):
    """Return ``ranked`` with the first grasp of every contact pair before the repeats."""
    positions, rotations, _ = _poses(ranked)
    order = distinct.contact_pairs_first(positions, rotations, params.min_separation,
                                         min(params.min_separation_angle, 0.5 * math.pi))
    return [ranked[i] for i in order]


def _arranged(ranked, stage):
    """
    Return ``ranked`` (in rank order) with its predicted failures after the other grasps.

    The metric's ``viable`` (``metrics.Metric``) marks the predicted failures; each part keeps
    its rank order, and with ``contact_pairs_first`` the first grasp of every contact pair
    comes before the repeats within it (a new contact pair that no sample holds does not pass
    a repeat that holds).
    """
    metric = METRICS[stage.params.metric]
    viable = np.ones(len(ranked), dtype=bool)
    if metric.viable is not None:
        viable = np.asarray(metric.viable(ranked, stage), dtype=bool)
        if viable.shape != (len(ranked),):
            raise ParameterError(f'the ranking metric {stage.params.metric!r} marked '
                                 f'{viable.size} grasps viable or not for {len(ranked)}')
    out = []
    for part in ([g for g, keep in zip(ranked, viable) if keep],
                 [g for g, keep in zip(ranked, viable) if not keep]):
        if part and stage.params.contact_pairs_first:
            part = _contact_pairs_first(part, stage.params)
        out.extend(part)
    return out


def _with_robustness(grasps, indices, stage):
    """
    Return ``grasps`` with the robustness of those at ``indices`` filled in.

    Their samples' forces and squeeze margins, robustness, computed metrics and recommended
    grip force (from the nominal force and the surviving samples':
    ``weight.recommended_grip_forces``).
    """
    outcomes = robustness.sample_outcomes([grasps[i] for i in indices], stage.scene,
                                          stage.gripper, stage.params, stage.weight,
                                          deadline=stage.end)
    forces = outcomes.forces
    scores = robustness.surviving_fraction(forces, stage.grip_force)
    survivors = np.where(forces <= stage.grip_force, forces, 0.0).max(axis=1, initial=0.0)
    grasps = list(grasps)
    nominal = np.array([grasps[i].min_grip_force for i in indices], dtype=np.float64)
    recommended = weight.recommended_grip_forces(np.maximum(nominal, survivors), stage.gripper,
                                                 stage.params.safety_factor)
    for row, i in enumerate(indices):
        grasps[i] = dataclasses.replace(grasps[i], robustness=float(scores[row]),
                                        sample_grip_forces=forces[row],
                                        sample_squeeze_margins=outcomes.squeeze[row],
                                        recommended_grip_force=float(recommended[row]))
    return _with_metric_values(grasps, stage)


def _scene_of(evaluated, scene):
    """Return the scene to select for: ``scene``, checked against the candidates', or theirs."""
    if scene is None:
        scene = evaluated.scene
        if not isinstance(scene, Scene):
            raise ParameterError('evaluated has no scene: pass the scene it was evaluated for')
        return scene
    if not isinstance(scene, Scene):
        raise ParameterError(f'scene must be a scene.Scene or None, got {type(scene).__name__}')
    if scene.graspable.digest != evaluated.graspable.digest or (
            evaluated.scene is not None and evaluated.scene.support != scene.support):
        raise ParameterError('the scene must have the target object and the support plane the '
                             'candidates were evaluated for (the support plane adds '
                             'candidates): evaluate them for this scene')
    return scene


def select_grasps(evaluated, gripper, params=None, timeout=None, scene=None):
    """
    Select, rank and thin out evaluated candidates for one request (see the module docstring).

    Parameters
    ----------
    evaluated : results.PlanResult
        The result of ``evaluate.evaluate_candidates`` (its ``candidates``).
    gripper : gripper.Gripper
        The gripper the candidates were evaluated with.
    params : params.PlanParams, optional
        The request's settings (mesh frame); default ``PlanParams()``.
    timeout : float, seconds, optional
        Time budget of this stage.
    scene : scene.Scene, optional
        The request's scene (mesh frame): its support plane and obstacles; it must have the
        target and support plane the candidates were evaluated for. Default
        ``evaluated.scene``.

    Returns
    -------
    results.PlanResult
        ``grasps`` ranked; ``counts`` extended by this stage's rejections and ``suppressed``;
        ``timings['selection']`` its seconds (added to ``total``).

    """
    start = time.perf_counter()
    if not isinstance(evaluated, PlanResult):
        raise ParameterError(f'evaluated must be a results.PlanResult, got '
                             f'{type(evaluated).__name__}')
    if not isinstance(gripper, Gripper):
        raise ParameterError(f'gripper must be a gripper.Gripper, got {type(gripper).__name__}')
    params = PlanParams() if params is None else params
    if not isinstance(params, PlanParams):
        raise ParameterError(f'params must be a PlanParams or None, got {type(params).__name__}')
    scene = _scene_of(evaluated, scene)
    end = math.inf if timeout is None else start + float(timeout)
    counts = dict(evaluated.counts)
    verdicts = dict(evaluated.verdicts)
    kept = list(evaluated.candidates)

    def drop(mask, key):
        nonlocal kept
        for grasp, bad in zip(kept, mask):
            if bad:
                counts[key] += 1
                verdicts[(grasp.surface_id, grasp.candidate_index)] = key
        kept = [g for g, bad in zip(kept, mask) if not bad]

    stage = SelectionContext(evaluated, scene, gripper, params, standoff_of(gripper, params),
                             weight.weight_context(scene.graspable, params, scene.support), end,
                             weight.check_force(gripper, params))
    check_deadline(end, STAGE)
    for name in CHECKS:  # a check registered after the candidates were evaluated counts too
        counts.setdefault(CHECKS[name].key, 0)
    for name in CHECKS:
        if kept:
            check = CHECKS[name]
            kept, bad = check.run(kept, stage)
            drop(np.asarray(bad, dtype=bool).reshape(len(kept)), check.key)
            check_deadline(end, STAGE)
    context = stage.weight
    if time.perf_counter() > end:
        raise PlanningTimeout('planning ran out of its budget while selecting grasps; give a '
                              'longer timeout')

    metric = METRICS[params.metric]
    kept = _with_metric_values(kept, stage)
    if kept and metric.needs_robustness:
        # Rank by robustness: score the leading candidates by weight margin, the others rank
        # after them (NaN counts as -1).
        lead = _order(kept, metric_values(kept, 'margin'))[:max(params.robust_candidates, 1)]
        kept = _with_robustness(kept, lead, stage)
    values = metric_values(kept, params.metric)
    order = _order(kept, values) if kept else []
    ranked = [dataclasses.replace(kept[i], quality=float(values[i]),
                                  ranking_metric=params.metric) for i in order]
    counts['feasible'] = len(ranked)

    before = len(ranked)
    if ranked and not params.keep_twins:
        positions, rotations, widths = _poses(ranked)
        ranked = [ranked[i] for i in distinct.half_turn_twins(positions, rotations, widths)]
        check_deadline(end, STAGE)
    if ranked and params.min_separation > 0.0 and params.min_separation_angle > 0.0:
        positions, rotations, _ = _poses(ranked)
        ranked = [ranked[i] for i in distinct.non_maximum_suppression(
            positions, rotations, params.min_separation, params.min_separation_angle,
            symmetric=not params.keep_twins)]
        check_deadline(end, STAGE)
    if ranked:
        ranked = _arranged(ranked, stage)
        check_deadline(end, STAGE)
    if ranked and metric.needs_robustness:
        # Every returned grasp is scored: the twins and near duplicates dropped above may
        # bring candidates from outside the leading ones into the first places; they are
        # scored now and those places re-ranked (their grasps stay mutually distinct). The
        # places re-ranked are at least robust_candidates many whatever max_grasps is, so a
        # smaller max_grasps returns the first grasps of a larger one.
        size = max(params.max_grasps, params.robust_candidates)
        head = ranked[:size]
        missing = [i for i, g in enumerate(head) if not math.isfinite(g.robustness)]
        if missing:
            head = _with_robustness(head, missing, stage)
            values = metric_values(head, params.metric)
            head = [dataclasses.replace(head[i], quality=float(values[i]))
                    for i in _order(head, values)]
            head = _arranged(head, stage)
            ranked = head + ranked[size:]
    if ranked and not metric.needs_robustness and params.robust_candidates > 0:
        # Reported, not ranked by: the robustness of the first returned grasps.
        lead = list(range(min(params.robust_candidates, params.max_grasps, len(ranked))))
        ranked = _with_robustness(ranked, lead, stage)
    counts['suppressed'] = before - len(ranked)
    grasps = [dataclasses.replace(g, rank=rank)
              for rank, g in enumerate(ranked[:params.max_grasps], start=1)]
    timings = dict(evaluated.timings)
    timings['selection'] = time.perf_counter() - start
    timings['total'] = float(evaluated.timings.get('total', 0.0)) + timings['selection']
    return dataclasses.replace(evaluated, grasps=grasps, counts=counts, timings=timings,
                               verdicts=verdicts, mass=context.mass,
                               center_of_mass=context.center_of_mass,
                               gravity=context.gravity, warning=context.warning, scene=scene)


# ---- the built-in checks, in the order they run (each: (grasps, context) -> grasps, bad)

def _support_check(grasps, stage):
    """Reject grasps coming within ``support_clearance`` of the support plane (keep each)."""
    gripper, plane = stage.gripper, stage.scene.support
    if plane is None:
        return grasps, np.zeros(len(grasps), dtype=bool)
    positions, rotations, widths = _poses(grasps)
    clearances = path_support_clearances(
        plane, gripper, positions, rotations, widths,
        clearance=gripper.pregrasp_clearance, standoff=stage.standoff)
    grasps = [dataclasses.replace(g, support_clearance=float(c))
              for g, c in zip(grasps, clearances)]
    return grasps, clearances < gripper.support_clearance


def _obstacle_check(grasps, stage):
    """
    Reject grasps of which a gripper part meets the scene's obstacles (mesh frame).

    The obstacles' ``collision.ObjectGeometry`` (``Scene.collision_geometries``) at the grasp
    pose (``approach.pose_meets``) or along the approach: the open gripper's swept boxes from
    the standoff (``approach.path_meets``, palm included). ``approach.grasps_meet`` takes the
    first ``OBSTACLE_BATCH`` grasps in one call, the later batches as many as took about
    ``errors.BATCH_SECONDS`` (``errors.in_batches``), the deadline checked between them.
    """
    obstacles = stage.scene.collision_geometries()
    if not obstacles:
        return grasps, np.zeros(len(grasps), dtype=bool)
    positions, rotations, widths = _poses(grasps)
    met = np.zeros(len(grasps), dtype=bool)

    def check(lo, hi):
        met[lo:hi] = grasps_meet(obstacles, stage.gripper, positions[lo:hi], rotations[lo:hi],
                                 widths[lo:hi], stage.standoff,
                                 clearance=stage.gripper.pregrasp_clearance)

    in_batches(len(grasps), None if stage.end == math.inf else stage.end,
               'the obstacle check (fewer obstacles take less)', check, OBSTACLE_BATCH,
               plain=OBSTACLE_BATCH)
    return grasps, met


def _approach_check(grasps, stage):
    """Reject grasps whose approach axis lies outside the requested cone (keep the angle)."""
    params = stage.params
    if params.approach_direction is None:
        return grasps, np.zeros(len(grasps), dtype=bool)
    angles = approach_angles(_poses(grasps)[1], params.approach_direction)
    grasps = [dataclasses.replace(g, approach_angle=float(a)) for g, a in zip(grasps, angles)]
    return grasps, angles > params.max_approach_angle + tolerances.ANGLE_SLACK


def _grip_force_check(grasps, stage):
    """
    Reject grasps needing more than ``weight.needed_force_limit`` (keep force, margin, ...).

    The limit is the force the gripper closes with over ``params.safety_factor``; the margin
    is against the checked force (``stage.grip_force``, ``weight.check_force``); the
    recommended grip force here is the nominal one's (``_with_robustness`` raises it to the
    samples').
    """
    forces = weight.min_grip_forces(grasps, stage.weight, stage.gripper, stage.params,
                                    deadline=stage.end)
    margins = np.broadcast_to(holding.weight_margin(stage.grip_force, forces), forces.shape)
    recommended = weight.recommended_grip_forces(forces, stage.gripper,
                                                 stage.params.safety_factor)
    grasps = [dataclasses.replace(g, min_grip_force=float(f), weight_margin=float(m),
                                  recommended_grip_force=float(r))
              for g, f, m, r in zip(grasps, forces, margins, recommended)]
    return grasps, ~(forces <= weight.needed_force_limit(stage.gripper, stage.params))


for _name, _reason, _run in (('support', Rejection.SUPPORT, _support_check),
                             ('obstacle', Rejection.OBSTACLE, _obstacle_check),
                             ('approach', Rejection.APPROACH, _approach_check),
                             ('grip_force', Rejection.GRIP_FORCE, _grip_force_check)):
    CHECKS.register(_name, Check(_reason.value, _run, _reason.description))
