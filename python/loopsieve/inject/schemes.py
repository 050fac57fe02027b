"""The injection schemes, one function each, behind :data:`SCHEMES` (name → function), and the
defaults that differ by scheme (:data:`SCHEME_DEFAULTS`).

A scheme places ``placement.n_req`` outliers (the mixed scheme may overshoot, as the authors' Algorithm 1
does) through a :class:`~loopsieve.inject.common._Placement`, drawing from its one generator in the
documented order (``docs/evaluation.md``). ``risam`` and ``aliasing`` also test every candidate against
the least-squares solution of the clean graph (``placement.solution``), with the engine's χ² and the
engine's pose composition (``_poses``).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from .._poses import between_rows, compose_rows, invert_rows
from .common import _Placement

__all__ = ["MIXED_EDGE_TRIES", "SCHEMES", "SCHEME_DEFAULTS", "SCHEME_OPTIONS"]

#: Draws of one edge of a mixed incident before the edge is dropped (all candidate pairs were taken).
MIXED_EDGE_TRIES = 100


def _random(p: _Placement) -> None:
    """Uniform endpoints."""
    draws = p.draws
    for incident in range(p.n_req):
        i, j = p.random_outlier()
        z = draws.measurement()
        info = p.incident_information()
        rev = p.reverse()
        p.add_incident([(i, j, z)], incident, rev, info)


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
        info = p.incident_information()
        rev = p.reverse()
        p.add_incident([(i, j, z)], incident, rev, info)


def _group(p: _Placement) -> None:
    """Sünderhauf's groups of ``group_size`` consecutive edges ``(v1+k, v2+k)`` sharing one measurement
    (also ``vertigo``: the same placement with Vertigo's measurement spread and the inliers'
    information, :data:`SCHEME_DEFAULTS`)."""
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
        info = p.incident_information()
        rev = p.reverse()
        p.add_incident([(i, j, z) for i, j in pairs], incident, rev, info)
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
            info = p.incident_information()
            rev = p.reverse()
            p.add_incident([(i, j, z)], incident, rev, info)
            added += 1
            incident += 1
            continue
        b = draws.integer(2, a)
        if exact_count:
            b = min(b, n_req - added)
        x, y = draws.random_pair()  # the incident's centre (need not be free, nor inside)
        shared = draws.measurement() if shared_measurement else None
        info = p.incident_information()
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
            p.add_incident(edges, incident, rev, info)
            incident += 1
            added += len(edges)


def _written(i: np.ndarray, j: np.ndarray, z: np.ndarray, rev: bool):
    """The edges as they will be written: ``i → j`` with ``z``, or ``j → i`` with ``z⁻¹`` (``rev``)."""
    return (j, i, invert_rows(z)) if rev else (i, j, z)


def _risam(p: _Placement) -> None:
    """riSAM-style: a random pair, its own random diagonal covariance, a measurement, kept only if its
    χ² at the clean solution is at least the threshold (else all of it is drawn again)."""
    draws, opt = p.draws, p.options
    two_d = draws.dim == 2
    n_t, n_r = (2, 1) if two_d else (3, 3)
    # rotation information: on θ (2D); on the quaternion vector part ≈ φ/2 (3D), hence 4/σ²
    r_scale = 1.0 if two_d else 4.0
    for incident in range(p.n_req):
        while True:
            i, j = p.random_outlier()
            s_t = draws.uniform(opt["cov_sigma_xy_min"], opt["cov_sigma_xy_max"], n_t)
            s_r = np.radians(
                draws.uniform(opt["cov_sigma_theta_deg_min"], opt["cov_sigma_theta_deg_max"], n_r)
            )
            z = draws.measurement()
            rev = p.reverse()
            info = np.diag(np.concatenate([1.0 / s_t**2, r_scale / s_r**2]))
            f, t, zw = _written(np.array([i]), np.array([j]), z[None], rev)
            if p.chi2(f, t, zw, info)[0] >= p.threshold:
                break
        p.add_incident([(i, j, z)], incident, rev, info)


def _aliasing_size(p: _Placement, remaining: int) -> int:
    """The next incident's length: ``integer(stretch_min, stretch_max)``, then adjusted so that what
    remains is 0 or at least ``stretch_min`` (the last incident takes the rest when it fits)."""
    lo, hi = p.options["stretch_min"], p.options["stretch_max"]
    size = p.draws.integer(lo, hi)
    if remaining - size < lo:
        size = remaining if remaining <= hi else remaining - lo
    return size


def _aliasing(p: _Placement) -> None:
    """Perceptual aliasing: a stretch B of L consecutive poses matched pose by pose to a disjoint
    stretch A, with the measurements stretch B would give if it were stretch A rigidly shifted (anchored
    at the middle pose with a drawn offset δ); the incident is drawn again unless every one of its
    edges is χ²-inconsistent with the clean solution."""
    draws, x = p.draws, p.solution
    assert x is not None
    incident, remaining = 0, p.n_req
    while remaining > 0:
        size = _aliasing_size(p, remaining)
        top = p.n_poses - size  # the stretch a … a + size − 1 ends at N − 1 at most
        k = np.arange(size)
        mid = size // 2
        while True:
            p.spend()
            u, v = draws.integer(1, top), draws.integer(1, top)
            a, b = (u, v) if u <= v else (v, u)
            if b - a < max(size, 2):  # the stretches overlap (or the pairs would be adjacent)
                continue
            pairs = [(a + c, b + c) for c in range(size)]
            if any(q in p.used for q in pairs):
                continue
            delta = draws.measurement()
            info = p.incident_information()
            rev = p.reverse()
            # z_k = (x_{a+m}⁻¹ x_{a+k})⁻¹ · δ · (x_{b+m}⁻¹ x_{b+k}): pose b+k seen from a+k if stretch B
            # were moved rigidly onto stretch A, its middle pose b+m landing at a+m ∘ δ
            in_a = between_rows(x[a + mid], x[a + k])
            in_b = between_rows(x[b + mid], x[b + k])
            z = compose_rows(invert_rows(in_a), compose_rows(delta, in_b))
            f, t, zw = _written(a + k, b + k, z, rev)
            gate = p.default_info if info is None else info
            if (p.chi2(f, t, zw, gate) >= p.threshold).all():
                break
        p.add_incident([(a + c, b + c, z[c]) for c in range(size)], incident, rev, info)
        incident += 1
        remaining -= size


#: The schemes by name, in the order the documentation lists them.
SCHEMES: dict[str, Callable[[_Placement], None]] = {
    "random": _random,
    "local": _local,
    "group": _group,
    "mixed": _mixed,
    "vertigo": _group,
    "risam": _risam,
    "aliasing": _aliasing,
}

_OURS = {"sigma_xy": 3.0, "sigma_theta_deg": 10.0, "information": "mean"}

#: The defaults that differ by scheme (an argument left ``None`` takes its scheme's value).
SCHEME_DEFAULTS: dict[str, dict[str, Any]] = {
    "random": _OURS,
    "local": _OURS,
    "group": _OURS,
    "mixed": _OURS,
    # Vertigo's generateDataset.py: x, y ~ N(0, 0.3²) m, angles ~ N(0, (10°)²)
    "vertigo": {"sigma_xy": 0.3, "sigma_theta_deg": 10.0, "information": "inlier"},
    # riSAM's generator: the identity ("the same place"), its own covariance, a χ² gate at 0.99
    "risam": {
        "sigma_xy": 0.0,
        "sigma_theta_deg": 0.0,
        "information": None,
        "quantile": 0.99,
        "cov_sigma_xy_min": 0.05,
        "cov_sigma_xy_max": 0.5,
        "cov_sigma_theta_deg_min": 1.0,
        "cov_sigma_theta_deg_max": 10.0,
    },
    "aliasing": {
        "sigma_xy": 0.3,
        "sigma_theta_deg": 10.0,
        "information": "inlier",
        "quantile": 0.99,
        "stretch_min": 5,
        "stretch_max": 30,
    },
}

#: Options that only some schemes take (giving one to another scheme is an error).
SCHEME_OPTIONS: dict[str, tuple[str, ...]] = {
    "quantile": ("risam", "aliasing"),
    "cov_sigma_xy_min": ("risam",),
    "cov_sigma_xy_max": ("risam",),
    "cov_sigma_theta_deg_min": ("risam",),
    "cov_sigma_theta_deg_max": ("risam",),
    "stretch_min": ("aliasing",),
    "stretch_max": ("aliasing",),
}
