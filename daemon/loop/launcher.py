"""The process supervisor behind ``rths run``: preflight, spawn, supervise, shut down, report.

After uvicorn's supervisor: signal handlers only set flags (:func:`capture_signals`; a second
Ctrl-C forces the exit), the phases are fixed (preflight → recorder → spawn the nodes →
supervisor loop → safe stop → bounded graceful shutdown → terminate, then join, what is left),
and the log is finished whatever happens. Each node is ``python -m daemon.cli node NAME`` in its
own session (so a terminal's Ctrl-C reaches only the supervisor, which stops them in order),
with its output in ``<log dir>/<node>.log``. Each node inherits the run's key on a pipe it reads
once (``--key-fd``, :mod:`daemon.transport.runkey`), as it inherits its socket of the udp link.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from daemon.errors import ExitCode, InputError
from daemon.loop.preflight import LOG_RESERVE_BYTES, preflight, record_path_for
from daemon.loop.rt import keep_awake, plan_rt
from daemon.loop.run_lock import run_id_lock
from daemon.loop.supervisor import RunOutcome, StopFlags, Supervisor, verdict
from daemon.transport.announce import announce, local_endpoint
from daemon.transport.link import Link, LinkPorts, bind_link_sockets
from daemon.transport.runkey import key_pipe, new_key, read_key_file
from daemon.transport.session import resolve_listen
from messages.codes import Reason, Severity
from messages.keys import NODES, NUMERICAL, SUPERVISOR, new_run_id, validate_run_id

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.log.foxglove import LiveServerProcess
    from daemon.log.recorder import Recorder, RecorderStats

__all__ = ["Child", "LiveView", "RunResult", "SiteClient", "capture_signals", "run_loop"]

log = logging.getLogger("rths.supervisor")


@contextlib.contextmanager
def capture_signals(flags: StopFlags) -> Iterator[StopFlags]:
    """Install SIGINT/SIGTERM handlers that only set ``flags``; restore the old ones after.

    First signal: ``should_exit`` (graceful: safe stop, then shutdown). Second: ``force_exit``
    (skip the waits, kill the nodes). Off the main thread nothing is installed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield flags
        return

    def handler(signum: int, _frame: object) -> None:
        if flags.should_exit:
            flags.force_exit = True
            return
        flags.should_exit = True
        flags.reason = Reason.USER_INTERRUPT if signum == signal.SIGINT else Reason.TERMINATED

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flags
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@dataclass
class Child:
    """A node process."""

    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    log_file: IO[bytes]

    def tail(self, n: int = 12) -> str:
        """The last ``n`` lines of its log."""
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


@dataclass(frozen=True)
class LiveView:
    """``rths run --live``: a Foxglove WebSocket server (``rths live``) beside the run."""

    host: str = "127.0.0.1"
    port: int = 8765
    """WebSocket port (0: a free one)."""
    on_ready: Callable[[str], None] | None = None
    """Called with the server's URL once it serves, before the nodes start."""


@dataclass(frozen=True)
class SiteClient:
    """``rths site``: the OpenSees client's connection, its sizes header read and checked."""

    sock: socket.socket
    sizes: bytes
    """The 11 int32 it sent (:func:`daemon.loop.site.check_client_sizes` served them)."""


@dataclass
class RunResult:
    """Everything ``rths run`` reports."""

    outcome: RunOutcome
    record_path: Path | None
    logs_dir: Path
    recorder: RecorderStats | None
    children: dict[str, int | None]
    child_tails: dict[str, str]
    cfg: RthsConfig
    live_url: str | None = None
    """Where the live view was served (``rths run --live``)."""
    rig_stop: dict[str, Any] | None = None
    """How the rig's safe stop went (:func:`daemon.rig.report.safe_stop_of`, or
    :func:`~daemon.rig.report.stop_unknown` when the rig node did not say); None: the run
    never started, nothing moved."""

    @property
    def exit_code(self) -> int:
        """The run's exit code; a log that could not be written is a fault (5)."""
        code = int(self.outcome.exit_code)
        failed = self.recorder is not None and self.recorder.error
        if failed and code in (ExitCode.OK, ExitCode.DEGRADED):
            return int(ExitCode.FAULT)
        return code


