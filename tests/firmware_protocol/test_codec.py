"""Codec: byte layouts, refusal of values the wire cannot carry, bad payloads, sequence tracking."""

import struct

import pytest

from firmware_protocol import codec
from firmware_protocol.codec import (
    VELOCITY_NONE,
    DecodeError,
    MessageDecoder,
    decode_payload,
    encode,
    encode_payload,
    quantize,
)
from firmware_protocol.framing import encode_frame
from firmware_protocol.messages import (
    Ack,
    Arm,
    Capabilities,
    Clamp,
    Diagnostics,
    Disarm,
    Fault,
    Feature,
    Hello,
    HelloReply,
    LoadEstimator,
    LoadGain,
    LoadLetDown,
    LoadLimits,
    LoadSwingUp,
    LoopReport,
    MessageType,
    Nack,
    NackReason,
    Ping,
    ResetCause,
    SetVelocity,
    SimFault,
    SimFaultKind,
    SimHold,
    StartTelemetry,
    Status,
    Telemetry,
)
from tests.firmware_protocol.test_roundtrip import EXAMPLES

REPLY = HelloReply(1, "rig-sim", 4096, -0.4, 0.4, 1.5, (100, 1000), 0.1)


def telemetry(**overrides):
    values = dict(
        device_time_us=1,
        encoder_counts=2,
        cart_position_m=0.003,
        cart_velocity_m_s=-0.004,
        commanded_velocity_m_s=0.005,
        status=Status.DRIVE_ENABLED,
        faults=Fault.NONE,
    )
    values.update(overrides)
    return Telemetry(**values)


def test_header_is_type_then_little_endian_seq():
    assert encode_payload(Ping(), 0x1234) == bytes([0x02, 0x34, 0x12])


def test_set_velocity_layout_micrometres_per_second():
    assert encode_payload(SetVelocity(-0.25), 1) == struct.pack("<BHi", 0x10, 1, -250000)


def test_telemetry_layout():
    m = Telemetry(2**40 + 5, -7, 0.123456, None, -1.5, Status.CLAMPED | Status.SIMULATED, Fault.ESTOP)
    expected = struct.pack("<BHQiiiiHH", 0x82, 9, 2**40 + 5, -7, 123456, 0x7FFFFFFF, -1500000, 0x11, 0x4)
    assert encode_payload(m, 9) == expected
    assert len(encode(m, 9)) == 37


def test_hello_reply_layout():
    payload = encode_payload(REPLY, 3)
    head = struct.pack("<BHH16sIiiiHB", 0x81, 3, 1, b"rig-sim", 4096, -400000, 400000, 1500000, 100, 2)
    assert payload == head + struct.pack("<2H", 100, 1000)


def test_controller_command_layouts():
    gain = encode_payload(LoadGain(1000, (-9.875, 0.5, 13.75, 2.0, -1.0)), 0x0102)
    assert gain == struct.pack("<BHH5f", 0x20, 0x0102, 1000, -9.875, 0.5, 13.75, 2.0, -1.0)
    row = encode_payload(LoadEstimator(2, (0.0, 0.001, 1.0, 0.5), -0.25, (0.0, 3.0, 0.75)), 7)
    assert row == struct.pack("<BHB8f", 0x21, 7, 2, 0.0, 0.001, 1.0, 0.5, -0.25, 0.0, 3.0, 0.75)
    limits = encode_payload(LoadLimits(-0.1, 0.5, 0.05, 1.2, 0.25, 0.75, -1, 0.125), 0)
    assert limits == struct.pack("<BHiiiiiHbf", 0x22, 0, -100000, 500000, 50000, 1200000, 250000, 750, -1, 0.125)


