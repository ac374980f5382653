"""rths diff: deviations per signal against hand-computed values, step alignment, gaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.errors import InputError
from daemon.log.compare import DeviationAccumulator, diff_logs
from daemon.log.reader import LogReader


def _by_name(rep) -> dict:
    return {s.name: s for s in rep.signals}


def test_identical_logs(write_log, fake_steps) -> None:
    a = write_log("a.mcap", fake_steps(900))
    b = write_log("b.mcap", fake_steps(900))
    rep = diff_logs(LogReader(a), LogReader(b))
    assert rep.identical and rep.common == 900 and rep.only_a == rep.only_b == 0
    assert all(s.max_abs == 0.0 and s.compared > 0 for s in rep.signals if s.name != "r")
    assert rep.first_diff_step is None


def test_one_perturbed_value(write_log, fake_steps) -> None:
    base = fake_steps(1000)
    u = base[300].u_ss
    a = write_log("a.mcap", base)
    b = write_log("b.mcap", fake_steps(1000, k300={"u_ss": u + 1e-3}))
    rep = diff_logs(LogReader(a), LogReader(b), batch=128)  # across batch edges
    s = _by_name(rep)["u_ss"]
    peak = max(abs(r.u_ss) for r in base)
    assert s.first_diff_step == 300 and s.max_abs_step == 300
    assert s.max_abs == pytest.approx(1e-3, rel=1e-12)
    assert s.max_rel == pytest.approx(1e-3 / peak, rel=1e-12)
    assert s.rms == pytest.approx(1e-3 / math.sqrt(1000), rel=1e-12)
    assert s.peak_a == peak and s.compared == 1000
    assert all(x.identical for x in rep.signals if x.name != "u_ss")
    assert rep.first_diff_step == 300 and not rep.identical
    # within a tolerance the same logs count as equal
    rep = diff_logs(LogReader(a), LogReader(b), tolerance=2e-3)
    assert _by_name(rep)["u_ss"].first_diff_step is None and rep.identical


def test_steps_only_in_one_log_and_one_sided_values(write_log, fake_steps) -> None:
    a_steps = fake_steps(500)
    b_steps = [s for s in fake_steps(600, k42={"f_ss": None}) if s.step != 250]
    rep = diff_logs(LogReader(write_log("a.mcap", a_steps)), LogReader(write_log("b", b_steps)))
    assert rep.steps_a == 500 and rep.steps_b == 599 and rep.common == 499
    assert rep.only_a == 1 and rep.only_b == 100
    f = _by_name(rep)["f_ss"]
    assert f.one_sided == 1 and f.first_diff_step == 42 and f.max_abs == 0.0
    assert f.compared == 498 and not rep.identical


def test_accumulator_against_numpy() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5000, 3))
    b = a + rng.normal(scale=1e-3, size=a.shape)
    b[10, 2] = np.nan
    steps = np.arange(5000) + 7
    acc = DeviationAccumulator(["u_ss", "x_m", "f_ss"])
    for i in range(0, 5000, 999):
        acc.add(steps[i : i + 999], a[i : i + 999], b[i : i + 999])
    res = acc.results()
    ok = np.isfinite(b)
    for j, r in enumerate(res):
        d = np.abs(b[ok[:, j], j] - a[ok[:, j], j])
        assert r.max_abs == d.max() and r.rms == pytest.approx(np.sqrt(np.mean(d**2)))
        assert r.max_abs_step == steps[ok[:, j]][d.argmax()]
        assert r.peak_a == np.abs(a[ok[:, j], j]).max()
    assert res[2].one_sided == 1 and res[0].first_diff_step == 7 and res[2].unit == "N"
    with pytest.raises(InputError, match="tolerance"):
        DeviationAccumulator(["u_ss"], tolerance=-1.0)
