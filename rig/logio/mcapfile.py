"""MCAP files read record by record, every length checked before anything is allocated.

The parser under rig's log reader (`rig.logio.reader`) and `rig recover`
(`rig.logio.recover`); the writer stays the `mcap` package's. Written from the MCAP
specification (https://mcap.dev/spec) for the records rig's logs hold, instead of using
the `mcap` package's reader, because that reader allocates whatever a length field
says: a chunk length of 2**40 in a damaged file is a MemoryError, a zstd frame that
declares a huge content size is allocated whole, and even its 4 GiB record limit lets a
flipped byte take 4 GiB. Here:

- a record's length must fit in the bytes left in the file (or in its chunk) and stay
  under `MAX_RECORD_BYTES`; every string, map and byte field must fit in its record;
- a chunk's uncompressed size stays under `MAX_CHUNK_BYTES` and it is decompressed
  through a bounded stream, never to more than it declares;
- chunk, attachment and data-section CRCs are checked (`Scanner.data_crc` is computed
  as the records go by);
- a reserved opcode (0x00, 0x10-0x7F) is damage; private ones (0x80-0xFF) are skipped,
  as the specification says.

So memory is bounded by the largest record, never by a length field, and time by the
file's size. rig's own logs hold chunks of at most 4 MiB uncompressed (half a second of
telemetry is about 50 KiB) and attachments of a few KiB.

Failure modes: `Malformed(offset, words)` when the bytes at ``offset`` are not what the
specification allows (``words``: what is wrong, in our words, e.g. "a chunk fails its
CRC check"); `EndOfData`, a `Malformed`, when the file ends inside a record.
"""

from __future__ import annotations

import io
import re
import struct
import zlib
from typing import BinaryIO, Iterator, NamedTuple

MAGIC = b"\x89MCAP0\r\n"

HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS = 0x07, 0x08, 0x09, 0x0A, 0x0B
METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0C, 0x0D, 0x0E, 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))

MAX_RECORD_BYTES = 64 * 1024 * 1024
"""The largest record read (a chunk, an attachment): 16 times rig's own chunk size."""

MAX_CHUNK_BYTES = 64 * 1024 * 1024
"""The largest uncompressed chunk decompressed."""

_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")
_MESSAGE_HEAD = struct.Struct("<HIQQ")


class Malformed(Exception):
    """The bytes at ``offset`` are not what MCAP allows; ``words`` says what, in our words."""

    def __init__(self, offset: int, words: str):
        super().__init__(f"at byte {offset}: {words}")
        self.offset = offset
        self.words = words


class EndOfData(Malformed):
    """The file ends inside a record (cut off)."""


class Header(NamedTuple):
    profile: str
    library: str


class Schema(NamedTuple):
    id: int
    name: str
    encoding: str
    data: bytes


class Channel(NamedTuple):
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


class Message(NamedTuple):
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


class Chunk(NamedTuple):
    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data: bytes


class Metadata(NamedTuple):
    name: str
    metadata: dict[str, str]


class Attachment(NamedTuple):
    log_time: int
    create_time: int
    name: str
    media_type: str
    data: bytes


class DataEnd(NamedTuple):
    data_section_crc: int


class Footer(NamedTuple):
    summary_start: int
    summary_offset_start: int
    summary_crc: int


class Record(NamedTuple):
    """One top-level record: where it starts, its opcode, its body (empty when skipped)."""

    offset: int
    opcode: int
    body: bytes
    end: int


class _Cursor:
    """Bounded reading of one record's body; ``base`` is its file (or chunk) offset."""

    __slots__ = ("data", "pos", "base")

    def __init__(self, data: bytes, base: int):
        self.data = data
        self.pos = 0
        self.base = base

    def _take(self, n: int, what: str) -> bytes:
        if n > len(self.data) - self.pos:
            raise Malformed(self.base + self.pos, f"a record's {what} runs past its end (a length field is impossible)")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: struct.Struct, what: str) -> tuple:
        if fmt.size > len(self.data) - self.pos:
            raise Malformed(self.base + self.pos, f"a record's {what} runs past its end (a length field is impossible)")
        values = fmt.unpack_from(self.data, self.pos)
        self.pos += fmt.size
        return values

    def u16(self, what: str) -> int:
        return self.unpack(_U16, what)[0]

    def u32(self, what: str) -> int:
        return self.unpack(_U32, what)[0]

    def u64(self, what: str) -> int:
        return self.unpack(_U64, what)[0]

    def string(self, what: str) -> str:
        raw = self._take(self.u32(what), what)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise Malformed(self.base + self.pos, "a record's text is not UTF-8") from None

    def bytes32(self, what: str) -> bytes:
        return self._take(self.u32(what), what)

    def bytes64(self, what: str) -> bytes:
        return self._take(self.u64(what), what)

    def string_map(self, what: str) -> dict[str, str]:
        inner = _Cursor(self.bytes32(what), self.base + self.pos)
        out: dict[str, str] = {}
        while inner.pos < len(inner.data):
            key = inner.string(what)
            out[key] = inner.string(what)
        return out

    def rest(self) -> bytes:
        out = self.data[self.pos :]
        self.pos = len(self.data)
        return out


