"""Benchmark: pruning (issue 13, item 1) — each method with ``prune=false`` and ``prune=true`` on
graphs whose false loop closures fill the Cholesky factor.

    .venv/bin/python benchmarks/prune.py                 # all graphs, writes RESULTS.md's prune section
    .venv/bin/python benchmarks/prune.py --graphs grid   # some of them (grid, sphere2500, city10000)
    .venv/bin/python benchmarks/prune.py --quick         # prints only, writes nothing

The grid takes ~1 min, sphere2500 a few; city10000 with 30 % mixed outliers is slow without
pruning (long solves on a filled factor).

Graphs: ``loopsieve.generate("grid", poses=10000, seed=1)`` with 30 % random outliers
(``inject(g, scheme="random", outliers=30, seed=1)``), and the bundled city10000 and sphere2500 with
30 % mixed outliers (``scheme="mixed"``, seed 1). Per method and graph, with pruning off and on: wall
time of one run (the machine is shared: times vary by ~10 %), iterations, the time in numeric
factorisations, in triangular solves (with pruning: the conjugate-gradient rounds) and in structure
re-analyses, the number of re-analyses and the most loop closures out of the structure at once;
then how far the pruned result is from the unpruned one: largest position difference relative to the
trajectory's extent, relative cost difference, and whether every verdict is the same.
"""

from __future__ import annotations

import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402

METHODS = ["l2", "dcs", "sc", "gnc", "maxmix", "cps"]


GRAPHS = ["grid", "sphere2500", "city10000"]


def graphs(names: list[str]):
    for name in names:
        if name == "grid":
            g, _ = loopsieve.generate("grid", poses=10000, seed=1)
            g, _ = loopsieve.inject(g, scheme="random", outliers=30, seed=1)
            yield "grid 10k, 30 % random", g
        else:
            g, _ = loopsieve.inject(loopsieve.read(name), scheme="mixed", outliers=30, seed=1)
            yield f"{name}, 30 % mixed", g


def gap(a: loopsieve.Result, b: loopsieve.Result) -> tuple[float, float, bool]:
    pa, pb = np.asarray(a.graph.poses), np.asarray(b.graph.poses)
    d = 3 if pa.shape[1] == 7 else 2
    extent = float(np.ptp(pa[:, :d], axis=0).max())
    poses = float(np.abs(pa[:, :d] - pb[:, :d]).max()) / extent
    cost = abs(a.cost - b.cost) / abs(a.cost)
    return poses, cost, bool(np.array_equal(a.accepted, b.accepted))


def run(g, method: str, prune: bool) -> tuple[loopsieve.Result, float]:
    t = time.perf_counter()
    r = loopsieve.optimize(g, method, prune=prune)
    return r, time.perf_counter() - t


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    names = GRAPHS
    if "--graphs" in argv:
        names = argv[argv.index("--graphs") + 1].split(",")
    rows = [
        "| graph | method | prune | time s | iterations | factorize s | solve s | re-analyses (s) | "
        "most out | Δ poses / extent | Δ cost | verdicts |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, g in graphs(names):
        for m in METHODS:
            off, t_off = run(g, m, False)
            on, t_on = run(g, m, True)
            dp, dc, same = gap(off, on)
            for r, t, p in ((off, t_off, "off"), (on, t_on, "on")):
                tm = r.timings
                extra = f"{dp:.1e} | {dc:.1e} | {'same' if same else 'DIFFER'}" if p == "on" else "| |"
                row = (
                    f"| {label} | {m} | {p} | {t:.2f} | {r.iterations} | {tm['factorize']:.2f} | "
                    f"{tm['solve']:.2f} | {r.system['reanalyses']} ({tm['reanalyze']:.2f}) | "
                    f"{r.system['pruned_peak']} | {extra} |"
                )
                rows.append(row)
                print(row, flush=True)
    table = "\n".join(rows)
    if quick:
        return
    section = (
        "## Pruning: structure that follows the verdicts (issue 13, item 1)\n\n"
        "`.venv/bin/python benchmarks/prune.py` — one run each on a shared 2-core machine; `prune` as "
        "documented in docs/methods.md (threshold 1e-8, 3 linearisations, growth 0.1); Δ: the pruned "
        "result against the unpruned one (positions relative to the extent, cost relative). Graphs: "
        f"{', '.join(names)}.\n\n" + table
    )
    path = write_section("prune", section)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
