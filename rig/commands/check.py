"""`rig check`: is the rig still the rig it was?

    rig check FILE --baseline RESULTS [--rig NAME] [--model M] [--history DB | --no-history] [--json]
    rig check --sim | --port P --baseline RESULTS [--duration S] [--out FILE] ...

FILE (a recording made earlier, CSV or MCAP), or a short clamped free vibration recorded
now on the rig (`rig.record`, into ``logs/check-UTCTIME.mcap`` or --out), is fitted with
the baseline's model over the baseline's amplitude range and compared parameter by
parameter (`rig.check.compare`). The verdict and the table go to stdout (``--json``: one
object), the session to the history database (default logs/history.sqlite) under the
rig's name: --rig, else the recording's (``rig_id`` of configs/rig.yaml when it was
recorded), else the baseline's.

Exit status: 0 ok, 3 drifted, 4 unexplained (run `rig diagnose`); 1 a rig failure, 2 bad
input (a baseline without model fits or with a field of the wrong type, a recording that
does not reach the baseline's amplitudes, no rig name for a CSV, a recording of another
rig than the baseline's, a history database that is not ours), 130/143 after
Ctrl-C/SIGTERM.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import secrets
import sys
from pathlib import Path

from rig.errors import Terminated, UsageError
from rig.jsonable import json_safe
from rig.outputs import DATABASE, INPUT, OUTPUT, FileOption

CHECK_DURATION_S = 20.0
"""A live check records this long after the release when the baseline's window is unknown."""

MAX_CHECK_DURATION_S = 60.0
"""The longest live check recording (a baseline of a whole decay is fitted again over the check's range)."""


