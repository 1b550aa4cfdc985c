"""
Mass properties of a triangle mesh: volume, mass, centre of mass and inertia tensor.

For a closed, consistently outward-oriented triangle mesh the integrals are exact (up to
rounding): every face ``(a, b, c)`` spans a signed tetrahedron with the origin, of signed volume
``det / 6`` with ``det = a . (b x c)``, and the volume integrals of 1, x and x x^T over the solid
are the sums over those tetrahedra of::

    V_f = det / 6
    S_f = det / 24 (a + b + c)
    C_f = det / 120 (a a^T + b b^T + c c^T + s s^T),    s = a + b + c

(the second-moment formula of a tetrahedron with one vertex at the origin). The coordinates are
first centred on the mean vertex, so that these sums do not cancel catastrophically for an
object far from the origin. The inertia about the centre of mass is
``rho (trace(C) I - C)`` with C the second moment about the centre of mass (parallel axis
theorem: ``C_com = C - V g g^T``, g the centroid).

An open mesh (an edge not shared by exactly two faces) or an inconsistently oriented one has no
inside: its properties are then those of the convex hull of its vertices
(``scipy.spatial.ConvexHull``), and ``MassProperties.warning`` says so. The hull over-estimates
the volume of a concave object and moves its centre of mass: a caller that knows the mass
should pass ``mass=``.
"""

import dataclasses

import numpy as np
from quadgrasp_core.decomposition.meshes import edge_statistics, validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.vectors import positive
from scipy.spatial import ConvexHull, QhullError

__all__ = ['DEFAULT_DENSITY', 'MassProperties', 'box_inertia', 'mass_properties']

#: Density assumed when neither ``density`` nor ``mass`` is given, kg/m^3. Household objects are
#: mostly hollow or porous for their outer surface (bottles, boxes, packaging, tools with
#: handles): their effective densities range from about 100 (packaging) to over 2000
#: (ceramics, metal parts); solid wood and plastics lie at 500-1400. 500, half of water, is a
#: middle value for a mixed set; the minimum grip force scales linearly with it, so a caller
#: that knows better should pass ``mass``.
DEFAULT_DENSITY = 500.0


@dataclasses.dataclass(frozen=True)
class MassProperties:
    """
    Mass properties of a solid.

    Attributes
    ----------
    volume : float, m^3
        Enclosed volume (> 0).
    mass : float, kg
        Mass (density times volume, or the mass given).
    center_of_mass : (3,) float64, metres
        Centre of mass in the mesh frame (uniform density).
    inertia : (3, 3) float64, kg m^2
        Inertia tensor about the centre of mass, axes of the mesh frame (symmetric, positive
        definite for a solid).
    closed : bool
        Every edge of the input mesh is shared by exactly two faces.
    warning : str
        Empty when the integrals are exact for the input mesh; otherwise what was assumed
        instead (the convex hull of an open mesh, flipped inward faces).

    """

    volume: float
    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    closed: bool
    warning: str = ''


def _topology(faces):
    """Return ``(closed, consistent, n_bad_edges)`` of a face array."""
    n = int(faces.max()) + 1 if len(faces) else 1
    boundary, nonmanifold, inconsistent = edge_statistics(faces, n)
    bad = boundary + nonmanifold
    closed = bad == 0
    # Consistently oriented: each edge of a closed mesh runs once either way.
    return closed, closed and inconsistent == 0, bad


def _integrals(vertices, faces):
    """Return volume, centroid and second moment about the centroid of an outward mesh."""
    origin = vertices.mean(axis=0)
    v = vertices - origin
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    det = np.einsum('ij,ij->i', a, np.cross(b, c))
    volume = det.sum() / 6.0
    s = a + b + c
    first = (det[:, None] * s).sum(axis=0) / 24.0
    second = (np.einsum('i,ij,ik->jk', det, a, a) + np.einsum('i,ij,ik->jk', det, b, b)
              + np.einsum('i,ij,ik->jk', det, c, c)
              + np.einsum('i,ij,ik->jk', det, s, s)) / 120.0
    if abs(volume) == 0.0:
        return 0.0, origin, np.zeros((3, 3))
    g = first / volume
    second_com = second - volume * np.outer(g, g)
    return volume, origin + g, second_com


