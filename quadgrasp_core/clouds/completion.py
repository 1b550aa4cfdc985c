"""
A closed surface for one object seen from one side: the visible side and what lies behind it.

``complete`` turns an object's points into a closed triangle mesh that the mesh pipeline plans
on. An object of more than ``max_points`` points is first thinned by a coarser voxel grid (the
costs of the stages after grow with the faces). The visible side is the points triangulated as
the sensor sees them (Delaunay in the image plane of the viewpoint, triangles across depth
jumps and long edges at the border dropped, lightly smoothed). Behind each
visible vertex, along its viewing ray, the surface ends where the object's solid is predicted
to end: at the exit of a confident fitted quadric (``confident_regions``: an ellipsoid or
elliptic cylinder that fits the visible side well and covers enough of it; a central quadric
that does not but whose cross-sections hardly change along its axis is taken as the cylinder
it approximates, ``near_cylinder``). What no quadric
predicts stands on the table: its back is straight below the visible vertex on the support
plane, so the walls along the visible side's border, which close the two layers, are upright
(a flat object's sides, not slanted along the lines of sight).
``CompletedObject.observed`` tells which faces were seen. For the neighbours of a planned
object, ``occupied`` is the cautious solid (the unseen space along every unpredicted ray
occupied down to the plane, but for the rays that graze a confident quadric's solid: its
silhouette, where it ends) and ``footprint`` the prism. The rule and its thresholds are in
docs/clouds.md.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core import decomposition as decomposition_module
from quadgrasp_core.clouds.cylinders import near_cylinder
from quadgrasp_core.clouds.visible import edge_keys, thinned, visible_side
from quadgrasp_core.decomposition import DecompositionParams
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.errors import MeshError
from scipy.spatial import ConvexHull, QhullError

# A fitted semi-axis counts as seen when the visible region spans at least this fraction of
# its diameter along it (see ``predicted_solid``).
SEEN_FRACTION = 0.75
# An ellipsoid this many times longer than its largest other semi-axis is taken as the
# elliptic cylinder it approximates (see ``predicted_solid``).
ELONGATION = 3.0
# A cylinder is hollow (see ``_cavity``) when this fraction of the visible vertices lies more
# than HOLLOW_DEPTH (m) inside its solid along their lines of sight.
HOLLOW_FRACTION = 0.05
HOLLOW_DEPTH = 0.01
# Surface types whose solid predicts the hidden side (closed in the directions it curves).
PREDICTING_TYPES = (SurfaceType.ELLIPSOID, SurfaceType.ELLIPTIC_CYLINDER)


@dataclasses.dataclass(frozen=True)
class CompletionParams:
    """
    Settings of ``complete`` (SI units).

    Attributes
    ----------
    max_points : int
        Most points an object's surface is made of: more are thinned by a voxel grid (the
        mean of each voxel's points), its edge the least of ``visible.THINNING_STEP`` powers
        times the points' median spacing that leaves at most this many.
    max_edge : float, m
        Longest edge of a visible-side triangle: longer ones span a depth jump or a gap.
    smoothing_iterations : int
        Taubin smoothing passes over the visible side (0: none); they remove sensor noise
        without shrinking the surface.
    fit_tolerance : float
        ``DecompositionParams.fit_tolerance`` of the visible side (noisier than a mesh).
    max_fit_error : float
        A confident quadric fits its region within this RMS distance, relative to the
        object's bounding-box diagonal.
    min_coverage : float
        A confident quadric's region covers at least this fraction of the visible area.
    min_arc : float, radians
        ... and its normals span at least this angle (around the axis, for a cylinder): a
        narrow strip does not fix the far side.
    max_size_ratio : float
        ... and its finite semi-axes are at most this times the visible side's extent.
    snap_distance : float, m
        A visible vertex this close to a confident quadric along its ray moves onto it.
    min_thickness : float, m
        Least distance between the visible side and the predicted back along a ray.
    max_depth : float, m
        Farthest the unseen space reaches behind a visible point when no plane stops it.

    """

    max_points: int = 2000
    max_edge: float = 0.015
    smoothing_iterations: int = 5
    fit_tolerance: float = 0.012
    max_fit_error: float = 0.012
    min_coverage: float = 0.2
    min_arc: float = math.radians(90.0)
    max_size_ratio: float = 1.5
    snap_distance: float = 0.004
    min_thickness: float = 0.002
    max_depth: float = 0.3


@dataclasses.dataclass(frozen=True, eq=False)
class CompletedObject:
    """
    The closed surface of one segmented object (cloud frame, SI units).

    Attributes
    ----------
    vertices : (n, 3) float64, m; faces : (m, 3) int64
        The closed mesh: visible side, back, walls.
    observed : (m,) bool
        True for the faces of the visible side.
    confident : list of decomposition.surfaces.Region
        The quadrics of the visible side that predicted the back.
    predicted_fraction : float
        Fraction of the back's vertices placed by a quadric (the rest by the support plane
        or ``max_depth``).
    predicted_points : (k, 3) float64, m
        The back's vertices a quadric placed: the hidden surface a pad may land on (the rest
        of the back, the shadow, only bounds the space for collision).
    occupied : (n, 3) float64, m
        The vertices of the cautious solid (same ``faces``): the back of every ray no quadric
        predicts at the support plane along its line of sight (or ``max_depth``), not
        straight below the visible vertex; but a ray whose visible vertex lies within
        ``snap_distance`` of a confident solid it misses (the solid's silhouette: a can's
        far rim, its sides) keeps its back, the solid ends there. What the object is as a
        neighbour: nothing unseen behind it is taken as free.
    footprint : ((p, 3) float64 m, (q, 3) int64) or None
        The footprint prism as a closed convex mesh (None when the points span no volume).

    """

    vertices: np.ndarray
    faces: np.ndarray
    observed: np.ndarray
    confident: list
    predicted_fraction: float
    predicted_points: np.ndarray
    occupied: np.ndarray
    footprint: tuple


def complete(points, viewpoint, support, params=None):
    """
    Return the closed surface of one object's points (``CompletedObject``).

    Parameters
    ----------
    points : (n, 3) float64, m
        The object's points (cloud frame).
    viewpoint : (3,) float64, m
        The sensor origin.
    support : scene.SupportPlane
        The plane the object stands on, its normal towards the viewpoint.
    params : CompletionParams, optional
        Thresholds; default ``CompletionParams()``.

    Raises
    ------
    CloudError
        The points span no surface (too few, or all on one line).

    """
    params = CompletionParams() if params is None else params
    vertices, faces = visible_side(thinned(points, params.max_points), viewpoint, params)
    regions = _visible_regions(vertices, faces, params)
    confident = confident_regions(regions, vertices, params)
    rays = vertices - viewpoint
    front = np.linalg.norm(rays, axis=1)
    rays /= front[:, None]
    prism = footprint_prism(points, support)
    front, back, cautious, by_quadric = _back_distances(rays, front.copy(), viewpoint, support,
                                                        confident, prism, params)
    vertices = viewpoint + rays * front[:, None]
    behind = viewpoint + rays * back[:, None]
    # What no quadric predicts stands on the table straight below what is seen of it: the
    # walls are upright where a flat object's unseen foot is (the segmentation keeps nothing
    # below min_height), not slanted along the lines of sight.
    standing = ~by_quadric
    heights = np.maximum(support.signed_distances(vertices[standing]), params.min_thickness)
    behind[standing] = vertices[standing] - np.outer(heights, support.normal_vector)
    closed_faces, observed = _closed(faces, len(vertices))
    return CompletedObject(np.concatenate([vertices, behind]), closed_faces, observed,
                           [region for region, _ in confident], float(by_quadric.mean()),
                           behind[by_quadric],
                           np.concatenate([vertices, viewpoint + rays * cautious[:, None]]),
                           None if prism is None else (prism.points[prism.vertices],
                                                       _hull_faces(prism)))


def footprint_prism(points, support):
    """
    Return the convex hull of ``points`` and their projections on ``support`` (or None).

    ``points`` : (n, 3) float64, m. The hull (``scipy.spatial.ConvexHull``; its ``equations``
    are outward unit normals and offsets, ``n . x + offset <= 0`` inside) is None when the
    points and their shadows span no volume.
    """
    normal = support.normal_vector
    heights = support.signed_distances(points)
    shadows = points - np.outer(heights, normal)
    try:
        return ConvexHull(np.concatenate([points, shadows]))
    except QhullError:
        return None


def _hull_faces(hull):
    """Return the faces of a convex hull, indices into its vertices, wound outwards."""
    remap = np.full(len(hull.points), -1, dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    faces = hull.simplices.astype(np.int64)
    corners = hull.points[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    flip = np.einsum('ij,ij->i', normals, hull.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    return remap[faces]


def _prism_exit(prism, viewpoint, rays):
    """Return the distance along each unit ray (n, 3) from ``viewpoint`` out of the prism."""
    if prism is None:
        return np.full(len(rays), np.inf)
    normals, offsets = prism.equations[:, :3], prism.equations[:, 3]
    speed = rays @ normals.T
    with np.errstate(divide='ignore', invalid='ignore'):
        leave = np.where(speed > 1e-12, -(viewpoint @ normals.T + offsets) / speed, np.inf)
    return leave.min(axis=1)


def _visible_regions(vertices, faces, params):
    try:
        decomposition = decomposition_module.decompose(
            vertices, faces, DecompositionParams(fit_tolerance=params.fit_tolerance,
                                                 plane_tolerance=params.fit_tolerance / 2))
    except MeshError:
        return []
    return [(region, decomposition.mesh) for region in decomposition.regions]


def confident_regions(regions, vertices, params):
    """
    Return the (region, mesh) pairs whose quadric predicts the hidden side.

    ``regions`` are (region, decomposition mesh) pairs of the visible side (see the module
    docstring for the rule).
    """
    if not regions:
        return []
    extent = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    total = sum(region.area for region, _ in regions)
    chosen = []
    for region, mesh in regions:
        if not _confident(region, mesh, extent, total, params):
            # A quadric that closes nothing (or is too large) may be a cylinder's.
            region = near_cylinder(region, mesh, params.snap_distance)
            if region is None or not _confident(region, mesh, extent, total, params):
                continue
        chosen.append((region, mesh))
    return chosen


def _confident(region, mesh, extent, total, params):
    """Return whether one region's quadric predicts (``confident_regions``' rule)."""
    if region.surface_type not in PREDICTING_TYPES:
        return False
    if region.fit_error > params.max_fit_error or region.area < params.min_coverage * total:
        return False
    finite = region.semi_axes[np.isfinite(region.semi_axes)]
    if finite.size == 0 or finite.max() > params.max_size_ratio * extent:
        return False
    return _arc(region, mesh) >= params.min_arc and _seen_from_outside(region, mesh)


def _seen_from_outside(region, mesh):
    """
    Return True when most of the region's faces face away from its quadric's centre or axis.

    The visible side's normals point to the sensor: on the outside of a solid they point away
    from its centre; on the inside of a hollow one (a cup's far wall seen over its rim),
    towards it, and the quadric bounds the cavity, not the solid.
    """
    faces = region.face_indices
    radial = mesh.vertices[mesh.faces[faces]].mean(axis=1) - region.center
    if region.surface_type == SurfaceType.ELLIPTIC_CYLINDER:
        axis = region.rotation[:, 2]
        radial = radial - np.outer(radial @ axis, axis)
    outward = np.einsum('ij,ij->i', mesh.face_normals[faces], radial) > 0.0
    return bool(np.average(outward, weights=mesh.face_areas[faces]) > 0.5)


def _arc(region, mesh):
    """Return the angle spanned by the region's face normals (about the axis of a cylinder)."""
    normals = mesh.face_normals[region.face_indices]
    if region.surface_type == SurfaceType.ELLIPTIC_CYLINDER:
        axis = region.rotation[:, 2]
        normals = normals - np.outer(normals @ axis, axis)
        lengths = np.linalg.norm(normals, axis=1)
        normals = normals[lengths > 1e-9] / lengths[lengths > 1e-9, None]
        if len(normals) == 0:
            return 0.0
        angles = np.arctan2(normals @ region.rotation[:, 1], normals @ region.rotation[:, 0])
        angles = np.sort(angles)
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * math.pi]))
        return float(2.0 * math.pi - gaps.max())
    mean = normals.mean(axis=0)
    mean /= max(np.linalg.norm(mean), 1e-12)
    return float(2.0 * np.arccos(np.clip(normals @ mean, -1.0, 1.0)).max())


