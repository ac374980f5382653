"""deploy/foxglove-layout.json: a layout in the format Foxglove's "Import from file" reads
(``configById`` + a mosaic ``layout`` tree of panel ids), whose every message path names a
plottable field of an rths record schema — the schemas the MCAP log and ``rths live`` carry —
and that holds the plots a test is watched by."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from messages.records import RECORD_CLASSES, StepRecord
from messages.schema import json_schema

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / "deploy" / "foxglove-layout.json"
PATH = re.compile(r"(/rths/[a-z]+)\.([a-z0-9_]+)")
PANEL_TYPES = ("Plot", "RawMessages")


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) == {"direction", "first", "second", "splitPercentage"}, node
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return _leaves(node["first"]) + _leaves(node["second"])


def _field(path: str, kinds: tuple[str, ...] = ("number", "integer", "boolean")) -> str:
    m = PATH.fullmatch(path)
    assert m is not None, f"{path!r} is not /rths/<topic>.<field>"
    topic, name = m.groups()
    assert topic in RECORD_CLASSES, path
    props = json_schema(RECORD_CLASSES[topic])["properties"]
    assert name in props and props[name]["type"] in kinds, f"{path}: not a plottable field"
    return name


def test_layout_is_in_the_import_format_and_names_real_fields() -> None:
    doc = json.loads(LAYOUT.read_text(encoding="utf-8"))
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(doc)
    ids = _leaves(doc["layout"])
    assert sorted(ids) == sorted(doc["configById"]) and len(set(ids)) == len(ids)
    plotted: set[str] = set()
    for panel_id, cfg in doc["configById"].items():
        kind, sep, _ = panel_id.partition("!")
        assert sep and kind in PANEL_TYPES, panel_id
        assert cfg["foxglovePanelTitle"]
        if kind == "RawMessages":
            assert cfg["topicPath"] in RECORD_CLASSES
            continue
        assert cfg["paths"] and cfg["xAxisVal"] in ("timestamp", "custom")
        for series in cfg["paths"]:
            assert series["enabled"] and series["timestampMethod"] == "receiveTime"
            plotted.add(_field(series["value"]))
        if cfg["xAxisVal"] == "custom":
            plotted.add(_field(cfg["xAxisPath"]["value"]))
    wanted = {"x_t", "u_c", "x_m", "f_ss", "a_body", "lat_step_us", "deadline_us", "deadline_miss"}
    assert wanted <= plotted
    assert plotted <= set(StepRecord.__dataclass_fields__)


def test_the_force_displacement_loop_plots_f_ss_against_x_m() -> None:
    cfg = json.loads(LAYOUT.read_text(encoding="utf-8"))["configById"]
    loops = [c for c in cfg.values() if c.get("xAxisVal") == "custom"]
    assert len(loops) == 1
    (loop,) = loops
    assert loop["xAxisPath"]["value"] == "/rths/step.x_m"
    assert [p["value"] for p in loop["paths"]] == ["/rths/step.f_ss"]
    latency = next(c for c in cfg.values() if "/rths/step.lat_step_us" in str(c.get("paths")))
    assert {p["value"] for p in latency["paths"]} == {
        "/rths/step.lat_step_us",
        "/rths/step.deadline_us",
    }
