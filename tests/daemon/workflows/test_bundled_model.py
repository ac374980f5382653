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
from daemon.workflows.dataset_build import BatchInputs, condition_ranges, physics_of, simulate_batch
from daemon.workflows.evaluation import check_targets
from substructures.accuracy import accuracy_report
from substructures.bridge.build import build_bridge
from substructures.dataset import dataset_conditions, deck_temperature_shape, split_conditions
from substructures.features import OUTPUT_FEATURES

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
def test_the_bundled_model_is_what_the_readme_says() -> None:
    """Its dataset's 135 conditions rebuilt from the current physics (one vectorised batch in
    this process) are the conditions it recorded (their peaks, to the rounding another CPU or
    another batch may give), and its accuracy on their test split, run by the stateful
    predictor as the loop and ``rths evaluate`` run it, is the README's table."""
    model = load_model(default_model_path())
    ds = model.meta["dataset"]
    cfg = config_from_mapping(ds["config"], "model.json dataset.config")
    conditions = dataset_conditions(cfg.dataset)
    test = split_conditions(conditions, cfg.dataset.split, cfg.dataset.split_seed)["test"]
    assert len(conditions) == len(ds["fingerprint"]) and len(test) == ds["split_sizes"]["test"]
    physics = physics_of(cfg)
    shared = BatchInputs(physics, build_bridge(cfg.bridge, gravity=cfg.simulation.gravity),
                         deck_temperature_shape(physics))  # fmt: skip
    built = simulate_batch(conditions, shared, lambda n: None)
    assert built.outputs.shape[1] == ds["n_steps"]
    records = [condition_ranges(x, y) for x, y in zip(built.inputs, built.outputs, strict=True)]
    rebuilt = dataset_fingerprint({"conditions": records})  # as a manifest's records give it
    deviation = fingerprint_deviation(ds["fingerprint"], rebuilt)
    assert deviation <= 1e-6, deviation

    predictor = model.predictor()
    x_te, y_te = built.inputs[test], built.outputs[test]
    pred = np.stack([predictor.run(x) for x in x_te])
    acc = accuracy_report(pred, y_te, OUTPUT_FEATURES)
    table = _readme_table()
    for name in OUTPUTS:
        r = np.array([s[name]["r"] for s in acc["per_sample"]])
        r_min, r_mean, w5, w10 = table[name]
        assert round(float(r.min()), 4) == r_min, (name, r.min())
        assert round(float(r.mean()), 4) == r_mean, (name, r.mean())
        point = acc["pointwise"][name]
        assert round(point["within_5pct"], 3) == w5 and round(point["within_10pct"], 3) == w10
    targets = check_targets(acc)
    assert all(t["met"] for t in targets.values()), targets
