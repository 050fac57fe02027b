"""Benchmark: our numeric supernodal Cholesky against faer's on the same matrix (issue 13, item 4).

    .venv/bin/python benchmarks/factorization.py        # builds the Rust example, writes RESULTS.md

For every graph, `cargo run --release --example factorization -- FILE 30` assembles H = JᵀΩJ at the
least-squares optimum and factorises it 30 times with each kernel, alternating, in one process
(crates/loopsieve/examples/factorization.rs). Graphs with outliers (our injector, seed 1) are
written to a temporary file first: their fill is what the robust methods factorise before pruning.
"""

from __future__ import annotations

import pathlib
import platform
import re
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

import loopsieve as ls  # noqa: E402

CLEAN = [
    "csail",
    "intel-vertigo",
    "manhattan",
    "m3500",
    "bicocca-strict",
    "city10000",
    "sphere2500",
    "garage",
]
WITH_OUTLIERS = [("manhattan", "mixed", 30), ("garage", "random", 20), ("sphere2500", "random", 20)]
LINE = re.compile(
    r"ours (?P<ours>[\d.]+) ms, faer (?P<faer>[\d.]+) ms per factorisation, ratio (?P<ratio>[\d.]+), "
    r"(?P<flops>[\d.e+]+) operations, solutions differ by (?P<gap>[\d.e+-]+)"
)


def run(path: pathlib.Path) -> dict:
    exe = ROOT / "target" / "release" / "examples" / "factorization"
    out = subprocess.run([str(exe), str(path), "30"], capture_output=True, text=True, check=True).stdout
    m = LINE.search(out)
    if not m:
        raise RuntimeError(f"unexpected output: {out!r}")
    return {k: float(v) for k, v in m.groupdict().items()}


def main() -> None:
    subprocess.run(["cargo", "build", "--release", "-q", "--example", "factorization"], cwd=ROOT, check=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        data = ls.datasets.data_dir()
        cases = [(name, "clean", data / ls.datasets.get(name).file) for name in CLEAN]
        for name, scheme, pct in WITH_OUTLIERS:
            g, _ = ls.inject(ls.read(name), scheme=scheme, outliers=pct, seed=1)
            path = pathlib.Path(tmp) / f"{name}-{scheme}{pct}.g2o"
            g.write(path)
            cases.append((name, f"{pct} % {scheme}", path))
        for name, what, path in cases:
            r = run(path)
            print(name, what, r, flush=True)
            rows.append((name, what, r))
    lines = [
        "## Numeric factorisation: ours against faer's (issue 13, item 4)",
        "",
        f"Command: `.venv/bin/python benchmarks/factorization.py` (runs `cargo run --release --example "
        f"factorization -- FILE 30` per graph). Machine: 2 cores (shared), {platform.machine()}, "
        f"loopsieve {ls.__version__}; {time.strftime('%Y-%m-%d')}.",
        "",
        "The same matrix (H = JᵀΩJ at the least-squares optimum, the same symbolic analysis) factorised "
        "30 times by each kernel, alternating in one process; medians per factorisation. Outliers: our "
        "injector, seed 1, every edge in the structure (the fill the robust methods factorise before "
        "pruning). 'differ': the largest difference of the two factors' solutions of one right-hand side, "
        "relative to its largest entry (rounding, amplified by the condition number). By default, systems "
        "estimated at ≥ 1e9 operations use faer's kernel (`solve::linear::OURS_BELOW_FLOPS`), "
        "smaller ones ours.",
        "",
        "| graph | outliers | operations | ours ms | faer ms | ours ÷ faer | differ |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, what, r in rows:
        lines.append(
            f"| {name} | {what} | {r['flops']:.2e} | {r['ours']:.2f} | {r['faer']:.2f} | "
            f"{r['ratio']:.2f} | {r['gap']:.0e} |"
        )
    print(f"wrote {write_section('factorization', chr(10).join(lines) + chr(10))}")


if __name__ == "__main__":
    main()
