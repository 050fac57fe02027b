"""The README's "Your own graph" snippets run as they are written (each in a fresh folder): the GTSAM
one with the real GTSAM, the Open3D one only when Open3D is installed."""

from __future__ import annotations

import importlib.util
import pathlib
import re

import numpy as np
import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def snippets() -> list[str]:
    text = README.read_text()
    section = text.split("\n## Your own graph\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_section_has_the_four_snippets():
    kinds = [("gtsam" in s, "open3d" in s, "from_matrices" in s) for s in snippets()]
    assert len(kinds) == 4 and kinds[1][0] and kinds[2][1] and kinds[3][2]


@pytest.mark.parametrize("k", range(4), ids=["g2o", "gtsam", "open3d", "matrices"])
def test_snippet_runs(k, tmp_path, monkeypatch):
    code = snippets()[k]
    for module in ("gtsam", "open3d"):
        if re.search(rf"^import {module}\b", code, flags=re.M) and importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, f"README.md snippet {k}", "exec"), namespace)
    r = namespace["r"]
    assert r.converged, r.termination
    assert r.cost < 1e-6  # every snippet's measurements agree (the g2o one to 4 digits of π/2)
    CHECKS[k](namespace)


def _g2o(ns):  # a square: pose 2 is at (1, 1) facing back
    np.testing.assert_allclose(ns["r"].graph.poses[2], [1, 1, np.pi], atol=1e-4)
    assert (pathlib.Path("my_slam_opt.tum").read_text().split()[0]) == "12"


def _gtsam(ns):
    p = ns["optimum"].atPose2(ns["X"]("x", 2))
    np.testing.assert_allclose([p.x(), p.y(), abs(p.theta())], [1, 1, np.pi], atol=1e-9)


def _open3d(ns):  # node 0 held at the origin, node 4 four metres along x
    np.testing.assert_allclose(np.asarray(ns["pg_opt"].nodes[4].pose)[:3, 3], [4, 0, 0], atol=1e-9)


def _matrices(ns):  # relative to pose 10 (held), pose 12 is two steps away
    m = ns["r"].graph.matrices()
    np.testing.assert_allclose(np.linalg.inv(m[0]) @ m[2], ns["step"] @ ns["step"], atol=1e-9)


CHECKS = [_g2o, _gtsam, _open3d, _matrices]
