"""`McapLog`: the one MCAP writer of the project (recorder, balance loop, recover).

Usage::

    with McapLog(path, metadata={"recording": {...}}, attachments=[...]) as log:
        telemetry = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
        log.write(telemetry, log_time_ns, values)          # values in field order
        log.event(log_time_ns, "release_detected", angle_rad=1.0)

What it guarantees:

- typed channels from a field list (`rig.logio.schema.Field`), ros2msg schemas with CDR
  messages, a sequence number per channel (1, 2, 3, ... in write order);
- an ``/events`` channel (``name``, ``detail`` as a JSON object text) on every log;
- the header, metadata, attachments and every message are on disk (in the OS) within
  ``flush_interval_s`` of *log time* (default 0.5 s): `write` closes the current chunk
  and flushes the file when the interval has passed, so a SIGKILL loses at most that much
  (plus what the caller had not yet written);
- `close` (also on leaving a ``with`` block by an exception) writes the summary, message
  and chunk indexes and CRCs (chunk and data section) and fsyncs: a valid, indexed file;
- with a ``tap`` (the live view, `rig.live`), every channel registered and every message
  written is also handed to it, on the writing thread, as the CDR bytes the file holds:
  ``tap.channel(topic, layout)`` returns a handle, ``tap.message(handle, log_time_ns,
  data)`` takes a message (it must never block: it queues), ``tap.closing(log)`` runs
  in `close` before the summary (it may add metadata). A tap's exception propagates.

Times are integer Unix-epoch nanoseconds (see `rig.logio.timebase` for deriving them from
the device clock). Write channels interleaved in time order where you can; readers sort
by the indexes anyway. Not thread-safe: one writer thread per log.

Failure modes: `LogPathError` (a UsageError) when the file exists and ``overwrite`` is
false, its directory is missing, or it cannot be created (permission, read-only file
system, a directory in the way); `LogWriteError` when writing fails later (disk full,
device gone), naming the file. After a LogWriteError the file is as valid as its last
flush, and `rig recover` rebuilds it.
"""

from __future__ import annotations

import errno
import json
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from mcap.writer import CompressionType, Writer

from rig._version import __version__
from rig.errors import LogWriteError
from rig.files import open_output
from rig.files import path_error as path_error  # re-exported: rig.api words its own path errors with it
from rig.logio.schema import MESSAGE_ENCODING, SCHEMA_ENCODING, Field, Layout

EVENTS_TOPIC = "/events"
EVENT_SCHEMA = "rig_msgs/msg/Event"
EVENT_FIELDS = (Field("name", "string"), Field("detail", "string"))

DEFAULT_FLUSH_INTERVAL_S = 0.5
"""Log time between flushes; half the one-second crash-loss budget, so the recorder's
own buffering (tens of milliseconds) and link latency fit in the other half."""

DEFAULT_CHUNK_BYTES = 4 * 1024 * 1024
"""Uncompressed chunk size limit; with flushing every 0.5 s it is never reached at 1 kHz."""

LIBRARY = f"rig {__version__} (python mcap)"


@dataclass(frozen=True)
class Attachment:
    """A file stored inside the log, e.g. a config YAML (``media_type`` like application/yaml)."""

    name: str
    data: bytes
    media_type: str = "application/octet-stream"


@dataclass(frozen=True)
class Channel:
    """A registered channel: pass it to `McapLog.write`."""

    id: int
    topic: str
    layout: Layout


