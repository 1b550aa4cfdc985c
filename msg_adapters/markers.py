"""
Regions, fitted surfaces and grasps as ``visualization_msgs/MarkerArray`` for RViz.

Every array starts with a ``DELETEALL`` marker, so RViz replaces the previous picture instead of
accumulating it; ids are stable: a region's id is its region id in namespaces ``regions`` and
``surfaces``, a grasp's id is its rank (0 = best) in namespace ``grasps``.
"""

from geometry_msgs.msg import Point
from geometry_msgs.msg import Pose
from msg_adapters.poses import pose_msg
from msg_adapters.poses import quaternions_from_matrices
from msg_adapters.poses import transformed_poses
import numpy as np
from quadgrasp_core.presentation.palette import SURFACE_COLORS
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

#: Marker namespace of the decomposition's regions (one triangle list per region).
NS_REGIONS = 'regions'
#: Marker namespace of the fitted surfaces of graspable regions (sphere, cylinder, box).
NS_SURFACES = 'surfaces'
#: Marker namespace of the gripper outlines of the top grasps.
NS_GRASPS = 'grasps'

# Opacity of region triangles and of fitted surfaces.
REGION_ALPHA = 0.9
SURFACE_ALPHA = 0.35
# Line width of gripper outlines, metres.
GRASP_LINE_WIDTH = 0.001
# Thickness of the flat box drawn for a fitted plane, metres.
PLANE_MARKER_THICKNESS = 0.0005

# Surface type numbers with an RViz primitive for the fitted shape.
_PLANE, _ELLIPSOID, _ELLIPTIC_CYLINDER = 1, 2, 3


def color_rgba(rgb, alpha):
    """Return a ColorRGBA from an (r, g, b) triple and an opacity."""
    r, g, b = (float(v) for v in rgb)
    return ColorRGBA(r=r, g=g, b=b, a=float(alpha))


def header_marker(frame_id, stamp, ns, marker_id, marker_type):
    """Return a Marker with header, namespace, id, type and action ADD filled in."""
    marker = Marker()
    marker.header.frame_id = frame_id
    if stamp is not None:
        marker.header.stamp = stamp
    marker.ns = ns
    marker.id = int(marker_id)
    marker.type = marker_type
    marker.action = Marker.ADD
    return marker


def delete_all_marker(frame_id, stamp=None):
    """Return a ``DELETEALL`` marker (clears every marker of the topic in RViz)."""
    marker = Marker()
    marker.header.frame_id = frame_id
    if stamp is not None:
        marker.header.stamp = stamp
    marker.action = Marker.DELETEALL
    return marker


