"""TUM output with real times (``--timestamps`` / ``--rate``) and evaluation by timestamp association,
checked against evo's own association and APE on the same files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import loopsieve as ls
from loopsieve import cli
from loopsieve.timestamps import associate, read_timestamps
from loopsieve.truth import load_trajectory


@pytest.fixture
def run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    return lambda *args: runner.invoke(cli.app, [str(a) for a in args])


def ok(result):
    assert result.exit_code == 0, (result.exit_code, result.output, result.exception)
    return " ".join(result.output.split())


def failed(result, *words):
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    text = " ".join(result.output.split())
    assert "error" in text and "Traceback" not in text and len(result.output.strip().splitlines()) == 1, text
    for w in words:
        assert w in text, (w, text)
    return text


def curve(t: np.ndarray) -> np.ndarray:
    """A 3D path sampled at times ``t``: x = 2t, y = 5 sin(t/2), z = t/10, heading along the path."""
    x, y, z = 2 * t, 5 * np.sin(t / 2), t / 10
    yaw = np.arctan2(2.5 * np.cos(t / 2), 2.0)  # the tangent's direction
    q = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return np.column_stack([x, y, z, q])


# ---------------------------------------------------------------------------------------------- files
def test_timestamps_file_formats_and_errors(tmp_path):
    ids = np.array([3, 5, 9])
    (tmp_path / "one.txt").write_text("# seconds\n0.5\n0.75\n1.25\n")
    np.testing.assert_array_equal(read_timestamps(tmp_path / "one.txt", ids), [0.5, 0.75, 1.25])
    (tmp_path / "pairs.txt").write_text("9 3.0\n3 1.0  # first\n5 2.0\n")
    np.testing.assert_array_equal(read_timestamps(tmp_path / "pairs.txt", ids), [1.0, 2.0, 3.0])
    cases = {
        "0.5\n0.75\n": r"2 timestamps for 3 poses",
        "3 1\n5\n9 3\n": r":2: expected one time per line or 'id t' pairs",
        "3 1\n5 2\n": r"no timestamp for vertex 9",
        "3 1\n5 2\n9 3\n11 4\n": r"vertex 11 is not in the graph",
        "3 1\n3 2\n9 3\n": r"vertex 3 has two timestamps",
        "0.5\nnan\n1\n": r":2: the time is not finite",
        "0.5\nsoon\n1\n": r":2: 'soon' is not a number",
        "3.5 1\n5 2\n9 3\n": r":1: id 3.5 is not an integer vertex id",
    }
    for k, (text, message) in enumerate(cases.items()):
        (tmp_path / f"bad{k}.txt").write_text(text)
        with pytest.raises(ls.ParseError, match=message):
            read_timestamps(tmp_path / f"bad{k}.txt", ids)


def test_convert_and_optimize_write_tum_times(run, tmp_path):
    g = ls.read("ring")
    ok(run("convert", "ring", "r.tum", "--rate", "10"))
    back = load_trajectory(tmp_path / "r.tum")
    np.testing.assert_allclose(back.stamps, np.arange(g.num_poses) / 10)
    np.testing.assert_allclose(back.poses[:, :2], g.poses[:, :2])
    times = 1.7e9 + 0.05 * np.arange(g.num_poses)
    (tmp_path / "t.txt").write_text("".join(f"{i} {float(t)!r}\n" for i, t in zip(g.ids[::-1], times[::-1])))
    ok(run("optimize", "ring", "--tum", "o.tum", "--timestamps", "t.txt", "-q"))
    np.testing.assert_array_equal(load_trajectory(tmp_path / "o.tum").stamps, times)
    failed(run("convert", "ring", "r.g2o", "--rate", "10"), "--timestamps and --rate are for a TUM output")
    failed(run("convert", "ring", "x.tum", "--rate", "10", "--timestamps", "t.txt"), "not both")
    failed(run("convert", "ring", "x.tum", "--rate", "-1"), "--rate -1.0: expected a positive frequency")
    failed(run("convert", "ring", "x.tum", "--timestamps", "nope.txt"), "timestamps file nope.txt not found")
    failed(run("optimize", "ring", "--rate", "10"), "give --tum FILE too")
    failed(run("convert", "ring", "t.txt", "--timestamps", "t.txt", "--force"), "is the input file")
    assert not (tmp_path / "x.tum").exists()


# ---------------------------------------------------------------------------------------------- association
def test_association_is_nearest_within_the_limit_and_uses_each_truth_pose_once():
    ref = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    est = np.array([0.004, 0.096, 0.105, 0.33, 0.5])
    ie, ir = associate(est, ref, 0.01)
    # 0.096 and 0.105 both want 0.1: the nearer one (0.096) keeps it; 0.33, 0.5 are too far
    assert ie.tolist() == [0, 1] and ir.tolist() == [0, 1]
    ie, ir = associate(est[::-1], ref[::-1], 0.2)  # any order in, est order out
    # 0.105 loses 0.1 to 0.096 and is not given 0.2 instead: only the nearest truth pose counts, as in evo
    assert ie.tolist() == [0, 1, 3, 4] and ir.tolist() == [0, 1, 3, 4]


def evo_ape(ref_path, est_path, max_diff):
    """evo's association, Umeyama alignment (no scale) and translation APE on the files."""
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff)
    est.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return ape.get_all_statistics(), ref.num_poses


