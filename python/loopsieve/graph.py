"""The pose graph as numpy arrays, backed by the Rust engine.

2D poses are rows ``x y θ`` (metres, radians); 3D poses are rows ``x y z qx qy qz qw``
(metres, unit quaternion with w last). Vertex ids are kept as given (any integers: gaps, an
offset, negative ids); edges name their endpoints by vertex id.

Every edge has a *role* (:data:`ROLES`): ``odometry``, ``loop_closure``, ``known_inlier`` or ``prior``.
Readers assign them by one rule that does not depend on the ids being 0…N−1: an edge from a vertex to
the next one in ascending id order is odometry, an edge of one vertex (``from == to``: g2o's prior
tags) a prior, every other edge a loop closure. ``from_arrays(roles=…)`` and
:meth:`PoseGraph.with_roles` set them explicitly; a ``known_inlier`` is kept Gaussian like odometry
and never judged, and so is a ``prior`` (its measurement is the vertex's absolute pose; without
``FIX`` vertices the priors fix the gauge). A prior is always an edge of one vertex.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
from typing import Optional, Union

import numpy as np

from . import _core, datasets
from ._files import writable, write_text

PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["ORIGINS", "ROLES", "PoseGraph", "format_for", "read"]

#: Edge roles, in the order of their codes (0, 1, 2, 3).
ROLES = ("odometry", "loop_closure", "known_inlier", "prior")

#: Where an edge came from, in the order of :attr:`PoseGraph.origin_codes`: a plain edge, g2o's pose
#: prior (``EDGE_PRIOR_SE2``, ``EDGE_SE3_PRIOR``), position prior (``EDGE_PRIOR_SE2_XY``,
#: ``EDGE_SE3_XYZ_PRIOR``), Vertigo's switchable edge or max-mixture edge.
ORIGINS = ("plain", "pose_prior", "position_prior", "switchable", "max_mixture")


def _as_ids(values, what: str) -> np.ndarray:
    """Vertex ids as int64, refusing what a cast would change silently (fractions, NaN, values
    outside int64 such as uint64 keys ≥ 2⁶³)."""
    a = np.asarray(values)
    if a.dtype == np.int64:
        return a
    if a.size == 0:
        return a.astype(np.int64)
    if a.dtype.kind == "b" or a.dtype.kind not in "iuf":
        raise _core.GraphError(f"{what} must be integer vertex ids, got an array of {a.dtype}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a) & (a == np.round(a))):
        k = int(np.flatnonzero(~(np.isfinite(a) & (a == np.round(a))))[0])
        raise _core.GraphError(f"{what}[{k}] = {float(a.flat[k])!r} is not an integer vertex id")
    lo, hi = np.iinfo(np.int64).min, np.iinfo(np.int64).max
    too_big_u = a.dtype.kind == "u" and a.max() > hi
    too_big_f = a.dtype.kind == "f" and (a.min() < lo or a.max() >= 2.0**63)
    if too_big_u or too_big_f:
        raise _core.GraphError(f"{what} holds ids outside the signed 64-bit range (e.g. uint64 keys ≥ 2^63)")
    return a.astype(np.int64)


def _role_codes(roles, num_edges: int) -> np.ndarray:
    """Role names (or codes 0–3) → uint8 codes, checked."""
    arr = np.asarray(roles)
    if arr.shape != (num_edges,):
        raise _core.GraphError(f"roles must have one entry per edge ({num_edges}), got shape {arr.shape}")
    if arr.dtype.kind in "US":
        codes = np.full(num_edges, 255, dtype=np.uint8)
        for c, name in enumerate(ROLES):
            codes[arr == name] = c
        bad = np.flatnonzero(codes == 255)
        if len(bad):
            raise _core.GraphError(
                f"edge {int(bad[0])}: role {str(arr[bad[0]])!r} is not one of {', '.join(ROLES)}"
            )
        return codes
    if arr.dtype.kind not in "iu" or (num_edges and (arr.min() < 0 or arr.max() >= len(ROLES))):
        raise _core.GraphError(f"roles must be names ({', '.join(ROLES)}) or codes 0–{len(ROLES) - 1}")
    return np.ascontiguousarray(arr, dtype=np.uint8)


def format_for(path: PathLike, explicit: Optional[str] = None) -> str:
    """The file format for ``path``: ``explicit`` if given, ``toro`` for ``.graph``, else ``g2o``."""
    if explicit:
        return explicit.lower()
    return "toro" if pathlib.Path(path).suffix.lower() == ".graph" else "g2o"


class PoseGraph:
    """A 2D or 3D pose graph. Arrays are copies: changing them does not change the graph."""

    def __init__(
        self,
        core: _core.Graph,
        *,
        source: Optional[str] = None,
        warnings: tuple[str, ...] = (),
        initialized: bool = False,
    ) -> None:
        self._core = core
        self.source = source
        self.warnings = tuple(warnings)
        #: True when the file had no vertices and poses come from composing the edges.
        self.initialized = initialized

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        poses: np.ndarray,
        edge_from: np.ndarray,
        edge_to: np.ndarray,
        measurements: np.ndarray,
        information: np.ndarray,
        *,
        ids: Optional[np.ndarray] = None,
        fixed: Optional[np.ndarray] = None,
        roles: Optional[np.ndarray] = None,
    ) -> PoseGraph:
        """Builds a graph from arrays (the dimension follows from the pose width, 3 or 7).

        ``ids``: vertex ids, any distinct integers in any order (default 0…N−1); ``edge_from`` /
        ``edge_to`` name them; an edge with ``edge_from == edge_to`` is a prior (its measurement the
        vertex's absolute pose; an identity rotation with zero rotational information rows and columns
        makes it a position prior). ``roles``: one per edge, names of :data:`ROLES` or codes 0–3;
        default: the readers' rule (odometry between vertices consecutive in ascending id order, prior
        for an edge of one vertex)."""
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] not in (3, 7):
            raise _core.GraphError(f"poses must be (N, 3) for 2D or (N, 7) for 3D, got shape {poses.shape}")
        dim = 2 if poses.shape[1] == 3 else 3
        ids = np.arange(len(poses), dtype=np.int64) if ids is None else _as_ids(ids, "ids")
        fixed = np.zeros(0, dtype=np.int64) if fixed is None else _as_ids(fixed, "fixed")
        core = _core.Graph.from_arrays(
            dim,
            np.ascontiguousarray(ids),
            poses,
            np.ascontiguousarray(_as_ids(edge_from, "edge_from")),
            np.ascontiguousarray(_as_ids(edge_to, "edge_to")),
            np.ascontiguousarray(measurements, dtype=np.float64),
            np.ascontiguousarray(information, dtype=np.float64),
            np.ascontiguousarray(fixed),
            None if roles is None else _role_codes(roles, len(np.asarray(edge_from))),
        )
        return cls(core)

    @classmethod
    def from_matrices(
        cls,
        poses: np.ndarray,
        edge_from: np.ndarray,
        edge_to: np.ndarray,
        transforms: np.ndarray,
        information: np.ndarray,
        *,
        ids: Optional[np.ndarray] = None,
        fixed: Optional[np.ndarray] = None,
        roles: Optional[np.ndarray] = None,
        rotation_tolerance: float = 1e-6,
    ) -> PoseGraph:
        """:meth:`from_arrays` with homogeneous matrices: ``poses`` (N, 4, 4) world-from-vertex (3D) or
        (N, 3, 3) (2D), ``transforms`` (E, 4, 4) / (E, 3, 3): edge k's measurement, the pose of
        ``edge_to[k]`` in the frame of ``edge_from[k]`` (``poses[from]⁻¹ · poses[to]`` when consistent).
        ``information`` is in loopsieve's tangent order (translation first, docs/conventions.md).

        Every rotation block is checked: orthonormal within ``rotation_tolerance`` (max |RᵀR − I|),
        det +1, last row ``0 … 0 1``; otherwise a :class:`GraphError` names ``poses[k]`` or
        ``transforms[k]``."""
        from ._poses import from_matrices

        rows = from_matrices(poses, "poses", rotation_tolerance)
        z = from_matrices(transforms, "transforms", rotation_tolerance)
        if len(z) and z.shape[1] != rows.shape[1]:
            raise _core.GraphError(
                f"poses are {'2D (3×3)' if rows.shape[1] == 3 else '3D (4×4)'} but transforms are "
                f"{'2D (3×3)' if z.shape[1] == 3 else '3D (4×4)'}; give both of one dimension"
            )
        if not len(z):
            z = np.zeros((0, rows.shape[1]))
        return cls.from_arrays(rows, edge_from, edge_to, z, information, ids=ids, fixed=fixed, roles=roles)

    def with_poses(self, poses: np.ndarray) -> PoseGraph:
        """A copy of this graph with other poses (same layout as :attr:`poses`)."""
        core = self._core.with_poses(np.ascontiguousarray(poses, dtype=np.float64))
        return PoseGraph(core, source=self.source)

    def with_roles(self, roles) -> PoseGraph:
        """A copy of this graph with other edge roles (names of :data:`ROLES` or codes 0–3, one per
        edge; ``prior`` exactly for the edges of one vertex)."""
        core = self._core.with_roles(_role_codes(roles, self.num_edges))
        return PoseGraph(core, source=self.source)

    def with_edges(self, keep, poses: Optional[np.ndarray] = None) -> PoseGraph:
        """A copy with only the edges where the boolean mask ``keep`` (one per edge) is true, roles,
        ids and fixed vertices kept; ``poses``: other poses (default: this graph's)."""
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (self.num_edges,):
            raise _core.GraphError(f"keep needs one bool per edge ({self.num_edges}), got shape {keep.shape}")
        return PoseGraph.from_arrays(
            self.poses if poses is None else poses,
            self.edge_from[keep],
            self.edge_to[keep],
            self.measurements[keep],
            self.information[keep],
            ids=self.ids,
            fixed=self.fixed,
            roles=self.role_codes[keep],
        )

    def with_information(self, information: np.ndarray) -> PoseGraph:
        """A copy with other information matrices (same layout as :attr:`information`, one D×D
        matrix per edge), poses, ids, fixed vertices and roles kept — e.g. ``g.with_information(
        g.information * 0.1)``: covariances ten times looser."""
        return PoseGraph.from_arrays(
            self.poses,
            self.edge_from,
            self.edge_to,
            self.measurements,
            information,
            ids=self.ids,
            fixed=self.fixed,
            roles=self.role_codes,
        )

    def prefix(self, n: int) -> PoseGraph:
        """The first ``n`` poses (ascending id order) and the edges among them, roles kept: the graph
        a robot has built when pose ``n − 1`` arrives."""
        if not 1 <= n <= self.num_poses:
            raise _core.GraphError(f"prefix needs 1 ≤ n ≤ {self.num_poses} poses, got {n}")
        f, t = self.edge_index
        keep = (f < n) & (t < n)
        return PoseGraph.from_arrays(
            self.poses[:n],
            self.edge_from[keep],
            self.edge_to[keep],
            self.measurements[keep],
            self.information[keep],
            ids=self.ids[:n],
            fixed=self.fixed[np.isin(self.fixed, self.ids[:n])],
            roles=self.role_codes[keep],
        )

    def reinitialized(self) -> PoseGraph:
        """A copy whose poses are recomputed from the edges (odometry first, loop closures only to
        bridge a broken odometry chain)."""
        core, _, _ = self._core.initialized()
        return PoseGraph(core, source=self.source, initialized=True)

    # ------------------------------------------------------------------ arrays
    @property
    def dim(self) -> int:
        """2 or 3."""
        return self._core.dim

    @property
    def num_poses(self) -> int:
        return self._core.num_poses

    @property
    def num_edges(self) -> int:
        return self._core.num_edges

    @property
    def ids(self) -> np.ndarray:
        """Vertex ids, ascending; row k of :attr:`poses` is vertex ``ids[k]``."""
        return self._core.ids()

    @property
    def poses(self) -> np.ndarray:
        return self._core.poses()

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) or (N, 3) positions."""
        p = self.poses
        return p[:, :2] if self.dim == 2 else p[:, :3]

    @property
    def edge_from(self) -> np.ndarray:
        return self._core.edges()[0]

    @property
    def edge_to(self) -> np.ndarray:
        return self._core.edges()[1]

    @property
    def edge_index(self) -> tuple[np.ndarray, np.ndarray]:
        """``(from, to)`` of every edge as row indices into :attr:`poses` (not vertex ids)."""
        return self._core.edge_indices()

    @property
    def measurements(self) -> np.ndarray:
        """(E, 3) or (E, 7): the pose of ``to`` in the frame of ``from``."""
        return self._core.measurements()

    @property
    def information(self) -> np.ndarray:
        """(E, 3, 3) or (E, 6, 6) information matrices (tangent order: translation, then rotation)."""
        return self._core.information()

    def matrices(self) -> np.ndarray:
        """The poses as homogeneous matrices, (N, 3, 3) in 2D or (N, 4, 4) in 3D (world from vertex; row
        order of :attr:`ids`). ``result.graph.matrices()`` gives an optimum's poses."""
        from ._poses import to_matrices

        return to_matrices(self.poses)

    def measurement_matrices(self) -> np.ndarray:
        """The edges' measurements as homogeneous matrices, (E, 3, 3) or (E, 4, 4)."""
        from ._poses import to_matrices

        return to_matrices(self.measurements)

    @property
    def fixed(self) -> np.ndarray:
        """Ids of vertices marked ``FIX`` in the file (the solver anchors them; without them the first
        vertex, unless the graph has priors, which then fix the gauge)."""
        return self._core.fixed()

    @property
    def role_codes(self) -> np.ndarray:
        """Per edge its role's code: 0 odometry, 1 loop closure, 2 known inlier, 3 prior (see
        :data:`ROLES`)."""
        return self._core.roles()

    @property
    def roles(self) -> np.ndarray:
        """Per edge its role's name (``odometry``, ``loop_closure``, ``known_inlier``, ``prior``)."""
        return np.asarray(ROLES)[self.role_codes]

    @property
    def is_odometry(self) -> np.ndarray:
        """Boolean mask over edges: role ``odometry``."""
        return self.role_codes == 0

    @property
    def is_loop_closure(self) -> np.ndarray:
        """Boolean mask over edges: role ``loop_closure`` (what the robust methods judge)."""
        return self.role_codes == 1

    @property
    def is_known_inlier(self) -> np.ndarray:
        return self.role_codes == 2

    @property
    def is_prior(self) -> np.ndarray:
        """Boolean mask over edges: role ``prior`` (an edge of one vertex: its absolute pose)."""
        return self.role_codes == 3

    @property
    def num_loop_closures(self) -> int:
        return int(self.is_loop_closure.sum())

    @property
    def num_priors(self) -> int:
        return int(self.is_prior.sum())

    @property
    def origin_codes(self) -> np.ndarray:
        """Per edge the code of its origin (see :data:`ORIGINS`): what the file's line was."""
        return self._core.origins()

    @property
    def origins(self) -> np.ndarray:
        """Per edge its origin's name (``plain``, ``pose_prior``, ``position_prior``, ``switchable``,
        ``max_mixture``)."""
        return np.asarray(ORIGINS)[self.origin_codes]

    def vertigo(self) -> dict:
        """Vertigo's per-edge values as read: ``switch`` (the switch vertex's id, −1 for an edge without
        one), ``switch_initial`` (the ``VERTEX_SWITCH`` value), ``switch_prior_mean`` and
        ``switch_prior_information`` (its ``EDGE_SWITCH_PRIOR``, 1/σ²), ``maxmix_weight`` (an
        ``EDGE_SE2_MAXMIX`` edge's null-hypothesis weight); NaN where an edge has no such value. Graphs
        rebuilt from arrays (``from_arrays``, ``inject``, ``clean``) no longer carry them."""
        ids, values = self._core.vertigo()
        return {
            "switch": ids,
            "switch_initial": values[:, 0],
            "switch_prior_mean": values[:, 1],
            "switch_prior_information": values[:, 2],
            "maxmix_weight": values[:, 3],
        }

    @property
    def extent(self) -> float:
        """Diagonal of the positions' bounding box, in metres."""
        p = self.positions
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) if len(p) else 0.0

    def odometry_segments(self) -> int:
        """Number of maximal runs of vertices (ascending id order) joined by odometry edges from each
        vertex to the next (0 for an empty graph)."""
        ids = self.ids
        if len(ids) == 0:
            return 0
        fi, ti = self.edge_index
        step = self.is_odometry & (ti == fi + 1)
        joined = np.zeros(len(ids) - 1, dtype=bool)
        joined[fi[step]] = True
        return 1 + int(np.count_nonzero(~joined))

    def cost(self) -> float:
        """χ² cost Σ eᵀΩe at the current poses (g2o's convention; GTSAM's error is half of it)."""
        return self._core.cost()

    def edge_chi2(self) -> np.ndarray:
        """Per edge eᵀΩe at the current poses (unweighted), in file order; sums to :meth:`cost`."""
        return self._core.edge_chi2()

    # ------------------------------------------------------------------ output
    def to_string(self, format: str = "g2o") -> str:
        return self._core.to_string(format)

    def write(self, path: PathLike, format: Optional[str] = None, *, overwrite: bool = False) -> pathlib.Path:
        """Writes the graph (g2o or TORO, by ``format`` or the extension). An existing file is only
        replaced with ``overwrite=True``."""
        from ._files import holding

        path = writable(path, overwrite)
        if holding():  # inside `together()`: held with the command's other outputs
            write_text(path, self.to_string(format_for(path, format)), overwrite)
        else:
            self._core.write(str(path), format_for(path, format))
        return path

    def to_tum(self, path: Optional[PathLike] = None, timestamps=None, *, overwrite: bool = False) -> str:
        """The trajectory in TUM format (``t x y z qx qy qz qw``), which evo reads. ``timestamps``: one
        time (seconds) per pose in the order of :attr:`ids` (:func:`loopsieve.timestamps.read_timestamps`
        reads a file of them); default t = the vertex id. Written to ``path`` when given."""
        text = self._core.tum(None if timestamps is None else [float(t) for t in timestamps])
        if path is not None:
            write_text(path, text, overwrite)
        return text

    def sha256(self) -> str:
        """Hash of the graph's canonical g2o text (identical graphs hash identically)."""
        return hashlib.sha256(self.to_string("g2o").encode()).hexdigest()

    def summary(self) -> dict:
        return {
            "source": self.source,
            "dimension": self.dim,
            "poses": self.num_poses,
            "edges": self.num_edges,
            "odometry": int(self.is_odometry.sum()),
            "loop_closures": self.num_loop_closures,
            "known_inliers": int(self.is_known_inlier.sum()),
            "priors": self.num_priors,
            "switchable_edges": int((self.origin_codes == 3).sum()),
            "max_mixture_edges": int((self.origin_codes == 4).sum()),
            "fixed": self.fixed.tolist(),
            "initialized_from_edges": self.initialized,
            "odometry_segments": self.odometry_segments(),
            "extent_m": self.extent,
            "cost": self.cost(),
        }

    def __repr__(self) -> str:
        src = f" from {self.source}" if self.source else ""
        priors = f", {self.num_priors} priors" if self.num_priors else ""
        return (
            f"<PoseGraph {self.dim}D{src}: {self.num_poses} poses, {self.num_edges} edges "
            f"({self.num_loop_closures} loop closures{priors})>"
        )


