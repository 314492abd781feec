"""Benchmark: `rig balance --swing-up` over randomized plants, in virtual time, as an operator runs it.

Each trial draws a simulated rig whose true a, l, c1 and Coulomb c2 are each off the
shipped configs/sim.yaml by a uniform factor in [0.8, 1.2], a noise seed, and an initial
swing (a third start hanging at rest, the rest let go from |theta0| up to 1.5 rad); then,
through the real commands in this process, it records 20 s of free vibration and drive
steps on that rig (`rig record --sim`), identifies it (`rig identify --models
coulomb,cubic`: the cubic model for the LQR, the Coulomb fit the swing-up uses, the
drive constant; the linear model is used by neither), and runs
`rig balance --sim --swing-up --params results.yaml --duration 10 --fault push@5` from
the initial swing. A trial succeeds when the run is "balanced" in one attempt: swung up,
caught, held 10 s through the push, let down. It prints the success rate, the
distribution of swing-up times (start to catch) and of the track used while swinging
(max |x|), the refusals and failures with their reasons, and with ``--json-out`` every
trial as one JSON line.

    python benchmarks/bench_swingup.py [--trials 100] [--seed 0] [--json-out FILE] [--keep DIR]

Also ``--default``: the default simulated rig from hanging at rest (the issue's first
target), once, with its JSON. ``--realtime N``: N runs of `rig balance --port P --swing-up
--duration 10` at 1 kHz over `rig sim --pty` (the simulator on SCHED_FIFO 40 when
permitted, as benchmarks/bench_loop.py does), each a table row with the loop statistics
balance reports (achieved rate, deadline misses, period jitter) and the load average;
these depend on the machine's load, so say it with every figure.

Failure modes: a trial whose record or identify step fails is counted and listed as
such (its exit code and last error line), never silently dropped.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rig.cli import main as rig_main  # noqa: E402
from rig.configuration import SimConfig, to_mapping  # noqa: E402


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = rig_main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ""


def draw_trial(index: int, seed: int) -> dict:
    """The trial's true plant factors, noise seed and initial angle."""
    rng = np.random.default_rng([seed, index])
    factors = {name: float(rng.uniform(0.8, 1.2)) for name in ("drive_per_s", "length_m", "viscous_per_s", "coulomb_rad_s2")}
    start = 0.0 if index % 3 == 0 else float(rng.uniform(-1.5, 1.5))
    return {"trial": index, "factors": factors, "noise_seed": int(1000 * seed + index), "start_angle_rad": start}


def run_trial(trial: dict, work: Path) -> dict:
    base = SimConfig()
    plant = dataclasses.replace(base.plant, **{k: getattr(base.plant, k) * f for k, f in trial["factors"].items()})
    sim = dataclasses.replace(base, plant=plant, seed=trial["noise_seed"])
    sim_file = work / "sim.yaml"
    sim_file.write_text(yaml.safe_dump(json.loads(json.dumps(to_mapping(sim)))))
    free, drive, results, log = work / "free.mcap", work / "drive.mcap", work / "results.yaml", work / "balance.mcap"
    row = dict(trial)
    steps = [
        ("record", ["record", "--sim", "--sim-config", str(sim_file), "--out", str(free), "--force", "--json", "--duration", "20"]),
        ("record drive steps", ["record", "--sim", "--sim-config", str(sim_file), "--drive-step", "--out", str(drive), "--force", "--json"]),
        ("identify", ["identify", str(free), "--drive", str(drive), "--models", "coulomb,cubic", "--out", str(results), "--force", "--json"]),
    ]
    for name, argv in steps:
        code, _out, err = _run(argv)
        if code != 0:
            row.update(outcome="step_failed", reason=name, message=_last_line(err))
            return row
    identified = yaml.safe_load(results.read_text())
    row["identified"] = {
        "k": identified["plant"]["stiffness_per_s2"],
        "a": identified["plant"]["drive_per_s"],
        "coulomb": identified["fits"].get("coulomb", {}).get("params"),
    }
    argv = [
        "balance", "--sim", "--sim-config", str(sim_file), "--swing-up", "--params", str(results), "--start-angle",
        f"{trial['start_angle_rad']!r}", "--duration", "10", "--fault", "push@5", "--json", "--log", str(log), "--force",
    ]
    code, out, err = _run(argv)
    if not out.strip():
        row.update(outcome="refused" if code == 2 else "error", reason=f"exit {code}", message=_last_line(err))
        return row
    result = json.loads(out)
    row.update(
        outcome=result["outcome"], reason=result["reason"], message=_last_line(err), swing_up=result["swing_up"],
        max_abs_alpha=result["max_abs_alpha"], max_abs_x=result["max_abs_x"],
    )
    return row


