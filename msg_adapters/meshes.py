"""
Convert ``shape_msgs/Mesh`` to and from vertex and face arrays (the core's intake validates).

Two representations of the message are supported:

- message objects (``shape_msgs.msg.Mesh``), as a service request carries them. Reading them
  needs one attribute access per vertex and per triangle (rclpy stores them as Python objects);
  it is done with C-level iteration (``operator.attrgetter`` and ``numpy.concatenate``), no
  Python statement per element: about 35 ms for 100k faces and 50k vertices, a fifth of a
  Python loop (bench/bench_node.py). Building them costs about 2 microseconds per element.
- serialized CDR bytes, as a subscription created with ``raw=True`` receives them and as
  ``Publisher.publish`` accepts them. These convert with ``numpy.frombuffer`` and
  ``ndarray.tobytes`` only: 2-3 ms for the same mesh.

A message that cannot be decoded raises :class:`quadgrasp_core.errors.MeshError`; what the
arrays hold (shapes, index range, finite coordinates) is checked once, at the core's intake.
"""

import operator
import struct

from geometry_msgs.msg import Point
import numpy as np
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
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


def triangle_count(msg):
    """Return the number of triangles of a ``shape_msgs/Mesh`` message object."""
    return len(msg.triangles)


def mesh_arrays(msg):
    """
    Return the vertex and face arrays of a ``shape_msgs/Mesh`` message object.

    The arrays are converted, not validated: the core's intake
    (``quadgrasp_core.decomposition.meshes``) checks them once, with the words every
    caller shares.

    Parameters
    ----------
    msg : shape_msgs.msg.Mesh
        The mesh; vertices in metres.

    Returns
    -------
    vertices, faces
        (n, 3) float64 metres and (m, 3) int64, as the core's intake takes them.

    Raises
    ------
    MeshError
        When ``msg`` is not a mesh message.

    """
    if not isinstance(msg, Mesh):
        raise MeshError(f'expected a shape_msgs/Mesh, got {type(msg).__name__}')
    vertices = np.array(list(map(_POINT_XYZ, msg.vertices)), dtype=np.float64).reshape(-1, 3)
    if len(msg.triangles) == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    faces = np.concatenate(list(map(_TRIANGLE_INDICES, msg.triangles))).reshape(-1, 3)
    return vertices, faces.astype(np.int64)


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
        When the arrays are not a valid mesh (``decomposition.meshes.validated_mesh_arrays``).

    """
    vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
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
    vertices, faces
        As for :func:`mesh_msg`.

    Returns
    -------
    bytes

    Raises
    ------
    MeshError
        As for :func:`mesh_msg`; also when the vertices are too many for a uint32 index.

    """
    vertices, faces = validated_mesh_arrays(vertices, faces, all_vertices_finite=True)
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
    Return the vertex and face arrays of a serialized ``shape_msgs/Mesh`` (not validated).

    Parameters
    ----------
    data : bytes
        The message as a ``raw=True`` subscription receives it (CDR with its 4-byte
        encapsulation header).

    Returns
    -------
    vertices, faces
        As for :func:`mesh_arrays`.

    Raises
    ------
    MeshError
        When the bytes are truncated or cannot be decoded.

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
    return (vertices.reshape(-1, 3).astype(np.float64),
            faces.reshape(-1, 3).astype(np.int64))
