"""The rig interface's shared machinery on a scripted backend: lifecycle, interlocks that trip
before anything is sent, the watchdog, the safe-stop ramp, events and the causal law."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.lifecycle import ReturnType
from daemon.rig.interface import RigBackend, RigCommand
from daemon.rig.law import CurrentLaw
from daemon.rig.registry import BACKENDS, backend_class, create_backend
from messages.codes import LifecycleState, Reason, RigFlags, Severity
from substructures.params import DahlParams, DamperLaw, SkyhookParams


class ScriptedRig(RigBackend):
    """A 'hardware' rig whose replies the test sets; records every command sent."""

    NAME: ClassVar[str] = "scripted"
    HARDWARE: ClassVar[bool] = True

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.sent: list[tuple[int, float, float, bool]] = []
        self.reply: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
        self.fail_send = False

    def _send(self, step: int, u: float, current: float, safe_stop: bool) -> bool:
        if self.fail_send:
            self.error_message = "boom"
            return False
        self.sent.append((step, u, current, safe_stop))
        return True

    def _receive(self) -> bool:
        if self.reply is None:
            return False
        self.state.x_m, self.state.v_m, self.state.force = self.reply
        self.state.current = self.state.current_cmd
        return True


def _cfg(**interlock: float) -> RthsConfig:
    return config_from_mapping(
        {"rig": {"interlock": interlock}, "loop": {"safe_stop_ramp_s": 0.02}}
    )


def _active(**interlock: float) -> ScriptedRig:
    rig = ScriptedRig(_cfg(**interlock))
    assert rig.configure() is ReturnType.OK
    assert rig.activate() is ReturnType.OK
    return rig


def _cmd(k: int, u: float = 0.0, v_body: float = 0.0, v_bogie: float = 0.0) -> RigCommand:
    return RigCommand(step=k, u_c=u, v_body=v_body, v_bogie=v_bogie)


def test_lifecycle_transitions_and_wrong_state_errors() -> None:
    rig = ScriptedRig(_cfg())
    assert rig.lifecycle is LifecycleState.UNCONFIGURED
    assert rig.write(_cmd(0)) is ReturnType.ERROR  # not active
    assert rig.activate() is ReturnType.ERROR and "needs inactive" in rig.error_message
    assert rig.configure() is ReturnType.OK and rig.lifecycle is LifecycleState.INACTIVE
    assert rig.activate() is ReturnType.OK and rig.lifecycle is LifecycleState.ACTIVE
    assert rig.exchange(_cmd(0)) is ReturnType.OK
    assert rig.deactivate() is ReturnType.OK and rig.lifecycle is LifecycleState.INACTIVE
    assert rig.cleanup() is ReturnType.OK and rig.lifecycle is LifecycleState.UNCONFIGURED
    assert rig.shutdown() is ReturnType.OK and rig.lifecycle is LifecycleState.FINALIZED


def test_send_failure_is_error_and_handle_error_goes_unconfigured() -> None:
    rig = _active()
    rig.fail_send = True
    assert rig.write(_cmd(0)) is ReturnType.ERROR
    assert rig.handle_error() is ReturnType.OK
    assert rig.lifecycle is LifecycleState.UNCONFIGURED


@pytest.mark.parametrize(
    ("u", "reason"),
    [
        (0.051, Reason.INTERLOCK_STROKE),
        (-0.06, Reason.INTERLOCK_STROKE),
        (math.nan, Reason.NON_FINITE),
    ],
)
def test_command_beyond_stroke_is_never_sent(u: float, reason: Reason) -> None:
    rig = _active(velocity_max_m_s=100.0)
    assert rig.exchange(_cmd(0, 0.01)) is ReturnType.OK
    assert rig.exchange(_cmd(1, u)) is ReturnType.DEACTIVATE
    sent_u = [s[1] for s in rig.sent]
    assert all(abs(x) <= 0.05 for x in sent_u) and not any(math.isnan(x) for x in sent_u)
    # the step's command is the first ramp value (from the last sent 0.01), zero current
    step, u1, i1, stop = rig.sent[-1]
    assert step == 1 and stop and i1 == 0.0 and 0.0 < u1 < 0.01
    (ev,) = rig.drain_events()
    assert ev.reason is reason and ev.severity is Severity.INTERLOCK and ev.step == 1
    assert rig.tripped and rig.stopping and rig.state.flags & RigFlags.INTERLOCK
    assert rig.drain_events() == []


def test_command_rate_beyond_velocity_limit_trips() -> None:
    rig = _active(velocity_max_m_s=1.0)
    rig.exchange(_cmd(0, 0.0))
    # 3 mm in one 2 ms step is 1.5 m/s
    assert rig.exchange(_cmd(1, 0.003)) is ReturnType.DEACTIVATE
    (ev,) = rig.drain_events()
    assert ev.reason is Reason.INTERLOCK_VELOCITY and ev.value == pytest.approx(1.5)
    assert all(s[1] == 0.0 for s in rig.sent)


def test_measured_force_beyond_limit_trips() -> None:
    rig = _active(force_max_n=1000.0)
    rig.reply = (0.0, 0.0, 999.0)
    assert rig.exchange(_cmd(0)) is ReturnType.OK
    rig.reply = (0.0, 0.0, -1000.5)
    assert rig.exchange(_cmd(1)) is ReturnType.DEACTIVATE
    (ev,) = rig.drain_events()
    assert ev.reason is Reason.INTERLOCK_FORCE and ev.value == -1000.5


def test_measured_stroke_and_velocity_limits() -> None:
    rig = _active()
    rig.reply = (0.0502, 0.0, 0.0)
    assert rig.exchange(_cmd(0)) is ReturnType.DEACTIVATE
    assert rig.drain_events()[0].reason is Reason.INTERLOCK_STROKE
    rig = _active(velocity_max_m_s=0.5)
    rig.reply = (0.0, -0.6, 0.0)
    assert rig.exchange(_cmd(0)) is ReturnType.DEACTIVATE
    assert rig.drain_events()[0].reason is Reason.INTERLOCK_VELOCITY


def test_current_beyond_limit_is_not_sent() -> None:
    # a law whose current exceeds the interlock cannot be configured; a backend whose law
    # misbehaves is still stopped: here _current is forced above the limit
    rig = _active()
    rig._current = lambda cmd, u: 2.5  # type: ignore[method-assign]
    assert rig.exchange(_cmd(0)) is ReturnType.DEACTIVATE
    assert rig.sent[-1][2] == 0.0
    assert rig.drain_events()[0].reason is Reason.INTERLOCK_CURRENT


def test_watchdog_after_n_consecutive_missing_replies() -> None:
    rig = _active(watchdog_steps=3)
    rig.reply = None
    assert rig.exchange(_cmd(0)) is ReturnType.OK
    assert rig.state.flags & RigFlags.HELD and not rig.state.fresh
    assert rig.exchange(_cmd(1)) is ReturnType.OK
    rig.reply = (0.0, 0.0, 0.0)
    assert rig.exchange(_cmd(2)) is ReturnType.OK  # a reply resets the count
    rig.reply = None
    assert [rig.exchange(_cmd(k)) for k in (3, 4, 5)] == [
        ReturnType.OK,
        ReturnType.OK,
        ReturnType.DEACTIVATE,
    ]
    (ev,) = rig.drain_events()
    assert ev.reason is Reason.RIG_WATCHDOG and ev.step == 5 and ev.value == 3
    assert rig.stats.missed == 5 and rig.stats.max_consecutive_missed == 3


def test_safe_stop_ramp_is_a_half_cosine_to_neutral() -> None:
    rig = _active()  # ramp 0.02 s = 10 steps
    u0 = 0.004
    for k in range(3):
        rig.exchange(_cmd(k, u0 * (k + 1) / 3))
    rig.start_safe_stop()
    assert not rig.tripped and rig.stopping
    us = []
    k = 3
    while not rig.safe_stop_done:
        assert rig.exchange(_cmd(k, 0.04)) is ReturnType.OK  # u_c ignored while stopping
        us.append(rig.sent[-1][1])
        assert rig.sent[-1][2] == 0.0 and rig.sent[-1][3]
        k += 1
    expect = u0 * 0.5 * (1 + np.cos(np.pi * np.arange(1, 11) / 10))
    np.testing.assert_allclose(us, expect, atol=1e-15)
    assert us[-1] == 0.0


def test_law_constant_and_on_off_need_no_stroke() -> None:
    dahl = DahlParams()
    on_off = CurrentLaw(
        DamperLaw(kind="skyhook", skyhook=SkyhookParams(mode="on_off")), dahl, 0.002
    )
    assert on_off.current(0.1, 0.05) == 2.0  # v_c (v_c − v_bogie) > 0
    assert on_off.current(0.1, 0.2) == 0.0
    const = CurrentLaw(DamperLaw(kind="constant_current", current=0.7), dahl, 0.002)
    assert const.current(0.1, 0.2) == 0.7
    with pytest.raises(ValueError):
        CurrentLaw(DamperLaw(kind="passive"), dahl, 0.002)


def test_law_clipped_inverts_the_dahl_model_at_the_estimate() -> None:
    dahl = DahlParams()
    law = CurrentLaw(DamperLaw(kind="skyhook", skyhook=SkyhookParams(mode="clipped")), dahl, 0.002)
    # a constant-velocity stroke: the estimate extrapolates it exactly
    v = 0.05
    for k in range(1, 6):
        law.observe(v * 0.002 * k, v, 0.0)
    x, vh = law.estimate()
    assert vh == pytest.approx(v) and x == pytest.approx(v * 0.002 * 6)
    i = law.current(0.02, -0.03)  # v_c = 0.02, v_r = 0.05: active
    z = float(law.observer.predict_z(x, vh))
    f = dahl.k0 * x + (dahl.c0a + dahl.c0b * i) * vh + (dahl.fda + dahl.fdb * i) * z - dahl.f0
    assert 0.0 < i < 2.0 and f == pytest.approx(50e3 * 0.02, rel=1e-9)


def test_registry_matches_the_config_choices() -> None:
    from daemon.rig.settings import RigConfig

    choices = RigConfig.model_fields["backend"].annotation.__args__  # type: ignore[union-attr]
    assert set(choices) == set(BACKENDS)
    for name, info in BACKENDS.items():
        cls = backend_class(name)
        assert name == cls.NAME and info.hardware == cls.HARDWARE
    assert type(create_backend(RthsConfig())).NAME == "virtual"
