"""`rig diagnose`: name the effect a friction model is missing, add it, show the gap shrink.

Reads a recording (CSV ``t,theta`` or MCAP, via `rig.records.load_record`), cuts out the
free vibration, fits the starting model (``--model``, stiffness fixed by ``--length`` or
fitted), then names missing effects one per step by the workflow of
`rig.diagnose.workflow` until none earns its place. Prints a summary, or with ``--json``
one object: ``{"start_model", "sigma_start", "steps": [{"effect", "where", "evidence",
"params", "sigma_before", "sigma_after"}], "final_terms", "sigma_final", "report"}``.
``--report DIR`` writes a Markdown report with figures; ``--out FILE`` the augmented
model as a results file `rig lqr`/`rig balance` read (an existing FILE needs ``--force``;
the recording is never written: `rig.outputs`). Progress goes to stderr when it
is a terminal.

Several recordings, or a folder or pattern, skip what is by its kind not a free vibration
(drive steps, balance logs: `rig.batch.skip_by_kind`), one line each on stderr; a skip is
not a failure.

Failure modes (one line, exit 2): a missing or unusable recording (`DataError` naming the
file and the cause), a bad ``--length``, an output that is the recording, exists without ``--force`` or
cannot be created (`rig.outputs.OutputRefused`).
"""

from __future__ import annotations

import json

