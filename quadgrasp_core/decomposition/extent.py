"""
The frame-free size of a surface: its area's second moment and its least box diagonal (no ROS).

``surface_moment`` gives the second moment of a surface's area about its area centroid (its
principal axes anchor ``grasping.candidates.anchoring``); ``least_box_diagonal`` the
decomposition's scale, which turns with the mesh (docs/decomposition.md, "Frame-free scale and
merge order"). ``meshes.clean_mesh`` calls it for ``CleanMesh.scale``.
"""

import numpy as np
from quadgrasp_core.errors import check_deadline
from scipy.spatial.transform import Rotation

__all__ = ['BOX_GRID', 'least_box_diagonal', 'surface_moment']


def surface_moment(vertices, faces, areas):
    """
    Return the second moment of a surface's area about its area centroid, and its corners.

    ``vertices`` (n, 3) float64 metres, ``faces`` (m, 3) int64, ``areas`` (m,) float64 m^2.
    Returns ``(moment (3, 3) float64 m^4, local (m, 3, 3) float64 m)``, ``local`` the faces'
    corners from the centroid; per triangle A/12 (sum v v^T + s s^T), s the sum of its
    corners: exact for the area, whatever the triangulation.
    """
    corners = vertices[faces]
    centroid = (areas[:, None] * corners.mean(axis=1)).sum(axis=0) / float(areas.sum())
    local = corners - centroid
    corner_sum = local.sum(axis=1)
    flat = local.reshape(-1, 3)
    moment = ((np.repeat(areas, 3)[:, None] * flat).T @ flat
              + (areas[:, None] * corner_sum).T @ corner_sum) / 12.0
    return moment, local


# The least box is searched over the frames of a grid of rotation vectors about the principal
# axes, each component in BOX_GRID_ANGLES (radians): 9^3 frames, 11.25 degrees apart.
BOX_GRID_ANGLES = np.pi / 16 * np.arange(-4, 5)
BOX_GRID = np.array(np.meshgrid(BOX_GRID_ANGLES, BOX_GRID_ANGLES, BOX_GRID_ANGLES,
                                indexing='ij')).reshape(3, -1).T
# Columns: the three axes of each frame of the grid, frame after frame, (3, 2187).
BOX_DIRECTIONS = np.concatenate(list(Rotation.from_rotvec(BOX_GRID).as_matrix()), axis=1)
# The frames are ranked on at most BOX_SAMPLE vertices; the BOX_KEPT best are measured on all
# vertices, BOX_CHUNK at a time (the deadline checked between).
BOX_SAMPLE = 4096
BOX_KEPT = 8
BOX_CHUNK = 65536
# The ranking projects BOX_RANK_ROWS sample vertices at a time on all frames' axes (a 6.7 MB
# block, instead of 215 MB for 4096 at once: half the time, the same extents).
BOX_RANK_ROWS = 128


def least_box_diagonal(vertices, faces, areas, deadline=None):
    """
    Return the diagonal of the least bounding box of the mesh over a set of frames, metres.

    ``vertices`` (n, 3) float64 metres (all used by ``faces``), ``faces`` (m, 3) int64,
    ``areas`` (m,) float64 m^2. The box is searched about the surface's principal axes (the
    eigenvectors of ``surface_moment``) turned by each rotation vector of ``BOX_GRID``. The
    result turns with the mesh,
    unlike the axis-aligned box (which grows by a quarter when a lying bottle is turned 45
    degrees about the table normal), and is close to the axis-aligned one for a mesh modelled
    along its natural axes (docs/decomposition.md, "Frame-free scale and merge order").
    The frames are ranked on at most ``BOX_SAMPLE`` of the vertices (every k-th) and the best
    ``BOX_KEPT`` measured on all; ``deadline`` is checked between chunks of ``BOX_CHUNK``
    vertices (``errors.check_deadline``).
    """
    moment, _ = surface_moment(vertices, faces, areas)
    _, axes = np.linalg.eigh(moment)
    directions = axes @ BOX_DIRECTIONS  # (3, 3 * frames): each frame's three axes
    # The frames are ranked on at most BOX_SAMPLE vertices (every k-th, the same ones in any
    # frame), then the best BOX_KEPT are measured on all of them.
    stride = max(1, -(-len(vertices) // BOX_SAMPLE))
    spans = _spans(vertices[::stride], directions, BOX_RANK_ROWS, deadline)
    ranked = np.sum(spans.reshape(-1, 3) ** 2, axis=1)
    kept = np.argsort(ranked, kind='stable')[:BOX_KEPT]
    columns = (3 * kept[:, None] + np.arange(3)).ravel()
    spans = _spans(vertices, directions[:, columns], BOX_CHUNK, deadline)
    best = float(np.min(np.sum(spans.reshape(-1, 3) ** 2, axis=1)))
    return float(np.sqrt(best))


def _spans(points, directions, rows, deadline):
    """
    Return (d,) float64: the extent of ``points`` (n, 3) along each column of ``directions``.

    The points are projected ``rows`` at a time and the largest and least values kept: the
    same numbers as one projection of all of them, without its large block; ``deadline`` is
    checked before every block (``errors.check_deadline``).
    """
    points = np.ascontiguousarray(points)  # a strided sample would take a slow product
    directions = np.ascontiguousarray(directions)
    high = np.full(directions.shape[1], -np.inf)
    low = np.full(directions.shape[1], np.inf)
    for lo in range(0, len(points), rows):
        check_deadline(deadline, 'the mesh intake')
        along = points[lo:lo + rows] @ directions
        np.maximum(high, along.max(axis=0), out=high)
        np.minimum(low, along.min(axis=0), out=low)
    return high - low
