"""Quadric-surface grasp planning for parallel grippers (no ROS imports here)."""