def _hull(vertices):
    """Return the convex hull of the vertices as an outward-oriented ``(points, faces)``."""
    try:
        hull = ConvexHull(vertices)
    except QhullError as error:
        raise MeshError('the mesh is open and its vertices span no volume (flat or collinear): '
                        f'no mass properties ({str(error).splitlines()[0]})') from None
    faces = hull.simplices.copy()
    p = vertices[faces]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum('ij,ij->i', normal, hull.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    return vertices, faces


def mass_properties(vertices, faces, density=None, mass=None):
    """
    Compute the volume, mass, centre of mass and inertia of a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex positions.
    faces : (m, 3) int
        Vertex indices of each triangle, counter-clockwise seen from outside (outward normals).
        An inward-oriented closed mesh (negative volume) is read as outward, with a warning.
    density : float, kg/m^3, optional
        Uniform density, > 0.
    mass : float, kg, optional
        Total mass, > 0; the density is then mass / volume. Give at most one of density and
        mass; with neither, ``DEFAULT_DENSITY`` is used.

    Returns
    -------
    MassProperties
        Exact for a closed, consistently oriented mesh; for any other mesh, those of the convex
        hull of its vertices, with ``warning`` saying so.

    Raises
    ------
    MeshError
        Malformed arrays, non-finite vertices, indices out of range, zero volume.
    ParameterError
        Both density and mass given, or a value that is not finite and > 0.

    """
    if density is not None and mass is not None:
        raise ParameterError(f'give density or mass, not both (got density={density!r}, '
                             f'mass={mass!r})')
    if density is not None:
        density = positive('density (kg/m^3)', density)
    if mass is not None:
        mass = positive('mass (kg)', mass)
    vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
    closed, consistent, bad = _topology(faces)
    warnings = []
    if consistent:
        volume, com, second = _integrals(vertices, faces)
        if volume < 0.0:
            volume, second = -volume, -second
            warnings.append('the faces are oriented inward (negative signed volume): read as '
                            'outward')
    else:
        if not closed:
            why = (f'the mesh is not closed ({bad} edges are not shared by exactly two faces)')
        else:
            why = 'the mesh is closed but its faces are not consistently oriented'
        warnings.append(f'{why}: volume, centre of mass and inertia are those of the convex '
                        'hull of its vertices, which over-estimates a concave object; give '
                        'the mass (request field mass, --mass) if it is known')
        volume, com, second = _integrals(*_hull(vertices))
    scale = np.max(np.ptp(vertices, axis=0))
    if not volume > 1e-12 * scale ** 3:
        raise MeshError(f'the mesh encloses no volume ({volume!r} m^3): no mass properties')
    if mass is None:
        rho = DEFAULT_DENSITY if density is None else density
        mass = rho * volume
    else:
        rho = mass / volume
    inertia = rho * (np.trace(second) * np.eye(3) - second)
    inertia = 0.5 * (inertia + inertia.T)
    com.setflags(write=False)
    inertia.setflags(write=False)
    return MassProperties(volume=float(volume), mass=float(mass), center_of_mass=com,
                          inertia=inertia, closed=closed, warning='; '.join(warnings))


def box_inertia(mass, extents):
    """
    Return the closed-form inertia (3, 3) kg m^2 of a solid box about its centre, box axes.

    ``mass`` kg; ``extents`` (3,) metres, the edge lengths a, b, c along x, y, z:
    ``diag(m (b^2 + c^2), m (a^2 + c^2), m (a^2 + b^2)) / 12``.
    """
    a, b, c = (float(e) for e in extents)
    return np.diag([mass * (b * b + c * c), mass * (a * a + c * c),
                    mass * (a * a + b * b)]) / 12.0
