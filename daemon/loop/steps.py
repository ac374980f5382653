"""The per-step numerics of the numerical and controller nodes, built from a configuration.

No I/O. Each node process wraps one of these around its transport, and :mod:`daemon.loop.chain`
strings them together with a rig backend in one process (the offline twin of a run, and the
monolithic reference). Per step k (DESIGN.md, "Step semantics"):

- :class:`NumericalStep`: ``y(k) = backend.step(F_ss(k−1))`` and ``r(k)``;
- :class:`ControllerStep`: ``u_c(k) = compensator.command(u_ss, v_body − v_bogie)``, the
  compensator (``controller.compensator``: the ATS or the AMB) adapted on the rig's measured x_m
  up to k−1.

The rig (actuator, damper, load cell) is a backend of :mod:`daemon.rig`, the ``virtual`` one a
simulation of both (:class:`~substructures.rig.simulated.SimulatedRig`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.loop.opensees import OpenSeesBackend
    from substructures.controller.amb import Amb
    from substructures.controller.ats import Ats

__all__ = [
    "ControllerStep",
    "ControllerValues",
    "LstmBackend",
    "NumericalBackend",
    "NumericalStep",
    "PhysicsBackend",
    "numerical_backend",
    "opensees_excitation",
    "route_steps",
    "trained_on_opensees",
]


class NumericalBackend(Protocol):
    """A numerical substructure stepped once per loop step (DESIGN.md, "Step semantics")."""

    dt: float
    """Step (s)."""
    n_steps: int
    """Steps the route allows from reset (-)."""

    def reset(self) -> None:
        """Back to t = −dt: at rest at the start of the route."""

    def step(self, k: int, f_ss: float) -> tuple[float, float, float, float]:
        """Step k with F_ss(k−1) (N) held: y(k) = (u_ss (m), a_body (m/s²), v_body, v_bogie (m/s)).

        Steps come in order from reset: k = 0, 1, 2, ….
        """

    def irregularity(self, k: int) -> float:
        """r(k) (m): the rail profile under the front wheelset at t_k."""


def _loop_condition_profile(cfg: RthsConfig, bridge_length: float) -> object:
    """The run's rail profile: the configured irregularity seed and cable ΔT (as the dataset)."""
    from substructures.dataset import Condition, DatasetPhysics, condition_profile

    physics = DatasetPhysics.from_sections(
        {n: getattr(cfg, n) for n in DatasetPhysics.__dataclass_fields__}
    )
    cond = Condition(
        index=0,
        temperature_degc=cfg.temperature.delta_t,
        grade_index=0,
        law=cfg.rig.law,
        irregularity_seed=cfg.irregularity.seed,
    )
    return condition_profile(cond, physics, 2.0 * cfg.bridge.approach_length + bridge_length)


class PhysicsBackend:
    """The train–bridge physics model (one condition) stepped in the loop.

    Parameters
    ----------
    cfg
        Vehicle, bridge, contact, irregularity, temperature and simulation sections.
    bridge
        The bridge's modes, if already built (the eigen-analysis takes seconds); built from
        ``cfg.bridge`` if None.
    """

    def __init__(self, cfg: RthsConfig, bridge: object | None = None) -> None:
        from substructures.bridge.build import build_bridge
        from substructures.train_bridge import TrainBridgeModel

        modal = build_bridge(cfg.bridge, cfg.simulation.gravity) if bridge is None else bridge
        profile = _loop_condition_profile(cfg, float(modal.length))  # type: ignore[attr-defined]
        self.model = TrainBridgeModel(
            cfg.vehicle,
            modal,  # type: ignore[arg-type]
            cfg.contact,
            cfg.simulation,
            [profile],  # type: ignore[list-item]
            approach_length=cfg.bridge.approach_length,
            block_steps=1,
        )
        self.bridge = modal
        self.dt = self.model.dt
        self.n_steps = self.model.n_steps
        self._r = np.array([self.model.irregularity_front(k)[0] for k in range(self.n_steps)])
        self._f = np.zeros(1)

    def reset(self) -> None:
        self.model.reset()

    def step(self, k: int, f_ss: float) -> tuple[float, float, float, float]:
        self._f[0] = f_ss
        u, a, vb, vg = self.model.step(self._f)[0].tolist()
        return u, a, vb, vg

    def irregularity(self, k: int) -> float:
        return float(self._r[k])


