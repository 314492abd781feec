"""Benchmark: `rig balance --swing-up` over randomized plants, in virtual time, as an operator runs it.

Each trial draws a simulated rig whose true a, l, c1 and Coulomb c2 are each off the
shipped configs/sim.yaml by a uniform factor in [0.8, 1.2], a noise seed, and an initial
swing (a third start hanging at rest, the rest let go from |theta0| up to 1.5 rad). Then,
through the real commands in a worker process, it records 20 s of free vibration on that
rig (`rig record --sim`) and drive steps (`rig record --sim --drive-step`), identifies it
as an operator would (`rig identify --model coulomb,cubic`: the cubic model for the LQR,
the Coulomb fit the swing-up uses), once with the drive steps (``--drive``: mode
``steps``) and once without them (the drive constant left at its default, 20 1/s:
mode ``nosteps``), and runs
`rig balance --sim --swing-up --params results.yaml --duration 10 --fault push@5` from
the initial swing in each mode. A third run per trial, mode ``true``, is the reference:
the design on the true plant (a results file written from the simulator's own numbers,
the online re-design off), whose angle RMS while balancing the others are held to.

A trial is held when the run ends ``balanced``: swung up, caught, held 10 s through the
push and let down (a refused design counts as not held). Printed per mode: held (and in
one attempt), travel-limit aborts, caught within 4 s of the start, the distributions of
the swing-up time, the track used while swinging and while held, the angle RMS while
balancing against the reference's (the ratio), and the online drive estimate's error
after 1 s of cart motion and at the end (from the run's tick log), and every trial that
was not held with its reason. ``--json-out`` writes every run as one JSON line.

    python benchmarks/bench_swingup.py [--trials 100] [--seed 0] [--jobs 2] [--modes nosteps,steps,true]
                                       [--cache DIR] [--json-out FILE]

``--cache DIR`` keeps each trial's recordings and results files in DIR/trial-N (and the
balance logs), and reuses them when the trial is drawn the same (the record and identify
steps take most of a trial's time; the balance runs are always made again).

Also ``--default``: the default simulated rig from hanging at rest, once, with its JSON.
``--realtime N``: N runs of `rig balance --port P --swing-up --duration 10` at 1 kHz over
`rig sim --pty` (the simulator on SCHED_FIFO 40 when permitted, as
benchmarks/bench_loop.py does), each a table row with the loop statistics balance
reports (achieved rate, deadline misses, period jitter), the catch time, the online drive
estimate and the load average; ``--realtime-rig`` runs them on a rig off the default
(drive x0.8, length x1.2) designed without drive steps. These depend on the machine's
load, so say it with every figure.

Failure modes: a trial whose record or identify step fails is counted and listed as
such (its exit code and last error line), never silently dropped.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import os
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

MODES = ("nosteps", "steps", "true")
CATCH_WITHIN_S = 4.0
MOTION_S = 1.0
"""The drive estimate is judged after this much cart motion (the issue's target: within 3%)."""
MOVING_M_S = 0.005
"""The cart counts as moving (for MOTION_S) while |commanded - measured velocity| or |x'| is above this."""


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


def _true_plant(trial: dict):
    base = SimConfig()
    return dataclasses.replace(base.plant, **{k: getattr(base.plant, k) * f for k, f in trial["factors"].items()})


def prepare(trial: dict, work: Path) -> dict:
    """Record and identify the trial's rig into ``work`` (reused when ``work`` holds this trial)."""
    stamp = work / "trial.json"
    if stamp.exists() and json.loads(stamp.read_text()) == trial and all(
        (work / name).exists() for name in ("results-steps.yaml", "results-nosteps.yaml", "results-true.yaml")
    ):
        return {}
    plant = _true_plant(trial)
    sim = dataclasses.replace(SimConfig(), plant=plant, seed=trial["noise_seed"])
    sim_file = work / "sim.yaml"
    sim_file.write_text(yaml.safe_dump(json.loads(json.dumps(to_mapping(sim)))))
    free, drive = work / "free.mcap", work / "drive.mcap"
    steps = [
        ("record", ["record", "--sim", "--sim-config", str(sim_file), "--out", str(free), "--force", "--json", "--duration", "20"]),
        ("record drive steps", ["record", "--sim", "--sim-config", str(sim_file), "--drive-step", "--out", str(drive), "--force", "--json"]),
        ("identify", ["identify", str(free), "--drive", str(drive), "--model", "coulomb,cubic", "--out",
                      str(work / "results-steps.yaml"), "--force", "--json"]),
        ("identify without drive steps", ["identify", str(free), "--model", "coulomb,cubic", "--out",
                                          str(work / "results-nosteps.yaml"), "--force", "--json"]),
    ]
    for name, argv in steps:
        code, _out, err = _run(argv)
        if code != 0:
            return {"outcome": "step_failed", "reason": name, "message": _last_line(err)}
    k = 3.0 * 9.81 / (2.0 * plant.length_m)
    truth = {
        "plant": {"length_m": None, "stiffness_per_s2": k, "drive_per_s": plant.drive_per_s, "viscous_per_s": plant.viscous_per_s},
        "model": "cubic",
        "drive_identified": True,
        "sources": ["the simulator's own numbers"],
        "fits": {"coulomb": {"params": {"c1": plant.viscous_per_s, "c2": plant.coulomb_rad_s2}}},
    }
    (work / "results-true.yaml").write_text(yaml.safe_dump(truth, sort_keys=False))
    stamp.write_text(json.dumps(trial))
    return {}


def _reference_config(work: Path, balance_config: str | None) -> Path:
    """The balance config of the reference runs: the one the others use (``--balance-config``,
    else the shipped one) with the online re-design off."""
    from rig import configuration

    data = yaml.safe_load(Path(balance_config or configuration.find_config("balance")).read_text())
    if "online" in data:
        data["online"]["redesign"] = False
    path = work / "balance-reference.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_mode(trial: dict, work: Path, mode: str, balance_config: str | None) -> dict:
    log = work / f"balance-{mode}.mcap"
    argv = [
        "balance", "--sim", "--sim-config", str(work / "sim.yaml"), "--swing-up", "--params", str(work / f"results-{mode}.yaml"),
        "--start-angle", f"{trial['start_angle_rad']!r}", "--duration", "10", "--fault", "push@5", "--json", "--out", str(log),
        "--force",
    ]
    if mode == "true":
        argv += ["--balance-config", str(_reference_config(work, balance_config))]
    elif balance_config:
        argv += ["--balance-config", balance_config]
    started = time.process_time()
    code, out, err = _run(argv)
    row = {"trial": trial["trial"], "mode": mode, "factors": trial["factors"], "start_angle_rad": trial["start_angle_rad"],
           "cpu_s": time.process_time() - started}
    if not out.strip():
        row.update(outcome="refused" if code == 2 else "error", reason=f"exit {code}", message=_last_line(err))
        return row
    result = json.loads(out)
    row.update(
        outcome=result["outcome"], reason=result["reason"], message=_last_line(err), swing_up=result["swing_up"],
        max_abs_alpha=result["max_abs_alpha"], max_abs_x=result["max_abs_x"], estimates=result.get("estimates"),
    )
    row.update(_from_log(log, trial))
    return row


def _from_log(path: Path, trial: dict) -> dict:
    """Figures from the tick log: the angle RMS while balancing, the drive estimate after
    MOTION_S of motion and at the end, the largest |x| in the first second after the catch."""
    from rig.control.swingup import PHASE_CODE
    from rig.control.ticklog import TICK_TOPIC
    from rig.logio import read_channel

    try:
        ticks = read_channel(path, TICK_TOPIC).values
    except Exception as exc:  # a log that could not be read: say so in the row
        return {"log_error": str(exc)}
    out = {}
    balancing = ticks["phase"] == PHASE_CODE["balancing"]
    out["rms_alpha_balancing"] = float(np.sqrt(np.mean(ticks["alpha_rad"][balancing] ** 2))) if balancing.any() else None
    engaged = np.nonzero(ticks["engaged"] > 0.5)[0]
    if engaged.size:
        first = engaged[0]
        window = slice(first, first + 1000)
        out["catch_max_abs_x_m"] = float(np.abs(ticks["x_m"][window]).max())
    if "drive_est_per_s" in ticks.dtype.names:
        truth = SimConfig().plant.drive_per_s * trial["factors"]["drive_per_s"]
        dt = np.diff(ticks["device_time_s"], prepend=ticks["device_time_s"][0])
        moving = (np.abs(ticks["x_dot_m_s"]) > MOVING_M_S) | (np.abs(ticks["u_sent_m_s"] - ticks["x_dot_m_s"]) > MOVING_M_S)
        motion = np.cumsum(np.where(moving, dt, 0.0))
        after = np.nonzero(motion >= MOTION_S)[0]
        if after.size:
            value = ticks["drive_est_per_s"][after[0]]
            out["drive_error_after_motion"] = float(value / truth - 1.0) if math.isfinite(value) else None
        last = ticks["drive_est_per_s"][-1]
        out["drive_error_end"] = float(last / truth - 1.0) if math.isfinite(last) else None
    return out


def run_trial(task) -> list[dict]:
    trial, work, modes, balance_config = task
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    failed = prepare(trial, work)
    if failed:
        return [dict(trial=trial["trial"], mode=mode, factors=trial["factors"], start_angle_rad=trial["start_angle_rad"], **failed)
                for mode in modes]
    return [run_mode(trial, work, mode, balance_config) for mode in modes]


def _percentiles(values) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "none"
    v = np.asarray(values, dtype=float)
    return f"p50 {np.percentile(v, 50):.3g}, p90 {np.percentile(v, 90):.3g}, max {v.max():.3g} (min {v.min():.3g}; n {v.size})"


def held(row: dict) -> bool:
    return row.get("outcome") == "balanced"


def report(rows: list[dict], modes) -> None:
    reference = {r["trial"]: r for r in rows if r["mode"] == "true"}
    for mode in modes:
        mine = sorted((r for r in rows if r["mode"] == mode), key=lambda r: r["trial"])
        if not mine:
            continue
        n = len(mine)
        caught = [r for r in mine if (r.get("swing_up") or {}).get("caught")]
        within = [r for r in caught if r["swing_up"]["time_s"] <= CATCH_WITHIN_S]
        print(f"\nmode {mode}: {n} trials")
        print(f"  held through the push and let down: {sum(map(held, mine))} (in one attempt: "
              f"{sum(1 for r in mine if held(r) and r['swing_up']['attempts'] == 1)})")
        print(f"  travel-limit aborts: {sum(1 for r in mine if r.get('reason') == 'travel_limit')}; refused: "
              f"{sum(1 for r in mine if r.get('outcome') == 'refused')}")
        print(f"  caught within {CATCH_WITHIN_S:g} s of the start: {len(within)} of {n} (caught at all: {len(caught)})")
        print(f"  swing-up time, start to catch (s): {_percentiles([r['swing_up']['time_s'] for r in caught])}")
        rest = [r["swing_up"]["time_s"] for r in caught if r["start_angle_rad"] == 0.0]
        print(f"    of those from rest ({len(rest)}): {_percentiles(rest)}")
        print(f"  track while swinging, max |x| (m): {_percentiles([r['swing_up']['max_abs_x_m'] for r in caught])}")
        print(f"  track in the first second after the catch (m): {_percentiles([r.get('catch_max_abs_x_m') for r in caught])}")
        print(f"  track while held (m): {_percentiles([r.get('max_abs_x') for r in caught])}")
        print(f"  angle RMS while balancing (rad): {_percentiles([r.get('rms_alpha_balancing') for r in mine])}")
        if mode != "true":
            ratios = []
            for r in mine:
                ref = reference.get(r["trial"])
                if ref and r.get("rms_alpha_balancing") and ref.get("rms_alpha_balancing"):
                    ratios.append(r["rms_alpha_balancing"] / ref["rms_alpha_balancing"])
            over = sum(1 for q in ratios if q > 1.5)
            print(f"  angle RMS / the design on the true plant: {_percentiles(ratios)}; above 1.5: {over}")
        errors = [r.get("drive_error_after_motion") for r in mine]
        if any(e is not None for e in errors):
            abs_errors = [abs(e) for e in errors if e is not None]
            print(f"  online drive estimate, |error| after {MOTION_S:g} s of motion: {_percentiles(abs_errors)}; "
                  f"above 3%: {sum(1 for e in abs_errors if e > 0.03)}; none: {sum(1 for e in errors if e is None)}")
            print(f"    at the end: {_percentiles([abs(r['drive_error_end']) for r in mine if r.get('drive_error_end') is not None])}")
        viscous, coulomb, viscous_z, coulomb_z = [], [], [], []
        plant = SimConfig().plant
        for r in mine:
            friction = (r.get("estimates") or {}).get("friction") or {}
            for term, base, errors, zs in (("viscous_per_s", plant.viscous_per_s, viscous, viscous_z),
                                           ("coulomb_rad_s2", plant.coulomb_rad_s2, coulomb, coulomb_z)):
                estimate = friction.get(term) or {}
                if estimate.get("value") is not None:
                    truth = base * r["factors"][term]
                    errors.append(abs(estimate["value"] - truth))
                    if estimate.get("stderr"):
                        zs.append(abs(estimate["value"] - truth) / estimate["stderr"])
        if viscous:
            print(f"  online friction, |error| against the truth: viscous (1/s) {_percentiles(viscous)}; Coulomb (rad/s^2) {_percentiles(coulomb)}")
            print(f"    in its own standard errors: viscous {_percentiles(viscous_z)}; Coulomb {_percentiles(coulomb_z)}")
        print(f"  CPU per run (s): {_percentiles([r.get('cpu_s') for r in mine])}")
        for r in mine:
            if not held(r):
                factors = ", ".join(f"{k.split('_')[0]} x{v:.3f}" for k, v in r["factors"].items())
                print(f"    trial {r['trial']} ({factors}, start {r['start_angle_rad']:+.2f} rad): {r.get('outcome')} "
                      f"{r.get('reason')}: {r.get('message')}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--first", type=int, default=0, help="the first trial's index")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (the machine's cores are shared: say how many)")
    parser.add_argument("--modes", default=",".join(MODES), help=f"comma-separated, of {', '.join(MODES)}")
    parser.add_argument("--balance-config", metavar="FILE", help="balance config for the nosteps and steps runs")
    parser.add_argument("--json-out", metavar="FILE", help="write every run as one JSON line")
    parser.add_argument("--cache", metavar="DIR", help="keep and reuse each trial's recordings and results in DIR/trial-N")
    parser.add_argument("--default", action="store_true", help="only the default simulated rig from hanging at rest")
    parser.add_argument("--realtime", type=int, metavar="N", help="N real-time runs at 1 kHz over `rig sim --pty`")
    parser.add_argument("--realtime-rig", action="store_true", help="--realtime on a rig off the default, designed without drive steps")
    args = parser.parse_args()

    if args.realtime:
        return realtime(args.realtime, args.realtime_rig)

    if args.default:
        with tempfile.TemporaryDirectory() as tmp:
            code, out, err = _run(["balance", "--sim", "--swing-up", "--duration", "10", "--json", "--out", str(Path(tmp) / "d.mcap")])
        print(out.strip() or err.strip())
        return code

    modes = [m for m in args.modes.split(",") if m]
    unknown = set(modes) - set(MODES)
    if unknown:
        parser.error(f"unknown modes {sorted(unknown)}")
    rows = []
    sink = open(args.json_out, "w") if args.json_out else None
    started = time.perf_counter()
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.cache) if args.cache else Path(tmp)
        tasks = [(draw_trial(i, args.seed), str(base / f"trial-{i}"), modes, args.balance_config)
                 for i in range(args.first, args.first + args.trials)]
        for done, trial_rows in enumerate(_map(run_trial, tasks, args.jobs), 1):
            rows.extend(trial_rows)
            if sink:
                for row in trial_rows:
                    sink.write(json.dumps(row) + "\n")
                sink.flush()
            load.append(os.getloadavg()[0])
            summary = "  ".join(f"{m} {sum(1 for r in rows if r['mode'] == m and held(r))}" for m in modes)
            print(f"\rtrial {done}/{len(tasks)}: held {summary}  {time.perf_counter() - started:.0f} s   ", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    if sink:
        sink.close()
    print(f"trials: {args.trials} from {args.first} (a, l, c1, Coulomb c2 each x U[0.8, 1.2]; seed {args.seed}); modes {', '.join(modes)}")
    report(rows, modes)
    print(f"\nwall time {time.perf_counter() - started:.0f} s with {args.jobs} worker(s); load (1 min) {min(load):.1f}-{max(load):.1f}")
    return 0


def _map(function, tasks, jobs: int):
    if jobs <= 1:
        for task in tasks:
            yield function(task)
        return
    from concurrent.futures import as_completed

    from rig.executors import local_pool, result, submit

    with local_pool(jobs) as pool:
        futures = [submit(pool, function, task) for task in tasks]
        for future in as_completed(futures):
            yield result(future)


def realtime(runs: int, off_default: bool) -> int:
    """The --realtime table (see the module docstring)."""
    import subprocess

    print("| run | load (1 min) | outcome | caught at | achieved | misses | period jitter p50/p99/max | drive estimate |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        extra_sim, extra_balance = [], []
        truth = SimConfig().plant.drive_per_s
        if off_default:
            trial = {"trial": 0, "factors": {"drive_per_s": 0.8, "length_m": 1.2, "viscous_per_s": 1.0, "coulomb_rad_s2": 1.0},
                     "noise_seed": 7, "start_angle_rad": 0.0}
            failed = prepare(trial, work)
            if failed:
                print(failed)
                return 1
            extra_sim = ["--sim-config", str(work / "sim.yaml")]
            extra_balance = ["--params", str(work / "results-nosteps.yaml")]
            truth *= 0.8
        for n in range(1, runs + 1):
            sim = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--json", *extra_sim], cwd=ROOT,
                                   stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            try:
                port = json.loads(sim.stdout.readline())["port"]
                try:
                    os.sched_setscheduler(sim.pid, os.SCHED_FIFO, os.sched_param(40))
                except OSError:
                    pass
                load = os.getloadavg()[0]
                done = subprocess.run(
                    [sys.executable, "-m", "rig.cli", "balance", "--port", port, "--swing-up", "--duration", "10", "--json", "--out",
                     str(work / f"rt-{n}.mcap"), *extra_balance], cwd=ROOT, capture_output=True, text=True, timeout=120,
                )
            finally:
                sim.terminate()
                sim.wait(timeout=5)
            if not done.stdout.strip():
                print(f"| {n} | {load:.1f} | refused or failed: {_last_line(done.stderr)} |")
                continue
            r = json.loads(done.stdout)
            j, su = r["period_jitter_us"], r["swing_up"]
            periods = max(r["ticks"] + r["deadline_misses"], 1)
            caught = f"{su['time_s']:.2f} s" if su["caught"] else "never"
            drive = (r.get("estimates") or {}).get("drive_per_s") or {}
            estimate = (f"{drive['value']:.2f} +- {drive['stderr']:.2f} 1/s ({100 * (drive['value'] / truth - 1):+.1f}%)"
                        if drive.get("value") is not None else "none")
            print(
                f"| {n} | {load:.1f} | {r['outcome']} ({r['reason']}) | {caught} | {r['achieved_hz']:.1f} Hz | "
                f"{r['deadline_misses']} ({100.0 * r['deadline_misses'] / periods:.2f} %) | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} us "
                f"| {estimate} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
