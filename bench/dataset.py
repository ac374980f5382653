"""Wall time of building the training dataset (default: the full 135 conditions).

Usage: python bench/dataset.py [--workers 2] [--batch-size 68] [--quick] [--repeat 1]
                               [--out DIR] [--json]

Builds the dataset of the bundled configuration (``--quick``: the small test set) into a
temporary folder (or ``--out``, which must be absent or empty) and prints the wall time of the
whole build (bridge eigen-analysis, simulation, split, write), of the simulation alone, the
content hash and the machine's CPU count and load average at the start, since timings on a
shared machine depend on what else runs. With ``--repeat N`` it builds N times and also
checks that every build gives the same content hash. Target: under 3 minutes for
135 conditions on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from daemon.config.root import RthsConfig
from daemon.workflows.dataset_build import build_dataset, quick_config

TARGET_S = 180.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="worker processes (-)")
    ap.add_argument("--batch-size", type=int, default=68, help="conditions per batch (-)")
    ap.add_argument("--quick", action="store_true", help="the small --quick set instead")
    ap.add_argument("--repeat", type=int, default=1, help="builds timed (-)")
    ap.add_argument("--out", type=Path, default=None, help="keep the (last) dataset here")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    cfg = RthsConfig()
    if args.quick:
        cfg = quick_config(cfg)
    load = os.getloadavg()
    walls, sims, hashes = [], [], []
    n_steps = n_cond = 0
    with tempfile.TemporaryDirectory(prefix="rths-bench-dataset-") as tmp:
        for i in range(max(1, args.repeat)):
            out = Path(tmp) / f"d{i}"
            if args.out is not None and i == max(1, args.repeat) - 1:
                out = args.out
            res = build_dataset(
                cfg, out, workers=args.workers, batch_size=args.batch_size, quick=args.quick
            )
            walls.append(res.wall_s)
            sims.append(res.simulate_s)
            hashes.append(res.manifest["content_hash"])
            n_steps, n_cond = res.manifest["n_steps"], res.manifest["n_conditions"]
            if out.parent == Path(tmp):
                shutil.rmtree(out)
    report = {
        "machine": {"cpu_count": os.cpu_count(), "loadavg_at_start": [round(x, 2) for x in load]},
        "quick": args.quick,
        "workers": args.workers,
        "batch_size": args.batch_size,
        "n_conditions": n_cond,
        "n_steps": n_steps,
        "wall_s": {"median": statistics.median(walls), "max": max(walls), "all": walls},
        "simulate_s": {"median": statistics.median(sims), "max": max(sims)},
        "condition_steps_per_s": n_cond * n_steps / statistics.median(sims),
        "content_hash": hashes[-1],
        "reproducible": len(set(hashes)) == 1,
        "target_s": TARGET_S,
        "target_met": max(walls) < TARGET_S,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(
            f"{n_cond} conditions × {n_steps} steps, {args.workers} worker(s), batches of "
            f"{args.batch_size}; {os.cpu_count()} CPUs, load {load[0]:.2f} at start"
        )
        print(
            f"wall {report['wall_s']['median']:.1f} s (max {report['wall_s']['max']:.1f} s), "
            f"simulation {report['simulate_s']['median']:.1f} s; target < {TARGET_S:.0f} s: "
            f"{'met' if report['target_met'] else 'MISSED'}"
        )
        print(f"hash {hashes[-1]}" + ("" if report["reproducible"] else " — NOT reproducible"))
    return 0 if report["reproducible"] else 1


if __name__ == "__main__":
    sys.exit(main())
