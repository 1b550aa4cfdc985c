"""
Grasp planning entry point: ``plan_grasps`` = the candidate stage, then the selection stage.

``candidates.evaluate.evaluate_candidates`` scores every posture in the object's own frame (a
cache keeps its result); ``selection.ranking.select_grasps`` checks the candidates against the
scene (support plane, obstacles), the approach cone and the weight, ranks them by the ranking
metric and keeps distinct ones. The rooms and the registries: docs/design.md.
"""

import time

from quadgrasp_core.grasping.candidates.evaluate import evaluate_candidates
from quadgrasp_core.grasping.selection.ranking import select_grasps
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.scene import Scene


def plan_grasps(scene, gripper, params=None, timeout=None):
    """
    Plan parallel-gripper grasps on a scene's target object (the two stages).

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
