"""The ``loopsieve`` command line. Each command is a thin call into the Python API.

The typer :data:`app`, the consoles and the shared helpers are in :mod:`._common`; each command group
is a module that registers its commands on ``app`` when imported (and imports only ``_common`` and the
library): :mod:`.graph` (info, convert, datasets, methods), :mod:`.optimize`, :mod:`.inject` (clean,
inject), :mod:`.evaluate`, :mod:`.bench` (bench, report, plot).
"""

from __future__ import annotations

from . import bench, evaluate, graph, inject, optimize  # noqa: F401 (importing registers the commands)
from ._common import app

__all__ = ["app", "main"]

#: The order ``loopsieve --help`` lists the commands in (typer lists them in registration order, which
#: here is the import order of the modules above).
COMMANDS = (
    "info",
    "optimize",
    "clean",
    "inject",
    "evaluate",
    "convert",
    "datasets",
    "methods",
    "bench",
    "report",
    "plot",
)


def _command_rank(command) -> int:
    name = command.name or command.callback.__name__
    return COMMANDS.index(name) if name in COMMANDS else len(COMMANDS)


app.registered_commands.sort(key=_command_rank)


def main() -> None:
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
