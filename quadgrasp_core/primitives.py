"""
Procedural meshes: the primitive solids and the builders they share with the demo objects.

The solids (``sphere``, ``ellipsoid``, ``elliptic_cylinder``, ``capsule``, ``torus``, ``box``,
``plane_patch``) return ``(vertices (n, 3) float64 metres, faces (m, 3) int64)``, faces
counter-clockwise seen from outside, bit-identical for the same arguments. The sphere,
ellipsoid, elliptic cylinder, capsule and torus are centred on the origin with their axes along
x, y, z; the box stands on ``z = 0``; only ``plane_patch`` is an open surface. The builders
(``loft``, ``Profile``, ``disk_rings``, ``grid_faces``, ``icosphere_unit``, the argument checks)
make the pieces. Used by ``msg_adapters.moveit`` (MoveIt primitives) and by
``presentation.shapes`` / ``presentation.demo_objects`` (the built-in objects).
"""

import functools
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
import trimesh

__all__ = ['DEFAULT_SEGMENTS', 'Profile', 'box', 'capsule', 'check_count', 'check_positive',
           'disk_rings', 'ellipsoid', 'elliptic_cylinder', 'grid_faces', 'icosphere_unit', 'loft',
           'plane_patch', 'smoothstep', 'sphere', 'torus']

# Default number of edges around the largest circumference of lofted shapes.
DEFAULT_SEGMENTS = 48


def check_positive(**values):
    """Raise ParameterError unless every value is a finite number > 0."""
    for name, value in values.items():
        if not (isinstance(value, (int, float, np.floating, np.integer))
                and math.isfinite(value) and value > 0):
            raise ParameterError(f'{name} must be a finite number > 0, got {value!r}')


def check_count(name, value, minimum):
    """Raise ParameterError unless value is an integer >= minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ParameterError(f'{name} must be an integer >= {minimum}, got {value!r}')


def loft(rings, segments):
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


class Profile:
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


def smoothstep(s):
    """Return the C1 blend 3 s^2 - 2 s^3 (0 at s = 0, 1 at s = 1, zero slope at both)."""
    return s * s * (3.0 - 2.0 * s)


def disk_rings(profile, rx, ry, z, outward):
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


def grid_faces(cells_u, cells_v, vertices_u, vertices_v, offset=0):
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


def icosphere_unit(subdivisions):
    """Return a unit icosphere (vertices on the unit sphere) as float64 / int64 arrays."""
    check_count('subdivisions', subdivisions, 0)
    if subdivisions > 6:
        raise ParameterError(f'subdivisions must be <= 6 (81920 faces), got {subdivisions}')
    vertices, faces = _unit_icosphere(int(subdivisions))
    return vertices.copy(), faces.copy()


@functools.lru_cache(maxsize=7)
def _unit_icosphere(subdivisions):
    """
    Return the read-only arrays of the unit icosphere of a subdivision level, made once.

    A ``trimesh.Trimesh`` is a reference cycle (its cache holds its bound methods), freed only
    by a full garbage collection, whose pause then lands on whatever runs: made once per level
    (7 levels, 4 MB in all), the spheres of tests, demos and the fuzz bench leave none behind.
    """
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    vertices = np.array(mesh.vertices, dtype=np.float64)
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    faces = np.array(mesh.faces, dtype=np.int64)
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return vertices, faces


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
    check_positive(radius=radius)
    vertices, faces = icosphere_unit(subdivisions)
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
    check_positive(a=a, b=b, c=c)
    vertices, faces = icosphere_unit(subdivisions)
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
    check_positive(a=a, b=b, length=length)
    check_count('segments', segments, 8)
    spacing = 2.0 * math.pi * max(a, b) / segments
    profile = Profile(spacing)
    profile.point(0.0, 0.0, -length / 2)
    disk_rings(profile, a, b, -length / 2, outward=True)
    profile.line(a, b, length / 2)
    disk_rings(profile, a, b, length / 2, outward=False)
    return loft(profile.array(), segments)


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
    check_positive(radius=radius, length=length)
    check_count('segments', segments, 8)
    spacing = 2.0 * math.pi * radius / segments
    half = length / 2
    profile = Profile(spacing)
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
    return loft(rows, segments)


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
    check_positive(major_radius=major_radius, minor_radius=minor_radius)
    if minor_radius >= major_radius:
        raise ParameterError(
            f'minor_radius ({minor_radius}) must be smaller than major_radius ({major_radius})')
    check_count('segments', segments, 8)
    if tube_segments is None:
        tube_segments = max(12, int(round(segments * minor_radius / major_radius * 2.0)))
    check_count('tube_segments', tube_segments, 6)
    u = 2.0 * np.pi * np.arange(segments) / segments
    v = 2.0 * np.pi * np.arange(tube_segments) / tube_segments
    uu, vv = np.meshgrid(u, v, indexing='ij')
    rho = major_radius + minor_radius * np.cos(vv)
    vertices = np.column_stack([
        (rho * np.cos(uu)).ravel(), (rho * np.sin(uu)).ravel(),
        (minor_radius * np.sin(vv)).ravel()])
    return vertices, grid_faces(segments, tube_segments, segments, tube_segments)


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
    check_positive(width=width, height=height)
    check_count('resolution', resolution, 1)
    nx = max(1, int(round(resolution * width / max(width, height))))
    ny = max(1, int(round(resolution * height / max(width, height))))
    x = np.linspace(-width / 2, width / 2, nx + 1)
    y = np.linspace(-height / 2, height / 2, ny + 1)
    xx, yy = np.meshgrid(x, y, indexing='ij')
    vertices = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    return vertices, grid_faces(nx, ny, nx + 1, ny + 1)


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
    check_positive(size_x=size[0], size_y=size[1], size_z=size[2])
    check_count('resolution', resolution, 1)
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
            faces.append(grid_faces(nu, nv, nu + 1, nv + 1, offset))
            offset += len(points)
    vertices = np.concatenate(vertices)
    faces = np.concatenate(faces)
    # Merge the shared edge vertices of neighbouring faces exactly (they are bit-identical).
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    vertices = unique + np.array([0.0, 0.0, half[2]])
    return vertices, inverse.reshape(-1)[faces].astype(np.int64)
