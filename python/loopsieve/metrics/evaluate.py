"""``evaluate()``: trajectory and acceptance metrics of an optimisation result, with the resolution of
its arguments (estimate, truth, labels, verdicts)."""

from __future__ import annotations

import warnings
from typing import Optional

import numpy as np

from .._poses import quat_yaw
from .acceptance import acceptance
from .trajectory import trajectory_metrics

__all__ = ["evaluate"]


def _to_2d(poses: np.ndarray) -> np.ndarray:
    """(N, 7) poses to (N, 3) ``x y yaw`` (a 2D graph compared with a TUM trajectory)."""
    yaw = quat_yaw(poses[:, 3], poses[:, 4], poses[:, 5], poses[:, 6])
    return np.stack([poses[:, 0], poses[:, 1], yaw], axis=1)


def _estimate(obj):
    """(poses, ids, stamps or None, graph or None, default verdicts or None, description) of what is
    evaluated; stamps only for a TUM file."""
    import os
    import pathlib

    from ..graph import PoseGraph, read
    from ..optimize import Result
    from ..truth import load_trajectory

    if isinstance(obj, Result):
        desc = f"{obj.method} result on {obj.input.source}"
        return obj.graph.poses, obj.graph.ids, None, obj.input, obj, desc
    if isinstance(obj, PoseGraph):
        return obj.poses, obj.ids, None, obj, None, str(obj.source)
    if isinstance(obj, (str, os.PathLike)):
        path = pathlib.Path(obj)
        if path.suffix.lower() in (".tum", ".txt", ".csv"):
            t = load_trajectory(path)
            return t.poses, t.ids, t.stamps, None, None, str(path)
        g = read(path)
        return g.poses, g.ids, None, g, None, str(path)
    poses = np.asarray(obj, dtype=np.float64)
    return poses, np.arange(len(poses), dtype=np.int64), None, None, None, "array"


def _truth_of(obj, gps_tolerance: Optional[float]):
    import os
    import pathlib

    from ..graph import PoseGraph
    from ..optimize import Result
    from ..truth import GPS_TOLERANCE, Truth, load_trajectory, truth

    if isinstance(obj, Truth):
        return obj
    if isinstance(obj, Result):
        return Truth(obj.graph.poses, obj.graph.ids, "file", f"{obj.method} result on {obj.input.source}")
    if isinstance(obj, PoseGraph):
        return Truth(obj.poses, obj.ids, "file", f"poses of {obj.source or 'a graph'}", obj.sha256())
    if isinstance(obj, (str, os.PathLike)):
        if pathlib.Path(obj).is_file():
            return load_trajectory(obj)
        tol = GPS_TOLERANCE if gps_tolerance is None else gps_tolerance
        return truth(os.fspath(obj), gps_tolerance=tol)
    poses = np.asarray(obj, dtype=np.float64)
    return Truth(poses, np.arange(len(poses), dtype=np.int64), "array", "array")


def _labels_of(obj):
    import os

    from ..inject import Labels

    if obj is None or isinstance(obj, Labels):
        return obj
    if isinstance(obj, dict):
        return Labels.from_dict(obj)
    if isinstance(obj, (str, os.PathLike)):
        return Labels.read(obj)
    raise TypeError(f"labels must be Labels, a dict or a path, got {type(obj).__name__}")


