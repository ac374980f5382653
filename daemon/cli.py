"""The ``rths`` command line: thin typer commands over one function each.

Commands live in :mod:`daemon.commands` modules, each exposing a ``register(app)`` that adds its
commands or sub-apps. A user's mistake (an :class:`~daemon.errors.RthsError`) is printed without a
traceback and sets the exit code named in :mod:`daemon.errors`.
"""

from __future__ import annotations

import errno
import sys
from types import ModuleType

import typer

from daemon import __version__
from daemon.commands import register_all
from daemon.commands.console import err_console, print_error
from daemon.errors import ExitCode, RthsError

__all__ = ["app", "main"]

_CANNOT_WRITE = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}
)
"""OSError numbers that say where a command writes is full or closed to it: reported as an
input error naming the file, not as a bug."""

app = typer.Typer(
    name="rths",
    help="Real-time hybrid simulation: train, suspension bridge, MR damper at 500 Hz.",
    no_args_is_help=False,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rths {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Real-time hybrid simulation controller (rths)."""


register_all(app)


def _click_exceptions() -> ModuleType:
    """Click's exception module: typer >= 0.20 vendors click as ``typer._click``."""
    try:
        from typer._click import exceptions
    except ImportError:  # pragma: no cover - older typer on the real click
        from click import exceptions
    return exceptions


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns (and exits with) the process exit code."""
    try:
        rv = app(args=argv, standalone_mode=False)
    except RthsError as exc:
        print_error(str(exc))
        code = int(exc.exit_code)
    except typer.Exit as exc:
        code = int(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted")
        code = int(ExitCode.INTERRUPTED)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        code = int(ExitCode.INTERRUPTED)
    except OSError as exc:
        if exc.errno not in _CANNOT_WRITE:
            raise
        # the commands check their outputs before any work; this is a disk that filled up or
        # a permission that changed while they wrote
        where = f"{exc.filename}: " if exc.filename else ""
        print_error(f"cannot write {where}{exc.strerror or exc}")
        code = int(ExitCode.USAGE)
    except Exception as exc:  # click usage errors and the like
        click_exceptions = _click_exceptions()
        if isinstance(exc, click_exceptions.NoArgsIsHelpError):
            exc.show()
            code = 0
        elif isinstance(exc, click_exceptions.ClickException):
            exc.show()
            code = int(ExitCode.USAGE)
        else:
            raise
    else:
        code = rv if isinstance(rv, int) else 0
    if argv is None:
        sys.exit(code)
    return code


if __name__ == "__main__":  # pragma: no cover
    main()
