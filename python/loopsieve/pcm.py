"""PCM's loop-closure selection on its own (no solve): ``loopsieve.pcm.select(graph)``.

Pairwise consistency maximisation (Mangelson et al., ICRA 2018): odometry-consistency and pairwise
Mahalanobis tests at a χ² ``confidence``, then the maximum clique of the consistency graph under a
deterministic work budget ``time_budget`` (seconds). docs/methods.md ("PCM") has the formulas.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import PoseGraph

__all__ = ["PcmSelection", "select"]


@dataclass
class PcmSelection:
    """What :func:`select` returns. Edge indices refer to ``graph``'s edges; times are seconds."""

    #: Edge indices of every loop closure, ascending.
    loop_closures: np.ndarray
    #: Per loop closure: squared Mahalanobis distance of its error against the odometry chain.
    odometry_chi2: np.ndarray
    #: Per loop closure: ``odometry_chi2 <= threshold``.
    odometry_consistent: np.ndarray
    #: Edge indices of the kept loop closures (the clique), ascending.
    kept: np.ndarray
    clique_size: int
    consistent_pairs: int
    #: χ²_d(confidence), d = 3 (2D) or 6 (3D).
    threshold: float
    #: The exact search finished within its budget (the clique is maximum).
    exact: bool
    work: int
    work_budget: int
    timings: dict

    def accepted(self, num_edges: int) -> np.ndarray:
        """Per edge: kept loop closure or odometry (``True``), rejected loop closure (``False``)."""
        out = np.ones(num_edges, dtype=bool)
        out[self.loop_closures] = False
        out[self.kept] = True
        return out


def select(graph: PoseGraph, confidence: float = 0.99, time_budget: float = 1.0) -> PcmSelection:
    """Runs PCM's selection on ``graph`` (which needs the odometry chain 0 → 1 → … → N−1)."""
    d = graph._core.pcm_select(float(confidence), float(time_budget))
    return PcmSelection(
        loop_closures=np.asarray(d["loop_closures"], dtype=np.int64),
        odometry_chi2=np.asarray(d["odometry_chi2"]),
        odometry_consistent=np.asarray(d["odometry_consistent"], dtype=bool),
        kept=np.asarray(d["kept"], dtype=np.int64),
        clique_size=int(d["clique_size"]),
        consistent_pairs=int(d["consistent_pairs"]),
        threshold=float(d["threshold"]),
        exact=bool(d["exact"]),
        work=int(d["work"]),
        work_budget=int(d["work_budget"]),
        timings=dict(d["timings"]),
    )
