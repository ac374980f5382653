"""Wire format: byte layout against hand-packed structs, round trips, every rejection reason,
and decoders that never raise on any input."""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import fields, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from messages.codes import CommandAction, LifecycleState, MessageType, NodeId, Reason, Severity
from messages.definitions import (
    MESSAGE_CLASSES,
    Command,
    ControllerOutput,
    Event,
    NumericalOutput,
    RigOutput,
    Status,
)
from messages.wire import (
    HEADER_SIZE,
    WIRE_VERSION,
    Decoded,
    Decoder,
    DecodeStats,
    Encoder,
    Rejection,
    RejectReason,
    decode,
    encode,
    message_size,
    run_tag,
)

RUN = "bench-a_2025.01"
SAMPLES = {
    MessageType.NUMERICAL_OUTPUT: NumericalOutput(
        1e-3, -0.25, 0.012, -0.03, 2e-4, 55.5, 80.0, 3.0, 410.0, 10**12, 0, 0
    ),
    MessageType.CONTROLLER_OUTPUT: ControllerOutput(
        1e-3, 0.01, 1.02e-3, 1.01, 0.025, 3.1e-4, 0.012, -0.03, 12.0, 1
    ),
    MessageType.RIG_OUTPUT: RigOutput(950.0, 1.5, 1.45, 0.98e-3, 0.011, 9.0, 0b100101),
    MessageType.COMMAND: Command(CommandAction.SAFE_STOP, Reason.NODE_VANISHED, 0.5),
    MessageType.EVENT: Event(
        NodeId.RIG, Severity.INTERLOCK, Reason.INTERLOCK_STROKE, 0.051, "x_m = 51 mm beyond ±50 mm"
    ),
    MessageType.STATUS: Status(NodeId.CONTROLLER, LifecycleState.ACTIVE, 30_000, 7, 150.0),
}


def test_every_type_has_a_sample() -> None:
    assert set(SAMPLES) == set(MessageType) == set(MESSAGE_CLASSES)


def test_run_tag_is_blake2b_64() -> None:
    assert run_tag(RUN) == hashlib.blake2b(RUN.encode(), digest_size=8).digest()
    assert run_tag("a") != run_tag("b")


def test_header_and_payload_layout_against_hand_packing() -> None:
    got = encode(Command(CommandAction.SHUTDOWN, Reason.COMPLETED, 0.5), RUN, 2, 987_654_321)
    want = struct.pack("<BB", WIRE_VERSION, 5) + run_tag(RUN)
    want += struct.pack("<QQIId", 2, 987_654_321, 2, 1, 0.5)
    assert got == want
    assert HEADER_SIZE == 26 and len(got) == 42
    rig = encode(SAMPLES[MessageType.RIG_OUTPUT], RUN, 7, 5)
    assert rig[26:] == struct.pack("<6dI", 950.0, 1.5, 1.45, 0.98e-3, 0.011, 9.0, 0b100101)
    st_ = encode(SAMPLES[MessageType.STATUS], RUN, 7, 5)
    assert st_[26:] == struct.pack("<IIQQd", 2, 2, 30_000, 7, 150.0)


@pytest.mark.parametrize("kind", list(MessageType))
def test_round_trip_every_type(kind: MessageType) -> None:
    msg = SAMPLES[kind]
    data = encode(msg, RUN, step=2**40 + 3, send_ns=2**62)
    assert len(data) == message_size(type(msg)) == message_size(kind)
    res = decode(data, RUN)
    assert isinstance(res, Decoded)
    header, back = res
    assert back == msg and type(back) is type(msg)
    assert (header.version, header.type, header.step, header.send_ns) == (
        WIRE_VERSION,
        kind,
        2**40 + 3,
        2**62,
    )
    assert header.run_tag == run_tag(RUN)
    for f in fields(back):  # codes come back as their enums
        assert type(getattr(back, f.name)) is type(getattr(msg, f.name))


