"""The balance loop's phases as a tick-driven state machine: `BalanceMachine.tick`.

One call per tick, with the newest telemetry sample, decides what the loop does: the
command to send (``command``, m/s) or a `Stop` with its reason. It never sleeps, sends or
reads the clock: `rig.control.loop.run_balance` owns the timing, the rig's I/O, the tick
log and the statistics, and asks the machine once a tick. The phases
(`rig.control.swingup.Phase`) and what moves between them:

    waiting ---catch---> balancing                         (plain balance: lifted by hand)
    swinging --catch---> catching --catching_s--> balancing --duration--> letting_down
       ^                    |                        |                       |
       +---- a fall, attempts left (angle_limit) ----+        settled / timed out
    any phase --a stop (supervisor, signal, e-stop, fault, bad command)--> stopped

Every tick runs the same five steps, in this order (the order is behaviour: a fault due
at the tick of a catch is counted from that catch):

1. observe: the estimator takes the sample, the bar's energy is computed, and the online
   estimators (`rig.control.online`: the drive constant always, the friction while the
   bar swings) take a new sample;
2. supervise: the `Supervisor`'s verdict (and its energy cap while swinging or letting
   down); with the swing-up a fall with attempts left swings up again, and Ctrl-C or
   SIGTERM lets the bar down first instead of stopping;
3. catch (waiting and swinging only): the LQR takes over when the bar is in the catch
   window (with the swing-up, and a `rig.control.catch.CatchGate`, only when the
   transient it predicts for a catch now would hold: else it waits for a better moment
   in this pass or the next one), or the wait times out (``not_caught``);
4. faults (simulated rig): the scheduled faults that are due;
5. law: the phase's control law gives the command (energy control, LQR, let-down), and
   the phase's own ends are checked (the duration, the catching time, a settled
   let-down).

Collaborators, each replaceable on its own: the supervisor (`rig.control.supervisor`),
the state estimator (`rig.control.estimator`), the swing-up law
(`rig.control.swingup.SwingUpController`), the fault schedule
(`rig.control.faults.FaultSchedule`), the online estimators, the gain schedule
(`rig.control.schedule.GainSchedule`), the catch gate and an event sink
(``events(wake, kind, **fields)``: the tick log's events, on the loop clock).

Hand-overs (``online.redesign``): the machine never designs; it loads what was designed
before the run. Before the catch, once the drive estimate has converged in a swing-up
attempt, the swing-up law's drive constant becomes the estimate (u = x' + x''/a); at the
catch the LQR gains become the schedule's for the estimate; in plain balance (caught
before the cart has moved) once while balancing, when the estimate first converges. Each
load is a `redesign` event; the gains are five plain floats (`set_gains`), loaded
between two ticks.

The device-side loop (issue 20) mirrors the balancing phase of this machine: observe,
supervise (angle limit, travel margin), law; the host keeps the other phases (swing-up,
catch, let-down) and the supervision around it, and hands over at the catch.

Failure modes: `tick` raises only what the event sink raises (`LogWriteError` from the
tick log; the loop turns it into ``log_failed``) and nothing else: a non-finite command
is a ``bad_command`` stop, a fault that cannot be injected a ``link_lost`` or
``fault_failed`` stop. It allocates nothing per tick beyond Python floats, except the
catch prediction's few small arrays on the ticks inside the catch window.
"""

from __future__ import annotations

import math

from rig.control.online import NOT_FOLLOWING
from rig.control.supervisor import Stop, StopReason
from rig.control.swingup import PHASE_CODE, Phase, in_catch_region
from rig.errors import RigConnectionError, RigError

LET_DOWN_SETTLE_S = 0.5
"""The let-down ends when the energy stayed below swing_up.hanging_energy_fraction of the
upright's, with the cart still (|x'| < 1 cm/s), for this long."""

STILL_CART_M_S = 0.01
"""The cart counts as still below this speed (the let-down's end), m/s."""


