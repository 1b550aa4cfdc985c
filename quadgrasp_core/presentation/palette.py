"""
Display colours of the surface types and of a cloud's objects, shared by markers and pictures.

``msg_adapters.markers`` and ``presentation.rendering`` both read these tables (the cloud
markers and ``presentation.cloud_rendering`` too), so a region or an object has the same
colour in RViz and in ``quadgrasp`` pictures. No imports beyond the standard library:
the ROS side uses it without pulling in matplotlib.
"""

#: Colour (r, g, b), each in [0, 1], of each surface type, indexed by the SURFACE_* numbers of
#: PlanGrasps.srv (the values of ``quadgrasp_core.decomposition.surfaces.SurfaceType``).
SURFACE_COLORS = (
    (0.55, 0.55, 0.55),  # 0 other: grey
    (0.35, 0.60, 0.95),  # 1 plane: blue
    (0.95, 0.45, 0.20),  # 2 ellipsoid: orange
    (0.25, 0.80, 0.35),  # 3 elliptic cylinder: green
    (0.80, 0.30, 0.80),  # 4 hyperboloid of one sheet: magenta
    (0.60, 0.20, 0.60),  # 5 hyperboloid of two sheets: purple
    (0.95, 0.85, 0.20),  # 6 elliptic cone: yellow
    (0.20, 0.80, 0.80),  # 7 elliptic paraboloid: cyan
    (0.85, 0.25, 0.35),  # 8 hyperbolic paraboloid: red
    (0.55, 0.40, 0.20),  # 9 parabolic cylinder: brown
    (0.40, 0.40, 0.85),  # 10 hyperbolic cylinder: indigo
)

#: Colour (r, g, b) of segmented objects 0, 1, ... of a point cloud (cycled), in the RViz
#: markers and the ``quadgrasp plan CLOUD`` picture alike.
OBJECT_COLORS = (
    (0.85, 0.33, 0.10),  # orange
    (0.00, 0.45, 0.74),  # blue
    (0.47, 0.67, 0.19),  # green
    (0.49, 0.18, 0.56),  # purple
    (0.93, 0.69, 0.13),  # yellow
    (0.30, 0.75, 0.93),  # light blue
)
