"""The rig's wire protocol: typed messages, their byte encoding, and framing.

`messages` holds the dataclasses (SI units), `codec` turns them into frames and back
(`encode`, `decode_payload`, `MessageDecoder`), `framing` is the CRC-32 + COBS layer
underneath (`encode_frame`, `FrameDecoder`). PROTOCOL.md next to this file is the
normative description of the bytes and of the device's behaviour; vectors.json holds
golden frames. Nothing here does I/O.
"""

from firmware_protocol.codec import (
    COMMAND_TYPES,
    DEVICE_TYPES,
    SIM_TYPES,
    VELOCITY_NONE,
    DecodeError,
    MessageCounters,
    MessageDecoder,
    decode_payload,
    encode,
    encode_payload,
    quantize,
)
from firmware_protocol.framing import (
    MAX_PAYLOAD,
    FrameCounters,
    FrameDecoder,
    encode_frame,
)
from firmware_protocol.messages import (
    PROTOCOL_VERSION,
    Ack,
    Clamp,
    ClearFaults,
    EStop,
    Fault,
    Hello,
    HelloReply,
    Message,
    MessageType,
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
)

__all__ = [
    "COMMAND_TYPES",
    "DEVICE_TYPES",
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "SIM_TYPES",
    "VELOCITY_NONE",
    "Ack",
    "Clamp",
    "ClearFaults",
    "DecodeError",
    "EStop",
    "Fault",
    "FrameCounters",
    "FrameDecoder",
    "Hello",
    "HelloReply",
    "Message",
    "MessageCounters",
    "MessageDecoder",
    "MessageType",
    "Nack",
    "NackReason",
    "Ping",
    "SetVelocity",
    "SimFault",
    "SimFaultKind",
    "SimHold",
    "SimRelease",
    "StartTelemetry",
    "Status",
    "StopTelemetry",
    "Telemetry",
    "ZeroEncoder",
    "decode_payload",
    "encode",
    "encode_frame",
    "encode_payload",
    "quantize",
]
