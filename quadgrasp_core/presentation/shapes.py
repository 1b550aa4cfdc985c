"""
Procedural objects: the built-in demo objects and the primitives the tests use.

Every function returns ``(vertices, faces)``:

- ``vertices : (n, 3) float64, metres``
- ``faces : (m, 3) int64``, counter-clockwise seen from outside, so face normals point outward.

All solids are closed (watertight, every edge shared by exactly two faces, consistently wound)
and deterministic: the same arguments give bit-identical arrays. Only :func:`plane_patch` is an
open surface. Face counts are moderate (about 1k to 10k faces at the default resolution) and
controlled by a resolution argument.

Conventions of the built-in objects (``BUILTIN_OBJECTS``): they stand upright on the plane
``z = 0``, centred on the z axis (the duck's body and the mug's cup are centred on it); the
mug's handle and the duck's head point along +x. The test primitives (sphere, ellipsoid,
elliptic cylinder, capsule, torus) are centred on the origin with their axes along x, y, z.

Two objects (``duck`` and ``mug``) are unions of simpler solids computed with the manifold3d
boolean engine (``pip install manifold3d``); the others need only numpy and trimesh.
"""

import math

import numpy as np
from quadgrasp_core.errors import ParameterError
import scipy.spatial
import trimesh

# Names accepted by builtin_object(), demo objects first, then the test primitives.
BUILTIN_OBJECTS = (
    'duck', 'bottle', 'elliptic_bottle', 'can', 'box', 'mug',
    'sphere', 'ellipsoid', 'elliptic_cylinder', 'capsule', 'torus',
)

# Default number of edges around the largest circumference of lofted shapes.
DEFAULT_SEGMENTS = 48


def _check_positive(**values):
    """Raise ParameterError unless every value is a finite number > 0."""
    for name, value in values.items():
        if not (isinstance(value, (int, float, np.floating, np.integer))
                and math.isfinite(value) and value > 0):
            raise ParameterError(f'{name} must be a finite number > 0, got {value!r}')


def _check_count(name, value, minimum):
    """Raise ParameterError unless value is an integer >= minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ParameterError(f'{name} must be an integer >= {minimum}, got {value!r}')


def _loft(rings, segments):
    """
    Return a closed mesh through elliptic rings stacked from a bottom pole to a top pole.

    Parameters
    ----------
    rings
        (k, 3) float64, metres: rows (rx, ry, z), an axis-aligned ellipse of semi-axes
            rx (along x) and ry (along y) at height z. The first and last rows must have
            rx = ry = 0 (poles). The profile may go down again (e.g. the inside of a cup); the
            surface normal is d/dtheta x d/ds, outward when the material is on the inner side of
            the profile walked from the bottom pole.
    segments
        Number of vertices per ring (>= 3).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    rings = np.asarray(rings, dtype=np.float64)
    theta = 2.0 * np.pi * np.arange(segments) / segments
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    vertices = []
    ring_index = []
    count = 0
    for rx, ry, z in rings:
        if rx == 0.0 and ry == 0.0:
            vertices.append(np.array([[0.0, 0.0, z]]))
            ring_index.append(np.full(segments, count, dtype=np.int64))
            count += 1
        else:
            vertices.append(np.column_stack([rx * cos_t, ry * sin_t, np.full(segments, z)]))
            ring_index.append(count + np.arange(segments, dtype=np.int64))
            count += segments
    faces = []
    for a, b in zip(ring_index[:-1], ring_index[1:]):
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        faces.append(np.column_stack([a, a1, b1]))
        faces.append(np.column_stack([a, b1, b]))
    faces = np.concatenate(faces)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (
        faces[:, 2] != faces[:, 0])
    return np.concatenate(vertices), faces[keep]