def add_parser(subparsers):
    from rig.configuration import SimConfig, option, text_option
    from rig.connect import add_connection_arguments
    from rig.record.config import RecordConfig

    parser = subparsers.add_parser(
        "check",
        help="compare a recording (or one made now) with a baseline: ok, drifted or unexplained",
        description=(
            "Fit the baseline's friction model to a free vibration (FILE, or a short one recorded now "
            "with --sim or --port) over the baseline's amplitude range, compare every parameter with "
            "the baseline in its units and in combined standard errors, say whether the rig is ok, has "
            "drifted (and what that likely means) or no longer fits its model (run rig diagnose), and "
            "append the session to the rig's history. Exit 0 ok, 3 drifted, 4 unexplained."
        ),
    )
    parser.add_argument(
        "file", nargs="?", type=FileOption(INPUT, "recording", "recording"), metavar="FILE",
        help="a recording made earlier (CSV t,theta or MCAP)",
    )
    add_connection_arguments(parser)
    parser.add_argument(
        "--baseline", required=True, type=FileOption(INPUT, "results", "results"), metavar="RESULTS",
        help="the results file of the rig as it was (rig identify RECORDING --out RESULTS)",
    )
    parser.add_argument("--model", metavar="M", help="the baseline's model to compare (default: its best fit)")
    parser.add_argument("--rig", metavar="NAME", type=text_option(name=True), help="the rig's name (default: the recording's rig_id, else the baseline's)")
    parser.add_argument(
        "--recorded", metavar="UTC",
        help="when FILE was recorded (ISO 8601), for a CSV that does not say (refused for a recording that says); default: the recording's own time",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--history", type=FileOption(DATABASE, "history database", "history"), metavar="DB",
        help="history database to append to (default logs/history.sqlite)",
    )
    where.add_argument("--no-history", action="store_true", help="do not append the session to a history")
    parser.add_argument(
        "--duration", type=option((RecordConfig, "max_duration_s")), metavar="S",
        help="--sim/--port: seconds to record after the release (default: 1.1 x the baseline's window + 0.5 s, at most "
        f"{MAX_CHECK_DURATION_S:g} s)",
    )
    parser.add_argument(
        "--out", type=FileOption(OUTPUT, "recording", suffix=".mcap"), metavar="FILE",
        help="--sim/--port: the recording (default logs/check-UTCTIME.mcap)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out recording")
    parser.add_argument(
        "--sim-seed", type=option((SimConfig, "seed"), integer=True), metavar="N",
        help="--sim: the simulator's noise seed (default: a new one each check, stored in the recording)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args) -> int:
    from rig.check.compare import check_record, load_baseline
    from rig.check.session import check_session, firmware_note, recording_identity, same_rig
    from rig.history.store import DEFAULT_PATH, open_history
    from rig.records import load_record

    live = bool(args.sim or args.port)
    if live and args.file:
        raise UsageError("give a recording FILE or --sim/--port (record one now), not both")
    if not live and not args.file:
        raise UsageError("give a recording FILE, or --sim or --port P to record one now")
    if not live and (args.duration is not None or args.out):
        raise UsageError("--duration and --out are for a recording made now (--sim or --port)")
    if not live and (args.config or args.sim_config):
        raise UsageError("--config and --sim-config set up a recording made now (--sim or --port): a FILE is checked as it is")
    if args.sim_seed is not None and not args.sim:
        raise UsageError("--sim-seed is for the simulated rig: give --sim")
    from rig import configuration
    from rig.commands import check_balance
    from rig.outputs import OutputPlan

    if not live and check_balance.is_balance_run(args.file):  # a balance log: its online estimates
        return check_balance.run(args)
    recorded = iso_utc(args.recorded, "--recorded") if args.recorded else None
    named = [(args.config, "rig"), (args.sim_config, "sim"), (None, "record")]
    plan = OutputPlan("check", [args.file, args.baseline, *(given or configuration.find_config(name) for given, name in named)])
    if not args.no_history:
        plan.database(args.history or DEFAULT_PATH, "--history" if args.history else "the history")
    baseline = load_baseline(args.baseline, args.model)
    if live:  # the rig is known before anything is recorded: --rig, else rig_id of the rig config
        from rig import configuration
        from rig.configuration import RigConfig

        rig_id = args.rig or configuration.load(args.config, RigConfig, default_name="rig").rig_id
        where = "--sim" if args.sim else f"--port {args.port}"
        same_rig(rig_id, baseline, where, "--rig" if args.rig else "rig_id of the rig config", given=bool(args.rig))
    if live and recorded:
        raise UsageError("--recorded says when a FILE made earlier was recorded; a recording made now has its own time")
    if not live:
        identity = recording_identity(args.file)
        recorded_time(recorded, identity["recorded_utc"], args.file)  # refused before any fit
        name = _rig_of(args, identity, baseline, args.file)
    history = None if args.no_history else open_history(args.history or DEFAULT_PATH)
    try:
        path = _record_now(args, baseline, plan) if live else args.file
        record = load_record(path)
        if live:
            identity = recording_identity(path)
            name = _rig_of(args, identity, baseline, path)
        check = check_record(record, baseline)
        for note in (_rig_note(args, identity, baseline, name, path), firmware_note(identity["firmware_id"], baseline)):
            if note:
                check.notes.append(note)
        session_id = None
        if history is not None:
            session = check_session(
                check, rig_id=name, firmware_id=identity["firmware_id"],
                recorded_utc=recorded_time(recorded, identity["recorded_utc"], path),
            )
            session_id = history.append(session)
    finally:
        if history is not None:
            history.close()
    if args.json:
        out = check.to_json()
        out["rig_id"] = name
        out["history"] = None if history is None else {"path": str(history.path), "session": session_id}
        print(json.dumps(json_safe(out), indent=2))
    else:
        print(format_check(check, name))
        if history is not None:
            print(f"  history: {history.path} (session {session_id})")
    return check.exit_code


def _rig_of(args, identity: dict, baseline, path) -> str:
    """The rig the session is filed under (`rig.check.session.rig_name`), refused when it
    is not the baseline's (`same_rig`)."""
    from rig.check.session import rig_name, same_rig

    if args.no_history:
        name = args.rig or identity["rig_id"] or baseline.rig_id or "unnamed"
    else:
        name = rig_name(args.rig, identity["rig_id"], baseline.rig_id, str(path))
    how = "--rig" if args.rig else "its rig_id" if identity["rig_id"] else "the baseline's"
    same_rig(name, baseline, str(path), how, given=bool(args.rig))
    return name


def _rig_note(args, identity: dict, baseline, name: str, path) -> str | None:
    """The note of a check --rig asked for against another rig's baseline, or of a
    --rig that renames the rig the recording says it is."""
    from rig.check.session import same_rig

    note = same_rig(name, baseline, str(path), "--rig", given=True)
    if note is None and args.rig and identity["rig_id"] and identity["rig_id"] != args.rig:
        note = f"the recording says it is of rig {identity['rig_id']}; filed under --rig {args.rig}"
    return note


def iso_utc(text: str, option: str) -> str:
    """``text`` (ISO 8601, UTC when no zone is given) as UTC ISO text; UsageError if not a time."""
    try:
        moment = datetime.datetime.fromisoformat(text)
    except ValueError:
        raise UsageError(f"{option} {text!r}: not an ISO 8601 time (e.g. 2026-03-01T09:30:00+00:00)") from None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=datetime.timezone.utc)
    return moment.astimezone(datetime.timezone.utc).isoformat(timespec="seconds")


def recorded_time(given: str | None, own: str | None, path) -> str | None:
    """When the recording at ``path`` was made: its ``own`` time, or --recorded ``given``
    (already `iso_utc`) for a recording that does not say; `UsageError` when both are
    there and differ (--recorded never overrides a recording's own time)."""
    if given is None or own is None:
        return given or own
    try:
        same = iso_utc(own, "the recording's time") == given
    except UsageError:
        same = False
    if not same:
        raise UsageError(
            f"--recorded {given}: {path} says it was recorded at {own}; --recorded is for a recording that "
            "does not say (a CSV): leave it out"
        )
    return own


