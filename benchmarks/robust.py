"""Benchmark: every robust method on seeded outlier graphs, next to GTSAM's GNC and DCS on the same
files in the same run (issue 4's table).

    .venv/bin/python benchmarks/robust.py              # seeds 1-3, writes the robust section of RESULTS.md
    .venv/bin/python benchmarks/robust.py --seeds 1    # seed 1 only
    .venv/bin/python benchmarks/robust.py --quick --datasets csail,intel   # seed 1, prints only

Takes about an hour: GTSAM's GNC needs 10–15 min per manhattan run with 50 % outliers.

Graphs: csail, manhattan, intel with 10 % and 50 % random outliers (``loopsieve.inject``, seeds 1–3).
Per method and configuration: median over seeds of precision, recall (of the inlier decision over
loop closures), the paper's ATE against the least-squares optimum of the clean graph, and wall time
(the fastest of three runs when a run takes under 0.5 s);
and the time relative to our l2 solve of the same graph. GTSAM: ``GncLMOptimizer`` (TLS, odometry and
the prior as known inliers, inlier threshold at χ² probability 0.99) and LM with a DCS robust noise
model (Φ = 1) on the loop closures; verdicts: GNC weight > 0.5, DCS scale min(1, 2Φ/(Φ + χ²)) > 0.5 at
GTSAM's solution. Last column (our gnc and dcs, and the GTSAM rows): the share of loop closures on
which our method's verdict equals GTSAM's, the lowest over the seeds.
"""

from __future__ import annotations

import importlib.metadata
import pathlib
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from results_file import write_section  # noqa: E402

import gtsam_peer  # noqa: E402
import loopsieve  # noqa: E402
from loopsieve import metrics  # noqa: E402

DATASETS = ["csail", "manhattan", "intel"]
PERCENTS = [10, 50]
SEEDS = [1, 2, 3]


def our_methods() -> list[str]:
    return [m["name"] for m in loopsieve.methods()]


def timed(fn, *args, **kwargs):
    """(result, seconds) of ``fn(*args, **kwargs)``: one run, or the fastest of three when one takes
    under half a second. A function returning a tuple whose last item is a float reports its own time
    (the GTSAM peers: the optimiser's run without building the factor graph)."""

    def once():
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        elapsed = time.perf_counter() - t0
        return out, out[-1] if isinstance(out, tuple) and isinstance(out[-1], float) else elapsed

    out, best = once()
    if best < 0.5:
        for _ in range(2):
            best = min(best, once()[1])
    return out, best


PEERS = {
    "GTSAM GNC-TLS": (lambda g: gtsam_peer.gnc(g), "gnc"),
    "GTSAM DCS Φ=1": (lambda g: gtsam_peer.dcs(g, phi=1.0), "dcs"),
}


def run(seeds: list[int]) -> list[dict]:
    rows = []
    for name in DATASETS:
        truth = loopsieve.truth(name)
        base = loopsieve.read(name)
        for pct in PERCENTS:
            per: dict[str, list[dict]] = {}
            for seed in seeds:
                g, labels = loopsieve.inject(base, scheme="random", outliers=f"{pct}%", seed=seed)
                lc = g.is_loop_closure
                is_out = labels.is_outlier(g.num_edges)
                t_l2 = None
                verdicts = {}
                for m in our_methods():
                    r, sec = timed(loopsieve.optimize, g, m)
                    if m == "l2":
                        t_l2 = sec
                    verdicts[m] = r.accepted
                    acc = metrics.acceptance(r.accepted, is_out, mask=lc)
                    per.setdefault(m, []).append(
                        {
                            "p": acc["precision"],
                            "r": acc["recall"],
                            "ate": metrics.ate(r.poses, truth.poses),
                            "s": sec,
                            "rel": sec / t_l2,
                            "agree": float("nan"),
                        }
                    )
                for label, (fn, ours) in PEERS.items():
                    try:
                        (poses, accepted, _), sec = timed(fn, g)
                    except Exception as e:  # report, don't hide
                        print(f"{label} failed on {name} {pct}% seed {seed}: {e}", file=sys.stderr)
                        continue
                    acc = metrics.acceptance(accepted, is_out, mask=lc)
                    agree = float(np.mean(accepted[lc] == verdicts[ours][lc]))
                    per[ours][-1]["agree"] = agree
                    per.setdefault(label, []).append(
                        {
                            "p": acc["precision"],
                            "r": acc["recall"],
                            "ate": metrics.ate(poses, truth.poses),
                            "s": sec,
                            "rel": sec / t_l2,
                            "agree": agree,
                        }
                    )
                print(f"{name} {pct}% seed {seed} done", flush=True)
            for m, vals in per.items():
                keys = ("p", "r", "ate", "s", "rel")
                med = {k: statistics.median(v[k] for v in vals) for k in keys}
                agreements = [v["agree"] for v in vals if not np.isnan(v["agree"])]
                med["agree"] = min(agreements) if agreements else float("nan")
                rows.append({"dataset": name, "percent": pct, "method": m, **med, "seeds": len(vals)})
                print(
                    f"{name:10s} {pct:3d}% {m:16s} P {med['p']:.3f} R {med['r']:.3f} ATE {med['ate']:.4g} m "
                    f"{1e3 * med['s']:.1f} ms ({med['rel']:.2f}× l2)",
                    flush=True,
                )
    return rows


def percent_or_blank(x: float) -> str:
    return "" if np.isnan(x) else f"{100 * x:.1f} %"


def table(rows: list[dict]) -> str:
    head = (
        "| dataset | outliers | method | precision | recall | ATE (m) | time (ms) | × our l2 | "
        "verdicts = GTSAM's (lowest over seeds) |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    body = [
        f"| {r['dataset']} | {r['percent']} % | {r['method']} | {r['p']:.3f} | {r['r']:.3f} | "
        f"{r['ate']:.4g} | {1e3 * r['s']:.1f} | {r['rel']:.2f} | "
        f"{percent_or_blank(r['agree'])} |"
        for r in rows
    ]
    return "\n".join([head, *body])


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    seeds = SEEDS
    if "--seeds" in argv:
        seeds = SEEDS[: int(argv[argv.index("--seeds") + 1])]
    if quick:
        seeds = SEEDS[:1]
    if "--datasets" in argv:
        DATASETS[:] = argv[argv.index("--datasets") + 1].split(",")
    rows = run(seeds)
    text = table(rows)
    print(text)
    if quick:
        return
    section = (
        f"## Robust methods on seeded outliers (issue: robust back-ends)\n\n"
        f"Command: `.venv/bin/python benchmarks/robust.py`. gtsam {importlib.metadata.version('gtsam')}, "
        f"loopsieve {loopsieve.__version__}; {time.strftime('%Y-%m-%d')}. Random outliers "
        f"(`loopsieve.inject`, seeds {', '.join(map(str, seeds))}); medians over seeds; every method at its "
        "documented defaults; the last column: the share of loop closures on which our gnc / dcs verdicts "
        "equal GTSAM's GNC / DCS (lowest over seeds); ATE = the paper's ATE against the least-squares "
        "optimum of the clean graph.\n\n" + text
    )
    path = write_section("robust", section)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