class _Profile:
    """A piecewise profile of rings (rx, ry, z), sampled with a target edge length."""

    def __init__(self, spacing):
        self.spacing = spacing
        self.rows = []

    def point(self, rx, ry, z):
        """Append one ring."""
        self.rows.append((float(rx), float(ry), float(z)))

    def curve(self, function, length):
        """Append rings function(s) for s in (0, 1], with about length / spacing steps."""
        steps = max(1, int(math.ceil(length / self.spacing)))
        for s in np.arange(1, steps + 1) / steps:
            self.point(*function(s))

    def line(self, rx, ry, z):
        """Append rings on the straight segment from the last ring to (rx, ry, z)."""
        x0, y0, z0 = self.rows[-1]
        length = math.hypot(max(abs(rx - x0), abs(ry - y0)), z - z0)
        self.curve(lambda s: (x0 + s * (rx - x0), y0 + s * (ry - y0), z0 + s * (z - z0)),
                   length)

    def array(self):
        """Return the rings as a (k, 3) float64 array."""
        return np.array(self.rows, dtype=np.float64)


def _smoothstep(s):
    """Return the C1 blend 3 s^2 - 2 s^3 (0 at s = 0, 1 at s = 1, zero slope at both)."""
    return s * s * (3.0 - 2.0 * s)


def _disk_rings(profile, rx, ry, z, outward):
    """Append rings of a flat elliptic cap at height z, towards or away from the axis."""
    steps = max(1, int(math.ceil(max(rx, ry) / profile.spacing)))
    fractions = np.arange(1, steps + 1) / steps
    if not outward:
        fractions = fractions[::-1][1:]
        for f in fractions:
            profile.point(f * rx, f * ry, z)
        profile.point(0.0, 0.0, z)
        return
    for f in fractions:
        profile.point(f * rx, f * ry, z)


def _grid_faces(cells_u, cells_v, vertices_u, vertices_v, offset=0):
    """
    Return the triangles of a grid of vertices numbered ``offset + i * vertices_v + j``.

    Cell (i, j) has corners (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1), the next row or
    column taken modulo the vertex count (so ``cells_u = vertices_u`` closes the grid in u, as
    a torus needs), split into the triangles (a, b, c) and (a, c, d): counter-clockwise seen
    from the side u x v points to. All (a, b, c) triangles come first.

    Returns
    -------
    (2 * cells_u * cells_v, 3) int64

    """
    i, j = np.meshgrid(np.arange(cells_u), np.arange(cells_v), indexing='ij')
    i1, j1 = (i + 1) % vertices_u, (j + 1) % vertices_v
    a = (i * vertices_v + j).ravel() + offset
    b = (i1 * vertices_v + j).ravel() + offset
    c = (i1 * vertices_v + j1).ravel() + offset
    d = (i * vertices_v + j1).ravel() + offset
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]).astype(
        np.int64)


def _icosphere_unit(subdivisions):
    """Return a unit icosphere (vertices on the unit sphere) as float64 / int64 arrays."""
    _check_count('subdivisions', subdivisions, 0)
    if subdivisions > 6:
        raise ParameterError(f'subdivisions must be <= 6 (81920 faces), got {subdivisions}')
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    return vertices, np.asarray(mesh.faces, dtype=np.int64)


def sphere(radius=0.04, subdivisions=3):
    """
    Return a sphere centred on the origin.

    Parameters
    ----------
    radius
        Metres (> 0).
    subdivisions
        Icosphere level; 20 * 4**subdivisions faces (3: 1280, 4: 5120).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64); every vertex lies on the sphere.

    """
    _check_positive(radius=radius)
    vertices, faces = _icosphere_unit(subdivisions)
    return vertices * radius, faces


def ellipsoid(a=0.05, b=0.035, c=0.025, subdivisions=3):
    """
    Return the ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 centred on the origin.

    Parameters
    ----------
    a, b, c
        Semi-axes along x, y, z, metres (> 0).
    subdivisions
        Icosphere level; 20 * 4**subdivisions faces.

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64); every vertex lies on the surface.

    """
    _check_positive(a=a, b=b, c=c)
    vertices, faces = _icosphere_unit(subdivisions)
    return vertices * np.array([a, b, c]), faces


