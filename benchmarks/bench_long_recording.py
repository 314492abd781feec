"""Benchmark: memory and time of identify, diagnose and export on a 10-minute, 1 kHz
recording against a 10 s one (issue 23, s.2: at most 300 MB peak and no slower per
sample than on 10 s).

Makes two lightly damped free vibrations of the simulated plant (viscous 0.004 1/s and
Coulomb 0.0005 rad/s^2, so the bar still swings after 10 minutes and the whole record is
the free-vibration window), 600 s and 10 s at 1 kHz, as CSV and as MCAP (the recorder's
/telemetry layout), then runs each command as a whole process (`python -m rig.cli ...`),
the long and the short record alternated, and reports for each: wall time, CPU time,
the peak resident size of the largest single process (the kernel's ru_maxrss of the
children) and the peak of the whole process tree (workers included, shared pages counted
once: the sum of /proc/PID/smaps_rollup's Pss, sampled every 20 ms), and the time per
sample on the long record over that on the short one.

    python benchmarks/bench_long_recording.py [--repeat N] [--commands identify,diagnose,export]
        [--rig PATH ...]   # another checkout's rig (e.g. the one before a change), side by side

Failure modes: a command that fails stops the benchmark with its stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DURATIONS_S = (600.0, 10.0)
RATE_HZ = 1000.0


def make_records(folder: Path) -> dict[float, dict[str, Path]]:
    """The two recordings, as CSV and MCAP: {duration: {"csv": path, "mcap": path}}."""
    from rig.logio import TELEMETRY_FIELDS, McapLog
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv

    params = base_plant(0.5, viscous_per_s=0.004, coulomb_rad_s2=0.0005)
    out = {}
    for duration in DURATIONS_S:
        record = hidden_effect_record(params, duration_s=duration, rate_hz=RATE_HZ, theta0_rad=1.0, noise_rad=5e-4, seed=3)
        csv = folder / f"free-{duration:g}s.csv"
        record_to_csv(record, csv)
        mcap = folder / f"free-{duration:g}s.mcap"
        base_ns = 1_700_000_000_000_000_000
        with McapLog(mcap, metadata={"session": {"kind": "free_vibration"}}) as log:
            channel = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
            for i, (t, theta) in enumerate(zip(record.t, record.theta)):
                log.write(channel, base_ns + int(round(t * 1e9)), (5_000_000 + int(round(t * 1e6)), float(theta), 0.0, math.nan, 0.0, 19, 0, i & 0xFFFF))
        out[duration] = {"csv": csv, "mcap": mcap, "samples": record.t.shape[0]}
    return out


def _tree_pss_bytes(pid: int) -> int:
    """The proportional set size of ``pid`` and every descendant, bytes: resident memory
    with each page shared by forked workers counted once in all (their RSS would count it
    in each); 0 once it is gone."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/smaps_rollup") as rollup:
                for line in rollup:
                    if line.startswith("Pss:"):
                        total += int(line.split()[1]) * 1024
                        break
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as children:
                    todo.extend(int(c) for c in children.read().split())
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
    return total


def run(argv: list[str], python_path: Path, cwd: Path) -> dict:
    """One whole process: wall s, CPU s, peak RSS of the largest process and of the tree (MB)."""
    env = {**os.environ, "PYTHONPATH": str(python_path)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", *argv], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    peak = [0]

    def sample():
        while process.poll() is None:
            peak[0] = max(peak[0], _tree_pss_bytes(process.pid))
            time.sleep(0.02)

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    out, err = process.communicate()
    watcher.join()
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if process.returncode != 0:
        raise SystemExit(f"rig {' '.join(argv)} failed ({process.returncode}):\n{err.decode()}")
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        "largest_process_mb": after.ru_maxrss / 1024,  # the largest child so far (kernel: KiB); see main()
        "tree_peak_mb": peak[0] / 1e6,
        "stdout": out.decode(),
    }


COMMANDS = {
    "identify": lambda path, out: ["identify", str(path), "--json"],
    "diagnose": lambda path, out: ["diagnose", str(path), "--json"],
    "export": lambda path, out: ["export", str(path), "--out", str(out), "--force"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--commands", default="identify,diagnose,export")
    parser.add_argument("--rig", action="append", default=[], metavar="PATH", help="another checkout to run side by side")
    args = parser.parse_args()
    checkouts = [ROOT, *map(Path, args.rig)]
    with tempfile.TemporaryDirectory(prefix="bench-long-") as scratch:
        folder = Path(scratch)
        print(f"making the recordings ({', '.join(f'{d:g} s' for d in DURATIONS_S)} at {RATE_HZ:g} Hz) ...", flush=True)
        records = make_records(folder)
        print(f"load {open('/proc/loadavg').read().split()[:3]}", flush=True)
        results: dict = {}
        for _repeat in range(args.repeat):
            for command in args.commands.split(","):
                formats = ("mcap",) if command == "export" else ("csv", "mcap")
                for fmt in formats:
                    for checkout in checkouts:
                        for duration in DURATIONS_S:
                            # ru_maxrss of the children is a running maximum: a fresh
                            # measurement needs a fresh parent, so each run is its own
                            # child python that runs the command and reports.
                            argv = COMMANDS[command](records[duration][fmt], folder / "out.csv")
                            measured = _measured_in_fresh_parent(argv, checkout, folder)
                            key = (command, fmt, str(checkout), duration)
                            results.setdefault(key, []).append(measured)
                            print(
                                f"{command:8} {fmt:4} {duration:5g} s  {checkout.name:12} wall {measured['wall_s']:6.2f} s  "
                                f"cpu {measured['cpu_s']:6.2f} s  largest process {measured['largest_process_mb']:6.0f} MB  "
                                f"tree {measured['tree_peak_mb']:6.0f} MB",
                                flush=True,
                            )
        print("\nper sample, long over short (median of the runs):")
        for (command, fmt, checkout, duration), runs in sorted(results.items()):
            if duration != DURATIONS_S[0]:
                continue
            short = results[(command, fmt, checkout, DURATIONS_S[1])]
            n_long, n_short = records[DURATIONS_S[0]]["samples"], records[DURATIONS_S[1]]["samples"]
            wall = _median([r["wall_s"] for r in runs]) / n_long / (_median([r["wall_s"] for r in short]) / n_short)
            cpu = _median([r["cpu_s"] for r in runs]) / n_long / (_median([r["cpu_s"] for r in short]) / n_short)
            rss = max(r["largest_process_mb"] for r in runs)
            tree = max(r["tree_peak_mb"] for r in runs)
            print(
                f"  {command:8} {fmt:4} {Path(checkout).name:12} wall {wall:5.2f}x  cpu {cpu:5.2f}x  "
                f"peak: largest process {rss:5.0f} MB, tree {tree:5.0f} MB"
            )
        print(f"load {open('/proc/loadavg').read().split()[:3]}")


def _measured_in_fresh_parent(argv: list[str], checkout: Path, cwd: Path) -> dict:
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(ROOT / 'benchmarks')!r})\n"
        "from bench_long_recording import run\n"
        "from pathlib import Path\n"
        f"result = run({argv!r}, Path({str(checkout)!r}), Path({str(cwd)!r}))\n"
        "result.pop('stdout')\n"
        "print(json.dumps(result))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(done.stderr or done.stdout)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _median(values: list[float]) -> float:
    values = sorted(values)
    return values[len(values) // 2] if len(values) % 2 else 0.5 * (values[len(values) // 2 - 1] + values[len(values) // 2])


if __name__ == "__main__":
    main()
