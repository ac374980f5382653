"""Accuracy of the virtual RTHS against its monolithic reference: every J, over conditions.

The reference is the physics model with the Dahl damper inside, no actuator, no delay, no
load-cell noise (``daemon.loop.chain.run_chain(reference=True)``), at the same cable
temperature, law and rate as the hybrid. The hybrid is the loop's own numerics: ``run_chain``
in one process (the twin of a live run with no deadline misses), or, with ``--log``, the
signals a live run recorded (``rths run``'s MCAP). Reported in % (J1 in ms):

- J1–J9 of the vRTHS benchmark (``substructures.controller.metrics.BENCHMARK_CRITERIA``): J1
  tracking delay, J2/J3 normalised RMS and peak tracking error of x_m against the target x_t,
  J4/J5 of x_m against the reference's u_ss, J6/J8 and J7/J9 the normalised RMS and peak error
  of the car body's acceleration and velocity;
- per response (a_body, u_ss, v_body) the peak error ``max|ŷ − y|/max|y|`` (J3 of a response
  in this project's tables), the peak value error ``(max|ŷ| − max|y|)/max|y|`` (the seed's
  3.03 %), and the RMS level error ``RMS(ŷ)/RMS(y) − 1`` (also of F_ss and the coil current);
- for the on-off skyhook, the timing of its current switches against the reference's
  (matched fraction, bias, mean and p95 |error| in ms, spurious switches per reference one).

Conditions are the product of ``--backends``, ``--laws``, ``--temperatures``, ``--rate`` and
``--snr-db``; each (law, temperature, rate, SNR) runs its reference once for every backend,
and those groups run in parallel over ``--workers`` processes. ``--compensators ats,amb`` runs
each backend's hybrid once per compensator (``controller.compensator``), against the same
reference.

``--snr-db`` sweeps the virtual rig's load-cell noise (``[rig.load_cell] snr_db``: white
Gaussian noise of rms ``full_scale_n / 10^(snr_db/20)``, ``none`` for none), drawn from
``[rig.load_cell] seed``, so a sweep is reproducible and its SNRs scale one noise sequence.
The reference's load cell is exact at every SNR. Each row names its SNR and the noise rms it
asked for beside the one the load cell added over the run (measured − true force).

Example::

    python bench/accuracy.py --json                      # the config's condition, both laws
    python bench/accuracy.py --temperatures -27,0 --backends lstm,physics --workers 2
    python bench/accuracy.py --temperatures all --laws clipped --rate 500,1000
    python bench/accuracy.py --snr-db 60,40,20 --laws clipped   # a load-cell noise sweep
    python bench/accuracy.py --log runs/<id>.mcap        # a live run against its reference
    python bench/accuracy.py --temperatures -27,0 --laws clipped --compensators ats,amb
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from daemon.config.root import RthsConfig, config_from_mapping, load_config  # noqa: E402
from daemon.errors import InputError  # noqa: E402
from daemon.log.reader import LogReader  # noqa: E402
from daemon.loop.chain import ChainResult, accuracy, run_chain  # noqa: E402
from daemon.loop.steps import PhysicsBackend, numerical_backend  # noqa: E402
from daemon.rig.virtual import VirtualRig  # noqa: E402

LAWS: dict[str, dict[str, Any]] = {
    "clipped": {"kind": "skyhook", "skyhook": {"mode": "clipped", "c_sky": 50e3}},
    "onoff": {"kind": "skyhook", "skyhook": {"mode": "on_off"}},
}
"""``--laws`` names: the clipped skyhook at 50 kN·s/m and the on-off skyhook (2 A)."""

RESPONSES = ("a_body", "u_ss", "v_body")


def _with(cfg: RthsConfig, **over: dict[str, Any]) -> RthsConfig:
    data = cfg.model_dump(mode="json")
    for sec, vals in over.items():
        node = data
        *path, last = sec.split(".")
        for p in path:
            node = node[p]
        node[last] = {**node[last], **vals}
    return config_from_mapping(data, "accuracy")


NO_NOISE = "none"
"""The ``--snr-db`` value for a load cell without noise."""

Snr = float | str | None
"""A load-cell SNR of the sweep (dB), :data:`NO_NOISE`, or None: the config's load cell."""


