"""Typed messages of the rig's wire protocol, in SI units.

These dataclasses are what both ends of the wire work with; `firmware_protocol.codec`
turns them into bytes and back (fixed-point integers on the wire, IEEE 754 binary32 for
the controller's coefficients, see PROTOCOL.md).
Host-to-device messages are commands; device-to-host messages are replies and
telemetry. Messages with type codes 0x70-0x7F exist only on the simulated rig (a real
firmware answers them with `Nack(UNSUPPORTED)`).

Nothing here does I/O or checks values: the constructors accept anything, and
`codec.encode` raises `ValueError` for values that cannot be put on the wire. The angle
convention (0 = hanging, positive counter-clockwise with +x right and +y up, upright =
counts_per_turn / 2) and all units on the wire are in PROTOCOL.md.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

PROTOCOL_VERSION = 2
"""The protocol version this package speaks; the handshake refuses any other."""


class MessageType(enum.IntEnum):
    """One byte type code at the start of every frame's payload."""

    # host -> device
    HELLO = 0x01
    PING = 0x02
    GET_CAPABILITIES = 0x03
    GET_DIAGNOSTICS = 0x04
    SET_VELOCITY = 0x10
    CLAMP = 0x11
    START_TELEMETRY = 0x12
    STOP_TELEMETRY = 0x13
    ZERO_ENCODER = 0x14
    CLEAR_FAULTS = 0x15
    ESTOP = 0x16
    # host -> device: the balance loop on the device (PROTOCOL.md 5.10)
    LOAD_GAIN = 0x20
    LOAD_ESTIMATOR = 0x21
    LOAD_LIMITS = 0x22
    ARM = 0x23
    DISARM = 0x24
    LOAD_SWING_UP = 0x25
    LOAD_LET_DOWN = 0x26
    # host -> simulated device only
    SIM_HOLD = 0x70
    SIM_RELEASE = 0x71
    SIM_FAULT = 0x72
    # device -> host
    HELLO_REPLY = 0x81
    TELEMETRY = 0x82
    ACK = 0x83
    NACK = 0x84
    CAPABILITIES = 0x85
    DIAGNOSTICS = 0x86
    LOOP_REPORT = 0x87


class Status(enum.IntFlag):
    """Device state bits in every telemetry frame (not latched)."""

    NONE = 0
    CLAMPED = 0x0001  # the cart is held by the brake
    TELEMETRY_ON = 0x0002
    DRIVE_ENABLED = 0x0004  # the drive-enable output is on: a session runs, no fault latched (or still braking)
    HELD = 0x0008  # simulated rig only: the "operator" holds the pendulum
    SIMULATED = 0x0010  # this device is the simulated rig
    STAND_IN = 0x0020  # real firmware on a stand-in plant (an emulated board, a bench): not a cart
    LOOP_RUNNING = 0x0040  # the device's own balance loop runs (PROTOCOL.md 5.10)
    DRIVE_READY = 0x0080  # the drive's ready input says ready (always set without one)


class Fault(enum.IntFlag):
    """Latched faults: set by the device, cleared only by `ClearFaults` (if the cause is gone).

    While any fault is latched the drive is held at zero velocity and `SetVelocity` is
    answered with `Nack(FAULTED)`.
    """

    NONE = 0
    WATCHDOG = 0x0001  # no command for longer than the watchdog time
    TRAVEL_LIMIT = 0x0002  # the cart reached a travel limit
    ESTOP = 0x0004  # e-stop commanded (or the e-stop button)
    ENCODER = 0x0008  # the pendulum encoder reported an error
    DRIVE_FAULT = 0x0010  # the drive reported a fault (not ready), or a write to an output failed
    DEVICE_RESET = 0x0020  # the device started after a reset by its MCU watchdog or a fault handler
    LOOP_STOPPED = 0x0040  # the device's balance loop stopped itself (angle, travel, estimator, overruns)


