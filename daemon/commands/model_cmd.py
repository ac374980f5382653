"""``rths model``: inspect and check the physics reference model.

:data:`model_app` is the ``model`` sub-app; other modules add their commands to it (``rths model
info`` lives in :mod:`daemon.commands.model_info`). This module holds ``rths model
moving-force``: a constant force crossing a simply supported beam given on the command line,
solved by the coupled model's modal integrator and by Frýba's closed form, so anyone can check
the bridge solver against their own reference.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import numpy as np
import typer
from pydantic import ValidationError
from rich.table import Table

from daemon.commands.console import console
from daemon.commands.options import JsonOption
from daemon.errors import InputError
from substructures.params import SimplySupportedBeamParams

__all__ = ["model_app", "moving_force_report", "register"]

model_app = typer.Typer(
    help="Inspect and check the physics reference model (vehicle, bridge, solver).",
    no_args_is_help=True,
)

_OPTION_OF_FIELD = {
    "span": "--span",
    "bending_stiffness": "--ei",
    "mass_per_length": "--mass",
    "damping_ratio": "--damping",
}
_DEFAULT_BEAM = SimplySupportedBeamParams()


def _beam(span: float, ei: float, mass: float, damping: float) -> SimplySupportedBeamParams:
    """The beam from the options, or an InputError naming each bad option, value and reason."""
    try:
        return SimplySupportedBeamParams(
            span=span, bending_stiffness=ei, mass_per_length=mass, damping_ratio=damping
        )
    except ValidationError as exc:
        lines = []
        for err in exc.errors(include_url=False):
            field = str(err["loc"][0]) if err["loc"] else "?"
            lines.append(f"{_OPTION_OF_FIELD.get(field, field)} = {err['input']!r}: {err['msg']}")
        raise InputError("invalid beam: " + "; ".join(lines)) from None


def moving_force_report(
    beam: SimplySupportedBeamParams,
    force: float,
    speed: float,
    n_modes: int,
    dt: float,
    substeps: int,
    free_time: float,
) -> dict[str, Any]:
    """Both solutions of the moving-force case and their comparison, JSON-ready.

    Parameters
    ----------
    beam
        The simply supported beam (SI).
    force
        P (N), downwards.
    speed
        v (m/s).
    n_modes, dt, substeps, free_time
        Modes (-), output step (s), sub-steps per output step (-), time recorded after the
        force leaves the span (s).

    Returns
    -------
    dict
        ``parameters``, ``time_s``, ``numerical`` / ``fryba`` midspan deflections (m, upwards
        positive) and a ``summary`` (peaks, static deflection, amplification, largest
        difference as % of the Frýba peak).
    """
    from substructures.moving_load import (
        fryba_moving_force,
        moving_force_time,
        numerical_moving_force,
    )

    if not np.isfinite(force) or force == 0:
        raise InputError(f"--force must be a non-zero force (N), got {force}")
    if not np.isfinite(speed) or speed <= 0:
        raise InputError(f"--speed-kmh must be positive (km/h), got {speed * 3.6:g}")
    if n_modes < 1:
        raise InputError(f"--modes must be at least 1, got {n_modes}")
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"--dt must be positive (s), got {dt}")
    if substeps < 1:
        raise InputError(f"--substeps must be at least 1, got {substeps}")
    if not np.isfinite(free_time) or free_time < 0:
        raise InputError(f"--free-time must not be negative (s), got {free_time}")
    t = moving_force_time(beam, speed, dt, free_time)
    if t.shape[0] > 2_000_000:
        raise InputError(f"{t.shape[0]} output steps: raise --dt or --speed-kmh")
    try:
        num = numerical_moving_force(beam, force, speed, t, n_modes, substeps=substeps)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    ref = fryba_moving_force(beam, force, speed, t, n_modes)
    scale = max(abs(ref.peak), float(np.max(np.abs(ref.deflection))))
    diff = float(np.max(np.abs(num.deflection - ref.deflection)))
    return {
        "parameters": {
            "span_m": beam.span,
            "bending_stiffness_nm2": beam.bending_stiffness,
            "mass_per_length_kg_m": beam.mass_per_length,
            "damping_ratio": beam.damping_ratio,
            "force_n": force,
            "speed_m_s": speed,
            "speed_kmh": speed * 3.6,
            "modes": n_modes,
            "dt_s": dt,
            "substeps": substeps,
            "free_time_s": free_time,
        },
        "sign": "deflection upwards positive (a downward force gives negative values)",
        "time_s": t.tolist(),
        "numerical": {"midspan_deflection_m": num.deflection.tolist()},
        "fryba": {"midspan_deflection_m": ref.deflection.tolist()},
        "summary": {
            "peak_numerical_m": num.peak,
            "peak_fryba_m": ref.peak,
            "static_midspan_m": ref.static_midspan,
            "dynamic_amplification": ref.peak / ref.static_midspan,
            "exit_time_s": beam.span / speed,
            "max_difference_percent_of_peak": 100.0 * diff / scale,
        },
    }


@model_app.command("moving-force")
def moving_force(
    span: Annotated[float, typer.Option("--span", help="Span length L (m).")] = _DEFAULT_BEAM.span,
    ei: Annotated[
        float, typer.Option("--ei", help="Bending stiffness EI (N·m²).")
    ] = _DEFAULT_BEAM.bending_stiffness,
    mass: Annotated[
        float, typer.Option("--mass", help="Mass per unit length m (kg/m).")
    ] = _DEFAULT_BEAM.mass_per_length,
    speed_kmh: Annotated[
        float, typer.Option("--speed-kmh", help="Speed of the force (km/h).")
    ] = 250.0,
    force: Annotated[
        float, typer.Option("--force", help="Constant force P (N), positive downwards.")
    ] = 1.0e5,
    modes: Annotated[int, typer.Option("--modes", help="Sine modes summed (-).")] = 10,
    damping: Annotated[
        float, typer.Option("--damping", help="Modal damping ratio ξ of every mode (-).")
    ] = _DEFAULT_BEAM.damping_ratio,
    dt: Annotated[float, typer.Option("--dt", help="Output step (s).")] = 0.002,
    substeps: Annotated[
        int, typer.Option("--substeps", help="Integration sub-steps per output step (-).")
    ] = 10,
    free_time: Annotated[
        float, typer.Option("--free-time", help="Time recorded after the force leaves (s).")
    ] = 0.5,
    as_json: JsonOption = False,
) -> None:
    """A constant force crossing a simply supported beam: midspan deflection history.

    Solved with the coupled train–bridge model's modal integrator and with Frýba's closed
    form. Deflections are in m, upwards positive; --json prints both histories.
    """
    beam = _beam(span, ei, mass, damping)
    rep = moving_force_report(beam, force, speed_kmh / 3.6, modes, dt, substeps, free_time)
    if as_json:
        typer.echo(json.dumps(rep))
        return
    t = np.asarray(rep["time_s"])
    num = np.asarray(rep["numerical"]["midspan_deflection_m"])
    ref = np.asarray(rep["fryba"]["midspan_deflection_m"])
    hist = Table(title="midspan deflection (mm, upwards positive)")
    for col in ("t (s)", "numerical", "Frýba", "difference"):
        hist.add_column(col, justify="right")
    for i in np.unique(np.linspace(0, t.shape[0] - 1, 11).round().astype(int)):
        hist.add_row(
            f"{t[i]:.4f}",
            f"{num[i] * 1e3:.4f}",
            f"{ref[i] * 1e3:.4f}",
            f"{(num[i] - ref[i]) * 1e3:+.2e}",
        )
    console.print(hist)
    s = rep["summary"]
    summ = Table(title=f"moving force {force:g} N at {speed_kmh:g} km/h, L = {span:g} m")
    summ.add_column("quantity")
    summ.add_column("value", justify="right")
    summ.add_row("peak deflection, numerical (mm)", f"{s['peak_numerical_m'] * 1e3:.4f}")
    summ.add_row("peak deflection, Frýba (mm)", f"{s['peak_fryba_m'] * 1e3:.4f}")
    summ.add_row("static PL³/48EI (mm)", f"{s['static_midspan_m'] * 1e3:.4f}")
    summ.add_row("dynamic amplification (-)", f"{s['dynamic_amplification']:.4f}")
    summ.add_row("largest difference (% of peak)", f"{s['max_difference_percent_of_peak']:.3g}")
    console.print(summ)


def register(app: typer.Typer) -> None:
    """Add the ``model`` sub-app to the root app."""
    app.add_typer(model_app, name="model")
