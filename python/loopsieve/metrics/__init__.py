"""Trajectory and loop-closure acceptance metrics (numpy only).

Trajectories are pose arrays in loopsieve's layout: ``(N, 3)`` rows ``x y θ`` (2D) or ``(N, 7)`` rows
``x y z qx qy qz qw`` (3D), row k of the estimate belonging to the same pose as row k of the ground
truth (:func:`loopsieve.evaluate` does the matching by vertex id). Formulas and edge cases are in
``docs/evaluation.md``.

The package: :mod:`.trajectory` (alignment, ATE / APE / RPE), :mod:`.acceptance` (precision / recall)
and :mod:`.evaluate` (:func:`evaluate` and the resolution of its arguments).

- :func:`ate` — the CPS paper's ATE: both trajectories anchored at their first position, the estimate
  rotated by the orthogonal Procrustes (Kabsch) rotation, no translation or scale fitted; the mean
  translation error over all poses.
- :func:`ate_paper` — the same alignment with the mean, RMSE, median, max and the rotation RMSE.
- :func:`ate_umeyama` — SE(2)/SE(3) Umeyama alignment (rotation and translation, no scale): what evo
  calls APE (``evo_ape tum ref est -a``).
- :func:`rpe` — relative pose error over consecutive poses (no alignment needed).
- :func:`acceptance` — counts and rates of the inlier decision from per-loop-closure verdicts.
"""

from .acceptance import acceptance
from .evaluate import evaluate
from .trajectory import (
    ate,
    ate_paper,
    ate_umeyama,
    kabsch,
    quat_to_matrix,
    rotation_angles,
    rpe,
    split_poses,
    trajectory_metrics,
    umeyama,
)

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
