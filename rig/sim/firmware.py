"""The simulated rig's device logic: the state machine of PROTOCOL.md section 5, in Python.

A firmware sits on a board (`rig.sim.board.SimulatedBoard`) and sees it only through the
HAL of firmware/src/rig_hal.h, in the wire's integers: inputs it reads (``now_us``,
``sensor_time_us``, ``encoder_raw_counts``, ``position_um``, ``velocity_um_s``,
``encoder_in_error``, ``estop_pressed``, ``end_switch_min``/``end_switch_max``,
``drive_ready``, ``held``) and outputs it calls (``set_drive_velocity``,
``set_quick_stop``, ``set_clamp``, ``set_drive_enable``, ``transmit``, ``sim_command``);
an output that returns False failed (rig_hal.h's status), anything else succeeded. The
board calls `Firmware.receive` with the bytes that arrive and `Firmware.poll` once per
physics step.

`PythonFirmware` is the C core's state machine (firmware/src/rig_device.c, simulator
build) written in Python, check for check and in the same order, so that the two give
the same frames from the same bytes and clock (tests/sim/test_conformance.py holds them
to it); `rig.sim.cfirmware.CFirmware` runs the C core itself. Nothing here models the
plant, the sensors, the operator or the link: those are the board's. The balance loop on
the device (PROTOCOL.md 5.10, Feature.CONTROLLER when the configuration offers loop
rates) is `rig.sim.loop.DeviceLoop`, rig_loop.c in Python; it ticks at the grid points
of the loaded rate on the board's clock, so on the simulated board the plant's steps are
the tick's source. A configuration without loop rates answers its commands
Nack(UNSUPPORTED).

Failure modes: `FirmwareConfig.from_sim` raises ValueError for a configuration the wire
cannot announce (a watchdog that is not whole milliseconds, a rate whose period is not
whole microseconds, more than 8 rates, a firmware id that is not 16 ASCII characters);
nothing else raises: bad bytes are counted and answered as the spec says.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from firmware_protocol import codec
from firmware_protocol.messages import (
    PROTOCOL_VERSION,
    Ack,
    ArmMode,
    Capabilities,
    Diagnostics,
    DisarmMode,
    Fault,
    Feature,
    HelloReply,
    LoopFlag,
    LoopPhase,
    LoopReport,
    LoopStop,
    MessageType,
    Nack,
    NackReason,
    ResetCause,
    SimFaultKind,
    Status,
    Telemetry,
)
from rig.configuration import SimConfig
from rig.sim import loop as fixed
from rig.sim.loop import DeviceLoop, f32_bits

US_PER_S = 1_000_000
STOP_HOLD_MS = 200
"""rig_device_config.stop_hold_ms of the simulated rig: how long the quick stop acts with
the drive still enabled when the drive stops being engaged (PROTOCOL.md 5.8)."""
SAMPLE_WINDOW_US = 50
"""rig_device_config.sample_window_us: a sample read later than this after its grid point
counts in Diagnostics' late_samples (never on the simulated board, which reads on the grid)."""
SIM_FEATURES = (
    Feature.CART_VELOCITY | Feature.DRIVE_ENABLE | Feature.DRIVE_READY | Feature.ESTOP_INPUT
    | Feature.ENCODER_ERROR_INPUT | Feature.CLAMP
)
"""What the simulated board has (Capabilities; the core adds Feature.SIMULATED): a
drive that measures its velocity, an enable output and a ready input, the e-stop button
and the encoder's error line (SimFault), the clamp; no end switches (the rail's ends are
the travel limits), no MCU watchdog, no balance loop."""

COUNTER_NAMES = (
    "frames_ok", "crc_errors", "cobs_errors", "oversized", "too_short", "bytes_discarded", "resyncs",
    "messages_ok", "unknown_type", "bad_length", "bad_value", "sequence_gaps", "sequence_restarts",
)
"""The device receiver's counters (PROTOCOL.md 7.1), in rig_counters' order."""

_ANSWER_NONE = -1
_TYPE_OF = {cls: int(code) for cls, code in codec.TYPE_OF.items()}
_COMMANDS = frozenset(int(code) for code in codec.COMMAND_TYPES)
_SIM_COMMANDS = frozenset(int(code) for code in codec.SIM_TYPES)
_CONTROLLER_COMMANDS = frozenset(int(code) for code in codec.CONTROLLER_TYPES)
_FAULTS_WITH_CAUSE = Fault.ESTOP | Fault.ENCODER | Fault.DRIVE_FAULT


