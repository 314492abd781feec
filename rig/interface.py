"""The one `Rig` interface every command drives, and the clocks it runs on.

Two implementations stand behind it, chosen in one place (`rig.connect.open_rig`): the
protocol driver over a serial port or pty (real time), and the same driver over an
in-process link to the simulated rig (virtual time in lockstep, for fast tests). Commands
and tests only ever see this interface, so a test suite runs unchanged against both.

Units: angles in radians in the encoder frame (0 = hanging, pi = upright), positions in
m, velocities in m/s, times in seconds of the `Clock` (monotonic) unless a name says us.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

from firmware_protocol.messages import Fault, Feature, ResetCause, SimFaultKind, Status
from rig.errors import UsageError


@dataclass(frozen=True)
class Sample:
    """One telemetry sample, converted to SI.

    device_time_us: the device clock. angle_rad: pendulum angle, encoder frame.
    cart_position_m, cart_velocity_m_s (None if the drive does not measure it),
    commanded_velocity_m_s: what the drive is following. received_s: host clock time at
    arrival. sequence: the device's frame sequence number.
    """

    device_time_us: int
    angle_rad: float
    cart_position_m: float
    cart_velocity_m_s: float | None
    commanded_velocity_m_s: float
    status: Status
    faults: Fault
    received_s: float
    sequence: int

    @property
    def device_time_s(self) -> float:
        return self.device_time_us * 1e-6


@dataclass(frozen=True)
class DeviceHealth:
    """The device's own account of itself (PROTOCOL.md: Diagnostics), since it last started.

    reset_cause: why it last started ("power_on", "mcu_watchdog", "fault_handler", ...);
    reset_exception: the exception number of the fault handler that reset it (0 if
    none). Counters: watchdog_resets (since power-on), uart_errors (framing, parity,
    noise, break), rx_overruns (bytes lost for want of room: its receive queue, or the
    UART's own overrun), rx_frame_errors (frames it dropped: CRC, COBS,
    length), tx_frames_dropped, late_samples (telemetry read off its grid),
    output_failures (drive/brake writes that failed). worst_loop_s: its longest
    main-loop pass (None: not measured), worst_loop_cycles (0: not measured).
    """

    reset_cause: str = "unknown"
    reset_exception: int = 0
    watchdog_resets: int = 0
    uart_errors: int = 0
    rx_overruns: int = 0
    rx_frame_errors: int = 0
    tx_frames_dropped: int = 0
    late_samples: int = 0
    output_failures: int = 0
    worst_loop_s: float | None = None
    worst_loop_cycles: int = 0

    @property
    def abnormal_reset(self) -> bool:
        """The device restarted after its MCU watchdog or a fault handler reset it."""
        return self.reset_cause in (ResetCause.MCU_WATCHDOG.name.lower(), ResetCause.FAULT_HANDLER.name.lower())

    def describe_reset(self) -> str:
        """'power on', 'MCU watchdog', 'fault handler (HardFault)', ... for a person."""
        names = {"mcu_watchdog": "MCU watchdog (its main loop stopped)", "power_on": "power on",
                 "pin": "reset pin", "brown_out": "brown-out", "software": "software reset",
                 "unknown": "unknown (the hardware does not say)"}
        if self.reset_cause == "fault_handler":
            return f"fault handler ({exception_name(self.reset_exception)})"
        return names.get(self.reset_cause, self.reset_cause.replace("_", " "))


EXCEPTION_NAMES = {2: "NMI", 3: "HardFault", 4: "MemManage", 5: "BusFault", 6: "UsageFault",
                   255: "a hardware wait timed out at start-up"}
"""Cortex-M exception numbers below 16 (16 + n is interrupt n), and 255: a board's
start-up wait for a clock or its watchdog that gave up (PROTOCOL.md, Diagnostics)."""


def exception_name(number: int) -> str:
    """'HardFault', 'interrupt 5 without a handler', ... for Diagnostics' reset_exception."""
    if number in EXCEPTION_NAMES:
        return EXCEPTION_NAMES[number]
    if 16 <= number < 255:
        return f"interrupt {number - 16} without a handler"
    return f"exception {number}"


