"""Our ``dcs`` against GTSAM's DCS (LM with ``noiseModel.mEstimator.DCS(Φ)`` on the loop closures,
``benchmarks/gtsam_peer.dcs``) on the same seeded graphs, Φ = 1 for both.

Checked per configuration: the verdicts (s > 0.5 at each one's solution) agree on ≥ 99 % of the loop
closures; our solution's DCS objective (Σ_odometry χ² + Σ_LC ρ(χ²), ρ the loss with weight s²) is no
higher than at GTSAM's (GTSAM's LM stops at its relative tolerance 1e-5, ours at 1e-10: ours is lower
by 3e-7 (manhattan 10 %) to 0.74 (csail 50 %) χ² units, and started from GTSAM's solution ours returns
to its own); the ATE against the clean optimum is within 1 cm of GTSAM's (the lower objective is not
always the lower ATE: csail 50 %: 2.64 against 2.22 cm).

Measured on csail, intel-vertigo (10/30/50 %, seeds 1–3) and manhattan (10/30/50 %, seed 1): agreement
99.2–100 %.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

import loopsieve as ls

pytest.importorskip("gtsam")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import gtsam_peer

PHI = 1.0
CONFIGS = [
    *[("csail", pct, seed) for pct in ("10%", "50%") for seed in (1, 2, 3)],
    *[("intel-vertigo", pct, seed) for pct in ("10%", "50%") for seed in (1, 2)],
    ("manhattan", "10%", 1),
]


def dcs_objective(graph: ls.PoseGraph, poses: np.ndarray, phi: float = PHI) -> float:
    """Σ_odometry χ² + Σ_LC ρ(χ²), ρ the loss whose reweighting weight is DCS's s² = (2Φ/(Φ + χ²))²:
    ρ(u) = u for u ≤ Φ, Φ(3u − Φ)/(Φ + u) above (GTSAM's DCS loss, times two)."""
    chi2 = graph.with_poses(poses).edge_chi2()
    lc = graph.is_loop_closure
    u = chi2[lc]
    rho = np.where(u <= phi, u, phi * (3 * u - phi) / (phi + u))
    return float(chi2[~lc].sum() + rho.sum())


@pytest.fixture(scope="module")
def graphs():
    return {name: (ls.read(name), ls.truth(name)) for name in ("csail", "intel-vertigo", "manhattan")}


@pytest.mark.parametrize("name, outliers, seed", CONFIGS)
def test_dcs_matches_gtsam(graphs, name, outliers, seed):
    base, truth = graphs[name]
    g, labels = ls.inject(base, scheme="random", outliers=outliers, seed=seed)
    ours = ls.optimize(g, method="dcs", phi=PHI)
    poses, accepted, _ = gtsam_peer.dcs(g, phi=PHI)
    lc = g.is_loop_closure
    agreement = float(np.mean(ours.accepted[lc] == accepted[lc]))
    f_ours, f_gtsam = dcs_objective(g, ours.poses), dcs_objective(g, poses)
    ate_ours, ate_gtsam = ls.metrics.ate(ours.poses, truth.poses), ls.metrics.ate(poses, truth.poses)
    what = (
        f"{name} {outliers} s{seed}: agree {agreement:.4f}, objective {f_ours:.6f} / {f_gtsam:.6f}, "
        f"ATE {ate_ours:.5f} / {ate_gtsam:.5f}"
    )
    assert ours.converged, ours.termination
    assert agreement >= 0.99, what
    assert f_ours <= f_gtsam * (1 + 1e-8), what
    assert ate_ours <= ate_gtsam + 0.01, what
    # the verdict is the documented formula at our final poses
    s = np.minimum(1.0, 2 * PHI / (PHI + g.with_poses(ours.poses).edge_chi2()))
    verdicts = ours.verdicts()
    assert [v["index"] for v in verdicts] == np.flatnonzero(lc).tolist()
    np.testing.assert_allclose([v["scale"] for v in verdicts], s[lc], rtol=1e-9)
    assert not np.any(ours.accepted & labels.is_outlier(g.num_edges)), what


def test_edge_chi2_sums_to_the_cost(graphs):
    g = graphs["csail"][0]
    chi2 = g.edge_chi2()
    assert chi2.shape == (g.num_edges,) and np.all(chi2 >= 0)
    assert chi2.sum() == pytest.approx(g.cost(), rel=1e-12)
