"""The balance loop on the device (`rig balance --on-device`): the host designs, loads,
arms, supervises and logs; the device ticks (PROTOCOL.md 5.10).

`controller_loads` turns the host's design into the device's loads: the discrete LQR
(`Design.K_discrete`, the same gain the host loop uses), the filtered-difference
estimator of `rig.control.estimator` as the device's predict/correct rows (x and x' as
measured, alpha measured, alpha' the difference of alpha through the same first-order
filter: beta = T / (tau + T)), the supervisor's limits, and with ``--swing-up`` the
energy law and the let-down of `rig.control.swingup` on the same identified plant.

Which side runs the swing-up: the device. The catch then happens at a tick boundary
with no link in between, and the device can let the bar down on its own when the link
is lost (5.3: a cart that quick-stops under a balanced bar drops it); the host keeps the
pre-flight checks (`rig balance` refuses a swing-up that cannot work before anything
moves). The host estimates the drive constant online from the telemetry while the device
balances (`rig.control.online.DriveEstimator`, as the host loop does), and once, while
balancing, when the estimate has converged inside the gain schedule and differs from the
gains' by more than the re-design threshold, loads the schedule's gains for it
(`rig.control.schedule`; a LoadGain while armed, used from the device's next tick, its
delay state carried over: PROTOCOL.md 5.10), a `redesign` event as in the host loop.
What the host loop has and the device does not (yet): the swing-up's drive constant
re-designed before the catch, the predicted catch (`rig.control.catch`: the device
catches as soon as the bar is in the window), friction estimates, the Kalman estimator,
injected faults.

`run_device_balance` waits for the catch window (plain balance: the host arms the loop
when |alpha| is within catch_angle_rad, as the host loop engages), arms, pings (the
driver's keepalive) and wakes at the telemetry rate to drain the device's reports; each
LoopReport, with the telemetry sample of the same tick, becomes one tick of the log with
the host loop's schema (`rig.control.ticklog.TICK_FIELDS`: the device's reports are
decimated to the telemetry rate, one per telemetry frame; the device's own tick count and
overruns are in the tick and deadline_misses fields). It ends after the duration held
(Disarm: STOP, or LET_DOWN with --swing-up and then the let-down's end), on a stop of the
device's own (the reason mapped to the host loop's `StopReason`), on Ctrl-C / SIGTERM / the
live view's e-stop (Disarm at once), when no report came for STALE_REPORTS_S, or when the link is lost (the device's grace and
let-down take over; the host only reports).

Failure modes: `UsageError` for a rate the device does not offer, a run the device loop
cannot do (the Kalman estimator, --fault); the driver's errors for a refused load (a gain
too large for the fixed point is Nack(OUT_OF_RANGE)); everything after Arm ends in a
`BalanceResult`, the rig disarmed and stopped.
"""

from __future__ import annotations

import math
import signal
import time

from firmware_protocol.messages import (
    LoadEstimator,
    LoadGain,
    LoadLetDown,
    LoadLimits,
    LoadSwingUp,
    LoopFlag,
    LoopPhase,
    LoopStop,
)
from rig import plant
from rig.console import StopSignals
from rig.control.estimator import upright_angle
from rig.control.loop import BalanceResult, DurationHistogram
from rig.control.online import NOT_FOLLOWING, DriveEstimator
from rig.control.schedule import schedule_for
from rig.control.supervisor import Outcome, Stop, StopReason, Supervisor
from rig.control.swingup import PHASE_CODE, Phase
from rig.control.ticklog import TickLog
from rig.errors import RigConnectionError, RigError, UsageError

INNOVATION_LIMIT_RAD = 0.1
"""|alpha measured - alpha predicted| in one tick beyond which the device stops (ESTIMATOR):
an encoder that jumps; a bar moving 0.1 rad farther than predicted in 1 ms is not one."""

LINK_GRACE_S = 0.5
"""How long the device balances on after the host link is lost (at most the device's
max_link_grace_s), before its controlled stop (5.3)."""

STALE_REPORTS_S = 1.0
"""No LoopReport for this long (host clock) while armed ends the run (stale_telemetry): the
device, or its link, has stopped (its own watchdog and grace then stop the cart)."""

MAX_REPORT_TELEMETRY_HZ = 1000
"""The fastest telemetry (and so report) rate asked for: a telemetry frame and a report
take about 0.8 ms at 1 Mbaud."""

