"""Benchmark: every robust method against every outlier generator and the real Bicocca files (issue 12).

    .venv/bin/loopsieve bench --preset robustness --db robustness.sqlite --jobs 2   # the sweep (~31 min)
    .venv/bin/python benchmarks/robustness.py peers                                  # GTSAM, csail + intel
    .venv/bin/python benchmarks/robustness.py robustness.sqlite                      # table + figure

The preset (python/loopsieve/bench/experiment.py, ``robustness``): csail, intel, manhattan, m3500 ×
the schemes random, mixed (ours), vertigo, risam, aliasing (other projects' recipes, docs/evaluation.md)
× 10 / 30 / 50 % × seeds 1–2, the five Bicocca files with their own loop closures (GPS truth), and the
3D graphs sphere2500 and garage (× random, mixed, aliasing × 20 %, seed 1); the methods
of ``ROBUSTNESS_METHODS`` (3D: ``ROBUSTNESS_3D_METHODS``) at their defaults. A configuration is
(dataset, scheme, percent); a method's score in it is its median ATE over the seeds (the paper's ATE
against the clean graph's least-squares optimum; Bicocca: against GPS). Writes the ``robustness``
section of RESULTS.md and ``benchmarks/robustness.png`` (performance profile: for each method, the
share of configurations where its median ATE is within a factor τ of the best method's).

``peers`` runs GTSAM's GNC (TLS, χ² probability 0.99, odometry known inliers) and LM with a DCS noise
model (Φ = 1) on the same injected graphs of csail and intel (GTSAM's GNC takes 10–15 min per manhattan
run: not there) and saves them to ``robustness_peers.json``; the table includes them where they ran.
"""

from __future__ import annotations

import pathlib
import statistics
import sys
import time
from collections import defaultdict

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import json  # noqa: E402

from results_file import write_section  # noqa: E402

import loopsieve  # noqa: E402
from loopsieve.bench import read_rows  # noqa: E402
from loopsieve.bench.experiment import ROBUSTNESS_METHODS  # noqa: E402

FOCUS = ["cps+", "cps", "dcs", "sc", "gnc", "pcm", "GTSAM GNC", "GTSAM DCS"]
PEERS_FILE = HERE / "robustness_peers.json"
PEER_DATASETS = ["csail", "intel"]


def peers() -> None:
    """GTSAM's GNC and DCS on the preset's csail and intel graphs (the same injections)."""
    import gtsam_peer
    from loopsieve import metrics
    from loopsieve.bench import preset

    exp = preset("robustness")
    rows = []
    for c in exp.cases():
        if c.dataset not in PEER_DATASETS or c.method.name != "cps" or c.study:
            continue
        g, labels = loopsieve.inject(
            loopsieve.read(c.dataset), scheme=c.scheme.name, outliers=c.percent, seed=c.seed
        )
        truth = loopsieve.truth(c.dataset)
        lc, out = g.is_loop_closure, labels.is_outlier(g.num_edges)
        for name, fn in (("GTSAM GNC", gtsam_peer.gnc), ("GTSAM DCS", gtsam_peer.dcs)):
            t0 = time.perf_counter()
            poses, accepted, _ = fn(g)
            seconds = time.perf_counter() - t0
            rows.append(
                {
                    "dataset": c.dataset,
                    "scheme": c.scheme.name,
                    "percent": c.percent,
                    "seed": c.seed,
                    "method_config": name,
                    "ate": metrics.ate(poses, truth.poses),
                    "accepted_outliers": int((accepted & lc & out).sum()),
                    "rejected_inliers": int((~accepted & lc & ~out).sum()),
                    "n_outliers": int((lc & out).sum()),
                    "n_inliers": int((lc & ~out).sum()),
                    "seconds": seconds,
                }
            )
            print(rows[-1], flush=True)
    PEERS_FILE.write_text(json.dumps(rows, indent=1) + "\n")
    print(f"wrote {PEERS_FILE}")


