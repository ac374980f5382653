"""Where the hybrid loop's coupling error comes from: each path alone, in the offline twin.

The hybrid (``run_chain``) differs from its monolithic reference (``run_chain(reference=True)``)
only inside the rig: the actuator (the benchmark plant) moves the damper to x_m and v_m instead
of the numerical stroke u_ss and its velocity v_body − v_bogie, and the law sets the current at
that stroke. The one-step hold of F_ss (numerical step k sees F_ss(k−1)) is in both: the
reference is the dataset's monolithic model, which steps the same way. Each variant below turns
one path off (the damper sees the numerical value instead of the measured one) or changes one
design choice, and is judged against the reference of the same condition:

- ``hybrid``: the loop as it runs;
- ``exact_stroke``: the damper sees x = u_ss (the displacement's tracking error off);
- ``exact_velocity``: the damper sees v = v_body − v_bogie (the velocity's tracking error off);
  in these, as in ``exact_both``, the rig still measures and reports the piston's x_m, v_m,
  on which the compensator adapts;
- ``exact_both``: both; the loop is then the reference (a check: every error 0);
- ``no_ats``: the ATS off (the plant's lag uncompensated);
- ``causal_law``: ``rig.law_timing = "causal"``, the law on measurements up to k−1;
- ``law_on_target``: the law sets the current from the numerical stroke velocity
  v_body − v_bogie instead of the measured piston velocity; the damper still moves at v_m;
- ``notch`` / ``lowpass``: the command u_c through a notch at the plant's 67.2 Hz mode (Q 0.7)
  or a 2nd-order Butterworth low-pass at 40 Hz before the actuator, so the compensation's
  lead does not excite the plant's modes (the ATS adapts on the filtered plant);
- ``predictor``: F_ss extrapolated linearly over the hold, 2·F(k−1) − F(k−2), in the hybrid and
  in its reference (what the hold itself costs: ``predictor_reference`` is that reference
  against the held one);
- ``force_correction``: the measured force corrected for the tracking error with the damper's
  nominal tangent, F_m + c0(I)·(v_t − v_m) + k0·(x_t − x_m) (``[damper]``'s c0a, c0b, k0 at the
  coil current in effect), as force correction does for a stiffness specimen (Nakashima &
  Masaoka 1999, with the initial stiffness); the Dahl term Fd(I)·z is left as measured, since
  correcting it would need the damper's own state, i.e. the model the test replaces.

Reported per variant: J3 (peak error, %) of a_body and u_ss, the RMS level error (%) of u_ss,
F_ss and a_body, and J2/J4/J6 (%). For the ``hybrid`` variant, where its error lies: the RMS
of the F_ss and a_body errors in frequency bands beside the reference's own (``BANDS_HZ``), and
the share of each error within ±10 ms of a reversal of the reference's stroke velocity
(:func:`~substructures.controller.metrics.reversal_share`), where the MR damper's force turns
over.

``--convergence`` instead judges the monolithic reference against itself at 2× and 4× its
rate (the coupling step halved and quartered, the physics sub-step kept), on the reference's
own instants: how far the reference's own response moves with its step, against which a
hybrid's error at that step can be read.

Example::

    python bench/coupling.py --temperatures -27,0 --backends physics --json
    python bench/coupling.py --convergence --temperatures all --json
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.accuracy import (  # noqa: E402
    LAWS,
    Condition,
    _floats,
    _joined,
    _names,
    _with,
    checked_config,
    pct,
    run_groups,
)
from daemon.config.root import RthsConfig, config_from_mapping  # noqa: E402
from daemon.loop.chain import ChainResult, accuracy, run_chain  # noqa: E402
from daemon.loop.steps import LstmBackend, PhysicsBackend  # noqa: E402
from daemon.rig.interface import RigCommand  # noqa: E402
from daemon.rig.virtual import VirtualRig  # noqa: E402
from substructures.controller.metrics import (  # noqa: E402
    peak_error,
    reversal_share,
    rms_by_band,
    rms_value_error,
)

VARIANTS = (
    "hybrid",
    "exact_stroke",
    "exact_velocity",
    "exact_both",
    "no_ats",
    "causal_law",
    "predictor",
    "law_on_target",
    "notch",
    "lowpass",
    "force_correction",
)
BANDS_HZ = (0.0, 2.0, 5.0, 10.0, 20.0, 50.0)
"""Lower edges of the bands the hybrid's errors are split into (Hz); the last ends at Nyquist."""
REVERSAL_WINDOW_S = 0.01
"""Half-width of the window about a stroke-velocity reversal (s)."""
WHERE_RESPONSES = (("f_ss", "n"), ("a_body", "m_s2"))
"""The hybrid's errors located by band and about the reversals, with their unit's key suffix."""


