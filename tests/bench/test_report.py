"""bench/report.py renders docs/performance.md from stored measurements: each bench script's
JSON shape as its table, the command and the machine with every section, an unknown shape as a
table of its leaf values, a damaged file named; and docs/performance.md is what the stored
measurements render (regenerated, not hand-edited)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.support.bench_scripts import load_script

report = load_script("report")

MACHINE = {"platform": "Linux-6.1-x86_64", "cpu": "AMD EPYC 7B13", "cores": 2, "python": "3.11.7"}
LOOP = {
    "config": "deploy/bench.toml",
    "link": "udp",
    "numerical_backend": "lstm",
    "rate_hz": 500.0,
    "bare_clock": {
        "slots": 2503,
        "skipped_slots": 3,
        "skip_ratio": 0.0012,
        "wake_late_us": {"p50": 0.6, "p99": 2.08, "p99_9": 724.0, "max": 790.0},
    },
    "transport_floor": {
        "udp": {
            "transport": "udp",
            "steps": 2400,
            "lost": 1,
            "p50_us": 80.6,
            "p99_us": 125.0,
            "p99_9_us": 306.0,
            "max_us": 322.0,
        },
    },
    "compute_us": {"p50_us": 66.1, "p99_us": 109.0, "p99_9_us": 135.0, "max_us": 181.0},
    "runs": [
        {
            "steps": 5000,
            "misses": 12,
            "skipped_slots": 2,
            "miss_ratio": 0.0024,
            "exit_code": 0,
            "latency_us": {"p50": 289.0, "p99": 437.0, "p99_9": 753.0, "max": 864.0},
            "wake_late_us": {"p99": 30.1},
            "cpu": {"steal_pct": 0.2},
        },
        {
            "steps": 5000,
            "misses": 0,
            "skipped_slots": 0,
            "miss_ratio": 0.0,
            "exit_code": 0,
            "latency_us": {"p50": 301.0, "p99": 450.0, "p99_9": 800.0, "max": 1200.0},
            "wake_late_us": {"p99": 28.0},
            "cpu": None,
        },
    ],
    "live": None,
}


def _write(folder: Path, name: str, result: object, **extra: object) -> None:
    folder.mkdir(exist_ok=True)
    m = {"command": f"python bench/{name}.py --json", "machine": MACHINE, **extra, "result": result}
    (folder / f"{name}.json").write_text(json.dumps(m), encoding="utf-8")


def test_loop_runs_and_the_floors_of_the_same_call(tmp_path: Path) -> None:
    _write(tmp_path, "loop", LOOP, note="beside two busy processes")
    text = report.render_report(tmp_path)
    assert text.startswith("# Performance\n")
    assert "## loop (loop)\n\n```bash\npython bench/loop.py --json\n```" in text
    assert "Machine: AMD EPYC 7B13, 2 cores, Linux-6.1-x86_64, Python 3.11.7." in text
    assert "beside two busy processes" in text
    assert "| 1 | 5 000 | 12 | 2 | 0.24 % | 289 | 437 | 753 | 864 | 30.1 | 0.2 % | 0 |" in text
    assert "| 2 | 5 000 | 0 | 0 | 0 % | 301 | 450 | 800 | 1 200 | 28 | – | 0 |" in text
    assert "| bare clock (wake late) | 0.6 | 2.08 | 724 | 790 | 3 of 2 503 slots skipped |" in text
    assert "| transport floor, udp ring | 80.6 | 125 | 306 | 322 | 1 lost |" in text
    assert "| compute, three nodes | 66.1 | 109 | 135 | 181 |  |" in text


def test_each_bench_shape_has_its_table(tmp_path: Path) -> None:
    _write(tmp_path, "messages", {"RIG_OUTPUT": {"bytes": 78, "encode": {"median_us": 6.5,
           "p99_us": 11.4}, "decode": {"median_us": 10.9, "p99_us": 21.5}}})  # fmt: skip
    _write(tmp_path, "node_step", {"config": "bundled defaults", "numerical_backend": "lstm",
           "rig_backend": "virtual", "steps": 1800, "nodes": {"rig": {"p50_us": 44.8,
           "p99_us": 80.0, "p99_9_us": 90.0, "max_us": 100.0, "mean_us": 50.0}},
           "total": {"p50_us": 130.0, "p99_us": 200.0, "p99_9_us": 250.0, "max_us": 300.0,
           "mean_us": 140.0}})  # fmt: skip
    _write(tmp_path, "transport_floor", {"config": "bundled defaults", "rate_hz": 500.0,
           "floors": {"zenoh": {"steps": 2400, "lost": 0, "p50_us": 435.0, "p99_us": 900.0,
           "p99_9_us": 1000.0, "max_us": 2000.0}}})  # fmt: skip
    _write(tmp_path, "accuracy", {"numerical_backend": "lstm", "law": "clipped skyhook",
           "steps": 2245, "hybrid": {"peak_value_error_pct": {"u_ss": 1.01, "a_body": 0.35,
           "v_body": 0.69}, "tracking_delay_ms": -0.13, "tracking_nrmse_pct": 0.2}})  # fmt: skip
    text = report.render_report(tmp_path)
    assert "## messages (messages)" in text
    assert "| RIG_OUTPUT | 78 | 6.5 | 11.4 | 10.9 | 21.5 |" in text
    assert "| rig | 44.8 | 80 | 90 | 100 | 50 |" in text and "| together | 130 |" in text
    assert "| zenoh | 2 400 | 0 | 435 | 900 | 1 000 | 2 000 |" in text
    assert "| hybrid | 1.01 | 0.35 | 0.69 | -0.13 | 0.2 |" in text
    # sections in file-name order
    order = [text.index(f"## {n} ") for n in ("accuracy", "messages", "node_step")]
    assert order == sorted(order)


def test_an_unknown_shape_is_a_table_of_its_leaves(tmp_path: Path) -> None:
    _write(tmp_path, "other", {"a": {"b": 1.23456, "c": [1, 2]}, "runs": [{"x": True}]})
    text = report.render_report(tmp_path)
    assert "## other (other)" in text
    assert "| a.b | 1.23 |" in text and "| a.c | [1, 2] |" in text and "| runs[0].x | yes |" in text


def test_a_damaged_file_is_named(tmp_path: Path) -> None:
    (tmp_path / "bad.json").write_text("{nope", encoding="utf-8")
    with pytest.raises(SystemExit, match=r"bad\.json: not JSON"):
        report.render_report(tmp_path)
    (tmp_path / "bad.json").write_text('{"command": "x"}', encoding="utf-8")
    with pytest.raises(SystemExit, match=r"bad\.json: not a measurement"):
        report.render_report(tmp_path)


def test_record_stores_the_command_the_machine_and_its_json(tmp_path: Path) -> None:
    out = tmp_path / "perf.md"
    cmd = [sys.executable, "-c", "import json; print(json.dumps({'k': 1.5}))"]
    assert (
        report.main(["--perf", str(tmp_path), "--out", str(out), "--record", "q", "--", *cmd]) == 0
    )
    m = json.loads((tmp_path / "q.json").read_text(encoding="utf-8"))
    assert m["result"] == {"k": 1.5} and m["machine"]["cores"] >= 1 and m["machine"]["cpu"]
    assert "| k | 1.5 |" in out.read_text(encoding="utf-8")
    assert report.main(["--perf", str(tmp_path), "--out", str(out), "--check"]) == 0
    out.write_text("edited by hand\n", encoding="utf-8")
    assert report.main(["--perf", str(tmp_path), "--out", str(out), "--check"]) == 1
    with pytest.raises(SystemExit, match="did not print JSON"):
        report.record("r", [sys.executable, "-c", "print('hi')"], None, tmp_path)


def test_docs_performance_is_what_the_stored_measurements_render() -> None:
    assert report.main(["--check"]) == 0, "run python bench/report.py"


def test_accuracy_over_conditions_and_the_coupling_split_have_their_tables(tmp_path: Path) -> None:
    cond = {"backend": "physics", "law": "clipped", "temperature_degc": -27.0, "rate_hz": 500.0}
    j = {f"J{i}": float(i) for i in range(1, 10)}
    hybrid = {"J": j, "peak_error_j3_pct": {"a_body": 24.6, "u_ss": 12.6},
              "rms_value_error_pct": {"u_ss": -6.3, "f_ss": -8.1}}  # fmt: skip
    _write(tmp_path, "acc", {"conditions": [{**cond, "hybrid": hybrid}]})
    variant = {"j3_a_body_pct": 0.0, "j3_u_ss_pct": 0.01, "rms_u_ss_pct": 0.0, "rms_f_ss_pct": 0.0}
    _write(tmp_path, "cpl", {"conditions": [{**cond, "variants": {"exact_velocity": variant}}]})
    text = report.render_report(tmp_path)
    assert "## acc (accuracy by condition)" in text and "## cpl (coupling)" in text
    assert (
        "| physics | clipped | -27 | 500 | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 | 9 | 24.6 | 12.6 |"
        in text
    )
    assert "| physics | clipped | -27 | 500 | ats | exact velocity | 0 | 0.01 | 0 | 0 |" in text
    assert "Where the hybrid's error lies" not in text  # no hybrid row measured it


def test_where_the_coupling_error_lies_has_its_table(tmp_path: Path) -> None:
    cond = {"backend": "lstm", "law": "clipped", "temperature_degc": -14.0, "rate_hz": 500.0}
    variant = {"j3_a_body_pct": 14.7, "j3_u_ss_pct": 2.35, "rms_u_ss_pct": -0.3, "rms_f_ss_pct": 0}
    rev = {"reversals": 365, "time": 0.41, "energy": 0.817, "largest": 0.82}
    where = {"bands_hz": [0.0, 20.0, 250.0]}
    where["f_ss"] = {"error_rms_n": [18.5, 44.6], "reference_rms_n": [1180.0, 44.6],
                     "at_reversals": rev}  # fmt: skip
    where["a_body"] = {"error_rms_m_s2": [4.5e-4, 1e-3], "reference_rms_m_s2": [0.045, 1e-3],
                       "at_reversals": rev}  # fmt: skip
    c = {**cond, "compensator": "amb", "variants": {"hybrid": variant}, "where": where}
    _write(tmp_path, "cpl", {"conditions": [c]})
    text = report.render_report(tmp_path)
    assert "| lstm | clipped | -14 | 500 | amb | hybrid | 14.7 | 2.35 | -0.3 | 0 |" in text
    assert "| backend | ΔT °C | compensator | error of | 0–20 Hz | 20–250 Hz |" in text
    assert "| lstm | -14 | amb | f_ss | 18.5 / 1 180 | 44.6 / 44.6 | 41 | 81.7 | 82 |" in text


def test_accuracy_by_compensator_and_the_plant_set_have_their_tables(tmp_path: Path) -> None:
    cond = {"backend": "physics", "law": "clipped", "temperature_degc": -27.0, "rate_hz": 500.0}
    j = {f"J{i}": float(i) for i in range(1, 10)}
    hybrid = {"J": j, "peak_error_j3_pct": {"a_body": 18.6, "u_ss": 8.1},
              "rms_value_error_pct": {"u_ss": -3.6, "f_ss": -4.8}}  # fmt: skip
    rows = [{**cond, "compensator": c, "hybrid": hybrid} for c in ("ats", "amb")]
    _write(tmp_path, "acc", {"conditions": rows})

    def plant(name: str, outcome: str = "completed", misses: list[str] | None = None) -> dict:
        return {"name": name, "outcome": outcome, "j1_s": 2e-4, "j2": 0.01, "j3_a_body": 0.05,
                "j3_a_body_vs_nominal_points": 0.5, "misses": misses or []}  # fmt: skip

    plants = {
        "compensator": "amb", "numerical_backend": "lstm", "law": "skyhook clipped",
        "law_timing": "causal", "seconds": 6.0, "draws": 2, "seed": 0, "draws_missing_a_goal": 1,
        "worst_draw": {}, "plants": [plant("nominal"), plant("draw 0"),
                                     plant("draw 1", "tripped", ["tripped at step 9: x"])],
    }  # fmt: skip
    _write(tmp_path, "plants", plants)
    text = report.render_report(tmp_path)
    assert "| physics | clipped | -27 | 500 | amb | 1 | 2 |" in text
    assert "## plants (compensation on any plant)" in text and "AMB, lstm backend" in text
    assert "| nominal | completed | 0.2 | 1 | 5 | 0.5 | met |" in text
    assert "| 2 draws, worst | 1 not completed | 0.2 | 1 | 5 | 0.5 | 1 miss a goal |" in text


def test_a_load_cell_noise_sweep_has_its_snr_column(tmp_path: Path) -> None:
    cond = {"backend": "lstm", "law": "clipped", "temperature_degc": 0.0, "rate_hz": 500.0}
    hybrid = {"J": {f"J{i}": float(i) for i in range(1, 10)}}
    rows = [
        {**cond, "load_cell": {"snr_db": snr, "swept": True}, "hybrid": hybrid}
        for snr in (60.0, 20.0, None)
    ]
    _write(tmp_path, "snr", {"conditions": rows})
    text = report.render_report(tmp_path)
    assert "| backend | law | ΔT °C | rate Hz | load-cell SNR dB | J1 ms |" in text
    for snr in ("60", "20", "none"):
        assert f"| lstm | clipped | 0 | 500 | {snr} | 1 | 2 |" in text, snr
    # without a sweep (the load cell as configured) the column is left out
    _write(tmp_path, "snr", {"conditions": [{**cond, "hybrid": hybrid}]})
    assert "load-cell SNR" not in report.render_report(tmp_path)


def test_the_reference_against_itself_has_its_table(tmp_path: Path) -> None:
    d = {"j3_a_body_pct": 17.8, "j3_u_ss_pct": 2.94, "j3_v_body_pct": 1.04}
    d |= {"rms_u_ss_pct": -0.58, "rms_f_ss_pct": -0.9}
    row = {"backend": "reference", "law": "clipped", "temperature_degc": -27.0, "rate_hz": 500.0}
    row |= {"against_2x": d, "against_4x": d, "2x_against_4x": d}
    _write(tmp_path, "conv", {"convergence": [row]})
    text = report.render_report(tmp_path)
    assert "## conv (the reference against itself)" in text
    want = "| reference | clipped | -27 | 500 | 2× the rate | 17.8 | 2.94 | 1.04 | -0.58 | -0.9 |"
    assert want in text


def test_a_run_that_stopped_early_is_named_in_its_row(tmp_path: Path) -> None:
    cond = {"backend": "lstm", "law": "clipped", "temperature_degc": 27.0, "rate_hz": 1000.0}
    j = {f"J{i}": 1.0 for i in range(1, 10)}
    base = {"J": j, "peak_error_j3_pct": {"a_body": 2.7, "u_ss": 2.6},
            "rms_value_error_pct": {"u_ss": 0.4, "f_ss": 0.4}}  # fmt: skip
    cut = base | {"outcome": "tripped", "stopped_at_step": 1874, "steps": 1875,
                  "stop": "INTERLOCK_VELOCITY: command rate 1.235 m/s beyond ±1 m/s"}  # fmt: skip
    whole = base | {"outcome": "completed", "stopped_at_step": None, "steps": 16358}
    rows = [{**cond, "hybrid": cut}, {**cond, "temperature_degc": 0.0, "hybrid": whole}]
    _write(tmp_path, "acc", {"conditions": rows})
    text = report.render_report(tmp_path)
    assert "| RMS F_ss % | run |" in text
    assert "| 0.4 | tripped at step 1 874 (INTERLOCK_VELOCITY); J over its 1 875 steps |" in text
    assert "| 0.4 | completed |" in text
    _write(tmp_path, "acc", {"conditions": rows[1:]})
    assert "| run |" not in report.render_report(tmp_path)  # no column when every run completed
