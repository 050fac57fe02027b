"""The ``loopsieve`` command line. Each command is a thin call into the Python API."""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from . import _core, datasets
from .graph import format_for, read
from .inject import Labels, LabelsError, clean, inject, labels_path_for, write_injected
from .metrics import evaluate
from .optimize import methods, optimize, parse_param
from .truth import GPS_TOLERANCE, truth
from .truth import SOURCES as TRUTH_SOURCES

app = typer.Typer(
    help="Robust pose-graph optimization: optimise SLAM pose graphs and judge their loop closures.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err = Console(stderr=True)
REPAIR_HELP = (
    "replace information matrices that are not positive definite by their diagonals (with a warning) "
    "instead of failing; bundled graphs that need it (cubicle) get it automatically"
)


def _fail(message: str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code)


def _warn(message: str) -> None:
    err.print(f"[yellow]warning:[/] {escape(message)}", highlight=False)


def _guard_output(path: pathlib.Path, force: bool, inputs: tuple[str, ...] = ()) -> None:
    """Refuses to overwrite an existing file unless --force; never overwrites an input (a path or a
    bundled dataset's file)."""
    resolved = path.resolve()
    for i in inputs:
        try:
            source = datasets.resolve(i).resolve()
        except (FileNotFoundError, KeyError):
            source = pathlib.Path(i).resolve()
        if source == resolved:
            _fail(f"{path} is the input file ({i}); choose another output")
    if path.exists() and not force:
        _fail(f"{path} exists; pass --force to overwrite it")


def _read(source: str, skip_unknown: bool, repair_information: bool = False):
    try:
        g = read(source, skip_unknown=skip_unknown, repair_information=repair_information or None)
    except (FileNotFoundError, KeyError, _core.LoopsieveError) as e:
        _fail(str(e).strip("'\""))
    for w in g.warnings:
        _warn(w)
    return g


@app.command()
def info(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    as_json: bool = typer.Option(False, "--json", help="print the summary as JSON"),
) -> None:
    """Describe a pose graph: dimension, poses, odometry, loop closures, cost at its initial guess."""
    g = _read(source, skip_unknown, repair_information)
    s = g.summary()
    if as_json:
        print(json.dumps(s, indent=2))
        return
    t = Table(title=escape(str(g.source)), show_header=False)
    for k, v in s.items():
        if k != "source":
            t.add_row(k.replace("_", " "), f"{v:.6g}" if isinstance(v, float) else str(v))
    console.print(t)


@app.command("optimize")
def optimize_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: Optional[pathlib.Path] = typer.Option(
        None, "-o", "--output", help="write the optimised graph here (g2o; TORO for .graph)"
    ),
    method: str = typer.Option("l2", "--method", "-m", help="method name (see `loopsieve methods`)"),
    param: list[str] = typer.Option([], "--param", "-p", help="method parameter name=value (repeatable)"),
    solver: Optional[str] = typer.Option(
        None, help="auto (default: Gauss–Newton, then Levenberg–Marquardt if needed), lm or gn"
    ),
    max_iterations: Optional[int] = typer.Option(None, help="most solver iterations (default 100)"),
    json_path: Optional[pathlib.Path] = typer.Option(None, "--json", help="write a JSON report here"),
    tum: Optional[pathlib.Path] = typer.Option(
        None, help="also write the trajectory in TUM format (for evo)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite existing output files"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
    labels_path: Optional[pathlib.Path] = typer.Option(
        None,
        "--labels",
        help="labels of an injected graph (OUT.labels.json): print acceptance metrics, and the ATE "
        "against the truth of the labels' input graph",
    ),
    clusters_path: Optional[pathlib.Path] = typer.Option(
        None,
        "--clusters",
        help="cps: write the clusters here, one block per cluster of 'from to Δf score' lines (the CPS "
        "authors' clustering_results.txt layout)",
    ),
    truth_arg: Optional[str] = typer.Option(
        None, "--truth", help="with --labels: the ATE against this truth (trajectory file or dataset name)"
    ),
) -> None:
    """Optimise a pose graph from its initial guess."""
    for p in (output, json_path, tum, clusters_path):
        if p is not None:
            _guard_output(p, force, (source,))
    if clusters_path is not None and method != "cps":
        _fail(f"--clusters needs --method cps (method {method!r} forms no clusters)")
    if truth_arg is not None and labels_path is None:
        _fail("--truth needs --labels (or use `loopsieve evaluate`)")
    g = _read(source, skip_unknown, repair_information)
    labels = None
    if labels_path is not None:
        labels = _read_labels(labels_path)
        try:
            labels.check(g)
        except LabelsError as e:
            _fail(str(e))
    try:
        params = dict(parse_param(method, p) for p in param)
        if solver is not None:
            params["solver"] = solver
        if max_iterations is not None:
            params["max_iterations"] = max_iterations
        show = not quiet and sys.stderr.isatty()
        with Progress(
            SpinnerColumn(),
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[status]}"),
            TimeElapsedColumn(),
            console=err,
            disable=not show,
            transient=True,
        ) as bar:
            limit = int(params.get("max_iterations", 100))
            task = bar.add_task(f"{method} on {pathlib.Path(str(g.source)).name}", total=limit, status="")

            def progress(it: int, cost: float, lam: float, step: float) -> bool:
                bar.update(task, completed=it, status=f"iteration {it}  χ² {cost:.6g}")
                return True

            r = optimize(g, method, progress=progress if show else None, **params)
    except _core.LoopsieveError as e:
        _fail(str(e))
    if output is not None:
        r.graph.write(output, format_for(output), overwrite=True)
    evaluation = None
    if labels is not None:
        truth_obj = truth_arg
        if truth_arg is None:  # the truth of the labels' input graph, when it can be found
            try:
                truth_obj = labels.input_graph()
            except LabelsError as e:
                _warn(f"{e}; no trajectory metrics (pass --truth)")
                truth_obj = None
            else:
                truth_obj = truth(truth_obj)
        evaluation = _evaluate(r, truth_obj, labels, None, None, truth_from_labels=False)
    if json_path is not None:
        if evaluation is None:
            r.write_json(json_path, overwrite=True)
        else:
            report = r.to_dict()
            report["evaluation"] = evaluation
            json_path.write_text(json.dumps(report, indent=2) + "\n")
    if tum is not None:
        r.graph.to_tum(tum, overwrite=True)
    if clusters_path is not None:
        r.write_clusters(clusters_path, overwrite=True)
    d = r.to_dict()
    console.print(
        f"[bold]{escape(method)}[/] on {escape(str(g.source))}: χ² {r.initial_cost:.6g} → {r.cost:.6g} "
        f"in {r.iterations} iterations "
        f"({r.timings['total'] * 1e3:.1f} ms), {r.termination}",
        highlight=False,
    )
    c = d["counts"]
    console.print(
        f"{c['poses']} poses, {c['edges']} edges, {c['accepted_loop_closures']}/{c['loop_closures']} "
        "loop closures accepted",
        highlight=False,
    )
    if r.diagnostics is not None:
        _print_tests(r)
    if evaluation is not None:
        _print_evaluation(evaluation)
    for what, p in (
        ("graph", output),
        ("report", json_path),
        ("trajectory", tum),
        ("clusters", clusters_path),
    ):
        if p is not None:
            console.print(f"wrote {what}: {p}", highlight=False, markup=False)
    if not r.converged:
        _warn(f"did not converge: {r.termination}")


