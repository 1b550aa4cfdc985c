"""
The picture of a segmented cloud: points coloured by object, the support plane, best grasps.

``render_cloud_figure`` draws in a frame whose up is the support plane's normal (the cloud
frame of a camera points down its optical axis, which reads badly), seen from the sensor's
side; the grasps are the gripper outlines of ``rendering``.
"""

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 (after the backend is chosen)
import numpy as np  # noqa: E402
from quadgrasp_core.presentation.palette import OBJECT_COLORS  # noqa: E402
from quadgrasp_core.presentation.rendering import gripper_segments  # noqa: E402

# Most points drawn per object and of the plane (evenly subsampled): enough to read shapes.
MAX_DRAWN = 4000
# Grasps drawn per object (its best first).
GRASPS_DRAWN = 2


def _display_frame(support):
    normal = support.normal_vector
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    first = np.cross(helper, normal)
    first /= np.linalg.norm(first)
    return np.stack([first, np.cross(normal, first), normal], axis=1)


def _thin(points):
    return points[::max(1, len(points) // MAX_DRAWN)]


def render_cloud_figure(segmented, plans, gripper, title=''):
    """Return a matplotlib figure of ``segmented`` and the best grasps of ``plans``."""
    frame = _display_frame(segmented.support)
    centre = np.mean([item.centroid for item in segmented.objects], axis=0)

    def shown(points):
        return (np.asarray(points) - centre) @ frame

    figure = plt.figure(figsize=(8, 6.5))
    axes = figure.add_subplot(projection='3d')
    table = shown(_thin(segmented.support_points))
    axes.scatter(*table.T, s=1, color=(0.6, 0.55, 0.5), alpha=0.3, depthshade=False)
    for item in segmented.objects:
        points = shown(_thin(item.points))
        color = OBJECT_COLORS[item.id % len(OBJECT_COLORS)]
        axes.scatter(*points.T, s=2, color=color, depthshade=False)
        top = points[np.argmax(points[:, 2])]
        axes.text(*top + [0.0, 0.0, 0.02], f'{item.id}', color=color, fontsize=11,
                  fontweight='bold')
    drawn = 0
    for plan in plans:
        for grasp in plan.grasps[:GRASPS_DRAWN]:
            pads, segments, palm, _ = gripper_segments(
                gripper, grasp.opening_width, grasp.position, grasp.rotation)
            for segment in np.concatenate([segments, palm]):
                axes.plot(*shown(segment).T, color='black', linewidth=1.0)
            for pad in pads:
                loop = shown(np.concatenate([pad, pad[:1]]))
                axes.plot(*loop.T, color='red', linewidth=1.5)
            drawn += 1
    objects = np.concatenate([shown(item.points) for item in segmented.objects])
    half = 0.6 * float(np.max(objects.max(axis=0) - objects.min(axis=0))) + 0.05
    axes.set_xlim(-half, half)
    axes.set_ylim(-half, half)
    axes.set_zlim(-0.2 * half, 1.8 * half)
    sensor = shown(segmented.cloud.viewpoint)
    axes.view_init(elev=35.0, azim=float(np.degrees(np.arctan2(sensor[1], sensor[0]))))
    axes.set_axis_off()
    count = len(segmented.objects)
    figure.suptitle(title, fontsize=12)
    axes.set_title(f'{count} object{"s" if count != 1 else ""}, {len(segmented.support_points)}'
                   f' plane points, {drawn} grasps drawn', fontsize=9)
    figure.tight_layout()
    return figure
