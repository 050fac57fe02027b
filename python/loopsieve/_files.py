"""Writing files without overwriting what the user has (one rule for every writer), atomically: the
engine's writer puts the text in a temporary file beside the target, flushes it and renames it over
the target, so a kill at any moment leaves the old file or the new one, never a mix.

A command with several outputs writes them :func:`together`: inside the block every write is held,
and at its end all are written by the engine's ``write_all_atomic`` (each to a flushed temporary
file, then all renamed), so a failure anywhere — in the work or in writing any one of them — leaves
every target as it was."""

from __future__ import annotations

import contextlib
import contextvars
import os
import pathlib
from collections.abc import Iterator
from typing import Optional, Union

from . import _core

PathLike = Union[str, "os.PathLike[str]"]

_held: contextvars.ContextVar[Optional[list[tuple[str, bytes]]]] = contextvars.ContextVar(
    "loopsieve_held_writes", default=None
)


@contextlib.contextmanager
def together() -> Iterator[None]:
    """Holds every write made inside the block (by :func:`write_text`, :func:`write_bytes`,
    ``PoseGraph.write``) and writes them all at its end, or none if the block raises. A block inside
    another joins the outer one."""
    if _held.get() is not None:
        yield
        return
    held: list[tuple[str, bytes]] = []
    token = _held.set(held)
    try:
        yield
    finally:
        _held.reset(token)
    _core.write_all_atomic(held)


def writable(path: PathLike, overwrite: bool) -> pathlib.Path:
    """``path`` as a Path; raises FileExistsError if it exists and ``overwrite`` is false."""
    path = pathlib.Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True (CLI: --force) to replace it")
    return path


def holding() -> bool:
    """Whether writes are being held by :func:`together`."""
    return _held.get() is not None


def write_bytes(path: PathLike, data: bytes, overwrite: bool) -> pathlib.Path:
    """Writes ``data`` to ``path`` under the rule of :func:`writable` (held inside :func:`together`)."""
    path = writable(path, overwrite)
    held = _held.get()
    if held is not None:
        held.append((str(path), data))
    else:
        _core.write_atomic(str(path), data)
    return path


def write_text(path: PathLike, text: str, overwrite: bool) -> pathlib.Path:
    """Writes ``text`` (UTF-8) to ``path`` under the rule of :func:`writable`."""
    return write_bytes(path, text.encode("utf-8"), overwrite)


def json_text(data) -> str:
    """``data`` as the JSON text of every JSON file loopsieve writes: indented by 2, a final newline."""
    import json

    return json.dumps(data, indent=2) + "\n"


def write_json(path: PathLike, data, overwrite: bool) -> pathlib.Path:
    """Writes ``data`` as :func:`json_text` to ``path`` under the rule of :func:`writable`."""
    return write_text(path, json_text(data), overwrite)


def read_json(path: PathLike, what: str = "file"):
    """The JSON value in ``path``; a file that is not UTF-8 or not JSON raises ValueError naming the
    file, the place and the fix (``what`` names the file's role in the message)."""
    import json

    path = pathlib.Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(
            f"{what} {path} is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); "
            "save it as UTF-8 JSON"
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} {path} is not JSON: line {e.lineno} column {e.colno}: {e.msg}") from None
