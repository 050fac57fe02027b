"""Online robust pose-graph optimisation: loop closures judged as they arrive (docs/online.md).

>>> import numpy as np, loopsieve as ls
>>> s = ls.Online(2, method="dcs")
>>> info = np.eye(3) * 100.0
>>> s.add_pose(0, [0.0, 0.0, 0.0])
0
>>> for k in range(8):                     # a square driven twice
...     _ = s.add_odometry(k, k + 1, [1.0, 0.0, np.pi / 2], info)
>>> s.update().solved                      # odometry only: dead reckoning is the optimum
False
>>> _ = s.add_loop_closure(0, 8, [0.0, 0.0, 0.0], info)
>>> u = s.update()
>>> u.solved, u.judged.tolist(), u.flipped.tolist()
(True, [8], [])
>>> bool(s.result().accepted[8])
True

The engine keeps the graph, the estimate and what the method may re-use between updates (CPS's
per-cluster test verdicts); an update with loop closures runs the method on the whole graph from
the current estimate. :func:`replay` feeds a whole graph in the order a robot would and times every
update (``loopsieve replay`` on the command line).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import _core
from .graph import PoseGraph
from .optimize import Result, result_of

__all__ = ["Online", "Replay", "Update", "replay"]

#: The default iteration budget of an update: one Gauss–Newton step, as ISAM2 takes (the core's).
UPDATE_ITERATIONS: int = _core.UPDATE_ITERATIONS


@dataclass(frozen=True)
class Update:
    """What one :meth:`Online.update` did. Times in seconds; edge indices in the session's graph."""

    #: The method ran (loop closures, priors or known inliers had arrived); False: dead reckoning.
    solved: bool
    seconds: float
    iterations: int
    #: Loop closures judged for the first time.
    judged: np.ndarray
    #: Loop closures judged before whose verdict changed.
    flipped: np.ndarray
    #: The estimate is the method's fixed point; False: the solve stopped at the session's
    #: ``update_iterations`` and the next update goes on from it.
    converged: bool = True


def _row(x: Any) -> list[float]:
    return [float(v) for v in np.asarray(x, dtype=float).ravel()]


def _info(x: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=float))