class _CommandedRig(VirtualRig):
    """The virtual rig keeping the step's command (its target x_t, v_t) for a variant."""

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self._cmd = RigCommand()

    def _current(self, cmd: RigCommand, u: float) -> float:
        self._cmd = cmd
        return super()._current(cmd, u)


class _PathRig(_CommandedRig):
    """The virtual rig with the damper seeing the numerical stroke and/or its velocity.

    Only the damper: the rig still reports the piston's measured x_m and v_m, so the
    compensator adapts on the actuator it drives (were it shown the exact stroke, it would
    find a plant with no lag and drop its lead)."""

    def __init__(self, cfg: RthsConfig, *, stroke: bool, velocity: bool) -> None:
        super().__init__(cfg)
        self._real = (0.0, 0.0)
        move = self.sim.move

        def exact_move(u_c: float, v_c: float = 0.0) -> tuple[float, float]:
            x, v = self._real = move(u_c, v_c)
            return (self._cmd.x_t if stroke else x), (self._cmd.v_t if velocity else v)

        self.sim.move = exact_move  # type: ignore[method-assign]

    def _measure(self, x_m: float, v_m: float, force: float, flags: int) -> None:
        super()._measure(*self._real, force, flags)  # the piston's, not the damper's


class _CorrectedRig(_CommandedRig):
    """The virtual rig reporting the force corrected by the damper's nominal tangent."""

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self._damper = cfg.damper

    def _measure(self, x_m: float, v_m: float, force: float, flags: int) -> None:
        super()._measure(x_m, v_m, force, flags)
        p, cmd = self._damper, self._cmd
        c0 = p.c0a + p.c0b * self.sim.current  # N·s/m at the current in effect
        x, v, f_m, i, fl = self._values  # the load cell's reading, corrected after it
        f_m += c0 * (cmd.v_t - v_m) + p.k0 * (cmd.x_t - x_m)
        self._values = (x, v, f_m, i, fl)


class _TargetLawRig(VirtualRig):
    """The virtual rig whose law inverts the damper at the numerical stroke velocity."""

    _STATE = ("z", "current", "current_command", "x", "xdot", "force_value")

    def _current(self, cmd: RigCommand, u: float) -> float:
        sim = self.sim
        assert sim.bank is not None and sim.bank._single is not None
        d = sim.bank._single
        x_m, v_m = sim.move(u, cmd.v_t)
        saved = [getattr(d, a) for a in self._STATE]
        sim.force_law(x_m, cmd.v_t, cmd.v_body, cmd.v_bogie)  # the law's current only
        i_cmd = sim.current_command
        for a, v in zip(self._STATE, saved, strict=True):
            setattr(d, a, v)
        f = d._step_scalar(x_m, v_m, i_cmd)
        sim.current_command, sim.current = i_cmd, d.current
        self._measure(x_m, v_m, f, 0)
        self._stepped = True
        return i_cmd


class _Biquad:
    """A second-order digital filter (RBJ cookbook), unit gain at DC."""

    def __init__(self, kind: str, f0: float, fs: float, q: float) -> None:
        w0 = 2.0 * math.pi * f0 / fs
        c, al = math.cos(w0), math.sin(w0) / (2.0 * q)
        b = [1.0, -2.0 * c, 1.0] if kind == "notch" else [(1 - c) / 2, 1 - c, (1 - c) / 2]
        a = [1.0 + al, -2.0 * c, 1.0 - al]
        self.b = [x / a[0] for x in b]
        self.a = [x / a[0] for x in a]
        self.x1 = self.x2 = self.y1 = self.y2 = 0.0

    def __call__(self, x: float) -> float:
        b, a = self.b, self.a
        y = b[0] * x + b[1] * self.x1 + b[2] * self.x2 - a[1] * self.y1 - a[2] * self.y2
        self.x2, self.x1, self.y2, self.y1 = self.x1, x, self.y1, y
        return y


