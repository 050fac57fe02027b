"""Online replay latency of this build against an earlier one, in alternating pairs (one fresh process
per run), on the stream of `benchmarks/online.py` (its `_graph`: the dataset with 30 % mixed outliers,
seed 1; the clean one for l2).

    .venv/bin/python benchmarks/replay_ab.py --baseline DIR [--pairs 3] [--case manhattan cps 1 ...]

DIR holds the earlier build (``pip install --no-deps --target DIR WHEEL``). Per pair: the earlier build,
then this one, on the same stream; the ratio of a pair's p99 (now ÷ before) is far steadier on a shared
machine than one run's p99 (docs/online.md). Checks that both builds end with the same verdicts and
poses (bit for bit), or else the same verdicts (a change that rounds otherwise). Writes the ``replay-ab``
section of RESULTS.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import platform
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import run_child, write_section  # noqa: E402


def child(dataset: str, method: str, every: int) -> dict:
    import numpy as np
    from online import _graph

    import loopsieve as ls

    g, _ = _graph(dataset, method)
    rep = ls.replay(g, method, every=every)
    r = rep.result
    verdicts = np.asarray(r.accepted).tobytes()
    digest = hashlib.sha256(r.poses.tobytes() + verdicts).hexdigest()
    return {
        "latency": rep.latency(),
        "solves": rep.solves,
        "answer": digest,
        "verdicts": hashlib.sha256(verdicts).hexdigest(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--case", nargs=3, action="append", metavar=("DATASET", "METHOD", "EVERY"))
    ap.add_argument("--child", nargs=3)
    ap.add_argument("--note", default="", help="what the earlier build is (for the section)")
    a = ap.parse_args()
    if a.child:
        ds, method, every = a.child
        print(json.dumps(child(ds, method, int(every))))
        return
    if not a.baseline:
        ap.error("--baseline DIR is required (an earlier build: pip install --no-deps --target DIR WHEEL)")
    import loopsieve as ls

    cases = a.case or [["manhattan", "cps", "1"]]
    rows = []
    for ds, method, every in cases:
        runs = []
        for _ in range(a.pairs):
            before = run_child(__file__, [ds, method, every], baseline=a.baseline)
            now = run_child(__file__, [ds, method, every])
            runs.append((before, now))
            print(ds, method, [round(r["latency"]["p99_ms"], 1) for r in (before, now)], flush=True)
        ratios = [n["latency"]["p99_ms"] / b["latency"]["p99_ms"] for b, n in runs]
        p50 = [n["latency"]["p50_ms"] / b["latency"]["p50_ms"] for b, n in runs]
        total = [n["latency"]["total_s"] / b["latency"]["total_s"] for b, n in runs]
        rows.append(
            {
                "case": f"{ds} {method} (every {every})",
                "before_p99": statistics.median(b["latency"]["p99_ms"] for b, _ in runs),
                "now_p99": statistics.median(n["latency"]["p99_ms"] for _, n in runs),
                "ratio": statistics.median(ratios),
                "range": (min(ratios), max(ratios)),
                "p50": statistics.median(p50),
                "total": statistics.median(total),
                "same": (
                    "yes"
                    if all(b["answer"] == n["answer"] for b, n in runs)
                    else "verdicts only"
                    if all(b.get("verdicts") == n.get("verdicts") for b, n in runs)
                    else "no"
                ),
            }
        )
    lines = [
        "## Online replay: this build against an earlier one (issue: online robust PGO)",
        "",
        f"Command: `.venv/bin/python benchmarks/replay_ab.py --baseline DIR --pairs {a.pairs}"
        + "".join(f" --case {' '.join(c)}" for c in (a.case or []))
        + f"` (DIR: {a.note or 'the earlier build'}). Machine: 2 cores (shared), {platform.machine()}, "
        f"Python {platform.python_version()}, loopsieve {ls.__version__}; {time.strftime('%Y-%m-%d')}. "
        "The stream of 'Online replay' (30 % mixed outliers, seed 1); per pair the earlier build, then "
        "this one, each in a fresh process; ratios: now ÷ before, the median of the pairs (range).",
        "",
        "| case | p99 ms before | p99 ms now | p99 ratio (range) | p50 ratio | total time ratio "
        "| same answer (poses and verdicts bit for bit; or verdicts only) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["range"]
        lines.append(
            f"| {r['case']} | {r['before_p99']:.1f} | {r['now_p99']:.1f} | {r['ratio']:.2f} "
            f"({lo:.2f}–{hi:.2f}) | {r['p50']:.2f} | {r['total']:.2f} | {r['same']} |"
        )
    write_section("replay-ab", "\n".join(lines))


if __name__ == "__main__":
    main()