class NackReason(enum.IntEnum):
    """Why the device refused a command."""

    UNKNOWN_TYPE = 1  # the type code is not a command this device knows
    BAD_LENGTH = 2  # the payload length does not match the type
    OUT_OF_RANGE = 3  # a value is outside what the device allows
    FAULTED = 4  # a fault is latched; clear it first
    UNSUPPORTED = 5  # known, but not on this device (e.g. SIM_* on real firmware)
    CAUSE_PRESENT = 6  # ClearFaults kept a fault: its cause (e-stop pressed, encoder error) is still there
    BUSY = 7  # the device's balance loop runs: Disarm first
    INCOMPLETE = 8  # Arm (or Disarm to let down) before what it needs was loaded (PROTOCOL.md 5.10)


class Feature(enum.IntFlag):
    """What a device has (`Capabilities.features`, constant for a device)."""

    NONE = 0
    SIMULATED = 0x0001  # the simulated rig: SimHold, SimRelease and SimFault are carried out
    STAND_IN = 0x0002  # a stand-in plant, not a cart (Status.STAND_IN)
    CONTROLLER = 0x0004  # the balance loop on the device (PROTOCOL.md 5.10)
    CART_VELOCITY = 0x0008  # the drive measures the cart's velocity
    DRIVE_ENABLE = 0x0010  # a drive-enable output
    DRIVE_READY = 0x0020  # a drive ready/fault input
    MCU_WATCHDOG = 0x0040  # a hardware watchdog resets the device when its main loop stops
    END_SWITCHES = 0x0080  # end-of-travel switches
    ESTOP_INPUT = 0x0100  # an e-stop button input
    ENCODER_ERROR_INPUT = 0x0200  # an encoder error input
    CLAMP = 0x0400  # a clamp or brake


class ResetCause(enum.IntEnum):
    """Why the device last started (`Diagnostics.reset_cause`, PROTOCOL.md 5.9)."""

    UNKNOWN = 0  # the hardware does not say (an emulator without reset flags)
    POWER_ON = 1
    PIN = 2  # the reset pin or a debugger
    BROWN_OUT = 3
    SOFTWARE = 4  # a deliberate reset request
    MCU_WATCHDOG = 5  # the hardware watchdog: the main loop stopped
    FAULT_HANDLER = 6  # a fault handler stopped the drive and waited for the watchdog


class LoopPhase(enum.IntEnum):
    """What the device balance loop is doing (`LoopReport.phase`, PROTOCOL.md 5.10)."""

    IDLE = 0  # not running (loaded or not: the tracking estimate runs once loaded)
    BALANCING = 1  # the LQR holds the bar
    SWINGING = 2  # the swing-up law pumps energy in, towards the catch
    LETTING_DOWN = 3  # the let-down law takes the energy out


class LoopFlag(enum.IntFlag):
    """`LoopReport.flags`: the link as the running loop sees it (PROTOCOL.md 5.3)."""

    NONE = 0
    GRACE = 0x01  # the watchdog expired: the loop runs on within link_grace_s
    LINK_LOST = 0x02  # the grace ran out: the loop lets the bar down on its own, then stops


class LoopStop(enum.IntEnum):
    """Why the device balance loop last stopped (`LoopReport.stop_reason`)."""

    NONE = 0
    DISARM = 1  # Disarm (or Hello: the session ended)
    ANGLE = 2  # |alpha| beyond the angle limit while balancing, no swing-up attempt left
    TRAVEL = 3  # the cart outside the travel less the margin
    ESTIMATOR = 4  # the innovation beyond its limit, or the estimate out of its range
    FAULT = 5  # a fault latched
    LINK_LOST = 6  # the link grace ran out (5.3)
    OVERRUN = 7  # 16 ticks in a row missed
    CLAMP = 8  # Clamp(true)
    NOT_CAUGHT = 9  # the swing-up did not reach the catch window within its timeout
    ENERGY = 10  # the bar's energy above the limit while swinging or letting down
    LET_DOWN = 11  # the let-down ended (settled, or its timeout)


class ArmMode(enum.IntEnum):
    """`Arm.mode`: how the loop starts."""

    BALANCE = 0  # balance from the next tick (the bar is near upright now)
    SWING_UP = 1  # swing the bar up, catch it, balance (a fall swings it up again)