def metadata_strings(values: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Flatten nested mappings/sequences into MCAP's str -> str metadata (dotted keys)."""
    out: dict[str, str] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(metadata_strings(value, prefix=f"{name}."))
        elif isinstance(value, str):
            out[name] = value
        elif value is None:
            out[name] = ""
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(list(value))
        else:
            out[name] = str(value)
    return out


def open_for_writing(path: Path, overwrite: bool, *, shown_as: Path | None = None):
    """Open ``path`` to write a log into as it grows (`rig.files.open_output`: a new regular
    file, an existing one only with ``overwrite``, a character device or FIFO written
    through); every problem is a `LogPathError` naming ``shown_as`` (default ``path``)."""
    return open_output(path, overwrite, shown_as=shown_as)


def new_writer(stream, compression: str = "zstd", chunk_bytes: int = DEFAULT_CHUNK_BYTES) -> Writer:
    """An `mcap.writer.Writer` with this project's settings (indexes, chunk and data CRCs)."""
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    if compression not in kinds:
        raise ValueError(f"compression must be one of {', '.join(kinds)}, got {compression!r}")
    return Writer(stream, chunk_size=chunk_bytes, compression=kinds[compression], enable_data_crcs=True)


class McapLog:
    """An MCAP log being written (see the module docstring)."""

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        attachments: Iterable[Attachment] = (),
        overwrite: bool = False,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = "zstd",
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        tap=None,
    ):
        if not 0 < flush_interval_s <= 1.0:
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s!r}")
        self.path = Path(path)
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._stream = open_for_writing(self.path, overwrite)
        self._closed = False
        self._writer = new_writer(self._stream, compression, chunk_bytes)
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, Channel] = {}
        self._sequences: dict[int, int] = {}
        self._last_flush_ns: int | None = None
        self._tap = tap
        self._tapped: dict[int, Any] = {}
        self.messages_written = 0
        now_ns = time.time_ns()
        try:
            self._writer.start(profile="", library=LIBRARY)
            for name, values in (metadata or {}).items():
                self._writer.add_metadata(name, metadata_strings(values))
            for attachment in attachments:
                self._writer.add_attachment(now_ns, now_ns, attachment.name, attachment.media_type, attachment.data)
            self.events = self.add_channel(EVENTS_TOPIC, EVENT_SCHEMA, EVENT_FIELDS)
            self._stream.flush()
        except OSError as exc:
            self._abandon()
            raise self._write_error(exc) from None

    # -- channels ------------------------------------------------------------------
    def add_channel(
        self, topic: str, schema_name: str, fields: Sequence[Field], metadata: Mapping[str, str] | None = None
    ) -> Channel:
        """Register ``topic`` with messages of ``fields`` (ValueError if the topic exists)."""
        if topic in self._channels:
            raise ValueError(f"{self.path}: channel {topic} is already registered")
        layout = Layout(schema_name, fields)
        key = (schema_name, layout.schema_text)
        schema_id = self._schemas.get(key)
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, SCHEMA_ENCODING, layout.schema_text.encode())
            self._schemas[key] = schema_id
        channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id, dict(metadata or {}))
        channel = Channel(channel_id, topic, layout)
        if self._tap is not None:
            self._tapped[channel_id] = self._tap.channel(topic, layout)
        self._channels[topic] = channel
        self._sequences[channel_id] = 0
        return channel

    # -- writing -------------------------------------------------------------------
    def write(
        self, channel: Channel, log_time_ns: int, values: Sequence[Any] | Mapping[str, Any], publish_time_ns: int | None = None
    ) -> None:
        """Write one message (``values`` in field order, or by name), flushing when due."""
        if isinstance(values, Mapping):
            values = [values[name] for name in channel.layout.names]
        data = channel.layout.pack(values)
        sequence = self._sequences[channel.id] = (self._sequences[channel.id] + 1) & 0xFFFFFFFF
        try:
            self._writer.add_message(
                channel.id, log_time_ns, data, log_time_ns if publish_time_ns is None else publish_time_ns, sequence
            )
        except OSError as exc:
            raise self._write_error(exc) from None
        if self._tap is not None:
            self._tap.message(self._tapped[channel.id], log_time_ns, data)
        self.messages_written += 1
        last = self._last_flush_ns
        if last is None:
            self._last_flush_ns = log_time_ns
        elif log_time_ns - last >= self._flush_interval_ns:
            self.flush()
            self._last_flush_ns = log_time_ns

    def event(self, log_time_ns: int, name: str, **detail: Any) -> None:
        """Write an event (e.g. "clamped") with JSON-serialisable ``detail`` on /events."""
        self.write(self.events, log_time_ns, (name, json.dumps(detail, sort_keys=True, default=str)))

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Add a metadata record (nested values are flattened to dotted keys)."""
        try:
            self._writer.add_metadata(name, metadata_strings(values))
        except OSError as exc:
            raise self._write_error(exc) from None

    def flush(self) -> None:
        """Close the current chunk and hand everything to the OS (no fsync)."""
        try:
            self._writer.flush()
        except OSError as exc:
            raise self._write_error(exc) from None

    def close(self) -> None:
        """Write indexes, summary and footer, fsync and close. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                if self._tap is not None:
                    self._tap.closing(self)
            finally:  # a failing tap still leaves a finished file
                self._writer.finish()
                self._stream.flush()
                if stat.S_ISREG(os.fstat(self._stream.fileno()).st_mode):  # a device written through has no fsync
                    os.fsync(self._stream.fileno())
        except OSError as exc:
            self._abandon()
            raise self._write_error(exc) from None
        self._stream.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def sequence(self, channel: Channel) -> int:
        """The sequence number of the last message written on ``channel`` (0 before any)."""
        return self._sequences[channel.id]

    # -- internals -----------------------------------------------------------------
    def _abandon(self) -> None:
        self._closed = True
        try:
            self._stream.close()
        except OSError:
            pass

    def _write_error(self, exc: OSError) -> LogWriteError:
        cause = "no space left on the device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        return LogWriteError(
            f"{self.path}: writing the log failed: {cause}; the file holds what was flushed before "
            f"(rebuild it with `rig recover {self.path} --out FIXED.mcap`)"
        )

    def __enter__(self) -> "McapLog":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
