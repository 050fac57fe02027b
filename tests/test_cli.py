"""Tests of the ``loopsieve`` command line (loopsieve.cli.app), through typer's CliRunner and one subprocess.

Rich wraps long lines at the console width, so messages are compared with their whitespace removed
(:func:`squash`).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from rich.console import Console

import loopsieve as ls
from loopsieve import cli, datasets

L2_DEFAULTS = {
    "solver": "auto",
    "max_iterations": "100",
    "relative_cost_tolerance": "1e-10",
    "step_tolerance": "1e-10",
    "initial_lambda": "1e-5",
    "fixed_iterations": "false",
    "gn_grace_iterations": "10",
    "gn_cycle_steps": "3",
    "prune": "true",
    "reuse_factorization": "1e-6",
}


def squash(text: str) -> str:
    return "".join(text.split())


def ok(result):
    assert result.exit_code == 0, (result.exit_code, result.output, result.exception)
    return result


def failed(result):
    """Asserts a clean failure: exit code != 0, an error message, no Python exception or traceback."""
    assert result.exit_code != 0, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    assert "error" in result.output
    return result


def first_tokens(text: str) -> set[str]:
    """The first word of each line (the first column of a rich table)."""
    out = set()
    for line in text.splitlines():
        m = re.search(r"[\w][\w.-]*", line)
        if m:
            out.add(m.group(0))
    return out


# ---------------------------------------------------------------------------------------------- listings
def test_datasets_lists_the_bundled_graphs(run):
    r = ok(run("datasets"))
    names = first_tokens(r.stdout)
    for name in ("manhattan", "intel", "csail", "bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75"):
        assert name in names, name
    assert set(datasets.names()) <= names


def test_datasets_json(run):
    d = json.loads(ok(run("datasets", "--json", "-")).stdout)
    assert [e["name"] for e in d] == datasets.names()
    assert all(pathlib.Path(e["path"]).is_file() for e in d)


def test_methods_lists_l2_with_parameters_and_defaults(run, monkeypatch):
    # an 80-column terminal: the parameter names are what users type in --param, they must be legible
    monkeypatch.setattr(cli.graph, "console", Console(width=80))
    out = ok(run("methods")).stdout
    assert re.search(r"\bl2\b", out)
    lines = out.splitlines()
    for name, default in L2_DEFAULTS.items():
        row = [line for line in lines if re.search(rf"\b{name}\b", line)]
        assert row, f"parameter {name!r} is not listed in full:\n{out}"
        assert re.search(rf"\b{re.escape(default)}\b", row[0]), (name, default, row[0])


def test_methods_json(run):
    ms = json.loads(ok(run("methods", "--json", "-")).stdout)
    l2 = next(m for m in ms if m["name"] == "l2")
    assert {p["name"]: p["default"] for p in l2["params"]} == L2_DEFAULTS


def test_info_csail(run):
    out = ok(run("info", "csail")).stdout
    assert re.search(r"poses\W+1045\b", out)
    assert re.search(r"loop closures\W+128\b", out)
    assert re.search(r"edges\W+1172\b", out)


def test_info_csail_json(run):
    d = json.loads(ok(run("info", "csail", "--json", "-")).stdout)
    assert d["poses"] == 1045 and d["loop_closures"] == 128 and d["edges"] == 1172
    assert d["dimension"] == 2 and d["initialized_from_edges"] is True
    assert pathlib.Path(d["source"]) == datasets.get("csail").path


def test_info_unknown_name(run):
    r = failed(run("info", "no-such-dataset-xyz"))
    assert "loopsievedatasets" in squash(r.output)


# ---------------------------------------------------------------------------------------------- optimize
def test_optimize_writes_graph_report_and_trajectory(run, tmp_path):
    r = ok(run("optimize", "intel", "-o", "OUT.g2o", "--json", "R.json", "--tum", "T.tum"))
    out_g2o, rep, tum = tmp_path / "OUT.g2o", tmp_path / "R.json", tmp_path / "T.tum"
    assert out_g2o.is_file() and rep.is_file() and tum.is_file()
    assert "OUT.g2o" in r.stdout and "R.json" in r.stdout and "T.tum" in r.stdout

    d = json.loads(rep.read_text())
    assert d["method"] == "l2"
    assert d["params"]["max_iterations"] == 100 and d["params"]["solver"] == "auto"
    assert set(d["params"]) == set(L2_DEFAULTS)
    assert d["converged"] is True and d["cost"] < 1000 and 0 < d["iterations"] < 50
    assert d["initial_cost"] > d["cost"]
    for k in ("setup", "linearize", "factorize", "solve", "total"):
        assert d["timings_s"][k] >= 0.0
    assert d["counts"]["poses"] == 1228 and d["counts"]["loop_closures"] == 256
    assert len(d["verdicts"]) == 256

    # the written graph is the optimised one (same result as the API; optimisation is deterministic)
    expected = ls.optimize(ls.read("intel"))
    back = ls.read(out_g2o)
    assert np.array_equal(back.poses, expected.poses)
    assert back.cost() == pytest.approx(d["cost"], rel=1e-9)
    assert d["cost"] == expected.cost

    rows = tum.read_text().splitlines()
    assert len(rows) == 1228 and all(len(row.split()) == 8 for row in rows)
    np.testing.assert_allclose(
        np.array([row.split() for row in rows], float)[:, 1:3], back.positions, atol=1e-12
    )


def test_optimize_does_not_overwrite_without_force(run, tmp_path):
    ok(run("optimize", "csail", "-o", "OUT.g2o", "--json", "R.json", "--tum", "T.tum"))
    files = [tmp_path / n for n in ("OUT.g2o", "R.json", "T.tum")]
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files}

    r = failed(run("optimize", "intel", "-o", "OUT.g2o", "--json", "R.json", "--tum", "T.tum"))
    assert "--force" in r.output
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files} == before
    # one existing output is enough to refuse, before anything is written
    (tmp_path / "OUT.g2o").unlink()
    failed(run("optimize", "intel", "-o", "OUT.g2o", "--json", "R.json"))
    assert not (tmp_path / "OUT.g2o").exists()

    ok(run("optimize", "intel", "-o", "OUT.g2o", "--json", "R.json", "--tum", "T.tum", "--force"))
    assert ls.read(tmp_path / "OUT.g2o").num_poses == 1228
    assert json.loads((tmp_path / "R.json").read_text())["counts"]["poses"] == 1228


def test_optimize_refuses_to_overwrite_its_input(run, tmp_path):
    src = tmp_path / "in.g2o"
    shutil.copy(datasets.get("csail").path, src)
    before = src.read_bytes()
    for args in (("-o", "in.g2o"), ("-o", str(src), "--force"), ("--json", "./in.g2o", "--force")):
        r = failed(run("optimize", "in.g2o", *args))
        assert "input" in r.output
    assert src.read_bytes() == before


def test_optimize_refuses_to_overwrite_a_bundled_input(run, tmp_path, monkeypatch):
    # a private copy of the data folder, so that a failure cannot damage the real one
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(datasets.data_dir() / datasets.MANIFEST, data)
    shutil.copy(datasets.get("csail").path, data)
    monkeypatch.setenv(datasets.ENV_VAR, str(data))
    bundled = data / datasets.get("csail").file
    before = bundled.read_bytes()
    r = run("optimize", "csail", "-o", str(bundled), "--force")
    assert bundled.read_bytes() == before, "the bundled input file was overwritten"
    failed(r)
    assert "input" in r.output


def test_optimize_unknown_param(run):
    r = failed(run("optimize", "csail", "--param", "nonsense=1"))
    msg = squash(r.output)
    assert "nonsense" in msg
    for name in L2_DEFAULTS:
        assert name in msg, name


def test_optimize_param_without_value(run):
    r = failed(run("optimize", "csail", "--param", "max_iterations"))
    assert "name=value" in r.output


def test_optimize_params_and_solver_options(run, tmp_path):
    ok(
        run(
            "optimize",
            "csail",
            "--solver",
            "gn",
            "-p",
            "max_iterations=3",
            "-p",
            "fixed_iterations=true",
            "--json",
            "R.json",
        )
    )
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["params"]["solver"] == "gn"
    assert d["params"]["max_iterations"] == 3 and d["params"]["fixed_iterations"] is True
    assert d["iterations"] == 3


def test_optimize_solver_gn(run, tmp_path):
    r = ok(run("optimize", "csail", "--solver", "gn", "--json", "R.json"))
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["params"]["solver"] == "gn" and d["converged"] is True
    assert d["cost"] == pytest.approx(ls.optimize(ls.read("csail")).cost, rel=1e-8)
    assert "128/128" in r.stdout


def test_optimize_unknown_solver(run):
    r = failed(run("optimize", "csail", "--solver", "newton"))
    assert "newton" in r.output


def test_optimize_max_iterations_option(run, tmp_path):
    ok(run("optimize", "intel", "--max-iterations", "2", "--json", "R.json"))
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["iterations"] == 2 and d["params"]["max_iterations"] == 2 and d["converged"] is False


@pytest.mark.parametrize("command", ["optimize", "info", "convert"])
def test_malformed_file_names_file_and_line(run, tmp_path, command):
    (tmp_path / "broken.g2o").write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 x\n")
    args = [command, "broken.g2o"] + (["out.graph"] if command == "convert" else [])
    r = failed(run(*args))
    assert "broken.g2o:2:" in squash(r.output)
    assert not (tmp_path / "out.graph").exists()


# Messages carry user text (paths): they must be printed verbatim, not read as rich markup.
def test_error_message_keeps_brackets_in_file_name(run, tmp_path):
    (tmp_path / "run[final].g2o").write_text("VERTEX_SE2 0 0 0 x\n")
    r = failed(run("info", "run[final].g2o"))
    assert "run[final].g2o:1:" in squash(r.output)


def test_error_message_with_closing_tag_in_name_does_not_crash(run):
    r = failed(run("info", "missing[/x].g2o"))
    assert "missing[/x].g2o" in squash(r.output)


def test_skip_unknown_warns(run, tmp_path):
    (tmp_path / "extra.g2o").write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nFOO 1 2\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    )
    failed(run("info", "extra.g2o"))
    r = ok(run("info", "extra.g2o", "--skip-unknown", "--json", "-"))
    assert json.loads(r.stdout)["edges"] == 1
    assert "extra.g2o:3:" in squash(r.stderr)


# ---------------------------------------------------------------------------------------------- convert
def test_convert_to_toro_keeps_counts(run, tmp_path):
    ok(run("convert", "csail", "OUT.graph"))
    text = (tmp_path / "OUT.graph").read_text()
    assert text.startswith("VERTEX2 ") and "EDGE2 " in text
    a = json.loads(ok(run("info", "csail", "--json", "-")).stdout)
    b = json.loads(ok(run("info", "OUT.graph", "--json", "-")).stdout)
    for k in ("dimension", "poses", "edges", "odometry", "loop_closures", "odometry_segments"):
        assert a[k] == b[k], k
    assert b["cost"] == pytest.approx(a["cost"], rel=1e-9)
    failed(run("convert", "csail", "OUT.graph"))  # exists, no --force
    ok(run("convert", "intel", "OUT.graph", "--force"))
    assert ls.read(tmp_path / "OUT.graph").num_poses == 1228


def test_convert_to_tum(run, tmp_path):
    ok(run("convert", "csail", "X.tum"))
    rows = (tmp_path / "X.tum").read_text().splitlines()
    g = ls.read("csail")
    assert len(rows) == g.num_poses
    a = np.array([row.split() for row in rows], dtype=float)
    assert a.shape == (1045, 8)
    np.testing.assert_array_equal(a[:, 0], g.ids)
    np.testing.assert_allclose(a[:, 1:3], g.positions, atol=1e-12)


def test_convert_refuses_its_input(run, tmp_path):
    src = tmp_path / "in.graph"
    ok(run("convert", "csail", "in.graph"))
    before = src.read_bytes()
    r = failed(run("convert", "in.graph", "in.graph", "--force"))
    assert "input" in r.output
    assert src.read_bytes() == before


# ---------------------------------------------------------------------------------------------- entry points
def test_no_arguments_shows_help(run):
    r = run()
    assert "optimize" in r.output and "convert" in r.output


def test_module_entry_point_help():
    env = {**os.environ, "COLUMNS": "120"}
    p = subprocess.run(
        [sys.executable, "-m", "loopsieve", "--help"], capture_output=True, text=True, timeout=60, env=env
    )
    assert p.returncode == 0, p.stderr
    for command in ("optimize", "info", "convert", "datasets", "methods"):
        assert command in p.stdout, command


# ------------------------------------------------------------------------------------------ robust methods
def test_optimize_dcs_with_param(run, tmp_path):
    r = ok(run("optimize", "csail", "--method", "dcs", "--param", "phi=5", "--json", "R.json", "-q"))
    assert "dcs" in r.stdout
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["method"] == "dcs" and d["params"]["phi"] == 5.0
    assert set(d["params"]) == set(L2_DEFAULTS) | {"phi", "calibrate_below", "calibrate_to", "calibrate_runs"}
    assert d["calibration"]["scale"] == 1.0  # csail's information is calibrated enough: reported, not applied
    assert d["params"]["solver"] == "auto" and d["params"]["max_iterations"] == 100  # defaults printed
    assert d["verdict_basis"] == "scale" and "0.5" in d["verdict_rule"]
    assert len(d["verdicts"]) == 128
    for v in d["verdicts"]:
        assert set(v) == {"index", "from", "to", "weight", "scale", "accepted"}
        assert v["accepted"] == (v["scale"] > 0.5)


def test_optimize_sc_sigmoid_params(run, tmp_path):
    ok(
        run(
            "optimize",
            "csail",
            "-m",
            "sc",
            "-p",
            "sigma=0.1",
            "-p",
            "switch=sigmoid",
            "--json",
            "R.json",
            "-q",
        )
    )
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["params"]["sigma"] == 0.1 and d["params"]["switch"] == "sigmoid"
    assert all("switch" in v for v in d["verdicts"])


def test_optimize_bad_method_param_fails_cleanly(run):
    r = failed(run("optimize", "csail", "--method", "dcs", "--param", "sigma=1"))
    assert "phi" in squash(r.output)
    r = failed(run("optimize", "csail", "--method", "dcs", "--param", "phi=-1"))
    assert ">0" in squash(r.output)


def test_methods_lists_robust_methods_with_defaults(run, monkeypatch):
    monkeypatch.setattr(cli.graph, "console", Console(width=100))
    out = ok(run("methods")).stdout
    for name, param, default in (
        ("huber", "scale", "1.345"),
        ("cauchy", "scale", "2.3849"),
        ("geman-mcclure", "scale", "1.0"),
        ("tukey", "scale", "4.6851"),
        ("welsch", "scale", "2.9846"),
        ("dcs", "phi", "1.0"),
        ("sc", "sigma", "1.0"),
        ("sc", "switch", "linear"),
    ):
        assert re.search(rf"^\s*{re.escape(name)}:", out, re.M), name
        assert re.search(rf"\b{param}\b.*\b{re.escape(default)}\b", out), (name, param)
    assert "Agarwal" in squash(out) and "Sünderhauf" in squash(out)
    ms = {m["name"]: m for m in json.loads(ok(run("methods", "--json", "-")).stdout)}
    assert {"huber", "cauchy", "geman-mcclure", "tukey", "welsch", "dcs", "sc"} <= set(ms)
    calibration = {"calibrate_below": "5e-3", "calibrate_to": "2e-2", "calibrate_runs": "5"}
    dcs = {p["name"]: p["default"] for p in ms["dcs"]["params"]}
    assert dcs == {**L2_DEFAULTS, "phi": "1.0", **calibration}


def test_optimize_gnc_gm_and_maxmix(run, tmp_path):
    r = ok(run("optimize", "csail", "--method", "gnc", "--param", "loss=gm", "--json", "R.json", "-q"))
    assert "gnc" in r.stdout and "GNC" in squash(r.stdout)
    d = json.loads((tmp_path / "R.json").read_text())
    assert d["method"] == "gnc" and d["params"]["loss"] == "gm" and d["params"]["confidence"] == 0.99
    assert d["params"]["max_outer_iterations"] == 100 and d["params"]["relative_cost_tolerance"] == 1e-5
    assert len(d["verdicts"]) == 128 and all(v["accepted"] == (v["weight"] > 0.5) for v in d["verdicts"])
    ok(run("optimize", "csail", "-m", "maxmix", "-p", "null_weight=0.01", "--json", "M.json", "-q"))
    d = json.loads((tmp_path / "M.json").read_text())
    assert d["params"] == {
        **{k: d["params"][k] for k in L2_DEFAULTS},
        "null_weight": 0.01,
        "null_scale": 1e-6,
    }
    assert all(v["accepted"] == (v["weight"] == 1.0) for v in d["verdicts"])
    r = failed(run("optimize", "csail", "--method", "gnc", "--param", "loss=huber"))
    assert "tls|gm" in squash(r.output)


def test_threads_option_sets_the_factorisation_threads(run):
    import loopsieve as ls

    before = ls.threads()
    try:
        ok(run("--threads", "1", "optimize", "csail", "-o", "OUT.g2o", "--json", "R.json"))
        assert json.loads(pathlib.Path("R.json").read_text())["host"]["threads"] == 1
        r = run("--threads", "-2", "info", "csail")
        assert r.exit_code == 2 and "--threads" in r.output
    finally:
        ls.set_threads(before)
