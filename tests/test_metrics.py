"""Tests of the metrics (loopsieve.metrics), the ground truth (loopsieve.truth), loopsieve.evaluate and the
``evaluate`` / ``optimize --labels`` commands; evo parity when evo is installed.

Trajectories are synthetic (seeded random walks) or small bundled graphs; the end-to-end test is the issue's
manhattan run (mixed 30 %, seed 1, l2).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import loopsieve as ls
from loopsieve import metrics
from loopsieve.inject import Labels, LabelsError
from loopsieve.truth import Truth, gps_truth, load_trajectory


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    """Ground truths are cached in a temporary folder, never in ~/.cache."""
    folder = tmp_path_factory.getbasetemp() / "truth-cache"
    monkeypatch.setenv("LOOPSIEVE_CACHE", str(folder))
    return folder


# ---------------------------------------------------------------------------------------------- helpers
def walk2d(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = np.cumsum(rng.normal(0, 0.2, n))
    step = 1.0 + 0.1 * rng.random(n)
    xy = np.cumsum(np.stack([step * np.cos(theta), step * np.sin(theta)], axis=1), axis=0)
    return np.column_stack([xy, (theta + np.pi) % (2 * np.pi) - np.pi])


def quat_mul(a, b):
    ax, ay, az, aw = np.moveaxis(np.asarray(a), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def random_quat(rng, n=None, scale=math.pi):
    axis = rng.normal(size=(3,) if n is None else (n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(-scale, scale, size=(1,) if n is None else (n, 1))
    return np.concatenate([axis * np.sin(angle / 2), np.cos(angle / 2)], axis=-1)


def walk3d(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.empty((n, 4))
    q[0] = [0, 0, 0, 1]
    for k in range(1, n):
        q[k] = quat_mul(q[k - 1], random_quat(rng, scale=0.3))
    r = metrics.quat_to_matrix(q)
    t = np.cumsum(r[:, :, 0] * (1 + 0.2 * rng.random((n, 1))), axis=0)
    return np.column_stack([t, q])


def transform(poses: np.ndarray, rot, shift) -> np.ndarray:
    """Applies the rigid motion x → R x + t to a trajectory (positions and orientations)."""
    out = poses.copy()
    if poses.shape[1] == 3:
        c, s = math.cos(rot), math.sin(rot)
        r = np.array([[c, -s], [s, c]])
        out[:, :2] = poses[:, :2] @ r.T + shift
        out[:, 2] = (poses[:, 2] + rot + np.pi) % (2 * np.pi) - np.pi
        return out
    r = metrics.quat_to_matrix(rot[None])[0]
    out[:, :3] = poses[:, :3] @ r.T + shift
    out[:, 3:] = quat_mul(np.broadcast_to(rot, (len(poses), 4)), poses[:, 3:])
    return out


def noisy(poses: np.ndarray, seed: int, sigma: float = 0.3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = poses.copy()
    d = 2 if poses.shape[1] == 3 else 3
    out[:, :d] += rng.normal(0, sigma, (len(poses), d))
    if d == 2:
        out[:, 2] += rng.normal(0, 0.05, len(poses))
    else:
        out[:, 3:] = quat_mul(out[:, 3:], random_quat(rng, len(poses), 0.1))
    return out


# ---------------------------------------------------------------------------------------------- trajectories
@pytest.mark.parametrize("dim", [2, 3])
def test_identical_trajectories_have_zero_error(dim):
    gt = walk2d(200) if dim == 2 else walk3d(200)
    m = metrics.trajectory_metrics(gt, gt.copy())
    for key, value in m.items():
        if key not in ("poses", "rpe_pairs"):
            assert value == pytest.approx(0.0, abs=1e-6), key
    assert m["poses"] == 200 and m["rpe_pairs"] == 199
    assert ls.ate(gt, gt) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_paper_ate_is_invariant_to_a_rotation_about_the_first_pose(dim):
    gt = walk2d(300, 1) if dim == 2 else walk3d(300, 1)
    est = noisy(gt, 2)
    base = metrics.ate_paper(est, gt)
    rng = np.random.default_rng(3)
    for _ in range(3):
        rot = rng.uniform(-np.pi, np.pi) if dim == 2 else random_quat(rng)
        first = est[0, :dim]
        # rotate about the first position: x → R (x − x₀) + x₀
        moved = transform(transform(est, 0.0 if dim == 2 else np.array([0, 0, 0, 1.0]), -first), rot, 0)
        moved = transform(moved, 0.0 if dim == 2 else np.array([0, 0, 0, 1.0]), first)
        got = metrics.ate_paper(moved, gt)
        for key in ("mean", "rmse", "median", "max", "rotation_rmse_deg"):
            assert got[key] == pytest.approx(base[key], rel=1e-9, abs=1e-9), key
        # anchoring at the first pose makes it invariant to any rigid motion, too
        shifted = transform(est, rot, rng.normal(0, 50, dim))
        assert metrics.ate(shifted, gt) == pytest.approx(base["mean"], rel=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_umeyama_and_rpe_are_invariant_to_any_rigid_motion(dim):
    gt = walk2d(300, 4) if dim == 2 else walk3d(300, 4)
    est = noisy(gt, 5)
    base, base_rpe = metrics.ate_umeyama(est, gt), metrics.rpe(est, gt)
    rng = np.random.default_rng(6)
    for _ in range(3):
        rot = rng.uniform(-np.pi, np.pi) if dim == 2 else random_quat(rng)
        moved = transform(est, rot, rng.normal(0, 100, dim))
        got = metrics.ate_umeyama(moved, gt)
        for key in base:
            assert got[key] == pytest.approx(base[key], rel=1e-8), key
        got_rpe = metrics.rpe(moved, gt)
        for key in base_rpe:
            assert got_rpe[key] == pytest.approx(base_rpe[key], rel=1e-8, abs=1e-12), key
    # the Umeyama fit is at least as good as the anchored one
    assert base["rmse"] <= metrics.ate_paper(est, gt)["rmse"] + 1e-12


def test_known_shifted_case():
    """Straight line along x; every pose but the first shifted by s along x."""
    s = 0.8
    gt = np.array([[k, 0.0, 0.0] for k in range(4)])
    est = gt.copy()
    est[1:, 0] += s
    paper = metrics.ate_paper(est, gt)  # R = I: errors 0, s, s, s
    assert paper["mean"] == pytest.approx(0.75 * s)
    assert paper["rmse"] == pytest.approx(math.sqrt(0.75) * s)
    assert paper["max"] == pytest.approx(s) and paper["median"] == pytest.approx(s)
    assert paper["rotation_rmse_deg"] == pytest.approx(0.0, abs=1e-12)
    ume = metrics.ate_umeyama(est, gt)  # t = −3s/4: errors 3s/4, s/4, s/4, s/4
    assert ume["mean"] == pytest.approx(3 * s / 8)
    assert ume["rmse"] == pytest.approx(math.sqrt(3) / 4 * s)
    assert ume["max"] == pytest.approx(0.75 * s)
    rel = metrics.rpe(est, gt)  # only the first step is off, by s
    assert rel["pairs"] == 3
    assert rel["translation_rmse"] == pytest.approx(s / math.sqrt(3))
    assert rel["translation_mean"] == pytest.approx(s / 3)
    assert rel["rotation_rmse_deg"] == pytest.approx(0.0, abs=1e-12)


def test_known_rotated_case():
    """The estimate is the truth turned by 90° about its first pose, plus a 10° heading error on one pose."""
    gt = np.array([[0, 0, 0.0], [1, 0, 0], [1, 1, np.pi / 2], [0, 1, np.pi]])
    est = transform(gt, np.pi / 2, 0)
    assert metrics.ate_paper(est, gt)["alignment_deg"] == pytest.approx(90.0)
    assert metrics.ate(est, gt) == pytest.approx(0.0, abs=1e-12)
    est[2, 2] += math.radians(10)
    paper = metrics.ate_paper(est, gt)
    assert paper["rotation_rmse_deg"] == pytest.approx(10 / 2)  # sqrt(100 / 4)
    rel = metrics.rpe(est, gt)
    assert rel["rotation_mean_deg"] == pytest.approx(20 / 3)  # steps 1→2 and 2→3 are off by 10°
    # the next pose's relative translation is seen from a frame turned by 10°
    assert rel["translation_mean"] == pytest.approx(2 * math.sin(math.radians(5)) / 3)


def test_degenerate_inputs():
    one = np.array([[3.0, 4.0, 0.5]])
    assert metrics.ate(one, one + np.array([1.0, 1.0, 0.0])) == 0.0  # anchored at the first (only) pose
    assert metrics.ate_umeyama(one, one + np.array([1.0, 1.0, 0.0]))["rmse"] == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(metrics.rpe(one, one)["translation_rmse"]) and metrics.rpe(one, one)["pairs"] == 0
    with pytest.raises(ValueError, match="same dimension"):
        metrics.ate(walk2d(5), walk3d(5))
    with pytest.raises(ValueError, match="match them first"):
        metrics.ate(walk2d(5), walk2d(6))
    with pytest.raises(ValueError, match="no poses"):
        metrics.ate(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError):
        metrics.ate(np.zeros((3, 4)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="finite"):
        metrics.ate(np.full((3, 3), np.nan), np.zeros((3, 3)))


def test_rotation_angles_near_pi():
    for angle in (0.0, 1e-9, 1.0, np.pi - 1e-7, np.pi):
        q = np.array([[0, 0, math.sin(angle / 2), math.cos(angle / 2)]])
        assert metrics.rotation_angles(metrics.quat_to_matrix(q))[0] == pytest.approx(angle, abs=1e-9)


# ---------------------------------------------------------------------------------------------- acceptance
def test_acceptance_counts_and_rates():
    outlier = np.array([False] * 6 + [True] * 4)
    accepted = np.array([True, True, True, True, True, False, True, False, False, False])
    a = ls.acceptance(accepted, outlier)
    assert (a["n_in"], a["n_out"]) == (6, 4)
    assert (a["accepted_inliers_count"], a["rejected_inliers_count"]) == (5, 1)
    assert (a["accepted_outliers_count"], a["rejected_outliers_count"]) == (1, 3)
    assert a["accepted_outliers"] == pytest.approx(1 / 4) and a["rejected_inliers"] == pytest.approx(1 / 6)
    assert a["precision"] == pytest.approx(5 / 6) and a["recall"] == pytest.approx(5 / 6)
    assert a["f1"] == pytest.approx(5 / 6)


def test_acceptance_edge_cases():
    none_out = ls.acceptance([True, True, False], [False, False, False])
    assert none_out["accepted_outliers"] == 0.0 and none_out["precision"] == 1.0
    assert none_out["recall"] == pytest.approx(2 / 3)
    nothing = ls.acceptance([False, False, False], [False, True, True])
    assert nothing["precision"] == 1.0 and nothing["recall"] == 0.0 and nothing["f1"] == 0.0
    assert nothing["rejected_inliers"] == 1.0 and nothing["accepted_outliers"] == 0.0
    everything = ls.acceptance([True] * 3, [False, True, True])
    assert everything["accepted_outliers"] == 1.0 and everything["precision"] == pytest.approx(1 / 3)
    only_out = ls.acceptance([True, False], [True, True])
    assert only_out["recall"] == 1.0 and only_out["rejected_inliers"] == 0.0 and only_out["precision"] == 0.0
    assert only_out["f1"] == 0.0
    empty = ls.acceptance([], [])
    assert empty["n_in"] == empty["n_out"] == 0 and empty["precision"] == empty["recall"] == 1.0
    masked = ls.acceptance([True, False, True], [False, False, True], mask=[True, False, True])
    assert masked["n_in"] == 1 and masked["accepted_outliers_count"] == 1
    with pytest.raises(ValueError):
        ls.acceptance([True], [True, False])


# ---------------------------------------------------------------------------------------------- evo
def evo_numbers(ref_path, est_path):
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    est.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rot = evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg)
    rot.process_data((ref, est))
    rpe = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1, all_pairs=False)
    rpe.process_data((ref, est))
    return ape.get_all_statistics(), rot.get_all_statistics(), rpe.get_all_statistics()


def test_umeyama_ate_equals_evo_ape(tmp_path, write_tum):
    pytest.importorskip("evo")
    gt3, gt2 = walk3d(400, 7), walk2d(400, 8)
    cases = {
        "3d": (gt3, transform(noisy(gt3, 9), random_quat(np.random.default_rng(1)), np.array([5.0, -2, 1]))),
        "2d": (gt2, transform(noisy(gt2, 9), np.pi / 3, np.array([5.0, -2]))),
    }
    g = ls.read("intel")
    bad, _ = ls.inject(g, "random", "20%", seed=3)
    cases["intel-with-outliers"] = (ls.truth(g).poses, ls.optimize(bad, max_iterations=15).graph.poses)
    for name, (gt, est) in cases.items():
        ref_path, est_path = tmp_path / f"{name}_ref.tum", tmp_path / f"{name}_est.tum"
        write_tum(ref_path, gt)
        write_tum(est_path, est)
        ape, rot, rpe = evo_numbers(ref_path, est_path)
        ours = metrics.ate_umeyama(est, gt)
        for key in ("rmse", "mean", "median", "max"):
            assert ours[key] == pytest.approx(ape[key], rel=1e-7), (name, key)
        assert ours["rotation_rmse_deg"] == pytest.approx(rot["rmse"], rel=1e-6), name
        ours_rpe = metrics.rpe(est, gt)
        assert ours_rpe["translation_rmse"] == pytest.approx(rpe["rmse"], rel=1e-7), name
        assert ours_rpe["translation_mean"] == pytest.approx(rpe["mean"], rel=1e-7), name


# ---------------------------------------------------------------------------------------------- truth
def test_truth_is_the_cached_optimum_of_the_clean_graph(cache):
    g = ls.read("csail")
    t = ls.truth(g)
    assert t.kind == "optimum" and not t.meta["cached"] and t.meta["removed_duplicates"] == 1
    ref = ls.optimize(ls.clean(g)[0])
    np.testing.assert_array_equal(t.poses, ref.graph.poses)
    np.testing.assert_array_equal(t.ids, g.ids)
    assert (cache / f"truth-{g.sha256()}.npz").is_file()
    again = ls.truth("csail")
    assert again.meta["cached"] and again.graph_sha256 == g.sha256()
    np.testing.assert_array_equal(again.poses, t.poses)
    fresh = ls.truth(g, cache=False)
    assert not fresh.meta["cached"]


def test_truth_sources(cache):
    ring = ls.truth("ring", source="groundtruth")
    assert ring.kind == "groundtruth" and len(ring) == 434
    np.testing.assert_array_equal(ring.poses, ls.read(ls.datasets.get_groundtruth("ring-gt").path).poses)
    manhattan = ls.truth("manhattan", source="groundtruth")
    assert manhattan.poses.shape == (3500, 3)
    assert np.allclose(manhattan.poses[:, :2], np.round(manhattan.poses[:, :2]))  # the integer grid
    # real outliers are scored against the real trajectory: GPS is bicocca's default truth
    for name in ("bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75", "bicocca-strict"):
        assert ls.truth(name).kind == "gps", name
    strict = ls.truth("bicocca", source="strict")
    assert strict.kind == "strict" and strict.meta["dataset"] == "bicocca-strict" and len(strict) == 8358
    assert ls.truth("bicocca-strict", source="optimum").kind == "optimum"
    with pytest.raises(ls.ParameterError, match="only defined for bicocca"):
        ls.truth("intel", source="strict")
    with pytest.raises(ls.ParameterError, match="no true poses"):
        ls.truth("intel", source="groundtruth")
    with pytest.raises(ls.ParameterError, match="unknown truth source"):
        ls.truth("intel", source="nope")


def test_bicocca_gps_truth_matches_by_timestamp():
    entry = ls.datasets.get("bicocca")
    gps = ls.truth("bicocca", source="gps")
    assert gps.kind == "gps" and gps.meta["poses_total"] == 8358
    assert 6000 < len(gps) < 8358 and gps.meta["max_dt_s"] <= 0.1
    t_pose = np.loadtxt(entry.timestamps_path)
    table = np.loadtxt(entry.groundtruth_path, delimiter=",")
    for k in (0, len(gps) // 2, len(gps) - 1):  # spot checks of the nearest-sample rule
        pose_id = gps.ids[k]
        nearest = np.argmin(np.abs(table[:, 0] - t_pose[pose_id]))
        np.testing.assert_array_equal(gps.poses[k], table[nearest, 1:])
    tight = gps_truth(entry.timestamps_path, entry.groundtruth_path, tolerance=0.02)
    assert len(tight) < len(gps) and set(tight.ids.tolist()) <= set(gps.ids.tolist())
    with pytest.raises(ValueError, match="no pose"):
        gps_truth(entry.timestamps_path, entry.groundtruth_path, tolerance=-1)


@pytest.mark.parametrize("name", ["bicocca-0.25", "bicocca-0.5", "bicocca-0.75"])
def test_every_bicocca_threshold_is_scored_against_gps(name, cache):
    """The graphs between bicocca (threshold 0) and bicocca-strict (1) share their poses, timestamps and
    GPS track: the default truth is that track, by name and for the graph read, with bicocca's matches."""
    from loopsieve.truth import default_source

    g = ls.read(name)
    assert g.num_poses == 8358 and not g.warnings  # a verified bundled file: no "ends without a newline"
    reference = ls.truth("bicocca", source="gps")
    assert len(reference) == 6249 and reference.meta["poses_total"] == 8358
    for t in (ls.truth(g), ls.truth(name)):
        assert t.kind == "gps" and t.meta["matched"] == len(t) == 6249 and t.meta["poses_total"] == 8358
        np.testing.assert_array_equal(t.ids, reference.ids)
        np.testing.assert_array_equal(t.poses, reference.poses)
    assert default_source(g) == default_source(name) == "gps"
    assert ls.truth(g, source="groundtruth").kind == "gps"
    strict = ls.truth(name, source="strict")
    assert strict.kind == "strict" and strict.meta["dataset"] == "bicocca-strict"


