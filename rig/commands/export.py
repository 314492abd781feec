"""`rig export FILE.mcap --csv OUT`: a recording's telemetry as CSV.

Writes the samples the identifier uses (from the release, or the first drive step, to
the end of the recording) with the header ``t,alpha,u,x[,v]`` (s, rad with 0 = hanging,
m/s, m, m/s); `rig identify` and every other command read that CSV back like the MCAP
file. ``--all`` writes every sample of the log instead. A balance log (`rig balance`,
/balance/tick) is written tick by tick, one column per tick field.

Failure modes (exit 2): the input missing, not a complete MCAP recording (the message
says to run `rig recover` on a file cut short) or without telemetry; OUT exists
(without --force) or cannot be created.
"""

from __future__ import annotations

import json
from pathlib import Path

from rig.errors import UsageError
from rig.logio.export import write_csv


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "export",
        help="write a recording's telemetry as CSV (columns t, alpha, u, x, and v when measured)",
        description=(
            "Export an MCAP recording to CSV with columns t (s, from the release), alpha "
            "(rad, 0 = hanging), u (commanded cart velocity, m/s), x (cart position, m) and, "
            "only when the drive measures it, v (cart velocity, m/s). A balance log from `rig "
            "balance` is written tick by tick, one column per field of /balance/tick. The "
            "summary line names the columns written."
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
    rows, columns = write_csv(args.input, args.csv, overwrite=args.force, whole=args.all)
    if args.json:
        print(json.dumps({"path": args.csv, "rows": rows, "columns": columns, "source": args.input}))
    else:
        print(f"wrote {rows} rows to {args.csv} (columns {','.join(columns)} from {args.input})")
    return 0
