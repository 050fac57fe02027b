"""The ``loopsieve`` command line. Each command is a thin call into the Python API."""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from . import _core, datasets
from .graph import format_for, read
from .optimize import methods, optimize, parse_param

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
    solver: Optional[str] = typer.Option(None, help="lm (default) or gn"),
    max_iterations: Optional[int] = typer.Option(None, help="most solver iterations (default 100)"),
    json_path: Optional[pathlib.Path] = typer.Option(None, "--json", help="write a JSON report here"),
    tum: Optional[pathlib.Path] = typer.Option(
        None, help="also write the trajectory in TUM format (for evo)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite existing output files"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Optimise a pose graph from its initial guess."""
    for p in (output, json_path, tum):
        if p is not None:
            _guard_output(p, force, (source,))
    g = _read(source, skip_unknown, repair_information)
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
    if json_path is not None:
        r.write_json(json_path, overwrite=True)
    if tum is not None:
        r.graph.to_tum(tum, overwrite=True)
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
    for what, p in (("graph", output), ("report", json_path), ("trajectory", tum)):
        if p is not None:
            console.print(f"wrote {what}: {p}", highlight=False, markup=False)
    if not r.converged:
        _warn(f"did not converge: {r.termination}")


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
        t = Table(title=f"{m['name']}: {m['summary']}", caption=m["reference"], title_justify="left")
        t.add_column("parameter", no_wrap=True)
        t.add_column("unit")
        t.add_column("default", no_wrap=True)
        t.add_column("meaning")
        for p in m["params"]:
            t.add_row(p["name"], p["unit"], p["default"], p["help"])
        console.print(t)


def main() -> None:
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
