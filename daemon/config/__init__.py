"""The rths configuration: the root model of every section, loaded from TOML (:mod:`.root`).

Each section is defined beside the code it configures (``daemon.loop.settings``,
``daemon.rig.settings``, ``daemon.transport.settings``, ``substructures.params``); the root
composes them. Nothing is imported here.
"""