STOP_REASONS = {
    LoopStop.ANGLE: StopReason.ANGLE_LIMIT,
    LoopStop.TRAVEL: StopReason.TRAVEL_LIMIT,
    LoopStop.ESTIMATOR: StopReason.ENCODER_FROZEN,
    LoopStop.FAULT: StopReason.DEVICE_FAULT,
    LoopStop.LINK_LOST: StopReason.LINK_LOST,
    LoopStop.OVERRUN: StopReason.DEVICE_FAULT,
    LoopStop.CLAMP: StopReason.DEVICE_FAULT,
    LoopStop.NOT_CAUGHT: StopReason.NOT_CAUGHT,
    LoopStop.ENERGY: StopReason.ENERGY_LIMIT,
}
"""The device loop's own stops as the host loop's reasons (DISARM and LET_DOWN are the
host's own ends)."""

STOP_WORDS = {
    LoopStop.ANGLE: "the device loop stopped: |alpha| beyond the angle limit (the pendulum fell)",
    LoopStop.TRAVEL: "the device loop stopped: the cart left the travel less the margin",
    LoopStop.ESTIMATOR: "the device loop stopped: the angle jumped beyond the estimator's innovation limit (encoder?)",
    LoopStop.FAULT: "the device loop stopped: a fault latched on the device",
    LoopStop.LINK_LOST: "the device loop stopped: the host link was lost beyond the grace (it let the bar down if it could)",
    LoopStop.OVERRUN: "the device loop stopped: 16 ticks missed in a row",
    LoopStop.CLAMP: "the device loop stopped: the clamp was engaged",
    LoopStop.NOT_CAUGHT: "the device loop stopped: the swing-up did not reach the catch within its timeout",
    LoopStop.ENERGY: "the device loop stopped: the bar's energy went above the cap",
}

_PHASES = {
    LoopPhase.IDLE: Phase.WAITING,
    LoopPhase.BALANCING: Phase.BALANCING,
    LoopPhase.SWINGING: Phase.SWINGING,
    LoopPhase.LETTING_DOWN: Phase.LETTING_DOWN,
}


def check_device_run(rig, design, config, *, faults=()) -> int:
    """The telemetry (report) rate for a device-side run, or the `UsageError` that refuses
    it: a device without the loop, a rate it does not offer, what the device loop lacks."""
    info = rig.info
    if not info.has_controller:
        raise UsageError(f"{info.port} has no balance loop on the device")
    rate = int(round(design.rate_hz))
    if rate not in info.loop_rates_hz:
        raise UsageError(
            f"{info.port} runs its balance loop at {', '.join(map(str, info.loop_rates_hz))} Hz, not {design.rate_hz:g}: "
            "give --rate one of those"
        )
    if config.estimator == "kalman":
        raise UsageError("--on-device runs the filtered-difference estimator only: leave out --estimator kalman (or estimator: kalman)")
    if faults:
        raise UsageError("--fault injects faults from the host loop: leave it out with --on-device")
    offered = [r for r in info.telemetry_rates_hz if r <= min(rate, MAX_REPORT_TELEMETRY_HZ) and rate % r == 0]
    if not offered:
        raise UsageError(f"{info.port} offers no telemetry rate that divides the loop rate {rate} Hz (offers {list(info.telemetry_rates_hz)})")
    return max(offered)


def tracking_gain(config, period_s: float) -> float:
    """beta of the device's filtered difference: the host estimator's first-order filter
    (corner velocity_filter_hz) at one period, gain = T / (tau + T)."""
    tau = 1.0 / (2.0 * math.pi * config.velocity_filter_hz)
    return period_s / (tau + period_s)


