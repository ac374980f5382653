"""The ``virtual`` backend: the simulated rig behind the rig interface."""

from __future__ import annotations

import numpy as np

from daemon.config.root import RthsConfig
from daemon.lifecycle import ReturnType
from daemon.loop.chain import run_chain
from daemon.loop.steps import PhysicsBackend
from daemon.rig.interface import RigCommand
from daemon.rig.virtual import VirtualRig
from substructures.controller.ats import Ats
from substructures.rig.simulated import LoadCell, SimulatedRig

CFG = RthsConfig()
N = 1500  # 3 s of the route: the approach and the first metres of the side span


def test_the_rig_interface_around_the_simulated_rig_changes_nothing(
    numerical: PhysicsBackend,
) -> None:
    """The chain through the virtual backend (interlocks, flags, lifecycle) equals the same
    numerics composed by hand: physics step, ATS command, plant, law at the plant's stroke,
    load cell, ATS observe."""
    res = run_chain(CFG, N, numerical=numerical)
    dt = CFG.step_dt
    numerical.reset()
    ats = Ats(CFG.controller.ats, dt)
    rig = SimulatedRig(CFG.controller.actuator, CFG.damper, dt, CFG.rig.law)
    cell = LoadCell(CFG.rig.load_cell)
    f = 0.0
    a_body, x_ms, forces = [], [], []
    for k in range(N):
        u, a, vb, vg = numerical.step(k, f)
        u_c = ats.command(u, vb - vg)
        x_m, v_m = rig.move(u_c)
        f, _ = cell.measure(rig.force_law(x_m, v_m, vb, vg))
        ats.observe(x_m)
        a_body.append(a)
        x_ms.append(x_m)
        forces.append(f)
    assert res.outcome == "completed" and res.fresh.all()
    np.testing.assert_array_equal(res.a_body, a_body)
    np.testing.assert_array_equal(res.f_ss, forces)
    np.testing.assert_array_equal(res.x_m, x_ms)
    assert res.ats_final == ats.coefficients


def test_safe_stop_ramps_the_actuator_home_and_the_current_to_zero() -> None:
    rig = VirtualRig(CFG)
    assert rig.configure() is ReturnType.OK and rig.activate() is ReturnType.OK
    cmd = RigCommand(v_body=0.02, v_bogie=-0.01)
    dt = CFG.step_dt
    for k in range(300):  # get the actuator and the damper moving
        cmd.step, cmd.u_c = k, 3e-3 * np.sin(2 * np.pi * k * dt)
        assert rig.exchange(cmd) is ReturnType.OK
    u0 = rig.state.u_sent
    assert abs(u0) > 1e-4
    rig.start_safe_stop(0.1)  # 50 steps
    cmds, currents = [], []
    k = 300
    while not rig.safe_stop_done:
        cmd.step, cmd.u_c = k, 1e-3  # ignored: the ramp is sent
        rig.exchange(cmd)
        cmds.append(rig.state.u_sent)
        currents.append(rig.state.current)
        assert rig.state.current_cmd == 0.0
        k += 1
    assert len(cmds) == 50 and cmds[-1] == 0.0
    # a half cosine from the last command sent: another shape (a linear ramp) fails here
    half_cosine = u0 * 0.5 * (1.0 + np.cos(np.pi * np.arange(1, 51) / 50))
    np.testing.assert_allclose(cmds, half_cosine, rtol=0, atol=1e-15)
    assert np.all(np.diff(np.abs(cmds)) <= 1e-15)  # monotone towards neutral
    assert currents[-1] < currents[0] and np.all(np.diff(currents) <= 1e-15)
    for _ in range(500):  # the plant settles at neutral once the ramp is done
        cmd.step = k
        rig.exchange(cmd)
        k += 1
    assert abs(rig.state.x_m) < 1e-6
