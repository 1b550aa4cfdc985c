"""
Quaternions, poses and pose arrays: ``geometry_msgs`` to and from numpy, without tf2.

Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``. Rotation matrices act on
column vectors: ``p_parent = R @ p_child + t``.
"""

from geometry_msgs.msg import Point
from geometry_msgs.msg import Pose
from geometry_msgs.msg import PoseArray
from geometry_msgs.msg import Quaternion
import numpy as np
from quadgrasp_core.errors import ParameterError

# A quaternion whose norm is below this is read as the all-zero "unset" quaternion (identity).
# Far below any deliberately written rotation (norm 1) and above float noise of a zeroed message.
ZERO_QUATERNION_NORM = 1e-12


def quaternion_from_msg(msg):
    """
    Return the unit quaternion ``(x, y, z, w)`` of a ``geometry_msgs/Quaternion``.

    An all-zero quaternion (the default of an unset message) is read as the identity; any other
    finite quaternion is normalised.

    Parameters
    ----------
    msg : geometry_msgs.msg.Quaternion
        The orientation.

    Returns
    -------
    (4,) float64
        Unit quaternion, ``(x, y, z, w)``.

    Raises
    ------
    ParameterError
        When a component is NaN or infinite.

    """
    q = np.array([msg.x, msg.y, msg.z, msg.w], dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise ParameterError(
            f'the quaternion {q.tolist()} has NaN or infinite components; send a unit '
            'quaternion (x, y, z, w), or all zeros for the identity')
    norm = np.linalg.norm(q)
    if norm < ZERO_QUATERNION_NORM:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return q / norm


def rotation_matrices(quaternions):
    """
    Return the rotation matrices of unit quaternions.

    Parameters
    ----------
    quaternions : (k, 4) or (4,) float64
        Unit quaternions ``(x, y, z, w)``.

    Returns
    -------
    (k, 3, 3) or (3, 3) float64
        Rotation matrices (columns: the rotated x, y, z axes).

    """
    q = np.asarray(quaternions, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f'quaternions must have shape (k, 4) or (4,), got {q.shape}')
    x, y, z, w = np.moveaxis(q, -1, 0)
    matrices = np.empty(q.shape[:-1] + (3, 3))
    matrices[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    matrices[..., 0, 1] = 2.0 * (x * y - z * w)
    matrices[..., 0, 2] = 2.0 * (x * z + y * w)
    matrices[..., 1, 0] = 2.0 * (x * y + z * w)
    matrices[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    matrices[..., 1, 2] = 2.0 * (y * z - x * w)
    matrices[..., 2, 0] = 2.0 * (x * z - y * w)
    matrices[..., 2, 1] = 2.0 * (y * z + x * w)
    matrices[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return matrices


def quaternions_from_matrices(matrices):
    """
    Return unit quaternions of rotation matrices (Shepperd's method, vectorised).

    Parameters
    ----------
    matrices : (k, 3, 3) or (3, 3) float64
        Rotation matrices (orthonormal, determinant +1).

    Returns
    -------
    (k, 4) or (4,) float64
        Unit quaternions ``(x, y, z, w)`` with ``w >= 0``.

    """
    r = np.asarray(matrices, dtype=np.float64)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f'rotation matrices must have shape (k, 3, 3) or (3, 3), got {r.shape}')
    single = r.ndim == 2
    r = r.reshape(-1, 3, 3)
    trace = np.trace(r, axis1=1, axis2=2)
    diagonal = np.diagonal(r, axis1=1, axis2=2)
    # Pick the largest of 4w^2 - 1 = trace and 4x^2 - 1 = 2 r00 - trace, ... for stability.
    choice = np.argmax(np.column_stack((trace, diagonal)), axis=1)
    q = np.empty((len(r), 4))
    # Case w largest.
    s = choice == 0
    t = np.sqrt(np.maximum(1.0 + trace[s], 0.0)) * 2.0
    q[s, 3] = 0.25 * t
    q[s, 0] = (r[s, 2, 1] - r[s, 1, 2]) / t
    q[s, 1] = (r[s, 0, 2] - r[s, 2, 0]) / t
    q[s, 2] = (r[s, 1, 0] - r[s, 0, 1]) / t
    # Case x, y or z largest: i is the axis, j and k the following ones.
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        s = choice == i + 1
        t = np.sqrt(np.maximum(1.0 + r[s, i, i] - r[s, j, j] - r[s, k, k], 0.0)) * 2.0
        q[s, i] = 0.25 * t
        q[s, 3] = (r[s, k, j] - r[s, j, k]) / t
        q[s, j] = (r[s, j, i] + r[s, i, j]) / t
        q[s, k] = (r[s, k, i] + r[s, i, k]) / t
    q *= np.where(q[:, 3:4] < 0.0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q[0] if single else q


def pose_from_msg(msg):
    """
    Return the translation and rotation of a ``geometry_msgs/Pose``.

    Parameters
    ----------
    msg : geometry_msgs.msg.Pose
        The pose; position in metres. An all-zero orientation is the identity.

    Returns
    -------
    translation : (3,) float64, metres
    rotation : (3, 3) float64

    Raises
    ------
    ParameterError
        When a position or orientation component is NaN or infinite.

    """
    translation = np.array([msg.position.x, msg.position.y, msg.position.z], dtype=np.float64)
    if not np.all(np.isfinite(translation)):
        raise ParameterError(
            f'the position {translation.tolist()} has NaN or infinite components; send '
            'finite coordinates in metres')
    return translation, rotation_matrices(quaternion_from_msg(msg.orientation))


def transformed_poses(positions, rotations, translation, rotation):
    """
    Return poses expressed in a parent frame, given the pose of their frame in the parent.

    Parameters
    ----------
    positions : (k, 3) float64, metres
        Origins of the poses in the child frame.
    rotations : (k, 3, 3) float64
        Orientations of the poses in the child frame.
    translation : (3,) float64, metres
        Origin of the child frame in the parent frame.
    rotation : (3, 3) float64
        Orientation of the child frame in the parent frame.

    Returns
    -------
    positions : (k, 3) float64, metres
    rotations : (k, 3, 3) float64

    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    return positions @ rotation.T + translation, np.einsum('ij,kjl->kil', rotation, rotations)


def pose_msg(position, quaternion):
    """
    Return a ``geometry_msgs/Pose``.

    Parameters
    ----------
    position : (3,) float64, metres
        Origin.
    quaternion : (4,) float64
        Unit quaternion ``(x, y, z, w)``.

    Returns
    -------
    geometry_msgs.msg.Pose

    """
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def pose_array_msg(positions, quaternions, header=None):
    """
    Return a ``geometry_msgs/PoseArray``.

    Parameters
    ----------
    positions : (k, 3) float64, metres
        Origins.
    quaternions : (k, 4) float64
        Unit quaternions ``(x, y, z, w)``.
    header : std_msgs.msg.Header, optional
        Frame and stamp of the array.

    Returns
    -------
    geometry_msgs.msg.PoseArray

    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    quaternions = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
    if len(positions) != len(quaternions):
        raise ValueError(
            f'positions {positions.shape} and quaternions {quaternions.shape} differ in length')
    msg = PoseArray()
    if header is not None:
        msg.header = header
    msg.poses = [pose_msg(p, q) for p, q in zip(positions, quaternions)]
    return msg


def pose_array_arrays(msg):
    """
    Return the positions and quaternions of a ``geometry_msgs/PoseArray``.

    Parameters
    ----------
    msg : geometry_msgs.msg.PoseArray
        The poses.

    Returns
    -------
    positions : (k, 3) float64, metres
    quaternions : (k, 4) float64, ``(x, y, z, w)``

    """
    positions = np.array(
        [(p.position.x, p.position.y, p.position.z) for p in msg.poses], dtype=np.float64)
    quaternions = np.array(
        [(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
         for p in msg.poses], dtype=np.float64)
    return positions.reshape(-1, 3), quaternions.reshape(-1, 4)
