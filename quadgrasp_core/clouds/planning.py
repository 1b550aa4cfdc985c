"""
Grasps from a point cloud: segment it, complete every object, plan per object in clutter.

``plan_cloud`` is the cloud's counterpart of ``grasping.planner.plan_grasps``. Every segmented
object is completed (``completion``); each wanted one is prepared as a ``GraspableObject`` in
the cloud frame (decomposed; the others are not), and its scene holds the support plane and,
as obstacles, every other object's cautious solid and footprint prism
(``neighbour_obstacles``), so no gripper part meets the table or a neighbour (seen, or unseen
behind or under what was seen). Each contact of a grasp
lies on seen surface (observed), on a quadric's prediction of the hidden side (predicted) or on
the shadow (the unseen space bounded by the footprint prism: the real surface lies at or
before it along the closing direction). A candidate with both contacts on the shadow is
dropped before the selection: nothing says the object is there; so is one with a contact on
seen surface that does not face its pad (``facing``: the measured normals lie outside the
friction cone). The selection (robustness, distinct grasps) returns ``CANDIDATE_FACTOR``
times ``max_grasps`` of the rest; they are re-ranked by quality times the mean
``PROVENANCE_WEIGHTS`` of their two contacts (ties in the selection's order) and cut to
``max_grasps``, so observed contact comes first.
"""

import dataclasses
import itertools
import time

import numpy as np
from quadgrasp_core.clouds.completion import complete, CompletionParams
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.clouds.segmentation import lap, segment_cloud, SegmentationParams
from quadgrasp_core.errors import CloudError, Deadline, deadline_scope, MeshError, ParameterError
from quadgrasp_core.grasping.candidates.evaluate import evaluate_candidates
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.selection.ranking import select_grasps
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Obstacle, Scene
from quadgrasp_core.tolerances import FACING_DISTANCE, FACING_EDGE_ON_DEGREES
from quadgrasp_core.tolerances import FACING_NORMAL_RADIUS, FACING_SLACK_DEGREES
from scipy.spatial import cKDTree

#: The object selection of ``plan_cloud`` that asks for every segmented object.
ALL_OBJECTS = 'all'
# Weight of a contact in the ranking by where it lies: seen, predicted by a quadric, shadow.
PROVENANCE_WEIGHTS = (1.0, 0.75, 0.5)
# Scores equal to this many decimals are ties (kept in the selection's order).
SCORE_DIGITS = 9
# The selection returns this many times max_grasps for the re-ranking by provenance (the
# candidates on the shadow or not facing their pads are dropped before it).
CANDIDATE_FACTOR = 2
# A contact is observed when a seen point lies within this distance (m) of its pressure
# centroid, beyond twice the indentation (the centroid lies on the pad plane at first touch).
OBSERVED_DISTANCE = 0.006
# A level push (within FACING_EDGE_ON_DEGREES of the support plane) on seen points that reach
# less than this (m) above the plane, twice the normals' neighbourhood radius, is not judged by
# their normals (``facing``): on so thin an object each neighbourhood spans its top and sides.
THIN_HEIGHT = 2.0 * FACING_NORMAL_RADIUS
#: Keys of ``CloudPlan.timings`` (seconds), besides the segmentation's (``segment_*``).
TIMING_KEYS = ('segment', 'complete', 'prepare', 'plan', 'total')


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectPlan:
    """
    The grasps of one segmented object.

    Attributes
    ----------
    object : segmentation.CloudObject
        The object (its ``id``, points, centroid, bounds).
    completed : completion.CompletedObject
        Its closed surface.
    result : grasping.results.PlanResult or None
        The plan (grasps in the cloud frame, re-ranked as the module docstring says); None
        when it failed (``error`` says why).
    observed : (k,) float64
        Per grasp of ``result.grasps``, the fraction of its two contacts on seen surface.
    shadow : (k,) float64
        ... and on the shadow (neither seen nor predicted by a quadric).
    error : str
        Why the object got no plan ('' when it did).

    """

    object: object  # noqa: A003 (the segmented object)
    completed: object
    result: object
    observed: np.ndarray
    shadow: np.ndarray
    error: str = ''

    @property
    def grasps(self):
        """Return the ranked grasps, an empty list when the plan failed."""
        return [] if self.result is None else self.result.grasps