def _verdicts_of(obj, num_edges: Optional[int]):
    """(accepted: dict index → bool, endpoints: dict index → (from, to) or None, input_sha256 or None)."""
    import os
    import pathlib

    from ..optimize import Result

    if isinstance(obj, Result):
        return {v["index"]: v["accepted"] for v in obj.verdicts()}, None, obj.input.sha256()
    if isinstance(obj, (str, os.PathLike)):
        from .._files import read_json

        obj = read_json(pathlib.Path(obj), "verdicts file")
    sha = None
    if isinstance(obj, dict):
        if "verdicts" not in obj:
            raise ValueError("a verdicts report needs a 'verdicts' list (loopsieve optimize --json)")
        sha = obj.get("input_sha256")
        obj = obj["verdicts"]
    if isinstance(obj, list) and (not obj or isinstance(obj[0], dict)):
        acc, ends = {}, {}
        for v in obj:
            k = int(v["index"])
            acc[k] = bool(v["accepted"])
            if "from" in v and "to" in v:
                ends[k] = (int(v["from"]), int(v["to"]))
        return acc, ends, sha
    arr = np.asarray(obj, dtype=bool)
    if arr.ndim != 1 or (num_edges is not None and len(arr) != num_edges):
        raise ValueError(f"a verdict array needs one entry per edge ({num_edges}), got shape {arr.shape}")
    return {k: bool(a) for k, a in enumerate(arr)}, None, None


def _are_ids(stamps: np.ndarray, other_ids: np.ndarray) -> bool:
    """The rule for a TUM trajectory compared with something that has vertex ids and no times: its
    stamps are vertex ids when all are integers and one id set contains the other (equal for a file
    loopsieve wrote, a subset for a partial truth such as GPS)."""
    if not np.all(stamps == np.round(stamps)):
        return False
    mine = np.unique(stamps.astype(np.int64))
    common = len(np.intersect1d(mine, other_ids))
    return common > 0 and common in (len(mine), len(np.unique(other_ids)))


def _match(est_ids, est_stamps, est_desc, t, t_max_diff: float):
    """(rows of the estimate, rows of the truth, the association report): by timestamp when both have
    times, else by vertex id, else (a TUM trajectory whose times are not ids) by row with a warning."""
    from ..timestamps import associate

    if est_stamps is not None and t.stamps is not None:
        ie, it = associate(est_stamps, t.stamps, t_max_diff)
        if len(ie) == 0:
            raise ValueError(
                f"no pose of {est_desc} has a truth pose within {t_max_diff} s; check that both use one "
                "clock, or raise --t-max-diff"
            )
        dt = np.abs(est_stamps[ie] - t.stamps[it])
        return ie, it, {"method": "timestamp", "t_max_diff": t_max_diff, "max_dt": float(dt.max())}
    timed = ("estimate", est_stamps, t.ids) if est_stamps is not None else ("truth", t.stamps, est_ids)
    if timed[1] is None or _are_ids(timed[1], timed[2]):
        _, ie, it = np.intersect1d(est_ids, t.ids, assume_unique=True, return_indices=True)
        if len(ie) == 0:
            raise ValueError("the estimate and the truth share no vertex ids")
        return ie, it, {"method": "id"}
    n = min(len(est_ids), len(t.ids))
    warning = (
        f"the {timed[0]}'s TUM times are not the other side's vertex ids, so poses were matched by row "
        f"(row k with row k, {n} poses); to match by time give both as TUM with real times "
        "(loopsieve convert/optimize --timestamps FILE or --rate HZ)"
    )
    warnings.warn(warning, stacklevel=3)
    return np.arange(n), np.arange(n), {"method": "index", "warning": warning}


