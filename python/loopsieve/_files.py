"""Writing files without overwriting what the user has (one rule for every writer)."""

from __future__ import annotations

import os
import pathlib
from typing import Union

PathLike = Union[str, "os.PathLike[str]"]


def writable(path: PathLike, overwrite: bool) -> pathlib.Path:
    """``path`` as a Path; raises FileExistsError if it exists and ``overwrite`` is false."""
    path = pathlib.Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True (CLI: --force) to replace it")
    return path


def write_text(path: PathLike, text: str, overwrite: bool) -> pathlib.Path:
    """Writes ``text`` to ``path`` under the rule of :func:`writable`."""
    path = writable(path, overwrite)
    path.write_text(text)
    return path
