"""GTSAM (pip ``gtsam``) as a peer: the same graph, the same information, GTSAM's optimisers.

GTSAM's between-error is ``Logmap(Z⁻¹·Xᵢ⁻¹·Xⱼ)`` in GTSAM's tangent order — (x, y, θ) for Pose2,
(ω, v) for Pose3 — while loopsieve uses g2o's error (translation, then θ in 2D or the quaternion's
vector part ≈ ω/2 in 3D). To first order in the error the two agree once the 3D information is
mapped through e_ours = P·e_gtsam with P = [[0, I], [I/2, 0]]; the package's converter
(:func:`loopsieve.to_gtsam`, which :func:`build` uses) does that, so both minimise the same cost up
to terms of third order in the residuals. GTSAM's error is half of our χ².
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

import loopsieve as ls
from loopsieve.interop import _position_prior2, poses_from_gtsam


def _pose2(row):
    return gtsam.Pose2(float(row[0]), float(row[1]), float(row[2]))


def _pose3(row):
    x, y, z, qx, qy, qz, qw = (float(v) for v in row)
    return gtsam.Pose3(gtsam.Rot3.Quaternion(qw, qx, qy, qz), gtsam.Point3(x, y, z))


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _g2o_se3_factor(f: int, t: int, z, info: np.ndarray):
    """A GTSAM CustomFactor with loopsieve's (g2o's) 3D error ``(t_E, vec(q_E))``, ``w ≥ 0``, and its
    analytic Jacobians in GTSAM's tangent order (ω, v). Slow (Python), but GTSAM then minimises
    exactly our cost, so the two optima must coincide."""
    zinv = z.inverse()
    rz_t = z.rotation().matrix().T
    tz = z.translation()

    def error(this, values, jacobians):
        xi, xj = values.atPose3(this.keys()[0]), values.atPose3(this.keys()[1])
        ri = xi.rotation().matrix()
        a = ri.T @ (xj.translation() - xi.translation())
        e_pose = zinv.compose(xi.between(xj))
        q = e_pose.rotation().toQuaternion()
        w, v = q.w(), np.array([q.x(), q.y(), q.z()])
        if w < 0:
            w, v = -w, -v
        et = rz_t @ (a - tz)
        if jacobians is not None:
            re = e_pose.rotation().matrix()
            jf = np.zeros((6, 6))  # columns: ω (0:3), v (3:6) of GTSAM's tangent
            jf[0:3, 3:6] = -rz_t
            jf[0:3, 0:3] = rz_t @ _skew(a)
            jf[3:6, 0:3] = -0.5 * (w * np.eye(3) - _skew(v)) @ rz_t
            jt = np.zeros((6, 6))
            jt[0:3, 3:6] = re
            jt[3:6, 0:3] = 0.5 * (w * np.eye(3) + _skew(v))
            jacobians[0] = jf
            jacobians[1] = jt
        return np.concatenate([et, v])

    noise = gtsam.noiseModel.Gaussian.Information(info)
    return gtsam.CustomFactor(noise, [int(f), int(t)], error)


def position_prior2(key: int, z, info2: np.ndarray):
    """A 2D position prior (g2o's ``EdgeSE2XYPrior``, information 2×2) as a GTSAM CustomFactor: the
    package's factor (:func:`loopsieve.interop._position_prior2`, which :func:`loopsieve.to_gtsam`
    uses), given an information matrix instead of a noise model."""
    return _position_prior2(gtsam, key, z, gtsam.noiseModel.Gaussian.Information(info2))


def build(graph, poses: np.ndarray | None = None, error: str = "gtsam"):
    """(factor graph, initial values) for a :class:`loopsieve.PoseGraph`: :func:`loopsieve.to_gtsam`
    (factor k is edge k — priors as GTSAM's prior / GPS factors —; the first pose gets a stiff prior,
    last, unless the graph has priors: they fix the gauge, as in our solver). ``error="g2o"`` (3D only)
    uses custom factors with our exact error instead of GTSAM's BetweenFactor."""
    if poses is not None:
        graph = graph.with_poses(poses)
    fg, values = ls.to_gtsam(graph, anchor=True, anchor_sigma=1e-6)
    if error != "g2o" or graph.dim != 3:
        return fg, values
    exact = gtsam.NonlinearFactorGraph()
    edges = zip(graph.edge_from, graph.edge_to, graph.measurements, graph.information, graph.is_prior)
    for k, (f, t, z, info, is_prior) in enumerate(edges):
        exact.add(fg.at(k) if is_prior else _g2o_se3_factor(f, t, _pose3(z), info))
    for k in range(graph.num_edges, fg.size()):
        exact.add(fg.at(k))  # the anchor
    return exact, values