def _print_tests(r) -> None:
    """cps / ofcc: what the consistency tests decided, and the time of each stage."""
    d = r.diagnostics
    passed = int(np.count_nonzero(d["lc_passed"]))
    n = len(d["lc_passed"])
    stages = ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in d["stage_seconds"].items())
    if d["clusters"]:
        classes = {}
        for c in d["clusters"]:
            classes[c["class"]] = classes.get(c["class"], 0) + 1
        kinds = ", ".join(f"{v} {k}" for k, v in sorted(classes.items()))
        console.print(
            f"stage A: {len(d['clusters'])} clusters ({kinds}); {passed}/{n} loop closures survive "
            f"(threshold χ² {d['threshold']:.3f}); {stages}",
            highlight=False,
        )
    else:
        console.print(
            f"walk: {passed}/{n} loop closures pass (threshold χ² {d['threshold']:.3f}); {stages}",
            highlight=False,
        )


# ---------------------------------------------------------------------------------------------- evaluation
def _read_labels(path: pathlib.Path) -> Labels:
    try:
        return Labels.read(path)
    except FileNotFoundError:
        _fail(f"labels file {path} not found")
    except LabelsError as e:
        _fail(str(e))
    raise AssertionError  # pragma: no cover


def _evaluate(result, truth_arg, labels, verdicts, gps_tolerance, truth_from_labels=True) -> dict:
    try:
        return evaluate(
            result,
            truth_arg,
            labels,
            verdicts,
            gps_tolerance=gps_tolerance,
            truth_from_labels=truth_from_labels,
        )
    except (FileNotFoundError, KeyError, ValueError, _core.LoopsieveError) as e:
        _fail(str(e).strip("'\""))
    raise AssertionError  # pragma: no cover


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _print_evaluation(ev: dict) -> None:
    tr, acc = ev.get("trajectory"), ev.get("acceptance")
    if tr is not None:
        t = ev["truth"]
        console.print(
            f"trajectory vs {escape(t['kind'])} truth ({escape(t['description'])}), "
            f"{tr['poses']}/{tr['poses_total']} poses:",
            highlight=False,
        )
        console.print(
            f"  ATE (paper) {tr['ate']:.6g} m  (rmse {tr['ate_rmse']:.6g} m, rotation rmse "
            f"{tr['ate_rotation_rmse_deg']:.4g}°)",
            highlight=False,
        )
        console.print(
            f"  APE (Umeyama) rmse {tr['ape_rmse']:.6g} m, mean {tr['ape_mean']:.6g} m; "
            f"RPE rmse {tr['rpe_translation_rmse']:.6g} m, {tr['rpe_rotation_rmse_deg']:.4g}°",
            highlight=False,
        )
    if acc is not None and "n_out" in acc:
        console.print(
            f"loop closures: {acc['n_in']} inliers, {acc['n_out']} outliers; "
            f"accepted outliers {acc['accepted_outliers']:.4g} "
            f"({acc['accepted_outliers_count']}/{acc['n_out']}), "
            f"rejected inliers {acc['rejected_inliers']:.4g} ({acc['rejected_inliers_count']}/{acc['n_in']})",
            highlight=False,
        )
        console.print(
            f"  precision {acc['precision']:.4g}, recall {acc['recall']:.4g}, F1 {acc['f1']:.4g}",
            highlight=False,
        )
    elif acc is not None:
        console.print(
            f"loop closures accepted: {acc['accepted']}/{acc['loop_closures']} (no labels)", highlight=False
        )


