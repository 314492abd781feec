"""Synthetic free-vibration recordings with known truth, for the identifier's and the
discrepancy workflow's tests and benchmarks.

`hidden_effect_record` simulates the clamped pendulum with the plant's own integrator
(`rig.plant.simulate_clamped`, at a finer step than the fitter uses, so the test is not
an inverse crime), adds the encoder's zero error, white noise of a given standard
deviation, and quantises to an encoder of a given resolution. `HIDDEN_EFFECTS` lists the
effects the workflow must find, each as the parameter changes that put it into a base
plant; `noise_floor` is the rms error of the measured angle about the truth.

Failure modes: `UsageError` for a non-positive duration, rate or resolution, a negative
noise level, or an unknown effect name.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from rig import plant
from rig.errors import UsageError
from rig.records import Record

SIMULATION_STEP_S = 2.5e-4
"""Integration step used to make the synthetic truth, s (a quarter of the fitter's)."""

HIDDEN_EFFECTS: dict[str, dict[str, float]] = {
    "coulomb": {"coulomb_rad_s2": 0.04},
    "quadratic_drag": {"quadratic_per_rad": 0.05},
    "cubic": {"cubic_s_rad2": 0.01},
    "stribeck": {"coulomb_rad_s2": 0.03, "stribeck_rad_s2": 0.08, "stribeck_velocity_rad_s": 0.3},
    "angle_offset": {"angle_offset_rad": 0.02},
    "torque_bias": {"torque_bias_rad_s2": 0.6},
}
"""Parameter changes (PlantParameters field -> value) that put each effect into a plant."""


def base_plant(length_m: float = 0.5, viscous_per_s: float = 0.06, **changes: float) -> plant.PlantParameters:
    """A uniform bar of ``length_m`` metres with viscous friction, plus ``changes``."""
    return plant.PlantParameters.for_uniform_bar(length_m, viscous_per_s=viscous_per_s, **changes)


def with_effects(params: plant.PlantParameters, *effects: str, scale: float = 1.0) -> plant.PlantParameters:
    """``params`` with the named `HIDDEN_EFFECTS` added (their sizes times ``scale``)."""
    changes: dict[str, float] = {}
    for name in effects:
        if name not in HIDDEN_EFFECTS:
            raise UsageError(f"unknown hidden effect {name!r} (known: {', '.join(HIDDEN_EFFECTS)})")
        for key, value in HIDDEN_EFFECTS[name].items():
            changes[key] = value if key == "stribeck_velocity_rad_s" else value * scale
    return dataclasses.replace(params, **changes)


def hidden_effect_record(
    params: plant.PlantParameters,
    *,
    duration_s: float = 10.0,
    rate_hz: float = 1000.0,
    theta0_rad: float = 1.0,
    omega0_rad_s: float = 0.0,
    noise_rad: float = 5e-4,
    counts_per_turn: int = 16384,
    rest_s: float = 0.0,
    seed: int = 0,
    source: str = "<synthetic>",
) -> Record:
    """A free vibration of ``params`` from (theta0, omega0), as the encoder would record it.

    The true angle plus the plant's angle offset, plus white noise (``noise_rad`` standard
    deviation), rounded to 2 pi / ``counts_per_turn``; t from 0 at ``rate_hz``. With
    ``rest_s`` > 0 the bar is first held still at theta0 for that long (the release is
    at t = rest_s), as a real log starts.
    """
    if not duration_s > 0 or not rate_hz > 0 or not counts_per_turn > 0:
        raise UsageError(
            f"duration_s, rate_hz and counts_per_turn must be positive, got {duration_s!r}, {rate_hz!r}, "
            f"{counts_per_turn!r}"
        )
    if not noise_rad >= 0:
        raise UsageError(f"noise_rad must not be negative, got {noise_rad!r}")
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    substeps = max(1, int(math.ceil(1.0 / (rate_hz * SIMULATION_STEP_S) - 1e-9)))
    theta = plant.simulate_clamped(t, theta0_rad, omega0_rad_s, params.vector(), substeps)
    if rest_s > 0:
        held = np.full(int(round(rest_s * rate_hz)), theta0_rad)
        theta = np.concatenate([held, theta])
        n = theta.shape[0]
        t = np.arange(n) / rate_hz
    quantum = 2.0 * math.pi / counts_per_turn
    measured = theta + params.angle_offset_rad + rng.normal(0.0, noise_rad, n)
    return Record(t=t, theta=np.round(measured / quantum) * quantum, source=source)


def noise_floor(noise_rad: float, counts_per_turn: int = 16384) -> float:
    """The rms error of the measured angle about the truth, rad (noise and quantisation)."""
    quantum = 2.0 * math.pi / counts_per_turn
    return math.sqrt(noise_rad**2 + quantum**2 / 12.0)


def record_to_csv(record: Record, path, extra: Mapping[str, np.ndarray] | None = None) -> None:
    """Write ``record`` as a CSV with columns t,theta (and ``extra`` columns)."""
    columns = {"t": record.t, "theta": record.theta, **(extra or {})}
    data = np.column_stack(list(columns.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.9g")
