"""Typed messages of the rig's wire protocol, in SI units.

These dataclasses are what both ends of the wire work with; `firmware_protocol.codec`
turns them into bytes and back (fixed-point integers on the wire, see PROTOCOL.md).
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

PROTOCOL_VERSION = 1
"""The protocol version this package speaks; the handshake refuses any other."""


class MessageType(enum.IntEnum):
    """One byte type code at the start of every frame's payload."""

    # host -> device
    HELLO = 0x01
    PING = 0x02
    SET_VELOCITY = 0x10
    CLAMP = 0x11
    START_TELEMETRY = 0x12
    STOP_TELEMETRY = 0x13
    ZERO_ENCODER = 0x14
    CLEAR_FAULTS = 0x15
    ESTOP = 0x16
    # host -> simulated device only
    SIM_HOLD = 0x70
    SIM_RELEASE = 0x71
    SIM_FAULT = 0x72
    # device -> host
    HELLO_REPLY = 0x81
    TELEMETRY = 0x82
    ACK = 0x83
    NACK = 0x84


class Status(enum.IntFlag):
    """Device state bits in every telemetry frame (not latched)."""

    NONE = 0
    CLAMPED = 0x0001  # the cart is held by the brake
    TELEMETRY_ON = 0x0002
    DRIVE_ENABLED = 0x0004  # no fault latched: SetVelocity is accepted (not followed while clamped)
    HELD = 0x0008  # simulated rig only: the "operator" holds the pendulum
    SIMULATED = 0x0010  # this device is the simulated rig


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


class NackReason(enum.IntEnum):
    """Why the device refused a command."""

    UNKNOWN_TYPE = 1  # the type code is not a command this device knows
    BAD_LENGTH = 2  # the payload length does not match the type
    OUT_OF_RANGE = 3  # a value is outside what the device allows
    FAULTED = 4  # a fault is latched; clear it first
    UNSUPPORTED = 5  # known, but not on this device (e.g. SIM_* on real firmware)
    CAUSE_PRESENT = 6  # ClearFaults kept a fault: its cause (e-stop pressed, encoder error) is still there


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


@dataclass(frozen=True)
class Hello:
    """Host opens the session; the device answers with `HelloReply`."""

    protocol_version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class Ping:
    """Keeps the watchdog fed without changing anything; answered with `Ack`."""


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


Message = (
    Hello
    | Ping
    | SetVelocity
    | Clamp
    | StartTelemetry
    | StopTelemetry
    | ZeroEncoder
    | ClearFaults
    | EStop
    | SimHold
    | SimRelease
    | SimFault
    | HelloReply
    | Telemetry
    | Ack
    | Nack
)
