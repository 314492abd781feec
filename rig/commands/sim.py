"""`rig sim --pty`: serve the simulated rig on a pseudo-terminal until killed.

Prints the port path (with --json, the first line is {"port": "/dev/pts/N"}) and serves
in real time; any serial client, `rig status/record/balance --port PATH` included, talks
to it as to hardware. SIGINT/SIGTERM stop it cleanly.
"""

from __future__ import annotations

import dataclasses
import json
import sys

from rig import config as configuration
from rig.config import SimConfig
from rig.console import StopSignals


def add_parser(subparsers):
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
    parser.add_argument("--sim-config", metavar="FILE", help="simulated rig config (default configs/sim.yaml)")
    parser.add_argument("--start-angle", type=float, metavar="RAD", help="initial pendulum angle, rad (pi = upright)")
    parser.add_argument("--json", action="store_true", help='print {"port": PATH} as the first line')
    return parser


def run(args) -> int:
    from rig.sim.pty_server import PtyServer

    sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
    if args.start_angle is not None:
        sim_config = dataclasses.replace(sim_config, start_angle_rad=args.start_angle)
    server = PtyServer(sim_config)

    if args.json:
        print(json.dumps({"port": server.port}), flush=True)
    else:
        print(f"simulated rig serving on {server.port} (Ctrl-C to stop)", flush=True)
        print(f"try: rig status --port {server.port}", file=sys.stderr, flush=True)
    try:
        with StopSignals(lambda _signum: server.request_stop(), second_interrupt_raises=False):
            server.serve_forever()
    finally:
        server.stop()
    return 0

