"""Benchmark: pruning on against off where the full structure is cheap and where it is not
(issue 13; `Prune::min_flops`, docs/methods.md "Pruning", "Only where it pays").

    .venv/bin/python benchmarks/prune_gate.py            # writes RESULTS.md's prune-gate section
    .venv/bin/python benchmarks/prune_gate.py --quick    # the first three cases, prints only

Per case (outliers ``inject(..., seed=1)``), in one process and alternating: the method at its
defaults (``prune`` on: gated by the full structure's estimated factorisation operations) and with
``prune=False``; the fastest of ``REPEATS`` runs of each, the full structure's estimate (the largest
factorisation of the unpruned run), the re-analyses of the pruned run and whether the two give the
same verdicts.
"""

from __future__ import annotations

import os
import pathlib
import platform
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402

#: (dataset, scheme, outliers %, method)
CASES = [
    ("intel", "random", 10, "dcs"),
    ("intel", "risam", 30, "sc"),
    ("csail", "random", 30, "dcs"),
    ("intel", "risam", 30, "cps"),
    ("smallgrid3d", "random", 10, "dcs"),
    ("ringcity", "mixed", 30, "dcs"),
    ("m3500", "mixed", 10, "dcs"),
    ("manhattan", "random", 10, "dcs"),
    ("manhattan", "mixed", 30, "dcs"),
    ("m3500", "random", 50, "dcs"),
]
REPEATS = 7


def main(quick: bool) -> None:
    before = loopsieve.threads()
    loopsieve.set_threads(1)
    rows = []
    try:
        for ds, scheme, pct, method in CASES[:3] if quick else CASES:
            g, _ = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=1)
            best = {True: np.inf, False: np.inf}
            runs = {}
            for _ in range(REPEATS):
                for prune in (True, False):
                    t0 = time.perf_counter()
                    r = loopsieve.optimize(g, method, prune=prune)
                    best[prune] = min(best[prune], time.perf_counter() - t0)
                    runs[prune] = r
            on, off = runs[True], runs[False]
            row = {
                "case": f"{ds}, {pct} % {scheme}, {method}",
                "flops": off.system["factor_flops_peak"],
                "on": best[True],
                "off": best[False],
                "reanalyses": on.system["reanalyses"],
                "same": bool(np.array_equal(on.accepted, off.accepted)),
            }
            rows.append(row)
            print(row, flush=True)
    finally:
        loopsieve.set_threads(before)
    if quick:
        return
    lines = [
        "## Pruning only where it pays: small graphs (issue 13)",
        "",
        f"Command: `.venv/bin/python benchmarks/prune_gate.py`. {os.cpu_count()} cores (shared machine), "
        f"{platform.machine()}, Python {platform.python_version()}, loopsieve {loopsieve.__version__}; "
        f"{time.strftime('%Y-%m-%d')}; 1 thread. Each method at its defaults with `prune` on (pruning "
        "only structures whose full factorisation is estimated at ≥ 3e7 operations, `Prune::min_flops`) "
        f"and off, alternating in one process, the fastest of {REPEATS}. Before the gate, prune on ÷ off "
        "was 2.3× (intel dcs), 2.0× (intel sc), 1.6× (csail dcs), 1.7× (intel cps), 1.5× (smallgrid3d dcs), "
        "1.05× (ringcity dcs) in the same kind of run (docs/methods.md, Pruning).",
        "",
        "| case | full structure (ops) | prune on s | prune off s | on ÷ off | re-analyses | same verdicts |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['flops']:.2e} | {r['on']:.3f} | {r['off']:.3f} | {r['on'] / r['off']:.2f} | "
            f"{r['reanalyses']} | {'yes' if r['same'] else '**no**'} |"
        )
    print(write_section("prune-gate", "\n".join(lines)))


if __name__ == "__main__":
    main("--quick" in sys.argv)