def test_the_same_path_at_10_and_5_hz_has_zero_error(tmp_path, run, write_tum):
    pytest.importorskip("evo")
    t10 = np.arange(200) / 10
    write_tum(tmp_path / "truth.tum", curve(t10), t10)
    write_tum(tmp_path / "est.tum", curve(t10[::2]), t10[::2])  # the same path at 5 Hz
    ev = ls.evaluate(tmp_path / "est.tum", tmp_path / "truth.tum")
    assert ev["association"] == {
        "method": "timestamp",
        "t_max_diff": 0.01,
        "max_dt": 0.0,
        "matched": 100,
        "estimate_poses": 100,
        "truth_poses": 200,
    }
    assert ev["trajectory"]["ate"] < 1e-9 and ev["trajectory"]["ape_rmse"] < 1e-9
    assert ev["trajectory"]["ape_rotation_rmse_deg"] < 1e-6
    stats, evo_pairs = evo_ape(tmp_path / "truth.tum", tmp_path / "est.tum", 0.01)
    assert evo_pairs == 100 and stats["rmse"] < 1e-9
    # rows matched by index (what evaluate did before) would give metres of error
    wrong = ls.metrics.ate_umeyama(curve(t10[::2]), curve(t10[:100]))["rmse"]
    assert wrong > 1.0
    text = ok(run("evaluate", "est.tum", "--truth", "truth.tum", "--json", "ev.json"))
    assert "100/100 poses matched by timestamp, |Δt| ≤ 0.01 s" in text
    assert json.loads((tmp_path / "ev.json").read_text())["association"]["matched"] == 100


def test_noisy_estimate_with_clock_jitter_matches_evos_ape(tmp_path, run, write_tum):
    pytest.importorskip("evo")
    rng = np.random.default_rng(4)
    t10 = np.arange(300) / 10
    write_tum(tmp_path / "truth.tum", curve(t10), t10)
    t_est = t10[::3] + rng.uniform(-0.008, 0.008, 100)  # 3.3 Hz, a jittery clock
    t_est[::10] += 0.03  # every tenth stamp too far from any truth stamp
    est = curve(t_est)
    est[:, :3] += rng.normal(0, 0.2, (100, 3))
    write_tum(tmp_path / "est.tum", est, t_est)
    for max_diff in (0.01, 0.05):
        ev = ls.evaluate(tmp_path / "est.tum", tmp_path / "truth.tum", t_max_diff=max_diff)
        stats, evo_pairs = evo_ape(tmp_path / "truth.tum", tmp_path / "est.tum", max_diff)
        assert ev["association"]["matched"] == evo_pairs == (90 if max_diff == 0.01 else 100)
        for ours, theirs in (("ape_rmse", "rmse"), ("ape_mean", "mean"), ("ape_max", "max")):
            assert ev["trajectory"][ours] == pytest.approx(stats[theirs], rel=1e-9), (max_diff, ours)
    text = ok(run("evaluate", "est.tum", "--truth", "truth.tum", "--t-max-diff", "0.05"))
    assert "100/100 poses matched by timestamp, |Δt| ≤ 0.05 s" in text
    failed(run("evaluate", "est.tum", "--truth", "truth.tum", "--t-max-diff", "-1"), "--t-max-diff -1.0")
    write_tum(tmp_path / "late.tum", est, t_est + 1000)
    failed(run("evaluate", "late.tum", "--truth", "truth.tum"), "has a truth pose within 0.01 s")


def test_integer_stamps_equal_to_ids_match_by_id_and_others_by_row_with_a_warning(tmp_path, run):
    g = ls.read("ring")
    g.to_tum(tmp_path / "ids.tum")  # t = vertex id
    ev = ls.evaluate(g, tmp_path / "ids.tum")
    assert ev["association"]["method"] == "id" and ev["association"]["matched"] == g.num_poses
    g.to_tum(tmp_path / "timed.tum", 0.1 * np.arange(g.num_poses))
    with pytest.warns(UserWarning, match="matched by row"):
        ev = ls.evaluate(g, tmp_path / "timed.tum")
    assert ev["association"]["method"] == "index" and ev["trajectory"]["ape_rmse"] < 1e-9
    g.write(tmp_path / "ring.g2o")
    text = ok(run("evaluate", "ring.g2o", "--truth", "timed.tum"))
    assert "warning: the truth's TUM times are not the other side's vertex ids" in text
    assert "434/434 poses matched by row" in text
    text = ok(run("evaluate", "ring.g2o", "--truth", "ids.tum"))
    assert "matched by vertex id" in text and "warning" not in text
