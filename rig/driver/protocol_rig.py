"""The protocol driver: the `Rig` interface over any `Link` (serial port, pty, in-process).

It does the handshake (Hello, then the queries GetCapabilities and GetDiagnostics: what
the device has and why it last reset), keeps the newest telemetry sample (and, while collecting, every
sample) as bytes arrive, so a control loop never blocks on I/O; sends commands with
sequence numbers and waits for their Ack or Nack; clips every velocity command to the
safe maximum right before it is sent; and zeroes the drive when closed. The link's
reader (a thread for serial ports, the virtual clock in-process) calls `_on_bytes`.

Failure modes, each a one-line error with the likely cause:
- no answer to the handshake within the timeout: `RigConnectionError`;
- a different protocol version (a version-1 firmware included: it has no drive enable,
  reset cause or counters, so this software refuses it rather than guess): `ProtocolError`;
- a device that does not answer its queries: `ProtocolError`;
- a refused command (Nack): `DeviceFault` for FAULTED / CAUSE_PRESENT, `UsageError` for
  simulator-only commands sent to hardware, `RigError` otherwise;
- the link lost mid-run: `RigConnectionError` from the next command;
- a controller command (`load_controller`, `arm_loop`, `disarm_loop`) to a device without
  the balance loop: `UsageError` saying so; one it refuses: `RigError` naming the reason.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

from firmware_protocol import codec
from firmware_protocol.messages import (
    PROTOCOL_VERSION,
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
    LoopReport,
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
from rig.errors import DeviceFault, ProtocolError, RigConnectionError, RigError, UsageError
from rig.interface import DeviceHealth, DeviceInfo, LinkCounters, Rig, Sample, SimulatorControls, describe_faults
from rig.transport import Link

MAX_COLLECTED_SAMPLES = 4_000_000
"""Bound on samples kept for `drain` between two drains (over an hour at 1 kHz)."""

MAX_LOOP_REPORTS = 1_000_000
"""Bound on the device loop's reports kept between two `drain_loop_reports`."""


@dataclasses.dataclass(frozen=True)
class DriverSettings:
    """The host's side of a connection: its own limits and patience (SI units).

    max_velocity_m_s: every velocity command is clipped to this (and to the device's own
    maximum) right before it is sent. travel_margin_m: how far from a travel limit a
    controller must stop. answer_timeout_s: how long a command waits for its answer.
    """

    max_velocity_m_s: float = 1.0
    travel_margin_m: float = 0.05
    answer_timeout_s: float = 1.0