class BalanceMachine:
    """The phases of one balance run (see the module docstring).

    ``config``: the `BalanceConfig`. ``gains``: the five discrete LQR gains
    (u = -K [x - x_ref, x', alpha, alpha', u_prev]). ``swing``: the `SwingUpController`
    for a swing-up, None for plain balance. ``energy_params``: the plant vector the
    bar's energy is computed on. ``faults``: a `FaultSchedule` and ``simulator`` its
    target (the rig's simulator controls). ``events(wake_s, kind, **fields)``: where
    catches, phase changes and faults go. ``duration_s``: how long to hold after the first
    catch. ``say(text)``: a line for the operator (the console's), or None. ``drive``,
    ``friction``, ``schedule``, ``gains_drive_per_s``: the online estimators, the gain
    schedule and the drive constant ``gains`` were designed for (`rig.control.online`,
    `rig.control.schedule`); ``catch_gate``, ``catch_predictor``: the swing-up's catch
    decision (`rig.control.catch`).
    """

    def __init__(
        self,
        config,
        *,
        supervisor,
        estimator,
        gains,
        x_ref_m: float,
        duration_s: float,
        energy_params,
        swing=None,
        faults=None,
        simulator=None,
        events=None,
        drive=None,
        friction=None,
        schedule=None,
        gains_drive_per_s: float = math.nan,
        catch_gate=None,
        catch_predictor=None,
        say=None,
    ):
        from rig.plant import energy, upright_energy

        self.config = config
        self.supervisor = supervisor
        self.estimator = estimator
        self.swing = swing
        self.faults = faults
        self.simulator = simulator
        self._events = events if events is not None else (lambda wake, kind, **fields: None)
        self.set_gains(gains)
        self.gains_drive_per_s = float(gains_drive_per_s)
        self.drive = drive
        self.friction = friction
        self.schedule = schedule
        online = config.online
        self._redesign = online.redesign and drive is not None and schedule is not None
        self._threshold = online.redesign_threshold
        self._swing_loaded = False  # the swing-up's drive constant loaded in this attempt
        self._balance_loaded = False  # gains loaded at the catch or since
        self._out_of_range_said = False
        self.redesigns: list[dict] = []
        self.catch_gate = catch_gate
        self.catch_predictor = catch_predictor
        self._say = say
        self._put_off_said = False  # the catch put off in this pass through the window, said once
        self._last_us = -1
        self._last_v = None
        self.x_ref = float(x_ref_m)
        self.duration = float(duration_s)
        self._energy_of = energy
        self._p = energy_params
        self.upright = float(upright_energy(energy_params))
        su = config.swing_up
        self._su = su
        self.energy_cap = su.energy_limit_fraction * self.upright
        self.hanging = su.hanging_energy_fraction * self.upright
        self.phase = Phase.SWINGING if swing is not None else Phase.WAITING
        self.phase_code = PHASE_CODE[self.phase]
        self.attempts = 1 if swing is not None else 0
        self.command = 0.0
        self.u_prev = 0.0
        self.alpha = 0.0
        self.energy = 0.0
        self.swing_max_x = 0.0
        self.t0 = 0.0
        self.phase_t = 0.0
        self.catch_t = math.inf
        self.first_catch_t = math.inf
        self.held_before_s = 0.0
        self.settled_since = math.inf
        self.ending: Stop | None = None  # with the swing-up: the stop that waits for the let-down
        self._held_at_stop = False
        self._laws = {
            Phase.WAITING: self._wait,
            Phase.SWINGING: self._swing_up,
            Phase.CATCHING: self._hold,
            Phase.BALANCING: self._hold,
            Phase.LETTING_DOWN: self._let_down,
        }

    # -- what the loop reads ---------------------------------------------------------
    @property
    def engaged(self) -> bool:
        """Whether the LQR holds the bar (catching or balancing)."""
        return self.phase == Phase.CATCHING or self.phase == Phase.BALANCING

    @property
    def caught(self) -> bool:
        return self.first_catch_t < math.inf

    @property
    def doing(self) -> str:
        """The status line's word for the phase."""
        if self.swing is not None:
            return self.phase.replace("_", " ")
        return "holding" if self.engaged else "waiting for catch"

    def held_s(self, end_t: float) -> float:
        """Seconds the LQR held the bar in all, the run ending at ``end_t``."""
        return self.held_before_s + (end_t - self.catch_t if self.engaged or self._held_at_stop else 0.0)

    def set_gains(self, gains) -> None:
        """Load the five LQR gains (between ticks: a hand-over)."""
        self.k0, self.k1, self.k2, self.k3, self.k4 = (float(v) for v in gains)

    # -- the run -------------------------------------------------------------------
    def start(self, t0: float) -> None:
        """The run starts at loop time ``t0`` (s)."""
        self.t0 = self.phase_t = float(t0)

    def sent(self, u_m_s: float) -> None:
        """The command the rig sent (after the driver's clip): the next u_prev."""
        self.u_prev = u_m_s
        self.estimator.command(u_m_s)

    def stopped(self) -> None:
        """The run ended (the loop stops the rig)."""
        self._held_at_stop = self.engaged
        self.phase = Phase.STOPPED
        self.phase_code = PHASE_CODE[Phase.STOPPED]

    def out_of_ticks(self) -> Stop:
        """The stop when the loop ran out of ticks (it never should: they are counted generously)."""
        if self.ending is not None:
            return Stop(self.ending.reason, f"{self.ending.message}; ran out of ticks while letting down")
        return Stop(StopReason.DURATION if self.engaged else StopReason.NOT_CAUGHT, "ran out of ticks")

    def tick(self, wake: float, sample, link_lost) -> Stop | None:
        """One tick at loop time ``wake`` with the newest ``sample`` (None before the first):
        None and ``command`` to send, or the `Stop` that ends the run."""
        estimator = self.estimator
        if sample is not None:
            estimator.update(sample.device_time_us, sample.angle_rad, sample.cart_position_m, sample.cart_velocity_m_s)
        alpha = estimator.alpha_measured
        self.alpha = alpha
        self.energy = self._energy_of(alpha + math.pi, estimator.alpha_dot, self._p)
        if sample is not None and sample.device_time_us != self._last_us and (self.drive is not None or self.friction is not None):
            self._estimate(sample)
        stop = self._supervise(wake, sample, link_lost)
        if stop is None and (self.phase == Phase.WAITING or self.phase == Phase.SWINGING):
            stop = self._catch(wake)
        if stop is None and self.faults:  # a FaultSchedule is false once nothing is pending
            stop = self._inject_faults(wake)
        if stop is None:
            self.command = 0.0
            stop = self._laws[self.phase](wake, sample)
        if stop is None and not math.isfinite(self.command):
            stop = Stop(
                StopReason.BAD_COMMAND,
                f"the controller computed a non-finite command ({self.command!r}) from x {estimator.x!r} m, "
                f"x' {estimator.x_dot!r} m/s, alpha {alpha!r} rad, alpha' {estimator.alpha_dot!r} rad/s: "
                "is the design or the telemetry broken?",
            )
        return stop

    # -- the online estimates and the hand-overs ----------------------------------------
    @property
    def control_drive_per_s(self) -> float:
        """The drive constant the law in use assumes (the swing-up's or the LQR gains'), 1/s."""
        if self.swing is not None and (self.phase == Phase.SWINGING or self.phase == Phase.LETTING_DOWN):
            return self.swing.drive
        return self.gains_drive_per_s

    def _estimate(self, sample) -> None:
        """Feed a new sample to the drive and friction estimators."""
        t_us = sample.device_time_us
        last_us, self._last_us = self._last_us, t_us
        v = sample.cart_velocity_m_s
        if v is not None and v != v:
            v = None
        drive = self.drive
        if drive is not None:
            following = not sample.faults and not (sample.status & NOT_FOLLOWING)
            drive.update(t_us, sample.cart_position_m, v, sample.commanded_velocity_m_s, following)
        last_v, self._last_v = self._last_v, v
        friction = self.friction
        if friction is not None and (self.phase == Phase.SWINGING or self.phase == Phase.LETTING_DOWN):
            if v is not None and last_v is not None and last_us >= 0 and t_us > last_us:
                accel = (v - last_v) / ((t_us - last_us) * 1e-6)
            else:
                a = drive.value if drive is not None and drive.converged else self.control_drive_per_s
                accel = a * (sample.commanded_velocity_m_s - self.estimator.x_dot) if a == a else 0.0
            friction.update(t_us, self.alpha + math.pi, self.estimator.alpha_dot, accel)

    def _usable_estimate(self, wake: float, at: str) -> float | None:
        """The drive estimate when it may be used at a hand-over point (converged and within the schedule)."""
        drive = self.drive
        if not self._redesign or not drive.converged:
            return None
        if not self.schedule.covers(drive.value):
            if not self._out_of_range_said:
                self._out_of_range_said = True
                values = self.schedule.drive_values
                self._events(wake, "estimate_out_of_range", at=at, drive_per_s=drive.value, stderr=drive.stderr,
                             schedule_low=float(values[0]), schedule_high=float(values[-1]))
            return None
        return drive.value

    def _redesign_event(self, wake: float, at: str, previous: float, now: float) -> None:
        drive = self.drive
        record = {"at": at, "t_s": wake - self.t0, "drive_per_s": drive.value, "stderr": drive.stderr,
                  "previous_drive_per_s": previous, "drive_per_s_loaded": now}
        self.redesigns.append(record)
        self._events(wake, "redesign", **record)

    def _hand_over_swing(self, wake: float) -> None:
        """Before the catch: the swing-up's drive constant (u = x' + x''/a) from the estimate."""
        value = self._usable_estimate(wake, "swinging")
        if value is None:
            return
        self._swing_loaded = True
        swing = self.swing
        if abs(value / swing.drive - 1.0) > self._threshold:
            previous = swing.drive
            swing.drive = value
            self._redesign_event(wake, "swinging", previous, value)

    def _hand_over_gains(self, wake: float, at: str) -> None:
        """At the catch (or once while balancing): the LQR gains designed for the estimate."""
        value = self._usable_estimate(wake, at)
        if value is None:
            return
        self._balance_loaded = True
        point = self.schedule.nearest(value)
        if abs(point.drive_per_s / self.gains_drive_per_s - 1.0) > self._threshold or not self.gains_drive_per_s == self.gains_drive_per_s:
            previous = self.gains_drive_per_s
            self.set_gains(point.gains)
            self.gains_drive_per_s = point.drive_per_s
            self._redesign_event(wake, at, previous, point.drive_per_s)

    def estimates(self) -> dict:
        """The final estimates with their uncertainty, the hand-overs (the run's summary)."""
        out = {"gains_drive_per_s": self.gains_drive_per_s, "redesigns": list(self.redesigns)}
        if self.catch_gate is not None:
            out["catches_put_off"] = dict(self.catch_gate.refused)
        if self.drive is not None:
            out["drive_per_s"] = self.drive.summary()
        if self.friction is not None:
            out["friction"] = self.friction.summary()
        return out

    # -- the steps -------------------------------------------------------------------
    def _enter(self, phase: Phase, wake: float, **fields) -> None:
        """Change the phase; a `phase` event says from what, to what and why."""
        self.settled_since = wake
        self._events(wake, "phase", phase=phase, previous=self.phase, t_s=wake - self.t0, **fields)
        self.phase, self.phase_code, self.phase_t = phase, PHASE_CODE[phase], wake
        if phase == Phase.SWINGING:
            self._swing_loaded = False
        if self.friction is not None:
            self.friction.reset()

    def _let_go(self, wake: float) -> None:
        """The LQR lets go (a fall, the let-down): its time held is kept."""
        if self.engaged:
            self.held_before_s += wake - self.catch_t
        self.estimator.release()

    def _supervise(self, wake: float, sample, link_lost) -> Stop | None:
        supervisor = self.supervisor
        stop = supervisor.check(sample, link_lost, self.alpha, self.engaged)
        if self.swing is None:
            return stop
        phase = self.phase
        if stop is None and (phase == Phase.SWINGING or phase == Phase.LETTING_DOWN):
            stop = supervisor.check_energy(self.energy, self.energy_cap, self.upright)
        if stop is None:
            return None
        if stop.reason == StopReason.ANGLE_LIMIT and self.attempts < self._su.max_attempts:
            # a failed catch or a fall: swing up again
            self._let_go(wake)
            self.attempts += 1
            self._enter(Phase.SWINGING, wake, attempt=self.attempts, because=stop.message)
            return None
        if (stop.reason == StopReason.INTERRUPTED or stop.reason == StopReason.TERMINATED) and phase != Phase.LETTING_DOWN:
            self.ending = supervisor.take_request() or stop
            self._let_go(wake)
            self._enter(Phase.LETTING_DOWN, wake, because=stop.message)
            if self._say is not None:  # the let-down takes a second or two: say so, and how to cut it short
                again = "SIGTERM" if stop.reason == StopReason.TERMINATED else "Ctrl-C"
                self._say(f"{stop.message}: letting down; {again} again to stop now")
            return None
        return stop

    def _catch(self, wake: float) -> Stop | None:
        """Waiting or swinging: the LQR takes over in the catch window, or the wait times out."""
        estimator = self.estimator
        if self.swing is None:
            if estimator.updates and abs(self.alpha) < self.config.catch_angle_rad:
                self._engage(wake, Phase.BALANCING)
            elif wake - self.t0 > self.config.catch_timeout_s:
                return Stop(
                    StopReason.NOT_CAUGHT,
                    f"the pendulum did not come within {self.config.catch_angle_rad:.3f} rad of upright in "
                    f"{self.config.catch_timeout_s:g} s",
                )
            return None
        su = self._su
        in_window = bool(estimator.updates) and in_catch_region(self.alpha, estimator.alpha_dot, self.energy / self.upright, su)
        if in_window and self._catch_holds(wake):
            self._engage(wake, Phase.CATCHING)
        elif not in_window:
            self._put_off_said = False
        if self.phase == Phase.SWINGING and wake - self.phase_t > su.timeout_s:
            put_off = sum(self.catch_gate.refused.values()) if self.catch_gate is not None else 0
            why = (
                f"; catches were put off on {put_off} ticks in the window (their transient would not have held)" if put_off else ""
            )
            return Stop(
                StopReason.NOT_CAUGHT,
                f"the swing-up did not reach the catch region in {su.timeout_s:g} s (attempt {self.attempts} of {su.max_attempts}){why}",
            )
        return None

    def _catch_drive(self) -> float:
        """The drive constant of the gains a catch now would load."""
        if self._redesign:
            drive = self.drive
            if drive.converged and self.schedule.covers(drive.value):
                return self.schedule.nearest(drive.value).drive_per_s
        return self.gains_drive_per_s

    def _catch_holds(self, wake: float) -> bool:
        """Whether a catch now would hold: the `CatchGate`'s verdict on the predicted transient
        (always yes without a gate); a catch put off is said once per pass."""
        gate = self.catch_gate
        if gate is None:
            return True
        predictor = self.catch_predictor(self._catch_drive())
        if predictor is None:
            return True
        e = self.estimator
        if gate.allows(predictor, (e.x - self.x_ref, e.x_dot, e.alpha, e.alpha_dot, self.u_prev)):
            return True
        if not self._put_off_said:
            self._put_off_said = True
            predicted = gate.last
            self._events(
                wake, "catch_put_off", t_s=wake - self.t0, alpha_rad=self.alpha, alpha_dot_rad_s=e.alpha_dot, x_m=e.x, x_dot_m_s=e.x_dot,
                predicted_max_abs_x_m=None if predicted is None else predicted[0],
                predicted_max_abs_alpha_rad=None if predicted is None else predicted[1],
                track_budget_m=gate.track_m, angle_budget_rad=gate.angle_rad,
            )
        return False

    def _engage(self, wake: float, phase: Phase) -> None:
        self.catch_t = wake
        if self.first_catch_t == math.inf:
            self.first_catch_t = wake
        self.estimator.start()
        self._events(wake, "catch", alpha_rad=self.alpha, t_s=wake - self.t0)
        if self._redesign:
            self._hand_over_gains(wake, "catch")
        if self.swing is not None:
            self._enter(phase, wake, attempt=self.attempts)
        else:
            self.phase, self.phase_code = phase, PHASE_CODE[phase]  # plain balance: no phase event, as ever

    def _inject_faults(self, wake: float) -> Stop | None:
        schedule = self.faults
        since = wake - self.first_catch_t
        run_t = wake - self.t0
        if since < schedule.next_s and run_t < schedule.next_start_s:
            return None
        try:
            sent = schedule.inject_due(self.simulator, since, run_t)
        except RigConnectionError as exc:
            return Stop(StopReason.LINK_LOST, f"fault injection failed: {exc}")
        except RigError as exc:
            return Stop(StopReason.FAULT_FAILED, f"fault injection failed: {exc}")
        for fault in sent:
            at = run_t if fault.from_start else since
            self._events(wake, "fault", fault=fault.name, t_s=at, phase=self.phase,
                         counted_from="start" if fault.from_start else "catch", run_t_s=run_t)
        return None

    # -- the laws --------------------------------------------------------------------
    def _wait(self, wake: float, sample) -> Stop | None:
        """Waiting for the operator's lift: command 0 (it also feeds the device watchdog)."""
        return None

    def _swing_up(self, wake: float, sample) -> Stop | None:
        if self._redesign and not self._swing_loaded:
            self._hand_over_swing(wake)
        e = self.estimator
        swing = self.swing
        self.command = swing.command(self.alpha + math.pi, e.alpha_dot, e.x, e.x_dot, swing.target)
        if sample is not None:
            x_abs = abs(sample.cart_position_m)
            if x_abs > self.swing_max_x:
                self.swing_max_x = x_abs
        return None

    def _hold(self, wake: float, sample) -> Stop | None:
        """Catching or balancing: the LQR, until the duration is over."""
        if wake - self.first_catch_t >= self.duration:
            if self.swing is None:
                return Stop(StopReason.DURATION, f"held for {self.duration:g} s")
            self.ending = Stop(StopReason.DURATION, f"held for {self.duration:g} s, then let down")
            self._let_go(wake)
            self._enter(Phase.LETTING_DOWN, wake)
            return self._let_down(wake, sample)
        if self.phase == Phase.CATCHING and wake - self.phase_t >= self._su.catching_s:
            self._enter(Phase.BALANCING, wake)
        if self._redesign and not self._balance_loaded and self.phase == Phase.BALANCING:
            self._hand_over_gains(wake, "balancing")
        e = self.estimator
        self.command = -(
            self.k0 * (e.x - self.x_ref) + self.k1 * e.x_dot + self.k2 * e.alpha + self.k3 * e.alpha_dot + self.k4 * self.u_prev
        )
        return None

    def _let_down(self, wake: float, sample) -> Stop | None:
        e = self.estimator
        if self.energy >= self.hanging or abs(e.x_dot) >= STILL_CART_M_S:
            self.settled_since = wake
        su = self._su
        if wake - self.settled_since >= LET_DOWN_SETTLE_S or wake - self.phase_t > su.let_down_timeout_s:
            ending = self.ending
            if wake - self.settled_since < LET_DOWN_SETTLE_S:
                return Stop(ending.reason, f"{ending.message}; the let-down did not settle in {su.let_down_timeout_s:g} s")
            return ending
        self.command = self.swing.let_down(self.alpha + math.pi, e.alpha_dot, e.x, e.x_dot)
        return None
