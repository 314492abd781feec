"""The safety supervisor of the balance loop: a separate object that decides when to stop.

The controller computes a command; the supervisor, fed the same samples every tick,
decides whether the run may go on. `check` returns None or a `Stop` with a named reason:

- ``angle_limit``: |alpha| beyond the limit once the controller has engaged (a fall);
- ``travel_limit``: the cart within the margin of a travel limit (or the device latched
  its own travel-limit fault);
- ``stale_telemetry``: no new sample for `stale_ticks` ticks;
- ``link_lost``: the link reports itself lost, or (decided by `confirm_link` after a
  stale stop) no sample arrives within `link_timeout_s`;
- ``encoder_frozen``: the angle reading has not changed for `frozen_encoder_s` while the
  cart moved more than `frozen_encoder_travel_m` (a loose or dead encoder: a controller
  that keeps driving a cart against a frozen angle is what spun up a Furuta arm once);
- ``device_fault``: the device latched a fault (watchdog, e-stop);
- ``energy_limit`` (`check_energy`, swinging up or letting down): the bar's energy above
  the cap (a swing-up must never fling the bar over the top at speed);
- ``interrupted`` / ``terminated``: Ctrl-C or SIGTERM, through `request_stop`.

`stop(rig)` is the action for every reason: zero velocity, then clamp if configured. The
device watchdog (0.1 s without commands) is the last line when the link is gone.

Failure modes: `stop` never raises for a dead link (the commands' `RigError`s are
caught and listed in the returned notes); everything else is plain arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from firmware_protocol.messages import Fault
from rig.control.config import SupervisorConfig
from rig.errors import RigError
from rig.interface import describe_faults


class StopReason(StrEnum):
    """Why a balance run ended: the supervisor's reasons and the loop's own."""

    DURATION = "duration"  # held (or swung up and held) for the whole --duration
    NOT_CAUGHT = "not_caught"  # never within the catch window
    ANGLE_LIMIT = "angle_limit"  # fell
    TRAVEL_LIMIT = "travel_limit"
    STALE_TELEMETRY = "stale_telemetry"
    LINK_LOST = "link_lost"
    ENCODER_FROZEN = "encoder_frozen"
    DEVICE_FAULT = "device_fault"
    ENERGY_LIMIT = "energy_limit"
    BAD_COMMAND = "bad_command"
    FAULT_FAILED = "fault_failed"
    LOG_FAILED = "log_failed"
    INTERRUPTED = "interrupted"
    TERMINATED = "terminated"
    REMOTE_ESTOP = "remote_estop"  # the live view's e-stop service: stopped at once, the device e-stopped


class Outcome(StrEnum):
    """How a balance run went: held for the duration, fell, or stopped for another reason."""

    BALANCED = "balanced"
    FELL = "fell"
    ABORTED = "aborted"



@dataclass(frozen=True)
class Stop:
    """Why the supervisor stopped the run: a reason name and a sentence for people."""

    reason: StopReason
    message: str


class Supervisor:
    """Watches every tick (see the module docstring); ``stop_requested`` is set by signals."""

    def __init__(self, config: SupervisorConfig, *, rate_hz: float, travel_min_m: float, travel_max_m: float, travel_margin_m: float):
        self.config = config
        self.rate_hz = rate_hz
        self.low_m = travel_min_m + travel_margin_m
        self.high_m = travel_max_m - travel_margin_m
        self.requested: Stop | None = None
        self._stale = 0
        self._last_time_us = -1
        self._frozen_angle = math.nan
        self._frozen_since_x = 0.0
        self._frozen_since_us = 0
        self._frozen_travel = 0.0

    def request_stop(self, reason: StopReason, message: str) -> None:
        """Ask for a stop at the next tick (signal handlers call this)."""
        if self.requested is None:
            self.requested = Stop(reason, message)

    def take_request(self) -> Stop | None:
        """The pending signal request, cleared (a swing-up lets the bar down first; a second signal then stops at once)."""
        requested, self.requested = self.requested, None
        return requested

    def check(self, sample, link_lost: str | None, alpha: float, engaged: bool) -> Stop | None:
        """One tick's verdict on the newest ``sample`` (None before the first one)."""
        if self.requested is not None:
            return self.requested
        if link_lost:
            return Stop(StopReason.LINK_LOST, f"the link reports itself lost: {link_lost}")
        if sample is None or sample.device_time_us == self._last_time_us:
            self._stale += 1
            if self._stale >= self.config.stale_ticks:
                return Stop(StopReason.STALE_TELEMETRY, f"no new telemetry sample for {self._stale} ticks ({self._stale / self.rate_hz * 1e3:.0f} ms)")
            return None
        self._stale = 0
        self._last_time_us = sample.device_time_us
        if sample.faults:
            if sample.faults & Fault.TRAVEL_LIMIT:
                return Stop(StopReason.TRAVEL_LIMIT, f"the device latched its travel-limit fault at x = {sample.cart_position_m:+.3f} m")
            return Stop(StopReason.DEVICE_FAULT, f"the device latched a fault: {describe_faults(int(sample.faults))}")
        x = sample.cart_position_m
        if x < self.low_m or x > self.high_m:
            return Stop(StopReason.TRAVEL_LIMIT, f"cart at x = {x:+.3f} m, outside the safe span [{self.low_m:+.3f}, {self.high_m:+.3f}] m")
        if engaged and abs(alpha) > self.config.angle_limit_rad:
            return Stop(StopReason.ANGLE_LIMIT, f"|alpha| = {abs(alpha):.3f} rad beyond the limit {self.config.angle_limit_rad:.3f} rad")
        return self._check_frozen(sample.angle_rad, x, sample.device_time_us)

    def check_energy(self, energy_rad2_s2: float, limit_rad2_s2: float, upright_rad2_s2: float) -> Stop | None:
        """A stop when the bar's energy (per unit inertia) is above ``limit_rad2_s2``."""
        if energy_rad2_s2 > limit_rad2_s2:
            return Stop(
                StopReason.ENERGY_LIMIT,
                f"the bar's energy reached {energy_rad2_s2 / upright_rad2_s2:.0%} of the upright's, above the cap of "
                f"{limit_rad2_s2 / upright_rad2_s2:.0%}: the swing-up stopped before flinging it over the top",
            )
        return None

    def _check_frozen(self, angle: float, x: float, time_us: int) -> Stop | None:
        if angle != self._frozen_angle:
            self._frozen_angle = angle
            self._frozen_since_x = x
            self._frozen_since_us = time_us
            self._frozen_travel = 0.0
            return None
        self._frozen_travel = max(self._frozen_travel, abs(x - self._frozen_since_x))
        frozen_s = (time_us - self._frozen_since_us) * 1e-6
        if frozen_s >= self.config.frozen_encoder_s and self._frozen_travel > self.config.frozen_encoder_travel_m:
            return Stop(
                StopReason.ENCODER_FROZEN,
                f"the angle reading stayed at {angle:.4f} rad for {frozen_s * 1e3:.0f} ms while the cart moved "
                f"{self._frozen_travel * 1e3:.1f} mm: is the encoder loose or disconnected?",
            )
        return None

    def confirm_link(self, rig, stop: Stop) -> Stop:
        """After a stale stop: wait up to link_timeout_s (zeroing the drive) for a sample.

        None arriving means the link is gone (``link_lost``); otherwise ``stop`` stands.
        """
        if stop.reason != StopReason.STALE_TELEMETRY:
            return stop
        clock = rig.clock
        sample, age = rig.latest()
        deadline = clock.now() + max(self.config.link_timeout_s - (age if math.isfinite(age) else 0.0), 0.0)
        period = 1.0 / self.rate_hz
        while clock.now() < deadline:
            try:
                rig.set_velocity(0.0)
            except RigError:
                break
            clock.sleep_until(min(clock.now() + period, deadline))
            newest, _age = rig.latest()
            if newest is not None and (sample is None or newest.device_time_us != sample.device_time_us):
                return stop
        silent = age if math.isfinite(age) else math.inf
        silent = max(silent, self.config.link_timeout_s)
        return Stop(
            StopReason.LINK_LOST,
            f"no telemetry for {silent * 1e3:.0f} ms: the link is down (cable, power, USB?); "
            "the drive was told to stop and the device watchdog stops it if that did not arrive",
        )

    def stop(self, rig, reason: StopReason) -> list[str]:
        """Zero the velocity (and e-stop the device for a remote e-stop), then clamp if
        configured; returns notes on what failed.

        With the link lost the clamp is not tried (no answer could come back); the zero
        command is still sent in case the link recovers, and the watchdog does the rest.
        """
        notes = []
        try:
            rig.set_velocity(0.0)
        except RigError as exc:
            notes.append(f"zero velocity not sent: {exc}")
        if reason == StopReason.REMOTE_ESTOP:
            try:
                rig.estop()  # latched on the device until ClearFaults: a remote stop stays a stop
            except RigError as exc:
                notes.append(f"EStop not confirmed: {exc}")
        if self.config.clamp_on_stop and reason == StopReason.LINK_LOST:
            notes.append("clamp not sent: the link is lost; the device watchdog stops the drive")
        elif self.config.clamp_on_stop:
            try:
                rig.clamp(True)
            except RigError as exc:
                notes.append(f"clamp not confirmed: {exc}")
        return notes
