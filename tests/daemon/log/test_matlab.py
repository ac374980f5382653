"""MATLAB export: read back with scipy it equals the CSV export column by column, with units,
descriptions, the run's config and provenance; GNU Octave loads it (where installed)."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.io import loadmat

from daemon.log.columns import FIELDS
from daemon.log.export import export_log
from daemon.log.matlab import mat_class, mat_name, to_mat
from daemon.log.reader import LogReader
from messages.records import EVENT_TOPIC, STATUS_TOPIC, STEP_TOPIC

TOPICS = [STEP_TOPIC, EVENT_TOPIC, STATUS_TOPIC]


def _csv_columns(path: Path) -> tuple[dict[str, str], list[dict[str, str]]]:
    """(unit by column name, rows keyed by plain name) of a CSV export."""
    with path.open(newline="") as f:
        r = csv.reader(f)
        header = next(r)
        names, units = [], {}
        for h in header:
            name, _, unit = h.partition(" [")
            names.append(name)
            if unit:
                units[name] = unit.removesuffix("]")
        return units, [dict(zip(names, row, strict=True)) for row in r]


def _cell_text(x: Any) -> str:
    a = np.asarray(x)
    return "" if a.size == 0 else str(a.reshape(-1)[0])


def _assert_column_equals_csv(name: str, col: np.ndarray, cells: list[str], kind: str) -> None:
    assert col.shape == (len(cells), 1), name
    for v, cell in zip(col[:, 0], cells, strict=True):
        if kind in ("str", "json"):
            text = _cell_text(v)
            if kind == "json" and cell:
                assert json.loads(text) == json.loads(cell), name
            else:
                assert text == cell, name
        elif cell == "":
            assert math.isnan(v), name
        elif kind == "float":
            assert float(v) == float(cell), name  # the CSV's repr: exact
        else:  # int, bool: the CSV writes 1/0
            assert int(v) == int(cell), name


def test_mat_equals_the_csv_export(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(5000, misses=frozenset({11, 4500})))
    rep = export_log(reader, tmp_path / "all.mat", "mat", topics=TOPICS)
    export_log(reader, tmp_path / "all.csv", "csv", topics=TOPICS)
    units, rows = _csv_columns(tmp_path / "all.csv")
    m = loadmat(tmp_path / "all.mat")
    assert rep.rows_by_topic == {STEP_TOPIC: 5000, EVENT_TOPIC: 2, STATUS_TOPIC: 20}
    for topic, var in ((STEP_TOPIC, "step"), (EVENT_TOPIC, "event"), (STATUS_TOPIC, "status")):
        s = m[var][0, 0]
        mine = [r for r in rows if r["topic"] == topic]
        fields = FIELDS[topic]
        assert set(s.dtype.names) == {"log_time_ns", *fields, "units", "description"}
        assert s["log_time_ns"].dtype == np.int64
        times = [r["log_time_ns"] for r in mine]
        _assert_column_equals_csv("log_time_ns", s["log_time_ns"], times, "int")
        for name, info in fields.items():
            _assert_column_equals_csv(name, s[name], [r[name] for r in mine], info.kind)
            assert _cell_text(s["units"][0, 0][name]) == units.get(name, "") == info.unit
            assert _cell_text(s["description"][0, 0][name]) == info.doc
    st = m["step"][0, 0]
    assert st["step"].dtype == np.int64 and st["tick_ns"].dtype == np.int64  # ns exact
    assert st["u_ss"].dtype == np.float64 and math.isnan(st["f_ss"][11, 0])  # a missed step
    assert st["deadline_miss"].dtype == np.uint8 and st["deadline_miss"][4500, 0] == 1  # logical
    assert st["rig_flags"].dtype == np.float64  # optional: NaN where missing
    ev = m["event"][0, 0]
    assert _cell_text(ev["reason"][1, 0]) == "INTERLOCK_STROKE" and ev["step"][0, 0] == 0
    # a single-topic export agrees with the multi-topic one
    export_log(reader, tmp_path / "s.mat", "mat")
    one = loadmat(tmp_path / "s.mat")
    assert "event" not in one and "status" not in one
    np.testing.assert_array_equal(one["step"][0, 0]["a_body"], st["a_body"])


def test_mat_config_meta_and_time_range(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(1000))
    lo, _ = reader.time_span()
    out = tmp_path / "w.mat"
    rep = export_log(
        reader, out, "mat", topics=[STEP_TOPIC, EVENT_TOPIC],
        start_ns=lo + 200_000_000, end_ns=lo + 400_000_000,
    )  # fmt: skip
    m = loadmat(out, simplify_cells=True)
    assert rep.rows_by_topic[STEP_TOPIC] == 101
    assert m["step"]["step"][0] == 100 and m["step"]["step"][-1] == 200
    assert m["event"]["node"].size == 0  # none in the window: an empty struct, not an error
    assert m["config"] == {"loop": {"rate_hz": 500.0}, "numerical": {"backend": "physics"}}
    meta = m["meta"]
    assert meta["run"]["run_id"] == "test-run" and "version_rths" in meta["run"]
    assert meta["result"]["reason"] == "INTERLOCK_STROKE" and meta["result"]["exit_code"] == "5"
    assert meta["rt"]["affinity"] == 1.0  # a JSON list in the metadata, opened
    assert meta["model"] == {"format": "rths-model"}
    assert meta["source"]["log"] == "run.mcap" and meta["source"]["truncated"] == 0


def test_mat_names_and_classes() -> None:
    assert mat_name("version.rths") == "version_rths" and mat_name("_x") == "x_x"
    assert mat_name("1a") == "x1a" and len(mat_name("a" * 80)) == 63
    assert to_mat({"a.b": 1, "a_b": 2}) == {"a_b": 1.0, "a_b_2": 2.0}
    assert to_mat(None).shape == (0, 0)
    cell = to_mat([{"k": 1}, "x"])
    assert cell.dtype == object and cell[0, 0] == {"k": 1.0} and cell[1, 0] == "x"
    classes = {n: mat_class(f) for n, f in FIELDS[STEP_TOPIC].items()}
    assert classes["step"] == "int64" and classes["deadline_miss"] == "logical"
    assert classes["u_ss"] == "double" and classes["rig_flags"] == "double"
    assert mat_class(FIELDS[EVENT_TOPIC]["reason"]) == "cell"


_OCTAVE = shutil.which("octave-cli") or shutil.which("octave")


@pytest.mark.skipif(_OCTAVE is None, reason="GNU Octave is not installed")
def test_octave_loads_the_mat_file(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(300, misses=frozenset({7})))
    out = tmp_path / "run.mat"
    export_log(reader, out, "mat", topics=TOPICS)
    script = tmp_path / "check.m"
    script.write_text(
        f"""
