"""
Grasp planning entry point: decomposition, postures, collision, contact, quality, ranking.

``plan_grasps`` runs the grasping half of the paper (Sec. V-VI) on a prepared object
(``objects.GraspableObject``: the cleaned mesh, its quadric decomposition, its ray scene):

1. The object was decomposed into quadric regions when it was prepared.
2. Graspable regions (``regions.graspable_frames``): ellipsoids and elliptic cylinders that
   are convex (the paper), plus planes (an extension, see ``postures.py``), of the requested
   types, whose median largest principal curvature over the region's faces is at most
   ``max_curvature`` (Sec. V: "surfaces curved
   more than a threshold are skipped"). When planes are requested, regions of other types
   whose normals are coherent (``region_frames.patch_frame``) are planned on with plane postures
   (a scanned box face that the decomposition fitted with a nearly flat quadric); their
   grasps report the region's own type. When ellipsoids are requested, convex two-sheet
   hyperboloid and elliptic paraboloid regions that are not coherent enough for that get the
   plane postures in the frame tangent to their quadric at their centroid, where both
   principal curvatures are positive and at most ``max_curvature``
   (``postures.local_ellipsoid_frame``, an extension beyond the paper). When elliptic
   cylinders are requested, convex one-sheet hyperboloid regions that a pad sees as a
   cylinder (axial sag over half the pad width at most the indentation depth) get the 24
   cylinder postures about their axis (``postures.near_cylinder_frame``, an extension).
3. Candidate postures per region (``postures.py``: 24 per ellipsoid and per cylinder, plus up
   to 8 patch postures when the region's normals are coherent; up to 8 per plane and per
   local-ellipsoid region; 24 per near-cylinder region).
4. Each candidate is checked in this order; the first failing check counts its rejection:

   Each reason is a ``rejections.Rejection``; its value names the count.

   - ``rejected_opening``: the quadric's opening (twice the semi-axis along the closing axis)
     exceeds ``max_opening``; then, after closing the pads on the mesh (``collision.py``), the
     touch width exceeds ``max_opening`` or the width pressed by the indentation on both sides
     is below ``min_opening``.
   - ``rejected_stroke``: the touch width plus twice ``gripper.pregrasp_clearance`` exceeds
     ``max_opening``: the gripper cannot approach open wider than the object
     (``approach.stroke_ok``).
   - ``rejected_off_surface``: a pad's closing line misses the object, or its centre lands on
     a face of another region than the target (for planes: the pad on the plane).
   - ``rejected_collision``: a pad first touches another region than the target, and its
     centre only more than the indentation depth later (a bottle's shoulder beside a neck
     shorter than the pad is wide), or a finger (with the volume it sweeps while closing) or
     the palm (with its approach corridor) meets the mesh (python-fcl; geometry within the
     indentation depth of a pad face is the pad's intended soft contact, not a collision).
   - ``rejected_curvature``: the target's largest principal curvature at a pad's contact
     exceeds ``max_curvature`` (Sec. V: "target sharper than a threshold").
   - ``rejected_path``: the open gripper (width + 2 x ``pregrasp_clearance``) meets the object
     on its straight approach from the standoff (``approach.standoff_of``) to the grasp pose
     (``approach.path_collides``, fingers with their pads in full). Queried only where the
     grasp-pose check does not already imply it (``path_implied``: never for the presets).
   - ``rejected_quality``: a pad has no contact patch, or the epsilon of the grasp is zero
     (not force closure) or below ``min_quality``.

5. Contact patches of both pads pressed ``indentation_depth`` into the surface (``contact.py``:
   from the mesh by default, or analytically from the region's quadric), soft-finger wrench
   sets (``wrenches.py``) and the Ferrari-Canny epsilon (``quality.py``, L1 and L-infinity).
6. Ranking by the chosen metric, descending (``results.ranking_key``: ties at 1e-9 of the
   best quality, then by surface id and candidate index). Ranks are 1-based (1 = best).

Torque normalisation (``PlanResult.torque_scale``): torques are taken about the object's
``torque_reference`` (the volume centroid of a closed mesh, else the area centroid of its
surface) and divided by its ``torque_scale``, the largest distance from that point to a
vertex: GraspIt's convention, invariant under rigid motions of the object.

Everything is deterministic: same input, same output.
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core.decomposition.surfaces import principal_curvatures_at, SurfaceType
from quadgrasp_core.errors import check_deadline, Deadline, ParameterError
from quadgrasp_core.grasping import approach
from quadgrasp_core.grasping import contact as contact_module
from quadgrasp_core.grasping import quality as quality_module
from quadgrasp_core.grasping.contact.patches import e_n_field, usable_pairs
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.posture_generators import GRASPABLE_TYPES, region_postures
from quadgrasp_core.grasping.postures import surface_points, surface_postures
from quadgrasp_core.grasping.postures import surface_thickness
from quadgrasp_core.grasping.ranking import select_grasps
from quadgrasp_core.grasping.regions import CHECK_EVERY, graspable_frames
from quadgrasp_core.grasping.rejections import empty_counts, Rejection
from quadgrasp_core.grasping.results import Grasp, PlanResult, ranking_key
from quadgrasp_core.grasping.results import TIMING_KEYS
from quadgrasp_core.grasping.wrenches import contact_slices, soft_finger_wrenches
from quadgrasp_core.grasping.wrenches import wrenches_per_contact
from quadgrasp_core.gripper import DEFAULT_GRIPPER, Gripper, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Scene

_METRICS = {'l1': 'epsilon_l1', 'linf': 'epsilon_linf'}
# Resolution of the pad placement keys (``_pad_key``), metres and unit vector components: far
# below any geometric difference of two distinct placements, above the round-off of one
# placement computed along two paths.
PAD_KEY_STEP = 1e-12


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


def _d2_limits(region, point, d2):
    """Return where a cylinder region ends along ``d2`` from ``point`` (lo < 0 < hi) or None."""
    if SurfaceType(int(region.surface_type)) != SurfaceType.ELLIPTIC_CYLINDER:
        return None
    if not math.isfinite(float(region.length)) or float(region.length) <= 0.0:
        return None
    axis = np.asarray(region.rotation, dtype=np.float64)[:, 2]
    ends = np.asarray(region.center, dtype=np.float64) + np.outer(
        [-0.5 * region.length, 0.5 * region.length], axis)
    along = (ends - point) @ d2
    lo, hi = float(along.min()), float(along.max())
    if not lo < 0.0 < hi:
        return None
    return (lo, hi)


class _ContactModel:
    """Contact patches of both pads of feasible candidates, mesh-based or analytic."""

    def __init__(self, graspable, gripper, params, deadline=None):
        self.graspable = graspable
        self.deadline = deadline
        self.regions = graspable.regions
        self.labels = np.asarray(graspable.face_labels, dtype=np.int64)
        self.gripper = gripper
        self.params = params
        self.pad_size = (gripper.pad_width, gripper.pad_length)

    def _mesh_patches(self, centres, normals, xs):
        return self.graspable.mesh_contact.patches(
            centres, normals, xs, self.pad_size, self.gripper.indentation_depth,
            self.gripper.pad_stiffness, deadline=self.deadline)

    def patches(self, centres, normals, xs, points, faces):
        """
        Return one ContactPatch per pad.

        ``centres``, ``normals`` (into the object), ``xs``: (k, 3) pad face centres at first
        touch, metres; ``points`` (k, 3) metres where the pad centre rays hit the mesh (on the
        quadric's principal axis for the paper's postures: its tangent point); ``faces`` (k,)
        the faces hit there.
        """
        if self.params.contact_model == 'mesh':
            return self._mesh_patches(centres, normals, xs)
        result = [None] * len(centres)
        fallback = []
        for i in range(len(centres)):
            region = self.regions[int(self.labels[faces[i]])]
            surface_type = SurfaceType(int(region.surface_type))
            if surface_type not in GRASPABLE_TYPES or (
                    surface_type != SurfaceType.PLANE and not bool(region.convex)):
                fallback.append(i)
                continue
            k1, k2, d1, d2 = principal_curvatures_at(region, points[i][None])
            k1, k2 = float(np.ravel(k1)[0]), float(np.ravel(k2)[0])
            d1, d2 = np.asarray(d1).reshape(3), np.asarray(d2).reshape(3)
            if surface_type == SurfaceType.PLANE:
                k1 = k2 = 0.0
            if not (math.isfinite(k1) and math.isfinite(k2)) or k2 < 0.0:
                fallback.append(i)
                continue
            try:
                result[i] = contact_module.analytic_patch(
                    k1, k2, d1, d2, points[i], normals[i], centres[i], xs[i], self.pad_size,
                    self.gripper.indentation_depth, self.gripper.pad_stiffness,
                    d2_limits=_d2_limits(region, points[i], d2))
            except ParameterError:
                # The quadric's local frame does not suit the closed forms here (a direction
                # along the pad normal, say): integrate the mesh instead.
                fallback.append(i)
        if fallback:
            meshed = self._mesh_patches(centres[fallback], normals[fallback], xs[fallback])
            for i, patch in zip(fallback, meshed):
                result[i] = patch
        return result


def plan_grasps(scene, gripper, params=None, timeout=None):
    """
    Plan parallel-gripper grasps on a scene's target object (see the module docstring).

    The two stages in one call: ``evaluate_candidates`` (everything in the object's own
    frame, with the scene's support plane) and ``ranking.select_grasps`` (support plane,
    obstacles, approach, weight, ranking, distinct grasps). A cache that keeps the first
    stage's result answers a request that differs only in its pose context with the second
    stage alone.

    Parameters
    ----------
    scene : scene.Scene or objects.GraspableObject
        What to plan on (``Scene.of(graspable, support, obstacles)``); a bare object is the
        scene of that object alone. Its structures are built on first use and kept.
    gripper : gripper.Gripper
        The gripper (apply request overrides with ``Gripper.with_overrides`` first).
    params : PlanParams, optional
        Planner settings; default ``PlanParams()``.
    timeout : float, seconds, optional
        Time budget; ``PlanningTimeout`` is raised when it runs out. None: no limit.

    Returns
    -------
    PlanResult
        Grasps in the object's mesh frame.

    Raises
    ------
    ParameterError
        An argument has the wrong type or a parameter is out of range.
    PlanningTimeout
        The time budget ran out.

    """
    start = time.perf_counter()
    if isinstance(scene, GraspableObject):
        scene = Scene.of(scene)
    evaluated = evaluate_candidates(scene, gripper, params, timeout)
    remaining = None if timeout is None else max(timeout - (time.perf_counter() - start), 1e-9)
    return select_grasps(evaluated, gripper, params, remaining)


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
    labels = np.asarray(graspable.face_labels, dtype=np.int64)
    counts['surfaces_found'] = len(graspable.regions)

    # ---- postures, pad closing and collision filtering
    regions = graspable_frames(graspable, params.surface_types, params.max_curvature, gripper,
                               deadline)
    counts['surfaces_graspable'] = len(regions)
    postures = []
    plane = scene.support
    for region, frame in regions:
        check_deadline(deadline, 'posture generation')
        postures.extend(region_postures(region, frame, gripper, graspable.mesh, plane))
    if params.surface_postures:
        postures.extend(_surface_postures(graspable, gripper, params.surface_types, plane,
                                          deadline))
    counts['candidates_generated'] = len(postures)
    reference, torque_scale = graspable.torque_reference, graspable.torque_scale
    check_deadline(deadline, 'posture generation')

    def reject(posture, reason):
        counts[reason.value] += 1
        verdicts[(posture.surface_id, posture.index)] = reason.value

    d = gripper.indentation_depth
    candidates = []
    for posture in postures:
        if posture.nominal_opening is not None and (
                posture.nominal_opening > gripper.max_opening
                or posture.nominal_opening - 2.0 * d < gripper.min_opening):
            reject(posture, Rejection.OPENING)
        else:
            candidates.append(posture)
    feasible = []
    if candidates:
        geometry = graspable.geometry
        closed = geometry.close_pads(gripper, np.array([p.position for p in candidates]),
                                     np.array([p.rotation for p in candidates]),
                                     deadline=deadline, skip_unusable=True,
                                     edge_contact=[p.edge_contact for p in candidates],
                                     reaches=[np.nan if p.closing_reach is None
                                              else p.closing_reach for p in candidates])
        check_deadline(deadline, 'closing the pads on the mesh')
        standoff = approach.standoff_of(gripper, params)
        for i, posture in enumerate(candidates):
            check_deadline(deadline, 'collision checking')
            reason = _check_candidate(posture, closed, i, geometry, gripper, params,
                                      graspable.regions, labels, standoff)
            if reason is None:
                feasible.append((posture, i))
            else:
                reject(posture, reason)
    timings['postures'] = time.perf_counter() - start

    # ---- contact patches, wrench sets, quality
    stage = time.perf_counter()
    scored = []
    if feasible:
        contact_model = _ContactModel(graspable, gripper, params, deadline)
        pads = [_pad_frames(closed, i, posture.rotation) for posture, i in feasible]
        # Candidates that press the same pads on the same spots (a posture and the one
        # approaching from the opposite side, the pad rectangles turned half a turn about
        # their normals) share their contact patches: computed once.
        keys = [_pad_key(pad) for pad in pads]
        first = {}
        for k, key in enumerate(keys):
            first.setdefault(key, k)
        unique = sorted(first.values())
        computed = contact_model.patches(
            np.concatenate([pads[k]['centres'] for k in unique]),
            np.concatenate([pads[k]['normals'] for k in unique]),
            np.concatenate([pads[k]['xs'] for k in unique]),
            np.concatenate([pads[k]['points'] for k in unique]),
            np.concatenate([np.where(closed['center_face'][feasible[k][1]] >= 0,
                                     closed['center_face'][feasible[k][1]],
                                     closed['touch_face'][feasible[k][1]]) for k in unique]))
        slot = {k: j for j, k in enumerate(unique)}
        check_deadline(deadline, 'contact modelling')
        epsilons = {}
        pairs = [tuple(computed[2 * slot[first[key]]:2 * slot[first[key]] + 2]) for key in keys]
        rows = _wrench_sets(pairs, [pad['xs'] for pad in pads], gripper, params, reference,
                            torque_scale)
        for k, (posture, i) in enumerate(feasible):
            check_deadline(deadline, 'quality evaluation')
            grasp = None if rows[k] is None else _score(
                posture, closed, i, pairs[k], rows[k], gripper, params,
                epsilons if params.friction_edges % 2 == 0 else None, keys[k])
            if grasp is None:
                reject(posture, Rejection.QUALITY)
            else:
                scored.append(grasp)
    scored.sort(key=ranking_key([g.quality for g in scored]))
    counts['feasible'] = len(scored)
    for grasp in scored:
        verdicts[(grasp.surface_id, grasp.candidate_index)] = 'feasible'
    candidates = [dataclasses.replace(g, rank=rank) for rank, g in enumerate(scored, start=1)]
    timings['quality'] = time.perf_counter() - stage
    timings['total'] = time.perf_counter() - start
    return PlanResult(grasps=[], candidates=candidates, graspable=graspable,
                      graspable_regions=[region for region, _ in regions], counts=counts,
                      timings=timings, torque_scale=torque_scale, torque_reference=reference,
                      verdicts=verdicts, scene=scene)


def _surface_postures(graspable, gripper, surface_types, plane, deadline):
    """
    Return the surface postures (``postures.surface_postures``) of the convex regions.

    Every convex region's when ``surface_types`` is None, else those of these types.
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
        postures.extend(surface_postures(region, gripper, points, normals,
                                         thickness[start:stop], plane, graspable.mesh))
        start = stop
    return postures


