"""Type stubs of the compiled engine (crates/loopsieve-py). The public API is loopsieve's; this
module is what it is built on. Arrays are numpy arrays of float64 unless stated."""

from typing import Any, Callable, Optional

import numpy as np
import numpy.typing as npt

__version__: str

class LoopsieveError(ValueError): ...
class ParseError(LoopsieveError): ...
class GraphError(LoopsieveError): ...
class SolverError(LoopsieveError): ...
class ParameterError(LoopsieveError): ...

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]

class Report:
    """What a method's run reports (``loopsieve.Result`` is built from it)."""

    initial_cost: float
    cost: float
    iterations: int
    rejected_steps: int
    converged: bool
    termination: str
    system_dim: int
    hessian_nnz: int
    factor_nnz: int
    #: Numeric factorisations (steps near the optimum may reuse one: ``reuse_factorization``).
    factorizations: int
    #: Structure analyses after the first (``prune``: loop closures leaving or re-entering it).
    reanalyses: int
    #: Conjugate-gradient rounds of the steps taken with loop closures out of the structure.
    refinement_rounds: int
    #: Most loop closures out of the factor's structure at once (0 without pruning).
    pruned_peak: int
    factor_flops_peak: float
    factor_threads: int
    timings: dict[str, float]
    params: dict[str, Any]
    basis_kind: str
    weights: F64
    basis: F64
    accepted: npt.NDArray[np.bool_]
    diagnostics: Optional[dict[str, Any]]
    calibration: Optional[dict[str, Any]]

class Graph:
    """A 2D or 3D pose graph held by the engine (loopsieve.PoseGraph wraps it)."""

    @staticmethod
    def read(
        path: str, format: Optional[str] = None, skip_unknown: bool = False, repair_information: bool = False
    ) -> tuple[Graph, list[str], bool]:
        """``(graph, warnings, initialized)``."""
    @staticmethod
    def from_arrays(
        dim: int,
        ids: I64,
        poses: F64,
        edge_from: I64,
        edge_to: I64,
        measurements: F64,
        information: F64,
        fixed: I64,
        roles: Optional[U8] = None,
    ) -> Graph: ...
    @property
    def dim(self) -> int: ...
    @property
    def num_poses(self) -> int: ...
    @property
    def num_edges(self) -> int: ...
    def ids(self) -> I64: ...
    def fixed(self) -> I64: ...
    def poses(self) -> F64: ...
    def measurements(self) -> F64: ...
    def information(self) -> F64: ...
    def edges(self) -> tuple[I64, I64]:
        """``(from ids, to ids)``."""
    def edge_indices(self) -> tuple[I64, I64]:
        """``(from, to)`` as row indices of ``poses()``."""
    def roles(self) -> U8:
        """Per edge: 0 odometry, 1 loop closure, 2 known inlier, 3 prior."""
    def origins(self) -> U8:
        """Per edge: 0 plain, 1 pose prior, 2 position prior, 3 switchable, 4 max-mixture."""
    def vertigo(self) -> tuple[I64, F64]:
        """Per edge the switch id (−1: none) and (switch initial, prior mean, prior information,
        max-mixture weight), NaN where absent."""
    def with_roles(self, roles: U8) -> Graph: ...
    def with_poses(self, poses: F64) -> Graph: ...
    def initialized(self) -> tuple[Graph, int, int]:
        """``(graph, loop_closures_used, segments)``."""
    def cost(self) -> float: ...
    def edge_chi2(self) -> F64: ...
    def write(self, path: str, format: str = "g2o") -> None: ...
    def to_string(self, format: str = "g2o") -> str: ...
    def tum(self, timestamps: Optional[list[float]] = None) -> str: ...
    def pcm_select(self, confidence: float = 0.99, time_budget: float = 1.0) -> dict[str, Any]: ...
    def optimize(
        self,
        method: str,
        params: dict[str, Any],
        progress: Optional[Callable[[int, float, float, float], Optional[bool]]] = None,
    ) -> tuple[Graph, Report]:
        """``(optimised graph, report)``."""

def method_docs() -> list[dict[str, Any]]:
    """Every registered method: name, summary, reference, verdict, params (name, unit, default, help,
    kind, choices, range)."""

