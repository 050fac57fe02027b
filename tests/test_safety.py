"""Nothing the user has is lost: outputs are replaced atomically, errors keep their real kind."""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import loopsieve as ls
from loopsieve._files import write_text

WRITER = r"""
import sys
import loopsieve as ls
from loopsieve._files import write_text
target, other = sys.argv[1], open(sys.argv[2]).read()
g = ls.read("manhattan")
print("ready", flush=True)
while True:
    g.write(target, overwrite=True)           # the engine's graph writer
    write_text(target, other, overwrite=True)  # the text writer every Python output uses
"""


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_writer_killed_at_random_moments_never_leaves_a_partial_target(tmp_path):
    target, other = tmp_path / "out.g2o", tmp_path / "other.g2o"
    ls.read("manhattan").write(target)
    ls.read("csail").write(other)
    allowed = {_sha(target), _sha(other)}
    rng = random.Random(7)
    for _ in range(50):
        p = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(target), str(other)], stdout=subprocess.PIPE, text=True
        )
        assert p.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.15))
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        assert _sha(target) in allowed, "the target holds neither the old nor the new content"
        # a killed writer's temporary file is removed by the next write of the same target
        hidden = [q.name for q in tmp_path.iterdir() if q.name.startswith(".out.g2o.loopsieve-")]
        assert len(hidden) <= 1, hidden
    ls.read(target)  # and it is a whole graph


def test_write_errors_keep_their_kind(tmp_path):
    g = ls.read("csail")
    with pytest.raises(FileNotFoundError, match="cannot write the file"):
        g.write(tmp_path / "missing" / "x.g2o")
    with pytest.raises(IsADirectoryError) as e:
        write_text(tmp_path, "x", overwrite=True)
    assert e.value.errno and e.value.filename == str(tmp_path)
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(PermissionError):
            g.write(ro / "x.g2o")
    with pytest.raises(FileNotFoundError):
        ls.read(tmp_path / "nope.g2o")
    assert not [p for p in tmp_path.iterdir() if ".loopsieve-" in p.name]  # no temporary left


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "loopsieve", *args], capture_output=True, text=True, cwd=cwd)


def _refused(p, message):
    assert p.returncode == 2, p.stdout + p.stderr
    assert message in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) <= 2, p.stderr


def test_outputs_are_checked_together_before_any_work(tmp_path):
    a = tmp_path / "a.g2o"
    ls.read("csail").write(a)
    before = _sha(a)
    os.link(a, tmp_path / "b.g2o")  # a hard link to the input
    _refused(_cli("optimize", "a.g2o", "-o", "b.g2o", "--force", cwd=tmp_path), "is the input file")
    os.symlink("a.g2o", tmp_path / "c.g2o")  # a symbolic link to the input
    _refused(_cli("optimize", "a.g2o", "-o", "c.g2o", "--force", cwd=tmp_path), "is the input file")
    _refused(_cli("optimize", "a.g2o", "-o", "x.g2o", "--tum", "x.g2o", cwd=tmp_path), "are the same file")
    _refused(_cli("optimize", "a.g2o", "-o", "y", "--json", "y", cwd=tmp_path), "are the same file")
    _refused(_cli("optimize", "a.g2o", "-o", "no/dir/x.g2o", cwd=tmp_path), "does not exist")
    os.symlink("nowhere.g2o", tmp_path / "dangling.g2o")
    _refused(_cli("optimize", "a.g2o", "-o", "dangling.g2o", cwd=tmp_path), "exists; pass --force")
    _refused(_cli("inject", "a.g2o", "-o", str(tmp_path), cwd=tmp_path), "is a folder")
    assert _sha(a) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.g2o", "b.g2o", "c.g2o", "dangling.g2o"]


def test_a_foreign_or_corrupt_store_is_refused_and_never_changed(tmp_path):
    import sqlite3

    foreign = tmp_path / "foreign.sqlite"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE notes (text TEXT)")
    db.commit()
    db.close()
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"SQLite format 3\x00" + b"\x13" * 200)  # a truncated / corrupt file
    text = tmp_path / "results.sqlite"
    text.write_text("not a database\n")
    for path in (foreign, junk, text):
        before = _sha(path)
        bench = _cli("bench", "--db", str(path), "-d", "csail", "-m", "l2", "--seeds", "1", cwd=tmp_path)
        _refused(bench, "not a loopsieve results store")
        report = _cli("report", str(path), "-o", str(tmp_path / "rep"), cwd=tmp_path)
        _refused(report, "not a loopsieve results store")
        assert _sha(path) == before, path
    assert not (tmp_path / "rep").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.sqlite", "junk.sqlite", "results.sqlite"]


