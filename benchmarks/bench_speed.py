"""Benchmark: the speed targets of whole `rig` processes, each beside its reference in one run.

Every figure is the median of ``--repeat`` fresh processes (default 5), the runs of the two
sides alternated so that the machine's load falls on both alike; the ratio is printed.

- ``help``: ``rig --help`` and ``rig CMD --help`` for every command (target: under 0.15 s),
  beside ``python -c pass`` (the interpreter's own start, which no change here can cut),
  and beside the same commands of ``--reference TREE`` when given. It also lists any heavy
  module (NumPy, SciPy, matplotlib, PyYAML, MCAP, foxglove, serial) a ``--help`` imports:
  none should (tests/test_cli_startup.py checks it).
- ``diagnose``: ``rig diagnose FILE --json`` on a 10 s record at 1 kHz with Coulomb
  friction hidden from the linear start model (target: under 0.5 s wall), beside the same
  run of ``--reference TREE``; the two JSON outputs must be equal (elapsed times aside).
- ``identify``: ``rig identify FILE --length 0.5 --json`` (the default method) beside the
  paper's procedure (``--method paper``, run ``--paper-repeat`` times, default 1: it takes
  about half a minute) on benchmarks/bench_identify.py's record (target: 200x).

``--reference TREE`` is another checkout of rig (e.g. ``git worktree add /tmp/ref main``):
its processes run with ``PYTHONPATH=TREE``, this checkout's with its own root. Bytecode is
written and used as Python does by default (``PYTHONDONTWRITEBYTECODE`` is cleared for the
children), and one warm-up run of each command fills the caches before timing.

    python benchmarks/bench_speed.py help|diagnose|identify [--repeat N] [--reference TREE]

Failure modes: a failing run stops the benchmark with its stderr; ``diagnose`` exits 1 when
the two sides' diagnoses differ.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HEAVY = ("numpy", "scipy", "matplotlib", "yaml", "mcap", "foxglove", "serial", "control", "numba")
COMMANDS = ("sim", "status", "record", "recover", "export", "identify", "lqr", "balance", "diagnose", "demo", "check", "history")


def environment(tree: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    return env


def timed(command: list[str], tree: Path) -> tuple[float, str]:
    """(wall-clock s, stdout) of one whole process of ``command`` run with ``tree``'s rig."""
    started = time.perf_counter()
    done = subprocess.run(command, cwd=tree, env=environment(tree), capture_output=True, text=True)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} (PYTHONPATH={tree}) failed ({done.returncode}):\n{done.stderr}")
    return elapsed, done.stdout


def side_by_side(sides: dict[str, tuple[list[str], Path]], repeat: int) -> dict[str, tuple[float, str]]:
    """Per side: (median wall-clock s over ``repeat`` runs, the last stdout), the sides'
    runs alternated, after one warm-up run of each."""
    for command, tree in sides.values():
        timed(command, tree)
    times: dict[str, list[float]] = {name: [] for name in sides}
    outputs: dict[str, str] = {}
    for _ in range(repeat):
        for name, (command, tree) in sides.items():
            elapsed, outputs[name] = timed(command, tree)
            times[name].append(elapsed)
    return {name: (statistics.median(times[name]), outputs[name]) for name in sides}


def heavy_imports(arguments: list[str]) -> list[str]:
    """The heavy packages (`HEAVY`) that ``rig ARGUMENTS`` imports, in this checkout."""
    code = (
        "import sys, runpy; sys.argv = ['rig', *sys.argv[1:]]\n"
        "try:\n    runpy.run_module('rig.cli', run_name='__main__')\nexcept SystemExit:\n    pass\n"
        f"print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})), file=sys.stderr)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, *arguments], cwd=ROOT, env=environment(ROOT), capture_output=True, text=True
    )
    return done.stderr.strip().splitlines()[-1].split() if done.stderr.strip() else []