def _spawn(
    names: list[str],
    cfg_path: Path,
    run_id: str,
    connect: list[str],
    logs_dir: Path,
    key: bytes,
    link: tuple[dict[str, socket.socket], LinkPorts] | None = None,
    site: SiteClient | None = None,
) -> dict[str, Child]:
    """Start the nodes, each with the run ``key`` on an inherited pipe; with ``link`` (the
    sockets and their ports), each inherits its own socket and is told the ports; with
    ``site``, the numerical node inherits the OpenSees client's connection."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    out: dict[str, Child] = {}
    for name in names:
        cmd = [sys.executable, "-m", "daemon.cli", "node", name, "--config", str(cfg_path)]
        cmd += ["--run-id", run_id]
        for ep in connect:
            cmd += ["--connect", ep]
        fds: tuple[int, ...] = ()
        if link is not None:
            socks, ports = link
            fds = (socks[name].fileno(),)
            cmd += ["--link-fd", str(fds[0]), "--link-ports", ports.encode()]
        if site is not None and name == NUMERICAL:
            fds = (*fds, site.sock.fileno())
            cmd += ["--site-fd", str(site.sock.fileno()), "--site-sizes", site.sizes.hex()]
        path = logs_dir / f"{name}.log"
        f = path.open("wb")
        key_fd = key_pipe(key)
        cmd += ["--key-fd", str(key_fd)]
        try:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=f,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
                pass_fds=(*fds, key_fd),
            )
        finally:
            os.close(key_fd)  # the node's own copy is what it reads
        out[name] = Child(name, proc, path, f)
    return out


def _reap(
    children: dict[str, Child], timeout_s: float, force: bool, hung: str | None = None
) -> dict[str, int | None]:
    """Wait for the nodes to exit (bounded), terminate the rest, then kill; their exit codes.

    A node the supervisor found ``hung`` is killed at once: stopped or stuck, it answers
    neither the shutdown nor SIGTERM, and waiting for it only delays the run's end.
    """
    if hung in children and children[hung].proc.poll() is None:
        log.warning("node %s hung: killing it", hung)
        children[hung].proc.kill()
    end = time.monotonic() + (0.0 if force else timeout_s)
    for c in children.values():
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(max(0.0, end - time.monotonic()))
    left = [c for c in children.values() if c.proc.poll() is None]
    for c in left:
        log.warning("node %s did not exit in time: terminating it", c.name)
        c.proc.terminate()
    for c in left:
        try:
            c.proc.wait(1.0)
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()
    for c in children.values():
        c.log_file.close()
    return {name: c.proc.returncode for name, c in children.items()}


def default_record_path(run_id: str) -> Path:
    """``runs/<run_id>.mcap`` in the current folder."""
    return Path("runs") / f"{run_id}.mcap"


def run_loop(
    cfg: RthsConfig,
    *,
    run_id: str | None = None,
    record: Path | bool | None = True,
    progress: Callable[[int, int], None] | None = None,
    source: str = "configuration",
    flags: StopFlags | None = None,
    live: LiveView | None = None,
    on_start: Callable[[str, list[str], Path | None], None] | None = None,
    site: SiteClient | None = None,
) -> RunResult:
    """Run one RTHS test: all checks first, then the processes; always finishes the log.

    Parameters
    ----------
    cfg
        The configuration (``loop.duration_s`` already set from the command line).
    run_id
        The run's id; a fresh one if None.
    record
        A log path, True for ``record.path`` (``{run_id}`` replaced), False/None for no log.
    progress
        ``progress(steps_done, steps_planned)``.
    source
        Name of the configuration for error messages.
    flags
        Stop flags to use (tests); signals are captured into them.
    live
        Serve the run's records to Foxglove from a child ``rths live`` process, started
        before the nodes and stopped after the log is finished (its output in
        ``<log dir>/live.log``).
    on_start
        Called before the nodes start with the run id, the supervisor's Zenoh endpoints (as a
        viewer on this machine reaches them) and the run file that announces them to local
        viewers (:mod:`daemon.transport.announce`; None where none could be written).
    site
        ``rths site``: the OpenSees client the numerical node serves (``numerical.backend =
        "site"``); the node inherits the connection, which this process then closes.

    Raises
    ------
    ConfigError, InputError
        The run cannot start (nothing was started); :class:`~daemon.loop.run_lock.RunIdInUseError`
        when a run of the same id runs on this host.
    """
    try:
        rid = validate_run_id(run_id) if run_id is not None else new_run_id()
    except ValueError as exc:
        raise InputError(f"--run-id: {exc}") from None
    record_path = record_path_for(cfg, record, rid)
    if live is not None and (record_path is None or not cfg.record.publish):
        why = "record.publish = false"
        if record_path is None:
            why = "record.enabled = false" if record is True else "--no-record"
        raise InputError(f"--live shows the records the run logs and publishes: drop {why}")
    if site is None and cfg.numerical.backend == "site":
        raise InputError(
            f"numerical.backend = 'site' ({source}): its numerical substructure is an OpenSees "
            "client, served by rths site; rths run steps 'lstm' or 'physics'"
        )
    if site is not None and (cfg.numerical.backend != "site" or NUMERICAL not in cfg.loop.spawn):
        raise InputError(
            "rths site serves its client from a numerical node it spawns: numerical.backend = "
            "'site' with numerical in loop.spawn"
        )
    preflight(cfg, source, record_path=record_path)
    with run_id_lock(rid):  # a second run of the same id is refused before anything starts
        return _run_locked(cfg, rid, record_path, progress, flags, live, on_start, site)


def _run_locked(
    cfg: RthsConfig,
    rid: str,
    record_path: Path | None,
    progress: Callable[[int, int], None] | None,
    flags: StopFlags | None,
    live: LiveView | None,
    on_start: Callable[[str, list[str], Path | None], None] | None,
    site: SiteClient | None = None,
) -> RunResult:
    """:func:`run_loop` past its checks, while the run id's lock is held."""
    # each node plans its own [rt] as this does: the same rights and cores (inherited), so the
    # same settings; the log's config is the one given, rths.result says what it came to
    plan = plan_rt(cfg.rt)
    key = new_key() if cfg.loop.key_file is None else read_key_file(cfg.loop.key_file)
    # the link's sockets first: a failure to bind them leaves nothing written or started
    socks = bind_link_sockets(NODES) if cfg.loop_link == "udp" else None
    viewer = None
    try:
        logs_dir, cfg_json = _prepare_files(cfg, record_path, rid)
        cfg_path = logs_dir / "config.json"
        listen = resolve_listen(cfg.zenoh.listen)
        connect = list(cfg.zenoh.connect) if cfg.zenoh.connect is not None else listen
        viewer = _start_viewer(live, rid, connect, cfg_path, logs_dir)
        recorder = _start_recorder(record_path, rid, cfg, listen, cfg_json)
    except BaseException:
        if viewer is not None:
            viewer.stop()
        for sock in (socks or {}).values():
            sock.close()
        raise
    flags = flags or StopFlags()
    children: dict[str, Child] = {}
    outcome = RunOutcome(rid)
    codes: dict[str, int | None] = {}
    stats = None
    rig_stop = None
    sup_link = None
    link = None
    if socks is not None:
        link = (socks, LinkPorts({n: s.getsockname()[1] for n, s in socks.items()}))
        sup_link = Link(socks[SUPERVISOR], SUPERVISOR, link[1])
    with (
        _supervisor_log(logs_dir),
        announce(rid, listen) as run_file,
        keep_awake(plan.config) as awake,
    ):
        if on_start is not None:
            on_start(rid, [local_endpoint(e) for e in listen], run_file)
        try:
            with capture_signals(flags):
                spawn = list(cfg.loop.spawn)
                try:
                    children = _spawn(spawn, cfg_path, rid, connect, logs_dir, key, link, site)
                finally:
                    if site is not None:
                        site.sock.close()  # the numerical node's now
                    for name, s in (socks or {}).items():
                        if name != SUPERVISOR:
                            s.close()  # the node's own now
                sup = Supervisor(
                    cfg,
                    rid,
                    listen,
                    recorder,
                    progress,
                    _watch(children),
                    link=sup_link,
                    rt_plan=plan,
                    key=key,
                )
                try:
                    outcome = sup.run(flags)
                finally:
                    codes = _reap(children, cfg.loop.shutdown_timeout_s, flags.force_exit, sup.hung)
            rig_stop = _rig_stop(cfg, logs_dir, outcome, codes, recorder)
            if awake is not None:
                outcome.rt.setdefault(SUPERVISOR, []).append(awake.as_dict())
        finally:
            _kill_left(children)  # an exception before the reap: nothing left running
            if sup_link is not None:
                sup_link.close()
            if recorder is not None:
                stats = recorder.finish(_result_meta(outcome, codes, cfg))
            if viewer is not None and viewer.stop() not in (0, None):
                log.warning("the live view exited with %s: see live.log", viewer.proc.returncode)
    failed = {n for n, rc in codes.items() if rc != 0} if outcome.completed else set(children)
    tails = {n: children[n].tail() for n in failed}
    url = viewer.url if viewer is not None else None
    return RunResult(outcome, record_path, logs_dir, stats, codes, tails, cfg, url, rig_stop)


