"""Tests of the Python API: read, PoseGraph, optimize, Result and the error types.

Uses the small bundled graphs csail, intel and smallgrid3d (fixtures in conftest.py) and tiny graphs built
with ``PoseGraph.from_arrays`` or written as g2o text to ``tmp_path``.
"""

from __future__ import annotations

import json
import pathlib
import re

import numpy as np
import pytest

import loopsieve as ls
from loopsieve import datasets

INFO_SE2 = "1 0 0 1 0 1"
INFO_SE3 = "1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1"
VERTICES_SE2 = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n"
VERTICES_SE3 = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n"
L2_PARAMS = [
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
]


def wrap(angle):
    """Angles wrapped to [-π, π)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def yaw_quaternions(theta):
    """(N, 4) quaternions ``qx qy qz qw`` of rotations by ``theta`` about z."""
    theta = np.asarray(theta, dtype=float)
    zero = np.zeros_like(theta)
    return np.stack([zero, zero, np.sin(theta / 2), np.cos(theta / 2)], axis=1)


def relative_se2(poses, i, j):
    """Pose j in the frame of pose i (rows ``x y θ``), θ wrapped."""
    dx, dy = poses[j, 0] - poses[i, 0], poses[j, 1] - poses[i, 1]
    c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(poses[j, 2] - poses[i, 2])], axis=-1)


# ---------------------------------------------------------------------------------------------- tiny graphs
# A unit square walked counter-clockwise, turning left by 90° at each corner: every edge (odometry 0→1→2→3
# and the loop closure 3→0) measures (1, 0, π/2).
SQUARE = np.array([[0, 0, 0], [1, 0, np.pi / 2], [1, 1, np.pi], [0, 1, -np.pi / 2]], dtype=float)
SQUARE_FROM = np.array([0, 1, 2, 3])
SQUARE_TO = np.array([1, 2, 3, 0])


def square_arrays():
    z = np.tile([1.0, 0.0, np.pi / 2], (4, 1))
    info = np.tile(np.diag([10.0, 10.0, 100.0]), (4, 1, 1))
    return SQUARE.copy(), SQUARE_FROM.copy(), SQUARE_TO.copy(), z, info


def square3d_arrays():
    """The square lifted to z = 0.5 in 3D, rotating about z."""
    poses = np.zeros((4, 7))
    poses[:, :2] = SQUARE[:, :2]
    poses[:, 2] = 0.5
    poses[:, 3:] = yaw_quaternions(SQUARE[:, 2])
    z = np.zeros((4, 7))
    z[:, 0] = 1.0
    z[:, 3:] = yaw_quaternions(np.full(4, np.pi / 2))
    info = np.tile(np.diag([10.0, 10.0, 10.0, 100.0, 100.0, 100.0]), (4, 1, 1))
    return poses, SQUARE_FROM.copy(), SQUARE_TO.copy(), z, info


# ---------------------------------------------------------------------------------------------- read
def test_read_bundled_csail_counts_masks_ids(csail):
    entry = datasets.get("csail")
    assert csail.dim == 2
    assert csail.num_poses == entry.poses == 1045
    assert csail.num_edges == entry.edges == 1172
    assert csail.num_loop_closures == entry.loop_closures == 128
    assert int(csail.is_odometry.sum()) == entry.odometry == 1044
    np.testing.assert_array_equal(csail.ids, np.arange(1045))
    f, t = csail.edge_from, csail.edge_to
    np.testing.assert_array_equal(csail.is_odometry, t == f + 1)
    np.testing.assert_array_equal(csail.is_loop_closure, t != f + 1)
    assert csail.poses.shape == (1045, 3)
    assert csail.measurements.shape == (1172, 3)
    assert csail.information.shape == (1172, 3, 3)
    assert pathlib.Path(csail.source) == entry.path
    assert csail.warnings == ()


def test_read_by_path_equals_read_by_name(csail):
    path = datasets.get("csail").path
    for arg in (path, str(path)):
        g = ls.read(arg)
        assert pathlib.Path(g.source) == path
        assert g.sha256() == csail.sha256()
        np.testing.assert_array_equal(g.poses, csail.poses)


def test_read_keeps_vertex_poses_of_the_file(intel):
    # intel_carlone.g2o starts with VERTEX_SE2 0 0 0 0 / VERTEX_SE2 1 0 0 -0.000642
    assert intel.initialized is False
    assert intel.num_poses == 1228 and intel.num_edges == 1483 and intel.num_loop_closures == 256
    np.testing.assert_array_equal(intel.poses[0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(intel.poses[1], [0.0, 0.0, -0.000642])


def test_edges_only_file_is_initialised_from_odometry(csail):
    assert csail.initialized is True
    odo = csail.is_odometry
    # every odometry edge holds exactly at the composed poses ...
    rel = relative_se2(csail.poses, csail.edge_from[odo], csail.edge_to[odo])
    err = rel - csail.measurements[odo]
    err[:, 2] = wrap(err[:, 2])
    assert np.abs(err).max() < 1e-9
    # ... so a graph of the odometry edges alone has cost ~0, while the loop closures cost a lot
    only_odometry = ls.PoseGraph.from_arrays(
        csail.poses,
        csail.edge_from[odo],
        csail.edge_to[odo],
        csail.measurements[odo],
        csail.information[odo],
        ids=csail.ids,
    )
    assert only_odometry.num_edges == 1044
    assert only_odometry.cost() < 1e-12
    assert csail.cost() > 1e6


def test_arrays_are_copies(csail):
    p = csail.poses
    p[:] = 123.0
    assert not np.any(csail.poses == 123.0)


def test_unknown_bundled_name_points_to_datasets_command():
    with pytest.raises((FileNotFoundError, KeyError)) as info:
        ls.read("no-such-dataset-xyz")
    assert "loopsieve datasets" in str(info.value)


# ---------------------------------------------------------------------------------------------- optimize
def test_optimize_intel_converges(intel, intel_result):
    r = intel_result
    assert r.converged, r.termination
    assert r.cost < 1000
    assert r.iterations < 50
    assert r.initial_cost == pytest.approx(intel.cost(), rel=1e-12)
    assert r.initial_cost > 1e6
    assert r.graph.cost() == pytest.approx(r.cost, rel=1e-9)
    assert r.method == "l2"
    assert r.input is intel
    # the input graph is not modified
    np.testing.assert_array_equal(intel.poses, ls.read("intel").poses)


def test_optimum_is_stable_with_default_tolerances(csail_result):
    r = csail_result
    again = ls.optimize(r.graph)
    assert abs(again.cost - r.cost) <= 1e-9 * r.cost
    # The default stop (relative cost decrease below 1e-10) fires when the χ² changes are at rounding
    # level; on csail that leaves the poses ~1e-8 m from Gauss–Newton's fixed point.
    assert np.abs(again.graph.positions - r.graph.positions).max() < 1e-7
    assert np.abs(wrap(again.graph.poses[:, 2] - r.graph.poses[:, 2])).max() < 1e-7


def test_optimum_is_a_fixed_point_with_tight_tolerances(csail):
    r = ls.optimize(csail, relative_cost_tolerance=0.0)
    assert r.converged, r.termination
    again = ls.optimize(r.graph, relative_cost_tolerance=0.0)
    assert abs(again.cost - r.cost) <= 1e-9 * r.cost
    assert np.abs(again.graph.positions - r.graph.positions).max() < 1e-9
    assert np.abs(wrap(again.graph.poses[:, 2] - r.graph.poses[:, 2])).max() < 1e-9


def test_optimize_is_deterministic(intel_result):
    other = ls.optimize(ls.read("intel"))
    assert np.array_equal(other.poses, intel_result.poses)
    assert other.cost == intel_result.cost
    assert other.iterations == intel_result.iterations


def test_solvers_reach_the_same_optimum(csail, csail_result):
    assert csail_result.params["solver"] == "auto"
    results = {s: ls.optimize(csail, solver=s) for s in ("gn", "lm", "auto")}
    for name, r in results.items():
        assert r.converged, (name, r.termination)
        assert r.params["solver"] == name
        assert abs(r.cost - csail_result.cost) <= 1e-8 * csail_result.cost, name
        np.testing.assert_allclose(r.graph.positions, csail_result.graph.positions, atol=1e-6)
    np.testing.assert_array_equal(results["auto"].poses, csail_result.poses)


def test_unknown_solver_is_a_parameter_error(csail):
    with pytest.raises(ls.ParameterError) as info:
        ls.optimize(csail, solver="newton")
    msg = str(info.value)
    assert "newton" in msg and "gn" in msg and "lm" in msg


def test_unknown_parameter_names_the_valid_ones(csail):
    with pytest.raises(ls.ParameterError) as info:
        ls.optimize(csail, max_iteration=3)
    msg = str(info.value)
    assert "max_iteration" in msg
    for name in L2_PARAMS:
        assert name in msg


def test_unknown_method_is_a_parameter_error(csail):
    with pytest.raises(ls.ParameterError, match="l2"):
        ls.optimize(csail, method="no-such-method")


@pytest.mark.parametrize("n", [3, 10])
def test_fixed_iterations(csail, n):
    # csail converges in 6 iterations: 3 stops early, 10 runs past convergence
    r = ls.optimize(csail, fixed_iterations=True, max_iterations=n)
    assert r.iterations == n
    assert r.params["max_iterations"] == n and r.params["fixed_iterations"] is True


def test_max_iterations_limits_the_solve(intel):
    r = ls.optimize(intel, max_iterations=2)
    assert r.iterations == 2
    assert not r.converged


def test_progress_is_called_once_per_iteration(csail):
    calls = []
    r = ls.optimize(csail, progress=lambda *args: calls.append(args))
    assert len(calls) == r.iterations > 1
    assert [c[0] for c in calls] == list(range(1, r.iterations + 1))
    assert all(len(c) == 4 for c in calls)
    assert calls[0][1] < r.initial_cost
    assert calls[-1][1] == pytest.approx(r.cost, rel=1e-12)


def test_progress_returning_false_stops(csail):
    calls = []

    def stop_after_two(iteration, cost, lam, step):
        calls.append((iteration, cost))
        return iteration < 2

    r = ls.optimize(csail, progress=stop_after_two)
    assert [c[0] for c in calls] == [1, 2]
    assert r.iterations == 2
    assert not r.converged
    assert "stopped" in r.termination
    assert r.cost == pytest.approx(calls[-1][1], rel=1e-12)
    assert r.graph.cost() == pytest.approx(r.cost, rel=1e-9)


def test_progress_returning_none_does_not_stop(csail, csail_result):
    r = ls.optimize(csail, progress=lambda *args: None)
    assert r.iterations == csail_result.iterations
    assert r.converged


# ---------------------------------------------------------------------------------------------- Result
def test_result_to_dict(csail, csail_result):
    d = csail_result.to_dict()
    d = json.loads(json.dumps(d))  # JSON-serialisable
    assert d["method"] == "l2"
    assert d["params"] == {
        "solver": "auto",
        "max_iterations": 100,
        "relative_cost_tolerance": 1e-10,
        "step_tolerance": 1e-10,
        "initial_lambda": 1e-5,
        "fixed_iterations": False,
        "gn_grace_iterations": 10,
        "gn_cycle_steps": 3,
        "prune": True,
        "reuse_factorization": 1e-6,
    }
    assert d["cost"] == csail_result.cost and d["initial_cost"] == csail_result.initial_cost
    assert d["iterations"] == csail_result.iterations and d["converged"] is True
    assert d["dimension"] == 2
    assert d["input_sha256"] == csail.sha256()
    assert d["counts"] == {
        "poses": 1045,
        "edges": 1172,
        "odometry": 1044,
        "loop_closures": 128,
        "known_inliers": 0,
        "priors": 0,
        "accepted_loop_closures": 128,
    }
    t = d["timings_s"]
    parts = ("setup", "linearize", "factorize", "solve")
    for k in (*parts, "total"):
        assert isinstance(t[k], float) and t[k] >= 0.0, k
    assert t["total"] > 0.0
    assert t["total"] >= sum(t[k] for k in parts) * (1 - 1e-9)
    verdicts = d["verdicts"]
    assert len(verdicts) == 128
    lc = np.flatnonzero(csail.is_loop_closure)
    assert [v["index"] for v in verdicts] == lc.tolist()
    for v in verdicts:
        assert v["from"] == csail.edge_from[v["index"]] and v["to"] == csail.edge_to[v["index"]]
        assert v["to"] != v["from"] + 1
        assert v["weight"] == 1.0 and v["accepted"] is True  # l2 accepts everything


def test_result_params_fill_defaults_around_given_ones(csail):
    r = ls.optimize(csail, max_iterations=7, solver="gn")
    assert r.params["max_iterations"] == 7 and r.params["solver"] == "gn"
    assert r.params["step_tolerance"] == 1e-10 and r.params["gn_grace_iterations"] == 10
    assert sorted(r.params) == sorted(L2_PARAMS)


def test_write_json_refuses_to_overwrite(csail_result, tmp_path):
    path = csail_result.write_json(tmp_path / "r.json")
    assert json.loads(path.read_text())["cost"] == csail_result.cost
    with pytest.raises(FileExistsError):
        csail_result.write_json(path)
    csail_result.write_json(path, overwrite=True)


# ---------------------------------------------------------------------------------------------- write / read
def _assert_same_graph(a, b, exact_poses):
    assert (a.dim, a.num_poses, a.num_edges) == (b.dim, b.num_poses, b.num_edges)
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.edge_from, b.edge_from)
    np.testing.assert_array_equal(a.edge_to, b.edge_to)
    if exact_poses:
        assert np.array_equal(a.poses, b.poses)
        assert np.array_equal(a.measurements, b.measurements)
        assert np.array_equal(a.information, b.information)
    else:
        np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.information, b.information, rtol=1e-12, atol=1e-12)
        if a.dim == 2:
            np.testing.assert_allclose(wrap(a.poses[:, 2] - b.poses[:, 2]), 0, atol=1e-12)
        else:  # same rotation: q and -q are equal
            dots = np.abs(np.sum(a.poses[:, 3:] * b.poses[:, 3:], axis=1))
            np.testing.assert_allclose(dots, 1, atol=1e-12)
    assert a.cost() == pytest.approx(b.cost(), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("suffix", ["g2o", "graph"])
def test_round_trip_2d(intel_result, tmp_path, suffix):
    g = intel_result.graph
    path = g.write(tmp_path / f"intel_opt.{suffix}")
    assert path.is_file()
    back = ls.read(path)
    assert back.initialized is False
    _assert_same_graph(back, g, exact_poses=suffix == "g2o")


@pytest.mark.parametrize("suffix", ["g2o", "graph"])
def test_round_trip_3d(smallgrid3d, tmp_path, suffix):
    path = smallgrid3d.write(tmp_path / f"grid.{suffix}")
    text = path.read_text()
    assert ("VERTEX3" in text) == (suffix == "graph")
    back = ls.read(path)
    _assert_same_graph(back, smallgrid3d, exact_poses=suffix == "g2o")


def test_explicit_format_overrides_extension(csail, tmp_path):
    path = csail.write(tmp_path / "csail.txt", format="toro")
    assert path.read_text().startswith("VERTEX2 ")
    _assert_same_graph(ls.read(path, format="toro"), csail, exact_poses=False)


def test_write_refuses_to_overwrite(csail, intel, tmp_path):
    path = csail.write(tmp_path / "g.g2o")
    before = path.read_bytes()
    with pytest.raises(FileExistsError):
        intel.write(path)
    assert path.read_bytes() == before
    intel.write(path, overwrite=True)
    assert ls.read(path).num_poses == intel.num_poses


def test_to_tum(csail_result, tmp_path):
    g = csail_result.graph
    path = tmp_path / "traj.tum"
    text = g.to_tum(path)
    assert path.read_text() == text
    rows = [line.split() for line in text.splitlines()]
    assert len(rows) == g.num_poses
    assert all(len(r) == 8 for r in rows)
    a = np.array(rows, dtype=float)
    np.testing.assert_array_equal(a[:, 0], g.ids)  # default timestamps are the ids
    np.testing.assert_allclose(a[:, 1:3], g.positions, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a[:, 3], 0.0)
    np.testing.assert_array_equal(a[:, 4:6], 0.0)
    np.testing.assert_allclose(np.linalg.norm(a[:, 4:], axis=1), 1, atol=1e-12)
    yaw = 2 * np.arctan2(a[:, 6], a[:, 7])
    np.testing.assert_allclose(wrap(yaw - g.poses[:, 2]), 0, atol=1e-9)
    with pytest.raises(FileExistsError):
        g.to_tum(path)
    stamps = np.arange(g.num_poses) * 0.5
    text2 = g.to_tum(path, timestamps=stamps, overwrite=True)
    np.testing.assert_allclose([float(line.split()[0]) for line in text2.splitlines()], stamps)


# ---------------------------------------------------------------------------------------------- 3D
def test_optimize_3d_smallgrid(smallgrid3d):
    assert smallgrid3d.dim == 3 and smallgrid3d.num_poses == 125 and smallgrid3d.num_edges == 297
    assert smallgrid3d.poses.shape == (125, 7) and smallgrid3d.information.shape == (297, 6, 6)
    r = ls.optimize(smallgrid3d)
    assert r.converged, r.termination
    assert r.initial_cost == pytest.approx(smallgrid3d.cost(), rel=1e-12)
    assert r.cost < 0.01 * r.initial_cost
    assert r.graph.cost() == pytest.approx(r.cost, rel=1e-9)
    np.testing.assert_allclose(np.linalg.norm(r.poses[:, 3:], axis=1), 1.0, atol=1e-12)


def test_prefix_and_with_edges(intel):
    p = intel.prefix(300)
    f, t = intel.edge_index
    keep = (f < 300) & (t < 300)
    assert p.num_poses == 300 and p.num_edges == int(keep.sum())
    assert np.array_equal(p.ids, intel.ids[:300]) and np.array_equal(p.poses, intel.poses[:300])
    assert np.array_equal(p.measurements, intel.measurements[keep])
    assert np.array_equal(p.role_codes, intel.role_codes[keep])
    lc = intel.is_loop_closure
    moved = intel.poses.copy()
    moved[:, 0] += 1.0
    w = intel.with_edges(~lc, poses=moved)
    assert w.num_edges == int((~lc).sum()) and w.num_loop_closures == 0
    assert np.array_equal(w.poses, moved) and np.array_equal(w.ids, intel.ids)
    assert np.array_equal(intel.with_edges(np.ones(intel.num_edges, bool)).information, intel.information)
    for bad in (0, intel.num_poses + 1):
        with pytest.raises(ls.GraphError, match="prefix needs"):
            intel.prefix(bad)
    with pytest.raises(ls.GraphError, match="one bool per edge"):
        intel.with_edges(lc[:-1])


def test_with_information(intel):
    loose = intel.with_information(intel.information * 0.1)
    assert np.array_equal(loose.information, intel.information * 0.1)
    assert np.array_equal(loose.poses, intel.poses) and np.array_equal(loose.role_codes, intel.role_codes)
    assert loose.cost() == pytest.approx(0.1 * intel.cost(), rel=1e-12)
    with pytest.raises(ls.LoopsieveError):
        intel.with_information(intel.information[:-1])


# ---------------------------------------------------------------------------------------------- from_arrays
def test_from_arrays_2d_square_with_loop_closure():
    poses, f, t, z, info = square_arrays()
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert (g.dim, g.num_poses, g.num_edges, g.num_loop_closures) == (2, 4, 4, 1)
    np.testing.assert_array_equal(g.is_odometry, [True, True, True, False])
    assert g.cost() < 1e-20  # the square satisfies every edge
    # start from a distorted square: the optimum is the square again, with pose 0 anchored
    start = poses.copy()
    start[1:] += [[0.2, -0.1, 0.1], [-0.15, 0.2, -0.2], [0.1, 0.1, 0.15]]
    noisy = g.with_poses(start)
    assert noisy.cost() > 1.0
    r = ls.optimize(noisy)
    assert r.converged, r.termination
    assert r.cost < 1e-12
    np.testing.assert_allclose(r.poses[:, :2], poses[:, :2], atol=1e-6)
    np.testing.assert_allclose(wrap(r.poses[:, 2] - poses[:, 2]), 0, atol=1e-6)
    assert [v["from"] for v in r.verdicts()] == [3] and r.verdicts()[0]["to"] == 0


def test_from_arrays_ids_in_any_order():
    poses, f, t, z, info = square_arrays()
    ids = np.array([10, 11, 12, 13])
    g = ls.PoseGraph.from_arrays(poses[::-1], f + 10, t + 10, z, info, ids=ids[::-1])
    np.testing.assert_array_equal(g.ids, ids)
    np.testing.assert_array_equal(g.poses, poses)  # rows follow the sorted ids
    assert g.cost() < 1e-20


def test_from_arrays_3d_square_with_loop_closure():
    poses, f, t, z, info = square3d_arrays()
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert (g.dim, g.num_poses, g.num_edges, g.num_loop_closures) == (3, 4, 4, 1)
    assert g.cost() < 1e-20
    start = poses.copy()
    start[1:, :3] += [[0.1, -0.1, 0.05], [-0.1, 0.1, -0.1], [0.05, 0.1, 0.1]]
    tilt = np.array([np.sin(0.1), 0.0, 0.0, np.cos(0.1)])  # 0.2 rad about x
    for k in (1, 2, 3):  # q ⊗ tilt
        x1, y1, z1, w1 = start[k, 3:]
        x2, y2, z2, w2 = tilt
        start[k, 3:] = [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ]
    noisy = g.with_poses(start)
    assert noisy.cost() > 1.0
    r = ls.optimize(noisy)
    assert r.converged, r.termination
    assert r.cost < 1e-12
    np.testing.assert_allclose(r.poses[:, :3], poses[:, :3], atol=1e-6)
    dots = np.abs(np.sum(r.poses[:, 3:] * poses[:, 3:], axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)


def _bad_shapes():
    poses, f, t, z, info = square_arrays()
    return {
        "poses width 4": (np.zeros((4, 4)), f, t, z, info),
        "poses 1-D": (np.zeros(3), f, t, z, info),
        "measurements width": (poses, f, t, z[:, :2], info),
        "information size": (poses, f, t, z, info[:, :2, :2]),
        "edge_to length": (poses, f, t[:3], z, info),
        "3D measurements for 2D poses": (poses, f, t, np.zeros((4, 7)), info),
    }


@pytest.mark.parametrize("case", list(_bad_shapes()))
def test_from_arrays_wrong_shapes_are_graph_errors(case):
    with pytest.raises(ls.GraphError, match="shape"):
        ls.PoseGraph.from_arrays(*_bad_shapes()[case])


def test_from_arrays_edge_to_missing_vertex():
    poses, f, t, z, info = square_arrays()
    t[3] = 7
    with pytest.raises(ls.GraphError) as e:
        ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert re.search(r"\b7\b", str(e.value)) and "does not exist" in str(e.value)


@pytest.mark.parametrize("kind", ["negative diagonal", "asymmetric", "zero", "nan"])
def test_from_arrays_information_must_be_spd(kind):
    poses, f, t, z, info = square_arrays()
    if kind == "negative diagonal":
        info[2, 1, 1] = -1.0
    elif kind == "asymmetric":
        info[2, 0, 1] = 5.0
    elif kind == "zero":
        info[2] = 0.0
    else:
        info[2, 2, 2] = np.nan
    with pytest.raises(ls.GraphError) as e:
        ls.PoseGraph.from_arrays(poses, f, t, z, info)
    msg = str(e.value)
    assert "positive definite" in msg and "edge 2" in msg


def test_from_arrays_duplicate_ids():
    poses, f, t, z, info = square_arrays()
    with pytest.raises(ls.GraphError, match=r"duplicate vertex id 1\b"):
        ls.PoseGraph.from_arrays(poses, f, t, z, info, ids=np.array([0, 1, 1, 3]))


def test_from_arrays_edge_of_one_vertex_is_a_prior():
    """An edge from a vertex to itself is a prior (its absolute pose), never a loop closure."""
    poses, f, t, z, info = square_arrays()
    t[3] = 3
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert g.roles[3] == "prior" and g.num_priors == 1 and g.num_loop_closures == 0
    roles = np.array(["odometry", "odometry", "odometry", "loop_closure"])
    with pytest.raises(ls.GraphError, match=r"edge 3 .* is a prior"):
        ls.PoseGraph.from_arrays(poses, f, t, z, info, roles=roles)


def test_from_arrays_non_finite_values():
    poses, f, t, z, info = square_arrays()
    z[0, 0] = np.inf
    with pytest.raises(ls.GraphError, match="NaN or infinite"):
        ls.PoseGraph.from_arrays(poses, f, t, z, info)


@pytest.mark.parametrize("where", ["poses", "measurements"])
def test_from_arrays_zero_quaternion(where):
    poses, f, t, z, info = square3d_arrays()
    (poses if where == "poses" else z)[2, 3:] = 0.0
    with pytest.raises(ls.GraphError, match="zero-norm quaternion") as e:
        ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert "row 2" in str(e.value)


def test_from_arrays_unknown_fixed_vertex():
    poses, f, t, z, info = square_arrays()
    with pytest.raises(ls.GraphError) as e:
        ls.PoseGraph.from_arrays(poses, f, t, z, info, fixed=np.array([9]))
    msg = str(e.value)
    assert re.search(r"\b9\b", msg) and "fixed" in msg
    assert not msg.startswith("edge"), f"a fixed id is not an edge: {msg!r}"


def test_from_arrays_fixed_vertex_is_kept():
    poses, f, t, z, info = square_arrays()
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info, fixed=np.array([2]))
    np.testing.assert_array_equal(g.fixed, [2])
    start = poses.copy()
    start[[0, 1, 3]] += 0.1
    r = ls.optimize(g.with_poses(start))
    np.testing.assert_array_equal(r.poses[2], poses[2])  # the FIX vertex does not move


@pytest.mark.parametrize("vertex_id", [4, 42])
def test_disconnected_vertex_is_a_solver_error_naming_it(vertex_id):
    poses, f, t, z, info = square_arrays()
    poses = np.vstack([poses, [[5.0, 5.0, 0.0]]])
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info, ids=np.array([0, 1, 2, 3, vertex_id]))
    with pytest.raises(ls.SolverError) as e:
        ls.optimize(g)
    assert re.search(rf"\bvertex {vertex_id}\b", str(e.value)), str(e.value)


def test_error_hierarchy():
    for cls in (ls.ParseError, ls.GraphError, ls.SolverError, ls.ParameterError):
        assert issubclass(cls, ls.LoopsieveError)
    assert issubclass(ls.LoopsieveError, ValueError)


# ---------------------------------------------------------------------------------------------- parse errors
BAD_G2O = {
    # name: (text, line number, words the message must contain)
    "unknown_tag": (VERTICES_SE2 + "FOO 1 2 3\n", 3, ["unknown tag FOO"]),
    "non_numeric": (VERTICES_SE2 + f"EDGE_SE2 0 1 1 abc 0 {INFO_SE2}\n", 3, ["abc", "not a number"]),
    "field_count": (VERTICES_SE2 + "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", 3, ["expected 11 fields", "got 10"]),
    "nan": ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 nan 0 0\n", 2, ["nan", "not finite"]),
    "duplicate_vertex": (VERTICES_SE2 + "# comment\nVERTEX_SE2 1 2 0 0\n", 4, ["duplicate vertex id 1"]),
    "missing_vertex": (VERTICES_SE2 + f"EDGE_SE2 0 5 1 0 0 {INFO_SE2}\n", 3, ["vertex 5"]),
    "not_spd": (VERTICES_SE2 + "EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n", 3, ["positive definite"]),
    "zero_quaternion_edge": (
        VERTICES_SE3 + f"EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 0 {INFO_SE3}\n",
        3,
        ["quaternion", "zero"],
    ),
    "zero_quaternion_vertex": (
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 0\n",
        2,
        ["quaternion", "zero"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_G2O))
def test_parse_errors_name_file_and_line(write_text, case):
    text, line, words = BAD_G2O[case]
    path = write_text(f"bad_{case}.g2o", text)
    with pytest.raises(ls.ParseError) as e:
        ls.read(path)
    msg = str(e.value)
    assert f"bad_{case}.g2o:{line}:" in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_valid_small_files_read(write_text):
    g2 = ls.read(write_text("ok2.g2o", VERTICES_SE2 + f"EDGE_SE2 0 1 1 0 0 {INFO_SE2}\n"))
    assert (g2.dim, g2.num_poses, g2.num_edges) == (2, 2, 1)
    assert g2.cost() == 0.0
    g3 = ls.read(write_text("ok3.g2o", VERTICES_SE3 + f"EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 {INFO_SE3}\n"))
    assert (g3.dim, g3.num_poses, g3.num_edges) == (3, 2, 1)
    assert g3.cost() == pytest.approx(0.0, abs=1e-20)


def test_skip_unknown_turns_unknown_tag_into_warning(write_text):
    path = write_text("extra.g2o", VERTICES_SE2 + "FOO 1 2 3\n" + f"EDGE_SE2 0 1 1 0 0 {INFO_SE2}\n")
    with pytest.raises(ls.ParseError):
        ls.read(path)
    g = ls.read(path, skip_unknown=True)
    assert (g.num_poses, g.num_edges) == (2, 1)
    assert len(g.warnings) == 1
    assert "extra.g2o:3:" in g.warnings[0] and "FOO" in g.warnings[0]


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        ls.read("/nonexistent/dir/graph.g2o")


# ---------------------------------------------------------------------------------------------- review fixes
def test_from_arrays_normalises_huge_quaternions_without_overflow():
    poses, f, t, z, info = square3d_arrays()
    poses[1, 3:] = [1e200, 0.0, 0.0, 1e200]
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert np.allclose(g.poses[1, 3:], [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])
    assert np.isfinite(g.cost())


def test_from_arrays_symmetrises_rounding_asymmetry_and_rejects_real_asymmetry():
    poses, f, t, z, info = square_arrays()
    info = info.copy()
    info[0, 0, 1] += 1e-12
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info)
    assert np.array_equal(g.information[0], g.information[0].T)
    info[0, 0, 1] += 0.5
    with pytest.raises(ls.GraphError, match="symmetric positive definite"):
        ls.PoseGraph.from_arrays(poses, f, t, z, info)


def test_from_arrays_refuses_ids_beyond_2_pow_53_and_dedups_fixed():
    poses, f, t, z, info = square_arrays()
    ids = np.arange(len(poses), dtype=np.int64)
    g = ls.PoseGraph.from_arrays(poses, f, t, z, info, ids=ids, fixed=np.array([0, 0]))
    assert g.fixed.tolist() == [0]
    big = ids.copy()
    big[-1] = 2**62
    with pytest.raises(ls.GraphError, match="2\\^53"):
        ls.PoseGraph.from_arrays(poses, big[f], big[t], z, info, ids=big)


@pytest.mark.parametrize(
    "dataset, outliers, flops",
    [("city10000", 10, (1e10, 2e10)), ("sphere2500", 20, (3e9, 1e10))],
)
def test_threads_change_the_time_not_the_result(dataset, outliers, flops):
    """A factorisation above the parallel threshold (3e9 estimated operations: city10000 with 10 %
    random outliers ≈ 1.2e10, sphere2500 with 20 % ≈ 8e9, one thread before the threshold moved
    down from 1e10) runs on the threads asked for, and gives the one-thread result bit for bit."""
    g, _ = ls.inject(ls.read(dataset), scheme="random", outliers=outliers, seed=1)
    before = ls.threads()
    try:
        runs = []
        for n in (1, 2):
            ls.set_threads(n)
            assert ls.threads() == n
            runs.append(ls.optimize(g, "l2", max_iterations=2))
    finally:
        ls.set_threads(before)
    one, two = runs
    assert flops[0] <= one.system["factor_flops_peak"] < flops[1]
    assert (one.system["factor_threads"], two.system["factor_threads"]) == (1, 2)
    assert np.array_equal(one.graph.poses, two.graph.poses) and one.cost == two.cost
    assert two.to_dict()["host"]["threads"] == 2
    # small factorisations stay on one thread whatever is asked
    ls.set_threads(2)
    try:
        assert ls.optimize(ls.read("csail"), "l2").system["factor_threads"] == 1
    finally:
        ls.set_threads(before)


def test_a_clean_graph_splits_its_factorisation_over_the_threads_with_the_same_result():
    """sphere2500 and garage (factorisations of 2e7–4e8 estimated operations) run ours on a split
    of the elimination tree with 2 threads, and give the one-thread poses, cost and iterations bit
    for bit."""
    before = ls.threads()
    try:
        for name in ("sphere2500", "garage"):
            g = ls.read(name)
            runs = []
            for n in (1, 2):
                ls.set_threads(n)
                runs.append(ls.optimize(g, "l2"))
            one, two = runs
            assert 1e7 <= one.system["factor_flops_peak"] < 1e9
            assert (one.system["factor_threads"], two.system["factor_threads"]) == (1, 2), name
            assert np.array_equal(one.graph.poses, two.graph.poses) and one.cost == two.cost
            assert one.iterations == two.iterations
    finally:
        ls.set_threads(before)


def test_cps_plus_second_opinions_on_threads_give_the_sequential_answer():
    """With 2 threads cps+'s second opinions run beside cps; the answer is the one-thread answer bit
    for bit, where sc is needed (intel, 30 % riSAM-style: cps's and dcs's verified answers differ in
    101 loop closures) and where it is not (intel, 10 % random: they agree; csail: they differ in 2,
    within ``agree_within``; sc is stopped and dropped)."""

    def without_times(r):
        d = r.to_dict()
        for k in ("timings_s", "stage_timings_s", "host"):
            d.pop(k, None)
        return d, list(r.to_dict()["stage_timings_s"])

    before = ls.threads()
    try:
        for name, scheme, pct, sc in (
            ("intel", "risam", 30, True),
            ("intel", "random", 10, False),
            ("csail", "random", 10, False),
        ):
            g, _ = ls.inject(ls.read(name), scheme=scheme, outliers=pct, seed=1)
            runs = []
            for n in (1, 2):
                ls.set_threads(n)
                runs.append(without_times(ls.optimize(g, "cps+")))
            (one, stages), (two, stages2) = runs
            assert one == two, name
            assert stages == stages2 and ("second opinion (sc)" in stages) == sc, (name, stages)
            names = [a["name"] for a in one["verification"]["answers"]]
            # (PCM's opinion with sc: both graphs have at most `pcm_opinion` loop closures)
            assert names == (["cps", "dcs", "sc", "pcm"] if sc else ["cps", "dcs"]), name
    finally:
        ls.set_threads(before)


def test_threads_setting_is_checked_and_read_from_the_environment():
    import subprocess
    import sys

    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            ls.set_threads(bad)
    code = "import loopsieve as ls; print(ls.threads())"
    env = {**__import__("os").environ, "LOOPSIEVE_THREADS": "3"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "3"


def test_chord_steps_save_factorisations_at_the_same_optimum():
    """`reuse_factorization` (default 1e-6): the last, confirming Gauss–Newton step reuses the
    factor — fewer factorisations than linearisations, the optimum of factorising every time to
    2e-7 m, the same cost to 1e-12; 0 factorises every iteration; negative is refused."""
    g = ls.read("manhattan")
    chord = ls.optimize(g, "l2")
    fresh = ls.optimize(g, "l2", reuse_factorization=0.0)
    assert chord.params["reuse_factorization"] == 1e-6
    assert fresh.system["factorizations"] == fresh.iterations
    assert chord.system["factorizations"] < chord.iterations
    assert np.abs(chord.graph.poses - fresh.graph.poses).max() < 2e-7
    assert abs(chord.cost - fresh.cost) <= 1e-12 * fresh.cost
    # switches (scalar variables) always factorise
    sc = ls.optimize(ls.read("intel-vertigo"), "sc")
    assert sc.system["factorizations"] >= sc.iterations
    with pytest.raises(ValueError, match="reuse_factorization"):
        ls.optimize(g, "l2", reuse_factorization=-1.0)