def elliptic_cylinder(a=0.03, b=0.02, length=0.1, segments=DEFAULT_SEGMENTS):
    """
    Return a capped elliptic cylinder x^2/a^2 + y^2/b^2 = 1, |z| <= length / 2.

    The caps are flat ellipses at z = -+length/2, meshed as concentric rings.

    Parameters
    ----------
    a, b
        End-ellipse semi-axes along x and y, metres (> 0).
    length
        Along z, metres (> 0).
    segments
        Vertices around the ellipse (>= 8).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(a=a, b=b, length=length)
    _check_count('segments', segments, 8)
    spacing = 2.0 * math.pi * max(a, b) / segments
    profile = _Profile(spacing)
    profile.point(0.0, 0.0, -length / 2)
    _disk_rings(profile, a, b, -length / 2, outward=True)
    profile.line(a, b, length / 2)
    _disk_rings(profile, a, b, length / 2, outward=False)
    return _loft(profile.array(), segments)


def can(radius=0.033, height=0.115, segments=DEFAULT_SEGMENTS):
    """
    Return a drink can: a circular cylinder with flat ends, standing on z = 0.

    Default: 66 mm diameter, 115 mm tall (a 330 ml can without its rims).
    Volume pi r^2 h, area 2 pi r (r + h).

    Parameters
    ----------
    radius, height
        Metres (> 0).
    segments
        Vertices around the circumference (>= 8).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(radius=radius, height=height)
    vertices, faces = elliptic_cylinder(radius, radius, height, segments)
    vertices = vertices + np.array([0.0, 0.0, height / 2])
    return vertices, faces


def capsule(radius=0.02, length=0.08, segments=DEFAULT_SEGMENTS):
    """
    Return a capsule: a cylinder of the given length with hemispherical ends, axis z.

    Centred on the origin; total extent along z is length + 2 * radius.
    Volume pi r^2 length + 4/3 pi r^3, area 2 pi r length + 4 pi r^2.

    Parameters
    ----------
    radius
        Of the cylinder and the hemispheres, metres (> 0).
    length
        Of the cylindrical part, metres (> 0).
    segments
        Vertices around the circumference (>= 8).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(radius=radius, length=length)
    _check_count('segments', segments, 8)
    spacing = 2.0 * math.pi * radius / segments
    half = length / 2
    profile = _Profile(spacing)
    profile.point(0.0, 0.0, -half - radius)
    arc = math.pi / 2 * radius

    def bottom(s):
        angle = s * math.pi / 2
        return (radius * math.sin(angle), radius * math.sin(angle),
                -half - radius * math.cos(angle))

    def top(s):
        angle = s * math.pi / 2
        return (radius * math.cos(angle), radius * math.cos(angle),
                half + radius * math.sin(angle))

    profile.curve(bottom, arc)
    profile.line(radius, radius, half)
    profile.curve(top, arc)
    rows = profile.array()
    rows[-1, :2] = 0.0
    return _loft(rows, segments)


def torus(major_radius=0.04, minor_radius=0.012, segments=DEFAULT_SEGMENTS, tube_segments=None):
    """
    Return a torus around the z axis, centred on the origin.

    Volume 2 pi^2 R r^2, area 4 pi^2 R r (R major, r minor radius).

    Parameters
    ----------
    major_radius
        Distance from the z axis to the tube's centre circle, metres.
    minor_radius
        Tube radius, metres (0 < minor_radius < major_radius).
    segments
        Vertices around the z axis (>= 8).
    tube_segments
        Vertices around the tube (>= 6); default about segments * r / R,
            at least 12.

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(major_radius=major_radius, minor_radius=minor_radius)
    if minor_radius >= major_radius:
        raise ParameterError(
            f'minor_radius ({minor_radius}) must be smaller than major_radius ({major_radius})')
    _check_count('segments', segments, 8)
    if tube_segments is None:
        tube_segments = max(12, int(round(segments * minor_radius / major_radius * 2.0)))
    _check_count('tube_segments', tube_segments, 6)
    u = 2.0 * np.pi * np.arange(segments) / segments
    v = 2.0 * np.pi * np.arange(tube_segments) / tube_segments
    uu, vv = np.meshgrid(u, v, indexing='ij')
    rho = major_radius + minor_radius * np.cos(vv)
    vertices = np.column_stack([
        (rho * np.cos(uu)).ravel(), (rho * np.sin(uu)).ravel(),
        (minor_radius * np.sin(vv)).ravel()])
    return vertices, _grid_faces(segments, tube_segments, segments, tube_segments)


