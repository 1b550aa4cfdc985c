"""
The point cloud as the planner takes it: finite points in metres and the sensor's origin.

``PointCloud.from_array`` accepts an unorganised (n, 3) or an organised (h, w, 3) array (NaN
where the sensor had no return), drops the points that are not finite and keeps how many it
dropped; ``viewpoint`` is the sensor origin in the cloud's frame (the default, the origin, is
a camera-frame cloud). Both are checked once here; the stages after trust them.
"""

import dataclasses

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import CloudError

#: Default cap on the points of one cloud (a 640 x 480 image has 307,200; a 1920 x 1080 one
#: 2,073,600). Above it the cloud is refused: crop or downsample it, or raise the cap.
MAX_POINTS = 5_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class PointCloud:
    """
    A point cloud in one frame (build with ``from_array``).

    Attributes
    ----------
    points : (n, 3) float64, m
        The finite points, in the order given (row-major for an organised cloud).
    viewpoint : (3,) float64, m
        The sensor origin in the cloud's frame.
    shape : tuple of int
        The shape of the array given, (n,) or (h, w).
    dropped : int
        Points of the input that were not finite (NaN or infinite in any coordinate).
    pixels : (n,) int64
        Row-major index of each point in the input (organised clouds: the pixel).

    """

    points: np.ndarray
    viewpoint: np.ndarray
    shape: tuple
    dropped: int
    pixels: np.ndarray

    @classmethod
    def from_array(cls, array, viewpoint=(0.0, 0.0, 0.0), max_points=MAX_POINTS):
        """
        Return the cloud of an (n, 3) or (h, w, 3) array of float coordinates in metres.

        Raises
        ------
        CloudError
            Not a float array of that shape, more than ``max_points`` points, no finite point,
            a coordinate beyond ``tolerances.MAX_COORDINATE``, or a bad viewpoint.

        """
        try:
            values = np.asarray(array)
        except (TypeError, ValueError) as error:
            raise CloudError(f'point cloud is not an array: {error}') from None
        if values.dtype.kind not in 'fiu' or values.dtype.kind == 'b':
            raise CloudError(f'point cloud must hold numbers, got dtype {values.dtype}')
        if values.ndim not in (2, 3) or values.shape[-1] != 3:
            raise CloudError(f'point cloud must have shape (n, 3) or (h, w, 3), got '
                             f'{values.shape}; give x, y, z in metres per point')
        shape = values.shape[:-1]
        count = int(np.prod(shape))
        if count == 0:
            raise CloudError('point cloud is empty: it has no points')
        if count > max_points:
            raise CloudError(f'point cloud has {count} points, more than max_points = '
                             f'{max_points}; crop or downsample it, or raise max_points')
        flat = values.reshape(-1, 3).astype(np.float64)
        finite = np.isfinite(flat).all(axis=1)
        pixels = np.flatnonzero(finite)
        if pixels.size == 0:
            raise CloudError(f'point cloud has no finite point (all {count} are NaN or '
                             'infinite): the sensor saw nothing')
        points = flat[pixels]
        if np.abs(points).max() > tolerances.MAX_COORDINATE:
            raise CloudError(f'point cloud has a coordinate beyond '
                             f'{tolerances.MAX_COORDINATE:g} m: give points in metres')
        return cls(np.ascontiguousarray(points), viewpoint_vector(viewpoint), tuple(shape),
                   count - int(pixels.size), pixels)

    def __len__(self):
        """Return the number of finite points."""
        return len(self.points)

    @property
    def organised(self):
        """Return True when the input was an image of points, (h, w, 3)."""
        return len(self.shape) == 2


def viewpoint_vector(viewpoint):
    """Return the viewpoint as (3,) float64 m, or raise ``CloudError``."""
    try:
        value = np.asarray(viewpoint, dtype=np.float64)
    except (TypeError, ValueError):
        raise CloudError(f'viewpoint must be three numbers x, y, z in metres, got '
                         f'{viewpoint!r}') from None
    if value.shape != (3,) or not np.isfinite(value).all():
        raise CloudError(f'viewpoint must be three finite numbers x, y, z in metres, got '
                         f'{viewpoint!r}')
    return value
