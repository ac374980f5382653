"""Preflight's log checks: the file, its folder and the free space for the run's log."""

from __future__ import annotations

import shutil
from collections import namedtuple
from pathlib import Path

import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.errors import ConfigError
from daemon.loop import preflight as pf
from daemon.loop.preflight import (
    LOG_BYTES_PER_STEP,
    LOG_MARGIN_BYTES,
    expected_log_bytes,
    preflight,
    record_path_for,
)

Usage = namedtuple("Usage", "total used free")


def _phys(duration_s: float = 6.0) -> RthsConfig:
    return config_from_mapping(
        {"numerical": {"backend": "physics"}, "loop": {"duration_s": duration_s}}
    )


def _record_error(cfg: RthsConfig, path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        preflight(cfg, "test", record_path=path)
    [err] = info.value.errors
    assert err.location == "record.path" and err.value == str(path)
    return err.reason


def test_the_log_size_estimate() -> None:
    cfg = _phys(6.0)
    assert expected_log_bytes(cfg) == 3000 * LOG_BYTES_PER_STEP + LOG_MARGIN_BYTES


def test_refuses_a_disk_without_room_for_the_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = _phys(6.0)
    need = expected_log_bytes(cfg)  # 1.95 MB
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(10**9, 10**9 - 200_000, 200_000))
    reason = _record_error(cfg, tmp_path / "x.mcap")
    assert reason.startswith(
        f"200.0 kB free in {tmp_path}, a 3000-step run's logs need about 1.9 MB"
    )
    assert "(300 B a step + 1.0 MB)" in reason
    assert not (tmp_path / "x.mcap").exists() and list(tmp_path.iterdir()) == []  # nothing left
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(10**9, 10**9 - need, need))
    rep = preflight(cfg, "test", record_path=tmp_path / "x.mcap")
    assert rep.log_bytes == need and rep.free_bytes == need and rep.steps == 3000
    # a shorter run fits the same disk
    monkeypatch.setattr(shutil, "disk_usage", lambda p: Usage(10**9, 0, LOG_MARGIN_BYTES + 300_000))
    preflight(_phys(1.0), "test", record_path=tmp_path / "x.mcap")


def test_the_free_space_is_that_of_the_folder_the_log_goes_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    asked: list[Path] = []

    def usage(p: Path) -> Usage:
        asked.append(Path(p))
        return Usage(10**12, 0, 10**12)

    monkeypatch.setattr(shutil, "disk_usage", usage)
    preflight(_phys(), "test", record_path=tmp_path / "new" / "sub" / "x.mcap")
    assert asked == [tmp_path]  # the nearest folder that exists: where the new ones will be
    assert not (tmp_path / "new").exists()  # checked, not created


def test_record_path_problems(tmp_path: Path) -> None:
    cfg = _phys()
    (tmp_path / "f.txt").write_text("x")
    (tmp_path / "old.mcap").write_bytes(b"")
    assert _record_error(cfg, tmp_path / "x.csv") == "the log file must end in .mcap"
    assert _record_error(cfg, tmp_path / "old.mcap") == "the file exists; choose another name"
    assert (
        _record_error(cfg, tmp_path / "f.txt" / "x.mcap") == f"{tmp_path / 'f.txt'} is not a folder"
    )
    (tmp_path / "d.mcap").mkdir()
    assert _record_error(cfg, tmp_path / "d.mcap") == "it is a folder; give a file name"
    reason = _record_error(cfg, Path("/proc/rths-nope/x.mcap"))
    assert reason.startswith("/proc/rths-nope cannot be created: /proc does not take a file (")


def test_every_problem_is_listed_at_once(tmp_path: Path) -> None:
    cfg = _phys(99.0)
    with pytest.raises(ConfigError) as info:
        preflight(cfg, "test", record_path=tmp_path / "x.csv")
    assert [e.location for e in info.value.errors] == ["loop.duration_s", "record.path"]


def test_record_path_for() -> None:
    cfg = RthsConfig()
    assert record_path_for(cfg, True, "r1") == Path("runs/r1.mcap")
    assert record_path_for(cfg, Path("a.mcap"), "r1") == Path("a.mcap")
    assert record_path_for(cfg, False, "r1") is None
    off = config_from_mapping({"record": {"enabled": False}})
    assert record_path_for(off, True, "r1") is None
    assert pf.run_steps(cfg) == 5000


@pytest.fixture
def small_tmpfs(tmp_path: Path):
    """A 200 kB tmpfs (root only; skipped where mounting is not allowed)."""
    import os
    import subprocess

    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_real_small_disk_is_refused(
    small_tmpfs: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from daemon.cli import main

    assert main(["run", "--duration", "6", "--record", str(small_tmpfs / "x.mcap")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"kB free in {small_tmpfs}, a 3000-step run's logs need about 1.9 MB" in err
    assert list(small_tmpfs.iterdir()) == []
