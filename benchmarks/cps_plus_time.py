"""Benchmark: `cps+`'s time against `cps`'s on the same graph (issue 12: ≤ 1.5×), with the second
opinions on the calling thread (1 thread) and on helper threads beside cps (N threads).

    .venv/bin/python benchmarks/cps_plus_time.py            # writes RESULTS.md's cps-plus-time section
    .venv/bin/python benchmarks/cps_plus_time.py --quick    # csail and intel only, prints only

Configurations: the robustness study's 2D graphs (csail, intel, manhattan, m3500) × random, mixed,
vertigo, risam, aliasing × 10 / 30 / 50 % (seed 1) and sphere2500 × random, mixed, aliasing × 20 %.
Per configuration, in one process and alternating: `cps` with N threads, `cps+` with 1 thread and
with N threads (N = every core); the fastest of ``REPEATS`` runs of each, the ratios to `cps` and
whether the two `cps+` answers are the same bit for bit (poses, verdicts, the comparison).
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import platform
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402

GRAPHS_2D = ["csail", "intel", "manhattan", "m3500"]
SCHEMES_2D = ["random", "mixed", "vertigo", "risam", "aliasing"]
RATES_2D = [10, 30, 50]
CASES_3D = [("sphere2500", s, 20) for s in ("random", "mixed", "aliasing")]
REPEATS = 2


def cases(quick: bool):
    graphs = GRAPHS_2D[:2] if quick else GRAPHS_2D
    out = [(g, s, r) for g in graphs for s in SCHEMES_2D for r in RATES_2D]
    return out if quick else out + CASES_3D


def timed(g, method: str, threads: int):
    loopsieve.set_threads(threads)
    t0 = time.perf_counter()
    r = loopsieve.optimize(g, method)
    return time.perf_counter() - t0, r


def answer(r) -> str:
    d = r.to_dict()
    poses = hashlib.sha256(r.graph.poses.tobytes()).hexdigest()
    return json.dumps([poses, d["verdicts"], d["verification"]], sort_keys=True, default=str)


def main(quick: bool) -> None:
    n = os.cpu_count() or 1
    before = loopsieve.threads()
    rows = []
    try:
        for ds, scheme, pct in cases(quick):
            g, _ = loopsieve.inject(loopsieve.read(ds), scheme=scheme, outliers=pct, seed=1)
            best = {"cps": [], "one": [], "many": []}
            answers = set()
            sc = False
            for _ in range(REPEATS):
                for key, method, t in (("cps", "cps", n), ("one", "cps+", 1), ("many", "cps+", n)):
                    dt, r = timed(g, method, t)
                    best[key].append(dt)
                    if method == "cps+":
                        answers.add(answer(r))
                        sc = "second opinion (sc)" in r.to_dict()["stage_timings_s"]
            row = {k: min(v) for k, v in best.items()}
            row.update(case=f"{ds} {scheme} {pct}", same=len(answers) == 1, sc=sc)
            rows.append(row)
            print(
                f"{row['case']}: cps {row['cps']:.3f} s, cps+ 1 thread {row['one']:.3f} s "
                f"({row['one'] / row['cps']:.2f}×), {n} threads {row['many']:.3f} s "
                f"({row['many'] / row['cps']:.2f}×), sc {'yes' if sc else 'no'}, same {row['same']}",
                flush=True,
            )
    finally:
        loopsieve.set_threads(before)
    one = [r["one"] / r["cps"] for r in rows]
    many = [r["many"] / r["cps"] for r in rows]
    within = sum(x <= 1.5 for x in many)
    worst = max(rows, key=lambda r: r["many"] / r["cps"])
    summary = (
        f"cps+ ÷ cps over {len(rows)} configurations: 1 thread median {statistics.median(one):.2f}×, "
        f"max {max(one):.2f}×; {n} threads median {statistics.median(many):.2f}×, max {max(many):.2f}× "
        f"({worst['case']}), ≤ 1.5× in {within} of {len(rows)}; the answers the same bit for bit in "
        f"{sum(r['same'] for r in rows)} of {len(rows)}"
    )
    print(summary)
    if quick:
        return
    lines = [
        "## cps+ time against cps (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/cps_plus_time.py`. {n} cores (shared machine), "
        f"{platform.machine()}, Python {platform.python_version()}, loopsieve {loopsieve.__version__}; "
        f"{time.strftime('%Y-%m-%d')}. Outliers `inject(..., seed=1)`; per configuration `cps` ({n} "
        f"threads), `cps+` with 1 thread (second opinions after cps, on the calling thread) and with {n} "
        "(second opinions on min(threads − 1, 2) helper threads beside cps, every solve's factorisations "
        "on threads ÷ (helpers + 1); an sc opinion not needed is stopped), "
        f"alternating in one process, the fastest of {REPEATS}. 'sc': the sc opinion was needed (cps's "
        "and dcs's verified answers differ in more than `agree_within`, 2, verdicts) — and with it PCM's on "
        "graphs with at most `pcm_opinion` (1000) loop closures: intel here.",
        "",
        summary + ".",
        "",
        f"| configuration | cps s | cps+ 1 thread s | ÷ cps | cps+ {n} threads s | ÷ cps | sc | "
        "same answer |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['cps']:.3f} | {r['one']:.3f} | {r['one'] / r['cps']:.2f} | "
            f"{r['many']:.3f} | {r['many'] / r['cps']:.2f} | {'yes' if r['sc'] else 'no'} | "
            f"{'yes' if r['same'] else '**no**'} |"
        )
    print(write_section("cps-plus-time", "\n".join(lines)))


if __name__ == "__main__":
    main("--quick" in sys.argv)
