"""The pieces every injection scheme shares: cleaning, the outlier count, the random draws, the
information matrix, the free pose pairs, the χ² of candidate outliers at the clean solution and the
bookkeeping of placed outliers (:class:`_Placement`)."""

from __future__ import annotations

import math
import pathlib
from typing import Any, Optional, Union

import numpy as np

from .. import _core, datasets
from .._poses import invert, quat_from_rpy, wrap
from ..graph import PoseGraph

__all__ = ["clean", "outlier_count", "parse_outliers"]


def _pair_key(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a <= b else (b, a)


def clean(graph: PoseGraph, *, directed: bool = False) -> tuple[PoseGraph, int]:
    """Removes edges that repeat a pose pair, keeping the first; returns ``(graph, n_removed)``.

    A pair is unordered by default — ``i → j`` and a later ``j → i`` are two measurements of the same
    pair and the later one is removed (the bundled graphs have no reversed repeats, so this only matters
    for other files); ``directed=True`` treats only identical ``(from, to)`` as repeats. Edge order,
    poses, ids, ``FIX`` vertices and every prior are kept (Vertigo's switch values are not: the graph
    is rebuilt from arrays).
    """
    f, t = graph.edge_from, graph.edge_to
    seen: set[tuple[int, int]] = set()
    keep = np.ones(len(f), dtype=bool)
    prior = graph.is_prior
    for k, (a, b) in enumerate(zip(f.tolist(), t.tolist())):
        if prior[k]:
            continue  # priors are no pose pair: every one is kept
        key = (a, b) if directed else _pair_key(a, b)
        if key in seen:
            keep[k] = False
        else:
            seen.add(key)
    removed = int((~keep).sum())
    out = PoseGraph.from_arrays(
        graph.poses,
        f[keep],
        t[keep],
        graph.measurements[keep],
        graph.information[keep],
        ids=graph.ids,
        fixed=graph.fixed,
        roles=graph.role_codes[keep],
    )
    out.source = graph.source
    out.initialized = graph.initialized
    return out, removed


def parse_outliers(outliers: Union[str, float, int]) -> float:
    """The outlier share as a percentage x in (0, 100): ``"30%"``, ``"30"`` and ``30`` are 30 %;
    a number below 1 (``0.3``, ``"0.3"``) is a fraction (30 %)."""
    text = str(outliers).strip()
    try:
        if text.endswith("%"):
            x = float(text[:-1])
        else:
            x = float(text)
            if 0 < x < 1:
                x *= 100.0
    except ValueError:
        raise _core.ParameterError(
            f"outliers must be a percentage like '30%' or a fraction, got {outliers!r}"
        ) from None
    if not (math.isfinite(x) and 0 < x < 100):
        raise _core.ParameterError(f"the outlier percentage must be in (0, 100), got {outliers!r}")
    return x


def outlier_count(n_in: int, percent: float) -> int:
    """``n_out = round(n_in · x / (100 − x))`` (halves rounded up), so that n_out / (n_in + n_out) ≈ x %."""
    return math.floor(n_in * percent / (100.0 - percent) + 0.5)


def _input_info(graph: PoseGraph) -> dict:
    entry = datasets.bundled(graph.source) if graph.source else None
    file_sha = None
    if graph.source and pathlib.Path(graph.source).is_file():
        file_sha = datasets.sha256(graph.source)
    return {
        "name": entry.name if entry else None,
        "path": str(pathlib.Path(graph.source).resolve()) if graph.source else None,
        "sha256": graph.sha256(),
        "file_sha256": file_sha,
    }


class _Draws:
    """All random draws, in the documented order, from one PCG64 generator."""

    def __init__(self, seed: int, n_poses: int, dim: int, sigma_xy: float, sigma_theta: float) -> None:
        self.rng = np.random.default_rng(seed)
        self.n = n_poses
        self.dim = dim
        self.sigma_xy = sigma_xy
        self.sigma_theta = sigma_theta

    def integer(self, lo: int, hi: int) -> int:
        """Uniform integer in [lo, hi] (both included)."""
        return int(self.rng.integers(lo, hi, endpoint=True))

    def measurement(self) -> np.ndarray:
        if self.dim == 2:
            u = self.rng.normal(size=3)
            return np.array([self.sigma_xy * u[0], self.sigma_xy * u[1], wrap(self.sigma_theta * u[2])])
        u = self.rng.normal(size=6)
        t = self.sigma_xy * u[:3]
        q = quat_from_rpy(self.sigma_theta * u[3], self.sigma_theta * u[4], self.sigma_theta * u[5])
        return np.concatenate([t, q])

    def reverse(self) -> bool:
        return bool(self.rng.random() < 0.5)

    def uniform(self, lo: float, hi: float, size: int) -> np.ndarray:
        """``size`` values uniform on [lo, hi): ``lo + (hi − lo) · rng.random(size)``."""
        return lo + (hi - lo) * self.rng.random(size)

    def random_pair(self) -> tuple[int, int]:
        """Two uniform positions in [1, N−1], ordered, an adjacent or equal pair bumped to j = i + 2
        (returns j = N when the bump leaves the graph: the caller redraws)."""
        a = self.integer(1, self.n - 1)
        b = self.integer(1, self.n - 1)
        i, j = (a, b) if a <= b else (b, a)
        if j - i < 2:
            j = i + 2
        return i, j


def _information_for(graph: PoseGraph, information: Any, lc: np.ndarray) -> tuple[Optional[np.ndarray], Any]:
    """``(matrix, recorded value)``; the matrix is ``None`` for ``"inlier"`` (one inlier loop closure's
    information per incident, drawn by :meth:`_Placement.incident_information`)."""
    d = 3 if graph.dim == 2 else 6
    if isinstance(information, str):
        mode = information.lower()
        if mode not in ("mean", "first", "inlier"):
            raise _core.ParameterError(
                f"information must be 'mean', 'first', 'inlier' or a {d}×{d} matrix, got {information!r}"
            )
        if not lc.any():
            raise _core.ParameterError(
                f"the graph has no loop closures, so information={mode!r} is undefined; pass a {d}×{d} matrix"
            )
        if mode == "inlier":
            return None, mode
        infos = graph.information[lc]
        if mode == "first" or np.all(infos == infos[0]):
            return infos[0].copy(), mode
        # element-wise mean with correctly rounded sums (math.fsum), symmetric by construction
        flat = infos.reshape(len(infos), -1)
        m = np.array([math.fsum(flat[:, k]) for k in range(flat.shape[1])]).reshape(d, d) / len(infos)
        return 0.5 * (m + m.T), mode
    m = np.asarray(information, dtype=np.float64)
    n_upper = d * (d + 1) // 2
    if m.shape == (n_upper,):  # upper triangle row by row (g2o order)
        full = np.zeros((d, d))
        full[np.triu_indices(d)] = m
        m = full + np.triu(full, 1).T
    if m.shape != (d, d):
        raise _core.ParameterError(
            f"information matrix must be {d}×{d} (or its {n_upper} upper-triangle values), "
            f"got shape {m.shape}"
        )
    if not np.all(np.isfinite(m)) or not np.allclose(m, m.T):
        raise _core.ParameterError("information matrix must be finite and symmetric")
    if np.linalg.eigvalsh(m).min() <= 0:
        raise _core.ParameterError("information matrix must be positive definite")
    return m, m.tolist()


def _free_pairs(n: int, used: set, max_gap: Optional[int] = None) -> int:
    """Valid pairs (1 ≤ i, i + 2 ≤ j ≤ N − 1, j − i ≤ max_gap) not in ``used``."""
    m = n - 1
    top = m - 1 if max_gap is None else min(max_gap, m - 1)
    total = sum(m - d for d in range(2, top + 1)) if top >= 2 else 0
    taken = sum(
        1 for i, j in used if i >= 1 and j <= m and j - i >= 2 and (max_gap is None or j - i <= max_gap)
    )
    return total - taken


def _chi2_at(poses: np.ndarray, i: np.ndarray, j: np.ndarray, z: np.ndarray, info: np.ndarray) -> np.ndarray:
    """χ² = eᵀΩe of the edges ``i[k] → j[k]`` (pose positions) with measurements ``z`` and information
    ``info`` (one d×d matrix for all, or one per edge) at the pose rows ``poses``, by the engine (a
    graph of just the poses involved)."""
    i = np.asarray(i, dtype=np.int64).reshape(-1)
    j = np.asarray(j, dtype=np.int64).reshape(-1)
    z = np.atleast_2d(np.asarray(z, dtype=np.float64))
    info = np.asarray(info, dtype=np.float64)
    if info.ndim == 2:
        info = np.repeat(info[None], len(i), axis=0)
    pos = np.unique(np.concatenate([i, j]))
    g = PoseGraph.from_arrays(poses[pos], i, j, z, info, ids=pos)
    return g.edge_chi2()


class _Placement:
    """The outliers placed so far and what every scheme needs to place more: the draws, the used pose
    pairs (positions, ordered), the graph size, the requested count, the options and the draw budget;
    for the schemes that test candidates against the clean graph (``risam``, ``aliasing``) its
    least-squares solution (pose rows in position order) and the χ² threshold."""

    def __init__(
        self,
        draws: _Draws,
        used: set,
        n_poses: int,
        n_req: int,
        scheme: str,
        options: dict,
        *,
        default_info: Optional[np.ndarray] = None,
        inlier_infos: Optional[np.ndarray] = None,
        solution: Optional[np.ndarray] = None,
        threshold: Optional[float] = None,
    ) -> None:
        self.draws = draws
        self.used = used
        self.n_poses = n_poses
        self.n_req = n_req
        self.scheme = scheme
        self.options = options
        #: the common information matrix (``None`` with ``information="inlier"`` and for ``risam``)
        self.default_info = default_info
        self.inlier_infos = inlier_infos
        self.solution = solution
        self.threshold = threshold
        self.budget = 1000 + 200 * n_req
        #: (i, j, measurement, incident), positions
        self.new: list[tuple[int, int, np.ndarray, int]] = []
        #: per entry of ``new``: its information matrix, ``None`` for the common one
        self.infos: list[Optional[np.ndarray]] = []

    def spend(self) -> None:
        self.budget -= 1
        if self.budget < 0:
            if self.threshold is not None:
                why = (
                    f"too few free pose pairs give outliers χ²-inconsistent with the clean solution at "
                    f"quantile {self.options['quantile']:g} for scheme {self.scheme!r}; lower quantile or "
                    "ask for fewer"
                )
            else:
                why = f"free pose pairs are too scarce for scheme {self.scheme!r}; ask for fewer"
            raise _core.ParameterError(f"could not place {self.n_req} outliers: {why}")

    def reverse(self) -> bool:
        """An incident's direction: a draw with ``random_direction``, else no draw and ``False``."""
        return self.draws.reverse() if self.options["random_direction"] else False

    def incident_information(self) -> Optional[np.ndarray]:
        """With ``information="inlier"``: the information of one inlier loop closure drawn uniformly
        (``integer(0, n_in − 1)``, in the cleaned input's edge order); otherwise no draw and ``None``
        (the common matrix)."""
        if self.inlier_infos is None:
            return None
        return self.inlier_infos[self.draws.integer(0, len(self.inlier_infos) - 1)].copy()

    def chi2(self, i, j, z, info: np.ndarray) -> np.ndarray:
        """χ² of candidate outliers ``i → j`` (positions) at the clean solution."""
        assert self.solution is not None
        return _chi2_at(self.solution, i, j, z, info)

    def add_incident(
        self,
        edges: list[tuple[int, int, np.ndarray]],
        incident: int,
        reverse: bool,
        info: Optional[np.ndarray] = None,
    ) -> None:
        for i, j, z in edges:
            self.used.add((i, j))
            if reverse:
                self.new.append((j, i, invert(z), incident))
            else:
                self.new.append((i, j, z, incident))
            self.infos.append(info)

    def random_outlier(self) -> tuple[int, int]:
        while True:
            self.spend()
            i, j = self.draws.random_pair()
            if j <= self.n_poses - 1 and (i, j) not in self.used:
                return i, j
