"""Hyper-parameters of the LSTM substructure and its training (config section ``[lstm]``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from substructures.arx import ArxParams
from substructures.params import Params

__all__ = ["LstmParams", "wheelset_delays"]

PosInt = Annotated[int, Field(ge=1, le=1_000_000)]
PositiveFloat = Annotated[float, Field(gt=0)]


class LstmParams(Params):
    """Architecture, training and inference settings of the LSTM numerical substructure.

    Training runs truncated back-propagation through time (``sequence_mode = "tbptt"``): each
    mini-batch of whole training sequences is walked from t = 0 in chunks of ``chunk_length``
    steps, the LSTM state carried (detached) from chunk to chunk, one optimiser step per chunk.
    That is exactly the situation of the real-time predictor, which starts from zero state at
    the start of a test and runs over the whole crossing. ``"windows"`` instead trains on
    random windows of ``warmup_steps + chunk_length`` steps from zero state, the loss counted
    after the warm-up (the alternative that was compared; see the training module).
    """

    hidden_size: Annotated[int, Field(ge=1, le=1024)] = Field(
        64, description="LSTM units per layer (-)"
    )
    num_layers: Annotated[int, Field(ge=1, le=8)] = Field(2, description="stacked LSTM layers (-)")
    dropout: Annotated[float, Field(ge=0, lt=1)] = Field(
        0.0, description="dropout between LSTM layers, training only (-)"
    )
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = Field(
        0, description="seed of the initial weights and the batch order (-)"
    )
    max_epochs: PosInt = Field(
        50,
        description=(
            "most passes over the training split (-); with the linear path the LSTM learns a "
            "small residual and 50 are enough (the bundled model: best epoch 43 of 50)"
        ),
    )
    learning_rate: Annotated[float, Field(gt=0, le=1)] = Field(
        3e-3, description="Adam's initial learning rate (-)"
    )
    min_learning_rate: Annotated[float, Field(gt=0)] = Field(
        2e-5, description="the plateau schedule never goes below this (-)"
    )
    lr_factor: Annotated[float, Field(gt=0, lt=1)] = Field(
        0.5, description="learning-rate factor on a validation plateau (-)"
    )
    lr_patience: Annotated[int, Field(ge=0, le=100_000)] = Field(
        6, description="epochs without validation improvement before the rate drops (-)"
    )
    early_stopping_patience: PosInt = Field(
        25, description="epochs without validation improvement before training stops (-)"
    )
    batch_size: PosInt = Field(4, description="training sequences per mini-batch (-)")
    sequence_mode: Literal["tbptt", "windows"] = Field(
        "tbptt", description="truncated BPTT with carried state, or random warm-up windows"
    )
    chunk_length: Annotated[int, Field(ge=2, le=1_000_000)] = Field(
        250, description="steps per TBPTT chunk / per loss window (steps of the dataset's dt)"
    )
    warmup_steps: Annotated[int, Field(ge=0, le=1_000_000)] = Field(
        500, description="windows mode: steps run from zero state before the loss counts (steps)"
    )
    grad_clip: Annotated[float, Field(gt=0)] = Field(
        1.0, description="gradient-norm clipping threshold (-)"
    )
    weight_decay: Annotated[float, Field(ge=0)] = Field(0.0, description="Adam weight decay (-)")
    output_weights: tuple[float, float, float, float] = Field(
        (1.0, 1.0, 1.0, 1.0),
        description="loss weight of u_ss, a_body, v_body, v_bogie (normalised units, -)",
    )
    threads: Annotated[int, Field(ge=1, le=1024)] | None = Field(
        None, description="CPU threads for torch while training (None: torch's default)"
    )
    irregularity_input: Literal["increment", "level"] = Field(
        "increment",
        description=(
            "what the network sees of r: 'increment' r(k) − r(k−1) (the response does not "
            "change when the rail is shifted by a constant, and the 0.6 m temperature profile "
            "no longer swamps the mm irregularity), or 'level' r(k) as the seed"
        ),
    )
    step_input: bool = Field(
        True,
        description=(
            "also give the network the step index k since the start of the crossing: the "
            "car's position on the route at the dataset's one speed, on which the bridge's "
            "deflection under the car (carried by no input) depends"
        ),
    )
    rail_delays: Literal["auto"] | list[Annotated[int, Field(ge=1, le=10_000)]] = Field(
        "auto",
        description=(
            "steps behind the front wheelset at which the network also sees r's feature: the "
            "other wheelsets, which ride on the same rail later; 'auto': from the vehicle's "
            "wheelbase and bogie spacing and the dataset's speed and dt (CRH380A at 250 km/h: "
            "18, 126, 144); [] for none"
        ),
    )
    linear_path: bool = Field(
        True,
        description=(
            "beside the LSTM, a linear state-space path (a fixed pole grid, weights and a route "
            "template fitted by least squares on the training split); the LSTM learns its "
            "residual, the outputs are the sum"
        ),
    )
    linear_frequencies_hz: tuple[
        PositiveFloat, PositiveFloat, Annotated[int, Field(ge=1, le=500)]
    ] = Field(
        (0.1, 30.0, 16),
        description="linear path poles: lowest and highest frequency (Hz), how many (log-spaced)",
    )
    linear_damping: list[Annotated[float, Field(gt=0, lt=1)]] = Field(
        [0.05, 0.2, 0.6], min_length=1, description="linear path pole grid: damping ratios (-)"
    )
    linear_ridge: Annotated[float, Field(ge=0)] = Field(
        1e-9, description="linear path: ridge factor, relative to the mean of the normal matrix (-)"
    )
    window: Annotated[int, Field(ge=1, le=100_000)] = Field(
        260, description="windowed mode (the seed's): past inputs re-run per step (steps)"
    )
    baseline: ArxParams = ArxParams()

    @model_validator(mode="after")
    def _check(self) -> LstmParams:
        if self.min_learning_rate > self.learning_rate:
            raise ValueError("min_learning_rate must not exceed learning_rate")
        if any(w < 0 for w in self.output_weights) or sum(self.output_weights) <= 0:
            raise ValueError("output_weights must be non-negative with a positive sum")
        if self.linear_frequencies_hz[0] >= self.linear_frequencies_hz[1]:
            raise ValueError("linear_frequencies_hz: the lowest must be below the highest")
        return self


def wheelset_delays(
    half_wheelbase: float, half_bogie_spacing: float, speed: float, dt: float
) -> list[int]:
    """Steps after which each wheelset behind the front one reaches the front one's rail point.

    Parameters
    ----------
    half_wheelbase : float
        L_t (m).
    half_bogie_spacing : float
        L_c (m).
    speed : float
        Train speed (m/s).
    dt : float
        Step (s).

    Returns
    -------
    list of int
        Rounded steps for the offsets 2·L_t, 2·L_c and 2·L_c + 2·L_t (m), sorted.
    """
    if speed <= 0 or dt <= 0:
        raise ValueError("speed and dt must be positive")
    step = speed * dt
    offsets = (
        2 * half_wheelbase,
        2 * half_bogie_spacing,
        2 * half_bogie_spacing + 2 * half_wheelbase,
    )
    return sorted({max(1, round(o / step)) for o in offsets})
