"""Trajectory metrics (numpy only): alignment (Kabsch, Umeyama), the CPS paper's ATE, the Umeyama APE
and the RPE. Pose arrays and formulas as described in :mod:`loopsieve.metrics`."""

from __future__ import annotations

import numpy as np

from .._poses import quat_to_matrix, yaw_matrix

__all__ = [
    "ate",
    "ate_paper",
    "ate_umeyama",
    "kabsch",
    "quat_to_matrix",
    "rotation_angles",
    "rpe",
    "split_poses",
    "trajectory_metrics",
    "umeyama",
]


# ---------------------------------------------------------------------------------------------- geometry
def split_poses(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose rows to ``(R, t)``: (N, d, d) rotation matrices and (N, d) positions, d = 2 or 3."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (3, 7):
        raise ValueError(f"poses must be (N, 3) (x y θ) or (N, 7) (x y z qx qy qz qw), got {poses.shape}")
    if poses.shape[1] == 3:
        return yaw_matrix(poses[:, 2]), poses[:, :2].copy()
    return quat_to_matrix(poses[:, 3:7]), poses[:, :3].copy()


def rotation_angles(r: np.ndarray) -> np.ndarray:
    """Rotation angle in radians, in [0, π], of each (…, d, d) rotation matrix (d = 2 or 3)."""
    r = np.asarray(r, dtype=np.float64)
    if r.shape[-1] == 2:
        return np.abs(np.arctan2(r[..., 1, 0], r[..., 0, 0]))
    # atan2(|sin|, cos) is accurate near 0 and π, unlike arccos((tr − 1) / 2).
    s = 0.5 * np.sqrt(
        (r[..., 2, 1] - r[..., 1, 2]) ** 2
        + (r[..., 0, 2] - r[..., 2, 0]) ** 2
        + (r[..., 1, 0] - r[..., 0, 1]) ** 2
    )
    c = 0.5 * (r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2] - 1.0)
    return np.arctan2(s, c)


