"""Timestamps of a graph's poses (for TUM output) and the association of two timed trajectories.

A timestamps file (``--timestamps FILE``, :func:`read_timestamps`) holds, one pose a line, either

- one number: the time of the k-th pose in ascending id order (as many lines as poses), or
- two numbers ``id t``: the time of vertex ``id``, lines in any order, every vertex exactly once.

Times are seconds, finite, and ``#`` starts a comment. ``--rate HZ`` (:func:`rate_timestamps`) gives
the k-th pose in ascending id order the time ``k / HZ``.

:func:`associate` pairs an estimate's poses with a truth's by timestamp as evo does (``evo_ape``'s
``--t_max_diff``, default 0.01 s): each estimate pose takes the truth pose nearest in time when it is
at most ``max_diff`` away, and each truth pose is used once (by the estimate pose nearest to it;
on a tie the earlier one). evo searches from the shorter trajectory instead; the pairs are the same
whenever ``max_diff`` is below half of either sampling period.
"""

from __future__ import annotations

import pathlib
from typing import Optional

import numpy as np

from . import _core

__all__ = ["T_MAX_DIFF", "associate", "rate_timestamps", "read_timestamps", "timestamps_for"]

#: evo's default maximum time difference for associating poses (seconds).
T_MAX_DIFF = 0.01


def read_timestamps(path, ids: np.ndarray) -> np.ndarray:
    """The timestamps of the vertices ``ids`` (ascending) from ``path`` (module doc: one column in id
    order, or ``id t`` pairs). Errors are :class:`ParseError` naming the file and the fix."""
    path = pathlib.Path(path)
    ids = np.asarray(ids, dtype=np.int64)
    if not path.is_file():
        raise FileNotFoundError(2, f"timestamps file {path} not found", str(path))
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        if len(text) > 2 or (rows and len(text) != len(rows[0][1])):
            raise _core.ParseError(
                f"{path}:{n}: expected one time per line or 'id t' pairs throughout, got {len(text)} fields"
            )
        try:
            values = [float(v) for v in text]
        except ValueError:
            raise _core.ParseError(f"{path}:{n}: {line.strip()!r} is not a number") from None
        if not all(np.isfinite(values)):
            raise _core.ParseError(f"{path}:{n}: the time is not finite; expected seconds")
        rows.append((n, text, values))
    if not rows:
        raise _core.ParseError(f"{path}: no timestamps; expected one per pose")
    if len(rows[0][1]) == 1:
        t = np.array([r[2][0] for r in rows])
        if len(t) != len(ids):
            raise _core.ParseError(
                f"{path}: {len(t)} timestamps for {len(ids)} poses; give one per pose (ascending id order) "
                "or 'id t' pairs"
            )
        return t
    pairs = np.array([r[2] for r in rows])
    for (n, text, _), v in zip(rows, pairs[:, 0]):
        if v != np.round(v):
            raise _core.ParseError(f"{path}:{n}: id {text[0]} is not an integer vertex id")
    file_ids = pairs[:, 0].astype(np.int64)
    order = np.argsort(file_ids, kind="stable")
    dup = np.flatnonzero(np.diff(file_ids[order]) == 0)
    if len(dup):
        raise _core.ParseError(f"{path}: vertex {int(file_ids[order][dup[0]])} has two timestamps; give one")
    pos = np.searchsorted(file_ids[order], ids)
    missing = (pos >= len(order)) | (file_ids[order][np.minimum(pos, len(order) - 1)] != ids)
    if missing.any():
        raise _core.ParseError(f"{path}: no timestamp for vertex {int(ids[np.flatnonzero(missing)[0]])}")
    if len(file_ids) != len(ids):
        extra = np.setdiff1d(file_ids, ids)
        raise _core.ParseError(f"{path}: vertex {int(extra[0])} is not in the graph; give only its vertices")
    return pairs[order[pos], 1]


def rate_timestamps(n: int, rate: float) -> np.ndarray:
    """``k / rate`` for k = 0…n−1 (``rate`` in Hz, positive and finite)."""
    if not (np.isfinite(rate) and rate > 0):
        raise _core.ParameterError(f"--rate {rate}: expected a positive frequency in Hz")
    return np.arange(n, dtype=np.float64) / float(rate)


def timestamps_for(graph, timestamps=None, rate: Optional[float] = None) -> Optional[np.ndarray]:
    """A graph's timestamps from a file (``timestamps``), a rate, or ``None`` (the ids are the times)."""
    if timestamps is not None and rate is not None:
        raise _core.ParameterError("give --timestamps or --rate, not both")
    if timestamps is not None:
        return read_timestamps(timestamps, graph.ids)
    if rate is not None:
        return rate_timestamps(graph.num_poses, rate)
    return None


def associate(est, ref, max_diff: float = T_MAX_DIFF) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_est, i_ref)`` of the pose pairs matched by timestamp (module doc), in the order of
    ``est``. ``est`` and ``ref`` are 1-D time arrays in any order."""
    est = np.asarray(est, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if not (np.isfinite(max_diff) and max_diff >= 0):
        raise _core.ParameterError(f"t_max_diff {max_diff}: expected a non-negative number of seconds")
    if len(est) == 0 or len(ref) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(ref, kind="stable")
    r = ref[order]
    k = np.searchsorted(r, est)
    lo, hi = np.clip(k - 1, 0, len(r) - 1), np.clip(k, 0, len(r) - 1)
    pick = np.where(np.abs(r[lo] - est) <= np.abs(r[hi] - est), lo, hi)
    dt = np.abs(r[pick] - est)
    cand = np.flatnonzero(dt <= max_diff)
    # each truth pose once: the candidate nearest to it (then the earliest) keeps it
    by = cand[np.lexsort((cand, dt[cand], pick[cand]))]
    first = np.ones(len(by), dtype=bool)
    first[1:] = pick[by][1:] != pick[by][:-1]
    keep = np.sort(by[first])
    return keep.astype(np.int64), order[pick[keep]].astype(np.int64)
