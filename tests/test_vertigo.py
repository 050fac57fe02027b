"""Files in the layout of Vertigo's ``generateDataset.py`` (switchable constraints, max-mixtures).

The generator copies the vertices and the odometry of a g2o file, turns every loop closure (an edge
``a → b`` with ``a ≠ b − 1``) into ``VERTEX_SWITCH s 1``, ``EDGE_SWITCH_PRIOR s 1 1.0`` and
``EDGE_SE2_SWITCHABLE a b s …`` (``--switchable``; switch ids count on from the number of poses) or
into ``EDGE_SE2_MAXMIX a b 1e-07 …`` (``--maxmix``), and appends outliers with Python's ``str()`` of
Gaussian numbers and the information ``42.7`` on the diagonal; in 3D an outlier's rotation is its
``(w, x, y, z)`` tuple, which Vertigo's reader (and loopsieve's) takes as ``qx qy qz qw``. The
function below writes that layout (written for these tests from the format's description).
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

import loopsieve as ls
from loopsieve.optimize import method_names

INFO_2D = "42.7 0 0 42.7 0 42.7"
INFO_3D = "42.7 0 0 0 0 0 42.7 0 0 0 0 42.7 0 0 0 42.7 0 0 42.7 0 42.7"


def vertigo_file(plain: str, kind: str, outliers: int, seed: int) -> str:
    """``plain`` g2o text as the generator rewrites it with ``--switchable`` or ``--maxmix``."""
    rng = random.Random(seed)
    lines = plain.splitlines()
    three = lines[0].startswith("VERTEX_SE3")
    vertices = [ln for ln in lines if ln.startswith("VERTEX_")]
    edges = [ln for ln in lines if ln.startswith("EDGE_")]
    poses = len(vertices)
    out = list(vertices)
    switches = 0
    tag = "EDGE_SE3" if three else "EDGE_SE2"

    def switch() -> int:
        nonlocal switches
        s = poses + switches
        switches += 1
        out.append(f"VERTEX_SWITCH {s} 1")
        out.append(f"EDGE_SWITCH_PRIOR {s} 1 1.0")
        return s

    for ln in edges:
        f = ln.split()
        if int(f[1]) == int(f[2]) - 1:
            out.append(ln)
        elif kind == "switchable":
            out.append(" ".join([f"{tag}_SWITCHABLE", f[1], f[2], str(switch()), *f[3:]]))
        else:
            out.append(" ".join([f"{f[0]}_MAXMIX", f[1], f[2], str(10e-8), *f[3:]]))
    for _ in range(outliers):
        v1 = v2 = 0
        while v1 == v2:
            v1, v2 = sorted((rng.randint(0, poses - 2), rng.randint(0, poses - 2)))
            if v2 == v1 + 1:
                v2 = v1 + 2
        if three:
            x = [rng.gauss(0, 0.3) for _ in range(3)]
            r, p, y = (rng.gauss(0, np.pi / 18) for _ in range(3))
            cr, sr, cp, sp, cy, sy = (
                np.cos(r / 2),
                np.sin(r / 2),
                np.cos(p / 2),
                np.sin(p / 2),
                np.cos(y / 2),
                np.sin(y / 2),
            )
            wxyz = [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
            meas, info = [*x, *wxyz], INFO_3D
        else:
            meas, info = [rng.gauss(0, 0.3), rng.gauss(0, 0.3), rng.gauss(0, np.pi / 18)], INFO_2D
        if kind == "switchable":
            head = [f"{tag}_SWITCHABLE", v1, v2, switch()]
        else:
            head = [f"{tag}_MAXMIX", v1, v2, 10e-8]
        out.append(" ".join(str(v) for v in [*head, *(float(m) for m in meas)]) + " " + info)
    return "\n".join(out) + "\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("vertigo")
    out = {}
    for name, dataset, kind, n_out in [
        ("ring-sc", "ring", "switchable", 10),
        ("ring-mm", "ring", "maxmix", 10),
        ("grid3d-sc", "smallgrid3d", "switchable", 20),
    ]:
        plain = ls.read(dataset)
        path = d / f"{name}.g2o"
        path.write_text(vertigo_file(plain.to_string(), kind, n_out, seed=7))
        out[name] = (path, plain, n_out)
    return out


@pytest.mark.parametrize("name", ["ring-sc", "ring-mm", "grid3d-sc"])
def test_reads_with_the_loop_closures_and_writes_back_plain_g2o(files, name):
    path, plain, n_out = files[name]
    g = ls.read(path)
    assert g.warnings == ()
    # switch vertices are not poses; every loop closure and outlier is a loop closure
    assert np.array_equal(g.ids, plain.ids) and np.array_equal(g.poses, plain.poses)
    assert g.num_loop_closures == plain.num_loop_closures + n_out
    assert g.num_edges == plain.num_edges + n_out
    robust = "max_mixture" if name.endswith("mm") else "switchable"
    assert (g.origins[g.is_loop_closure] == robust).all()
    assert (g.origins[g.is_odometry] == "plain").all()
    v = g.vertigo()
    lc = g.is_loop_closure
    if robust == "switchable":
        switches = v["switch"][lc]
        assert np.array_equal(switches, plain.num_poses + np.arange(lc.sum()))
        assert (v["switch_initial"][lc] == 1.0).all() and (v["switch_prior_mean"][lc] == 1.0).all()
        assert (v["switch_prior_information"][lc] == 1.0).all()
        assert np.isnan(v["maxmix_weight"]).all()
    else:
        assert (v["maxmix_weight"][lc] == 1e-7).all() and (v["switch"] == -1).all()
    # the input's loop closures keep their measurements and information
    k = np.flatnonzero(lc)[: plain.num_loop_closures]
    assert np.array_equal(g.measurements[k], plain.measurements[plain.is_loop_closure])
    assert np.array_equal(g.information[k], plain.information[plain.is_loop_closure])
    # written back: plain g2o, no switch or mixture line; read again, the same graph with plain edges
    text = g.to_string()
    assert "SWITCH" not in text and "MAXMIX" not in text
    back = ls.read(g.write(path.with_name(f"{name}-plain.g2o")))
    for a in ("ids", "poses", "edge_from", "edge_to", "measurements", "information", "role_codes"):
        assert np.array_equal(getattr(back, a), getattr(g, a)), a
    assert (back.origins == "plain").all()
    s = g.summary()
    assert s[f"{robust}_edges"] == lc.sum() and s["loop_closures"] == lc.sum()


@pytest.mark.parametrize("name", ["ring-sc", "ring-mm", "grid3d-sc"])
def test_every_method_runs_on_a_vertigo_file(files, name):
    path, _, _ = files[name]
    g = ls.read(path)
    for m in method_names():
        r = ls.optimize(g, m)
        assert len(r.verdicts()) == g.num_loop_closures, m
        assert np.isfinite(r.graph.poses).all(), m


def test_info_counts_switchable_and_max_mixture_edges(files):
    from typer.testing import CliRunner

    from loopsieve import cli

    for name, key in [("ring-sc", "switchable_edges"), ("ring-mm", "max_mixture_edges")]:
        path, plain, n_out = files[name]
        res = CliRunner().invoke(cli.app, ["info", str(path), "--json", "-"])
        assert res.exit_code == 0, res.output
        s = json.loads(res.output)
        assert s[key] == plain.num_loop_closures + n_out
        assert s["loop_closures"] == plain.num_loop_closures + n_out
        assert s["poses"] == plain.num_poses


def test_sc_takes_the_files_switch_priors_when_asked(files):
    """``file_priors``: every switch prior of information 100 gives σ = 0.1, the same solve as
    ``sigma=0.1`` bit for bit; information 1 (the generator's default) is ``sigma=1``, the default."""
    path, _, _ = files["ring-sc"]
    g = ls.read(path)
    same = ls.optimize(g, "sc", file_priors=True)
    assert np.array_equal(same.graph.poses, ls.optimize(g, "sc").graph.poses)
    stiff = path.with_name("ring-sc-stiff.g2o")
    stiff.write_text(path.read_text().replace(" 1 1.0\n", " 1 100.0\n"))
    h = ls.read(stiff)
    assert (h.vertigo()["switch_prior_information"][h.is_loop_closure] == 100.0).all()
    a, b = ls.optimize(h, "sc", file_priors=True), ls.optimize(h, "sc", sigma=0.1)
    assert np.array_equal(a.graph.poses, b.graph.poses) and np.array_equal(a.basis, b.basis)
