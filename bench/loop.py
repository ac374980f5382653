"""Benchmark of the real-time loop: every node a process on this machine, Zenoh on loopback.

One long run at the nominal rate (default 60 s at 500 Hz), then the same loop paced faster
(500, 750, 1000 Hz by default; the numerics keep their 2 ms step, so a faster rate is the same
work per step in less wall time) to find the highest rate that holds the miss ratio at or below
0.1 %. Each run records its MCAP log like ``rths run`` does (the recorder thread is part of the
load) into a temporary folder, deleted afterwards. The deadline policy is set never to abort:
the point is to count. A run longer than the route lengthens its embankments; with the LSTM
backend that route is not the one the model learned (``numerical.outside_training`` is set):
its outputs are then not the physics, its cost per step is the same.

With ``--live`` the main run is done twice more: with the live view (``rths run --live``'s
Foxglove WebSocket server subscribed to the run's records, and a Foxglove protocol client, in
a process of its own, subscribed to every topic and counting what it receives), then with
``record.publish = false`` (nothing put on Zenoh). The JSON's ``live`` holds the three runs'
latency and misses, the p99 difference with the viewer against without, and the cost of
publishing itself (no viewer against publish off).

First a bare pacing loop (the supervisor's clock alone, no nodes) measures the machine's own
floor: on a shared VM the hypervisor's stalls skip slots whatever rths does. Prints per run:
steps, misses (late steps + skipped slots), whole-step latency p50/p99/p99.9/max (µs, slot
sent → RigOutput received by the supervisor), the supervisor's wake-up lateness, and each
hop's median (from the log). ``--json`` prints the same as one JSON object, with the machine's
load average before and after.

Example::

    python bench/loop.py                       # 60 s at 500 Hz, then the rate search
    python bench/loop.py --duration 10 --rates 500 --json
    python bench/loop.py -c deploy/bench.toml  # with SCHED_FIFO, affinity, mlockall
    python bench/loop.py --duration 60 --rates --live --json  # the live view's cost
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from daemon.config.root import RthsConfig, config_from_mapping, load_config  # noqa: E402
from daemon.log.reader import LogReader  # noqa: E402
from daemon.loop.launcher import LiveView, run_loop  # noqa: E402
from daemon.loop.report import percentiles, summary  # noqa: E402

HOPS = (
    "lat_numerical_us",
    "lat_controller_us",
    "lat_rig_us",
    "lat_return_us",
    "compute_numerical_us",
    "compute_controller_us",
    "compute_rig_us",
)


def bench_config(base: RthsConfig, rate_hz: float, duration_s: float) -> RthsConfig:
    """``base`` paced at ``rate_hz`` for ``duration_s`` of wall time, never aborting."""
    data = base.model_dump(mode="json")
    dt = base.step_dt
    steps = round(duration_s * rate_hz)
    sim_s = steps * dt
    # a route long enough for the run: lengthen the embankments around the bridge
    v = base.simulation.speed
    deck = 2 * base.bridge.suspension.side_span + base.bridge.suspension.main_span
    if base.bridge.kind != "suspension":
        deck = base.bridge.simply_supported.span
    need = (v * sim_s + 50.0 - deck) / 2.0
    data["bridge"]["approach_length"] = max(base.bridge.approach_length, need)
    if need > base.bridge.approach_length:
        # an LSTM learned the crossing at its own route; on this longer one its outputs are
        # not the physics, but its per-step cost, which is all this benchmark measures, is
        data["numerical"]["outside_training"] = True
    data["loop"].update(
        rate_hz=rate_hz,
        deadline_s=None,
        duration_s=sim_s,
        abort_consecutive=10**9,
        abort_ratio=1.0,
    )
    return config_from_mapping(data, "bench")


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def one_run(cfg: RthsConfig, keep: Path | None, live: bool = False) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="rths-bench-"))
    client = None
    try:
        view = None
        if live:
            import subprocess

            view = LiveView(port=_free_port())
            # the viewer in a process of its own (a thread here would share the supervisor's
            # GIL): it connects, retrying, once run_loop has started the server, before the
            # first tick, and counts what it receives until the server closes
            client = subprocess.Popen(
                [sys.executable, "-m", "tests.support.foxglove_ws", f"ws://127.0.0.1:{view.port}"],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                text=True,
            )
        res = run_loop(cfg, record=tmp / "bench.mcap", live=view)
        s = summary(res)
        hops: dict[str, Any] = {}
        if res.record_path is not None and res.record_path.exists():
            cols: dict[str, list[float]] = {h: [] for h in HOPS}
            for rec in LogReader(res.record_path).steps():
                for h in HOPS:
                    v = getattr(rec, h)
                    if v is not None:
                        cols[h].append(v)
            hops = {h: percentiles(np.array(v)) for h, v in cols.items()}
            if keep is not None:
                shutil.copy(res.record_path, keep)
        st = s["steps"]
        return {
            "rate_hz": s["rate_hz"],
            "exit_code": s["exit_code"],
            "message": s["message"],
            "steps": st["ticked"],
            "misses": st["misses"],
            "late_steps": st["misses"] - st["skipped_slots"],
            "skipped_slots": st["skipped_slots"],
            "miss_ratio": st["miss_ratio"],
            "max_consecutive_misses": st["max_consecutive_misses"],
            "latency_us": s["latency_us"],
            "wake_late_us": s["wake_late_us"],
            "hops_us": hops,
            "rt": s["rt"],
            "recorder": s["recorder"],
            "live": None if client is None else {"url": res.live_url} | _viewer_counts(client),
        }
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        shutil.rmtree(tmp, ignore_errors=True)


def _viewer_counts(client: Any) -> dict[str, Any]:
    """What the viewer process received (it ends when the server closes)."""
    import subprocess

    try:
        out, _ = client.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        client.terminate()
        out, _ = client.communicate(timeout=5)
    try:
        got = json.loads(out.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"client_subscribed": False, "client_received": {}}
    return {"client_subscribed": got["subscribed"], "client_received": got["received"]}


def bare_clock(cfg: RthsConfig, seconds: float) -> dict[str, Any]:
    """The machine's own floor: the supervisor's pacing alone (no Zenoh, no nodes, no work).

    The same :class:`Pacer` and RT settings as the supervisor, for ``seconds``: how late it
    wakes and how many slots it skips with nothing else of ours running.
    """
    from daemon.loop.pacing import Pacer
    from daemon.loop.rt import apply_rt, freeze_gc, thaw_gc

    period = round(cfg.tick_period * 1e9)
    pacer = Pacer(period, round(cfg.loop.spin_us * 1e3))
    n = round(seconds / cfg.tick_period)
    late = np.empty(n)
    apply_rt(cfg.rt, "supervisor")
    freeze_gc(cfg.rt)
    skipped = 0
    try:
        pacer.start()
        for i in range(n):
            slot = pacer.wait()
            skipped += slot.skipped
            late[i] = slot.late_ns / 1e3
    finally:
        thaw_gc()
    return {
        "slots": n + skipped,
        "skipped_slots": skipped,
        "skip_ratio": skipped / (n + skipped),
        "wake_late_us": percentiles(late),
    }


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:,.0f}"


def _line(r: dict[str, Any]) -> str:
    lat, hop = r["latency_us"], r["hops_us"]
    med = "/".join(_fmt(hop.get(h, {}).get("p50")) for h in HOPS[:4])
    return (
        f"{r['rate_hz']:6.0f} Hz  {r['steps']:7,d} steps  misses {r['misses']:6,d} "
        f"({r['miss_ratio']:.3%}; {r['skipped_slots']} skipped)  latency µs p50 "
        f"{_fmt(lat['p50'])} p99 {_fmt(lat['p99'])} p99.9 {_fmt(lat['p99_9'])} max "
        f"{_fmt(lat['max'])}  wake p99 {_fmt(r['wake_late_us']['p99'])}  hops p50 {med}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-c", "--config", type=Path, help="TOML config (default: bundled)")
    ap.add_argument("--duration", type=float, default=60.0, help="main run, wall s (60)")
    ap.add_argument("--rate", type=float, default=500.0, help="main run rate, Hz (500)")
    ap.add_argument(
        "--rates",
        type=float,
        nargs="*",
        default=[500.0, 750.0, 1000.0],
        help="rates of the search, Hz, in increasing order (500 750 1000)",
    )
    ap.add_argument("--search-duration", type=float, default=20.0, help="each search run, s")
    ap.add_argument("--max-miss-ratio", type=float, default=0.001, help="held ratio (0.001)")
    ap.add_argument("--keep", type=Path, help="copy the main run's MCAP log here")
    ap.add_argument(
        "--baseline", type=float, default=10.0, help="bare pacing loop first, s (10; 0: none)"
    )
    ap.add_argument(
        "--live",
        action="store_true",
        help="run the main run again with the live view (server + a subscribed client)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    base = load_config(args.config)
    load0 = os.getloadavg()
    t0 = time.time()
    floor = None
    if args.baseline > 0:
        floor = bare_clock(bench_config(base, args.rate, args.baseline), args.baseline)
        if not args.json:
            w = floor["wake_late_us"]
            print(
                f"bare clock ({args.baseline:g} s, no nodes): {floor['skipped_slots']} of "
                f"{floor['slots']:,} slots skipped ({floor['skip_ratio']:.3%}); wake-up "
                f"lateness µs p50 {_fmt(w['p50'])} p99 {_fmt(w['p99'])} max {_fmt(w['max'])}",
                flush=True,
            )
    main_run = one_run(bench_config(base, args.rate, args.duration), args.keep)
    if not args.json:
        print("main  " + _line(main_run), flush=True)
    live = None
    if args.live:
        cfg = bench_config(base, args.rate, args.duration)
        with_live = one_run(cfg, None, live=True)
        data = cfg.model_dump(mode="json")
        data["record"]["publish"] = False
        unpublished = one_run(config_from_mapping(data, "bench, record.publish = false"), None)
        keys = ("steps", "misses", "latency_us")
        p99 = [r["latency_us"]["p99"] for r in (main_run, with_live, unpublished)]
        live = {
            "without": {k: main_run[k] for k in keys},
            "with": {k: with_live[k] for k in (*keys, "live")},
            "unpublished": {k: unpublished[k] for k in keys},
            "p99_difference_us": None if None in p99[:2] else p99[1] - p99[0],
            "p99_publish_cost_us": None if None in p99[::2] else p99[0] - p99[2],
        }
        if not args.json:
            got = with_live["live"]["client_received"].get("/rths/step", 0)
            print(f"live  {_line(with_live)}  (viewer got {got:,} steps)", flush=True)
            print(f"nopub {_line(unpublished)}  (record.publish = false)", flush=True)
    search = []
    best = None
    for rate in args.rates:
        r = one_run(bench_config(base, rate, args.search_duration), None)
        search.append(r)
        if not args.json:
            print("rate  " + _line(r), flush=True)
        if r["miss_ratio"] <= args.max_miss_ratio and r["exit_code"] == 0:
            best = rate
        else:
            break
    out = {
        "machine": {
            "host": platform.node(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_avg_before": load0,
            "load_avg_after": os.getloadavg(),
        },
        "config": str(args.config) if args.config else "bundled defaults",
        "numerical_backend": base.numerical.backend,
        "bare_clock": floor,
        "main": main_run,
        "search": search,
        "live": live,
        "max_rate_hz_within_miss_ratio": best,
        "max_miss_ratio": args.max_miss_ratio,
        "wall_s": time.time() - t0,
    }
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        print(
            f"highest rate holding ≤ {args.max_miss_ratio:.1%} misses: "
            f"{'none of those tried' if best is None else f'{best:g} Hz'}; load average "
            f"{load0[0]:.2f} → {out['machine']['load_avg_after'][0]:.2f} on {os.cpu_count()} CPUs"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
