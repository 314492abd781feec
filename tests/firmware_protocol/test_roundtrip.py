"""Every message type survives encode -> MessageDecoder unchanged (values on the wire grid)."""

import pytest

from firmware_protocol import (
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
    MessageDecoder,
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
    Nack(acked_seq=3, acked_type=0x23, reason=NackReason.INCOMPLETE),
    GetCapabilities(),
    GetDiagnostics(),
    LoadGain(rate_hz=1000, gain=(-9.875, -6.25, 13.75, 2.4375, -0.0)),
    LoadGain(rate_hz=10000, gain=(3.4028234663852886e38, -1.401298464324817e-45, 2.0**-100, 0.125, 1.0)),
    LoadEstimator(row=3, transition=(0.0, 0.0, 0.0859375, 0.75), input_gain=-0.5, correction=(0.0, 0.0, 62.5)),
    LoadLimits(setpoint_m=-0.1, angle_limit_rad=0.5, travel_margin_m=0.05, velocity_clip_m_s=1.0,
               innovation_limit_rad=0.25, link_grace_s=0.5, encoder_sign=-1, tracking_gain=0.1875),
    Arm(),
    Arm(ArmMode.SWING_UP),
    Disarm(),
    Disarm(DisarmMode.LET_DOWN),
    LoadSwingUp(58.875, 0.046875, 4.0, 0.171875, 61.25, 20.0, 3.0, 1.0, 1.1875, 0.1875, 164.75, 0.25, 3.0, 23.5, 15.0, 3),
    LoadLetDown(0.625, 5.0, 1.0, 0.234375, 0.009765625, 15.0, 0.5),
    Capabilities(acked_seq=9, features=Feature.CONTROLLER | Feature.MCU_WATCHDOG, max_link_grace_s=2.0,
                 loop_rates_hz=(1000, 2000, 5000, 10000)),
    Capabilities(acked_seq=0, features=Feature.NONE),
    Diagnostics(acked_seq=2, reset_cause=ResetCause.FAULT_HANDLER, reset_exception=3, watchdog_resets=1,
                uart_errors=2, rx_overruns=3, rx_frame_errors=4, tx_frames_dropped=5, late_samples=6,
                output_failures=7, worst_loop_us=8, worst_loop_cycles=2**32 - 1),
    LoopReport(device_time_us=2**40, tick=2**32 - 1, applied_velocity_m_s=-0.75, x_m=0.012, x_dot_m_s=-0.1,
               alpha_rad=0.02, alpha_dot_rad_s=-1.5, overruns=3, phase=LoopPhase.BALANCING, flags=LoopFlag.GRACE,
               attempt=2, stop_reason=LoopStop.ANGLE),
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
