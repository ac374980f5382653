"""``rths run`` (one RTHS test, all nodes) and ``rths node`` (one node, for multi-host runs)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer
from rich.text import Text

from daemon.commands.console import console, err_console
from daemon.commands.options import (
    ConfigOption,
    DurationOption,
    JsonOption,
    NoRecordOption,
    RecordOption,
)
from daemon.errors import ConfigError, InputError

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.loop.launcher import RunResult
    from daemon.loop.preflight import Preflight
    from daemon.loop.site import SiteSession
    from daemon.transport.link import Link

__all__ = ["RunPlan", "plan_run", "register", "report_result"]


@dataclass(frozen=True)
class RunPlan:
    """A run as the command line asks for it: the configuration with the options applied."""

    cfg: RthsConfig
    source: str
    """The configuration's name for messages, with the options that changed it."""
    record: Path | bool
    """A log path (--record), True for record.path, False for no log (--no-record)."""
    origins: dict[str, str]
    """Config field → the option that set it, for messages (a CLI option is not the file)."""

    def preflight(self, run_id: str) -> Preflight:
        """The checks of :func:`daemon.loop.preflight.preflight` for this run; nothing starts."""
        from daemon.loop.preflight import preflight, record_path_for

        try:
            path = record_path_for(self.cfg, self.record, run_id)
            return preflight(self.cfg, self.source, record_path=path)
        except ConfigError as exc:
            raise exc.with_origins(self.origins) from None


def plan_run(
    config: Path | None, duration: float | None, record: Path | None, no_record: bool
) -> RunPlan:
    """Load the configuration and apply ``--duration``, ``--record`` and ``--no-record``."""
    from daemon.config.root import config_from_mapping, load_config

    if record is not None and no_record:
        raise InputError(f"--record {record} and --no-record contradict each other: give one")
    source = str(config) if config is not None else "bundled defaults"
    cfg = load_config(config)
    origins: dict[str, str] = {}
    given: list[str] = []
    if duration is not None:
        origins["loop.duration_s"] = "--duration"
        given.append(f"--duration {duration:g}")
    if record is not None:
        origins["record.path"] = "--record"
        given.append(f"--record {record}")
    if no_record:
        given.append("--no-record")
    if given:
        source = f"{source} with {' '.join(given)}"
    if duration is not None:
        data = cfg.model_dump(mode="json")
        data["loop"]["duration_s"] = duration
        try:
            cfg = config_from_mapping(data, source)
        except ConfigError as exc:
            raise exc.with_origins(origins) from None
    rec: Path | bool = False if no_record else (record if record is not None else True)
    return RunPlan(cfg, source, rec, origins)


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

    plan = plan_run(config, duration, record, no_record)
    cfg = plan.cfg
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

    def started(run_id: str, endpoints: list[str], run_file: Path | None) -> None:
        where = f"; announced in {run_file}" if run_file is not None else ""
        err_console.print(
            f"run {run_id}: records on Zenoh at {', '.join(endpoints)}{where} "
            "(rths echo /rths/step, rths live)",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )

    view = LiveView(live_host, live_port, live_ready) if live else None
    with progress:
        try:
            res = run_loop(
                cfg,
                run_id=run_id,
                record=plan.record,
                progress=lambda done, total: progress.update(task, completed=done, total=total),
                source=plan.source,
                live=view,
                on_start=started,
            )
        except ConfigError as exc:  # preflight: name the options that set a bad value
            raise exc.with_origins(plan.origins) from None
    return report_result(res, as_json)


def report_result(res: RunResult, as_json: bool) -> int:
    """Print a run's summary (a table, or JSON on stdout) and the last lines of any node's log
    that failed; the run's exit code."""
    from daemon.loop.report import summary, summary_table

    s = summary(res)
    if as_json:
        typer.echo(json.dumps(s, indent=2, default=str))
    else:
        console.print(summary_table(s))
        for name, tail in res.child_tails.items():
            if tail:
                err_console.print(
                    Text.assemble((f"last lines of {name}.log:", "bold"), "\n", tail),
                    soft_wrap=True,
                )
    return res.exit_code