def _back_distances(rays, front, viewpoint, support, confident, prism, params):
    """
    Return the distances along each ray to the front, the back, the cautious back, the mask.

    The mask tells which backs a quadric placed. A visible vertex within ``snap_distance`` of
    a confident quadric's surface along its ray moves onto it: the fit is a better estimate of
    the surface than one noisy sample. The back of a ray no quadric predicts is where it
    leaves the footprint prism (``complete`` then puts it straight below the visible vertex);
    the cautious back, at the support plane, unless the visible point lies within
    ``snap_distance`` of a confident solid its ray misses (``_near_solid``: the solid's
    silhouette seen grazing, whose noisy points lie just outside the fit). Where the quadric's
    depth along the line of sight was poorly seen and fitted shallower than its width, the
    back lies on the round cross-section as far as the prism.
    """
    normal, offset = support.normal_vector, support.offset
    toward = rays @ normal
    with np.errstate(divide='ignore', invalid='ignore'):
        table = np.where(toward < -1e-9, -(viewpoint @ normal + offset) / toward, np.inf)
    cautious = np.minimum(table, front + params.max_depth)
    leave = _prism_exit(prism, viewpoint, rays)
    back = np.minimum(cautious, leave)
    by_quadric = np.zeros(len(rays), dtype=bool)
    grazing = np.zeros(len(rays), dtype=bool)
    view = rays.mean(axis=0)
    view /= np.linalg.norm(view)
    for region, mesh in confident:
        solid = predicted_solid(region, mesh, view)
        entry, exit_ = _interval(region, *solid, viewpoint, rays)
        rounded = predicted_solid(region, mesh, view, rounded=True)
        if not np.array_equal(rounded[0], solid[0]):
            # A shallow fit of a poorly seen depth: a round cross-section, within the prism.
            deeper = _interval(region, *rounded, viewpoint, rays)[1]
            exit_ = np.maximum(exit_, np.minimum(deeper, leave))
        # The ray meets the solid at (or within snap_distance behind) the visible point.
        inside = (entry <= front + params.snap_distance) & (exit_ > front)
        take = inside & ~by_quadric
        back[take] = np.minimum(exit_[take], table[take])
        cavity = _cavity(region, solid, viewpoint, rays, front, entry, exit_)
        if cavity is not None:
            # A hollow cylinder (a cup): behind its wall the ray enters the seen cavity.
            inner, leaves = _interval(region, *cavity, viewpoint, rays)
            # Only a ray that crosses the cavity (an entry before its exit) enters it.
            hollow = take & (inner < leaves) & (inner > front) & (inner < back)
            back[hollow] = inner[hollow]
        snap = take & (np.abs(entry - front) <= params.snap_distance) & (entry < exit_)
        front[snap] = entry[snap]
        by_quadric |= take
        # A visible point just outside the solid, its ray missing it (a can's far rim, seen
        # over its cap): the solid's edge, nothing of it lies behind along the ray.
        grazing |= ~inside & _near_solid(region, solid, viewpoint + rays * front[:, None],
                                         params.snap_distance)
    back = np.maximum(back, front + params.min_thickness)
    cautious = np.where(by_quadric | grazing, back, np.maximum(cautious, back))
    return front, back, cautious, by_quadric


