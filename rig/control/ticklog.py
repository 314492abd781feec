"""The balance loop's per-tick log: one MCAP message per tick, plus events and a summary.

`TickLog` is the small interface the loop writes through (`tick`, `event`, `close`), so
the loop does not care which writer is behind it. `McapTickLog` writes through the
project's `rig.logio.McapLog`: channel ``/balance/tick`` (ros2msg schema
``rig_msgs/msg/BalanceTick``, CDR, every field a float64 so any of them plots in
Foxglove), the log's ``/events`` channel (catch, faults injected, the stop) and a
``balance`` metadata record with the outcome. Sequence numbers are per channel; log
times are Unix-epoch nanoseconds of the wall clock at the run's start plus the loop
clock's elapsed time (virtual time with --sim).

Off the loop thread. The loop's `tick` only packs the tick into a preallocated ring
(``capacity_ticks`` slots of 216 bytes, 8192 by default: 8 s at 1 kHz, 1.8 MB) and
wakes a writer thread every 8 ticks; that thread serialises to CDR, writes through
McapLog, closes the lz4 chunks and writes the file. Events keep their place among the
ticks (a small side queue, each tagged with the tick it precedes), so the file holds
exactly what the synchronous writer (``background=False``) writes: the same messages in
the same order with the same sequence numbers, and chunks closed at the same log times
(tests/control/test_ticklog.py). The writer thread exists before the run starts, so
`rig.control.realtime.RealtimeSession` puts it on SCHED_FIFO one below the loop, like
the driver's reader: it shares the GIL with the loop, and preempted while holding it
it would stall the loop. It is woken right after a tick, so its work falls in the
loop's sleep; the loop thread's own cost per tick and the loop's rate with each writer
are in the README (benchmarks/bench_loop.py).

When the writer falls behind and the ring is full (``when_full``): ``"drop"`` (the
default, for real time) skips the tick without waiting and counts it; ``"wait"`` (for
virtual-clock runs, where waiting costs no deadline) waits for a free slot, at most
``wait_s`` a tick, and only then drops. Drops are never silent: ``dropped_ticks``
counts them, each run of them becomes a ``ticks_dropped`` event (count, first and last
tick number) where it happened, the ``tick_log`` metadata record has the total (with
the ring's capacity and the deepest it got), and `run_balance` adds a note to its
result. Events are never dropped (a handful a run; they may exceed the ring's bound).

Crash loss: McapLog on the writer thread still closes a chunk and flushes every 0.25 s
of log time, and the writer is at most 8 ticks behind unless it fell behind, so a
SIGKILL loses about a quarter of a second: killed at 8 random ticks of a 1 kHz loop,
13-240 ms of ticks were lost, the same as with the synchronous writer.
`close` finishes the file (summary, indexes, CRCs) and is called from ``finally``: it
hands the summary to the writer thread, which drains the ring, adds the metadata and
closes the file, and waits for it. A program that ends without `close` (an uncaught
error in a script) still gets a finished file: the writer thread is not a daemon and
finishes the file once the thread that opened the log has ended.

Failure modes: `rig.logio.LogPathError` (a UsageError) naming the path when the file
cannot be created (directory not creatable, permission, file exists); `LogWriteError`
naming the path when a write fails later (disk full): the writer thread keeps the error
and the loop's next `tick` or `event` raises it (the ticks still queued are not
written), or `close` does when no tick came after it. `tick`/`event` after `close`:
ValueError.
"""

from __future__ import annotations

import collections
import struct
import threading
import time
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
    "phase",
    "energy_rad2_s2",
    "drive_est_per_s",
    "drive_est_stderr_per_s",
    "viscous_est_per_s",
    "viscous_est_stderr_per_s",
    "coulomb_est_rad_s2",
    "coulomb_est_stderr_rad_s2",
    "control_drive_per_s",
)
"""The float64 fields of one tick message, in order (times on the loop clock, s).

phase: the loop's phase as `rig.control.swingup.PHASES` numbers it (0 waiting for the
catch, 1 swinging up, 2 catching, 3 balancing, 4 letting down). energy_rad2_s2: the
bar's energy per unit inertia from the estimate (`rig.plant.energy`; 2k upright at rest).
drive_est_*, viscous_est_*, coulomb_est_*: the online estimates of the drive constant a
and of the friction while the bar swings, each with its standard error
(`rig.control.online`; NaN until there is one, or with the estimate off).
control_drive_per_s: the drive constant the law in use assumes (the swing-up's, or the
one the LQR gains were designed for; it changes at a hand-over, a `redesign` event).
"""

TICK_TOPIC = "/balance/tick"
TICK_SCHEMA = "rig_msgs/msg/BalanceTick"

DEFAULT_CAPACITY_TICKS = 8192
"""Ring slots: 8.2 s at 1 kHz (1.8 MB preallocated)."""

