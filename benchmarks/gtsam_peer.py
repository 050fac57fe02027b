"""GTSAM (pip ``gtsam``) as a peer: the same graph, the same information, GTSAM's optimisers.

GTSAM's between-error is ``Logmap(Z⁻¹·Xᵢ⁻¹·Xⱼ)`` in GTSAM's tangent order — (x, y, θ) for Pose2,
(ω, v) for Pose3 — while loopsieve uses g2o's error (translation, then θ in 2D or the quaternion's
vector part ≈ ω/2 in 3D). To first order in the error the two agree once the 3D information is
mapped through e_ours = P·e_gtsam with P = [[0, I], [I/2, 0]]; that is what :func:`build` does, so
both minimise the same cost up to terms of third order in the residuals. GTSAM's error is half of
our χ².
"""

from __future__ import annotations

import time

import gtsam
import numpy as np


def _pose2(row):
    return gtsam.Pose2(float(row[0]), float(row[1]), float(row[2]))


def _pose3(row):
    x, y, z, qx, qy, qz, qw = (float(v) for v in row)
    return gtsam.Pose3(gtsam.Rot3.Quaternion(qw, qx, qy, qz), gtsam.Point3(x, y, z))


_P3 = np.zeros((6, 6))
_P3[0:3, 3:6] = np.eye(3)
_P3[3:6, 0:3] = 0.5 * np.eye(3)


def gtsam_information(info: np.ndarray, dim: int) -> np.ndarray:
    """Our information matrix expressed in GTSAM's tangent order (see the module doc)."""
    if dim == 2:
        return info
    return _P3.T @ info @ _P3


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
    """A 2D position prior (g2o's ``EdgeSE2XYPrior``: error ``t − z``, information 2×2) as a GTSAM
    CustomFactor; GTSAM has no GPS factor for Pose2, and a PriorFactorPose2 would rotate the
    translation error by ``V(θ)⁻¹`` of the free rotation."""
    zx, zy = float(z[0]), float(z[1])

    def error(this, values, jacobians):
        x = values.atPose2(this.keys()[0])
        if jacobians is not None:
            c, s = np.cos(x.theta()), np.sin(x.theta())
            jacobians[0] = np.array([[c, -s, 0.0], [s, c, 0.0]])
        return np.array([x.x() - zx, x.y() - zy])

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Information(info2), [int(key)], error)


def build(graph, poses: np.ndarray | None = None, error: str = "gtsam"):
    """(factor graph, initial values) for a :class:`loopsieve.PoseGraph`; pose 0 gets a stiff prior
    (our solver anchors it exactly) unless the graph has priors (then they fix the gauge, as in our
    solver): pose priors as GTSAM's PriorFactor, position priors as a GPSFactor (3D) or
    :func:`position_prior2` (2D). ``error="g2o"`` (3D only) uses custom factors
    with our exact error instead of GTSAM's BetweenFactor. Vertex ids must be ≥ 0 (GTSAM's keys)."""
    dim = graph.dim
    make = _pose2 if dim == 2 else _pose3
    between = gtsam.BetweenFactorPose2 if dim == 2 else gtsam.BetweenFactorPose3
    prior = gtsam.PriorFactorPose2 if dim == 2 else gtsam.PriorFactorPose3
    ids = graph.ids
    poses = graph.poses if poses is None else poses
    fg = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k, row in zip(ids, poses):
        values.insert(int(k), make(row))
    is_prior = graph.is_prior
    position = graph.origin_codes == 2
    for k, (f, t, z, info) in enumerate(
        zip(graph.edge_from, graph.edge_to, graph.measurements, graph.information)
    ):
        if is_prior[k] and position[k] and dim == 3:
            noise = gtsam.noiseModel.Gaussian.Information(info[:3, :3])
            fg.add(gtsam.GPSFactor(int(f), gtsam.Point3(*z[:3]), noise))
            continue
        if is_prior[k] and position[k]:
            fg.add(position_prior2(f, z, info[:2, :2]))
            continue
        if is_prior[k]:
            noise = gtsam.noiseModel.Gaussian.Information(gtsam_information(info, dim))
            fg.add(prior(int(f), make(z), noise))
            continue
        if error == "g2o" and dim == 3:
            fg.add(_g2o_se3_factor(f, t, make(z), info))
            continue
        noise = gtsam.noiseModel.Gaussian.Information(gtsam_information(info, dim))
        fg.add(between(int(f), int(t), make(z), noise))
    if not is_prior.any():
        d = 3 if dim == 2 else 6
        fg.add(prior(int(ids[0]), make(poses[0]), gtsam.noiseModel.Isotropic.Sigma(d, 1e-6)))
    return fg, values


def poses_of(values, graph) -> np.ndarray:
    """GTSAM values back to our pose rows."""
    out = []
    for k in graph.ids:
        if graph.dim == 2:
            p = values.atPose2(int(k))
            out.append([p.x(), p.y(), p.theta()])
        else:
            p = values.atPose3(int(k))
            q = p.rotation().toQuaternion()
            t = p.translation()
            out.append([t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()])
    return np.asarray(out)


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
    dim = graph.dim
    make = _pose2 if dim == 2 else _pose3
    between = gtsam.BetweenFactorPose2 if dim == 2 else gtsam.BetweenFactorPose3
    plain, values = build(graph)
    fg = gtsam.NonlinearFactorGraph()
    odometry = graph.is_odometry | graph.is_prior  # priors stay Gaussian
    for k, (f, t, z, info) in enumerate(
        zip(graph.edge_from, graph.edge_to, graph.measurements, graph.information)
    ):
        if graph.is_prior[k]:
            fg.add(plain.at(k))  # build's factor of the prior
            continue
        noise = gtsam.noiseModel.Gaussian.Information(gtsam_information(info, dim))
        if not odometry[k]:
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.DCS.Create(phi), noise)
        fg.add(between(int(f), int(t), make(z), noise))
    if not graph.is_prior.any():
        fg.add(plain.at(plain.size() - 1))  # the prior on pose 0
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    t0 = time.perf_counter()
    result = gtsam.LevenbergMarquardtOptimizer(fg, values, params).optimize()
    seconds = time.perf_counter() - t0
    poses = poses_of(result, graph)
    chi2 = graph.with_poses(poses).edge_chi2()
    scale = np.minimum(1.0, 2 * phi / (phi + chi2))
    return poses, (scale > 0.5) | odometry, seconds
