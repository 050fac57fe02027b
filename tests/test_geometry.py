"""The pose geometry Python uses (metrics, truth, injection) is the engine's: checked against
independent closed forms and algebraic identities."""

from __future__ import annotations

import numpy as np
import pytest

import loopsieve as ls
from loopsieve import _core, _poses


def _hamilton_matrix(q: np.ndarray) -> np.ndarray:
    """Closed form of the rotation matrix of unit quaternions (x, y, z, w)."""
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


@pytest.fixture(scope="module")
def garage() -> ls.PoseGraph:
    return ls.read("garage")


def test_rotations_match_the_closed_form_and_are_rotations(garage):
    r = _poses.quat_to_matrix(garage.poses[:, 3:7])
    np.testing.assert_allclose(r, _hamilton_matrix(garage.poses[:, 3:7]), atol=1e-14)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    yaw = _poses.quat_yaw(*garage.poses[:, 3:7].T)
    np.testing.assert_allclose(yaw, np.arctan2(r[:, 1, 0], r[:, 0, 0]), atol=1e-12)
    t = np.array([0.3, -1.2, 2.5])
    r2 = _poses.yaw_matrix(t)
    np.testing.assert_array_equal(r2[:, 0, 0], np.cos(t))
    np.testing.assert_array_equal(r2[:, 1, 0], np.sin(t))


@pytest.mark.parametrize("name", ["manhattan", "garage"])
def test_inverse_composes_to_identity(name):
    z = ls.read(name).measurements[:200]
    inv = _core.invert_poses(z)
    np.testing.assert_allclose(_core.invert_poses(inv), z, atol=1e-12)
    if z.shape[1] == 3:  # R(−θ)(−t) in closed form
        c, s = np.cos(z[:, 2]), np.sin(z[:, 2])
        np.testing.assert_allclose(inv[:, 0], -(c * z[:, 0] + s * z[:, 1]), atol=1e-15)
        np.testing.assert_allclose(inv[:, 1], s * z[:, 0] - c * z[:, 1], atol=1e-15)
    else:  # −Rᵀt and the conjugate quaternion (w ≥ 0)
        r = _hamilton_matrix(z[:, 3:7])
        np.testing.assert_allclose(inv[:, :3], -np.einsum("nji,nj->ni", r, z[:, :3]), atol=1e-12)
        q = z[:, 3:7] * np.array([-1, -1, -1, 1])
        q[q[:, 3] < 0] *= -1
        np.testing.assert_allclose(inv[:, 3:], q, atol=1e-15)


def test_rpy_and_wrap():
    rpy = np.random.default_rng(3).uniform(-3, 3, (500, 3))
    q = _core.quaternions_from_rpy(rpy)
    r = _hamilton_matrix(q)

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    want = np.array([rz(c) @ ry(b) @ rx(a) for a, b, c in rpy])
    np.testing.assert_allclose(r, want, atol=1e-14)
    assert np.all(q[:, 3] >= 0)
    a = np.array([0.5, np.pi, -np.pi, 3 * np.pi, -7.0, 100.0])
    w = _core.wrap_angles(a)
    assert np.all((w > -np.pi) & (w <= np.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-13)
    assert _poses.wrap(-np.pi) == np.pi
    with pytest.raises(ls.GraphError, match=r"3 .* or 7"):
        _core.invert_poses(np.zeros((2, 4)))
