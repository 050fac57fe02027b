"""Benchmark: every robust method on seeded outlier graphs, next to GTSAM's GNC and DCS on the same
files in the same run (issue 4's table).

    .venv/bin/python benchmarks/robust.py              # seeds 1-3, writes the robust section of RESULTS.md
    .venv/bin/python benchmarks/robust.py --seeds 1    # seed 1 only (GTSAM's GNC: ~1 min per manhattan run)
    .venv/bin/python benchmarks/robust.py --quick      # seed 1, prints only

Graphs: csail, manhattan, intel with 10 % and 50 % random outliers (``loopsieve.inject``, seeds 1–3).
Per method and configuration: median over seeds of precision, recall (of the inlier decision over
loop closures), the paper's ATE against the least-squares optimum of the clean graph, and wall time;
and the time relative to our l2 solve of the same graph. GTSAM: ``GncLMOptimizer`` (TLS, odometry and
the prior as known inliers, inlier threshold at χ² probability 0.99) and LM with a DCS robust noise
model (Φ = 1) on the loop closures; verdicts: GNC weight > 0.5, DCS scale min(1, 2Φ/(Φ + χ²)) > 0.5 at
GTSAM's solution.
"""

from __future__ import annotations

import importlib.metadata
import pathlib
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import gtsam_peer  # noqa: E402
import loopsieve  # noqa: E402
from loopsieve import metrics  # noqa: E402

DATASETS = ["csail", "manhattan", "intel"]
PERCENTS = [10, 50]
SEEDS = [1, 2, 3]
SKIP = {"pcm+gnc"}  # measured through its parts


def our_methods() -> list[str]:
    return [m["name"] for m in loopsieve.methods() if m["name"] not in SKIP]


def gtsam_gnc(graph, is_odometry):
    import gtsam

    fg, values = gtsam_peer.build(graph)
    lm = gtsam.LevenbergMarquardtParams()
    params = gtsam.GncLMParams(lm)
    params.setLossType(gtsam.GncLossType.TLS)
    known = [int(k) for k in np.flatnonzero(is_odometry)] + [graph.num_edges]  # + the prior
    params.setKnownInliers(known)
    opt = gtsam.GncLMOptimizer(fg, values, params)
    opt.setInlierCostThresholdsAtProbability(0.99)
    t0 = time.perf_counter()
    result = opt.optimize()
    seconds = time.perf_counter() - t0
    weights = np.asarray(opt.getWeights())[: graph.num_edges]
    return gtsam_peer.poses_of(result, graph), weights > 0.5, seconds


def gtsam_dcs(graph, is_odometry, phi=1.0):
    import gtsam

    dim = graph.dim
    make = gtsam_peer._pose2 if dim == 2 else gtsam_peer._pose3
    between = gtsam.BetweenFactorPose2 if dim == 2 else gtsam.BetweenFactorPose3
    fg, values = gtsam_peer.build(graph)
    robust = gtsam.NonlinearFactorGraph()
    for k, (f, t, z, info) in enumerate(
        zip(graph.edge_from, graph.edge_to, graph.measurements, graph.information)
    ):
        noise = gtsam.noiseModel.Gaussian.Information(gtsam_peer.gtsam_information(info, dim))
        if not is_odometry[k]:
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.DCS.Create(phi), noise)
        robust.add(between(int(f), int(t), make(z), noise))
    robust.add(fg.at(fg.size() - 1))  # the prior on pose 0
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    t0 = time.perf_counter()
    result = gtsam.LevenbergMarquardtOptimizer(robust, values, params).optimize()
    seconds = time.perf_counter() - t0
    poses = gtsam_peer.poses_of(result, graph)
    g = graph.with_poses(poses)
    chi2 = edge_chi2(g)
    scale = np.minimum(1.0, 2 * phi / (phi + chi2))
    return poses, scale > 0.5, seconds


def edge_chi2(g) -> np.ndarray:
    """Per-edge eᵀΩe (our g2o error) at the graph's poses; vectorised for 2D."""
    if g.dim == 3:
        return np.array([_edge_chi2_3d(g, k) for k in range(g.num_edges)])
    index = {int(v): k for k, v in enumerate(g.ids)}
    i = np.array([index[int(v)] for v in g.edge_from])
    j = np.array([index[int(v)] for v in g.edge_to])
    p, z = g.poses, g.measurements
    d = p[j, :2] - p[i, :2]
    ci, si = np.cos(p[i, 2]), np.sin(p[i, 2])
    a = np.stack([ci * d[:, 0] + si * d[:, 1], -si * d[:, 0] + ci * d[:, 1]], axis=1) - z[:, :2]
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    et = np.stack([cz * a[:, 0] + sz * a[:, 1], -sz * a[:, 0] + cz * a[:, 1]], axis=1)
    th = np.angle(np.exp(1j * (p[j, 2] - p[i, 2] - z[:, 2])))
    e = np.concatenate([et, th[:, None]], axis=1)
    return np.einsum("ki,kij,kj->k", e, g.information, e)


