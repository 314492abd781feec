"""Reading rig MCAP logs back: channels as numpy arrays, events, metadata, `Record`s.

`load_mcap_record(path)` is what `rig.records.load_record` calls for ``.mcap`` files: it
returns the part of the telemetry an identifier wants, as a `rig.series.Record` (t in s
from its first sample, alpha in rad, u, x, v):

- a free-vibration recording: from the release (the ``release_detected`` event's
  ``release_device_time_us``) to the ``recording_ended`` event;
- a drive-step recording: from ``steps_started`` to ``recording_ended``;
- a log without those events (a recording cut short before them): every sample.

A balance log (from `rig balance`: channel ``/balance/tick``, no /telemetry) is not such
a record: `load_mcap_record` refuses it with a DataError that says so; `read_channel(path,
BALANCE_TOPIC)` reads its ticks and `rig.logio.export_csv` writes them as CSV.

``whole=True`` returns every sample instead. Messages are read with CRC validation.

Failure modes, each a `DataError` naming the file: missing or unreadable file, not an
MCAP file, a file cut off (it does not end with the closing magic bytes: crash, kill,
full disk; the message says so and to run `rig recover`), damaged data (a finished file
with a CRC mismatch, a chunk that does not decompress: the message says what, in our
words, and that `rig recover` keeps every message outside the damaged chunk), no /telemetry
channel (the message says when it is a balance log), a schema this reader does not
understand.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError

from rig.errors import DataError
from rig.logio.schema import SCHEMA_ENCODING, Layout, layout_from_ros2msg
from rig.logio.session import TELEMETRY_TOPIC
from rig.logio.writer import EVENTS_TOPIC
from rig.series import Record

try:  # the decompressors raise their own errors on damaged chunk data
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap
    ZstdError = McapError

_DAMAGE_ERRORS = (CRCValidationError, ZstdError, RuntimeError, UnicodeDecodeError, RecordLengthLimitExceeded)
"""Errors that mean the bytes are wrong, not missing: CRC mismatch, undecodable chunk data
(zstandard raises ZstdError, lz4 RuntimeError), garbage where a record should be."""

BALANCE_TOPIC = "/balance/tick"
"""The balance loop's per-tick channel (written by `rig.control.ticklog`)."""

_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, KeyError, IndexError, OSError, *_DAMAGE_ERRORS)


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


MAGIC = b"\x89MCAP0\r\n"
"""What an MCAP file starts and, when it was finished, ends with."""


def ends_complete(path: Path) -> bool:
    """Whether the file ends as a finished MCAP file does (its closing magic bytes): one
    that does not was cut off (crash, kill, power loss, full disk)."""
    try:
        with open(path, "rb") as stream:
            size = stream.seek(0, 2)
            if size < 2 * len(MAGIC):
                return False
            stream.seek(size - len(MAGIC))
            return stream.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def damage_in_words(exc: BaseException) -> str:
    """What is wrong with the bytes, in our words (never the library's exception text)."""
    if isinstance(exc, CRCValidationError):
        return "a chunk fails its CRC check"
    if isinstance(exc, (ZstdError, RuntimeError)):
        return "a chunk does not decompress"
    if isinstance(exc, RecordLengthLimitExceeded):
        return "a record's length field is impossible"
    if isinstance(exc, UnicodeDecodeError):
        return "a record's text is not UTF-8"
    return "a record cannot be decoded"


def _cut_off(path: Path) -> DataError:
    return DataError(
        f"{path}: the recording is cut off: the file ends before its closing records (the recorder "
        f"was killed, the machine lost power or the disk filled up); rebuild it from what reached the "
        f"disk with `rig recover {path} --out FIXED.mcap`"
    )


def _damaged(path: Path, exc: Exception) -> DataError:
    return DataError(
        f"{path}: damaged data: {damage_in_words(exc)}, so a byte of the file changed on the disk or in "
        f"a copy; `rig recover {path} --out FIXED.mcap` keeps every message outside the damaged chunk"
    )


def _read_error(path: Path, exc: Exception, finished: bool = False) -> DataError:
    """The DataError for ``exc``: cut off when the file does not end as a finished one does
    (whatever the reader tripped over first), else damaged."""
    return _damaged(path, exc) if ends_complete(path) else _cut_off(path)


def _open(path: Path):
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise DataError(f"{path}: no such recording") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read: {exc.strerror}") from None
    head = stream.read(8)
    stream.seek(0)
    if head != b"\x89MCAP0\r\n":
        stream.close()
        what = "an empty file" if not head else "not an MCAP file (wrong magic bytes)"
        raise DataError(f"{path}: {what}; expected an MCAP recording from `rig record`")
    return stream


