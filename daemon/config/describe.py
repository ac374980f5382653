"""Every setting of a configuration with its unit, as ``rths config show`` lists them.

The unit of a field is written in its description, in parentheses: ``"train speed (km/h)"``,
``"length of a run (s of simulated time)"``, ``"loss weight of ... (normalised units, -)"``.
:func:`unit_of` reads it back; :func:`settings` walks a model into one row per field.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

__all__ = ["Setting", "settings", "unit_of"]

_ATOMS = frozenset(
    {"m", "mm", "km", "s", "ms", "µs", "h", "d", "Hz", "kg", "g", "N", "kN", "Pa", "A", "V"}
    | {"W", "B", "deg", "rad", "°C", "dB", "bits", "steps"}
)
"""The unit names of rths's descriptions; a unit is these joined by · / ^ powers and digits."""
_LEADING = re.compile(r"^(\S+) (?:of|per|each) ")
"""A unit followed by words: ``s of simulated time``, ``s of steps``."""


def _is_unit(text: str) -> bool:
    """``-``, ``%``, ``kg·m²``, ``N·s/(m·A)``, ``1/°C``, ``m/N^(2/3)``, ``N rms``."""
    text = text.strip()
    if text in ("-", "%"):
        return True
    text = text.removesuffix(" rms")
    if not text or " " in text:
        return False
    atoms = [a for a in re.split(r"[·/^()²³⁴\-.0-9]+", text) if a]
    return bool(atoms) and all(a in _ATOMS for a in atoms)


@dataclass(frozen=True)
class Setting:
    """One field of a configuration."""

    key: str
    """Dotted location, e.g. ``loop.duration_s``."""
    value: Any
    """Its value (JSON types)."""
    unit: str
    """Its unit from the description (``-`` for a dimensionless number), or ``""``."""
    description: str


def _groups(text: str) -> Iterator[str]:
    """The top-level parenthesised groups of ``text``, nested parentheses kept inside."""
    depth, start = 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            if depth == 0:
                start = i + 1
            depth += 1
        elif ch == ")" and depth:
            depth -= 1
            if depth == 0:
                yield text[start:i]


def _unwrap(text: str) -> str:
    """``(s)`` → ``s``; anything else as it is."""
    return text[1:-1] if text.startswith("(") and text.endswith(")") else text


def unit_of(description: str | None) -> str:
    """The unit a field's description names in parentheses, or ``""`` when it names none.

    The first parenthesised group that is a unit, or starts with one (``(steps, 2 ms each)``,
    ``(s of simulated time)``), or ends with one (``(normalised units, -)``); a group of units
    gives them all (``((-), (s), (s²))`` → ``-, s, s²``).
    """
    for group in _groups(description or ""):
        parts = [_unwrap(p.strip()) for p in re.split(r"[,;]", group)]
        units = [p for p in parts if _is_unit(p)]
        if units and len(units) == len(parts):
            return ", ".join(units)
        if _is_unit(parts[0]):
            return parts[0]
        m = _LEADING.match(parts[0])
        if m and _is_unit(m.group(1)):
            return m.group(1)
        if units:
            return units[-1]
    return ""


def _is_number(v: Any) -> bool:
    if isinstance(v, bool):
        return False
    if isinstance(v, (int, float)):
        return True
    return isinstance(v, (list, tuple)) and bool(v) and all(_is_number(x) for x in v)


def settings(model: BaseModel, prefix: str = "") -> Iterator[Setting]:
    """One :class:`Setting` per leaf field of ``model`` (sub-models walked), in field order.

    Only numbers (and unset values) get a unit; one whose description names none has ``""``.
    """
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        key = f"{prefix}{name}"
        if isinstance(value, BaseModel):
            yield from settings(value, key + ".")
            continue
        if isinstance(value, (list, tuple)) and value and isinstance(value[0], BaseModel):
            for i, item in enumerate(value):
                yield from settings(item, f"{key}.{i}.")
            continue
        desc = info.description or ""
        dumped = model.model_dump(mode="json", include={name})[name]
        numeric = value is None or _is_number(value)
        yield Setting(key, dumped, unit_of(desc) if numeric else "", desc)
