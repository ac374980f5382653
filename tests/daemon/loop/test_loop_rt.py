"""RT hygiene: each setting applied or reported as not, undone after the loop, not inherited."""

import json
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import gc, json, os, subprocess, sys
    from daemon.loop.rt import apply_rt, freeze_gc, thaw_gc
    from daemon.loop.settings import RtConfig

    cfg = RtConfig(fifo_priority=10, mlockall=True, affinity={"rig": [0]}, gc="freeze_disable")
    out = {"settings": [s.as_dict() for s in apply_rt(cfg, "rig")]}
    out["gc"] = freeze_gc(cfg).as_dict()
    out["gc_enabled_in_loop"] = gc.isenabled()
    out["policy_in_loop"] = os.sched_getscheduler(0) & 0xFF
    out["affinity_in_loop"] = sorted(os.sched_getaffinity(0))
    child = "import os; print(os.sched_getscheduler(0))"
    out["child_policy"] = int(subprocess.check_output([sys.executable, "-c", child]))
    thaw_gc()
    out["policy_after"] = os.sched_getscheduler(0)
    out["affinity_after"] = sorted(os.sched_getaffinity(0))
    out["gc_enabled_after"] = gc.isenabled()
    print(json.dumps(out))
    """
)


def test_rt_settings_are_reported_undone_and_not_inherited() -> None:
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    out = json.loads(res.stdout)
    by = {s["name"]: s for s in out["settings"]}
    assert set(by) >= {"switch_interval", "affinity", "sched_fifo", "mlockall"}
    assert out["gc"]["applied"] and not out["gc_enabled_in_loop"] and out["gc_enabled_after"]
    fifo = by["sched_fifo"]
    if fifo["applied"]:
        assert out["policy_in_loop"] == 1  # SCHED_FIFO
        assert out["child_policy"] == 0  # reset on fork: nodes spawned later start normal
        assert out["policy_after"] == 0
    else:
        assert "CAP_SYS_NICE" in fifo["detail"]
    if by["affinity"]["applied"]:
        assert out["affinity_in_loop"] == [0]
    assert len(out["affinity_after"]) >= len(out["affinity_in_loop"])
    if not by["mlockall"]["applied"]:
        assert "CAP_IPC_LOCK" in by["mlockall"]["detail"]


KEEP_AWAKE = textwrap.dedent(
    """
    import os, time
    from daemon.loop.rt import keep_awake
    from daemon.loop.settings import RtConfig

    with keep_awake(RtConfig(keep_awake=True, affinity={"rig": [0]})) as setting:
        pid = os.getpid()
        print(setting.applied, open(f"/proc/{pid}/task/{pid}/children").read(), flush=True)
        time.sleep(60)
    """
)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False


def test_keep_awake_spinners_stop_when_the_run_is_killed() -> None:
    import os
    import signal
    import time

    if not hasattr(os, "SCHED_IDLE"):
        return
    p = subprocess.Popen([sys.executable, "-c", KEEP_AWAKE], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    applied, *pids = p.stdout.readline().split()
    assert applied == "True" and len(pids) == 1
    spinner = int(pids[0])
    assert _alive(spinner)
    p.send_signal(signal.SIGKILL)  # no finally runs: the spinner must notice by itself
    p.wait()
    deadline = time.monotonic() + 5.0
    while _alive(spinner) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not _alive(spinner), "the spinner outlived its killed parent"