def _percentiles(values) -> str:
    if not values:
        return "none"
    v = np.asarray(values)
    return f"p50 {np.percentile(v, 50):.2f}, p90 {np.percentile(v, 90):.2f}, max {v.max():.2f} (min {v.min():.2f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json-out", metavar="FILE", help="write every trial as one JSON line")
    parser.add_argument("--keep", metavar="DIR", help="keep each trial's files in DIR/trial-N (default: a temporary directory)")
    parser.add_argument("--default", action="store_true", help="only the default simulated rig from hanging at rest")
    parser.add_argument("--realtime", type=int, metavar="N", help="N real-time runs at 1 kHz over `rig sim --pty`")
    args = parser.parse_args()

    if args.realtime:
        return realtime(args.realtime)

    if args.default:
        with tempfile.TemporaryDirectory() as tmp:
            code, out, err = _run(["balance", "--sim", "--swing-up", "--duration", "10", "--json", "--log", str(Path(tmp) / "d.mcap")])
        print(out.strip() or err.strip())
        return code

    rows = []
    sink = open(args.json_out, "w") if args.json_out else None
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(args.trials):
            trial = draw_trial(index, args.seed)
            work = Path(args.keep) / f"trial-{index}" if args.keep else Path(tmp) / f"trial-{index}"
            work.mkdir(parents=True, exist_ok=True)
            row = run_trial(trial, work)
            rows.append(row)
            if sink:
                sink.write(json.dumps(row) + "\n")
                sink.flush()
            ok = sum(1 for r in rows if _succeeded(r))
            elapsed = time.perf_counter() - started
            print(
                f"\rtrial {index + 1}/{args.trials}: {ok} succeeded, {elapsed:.0f} s ({row['outcome']}: {row.get('reason')})   ",
                end="", file=sys.stderr, flush=True,
            )
    print(file=sys.stderr)
    if sink:
        sink.close()

    succeeded = [r for r in rows if _succeeded(r)]
    caught = [r for r in rows if r.get("swing_up", {}).get("caught")]
    print(f"trials: {len(rows)} (a, l, c1, Coulomb c2 each x U[0.8, 1.2]; seed {args.seed})")
    print(f"caught, held 10 s through a push at 5 s and let down, in one attempt: {len(succeeded)} ({100.0 * len(succeeded) / len(rows):.0f} %)")
    print(f"caught at all: {len(caught)}; needing a second swing-up: {sum(1 for r in caught if r['swing_up']['attempts'] > 1)}")
    print(f"swing-up time, start to catch (s): {_percentiles([r['swing_up']['time_s'] for r in caught])}")
    at_rest = [r['swing_up']['time_s'] for r in caught if r['start_angle_rad'] == 0.0]
    print(f"  of those from rest ({len(at_rest)}): {_percentiles(at_rest)}")
    print(f"track used while swinging, max |x| (m): {_percentiles([r['swing_up']['max_abs_x_m'] for r in caught])}")
    print(f"max |x| while held (m): {_percentiles([r['max_abs_x'] for r in caught])}")
    for r in rows:
        if not _succeeded(r):
            factors = ", ".join(f"{k.split('_')[0]} x{v:.3f}" for k, v in r["factors"].items())
            print(f"  trial {r['trial']} ({factors}, start {r['start_angle_rad']:+.2f} rad): {r['outcome']} {r.get('reason')}: {r.get('message')}")
    print(f"wall time {time.perf_counter() - started:.0f} s")
    return 0


def realtime(runs: int) -> int:
    """The --realtime table (see the module docstring)."""
    import os
    import subprocess

    print("| run | load (1 min) | outcome | caught at | achieved | misses | period jitter p50/p99/max |")
    print("|---|---|---|---|---|---|---|")
    for n in range(1, runs + 1):
        sim = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--json"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
        try:
            port = json.loads(sim.stdout.readline())["port"]
            try:
                os.sched_setscheduler(sim.pid, os.SCHED_FIFO, os.sched_param(40))
            except OSError:
                pass
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory() as tmp:
                done = subprocess.run(
                    [sys.executable, "-m", "rig.cli", "balance", "--port", port, "--swing-up", "--duration", "10", "--json", "--log",
                     str(Path(tmp) / "rt.mcap")], cwd=ROOT, capture_output=True, text=True, timeout=120,
                )
        finally:
            sim.terminate()
            sim.wait(timeout=5)
        r = json.loads(done.stdout)
        j, su = r["period_jitter_us"], r["swing_up"]
        periods = max(r["ticks"] + r["deadline_misses"], 1)
        caught = f"{su['time_s']:.2f} s" if su["caught"] else "never"
        print(
            f"| {n} | {load:.1f} | {r['outcome']} ({r['reason']}) | {caught} | {r['achieved_hz']:.1f} Hz | "
            f"{r['deadline_misses']} ({100.0 * r['deadline_misses'] / periods:.2f} %) | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} us |",
            flush=True,
        )
    return 0


def _succeeded(row: dict) -> bool:
    return row.get("outcome") == "balanced" and row.get("swing_up", {}).get("attempts") == 1


if __name__ == "__main__":
    sys.exit(main())
