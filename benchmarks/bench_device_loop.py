"""The balance loop on the host beside the loop on the device, idle and under a CPU hog; run by hand.

    python benchmarks/bench_device_loop.py [--rate 1000] [--duration 10] [--runs 2] [--hogs 2]
                                           [--firmware c] [--normal-scheduling]

For each load (idle; then --hogs busy processes, `while True: pass`, started before the
run and killed after it) and each loop (`rig balance --lift` on the host loop, and
`rig balance --on-device --lift`), starts `rig sim --pty --firmware FIRMWARE` (the
simulated rig in real time, the C device behind it) and runs the balance loop against
its pty for --duration seconds, --runs times, alternating the two loops so that the
load hits them alike. Prints per run: the achieved rate, the deadline misses (the host
loop counts its own; the device loop's are the ticks the device missed, LoopReport
overruns), the period jitter (p99 and max: the host loop's wake-ups on the host clock,
the device loop's ticks on the device clock), the angle RMS while held and the track
used (max |x|), and the load average. The device's ticks follow the simulator's plant
steps (the tick's source behind the simulator), so what it misses are steps, and the
host's scheduling reaches it only through the link (the pings, and the grace when they
stop). On hardware the tick comes from the board's timer: not measured here.
--normal-scheduling runs both with a balance config whose real-time section asks for no
SCHED_FIFO and no mlockall (a lab PC where python has no CAP_SYS_NICE).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def hog() -> None:
    while True:
        pass


def one_run(loop: str, args, log: Path) -> dict:
    sim = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--firmware", args.firmware, "--json"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = json.loads(sim.stdout.readline())["port"]
        command = [sys.executable, "-m", "rig.cli", "balance", "--port", port, "--lift", "--rate", str(args.rate),
                   "--duration", str(args.duration), "--json", "--out", str(log), "--force"]
        if loop == "device":
            command.append("--on-device")
        if args.balance_config is not None:
            command += ["--balance-config", str(args.balance_config)]
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=args.duration * 4 + 60)
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    try:
        return json.loads(done.stdout)
    except ValueError:
        return {"outcome": "error", "reason": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "no output"}


def line(loop: str, result: dict) -> str:
    if "achieved_hz" not in result:
        return f"  {loop:6s} {result['outcome']}: {result['reason']}"
    j = result["period_jitter_us"]
    return (f"  {loop:6s} {result['outcome']:8s} {result['achieved_hz']:8.1f} Hz  misses {result['deadline_misses']:5d}  "
            f"jitter p99 {j['p99']:7.0f} us max {j['max']:7.0f} us  rms alpha {result['rms_alpha']:.4f} rad  "
            f"max |x| {result['max_abs_x']:.3f} m")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--firmware", choices=("c", "python"), default="c")
    parser.add_argument("--normal-scheduling", action="store_true", help="no SCHED_FIFO, no mlockall for either loop")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        args.balance_config = None
        if args.normal_scheduling:
            import yaml

            base = yaml.safe_load((ROOT / "configs" / "balance.yaml").read_text())
            base.setdefault("realtime", {}).update(fifo_priority=0, lock_memory=False)
            args.balance_config = Path(tmp) / "balance.yaml"
            args.balance_config.write_text(yaml.safe_dump(base))
        for hogs in (0, args.hogs):
            workers = [multiprocessing.Process(target=hog, daemon=True) for _ in range(hogs)]
            for w in workers:
                w.start()
            try:
                print(f"{'idle' if not hogs else f'{hogs} busy processes'} (load {' '.join(f'{x:.2f}' for x in os.getloadavg())}):")
                for run in range(args.runs):
                    for loop in (("host", "device") if run % 2 == 0 else ("device", "host")):
                        print(line(loop, one_run(loop, args, Path(tmp) / f"{loop}.mcap")), flush=True)
            finally:
                for w in workers:
                    w.terminate()
                    w.join()
            print(f"  load after {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