def triangle_points(vertices, faces, face_indices):
    """
    Return the corner points of some triangles as a list for ``Marker.TRIANGLE_LIST``.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Mesh vertices.
    faces : (m, 3) int64
        Mesh triangles.
    face_indices : (k,) int64
        Triangles to include, indices into faces.

    Returns
    -------
    list of geometry_msgs.msg.Point
        ``3 k`` points, three per triangle.

    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[face_indices]]
    return [Point(x=x, y=y, z=z) for x, y, z in corners.reshape(-1, 3).tolist()]


def region_marker(region_id, surface_type, points, frame_id, stamp=None, pose=None):
    """
    Return the triangle-list marker of one region, coloured by its surface type.

    Parameters
    ----------
    region_id : int
        Region id (the marker id in namespace ``regions``).
    surface_type : int
        SURFACE_* number of the region.
    points : list of geometry_msgs.msg.Point
        Triangle corners (see :func:`triangle_points`), metres, in the mesh frame.
    frame_id : str
        Frame of the marker.
    stamp : builtin_interfaces.msg.Time, optional
        Stamp of the marker.
    pose : geometry_msgs.msg.Pose, optional
        Pose of the mesh frame in ``frame_id`` (default identity).

    Returns
    -------
    visualization_msgs.msg.Marker

    """
    marker = header_marker(frame_id, stamp, NS_REGIONS, region_id, Marker.TRIANGLE_LIST)
    marker.pose = pose if pose is not None else Pose()
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = color_rgba(SURFACE_COLORS[int(surface_type) % len(SURFACE_COLORS)],
                              REGION_ALPHA)
    marker.points = points
    return marker


def surface_marker(region, frame_id, stamp=None, translation=None, rotation=None):
    """
    Return a marker of the fitted surface of a region, or None when it has no RViz primitive.

    Ellipsoids become spheres scaled to their semi-axes, elliptic cylinders cylinders of their
    covered length, planes thin boxes of their half extents.

    Parameters
    ----------
    region : quadgrasp_core.decomposition.surfaces.Region
        The region (``id, surface_type, center, rotation, semi_axes, length``), mesh frame.
    frame_id : str
        Frame of the marker.
    stamp : builtin_interfaces.msg.Time, optional
        Stamp of the marker.
    translation : (3,) float64, metres, optional
        Origin of the mesh frame in ``frame_id`` (default zero).
    rotation : (3, 3) float64, optional
        Orientation of the mesh frame in ``frame_id`` (default identity).

    Returns
    -------
    visualization_msgs.msg.Marker or None

    """
    surface_type = int(region.surface_type)
    semi_axes = np.asarray(region.semi_axes, dtype=np.float64)
    if surface_type == _ELLIPSOID:
        marker_type, scale = Marker.SPHERE, 2.0 * semi_axes
    elif surface_type == _ELLIPTIC_CYLINDER:
        marker_type = Marker.CYLINDER
        scale = np.array([2.0 * semi_axes[0], 2.0 * semi_axes[1], float(region.length)])
    elif surface_type == _PLANE:
        marker_type = Marker.CUBE
        scale = np.array([2.0 * semi_axes[0], 2.0 * semi_axes[1], PLANE_MARKER_THICKNESS])
    else:
        return None
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
        return None
    translation = np.zeros(3) if translation is None else translation
    rotation = np.eye(3) if rotation is None else rotation
    centers, frames = transformed_poses(
        np.asarray(region.center)[None], np.asarray(region.rotation)[None],
        translation, rotation)
    marker = header_marker(frame_id, stamp, NS_SURFACES, region.id, marker_type)
    marker.pose = pose_msg(centers[0], quaternions_from_matrices(frames[0]))
    marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
    marker.color = color_rgba(SURFACE_COLORS[surface_type], SURFACE_ALPHA)
    return marker


def gripper_outline(gripper, opening_width):
    """
    Return line segments outlining a gripper in its own frame (pads, fingers, palm).

    Parameters
    ----------
    gripper : quadgrasp_core.gripper.Gripper
        Dimensions (metres).
    opening_width : float, metres
        Distance between the pad faces.

    Returns
    -------
    (s, 2, 3) float64, metres
        Start and end point of each segment, gripper frame (see PlanGrasps.srv).

    """
    half = 0.5 * float(opening_width)
    tip = 0.5 * gripper.pad_length
    palm = tip - gripper.finger_depth
    hx, hz = 0.5 * gripper.pad_width, 0.5 * gripper.pad_length
    segments = []

    def loop(corners):
        for a, b in zip(corners, corners[1:] + corners[:1]):
            segments.append((a, b))

    for side in (-1.0, 1.0):
        y_in = side * half
        y_out = side * (half + gripper.finger_thickness)
        # Pad face: rectangle in the x-z plane at the inner face of the finger.
        loop([(-hx, y_in, -hz), (hx, y_in, -hz), (hx, y_in, hz), (-hx, y_in, hz)])
        # Finger side view: rectangle in the y-z plane from the palm face to the tip.
        loop([(0.0, y_in, palm), (0.0, y_in, tip), (0.0, y_out, tip), (0.0, y_out, palm)])
    # Palm: rectangle in the y-z plane behind the fingers.
    hy = 0.5 * gripper.palm_width
    back = palm - gripper.palm_thickness
    loop([(0.0, -hy, palm), (0.0, hy, palm), (0.0, hy, back), (0.0, -hy, back)])
    return np.array(segments, dtype=np.float64)


def grasp_marker(rank, position, rotation, gripper, opening_width, frame_id, stamp=None,
                 rgb=(0.1, 0.9, 0.1)):
    """
    Return the gripper outline of one grasp as a ``LINE_LIST`` marker.

    Parameters
    ----------
    rank : int
        Rank of the grasp, 0 = best (the marker id in namespace ``grasps``).
    position : (3,) float64, metres
        Gripper origin in ``frame_id``.
    rotation : (3, 3) float64
        Gripper orientation in ``frame_id`` (columns x, y, z).
    gripper : quadgrasp_core.gripper.Gripper
        Gripper dimensions, metres.
    opening_width : float, metres
        Distance between the pad faces.
    frame_id : str
        Frame of the marker.
    stamp : builtin_interfaces.msg.Time, optional
        Stamp of the marker.
    rgb : tuple of float, optional
        Colour of the lines.

    Returns
    -------
    visualization_msgs.msg.Marker

    """
    marker = header_marker(frame_id, stamp, NS_GRASPS, rank, Marker.LINE_LIST)
    marker.pose = pose_msg(position, quaternions_from_matrices(rotation))
    marker.scale.x = GRASP_LINE_WIDTH
    marker.color = color_rgba(rgb, 1.0)
    points = gripper_outline(gripper, opening_width).reshape(-1, 3)
    marker.points = [Point(x=x, y=y, z=z) for x, y, z in points.tolist()]
    return marker


def grasp_colors(count):
    """
    Return line colours for ranked grasps, green for the best fading to red for the last.

    Parameters
    ----------
    count : int
        Number of grasps.

    Returns
    -------
    (count, 3) float64
        RGB per rank.

    """
    t = np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(count)
    return np.column_stack((0.1 + 0.8 * t, 0.9 - 0.8 * t, np.full(count, 0.1)))


def marker_array(markers):
    """
    Return a MarkerArray holding a ``DELETEALL`` marker followed by the given markers.

    Parameters
    ----------
    markers : list of visualization_msgs.msg.Marker
        The markers; the first one's header is used for the ``DELETEALL`` marker.

    Returns
    -------
    visualization_msgs.msg.MarkerArray

    """
    frame_id = markers[0].header.frame_id if markers else ''
    stamp = markers[0].header.stamp if markers else None
    msg = MarkerArray()
    msg.markers = [delete_all_marker(frame_id, stamp)] + [m for m in markers if m is not None]
    return msg


def region_point_lists(decomposition):
    """
    Return ``{region id: [Point, ...]}``: the triangle corners of every region of a decomposition.

    ``decomposition``: ``quadgrasp_core.decomposition.Decomposition`` (its cleaned mesh, metres).
    """
    mesh = decomposition.mesh
    return {region.id: triangle_points(mesh.vertices, mesh.faces, region.face_indices)
            for region in decomposition.regions}


def plan_markers(decomposition, region_points, regions, frame_id, stamp, pose, plan, gripper):
    """
    Return the markers of a decomposition and, optionally, of a plan's top grasps.

    Parameters
    ----------
    decomposition : quadgrasp_core.decomposition.Decomposition or None
        Its regions are drawn as triangle lists (namespace ``regions``). None (a plan answered
        from a grasp database, which holds no decomposition): no region markers.
    region_points : dict of int to list of Point
        ``region_point_lists(decomposition)`` (cached by the caller); unused when
        ``decomposition`` is None.
    regions : sequence of quadgrasp_core.decomposition.surfaces.Region
        The graspable regions, drawn as fitted surfaces (namespace ``surfaces``); may be empty
        (the grasps' gripper outlines alone).
    frame_id : str
        Frame of the markers.
    stamp : builtin_interfaces.msg.Time
        Their stamp.
    pose : tuple of (3,) float64 metres and (3, 3) float64, or None
        The mesh pose in ``frame_id`` (None: identity).
    plan : tuple of (PlanResult, int) or None
        A plan and the number of its top grasps drawn (namespace ``grasps``).
    gripper : quadgrasp_core.gripper.Gripper
        Dimensions of the drawn gripper outlines.

    Returns
    -------
    list of visualization_msgs.msg.Marker

    """
    translation, rotation = pose if pose is not None else (np.zeros(3), np.eye(3))
    region_pose = pose_msg(translation, quaternions_from_matrices(rotation))
    shown = decomposition.regions if decomposition is not None else ()
    markers = [region_marker(region.id, region.surface_type, region_points[region.id],
                             frame_id, stamp, region_pose) for region in shown]
    markers += [surface_marker(region, frame_id, stamp, translation, rotation)
                for region in regions]
    if plan is not None:
        result, count = plan
        grasps = list(result.grasps)[:count]
        colors = grasp_colors(len(grasps))
        if grasps:
            positions, rotations = transformed_poses(
                np.array([g.position for g in grasps]), np.array([g.rotation for g in grasps]),
                translation, rotation)
            markers += [grasp_marker(rank, positions[rank], rotations[rank], gripper,
                                     grasp.opening_width, frame_id, stamp, colors[rank])
                        for rank, grasp in enumerate(grasps)]
    return markers
