"""Checks of a run that need the machine, done before any process starts.

The configuration itself is validated when it is loaded (:mod:`daemon.config.root`: unknown
backend, unstable plant, deadline longer than the period). Here: the run fits the route, the
LSTM model folder exists and matches the step, the supervisor's listen port is free, nodes on
other hosts can reach the supervisor, the TLS files are valid and the routers answer
(:func:`daemon.transport.checks.check_transport`), a ``udp`` rig run here answers its probe
(:func:`daemon.rig.registry.check_link`, exit 3), and the log file can be created.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from daemon.errors import ConfigError, FieldError, InputError
from daemon.loop.steps import route_steps
from daemon.transport.checks import check_transport
from daemon.transport.session import _split, check_listen_free
from messages.keys import LOOP_NODES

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
    remote = set(LOOP_NODES) - set(cfg.loop.spawn)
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
    _check_rig(cfg)


def _check_rig(cfg: RthsConfig) -> None:
    """A ``udp`` rig whose node runs here answers a probe (which moves nothing) before any
    process starts. A GenericTCP server is not probed here: its session is the one client
    connection the rig node opens (which fails at once, naming the cause, when refused)."""
    if cfg.rig.backend == "udp" and "rig" in cfg.loop.spawn:
        from daemon.rig.registry import check_link

        check_link(cfg)


def _check_model(cfg: RthsConfig) -> list[FieldError]:
    from daemon.store.model import default_model_path, load_model, trained_physics_fields

    path = cfg.numerical.model or default_model_path()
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
                f"trained at dt = {art.dt} s, the loop steps at {cfg.step_dt} s",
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