s = load('{out}');
printf('classes %s %s %s %s %s\\n', class(s.step.t), class(s.step.step),
       class(s.step.deadline_miss), class(s.event.reason), class(s.step.units.u_ss));
printf('size %d %d\\n', size(s.step.u_ss));
printf('unit %s|%s\\n', s.step.units.u_ss, s.step.units.a_body);
printf('missing %d\\n', isnan(s.step.f_ss(8)));
printf('value %.17g\\n', s.step.u_ss(100));
printf('step %d\\n', s.step.step(end));
printf('reason %s\\n', s.event.reason{{end}});
printf('backend %s\\n', s.config.numerical.backend);
printf('run %s\\n', s.meta.run.run_id);
"""
    )
    proc = subprocess.run(
        [_OCTAVE, "--no-gui", "--quiet", "--no-window-system", str(script)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if " " in line)
    assert lines.get("classes") == "double int64 logical cell char", proc.stdout + proc.stderr
    steps = list(reader.steps())
    assert lines["size"] == "300 1"
    assert lines["unit"] == "m|m/s^2"
    assert lines["missing"] == "1"
    assert float(lines["value"]) == steps[99].u_ss
    assert lines["step"] == "299"
    assert lines["reason"] == "INTERLOCK_STROKE"
    assert lines["backend"] == "physics"
    assert lines["run"] == "test-run"
