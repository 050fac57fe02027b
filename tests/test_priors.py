"""Priors (g2o's unary edges: a vertex's absolute pose or position) end to end.

Graphs with priors are written as g2o text, read, optimised by ``l2`` and compared with GTSAM's
Levenberg–Marquardt on the same factors: GTSAM gets loopsieve's exact (g2o's) errors as custom factors
— between-edges, pose priors ``err(Z⁻¹·X)`` — and its own ``GPSFactor`` for 3D position priors, so both
minimise one cost and the optima must coincide. Without ``FIX`` lines the priors fix the gauge: no
vertex is held (holding the first one would move the optimum away from GTSAM's).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import pytest

import loopsieve as ls
from loopsieve.optimize import method_names

gtsam = pytest.importorskip("gtsam")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import gtsam_peer  # noqa: E402


def _num(v: float) -> str:
    return repr(float(v))


def _upper(m: np.ndarray) -> str:
    d = len(m)
    return " ".join(_num(m[r, c]) for r in range(d) for c in range(r, d))


def _rows3(p) -> list[float]:
    q = p.rotation().toQuaternion()
    t = p.translation()
    v = np.array([q.x(), q.y(), q.z(), q.w()])
    v = v / np.linalg.norm(v) * (-1.0 if q.w() < 0 else 1.0)  # unit (kept as read), w ≥ 0 (as written)
    return [t[0], t[1], t[2], *v]


def _graph_text(dim: int, ids, priors: str, seed: int) -> str:
    """Two noisy laps of a circle (24 poses a lap), odometry and loop closures between the laps, with
    vertex ids ``ids`` and the prior lines ``priors(truth)`` appended; no FIX line. The initial guess is
    dead reckoning from the origin, away from where the priors put the trajectory."""
    rng = np.random.default_rng(seed)
    n = len(ids)
    lines = []
    if dim == 2:
        step = gtsam.Pose2(1.0, 0.0, 2 * np.pi / 24)
        truth = [gtsam.Pose2(5.0, -3.0, 0.4)]
        for _ in range(n - 1):
            truth.append(truth[-1].compose(step))

        def noisy(p, s):
            return p.compose(gtsam.Pose2(*(rng.normal(0, s, 3))))

        def row(p):
            return [p.x(), p.y(), p.theta()]

        vtag, etag = "VERTEX_SE2", "EDGE_SE2"
        odo_info = np.diag([400.0, 400.0, 2000.0])
        lc_info = np.array([[100.0, 5.0, 1.0], [5.0, 120.0, -2.0], [1.0, -2.0, 800.0]])
    else:
        step = gtsam.Pose3(gtsam.Rot3.Ypr(2 * np.pi / 24, 0.02, -0.01), gtsam.Point3(1.0, 0.0, 0.05))
        truth = [gtsam.Pose3(gtsam.Rot3.Ypr(0.4, 0.1, -0.2), gtsam.Point3(5.0, -3.0, 2.0))]
        for _ in range(n - 1):
            truth.append(truth[-1].compose(step))

        def noisy(p, s):
            return p.compose(gtsam.Pose3.Expmap(rng.normal(0, s, 6)))

        row = _rows3
        vtag, etag = "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT"
        odo_info = np.diag([400.0, 400.0, 400.0, 4000.0, 4000.0, 4000.0])
        lc_info = np.diag([100.0, 120.0, 90.0, 800.0, 700.0, 900.0])
        lc_info[0, 1] = lc_info[1, 0] = 5.0
    odometry = [noisy(truth[k].between(truth[k + 1]), 0.02) for k in range(n - 1)]
    guess = [truth[0].between(truth[0])]  # identity: the first pose at the origin
    for z in odometry:
        guess.append(guess[-1].compose(z))
    for k in range(n):
        lines.append(f"{vtag} {ids[k]} " + " ".join(_num(v) for v in row(guess[k])))
    for k, z in enumerate(odometry):
        lines.append(
            f"{etag} {ids[k]} {ids[k + 1]} " + " ".join(_num(v) for v in row(z)) + " " + _upper(odo_info)
        )
    for k in range(24, n, 3):
        z = noisy(truth[k].between(truth[k - 24]), 0.02)
        lines.append(
            f"{etag} {ids[k]} {ids[k - 24]} " + " ".join(_num(v) for v in row(z)) + " " + _upper(lc_info)
        )
    lines.extend(priors(truth, rng))
    return "\n".join(lines) + "\n"


def _pose_prior_lines_2d(ids):
    def make(truth, rng):
        p = truth[30].compose(gtsam.Pose2(*(rng.normal(0, 0.05, 3))))
        info = np.array([[50.0, 2.0, 0.5], [2.0, 60.0, 0.0], [0.5, 0.0, 300.0]])
        return [f"EDGE_PRIOR_SE2 {ids[30]} {_num(p.x())} {_num(p.y())} {_num(p.theta())} {_upper(info)}"]

    return make


def _gps_lines_2d(ids, vertices):
    def make(truth, rng):
        out = []
        for v in vertices:
            x, y = truth[v].x() + rng.normal(0, 0.1), truth[v].y() + rng.normal(0, 0.1)
            out.append(f"EDGE_PRIOR_SE2_XY {ids[v]} {_num(x)} {_num(y)} 25.0 3.0 30.0")
        return out

    return make


def _lines_3d(ids):
    def make(truth, rng):
        p = truth[20].compose(gtsam.Pose3.Expmap(rng.normal(0, 0.03, 6)))
        info = np.diag([50.0, 60.0, 70.0, 300.0, 350.0, 400.0])
        info[0, 4] = info[4, 0] = 3.0
        out = [
            "PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1",
            f"EDGE_SE3_PRIOR {ids[20]} 0 " + " ".join(_num(v) for v in _rows3(p)) + " " + _upper(info),
        ]
        for v in (3, 33, 45):
            t = truth[v].translation() + rng.normal(0, 0.1, 3)
            out.append(
                f"EDGE_SE3_XYZ_PRIOR {ids[v]} 0 {_num(t[0])} {_num(t[1])} {_num(t[2])} "
                "25.0 1.0 0.0 30.0 0.0 20.0"
            )
        return out

    return make


# ---- GTSAM with loopsieve's exact errors ---------------------------------------------------------


def _rot2(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _between2(f, t, z, info):
    zx, zy, zt = (float(v) for v in z)
    rz_t = _rot2(zt).T

    def error(this, values, jacobians):
        xi, xj = values.atPose2(this.keys()[0]), values.atPose2(this.keys()[1])
        ri_t = _rot2(xi.theta()).T
        a = ri_t @ np.array([xj.x() - xi.x(), xj.y() - xi.y()])
        et = rz_t @ (a - np.array([zx, zy]))
        eth = _wrap(xj.theta() - xi.theta() - zt)
        if jacobians is not None:
            jf = np.zeros((3, 3))
            jf[0:2, 0:2] = -rz_t
            jf[0:2, 2] = -(rz_t @ np.array([-a[1], a[0]]))
            jf[2, 2] = -1.0
            jt = np.zeros((3, 3))
            jt[0:2, 0:2] = _rot2(xj.theta() - xi.theta() - zt)
            jt[2, 2] = 1.0
            jacobians[0], jacobians[1] = jf, jt
        return np.array([et[0], et[1], eth])

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Information(info), [int(f), int(t)], error)


def _prior2(v, z, info):
    zx, zy, zt = (float(v) for v in z)
    rz_t = _rot2(zt).T

    def error(this, values, jacobians):
        x = values.atPose2(this.keys()[0])
        et = rz_t @ np.array([x.x() - zx, x.y() - zy])
        if jacobians is not None:
            j = np.zeros((3, 3))
            j[0:2, 0:2] = _rot2(x.theta() - zt)
            j[2, 2] = 1.0
            jacobians[0] = j
        return np.array([et[0], et[1], _wrap(x.theta() - zt)])

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Information(info), [int(v)], error)


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _prior3(v, z, info):
    """Pose prior with loopsieve's error ``(R_zᵀ(t − t_z), vec(q_z⁻¹ q))`` (w ≥ 0), Jacobian columns in
    GTSAM's tangent order (ω, v)."""
    zinv = z.inverse()
    rz_t = z.rotation().matrix().T
    tz = z.translation()

    def error(this, values, jacobians):
        x = values.atPose3(this.keys()[0])
        e = zinv.compose(x)
        q = e.rotation().toQuaternion()
        w, vec = q.w(), np.array([q.x(), q.y(), q.z()])
        if w < 0:
            w, vec = -w, -vec
        if jacobians is not None:
            j = np.zeros((6, 6))
            j[0:3, 3:6] = e.rotation().matrix()
            j[3:6, 0:3] = 0.5 * (w * np.eye(3) + _skew(vec))
            jacobians[0] = j
        return np.concatenate([rz_t @ (x.translation() - tz), vec])

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Information(info), [int(v)], error)


