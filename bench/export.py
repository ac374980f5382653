"""Throughput and memory of the log tools on synthetic rths logs (500 Hz steps).

Usage: python bench/export.py [--minutes 60] [--small-minutes 1] [--only inspect,csv,...] [--json]

Writes two logs in the recorder's format (``bench/logs.py``'s writer): ``--small-minutes`` and
``--minutes`` long (60 min = 1.8 M steps). Then, each in a fresh process so the peak RSS is its
own, runs ``rths inspect``'s summary, ``rths export`` to CSV, Parquet and MATLAB, ``rths plot``
and ``rths diff`` of the log with itself, and reports steps per second and the peak RSS (MB).
Memory flat in the log's length means the small and large peaks are about equal (the .mat
export collects its columns, so its peak grows with the log).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TASKS = ("inspect", "csv", "parquet", "mat", "plot", "diff")

_CHILD = """
import json, resource, sys, time
sys.path.insert(0, {root!r})
from pathlib import Path
from daemon.log.reader import LogReader
task, path, tmp = {task!r}, Path({path!r}), Path({tmp!r})
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
r = LogReader(path)
t0 = time.perf_counter()
if task == "inspect":
    from daemon.log.summary import summarize
    steps = summarize(r).steps
elif task in ("csv", "parquet", "mat"):
    from daemon.log.export import export_log
    out = tmp / ("out." + task)
    steps = export_log(r, out, task, overwrite=True).rows
    out_mb = out.stat().st_size / 1e6
elif task == "plot":
    from daemon.log.plot import plot_log
    steps = plot_log(r, tmp / "figs").steps
else:
    from daemon.log.compare import diff_logs
    steps = diff_logs(r, LogReader(path)).common
dt = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
d = {{"steps": steps, "seconds": dt, "peak_rss_mb": rss / 1024, "start_rss_mb": base / 1024}}
if task in ("csv", "parquet", "mat"):
    d["output_mb"] = out_mb
print(json.dumps(d))
"""


def _write_log(path: Path, minutes: float) -> int:
    spec = importlib.util.spec_from_file_location("bench_logs", ROOT / "bench" / "logs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return int(mod.write_log(path, minutes))


def measure(task: str, path: Path, tmp: Path) -> dict[str, float]:
    """Run one task on ``path`` in a fresh process; steps/s and peak RSS."""
    code = _CHILD.format(root=str(ROOT), task=task, path=str(path), tmp=str(tmp))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    d = json.loads(out.strip().splitlines()[-1])
    res = {
        "steps_per_s": round(d["steps"] / d["seconds"]),
        "seconds": round(d["seconds"], 2),
        "peak_rss_mb": round(d["peak_rss_mb"], 1),
    }
    if "output_mb" in d:
        res["output_mb"] = round(d["output_mb"], 1)
    return res


def main(minutes: float, small_minutes: float, tasks: tuple[str, ...]) -> dict[str, object]:
    """Write both logs and measure every task on each."""
    res: dict[str, object] = {"machine": f"{platform.node()} ({platform.machine()})"}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for label, m in (("small", small_minutes), ("large", minutes)):
            p = tmp / f"{label}.mcap"
            t0 = time.perf_counter()
            n = _write_log(p, m)
            entry: dict[str, object] = {
                "minutes": m,
                "steps": n,
                "file_mb": round(p.stat().st_size / 1e6, 1),
                "write_s": round(time.perf_counter() - t0, 1),
            }
            for task in tasks:
                entry[task] = measure(task, p, tmp)
            res[label] = entry
            p.unlink()
    return res


def _print(r: dict[str, object], tasks: tuple[str, ...]) -> None:
    print(f"machine: {r['machine']}")
    for label in ("small", "large"):
        e = r[label]
        assert isinstance(e, dict)
        print(f"{label}: {e['minutes']} min, {e['steps']} steps, {e['file_mb']} MB")
        for task in tasks:
            t = e[task]
            extra = f", output {t['output_mb']} MB" if "output_mb" in t else ""
            print(
                f"  {task:8s} {t['steps_per_s']:>9,d} steps/s  {t['seconds']:>8.2f} s  "
                f"peak RSS {t['peak_rss_mb']:.1f} MB{extra}"
            )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="length of the large log (min)")
    ap.add_argument("--small-minutes", type=float, default=1.0, help="length of the small log")
    ap.add_argument("--only", default=",".join(TASKS), help=f"tasks, from {','.join(TASKS)}")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    a = ap.parse_args()
    chosen = tuple(t for t in a.only.split(",") if t)
    bad = [t for t in chosen if t not in TASKS]
    if bad:
        ap.error(f"unknown task(s) {bad}; choose from {TASKS}")
    result = main(a.minutes, a.small_minutes, chosen)
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        _print(result, chosen)
