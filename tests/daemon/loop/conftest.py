"""Fixtures of the loop tests: checking a recorded run against its offline replay."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from daemon.config.root import RthsConfig
from daemon.log.reader import LogReader
from daemon.loop.chain import recorded_decisions, run_chain


def _replays_exactly(cfg: RthsConfig, path: Path) -> int:
    """Assert the log at ``path`` equals the chain re-run offline on its applied forces, with
    the run's own numerical backend (the bundled LSTM by default, or the physics model).

    Returns the number of steps recorded. A step that missed may lack outputs; at least 50
    must have them, and those must be bit-identical to the replay.
    """
    steps = list(LogReader(path).steps())
    n = len(steps)
    assert [s.step for s in steps] == list(range(n))
    applied, observed = recorded_decisions(steps)
    chain = run_chain(cfg, n, f_applied=applied, observed=observed)
    have = [s for s in steps if s.u_ss is not None]  # a step that missed may have none
    assert len(have) >= 50
    rec = np.array([[s.u_ss, s.a_body, s.v_body, s.v_bogie] for s in have])
    np.testing.assert_array_equal(rec, chain.outputs[[s.step for s in have]])
    return n


@pytest.fixture
def replays_exactly() -> Callable[[RthsConfig, Path], int]:
    """The recorded-run-equals-offline-replay check, shared by the multi-process loop tests."""
    return _replays_exactly