def plane_patch(width=0.1, height=0.08, resolution=20):
    """
    Return an open, flat rectangular patch in the plane z = 0, normal +z, centred on 0.

    Parameters
    ----------
    width
        Extent along x, metres (> 0).
    height
        Extent along y, metres (> 0).
    resolution
        Cells along the longer side (>= 1); 2 triangles per cell.

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64). Not closed.

    """
    _check_positive(width=width, height=height)
    _check_count('resolution', resolution, 1)
    nx = max(1, int(round(resolution * width / max(width, height))))
    ny = max(1, int(round(resolution * height / max(width, height))))
    x = np.linspace(-width / 2, width / 2, nx + 1)
    y = np.linspace(-height / 2, height / 2, ny + 1)
    xx, yy = np.meshgrid(x, y, indexing='ij')
    vertices = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    return vertices, _grid_faces(nx, ny, nx + 1, ny + 1)


def box(size=(0.06, 0.08, 0.12), resolution=24):
    """
    Return a closed box with sharp edges, each face a regular grid, standing on z = 0.

    Default 60 x 80 x 120 mm (a small food box). Centred on the z axis.

    Parameters
    ----------
    size
        (3,) extents along x, y, z, metres (> 0).
    resolution
        Grid cells along the longest edge (>= 1); shorter edges get proportionally
            fewer (at least 1).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    try:
        size = tuple(float(s) for s in np.asarray(size, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError):
        raise ParameterError(f'size must be three numbers (metres), got {size!r}') from None
    if len(size) != 3:
        raise ParameterError(f'size must have 3 entries, got {len(size)}')
    _check_positive(size_x=size[0], size_y=size[1], size_z=size[2])
    _check_count('resolution', resolution, 1)
    counts = [max(1, int(round(resolution * s / max(size)))) for s in size]
    half = np.array(size) / 2
    vertices, faces = [], []
    offset = 0
    # Each face: the fixed axis, its side, and the two in-plane axes ordered so u x v = normal.
    for axis in range(3):
        for side in (-1.0, 1.0):
            u_axis, v_axis = (axis + 1) % 3, (axis + 2) % 3
            if side < 0:
                u_axis, v_axis = v_axis, u_axis
            nu, nv = counts[u_axis], counts[v_axis]
            u = np.linspace(-half[u_axis], half[u_axis], nu + 1)
            v = np.linspace(-half[v_axis], half[v_axis], nv + 1)
            uu, vv = np.meshgrid(u, v, indexing='ij')
            points = np.zeros((uu.size, 3))
            points[:, axis] = side * half[axis]
            points[:, u_axis] = uu.ravel()
            points[:, v_axis] = vv.ravel()
            vertices.append(points)
            faces.append(_grid_faces(nu, nv, nu + 1, nv + 1, offset))
            offset += len(points)
    vertices = np.concatenate(vertices)
    faces = np.concatenate(faces)
    # Merge the shared edge vertices of neighbouring faces exactly (they are bit-identical).
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    vertices = unique + np.array([0.0, 0.0, half[2]])
    return vertices, inverse.reshape(-1)[faces].astype(np.int64)


def bottle(body_radius=0.033, body_height=0.13, shoulder_height=0.04, neck_radius=0.013,
           neck_height=0.025, fillet=0.005, segments=DEFAULT_SEGMENTS):
    """
    Return a round 500 ml water bottle, a surface of revolution about z.

    Profile from the bottom (z = 0): a flat base, a fillet of radius ``fillet`` into the
    cylindrical body of radius ``body_radius`` (body from z = 0 to ``body_height``), a smooth
    shoulder (radius blended with 3 s^2 - 2 s^3, tangent to body and neck) over
    ``shoulder_height``, a cylindrical neck of radius ``neck_radius`` and height ``neck_height``,
    and a flat top. Total height body_height + shoulder_height + neck_height (default 0.195 m).

    Parameters
    ----------
    body_radius, body_height, shoulder_height, neck_radius, neck_height, fillet
        Metres.
    segments
        Vertices around the circumference (>= 8).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    return elliptic_bottle(body_radius, body_radius, body_height, shoulder_height, neck_radius,
                           neck_height, fillet, segments)


