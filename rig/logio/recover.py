"""`recover`: rebuild a complete, indexed MCAP file from one that was cut short or damaged.

A log whose writer was killed (SIGKILL, power loss, a crash) has no summary, indexes or
footer, and its last chunk may be partial; the seeking reader then fails with a
misleading error. `recover` reads the file record by record (`rig.logio.mcapfile`: every
length checked against the file's size, chunk CRCs checked) and copies every schema,
channel, message (keeping log time, publish time and sequence), metadata record and
attachment it can read into a new file, until the file ends. Damage does not end it:

- a chunk that fails its CRC or does not decompress (a byte changed on the disk) is
  skipped, and reading goes on with the record after it;
- a chunk whose record length is wrong (a changed byte in the length field) is read by
  its own inner lengths when those fit and its data decompresses and passes its CRC,
  so nothing of it is lost;
- anywhere else that the bytes are not a record (a length field that cannot be, an
  opcode that is not one), reading resumes at the next place where a whole chunk reads
  and passes its CRC (`rig.logio.mcapfile.find_next_chunk`).

So every message outside the damaged bytes is kept. The new file is written next to the
output and renamed into place only when complete (`rig.files.writing`), so a failed
recovery leaves nothing half-written. A ``recovery`` metadata record says what was copied
and why. A complete input is copied whole (``complete`` is then True).

Failure modes: `DataError` naming the input when it is missing, unreadable, not a
regular file, empty, not an MCAP file, or holds no message at all (killed before its
first flush); the output's path problems are `LogPathError`s (exists without
``overwrite``, no directory, permission, a full disk); `UsageError` when input and output
are the same file.
"""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass, field
from pathlib import Path

from rig.errors import DataError, LogPathError, UsageError
from rig.files import open_input, writing
from rig.logio import mcapfile
from rig.logio.mcapfile import MAGIC, EndOfData, Malformed
from rig.logio.writer import LIBRARY, metadata_strings, new_writer


@dataclass
class RecoveryReport:
    """What `recover` copied: messages per topic, the time span, and how reading ended."""

    source: str
    output: str
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    metadata: int = 0
    attachments: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    complete: bool = False
    stopped_by: str = ""
    """Empty for a complete input; else why reading ended, in words: "the file ends inside a
    record (cut off by a crash): N messages recovered up to byte B", or damaged data."""
    stopped_at_byte: int | None = None
    """The end of the last record read whole, when reading stopped early."""
    damaged_chunks: list[int] = field(default_factory=list)
    """File offsets of chunks skipped because they fail their CRC or do not decompress."""


def recover(in_path: str | Path, out_path: str | Path, *, overwrite: bool = False) -> RecoveryReport:
    """Copy every readable record of ``in_path`` into a new complete file ``out_path``."""
    in_path, out_path = Path(in_path), Path(out_path)
    try:
        source = open_input(in_path, "recording")
    except FileNotFoundError:
        raise DataError(f"{in_path}: no such recording") from None
    except OSError as exc:
        raise DataError(f"{in_path}: cannot read: {exc.strerror}") from None
    with source:
        size = os.fstat(source.fileno()).st_size
        if out_path.exists() and os.path.samefile(in_path, out_path):
            raise UsageError(f"{out_path}: the output must be a new file, not the input itself")
        if size == 0:
            raise DataError(f"{in_path}: empty file: the recorder was stopped before anything reached the disk")
        if out_path.exists() and not overwrite:
            raise LogPathError(f"{out_path}: already exists; refusing to overwrite it")
        if source.read(len(MAGIC)) != MAGIC:
            raise DataError(f"{in_path}: not an MCAP file (wrong magic bytes); nothing to recover")
        report = RecoveryReport(source=str(in_path), output=str(out_path))
        with writing(out_path, durable=True, overwrite=overwrite) as sink:
            _Copy(in_path, source, size, sink, report).run()
    return report


