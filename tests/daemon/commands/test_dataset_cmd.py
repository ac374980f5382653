"""``rths dataset build`` / ``info``: the folder written, reproducibility, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from daemon.cli import main
from daemon.config.root import RthsConfig
from daemon.store.dataset import read_dataset
from daemon.workflows.dataset_build import quick_config
from substructures.bridge.suspension import suspension_bridge
from substructures.params import SuspensionBridgeParams

# a simply supported 32 m beam: the fast route for the checks that need no suspension bridge
SS_TOML = '[bridge]\nkind = "simply_supported"\n'


def _build(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    code = main(["dataset", "build", *args, "--json"])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if code == 0 else {}), " ".join(cap.err.split())


@pytest.fixture(scope="module")
def quick_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The --quick set on the suspension bridge, built once in this process (2 batches)."""
    out = tmp_path_factory.mktemp("ds") / "quick"
    args = ["--out", str(out), "--quick", "--workers", "1", "--batch-size", "3", "--json"]
    code = main(["dataset", "build", *args])
    assert code == 0
    return out, json.loads((out / "manifest.json").read_text())


def test_quick_build_writes_a_checked_dataset(quick_dir: tuple[Path, dict]) -> None:
    out, m = quick_dir
    d = read_dataset(out)  # shapes, finiteness, content hash
    assert d.inputs.shape[:2] == (6, m["n_steps"]) and d.outputs.shape[2] == 4
    assert d.dt == pytest.approx(0.002)
    assert {k: len(v) for k, v in d.split.items()} == {"train": 4, "validation": 1, "test": 1}
    # the test split is not all one temperature's
    temps = {d.condition(int(i))["temperature_degc"] for i in d.split["train"]}
    assert temps == {-27.0, 27.0}
    # the manifest holds the full config, the conditions with their seeds, and statistics
    assert m["config"] == quick_config(RthsConfig()).model_dump(mode="json")
    for c in m["conditions"]:
        assert c["irregularity_seed"] == 1000 + c["index"]
        assert c["temperature_degc"] == [-27.0, 27.0][c["index"] // 3]
    assert m["generator"]["quick"] is True and m["code_version"]
    # route: 25 m approaches + 856 m bridge, front wheelset from 20 m, 250 km/h at 500 Hz
    assert m["n_steps"] == int((2 * 25 + 856 - 20) / (250 / 3.6 * 0.002))
    # physics sanity: the deck's temperature deformation (the FE model's, 22.5 mm/°C at
    # mid-span) is in the irregularity input: ∓27 °C lifts / lowers the mid-span by ~0.6 m
    fall = suspension_bridge(SuspensionBridgeParams()).sag_change_per_degc
    assert m["temperature_deck"] == {"profile": "fe_model", "mid_span_fall_per_degc_m": fall}
    assert 0.015 < fall < 0.03
    mid = np.argmin(np.abs(20 + 250 / 3.6 * 0.002 * (np.arange(d.n_steps) + 1) - (25 + 428)))
    r_mid = d.inputs[:, mid, 1]
    np.testing.assert_allclose(r_mid[:3], 27 * fall, atol=0.01)  # irregularity: mm
    np.testing.assert_allclose(r_mid[3:], -27 * fall, atol=0.01)
    stats = m["statistics"]
    assert stats["f_ss"]["max"] == pytest.approx(float(d.inputs[:, :, 0].max()))
    assert set(stats["f_ss_by_kind"]) == {"passive", "constant_current", "skyhook"}


def test_rebuild_gives_the_same_hash(
    quick_dir: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # again, now on two worker processes (one batch each): bitwise the same dataset
    _, m = quick_dir
    code, rep, _ = _build(
        ["--out", str(tmp_path / "again"), "--quick", "--workers", "2", "--batch-size", "3"],
        capsys,
    )
    assert code == 0 and rep["written"] is True
    assert rep["content_hash"] == m["content_hash"]


def test_info(quick_dir: tuple[Path, dict], capsys: pytest.CaptureFixture[str]) -> None:
    out, m = quick_dir
    assert main(["dataset", "info", str(out), "--json", "--verify"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["content_hash"] == m["content_hash"] and s["hash_verified"] is True
    assert s["n_conditions"] == 6 and s["temperatures_degc"] == [-27.0, 27.0]
    assert s["split_sizes"] == {"train": 4, "validation": 1, "test": 1}
    assert s["damper_grades"] == ["passive 80 kN·s/m", "MR 1 A", "skyhook clipped 45 kN·s/m"]
    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "content hash" in text and "F_ss per damper law kind" in text


@pytest.fixture
def ss_config(tmp_path: Path) -> Path:
    p = tmp_path / "ss.toml"
    p.write_text(SS_TOML)
    return p


def test_existing_folder_same_dataset_is_kept_other_refused(
    tmp_path: Path, ss_config: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    args = ["--out", str(out), "--quick", "--config", str(ss_config), "--workers", "1"]
    code, first, _ = _build(args, capsys)
    assert code == 0 and first["written"] is True
    code, again, _ = _build(args, capsys)  # the identical dataset: nothing rewritten
    assert code == 0 and again["written"] is False
    assert again["content_hash"] == first["content_hash"]
    before = (out / "manifest.json").read_bytes()
    other = tmp_path / "other.toml"
    other.write_text(SS_TOML + "[dataset]\nsplit_seed = 99\n")
    code, _, err = _build(["--out", str(out), "--quick", "--config", str(other)], capsys)
    assert code == 2 and "different dataset" in err
    assert (out / "manifest.json").read_bytes() == before  # untouched
    code, rep, _ = _build(
        ["--out", str(out), "--quick", "--config", str(other), "--overwrite"], capsys
    )
    assert code == 0 and rep["content_hash"] != first["content_hash"]
    assert read_dataset(out).content_hash == rep["content_hash"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "other.toml", "ss.toml"]


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[dataset]\ntemperatures_degc = []\n", "dataset.temperatures_degc"),
        ("[dataset]\ndamper_grades = []\n", "dataset.damper_grades"),
        ("[simulation]\nspeed_kmh = 0\n", "simulation.speed_kmh"),
        ('[bridge]\nkind = "simply_supported"\n[bridge.simply_supported]\nspan = -3\n', "span"),
        (SS_TOML + "[simulation]\nsubsteps = 1\n", "unstable"),
    ],
)
def test_bad_config_exits_2_writing_nothing(
    toml: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    code, _, err = _build(["--out", str(out), "--config", str(cfg)], capsys)
    assert code == 2 and message in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_bad_options_and_folders_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "build", "--out", str(tmp_path / "x"), "--bogus"]) == 2
    assert main(["dataset", "build", "--out", str(tmp_path / "x"), "--workers", "0"]) == 2
    assert not (tmp_path / "x").exists()
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    code, _, err = _build(["--out", str(junk), "--quick"], capsys)
    assert code == 2 and "other files" in err
    assert [p.name for p in junk.iterdir()] == ["notes.txt"]
    assert main(["dataset", "info", str(junk)]) == 2
    assert "not a dataset folder" in " ".join(capsys.readouterr().err.split())
