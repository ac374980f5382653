"""Benchmark of the real-time loop: every node a process on this machine, on loopback.

The loop's messages travel as the configuration's ``loop.link`` says (the bundled "auto": the
udp link for an all-local run; ``-c FILE`` with ``link = "zenoh"``: Zenoh publications).

``--runs`` runs of ``--duration`` s each (default one of 60 s) at the configuration's own rate
(real time: 1/dt of its numerical substructure; ``-c deploy/bench-1khz.toml`` is the 1 kHz
test). Each run records its MCAP log like ``rths run`` does (the recorder thread is part of the
load) into a temporary folder, deleted afterwards. The deadline policy is set never to abort:
the point is to count. A run longer than the route lengthens its embankments; with the LSTM
backend that route is not the one the model learned (``numerical.outside_training`` is set):
its outputs are then not the physics, its cost per step is the same.

Before the runs, in the same invocation:

- the bare clock: the numerical node's pacing alone (no Zenoh, no nodes, no work), the
  machine's own floor (on a shared VM the hypervisor's stalls skip slots whatever rths does);
- the transport floor (``bench/transport_floor.py``): the step's ring of three processes doing
  no work, over Zenoh and over raw UDP, with the same transport and RT settings;
- the Python around the math (``bench/node_step.py``): each node's whole step without
  transport.

Prints per run: steps, misses (late steps) and skipped slots, the step latency p50/p99/p99.9/max
(µs: slot k's start → F_ss(k) at the numerical node, as the deadline judges it), the clock's
wake-up lateness, each hop's median (from the log), and the machine's CPU time while the clock
ran (``cpu``: busy and stolen shares of all cores, :mod:`daemon.loop.cpu`; steal is the
hypervisor's, the host's spells made visible); then the loop's p50 and p99 as a ratio to each
floor, and the loop's p50 against 2× the UDP floor plus the nodes' compute.

``--ab block,poll`` runs, in one call, alternating, the configuration under each way of waiting
for a message (``loop.wait``; "block" is today's blocking read of the udp link, "poll" the
polled one at one SCHED_FIFO priority, "poll-50" with a 50 µs ``loop.poll_lead_us``,
"poll-nospin" without the idle spinners), ``--runs`` rounds of one run each, after the same bare
clock and floors (with ``--ab`` also the polled floors: ``udp-poll``, and ``shm``, a ring
through shared memory, ``bench/transport_floor.py``); each run prints as a line, the JSON's
``ab`` holds every run of each variant and their medians (latency p50/p99, misses + skipped,
each node's compute p50).

``--load N`` runs everything with N busy processes of normal priority beside it (started here,
stopped at the end: a lab PC also runs a viewer, a compile, a backup). ``--live`` repeats the
first run with the live view (``rths run --live``'s Foxglove server and a Foxglove client in a
process of its own), then with ``record.publish = false``; the JSON's ``live`` holds the three
runs and the p99 differences. ``--json`` prints one JSON object (``main`` is the first run:
``main.latency_us.p50/p99/p99_9``, ``main.misses``, ``main.steps``), with the machine's load
average before and after.

Example::

    python bench/loop.py -c deploy/bench.toml --runs 3 --json     # SCHED_FIFO, pinned, 3 × 60 s
    python bench/loop.py --duration 20                            # the bundled defaults
    python bench/loop.py -c deploy/bench.toml --load 2            # beside two busy processes
    python bench/loop.py -c deploy/bench-1khz.toml --duration 20  # 1 kHz
    python bench/loop.py -c deploy/bench.toml --ab block,poll --runs 3 --duration 10
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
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
    "force_latency_us",
    "lat_numerical_us",
    "lat_controller_us",
    "lat_rig_us",
    "lat_return_us",
    "compute_numerical_us",
    "compute_controller_us",
    "compute_rig_us",
)


def bench_config(base: RthsConfig, duration_s: float) -> RthsConfig:
    """``base`` at its own rate for ``duration_s`` of wall time, never aborting."""
    data = base.model_dump(mode="json")
    dt = base.step_dt
    steps = round(duration_s / base.tick_period)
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
        duration_s=sim_s,
        abort_consecutive=1_000_000,
        abort_ratio=1.0,
        miss_budget=1.0,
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
            "skipped_slots": st["skipped_slots"],
            "miss_ratio": st["miss_ratio"],
            "max_consecutive_misses": st["max_consecutive_misses"],
            "latency_us": s["latency_us"],
            "wake_late_us": s["wake_late_us"],
            "hops_us": hops,
            "rt": s["rt"],
            "recorder": s["recorder"],
            "cpu": s["cpu"],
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
    """The machine's own floor: the clock's pacing alone (no Zenoh, no nodes, no work).

    The same :class:`Pacer` and RT settings as the numerical node (``rt.profile``'s included),
    for ``seconds``: how late it wakes and how many slots it skips with nothing else of ours
    running.
    """
    from daemon.loop.pacing import Pacer
    from daemon.loop.rt import apply_rt, freeze_gc, plan_rt, thaw_gc

    rt = plan_rt(cfg.rt).config  # what rt.profile gives the numerical node here
    period = round(cfg.tick_period * 1e9)
    pacer = Pacer(period, round(cfg.loop.spin_us * 1e3))
    n = round(seconds / cfg.tick_period)
    late = np.empty(n)
    apply_rt(rt, "numerical")
    freeze_gc(rt)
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


VARIANTS = {
    "block": {"loop": {"wait": "block"}},
    "poll": {"loop": {"wait": "poll"}},
    "poll-50": {"loop": {"wait": "poll", "poll_lead_us": 50.0}},
    # the nodes' own polling in place of the idle spinners (rt.profile "off" keeps the [rt]
    # settings a configuration gives and fills in none, so the spinners stay off)
    "poll-nospin": {"loop": {"wait": "poll"}, "rt": {"profile": "off", "keep_awake": False}},
}
"""``--ab``'s variants: what each changes in the configuration."""


def variant_config(cfg: RthsConfig, name: str) -> RthsConfig:
    """``cfg`` with ``--ab`` variant ``name``'s changes."""
    data = cfg.model_dump(mode="json")
    for section, values in VARIANTS[name].items():
        data[section] = {**data[section], **values}
    return config_from_mapping(data, f"bench, --ab {name}")


def parse_variants(text: str) -> list[str]:
    """``--ab``'s comma-separated names; SystemExit 2 naming an unknown one."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in VARIANTS]
    if bad or not names:
        raise SystemExit(
            f"--ab {text!r}: {', '.join(bad) or 'no variant'} is not one of {', '.join(VARIANTS)}"
        )
    return names


def _median(values: list[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return None if not got else float(np.median(got))


def ab_medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The medians over one variant's runs of what ``--ab`` compares."""
    lat = [r["latency_us"] for r in runs]
    out: dict[str, Any] = {
        "runs": len(runs),
        "latency_p50_us": _median([x["p50"] for x in lat]),
        "latency_p99_us": _median([x["p99"] for x in lat]),
        "miss_ratio": _median([r["miss_ratio"] for r in runs]),
    }
    for h in ("compute_numerical_us", "compute_controller_us", "compute_rig_us"):
        out[f"{h[:-3]}_p50_us"] = _median([r["hops_us"].get(h, {}).get("p50") for r in runs])
    return out


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:,.0f}"


