"""The per-step numerics of the three loop nodes, built from a configuration; no I/O.

Each node process wraps one of these around its transport, and :mod:`daemon.loop.chain` strings
the same three together in one process (the offline twin of a run, and the monolithic
reference). Per step k (DESIGN.md, "Step semantics"):

- :class:`NumericalStep`: ``y(k) = backend.step(F_ss(k−1))`` and ``r(k)``;
- :class:`ControllerStep`: ``u_c = ats.command(u_ss, v_body − v_bogie)``,
  ``x_m = actuator.step(u_c)``, ``ats.observe(x_m)``; ``v_m`` is the piston velocity of the
  same plant at t_k (its derivative s·G(s) stepped alongside, exact at the step instants), the
  velocity a damper mounted on the actuator sees;
- :class:`RigStep`: the damper's current from its law (skyhook on the numerical velocities),
  the modified Dahl force at stroke x_m with velocity v_m, then the load cell (noise,
  quantisation).

Safe stop (:meth:`ControllerStep.start_safe_stop`, :meth:`RigStep.start_safe_stop`): the
actuator command ramps to the neutral position 0 along a half cosine, uncompensated, and the
damper current command goes to zero at once (the coil's own lag still applies).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from messages.codes import RigFlags
from substructures.controller.actuator import Actuator
from substructures.controller.ats import Ats
from substructures.controller.lti import LtiStepper, tf
from substructures.params import DamperLaw
from substructures.rig.dahl import DahlDamper
from substructures.rig.damper_laws import DamperBank

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = [
    "ControllerStep",
    "ControllerValues",
    "LstmBackend",
    "NumericalBackend",
    "NumericalStep",
    "PhysicsBackend",
    "RigStep",
    "RigValues",
    "damper_law",
    "numerical_backend",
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
        law=damper_law(cfg),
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


def numerical_backend(cfg: RthsConfig) -> PhysicsBackend | LstmBackend:
    """The backend ``cfg.numerical.backend`` names."""
    if cfg.numerical.backend == "lstm":
        return LstmBackend(cfg)
    return PhysicsBackend(cfg)


class NumericalStep:
    """The numerical node's step: y(k) from F_ss(k−1), with r(k).

    Step indices must come in order 0, 1, 2, …; :meth:`step` checks it.
    """

    def __init__(self, backend: PhysicsBackend | LstmBackend) -> None:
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
    x_m: float
    v_m: float
    a0: float
    a1: float
    a2: float


class ControllerStep:
    """ATS compensation and the virtual actuator plant, one step per call.

    Parameters
    ----------
    cfg
        ``controller.ats``, ``controller.actuator`` and the step ``simulation.dt``.
    reference
        True: no actuator, no compensation (x_m = u_ss, v_m = v_body − v_bogie): the
        monolithic reference's "perfect rig".
    measured
        True: a hardware rig (``rig.backend`` udp/openfresco) is the actuator. No plant model:
        :meth:`step` only commands, and the ATS adapts on what :meth:`observe` is given (the
        rig's measured x_m(k), from RigOutput(k)); the x_m, v_m it returns are the latest
        measured ones. A step whose measurement did not come is observed as NaN (counted by
        the ATS, skipped).
    """

    def __init__(self, cfg: RthsConfig, reference: bool = False, measured: bool = False) -> None:
        self.dt = cfg.simulation.dt
        self.reference = reference
        self.measured = measured
        self.ats = Ats(cfg.controller.ats, self.dt)
        self.actuator = Actuator(cfg.controller.actuator, self.dt)
        # the piston velocity: the plant's derivative s·G(s), ZOH-exact at the step instants
        num, den = self.actuator.continuous.tf()
        self._velocity_sys = tf(np.polymul(num, [1.0, 0.0]), den).sample(self.dt)
        self.reset()

    def reset(self) -> None:
        self.ats.reset()
        self.actuator.reset()
        self._velocity = LtiStepper(self._velocity_sys)
        self._u_last = 0.0
        self._ramp_n = 0
        self._ramp_i = 0
        self._ramp_u0 = 0.0
        self.stopping = False
        self._pending = False
        self._x_meas = 0.0
        self._v_meas = 0.0

    def observe(self, x_m: float, v_m: float) -> None:
        """Measured mode: the rig's x_m (m), v_m (m/s) answering the last command."""
        if self._pending:
            self.ats.observe(x_m)
            self._pending = False
        if x_m - x_m == 0.0 and v_m - v_m == 0.0:
            self._x_meas, self._v_meas = x_m, v_m

    def step(self, u_ss: float, v_body: float, v_bogie: float) -> ControllerValues:
        """Command, plant and identification of one step from the target y(k)."""
        v_t = v_body - v_bogie
        if self.reference:
            a0, a1, a2 = self.ats.coefficients
            return ControllerValues(u_ss, v_t, u_ss, u_ss, v_t, a0, a1, a2)
        ats = self.ats
        if self.measured:
            if self._pending:  # the last command's measurement never came
                ats.observe(math.nan)
            u_c = ats.command(u_ss, v_t)
            self._pending = True
            self._u_last = u_c
            a0, a1, a2 = ats.coefficients
            return ControllerValues(u_ss, v_t, u_c, self._x_meas, self._v_meas, a0, a1, a2)
        u_c = ats.command(u_ss, v_t)
        x_m = self.actuator.step(u_c)
        v_m = self._velocity.step(u_c)
        ats.observe(x_m)
        self._u_last = u_c
        a0, a1, a2 = ats.coefficients
        return ControllerValues(u_ss, v_t, u_c, x_m, v_m, a0, a1, a2)

    # -- safe stop -----------------------------------------------------------------------------

    def start_safe_stop(self, ramp_s: float) -> None:
        """Ramp the command from its last value to the neutral position 0 over ``ramp_s`` (s)."""
        self.stopping = True
        self._ramp_n = max(1, round(ramp_s / self.dt))
        self._ramp_i = 0
        self._ramp_u0 = self._u_last

    @property
    def ramp_done(self) -> bool:
        """The ramp has reached 0 (the plant may still settle)."""
        return self.stopping and self._ramp_i >= self._ramp_n

    def safe_stop_step(self) -> ControllerValues:
        """One step of the safe-stop ramp: uncompensated command, plant stepped, no adaptation."""
        self._ramp_i = min(self._ramp_i + 1, self._ramp_n)
        frac = self._ramp_i / self._ramp_n
        u_c = self._ramp_u0 * 0.5 * (1.0 + math.cos(math.pi * frac))
        if self.measured:  # the hardware bridge ramps the real actuator itself
            x_m, v_m = self._x_meas, self._v_meas
        else:
            x_m = self.actuator.step(u_c)
            v_m = self._velocity.step(u_c)
        self._u_last = u_c
        a0, a1, a2 = self.ats.coefficients
        return ControllerValues(0.0, 0.0, u_c, x_m, v_m, a0, a1, a2)


def damper_law(cfg: RthsConfig) -> DamperLaw:
    """The front damper's law in the loop (``rig.law``)."""
    return cfg.rig.law


class RigValues(NamedTuple):
    """What the rig publishes for one step (SI units)."""

    f_ss: float
    current_cmd: float
    current: float
    stroke: float
    stroke_velocity: float
    flags: int


class RigStep:
    """The virtual rig: the modified Dahl MR damper under its law, and the load cell.

    Parameters
    ----------
    cfg
        ``[damper]``, ``[skyhook]``, ``rig`` (law, load cell) and ``simulation.dt``.
    reference
        True: no load-cell noise or quantisation (the monolithic reference).
    """

    def __init__(self, cfg: RthsConfig, reference: bool = False) -> None:
        self.dt = cfg.simulation.dt
        self.law = damper_law(cfg)
        self.bank = DamperBank([self.law], cfg.damper, self.dt)
        cell = cfg.rig.load_cell
        self.noise_rms = 0.0 if reference else cell.noise_rms
        self.full_scale = cell.full_scale_n
        self.q_step = (
            None
            if reference or cell.adc_bits is None
            else 2.0 * cell.full_scale_n / 2.0**cell.adc_bits
        )
        self._seed = cell.seed
        self._i_max = min(cfg.damper.current_max, self.law.skyhook.current_max)
        self.reset()

    def reset(self) -> None:
        self.bank.reset()
        self._normal = np.random.default_rng(self._seed).standard_normal
        self.stopping = False
        self._stop_damper: DahlDamper | None = None
        self._x = 0.0
        self._v = 0.0

    def start_safe_stop(self) -> None:
        """From now on the current command is zero (the damper keeps its state)."""
        if self.stopping:
            return
        self.stopping = True
        if self.law.kind != "passive":
            d = DahlDamper(self.bank.dahl, self.dt)
            d.reset(
                z=float(self.bank.z[0]),
                current=self.bank.current_single,
                x=self._x,
                xdot=self._v,
            )
            self._stop_damper = d

    def step(self, x_m: float, v_m: float, v_body: float, v_bogie: float) -> RigValues:
        """The measured force F_ss(k) at stroke ``x_m`` (m), velocity ``v_m`` (m/s)."""
        bank = self.bank
        flags = 0
        self._x, self._v = x_m, v_m
        d = self._stop_damper
        if d is not None:
            f = float(d.step(x_m, v_m, 0.0))
            cmd, cur = 0.0, float(d.current)
            flags |= RigFlags.SAFE_STOP
        else:
            f = bank.force_single(x_m, v_body, v_bogie, v_m)
            cmd = bank.current_command_single
            cur = bank.current_single
            if self.stopping:  # a passive damper: nothing to switch off
                flags |= RigFlags.SAFE_STOP
            elif (
                self.law.kind == "skyhook"
                and cmd >= self._i_max
                and self.law.skyhook.mode != "on_off"
            ):
                flags |= RigFlags.CURRENT_SATURATED
        if self.noise_rms > 0.0:
            f += self.noise_rms * self._normal()
        q = self.q_step
        if q is not None:
            fs = self.full_scale
            f = min(max(round(f / q) * q, -fs), fs)
            if abs(f) >= fs:
                flags |= RigFlags.FORCE_LIMIT
        return RigValues(f, cmd, cur, x_m, v_m, flags)
