"""What running every node on its own host adds to a step: network namespaces vs loopback.

The same short RTHS twice: once with the supervisor in a hub namespace and each node in its own
namespace, joined by veth pairs (real TCP through a kernel IP hop; ``tests/support/netlab.py``),
once with every process on loopback. Prints the whole-step latency (slot k's start → RigOutput(k)
received, on the supervisor's clock) p50 / p99 and the per-hop medians of each, and the difference.
Needs root (``ip netns``); ``--router`` puts an ``rths router`` in the hub and every process in
client mode.

    python bench/multihost.py [--duration 4] [--router] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from daemon.config.root import config_from_mapping  # noqa: E402
from daemon.log.reader import LogReader  # noqa: E402
from daemon.loop.launcher import run_loop  # noqa: E402
from tests.support.fault_injection import fault_config  # noqa: E402
from tests.support.netlab import NetnsLab, run_across, unavailable  # noqa: E402

HOPS = ("lat_numerical_us", "lat_controller_us", "lat_rig_us", "lat_return_us", "lat_step_us")


def _figures(path: Path) -> dict[str, float | int | None]:
    steps = list(LogReader(path).steps())
    out: dict[str, float | int | None] = {"steps": len(steps)}
    for hop in HOPS:
        v = np.array([getattr(s, hop) for s in steps if getattr(s, hop) is not None], float)
        out[f"{hop}_p50"] = float(np.median(v)) if v.size else None
        if hop == "lat_step_us":
            out["lat_step_us_p99"] = float(np.percentile(v, 99)) if v.size else None
    out["misses"] = sum(s.deadline_miss for s in steps)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--duration",
        type=float,
        default=4.0,
        help="run length (s, default 4; the simply supported route is 4.5 s)",
    )
    ap.add_argument("--router", action="store_true", help="through an rths router (client mode)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args()
    why = unavailable()
    if why is not None:
        print(f"cannot run: {why}", file=sys.stderr)
        return 2
    cfg = fault_config(args.duration, 100_000)
    work = Path(tempfile.mkdtemp(prefix="rths-multihost-"))
    placement = {"numerical": "h1", "controller": "h2", "rig": "h3"}
    with NetnsLab(("h1", "h2", "h3")) as lab:
        across = run_across(
            lab, cfg, "bench-multihost", work / "across", placement=placement, router=args.router
        )
    if across.exit_code != 0:
        print(f"the run across namespaces failed: {across.summary['message']}", file=sys.stderr)
        return 1
    local_path = work / "loopback.mcap"
    local = run_loop(config_from_mapping(cfg), record=local_path)
    a, b = _figures(across.record), _figures(local_path)
    out = {
        "topology": "router, client mode" if args.router else "peers over TCP",
        "duration_s": args.duration,
        "across": a,
        "loopback": b,
        "added_step_p50_us": (a["lat_step_us_p50"] or 0.0) - (b["lat_step_us_p50"] or 0.0),
        "loopback_clean": local.outcome.clean,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{out['topology']}, {args.duration:g} s at 500 Hz; whole-step and per-hop medians (µs)")
    print(f"{'':12}" + "".join(f"{h.removeprefix('lat_').removesuffix('_us'):>12}" for h in HOPS)
          + f"{'step p99':>12}{'misses':>8}")  # fmt: skip
    for name, f in (("namespaces", a), ("loopback", b)):
        cells = "".join(
            f"{f[f'{h}_p50']:12.0f}" if f[f"{h}_p50"] is not None else f"{'—':>12}" for h in HOPS
        )
        print(f"{name:12}{cells}{f['lat_step_us_p99'] or float('nan'):12.0f}{f['misses']:8d}")
    print(f"added by the crossing: {out['added_step_p50_us']:+.0f} µs at the step median")
    return 0


if __name__ == "__main__":
    sys.exit(main())
