"""Figures of a log: the decimators keep what they promise with bounded memory, and plot_log
writes every PNG, with the deadline from the run's configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daemon.errors import InputError
from daemon.log.plot import (
    FIGURES,
    LatencyCounts,
    MinMaxDecimator,
    StrideSampler,
    deadline_from_config,
    plot_log,
)
from daemon.log.reader import LogReader

PNG = b"\x89PNG\r\n\x1a\n"


def test_minmax_decimator_keeps_every_bucket_extreme() -> None:
    rng = np.random.default_rng(1)
    n = 100_003
    t = np.arange(n) * 0.002
    v = np.column_stack([rng.normal(size=n), np.sin(t)])
    v[77_777, 0] = 50.0  # a spike must survive
    v[5_000:5_800, 1] = np.nan  # a gap longer than two buckets stays a gap
    dec = MinMaxDecimator(2, capacity=500)
    for i in range(0, n, 4096):  # fed in batches, as the log is read
        dec.add(t[i : i + 4096], v[i : i + 4096])
    assert dec.count == n
    w = dec.width
    assert w == 256 and n // w <= 500  # the width doubled until the buckets fit
    ts, vs = dec.series(0)
    assert ts.size <= 2 * 500 + w
    assert (np.diff(ts) >= 0).all()
    assert vs.max() == 50.0 and vs.min() == v[:, 0].min()
    # an independent reference: the extremes of each bucket of w samples
    full = (n // w) * w
    ref = v[:full, 0].reshape(-1, w)
    np.testing.assert_array_equal(vs[: 2 * ref.shape[0]].reshape(-1, 2).max(axis=1), ref.max(1))
    np.testing.assert_array_equal(vs[: 2 * ref.shape[0]].reshape(-1, 2).min(axis=1), ref.min(1))
    # bucket times are the times of the extremes
    i_max = ref.argmax(axis=1) + np.arange(ref.shape[0]) * w
    assert set(t[i_max]) <= set(ts)
    # each bucket's min and max in time order: the vertices of the line drawn
    nb = ref.shape[0]
    pairs_t = ts[: 2 * nb].reshape(-1, 2)
    assert (pairs_t[:, 0] <= pairs_t[:, 1]).all()
    assert ((pairs_t >= t[:full:w, None]) & (pairs_t < t[:full:w, None] + w * 0.002)).all()
    np.testing.assert_array_equal(vs[2 * nb :], v[full:, 0])  # not yet in a bucket: as they are
    _, s1 = dec.series(1)
    assert np.isnan(s1).any() and np.nanmax(s1) == np.nanmax(v[:, 1])


def test_stride_sampler_is_every_stride_th_row() -> None:
    rows = np.arange(30_001, dtype=float).reshape(-1, 1) * np.ones((1, 3))
    s = StrideSampler(3, capacity=1000)
    for i in range(0, rows.shape[0], 777):
        s.add(rows[i : i + 777])
    assert s.stride == 32 and s.rows.shape[0] <= 1000
    np.testing.assert_array_equal(s.rows, rows[:: s.stride])


def test_latency_counts_quantiles() -> None:
    rng = np.random.default_rng(2)
    us = rng.gamma(4.0, 100.0, size=20_000)
    us[:3] = [np.nan, -5.0, 250_000.0]  # a gap, a clock glitch, beyond the 100 ms range
    lat = LatencyCounts()
    lat.add(us[:7000])
    lat.add(us[7000:])
    assert lat.count == 19_999 and lat.overflow == 1 and lat.max == 250_000.0
    ok = np.maximum(us[np.isfinite(us)], 0.0)
    for q in (0.5, 0.99):
        ref = np.quantile(ok, q, method="inverted_cdf")
        assert ref <= lat.quantile(q) <= ref + 10.0  # the bin's upper edge, 10 µs bins


def test_plot_log_writes_every_figure(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(3000, misses=frozenset({100, 2000})))
    rep = plot_log(reader, tmp_path / "figs", capacity=200)
    assert [Path(f).name for f in rep.files] == [f"{n}.png" for n in FIGURES]
    for f in rep.files:
        data = Path(f).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000
    assert rep.steps == 3000 and rep.deadline_misses == 2 and rep.decimation == 16
    # the fixture's config.json: loop.rate_hz = 500 → one 2 ms period
    assert rep.deadline_us == pytest.approx(2000.0) and rep.deadline_source == "config"
    assert rep.duration_s == pytest.approx(5.998)
    assert not list((tmp_path / "figs").glob(".*.tmp"))


def test_deadline_sources() -> None:
    assert deadline_from_config(None) == (None, "no config attachment")
    assert deadline_from_config({"loop": {"deadline_s": 0.0015}}) == (1500.0, "config")
    assert deadline_from_config({"loop": {"rate_hz": 250.0}})[0] == pytest.approx(4000.0)
    assert deadline_from_config({"nonsense": 1})[0] is None


def test_plot_bad_requests(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(50))
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"):
        plot_log(reader, tmp_path / "file")
    lo, _ = reader.time_span()
    # a window that holds only the first event (no steps)
    with pytest.raises(InputError, match="no step records in the selection"):
        plot_log(reader, tmp_path / "f", start_ns=lo + 10**9 - 1, end_ns=lo + 10**9)
    assert not (tmp_path / "f").exists()


def _svg_paths(svg: str, gid: str) -> list[str]:
    """The ``d`` attributes of the paths in the SVG group ``gid`` (a line's gid)."""
    import xml.etree.ElementTree as ET

    ns = {"s": "http://www.w3.org/2000/svg"}
    root = ET.fromstring(svg)
    group = root.find(f".//s:g[@id='{gid}']", ns)
    assert group is not None, f"no line {gid}"
    return [e.get("d", "") for e in group.iterfind(".//s:path", ns)]


def test_vector_figures_are_lines_not_images(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(6000))
    rep = plot_log(reader, tmp_path / "pdf", capacity=400, fmt="pdf")
    assert [Path(f).name for f in rep.files] == [f"{n}.pdf" for n in FIGURES]
    assert rep.decimation == 16  # decimated: min/max vertices, not a band
    for f in rep.files:
        data = Path(f).read_bytes()
        assert data.startswith(b"%PDF") and b"/Subtype /Image" not in data, f
    rep = plot_log(reader, tmp_path / "svg", capacity=400, fmt="svg")
    svg = (tmp_path / "svg" / "tracking.svg").read_text()
    assert "<image" not in svg
    for name in ("u_ss", "u_c", "x_m"):
        (d,) = _svg_paths(svg, name)
        assert d.count("M") == 1 and d.count("L") > 100  # one line (matplotlib simplifies it)
    with pytest.raises(InputError, match="unknown figure format 'gif'"):
        plot_log(reader, tmp_path / "gif", fmt="gif")


def test_a_gap_breaks_the_line(write_log, fake_steps, tmp_path: Path) -> None:
    import dataclasses

    steps = fake_steps(4000)
    for k in range(1000, 1400):  # no numerical output: wider than a bucket of 16
        steps[k] = dataclasses.replace(steps[k], u_ss=None)
    reader = LogReader(write_log("gap.mcap", steps))
    plot_log(reader, tmp_path / "f", capacity=400, fmt="svg")
    svg = (tmp_path / "f" / "tracking.svg").read_text()
    (d,) = _svg_paths(svg, "u_ss")
    assert d.count("M") == 2  # the line stops at the gap and starts again after it
    (d,) = _svg_paths(svg, "x_m")
    assert d.count("M") == 1


def test_plot_range_is_simulation_time(make_log, tmp_path: Path) -> None:
    reader = LogReader(make_log(1500))
    rep = plot_log(reader, tmp_path / "f", start_s=1.0, end_s=2.0)
    assert rep.steps == 501 and rep.duration_s == pytest.approx(1.0)
    rep = plot_log(reader, tmp_path / "g", start_s=2.5, dpi=50)
    assert rep.steps == 250
    with pytest.raises(InputError, match="no step records in the selection"):
        plot_log(reader, tmp_path / "h", start_s=10.0)
