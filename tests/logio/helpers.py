"""Shared helpers for the logio tests: synthetic telemetry logs written with McapLog."""

from __future__ import annotations

import math
from pathlib import Path

from mcap.reader import make_reader

from rig.logio import TELEMETRY_FIELDS, Attachment, McapLog

BASE_NS = 1_700_000_000_000_000_000


def telemetry_row(i: int, rate_hz: int = 1000) -> tuple:
    """Sample i of a decaying swing at ``rate_hz`` (device time starts at 5 s)."""
    t = i / rate_hz
    return (5_000_000 + i * 1_000_000 // rate_hz, 0.8 * math.cos(5.4 * t) * math.exp(-0.05 * t), 0.001 * i, math.nan, 0.0, 19, 0, i & 0xFFFF)


def write_log(path: Path, n: int, *, close: bool = True, events: bool = True, rate_hz: int = 1000) -> McapLog:
    """A telemetry log of ``n`` samples with release/end events; left open when ``close`` is False."""
    log = McapLog(
        path,
        metadata={"session": {"kind": "free_vibration", "note": "test"}, "config.sim": {"plant": {"length_m": 0.5}}},
        attachments=[Attachment("configs/sim.yaml", b"plant:\n  length_m: 0.5\n", "application/yaml")],
    )
    telemetry = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    period_ns = 1_000_000_000 // rate_hz
    for i in range(n):
        row = telemetry_row(i, rate_hz)
        log_time = BASE_NS + i * period_ns
        if events and i == 100:
            log.event(log_time, "release_detected", release_device_time_us=row[0], angle_rad=row[1])
        log.write(telemetry, log_time, row)
    if events:
        log.event(BASE_NS + (n - 1) * period_ns, "recording_ended", reason="duration")
    if close:
        log.close()
    return log


def damaged_copy(path, tmp_path, where: str):
    """A copy of ``path`` with one byte of its second chunk changed: the zstd frame's magic
    number (the chunk does not decompress) or the middle of the compressed data (CRC)."""
    with open(path, "rb") as stream:
        chunk = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(path.read_bytes())
    start, end = chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length
    magic = data.index(b"\x28\xb5\x2f\xfd", start, end)
    offset = magic + 1 if where == "frame" else (magic + end) // 2
    data[offset] ^= 0xFF
    bad = tmp_path / f"damaged-{where}.mcap"
    bad.write_bytes(bytes(data))
    return bad



def write_balance_log(path, n: int = 50):
    """A balance log as `rig balance` writes it: /balance/tick and /events, no /telemetry."""
    from rig.control.ticklog import TICK_FIELDS, McapTickLog

    log = McapTickLog(path, overwrite=False)
    for i in range(n):
        values = tuple(float(i) if name == "tick" else 0.001 * i + k for k, name in enumerate(TICK_FIELDS))
        log.tick(1_700_000_000_000_000_000 + i * 1_000_000, values)
    log.event(1_700_000_000_000_000_000, "catch", alpha_rad=0.01)
    log.close({"stop": "duration"})
    return TICK_FIELDS