def elliptic_bottle(body_a=0.04, body_b=0.022, body_height=0.12, shoulder_height=0.035,
                    neck_radius=0.012, neck_height=0.022, fillet=0.004,
                    segments=DEFAULT_SEGMENTS):
    """
    Return a bottle with an elliptic body and a round neck (a shampoo bottle).

    Every horizontal section is an axis-aligned ellipse: semi-axes (body_a, body_b) along x, y
    over the body (z from 0 to body_height), blended smoothly over the shoulder into the circle
    of radius neck_radius, which continues as the neck up to a flat top. The base is flat with a
    fillet of radius ``fillet`` (the section offsets by the same amount on both axes).

    Parameters
    ----------
    body_a, body_b
        Body semi-axes along x and y, metres (> neck_radius).
    body_height, shoulder_height, neck_height, fillet
        Metres (> 0).
    neck_radius
        Metres (> 0).
    segments
        Vertices around the circumference (>= 8).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(body_a=body_a, body_b=body_b, body_height=body_height,
                    shoulder_height=shoulder_height, neck_radius=neck_radius,
                    neck_height=neck_height, fillet=fillet)
    _check_count('segments', segments, 8)
    if neck_radius >= min(body_a, body_b):
        raise ParameterError(
            f'neck_radius ({neck_radius}) must be smaller than the body semi-axes '
            f'({body_a}, {body_b})')
    if fillet >= min(body_a - neck_radius, body_b, body_height / 2):
        raise ParameterError(
            f'fillet ({fillet}) is too large for the body: it must be below '
            f'{min(body_a - neck_radius, body_b, body_height / 2)} m (body_a - neck_radius, '
            f'body_b and body_height / 2)')
    spacing = 2.0 * math.pi * max(body_a, body_b) / segments
    profile = _Profile(spacing)
    profile.point(0.0, 0.0, 0.0)
    _disk_rings(profile, body_a - fillet, body_b - fillet, 0.0, outward=True)

    def base_fillet(s):
        angle = s * math.pi / 2
        grow = fillet * math.sin(angle)
        return body_a - fillet + grow, body_b - fillet + grow, fillet * (1.0 - math.cos(angle))

    profile.curve(base_fillet, math.pi / 2 * fillet)
    profile.line(body_a, body_b, body_height)

    def shoulder(s):
        w = _smoothstep(s)
        return (body_a + (neck_radius - body_a) * w, body_b + (neck_radius - body_b) * w,
                body_height + s * shoulder_height)

    profile.curve(shoulder, math.hypot(body_a - neck_radius, shoulder_height))
    top = body_height + shoulder_height + neck_height
    profile.line(neck_radius, neck_radius, top)
    _disk_rings(profile, neck_radius, neck_radius, top, outward=False)
    return _loft(profile.array(), segments)


def _union(parts):
    """Return the boolean union of closed meshes [(vertices, faces), ...] via manifold3d."""
    try:
        import manifold3d  # noqa: F401
    except ImportError as error:
        raise ImportError(
            'this built-in object is a boolean union and needs the manifold3d package: '
            'pip install manifold3d') from error
    meshes = [trimesh.Trimesh(v, f, process=False) for v, f in parts]
    result = trimesh.boolean.union(meshes, engine='manifold')
    vertices = np.asarray(result.vertices, dtype=np.float64)
    # manifold3d computes in float32: put the vertices kept from the inputs back at their exact
    # float64 positions (new vertices on the intersection curves keep float32 precision, ~1e-9 m).
    originals = np.concatenate([np.asarray(v, dtype=np.float64) for v, _ in parts])
    distance, nearest = scipy.spatial.cKDTree(originals).query(vertices)
    snap = distance < 1e-7
    vertices[snap] = originals[nearest[snap]]
    return vertices, np.asarray(result.faces, dtype=np.int64)


def duck(subdivisions=4):
    """
    Return a rubber duck: body, head and beak ellipsoids united into one closed shell.

    Dimensions (metres), each part an axis-aligned ellipsoid (centre; semi-axes x, y, z):
    body (0, 0, 0.026; 0.046, 0.033, 0.026) resting on z = 0; head (0.024, 0, 0.064;
    0.019, 0.018, 0.018); beak (0.046, 0, 0.061; 0.012, 0.009, 0.004). Overall
    0.104 x 0.066 x 0.082 m (x from -0.046 to 0.058), facing +x.

    Parameters
    ----------
    subdivisions
        Icosphere level of the body (>= 1); head and beak use one level less.

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64); about 6.5k faces by default.

    """
    _check_count('subdivisions', subdivisions, 1)
    parts = []
    for center, axes, level in (
            ((0.0, 0.0, 0.026), (0.046, 0.033, 0.026), subdivisions),
            ((0.024, 0.0, 0.064), (0.019, 0.018, 0.018), subdivisions - 1),
            ((0.046, 0.0, 0.061), (0.012, 0.009, 0.004), subdivisions - 1)):
        vertices, faces = ellipsoid(*axes, subdivisions=level)
        parts.append((vertices + np.array(center), faces))
    return _union(parts)


def _tube(path, radius, segments):
    """
    Return a closed tube of circular section swept along a polyline in the xz plane.

    Parameters
    ----------
    path
        (k, 3) float64 metres, points with y = 0; the section lies in the plane spanned
            by y and the in-plane normal of the path.
    radius
        Tube radius, metres.
    segments
        Vertices around the section.

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64), with flat end caps.

    """
    path = np.asarray(path, dtype=np.float64)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    y_axis = np.array([0.0, 1.0, 0.0])
    normal = np.cross(y_axis, tangent)
    angle = 2.0 * np.pi * np.arange(segments) / segments
    rings = (path[:, None, :]
             + radius * (np.cos(angle)[None, :, None] * normal[:, None, :]
                         + np.sin(angle)[None, :, None] * y_axis[None, None, :]))
    k = len(path)
    vertices = np.concatenate([rings.reshape(-1, 3), path[[0, -1]]])
    start, end = k * segments, k * segments + 1
    faces = []
    for i in range(k - 1):
        a = i * segments + np.arange(segments)
        b = a + segments
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        faces.append(np.column_stack([a, b, b1]))
        faces.append(np.column_stack([a, b1, a1]))
    first = np.arange(segments)
    last = (k - 1) * segments + np.arange(segments)
    faces.append(np.column_stack([np.full(segments, start), first, np.roll(first, -1)]))
    faces.append(np.column_stack([np.full(segments, end), np.roll(last, -1), last]))
    faces = np.concatenate(faces).astype(np.int64)
    # Orientation depends on the path's turning sense: make the signed volume positive.
    signed = np.einsum('ij,ij->i', vertices[faces[:, 0]],
                       np.cross(vertices[faces[:, 1]], vertices[faces[:, 2]])).sum()
    if signed < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def mug(outer_radius=0.04, height=0.095, wall=0.005, base=0.008, handle_radius=0.025,
        handle_thickness=0.0055, segments=DEFAULT_SEGMENTS):
    """
    Return a mug: a revolved open cup with a C-shaped handle on the +x side.

    The cup is a surface of revolution about z: flat base on z = 0 with a 4 mm fillet, outer
    wall of radius ``outer_radius`` up to ``height``, a rim rounded with a half circle over the
    wall thickness, the inner wall (radius outer_radius - wall) down to the inner bottom at
    z = ``base`` (3 mm fillet). The handle is a tube of radius ``handle_thickness`` whose
    centre line is a half circle of radius ``handle_radius`` centred at (outer_radius, 0,
    height / 2) in the xz plane, with straight ends reaching into the wall; it is united with
    the cup into one closed shell (genus 1).

    Parameters
    ----------
    outer_radius, height, wall, base, handle_radius, handle_thickness
        Metres.
    segments
        Vertices around the cup's circumference (>= 16).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64).

    """
    _check_positive(outer_radius=outer_radius, height=height, wall=wall, base=base,
                    handle_radius=handle_radius, handle_thickness=handle_thickness)
    _check_count('segments', segments, 16)
    inner = outer_radius - wall
    if inner <= 0.004 or base >= height - wall or 2 * (handle_radius + handle_thickness) >= height:
        raise ParameterError('mug dimensions are inconsistent: need wall < outer_radius - 4 mm, '
                             'base < height - wall and the handle shorter than the cup')
    # The handle's end sections must lie inside the wall.
    if math.hypot(outer_radius - wall / 2, handle_thickness) >= outer_radius:
        raise ParameterError('handle_thickness is too large for the wall thickness')
    outer_fillet, inner_fillet = min(0.004, wall), min(0.003, inner / 2)
    spacing = 2.0 * math.pi * outer_radius / segments
    profile = _Profile(spacing)
    profile.point(0.0, 0.0, 0.0)
    _disk_rings(profile, outer_radius - outer_fillet, outer_radius - outer_fillet, 0.0,
                outward=True)

    def fillet_out(s):
        angle = s * math.pi / 2
        r = outer_radius - outer_fillet + outer_fillet * math.sin(angle)
        return r, r, outer_fillet * (1.0 - math.cos(angle))

    profile.curve(fillet_out, math.pi / 2 * outer_fillet)
    profile.line(outer_radius, outer_radius, height - wall / 2)

    def rim(s):
        angle = s * math.pi
        r = outer_radius - wall / 2 + wall / 2 * math.cos(angle)
        return r, r, height - wall / 2 + wall / 2 * math.sin(angle)

    profile.curve(rim, math.pi * wall / 2)
    profile.line(inner, inner, base + inner_fillet)

    def fillet_in(s):
        angle = s * math.pi / 2
        r = inner - inner_fillet + inner_fillet * math.cos(angle)
        return r, r, base + inner_fillet * (1.0 - math.sin(angle))

    profile.curve(fillet_in, math.pi / 2 * inner_fillet)
    _disk_rings(profile, inner - inner_fillet, inner - inner_fillet, base, outward=False)
    cup = _loft(profile.array(), segments)

    # Handle centre line: stub in, half circle out and around, stub back into the wall.
    zc = height / 2
    x_in = outer_radius - wall / 2
    stub = np.linspace(x_in, outer_radius, 3)
    arc_steps = max(8, int(math.ceil(math.pi * handle_radius / spacing)))
    arc_steps += arc_steps % 2  # even: a ring at the handle's outermost point
    angles = np.linspace(-math.pi / 2, math.pi / 2, arc_steps + 1)
    path = np.concatenate([
        np.column_stack([stub, np.zeros(3), np.full(3, zc - handle_radius)])[:-1],
        np.column_stack([outer_radius + handle_radius * np.cos(angles),
                         np.zeros(len(angles)), zc + handle_radius * np.sin(angles)]),
        np.column_stack([stub[::-1], np.zeros(3), np.full(3, zc + handle_radius)])[1:],
    ])
    handle = _tube(path, handle_thickness, max(12, segments // 3))
    return _union([cup, handle])


_BUILDERS = {
    'duck': duck,
    'bottle': bottle,
    'elliptic_bottle': elliptic_bottle,
    'can': can,
    'box': box,
    'mug': mug,
    'sphere': sphere,
    'ellipsoid': ellipsoid,
    'elliptic_cylinder': elliptic_cylinder,
    'capsule': capsule,
    'torus': torus,
}


def builtin_object(name):
    """
    Return the built-in object ``name`` (one of BUILTIN_OBJECTS) at its default size.

    Parameters
    ----------
    name
        E.g. 'duck', 'bottle', 'mug' (case-sensitive).

    Returns
    -------
    vertices, faces : tuple of numpy.ndarray
        (vertices (n, 3) float64 metres, faces (m, 3) int64), closed and outward.

    Raises
    ------
    ParameterError
        Unknown name (the message lists the known ones).

    """
    try:
        builder = _BUILDERS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f'unknown built-in object {name!r}; known: {", ".join(BUILTIN_OBJECTS)}') from None
    return builder()
