"""Writing files without overwriting what the user has (one rule for every writer), atomically: the
engine's writer puts the text in a temporary file beside the target, flushes it and renames it over
the target, so a kill at any moment leaves the old file or the new one, never a mix."""

from __future__ import annotations

import os
import pathlib
from typing import Union

from . import _core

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
    _core.write_atomic(str(path), text)
    return path
