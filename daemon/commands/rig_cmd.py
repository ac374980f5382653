"""``rths rig list`` (the rig backends and their settings) and ``rths rig-emulator``."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from daemon.commands.console import console, err_console
from daemon.commands.options import ConfigOption, JsonOption
from daemon.config.root import load_config
from daemon.errors import InputError

__all__ = ["register"]

rig_app = typer.Typer(help="The rig: its backends and their settings.", no_args_is_help=True)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


@rig_app.command("list")
def list_backends(as_json: JsonOption = False) -> None:
    """List the rig backends, their settings with units, and the interlock limits.

    The backend is chosen by rig.backend; each setting is shown with its default and unit,
    and the interlock limits are those every backend enforces."""
    from daemon.rig.registry import describe_backends, describe_interlocks

    backends = describe_backends()
    interlocks = describe_interlocks()
    if as_json:
        typer.echo(json.dumps({"backends": backends, "interlock": interlocks}, indent=2))
        return
    t = Table(title="rig backends (rig.backend)")
    t.add_column("backend", style="bold")
    t.add_column("actuator")
    t.add_column("what it is")
    for b in backends:
        t.add_row(b["name"], "real" if b["hardware"] else "plant model", escape(b["summary"]))
    console.print(t)
    for b in backends:
        if not b["settings"]:
            continue
        s = Table(title=escape(f"[{b['section']}] settings of '{b['name']}'"))
        s.add_column("key")
        s.add_column("default", justify="right")
        s.add_column("meaning (unit)")
        for f in b["settings"]:
            s.add_row(f["key"], _fmt(f["default"]), escape(f["description"]))
        console.print(s)
    s = Table(title=escape("[rig.interlock] limits (every backend, before anything is sent)"))
    s.add_column("key")
    s.add_column("default", justify="right")
    s.add_column("meaning (unit)")
    for f in interlocks:
        s.add_row(f["key"], _fmt(f["default"]), escape(f["description"]))
    console.print(s)


def rig_emulator(
    protocol: Annotated[
        str, typer.Option("--protocol", help="udp (rths rig protocol) or openfresco (GenericTCP).")
    ] = "udp",
    port: Annotated[
        int, typer.Option("--port", help="Port to listen on; 0 picks a free one (printed).")
    ] = 47800,
    host: Annotated[
        str, typer.Option("--host", help="Address to listen on (loopback by default).")
    ] = "127.0.0.1",
    latency_ms: Annotated[
        float, typer.Option("--latency-ms", help="Added delay of every reply (ms).")
    ] = 0.0,
    jitter_ms: Annotated[
        float, typer.Option("--jitter-ms", help="Extra delay drawn uniformly in [0, J] (ms).")
    ] = 0.0,
    loss: Annotated[
        float,
        typer.Option(
            "--loss",
            help="Probability of dropping a datagram, each direction (udp) or answer (tcp) (-).",
        ),
    ] = 0.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the jitter and loss draws.")] = 0,
    watchdog_ms: Annotated[
        float,
        typer.Option(
            "--watchdog-ms", help="Hold position, current to zero, after no command this long (ms)."
        ),
    ] = 50.0,
    duration_s: Annotated[
        float | None,
        typer.Option("--duration-s", help="Stop after this long (s); default: until Ctrl-C."),
    ] = None,
    config: ConfigOption = None,
    as_json: JsonOption = False,
) -> None:
    """Play the hardware: the actuator plant and the Dahl damper behind a real socket.

    The physics come from the configuration (controller.actuator, damper, simulation.dt).
    Prints 'listening on PROTOCOL HOST:PORT', serves until Ctrl-C or SIGTERM (or
    --duration-s), then prints its counts.
    """
    from daemon.rig.emulator import RigEmulator

    if protocol not in ("udp", "openfresco"):
        raise InputError(f"--protocol must be udp or openfresco, got {protocol!r}")
    if not 0 <= port <= 65535:
        raise InputError(f"--port must be in 0..65535, got {port}")
    if latency_ms < 0 or jitter_ms < 0:
        raise InputError("--latency-ms and --jitter-ms must not be negative")
    if not 0 <= loss < 1:
        raise InputError(f"--loss must be in [0, 1), got {loss}")
    if watchdog_ms <= 0:
        raise InputError(f"--watchdog-ms must be positive, got {watchdog_ms}")
    if duration_s is not None and duration_s <= 0:
        raise InputError(f"--duration-s must be positive, got {duration_s}")
    cfg = load_config(config)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    emu = RigEmulator(
        cfg,
        protocol,  # type: ignore[arg-type]
        host,
        port,
        latency_s=latency_ms * 1e-3,
        jitter_s=jitter_ms * 1e-3,
        loss=loss,
        seed=seed,
        watchdog_s=watchdog_ms * 1e-3,
    )
    try:
        bound = emu.open()
    except OSError as exc:
        raise InputError(
            f"cannot listen on {protocol} {host}:{port}: {exc.strerror or exc}"
        ) from None
    typer.echo(f"listening on {protocol} {bound[0]}:{bound[1]}")
    sys.stdout.flush()

    def _stop(*_: object) -> None:
        emu.request_stop()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    try:
        emu.serve(duration_s)
    finally:
        emu.close()
    stats = emu.stats.as_dict()
    if as_json:
        typer.echo(json.dumps({"protocol": protocol, "address": list(bound), **stats}))
        return
    t = Table(title=f"rig emulator ({protocol} {bound[0]}:{bound[1]})")
    t.add_column("count")
    t.add_column("value", justify="right")
    for k, v in stats.items():
        t.add_row(k, str(v))
    if emu.stats.last_reason:
        t.add_row("last event", escape(emu.stats.last_reason))
    err_console.print(t)


def register(app: typer.Typer) -> None:
    app.add_typer(rig_app, name="rig")
    app.command("rig-emulator")(rig_emulator)
