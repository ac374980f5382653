"""The stateful step against the full-sequence torch pass and a textbook LSTM."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from substructures.features import model_features
from substructures.lstm.architecture import LstmArchitecture
from substructures.lstm.network import LstmNet, run_sequences
from substructures.lstm.normalisation import Normalisation
from substructures.lstm.predictor import StatefulPredictor
from substructures.lstm.synthetic import quarter_car_dataset


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def textbook_lstm(arrays: dict, arch: LstmArchitecture, xn: np.ndarray) -> np.ndarray:
    """Hochreiter–Schmidhuber LSTM as torch documents it (gates i, f, g, o), normalised units."""
    h_dim = arch.hidden_size
    hs = [np.zeros(h_dim) for _ in range(arch.num_layers)]
    cs = [np.zeros(h_dim) for _ in range(arch.num_layers)]
    out = np.empty((len(xn), arch.output_size))
    a = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    for k, x in enumerate(xn):
        inp = x
        for layer in range(arch.num_layers):
            z = (
                a[f"lstm.weight_ih_l{layer}"] @ inp
                + a[f"lstm.bias_ih_l{layer}"]
                + a[f"lstm.weight_hh_l{layer}"] @ hs[layer]
                + a[f"lstm.bias_hh_l{layer}"]
            )
            i, f, g, o = np.split(z, 4)
            cs[layer] = _sigmoid(f) * cs[layer] + _sigmoid(i) * np.tanh(g)
            hs[layer] = _sigmoid(o) * np.tanh(cs[layer])
            inp = hs[layer]
        out[k] = a["head.weight"] @ inp + a["head.bias"]
    return out


@pytest.fixture(scope="module")
def samples() -> np.ndarray:
    ds = quarter_car_dataset(3, 3000, seed=21)
    x = ds.inputs.copy()
    x[..., 1] += np.linspace(0.0, 0.3, 3000)  # a long-wave rail profile, as the deck's
    return x, ds.outputs


def hand_features(x: np.ndarray, mode: str, step: bool, delays: tuple[int, ...]) -> np.ndarray:
    """The network's features written out step by step (the definition, not the vector code)."""
    t = len(x)
    out = []
    for k in range(t):

        def q(j: int) -> float:
            if mode == "level":
                return x[max(j, 0), 1]
            return x[j, 1] - x[j - 1, 1] if j >= 1 else 0.0

        row = [x[k, 0], q(k), *(q(k - d) if k - d >= 0 else q(-1) for d in delays)]
        if step:
            row.append(float(k))
        out.append(row)
    return np.array(out)


CASES = [
    (32, 2, "increment", False, ()),
    (8, 3, "level", False, (4,)),
    (16, 1, "increment", True, ()),
    (16, 2, "increment", True, (18, 126, 144)),
]