def _record_now(args, baseline, plan) -> Path:
    """A short clamped free vibration on the rig (`rig.record`), as `rig record` makes it."""
    from rig import configuration
    from rig.configuration import RigConfig, SimConfig
    from rig.connect import open_rig, rig_from_args
    from rig.console import Console, StopSignals
    from rig.record import FREE_VIBRATION, record
    from rig.record.config import RecordConfig

    duration = args.duration
    if duration is None:
        window = baseline.window_s
        # A little longer than the baseline's window, so the check covers its amplitudes.
        duration = min(1.1 * (window[1] - window[0]) + 0.5, MAX_CHECK_DURATION_S) if window else CHECK_DURATION_S
    if not (duration > 0 and math.isfinite(duration)):
        raise UsageError(f"--duration must be a positive number of seconds, got {duration!r}")
    record_config = configuration.load(None, RecordConfig, default_name="record")
    if args.out:
        out = Path(args.out)
    else:
        from rig.arguments import utc_stamp

        stamp = utc_stamp()
        out = Path(record_config.out_dir) / f"check-{stamp}.mcap"
    if out.suffix.lower() != ".mcap":
        raise UsageError(f"--out {out}: the recording must be an .mcap file")
    plan.file(out, "--out", force=args.force)  # the plan holds every input and the history
    rig_config = configuration.load(args.config, RigConfig, default_name="rig")
    interactive = sys.stderr.isatty()
    console = Console(prefix="rig check: ", show_progress=interactive and not args.json, speak=True)
    sim_config = None
    if args.sim:
        # A check is a new recording: new noise (the seed is stored in the log's config.sim).
        sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
        sim_config = dataclasses.replace(sim_config, seed=args.sim_seed if args.sim_seed is not None else secrets.randbits(31))
    with StopSignals() as stop:
        if args.sim:
            rig = open_rig(sim=True, rig_config=rig_config, sim_config=sim_config, sim_firmware=args.sim_firmware)
        else:
            rig = rig_from_args(args, need_port_default=True)
        try:
            if rig.is_simulated and sim_config is None:
                sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
            record(
                rig,
                out,
                kind=FREE_VIBRATION,
                config=record_config,
                telemetry_rate_hz=rig_config.telemetry_rate_hz,
                duration_s=duration,
                sim_hold_angle_rad=record_config.sim_hold_angle_rad or (sim_config.hold_angle_rad if sim_config else None),
                note=f"rig check against {args.baseline}",
                overwrite=args.force,
                configs={"rig": rig_config, "record": record_config, **({"sim": sim_config} if args.sim else {})},
                stop=stop,
                console=console,
            )
        finally:
            rig.close()
    console.done()
    if stop.requested:  # stopped while recording (or as it ended): no check
        raise Terminated() if stop.exit_code == 143 else KeyboardInterrupt()
    return out


def format_check(check, rig_id: str) -> str:
    """The table and verdict `rig check` prints."""
    from rig.identify.fit import UNITS

    b = check.baseline
    lines = [f"{check.source}: rig {rig_id}, checked against {b.path} ({b.model} model)"]
    if check.window_s is not None:
        span = ""
        if check.amplitude is not None:
            span = f", swings {check.amplitude.low:.3g} to {check.amplitude.high:.3g} rad"
        lines.append(f"  window {check.window_s[0]:.3f} to {check.window_s[1]:.3f} s{span}")
    if check.sigma_rad is not None:
        lines.append(f"  sigma {check.sigma_rad:.4g} rad (baseline {b.sigma_rad:.4g} rad)")
    if check.differences:
        lines.append(f"  {'parameter':18} {'baseline':>22} {'now':>22} {'difference':>20} {'z':>7}")
        for d in check.differences:
            unit = UNITS.get(d.term, "")
            then = _value(d.baseline, d.baseline_stderr)
            now = _value(d.now, d.now_stderr)
            relative = f" ({d.relative * 100:+.2g}%)" if d.relative is not None else ""
            z = f"{d.z:+.2f}" if d.z is not None else "-"
            flag = " <" if d.drifted else ""
            lines.append(f"  {d.term + ' ' + unit:18} {then:>22} {now:>22} {d.difference:+10.3g}{relative:>10} {z:>7}{flag}")
    lines.append(f"  verdict: {check.text}")
    lines.extend(f"  note: {note}" for note in check.notes)
    return "\n".join(lines)


def _value(value: float, stderr: float | None) -> str:
    return f"{value:.5g} +- {stderr:.2g}" if stderr is not None else f"{value:.5g}"


__all__ = ["add_parser", "format_check", "iso_utc", "run"]
