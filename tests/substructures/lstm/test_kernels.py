"""The compiled step kernels against plain NumPy written out step by step, and their contract:
run() is repeated step(), reset starts over, the arrays are made once."""

from __future__ import annotations

import numpy as np
import pytest

from substructures.features import model_features
from substructures.lstm.architecture import LstmArchitecture
from substructures.lstm.kernels import mat_t_vec
from substructures.lstm.linear_path import LinearPath, default_poles
from substructures.lstm.normalisation import Normalisation
from substructures.lstm.predictor import StatefulPredictor

DT = 0.002


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


class ReferenceStep:
    """The predictor's step in plain NumPy, from the raw tensors (torch's gate order i, f, g, o),
    normalising the features and de-normalising the outputs explicitly, the linear path's
    states complex."""

    def __init__(self, arch: LstmArchitecture, arrays: dict, norm: Normalisation) -> None:
        self.arch, self.a, self.norm = arch, arrays, norm
        self.path = LinearPath.from_arrays(arrays) if arch.has_linear_path else None
        self.h = [np.zeros(arch.hidden_size) for _ in range(arch.num_layers)]
        self.c = [np.zeros(arch.hidden_size) for _ in range(arch.num_layers)]
        if self.path is not None:
            self.s = np.zeros((self.path.poles.size, arch.n_linear_inputs), dtype=complex)
        self.k = 0

    def step(self, x_raw: np.ndarray) -> np.ndarray:
        a, arch = self.a, self.arch
        inp = (x_raw - self.norm.input_mean) / self.norm.input_std
        for layer in range(arch.num_layers):
            z = (
                a[f"lstm.weight_ih_l{layer}"] @ inp
                + a[f"lstm.weight_hh_l{layer}"] @ self.h[layer]
                + a[f"lstm.bias_ih_l{layer}"]
                + a[f"lstm.bias_hh_l{layer}"]
            )
            i, f, g, o = np.split(z, 4)
            self.c[layer] = _sigmoid(f) * self.c[layer] + _sigmoid(i) * np.tanh(g)
            self.h[layer] = _sigmoid(o) * np.tanh(self.c[layer])
            inp = self.h[layer]
        y = (a["head.weight"] @ inp + a["head.bias"]) * self.norm.output_std
        y = y + self.norm.output_mean
        if self.path is not None:
            x = x_raw[: arch.n_linear_inputs]
            self.s = self.path.poles[:, None] * self.s + x[None, :]
            phi = np.concatenate([x, self.s.real.ravel(), self.s.imag.ravel()])
            t = self.path.template
            y = y + phi @ self.path.weight + t[min(self.k, len(t) - 1)]
        self.k += 1
        return y


def _model(arch: LstmArchitecture, seed: int) -> tuple[dict, Normalisation]:
    """Random float64 weights large enough that the gates switch, a random linear path."""
    rng = np.random.default_rng(seed)
    arrays = {
        k: rng.normal(scale=0.6, size=shape)
        for k, shape in arch.tensor_shapes().items()
        if not k.startswith("linear.")
    }
    if arch.has_linear_path:
        poles = default_poles(DT, (0.5, 25.0, 6), (0.05, 0.5))
        rows = arch.n_linear_inputs * (1 + 2 * poles.size)
        path = LinearPath(
            poles, rng.normal(scale=1e-3, size=(rows, arch.output_size)), rng.normal(size=(40, 4))
        )
        arrays.update(path.to_arrays())
    n = arch.input_size
    norm = Normalisation(
        rng.normal(size=n), rng.uniform(0.5, 2.0, n), rng.normal(size=4), rng.uniform(0.1, 3, 4)
    )
    return arrays, norm


def _inputs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = 3.0 * np.sin(np.arange(n) / 17.0) + rng.normal(size=n)
    r = np.cumsum(rng.normal(scale=0.4, size=n)) + 1.0
    return np.stack([f, r], axis=1)


ARCHS = [
    LstmArchitecture(input_size=2, hidden_size=5, num_layers=1),
    LstmArchitecture(
        input_size=6, hidden_size=3, num_layers=3, step_input=True, rail_delays=(2, 7, 9)
    ),
    LstmArchitecture(
        input_size=3, hidden_size=12, num_layers=2, irregularity_input="level", rail_delays=(4,)
    ),
    LstmArchitecture(
        input_size=6,
        hidden_size=16,
        num_layers=2,
        step_input=True,
        rail_delays=(3, 11, 13),
        linear_poles=12,
        linear_template_steps=40,
    ),
]


@pytest.mark.parametrize("arch", ARCHS, ids=lambda a: f"{a.num_layers}x{a.hidden_size}")
def test_step_equals_plain_numpy(arch: LstmArchitecture) -> None:
    arrays, norm = _model(arch, seed=arch.hidden_size)
    x = _inputs(300, seed=1)  # past the linear path's 40-step template too
    feats = model_features(x, arch.irregularity_input, arch.step_input, arch.rail_delays)
    ref = ReferenceStep(arch, arrays, norm)
    pred = StatefulPredictor(arch, arrays, norm)
    want = np.array([ref.step(row) for row in feats])
    got = np.array([pred.step(f, r).copy() for f, r in x])
    assert np.abs(want).max() > 0.5  # a response, not zeros
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
    h, c = pred.state
    np.testing.assert_allclose(h, np.array(ref.h), rtol=0, atol=1e-13)
    np.testing.assert_allclose(c, np.array(ref.c), rtol=0, atol=1e-13)


@pytest.mark.parametrize("arch", ARCHS[1:], ids=lambda a: f"{a.num_layers}x{a.hidden_size}")
def test_run_is_repeated_step_and_reset_starts_over(arch: LstmArchitecture) -> None:
    arrays, norm = _model(arch, seed=7)
    x = _inputs(200, seed=2)
    pred = StatefulPredictor(arch, arrays, norm)
    stepped = np.array([pred.step(f, r).copy() for f, r in x])
    run = pred.run(x)  # resets first
    np.testing.assert_array_equal(run, stepped)
    cont = pred.run(x, reset=False)  # carries the state on: not the same outputs
    assert np.abs(cont - run).max() > 1e-6
    pred.reset()
    assert not pred.state[0].any() and not pred.state[1].any()
    np.testing.assert_array_equal(np.array([pred.step(f, r).copy() for f, r in x]), stepped)
    # integer inputs are taken as floats, with the same result
    pred.reset()
    np.testing.assert_array_equal(pred.step(3, 1).copy(), pred.run(np.array([[3.0, 1.0]]))[0])


def test_a_new_predictor_starts_from_rest() -> None:
    """The kernel is compiled by a first step when a predictor is made; it leaves no state."""
    arch = ARCHS[3]
    arrays, norm = _model(arch, seed=3)
    x = _inputs(50, seed=4)
    fresh = StatefulPredictor(arch, arrays, norm).run(x, reset=False)
    np.testing.assert_array_equal(fresh, StatefulPredictor(arch, arrays, norm).run(x))


@pytest.mark.parametrize("n", [0, 1, 3, 4, 9, 70])
def test_mat_t_vec_adds_in_input_order(n: int) -> None:
    rng = np.random.default_rng(n)
    w = rng.normal(size=(max(n, 1) + 2, 13))  # rows past n are not read
    x = rng.normal(size=n + 5)
    out = np.full(13, np.nan)
    mat_t_vec(w, n, x, 5, out)
    plain = np.zeros(13)
    for j in range(n):  # the sums in the plain loop's order: the same bits
        plain = plain + w[j] * x[5 + j]
    np.testing.assert_array_equal(out, plain)
