"""Vertex ids as given (gaps, an offset, negative ids) and edge roles as data.

The same graph under other ids must give the same result bit for bit (the solver works on dense
indices), odometry must be found by the role rule (consecutive vertices in ascending id order),
and every output must name the ids of the input.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import loopsieve as ls
from loopsieve.optimize import method_names

RENUMBER = {
    "odd": lambda k: 2 * k + 1,  # 1, 3, 5, …
    "offset": lambda k: 1000 + k,  # 1000, 1001, …
    "negative": lambda k: k - 500,  # −500, −499, …
}


def renumbered(g: ls.PoseGraph, how: str) -> ls.PoseGraph:
    """``g`` with vertex ``ids[k]`` renamed ``RENUMBER[how](k)`` (ids of ``g`` are 0…N−1)."""
    assert np.array_equal(g.ids, np.arange(g.num_poses))
    f = RENUMBER[how]
    new = np.array([f(k) for k in range(g.num_poses)], dtype=np.int64)
    return ls.PoseGraph.from_arrays(
        g.poses, new[g.edge_from], new[g.edge_to], g.measurements, g.information, ids=new
    )


@pytest.fixture(scope="module")
def seeded() -> ls.PoseGraph:
    g, _ = ls.inject(ls.read("intel"), scheme="mixed", outliers="30%", seed=2)
    return g


@pytest.mark.parametrize("how", sorted(RENUMBER))
def test_roles_follow_vertex_order_not_id_arithmetic(seeded, how):
    g = renumbered(seeded, how)
    assert np.array_equal(g.roles, seeded.roles)
    assert g.num_loop_closures == seeded.num_loop_closures > 0
    assert g.odometry_segments() == seeded.odometry_segments() == 1
    if how == "odd":  # the old rule (to == from + 1 by id) would have found no odometry at all
        assert not np.any(g.edge_to == g.edge_from + 1)


@pytest.mark.parametrize("how", sorted(RENUMBER))
def test_every_method_gives_the_same_result_under_other_ids(seeded, how):
    g = renumbered(seeded, how)
    ids = g.ids
    for m in method_names():
        a, b = ls.optimize(seeded, m), ls.optimize(g, m)
        assert np.array_equal(a.graph.poses, b.graph.poses), m
        assert np.array_equal(a.accepted, b.accepted), m
        assert a.cost == b.cost, m
        va, vb = a.verdicts(), b.verdicts()
        assert [v["accepted"] for v in va] == [v["accepted"] for v in vb], m
        for x, y in zip(va, vb):
            assert (y["from"], y["to"]) == (ids[x["from"]], ids[x["to"]]), m
        if m == "cps":
            for x, y in zip(a.clusters(), b.clusters()):
                assert y["a_span"] == [int(ids[i]) for i in x["a_span"]]
            first = b.clusters_text().split("\n")[0].split()
            assert int(first[0]) in set(ids.tolist()) and int(first[1]) in set(ids.tolist())


def test_roles_can_be_set(seeded):
    lc = np.flatnonzero(seeded.is_loop_closure)
    roles = seeded.roles.copy()
    roles[lc[:5]] = "known_inlier"
    g = seeded.with_roles(roles)
    assert g.num_loop_closures == seeded.num_loop_closures - 5
    assert np.array_equal(np.flatnonzero(g.is_known_inlier), lc[:5])
    r = ls.optimize(g, "dcs")
    assert np.all(r.weights[lc[:5]] == 1.0) and np.all(r.accepted[lc[:5]])
    assert {v["index"] for v in r.verdicts()}.isdisjoint(lc[:5].tolist())
    assert r.to_dict()["counts"]["known_inliers"] == 5
    same = ls.PoseGraph.from_arrays(
        g.poses, g.edge_from, g.edge_to, g.measurements, g.information, ids=g.ids, roles=g.role_codes
    )
    assert np.array_equal(same.roles, g.roles)
    # roles survive cleaning and injection; injected edges are loop closures
    bad, _ = ls.inject(g, scheme="random", outliers="10%", seed=1)
    assert np.array_equal(bad.roles[: g.num_edges], g.roles)
    assert np.all(bad.is_loop_closure[g.num_edges :])
    with pytest.raises(ls.GraphError, match="not one of"):
        seeded.with_roles(np.where(seeded.is_odometry, "odometry", "maybe"))
    with pytest.raises(ls.GraphError, match="one entry per edge"):
        seeded.with_roles(["odometry"])


@pytest.mark.parametrize("how", sorted(RENUMBER))
def test_cli_outputs_name_the_input_ids(tmp_path: pathlib.Path, how):
    base, _ = ls.inject(ls.read("csail"), scheme="random", outliers="10%", seed=1)
    g = renumbered(base, how)
    src = tmp_path / "g.g2o"
    g.write(src)
    out, js, tum, png = (tmp_path / n for n in ("o.g2o", "o.json", "o.tum", "o.png"))
    cli = [sys.executable, "-m", "loopsieve"]
    for cmd in (
        [*cli, "optimize", str(src), "--method", "cps", "-o", str(out), "--json", str(js), "--tum", str(tum)],
        [*cli, "plot", str(src), "--method", "dcs", "-o", str(png)],
        [*cli, "info", str(src)],
    ):
        p = subprocess.run(cmd, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
    ids = set(g.ids.tolist())
    doc = json.loads(js.read_text())
    assert doc["counts"]["loop_closures"] == base.num_loop_closures
    assert all(v["from"] in ids and v["to"] in ids for v in doc["verdicts"])
    assert np.array_equal(ls.read(out).ids, g.ids)
    t = np.loadtxt(tum)
    assert set(t[:, 0].astype(np.int64).tolist()) == ids
    assert png.stat().st_size > 0
