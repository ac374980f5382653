"""``rths doctor``: check this machine for a bench (table or JSON; exit 6 on a failed check)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from daemon.commands.console import console, err_console
from daemon.commands.options import ConfigOption, JsonOption
from daemon.errors import ExitCode, RthsError

__all__ = ["register"]

_STYLE = {"pass": "green", "warn": "yellow", "fail": "bold red"}


def _run(*, config: Path | None, as_json: bool, timeout: float) -> int:
    from daemon.config.root import load_config
    from daemon.workflows.doctor import run_doctor

    label = str(config) if config is not None else "bundled defaults"
    cfg, error = None, None
    try:
        cfg = load_config(config)
    except RthsError as exc:
        error = str(exc)
    with err_console.status("rths doctor", spinner="dots") as status:
        rep = run_doctor(
            cfg,
            label,
            error,
            zenoh_timeout_s=timeout,
            progress=None if as_json else lambda name: status.update(f"checking {name}"),
        )
    if as_json:
        typer.echo(json.dumps(rep.as_dict(), indent=2, default=str))
    else:
        c = rep.counts
        t = Table(
            title=escape(
                f"rths doctor ({label}): {c['pass']} pass, {c['warn']} warn, {c['fail']} fail"
            ),
            title_justify="left",
        )
        t.add_column("check", style="bold", no_wrap=True)
        t.add_column("", no_wrap=True)
        t.add_column("detail")
        for ch in rep.checks:
            s = _STYLE[ch.status]
            t.add_row(ch.name, f"[{s}]{ch.status}[/]", escape(ch.detail))
        console.print(t)
    return int(ExitCode.OK if rep.ok else ExitCode.CHECK_FAILED)


def doctor(
    config: ConfigOption = None,
    timeout: Annotated[
        float,
        typer.Option(
            "--timeout", min=0.1, max=60.0, help="Zenoh reachability timeout per endpoint (s)."
        ),
    ] = 2.0,
    as_json: JsonOption = False,
) -> int:
    """Check this machine for a bench: rights, timers, disk, security, Zenoh, model.

    Python and packages, clock source, real-time rights (SCHED_FIFO, memory lock), CPU
    isolation and governor, timer lateness, disk for the logs, security of the Zenoh
    endpoints and certificates, Zenoh reachability, the LSTM model.

    Each check passes, warns (runs, but with worse timing or protection) or fails (a test
    cannot run as configured). Exit 0 when nothing fails, 6 when a check failed.
    """
    return _run(config=config, as_json=as_json, timeout=timeout)


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)