def test_load_trajectory_tum_round_trip(tmp_path):
    t2 = Truth(walk2d(20), np.arange(5, 25), "file", "x")
    t2.to_tum(tmp_path / "a.tum")
    back = load_trajectory(tmp_path / "a.tum", dim=2)
    np.testing.assert_array_equal(back.ids, t2.ids)
    np.testing.assert_allclose(back.poses, t2.poses, atol=1e-12)
    back3 = load_trajectory(tmp_path / "a.tum")
    assert back3.poses.shape == (20, 7)
    g = ls.read("ring")
    g.to_tum(tmp_path / "ring.tum")
    ring = load_trajectory(tmp_path / "ring.tum", dim=2)
    np.testing.assert_allclose(ring.poses[:, :2], g.poses[:, :2])
    (tmp_path / "bad.tum").write_text("0 1 2 3\n")
    with pytest.raises(ls.ParseError, match=r"bad\.tum:1: expected 8 fields"):
        load_trajectory(tmp_path / "bad.tum")
    # the engine's reader: commas separate fields too (CSV exports), comments anywhere
    (tmp_path / "c.csv").write_text("# t,x,y,z,qx,qy,qz,qw\n0,1,2,3,0,0,0,2  # scaled quaternion\n")
    c = load_trajectory(tmp_path / "c.csv")
    np.testing.assert_array_equal(c.poses, [[1, 2, 3, 0, 0, 0, 1]])


