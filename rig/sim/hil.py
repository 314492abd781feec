"""Hardware in the loop: the simulator's plant for a real Cortex-M binary in QEMU.

The emulated board's HIL build (firmware/hil/hil_hal.h, ``firmware/emulate --hil``) takes
its sensors and its clock from a second UART. `HilPlant` is the simulator's own board
(`rig.sim.board.SimulatedBoard`: rig/plant.py's one model, the encoder's quantisation and
noise, the drive, the clamp, the rail's ends) with the emulated device in place of the
simulator's device logic: at every physics step the board sends the step's time and
sensors, the device polls once (a tick when the step falls on the loop's grid) and
answers with its drive outputs, which the next step integrates. So the run is in lock
step with the device's ticks and independent of the emulator's speed: the same plant,
the same device code and the same start give the same trajectory as the C core behind
the simulator (tests/firmware/test_hil.py).

The plant's time never runs ahead of the wall clock (`serve` paces it), so that a host
pinging the device over its protocol UART keeps its watchdog fed; an emulator slower
than real time makes the plant's time run slower, never the physics coarser.

    python -m rig.sim.hil --plant /dev/pts/N [--start-angle RAD] [--seconds S]

``--start-angle``: where the bar starts (the HIL plant's way to start upright, since the
emulated device refuses the simulator's hold commands like any firmware: pi - 0.05 starts
near upright; default 0, hanging at rest).

Failure modes: `HilError` (a RigError) when the device does not answer a step within
``answer_timeout_s`` (the emulator stopped, a build without HIL=1) or its answer is not a
drive frame for that step.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import struct
import sys
import time

import serial

from firmware_protocol import framing
from rig.configuration import SimConfig
from rig.errors import RigError
from rig.sim.board import SimulatedBoard
from rig.sim.firmware import Firmware, Observation

STEP = struct.Struct("<BQiiiB")
DRIVE = struct.Struct("<BQiB")
STEP_FRAME, DRIVE_FRAME = 0x50, 0x44


class HilError(RigError):
    """The emulated device did not answer the plant's step."""


def hil_config(**changes) -> SimConfig:
    """The simulated rig as the lm3s HIL image is configured (firmware/board/lm3s6965evb/
    board.c: 4096 counts a turn, +-0.4 m, 1.5 m/s, loop rates 500-2000 Hz, 0.5 s grace),
    its physics at 2 kHz (a multiple of every telemetry and loop rate)."""
    base = dict(counts_per_turn=4096, travel_min_m=-0.4, travel_max_m=0.4, max_velocity_m_s=1.5, watchdog_s=0.1,
                telemetry_rates_hz=(100, 200, 500, 1000), physics_rate_hz=2000, loop_rates_hz=(500, 1000, 2000),
                max_link_grace_s=0.5, firmware_id="rig-fw lm3s 2")
    base.update(changes)
    return dataclasses.replace(SimConfig(), **base)


class _EmulatedDevice(Firmware):
    """The device logic of a `SimulatedBoard` that is the emulated board on the plant's UART."""

    name = "hil"

    def __init__(self, board: SimulatedBoard, port: serial.Serial, answer_timeout_s: float):
        self.board = board
        self.port = port
        self.timeout_s = answer_timeout_s
        self.decoder = framing.FrameDecoder()
        self.steps = 0

    def receive(self, data: bytes) -> None:
        """The host's bytes go to the emulated board's own protocol UART, not through here."""

    def poll(self) -> None:
        board = self.board
        now_us, counts, x_um, v_um_s, flags = board.hal_inputs()
        self.port.write(framing.encode_frame(STEP.pack(STEP_FRAME, now_us, counts, x_um, v_um_s, flags & ~16)))
        deadline = time.monotonic() + self.timeout_s
        while True:
            for payload in self.decoder.feed(self.port.read(self.port.in_waiting or 1)):
                if len(payload) != DRIVE.size or payload[0] != DRIVE_FRAME:
                    continue
                _kind, at_us, drive_um_s, outputs = DRIVE.unpack(payload)
                if at_us != now_us:
                    raise HilError(f"the emulated device answered step {at_us} us for step {now_us} us")
                board.set_drive_velocity(drive_um_s)
                board.set_quick_stop(bool(outputs & 1))
                board.set_clamp(bool(outputs & 2))
                board.set_drive_enable(bool(outputs & 4))
                self.steps += 1
                return
            if time.monotonic() > deadline:
                raise HilError(
                    f"the emulated device did not answer the plant's step at {now_us} us within {self.timeout_s:g} s: "
                    "is it the HIL build (firmware/emulate --hil), and running?"
                )

    def observe(self) -> Observation:
        raise NotImplementedError("the emulated device is observed over its protocol UART")

    def counters(self) -> dict[str, int]:
        return {}


class HilPlant:
    """The simulator's board with the emulated device on ``plant_port`` (see the module docstring)."""

    def __init__(self, plant_port: str, config: SimConfig | None = None, answer_timeout_s: float = 5.0):
        self.config = config or hil_config()
        self.port = serial.Serial(plant_port, timeout=0.05)
        self.board = SimulatedBoard(self.config, lambda board, _fc: _EmulatedDevice(board, self.port, answer_timeout_s))

    def serve(self, seconds: float = math.inf, realtime: bool = True) -> None:
        """Step the plant for ``seconds`` of plant time, never ahead of the wall clock."""
        board = self.board
        step = 1.0 / self.config.physics_rate_hz
        start = time.monotonic()
        while board.time_s < seconds:
            if realtime:
                ahead = board.time_s - (time.monotonic() - start)
                if ahead > 0.002:
                    time.sleep(ahead)
            board.advance_to(board.time_s + step)

    def close(self) -> None:
        self.port.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the simulated plant for the emulated board's HIL build")
    parser.add_argument("--plant", required=True, help="the emulated board's plant UART (a pty)")
    parser.add_argument("--start-angle", type=float, default=0.0, help="the bar's start angle, rad (0 hanging, pi upright)")
    parser.add_argument("--seconds", type=float, default=math.inf, help="plant seconds to run (default: until killed)")
    parser.add_argument("--angle-noise", type=float, default=None, help="angle noise, rad (default: the sim config's)")
    args = parser.parse_args(argv)
    changes = {"start_angle_rad": args.start_angle}
    if args.angle_noise is not None:
        changes["angle_noise_rad"] = args.angle_noise
    plant = HilPlant(args.plant, hil_config(**changes))
    try:
        plant.serve(args.seconds)
    except HilError as exc:
        print(f"rig.sim.hil: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        plant.close()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
