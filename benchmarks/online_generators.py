"""Online replay on outliers from generators other than the benchmark's own (issue: online robust PGO).

    .venv/bin/python benchmarks/online_generators.py           # all cases, writes RESULTS.md
    .venv/bin/python benchmarks/online_generators.py --quick   # manhattan dcs only, prints only

`benchmarks/online.py` replays our `mixed` injector's outliers (seed 1). Here the same stream and
methods meet the other generators (docs/evaluation.md): random, Vertigo-style groups, riSAM-style
χ²-quantile outliers and perceptual aliasing, 30 % of the loop closures, seed 2 — manhattan (an update
per pose) and sphere2500 (an update every 5 poses). Per case: `loopsieve.replay` at its defaults, then
the batch method on the whole graph; agreement of the final verdicts, both ATEs against
`loopsieve.truth(dataset)`, precision / recall against the injection's labels, verdict flips and the
per-update latency. Each case in a fresh process (`results_file.run_child`).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import run_child, write_section  # noqa: E402

SCHEMES = ["random", "vertigo", "risam", "aliasing"]
CASES = [("manhattan", 1, s, m) for s in SCHEMES for m in ("cps", "dcs")] + [
    ("sphere2500", 5, s, m) for s in ("vertigo", "aliasing") for m in ("cps", "dcs")
]
SEED = 2
PERCENT = 30


def child(dataset: str, every: int, scheme: str, method: str) -> dict:
    from online import _ate, _precision_recall

    import loopsieve as ls

    g, labels = ls.inject(ls.read(dataset), scheme=scheme, outliers=f"{PERCENT}%", seed=SEED)
    t0 = time.perf_counter()
    rep = ls.replay(g, method, every=every)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    batch = ls.optimize(g, method)
    batch_s = time.perf_counter() - t1
    lc = g.is_loop_closure
    return {
        "dataset": dataset,
        "every": every,
        "scheme": scheme,
        "method": method,
        "latency": rep.latency(),
        "wall_s": wall,
        "batch_s": batch_s,
        "flips": len(rep.steps["flipped_edge"]),
        "agreement": float(np.mean(rep.result.accepted[lc] == batch.accepted[lc])),
        "ate": _ate(rep.result.poses, dataset),
        "batch_ate": _ate(batch.poses, dataset),
        "pr": _precision_recall(rep.result.accepted, labels),
        "batch_pr": _precision_recall(batch.accepted, labels),
    }


def _f(x: float) -> str:
    return f"{x:.3g}"


def write(rows: list[dict]) -> None:
    import loopsieve as ls

    lines = [
        "## Online replay on other outlier generators (issue: online robust PGO)",
        "",
        "Command: `.venv/bin/python benchmarks/online_generators.py`. Machine: 2 cores (shared), "
        f"{platform.machine()}, Python {platform.python_version()}, loopsieve {ls.__version__}; "
        f"{time.strftime('%Y-%m-%d')}. One fresh process per case.",
        "",
        "The stream of 'Online replay' (poses in id order, each edge when its newer pose arrives, "
        "one update per `every` poses, the defaults: one Gauss–Newton step per update) on "
        f"{PERCENT} % outliers of the other generators (docs/evaluation.md), seed {SEED}. "
        "Agreement: share of loop closures whose final verdict equals the batch method's on the "
        "whole graph. ATE against `loopsieve.truth`; precision / recall against the injection's "
        "labels. Batch ÷ p99: the batch method's time on the whole graph (what re-running it at "
        "the stream's last loop closure costs) over the replay's p99 update latency.",
        "",
        "| dataset | every | outliers | method | agreement | ATE m online (batch) | precision / recall "
        "online (batch) | flips | p50 / p99 ms | batch s (÷ p99) | final-check ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r["latency"]
        (p, q), (bp, bq) = r["pr"], r["batch_pr"]
        lines.append(
            f"| {r['dataset']} | {r['every']} | {r['scheme']} | {r['method']} | {100 * r['agreement']:.2f} % "
            f"| {_f(r['ate'])} ({_f(r['batch_ate'])}) | {p:.4f} / {q:.4f} ({bp:.4f} / {bq:.4f}) "
            f"| {r['flips']} | {lat['p50_ms']:.1f} / {lat['p99_ms']:.1f} "
            f"| {r['batch_s']:.2f} ({1e3 * r['batch_s'] / lat['p99_ms']:.1f}×) "
            f"| {_f(1e3 * lat['final_s'])} |"
        )
    worst = min(rows, key=lambda r: r["agreement"])
    below = [r for r in rows if r["agreement"] < 0.995]
    lines += [
        "",
        f"Agreement ≥ 99.5 % in {len(rows) - len(below)} of {len(rows)} cases; the lowest: "
        f"{worst['dataset']} {worst['scheme']} {worst['method']}, {100 * worst['agreement']:.2f} % "
        f"(online ATE {_f(worst['ate'])} m, batch {_f(worst['batch_ate'])} m).",
    ]
    write_section("online-generators", "\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=4)
    a = ap.parse_args()
    if a.child:
        ds, every, scheme, method = a.child
        print(json.dumps(child(ds, int(every), scheme, method)))
        return
    cases = [c for c in CASES if c[0] == "manhattan" and c[3] == "dcs"] if a.quick else CASES
    rows = []
    for ds, every, scheme, method in cases:
        r = run_child(__file__, [ds, every, scheme, method])
        ate = f"ATE {r['ate']:.3g} ({r['batch_ate']:.3g})"
        p99 = f"p99 {r['latency']['p99_ms']:.1f} ms"
        print(ds, scheme, method, f"agreement {r['agreement']:.4f}", ate, p99, flush=True)
        rows.append(r)
    (HERE / "online_generators.json").write_text(json.dumps(rows, indent=1))
    if not a.quick:
        write(rows)


if __name__ == "__main__":
    main()