class LstmBackend:
    """The trained LSTM (stateful NumPy predictor) with the run's rail profile as its input r(k).

    r(k) is the profile at the front wheelset's track position at t_k, exactly as the physics
    model places it (:meth:`TrainBridgeModel.front_position`): ``s = L_axles + v·dt·(k+1)``
    from the start of the route.
    """

    def __init__(self, cfg: RthsConfig) -> None:
        from daemon.store.model import (
            bundled_models_text,
            load_model,
            resolve_model_path,
            trained_physics_mismatch,
        )
        from substructures.vehicle import Vehicle

        self.dt = cfg.simulation.dt
        path = resolve_model_path(cfg.numerical.model, self.dt)
        self.artifact = load_model(path)
        self.predictor = self.artifact.predictor()
        if abs(self.artifact.dt - self.dt) > 1e-12:
            raise ValueError(
                f"model {path} was trained at dt = {self.artifact.dt:g} s, the loop steps at "
                f"dt = {self.dt:g} s (simulation.output_rate_hz = "
                f"{cfg.simulation.output_rate_hz:g}); the bundled models: {bundled_models_text()}"
            )
        if trained_on_opensees(self.artifact.meta):
            # the surrogate of an OpenSees model: its input r(k) is that model's ground motion
            self.n_steps, self._r = opensees_excitation(cfg, path)
            return
        if cfg.numerical.opensees.model_file is not None:
            raise ValueError(
                f"model {path} was trained on the train-bridge model, not on an OpenSees model: "
                "numerical.opensees.model_file has no meaning for it (remove it, or name the "
                "OpenSees model's surrogate in numerical.model)"
            )
        wrong = trained_physics_mismatch(self.artifact.meta, cfg.model_dump(mode="json"))
        if wrong and not cfg.numerical.outside_training:
            raise ValueError(
                f"model {path} was trained for another train or bridge ({'; '.join(wrong)}): "
                "train one for this configuration or set numerical.backend = 'physics'"
            )
        bridge_length = _deck_length(cfg)
        route = 2.0 * cfg.bridge.approach_length + bridge_length
        s_start = Vehicle(cfg.vehicle).length_over_axles
        v = cfg.simulation.speed
        self.n_steps = int(np.floor((route - s_start) / (v * self.dt) + 1e-9))
        profile = _loop_condition_profile(cfg, bridge_length)
        s = s_start + v * self.dt * (np.arange(self.n_steps) + 1.0)
        self._r = np.asarray(profile(s), dtype=np.float64)  # type: ignore[operator]

    def reset(self) -> None:
        self.predictor.reset()

    def step(self, k: int, f_ss: float) -> tuple[float, float, float, float]:
        u, a, vb, vg = self.predictor.step(f_ss, float(self._r[k])).tolist()
        return u, a, vb, vg

    def irregularity(self, k: int) -> float:
        return float(self._r[k])


def trained_on_opensees(meta: dict) -> bool:
    """Whether a model's dataset was an OpenSees model's (``rths dataset build`` with
    ``numerical.backend = "opensees"``), by the build configuration its model.json records."""
    config = (meta.get("dataset") or {}).get("config") or {}
    return bool((config.get("numerical") or {}).get("backend") == "opensees")


def opensees_excitation(cfg: RthsConfig, model: object) -> tuple[int, np.ndarray]:
    """(steps, r(k)) of the OpenSees model ``cfg.numerical.opensees`` names: its ground
    displacement, the input of its LSTM surrogate ``model``. The model is built once and wiped.

    Raises
    ------
    ValueError
        No OpenSees model is named.
    """
    from daemon.loop.opensees import OpenSeesBackend

    if cfg.numerical.opensees.model_file is None:
        raise ValueError(
            f"model {model} is the surrogate of an OpenSees model: name that model in "
            "[numerical.opensees] (model_file, options), its ground motion is the surrogate's "
            "input r(k)"
        )
    num = cfg.numerical.model_copy(update={"backend": "opensees"})
    ose = OpenSeesBackend(cfg.model_copy(update={"numerical": num}))
    try:
        r = np.array([ose.irregularity(k) for k in range(ose.n_steps)])
    finally:
        ose.close()
    return ose.n_steps, r


def _deck_length(cfg: RthsConfig) -> float:
    """Length of the configured bridge's deck (m), from its parameters (no eigen-analysis)."""
    if cfg.bridge.kind == "suspension":
        sp = cfg.bridge.suspension
        return 2.0 * sp.side_span + sp.main_span
    return cfg.bridge.simply_supported.span


def route_steps(cfg: RthsConfig) -> int:
    """Steps from the start to the end of the route (-), as the physics model counts them."""
    from substructures.vehicle import Vehicle

    route = 2.0 * cfg.bridge.approach_length + _deck_length(cfg)
    s_start = Vehicle(cfg.vehicle).length_over_axles
    return int(np.floor((route - s_start) / (cfg.simulation.speed * cfg.simulation.dt) + 1e-9))


