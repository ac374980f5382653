"""Round-trip time of one rig-bridge step on loopback: write (command) → read (its reply).

Usage: python bench/bridge_rtt.py [--variant udp|openfresco-tcp|openfresco-udp|all]
                                  [--steps 5000] [--rate 500] [--latency-ms 0] [--json]

Variants: ``udp`` (the rths protocol), ``openfresco-tcp`` (GenericTCP), ``openfresco-udp``
(GenericTCP over UDP, ECGenericTCP -udp). Each starts ``rths rig-emulator`` as a separate process
on a free loopback port (the physics of the virtual rig behind a real socket), configures the
bridge (its link check), drives it with a 2 Hz sine command at ``--rate`` Hz
(0: back to back) after a 1 s warm-up, and times every ``exchange`` with ``perf_counter_ns``:
the bridge's encode, send, the emulator's receive + physics step + reply, the bridge's receive,
match and decode. Prints p50 / p99 / p99.9 / max in µs and the steps without a reply in time.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _timing import latency_stats

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from daemon.config.root import config_from_mapping  # noqa: E402
from daemon.lifecycle import ReturnType  # noqa: E402
from daemon.loop.pacing import Pacer  # noqa: E402
from daemon.rig.interface import RigCommand  # noqa: E402
from daemon.rig.registry import create_backend  # noqa: E402

VARIANTS = {
    "udp": ("udp", "udp"),
    "openfresco-tcp": ("openfresco", "tcp"),
    "openfresco-udp": ("openfresco", "udp"),
}
"""variant → (rig.backend, transport)."""


def _emulator(
    protocol: str, transport: str, latency_ms: float
) -> tuple[subprocess.Popen[str], int]:
    cmd = [sys.executable, "-m", "daemon.cli", "rig-emulator", "--protocol", protocol]
    cmd += ["--port", "0", "--latency-ms", str(latency_ms), "--watchdog-ms", "5000"]
    if protocol == "openfresco":
        cmd += ["--transport", transport]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.search(r":(\d+)\s*$", line)
    if not m:
        proc.kill()
        raise SystemExit(f"rig-emulator did not start: {line!r}")
    return proc, int(m.group(1))


def run(variant: str, steps: int, rate: float, latency_ms: float) -> dict[str, object]:
    protocol, transport = VARIANTS[variant]
    proc, port = _emulator(protocol, transport, latency_ms)
    try:
        timeout_ms = max(5.0, 4 * latency_ms + 5.0)
        own: dict[str, object] = {"port": port, "reply_timeout_ms": timeout_ms}
        if protocol == "openfresco":
            own["transport"] = transport
        cfg = config_from_mapping(
            {
                "rig": {
                    "backend": protocol,
                    protocol: own,
                    "interlock": {"watchdog_steps": 10_000},
                }
            }
        )
        rig = create_backend(cfg)
        if rig.configure() is not ReturnType.OK or rig.activate() is not ReturnType.OK:
            raise SystemExit(f"bridge: {rig.error_message}")
        dt = cfg.simulation.dt
        warm = 0 if rate <= 0 else round(rate)
        pacer = Pacer(round(1e9 / rate)) if rate > 0 else None
        if pacer is not None:
            pacer.start()
        cmd = RigCommand()
        rtt = np.empty(steps, dtype=np.int64)
        fresh = np.empty(steps, dtype=bool)
        clock = time.perf_counter_ns
        for k in range(warm + steps):
            if pacer is not None:
                pacer.wait()
            cmd.step = k
            cmd.u_c = 2e-3 * math.sin(2 * math.pi * 2.0 * k * dt)
            cmd.v_body, cmd.v_bogie = 0.05, 0.0
            t0 = clock()
            rv = rig.exchange(cmd)
            t1 = clock()
            if rv is not ReturnType.OK:
                raise SystemExit(f"step {k}: {rv.name} {rig.drain_events()}")
            if k >= warm:
                rtt[k - warm] = t1 - t0
                fresh[k - warm] = rig.state.fresh
        stats = rig.stats.as_dict()
        rig.shutdown()
    finally:
        proc.terminate()
        proc.wait(5)
    ok = rtt[fresh]
    return {
        "variant": variant,
        "steps": steps,
        "rate_hz": rate,
        "added_latency_ms": latency_ms,
        "missed": int((~fresh).sum()),
        "rejected": stats["rejected"],
        "rtt": latency_stats(ok) if ok.size else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", choices=(*VARIANTS, "all"), default="all")
    ap.add_argument("--steps", type=int, default=5000, help="timed steps (-)")
    ap.add_argument("--rate", type=float, default=500.0, help="step rate (Hz); 0: back to back")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="emulator's added latency (ms)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if args.steps < 10 or args.rate < 0 or args.latency_ms < 0:
        ap.error("--steps ≥ 10, --rate ≥ 0 and --latency-ms ≥ 0 required")
    variants = tuple(VARIANTS) if args.variant == "all" else (args.variant,)
    res = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
        "results": [run(v, args.steps, args.rate, args.latency_ms) for v in variants],
    }
    if args.json:
        print(json.dumps(res))
        return
    rate = f"{args.rate:g} Hz" if args.rate > 0 else "back to back"
    print(f"bridge step round trip on loopback, {args.steps} steps at {rate}, {res['machine']}")
    print(f"{'':16s}{'p50':>9s}{'p99':>9s}{'p99.9':>9s}{'max':>9s}  (µs)   missed")
    for r in res["results"]:  # type: ignore[attr-defined]
        s = r["rtt"]
        print(
            f"{r['variant']:16s}{s['p50_us']:9.1f}{s['p99_us']:9.1f}{s['p99_9_us']:9.1f}"
            f"{s['max_us']:9.1f}   {r['missed']}"
        )


if __name__ == "__main__":
    main()
