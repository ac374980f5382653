"""The training dataset's numerics: working conditions, their split, and their simulation.

A working condition is one cable temperature change ΔT and one grade of the front secondary
damper (:class:`~substructures.params.DamperLaw`) on the grid of
:class:`~substructures.params.DatasetParams`, each with its own seeded track irregularity.
:func:`simulate_conditions` runs a batch of conditions through one vectorised
:class:`~substructures.train_bridge.TrainBridgeModel` with a
:class:`~substructures.rig.damper_laws.DamperBank` in the loop, by
:func:`~substructures.train_bridge.simulate`, and returns the dataset rows of DESIGN.md's step
semantics: ``inputs[k] = [F_ss(k−1) (N), r(k) (m)]``, ``outputs[k] = [u_ss (m), a_body (m/s²),
v_body (m/s), v_bogie (m/s)]``. No I/O here: :mod:`daemon.workflows.dataset_build` writes the
folder.

Conditions are numbered temperature-major, ``i = i_T·n_grades + i_grade``; condition i draws its
irregularity with seed ``irregularity_seed_base + i``. The split is stratified by temperature
(:func:`split_conditions`), so validation and test cover the whole temperature range.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from substructures.bridge.modal import ModalBridge
from substructures.params import (
    BridgeParams,
    ContactParams,
    DahlParams,
    DamperLaw,
    DatasetParams,
    IrregularityParams,
    SimulationParams,
    TemperatureParams,
    VehicleParams,
)
from substructures.rig.damper_laws import DamperBank
from substructures.track import TrackProfile, build_profile
from substructures.train_bridge import TrainBridgeModel, simulate

__all__ = [
    "SPLIT_NAMES",
    "BatchResult",
    "Condition",
    "DatasetPhysics",
    "DeckShape",
    "Stratum",
    "condition_profile",
    "dataset_conditions",
    "deck_temperature_shape",
    "simulate_conditions",
    "split_conditions",
]

FloatArray = NDArray[np.float64]
SPLIT_NAMES: tuple[str, str, str] = ("train", "validation", "test")


@dataclass(frozen=True)
class Condition:
    """One working condition of the dataset.

    Attributes
    ----------
    index
        Position in the dataset (-), temperature-major.
    temperature_degc
        Cable temperature change ΔT (°C), negative for cooling.
    grade_index
        Position of the damper grade in ``DatasetParams.damper_grades`` (-).
    law
        The front secondary damper law of this condition.
    irregularity_seed
        Seed of the track irregularity's phases (-).
    """

    index: int
    temperature_degc: float
    grade_index: int
    law: DamperLaw
    irregularity_seed: int

    def label(self) -> str:
        """Short human name, e.g. ``ΔT +27 °C, passive 80 kN·s/m``."""
        return f"ΔT {self.temperature_degc:+g} °C, {self.law.label()}"

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (SI units; the law as its parameter model dumps it)."""
        return {
            "index": self.index,
            "temperature_degc": self.temperature_degc,
            "grade_index": self.grade_index,
            "damper_kind": self.law.kind,
            "damper_label": self.law.label(),
            "damper_law": self.law.model_dump(mode="json"),
            "irregularity_seed": self.irregularity_seed,
        }


def dataset_conditions(dataset: DatasetParams) -> list[Condition]:
    """Every condition of the grid, temperature-major (``i = i_T·n_grades + i_grade``).

    Parameters
    ----------
    dataset
        Temperatures (°C), damper grades and the irregularity seed base.

    Returns
    -------
    list of Condition
        ``dataset.n_conditions`` conditions; condition i has irregularity seed
        ``dataset.irregularity_seed_base + i``.
    """
    out: list[Condition] = []
    for t in dataset.temperatures_degc:
        for g, law in enumerate(dataset.damper_grades):
            i = len(out)
            out.append(
                Condition(
                    index=i,
                    temperature_degc=float(t),
                    grade_index=g,
                    law=law,
                    irregularity_seed=dataset.irregularity_seed_base + i,
                )
            )
    return out


def _split_counts(n: int, fractions: Sequence[float]) -> list[int]:
    """Split sizes summing to n by largest remainder; a positive fraction gets at least one
    member while n allows it (taken from the largest split)."""
    raw = np.asarray(fractions, dtype=np.float64) * n
    counts = np.floor(raw + 1e-9).astype(int)
    order = np.argsort(-(raw - counts), kind="stable")
    for j in order[: n - int(counts.sum())]:
        counts[j] += 1
    positive = np.asarray(fractions) > 0
    for j in np.flatnonzero(positive & (counts == 0)):
        donor = int(np.argmax(counts))
        if counts[donor] > 1:
            counts[donor] -= 1
            counts[j] += 1
    return [int(c) for c in counts]


class Stratum(Protocol):
    """What the split needs of a condition (a :class:`Condition`, or an imported one's
    description): its index, its temperature (the stratum) and its damper grade."""

    @property
    def index(self) -> int: ...
    @property
    def temperature_degc(self) -> float: ...
    @property
    def grade_index(self) -> int: ...


_C = TypeVar("_C", bound=Stratum)


