"""`rig identify`: the pendulum's friction models (and the drive constant) from recordings.

    rig identify FILE... [--model linear,coulomb,cubic] [--length L] [--start S --end E]
                 [--method default|paper] [--out results.yaml [--force]] [--plots DIR]
                 [--json] [--joint] [--drive FILE]

Each FILE (CSV t,theta[,...] or MCAP) is identified on its free-vibration window (found
automatically unless --start/--end give it); several files run in a process pool, or
with --joint as one fit with shared friction and per-recording initial states. --drive
fits the drive constant a of eq. (1) from t,u,x data. --out writes the parameters the
other commands read (rig.results), --plots the figures, --json one JSON object (a list
for several files without --joint). Progress goes to stderr when it is a terminal.

An existing --out file is updated, not replaced (`OUT_RULE`): what this call identifies
replaces what the file held, and a drive constant identified earlier is kept (with a
note on stderr) unless --drive gives a new one. --force replaces the file outright.

Several files, or a folder or pattern, are a batch: what is by its kind not a free
vibration (a drive-step or balance log, drive data or balance ticks as CSV:
`rig.records.not_a_free_vibration`) is skipped, one line on stderr each naming the file
and why, and is not a failure; a damaged or cut-off recording stays one (exit 2: it needs
`rig recover`). A single file named alone is never skipped: it is an error when it is not
a free vibration.

Failure modes: every bad argument or recording is a UsageError/DataError (one line,
exit code 2) naming the argument or file; a diverging fit is a ModelError (exit code 1).
A batch exits with the largest exit code of its failures (0 when only skips).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from rig.arguments import cores_value, hidden_alias, shown_default
from rig.configuration import JOBS, SimPlantConfig, option, scheduler_option, text_option
from rig.console import Console
from rig.errors import UsageError
from rig.jsonable import json_safe
from rig.outputs import DATABASE, FOLDER, INPUT, OUTPUT, FileOption

OUT_RULE = (
    "If RESULTS exists it is updated: the friction fit is replaced, and a drive constant "
    "identified earlier is kept (said on stderr) unless --drive gives a new one; "
    "--force replaces the file outright."
)


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "identify",
        help="identify friction (linear, Coulomb, cubic) and the drive constant from recordings",
        description=(
            "Fit the paper's friction models to free-vibration recordings (CSV t,theta or MCAP), "
            "with the stiffness fitted unless --length fixes it; optionally the drive constant "
            "from drive-step data."
        ),
    )
    parser.add_argument(
        "files",
        nargs="*",
        type=FileOption(INPUT, "recording", "recording", folders=True),
        metavar="FILE",
        help=(
            "free-vibration recordings (.csv or .mcap), folders of them (searched recursively) or glob patterns; "
            "several are a batch, which skips and names what is not a free vibration (balance logs, drive steps)"
        ),
    )
    model = parser.add_argument(
        "--model",
        default="linear,coulomb,cubic",
        metavar="MODEL[,MODEL...]",
        help="the friction model to fit, or several comma-separated: any of linear, coulomb, cubic (default: %(default)s)",
    )
    hidden_alias(parser, model, "--models")
    parser.add_argument("--length", type=option((SimPlantConfig, "length_m")), metavar="L", help="bar length in m: fixes k = 3g/(2L)")
    parser.add_argument(
        "--start", type=option(), metavar="S", help="window start, s (default: the release, found where the bar leaves its rest)",
    )
    parser.add_argument(
        "--end", type=option(), metavar="E", help="window end, s (default: where the motion has died into the noise, found)",
    )
    parser.add_argument(
        "--method", default="default",
        help="default (fast, unbiased) or paper (the fit as published); default: %(default)s",
    )
    parser.add_argument(
        "--out", type=FileOption(OUTPUT, "results file", "results", suffix=".yaml"),
        metavar="RESULTS", help="write the identified parameters (YAML) here. " + OUT_RULE
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="with --out: replace an existing results file outright (an identified drive constant is dropped)",
    )
    parser.add_argument(
        "--plots", type=FileOption(FOLDER, "folder"), metavar="DIR",
        help="write PNG figures into DIR (STEM_*.png; in a batch, a later recording of the same name STEM-2_*.png)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--joint", action="store_true", help="one parameter set across all FILEs")
    parser.add_argument(
        "--drive",
        type=FileOption(INPUT, "recording", "drive"),
        metavar="FILE",
        help=(
            "drive-step data (`rig record --drive-step`, or CSV t,u,x: s, commanded m/s, m): fit the "
            "drive constant a and when, within a sample interval, a new command took effect (u[i] "
            "is the command in effect at t[i], as the rig's telemetry reports it)"
        ),
    )
    add_batch_arguments(parser)
    add_history_arguments(parser)
    return parser


def add_history_arguments(parser) -> None:
    """--rig and --history: whose recordings these are, and the history they go to."""
    parser.add_argument(
        "--rig", metavar="NAME", type=text_option(name=True),
        help="the rig's name, stored with --out and --history (default: the recording's rig_id; a CSV has none)",
    )
    parser.add_argument(
        "--history", type=FileOption(DATABASE, "history database", "history"), metavar="DB",
        help="append each recording's identification to this history database (rig history shows it)",
    )
    parser.add_argument(
        "--recorded", metavar="UTC",
        help="with --history: when the recordings were made (ISO 8601), for CSVs that do not say",
    )


def add_batch_arguments(parser) -> None:
    """--jobs and --scheduler: where several recordings are analysed (rig.batch)."""
    shown_default(
        parser.add_argument(
            "--jobs", type=option(JOBS, integer=True), metavar="N",
            help="several recordings: local worker processes, 1 to 1024 (default: %(shown_default)s)",
        ),
        cores_value,
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        type=scheduler_option,
        help=(
            "several recordings: run them on the Dask cluster at ADDRESS (tcp://host:8786; needs the extra "
            "rig[dask], and the files visible to its workers) instead of local worker processes"
        ),
    )


def _check_args(args) -> None:
    from rig.batch import expand_inputs, is_batch, report_skipped, skip_by_kind
    from rig.identify.models import METHODS, parse_models

    if not args.files and not args.drive:
        raise UsageError("give at least one recording FILE (or --drive FILE)")
    args.model_names = parse_models(args.model)
    if args.method not in METHODS:
        raise UsageError(f"--method: unknown method {args.method!r} (known: {', '.join(METHODS)})")
    if args.length is not None and not (math.isfinite(args.length) and args.length > 0):
        raise UsageError(f"--length: must be a positive length in metres, got {args.length!r}")
    if args.start is not None and args.end is not None and not args.end > args.start:
        raise UsageError(f"--start/--end: the window [{args.start}, {args.end}] s is empty")
    if args.joint and args.method == "paper":
        raise UsageError("--joint works with the default method only")
    if args.out and len(args.files) > 1 and not args.joint:  # by the arguments: several files are a batch, whatever is skipped
        raise UsageError("--out with several recordings needs --joint (one parameter set to write)")
    if args.force and not args.out:
        raise UsageError("--force replaces an existing --out file: give --out RESULTS too")
    if args.force and not args.files:
        raise UsageError(
            "--force with --drive alone has nothing to replace the results with: give a recording FILE too"
        )
    args.skipped = []
    args.batch = False  # decided by the arguments, before any skip: a folder of one recording is a batch of one
    if args.files:
        named = list(args.files)
        args.files = [str(p) for p in expand_inputs(named)]
        args.batch = is_batch(named, args.files) and not args.joint
        if is_batch(named, args.files):
            args.files, args.skipped = skip_by_kind(args.files)
            report_skipped("identify", args.skipped)
            if not args.files:
                raise UsageError(
                    f"{' '.join(named)}: no free vibration to identify among {len(args.skipped)} recording(s) "
                    "(each skipped, above; record one with `rig record`)"
                )
        if args.joint and len(args.files) < 2:
            raise UsageError(f"--joint needs at least two free vibrations ({len(args.files)} found)")
        if args.out and len(args.files) > 1 and not args.joint:
            raise UsageError(
                f"--out with several recordings ({len(args.files)} found) needs --joint (one parameter set to write)"
            )


def _identify_one(path: str, options: dict, progress=None):
    from rig.identify.models import identify_record
    from rig.records import load_record

    record = load_record(path)
    ident = identify_record(
        record,
        options["models"],
        length_m=options["length"],
        start_s=options["start"],
        end_s=options["end"],
        method=options["method"],
        progress=progress,
    )
    plots = []
    if options["plots"]:
        from rig.identify.plots import plot_identification

        if progress:
            progress(f"plotting {Path(path).name}")
        plots = plot_identification(ident, options["plots"], stem=options.get("plot_stem"))
    return ident, plots


def _worker(path: str, options: dict):
    ident, plots = _identify_one(path, options)
    return ident.to_json(), format_identification(ident), plots


def run(args) -> int:
    _check_args(args)
    console = Console(prefix="rig identify: ")
    progress = console.progress
    options = {
        "models": args.model_names,
        "length": args.length,
        "start": args.start,
        "end": args.end,
        "method": args.method,
        "plots": args.plots,
    }
    out = _plan_outputs(args)
    identities = None
    if args.recorded and not args.history:
        raise UsageError("--recorded says when recordings were made for --history: give --history DB too")
    if args.history:
        from rig.history.store import open_history

        if args.joint:
            raise UsageError("--history records each recording's own identification: leave out --joint")
        identities = _history_sessions(args, args.files)
        open_history(args.history).close()  # a database that is not ours fails before any fit
    drive = None
    if args.drive:
        from rig.identify.drive import fit_drive
        from rig.records import load_record

        progress(f"fitting the drive constant from {Path(args.drive).name}")
        drive = _fit_drive_steps(args.drive, fit_drive, load_record)
        if args.plots:
            from rig.identify.plots import plot_drive

            plot_drive(drive, args.plots)
    try:
        objects, texts, ident = _identify_all(args, options, progress)
    finally:
        console.done()
    if out is not None:
        _write_out(args, out, ident, drive)
    if identities is not None:
        _append_history(args, objects, identities)
    if args.json:
        if drive is not None:
            if not objects:
                payload = drive.to_json()
            else:
                for obj in objects:
                    obj["drive"] = drive.to_json()
                payload = objects if args.batch else objects[0]
        else:
            payload = objects if args.batch else objects[0]
        print(json.dumps(json_safe(payload), indent=2))
    else:
        for text in texts:
            print(text)
        if drive is not None:
            print(
                f"{drive.source}: drive constant a = {drive.a:.5g} +- {drive.a_stderr:.2g} 1/s "
                f"(position rms error {drive.sigma_m:.3g} m; new commands took effect "
                f"{drive.switch_offset_s * 1e6:.0f} us after the sample before the one reporting them)"
            )
        if args.out:
            print(f"parameters written to {args.out}")
    return getattr(args, "batch_exit_code", 0)


def _fit_drive_steps(path: str, fit_drive, load_record):
    """The drive constant fitted to the --drive recording; its errors point to what --drive takes."""
    from rig.control.drift import is_balance_log
    from rig.errors import DataError

    hint = "--drive takes a drive-step recording (`rig record --drive-step`)"
    if is_balance_log(path):
        raise DataError(f"--drive {path}: a balance log from `rig balance`, not drive steps: {hint}")
    try:
        return fit_drive(load_record(path, require_angle=False))
    except DataError as exc:
        if "--drive-step" in str(exc):
            raise
        raise DataError(f"--drive {exc}; {hint}") from None


def _identify_all(args, options, progress):
    """(json objects, text blocks, the Identification to write with --out or None)."""
    files = list(args.files)
    if not files:
        return [], [], None
    if args.scheduler and not args.batch:
        raise UsageError(
            "--scheduler runs several recordings on a Dask cluster, each on its own: give several FILEs, a folder or a pattern, without --joint"
        )
    if args.joint:
        from rig.identify.models import identify_joint
        from rig.records import load_record

        records = [load_record(f) for f in files]
        ident = identify_joint(
            records, args.model_names, length_m=args.length, start_s=args.start, end_s=args.end, progress=progress
        )
        if args.plots:
            from rig.identify.plots import plot_identification

            plot_identification(ident, args.plots)
        return [ident.to_json()], [format_identification(ident)], ident
    if len(files) == 1:  # alone, or all a batch left: its --out can be written
        ident, _plots = _identify_one(files[0], options, progress)
        if args.skipped:
            from rig.batch import report_counts

            report_counts("identify", "identified", [ident], len(args.skipped))
        return [ident.to_json()], [format_identification(ident)], ident
    # Several files: a batch on the local pool or a Dask cluster; each failure is one line.
    from rig.batch import Failure, ProgressBar, open_executor, output_names, report_counts, report_failures, run_batch

    # --plots: one set of figures per recording, named as diagnose names its reports (free, free-2)
    tasks = [(f, {**options, "plot_stem": name}) for f, name in zip(files, output_names([Path(f) for f in files]))]
    bar = ProgressBar("identify")
    with open_executor(len(files), scheduler=args.scheduler, jobs=args.jobs) as executor:
        try:
            results = run_batch(_worker, tasks, files, executor, progress=bar)
        finally:
            bar.done()
    args.batch_exit_code = report_failures("identify", results)
    report_counts("identify", "identified", results, len(args.skipped))
    objects = [{"source": r.source, "error": r.message} if isinstance(r, Failure) else r[0] for r in results]
    texts = [r[1] for r in results if not isinstance(r, Failure)]
    return objects, texts, None


def _plan_outputs(args):
    """Check --out and --plots against the inputs (`rig.outputs`) before any fit; the
    --out `Output` (its ``update``: merge into a results file of ours), or None."""
    from rig.outputs import OutputPlan
    from rig.results import not_results_file

    plan = OutputPlan("identify", [*args.files, args.drive])
    out = None
    if args.out:
        from rig.arguments import check_suffix

        plan.refuse_inputs(args.out, "--out")
        check_suffix(args.out, "--out", "results file", ".yaml")
        out = plan.file(
            args.out, "--out", force=args.force, ours=not_results_file, kind="results file",
            must_exist=None if args.files else "with --drive alone: identify a free vibration first, or give it in the same call",
        )
    if args.plots:
        plan.folder(args.plots, "--plots", writes=("*.png",))
    if args.history:
        plan.database(args.history, "--history")
    return out


def _write_out(args, out, ident, drive) -> None:
    from dataclasses import replace

    from rig.results import (
        DEFAULT_DRIVE_PER_S,
        IdentifiedParameters,
        keep_identified_drive,
        load_results,
        plant_config,
        write_results,
    )

    if ident is None:
        # --drive only: update the drive constant in an existing results file (checked
        # to be one of ours by _plan_outputs).
        old = load_results(args.out)
        fits = {k: v for k, v in old.fits.items() if k != "drive_note"}
        fits["drive"] = json_safe(drive.to_json())
        sources = [*old.sources, drive.source] if drive.source not in old.sources else list(old.sources)
        updated = replace(
            old, plant=replace(old.plant, drive_per_s=drive.a), drive_identified=True, sources=sources, fits=fits
        )
        write_results(args.out, updated)
        return
    preference = [m for m in ("cubic", "linear", "coulomb") if m in ident.models]
    chosen = ident.models[preference[0]]
    params = replace(chosen.plant_parameters(), drive_per_s=drive.a if drive else DEFAULT_DRIVE_PER_S)
    fits = {name: _fit_for_file(m) for name, m in ident.models.items()}
    fits["window"] = [list(w) for w in ident.windows]
    fits["method"] = ident.method
    fits.update(_session_facts(args, ident))
    if drive is None:
        fits["drive_note"] = f"drive constant not identified: the configs' default a = {DEFAULT_DRIVE_PER_S} 1/s"
    else:
        fits["drive"] = json_safe(drive.to_json())
    result = IdentifiedParameters(
        plant=plant_config(params, length_m=args.length),
        model=chosen.name,
        drive_identified=drive is not None,
        sources=[str(s) for s in ident.sources] + ([drive.source] if drive else []),
        fits=fits,
    )
    if out.update:
        result, kept = keep_identified_drive(result, load_results(args.out))
        if kept:
            sys.stderr.write(
                f"rig identify: {args.out}: kept the drive constant a = {result.plant.drive_per_s:.5g} 1/s "
                "identified earlier; --drive FILE re-identifies it, --force drops it\n"
            )
    write_results(args.out, result)


def _fit_for_file(model) -> dict:
    """A model's fit as the results file holds it: standard errors a fit could not give
    (0, NaN) as null, which `rig.results.check_fits` reads as unknown."""
    from rig.results import standard_errors_for_file

    entry = json_safe(model.to_json())
    entry["stderr"] = standard_errors_for_file(model.stderr)
    return entry


def _session_facts(args, ident) -> dict:
    """What `rig check` needs of a baseline besides the fits: the amplitude range fitted
    (one recording only), the rig's name and the firmware id (when known)."""
    from rig.check.amplitude import amplitude_range
    from rig.check.session import recording_identity
    from rig.diagnose.where import noise_floor_estimate

    facts = {}
    if len(ident.sources) == 1 and ident.method == "default":
        cut, info = ident.data[0], ident.window_info[0]
        noise = info.noise_rad if info is not None else noise_floor_estimate(ident.best_model().fit.residuals)
        found = amplitude_range(cut.t, cut.theta, noise)
        if found is not None:
            facts["amplitude_rad"] = [found.low, found.high]
    identity = recording_identity(ident.sources[0])
    name = args.rig or identity["rig_id"]
    if name:
        facts["rig_id"] = name
    if identity["firmware_id"]:
        facts["firmware_id"] = identity["firmware_id"]
    return facts


