"""PCM (pairwise consistency maximisation, Mangelson et al. 2018): the selection on seeded injections.

The Rust unit tests (crates/loopsieve/src/pcm.rs) check the covariance propagation against numeric
derivatives, the χ² quantiles, the maximum clique against brute force, the budget fallback and
determinism; these tests check the measured behaviour on csail documented in docs/methods.md.
"""

from __future__ import annotations

import numpy as np
import pytest

import loopsieve as ls
from loopsieve import pcm


def _acceptance(sel: pcm.PcmSelection, graph: ls.PoseGraph, labels: ls.Labels) -> tuple[float, float, int]:
    acc = sel.accepted(graph.num_edges)
    lc = labels.loop_closure_mask(graph.num_edges)
    bad = labels.is_outlier(graph.num_edges)
    tp = int((acc & lc & ~bad).sum())
    fp = int((acc & bad).sum())
    return tp / max(tp + fp, 1), tp / int((lc & ~bad).sum()), fp


@pytest.mark.parametrize(
    "scheme, outliers",
    # measured (seed 1, confidence 0.99): every case keeps all 127 inliers and no outlier, exactly
    [("random", "10%"), ("random", "50%"), ("group", "10%"), ("group", "50%")],
)
def test_seeded_outliers_on_csail(scheme, outliers):
    graph, labels = ls.inject(ls.read("csail"), scheme=scheme, outliers=outliers, seed=1)
    sel = pcm.select(graph)
    precision, recall, fp = _acceptance(sel, graph, labels)
    assert labels.n_in == 127
    assert precision == 1.0 and fp == 0, (precision, recall)
    assert recall == 1.0, (precision, recall)
    assert sel.exact and sel.clique_size == 127
    assert sel.threshold == pytest.approx(11.3449, abs=1e-3)  # χ²₃(0.99)
    # the odometry test alone already rejects most outliers; the clique does the rest
    out_lc = labels.is_outlier(graph.num_edges)[sel.loop_closures]
    assert (~sel.odometry_consistent[out_lc]).mean() > 0.7
    assert sel.odometry_consistent[~out_lc].all()


def test_selection_is_deterministic_and_budget_bounded():
    graph, _ = ls.inject(ls.read("intel"), scheme="random", outliers="50%", seed=1)
    a = pcm.select(graph, time_budget=0.05)
    b = pcm.select(graph, time_budget=0.05)
    assert np.array_equal(a.kept, b.kept) and a.work == b.work
    assert np.array_equal(a.odometry_chi2, b.odometry_chi2)
    assert a.work_budget == int(0.05 * 5e8)
    assert not a.exact and a.clique_size > 100


def test_errors_are_exceptions():
    g = ls.read("csail")
    with pytest.raises(ls.ParameterError, match="confidence"):
        pcm.select(g, confidence=1.0)
    with pytest.raises(ls.ParameterError, match="time_budget"):
        pcm.select(g, time_budget=-1.0)
    # a broken odometry chain (ais2klinik) is a GraphError naming the gap
    with pytest.raises(ls.GraphError, match="odometry chain"):
        pcm.select(ls.read("ais2klinik"))


def test_seeded_outliers_3d_sphere2500_subset():
    """3D: 300 of sphere2500's loop closures + 10 % outliers. Its information is pessimistic (χ² per edge
    0.15 at the optimum instead of ≈ 6), so about half of the random outliers are consistent with the
    odometry and with every inlier as far as the stated covariances can tell (docs/methods.md)."""
    base = ls.read("sphere2500")
    lc = np.flatnonzero(base.is_loop_closure)
    keep = np.sort(np.random.default_rng(1).choice(lc, 300, replace=False))
    edges = np.sort(np.concatenate([np.flatnonzero(~base.is_loop_closure), keep]))
    g0 = ls.PoseGraph.from_arrays(
        base.poses,
        base.edge_from[edges],
        base.edge_to[edges],
        base.measurements[edges],
        base.information[edges],
    )
    for scheme, accepted_outliers in (("random", 17), ("group", 13)):  # measured, of 33
        graph, labels = ls.inject(g0, scheme=scheme, outliers="10%", seed=1)
        sel = pcm.select(graph)
        precision, recall, fp = _acceptance(sel, graph, labels)
        assert (labels.n_in, labels.n_out) == (300, 33)
        assert sel.threshold == pytest.approx(16.812, abs=1e-3)  # χ²₆(0.99)
        assert recall == 1.0 and fp == accepted_outliers and sel.exact, (scheme, precision, recall, fp)
