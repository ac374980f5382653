"""Read throughput and memory of the log reader on synthetic rths logs (500 Hz steps).

Usage: python bench/logs.py [--minutes 60] [--small-minutes 1] [--json]

Writes two logs (``--small-minutes`` and ``--minutes`` long) in the recorder's format, then,
each in a fresh process, times a raw pass (``LogReader.messages``) and a full summary
(``rths inspect``'s ``summarize``) and reports steps per second and the peak RSS: memory
flat in the log's length means the two peaks are about equal.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_TEMPLATE = (
    '{"step":%d,"t":%r,"tick_ns":%d,"deadline_miss":%s,"held":false,"consecutive_misses":0,'
    '"f_ss_applied":%r,"wake_late_us":1.5,"r":1e-4,"u_ss":%r,"a_body":%r,"v_body":0.01,'
    '"v_bogie":-0.02,"x_t":%r,"v_t":0.03,"u_c":%r,"x_m":%r,"v_m":0.03,"a0":1.01,"a1":0.025,'
    '"a2":0.0003,"f_ss":%r,"current_cmd":1.0,"current":0.9,"stroke_velocity":0.03,'
    '"rig_flags":0,"lat_numerical_us":%r,"lat_controller_us":90.0,"lat_rig_us":80.0,'
    '"lat_return_us":70.0,"lat_step_us":%r,"compute_numerical_us":50.0,'
    '"compute_controller_us":20.0,"compute_rig_us":10.0}'
)


def write_log(path: Path, minutes: float) -> int:
    """A log of ``minutes`` at 500 Hz in the recorder's layout; returns the step count."""
    import math

    from mcap.writer import CompressionType, Writer

    from messages.records import RECORD_CLASSES, STEP_TOPIC
    from messages.schema import schema_bytes

    n = int(minutes * 60 * 500)
    with path.open("wb") as f:
        w = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library="rths/bench")
        ids = {}
        for topic, cls in RECORD_CLASSES.items():
            ids[topic] = w.register_channel(
                topic, "json", w.register_schema(cls.SCHEMA_NAME, "jsonschema", schema_bytes(cls))
            )
        w.add_metadata("rths.run", {"run_id": "bench"})
        t0 = 1_700_000_000_000_000_000
        cid = ids[STEP_TOPIC]
        for k in range(n):
            s = math.sin(0.0163 * k)
            lat = 380.0 + (k * 7919) % 200
            data = _TEMPLATE % (
                k, k * 0.002, 10**12 + k * 2_000_000, "true" if k % 5000 == 7 else "false",
                800 * s, 5e-3 * s, 0.3 * s, 5e-3 * s, 5.1e-3 * s, 4.9e-3 * s, 800 * s,
                lat / 4, lat,
            )  # fmt: skip
            w.add_message(cid, t0 + k * 2_000_000, data.encode(), t0 + k * 2_000_000, k)
        w.finish()
    return n


_CHILD = """
import json, resource, sys, time
sys.path.insert(0, {root!r})
from daemon.log.reader import LogReader
from daemon.log.summary import summarize
path = {path!r}
r = LogReader(path)
t0 = time.perf_counter(); n = sum(1 for _ in r.messages()); raw = time.perf_counter() - t0
t0 = time.perf_counter(); s = summarize(LogReader(path)); full = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({{"messages": n, "raw_s": raw, "summary_s": full, "steps": s.steps,
                  "p50": s.latency_us["p50"], "peak_rss_mb": rss / 1024}}))
"""


def measure(path: Path) -> dict[str, float]:
    """Time a raw pass and a summary of ``path`` in a fresh process."""
    out = subprocess.run(
        [sys.executable, "-c", _CHILD.format(root=str(ROOT), path=str(path))],
        capture_output=True,
        text=True,
        check=True,
    )
    d = json.loads(out.stdout)
    return {
        "steps": d["steps"],
        "file_mb": round(path.stat().st_size / 1e6, 1),
        "raw_steps_per_s": round(d["messages"] / d["raw_s"]),
        "inspect_steps_per_s": round(d["steps"] / d["summary_s"]),
        "inspect_s": round(d["summary_s"], 2),
        "peak_rss_mb": round(d["peak_rss_mb"], 1),
    }


def main(minutes: float, small_minutes: float) -> dict[str, object]:
    """Write both logs and measure them."""
    res: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, m in (("small", small_minutes), ("large", minutes)):
            p = Path(tmp) / f"{label}.mcap"
            t0 = time.perf_counter()
            write_log(p, m)
            res[label] = {"minutes": m, "write_s": round(time.perf_counter() - t0, 1)}
            res[label] |= measure(p)  # type: ignore[operator]
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="length of the large log (min)")
    ap.add_argument("--small-minutes", type=float, default=1.0, help="length of the small log")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    a = ap.parse_args()
    r = main(a.minutes, a.small_minutes)
    print(json.dumps(r, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in r.items()))