@app.command("clean")
def clean_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: pathlib.Path = typer.Option(..., "-o", "--output", help="write the cleaned graph here"),
    directed: bool = typer.Option(
        False, help="only identical (from, to) are repeats (default: j→i repeats i→j too)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite an existing output"),
) -> None:
    """Remove edges that repeat a pose pair (keep the first), the protocol's preprocessing."""
    _guard_output(output, force, (source,))
    g = _read(source, False)
    c, removed = clean(g, directed=directed)
    c.write(output, overwrite=True)
    console.print(
        f"removed {removed} duplicate edge(s) of {g.num_edges}: {c.num_edges} edges, "
        f"{c.num_loop_closures} loop closures",
        highlight=False,
    )
    console.print(f"wrote {output}", highlight=False, markup=False)


def _information_arg(text: str):
    low = text.strip().lower()
    if low in ("mean", "first"):
        return low
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        _fail(f"--information must be mean, first or the matrix values (upper triangle), got {text!r}")
    raise AssertionError  # pragma: no cover


@app.command("inject")
def inject_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: pathlib.Path = typer.Option(..., "-o", "--output", help="the graph with outliers (g2o)"),
    scheme: str = typer.Option("random", help="random, local, group or mixed"),
    outliers: Optional[str] = typer.Option(
        None, help="share of outliers among all loop closures after injection: 30% (default), 30 or 0.3"
    ),
    count: Optional[int] = typer.Option(None, help="number of outliers (instead of --outliers)"),
    seed: Optional[int] = typer.Option(
        None, help="random seed (default: a fresh one, recorded in the labels)"
    ),
    group_size: int = typer.Option(8, help="group: edges per group"),
    max_range: int = typer.Option(8, help="mixed: max_range of Algorithm 1"),
    local_window: int = typer.Option(
        20, help="local: second endpoint at most this many poses after the first"
    ),
    sigma_xy: float = typer.Option(3.0, help="std of each measured translation component (m)"),
    sigma_theta_deg: float = typer.Option(10.0, help="std of the measured rotation angle(s) (degrees)"),
    information: str = typer.Option(
        "mean", help="mean or first (of the loop closures' information), or the upper-triangle values"
    ),
    random_direction: bool = typer.Option(False, help="write each incident j→i with probability 1/2"),
    shared_measurement: bool = typer.Option(False, help="mixed: one measurement per incident"),
    exact_count: bool = typer.Option(
        False, help="mixed: exactly n outliers (default: the authors' overshoot)"
    ),
    clean_input: bool = typer.Option(True, "--clean/--no-clean", help="remove duplicate pose pairs first"),
    force: bool = typer.Option(False, "--force", help="overwrite existing outputs"),
) -> None:
    """Inject labelled outlier loop closures; writes OUT and OUT.labels.json (docs/evaluation.md)."""
    lpath = labels_path_for(output)
    for p in (output, lpath):
        _guard_output(p, force, (source,))
    if outliers is not None and count is not None:
        _fail("give --outliers or --count, not both")
    g = _read(source, False)
    try:
        bad, labels = inject(
            g,
            scheme,
            "30%" if outliers is None else outliers,
            count=count,
            seed=seed,
            group_size=group_size,
            max_range=max_range,
            local_window=local_window,
            sigma_xy=sigma_xy,
            sigma_theta_deg=sigma_theta_deg,
            information=_information_arg(information),
            random_direction=random_direction,
            shared_measurement=shared_measurement,
            exact_count=exact_count,
            clean_input=clean_input,
        )
        write_injected(bad, labels, output, overwrite=True)
    except (_core.LoopsieveError, FileExistsError) as e:
        _fail(str(e))
    share = 100.0 * labels.n_out / (labels.n_in + labels.n_out) if labels.n_in + labels.n_out else 0.0
    console.print(
        f"{escape(labels.scheme)} outliers into {escape(str(g.source))} (seed {labels.seed}): "
        f"{labels.n_removed_duplicates} duplicate edge(s) removed, {labels.n_in} loop closures + "
        f"{labels.n_out} outliers ({share:.1f}% of {labels.n_in + labels.n_out})",
        highlight=False,
    )
    console.print(f"wrote {output} and {lpath}", highlight=False, markup=False)