def test_capabilities_diagnostics_and_loop_report_layouts():
    caps = encode_payload(Capabilities(5, Feature.CONTROLLER | Feature.CLAMP, 1.5, (1000, 10000)), 1)
    assert caps == struct.pack("<BHHHHB2H", 0x85, 1, 5, 0x0404, 1500, 2, 1000, 10000)
    diag = encode_payload(Diagnostics(6, ResetCause.MCU_WATCHDOG, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11), 2)
    assert diag == struct.pack("<BHHBB11I", 0x86, 2, 6, 5, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
    report = encode_payload(LoopReport(10, 11, 0.5, 0.001, -0.002, 0.003, -0.004, 12, 2, 1, 3, 9), 3)
    assert report == struct.pack("<BHQIiiiiiHBBBB", 0x87, 3, 10, 11, 500000, 1000, -2000, 3000, -4000, 12, 2, 1, 3, 9)
    swing = encode_payload(LoadSwingUp(*[float(i) for i in range(14)], 15.0, 3), 4)
    assert swing == struct.pack("<BH14fHB", 0x25, 4, *range(14), 15000, 3) and len(swing) == 62
    down = encode_payload(LoadLetDown(*[float(i) for i in range(5)], 15.0, 0.5), 5)
    assert down == struct.pack("<BH5fHH", 0x26, 5, *range(5), 15000, 500)
    assert encode_payload(Arm(1), 6) == bytes([0x23, 6, 0, 1]) and encode_payload(Disarm(1), 7) == bytes([0x24, 7, 0, 1])


def test_f32_values_round_to_the_nearest_binary32():
    assert quantize(LoadGain(1000, (0.1, 1 / 3, 1e-50, -1e-50, 3.4028235e38))).gain == (
        struct.unpack("<f", struct.pack("<f", 0.1))[0], struct.unpack("<f", struct.pack("<f", 1 / 3))[0],
        0.0, -0.0, 3.4028234663852886e38,
    )


def test_values_are_rounded_to_the_nearest_step():
    assert quantize(SetVelocity(0.1234564)) == SetVelocity(0.123456)
    assert quantize(SetVelocity(-0.1234566)) == SetVelocity(-0.123457)
    assert quantize(SimHold(1e-7)) == SimHold(0.0)


def test_none_cart_velocity_uses_the_sentinel():
    assert decode_payload(encode_payload(telemetry(cart_velocity_m_s=None), 0))[1].cart_velocity_m_s is None
    assert VELOCITY_NONE == 0x7FFFFFFF


def test_unknown_flag_bits_survive_decoding():
    m = decode_payload(encode_payload(telemetry(status=Status(0x8001), faults=Fault(0x0100)), 0))[1]
    assert int(m.status) == 0x8001 and int(m.faults) == 0x0100


@pytest.mark.parametrize(
    ("message", "match"),
    [
        (SetVelocity(2147.5), "velocity_m_s .* outside the wire range"),
        (SetVelocity(-2147.5), "velocity_m_s .* outside the wire range"),
        (SetVelocity(float("nan")), "velocity_m_s must be finite"),
        (SetVelocity(float("inf")), "velocity_m_s must be finite"),
        (SimHold(1e4), "angle_rad .* outside"),
        (SimFault(SimFaultKind.PUSH, 1e5), "value .* outside"),
        (SimFault(9, 0.0), "kind must be a SimFaultKind"),
        (StartTelemetry(70000), "rate_hz = 70000 outside"),
        (StartTelemetry(-1), "rate_hz = -1 outside"),
        (StartTelemetry(1.5), "rate_hz must be an integer"),
        (Clamp(2), "clamped must be a bool"),
        (Hello(70000), "protocol_version"),
        (Ack(65536, 1), "acked_seq"),
        (Ack(1, 256), "acked_type"),
        (Nack(1, 1, 42), "reason must be a NackReason"),
        (HelloReply(1, "x" * 17, 1, 0, 0, 0), "longer than 16"),
        (HelloReply(1, "caf\u00e9", 1, 0, 0, 0), "ASCII"),
        (HelloReply(1, "a\x00b", 1, 0, 0, 0), "without NUL"),
        (HelloReply(1, "x", -1, 0, 0, 0), "counts_per_turn"),
        (HelloReply(1, "x", 1, 0, 0, 0, tuple(range(1, 10))), "at most 8"),
        (HelloReply(1, "x", 1, 0, 0, 0, (), 66.0), "watchdog_s"),
        (HelloReply(1, "x", 1, 0, 0, 0, (), -0.001), "watchdog_s"),
        (telemetry(device_time_us=-1), "device_time_us"),
        (telemetry(device_time_us=2**64), "device_time_us"),
        (telemetry(device_time_us=1.0), "device_time_us must be an integer"),
        (telemetry(encoder_counts=2**31), "encoder_counts"),
        (telemetry(cart_position_m=3000.0), "cart_position_m"),
        (telemetry(cart_velocity_m_s=2147.483647), "cart_velocity_m_s"),
        (telemetry(cart_velocity_m_s=float("nan")), "cart_velocity_m_s must be finite"),
        (telemetry(commanded_velocity_m_s=-3000.0), "commanded_velocity_m_s"),
        (telemetry(status=0x10000), "status"),
        (telemetry(faults=-1), "faults"),
        (LoadGain(1000, (0.0,) * 4), "gain must be 5 numbers"),
        (LoadGain(1000, (0.0, 0.0, 0.0, 0.0, float("nan"))), r"gain\[4\] must be finite"),
        (LoadGain(1000, (0.0, 0.0, 1e39, 0.0, 0.0)), r"gain\[2\] = 1e\+39 is beyond the binary32 range"),
        (LoadGain(70000, (0.0,) * 5), "rate_hz"),
        (LoadGain(1000, 5), "gain must be 5 numbers"),
        (LoadEstimator(4, (0.0,) * 4, 0.0, (0.0,) * 3), "row = 4 outside"),
        (LoadEstimator(0, (0.0,) * 4, float("inf"), (0.0,) * 3), "input_gain must be finite"),
        (LoadEstimator(0, (0.0,) * 4, 0.0, (0.0,) * 2), "correction must be 3 numbers"),
        (LoadLimits(0.0, 0.5, 0.05, 1.0, 0.2, 0.5, 0, 0.2), "encoder_sign must be"),
        (LoadLimits(0.0, 0.5, 0.05, 1.0, 0.2, 0.5, True, 0.2), "encoder_sign must be"),
        (LoadLimits(0.0, 0.5, 0.05, 1.0, 0.2, 66.0, 1, 0.2), "link_grace_s"),
        (LoadLimits(0.0, 0.5, 0.05, 1.0, 0.2, 0.5, 1, "x"), "tracking_gain must be a number"),
        (Capabilities(0, Feature.NONE, 0.0, tuple(range(1, 10))), "at most 8"),
        (Capabilities(0, 0x10000), "features"),
        (Diagnostics(0, 9), "reset_cause must be a ResetCause"),
        (Diagnostics(0, ResetCause.POWER_ON, 0, -1), "watchdog_resets"),
        (Diagnostics(0, ResetCause.POWER_ON, 256), "reset_exception"),
        (LoopReport(0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 4, 0, 0, 0), "LoopPhase"),
        (LoopReport(0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 4, 0, 0), "flags 0x04"),
        (LoopReport(0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0, 256, 0), "attempt"),
        (LoopReport(0, 2**32, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0), "tick"),
        (Arm(2), "ArmMode"),
        (Disarm(-1), "DisarmMode"),
        (LoadSwingUp(*([0.0] * 13), float("nan"), 1.0, 3), "catch_energy_band_rad2_s2 must be finite"),
        (LoadSwingUp(*([0.0] * 14), 65.536, 3), "timeout_s"),
        (LoadSwingUp(*([0.0] * 14), 1.0, 256), "max_attempts"),
        (LoadLetDown(*([0.0] * 5), 1.0, -0.001), "settle_s"),
    ],
)
def test_encode_refuses_values_the_wire_cannot_carry(message, match):
    with pytest.raises(ValueError, match=match):
        encode(message, 0)


@pytest.mark.parametrize("seq", [-1, 65536, 1.0])
def test_encode_refuses_bad_seq(seq):
    with pytest.raises(ValueError, match="seq"):
        encode(Ping(), seq)


def test_encode_refuses_non_messages():
    with pytest.raises(TypeError, match="not a protocol message"):
        encode(b"\x02", 0)


def test_unknown_type_raises_decode_error_with_header():
    with pytest.raises(DecodeError, match="unknown message type 0x55") as info:
        decode_payload(b"\x55\x07\x00")
    assert info.value.nack_reason == NackReason.UNKNOWN_TYPE
    assert (info.value.msg_type, info.value.seq) == (0x55, 7)


@pytest.mark.parametrize("payload", [b"", b"\x02", b"\x02\x00"])
def test_payload_shorter_than_header(payload):
    with pytest.raises(DecodeError, match="shorter than the 3-byte header") as info:
        decode_payload(payload)
    assert info.value.nack_reason == NackReason.BAD_LENGTH and info.value.seq is None


WITH_BODY = [m for m in EXAMPLES if len(encode_payload(m, 0)) > 3]


@pytest.mark.parametrize(
    "payload",
    [encode_payload(m, 5) + b"\x00" for m in EXAMPLES] + [encode_payload(m, 5)[:-1] for m in WITH_BODY],
    ids=[f"{type(m).__name__}+1" for m in EXAMPLES] + [f"{type(m).__name__}-1" for m in WITH_BODY],
)
def test_wrong_length_raises_decode_error(payload):
    with pytest.raises(DecodeError) as info:
        decode_payload(payload)
    assert info.value.nack_reason == NackReason.BAD_LENGTH
    assert info.value.seq == 5 and info.value.msg_type == payload[0]


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (struct.pack("<BHB", 0x11, 0, 2), "neither 0 nor 1"),
        (struct.pack("<BHHBB", 0x84, 0, 1, 0x10, 99), "unknown NackReason 99"),
        (struct.pack("<BHBi", 0x72, 0, 0, 0), "unknown SimFaultKind 0"),
        (struct.pack("<BHH16sIiiiHB", 0x81, 0, 1, b"x", 1, 0, 0, 0, 100, 9) + bytes(18), "9 telemetry rates"),
        (struct.pack("<BHH16sIiiiHB", 0x81, 0, 1, b"x\x00y", 1, 0, 0, 0, 100, 0), "not NUL-padded ASCII"),
        (struct.pack("<BHH16sIiiiHB", 0x81, 0, 1, b"\xff", 1, 0, 0, 0, 100, 0), "not NUL-padded ASCII"),
        (struct.pack("<BHH5I", 0x20, 0, 1000, 0, 0, 0x7F800000, 0, 0), "offset 13 is not finite"),
        (struct.pack("<BHH5I", 0x20, 0, 1000, 0, 0, 0, 0, 0xFFC00001), "offset 21 is not finite"),
        (struct.pack("<BHB8I", 0x21, 0, 4, *([0] * 8)), "estimator row 4"),
        (struct.pack("<BHB8I", 0x21, 0, 0, *([0] * 7), 0x7F800000), "offset 32 is not finite"),
        (struct.pack("<BHiiiiiHbf", 0x22, 0, 0, 1, 1, 1, 1, 0, 2, 0.5), "encoder_sign 2"),
        (struct.pack("<BHiiiiiHbI", 0x22, 0, 0, 1, 1, 1, 1, 0, 1, 0xFF800000), "offset 26 is not finite"),
        (struct.pack("<BHHHHB", 0x85, 0, 0, 0, 0, 9) + bytes(18), "9 loop rates"),
        (struct.pack("<BHHBB11I", 0x86, 0, 0, 7, 0, *([0] * 11)), "unknown ResetCause 7"),
        (struct.pack("<BHQIiiiiiHBBBB", 0x87, 0, 0, 0, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0), "unknown LoopPhase 4"),
        (struct.pack("<BHQIiiiiiHBBBB", 0x87, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 12), "LoopStop 12"),
        (struct.pack("<BHQIiiiiiHBBBB", 0x87, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 4, 0, 0), "LoopFlag bits 0x04"),
        (struct.pack("<BHB", 0x23, 0, 2), "unknown ArmMode 2"),
        (struct.pack("<BHB", 0x24, 0, 2), "unknown DisarmMode 2"),
        (struct.pack("<BH14IHB", 0x25, 0, *([0] * 13), 0x7F800001, 0, 0), "offset 55 is not finite"),
        (struct.pack("<BH5IHH", 0x26, 0, 0x7F800000, 0, 0, 0, 0, 0, 0), "offset 3 is not finite"),
    ],
)
def test_out_of_set_values_raise_decode_error(payload, match):
    with pytest.raises(DecodeError, match=match) as info:
        decode_payload(payload)
    assert info.value.nack_reason == NackReason.OUT_OF_RANGE