def kabsch(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The rotation R (det +1) minimising Σ‖R pₖ − qₖ‖² for (N, d) point sets (orthogonal Procrustes).

    ``H = Σ pₖ qₖᵀ = U S Vᵀ``, ``R = V diag(1, …, 1, det(V Uᵀ)) Uᵀ``. When H is zero (one point, or all
    points at the origin) every rotation is optimal and the identity is returned.
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    d = p.shape[1]
    h = p.T @ q
    if not np.any(np.abs(h) > 0.0):
        return np.eye(d)
    u, _, vt = np.linalg.svd(h)
    sign = np.ones(d)
    sign[-1] = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
    return vt.T @ np.diag(sign) @ u.T


def umeyama(p: np.ndarray, q: np.ndarray, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Umeyama's (1991) least-squares similarity ``q ≈ s R p + t``; ``with_scale=False`` fixes s = 1.

    Returns ``(R, t, s)``. The rotation is :func:`kabsch` of the centred point sets (Umeyama's sign
    correction), ``t = q̄ − s R p̄``, ``s = tr(S D) / σ²ₚ`` when fitted.
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pm, qm = p.mean(axis=0), q.mean(axis=0)
    pc, qc = p - pm, q - qm
    r = kabsch(pc, qc)
    s = 1.0
    if with_scale:
        var = float((pc**2).sum()) / len(p)
        if var > 0:
            s = float(np.trace(r @ (pc.T @ qc))) / len(p) / var
    return r, qm - s * r @ pm, s


# ---------------------------------------------------------------------------------------------- trajectories
def _check_pair(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(est, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if est.ndim != 2 or gt.ndim != 2 or est.shape[1] != gt.shape[1]:
        raise ValueError(
            "estimate and ground truth must be pose arrays of the same dimension, "
            f"got {est.shape} and {gt.shape}"
        )
    if len(est) != len(gt):
        raise ValueError(f"estimate has {len(est)} poses, ground truth {len(gt)}: match them first")
    if len(est) == 0:
        raise ValueError("no poses to compare")
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(gt))):
        raise ValueError("poses must be finite")
    return est, gt


def _stats(errors: np.ndarray) -> dict:
    e = np.asarray(errors, dtype=np.float64)
    if len(e) == 0:
        nan = float("nan")
        return {"rmse": nan, "mean": nan, "median": nan, "max": nan}
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "max": float(np.max(e)),
    }


def _aligned_errors(est: np.ndarray, gt: np.ndarray, r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Translation and rotation (rad) errors of every pose of ``est`` mapped by ``x → R x + t``."""
    r_e, p_e = split_poses(est)
    r_g, p_g = split_poses(gt)
    trans = np.linalg.norm(p_e @ r.T + t - p_g, axis=1)
    # rotation error of pose k: angle of R_gᵀ · R · R_e
    rot = rotation_angles(np.swapaxes(r_g, 1, 2) @ (r @ r_e))
    return trans, rot


def ate_paper(est: np.ndarray, gt: np.ndarray) -> dict:
    """The CPS paper's alignment: ``pₖ = tₖ(est) − t₀(est)``, ``qₖ = tₖ(gt) − t₀(gt)``, ``R = kabsch(p, q)``,
    errors ``eₖ = ‖R pₖ − qₖ‖``. Returns mean (the paper's ATE), rmse, median, max (metres),
    ``rotation_rmse_deg`` (angle of ``R_gtₖᵀ R R_estₖ``) and the alignment angle ``alignment_deg``."""
    est, gt = _check_pair(est, gt)
    _, p_e = split_poses(est)
    _, p_g = split_poses(gt)
    r = kabsch(p_e - p_e[0], p_g - p_g[0])
    t = p_g[0] - r @ p_e[0]
    trans, rot = _aligned_errors(est, gt, r, t)
    out = _stats(trans)
    out["rotation_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(rot**2))))
    out["alignment_deg"] = float(np.degrees(rotation_angles(r)))
    return out


def ate(est: np.ndarray, gt: np.ndarray) -> float:
    """The CPS paper's ATE (metres): mean translation error after the rotation-only alignment about the
    first pose (see :func:`ate_paper`)."""
    return ate_paper(est, gt)["mean"]


def ate_umeyama(est: np.ndarray, gt: np.ndarray) -> dict:
    """Absolute pose error after the SE(2)/SE(3) Umeyama alignment (no scale) — evo's APE on the
    translation part: rmse, mean, median, max (metres), and ``rotation_rmse_deg``."""
    est, gt = _check_pair(est, gt)
    _, p_e = split_poses(est)
    _, p_g = split_poses(gt)
    r, t, _ = umeyama(p_e, p_g)
    trans, rot = _aligned_errors(est, gt, r, t)
    out = _stats(trans)
    out["rotation_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(rot**2))))
    return out


def rpe(est: np.ndarray, gt: np.ndarray, delta: int = 1) -> dict:
    """Relative pose error over pose pairs (k, k + delta): ``Eₖ = (Gₖ⁻¹ Gₖ₊δ)⁻¹ (Pₖ⁻¹ Pₖ₊δ)``;
    translation ‖t(Eₖ)‖ and rotation angle(R(Eₖ)). Returns ``translation_rmse``, ``translation_mean``
    (metres), ``rotation_rmse_deg``, ``rotation_mean_deg`` and ``pairs``. Independent of any rigid
    motion of either trajectory. Fewer than delta + 1 poses: no pairs, NaN statistics."""
    est, gt = _check_pair(est, gt)
    if delta < 1:
        raise ValueError(f"delta must be >= 1, got {delta}")
    r_e, p_e = split_poses(est)
    r_g, p_g = split_poses(gt)
    m = len(est) - delta
    if m <= 0:
        nan = float("nan")
        return {
            "pairs": 0,
            "translation_rmse": nan,
            "translation_mean": nan,
            "rotation_rmse_deg": nan,
            "rotation_mean_deg": nan,
        }

    def rel(r, p):  # relative motion k → k + delta, in the frame of k
        rt = np.swapaxes(r[:m], 1, 2)
        return rt @ r[delta:], np.einsum("kij,kj->ki", rt, p[delta:] - p[:m])

    re_, te_ = rel(r_e, p_e)
    rg_, tg_ = rel(r_g, p_g)
    # E = G_rel⁻¹ P_rel: rotation R_gᵀ R_e, translation R_gᵀ (t_e − t_g)
    rgt = np.swapaxes(rg_, 1, 2)
    trans = np.linalg.norm(np.einsum("kij,kj->ki", rgt, te_ - tg_), axis=1)
    rot = np.degrees(rotation_angles(rgt @ re_))
    return {
        "pairs": int(m),
        "translation_rmse": float(np.sqrt(np.mean(trans**2))),
        "translation_mean": float(np.mean(trans)),
        "rotation_rmse_deg": float(np.sqrt(np.mean(rot**2))),
        "rotation_mean_deg": float(np.mean(rot)),
    }


def trajectory_metrics(est: np.ndarray, gt: np.ndarray) -> dict:
    """Every trajectory metric at once, flat (the ``trajectory`` part of :func:`loopsieve.evaluate`)."""
    paper = ate_paper(est, gt)
    ume = ate_umeyama(est, gt)
    rel = rpe(est, gt)
    return {
        "poses": len(np.asarray(est)),
        "ate": paper["mean"],
        "ate_rmse": paper["rmse"],
        "ate_median": paper["median"],
        "ate_max": paper["max"],
        "ate_rotation_rmse_deg": paper["rotation_rmse_deg"],
        "ate_alignment_deg": paper["alignment_deg"],
        "ape_rmse": ume["rmse"],
        "ape_mean": ume["mean"],
        "ape_median": ume["median"],
        "ape_max": ume["max"],
        "ape_rotation_rmse_deg": ume["rotation_rmse_deg"],
        "rpe_pairs": rel["pairs"],
        "rpe_translation_rmse": rel["translation_rmse"],
        "rpe_translation_mean": rel["translation_mean"],
        "rpe_rotation_rmse_deg": rel["rotation_rmse_deg"],
        "rpe_rotation_mean_deg": rel["rotation_mean_deg"],
    }
