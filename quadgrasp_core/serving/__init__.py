"""
Serving plans to many requests, without ROS: what the ``grasp_planner`` node runs on.

- ``parameters``: the node's parameter schema (names, defaults, ranges, descriptions) and the
  validated ``Settings`` snapshot built from parameter values;
- ``requests``: the ROS-free request (``PlanRequest``) and outcome (``PlanOutcome``, with the
  ``Outcome`` codes that equal the RESULT_* constants of ``PlanGrasps.srv``);
- ``service``: ``GraspService``, the object and plan caches with their worker threads;
- ``workers``: the daemon thread pool.
"""
