"""The balance loop's per-tick log: one MCAP message per tick, plus events and a summary.

`TickLog` is the small interface the loop writes through (`tick`, `event`, `close`), so
the loop does not care which writer is behind it. `McapTickLog` writes through the
project's `rig.logio.McapLog`: channel ``/balance/tick`` (ros2msg schema
``rig_msgs/msg/BalanceTick``, CDR, every field a float64 so any of them plots in
Foxglove), the log's ``/events`` channel (catch, faults injected, the stop) and a
``balance`` metadata record with the outcome. Sequence numbers are per channel; log
times are Unix-epoch nanoseconds of the wall clock at the run's start plus the loop
clock's elapsed time (virtual time with --sim). McapLog flushes every 0.25 s of log time
(small lz4 chunks, each closed in a fraction of a 1 ms tick; a whole second's chunk took
up to 1 ms and cost a deadline), so a crash loses at most about a quarter of a second;
`close` finishes the file (summary, indexes, CRCs) and is called from ``finally``.

Failure modes: `rig.logio.LogPathError` (a UsageError) naming the path when the file
cannot be created (directory not creatable, permission, file exists); `LogWriteError`
naming the path when a write fails later (disk full).
"""

from __future__ import annotations

from pathlib import Path

from rig.errors import UsageError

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

TICK_TOPIC = "/balance/tick"
TICK_SCHEMA = "rig_msgs/msg/BalanceTick"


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
    """The balance log on `rig.logio.McapLog` (see the module docstring)."""

    def __init__(self, path: str | Path, *, overwrite: bool = False):
        from rig.logio import Field, McapLog

        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create the log directory {path.parent}: {exc.strerror} (is it writable?)") from None
        self._log = McapLog(path, overwrite=overwrite, flush_interval_s=0.25, compression="lz4")
        self.path = str(path)
        self._channel = self._log.add_channel(TICK_TOPIC, TICK_SCHEMA, [Field(name, "float64") for name in TICK_FIELDS])
        self._write = self._log.write

    def tick(self, log_time_ns: int, values: tuple) -> None:
        self._write(self._channel, log_time_ns, values)

    def event(self, log_time_ns: int, kind: str, **fields) -> None:
        self._log.event(log_time_ns, kind, **fields)

    def close(self, summary: dict | None = None) -> None:
        if self._log.closed:
            return
        try:
            if summary:
                self._log.add_metadata("balance", summary)
        finally:
            self._log.close()
