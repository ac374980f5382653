"""``rths inspect`` and ``rths recover``: look at an MCAP log, and repair one cut by a crash."""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.progress import BarColumn, DownloadColumn, Progress, TimeRemainingColumn
from rich.table import Table

from daemon.commands.console import console, err_console
from daemon.commands.options import JsonOption
from daemon.log.reader import LogReader
from daemon.log.recover import recover
from daemon.log.summary import LogSummary, summarize

__all__ = ["LogArg", "progress_bar", "quiet_reader", "register"]

LogArg = Annotated[Path, typer.Argument(help="An rths MCAP log (.mcap), complete or cut short.")]
_PROGRESS_BYTES = 16 * 1024 * 1024


@contextlib.contextmanager
def quiet_reader() -> Iterator[None]:
    """The command prints the truncation warning itself, once, in its own words."""
    lg = logging.getLogger("rths.logs")
    old = lg.level
    lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        lg.setLevel(old)


@contextlib.contextmanager
def progress_bar(size: int, what: str, quiet: bool) -> Iterator[Any]:
    """A progress bar over ``size`` bytes on stderr, yielding its ``(done, total)`` callback;
    None (no bar) when ``quiet`` or for a file under 16 MiB."""
    if quiet or size < _PROGRESS_BYTES:
        yield None
        return
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        DownloadColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task(what, total=size)
        yield lambda done, total: bar.update(task, completed=done)


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _print_summary(s: LogSummary) -> None:
    head = Table(title=f"rths log {s.path}", show_header=False, title_justify="left")
    head.add_column(style="bold")
    head.add_column()
    versions = ", ".join(f"{k[8:]} {v}" for k, v in s.run.items() if k.startswith("version."))
    head.add_row("run id", _fmt(s.run_id))
    head.add_row("started", s.run.get("start_utc", "–") + f"  on {s.run.get('host', '?')}")
    head.add_row("versions", versions or "–")
    if s.rt:
        head.add_row("RT settings", ", ".join(f"{k}={v}" for k, v in s.rt.items()))
    if s.rig:
        head.add_row("rig", escape(f"{s.rig['backend']} ({s.rig['endpoint']})"))
    if s.config:
        head.add_row("config", ", ".join(f"{k}={v}" for k, v in list(s.config.items())[:12]))
    head.add_row("duration", f"{s.duration_s:.3f} s")
    steps = f"{s.steps}"
    if s.steps:
        steps += f"  (k = {s.first_step} … {s.last_step}"
        steps += f", {s.missing_steps} missing)" if s.missing_steps else ")"
    head.add_row("steps", steps)
    misses = f"{s.deadline_misses}"
    if s.miss_steps:
        shown = ", ".join(map(str, s.miss_steps[:10]))
        more = " …" if s.deadline_misses > 10 else ""
        misses += f"  at steps {shown}{more}; {s.held_steps} held"
    head.add_row("deadline misses", misses)
    if s.ats:
        a = s.ats
        head.add_row(
            "ATS at end",
            f"a0 = {_fmt(a['a0'])}, a1 = {_fmt(a['a1'])} s, a2 = {_fmt(a['a2'])} s²"
            f"  (step {a['step']})",
        )
    outcome = "[red]aborted[/]" if s.aborted else "[green]clean[/]"
    head.add_row("outcome", f"{outcome}: {s.reason or '–'}")
    console.print(head)

    lat = Table(title="latency (µs)", title_justify="left")
    for col in ("", "count", "p50", "p99", "p99.9", "max"):
        lat.add_column(col, justify="right" if col else "left")
    rows = [("step", s.latency_us)] + [(f"hop {k}", v) for k, v in s.hops_us.items()]
    rows += [(f"compute {k}", v) for k, v in s.compute_us.items()]
    for name, d in rows:
        if d.get("count"):
            lat.add_row(
                name, str(d["count"]), *(_fmt(d[k], 6) for k in ("p50", "p99", "p999", "max"))
            )
    console.print(lat)

    if s.peaks:
        pk = Table(title="peak responses", title_justify="left")
        for col in ("signal", "|peak|", "at step", "t (s)"):
            pk.add_column(col, justify="left" if col == "signal" else "right")
        for name, p in s.peaks.items():
            pk.add_row(name, _fmt(p["abs_max"]), str(p["step"]), f"{p['t']:.3f}")
        console.print(pk)

    serious = [e for e in s.events if e.get("severity") in ("WARNING", "FAULT", "INTERLOCK")]
    if serious or s.rejected_inputs:
        ev = Table(title="faults, interlocks, warnings", title_justify="left")
        for col in ("severity", "node", "reason", "step", "message"):
            ev.add_column(col)
        for e in serious[:50]:
            ev.add_row(
                e.get("severity", "?"),
                e.get("node", "?"),
                e.get("reason", "?"),
                _fmt(e.get("step")),
                e.get("message", ""),
            )
        for node, st in s.rejected_inputs.items():
            if st.get("rejected"):
                reasons = ", ".join(f"{k} {v}" for k, v in st.get("by_reason", {}).items())
                ev.add_row("INPUT", node, "MALFORMED_INPUT", "–", f"{st['rejected']}: {reasons}")
        console.print(ev)


def inspect_log(log: LogArg, as_json: JsonOption = False) -> None:
    """Summarise a log: run, versions, config, steps, deadline misses, latency p50/p99/p99.9/max
    per hop and per step, faults and interlocks, peak responses, ATS coefficients at the end.

    A log cut short by a crash is read up to its last complete chunk, with a warning saying
    where it ends. Exit 2 if the file is not an rths MCAP log.
    """
    with quiet_reader():
        reader = LogReader(log)
        with progress_bar(reader.file_size, "reading", as_json) as progress:
            s = summarize(reader, progress=progress)
    if as_json:
        typer.echo(json.dumps(s.as_dict(), indent=2, default=str))
    else:
        _print_summary(s)
    if s.truncation is not None:
        err_console.print(f"[yellow]warning:[/] {s.truncation.describe()}", highlight=False)


def recover_log(
    log: LogArg,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Recovered file.", show_default="LOG.recovered.mcap"),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace OUT if it exists.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Write a complete MCAP file (summary, indexes) from a log cut short by a crash: every
    message of every complete chunk, the metadata and the attachments, plus a
    ``rths.recovery`` record saying where the source ended."""
    target = out if out is not None else log.with_name(log.stem + ".recovered.mcap")
    with quiet_reader():
        rep = recover(log, target, overwrite=force)
    t = rep.truncation
    if as_json:
        d = {
            "source": rep.source,
            "output": rep.output,
            "messages": rep.messages,
            "total_messages": rep.total_messages,
            "attachments": rep.attachments,
            "source_complete": rep.source_complete,
            "truncation": None if t is None else dict(t.__dict__) | {"message": t.describe()},
        }
        typer.echo(json.dumps(d, indent=2))
        return
    tab = Table(title=f"recovered {rep.output}", title_justify="left")
    tab.add_column("topic")
    tab.add_column("messages", justify="right")
    for topic, n in sorted(rep.messages.items()):
        tab.add_row(topic, str(n))
    tab.add_row("[bold]total[/]", f"[bold]{rep.total_messages}[/]")
    console.print(tab)
    if t is None:
        console.print("the source was complete; the copy is identical in content")
    else:
        err_console.print(f"[yellow]source:[/] {t.describe()}", highlight=False)


def register(app: typer.Typer) -> None:
    app.command("inspect")(inspect_log)
    app.command("recover")(recover_log)