def _rig_stop(
    cfg: RthsConfig,
    logs_dir: Path,
    outcome: RunOutcome,
    codes: dict[str, int | None],
    recorder: Recorder | None,
) -> dict[str, Any] | None:
    """How the rig's safe stop went, once the nodes are gone: the rig node's report, or, when
    it said nothing (killed, or hung and then killed), unknown with what the hardware says of
    itself, then also an event in the log. None: the run never started."""
    from daemon.rig.report import read_report, safe_stop_of, stop_unknown

    if outcome.steps_planned == 0 or "rig" not in codes:
        return None
    report = read_report(logs_dir / "rig.log")
    stop = safe_stop_of(report)
    if stop is not None:
        return stop
    stop = stop_unknown(cfg, report, codes.get("rig"))
    log.warning("safe stop %s", stop["detail"])
    if recorder is not None:
        from messages.records import EventRecord

        recorder.add_event(
            EventRecord(
                mono_ns=time.monotonic_ns(),
                node="rig",
                severity=Severity.FAULT.name,
                reason=Reason.SAFE_STOP_UNCONFIRMED.name,
                code=int(Reason.SAFE_STOP_UNCONFIRMED),
                message=f"safe stop {stop['detail']}",
            )
        )
    return stop


def _start_viewer(
    live: LiveView | None, run_id: str, connect: list[str], cfg_path: Path, logs_dir: Path
) -> LiveServerProcess | None:
    """The live view's server, started first: a port in use stops the run before it starts."""
    if live is None:
        return None
    from daemon.log.foxglove import start_live_server

    viewer = start_live_server(
        run_id=run_id, connect=connect, host=live.host, port=live.port, config=cfg_path,
        log_path=logs_dir / "live.log",
    )  # fmt: skip
    if live.on_ready is not None:
        live.on_ready(viewer.url)
    return viewer


