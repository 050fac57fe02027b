"""Benchmark: loopsieve's least-squares solve against GTSAM's LM and GN, same graphs, same
initial guess (the file's vertices, or composed odometry for edges-only files), one run.

    .venv/bin/python benchmarks/solve.py                  # every dataset, writes RESULTS.md
    .venv/bin/python benchmarks/solve.py manhattan garage # a subset, prints only

Wall time is the median over interleaved repeats of the optimiser call alone (GTSAM: optimizer construction
and optimize(); loopsieve: optimize(), which includes building its problem and the symbolic
factorisation). Peak memory is measured in a fresh child process per solver as the growth of the
resident set during the solve (the peak VmHWM, reset just before the solve, minus the resident set
then), after a warm-up solve of a small
graph so that lazy initialisation is not counted. A GTSAM run "fails" when its solution is more than
1e-4 of the trajectory's extent away from ours (the tolerance of tests/test_gtsam_parity.py, which
covers the small difference of the two error conventions) or GTSAM raised; ratios are taken against
GTSAM's faster optimiser among those that did not fail.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import gtsam_peer  # noqa: E402
import loopsieve  # noqa: E402

DATASETS = [
    "manhattan",
    "m3500",
    "intel-vertigo",
    "csail",
    "city10000",
    "bicocca-strict",
    "intel",
    "sphere2500",
    "garage",
    "torus3d",
]
MAX_ITERATIONS = 200


def repeats_for(graph) -> int:
    size = graph.num_edges * (1 if graph.dim == 2 else 6)
    return 7 if size < 10_000 else 5 if size < 40_000 else 3


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _reset_peak() -> int:
    """Resets the peak resident set (Linux: writing 5 to clear_refs) and returns the current one, KiB."""
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    return _status_kb("VmRSS")


def child(name: str, solver: str) -> None:
    """Runs one solve and prints {"peak_mb": ...}: growth of the resident set during the solve."""
    warm = loopsieve.read("smallgrid3d" if loopsieve.read(name).dim == 3 else "ring")
    if solver == "ours":
        loopsieve.optimize(warm)
    else:
        fg, values = gtsam_peer.build(warm)
        gtsam_peer.optimize_built(fg, values, solver, 10)
    g = loopsieve.read(name)
    if solver == "ours":
        before = _reset_peak()
        loopsieve.optimize(g, max_iterations=MAX_ITERATIONS)
    else:
        fg, values = gtsam_peer.build(g)
        before = _reset_peak()
        gtsam_peer.optimize_built(fg, values, solver, MAX_ITERATIONS)
    peak = _status_kb("VmHWM")
    print(json.dumps({"peak_mb": max(0, peak - before) / 1024}))


def peak_memory(name: str, solver: str) -> float:
    out = subprocess.run(
        [sys.executable, __file__, "--child", name, solver], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])["peak_mb"]


def bench(name: str) -> dict:
    g = loopsieve.read(name)
    reps = repeats_for(g)
    built = {alg: gtsam_peer.build(g) for alg in ("lm", "gn")}
    ours_t, ours1_t, res = [], [], None
    times: dict[str, list[float]] = {"lm": [], "gn": []}
    outs: dict[str, tuple] = {}
    # interleaved — ours, GTSAM LM, GTSAM GN, again — so that a slow spell of a shared machine
    # falls on all three alike; GTSAM's slow runs (torus3d LM ~20 s) are not repeated
    for _ in range(reps):
        t0 = time.perf_counter()
        res = loopsieve.optimize(g, max_iterations=MAX_ITERATIONS)
        ours_t.append(time.perf_counter() - t0)
        # the same on one thread (pip's GTSAM is single-threaded)
        loopsieve.set_threads(1)
        t0 = time.perf_counter()
        loopsieve.optimize(g, max_iterations=MAX_ITERATIONS)
        ours1_t.append(time.perf_counter() - t0)
        loopsieve.set_threads(0)
        for alg, (fg, values) in built.items():
            if times[alg] and times[alg][0] > 5.0:
                continue
            t0 = time.perf_counter()
            outs[alg] = gtsam_peer.optimize_built(fg, values, alg, MAX_ITERATIONS)
            times[alg].append(time.perf_counter() - t0)
    row = {
        "dataset": name,
        "dim": g.dim,
        "poses": g.num_poses,
        "edges": g.num_edges,
        "ours_s": statistics.median(ours_t),
        "ours_1_thread_s": statistics.median(ours1_t),
        "ours_threads": res.system["factor_threads"],
        "ours_iterations": res.iterations,
        "ours_factorizations": res.system["factorizations"],
        "ours_cost": res.cost,
        "ours_converged": res.converged,
        "per_iteration_ms": {
            k: 1e3 * res.timings[k] / res.iterations for k in ("linearize", "factorize", "solve")
        },
        "setup_ms": 1e3 * res.timings["setup"],
        "ours_peak_mb": peak_memory(name, "ours"),
    }
    for alg in ("lm", "gn"):
        result, iterations, note = outs[alg]
        poses = gtsam_peer.poses_of(result, g)
        cost = g.with_poses(poses).cost()
        deviation = float(np.abs(poses[:, : g.dim] - res.graph.positions).max() / res.graph.extent)
        failed = iterations < 0 or deviation > 1e-4
        row[f"gtsam_{alg}"] = {
            "s": statistics.median(times[alg]),
            "iterations": iterations,
            "our_cost_at_result": cost,
            "deviation": deviation,
            "failed": failed,
            "note": note,
            "peak_mb": peak_memory(name, alg),
        }
    ok = [row[f"gtsam_{a}"] for a in ("lm", "gn") if not row[f"gtsam_{a}"]["failed"]]
    best = min((r["s"] for r in ok), default=None)
    row["ratio"] = None if best is None else best / row["ours_s"]
    row["ratio_1_thread"] = None if best is None else best / row["ours_1_thread_s"]
    row["gtsam_best_peak_mb"] = min((r["peak_mb"] for r in ok), default=None)
    return row


def fmt_row(r: dict) -> str:
    def peer(a):
        x = r[f"gtsam_{a}"]
        tag = " FAIL" if x["failed"] else ""
        return f"{1e3 * x['s']:.1f} ({x['iterations']} it{tag})"

    pi = r["per_iteration_ms"]
    ratio = "—" if r["ratio"] is None else f"{r['ratio']:.1f}×"
    ratio1 = "—" if r["ratio"] is None else f"{r['ratio_1_thread']:.1f}×"
    target = 5.0 if r["dim"] == 2 else 3.0
    met = "—" if r["ratio"] is None else ("yes" if r["ratio"] >= target else "**no**")
    mem = r["gtsam_best_peak_mb"]
    mem_s = "—" if mem is None else f"{r['ours_peak_mb']:.0f} / {mem:.0f}"
    return (
        f"| {r['dataset']} | {r['dim']}D | {r['poses']} | {r['edges']} | {1e3 * r['ours_s']:.1f} "
        f"({r['ours_iterations']} it, {r['ours_factorizations']} fact., {r['ours_threads']} thr.) | "
        f"{1e3 * r['ours_1_thread_s']:.1f} | {peer('lm')} | {peer('gn')} | "
        f"{ratio} | {ratio1} | {met} | "
        f"{r['ours_cost']:.6g} | {pi['linearize']:.2f} / {pi['factorize']:.2f} / {pi['solve']:.2f} | "
        f"{mem_s} |"
    )


def table(rows: list[dict]) -> str:
    head = (
        "| dataset | dim | poses | edges | loopsieve ms | loopsieve 1 thread ms | GTSAM LM ms | "
        "GTSAM GN ms | speed-up vs faster GTSAM | on 1 thread | target met (5× 2D, 3× 3D) | our χ² | "
        "ms/iteration lin / fact / solve | peak MB ours / GTSAM |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    return head + "\n" + "\n".join(fmt_row(r) for r in rows)


def main(argv: list[str]) -> None:
    if argv[:1] == ["--child"]:
        child(argv[1], argv[2])
        return
    names = argv or DATASETS
    rows = []
    for n in names:
        r = bench(n)
        rows.append(r)
        print(fmt_row(r), flush=True)
    text = table(rows)
    print(text)
    if not argv:
        section = (
            f"## Least-squares solve (issue: engine foundation)\n\n"
            f"Command: `.venv/bin/python benchmarks/solve.py` (also `make bench`). "
            f"Machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python "
            f"{platform.python_version()}, gtsam {importlib.metadata.version('gtsam')}, loopsieve "
            f"{loopsieve.__version__}; {time.strftime('%Y-%m-%d')}.\n\n"
            "Same initial guess for both (the file's vertices; composed odometry for csail). "
            "Both stop at a relative cost decrease of 1e-10. Wall time: median of 3–7 repeats of the "
            "optimiser call, interleaved (ours, GTSAM LM, GTSAM GN, ours, …) so that a slow spell of "
            "the shared machine falls on all alike; 'fact.': our numeric factorisations (the last, "
            "confirming step reuses the factor: `reuse_factorization`). A GTSAM run marked FAIL raised, "
            "or ended more than 1e-4 of the trajectory's extent away from our optimum (a different "
            "local minimum, or none). Peak MB: growth of the resident set during the solve, in a "
            "fresh process. loopsieve at its default threads (every core: 'thr.' is the most any of its "
            "factorisations used — those of 1e7–1e9 estimated operations run on a split of the "
            "elimination tree, docs/methods.md 'Threads') and, interleaved with it, on one thread; "
            "pip's GTSAM is single-threaded (built without TBB). 'target met' is judged at the "
            "default threads.\n\n" + text
        )
        path = write_section("solve", section)
        (HERE / "solve_results.json").write_text(json.dumps(rows, indent=2) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
