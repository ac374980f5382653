"""Zenoh transport of a bench: settings, sessions, security, certificates and the router.

- :mod:`daemon.transport.settings`: ``[zenoh]`` with ``[zenoh.tls]`` and ``[zenoh.access_control]``;
- :mod:`daemon.transport.session`: the one config builder, sessions closed within a bound,
  the loop's publishers, port checks;
- :mod:`daemon.transport.security`: the Zenoh configuration keys TLS and access control become,
  and what listens where;
- :mod:`daemon.transport.certs`: example certificates (``rths certs generate``) and the checks that
  refuse a missing, expired or mismatched certificate before any session opens;
- :mod:`daemon.transport.checks`: every transport check made before a process starts;
- :mod:`daemon.transport.router`: ``rths router``.

Nothing is imported here.
"""