def _history_sessions(args, files) -> list[dict]:
    """Each recording's identity for --history, checked before any fit (a CSV needs --rig)."""
    from rig.check.session import recording_identity, rig_name
    from rig.commands.check import iso_utc, recorded_time

    recorded = iso_utc(args.recorded, "--recorded") if args.recorded else None
    found = []
    for path in files:
        identity = recording_identity(path)
        identity["rig_id"] = rig_name(args.rig, identity["rig_id"], None, str(path))
        identity["recorded_utc"] = recorded_time(recorded, identity["recorded_utc"], path)
        found.append(identity)
    return found


def _append_history(args, objects, identities) -> None:
    from rig.check.session import identification_session
    from rig.history.store import open_history

    with open_history(args.history) as history:
        for obj, identity in zip(objects, identities):
            if "error" in obj:
                continue
            history.append(identification_session(json_safe(obj), **identity))


LEGEND = (
    "viscous is the paper's c1; coulomb and cubic are its c2 in the Coulomb and in the cubic model",
    "LB p = Ljung-Box p-value of the residual: small = residual not white, the model misses something",
    "?    = standard error unreliable: the value is at or near its bound, or not separable from the others",
    "!    = physically impossible (outside the parameter's range): see the note under the model",
)
"""The lines under the table that explain its symbols, its LB p column and its marks."""


