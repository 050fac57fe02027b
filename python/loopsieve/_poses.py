"""Pose geometry for the metrics, the truth and the outlier injection: thin adapters over the
engine's geometry (``_core``), so that every formula lives in one place, the Rust core.

Poses and measurements use loopsieve's layout: ``x y θ`` (2D) or ``x y z qx qy qz qw`` (3D, w last).
"""

from __future__ import annotations

import numpy as np

from . import _core

__all__ = ["invert", "quat_from_rpy", "quat_to_matrix", "quat_yaw", "wrap", "yaw_matrix", "yaw_quat"]


def _rows3d(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    return np.ascontiguousarray(np.concatenate([np.zeros((len(q), 3)), q], axis=1))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions ``qx qy qz qw`` (normalised by the engine) to (N, 3, 3) rotation matrices."""
    return _core.rotation_matrices(_rows3d(q))


def quat_yaw(x, y, z, w):
    """Yaw (rotation about z, radians) of the quaternion(s) ``x y z w`` (arrays of one shape)."""
    shape = np.shape(x)
    q = np.stack([np.ravel(x), np.ravel(y), np.ravel(z), np.ravel(w)], axis=1)
    return _core.yaw_of(_rows3d(q)).reshape(shape)


def yaw_quat(theta: float) -> tuple[float, float, float, float]:
    """Quaternion ``x y z w`` of the rotation by ``theta`` about z."""
    return tuple(float(v) for v in _core.quaternions_from_rpy(np.array([[0.0, 0.0, theta]]))[0])


def yaw_matrix(theta: np.ndarray) -> np.ndarray:
    """(N, 2, 2) rotation matrices of the angles ``theta`` (N,)."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    rows = np.zeros((len(theta), 3))
    rows[:, 2] = theta
    return _core.rotation_matrices(rows)


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion ``x y z w`` (w ≥ 0) of R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    return _core.quaternions_from_rpy(np.array([[roll, pitch, yaw]], dtype=np.float64))[0]


def wrap(a: float) -> float:
    """The angle ``a`` wrapped into (−π, π]."""
    return float(_core.wrap_angles(np.array([a], dtype=np.float64))[0])


def invert(z: np.ndarray) -> np.ndarray:
    """The inverse of a measurement row (the same constraint read from the other end)."""
    return _core.invert_poses(np.asarray(z, dtype=np.float64).reshape(1, -1))[0]