class _FilteredRig(VirtualRig):
    """The virtual rig whose actuator gets the command through a filter."""

    def __init__(self, cfg: RthsConfig, kind: str, f0: float, q: float) -> None:
        super().__init__(cfg)
        self._filter = _Biquad(kind, f0, 1.0 / cfg.step_dt, q)

    def _current(self, cmd: RigCommand, u: float) -> float:
        return super()._current(cmd, self._filter(u))


class _Predicted:
    """A numerical backend handed 2·F(k−1) − F(k−2) instead of the held F(k−1)."""

    def __init__(self, backend: PhysicsBackend | LstmBackend) -> None:
        self.backend = backend
        self.dt, self.n_steps = backend.dt, backend.n_steps
        self._last = 0.0

    def reset(self) -> None:
        self.backend.reset()
        self._last = 0.0

    def step(self, k: int, f_ss: float) -> tuple[float, float, float, float]:
        f = 2.0 * f_ss - self._last if k > 1 else f_ss
        self._last = f_ss
        return self.backend.step(k, f)

    def irregularity(self, k: int) -> float:
        return self.backend.irregularity(k)


def _score(hyb: ChainResult, ref: ChainResult, dt: float) -> dict[str, Any]:
    p = pct(accuracy(hyb, ref, dt))
    return {
        "j3_a_body_pct": p["peak_error_j3_pct"]["a_body"],
        "j3_u_ss_pct": p["peak_error_j3_pct"]["u_ss"],
        "rms_u_ss_pct": p["rms_value_error_pct"]["u_ss"],
        "rms_f_ss_pct": p["rms_value_error_pct"]["f_ss"],
        "rms_a_body_pct": p["rms_value_error_pct"]["a_body"],
        "J2_pct": p["J"]["J2"],
        "J4_pct": p["J"]["J4"],
        "J6_pct": p["J"]["J6"],
    }


def where(hyb: ChainResult, ref: ChainResult, dt: float) -> dict[str, Any]:
    """Where the hybrid's F_ss and a_body errors lie: by band and about the reversals."""
    n = hyb.a_body.size
    edges = [*BANDS_HZ, 0.5 / dt]
    v_ref = ref.v_body[:n] - ref.v_bogie[:n]  # the reference's stroke velocity (m/s)
    out: dict[str, Any] = {"bands_hz": edges}
    for name, unit in WHERE_RESPONSES:
        y, e = getattr(ref, name)[:n], getattr(hyb, name) - getattr(ref, name)[:n]
        r = reversal_share(e, v_ref, dt, REVERSAL_WINDOW_S)
        out[name] = {
            f"reference_rms_{unit}": rms_by_band(y, dt, edges).tolist(),
            f"error_rms_{unit}": rms_by_band(e, dt, edges).tolist(),
            "at_reversals": r._asdict(),
        }
    return out


RESPONSES = ("a_body", "u_ss", "v_body")
"""The responses the convergence of the reference is judged on."""


