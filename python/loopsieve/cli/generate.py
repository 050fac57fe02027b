"""``loopsieve generate``: a synthetic graph of any size and its ground truth."""

from __future__ import annotations

import pathlib
from typing import Optional

import typer

from .. import _core
from .._files import together
from ..synthetic import WORLDS, generate
from ._common import _check_graph_output, _fail, _guard_outputs, _os_message, app, console


@app.command("generate")
def generate_cmd(
    world: str = typer.Argument(..., help=f"the world: {' or '.join(WORLDS)} (see docs/generate.md)"),
    output: pathlib.Path = typer.Option(..., "-o", "--output", help="the graph (g2o)"),
    poses: int = typer.Option(10_000, "--poses", help="number of poses"),
    dim: int = typer.Option(2, "--dim", help="2 (SE(2)) or 3 (SE(3))"),
    seed: int = typer.Option(0, "--seed", help="random seed (same seed, same graph)"),
    truth_path: Optional[pathlib.Path] = typer.Option(
        None, "--truth", help="the true poses as a TUM trajectory (default: OUT.truth.tum)"
    ),
    step: float = typer.Option(1.0, help="distance between consecutive poses (m)"),
    sigma_xy: float = typer.Option(0.02, help="σ of each measured translation component (m)"),
    sigma_theta_deg: float = typer.Option(0.1, help="σ of each measured rotation component (degrees)"),
    loop_probability: float = typer.Option(
        0.5, help="probability that a pose back at a visited point closes a loop to it"
    ),
    min_separation: int = typer.Option(20, help="a loop closure joins poses at least this many apart"),
    force: bool = typer.Option(False, "--force", help="overwrite existing outputs"),
) -> None:
    """Make a synthetic Manhattan-world graph (10k, 30k, 100k poses …) and its ground truth."""
    truth_path = truth_path or output.with_name(output.stem + ".truth.tum")
    _check_graph_output(output)
    _guard_outputs((output, truth_path), force)
    try:
        g, truth = generate(
            world,
            poses=poses,
            dim=dim,
            seed=seed,
            step=step,
            sigma_xy=sigma_xy,
            sigma_theta_deg=sigma_theta_deg,
            loop_probability=loop_probability,
            min_separation=min_separation,
        )
        with together():
            g.write(output, overwrite=True)
            truth.to_tum(truth_path, overwrite=True)
    except _core.LoopsieveError as e:
        _fail(str(e))
    except OSError as e:
        _fail(_os_message(e))
    console.print(
        f"{world} world, {dim}D, seed {seed}: {g.num_poses} poses, {g.num_edges} edges "
        f"({g.num_loop_closures} loop closures)",
        highlight=False,
    )
    console.print(f"wrote {output} and {truth_path}", highlight=False, markup=False)