def gtsam_optimum(g: ls.PoseGraph) -> np.ndarray:
    """GTSAM's LM optimum of ``g``'s factors (no extra prior: the graph's priors fix the gauge)."""
    fg = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    make = gtsam_peer._pose2 if g.dim == 2 else gtsam_peer._pose3
    for k, row in enumerate(g.poses):  # GTSAM's keys are unsigned: rows, not (negative) ids
        values.insert(k, make(row))
    fi, ti = g.edge_index
    for f, t, z, info, prior, origin in zip(fi, ti, g.measurements, g.information, g.is_prior, g.origins):
        d = g.dim
        if not prior:
            fg.add(_between2(f, t, z, info) if d == 2 else gtsam_peer._g2o_se3_factor(f, t, make(z), info))
        elif origin == "position_prior":
            block = info[:d, :d]
            if d == 2:
                fg.add(gtsam_peer.position_prior2(f, z, block))
            else:
                noise = gtsam.noiseModel.Gaussian.Information(block)
                fg.add(gtsam.GPSFactor(int(f), gtsam.Point3(*z[:3]), noise))
        else:
            fg.add(_prior2(f, z, info) if d == 2 else _prior3(f, make(z), info))
    result, iterations, note = gtsam_peer.optimize_built(fg, values, "lm", 200, 1e-14)
    assert iterations >= 0, note
    rows = []
    for k in range(g.num_poses):
        if g.dim == 2:
            p = result.atPose2(k)
            rows.append([p.x(), p.y(), p.theta()])
        else:
            rows.append(_rows3(result.atPose3(k)))
    return np.asarray(rows)