def _check_candidate(posture, closed, i, geometry, gripper, params, regions, labels, standoff):
    """Return the ``Rejection`` of candidate ``i``, or None when it passes every check."""
    d = gripper.indentation_depth
    offsets = closed['offset'][i]
    centre_faces = closed['center_face'][i]
    if not np.all(np.isfinite(offsets)) or (not posture.edge_contact
                                            and np.any(centre_faces < 0)):
        return Rejection.OFF_SURFACE
    width = float(closed['width'][i])
    if width > gripper.max_opening or width - 2.0 * d < gripper.min_opening:
        return Rejection.OPENING
    if not approach.stroke_ok(width, gripper, gripper.pregrasp_clearance):
        return Rejection.STROKE
    if not posture.any_region:
        reason = _target_rejection(posture, closed, i, labels, d)
        if reason is not None:
            return reason
    position = closed['position'][i]
    rotation = posture.rotation
    if posture.both_pads_on_target:
        region = regions[posture.surface_id]
        points = _centre_hits(closed, i, rotation)
        k1 = np.asarray(principal_curvatures_at(region, points)[0], dtype=np.float64)
        if not np.all(np.isfinite(k1)) or np.any(k1 > params.max_curvature):
            return Rejection.CURVATURE
    if geometry.collides(gripper, position, rotation, width, clearance=d,
                         approach_length=geometry.diagonal):
        return Rejection.COLLISION
    if not path_implied(gripper, width) and approach.path_collides(
            geometry.box_collides, gripper, position, rotation, width,
            clearance=gripper.pregrasp_clearance, standoff=standoff, include_palm=False):
        return Rejection.PATH
    return None


