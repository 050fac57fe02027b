"""``loopsieve info``, ``convert``, ``datasets`` and ``methods``: graphs, files and what is available."""

from __future__ import annotations

import pathlib
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from .. import datasets
from ..optimize import WHICH_METHOD, methods
from ._common import (
    JSON_HELP,
    RATE_HELP,
    REPAIR_HELP,
    TIMESTAMPS_HELP,
    _check_writable,
    _fail,
    _guard_output,
    _guard_outputs,
    _read,
    _timestamps,
    _write_json,
    app,
    console,
)


@app.command()
def info(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    as_json: Optional[str] = typer.Option(None, "--json", help=JSON_HELP),
    force: bool = typer.Option(False, "--force", help="overwrite an existing --json file"),
) -> None:
    """Describe a pose graph: dimension, poses, odometry, loop closures, cost at its initial guess."""
    _guard_outputs([as_json], force, (source,))
    g = _read(source, skip_unknown, repair_information)
    s = g.summary()
    if as_json is not None:
        _write_json(as_json, s)
        return
    t = Table(title=escape(str(g.source)), show_header=False)
    for k, v in s.items():
        if k != "source":
            t.add_row(k.replace("_", " "), f"{v:.6g}" if isinstance(v, float) else str(v))
    console.print(t)


@app.command("convert")
def convert_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: pathlib.Path = typer.Argument(
        ..., help="output: .g2o, .graph (TORO) or .tum/.txt (TUM trajectory)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite an existing output"),
    timestamps: Optional[pathlib.Path] = typer.Option(None, "--timestamps", help=TIMESTAMPS_HELP),
    rate: Optional[float] = typer.Option(None, "--rate", help=RATE_HELP),
) -> None:
    """Convert between g2o, TORO and TUM (trajectory only)."""
    if output.suffix.lower() not in (".g2o", ".graph", ".tum", ".txt"):
        _fail(
            f"{output}: cannot tell the format from {output.suffix or 'no suffix'}; name it .g2o, .graph "
            "(TORO), .tum or .txt (TUM trajectory)"
        )
    tum = output.suffix.lower() in (".tum", ".txt")
    if (timestamps is not None or rate is not None) and not tum:
        _fail(f"--timestamps and --rate are for a TUM output (.tum/.txt), not {output.name}")
    _guard_output(output, force, tuple(str(i) for i in (source, timestamps) if i is not None))
    g = _read(source, False)
    _check_writable(g, output, "output")
    times = _timestamps(g, timestamps, rate)
    if tum:
        g.to_tum(output, times, overwrite=True)
    else:
        g.write(output, overwrite=True)
    console.print(f"wrote {output}", highlight=False, markup=False)


@app.command("datasets")
def datasets_cmd(
    as_json: Optional[str] = typer.Option(None, "--json", help=JSON_HELP),
    force: bool = typer.Option(False, "--force", help="overwrite an existing --json file"),
) -> None:
    """List the bundled datasets."""
    _guard_outputs([as_json], force)
    try:
        entries = datasets.manifest()
    except (FileNotFoundError, ValueError, KeyError) as e:
        _fail(str(e).strip("'\""))
    if as_json is not None:
        _write_json(as_json, [{"name": d.name, "file": d.file, "path": str(d.path)} for d in entries])
        return
    t = Table(title=f"bundled datasets ({datasets.data_dir()})")
    for col in ("name", "dim", "poses", "edges", "loop closures", "file"):
        t.add_column(col, justify="right" if col in ("dim", "poses", "edges", "loop closures") else "left")
    for d in entries:
        t.add_row(d.name, str(d.dimension), str(d.poses), str(d.edges), str(d.loop_closures), d.file)
    console.print(t)


@app.command("methods")
def methods_cmd(
    as_json: Optional[str] = typer.Option(None, "--json", help=JSON_HELP),
    force: bool = typer.Option(False, "--force", help="overwrite an existing --json file"),
) -> None:
    """List the methods with their parameters, units, defaults and references."""
    _guard_outputs([as_json], force)
    ms = methods()
    if as_json is not None:
        _write_json(as_json, ms)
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
    t = Table(title="Which method? (measured: benchmarks/RESULTS.md)", title_justify="left")
    for col in ("your loop closures", "use", "why"):
        t.add_column(col)
    for row in WHICH_METHOD:
        t.add_row(*row)
    console.print(t)
