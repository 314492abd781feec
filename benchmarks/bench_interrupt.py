"""How long `rig identify`, `rig diagnose`, `rig record` and `rig balance` take to stop
after Ctrl-C or SIGTERM (targets: 0.5 s for the first two, 1 s with the log finished for
the others).

    python benchmarks/bench_interrupt.py [--runs 5] [--after 0.5 1.5 3] [--commands ...] [FILE]

Starts the command (the signal goes that long after the start, or for record and balance
after their log appears: identify and diagnose on FILE, default a 60 s, 1 kHz synthetic record
with Coulomb friction and quadratic drag written to a temporary folder; record and
balance on the in-process simulated rig, logging to a temporary file whose closing
records are checked) as a whole process in its own session,
sends SIGINT to its process group (as a terminal's Ctrl-C does) or SIGTERM to it after
each delay, and measures from the signal to the process's exit (and to the exit of every
worker process it started). Prints one line per command, signal and delay: the median and
the worst of the runs, the exit codes seen and whether stderr was the one expected line.
Give the load average along with the figures (they are printed).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        try:
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for c in map(int, children):
            if c not in found:
                found.add(c)
                todo.append(c)
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(p)
    return alive


def measure(argv: list[str], how: str, after_s: float, wait_for: Path | None = None) -> tuple[float, int, str]:
    """(seconds from the signal to the exit of the process and its workers, exit code, stderr).

    The signal goes ``after_s`` after the start, or after ``wait_for`` (a log file) appears:
    a run still starting up (imports, the design) is not what is measured."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", *argv], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while wait_for is not None and not wait_for.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(after_s)
    if process.poll() is not None:
        raise SystemExit(f"{' '.join(argv)} ended before {after_s} s: give a longer FILE or a shorter delay")
    family = _descendants(process.pid)
    sent = time.monotonic()
    if how == "SIGINT":
        os.killpg(process.pid, signal.SIGINT)
    else:
        os.kill(process.pid, signal.SIGTERM)
    while process.poll() is None:
        family |= _descendants(process.pid)
        time.sleep(0.001)
    while _alive(family):
        time.sleep(0.001)
    took = time.monotonic() - sent
    err = process.stderr.read().decode()
    return took, process.returncode, err


def _finished(log: Path) -> bool:
    """Whether the log is a complete MCAP file that the reader opens (its summary written)."""
    from rig.logio import read_metadata
    from rig.logio.reader import ends_complete

    try:
        read_metadata(log)
    except Exception:  # noqa: BLE001 - any failure to read means not finished
        return False
    return ends_complete(log)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--after", type=float, nargs="+", default=[0.5, 1.5, 3.0])
    parser.add_argument("--commands", nargs="+", default=["identify", "diagnose", "record", "balance"])
    args = parser.parse_args()
    if args.file is None:
        from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

        params = with_effects(base_plant(0.5, viscous_per_s=0.03), "coulomb", "quadratic_drag")
        record = hidden_effect_record(params, rate_hz=1000, duration_s=60, theta0_rad=1.2, noise_rad=3e-4, seed=50)
        args.file = str(Path(tempfile.mkdtemp()) / "long.csv")
        record_to_csv(record, args.file)
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}; {args.runs} runs each; file {args.file}")
    expected = {"SIGINT": ("rig: interrupted\n", 130), "SIGTERM": ("rig: terminated (SIGTERM)\n", 143)}
    folder = Path(tempfile.mkdtemp())
    argv = {
        "identify": lambda log: ["identify", args.file],
        "diagnose": lambda log: ["diagnose", args.file],
        "record": lambda log: ["record", "--sim", "--duration", "300", "--json", "--force", "--out", str(log)],
        "balance": lambda log: ["balance", "--sim", "--duration", "600", "--json", "--force", "--out", str(log)],
    }
    for command in args.commands:
        for how in ("SIGINT", "SIGTERM"):
            for after in args.after:
                times, codes, clean, finished = [], set(), True, True
                for run in range(args.runs):
                    log = folder / f"{command}-{how}-{after}-{run}.mcap"
                    took, code, err = measure(argv[command](log), how, after, None if command in ("identify", "diagnose") else log)
                    times.append(took)
                    codes.add(code)
                    if command in ("identify", "diagnose"):
                        clean &= err == expected[how][0]
                    else:
                        finished &= _finished(log)
                print(
                    f"{command:9} {how:7} after {after:4.1f} s: median {statistics.median(times) * 1e3:6.1f} ms, "
                    f"worst {max(times) * 1e3:6.1f} ms; exit {sorted(codes)}; "
                    + (f"stderr one line: {clean}" if command in ("identify", "diagnose") else f"log finished: {finished}")
                )
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
