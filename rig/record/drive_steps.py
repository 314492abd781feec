"""Velocity steps of the free cart, for the drive constant a of eq. (1).

With the pendulum hanging and the cart unclamped, `record_drive_steps` commands
+v, 0, -v, 0, -v, 0, +v, 0 for ``step_s`` each (so the cart returns to its start), with
``settle_s`` at rest before and after, and logs it like a free vibration: the telemetry
holds the commanded velocity u and the cart position x, so `load_record` gives t, u, x.
`plan_drive_steps` is the pure part: the step list and the check that the cart stays
inside the travel.

Failure modes: `UsageError` before the cart moves when the steps are faster than the
safe maximum or would leave the travel range less the margin; `SafetyStop` when the cart
reaches half the travel margin (drive stopped); `DeviceFault` when the device latches a
fault; `RigConnectionError` after finishing a valid file when the rig is lost.
"""

from __future__ import annotations

from rig.errors import DeviceFault, RigConnectionError, SafetyStop, UsageError
from rig.interface import describe_faults
from rig.record.config import DriveStepConfig
from rig.record.detect import RecordingEnd
from rig.record.session import RecordingSession

STEP_CYCLE = (1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0, 0.0)
"""One cycle of steps in units of the step velocity: out, back, out the other way, back."""


def plan_drive_steps(
    steps: DriveStepConfig,
    *,
    cart_m: float,
    safe_max_velocity_m_s: float,
    travel_min_m: float,
    travel_max_m: float,
    travel_margin_m: float,
    duration_s: float | None = None,
) -> list[float]:
    """The commanded velocities (m/s), one per step, or `UsageError` if they are unsafe."""
    v, step_s = steps.velocity_m_s, steps.step_s
    if v > safe_max_velocity_m_s:
        raise UsageError(f"drive_step.velocity_m_s = {v:g} m/s is above the safe maximum {safe_max_velocity_m_s:g} m/s")
    cycle = [v * s for s in STEP_CYCLE]
    cycles = steps.cycles if duration_s is None else max(int(duration_s // (len(cycle) * step_s)), 1)
    reach = v * step_s + v / 10.0  # the drive's lag adds about v/a; a >= 10 1/s on any sensible rig
    low = travel_min_m + travel_margin_m
    high = travel_max_m - travel_margin_m
    if not (low <= cart_m - reach and cart_m + reach <= high):
        raise UsageError(
            f"the cart is at {cart_m:+.3f} m; drive steps of {v:g} m/s for {step_s:g} s move it {reach:.3f} m each way, "
            f"past the travel range {low:+.3f} .. {high:+.3f} m (limits less the margin): move the cart to the middle "
            "of the rail or reduce drive_step.velocity_m_s or step_s in configs/record.yaml"
        )
    return cycle * cycles


def record_drive_steps(session: RecordingSession, duration_s: float | None) -> dict:
    """Run the steps (``duration_s`` None: the configured cycles) and return the summary."""
    rig = session.rig
    steps_config = session.config.drive_step
    try:
        session.start()
        rig.clamp(False)
        session.event("unclamped")
        plan = plan_drive_steps(
            steps_config,
            cart_m=session.cart[-1],
            safe_max_velocity_m_s=rig.safe_max_velocity_m_s,
            travel_min_m=rig.info.travel_min_m,
            travel_max_m=rig.info.travel_max_m,
            travel_margin_m=rig.travel_margin_m,
            duration_s=duration_s,
        )
    except BaseException:
        session.discard()
        session.console.done()
        raise
    v, step_s = steps_config.velocity_m_s, steps_config.step_s
    command = 0.0
    session.progress_text = lambda: f"drive steps: u {command:+.3f} m/s  cart {session.cart[-1]:+.4f} m  {len(session.t_us)} samples"
    ended = RecordingEnd.STEPS_DONE
    start = len(session.t_us)
    lost = None
    try:
        _hold_velocity(session, 0.0, steps_config.settle_s)
        start = len(session.t_us) - 1  # the last sample before the first step starts the record
        session.event("steps_started", session.anchor.log_time_ns(session.t_us[start]), device_time_us=session.t_us[start], steps=len(plan))
        session.stepping = True
        for command in plan:
            session.event("step", velocity_m_s=command)
            if not _hold_velocity(session, command, step_s):
                ended = RecordingEnd.INTERRUPTED
                break
        command = 0.0
        rig.set_velocity(0.0)
        if ended == RecordingEnd.STEPS_DONE:
            _hold_velocity(session, 0.0, steps_config.settle_s)
    except RigConnectionError as exc:
        lost = exc
        ended = RecordingEnd.CONNECTION_LOST
    except (SafetyStop, DeviceFault):
        session.finish_after_error("drive_step", start, RecordingEnd.SAFETY_STOP)
        raise
    except BaseException:
        session.finish_after_error("drive_step", start, RecordingEnd.ERROR)
        raise
    session.stop_drive()
    end = len(session.t_us)
    summary = session.common_summary("drive_step", start, end, ended)
    cart = session.cart[start:end] if end > start else [0.0]
    summary.update(
        {
            "steps": len(plan),
            "step_velocity_m_s": v,
            "step_s": step_s,
            "cart_min_m": float(min(cart)),
            "cart_max_m": float(max(cart)),
        }
    )
    session.finish(summary, session.t_us[-1])
    if lost is not None:
        raise RigConnectionError(f"{lost}; {session.log.path} is complete and valid with the samples received before")
    return summary


def _hold_velocity(session: RecordingSession, velocity: float, seconds: float) -> bool:
    """Command ``velocity`` for ``seconds`` (re-sent every poll); False when stopped by a signal."""
    rig = session.rig
    end = session.clock.now() + seconds
    low = rig.info.travel_min_m + rig.travel_margin_m / 2
    high = rig.info.travel_max_m - rig.travel_margin_m / 2
    rig.set_velocity(velocity)
    session.commanded_m_s = velocity
    while session.clock.now() < end - 1e-9:
        if session.stop.requested:
            return False
        session.pump()
        x = session.cart[-1]
        if not low <= x <= high:
            raise SafetyStop("travel", f"the cart reached {x:+.3f} m, inside the travel margin of {rig.info.port}: drive stopped")
        if session.faults_seen:
            when = "during the drive steps" if session.stepping else "at rest, before the drive steps started"
            raise DeviceFault(f"{rig.info.port} latched a fault {when}: {describe_faults(session.faults_seen)}", session.faults_seen)
        rig.set_velocity(velocity)
    return True