def predicted_solid(region, mesh, view, rounded=False):
    """
    Return the solid a confident region predicts: (semi-axes, slab axis, extents, shift).

    ``view`` : (3,) float64, unit, the mean line of sight. In the region's principal frame
    (``region.rotation``): the semi-axes are (3,) float64 m, an infinite one is a cylinder's
    axis, and the slab axis (2, or None for an ellipsoid) bounds the solid to the region's
    extent along it; extents (2, 3) float64 m are the region's least and largest coordinates
    in that frame, relative to the solid's centre, which is ``region.center`` moved by shift
    ((3,) float64 m, in that frame). An ellipsoid more
    than ``ELONGATION`` times longer than wide is the cylinder it approximates (a bottle's
    body). One view fixes a quadric badly along the line of sight: a semi-axis within 45
    degrees of it that the region spans less than ``SEEN_FRACTION`` of the diameter of is at
    most the largest of the others (the unseen depth of a round object is like its seen width);
    ``rounded``: it, and one fitted shallower than the region spans along it, is that
    largest when smaller (the cross-section taken as round; the back uses it only as far as
    the footprint prism, see ``_back_distances``).
    """
    corners = mesh.vertices[mesh.faces[region.face_indices].ravel()]
    local = (corners - region.center) @ region.rotation
    seen = local.max(axis=0) - local.min(axis=0)
    axes = np.array(region.semi_axes, dtype=np.float64)
    slab = 2 if region.surface_type == SurfaceType.ELLIPTIC_CYLINDER else None
    if slab is None:
        longest = int(np.argmax(axes))
        others = np.delete(axes, longest)
        if axes[longest] > ELONGATION * others.max():
            axes[longest], slab = np.inf, longest
    finite = np.isfinite(axes)
    along_sight = np.abs(region.rotation.T @ view) > np.cos(np.pi / 4)
    unseen = finite & along_sight & (seen < SEEN_FRACTION * 2.0 * axes)
    shallow = finite & along_sight & (2.0 * axes < seen)
    known = finite & ~unseen & ~shallow
    fitted = axes.copy()
    if rounded and (unseen | shallow).any() and known.any():
        axes[unseen | shallow] = np.maximum(axes[unseen | shallow], axes[known].max())
    elif not rounded and unseen.any() and known.any():
        axes[unseen] = np.minimum(axes[unseen], axes[known].max())
    # A semi-axis along the line of sight that changed keeps the seen (near) side in place: the
    # centre moves along it by the change, away from the sensor when it grew, towards it when
    # it shrank (about the fitted centre, the near side would recede from the seen points).
    towards = -np.sign(region.rotation.T @ view)
    change = np.where(finite, fitted, 0.0) - np.where(finite, axes, 0.0)
    shift = np.where(along_sight, towards * change, 0.0)
    return axes, slab, np.stack([local.min(axis=0), local.max(axis=0)]) - shift, shift


