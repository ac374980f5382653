"""``rths run`` (one RTHS test, all nodes) and ``rths node`` (one node, for multi-host runs)."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from daemon.commands.console import console, err_console
from daemon.commands.options import ConfigOption, JsonOption
from daemon.config.root import RthsConfig, config_from_mapping, load_config
from daemon.errors import InputError

__all__ = ["register"]

NODE_NAMES = ("numerical", "controller", "rig")


def _with_duration(cfg: RthsConfig, duration: float | None, source: str) -> RthsConfig:
    if duration is None:
        return cfg
    data = cfg.model_dump(mode="json")
    data["loop"]["duration_s"] = duration
    return config_from_mapping(data, f"{source} with --duration {duration:g}")


def _log_to_file(path: Path) -> logging.Handler:
    h = logging.FileHandler(path, encoding="utf-8")
    h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    lg = logging.getLogger("rths")
    lg.setLevel(logging.INFO)
    lg.addHandler(h)
    return h


def _run(
    *,
    config: Path | None,
    duration: float | None,
    record: Path | None,
    no_record: bool,
    run_id: str | None,
    as_json: bool,
    live: bool = False,
    live_port: int = 8765,
    live_host: str = "127.0.0.1",
) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from daemon.loop.launcher import LiveView, run_loop
    from daemon.loop.report import summary, summary_table

    source = str(config) if config is not None else "bundled defaults"
    cfg = _with_duration(load_config(config), duration, source)
    if record is not None and record.suffix != ".mcap":
        raise InputError(f"--record {record}: the log file must end in .mcap")
    rec: Path | bool = False if no_record else (record if record is not None else True)
    show = not as_json and err_console.is_terminal
    progress = Progress(
        TextColumn("[bold]rths run[/]"),
        BarColumn(),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
        disable=not show,
        refresh_per_second=2,
    )
    task = progress.add_task("run", total=max(1, round(cfg.loop.duration_s / cfg.step_dt)))

    def live_ready(url: str) -> None:
        err_console.print(
            f"live view: Foxglove, Open connection, Foxglove WebSocket, {url} "
            "(layout deploy/foxglove-layout.json)",
            highlight=False,
            markup=False,
        )

    view = LiveView(live_host, live_port, live_ready) if live else None
    with progress:
        res = run_loop(
            cfg,
            run_id=run_id,
            record=rec,
            progress=lambda done, total: progress.update(task, completed=done, total=total),
            source=source,
            live=view,
        )
    s = summary(res)
    if as_json:
        typer.echo(json.dumps(s, indent=2, default=str))
    else:
        console.print(summary_table(s))
        for name, tail in res.child_tails.items():
            if tail:
                err_console.print(f"[bold]last lines of {name}.log:[/]\n{tail}", highlight=False)
    return res.exit_code


def run(
    config: ConfigOption = None,
    duration: Annotated[
        float | None,
        typer.Option(
            "--duration",
            "-d",
            min=0.002,
            help="Run length (s of simulated time); overrides loop.duration_s (default 10 s).",
            show_default=False,
        ),
    ] = None,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record",
            "-r",
            help="MCAP log to write (default runs/<run_id>.mcap, record.path).",
            show_default=False,
        ),
    ] = None,
    no_record: Annotated[bool, typer.Option("--no-record", help="Write no MCAP log.")] = False,
    run_id: Annotated[
        str | None,
        typer.Option("--run-id", help="Run id (key namespace); default: time + random."),
    ] = None,
    as_json: JsonOption = False,
    live: Annotated[
        bool,
        typer.Option(
            "--live", help="Serve the records to Foxglove as they are written (rths live)."
        ),
    ] = False,
    live_port: Annotated[
        int,
        typer.Option(
            "--live-port", min=0, max=65535, help="With --live: WebSocket port (0: a free one)."
        ),
    ] = 8765,
    live_host: Annotated[
        str, typer.Option("--live-host", help="With --live: address to serve on.")
    ] = "127.0.0.1",
) -> int:
    """Run one real-time hybrid test: start every node, pace the steps, record, stop safely."""
    return _run(
        config=config,
        duration=duration,
        record=record,
        no_record=no_record,
        run_id=run_id,
        as_json=as_json,
        live=live,
        live_port=live_port,
        live_host=live_host,
    )


def node(
    name: Annotated[str, typer.Argument(help="numerical, controller or rig.")],
    config: ConfigOption = None,
    run_id: Annotated[
        str, typer.Option("--run-id", help="The run id the supervisor uses (rths run --run-id).")
    ] = "",
    connect: Annotated[
        list[str] | None,
        typer.Option(
            "--connect",
            help="Zenoh endpoint of the supervisor, e.g. tcp/10.0.0.1:7460 (repeatable); "
            "default zenoh.connect, else zenoh.listen.",
            show_default=False,
        ),
    ] = None,
) -> int:
    """Start one node of a run (for nodes on other machines); it serves one run, then exits."""
    from daemon.loop.node import run_node
    from daemon.loop.nodes import node_class
    from messages.keys import validate_run_id

    if name not in NODE_NAMES:
        raise InputError(f"unknown node {name!r}; nodes are {', '.join(NODE_NAMES)}")
    if not run_id:
        raise InputError("--run-id is required: the id of the run this node serves")
    try:
        validate_run_id(run_id)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    cfg = load_config(config)
    eps = list(connect) if connect else None
    if eps is None and cfg.zenoh.connect is None and not cfg.zenoh.routers:
        from daemon.transport.session import _split

        if all((p := _split(ep)) is not None and p[2] == 0 for ep in cfg.zenoh.listen):
            raise InputError(
                "no endpoint to reach the supervisor: give --connect or a fixed port in "
                "zenoh.listen / zenoh.connect"
            )
    from daemon.transport.checks import check_transport

    check_transport(cfg.zenoh, cfg.zenoh.node_listen)  # before any session: TLS files, routers
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    lg = logging.getLogger("rths")
    lg.setLevel(logging.INFO)
    lg.addHandler(handler)
    return run_node(node_class(name)(cfg), cfg, run_id, eps)


_RUN_HELP = (
    "Run one real-time hybrid test: start every node, pace the steps, record, stop safely.\n\n"
    "With no options: a short virtual test (10 s of the crossing at 500 Hz) on the bundled "
    "defaults, logged to runs/<run_id>.mcap (node logs in runs/<run_id>.logs/).\n\n"
    "Exit codes: 0 a clean run, 2 bad input (nothing started), 3 a node did not come up, "
    "4 aborted by the deadline policy, 5 a fault (a node vanished or reported one), "
    "130 interrupted (Ctrl-C, SIGTERM; a second Ctrl-C skips the graceful waits)."
)


def register(app: typer.Typer) -> None:
    app.command("run", help=_RUN_HELP)(run)
    app.command("node")(node)