def _target_rejection(posture, closed, i, labels, d):
    """
    Return the ``Rejection`` of candidate ``i`` whose pads leave its target region, or None.

    The pads that must land on the target (``both_pads_on_target``): a support posture's
    first touch (its pad centres may pass above a low object); otherwise the pad centres,
    and a pad that first touches another surface more than the indentation ``d`` before its
    centre touches would press on that surface instead (a shoulder beside a short neck).
    """
    pads = (0, 1) if posture.both_pads_on_target else (0,)
    target = posture.surface_id
    if posture.edge_contact:
        if any(labels[closed['touch_face'][i, pad]] != target for pad in pads):
            return Rejection.OFF_SURFACE
        return None
    for pad in pads:
        if closed['center_gap'][i, pad] > d and labels[closed['touch_face'][i, pad]] != target:
            return Rejection.COLLISION
    if any(labels[closed['center_face'][i, pad]] != target for pad in pads):
        return Rejection.OFF_SURFACE
    return None


def path_implied(gripper, width):
    """
    Return True when the grasp-pose collision check already proves the approach path free.

    The grasp-pose check (``collision.ObjectGeometry.collides`` with the pad layer
    ``indentation_depth`` left out and a palm corridor of the mesh diagonal) tests the fingers
    swept from ``max_opening`` to ``width`` and the palm's cross-section from the palm face
    back over ``palm_thickness + diagonal``. The open gripper on its path
    (``approach.approach_path_boxes``, opening ``o = width + 2 pregrasp_clearance <= max_opening``
    after the stroke check) lies inside those boxes, or where no part of the object can be,
    when

    - ``pregrasp_clearance >= indentation_depth``: at the grasp pose the open fingers
      (y from o/2 outwards) lie inside the swept finger boxes (y from width/2 + depth out to
      max_opening/2 + finger_thickness); the soft-layer allowance of the grasp pose is not
      needed on the path, where the pads must not touch at all, because the open gripper is
      wider by the clearance;
    - the open fingers' cross-section (x within finger_width/2, |y| up to
      o/2 + finger_thickness) lies inside the palm's (palm_depth/2, palm_width/2): behind the
      palm face the fingers' sweep is inside the palm corridor.

    Beyond the corridor no object point can lie: both pads touched the object within
    z in [-pad_length/2, pad_length/2] of the grasp centre and no two points of the object are
    more than the diagonal apart, so every object point has z >= -pad_length/2 - diagonal,
    while the corridor ends at pad_length/2 - finger_depth - palm_thickness - diagonal, below
    that because ``finger_depth >= pad_length`` (``Gripper``). That is also why the palm's
    own path box (the palm's cross-section over ``palm_thickness + standoff``) never needs a
    query: it lies inside the corridor or beyond the object.
    """
    if gripper.pregrasp_clearance < gripper.indentation_depth:
        return False
    opening = min(width + 2.0 * gripper.pregrasp_clearance, gripper.max_opening)
    return (gripper.finger_width <= gripper.palm_depth
            and 0.5 * opening + gripper.finger_thickness <= 0.5 * gripper.palm_width)


