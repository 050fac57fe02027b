"""Benchmarks of CPS (issue 5): speed against GTSAM's GNC, stage times against the loop-closure count,
and the paper's comparison table.

    .venv/bin/python benchmarks/cps.py speed              # manhattan, 50 % mixed, seed 1: cps vs GTSAM GNC
    .venv/bin/python benchmarks/cps.py scaling            # manhattan and city10000, 10…50 % mixed, seed 1
    .venv/bin/python benchmarks/cps.py table --seeds 10   # csail, manhattan, intel × random, mixed × 10…50 %
    .venv/bin/python benchmarks/cps.py table --seeds 3 --jobs 2
    .venv/bin/python benchmarks/cps.py table --from-db paper.sqlite   # from `loopsieve bench --preset paper`
    .venv/bin/python benchmarks/cps.py bicocca            # real outliers: every method, GPS and strict truth

Each writes its own section of benchmarks/RESULTS.md. Outliers come from ``loopsieve.inject`` (the
paper's schemes and seeds); ATE is the paper's (rotation-only alignment, first pose anchored) against
the least-squares optimum of the clean graph (``loopsieve.truth``). Timings are wall times of
``loopsieve.optimize`` (graph already read and injected) on this machine; run them on a quiet machine.
"""

from __future__ import annotations

import concurrent.futures
import importlib.metadata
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
from loopsieve import metrics  # noqa: E402

CONFIGS = [
    ("cps", {}),
    ("ofcc", {}),
    ("sc", {"sigma": 0.1}),
    ("sc", {"sigma": 1.0}),
    ("dcs", {"phi": 1.0}),
    ("dcs", {"phi": 5.0}),
]
DATASETS = ["csail", "manhattan", "intel"]
SCHEMES = ["random", "mixed"]
PERCENTS = [10, 20, 30, 40, 50]


def label(method: str, params: dict) -> str:
    if not params:
        return method
    return f"{method}({', '.join(f'{k}={v:g}' for k, v in params.items())})"


def header(command: str) -> str:
    return (
        f"Command: `.venv/bin/python benchmarks/{command}`. loopsieve {loopsieve.__version__}, "
        f"gtsam {importlib.metadata.version('gtsam')}, {platform.machine()}, {time.strftime('%Y-%m-%d')}. "
        "Every method at its documented defaults unless a parameter is shown.\n\n"
    )


# ------------------------------------------------------------------------------------------------ speed
def speed() -> None:
    import gtsam_peer

    g, labels = loopsieve.inject(loopsieve.read("manhattan"), scheme="mixed", outliers="50%", seed=1)
    truth = loopsieve.truth("manhattan")
    is_out = np.zeros(g.num_edges, dtype=bool)
    is_out[labels.outlier_indices] = True
    times, stages = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        r = loopsieve.optimize(g, "cps")
        times.append(time.perf_counter() - t0)
        stages.append(r.diagnostics["stage_seconds"])
    acc = metrics.acceptance(r.accepted, is_out, mask=g.is_loop_closure)
    cps_ate = metrics.ate(r.poses, truth.poses)
    t0 = time.perf_counter()
    loopsieve.optimize(g, "l2")
    t_l2 = time.perf_counter() - t0
    print(
        f"cps median {statistics.median(times):.3f} s; l2 {t_l2:.3f} s; running GTSAM GNC-TLS …", flush=True
    )
    poses, accepted, t_gnc = gtsam_peer.gnc(g)
    gacc = metrics.acceptance(accepted, is_out, mask=g.is_loop_closure)
    g_ate = metrics.ate(poses, truth.poses)
    med = statistics.median(times)
    rows = [
        "| run | time (s) | precision | recall | ATE (m) |",
        "|---|---|---|---|---|",
        f"| loopsieve cps (median of 5) | {med:.3f} | {acc['precision']:.4f} | {acc['recall']:.4f} | "
        f"{cps_ate:.4g} |",
        f"| GTSAM GncLMOptimizer TLS (once) | {t_gnc:.1f} | {gacc['precision']:.4f} | {gacc['recall']:.4f} | "
        f"{g_ate:.4g} |",
        f"| loopsieve l2 (accepts every loop closure) | {t_l2:.3f} | | | |",
    ]
    stage_rows = ["| stage | median (ms) |", "|---|---|"]
    for name in stages[0]:
        stage_rows.append(f"| {name} | {1e3 * statistics.median(s[name] for s in stages):.1f} |")
    text = (
        "## CPS speed: manhattan, 50 % mixed outliers, seed 1\n\n"
        + header("cps.py speed")
        + f"{labels.n_in} inliers, {labels.n_out} outliers. CPS is {t_gnc / med:.0f}× faster than GTSAM's "
        f"GNC on the same graph in the same process (target: under 1 s and faster than GTSAM GNC).\n\n"
        + "\n".join(rows)
        + "\n\nCPS stage times:\n\n"
        + "\n".join(stage_rows)
    )
    print(text)
    print(f"wrote {write_section('cps-speed', text)}")