@dataclasses.dataclass(frozen=True, eq=False)
class CloudPlan:
    """
    The result of ``plan_cloud``.

    Attributes
    ----------
    segmented : segmentation.SegmentedScene
        The support plane and the objects found.
    plans : list of ObjectPlan
        One per planned object, in object id order.
    timings : dict of str to float
        ``TIMING_KEYS`` and the segmentation's stages as ``segment_<stage>``, seconds.

    """

    segmented: object
    plans: list
    timings: dict

    @property
    def support(self):
        """Return the support plane (``scene.SupportPlane``)."""
        return self.segmented.support


def select_objects(objects, selection):
    """
    Return the ids of the objects to plan for.

    ``selection`` is ``ALL_OBJECTS`` (or None), an object id (int), or a point ((3,) float, m, in
    the cloud frame: the object whose points come nearest to it).
    """
    if selection is None or (isinstance(selection, str) and selection == ALL_OBJECTS):
        return [item.id for item in objects]
    if isinstance(selection, (int, np.integer)) and not isinstance(selection, bool):
        if not 0 <= selection < len(objects):
            raise CloudError(f'object {selection} asked for, but {len(objects)} objects were '
                             f'found (ids 0-{len(objects) - 1}, nearest to the sensor first)')
        return [int(selection)]
    try:
        point = np.asarray(selection, dtype=np.float64)
    except (TypeError, ValueError):
        point = None
    if point is None or point.shape != (3,) or not np.isfinite(point).all():
        raise ParameterError(f"object selection must be 'all', an object id or a point "
                             f'(x, y, z in metres), got {selection!r}')
    distances = [float(np.min(np.linalg.norm(item.points - point, axis=1))) for item in objects]
    return [objects[int(np.argmin(distances))].id]


def plan_cloud(cloud, gripper, params=None, segmentation=None, completion=None,
               selection=ALL_OBJECTS, support=None, timeout=None, one_object=False):
    """
    Plan grasps for the objects of a point cloud.

    Parameters
    ----------
    cloud : PointCloud
        The cloud (cloud frame, metres) and its viewpoint.
    gripper : gripper.Gripper
        The gripper (with the request's overrides applied).
    params : grasping.params.PlanParams, optional
        Planner settings (in the cloud frame); default ``PlanParams()``.
    segmentation : segmentation.SegmentationParams, optional
        Scene understanding settings; default ``SegmentationParams()``.
    completion : completion.CompletionParams, optional
        Completion settings; default ``CompletionParams()``.
    selection : 'all', int or (3,) float
        Which objects to plan for (``select_objects``).
    support : scene.SupportPlane, optional
        The support plane when known (else found in the cloud).
    timeout : float, seconds, optional
        Budget of the whole call, segmentation included; ``PlanningTimeout`` when it runs out.
    one_object : bool
        The cloud is one object's cluster (``segment_cloud``'s ``one_object``).

    Raises
    ------
    CloudError
        The cloud is unusable (see ``segment_cloud``) or the selection names no object.
    PlanningTimeout
        The budget ran out.

    """
    start = time.perf_counter()
    if not isinstance(cloud, PointCloud):
        raise ParameterError(f'cloud must be a clouds.PointCloud, got {type(cloud).__name__}')
    params = PlanParams() if params is None else params
    segmentation = SegmentationParams() if segmentation is None else segmentation
    completion = CompletionParams() if completion is None else completion
    deadline = Deadline(start + timeout if timeout is not None else float('inf'),
                        budget=timeout)
    timings = {}
    with deadline_scope(deadline):
        segmented = segment_cloud(cloud, segmentation, support, one_object)
        deadline.check('segmentation')
        clock = lap(timings, 'segment', start)
        wanted = select_objects(segmented.objects, selection)
        completed = [complete(item.points, cloud.viewpoint, segmented.support, completion)
                     for item in segmented.objects]
        deadline.check('completion')
        clock = lap(timings, 'complete', clock)
        graspables = [_prepared(item, done) if index in wanted else None
                      for index, (item, done) in enumerate(zip(segmented.objects, completed))]
        obstacles = [neighbour_obstacles(done) for done in completed]
        clock = lap(timings, 'prepare', clock)
        plans = []
        for index in wanted:
            plans.append(_object_plan(segmented, completed, graspables, obstacles, index,
                                      gripper, params, deadline))
        lap(timings, 'plan', clock)
    timings.update({f'segment_{key}': value for key, value in segmented.timings.items()})
    timings['total'] = time.perf_counter() - start
    return CloudPlan(segmented, plans, timings)


def _prepared(item, completed):
    try:
        return GraspableObject.from_mesh(completed.vertices, completed.faces,
                                         name=f'object {item.id}')
    except MeshError as error:
        return error