_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def parse_header(body: bytes, offset: int) -> Header:
    c = _Cursor(body, offset)
    return Header(c.string("profile"), c.string("library"))


def parse_schema(body: bytes, offset: int) -> Schema:
    c = _Cursor(body, offset)
    return Schema(c.u16("schema id"), c.string("schema name"), c.string("schema encoding"), c.bytes32("schema data"))


def parse_channel(body: bytes, offset: int) -> Channel:
    c = _Cursor(body, offset)
    return Channel(c.u16("channel id"), c.u16("schema id"), c.string("topic"), c.string("message encoding"), c.string_map("metadata"))


def parse_message(body: bytes, offset: int) -> Message:
    c = _Cursor(body, offset)
    channel_id, sequence, log_time, publish_time = c.unpack(_MESSAGE_HEAD, "message header")
    return Message(channel_id, sequence, log_time, publish_time, c.rest())


def parse_chunk(body: bytes, offset: int) -> Chunk:
    c = _Cursor(body, offset)
    start, end, size, crc, compression_length = c.unpack(_CHUNK_HEAD, "chunk header")
    try:
        compression = c._take(compression_length, "compression").decode("utf-8")
    except UnicodeDecodeError:
        raise Malformed(offset, "a record's text is not UTF-8") from None
    return Chunk(start, end, size, crc, compression, c.bytes64("chunk data"))


def parse_metadata(body: bytes, offset: int) -> Metadata:
    c = _Cursor(body, offset)
    return Metadata(c.string("metadata name"), c.string_map("metadata"))


def parse_attachment(body: bytes, offset: int, *, validate_crc: bool = True) -> Attachment:
    c = _Cursor(body, offset)
    log_time, create_time = c.u64("attachment time"), c.u64("attachment time")
    name, media_type = c.string("attachment name"), c.string("media type")
    data = c.bytes64("attachment data")
    covered = c.pos
    crc = c.u32("attachment CRC")
    if validate_crc and crc != 0 and zlib.crc32(body[:covered]) != crc:
        raise Malformed(offset, "an attachment fails its CRC check")
    return Attachment(log_time, create_time, name, media_type, data)


def parse_data_end(body: bytes, offset: int) -> DataEnd:
    return DataEnd(_Cursor(body, offset).u32("data section CRC"))


def parse_footer(body: bytes, offset: int) -> Footer:
    c = _Cursor(body, offset)
    return Footer(c.u64("summary start"), c.u64("summary offset start"), c.u32("summary CRC"))