def resolve_params(method: str, given: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of ``method``, ``given`` parsed and checked, defaults filled in."""

def read_tum(path: str) -> F64:
    """(N, 8) rows ``t x y z qx qy qz qw``."""

def invert_poses(rows: F64) -> F64:
    """The inverse of every pose row, (N, 3) ``x y θ`` or (N, 7) ``x y z qx qy qz qw``."""

def compose_poses(a: F64, b: F64) -> F64:
    """``a[k] ∘ b[k]`` for pose rows (N, 3) or (N, 7); a single row on either side is used for all."""

def chi2_quantile(p: float, dof: float) -> float:
    """The ``p``-quantile of χ²(``dof``) (the engine's, as gnc, pcm and cps use it); a
    ``ParameterError`` unless 0 < p < 1 and dof > 0."""

def chi2_cdf(x: float, dof: float) -> float:
    """The CDF of χ²(``dof``) at ``x``."""

def rotation_matrices(rows: F64) -> F64:
    """(N, 2, 2) or (N, 3, 3) rotation matrices of pose rows."""

def yaw_of(rows: F64) -> F64:
    """Yaw of every pose row (2D: θ)."""

def quaternions_from_rpy(rows: F64) -> F64:
    """(N, 4) ``qx qy qz qw`` (w ≥ 0) of R = Rz(yaw) · Ry(pitch) · Rx(roll) for rows ``roll pitch yaw``."""

def quaternions_from_matrices(matrices: F64) -> F64:
    """(N, 4) ``qx qy qz qw`` (w ≥ 0) of (N, 3, 3) rotation matrices."""

def wrap_angles(angles: F64) -> F64:
    """Angles wrapped to (−π, π]."""

def write_atomic(path: str, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (temporary file beside it, fsync, rename)."""

def write_all_atomic(files: list[tuple[str, bytes]]) -> None:
    """Writes every ``(path, data)``; no target changes unless all could be written."""

def generate(
    world: str,
    poses: int,
    dim: int,
    seed: int,
    step: float,
    sigma_xy: float,
    sigma_theta_deg: float,
    loop_probability: float,
    min_separation: int,
) -> tuple[Graph, F64]:
    """A synthetic Manhattan-world graph and its true poses (see ``loopsieve.generate``)."""

def set_threads(n: int) -> None:
    """Threads of the large numeric factorisations (0: automatic); see ``loopsieve.set_threads``."""

def threads() -> int:
    """Threads of the large numeric factorisations; see ``loopsieve.threads``."""

UPDATE_ITERATIONS: int

class Online:
    """An online session (loopsieve.Online wraps it; docs/online.md)."""

    def __init__(self, dim: int, method: str, params: dict[str, Any], update_iterations: int = 1) -> None: ...
    def add_pose(self, id: int, pose: list[float]) -> int: ...
    def fix(self, id: int) -> None: ...
    def add_odometry(self, from_: int, to: int, measurement: list[float], information: F64) -> int: ...
    def add_loop_closure(
        self, from_: int, to: int, measurement: list[float], information: F64, known_inlier: bool = False
    ) -> int: ...
    def add_loop_closures(self, from_: I64, to: I64, measurements: F64, information: F64) -> int: ...
    def add_prior(self, id: int, measurement: list[float], information: F64) -> int: ...
    def update(self) -> tuple[bool, float, int, list[int], list[int], bool]: ...
    def result(self) -> tuple[Graph, Report]: ...
    def graph(self) -> Graph: ...
    def verdicts(self) -> npt.NDArray[np.int8]: ...
    @property
    def num_poses(self) -> int: ...
    @property
    def num_edges(self) -> int: ...
    @property
    def updates(self) -> int: ...
    @property
    def solves(self) -> int: ...
    @property
    def basin_restarts(self) -> int: ...
    @property
    def fresh_wins(self) -> int: ...
    @property
    def method(self) -> str: ...

def replay(
    graph: Graph,
    method: str,
    params: dict[str, Any],
    every: int = 1,
    progress: Optional[Callable[[int, int], Optional[bool]]] = None,
    update_iterations: int = 1,
) -> tuple[Graph, Report, dict[str, Any], float, int, int, int]: ...