def _centre_hits(closed, i, rotation):
    """
    Return (2, 3) metres: where the pad centre rays of candidate ``i`` hit the mesh.

    A pad whose centre ray misses (a support posture touching with the lower part of its pad)
    gives the point where it first touches instead.
    """
    width = float(closed['width'][i])
    y_axis = rotation[:, 1]
    gaps = closed['center_gap'][i]
    missed = ~np.isfinite(gaps)
    gaps = np.where(missed, 0.0, gaps)
    position = closed['position'][i]
    points = np.array([position + (-0.5 * width + gaps[0]) * y_axis,
                       position + (0.5 * width - gaps[1]) * y_axis])
    points[missed] = closed['touch_point'][i][missed]
    return points


def _pad_frames(closed, i, rotation):
    """Return the pad face centres, inward normals, x axes and centre hits (2, 3) of ``i``."""
    width = float(closed['width'][i])
    position = closed['position'][i]
    x_axis, y_axis = rotation[:, 0], rotation[:, 1]
    return {'centres': np.array([position - 0.5 * width * y_axis,
                                 position + 0.5 * width * y_axis]),
            'normals': np.array([y_axis, -y_axis]),
            'xs': np.array([x_axis, x_axis]),
            'points': _centre_hits(closed, i, rotation)}


