"""The one place that chooses which `Rig` a command talks to.

`open_rig(port=...)` opens the serial driver on a device path or pyserial URL (hardware,
or `rig sim --pty`'s pseudo-terminal); `open_rig(sim=True)` builds the simulated rig in
this process on a virtual clock. Both return a `Rig` (the protocol driver, speaking the
same protocol bytes), so nothing downstream knows which it has; the simulator's own
controls are `rig.simulator` (None on hardware). `add_connection_arguments`
gives every command the same ``--port/--sim/--config/--sim-config`` options.

Right after the handshake, before anything moves, `check_device` holds the rig config
against what the device reported (its maximum velocity, telemetry rates, travel).

Failure modes: `UsageError` when neither or both of port and sim are given, or when the
rig config asks what the device cannot do (naming the file and key); the driver's
`RigConnectionError`/`ProtocolError` from the handshake, `ProtocolError` for a device
reporting impossible limits; `ConfigError` from the configs.
"""

from __future__ import annotations

import argparse
import math

from rig import configuration
from rig.configuration import RigConfig, SimConfig
from rig.driver.protocol_rig import DriverSettings, ProtocolRig
from rig.driver.serial_link import SerialLink
from rig.errors import ProtocolError, UsageError
from rig.interface import Rig
from rig.outputs import INPUT, FileOption


def open_rig(
    port: str | None = None,
    *,
    sim: bool = False,
    rig_config: RigConfig | None = None,
    sim_config: SimConfig | None = None,
    rig_config_source: str | None = None,
    sim_firmware: str | None = None,
) -> Rig:
    """Connect to the rig on ``port``, or to an in-process simulated rig with ``sim`` (its
    device logic ``sim_firmware``, "python" or "c"; default: the sim config's ``firmware``);
    then `check_device` (``rig_config_source`` names the rig config in its messages)."""
    rig = _connect(port, sim, rig_config or RigConfig(), sim_config, sim_firmware)
    try:
        check_device(rig, rig_config or RigConfig(), rig_config_source or "the rig config")
    except BaseException:
        rig.close()
        raise
    return rig


def check_device(rig: Rig, rig_config: RigConfig, source: str = "the rig config") -> None:
    """What the handshake told about the device against what the rig config asks, before
    anything moves: `ProtocolError` for a device reporting limits no rig has (not finite,
    no travel, no rates), `UsageError` naming the config key for a velocity clip above
    the device's own maximum (it would be capped silently), a telemetry rate the device
    does not offer, a travel margin not below half the travel."""
    info = rig.info
    port = info.port
    numbers = {"max_velocity_m_s": info.max_velocity_m_s, "travel_min_m": info.travel_min_m,
               "travel_max_m": info.travel_max_m, "watchdog_s": info.watchdog_s}
    broken = [f"{k} {v!r}" for k, v in numbers.items() if not math.isfinite(v)]
    if not info.max_velocity_m_s > 0:
        broken.append(f"max_velocity_m_s {info.max_velocity_m_s!r}")
    if not info.travel_min_m < info.travel_max_m:
        broken.append(f"travel {info.travel_min_m!r} to {info.travel_max_m!r} m")
    if not info.telemetry_rates_hz or not all(r > 0 for r in info.telemetry_rates_hz):
        broken.append(f"telemetry rates {list(info.telemetry_rates_hz)}")
    if not info.counts_per_turn > 0:
        broken.append(f"counts_per_turn {info.counts_per_turn}")
    if broken:
        raise ProtocolError(f"{port} reports limits no rig has ({', '.join(broken)}): is the firmware configured?")
    if rig_config.max_velocity_m_s > info.max_velocity_m_s:
        raise UsageError(
            f"{source}: max_velocity_m_s: {rig_config.max_velocity_m_s:g} m/s is above the maximum of {port} "
            f"({info.max_velocity_m_s:g} m/s), so the clip would silently be the device's: set it to at most "
            f"{info.max_velocity_m_s:g}"
        )
    rates = sorted(int(r) for r in info.telemetry_rates_hz)
    if rig_config.telemetry_rate_hz not in rates:
        raise UsageError(
            f"{source}: telemetry_rate_hz: {port} offers {', '.join(map(str, rates))} Hz, not "
            f"{rig_config.telemetry_rate_hz}: choose one of them"
        )
    half = (info.travel_max_m - info.travel_min_m) / 2
    if not rig_config.travel_margin_m < half:
        raise UsageError(
            f"{source}: travel_margin_m: {rig_config.travel_margin_m:g} m is not below half the travel of {port} "
            f"({info.travel_min_m:g} to {info.travel_max_m:g} m, half {half:g} m): the cart could never move"
        )