def _cell(model, name: str) -> str:
    """``value +- stderr`` of one parameter of one model, with its mark ('' if the model lacks it)."""
    from rig.parameters import BY_NAME

    if name not in model.params:
        return ""
    value = model.params[name]
    mark = " !" if BY_NAME[name].impossible(value) else ("" if model.reliable.get(name, True) else " ?")
    err = model.stderr.get(name)
    return f"{value:.5g}{f' +- {err:.2g}' if err is not None else ' (fixed)'}{mark}"


def format_identification(ident) -> str:
    """The table of one identification: a column per parameter, named with its unit."""
    from rig.parameters import BY_NAME

    lines = []
    for i, source in enumerate(ident.sources):
        t0, t1 = ident.windows[i]
        info = ident.window_info[i]
        how = f"; start: {info.start_reason}; end: {info.end_reason}" if info is not None else " (given)"
        lines.append(f"{source}: window {t0:.3f} to {t1:.3f} s{how}")
    lines.extend(f"  note: {note}" for note in ident.notes)
    fixed = "fixed by --length" if ident.length_m is not None else "fitted, per model below"
    lines.append(f"  k, stiffness = {ident.k:.5g} 1/s^2 ({fixed}), equivalent length {ident.equivalent_length:.4g} m")
    theta0, omega0 = ident.initial_conditions
    lines.append(f"  initial state: theta0 = {theta0:.5g} rad (from hanging), omega0 = {omega0:.5g} rad/s  (method: {ident.method})")
    names = [n for n in BY_NAME if any(n in m.params for m in ident.models.values())]
    cells = {name: {m.name: _cell(m, name) for m in ident.models.values()} for name in names}
    heads = {name: f"{name} ({BY_NAME[name].unit})" for name in names}
    widths = {name: max(len(heads[name]), *(len(c) for c in cells[name].values())) for name in names}
    lines.append(f"  {'model':8}" + "".join(f"  {heads[n]:>{widths[n]}}" for n in names) + f"  {'sigma (rad)':>11}  {'LB p':>8}")
    for m in ident.models.values():
        p = "" if m.ljung_box_p is None else f"{m.ljung_box_p:.2g}"
        row = "".join(f"  {cells[n][m.name]:>{widths[n]}}" for n in names)
        lines.append(f"  {m.name:8}{row}  {m.sigma:11.4g}  {p:>8}")
        for note in m.notes:
            lines.append(f"    note ({m.name}): {note}")
    lines.extend(f"  {line}" for line in LEGEND)
    return "\n".join(lines)


__all__ = ["add_parser", "run", "format_identification"]
