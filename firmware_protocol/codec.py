"""Message layer of the rig's wire protocol: typed messages to frames and back.

A payload is ``[type u8][seq u16 LE][body]``; the body layouts are in PROTOCOL.md. The
wire carries fixed-point integers (micrometres, micrometres per second, microradians,
microseconds, milliseconds, encoder counts), and IEEE 754 binary32 for the device
loop's coefficients; the dataclasses in `messages` carry SI floats. Decoding divides by
the scale exactly (``raw / 1_000_000``), encoding rounds to the nearest step (binary32:
to the nearest float32), so ``decode(encode(m))`` equals `quantize` (m) and re-encoding a
decoded message gives the same bytes.

How it fails: `encode` raises `ValueError` for a value the wire cannot carry (out of
range, not finite, too long, not an integer where one is needed) and `TypeError` for an
object that is not a protocol message. `decode_payload` raises `DecodeError` (a
`ValueError`) for a payload too short for its header, an unknown type code, a body of
the wrong length or a field value outside its set (e.g. an unknown NackReason); the
error carries the `NackReason` a device answers it with. `MessageDecoder.feed` never
raises: it counts what it drops.
"""

from __future__ import annotations

import math
import operator
import struct
from dataclasses import dataclass, fields
from typing import Callable

from firmware_protocol.framing import FrameCounters, FrameDecoder, encode_frame
from firmware_protocol.messages import (
    Ack,
    Arm,
    ArmMode,
    Capabilities,
    Clamp,
    ClearFaults,
    Diagnostics,
    Disarm,
    DisarmMode,
    EStop,
    Fault,
    Feature,
    GetCapabilities,
    GetDiagnostics,
    Hello,
    HelloReply,
    LoadEstimator,
    LoadGain,
    LoadLetDown,
    LoadLimits,
    LoadSwingUp,
    LoopFlag,
    LoopPhase,
    LoopReport,
    LoopStop,
    Message,
    MessageType,
    Nack,
    NackReason,
    Ping,
    ResetCause,
    SetVelocity,
    SimFault,
    SimFaultKind,
    SimHold,
    SimRelease,
    StartTelemetry,
    Status,
    StopTelemetry,
    Telemetry,
    ZeroEncoder,
)

HEADER = struct.Struct("<BH")
"""type u8, seq u16: the first three bytes of every payload."""

MICRO = 1_000_000
"""Scale of metres, m/s, radians and SimFault values on the wire (1 unit = 1e-6)."""

VELOCITY_NONE = 0x7FFFFFFF
"""Telemetry cart_velocity raw value meaning "not measured" (``cart_velocity_m_s=None``)."""

FIRMWARE_ID_SIZE = 16
MAX_TELEMETRY_RATES = 8
MAX_LOOP_RATES = 8
GAINS = 5
"""LoadGain's gains: [x - x_ref, x', alpha, alpha', u_prev]."""
ESTIMATOR_ROWS = 4
"""LoadEstimator's rows (x, x', alpha, alpha'), each with 4 transition and 3 correction terms."""

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

_TELEMETRY = struct.Struct("<BHQiiiiHH")
_HELLO_REPLY_FIXED = struct.Struct("<BHH16sIiiiHB")
_HELLO = struct.Struct("<BHH")
_I32 = struct.Struct("<BHi")
_U8 = struct.Struct("<BHB")
_U16 = struct.Struct("<BHH")
_SIM_FAULT = struct.Struct("<BHBi")
_ACK = struct.Struct("<BHHB")
_NACK = struct.Struct("<BHHBB")
_LOAD_GAIN = struct.Struct("<BHH5f")
_LOAD_ESTIMATOR = struct.Struct("<BHB4ff3f")
_LOAD_LIMITS = struct.Struct("<BHiiiiiHbf")
_CAPABILITIES_FIXED = struct.Struct("<BHHHHB")
_LOAD_SWING_UP = struct.Struct("<BH14fHB")
_LOAD_LET_DOWN = struct.Struct("<BH5fHH")
_DIAGNOSTICS = struct.Struct("<BHHBB11I")
_LOOP_REPORT = struct.Struct("<BHQIiiiiiHBBBB")
_F32 = struct.Struct("<f")
_F32_EXPONENT = 0x7F800000

COMMAND_TYPES = frozenset(
    {
        MessageType.HELLO,
        MessageType.PING,
        MessageType.GET_CAPABILITIES,
        MessageType.GET_DIAGNOSTICS,
        MessageType.SET_VELOCITY,
        MessageType.CLAMP,
        MessageType.START_TELEMETRY,
        MessageType.STOP_TELEMETRY,
        MessageType.ZERO_ENCODER,
        MessageType.CLEAR_FAULTS,
        MessageType.ESTOP,
        MessageType.LOAD_GAIN,
        MessageType.LOAD_ESTIMATOR,
        MessageType.LOAD_LIMITS,
        MessageType.ARM,
        MessageType.DISARM,
        MessageType.LOAD_SWING_UP,
        MessageType.LOAD_LET_DOWN,
        MessageType.SIM_HOLD,
        MessageType.SIM_RELEASE,
        MessageType.SIM_FAULT,
    }
)
"""Host-to-device type codes."""

SIM_TYPES = frozenset({MessageType.SIM_HOLD, MessageType.SIM_RELEASE, MessageType.SIM_FAULT})
"""Commands only the simulated rig carries out (real firmware: Nack(UNSUPPORTED))."""

