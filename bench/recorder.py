"""Cost of MCAP recording to the loop: enqueue time, writer throughput, and the lateness of a
500 Hz loop thread with and without the recorder writing in the same process.

Usage: python bench/recorder.py [--seconds 10] [--rate 500] [--switch-interval 0.0005] [--json]

The loop thread paces absolute deadlines (sleep to 200 µs before, then spin on
perf_counter_ns), builds a StepRecord each period and hands it to the recorder; the lateness
of each wake-up is what the recorder's writer thread can cost the loop through the GIL.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from daemon.log.recorder import Recorder
from messages.records import StepRecord


def _step(k: int, tick_ns: int) -> StepRecord:
    s = (k % 100) / 100.0
    return StepRecord(
        step=k, t=k * 0.002, tick_ns=tick_ns, deadline_miss=False, held=False,
        consecutive_misses=0, f_ss_applied=800.0 * s, wake_late_us=1.0, r=1e-4 * s,
        u_ss=5e-3 * s, a_body=0.3 * s, v_body=0.02 * s, v_bogie=-0.01 * s, x_t=5e-3 * s,
        v_t=0.03 * s, u_c=5.1e-3 * s, x_m=4.9e-3 * s, v_m=0.03 * s, a0=1.0, a1=0.025,
        a2=3e-4, f_ss=800.0 * s, current_cmd=1.0, current=0.9, stroke_velocity=0.03 * s,
        rig_flags=0, lat_numerical_us=100.0, lat_controller_us=100.0, lat_rig_us=100.0,
        lat_return_us=100.0, lat_step_us=400.0 + k % 17, compute_numerical_us=50.0,
        compute_controller_us=20.0, compute_rig_us=10.0,
    )  # fmt: skip


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, math.ceil(q / 100 * len(xs)) - 1))]


def paced_loop(seconds: float, rate: float, rec: Recorder | None) -> dict[str, float]:
    """Run a paced loop; returns wake-up lateness and enqueue-time figures (µs)."""
    period = int(1e9 / rate)
    n = int(seconds * rate)
    late: list[float] = []
    enq: list[float] = []
    pc = time.perf_counter_ns
    nxt = pc() + period
    for k in range(n):
        remaining = nxt - pc()
        if remaining > 200_000:
            time.sleep((remaining - 200_000) / 1e9)
        while pc() < nxt:
            pass
        now = pc()
        late.append((now - nxt) / 1e3)
        if rec is not None:
            r = _step(k, time.monotonic_ns())
            t0 = pc()
            rec.add_step(r)
            enq.append((pc() - t0) / 1e3)
        nxt += period
        while nxt < pc():  # skip missed periods, never drift
            nxt += period
    out = {
        "late_p50_us": statistics.median(late),
        "late_p99_us": _pct(late, 99),
        "late_p999_us": _pct(late, 99.9),
        "late_max_us": max(late),
        "late_over_500us": sum(1 for x in late if x > 500.0),
        "periods": n,
    }
    if enq:
        out |= {
            "enqueue_p50_us": statistics.median(enq),
            "enqueue_p99_us": _pct(enq, 99),
            "enqueue_max_us": max(enq),
        }
    return {k: round(v, 2) if isinstance(v, float) else v for k, v in out.items()}


def writer_throughput(n: int, folder: Path) -> dict[str, float]:
    """Records per second the writer thread sustains when the queue is kept full."""
    rec = Recorder(folder / "thr.mcap", run_id="thr", queue_size=n + 1)
    rec.start()
    m0 = rec.mono0_ns
    recs = [_step(k, m0 + 2_000_000 * k) for k in range(n)]
    t0 = time.perf_counter()
    for r in recs:
        rec.add_step(r)
    stats = rec.finish()
    dt = time.perf_counter() - t0
    size = (folder / "thr.mcap").stat().st_size
    return {
        "records": stats.steps_written,
        "records_per_s": round(stats.steps_written / dt),
        "us_per_record": round(dt / n * 1e6, 2),
        "bytes_per_step_on_disk": round(size / n, 1),
        "mb_per_hour_at_500hz": round(size / n * 500 * 3600 / 1e6, 1),
    }


def main(seconds: float, rate: float, switch_interval: float | None) -> dict[str, object]:
    """All figures; the GIL switch interval is set as the supervisor would set it."""
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = paced_loop(seconds, rate, None)
        rec = Recorder(folder / "loop.mcap", run_id="bench")
        rec.start()
        with_rec = paced_loop(seconds, rate, rec)
        stats = rec.finish()
        thr = writer_throughput(20_000, folder)
    return {
        "machine": "see caller",
        "rate_hz": rate,
        "seconds": seconds,
        "switch_interval_s": sys.getswitchinterval(),
        "loop_without_recorder": base,
        "loop_with_recorder": with_rec | {"dropped": stats.steps_dropped},
        "writer": thr,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each loop run (s)")
    ap.add_argument("--rate", type=float, default=500.0, help="loop rate (Hz)")
    ap.add_argument(
        "--switch-interval", type=float, default=0.0005, help="sys.setswitchinterval (s)"
    )
    ap.add_argument("--json", action="store_true", help="print JSON only")
    a = ap.parse_args()
    res = main(a.seconds, a.rate, a.switch_interval)
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k}: {v}")