from rig.configuration import JOBS, SimPlantConfig, scheduler_option
from rig.configuration import option as number_option
from rig.jsonable import json_safe
from rig.outputs import FOLDER, INPUT, OUTPUT, FileOption
from rig.parameters import BY_NAME


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "diagnose",
        help="name the effect the friction model is missing, add it, refit",
        description=(
            "Fit a starting friction model to a free-vibration recording, find where the "
            "simulation and the record disagree, name the missing physical effect from a "
            "catalogue (coulomb, quadratic_drag, stribeck, cubic, angle_offset, torque_bias, "
            "natural_frequency) by output-error fits compared with BIC, add it, refit, and "
            "repeat until nothing earns its place."
        ),
    )
    parser.add_argument(
        "files",
        nargs="+",
        type=FileOption(INPUT, "recording", "recording", folders=True),
        metavar="FILE",
        help=(
            "recording: CSV with columns t,theta (s, rad from hanging) or MCAP; several, folders of them (searched "
            "recursively) or glob patterns are diagnosed one per worker process, and --report/--out are "
            "then folders holding one report folder and one results file per recording, named after it"
        ),
    )
    parser.add_argument(
        "--model",
        choices=("linear", "coulomb", "cubic"),
        default="linear",
        help="starting friction model (default: linear)",
    )
    parser.add_argument(
        "--length",
        type=number_option((SimPlantConfig, "length_m")),
        metavar="L",
        help="pendulum length in m: fixes the stiffness 3g/(2L) (default: stiffness fitted)",
    )
    parser.add_argument("--report", type=FileOption(FOLDER, "folder"), metavar="DIR", help="write report.md and PNG figures into DIR")
    parser.add_argument(
        "--out",
        type=FileOption(OUTPUT, "results file", "results", suffix=".yaml"),
        metavar="FILE",
        help=(
            "write the augmented model as a results file (YAML); an existing FILE needs --force and "
            "is replaced outright (a drive constant in it is lost: give it its own name, not the "
            "results.yaml of rig identify); never the recording itself"
        ),
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    from rig.arguments import shown_default

    shown_default(
        parser.add_argument(
            "--jobs",
            type=number_option(JOBS, integer=True),
            metavar="N",
            help=(
                "threads for the candidate fits, 1 to 1024 (default: %(shown_default)s, on records long enough "
                "to gain, else 1; give 1 while a balance loop needs the cores); with "
                "several recordings, worker processes for the recordings (each diagnosed on one thread)"
            ),
        ),
        _jobs_value,
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        type=scheduler_option,
        help=(
            "several recordings: diagnose them on the Dask cluster at ADDRESS (tcp://host:8786; needs the "
            "extra rig[dask], and the files and folders visible to its workers)"
        ),
    )
    return parser


def _jobs_value() -> str:
    """--jobs's default as --help shows it: $RIG_DIAGNOSE_JOBS, else one per core."""
    import os

    from rig.arguments import cores_value

    given = os.environ.get("RIG_DIAGNOSE_JOBS")
    return f"{given}, RIG_DIAGNOSE_JOBS" if given else f"{cores_value()} (RIG_DIAGNOSE_JOBS unset)"


def _progress_lines():
    """Each step's progress as a line on stderr, at a terminal only (None otherwise)."""
    from rig.console import Console

    console = Console(prefix="rig diagnose: ")
    return console.say if console.show_progress else None


def run(args) -> int:
    import math

    from rig.batch import expand_inputs, is_batch, report_skipped, skip_by_kind
    from rig.errors import UsageError

    if args.length is not None and not (args.length > 0 and math.isfinite(args.length)):
        raise UsageError(f"--length must be a positive length in metres, got {args.length!r}")
    files = [str(p) for p in expand_inputs(args.files)]
    batch = is_batch(args.files, files)  # by the arguments, before any skip: --out and --report keep one layout
    skipped = []
    if batch:
        files, skipped = skip_by_kind(files)
        report_skipped("diagnose", skipped)
        if not files:
            raise UsageError(
                f"{' '.join(args.files)}: no free vibration to diagnose among {len(skipped)} recording(s) "
                "(each skipped, above; record one with `rig record`)"
            )
    if batch:
        return _run_batch(args, files, len(skipped))
    if args.scheduler:
        raise UsageError("--scheduler runs several recordings on a Dask cluster: give several FILEs, a folder or a pattern")
    from rig.outputs import OutputPlan

    plan = OutputPlan("diagnose", files)
    if args.out:
        from rig.arguments import check_suffix

        plan.refuse_inputs(args.out, "--out")
        check_suffix(args.out, "--out", "results file", ".yaml")
        plan.file(args.out, "--out", force=args.force)
    elif args.force:
        raise UsageError("--force replaces an existing --out file: give --out FILE too")
    if args.report:
        plan.folder(args.report, "--report", writes=("*.png", "report.md"))
    payload, text = _diagnose_one(files[0], _options(args), args.report, args.out, args.jobs, _progress_lines())
    if args.json:
        print(payload)
    else:
        print(text)
    return 0


def _options(args) -> dict:
    return {"model": args.model, "length_m": args.length, "json": args.json}


def _diagnose_one(path: str, options: dict, report_dir, out_path, jobs, progress=None) -> tuple[str, str]:
    """Diagnose one recording, write its report and results files; (JSON text, summary)."""
    from rig.diagnose.workflow import diagnose
    from rig.records import load_record

    # The recording is not held here: once the window is cut, only the cut stays in memory.
    diagnosis = diagnose(load_record(path), model=options["model"], length_m=options["length_m"], progress=progress, jobs=jobs)
    report = None
    if report_dir or out_path:  # the report's and results' modules (figures, YAML) only when asked for
        from rig.diagnose.report import results_for, write_report
        from rig.results import write_results

        report = str(write_report(diagnosis, report_dir)) if report_dir else None
        if out_path:
            write_results(out_path, results_for(diagnosis))
    payload = json.dumps(json_safe({"source": path, **diagnosis.to_json(report)}), indent=2, allow_nan=False, default=_plain)
    return payload, _summary(diagnosis, report, out_path)


def _batch_task(path: str, options: dict, report_dir, out_path) -> tuple[str, str]:
    """One recording of a batch, diagnosed serially (a Dask worker cannot fork its own
    workers, and the batch already keeps every core busy)."""
    return _diagnose_one(path, options, report_dir, out_path, 1)


def _run_batch(args, files: list[str], skipped: int = 0) -> int:
    from pathlib import Path

    from rig.batch import Failure, ProgressBar, open_executor, output_names, report_counts, report_failures, run_batch
    from rig.errors import UsageError
    from rig.outputs import OutputPlan

    if args.force and not args.out:
        raise UsageError("--force replaces existing --out files: give --out FOLDER too")
    names = output_names([Path(f) for f in files])
    plan = OutputPlan("diagnose", files)
    for option, folder in (("--report", args.report), ("--out", args.out)):
        if folder:
            plan.folder(folder, option, writes=("*",) if option == "--report" else ("*.yaml",))
    if args.out:
        for name in names:
            plan.file(Path(args.out) / f"{name}.yaml", "--out", force=args.force)
    options = _options(args)
    tasks = [
        (
            f,
            options,
            str(Path(args.report) / name) if args.report else None,
            str(Path(args.out) / f"{name}.yaml") if args.out else None,
        )
        for f, name in zip(files, names)
    ]
    bar = ProgressBar("diagnose")
    with open_executor(len(files), scheduler=args.scheduler, jobs=args.jobs) as executor:
        try:
            results = run_batch(_batch_task, tasks, files, executor, progress=bar)
        finally:
            bar.done()
    code = report_failures("diagnose", results)
    report_counts("diagnose", "diagnosed", results, skipped)
    if args.json:
        items = [
            json.dumps({"source": r.source, "error": r.message}) if isinstance(r, Failure) else r[0] for r in results
        ]
        print("[\n" + ",\n".join(items) + "\n]")
    else:
        print("\n".join(r[1] for r in results if not isinstance(r, Failure)))
    return code


def _summary(diagnosis, report, out_path) -> str:
    lines = [f"{diagnosis.source}: start model {diagnosis.start_model}, sigma {diagnosis.start_fit.sigma:.4g} rad"]
    if diagnosis.window is not None:
        lines.append(f"  free vibration {diagnosis.window.start_s:.3f} s to {diagnosis.window.end_s:.3f} s")
    for note in diagnosis.notes:
        lines.append(f"  note: {note}")
    for i, step in enumerate(diagnosis.steps, start=1):
        ambiguous = f" (ambiguous with {', '.join(step.ambiguous_with)})" if step.ambiguous_with else ""
        lines.append(
            f"  step {i}: {step.effect}{ambiguous}: sigma {step.fit_before.sigma:.4g} -> "
            f"{step.fit_after.sigma:.4g} rad, dBIC {step.chosen.delta_bic:.4g}"
        )
        lines.append(f"    where: {step.to_json()['where']}")
    if not diagnosis.steps:
        lines.append("  nothing is missing: no candidate effect earns its place")
    lines.append(f"  final terms: {', '.join(diagnosis.final_terms)}; sigma {diagnosis.final_fit.sigma:.4g} rad")
    lines.append(f"  noise floor {diagnosis.noise_floor:.3g} rad; stopped: {diagnosis.stop_reason}")
    fit = diagnosis.final_fit
    for name, value in fit.values.items():
        record = BY_NAME[name]
        mark = "" if fit.reliable.get(name, True) else "  (standard error unreliable: at or near a bound, or not separable)"
        flag = record.impossible(value)
        lines.append(f"    {record.symbol + ', ' + name:24} {value:.6g} +- {fit.stderr[name]:.3g} {record.unit}{mark}")
        if flag:
            lines.append(f"      note: {flag}")
    if report:
        lines.append(f"  report: {report}")
    if out_path:
        lines.append(f"  results: {out_path}")
    return "\n".join(lines)


def _plain(value):
    """JSON fallback for numpy scalars."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
