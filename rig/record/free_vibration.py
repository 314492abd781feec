"""A clamped free vibration: wait for the release, record until the swing has decayed.

`record_free_vibration(session, ...)`: clamp the cart; on the simulated rig hold the bar at
the given angle and let go (on hardware, tell the operator to lift it and let go); find
the release with `ReleaseDetector`; record until `DecayDetector` says the amplitude has
decayed into the noise (``end_noise_factor`` times the noise measured while held, at
least ``end_min_counts`` encoder steps) or the time limit after the release has passed;
unclamp; return the summary. The log keeps the angle as measured; detection and summary
use it wrapped to (-pi, pi].

Failure modes (the log is discarded and the cart unclamped before the release):
`ReleaseTimeout` when nothing is released within ``release_timeout_s``;
`RecordingCancelled` on a stop signal before the release; any other error before the
release re-raised with "nothing recorded" added. After the release: a stop signal ends
the recording ("interrupted"); a lost rig finishes a valid file and raises
`RigConnectionError`; any other error closes the log as far as it can and propagates.
"""

from __future__ import annotations

from rig.errors import RigConnectionError, RigError
from rig.record.detect import DecayDetector, Lifted, RecordingEnd, Release, ReleaseDetector
from rig.record.session import RecordingCancelled, RecordingSession, ReleaseTimeout


def record_free_vibration(session: RecordingSession, duration_s: float | None, sim_hold_angle_rad: float | None) -> dict:
    """Record one free vibration; ``duration_s`` None records up to ``max_duration_s``.

    ``sim_hold_angle_rad``: where the simulated rig's operator holds the bar (used only
    when the rig is simulated).
    """
    config = session.config
    try:
        session.start()
        session.rig.clamp(True)
        session.clamped = True
        session.event("clamped")
        session.rig.keepalive(True)
        release = _await_release(session, sim_hold_angle_rad)
    except BaseException as exc:
        warning = session.unclamp()
        session.discard()
        session.console.done()
        if isinstance(exc, RigError) and exc.args:
            notes = [] if isinstance(exc, (ReleaseTimeout, RecordingCancelled)) else ["nothing recorded"]
            notes += [warning] if warning else []
            if notes:
                exc.args = (f"{exc.args[0]}; {'; '.join(notes)}", *exc.args[1:])
        raise
    limit_s = duration_s if duration_s is not None else config.max_duration_s
    return _record_decay(session, release, limit_s, RecordingEnd.DURATION if duration_s is not None else RecordingEnd.MAX_DURATION)


def _await_release(session: RecordingSession, sim_hold_angle_rad: float | None) -> Release:
    config = session.config
    rig = session.rig
    simulator = rig.simulator
    if simulator is not None:
        hold = sim_hold_angle_rad if sim_hold_angle_rad is not None else 1.0
        simulator.hold(hold)
        session.event("sim_hold", angle_rad=hold)
    else:
        session.console.say(
            f"cart clamped. Lift the pendulum (more than {config.lift_threshold_rad:g} rad, e.g. to 1 rad), hold it still, "
            f"and let go; waiting up to {config.release_timeout_s:g} s (Ctrl-C to cancel)"
        )
    session.progress_text = lambda: f"waiting for the release: angle {session.angle[-1]:+.3f} rad"
    deadline = session.clock.now() + config.release_timeout_s
    detector = ReleaseDetector(
        rate_hz=session.rate_hz,
        radians_per_count=rig.info.radians_per_count,
        lift_threshold_rad=config.lift_threshold_rad,
        still_window_s=config.still_window_s,
        release_drop_rad=config.release_drop_rad,
        first_index=len(session.angle),
    )
    released_by_sim = False
    while True:
        if session.stop.requested:
            raise RecordingCancelled(
                f"stopped before the pendulum was released; nothing recorded, no {session.log.path} written", session.stop.exit_code
            )
        if session.clock.now() > deadline:
            raise ReleaseTimeout(
                f"no release detected within {config.release_timeout_s:g} s on {rig.info.port}: lift the "
                f"pendulum more than {config.lift_threshold_rad:g} rad, hold it still for {config.still_window_s:g} s and "
                f"let go (is the encoder connected? angle now {session.angle[-1]:+.4f} rad); no file written"
            )
        scan = len(session.angle)
        session.pump()
        for j in range(scan, len(session.angle)):
            found = detector.feed(session.t_us[j], session.angle[j])
            if isinstance(found, Lifted):
                session.event("lifted", session.anchor.log_time_ns(found.device_time_us), angle_rad=found.angle_rad)
            elif isinstance(found, Release):
                session.event(
                    "release_detected",
                    session.anchor.log_time_ns(found.device_time_us),
                    release_device_time_us=found.device_time_us,
                    angle_rad=found.angle_rad,
                    held_angle_rad=found.held_angle_rad,
                    noise_rad=found.noise_rad,
                    detected_after_s=found.detected_after_s,
                )
                return found
        if simulator is not None and detector.held_angle_rad is not None and not released_by_sim:
            if session.t_us[-1] - detector.held_since_us >= config.sim_hold_s * 1e6:
                simulator.release()
                released_by_sim = True