CONTROLLER_TYPES = frozenset(
    {MessageType.LOAD_GAIN, MessageType.LOAD_ESTIMATOR, MessageType.LOAD_LIMITS, MessageType.ARM, MessageType.DISARM,
     MessageType.LOAD_SWING_UP, MessageType.LOAD_LET_DOWN}
)
"""The device loop's commands (a device without Feature.CONTROLLER: Nack(UNSUPPORTED))."""

DEVICE_TYPES = frozenset(
    {
        MessageType.HELLO_REPLY,
        MessageType.TELEMETRY,
        MessageType.ACK,
        MessageType.NACK,
        MessageType.CAPABILITIES,
        MessageType.DIAGNOSTICS,
        MessageType.LOOP_REPORT,
    }
)
"""Device-to-host type codes."""

TYPE_OF: dict[type, MessageType] = {
    Hello: MessageType.HELLO,
    Ping: MessageType.PING,
    GetCapabilities: MessageType.GET_CAPABILITIES,
    GetDiagnostics: MessageType.GET_DIAGNOSTICS,
    SetVelocity: MessageType.SET_VELOCITY,
    Clamp: MessageType.CLAMP,
    StartTelemetry: MessageType.START_TELEMETRY,
    StopTelemetry: MessageType.STOP_TELEMETRY,
    ZeroEncoder: MessageType.ZERO_ENCODER,
    ClearFaults: MessageType.CLEAR_FAULTS,
    EStop: MessageType.ESTOP,
    LoadGain: MessageType.LOAD_GAIN,
    LoadEstimator: MessageType.LOAD_ESTIMATOR,
    LoadLimits: MessageType.LOAD_LIMITS,
    LoadSwingUp: MessageType.LOAD_SWING_UP,
    LoadLetDown: MessageType.LOAD_LET_DOWN,
    Arm: MessageType.ARM,
    Disarm: MessageType.DISARM,
    SimHold: MessageType.SIM_HOLD,
    SimRelease: MessageType.SIM_RELEASE,
    SimFault: MessageType.SIM_FAULT,
    HelloReply: MessageType.HELLO_REPLY,
    Telemetry: MessageType.TELEMETRY,
    Ack: MessageType.ACK,
    Nack: MessageType.NACK,
    Capabilities: MessageType.CAPABILITIES,
    Diagnostics: MessageType.DIAGNOSTICS,
    LoopReport: MessageType.LOOP_REPORT,
}
"""The type code of each message class."""

CLASS_OF: dict[int, type] = {int(code): cls for cls, code in TYPE_OF.items()}
"""The message class of each type code."""


class DecodeError(ValueError):
    """A CRC-valid payload that is not a valid message.

    msg_type and seq are the header's values (None if the payload is shorter than the
    header); nack_reason is what a device answers such a command with.
    """

    def __init__(
        self,
        message: str,
        nack_reason: NackReason,
        msg_type: int | None = None,
        seq: int | None = None,
    ) -> None:
        super().__init__(message)
        self.nack_reason = nack_reason
        self.msg_type = msg_type
        self.seq = seq


# -- encoding ------------------------------------------------------------------------


def _int(value: object, name: str, lo: int, hi: int) -> int:
    try:
        value = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if not lo <= value <= hi:
        raise ValueError(f"{name} = {value} outside the wire range {lo}..{hi}")
    return value


def _fixed(value: float, name: str, scale: int, lo: int = INT32_MIN, hi: int = INT32_MAX) -> int:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    raw = round(value * scale)
    if not lo <= raw <= hi:
        raise ValueError(
            f"{name} = {value!r} outside the wire range {lo / scale!r}..{hi / scale!r}"
        )
    return raw