def evaluate(
    result_or_graph,
    truth=None,
    labels=None,
    verdicts=None,
    *,
    gps_tolerance=None,
    truth_from_labels=True,
    t_max_diff: float = 0.01,
) -> dict:
    """Trajectory and acceptance metrics of an optimisation result.

    - ``result_or_graph``: a :class:`~loopsieve.Result` (its verdicts are used unless ``verdicts`` is
      given), a :class:`~loopsieve.PoseGraph`, a g2o/TORO or TUM file, or an (N, 3)/(N, 7) array.
    - ``truth``: a :class:`~loopsieve.truth.Truth`, a trajectory file (used as is), a bundled dataset
      name (then ``loopsieve.truth(name)``), a PoseGraph/Result/array (their poses as is), or ``None``:
      with labels (and ``truth_from_labels``), the truth of the labels' input graph; else no
      trajectory metrics.
    - ``labels``: :class:`~loopsieve.inject.Labels` or a labels file; checked against the graph.
    - ``verdicts``: a Result, an ``optimize --json`` report (dict or file), its ``verdicts`` list, or a
      boolean array over edges.

    Poses are matched to the truth (``association`` in the result says how, and how many):

    - by timestamp when both are TUM trajectories (files, or a :class:`~loopsieve.truth.Truth` with
      ``stamps``): nearest in time within ``t_max_diff`` seconds (evo's ``--t_max_diff``, default
      0.01), each truth pose used once (:func:`loopsieve.timestamps.associate`);
    - else by vertex id (a GPS truth covers a subset); a TUM trajectory's times count as vertex ids
      when all are integers and one side's ids contain the other's (a file loopsieve wrote);
    - else (a TUM trajectory with real times against a graph) by row, with a warning.

    Returns a JSON-able dict with ``trajectory`` (:func:`trajectory_metrics`), ``association`` and
    ``acceptance`` (:func:`acceptance`) parts, ``None`` when their inputs are missing.
    """
    from .. import _core
    from ..inject import LabelsError
    from ..truth import truth as truth_fn

    est, est_ids, est_stamps, graph, default_verdicts, est_desc = _estimate(result_or_graph)
    labels = _labels_of(labels)
    if labels is not None and graph is not None:
        labels.check(graph)
    if truth is None and labels is not None and truth_from_labels:
        tol = {} if gps_tolerance is None else {"gps_tolerance": gps_tolerance}
        truth = truth_fn(labels.input_graph(), **tol)
    out: dict = {
        "loopsieve_version": _core.__version__,
        "estimate": {"source": est_desc, "poses": len(est)},
        "truth": None,
        "trajectory": None,
        "association": None,
        "acceptance": None,
        "labels": None,
    }
    if truth is not None:
        t = _truth_of(truth, gps_tolerance)
        gt_poses = t.poses
        if est.shape[1] == 3 and gt_poses.shape[1] == 7:
            gt_poses = _to_2d(gt_poses)
        if est.shape[1] != gt_poses.shape[1]:
            raise ValueError(f"the estimate is {2 if est.shape[1] == 3 else 3}D, the truth {t.dim}D")
        ie, it, association = _match(est_ids, est_stamps, est_desc, t, t_max_diff)
        traj = trajectory_metrics(est[ie], gt_poses[it])
        traj["poses_total"] = len(est)
        out["truth"] = t.to_dict()
        out["trajectory"] = traj
        out["association"] = {
            **association,
            "matched": len(ie),
            "estimate_poses": len(est),
            "truth_poses": len(t),
        }
    if verdicts is None:
        verdicts = default_verdicts
    if labels is not None:
        out["labels"] = {
            "scheme": labels.scheme,
            "seed": labels.seed,
            "n_in": labels.n_in,
            "n_out": labels.n_out,
            "input": labels.input.get("name") or labels.input.get("path"),
        }
    if verdicts is not None:
        acc, ends, sha = _verdicts_of(verdicts, graph.num_edges if graph is not None else None)
        if labels is None:
            out["acceptance"] = {"loop_closures": len(acc), "accepted": int(sum(acc.values()))}
        else:
            if sha is not None and sha != labels.output["sha256"]:
                raise LabelsError("the verdicts are of another graph than the labels (input sha256 differs)")
            entries = [(e, False) for e in labels.inliers] + [(e, True) for e in labels.outliers]
            accepted, outlier = [], []
            for e, is_out in entries:
                k = int(e["index"])
                if k not in acc:
                    raise LabelsError(f"no verdict for labelled loop closure {k} ({e['from']} → {e['to']})")
                if ends and k in ends and ends[k] != (int(e["from"]), int(e["to"])):
                    raise LabelsError(
                        f"verdict {k} is for {ends[k][0]} → {ends[k][1]}, "
                        f"the labels have {e['from']} → {e['to']}"
                    )
                accepted.append(acc[k])
                outlier.append(is_out)
            out["acceptance"] = acceptance(np.array(accepted, dtype=bool), np.array(outlier, dtype=bool))
    return out
