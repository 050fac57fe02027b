"""Cleaning pose graphs and injecting labelled synthetic outlier loop closures.

The protocol is that of the CPS paper and its supplement (``docs/evaluation.md`` has the full
specification, including the exact order of the random draws)::

    import loopsieve as ls
    g, removed = ls.clean(ls.read("manhattan"))            # 145 duplicate pose pairs removed
    bad, labels = ls.inject(ls.read("manhattan"), scheme="mixed", outliers="30%", seed=1)
    ls.write_injected(bad, labels, "m.g2o")                # m.g2o and m.labels.json

Every random number comes from one ``numpy.random.default_rng(seed)`` (PCG64) in a fixed order, so the
same seed and parameters give the same file on any machine with the same numpy stream (numpy keeps the
PCG64 stream and the ``integers``/``normal``/``random`` algorithms of ``Generator`` stable; the numpy
version is recorded in the labels).
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
import secrets
from dataclasses import dataclass, field
from typing import Any, Optional, Union

import numpy as np

from . import _core, datasets
from ._files import writable, write_text
from .graph import PathLike, PoseGraph

__all__ = [
    "SCHEMES",
    "Labels",
    "LabelsError",
    "clean",
    "edges_sha256",
    "inject",
    "labels_path_for",
    "outlier_count",
    "parse_outliers",
    "write_injected",
]

SCHEMES = ("random", "local", "group", "mixed")
LABELS_FORMAT = "loopsieve-labels/1"
GENERATOR = "numpy.random.default_rng (PCG64)"
#: Draws of one edge of a mixed incident before the edge is dropped (all candidate pairs were taken).
MIXED_EDGE_TRIES = 100


class LabelsError(_core.LoopsieveError):
    """Labels that do not belong to the graph they are used with (a ``ValueError``)."""


# ---------------------------------------------------------------------------------------------- helpers
def _pair_key(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a <= b else (b, a)


def edges_sha256(graph: PoseGraph) -> str:
    """Hash of the graph's edge lines in canonical g2o text: identical for a graph and its optimised
    copy (same edges, other poses)."""
    text = graph.to_string("g2o")
    h = hashlib.sha256()
    for line in text.splitlines():
        if line.startswith("EDGE"):
            h.update(line.encode())
            h.update(b"\n")
    return h.hexdigest()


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


def clean(graph: PoseGraph, *, directed: bool = False) -> tuple[PoseGraph, int]:
    """Removes edges that repeat a pose pair, keeping the first; returns ``(graph, n_removed)``.

    A pair is unordered by default — ``i → j`` and a later ``j → i`` are two measurements of the same
    pair and the later one is removed (the bundled graphs have no reversed repeats, so this only matters
    for other files); ``directed=True`` treats only identical ``(from, to)`` as repeats. Edge order,
    poses, ids and ``FIX`` vertices are kept.
    """
    f, t = graph.edge_from, graph.edge_to
    seen: set[tuple[int, int]] = set()
    keep = np.ones(len(f), dtype=bool)
    for k, (a, b) in enumerate(zip(f.tolist(), t.tolist())):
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


def labels_path_for(graph_path: PathLike) -> pathlib.Path:
    """``OUT.g2o`` → ``OUT.labels.json`` (next to the graph)."""
    p = pathlib.Path(graph_path)
    return p.with_name(p.stem + ".labels.json") if p.suffix else p.with_name(p.name + ".labels.json")


# ---------------------------------------------------------------------------------------------- measurements
def _quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion ``x y z w`` (w ≥ 0) of R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _wrap(a: float) -> float:
    w = math.remainder(a, 2 * math.pi)
    return math.pi if w == -math.pi else w


def _invert(z: np.ndarray) -> np.ndarray:
    """The inverse of a measurement row (the same constraint read from the other end)."""
    if len(z) == 3:
        c, s = math.cos(z[2]), math.sin(z[2])
        return np.array([-(c * z[0] + s * z[1]), -(-s * z[0] + c * z[1]), _wrap(-z[2])])
    x, y, zz, w = z[3:]
    q = np.array([-x, -y, -zz, w])
    r = np.array(
        [
            [1 - 2 * (y * y + zz * zz), 2 * (x * y - zz * w), 2 * (x * zz + y * w)],
            [2 * (x * y + zz * w), 1 - 2 * (x * x + zz * zz), 2 * (y * zz - x * w)],
            [2 * (x * zz - y * w), 2 * (y * zz + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = -r.T @ z[:3]
    if q[3] < 0:
        q = -q
    return np.concatenate([t, q])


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
            return np.array([self.sigma_xy * u[0], self.sigma_xy * u[1], _wrap(self.sigma_theta * u[2])])
        u = self.rng.normal(size=6)
        t = self.sigma_xy * u[:3]
        q = _quat_from_rpy(self.sigma_theta * u[3], self.sigma_theta * u[4], self.sigma_theta * u[5])
        return np.concatenate([t, q])

    def reverse(self) -> bool:
        return bool(self.rng.random() < 0.5)

    def random_pair(self) -> tuple[int, int]:
        """Two uniform positions in [1, N−1], ordered, an adjacent or equal pair bumped to j = i + 2
        (returns j = N when the bump leaves the graph: the caller redraws)."""
        a = self.integer(1, self.n - 1)
        b = self.integer(1, self.n - 1)
        i, j = (a, b) if a <= b else (b, a)
        if j - i < 2:
            j = i + 2
        return i, j


# ---------------------------------------------------------------------------------------------- labels
@dataclass
class Labels:
    """Which loop closures of an injected graph are inliers and which are outliers.

    ``inliers`` / ``outliers`` are lists of ``{"from", "to", "index"}`` (file ids, edge index in the
    output graph; outliers also carry ``"incident"``, the group / aliasing incident they belong to).
    Written as ``OUT.labels.json`` by :func:`write_injected` and the CLI.
    """

    scheme: str
    seed: int
    params: dict
    n_in: int
    n_out: int
    n_requested: int
    n_removed_duplicates: int
    inliers: list
    outliers: list
    input: dict
    output: dict
    information: list
    loopsieve_version: str = _core.__version__
    numpy_version: str = np.__version__
    generator: str = GENERATOR
    format: str = LABELS_FORMAT
    extra: dict = field(default_factory=dict)

    # ---------------------------------------------------------------- views
    @property
    def outlier_indices(self) -> np.ndarray:
        return np.array([e["index"] for e in self.outliers], dtype=np.int64)

    @property
    def inlier_indices(self) -> np.ndarray:
        return np.array([e["index"] for e in self.inliers], dtype=np.int64)

    def is_outlier(self, num_edges: Optional[int] = None) -> np.ndarray:
        """Boolean mask over all edges of the labelled graph (odometry edges are False)."""
        n = int(self.output["edges"] if num_edges is None else num_edges)
        mask = np.zeros(n, dtype=bool)
        mask[self.outlier_indices] = True
        return mask

    def loop_closure_mask(self, num_edges: Optional[int] = None) -> np.ndarray:
        n = int(self.output["edges"] if num_edges is None else num_edges)
        mask = np.zeros(n, dtype=bool)
        mask[self.outlier_indices] = True
        mask[self.inlier_indices] = True
        return mask

    # ---------------------------------------------------------------- checks
    def check(self, graph: PoseGraph, *, exact: bool = False) -> None:
        """Raises :class:`LabelsError` unless these labels describe ``graph``'s edges: same edge count,
        every labelled edge at its index with its endpoints, every loop closure labelled, and the same
        edge lines (:func:`edges_sha256`; poses may differ, so an optimised copy passes).
        ``exact=True`` also requires the graph's sha256 to be the injected graph's."""
        where = f" ({graph.source})" if graph.source else ""
        n = int(self.output["edges"])
        if graph.num_edges != n:
            raise LabelsError(
                f"labels are for a graph with {n} edges, this graph{where} has {graph.num_edges}"
            )
        f, t = graph.edge_from, graph.edge_to
        for kind, entries in (("inlier", self.inliers), ("outlier", self.outliers)):
            for e in entries:
                k = int(e["index"])
                if not 0 <= k < n or int(f[k]) != int(e["from"]) or int(t[k]) != int(e["to"]):
                    got = f"{int(f[k])} → {int(t[k])}" if 0 <= k < n else "no such edge"
                    raise LabelsError(
                        f"labelled {kind} edge {k} is {e['from']} → {e['to']}, the graph{where} has {got}"
                    )
        lc = np.flatnonzero(graph.is_loop_closure)
        labelled = np.sort(np.concatenate([self.inlier_indices, self.outlier_indices]))
        if len(lc) != len(labelled) or not np.array_equal(lc, labelled):
            raise LabelsError(
                f"the graph{where} has {len(lc)} loop closures, the labels name {len(labelled)} other edges"
            )
        want = self.output.get("edges_sha256")
        if want and edges_sha256(graph) != want:
            raise LabelsError(f"the graph{where} has the labelled endpoints but other measurements")
        if exact and graph.sha256() != self.output["sha256"]:
            raise LabelsError(f"the graph{where} is not the injected graph (sha256 differs)")

    # ---------------------------------------------------------------- io
    def to_dict(self) -> dict:
        return {
            "format": self.format,
            "loopsieve_version": self.loopsieve_version,
            "generator": self.generator,
            "numpy_version": self.numpy_version,
            "scheme": self.scheme,
            "seed": self.seed,
            "params": self.params,
            "n_in": self.n_in,
            "n_out": self.n_out,
            "n_requested": self.n_requested,
            "n_removed_duplicates": self.n_removed_duplicates,
            "input": self.input,
            "output": self.output,
            "information": self.information,
            **self.extra,
            "inliers": self.inliers,
            "outliers": self.outliers,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Labels:
        if d.get("format") != LABELS_FORMAT:
            raise LabelsError(
                f"not a loopsieve labels file (format {d.get('format')!r}, want {LABELS_FORMAT!r})"
            )
        known = {
            "format",
            "loopsieve_version",
            "generator",
            "numpy_version",
            "scheme",
            "seed",
            "params",
            "n_in",
            "n_out",
            "n_requested",
            "n_removed_duplicates",
            "input",
            "output",
            "information",
            "inliers",
            "outliers",
        }
        missing = sorted(known - {"numpy_version", "generator"} - set(d))
        if missing:
            raise LabelsError(f"labels lack key(s) {', '.join(missing)}")
        extra = {k: v for k, v in d.items() if k not in known}
        return cls(**{k: d[k] for k in known if k in d}, extra=extra)

    def write(self, path: PathLike, *, overwrite: bool = False) -> pathlib.Path:
        return write_text(path, self.to_json(), overwrite)

    def to_json(self) -> str:
        """JSON text: the header indented, one line per labelled edge."""
        d = self.to_dict()
        lists = {k: d.pop(k) for k in ("inliers", "outliers")}
        parts = [json.dumps(d, indent=2)[:-2]]  # without the closing "\n}"
        for key, entries in lists.items():
            rows = ",\n".join("    " + json.dumps(e) for e in entries)
            parts.append(f'  "{key}": [\n{rows}\n  ]' if entries else f'  "{key}": []')
        return ",\n".join(parts) + "\n}\n"

    @classmethod
    def read(cls, path: PathLike) -> Labels:
        path = pathlib.Path(path)
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise LabelsError(f"{path}: not JSON ({e})") from None
        if not isinstance(d, dict):
            raise LabelsError(f"{path}: not a labels file")
        return cls.from_dict(d)

    def input_graph(self) -> PoseGraph:
        """Re-reads the graph the outliers were injected into (by path, else by bundled name) and checks
        its sha256."""
        from .graph import read

        src = self.input
        for ref in (src.get("path"), src.get("name")):
            if not ref:
                continue
            try:
                g = read(ref)
            except (FileNotFoundError, KeyError):
                continue
            if g.sha256() == src["sha256"]:
                return g
        raise LabelsError(
            f"cannot find the labels' input graph {src.get('name') or src.get('path')!r} with sha256 "
            f"{src['sha256'][:12]}…"
        )

    def __repr__(self) -> str:
        return f"<Labels {self.scheme} seed={self.seed}: {self.n_in} inliers, {self.n_out} outliers>"


# ---------------------------------------------------------------------------------------------- injection
def _information_for(graph: PoseGraph, information: Any, lc: np.ndarray) -> tuple[np.ndarray, Any]:
    d = 3 if graph.dim == 2 else 6
    if isinstance(information, str):
        mode = information.lower()
        if mode not in ("mean", "first"):
            raise _core.ParameterError(
                f"information must be 'mean', 'first' or a {d}×{d} matrix, got {information!r}"
            )
        if not lc.any():
            raise _core.ParameterError(
                f"the graph has no loop closures, so information={mode!r} is undefined; pass a {d}×{d} matrix"
            )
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
    seed = int(seed)

    source = graph
    removed = 0
    if clean_input:
        graph, removed = clean(graph)
    n_poses = graph.num_poses
    lc = graph.is_loop_closure
    n_in = int(lc.sum())

    if count is not None:
        if int(count) != count or count < 0:
            raise _core.ParameterError(f"count must be a non-negative integer, got {count!r}")
        n_req = int(count)
        percent = None
    else:
        if outliers is None:
            raise _core.ParameterError("give either outliers (a percentage) or count")
        percent = parse_outliers(outliers)
        if n_in == 0:
            raise _core.ParameterError(
                "the graph has no loop closures, so a percentage of outliers is undefined; pass count"
            )
        n_req = outlier_count(n_in, percent)

    info, info_param = _information_for(graph, information, lc)
    if n_req > 0 and n_poses < 4:
        raise _core.ParameterError(
            f"the graph has {n_poses} poses; outliers need at least 4 (pose 0 is never used)"
        )

    ids = graph.ids
    pos_of = {int(v): k for k, v in enumerate(ids.tolist())}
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

    draws = _Draws(seed, n_poses, graph.dim, float(sigma_xy), math.radians(float(sigma_theta_deg)))
    budget = [1000 + 200 * n_req]

    def spend() -> None:
        budget[0] -= 1
        if budget[0] < 0:
            raise _core.ParameterError(
                f"could not place {n_req} outliers: free pose pairs are too scarce for scheme {scheme!r}; "
                "ask for fewer"
            )

    new: list[tuple[int, int, np.ndarray, int]] = []  # (i, j, measurement, incident), positions

    def add_incident(edges: list[tuple[int, int, np.ndarray]], incident: int, reverse: bool) -> None:
        for i, j, z in edges:
            used.add((i, j))
            if reverse:
                new.append((j, i, _invert(z), incident))
            else:
                new.append((i, j, z, incident))

    def random_outlier() -> tuple[int, int]:
        while True:
            spend()
            i, j = draws.random_pair()
            if j <= n_poses - 1 and (i, j) not in used:
                return i, j

    incident = 0
    if scheme == "random":
        for _ in range(n_req):
            i, j = random_outlier()
            z = draws.measurement()
            rev = draws.reverse() if random_direction else False
            add_incident([(i, j, z)], incident, rev)
            incident += 1
    elif scheme == "local":
        for _ in range(n_req):
            while True:
                spend()
                i = draws.integer(1, n_poses - 3)
                j = i + draws.integer(2, local_window)
                if j <= n_poses - 1 and (i, j) not in used:
                    break
            z = draws.measurement()
            rev = draws.reverse() if random_direction else False
            add_incident([(i, j, z)], incident, rev)
            incident += 1
    elif scheme == "group":
        remaining = n_req
        while remaining > 0:
            size = min(group_size, remaining)
            top = n_poses - size  # v2 + size − 1 ≤ N − 1
            while True:
                spend()
                a, b = draws.integer(1, top), draws.integer(1, top)
                v1, v2 = (a, b) if a <= b else (b, a)
                if v2 - v1 < 2:
                    v2 = v1 + 2
                if v2 > top:
                    continue
                pairs = [(v1 + k, v2 + k) for k in range(size)]
                if not any(p in used for p in pairs):
                    break
            z = draws.measurement()
            rev = draws.reverse() if random_direction else False
            add_incident([(i, j, z) for i, j in pairs], incident, rev)
            incident += 1
            remaining -= size
    else:  # mixed: the supplement's Algorithm 1
        added = 0
        last = n_poses - 1
        while added < n_req:
            spend()
            a = draws.integer(1, max_range)
            if a == 1:
                i, j = random_outlier()
                z = draws.measurement()
                rev = draws.reverse() if random_direction else False
                add_incident([(i, j, z)], incident, rev)
                added += 1
                incident += 1
                continue
            b = draws.integer(2, a)
            if exact_count:
                b = min(b, n_req - added)
            x, y = draws.random_pair()  # the incident's centre (need not be free, nor inside)
            shared = draws.measurement() if shared_measurement else None
            rev = draws.reverse() if random_direction else False
            h = a // 2
            edges: list[tuple[int, int, np.ndarray]] = []
            for _ in range(b):
                pair = None
                for _ in range(MIXED_EDGE_TRIES):
                    spend()
                    xp = draws.integer(x - h, x + h)
                    yp = xp - x + y + draws.integer(-1, 1)
                    xp, yp = min(max(xp, 1), last), min(max(yp, 1), last)
                    i, j = (xp, yp) if xp <= yp else (yp, xp)
                    if j - i < 2:
                        j = i + 2
                    if j > last:
                        i, j = last - 2, last
                    if (i, j) not in used and all((i, j) != (p, q) for p, q, _ in edges):
                        pair = (i, j)
                        break
                if pair is None:  # every candidate of this incident is taken: the edge is dropped
                    continue
                z = shared if shared is not None else draws.measurement()
                edges.append((pair[0], pair[1], z))
            if edges:
                add_incident(edges, incident, rev)
                incident += 1
                added += len(edges)

    # ---------------------------------------------------------------- the output graph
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
    )
    ef, et = graph.edge_from, graph.edge_to
    inliers = [{"from": int(ef[k]), "to": int(et[k]), "index": int(k)} for k in np.flatnonzero(lc)]
    outs = [
        {"from": int(nf[k]), "to": int(nt[k]), "index": int(n_old + k), "incident": int(inc[k])}
        for k in range(n_new)
    ]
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
        n_out=n_new,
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


def write_injected(
    graph: PoseGraph, labels: Labels, path: PathLike, *, overwrite: bool = False
) -> tuple[pathlib.Path, pathlib.Path]:
    """Writes ``OUT.g2o`` and ``OUT.labels.json``; refuses existing files unless ``overwrite``, and
    always refuses to write over the labels' input."""
    path = pathlib.Path(path)
    lpath = labels_path_for(path)
    src = labels.input.get("path")
    if src and pathlib.Path(src).resolve() in (path.resolve(), lpath.resolve()):
        raise FileExistsError(f"{path} is the input graph; choose another output")
    for p in (path, lpath):
        writable(p, overwrite)
    if graph.sha256() != labels.output["sha256"]:
        raise LabelsError("these labels are not the labels of this graph")
    graph.write(path, overwrite=overwrite)
    labels.output["path"] = str(path)
    labels.write(lpath, overwrite=overwrite)
    return path, lpath