CASES = {
    # a pose prior on vertex 30 and no FIX; ids with gaps and an offset
    "2d-pose-prior": (2, [1000 + 3 * k for k in range(48)], lambda ids: _pose_prior_lines_2d(ids)),
    # GPS-like position priors on several vertices, nothing else fixes the gauge
    "2d-position-priors": (2, list(range(48)), lambda ids: _gps_lines_2d(ids, [2, 17, 29, 41])),
    # 3D: a pose prior and position priors, negative ids with gaps
    "3d-priors": (3, [-200 + 2 * k for k in range(48)], lambda ids: _lines_3d(ids)),
}


def _case(tmp_path, name: str, seed: int = 3) -> ls.PoseGraph:
    dim, ids, lines = CASES[name]
    path = tmp_path / f"{name}.g2o"
    path.write_text(_graph_text(dim, ids, lines(ids), seed))
    return ls.read(path)


@pytest.mark.parametrize("name", sorted(CASES))
def test_l2_with_priors_is_gtsams_optimum(tmp_path, name):
    g = _case(tmp_path, name)
    assert g.num_priors >= 1 and len(g.fixed) == 0
    r = ls.optimize(g, "l2", max_iterations=200)
    assert r.converged, r.termination
    ours = r.graph.poses
    theirs = gtsam_optimum(g)
    ext = r.graph.extent
    assert np.abs(theirs[:, : g.dim] - ours[:, : g.dim]).max() < 1e-6 * ext
    if g.dim == 2:
        assert np.abs(np.angle(np.exp(1j * (theirs[:, 2] - ours[:, 2])))).max() < 1e-6
    else:
        dots = np.abs(np.sum(theirs[:, 3:] * ours[:, 3:], axis=1))
        assert (1 - dots).max() < 1e-11
    # the same cost at both optima (ours χ², to 1e-9 relative)
    assert g.with_poses(theirs).cost() == pytest.approx(r.cost, rel=1e-9)
    # nothing was held: the first vertex moved from its initial guess (the origin) to where the
    # priors put it, and the trajectory is far from dead reckoning
    assert np.abs(ours[0, : g.dim] - g.poses[0, : g.dim]).max() > 1.0


