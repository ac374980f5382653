"""Fault injection, the whole matrix: every process × SIGKILL / SIGSTOP / malformed flood.

For each case a real run (``rths run``, its three node processes, on loopback) is started, the
fault is injected once the run is stepping, and the outcome is checked (the expectations are in
:mod:`tests.support.fault_injection`). Prints one row per case: whether the outcome is what the
bench must do; how many runs it took (a run that faulted on its own before the injection, a VM pause
taken for a hang, is run again); how long the fault took to be detected (ms, and steps of 2 ms: the
target is 50 ms, 25 steps) and by whom; the exit code and reason; the steps in the log; for floods
the payloads sent and rejected. ``--json`` prints the same as JSON. A node's SIGKILL or SIGSTOP runs
with the loop's messages on the link the configuration picks (the udp link for an all-local run);
the supervisor's faults and the floods run them over Zenoh, where the harness sees the rig's outputs
and its flood reaches the nodes.

    python bench/faults.py                      # 12 cases, a few minutes on 2 cores
    python bench/faults.py --node rig --fault sigstop --json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.support.fault_injection import FAULTS, NODES, CaseResult, FaultCase, run_case  # noqa: E402

TARGET_MS = 50.0


def _row(r: CaseResult) -> list[str]:
    det = "—" if r.detection_ms is None else f"{r.detection_ms:6.1f}"
    steps = "—" if r.detection_steps is None else f"{r.detection_steps:5.1f}"
    if r.case.fault == "flood":
        rej = ", ".join(
            f"{n} {v['rejected']}/{v['sent']}" for n, v in r.rejected.items() if "sent" in v
        )
        extra = f"{r.sent} sent at {r.rate_hz:.0f} Hz/key; rejected {rej}"
    else:
        extra = r.safe_stop
    log = f"{r.steps_recorded}" + (f" (recovered {r.steps_recovered})" if r.steps_recovered else "")
    return [
        r.case.name,
        "PASS" if r.passed else "FAIL",
        str(r.attempts),
        det,
        steps,
        r.detected_by or "—",
        str(r.exit_code),
        r.reason or "—",
        log,
        extra,
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--node", choices=NODES, action="append", help="only these processes")
    ap.add_argument("--fault", choices=FAULTS, action="append", help="only these faults")
    ap.add_argument("--duration", type=float, default=3.0, help="run length (s, default 3)")
    ap.add_argument("--hang-steps", type=int, default=20, help="loop.hang_steps (default 20)")
    ap.add_argument(
        "--flood-hang-steps",
        type=int,
        default=150,
        help="loop.hang_steps of the flood cases (default 150: a flood is about rejection, and "
        "on a shared VM its load pauses processes past 40 ms)",
    )
    ap.add_argument(
        "--retries", type=int, default=3, help="reruns of a case that faulted on its own first"
    )
    ap.add_argument("--rate", type=float, default=1000.0, help="flood rate per key (Hz)")
    ap.add_argument("--keep", action="store_true", help="keep the runs' folders")
    ap.add_argument(
        "-c",
        "--config",
        type=Path,
        help="run the cases under this configuration's own deadline policy and hang limit "
        "(the default: a loose policy on the simply supported bridge, --hang-steps)",
    )
    ap.add_argument(
        "--defaults",
        action="store_true",
        help="run the cases under the bundled defaults, policy and all (what rths run does)",
    )
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args()
    base = None
    if args.config is not None or args.defaults:
        from daemon.config.root import load_config

        base = load_config(args.config).model_dump(mode="json")
    cases = [FaultCase(n, f) for n in (args.node or NODES) for f in (args.fault or FAULTS)]
    work = Path(tempfile.mkdtemp(prefix="rths-faults-"))
    results: list[CaseResult] = []
    t0 = time.monotonic()
    for i, case in enumerate(cases, 1):
        if not args.json:
            print(f"[{i}/{len(cases)}] {case.name} …", file=sys.stderr, flush=True)
        results.append(
            run_case(
                case,
                work / f"{i:02d}",
                duration_s=args.duration,
                hang_steps=args.flood_hang_steps if case.fault == "flood" else args.hang_steps,
                flood_rate_hz=args.rate,
                retries=args.retries,
                base=base,
            )
        )
    wall = time.monotonic() - t0
    crashes = [r.detection_ms for r in results if r.detection_ms is not None]
    out = {
        "machine": f"{platform.node()} ({platform.machine()}, {platform.system()})",
        "target_detection_ms": TARGET_MS,
        "config": str(args.config) if args.config else ("bundled" if args.defaults else "loose"),
        "hang_steps": args.hang_steps if base is None else base["loop"]["hang_steps"],
        "flood_hang_steps": args.flood_hang_steps,
        "wall_s": wall,
        "passed": sum(r.passed for r in results),
        "cases": [r.as_dict() for r in results],
        "detection_ms_max": max(crashes) if crashes else None,
        "within_target": all(d <= TARGET_MS for d in crashes),
        "workdir": str(work) if args.keep else None,
    }
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        head = ["case", "outcome", "runs", "detect ms", "steps", "by", "exit", "reason",
                "log steps", "safe stop / flood"]  # fmt: skip
        rows = [head, *(_row(r) for r in results)]
        widths = [max(len(row[c]) for row in rows) for c in range(len(head) - 1)]
        for row in rows:
            print("  ".join(v.ljust(w) for v, w in zip(row[:-1], widths, strict=False)), row[-1])
        print(
            f"\n{out['passed']}/{len(results)} cases as required; detection max "
            f"{out['detection_ms_max'] or float('nan'):.1f} ms (target {TARGET_MS:g} ms, "
            f"hang_steps {args.hang_steps}); {wall:.0f} s"
        )
        for r in results:
            for f in r.failures:
                print(f"  {r.case.name}: {f}")
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
