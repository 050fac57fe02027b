"""Benchmark: the numeric factorisations on 1 and on N threads (issue 13, item 5), in one process.

    .venv/bin/python benchmarks/threads.py            # writes RESULTS.md's threads section
    .venv/bin/python benchmarks/threads.py --quick    # prints only

Per case: the same call with ``loopsieve.set_threads(1)`` and with ``set_threads(N)`` (N = every
core), alternating, three times each; the median wall time of the call and of its factorisations,
the largest factorisation's estimated operations (``system["factor_flops_peak"]``), the threads it
used (``system["factor_threads"]``: factorisations of 1e7–1e9 estimated operations run ours on a split
of the elimination tree, one part per thread, those of ≥ 3e9 faer's on the threads; in between and
below, one), and whether the results are bit for bit the same (poses, cost, verdicts).
"""

from __future__ import annotations

import os
import pathlib
import platform
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402

#: (dataset, scheme, outliers %, method, extra parameters)
CASES = [
    ("manhattan", None, 0, "l2", {}),
    ("sphere2500", None, 0, "l2", {}),
    ("city10000", None, 0, "l2", {}),
    ("garage", None, 0, "l2", {}),
    ("sphere2500", "mixed", 30, "dcs", {}),
    ("sphere2500", "random", 20, "l2", {"max_iterations": 3}),
    ("garage", "random", 20, "l2", {"max_iterations": 3}),
    ("sphere2500", "random", 30, "huber", {"max_iterations": 10}),
    ("city10000", "random", 10, "l2", {"max_iterations": 3}),
    ("city10000", "random", 30, "l2", {"max_iterations": 3}),
    ("city10000", "mixed", 50, "cps", {}),
]
REPEATS = 3


def graph(ds: str, scheme, pct: float):
    g = loopsieve.read(ds)
    if pct:
        g, _ = loopsieve.inject(g, scheme=scheme, outliers=pct, seed=1)
    return g


def main(quick: bool) -> None:
    n = os.cpu_count() or 1
    before = loopsieve.threads()
    rows = []
    try:
        for ds, scheme, pct, method, extra in CASES[:3] if quick else CASES:
            g = graph(ds, scheme, pct)
            times = {1: [], n: []}
            facts = {1: [], n: []}
            results = {}
            for _ in range(REPEATS):
                for t in (1, n):
                    loopsieve.set_threads(t)
                    t0 = time.perf_counter()
                    r = loopsieve.optimize(g, method, **extra)
                    times[t].append(time.perf_counter() - t0)
                    facts[t].append(r.timings["factorize"])
                    results[t] = r
            a, b = results[1], results[n]
            same = (
                np.array_equal(a.graph.poses, b.graph.poses)
                and a.cost == b.cost
                and np.array_equal(a.accepted, b.accepted)
            )
            row = {
                "case": f"{ds}"
                + (f", {pct:g} % {scheme}" if pct else "")
                + f", {method}"
                + (f" ({extra['max_iterations']} iterations)" if "max_iterations" in extra else ""),
                "flops": b.system["factor_flops_peak"],
                "threads": b.system["factor_threads"],
                "t1": statistics.median(times[1]),
                "tn": statistics.median(times[n]),
                "f1": statistics.median(facts[1]),
                "fn": statistics.median(facts[n]),
                "same": same,
            }
            rows.append(row)
            print(row, flush=True)
    finally:
        loopsieve.set_threads(before)
    if quick:
        return
    lines = [
        "## Threads: factorisations on 1 and on N threads (issue 13, item 5)",
        "",
        f"Command: `.venv/bin/python benchmarks/threads.py`. {n} cores (shared machine), "
        f"{platform.machine()}, Python {platform.python_version()}, loopsieve {loopsieve.__version__}; "
        f"{time.strftime('%Y-%m-%d')}. Each case run {REPEATS}× per setting, alternating, in one process; "
        "medians. Outliers: `inject(..., seed=1)`. Factorisations estimated at 1e7–1e9 operations "
        "(Σ c_j² over the factor's columns) run ours on a split of the elimination tree (one part per "
        "thread, then the ancestors), those at ≥ 3e9 faer's on the threads (before 2026-12-17: ≥ 1e10), the "
        "others one thread; "
        "'threads used' is the most any factorisation of the run used.",
        "",
        f"| case | largest factorisation (ops) | threads used | time s, 1 → {n} threads | ratio | "
        "factorisations s | bit for bit the same |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['flops']:.2e} | {r['threads']} | {r['t1']:.3f} → {r['tn']:.3f} | "
            f"{r['t1'] / r['tn']:.2f}× | {r['f1']:.3f} → {r['fn']:.3f} | {'yes' if r['same'] else '**no**'} |"
        )
    print(write_section("threads", "\n".join(lines)))


if __name__ == "__main__":
    main("--quick" in sys.argv)
