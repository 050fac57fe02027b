"""Benchmark: OFCC with accepted loop closures folded into the kept factorisation (``test_updates``,
default 64) against the authors' procedure (``test_updates=0``: re-optimise after every acceptance;
issue 13, item 2).

    .venv/bin/python benchmarks/ofcc_updates.py            # the paper sweep's graphs and rates, seed 1,
                                                           # sphere2500 and garage (~10 min)
    .venv/bin/python benchmarks/ofcc_updates.py --quick    # manhattan only
    .venv/bin/python benchmarks/ofcc_updates.py --generators  # the robustness preset's 2D grid: every
                                                           # outlier generator, seeds 1-2 (~12 min)

``ofcc`` with ``test_updates=0`` and at its default on the same injected graph, in the same process, one
after the other. Reports both times, the test factorisations, how many verdicts differ, both ATEs
(against the dataset's default truth) and both precision / recall (against the injection's labels).
Writes the ``ofcc-updates`` section of RESULTS.md (``--generators``: the ``ofcc-generators`` section,
one row per dataset and generator, two worker processes of one thread each).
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
from loopsieve.bench.experiment import PRESETS, parse_seeds  # noqa: E402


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
    seconds = time.perf_counter() - t0
    return r, r.to_dict(), seconds


def precision_recall(r, lc, out) -> tuple[float, float]:
    a = loopsieve.acceptance(np.asarray(r.accepted), out, mask=lc)
    return a["precision"], a["recall"]


#: The robustness preset's 2D grid (python/loopsieve/bench/experiment.py, 'robustness').
ROBUSTNESS = PRESETS["robustness"]
GENERATOR_DATASETS = tuple(ROBUSTNESS["datasets"])
GENERATORS = tuple(ROBUSTNESS["schemes"])


def generator_cases():
    return [
        (ds, scheme, int(pct), seed)
        for ds in GENERATOR_DATASETS
        for scheme in GENERATORS
        for pct in ROBUSTNESS["percents"]
        for seed in parse_seeds(ROBUSTNESS["seeds"])
    ]


def measure(case) -> dict:
    ds, scheme, pct, seed = case
    g, labels = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=seed)
    truth = loopsieve.truth(ds).poses
    lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
    plain, dp, sp = run(g, 0)
    fast, df, sf = run(g)
    return {
        "ds": ds,
        "scheme": scheme,
        "folded": df["params"]["test_updates"],
        "recheck": df["params"]["recheck"],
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


def mean(rows, key: str, i: int) -> float:
    return float(np.mean([r[key][i] for r in rows]))


def generators() -> None:
    from multiprocessing import get_context

    with get_context("spawn").Pool(2, initializer=loopsieve.set_threads, initargs=(1,)) as pool:
        rows = []
        for row in pool.imap(measure, generator_cases()):
            print({k: row[k] for k in ("graph", "t_plain", "t_fast", "diff")}, flush=True)
            rows.append(row)
    lines = [
        "## OFCC's folded walk on every outlier generator (issue 13, item 2)",
        "",
        "Command: `.venv/bin/python benchmarks/ofcc_updates.py --generators` (the robustness preset's 2D "
        "grid: csail, intel, manhattan, m3500 × random, mixed, vertigo, risam, aliasing × 10 / 30 / 50 % × "
        f"seeds 1–2; {time.strftime('%Y-%m-%d')}; two worker processes of one thread each on a shared "
        f"2-core machine). Per graph `ofcc` with `test_updates=0` ('plain', the authors' walk) and at "
        f"its default (`test_updates={rows[0]['folded']}`, `recheck={rows[0]['recheck']:g}`: 'folded'), one "
        "after the other in one process; ATE against the dataset's default truth; precision / recall "
        "against the injection's labels, summed over the row's graphs.",
        "",
        "| dataset | generator | graphs | loop closures | verdicts that differ (graphs with any) | "
        "worst ATE plain → folded (m) | precision plain / folded | recall plain / folded | "
        "time s, median plain → folded | slowest folded s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ds in GENERATOR_DATASETS:
        for scheme in GENERATORS:
            rs = [r for r in rows if r["ds"] == ds and r["scheme"] == scheme]
            worst = max(rs, key=lambda r: (r["ate_fast"] + 1e-3) / (r["ate_plain"] + 1e-3))
            lines.append(
                f"| {ds} | {scheme} | {len(rs)} | {sum(r['lcs'] for r in rs)} | "
                f"{sum(r['diff'] for r in rs)} ({sum(r['diff'] > 0 for r in rs)}) | "
                f"{worst['ate_plain']:.4g} → {worst['ate_fast']:.4g} ({worst['graph']}) | "
                f"{mean(rs, 'pr_plain', 0):.4f} / {mean(rs, 'pr_fast', 0):.4f} | "
                f"{mean(rs, 'pr_plain', 1):.4f} / {mean(rs, 'pr_fast', 1):.4f} | "
                f"{np.median([r['t_plain'] for r in rs]):.2f} → {np.median([r['t_fast'] for r in rs]):.2f} | "
                f"{max(r['t_fast'] for r in rs):.2f} |"
            )
    differ = [r for r in rows if r["diff"]]
    most = max(differ, key=lambda r: r["diff"]) if differ else None
    better = sum(r["ate_fast"] < r["ate_plain"] - 1e-3 for r in rows)
    worse = sum(r["ate_fast"] > r["ate_plain"] + 1e-3 for r in rows)
    lines += [
        "",
        f"{len(rows)} graphs, {sum(r['lcs'] for r in rows)} loop closures: {sum(r['diff'] for r in rows)} "
        f"verdicts differ, in {len(differ)} graphs (most in one: "
        + (f"{most['diff']}, {most['graph']}" if most else "0")
        + f"); folded ATE more than 1 mm below plain in {better}, above in {worse}. Time: plain "
        f"{sum(r['t_plain'] for r in rows):.0f} s, folded {sum(r['t_fast'] for r in rows):.0f} s in all.",
    ]
    print("\n".join(lines))
    write_section("ofcc-generators", "\n".join(lines))


def main(quick: bool) -> None:
    rows = []
    for case in cases(quick):
        row = measure(case)
        print(row, flush=True)
        rows.append(row)
    folded, recheck = rows[0]["folded"], rows[0]["recheck"]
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
    if "--generators" in sys.argv:
        generators()
    else:
        main("--quick" in sys.argv)