class DisarmMode(enum.IntEnum):
    """`Disarm.mode`: how the loop stops."""

    STOP = 0  # now, with velocity zero
    LET_DOWN = 1  # let the bar down first (LoadLetDown), then stop (LoopStop.LET_DOWN)


class SimFaultKind(enum.IntEnum):
    """Faults the simulated rig can inject on command (`SimFault`).

    For the kinds with a duration, `value` is in seconds, 0 means until power-off and a
    negative value is refused (Nack(OUT_OF_RANGE)); see PROTOCOL.md section 4.
    """

    LINK_DOWN = 1  # for `value` s every byte either way is lost (frames still use their seq)
    ENCODER_STUCK = 2  # the encoder reading freezes for `value` seconds
    PUSH = 3  # an impulse on the pendulum: its velocity jumps by `value` rad/s (0: the configured push)
    ESTOP_BUTTON = 4  # the e-stop button is pressed for `value` seconds (latches ESTOP, blocks ClearFaults)
    ENCODER_ERROR = 5  # the encoder signals an error for `value` seconds (latches ENCODER, blocks ClearFaults)
    DRIVE_FAULT = 6  # the drive reports not ready for `value` seconds (latches DRIVE_FAULT, blocks ClearFaults)


@dataclass(frozen=True)
class Hello:
    """Host opens the session; the device answers with `HelloReply`."""

    protocol_version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class Ping:
    """Keeps the watchdog fed without changing anything; answered with `Ack`."""


@dataclass(frozen=True)
class GetCapabilities:
    """Ask what the device has; answered with `Capabilities`. Arms and feeds the watchdog."""


@dataclass(frozen=True)
class GetDiagnostics:
    """Ask the device's own health counters and reset cause; answered with `Diagnostics`."""


@dataclass(frozen=True)
class SetVelocity:
    """Commanded cart velocity in m/s (positive towards +x). Feeds the watchdog; not acked."""

    velocity_m_s: float


@dataclass(frozen=True)
class Clamp:
    """Clamp (True) or release (False) the cart; acked."""

    clamped: bool


@dataclass(frozen=True)
class StartTelemetry:
    """Start streaming `Telemetry` at ``rate_hz`` (one of the rates in `HelloReply`)."""

    rate_hz: int


@dataclass(frozen=True)
class StopTelemetry:
    """Stop streaming telemetry; acked."""


@dataclass(frozen=True)
class ZeroEncoder:
    """Make the present pendulum angle read 0 counts; acked."""


@dataclass(frozen=True)
class ClearFaults:
    """Clear latched faults whose cause has gone; acked, or Nack(CAUSE_PRESENT)."""


@dataclass(frozen=True)
class EStop:
    """Emergency stop: drive to zero, clamp, latch Fault.ESTOP; acked."""


@dataclass(frozen=True)
class LoadGain:
    """The device loop's discrete LQR gain for ``rate_hz`` (PROTOCOL.md 5.10).

    gain: five f32, K for [x - x_ref, x', alpha, alpha', u_prev]; u_k = -K z_k (m/s).
    """

    rate_hz: int
    gain: tuple[float, ...]


@dataclass(frozen=True)
class LoadEstimator:
    """One row (0 x, 1 x', 2 alpha, 3 alpha') of the device loop's estimator (5.10).

    transition: F[row][0..3]; input_gain: g[row]; correction: M[row][0..2] for the
    measurements [x, x' measured, alpha]. All f32.
    """

    row: int
    transition: tuple[float, ...]
    input_gain: float
    correction: tuple[float, ...]


@dataclass(frozen=True)
class LoadLimits:
    """The device loop's set-point and supervision limits (PROTOCOL.md 5.10), SI units.

    setpoint_m: x_ref. angle_limit_rad, innovation_limit_rad: stop thresholds.
    travel_margin_m: distance kept from each travel limit. velocity_clip_m_s: |u| limit.
    link_grace_s: how long the loop balances on after the link is lost (5.3).
    encoder_sign: +1 or -1. tracking_gain: beta of the tracking estimate's filter.
    """

    setpoint_m: float
    angle_limit_rad: float
    travel_margin_m: float
    velocity_clip_m_s: float
    innovation_limit_rad: float
    link_grace_s: float
    encoder_sign: int
    tracking_gain: float


