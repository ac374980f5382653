"""Reading the JSON description file of an rths folder (dataset manifest, model.json)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from daemon.errors import InputError

__all__ = ["read_json_object"]


def read_json_object(path: Path, source: str, missing: str) -> dict[str, Any]:
    """The JSON object in ``path``, or an :class:`InputError` naming ``source``.

    ``missing`` is the message when the file does not exist (it says what kind of folder
    was expected); a file that is not JSON, or JSON that is not an object, is named as such.
    """
    if not path.is_file():
        raise InputError(f"{source}: {missing}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{source}: {path.name} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{source}: {path.name} is not a JSON object")
    return data
