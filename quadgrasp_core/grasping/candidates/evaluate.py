"""
The object-frame candidate stage: ``evaluate_candidates(scene, gripper, params, timeout)``.

It runs on the scene's target (a prepared ``objects.GraspableObject``):
the graspable regions (``regions.graspable_frames``), their postures (``postures.py``), one
pose evaluation of them all (``poses.evaluate_poses``: pads closed, checks, contact patches),
soft-finger wrench sets (``wrenches.py``) and the epsilon (``quality.py``); its result is
independent of the object's place in the world and can be cached. Each rejected candidate
counts one ``rejections.Rejection``. Deterministic: same input, same output. The checks in
their order and the torque normalisation: docs/executable_grasps.md ("One pose evaluation").
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import check_deadline, Deadline, ParameterError
from quadgrasp_core.grasping.approach import standoff_of
from quadgrasp_core.grasping.candidates.anchoring import anchored, Anchors
from quadgrasp_core.grasping.candidates.poses import evaluate_poses, PoseFlags, PoseOptions
from quadgrasp_core.grasping.candidates.posture_generators import region_postures
from quadgrasp_core.grasping.candidates.postures import surface_points, surface_postures
from quadgrasp_core.grasping.candidates.postures import surface_thickness
from quadgrasp_core.grasping.candidates.regions import CHECK_EVERY, graspable_frames
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.rejections import empty_counts, reason_key, Rejection
from quadgrasp_core.grasping.results import Grasp, PlanResult, ranking_key, TIMING_KEYS
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, load_gripper
from quadgrasp_core.mechanics import quality as quality_module
from quadgrasp_core.mechanics.wrenches import contact_slices, soft_finger_wrenches
from quadgrasp_core.mechanics.wrenches import wrenches_per_contact
from quadgrasp_core.scene import Scene

# Postures converted to arrays between two deadline checks: the 40k postures of a 3k-face
# triangle soup take 80 ms to convert at once, a chunk of 4096 about 8 ms.
POSE_CHUNK = 4096


def _deadline(start, timeout):
    """Return the ``errors.Deadline`` of a plan's budget (checked between and inside stages)."""
    if timeout is None:
        return Deadline(math.inf)
    if (isinstance(timeout, bool) or not isinstance(timeout, (int, float, np.floating))
            or not math.isfinite(timeout) or timeout <= 0.0):
        raise ParameterError(f'timeout must be a finite number of seconds > 0 or None, got '
                             f'{timeout!r}')
    return Deadline(start + float(timeout), budget=float(timeout))


def graspable_regions(graspable, params=None, gripper=None):
    """
    Return the regions of a prepared object that postures are generated for, in id order.

    ``graspable``: ``objects.GraspableObject``; ``params``: ``PlanParams`` (its
    ``surface_types`` and ``max_curvature``; None: defaults); ``gripper``: ``gripper.Gripper``
    (None: the default preset). See ``regions.graspable_frames`` for the rule.
    """
    params = PlanParams() if params is None else params
    gripper = load_gripper(DEFAULT_GRIPPER) if gripper is None else gripper
    return [region for region, _ in graspable_frames(
        graspable, params.surface_types, params.max_curvature, gripper)]


