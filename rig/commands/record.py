"""`rig record`: clamp the cart, log the pendulum's free vibration (or drive steps) to MCAP.

This module parses the options, loads the configs, opens the rig and prints; the
recording itself is `rig.record.record` (see that package for what is logged and how the
release and the end are detected). On the simulated rig the simulator plays the operator
(SimHold, SimRelease); on hardware a line asks the operator to lift the bar and let go.

Exit status: 0 when recorded; 130/143 after Ctrl-C/SIGTERM (the recording ends
"interrupted", the file is finished and the cart unclamped; a second Ctrl-C aborts at
once); 1 when the rig is lost (the file so far is finished and valid), no release came
within ``release_timeout_s`` (no file left behind) or a fault cannot be cleared; 2 for
bad input: an output that is a config read, exists without --force, is not ``.mcap`` or
cannot be created (`rig.outputs`), or a bad --duration, or a --live port in use, all
refused before anything is clamped. ``--live [[HOST:]PORT]`` serves the log's channels
(/telemetry, /link, /events) to Foxglove while it records (`rig.live`); with ``--sim``
the simulated rig then runs at real speed; the summary gets a ``live`` object with what
was sent and dropped.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path

from rig import configuration
from rig.configuration import RigConfig, SimConfig, option, text_option
from rig.connect import add_connection_arguments, rig_from_args
from rig.console import Console, StopSignals
from rig.errors import UsageError
from rig.live.options import open_live
from rig.outputs import INPUT, OUTPUT, FileOption
from rig.record.config import RecordConfig


def add_parser(subparsers):
    from rig.live.options import add_live_argument

    parser = subparsers.add_parser(
        "record",
        help="log the pendulum's free vibration (cart clamped) or drive steps to MCAP",
        description=(
            "Clamp the cart, have the pendulum lifted and released (the simulated rig does "
            "this itself), detect the release from the angle and log the free vibration to "
            "MCAP until it has decayed into the noise or --duration seconds have passed; "
            "then unclamp and print a summary. With --drive-step, log velocity steps of "
            "the free cart with the pendulum hanging instead (for the drive constant a). "
            "Ctrl-C or SIGTERM finish a valid file. Settings: configs/record.yaml."
        ),
    )
    add_connection_arguments(parser)
    from rig.arguments import config_file_value, config_value, loaded, shown_default

    shown_default(
        parser.add_argument(
            "--record-config", type=FileOption(INPUT, "config", "config:record"), metavar="FILE",
            help="recorder config YAML (default: %(shown_default)s)",
        ),
        config_file_value("record"),
    )
    shown_default(
        parser.add_argument(
            "--duration", type=option((RecordConfig, "max_duration_s")), metavar="S",
            help="seconds to record after the release, at most (default: %(shown_default)s; the recording ends sooner once the "
            "swing has decayed into the noise); drive steps: in total (default: the configured cycles)",
        ),
        config_value("record", loaded(RecordConfig, "record"), "max_duration_s", "s"),
    )
    shown_default(
        parser.add_argument(
            "--out", type=FileOption(OUTPUT, "recording", suffix=".mcap"), metavar="FILE",
            help="output .mcap (default: free-vibration-UTCTIME.mcap, with --drive-step drive-step-UTCTIME.mcap, "
            "in %(shown_default)s)",
        ),
        config_value("record", loaded(RecordConfig, "record"), "out_dir"),
    )
    parser.add_argument("--note", default="", type=text_option(), metavar="TEXT", help="operator's note, stored in the log's metadata")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--drive-step", action="store_true", help="record velocity steps of the free cart instead")
    parser.add_argument("--json", action="store_true", help="print only one JSON object (path, samples, rate_hz, duration_s, ...)")
    add_live_argument(parser)
    return parser


def run(args) -> int:
    from rig.record import DRIVE_STEP, FREE_VIBRATION, record

    record_config = configuration.load(args.record_config, RecordConfig, default_name="record")
    kind = DRIVE_STEP if args.drive_step else FREE_VIBRATION
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration!r}")
    out = _output_path(args, record_config, kind)
    rig_config_path = args.config or configuration.find_config("rig")
    sim_config_path = args.sim_config or configuration.find_config("sim")
    record_config_path = args.record_config or configuration.find_config("record")
    rig_config = configuration.load(args.config, RigConfig, default_name="rig")
    interactive = sys.stderr.isatty()
    console = Console(show_progress=interactive and not args.json, speak=not args.json or interactive)
    live = open_live(args.live, command="record")
    with StopSignals() as stop, _closing(live):
        rig = rig_from_args(args, need_port_default=True)
        if live is not None:
            from rig.live.pace import pace_to_wall_clock

            if pace_to_wall_clock(rig.clock):
                print("rig record: --live with --sim: the simulated rig runs at real speed", file=sys.stderr, flush=True)
        try:
            sim_config = None
            if rig.is_simulated:  # for the hold angle; stored only when it is this process's simulator
                sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
            stored_sim = sim_config if args.sim else None
            hold = record_config.sim_hold_angle_rad
            if hold is None and sim_config is not None:
                hold = sim_config.hold_angle_rad
            summary = record(
                rig,
                out,
                kind=kind,
                config=record_config,
                telemetry_rate_hz=rig_config.telemetry_rate_hz,
                duration_s=args.duration,
                sim_hold_angle_rad=hold,
                note=args.note,
                configs={"rig": rig_config, "record": record_config, **({"sim": stored_sim} if stored_sim else {})},
                config_files={"rig": rig_config_path, "record": record_config_path, "sim": sim_config_path if stored_sim else None},
                overwrite=args.force,
                stop=stop,
                console=console,
                tap=live.tap() if live is not None else None,
            )
        finally:
            rig.close()
    if live is not None:
        summary["live"] = live.stats()
        for note in live.notes + [live.summary()]:
            print(f"rig record: note: {note}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    if stop.requested:  # a stop that came as the recording ended still ends the program as a stop
        from rig.record.detect import RecordingEnd

        if summary["ended"] != RecordingEnd.INTERRUPTED:
            name = "SIGTERM" if stop.exit_code == 143 else "Ctrl-C"
            print(f"rig record: stopped by {name} as the recording ended; {summary['path']} is complete", file=sys.stderr)
        return stop.exit_code
    return 0


@contextlib.contextmanager
def _closing(live):
    """Close the live server (if any) when the block ends, however it ends."""
    try:
        yield
    finally:
        if live is not None:
            live.close()


def _output_path(args, config: RecordConfig, kind: str) -> Path:
    """The output, checked by `rig.outputs` (never a config read, an existing file only
    with --force, a missing folder created and said) before anything is clamped."""
    from rig.outputs import OutputPlan

    if args.out is None:
        from rig.arguments import utc_stamp

        stamp = utc_stamp()
        out, option = Path(config.out_dir) / f"{kind.replace('_', '-')}-{stamp}.mcap", "the recording"
    else:
        out, option = Path(args.out), "--out"
    if out.suffix.lower() != ".mcap" and not out.is_dir():
        raise UsageError(f"{option} {out}: the recording must be an .mcap file (export CSV with `rig export`)")
    named = [(args.record_config, "record"), (args.config, "rig"), (args.sim_config, "sim")]
    inputs = [given or configuration.find_config(name) for given, name in named]
    return OutputPlan("record", inputs).file(out, option, force=args.force).path


def _print_summary(s: dict) -> None:
    from rig.record.detect import RecordingEnd

    ended = {
        RecordingEnd.DECAYED: "the amplitude decayed into the noise",
        RecordingEnd.DURATION: "--duration reached",
        RecordingEnd.MAX_DURATION: "the configured max_duration_s reached",
        RecordingEnd.INTERRUPTED: "interrupted (the file is complete)",
        RecordingEnd.STEPS_DONE: "all steps done",
    }.get(s["ended"], s["ended"])
    where = f"simulated rig on {s['port']}" if s["simulated"] and "simulated" not in s["port"] else s["port"]
    print(f"recorded {s['path']}  ({s['kind'].replace('_', ' ')}, {where})")
    print(f"  samples    {s['samples']} at {s['rate_hz']:.1f} Hz over {s['duration_s']:.2f} s; ended: {ended}")
    if s["kind"] == "free_vibration":
        print(
            f"  amplitude  {s['amplitude_start_rad']:.4f} rad at the start, {s['amplitude_end_rad']:.4f} rad at the end "
            f"(noise {s['noise_rad']:.2g} rad; released at {s['release_angle_rad']:+.4f} rad)"
        )
    else:
        print(f"  steps      {s['steps']} of {s['step_velocity_m_s']:g} m/s for {s['step_s']:g} s; cart {s['cart_min_m']:+.3f} .. {s['cart_max_m']:+.3f} m")
    print(
        f"  link       {s['dropped_samples']} dropped samples, {s['crc_errors']} CRC errors, "
        f"{s['sequence_gaps']} sequence gaps, faults: {s['faults']}"
    )
    if s.get("warning"):
        print(f"  warning    {s['warning']}")