def test_holding_the_first_vertex_would_give_another_optimum(tmp_path):
    """With the first vertex held (a FIX line) the priors fight the anchor: a different optimum, which is
    why priors without FIX lines hold nothing."""
    g = _case(tmp_path, "2d-pose-prior")
    fixed = ls.PoseGraph.from_arrays(
        g.poses, g.edge_from, g.edge_to, g.measurements, g.information, ids=g.ids, fixed=g.ids[:1]
    )
    a, b = ls.optimize(g), ls.optimize(fixed)
    assert np.abs(a.graph.positions - b.graph.positions).max() > 1.0
    assert np.array_equal(b.graph.poses[0], g.poses[0])


@pytest.mark.parametrize("name", sorted(CASES))
def test_write_read_round_trip_is_exact(tmp_path, name):
    g = _case(tmp_path, name)
    text = g.to_string()
    # every line back under its tag, with every number as read (Rust's and Python's shortest forms of a
    # number may differ in spelling, e.g. `0` and `0.0`)
    written = [ln.split() for ln in text.splitlines()]
    given = [ln.split() for ln in (tmp_path / f"{name}.g2o").read_text().splitlines()]
    assert sorted(w[0] for w in written) == sorted(w[0] for w in given)
    key = lambda w: (w[0], [float(v) for v in w[1:]])  # noqa: E731
    assert sorted(map(key, written)) == sorted(map(key, given))
    out = g.write(tmp_path / "back.g2o")
    back = ls.read(out)
    for a in (
        "ids",
        "poses",
        "edge_from",
        "edge_to",
        "measurements",
        "information",
        "role_codes",
        "origin_codes",
    ):
        assert np.array_equal(getattr(back, a), getattr(g, a)), a
    with pytest.raises(ls.LoopsieveError, match="TORO has no prior"):
        g.to_string("toro")


@pytest.mark.parametrize("name", ["2d-position-priors", "3d-priors"])
def test_every_method_keeps_priors_with_outliers(tmp_path, name):
    g = _case(tmp_path, name)
    bad, _ = ls.inject(g, scheme="random", outliers="30%", seed=4, sigma_xy=5.0)
    assert bad.num_priors == g.num_priors
    assert np.array_equal(bad.is_prior[: g.num_edges], g.is_prior)
    assert bad.num_loop_closures > g.num_loop_closures
    priors = np.flatnonzero(bad.is_prior)
    for m in method_names():
        r = ls.optimize(bad, m)
        assert r.accepted[priors].all(), m
        assert (r.weights[priors] == 1.0).all(), m
        verdicts = r.verdicts()
        assert len(verdicts) == bad.num_loop_closures, m
        assert not set(priors) & {v["index"] for v in verdicts}, m
        assert r.to_dict()["counts"]["priors"] == g.num_priors