def near(ate: float, best: float) -> bool:
    """Within 5 % or 1 mm of the best (the issue's 'best or near-best')."""
    return ate <= best * 1.05 or ate - best <= 1e-3


def bounded(ate: float, best: float) -> bool:
    """Never more than 2× the best or 5 cm above it."""
    return ate <= 2 * best or ate - best <= 0.05


def wall(rows) -> float:
    """Seconds from the first run's start to the last one's end (the store's finish times)."""
    from datetime import datetime

    ends = [
        (datetime.fromisoformat(r["finished_at"]).timestamp(), r["seconds"])
        for r in rows
        if r.get("finished_at")
    ]
    return max(e for e, _ in ends) - min(e - s for e, s in ends) if ends else float("nan")


def main(db: str) -> None:
    rows = read_rows(db)
    if PEERS_FILE.exists():
        rows += json.loads(PEERS_FILE.read_text())
    names = [*ROBUSTNESS_METHODS, "GTSAM GNC", "GTSAM DCS"]
    methods = [m for m in names if any(r["method_config"] == m for r in rows)]
    by = defaultdict(list)
    for r in rows:
        by[(r["dataset"], r["scheme"], round(r["percent"]), r["method_config"])].append(r)
    configs = sorted({k[:3] for k in by}, key=lambda c: (c[0].startswith("bicocca"), c))
    med = {k: statistics.median(r["ate"] for r in v) for k, v in by.items()}
    secs = {k: statistics.median(r["seconds"] for r in v) for k, v in by.items()}
    stats = {m: dict(near=0, bounded=0, catastrophic=[], worst=(1.0, None), n=0) for m in methods}
    table = []
    for c in configs:
        ates = {m: med[(*c, m)] for m in methods if (*c, m) in med}
        best = min(ates.values())
        for m, a in ates.items():
            s = stats[m]
            s["n"] += 1
            s["near"] += near(a, best)
            s["bounded"] += bounded(a, best)
            if a > 1.0 and best < 0.1:
                s["catastrophic"].append(c)
            ratio = a / best if best > 0 else (1.0 if a == 0 else float("inf"))
            if not bounded(a, best) and ratio > s["worst"][0]:
                s["worst"] = (ratio, c)
        winner = min(ates, key=ates.get)
        cells = [f"**{ates[m]:.3g}**" if m == winner else f"{ates[m]:.3g}" for m in FOCUS if m in ates]
        table.append(f"| {c[0]} | {c[1]} | {c[2]} | " + " | ".join(cells) + f" | {winner} {best:.3g} |")
    # precision / recall over every run (synthetic outliers: the labels)
    pr = {}
    for m in methods:
        rs = [r for r in rows if r["method_config"] == m and r["n_outliers"]]
        acc_out = sum(r["accepted_outliers"] for r in rs)
        rej_in = sum(r["rejected_inliers"] for r in rs)
        n_out = sum(r["n_outliers"] for r in rs)
        n_in = sum(r["n_inliers"] for r in rs)
        tp = n_in - rej_in
        pr[m] = (tp / max(tp + acc_out, 1), tp / max(n_in, 1), acc_out, n_out, rej_in, n_in)
    # time against cps on the same graph
    ratio = defaultdict(list)
    for (d, s, p, m), t in secs.items():
        if (d, s, p, "cps") in secs and secs[(d, s, p, "cps")] > 0:
            ratio[m].append(t / secs[(d, s, p, "cps")])
    total_s = sum(r["seconds"] for r in rows)
    summary = [
        "| method | best or within 5 % / 1 mm | within 2× / 5 cm | catastrophic (> 1 m where one < 0.1 m) "
        "| worst ratio to the best (configuration) | precision | recall (false accepted / true rejected) "
        "| time ÷ cps (median, max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        s = stats[m]
        worst = f"{s['worst'][0]:.3g} ({' '.join(map(str, s['worst'][1]))})" if s["worst"][1] else "–"
        p, rc, ao, no, ri, ni = pr[m]
        tr = ratio.get(m, [])
        tt = f"{statistics.median(tr):.2f}, {max(tr):.2f}" if tr else "–"
        summary.append(
            f"| {m} | {s['near']} of {s['n']} | {s['bounded']} of {s['n']} | {len(s['catastrophic'])} "
            f"| {worst} | {p:.4f} | {rc:.4f} ({ao} of {no} / {ri} of {ni}) | {tt} |"
        )
    cat = stats.get("cps+", {}).get("catastrophic", [])
    text = (
        "## Robustness: every generator, every method (issue 12)\n\n"
        f"Command: `.venv/bin/loopsieve bench --preset robustness --db robustness.sqlite --jobs 2` "
        f"({len(rows)} runs, {total_s / 60:.0f} min of run time on 2 worker processes sharing this 2-core "
        f"machine), then `.venv/bin/python benchmarks/robustness.py robustness.sqlite`. loopsieve "
        f"{loopsieve.__version__}, {time.strftime('%Y-%m-%d')}. Every method at its documented defaults. "
        "Configurations: csail, intel, manhattan, m3500 × random, mixed (ours), vertigo, risam, aliasing "
        "(docs/evaluation.md) × 10 / 30 / 50 % outliers, seeds 1–2 (median ATE over the seeds, m, against "
        "the clean graph's least-squares optimum), and the five Bicocca files with their own loop closures "
        "(one run, ATE against GPS), and the 3D graphs sphere2500 and garage × random, mixed, aliasing × "
        "20 % (seed 1; every method but gnc and ofcc, which take minutes per sphere2500 run; torus3d and "
        "cubicle left out: 1–4 min per run, and on torus3d every robust method ends ≈ 5 m from the "
        "least-squares truth, which none reaches). "
        "GTSAM's GNC and DCS (`robustness.py peers`) on csail and intel only "
        "(GNC takes 10–15 min per manhattan run); on intel, from the file's poses, both end 14.3 m off in "
        f"every run (as in 'Robust methods'). Wall time of the sweep: {wall(rows) / 60:.0f} min.\n\n"
        + "\n".join(summary)
        + "\n\n"
        + (f"cps+ catastrophic in: {', '.join(' '.join(map(str, c)) for c in cat)}.\n\n" if cat else "")
        + "![performance profile](robustness.png)\n\n"
        + "Median ATE per configuration (bold: the lowest of these columns; last column: the lowest of every "
        "method):\n\n"
        + "| dataset | scheme | % | "
        + " | ".join(m for m in FOCUS if m in methods)
        + " | best |\n|---|---|---|"
        + "---|" * (len([m for m in FOCUS if m in methods]) + 1)
        + "\n"
        + "\n".join(table)
    )
    figure(stats, med, configs, methods)
    print(text)
    print(f"wrote {write_section('robustness', text)}")


def figure(stats, med, configs, methods) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    taus = np.logspace(0, 4, 200)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = plt.cm.tab20(np.linspace(0, 1, 20))
    for k, m in enumerate(methods):
        ratios = []
        for c in configs:
            if (*c, m) not in med:
                continue
            best = min(med[(*c, x)] for x in methods if (*c, x) in med)
            a = med[(*c, m)]
            ratios.append(1.0 if near(a, best) else a / max(best, 1e-12))
        ratios = np.array(ratios)
        share = [(ratios <= t).mean() for t in taus]
        style = dict(lw=2.4 if m == "cps+" else 1.2, ls="--" if m.startswith("GTSAM") else "-")
        ax.step(taus, share, where="post", label=m, color=colors[(2 * k) % 20 + (k >= 10)], **style)
    ax.set_xscale("log")
    ax.set_xlabel("τ: median ATE within τ × the best method's (within 5 % or 1 mm counts as 1)")
    ax.set_ylabel("share of configurations")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="lower right")
    ax.set_title(f"Robustness preset: {len(configs)} configurations")
    fig.tight_layout()
    fig.savefig(HERE / "robustness.png", dpi=110)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    peers() if sys.argv[1] == "peers" else main(sys.argv[1])