def run(
    config: ConfigOption = None,
    duration: DurationOption = None,
    record: RecordOption = None,
    no_record: NoRecordOption = False,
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
    """Run one real-time hybrid test: start the nodes, pace, record, stop safely."""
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
    link_fd: Annotated[
        int | None,
        typer.Option(
            "--link-fd",
            help="Set by rths run: the inherited socket of this node's end of the udp link "
            "(loop.link).",
            hidden=True,
        ),
    ] = None,
    link_ports: Annotated[
        str | None,
        typer.Option(
            "--link-ports",
            help="Set by rths run: NAME=PORT of every process on the udp link.",
            hidden=True,
        ),
    ] = None,
    key_fd: Annotated[
        int | None,
        typer.Option(
            "--key-fd",
            help="Set by rths run: the inherited pipe holding the run's key (read once); "
            "a node started by hand reads loop.key_file.",
            hidden=True,
        ),
    ] = None,
    site_fd: Annotated[
        int | None,
        typer.Option(
            "--site-fd",
            help="Set by rths site: the numerical node's inherited connection of the OpenSees "
            "client.",
            hidden=True,
        ),
    ] = None,
    site_sizes: Annotated[
        str | None,
        typer.Option(
            "--site-sizes", help="Set by rths site: the client's sizes header (hex).", hidden=True
        ),
    ] = None,
) -> NoReturn:
    """Start one node of a run whose supervisor runs elsewhere; it serves one run.

    For nodes on other machines (loop.spawn lists the ones rths run starts itself); the node
    exits when its run ends.
    """
    from daemon.config.root import load_config
    from daemon.loop.node import run_node
    from daemon.loop.nodes import node_class
    from messages.keys import LOOP_NODES, validate_run_id

    if name not in LOOP_NODES:
        raise InputError(f"unknown node {name!r}; nodes are {', '.join(LOOP_NODES)}")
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
    link = _node_link(cfg, name, link_fd, link_ports)
    key = _node_key(cfg, key_fd)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    lg = logging.getLogger("rths")
    lg.setLevel(logging.INFO)
    lg.addHandler(handler)
    if site_fd is not None:
        if name != "numerical" or cfg.numerical.backend != "site" or site_sizes is None:
            raise InputError("--site-fd: the numerical node of rths site only, with --site-sizes")
        from daemon.loop.nodes.numerical import NumericalNode

        _leave(
            run_node(
                NumericalNode(cfg, _site_session(cfg, site_fd, site_sizes)), cfg, run_id, eps,
                link, key=key,
            )
        )  # fmt: skip
    _leave(run_node(node_class(name)(cfg), cfg, run_id, eps, link, key=key))


def _leave(code: int) -> NoReturn:
    """End a node's process once its run is over: its logs flushed, then ``os._exit``.

    Everything the node owns is released by then (Zenoh session closed, link sockets closed,
    RT settings left); what is left is the interpreter's own teardown of torch, numba and
    Zenoh, about a second of every run's shutdown that the supervisor would wait for.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def _site_session(cfg: RthsConfig, fd: int, sizes: str) -> SiteSession:
    """The OpenSees client's session ``rths site`` handed over (its sizes already checked)."""
    import socket

    from daemon.loop.site import SiteSession, check_client_sizes

    lay = check_client_sizes(bytes.fromhex(sizes))
    if isinstance(lay, str):
        raise InputError(f"--site-sizes: {lay}")
    sock = socket.socket(fileno=fd)
    return SiteSession(sock, lay, cfg.site.initial_stiffness, cfg.site.client_timeout_s)


def _node_key(cfg: RthsConfig, fd: int | None) -> bytes:
    """The run's key: from the pipe ``rths run`` handed over, else from loop.key_file."""
    from daemon.transport.runkey import read_key_fd, read_key_file

    if fd is not None:
        return read_key_fd(fd)
    if cfg.loop.key_file is None:
        raise InputError(
            "no run key: a node started by hand reads the key of its run from loop.key_file "
            '(the same file as the supervisor\'s machine; deploy/README.md, "Multi-host")'
        )
    return read_key_file(cfg.loop.key_file)


def _node_link(cfg: RthsConfig, name: str, fd: int | None, ports: str | None) -> Link | None:
    """The node's end of the udp link that ``rths run`` handed over, or None (Zenoh)."""
    from daemon.transport.link import Link, LinkPorts

    if cfg.loop_link != "udp":
        if fd is not None or ports is not None:
            raise InputError("--link-fd/--link-ports: this configuration's loop.link is zenoh")
        return None
    if fd is None or ports is None:
        raise InputError(
            "this configuration's loop messages go over the udp link (loop.link), which "
            "rths run sets up for the nodes it spawns; for a node started by hand, leave it "
            "out of loop.spawn (loop.link 'auto' then uses Zenoh) or set loop.link = 'zenoh'"
        )
    return Link.from_fd(fd, name, LinkPorts.parse(ports))


_RUN_HELP = (
    "Run one real-time hybrid test: start the nodes, pace, record, stop safely.\n\n"
    "With no options: a short virtual test (10 s of the crossing at 500 Hz) on the bundled "
    "defaults, logged to runs/<run_id>.mcap (node logs in runs/<run_id>.logs/).\n\n"
    "Exit codes: 0 a clean run, 2 bad input (nothing started), 3 a node did not come up, "
    "4 aborted by the deadline policy, 5 a fault (a node vanished, hung or reported one, "
    "the log could not be written), 7 completed but degraded (more than loop.miss_budget of "
    "its steps missed), 130 interrupted (Ctrl-C, SIGTERM; a second Ctrl-C skips the graceful "
    "waits)."
)


def register(app: typer.Typer) -> None:
    app.command("run", help=_RUN_HELP)(run)
    app.command("node")(node)