@pytest.mark.parametrize(("hidden", "layers", "mode", "step", "delays"), CASES)
def test_stateful_equals_full_sequence(
    samples, hidden: int, layers: int, mode: str, step: bool, delays: tuple[int, ...]
) -> None:
    xs, ys = samples
    x = xs[0]
    norm = Normalisation.fit(model_features(xs[1:], mode, step, delays), ys[1:])
    arch = LstmArchitecture(
        input_size=2 + len(delays) + step,
        hidden_size=hidden,
        num_layers=layers,
        irregularity_input=mode,
        step_input=step,
        rail_delays=delays,
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(hidden)
        net = LstmNet(arch).eval()
        with torch.no_grad():  # larger weights than the default init: gates really switch
            for p in net.lstm.parameters():
                p.mul_(3.0)
    pred = StatefulPredictor(arch, net.arrays(), norm)
    y_n = norm.outputs(pred.run(x))
    full32 = run_sequences(net, norm, x, normalised=True)
    full64 = run_sequences(net, norm, x, normalised=True, dtype=torch.float64)
    assert np.abs(y_n - full32).max() < 1e-5  # the bound, float32 reference
    assert np.abs(y_n - full64).max() < 1e-10  # same weights in float64: rounding
    assert np.abs(full32).max() > 0.1  # not a trivially small response
    # compare the first 300 steps with an independent textbook LSTM on hand-made features
    feats = hand_features(x[:300], mode, step, delays)
    np.testing.assert_allclose(model_features(x[:300], mode, step, delays), feats, atol=1e-15)
    ref = textbook_lstm(net.arrays(), arch, norm.inputs(feats))
    assert np.abs(y_n[:300] - ref).max() < 1e-10


def test_trained_model_equality_and_reset(trained, synth) -> None:
    idx = synth.split["test"][0]
    x = synth.inputs[idx]
    norm = trained.normalisation
    pred = StatefulPredictor(trained.architecture, trained.arrays, norm)
    net = LstmNet.from_arrays(trained.architecture, trained.arrays)
    y1 = pred.run(x)
    full = run_sequences(net, norm, x, normalised=True)
    assert np.abs(norm.outputs(y1) - full).max() < 1e-5
    # stepping by hand, reset, and again: the same outputs; no reset: different ones
    pred.reset()
    y2 = np.array([pred.step(f, r).copy() for f, r in x])
    np.testing.assert_array_equal(y1, y2)
    y3 = pred.run(x, reset=False)
    assert np.abs(y3 - y1).max() > 0
    h, c = pred.state
    assert h.shape == c.shape == (2, trained.architecture.hidden_size)
    pred.reset()
    assert not pred.state[0].any() and not pred.state[1].any()
    np.testing.assert_array_equal(pred.run(x, reset=False), y1)


@pytest.mark.parametrize("delays", [(), (18, 126, 144)])
def test_step_allocates_nothing(trained, delays: tuple[int, ...], step_allocation) -> None:
    arch = LstmArchitecture(
        input_size=3 + len(delays), hidden_size=16, step_input=True, rail_delays=delays
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        arrays = LstmNet(arch).arrays()
    norm = Normalisation(
        np.r_[trained.normalisation.input_mean, np.zeros(len(delays)), 100.0],
        np.r_[trained.normalisation.input_std, np.ones(len(delays)), 50.0],
        trained.normalisation.output_mean,
        trained.normalisation.output_std,
    )
    pred = StatefulPredictor(arch, arrays, norm)
    rng = np.random.default_rng(0)
    pairs = [(float(a) * 1e3, float(b) * 1e-3) for a, b in rng.normal(size=(3000, 2))]
    used, base = step_allocation(pred.step, pairs)
    # the loop itself costs a few dozen bytes; one array (or view) would cost ≥ 100 bytes
    assert used <= base + 16, (used, base)
    y = pred.step(1.0, 0.0)
    assert pred.step(2.0, 0.0) is y  # one output buffer, overwritten


def test_rejects_wrong_weights(trained) -> None:
    arrays = dict(trained.arrays)
    arrays["lstm.weight_hh_l1"] = arrays["lstm.weight_hh_l1"][:, :-1]
    with pytest.raises(ValueError, match="weight_hh_l1"):
        StatefulPredictor(trained.architecture, arrays, trained.normalisation)
    arrays = dict(trained.arrays)
    del arrays["head.bias"]
    with pytest.raises(ValueError, match=r"lack the tensor 'head\.bias'"):
        StatefulPredictor(trained.architecture, arrays, trained.normalisation)


def test_increment_input_ignores_the_rail_level(trained, synth) -> None:
    x = synth.inputs[synth.split["test"][0]]
    pred = StatefulPredictor(trained.architecture, trained.arrays, trained.normalisation)
    assert trained.architecture.irregularity_input == "increment"
    shifted = x + np.array([0.0, 0.25])  # the whole rail 0.25 m higher
    np.testing.assert_allclose(pred.run(shifted), pred.run(x), rtol=0, atol=1e-9)


def test_wheelset_delays_of_the_crh380a() -> None:
    from substructures.lstm.params import wheelset_delays
    from substructures.params import VehicleParams

    v = VehicleParams()
    # 2.5 m, 17.5 m and 20 m at 250 km/h · 2 ms = 0.1389 m per step
    assert wheelset_delays(v.half_wheelbase, v.half_bogie_spacing, 250 / 3.6, 0.002) == [
        18,
        126,
        144,
    ]