# ---------------------------------------------------------------------------------------------- evaluate
@pytest.fixture(scope="module")
def manhattan_run():
    """The issue's run: manhattan, mixed outliers, 30 %, seed 1, then l2 (which accepts everything)."""
    bad, labels = ls.inject(ls.read("manhattan"), "mixed", "30%", seed=1)
    return bad, labels, ls.optimize(bad, max_iterations=30)


def test_end_to_end_manhattan_l2_accepts_everything(manhattan_run):
    _bad, labels, r = manhattan_run
    truth = ls.truth("manhattan")
    ev = ls.evaluate(r, truth, labels)
    acc = ev["acceptance"]
    assert acc["n_in"] == 1954 and acc["n_out"] == labels.n_out >= 837
    assert acc["rejected_inliers"] == 0.0 and acc["accepted_outliers"] == 1.0
    assert acc["recall"] == 1.0 and acc["precision"] == pytest.approx(1954 / (1954 + labels.n_out))
    tr = ev["trajectory"]
    assert tr["poses"] == 3500 and tr["ate"] > 5.0 and tr["ape_rmse"] > 5.0
    clean = ls.evaluate(ls.optimize(ls.clean(ls.read("manhattan"))[0]), truth)
    assert clean["trajectory"]["ate"] < 1e-6 < tr["ate"] / 1e6
    assert json.loads(json.dumps(ev)) == ev
    # no truth given: the truth of the labels' input
    assert ls.evaluate(r, labels=labels)["trajectory"]["ate"] == pytest.approx(tr["ate"])


