"""One recording on an open rig into an open log: the I/O half of the recorder.

`RecordingSession` owns the plumbing every kind of recording shares: clearing faults an
earlier session left latched, starting telemetry, anchoring log time at the first
sample, `pump` (wait for the next poll, write every new sample to /telemetry, the link
counters to /link about once a second, refresh the progress line), events, unclamping,
the summary and finishing the log. What a recording does with its samples lives in
`rig.record.free_vibration` and `rig.record.drive_steps`.

Failure modes: `DeviceFault` when a latched fault cannot be cleared (its cause is still
there); `RigConnectionError` from `pump` when no sample arrives within
``link_timeout_s``; `LogWriteError` when the log cannot be written. `finish_after_error`
and `discard` never raise for a dead link or a failing log.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rig.console import Console, StopSignals
from rig.errors import DeviceFault, RigConnectionError, RigError
from rig.interface import Rig, describe_faults
from rig.logio import TimeAnchor, link_values, telemetry_values
from rig.logio.writer import Channel, McapLog
from rig.record.config import RecordConfig
from rig.record.detect import RecordingEnd, wrap_angle


class ReleaseTimeout(RigError):
    """The pendulum was not lifted and released in time; nothing was recorded."""


class RecordingCancelled(RigError):
    """Ctrl-C or SIGTERM before the release: the cart was unclamped, nothing was recorded;
    ``exit_code`` is the signal's (130 Ctrl-C, 143 SIGTERM)."""

    exit_code = 130

    def __init__(self, message: str, exit_code: int = 130):
        super().__init__(message)
        self.exit_code = exit_code