def _update_iterations(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise _core.ParameterError(
            f"update_iterations must be a whole number ≥ 0 (0: to convergence), got {n!r}"
        )
    return int(n)


class Online:
    """An online session of ``method`` (any registered method, ``params`` as for
    :func:`loopsieve.optimize`) on a ``dim``-dimensional graph (2 or 3).

    Poses arrive in increasing id order (any ids). Poses are rows ``x y θ`` (2D, radians) or
    ``x y z qx qy qz qw`` (3D); measurements are the pose of ``to`` in the frame of ``from``;
    information matrices are D×D (D = 3 or 6) in loopsieve's tangent order (translation first).

    ``update_iterations``: the iteration budget of one :meth:`update` (0: to convergence; default
    :data:`UPDATE_ITERATIONS`, 1: one Gauss–Newton step per update as ISAM2 takes) for the methods
    whose solve is one loop of iterations (the back-ends but ``gnc``, CPS's stage B and final least
    squares): the solve stops on the first step after the budget that leaves the cost below where
    the update started. An update that stops short (``Update.converged`` False) leaves the rest to
    the next one, and :meth:`result` converges.
    """

    def __init__(
        self, dim: int, method: str = "l2", *, update_iterations: int = UPDATE_ITERATIONS, **params: Any
    ) -> None:
        self.update_iterations = _update_iterations(update_iterations)
        self._core = _core.Online(int(dim), method, params, self.update_iterations)
        self.dim = int(dim)
        self.method = method
        self.params = dict(params)

    def add_pose(self, id: int, pose: Any) -> int:
        """Adds pose ``id`` at ``pose`` (its index). Poses joined by odometry are better added by
        :meth:`add_odometry`, which dead-reckons them."""
        return self._core.add_pose(int(id), _row(pose))

    def fix(self, id: int) -> None:
        """Holds pose ``id`` fixed (the gauge, instead of the first pose)."""
        self._core.fix(int(id))

    def add_odometry(self, frm: int, to: int, measurement: Any, information: Any) -> int:
        """Adds the odometry ``frm → to`` (consecutive poses); a new ``to`` is added at the current
        estimate of ``frm`` composed with the measurement. Returns the edge index."""
        return self._core.add_odometry(int(frm), int(to), _row(measurement), _info(information))

    def add_loop_closure(
        self, frm: int, to: int, measurement: Any, information: Any, *, known_inlier: bool = False
    ) -> int:
        """Adds a loop closure between poses that exist (``known_inlier``: never judged, Gaussian
        like odometry). Returns the edge index."""
        return self._core.add_loop_closure(
            int(frm), int(to), _row(measurement), _info(information), bool(known_inlier)
        )

    def add_loop_closures(self, frm: Any, to: Any, measurements: Any, information: Any) -> np.ndarray:
        """Adds m loop closures at once (arrays of m ids, m×3|7 measurements, m×D×D informations);
        all are checked before any is added. Returns their edge indices."""
        frm = np.ascontiguousarray(np.asarray(frm, dtype=np.int64).ravel())
        to = np.ascontiguousarray(np.asarray(to, dtype=np.int64).ravel())
        z = np.ascontiguousarray(np.asarray(measurements, dtype=float).reshape(len(frm), -1))
        d = 3 if self.dim == 2 else 6
        info = np.ascontiguousarray(np.asarray(information, dtype=float).reshape(len(frm), d, d))
        first = self._core.add_loop_closures(frm, to, z, info)
        return np.arange(first, first + len(frm))

    def add_prior(self, id: int, measurement: Any, information: Any) -> int:
        """Adds a prior on pose ``id``: its absolute pose with ``information``."""
        return self._core.add_prior(int(id), _row(measurement), _info(information))

    def update(self) -> Update:
        """Brings the estimate and the verdicts up to date (docs/online.md: what it costs)."""
        solved, seconds, iterations, judged, flipped, converged = self._core.update()
        return Update(
            solved,
            seconds,
            iterations,
            np.asarray(judged, dtype=np.int64),
            np.asarray(flipped, dtype=np.int64),
            converged,
        )

    def result(self) -> Result:
        """The method's result on everything added so far (solving first if anything arrived since
        the last solve): the same fields, parameters and JSON as :func:`loopsieve.optimize`."""
        core, report = self._core.result()
        return result_of(self.method, self.graph(), core, report)

    def graph(self) -> PoseGraph:
        """The graph so far at the current estimate."""
        return PoseGraph(self._core.graph(), source=f"online {self.method} session")

    @property
    def poses(self) -> np.ndarray:
        """The current estimate (one row per pose, in id order)."""
        return self.graph().poses

    def verdicts(self) -> np.ndarray:
        """Per edge: 1 accepted, 0 rejected, −1 not judged (yet, or never: odometry, priors)."""
        return np.asarray(self._core.verdicts())

    @property
    def num_poses(self) -> int:
        return self._core.num_poses

    @property
    def num_edges(self) -> int:
        return self._core.num_edges

    @property
    def updates(self) -> int:
        return self._core.updates

    @property
    def solves(self) -> int:
        return self._core.solves

    @property
    def basin_restarts(self) -> int:
        """Results whose method ran again from a fresh least-squares start, because the accepted
        graph's least squares from dead reckoning ended lower than from the stream's estimate."""
        return self._core.basin_restarts

    @property
    def fresh_wins(self) -> int:
        """Results where the method run from dead reckoning (a batch run's start) ended with a lower
        truncated cost than the stream's answer and replaced it (robust methods; docs/online.md)."""
        return self._core.fresh_wins

    def __repr__(self) -> str:
        return (
            f"<Online {self.method}: {self.num_poses} poses, {self.num_edges} edges, {self.updates} updates>"
        )


@dataclass
class Replay:
    """What :func:`replay` measured: one entry per update in :attr:`steps` (arrays ``pose`` — the
    newest pose's id —, ``poses``, ``edges``, ``loop_closures`` — arrived with the update —,
    ``solved``, ``converged``, ``seconds``, ``iterations``, ``judged``, ``flips``) and every verdict flip
    (``flipped_step``, ``flipped_edge``: update index, edge index in the file), the final
    :class:`~loopsieve.Result` (edges in the file's order), the session's solves and how its
    result was reached (:attr:`Online.basin_restarts`, :attr:`Online.fresh_wins`)."""

    result: Result
    steps: dict[str, np.ndarray]
    final_seconds: float
    solves: int
    every: int = 1
    update_iterations: int = UPDATE_ITERATIONS
    params: dict[str, Any] = field(default_factory=dict)
    basin_restarts: int = 0
    fresh_wins: int = 0

    def latency(self) -> dict[str, float]:
        """Per-update latency in milliseconds: p50 / p99 / max / mean over every update, and over
        the updates that solved (``solved_*``), the total, and the counts (``unconverged``: updates
        that stopped at the session's ``update_iterations``, each continued by the next)."""
        ms = self.steps["seconds"] * 1e3
        solved = ms[self.steps["solved"]]
        out = {
            "updates": len(ms),
            "solves": len(solved),
            "unconverged": int(np.count_nonzero(~self.steps["converged"])),
            "total_s": float(ms.sum() / 1e3),
        }
        for prefix, v in (("", ms), ("solved_", solved)):
            if len(v):
                out |= {
                    f"{prefix}p50_ms": float(np.percentile(v, 50)),
                    f"{prefix}p99_ms": float(np.percentile(v, 99)),
                    f"{prefix}max_ms": float(v.max()),
                    f"{prefix}mean_ms": float(v.mean()),
                }
        out["final_s"] = float(self.final_seconds)
        return out

    def to_dict(self) -> dict:
        """The result's JSON (:meth:`Result.to_dict`) with ``online``: the latency summary, the
        update cadence and every flip."""
        d = self.result.to_dict()
        d["online"] = {
            "every": self.every,
            "update_iterations": self.update_iterations,
            "basin_restarts": self.basin_restarts,
            "fresh_wins": self.fresh_wins,
            "latency": self.latency(),
            "flips": [
                {"update": int(s), "edge": int(e)}
                for s, e in zip(self.steps["flipped_step"], self.steps["flipped_edge"])
            ],
        }
        return d


def replay(
    graph: PoseGraph,
    method: str = "l2",
    *,
    every: int = 1,
    progress: Optional[Callable[[int, int], Optional[bool]]] = None,
    update_iterations: int = UPDATE_ITERATIONS,
    **params: Any,
) -> Replay:
    """Feeds ``graph`` to an :class:`Online` session of ``method`` in the order a robot would: poses
    in id order (the first at the file's pose, the others dead-reckoned from the estimate), each edge
    when its newer pose arrives, an update after every ``every`` poses. ``progress(poses, total)``
    is called after each update (False stops); ``update_iterations`` as for :class:`Online`. The
    file's initial guess is not used beyond the first pose (and poses no odometry joins)."""
    budget = _update_iterations(update_iterations)
    core, report, steps, final_seconds, solves, restarts, wins = _core.replay(
        graph._core, method, params, int(every), progress, budget
    )
    steps = {k: np.asarray(v) for k, v in steps.items()}
    r = result_of(method, graph, core, report)
    return Replay(
        result=r,
        steps=steps,
        final_seconds=final_seconds,
        solves=solves,
        every=int(every),
        update_iterations=budget,
        params=dict(params),
        basin_restarts=restarts,
        fresh_wins=wins,
    )
