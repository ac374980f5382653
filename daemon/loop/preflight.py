"""Checks of a run that need the machine, done before any process starts.

The configuration itself is validated when it is loaded (:mod:`daemon.config.root`: unknown
backend, unstable plant, deadline longer than the period). Here: the run fits the route, the
LSTM model folder exists and matches the step, the supervisor's listen port is free, nodes on
other hosts can reach the supervisor, the TLS files are valid and the routers answer
(:func:`daemon.transport.checks.check_transport`), and the log file can be created.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from daemon.errors import ConfigError, FieldError, InputError
from daemon.loop.steps import route_steps
from daemon.transport.checks import check_transport
from daemon.transport.session import _split, check_listen_free

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["check_record_path", "preflight"]


def preflight(cfg: RthsConfig, source: str = "configuration") -> None:
    """Raise a :class:`ConfigError` / :class:`InputError` for a run that cannot start."""
    errors: list[FieldError] = []
    n_route = route_steps(cfg)
    n_run = round(cfg.loop.duration_s / cfg.step_dt)
    if n_run > n_route:
        errors.append(
            FieldError(
                "loop.duration_s",
                cfg.loop.duration_s,
                f"longer than the route ({n_route * cfg.step_dt:.2f} s at "
                f"{cfg.simulation.speed_kmh:g} km/h)",
            )
        )
    if cfg.numerical.backend == "lstm":
        errors.extend(_check_model(cfg))
    remote = set(("numerical", "controller", "rig")) - set(cfg.loop.spawn)
    if remote and cfg.zenoh.connect is None and not cfg.zenoh.routers:
        fixed = [ep for ep in cfg.zenoh.listen if (p := _split(ep)) is not None and p[2] != 0]
        if not fixed:
            errors.append(
                FieldError(
                    "zenoh.listen",
                    cfg.zenoh.listen,
                    f"nodes {sorted(remote)} run elsewhere: give the supervisor a fixed port",
                )
            )
    if errors:
        raise ConfigError(source, errors)
    check_listen_free(cfg.zenoh.listen)
    check_transport(cfg.zenoh, cfg.zenoh.listen)  # TLS files, routers reachable


def _check_model(cfg: RthsConfig) -> list[FieldError]:
    from daemon.store.model import (
        bundled_models_text,
        load_model,
        resolve_model_path,
        trained_physics_fields,
    )

    try:
        path = resolve_model_path(cfg.numerical.model, cfg.step_dt)
    except InputError as exc:
        return [FieldError("numerical.model", str(cfg.numerical.model), str(exc))]
    if not Path(path).is_dir():
        return [FieldError("numerical.model", str(path), "no such model folder")]
    try:
        art = load_model(path)
    except InputError as exc:
        return [FieldError("numerical.model", str(path), str(exc))]
    if abs(art.dt - cfg.step_dt) > 1e-12:
        return [
            FieldError(
                "numerical.model",
                str(path),
                f"the model was trained at dt = {art.dt:g} s, the loop steps at dt = "
                f"{cfg.step_dt:g} s (simulation.output_rate_hz = "
                f"{cfg.simulation.output_rate_hz:g}); the bundled models: {bundled_models_text()}",
            )
        ]
    return [
        FieldError(
            key,
            f"{now!r} (the model: {old!r})",
            f"the model {path} was trained for another train or bridge; train one for this "
            "configuration (rths dataset build, rths train) or set numerical.backend = 'physics'",
        )
        for key, now, old in trained_physics_fields(art.meta, cfg.model_dump(mode="json"))
        if not cfg.numerical.outside_training
    ]


def check_record_path(path: Path) -> None:
    """The log file can be created: its folder exists (or can be made), the file does not."""
    if path.exists():
        raise InputError(f"--record {path}: the file exists; choose another name")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(f"--record {path}: {parent} is not a folder")
