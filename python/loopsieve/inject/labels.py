"""Labels of an injected graph: which loop closures are inliers and which are outliers, their file
(``OUT.labels.json``) and the check that they belong to a graph."""

from __future__ import annotations

import hashlib
import json
import pathlib
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .. import _core
from .._files import writable, write_text
from ..graph import PathLike, PoseGraph

__all__ = [
    "GENERATOR",
    "LABELS_FORMAT",
    "Labels",
    "LabelsError",
    "edges_sha256",
    "labels_path_for",
    "write_injected",
]

LABELS_FORMAT = "loopsieve-labels/1"
GENERATOR = "numpy.random.default_rng (PCG64)"


class LabelsError(_core.LoopsieveError):
    """Labels that do not belong to the graph they are used with (a ``ValueError``)."""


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


def labels_path_for(graph_path: PathLike) -> pathlib.Path:
    """``OUT.g2o`` → ``OUT.labels.json`` (next to the graph)."""
    p = pathlib.Path(graph_path)
    return p.with_name(p.stem + ".labels.json") if p.suffix else p.with_name(p.name + ".labels.json")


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
        from .._files import read_json

        path = pathlib.Path(path)
        try:
            d = read_json(path, "labels file")
        except ValueError as e:
            raise LabelsError(str(e)) from None
        if not isinstance(d, dict):
            raise LabelsError(f"{path}: not a labels file (OUT.labels.json of `loopsieve inject`)")
        return cls.from_dict(d)

    def input_graph(self) -> PoseGraph:
        """Re-reads the graph the outliers were injected into (by path, else by bundled name) and checks
        its sha256."""
        from ..graph import read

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
    from .._files import together

    labels.output["path"] = str(path)
    with together():  # both files or neither
        graph.write(path, overwrite=overwrite)
        labels.write(lpath, overwrite=overwrite)
    return path, lpath
