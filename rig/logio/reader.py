"""Reading rig MCAP logs back: channels as numpy arrays, events, metadata, `Record`s.

`load_mcap_record(path)` is what `rig.records.load_record` calls for ``.mcap`` files: it
returns the part of the telemetry an identifier wants, as a `rig.series.Record` (t in s
from its first sample, theta in rad from hanging (the telemetry's angle_rad), u, x, v):

- a free-vibration recording: from the release (the ``release_detected`` event's
  ``release_device_time_us``) to the ``recording_ended`` event;
- a drive-step recording: from ``steps_started`` to ``recording_ended``;
- a log without those events (a recording cut short before them): every sample.

A balance log (from `rig balance`: channel ``/balance/tick``, no /telemetry) is not such
a record: `load_mcap_record` refuses it with a DataError that says so; `read_channel(path,
BALANCE_TOPIC)` reads its ticks and `rig.logio.export_csv` writes them as CSV.

``whole=True`` returns every sample instead. The file is read record by record by
`rig.logio.mcapfile` (every length checked against the file's size before anything is
allocated, chunk, attachment and data-section CRCs checked), and a wanted channel's
messages are gathered into one buffer, so memory grows with the messages read as about
their size on disk uncompressed (a 10-minute, 1 kHz recording: 34 MB of telemetry).

Failure modes, each a `DataError` naming the file: missing or unreadable file, not a
regular file (a FIFO, a device: `rig.files`), not an MCAP file, a file cut off (it does
not end with the closing magic bytes: crash, kill, full disk; the message says so and to
run `rig recover`), damaged data (a finished file with a CRC mismatch, a chunk that does
not decompress, a length field that cannot be: the message says what, in our words, and
that `rig recover` keeps every message outside the damaged chunk), no /telemetry channel
(the message says when it is a balance log), and a channel whose schema is not the one
rig writes: not ros2msg/CDR, a schema text that cannot be read, a field rig needs that is
missing or of the wrong type (the message names the channel and the field), an event
whose device time is not a whole number of microseconds.
"""

from __future__ import annotations

import json
import os
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import DataError
from rig.files import open_input
from rig.logio import mcapfile
from rig.logio.mcapfile import MAGIC, Malformed
from rig.logio.schema import SCHEMA_ENCODING, Layout, layout_from_ros2msg
from rig.logio.session import TELEMETRY_TOPIC
from rig.logio.writer import EVENTS_TOPIC
from rig.series import Record

BALANCE_TOPIC = "/balance/tick"
"""The balance loop's per-tick channel (written by `rig.control.ticklog`)."""

INTEGER = "a whole number"
NUMBER = "a number"
TEXT = "text"
_INTEGER_TYPES = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}
_NUMBER_TYPES = _INTEGER_TYPES | {"float32", "float64"}

REQUIRED_FIELDS: dict[str, dict[str, str]] = {
    TELEMETRY_TOPIC: {
        "device_time_us": INTEGER,
        "angle_rad": NUMBER,
        "cart_position_m": NUMBER,
        "cart_velocity_m_s": NUMBER,
        "commanded_velocity_m_s": NUMBER,
    },
    EVENTS_TOPIC: {"name": TEXT, "detail": TEXT},
}
"""The fields rig reads from each channel, and what each must be."""

NUMBERS_ONLY = frozenset({BALANCE_TOPIC, TELEMETRY_TOPIC})
"""Channels read as a table of numbers (one fixed-size record per message): every field
must be one, also those rig does not use."""

_MAX_TIME_NS = 2**63 - 1


@dataclass(frozen=True)
class ChannelData:
    """All messages of one channel: log times (Unix ns), sequence numbers and values."""

    topic: str
    log_time_ns: np.ndarray
    sequence: np.ndarray
    values: np.ndarray | list[dict[str, Any]]
    """A structured array for fixed-size layouts, else a list of dicts."""

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])


@dataclass(frozen=True)
class Event:
    log_time_ns: int
    name: str
    detail: dict[str, Any]


def ends_complete(path: Path) -> bool:
    """Whether the file ends as a finished MCAP file does (its closing magic bytes): one
    that does not was cut off (crash, kill, power loss, full disk)."""
    try:
        with open_input(path) as stream:
            return _ends_complete(stream, os.fstat(stream.fileno()).st_size)
    except (OSError, DataError):
        return False


def _ends_complete(stream, size: int) -> bool:
    if size < 2 * len(MAGIC):
        return False
    stream.seek(size - len(MAGIC))
    return stream.read(len(MAGIC)) == MAGIC


