"""Tests of cleaning and outlier injection (loopsieve.clean / loopsieve.inject / Labels) and of the
``clean`` and ``inject`` commands.

The statistics follow ../shared/docs/protocol.md: outlier counts round(n_in·x/(100−x)), the incident sizes
of the supplement's Algorithm 1, local outliers within 20 poses, the common rules (no pose 0, no adjacent or
repeated pair), the measurement spread in 2D and 3D, and determinism of the seeded generator.
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
from collections import Counter

import numpy as np
import pytest

import loopsieve as ls
from loopsieve.inject import SCHEMES, Labels, LabelsError, labels_path_for, outlier_count, parse_outliers

CLEAN_LC = {"csail": 127, "manhattan": 1954, "intel": 256}
PERCENTS = (10, 20, 30, 40, 50)


@pytest.fixture(scope="module")
def graphs() -> dict:
    return {name: ls.read(name) for name in ("csail", "manhattan", "intel", "ring", "smallgrid3d", "garage")}


def chain_graph(n: int, extra=()) -> ls.PoseGraph:
    """A 2D straight chain of n poses with odometry and the given extra (from, to) loop closures."""
    poses = np.zeros((n, 3))
    poses[:, 0] = np.arange(n)
    pairs = [(k, k + 1) for k in range(n - 1)] + list(extra)
    f = np.array([p[0] for p in pairs])
    t = np.array([p[1] for p in pairs])
    z = np.zeros((len(pairs), 3))
    z[:, 0] = (t - f).astype(float)
    info = np.tile(np.diag([10.0, 10.0, 100.0]), (len(pairs), 1, 1))
    return ls.PoseGraph.from_arrays(poses, f, t, z, info)


def outlier_pairs(graph: ls.PoseGraph, labels: Labels) -> np.ndarray:
    k = labels.outlier_indices
    return np.stack([graph.edge_from[k], graph.edge_to[k]], axis=1)


def assert_common_rules(graph: ls.PoseGraph, labels: Labels, *, ordered: bool = True) -> None:
    """No pose 0, j − i ≥ 2, no unordered pair twice in the whole graph, outliers appended at the end."""
    ids = graph.ids
    pairs = outlier_pairs(graph, labels)
    assert not np.isin(pairs, ids[0]).any(), "pose 0 used"
    lo, hi = pairs.min(axis=1), pairs.max(axis=1)
    assert (hi - lo >= 2).all(), "adjacent pair"
    if ordered:
        assert (pairs[:, 0] < pairs[:, 1]).all()
    keys = {(min(a, b), max(a, b)) for a, b in zip(graph.edge_from.tolist(), graph.edge_to.tolist())}
    assert len(keys) == graph.num_edges, "a pose pair appears twice"
    n_out = labels.n_out
    assert list(labels.outlier_indices) == list(range(graph.num_edges - n_out, graph.num_edges))
    assert graph.is_loop_closure[labels.outlier_indices].all()


# ---------------------------------------------------------------------------------------------- clean
def test_clean_removes_the_documented_duplicates(graphs):
    for name, n_lc in CLEAN_LC.items():
        g = graphs[name]
        c, removed = ls.clean(g)
        assert c.num_loop_closures == n_lc
        assert removed == g.num_loop_closures - n_lc
        assert c.num_edges == g.num_edges - removed
        np.testing.assert_array_equal(c.poses, g.poses)
        again, zero = ls.clean(c)
        assert zero == 0 and again.sha256() == c.sha256()


def test_clean_keeps_the_first_occurrence_and_order(graphs):
    g = graphs["csail"]
    f, t, z = g.edge_from, g.edge_to, g.measurements
    dup = [k for k in range(g.num_edges) if (f[k], t[k]) == (323, 855)]
    assert len(dup) == 2
    c, removed = ls.clean(g)
    assert removed == 1
    keep = np.ones(g.num_edges, dtype=bool)
    keep[dup[1]] = False
    np.testing.assert_array_equal(c.edge_from, f[keep])
    np.testing.assert_array_equal(c.edge_to, t[keep])
    np.testing.assert_array_equal(c.measurements, z[keep])


def test_clean_treats_reversed_pairs_as_the_same_pair_unless_directed():
    g = chain_graph(8, [(2, 6), (6, 2), (2, 6), (1, 5)])
    c, removed = ls.clean(g)
    assert removed == 2
    assert list(zip(c.edge_from[-2:], c.edge_to[-2:])) == [(2, 6), (1, 5)]
    d, removed_directed = ls.clean(g, directed=True)
    assert removed_directed == 1
    assert d.num_edges == g.num_edges - 1


# ---------------------------------------------------------------------------------------------- counts
def test_parse_outliers_and_count_formula():
    assert parse_outliers("30%") == 30 and parse_outliers("30") == 30 and parse_outliers(30) == 30
    assert parse_outliers(0.3) == pytest.approx(30) and parse_outliers("0.25") == pytest.approx(25)
    assert outlier_count(127, 10) == 14 and outlier_count(127, 50) == 127
    assert outlier_count(3, 20) == 1  # 0.75 → 1
    assert outlier_count(1, 20) == 0  # 0.25 → 0
    assert outlier_count(2, 20) == 1  # 0.5 rounds half up
    for bad in ("0%", "100%", "-5", "150", 0, 100, "abc", "", "nan%"):
        with pytest.raises(ls.ParameterError):
            parse_outliers(bad)


@pytest.mark.parametrize("name", sorted(CLEAN_LC))
@pytest.mark.parametrize("scheme", ["random", "local", "group", "mixed"])
def test_counts_match_the_protocol(graphs, name, scheme):
    n_in = CLEAN_LC[name]
    for x in PERCENTS:
        bad, labels = ls.inject(graphs[name], scheme, f"{x}%", seed=x, exact_count=True)
        # halves round up: manhattan at 20 % is 1954·20/80 = 488.5 → 489 (Python's round() would give 488)
        expected = math.floor(n_in * x / (100 - x) + 0.5)
        assert labels.n_in == n_in and len(labels.inliers) == n_in
        assert labels.n_out == expected == len(labels.outliers), (name, scheme, x)
        assert bad.num_loop_closures == n_in + expected
        assert labels.n_out / (labels.n_in + labels.n_out) == pytest.approx(x / 100, abs=0.005)


def test_mixed_overshoots_by_less_than_max_range_by_default(graphs):
    g = graphs["intel"]
    over = []
    for seed in range(1, 21):
        _, labels = ls.inject(g, "mixed", "30%", seed=seed)
        assert labels.n_requested == round(256 * 30 / 70)
        over.append(labels.n_out - labels.n_requested)
    assert min(over) >= 0 and max(over) <= 8 - 1
    assert max(over) > 0  # the authors' overshoot happens


def test_exact_count_is_a_prefix_of_the_overshooting_run(graphs):
    g = graphs["intel"]
    _a, la = ls.inject(g, "mixed", count=50, seed=3)
    _b, lb = ls.inject(g, "mixed", count=50, seed=3, exact_count=True)
    assert lb.n_out == 50 <= la.n_out
    assert [(e["from"], e["to"]) for e in lb.outliers] == [(e["from"], e["to"]) for e in la.outliers[:50]]


def test_count_overrides_percentage_and_zero_is_allowed(graphs):
    g = graphs["ring"]
    _bad, labels = ls.inject(g, "random", "50%", count=7, seed=1)
    assert labels.n_out == 7 and labels.params["count"] == 7 and labels.params["outliers_percent"] is None
    same, labels0 = ls.inject(g, "random", count=0, seed=1)
    assert labels0.n_out == 0 and same.num_edges == g.num_edges


# ---------------------------------------------------------------------------------------------- schemes
def mixed_size_distribution(max_range: int) -> dict[int, float]:
    """P(incident size = s) under Algorithm 1: a ~ U{1..R}; a = 1 → size 1; else size b ~ U{2..a}."""
    p = {1: 1.0 / max_range}
    for s in range(2, max_range + 1):
        p[s] = sum(1.0 / max_range / (a - 1) for a in range(s, max_range + 1))
    return p


@pytest.mark.parametrize("max_range", [8, 4])
def test_mixed_incident_sizes_follow_algorithm_1(graphs, max_range):
    _, labels = ls.inject(graphs["manhattan"], "mixed", count=6000, max_range=max_range, seed=11)
    sizes = Counter(Counter(e["incident"] for e in labels.outliers).values())
    n = sum(sizes.values())
    assert n > 1000
    expected = mixed_size_distribution(max_range)
    assert sum(expected.values()) == pytest.approx(1.0)
    assert set(sizes) <= set(expected)
    chi2 = 0.0
    for s, p in expected.items():
        freq = sizes.get(s, 0) / n
        assert abs(freq - p) < 4 * math.sqrt(p * (1 - p) / n) + 0.005, (s, freq, p)
        chi2 += (sizes.get(s, 0) - n * p) ** 2 / (n * p)
    assert chi2 < 25  # 99.9 % quantile of χ² with 7 degrees of freedom is 24.3


def test_mixed_incidents_are_local_aliasing(graphs):
    """Edges of one incident: first endpoints within max_range of each other, offsets within 2."""
    g = graphs["manhattan"]
    _bad, labels = ls.inject(g, "mixed", count=2000, seed=5)
    by_incident: dict[int, list] = {}
    for e in labels.outliers:
        by_incident.setdefault(e["incident"], []).append((e["from"], e["to"]))
    n = g.num_poses
    checked = 0
    for edges in by_incident.values():
        if len(edges) < 2 or any(i <= 1 or j >= n - 2 or j - i <= 3 for i, j in edges):
            continue  # clipped at the borders (x' and y' are clipped independently) or bumped
        i = np.array([e[0] for e in edges])
        off = np.array([e[1] - e[0] for e in edges])
        assert np.ptp(i) <= 8 and np.ptp(off) <= 2
        checked += 1
    assert checked > 100


def test_mixed_shared_measurement(graphs):
    g = graphs["intel"]
    bad, labels = ls.inject(g, "mixed", count=100, seed=2, shared_measurement=True)
    z = bad.measurements
    groups: dict[int, list[int]] = {}
    for e in labels.outliers:
        groups.setdefault(e["incident"], []).append(e["index"])
    multi = [k for k in groups.values() if len(k) > 1]
    assert multi
    for ks in multi:
        np.testing.assert_array_equal(z[ks], np.repeat(z[ks[:1]], len(ks), axis=0))
    bad2, per_edge = ls.inject(g, "mixed", count=100, seed=2)
    zz = bad2.measurements
    groups2: dict[int, list[int]] = {}
    for e in per_edge.outliers:
        groups2.setdefault(e["incident"], []).append(e["index"])
    ks2 = next(k for k in groups2.values() if len(k) > 1)
    assert len({tuple(zz[k]) for k in ks2}) == len(ks2)  # the authors' code: one measurement per edge


@pytest.mark.parametrize("window", [20, 5])
def test_local_outliers_lie_within_the_window(graphs, window):
    for name in ("csail", "intel"):
        for seed in range(1, 6):
            bad, labels = ls.inject(graphs[name], "local", "40%", seed=seed, local_window=window)
            pairs = outlier_pairs(bad, labels)
            gap = pairs[:, 1] - pairs[:, 0]
            assert gap.min() >= 2 and gap.max() <= window
            assert_common_rules(bad, labels)
    assert set(gap.tolist()) == set(range(2, window + 1))


def test_group_outliers_are_consecutive_and_share_one_measurement(graphs):
    g = graphs["intel"]
    bad, labels = ls.inject(g, "group", count=30, group_size=8, seed=4)
    z = bad.measurements
    groups: dict[int, list[dict]] = {}
    for e in labels.outliers:
        groups.setdefault(e["incident"], []).append(e)
    assert sorted(len(v) for v in groups.values()) == [6, 8, 8, 8]
    for edges in groups.values():
        f = np.array([e["from"] for e in edges])
        t = np.array([e["to"] for e in edges])
        np.testing.assert_array_equal(np.diff(f), 1)
        np.testing.assert_array_equal(np.diff(t), 1)
        ks = [e["index"] for e in edges]
        np.testing.assert_array_equal(z[ks], np.repeat(z[ks[:1]], len(ks), axis=0))


@pytest.mark.parametrize("scheme", ["random", "local", "group", "mixed", "vertigo", "risam", "aliasing"])
def test_no_forbidden_pair_over_many_seeds(graphs, scheme):
    for name in ("csail", "ring", "smallgrid3d"):
        for seed in range(1, 16):
            bad, labels = ls.inject(graphs[name], scheme, "50%", seed=seed, group_size=4)
            assert_common_rules(bad, labels)


def test_no_forbidden_pair_with_random_direction(graphs):
    flipped = 0
    for seed in range(1, 11):
        bad, labels = ls.inject(graphs["csail"], "mixed", "50%", seed=seed, random_direction=True)
        assert_common_rules(bad, labels, ordered=False)
        pairs = outlier_pairs(bad, labels)
        flipped += int((pairs[:, 0] > pairs[:, 1]).sum())
    assert flipped > 0


def test_random_direction_inverts_the_measurement():
    """A reversed outlier is the same constraint read from its other end (2D and 3D)."""
    from loopsieve._poses import invert
    from loopsieve.metrics import split_poses

    z2 = np.array([1.0, 2.0, 0.7])
    back = invert(invert(z2))
    np.testing.assert_allclose(back, z2, atol=1e-12)
    q = np.array([0.1, -0.2, 0.3, 0.9])
    z3 = np.concatenate([[1.0, -2.0, 0.5], q / np.linalg.norm(q)])
    r, t = split_poses(z3[None])
    ri, ti = split_poses(invert(z3)[None])
    np.testing.assert_allclose(ri[0] @ r[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(ri[0] @ t[0] + ti[0], 0, atol=1e-12)


def test_capacity_limits_and_errors():
    g = chain_graph(8, [(2, 6)])
    free = (8 - 2) * (8 - 3) // 2 - 1  # pairs 1 ≤ i, i + 2 ≤ j ≤ 7, minus the existing loop closure
    bad, labels = ls.inject(g, "random", count=free, seed=1)
    assert_common_rules(bad, labels)
    with pytest.raises(ls.ParameterError, match=f"only {free} free pose pairs"):
        ls.inject(g, "random", count=free + 1, seed=1)
    with pytest.raises(ls.ParameterError, match="free pose pairs within 3 poses"):
        ls.inject(g, "local", count=20, local_window=3, seed=1)
    with pytest.raises(ls.ParameterError, match="unknown scheme"):
        ls.inject(g, "bogus", count=1, seed=1)
    for kw in ({"group_size": 0}, {"max_range": 0}, {"local_window": 1}, {"sigma_xy": -1.0}, {"seed": -3}):
        with pytest.raises(ls.ParameterError):
            ls.inject(g, "mixed", count=1, **kw)
    with pytest.raises(ls.ParameterError, match=r"\(0, 100\)"):
        ls.inject(g, "random", "100%", seed=1)


def test_graph_without_loop_closures():
    g = chain_graph(30)
    with pytest.raises(ls.ParameterError, match="no loop closures"):
        ls.inject(g, "random", "30%", seed=1)
    with pytest.raises(ls.ParameterError, match="no loop closures"):
        ls.inject(g, "random", count=5, seed=1)  # information="mean" needs loop closures
    with pytest.raises(ls.ParameterError, match="no loop closures"):
        ls.inject(g, "random", count=5, seed=1, information="first")
    info = np.diag([1.0, 2.0, 3.0])
    bad, labels = ls.inject(g, "random", count=5, seed=1, information=info)
    np.testing.assert_array_equal(bad.information[labels.outlier_indices], np.repeat(info[None], 5, axis=0))
    assert labels.n_in == 0


def test_information_options(graphs):
    g, _ = ls.clean(graphs["intel"])
    lc = g.information[g.is_loop_closure]
    bad, labels = ls.inject(g, "random", count=10, seed=1)
    np.testing.assert_allclose(bad.information[labels.outlier_indices], np.repeat(lc.mean(0)[None], 10, 0))
    bad, labels = ls.inject(g, "random", count=10, seed=1, information="first")
    np.testing.assert_array_equal(bad.information[labels.outlier_indices], np.repeat(lc[:1], 10, 0))
    bad, labels = ls.inject(g, "random", count=3, seed=1, information=[5, 1, 0, 6, 0, 7])  # upper triangle
    np.testing.assert_array_equal(
        bad.information[labels.outlier_indices[0]], [[5, 1, 0], [1, 6, 0], [0, 0, 7]]
    )
    assert labels.params["information"] == [[5, 1, 0], [1, 6, 0], [0, 0, 7]]
    for bad_info in ("median", np.diag([1.0, -1.0, 1.0]), np.eye(6), [[1, 2, 0], [0, 1, 0], [0, 0, 1]]):
        with pytest.raises(ls.ParameterError):
            ls.inject(g, "random", count=3, seed=1, information=bad_info)


# ---------------------------------------------------------------------------------------------- measurements
def test_2d_measurement_spread(graphs):
    bad, labels = ls.inject(graphs["manhattan"], "random", count=4000, seed=8)
    z = bad.measurements[labels.outlier_indices]
    assert np.std(z[:, 0]) == pytest.approx(3.0, rel=0.05) and np.std(z[:, 1]) == pytest.approx(3.0, rel=0.05)
    assert np.degrees(np.std(z[:, 2])) == pytest.approx(10.0, rel=0.05)
    assert abs(np.mean(z[:, 0])) < 0.2
    bad, labels = ls.inject(
        graphs["manhattan"], "random", count=1000, seed=8, sigma_xy=0.3, sigma_theta_deg=1.0
    )
    z = bad.measurements[labels.outlier_indices]
    assert np.std(z[:, :2]) == pytest.approx(0.3, rel=0.1)
    assert np.degrees(np.std(z[:, 2])) == pytest.approx(1.0, rel=0.1)


def reference_rotation_angles(n: int, sigma_deg: float) -> np.ndarray:
    """Angles of Rz(yaw)·Ry(pitch)·Rx(roll) with roll, pitch, yaw ~ N(0, σ²), built from matrices."""
    rng = np.random.default_rng(12345)
    r, p, y = np.radians(sigma_deg) * rng.normal(size=(3, n))

    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        m = np.zeros((n, 3, 3))
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        k = 3 - i - j
        m[:, k, k] = 1
        m[:, i, i], m[:, j, j] = c, c
        m[:, i, j], m[:, j, i] = -s, s
        if axis == 1:
            m[:, i, j], m[:, j, i] = s, -s
        return m

    mat = rot(2, y) @ rot(1, p) @ rot(0, r)
    return np.degrees(np.arccos(np.clip((np.trace(mat, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def test_3d_outliers_have_unit_xyzw_quaternions_with_the_requested_spread(graphs, tmp_path):
    g = graphs["garage"]
    bad, labels = ls.inject(g, "random", count=3000, seed=6)
    path, _ = ls.write_injected(bad, labels, tmp_path / "g.g2o")
    lines = path.read_text().splitlines()
    edges = [line.split() for line in lines if line.startswith("EDGE_SE3:QUAT")]
    out = np.array([[float(v) for v in e[3:10]] for e in edges[-labels.n_out :]])
    assert [int(edges[-1][1]), int(edges[-1][2])] == [labels.outliers[-1]["from"], labels.outliers[-1]["to"]]
    q = out[:, 3:7]  # file order x y z w
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    angles = np.degrees(2 * np.arctan2(np.linalg.norm(q[:, :3], axis=1), q[:, 3]))
    ref = reference_rotation_angles(200_000, 10.0)
    assert np.median(angles) == pytest.approx(np.median(ref), abs=0.6)  # ≈ 15.4°, not ~180°
    assert np.percentile(angles, 90) == pytest.approx(np.percentile(ref, 90), abs=1.0)
    assert angles.max() < 60
    assert np.std(out[:, :3]) == pytest.approx(3.0, rel=0.05)
    # roll, pitch, yaw about x, y, z: the vector part's components have equal spread
    assert np.std(q[:, 0]) == pytest.approx(np.std(q[:, 2]), rel=0.1)
    assert_common_rules(bad, labels)


def test_3d_group_and_mixed(graphs):
    g = graphs["smallgrid3d"]
    for scheme in ("group", "mixed", "local"):
        bad, labels = ls.inject(g, scheme, "30%", seed=2, group_size=4)
        assert_common_rules(bad, labels)
        q = bad.measurements[labels.outlier_indices, 3:]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- determinism
def test_same_seed_same_bytes_different_seed_different(graphs, tmp_path):
    g = graphs["intel"]
    texts = []
    for k, seed in enumerate((7, 7, 8)):
        bad, labels = ls.inject(g, "mixed", "30%", seed=seed)
        d = tmp_path / f"run{k}"
        d.mkdir()
        path, lpath = ls.write_injected(bad, labels, d / "m.g2o")
        texts.append((path.read_bytes(), lpath.read_text().replace(str(d), "DIR")))
    assert texts[0] == texts[1]
    assert texts[0][0] != texts[2][0]


def test_the_generator_stream_is_pinned(graphs):
    """Same seed, same file on any machine: these hashes change only if numpy's PCG64 stream, its
    integers/normal/random algorithms, or the documented draw order change (then bump the labels format).
    aliasing's measurements are computed from the least-squares solution, whose last bits may differ
    between platforms: for it the outliers' pairs and incidents are pinned."""
    g = graphs["ring"]
    got = {}
    for s in SCHEMES:
        labels = ls.inject(g, s, count=12, seed=1, group_size=3)[1]
        if s in PINNED_PAIRS:
            got[s] = hashlib.sha256(json.dumps(labels.outliers).encode()).hexdigest()[:16]
        else:
            got[s] = labels.output["sha256"][:16]
    assert got == PINNED, got


