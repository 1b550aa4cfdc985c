"""
Scene understanding of one cloud: the support plane and the objects standing on it.

``segment_cloud`` runs the stages in order, each an Open3D call where Open3D has one (see
docs/clouds.md for the choice): workspace crop, voxel grid, the support plane (RANSAC on at
most ``PLANE_SAMPLES`` points, the dominant plane with points above it, its normal towards the
sensor, refined by least squares on all its inliers), the points above it and inside its
extent, statistical outlier removal among those, Euclidean density clusters (DBSCAN) of at
least ``min_object_points``; each object's normals (oriented to the viewpoint) are estimated
on first use. Objects are numbered by distance from the viewpoint, nearest first.
"""

import dataclasses
import math
import time

import numpy as np
from quadgrasp_core import caching
from quadgrasp_core.clouds import backend
from quadgrasp_core.clouds.points import PointCloud
from quadgrasp_core.errors import CloudError, ParameterError
from quadgrasp_core.scene import SupportPlane
from scipy.spatial import cKDTree, ConvexHull, Delaunay, QhullError

# Planes tried (each found among the points the previous ones left) before giving up on a
# support with objects above it.
PLANE_ATTEMPTS = 3
# RANSAC runs on an even subsample of at most this many points (its cost is iterations times
# points); the inliers are then taken among all points and the plane refined on them.
PLANE_SAMPLES = 8000
# Keys of ``SegmentedScene.timings`` (seconds).
TIMING_KEYS = ('crop', 'voxel', 'plane', 'outliers', 'clusters', 'objects', 'total')
# A point of the foot band joins an object when it lies within this many voxel edges of the
# object's points (a voxel's in-plane diagonal neighbour is 1.41 edges away), ...
FOOT_REACH = 1.5
# ... in at most this many steps from the points above min_height (a band point may reach
# through other band points: the foot of a slanted side).
FOOT_STEPS = 4


