"""Exit codes and the error hierarchy of rths: one root, each error knowing its exit code and
its user message.

A :class:`RthsError` is a user-facing condition (bad input, a missing file, a fault); the
command line prints its message without a traceback and exits with :attr:`RthsError.exit_code`.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ConfigError", "ExitCode", "FieldError", "InputError", "RthsError"]


class ExitCode(IntEnum):
    """Exit status of every ``rths`` command."""

    OK = 0
    FAILURE = 1
    """An unexpected internal failure (a bug): a traceback was logged."""
    USAGE = 2
    """Bad input from the user: config, option, file, model folder. Nothing was started."""
    STARTUP_FAILURE = 3
    """A node, the transport or the hardware failed to come up."""
    ABORTED = 4
    """A run was aborted by the supervisor's deadline policy; the rig was stopped safely."""
    FAULT = 5
    """A fault during a run (a node vanished, an interlock tripped); the rig was stopped safely."""
    CHECK_FAILED = 6
    """``rths doctor``: a check of the machine failed (the table names it)."""
    DEGRADED = 7
    """A run completed, but missed more of its deadlines than ``loop.miss_budget`` allows."""
    INTERRUPTED = 130
    """Stopped by the user (Ctrl-C / SIGTERM) before the planned end; logs were finished."""


class RthsError(Exception):
    """Root of every error rths reports to a user."""

    exit_code: ExitCode = ExitCode.FAILURE


class InputError(RthsError):
    """Bad input: an option, a file, a folder, a value out of range. Nothing was written."""

    exit_code = ExitCode.USAGE


class FieldError:
    """One invalid field of a configuration: where, what value, and why."""

    __slots__ = ("location", "reason", "value")

    def __init__(self, location: str, value: object, reason: str) -> None:
        self.location = location
        self.value = value
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.location} = {self.value!r}: {self.reason}"

    def __repr__(self) -> str:
        return f"FieldError({self.location!r}, {self.value!r}, {self.reason!r})"


class ConfigError(InputError):
    """An invalid configuration file; :attr:`errors` lists every bad field."""

    def __init__(self, source: str, errors: list[FieldError]) -> None:
        self.source = source
        self.errors = errors
        lines = "\n".join(f"  {e}" for e in errors)
        super().__init__(f"invalid configuration {source}:\n{lines}")

    def with_origins(self, origins: dict[str, str]) -> ConfigError:
        """The same errors, each field set by a command-line option named by it:
        ``{"loop.duration_s": "--duration"}`` gives ``--duration (loop.duration_s) = …``."""
        errors = [
            FieldError(f"{origins[e.location]} ({e.location})", e.value, e.reason)
            if e.location in origins
            else e
            for e in self.errors
        ]
        return ConfigError(self.source, errors)
