"""Queries on a triangle surface: the ray scene and the gripper-box collision checks."""
