"""The simulated rig's firmware: the plant of `rig.plant` behind the real wire protocol.

`SimulatedDevice` is a byte-in, byte-out device on a clock it is told about: `receive`
takes bytes from the host with their arrival time, `advance_to` integrates the physics
and runs the firmware (commands, watchdog, travel limits, telemetry) up to a time, and
`take_output` hands over the bytes due on the wire by then. It has no clock or I/O of
its own, so the same object serves the real-time pty server (`rig.sim.pty_server`) and
the in-process lockstep link (`rig.sim.inprocess`).

Behaviour follows firmware_protocol/PROTOCOL.md; sensors (encoder quantisation, angle
noise), the clamp, the operator's hold (SIM_HOLD / SIM_RELEASE), link latency, the
inputs a real board has and a simulation must stand in for (an e-stop button and the
encoder's error line, the causes ClearFaults checks) and the injectable faults
(link_down, encoder_stuck, push, estop_button, encoder_error) are modelled here. Physics runs at
`physics_rate_hz` with the event-located integrator of `rig.plant.step`, so Coulomb
friction's switching and sticking are exact to RK4's error.

Failure modes: none raised; bad frames are counted and dropped like real firmware does.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from firmware_protocol import codec
from firmware_protocol.messages import (
    PROTOCOL_VERSION,
    Ack,
    Clamp,
    ClearFaults,
    EStop,
    Fault,
    Hello,
    HelloReply,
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
from rig import plant
from rig.configuration import SimConfig

DURATION_FAULTS = frozenset(
    {SimFaultKind.LINK_DOWN, SimFaultKind.ENCODER_STUCK, SimFaultKind.ESTOP_BUTTON, SimFaultKind.ENCODER_ERROR}
)
"""SimFault kinds whose value is a duration in seconds (0 = until power-off, negative: refused)."""

class SimulatedDevice:
    """The simulated rig's firmware and physics (see the module docstring)."""

    def __init__(self, config: SimConfig | None = None):
        self.config = config or SimConfig()
        for rate in self.config.telemetry_rates_hz:
            if self.config.physics_rate_hz % rate:
                raise ValueError(
                    f"physics_rate_hz {self.config.physics_rate_hz} is not a multiple of "
                    f"telemetry rate {rate} Hz"
                )
        self.params = self.config.plant.parameters()
        self._p = self.params.vector()
        self._rng = np.random.default_rng(self.config.seed)
        self._decoder = codec.MessageDecoder()
        self._tick = 0  # physics steps since power-up
        self._dt = 1.0 / self.config.physics_rate_hz
        # plant state [theta, omega, x, v, stuck], theta true (without sensor offset)
        self.state = np.array([self.config.start_angle_rad, 0.0, 0.0, 0.0, 0.0])
        self.commanded_velocity_m_s = 0.0
        self.clamped = False
        self.held = False
        self.hold_angle_rad = self.config.hold_angle_rad
        self.faults = Fault.NONE
        self.telemetry_rate_hz = 0
        self._watchdog_armed = False
        self._last_command_s = 0.0
        self._zero_counts = 0
        self._tx_seq = 0
        self._inbound: list[tuple[float, int, bytes]] = []  # (arrival time, order, bytes)
        self._order = 0
        self._outbound: list[tuple[float, bytes]] = []
        self._link_down_until = -1.0
        self._encoder_stuck_until = -1.0
        self._stuck_raw_counts = 0  # the frozen reading before the ZeroEncoder offset
        # Simulated board inputs (PROTOCOL.md 5.4): the e-stop button is pressed, and the
        # encoder signals an error, until these device times (math.inf: until power-off).
        self.estop_button_until_s = -1.0
        self.encoder_error_until_s = -1.0
        self._estop_was_pressed = False
        self.frames_handled = 0
        self._inside_travel = True
        self.protocol_version = PROTOCOL_VERSION  # tests set another to check the host refuses it
        # Load the compiled plant now (about 1 s the first time in a process when numba's
        # just-in-time form is in use), not while a client waits for its handshake.
        plant.step(self.state.copy(), 0.0, self._dt, False, self._p)

    # -- time ----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._tick * self._dt

    def _link_down(self, now: float) -> bool:
        return self._link_down_until == math.inf or now < self._link_down_until

    @property
    def estop_pressed(self) -> bool:
        """The simulated e-stop button is pressed now."""
        return self.time_s < self.estop_button_until_s

    @property
    def encoder_in_error(self) -> bool:
        """The simulated encoder signals an error now."""
        return self.time_s < self.encoder_error_until_s

    # -- wire ----------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float) -> None:
        """Bytes from the host that left it at ``now_s``; they arrive after the latency."""
        if not data:
            return
        self._order += 1
        heapq.heappush(self._inbound, (now_s + self.config.latency_s, self._order, bytes(data)))

    def take_output(self, now_s: float) -> bytes:
        """The bytes that have reached the host's end of the wire by ``now_s``."""
        out = []
        while self._outbound and self._outbound[0][0] <= now_s:
            out.append(self._outbound.pop(0)[1])
        return b"".join(out)

    def _send(self, message) -> None:
        frame = codec.encode(message, self._tx_seq)
        # A frame lost on a broken link still used its number: the host counts it as a gap.
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        if self._link_down(self.time_s):
            return
        self._outbound.append((self.time_s + self.config.latency_s, frame))

    # -- main loop -----------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Run firmware and physics up to time ``t_s`` (seconds since power-up)."""
        target_tick = int(math.floor(t_s / self._dt + 1e-9))
        while self._tick < target_tick:
            self._handle_inbound(self.time_s)
            self._check_watchdog()
            self._check_inputs()
            self._physics_step()
            self._tick += 1
            self._check_travel()
            if self.telemetry_rate_hz and self._tick % (self.config.physics_rate_hz // self.telemetry_rate_hz) == 0:
                self._send(self._telemetry())
        self._handle_inbound(t_s)

    def _handle_inbound(self, now: float) -> None:
        while self._inbound and self._inbound[0][0] <= now:
            _arrival, _order, data = heapq.heappop(self._inbound)
            if self._link_down(now):
                continue
            for item in self._decoder.feed_items(data):
                if isinstance(item, codec.DecodeError):
                    self._nack_undecodable(item)
                else:
                    self._handle(*item)

    def _physics_step(self) -> None:
        if self.held:
            self.state[0] = self.hold_angle_rad  # the true angle (see SimHold in _handle)
            self.state[1] = 0.0
            self.state[plant.STUCK] = 0.0
            return
        drive_on = not self.faults and not self.clamped
        u = self.commanded_velocity_m_s if drive_on else 0.0
        if self.clamped or self.faults:
            self.state[3] = 0.0  # clamped, or faulted: the drive holds the cart still
        plant.step(self.state, u, self._dt, self.clamped, self._p)

    def _check_watchdog(self) -> None:
        if self._watchdog_armed and self.time_s - self._last_command_s > self.config.watchdog_s:
            self._latch(Fault.WATCHDOG)
            self._watchdog_armed = False

    def _check_inputs(self) -> None:
        """The e-stop button and the encoder's error line, as a board samples them."""
        pressed = self.estop_pressed
        if pressed and not self._estop_was_pressed:
            self._estop()  # while held, ClearFaults keeps ESTOP (its cause check)
        self._estop_was_pressed = pressed
        if self.encoder_in_error:
            self._latch(Fault.ENCODER)

    def _estop(self) -> None:
        """EStop, by command or button: quick stop, clamp engaged, ESTOP latched."""
        self._latch(Fault.ESTOP)
        self.clamped = True
        self.state[3] = 0.0

    def _check_travel(self) -> None:
        x = self.state[2]
        lo, hi = self.config.travel_min_m, self.config.travel_max_m
        at_limit = x <= lo or x >= hi
        if at_limit:
            # the end stop: the cart cannot pass the end of the rail
            self.state[2] = min(max(x, lo), hi)
            if (x <= lo and self.state[3] < 0) or (x >= hi and self.state[3] > 0):
                self.state[3] = 0.0
            if self._inside_travel:
                self._latch(Fault.TRAVEL_LIMIT)
        self._inside_travel = not at_limit

    def _latch(self, fault: Fault) -> None:
        """Latch ``fault``: the drive quick-stops the cart (modelled as immediate)."""
        self.faults |= fault
        self.commanded_velocity_m_s = 0.0
        self.state[3] = 0.0

    # -- sensors -------------------------------------------------------------------
    def _raw_counts(self) -> int:
        """The encoder's reading before the ZeroEncoder offset (quantised, with noise)."""
        if self.time_s < self._encoder_stuck_until or self._encoder_stuck_until == math.inf:
            return self._stuck_raw_counts
        measured = self.state[0] + self.params.angle_offset_rad
        if self.config.angle_noise_rad > 0:
            measured += self._rng.normal(0.0, self.config.angle_noise_rad)
        return int(round(measured / (2.0 * math.pi) * self.config.counts_per_turn))

    def _encoder_counts(self) -> int:
        return self._raw_counts() - self._zero_counts

    def _true_angle_rad(self, encoder_angle_rad: float) -> float:
        """The pendulum angle at which the encoder reads ``encoder_angle_rad`` now."""
        zero_rad = self._zero_counts * 2.0 * math.pi / self.config.counts_per_turn
        return encoder_angle_rad + zero_rad - self.params.angle_offset_rad

    def _status(self) -> Status:
        status = Status.SIMULATED
        if self.clamped:
            status |= Status.CLAMPED
        if self.telemetry_rate_hz:
            status |= Status.TELEMETRY_ON
        if not self.faults:
            status |= Status.DRIVE_ENABLED
        if self.held:
            status |= Status.HELD
        return status

    def _telemetry(self) -> Telemetry:
        x = self.state[2]
        if self.config.cart_position_noise_m > 0:
            x += self._rng.normal(0.0, self.config.cart_position_noise_m)
        return Telemetry(
            device_time_us=int(round(self.time_s * 1e6)),
            encoder_counts=self._encoder_counts(),
            cart_position_m=float(x),
            cart_velocity_m_s=float(self.state[3]),
            commanded_velocity_m_s=self.commanded_velocity_m_s if not (self.faults or self.clamped) else 0.0,
            status=self._status(),
            faults=self.faults,
        )

    # -- commands ------------------------------------------------------------------
    def _ack(self, seq: int, message) -> None:
        self._send(Ack(acked_seq=seq, acked_type=int(codec.TYPE_OF[type(message)])))

    def _nack(self, seq: int, message, reason: NackReason) -> None:
        self._send(Nack(acked_seq=seq, acked_type=int(codec.TYPE_OF[type(message)]), reason=reason))

    def _handle(self, seq: int, message) -> None:
        self.frames_handled += 1
        now = self.time_s
        kind = type(message)
        if codec.TYPE_OF[kind] not in codec.COMMAND_TYPES:  # a device-to-host message sent to the device
            self._send(Nack(acked_seq=seq, acked_type=int(codec.TYPE_OF[kind]), reason=NackReason.UNKNOWN_TYPE))
            return
        if kind is Hello:
            self._watchdog_armed = False
            self._send(
                HelloReply(
                    protocol_version=self.protocol_version,
                    firmware_id=self.config.firmware_id,
                    counts_per_turn=self.config.counts_per_turn,
                    travel_min_m=self.config.travel_min_m,
                    travel_max_m=self.config.travel_max_m,
                    max_velocity_m_s=self.config.max_velocity_m_s,
                    telemetry_rates_hz=tuple(self.config.telemetry_rates_hz),
                    watchdog_s=self.config.watchdog_s,
                )
            )
            return
        self._watchdog_armed = True
        self._last_command_s = now
        if kind is SetVelocity:
            velocity = message.velocity_m_s
            if self.faults:
                self.commanded_velocity_m_s = 0.0
                self._nack(seq, message, NackReason.FAULTED)
            elif not abs(velocity) <= self.config.max_velocity_m_s:
                self.commanded_velocity_m_s = 0.0
                self._nack(seq, message, NackReason.OUT_OF_RANGE)
            elif self._beyond_limit_outwards(velocity):
                self.commanded_velocity_m_s = 0.0
                self._nack(seq, message, NackReason.OUT_OF_RANGE)
            else:
                self.commanded_velocity_m_s = velocity
            return
        if kind is Ping:
            self._ack(seq, message)
        elif kind is Clamp:
            self.clamped = bool(message.clamped)
            self.commanded_velocity_m_s = 0.0
            if self.clamped:
                self.state[3] = 0.0
            else:
                self.held = False
            self._ack(seq, message)
        elif kind is StartTelemetry:
            if message.rate_hz not in self.config.telemetry_rates_hz:
                self._nack(seq, message, NackReason.OUT_OF_RANGE)
            else:
                self.telemetry_rate_hz = message.rate_hz
                self._ack(seq, message)
        elif kind is StopTelemetry:
            self.telemetry_rate_hz = 0
            self._ack(seq, message)
        elif kind is ZeroEncoder:
            self._zero_counts += self._encoder_counts()
            self._ack(seq, message)
        elif kind is ClearFaults:
            cause = Fault.NONE
            if self.estop_pressed:
                cause |= Fault.ESTOP
            if self.encoder_in_error:
                cause |= Fault.ENCODER
            self.faults &= cause
            if self.faults:
                self._nack(seq, message, NackReason.CAUSE_PRESENT)
            else:
                self._ack(seq, message)
        elif kind is EStop:
            self._estop()
            self._ack(seq, message)
        elif kind is SimHold:
            # the angle is in the encoder frame as it reads now; the hand holds that
            # physical angle (a later ZeroEncoder changes the reading, not the hand)
            self.held = True
            self.hold_angle_rad = self._true_angle_rad(float(message.angle_rad))
            self._ack(seq, message)
        elif kind is SimRelease:
            self.held = False
            self._ack(seq, message)
        elif kind is SimFault:
            value = float(message.value)
            if value < 0 and message.kind in DURATION_FAULTS:
                self._nack(seq, message, NackReason.OUT_OF_RANGE)
                return
            self._ack(seq, message)
            self._inject(message.kind, value)

    def _nack_undecodable(self, error) -> None:
        """A CRC-valid frame that is not a valid command: answered with Nack, per PROTOCOL.md 5.1.

        A type code that is not a command is UNKNOWN_TYPE whatever its length or fields.
        """
        if error.seq is None or error.msg_type is None:
            return
        reason = error.nack_reason if error.msg_type in codec.COMMAND_TYPES else NackReason.UNKNOWN_TYPE
        self._send(Nack(acked_seq=error.seq, acked_type=error.msg_type, reason=reason))

    def _beyond_limit_outwards(self, velocity: float) -> bool:
        x = self.state[2]
        return (x <= self.config.travel_min_m and velocity < 0) or (x >= self.config.travel_max_m and velocity > 0)

    def _inject(self, kind: SimFaultKind, value: float) -> None:
        now = self.time_s
        until = math.inf if value == 0 else now + value
        if kind == SimFaultKind.LINK_DOWN:
            self._link_down_until = until
        elif kind == SimFaultKind.ENCODER_STUCK:
            self._stuck_raw_counts = self._raw_counts()
            self._encoder_stuck_until = until
        elif kind == SimFaultKind.PUSH:
            self.state[1] += value if value else self.config.push_rad_s
            self.state[plant.STUCK] = 0.0
        elif kind == SimFaultKind.ESTOP_BUTTON:
            self.estop_button_until_s = until
        elif kind == SimFaultKind.ENCODER_ERROR:
            self.encoder_error_until_s = until
