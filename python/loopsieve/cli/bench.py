"""``loopsieve bench``, ``loopsieve report`` and ``loopsieve plot`` (registered on :data:`cli.app`)."""

from __future__ import annotations

import pathlib
import time
from typing import Optional

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from .. import _core
from ._common import METHOD_HELP, _fail, _guard_output, _read, app, console, err


@app.command("bench")
def bench_command(
    experiment: Optional[pathlib.Path] = typer.Argument(
        None, help="a TOML experiment file (docs/experiments.md)"
    ),
    preset: Optional[str] = typer.Option(
        None, "--preset", help="a named experiment: paper, robustness, demo"
    ),
    db: pathlib.Path = typer.Option(pathlib.Path("results.sqlite"), "--db", help="the SQLite results store"),
    datasets: list[str] = typer.Option([], "--dataset", "-d", help="dataset (repeatable; instead of a file)"),
    schemes: list[str] = typer.Option(
        [], "--scheme", "-s", help="injection scheme, e.g. mixed or group(group_size=5)"
    ),
    percents: list[float] = typer.Option([], "--outliers", help="outlier percentage (repeatable)"),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="seeds: 1-10 or 1,2,3"),
    methods: list[str] = typer.Option([], "--method", "-m", help="method configuration, e.g. sc(sigma=0.1)"),
    jobs: int = typer.Option(1, "--jobs", "-j", help="local worker processes"),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="Dask scheduler address tcp://HOST:PORT"
    ),
    cache: Optional[pathlib.Path] = typer.Option(None, "--cache", help="cache of injected graphs"),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="run failed rows again"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Run a sweep (datasets × schemes × outlier percentages × seeds × methods) into a results store;
    finished runs are skipped, so an interrupted sweep resumes where it stopped."""
    from ..bench import experiment as ex
    from ..bench.runner import sweep
    from ..bench.store import StoreError, check_store_path

    try:
        check_store_path(db)
    except StoreError as e:
        _fail(str(e))

    try:
        if experiment is not None and preset is not None:
            _fail("give an experiment file or --preset, not both")
        if experiment is not None:
            exp = ex.load(experiment)
        elif preset is not None:
            exp = ex.preset(preset)
        else:
            if not datasets or not methods:
                _fail("give an experiment file, --preset, or at least --dataset and --method")
            d = {"name": "cli", "datasets": datasets, "methods": methods}
            if schemes:
                d["schemes"] = schemes
            if percents:
                d["percents"] = percents
            if seeds:
                d["seeds"] = seeds
            exp = ex.from_dict(d, where="command line")
        if seeds and (experiment is not None or preset is not None):
            exp.seeds = ex.parse_seeds(seeds)
    except _core.LoopsieveError as e:
        _fail(str(e))
    t0 = time.perf_counter()
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=err,
        disable=quiet,
        transient=False,
    )
    task = bar.add_task(f"{exp.name}", total=None, last="")

    def on_start(total: int) -> None:  # everything was checked: the display starts with the work
        bar.update(task, total=total)
        bar.start()

    def on_row(row: dict, done: int, total: int) -> None:
        status = "" if row["status"] == "ok" else " [red]failed[/]"
        what = f"{row['dataset']} {row['scheme']} {row['percent']:g}% s{row['seed']}"
        last = f"{what} {row['method_config']}{status}"
        bar.update(task, total=total, completed=done, last=last)

    try:
        counts = sweep(
            exp,
            db,
            jobs=jobs,
            scheduler=scheduler,
            cache=cache,
            retry_failed=retry_failed,
            on_row=on_row,
            on_start=on_start,
        )
    except (RuntimeError, StoreError, OSError, KeyError, ValueError, _core.LoopsieveError) as e:
        bar.stop()
        _fail(str(e).strip("'\""))
    bar.stop()
    console.print(
        f"{exp.name}: {counts['cases']} cases, {counts['skipped']} already in {db}, ran {counts['ran']} "
        f"({counts['failed']} failed) in {time.perf_counter() - t0:.1f} s",
        highlight=False,
    )
    if counts["failed"]:
        _fail(
            f"{counts['failed']} of {counts['ran']} runs failed (their errors are in {db}: "
            "`loopsieve report` lists them; --retry-failed runs them again)",
            code=1,
        )


@app.command("report")
def report_command(
    db: pathlib.Path = typer.Argument(..., help="a results store written by `loopsieve bench`"),
    out: pathlib.Path = typer.Option(pathlib.Path("report"), "-o", "--output", help="output directory"),
    force: bool = typer.Option(False, "--force", help="write into an existing, non-empty directory"),
) -> None:
    """The paper's figures and tables from a results store, and a self-contained index.html."""
    from ..bench.store import StoreError
    from ..report import report

    if db.is_dir():
        _fail(f"{db} is a folder; give the results store file written by `loopsieve bench --db`")
    if not db.exists():
        _fail(f"results store {db} not found")
    try:
        index = report(db, out, overwrite=force)
    except (OSError, ValueError, StoreError, ImportError) as e:
        _fail(str(e))
    console.print(f"report: {index.resolve()}", highlight=False, markup=False)


@app.command("plot")
def plot_command(
    graph: str = typer.Argument(..., help="the graph (file or bundled name)"),
    out: pathlib.Path = typer.Option(pathlib.Path("plot.png"), "-o", "--output", help="PNG or SVG"),
    method: Optional[str] = typer.Option(
        None, "--method", "-m", help=f"optimise with this method first; {METHOD_HELP}"
    ),
    param: list[str] = typer.Option([], "--param", "-p", help="method parameter name=value"),
    labels_path: Optional[pathlib.Path] = typer.Option(None, "--labels", help="labels: colour by truth"),
    latency: bool = typer.Option(
        False, "--latency", help="GRAPH is a replay report (loopsieve replay --json): draw latency per update"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite an existing output"),
) -> None:
    """One run's trajectory with accepted loop closures, rejected inliers and accepted outliers (or, with
    --latency, a replay's latency per update)."""
    from ..inject import Labels
    from ..optimize import optimize, parse_param
    from ..report import _plt, plot_latency, plot_run

    try:
        _plt()
    except ImportError as e:
        _fail(str(e))
    _guard_output(out, force, (graph,))
    if out.suffix.lower() not in (".png", ".svg"):
        _fail(f"{out}: the plot is written as .png or .svg")
    if latency:
        if method is not None or labels_path is not None:
            _fail("--latency draws a replay report: --method and --labels do not apply")
        from .._files import read_json

        try:
            path = plot_latency(read_json(graph, "replay report"), out, overwrite=True)
        except FileNotFoundError:
            _fail(f"replay report {graph} not found (write one with `loopsieve replay … --json FILE`)")
        except ValueError as e:
            _fail(str(e) if str(e).startswith("replay report ") else f"{graph}: {e}")
        console.print(f"wrote latency plot: {path}", highlight=False, markup=False)
        return
    g = _read(graph, False)
    labels = None
    if labels_path is not None:
        try:
            labels = Labels.read(labels_path)
            labels.check(g)
        except (FileNotFoundError, _core.LoopsieveError) as e:
            _fail(str(e))
    result = None
    if method is not None:
        try:
            result = optimize(g, method, **dict(parse_param(method, p) for p in param))
        except _core.LoopsieveError as e:
            _fail(str(e))
    path = plot_run(g, result, labels, out, overwrite=True, title=f"{graph} {method or ''}".strip())
    console.print(f"wrote plot: {path}", highlight=False, markup=False)
