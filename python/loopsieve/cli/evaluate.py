"""``loopsieve evaluate``: ATE, APE, RPE and acceptance metrics of a result."""

from __future__ import annotations

import pathlib
from typing import Optional

import typer

from .. import _core
from ..truth import GPS_TOLERANCE, truth
from ..truth import SOURCES as TRUTH_SOURCES
from ._common import (
    JSON_HELP,
    _evaluate,
    _fail,
    _guard_output,
    _json_to_stdout,
    _print_evaluation,
    _read_labels,
    _write_json,
    app,
    console,
)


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
    t_max_diff: float = typer.Option(
        0.01,
        "--t-max-diff",
        help="TUM estimate and TUM truth: the largest time difference (seconds) of an associated pose pair "
        "(evo's --t_max_diff)",
    ),
    json_path: Optional[str] = typer.Option(None, "--json", help=JSON_HELP),
    force: bool = typer.Option(False, "--force", help="overwrite an existing --json file"),
) -> None:
    """ATE (the paper's), APE (Umeyama), RPE, and acceptance metrics of an optimisation result."""
    if json_path is not None:
        inputs = (result, truth_arg, labels_path, verdicts)
        _guard_output(json_path, force, tuple(str(i) for i in inputs if i is not None))
        _json_to_stdout(json_path)
    if not (t_max_diff >= 0 and t_max_diff < float("inf")):
        _fail(f"--t-max-diff {t_max_diff}: expected a non-negative number of seconds")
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
    ev = _evaluate(result, truth_obj, labels, verdicts, gps_tolerance, t_max_diff=t_max_diff)
    _print_evaluation(ev)
    if json_path is not None:
        _write_json(json_path, ev)
        if json_path != "-":
            console.print(f"wrote {json_path}", highlight=False, markup=False)
