"""`rig export FILE.mcap --out OUT.csv`: a recording's telemetry as CSV.

Writes the samples the identifier uses (from the release, or the first drive step, to
the end of the recording) with the header ``t,theta,u,x[,v]`` (s, rad from hanging: 0
hanging, pi upright, m/s, m, m/s); `rig identify` and every other command read that CSV
back like the MCAP file (``--csv``, the option's earlier name, still works). ``--all`` writes every sample of the log instead. A balance log
(`rig balance`, /balance/tick) is written tick by tick, one column per tick field.

``--out -`` writes the CSV to standard output and the summary to stderr; a closed standard
output is refused (exit 2), one that cannot be written (a full disk) is one line (exit 1),
and a reader that stops reading (``| head``) ends it quietly (exit 141, as SIGPIPE would).

Failure modes (exit 2): the input missing, not a complete MCAP recording (the message
says to run `rig recover` on a file cut short) or without telemetry; OUT is the input,
exists (without --force) or cannot be created (`rig.outputs`).
"""

from __future__ import annotations

import json
import sys

from rig.arguments import hidden_alias
from rig.errors import LogWriteError, UsageError
from rig.outputs import INPUT, OUTPUT, FileOption


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "export",
        help="write a recording's telemetry as CSV (columns t, theta, u, x, and v when measured)",
        description=(
            "Export an MCAP recording to CSV with columns t (s, from the release), theta "
            "(rad from hanging: 0 hanging, pi upright), u (commanded cart velocity, m/s), x (cart position, m) and, "
            "only when the drive measures it, v (cart velocity, m/s). A balance log from `rig "
            "balance` is written tick by tick, one column per field of /balance/tick. The "
            "summary line names the columns written."
        ),
    )
    parser.add_argument("input", type=FileOption(INPUT, "recording", "mcap"), metavar="FILE.mcap", help="the recording")
    out = parser.add_argument(
        "--out", type=FileOption(OUTPUT, "CSV", suffix=".csv"), metavar="OUT.csv",
        help="the CSV file to write (required), or - for standard output (the summary then goes to stderr)",
    )
    hidden_alias(parser, out, "--csv")
    parser.add_argument("--all", action="store_true", help="every sample of the log, not only the recorded window")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args) -> int:
    from rig.logio.export import write_csv
    from rig.outputs import STDOUT, OutputPlan

    if args.out is None:
        raise UsageError("give --out OUT.csv, the CSV to write (or --out - for standard output)")
    to_stdout = args.out == STDOUT
    if to_stdout:
        if args.force:
            raise UsageError("--force replaces an existing --out file; standard output (-) needs none")
        if sys.stdout is None:
            raise UsageError("--out -: standard output is closed: give --out FILE, or run it with its output to a file or a pipe")
        try:
            rows, columns = write_csv(args.input, sys.stdout.buffer, whole=args.all)
        except BrokenPipeError:
            raise  # the reader stopped reading (`| head`): the CLI leaves quietly
        except OSError as exc:
            raise LogWriteError(f"--out -: cannot write to standard output: {exc.strerror or exc}") from None
        summary = sys.stderr
    else:
        from rig.arguments import check_suffix

        plan = OutputPlan("export", [args.input])
        plan.refuse_inputs(args.out, "--out")  # an input by another name is refused as such first
        check_suffix(args.out, "--out", "CSV", ".csv", " (or - for standard output)")
        plan.file(args.out, "--out", force=args.force)
        rows, columns = write_csv(args.input, args.out, overwrite=True, whole=args.all)
        summary = sys.stdout
    shown = "standard output" if to_stdout else args.out
    if args.json:
        print(json.dumps({"path": args.out, "rows": rows, "columns": columns, "source": args.input}), file=summary)
    else:
        print(f"wrote {rows} rows to {shown} (columns {','.join(columns)} from {args.input})", file=summary)
    return 0
