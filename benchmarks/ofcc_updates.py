"""Benchmark: OFCC with accepted loop closures folded into the kept factorisation (``test_updates``)
against the authors' procedure (re-optimise after every acceptance; issue 13, item 2).

    .venv/bin/python benchmarks/ofcc_updates.py            # sphere2500, garage, manhattan seeds 1-2 (~8 min)
    .venv/bin/python benchmarks/ofcc_updates.py --quick    # manhattan seed 1 only

``ofcc`` with ``test_updates=0`` (its default) and ``test_updates=32`` on the same injected graph, in the
same process, one after the other. Reports both times, the test factorisations, how many verdicts
differ and both ATEs (against the dataset's default truth). Writes the ``ofcc-updates`` section of
RESULTS.md.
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
from loopsieve import metrics  # noqa: E402

FOLDED = 32


def cases(quick: bool):
    seeds = (1,) if quick else (1, 2)
    out = [
        ("manhattan", scheme, pct, seed)
        for seed in seeds
        for scheme in ("random", "mixed")
        for pct in (10, 50)
    ]
    if not quick:
        out = [("sphere2500", "mixed", 20, 1), ("garage", "random", 20, 1), *out]
    return out


def run(g, updates: int):
    t0 = time.perf_counter()
    r = loopsieve.optimize(g, method="ofcc", test_updates=updates)
    return r, r.to_dict(), time.perf_counter() - t0


def main(quick: bool) -> None:
    rows = []
    for ds, scheme, pct, seed in cases(quick):
        g, _ = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=seed)
        truth = loopsieve.truth(ds).poses
        plain, dp, sp = run(g, 0)
        fast, df, sf = run(g, FOLDED)
        row = {
            "graph": f"{ds}, {pct} % {scheme}, seed {seed}",
            "lcs": int(np.asarray(plain.accepted).size),
            "t_plain": sp,
            "t_fast": sf,
            "f_plain": dp["test_factorizations"],
            "f_fast": df["test_factorizations"],
            "diff": int((np.asarray(plain.accepted) != np.asarray(fast.accepted)).sum()),
            "ate_plain": metrics.ate(plain.poses, truth),
            "ate_fast": metrics.ate(fast.poses, truth),
        }
        print(row, flush=True)
        rows.append(row)
    lines = [
        "## OFCC: low-rank updates in the walk (issue 13, item 2)",
        "",
        "Command: `.venv/bin/python benchmarks/ofcc_updates.py` (one run each, the two variants one "
        "after the other in the same process, on a shared 2-core machine). `ofcc` at its default "
        f"`test_updates=0` (re-optimise after every acceptance, the authors' procedure) "
        f"against `test_updates={FOLDED}` "
        "(accepted loop closures folded into the kept factorisation, re-linearised every 32; docs/cps.md, "
        "'OFCC'); outliers injected with the seed shown; ATE against the dataset's default truth.",
        "",
        "| graph | loop closures | time s (plain → folded) | ratio | test factorisations | "
        "verdicts that differ | ATE plain / folded (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['graph']} | {r['lcs']} | {r['t_plain']:.2f} → {r['t_fast']:.2f} | "
            f"{r['t_plain'] / max(r['t_fast'], 1e-9):.1f}× | {r['f_plain']} → {r['f_fast']} | {r['diff']} | "
            f"{r['ate_plain']:.4g} / {r['ate_fast']:.4g} |"
        )
    ratios = [r["t_plain"] / max(r["t_fast"], 1e-9) for r in rows]
    lines += [
        "",
        f"{len(rows)} graphs: speed-up median {np.median(ratios):.1f}×, min {min(ratios):.1f}×, max "
        f"{max(ratios):.1f}×; verdicts that differ: {sum(r['diff'] for r in rows)} of "
        f"{sum(r['lcs'] for r in rows)}; folded ATE below plain in "
        f"{sum(r['ate_fast'] < r['ate_plain'] for r in rows)} of {len(rows)}, above in "
        f"{sum(r['ate_fast'] > r['ate_plain'] for r in rows)}.",
    ]
    print("\n".join(lines))
    write_section("ofcc-updates", "\n".join(lines))


if __name__ == "__main__":
    main("--quick" in sys.argv)