def neighbour_obstacles(completed):
    """
    Return the obstacles an object is to the grasps of its neighbours (list of Obstacle).

    Its cautious solid (``CompletedObject.occupied``: the unseen space behind it occupied down
    to the plane) and its footprint prism (what lies under its seen part, also where another
    object hides it).
    """
    meshes = [(completed.occupied, completed.faces)]
    if completed.footprint is not None:
        meshes.append(completed.footprint)
    out = []
    for vertices, faces in meshes:
        try:
            out.append(Obstacle(vertices, faces))
        except ParameterError:
            continue
    return out


def _object_plan(segmented, completed, graspables, obstacles, index, gripper, params,
                 deadline):
    item = segmented.objects[index]
    graspable = graspables[index]
    if isinstance(graspable, MeshError):
        return ObjectPlan(item, completed[index], None, np.zeros(0), np.zeros(0),
                          f'its completed surface is unusable: {graspable}')
    others = [o for i, items in enumerate(obstacles) if i != index for o in items]
    scene = Scene((graspable,), segmented.support, obstacles=others)
    wider = dataclasses.replace(params, max_grasps=params.max_grasps * CANDIDATE_FACTOR)
    evaluated = evaluate_candidates(scene, gripper, wider, _remaining(deadline))
    candidates = evaluated.candidates
    observed, shadow = _provenance(candidates, item.tree, completed[index].predicted_points,
                                   gripper)
    # Normals on neighbourhoods of the contact's scale, not the segmentation's.
    normals = (dataclasses.replace(item, normal_radius=FACING_NORMAL_RADIUS).normals
               if candidates else np.zeros((0, 3)))
    kept = (shadow < 1.0) & facing(candidates, item.points, normals,
                                   gripper.friction_coefficient, item.tree, segmented.support)
    result = select_grasps(dataclasses.replace(evaluated, candidates=[
        c for c, keep in zip(candidates, kept) if keep]), gripper, wider, _remaining(deadline))
    # The plan keeps every candidate of the object, those dropped here included.
    result = dataclasses.replace(result, candidates=candidates)
    # A grasp has its candidate's contacts: its provenance is the candidate's.
    where = {(c.surface_id, c.candidate_index): k for k, c in enumerate(candidates)}
    rows = np.array([where[(g.surface_id, g.candidate_index)] for g in result.grasps],
                    dtype=np.int64)
    result, order = rerank(result, observed[rows], shadow[rows], params.max_grasps)
    observed, shadow = observed[rows], shadow[rows]
    return ObjectPlan(item, completed[index], result, observed[order], shadow[order])


def _remaining(deadline):
    """Return the seconds left before ``deadline`` (None: no limit)."""
    if deadline.end == float('inf'):
        return None
    return max(deadline.end - time.perf_counter(), 1e-9)


def _provenance(grasps, tree, predicted, gripper):
    """
    Return per grasp the fractions of its contacts observed and on the shadow.

    A contact is observed within reach of a seen point (``tree``: their ``cKDTree``),
    predicted within reach of a back vertex a quadric placed, else on the shadow.
    """
    if not grasps:
        return np.zeros(0), np.zeros(0)
    centroids = _contact_arrays(grasps, 'centroid')
    reach = 2.0 * gripper.indentation_depth + OBSERVED_DISTANCE
    seen = (tree.query(centroids)[0] <= reach).reshape(len(grasps), -1)
    if len(predicted):
        hidden = (cKDTree(predicted).query(centroids)[0] <= reach).reshape(len(grasps), -1)
    else:
        hidden = np.zeros_like(seen)
    return seen.mean(axis=1), (~(seen | hidden)).mean(axis=1)


def _contact_arrays(grasps, field):
    """Return (2 k, 3) float64: ``field`` of the two contacts of every grasp, grasp by grasp."""
    return np.array([[getattr(c, field) for c in grasp.contacts] for grasp in grasps],
                    dtype=np.float64).reshape(-1, 3)


