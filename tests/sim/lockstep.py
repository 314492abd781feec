"""Two simulated devices in lockstep: the same bytes and clock into both, every step compared.

`LockstepDevice` has the device contract (`receive`, `advance_to`, `take_output`), so an
`InProcessLink` (and through it the driver, a recorder, a balance loop) runs on it as on
one device. Each call goes to the Python device and to the C device; after every
`advance_to` their observable state (faults, status, commanded velocity, telemetry rate,
encoder offset, transmit seq, clamp, drive enable, the core's own counters, every receiver
counter) and the board's state (the plant state bit for bit, the hold, the drive outputs)
must be equal, and `take_output`'s
bytes must be equal byte for byte; the first difference raises `Divergence` with the
step and both sides. Attributes it does not define are the Python device's.
"""

from __future__ import annotations

import collections

import numpy as np

from firmware_protocol import codec
from firmware_protocol.messages import LoopReport, Nack, Telemetry
from rig.sim.device import make_device


class Divergence(AssertionError):
    """The two device logics did not behave the same."""


class LockstepDevice:
    def __init__(self, config, firmwares=("python", "c")):
        self.devices = [make_device(config, name) for name in firmwares]
        self.steps = 0
        self.frames = 0
        # what the host saw, for a test to check what a stream exercised
        self._decoder = codec.MessageDecoder()
        self.nack_reasons: collections.Counter = collections.Counter()
        self.faults_seen = 0
        self.status_seen = 0
        self.phases_seen: set[int] = set()
        self.stops_seen: set[int] = set()
        self._compare("power-up")

    def __getattr__(self, name):
        return getattr(self.devices[0], name)

    def receive(self, data: bytes, now_s: float) -> None:
        for device in self.devices:
            device.receive(data, now_s)

    def advance_to(self, t_s: float) -> None:
        for device in self.devices:
            device.advance_to(t_s)
        self.steps += 1
        self._compare(f"advance_to({t_s!r})")

    def take_output(self, now_s: float) -> bytes:
        outputs = [device.take_output(now_s) for device in self.devices]
        if any(out != outputs[0] for out in outputs[1:]):
            raise Divergence(f"step {self.steps}, take_output({now_s!r}): bytes differ:\n" +
                             "\n".join(f"  {d.firmware_name}: {out.hex()}" for d, out in zip(self.devices, outputs)))
        self.frames += outputs[0].count(0)
        for _seq, message in self._decoder.feed(outputs[0]):
            if type(message) is Nack:
                self.nack_reasons[int(message.reason)] += 1
            elif type(message) is Telemetry:
                self.faults_seen |= int(message.faults)
                self.status_seen |= int(message.status)
            elif type(message) is LoopReport:
                self.phases_seen.add(int(message.phase))
                self.stops_seen.add(int(message.stop_reason))
        return outputs[0]

    def _compare(self, where: str) -> None:
        first, *others = self.devices
        expected = snapshot(first)
        for device in others:
            got = snapshot(device)
            if got != expected:
                diff = {k: (expected[k], got[k]) for k in expected if expected[k] != got[k]}
                raise Divergence(f"step {self.steps}, after {where}: {first.firmware_name} vs {device.firmware_name}: {diff}")


def snapshot(device) -> dict:
    """Everything the comparison looks at, as plain values."""
    observed = device.firmware.observe()
    return {
        "faults": observed.faults,
        "status": observed.status,
        "commanded_velocity_um_s": observed.commanded_velocity_um_s,
        "telemetry_rate_hz": observed.telemetry_rate_hz,
        "encoder_zero": observed.encoder_zero,
        "tx_seq": observed.tx_seq,
        "clamped": observed.clamped,
        "drive_enabled": observed.drive_enabled,
        "late_samples": observed.late_samples,
        "output_failures": observed.output_failures,
        "tx_frames_dropped": observed.tx_frames_dropped,
        "loop": observed.loop,
        "counters": device.counters,
        "now_us": device.now_us,
        "plant_state": np.asarray(device.state).tobytes(),
        "held": device.held,
        "hold_angle_rad": device.hold_angle_rad,
        "drive_velocity_um_s": device.drive_velocity_um_s,
        "quick_stop": device.quick_stop,
        "clamp_output": device.clamp,
        "enable_output": device.drive_enabled,
    }