def _f32(value: float, name: str) -> float:
    """``value`` as it goes on the wire as binary32: finite, and finite after rounding."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    try:
        return _F32.unpack(_F32.pack(value))[0]
    except OverflowError:
        raise ValueError(f"{name} = {value!r} is beyond the binary32 range (about 3.4e38)") from None


def _f32s(values, count: int, name: str) -> list[float]:
    try:
        values = tuple(values)
    except TypeError:
        raise ValueError(f"{name} must be {count} numbers, got {values!r}") from None
    if len(values) != count:
        raise ValueError(f"{name} must be {count} numbers, got {len(values)}")
    return [_f32(v, f"{name}[{i}]") for i, v in enumerate(values)]


def _check_seq(seq: int) -> int:
    return _int(seq, "seq", 0, 0xFFFF)


def _enc_empty(code: int) -> Callable[[object, int], bytes]:
    def enc(message: object, seq: int) -> bytes:
        return HEADER.pack(code, seq)

    return enc


def _enc_hello(m: Hello, seq: int) -> bytes:
    return _HELLO.pack(MessageType.HELLO, seq, _int(m.protocol_version, "protocol_version", 0, 0xFFFF))


def _enc_set_velocity(m: SetVelocity, seq: int) -> bytes:
    return _I32.pack(MessageType.SET_VELOCITY, seq, _fixed(m.velocity_m_s, "velocity_m_s", MICRO))


def _enc_clamp(m: Clamp, seq: int) -> bytes:
    if m.clamped not in (True, False):
        raise ValueError(f"clamped must be a bool, got {m.clamped!r}")
    return _U8.pack(MessageType.CLAMP, seq, 1 if m.clamped else 0)


def _enc_start_telemetry(m: StartTelemetry, seq: int) -> bytes:
    return _U16.pack(MessageType.START_TELEMETRY, seq, _int(m.rate_hz, "rate_hz", 0, 0xFFFF))


def _enc_sim_hold(m: SimHold, seq: int) -> bytes:
    return _I32.pack(MessageType.SIM_HOLD, seq, _fixed(m.angle_rad, "angle_rad", MICRO))


def _enc_sim_fault(m: SimFault, seq: int) -> bytes:
    try:
        kind = SimFaultKind(m.kind)
    except ValueError:
        raise ValueError(f"kind must be a SimFaultKind, got {m.kind!r}") from None
    return _SIM_FAULT.pack(MessageType.SIM_FAULT, seq, kind, _fixed(m.value, "value", MICRO))


def _enc_load_gain(m: LoadGain, seq: int) -> bytes:
    return _LOAD_GAIN.pack(
        MessageType.LOAD_GAIN, seq, _int(m.rate_hz, "rate_hz", 0, 0xFFFF), *_f32s(m.gain, GAINS, "gain")
    )


def _enc_load_estimator(m: LoadEstimator, seq: int) -> bytes:
    return _LOAD_ESTIMATOR.pack(
        MessageType.LOAD_ESTIMATOR,
        seq,
        _int(m.row, "row", 0, ESTIMATOR_ROWS - 1),
        *_f32s(m.transition, 4, "transition"),
        _f32(m.input_gain, "input_gain"),
        *_f32s(m.correction, 3, "correction"),
    )


def _enc_load_limits(m: LoadLimits, seq: int) -> bytes:
    if m.encoder_sign not in (1, -1) or isinstance(m.encoder_sign, bool):
        raise ValueError(f"encoder_sign must be +1 or -1, got {m.encoder_sign!r}")
    return _LOAD_LIMITS.pack(
        MessageType.LOAD_LIMITS,
        seq,
        _fixed(m.setpoint_m, "setpoint_m", MICRO),
        _fixed(m.angle_limit_rad, "angle_limit_rad", MICRO),
        _fixed(m.travel_margin_m, "travel_margin_m", MICRO),
        _fixed(m.velocity_clip_m_s, "velocity_clip_m_s", MICRO),
        _fixed(m.innovation_limit_rad, "innovation_limit_rad", MICRO),
        _fixed(m.link_grace_s, "link_grace_s", 1000, 0, 0xFFFF),
        int(m.encoder_sign),
        _f32(m.tracking_gain, "tracking_gain"),
    )


SWING_UP_F32 = (
    "stiffness_per_s2", "inverse_drive_s", "acceleration_m_s2", "energy_gain_per_rad2_s2", "energy_target_rad2_s2",
    "position_gain_per_s2", "velocity_gain_per_s", "velocity_limit_m_s", "kick_energy_rad2_s2", "rest_rate_rad_s",
    "energy_limit_rad2_s2", "catch_angle_rad", "catch_rate_rad_s", "catch_energy_band_rad2_s2",
)
"""LoadSwingUp's f32 fields, in wire order (then timeout_s as u16 ms, max_attempts u8)."""
LET_DOWN_F32 = (
    "damping_m_s2_per_rad_s", "position_gain_per_s2", "velocity_gain_per_s", "hanging_energy_rad2_s2",
    "still_velocity_m_s",
)
"""LoadLetDown's f32 fields, in wire order (then timeout_s and settle_s as u16 ms)."""


def _enc_load_swing_up(m: LoadSwingUp, seq: int) -> bytes:
    return _LOAD_SWING_UP.pack(
        MessageType.LOAD_SWING_UP,
        seq,
        *(_f32(getattr(m, name), name) for name in SWING_UP_F32),
        _fixed(m.timeout_s, "timeout_s", 1000, 0, 0xFFFF),
        _int(m.max_attempts, "max_attempts", 0, 0xFF),
    )


def _enc_load_let_down(m: LoadLetDown, seq: int) -> bytes:
    return _LOAD_LET_DOWN.pack(
        MessageType.LOAD_LET_DOWN,
        seq,
        *(_f32(getattr(m, name), name) for name in LET_DOWN_F32),
        _fixed(m.timeout_s, "timeout_s", 1000, 0, 0xFFFF),
        _fixed(m.settle_s, "settle_s", 1000, 0, 0xFFFF),
    )


def _enc_mode(code: int, enum_type: type, name: str) -> Callable[[object, int], bytes]:
    def enc(message: object, seq: int) -> bytes:
        try:
            mode = enum_type(message.mode)
        except ValueError:
            raise ValueError(f"mode must be a {enum_type.__name__}, got {message.mode!r}") from None
        return _U8.pack(code, seq, mode)

    return enc


def _enc_capabilities(m: Capabilities, seq: int) -> bytes:
    rates = tuple(m.loop_rates_hz)
    if len(rates) > MAX_LOOP_RATES:
        raise ValueError(f"loop_rates_hz has {len(rates)} entries, at most {MAX_LOOP_RATES}")
    raw_rates = [_int(r, "loop_rates_hz[]", 0, 0xFFFF) for r in rates]
    head = _CAPABILITIES_FIXED.pack(
        MessageType.CAPABILITIES,
        seq,
        _int(m.acked_seq, "acked_seq", 0, 0xFFFF),
        _int(m.features, "features", 0, 0xFFFF),
        _fixed(m.max_link_grace_s, "max_link_grace_s", 1000, 0, 0xFFFF),
        len(raw_rates),
    )
    return head + struct.pack(f"<{len(raw_rates)}H", *raw_rates)