def test_encoder_matches_encode_and_defaults_send_time_to_monotonic() -> None:
    import time

    enc = Encoder(RUN)
    m = SAMPLES[MessageType.COMMAND]
    assert enc.encode(m, 3, 11) == encode(m, RUN, 3, 11) == encode(m, run_tag(RUN), 3, 11)
    t0 = time.monotonic_ns()
    res = decode(enc.encode(m, 3))
    assert isinstance(res, Decoded)
    assert t0 <= res.header.send_ns <= time.monotonic_ns()


def _reason(res: Decoded | Rejection) -> RejectReason:
    assert isinstance(res, Rejection), res
    return res.reason


def test_rejections_each_reason() -> None:
    good = encode(SAMPLES[MessageType.NUMERICAL_OUTPUT], RUN, 10, 1)
    assert isinstance(decode(good, RUN), Decoded)
    assert _reason(decode("text", RUN)) is RejectReason.NOT_BYTES
    assert _reason(decode(None, RUN)) is RejectReason.NOT_BYTES
    assert _reason(decode(good[:10], RUN)) is RejectReason.TRUNCATED
    assert _reason(decode(b"", RUN)) is RejectReason.TRUNCATED
    assert _reason(decode(good[:-1], RUN)) is RejectReason.TRUNCATED
    assert _reason(decode(good + b"\0", RUN)) is RejectReason.WRONG_SIZE
    assert _reason(decode(b"\x02" + good[1:], RUN)) is RejectReason.WRONG_VERSION
    assert _reason(decode(good[:1] + b"\x63" + good[2:], RUN)) is RejectReason.UNKNOWN_TYPE
    assert _reason(decode(good, RUN, accept=[RigOutput])) is RejectReason.UNEXPECTED_TYPE
    assert _reason(decode(good, "another-run")) is RejectReason.WRONG_RUN
    assert _reason(decode(good, RUN, min_step=11)) is RejectReason.PAST_STEP
    assert _reason(decode(good, RUN, max_step=9)) is RejectReason.FUTURE_STEP
    ok = decode(good, RUN, accept=[NumericalOutput], min_step=10, max_step=10)
    assert isinstance(ok, Decoded)
    bad_code = encode(replace(SAMPLES[MessageType.COMMAND], action=77), RUN, 1, 1)
    assert _reason(decode(bad_code, RUN)) is RejectReason.BAD_CODE


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("kind", list(MessageType))
def test_non_finite_rejected_in_every_float_field(kind: MessageType, bad: float) -> None:
    msg = SAMPLES[kind]
    float_fields = [f.name for f in fields(msg) if f.metadata["wire"] == "d"]
    assert float_fields
    for name in float_fields:
        res = decode(encode(replace(msg, **{name: bad}), RUN, 4, 4), RUN)
        assert _reason(res) is RejectReason.NON_FINITE
        assert name in res.detail and res.step == 4


def test_huge_finite_values_are_not_mistaken_for_non_finite() -> None:
    msg = NumericalOutput(1.7e308, 1.7e308, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0, 0, 0)  # sum: inf
    res = decode(encode(msg, RUN, 1, 1), RUN)
    assert isinstance(res, Decoded) and res.msg == msg


def test_decoder_counts_by_reason() -> None:
    dec = Decoder(RUN, accept=[RigOutput])
    good = encode(SAMPLES[MessageType.RIG_OUTPUT], RUN, 1, 1)
    outcomes = [
        good,
        good,
        good[:5],
        good + b"x",
        b"\x09" + good[1:],
        encode(Command(CommandAction.START, Reason.NONE, 0.0), RUN, 1, 1),
    ]
    for data in outcomes:
        dec.decode(data)
    dec.decode(good, min_step=2)
    s = dec.stats
    assert s.accepted == 2
    assert s.rejected() == 5
    assert s.by_reason() == {
        "TRUNCATED": 1,
        "WRONG_SIZE": 1,
        "WRONG_VERSION": 1,
        "UNEXPECTED_TYPE": 1,
        "PAST_STEP": 1,
    }
    assert s.rejected(RejectReason.TRUNCATED) == 1 and s.rejected(RejectReason.NON_FINITE) == 0
    assert s.last is not None and s.last.reason is RejectReason.PAST_STEP
    assert s.as_dict()["rejected"] == 5


