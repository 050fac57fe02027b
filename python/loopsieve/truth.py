"""Ground-truth trajectories for evaluation.

- :func:`truth` — the protocol's ground truth of a graph: the least-squares (``l2``) optimum of the
  cleaned graph, cached by the graph's sha256; for the Bicocca graphs (``bicocca``, ``bicocca-0.25``,
  ``bicocca-0.5``, ``bicocca-0.75``, ``bicocca-strict``: every dataset the manifest gives Bicocca's GPS
  track) the GPS track matched by timestamp, or the optimum of the strict-LC graph (``bicocca-strict``,
  the CPS paper's choice); optionally a dataset's own true poses (ring, ringcity, manhattan).
- :func:`load_trajectory` — a given trajectory file (g2o/TORO vertices or TUM), used as is.

A :class:`Truth` holds poses and the vertex ids they belong to, so that a subset (GPS) can be compared.
The cache folder is ``$LOOPSIEVE_CACHE`` if set, else ``~/.cache/loopsieve``.
"""

from __future__ import annotations

import json
import os
import pathlib
import tempfile
from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np

from . import _core, datasets
from ._files import write_text
from ._poses import quat_yaw, yaw_quat
from .graph import PathLike, PoseGraph, read

__all__ = [
    "CACHE_ENV",
    "SOURCES",
    "Truth",
    "cache_dir",
    "gps_truth",
    "load_trajectory",
    "truth",
]

CACHE_ENV = "LOOPSIEVE_CACHE"
SOURCES = ("default", "optimum", "strict", "groundtruth", "gps")
#: Bicocca's default GPS matching tolerance (seconds); GPS samples come every ~0.2–1.4 s.
GPS_TOLERANCE = 0.1
#: The manifest's Bicocca GPS track: the datasets it lists are the Bicocca graphs (GPS is their truth).
BICOCCA_GPS = "bicocca-gt-extended"


@dataclass
class Truth:
    """Ground-truth poses (rows as :attr:`PoseGraph.poses`) of the vertices ``ids``; ``stamps``: the
    times of the poses (seconds) when the trajectory has them (a TUM file), else ``None``."""

    poses: np.ndarray
    ids: np.ndarray
    kind: str
    description: str
    graph_sha256: Optional[str] = None
    meta: dict = field(default_factory=dict)
    stamps: Optional[np.ndarray] = None

    @property
    def dim(self) -> int:
        return 2 if self.poses.shape[1] == 3 else 3

    def __len__(self) -> int:
        return len(self.poses)

    def to_dict(self) -> dict:
        """A JSON description (no poses)."""
        return {
            "kind": self.kind,
            "description": self.description,
            "poses": len(self.poses),
            "graph_sha256": self.graph_sha256,
            **self.meta,
        }

    def to_tum(self, path: Optional[PathLike] = None, *, overwrite: bool = False) -> str:
        """The trajectory as TUM lines (``t x y z qx qy qz qw``; t = :attr:`stamps` when known, else the
        vertex id), written when ``path``."""
        lines = []
        times = self.ids.tolist() if self.stamps is None else self.stamps.tolist()
        for i, p in zip(times, self.poses):
            if self.dim == 2:
                xyz = (p[0], p[1], 0.0)
                q = yaw_quat(p[2])
            else:
                xyz, q = p[:3], p[3:]
            lines.append(" ".join(repr(float(v)) for v in (i, *xyz, *q)))
        text = "\n".join(lines) + "\n"
        if path is not None:
            write_text(path, text, overwrite)
        return text

    def __repr__(self) -> str:
        return f"<Truth {self.kind}: {len(self.poses)} {self.dim}D poses, {self.description}>"


def cache_dir() -> pathlib.Path:
    """``$LOOPSIEVE_CACHE`` or ``~/.cache/loopsieve`` (created on first use)."""
    env = os.environ.get(CACHE_ENV)
    return pathlib.Path(env).expanduser() if env else pathlib.Path.home() / ".cache" / "loopsieve"


# ---------------------------------------------------------------------------------------------- optimum
#: Iteration limit of the least-squares truth and of the injectors' clean solution (the solver's
#: default, 100, is too few for torus3d).
TRUTH_MAX_ITERATIONS = 1000