def test_evaluate_verdict_sources_agree(manhattan_run, tmp_path):
    _bad, labels, r = manhattan_run
    ref = ls.evaluate(r, labels=labels, truth=ls.truth("manhattan"))["acceptance"]
    r.write_json(tmp_path / "r.json")
    r.graph.write(tmp_path / "opt.g2o")
    lpath = labels.write(tmp_path / "m.labels.json")
    for verdicts in (tmp_path / "r.json", r.to_dict(), r.verdicts(), r.accepted):
        got = ls.evaluate(tmp_path / "opt.g2o", None, lpath, verdicts)
        assert got["acceptance"] == ref
    forged = [dict(v, accepted=not v["accepted"]) if v["index"] in labels.outlier_indices[:5] else v
              for v in r.verdicts()]  # fmt: skip
    got = ls.evaluate(r.graph, None, labels, forged)["acceptance"]
    assert got["accepted_outliers_count"] == labels.n_out - 5 and got["rejected_outliers_count"] == 5


def test_evaluate_rejects_mismatched_labels_and_verdicts(manhattan_run):
    _bad, labels, r = manhattan_run
    other, other_labels = ls.inject(ls.read("manhattan"), "mixed", "30%", seed=2)
    with pytest.raises(LabelsError):
        ls.evaluate(r, ls.truth("manhattan"), other_labels)
    with pytest.raises(LabelsError, match="another graph"):
        ls.evaluate(r.graph, None, labels, {"input_sha256": other.sha256(), "verdicts": r.verdicts()})
    with pytest.raises(LabelsError, match="no verdict"):
        ls.evaluate(r.graph, None, labels, r.verdicts()[:-1])
    shifted = [dict(v, to=v["to"] + 1) if k == 0 else v for k, v in enumerate(r.verdicts())]
    with pytest.raises(LabelsError, match="verdict"):
        ls.evaluate(r.graph, None, labels, shifted)
    with pytest.raises(ValueError, match="one entry per edge"):
        ls.evaluate(r.graph, None, labels, r.accepted[:-1])