def _header_complete(path: Path) -> bool:
    """Whether ``path`` holds at least the magic and a whole header record (what `rig
    recover` needs to rebuild anything)."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(MAGIC) + 9)
            size = os.fstat(stream.fileno()).st_size
    except OSError:
        return True  # the reader's own error says what is wrong
    if len(head) < len(MAGIC) + 9:
        return False
    return size >= len(MAGIC) + 9 + int.from_bytes(head[len(MAGIC) + 1:], "little")


_DRY_RUN_BYTES = 1 << 20
"""Up to this size a cut-off file is tried with `rig recover` before an error points to it
(a larger one holds messages to recover)."""


def _nothing_to_recover(path: Path) -> str | None:
    """Why `rig recover` would rebuild nothing from ``path`` (None: it would rebuild something)."""
    if not _header_complete(path):
        return "it is cut off inside its header (the recorder stopped before any data reached the disk)"
    try:
        if os.path.getsize(path) > _DRY_RUN_BYTES:
            return None
    except OSError:
        return None
    import tempfile

    from rig.logio.recover import recover

    with tempfile.TemporaryDirectory(prefix="rig-recover-") as folder:
        try:
            recover(path, Path(folder) / "dry-run.mcap")
        except DataError as exc:
            return str(exc).removeprefix(f"{path}: ")
        except OSError:
            return None
    return None


def _cut_off(path: Path) -> DataError:
    why = _nothing_to_recover(path)
    if why is not None:
        return DataError(f"{path}: the recording is cut off, and nothing in it can be recovered: {why}; record it again")
    return DataError(
        f"{path}: the recording is cut off: the file ends before its closing records (the recorder "
        f"was killed, the machine lost power or the disk filled up); rebuild it from what reached the "
        f"disk with `rig recover {path} --out FIXED.mcap`"
    )


def _damaged(path: Path, words: str) -> DataError:
    return DataError(
        f"{path}: damaged data: {words}, so a byte of the file changed on the disk or in "
        f"a copy; `rig recover {path} --out FIXED.mcap` keeps every message outside the damaged chunk"
    )


def _open(path: Path):
    """(stream, size) of the MCAP file at ``path``, its magic checked."""
    try:
        stream = open_input(path, "recording")
    except FileNotFoundError:
        raise DataError(f"{path}: no such recording") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read: {exc.strerror}") from None
    head = stream.read(len(MAGIC))
    if head != MAGIC:
        stream.close()
        what = "an empty file" if not head else "not an MCAP file (wrong magic bytes)"
        raise DataError(f"{path}: {what}; expected an MCAP recording from `rig record`")
    return stream, os.fstat(stream.fileno()).st_size


class _Sink:
    """The messages of one wanted topic as they are read: times, sequences, data."""

    def __init__(self, topic: str, layout: Layout):
        self.topic = topic
        self.layout = layout
        self.times = array("Q")
        self.sequences = array("Q")
        self.data: bytearray | list[bytes] = bytearray() if layout.fixed else []
        self.sizes: set[int] = set()

    def add(self, log_time: int, sequence: int, payload) -> None:
        self.times.append(log_time)
        self.sequences.append(sequence)
        if self.layout.fixed:
            if len(payload) == self.layout.size:
                self.data += payload
            else:
                self.sizes.add(len(payload))
        else:
            self.data.append(bytes(payload))


@dataclass
class _Contents:
    sinks: dict[str, _Sink] = field(default_factory=dict)
    topics: set[str] = field(default_factory=set)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)


def _layout(path: Path, channel: mcapfile.Channel, schema: mcapfile.Schema | None) -> Layout:
    """The layout of a wanted channel, checked against what rig reads of it."""
    topic = channel.topic
    if schema is None or schema.encoding != SCHEMA_ENCODING or channel.message_encoding != "cdr":
        raise DataError(
            f"{path}: channel {topic} is not ros2msg/cdr "
            f"({getattr(schema, 'encoding', 'no schema')}/{channel.message_encoding}): not a rig log?"
        )
    try:
        layout = layout_from_ros2msg(schema.name, schema.data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: channel {topic}: its schema {schema.name!r} cannot be read ({exc}): not a rig log?") from None
    types = {f.name: f.type for f in layout.fields}
    wanted = dict(REQUIRED_FIELDS.get(topic, {}))
    if topic in NUMBERS_ONLY:
        wanted = {**{name: NUMBER for name in types}, **wanted}  # what a field must be above: kept
    for name, kind in wanted.items():
        allowed = {INTEGER: _INTEGER_TYPES, NUMBER: _NUMBER_TYPES, TEXT: {"string"}}[kind]
        if name not in types:
            raise DataError(
                f"{path}: channel {topic}: its schema {schema.name} has no field {name} "
                f"(fields: {', '.join(types)}): not a rig log, or one from an incompatible version"
            )
        if types[name] not in allowed:
            raise DataError(
                f"{path}: channel {topic}: its schema {schema.name} gives {name} as {types[name]}, "
                f"where rig reads {kind}: not a rig log, or one from an incompatible version"
            )
    return layout


def _scan(path: Path, topics=(), *, channels: bool = False, metadata: bool = False, attachments: bool = False) -> _Contents:
    """One pass over the finished file at ``path``: the messages of ``topics``, and the
    topics, metadata and attachments when asked (module docstring for the errors)."""
    wanted = set(topics)
    contents = _Contents()
    stream, size = _open(path)
    with stream:
        if not _ends_complete(stream, size):
            raise _cut_off(path)
        read_chunks = bool(wanted) or channels
        scanner = mcapfile.Scanner(stream, size, skip=frozenset() if read_chunks else frozenset({mcapfile.CHUNK}))
        schemas: dict[int, mcapfile.Schema] = {}
        by_channel: dict[int, _Sink | None] = {}

        def on_record(opcode: int, body, offset: int) -> None:
            if opcode == mcapfile.MESSAGE:
                if len(body) < 22:
                    raise Malformed(offset, "a message record is shorter than its header")
                channel_id, sequence, log_time, _publish = mcapfile._MESSAGE_HEAD.unpack_from(body)
                sink = by_channel.get(channel_id)
                if sink is not None:
                    sink.add(log_time, sequence, body[22:])
            elif opcode == mcapfile.SCHEMA:
                schema = mcapfile.parse_schema(bytes(body), offset)
                schemas.setdefault(schema.id, schema)
            elif opcode == mcapfile.CHANNEL:
                channel = mcapfile.parse_channel(bytes(body), offset)
                contents.topics.add(channel.topic)
                if channel.id in by_channel:
                    return
                sink = None
                if channel.topic in wanted:
                    layout = _layout(path, channel, schemas.get(channel.schema_id))
                    sink = contents.sinks.get(channel.topic)
                    if sink is None:
                        sink = contents.sinks[channel.topic] = _Sink(channel.topic, layout)
                    elif sink.layout.schema_text != layout.schema_text:
                        raise DataError(f"{path}: two channels {channel.topic} with different schemas: not a rig log?")
                by_channel[channel.id] = sink

        try:
            for record in scanner.records():
                opcode, body, offset = record.opcode, record.body, record.offset
                if opcode == mcapfile.CHUNK and read_chunks:
                    chunk = mcapfile.parse_chunk(body, offset)
                    data = memoryview(mcapfile.decompress(chunk, offset))
                    for inner, _pos, inner_body in mcapfile.inner_records(data, offset):
                        on_record(inner, inner_body, offset)
                elif opcode in (mcapfile.MESSAGE, mcapfile.SCHEMA, mcapfile.CHANNEL):
                    on_record(opcode, memoryview(body), offset)
                elif opcode == mcapfile.METADATA and metadata:
                    found = mcapfile.parse_metadata(body, offset)
                    contents.metadata[found.name] = dict(found.metadata)
                elif opcode == mcapfile.ATTACHMENT and attachments:
                    found = mcapfile.parse_attachment(body, offset)
                    contents.attachments[found.name] = found.data
                elif opcode == mcapfile.DATA_END:
                    expected = mcapfile.parse_data_end(body, offset).data_section_crc
                    if scanner.data_crc is not None and expected != 0 and expected != scanner.data_crc:
                        raise Malformed(offset, "the data section fails its CRC check")
                    if not (channels or metadata or attachments):
                        break  # the messages are all read; the summary repeats what is known
        except Malformed as exc:
            raise _damaged(path, exc.words) from None
    return contents


def read_logs(path: str | Path, topics: list[str]) -> dict[str, ChannelData]:
    """Every message of ``topics`` (those present) from the complete log at ``path``."""
    path = Path(path)
    contents = _scan(path, topics)
    out: dict[str, ChannelData] = {}
    for topic, sink in contents.sinks.items():
        layout = sink.layout
        if sink.sizes:
            raise DataError(
                f"{path}: channel {topic}: cannot decode messages: message sizes {sorted(sink.sizes)[:5]} bytes, "
                f"expected {layout.size} from its schema {layout.schema_name}"
            )
        log_time = np.frombuffer(sink.times, dtype=np.uint64)
        if log_time.shape[0] and int(log_time.max()) > _MAX_TIME_NS:
            raise DataError(f"{path}: channel {topic}: a log time of {int(log_time.max())} ns is impossible (past the year 2262)")
        log_time = log_time.astype(np.int64)
        sequence = np.frombuffer(sink.sequences, dtype=np.uint64).astype(np.int64)
        in_order = bool(np.all(log_time[1:] >= log_time[:-1]))
        order = np.arange(log_time.shape[0]) if in_order else np.argsort(log_time, kind="stable")
        try:
            if not layout.fixed:
                values: Any = [layout.unpack(sink.data[i]) for i in order]
            elif not len(sink.times):
                values = np.zeros(0, layout.dtype)
            else:  # the messages' own buffer, reordered only when they were written out of order
                values = np.frombuffer(sink.data, dtype=layout.dtype)
                values = values if in_order else values[order]
        except ValueError as exc:
            raise DataError(f"{path}: channel {topic}: cannot decode messages: {exc}") from None
        if not in_order:
            log_time, sequence = log_time[order], sequence[order]
        out[topic] = ChannelData(topic, log_time, sequence, values)
    return out


def read_channel(path: str | Path, topic: str) -> ChannelData:
    """Every message on ``topic`` (DataError if the log has no such channel)."""
    data = read_logs(path, [topic])
    if topic not in data:
        raise DataError(f"{path}: no {topic} channel in this log (channels: {', '.join(list_topics(path))})")
    return data[topic]


def list_topics(path: str | Path) -> list[str]:
    return sorted(_scan(Path(path), channels=True).topics)


def events_from(data: ChannelData | None) -> list[Event]:
    if data is None:
        return []
    out = []
    for t, v in zip(data.log_time_ns, data.values):
        try:
            detail = json.loads(v["detail"]) if v["detail"] else {}
        except json.JSONDecodeError:
            detail = {"text": v["detail"]}
        out.append(Event(int(t), v["name"], detail if isinstance(detail, dict) else {"value": detail}))
    return out


def read_events(path: str | Path) -> list[Event]:
    """The /events of a log, in log-time order."""
    return events_from(read_logs(path, [EVENTS_TOPIC]).get(EVENTS_TOPIC))


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record by name (a later record of the same name wins)."""
    return _scan(Path(path), metadata=True).metadata