def poses_of(values, graph) -> np.ndarray:
    """GTSAM values back to our pose rows."""
    return poses_from_gtsam(values, graph)


def optimize_built(fg, values, algorithm: str = "lm", max_iterations: int = 100, relative_tol: float = 1e-10):
    """Runs GTSAM's LM or GN on a built graph. Returns (result values, iterations, note); iterations is
    -1 when GTSAM raised (e.g. an indeterminant linear system), and the values are then the initial ones."""
    if algorithm == "lm":
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        params.setRelativeErrorTol(relative_tol)
        params.setAbsoluteErrorTol(0.0)
        opt_cls = gtsam.LevenbergMarquardtOptimizer
    else:
        params = gtsam.GaussNewtonParams()
        params.setMaxIterations(max_iterations)
        params.setRelativeErrorTol(relative_tol)
        params.setAbsoluteErrorTol(0.0)
        opt_cls = gtsam.GaussNewtonOptimizer
    note = ""
    try:
        opt = opt_cls(fg, values, params)
        result = opt.optimize()
        iterations = opt.iterations()
    except RuntimeError as e:  # e.g. "indeterminant linear system"
        lines = [ln for ln in str(e).splitlines() if ln.strip()]
        result, iterations, note = values, -1, " ".join(lines[:2])[:120]
    return result, iterations, note


def optimize(
    graph, algorithm: str = "lm", max_iterations: int = 100, relative_tol: float = 1e-10, error: str = "gtsam"
):
    """Runs GTSAM's LM or GN from the graph's poses. Returns (poses, seconds, iterations, error, note)."""
    fg, values = build(graph, error=error)
    t0 = time.perf_counter()
    result, iterations, note = optimize_built(fg, values, algorithm, max_iterations, relative_tol)
    seconds = time.perf_counter() - t0
    return poses_of(result, graph), seconds, iterations, fg.error(result), note


def gnc(graph, loss: str = "tls", confidence: float = 0.99):
    """GTSAM's ``GncLMOptimizer`` with the odometry and the prior as known inliers and the inlier
    threshold at χ² probability ``confidence`` (GTSAM's ``barcSq`` = χ²_p(d)/2 on its half-χ² error,
    i.e. our c²). Returns (poses, accepted per edge: weight > 0.5, seconds)."""
    fg, values = build(graph)
    params = gtsam.GncLMParams(gtsam.LevenbergMarquardtParams())
    params.setLossType(gtsam.GncLossType.TLS if loss == "tls" else gtsam.GncLossType.GM)
    gaussian = graph.is_odometry | graph.is_prior
    known = [int(k) for k in np.flatnonzero(gaussian)]
    if not graph.is_prior.any():
        known.append(graph.num_edges)  # + the prior on pose 0
    params.setKnownInliers(known)
    opt = gtsam.GncLMOptimizer(fg, values, params)
    opt.setInlierCostThresholdsAtProbability(confidence)
    t0 = time.perf_counter()
    result = opt.optimize()
    seconds = time.perf_counter() - t0
    weights = np.asarray(opt.getWeights())[: graph.num_edges]
    return poses_of(result, graph), weights > 0.5, seconds


def dcs(graph, phi: float = 1.0, max_iterations: int = 100):
    """GTSAM's LM with a DCS robust noise model (``mEstimator.DCS(Φ)``, whose weight is our s² with
    χ² = the whitened squared error) on the loop closures; odometry Gaussian. Returns (poses,
    accepted per edge: s = min(1, 2Φ/(Φ + χ²)) > 0.5 at GTSAM's solution, seconds)."""
    plain, values = build(graph)
    fg = gtsam.NonlinearFactorGraph()
    gaussian = graph.is_odometry | graph.is_prior  # priors stay Gaussian
    for k in range(graph.num_edges):
        f = plain.at(k)
        if not gaussian[k]:
            dcs_noise = gtsam.noiseModel.mEstimator.DCS.Create(phi)
            f = f.cloneWithNewNoiseModel(gtsam.noiseModel.Robust.Create(dcs_noise, f.noiseModel()))
        fg.add(f)
    for k in range(graph.num_edges, plain.size()):
        fg.add(plain.at(k))  # the anchor on pose 0 (graphs without priors)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    t0 = time.perf_counter()
    result = gtsam.LevenbergMarquardtOptimizer(fg, values, params).optimize()
    seconds = time.perf_counter() - t0
    poses = poses_of(result, graph)
    chi2 = graph.with_poses(poses).edge_chi2()
    scale = np.minimum(1.0, 2 * phi / (phi + chi2))
    return poses, (scale > 0.5) | gaussian, seconds