def read_logs(path: str | Path, topics: list[str]) -> dict[str, ChannelData]:
    """Every message of ``topics`` (those present) from the complete log at ``path``."""
    path = Path(path)
    summary = None
    with _open(path) as stream:
        try:
            reader = make_reader(stream, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise _read_error(path, EOFError("no summary section"))
            layouts: dict[int, Layout] = {}
            wanted: dict[int, str] = {}
            for channel in summary.channels.values():
                if channel.topic not in topics:
                    continue
                schema = summary.schemas.get(channel.schema_id)
                if schema is None or schema.encoding != SCHEMA_ENCODING or channel.message_encoding != "cdr":
                    raise DataError(
                        f"{path}: channel {channel.topic} is not ros2msg/cdr "
                        f"({getattr(schema, 'encoding', 'no schema')}/{channel.message_encoding}): not a rig log?"
                    )
                layouts[channel.id] = layout_from_ros2msg(schema.name, schema.data.decode("utf-8"))
                wanted[channel.id] = channel.topic
            raw: dict[int, tuple[list[int], list[int], list[bytes]]] = {cid: ([], [], []) for cid in wanted}
            if wanted:
                for _schema, channel, message in reader.iter_messages(topics=list(wanted.values()), log_time_order=False):
                    times, sequences, datas = raw[channel.id]
                    times.append(message.log_time)
                    sequences.append(message.sequence)
                    datas.append(message.data)
        except DataError:
            raise
        except _READ_ERRORS as exc:
            raise _read_error(path, exc, finished=summary is not None) from None
    out: dict[str, ChannelData] = {}
    for cid, (times, sequences, datas) in raw.items():
        layout = layouts[cid]
        log_time = np.asarray(times, dtype=np.int64)
        sequence = np.asarray(sequences, dtype=np.int64)
        order = np.argsort(log_time, kind="stable")
        try:
            if layout.fixed:
                values: Any = layout.unpack_many(datas)[order]
            else:
                values = [layout.unpack(datas[i]) for i in order]
        except ValueError as exc:
            raise DataError(f"{path}: channel {wanted[cid]}: cannot decode messages: {exc}") from None
        out[wanted[cid]] = ChannelData(wanted[cid], log_time[order], sequence[order], values)
    return out


def read_channel(path: str | Path, topic: str) -> ChannelData:
    """Every message on ``topic`` (DataError if the log has no such channel)."""
    data = read_logs(path, [topic])
    if topic not in data:
        raise DataError(f"{path}: no {topic} channel in this log (channels: {', '.join(list_topics(path))})")
    return data[topic]


def list_topics(path: str | Path) -> list[str]:
    path = Path(path)
    with _open(path) as stream:
        try:
            summary = make_reader(stream).get_summary()
        except _READ_ERRORS as exc:
            raise _read_error(path, exc, finished=False) from None
    return sorted(c.topic for c in summary.channels.values()) if summary else []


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
    path = Path(path)
    with _open(path) as stream:
        try:
            return {m.name: dict(m.metadata) for m in make_reader(stream, validate_crcs=True).iter_metadata()}
        except _READ_ERRORS as exc:
            raise _read_error(path, exc, finished=False) from None


def read_attachments(path: str | Path) -> dict[str, bytes]:
    """Every attachment's data by name."""
    path = Path(path)
    with _open(path) as stream:
        try:
            return {a.name: a.data for a in make_reader(stream, validate_crcs=True).iter_attachments()}
        except _READ_ERRORS as exc:
            raise _read_error(path, exc, finished=False) from None


def record_window(telemetry: ChannelData, events: list[Event]) -> tuple[int, int | None]:
    """(start device time us, end log time ns or None) of the part an identifier wants."""
    device_us = telemetry.values["device_time_us"]
    start_us = int(device_us[0]) if len(telemetry) else 0
    end_ns = None
    for event in events:
        if event.name == "release_detected" and "release_device_time_us" in event.detail:
            start_us = int(event.detail["release_device_time_us"])
        elif event.name == "steps_started" and "device_time_us" in event.detail:
            start_us = int(event.detail["device_time_us"])
        elif event.name == "recording_ended":
            end_ns = event.log_time_ns
    return start_us, end_ns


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
                f"`rig record`: identify from a free-vibration recording; `rig export {path} --csv OUT` writes its ticks as CSV"
            )
        raise DataError(
            f"{path}: no {TELEMETRY_TOPIC} channel (channels: {', '.join(topics) or 'none'}): not a recording from `rig record`"
        )
    values = telemetry.values
    keep = np.ones(len(telemetry), dtype=bool)
    if not whole:
        start_us, end_ns = record_window(telemetry, events_from(data.get(EVENTS_TOPIC)))
        keep &= values["device_time_us"] >= start_us
        if end_ns is not None:
            keep &= telemetry.log_time_ns <= end_ns
    picked = values[keep]
    if picked.shape[0] == 0:
        raise DataError(f"{path}: no telemetry samples in the recorded window (was the recording cut short?)")
    device_us = picked["device_time_us"].astype(np.int64)
    t = (device_us - device_us[0]) * 1e-6
    v = np.asarray(picked["cart_velocity_m_s"], dtype=np.float64)
    return Record(
        t=t,
        alpha=np.asarray(picked["angle_rad"], dtype=np.float64),
        u=np.asarray(picked["commanded_velocity_m_s"], dtype=np.float64),
        x=np.asarray(picked["cart_position_m"], dtype=np.float64),
        v=v if np.isfinite(v).all() else None,
        source=str(path),
    )
