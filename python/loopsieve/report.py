"""``loopsieve report``: the CPS paper's figures and tables from a results store, and one
self-contained ``index.html`` with all of them; ``loopsieve plot``: one run's trajectory.

Figures (PNG and SVG), per dataset and injection scheme: ATE, accepted outliers and rejected inliers
against the outlier percentage, one box series per method configuration (spread over seeds). The
σ_ip study figure (runs of study ``sigma_ip``: ATE against σ_ip per dataset), the Bicocca table (runs
on ``bicocca``) and summary tables (median ATE / accepted outliers / rejected inliers per
configuration) as Markdown, CSV and LaTeX.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import os
import pathlib
import statistics
from collections import defaultdict
from typing import Any, Optional, Union

import numpy as np

from ._files import writable, write_bytes, write_text

PathLike = Union[str, pathlib.Path]

METRICS = [
    ("ate", "ATE (m)", True),
    ("accepted_outliers_frac", "accepted outliers (fraction)", False),
    ("rejected_inliers_frac", "rejected inliers (fraction)", False),
]


#: What a plot needs and how to get it (the wheel's runtime dependencies leave matplotlib out).
PLOT_EXTRA = "figures need matplotlib: pip install 'loopsieve[plot]' (or pip install matplotlib)"


def _plt():
    try:
        import matplotlib
    except ImportError:
        raise ImportError(PLOT_EXTRA) from None

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _with_fractions(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        r = dict(r)
        n_out, n_in = r.get("n_outliers") or 0, r.get("n_inliers") or 0
        r["accepted_outliers_frac"] = (r["accepted_outliers"] / n_out) if n_out else 0.0
        r["rejected_inliers_frac"] = (r["rejected_inliers"] / n_in) if n_in else 0.0
        out.append(r)
    return out


def _median(xs: list[float]) -> float:
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return statistics.median(xs) if xs else float("nan")


def summary(rows: list[dict]) -> list[dict]:
    """Median over seeds per (dataset, scheme, percent, method configuration)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["dataset"], r["scheme"], r["percent"], r["method_config"])].append(r)
    out = []
    for (d, s, p, m), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2], kv[0][3])):
        out.append(
            {
                "dataset": d,
                "scheme": s,
                "percent": p,
                "method": m,
                "runs": len(rs),
                "ate": _median([r["ate"] for r in rs]),
                "accepted_outliers": _median([r["accepted_outliers_frac"] for r in rs]),
                "rejected_inliers": _median([r["rejected_inliers_frac"] for r in rs]),
                "precision": _median([r["precision"] for r in rs]),
                "recall": _median([r["recall"] for r in rs]),
                "seconds": _median([r["seconds"] for r in rs]),
                "truth": ", ".join(sorted({_truth_kind(r) for r in rs})),
            }
        )
    return out


def _truth_kind(row: dict) -> str:
    """What a row's ATE was measured against: ``gps``, ``optimum``, … (the kind before the colon of
    its ``truth_source``; rows of older stores hold only a description)."""
    t = row.get("truth_source") or "?"
    kind, sep, _ = t.partition(":")
    if sep and " " not in kind:
        return kind
    return "strict" if "strict" in t else ("gps" if "GPS" in t else "optimum")


SUMMARY_COLUMNS = [
    "dataset",
    "scheme",
    "percent",
    "method",
    "runs",
    "ate",
    "accepted_outliers",
    "rejected_inliers",
    "precision",
    "recall",
    "seconds",
    "truth",
]


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)


