"""Robust methods (issue 4, first slice): M-estimators, dcs, sc — registry, verdicts, documented behaviour.

The formulas and tuning rules are in docs/methods.md; the Rust unit tests (crates/loopsieve/src/methods/:
mestimator.rs, dcs.rs, switchable.rs, …) check the kernels against numeric derivatives and the SC/DCS
fixed-point formulas.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import loopsieve as ls

KERNELS = {"huber": 1.345, "cauchy": 2.3849, "geman-mcclure": 1.0, "tukey": 4.6851, "welsch": 2.9846}
ROBUST = [*KERNELS, "dcs", "sc"]
#: the information calibration's parameters (docs/methods.md): dcs, sc, gnc, the kernels, pcm, pcm+gnc
CALIBRATION = {"calibrate_below": "5e-3", "calibrate_to": "2e-2", "calibrate_runs": "5"}
SOLVER = {
    "solver",
    "max_iterations",
    "relative_cost_tolerance",
    "step_tolerance",
    "initial_lambda",
    "fixed_iterations",
    "gn_grace_iterations",
    "gn_cycle_steps",
    "prune",
    "reuse_factorization",
}


def _yaw_quat(t: float) -> list[float]:
    return [0.0, 0.0, np.sin(t / 2), np.cos(t / 2)]


def square_graph(dim: int, wrong: float = 20.0) -> tuple[ls.PoseGraph, int]:
    """Two laps around a 10 m square (1 m steps), exact measurements, a drifted initial guess, true loop
    closures from lap 2 to lap 1 every 4 poses and one false loop closure off by ``wrong`` metres
    (returned: its edge index)."""
    n = 80
    theta = np.zeros(n)
    xy = np.zeros((n, 2))
    for k in range(1, n):
        theta[k] = theta[k - 1] + (np.pi / 2 if k % 10 == 0 else 0.0)
        xy[k] = xy[k - 1] + [np.cos(theta[k - 1]), np.sin(theta[k - 1])]

    def between(i: int, j: int) -> tuple[np.ndarray, float]:
        c, s = np.cos(theta[i]), np.sin(theta[i])
        d = xy[j] - xy[i]
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]), theta[j] - theta[i]

    pairs = [(k - 1, k) for k in range(1, n)] + [(k, k - 40) for k in range(41, n, 4)] + [(67, 14)]
    rows = []
    for a, b in pairs:
        t, yaw = between(a, b)
        if (a, b) == (67, 14):
            t = t + np.array([wrong, -0.3 * wrong])
        rows.append((t, yaw))
    rng = np.random.default_rng(5)
    drift = np.cumsum(rng.normal(0, 0.01, n))  # heading drift of the initial guess
    start_theta = theta + drift
    start_xy = xy + np.cumsum(rng.normal(0, 0.02, (n, 2)), axis=0)
    f = np.array([a for a, _ in pairs])
    t_ = np.array([b for _, b in pairs])
    if dim == 2:
        poses = np.column_stack([start_xy, start_theta])
        z = np.array([[*t, yaw] for t, yaw in rows])
        info = np.tile(np.eye(3) * 100.0, (len(pairs), 1, 1))
    else:
        poses = np.array([[x, y, 0.0, *_yaw_quat(th)] for (x, y), th in zip(start_xy, start_theta)])
        z = np.array([[*t, 0.0, *_yaw_quat(yaw)] for t, yaw in rows])
        info = np.tile(np.eye(6) * 100.0, (len(pairs), 1, 1))
    g = ls.PoseGraph.from_arrays(poses, f, t_, z, info)
    return g, len(pairs) - 1


# ---------------------------------------------------------------------------------------------- registry
def test_registry_lists_every_method_with_documented_defaults():
    ms = {m["name"]: m for m in ls.methods()}
    assert set(ms) >= {"l2", *ROBUST}
    for name, scale in KERNELS.items():
        params = {p["name"]: p for p in ms[name]["params"]}
        assert float(params["scale"]["default"]) == scale
        assert "χ" in params["scale"]["unit"]
        calibration = set() if name == "tukey" else set(CALIBRATION)  # (docs/methods.md: why not tukey)
        assert set(params) == SOLVER | {"scale"} | calibration
        assert {k: params[k]["default"] for k in calibration} == {k: CALIBRATION[k] for k in calibration}
    assert {p["name"]: p["default"] for p in ms["dcs"]["params"]}["phi"] == "1.0"
    sc = {p["name"]: p["default"] for p in ms["sc"]["params"]}
    assert sc["sigma"] == "1.0" and sc["switch"] == "linear"
    for m in ms.values():
        assert m["reference"] and m["verdict"] and m["summary"]
        for p in m["params"]:
            assert p["unit"] and p["default"] and p["help"], (m["name"], p)
    assert "Agarwal" in ms["dcs"]["reference"] and "Sünderhauf" in ms["sc"]["reference"]


def test_params_are_typed_and_checked():
    g, _ = square_graph(2)
    r = ls.optimize(g, method="dcs", phi=5)
    assert r.params["phi"] == 5.0 and isinstance(r.params["phi"], float)
    assert set(r.params) == SOLVER | {"phi"} | set(CALIBRATION)
    with pytest.raises(ls.ParameterError, match="phi"):
        ls.optimize(g, method="dcs", sigma=1.0)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ls.ParameterError, match="> 0"):
            ls.optimize(g, method="sc", sigma=bad)
    with pytest.raises(ls.ParameterError, match="linear \\| sigmoid"):
        ls.optimize(g, method="sc", switch="cubic")
    with pytest.raises(ls.ParameterError, match="bool, int, float or str"):
        ls.optimize(g, method="huber", scale=[1.0])
    with pytest.raises(ls.ParameterError):
        ls.optimize(g, method="huber", max_iterations=-3)


# ---------------------------------------------------------------------------------------------- behaviour
@pytest.mark.parametrize("dim", [2, 3])
def test_false_loop_closure_rejected_true_ones_accepted(dim):
    g, bad = square_graph(dim)
    l2 = ls.optimize(g)
    assert all(v["accepted"] and v["weight"] == 1.0 for v in l2.verdicts())  # l2 accepts everything
    for method in ROBUST:
        r = ls.optimize(g, method=method)
        v = {e["index"]: e for e in r.verdicts()}
        assert not v[bad]["accepted"], (method, v[bad])
        if method != "huber":  # convex: a 20 m outlier keeps a bounded pull (docs/methods.md)
            assert all(e["accepted"] for k, e in v.items() if k != bad), method
        assert r.converged or method == "huber", (method, r.termination)
        odo = g.is_odometry
        assert np.all(r.weights[odo] == 1.0) and np.all(r.accepted[odo])


def test_verdict_fields_per_method():
    g, _ = square_graph(2)
    for method, key in (("dcs", "scale"), ("sc", "switch"), ("cauchy", None), ("l2", None)):
        r = ls.optimize(g, method=method)
        d = json.loads(json.dumps(r.to_dict()))
        assert d["verdict_basis"] == (key or "weight") and d["verdict_rule"]
        assert set(d["params"]) >= SOLVER
        for e in d["verdicts"]:
            expected = {"index", "from", "to", "weight", "accepted"} | ({key} if key else set())
            assert set(e) == expected
            if key == "scale":
                assert e["weight"] == pytest.approx(e["scale"] ** 2, rel=1e-12)
                assert e["accepted"] == (e["scale"] > 0.5)
            elif key == "switch":
                assert e["weight"] == pytest.approx(e["switch"] ** 2, rel=1e-12)
                assert e["accepted"] == (e["switch"] > 0.5)
            else:
                assert e["accepted"] == (e["weight"] > 0.5)
        assert d["counts"]["accepted_loop_closures"] == sum(e["accepted"] for e in d["verdicts"])


def test_dcs_scale_is_the_formula_at_the_final_poses():
    """The scale is DCS's formula at the final poses. (The square is noise-free — variance factors
    1e-13 to 1e-10 at dcs's answers, below the calibration's floor: nothing to calibrate against.)"""
    g, bad = square_graph(2)
    for phi in (1.0, 5.0):
        r = ls.optimize(g, method="dcs", phi=phi)
        scale = r.calibration["scale"]
        assert scale == 1.0 and r.calibration["variance_factors"][0] < 1e-8
        lc = np.flatnonzero(g.is_loop_closure)
        for k in lc:
            single = ls.PoseGraph.from_arrays(
                r.poses, g.edge_from[k : k + 1], g.edge_to[k : k + 1], g.measurements[k : k + 1],
                g.information[k : k + 1], ids=g.ids,
            )  # fmt: skip
            chi2 = single.cost() * scale
            assert r.basis[k] == pytest.approx(min(1.0, 2 * phi / (phi + chi2)), rel=1e-9, abs=1e-12)
        assert r.basis[bad] < 0.01


@pytest.mark.parametrize("dim", [2, 3])
def test_sc_sigma_small_keeps_a_moderate_outlier_on(dim):
    """Documented: a switch settles at 1/(1 + σ²χ²); smaller σ keeps more loop closures on. A 3 m error is
    switched off with σ = 1 and kept with σ = 0.1."""
    g, bad = square_graph(dim, wrong=3.0)
    off = ls.optimize(g, method="sc", sigma=1.0)
    on = ls.optimize(g, method="sc", sigma=0.1)
    assert off.basis[bad] < 0.05 and not off.accepted[bad]
    assert on.basis[bad] > 0.9 and on.accepted[bad]
    lc = g.is_loop_closure
    assert np.all(off.accepted[lc & (np.arange(g.num_edges) != bad)])


def test_sc_sigmoid_and_the_papers_fixed_iterations():
    g, bad = square_graph(2)
    r = ls.optimize(g, method="sc", solver="gn", max_iterations=30, fixed_iterations=True)
    assert r.iterations == 30 and not r.accepted[bad]
    s = ls.optimize(g, method="sc", switch="sigmoid", sigma=10.0)
    assert s.params["switch"] == "sigmoid" and not s.accepted[bad]
    assert np.all(s.accepted[g.is_loop_closure & (np.arange(g.num_edges) != bad)])


def test_robust_methods_are_deterministic():
    g, _ = square_graph(3)
    for method in ROBUST:
        a, b = ls.optimize(g, method=method), ls.optimize(g, method=method)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert a.verdicts() == b.verdicts()


# ---------------------------------------------------------------------------------------------- injected
@pytest.fixture(scope="module")
def csail_injected():
    return ls.inject(ls.read("csail"), scheme="random", outliers="10%", seed=1)


@pytest.mark.parametrize(
    "method, min_recall",
    [("dcs", 0.95), ("sc", 0.9)],  # measured: dcs 124/127 = 0.976, sc 116/127 = 0.913
)
def test_seeded_random_outliers_on_csail(csail_injected, method, min_recall):
    graph, labels = csail_injected
    assert (labels.n_in, labels.n_out) == (127, 14)
    r = ls.optimize(graph, method=method)
    a = ls.evaluate(r, None, labels)["acceptance"]
    assert a["recall"] >= min_recall, a
    assert a["accepted_outliers_count"] == 0, a  # measured: all 14 outliers rejected
    l2 = ls.evaluate(ls.optimize(graph), None, labels)["acceptance"]
    assert l2["accepted_outliers"] == 1.0 and l2["recall"] == 1.0


# measured on csail and intel with 10 % random outliers (seed 1), before → after the step stretching
# (crates/loopsieve/src/methods/stretch.rs): csail dcs 78 → 26, geman-mcclure 50 → 23, sc 39 → 25;
# intel sc 100 → 32, geman-mcclure 44 → 25; the same verdicts and ATE to the digits shown in
# benchmarks/RESULTS.md.
@pytest.mark.parametrize(
    "name, method, most_iterations",
    [
        ("csail", "dcs", 35),
        ("csail", "geman-mcclure", 30),
        ("csail", "sc", 30),
        ("intel", "sc", 45),
        ("intel", "geman-mcclure", 32),
    ],
)
def test_linearly_converging_solves_are_stretched(name, method, most_iterations):
    graph, _ = ls.inject(ls.read(name), scheme="random", outliers="10%", seed=1)
    r = ls.optimize(graph, method=method)
    assert r.converged, r.termination
    assert r.iterations <= most_iterations, (r.iterations, r.termination)
    # at the fixed point: a solve to a much tighter tolerance from the same start ends where it did
    tight = ls.optimize(
        graph, method=method, relative_cost_tolerance=0.0, step_tolerance=1e-12, max_iterations=1000
    )
    assert np.abs(tight.poses - r.poses).max() < 1e-4
    np.testing.assert_array_equal(tight.accepted, r.accepted)


def test_a_gauss_newton_cycle_hands_over_to_levenberg_marquardt():
    """gnc's inner Gauss–Newton solves on csail with 30 % random outliers step back and forth between
    two states (solver auto, docs/conventions.md): the cycle rule hands over to Levenberg–Marquardt
    and reaches the same optimum in fewer iterations (measured: 195 → 157)."""
    graph, labels = ls.inject(ls.read("csail"), scheme="random", outliers="30%", seed=1)
    off = ls.optimize(graph, method="gnc", gn_cycle_steps=0)
    on = ls.optimize(graph, method="gnc")
    assert on.params["gn_cycle_steps"] == 3 and off.params["gn_cycle_steps"] == 0
    assert on.converged and off.converged
    assert on.iterations < 0.9 * off.iterations, (on.iterations, off.iterations)
    np.testing.assert_array_equal(on.accepted, off.accepted)
    assert np.abs(on.poses - off.poses).max() < 1e-6
    a = ls.evaluate(on, None, labels)["acceptance"]
    assert a["accepted_outliers_count"] == 0 and a["rejected_inliers_count"] == 0, a


def test_seeded_random_outliers_3d_sphere2500_dcs():
    graph, labels = ls.inject(ls.read("sphere2500"), scheme="random", outliers="10%", seed=1)
    r = ls.optimize(graph, method="dcs")
    a = ls.evaluate(r, None, labels)["acceptance"]
    # measured: every inlier accepted, all 272 outliers rejected, 12 iterations
    assert a["n_out"] == 272 and a["accepted_outliers_count"] == 0, a
    assert a["recall"] >= 0.99, a
    assert r.converged, r.termination


# ---------------------------------------------------------------------------------------------- maxmix, gnc
MAXMIX_DEFAULTS = {"null_weight": "1e-3", "null_scale": "1e-6"}
GNC_DEFAULTS = {
    "loss": "tls",
    "confidence": "0.99",
    "mu_step": "1.4",
    "max_outer_iterations": "100",
    "cost_tolerance": "1e-5",
    "weight_tolerance": "1e-4",
}


def test_registry_maxmix_gnc_parameters_and_defaults():
    ms = {m["name"]: m for m in ls.methods()}
    for name, own in (("maxmix", MAXMIX_DEFAULTS), ("gnc", {**GNC_DEFAULTS, **CALIBRATION})):
        params = {p["name"]: p for p in ms[name]["params"]}
        assert set(params) == SOLVER | set(own)
        assert {k: params[k]["default"] for k in own} == own
        assert all(p["unit"] and p["help"] for p in params.values())
    assert {p["name"]: p["default"] for p in ms["gnc"]["params"]}["relative_cost_tolerance"] == "1e-5"
    assert "Olson" in ms["maxmix"]["reference"] and "Yang" in ms["gnc"]["reference"]
    assert "0.5" in ms["gnc"]["verdict"] and "inlier component" in ms["maxmix"]["verdict"]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method, params", [("maxmix", {}), ("gnc", {}), ("gnc", {"loss": "gm"})])
def test_maxmix_gnc_reject_the_false_loop_closure(dim, method, params):
    g, bad = square_graph(dim)
    r = ls.optimize(g, method=method, **params)
    v = {e["index"]: e for e in r.verdicts()}
    assert not v[bad]["accepted"], v[bad]
    assert all(e["accepted"] for k, e in v.items() if k != bad)
    assert r.converged, r.termination
    assert np.all(r.weights[g.is_odometry] == 1.0)
    if method == "maxmix":  # the null component: weight s, cost s·χ² − 2 ln w − d ln s
        assert v[bad]["weight"] == 1e-6
        assert all(e["weight"] == 1.0 for k, e in v.items() if k != bad)
    elif not params:
        assert v[bad]["weight"] == 0.0  # TLS weights end binary


def test_maxmix_gnc_json_carries_parameters_and_verdicts():
    g, bad = square_graph(2)
    expected = {
        "maxmix": {"null_weight": 0.01, "null_scale": 1e-6},
        "gnc": {
            "loss": "gm",
            "confidence": 0.95,
            "mu_step": 1.4,
            "max_outer_iterations": 100,
            "cost_tolerance": 1e-5,
            "weight_tolerance": 1e-4,
            "relative_cost_tolerance": 1e-5,
        },
    }
    for method, params in (("maxmix", {"null_weight": 0.01}), ("gnc", {"loss": "gm", "confidence": 0.95})):
        r = ls.optimize(g, method=method, **params)
        d = json.loads(json.dumps(r.to_dict()))
        calibration = set(CALIBRATION) if method == "gnc" else set()
        assert set(d["params"]) == SOLVER | set(expected[method]) | calibration
        assert {k: d["params"][k] for k in expected[method]} == expected[method]
        assert d["verdict_basis"] == "weight" and d["verdict_rule"]
        assert [e["index"] for e in d["verdicts"] if not e["accepted"]] == [bad]
        for e in d["verdicts"]:
            assert set(e) == {"index", "from", "to", "weight", "accepted"}
    with pytest.raises(ls.ParameterError, match="\\(0, 1\\)"):
        ls.optimize(g, method="gnc", confidence=1.0)
    with pytest.raises(ls.ParameterError, match="tls \\| gm"):
        ls.optimize(g, method="gnc", loss="huber")
    with pytest.raises(ls.ParameterError, match="\\(0, 1\\)"):
        ls.optimize(g, method="maxmix", null_scale=2.0)


def test_maxmix_gnc_are_deterministic():
    g, _ = square_graph(3)
    for method, params in (("maxmix", {}), ("gnc", {}), ("gnc", {"loss": "gm"})):
        a, b = ls.optimize(g, method=method, **params), ls.optimize(g, method=method, **params)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert a.verdicts() == b.verdicts() and a.iterations == b.iterations


@pytest.mark.parametrize(
    "method, params, min_recall, max_accepted_outliers",
    [
        ("maxmix", {}, 0.99, 0),  # measured: 126/127 inliers, 0/14 outliers
        ("gnc", {}, 1.0, 0),  # measured: 127/127, 0/14
        ("gnc", {"loss": "gm"}, 0.99, 1),  # measured: 127/127, 1/14
    ],
)
def test_maxmix_gnc_seeded_random_outliers_on_csail(
    csail_injected, method, params, min_recall, max_accepted_outliers
):
    graph, labels = csail_injected
    r = ls.optimize(graph, method=method, **params)
    a = ls.evaluate(r, None, labels)["acceptance"]
    assert a["recall"] >= min_recall, a
    assert a["accepted_outliers_count"] <= max_accepted_outliers, a
    assert r.converged, r.termination


def test_a_refinement_stagnated_at_rounding_keeps_the_false_loop_closures_out():
    """dcs on sphere2500 with 30 % mixed outliers: the first large step after the false loop closures
    left the structure refines only to ~5e-9 (rounding). Taken as it is, they stay out — the final
    structure is the clean graph's — and the answer is the unpruned solve's."""
    clean = ls.read("sphere2500")
    g, labels = ls.inject(clean, scheme="mixed", outliers=30, seed=1)
    ours = ls.optimize(g, "dcs")
    full = ls.optimize(g, "dcs", prune=False)
    pruned = ours.to_dict()
    clean_nnz = ls.optimize(clean, "l2").to_dict()["system"]["factor_nnz"]
    assert pruned["system"]["factor_nnz"] <= 1.05 * clean_nnz  # was 1.8× before
    assert np.array_equal(np.asarray(ours.accepted), np.asarray(full.accepted))
    assert not np.asarray(ours.accepted)[labels.outlier_indices].any()
    gap = np.abs(np.asarray(ours.graph.poses) - np.asarray(full.graph.poses)).max()
    assert gap < 1e-8 * clean.extent


def test_a_stiff_switch_prior_prunes_the_false_loop_closures_it_holds_near_zero():
    """sc with σ = 0.1 holds a false loop closure's switch near 1/(1 + σ²χ²), not at 0 (scales 1e-6 …
    1e-3, above the rule's 1e-6): the structure's threshold follows σ, so they leave it, and the
    answer is the unpruned solve's (docs/methods.md, Pruning)."""
    g, labels = ls.inject(ls.read("manhattan").prefix(1200), scheme="random", outliers=50, seed=1)
    ours = ls.optimize(g, "sc", sigma=0.1)
    full = ls.optimize(g, "sc", sigma=0.1, prune=False)
    sys_ours, sys_full = ours.to_dict()["system"], full.to_dict()["system"]
    assert sys_ours["pruned_peak"] > 0.3 * len(labels.outlier_indices)
    assert sys_ours["factor_nnz"] < 0.6 * sys_full["factor_nnz"]
    assert np.array_equal(np.asarray(ours.accepted), np.asarray(full.accepted))
    gap = np.abs(np.asarray(ours.graph.poses) - np.asarray(full.graph.poses)).max()
    assert gap < 1e-8, gap
