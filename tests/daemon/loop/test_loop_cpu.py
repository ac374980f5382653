"""The machine's CPU shares over a run, from /proc/stat's aggregate line."""

from __future__ import annotations

from pathlib import Path

import pytest

from daemon.loop.cpu import CpuShare, CpuTimes, cpu_times, describe, parse_cpu_line, share_between

# user nice system idle iowait irq softirq steal guest guest_nice
LINE = "cpu  1000 10 200 5000 40 0 50 300 0 0\n"


def test_the_aggregate_line_gives_total_idle_and_steal() -> None:
    assert parse_cpu_line(LINE) == CpuTimes(total=6600, idle=5040, steal=300)


def test_a_kernel_before_steal_counts_none() -> None:
    assert parse_cpu_line("cpu 1000 10 200 5000\n") == CpuTimes(6210, 5000, 0)


@pytest.mark.parametrize("line", ["", "cpu0 1 2 3 4 5 6 7 8", "intr 12 3", "cpu 1 2 x 4 5"])
def test_anything_else_is_no_reading(line: str) -> None:
    assert parse_cpu_line(line) is None


def test_shares_of_the_interval() -> None:
    before = CpuTimes(total=10_000, idle=6_000, steal=100)
    # 1 000 ticks: 300 idle, 200 stolen, so 500 busy
    after = CpuTimes(total=11_000, idle=6_300, steal=300)
    assert after.share_since(before) == CpuShare(busy_pct=50.0, steal_pct=20.0)
    assert after.share_since(before).as_dict() == {"busy_pct": 50.0, "steal_pct": 20.0}
    assert before.share_since(before) is None  # no tick passed
    assert share_between(before, after) == after.share_since(before)
    assert share_between(None, after) is None and share_between(before, None) is None
    assert describe(50.0, 20.0) == (
        "50 % busy, 20 % stolen by the hypervisor (all cores, while the clock ran)"
    )


def test_reading_a_file(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    stat.write_text(LINE + "cpu0 500 5 100 2500 20 0 25 150 0 0\nintr 1\n")
    assert cpu_times(stat) == CpuTimes(6600, 5040, 300)
    assert cpu_times(tmp_path / "absent") is None
    stat.write_bytes(b"\xff\xfe")
    assert cpu_times(stat) is None


@pytest.mark.skipif(not Path("/proc/stat").exists(), reason="no /proc/stat on this OS")
def test_this_machine_counts_up() -> None:
    a = cpu_times()
    sum(range(2_000_000))  # a few ms of work
    b = cpu_times()
    assert a is not None and b is not None
    assert b.total >= a.total > 0 and b.idle >= a.idle and b.steal >= a.steal
