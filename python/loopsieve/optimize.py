"""Running a method on a pose graph, and its result."""

from __future__ import annotations

import functools
import pathlib
import platform
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import _core
from ._files import write_json as write_json_file
from ._files import write_text
from .graph import PathLike, PoseGraph

__all__ = [
    "WHICH_METHOD",
    "Result",
    "method_names",
    "methods",
    "optimize",
    "parse_param",
    "resolve_params",
    "set_threads",
    "threads",
]

#: Which method when: (your loop closures, method, why — measured). ``loopsieve methods`` prints it and
#: the README's "Which method?" table holds the same rows; the numbers are benchmarks/RESULTS.md's
#: ("Robustness", "Bicocca" and "Bicocca at every place-recognition threshold").
WHICH_METHOD: list[tuple[str, str, str]] = [
    (
        "any, when you do not know what the outliers are like",
        "cps+",
        "best or within 5 % / 1 mm of the best in 71 of 71 configurations of the robustness sweep (five "
        "generators, 10–50 %, 2D and 3D, Bicocca), never catastrophic, precision 0.9999, recall 1.0; "
        "1.4× cps's time (median, 2 cores; 2.2× on one core)",
    ),
    (
        "real place-recognition loop closures",
        "cps+",
        "bicocca at five place-recognition thresholds against GPS: within 5 % of the best on 5 of 5 (cps 4, "
        "pcm 5, gnc 3, ofcc 3, sc 2, dcs 0); at threshold 0.5 cps+ 1.14 m, cps 3.19, sc 3.23, dcs 3.45",
    ),
    (
        "a fast robust solve, random outliers up to 30 %",
        "dcs",
        "a few least-squares solves' time; 0.1–3 mm on manhattan and m3500, but riSAM-style outliers "
        "(30 %: 6–8 m) and 50 % aliasing (7.5 m) break it",
    ),
    (
        "no cps chain (odometry not 0 → 1 → … → N−1), or half the loop closures false",
        "sc",
        "within 2× / 5 cm of the best in 47 of 71 configurations; besides cps+ (which asks it), the only "
        "method within 1 cm at 50 % aliasing on manhattan and m3500",
    ),
    (
        "a mutually consistent set you can inspect",
        "pcm",
        "the largest pairwise-consistent set (loopsieve.pcm.select); exact on csail, fails on manhattan "
        "and m3500 (33–35 m)",
    ),
]


def methods() -> list[dict]:
    """Every registered method: name, summary, reference and parameters (name, unit, default, help)."""
    return _core.method_docs()


def set_threads(n: int) -> None:
    """Lets the numeric factorisations use ``n`` threads (``0``: automatic — the environment
    variable ``LOOPSIEVE_THREADS`` if set, else every core), for every solve started afterwards in
    this process. Factorisations of 1e7–1e9 estimated operations use them on a split of the
    elimination tree, those of at least 3e9 (factors filled by many long loop closures) in faer's
    parallel kernels; the others one thread, which is as fast there. ``cps+`` solves its second
    opinions on threads of their own beside ``cps`` when ``n ≥ 2``. Results do not depend on it: bit
    for bit the one-thread results (docs/methods.md, "Threads")."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"threads must be a whole number ≥ 0 (0: automatic), got {n!r}")
    _core.set_threads(int(n))


def threads() -> int:
    """The number of threads the large numeric factorisations use (:func:`set_threads`)."""
    return _core.threads()


def method_names() -> list[str]:
    return [m["name"] for m in methods()]


def resolve_params(method: str, given: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of ``method``: ``given`` (values, or text as from a command line) parsed and
    checked by the engine against the registry, the documented defaults filled in."""
    return _core.resolve_params(method, given)


def parse_param(method: str, text: str) -> tuple[str, Any]:
    """Parses ``name=value`` for ``method`` (CLI ``--param``), typed and checked by the engine."""
    if "=" not in text:
        raise _core.ParameterError(f"--param expects name=value, got {text!r}")
    name, value = (s.strip() for s in text.split("=", 1))
    return name, resolve_params(method, {name: value})[name]


@functools.cache
def _verdict_rule(method: str) -> str:
    """The registry's verdict rule of ``method`` (the registry is fixed: read once per method, not
    per result — building every method's docs was 4 % of a small graph's solve)."""
    return _doc_of(method)["verdict"]


def _doc_of(method: str) -> dict:
    for m in methods():
        if m["name"] == method:
            return m
    raise _core.ParameterError(f"unknown method {method!r}; available: {', '.join(method_names())}")


