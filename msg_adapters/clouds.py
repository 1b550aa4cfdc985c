"""
Convert ``sensor_msgs/PointCloud2`` to and from x, y, z arrays (numpy, no Python loop per point).

``points_from_cloud2`` reads the x, y and z fields (FLOAT32 or FLOAT64, either byte order, any
padding of the point and of the row) through a numpy structured dtype laid over the message's
bytes; other fields are ignored. An unorganised cloud (height 1) gives (N, 3) points, an
organised one (height > 1) (H, W, 3), with a point whose coordinates are not all finite (no
return) as NaN in all three: the core drops those points and counts them. ``cloud2_from_points``
builds the message (float32 x, y, z, little endian) from such an array.

A message that cannot be read (no x, y or z, a datatype or count it cannot hold, a layout that
does not fit its bytes, no points, more points than ``max_points``) raises
:class:`quadgrasp_core.errors.CloudError` saying what is wrong and what to change.
"""

import numpy as np
from quadgrasp_core.clouds.points import MAX_POINTS
from quadgrasp_core.errors import CloudError
from quadgrasp_core.errors import ParameterError
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from std_msgs.msg import Header

#: Bytes of one element of each PointField datatype.
FIELD_SIZES = {
    PointField.INT8: 1, PointField.UINT8: 1, PointField.INT16: 2, PointField.UINT16: 2,
    PointField.INT32: 4, PointField.UINT32: 4, PointField.FLOAT32: 4, PointField.FLOAT64: 8,
}
# numpy type of the datatypes x, y and z may have (byte order added per message).
_COORDINATE_TYPES = {PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}
_COORDINATES = ('x', 'y', 'z')
_DATATYPE_NAMES = {
    value: name for name, value in vars(PointField).items()
    if name.isupper() and isinstance(value, int) and value in FIELD_SIZES
}


def points_from_cloud2(msg, max_points=MAX_POINTS, max_points_name='max_points'):
    """
    Return the x, y, z coordinates of a ``sensor_msgs/PointCloud2`` as float64 metres.

    Parameters
    ----------
    msg : sensor_msgs.msg.PointCloud2
        The cloud: fields ``x``, ``y``, ``z`` of datatype FLOAT32 or FLOAT64 and count 1, in
        metres; any other fields are ignored; ``is_bigendian`` is honoured.
    max_points : int
        Most points (``width * height``) accepted (default: the core's
        ``clouds.points.MAX_POINTS``); a larger cloud is refused before its bytes are read.
    max_points_name : str
        Name of the parameter behind ``max_points``, for the message (a node passes its own).

    Returns
    -------
    (n, 3) float64 or (h, w, 3) float64, m
        (``width``, 3) points for an unorganised cloud (``height == 1``), (``height``,
        ``width``, 3) for an organised one. A point with a NaN or infinite coordinate is NaN
        in all three.

    Raises
    ------
    CloudError
        When ``msg`` is not a PointCloud2, has no points or more than ``max_points``, lacks a
        float x, y or z field of count 1, or its ``point_step``, ``row_step`` or ``data`` do
        not hold its fields and points.
    ParameterError
        When ``max_points`` is not a positive integer.

    """
    if not isinstance(msg, PointCloud2):
        raise CloudError(f'expected a sensor_msgs/PointCloud2, got {type(msg).__name__}')
    max_points = _positive_count(max_points, max_points_name)
    height, width = int(msg.height), int(msg.width)
    if height == 0 or width == 0:
        raise CloudError(
            f'the point cloud is empty (width {width} x height {height}); send a cloud with '
            'points (height 1 and width the number of points for an unorganised cloud)')
    if height * width > max_points:
        raise CloudError(
            f'the point cloud has {height * width} points (width {width} x height {height}), '
            f'more than {max_points_name} = {max_points}; downsample it (a voxel grid of a few '
            f'mm) or crop it to the workspace before sending, or raise {max_points_name}')
    dtype = _coordinate_dtype(msg.fields, int(msg.point_step), bool(msg.is_bigendian))
    data = np.frombuffer(_buffer(msg.data), dtype=np.uint8)
    row_step = int(msg.row_step)
    _check_layout(width, height, int(msg.point_step), row_step, data.size)
    records = np.ndarray(shape=(height, width), dtype=dtype, buffer=data,
                         strides=(row_step, dtype.itemsize))
    points = np.empty((height, width, 3), dtype=np.float64)
    finite = np.ones((height, width), dtype=bool)
    for axis, name in enumerate(_COORDINATES):
        points[..., axis] = records[name]
        finite &= np.isfinite(points[..., axis])
    points[~finite] = np.nan
    return points.reshape(width, 3) if height == 1 else points