PINNED = {
    "random": "27ae7f3fec1dda6b",
    "local": "6c546dc8708fc8b8",
    "group": "8d3b4a190c186654",
    "mixed": "b5f82fce9c4acea1",
    "vertigo": "20ff34eae7b1d891",
    "risam": "bb72e03c74bd028e",  # riSAM's identity measurements and drawn σ: exact on any platform
    "aliasing": "79aa9bf9acd6e35e",
}
PINNED_PAIRS = {"aliasing"}


def test_seed_is_recorded_when_not_given(graphs):
    g = graphs["ring"]
    bad, labels = ls.inject(g, "random", count=5)
    again, _labels2 = ls.inject(g, "random", count=5, seed=labels.seed)
    assert again.sha256() == bad.sha256()


# ---------------------------------------------------------------------------------------------- labels
def test_labels_content_and_round_trip(graphs, tmp_path):
    g = graphs["manhattan"]
    bad, labels = ls.inject(g, "mixed", "30%", seed=1)
    path, lpath = ls.write_injected(bad, labels, tmp_path / "m.g2o")
    assert lpath == tmp_path / "m.labels.json" == labels_path_for(path)
    d = json.loads(lpath.read_text())
    assert (
        d["scheme"] == "mixed" and d["seed"] == 1 and d["n_in"] == 1954 and d["n_out"] == len(d["outliers"])
    )
    assert d["n_requested"] == 837 and d["n_removed_duplicates"] == 145
    assert d["params"] == {
        "outliers_percent": 30.0,
        "count": None,
        "group_size": 8,
        "max_range": 8,
        "local_window": 20,
        "sigma_xy": 3.0,
        "sigma_theta_deg": 10.0,
        "information": "mean",
        "random_direction": False,
        "shared_measurement": False,
        "exact_count": False,
        "clean_input": True,
    }
    assert d["input"]["name"] == "manhattan" and d["input"]["sha256"] == g.sha256()
    assert d["input"]["file_sha256"] == ls.datasets.get("manhattan").sha256
    assert d["loopsieve_version"] == ls.__version__ and "PCG64" in d["generator"]
    assert set(d["inliers"][0]) == {"from", "to", "index"}
    assert set(d["outliers"][0]) == {"from", "to", "index", "incident"}
    back = ls.read(path)
    assert back.sha256() == d["output"]["sha256"]
    again = Labels.read(lpath)
    assert again.to_dict() == labels.to_dict()
    again.check(back, exact=True)
    assert again.input_graph().sha256() == g.sha256()
    mask = again.is_outlier(back.num_edges)
    assert mask.sum() == again.n_out and not mask[~back.is_loop_closure].any()
    assert (again.loop_closure_mask() == back.is_loop_closure).all()