@dataclass(frozen=True)
class LoadSwingUp:
    """The device loop's swing-up law and catch window (PROTOCOL.md 5.10), SI units, all f32
    but the last two.

    Energy per unit inertia E = alpha'^2 / 2 + stiffness (1 + cos alpha) (rad^2/s^2, 0
    hanging at rest, 2 stiffness upright). The law: x''_E = -A sat(energy_gain (target -
    E)) sgn(alpha' cos theta) (or +A from rest: |alpha'| < rest_rate and E < kick_energy),
    x'' = sat_A(x''_E - position_gain (x - x_ref) - velocity_gain x'), u = x' + x''
    inverse_drive, clipped to velocity_limit. The catch: |alpha| < catch_angle, |alpha'| <
    catch_rate, |E - 2 stiffness| < catch_energy_band. energy_limit: the cap while swinging
    or letting down. timeout_s: one swing-up's cap; max_attempts: swing-ups in all.
    """

    stiffness_per_s2: float
    inverse_drive_s: float
    acceleration_m_s2: float
    energy_gain_per_rad2_s2: float
    energy_target_rad2_s2: float
    position_gain_per_s2: float
    velocity_gain_per_s: float
    velocity_limit_m_s: float
    kick_energy_rad2_s2: float
    rest_rate_rad_s: float
    energy_limit_rad2_s2: float
    catch_angle_rad: float
    catch_rate_rad_s: float
    catch_energy_band_rad2_s2: float
    timeout_s: float
    max_attempts: int


@dataclass(frozen=True)
class LoadLetDown:
    """The device loop's let-down law (PROTOCOL.md 5.10), SI units, f32 but the times.

    x'' = damping alpha' cos theta - position_gain (x - x_ref) - velocity_gain x' (the
    swing-up's A, rest rate, inverse drive and velocity limit apply); it ends when E stayed
    below hanging_energy with |x'| below still_velocity for settle_s, or after timeout_s.
    """

    damping_m_s2_per_rad_s: float
    position_gain_per_s2: float
    velocity_gain_per_s: float
    hanging_energy_rad2_s2: float
    still_velocity_m_s: float
    timeout_s: float
    settle_s: float


@dataclass(frozen=True)
class Arm:
    """Start the loaded device loop at its next tick, balancing or swinging up first
    (`ArmMode`); acked (or Nack, PROTOCOL.md 5.10)."""

    mode: ArmMode = ArmMode.BALANCE


@dataclass(frozen=True)
class Disarm:
    """Stop the device loop: now with velocity zero, or after letting the bar down
    (`DisarmMode`); acked (or Nack(INCOMPLETE) to let down without LoadLetDown)."""

    mode: DisarmMode = DisarmMode.STOP


@dataclass(frozen=True)
class SimHold:
    """Simulated rig only: the operator holds the pendulum where the encoder reads ``angle_rad`` now.

    Until SimRelease or Clamp(False). A later ZeroEncoder changes the reading, not the hand.
    """

    angle_rad: float


@dataclass(frozen=True)
class SimRelease:
    """Simulated rig only: the operator lets go of the pendulum."""


@dataclass(frozen=True)
class SimFault:
    """Simulated rig only: inject a fault of ``kind`` with a ``value`` (see SimFaultKind)."""

    kind: SimFaultKind
    value: float = 0.0


@dataclass(frozen=True)
class HelloReply:
    """The device's identity and limits, sent in answer to `Hello`.

    firmware_id: up to 16 ASCII characters. counts_per_turn: pendulum encoder counts per
    revolution. travel_min_m/travel_max_m: cart travel limits, m. max_velocity_m_s: the
    largest velocity the drive accepts. telemetry_rates_hz: supported rates (up to 8).
    watchdog_s: the watchdog time.
    """

    protocol_version: int
    firmware_id: str
    counts_per_turn: int
    travel_min_m: float
    travel_max_m: float
    max_velocity_m_s: float
    telemetry_rates_hz: tuple[int, ...] = field(default_factory=tuple)
    watchdog_s: float = 0.1


