"""The rig: actuator and MR damper behind one interface, simulated or over a hardware bridge.

- :mod:`daemon.rig.interface` — the lifecycle, per-step write/read with OK/ERROR/DEACTIVATE,
  interlocks, watchdog, safe-stop ramp and events every backend shares.
- :mod:`daemon.rig.settings` — ``[rig]`` with ``[rig.udp]``, ``[rig.openfresco]``,
  ``[rig.interlock]``; the backends by name (:data:`~daemon.rig.settings.BACKENDS`).
- :mod:`daemon.rig.registry` — :func:`~daemon.rig.registry.create_backend`; what
  ``rths rig list`` prints.
- :mod:`daemon.rig.virtual` — ``virtual``: the simulated rig (plant model, Dahl damper, load
  cell) in process.
- :mod:`daemon.rig.udp` — ``udp``: the rths rig protocol (deploy/udp-protocol.md).
- :mod:`daemon.rig.openfresco` — ``openfresco``: OpenFresco's GenericTCP, rths as the client.
- :mod:`daemon.rig.law` — the semi-active law in front of hardware (current before measurement).
- :mod:`daemon.rig.emulator` — ``rths rig-emulator``: the simulated rig behind a real socket.

Nothing is imported here, so that the configuration can import the settings alone.
"""