def bench_help(args) -> int:
    python = [sys.executable]
    print(f"{'command':<22} {'this checkout':>13} {'reference':>10} {'ratio':>6}  heavy imports")
    start = side_by_side({"python": ([*python, "-c", "pass"], ROOT)}, args.repeat)["python"][0]
    print(f"{'python -c pass':<22} {start * 1e3:>10.0f} ms")
    worst = 0.0
    for name in ("", *COMMANDS):
        arguments = [name, "--help"] if name else ["--help"]
        sides = {"ours": ([*python, "-m", "rig.cli", *arguments], ROOT)}
        if args.reference:
            sides["reference"] = ([*python, "-m", "rig.cli", *arguments], args.reference)
        medians = side_by_side(sides, args.repeat)
        ours = medians["ours"][0]
        worst = max(worst, ours)
        reference = medians.get("reference", (None,))[0]
        shown = f"{reference * 1e3:>7.0f} ms {reference / ours:>5.2f}x" if reference else f"{'':>10} {'':>6}"
        heavy = " ".join(heavy_imports(arguments)) or "none"
        print(f"{'rig ' + ' '.join(arguments):<22} {ours * 1e3:>10.0f} ms {shown}  {heavy}")
    print(f"slowest --help: {worst * 1e3:.0f} ms (the interpreter's own start: {start * 1e3:.0f} ms); target 150 ms")
    return 0


def _without_times(text: str):
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in ("elapsed_s", "elapsed")}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return strip(json.loads(text))


RECORDS = {
    "coulomb": {},
    "coulomb + encoder offset": {"angle_offset_rad": 0.01},
}
"""The diagnose records: bench_diagnose.py's speed record (10 s at 1 kHz, the paper's
Coulomb friction, seed 1) without and with its encoder offset; the first is the target's."""


def bench_diagnose(args) -> int:
    from rig import plant
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv

    print(f"10 s at 1 kHz, linear start model; plant backend {plant.BACKEND}; median of {args.repeat}")
    failed = 0
    for label, extra in RECORDS.items():
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "release.csv"
            params = base_plant(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273, **extra)
            record = hidden_effect_record(params, rate_hz=1000, duration_s=10, theta0_rad=1.0, noise_rad=5e-4, seed=1)
            record_to_csv(record, path)
            command = [sys.executable, "-m", "rig.cli", "diagnose", str(path), "--json"]
            sides = {"ours": (command, ROOT)}
            if args.reference:
                sides["reference"] = (command, args.reference)
            medians = side_by_side(sides, args.repeat)
        ours = medians["ours"][0]
        found = _without_times(medians["ours"][1])
        line = f"{label} hidden: rig diagnose {ours:.3f} s wall (found {', '.join(s['effect'] for s in found['steps'])})"
        if "reference" in medians:
            reference = medians["reference"][0]
            same = _without_times(medians["reference"][1]) == found
            failed += not same
            line += f"; reference {reference:.3f} s, {reference / ours:.2f}x; diagnoses {'identical' if same else 'DIFFER'}"
        print(line)
    print("target: under 0.5 s for the first")
    return 1 if failed else 0


def bench_identify(args) -> int:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_identify import make_csv

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_coulomb_10s_1khz.csv"
        make_csv(path)
        base = [sys.executable, "-m", "rig.cli", "identify", str(path), "--length", "0.5", "--json"]
        ours = side_by_side({"ours": (base, ROOT)}, args.repeat)["ours"][0]
        paper = statistics.median(timed([*base, "--method", "paper"], ROOT)[0] for _ in range(args.paper_repeat))
        again = side_by_side({"ours": (base, ROOT)}, args.repeat)["ours"][0]  # after the paper's run, too
    ours = statistics.median([ours, again])
    print(f"rig identify (default method): {ours:.3f} s wall, median of {args.repeat} before and after the paper's")
    print(f"paper's procedure: {paper:.2f} s wall (median of {args.paper_repeat})")
    print(f"speed-up, whole processes: {paper / ours:.0f}x (target 200x)")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target", choices=("help", "diagnose", "identify"))
    parser.add_argument("--repeat", type=int, default=5, help="runs per side (the median is reported)")
    parser.add_argument("--paper-repeat", type=int, default=1, help="runs of the paper's procedure (identify)")
    parser.add_argument("--reference", type=Path, help="another rig checkout to time beside this one")
    args = parser.parse_args()
    return {"help": bench_help, "diagnose": bench_diagnose, "identify": bench_identify}[args.target](args)


if __name__ == "__main__":
    sys.exit(main())
