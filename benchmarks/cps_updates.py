"""Benchmark: CPS with low-rank (Woodbury) updates in stage A and cluster means in stage B against the
plain procedure (issue 13, item 2).

    .venv/bin/python benchmarks/cps_updates.py            # all graphs below (~60 min; rows kept in
                                                          # cps_updates_rows.json: delete it to rerun)
    .venv/bin/python benchmarks/cps_updates.py --quick    # the 2D graphs only

``cps`` with ``test_updates=0, cluster_mean=false`` (re-optimise after every accepted loop closure, the
paper's procedure; all-pairs cluster factors as pairs) and at its defaults (``test_updates=64``, 32
before 2026-12-16: accepted loop closures of big clusters folded into the kept factorisation;
``cluster_mean=true``: the all-pairs factors through one auxiliary mean per cluster; docs/cps.md) on
the same injected graphs, in the same process, one after the other. Reports, per graph, the time of
stage A's cluster tests and of stage B for both, the test factorisations, how many loop closures get
another stage-A class, how many get another final verdict, and both ATEs (against the dataset's
default truth). Writes the ``cps-updates`` section of RESULTS.md.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402
from loopsieve import metrics  # noqa: E402

# city10000 with 30 % aliasing is left out: cps's stage B alone ran > 15 min there (the scale issue)
D2 = [
    (ds, scheme, pct)
    for ds in ("intel", "manhattan", "m3500")
    for scheme, pct in (("mixed", 30), ("aliasing", 30))
] + [("city10000", "mixed", 30)]
# torus3d with aliasing outliers and cubicle are left out: the plain procedure takes 8–9 min per
# torus3d run and longer on cubicle (8,021 loop closures)
D3 = [(ds, scheme, 20) for ds in ("sphere2500", "garage") for scheme in ("mixed", "random", "aliasing")] + [
    ("torus3d", "mixed", 20),
    ("torus3d", "random", 20),
]


def run(g, **params):
    t0 = time.perf_counter()
    r = loopsieve.optimize(g, method="cps", **params)
    seconds = time.perf_counter() - t0
    d = r.to_dict()
    classes = [v["class"] for v in d["verdicts"]]
    return r, d, classes, seconds


#: Rows so far (a rerun skips the graphs already there; delete the file to start over).
ROWS = HERE / "cps_updates_rows.json"


def main(quick: bool) -> None:
    done = {r["graph"]: r for r in json.loads(ROWS.read_text())} if ROWS.exists() else {}
    rows = []
    for ds, scheme, pct in D2 + ([] if quick else D3):
        if f"{ds}, {pct} % {scheme}" in done:
            rows.append(done[f"{ds}, {pct} % {scheme}"])
            continue
        g, _ = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=1)
        truth = loopsieve.truth(ds).poses
        plain, dp, cp, sp = run(g, test_updates=0, cluster_mean=False)
        fast, df, cf, sf = run(g)
        row = {
            "graph": f"{ds}, {pct} % {scheme}",
            "tests_plain": dp["stage_timings_s"]["cluster tests"],
            "tests_fast": df["stage_timings_s"]["cluster tests"],
            "b_plain": dp["stage_timings_s"]["switchable optimisation"],
            "b_fast": df["stage_timings_s"]["switchable optimisation"],
            "total_plain": sp,
            "total_fast": sf,
            "fact_plain": dp["test_factorizations"],
            "fact_fast": df["test_factorizations"],
            "class_diff": sum(a != b for a, b in zip(cp, cf)),
            "verdict_diff": int((plain.accepted != fast.accepted).sum()),
            "lcs": len(cp),
            "ate_plain": metrics.ate(plain.poses, truth),
            "ate_fast": metrics.ate(fast.poses, truth),
        }
        rows.append(row)
        print(row, flush=True)
        ROWS.write_text(json.dumps(list({**done, **{r["graph"]: r for r in rows}}.values()), indent=1) + "\n")
    lines = [
        "## CPS: low-rank updates in stage A, cluster means in stage B (issue 13)",
        "",
        "Command: `.venv/bin/python benchmarks/cps_updates.py` (one run each, the two variants one after the "
        "other in the same process, on a shared 2-core machine). `cps` with `test_updates=0, "
        "cluster_mean=false` (the paper's procedure: Gauss–Newton after every accepted loop closure, "
        "all-pairs cluster factors as pairs) against its defaults `test_updates=64` "
        "and `cluster_mean=true` (docs/cps.md, 'Big clusters'); outliers injected with seed 1; "
        "ATE against the dataset's default truth. Both variants keep only the active edges in the "
        "tests' factor structure (bit-identical: with test_updates=0 and cluster_mean=false every "
        "checksum of tests/checksums.py is unchanged), and solve the d right-hand sides of a test in one "
        "blocked pass, so 'plain' is already faster than before this work (sphere2500 with 20 % mixed: "
        "270 s for the whole run, stage A 258 s). torus3d with aliasing outliers and cubicle: not run "
        "(the plain procedure takes 8–9 min per torus3d run). torus3d's ATE is against its least-squares "
        "optimum from the file's poses, which no method reaches (every robust method ≈ 5 m).",
        "",
        "| graph | loop closures | stage-A tests s (plain → new) | ratio | test factorisations | "
        "stage B s (plain → new) | other stage-A class | other final verdict | ATE plain / new (m) | "
        "total s plain → new |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r["tests_plain"] / max(r["tests_fast"], 1e-9)
        lines.append(
            f"| {r['graph']} | {r['lcs']} | {r['tests_plain']:.2f} → {r['tests_fast']:.2f} | {ratio:.1f}× | "
            f"{r['fact_plain']} → {r['fact_fast']} | {r['b_plain']:.2f} → {r['b_fast']:.2f} | "
            f"{r['class_diff']} | {r['verdict_diff']} | "
            f"{r['ate_plain']:.4g} / {r['ate_fast']:.4g} | {r['total_plain']:.1f} → {r['total_fast']:.1f} |"
        )
    ratios = [r["tests_plain"] / max(r["tests_fast"], 1e-9) for r in rows]
    totals = [r["total_plain"] / max(r["total_fast"], 1e-9) for r in rows]
    worst = max(rows, key=lambda r: r["ate_fast"] / max(r["ate_plain"], 1e-12))
    lines += [
        "",
        f"{len(rows)} graphs: stage-A speed-up median {np.median(ratios):.2f}×, max {max(ratios):.1f}×, "
        f"min {min(ratios):.2f}×; whole run median {np.median(totals):.2f}×, max {max(totals):.1f}×, "
        f"min {min(totals):.2f}×; loop closures with another final verdict: "
        f"{sum(r['verdict_diff'] for r in rows)} of {sum(r['lcs'] for r in rows)}; "
        f"with another stage-A class: "
        f"{sum(r['class_diff'] for r in rows)}; worst ATE ratio (new / plain): "
        f"{worst['ate_fast'] / max(worst['ate_plain'], 1e-12):.3f} ({worst['graph']}).",
    ]
    print("\n".join(lines))
    write_section("cps-updates", "\n".join(lines))


if __name__ == "__main__":
    main("--quick" in sys.argv)