# ---------------------------------------------------------------------------------------------- scaling
def scaling() -> None:
    rows = [
        "| dataset | outliers | loop closures | clusters | stage A (ms) | stage B (ms) | total (ms) "
        "| precision | recall |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ["manhattan", "city10000"]:
        base = loopsieve.read(name)
        for pct in PERCENTS:
            g, labels = loopsieve.inject(base, scheme="mixed", outliers=f"{pct}%", seed=1)
            is_out = np.zeros(g.num_edges, dtype=bool)
            is_out[labels.outlier_indices] = True
            t0 = time.perf_counter()
            r = loopsieve.optimize(g, "cps")
            total = time.perf_counter() - t0
            st = r.diagnostics["stage_seconds"]
            a = st["odometry chain"] + st["clustering"] + st["cluster tests"]
            acc = metrics.acceptance(r.accepted, is_out, mask=g.is_loop_closure)
            line = (
                f"| {name} | {pct} % | {int(g.is_loop_closure.sum())} | {len(r.clusters())} "
                f"| {1e3 * a:.1f} | {1e3 * st['switchable optimisation']:.1f} | {1e3 * total:.1f} "
                f"| {acc['precision']:.4f} | {acc['recall']:.4f} |"
            )
            print(line, flush=True)
            rows.append(line)
    text = (
        "## CPS time against the loop-closure count (mixed outliers, seed 1)\n\n"
        + header("cps.py scaling")
        + "Stage A = odometry chain + clustering + cluster tests; stage B = the switchable optimisation.\n\n"
        + "\n".join(rows)
    )
    print(f"wrote {write_section('cps-scaling', text)}")


# ------------------------------------------------------------------------------------------------ table
def one_case(case: tuple[str, str, int, int]) -> list[dict]:
    name, scheme, pct, seed = case
    g, labels = loopsieve.inject(loopsieve.read(name), scheme=scheme, outliers=f"{pct}%", seed=seed)
    truth = loopsieve.truth(name)
    is_out = np.zeros(g.num_edges, dtype=bool)
    is_out[labels.outlier_indices] = True
    lc = g.is_loop_closure
    out = []
    for method, params in CONFIGS:
        t0 = time.perf_counter()
        try:
            r = loopsieve.optimize(g, method, **params)
        except loopsieve.LoopsieveError as e:
            print(f"{label(method, params)} failed on {case}: {e}", file=sys.stderr, flush=True)
            continue
        sec = time.perf_counter() - t0
        acc = metrics.acceptance(r.accepted, is_out, mask=lc)
        n_in, n_out = int((lc & ~is_out).sum()), int((lc & is_out).sum())
        out.append(
            {
                "dataset": name,
                "scheme": scheme,
                "pct": pct,
                "seed": seed,
                "method": label(method, params),
                "ate": metrics.ate(r.poses, truth.poses),
                "acc_out": int((r.accepted & lc & is_out).sum()),
                "rej_in": int((~r.accepted & lc & ~is_out).sum()),
                "n_in": n_in,
                "n_out": n_out,
                "precision": acc["precision"],
                "recall": acc["recall"],
                "s": sec,
            }
        )
    return out


def table(seeds: list[int], jobs: int) -> None:
    cases = [(d, s, p, seed) for d in DATASETS for s in SCHEMES for p in PERCENTS for seed in seeds]
    runs: list[dict] = []
    t0 = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs) as pool:
        for k, res in enumerate(pool.map(one_case, cases), 1):
            runs.extend(res)
            c = cases[k - 1]
            print(f"[{k}/{len(cases)}] {c} done, {time.perf_counter() - t0:.0f} s", flush=True)
    write_table(runs, seeds, f"cps.py table --seeds {len(seeds)} --jobs {jobs}")


