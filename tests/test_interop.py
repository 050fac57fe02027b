"""Graphs from and to GTSAM (the real library) and Open3D (its documented layout), and 4×4 matrices.

GTSAM graphs are built here with GTSAM's own types (symbol keys, full, diagonal and isotropic noise,
a prior on the first pose); loopsieve's l2 optimum of the converted graph must be GTSAM's
LevenbergMarquardtOptimizer's on the original, with the tolerance of tests/test_gtsam_parity.py.
Open3D is not installed: its pose graph is stood in for by plain objects with Open3D's attribute
names, and its residual is written from its definition (GlobalOptimization.cpp,
``GetMisalignmentVector``) to check the conventions.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

import loopsieve as ls
from loopsieve import interop

gtsam = pytest.importorskip("gtsam")
X = gtsam.symbol


# ---------------------------------------------------------------------------------------------- gtsam graphs
def _spd(rng, d, scale):
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T + d * np.eye(d)) / d


def _noise(rng, k, d):
    """A different kind of GTSAM noise model by edge: full information, diagonal sigmas, isotropic."""
    if k % 3 == 0:
        return gtsam.noiseModel.Gaussian.Information(_spd(rng, d, 50.0))
    if k % 3 == 1:
        return gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.05, 0.2, d))
    return gtsam.noiseModel.Isotropic.Sigma(d, 0.1)


def gtsam_graph(dim: int, n: int = 60, seed: int = 0, char: str = "x", prior: bool = True):
    """A noisy walk with loop closures every 10 poses back to the start of the lap, in GTSAM types;
    returns (graph, initial values: dead reckoning with extra noise)."""
    rng = np.random.default_rng(seed)
    d = 3 if dim == 2 else 6
    if dim == 2:
        truth = [gtsam.Pose2(0.0, 0.0, 0.0)]
        for k in range(1, n):
            truth.append(truth[-1].compose(gtsam.Pose2(1.0, 0.0, 2 * np.pi / 20 * (k % 20 != 0))))
        expmap, between, prior_f = gtsam.Pose2.Expmap, gtsam.BetweenFactorPose2, gtsam.PriorFactorPose2
    else:
        truth = [gtsam.Pose3()]
        step = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.02, -0.03, 2 * np.pi / 20), gtsam.Point3(1.0, 0.0, 0.05))
        for _ in range(1, n):
            truth.append(truth[-1].compose(step))
        expmap, between, prior_f = gtsam.Pose3.Expmap, gtsam.BetweenFactorPose3, gtsam.PriorFactorPose3
    pairs = [(k, k + 1) for k in range(n - 1)] + [(k, k - 19) for k in range(25, n, 3)]
    fg = gtsam.NonlinearFactorGraph()
    if prior:
        fg.add(prior_f(X(char, 0), truth[0], gtsam.noiseModel.Isotropic.Sigma(d, 0.01)))
    for k, (i, j) in enumerate(pairs):
        z = truth[i].between(truth[j]).compose(expmap(rng.normal(0.0, 0.02, d)))
        fg.add(between(X(char, i), X(char, j), z, _noise(rng, k, d)))
    values = gtsam.Values()
    pose = truth[0]
    values.insert(X(char, 0), pose)
    for i in range(1, n):
        pose = pose.compose(truth[i - 1].between(truth[i]).compose(expmap(rng.normal(0.0, 0.05, d))))
        values.insert(X(char, i), pose)
    return fg, values


def gtsam_lm(fg, values):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(0.0)
    return gtsam.LevenbergMarquardtOptimizer(fg, values, params).optimize()


def betweens(fg):
    return [fg.at(k) for k in range(fg.size()) if type(fg.at(k)).__name__.startswith("Between")]


@pytest.mark.parametrize("dim", [2, 3])
def test_from_gtsam_keeps_keys_and_reaches_gtsams_optimum(dim):
    fg, values = gtsam_graph(dim)
    g = ls.from_gtsam(fg, values, priors="anchor")
    assert g.dim == dim and g.num_poses == 60 and g.num_edges == fg.size() - 1
    np.testing.assert_array_equal(g.ids, [interop.key_to_id(X("x", i)) for i in range(60)])
    assert g.fixed.tolist() == [interop.key_to_id(X("x", 0))]
    assert int(g.is_odometry.sum()) == 59 and g.num_loop_closures == g.num_edges - 59
    r = ls.optimize(g)
    assert r.converged, r.termination
    theirs = interop.poses_from_gtsam(gtsam_lm(fg, values), g)
    # tests/test_gtsam_parity.py's check: positions to 1e-4 of the extent, GTSAM's no better for us
    deviation = np.abs(theirs[:, :dim] - r.graph.positions).max() / r.graph.extent
    assert deviation < 1e-4, f"positions differ by {deviation:.2e} of the extent"
    assert g.with_poses(theirs).cost() >= r.cost * (1 - 1e-9)
    # GTSAM's error is half our χ² (up to the higher-order terms by which Logmap differs from g2o's error)
    fg_ours, values_ours = ls.to_gtsam(r.graph, anchor=False)
    assert fg_ours.error(values_ours) == pytest.approx(r.cost / 2, rel=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_gtsam_priors_become_prior_edges_with_gtsams_optimum(dim):
    """PriorFactorPose2/3 (and 3D GPS factors) are kept as prior edges: they fix the gauge (no vertex
    held), the optimum is GTSAM's on the same factors, and to_gtsam gives them back in factor order."""
    fg, values = gtsam_graph(dim)
    d = 3 if dim == 2 else 6
    prior_f = gtsam.PriorFactorPose2 if dim == 2 else gtsam.PriorFactorPose3
    # priors near the optimum (as a GPS or a map would give): the residuals stay small, where GTSAM's
    # Logmap error and loopsieve's g2o error agree (test_gtsam_parity.py's tolerance)
    at = gtsam_lm(fg, values)
    if dim == 2:
        pose = at.atPose2(X("x", 40)).compose(gtsam.Pose2(0.03, -0.02, 0.01))
    else:
        small = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.01, 0, 0.02), gtsam.Point3(0.03, 0, 0))
        pose = at.atPose3(X("x", 40)).compose(small)
    fg.add(prior_f(X("x", 40), pose, gtsam.noiseModel.Isotropic.Sigma(d, 0.5)))
    if dim == 3:
        gps = at.atPose3(X("x", 20)).translation() + np.array([0.05, -0.04, 0.02])
        fg.add(gtsam.GPSFactor(X("x", 20), gtsam.Point3(*gps), gtsam.noiseModel.Isotropic.Sigma(3, 0.3)))
    g = ls.from_gtsam(fg, values)
    assert len(g.fixed) == 0 and int(g.is_prior.sum()) == (2 if dim == 2 else 3)
    assert g.is_prior[0] and g.is_prior[fg.size() - (2 if dim == 3 else 1)]
    r = ls.optimize(g)
    assert r.converged, r.termination
    theirs = interop.poses_from_gtsam(gtsam_lm(fg, values), g)
    deviation = np.abs(theirs[:, :dim] - r.graph.positions).max() / r.graph.extent
    assert deviation < 1e-4, f"positions differ by {deviation:.2e} of the extent"
    assert g.with_poses(theirs).cost() >= r.cost * (1 - 1e-9)
    fg2, values2 = ls.to_gtsam(g)  # priors present: no anchor is added
    assert fg2.size() == fg.size()
    for k in range(fg.size()):
        a, b = fg.at(k), fg2.at(k)
        assert type(a).__name__ == type(b).__name__ and list(a.keys()) == list(b.keys()), k
        np.testing.assert_allclose(
            b.noiseModel().information(), a.noiseModel().information(), rtol=1e-12, atol=1e-9
        )
    assert abs(fg2.error(values2) - fg.error(values)) <= 1e-9 * fg.error(values)