def split_conditions(
    conditions: Sequence[_C],
    fractions: Sequence[float] = (0.6, 0.2, 0.2),
    seed: int = 7,
) -> dict[str, list[int]]:
    """Split conditions into train / validation / test, stratified by temperature.

    The split sizes follow ``fractions`` over all conditions (largest remainder, so 135 gives
    81 / 27 / 27). Test is drawn first, then validation: each spreads its members as evenly as
    possible over the temperatures (strata); within a temperature it takes the condition whose
    damper grade it holds least often so far, ties broken at random (seeded). What remains is
    train. So every split covers the temperature range (with the default grid each temperature
    has 9 / 3 / 3 conditions) and the damper grades about evenly (each grade 1 or 2 times in
    the 27 test conditions), and the split depends only on the grid, the fractions and the seed.

    Parameters
    ----------
    conditions
        The conditions (their ``index``, ``temperature_degc`` and ``grade_index`` are used:
        any :class:`Stratum`).
    fractions
        Train, validation and test fractions (-), non-negative, summing to 1.
    seed
        Seed of the random choices (-).

    Returns
    -------
    dict
        ``{"train": [...], "validation": [...], "test": [...]}``, sorted condition indices,
        disjoint, covering every condition.
    """
    if len(fractions) != 3 or any(f < 0 for f in fractions) or abs(sum(fractions) - 1) > 1e-9:
        raise ValueError("fractions must be three non-negative numbers summing to 1")
    if not conditions:
        raise ValueError("no conditions to split")
    counts = dict(zip(SPLIT_NAMES, _split_counts(len(conditions), fractions), strict=True))
    rng = np.random.default_rng(seed)
    temps = sorted({c.temperature_degc for c in conditions})
    pool: dict[float, list[_C]] = {}
    for t in temps:
        members = [c for c in conditions if c.temperature_degc == t]
        pool[t] = [members[j] for j in rng.permutation(len(members))]
    chosen: dict[str, list[int]] = {}
    for name in ("test", "validation"):
        picked: list[int] = []
        grade_uses: dict[int, int] = {}
        need = counts[name]
        while need > 0:
            open_strata = [t for t in temps if pool[t]]
            # one from every temperature still holding members, or, for the last few, from
            # the fullest temperatures (ties at random)
            tie = rng.permutation(len(open_strata))
            ranked = sorted(
                range(len(open_strata)), key=lambda j: (-len(pool[open_strata[j]]), tie[j])
            )
            take = [open_strata[j] for j in ranked[:need]]
            for t in (t for t in temps if t in take):
                members = pool[t]
                j = min(
                    range(len(members)),
                    key=lambda m: (grade_uses.get(members[m].grade_index, 0), m),
                )
                c = members.pop(j)
                grade_uses[c.grade_index] = grade_uses.get(c.grade_index, 0) + 1
                picked.append(c.index)
            need -= len(take)
        chosen[name] = sorted(picked)
    chosen["train"] = sorted(c.index for t in temps for c in pool[t])
    return {name: chosen[name] for name in SPLIT_NAMES}


@dataclass(frozen=True)
class DatasetPhysics:
    """The physics parameters a dataset is simulated with (the config's physics sections).

    Attributes
    ----------
    vehicle, bridge, contact, irregularity, temperature, damper, simulation
        As in :mod:`substructures.params`; ``temperature.delta_t`` and ``irregularity.seed``
        are replaced per condition, ``damper`` is the MR damper of the non-passive grades.
    """

    vehicle: VehicleParams
    bridge: BridgeParams
    contact: ContactParams
    irregularity: IrregularityParams
    temperature: TemperatureParams
    damper: DahlParams
    simulation: SimulationParams

    @classmethod
    def from_sections(cls, sections: Mapping[str, Any]) -> DatasetPhysics:
        """From a mapping with the config's section names (extra sections are ignored)."""
        return cls(**{name: sections[name] for name in cls.__dataclass_fields__})


def _deck_geometry(bridge: BridgeParams) -> tuple[float, float, bool]:
    """(side span (m), main span (m), whether ΔT deforms the deck) of the configured bridge."""
    if bridge.kind == "suspension":
        sp = bridge.suspension
        return sp.side_span, sp.main_span, True
    # a simply supported beam has no cable: the temperature profile does not apply
    return 0.0, bridge.simply_supported.span, False


DeckShape = tuple[FloatArray, FloatArray]
"""A deck's temperature deformation per °C: (deck positions (m), displacement (m/°C))."""


def deck_temperature_shape(physics: DatasetPhysics) -> DeckShape | None:
    """The suspension bridge FE model's deck deformation per °C of cable warming, or None.

    ``(x_deck (m from the deck start), w₁ (m/°C))`` from
    :meth:`~substructures.bridge.suspension.SuspensionBridgeModel.temperature_deck_profile`
    when the bridge is the suspension bridge and ``temperature.deck_profile`` is
    ``"fe_model"``; None otherwise (closed-form profile, or no cable).
    """
    if physics.bridge.kind != "suspension" or physics.temperature.deck_profile != "fe_model":
        return None
    from substructures.bridge.suspension import suspension_bridge

    model = suspension_bridge(physics.bridge.suspension, physics.simulation.gravity)
    return np.array(model.x_deck, dtype=np.float64), model.temperature_deck_profile(1.0)


