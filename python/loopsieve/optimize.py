"""Running a method on a pose graph, and its result."""

from __future__ import annotations

import json
import pathlib
import platform
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import _core
from ._files import write_text
from .graph import PathLike, PoseGraph

__all__ = ["Result", "method_names", "methods", "optimize", "parse_param"]


def methods() -> list[dict]:
    """Every registered method: name, summary, reference and parameters (name, unit, default, help)."""
    return _core.method_docs()


def method_names() -> list[str]:
    return [m["name"] for m in methods()]


def _coerce(value: str, default: str) -> Any:
    """Turns a CLI string into the type of the parameter's documented default."""
    if default in ("true", "false"):
        low = value.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise _core.ParameterError(f"expected true or false, got {value!r}")
    try:
        int(default)
        return int(value)
    except ValueError:
        pass
    try:
        float(default)
        return float(value)
    except ValueError:
        return value


def parse_param(method: str, text: str) -> tuple[str, Any]:
    """Parses ``name=value`` for ``method`` (CLI ``--param``), typed by the parameter's default."""
    if "=" not in text:
        raise _core.ParameterError(f"--param expects name=value, got {text!r}")
    name, value = (s.strip() for s in text.split("=", 1))
    docs = _params_of(method)
    if name not in docs:
        raise _core.ParameterError(
            f"method {method!r} has no parameter {name!r}; its parameters are: {', '.join(docs)}"
        )
    try:
        return name, _coerce(value, docs[name]["default"])
    except ValueError as e:  # pragma: no cover - _coerce raises ParameterError
        raise _core.ParameterError(f"{name}: {e}") from None


def _params_of(method: str) -> dict[str, dict]:
    for m in methods():
        if m["name"] == method:
            return {p["name"]: p for p in m["params"]}
    raise _core.ParameterError(f"unknown method {method!r}; available: {', '.join(method_names())}")


def _defaults(method: str) -> dict[str, Any]:
    return {name: _coerce(p["default"], p["default"]) for name, p in _params_of(method).items()}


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
    #: Final information scale of each edge (1 for l2; robust methods lower it for rejected edges).
    weights: np.ndarray
    system: dict[str, int] = field(default_factory=dict)

    @property
    def poses(self) -> np.ndarray:
        return self.graph.poses

    @property
    def accepted(self) -> np.ndarray:
        """Per-edge verdict: information scale above 0.5."""
        return self.weights > 0.5

    def verdicts(self) -> list[dict]:
        """One entry per loop closure: from, to, edge index, weight, accepted."""
        f, t = self.input.edge_from, self.input.edge_to
        lc = np.flatnonzero(self.input.is_loop_closure)
        w = self.weights
        return [
            {
                "index": int(k),
                "from": int(f[k]),
                "to": int(t[k]),
                "weight": float(w[k]),
                "accepted": bool(w[k] > 0.5),
            }
            for k in lc
        ]

    def to_dict(self) -> dict:
        lc = self.input.is_loop_closure
        return {
            "loopsieve_version": _core.__version__,
            "input": self.input.source,
            "input_sha256": self.input.sha256(),
            "dimension": self.input.dim,
            "method": self.method,
            "params": self.params,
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
                "odometry": int((~lc).sum()),
                "loop_closures": int(lc.sum()),
                "accepted_loop_closures": int((self.accepted & lc).sum()),
            },
            "system": self.system,
            "host": {"python": platform.python_version(), "machine": platform.machine()},
            "verdicts": self.verdicts(),
        }

    def write_json(self, path: PathLike, *, overwrite: bool = False) -> pathlib.Path:
        return write_text(path, json.dumps(self.to_dict(), indent=2) + "\n", overwrite)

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
    docs = _params_of(method)
    unknown = sorted(set(params) - set(docs))
    if unknown:
        raise _core.ParameterError(
            f"method {method!r} has no parameter(s) {', '.join(unknown)}; "
            f"its parameters are: {', '.join(docs)}"
        )
    full = {**_defaults(method), **params}
    if method == "l2":
        core, report, weights = graph._core.optimize_l2(
            solver=str(full["solver"]),
            max_iterations=int(full["max_iterations"]),
            relative_cost_tolerance=float(full["relative_cost_tolerance"]),
            step_tolerance=float(full["step_tolerance"]),
            initial_lambda=float(full["initial_lambda"]),
            fixed_iterations=bool(full["fixed_iterations"]),
            gn_grace_iterations=int(full["gn_grace_iterations"]),
            progress=progress,
        )
    else:  # pragma: no cover - the registry lists only implemented methods
        raise _core.ParameterError(f"method {method!r} is registered but not wired into the Python API")
    return Result(
        method=method,
        params=full,
        graph=PoseGraph(core, source=graph.source),
        input=graph,
        cost=report["cost"],
        initial_cost=report["initial_cost"],
        iterations=report["iterations"],
        rejected_steps=report["rejected_steps"],
        converged=report["converged"],
        termination=report["termination"],
        timings=dict(report["timings"]),
        weights=np.asarray(weights),
        system={k: report[k] for k in ("system_dim", "hessian_nnz", "factor_nnz")},
    )