@dataclass(frozen=True)
class DeviceInfo:
    """What the handshake told us about the device, plus where it is.

    features: what it has (`Feature`: a stand-in plant, the simulator, a drive-enable
    line, a hardware watchdog, the balance loop on the device, ...); loop_rates_hz and
    max_link_grace_s: its balance loop's tick rates and longest link grace (empty and 0
    without one); health: its Diagnostics at the handshake.
    """

    port: str
    protocol_version: int
    firmware_id: str
    counts_per_turn: int
    travel_min_m: float
    travel_max_m: float
    max_velocity_m_s: float
    telemetry_rates_hz: tuple[int, ...]
    watchdog_s: float
    features: Feature = Feature.NONE
    loop_rates_hz: tuple[int, ...] = ()
    max_link_grace_s: float = 0.0
    health: DeviceHealth = DeviceHealth()

    @property
    def radians_per_count(self) -> float:
        return 2.0 * math.pi / self.counts_per_turn

    @property
    def stand_in(self) -> bool:
        """Real firmware on a stand-in plant (an emulated board, a bench), not a cart."""
        return bool(self.features & Feature.STAND_IN)

    @property
    def has_controller(self) -> bool:
        """The device can run the balance loop itself (PROTOCOL.md 5.10)."""
        return bool(self.features & Feature.CONTROLLER)


@dataclass(frozen=True)
class LinkCounters:
    """Link health since the connection opened."""

    frames_received: int
    telemetry_samples: int
    crc_errors: int
    malformed_frames: int
    sequence_gaps: int
    resyncs: int
    bytes_discarded: int
    nacks: int


class Clock(ABC):
    """Monotonic time in seconds, and sleeping on it."""

    @abstractmethod
    def now(self) -> float:
        """Seconds on a monotonic clock."""

    @abstractmethod
    def sleep_until(self, deadline_s: float) -> None:
        """Return at (not before) ``deadline_s``."""

    def sleep(self, duration_s: float) -> None:
        self.sleep_until(self.now() + duration_s)

    @property
    def is_virtual(self) -> bool:
        return False


class RealClock(Clock):
    """`time.monotonic`; sleeps with the OS and spins the last ``spin_s`` for precision."""

    def __init__(self, spin_s: float = 0.0):
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        remaining = deadline_s - time.monotonic()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.monotonic() < deadline_s:
            pass


class SimulatorControls(ABC):
    """What only the simulated rig can do: play the operator and inject faults.

    A sub-interface of its own, reached through `Rig.simulator` (None on hardware), so
    that code which needs it says so and never runs on a real rig by accident. Methods
    raise `RigConnectionError` when the link is gone.
    """

    @abstractmethod
    def hold(self, angle_rad: float) -> None:
        """The operator holds the bar still at ``angle_rad`` (encoder angle) until `release`."""

    @abstractmethod
    def release(self) -> None:
        """The operator lets go."""

    @abstractmethod
    def fault(self, kind: SimFaultKind, value: float = 0.0) -> None:
        """Inject a fault (link down, encoder stuck, push, e-stop button, encoder error;
        ``value`` as PROTOCOL.md section 4 says: seconds, 0 = until power-off, negative
        refused, or the push in rad/s)."""


