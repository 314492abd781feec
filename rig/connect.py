"""The one place that chooses which `Rig` a command talks to.

`open_rig(port=...)` opens the serial driver on a device path or pyserial URL (hardware,
or `rig sim --pty`'s pseudo-terminal); `open_rig(sim=True)` builds the simulated rig in
this process on a virtual clock. Both return a `Rig` (the protocol driver, speaking the
same protocol bytes), so nothing downstream knows which it has; the simulator's own
controls are `rig.simulator` (None on hardware). `add_connection_arguments`
gives every command the same ``--port/--sim/--config/--sim-config`` options.

Failure modes: `UsageError` when neither or both of port and sim are given; the driver's
`RigConnectionError`/`ProtocolError` from the handshake; `ConfigError` from the configs.
"""

from __future__ import annotations

import argparse

from rig import configuration
from rig.configuration import RigConfig, SimConfig
from rig.driver.protocol_rig import DriverSettings, ProtocolRig
from rig.driver.serial_link import SerialLink
from rig.errors import UsageError
from rig.interface import Rig


def open_rig(
    port: str | None = None,
    *,
    sim: bool = False,
    rig_config: RigConfig | None = None,
    sim_config: SimConfig | None = None,
) -> Rig:
    """Connect to the rig on ``port``, or to an in-process simulated rig with ``sim``."""
    rig_config = rig_config or RigConfig()
    settings = DriverSettings(
        max_velocity_m_s=rig_config.max_velocity_m_s,
        travel_margin_m=rig_config.travel_margin_m,
        answer_timeout_s=rig_config.answer_timeout_s,
    )
    if sim and port:
        raise UsageError("give either --port or --sim, not both")
    if sim:
        from rig.sim.device import SimulatedDevice
        from rig.sim.inprocess import InProcessLink

        link = InProcessLink(SimulatedDevice(sim_config or SimConfig()))
        return ProtocolRig(link, settings)
    if not port:
        raise UsageError("no rig given: use --port PATH (a serial device, a pty from `rig sim --pty`) or --sim")
    return ProtocolRig(SerialLink(port, rig_config.baud), settings)


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    """The shared --port/--sim/--config/--sim-config options."""
    group = parser.add_argument_group("connection")
    where = group.add_mutually_exclusive_group()
    where.add_argument("--port", metavar="P", help="serial device or pyserial URL of the rig (e.g. /dev/ttyUSB0, a pty from `rig sim --pty`)")
    where.add_argument("--sim", action="store_true", help="use the simulated rig in this process (virtual time)")
    group.add_argument("--config", metavar="FILE", help="rig config YAML (default configs/rig.yaml)")
    group.add_argument("--sim-config", metavar="FILE", help="simulated rig config YAML (default configs/sim.yaml)")


def rig_from_args(args: argparse.Namespace, *, need_port_default: bool = False) -> Rig:
    """Open the rig the shared options describe (the config's port when neither is given)."""
    rig_config = configuration.load(getattr(args, "config", None), RigConfig, default_name="rig")
    sim_config = None
    if getattr(args, "sim", False):
        sim_config = configuration.load(getattr(args, "sim_config", None), SimConfig, default_name="sim")
    port = getattr(args, "port", None)
    if not port and not getattr(args, "sim", False) and need_port_default:
        port = rig_config.port
    return open_rig(port, sim=getattr(args, "sim", False), rig_config=rig_config, sim_config=sim_config)

