"""`rig export FILE.mcap --csv OUT`: a recording's telemetry as CSV.

Writes the samples the identifier uses (from the release, or the first drive step, to
the end of the recording) with the header ``t,alpha,u,x[,v]`` (s, rad with 0 = hanging,
m/s, m, m/s); `rig identify` and every other command read that CSV back like the MCAP
file. ``--all`` writes every sample of the log instead.

Failure modes (exit 2): the input missing, not a complete MCAP recording (the message
says to run `rig recover` on a file cut short) or without telemetry; OUT exists
(without --force) or cannot be created.
"""

from __future__ import annotations

import json
from pathlib import Path

from rig.errors import UsageError
from rig.logio import export_csv


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "export",
        help="write a recording's telemetry as CSV (t,alpha,u,x[,v])",
        description=(
            "Export an MCAP recording to CSV with columns t (s, from the release), alpha "
            "(rad, 0 = hanging), u (commanded cart velocity, m/s), x (cart position, m) and "
            "v (cart velocity, m/s, when the drive measures it)."
        ),
    )
    parser.add_argument("input", metavar="FILE.mcap", help="the recording")
    parser.add_argument("--csv", metavar="OUT", required=True, help="the CSV file to write")
    parser.add_argument("--all", action="store_true", help="every sample of the log, not only the recorded window")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args) -> int:
    if args.csv == args.input:
        raise UsageError("--csv must name a new file, not the recording itself")
    if Path(args.csv).exists() and not args.force:
        raise UsageError(f"--csv {args.csv}: already exists; choose another name or pass --force to replace it")
    rows = export_csv(args.input, args.csv, overwrite=args.force, whole=args.all)
    if args.json:
        print(json.dumps({"path": args.csv, "rows": rows, "source": args.input}))
    else:
        print(f"wrote {rows} rows to {args.csv} (t,alpha,u,x[,v] from {args.input})")
    return 0
