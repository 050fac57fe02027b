"""cps+ (issue 12): cps verified at its own solution and compared with a dcs second opinion.

What is asserted: with its extensions off cps+ is cps bit for bit; with them on, the verdicts are a
fixed point of truncated least squares (accepted ⇔ eᵀΩe below the gate at the returned poses); on seeded
cases from four outlier generators where cps loses true loop closures or locks a false answer in, cps+
finds every true one and no false one; the JSON carries the comparison; the CLI prints it and refuses
bad parameters in one line; the same input gives the same output bit for bit.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_cli import failed, ok
from test_methods import square_graph

import loopsieve as ls
from loopsieve import _core

OWN = {
    "verify": "true",
    "verify_confidence": "0.95",
    "admit": "10",
    "admit_confidence": "0.999999999999",
    "verify_rounds": "20",
    "verify_iterations": "2",
    "second_opinion": "dcs+sc",
    "second_phi": "1.0",
    "second_sigma": "1.0",
    "descent": "0",
    "descent_margin": "2",
    "descent_confidence": "0.999",
    "pcm_opinion": "1000",
    "agree_within": "2",
    "calibrate_below": "5e-3",
    "calibrate_to": "2e-2",
    "calibrate_runs": "5",
    "start_off_fill": "100",
}


def _outliers(labels, graph) -> np.ndarray:
    return labels.is_outlier(graph.num_edges)


@pytest.fixture(scope="module")
def intel_random():
    return ls.inject(ls.read("intel"), scheme="random", outliers="20%", seed=1)


def test_registry_has_cps_parameters_and_its_own():
    ms = {m["name"]: m for m in ls.methods()}
    cps = {p["name"]: p["default"] for p in ms["cps"]["params"]}
    plus = {p["name"]: p for p in ms["cps+"]["params"]}
    assert {n: plus[n]["default"] for n in cps} == cps
    assert {n: plus[n]["default"] for n in OWN} == OWN
    assert set(plus) == set(cps) | set(OWN)
    for name in OWN:
        assert plus[name]["unit"] and plus[name]["help"], name
    assert "Wu & Beltrame" in ms["cps+"]["reference"]
    names = [m["name"] for m in ls.methods()]
    assert names.index("cps+") == names.index("cps") + 1


def test_extensions_off_is_cps(intel_random):
    g, _ = intel_random
    a = ls.optimize(g, "cps")
    off = dict(verify=False, second_opinion="none", calibrate_below=0.0, start_off_fill=0.0)
    b = ls.optimize(g, "cps+", **off)
    assert np.array_equal(a.poses, b.poses)
    assert np.array_equal(a.accepted, b.accepted) and np.array_equal(a.weights, b.weights)
    assert b.basis_kind == "switch" and "verification" not in b.to_dict()
    assert "calibration" not in b.to_dict()
    assert a.to_dict()["verdicts"] == b.to_dict()["verdicts"]


_BARE = dict(verify=False, second_opinion="none", calibrate_below=0.0)


def _starts(scheme, outliers, ratio):
    """A 3000-pose grid with `scheme` outliers, and cps's part of cps+ from the mean and from off
    (where the unproven loop closures multiply the cost by `ratio` or more), both checked: off
    reports its fill, its largest factorisation is `ratio`× cheaper, neither accepts a false loop
    closure, and both keep as many true ones within 2 % of them."""
    g, _ = ls.generate("grid", poses=3000, dim=2, seed=1)
    g, labels = ls.inject(g, scheme=scheme, outliers=outliers, seed=1)
    mean = ls.optimize(g, "cps+", start_off_fill=0.0, **_BARE)
    off = ls.optimize(g, "cps+", start_off_fill=1.0, **_BARE)
    d = off.to_dict()
    assert d["stage_b_start_off"] is True and d["stage_b_start_off_fill"] > ratio
    assert "stage_b_start_off_fill" not in mean.to_dict()
    assert off.system["factor_flops_peak"] * ratio < mean.system["factor_flops_peak"]
    out = _outliers(labels, g)
    lc = np.asarray(g.roles) == "loop_closure"
    for r in (mean, off):
        assert not (r.accepted & out).any()
    # (cps+'s verification takes the few lost back: the against-odometry test below)
    assert abs(int((off.accepted & lc).sum()) - int((mean.accepted & lc).sum())) <= 0.02 * (lc & ~out).sum()
    return g, out, lc, mean


def test_singletons_start_off_where_they_would_fill_the_structure():
    # random false loop closures are singletons, and at cps's start (on) they fill stage B's
    # first factorisations; started off they stay out, and the first step turns on the true ones
    g, _, _, mean = _starts("random", 30, 20)
    assert np.array_equal(ls.optimize(g, "cps").accepted, mean.accepted)
    # a fill far below the threshold leaves the start at the mean: the same answer
    high = ls.optimize(g, "cps+", start_off_fill=1e12, **_BARE)
    assert np.array_equal(high.poses, mean.poses)
    assert high.to_dict()["stage_b_start_off"] is False


def test_against_odometry_clusters_start_off_where_they_would_fill_the_structure():
    # grouped false loop closures form clusters that stage A finds consistent only among
    # themselves (against-odometry); at cps's start (on) they fill stage B's first factorisations
    g, out, lc, mean = _starts("mixed", 50, 5)
    assert (np.asarray(mean.diagnostics["lc_class"]) == "against-odometry").sum() > 20
    # the whole of cps+ gives the same verdicts from either start: every true one, no false one
    full = [ls.optimize(g, "cps+", start_off_fill=f) for f in (0.0, 1.0)]
    assert np.array_equal(full[0].accepted, full[1].accepted)
    assert np.array_equal(full[0].accepted & lc, lc & ~out)


def test_verdicts_are_the_fixed_point_of_the_gate(intel_random):
    g, _ = intel_random
    r = ls.optimize(g, "cps+")
    d = r.to_dict()
    v = d["verification"]
    gate = _core.chi2_quantile(0.95, 3)
    assert v["threshold"] == pytest.approx(gate)
    names = [a["name"] for a in v["answers"]]
    assert names[:2] == ["cps", "dcs"] and names[2:] in ([], ["sc", "pcm"]) and v["chosen"] in names
    assert all(a["converged"] for a in v["answers"])
    chosen = next(a for a in v["answers"] if a["name"] == v["chosen"])
    # the lowest, ties within 1e-9 going to the earlier answer
    assert chosen["truncated_cost"] == pytest.approx(min(a["truncated_cost"] for a in v["answers"]), rel=1e-9)
    earlier = v["answers"][: [a["name"] for a in v["answers"]].index(v["chosen"])]
    assert all(a["truncated_cost"] > chosen["truncated_cost"] * (1 + 1e-9) for a in earlier)
    lc = g.is_loop_closure
    assert chosen["accepted"] == d["counts"]["accepted_loop_closures"] == int((r.accepted & lc).sum())
    # the verdict rule: accepted exactly when eᵀΩe < gate at the returned poses
    x2 = r.graph.edge_chi2()
    assert np.array_equal(r.accepted[lc], x2[lc] < gate)
    assert np.all(r.weights[lc] == np.where(r.accepted[lc], 1.0, 0.0))
    # the returned poses are the least-squares optimum of odometry + the accepted loop closures
    keep = ~lc | r.accepted
    sub = g.with_edges(keep, poses=r.poses)
    again = ls.optimize(sub, "l2")
    assert again.cost == pytest.approx(sub.cost(), rel=1e-8)
    np.testing.assert_allclose(again.poses, r.poses, atol=1e-6)
    # its truncated cost is the one reported
    f = float(np.sum(np.where(lc, np.minimum(x2, gate), x2)))
    assert f == pytest.approx(chosen["truncated_cost"], rel=1e-9)


# Seeded cases where cps rejects true loop closures or accepts false ones, from our
# injector and the Vertigo-, riSAM- and aliasing-style generators; cps+ finds all and only the true ones.
# 3D (smallgrid3d): cps accepts 1 / 1 / 3 false loop closures and rejects 29 / 22 / 62 true ones (ATE
# 0.16 / 0.10 / 1.62 m), cps+ none (ATE ~2e-7 m).
CASES = [
    ("intel", "random", 20, 1),
    ("intel", "risam", 30, 1),
    ("intel", "aliasing", 30, 1),
    ("intel", "vertigo", 30, 2),
    ("m3500", "risam", 30, 1),
    ("smallgrid3d", "random", 30, 2),
    ("smallgrid3d", "mixed", 30, 2),
    ("smallgrid3d", "vertigo", 50, 2),
]


@pytest.mark.parametrize("dataset,scheme,percent,seed", CASES)
def test_seeded_cases_where_cps_loses(dataset, scheme, percent, seed):
    g, labels = ls.inject(ls.read(dataset), scheme=scheme, outliers=f"{percent}%", seed=seed)
    out = _outliers(labels, g)
    lc = g.is_loop_closure
    truth = ls.truth(dataset)
    cps = ls.optimize(g, "cps")
    plus = ls.optimize(g, "cps+")
    a_cps = ls.acceptance(cps.accepted, out, mask=lc)
    a_plus = ls.acceptance(plus.accepted, out, mask=lc)
    assert a_cps["rejected_inliers_count"] + a_cps["accepted_outliers_count"] > 0, a_cps  # cps loses
    assert a_plus["precision"] == 1.0 and a_plus["recall"] == 1.0, a_plus
    ate_cps = ls.evaluate(cps, truth)["trajectory"]["ate"]
    ate_plus = ls.evaluate(plus, truth)["trajectory"]["ate"]
    assert ate_plus < 1e-6 < ate_cps, (ate_plus, ate_cps)


def test_sc_is_asked_when_cps_and_dcs_disagree():
    """manhattan 50 % aliasing: cps locks a false group in, dcs (alone 7.5 m off) does not once verified;
    the two verified answers differ, so sc is asked too. ``all`` asks sc whatever the others said."""
    g, labels = ls.inject(ls.read("manhattan"), scheme="aliasing", outliers="50%", seed=1)
    r = ls.optimize(g, "cps+")
    v = r.to_dict()["verification"]
    cost = {a["name"]: a["truncated_cost"] for a in v["answers"]}
    assert list(cost) == ["cps", "dcs", "sc"] and v["chosen"] != "cps" and cost["cps"] > cost[v["chosen"]]
    a = ls.acceptance(r.accepted, _outliers(labels, g), mask=g.is_loop_closure)
    assert a["precision"] == 1.0 and a["recall"] == 1.0
    easy, _ = ls.inject(ls.read("intel"), scheme="mixed", outliers="10%", seed=1)
    lazy = ls.optimize(easy, "cps+").to_dict()["verification"]["answers"]
    every = ls.optimize(easy, "cps+", second_opinion="all").to_dict()["verification"]["answers"]
    assert [a["name"] for a in every] == ["cps", "dcs", "sc", "pcm"]
    if lazy[0]["accepted"] == lazy[1]["accepted"] and len(lazy) == 2:
        assert every[0] == lazy[0] and every[1] == lazy[1]


def test_answers_that_differ_within_agree_within_need_no_third_opinion():
    """csail: cps's and dcs's verified answers differ in 2 loop closures (dcs leaves out 2 that fit
    cps's solution, at a truncated cost 7.3 higher). Within ``agree_within`` (2) they agree: neither
    sc nor PCM is asked, and the answer is the one all four give (cps's); with 0 both are asked."""
    g, _ = ls.inject(ls.read("csail"), scheme="random", outliers=10, seed=1)
    lazy = ls.optimize(g, "cps+")
    strict = ls.optimize(g, "cps+", agree_within=0)
    v, w = lazy.to_dict()["verification"], strict.to_dict()["verification"]
    assert [a["name"] for a in v["answers"]] == ["cps", "dcs"]
    assert [a["name"] for a in w["answers"]] == ["cps", "dcs", "sc", "pcm"]
    assert v["answers"][1]["differs"] == 2 and v["answers"][0]["differs"] == 0
    assert v["answers"] == w["answers"][:2] and v["chosen"] == w["chosen"] == "cps"
    assert np.array_equal(lazy.graph.poses, strict.graph.poses)
    assert np.array_equal(lazy.accepted, strict.accepted)
    # one fewer allowed: sc and PCM are asked again
    tight = ls.optimize(g, "cps+", agree_within=1).to_dict()["verification"]
    assert [a["name"] for a in tight["answers"]] == ["cps", "dcs", "sc", "pcm"]


def test_second_opinion_wins_when_cps_locks_a_false_answer_in():
    """intel with perceptual aliasing: cps's own answer, verified, stays worse than dcs's."""
    g, _ = ls.inject(ls.read("intel"), scheme="aliasing", outliers="30%", seed=1)
    r = ls.optimize(g, "cps+", second_opinion="dcs")
    v = r.to_dict()["verification"]
    assert v["chosen"] == "dcs"
    costs = {a["name"]: a["truncated_cost"] for a in v["answers"]}
    assert costs["dcs"] < costs["cps"]
    alone = ls.optimize(g, "cps+", second_opinion="none")
    assert [a["name"] for a in alone.to_dict()["verification"]["answers"]] == ["cps"]
    # alone, cps's answer leads and is made exact (polished); beside dcs's it was not within the
    # polish margin, so its cost there is an upper bound of the same fixed point's
    own = alone.to_dict()["verification"]["answers"][0]["truncated_cost"]
    assert costs["dcs"] < own <= costs["cps"]
    assert own == pytest.approx(costs["cps"], rel=1e-4)


def test_pcm_opinion_wins_on_real_outliers():
    """Bicocca at place-recognition threshold 0.5 (real outliers, GPS truth): cps's, dcs's and sc's
    verified answers keep a mutually consistent false set (3.2 m); PCM's largest pairwise-consistent
    set, verified, has the lowest truncated cost and is 1.1 m off. Asked only on graphs with at most
    ``pcm_opinion`` loop closures, and with dcs+sc only when cps and dcs disagree."""
    g = ls.read("bicocca-0.5")
    truth = ls.truth("bicocca-0.5")
    r = ls.optimize(g, "cps+")
    v = r.to_dict()["verification"]
    cost = {a["name"]: a["truncated_cost"] for a in v["answers"]}
    assert list(cost) == ["cps", "dcs", "sc", "pcm"] and v["chosen"] == "pcm"
    assert cost["pcm"] == min(cost.values())
    assert ls.evaluate(r, truth)["trajectory"]["ate"] < 1.3
    without = ls.optimize(g, "cps+", pcm_opinion=0)
    assert [a["name"] for a in without.to_dict()["verification"]["answers"]] == ["cps", "dcs", "sc"]
    assert ls.evaluate(without, truth)["trajectory"]["ate"] > 3.0
    # above the size limit PCM is not asked
    small = ls.optimize(g, "cps+", pcm_opinion=g.num_loop_closures - 1)
    assert "pcm" not in [a["name"] for a in small.to_dict()["verification"]["answers"]]


@pytest.mark.parametrize("dim", [2, 3])
def test_false_loop_closure_rejected_true_ones_kept(dim):
    g, bad = square_graph(dim)
    r = ls.optimize(g, "cps+")
    v = {e["index"]: e for e in r.verdicts()}
    assert not v[bad]["accepted"]
    assert all(e["accepted"] for k, e in v.items() if k != bad)


def test_deterministic(intel_random):
    g, _ = intel_random
    a, b = ls.optimize(g, "cps+"), ls.optimize(g, "cps+")
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.accepted, b.accepted)
    da, db = a.to_dict(), b.to_dict()
    assert da["verification"] == db["verification"] and da["verdicts"] == db["verdicts"]


def test_bad_parameters():
    g, _ = square_graph(2)
    bad = (
        ("verify_confidence", 1.5),
        ("admit", -1.0),
        ("admit_confidence", 0.0),
        ("admit_confidence", 1.5),
        ("verify_rounds", 0),
        ("second_phi", 0.0),
        ("second_opinion", "gnc"),
        ("second_sigma", -1.0),
    )
    for name, value in bad:
        with pytest.raises(ls.ParameterError, match=name):
            ls.optimize(g, "cps+", **{name: value})


def test_cli(run, intel_random, tmp_path):
    g, labels = intel_random
    g.write(tmp_path / "in.g2o")
    labels.write(tmp_path / "in.labels.json")
    args = ("--json", "r.json", "--clusters", "c.txt", "-o", "o.g2o")
    out = ok(run("optimize", "in.g2o", "-m", "cps+", *args))
    assert "verification (gate χ² 7.815)" in out.output and "chosen:" in out.output
    assert "verdicts from cps's" in out.output
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["verification"]["answers"][0]["differs"] == 0
    assert d["method"] == "cps+" and d["params"]["admit"] == 10.0 and d["verification"]["chosen"]
    assert (tmp_path / "c.txt").is_file() and (tmp_path / "o.g2o").is_file()
    bad = failed(run("optimize", "in.g2o", "-m", "cps+", "--param", "verify_confidence=2", "-o", "x.g2o"))
    assert len(bad.output.strip().splitlines()) == 1 and "verify_confidence" in bad.output
    assert not (tmp_path / "x.g2o").exists()


def test_which_method_table_names_registered_methods_and_matches_the_readme(run):
    import pathlib

    from loopsieve.optimize import WHICH_METHOD, method_names

    names = set(method_names())
    readme = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    for situation, use, why in WHICH_METHOD:
        for m in use.split(" or "):
            assert m in names, m
        assert f"| {situation} | `{use.replace(' or ', '` or `')}` | {why} |" in readme, situation
    out = ok(run("methods")).output
    assert "Which method?" in out and "cps+" in out


def test_online_replay_ends_at_the_batch_answer(intel_random):
    g, _ = intel_random
    rep = ls.replay(g, method="cps+", every=100)
    batch = ls.optimize(g, "cps+")
    assert np.array_equal(rep.result.accepted, batch.accepted)
    assert np.abs(rep.result.poses - batch.poses).max() < 1e-6


def test_descent_leaves_out_false_loop_closures_the_fixed_point_kept():
    """intel with 50 % riSAM-style outliers, seed 2: the compared answers' fixed points keep 2 false
    loop closures the map bent to fit (ATE 0.065 m; 3 and 0.107 m without the admission's bound); the
    descent on F leaves out one of them (its removal gain exceeds the gate by the margin), the
    truncated cost drops, every true loop closure stays, and the ATE against the clean optimum falls
    eightfold. (Off by default: on the clean smallgrid3d it leaves out a true loop closure, tested
    below.)"""
    g, labels = ls.inject(ls.read("intel"), scheme="risam", outliers="50%", seed=2)
    truth = ls.truth("intel")
    out = _outliers(labels, g)
    off = ls.optimize(g, "cps+")
    on = ls.optimize(g, "cps+", descent=4)
    ate = {k: ls.evaluate(r, truth)["trajectory"]["ate"] for k, r in (("off", off), ("on", on))}
    acc_off, acc_on = np.asarray(off.accepted), np.asarray(on.accepted)
    assert (acc_off & out).sum() == 2 and (acc_on & out).sum() == 1
    lc = np.asarray(g.is_loop_closure)
    assert not (~acc_on & ~out & lc).any()
    d = on.to_dict()["verification"]
    assert "descent" not in off.to_dict()["verification"]
    desc = d["descent"]
    assert len(desc["removed"]) == 1 and all(out[k] for k in desc["removed"])
    chosen = next(a for a in d["answers"] if a["name"] == d["chosen"])
    assert chosen["truncated_cost"] < desc["truncated_cost_before"] - 2  # one step, by the margin
    assert ate["on"] < ate["off"] / 8, ate
    # F reported is F at the returned poses
    chi2 = g.with_poses(on.poses).edge_chi2()
    c = d["threshold"]
    f = chi2[~lc].sum() + np.minimum(chi2[lc], c).sum()
    assert f == pytest.approx(chosen["truncated_cost"], rel=1e-9)


def test_descent_on_a_clean_graph_follows_f_not_the_labels():
    """Why the descent is off by default: smallgrid3d's loop closure 233 is true, but the rest of the
    graph predicts it at χ² 91 (its removal gain 17 > the gate 12.6 + 2), so F is lower without it
    and the descent leaves it out of the clean graph (ATE 0.022 m against the least-squares optimum
    with it); without the descent nothing is removed."""
    g = ls.read("smallgrid3d")
    truth = ls.truth("smallgrid3d")
    off = ls.optimize(g, "cps+")
    on = ls.optimize(g, "cps+", descent=4)
    assert np.asarray(off.accepted).all()
    assert on.to_dict()["verification"]["descent"]["removed"] == [233]
    assert ls.evaluate(off, truth)["trajectory"]["ate"] < 1e-5
    assert ls.evaluate(on, truth)["trajectory"]["ate"] > 0.01


@pytest.mark.parametrize("dataset", ["manhattan", "m3500"])
def test_admission_bars_a_false_loop_closure_that_fits_by_bending(dataset):
    """manhattan / m3500 with 50 % random outliers, seed 2: at the verified dcs answer (every false
    loop closure rejected) false loop closure 7360 is violated at χ² 25, but the map, whose information
    is ~40× looser than its residuals (variance factor σ̂₀² ≈ 0.024), predicts it at χ² 7.1 — under
    the gate 7.8, so admitting it lowers F and bends the map (ATE 0.13 m). Its predicted χ² is ~290
    σ̂₀², where σ̂₀²·χ²_3(1 − 10⁻¹²) = 1.4 bars it: 0 false loop closures, the clean optimum."""
    g, labels = ls.inject(ls.read(dataset), scheme="random", outliers="50%", seed=2)
    truth = ls.truth(dataset)
    out = _outliers(labels, g)
    lc = np.asarray(g.is_loop_closure)
    bound = ls.optimize(g, "cps+")
    loose = ls.optimize(g, "cps+", admit_confidence=1.0)
    a, b = np.asarray(bound.accepted), np.asarray(loose.accepted)
    assert not (a & out).any() and not (~a & ~out & lc).any()
    assert list(np.nonzero(b & out)[0]) == [7360]
    assert ls.evaluate(bound, truth)["trajectory"]["ate"] < 1e-6
    assert ls.evaluate(loose, truth)["trajectory"]["ate"] > 0.1


def test_admission_bound_keeps_the_true_loop_closures_it_rescues():
    """intel with 30 % random outliers, seed 1: cps rejects six true loop closures with their cluster;
    the admission brings them back (without it: six true ones rejected, ATE 0.063 m). Their predicted
    χ² at the fixed point are 9–34 σ̂₀² (σ̂₀² ≈ 0.26; intel's residuals are heavier-tailed than
    manhattan's), inside the bound of χ²_3(1 − 10⁻¹²) = 59 σ̂₀²: every one is kept."""
    g, labels = ls.inject(ls.read("intel"), scheme="random", outliers="30%", seed=1)
    out = _outliers(labels, g)
    lc = np.asarray(g.is_loop_closure)
    on = np.asarray(ls.optimize(g, "cps+").accepted)
    none = np.asarray(ls.optimize(g, "cps+", admit=0.0).accepted)
    assert not (on & out).any() and not (~on & ~out & lc).any()
    assert (~none & ~out & lc).sum() == 6
