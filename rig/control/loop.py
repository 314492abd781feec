"""The fixed-rate balance loop: `run_balance(rig, design, config, ...) -> BalanceResult`.

Timing. Deadlines are absolute on the rig's clock (monotonic; virtual with --sim):
``next += period`` every tick, never ``sleep(period)``. On a real clock the loop sleeps
until `realtime.spin_s` before the deadline and spins the rest. A tick that ends after
the next deadline is an overrun: the missed deadlines are counted (``deadline_misses``)
and skipped, never made up in a burst (ros2_control's rule). SCHED_FIFO, mlockall, timer
slack and a frozen, disabled garbage collector are asked for by `RealtimeSession`; what
the OS refuses is reported in ``notes``.

Each tick: take the newest telemetry sample (never blocking), hand it to the
`rig.control.machine.BalanceMachine`, which updates the estimator (`make_estimator`:
the filtered difference, or the Kalman observer, which predicts every tick with the
command in flight), lets the `Supervisor` judge it and runs the phase's law (waiting
for the catch: command 0, which also feeds the device watchdog; the LQR
u = -K_d [x - x_ref, x', alpha, alpha', u_prev]; the swing-up and the let-down); then
send its command (the driver clips it to the safe maximum; what was sent is the next
u_prev), count the statistics and log the tick. The tick itself allocates nothing
beyond Python floats and the log write, and no memory grows with the duration (a long
run under mlockall would lock it all): the statistics are running sums and maxima, and
the timing percentiles come from two fixed-size histograms (`DurationHistogram`: 1 us
bins up to 20 ms, 160 kB each; nearest-rank percentiles, read as the bin's upper edge
and never above the exact maximum, which is kept apart). Gains are plain floats. A
terminal status line is redrawn every `status_interval_s`, after the command is out.

The run ends with a named reason: ``duration`` (outcome ``balanced``: the pendulum was
held for the whole duration after the catch), ``angle_limit`` (``fell``), or any other
supervisor reason, ``not_caught``, ``link_lost`` (the command could not be sent: a
`RigConnectionError`), ``bad_command`` (the controller computed a non-finite command, or
the rig refused one), ``fault_failed`` (a simulated fault could not be injected) or
``log_failed`` (the tick log could not be written, e.g. disk full: the rig is stopped
first, then the run reports) (``aborted``). Every ending zeroes the velocity and then
clamps if configured.

Failure modes: `UsageError` (from `check_run`, before anything is sent) when the
design's rate is not the loop's, when faults are asked of a rig that is not simulated or
timed at or after the duration, or the device offers no telemetry rate to match;
`RigConnectionError` when no telemetry arrives at the start; `DeviceFault` when a latched
fault cannot be cleared at the start. Link loss, a bad command and a failing log during
the run are not raised: they end the run as ``aborted`` with their reason.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field

import numpy as np

from rig.console import Console, StopSignals
from rig.control.catch import CatchGate, catch_predictors
from rig.control.config import BalanceConfig
from rig.control.design import Design
from rig.control.estimator import DifferenceEstimator, KalmanEstimator
from rig.control.faults import FaultSchedule, check_within
from rig.control.machine import BalanceMachine
from rig.control.online import DriveEstimator, FrictionEstimator
from rig.control.realtime import RealtimeSession
from rig.control.schedule import schedule_for
from rig.control.supervisor import Outcome, Stop, StopReason, Supervisor
from rig.control.swingup import SwingUpController, SwingUpPlant
from rig.control.ticklog import TickLog
from rig.errors import DeviceFault, LogWriteError, RigConnectionError, RigError, UsageError
from rig.interface import RealClock


class RemoteStop:
    """A stop asked for from another thread (the live view's e-stop service): `request`
    only records it; the loop reads ``requested`` every tick and then stops at once, zeroes
    the drive and e-stops the device (`StopReason.REMOTE_ESTOP`), in any phase."""

    def __init__(self) -> None:
        self.requested: str | None = None

    def request(self, who: str) -> str:
        if self.requested is None:
            self.requested = f"e-stop from {who}"
        return "e-stop requested: the drive stops at the next tick and the device is e-stopped"


@dataclass
class BalanceResult:
    """The outcome of a run. `to_json` gives exactly the documented `--json` object."""

    outcome: Outcome
    reason: StopReason
    message: str
    rate_hz: float
    achieved_hz: float
    ticks: int
    deadline_misses: int
    period_jitter_us: dict
    wake_lateness_us: dict
    max_abs_alpha: float
    max_abs_x: float
    rms_alpha: float
    log: str | None
    engaged_s: float
    caught: bool = False
    notes: list = field(default_factory=list)
    faults_injected: list = field(default_factory=list)
    """{"fault", "t_s", "counted_from": "catch" or "start"} of every fault sent, in order."""
    faults_not_injected: list = field(default_factory=list)
    """The --fault arguments whose time never came (the run ended first)."""
    swing_up: dict | None = None
    """With --swing-up: {caught, time_s (start to first catch, None if none), max_abs_x_m
    (largest |x| while swinging up), attempts}."""
    estimates: dict | None = None
    """The online estimates at the end (`rig.control.machine.BalanceMachine.estimates`):
    drive_per_s {value, stderr, windows, motion_s, lag_fraction, converged, status},
    friction {viscous_per_s, coulomb_rad_s2: {value, stderr}, windows, status} (swing-up
    only), gains_drive_per_s (the a the final gains were designed for),
    design_drive_per_s, redesigns (each hand-over)."""

    def to_json(self) -> dict:
        extra = {} if self.swing_up is None else {"swing_up": self.swing_up}
        if self.estimates is not None:
            extra["estimates"] = self.estimates
        if self.faults_injected or self.faults_not_injected:
            extra["faults"] = {"injected": self.faults_injected, "not_injected": self.faults_not_injected}
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "rate_hz": self.rate_hz,
            "achieved_hz": self.achieved_hz,
            "ticks": self.ticks,
            "deadline_misses": self.deadline_misses,
            "period_jitter_us": self.period_jitter_us,
            "max_abs_alpha": self.max_abs_alpha,
            "max_abs_x": self.max_abs_x,
            "rms_alpha": self.rms_alpha,
            "log": self.log,
            **extra,
        }


def choose_telemetry_rate(offered, rate_hz: float, asked: int | None) -> int:
    """The telemetry rate to ask for: ``asked``, or the smallest offered >= the loop rate."""
    offered = sorted(int(r) for r in offered)
    if asked is not None:
        if asked not in offered:
            raise UsageError(f"telemetry_rate_hz {asked} is not offered by the rig (offers {offered})")
        return asked
    for rate in offered:
        if rate >= rate_hz - 1e-9:
            return rate
    raise UsageError(
        f"the rig offers telemetry up to {offered[-1]} Hz, below the loop rate {rate_hz:g} Hz: "
        "lower --rate (a loop faster than its samples only repeats them)"
    )


class DurationHistogram:
    """Percentiles of non-negative durations (s) in fixed memory, whatever the run's length.

    ``bins`` counters of ``bin_s`` each (default 1 us up to 20 ms); longer values fall in
    the last bin. The maximum is kept exactly. A percentile is the nearest-rank one, read
    as the upper edge of its bin (so at most ``bin_s`` above the exact value below the
    histogram's range) and never above the maximum; one in the last bin is the maximum.
    `add` allocates nothing beyond Python numbers.
    """

    def __init__(self, bin_s: float = 1e-6, bins: int = 20_000):
        self.bin_s = float(bin_s)
        self.counts = np.zeros(int(bins), dtype=np.int64)
        self._scale = 1.0 / self.bin_s
        self._last = int(bins) - 1
        self.n = 0
        self.max = 0.0

    def add(self, value: float) -> None:
        if value > self.max:
            self.max = value
        b = int(value * self._scale) if value > 0.0 else 0
        if b > self._last:
            b = self._last
        self.counts[b] += 1
        self.n += 1

    def percentile(self, p: float) -> float:
        """The ``p``-th percentile (0 < p <= 100) in seconds; 0 when empty."""
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(p / 100.0 * self.n))
        b = int(np.searchsorted(np.cumsum(self.counts), rank))
        if b >= self._last:
            return self.max
        return min((b + 1) * self.bin_s, self.max)

    def summary_us(self) -> dict:
        """{p50, p99, max} in microseconds, as the --json object has them."""
        return {"p50": self.percentile(50) * 1e6, "p99": self.percentile(99) * 1e6, "max": self.max * 1e6}


def run_limit_s(config: BalanceConfig, duration_s: float, swing_up: bool) -> float:
    """The longest a run can last from its start, s (faults counted from the start must fall within)."""
    if swing_up:
        su = config.swing_up
        return su.max_attempts * su.timeout_s + duration_s + su.let_down_timeout_s
    return config.catch_timeout_s + duration_s


def check_run(rig, design: Design, config: BalanceConfig, *, duration_s: float | None = None, faults=(), swing_up: bool = False) -> int:
    """The telemetry rate for a run, or the `UsageError` `run_balance` would raise.

    Touches nothing on the rig (reads its info), so a caller can refuse a run before it
    creates a log. Faults must fall within the duration: one at or after it is never
    injected, so it is refused, named (one counted from the start: within the longest
    the run can last). What depends on the device is checked against its handshake: a
    telemetry rate at or above the loop rate, the supervisor's travel margin below half
    the travel, x_ref_m inside the travel less the margins.
    """
    rate = float(config.rate_hz)
    if abs(design.rate_hz - rate) > 1e-9 * rate:
        raise UsageError(f"the design is for {design.rate_hz:g} Hz but the loop runs at {rate:g} Hz: design at the loop rate")
    duration = float(config.duration_s if duration_s is None else duration_s)
    if not duration > 0:
        raise UsageError(f"--duration must be positive, got {duration!r}")
    faults = list(faults)
    check_within(faults, duration, run_limit_s(config, duration, swing_up))
    if faults and not rig.is_simulated:
        raise UsageError("--fault works only on the simulated rig (--sim, or a `rig sim --pty` port)")
    info = rig.info
    margin = config.supervisor.travel_margin_m
    half = (info.travel_max_m - info.travel_min_m) / 2
    if margin is not None and not margin < half:
        raise UsageError(
            f"balance config: supervisor.travel_margin_m: {margin:g} m is not below half the travel of {info.port} "
            f"({info.travel_min_m:g} to {info.travel_max_m:g} m): the cart could never move"
        )
    margin = rig.travel_margin_m if margin is None else margin
    if config.x_ref_m is not None and not info.travel_min_m + margin < config.x_ref_m < info.travel_max_m - margin:
        raise UsageError(
            f"balance config: x_ref_m: {config.x_ref_m:g} m is not inside the travel of {info.port} less its margins "
            f"({info.travel_min_m + margin:g} to {info.travel_max_m - margin:g} m)"
        )
    return choose_telemetry_rate(info.telemetry_rates_hz, rate, config.telemetry_rate_hz)


def make_estimator(design: Design, config: BalanceConfig, counts_per_turn: int):
    """The state estimate ``config.estimator`` names: a `KalmanEstimator` or a `DifferenceEstimator`."""
    if config.estimator == "kalman":
        from rig.control.design import observer_from_config

        observer = observer_from_config(design, config.kalman, counts_per_turn)
        return KalmanEstimator(observer, config.velocity_filter_hz, config.encoder_sign)
    return DifferenceEstimator(config.velocity_filter_hz, config.encoder_sign)


def build_machine(rig, design: Design, config: BalanceConfig, *, duration_s: float, faults=(), swing_up: SwingUpPlant | None = None,
                  events=None, say=None) -> BalanceMachine:
    """The `BalanceMachine` of a run on ``rig`` and its collaborators: the supervisor on the
    device's travel less the margin, the fault schedule, the state estimator, the swing-up
    law (with ``swing_up``), the online estimators, the gain schedule and the catch gate
    (as ``config`` asks), all made before the run (the schedule and the catch predictors
    take a few tenths of a second)."""
    rate = float(config.rate_hz)
    info = rig.info
    margin = config.supervisor.travel_margin_m
    if margin is None:
        margin = rig.travel_margin_m
    x_ref = config.x_ref_m if config.x_ref_m is not None else 0.5 * (info.travel_min_m + info.travel_max_m)
    supervisor = Supervisor(
        config.supervisor, rate_hz=rate, travel_min_m=info.travel_min_m, travel_max_m=info.travel_max_m, travel_margin_m=margin
    )
    schedule = FaultSchedule(
        list(faults), push_rad_s=config.push_rad_s, link_down_s=config.link_down_s, encoder_stuck_s=config.encoder_stuck_s,
        estop_button_s=config.estop_button_s, encoder_error_s=config.encoder_error_s,
    )
    swing = swing_up is not None
    su = config.swing_up
    controller = None
    if swing:
        controller = SwingUpController(
            swing_up, su, x_ref_m=x_ref, velocity_limit_m_s=min(su.max_velocity_m_s, rig.safe_max_velocity_m_s)
        )
    online = config.online
    drive = friction = None
    if online.drive:
        drive = DriveEstimator(window_s=online.window_s, min_windows=online.min_windows, converged_rel=online.converged_rel)
    if online.friction and swing:
        friction = FrictionEstimator(float(swing_up.params.stiffness_per_s2))
    gain_schedule = schedule_for(design, config)
    gate = predictor = None
    if swing and su.catch_predict:
        half_span = min(supervisor.high_m - x_ref, x_ref - supervisor.low_m)
        gate = CatchGate(half_span_m=half_span, angle_limit_rad=config.supervisor.angle_limit_rad,
                         track_fraction=su.catch_track_fraction, angle_fraction=su.catch_angle_fraction)
        predictor = catch_predictors(design, gain_schedule, rig.safe_max_velocity_m_s)
    return BalanceMachine(
        config, supervisor=supervisor, estimator=make_estimator(design, config, info.counts_per_turn),
        gains=np.asarray(design.K_discrete).ravel(), x_ref_m=x_ref, duration_s=duration_s,
        energy_params=swing_up.vector if swing else design.params.vector(), swing=controller,
        faults=schedule, simulator=rig.simulator, events=events,
        drive=drive, friction=friction, schedule=gain_schedule, gains_drive_per_s=design.params.drive_per_s,
        catch_gate=gate, catch_predictor=predictor, say=say,
    )


def run_balance(
    rig,
    design: Design,
    config: BalanceConfig,
    *,
    duration_s: float | None = None,
    faults=(),
    log: TickLog | None = None,
    console: Console | None = None,
    swing_up: SwingUpPlant | None = None,
    remote_stop: RemoteStop | None = None,
) -> BalanceResult:
    """Balance on ``rig`` with ``design`` (see the module docstring); with ``swing_up``
    (the identified plant of `rig.control.swingup`) swing the bar up first; a request on
    ``remote_stop`` stops the run at the next tick."""
    rate = float(config.rate_hz)
    duration = float(config.duration_s if duration_s is None else duration_s)
    faults = list(faults)
    swing = swing_up is not None
    telemetry_rate = check_run(rig, design, config, duration_s=duration, faults=faults, swing_up=swing)
    log = log or TickLog()
    epoch = [0, 0.0]  # the log's epoch (ns) and the loop time it stands for, set at the start

    def event(wake: float, kind: str, **fields) -> None:
        log.event(epoch[0] + int((wake - epoch[1]) * 1e9), kind, **fields)

    machine = build_machine(rig, design, config, duration_s=duration, faults=faults, swing_up=swing_up, events=event,
                            say=console.say if console is not None else None)
    supervisor, schedule = machine.supervisor, machine.faults
    drive, friction = machine.drive, machine.friction
    estimator = machine.estimator
    drive = drive or _NO_DRIVE
    friction = friction or _NO_FRICTION

    clock = rig.clock
    if isinstance(clock, RealClock):
        clock = RealClock(spin_s=config.realtime.spin_s)
    period = 1.0 / rate
    max_ticks = int(run_limit_s(config, duration, swing) * rate) + 16
    jitter = DurationHistogram()
    lateness = DurationHistogram()
    first_wake = last_wake = 0.0
    held_ticks = 0
    held_sum_sq = 0.0
    held_max_alpha = 0.0
    held_max_x = 0.0
    status_every = max(1, int(round(config.status_interval_s * rate)))
    nan = math.nan

    stop: Stop | None = None
    misses = 0
    i = 0

    def on_signal(signum: int) -> None:
        if signum == signal.SIGTERM:
            supervisor.request_stop(StopReason.TERMINATED, "stopped by SIGTERM")
        else:
            supervisor.request_stop(StopReason.INTERRUPTED, "stopped by Ctrl-C")

    with StopSignals(on_signal, second_interrupt_raises=False):
        # the signals stay requests until the rig is stopped and the stop is logged
        with RealtimeSession(config.realtime, enabled=not clock.is_virtual) as session:
            # after the session's set-up (mlockall can take a while): the watchdog runs from here
            rig.clear_faults()
            rig.clamp(False)
            rig.start_telemetry(telemetry_rate)
            rig.set_velocity(0.0)
            rig.wait_for_sample(max(0.5, 20.0 / telemetry_rate))
            epoch[0] = time.time_ns()
            t0 = clock.now()
            epoch[1] = t0
            machine.start(t0)
            next_t = t0 + period
            now = clock.now
            sleep_until = clock.sleep_until
            latest = rig.latest
            send = rig.set_velocity
            tick = machine.tick

            while i < max_ticks:
                sleep_until(next_t)
                wake = now()
                sample, age = latest()
                if remote_stop is not None and remote_stop.requested is not None:
                    supervisor.requested = Stop(StopReason.REMOTE_ESTOP, remote_stop.requested)  # over any signal's request
                try:
                    stop = tick(wake, sample, rig.link_lost)
                except LogWriteError as exc:
                    stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                if stop is not None:
                    break
                u = machine.command
                try:
                    sent = send(u)
                except RigConnectionError as exc:
                    stop = Stop(StopReason.LINK_LOST, f"the command could not be sent: {exc}")
                    break
                except DeviceFault as exc:
                    stop = Stop(StopReason.DEVICE_FAULT, f"the command was refused: {exc}")
                    break
                except RigError as exc:
                    stop = Stop(StopReason.BAD_COMMAND, f"the command was refused: {exc}")
                    break
                machine.sent(sent)
                done = now()
                if i:
                    jitter.add(abs(wake - last_wake - period))
                else:
                    first_wake = wake
                last_wake = wake
                lateness.add(wake - next_t if wake > next_t else 0.0)
                engaged = machine.engaged
                alpha = machine.alpha
                if engaged:
                    held_ticks += 1
                    held_sum_sq += alpha * alpha
                    if abs(alpha) > held_max_alpha:
                        held_max_alpha = abs(alpha)
                    if sample is not None and abs(sample.cart_position_m) > held_max_x:
                        held_max_x = abs(sample.cart_position_m)
                if sample is not None:
                    try:
                        log.tick(
                            epoch[0] + int((wake - t0) * 1e9),
                            (
                                i, next_t - t0, wake - t0, done - wake, age, sample.device_time_us * 1e-6, sample.angle_rad, alpha,
                                sample.cart_position_m, nan if sample.cart_velocity_m_s is None else sample.cart_velocity_m_s,
                                estimator.x, estimator.x_dot, estimator.alpha, estimator.alpha_dot, u, sent, 1.0 if engaged else 0.0,
                                misses, machine.phase_code, machine.energy, drive.value, drive.stderr, friction.viscous,
                                friction.viscous_stderr, friction.coulomb, friction.coulomb_stderr, machine.control_drive_per_s,
                            ),
                        )
                    except LogWriteError as exc:
                        stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                        break
                i += 1
                if console is not None and i % status_every == 0:
                    elapsed = wake - t0
                    console.progress(
                        f"{machine.doing}  alpha {alpha:+.3f} rad{f'  energy {machine.energy / machine.upright:.0%}' if swing else ''}  "
                        f"x {estimator.x:+.3f} m  rate {i / elapsed if elapsed > 0 else 0.0:.1f} Hz  misses {misses}"
                    )
                next_t += period
                after = now()
                if after > next_t:
                    missed = int((after - next_t) / period) + 1
                    next_t += missed * period
                    misses += missed
            else:
                stop = machine.out_of_ticks()
            notes = list(session.notes)
        machine.stopped()
        stop = supervisor.confirm_link(rig, stop)
        notes += supervisor.stop(rig, stop.reason)
        end_t = clock.now()
        if stop.reason != StopReason.LOG_FAILED:
            try:
                log.event(epoch[0] + int((end_t - t0) * 1e9), "stop", reason=stop.reason, message=stop.message)
            except LogWriteError as exc:
                notes.append(f"the stop was not logged: {exc}")
        dropped = getattr(log, "dropped_ticks", 0)
        if dropped:
            notes.append(f"the log dropped {dropped} of {i} ticks: its writer fell behind (ticks_dropped events in the log say where)")
    if console is not None:
        console.done()

    outcome = Outcome.BALANCED if stop.reason == StopReason.DURATION else (Outcome.FELL if stop.reason == StopReason.ANGLE_LIMIT else Outcome.ABORTED)
    caught_once = machine.caught
    result = BalanceResult(
        outcome=outcome,
        reason=stop.reason,
        message=stop.message,
        rate_hz=rate,
        achieved_hz=float((i - 1) / (last_wake - first_wake)) if i > 1 and last_wake > first_wake else 0.0,
        ticks=i,
        deadline_misses=misses,
        period_jitter_us=jitter.summary_us(),
        wake_lateness_us=lateness.summary_us(),
        max_abs_alpha=float(held_max_alpha),
        max_abs_x=float(held_max_x),
        rms_alpha=float(math.sqrt(held_sum_sq / held_ticks)) if held_ticks else 0.0,
        log=log.path,
        engaged_s=float(machine.held_s(end_t)),
        caught=caught_once,
        notes=notes,
        faults_injected=list(schedule.injected),
        faults_not_injected=schedule.not_injected(),
        swing_up=None if not swing else {
            "caught": caught_once,
            "time_s": float(machine.first_catch_t - t0) if caught_once else None,
            "max_abs_x_m": float(machine.swing_max_x),
            "attempts": machine.attempts,
        },
        estimates=_estimates(machine, design),
    )
    return result


class _NoEstimate:
    """What the tick log records for an estimator that is off: NaN everywhere."""

    value = stderr = viscous = viscous_stderr = coulomb = coulomb_stderr = math.nan


_NO_DRIVE = _NO_FRICTION = _NoEstimate()


def _estimates(machine: BalanceMachine, design: Design) -> dict:
    """The result's ``estimates``: the machine's, with the design's drive constant and where it came from."""
    out = machine.estimates()
    out["design_drive_per_s"] = float(design.params.drive_per_s)
    return out