def condition_profile(
    condition: Condition,
    physics: DatasetPhysics,
    route_length: float,
    deck_shape: DeckShape | None = None,
) -> TrackProfile:
    """The rail profile (m) of one condition over ``[0, route_length]`` (m from the route start).

    The seeded irregularity plus the deck's temperature deformation for ΔT: on the suspension
    bridge the FE model's own (``temperature.deck_profile = "fe_model"``, the default) or the
    closed form (``"closed_form"``); the simply supported beam has no cable, so ΔT leaves its
    deck alone.

    Parameters
    ----------
    condition
        ΔT (°C) and irregularity seed.
    physics
        Bridge, irregularity and temperature parameters.
    route_length
        Length of the route (m): both approaches and the bridge.
    deck_shape
        :func:`deck_temperature_shape` of ``physics`` if already computed; computed if None.
    """
    side, main, thermal = _deck_geometry(physics.bridge)
    temp = TemperatureParams.model_validate(
        {
            **physics.temperature.model_dump(),
            "delta_t": condition.temperature_degc if thermal else 0.0,
        }
    )
    shape = deck_shape if deck_shape is not None else deck_temperature_shape(physics)
    return build_profile(
        physics.irregularity,
        temp,
        route_length=route_length,
        bridge_start=physics.bridge.approach_length,
        side_span=side,
        main_span=main,
        seed=condition.irregularity_seed,
        deck_shape=shape if thermal else None,
    )


@dataclass(frozen=True)
class BatchResult:
    """A batch of simulated conditions, in the dataset's layout.

    Attributes
    ----------
    indices
        Condition indices of the rows (-), (B,).
    time
        t_k = k·Δt (s), (T,).
    inputs
        ``[F_ss(k−1) (N), r(k) (m)]``, (B, T, 2).
    outputs
        ``[u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)]``, (B, T, 4).
    """

    indices: NDArray[np.int64]
    time: FloatArray
    inputs: FloatArray
    outputs: FloatArray


def _route_length(physics: DatasetPhysics, bridge: ModalBridge | None) -> float:
    length = 0.0 if bridge is None else float(bridge.length)
    return 2.0 * physics.bridge.approach_length + length


def simulate_conditions(
    conditions: Sequence[Condition],
    physics: DatasetPhysics,
    bridge: ModalBridge | None,
    *,
    deck_shape: DeckShape | None = None,
    progress: Callable[[int], None] | None = None,
    progress_every: int = 250,
) -> BatchResult:
    """Simulate a batch of conditions together, the front damper of each in the loop.

    One :class:`TrainBridgeModel` holds the whole batch (one profile per condition) and one
    :class:`DamperBank` the batch's front dampers; :func:`simulate` runs the car over the route
    (approach, bridge, approach) at ``physics.simulation``'s speed and output rate.

    Parameters
    ----------
    conditions
        The batch, at least one condition.
    physics
        Vehicle, bridge selection and approach length (m), contact, irregularity, temperature
        coefficient (m/°C), MR damper and time-stepping parameters.
    bridge
        The bridge's modes (``build_bridge(physics.bridge)``), built once by the caller and
        shared by every batch; None runs on rigid ground (the two approaches only).
    deck_shape
        :func:`deck_temperature_shape` of ``physics``, computed once by the caller and shared
        by every batch (so every batch uses the same bits); computed here if None.
    progress
        Called with the number of output steps just completed (-), every ``progress_every``
        steps and once at the end (a progress bar's hook; no I/O here).
    progress_every
        Steps between progress calls (-).

    Returns
    -------
    BatchResult
        Rows in the order of ``conditions``.
    """
    if not conditions:
        raise ValueError("need at least one condition")
    if progress_every < 1:
        raise ValueError("progress_every must be at least 1")
    route = _route_length(physics, bridge)
    shape = deck_shape if deck_shape is not None else deck_temperature_shape(physics)
    profiles = [condition_profile(c, physics, route, shape) for c in conditions]
    model = TrainBridgeModel(
        physics.vehicle,
        bridge,
        physics.contact,
        physics.simulation,
        profiles,
        approach_length=physics.bridge.approach_length,
    )
    bank = DamperBank([c.law for c in conditions], physics.damper, physics.simulation.dt)
    if progress is None:
        damper = bank.force
    else:
        done = [0]

        def damper(u: FloatArray, vb: FloatArray, vg: FloatArray) -> FloatArray:
            done[0] += 1
            if done[0] % progress_every == 0:
                progress(progress_every)
            return bank.force(u, vb, vg)

    result = simulate(model, damper, record_contact=False)
    if progress is not None:
        rest = model.n_steps - (model.n_steps // progress_every) * progress_every
        if rest:
            progress(rest)
    return BatchResult(
        indices=np.array([c.index for c in conditions], dtype=np.int64),
        time=result.time,
        inputs=result.inputs,
        outputs=result.outputs,
    )