WAKE_EVERY_TICKS = 8
"""The loop wakes the writer thread every this many ticks (a power of two)."""

IDLE_WAKE_S = 0.05
"""The writer thread also looks at the ring this often without being woken."""

_SLOT = struct.Struct("<q" + "d" * len(TICK_FIELDS))
"""One ring slot: the log time (int64 ns) and the tick's float64 values."""


class TickLog:
    """What the balance loop needs from a log; the base class writes nothing."""

    path: str | None = None
    dropped_ticks: int = 0
    """Ticks not logged because the writer fell behind (see `McapTickLog`)."""

    def tick(self, log_time_ns: int, values: tuple) -> None:
        """One tick, ``values`` in the order of TICK_FIELDS."""

    def event(self, log_time_ns: int, kind: str, **fields) -> None:
        """A rare event (catch, fault injected, stop)."""

    def close(self, summary: dict | None = None) -> None:
        """Finish the file, with ``summary`` as metadata."""


class McapTickLog(TickLog):
    """The balance log on `rig.logio.McapLog` (see the module docstring).

    ``background``: write on a writer thread (the default) or, if False, synchronously on
    the calling thread as before (the reference the tests compare with). ``when_full``:
    ``"drop"`` or ``"wait"`` (up to ``wait_s`` a tick) when the ring of
    ``capacity_ticks`` (a power of two) is full. ``tap``: the live view's tap (see
    `rig.logio.McapLog`), fed on the writer thread as the messages are written.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        overwrite: bool = False,
        background: bool = True,
        when_full: str = "drop",
        capacity_ticks: int = DEFAULT_CAPACITY_TICKS,
        wait_s: float = 5.0,
        tap=None,
    ):
        from rig.logio import Field, LogWriteError, McapLog

        if when_full not in ("drop", "wait"):
            raise ValueError(f"when_full must be 'drop' or 'wait', got {when_full!r}")
        if capacity_ticks < 1 or capacity_ticks & (capacity_ticks - 1):
            raise ValueError(f"capacity_ticks must be a power of two, got {capacity_ticks!r}")
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create the log directory {path.parent}: {exc.strerror} (is it writable?)") from None
        self._log = McapLog(path, overwrite=overwrite, flush_interval_s=0.25, compression="lz4", tap=tap)
        self.path = str(path)
        self._channel = self._log.add_channel(TICK_TOPIC, TICK_SCHEMA, [Field(name, "float64") for name in TICK_FIELDS])
        self._write = self._log.write
        self._write_error = LogWriteError
        self._background = background
        self._when_full = when_full
        self._wait_s = float(wait_s) if when_full == "wait" else 0.0
        self._capacity = capacity_ticks
        self._closed = False
        self.dropped_ticks = 0
        self.max_queued_ticks = 0
        if not background:
            self.tick = self._tick_inline  # the synchronous writer: McapLog on this thread
            self.event = self._event_inline
            return
        # the ring: _head (ticks enqueued) is written by the loop only, _tail (ticks
        # written) by the writer thread only; both only grow
        self._size = _SLOT.size
        self._mask = capacity_ticks - 1
        self._buf = bytearray(capacity_ticks * _SLOT.size)
        self._pack_into = _SLOT.pack_into
        self._head = 0
        self._tail = 0
        self._events: collections.deque = collections.deque()  # (place among the ticks, log time, kind, fields)
        self._run_count = 0  # the drop run in progress: count, first and last tick, first log time
        self._run_first = self._run_last = 0.0
        self._run_time_ns = 0
        self._failure: str | None = None  # the writer thread's LogWriteError, as its message
        self._close_failure: str | None = None
        self._reported = False
        self._summary: dict | None = None
        self._closing = False
        self._owner = threading.current_thread()
        self._wake = threading.Event()
        self._set = self._wake.set
        self._thread = threading.Thread(target=self._run, name="rig-ticklog-writer", daemon=False)
        self._thread.start()

    # -- the loop's side -------------------------------------------------------------
    def tick(self, log_time_ns: int, values: tuple) -> None:
        if self._failure is not None or self._closed:
            self._refuse()
        head = self._head
        queued = head - self._tail
        if queued >= self._capacity and not (self._wait_s and self._wait_for_room(head)):
            self._drop(log_time_ns, values)
            return
        if self._run_count:
            self._end_drop_run()
        self._pack_into(self._buf, (head & self._mask) * self._size, log_time_ns, *values)
        self._head = head + 1
        if queued >= self.max_queued_ticks:
            self.max_queued_ticks = queued + 1
        if not head & (WAKE_EVERY_TICKS - 1):
            self._set()

    def event(self, log_time_ns: int, kind: str, **fields) -> None:
        if self._failure is not None or self._closed:
            self._refuse()
        if self._run_count:
            self._end_drop_run()
        self._events.append((self._head, log_time_ns, kind, fields))
        self._set()

    def close(self, summary: dict | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        if not self._background:
            self._close_inline(summary)
            return
        if self._run_count:
            self._end_drop_run()
        self._summary = summary
        self._closing = True
        self._set()
        self._thread.join()
        if self._close_failure is not None:
            raise self._error(self._close_failure)
        if self._failure is not None and not self._reported:
            self._reported = True
            raise self._error(self._failure)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def queued_ticks(self) -> int:
        """Ticks in the ring not yet written (0 for the synchronous writer)."""
        return self._head - self._tail if self._background else 0

    def _refuse(self):
        if self._failure is not None:
            self._reported = True
            raise self._error(self._failure)
        raise ValueError(f"{self.path}: the tick log is closed")

    def _error(self, message: str):
        return self._write_error(message)

    def _wait_for_room(self, head: int) -> bool:
        """Wait (``when_full="wait"``) until the writer frees a slot; False after ``wait_s``."""
        deadline = time.monotonic() + self._wait_s
        self._set()
        while head - self._tail >= self._capacity:
            if self._failure is not None:
                self._refuse()
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0002)
        return True

    def _drop(self, log_time_ns: int, values: tuple) -> None:
        self.dropped_ticks += 1
        if not self._run_count:
            self._run_first = values[0]
            self._run_time_ns = log_time_ns
        self._run_count += 1
        self._run_last = values[0]

    def _end_drop_run(self) -> None:
        """The drop run is over: an event where it happened (before the next tick)."""
        detail = {"count": self._run_count, "first_tick": self._run_first, "last_tick": self._run_last}
        self._events.append((self._head, self._run_time_ns, "ticks_dropped", detail))
        self._run_count = 0

    def _stats(self) -> dict:
        return {
            "writer": "thread" if self._background else "inline",
            "capacity_ticks": self._capacity,
            "when_full": self._when_full,
            "max_queued_ticks": self.max_queued_ticks,
            "dropped_ticks": self.dropped_ticks,
        }

    # -- the writer thread -------------------------------------------------------------
    def _run(self) -> None:
        owner = self._owner
        try:
            while not self._closing:
                self._wake.wait(IDLE_WAKE_S)
                self._wake.clear()
                self._drain()
                if not owner.is_alive():  # its thread ended without close: finish the file
                    self._closed = True
                    break
        finally:
            self._finish()

    def _drain(self) -> None:
        """Write every queued tick and event in order (discard them after a failure)."""
        if self._failure is not None:
            self._tail = self._head
            self._events.clear()
            return
        buf, size, mask, unpack_from = self._buf, self._size, self._mask, _SLOT.unpack_from
        write, channel, events = self._write, self._channel, self._events
        tail = self._tail
        try:
            while True:
                if events and events[0][0] <= tail:
                    _place, log_time_ns, kind, fields = events[0]
                    self._log.event(log_time_ns, kind, **fields)
                    events.popleft()
                    continue
                if tail == self._head:
                    return
                values = unpack_from(buf, (tail & mask) * size)
                write(channel, values[0], values[1:])
                tail += 1
                self._tail = tail
        except self._write_error as exc:
            self._failure = str(exc)
        except Exception as exc:  # a bug here must still stop the run, not lose the log quietly
            self._failure = f"{self.path}: the log's writer thread failed: {exc!r}"
        self._tail = self._head
        events.clear()

    def _finish(self) -> None:
        """Drain, add the metadata and close the file (on the writer thread)."""
        self._drain()
        try:
            try:
                self._log.add_metadata("tick_log", self._stats())
                if self._summary:
                    self._log.add_metadata("balance", self._summary)
            finally:
                self._log.close()
        except self._write_error as exc:
            if self._failure is None:
                self._failure = str(exc)
            else:
                self._close_failure = str(exc)
        except Exception as exc:
            self._close_failure = f"{self.path}: the log's writer thread failed while closing the file: {exc!r}"

    # -- synchronous (background=False) ------------------------------------------------
    def _tick_inline(self, log_time_ns: int, values: tuple) -> None:
        if self._closed:
            self._refuse_closed()
        self._write(self._channel, log_time_ns, values)

    def _event_inline(self, log_time_ns: int, kind: str, **fields) -> None:
        if self._closed:
            self._refuse_closed()
        self._log.event(log_time_ns, kind, **fields)

    def _refuse_closed(self):
        raise ValueError(f"{self.path}: the tick log is closed")

    def _close_inline(self, summary: dict | None) -> None:
        if self._log.closed:
            return
        try:
            self._log.add_metadata("tick_log", self._stats())
            if summary:
                self._log.add_metadata("balance", summary)
        finally:
            self._log.close()
