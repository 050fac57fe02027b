"""The experiment harness (issue 6): experiment files, the SQLite store, resume after a kill, a Dask
cluster on loopback, the report and the single-run plot."""

from __future__ import annotations

import os
import pathlib
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from test_cli import failed, ok
from typer.testing import CliRunner

import loopsieve as ls
from loopsieve import cli
from loopsieve.bench import ExperimentError, load, parse_method, parse_scheme, preset, read_rows, sweep
from loopsieve.bench.experiment import from_dict

RESULT_FIELDS = [
    "key",
    "status",
    "ate",
    "ate_rmse",
    "accepted_outliers",
    "rejected_inliers",
    "precision",
    "recall",
    "n_inliers",
    "n_outliers",
    "iterations",
    "method_params",
]

SMALL = {
    "name": "small",
    "datasets": ["csail"],
    "schemes": ["random", "mixed"],
    "percents": [10, 40],
    "seeds": [1],
    "methods": ["dcs(phi=5)", "cps"],
}


def test_experiment_file_parses_and_checks(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text(
        'name = "x"\ndatasets = ["csail", "intel"]\nschemes = ["random", "group(group_size=5)"]\n'
        'percents = [10, 50]\nseeds = "1-3"\nmethods = ["cps(sigma_pro=0.02)", "sc(sigma=0.1)", "dcs"]\n'
        '[[studies]]\nname = "sigma_ip"\ndatasets = ["csail"]\nmethods = ["cps(sigma_pro=1)"]\n'
    )
    e = load(p)
    assert e.seeds == [1, 2, 3] and e.percents == [10.0, 50.0]
    assert str(e.methods[0]) == "cps(sigma_pro=0.02)" and e.methods[0].kwargs == {"sigma_pro": 0.02}
    assert e.schemes[1].kwargs == {"group_size": 5}
    assert len(e.cases()) == 2 * 2 * 2 * 3 * 3 + 1 * 2 * 2 * 3
    with pytest.raises(ExperimentError, match="unknown method 'nope'"):
        parse_method("nope(x=1)")
    with pytest.raises(ls.ParameterError, match="has no parameter"):
        parse_method("dcs(sigma=1)")
    with pytest.raises(ExperimentError, match="has no parameter 'size'"):
        parse_scheme("group(size=3)")
    with pytest.raises(ExperimentError, match="unknown key"):
        from_dict({**SMALL, "method": ["cps"]})
    bad = tmp_path / "bad.toml"
    bad.write_text("datasets = [\n")
    with pytest.raises(ExperimentError, match=r"bad\.toml"):
        load(bad)
    paper = preset("paper")
    assert len([c for c in paper.cases() if not c.study]) == 3 * 2 * 5 * 10 * 6


def test_every_bicocca_threshold_is_a_dataset_run_as_it_is_against_gps(tmp_path):
    names = ["bicocca-0.25", "bicocca-0.5", "bicocca-0.75"]
    exp = from_dict(
        {
            "name": "b",
            "datasets": names,
            "schemes": ["none"],
            "percents": [0],
            "seeds": [1],
            "methods": ["l2"],
        }
    )
    assert exp.datasets == names and [c.dataset for c in exp.cases()] == names
    with pytest.raises(ExperimentError, match="bicocca"):
        from_dict({**SMALL, "datasets": ["bicocca-0.6"]})
    db = tmp_path / "b.sqlite"
    assert sweep(exp, db, cache=tmp_path / "cache") == {"cases": 3, "skipped": 0, "ran": 3, "failed": 0}
    rows = {r["dataset"]: r for r in read_rows(db)}
    assert sorted(rows) == sorted(names)
    for r in rows.values():  # the real trajectory is the truth of every Bicocca graph, as for bicocca
        assert r["scheme"] == "none" and r["truth_source"].startswith("gps: ") and r["ate"] is not None


def _by_key(rows):
    return {r["key"]: {k: r[k] for k in RESULT_FIELDS} for r in rows}


def test_sweep_stores_rows_skips_finished_and_records_failures(tmp_path):
    exp = from_dict({**SMALL, "datasets": ["csail", "ais2klinik"], "schemes": ["random"], "percents": [10]})
    db = tmp_path / "r.sqlite"
    counts = sweep(exp, db, cache=tmp_path / "cache")
    assert counts == {"cases": 4, "skipped": 0, "ran": 4, "failed": 1}
    rows = read_rows(db, status=None)
    bad = [r for r in rows if r["status"] != "ok"]
    # ais2klinik's odometry chain is broken: cps refuses it, the sweep goes on
    assert len(bad) == 1 and bad[0]["method"] == "cps" and "odometry chain" in bad[0]["error"]
    good = [r for r in rows if r["status"] == "ok"]
    assert all(r["precision"] is not None and r["ate"] is not None for r in good if r["dataset"] == "csail")
    assert sweep(exp, db, cache=tmp_path / "cache") == {"cases": 4, "skipped": 4, "ran": 0, "failed": 0}
    # the cached injection gives the same results as a fresh one
    again = sweep(exp, tmp_path / "r2.sqlite", cache=tmp_path / "cache")
    assert again["ran"] == 4
    assert _by_key(read_rows(tmp_path / "r2.sqlite")) == _by_key(read_rows(db))


def test_killed_sweep_resumes_and_matches_a_complete_run(tmp_path):
    toml = tmp_path / "e.toml"
    toml.write_text(
        'name = "resume"\ndatasets = ["csail"]\nschemes = ["random", "mixed"]\n'
        'percents = [10, 20, 30, 40, 50]\nseeds = "1-3"\nmethods = ["dcs", "sc", "cps"]\n'
    )
    total = 2 * 5 * 3 * 3
    db = tmp_path / "killed.sqlite"
    env = {**os.environ, "LOOPSIEVE_CACHE": str(tmp_path / "cache")}
    exe = pathlib.Path(sys.executable).parent / "loopsieve"
    cmd = [str(exe), "bench", str(toml), "--db", str(db), "-q"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    n = 0
    while time.time() < deadline:
        time.sleep(0.2)
        if db.exists():
            try:
                n = sqlite3.connect(db).execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            except sqlite3.OperationalError:
                continue
            if n >= 5:
                break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stored = len(read_rows(db, status=None))
    assert 5 <= stored < total, stored
    out = subprocess.run(cmd[:-1], env=env, capture_output=True, text=True, check=True)
    assert f"{stored} already in" in out.stdout
    rows = read_rows(db, status=None)
    assert len(rows) == total and len({r["key"] for r in rows}) == total
    complete = tmp_path / "complete.sqlite"
    subprocess.run([*cmd[:-1], "--db", str(complete)], env=env, check=True, capture_output=True)
    assert _by_key(rows) == _by_key(read_rows(complete, status=None))


def test_dask_local_cluster_rows_equal_the_local_run(tmp_path):
    distributed = pytest.importorskip("distributed")
    exp = from_dict(SMALL)
    local = tmp_path / "local.sqlite"
    sweep(exp, local, cache=tmp_path / "cache")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        counts = sweep(
            exp, tmp_path / "dask.sqlite", scheduler=cluster.scheduler_address, cache=tmp_path / "c2"
        )
    assert counts["ran"] == len(exp.cases()) and counts["failed"] == 0
    assert _by_key(read_rows(tmp_path / "dask.sqlite")) == _by_key(read_rows(local))


def test_report_draws_every_figure_and_table(tmp_path):
    exp = from_dict({**SMALL, "seeds": [1, 2]})
    db = tmp_path / "r.sqlite"
    sweep(exp, db, cache=tmp_path / "cache")
    runner = CliRunner()
    res = ok(runner.invoke(cli.app, ["report", str(db), "-o", str(tmp_path / "rep")]))
    assert "index.html" in res.output
    rep = tmp_path / "rep"
    for stem in ("csail_random", "csail_mixed"):
        assert (rep / f"{stem}.png").stat().st_size > 10_000 and (rep / f"{stem}.svg").exists()
    html = (rep / "index.html").read_text()
    assert html.count("data:image/png;base64,") == 2
    assert "cps" in html and "dcs(phi=5)" in html
    md = (rep / "summary.md").read_text()
    assert md.count("\n") == 2 + 2 * 2 * 2  # header + 2 schemes × 2 percentages × 2 methods
    assert "\\begin{tabular}" in (rep / "summary.tex").read_text()
    assert (rep / "summary.csv").read_text().startswith("dataset,scheme,percent,method")
    # never writes into a non-empty directory without --force
    failed(runner.invoke(cli.app, ["report", str(db), "-o", str(rep)]))
    ok(runner.invoke(cli.app, ["report", str(db), "-o", str(rep), "--force"]))


def test_bench_flags_and_plot_cli(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LOOPSIEVE_CACHE", str(tmp_path / "cache"))
    runner = CliRunner()
    res = ok(
        runner.invoke(
            cli.app,
            [
                "bench",
                "-d",
                "intel",
                "-s",
                "mixed",
                "--outliers",
                "20",
                "--seeds",
                "1-2",
                "-m",
                "cps",
                "-m",
                "sc(sigma=0.1)",
                "--db",
                "b.sqlite",
                "-q",
            ],
        )
    )
    assert "4 cases, 0 already" in res.output
    failed(runner.invoke(cli.app, ["bench", "-d", "intel", "-m", "nope", "--db", "b.sqlite", "-q"]))
    failed(runner.invoke(cli.app, ["bench", "--preset", "nope", "--db", "b.sqlite", "-q"]))
    g, labels = ls.inject(ls.read("csail"), scheme="mixed", outliers="30%", seed=1)
    ls.write_injected(g, labels, tmp_path / "m.g2o")
    ok(runner.invoke(cli.app, ["plot", "m.g2o", "-m", "cps", "--labels", "m.labels.json", "-o", "p.png"]))
    assert (tmp_path / "p.png").stat().st_size > 10_000
    failed(runner.invoke(cli.app, ["plot", "m.g2o", "-o", "p.png"]))  # exists
    ok(runner.invoke(cli.app, ["plot", "m.g2o", "-o", "p.svg"]))
    failed(runner.invoke(cli.app, ["plot", "m.g2o", "-o", "p.pdf"]))