class _Copy:
    """One recovery: the reading position, the new file's writer and what was copied."""

    def __init__(self, in_path: Path, source, size: int, sink, report: RecoveryReport):
        self.in_path = in_path
        self.scanner = mcapfile.Scanner(source, size)
        self.size = size
        self.report = report
        self.writer = new_writer(sink)
        self.started = False
        self.schema_ids: dict[int, int] = {}
        self.channels: dict[int, tuple[int, str]] = {}
        self.pending: list[mcapfile.Metadata] = []
        self.damaged: list[tuple[int, str]] = []
        self.skipped: list[tuple[int, int, str]] = []
        self.cut = ""

    def run(self) -> None:
        position = len(MAGIC)
        while position is not None:
            position = self._step(position)
        self._finish()

    def _step(self, position: int) -> int | None:
        """Copy the record at ``position``; where reading goes on (None: the end)."""
        try:
            record = self.scanner.read_at(position)
        except EndOfData as exc:
            chunk = self._chunk_by_fields(position)
            if chunk is not None:
                return self._copy_chunk(*chunk, position)
            resume = self._resume_after(position)
            if resume is None:
                self.cut = f"the file ends inside a record (cut off by a crash): {self.report.messages} messages recovered up to byte {position}"
                self.report.stopped_at_byte = position
                return None
            self.skipped.append((position, resume, exc.words))
            return resume
        except Malformed as exc:
            resume = self._resume_after(position)
            self.skipped.append((position, resume if resume is not None else self.size, exc.words))
            return resume
        opcode, body = record.opcode, record.body
        try:
            if opcode == mcapfile.HEADER:
                header = mcapfile.parse_header(body, position)
                self._start(header.profile)
            elif opcode == mcapfile.CHUNK:
                return self._chunk_record(record)
            elif opcode in (mcapfile.SCHEMA, mcapfile.CHANNEL, mcapfile.MESSAGE):
                self._inner(opcode, body, position)
            elif opcode == mcapfile.METADATA:
                self.pending.append(mcapfile.parse_metadata(body, position))
            elif opcode == mcapfile.ATTACHMENT:
                found = mcapfile.parse_attachment(body, position)
                self._start("")
                self.writer.add_attachment(found.create_time, found.log_time, found.name, found.media_type, found.data)
                self.report.attachments += 1
            elif opcode == mcapfile.DATA_END:
                expected = mcapfile.parse_data_end(body, position).data_section_crc
                crc_ok = expected == 0 or self.scanner.data_crc is None or expected == self.scanner.data_crc
                self.report.complete = crc_ok and not self.damaged and not self.skipped
                if not crc_ok and not self.damaged and not self.skipped:
                    self.skipped.append((position, position, "the data section fails its CRC check: a byte outside the messages changed"))
            elif opcode == mcapfile.FOOTER:
                return None
        except Malformed as exc:
            self.skipped.append((position, record.end, exc.words))
        return record.end

    def _start(self, profile: str) -> None:
        if not self.started:
            self.writer.start(profile=profile, library=LIBRARY)
            self.started = True

    def _inner(self, opcode: int, body, offset: int) -> None:
        """A schema, channel or message record (in a chunk or not)."""
        self._start("")
        report = self.report
        if opcode == mcapfile.MESSAGE:
            message = mcapfile.parse_message(bytes(body), offset)
            if message.channel_id not in self.channels:
                return  # its channel record was lost: the message cannot be interpreted
            new_id, topic = self.channels[message.channel_id]
            self.writer.add_message(new_id, message.log_time, message.data, message.publish_time, message.sequence)
            report.messages += 1
            report.per_topic[topic] = report.per_topic.get(topic, 0) + 1
            if report.first_log_time_ns is None or message.log_time < report.first_log_time_ns:
                report.first_log_time_ns = message.log_time
            if report.last_log_time_ns is None or message.log_time > report.last_log_time_ns:
                report.last_log_time_ns = message.log_time
        elif opcode == mcapfile.SCHEMA:
            schema = mcapfile.parse_schema(bytes(body), offset)
            if schema.id not in self.schema_ids:
                self.schema_ids[schema.id] = self.writer.register_schema(schema.name, schema.encoding, schema.data)
        elif opcode == mcapfile.CHANNEL:
            channel = mcapfile.parse_channel(bytes(body), offset)
            if channel.id not in self.channels:
                new_schema = self.schema_ids.get(channel.schema_id, 0)
                new_id = self.writer.register_channel(channel.topic, channel.message_encoding, new_schema, dict(channel.metadata))
                self.channels[channel.id] = (new_id, channel.topic)

    def _chunk_record(self, record: mcapfile.Record) -> int:
        """A chunk record: by its record length, else by its own inner lengths."""
        try:
            chunk = mcapfile.parse_chunk(record.body, record.offset)
            data = mcapfile.decompress(chunk, record.offset)
        except Malformed as exc:
            by_fields = self._chunk_by_fields(record.offset)
            if by_fields is not None:
                return self._copy_chunk(*by_fields, record.offset)
            self.damaged.append((record.offset, exc.words))
            if self._plausible_record(record.end):
                return record.end
            resume = self._resume_after(record.offset)
            return resume if resume is not None else self.size
        end = record.end
        implied = record.offset + 9 + _CHUNK_FIXED + len(chunk.compression) + len(chunk.data)
        if implied != end and self._plausible_record(implied) and not self._plausible_record(end):
            end = implied  # a wrong record length: its own inner lengths are right
        return self._copy_chunk(data, end, record.offset)

    def _copy_chunk(self, data: bytes, end: int, offset: int) -> int:
        try:
            for opcode, _pos, body in mcapfile.inner_records(memoryview(data), offset):
                if opcode in (mcapfile.SCHEMA, mcapfile.CHANNEL, mcapfile.MESSAGE):
                    self._inner(opcode, body, offset)
        except Malformed as exc:  # a chunk written without a CRC, damaged inside: keep what came before
            self.damaged.append((offset, exc.words))
        return end

    def _chunk_by_fields(self, offset: int) -> tuple[bytes, int] | None:
        """(decompressed data, end) of a chunk at ``offset`` read by its inner lengths (its
        record length ignored), when they fit in the file and it passes its CRC; else None."""
        stream = self.scanner.stream
        if self.size - offset < 9 + _CHUNK_FIXED:
            return None
        stream.seek(offset)
        head = stream.read(9 + _CHUNK_FIXED + 16)
        if head[:1] != bytes([mcapfile.CHUNK]) or len(head) < 9 + _CHUNK_FIXED:
            return None
        compression_length = int.from_bytes(head[9 + 28 : 9 + 32], "little")
        if compression_length > 16:
            return None
        start = 9 + 32 + compression_length
        stream.seek(offset + start)
        raw = stream.read(8)
        if len(raw) < 8:
            return None
        records_length = int.from_bytes(raw, "little")
        end = offset + start + 8 + records_length
        if end > self.size or records_length > mcapfile.MAX_RECORD_BYTES:
            return None
        stream.seek(offset + 9)
        body = stream.read(end - offset - 9)
        try:
            chunk = mcapfile.parse_chunk(body, offset)
            if chunk.uncompressed_crc == 0:
                return None  # nothing to confirm that these bytes are a chunk
            return mcapfile.decompress(chunk, offset), end
        except Malformed:
            return None

    def _plausible_record(self, offset: int) -> bool:
        """Whether a record can start at ``offset`` (a known opcode, a length that fits)."""
        if offset == self.size - len(MAGIC):
            return True  # the closing magic
        try:
            record_head = self.scanner.stream
            record_head.seek(offset)
            head = record_head.read(9)
        except (OSError, ValueError):
            return False
        if len(head) < 9 or head[0] not in mcapfile.KNOWN_OPCODES:
            return False
        return int.from_bytes(head[1:], "little") <= self.size - offset - 9

    def _resume_after(self, offset: int) -> int | None:
        """The first place after ``offset`` where a whole chunk reads and passes its CRC."""
        for candidate in mcapfile.find_next_chunk(self.scanner.stream, self.size, offset + 1):
            if self._chunk_by_fields(candidate) is not None:
                return candidate
        return None

    def _finish(self) -> None:
        report, in_path = self.report, self.in_path
        if self.damaged or self.skipped or self.cut:
            report.complete = False
        if self.damaged:
            report.damaged_chunks = [offset for offset, _words in self.damaged]
        notes = []
        if self.damaged:
            notes.append(
                f"damaged data in {len(self.damaged)} chunk(s) at byte {', '.join(map(str, report.damaged_chunks))} "
                f"({self.damaged[0][1]}): skipped"
            )
        for start, end, words in self.skipped:
            notes.append(f"unreadable data at bytes {start}-{end} ({words}): skipped")
        if self.cut:
            notes.append(self.cut)
        elif notes:
            notes.append(f"{report.messages} messages recovered from the rest")
        report.stopped_by = "; ".join(notes)
        if not self.started:
            raise DataError(f"{in_path}: cut off inside its header; nothing to recover")
        if report.messages == 0:
            cause = report.stopped_by or "no messages in the file"
            raise DataError(f"{in_path}: no message could be read ({cause}); the recorder was probably killed before its first flush")
        seen: set[str] = set()
        writer = self.writer
        for record in self.pending:  # summary records repeat metadata; keep each name/content once
            key = record.name + repr(sorted(record.metadata.items()))
            if key not in seen:
                seen.add(key)
                writer.add_metadata(record.name, dict(record.metadata))
                report.metadata += 1
        writer.add_metadata(
            "recovery",
            metadata_strings(
                {
                    "source": str(in_path),
                    "recovered_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                    "messages": report.messages,
                    "complete_input": report.complete,
                    "stopped_by": report.stopped_by,
                }
            ),
        )
        writer.finish()


_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8
"""The bytes of a chunk record's body besides its compression name and data."""
