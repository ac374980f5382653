"""Step-by-step form of :func:`substructures.features.model_features`, allocation-free.

The real-time predictors receive the interface inputs ``[F_ss(k−1), r(k)]`` one step at a
time and must form the network's features exactly as training formed them over whole
sequences: the irregularity as Δr(k) (or r(k)), the same quantity ``d`` steps earlier for
each rail delay (the other wheelsets, 0 — or r(0) for the level — before the start), and the
step index k.

The step is the compiled kernel :func:`~substructures.lstm.kernels.feature_step`;
:class:`FeatureStepper` holds its arrays. The stateful predictor's kernel calls the same
kernel inside its own step with a stepper's arrays.
"""

from __future__ import annotations

import numpy as np

from substructures.lstm.architecture import LstmArchitecture
from substructures.lstm.kernels import (
    I_INCREMENT,
    I_POS,
    I_STARTED,
    I_STEP_SLOT,
    feature_step,
)

__all__ = ["FeatureStepper"]


class FeatureStepper:
    """Forms one step's raw (un-normalised) feature vector into a caller's buffer.

    Parameters
    ----------
    architecture : LstmArchitecture
        Says which features (``irregularity_input``, ``rail_delays``, ``step_input``).
    out : ndarray, float64, shape (architecture.input_size,)
        Where :meth:`step` writes; a view the caller keeps (e.g. part of a larger buffer).
    """

    def __init__(self, architecture: LstmArchitecture, out: np.ndarray) -> None:
        if out.shape != (architecture.input_size,) or out.dtype != np.float64:
            raise ValueError(f"feature buffer must be float64, shape ({architecture.input_size},)")
        self.out = out
        delays = tuple(architecture.rail_delays)
        self.delays = np.array(delays, dtype=np.int64)
        """Rail delays (steps)."""
        self.ring = np.zeros((max(delays) + 1) if delays else 1)
        """The irregularity feature of the last ``max(delays) + 1`` steps."""
        self.istate = np.zeros(4, dtype=np.int64)
        """Integer state (:data:`~substructures.lstm.kernels.I_INCREMENT` …)."""
        self.istate[I_INCREMENT] = architecture.irregularity_input == "increment"
        self.istate[I_STEP_SLOT] = 2 + len(delays) if architecture.step_input else -1
        self.fstate = np.zeros(2)
        """Float state: r(k−1) (m), the step index k."""
        self.reset()

    def reset(self) -> None:
        """Start a new test: no previous r, empty history, step 0."""
        self.ring.fill(0.0)
        self.istate[I_STARTED] = 0
        self.istate[I_POS] = 0
        self.fstate.fill(0.0)

    def step(self, f_ss: float, irregularity: float) -> None:
        """Write the features of the step with inputs F_ss(k−1) (N) and r(k) (m)."""
        feature_step(
            float(f_ss), float(irregularity), self.delays, self.ring, self.istate, self.fstate,
            self.out,
        )  # fmt: skip
