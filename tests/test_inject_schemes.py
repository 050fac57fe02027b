"""Tests of the injection schemes from other generators (issue 12, "Evaluation"): ``vertigo`` (Vertigo's
groups), ``risam`` (riSAM's χ²-gated outliers with their own covariances) and ``aliasing`` (a stretch of
trajectory matched to a rigidly shifted other stretch), in 2D and 3D; and the engine functions they use
(χ² quantile, pose composition).

Every property is checked independently of the generator: χ² with ``PoseGraph.edge_chi2`` of the injected
graph at the clean least-squares solution, consistency of an aliasing group by optimising it with the
odometry of its two stretches.
"""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from test_inject import assert_common_rules, chain_graph, failed, ok

import loopsieve as ls
from loopsieve import _core
from loopsieve._poses import between_rows, compose_rows, invert_rows, quat_from_rpy, to_matrices
from loopsieve.bench import parse_scheme, read_rows, sweep
from loopsieve.bench.experiment import SCHEMES as BENCH_SCHEMES
from loopsieve.bench.experiment import from_dict
from loopsieve.inject import SCHEMES, Labels, outlier_count

NEW = ("vertigo", "risam", "aliasing")


@pytest.fixture(scope="module")
def graphs() -> dict:
    return {n: ls.read(n) for n in ("manhattan", "csail", "ring", "sphere2500", "garage", "smallgrid3d")}


@pytest.fixture(scope="module")
def solutions(graphs) -> dict:
    """The clean least-squares solution of each graph, computed here (not by the generator)."""
    out = {}
    for name, g in graphs.items():
        r = ls.optimize(ls.clean(g)[0], "l2")
        assert r.converged
        out[name] = r.graph.poses
    return out


def incidents(labels) -> dict[int, list[dict]]:
    groups: dict[int, list[dict]] = defaultdict(list)
    for e in labels.outliers:
        groups[e["incident"]].append(e)
    return dict(groups)


