"""
The built-in demo objects: can, bottle, elliptic bottle, rubber duck, mug.

Each returns ``(vertices (n, 3) float64 metres, faces (m, 3) int64)`` (conventions in
``shapes``): standing upright on ``z = 0``, centred on the z axis (the duck's body and the
mug's cup are centred on it); the mug's handle and the duck's head point along +x. ``duck``
and ``mug`` are unions of simpler solids computed with the manifold3d boolean engine
(``pip install manifold3d``).
"""

import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.primitives import check_count, check_positive, DEFAULT_SEGMENTS
from quadgrasp_core.primitives import disk_rings, ellipsoid, elliptic_cylinder, loft, Profile
from quadgrasp_core.primitives import smoothstep
import scipy.spatial
import trimesh

__all__ = ['bottle', 'can', 'duck', 'elliptic_bottle', 'mug']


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
    check_positive(radius=radius, height=height)
    vertices, faces = elliptic_cylinder(radius, radius, height, segments)
    vertices = vertices + np.array([0.0, 0.0, height / 2])
    return vertices, faces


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
    check_positive(body_a=body_a, body_b=body_b, body_height=body_height,
                   shoulder_height=shoulder_height, neck_radius=neck_radius,
                   neck_height=neck_height, fillet=fillet)
    check_count('segments', segments, 8)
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
    profile = Profile(spacing)
    profile.point(0.0, 0.0, 0.0)
    disk_rings(profile, body_a - fillet, body_b - fillet, 0.0, outward=True)

    def base_fillet(s):
        angle = s * math.pi / 2
        grow = fillet * math.sin(angle)
        return body_a - fillet + grow, body_b - fillet + grow, fillet * (1.0 - math.cos(angle))

    profile.curve(base_fillet, math.pi / 2 * fillet)
    profile.line(body_a, body_b, body_height)

    def shoulder(s):
        w = smoothstep(s)
        return (body_a + (neck_radius - body_a) * w, body_b + (neck_radius - body_b) * w,
                body_height + s * shoulder_height)

    profile.curve(shoulder, math.hypot(body_a - neck_radius, shoulder_height))
    top = body_height + shoulder_height + neck_height
    profile.line(neck_radius, neck_radius, top)
    disk_rings(profile, neck_radius, neck_radius, top, outward=False)
    return loft(profile.array(), segments)


def _union(parts):
    """Return the boolean union of closed meshes [(vertices, faces), ...] via manifold3d."""
    try:
        import manifold3d  # noqa: F401  (lazy: optional, only the duck and the mug need it)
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
    check_count('subdivisions', subdivisions, 1)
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
    check_positive(outer_radius=outer_radius, height=height, wall=wall, base=base,
                   handle_radius=handle_radius, handle_thickness=handle_thickness)
    check_count('segments', segments, 16)
    inner = outer_radius - wall
    if inner <= 0.004 or base >= height - wall or 2 * (handle_radius + handle_thickness) >= height:
        raise ParameterError('mug dimensions are inconsistent: need wall < outer_radius - 4 mm, '
                             'base < height - wall and the handle shorter than the cup')
    # The handle's end sections must lie inside the wall.
    if math.hypot(outer_radius - wall / 2, handle_thickness) >= outer_radius:
        raise ParameterError('handle_thickness is too large for the wall thickness')
    outer_fillet, inner_fillet = min(0.004, wall), min(0.003, inner / 2)
    spacing = 2.0 * math.pi * outer_radius / segments
    profile = Profile(spacing)
    profile.point(0.0, 0.0, 0.0)
    disk_rings(profile, outer_radius - outer_fillet, outer_radius - outer_fillet, 0.0,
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
    disk_rings(profile, inner - inner_fillet, inner - inner_fillet, base, outward=False)
    cup = loft(profile.array(), segments)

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
