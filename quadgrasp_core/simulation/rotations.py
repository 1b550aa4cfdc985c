"""Rotation helpers of the physics check (matrices, quaternions, angles; numpy only)."""

import math

import numpy as np


def rotation_matrix(rotation_vector):
    """
    Return the rotation matrix of a rotation vector (Rodrigues).

    Parameters
    ----------
    rotation_vector : (3,) float64, radians
        Axis times angle.

    """
    vector = np.asarray(rotation_vector, dtype=np.float64)
    angle = float(np.linalg.norm(vector))
    if angle < 1e-15:
        return np.eye(3)
    k = vector / angle
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * skew + (1.0 - math.cos(angle)) * skew @ skew


def rotation_angle(rotation):
    """
    Return the angle of a rotation matrix, radians in [0, pi].

    Parameters
    ----------
    rotation : (3, 3) float64
        A rotation matrix.

    """
    cosine = 0.5 * (float(np.trace(rotation)) - 1.0)
    return math.acos(min(1.0, max(-1.0, cosine)))


def euler_xyz(rotation):
    """
    Return intrinsic x-y-z angles (a, b, c) with rotation = Rx(a) Ry(b) Rz(c).

    Parameters
    ----------
    rotation : (3, 3) float64
        A rotation matrix (small rotations here, far from the gimbal lock at b = +-pi/2).

    """
    r = np.asarray(rotation)
    b = math.asin(max(-1.0, min(1.0, r[0, 2])))
    a = math.atan2(-r[1, 2], r[2, 2])
    c = math.atan2(-r[0, 1], r[0, 0])
    return np.array([a, b, c])


def quaternion_wxyz(rotation):
    """
    Return the unit quaternion (w, x, y, z) of a rotation matrix.

    Parameters
    ----------
    rotation : (3, 3) float64
        A rotation matrix.

    """
    r = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(r)
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)
