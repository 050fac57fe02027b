"""Checksums of every method's result (poses, weights, verdict bases, verdicts, cost) on seeded graphs.

Refactors must not change results: ``tests/test_checksums.py`` recomputes these and compares them
with ``tests/data/checksums.json``. A change that is meant to change results regenerates the file
(``.venv/bin/python tests/checksums.py --write``) and says why in its commit message.

The cases: every registered method on csail and intel with 10 % random / 30 % mixed outliers and on
smallgrid3d with 10 % random outliers (seed 1), plus l2 on every bundled dataset of ≤ 5,000 poses as it
is (``--all`` adds the larger ones and garage with 10 % random outliers: minutes).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys

import numpy as np

import loopsieve
from loopsieve.optimize import method_names

HERE = pathlib.Path(__file__).parent
FILE = HERE / "data" / "checksums.json"

# (dataset, scheme, percent) with seed 1; every registered method runs on each
SEEDED = [
    ("csail", "random", 10),
    ("csail", "mixed", 30),
    ("intel", "mixed", 30),
    ("manhattan", "mixed", 30),
    ("smallgrid3d", "random", 10),
]
# only with --all (minutes)
SEEDED_ALL = [("garage", "random", 10)]
# l2 on datasets as they are, up to this many poses (the CI set)
CI_MAX_POSES = 5000


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def fingerprint(r: loopsieve.Result) -> dict:
    return {
        "poses": _digest(r.graph.poses),
        "weights": _digest(r.weights),
        "basis": _digest(r.basis if r.basis is not None else r.weights),
        "accepted": _digest(np.asarray(r.accepted, dtype=bool)),
        "cost": float(r.cost).hex(),
        "iterations": int(r.iterations),
    }


def cases(all_datasets: bool = False):
    """Yields (key, thunk) pairs; the thunk (given extra parameters as keywords) returns the Result."""
    methods = method_names()
    for name, scheme, pct in SEEDED + (SEEDED_ALL if all_datasets else []):
        base = loopsieve.read(name)
        g, _ = loopsieve.inject(base, scheme=scheme, outliers=f"{pct}%", seed=1)
        for m in methods:
            yield f"{name}/{scheme}{pct}/{m}", (lambda g=g, m=m, **kw: loopsieve.optimize(g, m, **kw))
    for d in loopsieve.datasets.manifest():
        if d.name in ("ais2klinik",):  # a broken odometry chain: every method fails, by design
            continue
        if not all_datasets and d.poses > CI_MAX_POSES:
            continue
        yield f"{d.name}/clean/l2", (lambda n=d.name, **kw: loopsieve.optimize(loopsieve.read(n), "l2", **kw))


def compute(all_datasets: bool = False, only=None, params=None) -> dict:
    out = {}
    for key, run in cases(all_datasets):
        if only is not None and key not in only:
            continue
        try:
            out[key] = fingerprint(run(**(params or {})))
        except loopsieve.LoopsieveError as e:  # a failure is a result too
            out[key] = {"error": f"{type(e).__name__}: {e}"}
    return out


def _differences(a: loopsieve.Result, b: loopsieve.Result) -> dict:
    """How far result ``b`` is from ``a``: positions (largest component) relative to ``a``'s extent,
    rotation components (radians or quaternion components, absolute), cost relative to ``a``'s, and
    whether the verdicts are identical."""
    pa, pb = np.asarray(a.graph.poses), np.asarray(b.graph.poses)
    d = 3 if pa.shape[1] == 7 else 2
    extent = float(np.ptp(pa[:, :d], axis=0).max()) or 1.0
    return {
        "poses": float(np.abs(pa[:, :d] - pb[:, :d]).max()) / extent,
        "rotations": float(np.abs(pa[:, d:] - pb[:, d:]).max()),
        "cost": abs(a.cost - b.cost) / max(abs(a.cost), 1e-300),
        "verdicts": bool(np.array_equal(np.asarray(a.accepted), np.asarray(b.accepted))),
        "iterations": (int(a.iterations), int(b.iterations)),
    }


def compare_prune(all_datasets: bool = False, tolerance: float = 1e-6) -> bool:
    """Every case with ``prune=false`` (today's results) and ``prune=true``: prints the cases whose
    verdicts differ or whose poses or cost differ by more than ``tolerance`` (relative), and the
    worst differences; true when none does."""
    worst = {"poses": (0.0, ""), "rotations": (0.0, ""), "cost": (0.0, "")}
    bad = []
    n = 0
    for key, run in cases(all_datasets):
        try:
            off, on = run(prune=False), run(prune=True)
        except loopsieve.LoopsieveError as e:
            print(f"{key}: {type(e).__name__}: {e}")
            continue
        n += 1
        d = _differences(off, on)
        for k in worst:
            if d[k] > worst[k][0]:
                worst[k] = (d[k], key)
        if not d["verdicts"] or d["poses"] > tolerance or d["cost"] > tolerance:
            bad.append(key)
            print(f"differs: {key}: {d}")
        elif d["poses"] > 0 or d["cost"] > 0:
            print(
                f"within:  {key}: poses {d['poses']:.2e}, rotations {d['rotations']:.2e}, "
                f"cost {d['cost']:.2e}, iterations {d['iterations']}"
            )
    for k, (v, key) in worst.items():
        print(f"worst {k}: {v:.3e} ({key})")
    print(f"{n - len(bad)} of {n} within {tolerance:g} with identical verdicts")
    return not bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {FILE.relative_to(HERE.parent)}")
    ap.add_argument("--all", action="store_true", help="also the bundled datasets of > 5,000 poses")
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter for every case (e.g. prune=false: the results before pruning)",
    )
    ap.add_argument(
        "--compare-prune",
        action="store_true",
        help="run every case with prune=false and prune=true and compare verdicts, poses, cost",
    )
    args = ap.parse_args()
    if args.compare_prune:
        sys.exit(0 if compare_prune(args.all) else 1)
    params = dict(p.split("=", 1) for p in args.param)
    if args.write and params:
        ap.error("--write records the default parameters: no --param")
    got = compute(args.all, params=params)
    if args.write:
        FILE.parent.mkdir(exist_ok=True)
        old = json.loads(FILE.read_text()) if FILE.exists() else {}
        FILE.write_text(json.dumps({**old, **got}, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(got)} checksums to {FILE}")
        return
    want = json.loads(FILE.read_text()) if FILE.exists() else {}
    bad = [k for k in got if k in want and got[k] != want[k]]
    for k in bad:
        print(f"changed: {k}: {want[k]} -> {got[k]}")
    print(f"{len(got) - len(bad)} of {len(got)} unchanged")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