def _prepare_files(cfg: RthsConfig, record_path: Path | None, run_id: str) -> tuple[Path, str]:
    """The folders of the log and of the processes' own logs, and the run's ``config.json``.

    Returns the logs folder (beside the MCAP, or a temporary one) and the configuration JSON.
    """
    try:  # preflight probed the folder; a failure here is a race or a full disk
        if record_path is not None:
            record_path.parent.mkdir(parents=True, exist_ok=True)
            logs_dir = record_path.with_name(record_path.stem + ".logs")
            logs_dir.mkdir(parents=True, exist_ok=True)
        else:
            logs_dir = Path(tempfile.mkdtemp(prefix=f"rths-{run_id}-"))
        cfg_json = json.dumps(cfg.model_dump(mode="json"), indent=2)
        (logs_dir / "config.json").write_text(cfg_json, encoding="utf-8")
    except OSError as exc:
        where = exc.filename or (record_path.parent if record_path else tempfile.gettempdir())
        why = exc.strerror or exc
        raise InputError(f"cannot write the run's files in {where}: {why}") from None
    return logs_dir, cfg_json


def _start_recorder(
    record_path: Path | None, run_id: str, cfg: RthsConfig, listen: list[str], cfg_json: str
) -> Recorder | None:
    from daemon.log.recorder import Attachment, Recorder
    from messages.records import ATTACH_CONFIG

    if record_path is None:
        return None
    recorder = Recorder(record_path, run_id=run_id, reserve_bytes=LOG_RESERVE_BYTES)
    recorder.start(
        metadata={
            "rths.loop": {
                "listen": listen,
                "spawn": list(cfg.loop.spawn),
                "link": cfg.loop_link,
            }
        },
        attachments=[Attachment(ATTACH_CONFIG, cfg_json.encode())],
    )
    return recorder


