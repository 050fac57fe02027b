"""Nothing the user has is lost: outputs are replaced atomically, errors keep their real kind."""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time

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
