"""Benchmark: `rig check` on the simulated rig: false alarms on unchanged rigs, and the
smallest change of Coulomb friction, viscous friction and length it calls drifted 95% of
the time.

Every run is a pair of recordings like the ones `rig record --sim --duration 10` makes of
configs/sim.yaml's rig (the paper's Coulomb friction, l = 0.5 m, 1 kHz, 2e-4 rad noise,
a 16384-count encoder, held at 1 rad and let go), made with `rig.synthetic` (the plant's
own integrator at a quarter of the fitter's step), each with its own noise seed: the
baseline recording goes through `rig identify FILE --model coulomb --out base.yaml` (the
command itself, in-process; the Coulomb model is the best of the three on this rig, the
one a check of a full baseline compares), the other through `rig.check.check_record` against `load_baseline`. An
unchanged run has the same plant in both; a changed run multiplies one parameter of the
second by 1 + delta (length: the bar's length, so k = 3g/2l moves). Runs are spread over
worker processes (`rig.executors`).

Prints the false-alarm rate (any verdict but ok) over ``--null`` unchanged runs with its
95% upper bound (Clopper-Pearson), the largest |z| seen, and per parameter the rate of
``drifted`` verdicts that name that parameter at each change, with the smallest change
reaching 95%.

    python benchmarks/bench_check.py [--null 500] [--runs 40] [--jobs N] [--only coulomb viscous length]

Failure modes: none beyond a failing identification (printed, counted as a failed run).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import io  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig import executors, plant  # noqa: E402
from rig.synthetic import hidden_effect_record, record_to_csv  # noqa: E402

LENGTH_M = 0.5
TRUE = plant.PlantParameters.for_uniform_bar(LENGTH_M, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)
"""configs/sim.yaml's plant."""

CHANGES = {
    "coulomb": [0.02, 0.025, 0.03, 0.035, 0.04, 0.05, 0.06],
    "viscous": [0.006, 0.007, 0.008, 0.01, 0.012, 0.015, 0.02],
    "length": [2e-6, 3e-6, 4e-6, 5e-6, 6e-6, 8e-6, 1.2e-5],
}
"""Relative changes tried per parameter (around where the standard errors put 95%)."""

NAMES = {"coulomb": "Coulomb friction", "viscous": "viscous friction", "length": "natural frequency"}


def changed(parameter: str, delta: float) -> plant.PlantParameters:
    if parameter == "coulomb":
        return dataclasses.replace(TRUE, coulomb_rad_s2=TRUE.coulomb_rad_s2 * (1 + delta))
    if parameter == "viscous":
        return dataclasses.replace(TRUE, viscous_per_s=TRUE.viscous_per_s * (1 + delta))
    return dataclasses.replace(TRUE, stiffness_per_s2=plant.stiffness_from_length(LENGTH_M * (1 + delta)))


def recording(params: plant.PlantParameters, seed: int):
    return hidden_effect_record(
        params, duration_s=10.0, rate_hz=1000, theta0_rad=1.0, noise_rad=2e-4, counts_per_turn=16384, rest_s=0.5,
        seed=seed, source=f"check-{seed}.csv",
    )


def one_run(parameter: str | None, delta: float, seed: int) -> tuple[str, str, float]:
    """(verdict, text, largest |z|) of one pair of recordings (see the module docstring)."""
    import signal

    from rig import cli
    from rig.check import check_record, load_baseline

    with tempfile.TemporaryDirectory() as folder:
        base_csv = Path(folder) / "base.csv"
        record_to_csv(recording(TRUE, 2 * seed), base_csv)
        results = Path(folder) / "base.yaml"
        with contextlib.redirect_stdout(io.StringIO()):
            code = cli.main(["identify", str(base_csv), "--model", "coulomb", "--out", str(results)])
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # cli.main's handler: the pool ends workers by SIGTERM
        if code != 0:
            return "failed", f"identify exit {code}", math.nan
        baseline = load_baseline(results)
        params = TRUE if parameter is None else changed(parameter, delta)
        check = check_record(recording(params, 2 * seed + 1), baseline)
    largest = max((abs(d.z) for d in check.differences if d.z is not None), default=math.nan)
    return check.verdict, check.text, largest


def upper_bound(failures: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a rate seen ``failures`` times in ``n``."""
    from scipy.stats import beta

    return 1.0 if failures >= n else float(beta.ppf(confidence, failures + 1, n - failures))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--null", type=int, default=500, help="unchanged runs (default 500)")
    parser.add_argument("--runs", type=int, default=40, help="runs per change (default 40)")
    parser.add_argument("--jobs", type=int, default=executors.cores(), help="worker processes")
    parser.add_argument("--only", nargs="*", choices=list(CHANGES), help="only these parameters' changes")
    args = parser.parse_args()
    started = time.perf_counter()
    print(f"load average {os.getloadavg()[0]:.2f} at the start, {args.jobs} workers")
    changes = {k: v for k, v in CHANGES.items() if not args.only or k in args.only}
    tasks = [(None, 0.0, 10_000 + i) for i in range(args.null)]
    for parameter, deltas in changes.items():
        for delta in deltas:
            tasks += [(parameter, delta, 20_000 + 1000 * list(CHANGES).index(parameter) + i) for i in range(args.runs)]
    pool = executors.local_pool(args.jobs)
    try:
        outcomes = list(executors.ordered_map(pool, one_run, tasks))
    finally:
        executors.terminate(pool)
    null = outcomes[: args.null]
    if null:
        alarms = [o for o in null if o[0] != "ok"]
        zs = np.array([o[2] for o in null if math.isfinite(o[2])])
        print(
            f"unchanged: {len(alarms)} of {args.null} runs not ok ({100 * len(alarms) / args.null:.2f}%, 95% upper "
            f"bound {100 * upper_bound(len(alarms), args.null):.2f}%); largest |z| per run: median {np.median(zs):.2f}, "
            f"99th percentile {np.percentile(zs, 99):.2f}, max {zs.max():.2f}"
        )
        for verdict, text, _z in alarms[:5]:
            print(f"  {verdict}: {text}")
    index = args.null
    for parameter, deltas in changes.items():
        smallest = None
        cells = []
        for delta in deltas:
            runs = outcomes[index : index + args.runs]
            index += args.runs
            named = sum(1 for v, text, _z in runs if v == "drifted" and text.startswith(f"drifted: {NAMES[parameter]}"))
            rate = named / len(runs)
            cells.append(f"{delta * 100:.4g}%: {100 * rate:.0f}%")
            if smallest is None and rate >= 0.95:
                smallest = delta
        found = f"{smallest * 100:.4g}%" if smallest is not None else "not reached"
        print(f"{parameter}: drifted and named, per change: {', '.join(cells)}; 95% from {found}")
    print(f"{len(tasks)} runs in {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
