"""Rich consoles shared by the commands: results on stdout, messages and progress on stderr.

Neither replaces ``:name:`` by an emoji (``root:x:0`` stays as it is). Rich markup is
interpreted in the commands' own strings only: a user's or the system's text (a path, an
error, a log's message) goes through :func:`rich.markup.escape` or a :class:`~rich.text.Text`,
and errors and warnings are printed by :func:`print_error` / :func:`print_warning`, which
interpret nothing and do not wrap.
"""

from rich.console import Console
from rich.text import Text

__all__ = ["console", "err_console", "print_error", "print_warning"]

console = Console(highlight=False, emoji=False)
err_console = Console(stderr=True, highlight=False, emoji=False)


def _labelled(label: str, style: str, message: str) -> None:
    err_console.print(Text.assemble((label, style), " ", message), soft_wrap=True)


def print_error(message: str) -> None:
    """``error: MESSAGE`` on stderr, the message printed literally."""
    _labelled("error:", "bold red", message)


def print_warning(message: str) -> None:
    """``warning: MESSAGE`` on stderr, the message printed literally."""
    _labelled("warning:", "yellow", message)