@app.command("evaluate")
def evaluate_cmd(
    result: str = typer.Argument(..., help="the optimised graph (g2o/TORO) or trajectory (TUM)"),
    truth_arg: Optional[str] = typer.Option(
        None,
        "--truth",
        help="ground truth: a trajectory file (g2o/TUM, used as is) or a dataset name (its loopsieve.truth); "
        "default with --labels: the truth of the labels' input",
    ),
    truth_source: str = typer.Option(
        "default", help=f"for a dataset name: {', '.join(TRUTH_SOURCES)} (see loopsieve.truth)"
    ),
    labels_path: Optional[pathlib.Path] = typer.Option(
        None, "--labels", help="OUT.labels.json of the injection"
    ),
    verdicts: Optional[pathlib.Path] = typer.Option(
        None, "--verdicts", help="the JSON report of `loopsieve optimize --json` (per-loop-closure verdicts)"
    ),
    gps_tolerance: Optional[float] = typer.Option(
        None, help="GPS truth: matching tolerance in seconds (0.1)"
    ),
    json_path: Optional[pathlib.Path] = typer.Option(None, "--json", help="write the metrics as JSON here"),
    force: bool = typer.Option(False, "--force", help="overwrite an existing --json file"),
) -> None:
    """ATE (the paper's), APE (Umeyama), RPE, and acceptance metrics of an optimisation result."""
    if json_path is not None:
        _guard_output(json_path, force, (result,))
    if truth_arg is None and labels_path is None and verdicts is None:
        _fail("nothing to evaluate: give --truth, --labels or --verdicts")
    if not pathlib.Path(result).is_file():
        _fail(f"result file {result} not found")
    if verdicts is not None and not verdicts.is_file():
        _fail(f"verdicts file {verdicts} not found")
    labels = _read_labels(labels_path) if labels_path is not None else None
    truth_obj = truth_arg
    if truth_arg is not None and not pathlib.Path(truth_arg).is_file():
        try:
            truth_obj = truth(
                truth_arg,
                source=truth_source,
                gps_tolerance=GPS_TOLERANCE if gps_tolerance is None else gps_tolerance,
            )
        except (FileNotFoundError, KeyError, ValueError, _core.LoopsieveError) as e:
            _fail(str(e).strip("'\""))
    elif truth_source != "default":
        _fail("--truth-source applies to a dataset name given with --truth")
    ev = _evaluate(result, truth_obj, labels, verdicts, gps_tolerance)
    _print_evaluation(ev)
    if json_path is not None:
        json_path.write_text(json.dumps(ev, indent=2) + "\n")
        console.print(f"wrote {json_path}", highlight=False, markup=False)