def markdown_table(rows: list[dict], columns: list[str]) -> str:
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns)
    body = ["| " + " | ".join(_cell(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join([head, *body]) + "\n"


def latex_table(rows: list[dict], columns: list[str]) -> str:
    def esc(s: str) -> str:
        return s.replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")

    lines = [r"\begin{tabular}{" + "l" * len(columns) + "}", r"\hline"]
    lines.append(" & ".join(esc(c) for c in columns) + r" \\ \hline")
    for r in rows:
        lines.append(" & ".join(esc(_cell(r[c])) for c in columns) + r" \\")
    lines += [r"\hline", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def _series_figure(rows: list[dict], dataset: str, scheme: str, methods: list[str]):
    plt = _plt()
    percents = sorted({r["percent"] for r in rows})
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    width = 0.8 / max(len(methods), 1)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, title, log) in zip(axes, METRICS):
        for j, m in enumerate(methods):
            data, pos = [], []
            for i, p in enumerate(percents):
                vals = [
                    r[key]
                    for r in rows
                    if r["percent"] == p and r["method_config"] == m and r[key] is not None
                ]
                if vals:
                    data.append(vals)
                    pos.append(i + (j - (len(methods) - 1) / 2) * width)
            if not data:
                continue
            c = colors[j % len(colors)]
            ax.boxplot(
                data,
                positions=pos,
                widths=width * 0.9,
                patch_artist=True,
                boxprops={"facecolor": c, "alpha": 0.6, "color": c},
                medianprops={"color": "black"},
                whiskerprops={"color": c},
                capprops={"color": c},
                flierprops={"markeredgecolor": c, "markersize": 3},
                manage_ticks=False,
            )
            ax.plot([], [], color=c, linewidth=6, alpha=0.6, label=m)
        ax.set_xticks(range(len(percents)))
        ax.set_xticklabels([f"{p:g} %" for p in percents])
        ax.set_xlabel("outliers")
        ax.set_title(title)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{dataset}, {scheme} outliers")
    fig.tight_layout()
    return fig


def _sigma_figure(rows: list[dict]):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    by_ds: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        params = (
            r["method_params"] if isinstance(r["method_params"], dict) else json.loads(r["method_params"])
        )
        if r["ate"] is not None:
            by_ds[r["dataset"]][float(params.get("sigma_pro", float("nan")))].append(r["ate"])
    for d, per in sorted(by_ds.items()):
        xs = sorted(per)
        ax.plot(xs, [_median(per[x]) for x in xs], marker="o", label=d)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("σ_ip (switch prior standard deviation of pro-odometry clusters)")
    ax.set_ylabel("median ATE (m)")
    ax.set_title("CPS: the σ_ip study")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def _savefig(fig, path: pathlib.Path, dpi: int) -> None:
    """A figure rendered in memory and written atomically (its format from the suffix)."""
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png")
    write_bytes(path, buf.getvalue(), True)


def _save(fig, out: pathlib.Path, stem: str) -> dict[str, pathlib.Path]:
    paths = {}
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        _savefig(fig, p, dpi=110)
        paths[ext] = p
    _plt().close(fig)
    return paths


def report(db: PathLike, out_dir: PathLike, *, overwrite: bool = False) -> pathlib.Path:
    """Writes the figures, tables and ``index.html`` into ``out_dir``; returns the index path.

    The store is opened read-only. Everything is made in a hidden folder beside ``out_dir`` and moved
    into place only when all of it was made: a failure leaves no folder and no file behind, and an
    existing ``out_dir`` (``overwrite=True``) gets whole files, each replaced atomically."""
    import shutil
    import tempfile

    from .bench.store import read_rows

    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} is a file; give -o a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(
            f"{out} exists and is not empty; pass overwrite=True (CLI: --force) to replace it"
        )
    _plt()  # matplotlib is there, before anything is read or made
    all_rows = _with_fractions(read_rows(db, status="ok"))  # read (and checked) before anything is made
    failed = read_rows(db, status="error")
    if not all_rows:
        raise ValueError(f"{db} holds no successful runs")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.loopsieve-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    try:
        stage.chmod(0o777 & ~umask)  # the folder a user would have made (mkdtemp makes it private)
        _write_report(db, stage, all_rows, failed)
        if out.is_dir():
            for f in sorted(stage.iterdir()):
                os.replace(f, out / f.name)
            stage.rmdir()
        else:
            os.replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return out / "index.html"


def _write_report(db: PathLike, out: pathlib.Path, all_rows: list[dict], failed: list[dict]) -> None:
    """Every file of :func:`report`, into the (new, empty) folder ``out``."""
    index = out / "index.html"
    main = [r for r in all_rows if not r["study"] and r["scheme"] != "none"]
    sections: list[tuple[str, str]] = []
    figures = []
    for d in sorted({r["dataset"] for r in main}):
        for s in sorted({r["scheme"] for r in main if r["dataset"] == d}):
            rs = [r for r in main if r["dataset"] == d and r["scheme"] == s]
            methods = sorted({r["method_config"] for r in rs}, key=_method_order)
            fig = _series_figure(rs, d, s, methods)
            paths = _save(fig, out, f"{d}_{s}")
            figures.append((f"{d}, {s} outliers", paths))
    study = [r for r in all_rows if r["study"] == "sigma_ip" and r["method"] == "cps"]
    if study:
        figures.append(("CPS: the σ_ip study", _save(_sigma_figure(study), out, "sigma_ip")))
    summ = summary(main)
    write_text(out / "summary.md", markdown_table(summ, SUMMARY_COLUMNS), True)
    write_text(out / "summary.tex", latex_table(summ, SUMMARY_COLUMNS), True)
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS)
    w.writeheader()
    w.writerows(summ)
    write_text(out / "summary.csv", buf.getvalue(), True)
    sections.append(("Summary (median over seeds)", markdown_table(summ, SUMMARY_COLUMNS)))
    bicocca = [r for r in all_rows if r["dataset"].startswith("bicocca")]
    if bicocca:
        cols = ["dataset", "scheme", "percent", "method", "runs", "ate", "seconds", "truth"]
        b = summary(bicocca)
        write_text(out / "bicocca.md", markdown_table(b, cols), True)
        write_text(out / "bicocca.tex", latex_table(b, cols), True)
        sections.append(("Bicocca", markdown_table(b, cols)))
    if study:
        cols = SUMMARY_COLUMNS[:8]  # without precision, recall, seconds
        sections.append(("σ_ip study", markdown_table(summary(study), cols)))
    if failed:
        cols = ["dataset", "scheme", "percent", "seed", "method_config", "error"]
        sections.append(("Failed runs", markdown_table(failed, cols)))
    write_text(index, _html(db, figures, sections, len(all_rows), len(failed)), True)


def _method_order(m: str) -> tuple:
    order = ["cps+", "cps", "ofcc", "sc", "dcs", "gnc", "pcm", "maxmix", "l2"]
    base = m.split("(")[0]
    return (order.index(base) if base in order else len(order), m)


def _md_to_html(md: str) -> str:
    lines = [ln for ln in md.strip().splitlines() if ln.strip()]
    if len(lines) < 2:
        return f"<pre>{html.escape(md)}</pre>"
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    body = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]
    th = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    trs = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{trs}</tbody></table>"