def test_hello_reply_length_follows_rate_count():
    payload = encode_payload(REPLY, 0)
    with pytest.raises(DecodeError, match="42 bytes, expected 44"):
        decode_payload(payload[:-2])


def test_message_decoder_counts_bad_payloads_and_goes_on():
    decoder = MessageDecoder()
    stream = (
        encode_frame(b"\x55\x00\x00")
        + encode_frame(b"\x02\x01\x00\xff")
        + encode_frame(struct.pack("<BHB", 0x11, 2, 7))
        + encode_frame(b"\x02")
        + encode(Ping(), 3)
    )
    assert decoder.feed(stream) == [(3, Ping())]
    c = decoder.counters
    assert (c.unknown_type, c.bad_length, c.bad_value, c.messages_ok) == (1, 2, 1, 1)
    assert c.frames_ok == 5 and c.sequence_gaps == 0


def test_feed_items_reports_decode_errors_in_order():
    decoder = MessageDecoder()
    items = decoder.feed_items(encode(Ping(), 1) + encode_frame(b"\x10\x02\x00\x01") + encode(Ping(), 3))
    assert items[0] == (1, Ping()) and items[2] == (3, Ping())
    assert isinstance(items[1], DecodeError)
    assert (items[1].nack_reason, items[1].seq, items[1].msg_type) == (NackReason.BAD_LENGTH, 2, 0x10)


