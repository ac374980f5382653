"""Suite-wide fixtures: the process-global state that numerics depend on stays as it was."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest


def _subnormals_flushed() -> bool:
    return sys.float_info.min / 2.0 == 0.0


@pytest.fixture(autouse=True)
def _float_state_unchanged() -> Iterator[None]:
    """Flush-to-zero (set by RT hygiene in a loop) must not leak out of a test.

    It is CPU state shared by the whole process: leaked, it silently changes every later
    floating-point result (and hypothesis refuses to generate floats).
    """
    before = _subnormals_flushed()
    yield
    if _subnormals_flushed() != before:
        import torch

        torch.set_flush_denormal(before)
        warnings.warn("a test left flush-to-zero changed; restored", stacklevel=1)


@pytest.fixture(autouse=True, scope="session")
def _private_run_files(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The runs the tests start announce themselves in a folder of the suite's own (and the
    processes they spawn inherit it), so a viewer under test finds the test's run, never a run
    someone else has going on this machine."""
    import os

    from daemon.transport.announce import RUNS_DIR_ENV

    old = os.environ.get(RUNS_DIR_ENV)
    folder = tmp_path_factory.mktemp("run-files")
    folder.chmod(0o700)
    os.environ[RUNS_DIR_ENV] = str(folder)
    yield
    if old is None:
        os.environ.pop(RUNS_DIR_ENV, None)
    else:
        os.environ[RUNS_DIR_ENV] = old


REALTIME_FILES = frozenset(
    {
        "tests/bench/test_lstm_step.py",
        "tests/daemon/commands/test_config_cmd.py",
        "tests/daemon/commands/test_dataset_cmd.py",
        "tests/daemon/commands/test_help.py",
        "tests/daemon/commands/test_live_cmd.py",
        "tests/daemon/commands/test_output_paths.py",
        "tests/daemon/commands/test_site_cmd.py",
        "tests/daemon/log/test_resimulate.py",
        "tests/daemon/loop/test_faults.py",
        "tests/daemon/loop/test_loop_auth.py",
        "tests/daemon/loop/test_loop_link.py",
        "tests/daemon/loop/test_loop_live.py",
        "tests/daemon/loop/test_loop_multihost.py",
        "tests/daemon/loop/test_loop_namespaces.py",
        "tests/daemon/loop/test_loop_node.py",
        "tests/daemon/loop/test_loop_pacing.py",
        "tests/daemon/loop/test_loop_processes.py",
        "tests/daemon/loop/test_loop_rt.py",
        "tests/daemon/loop/test_loop_settings.py",
        "tests/daemon/loop/test_loop_shipped.py",
        "tests/daemon/loop/test_opensees.py",
        "tests/daemon/loop/test_preflight.py",
        "tests/daemon/loop/test_run_lock.py",
        "tests/daemon/loop/test_site.py",
        "tests/daemon/rig/test_bridges.py",
        "tests/daemon/rig/test_loop_actuators.py",
        "tests/daemon/rig/test_loop_bridges.py",
        "tests/daemon/rig/test_peers_by_hand.py",
        "tests/daemon/test_cli.py",
        "tests/daemon/test_cli_imports.py",
        "tests/daemon/transport/test_link.py",
        "tests/daemon/transport/test_router.py",
        "tests/daemon/transport/test_runkey.py",
        "tests/daemon/transport/test_security.py",
        "tests/daemon/workflows/test_dataset_exchange.py",
        "tests/deploy/test_systemd_units.py",
        "tests/test_readme.py",
    }
)
"""Files without the ``zenoh`` mark whose tests step a loop or a rig against the clock, or run
SCHED_FIFO threads: they run in :data:`REALTIME_GROUP` too."""
REALTIME_GROUP = "realtime"
"""The xdist group of every test that starts real-time processes or threads."""
OFF_CLOCK = "off_clock"
"""The mark of a file whose runs use no real-time settings (``rt.profile = "off"``, no
SCHED_FIFO, no mlockall) and a deadline policy that no miss ends or degrades: its verdicts do
not depend on the clock's timing, so it runs beside the real-time group, where its processes
are one more ordinary load that the group's SCHED_FIFO threads preempt."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under xdist (pyproject.toml: ``-n 2 --dist loadgroup``) each test file runs on one worker,
    its tests in their order (module fixtures and a file's sequence hold as in one process), and
    every test that runs against the clock (the ``zenoh`` mark, :data:`REALTIME_FILES`) runs in
    one group: never two real-time runs at once, each beside at most one other worker's
    ordinary test, as on a machine with one busy process. A test marked :data:`OFF_CLOCK` is
    ordinary: its runs have no real-time settings and a loose policy."""
    root = Path(str(config.rootpath))
    for item in items:
        rel = item.path.relative_to(root).as_posix()
        realtime = item.get_closest_marker("zenoh") is not None or rel in REALTIME_FILES
        realtime = realtime and item.get_closest_marker(OFF_CLOCK) is None
        item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP if realtime else rel))
