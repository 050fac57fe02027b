"""Our least-squares optimum against GTSAM's on the same files (pip ``gtsam``, a test extra).

GTSAM gets the same graph and information (mapped to its tangent order, see
``benchmarks/gtsam_peer.py``). Its between-error differs from g2o's at third order in the
residuals, so optima agree closely but not bit for bit: positions must agree to 1e-4 of the
trajectory's extent, and GTSAM's solution must not have a lower cost than ours under our cost.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

import loopsieve as ls

gtsam = pytest.importorskip("gtsam")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import gtsam_peer  # noqa: E402

# GTSAM's LM reaches the same optimum from odometry on these
FROM_ODOMETRY = [
    "manhattan",
    "m3500",
    "intel-vertigo",
    "csail",
    "city10000",
    "bicocca-strict",
    "sphere2500",
    "garage",
]
# From odometry GTSAM's LM ends in a worse local minimum on torus3d (and takes ~20 s); there we
# check that our optimum is one of GTSAM's too, by starting GTSAM from it. torus3d's optimum has
# larger residuals, where GTSAM's Logmap error and g2o's differ enough to move the optimum by
# 3e-4 of the extent, so GTSAM gets our exact error there (custom factors; ~13 s).
FROM_OURS = [*FROM_ODOMETRY, "torus3d"]
EXACT_ERROR = {"torus3d"}


@pytest.fixture(scope="module")
def solved():
    cache: dict[str, tuple[ls.PoseGraph, ls.Result]] = {}

    def get(name: str):
        if name not in cache:
            g = ls.read(name)
            # torus3d converges slowly (GN steps shrink ~7 % per iteration; GTSAM's LM needs 88)
            r = ls.optimize(g, max_iterations=300)
            assert r.converged, f"{name}: {r.termination}"
            cache[name] = (g, r)
        return cache[name]

    return get


def _check(name, g, r, gtsam_poses):
    ext = r.graph.extent
    deviation = np.abs(gtsam_poses[:, : g.dim] - r.graph.positions).max() / ext
    assert deviation < 1e-4, f"{name}: positions differ by {deviation:.2e} of the extent"
    theirs = g.with_poses(gtsam_poses).cost()
    assert theirs >= r.cost * (1 - 1e-9), f"{name}: GTSAM's solution has a lower cost ({theirs} < {r.cost})"


@pytest.mark.parametrize("name", FROM_ODOMETRY)
def test_same_optimum_as_gtsam_from_odometry(name, solved):
    g, r = solved(name)
    poses, _, iterations, _, note = gtsam_peer.optimize(g, "lm", 100)
    assert iterations >= 0, f"{name}: GTSAM failed: {note}"
    _check(name, g, r, poses)


@pytest.mark.parametrize("name", FROM_OURS)
def test_our_optimum_is_gtsams_optimum(name, solved):
    g, r = solved(name)
    error = "g2o" if name in EXACT_ERROR else "gtsam"
    poses, _, _, _, _ = gtsam_peer.optimize(r.graph, "lm", 100, error=error)
    _check(name, g, r, poses)


def test_intel_carlone_converges_where_gtsam_stalls(solved):
    """Carlone's Intel from odometry: GTSAM's stock LM stops at the initial guess and its GN reports
    an indeterminate system (the paper's hard numerical case); we converge to GTSAM's own optimum."""
    g, r = solved("intel")
    lm_poses, _, _, _, _ = gtsam_peer.optimize(g, "lm", 100)
    _, _, gn_iterations, _, gn_note = gtsam_peer.optimize(g, "gn", 100)
    assert g.with_poses(lm_poses).cost() > 100 * r.cost
    assert gn_iterations < 0 and "Indeterminate linear system" in gn_note
    assert r.cost < 1e-4 * r.initial_cost and r.iterations < 20
    refined, _, _, _, _ = gtsam_peer.optimize(r.graph, "lm", 100)
    _check("intel", g, r, refined)
