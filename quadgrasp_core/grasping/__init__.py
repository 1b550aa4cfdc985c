"""
Grasping: postures, collision, contact, wrenches, quality and the planner (Sec. V-VI).

A prepared object (``quadgrasp_core.objects.GraspableObject``) and a gripper go in; ranked
grasps come out of ``planner.plan_grasps``.
"""
