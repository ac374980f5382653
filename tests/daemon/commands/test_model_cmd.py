"""``rths model moving-force``: JSON histories matching Frýba, a table, exit 2 on bad input."""

import json

import numpy as np
import pytest

from daemon.cli import main


def test_json_histories_agree_with_the_closed_form(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["model", "moving-force", "--span", "24", "--ei", "8e10", "--mass", "2.5e4"]
    args += ["--speed-kmh", "300", "--force", "2e5", "--modes", "8", "--damping", "0.01", "--json"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    t = np.asarray(data["time_s"])
    num = np.asarray(data["numerical"]["midspan_deflection_m"])
    ref = np.asarray(data["fryba"]["midspan_deflection_m"])
    assert t.shape == num.shape == ref.shape and t[1] - t[0] == pytest.approx(0.002)
    assert t[-1] == pytest.approx(24 / (300 / 3.6) + 0.5, abs=0.002)
    peak = -ref.min()
    assert np.abs(num - ref).max() < 0.01 * peak
    static = 2e5 * 24**3 / (48 * 8e10)
    assert data["summary"]["static_midspan_m"] == pytest.approx(static)
    assert 0.8 * static < peak < 2.0 * static
    assert data["parameters"]["speed_m_s"] == pytest.approx(300 / 3.6)


def test_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "moving-force", "--modes", "4"]) == 0
    out = capsys.readouterr().out
    assert "dynamic amplification" in out and "Frýba" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--span", "-5"], "--span"),
        (["--speed-kmh", "0"], "--speed-kmh"),
        (["--ei", "0"], "--ei"),
        (["--modes", "0"], "--modes"),
        (["--damping", "1.5"], "--damping"),
        (["--modes", "300"], "sub-steps"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["model", "moving-force", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
