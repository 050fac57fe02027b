"""``loopsieve replay``: a graph fed to an online session as a robot would, every update timed."""

from __future__ import annotations

import pathlib
import sys
from typing import Optional

import numpy as np
import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .. import _core
from .._files import together
from ..graph import format_for
from ..online import UPDATE_ITERATIONS, replay
from ..optimize import parse_param
from ._common import (
    METHOD_HELP,
    REPAIR_HELP,
    _check_graph_output,
    _check_writable,
    _evaluate_with_labels,
    _fail,
    _guard_outputs,
    _json_to_stdout,
    _os_message,
    _print_evaluation,
    _read,
    _read_labels,
    _write_json,
    app,
    console,
    err,
)


@app.command("replay")
def replay_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    method: str = typer.Option("l2", "--method", "-m", help=METHOD_HELP),
    param: list[str] = typer.Option([], "--param", "-p", help="method parameter name=value (repeatable)"),
    every: int = typer.Option(1, "--batch-every", "--every", help="update after every N poses (default 1)"),
    update_iterations: int = typer.Option(
        UPDATE_ITERATIONS,
        "--update-iterations",
        help="iteration budget per update (default 1: one Gauss–Newton step, as ISAM2; 0: to convergence)",
    ),
    output: Optional[pathlib.Path] = typer.Option(
        None, "-o", "--output", help="write the final optimised graph here (g2o; TORO for .graph)"
    ),
    json_path: Optional[str] = typer.Option(
        None,
        "--json",
        help="write the JSON report (the final result, per-update latency and flips) here ('-': standard "
        "output); `loopsieve plot --latency` draws it",
    ),
    labels_path: Optional[pathlib.Path] = typer.Option(
        None, "--labels", help="labels of an injected graph: precision / recall and ATE of the final result"
    ),
    truth_arg: Optional[str] = typer.Option(
        None, "--truth", help="with --labels: the ATE against this truth (trajectory file or dataset name)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite existing output files"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Replay a graph as a robot would build it (poses in id order, each loop closure when its newer
    pose arrives) into an online session; print the per-update latency and the verdict flips."""
    inputs = tuple(str(i) for i in (source, labels_path, truth_arg) if i is not None)
    _check_graph_output(output)
    _guard_outputs((output, json_path), force, inputs)
    _json_to_stdout(json_path)
    if every < 1:
        _fail(f"--batch-every must be at least 1, got {every}")
    if update_iterations < 0:
        _fail(f"--update-iterations must be 0 (to convergence) or more, got {update_iterations}")
    if truth_arg is not None and labels_path is None:
        _fail("--truth needs --labels (or use `loopsieve evaluate`)")
    g = _read(source, skip_unknown, repair_information)
    _check_writable(g, output)
    labels = _read_labels(labels_path, g) if labels_path is not None else None
    try:
        params = dict(parse_param(method, p) for p in param)
        show = not quiet and sys.stderr.isatty()
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=err,
            disable=not show,
            transient=True,
        ) as bar:
            task = bar.add_task(f"replay {method} on {pathlib.Path(str(g.source)).name}", total=g.num_poses)

            def progress(poses: int, total: int) -> bool:
                bar.update(task, completed=poses)
                return True

            rep = replay(
                g,
                method,
                every=every,
                progress=progress if show else None,
                update_iterations=update_iterations,
                **params,
            )
    except _core.LoopsieveError as e:
        _fail(str(e))
    r = rep.result
    evaluation = _evaluate_with_labels(r, labels, truth_arg)
    report = rep.to_dict()
    report["online"]["steps"] = {k: v.tolist() for k, v in rep.steps.items() if not k.startswith("flipped_")}
    if evaluation is not None:
        report["evaluation"] = evaluation
    try:
        with together():  # all outputs or none
            if output is not None:
                r.graph.write(output, format_for(output), overwrite=True)
            if json_path is not None:
                _write_json(json_path, report)
    except OSError as e:
        _fail(_os_message(e))
    lat = rep.latency()
    c = report["counts"]
    console.print(
        f"[bold]{escape(method)}[/] replay of {escape(str(g.source))}: {lat['updates']} updates "
        f"({lat['solves']} solved), {c['accepted_loop_closures']}/{c['loop_closures']} loop closures "
        "accepted, "
        f"χ² {r.cost:.6g}",
        highlight=False,
    )
    if lat["solves"]:
        console.print(
            f"latency per update: p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, "
            f"max {lat['max_ms']:.1f} ms; "
            f"updates that solved: p50 {lat['solved_p50_ms']:.2f} ms, p99 {lat['solved_p99_ms']:.2f} ms; "
            f"total {lat['total_s']:.2f} s (+ final {lat['final_s'] * 1e3:.1f} ms)"
            + (
                f"; {lat['unconverged']} updates stopped at the budget of {update_iterations} "
                f"iteration{'s' if update_iterations > 1 else ''} (each continued by the next)"
                if update_iterations
                else ""
            ),
            highlight=False,
        )
    flips = rep.steps["flipped_edge"]
    if len(flips):
        once = np.unique(flips)
        console.print(
            f"verdict flips: {len(flips)} ({len(once)} loop closures changed their verdict at least once)",
            highlight=False,
        )
    else:
        console.print("verdict flips: none", highlight=False)
    if evaluation is not None:
        _print_evaluation(evaluation)
    for what, p in (("graph", output), ("report", json_path)):
        if p is not None and str(p) != "-":
            console.print(f"wrote {what}: {p}", highlight=False, markup=False)
