"""Benchmark: the paper's identification procedure against rig's default, as whole processes.

Makes one synthetic free-vibration record like the paper's (Coulomb friction at the
paper's values, l = 0.5 m, 10 s at 1 kHz, white noise 5e-4 rad, 16384-count encoder,
starting from the paper's initial state 0.0044 rad, -1.2693 rad/s), writes it as CSV and
times `python -m rig.cli identify FILE --length 0.5 --json` with ``--method paper`` and
with the default method (and the default with k fitted too), each as a fresh process.
A warm-up run first builds the plant's compiled module (`rig._jit`: ahead of time, once
per version of the source) and fills numba's on-disk cache, so compilation is not counted
(it happens once per install). The default method is timed with the ahead-of-time module
and again with numba's just-in-time compiler (``RIG_NO_AOT=1``), side by side. Prints wall-clock and CPU times (CPU is steadier on a shared machine),
the ratios and each model's sigma and parameters.

    python benchmarks/bench_identify.py [--repeat N] [--skip-paper]

Failure modes: a failing `rig identify` run stops the benchmark with its stderr.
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
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig import plant  # noqa: E402

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)
NOISE_RAD = 5e-4
COUNTS = 16384


def make_csv(path: Path) -> float:
    """Write the benchmark record; return its noise floor (rms error about the truth), rad."""
    t = np.arange(10001) * 1e-3
    theta = plant.simulate_clamped(t, 0.0044, -1.2693, TRUTH.vector(), 4)
    quantum = 2 * math.pi / COUNTS
    rng = np.random.default_rng(2024)
    measured = np.round((theta + rng.normal(0.0, NOISE_RAD, t.shape)) / quantum) * quantum
    np.savetxt(path, np.column_stack([t, measured]), delimiter=",", header="t,theta", comments="", fmt="%.9g")
    return float(np.sqrt(np.mean((measured - theta) ** 2)))


def run(csv: Path, *extra: str, env: dict | None = None) -> tuple[float, dict, float]:
    """(wall-clock s, the JSON result, CPU s of the child) of one whole `rig identify`."""
    command = [sys.executable, "-m", "rig.cli", "identify", str(csv), "--json", *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return elapsed, json.loads(done.stdout), cpu


def backend() -> str:
    """Which compiled form of the plant a fresh process uses (see rig._jit)."""
    code = "import rig.plant; print(rig.plant.BACKEND)"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True).stdout.strip()


def describe(label: str, seconds: float, result: dict, cpu: float) -> None:
    print(
        f"{label}: {seconds:.2f} s wall, {cpu:.2f} s CPU  k = {result['k']:.5g}  "
        f"omega0 = {result['initial_conditions']['omega0']:.5g}"
    )
    for name, model in result["models"].items():
        params = ", ".join(f"{k} = {v:.5g}" for k, v in model["params"].items())
        print(f"    {name:8} sigma = {model['sigma']:.4g} rad   {params}   (fit {model['elapsed_s']:.3f} s)")


def fitting_time(result: dict) -> float:
    """Seconds spent in the three fits themselves, inside the process."""
    return sum(model["elapsed_s"] for model in result["models"].values())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of the default method (best is reported)")
    parser.add_argument("--skip-paper", action="store_true", help="time only rig's default method")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "bench_coulomb_10s_1khz.csv"
        floor = make_csv(csv)
        print(f"record: 10 s at 1 kHz, Coulomb c1 = 0.06151, c2 = 0.04273, noise floor {floor:.4g} rad")
        jit_env = dict(os.environ, RIG_NO_AOT="1")
        run(csv, "--length", "0.5")  # warm-up: the ahead-of-time build
        run(csv, "--length", "0.5", env=jit_env)  # warm-up: numba's cache
        print(f"plant backend: {backend()} (and numba with RIG_NO_AOT=1)")
        ours = min((run(csv, "--length", "0.5") for _ in range(args.repeat)), key=lambda r: r[0])
        jit = min((run(csv, "--length", "0.5", env=jit_env) for _ in range(args.repeat)), key=lambda r: r[0])
        fitted_k = min((run(csv) for _ in range(args.repeat)), key=lambda r: r[0])
        describe("rig default, --length 0.5", *ours)
        describe("rig default, --length 0.5, numba just in time", *jit)
        describe("rig default, k fitted", *fitted_k)
        if args.skip_paper:
            return 0
        paper = run(csv, "--length", "0.5", "--method", "paper")
        describe("paper's procedure, --length 0.5", *paper)
        print(
            f"speed-up (whole processes, three models, --length 0.5): {paper[0] / ours[0]:.1f}x wall, "
            f"{paper[2] / ours[2]:.1f}x CPU"
        )
        print(
            f"speed-up with numba just in time instead: {paper[0] / jit[0]:.1f}x wall, "
            f"{paper[2] / jit[2]:.1f}x CPU"
        )
        print(
            f"speed-up against the default with k fitted too: {paper[0] / fitted_k[0]:.1f}x wall, "
            f"{paper[2] / fitted_k[2]:.1f}x CPU"
        )
        print(
            f"speed-up of the fits alone (no process start-up): "
            f"{fitting_time(paper[1]) / fitting_time(ours[1]):.0f}x"
        )
        for name in ours[1]["models"]:
            s_ours, s_paper = ours[1]["models"][name]["sigma"], paper[1]["models"][name]["sigma"]
            print(f"sigma {name}: ours {s_ours:.4g} rad, paper {s_paper:.4g} rad ({s_ours / s_paper:.3f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
