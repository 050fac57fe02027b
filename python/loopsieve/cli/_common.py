"""What every command module of the ``loopsieve`` command line shares: the typer :data:`app` they
register on, the consoles, error and warning output, output guards, graph and labels reading, and the
evaluation printout (used by ``optimize --labels`` and ``evaluate``)."""

from __future__ import annotations

import os
import pathlib
import sys
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

from .. import _core, datasets
from ..graph import read
from ..inject import Labels, LabelsError
from ..metrics import evaluate
from ..truth import truth

__all__ = ["RATE_HELP", "REPAIR_HELP", "TIMESTAMPS_HELP", "app", "console", "err"]

app = typer.Typer(
    help="Robust pose-graph optimization: optimise SLAM pose graphs and judge their loop closures.\n\n"
    "Exit codes: 0 success; 1 the work failed (optimize --strict without convergence, a sweep with "
    "failed runs); 2 bad input or usage.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(soft_wrap=True)  # lines as long as they are when not at a terminal (pipes, logs)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        print(f"loopsieve {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
    threads: Optional[int] = typer.Option(
        None,
        "--threads",
        min=0,
        help="threads of the factorisations of ≥ 1e7 estimated operations and of cps+'s second "
        "opinions (0: automatic, LOOPSIEVE_THREADS or every core); "
        "the results are the same for any number",
    ),
) -> None:
    """The options of ``loopsieve`` itself (the help text is the app's)."""
    if threads is not None:
        from ..optimize import set_threads

        set_threads(threads)


err = Console(stderr=True, soft_wrap=True)  # one message, one line (no wrapping at the terminal width)


def _method_names() -> str:
    from ..optimize import methods

    return ", ".join(m["name"] for m in methods())


#: --method's help: the registered methods (a choice; `loopsieve methods` lists their parameters).
METHOD_HELP = f"the method, one of: {_method_names()} (parameters: `loopsieve methods`)"
REPAIR_HELP = (
    "replace information matrices that are not positive definite by their diagonals (with a warning) "
    "instead of failing; bundled graphs that need it (cubicle) get it automatically"
)

TIMESTAMPS_HELP = (
    "TUM output: the poses' times, one per line in ascending id order, or 'id t' lines (every vertex "
    "once); default: t = vertex id"
)
RATE_HELP = "TUM output: t = k / HZ for the k-th pose in ascending id order"


def _fail(message: str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code)


def _os_message(e: OSError) -> str:
    """One line for an OSError: the file and the cause (the engine's messages already name the file)."""
    msg = e.strerror or str(e)
    if e.filename and str(e.filename) not in msg:
        msg = f"{e.filename}: {msg}"
    return msg


def _warn(message: str) -> None:
    err.print(f"[yellow]warning:[/] {escape(message)}", highlight=False)


#: ``--json`` means the same in every command: a file to write the JSON to, or ``-`` for stdout.
JSON_HELP = "write the JSON here ('-': standard output; the human summary then goes to stderr)"


def _json_to_stdout(target) -> bool:
    """Whether ``--json`` asks for stdout; if so the human output moves to stderr (stdout stays JSON)."""
    if target is not None and str(target) == "-":
        console.file = sys.stderr
        return True
    return False


def _write_json(target, data, force: bool = True) -> None:
    """``data`` as indented JSON to ``target`` (a path, or ``-``: stdout); the library's writer."""
    from .._files import json_text, write_json

    if str(target) == "-":
        sys.stdout.write(json_text(data))
        sys.stdout.flush()
    else:
        write_json(target, data, force)


def _identity(path: pathlib.Path):
    """``(device, inode)`` of an existing file (hard links and symlinks share it), else None."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def _input_path(i: str) -> pathlib.Path:
    try:
        return datasets.resolve(i)
    except (FileNotFoundError, KeyError):
        return pathlib.Path(i)


def _guard_outputs(paths, force: bool, inputs: tuple[str, ...] = ()) -> None:
    """Checks every output of a command together, before any work: none is an input (by path, or by
    device and inode through hard and symbolic links), no two are the same file, each one's folder
    exists and is writable, and an existing file (or a dangling link) is only replaced with --force."""
    paths = [pathlib.Path(p) for p in paths if p is not None and str(p) != "-"]  # "-": stdout
    sources = [(i, _input_path(i)) for i in inputs]
    seen: dict = {}
    for path in paths:
        resolved, ident = path.resolve(), _identity(path)
        for i, source in sources:
            if source.resolve() == resolved or (ident is not None and ident == _identity(source)):
                _fail(f"{path} is the input file ({i}); choose another output")
        for key in (resolved, ident):
            if key is not None and key in seen:
                _fail(f"{path} and {seen[key]} are the same file; give each output its own path")
        seen[resolved] = path
        if ident is not None:
            seen[ident] = path
        folder, shown = resolved.parent, path.parent
        if not folder.is_dir():
            _fail(f"cannot write {path}: the folder {shown} does not exist; create it first")
        if not os.access(folder, os.W_OK):
            _fail(f"cannot write {path}: the folder {shown} is not writable; choose another output")
        if path.is_dir():
            _fail(f"{path} is a folder; give a file name")
        if (path.exists() or path.is_symlink()) and not force:
            _fail(f"{path} exists; pass --force to overwrite it")


GRAPH_SUFFIXES = (".g2o", ".graph")


def _check_writable(graph, path, option: str = "-o") -> None:
    """Refuses, before any work, a TORO output (``.graph``) for a graph with priors (TORO has none)."""
    if path is not None and pathlib.Path(path).suffix.lower() == ".graph" and graph.num_priors:
        _fail(
            f"{option} {path}: the graph has {graph.num_priors} priors and TORO has no prior edge; "
            "write it as .g2o"
        )


def _check_graph_output(path, option: str = "-o") -> None:
    """A graph output's name says its format: .g2o (or any name without a trajectory, report or image
    suffix) is g2o, .graph is TORO; a trajectory, JSON or image suffix is refused (a g2o file under
    such a name would be misread later)."""
    if path is None:
        return
    suffix = pathlib.Path(path).suffix.lower()
    if suffix in (".tum", ".txt", ".csv"):
        _fail(f"{option} {path}: a graph is written as .g2o or .graph; for the trajectory use --tum")
    if suffix in (".json", ".png", ".svg", ".pdf", ".html", ".sqlite", ".toml"):
        _fail(f"{option} {path}: a graph is written as .g2o or .graph, not {suffix}")


def _guard_output(path: pathlib.Path, force: bool, inputs: tuple[str, ...] = ()) -> None:
    """:func:`_guard_outputs` for a command with one output."""
    _guard_outputs([path], force, inputs)


def _read(source: str, skip_unknown: bool, repair_information: bool = False):
    try:
        g = read(source, skip_unknown=skip_unknown, repair_information=repair_information or None)
    except (FileNotFoundError, KeyError, _core.LoopsieveError) as e:
        _fail(str(e).strip("'\""))
    for w in g.warnings:
        _warn(w)
    return g


def _timestamps(graph, timestamps, rate):
    """The TUM times of ``graph``'s poses from --timestamps / --rate (None: the ids), or a one-line error."""
    from ..timestamps import timestamps_for

    try:
        return timestamps_for(graph, timestamps, rate)
    except FileNotFoundError:
        _fail(f"timestamps file {timestamps} not found")
    except _core.LoopsieveError as e:
        _fail(str(e))
    raise AssertionError  # pragma: no cover