def test_roles_arrays_and_summary(tmp_path):
    g = _case(tmp_path, "2d-position-priors")
    assert "prior" in ls.graph.ROLES and ls.graph.ROLES.index("prior") == 3
    assert (g.roles[g.is_prior] == "prior").all()
    assert np.array_equal(g.edge_from[g.is_prior], g.edge_to[g.is_prior])
    assert set(g.origins[g.is_prior]) == {"position_prior"}
    s = g.summary()
    assert s["priors"] == 4 and s["loop_closures"] == g.num_loop_closures
    assert s["odometry"] + s["loop_closures"] + s["priors"] == s["edges"]
    # from_arrays: an edge of one vertex is a prior, by the rule or by name
    rebuilt = ls.PoseGraph.from_arrays(
        g.poses, g.edge_from, g.edge_to, g.measurements, g.information, ids=g.ids, roles=g.roles
    )
    assert np.array_equal(rebuilt.role_codes, g.role_codes)
    assert np.array_equal(rebuilt.origin_codes, g.origin_codes)
    assert rebuilt.to_string() == g.to_string()
    by_rule = ls.PoseGraph.from_arrays(
        g.poses, g.edge_from, g.edge_to, g.measurements, g.information, ids=g.ids
    )
    assert np.array_equal(by_rule.role_codes, g.role_codes)
    # a prior cannot be given another role, nor a binary edge the role prior
    roles = g.roles.copy()
    k = int(np.flatnonzero(g.is_prior)[0])
    roles[k] = "known_inlier"
    with pytest.raises(ls.GraphError, match="is a prior"):
        g.with_roles(roles)
    roles = g.roles.copy()
    roles[0] = "prior"
    with pytest.raises(ls.GraphError, match="cannot be a prior"):
        g.with_roles(roles)
    assert np.array_equal(g.with_roles(g.role_codes).role_codes, g.role_codes)
    # clean keeps every prior, even two on one vertex
    twice = ls.PoseGraph.from_arrays(
        g.poses,
        np.concatenate([g.edge_from, g.edge_from[k : k + 1]]),
        np.concatenate([g.edge_to, g.edge_to[k : k + 1]]),
        np.concatenate([g.measurements, g.measurements[k : k + 1]]),
        np.concatenate([g.information, g.information[k : k + 1]]),
        ids=g.ids,
    )
    cleaned, removed = ls.clean(twice)
    assert removed == 0 and cleaned.num_priors == 5
    # a position prior's information must have an SPD translation block and nothing rotational
    info = g.information.copy()
    info[k] = 0.0
    with pytest.raises(ls.GraphError, match=f"edge {k} \\(a prior on vertex"):
        ls.PoseGraph.from_arrays(g.poses, g.edge_from, g.edge_to, g.measurements, info, ids=g.ids)
    info = g.information.copy()
    info[k, 2, 2] = 1.0  # rotational information, though the rotation is the identity: a pose prior
    as_pose = ls.PoseGraph.from_arrays(g.poses, g.edge_from, g.edge_to, g.measurements, info, ids=g.ids)
    assert as_pose.origins[k] == "pose_prior"


def test_info_counts_priors(tmp_path):
    from typer.testing import CliRunner

    from loopsieve.cli import app

    g = _case(tmp_path, "3d-priors")
    res = CliRunner().invoke(app, ["info", str(tmp_path / "3d-priors.g2o"), "--json", "-"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output)
    assert s["priors"] == 4 == g.num_priors
    assert s["loop_closures"] == g.num_loop_closures
    assert s["switchable_edges"] == 0 and s["max_mixture_edges"] == 0


def test_gtsam_peer_builds_graphs_with_priors(tmp_path):
    """The benchmarks' GTSAM peer gives priors to GTSAM as its own prior factors and adds no prior on
    pose 0 then; its optimum (GTSAM's own error) is ours to second order."""
    g = _case(tmp_path, "2d-position-priors")
    fg, _ = gtsam_peer.build(g)
    assert fg.size() == g.num_edges
    poses, _, iterations, _, note = gtsam_peer.optimize(g, "lm", 100)
    assert iterations >= 0, note
    r = ls.optimize(g)
    assert np.abs(poses[:, :2] - r.graph.positions).max() < 1e-4 * r.graph.extent


def test_cli_refuses_toro_output_for_priors_before_any_work(tmp_path):
    from typer.testing import CliRunner

    from loopsieve import cli

    _case(tmp_path, "2d-pose-prior")
    src = str(tmp_path / "2d-pose-prior.g2o")
    runner = CliRunner()
    for args in (
        ["convert", src, str(tmp_path / "out.graph")],
        ["optimize", src, "-o", str(tmp_path / "out.graph")],
        ["clean", src, "-o", str(tmp_path / "out.graph")],
        ["inject", src, "-o", str(tmp_path / "out.graph"), "--seed", "1"],
    ):
        res = runner.invoke(cli.app, args)
        assert res.exit_code == 2, (args, res.output)
        assert "TORO has no prior" in res.output and "internal error" not in res.output, res.output
        assert not (tmp_path / "out.graph").exists()
    res = runner.invoke(cli.app, ["convert", src, str(tmp_path / "out.g2o")])
    assert res.exit_code == 0, res.output
    assert ls.read(tmp_path / "out.g2o").num_priors == 1
