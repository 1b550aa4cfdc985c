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

from quadgrasp_core.errors import ParameterError
from quadgrasp_core.presentation.demo_objects import bottle, can, duck, elliptic_bottle, mug
from quadgrasp_core.primitives import box, capsule, DEFAULT_SEGMENTS, ellipsoid
from quadgrasp_core.primitives import elliptic_cylinder, plane_patch, sphere, torus

__all__ = ['BUILTIN_OBJECTS', 'DEFAULT_SEGMENTS', 'bottle', 'box', 'builtin_object', 'can',
           'capsule', 'duck', 'ellipsoid', 'elliptic_bottle', 'elliptic_cylinder', 'mug',
           'plane_patch', 'sphere', 'torus']

# Names accepted by builtin_object(), demo objects first, then the test primitives.
BUILTIN_OBJECTS = (
    'duck', 'bottle', 'elliptic_bottle', 'can', 'box', 'mug',
    'sphere', 'ellipsoid', 'elliptic_cylinder', 'capsule', 'torus',
)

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
