"""``rths rig list`` (the rig backends and their settings), ``rths rig check`` (is the configured
rig there?) and ``rths rig-emulator``."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from daemon.commands.console import console, err_console
from daemon.commands.options import ConfigOption, JsonOption
from daemon.errors import InputError

__all__ = ["register"]

rig_app = typer.Typer(help="The rig: its backends and their settings.", no_args_is_help=True)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _settings_table(title: str, fields: list[dict[str, Any]]) -> Table:
    """Key, default, meaning: keys in full (folded, never cut), the meaning wrapped."""
    s = Table(title=escape(title))
    s.add_column("key", no_wrap=True, overflow="fold")
    s.add_column("default", justify="right", overflow="fold")
    s.add_column("meaning (unit)", overflow="fold")
    for f in fields:
        s.add_row(f["key"], escape(_fmt(f["default"])), escape(f["description"]))
    return s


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
        if b["settings"]:
            console.print(
                _settings_table(f"[{b['section']}] settings of '{b['name']}'", b["settings"])
            )
    console.print(
        _settings_table(
            "[rig.interlock] limits (every backend, before anything is sent)", interlocks
        )
    )


@rig_app.command("check")
def check_rig(config: ConfigOption = None, as_json: JsonOption = False) -> None:
    """Check that the configured rig answers: connect and probe it, moving nothing.

    udp: PROBE commands, which the rig answers with its measurement, changing nothing.
    openfresco: the sizes, a few getDaqResponse requests, then DIE (the server sees a client
    come and go). Both time the link's round trip. Exit 3, naming the endpoint and the cause,
    when it does not answer or its best round trip is longer than the loop's deadline.
    """
    from daemon.config.root import load_config
    from daemon.rig.registry import check_link

    cfg = load_config(config)
    if cfg.rig.backend == "virtual":
        raise InputError("rig.backend = 'virtual' has no link to check; set udp or openfresco")
    backend = check_link(cfg)
    info: dict[str, Any] = {"backend": backend.NAME, "endpoint": backend.endpoint}
    info.update(_probe_values(backend))
    if as_json:
        typer.echo(json.dumps(info, default=str))
        return
    vals = ", ".join(f"{k} {_fmt(v)}" for k, v in info.items() if k != "backend")
    console.print(f"rig answers: {escape(vals)}", highlight=False)


def _probe_values(backend: Any) -> dict[str, Any]:
    """What the rig answered to the probe (SI units)."""
    rep = getattr(backend, "probe_reply", None)
    if rep is not None:  # udp
        from messages.rig_udp import ReplyStatus

        return {
            "x_m": rep.x_m,
            "v_m": rep.v_m,
            "force_n": rep.force,
            "current_a": rep.current,
            "status": ReplyStatus(rep.status).name or "OK",
            "round_trip_s": backend.probe_rtt_s,
        }
    ans = getattr(backend, "probe_answer", None)
    if ans is None:
        return {}
    m = backend.map
    out = {}
    for q, unit in (("x_m", "x_m"), ("v_m", "v_m"), ("force", "force_n"), ("current", "current_a")):
        i = m.daq_offset(q)
        if i is not None:
            out[unit] = float(ans[i])
    out["round_trip_s"] = backend.probe_rtt_s
    return out


def rig_emulator(
    protocol: Annotated[
        str, typer.Option("--protocol", help="udp (rths rig protocol) or openfresco (GenericTCP).")
    ] = "udp",
    port: Annotated[
        int | None,
        typer.Option(
            "--port",
            help="Port to listen on; 0 picks a free one (printed). Default: the backend's "
            "default port, 47800 for udp (rig.udp.port), 8090 for openfresco "
            "(rig.openfresco.port).",
            show_default=False,
        ),
    ] = None,
    transport: Annotated[
        str,
        typer.Option(
            "--transport",
            help="openfresco only: tcp, or udp (ECGenericTCP -udp, rig.openfresco.transport).",
        ),
    ] = "tcp",
    daq_time: Annotated[
        str,
        typer.Option(
            "--daq-time",
            help="openfresco only: what the daq time carries: echo (the control time), clock "
            "(the server's own clock, s, as LabVIEW/xPC servers do) or zero.",
        ),
    ] = "echo",
    daq_vectors: Annotated[
        str,
        typer.Option(
            "--daq-vectors",
            help="openfresco only: the daq vectors this server measures, comma-separated "
            "(disp,force: a server without velocity); a client asking for others is refused.",
        ),
    ] = "disp,vel,accel,force,time",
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
    fifo_priority: Annotated[
        int | None,
        typer.Option(
            "--fifo-priority",
            help="Serve at SCHED_FIFO with this priority (1-99), as a rig's own controller runs "
            "apart from the host's load; where the machine does not permit it, said, and served "
            "at normal priority. Default: normal priority.",
            show_default=False,
        ),
    ] = None,
    config: ConfigOption = None,
    as_json: JsonOption = False,
) -> None:
    """Play the hardware: the actuator plant and the Dahl damper behind a real socket.

    Physics and the GenericTCP channel map come from the configuration (-c).
    Its watchdog arms at the first command of a session, not at a connection.
    Prints 'listening on PROTOCOL HOST:PORT' as soon as the socket is open, then 'ready: …'
    once the rig model is built (its kernels compile on a first run, then load from numba's
    cache; a client that connects meanwhile waits), serves until Ctrl-C or SIGTERM (or
    --duration-s), then prints its counts.
    """
    from daemon.rig.emulator import DEFAULT_PORTS, RESP_NAMES, listen

    if protocol not in ("udp", "openfresco"):
        raise InputError(f"--protocol must be udp or openfresco, got {protocol!r}")
    if port is not None and not 0 <= port <= 65535:
        raise InputError(f"--port must be in 0..65535, got {port}")
    if transport not in ("tcp", "udp"):
        raise InputError(f"--transport must be tcp or udp, got {transport!r}")
    if daq_time not in ("echo", "clock", "zero"):
        raise InputError(f"--daq-time must be echo, clock or zero, got {daq_time!r}")
    vectors = tuple(v.strip() for v in daq_vectors.split(",") if v.strip())
    bad = [v for v in vectors if v not in RESP_NAMES]
    if bad or not vectors:
        raise InputError(f"--daq-vectors: {', '.join(bad) or 'none given'}; known: {RESP_NAMES}")
    if latency_ms < 0 or jitter_ms < 0:
        raise InputError("--latency-ms and --jitter-ms must not be negative")
    if not 0 <= loss < 1:
        raise InputError(f"--loss must be in [0, 1), got {loss}")
    if watchdog_ms <= 0:
        raise InputError(f"--watchdog-ms must be positive, got {watchdog_ms}")
    if duration_s is not None and duration_s <= 0:
        raise InputError(f"--duration-s must be positive, got {duration_s}")
    if fifo_priority is not None and not 1 <= fifo_priority <= 99:
        raise InputError(f"--fifo-priority must be in 1..99, got {fifo_priority}")
    at = DEFAULT_PORTS[protocol] if port is None else port
    try:  # first, so a client can connect while the rig model is built below
        sock = listen(protocol, host, at, transport)  # type: ignore[arg-type]
    except OSError as exc:
        why = exc.strerror or exc
        raise InputError(f"cannot listen on {protocol} {host}:{at}: {why}") from None
    try:
        emu, bound = _emulator_on(
            sock, config, protocol, host, transport, latency_s=latency_ms * 1e-3,
            jitter_s=jitter_ms * 1e-3, loss=loss, seed=seed, watchdog_s=watchdog_ms * 1e-3,
            daq_time=daq_time, daq_vectors=vectors,
        )  # fmt: skip
    except BaseException:
        sock.close()
        raise

    if fifo_priority is not None:
        _serve_at_fifo(fifo_priority)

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


def _serve_at_fifo(priority: int) -> None:
    """SCHED_FIFO ``priority`` for this thread and the threads it starts later (the emulator's
    serving ones); not permitted, said on stderr, and the emulator serves at normal priority."""
    import os

    try:
        reset = getattr(os, "SCHED_RESET_ON_FORK", 0)  # processes it starts: ordinary again
        os.sched_setscheduler(0, os.SCHED_FIFO | reset, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        why = getattr(exc, "strerror", None) or exc
        err_console.print(
            f"--fifo-priority {priority}: not applied ({why}); serving at normal priority",
            markup=False,
        )
        return
    err_console.print(f"serving at SCHED_FIFO {priority}", markup=False)


def _emulator_on(
    sock: Any, config: Path | None, protocol: str, host: str, transport: str, **options: Any
) -> tuple[Any, tuple[str, int]]:
    """Say where the emulator listens, then build it on ``sock``: the configuration, and the rig
    model, whose numba kernels compile on a first run (loaded from the cache after it); a
    client's first messages wait in the socket meanwhile. Prints ``ready`` when it serves."""
    from daemon.config.root import load_config
    from daemon.rig.emulator import RigEmulator

    host_, port_ = sock.getsockname()[:2]
    udp = protocol == "udp" or transport == "udp"
    what = protocol if protocol == "udp" else f"{protocol} {'udp' if udp else 'tcp'}"
    typer.echo(f"listening on {what} {host_}:{port_}")
    sys.stdout.flush()
    err_console.print(
        "preparing the rig model (actuator plant, Dahl damper): its kernels compile on a first "
        "run, then load from numba's cache",
        markup=False,
        soft_wrap=True,
    )
    t0 = time.monotonic()
    cfg = load_config(config)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    emu = RigEmulator(cfg, protocol, host, port_, openfresco_transport=transport, **options)  # type: ignore[arg-type]
    bound = emu.open(sock)
    typer.echo(f"ready: serving the rig model ({time.monotonic() - t0:.2f} s to prepare)")
    sys.stdout.flush()
    return emu, bound


def register(app: typer.Typer) -> None:
    app.add_typer(rig_app, name="rig")
    app.command("rig-emulator")(rig_emulator)
