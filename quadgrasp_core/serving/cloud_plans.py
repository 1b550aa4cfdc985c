"""
A plan request on a point cloud, served.

``serve_cloud`` turns a ``PlanRequest`` (its settings, overrides and budget) and a
``CloudInput`` into a ``PlanOutcome``.

The cloud is in the request's frame, so are the grasps (no mesh pose). Every planned object's
grasps are ranked within the object (rank 1 is each object's best) and listed object by
object, nearest to the sensor first; ``PlanOutcome.object_ids`` gives the object of each. A
support plane of the request is used as given; the node's ``support_plane`` and ``gravity``
parameters are for meshes and are not (the cloud's plane is found in it, gravity is against
its normal unless the request sends one).
"""

import dataclasses
import time

import numpy as np
from quadgrasp_core.clouds.planning import ALL_OBJECTS, plan_cloud
from quadgrasp_core.clouds.points import MAX_POINTS, PointCloud
from quadgrasp_core.errors import PlanningTimeout
from quadgrasp_core.serving.context import request_deadline, request_plan
from quadgrasp_core.serving.requests import Outcome, PlanOutcome, record_failure


@dataclasses.dataclass(frozen=True, eq=False)
class CloudInput:
    """
    The cloud of a request.

    Attributes
    ----------
    points : (n, 3) or (h, w, 3) float64, m, or None
        In the request's frame; NaN where the sensor had no return. None (as the adapter
        reads a request without a cloud): no cloud, to be filled in before serving.
    viewpoint : (3,) float64, m
        The sensor origin in that frame.
    selection : 'all', int or (3,) float64
        Every object, an object index (nearest to the sensor first) or the object nearest a
        point (m).
    one_object : bool
        The points are one object's cluster (``clouds.segmentation.segment_cloud``).

    """

    points: np.ndarray
    viewpoint: np.ndarray
    selection: object = ALL_OBJECTS
    one_object: bool = False


def serve_cloud(request, cloud, settings, max_points=MAX_POINTS):
    """
    Serve one cloud request; never raises.

    Returns a ``PlanOutcome``: grasps in the request's frame, ``object_ids`` and
    ``objects_found`` filled.
    """
    start = time.perf_counter()
    outcome = PlanOutcome(Outcome.INTERNAL_ERROR, '', label='cloud')
    try:
        _serve(request, cloud, settings, max_points, outcome)
    except Exception as exc:  # every failure becomes a code (requests.record_failure)
        record_failure(outcome, exc, 'send a larger timeout (or raise default_timeout)')
    outcome.time_total = time.perf_counter() - start
    return outcome


def _serve(request, cloud, settings, max_points, outcome):
    # Gravity against the cloud's support plane (found or given) unless the request sends one.
    gripper, params, context = request_plan(request, settings, gravity_from_settings=False)
    outcome.gripper, outcome.e_n_model = gripper, params.e_n_model
    points = PointCloud.from_array(cloud.points, cloud.viewpoint, max_points)
    outcome.label = f'cloud of {len(points)} points'
    support = context.support if request.support_plane is not None else None
    budget, deadline = request_deadline(request, settings)
    remaining = deadline - time.monotonic()
    if remaining <= 0.0:
        raise PlanningTimeout(f'the {budget:g} s budget ran out before the cloud was read')
    planned = plan_cloud(points, gripper, params, selection=cloud.selection, support=support,
                         timeout=remaining, one_object=cloud.one_object)
    grasps, ids, counts = [], [], {}
    for plan in planned.plans:
        grasps.extend(plan.grasps)
        ids.extend([plan.object.id] * len(plan.grasps))
        if plan.result is not None:
            for key, value in plan.result.counts.items():
                counts[key] = counts.get(key, 0) + int(value)
    outcome.objects_found = len(planned.segmented.objects)
    outcome.object_ids = np.array(ids, dtype=np.int64)
    outcome.cloud_plan = planned
    first = next((plan.result for plan in planned.plans if plan.result is not None), None)
    if first is not None:
        outcome.result = dataclasses.replace(first, grasps=grasps, counts=counts)
    outcome.n_faces = sum(len(plan.completed.faces) for plan in planned.plans)
    if grasps:
        outcome.code = Outcome.SUCCESS
        outcome.message = (f'{len(grasps)} grasps for {len(planned.plans)} of '
                           f'{outcome.objects_found} objects')
    else:
        outcome.code = Outcome.NO_FEASIBLE_GRASP
        outcome.message = (f'no feasible grasp on the {len(planned.plans)} objects planned of '
                           f'{outcome.objects_found} found; ' + '; '.join(
                               f'object {p.object.id}: {p.error or "no candidate held"}'
                               for p in planned.plans))