def _line(r: dict[str, Any]) -> str:
    lat, hop = r["latency_us"], r["hops_us"]
    med = "/".join(_fmt(hop.get(h, {}).get("p50")) for h in HOPS[1:5])
    return (
        f"{r['rate_hz']:6.0f} Hz  {r['steps']:7,d} steps  misses {r['misses']:6,d} "
        f"+ {r['skipped_slots']} skipped ({r['miss_ratio']:.3%})  latency µs p50 "
        f"{_fmt(lat['p50'])} p99 {_fmt(lat['p99'])} p99.9 {_fmt(lat['p99_9'])} max "
        f"{_fmt(lat['max'])}  wake p99 {_fmt(r['wake_late_us']['p99'])}  hops p50 {med}"
        f"  steal {'-' if r['cpu'] is None else format(r['cpu']['steal_pct'], '.1f') + ' %'}"
    )


def busy(n: int) -> list[subprocess.Popen[bytes]]:
    """``n`` busy processes of normal priority (a viewer, a compile, a backup on a lab PC)."""
    return [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
        for _ in range(n)
    ]


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else round(a / b, 3)


def _floor_ratios(
    run: dict[str, Any], floors: dict[str, Any], compute: dict[str, Any]
) -> dict[str, Any]:
    lat = run["latency_us"]
    out: dict[str, Any] = {}
    for name, f in floors.items():
        out[name] = {
            "p50": _ratio(lat["p50"], f["p50_us"]),
            "p99": _ratio(lat["p99"], f["p99_us"]),
        }
    udp = floors.get("udp")
    if udp is not None and compute:
        bound = 2 * udp["p50_us"] + compute["p50_us"]
        out["goal_p50_us"] = round(bound, 1)
        out["p50_within_goal"] = lat["p50"] is not None and lat["p50"] <= bound
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-c", "--config", type=Path, help="TOML config (default: bundled)")
    ap.add_argument("--duration", type=float, default=60.0, help="each run, wall s (60)")
    ap.add_argument("--runs", type=int, default=1, help="consecutive runs (1)")
    ap.add_argument("--keep", type=Path, help="copy the first run's MCAP log here")
    ap.add_argument(
        "--baseline", type=float, default=10.0, help="bare pacing loop first, s (10; 0: none)"
    )
    ap.add_argument(
        "--floor", type=float, default=10.0, help="each transport floor ring, s (10; 0: none)"
    )
    ap.add_argument("--load", type=int, default=0, help="busy processes beside it all (0)")
    ap.add_argument(
        "--live",
        action="store_true",
        help="run the first run again with the live view (server + a subscribed client)",
    )
    ap.add_argument(
        "--ab",
        type=parse_variants,
        help=f"alternate these variants run by run ({', '.join(VARIANTS)}), --runs rounds",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    base = load_config(args.config)
    load0 = os.getloadavg()
    t0 = time.time()
    hogs = busy(args.load)
    try:
        out = _bench(args, base)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    out["machine"] = {
        "host": platform.node(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_avg_before": load0,
        "load_avg_after": os.getloadavg(),
        "busy_processes": args.load,
    }
    out["wall_s"] = time.time() - t0
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        m = out["machine"]
        print(
            f"load average {m['load_avg_before'][0]:.2f} → {m['load_avg_after'][0]:.2f} on "
            f"{m['cpus']} CPUs, {args.load} busy process(es) beside"
        )
    return 0


def _bench(args: argparse.Namespace, base: RthsConfig) -> dict[str, Any]:
    from node_step import run as node_step_run
    from transport_floor import floors as transport_floors

    cfg = bench_config(base, args.duration)
    say = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    floor = None
    if args.baseline > 0:
        floor = bare_clock(cfg, args.baseline)
        w = floor["wake_late_us"]
        say(
            f"bare clock ({args.baseline:g} s, no nodes): {floor['skipped_slots']} of "
            f"{floor['slots']:,} slots skipped ({floor['skip_ratio']:.3%}); wake-up "
            f"lateness µs p50 {_fmt(w['p50'])} p99 {_fmt(w['p99'])} max {_fmt(w['max'])}"
        )
    floors: dict[str, Any] = {}
    if args.floor > 0:
        # with --ab also the polled rings: udp read as loop.wait = "poll" reads it, and a
        # shared-memory ring (a seqlock'd slot per member), what a shm link could cost at best
        rings = ["zenoh", "udp", *(["udp-poll", "shm"] if args.ab else [])]
        floors = transport_floors(base, args.floor, rings)
        for name, f in floors.items():
            say(
                f"floor {name:5s} ring of 3: p50 {f['p50_us']:.0f} µs  p99 {f['p99_us']:.0f}  "
                f"p99.9 {f['p99_9_us']:.0f}  max {f['max_us']:.0f}"
            )
    say(f"the loop's messages over {base.loop_link} (loop.link = {base.loop.link!r})")
    compute = node_step_run(args.config, 3000, None)["total"]
    say(f"nodes' compute (decode, step, encode), all three: p50 {compute['p50_us']:.0f} µs")
    if args.ab:
        return _ab(args, base, cfg, floor, floors, compute, say)
    runs = []
    for i in range(args.runs):
        r = one_run(cfg, args.keep if i == 0 else None)
        r["floor_ratio"] = _floor_ratios(r, floors, compute)
        runs.append(r)
        say(f"run {i + 1} " + _line(r))
        fr = r["floor_ratio"]
        if floors:
            say(
                "      ratio to the floor p50/p99: "
                + ", ".join(f"{n} {fr[n]['p50']}/{fr[n]['p99']}" for n in floors)
                + (
                    f"; goal p50 ≤ {fr['goal_p50_us']:.0f} µs: {fr['p50_within_goal']}"
                    if "goal_p50_us" in fr
                    else ""
                )
            )
    live = None
    if args.live:
        with_live = one_run(cfg, None, live=True)
        data = cfg.model_dump(mode="json")
        data["record"]["publish"] = False
        unpublished = one_run(config_from_mapping(data, "bench, record.publish = false"), None)
        keys = ("steps", "misses", "latency_us")
        first = runs[0]
        p99 = [r["latency_us"]["p99"] for r in (first, with_live, unpublished)]
        live = {
            "without": {k: first[k] for k in keys},
            "with": {k: with_live[k] for k in (*keys, "live")},
            "unpublished": {k: unpublished[k] for k in keys},
            "p99_difference_us": None if None in p99[:2] else p99[1] - p99[0],
            "p99_publish_cost_us": None if None in p99[::2] else p99[0] - p99[2],
        }
        got = with_live["live"]["client_received"].get("/rths/step", 0)
        say(f"live  {_line(with_live)}  (viewer got {got:,} steps)")
        say(f"nopub {_line(unpublished)}  (record.publish = false)")
    return {
        **_head(args, base, floor, floors, compute),
        "main": runs[0],
        "runs": runs,
        "live": live,
    }


def _head(
    args: argparse.Namespace,
    base: RthsConfig,
    floor: dict[str, Any] | None,
    floors: dict[str, Any],
    compute: dict[str, Any],
) -> dict[str, Any]:
    """What every result of this bench starts with: the loop measured and the floors of the call."""
    return {
        "config": str(args.config) if args.config else "bundled defaults",
        "link": base.loop_link,
        "numerical_backend": base.numerical.backend,
        "rate_hz": 1.0 / base.tick_period,
        "bare_clock": floor,
        "transport_floor": floors,
        "compute_us": compute,
    }


def _ab(
    args: argparse.Namespace,
    base: RthsConfig,
    cfg: RthsConfig,
    floor: dict[str, Any] | None,
    floors: dict[str, Any],
    compute: dict[str, Any],
    say: Any,
) -> dict[str, Any]:
    """``--ab``: the variants alternating, one run each per round, beside the same floors."""
    configs = {name: variant_config(cfg, name) for name in args.ab}
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in args.ab}
    for i in range(args.runs):
        for name, vcfg in configs.items():
            r = one_run(vcfg, None)
            r["floor_ratio"] = _floor_ratios(r, floors, compute)
            runs[name].append(r)
            hop = r["hops_us"]
            comp = "/".join(
                _fmt(hop.get(h, {}).get("p50"))
                for h in ("compute_numerical_us", "compute_controller_us", "compute_rig_us")
            )
            say(f"round {i + 1} {name:6s}{_line(r)}  compute p50 {comp}")
    medians = {name: ab_medians(rs) for name, rs in runs.items()}
    for name, m in medians.items():
        say(
            f"median {name:6s} p50 {_fmt(m['latency_p50_us'])} µs  p99 "
            f"{_fmt(m['latency_p99_us'])} µs  misses + skipped {m['miss_ratio']:.3%}  compute "
            f"p50 µs {_fmt(m['compute_numerical_p50_us'])}/"
            f"{_fmt(m['compute_controller_p50_us'])}/{_fmt(m['compute_rig_p50_us'])}"
        )
    return {
        **_head(args, base, floor, floors, compute),
        "ab": {"variants": list(args.ab), "runs": runs, "median": medians},
    }


if __name__ == "__main__":
    sys.exit(main())