def condition_config(
    cfg: RthsConfig,
    *,
    backend: str,
    law: str | None,
    delta_t: float,
    rate_hz: float,
    snr_db: Snr = None,
) -> RthsConfig:
    """``cfg`` at one condition. A new rate keeps the physics sub-step's length and, for a
    bundled LSTM, picks the bundled model trained at that step; ``snr_db`` sets the load
    cell's noise (its seed kept)."""
    over: dict[str, dict[str, Any]] = {
        "numerical": {"backend": backend},
        "temperature": {"delta_t": delta_t},
    }
    if law is not None:
        over["rig.law"] = {**LAWS[law], "skyhook": LAWS[law]["skyhook"]}
    if snr_db is not None:
        over["rig.load_cell"] = {
            "noise_rms_n": None,
            "snr_db": None if snr_db == NO_NOISE else snr_db,
        }
    sim = cfg.simulation
    if rate_hz != sim.output_rate_hz:
        sub = max(1, round(sim.substeps * sim.output_rate_hz / rate_hz))
        over["simulation"] = {"output_rate_hz": rate_hz, "substeps": sub}
        model = cfg.numerical.model
        if model is None or str(model).startswith("bundled:"):
            over["numerical"]["model"] = None
    return _with(cfg, **over)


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
        _fail(f"{path}: no step has its numerical and rig outputs")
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


def pct(acc: dict[str, Any]) -> dict[str, Any]:
    """:func:`daemon.loop.chain.accuracy`'s fractions as the report's % and ms."""
    bench = {k: (1e3 * v if k == "J1" else 100 * v) for k, v in acc["benchmark"].items()}
    out: dict[str, Any] = {
        "J": bench,
        "J_units": {k: ("ms" if k == "J1" else "%") for k in bench},
        "peak_error_j3_pct": {k: 100 * v for k, v in acc["peak_error"].items()},
        "peak_value_error_pct": {k: 100 * v for k, v in acc["peak_value_error"].items()},
        "rms_value_error_pct": {k: 100 * v for k, v in acc["rms_value_error"].items()},
        "tracking_delay_ms": 1e3 * acc["tracking"]["delay_s"],
        "tracking_nrmse_pct": 100 * acc["tracking"]["nrmse"],
        "ats": acc["ats"],
        "steps": acc["steps"],
        "outcome": acc["outcome"],
        "stopped_at_step": acc["stopped_at_step"],
        "stop": acc["stop"],
    }
    sw = acc.get("switching")
    if sw is not None:
        out["switching"] = {
            "n_reference": sw["n_reference"],
            "n_hybrid": sw["n_hybrid"],
            "matched_pct": 100 * sw["matched"],
            "spurious_pct": 100 * sw["spurious"],
            "bias_ms": 1e3 * sw["bias"],
            "mean_abs_ms": 1e3 * sw["mean_abs"],
            "p95_abs_ms": 1e3 * sw["p95_abs"],
        }
    return out


class TappedLoadCell:
    """A load cell that keeps what it added to each force it measured (measured − true, N):
    the noise (and quantisation) a run's force carried."""

    def __init__(self, cell: Any) -> None:
        self.cell = cell
        self.added: list[float] = []

    def reset(self) -> None:
        self.cell.reset()
        self.added.clear()

    def measure(self, force: float) -> tuple[float, bool]:
        f, at_full_scale = self.cell.measure(force)
        self.added.append(f - force)
        return f, at_full_scale

    def rms(self) -> float:
        """RMS of what it added over the run (N)."""
        return float(np.sqrt(np.mean(np.square(self.added)))) if self.added else 0.0


def load_cell_row(cfg: RthsConfig, snr_db: Snr, cell: TappedLoadCell | None) -> dict[str, Any]:
    """The load cell of a condition: its SNR (dB; None: no noise), the noise rms its config
    asks for and the one it added over the run (N)."""
    lc = cfg.rig.load_cell
    return {
        "snr_db": lc.snr_db,
        "swept": snr_db is not None,
        "noise_rms_n": lc.noise_rms,
        "added_rms_n": None if cell is None else cell.rms(),
    }