def test_from_arrays_refuses_ids_a_cast_would_change():
    g = ls.read("csail")
    f, t = g.edge_from, g.edge_to
    args = (g.poses, f, t, g.measurements, g.information)
    ls.PoseGraph.from_arrays(g.poses, f.astype(float), t.astype(np.uint32), g.measurements, g.information)
    bad_f = f.astype(float)
    bad_f[3] = 0.5
    with pytest.raises(ls.GraphError, match=r"edge_from\[3\] = 0.5 is not an integer"):
        ls.PoseGraph.from_arrays(g.poses, bad_f, t, g.measurements, g.information)
    with pytest.raises(ls.GraphError, match="signed 64-bit"):
        ls.PoseGraph.from_arrays(*args, ids=np.arange(g.num_poses, dtype=np.uint64) + np.uint64(2**64 - 2000))
    with pytest.raises(ls.GraphError, match="integer vertex ids"):
        ls.PoseGraph.from_arrays(g.poses, f.astype(str), t, g.measurements, g.information)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "-1"], "seeds are integers in [0, 2^63)"),
        (["--seeds", "1-1000000"], "at most 100000 per sweep"),
        (["--outliers", "0"], "use the scheme 'none'"),
        (["-m", "dcs(phi=-1)"], "must be a finite value > 0"),
        (["-m", "sc(switch=cubic)"], "linear | sigmoid"),
        (["-d", "nonexistent-dataset"], "nonexistent-dataset"),
    ],
)
def test_a_sweep_is_validated_before_it_starts(tmp_path, args, message):
    base = {"-d": "csail", "-m": "l2"}
    for flag in ("-d", "-m"):
        if flag not in args:
            args = [flag, base[flag], *args]
    p = _cli("bench", "--db", "s.sqlite", *args, cwd=tmp_path)
    _refused(p, message)
    assert not (tmp_path / "s.sqlite").exists()


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "loopsieve", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


SPLIT = (  # two chains, only the first anchored: every solve of it fails
    "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 5 0 0\nVERTEX_SE2 3 6 0 0\n"
    "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n"
)


def test_exit_codes_tell_failed_work_from_bad_input(tmp_path):
    # did not converge: a warning and 0, or 1 with --strict (the outputs are written either way)
    r = _cli("optimize", "intel", "--max-iterations", "1", "-o", tmp_path / "a.g2o")
    assert r.returncode == 0 and "did not converge" in r.stderr
    r = _cli("optimize", "intel", "--max-iterations", "1", "-o", tmp_path / "b.g2o", "--strict")
    assert r.returncode == 1 and "did not converge" in r.stderr and (tmp_path / "b.g2o").exists()
    assert _cli("optimize", "intel", "-o", tmp_path / "c.g2o", "--strict").returncode == 0
    # a sweep whose runs fail: the rows are stored, the exit code is 1
    (tmp_path / "split.g2o").write_text(SPLIT)
    db = tmp_path / "r.sqlite"
    r = _cli(
        "bench",
        "--db",
        db,
        "-d",
        tmp_path / "split.g2o",
        "-s",
        "none",
        "--outliers",
        "0",
        "--seeds",
        "1",
        "-m",
        "l2",
        "-q",
    )
    assert r.returncode == 1 and "1 of 1 runs failed" in r.stderr, r.stderr
    assert db.exists()
    # bad input: 2
    assert _cli("optimize", "intel", "-m", "nosuch").returncode == 2
    assert _cli("optimize", "intel", "--nosuchoption").returncode == 2


def test_outputs_of_one_command_are_written_all_or_none(tmp_path):
    from loopsieve._files import together, write_text

    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old")
    with pytest.raises(RuntimeError):
        with together():
            write_text(a, "new", overwrite=True)
            ls.read("csail").write(b)
            raise RuntimeError("the work failed after the writes were asked for")
    assert a.read_text() == "old" and not b.exists()
    with pytest.raises(FileNotFoundError):  # the second target cannot be written: the first is kept
        with together():
            write_text(a, "new", overwrite=True)
            write_text(tmp_path / "missing" / "b.txt", "x", overwrite=True)
    assert a.read_text() == "old"
    with together():
        write_text(a, "new", overwrite=True)
        with together():  # joins the outer block
            ls.read("csail").write(b)
        assert a.read_text() == "old" and not b.exists()
    assert a.read_text() == "new" and ls.read(b).num_poses == ls.read("csail").num_poses
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # the CLI: a JSON report that cannot be written keeps the graph output from being written too
    if os.path.exists("/dev/full"):
        r = _cli("optimize", "csail", "-o", tmp_path / "g.g2o", "--json", "/dev/full", "--force")
        assert r.returncode == 2 and "No space left" in r.stderr and not (tmp_path / "g.g2o").exists()