def controller_loads(design, config, info, *, x_ref_m: float, travel_margin_m: float, velocity_clip_m_s: float,
                     measured_velocity: bool = True, swing_plant=None) -> list:
    """The device's loads (PROTOCOL.md 5.10) for ``design`` and ``config`` on the device
    ``info`` (see the module docstring); with ``swing_plant`` the swing-up and let-down too."""
    period = design.period_s
    beta = tracking_gain(config, period)
    gain = tuple(float(k) for k in design.K_discrete.ravel())
    rows = [(1.0, period, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, period), (0.0, 0.0, 0.0, 1.0)]
    velocity_row = (0.0, 1.0, 0.0) if measured_velocity else (beta / period, 0.0, 0.0)
    corrections = [(1.0, 0.0, 0.0), velocity_row, (0.0, 0.0, 1.0), (0.0, 0.0, beta / period)]
    loads = [LoadGain(int(round(design.rate_hz)), gain)]
    loads += [LoadEstimator(i, rows[i], 0.0, corrections[i]) for i in range(4)]
    loads.append(LoadLimits(
        setpoint_m=x_ref_m,
        angle_limit_rad=config.supervisor.angle_limit_rad,
        travel_margin_m=travel_margin_m,
        velocity_clip_m_s=velocity_clip_m_s,
        innovation_limit_rad=INNOVATION_LIMIT_RAD,
        link_grace_s=round(min(LINK_GRACE_S, info.max_link_grace_s), 3),
        encoder_sign=int(config.encoder_sign),
        tracking_gain=beta,
    ))
    if swing_plant is not None:
        loads += swing_up_loads(swing_plant, config, x_ref_m=x_ref_m, velocity_limit_m_s=velocity_clip_m_s)
    return loads


def swing_up_loads(swing_plant, config, *, x_ref_m: float, velocity_limit_m_s: float) -> list:
    """LoadSwingUp and LoadLetDown: `rig.control.swingup.SwingUpController`'s law on the
    identified plant, in the device's units (energies in rad^2/s^2, not fractions)."""
    s = config.swing_up
    p = swing_plant.vector
    k = float(p[plant.K])
    upright = float(plant.upright_energy(p))
    limit = min(s.max_velocity_m_s, velocity_limit_m_s)
    swing = LoadSwingUp(
        stiffness_per_s2=k,
        inverse_drive_s=1.0 / float(p[plant.DRIVE]),
        acceleration_m_s2=s.acceleration_m_s2,
        energy_gain_per_rad2_s2=s.energy_gain / upright,
        energy_target_rad2_s2=s.energy_target_fraction * upright,
        position_gain_per_s2=s.position_gain_per_s2,
        velocity_gain_per_s=s.velocity_gain_per_s,
        velocity_limit_m_s=limit,
        kick_energy_rad2_s2=s.kick_energy_fraction * upright,
        rest_rate_rad_s=s.rest_rate_rad_s,
        energy_limit_rad2_s2=s.energy_limit_fraction * upright,
        catch_angle_rad=s.catch_angle_rad,
        catch_rate_rad_s=s.catch_rate_rad_s,
        catch_energy_band_rad2_s2=s.catch_energy_fraction * upright,
        timeout_s=min(s.timeout_s, 65.535),
        max_attempts=min(int(s.max_attempts), 255),
    )
    down = LoadLetDown(
        damping_m_s2_per_rad_s=s.let_down_damping_m_s2_per_rad_s,
        position_gain_per_s2=s.let_down_position_gain_per_s2,
        velocity_gain_per_s=s.let_down_velocity_gain_per_s,
        hanging_energy_rad2_s2=s.hanging_energy_fraction * upright,
        still_velocity_m_s=0.01,
        timeout_s=min(s.let_down_timeout_s, 65.535),
        settle_s=0.5,
    )
    return [swing, down]


class _Run:
    """What one device-side run accumulates from the reports (plain floats)."""

    def __init__(self, rate_hz: float, drive: DriveEstimator | None = None):
        self.rate = rate_hz
        self.drive = drive
        self.ticks = 0
        self.overruns = 0
        self.first_time_us = None
        self.last_time_us = None
        self.jitter = DurationHistogram()
        self.held_ticks = 0
        self.held_sum_sq = 0.0
        self.held_max_alpha = 0.0
        self.held_max_x = 0.0
        self.swing_max_x = 0.0
        self.caught_at_us = None
        self.held_from_us = None
        self.held_us = 0
        self.attempts = 0
        self.last = None
        self.stopped = None
        self.gains_drive_per_s = math.nan
        self.redesigns: list[dict] = []


