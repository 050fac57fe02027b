"""Benchmark: the refinement of pruned steps (conjugate gradients preconditioned by the factor of the
graph without the loop closures out of the structure), against the unpruned solve and, optionally,
another build of loopsieve, one fresh child process per run.

    .venv/bin/python benchmarks/refinement.py                        # this build: prune on and off
    .venv/bin/python benchmarks/refinement.py --baseline DIR         # and the build installed in DIR
    .venv/bin/python benchmarks/refinement.py --quick                # the first three cases

Each run: the bundled (or generated, `grid N`) graph with outliers injected (seed 1), then
`loopsieve.optimize(graph, method, prune=...)` timed alone on one thread (`set_threads(1)`: the
factorisations' split would add noise). The pruned runs of this build and of the baseline alternate,
REPEATS times each, and the best time is kept; the unpruned run is the reference for the verdicts
and poses. `--baseline DIR`: a directory holding another build's package (`pip install --target DIR
loopsieve-….whl`), put first on the child's path. Writes the ``refinement`` section of RESULTS.md
(not with --quick).
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import run_child, write_section  # noqa: E402

CASES = [
    ("m3500", "mixed", 10, "dcs"),
    ("manhattan", "random", 10, "dcs"),
    ("manhattan", "mixed", 30, "dcs"),
    ("garage", "random", 20, "dcs"),
    ("garage", "random", 20, "cps"),
    ("grid 10000", "random", 30, "dcs"),
    ("grid 10000", "random", 30, "cps"),
    ("sphere2500", "mixed", 30, "sc"),
    ("city10000", "random", 30, "dcs"),
]
REPEATS = 2


def child(ds: str, scheme: str, pct: int, method: str, prune: bool, out: str) -> None:
    import loopsieve as ls

    ls.set_threads(1)
    if ds.startswith("grid "):
        g, _ = ls.generate("grid", poses=int(ds.split()[1]), dim=2, seed=1)
    else:
        g = ls.read(ds)
    g, _ = ls.inject(g, scheme=scheme, outliers=pct, seed=1)
    t0 = time.perf_counter()
    r = ls.optimize(g, method, prune=prune)
    seconds = time.perf_counter() - t0
    np.save(out, np.asarray(r.poses))
    row = {
        "seconds": seconds,
        "iterations": r.iterations,
        "rounds": r.system.get("refinement_rounds"),
        "reanalyses": r.system["reanalyses"],
        "accepted": np.asarray(r.accepted, dtype=bool).tolist(),
        "cost": r.cost,
    }
    print(json.dumps(row))


def run(case: tuple, prune: bool, baseline: str | None, tmp: str) -> dict:
    out = os.path.join(tmp, f"poses_{len(os.listdir(tmp))}.npy")
    row = run_child(__file__, [*case, "1" if prune else "0", out], baseline=baseline)
    row["poses"] = np.load(out)
    return row


def gap(a: np.ndarray, b: np.ndarray) -> float:
    d = 2 if a.shape[1] == 3 else 3  # positions: x y of x y θ, x y z of x y z qx qy qz qw
    return float(np.abs(a[:, :d] - b[:, :d]).max())


def main(quick: bool, baseline: str | None) -> None:
    import loopsieve

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES[:3] if quick else CASES:
            off = run(case, False, None, tmp)
            ours, theirs = None, None
            for _ in range(REPEATS):
                for who in ("base", "ours") if baseline else ("ours",):
                    r = run(case, True, baseline if who == "base" else None, tmp)
                    if who == "ours":
                        ours = r if ours is None or r["seconds"] < ours["seconds"] else ours
                    else:
                        theirs = r if theirs is None or r["seconds"] < theirs["seconds"] else theirs
            rows.append((case, off, ours, theirs))
            print(
                case,
                f"off {off['seconds']:.3f} s",
                f"ours {ours['seconds']:.3f} s, {ours['rounds']} rounds",
                f"baseline {theirs['seconds']:.3f} s" if theirs else "",
                flush=True,
            )
    if quick:
        return

    def same(a: dict, b: dict) -> str:
        differ = sum(x != y for x, y in zip(a["accepted"], b["accepted"]))
        return "yes" if differ == 0 else f"{differ} differ"

    head = (
        "| graph | method | unpruned s | baseline pruned s | pruned s | iterations (unpruned / pruned) "
        "| rounds | verdicts as unpruned | largest position gap m |"
    )
    lines = [
        "## Refinement of pruned steps: the graph without the edges out as preconditioner (issue 13)",
        "",
        f"Command: `.venv/bin/python benchmarks/refinement.py{' --baseline DIR' if baseline else ''}` "
        f"(loopsieve {loopsieve.__version__}, {platform.machine()}, {os.cpu_count()} cores, one thread per "
        f"run, {time.strftime('%Y-%m-%d')}; outliers injected with seed 1; best of {REPEATS} alternating "
        "runs, one fresh process each). 'pruned': `prune=True` (the default); 'baseline': the build "
        "before, whose preconditioner kept the edges' diagonal blocks and refined to 1e-12 (when given); "
        "'rounds': conjugate-gradient rounds of the pruned solve (`system['refinement_rounds']`). "
        "The gap: the pruned solve's positions against the unpruned one's.",
        "",
        head,
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (ds, scheme, pct, method), off, ours, theirs in rows:
        lines.append(
            f"| {ds}, {pct} % {scheme} | {method} | {off['seconds']:.3f} | "
            + (f"{theirs['seconds']:.3f}" if theirs else "—")
            + f" | {ours['seconds']:.3f} | {off['iterations']} / {ours['iterations']} | {ours['rounds']} | "
            f"{same(off, ours)} | {gap(off['poses'], ours['poses']):.1e} |"
        )
    write_section("refinement", "\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        a = sys.argv[2:]
        child(a[0], a[1], int(a[2]), a[3], a[4] == "1", a[5])
    else:
        base = None
        if "--baseline" in sys.argv:
            base = sys.argv[sys.argv.index("--baseline") + 1]
        main(quick="--quick" in sys.argv, baseline=base)
