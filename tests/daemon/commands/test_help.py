"""Every command's ``--help``: one summary line, no reST markup, no broken sentences."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
import typer

from daemon.cli import app, main

Command = typer.main.TyperCommand.__mro__[1]  # click's Command, vendored or not

REST = re.compile(r"``|:(?:mod|class|func|meth|attr|data|exc|ref|obj|py):`|`_\b|\.\. ")
"""reST roles, inline literals, references and directives."""
TAG = re.compile(r"(?<!\\)\[[a-z#/@][^\[\]]*\]")
"""What rich would take for a markup tag and drop, e.g. an unescaped ``[bridge]``."""
SUMMARY_MAX = 80
"""Characters of a summary that fit one line of ``rths --help`` on a 100-column terminal."""


def _walk(cmd: Command, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Command]]:
    yield path, cmd
    if isinstance(cmd, typer.core.TyperGroup):
        for name, sub in cmd.commands.items():
            yield from _walk(sub, (*path, name))


COMMANDS = list(_walk(typer.main.get_command(app)))


def test_every_command_is_walked() -> None:
    names = {" ".join(p) for p, _ in COMMANDS}
    assert {"", "run", "config check", "config show", "diff", "dataset info"} <= names
    assert len(names) >= 25


@pytest.mark.parametrize(
    ("path", "cmd"), COMMANDS, ids=[" ".join(p) or "rths" for p, _ in COMMANDS]
)
def test_help_text(path: tuple[str, ...], cmd: Command) -> None:
    text = cmd.help or ""
    assert text, f"rths {' '.join(path)} has no help"
    summary, *_ = text.split("\n\n")
    assert "\n" not in summary, f"summary over one line: {summary!r}"
    assert len(summary) <= SUMMARY_MAX, f"summary of {len(summary)} characters: {summary!r}"
    for para in text.split("\n\n"):
        assert "\n" not in para, f"a line break inside a paragraph: {para!r}"
    assert not REST.search(text), f"reST markup in the help: {REST.search(text)!r}"
    assert not TAG.search(text), f"rich would drop {TAG.search(text)!r}: escape it"
    for p in cmd.params:
        h = getattr(p, "help", None) or ""
        assert not REST.search(h), f"reST markup in the help of {p.name}: {h!r}"
        assert "\n" not in h, f"a line break in the help of {p.name}: {h!r}"
        assert not TAG.search(h), f"rich would drop {TAG.search(h)!r} in {p.name}: escape it"


@pytest.mark.parametrize(
    "path", [p for p, _ in COMMANDS], ids=[" ".join(p) or "rths" for p, _ in COMMANDS]
)
def test_help_renders(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*path, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Usage: " in out
    assert "``" not in out and ":class:" not in out
