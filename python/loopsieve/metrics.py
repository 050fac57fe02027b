"""Trajectory and loop-closure acceptance metrics (numpy only).

Trajectories are pose arrays in loopsieve's layout: ``(N, 3)`` rows ``x y θ`` (2D) or ``(N, 7)`` rows
``x y z qx qy qz qw`` (3D), row k of the estimate belonging to the same pose as row k of the ground
truth (:func:`loopsieve.evaluate` does the matching by vertex id). Formulas and edge cases are in
``docs/evaluation.md``.

- :func:`ate` — the CPS paper's ATE: both trajectories anchored at their first position, the estimate
  rotated by the orthogonal Procrustes (Kabsch) rotation, no translation or scale fitted; the mean
  translation error over all poses.
- :func:`ate_paper` — the same alignment with the mean, RMSE, median, max and the rotation RMSE.
- :func:`ate_umeyama` — SE(2)/SE(3) Umeyama alignment (rotation and translation, no scale): what evo
  calls APE (``evo_ape tum ref est -a``).
- :func:`rpe` — relative pose error over consecutive poses (no alignment needed).
- :func:`acceptance` — counts and rates of the inlier decision from per-loop-closure verdicts.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = [
    "acceptance",
    "ate",
    "ate_paper",
    "ate_umeyama",
    "evaluate",
    "kabsch",
    "quat_to_matrix",
    "rotation_angles",
    "rpe",
    "split_poses",
    "trajectory_metrics",
    "umeyama",
]


# ---------------------------------------------------------------------------------------------- geometry
def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions ``qx qy qz qw`` (normalised here) to (N, 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*q.shape[:-1], 3, 3))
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


def _yaw_matrix(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    r = np.empty((*np.shape(theta), 2, 2))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1] = c, -s, s, c
    return r


def split_poses(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose rows to ``(R, t)``: (N, d, d) rotation matrices and (N, d) positions, d = 2 or 3."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (3, 7):
        raise ValueError(f"poses must be (N, 3) (x y θ) or (N, 7) (x y z qx qy qz qw), got {poses.shape}")
    if poses.shape[1] == 3:
        return _yaw_matrix(poses[:, 2]), poses[:, :2].copy()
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


# ---------------------------------------------------------------------------------------------- acceptance
def acceptance(accepted: np.ndarray, is_outlier: np.ndarray, *, mask: Optional[np.ndarray] = None) -> dict:
    """Counts and rates of the inlier decision over loop closures.

    ``accepted`` and ``is_outlier`` are boolean arrays over the same loop closures (``mask`` selects them
    from longer arrays, e.g. all edges). The positive class is "inlier": TP = accepted inliers,
    FP = accepted outliers, FN = rejected inliers.

    - ``accepted_outliers`` = FP / n_out (0 when n_out = 0), ``rejected_inliers`` = FN / n_in (0 when
      n_in = 0) — the paper's two acceptance panels;
    - ``precision`` = TP / (TP + FP), **1 when nothing is accepted** (no wrong acceptance was made);
    - ``recall`` = TP / n_in, **1 when n_in = 0** (nothing to find);
    - ``f1`` = 2PR / (P + R), 0 when P + R = 0.
    """
    acc = np.asarray(accepted, dtype=bool)
    out = np.asarray(is_outlier, dtype=bool)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        acc, out = acc[m], out[m]
    if acc.shape != out.shape or acc.ndim != 1:
        raise ValueError(
            f"verdicts and labels must be 1-D arrays of the same length, got {acc.shape} and {out.shape}"
        )
    n_out = int(out.sum())
    n_in = int((~out).sum())
    tp = int((acc & ~out).sum())
    fp = int((acc & out).sum())
    fn = n_in - tp
    tn = n_out - fp
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / n_in if n_in else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return {
        "n_in": n_in,
        "n_out": n_out,
        "accepted_inliers_count": tp,
        "rejected_inliers_count": fn,
        "accepted_outliers_count": fp,
        "rejected_outliers_count": tn,
        "accepted_outliers": fp / n_out if n_out else 0.0,
        "rejected_inliers": fn / n_in if n_in else 0.0,
        "precision": float(precision),
        "recall": float(recall),
        "f1": float(f1) if math.isfinite(f1) else 0.0,
    }


# ---------------------------------------------------------------------------------------------- evaluate
def _to_2d(poses: np.ndarray) -> np.ndarray:
    """(N, 7) poses to (N, 3) ``x y yaw`` (a 2D graph compared with a TUM trajectory)."""
    x, y, z, w = poses[:, 3], poses[:, 4], poses[:, 5], poses[:, 6]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([poses[:, 0], poses[:, 1], yaw], axis=1)


def _estimate(obj):
    """(poses, ids, graph or None, default verdicts or None, description) of what is evaluated."""
    import os
    import pathlib

    from .graph import PoseGraph, read
    from .optimize import Result
    from .truth import load_trajectory

    if isinstance(obj, Result):
        return obj.graph.poses, obj.graph.ids, obj.input, obj, f"{obj.method} result on {obj.input.source}"
    if isinstance(obj, PoseGraph):
        return obj.poses, obj.ids, obj, None, str(obj.source)
    if isinstance(obj, (str, os.PathLike)):
        path = pathlib.Path(obj)
        if path.suffix.lower() in (".tum", ".txt", ".csv"):
            t = load_trajectory(path)
            return t.poses, t.ids, None, None, str(path)
        g = read(path)
        return g.poses, g.ids, g, None, str(path)
    poses = np.asarray(obj, dtype=np.float64)
    return poses, np.arange(len(poses), dtype=np.int64), None, None, "array"


def _truth_of(obj, gps_tolerance: Optional[float]):
    import os
    import pathlib

    from .graph import PoseGraph
    from .optimize import Result
    from .truth import GPS_TOLERANCE, Truth, load_trajectory, truth

    if isinstance(obj, Truth):
        return obj
    if isinstance(obj, Result):
        return Truth(obj.graph.poses, obj.graph.ids, "file", f"{obj.method} result on {obj.input.source}")
    if isinstance(obj, PoseGraph):
        return Truth(obj.poses, obj.ids, "file", f"poses of {obj.source or 'a graph'}", obj.sha256())
    if isinstance(obj, (str, os.PathLike)):
        if pathlib.Path(obj).is_file():
            return load_trajectory(obj)
        tol = GPS_TOLERANCE if gps_tolerance is None else gps_tolerance
        return truth(os.fspath(obj), gps_tolerance=tol)
    poses = np.asarray(obj, dtype=np.float64)
    return Truth(poses, np.arange(len(poses), dtype=np.int64), "array", "array")


def _labels_of(obj):
    import os

    from .inject import Labels

    if obj is None or isinstance(obj, Labels):
        return obj
    if isinstance(obj, dict):
        return Labels.from_dict(obj)
    if isinstance(obj, (str, os.PathLike)):
        return Labels.read(obj)
    raise TypeError(f"labels must be Labels, a dict or a path, got {type(obj).__name__}")


def _verdicts_of(obj, num_edges: Optional[int]):
    """(accepted: dict index → bool, endpoints: dict index → (from, to) or None, input_sha256 or None)."""
    import json
    import os
    import pathlib

    from .optimize import Result

    if isinstance(obj, Result):
        return {v["index"]: v["accepted"] for v in obj.verdicts()}, None, obj.input.sha256()
    if isinstance(obj, (str, os.PathLike)):
        obj = json.loads(pathlib.Path(obj).read_text())
    sha = None
    if isinstance(obj, dict):
        if "verdicts" not in obj:
            raise ValueError("a verdicts report needs a 'verdicts' list (loopsieve optimize --json)")
        sha = obj.get("input_sha256")
        obj = obj["verdicts"]
    if isinstance(obj, list) and (not obj or isinstance(obj[0], dict)):
        acc, ends = {}, {}
        for v in obj:
            k = int(v["index"])
            acc[k] = bool(v["accepted"])
            if "from" in v and "to" in v:
                ends[k] = (int(v["from"]), int(v["to"]))
        return acc, ends, sha
    arr = np.asarray(obj, dtype=bool)
    if arr.ndim != 1 or (num_edges is not None and len(arr) != num_edges):
        raise ValueError(f"a verdict array needs one entry per edge ({num_edges}), got shape {arr.shape}")
    return {k: bool(a) for k, a in enumerate(arr)}, None, None


def evaluate(
    result_or_graph, truth=None, labels=None, verdicts=None, *, gps_tolerance=None, truth_from_labels=True
) -> dict:
    """Trajectory and acceptance metrics of an optimisation result.

    - ``result_or_graph``: a :class:`~loopsieve.Result` (its verdicts are used unless ``verdicts`` is
      given), a :class:`~loopsieve.PoseGraph`, a g2o/TORO or TUM file, or an (N, 3)/(N, 7) array.
    - ``truth``: a :class:`~loopsieve.truth.Truth`, a trajectory file (used as is), a bundled dataset
      name (then ``loopsieve.truth(name)``), a PoseGraph/Result/array (their poses as is), or ``None``:
      with labels (and ``truth_from_labels``), the truth of the labels' input graph; else no
      trajectory metrics.
    - ``labels``: :class:`~loopsieve.inject.Labels` or a labels file; checked against the graph.
    - ``verdicts``: a Result, an ``optimize --json`` report (dict or file), its ``verdicts`` list, or a
      boolean array over edges.

    Poses are matched to the truth by vertex id (a GPS truth covers a subset). Returns a JSON-able dict
    with ``trajectory`` (:func:`trajectory_metrics`) and ``acceptance`` (:func:`acceptance`) parts,
    ``None`` when their inputs are missing.
    """
    from . import _core
    from .inject import LabelsError
    from .truth import truth as truth_fn

    est, est_ids, graph, default_verdicts, est_desc = _estimate(result_or_graph)
    labels = _labels_of(labels)
    if labels is not None and graph is not None:
        labels.check(graph)
    if truth is None and labels is not None and truth_from_labels:
        tol = {} if gps_tolerance is None else {"gps_tolerance": gps_tolerance}
        truth = truth_fn(labels.input_graph(), **tol)
    out: dict = {
        "loopsieve_version": _core.__version__,
        "estimate": {"source": est_desc, "poses": len(est)},
        "truth": None,
        "trajectory": None,
        "acceptance": None,
        "labels": None,
    }
    if truth is not None:
        t = _truth_of(truth, gps_tolerance)
        gt_poses = t.poses
        if est.shape[1] == 3 and gt_poses.shape[1] == 7:
            gt_poses = _to_2d(gt_poses)
        if est.shape[1] != gt_poses.shape[1]:
            raise ValueError(f"the estimate is {2 if est.shape[1] == 3 else 3}D, the truth {t.dim}D")
        common, ie, it = np.intersect1d(est_ids, t.ids, assume_unique=True, return_indices=True)
        if len(common) == 0:
            raise ValueError("the estimate and the truth share no vertex ids")
        traj = trajectory_metrics(est[ie], gt_poses[it])
        traj["poses_total"] = len(est)
        out["truth"] = t.to_dict()
        out["trajectory"] = traj
    if verdicts is None:
        verdicts = default_verdicts
    if labels is not None:
        out["labels"] = {
            "scheme": labels.scheme,
            "seed": labels.seed,
            "n_in": labels.n_in,
            "n_out": labels.n_out,
            "input": labels.input.get("name") or labels.input.get("path"),
        }
    if verdicts is not None:
        acc, ends, sha = _verdicts_of(verdicts, graph.num_edges if graph is not None else None)
        if labels is None:
            out["acceptance"] = {"loop_closures": len(acc), "accepted": int(sum(acc.values()))}
        else:
            if sha is not None and sha != labels.output["sha256"]:
                raise LabelsError("the verdicts are of another graph than the labels (input sha256 differs)")
            entries = [(e, False) for e in labels.inliers] + [(e, True) for e in labels.outliers]
            accepted, outlier = [], []
            for e, is_out in entries:
                k = int(e["index"])
                if k not in acc:
                    raise LabelsError(f"no verdict for labelled loop closure {k} ({e['from']} → {e['to']})")
                if ends and k in ends and ends[k] != (int(e["from"]), int(e["to"])):
                    raise LabelsError(
                        f"verdict {k} is for {ends[k][0]} → {ends[k][1]}, "
                        f"the labels have {e['from']} → {e['to']}"
                    )
                accepted.append(acc[k])
                outlier.append(is_out)
            out["acceptance"] = acceptance(np.array(accepted, dtype=bool), np.array(outlier, dtype=bool))
    return out
