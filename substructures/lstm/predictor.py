"""The real-time LSTM step: O(1) per step, one compiled kernel, no allocation per step.

:class:`StatefulPredictor` keeps each layer's (h, c) between calls and evaluates one LSTM step
per loop step with the trained weights, so its outputs equal the full-sequence forward pass
over the same inputs (to float rounding). The step is one call of the compiled kernel
:func:`~substructures.lstm.kernels.predictor_step` on arrays made here once:

- the kernel forms the network's features itself (Δr, the delayed Δr of the other wheelsets,
  the step index), as :func:`substructures.features.model_features` does over a sequence
  (the arrays of a :class:`~substructures.lstm.feature_step.FeatureStepper`);
- the input normalisation is folded into layer 0's input weights and bias, the output
  de-normalisation into the head, so ``step`` takes and returns SI units directly;
- gates are reordered (i, f, o, g) and each layer's weights [W_ih, W_hh] transposed at
  load, so the three sigmoid gates are one contiguous block and the matrix–vector product
  runs over the columns of the transposed matrix;
- one float64 buffer holds ``[x, h_0, h_1, ..., h_{L−1}]``, so layer l's concatenated input
  ``[x_l, h_l]`` is a fixed contiguous slice of it;
- with a linear path (:mod:`substructures.lstm.linear_path`), the kernel steps it on the same
  raw features (the arrays of a :class:`~substructures.lstm.linear_path.LinearPathStepper`)
  and adds its output to the head's.

The kernel is compiled (or loaded from numba's cache, :mod:`substructures.compiled`) when the
first predictor of a process is made, so that no step of a run is a compile.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from substructures.lstm.architecture import LstmArchitecture
from substructures.lstm.feature_step import FeatureStepper
from substructures.lstm.kernels import predictor_run, predictor_step
from substructures.lstm.linear_path import LinearPath, LinearPathStepper
from substructures.lstm.normalisation import Normalisation

__all__ = ["StatefulPredictor"]


def _gate_order(h: int) -> np.ndarray:
    """Row permutation torch (i, f, g, o) → (i, f, o, g)."""
    return np.concatenate([np.arange(0, 2 * h), np.arange(3 * h, 4 * h), np.arange(2 * h, 3 * h)])


class StatefulPredictor:
    """One LSTM step per call, carrying (h, c) between calls.

    Parameters
    ----------
    architecture : LstmArchitecture
        Sizes of the trained network.
    arrays : mapping of str to ndarray
        Its weights, named and shaped as :meth:`LstmArchitecture.tensor_shapes` says.
    normalisation : Normalisation
        The training split's normalisation (inputs and outputs).

    Examples
    --------
    >>> pred = StatefulPredictor(arch, arrays, norm)      # doctest: +SKIP
    >>> y = pred.step(f_ss_prev, r_k)                      # doctest: +SKIP
    >>> u_ss = float(y[0])                                 # doctest: +SKIP
    """

    def __init__(
        self,
        architecture: LstmArchitecture,
        arrays: Mapping[str, np.ndarray],
        normalisation: Normalisation,
    ) -> None:
        arch = architecture
        shapes = arch.tensor_shapes()
        for name, shape in shapes.items():
            if name not in arrays:
                raise ValueError(f"weights lack the tensor {name!r}")
            if tuple(np.shape(arrays[name])) != shape:
                raise ValueError(
                    f"tensor {name!r} has shape {tuple(np.shape(arrays[name]))}; "
                    f"the architecture needs {shape}"
                )
        if normalisation.n_inputs != arch.input_size or normalisation.n_outputs != arch.output_size:
            raise ValueError("normalisation and architecture differ in feature counts")
        self.architecture = arch
        self.normalisation = normalisation
        h, n_layers, n_x = arch.hidden_size, arch.num_layers, arch.input_size
        order = _gate_order(h)

        self._z = np.zeros(n_x + n_layers * h)  # [x, h_0, ..., h_{L-1}]
        self._c = np.zeros((n_layers, h))
        self._gates = np.zeros(4 * h)
        # layer l's weights transposed, rows [x_l, h_l]; layer 0's input may be wider than H
        self._weight = np.zeros((n_layers, max(n_x, h) + h, 4 * h))
        self._bias = np.zeros((n_layers, 4 * h))
        for layer in range(n_layers):
            n_in = n_x if layer == 0 else h
            w_ih = np.asarray(arrays[f"lstm.weight_ih_l{layer}"], dtype=np.float64)
            w_hh = np.asarray(arrays[f"lstm.weight_hh_l{layer}"], dtype=np.float64)
            b = np.asarray(arrays[f"lstm.bias_ih_l{layer}"], dtype=np.float64) + np.asarray(
                arrays[f"lstm.bias_hh_l{layer}"], dtype=np.float64
            )
            if layer == 0:  # fold x_n = (x − mean)/std into the input weights
                b = b - w_ih @ (normalisation.input_mean / normalisation.input_std)
                w_ih = w_ih / normalisation.input_std[None, :]
            w = np.concatenate([w_ih, w_hh], axis=1)[order]
            self._weight[layer, : n_in + h] = w.T
            self._bias[layer] = b[order]
        w_head = np.asarray(arrays["head.weight"], dtype=np.float64)
        b_head = np.asarray(arrays["head.bias"], dtype=np.float64)
        std, mean = normalisation.output_std, normalisation.output_mean
        self._head = np.ascontiguousarray(
            np.vstack([(w_head * std[:, None]).T, b_head * std + mean])
        )
        self._y = np.zeros(arch.output_size)
        self._features = FeatureStepper(arch, self._z[:n_x])
        self._linear: LinearPathStepper | None = None
        n_out = arch.output_size
        if arch.has_linear_path:
            lin = LinearPathStepper(LinearPath.from_arrays(arrays), self._z[: arch.n_linear_inputs])
            self._linear = lin
            lin_args = (lin.poles, lin.weight, lin.template, lin.phi, lin.row, lin.y)
        else:  # no poles: the kernel skips the path
            lin_args = (
                np.zeros((0, 2)), np.zeros((0, n_out)), np.zeros((1, n_out)), np.zeros(0),
                np.zeros(1, dtype=np.int64), np.zeros(n_out),
            )  # fmt: skip
        f = self._features
        self._u = np.zeros(2)  # [F_ss(k−1), r(k)] of the step
        # the kernels' arrays after their inputs, in one tuple: a call unpacks it without a copy
        self._arrays = (
            f.delays, f.ring, f.istate, f.fstate, self._weight, self._bias, self._z, self._c,
            self._gates, self._head, *lin_args, self._y,
        )  # fmt: skip
        self._step_args = (self._u, *self._arrays)
        # compile the step's kernel (or load it from numba's cache) now: a first step in a
        # real-time loop must not be a compile
        self.step(0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        """Zero the state (h, c) of every layer: the start of a new test."""
        self._z.fill(0.0)
        self._c.fill(0.0)
        self._features.reset()
        if self._linear is not None:
            self._linear.reset()

    def step(self, f_ss: float, irregularity: float) -> np.ndarray:
        """Advance one step: inputs of step k → y(k).

        Parameters
        ----------
        f_ss : float
            F_ss(k−1) (N), the damper force held over the step.
        irregularity : float
            r(k) (m), the irregularity under the front wheelset at t_k.

        Returns
        -------
        ndarray, shape (4,)
            ``[u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)]``. This is the
            predictor's own buffer, overwritten by the next call: copy it to keep it.
        """
        u = self._u
        u[0] = f_ss
        u[1] = irregularity
        predictor_step(*self._step_args)
        return self._y

    def run(self, inputs: np.ndarray, *, reset: bool = True) -> np.ndarray:
        """Step over a whole sequence (n_steps, 2), SI units; returns (n_steps, 4), SI units.

        The same kernel as :meth:`step`, called in a compiled loop: the outputs equal those of
        repeated :meth:`step` calls bit for bit.
        """
        u = np.ascontiguousarray(inputs, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != 2:
            raise ValueError("inputs must be (n_steps, 2): [F_ss(k−1), r(k)]")
        if reset:
            self.reset()
        out = np.empty((u.shape[0], self.architecture.output_size))
        predictor_run(u, out, *self._arrays)
        return out

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (h, c), each (num_layers, hidden_size)."""
        arch = self.architecture
        n_x, h = arch.input_size, arch.hidden_size
        return self._z[n_x:].reshape(arch.num_layers, h).copy(), self._c.copy()
