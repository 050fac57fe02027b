"""Online sessions and replay (docs/online.md): incremental == batch, verdict flips both ways,
determinism, one-line errors, the CLI and the README example."""

from __future__ import annotations

import doctest
import json
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

import loopsieve as ls
import loopsieve.online

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_module_examples():
    assert doctest.testmod(loopsieve.online).failed == 0


def test_readme_example_runs():
    section = README.read_text().split("\n## Online: loop closures judged as they arrive\n", 1)[1]
    code = re.findall(r"```python\n(.*?)```", section.split("\n## ", 1)[0], flags=re.S)[0]
    ns: dict = {}
    exec(compile(code, "README online snippet", "exec"), ns)
    r = ns["r"]
    assert r.converged and r.cost < 1e-12
    assert r.accepted[r.input.is_loop_closure].all()
    assert ns["s"].updates == 80


@pytest.fixture(scope="module")
def csail_bad():
    return ls.inject(ls.read("csail"), scheme="mixed", outliers="30%", seed=1)


@pytest.mark.parametrize("method", ["l2", "dcs", "cps", "gnc"])
def test_replay_agrees_with_batch_2d(csail_bad, method):
    g = ls.read("csail") if method == "l2" else csail_bad[0]
    rep = ls.replay(g, method, every=3)
    batch = ls.optimize(g, method)
    lc = g.is_loop_closure
    agree = np.mean(rep.result.accepted[lc] == batch.accepted[lc])
    assert agree >= 0.98, agree
    truth = ls.truth("csail").poses
    ate_online, ate_batch = ls.ate(rep.result.poses, truth), ls.ate(batch.poses, truth)
    assert ate_online <= max(1.5 * ate_batch, 0.05), (ate_online, ate_batch)
    if method == "l2":  # one optimum: the same poses
        assert np.abs(rep.result.poses - batch.poses)[:, :2].max() < 1e-6
    assert rep.result.method == method and rep.result.params == batch.params
    assert len(rep.steps["seconds"]) == -(-g.num_poses // 3)
    assert rep.steps["solved"].sum() == rep.solves - 1  # + the final result's check


@pytest.mark.parametrize("method", ["l2", "dcs", "cps"])
def test_replay_agrees_with_batch_3d(method):
    """3D, 30 % mixed outliers: the replay's verdicts are the batch run's, or at least as good on the
    labels (both start elsewhere: batch from the file's poses, the replay from its estimate)."""
    g, labels = ls.read("sphere2500").prefix(300), None
    if method != "l2":
        g, labels = ls.inject(g, scheme="mixed", outliers="30%", seed=2)
    rep = ls.replay(g, method)
    batch = ls.optimize(g, method)
    lc = g.is_loop_closure
    if method == "l2":
        assert np.abs(rep.result.poses - batch.poses)[:, :3].max() < 1e-5
        return
    out = labels.is_outlier(g.num_edges)
    agree = np.mean(rep.result.accepted[lc] == batch.accepted[lc])
    bad = {
        n: (r.accepted & lc & out).sum() + (~r.accepted & lc & ~out).sum()
        for n, r in (("o", rep.result), ("b", batch))
    }
    assert agree >= 0.9 and bad["o"] <= bad["b"] + 2, (agree, bad)
    assert (rep.result.accepted & lc & out).sum() <= (batch.accepted & lc & out).sum()


def _square_with_false_group(method):
    """80 poses on a line (odometry information 100); five mutually consistent false loop closures
    (region 50…54 seen rigidly shifted) and one true one arrive first, twenty true ones later (the
    robot is past the region by then: CPS tests the closed cluster)."""
    s = ls.Online(2, method)
    odo, lc = np.eye(3) * 100.0, np.eye(3) * 100.0
    s.add_pose(0, [0.0, 0.0, 0.0])
    for k in range(80):
        s.add_odometry(k, k + 1, [1.0, 0.0, 0.0], odo)
    c, sn = np.cos(0.15), np.sin(0.15)
    false = [
        s.add_loop_closure(k - 50, k, [2 + c * k - (k - 50), 1 + sn * k, 0.15], lc) for k in range(50, 55)
    ]
    first_true = s.add_loop_closure(5, 55, [50.0, 0.0, 0.0], lc)
    u1 = s.update()
    before = s.verdicts()
    later = [s.add_loop_closure(i, j, [j - i, 0.0, 0.0], lc) for i in range(10) for j in (56, 57)]
    u2 = s.update()
    return s, false, first_true, later, u1, before, u2


@pytest.mark.parametrize("method", ["cps", "gnc", "pcm"])
def test_verdicts_flip_both_ways(method):
    s, false, first_true, later, u1, before, u2 = _square_with_false_group(method)
    assert sorted(u1.judged.tolist()) == [*false, first_true] and len(u1.flipped) == 0
    # first: the consistent false group wins, the lone true loop closure is rejected
    assert (before[false] == 1).all() and before[first_true] == 0
    after = s.verdicts()
    # then the true majority arrives: the false group is rejected and the first true one accepted
    assert (after[false] == 0).all() and after[first_true] == 1 and (after[later] == 1).all()
    assert sorted(u2.flipped.tolist()) == [*false, first_true]
    assert sorted(u2.judged.tolist()) == later
    # the same verdicts as the batch method on the whole graph
    batch = ls.optimize(s.graph(), method)
    assert (batch.accepted == s.result().accepted).all()


def _ring(
    method: str, twist: float, known_inlier: bool = False, n: int = 40, update_iterations: int = 1
) -> ls.Online:
    """A ring of ``n`` poses (one step forward, a turn of 2π/n each) closed by one loop closure,
    whose poses arrive with their own guesses turning ``twist`` times as fast: wound twice around
    (twist 2), least squares from the guesses ends in a local minimum (cost ≈ 987), from dead
    reckoning at the optimum (0)."""
    step = 2 * np.pi / n
    s = ls.Online(2, method, update_iterations=update_iterations)
    x = np.zeros(3)
    for i in range(n):
        s.add_pose(i, x.copy())
        x = np.array([x[0] + np.cos(x[2]), x[1] + np.sin(x[2]), x[2] + twist * step])
    info = np.diag([100.0, 100.0, 1000.0])
    for i in range(n - 1):
        s.add_odometry(i, i + 1, [1.0, 0.0, step], info)
    s.add_loop_closure(n - 1, 0, [1.0, 0.0, step], info, known_inlier=known_inlier)
    return s


# dcs and cps escape by themselves when the loop closure is judged (switched off, the odometry
# alone has one optimum): as a known inlier it is least squares's case
@pytest.mark.parametrize("method,known_inlier", [("l2", False), ("dcs", True), ("cps", True)])
def test_result_leaves_a_worse_basin_than_dead_reckoning(method, known_inlier):
    s = _ring(method, twist=2.0, known_inlier=known_inlier)
    s.update()
    stuck = s.graph()
    assert ls.optimize(stuck, "l2").cost > 900, "the stream's estimate is in the worse basin"
    r = s.result()
    assert s.basin_restarts == 1
    # the batch method from dead reckoning: the same optimum and verdicts
    batch = ls.optimize(stuck.reinitialized(), method)
    assert r.cost < 1e-12 and batch.cost < 1e-12
    assert (r.accepted == batch.accepted).all() and r.accepted[stuck.is_loop_closure].all()
    assert np.abs(r.poses - batch.poses).max() < 1e-9
    # the result is the session's state from then on: asked again, nothing is solved or restarted
    solves = s.solves
    assert s.result().cost == r.cost and s.solves == solves and s.basin_restarts == 1


def test_result_is_a_fresh_batch_run_where_the_stream_ended_worse():
    """sphere2500's first 400 poses with 30 % aliasing outliers (corridors seen twice), CPS, an update
    every 10 poses, each update solved to convergence: the stream accepts aliased groups early and ends
    with a higher truncated cost than CPS run from dead reckoning; the result is that run (its verdicts
    and poses), as good on the labels as the batch run from the file's guess. With one step per
    update, the default, the result is the batch run's verdicts too."""
    g = ls.read("sphere2500").prefix(400)
    g, labels = ls.inject(g, scheme="aliasing", outliers="30%", seed=1)
    rep = ls.replay(g, "cps", every=10, update_iterations=0)
    assert rep.fresh_wins == 1 and rep.to_dict()["online"]["fresh_wins"] == 1
    fresh = ls.optimize(g.reinitialized(), "cps")
    assert (rep.result.accepted == fresh.accepted).all()
    assert np.abs(rep.result.poses - fresh.poses).max() < 1e-9
    batch = ls.optimize(g, "cps")
    lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
    wrong = [(r.accepted & lc & out).sum() + (~r.accepted & lc & ~out).sum() for r in (rep.result, batch)]
    assert wrong[0] <= wrong[1], wrong
    stepped = ls.replay(g, "cps", every=10)
    assert (stepped.result.accepted == batch.accepted).all()


def test_an_update_takes_one_step_and_the_next_goes_on():
    """One Gauss–Newton step per update (the default, ISAM2's): a ring whose guesses turn 1.3 times
    too fast needs several steps; each update takes one (two when the first raises the cost: an
    update stops on a step that leaves the cost below where it started) and says it has not
    converged, the next goes on without anything new, and the session ends where one solved to
    convergence does."""
    stepped, at_once = _ring("l2", twist=1.3), _ring("l2", twist=1.3, update_iterations=0)
    assert stepped.update_iterations == 1 and at_once.update_iterations == 0
    u = at_once.update()
    assert u.converged and u.iterations > 2
    updates = []
    while not (updates and updates[-1].converged):
        updates.append(stepped.update())
        assert len(updates) < 20
    assert all(u.solved and 1 <= u.iterations <= 2 for u in updates) and len(updates) > 2
    assert not stepped.update().solved
    assert np.abs(stepped.graph().poses - at_once.graph().poses).max() < 1e-4
    assert np.abs(stepped.result().poses - at_once.result().poses).max() < 1e-9


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1"])
def test_update_iterations_must_be_a_count(bad):
    with pytest.raises(ls.ParameterError, match="update_iterations"):
        ls.Online(2, "l2", update_iterations=bad)
    with pytest.raises(ls.ParameterError, match="update_iterations"):
        ls.replay(ls.read("csail").prefix(20), "l2", update_iterations=bad)


def test_result_keeps_the_stream_basin_when_it_is_the_best():
    s = _ring("cps", twist=1.0)  # guesses at the optimum
    r = s.result()
    assert r.cost < 1e-12 and s.basin_restarts == 0


def test_replay_is_deterministic(csail_bad):
    g, _ = csail_bad
    a, b = ls.replay(g, "cps", every=5), ls.replay(g, "cps", every=5)
    assert a.result.poses.tobytes() == b.result.poses.tobytes()
    for k in ("poses", "solved", "iterations", "judged", "flips", "flipped_edge"):
        assert (a.steps[k] == b.steps[k]).all(), k

    def untimed(d):
        if isinstance(d, dict):
            return {
                k: untimed(v)
                for k, v in d.items()
                if not any(w in k for w in ("seconds", "timings", "latency"))
            }
        return [untimed(v) for v in d] if isinstance(d, list) else d

    assert untimed(a.to_dict()) == untimed(b.to_dict())


def test_batched_loop_closures_and_priors_3d():
    s = ls.Online(3, "dcs")
    info = np.eye(6) * 100.0
    s.add_pose(10, [0, 0, 0, 0, 0, 0, 1])
    for k in range(10, 30):
        s.add_odometry(k, k + 1, [1.0, 0, 0, 0, 0, 0, 1], info)
    ks = s.add_loop_closures(
        [10, 12], [30, 28], [[20.0, 0, 0, 0, 0, 0, 1], [16.0, 0, 0, 0, 0, 0, 1]], [info, info]
    )
    assert ks.tolist() == [20, 21]
    s.add_prior(30, [20.0, 0, 0, 0, 0, 0, 1], info)
    u = s.update()
    assert u.solved and sorted(u.judged.tolist()) == [20, 21]
    r = s.result()
    assert r.accepted.all() and r.cost < 1e-12
    assert s.graph().is_prior.sum() == 1 and s.num_poses == 21


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda s: s.add_pose(1, [0, 0, 0]), "increasing id order"),
        (lambda s: s.add_odometry(5, 9, [1, 0, 0], np.eye(3)), "must follow the newest pose"),
        (lambda s: s.add_loop_closure(5, 99, [1, 0, 0], np.eye(3)), "no pose 99"),
        (lambda s: s.add_loop_closure(5, 7, [1, 0], np.eye(3)), "3 numbers"),
        (lambda s: s.add_loop_closure(5, 7, [1, 0, 0], -np.eye(3)), "positive definite"),
        (lambda s: s.add_loop_closure(5, 7, [1, 0, 0], np.eye(6)), "9 entries"),
        (
            lambda s: s.add_loop_closures([5, 6], [7, 70], np.zeros((2, 3)), np.stack([np.eye(3)] * 2)),
            "no pose 70",
        ),
    ],
)
def test_bad_input_is_one_line_and_changes_nothing(call, message):
    s = ls.Online(2, "dcs")
    s.add_pose(5, [0, 0, 0])
    s.add_odometry(5, 6, [1, 0, 0], np.eye(3))
    s.add_odometry(6, 7, [1, 0, 0], np.eye(3))
    with pytest.raises(ls.ParameterError, match=message) as e:
        call(s)
    assert "\n" not in str(e.value)
    assert (s.num_poses, s.num_edges) == (3, 2)