def sigma_of(info: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Translation σ (m) and rotation σ (degrees) of a diagonal information matrix (3D: on the
    quaternion vector part, ≈ φ/2)."""
    d = np.diag(info)
    if dim == 2:
        return 1 / np.sqrt(d[:2]), np.degrees(1 / np.sqrt(d[2:]))
    return 1 / np.sqrt(d[:3]), np.degrees(2 / np.sqrt(d[3:]))


# ------------------------------------------------------------------------------------- engine functions
@pytest.mark.parametrize(
    ("p", "dof", "table"),
    [
        (0.99, 3, 11.3449),
        (0.99, 6, 16.8119),
        (0.95, 3, 7.8147),
        (0.95, 6, 12.5916),
        (0.999, 3, 16.2662),
        (0.999, 6, 22.4577),
        (0.9, 1, 2.7055),
        (0.5, 2, 1.3863),  # 2 ln 2
        (0.01, 3, 0.1148),
    ],
)
def test_chi2_quantile_matches_the_tables(p, dof, table):
    q = _core.chi2_quantile(p, dof)
    assert abs(q - table) < 1e-4
    assert abs(_core.chi2_cdf(q, dof) - p) < 1e-12


def test_chi2_quantile_refuses_what_is_not_a_probability():
    for p, dof in ((0.0, 3), (1.0, 3), (1.5, 3), (0.5, 0)):
        with pytest.raises(ls.ParameterError, match="0 < p < 1"):
            _core.chi2_quantile(p, dof)


def test_compose_rows_is_the_matrix_product_2d_and_3d():
    rng = np.random.default_rng(0)
    a2 = np.column_stack([rng.normal(size=(20, 2)) * 5, rng.uniform(-np.pi, np.pi, 20)])
    b2 = np.column_stack([rng.normal(size=(20, 2)) * 5, rng.uniform(-np.pi, np.pi, 20)])
    q = np.array([quat_from_rpy(*r) for r in rng.uniform(-3, 3, (40, 3))])
    a3 = np.column_stack([rng.normal(size=(20, 3)) * 5, q[:20]])
    b3 = np.column_stack([rng.normal(size=(20, 3)) * 5, q[20:]])
    for a, b in ((a2, b2), (a3, b3)):
        c = compose_rows(a, b)
        np.testing.assert_allclose(to_matrices(c), to_matrices(a) @ to_matrices(b), atol=1e-12)
        np.testing.assert_allclose(
            to_matrices(between_rows(a, b)), np.linalg.inv(to_matrices(a)) @ to_matrices(b), atol=1e-12
        )
        one = compose_rows(a[0], b)  # a single row is used for every row of the other side
        np.testing.assert_allclose(to_matrices(one), to_matrices(a[:1]) @ to_matrices(b), atol=1e-12)
        eye = np.eye(3 if a.shape[1] == 3 else 4)
        np.testing.assert_allclose(
            to_matrices(compose_rows(a, invert_rows(a))), np.repeat(eye[None], 20, 0), atol=1e-12
        )
    with pytest.raises(ls.GraphError, match="compose"):
        compose_rows(a2[:3], b2[:2])


# ------------------------------------------------------------------------------------- every new scheme
def test_the_new_schemes_are_registered_for_inject_cli_and_bench(run):
    assert set(NEW) <= set(SCHEMES) and set(NEW) <= set(BENCH_SCHEMES)
    text = " ".join(ok(run("inject", "--help")).output.split())
    for s in NEW:
        assert s in text


@pytest.mark.parametrize("scheme", NEW)
@pytest.mark.parametrize("name", ["manhattan", "csail", "sphere2500", "garage"])
def test_counts_labels_and_common_rules(graphs, scheme, name):
    g = graphs[name]
    bad, labels = ls.inject(g, scheme, "20%", seed=2)
    n_in = ls.clean(g)[0].num_loop_closures
    assert labels.n_in == n_in and labels.n_out == labels.n_requested == outlier_count(n_in, 20)
    labels.check(bad, exact=True)
    assert_common_rules(bad, labels)
    assert labels.scheme == scheme and labels.format == "loopsieve-labels/1"
    assert set(labels.outliers[0]) == {"from", "to", "index", "incident"}
    d = labels.to_dict()
    assert json.loads(labels.to_json())["params"] == d["params"]
    if scheme == "risam":
        assert d["params"]["quantile"] == 0.99 and d["params"]["cov_sigma_xy_max"] == 0.5
        assert d["params"]["chi2_dof"] == (3 if g.dim == 2 else 6) and d["information"] is None
    if scheme == "aliasing":
        assert d["params"]["stretch_min"] == 5 and d["params"]["stretch_max"] == 30
        assert d["params"]["information"] == "inlier" and d["information"] is None
    if scheme == "vertigo":
        assert d["params"]["sigma_xy"] == 0.3 and d["params"]["information"] == "inlier"


@pytest.mark.parametrize("scheme", NEW)
def test_same_seed_same_files_2d_and_3d(graphs, scheme, tmp_path):
    for name in ("csail", "smallgrid3d"):
        texts = []
        for k, seed in enumerate((4, 4, 5)):
            bad, labels = ls.inject(graphs[name], scheme, "30%", seed=seed, random_direction=True)
            d = tmp_path / f"{scheme}-{name}-{k}"
            d.mkdir()
            path, lpath = ls.write_injected(bad, labels, d / "x.g2o")
            texts.append((path.read_bytes(), lpath.read_text().replace(str(d), "DIR")))
        assert texts[0] == texts[1]
        assert texts[0][0] != texts[2][0]


# ------------------------------------------------------------------------------------- (a) vertigo
@pytest.mark.parametrize("name", ["csail", "sphere2500"])
def test_vertigo_groups_share_one_transform_and_an_inliers_information(graphs, name):
    g = graphs[name]
    inlier_infos = ls.clean(g)[0].information[ls.clean(g)[0].is_loop_closure]
    bad, labels = ls.inject(g, "vertigo", count=45, group_size=8, seed=3)
    groups = incidents(labels)
    assert sorted(len(v) for v in groups.values()) == [5, 8, 8, 8, 8, 8]
    group_infos = []
    for edges in groups.values():
        k = [e["index"] for e in edges]
        f, t = bad.edge_from[k], bad.edge_to[k]
        np.testing.assert_array_equal(np.diff(f), 1)
        np.testing.assert_array_equal(np.diff(t), 1)
        np.testing.assert_array_equal(bad.measurements[k], np.repeat(bad.measurements[k[:1]], len(k), 0))
        info = bad.information[k]
        np.testing.assert_array_equal(info, np.repeat(info[:1], len(k), 0))  # one per group
        # exactly the information of one inlier loop closure of the input
        assert (np.abs(inlier_infos - info[0]).reshape(len(inlier_infos), -1).max(axis=1) == 0).any()
        group_infos.append(info[0])
    # the inliers' information differs from one loop closure to the next: so do the groups'
    assert len({m.tobytes() for m in group_infos}) > 1
    # Vertigo's spread: 0.3 m per translation axis (not our 3 m)
    z = bad.measurements[labels.outlier_indices]
    assert np.abs(z[:, :2]).max() < 0.3 * 5


def test_vertigo_is_group_with_vertigos_spread_and_the_inliers_information(graphs):
    """The difference from ``group``, stated exactly: the same placement and draw order, with σ_xy 0.3 m
    and each group's information drawn from the inliers; with ``group``'s defaults it *is* ``group``."""
    g = graphs["csail"]
    grp, _ = ls.inject(g, "group", count=30, seed=9)
    same, lab = ls.inject(g, "vertigo", count=30, seed=9, sigma_xy=3.0, information="mean")
    assert same.sha256() == grp.sha256() and lab.scheme == "vertigo"
    # with the first loop closure's information (Vertigo's own choice; no draw per group): the same
    # pairs as group, and the measurements a tenth of group's (0.3 m instead of 3 m, the same normals)
    first, fl = ls.inject(g, "vertigo", count=30, seed=9, information="first")
    grp_first, _ = ls.inject(g, "group", count=30, seed=9, information="first")
    k = fl.outlier_indices
    np.testing.assert_array_equal(first.edge_from, grp_first.edge_from)
    np.testing.assert_array_equal(first.edge_to, grp_first.edge_to)
    np.testing.assert_allclose(first.measurements[k, :2], 0.1 * grp_first.measurements[k, :2], rtol=1e-12)
    np.testing.assert_array_equal(first.measurements[k, 2], grp_first.measurements[k, 2])
    lc = ls.clean(g)[0]
    first_info = lc.information[lc.is_loop_closure][0]
    np.testing.assert_array_equal(first.information[k], np.repeat(first_info[None], 30, 0))


# ------------------------------------------------------------------------------------- (b) risam
@pytest.mark.parametrize(
    ("name", "kwargs"),
    [
        ("manhattan", {}),
        ("manhattan", {"quantile": 0.999999, "random_direction": True}),
        ("csail", {"sigma_xy": 3.0, "sigma_theta_deg": 10.0}),
        ("sphere2500", {}),
        ("garage", {"quantile": 0.9999, "random_direction": True}),
    ],
)
def test_risam_outliers_are_chi2_inconsistent_with_the_clean_solution(graphs, solutions, name, kwargs):
    g = graphs[name]
    bad, labels = ls.inject(g, "risam", "30%", seed=7, **kwargs)
    q = kwargs.get("quantile", 0.99)
    dof = 3 if g.dim == 2 else 6
    threshold = _core.chi2_quantile(q, dof)
    assert labels.params["chi2_threshold"] == threshold and labels.params["quantile"] == q
    k = labels.outlier_indices
    # independent of the generator: the injected graph's own χ² per edge at the clean solution
    chi2 = bad.with_poses(solutions[name]).edge_chi2()[k]
    assert (chi2 >= threshold).all(), chi2.min()
    # each its own diagonal covariance, σ inside the documented ranges
    info = bad.information[k]
    off = info - np.einsum("kii->ki", info)[:, :, None] * np.eye(info.shape[1])
    assert np.abs(off).max() == 0
    s_t, s_r = zip(*(sigma_of(m, g.dim) for m in info))
    s_t, s_r = np.array(s_t), np.array(s_r)
    assert s_t.min() >= 0.05 - 1e-12 and s_t.max() <= 0.5 + 1e-12
    assert s_r.min() >= 1.0 - 1e-9 and s_r.max() <= 10.0 + 1e-9
    assert len({m.tobytes() for m in info}) == len(k)
    if "sigma_xy" not in kwargs:  # riSAM's measurement: the identity, "the same place"
        ident = np.zeros(bad.measurements.shape[1])
        if g.dim == 3:
            ident[6] = 1.0
        np.testing.assert_allclose(bad.measurements[k], np.repeat(ident[None], len(k), 0), atol=1e-15)


def test_risam_gate_draws_again_and_fails_cleanly_when_nothing_is_inconsistent():
    # a robot standing still: every pair of poses is the same place, so an identity loop closure is
    # consistent with the clean solution and no outlier can be placed
    g = chain_graph(30)
    still = ls.PoseGraph.from_arrays(
        np.zeros((30, 3)), g.edge_from, g.edge_to, np.zeros_like(g.measurements), g.information
    )
    with pytest.raises(ls.ParameterError, match="χ²-inconsistent") as e:
        ls.inject(still, "risam", count=3, seed=1, information=None)
    assert "\n" not in str(e.value) and "lower quantile" in str(e.value)
    # with a measurement spread some draws are inconsistent: the gate keeps only those
    bad, labels = ls.inject(still, "risam", count=3, seed=1, sigma_xy=1.0)
    chi2 = bad.edge_chi2()[labels.outlier_indices]
    assert (chi2 >= labels.params["chi2_threshold"]).all()


# ------------------------------------------------------------------------------------- (c) aliasing
def _stretches(bad, edges):
    k = [e["index"] for e in edges]
    f, t = bad.edge_from[k], bad.edge_to[k]
    a, b = (f, t) if f[0] < t[0] else (t, f)  # a reversed incident is written B → A
    return k, a, b


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [("manhattan", {}), ("csail", {"random_direction": True}), ("sphere2500", {}), ("garage", {})],
)
def test_aliasing_groups_are_self_consistent_and_inconsistent_with_the_truth(graphs, solutions, name, kwargs):
    g = graphs[name]
    clean = ls.clean(g)[0]
    x = solutions[name]
    bad, labels = ls.inject(g, "aliasing", count=60, seed=11, **kwargs)
    threshold = _core.chi2_quantile(0.99, 3 if g.dim == 2 else 6)
    chi2_truth = bad.with_poses(x).edge_chi2()
    odo = clean.is_odometry
    cf, ct = np.searchsorted(clean.ids, clean.edge_from), np.searchsorted(clean.ids, clean.edge_to)
    for edges in incidents(labels).values():
        k, a, b = _stretches(bad, edges)
        a, b = np.searchsorted(clean.ids, a), np.searchsorted(clean.ids, b)  # ids → positions
        size = len(k)
        assert 5 <= size <= 30
        np.testing.assert_array_equal(np.diff(a), 1)
        np.testing.assert_array_equal(np.diff(b), 1)
        assert b[0] - a[-1] >= 1  # two disjoint stretches
        # inconsistent with the truth: every edge of the group beyond the χ² gate
        assert (chi2_truth[k] >= threshold).all()
        # consistent with itself and the odometry: the group with the odometry inside both stretches,
        # optimised, leaves only the odometry's own residual (stretch B moves rigidly onto A)
        pos = np.concatenate([a, b])
        in_a = np.isin(cf, a) & np.isin(ct, a)
        in_b = np.isin(cf, b) & np.isin(ct, b)
        inside = odo & (in_a | in_b)  # not an odometry edge from A to B, should they touch
        assert inside.sum() == 2 * (size - 1)
        sub_f = np.concatenate([cf[inside], np.searchsorted(clean.ids, bad.edge_from[k])])
        sub_t = np.concatenate([ct[inside], np.searchsorted(clean.ids, bad.edge_to[k])])
        z = np.concatenate([clean.measurements[inside], bad.measurements[k]])
        info = np.concatenate([clean.information[inside], bad.information[k]])
        sub = ls.PoseGraph.from_arrays(x[pos], sub_f, sub_t, z, info, ids=pos, fixed=[a[0]])
        n_odo = int(inside.sum())
        odo_chi2 = sub.edge_chi2()[:n_odo].sum()
        assert sub.edge_chi2()[n_odo:].min() >= threshold  # at the truth: far off
        # the hypothesis "stretch B is stretch A rigidly shifted": the world motion T that the group's
        # first edge asks of B, applied to all of B, satisfies every other edge of the group exactly
        f0, t0 = sub_f[n_odo], sub_t[n_odo]
        z0 = bad.measurements[k[0]]
        if f0 in a:  # A → B: x'_t = x_f ∘ z, T = x_f ∘ z ∘ x_t⁻¹
            tw = compose_rows(compose_rows(x[f0], z0), invert_rows(x[t0][None]))
        else:  # B → A: x'_f = x_t ∘ z⁻¹, T = x_t ∘ z⁻¹ ∘ x_f⁻¹
            tw = compose_rows(compose_rows(x[t0], invert_rows(z0[None])), invert_rows(x[f0][None]))
        shifted = x[pos].copy()
        shifted[size:] = compose_rows(tw, x[b])
        at_hypothesis = sub.with_poses(shifted).edge_chi2()
        assert at_hypothesis[n_odo:].max() < 1e-12 * threshold
        np.testing.assert_allclose(at_hypothesis[:n_odo], sub.edge_chi2()[:n_odo], rtol=1e-9, atol=1e-12)
        # optimised, the group with the odometry of both stretches leaves at most the odometry's own
        # residual at the truth (tiny next to the gate), however the two share it
        r = ls.optimize(sub, "l2")
        assert r.converged
        assert r.cost <= odo_chi2 * (1 + 1e-6) + 1e-9
        assert r.cost < 1e-2 * threshold * size


def test_aliasing_sizes_cover_5_to_30_and_the_count_is_exact(graphs):
    g = graphs["manhattan"]
    sizes = []
    for count in (5, 7, 31, 34, 59, 120, 2000):
        _, labels = ls.inject(g, "aliasing", count=count, seed=count)
        s = [len(v) for v in incidents(labels).values()]
        assert sum(s) == labels.n_out == count
        assert min(s) >= 5 and max(s) <= 30, s
        sizes += s
    assert min(sizes) == 5 and max(sizes) == 30
    # fewer outliers than the shortest stretch: one incident of that many
    _, labels = ls.inject(g, "aliasing", count=3, seed=1)
    assert [len(v) for v in incidents(labels).values()] == [3]
    _, labels = ls.inject(g, "aliasing", count=40, seed=1, stretch_min=20, stretch_max=20)
    assert [len(v) for v in incidents(labels).values()] == [20, 20]


# ------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("scheme", "kwargs", "words"),
    [
        ("risam", {"quantile": 1.0}, "quantile must be a probability in (0, 1)"),
        ("aliasing", {"quantile": -0.5}, "quantile must be a probability"),
        ("risam", {"cov_sigma_xy_min": 0.0}, "cov_sigma_xy_min must be a finite standard deviation > 0"),
        ("risam", {"cov_sigma_theta_deg_min": 5, "cov_sigma_theta_deg_max": 2}, "exceeds"),
        ("risam", {"information": "mean"}, "its own covariance"),
        ("aliasing", {"stretch_min": 0}, "stretch_min must be an integer >= 1"),
        ("aliasing", {"stretch_min": 9, "stretch_max": 3}, "stretch_min 9 exceeds stretch_max 3"),
        ("random", {"quantile": 0.9}, "quantile is an option of the schemes risam and aliasing"),
        ("vertigo", {"stretch_max": 10}, "stretch_max is an option of the scheme aliasing"),
        ("group", {"cov_sigma_xy_max": 1.0}, "not of 'group'"),
        ("nope", {}, "aliasing"),  # the unknown-scheme message lists the new schemes
        ("vertigo", {"information": "best"}, "'inlier'"),
    ],
)
def test_bad_scheme_options_are_one_line_errors(graphs, scheme, kwargs, words):
    with pytest.raises(ls.ParameterError) as e:
        ls.inject(graphs["ring"], scheme, count=5, seed=1, **kwargs)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_aliasing_needs_room_for_two_stretches():
    with pytest.raises(ls.ParameterError, match="two disjoint stretches of 30 poses need 61 poses"):
        ls.inject(chain_graph(50, extra=[(0, 10)]), "aliasing", count=40, seed=1)
    _, labels = ls.inject(chain_graph(50, extra=[(0, 10)]), "aliasing", count=40, seed=1, stretch_max=10)
    assert labels.n_out == 40


# ------------------------------------------------------------------------------------- CLI and bench
def test_cli_inject_new_schemes_and_their_options(run, tmp_path):
    ok(run("inject", "csail", "-o", "v.g2o", "--scheme", "vertigo", "--count", "16", "--seed", "1"))
    ok(run("inject", "csail", "-o", "r.g2o", "--scheme", "risam", "--outliers", "20%", "--seed", "2",
           "--quantile", "0.999", "--cov-sigma-xy-min", "0.1", "--cov-sigma-xy-max", "0.2"))  # fmt: skip
    ok(run("inject", "sphere2500", "-o", "a.g2o", "--scheme", "aliasing", "--count", "50", "--seed", "3",
           "--stretch-min", "10", "--stretch-max", "20", "--random-direction"))  # fmt: skip
    v = Labels.read(tmp_path / "v.labels.json")
    r = Labels.read(tmp_path / "r.labels.json")
    a = Labels.read(tmp_path / "a.labels.json")
    assert v.scheme == "vertigo" and v.params["information"] == "inlier" and v.params["sigma_xy"] == 0.3
    assert r.params["quantile"] == 0.999 and r.params["cov_sigma_xy_max"] == 0.2
    assert a.params["stretch_min"] == 10 and a.n_out == 50
    for stem, lab in (("v", v), ("r", r), ("a", a)):
        lab.check(ls.read(tmp_path / f"{stem}.g2o"), exact=True)
    api, _ = ls.inject(ls.read("csail"), "vertigo", count=16, seed=1)
    assert api.sha256() == ls.read(tmp_path / "v.g2o").sha256()
    failed(run("inject", "csail", "-o", "x.g2o", "--scheme", "risam", "--quantile", "1.5"), "quantile")
    failed(run("inject", "csail", "-o", "x.g2o", "--stretch-max", "9"), "stretch_max", "aliasing")
    failed(run("inject", "csail", "-o", "x.g2o", "--scheme", "risam", "--information", "mean"), "covariance")
    assert not (tmp_path / "x.g2o").exists() and not (tmp_path / "x.labels.json").exists()


def test_bench_sweeps_the_new_schemes(tmp_path):
    assert parse_scheme("risam(quantile=0.999)").kwargs == {"quantile": 0.999}
    assert parse_scheme("aliasing(stretch_min=8, stretch_max=12)").kwargs == {
        "stretch_max": 12,
        "stretch_min": 8,
    }
    with pytest.raises(ls.ParameterError, match="not of 'mixed'"):
        parse_scheme("mixed(stretch_min=8)")
    exp = from_dict(
        {
            "name": "others",
            "datasets": ["csail"],
            "schemes": ["vertigo", "risam", "aliasing(stretch_max=12)"],
            "percents": [20],
            "seeds": [1],
            "methods": ["dcs"],
        }
    )
    db = tmp_path / "r.sqlite"
    assert sweep(exp, db, cache=tmp_path / "cache") == {"cases": 3, "skipped": 0, "ran": 3, "failed": 0}
    rows = read_rows(db)
    assert sorted(r["scheme"] for r in rows) == ["aliasing", "risam", "vertigo"]
    assert all(r["n_outliers"] == outlier_count(127, 20) and r["precision"] is not None for r in rows)
