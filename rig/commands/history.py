"""`rig history`: each parameter of a rig over time, and the rig of a fleet that stands out.

    rig history [--history DB ...] [--rig NAME] [--plots DIR] [--json]

Reads one history database (default logs/history.sqlite, what `rig check` and
`rig identify --history` append to) or several (``--history`` again for each: one per lab,
merged here), and prints a table per rig (every session: when, kind, verdict, each
model's parameters +- standard error, sigma, the recording), then the fleet comparison
(`rig.history.view.fleet_outliers`). ``--plots DIR`` writes a PNG per model and
parameter with error bars; ``--json`` prints one object instead.

Failure modes (one line, exit 2): a database that is missing, not ours or newer
(`rig.history.HistoryError`), a --rig with no sessions, a plot folder that cannot be
written. A session whose fields have the wrong type (text or a blob in a number column)
is left out with a note on stderr (`rig.history.view.usable_sessions`).
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict

from rig.arguments import hidden_alias
from rig.errors import UsageError
from rig.jsonable import json_safe
from rig.outputs import DATABASE, FOLDER, FileOption


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "history",
        help="each parameter of a rig over time (table, plots), and the rig of a fleet that stands out",
        description=(
            "Show the sessions of the history database(s) that rig check and rig identify --history "
            "append to: a table per rig with every parameter and its standard error, a plot per "
            "parameter over time with error bars (--plots), and which rig's friction stands out of the fleet."
        ),
    )
    history = parser.add_argument(
        "--history", action="append", type=FileOption(DATABASE, "history database", "history"), metavar="DB",
        help="the history database (default: logs/history.sqlite); give --history again to merge several",
    )
    hidden_alias(parser, history, "--db")
    from rig.configuration import text_option

    parser.add_argument("--rig", metavar="NAME", type=text_option(name=True), help="only this rig's sessions (the fleet comparison still uses all)")
    parser.add_argument("--plots", type=FileOption(FOLDER, "folder"), metavar="DIR", help="write a PNG per model and parameter into DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args) -> int:
    from rig.history.store import DEFAULT_PATH, open_history
    from rig.history.view import fleet_outliers, format_table, plot_series, usable_sessions
    from rig.outputs import OutputPlan

    paths = list(dict.fromkeys(str(p) for p in (args.history or [DEFAULT_PATH])))  # a database named twice is read once
    plan = OutputPlan("history")
    for path in dict.fromkeys(paths):
        plan.add_input(path)  # read (a database of an older schema is migrated in place)
    if args.plots:
        plan.folder(args.plots, "--plots", writes=("*.png",))
    sessions, notes = [], []
    for path in dict.fromkeys(paths):
        with open_history(path, create=False) as history:
            kept, left_out = usable_sessions(history.sessions(), str(path))
        sessions.extend(kept)
        notes.extend(left_out)
    for note in notes:
        print(f"rig history: note: {note}", file=sys.stderr)
    shown = [s for s in sessions if args.rig is None or s.rig_id == args.rig]
    if args.rig is not None and not shown:
        known = ", ".join(sorted({s.rig_id for s in sessions})) or "none"
        raise UsageError(f"--rig {args.rig}: no sessions of that rig in {', '.join(paths)} (rigs: {known})")
    outliers, note = fleet_outliers(sessions)
    plots = [str(p) for p in plot_series(shown, args.plots)] if args.plots else []
    if args.json:
        payload = {
            "databases": list(paths),
            "sessions": [_session_json(s) for s in shown],
            "fleet": {"outliers": [asdict(o) | {"sentence": o.sentence()} for o in outliers], "note": note},
            "plots": plots,
            "notes": notes,
        }
        print(json.dumps(json_safe(payload), indent=2))
        return 0
    rigs = sorted({s.rig_id for s in sessions})
    print(f"{', '.join(paths)}: {_count(len(sessions), 'session')} of {_count(len(rigs), 'rig')}")
    if shown:
        print(format_table(shown))
    else:
        print("  no sessions yet (rig check and rig identify --history append them)")
    print("fleet: " + (note or ("; ".join(o.sentence() for o in outliers) if outliers else "no rig stands out")))
    for path in plots:
        print(f"  plot: {path}")
    return 0


def _session_json(s) -> dict:
    out = asdict(s)
    out["models"] = {
        name: {"sigma": fit.sigma_rad, "ljung_box_p": fit.ljung_box_p, "parameters": {t: asdict(e) for t, e in fit.parameters.items()}}
        for name, fit in s.models.items()
    }
    out["comparisons"] = {t: asdict(c) for t, c in s.comparisons.items()}
    return out


__all__ = ["add_parser", "run"]


def _count(n: int, thing: str) -> str:
    """``n`` things, in the singular for one: "1 rig", "2 rigs"."""
    return f"{n} {thing}{'' if n == 1 else 's'}"