def _edge_chi2_3d(g, k):
    one = loopsieve.PoseGraph.from_arrays(
        g.poses,
        g.edge_from[k : k + 1],
        g.edge_to[k : k + 1],
        g.measurements[k : k + 1],
        g.information[k : k + 1],
        ids=g.ids,
    )
    return one.cost()


def run(seeds: list[int]) -> list[dict]:
    rows = []
    for name in DATASETS:
        truth = loopsieve.truth(name)
        for pct in PERCENTS:
            per: dict[str, list[dict]] = {}
            for seed in seeds:
                g, labels = loopsieve.inject(
                    loopsieve.read(name), scheme="random", outliers=f"{pct}%", seed=seed
                )
                lc = g.is_loop_closure
                is_out = np.zeros(g.num_edges, dtype=bool)
                is_out[labels.outlier_indices] = True
                t_l2 = None
                for m in our_methods():
                    t0 = time.perf_counter()
                    r = loopsieve.optimize(g, m)
                    sec = time.perf_counter() - t0
                    if m == "l2":
                        t_l2 = sec
                    acc = metrics.acceptance(r.accepted, is_out, mask=lc)
                    per.setdefault(m, []).append(
                        {
                            "p": acc["precision"],
                            "r": acc["recall"],
                            "ate": metrics.ate(r.poses, truth.poses),
                            "s": sec,
                            "rel": sec / t_l2 if t_l2 else float("nan"),
                        }
                    )
                for label, fn in (("GTSAM GNC-TLS", gtsam_gnc), ("GTSAM DCS Φ=1", gtsam_dcs)):
                    try:
                        poses, accepted, sec = fn(g, g.is_odometry)
                    except Exception as e:  # report, don't hide
                        print(f"{label} failed on {name} {pct}% seed {seed}: {e}", file=sys.stderr)
                        continue
                    acc = metrics.acceptance(accepted, is_out, mask=lc)
                    per.setdefault(label, []).append(
                        {
                            "p": acc["precision"],
                            "r": acc["recall"],
                            "ate": metrics.ate(poses, truth.poses),
                            "s": sec,
                            "rel": sec / t_l2,
                        }
                    )
            for m, vals in per.items():
                med = {k: statistics.median(v[k] for v in vals) for k in ("p", "r", "ate", "s", "rel")}
                rows.append({"dataset": name, "percent": pct, "method": m, **med, "seeds": len(vals)})
                print(
                    f"{name:10s} {pct:3d}% {m:16s} P {med['p']:.3f} R {med['r']:.3f} ATE {med['ate']:.4g} m "
                    f"{1e3 * med['s']:.1f} ms ({med['rel']:.2f}× l2)",
                    flush=True,
                )
    return rows


def table(rows: list[dict]) -> str:
    head = (
        "| dataset | outliers | method | precision | recall | ATE (m) | time (ms) | × our l2 |\n"
        "|---|---|---|---|---|---|---|---|"
    )
    body = [
        f"| {r['dataset']} | {r['percent']} % | {r['method']} | {r['p']:.3f} | {r['r']:.3f} | "
        f"{r['ate']:.4g} | {1e3 * r['s']:.1f} | {r['rel']:.2f} |"
        for r in rows
    ]
    return "\n".join([head, *body])


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    seeds = SEEDS
    if "--seeds" in argv:
        seeds = SEEDS[: int(argv[argv.index("--seeds") + 1])]
    if quick:
        seeds = SEEDS[:1]
    rows = run(seeds)
    text = table(rows)
    print(text)
    if quick:
        return
    section = (
        f"## Robust methods on seeded outliers (issue: robust back-ends)\n\n"
        f"Command: `.venv/bin/python benchmarks/robust.py`. gtsam {importlib.metadata.version('gtsam')}, "
        f"loopsieve {loopsieve.__version__}; {time.strftime('%Y-%m-%d')}. Random outliers "
        f"(`loopsieve.inject`, seeds {', '.join(map(str, seeds))}); medians over seeds; every method at its "
        "documented defaults; ATE = the paper's ATE against the least-squares optimum of the clean graph.\n\n"
        + text
    )
    path = write_section("robust", section)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