def _record_decay(session: RecordingSession, release: Release, limit_s: float, limit_reason: RecordingEnd) -> dict:
    config = session.config
    start = release.index
    window_n = max(int(config.decay_window_s * session.rate_hz), 2)
    threshold = max(config.end_noise_factor * release.noise_rad, config.end_min_counts * session.rig.info.radians_per_count)
    decay = DecayDetector(
        start_us=release.device_time_us,
        limit_s=limit_s,
        limit_reason=limit_reason,
        window_s=config.decay_window_s,
        window_n=window_n,
        threshold_rad=threshold,
    )
    fed = start
    session.progress_text = lambda: (
        f"recording {(session.t_us[-1] - release.device_time_us) * 1e-6:.1f} s  {len(session.t_us) - start} samples  "
        f"amplitude {decay.amplitude_rad:.4f} rad"
    )
    ended = None
    lost: RigConnectionError | None = None
    try:
        while ended is None:
            if session.stop.requested:
                ended = RecordingEnd.INTERRUPTED
                break
            try:
                session.pump()
            except RigConnectionError as exc:
                lost = exc
                ended = RecordingEnd.CONNECTION_LOST
                break
            for j in range(fed, len(session.t_us)):
                decay.feed(session.t_us[j], session.angle[j])
            fed = len(session.t_us)
            ended = decay.check()
    except BaseException:
        session.finish_after_error("free_vibration", start, RecordingEnd.ERROR)
        raise
    end = len(session.t_us)
    if ended == limit_reason:
        end = min(session.index_at(decay.end_us) + 1, len(session.t_us))
    summary = session.common_summary("free_vibration", start, end, ended)
    end_n = max(1, min(window_n, (end - start) // 2))  # a short run's end is its second half, never the start's window
    summary.update(
        {
            "release_angle_rad": release.angle_rad,
            "amplitude_start_rad": session.amplitude(start, min(start + window_n, end)),
            "amplitude_end_rad": session.amplitude(max(end - end_n, start), end),
            "noise_rad": release.noise_rad,
            "end_threshold_rad": threshold,
        }
    )
    ended_at_us = session.t_us[end - 1]
    if lost is not None:
        session.event("connection_lost", session.anchor.log_time_ns(ended_at_us), error=str(lost))
        summary["warning"] = "the rig was lost; the cart may still be clamped"
        session.clamped = False
        session.finish(summary, ended_at_us)
        raise RigConnectionError(
            f"{lost} after {summary['duration_s']:.1f} s of recording; {session.log.path} is complete and valid "
            f"with the {summary['samples']} samples received before"
        )
    return session.finish(summary, ended_at_us)