def _connect(port: str | None, sim: bool, rig_config: RigConfig, sim_config: SimConfig | None, sim_firmware: str | None) -> Rig:
    settings = DriverSettings(
        max_velocity_m_s=rig_config.max_velocity_m_s,
        travel_margin_m=rig_config.travel_margin_m,
        answer_timeout_s=rig_config.answer_timeout_s,
    )
    if sim and port:
        raise UsageError("give either --port or --sim, not both")
    if sim_firmware is not None and not sim:
        raise UsageError("--sim-firmware chooses the simulated rig's device logic: give it with --sim (a --port rig runs its own)")
    if sim:
        from rig.sim import device
        from rig.sim.inprocess import InProcessLink

        if sim_firmware is not None and sim_firmware not in device.FIRMWARES:
            raise UsageError(f"--sim-firmware {sim_firmware!r}: one of {', '.join(device.FIRMWARES)}")
        link = InProcessLink(device.make_device(sim_config or SimConfig(), sim_firmware))
        return ProtocolRig(link, settings)
    if not port:
        raise UsageError("no rig given: use --port PATH (a serial device, a pty from `rig sim --pty`) or --sim")
    return ProtocolRig(SerialLink(port, rig_config.baud), settings)


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    """The shared --port/--sim/--config/--sim-config options."""
    group = parser.add_argument_group("connection")
    where = group.add_mutually_exclusive_group()
    from rig.arguments import config_file_value, config_value, loaded, shown_default

    shown_default(
        where.add_argument(
            "--port", metavar="P",
            help="serial device or pyserial URL of the rig (e.g. /dev/ttyUSB0, a pty from `rig sim --pty`; default: %(shown_default)s)",
        ),
        config_value("rig", loaded(RigConfig, "rig"), "port"),
    )
    where.add_argument("--sim", action="store_true", help="use the simulated rig in this process (virtual time)")
    shown_default(
        group.add_argument(
            "--config", type=FileOption(INPUT, "config", "config:rig"), metavar="FILE", help="rig config YAML (default: %(shown_default)s)",
        ),
        config_file_value("rig"),
    )
    shown_default(
        group.add_argument(
            "--sim-config", type=FileOption(INPUT, "config", "config:sim"), metavar="FILE",
            help="simulated rig config YAML (default: %(shown_default)s)",
        ),
        config_file_value("sim"),
    )
    group.add_argument(
        "--sim-firmware", choices=("python", "c"), metavar="{python,c}",
        help="with --sim: the simulated rig's device logic, python or c (the C firmware core of firmware/, "
        "built on first use with the system's C compiler); default: the sim config's firmware key (python)",
    )


def rig_from_args(args: argparse.Namespace, *, need_port_default: bool = False) -> Rig:
    """Open the rig the shared options describe (the config's port when neither is given)."""
    rig_config = configuration.load(getattr(args, "config", None), RigConfig, default_name="rig")
    sim_config = None
    if getattr(args, "sim", False):
        sim_config = configuration.load(getattr(args, "sim_config", None), SimConfig, default_name="sim")
    port = getattr(args, "port", None)
    if not port and not getattr(args, "sim", False) and need_port_default:
        port = rig_config.port
    source = str(getattr(args, "config", None) or configuration.find_config("rig") or "the rig config (defaults)")
    return open_rig(
        port, sim=getattr(args, "sim", False), rig_config=rig_config, sim_config=sim_config,
        rig_config_source=source, sim_firmware=getattr(args, "sim_firmware", None),
    )