@app.command("convert")
def convert_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: pathlib.Path = typer.Argument(
        ..., help="output: .g2o, .graph (TORO) or .tum/.txt (TUM trajectory)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite an existing output"),
) -> None:
    """Convert between g2o, TORO and TUM (trajectory only)."""
    _guard_output(output, force, (source,))
    g = _read(source, False)
    if output.suffix.lower() in (".tum", ".txt"):
        g.to_tum(output, overwrite=True)
    else:
        g.write(output, overwrite=True)
    console.print(f"wrote {output}", highlight=False, markup=False)


@app.command("datasets")
def datasets_cmd(as_json: bool = typer.Option(False, "--json", help="print the manifest as JSON")) -> None:
    """List the bundled datasets."""
    entries = datasets.manifest()
    if as_json:
        print(json.dumps([{"name": d.name, "file": d.file, "path": str(d.path)} for d in entries], indent=2))
        return
    t = Table(title=f"bundled datasets ({datasets.data_dir()})")
    for col in ("name", "dim", "poses", "edges", "loop closures", "file"):
        t.add_column(col, justify="right" if col in ("dim", "poses", "edges", "loop closures") else "left")
    for d in entries:
        t.add_row(d.name, str(d.dimension), str(d.poses), str(d.edges), str(d.loop_closures), d.file)
    console.print(t)


@app.command("methods")
def methods_cmd(as_json: bool = typer.Option(False, "--json", help="print as JSON")) -> None:
    """List the methods with their parameters, units, defaults and references."""
    ms = methods()
    if as_json:
        print(json.dumps(ms, indent=2))
        return
    for m in ms:
        caption = f"verdict: {m['verdict']}. {m['reference']}"
        t = Table(title=f"{m['name']}: {m['summary']}", caption=caption, title_justify="left")
        t.add_column("parameter", no_wrap=True)
        t.add_column("unit")
        t.add_column("default", no_wrap=True)
        t.add_column("meaning")
        for p in m["params"]:
            t.add_row(p["name"], p["unit"], p["default"], p["help"])
        console.print(t)


def main() -> None:
    app()


# bench, report and plot live in their own module and register on `app` (names above must exist)
from . import cli_bench  # noqa: E402, F401

if __name__ == "__main__":  # pragma: no cover
    main()