@pytest.mark.parametrize("dim", [2, 3])
def test_to_gtsam_of_from_gtsam_is_the_identity(dim):
    fg, values = gtsam_graph(dim, prior=False)
    g = ls.from_gtsam(fg, values)
    fg2, values2 = ls.to_gtsam(g, anchor=False)
    assert fg2.size() == fg.size()
    for a, b in zip(betweens(fg), betweens(fg2)):
        assert list(a.keys()) == list(b.keys())
        ma, mb = a.measured().matrix(), b.measured().matrix()
        np.testing.assert_allclose(mb, ma, rtol=0, atol=1e-12)
        ia, ib = a.noiseModel().information(), b.noiseModel().information()
        np.testing.assert_allclose(ib, ia, rtol=1e-12, atol=1e-12 * np.abs(ia).max())
    assert list(values2.keys()) == list(values.keys())
    assert values2.equals(values, 1e-12)
    # and the other way: from_gtsam(to_gtsam(g)) is g
    again = ls.from_gtsam(fg2, values2)
    np.testing.assert_array_equal(again.ids, g.ids)
    np.testing.assert_allclose(again.measurements, g.measurements, atol=1e-12)
    np.testing.assert_allclose(again.information, g.information, rtol=1e-12, atol=1e-9)


def test_gtsam_prior_becomes_the_anchor_and_round_trips():
    fg, values = gtsam_graph(2, n=30)
    with pytest.raises(ls.GraphError, match=r"factor 0 is a PriorFactorPose2 on x0 and priors='refuse'"):
        ls.from_gtsam(fg, values, priors="refuse")
    g = ls.from_gtsam(fg, values, priors="anchor")
    np.testing.assert_allclose(g.poses[0], [0.0, 0.0, 0.0], atol=1e-15)  # the prior's mean
    fg2, _ = ls.to_gtsam(g)  # anchor=True: the held vertex gets a stiff prior, after the edges
    last = fg2.at(fg2.size() - 1)
    assert type(last).__name__ == "PriorFactorPose2" and list(last.keys()) == [X("x", 0)]
    assert last.prior().equals(fg.at(0).prior(), 1e-15)
    two = gtsam.NonlinearFactorGraph(fg)
    two.add(gtsam.PriorFactorPose2(X("x", 5), gtsam.Pose2(), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(ls.GraphError, match=r"exactly one prior factor, the graph has 2: factors 0 \(x0\), "):
        ls.from_gtsam(two, values, priors="anchor")


def test_keys_map_to_ids_and_back_also_beyond_int64():
    fg, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    keys = [(0xC8 << 56) | 7, 2**64 - 2**56 + 2**45 - 1, X("x", 9), 3]  # two ≥ 2^63, a symbol, a plain key
    for k, key in enumerate(keys):
        values.insert(key, gtsam.Pose2(float(k), 0.0, 0.0))
    unit = gtsam.noiseModel.Unit.Create(3)
    for a, b in zip(keys, keys[1:]):
        fg.add(gtsam.BetweenFactorPose2(a, b, gtsam.Pose2(1, 0, 0), unit))
    g = ls.from_gtsam(fg, values)
    expected = [-(2**53) + 0xC8 * 2**45 + 7, -1, -(2**53) + ord("x") * 2**45 + 9, 3]
    assert [interop.key_to_id(k) for k in keys] == expected
    assert sorted(g.ids.tolist()) == sorted(expected)
    assert g.edge_from.tolist() == expected[:3] and g.edge_to.tolist() == expected[1:]
    fg2, values2 = ls.to_gtsam(g, anchor=False)
    assert [list(fg2.at(k).keys()) for k in range(3)] == [keys[:2], keys[1:3], keys[2:]]
    assert sorted(values2.keys()) == sorted(keys)
    # a g2o graph with negative ids goes to GTSAM and back unchanged
    neg = ls.PoseGraph.from_arrays(np.zeros((2, 3)), [-5], [7], [[1.0, 0, 0]], [np.eye(3)], ids=[-5, 7])
    assert ls.from_gtsam(*ls.to_gtsam(neg, anchor=False)).ids.tolist() == [-5, 7]
    with pytest.raises(ls.GraphError, match=r"GTSAM key x35184372088832 .* has no loopsieve id"):
        interop.key_to_id(X("x", 2**45))
    with pytest.raises(ls.GraphError, match=r"vertex id -9007199254740992 has no GTSAM key"):
        interop.id_to_key(-(2**53))


def test_from_gtsam_refuses_what_it_cannot_convert():
    fg, values = gtsam_graph(2, n=12, prior=False)
    unit = gtsam.noiseModel.Unit.Create(3)
    huber = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.0), unit)
    robust = gtsam.NonlinearFactorGraph(fg)
    robust.add(gtsam.BetweenFactorPose2(X("x", 0), X("x", 5), gtsam.Pose2(), huber))
    with pytest.raises(ls.GraphError, match=r"factor 11 \(BetweenFactorPose2 x0 → x5\) has a robust noise"):
        ls.from_gtsam(robust, values)
    stripped = ls.from_gtsam(robust, values, robust="strip")
    np.testing.assert_array_equal(stripped.information[-1], np.eye(3))
    other = gtsam.NonlinearFactorGraph(fg)
    other.add(gtsam.BetweenFactorPoint3(X("l", 1), X("l", 2), gtsam.Point3(0, 0, 0), unit))
    with pytest.raises(ls.GraphError, match=r"factor 11 is a BetweenFactorPoint3 \(keys l1, l2\)"):
        ls.from_gtsam(other, values)
    hard = gtsam.NonlinearFactorGraph(fg)
    hard.add(
        gtsam.BetweenFactorPose2(X("x", 0), X("x", 5), gtsam.Pose2(), gtsam.noiseModel.Constrained.All(3))
    )
    with pytest.raises(ls.GraphError, match=r"factor 11 .* constrained noise model"):
        ls.from_gtsam(hard, values)
    mixed = gtsam.NonlinearFactorGraph(fg)
    mixed.add(gtsam.BetweenFactorPose3(X("x", 0), X("x", 5), gtsam.Pose3(), gtsam.noiseModel.Unit.Create(6)))
    with pytest.raises(ls.GraphError, match=r"factor 11 is a BetweenFactorPose3 in a graph of Pose2 factors"):
        ls.from_gtsam(mixed, values)
    landmark = gtsam.Values(values)
    landmark.insert(X("l", 1), gtsam.Point3(1, 2, 3))
    with pytest.raises(ls.GraphError, match=r"values: l1 is not a Pose2"):
        ls.from_gtsam(fg, landmark)
    dangling = gtsam.NonlinearFactorGraph(fg)
    dangling.add(gtsam.BetweenFactorPose2(X("x", 3), X("x", 99), gtsam.Pose2(), unit))
    with pytest.raises(
        ls.GraphError, match=r"factor 11 \(BetweenFactorPose2 x3 → x99\): x99 has no value; insert"
    ):
        ls.from_gtsam(dangling, values)
    with pytest.raises(ls.ParameterError, match=r"priors='drop'; choose one of keep, anchor, refuse"):
        ls.from_gtsam(fg, values, priors="drop")


