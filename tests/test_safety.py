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
