"""`rig demo`: the whole pipeline on the simulated rig, the first thing a newcomer runs.

Runs, each as the real subcommand would run (in this process, against the in-process
simulated rig in virtual time): record a free vibration and drive steps, identify the
friction models and the drive constant, design the LQR on the cubic fit, swing the
pendulum up from hanging (energy control on the Coulomb fit), balance it through a push
and let it down (with a plot of angle, cart position, energy and phase), and diagnose
the recording. Everything lands in one folder (--out, default logs/demo-UTCTIME/),
and a summary says what each step found. A step that fails is reported with its error
and the steps that need its output are skipped; the exit code is nonzero then. Ctrl-C
stops the demo (each step finishes its files as it would on its own). ``--live
[[HOST:]PORT]`` serves the record and balance steps to Foxglove on one server for the
whole demo (`rig.live.options.shared`); the simulated rig then runs at real speed.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rig.arguments import hidden_alias
from rig.configuration import Range, option
from rig.console import Console
from rig.errors import Terminated, UsageError
from rig.live.options import shared as shared_live
from rig.outputs import FOLDER, FileOption


@dataclass
class Step:
    name: str
    argv: list[str]
    needs: list[str] = field(default_factory=list)
    outcome: str = "not run"
    summary: str = ""
    data: dict | list | None = None
    seconds: float = 0.0


DEMO_FILES = ("free_vibration.mcap", "drive_steps.mcap", "results.yaml", "plots", "balance.mcap", "diagnosis")
"""What the demo writes into its folder."""

MAX_BALANCE_S = 600.0
"""The longest balance run the demo does (`rig balance` runs any length)."""


def add_parser(subparsers):
    from rig.live.options import add_live_argument

    parser = subparsers.add_parser(
        "demo",
        help="the whole pipeline on the simulated rig",
        description=(
            "Record a free vibration on the simulated rig (true friction: the paper's "
            "Coulomb model), identify the linear, Coulomb and cubic models and the drive "
            "constant, design the LQR on the cubic model's linearisation, swing the pendulum up "
            "from hanging, balance it for a while with a push, let it down, and diagnose the recording. Prints what each step found; "
            "every file lands in the --out folder."
        ),
    )
    out = parser.add_argument(
        "--out", type=FileOption(FOLDER, "folder"), metavar="DIR", help="the folder to write into (default: logs/demo-UTCTIME)"
    )
    hidden_alias(parser, out, "--out-dir")
    parser.add_argument(
        "--balance-seconds",
        type=option(Range(0, MAX_BALANCE_S, low_open=True, unit="s", why="longer runs: rig balance --sim --duration S")),
        default=10.0,
        metavar="S",
        help=f"length of the balance run, at most {MAX_BALANCE_S:g} s (default 10)",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace the files of an earlier demo in the --out folder (the demo's own names only)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object with every step's result")
    add_live_argument(parser, sim_note=False)
    return parser


def _check_options(args, out: Path) -> None:
    """The folder checked before the first step starts (the options are checked as they
    are read, by argparse: `rig.configuration.option`)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a folder")
    taken = [name for name in DEMO_FILES if (out / name).exists()]
    if taken and not args.force:
        raise UsageError(
            f"--out {out}: holds {', '.join(taken)} already (an earlier demo?); give another folder, "
            "or --force to replace them"
        )


def _steps(out: Path, balance_seconds: float) -> list[Step]:
    free = str(out / "free_vibration.mcap")
    drive = str(out / "drive_steps.mcap")
    results = str(out / "results.yaml")
    return [
        Step("record", ["record", "--sim", "--out", free, "--force", "--json", "--note", "rig demo"]),
        Step("record drive steps", ["record", "--sim", "--drive-step", "--out", drive, "--force", "--json"]),
        Step(
            "identify",
            ["identify", free, "--drive", drive, "--out", results, "--plots", str(out / "plots"), "--json"],
            needs=["record", "record drive steps"],
        ),
        Step("lqr", ["lqr", "--params", results, "--json"], needs=["identify"]),
        Step(
            "balance",
            ["balance", "--sim", "--swing-up", "--params", results, "--duration", f"{balance_seconds:g}", "--fault",
             f"push@{balance_seconds / 2:g}", "--out", str(out / "balance.mcap"), "--force", "--plots", str(out / "plots"), "--json"],
            needs=["lqr"],
        ),
        Step("diagnose", ["diagnose", free, "--report", str(out / "diagnosis"), "--json"], needs=["record"]),
    ]


def _run_step(step: Step) -> None:
    from rig import cli

    stdout, stderr = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = cli.main(step.argv)
    except SystemExit as exc:  # argparse refused the step's arguments (exit 2)
        code = exc.code if isinstance(exc.code, int) else 2
    step.seconds = time.perf_counter() - start
    errors = [line for line in stderr.getvalue().splitlines() if line.startswith("rig: error:")]
    if code in (130, 143):  # Ctrl-C or SIGTERM inside the step: the demo stops too
        step.outcome = "interrupted"
        step.summary = "interrupted"
        raise Terminated() if code == 143 else KeyboardInterrupt()
    if code != 0:
        step.outcome = "failed"
        last = errors[-1] if errors else (stderr.getvalue().strip().splitlines() or ["(no message)"])[-1]
        step.summary = last.removeprefix("rig: error: ")
        return
    step.outcome = "ok"
    text = stdout.getvalue().strip()
    try:
        step.data = json.loads(text) if text else None
    except json.JSONDecodeError:
        step.data = None
    step.summary = _summarise(step)


