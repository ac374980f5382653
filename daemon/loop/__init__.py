"""The real-time hybrid loop: nodes as OS processes over Zenoh, the supervisor's clock and policy.

- :mod:`daemon.loop.settings` — ``[loop]``, ``[numerical]``, ``[controller]``, ``[rt]``,
  ``[record]``;
- :mod:`daemon.loop.steps` — the numerical and controller nodes' per-step numerics;
- :mod:`daemon.loop.chain` — the loop in one process (a run's offline twin, its reference);
- :mod:`daemon.loop.node`, :mod:`daemon.loop.nodes` — the node lifecycle and runner, the nodes;
- :mod:`daemon.loop.supervisor`, :mod:`daemon.loop.pacing`, :mod:`daemon.loop.policy` — the
  clock, the deadline and its policy;
- :mod:`daemon.loop.rt` — real-time settings of each process;
- :mod:`daemon.loop.preflight`, :mod:`daemon.loop.launcher`, :mod:`daemon.loop.report` —
  ``rths run``: checks, processes, summary.
"""
