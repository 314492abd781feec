"""What the live view serves besides an MCAP log's channels: a rig's telemetry, the simulator's state.

- `RigTelemetryFeed` (``rig balance --live``): every telemetry sample the driver
  receives, as ``/telemetry`` with the recorder's schema (`rig.logio.session`
  TELEMETRY_FIELDS), log time = the sample's arrival on the host clock mapped to the
  Unix epoch once (`rig.logio.TimeAnchor`), the time base of the balance log's ticks. It
  has the driver keep every sample (``rig.collect(True)``) and drains them on the live
  publisher thread, never on the loop's.
- `SimFeed` (``rig sim --pty --live``): the frames the simulated device sends, decoded
  on the publisher thread into ``/telemetry`` (what a client on the pty receives), and
  the device's true state every millisecond of device time as ``/sim/state``
  (`SIM_STATE_FIELDS`); log time = device time on the wall clock at the first pass. The
  serve loop only appends the bytes it wrote and a packed state to queues.

Both are bounded: a pass publishes at most `MAX_SAMPLES_PER_PASS` samples and drops (and
counts) older ones; the simulator's output waiting to be decoded is capped at
`MAX_WIRE_CHUNKS` passes' worth, the oldest dropped and their frames counted.

Failure modes: none raised on the producing side; a failure while publishing stops the
feed and becomes a note of the `LiveServer`.
"""

from __future__ import annotations

import collections
import math
import time

from firmware_protocol import codec
from firmware_protocol.messages import Fault, Status, Telemetry
from rig import plant
from rig.interface import Sample
from rig.live.server import LiveServer
from rig.logio.schema import Field, Layout
from rig.logio.session import TELEMETRY_FIELDS, TELEMETRY_SCHEMA, TELEMETRY_TOPIC, telemetry_values
from rig.logio.timebase import TimeAnchor

TELEMETRY_LAYOUT = Layout(TELEMETRY_SCHEMA, TELEMETRY_FIELDS)

SIM_STATE_TOPIC = "/sim/state"
SIM_STATE_SCHEMA = "rig_msgs/msg/SimState"
SIM_STATE_FIELDS = (
    Field("device_time_us", "uint64"),
    Field("theta_rad", "float64"),
    Field("omega_rad_s", "float64"),
    Field("cart_position_m", "float64"),
    Field("cart_velocity_m_s", "float64"),
    Field("commanded_velocity_m_s", "float64"),
    Field("sticking", "bool"),
    Field("clamped", "bool"),
    Field("held", "bool"),
    Field("faults", "uint32"),
    Field("telemetry_rate_hz", "uint32"),
)
"""The simulated device's true state: theta_rad without the encoder's offset, noise or
quantisation (0 = hanging), the plant's omega, cart x and v, the command the drive
follows, whether Coulomb friction holds the bar stuck, the clamp, the operator's hold,
the latched faults (firmware_protocol Fault bits) and the telemetry rate (0: off)."""
SIM_STATE_LAYOUT = Layout(SIM_STATE_SCHEMA, SIM_STATE_FIELDS)

MAX_SAMPLES_PER_PASS = 4096
"""Samples one publisher pass takes from the driver; older ones are dropped, counted."""

MAX_WIRE_CHUNKS = 8192
"""Serve-loop passes of simulator output waiting to be decoded (8 s of 1 kHz telemetry
at one frame a pass, some 300 kB)."""

STATE_PERIOD_US = 1000
"""Device time between two /sim/state messages: the first pass of each millisecond."""