@pytest.mark.parametrize(
    ("seqs", "gaps", "restarts"),
    [
        ([5, 6, 7], 0, 0),
        ([5, 7], 1, 0),
        ([5, 9], 3, 0),
        ([65534, 65535, 0, 1], 0, 0),
        ([65535, 2], 2, 0),
        ([10, 10], 0, 1),
        ([10, 3, 4], 0, 1),
    ],
)
def test_sequence_gaps(seqs, gaps, restarts):
    decoder = MessageDecoder()
    out = decoder.feed(b"".join(encode(Ping(), s) for s in seqs))
    assert [s for s, _ in out] == seqs
    assert decoder.counters.sequence_gaps == gaps
    assert decoder.counters.sequence_restarts == restarts
    assert decoder.expected_seq == (seqs[-1] + 1) % 65536


def test_lost_frame_shows_as_sequence_gap():
    frames = [encode(telemetry(), s) for s in range(10)]
    corrupted = bytearray(frames[4])
    corrupted[5] ^= 0x40
    frames[4] = bytes(corrupted)
    decoder = MessageDecoder()
    assert len(decoder.feed(b"".join(frames))) == 9
    assert decoder.counters.sequence_gaps == 1
    assert decoder.counters.resyncs == 1


def test_reset_forgets_expected_seq():
    decoder = MessageDecoder()
    decoder.feed(encode(Ping(), 100))
    decoder.reset()
    assert decoder.expected_seq is None
    decoder.feed(encode(Ping(), 0))
    assert decoder.counters.sequence_gaps == 0 and decoder.counters.sequence_restarts == 0


def test_direction_sets_partition_the_type_codes():
    assert codec.COMMAND_TYPES | codec.DEVICE_TYPES == set(MessageType)
    assert not codec.COMMAND_TYPES & codec.DEVICE_TYPES
    assert codec.SIM_TYPES <= codec.COMMAND_TYPES
    assert codec.CONTROLLER_TYPES <= codec.COMMAND_TYPES and not codec.CONTROLLER_TYPES & codec.SIM_TYPES
    assert all(0x70 <= t <= 0x7F for t in codec.SIM_TYPES)
    assert all(0x20 <= t <= 0x2F for t in codec.CONTROLLER_TYPES)
    assert all(t >= 0x80 for t in codec.DEVICE_TYPES)
