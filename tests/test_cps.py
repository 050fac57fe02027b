"""CPS and OFCC (issue 5): registry, diagnostics, seeded outlier cases, the --clusters file, determinism.

The stage-A rules on constructed graphs (pro / against / singleton / one bad loop closure / ties), the
marginal covariance against a dense inverse and the reduced system against the plain replay are Rust
unit tests (crates/loopsieve/src/cps/).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_cli import failed, ok
from test_methods import square_graph

import loopsieve as ls

CPS_DEFAULTS = {
    "window": "10",
    "confidence": "0.95",
    "gn_iterations": "5",
    "gn_tolerance": "0.01",
    "test_updates": "64",
    "cluster_mean": "true",
    "sigma_pro": "0.1",
    "sigma_against": "0",
    "cluster_penalty": "1.0",
    "cluster_factors": "true",
    "dense_clusters": "true",
    "switch": "linear",
    "iterations": "0",
    "final_optimization": "true",
}


def test_registry_documents_every_option_of_cps_md():
    ms = {m["name"]: m for m in ls.methods()}
    cps = {p["name"]: p for p in ms["cps"]["params"]}
    for name, default in CPS_DEFAULTS.items():
        assert cps[name]["default"] == default, name
        assert cps[name]["unit"] and cps[name]["help"], name
    ofcc = {p["name"]: p for p in ms["ofcc"]["params"]}
    assert ofcc["gn_iterations"]["default"] == "30" and ofcc["confidence"]["default"] == "0.95"
    assert ofcc["final_optimization"]["default"] == "true"
    assert "Wu & Beltrame" in ms["cps"]["reference"] and "Bai" in ms["ofcc"]["reference"]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method", ["cps", "ofcc"])
def test_false_loop_closure_rejected_true_ones_kept(dim, method):
    g, bad = square_graph(dim)
    r = ls.optimize(g, method)
    lc = np.flatnonzero(g.is_loop_closure)
    assert not r.accepted[bad]
    assert r.accepted[lc[lc != bad]].all()
    d = r.diagnostics
    assert d["threshold"] == pytest.approx({2: 7.8147, 3: 12.5916}[dim], abs=1e-3)
    assert sorted(d["lc_edge"]) == list(lc)
    v = {x["index"]: x for x in r.verdicts()}
    assert v[bad]["accepted"] is False
    if method == "ofcc":
        assert v[bad]["passed_test"] is False and v[bad]["ofc"] > d["threshold"]
    else:
        # here the false loop closure is a cluster of its own: untested in stage A, switched off in B
        assert v[bad]["class"] == "singleton" and v[bad]["ofc"] is None and v[bad]["switch"] < 0.5
        assert {x["class"] for k, x in v.items() if k != bad} == {"pro-odometry"}


@pytest.fixture(scope="module")
def csail_random():
    return ls.inject(ls.read("csail"), scheme="random", outliers="10%", seed=1)


@pytest.fixture(scope="module")
def csail_mixed():
    return ls.inject(ls.read("csail"), scheme="mixed", outliers="30%", seed=1)


@pytest.mark.parametrize("case", ["csail_random", "csail_mixed"])
@pytest.mark.parametrize("method", ["cps", "ofcc"])
def test_seeded_outliers_on_csail(request, case, method):
    graph, labels = request.getfixturevalue(case)
    r = ls.optimize(graph, method)
    e = ls.evaluate(r, "csail", labels)
    a = e["acceptance"]
    # measured (seed 1): cps and ofcc accept no outlier and keep every inlier on both cases
    assert a["precision"] >= 0.99 and a["recall"] >= 0.95, a
    assert e["trajectory"]["ate"] < 0.05, e["trajectory"]


def test_manhattan_mixed_50_percent():
    graph, labels = ls.inject(ls.read("manhattan"), scheme="mixed", outliers="50%", seed=1)
    r = ls.optimize(graph, "cps")
    e = ls.evaluate(r, "manhattan", labels)
    a = e["acceptance"]
    # measured: 0 of 1960 outliers accepted, 31 of 1954 inliers rejected (stage A), ATE 5.7 cm
    assert a["accepted_outliers_count"] == 0, a
    assert a["recall"] >= 0.98, a
    assert e["trajectory"]["ate"] < 0.1, e["trajectory"]
    d = r.diagnostics
    classes = {c["class"] for c in r.clusters()}
    assert classes == {"pro-odometry", "against-odometry", "singleton"}
    assert set(d["stage_seconds"]) == {
        "odometry chain",
        "clustering",
        "cluster tests",
        "switchable optimisation",
        "final least squares",
    }
    # every loop closure is in exactly one cluster
    members = np.concatenate([c["members"] for c in r.clusters()])
    assert sorted(members) == sorted(np.flatnonzero(graph.is_loop_closure))


def test_3d_garage_random_outliers():
    graph, labels = ls.inject(ls.read("garage"), scheme="random", outliers="10%", seed=1)
    r = ls.optimize(graph, "cps")
    a = ls.evaluate(r, None, labels)["acceptance"]
    assert r.diagnostics["threshold"] == pytest.approx(12.5916, abs=1e-3)
    # measured: precision 0.9935, recall 0.992 (3 of 463 outliers accepted, 37 of 4665 inliers rejected)
    assert a["precision"] >= 0.99 and a["recall"] >= 0.95, a


def test_3d_sphere2500_random_outliers():
    """Slow (≈ 3 min on 2 cores): sphere2500's rings fall into a few huge clusters, whose test-1 replay
    refactorises a system as large as the graph once per loop closure (docs/cps.md)."""
    graph, labels = ls.inject(ls.read("sphere2500"), scheme="random", outliers="10%", seed=1)
    r = ls.optimize(graph, "cps")
    a = ls.evaluate(r, None, labels)["acceptance"]
    # measured: precision 1, recall 1 (272 outliers, 2449 inliers)
    assert a["precision"] >= 0.99 and a["recall"] >= 0.95, a
    assert max(c["size"] for c in r.clusters()) > 500


def test_cps_is_deterministic(csail_mixed):
    graph, _ = csail_mixed
    a = ls.optimize(graph, "cps")
    b = ls.optimize(graph, "cps")
    assert np.array_equal(a.poses, b.poses)
    assert a.verdicts() == b.verdicts()
    assert a.clusters_text() == b.clusters_text()


def test_options_reach_stage_b(csail_mixed):
    graph, _ = csail_mixed
    base = ls.optimize(graph, "cps")
    none = ls.optimize(graph, "cps", cluster_factors=False)
    assert base.diagnostics["cluster_factors"] > 0 and none.diagnostics["cluster_factors"] == 0
    fixed = ls.optimize(graph, "cps", iterations=30, final_optimization=False)
    assert fixed.iterations == 30 and fixed.params["iterations"] == 30
    with pytest.raises(ls.ParameterError, match="window"):
        ls.optimize(graph, "cps", window=0)
    with pytest.raises(ls.ParameterError, match="confidence"):
        ls.optimize(graph, "cps", confidence=1.5)


def test_cli_writes_clusters_and_json(run, csail_mixed, tmp_path):
    graph, labels = csail_mixed
    src = tmp_path / "in.g2o"
    graph.write(src)
    labels.write(tmp_path / "in.labels.json")
    out = ok(
        run(
            "optimize",
            src,
            "--method",
            "cps",
            "--clusters",
            "c.txt",
            "--json",
            "r.json",
            "--labels",
            "in.labels.json",
        )
    )
    assert "stage A:" in out.output and "clusters" in out.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["params"]["sigma_pro"] == 0.1 and report["params"]["window"] == 10
    blocks = (tmp_path / "c.txt").read_text().strip("\n").split("\n\n")
    assert len(blocks) == len(report["clusters"])
    lines = [ln.split() for b in blocks for ln in b.splitlines()]
    assert len(lines) == report["counts"]["loop_closures"]
    assert all(len(ln) == 4 for ln in lines)
    ids = {(v["from"], v["to"]) for v in report["verdicts"]}
    assert {(int(a), int(b)) for a, b, _, _ in lines} == ids
    for v in report["verdicts"]:
        assert {"cluster", "class", "ofc", "score", "switch", "accepted"} <= set(v) or v[
            "class"
        ] == "rejected"
    # never overwrite; --clusters only for cps
    failed(run("optimize", src, "--method", "cps", "--clusters", "c.txt"))
    failed(run("optimize", src, "--method", "dcs", "--clusters", "d.txt"))
    assert not (tmp_path / "d.txt").exists()


def test_folded_updates_keep_the_verdicts_of_the_plain_tests_with_fewer_factorisations():
    """A 3D cluster of 258 loop closures (sphere2500's first 300 poses, 20 % mixed outliers): folding
    accepted loop closures in by low-rank updates (the default) gives the plain procedure's stage-A
    classes and final verdicts with a quarter of its factorisations; test_updates=0 is the plain one."""
    g, labels = ls.inject(ls.read("sphere2500").prefix(300), scheme="mixed", outliers=20, seed=1)
    plain = ls.optimize(g, method="cps", test_updates=0)
    fast = ls.optimize(g, method="cps")
    dp, df = plain.to_dict(), fast.to_dict()
    assert max(c["size"] for c in df["clusters"]) > 200
    assert [v["class"] for v in dp["verdicts"]] == [v["class"] for v in df["verdicts"]]
    assert np.array_equal(plain.accepted, fast.accepted)
    lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
    assert fast.accepted[lc & ~out].all()
    assert df["test_factorizations"] * 3 < dp["test_factorizations"]
    assert df["test_folds"] > 200 and dp["test_folds"] == 0
    assert df["params"]["test_updates"] == 64 and dp["params"]["test_updates"] == 0
    np.testing.assert_allclose(plain.poses, fast.poses, atol=1e-6)


def test_ofcc_folded_updates_keep_the_walks_verdicts_with_fewer_factorisations():
    """OFCC's walk at its default (accepted loop closures folded in, test_updates=64, borderline tests
    taken again on the re-optimised system) against the authors' re-optimisation after every
    acceptance (test_updates=0), on a graph where the walk is right: the same verdicts, a fraction of
    the factorisations, the folds and the parameters reported."""
    g, labels = ls.inject(ls.read("sphere2500").prefix(300), scheme="mixed", outliers=20, seed=1)
    plain = ls.optimize(g, method="ofcc", test_updates=0)
    fast = ls.optimize(g, method="ofcc")
    dp, df = plain.to_dict(), fast.to_dict()
    assert dp["params"]["test_updates"] == 0 and df["params"]["test_updates"] == 64
    assert df["params"]["recheck"] == 2.0
    assert np.array_equal(plain.accepted, fast.accepted)
    lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
    assert fast.accepted[lc & ~out].all()
    assert dp["test_folds"] == 0 and df["test_folds"] > 100
    assert dp["test_rechecks"] == 0
    assert df["test_factorizations"] * 3 < dp["test_factorizations"]
    np.testing.assert_allclose(plain.poses, fast.poses, atol=1e-6)


@pytest.mark.parametrize("switch", ["linear", "sigmoid"])
def test_cluster_mean_is_the_all_pairs_objective(switch):
    """Dense cluster factors through an auxiliary cluster mean (the default) reach the optimum of
    the all-pairs factors: same verdicts, switches and poses to solver tolerance."""
    g, _ = ls.inject(ls.read("intel"), scheme="mixed", outliers=30, seed=2)
    star = ls.optimize(g, method="cps", switch=switch)
    pairs = ls.optimize(g, method="cps", switch=switch, cluster_mean=False)
    ds, dp = star.to_dict(), pairs.to_dict()
    assert max(c["survivors"] for c in ds["clusters"]) >= 10
    assert ds["cluster_factors"] == dp["cluster_factors"]
    assert np.array_equal(star.accepted, pairs.accepted)
    pairs_of = zip(ds["verdicts"], dp["verdicts"])
    sw = [(a["switch"], b["switch"]) for a, b in pairs_of if a["switch"] is not None]
    assert sw and max(abs(a - b) for a, b in sw) < 1e-4
    np.testing.assert_allclose(star.poses, pairs.poses, atol=1e-5)