def _against(coarse: ChainResult, fine: ChainResult, stride: int) -> dict[str, float]:
    """``coarse`` against ``fine`` sampled on the coarse instants (t_k = k·dt): J3 (%) of
    each response and the RMS level error (%) of u_ss and F_ss."""
    n = min(coarse.a_body.size, (fine.a_body.size + stride - 1) // stride)
    out: dict[str, float] = {}
    for name in RESPONSES:
        y, yh = getattr(fine, name)[::stride][:n], getattr(coarse, name)[:n]
        out[f"j3_{name}_pct"] = 100.0 * peak_error(y, yh)
    for name in ("u_ss", "f_ss"):
        y, yh = getattr(fine, name)[::stride][:n], getattr(coarse, name)[:n]
        out[f"rms_{name}_pct"] = 100.0 * rms_value_error(y, yh)
    return out


def convergence_group(
    cfg_data: dict[str, Any], law: str, delta_t: float, rate_hz: float, steps: int | None
) -> list[dict[str, Any]]:
    """The monolithic reference at ``rate_hz`` against itself at 2× and 4× the rate, and the
    2× against the 4× (whether the difference shrinks with the step)."""
    refs = []
    for m in (1, 2, 4):
        n = None if steps is None else steps * m
        cond = Condition.of(cfg_data, "coupling", law, delta_t, rate_hz * m, n)
        refs.append(cond.reference())
    row: dict[str, Any] = {
        "backend": "reference",
        "law": cond.ref_cfg.rig.law.label(),
        "temperature_degc": delta_t,
        "rate_hz": rate_hz,
        "against_2x": _against(refs[0], refs[1], 2),
        "against_4x": _against(refs[0], refs[2], 4),
        "2x_against_4x": _against(refs[1], refs[2], 2),
    }
    return [row]


def run_group(
    cfg_data: dict[str, Any],
    backends: list[str],
    law: str,
    delta_t: float,
    rate_hz: float,
    steps: int | None,
    variants: list[str],
    compensator: str | None = None,
) -> list[dict[str, Any]]:
    """Every variant at one (law, temperature, rate) for each backend (``compensator``: ats or
    amb instead of the config's)."""
    cond = Condition.of(cfg_data, "coupling", law, delta_t, rate_hz, steps)
    dt = cond.ref_cfg.step_dt
    ref = cond.reference()
    ref_pred = None
    if "predictor" in variants:
        ref_pred = cond.reference(_Predicted(cond.physics))
    rows = []
    for name in backends:
        cfg, num, m, row = cond.backend(name)
        if compensator is not None:
            cfg = _with(cfg, controller={"compensator": compensator})
        row["compensator"] = cfg.controller.compensator
        row["variants"] = {}
        t0 = time.perf_counter()
        for v in variants:
            if v == "predictor":
                assert ref_pred is not None
                hyb = run_chain(cfg, m, numerical=_Predicted(num))  # type: ignore[arg-type]
                row["variants"][v] = _score(hyb, ref_pred, dt)
                row["variants"]["predictor_reference"] = _score(ref_pred, ref, dt)
                continue
            rig = None
            run_cfg = cfg
            if v in ("exact_stroke", "exact_velocity", "exact_both"):
                rig = _PathRig(
                    cfg,
                    stroke=v in ("exact_stroke", "exact_both"),
                    velocity=v in ("exact_velocity", "exact_both"),
                )
            elif v == "notch":
                rig = _FilteredRig(cfg, "notch", 67.2, 0.7)
            elif v == "lowpass":
                rig = _FilteredRig(cfg, "lowpass", 40.0, 1.0 / math.sqrt(2.0))
            elif v == "law_on_target":
                rig = _TargetLawRig(cfg)
            elif v == "force_correction":
                rig = _CorrectedRig(cfg)
            elif v == "no_ats":
                run_cfg = _with(
                    cfg, controller={"compensator": "ats"}, **{"controller.ats": {"enabled": False}}
                )
            elif v == "causal_law":
                d = cfg.model_dump(mode="json")
                d["rig"]["law_timing"] = "causal"
                run_cfg = config_from_mapping(d, "coupling")
            hyb = run_chain(run_cfg, m, numerical=num, rig=rig)
            row["variants"][v] = _score(hyb, ref, dt)
            if v == "hybrid":
                row["where"] = where(hyb, ref, dt)
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def _result(args: argparse.Namespace, t0: float, key: str, rows: list[Any]) -> dict[str, Any]:
    """The ``--json`` document: the config, the rows under ``key``, the wall time (s)."""
    return {
        "config": str(args.config or "bundled defaults"),
        key: rows,
        "wall_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-c", "--config", type=Path, help="TOML config (default: bundled)")
    ap.add_argument("--backends", default="physics", help="lstm,physics (default physics)")
    ap.add_argument("--laws", default="clipped", help="clipped,onoff (default clipped)")
    ap.add_argument("--temperatures", default="-27", help="ΔT (°C) list or 'all' (default -27)")
    ap.add_argument("--rate", help="loop rates (Hz), e.g. 500,1000 (default: the config's)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="which variants (default all)")
    ap.add_argument(
        "--compensator", choices=("ats", "amb"), help="delay compensator (default: the config's)"
    )
    ap.add_argument("--steps", type=int, help="steps (default: the whole route)")
    ap.add_argument(
        "--convergence",
        action="store_true",
        help="the monolithic reference against itself at 2× and 4× the rate (no hybrid)",
    )
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(_joined(sys.argv[1:] if argv is None else argv))
    cfg = checked_config(args)
    t0 = time.perf_counter()
    backends = _names(args.backends, "--backends", ("lstm", "physics"))
    laws = _names(args.laws, "--laws", tuple(LAWS))
    variants = _names(args.variants, "--variants", VARIANTS)
    if args.temperatures.strip() == "all":
        temps = list(cfg.dataset.temperatures_degc)
    else:
        temps = _floats(args.temperatures, "--temperatures")
    rates = _floats(args.rate, "--rate") if args.rate else [cfg.simulation.output_rate_hz]
    data = cfg.model_dump(mode="json")
    groups = [(law, t, r) for r in rates for law in laws for t in temps]
    if args.convergence:
        conv = run_groups(convergence_group, (data,), groups, (args.steps,), args.workers)
        if args.json:
            print(json.dumps(_result(args, t0, "convergence", conv), indent=2))
            return 0
        print(
            f"{'ΔT °C':>6s} {'Hz':>5s} {'against':13s} "
            + " ".join(f"{'J3 ' + k + ' %':>12s}" for k in RESPONSES)
            + f" {'rms u %':>8s} {'rms F %':>8s}"
        )
        for r in conv:
            for key in ("against_2x", "against_4x", "2x_against_4x"):
                d = r[key]
                print(
                    f"{r['temperature_degc']:6.1f} {r['rate_hz']:5.0f} {key:13s} "
                    + " ".join(f"{d[f'j3_{k}_pct']:12.2f}" for k in RESPONSES)
                    + f" {d['rms_u_ss_pct']:+8.2f} {d['rms_f_ss_pct']:+8.2f}"
                )
        return 0
    rows = run_groups(
        run_group, (data, backends), groups, (args.steps, variants, args.compensator), args.workers
    )
    if args.json:
        print(json.dumps(_result(args, t0, "conditions", rows), indent=2))
        return 0
    print(
        f"{'backend':8s} {'ΔT °C':>6s} {'Hz':>5s} {'variant':20s} {'J3 a %':>7s} {'J3 u %':>7s} "
        f"{'rms u %':>8s} {'rms F %':>8s} {'rms a %':>8s} {'J2 %':>6s} {'J4 %':>6s} {'J6 %':>6s}"
    )
    for r in rows:
        for v, s in r["variants"].items():
            print(
                f"{r['backend']:8s} {r['temperature_degc']:6.1f} {r['rate_hz']:5.0f} {v:20s} "
                f"{s['j3_a_body_pct']:7.2f} {s['j3_u_ss_pct']:7.2f} {s['rms_u_ss_pct']:+8.2f} "
                f"{s['rms_f_ss_pct']:+8.2f} {s['rms_a_body_pct']:+8.2f} {s['J2_pct']:6.2f} "
                f"{s['J4_pct']:6.2f} {s['J6_pct']:6.2f}"
            )
    rows = [r for r in rows if "where" in r]
    if not rows:
        return 0
    print(
        "\nwhere the hybrid's error lies: its rms in each band / the reference's own there, and "
        f"its share within ±{REVERSAL_WINDOW_S * 1e3:.0f} ms of a stroke-velocity reversal"
    )
    edges = rows[0]["where"]["bands_hz"]
    bands = [f"{lo:g}-{hi:g} Hz" for lo, hi in itertools.pairwise(edges)]
    print(
        f"{'backend':8s} {'ΔT °C':>6s} {'comp':4s} {'':6s} "
        + " ".join(f"{b:>15s}" for b in bands)
        + f" {'time %':>7s} {'energy %':>8s} {'top50 %':>7s}"
    )
    for r in rows:
        w = r["where"]
        for name, unit in WHERE_RESPONSES:
            d = w[name]
            cells = " ".join(
                f"{e:7.3g}/{y:<7.3g}"
                for e, y in zip(d[f"error_rms_{unit}"], d[f"reference_rms_{unit}"], strict=True)
            )
            a = d["at_reversals"]
            print(
                f"{r['backend']:8s} {r['temperature_degc']:6.1f} {r['compensator']:4s} {name:6s} "
                f"{cells} {a['time'] * 100:7.1f} {a['energy'] * 100:8.1f} {a['largest'] * 100:7.0f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
