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
    python benchmarks/bench_loop.py --rates 1000 --live --runs 5 [--stall 5]

``--live`` runs each rate ``--runs`` times without and with the live view (`rig.live`:
server, telemetry feed, the tick log's tap), alternated, with one client subscribed to
everything in a process of its own (benchmarks/live_client.py); the table adds what the
client received: ticks against the log's, telemetry against what the server sent (and
against every sample the driver received). ``--stall S`` adds a third run each round
whose client stops reading for S seconds 2 s into the run; its row gives the deadline
misses within that window (the runs without a stall: the same window) and the
process's resident memory (first, largest, last sample, every 0.1 s, by the client).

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
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rig.connect import open_rig  # noqa: E402
from rig.control.config import load_balance_config  # noqa: E402
from rig.control.design import design_lqr  # noqa: E402
from rig.control.loop import run_balance  # noqa: E402
from rig.control.ticklog import TICK_TOPIC, McapTickLog  # noqa: E402
from rig.logio import EVENTS_TOPIC, TELEMETRY_TOPIC, read_channel  # noqa: E402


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


STALL_AT_S = 2.0
"""Seconds after the client's first message when a stalling client stops reading."""


def start_client(url: str, stall_s: float) -> subprocess.Popen:
    """benchmarks/live_client.py on ``url``, returned once it has subscribed to everything."""
    client = subprocess.Popen(
        [sys.executable, str(ROOT / "benchmarks" / "live_client.py"), url, "--topics", TELEMETRY_TOPIC, TICK_TOPIC, EVENTS_TOPIC,
         "--pid", str(os.getpid()), "--stall", str(stall_s), "--stall-at", str(STALL_AT_S)],
        stdout=subprocess.PIPE,
        text=True,
    )
    if client.stdout.readline().strip() != "ready":
        client.kill()
        raise SystemExit("bench_loop: the live client did not subscribe")
    return client