_DIAGNOSTIC_COUNTERS = (
    "watchdog_resets", "uart_errors", "rx_overruns", "rx_frame_errors", "tx_frames_dropped", "late_samples",
    "output_failures", "worst_loop_us", "worst_loop_cycles", "worst_tick_us", "worst_tick_cycles",
)


def _enc_diagnostics(m: Diagnostics, seq: int) -> bytes:
    try:
        cause = ResetCause(m.reset_cause)
    except ValueError:
        raise ValueError(f"reset_cause must be a ResetCause, got {m.reset_cause!r}") from None
    return _DIAGNOSTICS.pack(
        MessageType.DIAGNOSTICS,
        seq,
        _int(m.acked_seq, "acked_seq", 0, 0xFFFF),
        cause,
        _int(m.reset_exception, "reset_exception", 0, 0xFF),
        *(_int(getattr(m, name), name, 0, 0xFFFFFFFF) for name in _DIAGNOSTIC_COUNTERS),
    )


def _enc_loop_report(m: LoopReport, seq: int) -> bytes:
    try:
        phase, stop = LoopPhase(m.phase), LoopStop(m.stop_reason)
    except ValueError:
        raise ValueError(f"phase / stop_reason must be a LoopPhase / LoopStop, got {m.phase!r}, {m.stop_reason!r}") from None
    flags = _int(m.flags, "flags", 0, 0xFF)
    if flags & ~int(LoopFlag.GRACE | LoopFlag.LINK_LOST):
        raise ValueError(f"flags 0x{flags:02x} has bits LoopFlag does not define")
    return _LOOP_REPORT.pack(
        MessageType.LOOP_REPORT,
        seq,
        _int(m.device_time_us, "device_time_us", 0, 2**64 - 1),
        _int(m.tick, "tick", 0, 0xFFFFFFFF),
        _fixed(m.applied_velocity_m_s, "applied_velocity_m_s", MICRO),
        _fixed(m.x_m, "x_m", MICRO),
        _fixed(m.x_dot_m_s, "x_dot_m_s", MICRO),
        _fixed(m.alpha_rad, "alpha_rad", MICRO),
        _fixed(m.alpha_dot_rad_s, "alpha_dot_rad_s", MICRO),
        _int(m.overruns, "overruns", 0, 0xFFFF),
        phase,
        flags,
        _int(m.attempt, "attempt", 0, 0xFF),
        stop,
    )


def _enc_hello_reply(m: HelloReply, seq: int) -> bytes:
    fid = m.firmware_id
    if not isinstance(fid, str) or not fid.isascii() or "\x00" in fid:
        raise ValueError(f"firmware_id must be ASCII without NUL, got {fid!r}")
    if len(fid) > FIRMWARE_ID_SIZE:
        raise ValueError(f"firmware_id {fid!r} longer than {FIRMWARE_ID_SIZE} characters")
    rates = tuple(m.telemetry_rates_hz)
    if len(rates) > MAX_TELEMETRY_RATES:
        raise ValueError(f"telemetry_rates_hz has {len(rates)} entries, at most {MAX_TELEMETRY_RATES}")
    raw_rates = [_int(r, "telemetry_rates_hz[]", 0, 0xFFFF) for r in rates]
    head = _HELLO_REPLY_FIXED.pack(
        MessageType.HELLO_REPLY,
        seq,
        _int(m.protocol_version, "protocol_version", 0, 0xFFFF),
        fid.encode("ascii"),
        _int(m.counts_per_turn, "counts_per_turn", 0, 0xFFFFFFFF),
        _fixed(m.travel_min_m, "travel_min_m", MICRO),
        _fixed(m.travel_max_m, "travel_max_m", MICRO),
        _fixed(m.max_velocity_m_s, "max_velocity_m_s", MICRO),
        _fixed(m.watchdog_s, "watchdog_s", 1000, 0, 0xFFFF),
        len(raw_rates),
    )
    return head + struct.pack(f"<{len(raw_rates)}H", *raw_rates)


def _enc_telemetry(m: Telemetry, seq: int) -> bytes:
    cart_v = m.cart_velocity_m_s
    try:
        if cart_v is None:
            raw_v = VELOCITY_NONE
        else:
            raw_v = round(cart_v * MICRO)
            if raw_v == VELOCITY_NONE:
                raise ValueError("cart_velocity_m_s collides with the None sentinel")
        return _TELEMETRY.pack(
            MessageType.TELEMETRY,
            seq,
            m.device_time_us,
            m.encoder_counts,
            round(m.cart_position_m * MICRO),
            raw_v,
            round(m.commanded_velocity_m_s * MICRO),
            m.status,
            m.faults,
        )
    except (struct.error, ValueError, OverflowError, TypeError):
        pass
    # slow path: check every field, name the one at fault
    if cart_v is None:
        raw_v = VELOCITY_NONE
    else:
        raw_v = _fixed(cart_v, "cart_velocity_m_s", MICRO, INT32_MIN, VELOCITY_NONE - 1)
    return _TELEMETRY.pack(
        MessageType.TELEMETRY,
        seq,
        _int(m.device_time_us, "device_time_us", 0, 2**64 - 1),
        _int(m.encoder_counts, "encoder_counts", INT32_MIN, INT32_MAX),
        _fixed(m.cart_position_m, "cart_position_m", MICRO),
        raw_v,
        _fixed(m.commanded_velocity_m_s, "commanded_velocity_m_s", MICRO),
        _int(m.status, "status", 0, 0xFFFF),
        _int(m.faults, "faults", 0, 0xFFFF),
    )


