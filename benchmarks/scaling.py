"""Benchmark: time and peak memory of the robust methods against the graph size and the outlier rate,
on synthetic Manhattan-world graphs (`loopsieve generate`), one fresh child process per run.

    .venv/bin/python benchmarks/scaling.py            # the whole study, writes RESULTS.md + scaling.png
    .venv/bin/python benchmarks/scaling.py --quick    # 10k and 30k poses only, prints only

Each run: generate the graph (seed 1), inject random outliers (seed 1; the given share of all loop
closures after injection), then time `loopsieve.optimize(graph, method)` alone. Peak memory is the
growth of the resident set during that call (VmHWM reset just before it, Linux). `l2 clean` is least
squares on the graph without outliers: the yardstick the issue measures the methods against. A run
that takes longer than the timeout is reported as such (the child is killed).
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

TIMEOUT = float(os.environ.get("SCALING_TIMEOUT", "240"))  # s per run
METHODS = ["l2 clean", "l2", "dcs", "gnc", "cps", "cps+"]
SIZES = [10_000, 30_000, 100_000]
RATES = [10, 30, 50]


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def child(poses: int, dim: int, percent: float, method: str) -> None:
    import loopsieve as ls

    g, truth = ls.generate("grid", poses=poses, dim=dim, seed=1)
    labels = None
    if method != "l2 clean":
        g, labels = ls.inject(g, scheme="random", outliers=percent, seed=1)
    name = "l2" if method == "l2 clean" else method
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    before = _status_kb("VmRSS")
    t0 = time.perf_counter()
    r = ls.optimize(g, name)
    seconds = time.perf_counter() - t0
    peak = _status_kb("VmHWM")
    e = ls.evaluate(r, truth, labels)
    acc = e["acceptance"] or {}
    print(
        json.dumps(
            {
                "seconds": seconds,
                "peak_mb": max(0, peak - before) / 1024,
                "ate": e["trajectory"]["ate"],
                "accepted_outliers": acc.get("accepted_outliers_count"),
                "rejected_inliers": acc.get("rejected_inliers_count"),
                "loop_closures": g.num_loop_closures,
                "converged": r.converged,
            }
        )
    )


def run(poses: int, dim: int, percent: float, method: str) -> dict:
    cmd = [sys.executable, __file__, "--child", str(poses), str(dim), str(percent), method]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, check=True)
    except subprocess.TimeoutExpired:
        return {"timeout": True}
    except subprocess.CalledProcessError as e:
        return {"error": (e.stderr or "").strip().splitlines()[-1:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _cell(r: dict) -> str:
    if r.get("timeout"):
        return f"> {TIMEOUT:.0f} s"
    if "error" in r:
        return "error"
    return f"{r['seconds']:.3g} s / {r['peak_mb']:.0f} MB"


def main(quick: bool) -> None:
    import loopsieve

    sizes = SIZES[:2] if quick else SIZES
    by_size: dict[tuple, dict] = {}
    for n in sizes:
        for m in METHODS:
            by_size[(n, m)] = r = run(n, 2, 30, m)
            print(f"2D {n} poses, 30 % outliers, {m}: {_cell(r)} {r}", flush=True)
    by_rate: dict[tuple, dict] = {}
    for p in RATES:
        for m in METHODS[1:]:
            by_rate[(p, m)] = r = by_size[(30_000, m)] if p == 30 else run(30_000, 2, p, m)
            print(f"2D 30000 poses, {p} % outliers, {m}: {_cell(r)} {r}", flush=True)
    spatial = {}
    for m in ("l2 clean", "l2", "dcs", "cps", "cps+"):
        spatial[m] = r = run(30_000, 3, 30, m)
        print(f"3D 30000 poses, 30 % outliers, {m}: {_cell(r)} {r}", flush=True)
    if quick:
        return

    lines = [
        "## Scaling: time and peak memory against poses and outlier rate (issue 13, item 6)",
        "",
        "Command: `.venv/bin/python benchmarks/scaling.py` (synthetic grid worlds, `loopsieve generate grid "
        "--seed 1`, random outliers `inject --seed 1`; one fresh process per run; timeout "
        f"{TIMEOUT:.0f} s). loopsieve {loopsieve.__version__} at commit {_commit()}, {platform.machine()}, "
        f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}.",
        "",
        "Cells: time of `optimize` / growth of the resident set during it. `l2 clean`: least squares "
        "on the graph before injection (the yardstick).",
        "",
        "| poses (2D, 30 % outliers) | " + " | ".join(METHODS) + " |",
        "|---|" + "---|" * len(METHODS),
    ]
    for n in sizes:
        lines.append(f"| {n:,} | " + " | ".join(_cell(by_size[(n, m)]) for m in METHODS) + " |")
    lines += ["", "| outliers (2D, 30,000 poses) | " + " | ".join(METHODS[1:]) + " |"]
    lines.append("|---|" + "---|" * len(METHODS[1:]))
    for p in RATES:
        lines.append(f"| {p} % | " + " | ".join(_cell(by_rate[(p, m)]) for m in METHODS[1:]) + " |")
    lines += ["", "| 3D, 30,000 poses, 30 % outliers | " + " | ".join(spatial) + " |"]
    lines.append("|---|" + "---|" * len(spatial))
    lines.append("| time / memory | " + " | ".join(_cell(r) for r in spatial.values()) + " |")
    lines += ["", "Accuracy of the same runs (ATE m / accepted outliers / rejected inliers):", ""]
    lines.append("| poses | " + " | ".join(METHODS[1:]) + " |")
    lines.append("|---|" + "---|" * len(METHODS[1:]))
    for n in sizes:
        cells = []
        for m in METHODS[1:]:
            r = by_size[(n, m)]
            cells.append(
                "—"
                if "ate" not in r
                else f"{r['ate']:.3g} / {r['accepted_outliers']} / {r['rejected_inliers']}"
            )
        lines.append(f"| {n:,} | " + " | ".join(cells) + " |")
    lines += ["", "![time against poses](scaling.png)"]
    _figure(sizes, by_size)
    write_section("scaling", "\n".join(lines))


def _commit() -> str:
    try:
        cmd = ["git", "rev-parse", "--short", "HEAD"]
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def _figure(sizes, by_size) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for m in METHODS:
        pts = [(n, by_size[(n, m)]["seconds"]) for n in sizes if "seconds" in by_size[(n, m)]]
        if pts:
            ax.loglog(*zip(*pts), marker="o", label=m)
    ax.axhline(TIMEOUT, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("poses (2D grid world, 30 % random outliers)")
    ax.set_ylabel("optimize time (s)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "scaling.png", dpi=110)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5])
    else:
        main(quick="--quick" in sys.argv)
