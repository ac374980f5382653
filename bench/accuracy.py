"""Accuracy of the virtual RTHS against its monolithic reference, and the ATS tracking.

The reference is the physics model with the Dahl damper inside, no actuator, no delay, no
load-cell noise (``daemon.loop.chain.run_chain(reference=True)``). The hybrid is the loop's own
numerics: ``run_chain`` in one process (the twin of a live run with no deadline misses), or, with
``--log``, the signals a live run recorded (``rths run``'s MCAP). Reported as fractions:

- peak value error ``(max|ŷ| − max|y|)/max|y|`` of a_body, u_ss, v_body (the seed's 3.03 %);
- peak error J3 ``max|ŷ − y|/max|y|`` (stricter);
- tracking of u_ss by x_m: cross-correlation delay (s) and NRMSE over the range of u_ss,
  with ATS and without (``controller.ats.enabled = false``);
- the same for the on-off skyhook law, whose bang-bang current is far more sensitive.

Example::

    python bench/accuracy.py --json                   # the whole crossing, the bundled LSTM
    python bench/accuracy.py --backend physics        # the physics model in the loop
    python bench/accuracy.py --log runs/<id>.mcap     # a live run against its reference
    python bench/accuracy.py -c deploy/bench-1khz.toml  # at 1 kHz: the 1 kHz LSTM, 1 ms steps
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from daemon.config.root import RthsConfig, config_from_mapping, load_config  # noqa: E402
from daemon.log.reader import LogReader  # noqa: E402
from daemon.loop.chain import ChainResult, accuracy, run_chain  # noqa: E402
from daemon.loop.steps import numerical_backend  # noqa: E402


def _with(cfg: RthsConfig, **over: dict[str, Any]) -> RthsConfig:
    data = cfg.model_dump(mode="json")
    for sec, vals in over.items():
        node = data
        *path, last = sec.split(".")
        for p in path:
            node = node[p]
        node[last] = {**node[last], **vals}
    return config_from_mapping(data, "accuracy")


def _from_log(path: Path, n: int) -> ChainResult:
    """A recorded run as a chain result (a step whose outputs never came: the nearest earlier)."""
    steps = list(LogReader(path).steps())[:n]
    m = len(steps)
    nan = float("nan")
    names = (
        "f_ss_applied", "u_ss", "a_body", "v_body", "v_bogie", "r", "x_t", "v_t", "u_c", "a0",
        "a1", "a2", "x_m", "v_m", "f_ss", "current_cmd", "current",
    )  # fmt: skip
    cols = {
        k: np.array([getattr(s, k) if getattr(s, k) is not None else nan for s in steps])
        for k in names
    }
    good = np.all([np.isfinite(cols[k]) for k in ("u_ss", "a_body", "v_body", "x_m")], axis=0)
    if not good.any():
        raise SystemExit(f"{path}: no step has its numerical and rig outputs")
    if not good.all():
        first = int(np.argmax(good))
        idx = np.maximum.accumulate(np.where(good, np.arange(m), first))
        cols = {k: v[idx] for k, v in cols.items()}
    last = steps[int(np.flatnonzero(good)[-1])]
    return ChainResult(
        time=np.array([s.t for s in steps]),
        f_applied=cols.pop("f_ss_applied"),
        observed=np.array([s.ats_observed is not False for s in steps]),
        fresh=good,
        flags=np.array([s.rig_flags or 0 for s in steps], dtype=np.int64),
        rtt_ns=np.zeros(m, dtype=np.int64),
        ats_final=(last.a0, last.a1, last.a2),  # type: ignore[arg-type]
        **cols,
    )


def _pct(acc: dict[str, Any]) -> dict[str, Any]:
    return {
        "peak_value_error_pct": {k: 100 * v for k, v in acc["peak_value_error"].items()},
        "peak_error_j3_pct": {k: 100 * v for k, v in acc["peak_error"].items()},
        "tracking_delay_ms": 1e3 * acc["tracking"]["delay_s"],
        "tracking_nrmse_pct": 100 * acc["tracking"]["nrmse"],
        "ats": acc["ats"],
        "steps": acc["steps"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-c", "--config", type=Path, help="TOML config (default: bundled)")
    ap.add_argument("--backend", choices=["physics", "lstm"], help="numerical.backend")
    ap.add_argument("--steps", type=int, help="steps (default: the whole route)")
    ap.add_argument("--log", type=Path, help="a live run's MCAP log to judge instead")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    if args.backend:
        cfg = _with(cfg, numerical={"backend": args.backend})
    t0 = time.perf_counter()
    # the reference is always the physics model with the damper inside
    ref_cfg = _with(cfg, numerical={"backend": "physics"})
    ref_backend = numerical_backend(ref_cfg)
    backend = ref_backend if cfg.numerical.backend == "physics" else numerical_backend(cfg)
    if args.steps:
        n = args.steps
    elif args.log:
        n = sum(1 for _ in LogReader(args.log).steps())
    else:
        n = backend.n_steps
    n = min(n, ref_backend.n_steps, backend.n_steps)
    ref = run_chain(ref_cfg, n, reference=True, numerical=ref_backend)
    out: dict[str, Any] = {"config": str(args.config or "bundled defaults"), "dt_s": cfg.step_dt}
    out["numerical_backend"] = cfg.numerical.backend
    out["law"] = cfg.rig.law.label()
    if args.log:
        out["log"] = str(args.log)
        out["hybrid"] = _pct(accuracy(_from_log(args.log, n), ref, cfg.step_dt))
    else:
        hyb = run_chain(cfg, n, numerical=backend)
        out["hybrid"] = _pct(accuracy(hyb, ref, cfg.step_dt))
        off = _with(cfg, **{"controller.ats": {"enabled": False}})
        unc = run_chain(off, n, numerical=backend)
        out["uncompensated"] = _pct(accuracy(unc, ref, cfg.step_dt))
        onoff = _with(cfg, **{"rig.law": {"kind": "skyhook", "skyhook": {"mode": "on_off"}}})
        ref_oo = run_chain(
            _with(ref_cfg, **{"rig.law": {"kind": "skyhook", "skyhook": {"mode": "on_off"}}}),
            n,
            reference=True,
            numerical=ref_backend,
        )
        out["on_off_skyhook"] = _pct(
            accuracy(run_chain(onoff, n, numerical=backend), ref_oo, cfg.step_dt)
        )
    out["steps"] = n
    out["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for name in ("hybrid", "uncompensated", "on_off_skyhook"):
        r = out.get(name)
        if r is None:
            continue
        pv, j3 = r["peak_value_error_pct"], r["peak_error_j3_pct"]
        print(
            f"{name:15s} peak value error % a_body {pv['a_body']:+.2f} u_ss {pv['u_ss']:+.2f} "
            f"v_body {pv['v_body']:+.2f} | J3 % a_body {j3['a_body']:.2f} u_ss {j3['u_ss']:.2f} "
            f"v_body {j3['v_body']:.2f} | tracking delay {r['tracking_delay_ms']:+.2f} ms "
            f"NRMSE {r['tracking_nrmse_pct']:.2f} %"
        )
    print(f"{n} steps ({n * cfg.step_dt:.1f} s), backend {cfg.numerical.backend}, {out['law']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
