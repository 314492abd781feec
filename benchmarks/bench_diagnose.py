"""Benchmark: `rig diagnose` speed, and its naming against PySINDy on hidden-effect data.

1. Speed: a full diagnosis of a 10 s, 1 kHz recording (Coulomb friction and an encoder
   offset hidden from the linear model), timed in-process (after a warm-up that fills
   numba's cache) and as a whole `python -m rig.cli diagnose FILE --json` process, each
   serially (``jobs=1``, ``RIG_DIAGNOSE_JOBS=1``) and with the default threads (one per
   core), the two runs alternated. OpenBLAS runs one thread, as in the CLI (without that
   the default is serial in-process: see `rig.diagnose.pool.blas_single_threaded`).
   The target of 0.5 s is benchmarks/bench_speed.py's (``diagnose``).
2. Naming: one suite of synthetic recordings (`rig.synthetic`) with hidden
   effects (coulomb, quadratic drag, stribeck, cubic, encoder offset, torque bias at a
   large release angle, wrong length, two effects at once) and negative controls (nothing
   hidden, several noise levels), with sample rate (100 Hz to 1 kHz), release angle,
   noise, length and duration drawn per case from a seeded generator. Each case is
   diagnosed by ours and by equation-error sparse regression (PySINDy's STLSQ with the
   same candidate library: w (the start model's viscous term), sgn w, w|w|, w^3, a
   Stribeck shape exp(-(w/v)^2) sgn w with v = 0.1 of the largest speed, cos(theta) (an
   offset, to first order), a constant (torque bias), sin(theta) (stiffness), each
   scaled to unit rms so the threshold means the same for all, on Savitzky-Golay
   derivatives of the same window). PySINDy's threshold is chosen on a
   separate calibration suite (other seeds) to maximise correct minus false alarms, so
   it is not handicapped by a bad setting.

   Scoring, both methods alike: a case is *correct* when the set of effects named is the
   set hidden; a *false alarm* when anything not hidden is named. An angle offset or
   torque bias that the method reports as ambiguous between the two (ours: a step's
   ``ambiguous_with``; PySINDy: both coefficients kept) counts as the hidden one, except
   in the large-angle torque-bias cases, where they must be told apart. For PySINDy,
   "natural_frequency" is named when the sin(theta) coefficient differs from the given
   stiffness by more than 1% (only in the --length cases; elsewhere the stiffness is
   free in both methods).

3. Threads against worker processes: the candidate fits run on threads of the diagnosing
   process (`rig.diagnose.pool`); the worker processes they replaced are timed beside
   them, whole processes, by ``python benchmarks/bench_speed.py diagnose --reference
   TREE`` with TREE a checkout of a commit before the change (the diagnoses must be
   equal).

    python benchmarks/bench_diagnose.py [--seeds N] [--repeat N] [--skip-sindy] [--skip-speed]

PySINDy is needed only here (`pip install pysindy`), never by the package or its tests.
Failure modes: ImportError naming pysindy if it is missing (use --skip-sindy); a failing
`rig diagnose` run stops the benchmark with its stderr.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as rig.cli does, before NumPy is imported

import argparse
import dataclasses
import json
import math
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
from rig.diagnose import diagnose  # noqa: E402
from rig.diagnose.pool import JOBS_ENV  # noqa: E402
from rig.identify.fit import smoothed_derivatives  # noqa: E402
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects  # noqa: E402

KINDS = [
    # (kind, hidden effects, start model, release angle range (rad), length given?)
    ("coulomb", ("coulomb",), "linear", (0.4, 1.2), False),
    ("quadratic_drag", ("quadratic_drag",), "linear", (0.8, 1.4), False),
    ("stribeck", ("stribeck",), "coulomb", (0.2, 0.4), False),
    ("cubic", ("cubic",), "linear", (1.0, 1.5), False),
    ("angle_offset", ("angle_offset",), "linear", (0.05, 1.2), False),
    ("torque_bias_large", ("torque_bias",), "linear", (1.2, 1.6), False),
    ("wrong_length", ("natural_frequency",), "linear", (0.3, 1.2), True),
    ("two_effects", ("coulomb", "angle_offset"), "linear", (0.6, 1.2), False),
    ("null_linear", (), "linear", (0.3, 1.4), False),
    ("null_coulomb", ("coulomb",), "coulomb", (0.3, 1.2), False),
    ("null_cubic", ("cubic",), "cubic", (0.8, 1.4), False),
]
"""Kinds of case; for the null kinds the 'hidden' effects are in the start model too."""

EXTRA_THRESHOLDS = (0.05, 0.2)
"""PySINDy thresholds reported besides the calibrated one (rad/s^2 per unit-rms column)."""

START_TERMS = {"linear": ("viscous",), "coulomb": ("viscous", "coulomb"), "cubic": ("viscous", "cubic")}


@dataclasses.dataclass
class Case:
    kind: str
    hidden: tuple[str, ...]
    model: str
    length_given: float | None
    record: object
    rate_hz: float
    noise_rad: float


def make_case(kind_entry, rng, seed) -> Case:
    kind, effects, model, angles, length_given = kind_entry
    length = float(rng.uniform(0.3, 0.7))
    rate = float(rng.choice([100, 200, 250, 500, 1000]))
    noise = float(rng.choice([1e-4, 3e-4, 5e-4, 1e-3]))
    duration = float(rng.uniform(6, 12)) if kind != "stribeck" else 15.0
    theta0 = float(rng.uniform(*angles))
    scale = float(rng.uniform(0.5, 1.5))
    params = base_plant(length, viscous_per_s=float(rng.uniform(0.02, 0.1)))
    params = with_effects(params, *[e for e in effects if e != "natural_frequency"], scale=scale)
    given = None
    if length_given:
        given = length * float(rng.choice([0.95, 0.97, 1.03, 1.05]))
    record = hidden_effect_record(
        params, rate_hz=rate, duration_s=duration, theta0_rad=theta0, noise_rad=noise, seed=seed
    )
    hidden = tuple(e for e in effects if e not in START_TERMS[model])
    return Case(kind, hidden, model, given, record, rate, noise)


def suite(seeds: range) -> list[Case]:
    cases = []
    for seed in seeds:
        rng = np.random.default_rng(1000 + seed)
        for entry in KINDS:
            cases.append(make_case(entry, rng, seed))
    return cases


def score(case: Case, named: list[str], ambiguous: set[str]) -> tuple[bool, bool]:
    """(correct, false alarm) by the rules of the module docstring."""
    named_set = set(named)
    offset_like = {"angle_offset", "torque_bias"}
    if case.kind != "torque_bias_large" and ambiguous and set(case.hidden) & offset_like:
        hidden_one = (set(case.hidden) & offset_like).pop()
        if (named_set | ambiguous) & offset_like == offset_like or hidden_one in named_set:
            named_set = (named_set - offset_like) | {hidden_one}
    correct = named_set == set(case.hidden)
    false_alarm = bool(named_set - set(case.hidden))
    return correct, false_alarm


def ours(case: Case) -> tuple[list[str], set[str]]:
    d = diagnose(case.record, model=case.model, length_m=case.length_given)
    ambiguous = set()
    for step in d.steps:
        if step.ambiguous_with:
            ambiguous |= {step.effect, *step.ambiguous_with}
    return d.effects, ambiguous


# --- PySINDy ------------------------------------------------------------------------------

FEATURE_EFFECT = {
    "sgn": "coulomb",
    "wabsw": "quadratic_drag",
    "w3": "cubic",
    "stribeck": "stribeck",
    "cos": "angle_offset",
    "one": "torque_bias",
}


SHAPES = {
    "sin": lambda th, w, v: np.sin(th),
    "cos": lambda th, w, v: np.cos(th),
    "one": lambda th, w, v: np.ones_like(th),
    "w": lambda th, w, v: w,
    "sgn": lambda th, w, v: np.sign(w),
    "wabsw": lambda th, w, v: w * np.abs(w),
    "w3": lambda th, w, v: w**3,
    "stribeck": lambda th, w, v: np.exp(-((w / v) ** 2)) * np.sign(w),
}
"""The candidate library, as functions of (theta, omega, Stribeck velocity)."""


def sindy_library(theta: np.ndarray, omega: np.ndarray):
    """The library with every column scaled to unit rms on this record, so that STLSQ's
    threshold is in rad/s^2 of angular acceleration for every candidate alike."""
    import pysindy as ps

    v = 0.1 * float(np.max(np.abs(omega)))

    def scaled(shape):
        rms = float(np.sqrt(np.mean(shape(theta, omega, v) ** 2))) or 1.0
        return lambda th, w: shape(th, w, v) / rms

    def label(name):
        return lambda th, w: name

    functions = [scaled(shape) for shape in SHAPES.values()]
    names = [label(name) for name in SHAPES]
    return ps.CustomLibrary(library_functions=functions, function_names=names, interaction_only=True)


def sindy(case: Case, threshold: float) -> tuple[list[str], set[str]]:
    import pysindy as ps

    from rig.identify.window import find_window

    record = case.record
    window = find_window(record)
    record = record.between(window.start_s, window.end_s)
    t = record.t
    theta, omega, accel = smoothed_derivatives(t, record.theta)
    edge = max(3, t.shape[0] // 50)
    keep = slice(edge, t.shape[0] - edge)
    x = np.column_stack([theta[keep], omega[keep]])
    x_dot = np.column_stack([omega[keep], accel[keep]])
    model = ps.SINDy(
        feature_library=sindy_library(theta[keep], omega[keep]),
        optimizer=ps.STLSQ(threshold=threshold, alpha=1e-6),
    )
    model.fit(x, t=t[keep], x_dot=x_dot, feature_names=["th", "w"])
    names = model.get_feature_names()
    coefficients = dict(zip(names, model.coefficients()[1]))
    start = set(START_TERMS[case.model])
    named = []
    for feature, effect in FEATURE_EFFECT.items():
        if effect in start or abs(coefficients.get(feature, 0.0)) == 0.0:
            continue
        named.append(effect)
    if case.length_given is not None:
        k_given = plant.stiffness_from_length(case.length_given)
        sin_rms = float(np.sqrt(np.mean(np.sin(theta[keep]) ** 2)))
        if abs(-coefficients.get("sin", 0.0) / sin_rms - k_given) > 0.01 * k_given:
            named.append("natural_frequency")
    ambiguous = {"angle_offset", "torque_bias"} if {"angle_offset", "torque_bias"} <= set(named) else set()
    return named, ambiguous


# --- runs ---------------------------------------------------------------------------------


def rates(results) -> dict:
    by_kind = {}
    for case, (correct, false_alarm) in results:
        entry = by_kind.setdefault(case.kind, [0, 0, 0])
        entry[0] += correct
        entry[1] += false_alarm
        entry[2] += 1
    total = len(results)
    return {
        "by_kind": by_kind,
        "correct": sum(c for _case, (c, _f) in results) / total,
        "false_alarm": sum(f for _case, (_c, f) in results) / total,
        "false_alarm_nulls": (
            sum(f for case, (_c, f) in results if case.kind.startswith("null"))
            / max(1, sum(1 for case, _r in results if case.kind.startswith("null")))
        ),
    }


def calibrate_sindy(seeds: range) -> float:
    cases = suite(seeds)
    best, best_score = None, -math.inf
    for threshold in (0.003, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0):
        results = [(c, score(c, *sindy(c, threshold))) for c in cases]
        r = rates(results)
        value = r["correct"] - r["false_alarm"]
        print(f"  PySINDy threshold {threshold:g}: correct {r['correct']:.2f}, false alarms {r['false_alarm']:.2f}")
        if value > best_score:
            best, best_score = threshold, value
    return best


def _cpu_s() -> float:
    """CPU time of this process and of its finished children (diagnose's workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


MODES = (("serial", 1), ("default", None))
"""The speed benchmark's runs: jobs=1 (RIG_DIAGNOSE_JOBS=1), and the default (auto)."""


def speed_benchmark(repeat: int) -> None:
    params = base_plant(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273, angle_offset_rad=0.01)
    record = hidden_effect_record(params, rate_hz=1000, duration_s=10, theta0_rad=1.0, noise_rad=5e-4, seed=1)
    diagnose(record)  # warm-up: numba's cache
    print(f"load average {os.getloadavg()[0]:.2f} at the start")
    times = {name: [] for name, _jobs in MODES}
    cpu = {name: [] for name, _jobs in MODES}
    for i in range(repeat):
        for name, jobs in MODES if i % 2 == 0 else MODES[::-1]:
            started, started_cpu = time.perf_counter(), _cpu_s()
            d = diagnose(record, jobs=jobs)
            times[name].append(time.perf_counter() - started)
            cpu[name].append(_cpu_s() - started_cpu)
    for name, _jobs in MODES:
        print(
            f"in-process diagnosis, 10 s at 1 kHz, {name}: median {np.median(times[name]):.2f} s wall, "
            f"{np.median(cpu[name]):.2f} s CPU over {repeat} (named {d.effects})"
        )
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "release.csv"
        record_to_csv(record, path)
        walls = {name: [] for name, _jobs in MODES}
        cpu = {name: [] for name, _jobs in MODES}
        outputs = set()
        for i in range(repeat):
            for name, jobs in MODES if i % 2 == 0 else MODES[::-1]:
                env = {k: v for k, v in os.environ.items() if k != JOBS_ENV}
                if jobs is not None:
                    env[JOBS_ENV] = str(jobs)
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                started = time.perf_counter()
                run = subprocess.run(
                    [sys.executable, "-m", "rig.cli", "diagnose", str(path), "--json"],
                    cwd=ROOT,
                    env=env,
                    capture_output=True,
                    text=True,
                )
                walls[name].append(time.perf_counter() - started)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[name].append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
                if run.returncode != 0:
                    sys.exit(f"rig diagnose failed: {run.stderr}")
                outputs.add(run.stdout)
        named = [s["effect"] for s in json.loads(run.stdout)["steps"]]
        for name, _jobs in MODES:
            print(
                f"whole process `rig diagnose FILE --json`, {name}: median {np.median(walls[name]):.2f} s wall, "
                f"{np.median(cpu[name]):.2f} s CPU over {repeat} (named {named})"
            )
        print(f"  outputs of all {2 * repeat} runs identical: {len(outputs) == 1}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="cases per kind in the test suite (default 5; 0: speed only)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions of the speed benchmark")
    parser.add_argument("--skip-sindy", action="store_true", help="run ours only")
    parser.add_argument("--skip-speed", action="store_true", help="skip the speed benchmark")
    args = parser.parse_args()
    if not args.skip_speed:
        speed_benchmark(args.repeat)
    if args.seeds < 1:
        return
    test_seeds = range(args.seeds)
    calibration_seeds = range(100, 100 + max(2, args.seeds // 2))
    cases = suite(test_seeds)
    print(f"suite: {len(cases)} cases ({args.seeds} per kind, {len(KINDS)} kinds)")
    threshold = None
    if not args.skip_sindy:
        print("calibrating PySINDy's threshold on a separate suite:")
        threshold = calibrate_sindy(calibration_seeds)
        print(f"  chosen threshold {threshold:g}")
    ours_results = []
    others = sorted({threshold, *EXTRA_THRESHOLDS}) if threshold is not None else []
    sindy_results = {value: [] for value in others}
    elapsed = 0.0
    for case in cases:
        started = time.perf_counter()
        named, ambiguous = ours(case)
        elapsed += time.perf_counter() - started
        ours_results.append((case, score(case, named, ambiguous)))
        line = f"  {case.kind:18s} {case.rate_hz:6.0f} Hz noise {case.noise_rad:.0e}: ours {named}"
        if ambiguous:
            line += f" (ambiguous: {sorted(ambiguous)})"
        for value in others:
            s_named, s_ambiguous = sindy(case, value)
            sindy_results[value].append((case, score(case, s_named, s_ambiguous)))
            if value == threshold:
                line += f"; PySINDy {s_named}"
        print(line, flush=True)
    print(f"ours: {elapsed:.1f} s for the suite")
    rows = [("rig diagnose (output error + BIC)", rates(ours_results))]
    for value in others:
        chosen = " (calibrated)" if value == threshold else ""
        rows.append((f"PySINDy STLSQ threshold {value:g}{chosen}", rates(sindy_results[value])))
    print()
    print("| method | correct names | false alarms (all cases) | false alarms (negative controls) |")
    print("|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {100 * r['correct']:.0f}% | {100 * r['false_alarm']:.0f}% | {100 * r['false_alarm_nulls']:.0f}% |")
    print()
    shown = [name for name, _r in rows if "threshold" not in name or "calibrated" in name]
    header = "| kind | " + " | ".join(name.split(" (")[0].split(" threshold")[0] for name in shown) + " |"
    print(header)
    print("|---|" + "---|" * len(shown))
    for kind, *_rest in KINDS:
        cells = []
        for name, r in rows:
            if "threshold" in name and "calibrated" not in name:
                continue
            c, f, n = r["by_kind"][kind]
            cells.append(f"{c}/{n} correct, {f} false")
        print(f"| {kind} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