def _near_solid(region, solid, points, distance):
    """
    Return (n,) bool: ``points`` ((n, 3) float64, m) within about ``distance`` (m) of a solid.

    ``solid`` as ``predicted_solid`` returns it; the test is against the solid grown by
    ``distance`` along every finite semi-axis and both ends of its slab.
    """
    axes, slab, extents, shift = solid
    local = (points - region.center) @ region.rotation - shift
    curved = np.isfinite(axes)
    scaled = local[:, curved] / (axes[curved] + distance)
    near = np.einsum('ij,ij->i', scaled, scaled) <= 1.0
    if slab is not None:
        near &= (local[:, slab] >= extents[0, slab] - distance) & (
            local[:, slab] <= extents[1, slab] + distance)
    return near


def _cavity(region, solid, viewpoint, rays, front, entry, exit_):
    """
    Return the cavity of a hollow cylinder as (semi-axes, slab axis, extents, shift), or None.

    A cylinder is hollow when at least ``HOLLOW_FRACTION`` of the visible vertices lie more
    than ``HOLLOW_DEPTH`` inside its solid along their rays (the sensor saw through its open
    end onto the inside of its far wall: that line of sight is free). The cavity is the
    coaxial cylinder through those vertices (the median of their elliptic radii, relative),
    from the deepest of them along the axis to the open end.
    """
    axes, slab, extents, shift = solid
    if region.surface_type != SurfaceType.ELLIPTIC_CYLINDER or slab is None:
        return None
    deep = (entry < front - HOLLOW_DEPTH) & (exit_ > front)
    if deep.sum() < HOLLOW_FRACTION * len(front):
        return None
    local = (viewpoint + rays[deep] * front[deep, None] - region.center) @ region.rotation - shift
    curved = np.isfinite(axes)
    scale = float(np.median(np.linalg.norm(local[:, curved] / axes[curved], axis=1)))
    if scale >= 1.0:
        return None
    low, high = extents[:, slab]
    along = local[:, slab]
    cavity = extents.copy()
    if along.mean() > 0.5 * (low + high):
        cavity[0, slab] = along.min()
    else:
        cavity[1, slab] = along.max()
    return np.where(curved, axes * scale, axes), slab, cavity, shift


