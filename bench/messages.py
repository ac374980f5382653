"""Encode/decode cost of every wire message (µs per message), and of a step record's JSON.

Usage: python bench/messages.py [--batches 50] [--batch 2000] [--json]

Each figure is the median over batches of the mean time per call in a batch, timed with
perf_counter_ns; ``p99_us`` is the 99th percentile of those batch means.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from messages.codes import CommandAction, LifecycleState, MessageType, NodeId, Reason, Severity
from messages.definitions import (
    Command,
    ControllerOutput,
    Event,
    NumericalOutput,
    RigOutput,
    Status,
)
from messages.records import StepRecord, record_to_json
from messages.wire import Decoded, Decoder, Encoder

SAMPLES = {
    MessageType.NUMERICAL_OUTPUT: NumericalOutput(
        1e-3, -0.25, 0.012, -0.03, 2e-4, 55.5, 80.0, 3.0, 410.0, 10**12, 0, 0
    ),
    MessageType.CONTROLLER_OUTPUT: ControllerOutput(
        1e-3, 0.01, 1.02e-3, 1.01, 0.025, 3.1e-4, 0.012, -0.03, 12.0, 1
    ),
    MessageType.RIG_OUTPUT: RigOutput(950.0, 1.5, 1.45, 0.98e-3, 0.011, 9.0, 5),
    MessageType.COMMAND: Command(CommandAction.SAFE_STOP, Reason.NODE_VANISHED, 0.5),
    MessageType.EVENT: Event(
        NodeId.RIG, Severity.INTERLOCK, Reason.INTERLOCK_STROKE, 0.05, "x_m beyond ±50 mm"
    ),
    MessageType.STATUS: Status(NodeId.CONTROLLER, LifecycleState.ACTIVE, 30_000, 7, 150.0),
}


def _time(fn: Callable[[], object], batches: int, batch: int) -> dict[str, float]:
    for _ in range(batch):  # warm-up
        fn()
    means = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(batch):
            fn()
        means.append((time.perf_counter_ns() - t0) / batch / 1e3)
    means.sort()
    return {
        "median_us": round(statistics.median(means), 3),
        "p99_us": round(means[min(len(means) - 1, int(0.99 * len(means)))], 3),
    }


def main(batches: int, batch: int) -> dict[str, object]:
    """Time encode and decode of every message type; returns the figures."""
    enc, dec = Encoder("bench"), Decoder("bench")
    out: dict[str, object] = {}
    for kind, msg in SAMPLES.items():
        data = enc.encode(msg, 12345, 1)
        assert isinstance(dec.decode(data), Decoded)
        out[kind.name] = {
            "bytes": len(data),
            "encode": _time(lambda m=msg: enc.encode(m, 12345, 1), batches, batch),
            "decode": _time(lambda d=data: dec.decode(d), batches, batch),
        }
    rej = b"\x01" * 10
    out["REJECT_TRUNCATED"] = {"decode": _time(lambda: dec.decode(rej), batches, batch)}
    rec = StepRecord(
        step=1, t=0.002, tick_ns=1, deadline_miss=False, held=False, consecutive_misses=0,
        f_ss_applied=1.0, wake_late_us=3.0, r=1e-4, u_ss=1e-3, a_body=0.1, v_body=0.01,
        v_bogie=0.02, x_t=1e-3, v_t=0.01, u_c=1e-3, x_m=1e-3, v_m=0.01, a0=1.0, a1=0.02,
        a2=2e-4, f_ss=100.0, current_cmd=1.0, current=1.0, stroke_velocity=0.01, rig_flags=0,
        lat_numerical_us=100.0, lat_controller_us=100.0, lat_rig_us=100.0, lat_return_us=100.0,
        lat_step_us=400.0, compute_numerical_us=50.0, compute_controller_us=20.0,
        compute_rig_us=10.0,
    )  # fmt: skip
    out["STEP_RECORD_JSON"] = {
        "bytes": len(record_to_json(rec)),
        "encode": _time(lambda: record_to_json(rec), max(5, batches // 5), batch),
    }
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=50, help="number of timed batches")
    ap.add_argument("--batch", type=int, default=2000, help="calls per batch")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    a = ap.parse_args()
    res = main(a.batches, a.batch)
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{'message':<20} {'bytes':>5} {'encode µs':>10} {'decode µs':>10}")
        for name, r in res.items():
            assert isinstance(r, dict)
            e = r.get("encode", {}).get("median_us", float("nan"))
            d = r.get("decode", {}).get("median_us", float("nan"))
            print(f"{name:<20} {r.get('bytes', ''):>5} {e:>10.2f} {d:>10.2f}")
