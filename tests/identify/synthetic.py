"""Synthetic free-vibration recordings with known truth, made with rig.plant.

`make_record` simulates the clamped pendulum with `plant.simulate_clamped` at a high
internal rate, samples it, adds white noise and quantises to an encoder step, so the
identifier is tested against data whose true parameters are known.
"""

from __future__ import annotations

import math

import numpy as np

from rig import plant
from rig.records import Record

PAPER_COULOMB = dict(viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


def make_record(
    params: plant.PlantParameters,
    *,
    duration_s: float = 10.0,
    rate_hz: float = 1000.0,
    theta0: float = 1.0,
    omega0: float = 0.0,
    noise_rad: float = 5e-4,
    counts_per_turn: int = 16384,
    rest_s: float = 0.0,
    seed: int = 0,
) -> Record:
    """A recording: ``rest_s`` held at theta0, then released; noise and quantisation added."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    theta = plant.simulate_clamped(t, theta0, omega0, params.vector(), max(1, int(math.ceil(1000 / rate_hz))))
    theta = theta + params.angle_offset_rad
    if rest_s > 0:
        n_rest = int(round(rest_s * rate_hz))
        theta = np.concatenate([np.full(n_rest, theta[0]), theta])
        t = np.arange(theta.shape[0]) / rate_hz
    quantum = 2 * math.pi / counts_per_turn
    measured = np.round((theta + rng.normal(0.0, noise_rad, theta.shape)) / quantum) * quantum
    return Record(t=t, alpha=measured, source="<synthetic>")


def noise_floor(noise_rad: float, counts_per_turn: int = 16384) -> float:
    """The rms error of the measured angle about the truth, rad."""
    quantum = 2 * math.pi / counts_per_turn
    return math.sqrt(noise_rad**2 + quantum**2 / 12)