def test_labels_check_accepts_an_optimised_copy_and_rejects_other_graphs(graphs, tmp_path):
    g = graphs["ring"]
    bad, labels = ls.inject(g, "random", count=5, seed=1)
    r = ls.optimize(bad)
    labels.check(r.graph)  # same edges, other poses
    with pytest.raises(LabelsError, match="sha256"):
        labels.check(r.graph, exact=True)
    other, _ = ls.inject(g, "random", count=5, seed=2)
    with pytest.raises(LabelsError, match="labelled outlier edge"):
        labels.check(other)
    with pytest.raises(LabelsError, match="edges"):
        labels.check(g)
    same_edges_other_z, _ = ls.inject(g, "random", count=5, seed=1, sigma_xy=1.0)
    with pytest.raises(LabelsError, match="other measurements"):
        labels.check(same_edges_other_z)
    tampered = Labels.from_dict(json.loads(labels.to_json()))
    tampered.outliers = tampered.outliers[:-1]
    with pytest.raises(LabelsError, match="loop closures"):
        tampered.check(bad)
    bad_file = tmp_path / "x.json"
    bad_file.write_text('{"format": "something else"}')
    with pytest.raises(LabelsError, match="not a loopsieve labels file"):
        Labels.read(bad_file)
    bad_file.write_text("not json")
    with pytest.raises(LabelsError, match="not JSON"):
        Labels.read(bad_file)


