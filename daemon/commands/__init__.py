"""Command modules of the ``rths`` CLI; each exposes ``register(app)``."""

from __future__ import annotations

import typer

__all__ = ["register_all"]


def register_all(app: typer.Typer) -> None:
    """Add every command group to the root app, in the order ``--help`` lists them."""
    from daemon.commands import (
        certs_cmd,
        config_cmd,
        dataset_cmd,
        doctor_cmd,
        export_cmd,
        live_cmd,
        logs_cmd,
        lstm_cmd,
        model_cmd,
        model_info,
        replay_cmd,
        rig_cmd,
        router_cmd,
        run_cmd,
    )

    for module in (
        run_cmd,
        rig_cmd,
        config_cmd,
        model_cmd,
        model_info,
        dataset_cmd,
        lstm_cmd,
        logs_cmd,
        export_cmd,
        replay_cmd,
        live_cmd,
        router_cmd,
        certs_cmd,
        doctor_cmd,
    ):
        module.register(app)
