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


# ------------------------------------------------------------------------------------- the pcm method
def test_pcm_method_solves_odometry_and_the_kept_set():
    graph, labels = ls.inject(ls.read("csail"), scheme="group", outliers="50%", seed=1)
    r = ls.optimize(graph, method="pcm")
    a = ls.evaluate(r, None, labels)["acceptance"]
    assert a["accepted_outliers_count"] == 0 and a["recall"] == 1.0, a
    assert r.params["confidence"] == 0.99 and r.params["time_budget"] == 1.0 and r.params["solver"] == "auto"
    lc = graph.is_loop_closure
    assert np.array_equal(r.weights[lc] > 0, r.accepted[lc]) and set(np.unique(r.weights)) <= {0.0, 1.0}
    # the poses are the l2 solve of odometry + the kept loop closures
    keep = r.accepted
    sub = ls.PoseGraph.from_arrays(
        graph.poses,
        graph.edge_from[keep],
        graph.edge_to[keep],
        graph.measurements[keep],
        graph.information[keep],
        ids=graph.ids,
    )
    assert np.allclose(ls.optimize(sub).poses, r.poses, atol=1e-9)
    assert "in the maximum consistent clique" in r.verdict_rule
    names = [m["name"] for m in ls.methods()]
    assert "pcm" in names and (("gnc" in names) == ("pcm+gnc" in names))
    with pytest.raises(ls.ParameterError, match="confidence"):
        ls.optimize(graph, method="pcm", confidence=1.5)
    with pytest.raises(ls.GraphError, match="odometry chain"):
        ls.optimize(ls.read("ais2klinik"), method="pcm")


def test_cli_optimize_csail_pcm(tmp_path, monkeypatch):
    import json

    from typer.testing import CliRunner

    from loopsieve import cli

    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    r = runner.invoke(cli.app, ["optimize", "csail", "--method", "pcm", "--json", "R.json", "-q"])
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["method"] == "pcm" and d["params"]["confidence"] == 0.99 and d["params"]["time_budget"] == 1.0
    assert len(d["verdicts"]) == 128 and all(v["accepted"] for v in d["verdicts"])  # the clean graph
    # injected: the CLI's --labels evaluation
    r = runner.invoke(cli.app, ["inject", "csail", "--outliers", "10%", "--seed", "1", "-o", "c.g2o"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        cli.app,
        [
            "optimize",
            "c.g2o",
            "-m",
            "pcm",
            "-p",
            "confidence=0.999",
            "--labels",
            "c.labels.json",
            "--json",
            "E.json",
        ],
    )
    assert r.exit_code == 0, r.output
    e = json.loads((tmp_path / "E.json").read_text())
    assert e["params"]["confidence"] == 0.999
    acc = e["evaluation"]["acceptance"]
    assert acc["accepted_outliers_count"] == 0 and acc["recall"] == 1.0, acc


def test_pcm_gnc_when_gnc_is_registered():
    names = [m["name"] for m in ls.methods()]
    if "gnc" not in names:
        pytest.skip("gnc is not registered")
    params = {p["name"] for p in next(m for m in ls.methods() if m["name"] == "pcm+gnc")["params"]}
    assert {"confidence", "time_budget", "gnc_confidence"} <= params
    graph, labels = ls.inject(ls.read("csail"), scheme="random", outliers="50%", seed=1)
    r = ls.optimize(graph, method="pcm+gnc", gnc_confidence=0.95)
    assert r.params["gnc_confidence"] == 0.95 and r.params["confidence"] == 0.99
    a = ls.evaluate(r, None, labels)["acceptance"]
    assert a["accepted_outliers_count"] == 0 and a["recall"] == 1.0, a  # measured: 127 / 127, 0 / 127
