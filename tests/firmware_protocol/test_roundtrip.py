"""Every message type survives encode -> MessageDecoder unchanged (values on the wire grid)."""

import pytest

from firmware_protocol import (
    Ack,
    Clamp,
    ClearFaults,
    EStop,
    Fault,
    Hello,
    HelloReply,
    MessageDecoder,
    Nack,
    NackReason,
    Ping,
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
    decode_payload,
    encode,
    encode_payload,
)

EXAMPLES = [
    Hello(),
    Ping(),
    SetVelocity(velocity_m_s=-0.25),
    Clamp(clamped=True),
    Clamp(clamped=False),
    StartTelemetry(rate_hz=1000),
    StopTelemetry(),
    ZeroEncoder(),
    ClearFaults(),
    EStop(),
    SimHold(angle_rad=3.141593),
    SimRelease(),
    SimFault(kind=SimFaultKind.PUSH, value=0.5),
    HelloReply(1, "rig-sim 0.1", 4096, -0.4, 0.4, 1.5, (100, 500, 1000), 0.1),
    HelloReply(1, "", 0, 0.0, 0.0, 0.0, (), 0.0),
    Telemetry(123456789, 2048, 0.012345, None, -0.5, Status.CLAMPED | Status.SIMULATED, Fault.WATCHDOG),
    Telemetry(2**64 - 1, -(2**31), -0.1, -2147.483648, 2147.483647, Status.NONE, Fault.NONE),
    Ack(acked_seq=65535, acked_type=0x10),
    Nack(acked_seq=3, acked_type=0x10, reason=NackReason.FAULTED),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_through_stream_decoder(message):
    decoder = MessageDecoder()
    assert decoder.feed(encode(message, 4242)) == [(4242, message)]
    assert decoder.counters.messages_ok == 1


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_reencoding_a_decoded_payload_gives_the_same_bytes(message):
    payload = encode_payload(message, 7)
    seq, decoded = decode_payload(payload)
    assert seq == 7
    assert encode_payload(decoded, 7) == payload
