"""CRC-32 + COBS framing: known vectors, encoder limits, decoder recovery and counters."""

import zlib

import pytest

from firmware_protocol.framing import (
    CRC32_CHECK,
    MAX_ENCODED,
    MAX_PAYLOAD,
    FrameDecoder,
    cobs_decode,
    cobs_encode,
    encode_frame,
)

# the examples from the COBS paper / Wikipedia
COBS_VECTORS = [
    ("00", "0101"),
    ("0000", "010101"),
    ("001100", "01021101"),
    ("11220033", "0311220233"),
    ("11223344", "0511223344"),
    ("11000000", "0211010101"),
    (bytes(range(1, 255)).hex(), "ff" + bytes(range(1, 255)).hex()),
    (bytes(range(0, 255)).hex(), "01ff" + bytes(range(1, 255)).hex()),
    (bytes(range(1, 256)).hex(), "ff" + bytes(range(1, 255)).hex() + "02ff"),
    ((bytes(range(2, 256)) + b"\x00").hex(), "ff" + bytes(range(2, 256)).hex() + "0101"),
    ((bytes(range(3, 256)) + b"\x00\x01").hex(), "fe" + bytes(range(3, 256)).hex() + "0201"),
]


def test_crc_is_zlib_crc32_with_the_standard_check_value():
    assert zlib.crc32(b"123456789") == CRC32_CHECK == 0xCBF43926


@pytest.mark.parametrize(("raw", "encoded"), COBS_VECTORS)
def test_cobs_known_vectors(raw, encoded):
    assert cobs_encode(bytes.fromhex(raw)).hex() == encoded
    assert cobs_decode(bytes.fromhex(encoded)).hex() == raw


def test_cobs_empty_input_is_empty_output():
    assert cobs_decode(b"") == b""


@pytest.mark.parametrize("bad", ["00", "03", "0311", "020011", "ff01", "0201ff"])
def test_cobs_decode_rejects_invalid_input(bad):
    with pytest.raises(ValueError, match="invalid COBS"):
        cobs_decode(bytes.fromhex(bad))


def test_encode_frame_layout():
    frame = encode_frame(b"\x02\x05\x00")
    crc = zlib.crc32(b"\x02\x05\x00").to_bytes(4, "little")
    assert frame == cobs_encode(b"\x02\x05\x00" + crc) + b"\x00"
    assert frame.count(0) == 1 and frame.endswith(b"\x00")


@pytest.mark.parametrize("size", [0, MAX_PAYLOAD + 1, 300])
def test_encode_frame_refuses_bad_sizes(size):
    with pytest.raises(ValueError, match="payload length"):
        encode_frame(bytes(size))


def test_largest_frame_fits_max_encoded():
    frame = encode_frame(b"\x01" * MAX_PAYLOAD)
    assert len(frame) - 1 == MAX_ENCODED
    assert FrameDecoder().feed(frame) == [b"\x01" * MAX_PAYLOAD]


def test_byte_by_byte_feeding():
    frames = [encode_frame(bytes([i, 0, i])) for i in range(1, 6)]
    decoder = FrameDecoder()
    out = []
    for byte in b"".join(frames):
        out += decoder.feed(bytes([byte]))
    assert out == [bytes([i, 0, i]) for i in range(1, 6)]
    assert decoder.counters.frames_ok == 5
    assert decoder.pending == 0


def test_garbage_before_first_frame_is_counted_and_skipped():
    decoder = FrameDecoder()
    good = encode_frame(b"hello")
    out = decoder.feed(b"\x13\x37\x42\x00" + good)
    assert out == [b"hello"]
    c = decoder.counters
    assert c.frames_ok == 1
    assert c.cobs_errors + c.crc_errors + c.too_short == 1
    assert c.bytes_discarded == 3 and c.resyncs == 1


def test_garbage_glued_to_a_frame_costs_that_frame_only():
    decoder = FrameDecoder()
    a, b, c = (encode_frame(p) for p in (b"a1", b"b2", b"c3"))
    assert decoder.feed(a + b"\x55\x66" + b + c) == [b"a1", b"c3"]
    assert decoder.counters.resyncs == 1


def test_extra_delimiters_are_ignored():
    decoder = FrameDecoder()
    assert decoder.feed(b"\x00\x00" + encode_frame(b"x") + b"\x00") == [b"x"]
    assert decoder.counters.resyncs == 0 and decoder.counters.bytes_discarded == 0


def test_crc_error_counted():
    frame = bytearray(encode_frame(b"payload"))
    frame[2] ^= 0x01
    decoder = FrameDecoder()
    assert decoder.feed(bytes(frame)) == []
    assert decoder.counters.crc_errors == 1
    assert decoder.counters.bytes_discarded == len(frame) - 1


def test_cobs_error_counted():
    decoder = FrameDecoder()
    assert decoder.feed(b"\x09\x01\x02\x00") == []
    assert decoder.counters.cobs_errors == 1


def test_too_short_counted():
    decoder = FrameDecoder()
    assert decoder.feed(cobs_encode(b"\x01\x02\x03\x04") + b"\x00") == []
    assert decoder.counters.too_short == 1


def test_oversized_run_is_dropped_without_buffering_it():
    decoder = FrameDecoder()
    for _ in range(100):
        assert decoder.feed(b"\x01" * 50) == []
        assert decoder.pending <= MAX_ENCODED
    assert decoder.counters.oversized == 1
    assert decoder.feed(b"\x00" + encode_frame(b"ok")) == [b"ok"]
    c = decoder.counters
    assert c.bytes_discarded == 5000 and c.resyncs == 1 and c.frames_ok == 1


def test_oversized_frame_in_one_piece():
    decoder = FrameDecoder()
    long_frame = cobs_encode(b"\x07" * (MAX_PAYLOAD + 5)) + b"\x00"
    assert decoder.feed(long_frame + encode_frame(b"ok")) == [b"ok"]
    assert decoder.counters.oversized == 1


def test_reset_forgets_partial_frame():
    decoder = FrameDecoder()
    frame = encode_frame(b"abc")
    decoder.feed(frame[:3])
    decoder.reset()
    assert decoder.pending == 0
    assert decoder.feed(frame[3:]) == []
    assert decoder.feed(frame) == [b"abc"]


def test_counters_as_dict_names_every_counter():
    names = set(FrameDecoder().counters.as_dict())
    assert {"frames_ok", "crc_errors", "cobs_errors", "oversized", "too_short",
            "bytes_discarded", "resyncs"} <= names
