"""Property tests: round trips, garbage on the line, corrupted frames, oversized frames."""

import dataclasses

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_protocol.codec import MessageDecoder, decode_payload, encode, encode_payload, quantize
from firmware_protocol.framing import MAX_ENCODED, FrameDecoder, cobs_decode, cobs_encode, encode_frame
from firmware_protocol.messages import Ping
from tests.firmware_protocol.strategies import messages, near_micro, seqs

SETTINGS = settings(deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.binary(max_size=600))
def test_cobs_round_trip_any_length(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


@SETTINGS
@given(messages(), seqs)
def test_round_trip_of_values_on_the_grid(message, seq):
    assert MessageDecoder().feed(encode(message, seq)) == [(seq, message)]


@SETTINGS
@given(messages(near_micro()), seqs)
def test_round_trip_of_any_value_is_its_quantized_form(message, seq):
    seq_out, decoded = decode_payload(encode_payload(message, seq))
    assert seq_out == seq
    assert decoded == quantize(message)
    assert quantize(decoded) == decoded
    assert encode(decoded, seq) == encode(message, seq)
    for f in dataclasses.fields(message):
        before, after = getattr(message, f.name), getattr(decoded, f.name)
        if isinstance(before, float):
            step = 1e-3 if f.name == "watchdog_s" else 1e-6
            assert abs(before - after) <= step / 2 * (1 + 1e-9) + abs(before) * 1e-15


garbage = st.binary(max_size=90)


@SETTINGS
@given(st.lists(st.tuples(messages(), seqs, garbage), min_size=1, max_size=12), st.data())
def test_garbage_between_frames(items, data):
    """Frames preceded by a delimiter (or at the start) all come out, nothing raises."""
    stream = bytearray()
    expected = []
    for message, seq, junk in items:
        stream += junk
        frame = encode(message, seq)
        if not stream or stream[-1] == 0:
            expected.append((seq, message))
        stream += frame
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    decoder = MessageDecoder()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)]):
        out += decoder.feed(bytes(stream[a:b]))
    assert out == expected
    assert decoder.counters.frames_ok == len(expected)


@SETTINGS
@given(st.lists(st.tuples(messages(), seqs, garbage), min_size=1, max_size=12))
def test_garbage_ending_in_a_delimiter_costs_no_frame(items):
    stream = b"".join(junk + b"\x00" + encode(message, seq) for message, seq, junk in items)
    assert MessageDecoder().feed(stream) == [(seq, message) for message, seq, _ in items]


def _mutations():
    flip = st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7))
    change = st.tuples(st.just("change"), st.integers(0, 10**6), st.integers(1, 255))
    truncate = st.tuples(st.just("truncate"), st.integers(0, 10**6), st.just(0))
    insert = st.tuples(st.just("insert"), st.integers(0, 10**6), st.integers(0, 255))
    delete = st.tuples(st.just("delete"), st.integers(0, 10**6), st.just(0))
    return st.lists(st.one_of(flip, change, truncate, insert, delete), min_size=1, max_size=4)


def _mutate(frame: bytes, ops) -> bytes:
    b = bytearray(frame)
    for op, pos, arg in ops:
        if op == "insert":
            b.insert(pos % (len(b) + 1), arg)
            continue
        if not b:
            continue
        i = pos % len(b)
        if op == "flip":
            b[i] ^= 1 << arg
        elif op == "change":
            b[i] ^= arg
        elif op == "truncate":
            del b[i:]
        elif op == "delete":
            del b[i]
    return bytes(b)


@settings(deadline=None, max_examples=300)
@given(messages(), seqs, _mutations())
def test_corrupted_frame_is_never_accepted_as_another_message(message, seq, ops):
    frame = encode(message, seq)
    mutated = _mutate(frame, ops)
    follower = encode(Ping(), 7)
    stream = mutated + b"\x00" + follower
    out = MessageDecoder().feed(stream)
    assert out[-1] == (7, Ping())
    for item in out[:-1]:
        # only the original, and only if its frame bytes are in the stream intact
        assert item == (seq, message) and frame in stream
    if frame not in stream:
        assert out == [(7, Ping())]


@SETTINGS
@given(st.binary(min_size=MAX_ENCODED + 1, max_size=3000).map(lambda b: b.replace(b"\x00", b"\x01")), st.data())
def test_oversized_runs_are_dropped_and_counted(blob, data):
    decoder = FrameDecoder()
    cuts = sorted(data.draw(st.lists(st.integers(0, len(blob)), max_size=6)))
    for a, b in zip([0, *cuts], [*cuts, len(blob)]):
        assert decoder.feed(blob[a:b]) == []
        assert decoder.pending <= MAX_ENCODED
    assert decoder.feed(b"\x00" + encode_frame(b"after")) == [b"after"]
    assert decoder.counters.oversized == 1
    assert decoder.counters.bytes_discarded == len(blob)


@SETTINGS
@given(st.binary(max_size=400))
def test_decoders_never_raise_on_arbitrary_bytes(data):
    FrameDecoder().feed(data)
    decoder = MessageDecoder()
    for item in decoder.feed_items(data):
        assert isinstance(item, (tuple, ValueError))