def _summarise(step: Step) -> str:
    d = step.data
    if not isinstance(d, dict):
        return "done"
    if step.name.startswith("record"):
        return f"{d.get('samples')} samples at {d.get('rate_hz', 0):.0f} Hz, {d.get('duration_s', 0):.1f} s -> {d.get('path')}"
    if step.name == "identify":
        models = d.get("models", {})
        parts = []
        for name in ("linear", "coulomb", "cubic"):
            m = models.get(name)
            if m:
                units = m.get("units", {})
                params = ", ".join(f"{k} {v:.4g} {units.get(k, '')}".rstrip() for k, v in m.get("params", {}).items() if k != "stiffness")
                parts.append(f"{name}: {params}, sigma {m.get('sigma', float('nan')):.3g} rad")
        length = d.get("equivalent_length_m")
        head = f"k {d.get('stiffness', float('nan')):.3f} 1/s^2 (l = {length:.3f} m); " if length else ""
        drive = d.get("drive")
        if isinstance(drive, dict) and "a" in drive:
            head += f"drive a {drive['a']:.3g} 1/s; "
        return head + "; ".join(parts)
    if step.name == "lqr":
        gain = ", ".join(f"{g:+.3g}" for g in (d.get("K_discrete") or [])[:4])
        margin = d.get("delay_margin_s")
        margin_text = f", delay margin {margin * 1e3:.0f} ms" if isinstance(margin, (int, float)) else ""
        return f"K = [{gain}] at {d.get('rate_hz', 0):.0f} Hz, {d.get('verdict', '?')}, slowest mode {d.get('slowest_decay_per_s', 0):.2f} 1/s{margin_text}"
    if step.name == "balance":
        swing = d.get("swing_up") or {}
        swung = (f"swung up in {swing['time_s']:.2f} s using {swing.get('max_abs_x_m', 0):.2f} m of track, "
                 if swing.get("caught") and swing.get("time_s") is not None else "")
        return (f"{swung}{d.get('outcome')} ({d.get('reason')}), {d.get('achieved_hz', 0):.0f} Hz, "
                f"max |alpha| {d.get('max_abs_alpha', 0):.3f} rad, max |x| {d.get('max_abs_x', 0):.3f} m")
    if step.name == "diagnose":
        steps = d.get("steps", [])
        named = ", ".join(s.get("effect", "?") for s in steps) or "nothing missing"
        return f"from {d.get('start_model')}: {named}; sigma {d.get('sigma_start', 0):.3g} -> {d.get('sigma_final', 0):.3g} rad"
    return "done"


def run(args) -> int:
    from rig.arguments import utc_stamp

    out = Path(args.out) if args.out else Path("logs") / f"demo-{utc_stamp()}"
    _check_options(args, out)
    steps = _steps(out, args.balance_seconds)
    by_name = {s.name: s for s in steps}
    console = Console()
    # The live server first: a port in use is refused before the folder is made.
    with shared_live(args.live, command="demo") as live:  # one server for every step (--live)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create {out}: {exc.strerror}") from None
        if not args.json:
            from rig import configuration
            from rig.configuration import SimConfig

            truth = configuration.load(None, SimConfig, default_name="sim").plant
            print(
                f"rig demo: the pipeline on the simulated rig (true plant: l {truth.length_m} m, a {truth.drive_per_s:g} 1/s, "
                f"viscous {truth.viscous_per_s:g} 1/s, coulomb {truth.coulomb_rad_s2:g} rad/s^2), into {out}/",
                flush=True,
            )
        # The first run on a machine compiles the plant model (about 12 s, said on stderr):
        # do it here, where that note can be seen, not inside a step whose output is captured.
        from rig import plant  # noqa: F401

        if live is not None:
            for step in steps:
                if step.argv[0] in ("record", "balance"):
                    step.argv += ["--live", args.live]
            print("rig demo: --live: the simulated rig runs at real speed, the recording alone for about a minute", file=sys.stderr, flush=True)
        for step in steps:
            blocked = [n for n in step.needs if by_name[n].outcome != "ok"]
            if blocked:
                step.outcome = "skipped"
                step.summary = f"needs {', '.join(blocked)}"
            else:
                if not args.json:
                    console.progress(f"  {step.name} ...")
                _run_step(step)
            if not args.json:
                console.done()
                print(f"  {step.name:<20} {step.outcome:<9} {step.summary}", flush=True)
    ok = all(s.outcome == "ok" for s in steps)
    if args.json:
        print(json.dumps({"out_dir": str(out), "ok": ok, "steps": [
            {"name": s.name, "outcome": s.outcome, "summary": s.summary, "seconds": round(s.seconds, 3), "result": s.data}
            for s in steps
        ]}))
    else:
        print(f"rig demo: {'every step ran' if ok else 'a step failed (see above)'}; files in {out}/")
    return 0 if ok else 1
