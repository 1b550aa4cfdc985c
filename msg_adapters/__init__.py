"""
Conversions between ROS 2 messages and quadgrasp_core arrays and results.

This package is the only code that knows both ROS messages and the core planner:

- :mod:`msg_adapters.meshes`: ``shape_msgs/Mesh`` (message objects or serialized CDR bytes) to
  and from ``(n, 3) float64`` vertices and ``(m, 3)`` faces, with validation;
- :mod:`msg_adapters.poses`: quaternions, ``geometry_msgs/Pose`` and ``PoseArray``, and the
  transform of grasp poses by a mesh pose (numpy only, no tf2);
- :mod:`msg_adapters.markers`: regions, fitted surfaces and grasps to
  ``visualization_msgs/MarkerArray``;
- :mod:`msg_adapters.services`: ``quadgrasp_interfaces/srv/PlanGrasps`` requests built from
  numpy arrays and responses filled from a core ``PlanResult``.
"""
