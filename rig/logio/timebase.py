"""Log time for MCAP: device microseconds mapped to Unix-epoch nanoseconds.

The device clock (telemetry ``device_time_us``, 64-bit, monotonic) is the time base of
every sample; Foxglove and other MCAP tools expect Unix-epoch nanoseconds. `TimeAnchor`
ties the two together once, at the first sample of a session: the wall clock at that
sample's arrival (``time.time_ns()`` less the sample's age on the host's monotonic
clock). After that, log times follow the device clock alone, so wall-clock steps (NTP)
during a recording cannot reorder or stretch it, and intervals in the log are exactly the
device's. Host-side moments (an event after the last sample) are mapped through the host
monotonic clock from the same anchor.

Failure modes: none; times before the anchor are allowed (they map to earlier log times).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from rig.interface import Clock, Sample


@dataclass(frozen=True)
class TimeAnchor:
    """``device_time_us`` and ``host_s`` (monotonic) both correspond to ``unix_ns``."""

    device_time_us: int
    host_s: float
    unix_ns: int

    @classmethod
    def at_sample(cls, sample: Sample, clock: Clock, wall_ns: int | None = None) -> "TimeAnchor":
        """Anchor at ``sample``: its arrival on ``clock`` is taken as now on the wall clock less its age."""
        wall_ns = time.time_ns() if wall_ns is None else wall_ns
        age_s = max(clock.now() - sample.received_s, 0.0)
        return cls(sample.device_time_us, sample.received_s, wall_ns - round(age_s * 1e9))

    def log_time_ns(self, device_time_us: int) -> int:
        """The Unix-epoch ns of a device time."""
        return self.unix_ns + (device_time_us - self.device_time_us) * 1000

    def host_log_time_ns(self, host_s: float) -> int:
        """The Unix-epoch ns of a moment on the host's monotonic clock."""
        return self.unix_ns + round((host_s - self.host_s) * 1e9)

    def device_time_at(self, host_s: float) -> int:
        """The device time (us) that corresponds to ``host_s``, by the anchor."""
        return self.device_time_us + round((host_s - self.host_s) * 1e6)