@dataclass(frozen=True)
class Telemetry:
    """One sample of the rig's state.

    device_time_us: device clock in microseconds (monotonic, 64 bit). encoder_counts: the
    pendulum angle in counts (0 = hanging after ZeroEncoder). cart_position_m, m.
    cart_velocity_m_s: measured cart velocity, m/s, or None where the drive does not
    measure it. commanded_velocity_m_s: the velocity the drive is following now (0 while
    faulted). status, faults: flags.
    """

    device_time_us: int
    encoder_counts: int
    cart_position_m: float
    cart_velocity_m_s: float | None
    commanded_velocity_m_s: float
    status: Status
    faults: Fault


@dataclass(frozen=True)
class Ack:
    """The command with sequence number ``acked_seq`` and type ``acked_type`` was done."""

    acked_seq: int
    acked_type: int


@dataclass(frozen=True)
class Nack:
    """The command with ``acked_seq``/``acked_type`` was refused for ``reason``."""

    acked_seq: int
    acked_type: int
    reason: NackReason


@dataclass(frozen=True)
class Capabilities:
    """What the device has, in answer to `GetCapabilities` (its ``acked_seq``).

    features: `Feature` flags. max_link_grace_s: the longest link grace LoadLimits may
    ask for, s. loop_rates_hz: the device loop's tick rates (empty without a controller).
    """

    acked_seq: int
    features: Feature
    max_link_grace_s: float = 0.0
    loop_rates_hz: tuple[int, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class Diagnostics:
    """The device's own health since it started, in answer to `GetDiagnostics`.

    reset_cause: why it last started; reset_exception: the exception number of the
    fault handler that reset it (0 otherwise); watchdog_resets: MCU watchdog and
    fault-handler resets since power-on. Counters (PROTOCOL.md section 4): uart_errors,
    rx_overruns, rx_frame_errors, tx_frames_dropped, late_samples, output_failures.
    worst_loop_us / worst_loop_cycles: the longest main-loop pass (0: not measured);
    worst_tick_us / worst_tick_cycles: the longest pass that ran a balance-loop tick.
    """

    acked_seq: int
    reset_cause: ResetCause
    reset_exception: int = 0
    watchdog_resets: int = 0
    uart_errors: int = 0
    rx_overruns: int = 0
    rx_frame_errors: int = 0
    tx_frames_dropped: int = 0
    late_samples: int = 0
    output_failures: int = 0
    worst_loop_us: int = 0
    worst_loop_cycles: int = 0
    worst_tick_us: int = 0
    worst_tick_cycles: int = 0


@dataclass(frozen=True)
class LoopReport:
    """The device loop's state at one tick (PROTOCOL.md 5.10), SI units.

    device_time_us: when the tick's sensors were read. tick: ticks since Arm.
    applied_velocity_m_s: the command applied at this tick. x_m, x_dot_m_s, alpha_rad,
    alpha_dot_rad_s: the state estimate in use. overruns: ticks missed since Arm. phase:
    `LoopPhase`; flags: `LoopFlag`; attempt: the swing-up attempt (0 when armed to
    balance); stop_reason: `LoopStop`, why the loop last stopped.
    """

    device_time_us: int
    tick: int
    applied_velocity_m_s: float
    x_m: float
    x_dot_m_s: float
    alpha_rad: float
    alpha_dot_rad_s: float
    overruns: int
    phase: LoopPhase
    flags: LoopFlag
    attempt: int
    stop_reason: LoopStop


Message = (
    Hello
    | Ping
    | GetCapabilities
    | GetDiagnostics
    | SetVelocity
    | Clamp
    | StartTelemetry
    | StopTelemetry
    | ZeroEncoder
    | ClearFaults
    | EStop
    | LoadGain
    | LoadEstimator
    | LoadLimits
    | LoadSwingUp
    | LoadLetDown
    | Arm
    | Disarm
    | SimHold
    | SimRelease
    | SimFault
    | HelloReply
    | Telemetry
    | Ack
    | Nack
    | Capabilities
    | Diagnostics
    | LoopReport
)