def _html(db: PathLike, figures, sections, n_ok: int, n_failed: int) -> str:
    from . import __version__

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>loopsieve report</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}img{max-width:100%}"
        "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}"
        "h2{margin-top:2em}</style></head><body>",
        f"<h1>loopsieve report</h1><p>Store <code>{html.escape(str(db))}</code>: {n_ok} runs, "
        f"{n_failed} failed; loopsieve {html.escape(__version__)}.</p>",
    ]
    for title, paths in figures:
        data = base64.b64encode(paths["png"].read_bytes()).decode()
        alt = html.escape(title)
        parts.append(f"<h2>{alt}</h2><img alt='{alt}' src='data:image/png;base64,{data}'>")
    for title, md in sections:
        parts.append(f"<h2>{html.escape(title)}</h2>{_md_to_html(md)}")
    parts.append("</body></html>")
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------- one run
def plot_run(
    graph,
    result=None,
    labels=None,
    out: PathLike = "plot.png",
    *,
    overwrite: bool = False,
    title: Optional[str] = None,
) -> pathlib.Path:
    """The trajectory (``result``'s poses, else the graph's) with its loop closures: accepted inliers,
    rejected inliers and accepted outliers in distinct colours (rejected outliers faint). Without
    labels: accepted and rejected. PNG or SVG by the file suffix."""
    plt = _plt()
    out = pathlib.Path(out)
    writable(out, overwrite)
    poses = result.poses if result is not None else graph.poses
    xy = poses[:, :2]
    f, t = graph.edge_index
    lc = graph.is_loop_closure
    accepted = result.accepted if result is not None else np.ones(graph.num_edges, dtype=bool)
    is_out = (
        labels.is_outlier(graph.num_edges) if labels is not None else np.zeros(graph.num_edges, dtype=bool)
    )
    fig, ax = plt.subplots(figsize=(8, 8))
    groups = [
        ("rejected outliers", lc & ~accepted & is_out, "#bbbbbb", 0.3),
        (
            "accepted loop closures" if labels is None else "accepted inliers",
            lc & accepted & ~is_out,
            "#2ca02c",
            0.6,
        ),
        (
            "rejected inliers" if labels is not None else "rejected loop closures",
            lc & ~accepted & ~is_out,
            "#ff7f0e",
            0.9,
        ),
        ("accepted outliers", lc & accepted & is_out, "#d62728", 0.9),
    ]
    from matplotlib.collections import LineCollection

    for name, mask, color, alpha in groups:
        k = np.flatnonzero(mask)
        if len(k) == 0:
            continue
        segs = np.stack([xy[f[k]], xy[t[k]]], axis=1)
        ax.add_collection(
            LineCollection(segs, colors=color, linewidths=0.6, alpha=alpha, label=f"{name} ({len(k)})")
        )
    ax.plot(xy[:, 0], xy[:, 1], color="#1f77b4", linewidth=0.8, label="trajectory")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or str(getattr(graph, "source", "")))
    fig.tight_layout()
    _savefig(fig, out, dpi=130)
    plt.close(fig)
    return out


