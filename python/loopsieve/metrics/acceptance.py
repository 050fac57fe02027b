"""Loop-closure acceptance metrics: counts, precision, recall and F1 of the inlier decision."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["acceptance"]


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