def table_from_store(db: str) -> None:
    """The same table from a `loopsieve bench --preset paper` store."""
    from loopsieve.bench import read_rows

    methods = {label(m, p) for m, p in CONFIGS}
    runs = []
    for r in read_rows(db):
        if r["study"] or r["dataset"] not in DATASETS or r["scheme"] not in SCHEMES:
            continue
        if r["method_config"] not in methods:
            continue
        runs.append(
            {
                "dataset": r["dataset"],
                "scheme": r["scheme"],
                "pct": round(r["percent"]),
                "seed": r["seed"],
                "method": r["method_config"],
                "ate": r["ate"],
                "acc_out": r["accepted_outliers"],
                "rej_in": r["rejected_inliers"],
                "n_in": r["n_inliers"],
                "n_out": r["n_outliers"],
                "s": r["seconds"],
            }
        )
    seeds = sorted({r["seed"] for r in runs})
    write_table(
        runs, seeds, f"cps.py table --from-db {db}` (the store of `loopsieve bench --preset paper --jobs 2"
    )


def write_table(runs: list[dict], seeds: list[int], command: str) -> None:
    methods = [label(m, p) for m, p in CONFIGS]
    head = (
        "| dataset | scheme | outliers | " + " | ".join(methods) + " |\n|---|---|---|" + "---|" * len(methods)
    )
    lines = [head]
    wins = wins_abs = total = 0
    misses = []
    for d in DATASETS:
        for s in SCHEMES:
            for p in PERCENTS:
                cells = []
                med_ate = {}
                for m in methods:
                    rs = [
                        r for r in runs if (r["dataset"], r["scheme"], r["pct"], r["method"]) == (d, s, p, m)
                    ]
                    if not rs:
                        cells.append("–")
                        continue
                    ate = statistics.median(r["ate"] for r in rs)
                    ao = statistics.median(r["acc_out"] / max(r["n_out"], 1) for r in rs)
                    ri = statistics.median(r["rej_in"] / max(r["n_in"], 1) for r in rs)
                    med_ate[m] = ate
                    cells.append(f"{ate:.3g} / {ao:.3f} / {ri:.3f}")
                if "cps" in med_ate:
                    total += 1
                    best = min(med_ate.values())
                    winner = min(med_ate, key=med_ate.get)
                    if med_ate["cps"] <= 1.05 * best:
                        wins += 1
                    else:
                        misses.append(
                            f"{d} {s} {p} %: cps {med_ate['cps']:.3g} m, best {winner} {best:.3g} m"
                        )
                    if med_ate["cps"] <= 1.05 * best or med_ate["cps"] - best <= 1e-3:
                        wins_abs += 1
                lines.append(f"| {d} | {s} | {p} % | " + " | ".join(cells) + " |")
    cps_runs = [r for r in runs if r["method"] == "cps"]
    acc_out = sum(r["acc_out"] for r in cps_runs)
    rej_in = sum(r["rej_in"] for r in cps_runs)
    n_in = sum(r["n_in"] for r in cps_runs)
    n_out = sum(r["n_out"] for r in cps_runs)
    accepted_in = n_in - rej_in
    precision = accepted_in / max(accepted_in + acc_out, 1)
    recall = accepted_in / max(n_in, 1)
    time_rows = ["| method | median time (s) | max time (s) |", "|---|---|---|"]
    for m in methods:
        ts = [r["s"] for r in runs if r["method"] == m]
        if ts:
            time_rows.append(f"| {m} | {statistics.median(ts):.3f} | {max(ts):.2f} |")
    text = (
        f"## CPS against the baselines: the paper's protocol (seeds {seeds[0]}–{seeds[-1]})\n\n"
        + header(command)
        + "Cells: median over seeds of ATE (m) / accepted outliers (fraction of outliers) / rejected inliers "
        "(fraction of inliers).\n\n"
        + "\n".join(lines)
        + f"\n\nCPS's median ATE is the lowest or within 5 % of the lowest in **{wins} of {total}** "
        f"configurations (goal: ≥ 27 of 30); within 5 % or 1 mm in **{wins_abs} of {total}**. CPS over all "
        f"{len(cps_runs)} runs: precision **{precision:.4f}**, recall **{recall:.4f}** ({acc_out} of {n_out} "
        f"outliers accepted, {rej_in} of {n_in} inliers rejected; goal ≥ 0.99 / ≥ 0.95).\n\n"
        + (
            "Configurations where CPS is not within 5 %:\n\n" + "\n".join(f"- {m}" for m in misses) + "\n\n"
            if misses
            else ""
        )
        + "Wall time per run (machine shared by the worker processes):\n\n"
        + "\n".join(time_rows)
    )
    print(text)
    print(f"wrote {write_section('cps-table', text)}")