def _enc_ack(m: Ack, seq: int) -> bytes:
    return _ACK.pack(
        MessageType.ACK, seq, _int(m.acked_seq, "acked_seq", 0, 0xFFFF), _int(m.acked_type, "acked_type", 0, 0xFF)
    )


def _enc_nack(m: Nack, seq: int) -> bytes:
    try:
        reason = NackReason(m.reason)
    except ValueError:
        raise ValueError(f"reason must be a NackReason, got {m.reason!r}") from None
    return _NACK.pack(
        MessageType.NACK,
        seq,
        _int(m.acked_seq, "acked_seq", 0, 0xFFFF),
        _int(m.acked_type, "acked_type", 0, 0xFF),
        reason,
    )


_ENCODERS: dict[type, Callable[[object, int], bytes]] = {
    Hello: _enc_hello,
    Ping: _enc_empty(MessageType.PING),
    GetCapabilities: _enc_empty(MessageType.GET_CAPABILITIES),
    GetDiagnostics: _enc_empty(MessageType.GET_DIAGNOSTICS),
    SetVelocity: _enc_set_velocity,
    Clamp: _enc_clamp,
    StartTelemetry: _enc_start_telemetry,
    StopTelemetry: _enc_empty(MessageType.STOP_TELEMETRY),
    ZeroEncoder: _enc_empty(MessageType.ZERO_ENCODER),
    ClearFaults: _enc_empty(MessageType.CLEAR_FAULTS),
    EStop: _enc_empty(MessageType.ESTOP),
    LoadGain: _enc_load_gain,
    LoadEstimator: _enc_load_estimator,
    LoadLimits: _enc_load_limits,
    LoadSwingUp: _enc_load_swing_up,
    LoadLetDown: _enc_load_let_down,
    Arm: _enc_mode(MessageType.ARM, ArmMode, "Arm"),
    Disarm: _enc_mode(MessageType.DISARM, DisarmMode, "Disarm"),
    SimHold: _enc_sim_hold,
    SimRelease: _enc_empty(MessageType.SIM_RELEASE),
    SimFault: _enc_sim_fault,
    HelloReply: _enc_hello_reply,
    Telemetry: _enc_telemetry,
    Ack: _enc_ack,
    Nack: _enc_nack,
    Capabilities: _enc_capabilities,
    Diagnostics: _enc_diagnostics,
    LoopReport: _enc_loop_report,
}


def encode_payload(message: Message, seq: int) -> bytes:
    """The payload (header + body, without CRC and COBS) of ``message`` with sequence ``seq``.

    Raises `ValueError` for values the wire cannot carry, `TypeError` for a non-message.
    """
    try:
        enc = _ENCODERS[type(message)]
    except KeyError:
        raise TypeError(f"not a protocol message: {message!r}") from None
    if seq.__class__ is not int or not 0 <= seq <= 0xFFFF:
        seq = _check_seq(seq)
    return enc(message, seq)


def encode(message: Message, seq: int) -> bytes:
    """The complete wire frame of ``message`` with sequence number ``seq`` (0..65535).

    Ready to write to the port: COBS-encoded payload + CRC-32, ending in 0x00. Raises
    `ValueError` for values the wire cannot carry (e.g. a velocity beyond the int32
    range of micrometres per second, a firmware_id over 16 characters), `TypeError` for
    an object that is not a protocol message.
    """
    return encode_frame(encode_payload(message, seq))


# -- decoding ------------------------------------------------------------------------


def _length_error(code: int, seq: int, size: int, expected: int | str) -> DecodeError:
    name = MessageType(code).name
    return DecodeError(
        f"{name} payload of {size} bytes, expected {expected}", NackReason.BAD_LENGTH, code, seq
    )


def _value_error(code: int, seq: int, what: str) -> DecodeError:
    return DecodeError(
        f"{MessageType(code).name}: {what}", NackReason.OUT_OF_RANGE, code, seq
    )


def _fixed_size(struct_: struct.Struct) -> Callable[[Callable], Callable]:
    def wrap(build: Callable) -> Callable:
        def dec(payload: bytes, code: int, seq: int) -> Message:
            if len(payload) != struct_.size:
                raise _length_error(code, seq, len(payload), struct_.size)
            return build(struct_.unpack(payload)[2:], code, seq)

        return dec

    return wrap


def _dec_empty(cls: type) -> Callable:
    def dec(payload: bytes, code: int, seq: int) -> Message:
        if len(payload) != HEADER.size:
            raise _length_error(code, seq, len(payload), HEADER.size)
        return cls()

    return dec


@_fixed_size(_HELLO)
def _dec_hello(v: tuple, code: int, seq: int) -> Message:
    return Hello(protocol_version=v[0])