@dataclass(frozen=True)
class Condition:
    """One (law, temperature, rate, load-cell SNR) of a grid: the physics reference's config
    and backend, and the steps run (the route's, or fewer)."""

    base: RthsConfig
    law: str | None
    delta_t: float
    rate_hz: float
    ref_cfg: RthsConfig
    physics: PhysicsBackend
    n: int
    snr_db: Snr = None

    @classmethod
    def of(
        cls,
        cfg_data: dict[str, Any],
        source: str,
        law: str | None,
        delta_t: float,
        rate_hz: float,
        steps: int | None,
        snr_db: Snr = None,
    ) -> Condition:
        """The condition of the config ``cfg_data`` (``source`` names it in errors)."""
        base = config_from_mapping(cfg_data, source)
        ref_cfg = condition_config(
            base, backend="physics", law=law, delta_t=delta_t, rate_hz=rate_hz
        )
        physics = PhysicsBackend(ref_cfg)
        n = physics.n_steps if steps is None else min(steps, physics.n_steps)
        return cls(base, law, delta_t, rate_hz, ref_cfg, physics, n, snr_db)

    def reference(self, numerical: Any = None) -> ChainResult:
        """The monolithic reference over the condition's steps (``numerical``: a wrapper of
        its physics backend, default the backend itself)."""
        num = self.physics if numerical is None else numerical
        return run_chain(self.ref_cfg, self.n, reference=True, numerical=num)

    def backend(self, name: str) -> tuple[RthsConfig, Any, int, dict[str, Any]]:
        """Backend ``name``'s config, numerical substructure (the reference's physics shared),
        steps it runs (no more than its route has) and the row naming the condition."""
        cfg = condition_config(
            self.base,
            backend=name,
            law=self.law,
            delta_t=self.delta_t,
            rate_hz=self.rate_hz,
            snr_db=self.snr_db,
        )
        num = self.physics if name == "physics" else numerical_backend(cfg)
        row: dict[str, Any] = {
            "backend": name,
            "law": cfg.rig.law.label(),
            "temperature_degc": self.delta_t,
            "rate_hz": cfg.simulation.output_rate_hz,
        }
        return cfg, num, min(self.n, num.n_steps), row

    def tapped_rig(self, cfg: RthsConfig) -> tuple[VirtualRig | None, TappedLoadCell | None]:
        """The virtual rig of ``cfg`` with its load cell tapped (None, None: another
        backend, run as ``cfg`` names it)."""
        if cfg.rig.backend != "virtual":
            return None, None
        rig = VirtualRig(cfg)
        cell = TappedLoadCell(rig.load_cell)
        rig.load_cell = cell  # type: ignore[assignment]
        return rig, cell


def run_groups(
    run: Callable[..., list[dict[str, Any]]],
    job: tuple[Any, ...],
    groups: list[tuple[Any, ...]],
    extra: tuple[Any, ...],
    workers: int,
) -> list[dict[str, Any]]:
    """The rows of ``run(*job, *group, *extra)`` for each group in order, in up to
    ``workers`` processes."""
    rows: list[dict[str, Any]] = []
    if workers == 1 or len(groups) == 1:
        for g in groups:
            rows.extend(run(*job, *g, *extra))
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(groups))) as pool:
            futs = [pool.submit(run, *job, *g, *extra) for g in groups]
            for f in futs:
                rows.extend(f.result())
    return rows


