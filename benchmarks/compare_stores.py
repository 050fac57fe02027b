"""Benchmark: two `loopsieve bench` stores of the same sweep (two builds, or two settings) compared run
by run, per dataset and method configuration: how many runs accept or reject other counts of loop
closures, the largest ATE difference, and the run time before and after.

    .venv/bin/python benchmarks/compare_stores.py BEFORE.sqlite AFTER.sqlite [--section NAME] [--note TEXT]

Runs are matched by their key (dataset, scheme, parameters, percentage, seed, method); a key in one
store only is reported. Writes the section NAME (default ``store-comparison``) of RESULTS.md.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections import defaultdict

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results_file import write_section  # noqa: E402

from loopsieve.bench import read_rows  # noqa: E402


def compare(before: str, after: str) -> tuple[list[dict], int, int]:
    a = {r["key"]: r for r in read_rows(before)}
    b = {r["key"]: r for r in read_rows(after)}
    groups: dict[tuple, dict] = defaultdict(
        lambda: {"runs": 0, "verdicts": 0, "ate_rel": 0.0, "ate_abs": 0.0, "s_before": 0.0, "s_after": 0.0}
    )
    for key in a.keys() & b.keys():
        x, y = a[key], b[key]
        g = groups[(x["dataset"], x["method_config"])]
        g["runs"] += 1
        g["verdicts"] += (x["accepted_outliers"], x["rejected_inliers"]) != (
            y["accepted_outliers"],
            y["rejected_inliers"],
        )
        d = abs(x["ate"] - y["ate"])
        g["ate_abs"] = max(g["ate_abs"], d)
        g["ate_rel"] = max(g["ate_rel"], d / max(abs(x["ate"]), 1e-12))
        g["s_before"] += x["seconds"]
        g["s_after"] += y["seconds"]
    rows = [{"dataset": k[0], "method": k[1], **v} for k, v in sorted(groups.items())]
    return rows, len(a.keys() - b.keys()), len(b.keys() - a.keys())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--section", default="store-comparison")
    ap.add_argument("--title", default="Two stores of one sweep, run by run")
    ap.add_argument("--note", default="", help="a paragraph under the command (what the two stores are)")
    args = ap.parse_args()
    rows, only_a, only_b = compare(args.before, args.after)
    lines = [
        f"## {args.title}",
        "",
        f"Command: `.venv/bin/python benchmarks/compare_stores.py {pathlib.Path(args.before).name} "
        f"{pathlib.Path(args.after).name}`. Per dataset and method configuration: runs matched by key; "
        "'other counts': runs whose accepted outliers or rejected inliers differ; the largest ATE "
        "difference (absolute m, relative); the summed run time before → after.",
        "",
    ]
    if args.note:
        lines += [args.note, ""]
    lines += [
        "| dataset | method | runs | other counts | largest ATE difference m (relative) | run time s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['method']} | {r['runs']} | {r['verdicts']} | "
            f"{r['ate_abs']:.2g} ({r['ate_rel']:.1g}) | {r['s_before']:.1f} → {r['s_after']:.1f} |"
        )
    total_a = sum(r["s_before"] for r in rows)
    total_b = sum(r["s_after"] for r in rows)
    lines += [
        "",
        f"{sum(r['runs'] for r in rows)} runs matched ({only_a} only before, {only_b} only after); other "
        f"counts in {sum(r['verdicts'] for r in rows)}; run time {total_a:.0f} → {total_b:.0f} s.",
    ]
    print("\n".join(lines))
    write_section(args.section, "\n".join(lines))


if __name__ == "__main__":
    main()
