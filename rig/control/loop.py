"""The fixed-rate balance loop: `run_balance(rig, design, config, ...) -> BalanceResult`.

Timing. Deadlines are absolute on the rig's clock (monotonic; virtual with --sim):
``next += period`` every tick, never ``sleep(period)``. On a real clock the loop sleeps
until `realtime.spin_s` before the deadline and spins the rest. A tick that ends after
the next deadline is an overrun: the missed deadlines are counted (``deadline_misses``)
and skipped, never made up in a burst (ros2_control's rule). SCHED_FIFO, mlockall, timer
slack and a frozen, disabled garbage collector are asked for by `RealtimeSession`; what
the OS refuses is reported in ``notes``.

Each tick: take the newest telemetry sample (never blocking), update the estimator
(`make_estimator`: the filtered difference, or the Kalman observer, which predicts
every tick with the command in flight), let the `Supervisor` judge the measured angle,
then either wait for the catch (|alpha| within `catch_angle_rad`; the command is 0,
which also feeds the device watchdog) or compute u = -K_d [x - x_ref, x', alpha, alpha', u_prev], send it (the driver
clips it to the safe maximum; what was sent is the next u_prev) and log the tick. The
tick itself allocates nothing beyond Python floats and the log write, and no memory grows
with the duration (a long run under mlockall would lock it all): the statistics are
running sums and maxima, and the timing percentiles come from two fixed-size histograms
(`DurationHistogram`: 1 us bins up to 20 ms, 160 kB each; nearest-rank percentiles, read
as the bin's upper edge and never above the exact maximum, which is kept apart). Gains
are plain floats. A terminal status line is redrawn every `status_interval_s`, after the
command is out.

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
from rig.control.config import BalanceConfig
from rig.control.design import Design
from rig.control.estimator import DifferenceEstimator, KalmanEstimator
from rig.control.faults import FaultSchedule, check_within
from rig.control.realtime import RealtimeSession
from rig.control.supervisor import Outcome, Stop, StopReason, Supervisor
from rig.control.swingup import PHASE_CODE, Phase, SwingUpController, SwingUpPlant, in_catch_region
from rig.control.ticklog import TickLog
from rig.errors import DeviceFault, LogWriteError, RigConnectionError, RigError, UsageError
from rig.interface import RealClock
from rig.plant import energy as plant_energy
from rig.plant import upright_energy

LET_DOWN_SETTLE_S = 0.5
"""The let-down ends when the energy stayed below swing_up.hanging_energy_fraction of the
upright's, with the cart still (|x'| < 1 cm/s), for this long."""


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

    def to_json(self) -> dict:
        extra = {} if self.swing_up is None else {"swing_up": self.swing_up}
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
    info = rig.info
    margin = config.supervisor.travel_margin_m
    if margin is None:
        margin = rig.travel_margin_m
    x_ref = config.x_ref_m if config.x_ref_m is not None else 0.5 * (info.travel_min_m + info.travel_max_m)
    supervisor = Supervisor(
        config.supervisor, rate_hz=rate, travel_min_m=info.travel_min_m, travel_max_m=info.travel_max_m, travel_margin_m=margin
    )
    schedule = FaultSchedule(
        faults, push_rad_s=config.push_rad_s, link_down_s=config.link_down_s, encoder_stuck_s=config.encoder_stuck_s,
        estop_button_s=config.estop_button_s, encoder_error_s=config.encoder_error_s,
    )
    estimator = make_estimator(design, config, info.counts_per_turn)

    su = config.swing_up
    energy_p = (swing_up.vector if swing else design.params.vector())
    upright = float(upright_energy(energy_p))
    controller = None
    if swing:
        controller = SwingUpController(
            swing_up, su, x_ref_m=x_ref, velocity_limit_m_s=min(su.max_velocity_m_s, rig.safe_max_velocity_m_s)
        )
    energy_cap = su.energy_limit_fraction * upright
    hanging = su.hanging_energy_fraction * upright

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
    swing_max_x = 0.0
    k0, k1, k2, k3, k4 = (float(v) for v in np.asarray(design.K_discrete).ravel())
    catch = config.catch_angle_rad
    catch_timeout = config.catch_timeout_s
    status_every = max(1, int(round(config.status_interval_s * rate)))
    nan = math.nan
    pi = math.pi
    isfinite = math.isfinite
    energy_of = plant_energy

    stop: Stop | None = None
    ending: Stop | None = None  # with --swing-up: the stop that waits for the let-down
    engaged = False
    phase = Phase.SWINGING if swing else Phase.WAITING
    phase_code = PHASE_CODE[phase]
    phase_t = 0.0
    attempts = 1 if swing else 0
    catch_t = math.inf
    first_catch_t = math.inf
    held_before_s = 0.0
    settled_since = math.inf
    u_prev = 0.0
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
            epoch_ns = time.time_ns()
            t0 = clock.now()
            phase_t = t0
            next_t = t0 + period
            now = clock.now
            sleep_until = clock.sleep_until
            latest = rig.latest
            send = rig.set_velocity

            def change_phase(new_phase: str, wake: float, **fields) -> None:
                nonlocal phase, phase_code, phase_t, settled_since
                settled_since = wake
                log.event(epoch_ns + int((wake - t0) * 1e9), "phase", phase=new_phase, previous=phase, t_s=wake - t0, **fields)
                phase, phase_code, phase_t = new_phase, PHASE_CODE[new_phase], wake

            while i < max_ticks:
                sleep_until(next_t)
                wake = now()
                sample, age = latest()
                if sample is not None:
                    estimator.update(sample.device_time_us, sample.angle_rad, sample.cart_position_m, sample.cart_velocity_m_s)
                alpha = estimator.alpha_measured
                energy = energy_of(alpha + pi, estimator.alpha_dot, energy_p)
                if remote_stop is not None and remote_stop.requested is not None:
                    supervisor.requested = Stop(StopReason.REMOTE_ESTOP, remote_stop.requested)  # over any signal's request
                stop = supervisor.check(sample, rig.link_lost, alpha, engaged)
                if swing and stop is None and (phase == Phase.SWINGING or phase == Phase.LETTING_DOWN):
                    stop = supervisor.check_energy(energy, energy_cap, upright)
                if stop is not None and swing:
                    try:
                        if stop.reason == StopReason.ANGLE_LIMIT and attempts < su.max_attempts:
                            # a failed catch or a fall: swing up again
                            held_before_s += wake - catch_t
                            engaged = False
                            attempts += 1
                            estimator.release()
                            change_phase(Phase.SWINGING, wake, attempt=attempts, because=stop.message)
                            stop = None
                        elif (stop.reason == StopReason.INTERRUPTED or stop.reason == StopReason.TERMINATED) and phase != Phase.LETTING_DOWN:
                            ending = supervisor.take_request() or stop
                            if engaged:
                                held_before_s += wake - catch_t
                            engaged = False
                            estimator.release()
                            change_phase(Phase.LETTING_DOWN, wake, because=stop.message)
                            if console is not None:  # the let-down takes a second or two: say so, and how to cut it short
                                again = "SIGTERM" if stop.reason == StopReason.TERMINATED else "Ctrl-C"
                                console.say(f"{stop.message}: letting down; {again} again to stop now")
                            stop = None
                    except LogWriteError as exc:
                        stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                if stop is not None:
                    break
                u = 0.0
                if not engaged:
                    if not swing:
                        if estimator.updates and abs(alpha) < catch:
                            engaged = True
                    elif phase == Phase.SWINGING:
                        if estimator.updates and in_catch_region(alpha, estimator.alpha_dot, energy / upright, su):
                            engaged = True
                        elif wake - phase_t > su.timeout_s:
                            stop = Stop(
                                StopReason.NOT_CAUGHT,
                                f"the swing-up did not reach the catch region in {su.timeout_s:g} s (attempt {attempts} of {su.max_attempts})",
                            )
                            break
                    if engaged:
                        catch_t = wake
                        if first_catch_t == math.inf:
                            first_catch_t = wake
                        estimator.start()
                        try:
                            log.event(epoch_ns + int((wake - t0) * 1e9), "catch", alpha_rad=alpha, t_s=wake - t0)
                            if swing:
                                change_phase(Phase.CATCHING, wake, attempt=attempts)
                        except LogWriteError as exc:
                            stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                            break
                    elif not swing and wake - t0 > catch_timeout:
                        stop = Stop(StopReason.NOT_CAUGHT, f"the pendulum did not come within {catch:.3f} rad of upright in {catch_timeout:g} s")
                        break
                since = wake - first_catch_t
                if since >= schedule.next_s or wake - t0 >= schedule.next_start_s:
                    try:
                        sent_faults = schedule.inject_due(rig.simulator, since, wake - t0)
                    except RigConnectionError as exc:
                        stop = Stop(StopReason.LINK_LOST, f"fault injection failed: {exc}")
                        break
                    except RigError as exc:
                        stop = Stop(StopReason.FAULT_FAILED, f"fault injection failed: {exc}")
                        break
                    try:
                        for fault in sent_faults:
                            at = wake - t0 if fault.from_start else since
                            log.event(epoch_ns + int((wake - t0) * 1e9), "fault", fault=fault.name, t_s=at, phase=phase,
                                      counted_from="start" if fault.from_start else "catch", run_t_s=wake - t0)
                    except LogWriteError as exc:
                        stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                        break
                if engaged:
                    if since >= duration:
                        if not swing:
                            stop = Stop(StopReason.DURATION, f"held for {duration:g} s")
                            break
                        ending = Stop(StopReason.DURATION, f"held for {duration:g} s, then let down")
                        held_before_s += wake - catch_t
                        engaged = False
                        estimator.release()
                        try:
                            change_phase(Phase.LETTING_DOWN, wake)
                        except LogWriteError as exc:
                            stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                            break
                    else:
                        if phase == Phase.CATCHING and wake - phase_t >= su.catching_s:
                            try:
                                change_phase(Phase.BALANCING, wake)
                            except LogWriteError as exc:
                                stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                                break
                        elif phase == Phase.WAITING:
                            phase, phase_code = Phase.BALANCING, PHASE_CODE[Phase.BALANCING]
                        u = -(k0 * (estimator.x - x_ref) + k1 * estimator.x_dot + k2 * estimator.alpha + k3 * estimator.alpha_dot + k4 * u_prev)
                if not engaged and swing:
                    if phase == Phase.LETTING_DOWN:
                        if energy >= hanging or abs(estimator.x_dot) >= 0.01:
                            settled_since = wake
                        if wake - settled_since >= LET_DOWN_SETTLE_S or wake - phase_t > su.let_down_timeout_s:
                            stop = ending
                            if wake - settled_since < LET_DOWN_SETTLE_S:
                                stop = Stop(ending.reason, f"{ending.message}; the let-down did not settle in {su.let_down_timeout_s:g} s")
                            break
                        u = controller.let_down(alpha + pi, estimator.alpha_dot, estimator.x, estimator.x_dot)
                    else:
                        u = controller.command(alpha + pi, estimator.alpha_dot, estimator.x, estimator.x_dot, controller.target)
                        if sample is not None:
                            x_abs = abs(sample.cart_position_m)
                            if x_abs > swing_max_x:
                                swing_max_x = x_abs
                if not isfinite(u):
                    stop = Stop(
                        StopReason.BAD_COMMAND,
                        f"the controller computed a non-finite command ({u!r}) from x {estimator.x!r} m, x' {estimator.x_dot!r} m/s, "
                        f"alpha {alpha!r} rad, alpha' {estimator.alpha_dot!r} rad/s: is the design or the telemetry broken?",
                    )
                    break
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
                u_prev = sent
                estimator.command(sent)
                done = now()
                if i:
                    jitter.add(abs(wake - last_wake - period))
                else:
                    first_wake = wake
                last_wake = wake
                lateness.add(wake - next_t if wake > next_t else 0.0)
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
                            epoch_ns + int((wake - t0) * 1e9),
                            (
                                i, next_t - t0, wake - t0, done - wake, age, sample.device_time_us * 1e-6, sample.angle_rad, alpha,
                                sample.cart_position_m, nan if sample.cart_velocity_m_s is None else sample.cart_velocity_m_s,
                                estimator.x, estimator.x_dot, estimator.alpha, estimator.alpha_dot, u, sent, 1.0 if engaged else 0.0,
                                misses, phase_code, energy,
                            ),
                        )
                    except LogWriteError as exc:
                        stop = Stop(StopReason.LOG_FAILED, f"{exc}; the rig was stopped")
                        break
                i += 1
                if console is not None and i % status_every == 0:
                    elapsed = wake - t0
                    doing = phase.replace("_", " ") if swing else ("holding" if engaged else "waiting for catch")
                    console.progress(
                        f"alpha {alpha:+.3f} rad  x {estimator.x:+.3f} m  rate {i / elapsed if elapsed > 0 else 0.0:7.1f} Hz  "
                        f"misses {misses}  {doing}{f'  energy {energy / upright:4.0%}' if swing else ''}"
                    )
                next_t += period
                after = now()
                if after > next_t:
                    missed = int((after - next_t) / period) + 1
                    next_t += missed * period
                    misses += missed
            else:
                if ending is not None:
                    stop = Stop(ending.reason, f"{ending.message}; ran out of ticks while letting down")
                else:
                    stop = Stop(StopReason.DURATION if engaged else StopReason.NOT_CAUGHT, "ran out of ticks")
            notes = list(session.notes)
        stop = supervisor.confirm_link(rig, stop)
        notes += supervisor.stop(rig, stop.reason)
        end_t = clock.now()
        if stop.reason != StopReason.LOG_FAILED:
            try:
                log.event(epoch_ns + int((end_t - t0) * 1e9), "stop", reason=stop.reason, message=stop.message)
            except LogWriteError as exc:
                notes.append(f"the stop was not logged: {exc}")
        dropped = getattr(log, "dropped_ticks", 0)
        if dropped:
            notes.append(f"the log dropped {dropped} of {i} ticks: its writer fell behind (ticks_dropped events in the log say where)")
    if console is not None:
        console.done()

    outcome = Outcome.BALANCED if stop.reason == StopReason.DURATION else (Outcome.FELL if stop.reason == StopReason.ANGLE_LIMIT else Outcome.ABORTED)
    caught_once = first_catch_t < math.inf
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
        engaged_s=float(held_before_s + (end_t - catch_t if engaged else 0.0)),
        caught=caught_once,
        notes=notes,
        faults_injected=list(schedule.injected),
        faults_not_injected=schedule.not_injected(),
        swing_up=None if not swing else {
            "caught": caught_once,
            "time_s": float(first_catch_t - t0) if caught_once else None,
            "max_abs_x_m": float(swing_max_x),
            "attempts": attempts,
        },
    )
    return result