def test_unknown_method_or_parameter():
    with pytest.raises(ls.ParameterError, match="unknown method"):
        ls.Online(2, "nope")
    with pytest.raises(ls.ParameterError, match="phi"):
        ls.Online(2, "dcs", phi=-1.0)


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "loopsieve", *args], capture_output=True, text=True, cwd=cwd, check=False
    )


def test_cli_replay_json_and_latency_plot(tmp_path):
    bad = tmp_path / "bad.g2o"
    assert (
        _cli(
            "inject", "csail", "-o", str(bad), "--scheme", "mixed", "--outliers", "20%", "--seed", "3"
        ).returncode
        == 0
    )
    out = _cli(
        "replay",
        str(bad),
        "-m",
        "cps",
        "--labels",
        str(tmp_path / "bad.labels.json"),
        "--batch-every",
        "4",
        "--json",
        str(tmp_path / "r.json"),
        "-o",
        str(tmp_path / "opt.g2o"),
    )
    assert out.returncode == 0, out.stderr
    assert "latency per update: p50" in out.stdout and "precision" in out.stdout
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["method"] == "cps" and d["online"]["every"] == 4 and d["online"]["update_iterations"] == 1
    assert set(d["online"]["latency"]) >= {"p50_ms", "p99_ms", "max_ms", "updates", "unconverged"}
    steps = d["online"]["steps"]
    assert all(c or s for c, s in zip(steps["converged"], steps["solved"]))  # only a solve stops short
    assert d["online"]["latency"]["unconverged"] == steps["converged"].count(False)
    assert "stopped at the budget of 1 iteration (each" in out.stdout
    assert len(d["online"]["steps"]["seconds"]) == -(-1045 // 4)
    assert d["evaluation"]["acceptance"]["precision"] >= 0.99
    assert ls.read(tmp_path / "opt.g2o").num_edges == ls.read(bad).num_edges
    batch = json.loads(_cli("optimize", str(bad), "-m", "cps", "--json", "-").stdout)
    assert set(batch) <= set(d)  # the batch report's fields, and `online`
    png = tmp_path / "lat.png"
    plot = _cli("plot", str(tmp_path / "r.json"), "--latency", "-o", str(png))
    assert plot.returncode == 0, plot.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "args, message",
    [
        (["replay", "csail", "--batch-every", "0"], "at least 1"),
        (["replay", "csail", "--update-iterations", "-1"], "0 (to convergence) or more"),
        (["replay", "csail", "-m", "nope"], "unknown method"),
        (["replay", "nowhere.g2o"], "nowhere.g2o"),
        (["plot", "nowhere.json", "--latency", "-o", "x.png"], "not found"),
    ],
)
def test_cli_replay_bad_input(tmp_path, args, message):
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], out.stderr
    assert list(tmp_path.iterdir()) == []
