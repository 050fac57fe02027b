"""Benchmark: one cps+ parameter at two values on the robustness preset's graphs (issue 12).

    .venv/bin/python benchmarks/cps_plus_ab.py verify_iterations 10 2

The graphs of the robustness sweep: csail, intel, manhattan, m3500 × random, mixed, vertigo, risam,
aliasing × 10 / 30 / 50 % × seeds 1–2; sphere2500 and garage × random, mixed, aliasing × 20 %
(seed 1); the five Bicocca files with their own loop closures — 131 in all. Per graph cps+ with the
parameter at the first value (A) and at the second (B), one after the other in this process (the
machine's drift hits both alike); ATE (the paper's) against ``loopsieve.truth``. The table lists the
graphs whose verdicts or chosen answer differ and the ten largest time changes either way; the
summary the ratio B ÷ A. Writes the ``cps-plus-ab`` section of RESULTS.md (``--no-write``: print
only; ``--graphs csail,intel``: those graphs only).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

SCHEMES = ["random", "mixed", "vertigo", "risam", "aliasing"]
BICOCCA = ["bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75", "bicocca-strict"]
CASES = [
    (ds, sc, p, s)
    for ds in ("csail", "intel", "manhattan", "m3500")
    for sc in SCHEMES
    for p in (10, 30, 50)
    for s in (1, 2)
]
CASES += [(ds, sc, 20, 1) for ds in ("sphere2500", "garage") for sc in ("random", "mixed", "aliasing")]
CASES += [(b, None, 0, 0) for b in BICOCCA]


def value(text: str):
    """A parameter value as given on the command line: int, float, bool or text."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def run(ls, g, truth, params: dict):
    t = time.perf_counter()
    r = ls.optimize(g, "cps+", **params)
    seconds = time.perf_counter() - t
    chosen = r.diagnostics["verification"]["chosen"]
    return seconds, ls.evaluate(r, truth)["trajectory"]["ate"], np.asarray(r.accepted).copy(), chosen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("param")
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--graphs", default="", help="comma-separated dataset names (default: all)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    sys.stdout.reconfigure(line_buffering=True)
    import loopsieve as ls

    names = set(filter(None, args.graphs.split(",")))
    cases = [c for c in CASES if not names or c[0] in names]
    pa, pb = {args.param: value(args.a)}, {args.param: value(args.b)}
    rows = []
    for name, scheme, pct, seed in cases:
        g = ls.read(name)
        if scheme:
            g, _ = ls.inject(g, scheme=scheme, outliers=pct, seed=seed)
        truth = ls.truth(name)
        a, b = run(ls, g, truth, pa), run(ls, g, truth, pb)
        case = name if not scheme else f"{name}, {pct} % {scheme}, seed {seed}"
        differ = int((a[2] != b[2]).sum())
        rows.append((case, a, b, differ))
        print(case, f"{a[0]:.3f} → {b[0]:.3f} s", f"ATE {a[1]:.4g} → {b[1]:.4g}", a[3], b[3], differ)

    ratios = np.array([b[0] / a[0] for _, a, b, _ in rows])
    shown = [r for r in rows if r[3] or r[1][3] != r[2][3]]
    same = len(rows) - len(shown)
    order = sorted(rows, key=lambda r: r[2][0] / r[1][0])
    named = {r[0] for r in shown}
    for r in order[:5] + order[-5:]:
        if r[0] not in named:
            shown.append(r)
            named.add(r[0])
    lines = [
        "## cps+: one parameter at two values (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/cps_plus_ab.py {args.param} {args.a} {args.b}`. "
        f"loopsieve {ls.__version__}, {platform.machine()}, Python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d')}, 2 threads (shared machine). cps+ at its defaults with "
        f"`{args.param}` = {args.a} (A) and = {args.b} (B), one after the other per graph in one "
        f"process, on {len(rows)} graphs: the robustness sweep's (csail, intel, manhattan, m3500 × "
        "random, mixed, vertigo, risam, aliasing × 10 / 30 / 50 % × seeds 1–2; sphere2500 and garage × "
        "random, mixed, aliasing × 20 %) and the five Bicocca files. ATE (the paper's) against "
        "`loopsieve.truth`. Rows: the graphs whose verdicts or chosen answer differ, then the five "
        "largest changes of time either way.",
        "",
        f"Same verdicts and chosen answer: {same} of {len(rows)}. Time B ÷ A: median "
        f"{np.median(ratios):.2f}, min {ratios.min():.2f}, max {ratios.max():.2f}; "
        f"in all {sum(r[2][0] for r in rows):.1f} s against {sum(r[1][0] for r in rows):.1f} s.",
        "",
        "| graph | time A s | time B s | B ÷ A | ATE A m | ATE B m | chosen A / B | verdicts that differ |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case, a, b, differ in shown:
        lines.append(
            f"| {case} | {a[0]:.3f} | {b[0]:.3f} | {b[0] / a[0]:.2f} | {a[1]:.4g} | {b[1]:.4g} | "
            f"{a[3]} / {b[3]} | {differ} |"
        )
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        print(f"wrote {write_section('cps-plus-ab', body)}")


if __name__ == "__main__":
    main()
