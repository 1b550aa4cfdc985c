"""
Markers of a segmented cloud.

The points of each object, the support plane, the fitted quadrics that predicted hidden
sides, and the best grasps of each object.

``cloud_markers`` returns the list (namespaces ``NS_OBJECTS``, ``NS_PLANE``, ``surfaces`` and
``grasps`` of ``markers``), all in the cloud's frame. Points are thinned evenly to at most
``MAX_MARKER_POINTS`` per object: enough to see a segmentation, cheap to send.
"""

from geometry_msgs.msg import Point
from msg_adapters.markers import color_rgba, grasp_colors, grasp_marker, header_marker
from msg_adapters.markers import surface_marker
import numpy as np
from quadgrasp_core.presentation.palette import OBJECT_COLORS
from visualization_msgs.msg import Marker

#: Namespace of the object point markers (marker id = object id).
NS_OBJECTS = 'objects'
#: Namespace of the support plane marker.
NS_PLANE = 'support_plane'
# Most points drawn per object and of the plane.
MAX_MARKER_POINTS = 2000
# Side of a drawn point, metres.
POINT_SIZE = 0.004


def _points_marker(points, ns, marker_id, rgb, alpha, frame_id, stamp):
    thinned = np.asarray(points, dtype=np.float64)[::max(1, len(points) // MAX_MARKER_POINTS)]
    marker = header_marker(frame_id, stamp, ns, marker_id, Marker.POINTS)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = POINT_SIZE
    marker.color = color_rgba(rgb, alpha)
    marker.points = [Point(x=x, y=y, z=z) for x, y, z in thinned.tolist()]
    return marker


def cloud_markers(cloud_plan, gripper, frame_id, stamp=None, grasps_per_object=3):
    """
    Return the markers of a ``clouds.planning.CloudPlan`` (list of Marker, cloud frame).

    ``grasps_per_object``: how many of each object's best grasps are drawn.
    """
    segmented = cloud_plan.segmented
    markers = []
    for item in segmented.objects:
        markers.append(_points_marker(item.points, NS_OBJECTS, item.id,
                                      OBJECT_COLORS[item.id % len(OBJECT_COLORS)], 1.0,
                                      frame_id, stamp))
    markers.append(_points_marker(segmented.support_points, NS_PLANE, 0, (0.6, 0.55, 0.5),
                                  0.5, frame_id, stamp))
    surface_id = 0
    drawn = []
    for plan in cloud_plan.plans:
        for region in plan.completed.confident:
            marker = surface_marker(region, frame_id, stamp)
            if marker is not None:
                marker.id = surface_id
                markers.append(marker)
                surface_id += 1
        drawn.extend(plan.grasps[:grasps_per_object])
    for rank, (grasp, rgb) in enumerate(zip(drawn, grasp_colors(len(drawn)))):
        markers.append(grasp_marker(rank, grasp.position, grasp.rotation, gripper,
                                    grasp.opening_width, frame_id, stamp, tuple(rgb)))
    return markers