def run_device_balance(rig, design, config, *, duration_s: float | None = None, log: TickLog | None = None, console=None,
                       swing_up=None, remote_stop=None, faults=(), x_ref_m: float | None = None) -> BalanceResult:
    """Balance with the loop on the device (see the module docstring); ``swing_up`` (the
    identified plant of `rig.control.swingup`) swings the bar up first, on the device."""
    telemetry_rate = check_device_run(rig, design, config, faults=faults)
    info = rig.info
    rate = float(design.rate_hz)
    duration = float(config.duration_s if duration_s is None else duration_s)
    margin = config.supervisor.travel_margin_m
    margin = rig.travel_margin_m if margin is None else margin
    if x_ref_m is None:
        x_ref_m = config.x_ref_m if config.x_ref_m is not None else 0.5 * (info.travel_min_m + info.travel_max_m)
    log = log or TickLog()
    clock = rig.clock
    online = config.online
    run = _Run(rate, DriveEstimator(window_s=online.window_s, min_windows=online.min_windows,
                                    converged_rel=online.converged_rel) if online.drive else None)
    p = (swing_up.vector if swing_up is not None else design.params.vector())
    upright = float(plant.upright_energy(p))
    run.gains_drive_per_s = float(design.params.drive_per_s)
    schedule = schedule_for(design, config)
    redesign_done = schedule is None
    notes: list[str] = []
    requested: list[Stop] = []

    def on_signal(signum: int) -> None:
        requested.append(Stop(StopReason.TERMINATED, "stopped by SIGTERM") if signum == signal.SIGTERM
                         else Stop(StopReason.INTERRUPTED, "stopped by Ctrl-C"))

    epoch_ns = time.time_ns()
    t0 = clock.now()

    def log_time(device_time_us: int) -> int:
        return epoch_ns + int((device_time_us - (run.first_time_us or device_time_us)) * 1000)

    stop: Stop | None = None
    armed = False
    disarming = False
    last_report_s = 0.0
    with StopSignals(on_signal, second_interrupt_raises=False):
        # everything loaded before the clamp lets go (on the simulated rig, before its
        # operator lets go of a lifted bar): the loop is armed a period after the release
        rig.clear_faults()
        rig.set_velocity(0.0)
        rig.start_telemetry(telemetry_rate)
        rig.keepalive(True)
        sample = rig.wait_for_sample(max(0.5, 20.0 / telemetry_rate))
        rig.load_controller(controller_loads(
            design, config, info, x_ref_m=x_ref_m, travel_margin_m=margin, velocity_clip_m_s=rig.safe_max_velocity_m_s,
            measured_velocity=sample.cart_velocity_m_s is not None, swing_plant=swing_up,
        ))
        rig.clamp(False)
        rig.collect(True)
        period = 1.0 / telemetry_rate
        next_t = clock.now() + period
        wait_until = clock.now() + (config.catch_timeout_s if swing_up is None else 0.0)
        held_until_us = None
        samples_by_time: dict[int, object] = {}
        while stop is None:
            clock.sleep_until(next_t)
            next_t += period
            now = clock.now()
            if next_t < now:
                next_t = now + period
            lost = rig.link_lost
            if lost:
                stop = Stop(StopReason.LINK_LOST, f"the link was lost: {lost} (the device balances on for its grace, then stops)")
                break
            if requested and not disarming:
                stop = requested[0]
                break
            if remote_stop is not None and remote_stop.requested is not None:
                stop = Stop(StopReason.REMOTE_ESTOP, remote_stop.requested)
                break
            for s in rig.drain():
                samples_by_time[s.device_time_us] = s
            if not armed:
                latest = samples_by_time[max(samples_by_time)] if samples_by_time else None
                if swing_up is None and latest is not None:
                    alpha = upright_angle(latest.angle_rad, config.encoder_sign)
                    if abs(alpha) > config.catch_angle_rad:
                        if now > wait_until:
                            stop = Stop(StopReason.NOT_CAUGHT, f"never within {config.catch_angle_rad:g} rad of upright in {config.catch_timeout_s:g} s")
                        samples_by_time.clear()
                        continue
                try:
                    rig.arm_loop(swing_up=swing_up is not None)
                except RigError as exc:
                    if "OUT_OF_RANGE" in str(exc) or "INCOMPLETE" in str(exc):
                        if now > wait_until:
                            stop = Stop(StopReason.NOT_CAUGHT, f"the device would not arm: {exc}")
                        continue
                    raise
                armed = True
                last_report_s = clock.now()
                samples_by_time.clear()
                continue
            reports = rig.drain_loop_reports()
            if reports:
                last_report_s = now
            elif now - last_report_s > STALE_REPORTS_S:
                stop = Stop(StopReason.STALE_TELEMETRY, f"no report from the device loop for {now - last_report_s:.1f} s")
                break
            for report, _received in reports:
                stop = _take_report(run, report, samples_by_time.pop(report.device_time_us, None), log, log_time, upright,
                                    config, swing_up is not None) or stop
            if len(samples_by_time) > 4 * telemetry_rate:
                samples_by_time.clear()
            if run.stopped is not None:
                reason = run.stopped
                if reason in (LoopStop.DISARM, LoopStop.LET_DOWN) and disarming:
                    stop = Stop(StopReason.DURATION, f"held {duration:g} s on the device")
                elif reason in STOP_REASONS:
                    stop = Stop(STOP_REASONS[reason], STOP_WORDS[reason])
                else:
                    stop = Stop(StopReason.DEVICE_FAULT, f"the device loop stopped ({reason.name})")
                break
            if not redesign_done and run.drive is not None and run.drive.converged and run.last is not None \
                    and run.last.phase == LoopPhase.BALANCING and not disarming:
                redesign_done = True
                value = run.drive.value
                if schedule.covers(value):
                    point = schedule.nearest(value)
                    if abs(point.drive_per_s / run.gains_drive_per_s - 1.0) > config.online.redesign_threshold:
                        try:
                            rig.load_controller([LoadGain(int(round(design.rate_hz)), point.gains)])
                        except RigError as exc:
                            notes.append(f"the re-designed gains were not loaded: {exc}")
                        else:
                            record = {"at": "balancing", "t_s": (run.last.device_time_us - run.first_time_us) * 1e-6,
                                      "drive_per_s": value, "stderr": run.drive.stderr,
                                      "previous_drive_per_s": run.gains_drive_per_s, "drive_per_s_loaded": point.drive_per_s}
                            run.redesigns.append(record)
                            run.gains_drive_per_s = point.drive_per_s
                            log.event(log_time(run.last.device_time_us), "redesign", **record)
                else:
                    notes.append(f"the drive estimate {value:.4g} 1/s is outside the gain schedule: the gains were kept")
            if run.held_from_us is not None and held_until_us is None:
                held_until_us = run.held_from_us + int(duration * 1e6)
            if not disarming and held_until_us is not None and run.last is not None and run.last.device_time_us >= held_until_us:
                try:
                    rig.disarm_loop(let_down=swing_up is not None)
                except RigConnectionError as exc:
                    stop = Stop(StopReason.LINK_LOST, f"Disarm was not answered: {exc}")
                    break
                disarming = True
                if swing_up is None:
                    continue
            if console is not None and run.last is not None and run.ticks % max(1, telemetry_rate // 5) == 0:
                r = run.last
                console.progress(f"alpha {r.alpha_rad:+.3f} rad  x {r.x_m:+.3f} m  device ticks {r.tick}  overruns {r.overruns}  "
                                 f"{_PHASES[LoopPhase(r.phase)]}")
        if stop.reason not in (StopReason.LINK_LOST,) and run.stopped is None and armed:
            try:
                rig.disarm_loop(let_down=False)
            except RigError as exc:
                notes.append(f"the device loop could not be disarmed: {exc}")
            for report, _received in rig.drain_loop_reports():
                _take_report(run, report, None, log, log_time, upright, config, swing_up is not None)
        rig.keepalive(False)
        rig.collect(False)
        supervisor = Supervisor(config.supervisor, rate_hz=rate, travel_min_m=info.travel_min_m, travel_max_m=info.travel_max_m,
                                travel_margin_m=margin)
        notes += supervisor.stop(rig, stop.reason)
        log.event(log_time(run.last.device_time_us) if run.last is not None else epoch_ns, "stop", reason=stop.reason,
                  message=stop.message)
    if console is not None:
        console.done()
    return _result(run, stop, design, log, notes, swing_up is not None, t0)


def _take_report(run: _Run, report, sample, log, log_time, upright: float, config, swing: bool):
    """Account one LoopReport (and the telemetry sample of its tick, if it came) and log it."""
    phase = LoopPhase(report.phase)
    if run.first_time_us is None:
        run.first_time_us = report.device_time_us
    elif run.last is not None and report.device_time_us > run.last.device_time_us and report.tick > run.last.tick:
        spacing = (report.device_time_us - run.last.device_time_us) * 1e-6
        ticks = report.tick - run.last.tick
        run.jitter.add(abs(spacing - ticks / run.rate) / ticks if ticks else 0.0)
    run.ticks = max(run.ticks, report.tick)
    run.overruns = max(run.overruns, report.overruns)
    run.attempts = max(run.attempts, report.attempt)
    if phase == LoopPhase.BALANCING:
        if run.held_from_us is None:
            run.held_from_us = report.device_time_us
            run.caught_at_us = report.device_time_us
        alpha = report.alpha_rad if sample is None else upright_angle(sample.angle_rad, config.encoder_sign)
        run.held_ticks += 1
        run.held_sum_sq += alpha * alpha
        run.held_max_alpha = max(run.held_max_alpha, abs(alpha))
        x = report.x_m if sample is None else sample.cart_position_m
        run.held_max_x = max(run.held_max_x, abs(x))
        run.held_us = report.device_time_us - run.held_from_us
    elif phase == LoopPhase.SWINGING:
        run.swing_max_x = max(run.swing_max_x, abs(report.x_m))
    if phase == LoopPhase.IDLE and report.stop_reason != LoopStop.NONE and run.first_time_us is not None:
        run.stopped = LoopStop(report.stop_reason)
    run.last = report
    nan = math.nan
    drive = run.drive
    if drive is not None and sample is not None:
        v = sample.cart_velocity_m_s
        drive.update(sample.device_time_us, sample.cart_position_m, None if v is None or v != v else v,
                     sample.commanded_velocity_m_s, not sample.faults and not (sample.status & NOT_FOLLOWING))
    drive_value = drive.value if drive is not None else nan
    drive_stderr = drive.stderr if drive is not None else nan
    t = (report.device_time_us - run.first_time_us) * 1e-6
    theta = nan if sample is None else sample.angle_rad
    energy = 0.5 * report.alpha_dot_rad_s ** 2 + 0.5 * upright * (1.0 + math.cos(report.alpha_rad)) if swing else nan
    log.tick(log_time(report.device_time_us), (
        report.tick, t, t, nan, nan, report.device_time_us * 1e-6, theta,
        nan if sample is None else upright_angle(sample.angle_rad, config.encoder_sign),
        nan if sample is None else sample.cart_position_m,
        nan if sample is None or sample.cart_velocity_m_s is None else sample.cart_velocity_m_s,
        report.x_m, report.x_dot_m_s, report.alpha_rad, report.alpha_dot_rad_s, report.applied_velocity_m_s,
        report.applied_velocity_m_s, 1.0 if phase == LoopPhase.BALANCING else 0.0, report.overruns,
        PHASE_CODE[Phase.STOPPED if run.stopped is not None else _PHASES[phase]], energy, drive_value, drive_stderr, nan, nan,
        nan, nan, run.gains_drive_per_s,
    ))
    if report.flags & LoopFlag.GRACE and not getattr(run, "grace_logged", False):
        run.grace_logged = True
        log.event(log_time(report.device_time_us), "device_link_grace", tick=report.tick)
    return None


def _result(run: _Run, stop: Stop, design, log, notes, swing: bool, t0: float) -> BalanceResult:
    outcome = Outcome.BALANCED if stop.reason == StopReason.DURATION else (
        Outcome.FELL if stop.reason == StopReason.ANGLE_LIMIT else Outcome.ABORTED)
    span_s = ((run.last.device_time_us - run.first_time_us) * 1e-6) if run.last is not None and run.first_time_us is not None else 0.0
    caught = run.caught_at_us is not None
    notes = list(notes)
    dropped = getattr(log, "dropped_ticks", 0)
    if dropped:
        notes.append(f"the log dropped {dropped} reports: its writer fell behind")
    return BalanceResult(
        outcome=outcome,
        reason=stop.reason,
        message=stop.message,
        rate_hz=float(design.rate_hz),
        achieved_hz=float(run.ticks / span_s) if span_s > 0 else 0.0,
        ticks=int(run.ticks),
        deadline_misses=int(run.overruns),
        period_jitter_us=run.jitter.summary_us(),
        wake_lateness_us=DurationHistogram().summary_us(),
        max_abs_alpha=float(run.held_max_alpha),
        max_abs_x=float(run.held_max_x),
        rms_alpha=float(math.sqrt(run.held_sum_sq / run.held_ticks)) if run.held_ticks else 0.0,
        log=log.path,
        engaged_s=float(run.held_us * 1e-6),
        caught=caught,
        notes=notes,
        swing_up=None if not swing else {
            "caught": caught,
            "time_s": float((run.caught_at_us - run.first_time_us) * 1e-6) if caught else None,
            "max_abs_x_m": float(run.swing_max_x),
            "attempts": max(1, run.attempts),
        },
        estimates=None if run.drive is None else {
            "drive_per_s": run.drive.summary(), "gains_drive_per_s": run.gains_drive_per_s, "redesigns": list(run.redesigns),
            "design_drive_per_s": float(design.params.drive_per_s),
        },
    )