@contextlib.contextmanager
def _supervisor_log(logs_dir: Path) -> Iterator[None]:
    """The supervisor's log lines go to ``<logs_dir>/supervisor.log`` while the run lasts."""
    handler = logging.FileHandler(logs_dir / "supervisor.log", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    sup_log = logging.getLogger("rths.supervisor")
    sup_log.addHandler(handler)
    sup_log.setLevel(logging.INFO)
    sup_log.propagate = False
    try:
        yield
    finally:
        sup_log.removeHandler(handler)
        handler.close()


def _watch(children: dict[str, Child]) -> Callable[[], tuple[str, str] | None]:
    """A check the supervisor calls: the first node process that exited, as (node, text), or
    None."""

    def children_ok() -> tuple[str, str] | None:
        for c in children.values():
            rc = c.proc.poll()
            if rc is not None:
                return c.name, f"node {c.name} exited with code {rc}"
        return None

    return children_ok


def _kill_left(children: dict[str, Child]) -> None:
    for c in children.values():
        if c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait()


def stop_limits(cfg: RthsConfig) -> dict[str, Any]:
    """The run's abort and hang limits, and which ``loop.stop_limits`` they are."""
    lp = cfg.loop
    period = cfg.tick_period
    return {
        "kind": cfg.stop_limits_kind,
        "setting": lp.stop_limits,
        "abort_consecutive": lp.abort_consecutive,
        "abort_consecutive_s": lp.abort_consecutive * period,
        "abort_ratio": lp.abort_ratio,
        "ratio_window_s": lp.ratio_window_s,
        "hang_steps": lp.hang_limit,
        "hang_s": lp.hang_limit * period,
    }


def _result_meta(
    outcome: RunOutcome, codes: dict[str, int | None], cfg: RthsConfig
) -> dict[str, Any]:
    return {
        "reason": outcome.reason.name,
        "exit_code": int(outcome.exit_code),
        "clean": outcome.clean,
        "verdict": verdict(outcome),
        "message": outcome.message,
        "steps_ticked": outcome.steps_ticked,
        "misses": outcome.misses,
        "skipped_slots": outcome.skipped_slots,
        "miss_ratio": outcome.miss_ratio,
        "miss_budget": outcome.miss_budget,
        "node_exit_codes": codes,
        "cpu": None if outcome.cpu is None else outcome.cpu.as_dict(),
        "misses_by_cause": outcome.causes,
        "rt_profile": outcome.rt_plan,
        "stop_limits": stop_limits(cfg),
    }