def _optimum(graph: PoseGraph, description: str, kind: str, cache: bool) -> Truth:
    """The l2 optimum of ``clean(graph)``, cached as ``truth-<sha256>.npz`` (sha256 of ``graph``)."""
    from .inject import clean
    from .optimize import optimize

    sha = graph.sha256()
    path = cache_dir() / f"truth-{sha}.npz"
    if cache and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                if meta.get("loopsieve_version") == _core.__version__:
                    return Truth(z["poses"], z["ids"], kind, description, sha, {**meta, "cached": True})
        except (OSError, ValueError, KeyError):
            pass  # unreadable or stale cache entry: recompute
    cleaned, removed = clean(graph)
    # converged, however long it takes (torus3d needs 124 iterations from its file's poses)
    r = optimize(cleaned, "l2", max_iterations=TRUTH_MAX_ITERATIONS)
    if not r.converged:
        raise _core.SolverError(f"the {description} did not converge: {r.termination}")
    meta = {
        "method": "l2",
        "cost": r.cost,
        "iterations": r.iterations,
        "removed_duplicates": removed,
        "loopsieve_version": _core.__version__,
    }
    poses, ids = r.graph.poses, r.graph.ids
    if cache:
        try:
            folder = cache_dir()
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".npz.tmp")
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, poses=poses, ids=ids, meta=np.array(json.dumps(meta)))
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache only costs time
    return Truth(poses, ids, kind, description, sha, {**meta, "cached": False})


# ---------------------------------------------------------------------------------------------- files
def load_trajectory(path: PathLike, *, dim: Optional[int] = None) -> Truth:
    """A trajectory file used as is: g2o/TORO (the vertices; a file without vertices is initialised
    from its edges) or TUM (``.tum``/``.txt``: ``t x y z qx qy qz qw``). A TUM trajectory keeps its
    times in :attr:`Truth.stamps`; its ids are the times when all are integers, else the rows 0, 1, …
    (:func:`loopsieve.evaluate` decides which to match by). ``dim=2`` turns a TUM trajectory into
    ``x y θ`` (yaw)."""
    path = pathlib.Path(path)
    if path.suffix.lower() in (".tum", ".txt", ".csv"):
        a = _core.read_tum(str(path))  # the engine's reader: quaternions normalised, w ≥ 0
        t = a[:, 0]
        ids = t.astype(np.int64) if np.all(t == np.round(t)) else np.arange(len(a), dtype=np.int64)
        q = a[:, 4:8]
        poses = a[:, 1:8]
        if dim == 2:
            yaw = quat_yaw(*q.T)
            poses = np.stack([a[:, 1], a[:, 2], yaw], axis=1)
        order = np.argsort(ids, kind="stable")
        return Truth(poses[order], ids[order], "file", str(path), meta={"file": str(path)}, stamps=t[order])
    g = read(path)
    return Truth(g.poses, g.ids, "file", str(path), g.sha256(), meta={"file": str(path)})