def bench(rate_hz: float, duration_s: float, sim_priority: int, live: str | None = None, stall_s: float = 0.0) -> dict:
    """One run; ``live``: None, "client" (a client subscribed) or "stall" (it stops reading)."""
    config = dataclasses.replace(load_balance_config(None), rate_hz=float(rate_hz))
    params = config.nominal_plant.parameters()
    design = design_lqr(params, config.rate_hz, config.design.q, config.design.r)
    proc, port, sim_note = start_simulator(sim_priority)
    server = client = feed = None
    if live is not None:
        from rig.live import LiveAddress, LiveServer
        from rig.live.feeds import RigTelemetryFeed

        server = LiveServer(LiveAddress("127.0.0.1", 0), name="bench_loop")
    try:
        with tempfile.TemporaryDirectory() as tmp, open_rig(port) as rig:
            if server is not None:
                feed = RigTelemetryFeed(server, rig)
            log = McapTickLog(Path(tmp) / "bench.mcap", tap=server.tap() if server is not None else None)
            if server is not None:
                client = start_client(server.url, stall_s if live == "stall" else 0.0)
                deadline = time.monotonic() + 10
                while not all(c.subscribers for c in server.channels.values()) and time.monotonic() < deadline:
                    time.sleep(0.01)
            try:
                rig.simulator.hold(math.pi - 0.05)
                samples_before = rig.counters().telemetry_samples
                result = run_balance(rig, design, config, duration_s=duration_s, log=log)
                samples = rig.counters().telemetry_samples - samples_before
            finally:
                if feed is not None:
                    feed.stop()
                log.close()
                if server is not None:
                    server.close()
            ticks = read_channel(Path(tmp) / "bench.mcap", TICK_TOPIC).values
            tick_times = read_channel(Path(tmp) / "bench.mcap", TICK_TOPIC).log_time_ns
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    received = None
    if client is not None:
        out, _ = client.communicate(timeout=30)
        received = json.loads(out.strip().splitlines()[-1])
    engaged = ticks[ticks["engaged"] > 0]
    periods = int(round((engaged["actual_wake_s"][-1] - engaged["actual_wake_s"][0]) * rate_hz)) + 1
    window = _stall_window(ticks, tick_times, received)
    misses = ticks["deadline_misses"]
    in_window = (ticks["actual_wake_s"] >= window[0]) & (ticks["actual_wake_s"] <= window[1])
    row_live = None
    if server is not None:
        counts = received["counts"]
        channels = server.stats()["channels"]
        row_live = {
            "ticks_received": counts.get(TICK_TOPIC, 0),
            "ticks_logged": len(ticks),
            "telemetry_received": counts.get(TELEMETRY_TOPIC, 0),
            "telemetry_sent": channels[TELEMETRY_TOPIC]["published"],
            "telemetry_samples": samples,
            "dropped": server.dropped,
            "stall": received["stall"],
            "rss_kib": received["rss_kib"],
        }
    return {
        "mode": live or "off",
        "live": row_live,
        "window_s": window,
        "window_misses": int(misses[in_window][-1] - misses[in_window][0]) if in_window.sum() > 1 else 0,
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


def _stall_window(ticks, tick_times, received) -> tuple[float, float]:
    """The stall, on the loop clock (s since the loop's start); else 2 s .. 2 s + 5 s after the catch."""
    if received and received["stall"]["from_s"] is not None:
        first_ns = received["first_log_time_ns"].get(TICK_TOPIC, int(tick_times[0]))
        offset = (first_ns - int(tick_times[0])) * 1e-9 + float(ticks["actual_wake_s"][0])
        return (offset + received["stall"]["from_s"], offset + received["stall"]["to_s"])
    engaged = ticks["actual_wake_s"][ticks["engaged"] > 0]
    start = float(engaged[0]) if len(engaged) else 0.0
    return (start + STALL_AT_S, start + STALL_AT_S + 5.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds balanced per rate")
    parser.add_argument("--sim-priority", type=int, default=40, help="SCHED_FIFO priority of the simulator (0: normal)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--live", action="store_true", help="alternate runs without and with the live view and a client")
    parser.add_argument("--runs", type=int, default=1, help="with --live: rounds per rate")
    parser.add_argument("--stall", type=float, default=0.0, metavar="S", help="with --live: add a run whose client stops reading for S s")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    if args.live:
        modes = [None, "client"] + (["stall"] if args.stall > 0 else [])
        rows = []
        for rate in args.rates:
            for _round in range(args.runs):
                for mode in modes:
                    rows.append(bench(rate, args.duration, args.sim_priority, mode, args.stall))
                    rows[-1]["load"] = os.getloadavg()[0]
        if args.json:
            print(json.dumps(rows, indent=1))
        else:
            _live_table(rows)
        return 0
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


def _live_table(rows) -> None:
    print("| rate | live view | outcome | achieved | misses | misses in the stall window | jitter p99/max | ticks received | telemetry received "
          "| dropped | memory first/max/last | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        j, lv = r["period_jitter_us"], r["live"]
        received = telemetry = dropped = memory = ""
        if lv is not None:
            received = f"{lv['ticks_received']} / {lv['ticks_logged']} ({100 * lv['ticks_received'] / max(lv['ticks_logged'], 1):.2f} %)"
            telemetry = (f"{lv['telemetry_received']} / {lv['telemetry_sent']} sent ({100 * lv['telemetry_received'] / max(lv['telemetry_sent'], 1):.2f} %; "
                         f"{lv['telemetry_samples']} arrived)")
            dropped = str(lv["dropped"])
            m = lv["rss_kib"]
            memory = f"{m['first'] / 1024:.1f} / {m['max'] / 1024:.1f} / {m['last'] / 1024:.1f} MiB" if m else ""
        mode = {"off": "off", "client": "one client", "stall": "client stalls"}[r["mode"]]
        print(
            f"| {r['rate_hz']:g} Hz | {mode} | {r['outcome']}{'' if r['outcome'] == 'balanced' else ' (' + r['reason'] + ')'} "
            f"| {r['achieved_hz']:.1f} Hz ({100 * r['achieved_hz'] / r['rate_hz']:.2f} %) | {r['deadline_misses']} ({r['miss_percent']:.2f} %) "
            f"| {r['window_misses']} | {j['p99']:.0f} / {j['max']:.0f} us | {received} | {telemetry} | {dropped} | {memory} | {r['load']:.1f} |"
        )
    print(f"{os.cpu_count()} CPUs; load = 1-min load average after each run")
    for note in sorted({n for r in rows for n in r["notes"]}):
        print(f"note: {note}")


if __name__ == "__main__":
    sys.exit(main())