def read_attachments(path: str | Path) -> dict[str, bytes]:
    """Every attachment's data by name."""
    return _scan(Path(path), attachments=True).attachments


def record_window(telemetry: ChannelData, events: list[Event], source: str | Path = "the recording") -> tuple[int, int | None]:
    """(start device time us, end log time ns or None) of the part an identifier wants;
    `DataError` naming ``source`` for an event whose device time is not a whole number of
    microseconds in the device clock's range."""
    device_us = telemetry.values["device_time_us"]
    start_us = int(device_us[0]) if len(telemetry) else 0
    end_ns = None
    for event in events:
        if event.name == "release_detected" and "release_device_time_us" in event.detail:
            start_us = _device_time(source, event, "release_device_time_us")
        elif event.name == "steps_started" and "device_time_us" in event.detail:
            start_us = _device_time(source, event, "device_time_us")
        elif event.name == "recording_ended":
            end_ns = event.log_time_ns
    return start_us, end_ns


def _device_time(source, event: Event, key: str) -> int:
    value = event.detail[key]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= _MAX_TIME_NS:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise DataError(
            f"{source}: the {event.name} event gives {key} as {shown}, not a device time in whole microseconds: "
            "not a rig log, or an edited one"
        )
    return value


def load_mcap_record(path: str | Path, *, whole: bool = False):
    """The recording at ``path`` as a `Record` (see the module docstring)."""
    path = Path(path)
    data = read_logs(path, [TELEMETRY_TOPIC, EVENTS_TOPIC])
    telemetry = data.get(TELEMETRY_TOPIC)
    if telemetry is None:
        topics = list_topics(path)
        if BALANCE_TOPIC in topics:
            raise DataError(
                f"{path}: a balance log from `rig balance` ({BALANCE_TOPIC}, no {TELEMETRY_TOPIC}), not a recording from "
                f"`rig record`: identify from a free-vibration recording; `rig export {path} --out OUT.csv` writes its ticks as CSV"
            )
        raise DataError(
            f"{path}: no {TELEMETRY_TOPIC} channel (channels: {', '.join(topics) or 'none'}): not a recording from `rig record`"
        )
    values = telemetry.values
    keep = np.ones(len(telemetry), dtype=bool)
    if not whole:
        start_us, end_ns = record_window(telemetry, events_from(data.get(EVENTS_TOPIC)), path)
        keep &= values["device_time_us"] >= start_us
        if end_ns is not None:
            keep &= telemetry.log_time_ns <= end_ns
    picked = values if keep.all() else values[keep]
    if picked.shape[0] == 0:
        raise DataError(f"{path}: no telemetry samples in the recorded window (was the recording cut short?)")
    device_us = picked["device_time_us"].astype(np.int64)
    t = (device_us - device_us[0]) * 1e-6

    def column(name: str) -> np.ndarray:  # a copy of its own: the messages' buffer is let go
        return np.ascontiguousarray(picked[name], dtype=np.float64)

    v = column("cart_velocity_m_s")
    return Record(
        t=t,
        theta=column("angle_rad"),
        u=column("commanded_velocity_m_s"),
        x=column("cart_position_m"),
        v=v if np.isfinite(v).all() else None,
        source=str(path),
    )