class ProtocolRig(Rig):
    """A rig reached through the wire protocol over ``link`` (see module docstring)."""

    def __init__(self, link: Link, settings: DriverSettings | None = None):
        self.settings = settings or DriverSettings()
        self.link = link
        self.clock = link.clock
        self._decoder = codec.MessageDecoder()
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._tx_seq = 0
        self._last_sent_s = -math.inf
        self._latest: Sample | None = None
        self._samples = 0
        self._collecting = False
        self._collected: collections.deque[Sample] = collections.deque(maxlen=MAX_COLLECTED_SAMPLES)
        self._replies: dict[int, Ack | Nack | Capabilities | Diagnostics] = {}
        self._hello: HelloReply | None = None
        self._loop_reports: collections.deque[tuple[LoopReport, float]] = collections.deque(maxlen=MAX_LOOP_REPORTS)
        self._nacks = 0
        self.last_nack: Nack | None = None
        self._keepalive = False
        self._closed = False
        self._simulator = _ProtocolSimulatorControls(self)
        link.start(self._on_bytes, self._on_idle)
        try:
            self.info = self._handshake()
        except BaseException:
            link.close()
            raise

    # -- receiving -----------------------------------------------------------------
    def _on_bytes(self, data: bytes) -> None:
        messages = self._decoder.feed(data)
        if not messages:
            return
        now = self.clock.now()
        with self._lock:
            for seq, message in messages:
                if isinstance(message, Telemetry):
                    sample = self._to_sample(seq, message, now)
                    self._latest = sample
                    self._samples += 1
                    if self._collecting:
                        self._collected.append(sample)
                elif isinstance(message, (Ack, Nack, Capabilities, Diagnostics)):
                    self._replies[message.acked_seq] = message
                    if isinstance(message, Nack):
                        self._nacks += 1
                        self.last_nack = message
                    if len(self._replies) > 256:
                        self._replies.pop(next(iter(self._replies)))
                elif isinstance(message, LoopReport):
                    self._loop_reports.append((message, now))
                elif isinstance(message, HelloReply):
                    self._hello = message
            self._arrived.notify_all()

    def _to_sample(self, seq: int, message: Telemetry, now: float) -> Sample:
        counts_per_turn = self._hello.counts_per_turn if self._hello else 1
        return Sample(
            device_time_us=message.device_time_us,
            angle_rad=message.encoder_counts * (2.0 * math.pi / counts_per_turn),
            cart_position_m=message.cart_position_m,
            cart_velocity_m_s=message.cart_velocity_m_s,
            commanded_velocity_m_s=message.commanded_velocity_m_s,
            status=Status(message.status),
            faults=Fault(message.faults),
            received_s=now,
            sequence=seq,
        )

    def _on_idle(self, now: float) -> None:
        if self._keepalive and not self._closed and now - self._last_sent_s > self._keepalive_period_s:
            try:
                self._send(Ping())
            except RigError:
                pass

    @property
    def _keepalive_period_s(self) -> float:
        watchdog = self._hello.watchdog_s if self._hello else 0.1
        return watchdog / 4.0

    # -- sending -------------------------------------------------------------------
    def _send(self, message) -> int:
        with self._lock:
            seq = self._tx_seq
            self._tx_seq = (self._tx_seq + 1) & 0xFFFF
            frame = codec.encode(message, seq)
            self._replies.pop(seq, None)
            self._last_sent_s = self.clock.now()
        self.link.send(frame)
        return seq

    def _wait(self, predicate, timeout_s: float) -> bool:
        """Until ``predicate()`` or ``timeout_s``; a waiter keeps the keepalive going too, so
        the watchdog stays fed when the reader thread is held up (a pty whose kernel worker
        is starved delays both directions' reads by up to 100 ms)."""
        deadline = self.clock.now() + timeout_s
        while True:
            if self.link.lost:
                raise RigConnectionError(f"lost the connection to {self.link.name}: {self.link.lost}")
            now = self.clock.now()
            with self._arrived:
                if predicate():
                    return True
                if now >= deadline:
                    return False
                if not self.clock.is_virtual:
                    self._arrived.wait(min(deadline - now, 0.01))
            if self.clock.is_virtual:
                self.clock.sleep(min(deadline - now, 2.5e-4))
            else:
                self._on_idle(self.clock.now())

    def _request(self, message, timeout_s: float | None = None) -> None:
        timeout_s = self.settings.answer_timeout_s if timeout_s is None else timeout_s
        seq = self._send(message)
        if not self._wait(lambda: seq in self._replies, timeout_s):
            raise RigConnectionError(
                f"no answer from {self.link.name} to {type(message).__name__} within {timeout_s:g} s: "
                "is the rig still powered and connected?"
            )
        reply = self._replies.pop(seq)
        if isinstance(reply, Nack):
            self._raise_nack(message, reply)

    def _raise_nack(self, message, reply: Nack) -> None:
        name = type(message).__name__
        reason = NackReason(reply.reason) if reply.reason in NackReason._value2member_map_ else reply.reason
        if reason == NackReason.UNSUPPORTED:
            raise UsageError(f"{self.link.name} refused {name}: not supported (simulator-only commands need `rig sim`)")
        faults = self._latest.faults if self._latest else Fault.NONE
        if reason in (NackReason.FAULTED, NackReason.CAUSE_PRESENT):
            raise DeviceFault(f"{self.link.name} refused {name}: fault latched ({describe_faults(faults)})", int(faults))
        raise RigError(f"{self.link.name} refused {name}: {getattr(reason, 'name', reason)}")

    def _handshake(self) -> DeviceInfo:
        timeout = self.settings.answer_timeout_s
        baud = f" and the baud rate {self.link.baud} right" if self.link.baud else ""
        deadline = self.clock.now() + timeout
        attempts = 3
        for attempt in range(attempts):
            # A lone delimiter ends any partial frame left in the device's buffer.
            self.link.send(b"\x00")
            self._send(Hello(PROTOCOL_VERSION))
            remaining = deadline - self.clock.now()
            if self._wait(lambda: self._hello is not None, max(remaining / (attempts - attempt), 0.0)):
                break
        else:
            raise RigConnectionError(
                f"no answer from {self.link.name} within {timeout:g} s: is the rig powered, the "
                f"firmware running{baud}?"
            )
        hello = self._hello
        if hello.protocol_version != PROTOCOL_VERSION:
            older = hello.protocol_version < PROTOCOL_VERSION
            raise ProtocolError(
                f"{self.link.name} speaks protocol version {hello.protocol_version}, this software "
                f"speaks {PROTOCOL_VERSION}: "
                + ("flash the firmware of this release (firmware/README.md)" if older else "update this package")
                + " so that they match"
            )
        capabilities = self._query(GetCapabilities(), Capabilities)
        diagnostics = self._query(GetDiagnostics(), Diagnostics)
        return DeviceInfo(
            port=self.link.name,
            protocol_version=hello.protocol_version,
            firmware_id=hello.firmware_id,
            counts_per_turn=hello.counts_per_turn,
            travel_min_m=hello.travel_min_m,
            travel_max_m=hello.travel_max_m,
            max_velocity_m_s=hello.max_velocity_m_s,
            telemetry_rates_hz=tuple(hello.telemetry_rates_hz),
            watchdog_s=hello.watchdog_s,
            features=Feature(capabilities.features),
            loop_rates_hz=tuple(capabilities.loop_rates_hz),
            max_link_grace_s=capabilities.max_link_grace_s,
            health=_health(diagnostics),
        )

    def _query(self, message, answer_type: type):
        """Send a query and wait for its answer (matched by acked_seq): the answer, or
        ProtocolError for a Nack or a silent device."""
        timeout_s = self.settings.answer_timeout_s
        seq = self._send(message)
        if not self._wait(lambda: seq in self._replies, timeout_s):
            raise ProtocolError(
                f"{self.link.name} answered Hello but not {type(message).__name__} within {timeout_s:g} s: "
                "is its firmware of this protocol version?"
            )
        reply = self._replies.pop(seq)
        if not isinstance(reply, answer_type):
            reason = getattr(reply, "reason", None)
            raise ProtocolError(
                f"{self.link.name} answered {type(message).__name__} with {type(reply).__name__}"
                f"{f'({reason.name})' if reason is not None else ''}: is its firmware of this protocol version?"
            )
        return reply

    # -- Rig interface: telemetry --------------------------------------------------
    def start_telemetry(self, rate_hz: int) -> None:
        if rate_hz not in self.info.telemetry_rates_hz:
            raise UsageError(
                f"{self.link.name} offers telemetry at {', '.join(map(str, self.info.telemetry_rates_hz))} Hz, not {rate_hz}"
            )
        self._request(StartTelemetry(int(rate_hz)))

    def stop_telemetry(self) -> None:
        self._request(StopTelemetry())

    def latest(self) -> tuple[Sample | None, float]:
        sample = self._latest
        if sample is None:
            return None, math.inf
        return sample, self.clock.now() - sample.received_s

    def collect(self, enabled: bool) -> None:
        with self._lock:
            self._collecting = enabled
            if enabled:
                self._collected.clear()

    def drain(self) -> list[Sample]:
        with self._lock:
            samples = list(self._collected)
            self._collected.clear()
        return samples

    def wait_for_sample(self, timeout_s: float) -> Sample:
        before = self._samples
        if not self._wait(lambda: self._samples > before, timeout_s):
            raise RigConnectionError(
                f"no telemetry from {self.link.name} within {timeout_s:g} s: is the link up and telemetry started?"
            )
        return self._latest

    # -- Rig interface: commands ---------------------------------------------------
    @property
    def safe_max_velocity_m_s(self) -> float:
        return min(self.settings.max_velocity_m_s, self.info.max_velocity_m_s)

    @property
    def travel_margin_m(self) -> float:
        return self.settings.travel_margin_m

    @property
    def answer_timeout_s(self) -> float:
        return self.settings.answer_timeout_s

    @property
    def link_lost(self) -> str | None:
        return self.link.lost

    def set_velocity(self, velocity_m_s: float) -> float:
        if not math.isfinite(velocity_m_s):
            self._send(SetVelocity(0.0))
            raise RigError(f"refused a non-finite velocity command ({velocity_m_s!r}); sent 0 instead")
        limit = self.safe_max_velocity_m_s
        clipped = min(max(float(velocity_m_s), -limit), limit)
        self._send(SetVelocity(clipped))
        return clipped

    def clamp(self, clamped: bool) -> None:
        self._request(Clamp(bool(clamped)))

    def zero_encoder(self) -> None:
        self._request(ZeroEncoder())

    def clear_faults(self) -> None:
        self._request(ClearFaults())

    def estop(self) -> None:
        self._request(EStop())

    def keepalive(self, enabled: bool) -> None:
        self._keepalive = bool(enabled)
        if enabled:
            self._send(Ping())

    # -- Rig interface: the balance loop on the device (PROTOCOL.md 5.10) ------------
    def _loop_request(self, message) -> None:
        if not self.info.has_controller:
            raise UsageError(f"{self.link.name} has no balance loop on the device (its Capabilities lack CONTROLLER)")
        self._request(message)

    def load_controller(self, messages) -> None:
        for message in messages:
            self._loop_request(message)

    def arm_loop(self, swing_up: bool = False) -> None:
        self._loop_request(Arm(ArmMode.SWING_UP if swing_up else ArmMode.BALANCE))

    def disarm_loop(self, let_down: bool = False) -> None:
        self._loop_request(Disarm(DisarmMode.LET_DOWN if let_down else DisarmMode.STOP))

    def drain_loop_reports(self) -> list:
        with self._lock:
            reports = list(self._loop_reports)
            self._loop_reports.clear()
        return reports

    # -- Rig interface: state ------------------------------------------------------
    @property
    def simulator(self) -> SimulatorControls | None:
        """The simulator's controls when the device says it is the simulated rig
        (Feature.SIMULATED in its Capabilities)."""
        return self._simulator if self.info.features & Feature.SIMULATED else None

    def device_health(self) -> DeviceHealth:
        return _health(self._query(GetDiagnostics(), Diagnostics))

    def counters(self) -> LinkCounters:
        c = self._decoder.counters
        get = lambda name: int(getattr(c, name, 0))  # noqa: E731 - counters differ by codec version
        return LinkCounters(
            frames_received=get("frames_ok"),
            telemetry_samples=self._samples,
            crc_errors=get("crc_errors"),
            malformed_frames=get("cobs_errors") + get("too_short") + get("oversized") + get("unknown_type") + get("bad_length") + get("bad_value"),
            sequence_gaps=get("sequence_gaps"),
            resyncs=get("resyncs"),
            bytes_discarded=get("bytes_discarded"),
            nacks=self._nacks,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._keepalive = False
        try:
            if not self.link.lost:
                self._send(SetVelocity(0.0))
                # The device handles frames in order: once StopTelemetry is acked, the zero
                # velocity has been applied, and only then may the last frame, Hello, disarm
                # the watchdog (PROTOCOL.md 5.3); a session that ends any other way leaves
                # the watchdog to trip and latch.
                self._request(StopTelemetry(), timeout_s=0.2)
                self._send(Hello(PROTOCOL_VERSION))
        except RigError:
            pass
        finally:
            self._closed = True
            self.link.close()



def _health(d: Diagnostics) -> DeviceHealth:
    return DeviceHealth(
        reset_cause=d.reset_cause.name.lower(),
        reset_exception=d.reset_exception,
        watchdog_resets=d.watchdog_resets,
        uart_errors=d.uart_errors,
        rx_overruns=d.rx_overruns,
        rx_frame_errors=d.rx_frame_errors,
        tx_frames_dropped=d.tx_frames_dropped,
        late_samples=d.late_samples,
        output_failures=d.output_failures,
        worst_loop_s=d.worst_loop_us * 1e-6 if d.worst_loop_us else None,
        worst_loop_cycles=d.worst_loop_cycles,
    )


class _ProtocolSimulatorControls(SimulatorControls):
    """The simulator-only commands (PROTOCOL.md codes 0x70-0x7F) of a `ProtocolRig`."""

    def __init__(self, rig: ProtocolRig):
        self._rig = rig

    def hold(self, angle_rad: float) -> None:
        self._rig._request(SimHold(float(angle_rad)))

    def release(self) -> None:
        self._rig._request(SimRelease())

    def fault(self, kind: SimFaultKind, value: float = 0.0) -> None:
        self._rig._request(SimFault(SimFaultKind(kind), float(value)))
