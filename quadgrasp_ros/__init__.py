"""ROS 2 front end of quadgrasp: the ``grasp_planner`` node and the ``quadgrasp`` CLI."""