class RigTelemetryFeed:
    """Every telemetry sample of ``rig`` as /telemetry (see the module docstring)."""

    def __init__(self, server: LiveServer, rig):
        self.server = server
        self.rig = rig
        self.channel = server.channel(TELEMETRY_TOPIC, TELEMETRY_LAYOUT)
        self._pack = TELEMETRY_LAYOUT.pack
        self._anchor: TimeAnchor | None = None
        rig.collect(True)
        server.add_source(self.poll)

    def poll(self) -> None:
        samples = self.rig.drain()
        if not samples:
            return
        if self._anchor is None:
            self._anchor = TimeAnchor.at_sample(samples[0], self.rig.clock)
        if not self.channel.subscribers:
            return
        if len(samples) > MAX_SAMPLES_PER_PASS:
            self.server.count_dropped(self.channel, len(samples) - MAX_SAMPLES_PER_PASS)
            samples = samples[-MAX_SAMPLES_PER_PASS:]
        anchor, publish, channel, pack = self._anchor, self.server.publish, self.channel, self._pack
        for sample in samples:
            publish(channel, anchor.host_log_time_ns(sample.received_s), pack(telemetry_values(sample)))

    def stop(self) -> None:
        """Stop draining the rig (before it closes)."""
        self.server.remove_source(self.poll)
        try:
            self.rig.collect(False)
        except Exception:  # the rig may be gone already; nothing to undo then
            pass


def sim_state_values(device) -> tuple:
    """The `SIM_STATE_FIELDS` values of a `rig.sim.device.SimulatedDevice` now."""
    state = device.state
    return (
        round(device.time_s * 1e6),
        float(state[0]),
        float(state[1]),
        float(state[2]),
        float(state[3]),
        float(device.commanded_velocity_m_s),
        bool(state[plant.STUCK] > 0.5),
        bool(device.clamped),
        bool(device.held),
        int(device.faults),
        int(device.telemetry_rate_hz),
    )


class SimFeed:
    """The pty simulator's telemetry and state (see the module docstring).

    Give `observe` to `rig.sim.pty_server.PtyServer` as its observer.
    """

    def __init__(self, server: LiveServer, counts_per_turn: int):
        self.server = server
        self.telemetry = server.channel(TELEMETRY_TOPIC, TELEMETRY_LAYOUT)
        self.state = server.channel(SIM_STATE_TOPIC, SIM_STATE_LAYOUT)
        self._radians_per_count = 2.0 * math.pi / counts_per_turn
        self._decoder = codec.MessageDecoder()
        self._wire: collections.deque = collections.deque()
        self._epoch_ns: int | None = None
        self._next_state_us = 0
        self._pack_state = SIM_STATE_LAYOUT.pack
        self._pack_telemetry = TELEMETRY_LAYOUT.pack
        server.add_source(self._poll)

    def observe(self, device, now_s: float, out: bytes) -> None:
        """One pass of the serve loop: the bytes it wrote and the device (serve thread)."""
        if self._epoch_ns is None:
            self._epoch_ns = time.time_ns() - round(now_s * 1e9)
        if out and self.telemetry.subscribers:
            if len(self._wire) >= MAX_WIRE_CHUNKS:
                try:
                    self.server.count_dropped(self.telemetry, self._wire.popleft().count(0))
                except IndexError:  # the publisher emptied it meanwhile
                    pass
            self._wire.append(out)
        t_us = round(device.time_s * 1e6)
        if t_us >= self._next_state_us and self.state.subscribers:
            self._next_state_us = (t_us // STATE_PERIOD_US + 1) * STATE_PERIOD_US  # the next whole millisecond
            self.server.put(self.state, self._epoch_ns + t_us * 1000, self._pack_state(sim_state_values(device)))

    def _poll(self) -> None:
        wire, rpc, epoch = self._wire, self._radians_per_count, self._epoch_ns
        publish, channel, pack = self.server.publish, self.telemetry, self._pack_telemetry
        while wire:
            chunk = wire.popleft()
            for seq, message in self._decoder.feed(chunk):
                if not isinstance(message, Telemetry):
                    continue
                sample = Sample(
                    device_time_us=message.device_time_us,
                    angle_rad=message.encoder_counts * rpc,
                    cart_position_m=message.cart_position_m,
                    cart_velocity_m_s=message.cart_velocity_m_s,
                    commanded_velocity_m_s=message.commanded_velocity_m_s,
                    status=Status(message.status),
                    faults=Fault(message.faults),
                    received_s=0.0,
                    sequence=seq,
                )
                publish(channel, epoch + message.device_time_us * 1000, pack(telemetry_values(sample)))
