"""The bundled LSTM against what the README says of it: its training data rebuilt from the current
code is the data it recorded, and its accuracy on that data's test split is the README's table."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from daemon.config.root import config_from_mapping
from daemon.store.dataset import dataset_fingerprint, fingerprint_deviation
from daemon.store.model import default_model_path, load_model
from daemon.workflows.dataset_build import build_dataset
from daemon.workflows.evaluation import run_evaluation

ROOT = Path(__file__).resolve().parents[3]
OUTPUTS = ("u_ss", "a_body", "v_body", "v_bogie")


def _readme_table() -> dict[str, tuple[float, float, float, float]]:
    """README's accuracy rows: output → (r min, r mean, within ±5 %, within ±10 %)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    rows = {}
    for name in OUTPUTS:
        m = re.search(
            rf"^\| {name} \| ([0-9.]+) / ([0-9.]+) \| ([0-9.]+) % / ([0-9.]+) % \|", text, re.M
        )
        assert m, f"README has no accuracy row for {name}"
        r_min, r_mean, w5, w10 = (float(g) for g in m.groups())
        rows[name] = (r_min, r_mean, w5 / 100, w10 / 100)
    return rows


@pytest.mark.slow
def test_the_bundled_model_is_what_the_readme_says(tmp_path: Path) -> None:
    model = load_model(default_model_path())
    ds = model.meta["dataset"]
    cfg = config_from_mapping(ds["config"], "model.json dataset.config")
    gen = ds.get("generator") or {}
    built = build_dataset(
        cfg,
        tmp_path / "dataset",
        workers=2,
        batch_size=int(gen.get("batch_size", 68)),
        quick=bool(gen.get("quick", False)),
    )
    rebuilt = built.manifest["content_hash"]
    if rebuilt != model.dataset_hash:  # another CPU may round the last bits otherwise
        deviation = fingerprint_deviation(ds["fingerprint"], dataset_fingerprint(built.manifest))
        assert deviation <= 1e-6, (rebuilt, model.dataset_hash, deviation)
    report = run_evaluation(default_model_path(), tmp_path / "dataset", tmp_path / "report",
                            figures=False)  # fmt: skip
    acc = report["lstm"]["accuracy"]
    table = _readme_table()
    for name in OUTPUTS:
        r = np.array([s[name]["r"] for s in acc["per_sample"]])
        r_min, r_mean, w5, w10 = table[name]
        assert round(float(r.min()), 4) == r_min, (name, r.min())
        assert round(float(r.mean()), 4) == r_mean, (name, r.mean())
        point = acc["pointwise"][name]
        assert round(point["within_5pct"], 3) == w5 and round(point["within_10pct"], 3) == w10
    assert all(t["met"] for t in report["lstm"]["targets"].values()), report["lstm"]["targets"]
