"""Pose geometry for the metrics, the truth and the outlier injection: thin adapters over the
engine's geometry (``_core``), so that every formula lives in one place, the Rust core.

Poses and measurements use loopsieve's layout: ``x y θ`` (2D) or ``x y z qx qy qz qw`` (3D, w last).
"""

from __future__ import annotations

import numpy as np

from . import _core

__all__ = [
    "between_rows",
    "compose_rows",
    "from_matrices",
    "invert",
    "invert_rows",
    "quat_from_rpy",
    "quat_to_matrix",
    "quat_yaw",
    "to_matrices",
    "wrap",
    "yaw_matrix",
    "yaw_quat",
]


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


def invert_rows(rows: np.ndarray) -> np.ndarray:
    """The inverse of every pose row, (N, 3) or (N, 7)."""
    return _core.invert_poses(np.ascontiguousarray(rows, dtype=np.float64))


def compose_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a[k] ∘ b[k]`` for pose rows (N, 3) or (N, 7), by the engine; a single row (or a 1-D row) on
    either side is used for every row of the other."""
    a2 = np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=np.float64)))
    b2 = np.ascontiguousarray(np.atleast_2d(np.asarray(b, dtype=np.float64)))
    return _core.compose_poses(a2, b2)


def between_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a[k]⁻¹ ∘ b[k]``: the pose ``b`` in the frame of ``a`` (an edge ``a → b``'s measurement when
    both are exact), by the engine; broadcasting as :func:`compose_rows`."""
    a2 = np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=np.float64)))
    return compose_rows(_core.invert_poses(a2), b)


def to_matrices(rows: np.ndarray) -> np.ndarray:
    """Pose rows to homogeneous matrices: (N, 3) ``x y θ`` → (N, 3, 3), (N, 7) → (N, 4, 4)."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    d = 2 if rows.shape[1] == 3 else 3
    out = np.zeros((len(rows), d + 1, d + 1))
    out[:, :d, :d] = _core.rotation_matrices(rows)
    out[:, :d, d] = rows[:, :d]
    out[:, d, d] = 1.0
    return out


def _quat_from_rotation(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices to (N, 4) ``qx qy qz qw`` (w ≥ 0), by the engine."""
    return _core.quaternions_from_matrices(np.ascontiguousarray(r, dtype=np.float64))


def from_matrices(m, what: str, tolerance: float = 1e-6) -> np.ndarray:
    """Homogeneous matrices to pose rows, checked: (N, 3, 3) → (N, 3) ``x y θ``, (N, 4, 4) → (N, 7).

    The rotation block must be orthonormal (max |RᵀR − I| ≤ ``tolerance``) with det +1 and the last
    row ``0 … 0 1``; otherwise a :class:`GraphError` names ``what[k]`` and the fix. ``what`` names the
    argument in messages (``poses``, ``transforms``)."""
    a = np.asarray(m, dtype=np.float64)
    if a.ndim != 3 or a.shape[1:] not in ((3, 3), (4, 4)):
        raise _core.GraphError(
            f"{what} must be (N, 3, 3) (2D) or (N, 4, 4) (3D) homogeneous matrices, got shape {a.shape}"
        )
    d = a.shape[1] - 1
    if len(a) == 0:
        return np.zeros((0, 3 if d == 2 else 7))
    finite = np.isfinite(a).all(axis=(1, 2))
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise _core.GraphError(f"{what}[{k}] has a non-finite entry; expected a finite rigid transform")
    bottom = np.zeros(d + 1)
    bottom[d] = 1.0
    off = np.abs(a[:, d, :] - bottom).max(axis=1)
    if (off > tolerance).any():
        k = int(np.flatnonzero(off > tolerance)[0])
        raise _core.GraphError(
            f"{what}[{k}]: the last row is {a[k, d].tolist()}, not {bottom.tolist()}; expected a rigid "
            "transform [[R, t], [0, 1]]"
        )
    r = a[:, :d, :d]
    err = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(d)).max(axis=(1, 2))
    if (err > tolerance).any():
        k = int(np.flatnonzero(err > tolerance)[0])
        raise _core.GraphError(
            f"{what}[{k}]: the rotation block is not orthonormal (max |RᵀR − I| = {err[k]:.3g} > tolerance "
            f"{tolerance:g}); re-orthonormalise it (e.g. by SVD) or raise rotation_tolerance"
        )
    det = np.linalg.det(r)
    if (det <= 0).any():
        k = int(np.flatnonzero(det <= 0)[0])
        raise _core.GraphError(
            f"{what}[{k}]: the rotation block has det {det[k]:.3g}, a reflection; a rotation has det +1"
        )
    t = a[:, :d, d]
    if d == 2:
        return np.stack([t[:, 0], t[:, 1], np.arctan2(r[:, 1, 0], r[:, 0, 0])], axis=1)
    return np.concatenate([t, _quat_from_rotation(r)], axis=1)