def cloud2_from_points(points, frame_id, stamp=None):
    """
    Return a ``sensor_msgs/PointCloud2`` of float32 x, y, z (little endian, no padding).

    Parameters
    ----------
    points : (n, 3) or (h, w, 3) array_like of float, m
        The points; (n, 3) gives an unorganised cloud (height 1, width n), (h, w, 3) an
        organised one. NaN marks a pixel without a return (``is_dense`` is then false).
    frame_id : str
        Frame of the points (``header.frame_id``).
    stamp : builtin_interfaces.msg.Time, optional
        ``header.stamp``; None: zero.

    Returns
    -------
    sensor_msgs.msg.PointCloud2

    Raises
    ------
    CloudError
        When ``points`` is not a numeric array of shape (n, 3) or (h, w, 3), or is too large
        for the message's uint32 sizes.

    """
    try:
        array = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CloudError(f'points must be a numeric (n, 3) or (h, w, 3) array: {exc}') from None
    if not ((array.ndim == 2 and array.shape[1] == 3)
            or (array.ndim == 3 and array.shape[2] == 3)):
        raise CloudError(f'points must have shape (n, 3) or (h, w, 3), got {array.shape}')
    grid = array.reshape(1, -1, 3) if array.ndim == 2 else array
    height, width = grid.shape[:2]
    point_step = 3 * FIELD_SIZES[PointField.FLOAT32]
    if width * point_step > np.iinfo(np.uint32).max or height > np.iinfo(np.uint32).max:
        raise CloudError(f'{height} x {width} points do not fit the uint32 sizes of a '
                         'PointCloud2; send fewer points per row')
    msg = PointCloud2()
    msg.header = Header(frame_id=str(frame_id))
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = int(height), int(width)
    msg.fields = [PointField(name=name, offset=4 * axis, datatype=PointField.FLOAT32, count=1)
                  for axis, name in enumerate(_COORDINATES)]
    msg.is_bigendian = False
    msg.point_step = point_step
    msg.row_step = int(width * point_step)
    msg.data = grid.astype('<f4').tobytes()
    msg.is_dense = bool(np.isfinite(grid).all())
    return msg


def _positive_count(value, name):
    """Return ``value`` as an int >= 1, or ParameterError naming ``name``."""
    try:
        count = int(value)
    except (TypeError, ValueError, OverflowError):
        count = 0
    if count < 1 or count != value:
        raise ParameterError(f'{name} = {value!r} must be a whole number of points >= 1')
    return count


def _datatype_name(datatype):
    """Return the PointField constant name of a datatype (or its number when unknown)."""
    return _DATATYPE_NAMES.get(datatype, f'datatype {datatype}')


def _coordinate_dtype(fields, point_step, big_endian):
    """Return the structured dtype (x, y, z at their offsets, itemsize ``point_step``)."""
    by_name = {}
    for field in fields:
        if field.name in by_name and field.name in _COORDINATES:
            raise CloudError(f"the point cloud has two fields named '{field.name}'; send x, y "
                             'and z once each')
        by_name.setdefault(field.name, field)
    missing = [name for name in _COORDINATES if name not in by_name]
    if missing:
        raise CloudError(
            f'the point cloud has no field {", ".join(missing)} (its fields: '
            f'{sorted(by_name) or "none"}); send x, y and z as FLOAT32 or FLOAT64 fields')
    for name in _COORDINATES:
        field = by_name[name]
        if field.datatype not in _COORDINATE_TYPES:
            raise CloudError(
                f"field '{name}' is {_datatype_name(field.datatype)}; x, y and z must be "
                'FLOAT32 or FLOAT64 metres (convert integer depth to metres before sending)')
        if field.count != 1:
            raise CloudError(f"field '{name}' has count {field.count}; x, y and z must have "
                             'count 1 (one value per point)')
    for field in fields:
        size = FIELD_SIZES.get(field.datatype)
        if size is None:
            continue  # a field of unknown datatype is not read
        end = int(field.offset) + size * int(field.count)
        if end > point_step:
            raise CloudError(
                f"field '{field.name}' ({_datatype_name(field.datatype)} x {field.count} at "
                f'offset {field.offset}) ends at byte {end}, beyond point_step {point_step}; '
                'point_step must be the bytes of one point, every field inside it')
    spans = sorted((int(by_name[n].offset), int(by_name[n].offset)
                    + FIELD_SIZES[by_name[n].datatype], n) for n in _COORDINATES)
    for (_, end, first), (start, _, second) in zip(spans, spans[1:]):
        if start < end:
            raise CloudError(f"fields '{first}' and '{second}' overlap (offsets "
                             f'{by_name[first].offset} and {by_name[second].offset}); give each '
                             'its own bytes')
    order = '>' if big_endian else '<'
    return np.dtype({
        'names': list(_COORDINATES),
        'formats': [order + _COORDINATE_TYPES[by_name[n].datatype] for n in _COORDINATES],
        'offsets': [int(by_name[n].offset) for n in _COORDINATES],
        'itemsize': point_step,
    })


def _check_layout(width, height, point_step, row_step, n_bytes):
    """Raise CloudError unless ``row_step`` and ``n_bytes`` hold ``height`` rows of points."""
    if row_step < width * point_step:
        raise CloudError(
            f'row_step {row_step} is smaller than width {width} x point_step {point_step} = '
            f'{width * point_step}; row_step must be the bytes of one row of points')
    expected = row_step * height
    if n_bytes != expected:
        what = 'too short' if n_bytes < expected else 'too long'
        raise CloudError(
            f'the point cloud data is {what}: {n_bytes} bytes, row_step {row_step} x height '
            f'{height} = {expected} expected; send data of exactly row_step x height bytes')


def _buffer(data):
    """Return the message's data as an object with the buffer protocol."""
    try:
        memoryview(data)
    except TypeError:
        return bytes(data)
    return data
