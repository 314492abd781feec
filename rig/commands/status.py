"""`rig status`: handshake with the rig and print what it says about itself.

Shows the device information from the handshake, what the device has (its Capabilities:
a stand-in plant, a drive-enable line, a hardware watchdog, the balance loop on the
device, ...), why it last reset and its own counters (Diagnostics: UART errors, receive
overruns, dropped frames, late samples, failed outputs, the worst main-loop time), one
telemetry sample (angle, cart, status and latched faults) and the link counters. Exit
code 0 when the rig answered, nonzero with a one-line reason when it did not; 1 also when
it answered the handshake and then sent no telemetry (what it said is printed first): a
rig that goes silent is a rig failure.

``--timing [--rate HZ] [--duration S]`` talks to no rig: it runs a bare fixed-rate loop on
this host (`rig.control.timing`, as cyclictest does) at the balance loop's rate (default
the balance config's rate_hz) and prints the deadline misses, the wake-up lateness and
period jitter percentiles and a verdict: the host loop holds the rate here (exit 0), or
it will miss deadlines and ``rig balance --on-device`` is recommended (exit 1). The
figures are kept for this host, and `rig balance` on the host loop warns at its start
when they say it will miss deadlines.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys

from firmware_protocol.messages import Feature
from rig import configuration
from rig.arguments import config_file_value, config_value, loaded, shown_default
from rig.configuration import number, option
from rig.connect import add_connection_arguments, rig_from_args
from rig.console import Console
from rig.control.config import BalanceConfig
from rig.errors import RigConnectionError, RigError, UsageError
from rig.interface import DeviceHealth, describe_faults
from rig.outputs import INPUT, FileOption

FEATURE_WORDS = {
    Feature.SIMULATED: "the simulator's commands",
    Feature.STAND_IN: "a stand-in plant (not a cart)",
    Feature.CONTROLLER: "the balance loop on the device",
    Feature.CART_VELOCITY: "cart velocity measured",
    Feature.DRIVE_ENABLE: "drive enable",
    Feature.DRIVE_READY: "drive ready input",
    Feature.MCU_WATCHDOG: "MCU watchdog",
    Feature.END_SWITCHES: "end switches",
    Feature.ESTOP_INPUT: "e-stop input",
    Feature.ENCODER_ERROR_INPUT: "encoder error input",
    Feature.CLAMP: "clamp",
}


def feature_names(features: int) -> list[str]:
    """The `Feature` flags set in ``features``, lower-case."""
    return [f.name.lower() for f in Feature if f and features & f]


def describe_health(health: DeviceHealth) -> str:
    """The device's own counters in one line."""
    loop = (f"worst main loop {health.worst_loop_s * 1e6:.0f} us" + (f" ({health.worst_loop_cycles} cycles)" if health.worst_loop_cycles else "")
            if health.worst_loop_s is not None else "main loop not timed")
    return (f"{health.uart_errors} UART errors, {health.rx_overruns} receive overruns, {health.rx_frame_errors} bad frames in, "
            f"{health.tx_frames_dropped} frames dropped out, {health.late_samples} late samples, "
            f"{health.output_failures} failed outputs; {loop}")


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "status",
        help="handshake with the rig and print its information",
        description="Handshake with the rig (hardware on --port, or --sim) and print the device "
        "information, one telemetry sample and the link counters.",
    )
    add_connection_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--timing", action="store_true",
        help="no rig: run a bare fixed-rate loop on this host and say whether it can hold the loop rate (or recommend --on-device)",
    )
    shown_default(
        parser.add_argument(
            "--rate", type=option((BalanceConfig, "rate_hz")), metavar="HZ",
            help="with --timing: the loop rate to try (default: %(shown_default)s)",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "rate_hz", "Hz"),
    )
    parser.add_argument(
        "--duration", type=option((TimingOptions, "duration_s")), metavar="S",
        help="with --timing: how long the loop runs (default: 3 s)",
    )
    shown_default(
        parser.add_argument(
            "--balance-config", type=FileOption(INPUT, "config", "config:balance"), metavar="FILE",
            help="with --timing: balance config YAML for the default rate and the real-time settings (default: %(shown_default)s)",
        ),
        config_file_value("balance"),
    )
    return parser


@dataclasses.dataclass(frozen=True)
class TimingOptions:
    """--duration of `rig status --timing`."""

    duration_s: float = number(3.0, 0.1, 600, unit="s")


def run_timing(args) -> int:
    """`rig status --timing` (see the module docstring)."""
    from rig.control.timing import measure_timing, save_report

    config = configuration.load(args.balance_config, BalanceConfig, default_name="balance")
    rate = float(args.rate if args.rate is not None else config.rate_hz)
    seconds = float(args.duration if args.duration is not None else 3.0)
    console = Console() if sys.stderr.isatty() and not args.json else None
    progress = None
    if console is not None:
        progress = lambda ticks, misses: console.progress(f"{ticks / rate:4.1f} of {seconds:g} s at {rate:g} Hz, {misses} misses")  # noqa: E731
    report = measure_timing(rate, seconds, config.realtime, progress=progress)
    if console is not None:
        console.done()
    note = save_report(report)
    notes = report.notes + ([note] if note else [])
    if args.json:
        out = report.to_json()
        out["notes"] = notes
        print(json.dumps(out))
        return 0 if report.holds else 1
    late, jitter = report.lateness_us, report.jitter_us
    load = " ".join(f"{x:.2f}" for x in report.load_average)
    print(f"timing on {report.host}: a bare loop at {rate:g} Hz for {seconds:g} s (load {load})")
    print(f"  ticks          {report.ticks}, {report.deadline_misses} deadline misses ({report.miss_fraction:.3%})")
    print(f"  wake-up late   p50 {late['p50']:.0f} us, p99 {late['p99']:.0f} us, p99.9 {late['p999']:.0f} us, max {late['max']:.0f} us")
    print(f"  period jitter  p50 {jitter['p50']:.0f} us, p99 {jitter['p99']:.0f} us, p99.9 {jitter['p999']:.0f} us, max {jitter['max']:.0f} us")
    for line in notes:
        print(f"  note           {line}")
    print(f"  verdict        {report.verdict()}")
    return 0 if report.holds else 1


