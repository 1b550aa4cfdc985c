"""
Convert ``shape_msgs/Mesh`` to and from vertex and face arrays, with validation.

Two representations of the message are supported:

- message objects (``shape_msgs.msg.Mesh``), as a service request carries them. Reading them
  needs one attribute access per vertex and per triangle (rclpy stores them as Python objects);
  it is done with C-level iteration (``operator.attrgetter`` and ``numpy.concatenate``), no
  Python statement per element: about 35 ms for 100k faces and 50k vertices, a fifth of a
  Python loop (bench/bench_node.py). Building them costs about 2 microseconds per element.
- serialized CDR bytes, as a subscription created with ``raw=True`` receives them and as
  ``Publisher.publish`` accepts them. These convert with ``numpy.frombuffer`` and
  ``ndarray.tobytes`` only: 2-3 ms for the same mesh, validation included.

Every malformed input raises :class:`quadgrasp_core.errors.MeshError` with a message that says
what was wrong and what to change.
"""

import hashlib
import operator
import struct

from geometry_msgs.msg import Point
import numpy as np
from quadgrasp_core import meshes as core_meshes
from quadgrasp_core.errors import MeshError
from rclpy.serialization import deserialize_message
from shape_msgs.msg import Mesh
from shape_msgs.msg import MeshTriangle

# CDR encapsulation identifiers (first two bytes of a serialized message): plain CDR (XCDR1),
# big and little endian. rmw_fastrtps_cpp writes little-endian XCDR1.
_CDR_BIG_ENDIAN = b'\x00\x00'
_CDR_LITTLE_ENDIAN = b'\x00\x01'
# Bytes of the encapsulation header; CDR alignment is counted from its end.
_CDR_HEADER_BYTES = 4

_POINT_XYZ = operator.attrgetter('x', 'y', 'z')
_TRIANGLE_INDICES = operator.attrgetter('vertex_indices')


def validated_mesh_arrays(vertices, faces):
    """
    Return vertices and faces as checked ``float64`` and ``int64`` arrays.

    The check is the core's own (:func:`quadgrasp_core.meshes.validated_mesh_arrays`), with
    every vertex required finite: a message with a NaN vertex is malformed even when no
    triangle uses it.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, metres
        Vertex coordinates; all finite, at least 3.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle; at least one triangle, every index in ``[0, n)``.

    Returns
    -------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64

    Raises
    ------
    MeshError
        When a shape is wrong, a coordinate is NaN or infinite, or an index is out of range.

    """
    return core_meshes.validated_mesh_arrays(vertices, faces, all_vertices_finite=True)


def triangle_count(msg):
    """Return the number of triangles of a ``shape_msgs/Mesh`` message object."""
    return len(msg.triangles)


def mesh_arrays(msg):
    """
    Return the validated vertex and face arrays of a ``shape_msgs/Mesh`` message object.

    Parameters
    ----------
    msg : shape_msgs.msg.Mesh
        The mesh; vertices in metres.

    Returns
    -------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64

    Raises
    ------
    MeshError
        When the mesh is empty, a coordinate is not finite or an index is out of range.

    """
    if not isinstance(msg, Mesh):
        raise MeshError(f'expected a shape_msgs/Mesh, got {type(msg).__name__}')
    if len(msg.triangles) == 0:
        raise MeshError('the mesh has no triangles: send at least one triangle')
    vertices = np.array(list(map(_POINT_XYZ, msg.vertices)), dtype=np.float64)
    if vertices.size == 0:
        vertices = vertices.reshape(0, 3)
    faces = np.concatenate(list(map(_TRIANGLE_INDICES, msg.triangles))).reshape(-1, 3)
    return validated_mesh_arrays(vertices, faces)


def mesh_msg(vertices, faces):
    """
    Return a ``shape_msgs/Mesh`` message object holding the given arrays.

    rclpy keeps every vertex and triangle of a message object as a Python object, so this costs
    about 2 microseconds per element; publish :func:`mesh_cdr` bytes instead where speed counts.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, metres
        Vertex coordinates.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle.

    Returns
    -------
    shape_msgs.msg.Mesh

    Raises
    ------
    MeshError
        When the arrays are not a valid mesh (see :func:`validated_mesh_arrays`).

    """
    vertices, faces = validated_mesh_arrays(vertices, faces)
    msg = Mesh()
    msg.triangles = [MeshTriangle(vertex_indices=row) for row in faces.astype(np.uint32)]
    msg.vertices = [Point(x=x, y=y, z=z) for x, y, z in vertices.tolist()]
    return msg