def decompress(chunk: Chunk, offset: int, *, validate_crc: bool = True) -> bytes:
    """The records of ``chunk`` (at file ``offset``), decompressed within its declared size
    (`MAX_CHUNK_BYTES` at most) and checked against its CRC."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise Malformed(offset, f"a chunk claims {size:,} bytes uncompressed, more than {MAX_CHUNK_BYTES:,} (a length field is impossible)")
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        data = _zstd(chunk.data, size, offset)
    elif chunk.compression == "lz4":
        data = _lz4(chunk.data, size, offset)
    else:
        raise Malformed(offset, f"a chunk is compressed with {chunk.compression!r}, which rig does not read (zstd, lz4 or none)")
    if len(data) != size:
        raise Malformed(offset, "a chunk does not decompress to its declared size")
    if validate_crc and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise Malformed(offset, "a chunk fails its CRC check")
    return data


def _zstd(data: bytes, size: int, offset: int) -> bytes:
    import zstandard

    pieces, got = [], 0
    try:
        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True) as stream:
            while got <= size:
                piece = stream.read(size + 1 - got)
                if not piece:
                    break
                pieces.append(piece)
                got += len(piece)
    except zstandard.ZstdError:
        raise Malformed(offset, "a chunk does not decompress") from None
    return b"".join(pieces)


def _lz4(data: bytes, size: int, offset: int) -> bytes:
    import lz4.frame

    try:
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    except RuntimeError:
        raise Malformed(offset, "a chunk does not decompress") from None


def inner_records(data: bytes, offset: int) -> Iterator[tuple[int, int, bytes]]:
    """(opcode, position in the chunk, body) of every record in a decompressed chunk at
    file ``offset``; `Malformed` where a length does not fit."""
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < _RECORD_HEAD.size:
            raise Malformed(offset, "a chunk ends inside a record header (a length field is impossible)")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        start = pos + _RECORD_HEAD.size
        if length > end - start:
            raise Malformed(offset, "a record's length field is impossible (it runs past the end of its chunk)")
        yield opcode, pos, data[start : start + length]
        pos = start + length


class Scanner:
    """The top-level records of an MCAP file, in file order, from ``start`` (after the
    magic); `records` stops after the footer, or raises `EndOfData` where the file ends
    inside a record and `Malformed` where a record cannot be one.

    skip: opcodes whose bodies are seeked over (``body`` empty), e.g. chunks when only
    metadata is wanted; then `data_crc` is None. Otherwise `data_crc` is the CRC-32 of
    every byte before the record being read (the data section's, at the DataEnd record).
    """

    def __init__(self, stream: BinaryIO, size: int, *, start: int = len(MAGIC), skip: frozenset[int] = frozenset()):
        self.stream = stream
        self.size = size
        self.position = start
        self.skip = skip
        self.data_crc: int | None = None
        if not skip:
            stream.seek(0)
            self.data_crc = zlib.crc32(stream.read(start))
        stream.seek(start)

    def records(self) -> Iterator[Record]:
        while True:
            record = self.read_at(self.position)
            self.position = record.end
            yield record
            if record.opcode == FOOTER:
                return

    def read_at(self, offset: int) -> Record:
        """The record starting at ``offset`` (the stream is positioned there)."""
        if self.size - offset < _RECORD_HEAD.size:
            raise EndOfData(offset, "the file ends inside a record header")
        self.stream.seek(offset)
        head = self.stream.read(_RECORD_HEAD.size)
        opcode, length = _RECORD_HEAD.unpack(head)
        if opcode not in KNOWN_OPCODES and opcode < 0x80:
            raise Malformed(offset, f"opcode {opcode:#04x} is not a record (a byte changed, or garbage where a record should be)")
        left = self.size - offset - _RECORD_HEAD.size
        if length > left:
            raise EndOfData(offset, f"a record claims {length:,} bytes but the file has {left:,} left")
        if length > MAX_RECORD_BYTES:
            raise Malformed(offset, f"a record claims {length:,} bytes, more than {MAX_RECORD_BYTES:,} (a length field is impossible)")
        end = offset + _RECORD_HEAD.size + length
        if opcode in self.skip:
            self.data_crc = None
            self.stream.seek(end)
            return Record(offset, opcode, b"", end)
        body = self.stream.read(length)
        if len(body) != length:  # the file shrank while it was read
            raise EndOfData(offset, "the file ends inside a record")
        if self.data_crc is not None and opcode != DATA_END:
            self.data_crc = zlib.crc32(body, zlib.crc32(head, self.data_crc))
        return Record(offset, opcode, body, end)


_CHUNK_CANDIDATE = re.compile(
    rb"\x06.{8}.{8}.{8}.{8}.{4}(?:\x00\x00\x00\x00|\x04\x00\x00\x00zstd|\x03\x00\x00\x00lz4)", re.DOTALL
)


def find_next_chunk(stream: BinaryIO, size: int, start: int, *, window: int = 1 << 20) -> Iterator[int]:
    """File offsets at or after ``start`` where a chunk record may begin (its opcode and a
    known compression name at the right places), in order: candidates for resuming after
    damage; each must still be read and checked."""
    position = start
    overlap = _CHUNK_CANDIDATE.pattern.count(b".") + 16
    while position < size:
        stream.seek(position)
        data = stream.read(min(window + overlap, size - position))
        if not data:
            return
        for match in _CHUNK_CANDIDATE.finditer(data):
            if match.start() < window or position + len(data) >= size:
                yield position + match.start()
        position += window


__all__ = [
    "ATTACHMENT",
    "CHANNEL",
    "CHUNK",
    "DATA_END",
    "FOOTER",
    "HEADER",
    "MAGIC",
    "MAX_CHUNK_BYTES",
    "MAX_RECORD_BYTES",
    "MESSAGE",
    "METADATA",
    "SCHEMA",
    "EndOfData",
    "Malformed",
    "Scanner",
    "decompress",
    "find_next_chunk",
    "inner_records",
    "parse_attachment",
    "parse_channel",
    "parse_chunk",
    "parse_data_end",
    "parse_footer",
    "parse_header",
    "parse_message",
    "parse_metadata",
    "parse_schema",
]
