"""read_json_object: the folder-description reader shared by datasets and models."""

from pathlib import Path

import pytest

from daemon.errors import InputError
from daemon.store.manifest import read_json_object


def test_reads_an_object(tmp_path: Path) -> None:
    f = tmp_path / "m.json"
    f.write_text('{"format": "x", "n": 3}')
    assert read_json_object(f, "thing", "missing") == {"format": "x", "n": 3}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (None, "thing: not a thing folder"),
        ("{", "m.json is not valid JSON"),
        ("[1]", "not a JSON object"),
    ],
)
def test_each_problem_is_named(tmp_path: Path, text: str | None, message: str) -> None:
    f = tmp_path / "m.json"
    if text is not None:
        f.write_text(text)
    with pytest.raises(InputError, match=message):
        read_json_object(f, "thing", "not a thing folder")
