"""Hostile MCAP files made from valid ones: length fields set huge, schemas edited, event
details of the wrong type. Shared by tests/logio/test_hostile_mcap.py and the
property-based harness (tests/test_hostile.py)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rig.logio import mcapfile
from rig.logio.session import TELEMETRY_FIELDS

BASE_NS = 1_700_000_000_000_000_000


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of every top-level record of the MCAP bytes ``data``."""
    out, position = [], len(mcapfile.MAGIC)
    while position + 9 <= len(data) - len(mcapfile.MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, position)
        out.append((position, opcode, length))
        position += 9 + length
        if opcode == mcapfile.FOOTER:
            break
    return out


def chunks(data: bytes) -> list[int]:
    return [offset for offset, opcode, _length in records(data) if opcode == mcapfile.CHUNK]


def with_record_length(data: bytes, offset: int, length: int) -> bytes:
    """``data`` with the length field of the record at ``offset`` set to ``length``."""
    out = bytearray(data)
    out[offset + 1 : offset + 9] = struct.pack("<Q", length)
    return bytes(out)


def with_chunk_field(data: bytes, offset: int, field: str, value: int) -> bytes:
    """``data`` with one u64 field of the chunk at ``offset`` changed: "uncompressed_size"
    (body +16) or "records_length" (after the compression name)."""
    out = bytearray(data)
    body = offset + 9
    if field == "uncompressed_size":
        out[body + 16 : body + 24] = struct.pack("<Q", value)
    elif field == "records_length":
        (name_length,) = struct.unpack_from("<I", data, body + 28)
        at = body + 32 + name_length
        out[at : at + 8] = struct.pack("<Q", value)
    else:
        raise ValueError(field)
    return bytes(out)


def _ros2msg(fields) -> bytes:
    return "".join(f"{kind} {name}\n" for name, kind in fields).encode()


def write_custom_log(
    path: Path,
    *,
    telemetry=tuple((f.name, f.type) for f in TELEMETRY_FIELDS),
    events_schema=(("name", "string"), ("detail", "string")),
    events=(("release_detected", {"release_device_time_us": 5_100_000}), ("recording_ended", {"reason": "duration"})),
    samples: int = 600,
    compression=CompressionType.ZSTD,
) -> Path:
    """A log like a recorder's, written with the mcap library itself, with the telemetry
    fields ``telemetry`` ((name, ros2 type) pairs; values made up to fit the types), the
    events schema ``events_schema`` and the ``events`` (name, detail: any JSON)."""
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=compression, enable_data_crcs=True)
        writer.start(profile="", library="tests")
        writer.add_metadata("session", {"kind": "free_vibration"})
        telemetry_schema = writer.register_schema("rig_msgs/msg/Telemetry", "ros2msg", _ros2msg(telemetry))
        telemetry_channel = writer.register_channel("/telemetry", "cdr", telemetry_schema)
        event_schema = writer.register_schema("rig_msgs/msg/Event", "ros2msg", _ros2msg(events_schema))
        event_channel = writer.register_channel("/events", "cdr", event_schema)
        for i in range(samples):
            t = i / 1000
            values = {
                "device_time_us": 5_000_000 + i * 1000, "angle_rad": 0.8 * math.cos(5.4 * t) * math.exp(-0.05 * t),
                "cart_position_m": 0.001 * i, "cart_velocity_m_s": math.nan, "commanded_velocity_m_s": 0.0,
                "status": 19, "faults": 0, "frame_sequence": i,
            }
            writer.add_message(telemetry_channel, BASE_NS + i * 1_000_000, _cdr(telemetry, values, i), BASE_NS + i * 1_000_000, i)
            if i == 100 and events:
                writer.add_message(event_channel, BASE_NS + i * 1_000_000, _event(events_schema, *events[0]), BASE_NS, 0)
        for k, event in enumerate(events[1:], start=1):
            writer.add_message(event_channel, BASE_NS + samples * 1_000_000, _event(events_schema, *event), BASE_NS, k)
        writer.finish()
    return path


_CODES = {"bool": "?", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H", "int32": "i", "uint32": "I",
          "int64": "q", "uint64": "Q", "float32": "f", "float64": "d"}


def _cdr(fields, values: dict, i: int) -> bytes:
    out = bytearray()
    for name, kind in fields:
        value = values.get(name, i)
        if kind == "string":
            raw = str(value).encode() + b"\x00"
            out += b"\x00" * ((-len(out)) % 4) + struct.pack("<I", len(raw)) + raw
        else:
            size = struct.calcsize(_CODES[kind])
            out += b"\x00" * ((-len(out)) % size)
            if not isinstance(value, (int, float)):
                value = 0  # a text where the edited schema wants a number
            if kind.startswith(("int", "uint")):
                number = int(value) if not (isinstance(value, float) and not math.isfinite(value)) else 0
                bits = 8 * size
                low, high = (0, 2**bits - 1) if kind.startswith("uint") else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
                value = min(max(number, low), high)
            elif kind == "bool":
                value = bool(value)
            out += struct.pack("<" + _CODES[kind], value)
    return b"\x00\x01\x00\x00" + bytes(out)


def _event(schema, name: str, detail) -> bytes:
    values = {"name": name, "detail": json.dumps(detail)}
    return _cdr(schema, values, 0)
