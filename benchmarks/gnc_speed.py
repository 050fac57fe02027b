"""Benchmark: GNC against least squares on the same graph, with pruning off and on (issue 13, item 3).

    .venv/bin/python benchmarks/gnc_speed.py            # writes RESULTS.md's gnc-speed section
    .venv/bin/python benchmarks/gnc_speed.py --quick    # manhattan only, prints only

Per graph (bundled, outliers from ``inject(..., seed=1)``), one process, one run each: ``l2`` on the
clean graph, ``l2`` on the graph with outliers (GNC's own first solve is this least-squares problem),
``gnc`` with ``prune=false`` and with ``prune=true`` (its default), each at its documented defaults;
then whether the two gnc runs give the same verdicts and how far apart their poses are (largest
coordinate difference, m) and their iteration counts.
"""

from __future__ import annotations

import pathlib
import platform
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402

CASES = [("manhattan", "mixed", 30), ("sphere2500", "random", 10), ("city10000", "random", 10)]


def timed(g, method: str, **params):
    t0 = time.perf_counter()
    r = loopsieve.optimize(g, method, **params)
    return time.perf_counter() - t0, r


def main(quick: bool) -> None:
    rows = []
    for ds, scheme, pct in CASES[:1] if quick else CASES:
        clean = loopsieve.read(ds)
        g, _ = loopsieve.inject(clean, scheme=scheme, outliers=pct, seed=1)
        t_clean, _ = timed(clean, "l2")
        t_l2, _ = timed(g, "l2")
        t_off, off = timed(g, "gnc", prune=False)
        t_on, on = timed(g, "gnc", prune=True)
        row = {
            "graph": f"{ds}, {pct} % {scheme}",
            "clean": t_clean,
            "l2": t_l2,
            "off": t_off,
            "on": t_on,
            "it": (off.iterations, on.iterations),
            "same": bool(np.array_equal(off.accepted, on.accepted)),
            "dpos": float(np.abs(off.graph.poses - on.graph.poses).max()),
        }
        rows.append(row)
        print(row, flush=True)
    if quick:
        return
    lines = [
        "## GNC against least squares on the same graph (issue 13, item 3)",
        "",
        "Command: `.venv/bin/python benchmarks/gnc_speed.py`. 2 cores (shared machine), "
        f"{platform.machine()}, Python {platform.python_version()}, loopsieve {loopsieve.__version__}; "
        f"{time.strftime('%Y-%m-%d')}. "
        "One run each, one process. `gnc` at its defaults (TLS, μ step 1.4, inner tolerance 1e-5); "
        "`prune` is its default since GNC's last weighted solve is no longer repeated on the full structure "
        "(docs/methods.md, Pruning). Ratio: gnc time ÷ l2 time on the same graph (the target: ≤ 3).",
        "",
        "| graph | l2 clean s | l2 s | gnc prune off s | gnc prune on s | gnc ÷ l2 (off → on) "
        "| iterations off / on | same verdicts | largest pose difference m |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['graph']} | {r['clean']:.3f} | {r['l2']:.2f} | {r['off']:.2f} | {r['on']:.2f} | "
            f"{r['off'] / r['l2']:.1f}× → {r['on'] / r['l2']:.1f}× | {r['it'][0]} / {r['it'][1]} | "
            f"{'yes' if r['same'] else '**no**'} | {r['dpos']:.1e} |"
        )
    print(write_section("gnc-speed", "\n".join(lines)))


if __name__ == "__main__":
    main("--quick" in sys.argv)
