"""Benchmark: real outliers at every place-recognition threshold — the five bundled Bicocca graphs,
scored against the GPS track (their default truth), every method at its defaults (issue 12).

    .venv/bin/python benchmarks/bicocca_thresholds.py

Each method once per graph, in this process. `cps+ (pcm_opinion=0)` is cps+ without PCM's opinion
(the answer before it existed). Writes the ``bicocca-thresholds`` section of RESULTS.md.
"""

from __future__ import annotations

import pathlib
import platform
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

GRAPHS = ["bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75", "bicocca-strict"]
METHODS = [
    ("cps+", {}),
    ("cps+", {"pcm_opinion": 0}),
    ("cps", {}),
    ("dcs", {}),
    ("sc", {}),
    ("gnc", {}),
    ("pcm", {}),
    ("ofcc", {}),
]


def label(method: str, params: dict) -> str:
    if not params:
        return method
    return f"{method} ({', '.join(f'{k}={v}' for k, v in params.items())})"


def main() -> None:
    import loopsieve as ls

    cols = [label(m, p) for m, p in METHODS]
    rows = []
    chosen = {}
    for name in GRAPHS:
        g = ls.read(name)
        truth = ls.truth(name)
        cells = {}
        for (method, params), col in zip(METHODS, cols):
            t0 = time.perf_counter()
            r = ls.optimize(g, method, **params)
            seconds = time.perf_counter() - t0
            ate = ls.evaluate(r, truth)["trajectory"]["ate"]
            cells[col] = (ate, seconds)
            if method == "cps+" and not params:
                chosen[name] = r.to_dict()["verification"]["chosen"]
            print(name, col, f"{ate:.3f} m", f"{seconds:.2f} s", flush=True)
        rows.append((name, g.num_loop_closures, cells))

    lines = [
        "## Bicocca at every place-recognition threshold: real outliers, GPS truth (issue 12)",
        "",
        f"Command: `.venv/bin/python benchmarks/bicocca_thresholds.py`. loopsieve {ls.__version__}, "
        f"{platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}. Every "
        "method at its defaults, once per graph, in one process (2 threads); ATE (the paper's) against "
        "the GPS track (`loopsieve.truth(name)`, the default truth of the Bicocca graphs). Cells: ATE m "
        "/ seconds; bold: the lowest ATE of the row. `cps+ (pcm_opinion=0)`: cps+ without PCM's "
        "opinion. Last column: the answer cps+ chose.",
        "",
        "| graph | loop closures | " + " | ".join(cols) + " | cps+ chose |",
        "|---|---|" + "---|" * len(cols) + "---|",
    ]
    near = {c: 0 for c in cols}
    for name, n_lc, cells in rows:
        best = min(a for a, _ in cells.values())
        out = []
        for c in cols:
            a, s = cells[c]
            if a <= 1.05 * best:
                near[c] += 1
            txt = f"{a:.3g} / {s:.2f}"
            out.append(f"**{txt}**" if a == best else txt)
        lines.append(f"| {name} | {n_lc} | " + " | ".join(out) + f" | {chosen[name]} |")
    lines += [
        "",
        "Within 5 % of the row's best ATE: " + ", ".join(f"{c} {near[c]} of {len(rows)}" for c in cols) + ".",
    ]
    print("\n".join(lines))
    write_section("bicocca-thresholds", "\n".join(lines))


if __name__ == "__main__":
    main()