def mesh_cdr(vertices, faces):
    """
    Return the serialized (little-endian CDR) bytes of a ``shape_msgs/Mesh``.

    The bytes are what ``rclpy.serialization.serialize_message`` would return for the same
    mesh; ``Publisher.publish`` accepts them directly.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, metres
        Vertex coordinates.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle.

    Returns
    -------
    bytes

    Raises
    ------
    MeshError
        When the arrays are not a valid mesh (see :func:`validated_mesh_arrays`).

    """
    vertices, faces = validated_mesh_arrays(vertices, faces)
    if len(vertices) > np.iinfo(np.uint32).max:
        raise MeshError(f'{len(vertices)} vertices do not fit a uint32 vertex index')
    n_faces, n_vertices = len(faces), len(vertices)
    # Offset (from the end of the header) just after the vertex count; doubles align to 8.
    end_of_count = 4 + 12 * n_faces + 4
    padding = b'\x00' * ((-end_of_count) % 8)
    return b''.join((
        _CDR_LITTLE_ENDIAN, b'\x00\x00',
        struct.pack('<I', n_faces), faces.astype('<u4').tobytes(),
        struct.pack('<I', n_vertices), padding, vertices.astype('<f8').tobytes(),
    ))


def mesh_arrays_from_cdr(data):
    """
    Return the validated vertex and face arrays of a serialized ``shape_msgs/Mesh``.

    Parameters
    ----------
    data : bytes
        The message as a ``raw=True`` subscription receives it (CDR with its 4-byte
        encapsulation header).

    Returns
    -------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64

    Raises
    ------
    MeshError
        When the bytes are truncated or the mesh they hold is not valid.

    """
    data = bytes(data)
    if len(data) < _CDR_HEADER_BYTES + 8:
        raise MeshError(f'a serialized mesh needs at least 12 bytes, got {len(data)}')
    encapsulation = data[:2]
    if encapsulation not in (_CDR_LITTLE_ENDIAN, _CDR_BIG_ENDIAN):
        # Another encoding (for example XCDR2 from another middleware): let rclpy decode it.
        try:
            msg = deserialize_message(data, Mesh)
        except Exception as exc:
            raise MeshError(f'cannot decode the serialized mesh: {exc}') from None
        return mesh_arrays(msg)
    endian = '<' if encapsulation == _CDR_LITTLE_ENDIAN else '>'
    (n_faces,) = struct.unpack_from(endian + 'I', data, _CDR_HEADER_BYTES)
    faces_start = _CDR_HEADER_BYTES + 4
    faces_end = faces_start + 12 * n_faces
    if len(data) < faces_end + 4:
        raise MeshError(
            f'truncated mesh message: {n_faces} triangles announced, {len(data)} bytes')
    (n_vertices,) = struct.unpack_from(endian + 'I', data, faces_end)
    count_end = faces_end + 4 - _CDR_HEADER_BYTES
    vertices_start = faces_end + 4 + (-count_end) % 8
    if n_vertices == 0:
        vertices_start = faces_end + 4
    vertices_end = vertices_start + 24 * n_vertices
    if len(data) < vertices_end:
        raise MeshError(
            f'truncated mesh message: {n_vertices} vertices announced, {len(data)} bytes')
    faces = np.frombuffer(data, dtype=endian + 'u4', count=3 * n_faces, offset=faces_start)
    vertices = np.frombuffer(
        data, dtype=endian + 'f8', count=3 * n_vertices, offset=vertices_start)
    return validated_mesh_arrays(vertices.reshape(-1, 3), faces.reshape(-1, 3))


def mesh_digest(vertices, faces):
    """
    Return a hex content hash of a mesh (BLAKE2b of its coordinates and indices).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex coordinates.
    faces : (m, 3) int64
        Vertex indices of each triangle.

    Returns
    -------
    str
        32 hexadecimal characters; equal for equal arrays.

    """
    digest = hashlib.blake2b(digest_size=16)
    vertices = np.ascontiguousarray(vertices, dtype='<f8')
    faces = np.ascontiguousarray(faces, dtype='<i8')
    digest.update(struct.pack('<QQ', len(vertices), len(faces)))
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    return digest.hexdigest()
