"""
Mesh builders shared by the procedural shapes: lofted rings, grids, icospheres, argument checks.

Every builder returns ``(vertices (n, 3) float64 metres, faces (m, 3) int64)`` or the pieces of
one, faces counter-clockwise seen from outside (``shapes`` has the conventions). Used by
``primitives`` (the test primitives) and ``demo_objects`` (the built-in demo objects).
"""

import functools
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
import trimesh

__all__ = ['DEFAULT_SEGMENTS', 'Profile', 'check_count', 'check_positive', 'disk_rings',
           'grid_faces', 'icosphere_unit', 'loft', 'smoothstep']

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
