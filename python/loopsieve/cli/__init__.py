"""The ``loopsieve`` command line. Each command is a thin call into the Python API.

The typer :data:`app`, the consoles and the shared helpers are in :mod:`._common`; each command group
is a module that registers its commands on ``app`` when imported (and imports only ``_common`` and the
library): :mod:`.graph` (info, convert, datasets, methods), :mod:`.optimize`, :mod:`.online` (replay),
:mod:`.inject` (clean, inject), :mod:`.evaluate`, :mod:`.bench` (bench, report, plot).
"""

from __future__ import annotations

from rich.markup import escape

from . import bench, evaluate, generate, graph, inject, online, optimize  # noqa: F401 (importing registers the commands)
from ._common import app

__all__ = ["app", "main"]

#: The order ``loopsieve --help`` lists the commands in (typer lists them in registration order, which
#: here is the import order of the modules above).
COMMANDS = (
    "info",
    "optimize",
    "replay",
    "clean",
    "inject",
    "generate",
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
    """The command line. Exit codes: 0 success, 1 the work failed (``optimize --strict`` did not
    converge, a sweep with failed runs), 2 bad input or usage. An error of the operating system
    (a full disk, a permission) ends as one line with code 2; an unexpected error as one line with
    code 1 (``LOOPSIEVE_DEBUG=1`` shows its traceback)."""
    import os
    import sys

    from ._common import _os_message, err

    try:  # typer ≥ 0.2x runs on its own copy of click; older ones on click itself
        from typer._click import exceptions as click_errors
    except ImportError:  # pragma: no cover
        from click import exceptions as click_errors

    try:
        code = app(standalone_mode=False)  # a command's typer.Exit(code) comes back as its code
    except click_errors.NoArgsIsHelpError:  # `loopsieve` alone: the help was printed
        sys.exit(0)
    except click_errors.UsageError as e:  # one line, like every other error
        where = f"`{e.ctx.command_path} --help`" if e.ctx is not None else "`loopsieve --help`"
        err.print(f"[bold red]error:[/] {escape(e.format_message())} (see {escape(where)})", highlight=False)
        sys.exit(2)
    except (KeyboardInterrupt, getattr(click_errors, "Abort", KeyboardInterrupt)):  # Ctrl-C
        err.print("[bold red]error:[/] interrupted", highlight=False)
        sys.exit(130)
    except OSError as e:
        err.print(f"[bold red]error:[/] {escape(_os_message(e))}", highlight=False)
        sys.exit(2)
    except Exception as e:  # a bug: one line, and the way to see more
        if os.environ.get("LOOPSIEVE_DEBUG"):
            raise
        err.print(
            f"[bold red]error:[/] internal error {escape(type(e).__name__)}: {escape(str(e))} "
            "(LOOPSIEVE_DEBUG=1 shows the traceback; please report it)",
            highlight=False,
        )
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