def wrap_int32(value: int) -> int:
    """``value`` in int32 arithmetic that wraps, as the C core computes counts."""
    return ((value + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@dataclass(frozen=True)
class FirmwareConfig:
    """What the device announces and enforces, in the wire's integers (rig_device_config).

    features: the board's `Feature` flags (the simulator build adds SIMULATED, and
    CONTROLLER with loop rates). stop_hold_ms, sample_window_us, output_refresh_ms: the
    board settings of rig_device.h. loop_rates_hz, max_link_grace_ms: the balance loop's
    (none without rates).
    """

    firmware_id: str
    counts_per_turn: int
    travel_min_um: int
    travel_max_um: int
    max_velocity_um_s: int
    watchdog_ms: int
    rates_hz: tuple[int, ...]
    features: int = int(SIM_FEATURES)
    stop_hold_ms: int = STOP_HOLD_MS
    sample_window_us: int = SAMPLE_WINDOW_US
    output_refresh_ms: int = 0
    loop_rates_hz: tuple[int, ...] = ()
    max_link_grace_ms: int = 0

    @classmethod
    def from_sim(cls, config: SimConfig) -> "FirmwareConfig":
        """The firmware configuration of a simulated rig; ValueError if the wire cannot carry it."""
        watchdog_ms = round(config.watchdog_s * 1000)
        if abs(watchdog_ms - config.watchdog_s * 1000) > 1e-6 or not 1 <= watchdog_ms <= 0xFFFF:
            raise ValueError(f"watchdog_s {config.watchdog_s:g} is not a whole number of milliseconds from 1 to 65535 (the wire carries ms)")
        rates = tuple(int(r) for r in config.telemetry_rates_hz)
        if len(rates) > codec.MAX_TELEMETRY_RATES or any(r <= 0 or r > 0xFFFF or US_PER_S % r for r in rates):
            raise ValueError(
                f"telemetry_rates_hz {list(rates)}: at most {codec.MAX_TELEMETRY_RATES} rates, each dividing "
                "1,000,000 (a period of whole microseconds)"
            )
        fid = config.firmware_id
        if not fid.isascii() or "\x00" in fid or len(fid) > codec.FIRMWARE_ID_SIZE:
            raise ValueError(f"firmware_id {fid!r}: at most {codec.FIRMWARE_ID_SIZE} ASCII characters")
        travel_min_um, travel_max_um = round(config.travel_min_m * US_PER_S), round(config.travel_max_m * US_PER_S)
        max_velocity_um_s = round(config.max_velocity_m_s * US_PER_S)
        # limits no balance loop can run with (no velocity to command: a rig a test makes
        # to see the host refuse it) give a device without the loop, not one that fails
        loop = DeviceLoop.possible(int(config.counts_per_turn), travel_min_um, travel_max_um, max_velocity_um_s)
        return cls(
            firmware_id=fid,
            counts_per_turn=int(config.counts_per_turn),
            travel_min_um=travel_min_um,
            travel_max_um=travel_max_um,
            max_velocity_um_s=max_velocity_um_s,
            watchdog_ms=watchdog_ms,
            rates_hz=rates,
            loop_rates_hz=tuple(int(r) for r in config.loop_rates_hz) if loop else (),
            max_link_grace_ms=round(config.max_link_grace_s * 1000) if loop else 0,
        )


@dataclass(frozen=True)
class Observation:
    """A firmware's observable state (rig_device's observers): latched faults, the status
    bits a sample would carry now, the commanded velocity (um/s, 0 while faulted or
    clamped), the telemetry rate (0: off), the ZeroEncoder offset (counts), the seq of
    the next frame sent, the clamp, the drive-enable output, and the core's own
    Diagnostics counters (late samples, failed output writes, frames it could not send)."""

    faults: int
    status: int
    commanded_velocity_um_s: int
    telemetry_rate_hz: int
    encoder_zero: int
    tx_seq: int
    clamped: bool
    drive_enabled: bool = False
    late_samples: int = 0
    output_failures: int = 0
    tx_frames_dropped: int = 0
    loop: tuple = ()
    """The balance loop's state (`rig.sim.loop.DeviceLoop.equal_state`, the fields
    rig_device_state_equal compares) and the next tick's time; empty without a loop."""


class Firmware(ABC):
    """A device logic on a simulated board (see the module docstring)."""

    name: str
    """"python" or "c"."""

    @abstractmethod
    def receive(self, data: bytes) -> None:
        """Bytes that arrived now; every command they complete is handled and answered."""

    @abstractmethod
    def poll(self) -> None:
        """The periodic work at the board's present time (watchdog, inputs, travel, telemetry)."""

    @abstractmethod
    def observe(self) -> Observation:
        """The observable state now."""

    @abstractmethod
    def counters(self) -> dict[str, int]:
        """The receiver's counters by name (`COUNTER_NAMES`)."""


class PythonFirmware(Firmware):
    """rig_device.c's state machine (simulator build) in Python (see the module docstring)."""

    name = "python"

    def __init__(self, hal, config: FirmwareConfig):
        self.hal = hal
        self.config = config
        self.protocol_version = PROTOCOL_VERSION  # tests set another to check the host refuses it
        self._decoder = codec.MessageDecoder()
        self._watchdog_us = config.watchdog_ms * 1000
        self._stop_hold_us = config.stop_hold_ms * 1000
        self._refresh_us = config.output_refresh_ms * 1000
        self._rates = frozenset(config.rates_hz)
        self._loop_rates = frozenset(config.loop_rates_hz)
        self.features = int(config.features) | Feature.SIMULATED | (Feature.CONTROLLER if config.loop_rates_hz else 0)
        self.loop = None
        if config.loop_rates_hz:
            if not DeviceLoop.possible(config.counts_per_turn, config.travel_min_um, config.travel_max_um,
                                       config.max_velocity_um_s):
                raise ValueError(f"the device loop cannot run on a travel of {config.travel_min_um} to "
                                 f"{config.travel_max_um} um (it holds +-2 m)")
            self.loop = DeviceLoop(config.counts_per_turn, config.travel_min_um, config.travel_max_um,
                                   config.max_velocity_um_s, config.max_link_grace_ms)
        self.next_tick_us = 0
        self.ticked = False
        self.tick_reported = False
        self.report_due = False
        self.tick_reading = (0, 0, 0, 0)  # time_us, raw counts, position um, velocity um/s
        # the board's part of Diagnostics (rig_sim.c reports the same)
        self.reset_cause = ResetCause.POWER_ON
        # rig_device_state, power-up (PROTOCOL.md 5.9)
        self.tx_seq = 0
        self.faults = 0
        self.clamped = False
        self.watchdog_armed = False
        self.inside_travel = True
        self.estop_was_pressed = False
        self.requested_velocity_um_s = 0
        self.encoder_zero = 0
        self.telemetry_rate_hz = 0
        self.telemetry_period_us = 0
        self.next_sample_us = 0
        self.last_command_us = 0
        self.engaged = False
        self.release_until_us = 0
        self.output_pending = False
        self.last_refresh_us = 0
        self.late_samples = 0
        self.output_failures = 0
        self.tx_frames_dropped = 0
        self._out_velocity_um_s = 0
        self._out_quick_stop = False
        self._out_clamp = False
        self._out_enable = False
        self._apply_outputs(force=True)

    # -- observers -------------------------------------------------------------------
    def observe(self) -> Observation:
        loop = () if self.loop is None else (*self.loop.equal_state(), self.next_tick_us, self.report_due)
        return Observation(self.faults, self.status(), self.effective_velocity_um_s(), self.telemetry_rate_hz,
                           self.encoder_zero, self.tx_seq, self.clamped, self._out_enable, self.late_samples,
                           self.output_failures, self.tx_frames_dropped, loop)

    def loop_running(self) -> bool:
        return self.loop is not None and self.loop.phase != LoopPhase.IDLE

    def counters(self) -> dict[str, int]:
        return self._decoder.counters.as_dict()

    def effective_velocity_um_s(self) -> int:
        if self.faults or self.clamped:
            return 0
        return self.loop.applied_um_s if self.loop_running() else self.requested_velocity_um_s

    def status(self) -> int:
        status = Status.SIMULATED
        if self.features & Feature.STAND_IN:
            status |= Status.STAND_IN
        if self.clamped:
            status |= Status.CLAMPED
        if self.telemetry_rate_hz:
            status |= Status.TELEMETRY_ON
        if self._out_enable:
            status |= Status.DRIVE_ENABLED
        if self.hal.drive_ready:
            status |= Status.DRIVE_READY
        if self.loop_running():
            status |= Status.LOOP_RUNNING
        if self.hal.held:
            status |= Status.HELD
        return int(status)

    # -- outputs (PROTOCOL.md 5.8) -------------------------------------------------------
    def _write(self, setter, value) -> bool:
        """One output write; a failure is counted (the caller latches DRIVE_FAULT)."""
        if setter(value) is False:
            self.output_failures += 1
            return False
        return True

    def _output_pass(self, force: bool) -> bool:
        """Write what changed, the safe side first; False if a write failed."""
        hal = self.hal
        now = hal.now_us
        engaged = self.watchdog_armed and self.faults == 0
        if self.engaged and not engaged:
            self.release_until_us = now + self._stop_hold_us
        self.engaged = engaged
        releasing = not engaged and now < self.release_until_us
        enable = not (self.faults & Fault.DRIVE_FAULT) and (engaged or releasing)
        quick_stop = self.faults != 0 or releasing
        velocity = self.effective_velocity_um_s()
        if self._refresh_us and now - self.last_refresh_us >= self._refresh_us:
            self.last_refresh_us = now
            force = True
        ok = True
        if not enable and (force or self._out_enable):
            if self._write(hal.set_drive_enable, False):
                self._out_enable = False
            else:
                ok = False
        if quick_stop and (force or not self._out_quick_stop):
            if self._write(hal.set_quick_stop, True):
                self._out_quick_stop = True
            else:
                ok = False
        if force or self.clamped != self._out_clamp:
            if self._write(hal.set_clamp, self.clamped):
                self._out_clamp = self.clamped
            else:
                ok = False
        if not quick_stop and (force or self._out_quick_stop):
            if self._write(hal.set_quick_stop, False):
                self._out_quick_stop = False
            else:
                ok = False
        if force or velocity != self._out_velocity_um_s:
            if self._write(hal.set_drive_velocity, velocity):
                self._out_velocity_um_s = velocity
            else:
                ok = False
        if enable and (force or not self._out_enable):
            if self._write(hal.set_drive_enable, True):
                self._out_enable = True
            else:
                ok = False
        return ok

    def _apply_outputs(self, force: bool = False) -> None:
        """Tell the HAL what changed. A failed write latches DRIVE_FAULT, and the outputs are
        written once more at once (enable off, quick stop on); what still fails is retried
        at the next poll."""
        ok = self._output_pass(force)
        if not ok:
            self.latch(Fault.DRIVE_FAULT)
            ok = self._output_pass(force)
        self.output_pending = not ok

    def _send(self, message) -> None:
        frame = codec.encode(message, self.tx_seq)
        self.tx_seq = (self.tx_seq + 1) & 0xFFFF
        if self.hal.transmit(frame) is False:
            self.tx_frames_dropped += 1

    def _answer(self, seq: int, msg_type: int, reason: int) -> None:
        if reason == 0:
            self._send(Ack(acked_seq=seq, acked_type=msg_type))
        else:
            self._send(Nack(acked_seq=seq, acked_type=msg_type, reason=NackReason(reason)))

    def _send_hello_reply(self) -> None:
        c = self.config
        self._send(
            HelloReply(
                protocol_version=self.protocol_version,
                firmware_id=c.firmware_id,
                counts_per_turn=c.counts_per_turn,
                travel_min_m=c.travel_min_um / US_PER_S,
                travel_max_m=c.travel_max_um / US_PER_S,
                max_velocity_m_s=c.max_velocity_um_s / US_PER_S,
                telemetry_rates_hz=c.rates_hz,
                watchdog_s=c.watchdog_ms / 1000,
            )
        )

    def _send_diagnostics(self, seq: int) -> None:
        c = self._decoder.counters
        self._send(
            Diagnostics(
                acked_seq=seq,
                reset_cause=self.reset_cause,
                rx_frame_errors=(c.oversized + c.cobs_errors + c.too_short + c.crc_errors) & 0xFFFFFFFF,
                tx_frames_dropped=self.tx_frames_dropped & 0xFFFFFFFF,
                late_samples=self.late_samples & 0xFFFFFFFF,
                output_failures=self.output_failures & 0xFFFFFFFF,
            )
        )

    # -- state -----------------------------------------------------------------------
    def latch(self, fault: int) -> None:
        """Latch ``fault``: the quick stop follows in the outputs; no motion after it is
        cleared. A running balance loop stops with it (LoopStop.FAULT)."""
        self.faults |= int(fault)
        self.requested_velocity_um_s = 0
        if self.loop_running():
            self._stop_loop(LoopStop.FAULT)

    def _stop_loop(self, reason: int) -> None:
        """The loop stops: velocity zero; its own stops latch LOOP_STOPPED, a lost link
        WATCHDOG; one LoopReport is owed."""
        self.loop.stop(reason)
        self.report_due = True
        self.requested_velocity_um_s = 0
        if reason in _LOOP_STOPPED_BY_ITSELF:
            self.latch(Fault.LOOP_STOPPED)
        elif reason == LoopStop.LINK_LOST:
            self.latch(Fault.WATCHDOG)
            self.watchdog_armed = False

    def _estop(self) -> None:
        """EStop, by command or by the button's press: quick stop, clamp, ESTOP latched."""
        self.latch(Fault.ESTOP)
        self.clamped = True

    def _at_min(self, x_um: int) -> bool:
        return x_um <= self.config.travel_min_um or self.hal.end_switch_min

    def _at_max(self, x_um: int) -> bool:
        return x_um >= self.config.travel_max_um or self.hal.end_switch_max

    # -- commands (PROTOCOL.md 5.1-5.7) -----------------------------------------------
    def _set_velocity(self, v: int) -> int:
        if self.faults:
            self.requested_velocity_um_s = 0
            return NackReason.FAULTED
        if self.loop_running():
            return NackReason.BUSY
        vmax = self.config.max_velocity_um_s
        if v > vmax or v < -vmax:
            self.requested_velocity_um_s = 0
            return NackReason.OUT_OF_RANGE
        x = self.hal.position_um
        if (v < 0 and self._at_min(x)) or (v > 0 and self._at_max(x)):
            self.requested_velocity_um_s = 0
            return NackReason.OUT_OF_RANGE
        self.requested_velocity_um_s = v
        return 0

    def _start_telemetry(self, rate_hz: int, now: int) -> int:
        if rate_hz not in self._rates:
            return NackReason.OUT_OF_RANGE
        if rate_hz != self.telemetry_rate_hz:
            self.telemetry_rate_hz = rate_hz
            self.telemetry_period_us = US_PER_S // rate_hz
            # the first grid point of the new rate after now (PROTOCOL.md 5.7)
            self.next_sample_us = (now // self.telemetry_period_us + 1) * self.telemetry_period_us
        return 0

    def _clear_faults(self) -> int:
        hal = self.hal
        cause = 0
        if hal.estop_pressed:
            cause |= Fault.ESTOP
        if hal.encoder_in_error:
            cause |= Fault.ENCODER
        if not hal.drive_ready or self.output_pending:
            cause |= Fault.DRIVE_FAULT
        self.faults &= int(cause)
        return NackReason.CAUSE_PRESENT if self.faults else 0

    def _carry_out(self, code: int, message, now: int) -> int:
        """A valid command other than Hello and the simulator's: the answer (0 Ack, a
        NackReason, or _ANSWER_NONE)."""
        if code == MessageType.SET_VELOCITY:
            reason = self._set_velocity(round(message.velocity_m_s * US_PER_S))
            return reason if reason else _ANSWER_NONE  # an accepted SetVelocity is not answered
        if code == MessageType.CLAMP:
            if self.loop_running():
                if not message.clamped:
                    return NackReason.BUSY
                self._stop_loop(LoopStop.CLAMP)
            self.clamped = bool(message.clamped)
            self.requested_velocity_um_s = 0
            if not self.clamped:
                # every Clamp(false) ends a SimHold, clamped before or not (PROTOCOL.md 4)
                self.hal.sim_command(MessageType.CLAMP, 0, 0, self.encoder_zero)
            return 0
        if code == MessageType.START_TELEMETRY:
            return self._start_telemetry(int(message.rate_hz), now)
        if code == MessageType.STOP_TELEMETRY:
            self.telemetry_rate_hz = 0
            return 0
        if code == MessageType.ZERO_ENCODER:
            if self.loop_running():
                return NackReason.BUSY
            self.encoder_zero = self.hal.encoder_raw_counts
            if self.loop is not None:
                self.loop.tracked = 0
            return 0
        if code == MessageType.CLEAR_FAULTS:
            return self._clear_faults()
        if code == MessageType.ESTOP:
            self._estop()
            return 0
        return 0  # Ping

    def _carry_out_sim(self, seq: int, code: int, message) -> None:
        """SimHold, SimRelease, SimFault: checked, acked, then handed to the simulator
        (after the Ack: a LINK_DOWN starts once its Ack is on its way)."""
        a = b = 0
        if code == MessageType.SIM_HOLD:
            a = round(message.angle_rad * US_PER_S)
        elif code == MessageType.SIM_FAULT:
            a = int(message.kind)
            b = round(message.value * US_PER_S)
            if a != SimFaultKind.PUSH and b < 0:
                self._answer(seq, code, NackReason.OUT_OF_RANGE)  # a negative duration
                return
        self._answer(seq, code, 0)
        self.hal.sim_command(code, a, b, self.encoder_zero)

    # -- the balance loop (PROTOCOL.md 5.10) ------------------------------------------------
    def _loop_loaded(self) -> bool:
        loop = self.loop
        both = fixed.LOADED_GAIN | fixed.LOADED_LIMITS
        return loop is not None and loop.loaded & both == both

    def _load_gain(self, message, now: int) -> int:
        loop = self.loop
        rate = int(message.rate_hz)
        if rate not in self._loop_rates:
            return NackReason.OUT_OF_RANGE
        if self.loop_running() and rate != loop.rate_hz:
            return NackReason.BUSY  # new gains while running, yes (from the next tick); a new rate, no
        reason = loop.load_gain([f32_bits(g) for g in message.gain])
        if reason == 0 and rate != loop.rate_hz:
            loop.rate_hz = rate
            loop.period_us = US_PER_S // rate
            loop.tracked = 0
            self.next_tick_us = (now // loop.period_us + 1) * loop.period_us
        return reason

    def _arm(self, mode: int) -> int:
        loop = self.loop
        if self.loop_running():
            return 0  # nothing changes
        needed = fixed.LOADED_GAIN | fixed.LOADED_ROWS | fixed.LOADED_LIMITS | (
            fixed.LOADED_SWING_UP if mode == ArmMode.SWING_UP else 0)
        if loop.loaded & needed != needed or loop.tracked < 2:
            return NackReason.INCOMPLETE
        if self.faults:
            return NackReason.FAULTED
        hal = self.hal
        x = hal.position_um
        inp = loop.measure(wrap_int32(hal.encoder_raw_counts - self.encoder_zero), x, hal.velocity_um_s)
        if (self.clamped or x < loop.low_um or x > loop.high_um
                or (mode == ArmMode.BALANCE and abs(inp.alpha) > loop.angle_limit_q)):
            return NackReason.OUT_OF_RANGE
        loop.start(mode, self.effective_velocity_um_s())
        return 0

    def _disarm(self, mode: int) -> int:
        loop = self.loop
        if mode == DisarmMode.LET_DOWN:
            needed = fixed.LOADED_SWING_UP | fixed.LOADED_LET_DOWN
            if loop.loaded & needed != needed:
                return NackReason.INCOMPLETE
            if loop.phase in (LoopPhase.BALANCING, LoopPhase.SWINGING):
                loop.let_down()
                self.report_due = True
            return 0
        if self.loop_running():
            self._stop_loop(LoopStop.DISARM)
        return 0

    def _carry_out_loop(self, code: int, m, now: int) -> int:
        """A valid controller command on a device with the loop: the answer (0 or a NackReason)."""
        loop = self.loop
        running = self.loop_running()
        if code == MessageType.LOAD_GAIN:
            return self._load_gain(m, now)
        if code == MessageType.LOAD_ESTIMATOR:
            if running:
                return NackReason.BUSY
            return loop.load_estimator(m.row, [f32_bits(v) for v in m.transition], f32_bits(m.input_gain),
                                       [f32_bits(v) for v in m.correction])
        if code == MessageType.LOAD_LIMITS:
            if running:
                return NackReason.BUSY
            return loop.load_limits(round(m.setpoint_m * US_PER_S), round(m.angle_limit_rad * US_PER_S),
                                    round(m.travel_margin_m * US_PER_S), round(m.velocity_clip_m_s * US_PER_S),
                                    round(m.innovation_limit_rad * US_PER_S), round(m.link_grace_s * 1000),
                                    int(m.encoder_sign), f32_bits(m.tracking_gain))
        if code == MessageType.LOAD_SWING_UP:
            return loop.load_swing_up([f32_bits(getattr(m, name)) for name in codec.SWING_UP_F32],
                                      round(m.timeout_s * 1000), int(m.max_attempts))
        if code == MessageType.LOAD_LET_DOWN:
            return loop.load_let_down([f32_bits(getattr(m, name)) for name in codec.LET_DOWN_F32],
                                      round(m.timeout_s * 1000), round(m.settle_s * 1000))
        if code == MessageType.ARM:
            return self._arm(int(m.mode))
        return self._disarm(int(m.mode))

    def _send_loop_report(self) -> None:
        tick, applied, x, xd, a, ad, overruns, phase, flags, attempt, stop = self.loop.report_fields()
        self._send(LoopReport(
            device_time_us=self.tick_reading[0], tick=tick, applied_velocity_m_s=applied / US_PER_S, x_m=x / US_PER_S,
            x_dot_m_s=xd / US_PER_S, alpha_rad=a / US_PER_S, alpha_dot_rad_s=ad / US_PER_S, overruns=overruns,
            phase=LoopPhase(phase), flags=LoopFlag(flags), attempt=attempt, stop_reason=LoopStop(stop),
        ))
        self.report_due = False

    def _check_watchdog(self, now: int) -> None:
        """The watchdog (PROTOCOL.md 5.3): a trip, or while the loop runs its link grace."""
        loop = self.loop
        expired = self.watchdog_armed and now - self.last_command_us > self._watchdog_us
        if not self.loop_running():
            if expired:
                self.latch(Fault.WATCHDOG)
                self.watchdog_armed = False
            return
        if not expired:
            loop.flags &= ~LoopFlag.GRACE  # a command came: the link is back
            return
        if loop.flags & LoopFlag.LINK_LOST:
            return  # letting down on its own: the let-down ends the session
        loop.flags |= LoopFlag.GRACE
        if now - self.last_command_us <= self._watchdog_us + loop.link_grace_ms * 1000:
            return
        needed = fixed.LOADED_SWING_UP | fixed.LOADED_LET_DOWN
        if loop.loaded & needed == needed and loop.phase != LoopPhase.LETTING_DOWN:
            loop.flags |= LoopFlag.LINK_LOST  # the grace is over: a controlled stop
            loop.let_down()
            self.report_due = True
        elif loop.phase == LoopPhase.LETTING_DOWN and loop.loaded & needed == needed:
            loop.flags |= LoopFlag.LINK_LOST
        else:
            self._stop_loop(LoopStop.LINK_LOST)

    def _tick(self, now: int) -> None:
        """One tick at the grid point due: apply, read, track, supervise, estimate, compute."""
        loop = self.loop
        period = loop.period_us
        late = now - self.next_tick_us
        spans = 1
        if late >= period:
            missed = late // period
            spans = fixed.MAX_MISSED + 1 if missed >= fixed.MAX_MISSED else missed + 1
            self.next_tick_us += missed * period
        self.next_tick_us += period
        running = self.loop_running()
        hal = self.hal
        if running:
            loop.applied_um_s = fixed.um_s(loop.u1)
            self._apply_outputs()
        raw, x, v = hal.encoder_raw_counts, hal.position_um, hal.velocity_um_s
        self.tick_reading = (hal.sensor_time_us, raw, x, v)
        self.ticked = True
        inp = loop.measure(wrap_int32(raw - self.encoder_zero), x, v)
        loop.track(inp, spans)
        if not running:
            return
        self.tick_reported = True
        missed = spans - 1
        loop.tick += spans
        loop.overruns = min(loop.overruns + missed, 0xFFFF)
        loop.missed_in_a_row = 0 if missed == 0 else loop.missed_in_a_row + missed
        changed = False
        if self.faults:
            stop = LoopStop.FAULT
        elif loop.missed_in_a_row >= fixed.MAX_MISSED:
            stop = LoopStop.OVERRUN
        elif x < loop.low_um or x > loop.high_um:
            stop = LoopStop.TRAVEL
        else:
            stop, changed = loop.step(inp, spans, self._at_min(x), self._at_max(x))
        if stop != LoopStop.NONE:
            self._stop_loop(stop)
        elif changed:
            self.report_due = True

    def _arm_watchdog(self, now: int) -> None:
        self.watchdog_armed = True
        self.last_command_us = now

    def _handle(self, seq: int, message) -> None:
        code = _TYPE_OF[type(message)]
        if code not in _COMMANDS:  # a device-to-host message sent to the device
            self._answer(seq, code, NackReason.UNKNOWN_TYPE)
            return
        now = self.hal.now_us
        if code in _CONTROLLER_COMMANDS and self.loop is None:  # no balance loop here: known, not implemented
            self._arm_watchdog(now)
            self._answer(seq, code, NackReason.UNSUPPORTED)
            return
        if code == MessageType.HELLO:
            if self.loop_running():
                self._stop_loop(LoopStop.DISARM)
                self._send_loop_report()
            self.watchdog_armed = False
            self.requested_velocity_um_s = 0  # the session ends (PROTOCOL.md 5.3)
            self._send_hello_reply()
            return
        if code == MessageType.GET_CAPABILITIES:  # a query: the watchdog is left as it is
            loop_rates = self.config.loop_rates_hz
            self._send(Capabilities(acked_seq=seq, features=Feature(self.features),
                                    max_link_grace_s=self.config.max_link_grace_ms / 1000 if loop_rates else 0.0,
                                    loop_rates_hz=loop_rates))
            return
        if code == MessageType.GET_DIAGNOSTICS:
            self._send_diagnostics(seq)
            return
        self._arm_watchdog(now)
        if code in _SIM_COMMANDS:
            self._carry_out_sim(seq, code, message)
            return
        if code in _CONTROLLER_COMMANDS:
            reason = self._carry_out_loop(code, message, now)
        else:
            reason = self._carry_out(code, message, now)
        self._apply_outputs()  # the cart is stopped or clamped before the answer goes out
        if self.report_due:
            self._send_loop_report()  # the loop stopped, or began letting down: said before the answer
        if reason != _ANSWER_NONE:
            self._answer(seq, code, reason)

    def _handle_undecodable(self, error: codec.DecodeError) -> None:
        """A CRC-valid payload that is not a valid command (PROTOCOL.md 5.1)."""
        if error.seq is None or error.msg_type is None:
            return  # no header: no seq to answer with
        if error.msg_type not in _COMMANDS:
            self._answer(error.seq, error.msg_type, NackReason.UNKNOWN_TYPE)
        elif error.nack_reason == NackReason.BAD_LENGTH:
            self._answer(error.seq, error.msg_type, NackReason.BAD_LENGTH)
        elif error.msg_type in _CONTROLLER_COMMANDS and self.loop is None:  # step 4 before step 5: fields not looked at
            self._arm_watchdog(self.hal.now_us)
            self._answer(error.seq, error.msg_type, NackReason.UNSUPPORTED)
        else:
            self._answer(error.seq, error.msg_type, NackReason.OUT_OF_RANGE)

    # -- entry points ------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        for item in self._decoder.feed_items(data):
            if type(item) is tuple:
                self._handle(*item)
            else:
                self._handle_undecodable(item)
            self._apply_outputs()

    def poll(self) -> None:
        hal = self.hal
        now = hal.now_us
        self.ticked = self.tick_reported = False
        self._check_watchdog(now)
        # the press acts like EStop; while held, ClearFaults keeps ESTOP (the cause check)
        pressed = hal.estop_pressed
        if pressed and not self.estop_was_pressed:
            self._estop()
        self.estop_was_pressed = pressed
        if hal.encoder_in_error:
            self.latch(Fault.ENCODER)
        if not hal.drive_ready:
            self.latch(Fault.DRIVE_FAULT)
        x = hal.position_um
        at_limit = self._at_min(x) or self._at_max(x)
        if at_limit and self.inside_travel:
            self.latch(Fault.TRAVEL_LIMIT)
        self.inside_travel = not at_limit
        if self._loop_loaded() and now >= self.next_tick_us:
            self._tick(now)
        self._apply_outputs(force=self.output_pending)
        if self.telemetry_rate_hz and now >= self.next_sample_us:
            if self.ticked:
                read_us, raw, position, velocity = self.tick_reading
            else:
                read_us, raw, position, velocity = hal.sensor_time_us, hal.encoder_raw_counts, hal.position_um, hal.velocity_um_s
            if abs(read_us - self.next_sample_us) > self.config.sample_window_us:
                self.late_samples += 1  # read off its grid point (PROTOCOL.md 5.7)
            self._send_telemetry(read_us, raw, position, velocity)
            if self.tick_reported:
                self._send_loop_report()  # the tick whose sensors the sample carries
            # the next grid point after the reading (or now, if the HAL latched it earlier):
            # missed ones are skipped, never caught up (5.7)
            period = self.telemetry_period_us
            self.next_sample_us = (max(read_us, now) // period + 1) * period
        if self.report_due:
            self._send_loop_report()

    def _send_telemetry(self, read_us: int, raw: int, position_um: int, velocity_um_s: int) -> None:
        self._send(
            Telemetry(
                device_time_us=read_us,
                encoder_counts=wrap_int32(raw - self.encoder_zero),
                cart_position_m=position_um / US_PER_S,
                cart_velocity_m_s=None if velocity_um_s == codec.VELOCITY_NONE else velocity_um_s / US_PER_S,
                commanded_velocity_m_s=self.effective_velocity_um_s() / US_PER_S,
                status=self.status(),
                faults=self.faults,
            )
        )


_LOOP_STOPPED_BY_ITSELF = frozenset({LoopStop.ANGLE, LoopStop.TRAVEL, LoopStop.ESTIMATOR, LoopStop.OVERRUN,
                                     LoopStop.NOT_CAUGHT, LoopStop.ENERGY})
"""The loop's own stops, which latch Fault.LOOP_STOPPED (a quick stop)."""
