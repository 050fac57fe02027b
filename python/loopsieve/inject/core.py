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
from .schemes import SCHEME_DEFAULTS, SCHEME_OPTIONS, SCHEMES

__all__ = ["OPTION_NAMES", "inject", "resolve_options"]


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


#: The keyword options of :func:`inject` that are scheme options (``bench`` sweeps name them too).
OPTION_NAMES = (
    "group_size",
    "max_range",
    "local_window",
    "sigma_xy",
    "sigma_theta_deg",
    "information",
    "random_direction",
    "shared_measurement",
    "exact_count",
    "quantile",
    "cov_sigma_xy_min",
    "cov_sigma_xy_max",
    "cov_sigma_theta_deg_min",
    "cov_sigma_theta_deg_max",
    "stretch_min",
    "stretch_max",
    "clean_input",
)


def _finite(name: str, value: Any, *, positive: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
        bound = "> 0" if positive else ">= 0"
        raise _core.ParameterError(f"{name} must be a finite standard deviation {bound}, got {value!r}")
    return v


def _integer(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer)) or int(value) != value:
        raise _core.ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
    if value < low:
        raise _core.ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def resolve_options(scheme: str, **given: Any) -> tuple[str, dict]:
    """``(scheme, options)``: the scheme name (lower case) and every option of it with its scheme's
    default filled in (:data:`~loopsieve.inject.schemes.SCHEME_DEFAULTS`), checked; one-line
    :class:`ParameterError` for an unknown scheme, a bad value or an option the scheme does not take."""
    scheme = str(scheme).lower()
    if scheme not in SCHEMES:
        raise _core.ParameterError(f"unknown scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    unknown = sorted(set(given) - set(OPTION_NAMES))
    if unknown:
        raise _core.ParameterError(f"inject has no option {unknown[0]!r}; known: {', '.join(OPTION_NAMES)}")
    for name, takers in SCHEME_OPTIONS.items():
        if given.get(name) is not None and scheme not in takers:
            raise _core.ParameterError(
                f"{name} is an option of the scheme{'s' if len(takers) > 1 else ''} {' and '.join(takers)}, "
                f"not of {scheme!r}"
            )
    if scheme == "risam" and given.get("information") is not None:
        raise _core.ParameterError(
            "scheme 'risam' gives every outlier its own covariance (the cov_sigma_* options); "
            "information does not apply"
        )
    defaults = SCHEME_DEFAULTS[scheme]
    opts = dict(given)
    for k, v in defaults.items():
        if opts.get(k) is None:
            opts[k] = v
    opts.setdefault("group_size", 8)
    opts.setdefault("max_range", 8)
    opts.setdefault("local_window", 20)
    for name, low in (("group_size", 1), ("max_range", 1), ("local_window", 2)):
        opts[name] = _integer(name, opts[name], low)
    for name in ("sigma_xy", "sigma_theta_deg"):
        opts[name] = _finite(name, opts[name])
    for name in ("random_direction", "shared_measurement", "exact_count", "clean_input"):
        if name in opts:
            opts[name] = bool(opts[name])
    if scheme in ("risam", "aliasing"):
        q = opts["quantile"]
        try:
            qf = float(q)
        except (TypeError, ValueError):
            qf = math.nan
        if not 0 < qf < 1:
            raise _core.ParameterError(f"quantile must be a probability in (0, 1), e.g. 0.99, got {q!r}")
        opts["quantile"] = qf
    if scheme == "risam":
        for what in ("xy", "theta_deg"):
            lo_name, hi_name = f"cov_sigma_{what}_min", f"cov_sigma_{what}_max"
            lo = opts[lo_name] = _finite(lo_name, opts[lo_name], positive=True)
            hi = opts[hi_name] = _finite(hi_name, opts[hi_name], positive=True)
            if lo > hi:
                raise _core.ParameterError(f"{lo_name} {lo:g} exceeds {hi_name} {hi:g}; give min <= max")
    if scheme == "aliasing":
        lo = opts["stretch_min"] = _integer("stretch_min", opts["stretch_min"], 1)
        hi = opts["stretch_max"] = _integer("stretch_max", opts["stretch_max"], 1)
        if lo > hi:
            raise _core.ParameterError(f"stretch_min {lo} exceeds stretch_max {hi}; give min <= max")
    return scheme, opts


def _seed(seed: Any) -> int:
    """The seed (a fresh one for ``None``), checked."""
    if seed is None:
        seed = secrets.randbits(63)
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise _core.ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _used_pairs(graph: PoseGraph, n_req: int, scheme: str, opts: dict) -> set:
    """The graph's pose pairs (positions, ordered); checks that ``n_req`` outliers fit."""
    n_poses = graph.num_poses
    local_window, group_size = opts["local_window"], opts["group_size"]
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
    if scheme in ("group", "vertigo") and n_req > 0 and n_poses - min(group_size, n_req) < 3:
        raise _core.ParameterError(f"group_size {group_size} is too large for a graph of {n_poses} poses")
    if scheme == "aliasing" and n_req > 0:
        longest = min(opts["stretch_max"], n_req)
        need = longest + max(longest, 2) + 1  # pose 0, stretch A, stretch B after it
        if need > n_poses:
            raise _core.ParameterError(
                f"stretch_max {opts['stretch_max']} is too large for a graph of {n_poses} poses: two "
                f"disjoint stretches of {longest} poses need {need} poses (pose 0 excluded); "
                "lower stretch_max"
            )
    return used


def _clean_solution(graph: PoseGraph) -> np.ndarray:
    """The least-squares (``l2``) optimum of ``graph`` (the cleaned input), pose rows in position order."""
    from ..optimize import optimize
    from ..truth import TRUTH_MAX_ITERATIONS

    r = optimize(graph, "l2", max_iterations=TRUTH_MAX_ITERATIONS)
    if not r.converged:
        raise _core.SolverError(
            f"the least-squares solution of the clean graph did not converge ({r.termination}); "
            "risam and aliasing test every outlier against it"
        )
    return np.asarray(r.graph.poses)


def _output(
    graph: PoseGraph, new: list, infos: list, info: Optional[np.ndarray], lc: np.ndarray
) -> tuple[PoseGraph, list, list]:
    """The graph with the placed outliers appended (information: the entry's own from ``infos``, else
    ``info``) and its inlier and outlier label entries."""
    ids = graph.ids
    n_old = graph.num_edges
    n_new = len(new)
    d_meas = graph.measurements.shape[1]
    d = 3 if graph.dim == 2 else 6
    meas = np.zeros((n_new, d_meas))
    omega = np.zeros((n_new, d, d))
    nf = np.zeros(n_new, dtype=np.int64)
    nt = np.zeros(n_new, dtype=np.int64)
    inc = []
    for k, (i, j, z, c) in enumerate(new):
        nf[k], nt[k], meas[k] = ids[i], ids[j], z
        omega[k] = infos[k] if infos[k] is not None else info
        inc.append(c)
    out = PoseGraph.from_arrays(
        graph.poses,
        np.concatenate([graph.edge_from, nf]),
        np.concatenate([graph.edge_to, nt]),
        np.concatenate([graph.measurements, meas]) if n_new else graph.measurements,
        np.concatenate([graph.information, omega]) if n_new else graph.information,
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
    sigma_xy: Optional[float] = None,
    sigma_theta_deg: Optional[float] = None,
    information: Any = None,
    random_direction: bool = False,
    shared_measurement: bool = False,
    exact_count: bool = False,
    quantile: Optional[float] = None,
    cov_sigma_xy_min: Optional[float] = None,
    cov_sigma_xy_max: Optional[float] = None,
    cov_sigma_theta_deg_min: Optional[float] = None,
    cov_sigma_theta_deg_max: Optional[float] = None,
    stretch_min: Optional[int] = None,
    stretch_max: Optional[int] = None,
    clean_input: bool = True,
) -> tuple[PoseGraph, Labels]:
    """Appends synthetic outlier loop closures to (the cleaned) ``graph``; returns ``(graph, labels)``.

    - ``scheme``: ``random`` (uniform endpoints), ``local`` (second endpoint 2…``local_window`` poses
      after the first), ``group`` (Sünderhauf: groups of ``group_size`` consecutive edges
      ``(v1+k, v2+k)`` sharing one measurement), ``mixed`` (the supplement's Algorithm 1 with
      ``max_range``; ``shared_measurement`` gives each incident one measurement, ``exact_count`` cuts
      the last incident instead of the authors' overshoot); and from other generators:
      ``vertigo`` (Vertigo's groups: ``group``'s placement, one shared wrong transform per group drawn
      with Vertigo's spread, each group carrying the information of one inlier loop closure),
      ``risam`` (riSAM's: a random pair with its own random covariance — standard deviations uniform in
      [``cov_sigma_xy_min``, ``cov_sigma_xy_max``] m and [``cov_sigma_theta_deg_min``,
      ``cov_sigma_theta_deg_max``]° — kept only if its χ² at the clean least-squares solution is at
      least the ``quantile`` of χ²(3 or 6)), ``aliasing`` (a stretch of ``stretch_min``…``stretch_max``
      consecutive poses matched pose by pose to another stretch as if it were that stretch rigidly
      shifted: a group consistent with itself and the odometry, each edge χ²-inconsistent with the clean
      solution at ``quantile``).
    - How many: ``count`` outliers, else ``outliers`` ("30%", 30 or 0.3) of all loop closures after
      injection, ``n_out = round(n_in · x / (100 − x))`` with n_in the loop closures of the cleaned input.
    - Measurements: translation N(0, ``sigma_xy``²) per axis (m), rotation N(0, ``sigma_theta_deg``²)
      (2D: θ; 3D: roll, pitch, yaw, R = Rz·Ry·Rx) — standard deviations; ``None``: the scheme's default
      (3 m and 10°; vertigo and aliasing 0.3 m and 10°; risam 0: the identity, riSAM's "same place").
    - ``information``: ``"mean"`` (element-wise mean of the loop closures' information), ``"first"``
      (the first loop closure's), ``"inlier"`` (per incident, the information of one inlier loop
      closure drawn uniformly) or a matrix (d×d or its upper triangle in g2o order); ``None``: the
      scheme's default (``"inlier"`` for vertigo and aliasing, else ``"mean"``; risam takes none).
    - ``random_direction``: each incident is written ``j → i`` (measurement inverted) with probability ½.
    - ``seed``: any non-negative int; ``None`` draws a fresh one (recorded in the labels).

    Common rules: pose 0 (the lowest id) is never an endpoint; endpoints are pose positions i < j with
    j − i ≥ 2; no generated pair repeats an existing or another generated pair (unordered).
    ``docs/evaluation.md`` has every scheme's draw order.
    """
    scheme, opts = resolve_options(
        scheme,
        group_size=group_size,
        max_range=max_range,
        local_window=local_window,
        sigma_xy=sigma_xy,
        sigma_theta_deg=sigma_theta_deg,
        information=information,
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
    seed = _seed(seed)

    source = graph
    removed = 0
    if clean_input:
        graph, removed = clean(graph)
    n_poses = graph.num_poses
    lc = graph.is_loop_closure
    n_in = int(lc.sum())
    n_req, percent = _requested(count, outliers, n_in)
    if scheme == "risam":
        info, info_param = None, None
    else:
        info, info_param = _information_for(graph, opts["information"], lc)
    if n_req > 0 and n_poses < 4:
        raise _core.ParameterError(
            f"the graph has {n_poses} poses; outliers need at least 4 (pose 0 is never used)"
        )

    used = _used_pairs(graph, n_req, scheme, opts)
    draws = _Draws(seed, n_poses, graph.dim, opts["sigma_xy"], math.radians(opts["sigma_theta_deg"]))
    threshold = None
    solution = None
    if scheme in ("risam", "aliasing"):
        threshold = _core.chi2_quantile(opts["quantile"], 3.0 if graph.dim == 2 else 6.0)
        if n_req > 0:
            solution = _clean_solution(graph)
    placement = _Placement(
        draws,
        used,
        n_poses,
        n_req,
        scheme,
        opts,
        default_info=info,
        inlier_infos=graph.information[lc] if info_param == "inlier" else None,
        solution=solution,
        threshold=threshold,
    )
    SCHEMES[scheme](placement)
    out, inliers, outs = _output(graph, placement.new, placement.infos, info, lc)
    params = {
        "outliers_percent": percent,
        "count": None if count is None else int(count),
        "group_size": opts["group_size"],
        "max_range": opts["max_range"],
        "local_window": opts["local_window"],
        "sigma_xy": opts["sigma_xy"],
        "sigma_theta_deg": opts["sigma_theta_deg"],
        "information": info_param,
        "random_direction": opts["random_direction"],
        "shared_measurement": opts["shared_measurement"],
        "exact_count": opts["exact_count"],
        "clean_input": opts["clean_input"],
    }
    # the options of the schemes from other generators (the four of the paper record only the above)
    for name, takers in SCHEME_OPTIONS.items():
        if scheme in takers:
            params[name] = opts[name]
    if threshold is not None:
        params["chi2_dof"] = 3 if graph.dim == 2 else 6
        params["chi2_threshold"] = threshold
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
        # one matrix when every outlier carries it; null when each incident has its own (in the graph)
        information=None if info is None else info.tolist(),
    )
    return out, labels
