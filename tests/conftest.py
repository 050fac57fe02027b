"""Shared fixtures of the API and CLI tests: small bundled graphs, read and optimised once per session;
writers of test files."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

import loopsieve as ls
from loopsieve.truth import Truth


@pytest.fixture(scope="session")
def csail() -> ls.PoseGraph:
    """CSAIL: 2D, edges only (poses composed from the odometry), 1045 poses, 128 loop closures."""
    return ls.read("csail")


@pytest.fixture(scope="session")
def csail_result(csail: ls.PoseGraph) -> ls.Result:
    return ls.optimize(csail)


@pytest.fixture(scope="session")
def intel() -> ls.PoseGraph:
    """Intel (Carlone's version): 2D with vertices, 1228 poses, 256 loop closures."""
    return ls.read("intel")


@pytest.fixture(scope="session")
def intel_result(intel: ls.PoseGraph) -> ls.Result:
    return ls.optimize(intel)


@pytest.fixture(scope="session")
def smallgrid3d() -> ls.PoseGraph:
    return ls.read("smallgrid3d")


@pytest.fixture
def write_text(tmp_path: pathlib.Path):
    """``write_text(name, text)``: writes ``text`` to ``tmp_path / name`` and returns the path."""

    def write(name: str, text: str) -> pathlib.Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture
def write_tum():
    """``write_tum(path, poses, stamps=None)``: writes pose rows (``x y θ`` or ``x y z qx qy qz qw``) as
    a TUM trajectory by :meth:`Truth.to_tum` (t = ``stamps``, default the rows 0, 1, …) and returns
    the path."""

    def write(path: pathlib.Path, poses, stamps=None) -> pathlib.Path:
        poses = np.asarray(poses, dtype=float)
        times = None if stamps is None else np.asarray(stamps, dtype=float)
        Truth(poses, np.arange(len(poses)), "file", str(path), stamps=times).to_tum(path)
        return path

    return write


@pytest.fixture
def run(tmp_path: pathlib.Path, monkeypatch):
    """``run(*args)``: invokes the ``loopsieve`` CLI in ``tmp_path`` and returns the click Result."""
    from typer.testing import CliRunner

    from loopsieve import cli

    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    return lambda *args: runner.invoke(cli.app, [str(a) for a in args])
