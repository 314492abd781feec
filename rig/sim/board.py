"""The simulated rig around its firmware: plant, sensors, operator, link and injected faults.

`SimulatedBoard` is what a board is to the firmware, in simulation: the physics of
`rig.plant` (the one plant model) at ``physics_rate_hz`` with the event-located
integrator of `rig.plant.step`, the sensors (encoder quantisation and noise, cart
position noise), the drive's quick stop and the clamp, the rail's end stops, the
operator's hand (SimHold / SimRelease), the link (latency, LINK_DOWN), and the inputs a
real board has and a simulation must stand in for (the e-stop button, the encoder's
error line, the drive's ready line). Its device logic is a `rig.sim.firmware.Firmware` (the Python one, or the C
core through ctypes: `rig.sim.device`), which sees the board only through the HAL of
firmware/src/rig_hal.h in the wire's integers. Everything that is not firmware logic is
here, once, for both.

It is a byte-in, byte-out device on a clock it is told about: `receive` takes bytes from
the host with their departure time, `advance_to` integrates the physics and runs the
firmware (arrived bytes, then a poll, at every physics step) up to a time, and
`take_output` hands over the bytes due on the wire by then. It has no clock or I/O of its
own, so the same object serves the real-time pty server (`rig.sim.pty_server`) and the
in-process lockstep link (`rig.sim.inprocess`).

The sensors are sampled once per physics step (noise drawn per step, whatever the
firmware reads), so both firmwares see the same readings from the same seed; the
drive's measured velocity follows a quick stop or clamp at once.

Failure modes: ValueError for a configuration it cannot simulate (a physics step that is
not whole microseconds, a telemetry rate that does not divide the physics rate, and what
`rig.sim.firmware.FirmwareConfig.from_sim` refuses; `rig.configuration.SimConfig` refuses
them first, naming the key, with a plant the integrator cannot follow). While running,
bad frames are counted and dropped by the firmware, as real firmware does; a plant whose
state stops being finite all the same (`SimulationDiverged`, raised once by
`advance_to`) halts the board: from then on it runs no physics and no firmware and sends
nothing, like a device whose power was cut, so a host sees its link go silent.
"""

from __future__ import annotations

import heapq
import math
from typing import Callable

import numpy as np

from firmware_protocol.messages import MessageType, SimFaultKind
from rig import plant
from rig.configuration import SimConfig
from rig.errors import ModelError
from rig.sim.firmware import Firmware, FirmwareConfig, wrap_int32

DURATION_FAULTS = frozenset(
    {SimFaultKind.LINK_DOWN, SimFaultKind.ENCODER_STUCK, SimFaultKind.ESTOP_BUTTON, SimFaultKind.ENCODER_ERROR,
     SimFaultKind.DRIVE_FAULT}
)
"""SimFault kinds whose value is a duration in seconds (0 = until power-off, negative: refused)."""

_NOISE_BLOCK = 4096


class SimulationDiverged(ModelError):
    """The simulated plant's state is no longer finite: the board has halted (module docstring)."""