def test_write_injected_refuses_existing_files_and_its_input(graphs, tmp_path):
    g = graphs["ring"]
    bad, labels = ls.inject(g, "random", count=3, seed=1)
    ls.write_injected(bad, labels, tmp_path / "a.g2o")
    with pytest.raises(FileExistsError):
        ls.write_injected(bad, labels, tmp_path / "a.g2o")
    (tmp_path / "b.labels.json").write_text("{}")
    with pytest.raises(FileExistsError):
        ls.write_injected(bad, labels, tmp_path / "b.g2o")
    assert not (tmp_path / "b.g2o").exists()
    ls.write_injected(bad, labels, tmp_path / "a.g2o", overwrite=True)
    src = tmp_path / "src.g2o"
    g.write(src)
    g2 = ls.read(src)
    bad2, labels2 = ls.inject(g2, "random", count=3, seed=1)
    with pytest.raises(FileExistsError, match="input"):
        ls.write_injected(bad2, labels2, src, overwrite=True)
    assert ls.read(src).sha256() == g.sha256()
    _, other_labels = ls.inject(g2, "random", count=3, seed=2)
    with pytest.raises(LabelsError):
        ls.write_injected(bad2, other_labels, tmp_path / "c.g2o")


# ---------------------------------------------------------------------------------------------- CLI