# ---------------------------------------------------------------------------------------------- bicocca
BICOCCA_METHODS = (
    [("cps", {})]
    + [("cps", {"sigma_pro": s}) for s in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)]
    + CONFIGS[1:]
    + [("pcm", {}), ("gnc", {}), ("l2", {})]
)


def bicocca() -> None:
    """Bicocca with its own place-recognition loop closures, every method once, scored against the
    GPS track (the default truth) and, for comparison, against the optimum of the 23 strictest loop
    closures (the paper's truth, the default before issue 12)."""
    g = loopsieve.read("bicocca")
    gps, strict = loopsieve.truth(g, source="gps"), loopsieve.truth(g, source="strict")
    rows = []
    for method, params in BICOCCA_METHODS:
        t0 = time.perf_counter()
        r = loopsieve.optimize(g, method, **params)
        seconds = time.perf_counter() - t0
        a_gps = metrics.evaluate(r, gps)["trajectory"]["ate"]
        a_strict = metrics.evaluate(r, strict)["trajectory"]["ate"]
        accepted = sum(v["accepted"] for v in r.verdicts())
        rows.append((label(method, params), a_gps, a_strict, accepted, len(r.verdicts()), seconds))
        print(rows[-1], flush=True)
    rank = {m: k + 1 for k, (m, *_) in enumerate(sorted(rows, key=lambda x: x[1]))}
    rank_strict = {m: k + 1 for k, (m, *_) in enumerate(sorted(rows, key=lambda x: x[2]))}
    text = "## Bicocca: real outliers, GPS truth (issue 12)\n\n" + header("cps.py bicocca")
    text += (
        f"bicocca25b (8358 poses, {rows[0][4]} place-recognition loop closures at threshold 0, many false), "
        "each method once. ATE (the paper's) against the **GPS track** (`truth(source='gps')`, the default "
        f"truth of the bicocca files since issue 12; {len(gps)} of 8358 poses matched within 0.1 s) and, "
        "for comparison, against the least-squares optimum of the 23 strictest loop closures (the paper's "
        "truth, the default before): the two rank the methods differently.\n\n"
        "| method | ATE vs GPS (m) | rank | ATE vs strict optimum (m) | rank | accepted loop closures "
        "| time (s) |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    for m, a, b, acc, n, sec in sorted(rows, key=lambda x: x[1]):
        text += f"| {m} | {a:.3g} | {rank[m]} | {b:.3g} | {rank_strict[m]} | {acc}/{n} | {sec:.2f} |\n"
    print(text)
    print(f"wrote {write_section('bicocca', text)}")


def main(argv: list[str]) -> None:
    if not argv or argv[0] not in ("speed", "scaling", "table", "bicocca"):
        sys.exit(__doc__)
    what = argv[0]
    if what == "bicocca":
        bicocca()
    elif what == "speed":
        speed()
    elif what == "scaling":
        scaling()
    else:
        if "--from-db" in argv:
            table_from_store(argv[argv.index("--from-db") + 1])
            return
        n = int(argv[argv.index("--seeds") + 1]) if "--seeds" in argv else 10
        jobs = int(argv[argv.index("--jobs") + 1]) if "--jobs" in argv else 1
        table(list(range(1, n + 1)), jobs)


if __name__ == "__main__":
    main(sys.argv[1:])