def numerical_backend(cfg: RthsConfig) -> PhysicsBackend | LstmBackend | OpenSeesBackend:
    """The backend ``cfg.numerical.backend`` names.

    Raises
    ------
    ValueError
        ``"site"``: its numerical substructure is an OpenSees client, which only a run of
        ``rths site`` has (no offline twin).
    """
    if cfg.numerical.backend == "site":
        raise ValueError(
            "numerical.backend 'site' was an OpenSees client connected to rths site: it has "
            "no model to step here (rerun the OpenSees analysis against rths site instead)"
        )
    if cfg.numerical.backend == "lstm":
        return LstmBackend(cfg)
    if cfg.numerical.backend == "opensees":
        from daemon.loop.opensees import OpenSeesBackend

        return OpenSeesBackend(cfg)
    return PhysicsBackend(cfg)


class NumericalStep:
    """The numerical node's step: y(k) from F_ss(k−1), with r(k).

    Step indices must come in order 0, 1, 2, …; :meth:`step` checks it.
    """

    def __init__(self, backend: NumericalBackend) -> None:
        self.backend = backend
        self.dt = backend.dt
        self.n_steps = backend.n_steps
        self.k = 0

    def reset(self) -> None:
        self.backend.reset()
        self.k = 0

    def step(self, k: int, f_ss: float) -> tuple[float, float, float, float, float]:
        """(u_ss, a_body, v_body, v_bogie, r) of step k with F_ss(k−1) = ``f_ss`` (N)."""
        if k != self.k:
            raise ValueError(f"numerical step {k} out of order: expected {self.k}")
        if k >= self.n_steps:
            raise IndexError(f"the route ends after {self.n_steps} steps")
        b = self.backend
        u, a, vb, vg = b.step(k, f_ss)
        self.k = k + 1
        return u, a, vb, vg, b.irregularity(k)


class ControllerValues(NamedTuple):
    """What the controller publishes for one step (SI units)."""

    x_t: float
    v_t: float
    u_c: float
    a0: float
    a1: float
    a2: float
    observed: bool
    """The compensator adapted on the rig's x_m(k−1) before commanding u_c(k)."""


class ControllerStep:
    """Delay compensation, one step per call: u_c(k) from the target y(k), adapted on what the
    rig measured.

    The controller has no actuator of its own: the rig (virtual or hardware) is the actuator.
    Per step k it commands u_c(k) (:meth:`step`); before commanding k+1 it is given the rig's
    x_m(k) (:meth:`observe`). A step whose measurement did not come is observed as NaN (counted
    by the compensator, skipped). The call order is that of :func:`~substructures.controller.
    ats.simulate_tracking`: command(k), observe(x_m(k)), command(k+1).

    The compensator is ``controller.compensator``: the ATS (:class:`~substructures.controller.
    ats.Ats`) or the AMB (:class:`~substructures.controller.amb.Amb`). The published a0, a1, a2
    are the gains of the command on x_t, ẋ_t and ẍ_t of either (the AMB's θ0, θ1, θ2; its θ3,
    on x⃛_t, is in :attr:`coefficients`).

    Parameters
    ----------
    cfg
        ``controller`` (the compensator and its section) and the step ``simulation.dt``.
    reference
        True: no compensation, u_c = u_ss (the monolithic reference's "perfect rig").
    """

    def __init__(self, cfg: RthsConfig, reference: bool = False) -> None:
        self.dt = cfg.simulation.dt
        self.reference = reference
        ctl = cfg.controller
        # imported here: they pull in scipy.signal (≈ 0.8 s of start-up), which only the
        # controller's process needs, not the supervisor's or the numerical node's
        from substructures.controller.amb import Amb
        from substructures.controller.ats import Ats

        self.compensator: Ats | Amb = (
            Amb(ctl.amb, self.dt) if ctl.compensator == "amb" else Ats(ctl.ats, self.dt)
        )
        self.reset()

    @property
    def coefficients(self) -> tuple[float, ...]:
        """The compensator's coefficients now: the ATS's (a0, a1, a2), the AMB's θ0 … θ3."""
        return self.compensator.coefficients

    def reset(self) -> None:
        self.compensator.reset()
        self._pending = False

    def observe(self, x_m: float) -> None:
        """The rig's measured displacement x_m (m) answering the last command."""
        if self._pending:
            self.compensator.observe(x_m)
            self._pending = False

    def step(self, u_ss: float, v_body: float, v_bogie: float) -> ControllerValues:
        """The command u_c(k) (m) for the target u_ss(k) (m), velocity v_body − v_bogie (m/s)."""
        v_t = v_body - v_bogie
        comp = self.compensator
        if self.reference:
            a0, a1, a2 = comp.coefficients[:3]
            return ControllerValues(u_ss, v_t, u_ss, a0, a1, a2, True)
        observed = not self._pending
        if not observed:  # the last command's measurement never came
            comp.observe(math.nan)
        u_c = comp.command(u_ss, v_t)
        self._pending = True
        a0, a1, a2 = comp.coefficients[:3]
        return ControllerValues(u_ss, v_t, u_c, a0, a1, a2, observed)