def ok(result):
    assert result.exit_code == 0, (result.exit_code, result.output, result.exception)
    return result


def failed(result, *words):
    assert result.exit_code != 0, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    text = " ".join(result.output.split())
    assert "error" in text
    for w in words:
        assert w in text, (w, text)
    return result


def test_cli_clean(run, tmp_path):
    r = ok(run("clean", "manhattan", "-o", "m.g2o"))
    assert "removed 145" in r.output
    assert ls.read(tmp_path / "m.g2o").num_loop_closures == 1954
    failed(run("clean", "manhattan", "-o", "m.g2o"), "exists", "--force")
    ok(run("clean", "manhattan", "-o", "m.g2o", "--force"))
    r = ok(run("clean", "m.g2o", "-o", "m2.g2o"))
    assert "removed 0" in r.output
    before = (tmp_path / "m.g2o").read_bytes()
    failed(run("clean", "m.g2o", "-o", "m.g2o", "--force"), "input")
    assert (tmp_path / "m.g2o").read_bytes() == before
    failed(run("clean", "nosuchgraph", "-o", "x.g2o"))


def test_cli_inject_the_issue_command(run, tmp_path):
    r = ok(run("inject", "manhattan", "--scheme", "mixed", "--outliers", "30%", "--seed", "1", "-o", "m.g2o"))
    text = " ".join(r.output.split())
    assert "1954 loop closures" in text and "seed 1" in text
    labels = Labels.read(tmp_path / "m.labels.json")
    g = ls.read(tmp_path / "m.g2o")
    labels.check(g, exact=True)
    api, _api_labels = ls.inject(ls.read("manhattan"), "mixed", "30%", seed=1)
    assert api.sha256() == g.sha256()
    assert labels.output["path"] == "m.g2o"
    failed(run("inject", "manhattan", "--seed", "1", "-o", "m.g2o"), "exists")
    (tmp_path / "m.g2o").unlink()
    failed(run("inject", "manhattan", "--seed", "1", "-o", "m.g2o"), "m.labels.json", "exists")
    ok(run("inject", "manhattan", "--seed", "2", "-o", "m.g2o", "--force"))
    assert Labels.read(tmp_path / "m.labels.json").seed == 2


