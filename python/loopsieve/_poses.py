"""Pose geometry of the Python side, written once: quaternions, yaw rotations, measurement inversion.

Poses and measurements use loopsieve's layout: ``x y θ`` (2D) or ``x y z qx qy qz qw`` (3D, w last).
The formulas and their operation order are those the metrics, the truth and the outlier injection have
always used, so results stay bit for bit the same. (The compiled extension ``_core`` exposes no pose
algebra to Python; its geometry stays inside the solver.)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "invert",
    "quat_from_rpy",
    "quat_matrix",
    "quat_to_matrix",
    "quat_yaw",
    "wrap",
    "yaw_matrix",
    "yaw_quat",
]


def quat_matrix(x, y, z, w) -> np.ndarray:
    """Rotation matrix (…, 3, 3) of the quaternion(s) ``x y z w`` taken as they are (unit length
    assumed, not normalised here); the components are scalars or arrays of one shape."""
    r = np.empty((*np.shape(x), 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions ``qx qy qz qw`` (normalised here) to (N, 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return quat_matrix(q[..., 0], q[..., 1], q[..., 2], q[..., 3])


def quat_yaw(x, y, z, w):
    """Yaw (rotation about z, radians) of the quaternion(s) ``x y z w``."""
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_quat(theta: float) -> tuple[float, float, float, float]:
    """Quaternion ``x y z w`` of the rotation by ``theta`` about z."""
    return (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))


def yaw_matrix(theta: np.ndarray) -> np.ndarray:
    """(…, 2, 2) rotation matrices of the angle(s) ``theta``."""
    c, s = np.cos(theta), np.sin(theta)
    r = np.empty((*np.shape(theta), 2, 2))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1] = c, -s, s, c
    return r


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion ``x y z w`` (w ≥ 0) of R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def wrap(a: float) -> float:
    """The angle ``a`` wrapped into (−π, π]."""
    w = math.remainder(a, 2 * math.pi)
    return math.pi if w == -math.pi else w


def invert(z: np.ndarray) -> np.ndarray:
    """The inverse of a measurement row (the same constraint read from the other end)."""
    if len(z) == 3:
        c, s = math.cos(z[2]), math.sin(z[2])
        return np.array([-(c * z[0] + s * z[1]), -(-s * z[0] + c * z[1]), wrap(-z[2])])
    x, y, zz, w = z[3:]
    q = np.array([-x, -y, -zz, w])
    t = -quat_matrix(x, y, zz, w).T @ z[:3]
    if q[3] < 0:
        q = -q
    return np.concatenate([t, q])
