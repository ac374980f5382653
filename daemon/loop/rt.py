"""Real-time hygiene of one process: each setting optional, and reported whether it took effect.

:func:`apply_rt` sets what is set once at start-up (CPU affinity, SCHED_FIFO, mlockall, torch
threads, the GIL switch interval); :func:`freeze_gc` runs right before the loop (a full
collection, then ``gc.freeze()`` and optionally ``gc.disable()``), :func:`thaw_gc` after it.
Nothing here raises for a setting the machine refuses: the :class:`RtSetting` says why.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass

from daemon.loop.settings import RtConfig
from messages.keys import CONTROLLER, NUMERICAL, RIG

__all__ = [
    "RtSetting",
    "apply_rt",
    "fifo_priority",
    "freeze_gc",
    "keep_awake",
    "leave_rt",
    "run_cores",
    "thaw_gc",
]

_MCL_CURRENT = 1
_MCL_FUTURE = 2


@dataclass(frozen=True)
class RtSetting:
    """One RT setting of one process: what was asked, whether it took effect, and detail."""

    name: str
    requested: str
    applied: bool
    detail: str = ""

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "requested": self.requested,
            "applied": self.applied,
            "detail": self.detail,
        }


def _all_threads(fn: object) -> tuple[int, str]:
    """Apply ``fn(tid)`` to every thread of this process; (threads done, first error)."""
    done, err = 0, ""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            fn(tid)  # type: ignore[operator]
            done += 1
        except OSError as exc:
            err = err or f"{exc.strerror or exc}"
    return done, err


_saved: dict[str, object] = {}
"""What :func:`apply_rt` changed in this process, for :func:`leave_rt` to undo."""


def _affinity(cores: list[int]) -> RtSetting:
    req = ",".join(map(str, cores))
    if not hasattr(os, "sched_setaffinity"):
        return RtSetting("affinity", req, False, "not supported on this OS")
    available = os.sched_getaffinity(0)
    _saved.setdefault("affinity", available)
    bad = sorted(set(cores) - available)
    if bad:
        return RtSetting("affinity", req, False, f"cores {bad} not available ({sorted(available)})")
    done, err = _all_threads(lambda tid: os.sched_setaffinity(tid, cores))
    if err and not done:
        return RtSetting("affinity", req, False, err)
    return RtSetting("affinity", req, True, f"{done} thread(s) on cores {req}")


def _fifo(priority: int) -> RtSetting:
    req = f"SCHED_FIFO {priority}"
    if not hasattr(os, "SCHED_FIFO"):
        return RtSetting("sched_fifo", req, False, "not supported on this OS")
    param = os.sched_param(priority)
    # children (processes this one spawns later) start as ordinary processes again
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    _saved.setdefault("policy", (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
    done, err = _all_threads(lambda tid: os.sched_setscheduler(tid, policy, param))
    if not done:
        return RtSetting("sched_fifo", req, False, f"{err} (needs root or CAP_SYS_NICE)")
    return RtSetting("sched_fifo", req, True, f"{done} thread(s)")


def _mlockall() -> RtSetting:
    name = ctypes.util.find_library("c")
    if name is None:
        return RtSetting("mlockall", "current|future", False, "libc not found")
    libc = ctypes.CDLL(name, use_errno=True)
    _saved["munlockall"] = libc.munlockall
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        errno = ctypes.get_errno()
        return RtSetting(
            "mlockall",
            "current|future",
            False,
            f"{os.strerror(errno)} (needs CAP_IPC_LOCK or a high RLIMIT_MEMLOCK)",
        )
    return RtSetting("mlockall", "current|future", True, "")


def _torch(threads: int) -> RtSetting | None:
    req = f"{threads} thread(s)"
    torch = sys.modules.get("torch")
    if torch is None:
        return None  # not applicable: this process does not use torch
    try:
        torch.set_num_threads(threads)
        with contextlib.suppress(RuntimeError):  # settable only before parallel work starts
            torch.set_num_interop_threads(threads)
        if "flush_denormal" not in _saved:
            _saved["flush_denormal"] = torch.set_flush_denormal
        torch.set_flush_denormal(True)
    except RuntimeError as exc:
        return RtSetting("torch_threads", req, False, str(exc))
    return RtSetting("torch_threads", req, True, f"intra-op {torch.get_num_threads()}")


_STAGE = {NUMERICAL: 0, CONTROLLER: 1, RIG: 2}


def fifo_priority(base: int, node: str) -> int:
    """The SCHED_FIFO priority of ``node`` for ``rt.fifo_priority = base``.

    Along the step's chain each stage is one level above the one before (numerical ``base``,
    controller ``base + 1``, rig ``base + 2``), so a step's later stage preempts an earlier
    one sharing its core (the clock spinning into its next slot never holds back the rig's
    answer); the supervisor, off the critical path, is one level below the clock.
    """
    if node in _STAGE:
        return min(base + _STAGE[node], 99)
    return max(base - 1, 1)


def reader_priority(base: int) -> int:
    """The SCHED_FIFO priority of the clock's force reader: above every stage of the chain.

    The force RigOutput(k) ends a step's critical path; on a shared core the reader preempts
    what the rig and the controller still do after sending (their sends to the supervisor).
    """
    return min(base + len(_STAGE), 99)


def thread_fifo(tid: int, priority: int, what: str) -> RtSetting:
    """SCHED_FIFO ``priority`` for one thread ``tid`` of this process (after :func:`apply_rt`)."""
    req = f"SCHED_FIFO {priority}"
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        os.sched_setscheduler(tid, policy, os.sched_param(priority))
    except OSError as exc:
        return RtSetting(what, req, False, f"{exc.strerror or exc}")
    return RtSetting(what, req, True, f"thread {tid}")


def apply_rt(cfg: RtConfig, node: str) -> list[RtSetting]:
    """Apply the start-up RT settings of ``cfg`` to this process (node ``node``).

    Call after the Zenoh session is open, so its threads get the affinity and the scheduling
    policy too. Returns one :class:`RtSetting` per requested setting.
    """
    out: list[RtSetting] = []
    if cfg.switch_interval_s is not None:
        sys.setswitchinterval(cfg.switch_interval_s)
        out.append(
            RtSetting(
                "switch_interval", f"{cfg.switch_interval_s * 1e6:g} µs", True, "GIL hand-over"
            )
        )
    cores = cfg.affinity.get(node)  # type: ignore[call-overload]
    if cores:
        out.append(_affinity(list(cores)))
    if cfg.fifo_priority is not None:
        out.append(_fifo(fifo_priority(cfg.fifo_priority, node)))
    if cfg.mlockall:
        out.append(_mlockall())
    if cfg.torch_threads is not None:
        setting = _torch(cfg.torch_threads)
        if setting is not None:
            out.append(setting)
    return out


_SPIN = (
    "import os, sys\n"
    "os.sched_setaffinity(0, {int(sys.argv[1])})\n"
    "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n"
    "parent = int(sys.argv[2])\n"
    "while os.getppid() == parent:\n"
    "    for _ in range(100_000):\n"
    "        pass\n"
)
"""A keep-awake spinner: busy at SCHED_IDLE on one core until its parent is gone (a run killed
by SIGKILL cannot terminate it; it then stops within a few ms by itself)."""


def run_cores(cfg: RtConfig) -> list[int]:
    """The cores a run's processes may use: those of ``rt.affinity``, else every core."""
    pinned = sorted({c for cores in cfg.affinity.values() for c in cores})
    return pinned or sorted(os.sched_getaffinity(0))


