"""
A request's execution context brought into the mesh frame the planner works in (no ROS).

``mesh_frame_context(request, settings)`` turns the support plane, approach direction and
gravity of a ``PlanRequest`` (in its header frame; the node's settings where the request has
none) into the mesh frame with the request's mesh pose, rounded to ``CONTEXT_DIGITS`` so that
one context under another pose (a turn about gravity, a translation) gives equal values: a
selection cache hit. It returns the ``PlanParams`` changes and the scene's support plane;
``request_plan`` the gripper and ``PlanParams`` a request plans with, ``request_deadline``
its budget.
"""

import dataclasses
import time

import numpy as np
from quadgrasp_core.scene import SupportPlane

# Decimals of the mesh-frame directions of a request's context (unit vectors): 1e-12 is far
# below any physical effect and above the round-off of turning them by the mesh pose.
CONTEXT_DIGITS = 12
# Seconds of a request's budget kept for answering after the work (building the response,
# logging, the executor's hand-over): the work's own deadline is this much earlier (at most
# half the budget).
RESPONSE_RESERVE = 0.01


@dataclasses.dataclass(frozen=True)
class MeshFrameContext:
    """
    A request's context in the mesh frame.

    Attributes
    ----------
    changes : dict of str to object
        ``PlanParams`` fields to replace (approach, gravity, mass, metric, ...).
    support : scene.SupportPlane or None
        The support plane of the request's scene, mesh frame.

    """

    changes: dict
    support: object


def mesh_frame_context(request, settings):
    """
    Return the ``MeshFrameContext`` of a request (``serving.requests.PlanRequest``).

    ``settings``: ``serving.parameters.Settings`` (its ``support_plane``, ``approach_direction``
    and ``gravity`` apply where the request has none). The obstacles already come in the mesh
    frame (``PlanRequest.obstacles``).
    """
    rotation = np.asarray(request.rotation, dtype=np.float64)
    translation = np.asarray(request.translation, dtype=np.float64)

    def in_mesh_frame(vector):
        return tuple(np.round(rotation.T @ np.asarray(vector, float), CONTEXT_DIGITS) + 0.0)

    changes = {}
    plane = settings.support_plane if request.support_plane is None else request.support_plane
    support = None
    if plane is not None:
        moved = plane.expressed_in(translation, rotation)
        support = SupportPlane.from_coefficients(
            np.round(moved.coefficients, CONTEXT_DIGITS) + 0.0)
    approach = request.approach_direction or settings.approach_direction
    if approach is not None:
        changes['approach_direction'] = in_mesh_frame(approach)
    if request.max_approach_angle is not None:
        changes['max_approach_angle'] = request.max_approach_angle
    if request.gravity is not None:
        changes['gravity'] = in_mesh_frame(request.gravity)
    elif plane is None:
        changes['gravity'] = in_mesh_frame(settings.gravity)
    if request.mass is not None:
        changes['mass'] = request.mass
    if request.center_of_mass is not None:
        changes['center_of_mass'] = request.center_of_mass
    if request.metric is not None:
        changes['metric'] = request.metric
    return MeshFrameContext(changes, support)


def request_plan(request, settings, gravity_from_settings=True):
    """
    Return ``(gripper, params, context)`` of a request: what it plans with.

    The settings' gripper with the request's overrides, the settings' ``PlanParams`` with the
    request's ``max_grasps``, ``min_quality``, ``surface_types`` and mesh-frame context
    (``mesh_frame_context``), and that context. ``gravity_from_settings`` False (a cloud, whose
    plane is found in it): a request without gravity gets none from the settings, so gravity
    is against the support plane.
    """
    gripper = settings.gripper.with_overrides(**request.gripper_overrides)
    changes = {}
    if request.max_grasps > 0:
        changes['max_grasps'] = int(request.max_grasps)
    if request.min_quality is not None:
        changes['min_quality'] = request.min_quality
    if request.surface_types is not None:
        changes['surface_types'] = request.surface_types
    context = mesh_frame_context(request, settings)
    changes.update(context.changes)
    if not gravity_from_settings and request.gravity is None:
        changes.pop('gravity', None)
    return gripper, dataclasses.replace(settings.plan_params, **changes), context


def request_deadline(request, settings):
    """
    Return ``(budget, deadline)`` of a request: seconds, and ``time.monotonic()`` seconds.

    The budget is the request's ``timeout``, else the settings' ``default_timeout``; it counts
    from the request's arrival (``received``: the message's conversion included), and the work
    ends ``RESPONSE_RESERVE`` before it: answering takes time too.
    """
    budget = request.timeout or settings.default_timeout
    received = time.monotonic() if request.received is None else float(request.received)
    return budget, received + budget - min(RESPONSE_RESERVE, 0.5 * budget)