def facing(grasps, points, normals, friction, tree=None, support=None):
    """
    Return per grasp whether the seen surface at its contacts faces the pads, (k,) bool.

    A contact is checked when seen points lie within ``FACING_DISTANCE`` of its pressure
    centroid: the mean of their normals ((n, 3) unit, towards the viewpoint, so out of the
    object; the planner estimates them on ``FACING_NORMAL_RADIUS`` neighbourhoods) must lie
    within the friction cone of the pad's push (half-angle arctan of ``friction``) plus
    ``FACING_SLACK_DEGREES``. Else the pad meets a face or an edge that is
    not where the completed surface put it (a can's rim taken round by the smoothing and the
    fitted quadric): the object slides or turns as the fingers close. Seen points whose normal
    lies within ``FACING_EDGE_ON_DEGREES`` of perpendicular to the push are left out (a face
    the pad slides along: the top beside a pad on a flat object's unseen side). Contacts with
    no other seen point that near (predicted, shadow, or beside the seen part) pass. ``tree``:
    the ``cKDTree`` of ``points`` when at hand. ``support`` (``scene.SupportPlane``, optional):
    a push within ``FACING_EDGE_ON_DEGREES`` of level whose seen points all lie less than
    ``THIN_HEIGHT`` above the plane passes too. A flat object's neighbourhoods of
    ``FACING_NORMAL_RADIUS`` then span its whole thickness, and their normals blend its top
    with the upright side the pad presses (a 10 mm blade's sides, within 30 degrees of
    level, read 50-60 degrees off it): the completion's upright walls are the better estimate.
    """
    if not grasps:
        return np.zeros(0, dtype=bool)
    centroids = _contact_arrays(grasps, 'centroid')
    pushes = _contact_arrays(grasps, 'normal')
    limit = np.cos(np.arctan(friction) + np.radians(FACING_SLACK_DEGREES))
    edge_on = np.sin(np.radians(FACING_EDGE_ON_DEGREES))
    tree = cKDTree(points) if tree is None else tree
    ok = np.ones(len(centroids), dtype=bool)
    rows = np.flatnonzero(np.isfinite(centroids).all(axis=1))
    # Unsorted, as a single point's query returns them (the sums keep their order).
    balls = tree.query_ball_point(centroids[rows], FACING_DISTANCE, return_sorted=False)
    counts = np.fromiter(map(len, balls), dtype=np.intp, count=len(balls))
    near = np.fromiter(itertools.chain.from_iterable(balls), dtype=np.intp,
                       count=int(counts.sum()))
    owner = np.repeat(np.arange(len(rows)), counts)
    push = pushes[rows]
    # Faces the pad slides along (seen edge-on from it) say nothing of the one it presses.
    kept = np.abs(np.einsum('ij,ij->i', normals[near], push[owner])) >= edge_on
    near, owner = near[kept], owner[kept]
    # The contacts left with points, each a segment of them in their order.
    judged = np.flatnonzero(np.bincount(owner, minlength=len(rows)))
    if not len(judged):
        return ok.reshape(len(grasps), -1).all(axis=1)
    starts = np.searchsorted(owner, judged)
    valid = np.ones(len(judged), dtype=bool)
    if support is not None:
        level = np.abs(push[judged] @ support.normal_vector) <= edge_on
        heights = np.maximum.reduceat(support.signed_distances(points[near]), starts)
        valid = ~(level & (heights < THIN_HEIGHT))
    outward = np.add.reduceat(normals[near], starts, axis=0)
    length = np.linalg.norm(outward, axis=1)
    # Normals that cancel out (a thin edge seen from both sides) face no pad.
    facing_pad = (length > 0.0) & (
        -np.einsum('ij,ij->i', push[judged], outward) >= limit * length)
    ok[rows[judged[valid]]] = facing_pad[valid]
    return ok.reshape(len(grasps), -1).all(axis=1)


def rerank(result, observed, shadow, count, facing_pads=None):
    """
    Return the plan with its best ``count`` grasps in the module docstring's order.

    ``observed`` and ``shadow`` are (k,) float64 fractions of each grasp's contacts on seen
    surface and on the shadow; ``facing_pads`` (k,) bool (``facing``; default all True) drops
    the grasps whose seen contacts do not face their pads. Returns ``(result, order)``: the
    plan with its grasps re-ranked (ranks 1, 2, ...) and the (count,) int indices into the
    grasps given.
    """
    if not result.grasps:
        return result, np.zeros(0, dtype=int)
    seen, hidden, unseen = PROVENANCE_WEIGHTS
    weights = seen * observed + unseen * shadow + hidden * (1.0 - observed - shadow)
    scores = np.array([g.quality for g in result.grasps]) * weights
    kept = shadow < 1.0
    if facing_pads is not None:
        kept &= np.asarray(facing_pads, dtype=bool)
    kept = np.flatnonzero(kept)
    # Equal scores keep the selection's order (its ties are broken there).
    order = sorted(kept, key=lambda i: (-round(float(scores[i]), SCORE_DIGITS), i))[:count]
    grasps = [dataclasses.replace(result.grasps[i], rank=rank + 1)
              for rank, i in enumerate(order)]
    return dataclasses.replace(result, grasps=grasps), np.array(order, dtype=int)