def _interval(region, axes, slab, extents, shift, origin, rays):
    """Return (entry, exit) distances of each ray through a solid in the region's frame."""
    rotation = region.rotation
    start = (origin - region.center) @ rotation - shift
    direction = rays @ rotation
    curved = np.isfinite(axes)
    o = start[curved] / axes[curved]
    d = direction[:, curved] / axes[curved]
    quad = np.einsum('ij,ij->i', d, d)
    lin = 2.0 * d @ o
    const = o @ o - 1.0
    disc = lin ** 2 - 4.0 * quad * const
    entry = np.full(len(rays), np.inf)
    exit_ = np.full(len(rays), -np.inf)
    hit = (disc >= 0.0) & (quad > 1e-300)
    root = np.sqrt(np.where(hit, disc, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        entry[hit] = ((-lin - root) / (2.0 * quad))[hit]
        exit_[hit] = ((-lin + root) / (2.0 * quad))[hit]
    if slab is not None:
        low, high = extents[:, slab]
        speed = direction[:, slab]
        with np.errstate(divide='ignore', invalid='ignore'):
            s1 = (low - start[slab]) / speed
            s2 = (high - start[slab]) / speed
        within = low <= start[slab] <= high
        slab_in = np.where(np.abs(speed) > 1e-12, np.minimum(s1, s2),
                           -np.inf if within else np.inf)
        slab_out = np.where(np.abs(speed) > 1e-12, np.maximum(s1, s2),
                            np.inf if within else -np.inf)
        entry = np.maximum(entry, slab_in)
        exit_ = np.minimum(exit_, slab_out)
    return entry, exit_


def _closed(faces, count):
    """Return the faces of front, back and walls (the back reversed) and the observed mask."""
    back = faces[:, ::-1] + count
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, inverse, uses = np.unique(edge_keys(faces), return_inverse=True, return_counts=True)
    border = directed[uses[inverse] == 1]
    a, b = border[:, 0], border[:, 1]
    walls = np.concatenate([np.stack([b, a, a + count], axis=1),
                            np.stack([b, a + count, b + count], axis=1)])
    closed = np.concatenate([faces, back, walls]).astype(np.int64)
    observed = np.zeros(len(closed), dtype=bool)
    observed[:len(faces)] = True
    return closed, observed
