"""Benchmark: every registered robust method's time as a multiple of least squares on the clean graph
(issue 13's budget: within 10× for every robust method, 5× for cps), one fresh child process per run.

    .venv/bin/python benchmarks/budget.py            # manhattan and sphere2500, 30 % random and mixed
    .venv/bin/python benchmarks/budget.py --quick    # manhattan only

Each run: the bundled graph with outliers injected (seed 1), then `loopsieve.optimize(graph, method)`
timed alone, every method at its defaults. The yardstick, `l2 clean`, is the best of three least-squares
solves of the graph before injection. A run longer than the timeout (env BUDGET_TIMEOUT, s) is reported
as such. Writes the ``budget`` section of RESULTS.md.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

TIMEOUT = float(os.environ.get("BUDGET_TIMEOUT", "60"))
CASES = [
    ("manhattan", "random", 30),
    ("manhattan", "mixed", 30),
    ("sphere2500", "random", 30),
    ("sphere2500", "mixed", 30),
]


def child(ds: str, scheme: str, pct: int, method: str) -> None:
    import loopsieve as ls

    g = ls.read(ds)
    if method == "l2 clean":
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            ls.optimize(g, "l2")
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"seconds": best}))
        return
    g, _ = ls.inject(g, scheme=scheme, outliers=pct, seed=1)
    t0 = time.perf_counter()
    ls.optimize(g, method)
    print(json.dumps({"seconds": time.perf_counter() - t0}))


def run(ds: str, scheme: str, pct: int, method: str) -> float | None:
    cmd = [sys.executable, __file__, "--child", ds, scheme, str(pct), method]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, check=True)
    except subprocess.TimeoutExpired:
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])["seconds"]


def main(quick: bool) -> None:
    import loopsieve as ls
    from loopsieve.optimize import method_names

    methods = [m for m in method_names() if m != "l2"]
    cases = [c for c in CASES if not quick or c[0] == "manhattan"]
    rows = []
    clean: dict[str, float] = {}
    for ds, scheme, pct in cases:
        if ds not in clean:
            clean[ds] = run(ds, scheme, pct, "l2 clean") or float("nan")
        cells = {}
        for m in methods:
            cells[m] = run(ds, scheme, pct, m)
            print(ds, scheme, pct, m, cells[m], flush=True)
        rows.append((ds, scheme, pct, cells))

    def cell(t: float | None, base: float) -> str:
        if t is None:
            return f"> {TIMEOUT:.0f} s"
        return f"{t:.2f} s ({t / base:.0f}×)"

    lines = [
        "## Budget: robust methods against least squares on the clean graph (issue 13)",
        "",
        f"Command: `.venv/bin/python benchmarks/budget.py` (loopsieve {ls.__version__}, commit {_commit()}; "
        "one fresh process per run on a shared 2-core machine, timeout "
        f"{TIMEOUT:.0f} s). Each method at its defaults on the bundled graph with outliers injected "
        "(seed 1); in brackets its time ÷ `l2 clean` (the best of three least-squares solves of the graph "
        "before injection). The issue's budget: ≤ 10× for every robust method, ≤ 5× for cps.",
        "",
        "| graph | l2 clean | " + " | ".join(methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    for ds, scheme, pct, cells in rows:
        base = clean[ds]
        lines.append(
            f"| {ds}, {pct} % {scheme} | {base * 1e3:.0f} ms | "
            + " | ".join(cell(cells[m], base) for m in methods)
            + " |"
        )
    counted = [(m, t, clean[ds]) for ds, _s, _p, cells in rows for m, t in cells.items()]
    ok = sum(1 for m, t, b in counted if t is not None and t <= (5 if m == "cps" else 10) * b)
    lines += ["", f"Within the budget: {ok} of {len(counted)} runs."]
    print("\n".join(lines))
    write_section("budget", "\n".join(lines))


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE
        )
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
    else:
        main(quick="--quick" in sys.argv)
