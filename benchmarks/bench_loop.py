"""Benchmark: the balance loop's achieved rate and timing over the pty simulator, real time.

For each rate (default 200, 500, 1000 Hz) it starts `rig sim --pty` in a child process,
connects the real serial driver to its pseudo-terminal, has the simulated operator hold
the bar 0.05 rad from upright, and balances for ``--duration`` seconds (default 10) with
the shipped configs/balance.yaml (SCHED_FIFO, mlockall, timer slack, gc frozen, spin
before each deadline). It prints one Markdown table row per rate: outcome, achieved rate
(and as % of the target), deadline misses (count and % of periods), period jitter
|interval - period| and wake lateness (wake - deadline) percentiles, the tick's compute
time, and the age of the telemetry sample used.

The simulator stands in for the rig's microcontroller, which in reality does not share
the host's CPU; ``--sim-priority`` (default 40) puts the simulator process on SCHED_FIFO
below the loop so that it keeps real time on a busy two-core machine (0: leave it on
normal scheduling).

    python benchmarks/bench_loop.py [--rates 200 500 1000] [--duration 10] [--json]

Failure modes: exits with a message when the simulator does not start (no pty) or the
handshake fails; a refused SCHED_FIFO is reported in the notes column, not fatal.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rig.connect import open_rig  # noqa: E402
from rig.control.config import load_balance_config  # noqa: E402
from rig.control.design import design_lqr  # noqa: E402
from rig.control.loop import run_balance  # noqa: E402
from rig.control.ticklog import TICK_TOPIC, McapTickLog  # noqa: E402
from rig.logio import read_channel  # noqa: E402


def start_simulator(priority: int) -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "sim", "--pty", "--json"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = proc.stdout.readline()
    if not line:
        proc.kill()
        raise SystemExit("bench_loop: `rig sim --pty` did not start")
    port = json.loads(line)["port"]
    note = ""
    if priority > 0:
        try:
            os.sched_setscheduler(proc.pid, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            note = f"simulator SCHED_FIFO refused ({exc.strerror})"
    return proc, port, note


def percentiles(values, scale=1e6) -> tuple[float, float, float]:
    values = np.asarray(values, dtype=float)
    return tuple(float(v) * scale for v in (np.percentile(values, 50), np.percentile(values, 99), np.max(values)))


def bench(rate_hz: float, duration_s: float, sim_priority: int) -> dict:
    config = dataclasses.replace(load_balance_config(None), rate_hz=float(rate_hz))
    params = config.nominal_plant.parameters()
    design = design_lqr(params, config.rate_hz, config.design.q, config.design.r)
    proc, port, sim_note = start_simulator(sim_priority)
    try:
        with tempfile.TemporaryDirectory() as tmp, open_rig(port) as rig:
            log = McapTickLog(Path(tmp) / "bench.mcap")
            try:
                rig.simulator.hold(math.pi - 0.05)
                result = run_balance(rig, design, config, duration_s=duration_s, log=log)
            finally:
                log.close()
            ticks = read_channel(Path(tmp) / "bench.mcap", TICK_TOPIC).values
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    engaged = ticks[ticks["engaged"] > 0]
    periods = int(round((engaged["actual_wake_s"][-1] - engaged["actual_wake_s"][0]) * rate_hz)) + 1
    return {
        "rate_hz": rate_hz,
        "outcome": result.outcome,
        "reason": result.reason,
        "achieved_hz": result.achieved_hz,
        "ticks": result.ticks,
        "deadline_misses": result.deadline_misses,
        "miss_percent": 100.0 * result.deadline_misses / max(periods, 1),
        "period_jitter_us": result.period_jitter_us,
        "wake_lateness_us": result.wake_lateness_us,
        "compute_us": dict(zip(("p50", "p99", "max"), percentiles(ticks["compute_s"]))),
        "telemetry_age_us": dict(zip(("p50", "p99", "max"), percentiles(ticks["telemetry_age_s"]))),
        "notes": list(result.notes) + ([sim_note] if sim_note else []),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds balanced per rate")
    parser.add_argument("--sim-priority", type=int, default=40, help="SCHED_FIFO priority of the simulator (0: normal)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    rows = [bench(rate, args.duration, args.sim_priority) for rate in args.rates]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print("| rate | outcome | achieved | misses | period jitter p50/p99/max | wake lateness p50/p99/max | compute p50/p99 | sample age p50/p99 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        j, w, c, a = r["period_jitter_us"], r["wake_lateness_us"], r["compute_us"], r["telemetry_age_us"]
        print(
            f"| {r['rate_hz']:g} Hz | {r['outcome']}{'' if r['outcome'] == 'balanced' else ' (' + r['reason'] + ')'} "
            f"| {r['achieved_hz']:.1f} Hz ({100 * r['achieved_hz'] / r['rate_hz']:.2f} %) "
            f"| {r['deadline_misses']} ({r['miss_percent']:.2f} %) | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} us "
            f"| {w['p50']:.0f} / {w['p99']:.0f} / {w['max']:.0f} us | {c['p50']:.0f} / {c['p99']:.0f} us | {a['p50']:.0f} / {a['p99']:.0f} us |"
        )
    print(f"load average (1 min) before the run: {load:.2f} on {os.cpu_count()} CPUs")
    notes = sorted({n for r in rows for n in r["notes"]})
    for note in notes:
        print(f"note: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