@contextlib.contextmanager
def keep_awake(cfg: RtConfig) -> Iterator[RtSetting | None]:
    """With ``rt.keep_awake``, one SCHED_IDLE spinner process per core of the run, while open.

    A spinner runs only when nothing else wants its core, so it takes no time from the loop;
    it keeps the core from halting between steps, and on a virtual machine a halted CPU is
    slow to wake for the next message. Yields what was done (None when not asked); the
    spinners are terminated, then killed, on leaving.
    """
    if not cfg.keep_awake:
        yield None
        return
    if not hasattr(os, "SCHED_IDLE"):
        yield RtSetting("keep_awake", "on", False, "SCHED_IDLE not supported on this OS")
        return
    cores = run_cores(cfg)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _SPIN, str(c), str(os.getpid())],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        for c in cores
    ]
    try:
        yield RtSetting("keep_awake", "on", True, f"idle spinners on cores {cores}")
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(1.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def freeze_gc(cfg: RtConfig) -> RtSetting:
    """Right before the loop: collect, then freeze (and disable) the garbage collector."""
    if cfg.gc == "enabled":
        return RtSetting("gc", "enabled", True, "collector left on")
    gc.collect()
    gc.freeze()
    if cfg.gc == "freeze_disable":
        gc.disable()
        return RtSetting("gc", "freeze_disable", True, f"{gc.get_freeze_count()} objects frozen")
    return RtSetting("gc", "freeze", True, f"{gc.get_freeze_count()} objects frozen")


def thaw_gc() -> None:
    """After the loop: the collector back on, and the process out of its RT settings.

    Frozen objects go back to the collector's generations; the scheduling policy, the CPU
    affinity and the memory locks that :func:`apply_rt` set are undone (:func:`leave_rt`), so
    what a process does after its loop (writing a summary, a benchmark's next run) does not
    run at real-time priority.
    """
    gc.unfreeze()
    gc.enable()
    leave_rt()


def leave_rt() -> None:
    """Undo :func:`apply_rt` for every thread of this process (a no-op if it changed nothing)."""
    policy = _saved.pop("policy", None)
    if policy is not None:
        pol, prio = policy  # type: ignore[misc]
        param = os.sched_param(prio)
        _all_threads(lambda tid: os.sched_setscheduler(tid, pol, param))
    mask = _saved.pop("affinity", None)
    if mask is not None:
        _all_threads(lambda tid: os.sched_setaffinity(tid, mask))  # type: ignore[arg-type]
    unlock = _saved.pop("munlockall", None)
    if unlock is not None:
        unlock()  # type: ignore[operator]
    set_flush = _saved.pop("flush_denormal", None)
    if set_flush is not None:
        # Flush-to-zero is process-wide CPU state (MXCSR): left on, it changes every float
        # operation after the loop, in this process's summary code and in a test runner.
        set_flush(False)  # type: ignore[operator]
