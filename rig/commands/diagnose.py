"""`rig diagnose`: name the effect a friction model is missing, add it, show the gap shrink.

Reads a recording (CSV ``t,alpha`` or MCAP, via `rig.records.load_record`), cuts out the
free vibration, fits the starting model (``--model``, stiffness fixed by ``--length`` or
fitted), then names missing effects one per step by the workflow of
`rig.diagnose.workflow` until none earns its place. Prints a summary, or with ``--json``
one object: ``{"start_model", "sigma_start", "steps": [{"effect", "where", "evidence",
"params", "sigma_before", "sigma_after"}], "final_terms", "sigma_final", "report"}``.
``--report DIR`` writes a Markdown report with figures; ``--out FILE`` the augmented
model as a results file `rig lqr`/`rig balance` read (an existing FILE needs ``--force``;
the recording is never written: `rig.outputs`). Progress goes to stderr when it
is a terminal.

Failure modes (one line, exit 2): a missing or unusable recording (`DataError` naming the
file and the cause), a bad ``--length``, an output that is the recording, exists without ``--force`` or
cannot be created (`rig.outputs.OutputRefused`).
"""

from __future__ import annotations

import json

from rig.jsonable import json_safe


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
    parser.add_argument("file", metavar="FILE", help="recording: CSV with columns t,alpha (s, rad) or MCAP")
    parser.add_argument(
        "--model",
        choices=("linear", "coulomb", "cubic"),
        default="linear",
        help="starting friction model (default: linear)",
    )
    parser.add_argument(
        "--length",
        type=float,
        metavar="L",
        help="pendulum length in m: fixes the stiffness 3g/(2L) (default: stiffness fitted)",
    )
    parser.add_argument("--report", metavar="DIR", help="write report.md and PNG figures into DIR")
    parser.add_argument(
        "--out",
        metavar="FILE",
        help=(
            "write the augmented model as a results file (YAML); an existing FILE needs --force and "
            "is replaced outright (a drive constant in it is lost: give it its own name, not the "
            "results.yaml of rig identify); never the recording itself"
        ),
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--jobs",
        type=int,
        metavar="N",
        help=(
            "worker processes for the candidate fits (default: RIG_DIAGNOSE_JOBS, else one per "
            "core on records long enough to gain; give 1 while a balance loop needs the cores)"
        ),
    )
    return parser


def _progress_lines():
    """Each step's progress as a line on stderr, at a terminal only (None otherwise)."""
    from rig.console import Console

    console = Console(prefix="rig diagnose: ")
    return console.say if console.show_progress else None


def run(args) -> int:
    import math

    from rig.diagnose.report import results_for, write_report
    from rig.diagnose.workflow import diagnose
    from rig.errors import UsageError
    from rig.records import load_record
    from rig.results import write_results

    if args.length is not None and not (args.length > 0 and math.isfinite(args.length)):
        raise UsageError(f"--length must be a positive length in metres, got {args.length!r}")
    from rig.outputs import OutputPlan

    plan = OutputPlan("diagnose", [args.file])
    if args.out:
        plan.file(args.out, "--out", force=args.force)
    elif args.force:
        raise UsageError("--force replaces an existing --out file: give --out FILE too")
    if args.report:
        plan.folder(args.report, "--report", writes=("*.png", "report.md"))
    record = load_record(args.file)
    diagnosis = diagnose(record, model=args.model, length_m=args.length, progress=_progress_lines(), jobs=args.jobs)
    report = str(write_report(diagnosis, args.report)) if args.report else None
    if args.out:
        write_results(args.out, results_for(diagnosis))
    if args.json:
        print(json.dumps(json_safe(diagnosis.to_json(report)), indent=2, allow_nan=False, default=_plain))
        return 0
    print(f"{diagnosis.source}: start model {diagnosis.start_model}, sigma {diagnosis.start_fit.sigma:.4g} rad")
    if diagnosis.window is not None:
        print(f"  free vibration {diagnosis.window.start_s:.3f} s to {diagnosis.window.end_s:.3f} s")
    for note in diagnosis.notes:
        print(f"  note: {note}")
    for i, step in enumerate(diagnosis.steps, start=1):
        ambiguous = f" (ambiguous with {', '.join(step.ambiguous_with)})" if step.ambiguous_with else ""
        print(
            f"  step {i}: {step.effect}{ambiguous}: sigma {step.fit_before.sigma:.4g} -> "
            f"{step.fit_after.sigma:.4g} rad, dBIC {step.chosen.delta_bic:.4g}"
        )
        print(f"    where: {step.where.text()}")
    if not diagnosis.steps:
        print("  nothing is missing: no candidate effect earns its place")
    print(f"  final terms: {', '.join(diagnosis.final_terms)}; sigma {diagnosis.final_fit.sigma:.4g} rad")
    print(f"  noise floor {diagnosis.noise_floor:.3g} rad; stopped: {diagnosis.stop_reason}")
    for name, value in diagnosis.final_fit.values.items():
        print(f"    {name} = {value:.6g} +- {diagnosis.final_fit.stderr[name]:.3g}")
    if report:
        print(f"  report: {report}")
    if args.out:
        print(f"  results: {args.out}")
    return 0


def _plain(value):
    """JSON fallback for numpy scalars."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