def run_group(
    cfg_data: dict[str, Any],
    backends: list[str],
    law: str | None,
    delta_t: float,
    rate_hz: float,
    snr_db: Snr,
    steps: int | None,
    uncompensated: bool,
    compensators: list[str] | None = None,
) -> list[dict[str, Any]]:
    """One (law, temperature, rate, SNR): its reference once, then every backend's hybrid (one
    row per compensator of ``compensators``, default the config's)."""
    cond = Condition.of(cfg_data, "accuracy", law, delta_t, rate_hz, steps, snr_db)
    ref_cfg = cond.ref_cfg
    on_off = ref_cfg.rig.law.kind == "skyhook" and ref_cfg.rig.law.skyhook.mode == "on_off"
    ref = cond.reference()
    rows = []
    for name, comp in [(b, c) for b in backends for c in compensators or [None]]:
        t0 = time.perf_counter()
        cfg, num, m, row = cond.backend(name)
        if comp is not None:
            cfg = _with(cfg, controller={"compensator": comp})
        row["compensator"] = cfg.controller.compensator
        row["dt_s"] = cfg.step_dt
        rig, cell = cond.tapped_rig(cfg)
        hyb = run_chain(cfg, m, numerical=num, rig=rig)
        row["load_cell"] = load_cell_row(cfg, snr_db, cell)
        row["hybrid"] = pct(accuracy(hyb, ref, cfg.step_dt, switching=on_off))
        if uncompensated:
            # no compensation whichever ran: the ATS, switched off
            off = _with(
                cfg, controller={"compensator": "ats"}, **{"controller.ats": {"enabled": False}}
            )
            unc = run_chain(off, m, numerical=num)
            row["uncompensated"] = pct(accuracy(unc, ref, cfg.step_dt, switching=on_off))
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def _fail(msg: str) -> NoReturn:
    """Bad input: the reason on stderr, exit 2."""
    print(f"error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(f"{what} {text!r}: not a comma-separated list of numbers")
    if not vals or not all(math.isfinite(v) for v in vals):
        _fail(f"{what} {text!r}: give at least one finite number")
    return vals


def _snrs(text: str) -> list[Snr]:
    """``--snr-db``: SNRs (dB) in [0, 200], or ``none`` (no noise)."""
    out: list[Snr] = []
    for v in (v.strip() for v in text.split(",")):
        if not v:
            continue
        if v.lower() == NO_NOISE:
            out.append(NO_NOISE)
            continue
        try:
            x = float(v)
        except ValueError:
            _fail(f"--snr-db {v!r}: not a number of dB, nor {NO_NOISE!r}")
        if not 0.0 <= x <= 200.0:
            _fail(f"--snr-db {v} dB: outside 0 … 200 dB ([rig.load_cell] snr_db)")
        out.append(x)
    if not out:
        _fail(f"--snr-db {text!r}: give at least one SNR (dB) or {NO_NOISE!r}")
    return out


def _names(text: str, what: str, allowed: tuple[str, ...]) -> list[str]:
    vals = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in vals if v not in allowed]
    if bad or not vals:
        _fail(f"{what} {text!r}: choose from {', '.join(allowed)}")
    return vals


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a text table: J1 (ms), J2–J9 and the responses' J3 and RMS level error
    (%), with each row's load-cell SNR (dB) and the noise rms it added (N)."""
    head = (
        f"{'backend':8s} {'comp':4s} {'law':22s} {'ΔT °C':>6s} {'Hz':>5s} {'SNR dB':>6s}"
        f" {'noise N':>7s} {'J1 ms':>6s}"
        + "".join(f" {f'J{i} %':>6s}" for i in range(2, 10))
        + f" {'J3 a %':>7s} {'J3 u %':>7s} {'rms u %':>7s} {'rms F %':>7s} {'switch':>16s}"
    )
    lines = [head]
    for r in rows:
        for variant in ("hybrid", "uncompensated"):
            h = r.get(variant)
            if h is None:
                continue
            j, p, rv = h["J"], h["peak_error_j3_pct"], h["rms_value_error_pct"]
            sw = h.get("switching")
            swt = f"{sw['mean_abs_ms']:5.2f} ms {sw['matched_pct']:4.0f} %" if sw else "-"
            law = r["law"] if variant == "hybrid" else "  ATS off"
            lc = r.get("load_cell") or {}
            snr = "-" if lc.get("snr_db") is None else f"{lc['snr_db']:g}"
            added = lc.get("added_rms_n") if variant == "hybrid" else None
            noise = "-" if added is None else f"{added:.3g}"
            lines.append(
                f"{r['backend']:8s} {r.get('compensator', 'ats'):4s} {law[:22]:22s} "
                f"{r['temperature_degc']:6.1f} "
                f"{r['rate_hz']:5.0f} {snr:>6s} {noise:>7s} {j['J1']:6.2f}"
                + "".join(f" {j[f'J{i}']:6.2f}" for i in range(2, 10))
                + f" {p['a_body']:7.2f} {p['u_ss']:7.2f} {rv['u_ss']:+7.2f} {rv['f_ss']:+7.2f}"
                f" {swt:>16s}"
            )
            if h.get("stopped_at_step") is not None:
                lines.append(
                    f"  ^ {h['outcome']} at step {h['stopped_at_step']}: {h['stop']}; "
                    f"its J are over the {h['steps']} steps it ran"
                )
    lines.append(
        "J1 tracking delay; J2/J3 tracking RMS/peak error (x_m vs x_t); J4/J5 x_m vs the "
        "reference's u_ss; J6/J8 a_body and J7/J9 v_body RMS/peak error; J3 a/u: peak error of "
        "a_body/u_ss; rms: RMS level error; switch: on-off switch timing mean |error| and the "
        "reference's switches matched; SNR: the load cell's against its full scale, noise: "
        "the rms it added to the force over the run (the reference's load cell is exact)"
    )
    return "\n".join(lines)


