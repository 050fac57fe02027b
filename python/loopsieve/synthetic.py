"""Synthetic pose graphs of any size with their ground truth (the engine's ``generate``).

A robot drives a Manhattan world — one ``step`` per pose along streets ``block`` steps apart,
turning (in 3D also changing level) at intersections inside a square world it keeps coming back
to — and a loop closure joins a pose to an earlier one at the same lattice point with probability
``loop_probability``. ``grid`` turns at every lattice point (short loops, like M3500); ``city`` has
blocks of 8 steps in a 4× larger world (like city10000). Measurements are the true relative poses
with Gaussian noise (σ per translation component in m, per rotation component in degrees) and the
matching information; the vertices are the composed noisy odometry. Same parameters and seed, same
graph, bit for bit.

>>> import loopsieve as ls
>>> g, truth = ls.generate("grid", poses=2000, seed=1)
>>> g.num_poses, truth.kind
(2000, 'generated')
"""

from __future__ import annotations

import numpy as np

from . import _core
from .graph import PoseGraph
from .truth import Truth

__all__ = ["WORLDS", "generate"]

#: The worlds a graph can be made in.
WORLDS = ("grid", "city")


def generate(
    world: str = "grid",
    *,
    poses: int = 10_000,
    dim: int = 2,
    seed: int = 0,
    step: float = 1.0,
    sigma_xy: float = 0.02,
    sigma_theta_deg: float = 0.1,
    loop_probability: float = 0.5,
    min_separation: int = 20,
) -> tuple[PoseGraph, Truth]:
    """A synthetic graph and its truth (see the module docs). Units: ``step`` and ``sigma_xy`` in m,
    ``sigma_theta_deg`` in degrees (standard deviations), ``min_separation`` in poses."""
    if not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**64:
        raise _core.ParameterError(f"seed must be a whole number in [0, 2^64), got {seed!r}")
    core, poses_true = _core.generate(
        str(world),
        int(poses),
        int(dim),
        int(seed),
        float(step),
        float(sigma_xy),
        float(sigma_theta_deg),
        float(loop_probability),
        int(min_separation),
    )
    desc = f"{world} world, {poses} poses, {dim}D, seed {seed}"
    g = PoseGraph(core, source=f"generated {desc}")
    params = {
        "world": world,
        "poses": int(poses),
        "dim": int(dim),
        "seed": int(seed),
        "step": step,
        "sigma_xy": sigma_xy,
        "sigma_theta_deg": sigma_theta_deg,
        "loop_probability": loop_probability,
        "min_separation": min_separation,
    }
    truth = Truth(
        poses_true, g.ids, "generated", f"true poses of the generated {desc}", g.sha256(), meta=params
    )
    return g, truth