def test_shared_stats_between_decoders() -> None:
    stats = DecodeStats()
    a, b = Decoder(RUN, stats=stats), Decoder(None, stats=stats)
    a.decode(b"")
    b.decode(encode(Command(CommandAction.START, Reason.NONE, 0.0), "x", 0, 0))  # any run
    assert stats.accepted == 1 and stats.rejected() == 1


def test_bad_run_argument_is_a_programming_error() -> None:
    with pytest.raises(ValueError):
        Encoder(b"short")
    assert _reason(decode(b"", run=b"short")) is RejectReason.INTERNAL


def test_memoryview_and_bytearray_accepted() -> None:
    data = encode(SAMPLES[MessageType.COMMAND], RUN, 1, 1)
    assert isinstance(decode(memoryview(data), RUN), Decoded)
    assert isinstance(decode(bytearray(data), RUN), Decoded)


# --- property tests: no input makes a decoder raise --------------------------------------


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_raise(data: bytes) -> None:
    dec = Decoder(RUN)
    res = dec.decode(data)
    assert isinstance(res, (Decoded, Rejection))
    assert dec.stats.accepted + dec.stats.rejected() == 1


@st.composite
def _framed(draw: st.DrawFn) -> bytes:
    """A plausible header (right version, a real type, often the right size) + random payload."""
    kind = draw(st.sampled_from(list(MessageType)))
    size = message_size(kind) - HEADER_SIZE
    payload = draw(st.one_of(st.binary(min_size=size, max_size=size), st.binary(max_size=120)))
    tag = draw(st.one_of(st.just(run_tag(RUN)), st.binary(min_size=8, max_size=8)))
    step = draw(st.integers(0, 2**64 - 1))
    head = struct.pack("<BB", draw(st.sampled_from([WIRE_VERSION, 0, 255])), int(kind))
    return head + tag + struct.pack("<QQ", step, draw(st.integers(0, 2**64 - 1))) + payload


@settings(max_examples=600, deadline=None)
@given(_framed(), st.one_of(st.none(), st.integers(0, 2**64 - 1)))
def test_framed_random_payloads_never_raise(data: bytes, min_step: int | None) -> None:
    res = Decoder(RUN).decode(data, min_step=min_step)
    if isinstance(res, Decoded):  # then it really is a valid message of this run
        assert res.header.run_tag == run_tag(RUN)
        assert encode(res.msg, RUN, res.header.step, res.header.send_ns) == data
        for f in fields(res.msg):
            v = getattr(res.msg, f.name)
            assert not isinstance(v, float) or math.isfinite(v)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(list(MessageType)), st.data())
def test_single_byte_mutations_never_raise(kind: MessageType, data: st.DataObject) -> None:
    good = bytearray(encode(SAMPLES[kind], RUN, 5, 5))
    i = data.draw(st.integers(0, len(good) - 1))
    good[i] = data.draw(st.integers(0, 255))
    res = decode(bytes(good), RUN)
    assert isinstance(res, (Decoded, Rejection))


def test_a_text_field_is_utf8_padded_cut_at_a_character_and_checked() -> None:
    msg = Event(NodeId.RIG, Severity.FAULT, Reason.RIG_LINK_LOST, 0.0, "the server closed it")
    data = encode(msg, RUN, 3, 1)
    assert len(data) == message_size(Event)
    res = decode(data, RUN)
    assert isinstance(res, Decoded) and res.msg == msg
    long = Event(NodeId.RIG, Severity.FAULT, Reason.RIG_LINK_LOST, 0.0, "é" * 150)  # 300 bytes
    cut = decode(encode(long, RUN, 3, 1), RUN)
    assert isinstance(cut, Decoded) and cut.msg.message == "é" * 100  # type: ignore[attr-defined]
    bad = bytearray(data)
    bad[-200] = 0xFF  # the text's first byte: not UTF-8
    assert _reason(decode(bytes(bad), RUN)) is RejectReason.BAD_TEXT