def _joined(argv: list[str]) -> list[str]:
    """``--temperatures -27,0`` as ``--temperatures=-27,0`` (and ``--snr-db``): argparse
    takes a value starting with '-' that is not one number for an option."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a in ("--temperatures", "--snr-db"):
            out.append(f"{a}={next(it, '')}")
        else:
            out.append(a)
    return out


def checked_config(args: argparse.Namespace, min_steps: int | None = None) -> RthsConfig:
    """The config of ``-c`` (the bundled defaults without), once ``--workers`` and, given
    ``min_steps``, ``--steps`` are checked: bad input exits 2."""
    if args.workers < 1:
        _fail(f"--workers {args.workers}: give at least 1")
    if min_steps is not None and args.steps is not None and args.steps < min_steps:
        _fail(f"--steps {args.steps}: give at least {min_steps}")
    try:
        return load_config(args.config)
    except InputError as exc:
        _fail(str(exc))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-c", "--config", type=Path, help="TOML config (default: bundled)")
    ap.add_argument("--backends", help="lstm,physics (default: the config's numerical.backend)")
    ap.add_argument("--backend", choices=["physics", "lstm"], help="one backend (as --backends)")
    ap.add_argument("--laws", default="clipped,onoff", help="clipped,onoff (default: both)")
    ap.add_argument(
        "--temperatures",
        help="cable temperature changes ΔT (°C), comma-separated, or 'all' for the dataset's "
        "(default: the config's temperature.delta_t)",
    )
    ap.add_argument("--rate", help="loop rates (Hz), e.g. 500,1000 (default: the config's)")
    ap.add_argument(
        "--snr-db",
        help="load-cell SNRs against full scale (dB), e.g. 60,40,20, 'none' for no noise "
        "(default: the config's [rig.load_cell])",
    )
    ap.add_argument("--steps", type=int, help="steps (default: the whole route)")
    ap.add_argument("--uncompensated", action="store_true", help="also run with the ATS off")
    ap.add_argument(
        "--compensators",
        help="ats,amb: a hybrid row for each compensator (default: the config's)",
    )
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    ap.add_argument("--log", type=Path, help="a live run's MCAP log to judge instead")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(_joined(sys.argv[1:] if argv is None else argv))
    cfg = checked_config(args, min_steps=2)
    t0 = time.perf_counter()
    if args.log:
        return _judge_log(cfg, args)
    backends = [cfg.numerical.backend]
    if args.backend:
        backends = [args.backend]
    if args.backends:
        backends = _names(args.backends, "--backends", ("lstm", "physics"))
    laws = _names(args.laws, "--laws", tuple(LAWS))
    if args.temperatures is None:
        temps = [cfg.temperature.delta_t]
    elif args.temperatures.strip() == "all":
        temps = list(cfg.dataset.temperatures_degc)
    else:
        temps = _floats(args.temperatures, "--temperatures")
        bad = [t for t in temps if not -60 <= t <= 60]
        if bad:
            _fail(f"--temperatures {bad[0]:g} °C: outside −60 … 60 °C")
    rates = [cfg.simulation.output_rate_hz]
    if args.rate:
        rates = _floats(args.rate, "--rate")
        if any(r <= 0 or r > 100_000 for r in rates):
            _fail(f"--rate {args.rate!r}: rates must be in (0, 100000] Hz")
    snrs: list[Snr] = [None] if args.snr_db is None else _snrs(args.snr_db)
    data = cfg.model_dump(mode="json")
    groups = [(law, t, r, q) for r in rates for law in laws for t in temps for q in snrs]
    comps = None
    if args.compensators:
        comps = _names(args.compensators, "--compensators", ("ats", "amb"))
    extra = (args.steps, args.uncompensated, comps)
    rows = run_groups(run_group, (data, backends), groups, extra, args.workers)
    out: dict[str, Any] = {
        "config": str(args.config or "bundled defaults"),
        "conditions": rows,
        "workers": args.workers,
        "wall_s": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(table(rows))
        print(f"{len(rows)} conditions in {out['wall_s']:.0f} s")
    return 0


def _judge_log(cfg: RthsConfig, args: argparse.Namespace) -> int:
    ref_cfg = _with(cfg, numerical={"backend": "physics"})
    physics = PhysicsBackend(ref_cfg)
    n = sum(1 for _ in LogReader(args.log).steps())
    n = min(n if args.steps is None else args.steps, physics.n_steps)
    ref = run_chain(ref_cfg, n, reference=True, numerical=physics)
    law = cfg.rig.law
    on_off = law.kind == "skyhook" and law.skyhook.mode == "on_off"
    row = {
        "backend": cfg.numerical.backend,
        "law": law.label(),
        "temperature_degc": cfg.temperature.delta_t,
        "rate_hz": cfg.simulation.output_rate_hz,
        "dt_s": cfg.step_dt,
        "log": str(args.log),
        "hybrid": pct(accuracy(_from_log(args.log, n), ref, cfg.step_dt, switching=on_off)),
    }
    out = {"config": str(args.config or "bundled defaults"), "conditions": [row]}
    print(json.dumps(out, indent=2) if args.json else table([row]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
