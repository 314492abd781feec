"""The golden vectors in firmware_protocol/vectors.json agree with the codec, both ways."""

import dataclasses
import json
import zlib
from pathlib import Path

import pytest

from firmware_protocol import codec, messages
from firmware_protocol.codec import MessageDecoder, decode_payload, encode, encode_payload
from firmware_protocol.framing import FrameDecoder

VECTORS = json.loads((Path(codec.__file__).parent / "vectors.json").read_text())

CONVERT = {
    "status": messages.Status,
    "faults": messages.Fault,
    "reason": messages.NackReason,
    "kind": messages.SimFaultKind,
    "telemetry_rates_hz": tuple,
    "loop_rates_hz": tuple,
    "gain": tuple,
    "transition": tuple,
    "correction": tuple,
    "features": messages.Feature,
    "reset_cause": messages.ResetCause,
    "phase": messages.LoopPhase,
    "flags": messages.LoopFlag,
    "stop_reason": messages.LoopStop,
    "mode": int,
}


def build(entry):
    cls = getattr(messages, entry["type"])
    values = {k: CONVERT[k](v) if k in CONVERT and v is not None else v for k, v in entry["fields"].items()}
    assert set(values) == {f.name for f in dataclasses.fields(cls)}
    return entry["seq"], cls(**values)


def by_name(entries):
    return pytest.mark.parametrize("entry", entries, ids=[e["name"] for e in entries])


def test_crc_check_value():
    check = VECTORS["crc32_check"]
    assert f"{zlib.crc32(check['input_ascii'].encode()):08x}" == check["crc_hex"]


def test_every_message_type_has_a_vector():
    assert {e["type"] for e in VECTORS["messages"]} == {cls.__name__ for cls in codec.TYPE_OF}


def test_the_vectors_are_of_this_protocol_version():
    assert VECTORS["protocol_version"] == messages.PROTOCOL_VERSION


def test_every_nack_reason_flag_and_enum_value_has_a_vector():
    fields = [e["fields"] for e in VECTORS["messages"]]
    assert {f["reason"] for f in fields if "reason" in f and "acked_type" in f} == {int(r) for r in messages.NackReason}
    seen_status = seen_faults = seen_features = 0
    for f in fields:
        seen_status |= f.get("status", 0)
        seen_faults |= f.get("faults", 0)
        seen_features |= f.get("features", 0)
    assert seen_status == sum(messages.Status) and seen_faults == sum(messages.Fault)
    assert seen_features == sum(messages.Feature)
    assert {f["kind"] for f in fields if "kind" in f} == {int(k) for k in messages.SimFaultKind}
    assert {f["reset_cause"] for f in fields if "reset_cause" in f} >= {1, 5, 6}
    assert {f["phase"] for f in fields if "phase" in f} == {int(s) for s in messages.LoopPhase}
    assert {f["stop_reason"] for f in fields if "stop_reason" in f} >= {0, 2, 11}
    flags = 0
    for f in fields:
        flags |= f.get("flags", 0) if "phase" in f else 0
    assert flags == sum(messages.LoopFlag)


@by_name(VECTORS["messages"])
def test_encoding_gives_the_vector_bytes(entry):
    seq, message = build(entry)
    assert encode_payload(message, seq).hex() == entry["payload_hex"]
    assert encode(message, seq).hex() == entry["frame_hex"]
    assert entry["payload_hex"][:2] == f"{entry['type_code']:02x}"


@by_name(VECTORS["messages"])
def test_decoding_the_vector_bytes_gives_the_message(entry):
    expected = build(entry)
    assert decode_payload(bytes.fromhex(entry["payload_hex"])) == expected
    assert MessageDecoder().feed(bytes.fromhex(entry["frame_hex"])) == [expected]
    assert FrameDecoder().feed(bytes.fromhex(entry["frame_hex"])) == [bytes.fromhex(entry["payload_hex"])]


@by_name(VECTORS["corrupted"])
def test_corrupted_streams_give_the_expected_outcome(entry):
    decoder = MessageDecoder()
    out = decoder.feed(bytes.fromhex(entry["stream_hex"]))
    assert out == [build(e) for e in entry["expected"]]
    counters = {k: v for k, v in dataclasses.asdict(decoder.counters).items() if v}
    assert counters == entry["counters"]