def wrapped_angle(angle_rad: float) -> float:
    """The angle in (-pi, pi]: the encoder counts on through full turns."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def run(args) -> int:
    if args.timing:
        return run_timing(args)
    if args.rate is not None or args.duration is not None:
        raise UsageError("--rate and --duration go with --timing")
    if args.balance_config is not None:
        raise UsageError(f"--balance-config {args.balance_config}: read only with --timing (the rate and the real-time settings)")
    with rig_from_args(args, need_port_default=True) as rig:
        info = rig.info
        sample = None
        try:
            rig.start_telemetry(min(info.telemetry_rates_hz))
            sample = rig.wait_for_sample(1.0)
            rig.stop_telemetry()
        except RigError:
            sample = None
        counters = rig.counters()
        try:
            health = rig.device_health()  # now, after the sample: the counters move
        except RigError:
            health = info.health
        report = {
            "port": info.port,
            "protocol_version": info.protocol_version,
            "firmware_id": info.firmware_id,
            "simulated": rig.is_simulated,
            "stand_in": info.stand_in,
            "features": feature_names(info.features),
            "loop_rates_hz": list(info.loop_rates_hz),
            "reset": health.describe_reset(),
            "health": dataclasses.asdict(health),
            "counts_per_turn": info.counts_per_turn,
            "travel_m": [info.travel_min_m, info.travel_max_m],
            "max_velocity_m_s": info.max_velocity_m_s,
            "telemetry_rates_hz": list(info.telemetry_rates_hz),
            "watchdog_s": info.watchdog_s,
            "sample": None
            if sample is None
            else {
                "device_time_s": sample.device_time_s,
                "angle_rad": sample.angle_rad,
                "angle_wrapped_rad": wrapped_angle(sample.angle_rad),
                "cart_position_m": sample.cart_position_m,
                "status": [s.name.lower() for s in type(sample.status) if s and sample.status & s],
                "faults": [f.name.lower() for f in type(sample.faults) if f and sample.faults & f],
            },
            "counters": counters.__dict__,
        }
    silent = RigConnectionError(
        f"{info.port} answered the handshake but sent no telemetry sample within 1 s: is its firmware stuck, or the link half-broken?"
    )
    if args.json:
        print(json.dumps(report))
        if sample is None:
            raise silent
        return 0
    kind = ", simulated" if report["simulated"] else ", stand-in plant" if info.stand_in else ""
    print(f"rig on {info.port}: {info.firmware_id} (protocol {info.protocol_version}{kind})")
    print(f"  encoder        {info.counts_per_turn} counts/turn ({math.degrees(info.radians_per_count) * 60:.2f} arcmin)")
    print(f"  cart travel    {info.travel_min_m:+.3f} .. {info.travel_max_m:+.3f} m, max {info.max_velocity_m_s:g} m/s")
    print(f"  telemetry      {', '.join(map(str, info.telemetry_rates_hz))} Hz; watchdog {info.watchdog_s * 1e3:g} ms")
    has = [words for flag, words in FEATURE_WORDS.items() if info.features & flag and flag != Feature.STAND_IN]
    loop = (f"; device loop at {', '.join(map(str, info.loop_rates_hz))} Hz" if info.has_controller
            else "; no balance loop on the device (balance runs on the host)")
    print(f"  has            {', '.join(has) or 'nothing it reports'}{loop}")
    print(f"  last reset     {health.describe_reset()}; {health.watchdog_resets} watchdog resets since power-on")
    if health.abnormal_reset:
        print("                 (the device restarted by itself: its firmware hung or faulted; the drive stays off "
              "until the faults are cleared)")
    print(f"  device         {describe_health(health)}")
    if sample is not None:
        print(f"  now            angle {wrapped_angle(sample.angle_rad):+.4f} rad (0 hanging, pi upright), cart {sample.cart_position_m:+.4f} m, "
              f"status {', '.join(report['sample']['status']) or '-'}, faults {describe_faults(sample.faults)}")
        if sample.faults:
            print("                 (latched until cleared; a watchdog fault means the last session ended without "
                  "closing: a crash or a pulled cable; a device reset fault that the device restarted by itself; "
                  "`rig record` and `rig balance` clear them when they start)")
    else:
        print("  now            no telemetry sample received")
    print(f"  link           {counters.frames_received} frames, {counters.crc_errors} CRC errors, "
          f"{counters.sequence_gaps} sequence gaps, {counters.resyncs} resyncs")
    if sample is None:
        raise silent
    return 0