def _pad_key(pad):
    """
    Return a hashable key of a candidate's pad placement (``_pad_frames``).

    Pad centres, normals and centre hits rounded to ``PAD_KEY_STEP``, the x axes up to their
    sign: two candidates with one key press the same pad rectangles on the same spots.
    """
    xs = np.array(pad['xs'], dtype=np.float64)
    for row in xs:
        if row[np.argmax(np.abs(row))] < 0.0:
            row *= -1.0
    points = np.ravel(pad['points'])
    values = np.concatenate([np.ravel(pad['centres']), np.ravel(pad['normals']), xs.ravel(),
                             np.nan_to_num(points, nan=0.0, posinf=0.0, neginf=0.0)])
    return (tuple(np.round(values / PAD_KEY_STEP).astype(np.int64).tolist()),
            tuple(np.isfinite(points).tolist()))


def _wrench_sets(pairs, xs, gripper, params, reference, torque_scale):
    """
    Return each candidate's soft-finger wrench rows (w, 6), or None when its contacts fail.

    ``pairs``: per candidate the two pad patches; ``xs``: per candidate (2, 3) the pads' x
    axes (tangent frames from the gripper's x axis, so the linearised friction cones turn with
    the object: rigid-motion invariance of the quality). A candidate fails when a patch is not
    in contact, has no area, or a non-finite or non-positive e_n. One
    ``soft_finger_wrenches`` call for all candidates (its rows are computed per contact).
    """
    field = e_n_field(params.e_n_model)
    e_n = np.array([getattr(p, field) for pair in pairs for p in pair],
                   dtype=np.float64).reshape(-1, 2)
    keep = np.flatnonzero(usable_pairs([p.in_contact for pair in pairs for p in pair],
                                       [p.area for pair in pairs for p in pair], e_n)).tolist()
    rows = [None] * len(pairs)
    if not keep:
        return rows
    every = soft_finger_wrenches(
        np.array([p.centroid for k in keep for p in pairs[k]]),
        np.array([p.normal for k in keep for p in pairs[k]]), e_n[keep].ravel(),
        gripper.friction_coefficient, torque_scale, params.friction_edges, reference,
        tangents=np.concatenate([xs[k] for k in keep]))
    per = 2 * wrenches_per_contact(params.friction_edges)
    for j, k in enumerate(keep):
        rows[k] = every[j * per:(j + 1) * per].copy()
    return rows


