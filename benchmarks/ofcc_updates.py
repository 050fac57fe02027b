"""Benchmark: OFCC with accepted loop closures folded into the kept factorisation (``test_updates``,
default 64) against the authors' procedure (``test_updates=0``: re-optimise after every acceptance;
issue 13, item 2).

    .venv/bin/python benchmarks/ofcc_updates.py            # the paper sweep's graphs and rates, seed 1,
                                                           # sphere2500 and garage (~10 min)
    .venv/bin/python benchmarks/ofcc_updates.py --quick    # manhattan only

``ofcc`` with ``test_updates=0`` and at its default on the same injected graph, in the same process, one
after the other. Reports both times, the test factorisations, how many verdicts differ, both ATEs
(against the dataset's default truth) and both precision / recall (against the injection's labels).
Writes the ``ofcc-updates`` section of RESULTS.md.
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


def cases(quick: bool):
    graphs = ("manhattan",) if quick else ("csail", "intel", "manhattan")
    out = [
        (ds, scheme, pct, 1)
        for ds in graphs
        for scheme in ("random", "mixed")
        for pct in (10, 20, 30, 40, 50)
    ]
    if not quick:
        out += [("sphere2500", "mixed", 20, 1), ("garage", "random", 20, 1)]
    return out


def run(g, updates=None):
    params = {} if updates is None else {"test_updates": updates}
    t0 = time.perf_counter()
    r = loopsieve.optimize(g, method="ofcc", **params)
    return r, r.to_dict(), time.perf_counter() - t0


def precision_recall(r, lc, out) -> tuple[float, float]:
    a = loopsieve.acceptance(np.asarray(r.accepted), out, mask=lc)
    return a["precision"], a["recall"]


def main(quick: bool) -> None:
    rows = []
    for ds, scheme, pct, seed in cases(quick):
        g, labels = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=seed)
        truth = loopsieve.truth(ds).poses
        lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
        plain, dp, sp = run(g, 0)
        fast, df, sf = run(g)
        folded, recheck = df["params"]["test_updates"], df["params"]["recheck"]
        row = {
            "graph": f"{ds}, {pct} % {scheme}, seed {seed}",
            "lcs": int(lc.sum()),
            "t_plain": sp,
            "t_fast": sf,
            "f_plain": dp["test_factorizations"],
            "f_fast": df["test_factorizations"],
            "rechecks": df["test_rechecks"],
            "diff": int((np.asarray(plain.accepted) != np.asarray(fast.accepted)).sum()),
            "ate_plain": metrics.ate(plain.poses, truth),
            "ate_fast": metrics.ate(fast.poses, truth),
            "pr_plain": precision_recall(plain, lc, out),
            "pr_fast": precision_recall(fast, lc, out),
        }
        print(row, flush=True)
        rows.append(row)
    lines = [
        "## OFCC: low-rank updates in the walk (issue 13, item 2)",
        "",
        "Command: `.venv/bin/python benchmarks/ofcc_updates.py` (one run each, the two variants one "
        "after the other in the same process, on a shared 2-core machine; "
        f"{time.strftime('%Y-%m-%d')}). `ofcc` with `test_updates=0` (re-optimise after every acceptance, "
        f"the authors' procedure: 'plain') against its default `test_updates={folded}` ('folded': accepted "
        f"loop closures folded into the kept factorisation, re-linearised every {folded}, the walk's "
        f"horizon doubling, a test with |Δf| within a factor {1 + recheck:g} of the threshold taken again on "
        "the re-optimised system: 'rechecks'; docs/cps.md, 'OFCC'); outliers injected with the seed "
        "shown; ATE against the dataset's default truth; precision / recall of the loop-closure "
        "verdicts against the injection's labels.",
        "",
        "| graph | loop closures | time s (plain → folded) | ratio | test factorisations | rechecks | "
        "verdicts that differ | ATE plain / folded (m) | precision / recall plain | folded |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['graph']} | {r['lcs']} | {r['t_plain']:.2f} → {r['t_fast']:.2f} | "
            f"{r['t_plain'] / max(r['t_fast'], 1e-9):.1f}× | {r['f_plain']} → {r['f_fast']} | "
            f"{r['rechecks']} | {r['diff']} | "
            f"{r['ate_plain']:.4g} / {r['ate_fast']:.4g} | {r['pr_plain'][0]:.4f} / {r['pr_plain'][1]:.4f} | "
            f"{r['pr_fast'][0]:.4f} / {r['pr_fast'][1]:.4f} |"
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
    man = [r for r in rows if r["graph"].startswith("manhattan")]
    if man:
        slow = max(man, key=lambda r: r["t_fast"])
        lines.append(f"Slowest folded manhattan run: {slow['t_fast']:.2f} s ({slow['graph']}).")
    worst = max(rows, key=lambda r: (r["ate_fast"] + 1e-3) / (r["ate_plain"] + 1e-3))
    lines.append(
        f"Worst folded ATE against plain (+1 mm each): {worst['graph']}, {worst['ate_fast']:.4g} m "
        f"against {worst['ate_plain']:.4g} m."
    )
    print("\n".join(lines))
    write_section("ofcc-updates", "\n".join(lines))


if __name__ == "__main__":
    main("--quick" in sys.argv)
