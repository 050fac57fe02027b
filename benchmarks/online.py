"""Online replay against its peers on the same stream (issue: online robust PGO).

    .venv/bin/python benchmarks/online.py                       # all cases, writes RESULTS.md + online.png
    .venv/bin/python benchmarks/online.py --datasets manhattan  # one dataset
    .venv/bin/python benchmarks/online.py --case manhattan dcs 1   # one case as JSON (a child process)

The stream: poses in id order, each edge when its newer pose arrives, an update after every ``every``
poses (1 for manhattan; larger for the 10k-pose graphs, to keep the run under an hour — the same
batching for every peer). Graphs: the dataset with 30 % mixed outliers (``loopsieve.inject``, seed 1)
for the robust methods, the clean dataset for least squares.

Peers in the same run: GTSAM's ISAM2 (pip ``gtsam``, default parameters, one ``update`` per batch and
``calculateEstimate``) with Gaussian loop closures (clean graph) and with DCS noise models (Φ = 1) on the
loop closures (outlier graph), fed the same factors (``loopsieve.to_gtsam``) and initial values (the
previous estimate composed with the odometry); and our own batch method re-run from scratch on the graph
so far, timed at ``--batch-samples`` evenly spaced updates that solved (re-running it at every update
would take hours; the samples give its latency distribution).

Every case runs in a fresh process (peak memory = growth of the resident set; RSS is also sampled at
25 / 50 / 75 / 100 % of the poses, which shows whether memory grows linearly).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import resource
import subprocess
import sys
import time

import numpy as np

import loopsieve as ls

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

CASES = {  # dataset: update every N poses
    "manhattan": 1,
    "sphere2500": 5,
    "city10000": 20,
}
#: cases left out (none since batch cps on sphere2500 with 30 % mixed outliers takes seconds, not
#: minutes: stage A's low-rank updates)
SKIP: set[tuple[str, str]] = set()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _graph(dataset: str, method: str):
    clean = ls.read(dataset)
    if method == "l2":
        return clean, None
    bad, labels = ls.inject(clean, scheme="mixed", outliers="30%", seed=1)
    return bad, labels


def _ate(poses: np.ndarray, dataset: str) -> float:
    return float(ls.ate(poses, ls.truth(dataset).poses))


def _precision_recall(accepted: np.ndarray, labels) -> tuple[float, float]:
    if labels is None:
        return float("nan"), float("nan")
    n = len(accepted)
    a = ls.acceptance(accepted, labels.is_outlier(n), mask=labels.loop_closure_mask(n))
    return a["precision"], a["recall"]


def case_ours(dataset: str, method: str, every: int, batch_samples: int) -> dict:
    g, labels = _graph(dataset, method)
    rss0 = _rss_mb()
    marks = {int(g.num_poses * q): q for q in (0.25, 0.5, 0.75, 1.0)}
    rss = {}

    def progress(poses: int, total: int) -> bool:
        for m, q in marks.items():
            if poses >= m and q not in rss:
                rss[q] = _rss_mb() - rss0
        return True

    t0 = time.perf_counter()
    rep = ls.replay(g, method, every=every, progress=progress)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - rss0
    t1 = time.perf_counter()
    batch = ls.optimize(g, method)
    batch_s = time.perf_counter() - t1
    lc = g.is_loop_closure
    agree = float(np.mean(rep.result.accepted[lc] == batch.accepted[lc])) if lc.any() else 1.0
    out = {
        "dataset": dataset,
        "method": method,
        "every": every,
        "poses": g.num_poses,
        "edges": g.num_edges,
        "latency": rep.latency(),
        "wall_s": wall,
        "flips": len(rep.steps["flipped_edge"]),
        "agreement": agree,
        "ate": _ate(rep.result.poses, dataset),
        "batch_ate": _ate(batch.poses, dataset),
        "batch_s": batch_s,
        "precision_recall": _precision_recall(rep.result.accepted, labels),
        "rss_mb": {str(q): v for q, v in sorted(rss.items())},
        "peak_mb": peak,
        "update_iterations": rep.update_iterations,
        "step_seconds": rep.steps["seconds"].tolist(),
        "step_poses": rep.steps["poses"].tolist(),
    }
    if batch_samples and method != "l2":
        solved = np.flatnonzero(rep.steps["solved"])
        picks = solved[np.linspace(0, len(solved) - 1, batch_samples).round().astype(int)]
        times = []
        for i in picks:
            prefix = g.prefix(int(rep.steps["poses"][i]))
            t = time.perf_counter()
            ls.optimize(prefix, method)
            times.append(time.perf_counter() - t)
        out["batch_rerun_ms"] = [1e3 * t for t in times]
    return out


def case_isam2(dataset: str, robust: bool, every: int) -> dict:
    import gtsam

    from loopsieve.interop import id_to_key

    g, _ = _graph(dataset, "dcs" if robust else "l2")
    fg, values = ls.to_gtsam(g, anchor=True, anchor_sigma=1e-6)
    ne = g.num_edges
    f_ix, t_ix = g.edge_index
    newer = np.maximum(f_ix, t_ix)
    odo_into = {int(t_ix[k]): k for k in np.flatnonzero(g.is_odometry & (t_ix == f_ix + 1))}
    order = np.argsort(newer, kind="stable")
    odo = g.is_odometry
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    pose3 = g.dim == 3
    at = (lambda v, k: v.atPose3(k)) if pose3 else (lambda v, k: v.atPose2(k))
    est = None
    lat, ptr = [], 0
    rss0 = _rss_mb()
    nf, nv = gtsam.NonlinearFactorGraph(), gtsam.Values()
    wall0 = time.perf_counter()
    t_step = time.perf_counter()
    for v in range(g.num_poses):
        key = id_to_key(int(g.ids[v]))
        if v == 0:
            nv.insert(key, at(values, key))
            nf.add(fg.at(ne))  # the anchor
        else:  # the previous estimate composed with the odometry (else the file's relative pose)
            prev_key = id_to_key(int(g.ids[v - 1]))
            prev = at(nv, prev_key) if nv.exists(prev_key) else at(est, prev_key)
            e = odo_into.get(v)
            rel = fg.at(e).measured() if e is not None else at(values, prev_key).between(at(values, key))
            nv.insert(key, prev.compose(rel))
        while ptr < ne and newer[order[ptr]] <= v:
            e = int(order[ptr])
            f = fg.at(e)
            if robust and not odo[e]:
                dcs = gtsam.noiseModel.mEstimator.DCS.Create(1.0)
                f = f.cloneWithNewNoiseModel(gtsam.noiseModel.Robust.Create(dcs, f.noiseModel()))
            nf.add(f)
            ptr += 1
        if (v + 1) % every and v + 1 != g.num_poses:
            continue
        isam.update(nf, nv)
        est = isam.calculateEstimate()
        lat.append(time.perf_counter() - t_step)
        nf, nv = gtsam.NonlinearFactorGraph(), gtsam.Values()
        t_step = time.perf_counter()
    wall = time.perf_counter() - wall0
    from loopsieve.interop import poses_from_gtsam

    poses = poses_from_gtsam(est, g)
    ms = np.array(lat) * 1e3
    return {
        "dataset": dataset,
        "method": "ISAM2 DCS Φ=1" if robust else "ISAM2 Gaussian",
        "every": every,
        "latency": {
            "updates": len(ms),
            "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()),
            "total_s": float(ms.sum() / 1e3),
        },
        "wall_s": wall,
        "ate": _ate(poses, dataset),
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - rss0,
        "step_seconds": (ms / 1e3).tolist(),
    }


def _child(args: list[str]) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--case", *args], capture_output=True, text=True, check=False
    )
    if out.returncode:
        return {"error": (out.stderr.strip().splitlines() or ["?"])[-1][:200]}
    return json.loads(out.stdout)


def _f(x, digits=3) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{digits}g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", default=",".join(CASES))
    ap.add_argument("--batch-samples", type=int, default=4)
    ap.add_argument("--from-json", action="store_true", help="rewrite RESULTS.md from online_results.json")
    ap.add_argument("--case", nargs="+")
    ap.add_argument(
        "--pairs",
        type=int,
        default=1,
        help="run least squares and Gaussian ISAM2 N times each, alternating, per dataset (the row: "
        "the run of median p99; the ratio: the median of the N paired ratios)",
    )
    ap.add_argument(
        "--stored",
        default="",
        help="DATASET:WHAT,… rows taken from online_results.json instead of re-run (e.g. "
        "city10000:isam2-dcs, "
        "which does not finish in 20 min)",
    )
    a = ap.parse_args()
    if a.from_json:
        write(json.loads((HERE / "online_results.json").read_text()))
        return
    if a.case:
        dataset, what, every = a.case[0], a.case[1], int(a.case[2])
        if what.startswith("isam2"):
            r = case_isam2(dataset, what == "isam2-dcs", every)
        else:
            r = case_ours(dataset, what, every, a.batch_samples)
        print(json.dumps(r))
        return
    rows = []
    stored = {tuple(x.split(":")) for x in a.stored.split(",") if x}
    before = json.loads((HERE / "online_results.json").read_text()) if stored else []
    for d in a.datasets.split(","):
        every = CASES.get(d, 1)
        if a.pairs > 1:
            runs = {"l2": [], "isam2": []}
            for _ in range(a.pairs):
                for what in runs:
                    print(f"{d} {what} (every {every}, paired) …", file=sys.stderr, flush=True)
                    runs[what].append(_child([d, what, str(every), "--batch-samples", "0"]))
            rows.extend(_paired(d, runs))
            (HERE / "online_results.json").write_text(json.dumps(rows) + "\n")
        for what in ("l2", "isam2", "dcs", "cps", "isam2-dcs"):
            if (d, what) in SKIP or (a.pairs > 1 and what in ("l2", "isam2")):
                continue
            if (d, what) in stored:
                label = {"isam2": "ISAM2 Gaussian", "isam2-dcs": "ISAM2 DCS Φ=1"}.get(what, what)
                old = [r for r in before if r["dataset"] == d and r["method"] in (what, label)]
                if old:
                    rows.append(old[0] | {"stored": True})
                    continue
            print(f"{d} {what} (every {every}) …", file=sys.stderr, flush=True)
            r = _child([d, what, str(every), "--batch-samples", str(a.batch_samples)])
            r.setdefault("dataset", d)
            r.setdefault("method", what)
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items() if not k.startswith("step_")}), file=sys.stderr)
            (HERE / "online_results.json").write_text(json.dumps(rows) + "\n")  # what is done so far
            write(rows)
    (HERE / "online_results.json").write_text(json.dumps(rows) + "\n")
    write(rows)


def _args() -> str:
    """The command line's arguments as given (for the section's command), without `--from-json`
    (which rewrites the section: give it the run's other arguments to keep its command)."""
    return "".join(" " + x for x in sys.argv[1:] if x != "--from-json")


def _paired(dataset: str, runs: dict[str, list[dict]]) -> list[dict]:
    """The rows of N alternating runs of least squares and ISAM2: each the run of median p99, with
    every run's p99 and the paired ratios (ours ÷ ISAM2 of the same round)."""
    ratios = [o["latency"]["p99_ms"] / i["latency"]["p99_ms"] for o, i in zip(runs["l2"], runs["isam2"])]
    out = []
    for what, rs in runs.items():
        p99 = [r["latency"]["p99_ms"] for r in rs]
        r = dict(rs[int(np.argsort(p99)[len(p99) // 2])])
        r.setdefault("dataset", dataset)
        r.setdefault("method", what)
        out.append(r | {"p99_runs_ms": p99, "paired_ratios": ratios})
    return out


def _ratios(rows: list[dict]) -> list[str]:
    """Per dataset: our p99 against ISAM2's on the same stream, and the batch re-run against ours."""
    out = []
    for d in dict.fromkeys(r["dataset"] for r in rows):
        p99 = {r["method"]: r["latency"]["p99_ms"] for r in rows if r["dataset"] == d and "latency" in r}
        parts = []
        for ours, peer in (("l2", "ISAM2 Gaussian"), ("dcs", "ISAM2 DCS Φ=1"), ("cps", "ISAM2 DCS Φ=1")):
            paired = [r for r in rows if r["dataset"] == d and r["method"] == ours and r.get("paired_ratios")]
            if ours == "l2" and paired:
                q = paired[0]["paired_ratios"]
                parts.append(
                    f"l2 ÷ {peer} {np.median(q):.2f} (median of {len(q)} alternating pairs of runs, "
                    f"{min(q):.2f}–{max(q):.2f})"
                )
            elif ours in p99 and peer in p99:
                parts.append(f"{ours} ÷ {peer} {p99[ours] / p99[peer]:.2f}")
        for r in rows:
            if r["dataset"] == d and r["method"] == "cps" and r.get("batch_rerun_ms"):
                last = r["batch_rerun_ms"][-1]
                parts.append(f"batch cps re-run at the last solving update ÷ cps {last / p99['cps']:.1f}×")
        if parts:
            out.append(f"- {d}, p99: " + "; ".join(parts) + ".")
    return out


def write(rows: list[dict]) -> None:
    from results_file import write_section

    lines = [
        "## Online replay (issue: online robust PGO)",
        "",
        f"Command: `.venv/bin/python benchmarks/online.py{_args()}`. "
        f"Machine: 2 cores (shared), {platform.machine()}, "
        f"Python {platform.python_version()}, loopsieve {ls.__version__}; {time.strftime('%Y-%m-%d')}.",
        "",
        "The stream: poses in id order, each edge when its newer pose arrives, one update per `every` poses "
        "(the same for every peer). Robust methods and ISAM2 with DCS on the dataset with 30 % mixed "
        "outliers "
        "(seed 1); least squares and Gaussian ISAM2 on the clean dataset. Latency: wall time per update "
        "(adding the batch + the update; ISAM2: `update` + `calculateEstimate`). Agreement: share of loop "
        "closures whose final verdict equals the batch method's on the whole graph. ATE: the paper's ATE "
        "against `loopsieve.truth(dataset)` (the least-squares optimum of the cleaned dataset, the paper's "
        "protocol). Batch re-run: our batch method from scratch on the "
        "graph so far, at evenly spaced updates that solved (the median of the samples, and the last, at "
        "the stream's last solving update: re-running it at every loop closure costs about that at the "
        "end of the stream, where its p99 lies). Memory: growth of the resident "
        "set at "
        "25 / 50 / 75 / 100 % of the poses. Our sessions at their default budget of one Gauss–Newton step "
        "per update (`update_iterations=1`; ISAM2 too takes one step per update; an update that has not "
        "converged leaves the rest to the next, docs/online.md)."
        + (
            " Rows taken from the previous run's `online_results.json` (`--stored`): "
            + ", ".join(f"{r['dataset']} {r['method']}" for r in rows if r.get("stored"))
            + "."
            if any(r.get("stored") for r in rows)
            else ""
        )
        + (
            " Least squares and Gaussian ISAM2 ran in alternating pairs (`--pairs`, each pair one after "
            "the other on the same stream): their rows are the run of median p99, the ratios below the "
            "median of the pairs' ratios (on this shared machine one run's p99 moves by 20–40 % from one "
            "hour to the next; a pair's ratio by far less)."
            if any(r.get("paired_ratios") for r in rows)
            else ""
        ),
        "",
        "| dataset | every | method | updates | p50 ms | p99 ms | max ms | total s | final-check ms | flips "
        "| agreement with batch | ATE m (batch) | precision / recall "
        "| batch re-run ms: median / last (× our p99) | RSS MB at 25/50/75/100 % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['dataset']} | | {r['method']} | error: {r['error']} |" + " |" * 11)
            continue
        lat = r["latency"]
        pr = r.get("precision_recall")
        prs = "—" if not pr or not np.isfinite(pr[0]) else f"{pr[0]:.4f} / {pr[1]:.4f}"
        rerun = r.get("batch_rerun_ms")
        rer = (
            "—"
            if not rerun
            else f"{np.median(rerun):.0f} / {rerun[-1]:.0f} ({np.median(rerun) / lat['p99_ms']:.1f}× / "
            f"{rerun[-1] / lat['p99_ms']:.1f}×)"
        )
        rss = r.get("rss_mb")
        rss_s = " / ".join(f"{v:.0f}" for v in rss.values()) if rss else f"peak {r.get('peak_mb', 0):.0f}"
        batch_ate = f" ({_f(r['batch_ate'])})" if "batch_ate" in r else ""
        agree = f"{100 * r['agreement']:.2f} %" if "agreement" in r else "—"
        lines.append(
            f"| {r['dataset']} | {r['every']} | {r['method']} | {lat['updates']} | {lat['p50_ms']:.2f} "
            f"| {lat['p99_ms']:.1f} | {lat['max_ms']:.0f} | {lat['total_s']:.1f} "
            f"| {_f(lat['final_s'] * 1e3) if 'final_s' in lat else '—'} "
            f"| {r.get('flips', '—')} "
            f"| {agree} | {_f(r['ate'])}{batch_ate} | {prs} | {rer} | {rss_s} |"
        )
    lines += ["", *_ratios(rows), "", "![latency per update against the poses so far](online.png)"]
    write_section("online", "\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    datasets = list(dict.fromkeys(r["dataset"] for r in rows))
    fig, axes = plt.subplots(1, len(datasets), figsize=(5 * len(datasets), 3.6), squeeze=False)
    for ax, d in zip(axes[0], datasets):
        for r in rows:
            if r["dataset"] != d or "step_seconds" not in r:
                continue
            y = np.array(r["step_seconds"]) * 1e3
            x = np.array(r.get("step_poses", np.arange(1, len(y) + 1) * r["every"]))[: len(y)]
            ax.plot(x, np.maximum(y, 1e-3), ".", ms=1.5, label=r["method"], alpha=0.6)
        ax.set_yscale("log")
        ax.set_title(d)
        ax.set_xlabel("poses so far")
        ax.set_ylabel("update latency (ms)")
        ax.legend(markerscale=6, fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "online.png", dpi=110)


if __name__ == "__main__":
    main()
