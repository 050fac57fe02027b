"""benchmarks/RESULTS.md is one file with a section per benchmark between HTML-comment markers;
each benchmark rewrites only its own section. Also the benchmarks' child-process runner."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

RESULTS = pathlib.Path(__file__).resolve().parent / "RESULTS.md"


def write_section(name: str, body: str) -> pathlib.Path:
    """Replaces (or appends) the section ``<!-- name:begin --> … <!-- name:end -->`` with ``body``."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    section = f"{begin}\n{body.rstrip()}\n{end}"
    old = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    if begin in old:
        new = old[: old.index(begin)] + section + old[old.index(end) + len(end) :]
    else:
        new = old.rstrip() + "\n\n" + section + "\n"
    RESULTS.write_text(new)
    return RESULTS


def run_child(script: str, args: list, *, baseline: str | None = None, env: dict | None = None) -> dict:
    """Runs ``python script --child ARGS`` in a fresh process (``PYTHONPATH=baseline`` first when
    given: an earlier build installed with ``pip install --no-deps --target DIR``; ``env``: more
    variables) from the script's directory and returns its last stdout line, parsed as JSON."""
    full = dict(os.environ, **(env or {}))
    if baseline:
        full["PYTHONPATH"] = baseline + os.pathsep + full.get("PYTHONPATH", "")
    cmd = [sys.executable, script, "--child", *map(str, args)]
    out = subprocess.run(
        cmd, capture_output=True, text=True, env=full, check=True, cwd=pathlib.Path(script).parent
    )
    return json.loads(out.stdout.strip().splitlines()[-1])
