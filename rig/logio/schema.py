"""Typed message layouts for the MCAP logs: a field list in, ros2msg schema and CDR bytes out.

A channel's messages are declared as a tuple of `Field(name, type)` with ROS 2 primitive
type names (``float64``, ``uint32``, ``string``, ...). From that one list `Layout` makes
the ros2msg schema text Foxglove and @mcap/core read, a packer that turns a tuple of
values into little-endian CDR bytes (4-byte encapsulation header, every primitive aligned
to its size from the end of the header), and the reverse: a numpy structured dtype that
decodes a whole channel of fixed-size messages in one `np.frombuffer`, or a per-message
decoder when a layout contains strings.

Why ros2msg + CDR, measured with ``benchmarks/bench_logging.py`` on this machine (two
cores, 100k telemetry messages, zstd, best of 3): writing ros2msg+CDR about 230k msg/s,
protobuf (upb, descriptor built at run time) about 170k msg/s, jsonschema+JSON about
115k msg/s; on disk 35, 38 and 42 bytes per message. CDR is the fastest to write, needs
no extra dependency, gives fixed-size messages (56 bytes for telemetry) that read back
in one ``np.frombuffer``, and Foxglove plots every numeric field of it.

Failure modes: `ValueError` at declaration time for an unknown type or a bad/duplicate
field name (a programming error, not a run-time condition); `struct.error` from `pack`
for a value that does not fit its field; `DataError`-worthy decoding problems are raised
by the reader, which knows the file name.
"""

from __future__ import annotations

import keyword
import re
import struct
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

CDR_LE_HEADER = b"\x00\x01\x00\x00"
"""CDR encapsulation header: plain CDR, little-endian."""

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

_PRIMITIVES: dict[str, tuple[str, int, str]] = {
    # ros2 type: (struct code, size = alignment in bytes, numpy dtype)
    "bool": ("?", 1, "?"),
    "int8": ("b", 1, "i1"),
    "uint8": ("B", 1, "u1"),
    "int16": ("h", 2, "<i2"),
    "uint16": ("H", 2, "<u2"),
    "int32": ("i", 4, "<i4"),
    "uint32": ("I", 4, "<u4"),
    "int64": ("q", 8, "<i8"),
    "uint64": ("Q", 8, "<u8"),
    "float32": ("f", 4, "<f4"),
    "float64": ("d", 8, "<f8"),
}
FIELD_TYPES = tuple(_PRIMITIVES) + ("string",)
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class Field:
    """One message field: ``name`` (lower_snake_case, with its unit) and a ros2 ``type``."""

    name: str
    type: str

    def __post_init__(self) -> None:
        if self.type not in FIELD_TYPES:
            raise ValueError(f"field {self.name!r}: unknown type {self.type!r} (known: {', '.join(FIELD_TYPES)})")
        if not _NAME.match(self.name) or keyword.iskeyword(self.name) or self.name.endswith("_"):
            raise ValueError(f"field name {self.name!r}: use lower_snake_case (ros2msg rule)")


def _pad(offset: int, alignment: int) -> int:
    return (-offset) % alignment