# ---------------------------------------------------------------------------------------------- 4×4 matrices
def test_matrices_round_trip_and_are_checked():
    for name in ("sphere2500", "ring"):
        g = ls.read(name)
        m = g.matrices()
        assert m.shape == (g.num_poses, g.dim + 1, g.dim + 1)
        back = ls.PoseGraph.from_matrices(
            m, g.edge_from, g.edge_to, g.measurement_matrices(), g.information, ids=g.ids
        )
        np.testing.assert_allclose(back.poses, g.poses, atol=1e-12)
        np.testing.assert_allclose(back.measurements, g.measurements, atol=1e-12)
        assert back.cost() == pytest.approx(g.cost(), rel=1e-12)
        np.testing.assert_array_equal(back.roles, g.roles)
    g = ls.read("sphere2500")
    args = (g.edge_from, g.edge_to, g.measurement_matrices(), g.information)
    m = g.matrices()
    scaled = m.copy()
    scaled[7, :3, :3] *= 1.001
    with pytest.raises(
        ls.GraphError, match=r"poses\[7\]: the rotation block is not orthonormal .*rotation_tol"
    ):
        ls.PoseGraph.from_matrices(scaled, *args)
    ls.PoseGraph.from_matrices(scaled, *args, rotation_tolerance=1e-2)  # accepted when asked
    mirror = m.copy()
    mirror[3, :3, 2] *= -1
    with pytest.raises(ls.GraphError, match=r"poses\[3\]: the rotation block has det -1, a reflection"):
        ls.PoseGraph.from_matrices(mirror, *args)
    t = g.measurement_matrices()
    t[2, 3, 0] = 0.5
    with pytest.raises(ls.GraphError, match=r"transforms\[2\]: the last row is \[0.5, 0.0, 0.0, 1.0\]"):
        ls.PoseGraph.from_matrices(m, g.edge_from, g.edge_to, t, g.information)
    with pytest.raises(ls.GraphError, match=r"poses must be \(N, 3, 3\) \(2D\) or \(N, 4, 4\) \(3D\)"):
        ls.PoseGraph.from_matrices(m[:, :3, :], *args)
    r = ls.optimize(ls.PoseGraph.from_matrices(m, *args))
    assert r.graph.matrices().shape == (2500, 4, 4)


