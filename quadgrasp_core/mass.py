"""
Mass properties of a triangle mesh: volume, mass, centre of mass and inertia tensor.

``mass_properties`` integrates a closed, consistently outward-oriented mesh exactly (signed
tetrahedra from the mean vertex); an open or inconsistently oriented mesh has no inside, so its
convex hull is integrated instead and ``MassProperties.warning`` says so (pass ``mass=`` when
the mass is known). Formulas: ``docs/holding.md``, "Mass properties".
"""

import dataclasses

import numpy as np
from quadgrasp_core.decomposition.meshes import edge_statistics, validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.vectors import positive
from scipy.spatial import ConvexHull, QhullError

__all__ = ['DEFAULT_DENSITY', 'MassProperties', 'box_inertia', 'mass_properties',
           'volume_centroid']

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


def _moments(vertices, faces):
    """Return the centring origin, the corners a, b, c (m, 3) about it and ``det`` (m,)."""
    origin = vertices.mean(axis=0)
    v = vertices - origin
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return origin, a, b, c, np.einsum('ij,ij->i', a, np.cross(b, c))


def _volume_offset(det, s):
    """Return the volume and the centroid's offset from the centring origin (None: no volume)."""
    volume = det.sum() / 6.0
    if abs(volume) == 0.0:
        return 0.0, None
    return volume, (det[:, None] * s).sum(axis=0) / 24.0 / volume


def volume_centroid(vertices, faces):
    """
    Return the signed volume (m^3) and the volume centroid (3,) m of an outward closed mesh.

    The sums ``V_f`` and ``S_f`` of the module docstring over the faces, coordinates centred
    on the mean vertex; the centroid is the mean vertex when the volume is zero. No checks
    (``vertices`` (n, 3) float64, ``faces`` (m, 3) int64, as ``mass_properties`` checks them).
    """
    origin, a, b, c, det = _moments(vertices, faces)
    volume, g = _volume_offset(det, a + b + c)
    return volume, origin if g is None else origin + g


def _integrals(vertices, faces):
    """Return volume, centroid and second moment about the centroid of an outward mesh."""
    origin, a, b, c, det = _moments(vertices, faces)
    s = a + b + c
    volume, g = _volume_offset(det, s)
    if g is None:
        return 0.0, origin, np.zeros((3, 3))
    second = (np.einsum('i,ij,ik->jk', det, a, a) + np.einsum('i,ij,ik->jk', det, b, b)
              + np.einsum('i,ij,ik->jk', det, c, c)
              + np.einsum('i,ij,ik->jk', det, s, s)) / 120.0
    return volume, origin + g, second - volume * np.outer(g, g)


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
