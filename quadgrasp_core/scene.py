"""
The planner's input: a ``Scene`` of objects to grasp, the support plane and the obstacles.

Typed core values in the object (mesh) frame, SI units, validated on creation
(``ParameterError`` naming the field): ``SupportPlane`` (the table, unit normal into free
space), ``Obstacle`` (a triangle mesh the gripper must not touch, hashed by content, its
collision model built on first use) and ``Scene`` (``objects``: the graspable objects,
``target``: the one planned on, the others count as obstacles for it). ``Scene.key`` is the
content key caches use: the objects' source digests, the plane coefficients, the obstacles'
digests. Every stage that checks collisions takes its geometry from the scene
(``Scene.collision_geometries``).
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core import caching, tolerances
from quadgrasp_core.arrays import one_rotation
from quadgrasp_core.decomposition.meshes import mesh_digest, validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.vectors import check_finite, float_array, unit_vector3, vector3

__all__ = ['Obstacle', 'Scene', 'SupportPlane', 'lowest_support_plane',
           'support_plane_from_coefficients']


# ---- support plane -----------------------------------------------------------------------

def _plane_coefficients(coefficients):
    """Return checked (4,) coefficients and whether they are all zero."""
    array = float_array('support plane coefficients', coefficients)
    if array.shape != (4,):
        raise ParameterError('support plane coefficients must be (a, b, c, d) of '
                             f'a x + b y + c z + d = 0, shape (4,), got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ParameterError(f'support plane coefficients {tuple(array.tolist())} must be '
                             'finite (no NaN or inf)')
    return array, not np.any(array)


@dataclasses.dataclass(frozen=True)
class SupportPlane:
    """
    The plane the object rests on (a table): points p with ``normal . p + offset = 0``.

    Build it with ``SupportPlane(normal, offset)`` or ``SupportPlane.from_coefficients``; the
    normal is made unit length (and the offset divided by the same length) on creation.

    Attributes
    ----------
    normal : tuple of 3 float, unit
        Plane normal, pointing into free space (away from the table, e.g. (0, 0, 1)).
    offset : float, metres
        ``d`` of the unit-normal equation: the plane is at distance ``-offset`` from the
        origin along ``normal``.

    """

    normal: tuple
    offset: float

    def __post_init__(self):
        """Check and normalise the coefficients; raise ``ParameterError`` for bad ones."""
        normal = float_array('support plane normal', self.normal)
        if normal.shape != (3,):
            raise ParameterError(
                f'support plane normal must have shape (3,), got {normal.shape}')
        offset = float_array('support plane offset', self.offset)
        if offset.shape != ():
            raise ParameterError(
                f'support plane offset must be a single number, got shape {offset.shape}')
        coefficients, all_zero = _plane_coefficients(np.append(normal, offset))
        if all_zero:
            raise ParameterError(
                'support plane coefficients are all zero: that is no plane; send the normal '
                '(a, b, c) pointing into free space and d, e.g. (0, 0, 1, -table_height), or '
                'use support_plane_from_coefficients, which reads all zeros as "no plane"')
        scaled = coefficients / np.max(np.abs(coefficients))  # no overflow for huge values
        length = math.sqrt(float(scaled[:3] @ scaled[:3]))
        if length < tolerances.PLANE_MIN_RELATIVE_NORMAL:
            raise ParameterError(
                f'support plane coefficients {tuple(coefficients.tolist())}: the normal '
                '(a, b, c) is zero (or negligible next to d), so a x + b y + c z + d = 0 has no '
                'point; send the normal pointing into free space, e.g. (0, 0, 1, '
                '-table_height), or all zeros for no support plane')
        scaled = scaled / length
        object.__setattr__(self, 'normal', tuple(float(v) for v in scaled[:3]))
        object.__setattr__(self, 'offset', float(scaled[3]))

    @classmethod
    def from_coefficients(cls, coefficients):
        """
        Return the plane a x + b y + c z + d = 0 of ``coefficients`` (a, b, c, d).

        (a, b, c) is the normal pointing into free space (any non-zero length). Raises
        ``ParameterError`` for NaN or inf, for all zeros (see
        ``support_plane_from_coefficients``) and for a zero normal with non-zero d.
        """
        array, _ = _plane_coefficients(coefficients)
        return cls(tuple(array[:3].tolist()), float(array[3]))

    @property
    def normal_vector(self):
        """Return the unit normal as a (3,) float64 array (a copy)."""
        return np.array(self.normal, dtype=np.float64)

    @property
    def coefficients(self):
        """Return (a, b, c, d) with unit (a, b, c) as a (4,) float64 array."""
        return np.array(self.normal + (self.offset,), dtype=np.float64)

    @property
    def point(self):
        """Return the point of the plane nearest the origin, (3,) float64, metres."""
        return -self.offset * self.normal_vector

    def signed_distances(self, points):
        """
        Return the signed distances of points above the plane (positive in free space).

        Parameters
        ----------
        points : (..., 3) float64, metres
            Points in the frame of the plane.

        Returns
        -------
        (...) float64, metres

        """
        points = float_array('points', points)
        if points.ndim == 0 or points.shape[-1] != 3:
            raise ParameterError(f'points must have shape (..., 3), got {points.shape}')
        return points @ self.normal_vector + self.offset

    def transformed(self, translation, rotation):
        """
        Return this plane moved by the rigid motion p' = rotation @ p + translation.

        Use it to change frames: when the plane is given in frame A and ``rotation``,
        ``translation`` map A coordinates to B coordinates, the result is the plane in B.
        With the mesh pose (t, R) in the header frame (p_header = R p_mesh + t) the plane of
        the header frame goes to the mesh frame with ``expressed_in(t, R)``, which is
        ``transformed(-R.T @ t, R.T)``.

        Parameters
        ----------
        translation : (3,) float64, metres
            Where the motion takes the origin.
        rotation : (3, 3) float64
            Proper rotation matrix of the motion.

        Returns
        -------
        SupportPlane
            Normal ``rotation @ n``, offset ``d - (rotation @ n) . translation``.

        """
        translation = vector3('translation', translation)
        rotation = one_rotation('rotation', rotation)
        normal = rotation @ self.normal_vector
        return SupportPlane(tuple(normal.tolist()), self.offset - float(normal @ translation))

    def expressed_in(self, frame_position, frame_rotation):
        """
        Return this plane in the coordinates of a frame whose pose in the current frame is given.

        Parameters
        ----------
        frame_position : (3,) float64, metres
            Origin of the new frame in the current frame (e.g. the mesh position in the
            header frame).
        frame_rotation : (3, 3) float64
            Axes of the new frame as columns, in the current frame.

        Returns
        -------
        SupportPlane

        """
        frame_position = vector3('frame_position', frame_position)
        frame_rotation = one_rotation('frame_rotation', frame_rotation)
        return self.transformed(-frame_rotation.T @ frame_position, frame_rotation.T)


def support_plane_from_coefficients(coefficients):
    """
    Return the ``SupportPlane`` of (a, b, c, d), or None when the coefficients mean "no plane".

    All four zero, or an empty sequence (an unset message field or ROS parameter), mean no
    support plane. Otherwise as ``SupportPlane.from_coefficients``: NaN, inf and a zero normal
    with non-zero d raise ``ParameterError``.

    Parameters
    ----------
    coefficients : (4,) or (0,) float64
        a x + b y + c z + d = 0, (a, b, c) pointing into free space, metres for d / |(a, b, c)|.

    Returns
    -------
    SupportPlane or None

    """
    array = float_array('support plane coefficients', coefficients)
    if array.shape == (0,):
        return None
    array, all_zero = _plane_coefficients(array)
    if all_zero:
        return None
    return SupportPlane.from_coefficients(array)


def lowest_support_plane(vertices, up=(0.0, 0.0, 1.0)):
    """
    Return the plane normal to ``up`` through the lowest vertex: the object resting on a table.

    Parameters
    ----------
    vertices : (n, 3) float64, metres, n >= 1
        Object vertices (mesh frame).
    up : (3,) float64
        Direction of free space, any non-zero length; default +z (a horizontal table under a
        z-up mesh).

    Returns
    -------
    SupportPlane
        Normal ``up`` (unit), touching the vertex with the least ``vertex . up``.

    """
    vertices = float_array('vertices', vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ParameterError(f'vertices must have shape (n, 3), n >= 1, got {vertices.shape}')
    check_finite('vertices', vertices)
    up = unit_vector3('up', up)
    return SupportPlane(tuple(up.tolist()), -float((vertices @ up).min()))


class Obstacle:
    """
    A triangle mesh the gripper must not touch (mesh frame), equal and hashed by its content.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Finite vertex coordinates.
    faces : (m, 3) int64
        Vertex indices of each triangle (m >= 1).

    Notes
    -----
    Checked by ``decomposition.meshes.validated_mesh_arrays`` (every vertex finite); its
    failures are raised as ``ParameterError`` naming the obstacle. The arrays are read-only
    copies; ``digest`` is ``meshes.mesh_digest`` of them; ``geometry`` (the
    ``collision.ObjectGeometry``) is built once, on first use.

    """

    def __init__(self, vertices, faces):
        try:
            v, f = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
        except MeshError as exc:
            raise ParameterError(f'obstacle mesh: {exc}') from None
        v, f = np.array(v, dtype=np.float64), np.array(f, dtype=np.int64)
        v.flags.writeable = False
        f.flags.writeable = False
        self.vertices, self.faces = v, f
        self.digest = mesh_digest(v, f)

    @caching.lazy
    def geometry(self):
        """Return the ``collision.ObjectGeometry`` of the obstacle (built on first use)."""
        return ObjectGeometry(RayScene(self.vertices, self.faces))

    def __eq__(self, other):
        """Return True for an obstacle of the same vertices and faces."""
        return isinstance(other, Obstacle) and other.digest == self.digest

    def __hash__(self):
        """Return the hash of the content digest."""
        return hash(self.digest)

    def __repr__(self):
        """Return a short description (size and digest)."""
        return (f'Obstacle({len(self.vertices)} vertices, {len(self.faces)} faces, '
                f'{self.digest[:8]})')


def _obstacles(values):
    """Return a tuple of Obstacle from Obstacles or (vertices, faces) pairs."""
    if values is None:
        return ()
    if isinstance(values, (Obstacle, np.ndarray, str, bytes)):
        raise ParameterError(f'obstacles must be a sequence of Obstacle or (vertices, faces) '
                             f'pairs, got {type(values).__name__}')
    try:
        items = list(values)
    except TypeError:
        raise ParameterError(f'obstacles must be a sequence of Obstacle or (vertices, faces) '
                             f'pairs, got {type(values).__name__}') from None
    out = []
    for index, item in enumerate(items):
        if isinstance(item, Obstacle):
            out.append(item)
            continue
        try:
            vertices, faces = item
        except (TypeError, ValueError):
            raise ParameterError(f'obstacle {index} must be an Obstacle or a (vertices, faces) '
                                 f'pair, got {type(item).__name__}') from None
        out.append(Obstacle(vertices, faces))
    return tuple(out)


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """
    What a plan is made on: objects to grasp, the support plane and obstacles (mesh frame).

    Attributes
    ----------
    objects : tuple of objects.GraspableObject
        The objects to grasp (at least one; one today), in the frame of ``objects[target]``.
    support : SupportPlane or None
        The plane the target stands on (normal into free space); None: no support.
    obstacles : tuple of Obstacle
        Geometry no gripper part may meet (given as ``Obstacle`` or (vertices (n, 3) float64
        m, faces (m, 3) int64) pairs; stored as ``Obstacle``).
    target : int
        Index into ``objects`` of the object planned on; the other objects count as
        obstacles for it.

    Notes
    -----
    Equal (and hashed alike) when ``key`` is equal: the objects' digests (content hashes of
    their sources), the plane coefficients, the obstacles' digests and the target.

    """

    objects: tuple
    support: object = None
    obstacles: tuple = ()
    target: int = 0

    def __post_init__(self):
        """Check the types; normalise ``objects`` and ``obstacles`` to tuples."""
        objects = self.objects
        if isinstance(objects, GraspableObject):
            objects = (objects,)
        try:
            objects = tuple(objects)
        except TypeError:
            raise ParameterError(f'scene objects must be a sequence of '
                                 f'objects.GraspableObject, got {type(objects).__name__}') \
                from None
        if not objects:
            raise ParameterError('a scene needs at least one object to grasp')
        for index, item in enumerate(objects):
            if not isinstance(item, GraspableObject):
                raise ParameterError(
                    f'scene object {index} must be an objects.GraspableObject, got '
                    f'{type(item).__name__}; prepare it with GraspableObject.from_mesh')
        object.__setattr__(self, 'objects', objects)
        if self.support is not None and not isinstance(self.support, SupportPlane):
            raise ParameterError(
                f'scene support must be a SupportPlane or None, got '
                f'{type(self.support).__name__}; build one with '
                'SupportPlane.from_coefficients((a, b, c, d))')
        object.__setattr__(self, 'obstacles', _obstacles(self.obstacles))
        target = self.target
        if (isinstance(target, bool) or not isinstance(target, (int, np.integer))
                or not 0 <= target < len(objects)):
            raise ParameterError(f'scene target must be an index in [0, {len(objects) - 1}], '
                                 f'got {target!r}')
        object.__setattr__(self, 'target', int(target))

    @classmethod
    def of(cls, graspable, support=None, obstacles=()):
        """Return the scene of one object to grasp, with an optional support and obstacles."""
        if not isinstance(graspable, GraspableObject):
            raise ParameterError(
                f'graspable must be an objects.GraspableObject, got '
                f'{type(graspable).__name__}; prepare it with GraspableObject.from_mesh')
        return cls((graspable,), support, obstacles)

    @property
    def graspable(self):
        """Return the object planned on, ``objects[target]``."""
        return self.objects[self.target]

    @property
    def key(self):
        """Return the content key: object digests, plane coefficients, obstacle digests, target."""
        plane = None if self.support is None else self.support.normal + (self.support.offset,)
        return (tuple(o.digest for o in self.objects), plane,
                tuple(o.digest for o in self.obstacles), self.target)

    def collision_geometries(self):
        """
        Return what no gripper part may meet besides the target: ``collision.ObjectGeometry``.

        The obstacles' in order, then the other objects' (in the order of ``objects``).
        """
        return (tuple(o.geometry for o in self.obstacles)
                + tuple(o.geometry for i, o in enumerate(self.objects) if i != self.target))

    def __eq__(self, other):
        """Return True for a scene of the same key."""
        return isinstance(other, Scene) and other.key == self.key

    def __hash__(self):
        """Return the hash of the key."""
        return hash(self.key)
