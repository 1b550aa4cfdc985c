"""
Point-cloud files, read and written.

``.npy`` ((n, 3) or organised (h, w, 3) floats), ``.pcd`` (ASCII, binary and
binary-compressed; fields x y z, others ignored; read by Open3D) and ``.ply`` with vertices
and no faces (read by trimesh). Points in metres, NaN where the sensor had no return.

``read_cloud`` returns a ``PointCloud``; ``is_cloud_file`` tells a cloud from a mesh file by
its name and, for ``.ply``, by whether it has faces; ``write_pcd`` and ``write_npy`` write
clouds (tests, the demo).
"""

import os

import numpy as np
from quadgrasp_core.clouds import backend
from quadgrasp_core.clouds.points import MAX_POINTS, PointCloud
from quadgrasp_core.errors import CloudError
import trimesh

#: File suffixes read as clouds (a ``.ply`` only when it has no faces).
CLOUD_SUFFIXES = ('.npy', '.pcd', '.ply')


def is_cloud_file(path):
    """Return True for a ``.npy`` or ``.pcd`` file, or a ``.ply`` that declares no faces."""
    suffix = os.path.splitext(str(path))[1].lower()
    if suffix in ('.npy', '.pcd'):
        return True
    if suffix != '.ply':
        return False
    return _ply_face_count(path) == 0


def read_cloud(path, viewpoint=(0.0, 0.0, 0.0), max_points=MAX_POINTS):
    """
    Return the ``PointCloud`` of a cloud file.

    Raises
    ------
    CloudError
        The file is missing, of another kind, malformed, or holds no usable point.

    """
    path = str(path)
    if not os.path.isfile(path):
        raise CloudError(f'no such cloud file: {path}')
    suffix = os.path.splitext(path)[1].lower()
    if suffix == '.npy':
        array = _read_npy(path)
    elif suffix == '.pcd':
        array = _read_pcd(path)
    elif suffix == '.ply':
        array = _read_ply(path)
    else:
        raise CloudError(f'{path}: not a cloud file (give .npy, .pcd or .ply)')
    try:
        return PointCloud.from_array(array, viewpoint, max_points)
    except CloudError as error:
        raise CloudError(f'{path}: {error}') from None


def _read_npy(path):
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise CloudError(f'{path}: not a readable .npy array ({error})') from None


def _read_pcd(path):
    with open(path, 'rb') as stream:
        header = stream.read(4096)
    fields = _pcd_header_value(header, b'FIELDS')
    if fields is None or not {b'x', b'y', b'z'} <= set(fields):
        raise CloudError(f'{path}: a .pcd needs the fields x, y and z in its FIELDS line')
    cloud = backend.open3d().io.read_point_cloud(path, format='pcd', remove_nan_points=False,
                                                 remove_infinite_points=False)
    points = np.asarray(cloud.points, dtype=np.float64)
    declared = _pcd_header_value(header, b'POINTS')
    if declared and declared[0].isdigit() and int(declared[0]) > 0 and len(points) == 0:
        raise CloudError(f'{path}: declares {int(declared[0])} points but none could be read '
                         '(truncated or malformed data)')
    width = _pcd_header_value(header, b'WIDTH')
    height = _pcd_header_value(header, b'HEIGHT')
    if width and height and width[0].isdigit() and height[0].isdigit():
        rows, columns = int(height[0]), int(width[0])
        if rows > 1 and rows * columns == len(points):
            return points.reshape(rows, columns, 3)
    return points


def _pcd_header_value(header, key):
    for line in header.splitlines():
        parts = line.split()
        if parts and parts[0].upper() == key:
            return parts[1:]
        if parts and parts[0].upper() == b'DATA':
            break
    return None


def _read_ply(path):
    faces = _ply_face_count(path)
    if faces:
        raise CloudError(f'{path}: this .ply has {faces} faces: it is a mesh, not a cloud')
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as error:  # trimesh raises many kinds on malformed files
        raise CloudError(f'{path}: not a readable .ply ({error})') from None
    vertices = getattr(loaded, 'vertices', None)
    if vertices is None:
        raise CloudError(f'{path}: no vertices in this .ply')
    return np.asarray(vertices, dtype=np.float64)


def _ply_face_count(path):
    """Return the face count of a .ply header (0 when it declares none)."""
    try:
        with open(path, 'rb') as stream:
            header = stream.read(4096)
    except OSError as error:
        raise CloudError(f'{path}: cannot read ({error})') from None
    if not header.startswith(b'ply'):
        raise CloudError(f'{path}: not a .ply file (no "ply" magic)')
    for line in header.split(b'end_header')[0].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b'element' and parts[1] == b'face':
            return int(parts[2]) if parts[2].isdigit() else 0
    return 0


def write_npy(path, points):
    """Write ``points`` ((n, 3) or (h, w, 3) float, m) as a .npy file."""
    np.save(path, np.asarray(points, dtype=np.float32), allow_pickle=False)


def write_pcd(path, points, binary=True):
    """
    Write ``points`` ((n, 3) or (h, w, 3) float, m; NaN kept) as a .pcd file (x y z float32).

    Organised clouds keep their WIDTH and HEIGHT.
    """
    points = np.asarray(points, dtype=np.float32)
    height, width = (points.shape[0], points.shape[1]) if points.ndim == 3 else (1, len(points))
    flat = points.reshape(-1, 3)
    header = (f'# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n'
              f'SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\n'
              f'VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(flat)}\n'
              f'DATA {"binary" if binary else "ascii"}\n')
    with open(path, 'wb') as stream:
        stream.write(header.encode('ascii'))
        if binary:
            stream.write(np.ascontiguousarray(flat, dtype='<f4').tobytes())
        else:
            np.savetxt(stream, flat, fmt='%.9g')