def evaluate_candidates(scene, gripper, params=None, timeout=None):
    """
    Return every candidate that passes the object-frame checks, scored by epsilon.

    The first stage of ``plan_grasps`` (``scene``: a ``scene.Scene``, other arguments the
    same): postures (with the support postures of ``scene.support``), pad closing, stroke
    margin, collisions with the target at the grasp pose and along the approach path,
    curvature, contact patches, wrench sets and epsilon. Only the scene's target and support
    plane enter, so the result (a ``PlanResult`` whose ``candidates`` are filled, ``grasps``
    empty, ``scene`` this scene) can be cached and selected from again for other obstacles,
    approach directions and gravity (``ranking.select_grasps``).
    """
    start = time.perf_counter()
    deadline = _deadline(start, timeout)
    if not isinstance(scene, Scene):
        raise ParameterError(
            f'scene must be a scene.Scene, got {type(scene).__name__}; build it with '
            'Scene.of(GraspableObject.from_mesh(vertices, faces), support, obstacles)')
    graspable = scene.graspable
    if not isinstance(gripper, Gripper):
        raise ParameterError(f'gripper must be a gripper.Gripper, got {type(gripper).__name__}')
    params = PlanParams() if params is None else params
    if not isinstance(params, PlanParams):
        raise ParameterError(f'params must be a PlanParams or None, got {type(params).__name__}')
    timings = dict.fromkeys(TIMING_KEYS, 0.0)
    counts = empty_counts()
    verdicts = {}
    counts['surfaces_found'] = len(graspable.regions)

    # ---- postures, pad closing and collision filtering
    regions = graspable_frames(graspable, params.surface_types, params.max_curvature, gripper,
                               deadline)
    counts['surfaces_graspable'] = len(regions)
    postures = []
    plane = scene.support
    # The postures are made on axes anchored on the support and the object (frame-free).
    anchors = Anchors.of(graspable.mesh, plane)
    for region, frame in regions:
        check_deadline(deadline, 'posture generation')
        postures.extend(region_postures(*anchored(region, frame, graspable.mesh, anchors),
                                        gripper, graspable.mesh, plane, graspable.scene))
    if params.surface_postures:
        postures.extend(_surface_postures(graspable, gripper, params.surface_types, plane,
                                          deadline, anchors))
    counts['candidates_generated'] = len(postures)
    reference, torque_scale = graspable.torque_reference, graspable.torque_scale
    check_deadline(deadline, 'posture generation')

    def reject(posture, reason):
        key = reason_key(reason)
        counts[key] += 1
        verdicts[(posture.surface_id, posture.index)] = key

    scored = []
    positions, rotations, flags = _pose_arrays(postures, deadline)
    evaluated = evaluate_poses(
        graspable, gripper, positions, rotations, flags=flags, options=PoseOptions(
            contact_model=params.contact_model, e_n_model=params.e_n_model,
            path_standoff=standoff_of(gripper, params), max_curvature=params.max_curvature,
            skip_unusable=True, contact_force=params.contact_force(gripper), support=plane),
        deadline=deadline)
    # Rejections in the order of the checks: the nominal opening, then the closed pads.
    for closed in (False, True):
        for i in np.flatnonzero(evaluated.pads_closed == closed).tolist():
            if evaluated.rejections[i] is not None:
                reject(postures[i], evaluated.rejections[i])
    timings['postures'] = time.perf_counter() - start - evaluated.contact_seconds

    # ---- wrench sets, quality
    stage = time.perf_counter()
    contacts = evaluated.contacts
    if len(contacts.rows):
        epsilons = {}
        rows = _wrench_sets(contacts, evaluated.frames, gripper, params, reference,
                            torque_scale)
        for k, i in enumerate(contacts.rows.tolist()):
            check_deadline(deadline, 'quality evaluation')
            grasp = None if rows[k] is None else _score(
                postures[i], evaluated.closed, i, contacts.pairs[k], rows[k], gripper, params,
                epsilons if params.friction_edges % 2 == 0 else None, contacts.keys[k])
            if grasp is None:
                reject(postures[i], Rejection.QUALITY)
            else:
                scored.append(grasp)
    scored.sort(key=ranking_key([g.quality for g in scored]))
    counts['feasible'] = len(scored)
    for grasp in scored:
        verdicts[(grasp.surface_id, grasp.candidate_index)] = 'feasible'
    candidates = [dataclasses.replace(g, rank=rank) for rank, g in enumerate(scored, start=1)]
    timings['quality'] = time.perf_counter() - stage + evaluated.contact_seconds
    timings['total'] = time.perf_counter() - start
    return PlanResult(grasps=[], candidates=candidates, graspable=graspable,
                      graspable_regions=[region for region, _ in regions], counts=counts,
                      timings=timings, torque_scale=torque_scale, torque_reference=reference,
                      verdicts=verdicts, scene=scene)


def _pose_arrays(postures, deadline):
    """
    Return the arrays of ``postures`` for ``poses.evaluate_poses``, checking ``deadline``.

    Returns ``(positions (n, 3) float64 m, rotations (n, 3, 3) float64, PoseFlags)``,
    converted ``POSE_CHUNK`` postures between two deadline checks.
    """
    positions, rotations, flags = [np.empty((0, 3))], [np.empty((0, 3, 3))], []
    for lo in range(0, len(postures), POSE_CHUNK):
        check_deadline(deadline, 'posture generation')
        chunk = postures[lo:lo + POSE_CHUNK]
        positions.append(np.array([p.position for p in chunk], dtype=np.float64))
        rotations.append(np.array([p.rotation for p in chunk], dtype=np.float64))
        flags.append(PoseFlags.of_postures(chunk))
    return np.concatenate(positions), np.concatenate(rotations), PoseFlags.joined(flags)


