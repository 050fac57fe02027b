"""``inject()``: checks the arguments, sets up the draws and dispatches to the scheme (``schemes.py``),
then assembles the output graph and its labels."""

from __future__ import annotations

import math
import secrets
from typing import Any, Optional, Union

import numpy as np

from .. import _core
from ..graph import PoseGraph
from .common import (
    _Draws,
    _free_pairs,
    _information_for,
    _input_info,
    _pair_key,
    _Placement,
    clean,
    outlier_count,
    parse_outliers,
)
from .labels import Labels, edges_sha256
from .schemes import SCHEMES

__all__ = ["inject"]


def _requested(count: Optional[int], outliers: Union[str, float, int, None], n_in: int) -> tuple[int, Any]:
    """``(n_req, percent)``: the outliers asked for (``count``, else the share ``outliers`` of n_in)."""
    if count is not None:
        if int(count) != count or count < 0:
            raise _core.ParameterError(f"count must be a non-negative integer, got {count!r}")
        return int(count), None
    if outliers is None:
        raise _core.ParameterError("give either outliers (a percentage) or count")
    percent = parse_outliers(outliers)
    if n_in == 0:
        raise _core.ParameterError(
            "the graph has no loop closures, so a percentage of outliers is undefined; pass count"
        )
    return outlier_count(n_in, percent), percent


def _checked(scheme, group_size, max_range, local_window, sigma_xy, sigma_theta_deg, seed) -> tuple[str, int]:
    """The scheme name (lower case) and the seed (a fresh one for ``None``), after checking the options."""
    scheme = str(scheme).lower()
    if scheme not in SCHEMES:
        raise _core.ParameterError(f"unknown scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    for name, value, low in (
        ("group_size", group_size, 1),
        ("max_range", max_range, 1),
        ("local_window", local_window, 2),
    ):
        if int(value) != value or value < low:
            raise _core.ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
    for name, value in (("sigma_xy", sigma_xy), ("sigma_theta_deg", sigma_theta_deg)):
        if not (math.isfinite(value) and value >= 0):
            raise _core.ParameterError(f"{name} must be a finite standard deviation >= 0, got {value!r}")
    if seed is None:
        seed = secrets.randbits(63)
    if int(seed) != seed or seed < 0:
        raise _core.ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    return scheme, int(seed)


def _used_pairs(graph: PoseGraph, n_req: int, scheme: str, group_size: int, local_window: int) -> set:
    """The graph's pose pairs (positions, ordered); checks that ``n_req`` outliers fit."""
    n_poses = graph.num_poses
    pos_of = {int(v): k for k, v in enumerate(graph.ids.tolist())}
    used: set[tuple[int, int]] = {
        _pair_key(pos_of[int(a)], pos_of[int(b)])
        for a, b in zip(graph.edge_from.tolist(), graph.edge_to.tolist())
    }
    free = _free_pairs(n_poses, used, local_window if scheme == "local" else None)
    if n_req > free:
        where = f" within {local_window} poses" if scheme == "local" else ""
        raise _core.ParameterError(
            f"asked for {n_req} outliers but the graph has only {free} free pose pairs{where} "
            "(pose 0, adjacent and existing pairs excluded)"
        )
    if scheme == "group" and n_req > 0 and n_poses - min(group_size, n_req) < 3:
        raise _core.ParameterError(f"group_size {group_size} is too large for a graph of {n_poses} poses")
    return used


def _output(graph: PoseGraph, new: list, info: np.ndarray, lc: np.ndarray) -> tuple[PoseGraph, list, list]:
    """The graph with the placed outliers appended (information ``info``) and its inlier and outlier
    label entries."""
    ids = graph.ids
    n_old = graph.num_edges
    n_new = len(new)
    d_meas = graph.measurements.shape[1]
    meas = np.zeros((n_new, d_meas))
    nf = np.zeros(n_new, dtype=np.int64)
    nt = np.zeros(n_new, dtype=np.int64)
    inc = []
    for k, (i, j, z, c) in enumerate(new):
        nf[k], nt[k], meas[k] = ids[i], ids[j], z
        inc.append(c)
    out = PoseGraph.from_arrays(
        graph.poses,
        np.concatenate([graph.edge_from, nf]),
        np.concatenate([graph.edge_to, nt]),
        np.concatenate([graph.measurements, meas]) if n_new else graph.measurements,
        np.concatenate([graph.information, np.repeat(info[None], n_new, axis=0)])
        if n_new
        else graph.information,
        ids=ids,
        fixed=graph.fixed,
        roles=np.concatenate([graph.role_codes, np.ones(n_new, dtype=np.uint8)]),
    )
    ef, et = graph.edge_from, graph.edge_to
    inliers = [{"from": int(ef[k]), "to": int(et[k]), "index": int(k)} for k in np.flatnonzero(lc)]
    outs = [
        {"from": int(nf[k]), "to": int(nt[k]), "index": int(n_old + k), "incident": int(inc[k])}
        for k in range(n_new)
    ]
    return out, inliers, outs