@_fixed_size(_I32)
def _dec_set_velocity(v: tuple, code: int, seq: int) -> Message:
    return SetVelocity(velocity_m_s=v[0] / MICRO)


@_fixed_size(_U8)
def _dec_clamp(v: tuple, code: int, seq: int) -> Message:
    if v[0] > 1:
        raise _value_error(code, seq, f"clamped byte {v[0]} is neither 0 nor 1")
    return Clamp(clamped=v[0] == 1)


@_fixed_size(_U16)
def _dec_start_telemetry(v: tuple, code: int, seq: int) -> Message:
    return StartTelemetry(rate_hz=v[0])


@_fixed_size(_I32)
def _dec_sim_hold(v: tuple, code: int, seq: int) -> Message:
    return SimHold(angle_rad=v[0] / MICRO)


@_fixed_size(_SIM_FAULT)
def _dec_sim_fault(v: tuple, code: int, seq: int) -> Message:
    try:
        kind = SimFaultKind(v[0])
    except ValueError:
        raise _value_error(code, seq, f"unknown SimFaultKind {v[0]}") from None
    return SimFault(kind=kind, value=v[1] / MICRO)


def _dec_hello_reply(payload: bytes, code: int, seq: int) -> Message:
    size = len(payload)
    if size < _HELLO_REPLY_FIXED.size:
        raise _length_error(code, seq, size, f"{_HELLO_REPLY_FIXED.size} + 2 * rates")
    (_, _, version, fid, cpt, tmin, tmax, vmax, wd_ms, count) = _HELLO_REPLY_FIXED.unpack_from(payload)
    if count > MAX_TELEMETRY_RATES:
        raise _value_error(code, seq, f"{count} telemetry rates, at most {MAX_TELEMETRY_RATES}")
    expected = _HELLO_REPLY_FIXED.size + 2 * count
    if size != expected:
        raise _length_error(code, seq, size, expected)
    rates = struct.unpack_from(f"<{count}H", payload, _HELLO_REPLY_FIXED.size)
    text = fid.rstrip(b"\x00")
    if 0 in text or any(b > 0x7F for b in text):
        raise _value_error(code, seq, f"firmware_id {fid!r} is not NUL-padded ASCII")
    return HelloReply(
        protocol_version=version,
        firmware_id=text.decode("ascii"),
        counts_per_turn=cpt,
        travel_min_m=tmin / MICRO,
        travel_max_m=tmax / MICRO,
        max_velocity_m_s=vmax / MICRO,
        telemetry_rates_hz=rates,
        watchdog_s=wd_ms / 1000,
    )


def _finite_f32(payload: bytes, offsets, code: int, seq: int) -> None:
    """A field outside its set: an f32 with every exponent bit set (infinity, NaN)."""
    for offset in offsets:
        bits = int.from_bytes(payload[offset : offset + 4], "little")
        if bits & _F32_EXPONENT == _F32_EXPONENT:
            raise _value_error(code, seq, f"the f32 at offset {offset} is not finite (0x{bits:08x})")


@_fixed_size(_LOAD_GAIN)
def _dec_load_gain(v: tuple, code: int, seq: int) -> Message:
    return LoadGain(rate_hz=v[0], gain=tuple(v[1:6]))


def _dec_load_gain_checked(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) == _LOAD_GAIN.size:
        _finite_f32(payload, range(5, 25, 4), code, seq)
    return _dec_load_gain(payload, code, seq)


@_fixed_size(_LOAD_ESTIMATOR)
def _dec_load_estimator(v: tuple, code: int, seq: int) -> Message:
    if v[0] >= ESTIMATOR_ROWS:
        raise _value_error(code, seq, f"estimator row {v[0]}, the rows are 0..{ESTIMATOR_ROWS - 1}")
    return LoadEstimator(row=v[0], transition=tuple(v[1:5]), input_gain=v[5], correction=tuple(v[6:9]))


def _dec_load_estimator_checked(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) == _LOAD_ESTIMATOR.size:
        _finite_f32(payload, range(4, 36, 4), code, seq)
    return _dec_load_estimator(payload, code, seq)


@_fixed_size(_LOAD_LIMITS)
def _dec_load_limits(v: tuple, code: int, seq: int) -> Message:
    if v[6] not in (1, -1):
        raise _value_error(code, seq, f"encoder_sign {v[6]} is neither +1 nor -1")
    return LoadLimits(
        setpoint_m=v[0] / MICRO,
        angle_limit_rad=v[1] / MICRO,
        travel_margin_m=v[2] / MICRO,
        velocity_clip_m_s=v[3] / MICRO,
        innovation_limit_rad=v[4] / MICRO,
        link_grace_s=v[5] / 1000,
        encoder_sign=v[6],
        tracking_gain=v[7],
    )


def _dec_load_limits_checked(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) == _LOAD_LIMITS.size:
        _finite_f32(payload, (26,), code, seq)
    return _dec_load_limits(payload, code, seq)


@_fixed_size(_LOAD_SWING_UP)
def _dec_load_swing_up(v: tuple, code: int, seq: int) -> Message:
    values = dict(zip(SWING_UP_F32, v[:14]))
    return LoadSwingUp(**values, timeout_s=v[14] / 1000, max_attempts=v[15])


def _dec_load_swing_up_checked(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) == _LOAD_SWING_UP.size:
        _finite_f32(payload, range(3, 59, 4), code, seq)
    return _dec_load_swing_up(payload, code, seq)