def _surface_postures(graspable, gripper, surface_types, plane, deadline, anchors):
    """
    Return the surface postures (``postures.surface_postures``) of the convex regions.

    Every convex region's when ``surface_types`` is None, else those of these types; their
    reference axes anchored with ``anchors`` (``anchoring.Anchors``).
    """
    sampled = []
    for count, region in enumerate(graspable.regions):
        if count % CHECK_EVERY == 0:
            check_deadline(deadline, 'posture generation')
        if bool(region.convex) and (surface_types is None
                                    or SurfaceType(int(region.surface_type)) in surface_types):
            sampled.append((region, *surface_points(region, gripper, graspable.mesh,
                                                    graspable.torque_reference)))
    check_deadline(deadline, 'posture generation')
    if not sampled or not any(len(points) for _, points, _ in sampled):
        return []
    thickness = surface_thickness(graspable.scene,
                                  np.concatenate([points for _, points, _ in sampled]),
                                  np.concatenate([normals for _, _, normals in sampled]),
                                  deadline=deadline)
    postures = []
    start = 0
    for count, (region, points, normals) in enumerate(sampled):
        if count % CHECK_EVERY == 0:
            check_deadline(deadline, 'posture generation')
        stop = start + len(points)
        region, _ = anchored(region, None, graspable.mesh, anchors)
        postures.extend(surface_postures(region, gripper, points, normals,
                                         thickness[start:stop], plane, graspable.mesh))
        start = stop
    return postures


def _wrench_sets(contacts, frames, gripper, params, reference, torque_scale):
    """
    Return each contact pose's soft-finger wrench rows (w, 6), None where its pads fail.

    ``contacts``: ``poses.PoseContacts``; ``frames``: ``poses.PadFrames`` (the pads' x axes
    are the tangent frames, so the linearised friction cones turn with the object). One
    ``soft_finger_wrenches`` call for all poses (its rows are computed per contact).
    """
    keep = np.flatnonzero(contacts.usable).tolist()
    rows = [None] * len(contacts.rows)
    if not keep:
        return rows
    every = soft_finger_wrenches(
        contacts.centroid[keep].reshape(-1, 3), contacts.normal[keep].reshape(-1, 3),
        contacts.e_n[keep].ravel(), gripper.friction_coefficient, torque_scale,
        params.friction_edges, reference,
        tangents=frames.xs[contacts.rows[keep]].reshape(-1, 3))
    per = 2 * wrenches_per_contact(params.friction_edges)
    for j, k in enumerate(keep):
        rows[k] = every[j * per:(j + 1) * per].copy()
    return rows


def _score(posture, closed, i, patches, wrenches, gripper, params, epsilons=None, key=None):
    """
    Return the Grasp of a feasible candidate (rank set later), or None when it fails.

    ``wrenches``: its wrench rows (``_wrench_sets``). ``epsilons``: a dict shared by the
    candidates of one plan, ``key`` this one's ``PadFrames.key``: candidates with one key have the
    same wrench set up to the sign of the tangents, which for an even number of friction edges
    is the same set (the caller passes None otherwise), so the epsilon is computed once.
    """
    slices = contact_slices(2, wrenches_per_contact(params.friction_edges))
    if epsilons is not None and key in epsilons:
        value = epsilons[key]
    else:
        value = float(quality_module.metric_by_name(params.epsilon_metric)(wrenches, slices))
        if epsilons is not None:
            epsilons[key] = value
    if not value > 0.0 or value < params.min_quality:
        return None
    return Grasp(rank=0, position=closed.position[i].copy(),
                 rotation=posture.rotation.copy(), quality=value, opening_width=float(
                     closed.width[i]), surface_id=posture.surface_id,
                 surface_type=posture.surface_type, contacts=tuple(patches),
                 candidate_index=posture.index, wrenches=wrenches, slices=tuple(slices),
                 metric=params.epsilon_metric, epsilon=value,
                 ranking_metric=params.epsilon_metric,
                 pregrasp_distance=standoff_of(gripper, params))