class SimulatedBoard:
    """The simulator's half of a simulated device (see the module docstring).

    ``firmware`` builds the device logic: ``firmware(board, firmware_config)``.
    """

    end_switch_min = False
    end_switch_max = False
    """The simulated rail has no end switches: its ends are the travel limits."""

    def __init__(self, config: SimConfig, firmware: Callable[["SimulatedBoard", FirmwareConfig], Firmware]):
        self.config = config
        rate = config.physics_rate_hz
        for telemetry_rate in config.telemetry_rates_hz:
            if rate % telemetry_rate:
                raise ValueError(f"physics_rate_hz {rate} is not a multiple of telemetry rate {telemetry_rate} Hz")
        if 1_000_000 % rate:
            raise ValueError(f"physics_rate_hz {rate} does not divide 1,000,000: a physics step must be whole microseconds")
        firmware_config = FirmwareConfig.from_sim(config)
        self.params = config.plant.parameters()
        self._p = self.params.vector()
        self._rate = rate
        self._dt = 1.0 / rate
        self._step_us = 1_000_000 // rate
        self._travel_m = (float(config.travel_min_m), float(config.travel_max_m))
        self._rng = np.random.default_rng(config.seed)
        self._noise: list[float] = []
        self._noise_at = 0
        self._counts_per_rad = config.counts_per_turn / (2.0 * math.pi)
        self._tick = 0
        self._polled = False
        self.halted: SimulationDiverged | None = None
        """Why the board stopped (a plant that diverged), None while it runs."""
        self.now_us = 0
        self.time_s = 0.0
        """The device clock in seconds since power-up (a whole number of physics steps)."""
        # plant state [theta, omega, x, v, stuck], theta true (without sensor offset)
        self.state = np.array([config.start_angle_rad, 0.0, 0.0, 0.0, 0.0])
        # the drive and clamp as the firmware last set them
        self.drive_velocity_um_s = 0
        self._drive_velocity_m_s = 0.0
        self.quick_stop = False
        self.clamp = False
        self.drive_enabled = False  # a disabled drive holds the cart at rest, as the quick stop does
        # the operator
        self.held = False
        self.hold_angle_rad = config.hold_angle_rad
        # injected faults; times are device seconds (math.inf: until power-off)
        self._link_down_until = -1.0
        self._encoder_stuck_until = -1.0
        self._stuck_raw_counts = 0  # the frozen reading before the ZeroEncoder offset
        self.estop_button_until_s = -1.0
        self.encoder_error_until_s = -1.0
        self.drive_fault_until_s = -1.0
        # the link
        self._inbound: list[tuple[float, int, bytes]] = []  # (arrival time, order, bytes)
        self._order = 0
        self._outbound: list[tuple[float, bytes]] = []
        # Load the compiled plant now (about 1 s the first time in a process when numba's
        # just-in-time form is in use), not while a client waits for its handshake.
        plant.step(self.state.copy(), 0.0, self._dt, False, self._p)
        self._sense()
        self.firmware = firmware(self, firmware_config)

    # -- time ----------------------------------------------------------------------
    def _link_down(self) -> bool:
        return self._link_down_until == math.inf or self.time_s < self._link_down_until

    # -- HAL inputs (rig_hal.h), besides now_us, encoder_raw_counts, position_um, velocity_um_s
    @property
    def estop_pressed(self) -> bool:
        """The simulated e-stop button is pressed now."""
        return self.time_s < self.estop_button_until_s

    @property
    def encoder_in_error(self) -> bool:
        """The simulated encoder signals an error now."""
        return self.time_s < self.encoder_error_until_s

    @property
    def drive_ready(self) -> bool:
        """The simulated drive's ready input (false during SimFault DRIVE_FAULT)."""
        return not self.time_s < self.drive_fault_until_s

    @property
    def sensor_time_us(self) -> int:
        """When the sensors the firmware reads now were sampled: this physics step's time."""
        return self.now_us

    # -- HAL outputs -------------------------------------------------------------------
    def set_drive_velocity(self, velocity_um_s: int) -> None:
        """The velocity the drive follows through eq. (1)'s lag, um/s."""
        self.drive_velocity_um_s = velocity_um_s
        self._drive_velocity_m_s = velocity_um_s * 1e-6

    def set_quick_stop(self, stop: bool) -> None:
        """While on, the drive keeps the cart at rest (it stops within one physics step: at once)."""
        self.quick_stop = stop
        if stop:
            self._stop_cart()

    def set_clamp(self, clamped: bool) -> None:
        """The clamp holds the cart (at once) while engaged."""
        self.clamp = clamped
        if clamped:
            self._stop_cart()

    def set_drive_enable(self, enabled: bool) -> None:
        """The drive-enable line; while off the cart is held at rest (at once)."""
        self.drive_enabled = enabled
        if not enabled:
            self._stop_cart()

    def transmit(self, frame: bytes) -> None:
        """One frame onto the wire; lost while the link is down (its seq is used all the same)."""
        if self._link_down():
            return
        self._outbound.append((self.time_s + self.config.latency_s, frame))

    def sim_command(self, msg_type: int, a: int, b: int, encoder_zero: int) -> None:
        """Carry out a simulator command the firmware acked (rig_hal.h's sim_command):
        SimHold (a: encoder angle, urad), SimRelease, SimFault (a: kind, b: value in
        millionths), Clamp(false) (the operator lets go); ``encoder_zero`` is the
        firmware's ZeroEncoder offset in counts."""
        if msg_type == MessageType.SIM_HOLD:
            # the angle is in the encoder frame as it reads now; the hand holds that
            # physical angle (a later ZeroEncoder changes the reading, not the hand)
            zero_rad = encoder_zero / self._counts_per_rad
            self.held = True
            self.hold_angle_rad = a * 1e-6 + zero_rad - self.params.angle_offset_rad
        elif msg_type in (MessageType.SIM_RELEASE, MessageType.CLAMP):
            self.held = False
        elif msg_type == MessageType.SIM_FAULT:
            self._inject(SimFaultKind(a), b * 1e-6)

    def _inject(self, kind: SimFaultKind, value: float) -> None:
        until = math.inf if value == 0 else self.time_s + value
        if kind == SimFaultKind.LINK_DOWN:
            self._link_down_until = until
        elif kind == SimFaultKind.ENCODER_STUCK:
            self._stuck_raw_counts = self.encoder_raw_counts
            self._encoder_stuck_until = until
        elif kind == SimFaultKind.PUSH:
            self.state[1] += value if value else self.config.push_rad_s
            self.state[plant.STUCK] = 0.0
        elif kind == SimFaultKind.ESTOP_BUTTON:
            self.estop_button_until_s = until
        elif kind == SimFaultKind.ENCODER_ERROR:
            self.encoder_error_until_s = until
        elif kind == SimFaultKind.DRIVE_FAULT:
            self.drive_fault_until_s = until

    def hal_inputs(self) -> tuple[int, int, int, int, int]:
        """The inputs as rig_sim.h passes them: now_us, encoder counts, position um,
        velocity um/s, flags (encoder error 1, e-stop 2, end switches 4 and 8, held 16,
        drive not ready 32)."""
        flags = (
            (1 if self.encoder_in_error else 0)
            | (2 if self.estop_pressed else 0)
            | (4 if self.end_switch_min else 0)
            | (8 if self.end_switch_max else 0)
            | (16 if self.held else 0)
            | (0 if self.drive_ready else 32)
        )
        return self.now_us, self.encoder_raw_counts, self.position_um, self.velocity_um_s, flags

    # -- sensors -------------------------------------------------------------------
    def _normal(self) -> float:
        if self._noise_at == len(self._noise):
            self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
            self._noise_at = 0
        value = self._noise[self._noise_at]
        self._noise_at += 1
        return value

    def _sense(self) -> None:
        """Sample the sensors for this physics step: encoder (quantised, with noise; frozen
        while stuck), cart position (with noise) and the drive's measured velocity."""
        theta, omega, x, v, _stuck = self.state.tolist()
        if not math.isfinite(theta + omega + x + v):
            self._halt(theta, omega, x, v)
            return
        config = self.config
        if self.time_s < self._encoder_stuck_until or self._encoder_stuck_until == math.inf:
            self.encoder_raw_counts = self._stuck_raw_counts
        else:
            measured = theta + self.params.angle_offset_rad
            if config.angle_noise_rad > 0:
                measured += config.angle_noise_rad * self._normal()
            self.encoder_raw_counts = wrap_int32(round(measured * self._counts_per_rad))
        if config.cart_position_noise_m > 0:
            x += config.cart_position_noise_m * self._normal()
        self.position_um = round(x * 1e6)
        self.velocity_um_s = round(v * 1e6)

    def _halt(self, theta: float, omega: float, x: float, v: float) -> None:
        """Stop the board for good: the plant's state is no longer finite."""
        c = self.config
        self.halted = SimulationDiverged(
            f"the simulated plant diverged at t = {self.time_s:.4f} s (angle {theta:.3g} rad, rate {omega:.3g} rad/s, "
            f"cart {x:.3g} m, {v:.3g} m/s): its parameters are more than the physics at {c.physics_rate_hz} Hz can integrate "
            "(check the sim config's plant section, or raise physics_rate_hz); the simulated device has stopped"
        )

    def _stop_cart(self) -> None:
        self.state[3] = 0.0
        self.velocity_um_s = 0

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

    def _deliver(self, now_s: float) -> None:
        """Hand the bytes that have arrived by ``now_s`` to the firmware, at the device's time."""
        inbound = self._inbound
        while inbound and inbound[0][0] <= now_s:
            data = heapq.heappop(inbound)[2]
            if not self._link_down():
                self.firmware.receive(data)

    # -- main loop -----------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Run firmware and physics up to time ``t_s`` (seconds since power-up): at each
        physics step the bytes that have arrived, then one poll, then the step."""
        if self.halted is not None:
            return
        target_tick = int(math.floor(t_s * self._rate + 1e-9))
        firmware = self.firmware
        inbound = self._inbound
        while True:
            if inbound and inbound[0][0] <= self.time_s:
                self._deliver(self.time_s)
            if not self._polled:
                firmware.poll()
                self._polled = True
            if self._tick >= target_tick:
                break
            self._physics_step()
            if self.halted is not None:
                self._inbound.clear()
                self._outbound.clear()
                raise self.halted
        if inbound and inbound[0][0] <= t_s:
            self._deliver(t_s)

    def _physics_step(self) -> None:
        state = self.state
        if self.held:
            state[0] = self.hold_angle_rad  # the true angle (see sim_command)
            state[1] = 0.0
            state[plant.STUCK] = 0.0
        else:
            stopped = self.quick_stop or self.clamp or not self.drive_enabled
            if stopped:
                state[3] = 0.0  # the quick stop, the clamp or a disabled drive keeps the cart at rest
            plant.step(state, 0.0 if stopped else self._drive_velocity_m_s, self._dt, self.clamp, self._p)
        self._tick += 1
        self.now_us = self._tick * self._step_us
        self.time_s = self.now_us * 1e-6
        self._polled = False
        # the end stop: the cart cannot pass the end of the rail
        x = float(state[2])
        lo, hi = self._travel_m
        if x <= lo or x >= hi:
            state[2] = min(max(x, lo), hi)
            if (x <= lo and state[3] < 0) or (x >= hi and state[3] > 0):
                state[3] = 0.0
        self._sense()
