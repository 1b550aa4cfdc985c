"""Presentation: pictures of decompositions and grasps, colours, the built-in demo shapes."""