@_fixed_size(_LOAD_LET_DOWN)
def _dec_load_let_down(v: tuple, code: int, seq: int) -> Message:
    values = dict(zip(LET_DOWN_F32, v[:5]))
    return LoadLetDown(**values, timeout_s=v[5] / 1000, settle_s=v[6] / 1000)


def _dec_load_let_down_checked(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) == _LOAD_LET_DOWN.size:
        _finite_f32(payload, range(3, 23, 4), code, seq)
    return _dec_load_let_down(payload, code, seq)


def _dec_mode(cls: type, enum_type: type) -> Callable:
    @_fixed_size(_U8)
    def dec(v: tuple, code: int, seq: int) -> Message:
        try:
            return cls(mode=enum_type(v[0]))
        except ValueError:
            raise _value_error(code, seq, f"unknown {enum_type.__name__} {v[0]}") from None

    return dec


def _dec_capabilities(payload: bytes, code: int, seq: int) -> Message:
    size = len(payload)
    fixed = _CAPABILITIES_FIXED.size
    if size < fixed:
        raise _length_error(code, seq, size, f"{fixed} + 2 * rates")
    _, _, acked, features, grace_ms, count = _CAPABILITIES_FIXED.unpack_from(payload)
    if count > MAX_LOOP_RATES:
        raise _value_error(code, seq, f"{count} loop rates, at most {MAX_LOOP_RATES}")
    if size != fixed + 2 * count:
        raise _length_error(code, seq, size, fixed + 2 * count)
    rates = struct.unpack_from(f"<{count}H", payload, fixed)
    return Capabilities(acked_seq=acked, features=Feature(features), max_link_grace_s=grace_ms / 1000,
                        loop_rates_hz=rates)


@_fixed_size(_DIAGNOSTICS)
def _dec_diagnostics(v: tuple, code: int, seq: int) -> Message:
    try:
        cause = ResetCause(v[1])
    except ValueError:
        raise _value_error(code, seq, f"unknown ResetCause {v[1]}") from None
    return Diagnostics(v[0], cause, v[2], *v[3:])


@_fixed_size(_LOOP_REPORT)
def _dec_loop_report(v: tuple, code: int, seq: int) -> Message:
    try:
        phase, stop = LoopPhase(v[8]), LoopStop(v[11])
    except ValueError:
        raise _value_error(code, seq, f"unknown LoopPhase {v[8]} or LoopStop {v[11]}") from None
    if v[9] & ~int(LoopFlag.GRACE | LoopFlag.LINK_LOST):
        raise _value_error(code, seq, f"LoopFlag bits 0x{v[9]:02x} not defined")
    return LoopReport(
        device_time_us=v[0],
        tick=v[1],
        applied_velocity_m_s=v[2] / MICRO,
        x_m=v[3] / MICRO,
        x_dot_m_s=v[4] / MICRO,
        alpha_rad=v[5] / MICRO,
        alpha_dot_rad_s=v[6] / MICRO,
        overruns=v[7],
        phase=phase,
        flags=LoopFlag(v[9]),
        attempt=v[10],
        stop_reason=stop,
    )


_STATUS: dict[int, Status] = {}
_FAULT: dict[int, Fault] = {}


def _dec_telemetry(payload: bytes, code: int, seq: int) -> Message:
    if len(payload) != _TELEMETRY.size:
        raise _length_error(code, seq, len(payload), _TELEMETRY.size)
    _, _, t_us, counts, x, v, u, status, faults = _TELEMETRY.unpack(payload)
    status = _STATUS.get(status) or _STATUS.setdefault(status, Status(status))
    faults = _FAULT.get(faults) or _FAULT.setdefault(faults, Fault(faults))
    return Telemetry(
        device_time_us=t_us,
        encoder_counts=counts,
        cart_position_m=x / MICRO,
        cart_velocity_m_s=None if v == VELOCITY_NONE else v / MICRO,
        commanded_velocity_m_s=u / MICRO,
        status=status,
        faults=faults,
    )


@_fixed_size(_ACK)
def _dec_ack(v: tuple, code: int, seq: int) -> Message:
    return Ack(acked_seq=v[0], acked_type=v[1])


@_fixed_size(_NACK)
def _dec_nack(v: tuple, code: int, seq: int) -> Message:
    try:
        reason = NackReason(v[2])
    except ValueError:
        raise _value_error(code, seq, f"unknown NackReason {v[2]}") from None
    return Nack(acked_seq=v[0], acked_type=v[1], reason=reason)


