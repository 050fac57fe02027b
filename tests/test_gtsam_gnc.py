"""Our ``gnc`` against GTSAM's ``GncOptimizer`` (pip ``gtsam``) on the same seeded graphs.

Both get the same graph made with ``loopsieve.inject`` (random false loop closures) and the same
information (``benchmarks/gtsam_peer.build``: pose 0 gets a stiff prior, which is a known inlier
together with the odometry); GTSAM's threshold is set with ``setInlierCostThresholdsAtProbability``
at our default confidence 0.99 (its ``barcSq`` = χ²_0.99(d)/2 on its half-χ² error, i.e. our c²).
Checked: the verdicts (weight > 0.5) agree on ≥ 99 % of the loop closures and our ATE against the
clean graph's optimum is no worse than GTSAM's + 1 cm.

Covered here (about 30 s): TLS on csail and intel-vertigo with 10 % outliers (seeds 1–3) and 30 %
(seed 1); GM on intel-vertigo (10 % and 30 %, seed 1). Measured on the full grid (csail and
intel-vertigo × 10 %/30 % × seeds 1–3, docs/methods.md): TLS agrees on 99.8–100 % of the loop closures
in every configuration; GM agrees on intel-vertigo (≥ 99.9 %) but not on csail, where GTSAM's GM and
ours end in different minima of the weighted problems (agreement 87–100 %, each better on some seeds),
so csail + GM is reported there and not asserted here.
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

ATE_TOLERANCE = 0.01  # metres

CONFIGS = [
    *[(name, "10%", seed, "tls") for name in ("csail", "intel-vertigo") for seed in (1, 2, 3)],
    ("csail", "30%", 1, "tls"),
    ("intel-vertigo", "30%", 1, "tls"),
    ("intel-vertigo", "10%", 1, "gm"),
    ("intel-vertigo", "30%", 1, "gm"),
]


@pytest.fixture(scope="module")
def graphs():
    return {name: (ls.read(name), ls.truth(name)) for name in ("csail", "intel-vertigo")}


@pytest.mark.parametrize("name, outliers, seed, loss", CONFIGS)
def test_gnc_matches_gtsam(graphs, name, outliers, seed, loss):
    base, truth = graphs[name]
    g, labels = ls.inject(base, scheme="random", outliers=outliers, seed=seed)
    ours = ls.optimize(g, method="gnc", loss=loss)
    poses, theirs, _ = gtsam_peer.gnc(g, loss)
    lc = g.is_loop_closure
    agreement = float(np.mean(ours.accepted[lc] == theirs[lc]))
    ate_ours = ls.metrics.ate(ours.poses, truth.poses)
    ate_gtsam = ls.metrics.ate(poses, truth.poses)
    what = f"{name} {outliers} s{seed} {loss}: agree {agreement:.4f}, ATE {ate_ours:.4f} / {ate_gtsam:.4f}"
    assert agreement >= 0.99, what
    assert ate_ours <= ate_gtsam + ATE_TOLERANCE, what
    assert ours.converged, ours.termination
    # no false loop closure survives in either (measured on every configuration above)
    out = labels.is_outlier(g.num_edges)
    assert not np.any(ours.accepted & out), what