def plot_latency(report: dict, out: PathLike = "latency.png", *, overwrite: bool = False) -> pathlib.Path:
    """A replay's per-update latency (``loopsieve replay --json``: ``online.steps``) against the poses
    so far, updates that solved and dead-reckoning ones apart, with the p50 / p99 lines. PNG or SVG."""
    plt = _plt()
    out = pathlib.Path(out)
    writable(out, overwrite)
    try:
        steps = report["online"]["steps"]
        poses = np.asarray(steps["poses"], dtype=float)
        ms = np.asarray(steps["seconds"], dtype=float) * 1e3
        solved = np.asarray(steps["solved"], dtype=bool)
    except (KeyError, TypeError) as e:
        raise ValueError(f"not a replay report (loopsieve replay --json): no online.steps ({e})") from None
    fig, ax = plt.subplots(figsize=(8, 4))
    floor = 1e-3  # dead-reckoning updates take microseconds: drawn at 1 µs
    ax.plot(poses[~solved], np.maximum(ms[~solved], floor), ".", ms=2, color="#bbbbbb", label="odometry only")
    ax.plot(poses[solved], np.maximum(ms[solved], floor), ".", ms=2, color="#1f77b4", label="solved")
    for q, style in ((50, ":"), (99, "--")):
        v = float(np.percentile(ms, q))
        ax.axhline(max(v, floor), color="#d62728", linestyle=style, linewidth=0.8, label=f"p{q} {v:.2f} ms")
    ax.set_yscale("log")
    ax.set_xlabel("poses so far")
    ax.set_ylabel("update latency (ms)")
    ax.set_title(f"{report.get('method', '')} replay, update every {report['online'].get('every', 1)} poses")
    ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    _savefig(fig, out, dpi=130)
    plt.close(fig)
    return out
