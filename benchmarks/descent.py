"""Benchmark: cps+'s descent on the truncated cost (``descent``, issue 12) against cps+ without it.

    .venv/bin/python benchmarks/descent.py

The robustness sweep's 2D configurations (csail, intel, manhattan, m3500 × random, mixed, vertigo,
risam, aliasing × 10 / 30 / 50 % × seeds 1–2), the five Bicocca files with their own loop closures,
and smallgrid3d clean and × the five generators × 30 % × seeds 1–2. Per configuration cps+ at its
defaults (descent off) and with ``descent=4``, one after the other in this process; ATE (the paper's)
against ``loopsieve.truth``. The table lists the configurations where the two differ; the summary
line the descent's own seconds (its ``stage_timings_s``) per graph. Writes the ``descent`` section
of RESULTS.md.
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

SCHEMES = ["random", "mixed", "vertigo", "risam", "aliasing"]
GRAPHS_2D = ["csail", "intel", "manhattan", "m3500"]
BICOCCA = ["bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75", "bicocca-strict"]
CASES = [(ds, sc, p, s) for ds in GRAPHS_2D for sc in SCHEMES for p in (10, 30, 50) for s in (1, 2)]
CASES += [(b, None, 0, 0) for b in BICOCCA]
CASES += [("smallgrid3d", None, 0, 0)] + [("smallgrid3d", sc, 30, s) for sc in SCHEMES for s in (1, 2)]


def main() -> None:
    import loopsieve as ls

    changed, seconds = [], {}
    for name, scheme, pct, seed in CASES:
        g, labels = ls.read(name), None
        if scheme:
            g, labels = ls.inject(g, scheme=scheme, outliers=pct, seed=seed)
        truth = ls.truth(name)
        runs = []
        for params in ({}, {"descent": 4}):
            r = ls.optimize(g, "cps+", **params)
            d = r.to_dict()
            acc = np.asarray(r.accepted)
            counts = ("–", "–")
            if labels is not None:
                out, inl = np.asarray(labels.outlier_indices), np.asarray(labels.inlier_indices)
                counts = (int(acc[out].sum()), int((~acc[inl]).sum()))
            runs.append((ls.evaluate(r, truth)["trajectory"]["ate"], counts, d))
        (a0, c0, _), (a1, c1, d1) = runs
        v = d1["verification"]
        desc = v["descent"]
        after = next(a["truncated_cost"] for a in v["answers"] if a["name"] == v["chosen"])
        seconds.setdefault(name, []).append(d1["stage_timings_s"]["descent"])
        case = name if not scheme else f"{name}, {pct} % {scheme}, seed {seed}"
        print(case, f"{a0:.4g} → {a1:.4g} m", c0, c1, desc, flush=True)
        if desc["removed"]:
            changed.append((case, a0, a1, c0, c1, desc, after))

    lines = [
        "## Descent in cps+ (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/descent.py`. loopsieve {ls.__version__}, "
        f"{platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}, "
        "2 threads. cps+ at its defaults "
        "(`descent = 0`) against `descent = 4` on "
        f"{len(CASES)} configurations: csail, intel, manhattan, m3500 × random, mixed, vertigo, risam, "
        "aliasing × 10 / 30 / 50 % × seeds 1–2; the five Bicocca files (GPS truth); smallgrid3d clean and × "
        "the five generators × 30 % × seeds 1–2. ATE (the paper's) against `loopsieve.truth`; false "
        "accepted / true rejected against the injection's labels. Rows: the configurations where the "
        "descent removed a loop closure (docs/methods.md, cps+ step 5).",
        "",
        "| configuration | ATE m, off → on | false accepted / true rejected, off → on | removed | tried | solves | F before → after |",  # noqa: E501
        "|---|---|---|---|---|---|---|",
    ]
    for case, a0, a1, c0, c1, desc, after in changed:
        lines.append(
            f"| {case} | {a0:.3g} → {a1:.3g} | {c0[0]} / {c0[1]} → {c1[0]} / {c1[1]} | "
            f"{len(desc['removed'])} | {desc['tried']} | {desc['solves']} | "
            f"{desc['truncated_cost_before']:.1f} → {after:.1f} |"
        )
    spans = ", ".join(f"{n} {min(v) * 1e3:.0f}–{max(v) * 1e3:.0f} ms" for n, v in seconds.items())
    lines += ["", f"{len(changed)} of {len(CASES)} configurations changed. The descent's own time: {spans}."]
    print("\n".join(lines))
    write_section("descent", "\n".join(lines))


if __name__ == "__main__":
    main()
