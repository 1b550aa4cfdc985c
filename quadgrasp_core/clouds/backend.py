"""
The point-cloud library: Open3D, imported on first use (it takes about 0.8 s).

``open3d()`` returns the module. The Open3D wheel links ``libusb-1.0`` (for its RealSense
reader); where the system has none (Debian and minimal images), the copy of the
``libusb-package`` wheel is loaded first, so that the dynamic linker finds a library of that
name already loaded. ``seed()`` seeds Open3D's random generator (RANSAC) for deterministic
plans.
"""

import ctypes
import ctypes.util
import functools
import importlib

from quadgrasp_core.errors import CloudError

# Seed of Open3D's random generator before every RANSAC call: the same cloud gives the same plane.
RANDOM_SEED = 20261220


@functools.lru_cache(maxsize=None)
def open3d():
    """Return the ``open3d`` module (imported once), or raise ``CloudError`` saying what to do."""
    if ctypes.util.find_library('usb-1.0') is None:
        try:
            libusb_package = importlib.import_module('libusb_package')
            path = libusb_package.get_library_path()
        except (ImportError, AttributeError, OSError):
            path = None
        if path is not None:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    try:
        return importlib.import_module('open3d')
    except ImportError as error:
        raise CloudError(
            f'point clouds need Open3D, which did not import ({error}); install the '
            'requirements (scripts/setup.sh, or pip install open3d-cpu libusb-package)') \
            from None


def seed():
    """Seed Open3D's random generator with ``RANDOM_SEED`` (before each RANSAC call)."""
    open3d().utility.random.seed(RANDOM_SEED)


def point_cloud(points):
    """Return an ``open3d.geometry.PointCloud`` of ``points`` ((n, 3) float64, m)."""
    o3d = open3d()
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
