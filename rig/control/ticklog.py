"""The balance loop's per-tick log: one MCAP message per tick, plus events and a summary.

`TickLog` is the small interface the loop writes through (`tick`, `event`, `close`), so
the loop does not care which writer is behind it. `McapTickLog` writes MCAP with the
`mcap` package: channel ``/balance/tick`` (ros2msg schema ``rig_msgs/BalanceTick``, CDR,
every field a float64, so Foxglove plots any of them), channel ``/balance/event`` (JSON:
catch, faults injected, the stop), and a ``balance`` metadata record with the outcome.
Each channel has its own sequence counter; log times are Unix-epoch nanoseconds of the
wall clock at the run's start plus the loop clock's elapsed time (virtual time with
--sim). The file is flushed once per second of ticks, so a crash loses at most about a
second; `close` finishes it (summary and index) and is called from ``finally``.

Failure modes: `RigError` naming the path when the file cannot be created (directory
missing and not creatable, permission); a write error later is raised as `RigError` from
`tick`/`close` with the path.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

from rig.errors import RigError

TICK_FIELDS = (
    "tick",
    "planned_wake_s",
    "actual_wake_s",
    "compute_s",
    "telemetry_age_s",
    "device_time_s",
    "theta_rad",
    "alpha_rad",
    "x_m",
    "x_dot_m_s",
    "est_x_m",
    "est_x_dot_m_s",
    "est_alpha_rad",
    "est_alpha_dot_rad_s",
    "u_desired_m_s",
    "u_sent_m_s",
    "engaged",
    "deadline_misses",
)
"""The float64 fields of one tick message, in order (times on the loop clock, s)."""

TICK_SCHEMA = "\n".join(f"float64 {name}" for name in TICK_FIELDS)
_CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little endian
_TICK_STRUCT = struct.Struct("<4s" + "d" * len(TICK_FIELDS))


def decode_tick(data: bytes) -> dict[str, float]:
    """One ``/balance/tick`` message back into a dict (for tests and analysis)."""
    values = _TICK_STRUCT.unpack(data)[1:]
    return dict(zip(TICK_FIELDS, values))


class TickLog:
    """What the balance loop needs from a log; the base class writes nothing."""

    path: str | None = None

    def tick(self, log_time_ns: int, values: tuple) -> None:
        """One tick, ``values`` in the order of TICK_FIELDS."""

    def event(self, log_time_ns: int, kind: str, **fields) -> None:
        """A rare event (catch, fault injected, stop)."""

    def close(self, summary: dict | None = None) -> None:
        """Finish the file, with ``summary`` as metadata."""


class McapTickLog(TickLog):
    """MCAP writer for the balance loop (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, *, flush_every: int):
        from mcap.writer import CompressionType, Writer

        self.path = str(path)
        try:
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RigError(f"cannot create the balance log {self.path}: {exc.strerror} (is the directory writable?)") from None
        self._writer = Writer(self._file, compression=CompressionType.LZ4)
        self._writer.start(profile="", library="rig balance")
        tick_schema = self._writer.register_schema("rig_msgs/BalanceTick", "ros2msg", TICK_SCHEMA.encode())
        event_schema = self._writer.register_schema(
            "rig_msgs/BalanceEvent",
            "jsonschema",
            json.dumps({"type": "object", "properties": {"kind": {"type": "string"}}}).encode(),
        )
        self._tick_channel = self._writer.register_channel("/balance/tick", "cdr", tick_schema)
        self._event_channel = self._writer.register_channel("/balance/event", "json", event_schema)
        self._tick_seq = 0
        self._event_seq = 0
        self._flush_every = max(1, int(flush_every))
        self._closed = False
        self._pack = _TICK_STRUCT.pack
        self._add = self._writer.add_message

    def tick(self, log_time_ns: int, values: tuple) -> None:
        try:
            self._add(self._tick_channel, log_time_ns, self._pack(_CDR_HEADER, *values), log_time_ns, self._tick_seq)
            self._tick_seq += 1
            if self._tick_seq % self._flush_every == 0:
                self._writer.flush()
        except OSError as exc:
            raise RigError(f"writing the balance log {self.path} failed: {exc.strerror} (disk full?)") from None

    def event(self, log_time_ns: int, kind: str, **fields) -> None:
        data = json.dumps({"kind": kind, **fields}).encode()
        try:
            self._add(self._event_channel, log_time_ns, data, log_time_ns, self._event_seq)
        except OSError as exc:
            raise RigError(f"writing the balance log {self.path} failed: {exc.strerror} (disk full?)") from None
        self._event_seq += 1

    def close(self, summary: dict | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if summary:
                self._writer.add_metadata("balance", {k: json.dumps(v) if not isinstance(v, str) else v for k, v in summary.items()})
            self._writer.finish()
        except OSError as exc:
            raise RigError(f"finishing the balance log {self.path} failed: {exc.strerror} (disk full?)") from None
        finally:
            self._file.close()