@dataclass
class Result:
    """What :func:`optimize` returns. Costs are χ² (Σ eᵀΩe); times are seconds."""

    method: str
    params: dict[str, Any]
    graph: PoseGraph
    input: PoseGraph
    cost: float
    initial_cost: float
    iterations: int
    rejected_steps: int
    converged: bool
    termination: str
    timings: dict[str, float]
    #: Final information scale of each edge (1 for l2 and for odometry; robust methods lower it for
    #: rejected loop closures): ρ′(χ²) for M-estimators, s² for dcs, f(switch)² for sc.
    weights: np.ndarray
    system: dict[str, int] = field(default_factory=dict)
    #: What each loop closure's verdict is read from: "weight" (l2, M-estimators), "scale" (dcs: the
    #: residual scale s) or "switch" (sc: the switch value f(s)).
    basis_kind: str = "weight"
    #: Per edge, the verdict's basis (odometry: its weight, 1). None: the weights.
    basis: Optional[np.ndarray] = None
    #: Per edge, the method's verdict (odometry: True). None: weight > 0.5.
    accepted_edges: Optional[np.ndarray] = None
    #: The method's verdict rule, as documented in the registry.
    verdict_rule: str = ""
    #: cps and ofcc: per-loop-closure tests (arrays ``lc_edge``, ``lc_cluster``, ``lc_class``,
    #: ``lc_test``, ``lc_ofc``, ``lc_score``, ``lc_passed``, ``lc_switch``), ``clusters``,
    #: ``threshold``, ``stage_seconds``; cps+ also ``verification`` (the gate, each answer's truncated
    #: cost, accepted / admitted / demoted counts, solves and ``differs``, its verdicts that differ
    #: from the first answer's, cps's; the one chosen); None for other methods.
    diagnostics: Optional[dict] = None
    #: dcs, sc, gnc, the M-estimators (and pcm+ those): the information calibration
    #: (``variance_factors``, ``scale``; docs/methods.md); cps+ reports its own in ``diagnostics``.
    calibration: Optional[dict] = None

    @property
    def poses(self) -> np.ndarray:
        return self.graph.poses

    @property
    def accepted(self) -> np.ndarray:
        """Per-edge verdict (odometry always accepted): the method's rule on its basis, > 0.5."""
        if self.accepted_edges is not None:
            return self.accepted_edges
        return self.weights > 0.5

    def verdicts(self) -> list[dict]:
        """One entry per loop closure: index, from, to, weight, the basis when it is not the weight
        (``scale`` for dcs, ``switch`` for sc), accepted."""
        f, t = self.input.edge_from, self.input.edge_to
        lc = np.flatnonzero(self.input.is_loop_closure)
        w = self.weights
        basis = self.basis if self.basis is not None else w
        acc = self.accepted
        row = {}
        d = self.diagnostics
        if d is not None:
            row = {int(k): i for i, k in enumerate(d["lc_edge"])}
        out = []
        for k in lc:
            v = {"index": int(k), "from": int(f[k]), "to": int(t[k]), "weight": float(w[k])}
            if self.basis_kind != "weight":
                v[self.basis_kind] = float(basis[k])
            if d is not None and int(k) in row:
                i = row[int(k)]
                if d["lc_cluster"][i] >= 0:
                    v["cluster"] = int(d["lc_cluster"][i])
                    v["class"] = d["lc_class"][i]
                v["test"] = int(d["lc_test"][i])
                v["ofc"] = _finite_or_none(d["lc_ofc"][i])
                v["score"] = _finite_or_none(d["lc_score"][i])
                v["passed_test"] = bool(d["lc_passed"][i])
            v["accepted"] = bool(acc[k])
            out.append(v)
        return out

    def clusters(self) -> list[dict]:
        """cps: one entry per cluster (creation order): id, size, class of its survivors, number of
        survivors, vertex-id spans of the larger (a) and smaller (b) endpoints, member edge indices."""
        d = self.diagnostics
        if d is None:
            return []
        ids = self.input.ids
        return [
            {
                "id": i,
                "size": len(c["members"]),
                "class": c["class"],
                "survivors": int(c["survivors"]),
                "a_span": [int(ids[c["a_low"]]), int(ids[c["a_high"]])],
                "b_span": [int(ids[c["b_low"]]), int(ids[c["b_high"]])],
                "members": [int(k) for k in c["members"]],
            }
            for i, c in enumerate(d["clusters"])
        ]

    def clusters_text(self) -> str:
        """cps: the clusters as the CPS authors' ``clustering_results.txt``: one block per cluster,
        one line ``from to Δf score`` per loop closure (vertex ids; visiting order), blocks separated
        by a blank line. Untested singletons have Δf and score ``nan``."""
        d = self.diagnostics
        if d is None or not d["clusters"]:
            raise ValueError(f"method {self.method!r} has no clusters (only cps does)")
        f, t = self.input.edge_from, self.input.edge_to
        row = {int(k): i for i, k in enumerate(d["lc_edge"])}
        blocks = []
        for c in d["clusters"]:
            lines = []
            for k in c["members"]:
                i = row[int(k)]
                lines.append(f"{f[k]} {t[k]} {float(d['lc_ofc'][i]):.6g} {float(d['lc_score'][i]):.6g}")
            blocks.append("\n".join(lines) + "\n")
        return "\n".join(blocks)

    def write_clusters(self, path: PathLike, *, overwrite: bool = False) -> pathlib.Path:
        return write_text(path, self.clusters_text(), overwrite)

    def to_dict(self) -> dict:
        lc = self.input.is_loop_closure
        odo = self.input.is_odometry
        return {
            "loopsieve_version": _core.__version__,
            "input": self.input.source,
            "input_sha256": self.input.sha256(),
            "dimension": self.input.dim,
            "method": self.method,
            "params": self.params,
            "verdict_rule": self.verdict_rule,
            "verdict_basis": self.basis_kind,
            "initial_cost": self.initial_cost,
            "cost": self.cost,
            "cost_convention": "chi2 = sum of e^T Omega e over edges (GTSAM's error is half)",
            "iterations": self.iterations,
            "rejected_steps": self.rejected_steps,
            "converged": self.converged,
            "termination": self.termination,
            "timings_s": self.timings,
            "counts": {
                "poses": self.input.num_poses,
                "edges": self.input.num_edges,
                "odometry": int(odo.sum()),
                "loop_closures": int(lc.sum()),
                "known_inliers": int(self.input.is_known_inlier.sum()),
                "priors": self.input.num_priors,
                "accepted_loop_closures": int((self.accepted & lc).sum()),
            },
            "system": self.system,
            "host": {
                "python": platform.python_version(),
                "machine": platform.machine(),
                "threads": threads(),
            },
            "verdicts": self.verdicts(),
            **self._diagnostics_dict(),
        }

    def _diagnostics_dict(self) -> dict:
        d = self.diagnostics
        if d is None:
            return {"calibration": self.calibration} if self.calibration is not None else {}
        out = {
            "test_threshold_chi2": float(d["threshold"]),
            "stage_timings_s": dict(d["stage_seconds"]),
            "test_gauss_newton_steps": int(d["test_steps"]),
            "test_factorizations": int(d["test_factorizations"]),
            "test_folds": int(d["test_folds"]),
            "test_rechecks": int(d["test_rechecks"]),
        }
        if d["clusters"]:
            out["cluster_factors"] = int(d["cluster_factors"])
            out["clusters"] = self.clusters()
        if "start_off_fill" in d:
            out["stage_b_start_off_fill"] = float(d["start_off_fill"])
            out["stage_b_start_off"] = bool(d["start_off"])
        if "verification" in d:
            out["verification"] = d["verification"]
        if "calibration" in d:
            out["calibration"] = d["calibration"]
        return out

    def write_json(self, path: PathLike, *, overwrite: bool = False) -> pathlib.Path:
        return write_json_file(path, self.to_dict(), overwrite)

    def __repr__(self) -> str:
        return (
            f"<Result {self.method}: cost {self.initial_cost:.6g} → {self.cost:.6g} in {self.iterations} "
            f"iterations, {self.timings.get('total', 0.0) * 1e3:.1f} ms, {self.termination}>"
        )