def test_cli_inject_options(run, tmp_path):
    ok(
        run(
            "inject", "intel", "-o", "i.g2o", "--scheme", "group", "--count", "16", "--group-size", "4",
            "--seed", "3", "--sigma-xy", "0.3", "--sigma-theta-deg", "2", "--information", "first",
            "--random-direction",
        )
    )  # fmt: skip
    labels = Labels.read(tmp_path / "i.labels.json")
    assert labels.n_out == 16 and labels.scheme == "group"
    assert labels.params["group_size"] == 4 and labels.params["sigma_xy"] == 0.3
    assert labels.params["information"] == "first" and labels.params["random_direction"] is True
    ok(
        run(
            "inject",
            "intel",
            "-o",
            "j.g2o",
            "--scheme",
            "mixed",
            "--count",
            "20",
            "--exact-count",
            "--seed",
            "1",
        )
    )
    assert Labels.read(tmp_path / "j.labels.json").n_out == 20
    ok(
        run(
            "inject",
            "intel",
            "-o",
            "k.g2o",
            "--scheme",
            "local",
            "--outliers",
            "0.2",
            "--information",
            "1 0 0 1 0 1",
        )
    )
    assert Labels.read(tmp_path / "k.labels.json").n_out == round(256 * 20 / 80)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--outliers", "100%"], ["(0, 100)"]),
        (["--outliers", "0"], ["(0, 100)"]),
        (["--outliers", "abc"], ["percentage"]),
        (["--outliers", "30%", "--count", "3"], ["not both"]),
        (["--scheme", "nope"], ["unknown scheme"]),
        (["--count", "100000000"], ["free pose pairs"]),
        (["--information", "1 2 3"], ["information"]),
        (["--information", "medium"], ["information"]),
    ],
)
def test_cli_inject_errors(run, tmp_path, args, words):
    failed(run("inject", "ring", "-o", "r.g2o", *args), *words)
    assert not (tmp_path / "r.g2o").exists() and not (tmp_path / "r.labels.json").exists()


def test_cli_inject_never_overwrites_its_input(run, tmp_path):
    src = tmp_path / "src.g2o"
    ls.read("ring").write(src)
    before = src.read_bytes()
    failed(run("inject", "src.g2o", "-o", "src.g2o", "--force", "--count", "2"), "input")
    assert src.read_bytes() == before
    assert not pathlib.Path(tmp_path / "src.labels.json").exists()


def test_labels_find_their_input_from_another_directory(run, tmp_path, monkeypatch):
    ls.read("ring").write(tmp_path / "src.g2o")
    ok(run("inject", "src.g2o", "--count", "4", "--seed", "1", "-o", "out.g2o"))
    labels = Labels.read(tmp_path / "out.labels.json")
    assert pathlib.Path(labels.input["path"]).is_absolute()
    monkeypatch.chdir(tmp_path.parent)
    assert labels.input_graph().sha256() == ls.read(tmp_path / "src.g2o").sha256()
    (tmp_path / "src.g2o").write_text(
        (tmp_path / "src.g2o").read_text().replace("VERTEX_SE2 5 ", "VERTEX_SE2 5 1")
    )
    with pytest.raises(LabelsError, match="cannot find"):
        labels.input_graph()
