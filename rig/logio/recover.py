"""`recover`: rebuild a complete, indexed MCAP file from one that was cut short.

A log whose writer was killed (SIGKILL, power loss, a crash) has no summary, indexes or
footer, and its last chunk may be partial; the seeking reader then fails with a
misleading error. `recover` reads the damaged file as a stream, in file order, with
chunk CRCs checked, and copies every schema, channel, message (keeping log time, publish
time and sequence), metadata record and attachment it can read into a new file, until
the stream ends or breaks. A chunk that fails its CRC or does not decompress (a byte
changed on the disk) is skipped and reading goes on with the next one. The new file is written next to the output and renamed into
place only when complete, so a failed recovery leaves nothing half-written. A
``recovery`` metadata record says what was copied and why reading stopped. A complete
input is copied whole (``complete`` is then True).

Failure modes: `DataError` naming the input when it is missing, unreadable, empty, not
an MCAP file, or holds no message at all (killed before its first flush); the output's
path problems are `LogPathError`s (exists without ``overwrite``, no directory,
permission); `UsageError` when input and output are the same file.
"""

from __future__ import annotations

import datetime
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from rig.errors import DataError, LogPathError, UsageError
from rig.logio.reader import damage_in_words
from rig.logio.writer import LIBRARY, metadata_strings, new_writer, replacing

try:  # the decompressors raise their own errors on a cut-off chunk
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap
    ZstdError = McapError

_STREAM_ERRORS = (McapError, struct.error, ValueError, EOFError, KeyError, IndexError, ZstdError, RuntimeError)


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
        size = in_path.stat().st_size
    except FileNotFoundError:
        raise DataError(f"{in_path}: no such recording") from None
    except OSError as exc:
        raise DataError(f"{in_path}: cannot read: {exc.strerror}") from None
    if out_path.exists() and os.path.samefile(in_path, out_path):
        raise UsageError(f"{out_path}: the output must be a new file, not the input itself")
    if size == 0:
        raise DataError(f"{in_path}: empty file: the recorder was stopped before anything reached the disk")
    if out_path.exists() and not overwrite:
        raise LogPathError(f"{out_path}: already exists; refusing to overwrite it")
    report = RecoveryReport(source=str(in_path), output=str(out_path))
    try:
        source = open(in_path, "rb")
    except OSError as exc:
        raise DataError(f"{in_path}: cannot read: {exc.strerror}") from None
    with source, replacing(out_path, "recovering", durable=True) as sink:
        _copy(in_path, source, sink, report)
    return report


def _stop_cause(exc: Exception, good_to: int) -> str:
    """Why the stream ended, in words: cut off (the bytes run out) or damaged."""
    if isinstance(exc, (EndOfFile, struct.error, EOFError)):
        return "the file ends inside a record (cut off by a crash)"
    return f"unreadable data after byte {good_to} ({damage_in_words(exc)}); the rest of the file is not read"


def _records(source, damaged: list[tuple[int, Exception]]):
    """Every record of ``source`` in file order, chunks broken up; a chunk that fails its CRC
    or does not decompress is skipped, its offset and error appended to ``damaged``."""
    start = source.tell()
    for record in StreamReader(source, emit_chunks=True, validate_crcs=True).records:
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except _STREAM_ERRORS as exc:
                damaged.append((start, exc))
                inner = []
            yield from inner
        else:
            yield record
        start = source.tell()


def _copy(in_path: Path, source, sink, report: RecoveryReport) -> None:
    head = source.read(8)
    source.seek(0)
    if head != b"\x89MCAP0\r\n":
        raise DataError(f"{in_path}: not an MCAP file (wrong magic bytes); nothing to recover")
    writer = new_writer(sink)
    schema_ids: dict[int, int] = {}
    channels: dict[int, tuple[int, str]] = {}
    started = False
    pending: list = []
    good_to = 0
    cause = ""
    damaged: list[tuple[int, Exception]] = []
    try:
        for record in _records(source, damaged):
            good_to = source.tell()
            if isinstance(record, Header):
                writer.start(profile=record.profile, library=LIBRARY)
                started = True
                continue
            if not started:  # a stream always starts with its header; be safe
                writer.start(profile="", library=LIBRARY)
                started = True
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                if record.id not in channels:
                    new_schema = schema_ids.get(record.schema_id, 0)
                    new_id = writer.register_channel(record.topic, record.message_encoding, new_schema, dict(record.metadata))
                    channels[record.id] = (new_id, record.topic)
            elif isinstance(record, Message):
                if record.channel_id not in channels:
                    continue  # its channel record was lost: the message cannot be interpreted
                new_id, topic = channels[record.channel_id]
                writer.add_message(new_id, record.log_time, record.data, record.publish_time, record.sequence)
                report.messages += 1
                report.per_topic[topic] = report.per_topic.get(topic, 0) + 1
                if report.first_log_time_ns is None or record.log_time < report.first_log_time_ns:
                    report.first_log_time_ns = record.log_time
                if report.last_log_time_ns is None or record.log_time > report.last_log_time_ns:
                    report.last_log_time_ns = record.log_time
            elif isinstance(record, Metadata):
                pending.append(record)
            elif isinstance(record, Attachment):
                writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
                report.attachments += 1
            elif isinstance(record, DataEnd):
                report.complete = True
            elif isinstance(record, Footer):
                break
    except _STREAM_ERRORS as exc:
        report.complete = False
        if not (damaged and isinstance(exc, CRCValidationError) and isinstance(exc.record, DataEnd)):
            # (with a chunk skipped the data section's CRC cannot match; nothing else follows)
            report.stopped_at_byte = good_to
            cause = _stop_cause(exc, good_to)
            report.stopped_by = f"{cause}: {report.messages} messages recovered up to byte {good_to}"
    if damaged:
        report.complete = False
        report.damaged_chunks = [offset for offset, _exc in damaged]
        first = damaged[0][1]
        skipped = (
            f"damaged data in {len(damaged)} chunk(s) at byte {', '.join(map(str, report.damaged_chunks))} "
            f"({damage_in_words(first)}): skipped"
        )
        report.stopped_by = f"{skipped}; {report.stopped_by}" if report.stopped_by else f"{skipped}; {report.messages} messages recovered from the rest"
        cause = cause or skipped
    if not started:
        raise DataError(f"{in_path}: cut off inside its header; nothing to recover")
    if report.messages == 0:
        raise DataError(
            f"{in_path}: no message could be read ({cause if report.stopped_by else 'no messages in the file'}); "
            "the recorder was probably killed before its first flush"
        )
    seen: set[str] = set()
    for record in pending:  # summary records repeat metadata; keep each name/content once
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
