"""``loopsieve optimize``: one optimisation, with its report, trajectory, clusters and evaluation."""

from __future__ import annotations

import pathlib
import sys
from typing import Optional

import numpy as np
import typer
from rich.markup import escape
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from .. import _core
from .._files import together
from ..graph import format_for
from ..optimize import optimize, parse_param
from ._common import (
    METHOD_HELP,
    RATE_HELP,
    REPAIR_HELP,
    TIMESTAMPS_HELP,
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
    _timestamps,
    _warn,
    _write_json,
    app,
    console,
    err,
)


@app.command("optimize")
def optimize_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: Optional[pathlib.Path] = typer.Option(
        None, "-o", "--output", help="write the optimised graph here (g2o; TORO for .graph)"
    ),
    method: str = typer.Option("l2", "--method", "-m", help=METHOD_HELP),
    param: list[str] = typer.Option([], "--param", "-p", help="method parameter name=value (repeatable)"),
    solver: Optional[str] = typer.Option(
        None, help="auto (default: Gauss–Newton, then Levenberg–Marquardt if needed), lm or gn"
    ),
    max_iterations: Optional[int] = typer.Option(None, help="most solver iterations (default 100)"),
    json_path: Optional[str] = typer.Option(
        None,
        "--json",
        help="write the JSON report here ('-': standard output; the summary then goes to stderr)",
    ),
    tum: Optional[pathlib.Path] = typer.Option(
        None, help="also write the trajectory in TUM format (for evo)"
    ),
    timestamps: Optional[pathlib.Path] = typer.Option(None, "--timestamps", help=TIMESTAMPS_HELP),
    rate: Optional[float] = typer.Option(None, "--rate", help=RATE_HELP),
    force: bool = typer.Option(False, "--force", help="overwrite existing output files"),
    skip_unknown: bool = typer.Option(False, help="skip lines with unknown tags (with a warning)"),
    repair_information: bool = typer.Option(False, help=REPAIR_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
    strict: bool = typer.Option(
        False, "--strict", help="exit with code 1 if the solver did not converge (outputs are still written)"
    ),
    labels_path: Optional[pathlib.Path] = typer.Option(
        None,
        "--labels",
        help="labels of an injected graph (OUT.labels.json): print acceptance metrics, and the ATE "
        "against the truth of the labels' input graph",
    ),
    clusters_path: Optional[pathlib.Path] = typer.Option(
        None,
        "--clusters",
        help="cps, cps+: write the clusters here, one block per cluster of 'from to Δf score' lines (the CPS "
        "authors' clustering_results.txt layout)",
    ),
    truth_arg: Optional[str] = typer.Option(
        None, "--truth", help="with --labels: the ATE against this truth (trajectory file or dataset name)"
    ),
) -> None:
    """Optimise a pose graph from its initial guess."""
    inputs = tuple(str(i) for i in (source, labels_path, truth_arg, timestamps) if i is not None)
    _check_graph_output(output)
    _guard_outputs((output, json_path, tum, clusters_path), force, inputs)
    _json_to_stdout(json_path)
    if clusters_path is not None and method not in ("cps", "cps+"):
        _fail(f"--clusters needs --method cps or cps+ (method {method!r} forms no clusters)")
    if truth_arg is not None and labels_path is None:
        _fail("--truth needs --labels (or use `loopsieve evaluate`)")
    if (timestamps is not None or rate is not None) and tum is None:
        _fail("--timestamps and --rate set the times of the TUM trajectory: give --tum FILE too")
    g = _read(source, skip_unknown, repair_information)
    _check_writable(g, output)
    times = _timestamps(g, timestamps, rate)
    labels = _read_labels(labels_path, g) if labels_path is not None else None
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
    evaluation = _evaluate_with_labels(r, labels, truth_arg)
    try:
        with together():  # all outputs or none (a failure in any one leaves every file as it was)
            if output is not None:
                r.graph.write(output, format_for(output), overwrite=True)
            if json_path is not None:
                report = r.to_dict()
                if evaluation is not None:
                    report["evaluation"] = evaluation
                _write_json(json_path, report)
            if tum is not None:
                r.graph.to_tum(tum, times, overwrite=True)
            if clusters_path is not None:
                r.write_clusters(clusters_path, overwrite=True)
    except OSError as e:
        _fail(_os_message(e))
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
    cal = d.get("calibration")
    if cal and cal["scale"] != 1.0:
        factors = ", ".join(f"{f:.3g}" for f in cal["variance_factors"])
        console.print(
            f"information calibrated: variance factors {factors}; information × {cal['scale']:.4g} "
            "(calibrate_below=0: off)",
            highlight=False,
        )
    if evaluation is not None:
        _print_evaluation(evaluation)
    for what, p in (
        ("graph", output),
        ("report", json_path),
        ("trajectory", tum),
        ("clusters", clusters_path),
    ):
        if p is not None and str(p) != "-":
            console.print(f"wrote {what}: {p}", highlight=False, markup=False)
    if not r.converged:
        if strict:
            _fail(f"did not converge: {r.termination} (--strict)", code=1)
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
    v = d.get("verification")
    if v:
        answers = "; ".join(
            f"{a['name']}: truncated cost {a['truncated_cost']:.6g}, {a['accepted']} accepted "
            f"(+{a['admitted']} / −{a['demoted']} in {a['solves']} solves"
            + (f", {a['differs']} verdicts from {v['answers'][0]['name']}'s" if i else "")
            + ")"
            for i, a in enumerate(v["answers"])
        )
        console.print(
            f"verification (gate χ² {v['threshold']:.3f}): {answers}; chosen: {v['chosen']}", highlight=False
        )
        ds = v.get("descent")
        if ds and ds["removed"]:
            console.print(
                f"descent: {len(ds['removed'])} loop closure(s) left out of {ds['tried']} tried, truncated "
                f"cost {ds['truncated_cost_before']:.6g} → chosen's above ({ds['solves']} solves)",
                highlight=False,
            )
