"""Frame layer of the rig's wire protocol: CRC-32 and COBS, bytes in, payloads out.

A frame on the wire is ``COBS(payload + CRC32(payload) as 4 bytes little-endian)``
followed by one 0x00 delimiter. COBS (consistent overhead byte stuffing) removes every
0x00 from the encoded bytes, so a 0x00 on the wire always ends a frame and a receiver
that lost its place finds it again at the next 0x00. The CRC is zlib's CRC-32 (the
IEEE 802.3 / ISO-HDLC variant; see PROTOCOL.md for its parameters and check value).
Pure functions and one small state machine, no I/O.

`encode_frame` raises `ValueError` for a payload that is empty or longer than
`MAX_PAYLOAD`. `FrameDecoder.feed` never raises on any input; it drops bad data and
counts what it dropped in `FrameDecoder.counters`. It recovers from:

- garbage before the first delimiter (a port opened mid-frame, power-up noise): the
  bytes up to the first 0x00 fail the COBS or CRC check and are discarded;
- garbage between frames: it is glued to the frame that follows it, which then fails
  its check and is lost; the decoder is in step again at that frame's delimiter (a
  sender that wants to protect the next frame sends an extra 0x00 first: empty frames
  are ignored and not counted as errors);
- flipped, changed, inserted or deleted bytes inside a frame: the COBS structure breaks
  (``cobs_errors``) or the CRC does not match (``crc_errors``);
- a 0x00 inserted into a frame: both halves fail (COBS, CRC or ``too_short``);
- a lost delimiter: two frames merge into one that fails its check (or is
  ``oversized``), both are lost and the decoder resynchronises at the next 0x00;
- a run of bytes without any 0x00 (a stuck line, wrong baud rate): once longer than the
  longest legal frame it is dropped as ``oversized`` and the bytes up to the next 0x00
  are discarded without being buffered, so memory stays bounded;
- frames too short to hold a CRC and one payload byte (``too_short``).

A corrupted frame is accepted only if its CRC-32 matches by chance (about 2**-32 for
random damage). On the decoded payload+CRC bytes CRC-32 detects every burst of up to 32
bits and every error of up to 4 bits at these lengths; a damaged data byte on the wire
stays one damaged byte after COBS decoding (unless it became 0x00, which splits the
frame), while a damaged code byte moves the implied zeros and almost always breaks the
COBS structure. The COBS decoding here is one-to-one for frames up to `MAX_ENCODED`
bytes (no 0xFF code fits), so an accepted frame always has exactly the bytes that
`encode_frame` makes of its payload.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, fields

MAX_PAYLOAD = 64
"""Largest payload in bytes; longer frames are refused by the encoder, dropped by the decoder."""

MIN_PAYLOAD = 1
"""Smallest payload in bytes."""

CRC_SIZE = 4
"""Bytes of CRC-32 after the payload, little-endian."""

MAX_ENCODED = MAX_PAYLOAD + CRC_SIZE + 1
"""Longest legal COBS-encoded frame in bytes, without its 0x00 delimiter (one byte of
COBS overhead covers up to 254 data bytes)."""

CRC32_CHECK = 0xCBF43926
"""zlib.crc32(b"123456789"): the standard check value of the CRC-32 used here."""

DELIMITER = b"\x00"


def crc32(data: bytes) -> int:
    """CRC-32 of ``data`` as zlib computes it (reflected, polynomial 0x04C11DB7, init and
    final XOR 0xFFFFFFFF)."""
    return zlib.crc32(data)


_CODE = [bytes((i,)) for i in range(256)]


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (any length); the result contains no 0x00 and no delimiter."""
    if type(data) is not bytes:
        data = bytes(data)
    code = _CODE
    if len(data) < 254:  # no group can reach 254 bytes: one code byte per zero, plus one
        return b"".join([code[len(part) + 1] + part for part in data.split(b"\x00")])
    out = bytearray()
    parts = data.split(b"\x00")
    last = len(parts) - 1
    for index, part in enumerate(parts):
        while len(part) >= 254:
            out.append(0xFF)
            out += part[:254]
            part = part[254:]
            if not part and index == last:
                return bytes(out)  # data ends with a full group: no final code byte
        out.append(len(part) + 1)
        out += part
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Invert `cobs_encode`; raise `ValueError` if ``data`` is not valid COBS."""
    if type(data) is not bytes:
        data = bytes(data)
    if 0 in data:
        raise ValueError(f"invalid COBS: 0x00 at offset {data.index(0)}")
    return _cobs_decode_no_zero(data)


def _cobs_decode_no_zero(data: bytes) -> bytes:
    # data holds no 0x00 (the frame decoder splits at them)
    n = len(data)
    i = 0
    if n < 255:  # a 0xFF code would need 254 more bytes: every group ends in a zero
        parts = []
        while i < n:
            end = i + data[i]
            if end > n:
                raise ValueError(f"invalid COBS: code byte {data[i]} at offset {i} of {n}")
            parts.append(data[i + 1 : end])
            i = end
        return b"\x00".join(parts)
    out = bytearray()
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            raise ValueError(f"invalid COBS: code byte {code} at offset {i} of {n}")
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """The wire bytes of one frame: COBS(payload + CRC-32 LE) + 0x00.

    Raises `ValueError` if the payload is empty or longer than `MAX_PAYLOAD` bytes.
    """
    size = len(payload)
    if not MIN_PAYLOAD <= size <= MAX_PAYLOAD:
        raise ValueError(f"payload length {size} outside {MIN_PAYLOAD}..{MAX_PAYLOAD} bytes")
    body = bytes(payload) + zlib.crc32(payload).to_bytes(4, "little")
    return cobs_encode(body) + DELIMITER


@dataclass
class FrameCounters:
    """What a `FrameDecoder` has seen since it was made (or `reset`).

    frames_ok: frames returned. crc_errors: frames whose CRC did not match.
    cobs_errors: frames that were not valid COBS. oversized: runs longer than
    `MAX_ENCODED` bytes without a delimiter. too_short: frames shorter than a CRC plus
    `MIN_PAYLOAD`. bytes_discarded: bytes thrown away (not counting delimiters).
    resyncs: times the decoder threw bytes away and started again after a delimiter
    (one per bad frame of any kind).
    """

    frames_ok: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    oversized: int = 0
    too_short: int = 0
    bytes_discarded: int = 0
    resyncs: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FrameDecoder:
    """Turns a byte stream into CRC-verified payloads; never raises, memory bounded.

    Feed it whatever the serial port returned, in pieces of any size; it returns the
    payloads of the frames completed by those bytes, in order. See the module docstring
    for what it recovers from.
    """

    def __init__(self) -> None:
        self.counters = FrameCounters()
        self._buf = bytearray()
        self._skipping = False  # inside an oversized run: discard up to the next 0x00

    def reset(self) -> None:
        """Forget any partial frame (e.g. after reopening the port); counters are kept."""
        self._buf.clear()
        self._skipping = False

    @property
    def pending(self) -> int:
        """Bytes of an unfinished frame held in the buffer."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes]:
        """Take the next bytes of the stream; return the payloads of the frames they complete."""
        out: list[bytes] = []
        if type(data) is not bytes:
            data = bytes(data)
        start = 0
        n = len(data)
        while start < n:
            end = data.find(0, start)
            if end < 0:
                self._take(data[start:])
                break
            if self._buf or self._skipping:
                self._take(data[start:end])
                chunk = bytes(self._buf)
                self._buf.clear()
            else:
                chunk = data[start:end]
            start = end + 1
            if self._skipping:
                self._skipping = False
                self.counters.resyncs += 1
            elif chunk:  # an empty chunk is an idle line or a sender's extra delimiter
                self._frame(chunk, out)
        return out

    def _take(self, piece: bytes) -> None:
        if not piece:
            return
        c = self.counters
        if self._skipping:
            c.bytes_discarded += len(piece)
            return
        self._buf += piece
        if len(self._buf) > MAX_ENCODED:
            c.oversized += 1
            c.bytes_discarded += len(self._buf)
            self._buf.clear()
            self._skipping = True

    def _frame(self, chunk: bytes, out: list[bytes]) -> None:
        c = self.counters
        if len(chunk) > MAX_ENCODED:
            c.oversized += 1
        else:
            try:
                body = _cobs_decode_no_zero(chunk)
            except ValueError:
                c.cobs_errors += 1
            else:
                if len(body) < CRC_SIZE + MIN_PAYLOAD:
                    c.too_short += 1
                else:
                    payload = body[:-CRC_SIZE]
                    if zlib.crc32(payload) == int.from_bytes(body[-CRC_SIZE:], "little"):
                        c.frames_ok += 1
                        out.append(payload)
                        return
                    c.crc_errors += 1
        c.bytes_discarded += len(chunk)
        c.resyncs += 1
