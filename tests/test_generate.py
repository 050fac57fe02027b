"""`loopsieve generate`: synthetic graphs with their truth, deterministic, solvable, usable by every
command (the engine's own statistical checks are in crates/loopsieve/src/generate.rs)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import loopsieve as ls


def test_same_seed_same_graph_and_the_truth_matches_it():
    a, ta = ls.generate("grid", poses=3000, seed=4)
    b, tb = ls.generate("grid", poses=3000, seed=4)
    c, _ = ls.generate("grid", poses=3000, seed=5)
    assert a.sha256() == b.sha256() != c.sha256()
    assert np.array_equal(ta.poses, tb.poses) and ta.poses.shape == (3000, 3)
    assert ta.graph_sha256 == a.sha256() and ta.meta["seed"] == 4
    assert a.num_loop_closures > 100 and a.num_edges == 2999 + a.num_loop_closures
    g3, t3 = ls.generate("city", poses=3000, dim=3, seed=4)
    assert g3.dim == 3 and t3.poses.shape == (3000, 7)


@pytest.mark.parametrize("world,dim", [("grid", 2), ("city", 2), ("grid", 3)])
def test_least_squares_recovers_the_truth(world, dim):
    g, truth = ls.generate(world, poses=4000, dim=dim, seed=2)
    before = ls.evaluate(g, truth)["trajectory"]["ate_rmse"]
    r = ls.optimize(g)
    after = ls.evaluate(r, truth)["trajectory"]["ate_rmse"]
    assert r.converged and after < 0.2 * before, (before, after)


def test_robust_methods_on_a_generated_graph_with_outliers():
    g, truth = ls.generate("grid", poses=3000, seed=3)
    bad, labels = ls.inject(g, scheme="random", outliers=30, seed=1)
    for method in ("l2", "dcs"):
        r = ls.optimize(bad, method)
        e = ls.evaluate(r, truth, labels)
        if method == "dcs":
            assert e["acceptance"]["accepted_outliers"] < 0.02 and e["trajectory"]["ate"] < 0.5, e
        else:
            assert e["trajectory"]["ate"] > 1.0  # least squares is pulled away by the outliers


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "loopsieve", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


def test_the_command_writes_the_graph_and_its_truth(tmp_path):
    r = _cli("generate", "city", "--poses", "2000", "--seed", "9", "-o", "c.g2o", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.g2o", "c.truth.tum"]
    g, _ = ls.generate("city", poses=2000, seed=9)
    assert ls.read(tmp_path / "c.g2o").sha256() == g.sha256()
    r = _cli("optimize", "c.g2o", "-o", "opt.g2o", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _cli("evaluate", "opt.g2o", "--truth", "c.truth.tum", "--json", "-", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    import json

    ev = json.loads(r.stdout)
    assert ev["trajectory"]["poses"] == 2000 and ev["trajectory"]["ate_rmse"] < 1.0
