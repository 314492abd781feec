"""Session.event: an event stamped by the host clock is never logged before the event
logged last, whatever the two clocks' anchor says (the link's latency moves them apart;
readers sort events by log time, so 'unclamped' must not come before 'recording_ended')."""

from __future__ import annotations

from types import SimpleNamespace

from rig.logio.timebase import TimeAnchor
from rig.record.session import RecordingSession


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[int, str]] = []

    def event(self, log_time_ns: int, name: str, **_detail) -> None:
        self.events.append((log_time_ns, name))


class _Clock:
    def __init__(self, now_s: float) -> None:
        self.now_s = now_s

    def now(self) -> float:
        return self.now_s


def _session(now_s: float) -> tuple[RecordingSession, _Log]:
    log = _Log()
    rig = SimpleNamespace(clock=_Clock(now_s))
    session = RecordingSession(rig, log, None, None, None, telemetry_rate_hz=1000, first_sample_timeout_s=1.0, stop=None, console=None)
    # the anchor paired device time 0 with host time 10.000 s; a later sample arrived with
    # less latency, so the device's clock maps 3 ms ahead of the host's
    session.anchor = TimeAnchor(unix_ns=1_000_000_000_000, device_time_us=0, host_s=10.0)
    return session, log


def test_a_host_stamped_event_after_a_device_stamped_one_is_not_logged_before_it():
    session, log = _session(now_s=10.500)
    ended_ns = session.anchor.log_time_ns(503_000)  # the last sample, 3 ms "ahead" of the host's 10.500 s
    session.event("recording_ended", ended_ns)
    session.event("unclamped")
    times = [t for t, _ in log.events]
    assert times == sorted(times) and times[1] == ended_ns


def test_host_stamped_events_keep_the_host_clock_when_it_is_ahead():
    session, log = _session(now_s=10.500)
    session.event("recording_ended", session.anchor.log_time_ns(499_000))
    session.event("unclamped")
    assert log.events[1][0] == session.anchor.host_log_time_ns(10.500)
