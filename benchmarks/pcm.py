"""PCM cost against the loop-closure count: 1,000 and 5,000 loop closures, 2D and 3D.

    .venv/bin/python benchmarks/pcm.py            # writes the pcm section of benchmarks/RESULTS.md
    .venv/bin/python benchmarks/pcm.py --quick    # 1,000 only, prints, writes nothing

Graphs: city10000 (2D) and sphere2500 (3D) with a seeded random subset of their loop closures as
inliers, plus seeded random outliers from ``loopsieve.inject`` (10 % and 50 %), so that the total is
1,000 or 5,000 loop closures. Times are one run of ``loopsieve.pcm.select`` (default confidence 0.99,
time_budget 1 s) on a shared 2-core machine.
"""

from __future__ import annotations

import os
import pathlib
import platform
import sys
import time

import numpy as np

import loopsieve as ls
from loopsieve import pcm

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from results_file import write_section

HERE = pathlib.Path(__file__).resolve().parent


def subset(graph: ls.PoseGraph, n_lc: int, seed: int) -> ls.PoseGraph:
    """``graph`` with its odometry and ``n_lc`` of its loop closures (seeded choice, edge order kept)."""
    lc = np.flatnonzero(graph.is_loop_closure)
    if n_lc > len(lc):
        raise SystemExit(f"{graph.source}: only {len(lc)} loop closures")
    keep = np.sort(np.random.default_rng(seed).choice(lc, n_lc, replace=False))
    edges = np.sort(np.concatenate([np.flatnonzero(~graph.is_loop_closure), keep]))
    if not np.array_equal(graph.ids, np.arange(graph.num_poses)):
        raise SystemExit(f"{graph.source}: vertex ids are not 0 … N−1")
    return ls.PoseGraph.from_arrays(
        graph.poses,
        graph.edge_from[edges],
        graph.edge_to[edges],
        graph.measurements[edges],
        graph.information[edges],
    )


def case(name: str, total: int, percent: int, seed: int = 1) -> dict:
    base = ls.read(name)
    n_out = round(total * percent / 100)
    n_in = min(total - n_out, int(base.is_loop_closure.sum()))
    n_out = total - n_in
    g0 = subset(base, n_in, seed)
    g, labels = ls.inject(g0, scheme="random", count=n_out, seed=seed)
    t = time.perf_counter()
    s = pcm.select(g)
    wall = time.perf_counter() - t
    acc = s.accepted(g.num_edges)
    lc = labels.loop_closure_mask(g.num_edges)
    bad = labels.is_outlier(g.num_edges)
    tp, fp = int((acc & lc & ~bad).sum()), int((acc & bad).sum())
    return {
        "graph": name,
        "dim": g.dim,
        "lcs": int(lc.sum()),
        "n_in": int(labels.n_in),
        "n_out": int(labels.n_out),
        "odometry_pass": int(s.odometry_consistent.sum()),
        "pairs": int(s.odometry_consistent.sum()) * (int(s.odometry_consistent.sum()) - 1) // 2,
        "consistent_pairs": s.consistent_pairs,
        "clique": s.clique_size,
        "exact": s.exact,
        "work": s.work,
        "precision": tp / max(tp + fp, 1),
        "recall": tp / max(int(labels.n_in), 1),
        **{f"t_{k}": v for k, v in s.timings.items()},
        "wall": wall,
    }


def row(r: dict) -> str:
    ns_pair = 1e9 * r["t_pairwise"] / max(r["pairs"], 1)
    ns_unit = 1e9 * r["t_clique"] / max(r["work"], 1)
    return (
        f"| {r['graph']} | {r['dim']}D | {r['lcs']} | {r['n_in']} / {r['n_out']} | {r['odometry_pass']} | "
        f"{r['consistent_pairs']} | {r['clique']} ({'exact' if r['exact'] else 'budget'}) | "
        f"{r['precision']:.3f} / {r['recall']:.3f} | {1e3 * r['t_odometry']:.1f} | "
        f"{1e3 * r['t_pairwise']:.0f} ({ns_pair:.0f} ns/pair) | "
        f"{1e3 * r['t_clique']:.0f} ({ns_unit:.2f} ns/unit) | "
        f"{1e3 * r['t_total']:.0f} |"
    )


HEADER = (
    "| graph | dim | LCs | inliers / outliers | pass odometry test | consistent pairs | clique | precision / "
    "recall | odometry ms | pairwise ms | clique ms | total ms |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    cases = [
        (n, t, p)
        for t in ([1000] if quick else [1000, 5000])
        for n in ("city10000", "sphere2500")
        for p in (10, 50)
    ]
    rows = []
    print(HEADER)
    seen = set()
    for n, t, p in cases:
        r = case(n, t, p)
        if (n, r["n_in"], r["n_out"]) in seen:
            continue  # sphere2500 at 5,000: both percentages give all 2,450 inliers + 2,550 outliers
        seen.add((n, r["n_in"], r["n_out"]))
        rows.append(r)
        print(row(r), flush=True)
    if quick:
        return
    text = HEADER + "\n" + "\n".join(row(r) for r in rows)
    section = (
        f"## PCM: cost against the loop-closure count (issue 4, item 6)\n\n"
        f"Command: `.venv/bin/python benchmarks/pcm.py`. Machine: {os.cpu_count()} cores (shared), "
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, loopsieve "
        f"{ls.__version__}; {time.strftime('%Y-%m-%d')}.\n\n"
        "Graphs: a seeded subset of the dataset's loop closures (inliers) plus seeded random outliers "
        "(`loopsieve.inject`, scheme random, seed 1), 1,000 or 5,000 loop closures in all (sphere2500 has "
        "2,450, so its 5,000 cases are 2,450 inliers + 2,550 outliers). `loopsieve.pcm.select` with the "
        "defaults (confidence 0.99, time_budget 1 s), one run. Pairwise tests are O(m²) in the m loop "
        "closures that pass the odometry test, O(1) each (O(D³) flops, prefix-sum covariances); the "
        "clique search is exponential in the worst case and stops at its work budget (5·10⁸ units per "
        "second of time_budget), returning the best clique found (`budget`) instead of a proven maximum "
        "(`exact`). ns/unit: measured clique time per work unit.\n\n" + text
    )
    path = write_section("pcm", section)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(sys.argv[1:])
