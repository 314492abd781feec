"""Hypothesis strategies for protocol messages (values the wire can carry)."""

from hypothesis import strategies as st

from firmware_protocol.codec import INT32_MAX, INT32_MIN, MICRO, VELOCITY_NONE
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

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
seqs = u16
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
"""Floats exactly representable as finite binary32 (what a controller command carries)."""


def micro(lo: int = INT32_MIN, hi: int = INT32_MAX) -> st.SearchStrategy[float]:
    """Floats exactly on the wire's 1e-6 grid, raw values in lo..hi."""
    return st.integers(lo, hi).map(lambda raw: raw / MICRO)


def near_micro(lo: int = INT32_MIN, hi: int = INT32_MAX) -> st.SearchStrategy[float]:
    """Any float that rounds into lo..hi on the 1e-6 grid (kept half a step inside)."""
    return st.floats((lo + 0.5) / MICRO, (hi - 0.5) / MICRO, allow_nan=False)


firmware_ids = st.text(st.characters(min_codepoint=1, max_codepoint=0x7F), max_size=16)


def messages(value: st.SearchStrategy[float] | None = None, velocity_none_safe=None):
    """Any protocol message; ``value`` draws the fixed-point floats (default: on the grid)."""
    fx = value if value is not None else micro()
    fx_v = velocity_none_safe if velocity_none_safe is not None else (
        micro(INT32_MIN, VELOCITY_NONE - 1) if value is None else near_micro(INT32_MIN, VELOCITY_NONE - 1)
    )
    return st.one_of(
        st.builds(Hello, u16),
        st.just(Ping()),
        st.builds(SetVelocity, fx),
        st.builds(Clamp, st.booleans()),
        st.builds(StartTelemetry, u16),
        st.just(StopTelemetry()),
        st.just(ZeroEncoder()),
        st.just(ClearFaults()),
        st.just(EStop()),
        st.builds(SimHold, fx),
        st.just(SimRelease()),
        st.builds(SimFault, st.sampled_from(SimFaultKind), fx),
        st.builds(
            HelloReply,
            u16,
            firmware_ids,
            st.integers(0, 2**32 - 1),
            fx,
            fx,
            fx,
            st.lists(u16, max_size=8).map(tuple),
            st.integers(0, 0xFFFF).map(lambda ms: ms / 1000),
        ),
        st.builds(
            Telemetry,
            st.integers(0, 2**64 - 1),
            st.integers(INT32_MIN, INT32_MAX),
            fx,
            st.none() | fx_v,
            fx,
            u16.map(Status),
            u16.map(Fault),
        ),
        st.builds(Ack, u16, u8),
        st.builds(Nack, u16, u8, st.sampled_from(NackReason)),
        st.just(GetCapabilities()),
        st.just(GetDiagnostics()),
        st.builds(LoadGain, u16, st.tuples(f32, f32, f32, f32, f32)),
        st.builds(LoadEstimator, st.integers(0, 3), st.tuples(f32, f32, f32, f32), f32, st.tuples(f32, f32, f32)),
        st.builds(LoadLimits, fx, fx, fx, fx, fx, u16.map(lambda ms: ms / 1000), st.sampled_from([1, -1]), f32),
        st.builds(Arm, st.sampled_from(ArmMode)),
        st.builds(Disarm, st.sampled_from(DisarmMode)),
        st.builds(LoadSwingUp, *([f32] * 14), u16.map(lambda ms: ms / 1000), u8),
        st.builds(LoadLetDown, *([f32] * 5), u16.map(lambda ms: ms / 1000), u16.map(lambda ms: ms / 1000)),
        st.builds(Capabilities, u16, u16.map(Feature), u16.map(lambda ms: ms / 1000), st.lists(u16, max_size=8).map(tuple)),
        st.builds(Diagnostics, u16, st.sampled_from(ResetCause), u8, *([u32] * 11)),
        st.builds(LoopReport, st.integers(0, 2**64 - 1), u32, fx, fx, fx, fx, fx, u16, st.sampled_from(LoopPhase),
                  st.integers(0, 3).map(LoopFlag), u8, st.sampled_from(LoopStop)),
    )
