"""The simulated rig's two device logics side by side: the Python one and the C core.

Run by hand: `python benchmarks/bench_sim_device.py [--rounds N] [--parts device,balance,suite,pty]`.
Every part alternates the two in one run, so the machine's load hits both alike; it
prints the load (`os.getloadavg`) before and after each part. The figures go in the
docs/benchmarks.md ("The simulated rig") and firmware/README.md; they decide which is the default.

- device: CPU seconds per simulated second of the device alone (board, physics at
  4 kHz, firmware), telemetry at 1 kHz and a SetVelocity every millisecond (a balance
  loop's traffic); the best and median of the rounds.
- balance: CPU seconds per simulated second of a whole in-process `rig balance --sim
  --lift` (driver, loop, estimator, device) over 5 s of balance.
- suite: wall seconds of the driver suite (tests/driver/test_driver_suite.py) in
  process for each device (pytest in a subprocess).
- serve: the pty server's CPU share (user + system time of the `rig sim --pty
  --firmware X` process over wall time) while a client here sends SetVelocity every
  millisecond and reads 1 kHz telemetry for D seconds, with the client's link counters.
- pty: `rig balance --port P --lift --duration D` at 1 kHz over `rig sim --pty
  --firmware X` in real time: the loop's statistics as balance reports them (achieved
  rate, deadline misses, period jitter, outcome) and the pty server's CPU share.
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
sys.path.insert(0, str(ROOT))  # this checkout's rig, not an installed one
FIRMWARES = ("python", "c")


def load() -> str:
    return "load %.2f %.2f %.2f" % os.getloadavg()


def device_cost(firmware: str, seconds: float = 5.0) -> float:
    from firmware_protocol import codec
    from firmware_protocol.messages import SetVelocity, StartTelemetry
    from rig.sim.device import make_device

    device = make_device(None, firmware)
    device.receive(codec.encode(StartTelemetry(1000), 0), 0.0)
    steps = int(seconds * 1000)
    start = time.process_time()
    for i in range(1, steps + 1):
        t = i * 0.001
        for q in range(1, 5):  # the in-process link's 250 us quantum
            device.advance_to(t - 0.001 + q * 0.00025)
            device.take_output(t - 0.001 + q * 0.00025)
        device.receive(codec.encode(SetVelocity(0.01 * (i % 7) - 0.03), i & 0xFFFF), t)
    return (time.process_time() - start) / seconds


def balance_cost(firmware: str, seconds: float = 5.0) -> float:
    import dataclasses
    import math

    from rig.configuration import SimConfig
    from rig.connect import open_rig
    from rig.control.config import BalanceConfig
    from rig.control.design import design_lqr
    from rig.control.loop import run_balance

    config = BalanceConfig()
    design = design_lqr(config.nominal_plant.parameters(), config.rate_hz, config.design.q, config.design.r)
    rig = open_rig(sim=True, sim_config=dataclasses.replace(SimConfig(), start_angle_rad=math.pi - 0.05), sim_firmware=firmware)
    start_cpu = time.process_time()
    start_sim = rig.clock.now()
    result = run_balance(rig, design, config, duration_s=seconds)
    cpu = time.process_time() - start_cpu
    simulated = rig.clock.now() - start_sim
    rig.close()
    assert result.outcome == "balanced", result
    return cpu / simulated


def suite_time(firmware: str) -> float:
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/driver/test_driver_suite.py", "-k", f"inprocess-{firmware}"],
        cwd=ROOT, capture_output=True, text=True,
    )
    elapsed = time.monotonic() - start
    if done.returncode != 0:
        raise SystemExit(f"driver suite failed with {firmware}:\n{done.stdout[-2000:]}")
    return elapsed


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def serve_share(firmware: str, duration_s: float) -> tuple[float, dict]:
    from rig.connect import open_rig

    server = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--json", "--firmware", firmware],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = json.loads(server.stdout.readline())["port"]
        rig = open_rig(port=port)
        try:
            rig.start_telemetry(1000)
            rig.wait_for_sample(1.0)
            cpu0, t0 = cpu_seconds(server.pid), time.monotonic()
            deadline = t0
            while deadline < t0 + duration_s:
                deadline += 1e-3
                rig.clock.sleep_until(deadline)
                rig.set_velocity(0.0)
                rig.latest()
            share = (cpu_seconds(server.pid) - cpu0) / (time.monotonic() - t0)
            counters = rig.counters()
        finally:
            rig.close()
        return share, {"samples": counters.telemetry_samples, "gaps": counters.sequence_gaps, "crc_errors": counters.crc_errors}
    finally:
        server.terminate()
        server.wait()


def pty_balance(firmware: str, duration_s: float) -> dict:
    server = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--json", "--firmware", firmware],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = json.loads(server.stdout.readline())["port"]
        with tempfile.TemporaryDirectory() as scratch:
            cpu0, t0 = cpu_seconds(server.pid), time.monotonic()
            done = subprocess.run(
                [sys.executable, "-m", "rig.cli", "balance", "--port", port, "--lift", "--duration", str(duration_s),
                 "--json", "--out", str(Path(scratch) / "b.mcap")],
                cwd=ROOT, capture_output=True, text=True,
            )
            share = (cpu_seconds(server.pid) - cpu0) / (time.monotonic() - t0)
        try:
            result = json.loads(done.stdout)
        except json.JSONDecodeError:
            result = {"outcome": "error", "reason": done.stderr.strip().splitlines()[-1:]}
        result["server_cpu_share"] = share
        return result
    finally:
        server.terminate()
        server.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--parts", default="device,balance,suite,serve,pty")
    parser.add_argument("--pty-seconds", type=float, default=10.0)
    args = parser.parse_args()
    parts = args.parts.split(",")
    if "device" in parts:
        print(f"-- device alone, CPU s per simulated s ({load()})")
        costs = {f: [] for f in FIRMWARES}
        for _ in range(args.rounds):
            for f in FIRMWARES:
                costs[f].append(device_cost(f))
        for f in FIRMWARES:
            print(f"  {f:6s} best {min(costs[f]) * 1e3:6.1f} ms  median {statistics.median(costs[f]) * 1e3:6.1f} ms")
        print(f"  python/c (medians) {statistics.median(costs['python']) / statistics.median(costs['c']):.2f}  ({load()})")
    if "balance" in parts:
        print(f"-- in-process balance, CPU s per simulated s ({load()})")
        costs = {f: [] for f in FIRMWARES}
        for _ in range(args.rounds):
            for f in FIRMWARES:
                costs[f].append(balance_cost(f))
        for f in FIRMWARES:
            print(f"  {f:6s} best {min(costs[f]) * 1e3:6.1f} ms  median {statistics.median(costs[f]) * 1e3:6.1f} ms")
        print(f"  python/c (medians) {statistics.median(costs['python']) / statistics.median(costs['c']):.2f}  ({load()})")
    if "suite" in parts:
        print(f"-- driver suite in process, wall s ({load()})")
        times = {f: [] for f in FIRMWARES}
        for _ in range(max(1, args.rounds // 2)):
            for f in FIRMWARES:
                times[f].append(suite_time(f))
        for f in FIRMWARES:
            print(f"  {f:6s} " + " ".join(f"{t:.2f}" for t in times[f]) + f"  median {statistics.median(times[f]):.2f} s")
        print(f"  ({load()})")
    if "serve" in parts:
        print(f"-- pty server CPU share at 1 kHz SetVelocity + 1 kHz telemetry, {args.pty_seconds:g} s ({load()})")
        shares = {f: [] for f in FIRMWARES}
        for _ in range(args.rounds):
            for f in FIRMWARES:
                share, counters = serve_share(f, args.pty_seconds)
                shares[f].append(share)
                print(f"  {f:6s} {share * 100:5.1f} % of a core  {counters}  ({load()})")
        for f in FIRMWARES:
            print(f"  {f:6s} median {statistics.median(shares[f]) * 100:.1f} %")
    if "pty" in parts:
        print(f"-- 1 kHz balance --lift over rig sim --pty, {args.pty_seconds:g} s ({load()})")
        for _ in range(max(1, args.rounds // 2)):
            for f in FIRMWARES:
                r = pty_balance(f, args.pty_seconds)
                jitter = r.get("period_jitter_us") or {}
                print(f"  {f:6s} {r.get('outcome')} ({r.get('reason')}) achieved {r.get('achieved_hz', float('nan')):.1f} Hz, "
                      f"misses {r.get('deadline_misses')}, jitter p50/p99/max {jitter.get('p50')}/{jitter.get('p99')}/{jitter.get('max')} us, "
                      f"server CPU {r['server_cpu_share'] * 100:.0f} % ({load()})")


if __name__ == "__main__":
    main()
