"""Benchmark: cps+'s information calibration (``calibrate_below``, issue 12) — graphs whose
information states variances far above their residuals', against the same run without it and the
peers that do not calibrate.

    .venv/bin/python benchmarks/calibration.py

garage (its information ≈ 22,000× looser than its residuals: variance factor 4.5e-5 at its
optimum) with the robustness preset's 20 % random / mixed / aliasing outliers, seeds 1–2; controls
on which nothing may change (sphere2500 20 % random, manhattan 30 % random); the same graphs with
their information divided by 10 (a user's covariances 10× too loose); and the limit: csail with 30 %
random outliers and its information divided by 1000. Each method once per case, in this
process; ATE (the paper's) against ``loopsieve.truth`` of the clean file. Writes the
``calibration`` section of RESULTS.md.
"""

from __future__ import annotations

import pathlib
import platform
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

CASES = [
    ("garage", "random", 20, 1, 1.0),
    ("garage", "mixed", 20, 1, 1.0),
    ("garage", "aliasing", 20, 1, 1.0),
    ("garage", "random", 20, 2, 1.0),
    ("garage", "mixed", 20, 2, 1.0),
    ("garage", "aliasing", 20, 2, 1.0),
    ("sphere2500", "random", 20, 1, 1.0),
    ("manhattan", "random", 30, 1, 1.0),
    ("manhattan", "random", 30, 1, 0.1),
    ("manhattan", "mixed", 30, 1, 0.1),
    ("m3500", "vertigo", 30, 1, 0.1),
    ("sphere2500", "random", 20, 1, 0.1),
    ("csail", "random", 30, 1, 1e-3),
]
METHODS = [("cps+", {}), ("cps+", {"calibrate_below": 0.0}), ("cps", {}), ("dcs", {}), ("sc", {})]


def label(method: str, params: dict) -> str:
    return method if not params else f"{method} ({', '.join(f'{k}={v:g}' for k, v in params.items())})"


def main() -> None:
    import loopsieve as ls

    cols = [label(m, p) for m, p in METHODS]
    rows = []
    for name, scheme, pct, seed, info in CASES:
        g, labels = ls.inject(ls.read(name), scheme=scheme, outliers=pct, seed=seed)
        if info != 1.0:
            g = g.with_information(g.information * info)
        truth = ls.truth(name)
        out, inl = np.asarray(labels.outlier_indices), np.asarray(labels.inlier_indices)
        cells, scale = {}, None
        for (method, params), col in zip(METHODS, cols):
            t0 = time.perf_counter()
            r = ls.optimize(g, method, **params)
            seconds = time.perf_counter() - t0
            acc = np.asarray(r.accepted)
            ate = ls.evaluate(r, truth)["trajectory"]["ate"]
            cells[col] = (ate, int(acc[out].sum()), int((~acc[inl]).sum()), seconds)
            if method == "cps+" and not params:
                cal = r.to_dict()["calibration"]
                scale = (cal["scale"], len(cal["variance_factors"]), cal["variance_factors"][0])
            print(name, scheme, pct, seed, col, f"{ate:.3g} m", cells[col][1:3], f"{seconds:.1f} s")
        case = f"{name}, {pct} % {scheme}, seed {seed}" + (f", information × {info:g}" if info != 1.0 else "")
        rows.append((case, cells, scale))

    lines = [
        "## Information calibration in cps+ (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/calibration.py`. loopsieve {ls.__version__}, "
        f"{platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}, 2 threads. "
        "Every method at its defaults, once per case, in one process; `cps+ (calibrate_below=0)`: "
        "cps+ without the calibration. Cells: ATE m (the paper's, against the clean file's "
        "least-squares optimum) / false loop closures accepted / true ones rejected / seconds; bold: "
        "the lowest ATE of the row. Last column: cps+'s variance factor at its first answers, the "
        "scale it applied to the information and its runs.",
        "",
        "| case | " + " | ".join(cols) + " | cps+ factor → scale (runs) |",
        "|---|" + "---|" * len(cols) + "---|",
    ]
    for case, cells, (sc, runs, first) in rows:
        best = min(c[0] for c in cells.values())
        txt = []
        for c in cols:
            ate, fa, tr, s = cells[c]
            t = f"{ate:.3g} / {fa} / {tr} / {s:.1f}"
            txt.append(f"**{t}**" if ate == best else t)
        lines.append(f"| {case} | " + " | ".join(txt) + f" | {first:.2g} → {sc:.3g} ({runs}) |")
    print("\n".join(lines))
    write_section("calibration", "\n".join(lines))


if __name__ == "__main__":
    main()
