"""``rths config``: check and show a configuration."""

from __future__ import annotations

import json

import typer

from daemon.commands.console import console
from daemon.commands.options import ConfigOption, JsonOption
from daemon.config.root import load_config

__all__ = ["register"]

config_app = typer.Typer(help="Check or print a configuration.", no_args_is_help=True)


@config_app.command("check")
def check(config: ConfigOption = None) -> None:
    """Validate a configuration file; exit 2 listing every bad field."""
    load_config(config)
    console.print(f"[green]ok[/] {config or 'bundled defaults'}")


@config_app.command("show")
def show(config: ConfigOption = None, as_json: JsonOption = False) -> None:
    """Print the effective configuration (defaults merged with the file), in SI units."""
    cfg = load_config(config)
    text = json.dumps(cfg.model_dump(mode="json"), indent=2)
    if as_json:
        typer.echo(text)
    else:
        console.print_json(text)


def register(app: typer.Typer) -> None:
    app.add_typer(config_app, name="config")
