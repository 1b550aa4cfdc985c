"""
The linearised soft-finger limit surface: an inscribed polytope of the unit ball (no ROS).

Linearisation. At unit normal force the admissible ``(T . t1, T . t2, tau / e) / mu`` form the
unit ball. It is replaced by an inscribed polytope Q (``friction_polytope``): ``n_edges``
tangential directions on each of the latitudes ``j pi / (2 m)``, ``|j| < m``,
``m = max(1, round(n_edges / 4))``, all rings aligned, plus the two poles (8 edges: the
equator, +-45 degrees and the poles, 26 vertices). Q lies inside the ball, so the force is
conservative (>= the elliptic answer). It contains the ball of radius ``rho = polytope_inradius
(n_edges)`` (0.8629 for 8 edges), so the force is at most the elliptic answer at friction
``rho mu``; when the contact points lie on the common normal line (no squeeze torque) the
problem is homogeneous in mu and that is the elliptic answer divided by rho. Along pure
friction the ratio is cos(pi / n_edges) (0.924 for 8), along a generator 1.

Used by ``holding`` (the minimum grip force) and its solvers in ``statics``.
"""

import functools
import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from scipy.spatial import ConvexHull

__all__ = ['DEFAULT_FRICTION_EDGES', 'friction_edges', 'friction_polytope', 'polytope_inradius']

#: Default number of tangential directions of the linearised limit surface.
DEFAULT_FRICTION_EDGES = 8


def friction_edges(n_edges):
    """Return ``n_edges`` as an int >= 3; raise ``ParameterError`` otherwise."""
    if isinstance(n_edges, bool) or not isinstance(n_edges, (int, np.integer)) or n_edges < 3:
        raise ParameterError(f'n_edges must be an integer >= 3, got {n_edges!r}')
    return int(n_edges)


def _bands(n_edges):
    """Return the checked ``n_edges`` and the m of the latitudes ``j pi / (2 m)`` of Q."""
    n_edges = friction_edges(n_edges)
    return n_edges, max(1, int(round(n_edges / 4.0)))


@functools.lru_cache(maxsize=32)
def friction_polytope(n_edges=DEFAULT_FRICTION_EDGES):
    """
    Return the inscribed polytope Q of the unit ball used for the limit surface.

    Coordinates are ``(T . t1, T . t2, tau / e) / (mu f_n)``. The vertices are ``n_edges``
    directions ``phi_k = 2 pi k / n_edges`` on each latitude ``theta_j = j pi / (2 m)``,
    ``|j| < m``, ``m = max(1, round(n_edges / 4))``, and the poles ``(0, 0, +-1)``.

    Parameters
    ----------
    n_edges : int
        Tangential directions per latitude, >= 3.

    Returns
    -------
    vertices : (v, 3) float64, unit
        Vertices (the generators of the LP), on the unit sphere.
    facet_normals : (k, 3) float64, unit
        Outward facet normals h.
    facet_offsets : (k,) float64
        Offsets g > 0: Q = {y : h . y <= g for every facet}.

    """
    n_edges, m = _bands(n_edges)
    phi = 2.0 * math.pi * np.arange(n_edges) / n_edges
    rings = []
    for j in range(-m + 1, m):
        theta = j * math.pi / (2.0 * m)
        rings.append(np.column_stack([math.cos(theta) * np.cos(phi),
                                      math.cos(theta) * np.sin(phi),
                                      np.full(n_edges, math.sin(theta))]))
    rings.append(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    vertices = np.concatenate(rings)
    hull = ConvexHull(vertices)
    # Qhull triangulates the planar quadrilaterals: keep one row per plane.
    equations = np.unique(np.round(hull.equations, 12), axis=0)
    normals = equations[:, :3] / np.linalg.norm(equations[:, :3], axis=1)[:, None]
    offsets = -equations[:, 3] / np.linalg.norm(equations[:, :3], axis=1)
    for array in (vertices, normals, offsets):
        array.setflags(write=False)
    return vertices, normals, offsets


def polytope_inradius(n_edges=DEFAULT_FRICTION_EDGES):
    """
    Return rho, the radius of the largest ball about the origin inside ``friction_polytope``.

    The facets are the trapezoids between consecutive latitudes a < b (triangles at the poles),
    symmetric about their mid meridian. The plane of such a facet contains its horizontal edges,
    perpendicular to the mid meridian plane, so its distance to the origin is the distance of
    the line through the edge midpoints ``(c cos a, sin a)`` and ``(c cos b, sin b)``,
    ``c = cos(pi / n_edges)``, in that plane::

        rho = min over bands of  c sin(b - a) / sqrt(c^2 (cos b - cos a)^2 + (sin b - sin a)^2)

    Parameters
    ----------
    n_edges : int
        As for ``friction_polytope``.

    Returns
    -------
    float
        0.5774 for 4 edges (octahedron), 0.8629 for 8, 0.9351 for 12, 0.9626 for 16.

    """
    n_edges, m = _bands(n_edges)
    c = math.cos(math.pi / n_edges)
    best = math.inf
    for j in range(m):
        a, b = j * math.pi / (2.0 * m), (j + 1) * math.pi / (2.0 * m)
        distance = c * math.sin(b - a) / math.hypot(c * (math.cos(b) - math.cos(a)),
                                                    math.sin(b) - math.sin(a))
        best = min(best, distance)
    return best