def test_a_failed_report_leaves_nothing_and_a_report_is_whole(tmp_path, monkeypatch):
    import loopsieve.report as rep

    db = tmp_path / "r.sqlite"
    r = _cli("bench", "--db", db, "-d", "csail", "--outliers", "10", "--seeds", "1", "-m", "l2", "-q")
    assert r.returncode == 0, r.stderr

    def broken(db, out, rows, failed):
        (out / "summary.md").write_text("half")
        raise RuntimeError("disk gone")

    monkeypatch.setattr(rep, "_write_report", broken)
    with pytest.raises(RuntimeError):
        rep.report(db, tmp_path / "rep")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.sqlite"]  # no folder, no hidden stage
    monkeypatch.undo()
    index = rep.report(db, tmp_path / "rep")
    assert index.is_file() and (tmp_path / "rep" / "summary.csv").is_file()
    assert oct((tmp_path / "rep").stat().st_mode & 0o777) != oct(0o700) or os.umask(0o22) == 0o077
    (tmp_path / "rep" / "mine.txt").write_text("keep")  # --force: files replaced, others kept
    rep.report(db, tmp_path / "rep", overwrite=True)
    assert (tmp_path / "rep" / "mine.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.sqlite", "rep"]


def test_the_bench_cache_stays_in_its_folder(tmp_path):
    data, cache = tmp_path / "data", tmp_path / "cache"
    data.mkdir()
    ls.read("csail").write(data / "mine.g2o")
    for dataset in (data / "mine.g2o", "data/mine.g2o"):  # absolute, and relative with a folder
        r = _cli(
            "bench",
            "--db",
            "r.sqlite",
            "-d",
            dataset,
            "--outliers",
            "10",
            "--seeds",
            "1",
            "-m",
            "l2",
            "--cache",
            cache,
            "-q",
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in data.iterdir()) == ["mine.g2o"]
    names = sorted(p.name for p in cache.iterdir())
    assert len(names) == 2 and all(n.startswith("mine-random-10-1-") for n in names), names


def test_workers_follow_a_killed_bench(tmp_path):
    """kill -9 of `bench --jobs 2` takes its workers with it (they were left blocked)."""
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "loopsieve",
            "bench",
            "--db",
            str(tmp_path / "r.sqlite"),
            "-d",
            "intel",
            "--outliers",
            "10",
            "--seeds",
            "1-40",
            "-m",
            "l2",
            "-j",
            "2",
            "-q",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: list[int] = []
    deadline = time.time() + 60
    while len(workers) < 2 and time.time() < deadline:
        time.sleep(0.2)
        out = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True).stdout
        workers = [int(w) for w in out.split()]
    assert len(workers) >= 2, "the sweep started no workers"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 20
    alive = workers
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = [w for w in alive if os.path.exists(f"/proc/{w}") and "Z" not in _state(w)]
    assert not alive, f"workers {alive} outlived the killed sweep"


def _state(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def test_two_sweeps_may_share_a_store(tmp_path):
    db = tmp_path / "r.sqlite"
    args = ["bench", "--db", db, "-d", "csail", "--outliers", "10", "-m", "l2", "-q"]
    ps = [
        subprocess.Popen(
            [sys.executable, "-m", "loopsieve", *map(str, args), "--seeds", s],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for s in ("1-6", "3-8")
    ]
    for p in ps:
        _, e = p.communicate(timeout=300)
        assert p.returncode == 0, e
    import sqlite3

    con = sqlite3.connect(db)
    rows = con.execute("SELECT seed, status FROM runs ORDER BY seed").fetchall()
    con.close()
    assert rows == [(s, "ok") for s in range(1, 9)]


def test_a_store_waits_out_a_lock_answered_at_once():
    """SQLite can answer "database is locked" without calling the busy handler (another sweep
    switching the journal mode as it closes); the store retries for a bounded time, and raises
    anything else at once."""
    import sqlite3

    from loopsieve.bench.store import _retry_locked

    calls = []

    def locked_twice():
        calls.append(1)
        if len(calls) < 3:
            raise sqlite3.OperationalError("database is locked")
        return "opened"

    assert _retry_locked(locked_twice) == "opened" and len(calls) == 3

    def broken():
        calls.append(1)
        raise sqlite3.OperationalError("no such table: runs")

    calls.clear()
    with pytest.raises(sqlite3.OperationalError, match="no such table"):
        _retry_locked(broken)
    assert len(calls) == 1

    def always_locked():
        raise sqlite3.OperationalError("database is locked")

    with pytest.raises(sqlite3.OperationalError, match="locked"):
        _retry_locked(always_locked, seconds=0.1)
