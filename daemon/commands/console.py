"""Rich consoles shared by the commands: results on stdout, messages and progress on stderr."""

from rich.console import Console

__all__ = ["console", "err_console"]

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)