def optimize(
    graph: PoseGraph,
    method: str = "l2",
    *,
    progress: Optional[Callable[[int, float, float, float], Optional[bool]]] = None,
    **params: Any,
) -> Result:
    """Optimises ``graph`` from its current poses with ``method`` (see :func:`methods`).

    ``params`` are the method's parameters (unknown names are an error; the result records every
    parameter with its default filled in). ``progress(iteration, cost, lambda, step)`` is called after
    every iteration; returning False stops the solve.
    """
    core, report = graph._core.optimize(method, params, progress)
    return result_of(method, graph, core, report)


def result_of(method: str, graph: PoseGraph, core, report) -> Result:
    """The :class:`Result` of the engine's ``(graph, report)`` for ``method`` run on ``graph``."""
    return Result(
        method=method,
        params=dict(report.params),
        graph=PoseGraph(core, source=graph.source),
        input=graph,
        cost=report.cost,
        initial_cost=report.initial_cost,
        iterations=report.iterations,
        rejected_steps=report.rejected_steps,
        converged=report.converged,
        termination=report.termination,
        timings=dict(report.timings),
        weights=np.asarray(report.weights),
        system={
            "system_dim": report.system_dim,
            "hessian_nnz": report.hessian_nnz,
            "factor_nnz": report.factor_nnz,
            "factorizations": report.factorizations,
            "reanalyses": report.reanalyses,
            "refinement_rounds": report.refinement_rounds,
            "pruned_peak": report.pruned_peak,
            "factor_flops_peak": report.factor_flops_peak,
            "factor_threads": report.factor_threads,
        },
        basis_kind=report.basis_kind,
        basis=np.asarray(report.basis),
        accepted_edges=np.asarray(report.accepted, dtype=bool),
        verdict_rule=_verdict_rule(method),
        diagnostics=report.diagnostics,
        calibration=report.calibration,
    )


def _finite_or_none(x: float) -> Optional[float]:
    x = float(x)
    return x if np.isfinite(x) else None