class Layout:
    """The CDR layout of one message type (see the module docstring)."""

    def __init__(self, schema_name: str, fields: Sequence[Field]):
        fields = tuple(fields)
        if not fields:
            raise ValueError(f"{schema_name}: a message needs at least one field")
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{schema_name}: duplicate field names in {names}")
        self.schema_name = schema_name
        self.fields = fields
        self.names = tuple(names)
        self.fixed = all(f.type != "string" for f in fields)
        self.schema_text = "".join(f"{f.type} {f.name}\n" for f in fields)
        if self.fixed:
            code = "<"
            offset = 0
            offsets = []
            for f in fields:
                fmt, size, _dt = _PRIMITIVES[f.type]
                pad = _pad(offset, size)
                code += "x" * pad + fmt
                offset += pad
                offsets.append(offset)
                offset += size
            self._struct = struct.Struct(code)
            self.size = len(CDR_LE_HEADER) + offset
            self.dtype = np.dtype(
                {
                    "names": list(names),
                    "formats": [_PRIMITIVES[f.type][2] for f in fields],
                    "offsets": [len(CDR_LE_HEADER) + o for o in offsets],
                    "itemsize": self.size,
                }
            )
        else:
            self._struct = None
            self.size = None
            self.dtype = None

    # -- encoding ------------------------------------------------------------------
    def pack(self, values: Sequence[Any]) -> bytes:
        """CDR bytes of one message; ``values`` in field order."""
        if self._struct is not None:
            return CDR_LE_HEADER + self._struct.pack(*values)
        return CDR_LE_HEADER + self._pack_dynamic(values)

    def _pack_dynamic(self, values: Sequence[Any]) -> bytes:
        if len(values) != len(self.fields):
            raise struct.error(f"{self.schema_name}: expected {len(self.fields)} values, got {len(values)}")
        out = bytearray()
        for f, value in zip(self.fields, values):
            if f.type == "string":
                data = str(value).encode("utf-8") + b"\x00"
                out += b"\x00" * _pad(len(out), 4)
                out += struct.pack("<I", len(data))
                out += data
            else:
                fmt, size, _dt = _PRIMITIVES[f.type]
                out += b"\x00" * _pad(len(out), size)
                out += struct.pack("<" + fmt, value)
        return bytes(out)

    # -- decoding ------------------------------------------------------------------
    def unpack(self, data: bytes) -> dict[str, Any]:
        """One message's values by field name (ValueError for bytes that do not fit)."""
        if data[:2] != CDR_LE_HEADER[:2]:
            raise ValueError(f"{self.schema_name}: not little-endian CDR (header {data[:4].hex()})")
        body = memoryview(data)[len(CDR_LE_HEADER):]
        if self._struct is not None:
            try:
                return dict(zip(self.names, self._struct.unpack_from(body)))
            except struct.error as exc:
                raise ValueError(f"{self.schema_name}: {exc}") from None
        values: dict[str, Any] = {}
        offset = 0
        try:
            for f in self.fields:
                if f.type == "string":
                    offset += _pad(offset, 4)
                    (length,) = struct.unpack_from("<I", body, offset)
                    offset += 4
                    raw = bytes(body[offset : offset + length])
                    if len(raw) != length:
                        raise ValueError(f"{self.schema_name}: string {f.name} runs past the message end")
                    values[f.name] = raw.rstrip(b"\x00").decode("utf-8", errors="replace")
                    offset += length
                else:
                    fmt, size, _dt = _PRIMITIVES[f.type]
                    offset += _pad(offset, size)
                    (values[f.name],) = struct.unpack_from("<" + fmt, body, offset)
                    offset += size
        except struct.error as exc:
            raise ValueError(f"{self.schema_name}: {exc}") from None
        return values

    def unpack_many(self, messages: Sequence[bytes]) -> np.ndarray:
        """A structured array of every message (fixed layouts only; ValueError on a wrong size)."""
        if self.dtype is None:
            raise ValueError(f"{self.schema_name}: has strings; decode messages one by one with unpack")
        if not messages:
            return np.zeros(0, dtype=self.dtype)
        sizes = {len(m) for m in messages}
        if sizes != {self.size}:
            raise ValueError(f"{self.schema_name}: message sizes {sorted(sizes)} bytes, expected {self.size}")
        return np.frombuffer(b"".join(messages), dtype=self.dtype)


def layout_from_ros2msg(schema_name: str, text: str) -> Layout:
    """Parse the simple ros2msg text this module writes (one ``type name`` per line)."""
    fields = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ValueError(f"{schema_name}: cannot read schema line {line!r}")
        fields.append(Field(parts[1], parts[0]))
    return Layout(schema_name, fields)
