"""The simulated rig as a device: a simulated board (`rig.sim.board`) with its firmware.

`SimulatedDevice` runs the Python device logic (`rig.sim.firmware.PythonFirmware`),
`CDevice` the C firmware core itself (firmware/src, simulator build, through ctypes:
`rig.sim.cfirmware`). Both have the board's byte-in, byte-out contract (`receive`,
`advance_to`, `take_output`), so `rig.sim.inprocess.InProcessLink` and
`rig.sim.pty_server.PtyServer` take either, and both expose the same observable state
(``faults``, ``clamped``, ``telemetry_rate_hz``, ``commanded_velocity_m_s``,
``counters``) next to the board's (``state``, ``held``, ``time_s``...).
`make_device(config, firmware)` picks one by name ("python" or "c"; SimConfig's
``firmware`` key by default). The plant, sensors, operator, link and injected faults
are the board's, once for both; the conformance suite (tests/sim/test_conformance.py)
holds the two device logics to the same frames.

Failure modes: ValueError for a configuration the board or the firmware cannot run (see
`rig.sim.board`); `rig.sim.cfirmware.CFirmwareUnavailable` (a RigError) when the C core
cannot be built or loaded (no C compiler, sources missing).
"""

from __future__ import annotations

from firmware_protocol.messages import Fault
from rig.configuration import SimConfig
from rig.sim.board import DURATION_FAULTS, SimulatedBoard
from rig.sim.firmware import PythonFirmware

__all__ = ["DURATION_FAULTS", "FIRMWARES", "CDevice", "SimulatedDevice", "make_device"]

FIRMWARES = ("python", "c")
"""The device logics a simulated rig can run."""


class _Device(SimulatedBoard):
    """A simulated board with its firmware's observable state."""

    @property
    def firmware_name(self) -> str:
        return self.firmware.name

    @property
    def faults(self) -> Fault:
        """The latched faults."""
        return Fault(self.firmware.observe().faults)

    @property
    def clamped(self) -> bool:
        """The clamp as the firmware holds it."""
        return self.firmware.observe().clamped

    @property
    def telemetry_rate_hz(self) -> int:
        """The telemetry rate, 0 when off."""
        return self.firmware.observe().telemetry_rate_hz

    @property
    def commanded_velocity_m_s(self) -> float:
        """The velocity the drive is told to follow now (0 while faulted or clamped)."""
        return self.firmware.observe().commanded_velocity_um_s * 1e-6

    @property
    def counters(self) -> dict[str, int]:
        """The device receiver's counters (PROTOCOL.md 7.1) by name."""
        return self.firmware.counters()

    @property
    def frames_handled(self) -> int:
        """Valid messages the device has handled."""
        return self.counters["messages_ok"]


class SimulatedDevice(_Device):
    """The simulated rig with the Python device logic."""

    def __init__(self, config: SimConfig | None = None):
        super().__init__(config or SimConfig(), PythonFirmware)

    @property
    def faults(self) -> Fault:
        return Fault(self.firmware.faults)

    @faults.setter
    def faults(self, value: Fault) -> None:
        """Latch or drop faults by hand (tests that start from a latched state)."""
        firmware = self.firmware
        firmware.faults &= int(value)
        added = int(value) & ~firmware.faults
        if added:
            firmware.latch(added)

    @property
    def protocol_version(self) -> int:
        """The protocol version HelloReply announces (tests set another)."""
        return self.firmware.protocol_version

    @protocol_version.setter
    def protocol_version(self, version: int) -> None:
        self.firmware.protocol_version = version


class CDevice(_Device):
    """The simulated rig with the C firmware core (built on first use into the user cache)."""

    def __init__(self, config: SimConfig | None = None):
        from rig.sim.cfirmware import CFirmware

        super().__init__(config or SimConfig(), CFirmware)


def make_device(config: SimConfig | None = None, firmware: str | None = None) -> _Device:
    """The simulated rig of ``config`` with the device logic ``firmware`` ("python" or "c";
    default: the config's ``firmware``)."""
    config = config or SimConfig()
    name = firmware or config.firmware
    if name == "python":
        return SimulatedDevice(config)
    if name == "c":
        return CDevice(config)
    raise ValueError(f"unknown simulated firmware {name!r}: one of {', '.join(FIRMWARES)}")