# ---------------------------------------------------------------------------------------------- open3d
class Node:
    def __init__(self, pose=None):
        self.pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)


class Edge:
    def __init__(self, source_node_id=-1, target_node_id=-1, transformation=None, information=None,
                 uncertain=False, confidence=1.0):  # fmt: skip
        self.source_node_id, self.target_node_id = source_node_id, target_node_id
        self.transformation = np.eye(4) if transformation is None else np.asarray(transformation)
        self.information = np.eye(6) if information is None else np.asarray(information)
        self.uncertain, self.confidence = uncertain, confidence


class Graph:
    def __init__(self):
        self.nodes, self.edges = [], []


#: Open3D's ``open3d.pipelines.registration`` namespace, as far as the conversion uses it.
REGISTRATION = types.SimpleNamespace(PoseGraph=Graph, PoseGraphNode=Node, PoseGraphEdge=Edge)


def _rot(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return ls.PoseGraph.from_arrays(np.r_[0, 0, 0, q][None], [], [], np.zeros((0, 7)), np.zeros((0, 6, 6)))


def open3d_graph(n=40, seed=3, noise=0.0):
    """Node poses of a 3D walk, odometry i → i+1 (certain), loop closures (uncertain) and one certain
    non-consecutive edge, each ``transformation = pose_t⁻¹ · pose_s`` (Open3D's convention), nodes
    then perturbed by ``noise``."""
    rng = np.random.default_rng(seed)
    rows = np.zeros((n, 7))
    rows[:, :3] = np.cumsum(rng.normal(0, 1, (n, 3)), axis=0)
    q = rng.normal(size=(n, 4))
    rows[:, 3:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    poses = ls.PoseGraph.from_arrays(rows, [], [], np.zeros((0, 7)), np.zeros((0, 6, 6))).matrices()
    pg = Graph()
    for p in poses:
        pg.nodes.append(Node(p))
    pairs = [(i, i + 1, False) for i in range(n - 1)] + [(i + 9, i, True) for i in range(0, n - 9, 4)]
    pairs.append((2, 30, False))
    for s, t, unc in pairs:
        tr = np.linalg.inv(poses[t]) @ poses[s]
        pg.edges.append(Edge(s, t, tr, _spd(rng, 6, 100.0), uncertain=unc))
    if noise:
        for node in pg.nodes:
            d = ls.PoseGraph.from_arrays(
                np.r_[rng.normal(0, noise, 3), rng.normal(0, noise / 2, 3), 1.0][None],
                [], [], np.zeros((0, 7)), np.zeros((0, 6, 6)),
            ).matrices()[0]  # fmt: skip
            node.pose = node.pose @ d
    return pg


def open3d_residuals(pg):
    """Open3D's e_ij ᵀ Λ e_ij per edge, e = GetLinearized6DVector(X⁻¹ · T_t⁻¹ · T_s) (its definition)."""
    out = []
    for e in pg.edges:
        m = np.linalg.inv(e.transformation) @ np.linalg.inv(pg.nodes[e.target_node_id].pose)
        m = m @ pg.nodes[e.source_node_id].pose
        v = np.r_[(m[2, 1] - m[1, 2]) / 2, (m[0, 2] - m[2, 0]) / 2, (m[1, 0] - m[0, 1]) / 2, m[:3, 3]]
        out.append(v @ e.information @ v)
    return np.asarray(out)


def test_from_open3d_convention_matches_open3ds_residual():
    exact = ls.from_open3d(open3d_graph())
    assert exact.dim == 3 and exact.num_poses == 40 and exact.cost() < 1e-18
    np.testing.assert_array_equal(exact.ids, np.arange(40))
    edges = list(zip(exact.edge_from.tolist(), exact.edge_to.tolist()))
    assert edges[0] == (0, 1) and edges[39] == (9, 0)  # source → target
    assert exact.roles[:39].tolist() == ["odometry"] * 39
    assert set(exact.roles[39:-1]) == {"loop_closure"} and exact.roles[-1] == "known_inlier"
    assert exact.odometry_segments() == 1
    for noise in (1e-3, 1e-4):  # first-order agreement: the relative gap shrinks with the residual
        pg = open3d_graph(noise=noise)
        ours, theirs = ls.from_open3d(pg).edge_chi2(), open3d_residuals(pg)
        assert np.abs(ours - theirs).max() / theirs.max() < 20 * noise, noise


def test_open3d_round_trips_and_goes_through_the_matrix_path():
    pg = open3d_graph(noise=1e-2)
    g = ls.from_open3d(pg)
    back = ls.to_open3d(g, registration=REGISTRATION)
    assert len(back.nodes) == len(pg.nodes) and len(back.edges) == len(pg.edges)
    for a, b in zip(pg.nodes, back.nodes):
        np.testing.assert_allclose(b.pose, a.pose, atol=1e-12)
    for a, b in zip(pg.edges, back.edges):
        assert (b.source_node_id, b.target_node_id, b.uncertain) == (
            a.source_node_id,
            a.target_node_id,
            a.uncertain,
        )
        np.testing.assert_allclose(b.transformation, a.transformation, atol=1e-12)
        np.testing.assert_allclose(b.information, a.information, rtol=1e-12, atol=1e-10)
    again = ls.from_open3d(back)
    np.testing.assert_allclose(again.information, g.information, rtol=1e-12, atol=1e-10)
    # the same graph from 4×4 arrays: poses, the measurement Z = transformation⁻¹, our information
    src = [e.source_node_id for e in pg.edges]
    dst = [e.target_node_id for e in pg.edges]
    z = np.linalg.inv(np.asarray([e.transformation for e in pg.edges]))
    arr = ls.PoseGraph.from_matrices(
        np.asarray([n.pose for n in pg.nodes]), src, dst, z, g.information, roles=g.roles
    )
    np.testing.assert_allclose(arr.poses, g.poses, atol=1e-12)
    np.testing.assert_allclose(arr.measurements, g.measurements, atol=1e-12)
    assert arr.cost() == pytest.approx(g.cost(), rel=1e-9)
    r = ls.optimize(g)
    assert r.converged and r.cost < 1e-3 * g.cost()
    with pytest.raises(ls.GraphError, match=r"edges\[\]\.transformation\[0\]: the rotation block has det -1"):
        bad = open3d_graph()
        bad.edges[0].transformation = bad.edges[0].transformation @ np.diag([1.0, 1.0, -1.0, 1.0])
        ls.from_open3d(bad)
    with pytest.raises(ls.GraphError, match="Open3D pose graphs are 3D"):
        ls.to_open3d(ls.read("ring"), registration=REGISTRATION)
