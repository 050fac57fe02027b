"""benchmarks/RESULTS.md is one file with a section per benchmark between HTML-comment markers;
each benchmark rewrites only its own section."""

from __future__ import annotations

import pathlib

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