_DECODERS: dict[int, Callable[[bytes, int, int], Message]] = {
    MessageType.HELLO: _dec_hello,
    MessageType.PING: _dec_empty(Ping),
    MessageType.GET_CAPABILITIES: _dec_empty(GetCapabilities),
    MessageType.GET_DIAGNOSTICS: _dec_empty(GetDiagnostics),
    MessageType.SET_VELOCITY: _dec_set_velocity,
    MessageType.CLAMP: _dec_clamp,
    MessageType.START_TELEMETRY: _dec_start_telemetry,
    MessageType.STOP_TELEMETRY: _dec_empty(StopTelemetry),
    MessageType.ZERO_ENCODER: _dec_empty(ZeroEncoder),
    MessageType.CLEAR_FAULTS: _dec_empty(ClearFaults),
    MessageType.ESTOP: _dec_empty(EStop),
    MessageType.LOAD_GAIN: _dec_load_gain_checked,
    MessageType.LOAD_ESTIMATOR: _dec_load_estimator_checked,
    MessageType.LOAD_LIMITS: _dec_load_limits_checked,
    MessageType.LOAD_SWING_UP: _dec_load_swing_up_checked,
    MessageType.LOAD_LET_DOWN: _dec_load_let_down_checked,
    MessageType.ARM: _dec_mode(Arm, ArmMode),
    MessageType.DISARM: _dec_mode(Disarm, DisarmMode),
    MessageType.SIM_HOLD: _dec_sim_hold,
    MessageType.SIM_RELEASE: _dec_empty(SimRelease),
    MessageType.SIM_FAULT: _dec_sim_fault,
    MessageType.HELLO_REPLY: _dec_hello_reply,
    MessageType.TELEMETRY: _dec_telemetry,
    MessageType.ACK: _dec_ack,
    MessageType.NACK: _dec_nack,
    MessageType.CAPABILITIES: _dec_capabilities,
    MessageType.DIAGNOSTICS: _dec_diagnostics,
    MessageType.LOOP_REPORT: _dec_loop_report,
}


def decode_payload(payload: bytes) -> tuple[int, Message]:
    """``(seq, message)`` from one CRC-verified payload.

    Raises `DecodeError` if the payload is shorter than the 3-byte header, its type code
    is unknown, its length does not match the type, or a field is outside its set.
    """
    payload = bytes(payload)
    if len(payload) < HEADER.size:
        raise DecodeError(
            f"payload of {len(payload)} bytes is shorter than the {HEADER.size}-byte header",
            NackReason.BAD_LENGTH,
        )
    code, seq = HEADER.unpack_from(payload)
    dec = _DECODERS.get(code)
    if dec is None:
        raise DecodeError(f"unknown message type 0x{code:02X}", NackReason.UNKNOWN_TYPE, code, seq)
    return seq, dec(payload, code, seq)


def quantize(message: Message) -> Message:
    """What ``message`` becomes after a trip over the wire (values on the fixed-point grid).

    Raises like `encode`.
    """
    return decode_payload(encode_payload(message, 0))[1]


# -- stream decoder ------------------------------------------------------------------


@dataclass
class MessageCounters(FrameCounters):
    """`FrameCounters` plus the message layer's.

    messages_ok: messages returned. unknown_type, bad_length, bad_value: CRC-valid
    payloads dropped by `decode_payload` (bad_length includes payloads shorter than the
    header). sequence_gaps: frames missing from the peer's sequence (a jump from the
    expected seq forward by n counts n). sequence_restarts: backward jumps of the
    sequence (a repeated frame or a peer that restarted its count); they reset the
    expectation without counting gaps.
    """

    messages_ok: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    bad_value: int = 0
    sequence_gaps: int = 0
    sequence_restarts: int = 0


class MessageDecoder:
    """Byte stream in, ``(seq, message)`` out, for one direction of one link; never raises.

    Tracks the peer's sequence numbers: the first frame with a header sets the
    expectation, every later one is compared with it (u16 wrap-around). Frames that pass
    the CRC but fail `decode_payload` still count in the sequence (the peer sent them).
    """

    def __init__(self) -> None:
        self._frames = FrameDecoder()
        self.counters = MessageCounters()
        self._frames.counters = self.counters
        self._expected_seq: int | None = None

    def reset(self) -> None:
        """Forget a partial frame and the expected sequence number (a new session)."""
        self._frames.reset()
        self._expected_seq = None

    @property
    def expected_seq(self) -> int | None:
        """The sequence number the next frame should carry, None before the first frame."""
        return self._expected_seq

    def feed(self, data: bytes) -> list[tuple[int, Message]]:
        """The ``(seq, message)`` pairs completed by ``data``, in order; bad frames are counted."""
        return [item for item in self.feed_items(data) if type(item) is tuple]

    def feed_items(self, data: bytes) -> list[tuple[int, Message] | DecodeError]:
        """Like `feed`, but CRC-valid payloads that fail to decode come out as `DecodeError`.

        For a device, which answers such commands with ``Nack(error.nack_reason)``.
        """
        out: list[tuple[int, Message] | DecodeError] = []
        c = self.counters
        for payload in self._frames.feed(data):
            if len(payload) >= HEADER.size:
                self._track(payload[1] | (payload[2] << 8))
            try:
                item = decode_payload(payload)
            except DecodeError as err:
                if err.nack_reason == NackReason.UNKNOWN_TYPE:
                    c.unknown_type += 1
                elif err.nack_reason == NackReason.BAD_LENGTH:
                    c.bad_length += 1
                else:
                    c.bad_value += 1
                out.append(err)
                continue
            c.messages_ok += 1
            out.append(item)
        return out

    def _track(self, seq: int) -> None:
        expected = self._expected_seq
        if expected is not None and seq != expected:
            jump = (seq - expected) & 0xFFFF
            if jump < 0x8000:
                self.counters.sequence_gaps += jump
            else:
                self.counters.sequence_restarts += 1
        self._expected_seq = (seq + 1) & 0xFFFF


def message_fields(message: Message) -> dict[str, object]:
    """The fields of ``message`` by name (for logs and test vectors)."""
    return {f.name: getattr(message, f.name) for f in fields(message)}