def _score(posture, closed, i, patches, wrenches, gripper, params, epsilons=None, key=None):
    """
    Return the Grasp of a feasible candidate (rank set later), or None when it fails.

    ``wrenches``: its wrench rows (``_wrench_sets``). ``epsilons``: a dict shared by the
    candidates of one plan, ``key`` this one's ``_pad_key``: candidates with one key have the
    same wrench set up to the sign of the tangents, which for an even number of friction edges
    is the same set (the caller passes None otherwise), so the epsilon is computed once.
    """
    slices = contact_slices(2, wrenches_per_contact(params.friction_edges))
    if epsilons is not None and key in epsilons:
        value = epsilons[key]
    else:
        value = float(getattr(quality_module, _METRICS[params.epsilon_metric])(wrenches, slices))
        if epsilons is not None:
            epsilons[key] = value
    if not value > 0.0 or value < params.min_quality:
        return None
    return Grasp(rank=0, position=closed['position'][i].copy(),
                 rotation=posture.rotation.copy(), quality=value, opening_width=float(
                     closed['width'][i]), surface_id=posture.surface_id,
                 surface_type=posture.surface_type, contacts=tuple(patches),
                 candidate_index=posture.index, wrenches=wrenches, slices=tuple(slices),
                 metric=params.epsilon_metric, epsilon=value,
                 ranking_metric=params.epsilon_metric,
                 pregrasp_distance=approach.standoff_of(gripper, params))
