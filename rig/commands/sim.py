"""`rig sim --pty`: serve the simulated rig on a pseudo-terminal until killed.

Prints the port path (with --json, the first line is {"port": "/dev/pts/N"}) and serves
in real time, with the Python device logic or (``--firmware c``) the C firmware core; any serial client, `rig status/record/balance --port PATH` included, talks
to it as to hardware. SIGINT/SIGTERM stop it cleanly (exit 0); a simulated plant that diverges ends it with one
line and exit 1 (its clients see the link go silent). ``--live [[HOST:]PORT]`` serves
its telemetry (the frames it sends, decoded) and its true state (``/sim/state``) to
Foxglove (`rig.live`).
"""

from __future__ import annotations

import dataclasses
import json
import sys

from rig import configuration
from rig.configuration import SimConfig, option
from rig.console import StopSignals
from rig.live.options import open_live
from rig.outputs import INPUT, FileOption


def add_parser(subparsers):
    from rig.live.options import add_live_argument

    parser = subparsers.add_parser(
        "sim",
        help="serve the simulated rig on a pseudo-terminal",
        description=(
            "Serve the simulated rig (the paper's eqs. (1)-(2), configs/sim.yaml) on a "
            "pseudo-terminal in real time. It speaks the real wire protocol, so every "
            "command works against it with --port PATH. Runs until Ctrl-C or SIGTERM, "
            "then exits 0. "
            "(For in-process use, the other commands take --sim instead.)"
        ),
    )
    parser.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (the default and only mode; accepted for clarity)")
    from rig.arguments import config_file_value, config_value, raw_loaded, shown_default

    shown_default(
        parser.add_argument(
            "--sim-config", type=FileOption(INPUT, "config", "config:sim"), metavar="FILE",
            help="simulated rig config (default: %(shown_default)s)",
        ),
        config_file_value("sim"),
    )
    shown_default(
        parser.add_argument(
            "--start-angle", type=option((SimConfig, "start_angle_rad")), metavar="RAD",
            help="initial pendulum angle, rad (pi = upright; default: %(shown_default)s)",
        ),
        config_value("sim", raw_loaded(SimConfig, "sim"), "start_angle_rad", "rad"),
    )
    parser.add_argument(
        "--firmware", choices=("python", "c"), metavar="{python,c}",
        help="the device logic behind the simulated plant: python, or c (the C firmware core of firmware/, "
        "built on first use with the system's C compiler); default: the sim config's firmware key (python)",
    )
    parser.add_argument("--json", action="store_true", help='print {"port": PATH} as the first line')
    add_live_argument(parser, sim_note=False)
    return parser


def run(args) -> int:
    from rig.sim.pty_server import PtyServer

    sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
    if args.start_angle is not None:
        sim_config = dataclasses.replace(sim_config, start_angle_rad=args.start_angle)
    live = open_live(args.live, command="sim")
    try:
        server = PtyServer(sim_config, firmware=args.firmware)
        if live is not None:
            from rig.live.feeds import SimFeed

            server.observer = SimFeed(live, sim_config.counts_per_turn).observe
        logic = "the C firmware core" if server.device.firmware_name == "c" else "the Python device logic"
        if args.json:
            print(json.dumps({"port": server.port}), flush=True)
            print(f"rig sim: device logic: {logic}", file=sys.stderr, flush=True)
        else:
            print(f"simulated rig serving on {server.port} (Ctrl-C to stop)", flush=True)
            print(f"rig sim: device logic: {logic}; try: rig status --port {server.port}", file=sys.stderr, flush=True)
        try:
            with StopSignals(lambda _signum: server.request_stop(), second_interrupt_raises=False):
                server.serve_forever()
        finally:
            server.stop()
        if server.failure is not None:
            raise server.failure
    finally:
        if live is not None:
            live.close()
            print(f"rig sim: {live.summary()}", file=sys.stderr, flush=True)
    return 0