@dataclasses.dataclass(frozen=True)
class SegmentationParams:
    """
    Settings of ``segment_cloud`` (SI units).

    Attributes
    ----------
    voxel_size : float, m
        Edge of the voxel grid the cloud is reduced to (one point per occupied voxel).
    max_range : float, m
        Points farther than this from the viewpoint are dropped (beyond the workspace).
    workspace_min, workspace_max : (3,) float or None, m
        Axis-aligned crop box in the cloud frame; None: no crop.
    outlier_neighbors : int
        Neighbours of the statistical outlier test (0: no outlier removal).
    outlier_std_ratio : float
        A point is an outlier when its mean neighbour distance exceeds the cloud's mean by
        this many standard deviations.
    plane_distance : float, m
        RANSAC inlier distance of the support plane.
    plane_iterations : int
        RANSAC iterations.
    min_plane_points : int
        Fewest inliers (after the voxel grid) of a support plane.
    min_height, max_height : float, m
        Object points lie this far above the support plane (the band below is the table).
    foot_height : float, m
        Points between this height and ``min_height`` join the object they touch (within
        ``FOOT_REACH`` voxels of its points, step by step): the low part of a flat object
        (its near side, a blade's bevel) that the band would cut off, while the table's
        noise, lower, stays out. ``min_height``: none join.
    cluster_distance : float, m
        DBSCAN neighbourhood radius: points closer than this belong to one object.
    min_object_points : int
        Fewest points (after the voxel grid) of an object; smaller clusters are noise.
    normal_radius : float, m
        Radius of the neighbourhood of the normal estimate.

    """

    voxel_size: float = 0.004
    max_range: float = 3.0
    workspace_min: object = None
    workspace_max: object = None
    outlier_neighbors: int = 16
    outlier_std_ratio: float = 3.0
    plane_distance: float = 0.006
    plane_iterations: int = 500
    min_plane_points: int = 200
    min_height: float = 0.008
    max_height: float = 0.6
    foot_height: float = 0.004
    cluster_distance: float = 0.012
    min_object_points: int = 40
    normal_radius: float = 0.012

    def __post_init__(self):
        """Check every value (``ParameterError`` naming the field and its range)."""
        for name in ('voxel_size', 'max_range', 'plane_distance', 'min_height', 'max_height',
                     'foot_height', 'cluster_distance', 'normal_radius', 'outlier_std_ratio'):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value <= 0.0):
                raise ParameterError(f'{name} must be a positive finite number, got {value!r}')
        if self.max_height <= self.min_height:
            raise ParameterError(f'max_height ({self.max_height}) must exceed min_height '
                                 f'({self.min_height})')
        if self.foot_height > self.min_height:
            raise ParameterError(f'foot_height ({self.foot_height}) must be at most '
                                 f'min_height ({self.min_height})')
        for name, low in (('outlier_neighbors', 0), ('plane_iterations', 1),
                          ('min_plane_points', 3), ('min_object_points', 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ParameterError(f'{name} must be an integer >= {low}, got {value!r}')
        for name in ('workspace_min', 'workspace_max'):
            value = getattr(self, name)
            if value is None:
                continue
            box = np.asarray(value, dtype=np.float64)
            if box.shape != (3,) or np.isnan(box).any():
                raise ParameterError(f'{name} must be three numbers (m) or None, got {value!r}')
            object.__setattr__(self, name, tuple(float(v) for v in box))
        if (self.workspace_min is not None and self.workspace_max is not None
                and not np.all(np.less(self.workspace_min, self.workspace_max))):
            raise ParameterError('workspace_min must be below workspace_max on every axis')


@dataclasses.dataclass(frozen=True, eq=False)
class CloudObject:
    """
    One object segmented from a cloud (cloud frame, SI units).

    Attributes
    ----------
    id : int
        Index in ``SegmentedScene.objects`` (nearest to the viewpoint first).
    points : (n, 3) float64, m
        Its points after the voxel grid.
    centroid : (3,) float64, m
        Mean of the points.
    bounds : (2, 3) float64, m
        Least and largest coordinates.
    viewpoint : (3,) float64, m
        The sensor origin the normals face.
    normal_radius : float, m
        Radius of the neighbourhood of the normal estimate.

    """

    id: int  # noqa: A003 (the object id of the JSON and the service)
    points: np.ndarray
    centroid: np.ndarray
    bounds: np.ndarray
    viewpoint: np.ndarray
    normal_radius: float

    @caching.lazy
    def normals(self):
        """
        Return (n, 3) float64 unit normals of ``points``, oriented towards the viewpoint.

        Open3D's PCA estimate (``normal_radius``, at most 30 neighbours), computed on first
        use: the planner does not need them.
        """
        o3d_cloud = backend.point_cloud(self.points)
        o3d = backend.open3d()
        o3d_cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(self.normal_radius,
                                                                        30))
        normals = np.asarray(o3d_cloud.normals, dtype=np.float64)
        flip = np.einsum('ij,ij->i', normals, self.viewpoint - self.points) < 0.0
        normals[flip] *= -1.0
        return normals

    @caching.lazy
    def tree(self):
        """Return the ``scipy.spatial.cKDTree`` of ``points`` (built on first use, kept)."""
        return cKDTree(self.points)


@dataclasses.dataclass(frozen=True, eq=False)
class SegmentedScene:
    """
    The result of ``segment_cloud``.

    Attributes
    ----------
    cloud : PointCloud
        The cloud segmented.
    support : scene.SupportPlane
        The support plane, its normal towards the viewpoint.
    support_points : (k, 3) float64, m
        Its inliers (after the voxel grid).
    objects : list of CloudObject
        Nearest first.
    counts : dict of str to int
        Points after each stage: ``input``, ``dropped`` (not finite), ``cropped``, ``voxels``,
        ``support``, ``above`` (the height band over the plane), ``inliers`` (of those, after
        the outlier test), ``objects``.
    timings : dict of str to float
        ``TIMING_KEYS``, seconds.

    """

    cloud: PointCloud
    support: SupportPlane
    support_points: np.ndarray
    objects: list
    counts: dict
    timings: dict


def segment_cloud(cloud, params=None, support=None, one_object=False):
    """
    Return the support plane and the objects on it of ``cloud``.

    Parameters
    ----------
    cloud : PointCloud
        The cloud and its viewpoint.
    params : SegmentationParams, optional
        Settings; default ``SegmentationParams()``.
    support : scene.SupportPlane, optional
        The support plane, when known (it is then not searched for; its normal is turned
        towards the viewpoint).
    one_object : bool
        The cloud is one object's cluster, segmented already (``grasping_msgs/Object``'s
        ``point_cluster``): its points above the plane are that object, not clustered again.

    Raises
    ------
    CloudError
        Nothing left after the crop, no support plane, nothing above it, or the viewpoint
        below the plane or inside an object.

    """
    if not isinstance(cloud, PointCloud):
        raise ParameterError(f'cloud must be a clouds.PointCloud, got {type(cloud).__name__}; '
                             'build one with PointCloud.from_array')
    params = SegmentationParams() if params is None else params
    if not isinstance(params, SegmentationParams):
        raise ParameterError(f'params must be a SegmentationParams, got '
                             f'{type(params).__name__}')
    if support is not None and not isinstance(support, SupportPlane):
        raise ParameterError(f'support must be a SupportPlane or None, got '
                             f'{type(support).__name__}')
    timings = {}
    clock = time.perf_counter()
    start = clock
    counts = {'input': int(np.prod(cloud.shape)), 'dropped': cloud.dropped}
    points = _cropped(cloud.points, cloud.viewpoint, params)
    counts['cropped'] = len(points)
    clock = lap(timings, 'crop', clock)
    if len(points) == 0:
        raise CloudError(f'no point within the workspace (max_range {params.max_range} m from '
                         'the viewpoint and the crop box): widen the workspace')
    o3d_cloud = backend.point_cloud(points).voxel_down_sample(params.voxel_size)
    points = sorted_rows(np.asarray(o3d_cloud.points))
    counts['voxels'] = len(points)
    clock = lap(timings, 'voxel', clock)
    plane, on_plane, above, foot = _support(points, cloud.viewpoint, params, support)
    counts['support'] = int(on_plane.sum())
    counts['above'] = int(above.sum())
    clock = lap(timings, 'plane', clock)
    candidates = points[above]
    if params.outlier_neighbors and len(candidates) > params.outlier_neighbors:
        _, kept = backend.point_cloud(candidates).remove_statistical_outlier(
            params.outlier_neighbors, params.outlier_std_ratio)
        candidates = candidates[np.sort(np.asarray(kept, dtype=np.int64))]
    counts['inliers'] = len(candidates)
    clock = lap(timings, 'outliers', clock)
    if one_object:
        objects = [candidates] if len(candidates) >= 4 else []
    else:
        objects = _clusters(candidates, cloud.viewpoint, params)
    objects = _with_feet(objects, points[foot], params)
    counts['objects'] = int(sum(len(o) for o in objects))
    clock = lap(timings, 'clusters', clock)
    if not objects:
        raise CloudError(
            f'nothing stands on the support plane: {counts["above"]} points lie '
            f'{params.min_height}-{params.max_height} m above it, none in a cluster of '
            f'min_object_points = {params.min_object_points}; lower min_object_points or '
            'check the crop')
    found = [_described(index, members, cloud.viewpoint, params)
             for index, members in enumerate(objects)]
    _check_viewpoint(cloud.viewpoint, found)
    lap(timings, 'objects', clock)
    timings['total'] = time.perf_counter() - start
    return SegmentedScene(cloud, plane, points[on_plane], found, counts, timings)


def lap(timings, key, clock):
    """Record the seconds since ``clock`` under ``key``; return now (``perf_counter``)."""
    now = time.perf_counter()
    timings[key] = now - clock
    return now


def sorted_rows(points):
    """
    Return the rows in lexicographic order (a stable order whatever the library's).

    By the first column alone when its values are distinct (the same order, a third of the
    work), else by all three.
    """
    order = np.argsort(points[:, 0], kind='stable')
    first = points[order, 0]
    if np.any(first[1:] == first[:-1]):
        order = np.lexsort(points.T[::-1])
    return np.ascontiguousarray(points[order])


def _cropped(points, viewpoint, params):
    rays = points - viewpoint
    keep = np.einsum('ij,ij->i', rays, rays) <= params.max_range ** 2
    if params.workspace_min is not None:
        keep &= (points >= np.asarray(params.workspace_min)).all(axis=1)
    if params.workspace_max is not None:
        keep &= (points <= np.asarray(params.workspace_max)).all(axis=1)
    return points[keep]


def _support(points, viewpoint, params, support):
    """Return the plane, its inlier mask and the mask of candidate object points."""
    if support is not None:
        plane = _facing(support.normal_vector, support.offset, viewpoint)
        return _with_masks(plane, points, params)
    remaining = np.arange(len(points))
    tried = []
    for _ in range(PLANE_ATTEMPTS):
        if len(remaining) < params.min_plane_points:
            break
        sample = remaining[::max(1, len(remaining) // PLANE_SAMPLES)]
        backend.seed()
        model, _ = backend.point_cloud(points[sample]).segment_plane(
            params.plane_distance, 3, params.plane_iterations)
        model = np.asarray(model, dtype=np.float64)
        inliers = remaining[np.abs(points[remaining] @ model[:3] + model[3])
                            <= params.plane_distance * np.linalg.norm(model[:3])]
        if len(inliers) < params.min_plane_points:
            break
        normal, offset = _refined(points[inliers], model)
        plane = _facing(normal, offset, viewpoint)
        found = _with_masks(plane, points, params)
        if found[2].sum() >= params.min_object_points:
            return found
        tried.append(len(inliers))
        remaining = np.setdiff1d(remaining, inliers, assume_unique=True)
    if not tried:
        raise CloudError(
            f'no support plane: no plane holds min_plane_points = {params.min_plane_points} '
            f'of the {len(points)} points (within plane_distance = {params.plane_distance} m); '
            'give the plane (--support-plane / support_plane) or check the cloud')
    raise CloudError(
        f'nothing stands on a support plane: {len(tried)} planes found ({tried} points), '
        f'none with min_object_points = {params.min_object_points} points '
        f'{params.min_height}-{params.max_height} m above it and inside it')


def _refined(points, model):
    """Return the least-squares plane (unit normal, offset) of its RANSAC inliers."""
    centre = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - centre, full_matrices=False)
    normal = axes[2]
    if normal @ model[:3] < 0.0:
        normal = -normal
    return normal, float(-normal @ centre)


def _facing(normal, offset, viewpoint):
    normal = np.asarray(normal, dtype=np.float64)
    if normal @ viewpoint + offset < 0.0:
        normal, offset = -normal, -offset
    if normal @ viewpoint + offset <= 0.0:
        raise CloudError('the viewpoint lies on the support plane: give the sensor origin '
                         '(--viewpoint / viewpoint) in the cloud frame')
    return SupportPlane.from_coefficients((*normal, offset))


def _with_masks(plane, points, params):
    """
    Return (plane, inliers, above, foot): the masks of the points over the plane's hull.

    ``above``: in the height band of objects; ``foot``: from ``foot_height`` up to
    ``min_height`` (what may join an object, ``_with_feet``).
    """
    heights = plane.signed_distances(points)
    on_plane = np.abs(heights) <= params.plane_distance
    above = (heights >= params.min_height) & (heights <= params.max_height)
    foot = (heights >= params.foot_height) & (heights < params.min_height)
    over = above | foot
    if on_plane.sum() >= 3 and over.any():
        over[over] = _over_hull(points[on_plane], points[over], plane)
    return plane, on_plane, above & over, foot & over


def _with_feet(objects, foot, params):
    """
    Return the objects ((n, 3) float64 m point arrays) with the points of the foot band added.

    A point of ``foot`` ((k, 3) float64, m) joins the object of the nearest point within
    ``FOOT_REACH`` voxel edges, among the objects' points and the band points joined in the
    steps before (at most ``FOOT_STEPS``); each object's points stay in lexicographic order.
    """
    if not objects or not len(foot):
        return objects
    reach = FOOT_REACH * params.voxel_size
    owner = np.full(len(foot), -1, dtype=np.int64)
    front = np.concatenate(objects)
    front_owner = np.repeat(np.arange(len(objects)), [len(o) for o in objects])
    for _ in range(FOOT_STEPS):
        free = np.flatnonzero(owner < 0)
        if not len(free) or not len(front):
            break
        distances, nearest = cKDTree(front).query(foot[free], distance_upper_bound=reach)
        joined = np.isfinite(distances)
        if not joined.any():
            break
        owner[free[joined]] = front_owner[nearest[joined]]
        front, front_owner = foot[free[joined]], owner[free[joined]]
    return [sorted_rows(np.concatenate([members, foot[owner == index]]))
            for index, members in enumerate(objects)]


def _over_hull(support_points, points, plane):
    """Return the mask of ``points`` whose projection falls inside the support's hull."""
    normal = plane.normal_vector
    first = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(first) < 0.5:
        first = np.cross(normal, [0.0, 1.0, 0.0])
    first /= np.linalg.norm(first)
    basis = np.stack([first, np.cross(normal, first)], axis=1)
    thinned = support_points[::max(1, len(support_points) // PLANE_SAMPLES)]
    try:
        hull = ConvexHull(thinned @ basis)
    except QhullError:
        return np.ones(len(points), dtype=bool)
    return Delaunay(hull.points[hull.vertices]).find_simplex(points @ basis) >= 0


def _clusters(points, viewpoint, params):
    """Return the index arrays of the clusters, nearest (by centroid) to the viewpoint first."""
    if len(points) < params.min_object_points:
        return []
    labels = np.asarray(backend.point_cloud(points).cluster_dbscan(
        params.cluster_distance, min(5, params.min_object_points)), dtype=np.int64)
    groups = [np.flatnonzero(labels == label) for label in range(labels.max() + 1)]
    groups = [group for group in groups if len(group) >= params.min_object_points]
    centres = [points[group].mean(axis=0) for group in groups]
    order = sorted(range(len(groups)),
                   key=lambda i: (float(np.linalg.norm(centres[i] - viewpoint)),
                                  tuple(centres[i])))
    return [points[groups[i]] for i in order]


def _described(index, points, viewpoint, params):
    return CloudObject(index, points, points.mean(axis=0),
                       np.stack([points.min(axis=0), points.max(axis=0)]), viewpoint,
                       params.normal_radius)


def _check_viewpoint(viewpoint, objects):
    for item in objects:
        if np.all(viewpoint >= item.bounds[0]) and np.all(viewpoint <= item.bounds[1]):
            raise CloudError(
                f'the viewpoint {viewpoint.tolist()} lies inside object {item.id} (its bounds '
                f'{item.bounds.tolist()}): give the sensor origin in the cloud frame '
                '(--viewpoint / viewpoint)')
