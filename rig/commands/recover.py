"""`rig recover IN --out OUT`: rebuild a complete, indexed MCAP from a recording cut short.

For a log whose recorder was killed (SIGKILL, power loss, crash): reads IN as a stream,
copies every schema, channel, message, metadata record and attachment that reached the
disk into OUT (complete, indexed, CRCs), and says how many messages per channel were
kept, the time span, and where reading stopped. With --json prints one JSON object.

Failure modes (exit 2): IN missing, empty, not MCAP, or without a single readable
message; OUT exists (without --force), is IN itself (by path or inode: never, even with
--force), or cannot be created (`rig.outputs`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from rig.errors import UsageError
from rig.outputs import INPUT, OUTPUT, FileOption, OutputPlan


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "recover",
        help="rebuild a complete MCAP file from a recording cut short",
        description=(
            "Read a truncated MCAP recording (the recorder was killed or the machine lost "
            "power) as a stream and write every message that reached the disk into a new, "
            "complete and indexed file. The input is not changed."
        ),
    )
    parser.add_argument("input", type=FileOption(INPUT, "recording", "mcap"), metavar="IN", help="the damaged .mcap file")
    parser.add_argument("--out", type=FileOption(OUTPUT, "recording", suffix=".mcap"), metavar="OUT", required=True, help="the new .mcap file")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args) -> int:
    from rig.logio import recover

    out = Path(args.out)
    if out.suffix.lower() != ".mcap":
        raise UsageError(f"--out {out}: the recovered file must be an .mcap file")
    OutputPlan("recover", [args.input]).file(out, "--out", force=args.force)
    report = recover(args.input, out, overwrite=args.force)
    span = 0.0
    if report.first_log_time_ns is not None and report.last_log_time_ns is not None:
        span = (report.last_log_time_ns - report.first_log_time_ns) * 1e-9
    if args.json:
        print(json.dumps({**dataclasses.asdict(report), "span_s": span}))
        return 0
    state = "complete input, copied whole" if report.complete else report.stopped_by
    print(f"recovered {report.output} from {report.source} ({state})")
    print(f"  {report.messages} messages over {span:.2f} s: " + ", ".join(f"{t} {n}" for t, n in sorted(report.per_topic.items())))
    print(f"  {report.metadata} metadata records, {report.attachments} attachments")
    return 0