def inject(
    graph: PoseGraph,
    scheme: str = "random",
    outliers: Union[str, float, int, None] = "30%",
    *,
    count: Optional[int] = None,
    seed: Optional[int] = None,
    group_size: int = 8,
    max_range: int = 8,
    local_window: int = 20,
    sigma_xy: float = 3.0,
    sigma_theta_deg: float = 10.0,
    information: Any = "mean",
    random_direction: bool = False,
    shared_measurement: bool = False,
    exact_count: bool = False,
    clean_input: bool = True,
) -> tuple[PoseGraph, Labels]:
    """Appends synthetic outlier loop closures to (the cleaned) ``graph``; returns ``(graph, labels)``.

    - ``scheme``: ``random`` (uniform endpoints), ``local`` (second endpoint 2…``local_window`` poses
      after the first), ``group`` (Sünderhauf: groups of ``group_size`` consecutive edges
      ``(v1+k, v2+k)`` sharing one measurement), ``mixed`` (the supplement's Algorithm 1 with
      ``max_range``; ``shared_measurement`` gives each incident one measurement, ``exact_count`` cuts
      the last incident instead of the authors' overshoot).
    - How many: ``count`` outliers, else ``outliers`` ("30%", 30 or 0.3) of all loop closures after
      injection, ``n_out = round(n_in · x / (100 − x))`` with n_in the loop closures of the cleaned input.
    - Measurements: translation N(0, ``sigma_xy``²) per axis (m), rotation N(0, ``sigma_theta_deg``²)
      (2D: θ; 3D: roll, pitch, yaw, R = Rz·Ry·Rx) — standard deviations.
    - ``information``: ``"mean"`` (element-wise mean of the loop closures' information), ``"first"``
      (the first loop closure's) or a matrix (d×d or its upper triangle in g2o order).
    - ``random_direction``: each incident is written ``j → i`` (measurement inverted) with probability ½.
    - ``seed``: any non-negative int; ``None`` draws a fresh one (recorded in the labels).

    Common rules: pose 0 (the lowest id) is never an endpoint; endpoints are pose positions i < j with
    j − i ≥ 2; no generated pair repeats an existing or another generated pair (unordered).
    """
    scheme, seed = _checked(scheme, group_size, max_range, local_window, sigma_xy, sigma_theta_deg, seed)

    source = graph
    removed = 0
    if clean_input:
        graph, removed = clean(graph)
    n_poses = graph.num_poses
    lc = graph.is_loop_closure
    n_in = int(lc.sum())
    n_req, percent = _requested(count, outliers, n_in)
    info, info_param = _information_for(graph, information, lc)
    if n_req > 0 and n_poses < 4:
        raise _core.ParameterError(
            f"the graph has {n_poses} poses; outliers need at least 4 (pose 0 is never used)"
        )

    used = _used_pairs(graph, n_req, scheme, group_size, local_window)
    draws = _Draws(seed, n_poses, graph.dim, float(sigma_xy), math.radians(float(sigma_theta_deg)))
    options = {
        "group_size": group_size,
        "max_range": max_range,
        "local_window": local_window,
        "random_direction": random_direction,
        "shared_measurement": shared_measurement,
        "exact_count": exact_count,
    }
    placement = _Placement(draws, used, n_poses, n_req, scheme, options)
    SCHEMES[scheme](placement)
    out, inliers, outs = _output(graph, placement.new, info, lc)
    params = {
        "outliers_percent": percent,
        "count": None if count is None else int(count),
        "group_size": int(group_size),
        "max_range": int(max_range),
        "local_window": int(local_window),
        "sigma_xy": float(sigma_xy),
        "sigma_theta_deg": float(sigma_theta_deg),
        "information": info_param,
        "random_direction": bool(random_direction),
        "shared_measurement": bool(shared_measurement),
        "exact_count": bool(exact_count),
        "clean_input": bool(clean_input),
    }
    labels = Labels(
        scheme=scheme,
        seed=seed,
        params=params,
        n_in=n_in,
        n_out=len(outs),
        n_requested=n_req,
        n_removed_duplicates=removed,
        inliers=inliers,
        outliers=outs,
        input=_input_info(source),
        output={
            "path": None,
            "sha256": out.sha256(),
            "edges_sha256": edges_sha256(out),
            "poses": out.num_poses,
            "edges": out.num_edges,
        },
        information=info.tolist(),
    )
    return out, labels
