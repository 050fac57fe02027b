"""The injection schemes, one function each, behind :data:`SCHEMES` (name → function).

A scheme places ``placement.n_req`` outliers (the mixed scheme may overshoot, as the authors' Algorithm 1
does) through a :class:`~loopsieve.inject.common._Placement`, drawing from its one generator in the
documented order (``docs/evaluation.md``).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .common import _Placement

__all__ = ["MIXED_EDGE_TRIES", "SCHEMES"]

#: Draws of one edge of a mixed incident before the edge is dropped (all candidate pairs were taken).
MIXED_EDGE_TRIES = 100


def _random(p: _Placement) -> None:
    """Uniform endpoints."""
    draws = p.draws
    for incident in range(p.n_req):
        i, j = p.random_outlier()
        z = draws.measurement()
        rev = p.reverse()
        p.add_incident([(i, j, z)], incident, rev)


def _local(p: _Placement) -> None:
    """The second endpoint 2…``local_window`` poses after the first."""
    draws, n_poses, local_window = p.draws, p.n_poses, p.options["local_window"]
    for incident in range(p.n_req):
        while True:
            p.spend()
            i = draws.integer(1, n_poses - 3)
            j = i + draws.integer(2, local_window)
            if j <= n_poses - 1 and (i, j) not in p.used:
                break
        z = draws.measurement()
        rev = p.reverse()
        p.add_incident([(i, j, z)], incident, rev)


def _group(p: _Placement) -> None:
    """Sünderhauf's groups of ``group_size`` consecutive edges ``(v1+k, v2+k)`` sharing one measurement."""
    draws, group_size = p.draws, p.options["group_size"]
    incident = 0
    remaining = p.n_req
    while remaining > 0:
        size = min(group_size, remaining)
        top = p.n_poses - size  # v2 + size − 1 ≤ N − 1
        while True:
            p.spend()
            a, b = draws.integer(1, top), draws.integer(1, top)
            v1, v2 = (a, b) if a <= b else (b, a)
            if v2 - v1 < 2:
                v2 = v1 + 2
            if v2 > top:
                continue
            pairs = [(v1 + k, v2 + k) for k in range(size)]
            if not any(q in p.used for q in pairs):
                break
        z = draws.measurement()
        rev = p.reverse()
        p.add_incident([(i, j, z) for i, j in pairs], incident, rev)
        incident += 1
        remaining -= size


def _mixed(p: _Placement) -> None:
    """The supplement's Algorithm 1 with ``max_range`` (``shared_measurement``: one measurement per
    incident; ``exact_count``: the last incident is cut instead of overshooting)."""
    draws, n_req, max_range = p.draws, p.n_req, p.options["max_range"]
    shared_measurement, exact_count = p.options["shared_measurement"], p.options["exact_count"]
    incident = 0
    added = 0
    last = p.n_poses - 1
    while added < n_req:
        p.spend()
        a = draws.integer(1, max_range)
        if a == 1:
            i, j = p.random_outlier()
            z = draws.measurement()
            rev = p.reverse()
            p.add_incident([(i, j, z)], incident, rev)
            added += 1
            incident += 1
            continue
        b = draws.integer(2, a)
        if exact_count:
            b = min(b, n_req - added)
        x, y = draws.random_pair()  # the incident's centre (need not be free, nor inside)
        shared = draws.measurement() if shared_measurement else None
        rev = p.reverse()
        h = a // 2
        edges: list[tuple[int, int, np.ndarray]] = []
        for _ in range(b):
            pair = None
            for _ in range(MIXED_EDGE_TRIES):
                p.spend()
                xp = draws.integer(x - h, x + h)
                yp = xp - x + y + draws.integer(-1, 1)
                xp, yp = min(max(xp, 1), last), min(max(yp, 1), last)
                i, j = (xp, yp) if xp <= yp else (yp, xp)
                if j - i < 2:
                    j = i + 2
                if j > last:
                    i, j = last - 2, last
                if (i, j) not in p.used and all((i, j) != (q, r) for q, r, _ in edges):
                    pair = (i, j)
                    break
            if pair is None:  # every candidate of this incident is taken: the edge is dropped
                continue
            z = shared if shared is not None else draws.measurement()
            edges.append((pair[0], pair[1], z))
        if edges:
            p.add_incident(edges, incident, rev)
            incident += 1
            added += len(edges)


#: The schemes by name, in the order the documentation lists them.
SCHEMES: dict[str, Callable[[_Placement], None]] = {
    "random": _random,
    "local": _local,
    "group": _group,
    "mixed": _mixed,
}