def gps_truth(
    timestamps: PathLike,
    gps: PathLike,
    *,
    tolerance: float = GPS_TOLERANCE,
    ids: Optional[np.ndarray] = None,
) -> Truth:
    """Matches each graph pose to the GPS sample nearest in time (within ``tolerance`` seconds).

    ``timestamps``: one time per pose (line k = pose ``ids[k]``, default ids 0, 1, …); ``gps``: CSV rows
    ``t, x, y, θ``. Poses without a sample within the tolerance are left out (the Truth holds the
    matched subset); a sample nearest to several poses is used for each of them."""
    t_pose = np.loadtxt(timestamps, dtype=np.float64, ndmin=1)
    g = np.loadtxt(gps, delimiter=",", dtype=np.float64, ndmin=2)
    if g.shape[1] != 4:
        raise _core.ParseError(f"{gps}: expected rows 't, x, y, theta', got {g.shape[1]} columns")
    g = g[np.argsort(g[:, 0], kind="stable")]
    ids = np.arange(len(t_pose), dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if len(ids) != len(t_pose):
        raise ValueError(f"{timestamps} has {len(t_pose)} timestamps for {len(ids)} poses")
    k = np.searchsorted(g[:, 0], t_pose)
    lo, hi = np.clip(k - 1, 0, len(g) - 1), np.clip(k, 0, len(g) - 1)
    pick = np.where(np.abs(g[lo, 0] - t_pose) <= np.abs(g[hi, 0] - t_pose), lo, hi)
    dt = np.abs(g[pick, 0] - t_pose)
    ok = dt <= tolerance
    if not ok.any():
        raise ValueError(f"no pose has a GPS sample within {tolerance} s")
    return Truth(
        g[pick[ok], 1:4].copy(),
        ids[ok],
        "gps",
        f"GPS track {pathlib.Path(gps).name} matched by timestamp (|Δt| ≤ {tolerance} s)",
        meta={
            "tolerance_s": tolerance,
            "matched": int(ok.sum()),
            "poses_total": len(t_pose),
            "max_dt_s": float(dt[ok].max()),
            "median_dt_s": float(np.median(dt[ok])),
        },
    )


# ---------------------------------------------------------------------------------------------- truth()
def _dataset_of(graph_or_name: Union[PoseGraph, str, os.PathLike]) -> Optional[datasets.Dataset]:
    if isinstance(graph_or_name, PoseGraph):
        return datasets.bundled(graph_or_name.source) if graph_or_name.source else None
    try:
        return datasets.bundled(datasets.resolve(graph_or_name))
    except (FileNotFoundError, KeyError):
        return None


def _is_bicocca(entry: Optional[datasets.Dataset]) -> bool:
    """Whether ``entry`` is one of the bundled Bicocca graphs: a dataset that the manifest's Bicocca GPS
    track (:data:`BICOCCA_GPS`) lists, i.e. bicocca at every bundled loop-closure threshold."""
    if entry is None:
        return False
    try:
        return entry.name in datasets.get_groundtruth(BICOCCA_GPS).datasets
    except (KeyError, FileNotFoundError):  # a data folder without it ($LOOPSIEVE_DATA)
        return False


def default_source(graph_or_name: Union[PoseGraph, str, os.PathLike]) -> str:
    """The truth a graph is scored against by default: ``gps`` for the bundled Bicocca graphs (their
    GPS track; real outliers are judged against the real trajectory), ``optimum`` for every other."""
    return "gps" if _is_bicocca(_dataset_of(graph_or_name)) else "optimum"


def truth(
    graph_or_name: Union[PoseGraph, str, os.PathLike],
    *,
    source: str = "default",
    cache: bool = True,
    gps_tolerance: float = GPS_TOLERANCE,
) -> Truth:
    """The ground truth of a graph (a :class:`PoseGraph`, a bundled name or a graph file).

    ``source``:

    - ``default``: ``gps`` for the Bicocca graphs (bicocca, bicocca-0.25, bicocca-0.5, bicocca-0.75,
      bicocca-strict: real outliers are scored against the real trajectory), else ``optimum``
      (:func:`default_source`);
    - ``optimum``: the least-squares optimum of the cleaned graph (``clean`` then ``optimize(l2)``),
      cached by the graph's sha256 in :func:`cache_dir` (``cache=False`` recomputes and stores nothing);
    - ``strict``: the optimum of ``bicocca-strict`` (bicocca's 23 strictest loop closures);
    - ``groundtruth``: the dataset's true poses from the manifest (ring, ringcity: the noise-free graph;
      manhattan, m3500: the grid poses; bicocca: ``gps``);
    - ``gps``: Bicocca's GPS track matched to the poses by timestamp (within ``gps_tolerance`` s).

    A graph with injected outliers has the wrong optimum: pass the clean graph (``Labels.input_graph()``).
    """
    source = source.lower()
    if source not in SOURCES:
        raise _core.ParameterError(f"unknown truth source {source!r}; choose one of {', '.join(SOURCES)}")
    entry = _dataset_of(graph_or_name)
    name = entry.name if entry else None
    is_bicocca = _is_bicocca(entry)
    if source == "default":
        source = default_source(graph_or_name)
    if source == "strict":
        if not is_bicocca:
            raise _core.ParameterError("source='strict' is only defined for bicocca (its strict-LC graph)")
        strict = read("bicocca-strict")
        t = _optimum(
            strict, "least-squares optimum of bicocca-strict (23 strict loop closures)", "strict", cache
        )
        t.meta["dataset"] = "bicocca-strict"
        return t
    if source == "gps" or (source == "groundtruth" and is_bicocca):
        if not is_bicocca:
            raise _core.ParameterError("source='gps' is only defined for bicocca")
        return gps_truth(entry.timestamps_path, entry.groundtruth_path, tolerance=gps_tolerance)
    if source == "groundtruth":
        if entry is None or entry.groundtruth_path is None:
            raise _core.ParameterError(
                f"{name or 'this graph'} has no true poses in the manifest; use source='optimum'"
            )
        gt = next((g for g in datasets.groundtruths() if g.path == entry.groundtruth_path), None)
        path = entry.groundtruth_path
        if gt is not None and gt.kind == "poses":
            poses = np.loadtxt(path, dtype=np.float64, ndmin=2)
            return Truth(
                poses, np.arange(len(poses), dtype=np.int64), "groundtruth", f"true poses {path.name}"
            )
        t = load_trajectory(path)
        t.kind, t.description = "groundtruth", f"true poses {path.name}"
        return t
    graph = graph_or_name if isinstance(graph_or_name, PoseGraph) else read(graph_or_name)
    label = name or (graph.source and pathlib.Path(graph.source).name) or "the graph"
    t = _optimum(graph, f"least-squares optimum of the cleaned {label}", "optimum", cache)
    if name:
        t.meta["dataset"] = name
    return t
