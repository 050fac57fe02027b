"""``loopsieve clean`` and ``loopsieve inject``: the protocol's preprocessing and labelled outliers."""

from __future__ import annotations

import pathlib
from typing import Optional

import typer
from rich.markup import escape

from .. import _core
from ..inject import SCHEMES, clean, inject, labels_path_for, write_injected
from ._common import (
    _check_graph_output,
    _check_writable,
    _fail,
    _guard_output,
    _guard_outputs,
    _os_message,
    _read,
    app,
    console,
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
    _check_graph_output(output)
    _guard_output(output, force, (source,))
    g = _read(source, False)
    _check_writable(g, output)
    c, removed = clean(g, directed=directed)
    c.write(output, overwrite=True)
    console.print(
        f"removed {removed} duplicate edge(s) of {g.num_edges}: {c.num_edges} edges, "
        f"{c.num_loop_closures} loop closures",
        highlight=False,
    )
    console.print(f"wrote {output}", highlight=False, markup=False)


def _information_arg(text: Optional[str]):
    if text is None:
        return None
    low = text.strip().lower()
    if low in ("mean", "first", "inlier"):
        return low
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        _fail(
            f"--information must be mean, first, inlier or the matrix values (upper triangle), got {text!r}"
        )
    raise AssertionError  # pragma: no cover


@app.command("inject")
def inject_cmd(
    source: str = typer.Argument(..., help="a g2o/TORO file or a bundled dataset name"),
    output: pathlib.Path = typer.Option(..., "-o", "--output", help="the graph with outliers (g2o)"),
    scheme: str = typer.Option(
        "random", help=f"{', '.join(SCHEMES)} (docs/evaluation.md describes each)", show_default=True
    ),
    outliers: Optional[str] = typer.Option(
        None, help="share of outliers among all loop closures after injection: 30% (default), 30 or 0.3"
    ),
    count: Optional[int] = typer.Option(None, help="number of outliers (instead of --outliers)"),
    seed: Optional[int] = typer.Option(
        None, help="random seed (default: a fresh one, recorded in the labels)"
    ),
    group_size: int = typer.Option(8, help="group, vertigo: edges per group"),
    max_range: int = typer.Option(8, help="mixed: max_range of Algorithm 1"),
    local_window: int = typer.Option(
        20, help="local: second endpoint at most this many poses after the first"
    ),
    sigma_xy: Optional[float] = typer.Option(
        None,
        help="std of each measured translation component (m); default 3, vertigo/aliasing 0.3, risam 0",
    ),
    sigma_theta_deg: Optional[float] = typer.Option(
        None, help="std of the measured rotation angle(s) (degrees); default 10, risam 0"
    ),
    information: Optional[str] = typer.Option(
        None,
        help="mean or first (of the loop closures' information), inlier (one inlier's per incident), or "
        "the upper-triangle values; default mean, vertigo/aliasing inlier (risam: own covariance)",
    ),
    random_direction: bool = typer.Option(False, help="write each incident j→i with probability 1/2"),
    shared_measurement: bool = typer.Option(False, help="mixed: one measurement per incident"),
    exact_count: bool = typer.Option(
        False, help="mixed: exactly n outliers (default: the authors' overshoot)"
    ),
    quantile: Optional[float] = typer.Option(
        None, help="risam, aliasing: every outlier's χ² at the clean solution ≥ this χ² quantile (0.99)"
    ),
    cov_sigma_xy_min: Optional[float] = typer.Option(None, help="risam: least translation std (m, 0.05)"),
    cov_sigma_xy_max: Optional[float] = typer.Option(None, help="risam: largest translation std (m, 0.5)"),
    cov_sigma_theta_deg_min: Optional[float] = typer.Option(
        None, help="risam: least rotation std (degrees, 1)"
    ),
    cov_sigma_theta_deg_max: Optional[float] = typer.Option(
        None, help="risam: largest rotation std (degrees, 10)"
    ),
    stretch_min: Optional[int] = typer.Option(None, help="aliasing: shortest stretch (poses, 5)"),
    stretch_max: Optional[int] = typer.Option(None, help="aliasing: longest stretch (poses, 30)"),
    clean_input: bool = typer.Option(True, "--clean/--no-clean", help="remove duplicate pose pairs first"),
    force: bool = typer.Option(False, "--force", help="overwrite existing outputs"),
) -> None:
    """Inject labelled outlier loop closures; writes OUT and OUT.labels.json (docs/evaluation.md)."""
    lpath = labels_path_for(output)
    _check_graph_output(output)
    _guard_outputs((output, lpath), force, (source,))
    if outliers is not None and count is not None:
        _fail("give --outliers or --count, not both")
    g = _read(source, False)
    _check_writable(g, output)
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
            quantile=quantile,
            cov_sigma_xy_min=cov_sigma_xy_min,
            cov_sigma_xy_max=cov_sigma_xy_max,
            cov_sigma_theta_deg_min=cov_sigma_theta_deg_min,
            cov_sigma_theta_deg_max=cov_sigma_theta_deg_max,
            stretch_min=stretch_min,
            stretch_max=stretch_max,
            clean_input=clean_input,
        )
        write_injected(bad, labels, output, overwrite=True)
    except (_core.LoopsieveError, FileExistsError) as e:
        _fail(str(e))
    except OSError as e:
        _fail(_os_message(e))
    share = 100.0 * labels.n_out / (labels.n_in + labels.n_out) if labels.n_in + labels.n_out else 0.0
    console.print(
        f"{escape(labels.scheme)} outliers into {escape(str(g.source))} (seed {labels.seed}): "
        f"{labels.n_removed_duplicates} duplicate edge(s) removed, {labels.n_in} loop closures + "
        f"{labels.n_out} outliers ({share:.1f}% of {labels.n_in + labels.n_out})",
        highlight=False,
    )
    console.print(f"wrote {output} and {lpath}", highlight=False, markup=False)