def _read_labels(path: pathlib.Path, graph=None) -> Labels:
    """The labels in ``path`` (checked against ``graph`` when given); a one-line error otherwise."""
    try:
        labels = Labels.read(path)
        if graph is not None:
            labels.check(graph)
        return labels
    except FileNotFoundError:
        _fail(f"labels file {path} not found")
    except LabelsError as e:
        _fail(str(e))
    raise AssertionError  # pragma: no cover


def _evaluate(
    result, truth_arg, labels, verdicts, gps_tolerance, truth_from_labels=True, t_max_diff: float = 0.01
) -> dict:
    import warnings

    try:
        with warnings.catch_warnings():  # the association's warning is printed as one line below
            warnings.simplefilter("ignore")
            ev = evaluate(
                result,
                truth_arg,
                labels,
                verdicts,
                gps_tolerance=gps_tolerance,
                truth_from_labels=truth_from_labels,
                t_max_diff=t_max_diff,
            )
    except (FileNotFoundError, KeyError, ValueError, _core.LoopsieveError) as e:
        _fail(str(e).strip("'\""))
    if ev.get("association") and ev["association"].get("warning"):
        _warn(ev["association"]["warning"])
    return ev


def _evaluate_with_labels(r, labels, truth_arg):
    """``--labels`` (and ``--truth``) of optimize / replay: the evaluation of ``r``, the ATE against
    ``truth_arg`` or else the truth of the labels' input graph (a warning when it cannot be found);
    None without labels."""
    if labels is None:
        return None
    truth_obj = truth_arg
    if truth_arg is None:  # the truth of the labels' input graph, when it can be found
        try:
            truth_obj = truth(labels.input_graph())
        except LabelsError as e:
            _warn(f"{e}; no trajectory metrics (pass --truth)")
            truth_obj = None
    return _evaluate(r, truth_obj, labels, None, None, truth_from_labels=False)


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _print_evaluation(ev: dict) -> None:
    tr, acc = ev.get("trajectory"), ev.get("acceptance")
    if tr is not None:
        t = ev["truth"]
        a = ev.get("association") or {}
        how = {
            "timestamp": f"matched by timestamp, |Δt| ≤ {a.get('t_max_diff')} s",
            "id": "matched by vertex id",
            "index": "matched by row",
        }.get(a.get("method"), "matched")
        console.print(
            f"trajectory vs {escape(t['kind'])} truth ({escape(t['description'])}), "
            f"{tr['poses']}/{tr['poses_total']} poses {how}:",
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