#: The reader's warning for a last line that ends in a number without a newline.
CUT_SHORT = "the file ends without a newline after a number"


def read(
    path_or_name: PathLike,
    *,
    format: Optional[str] = None,
    skip_unknown: bool = False,
    repair_information: Optional[bool] = None,
) -> PoseGraph:
    """Reads a g2o or TORO file, or a bundled dataset by name (see ``loopsieve datasets``).

    ``skip_unknown`` turns unknown line tags from errors into warnings (kept in ``graph.warnings``).
    ``repair_information`` replaces information matrices that are not positive definite by their
    diagonals (with a warning) instead of failing; by default only for bundled files whose manifest
    asks for it (cubicle). Files without vertices (edges only) are initialised by composing the edges.
    """
    path = datasets.resolve(path_or_name)
    entry = datasets.bundled(path)
    if repair_information is None:
        repair_information = bool(entry and entry.repair_information)
    core, warnings, initialized = _core.Graph.read(str(path), format, skip_unknown, repair_information)
    if entry is not None and any(CUT_SHORT in w for w in warnings) and datasets.verify(entry.name):
        # a bundled file whose bytes match its manifest's sha256 is whole, newline or not
        warnings = [w for w in warnings if CUT_SHORT not in w]
    return PoseGraph(core, source=str(path), warnings=tuple(warnings), initialized=initialized)