class Rig(ABC):
    """A connected rig: commands out, the newest telemetry in.

    Implementations clip every velocity command to the safe maximum right before it is
    sent, and zero the drive on `close` (also when leaving a ``with`` block by an error or
    Ctrl-C). Methods raise `RigConnectionError` when the link is gone, `DeviceFault` or
    `RigError` when the device refuses a command.
    """

    info: DeviceInfo
    clock: Clock

    # -- telemetry -----------------------------------------------------------------
    @abstractmethod
    def start_telemetry(self, rate_hz: int) -> None:
        """Ask the device to stream telemetry at ``rate_hz`` (one of info.telemetry_rates_hz)."""

    @abstractmethod
    def stop_telemetry(self) -> None:
        """Stop the telemetry stream."""

    @abstractmethod
    def latest(self) -> tuple[Sample | None, float]:
        """The newest sample and its age in seconds (None, inf before the first)."""

    @abstractmethod
    def collect(self, enabled: bool) -> None:
        """Start (True) or stop keeping every sample for `drain`."""

    @abstractmethod
    def drain(self) -> list[Sample]:
        """Every sample received since the last drain (while collecting), oldest first."""

    @abstractmethod
    def wait_for_sample(self, timeout_s: float) -> Sample:
        """Block until a sample newer than the present newest arrives; RigConnectionError on timeout."""

    # -- commands ------------------------------------------------------------------
    @abstractmethod
    def set_velocity(self, velocity_m_s: float) -> float:
        """Command the cart velocity, clipped to the safe maximum; returns what was sent."""

    @abstractmethod
    def clamp(self, clamped: bool) -> None:
        """Clamp (True) or release (False) the cart."""

    @abstractmethod
    def zero_encoder(self) -> None:
        """Make the present pendulum angle read zero."""

    @abstractmethod
    def clear_faults(self) -> None:
        """Clear latched faults (DeviceFault if a cause is still present)."""

    @abstractmethod
    def estop(self) -> None:
        """Emergency stop: drive zero, cart clamped, fault latched."""

    @abstractmethod
    def keepalive(self, enabled: bool) -> None:
        """Ping the device in the background so its watchdog stays fed while idle.

        Only for phases with the drive at rest (recording with the cart clamped): a
        control loop must feed the watchdog with its own commands, so that a stalled
        loop trips it.
        """

    # -- limits and state ----------------------------------------------------------
    @property
    @abstractmethod
    def safe_max_velocity_m_s(self) -> float:
        """The largest |velocity| `set_velocity` sends, m/s: the host's limit, capped by the device's."""

    @property
    @abstractmethod
    def travel_margin_m(self) -> float:
        """How far from a travel limit a controller must stop the cart, m (the host's setting)."""

    @property
    @abstractmethod
    def answer_timeout_s(self) -> float:
        """How long a command waits for the device's answer before the rig is called silent, s."""

    @property
    @abstractmethod
    def link_lost(self) -> str | None:
        """Why the link is gone (a read or write failed), or None while it is up."""

    @property
    @abstractmethod
    def simulator(self) -> "SimulatorControls | None":
        """The simulated rig's own controls (operator, fault injection); None on hardware."""

    @property
    def is_simulated(self) -> bool:
        """True when the device says it is the simulated rig."""
        return self.simulator is not None

    @abstractmethod
    def counters(self) -> LinkCounters:
        """Link health counters."""

    def load_controller(self, messages) -> None:
        """Send the balance loop's loads (PROTOCOL.md 5.10: LoadGain, LoadEstimator,
        LoadLimits, LoadSwingUp, LoadLetDown), each acknowledged; `UsageError` on a rig
        without the loop on its device, `RigError` for a refused load."""
        raise UsageError("this rig has no balance loop on the device")

    def arm_loop(self, swing_up: bool = False) -> None:
        """Start the loaded device loop: balancing, or swinging up first."""
        raise UsageError("this rig has no balance loop on the device")

    def disarm_loop(self, let_down: bool = False) -> None:
        """Stop the device loop: now (velocity zero), or after letting the bar down."""
        raise UsageError("this rig has no balance loop on the device")

    def drain_loop_reports(self) -> list:
        """The device loop's reports since the last call: (LoopReport, host receive time s)."""
        return []

    @abstractmethod
    def device_health(self) -> DeviceHealth:
        """Ask the device for its own counters and reset cause now (RigConnectionError if
        it does not answer); `info.health` holds what it said at the handshake."""

    @abstractmethod
    def close(self) -> None:
        """Zero the drive, stop telemetry, close the link. Safe to call twice."""

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def describe_faults(faults: int) -> str:
    """'watchdog, travel limit' for a fault bit set; 'none' when clear."""
    names = [f.name.lower().replace("_", " ") for f in Fault if f and faults & f]
    return ", ".join(names) if names else "none"