class RecordingSession:
    """Samples from ``rig`` into ``log`` (see the module docstring).

    ``t_us``, ``angle`` (wrapped to (-pi, pi]) and ``cart`` hold every sample written so
    far; ``faults_seen`` the faults latched since the start.
    """

    def __init__(
        self,
        rig: Rig,
        log: McapLog,
        telemetry: Channel,
        link: Channel,
        config: RecordConfig,
        *,
        telemetry_rate_hz: int,
        first_sample_timeout_s: float,
        stop: StopSignals,
        console: Console,
    ):
        self.rig = rig
        self.clock = rig.clock
        self.log = log
        self.telemetry = telemetry
        self.link = link
        self.config = config
        self.rate_hz = telemetry_rate_hz
        self.first_sample_timeout_s = first_sample_timeout_s
        self.stop = stop
        self.console = console
        self.anchor: TimeAnchor | None = None
        self.t_us: list[int] = []
        self.angle: list[float] = []
        self.cart: list[float] = []
        self.faults_seen = 0
        self.stepping = False
        self.dropped = 0
        self.clamped = False
        self._next_poll = 0.0
        self._next_link_us = 0
        self._last_event_ns = 0
        self.progress_text = None
        self.commanded_m_s: float | None = None

    # -- start ---------------------------------------------------------------------
    def start(self) -> None:
        """Clear old faults, start telemetry, anchor the log time at the first sample."""
        self._clear_faults()
        self.rig.start_telemetry(self.rate_hz)
        self.rig.collect(True)
        first = self.rig.wait_for_sample(max(self.config.link_timeout_s, self.first_sample_timeout_s))
        self.anchor = TimeAnchor.at_sample(first, self.clock)
        self._next_poll = self.clock.now()
        self._next_link_us = first.device_time_us
        self.pump()

    def _clear_faults(self) -> None:
        """Clear what an earlier session left latched (its watchdog trips once that host stops
        pinging); `faults_seen` then counts only faults latched during this recording."""
        try:
            self.rig.clear_faults()
        except DeviceFault as exc:
            latched = f" ({describe_faults(exc.faults)})" if exc.faults else ""
            raise DeviceFault(
                f"{self.rig.info.port}: cannot clear the latched fault{latched}: its cause is still present "
                "(cart at a travel limit, e-stop pressed or encoder disconnected?); remove it and record again",
                exc.faults,
            ) from None
        self.faults_seen = 0

    # -- samples and events --------------------------------------------------------
    def now_ns(self) -> int:
        return self.anchor.host_log_time_ns(self.clock.now())

    def event(self, name: str, log_time_ns: int | None = None, **detail) -> None:
        """Log an event at ``log_time_ns`` (a device time mapped by the anchor), else now on
        the host clock, but never before the event logged last: the two clocks are anchored
        once and can disagree by the link's latency, and a reader sorts events by log time."""
        if log_time_ns is None:
            log_time_ns = max(self.now_ns(), self._last_event_ns)
        self._last_event_ns = max(self._last_event_ns, log_time_ns)
        self.log.event(log_time_ns, name, **detail)

    def pump(self) -> int:
        """Wait for the next poll, write every new sample; returns how many arrived.

        While the samples are late, the velocity being held (``commanded_m_s``, during
        drive steps) is sent again every poll interval, so a short hold-up of the telemetry
        alone does not trip the device watchdog; `RigConnectionError` when nothing arrives
        within ``link_timeout_s``.
        """
        self.clock.sleep_until(self._next_poll)
        self._next_poll = max(self._next_poll + self.config.poll_interval_s, self.clock.now())
        batch = self.rig.drain()
        if not batch:
            give_up = self.clock.now() + self.config.link_timeout_s
            while not batch:
                try:
                    self.rig.wait_for_sample(min(self.config.poll_interval_s, max(give_up - self.clock.now(), 0.0)))
                except RigConnectionError:
                    if self.rig.link_lost:
                        raise
                    if self.clock.now() >= give_up:
                        raise RigConnectionError(
                            f"no telemetry from {self.rig.info.port} within {self.config.link_timeout_s:g} s: "
                            "is the link up and telemetry started?"
                        ) from None
                    if self.commanded_m_s is not None:
                        self.rig.set_velocity(self.commanded_m_s)
                batch = self.rig.drain()
        anchor, log, channel = self.anchor, self.log, self.telemetry
        period_us = 1e6 / self.rate_hz
        last = self.t_us[-1] if self.t_us else None
        for s in batch:
            t = s.device_time_us
            log.write(channel, anchor.log_time_ns(t), telemetry_values(s), anchor.host_log_time_ns(s.received_s))
            if last is not None and t - last > 1.5 * period_us:
                self.dropped += round((t - last) / period_us) - 1
            last = t
            self.t_us.append(t)
            self.angle.append(wrap_angle(s.angle_rad))
            self.cart.append(s.cart_position_m)
            self.faults_seen |= int(s.faults)
        if last is not None and last >= self._next_link_us:
            log.write(self.link, anchor.log_time_ns(last), link_values(self.rig.counters()))
            self._next_link_us = last + 1_000_000
        if self.progress_text:
            self.console.progress(self.progress_text(), self.config.progress_interval_s)
        return len(batch)

    def amplitude(self, start: int, end: int | None = None) -> float:
        """Half the peak-to-peak (wrapped) angle of samples ``start:end``, rad."""
        window = np.asarray(self.angle[start:end])
        return float(np.ptp(window) / 2.0) if window.size else 0.0

    def index_at(self, device_us: int) -> int:
        return int(np.searchsorted(np.asarray(self.t_us), device_us))

    # -- stopping ------------------------------------------------------------------
    def stop_drive(self) -> None:
        try:
            self.rig.set_velocity(0.0)
        except RigError:
            pass

    def unclamp(self) -> str:
        """Release the cart; returns a warning ('' when fine)."""
        if not self.clamped:
            return ""
        try:
            self.rig.clamp(False)
            self.clamped = False
            self.event("unclamped")
            return ""
        except RigError as exc:
            return f"could not unclamp the cart: {exc}"

    def discard(self) -> None:
        """Abandon the log: close it and delete the file (nothing worth keeping was recorded)."""
        try:
            self.log.close()
        except RigError:
            pass
        try:
            self.log.path.unlink()
        except OSError:
            pass

    # -- summary and finish --------------------------------------------------------
    def common_summary(self, kind: str, start: int, end: int, ended: RecordingEnd) -> dict:
        counters = self.rig.counters()
        samples = max(end - start, 0)
        duration = (self.t_us[end - 1] - self.t_us[start]) * 1e-6 if samples > 1 else 0.0
        return {
            "kind": kind,
            "port": self.rig.info.port,
            "simulated": self.rig.is_simulated,
            "samples": samples,
            "samples_logged": len(self.t_us),
            "rate_hz": (samples - 1) / duration if duration > 0 else 0.0,
            "duration_s": duration,
            "ended": ended,
            "dropped_samples": self.dropped,
            "crc_errors": counters.crc_errors,
            "sequence_gaps": counters.sequence_gaps,
            "faults": describe_faults(self.faults_seen),
        }

    def finish(self, summary: dict, ended_at_us: int) -> dict:
        """Log the end, unclamp, store the summary and close the log; returns ``summary``."""
        self.event("recording_ended", self.anchor.log_time_ns(ended_at_us), reason=summary["ended"], samples=summary["samples"])
        warning = self.unclamp()
        if warning:
            summary["warning"] = warning
        self.log.add_metadata("summary", summary)
        if not self.rig.link_lost:
            try:  # the device's own counters at the end (metadata "device" has them at the start)
                self.log.add_metadata("device_health_at_end", dataclasses.asdict(self.rig.device_health()))
            except RigError:
                pass
        self.log.close()
        self.console.done()
        return summary

    def finish_after_error(self, kind: str, start: int, ended: RecordingEnd) -> None:
        """Best effort after an error: end the log, unclamp, close the file."""
        self.stop_drive()
        try:
            end = len(self.t_us)
            if end:
                self.finish(self.common_summary(kind, start, end, ended), self.t_us[-1])
        except (RigError, OSError):
            self.unclamp()
            try:
                self.log.close()
            except RigError:
                pass
        self.console.done()
