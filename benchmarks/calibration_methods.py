"""Benchmark: the information calibration of the back-end methods (``calibrate_below``, issue 12)
against the same runs without it.

    .venv/bin/python benchmarks/calibration_methods.py [--quick]

garage (its information ≈ 22,000× looser than its residuals) with 20 % random / mixed / aliasing
outliers, seed 1; manhattan with 30 % random outliers and its information divided by 10 (a user's
covariances 10× too loose); controls on which nothing may change (manhattan 30 % random and
sphere2500 20 % random at their own information). Each method at its defaults and with
``calibrate_below=0``, once per case, in this process; ATE (the paper's) against ``loopsieve.truth``
of the clean file. gnc and pcm+gnc (minutes per garage run) only on garage with random outliers;
``--quick`` leaves them out. Writes the ``calibration-methods`` section of RESULTS.md.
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

FAST = ["dcs", "sc", "geman-mcclure", "welsch", "pcm"]
CASES = [
    ("garage", "random", 20, 1.0, [*FAST, "gnc", "pcm+gnc"]),
    ("garage", "mixed", 20, 1.0, FAST),
    ("garage", "aliasing", 20, 1.0, FAST),
    ("manhattan", "random", 30, 0.1, FAST),
    ("manhattan", "random", 30, 1.0, FAST),
    ("sphere2500", "random", 20, 1.0, ["dcs", "sc", "welsch"]),
]


def main() -> None:
    import loopsieve as ls

    quick = "--quick" in sys.argv
    rows = []
    for name, scheme, pct, info, methods in CASES:
        g, labels = ls.inject(ls.read(name), scheme=scheme, outliers=pct, seed=1)
        if info != 1.0:
            g = g.with_information(g.information * info)
        truth = ls.truth(name)
        out, inl = np.asarray(labels.outlier_indices), np.asarray(labels.inlier_indices)
        case = f"{name}, {pct} % {scheme}" + (f", information × {info:g}" if info != 1.0 else "")
        for method in methods:
            if quick and method in ("gnc", "pcm+gnc"):
                continue
            cells = []
            for params in ({"calibrate_below": 0.0}, {}):
                t0 = time.perf_counter()
                r = ls.optimize(g, method, **params)
                seconds = time.perf_counter() - t0
                acc = np.asarray(r.accepted)
                ate = ls.evaluate(r, truth)["trajectory"]["ate"]
                cal = r.to_dict().get("calibration")
                cells.append((ate, int(acc[out].sum()), int((~acc[inl]).sum()), seconds, cal))
            (a0, f0, t0_, s0, _), (a1, f1, t1, s1, cal) = cells
            scale = cal["scale"] if cal else 1.0
            runs = len(cal["variance_factors"]) - 1 if cal else 0
            first = cal["variance_factors"][0] if cal else float("nan")
            print(
                case, method, f"{a0:.3g} → {a1:.3g} m", (f0, t0_), (f1, t1), f"scale {scale:.3g}", flush=True
            )
            rows.append((case, method, a0, f0, t0_, s0, a1, f1, t1, s1, first, scale, runs))

    lines = [
        "## Information calibration for every method (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/calibration_methods.py{' --quick' if quick else ''}`. "
        f"loopsieve {ls.__version__}, "
        f"{platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}, "
        "2 threads. Outliers injected with seed 1; each method at its defaults (calibration on) and with "
        "`calibrate_below=0`, once per case, in one process. ATE (the paper's) against the clean file's "
        "least-squares optimum; false accepted / true rejected against the injection's labels; the "
        "variance factor at the first answer, the scale applied and the re-runs (docs/methods.md, "
        "'Information calibration').",
        "",
        "| case | method | off: ATE m / false / true rejected / s | on: ATE m / false / true rejected / s "
        "| factor → scale (re-runs) |",
        "|---|---|---|---|---|",
    ]
    for case, method, a0, f0, t0_, s0, a1, f1, t1, s1, first, scale, runs in rows:
        lines.append(
            f"| {case} | {method} | {a0:.3g} / {f0} / {t0_} / {s0:.1f} | {a1:.3g} / {f1} / {t1} / {s1:.1f} "
            f"| {first:.2g} → {scale:.3g} ({runs}) |"
        )
    better = sum(r[6] < r[2] / 1.05 - 1e-3 for r in rows)
    worse = sum(r[6] > r[2] * 1.05 + 1e-3 for r in rows)
    lines += ["", f"{len(rows)} runs: ATE lower with the calibration in {better}, higher in {worse}."]
    if quick:
        lines += [
            "",
            "`--quick` leaves out gnc and pcm+gnc (minutes per garage run). In the full run (2026-12-17, "
            "garage 20 % random) neither calibrated: their answers kept 690 / 573 false loop closures, "
            "whose bend raised the variance factor to 0.39 / 0.35 (pcm here: 0.81–8.8) — a contaminated "
            "answer does not show the information's looseness (cps+ takes the lowest factor over several "
            "answers). tukey, measured in that run before it lost the calibration: garage 20 % random / "
            "mixed 2.76 / 3.35 → 0.88 m, aliasing 1.2e-5 → 0.88 m (686 true loop closures rejected).",
        ]
    print("\n".join(lines))
    write_section("calibration-methods", "\n".join(lines))


if __name__ == "__main__":
    main()
