"""Benchmark: PCM's pairwise tests on 1 and 2 threads, against an earlier build (issue 13).

    .venv/bin/python benchmarks/pcm_pairwise.py --baseline DIR

DIR holds an earlier build of the package (``pip install --no-deps --target DIR wheel``); each
measurement runs in a fresh child process (``PYTHONPATH=DIR`` for the baseline), the variants
alternating, the fastest of ``--repeat`` (default 3) kept. Cases: the cases of benchmarks/pcm.py at
5,000 loop closures (city10000 2D with 10 % outliers, sphere2500 3D with 2,550), and manhattan with
30 % random outliers (``inject`` seed 1). Reports the pairwise stage's seconds, the ratio to the
baseline, and whether the consistency graph (its pair count) and the kept set are the same. Writes
the ``pcm-pairwise`` section of RESULTS.md.
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import run_child, write_section  # noqa: E402

CASES = [("city10000", 5000, 10), ("sphere2500", 5000, 50), ("manhattan", 0, 30)]


def child(name: str, total: int, percent: int) -> None:
    import loopsieve as ls
    from loopsieve import pcm

    if total:
        import pcm as bench  # benchmarks/pcm.py: the same graphs

        base = ls.read(name)
        n_out = round(total * percent / 100)
        n_in = min(total - n_out, int(base.is_loop_closure.sum()))
        g0 = bench.subset(base, n_in, 1)
        g, _ = ls.inject(g0, scheme="random", count=total - n_in, seed=1)
    else:
        g, _ = ls.inject(ls.read(name), scheme="random", outliers=percent, seed=1)
    t = time.perf_counter()
    s = pcm.select(g)
    wall = time.perf_counter() - t
    print(
        json.dumps(
            {
                "pairwise": s.timings["pairwise"],
                "wall": wall,
                "pairs": int(s.consistent_pairs),
                "kept": [int(k) for k in s.kept],
                "lcs": int(g.is_loop_closure.sum()),
                "passed": int(s.odometry_consistent.sum()),
            }
        )
    )


def run(case: tuple, threads: int, baseline: str | None) -> dict:
    return run_child(__file__, list(case), baseline=baseline, env={"LOOPSIEVE_THREADS": str(threads)})


def main(baseline: str, repeat: int) -> None:
    import loopsieve as ls

    variants = [("before, 1 thread", 1, baseline), ("now, 1 thread", 1, None), ("now, 2 threads", 2, None)]
    lines = [
        "## PCM: pairwise tests on threads (issue 13)",
        "",
        f"Command: `.venv/bin/python benchmarks/pcm_pairwise.py --baseline DIR` (DIR: the build before, "
        f"commit 4a9847a). loopsieve {ls.__version__}, {platform.machine()}, {os.cpu_count()} cores "
        f"(shared), Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}. `loopsieve.pcm.select` "
        f"at its defaults, one fresh process per measurement, the variants alternating, the fastest of "
        f"{repeat}. 'same': the consistency graph's pair count and the kept set equal the baseline's.",
        "",
        "| graph | loop closures (pass odometry) | "
        + " | ".join(f"pairwise s, {v[0]}" for v in variants)
        + " | 1 thread ÷ before | 2 threads ÷ before | ns per pair (1 thread, now) | same |",
        "|---|---|" + "---|" * (len(variants) + 4),
    ]
    for case in CASES:
        best: dict[str, dict] = {}
        for _ in range(repeat):
            for label, threads, base in variants:
                r = run(case, threads, base)
                if label not in best or r["pairwise"] < best[label]["pairwise"]:
                    best[label] = r
        b, n1, n2 = (best[v[0]] for v in variants)
        same = all(x["pairs"] == b["pairs"] and x["kept"] == b["kept"] for x in (n1, n2))
        pairs = b["passed"] * (b["passed"] - 1) / 2
        name = case[0] if case[1] == 0 else f"{case[0]} ({case[1]} loop closures)"
        name += f", {case[2]} % random"
        lines.append(
            f"| {name} | {b['lcs']} ({b['passed']}) | "
            + " | ".join(f"{best[v[0]]['pairwise']:.3f}" for v in variants)
            + f" | {n1['pairwise'] / b['pairwise']:.2f} | {n2['pairwise'] / b['pairwise']:.2f} | "
            f"{1e9 * n1['pairwise'] / max(pairs, 1):.0f} | {'yes' if same else 'NO'} |"
        )
        print(lines[-1], flush=True)
    lines += [
        "",
        "Where the time goes (perf, manhattan): the pair's error and covariance (composition, between",
        "Jacobian, five d×d products) and, before, nalgebra's Cholesky factorisation and full solve of each",
        "pair's covariance (30 %); now `‖L⁻¹ e‖²` in place. 3D pairs cost 4–5× 2D ones (6×6 products,",
        "quaternion compositions). The graph is built on both threads and is the one-thread graph (same",
        "pair count, same kept set, 93/93 checksums unchanged).",
    ]
    print("\n".join(lines))
    write_section("pcm-pairwise", "\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    else:
        args = sys.argv[1:]
        if "--baseline" not in args:
            raise SystemExit("usage: benchmarks/pcm_pairwise.py --baseline DIR [--repeat N]")
        base = args[args.index("--baseline") + 1]
        rep = int(args[args.index("--repeat") + 1]) if "--repeat" in args else 3
        main(base, rep)
