"""Recovery: a cut log becomes a complete MCAP file with everything that was readable."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from daemon.errors import InputError
from daemon.log.reader import LogReader
from daemon.log.recover import recover
from messages.records import META_RECOVERY, META_RUN, STEP_TOPIC

LogFactory = Callable[..., Path]


def test_recover_a_cut_log(make_log: LogFactory, tmp_path: Path) -> None:
    path = make_log(2000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    readable = [(m.topic, m.log_time, m.data) for m in LogReader(cut).messages()]
    out = tmp_path / "fixed.mcap"
    rep = recover(cut, out)
    assert not rep.source_complete and rep.truncation is not None
    assert rep.total_messages == len(readable) and rep.attachments == 2
    assert rep.messages[STEP_TOPIC] == sum(1 for t, _, _ in readable if t == STEP_TOPIC)
    # a complete file by mcap's own seeking reader: summary, statistics, indexes
    with out.open("rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        assert summ is not None and summ.statistics is not None
        assert summ.statistics.message_count == len(readable)
        got = [(c.topic, m.log_time, m.data) for _, c, m in r.iter_messages(log_time_order=False)]
        assert got == readable
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta[META_RUN]["run_id"] == "test-run"
        assert meta[META_RECOVERY]["source_complete"] == "false"
        assert int(meta[META_RECOVERY]["cut_at_byte"]) == rep.truncation.offset
        assert {a.name for a in r.iter_attachments()} == {"config.json", "model.json"}
    again = LogReader(out)
    assert sum(1 for _ in again.messages()) == len(readable) and again.truncation is None
    steps = [json.loads(d)["step"] for t, _, d in readable if t == STEP_TOPIC]
    assert steps == list(range(len(steps)))


def test_recover_refuses_to_overwrite(make_log: LogFactory, tmp_path: Path) -> None:
    path = make_log(50)
    out = tmp_path / "out.mcap"
    out.write_bytes(b"keep me")
    with pytest.raises(InputError, match="exists"):
        recover(path, out)
    assert out.read_bytes() == b"keep me"
    with pytest.raises(InputError, match="new file"):
        recover(path, path, overwrite=True)
    rep = recover(path, out, overwrite=True)
    assert rep.source_complete and rep.total_messages == 50 + 2 + 1
    assert not (tmp_path / "out.mcap.partial").exists()