def test_evaluate_a_gps_subset_and_3d():
    g = ls.read("bicocca-strict")
    r = ls.optimize(g)
    ev = ls.evaluate(r, ls.truth("bicocca", source="gps"))
    tr = ev["trajectory"]
    assert tr["poses"] == len(ls.truth("bicocca", source="gps")) and tr["poses_total"] == 8358
    assert 0 < tr["ape_rmse"] < 50 and ev["acceptance"] == {"loop_closures": 23, "accepted": 23}
    g3 = ls.read("smallgrid3d")
    bad, labels = ls.inject(g3, "random", "20%", seed=1)
    ev3 = ls.evaluate(ls.optimize(bad), ls.truth(g3), labels)
    assert ev3["trajectory"]["poses"] == 125 and ev3["acceptance"]["accepted_outliers"] == 1.0


# ---------------------------------------------------------------------------------------------- CLI


def ok(result):
    assert result.exit_code == 0, (result.exit_code, result.output, result.exception)
    return " ".join(result.output.split())


def failed(result, *words):
    assert result.exit_code != 0, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    text = " ".join(result.output.split())
    assert "error" in text and "Traceback" not in text
    for w in words:
        assert w in text, (w, text)


def test_cli_issue_flow_inject_optimize_evaluate(run, tmp_path):
    ok(run("inject", "intel", "--scheme", "mixed", "--outliers", "30%", "--seed", "1", "-o", "m.g2o"))
    labels = Labels.read(tmp_path / "m.labels.json")
    out = ok(run("optimize", "m.g2o", "--labels", "m.labels.json", "-o", "opt.g2o", "--json", "r.json"))
    assert f"256 inliers, {labels.n_out} outliers" in out and "accepted outliers 1" in out
    assert "rejected inliers 0 " in out
    assert "ATE (paper)" in out and "least-squares optimum of the cleaned intel" in out  # the labels' input
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["evaluation"]["acceptance"]["accepted_outliers"] == 1.0
    assert len(report["verdicts"]) == 256 + labels.n_out
    out = ok(run("optimize", "m.g2o", "--labels", "m.labels.json", "--truth", "intel", "-q"))
    assert "ATE (paper)" in out and "APE (Umeyama)" in out
    out = ok(
        run("evaluate", "opt.g2o", "--truth", "intel", "--labels", "m.labels.json", "--verdicts", "r.json",
            "--json", "ev.json")
    )  # fmt: skip
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert ev["acceptance"]["rejected_inliers"] == 0.0 and ev["trajectory"]["ate"] > 0.1
    assert ev["truth"]["kind"] == "optimum" and ev["labels"]["seed"] == 1
    api = ls.evaluate(tmp_path / "opt.g2o", ls.truth("intel"), labels, tmp_path / "r.json")
    assert ev["trajectory"] == api["trajectory"] and ev["acceptance"] == api["acceptance"]
    failed(run("evaluate", "opt.g2o", "--truth", "intel", "--json", "ev.json"), "exists")
    # a trajectory file as truth (used as is), a TUM result, labels-only truth
    ls.truth("intel").to_tum(tmp_path / "truth.tum")
    ok(run("evaluate", "opt.g2o", "--truth", "truth.tum", "--json", "ev2.json"))
    ev2 = json.loads((tmp_path / "ev2.json").read_text())
    assert ev2["trajectory"]["ate"] == pytest.approx(ev["trajectory"]["ate"], rel=1e-9)
    assert ev2["truth"]["kind"] == "file"
    out = ok(run("evaluate", "opt.g2o", "--labels", "m.labels.json"))
    assert "ATE (paper)" in out


def test_cli_evaluate_errors(run, tmp_path):
    ok(run("inject", "ring", "--count", "5", "--seed", "1", "-o", "a.g2o"))
    ok(run("inject", "ring", "--count", "5", "--seed", "2", "-o", "b.g2o"))
    failed(run("evaluate", "a.g2o"), "nothing to evaluate")
    failed(run("evaluate", "missing.g2o", "--truth", "ring"), "missing.g2o")
    failed(run("evaluate", "a.g2o", "--labels", "b.labels.json"), "labelled")
    failed(run("evaluate", "a.g2o", "--labels", "nope.json"), "not found")
    failed(run("evaluate", "a.g2o", "--truth", "nosuchdataset"), "nosuchdataset")
    failed(run("evaluate", "a.g2o", "--truth", "ring", "--truth-source", "gps"), "bicocca")
    failed(run("optimize", "a.g2o", "--labels", "b.labels.json"), "labelled")
    failed(run("optimize", "a.g2o", "--truth", "ring"), "--labels")
    (tmp_path / "junk.json").write_text("[1, 2]")
    failed(run("optimize", "a.g2o", "--labels", "junk.json"), "labels")
