"""The drive constant a of eq. (1), x'' = a (u - x'), from drive-step data (t, u, x).

`fit_drive` simulates the cart with the plant's own integrator (`plant.simulate_cart`,
eq. (1) unclamped) and adjusts a, the initial position and velocity, and when within a
sample interval new commands took effect, to match the measured position in least
squares. Its start is an equation-error estimate on smoothed derivatives. The result
carries a in 1/s, its standard error, the position rms error (m) and the residuals.

u[i] is the command in effect at t[i], as the rig's telemetry reports it (PROTOCOL.md:
"the velocity the drive follows now"). When u[i] differs from u[i-1], the drive took the
new command up at some instant in (t[i-1], t[i]]; `switch_offset` (0..1 of the interval,
fitted, one value for the record) says where. Holding u[i-1] over the whole interval
instead, as if every command arrived just before the sample that reports it, made a
1.8% too high on the simulated rig (20.36 for 20): a 50 ms time constant is only 50
samples at 1 kHz, so one sample of timing error is visible.

Failure modes: `DataError` naming the recording when the columns u or x are missing,
when samples are missing (a gap: the commands then are unknown),
when the commanded velocity never changes (nothing to identify a lag from), or when the
fitted a is not positive (is u in m/s and x in m?).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig import plant
from rig.errors import DataError
from rig.records import Record, find_gaps


@dataclass
class DriveFit:
    """a (1/s) with stderr, initial position (m) and velocity (m/s), rms error (m).

    switch_offset: where in a sample interval new commands took effect, as a fraction of
    the interval after its first sample (0 = right after the earlier sample, 1 = at the
    sample that first reports them); switch_offset_s is that in seconds at the median
    sample interval.
    """

    source: str
    a: float
    a_stderr: float
    x0: float
    v0: float
    sigma_m: float
    switch_offset: float
    switch_offset_s: float
    residuals: np.ndarray
    simulated: np.ndarray
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def to_json(self) -> dict:
        return {
            "source": self.source,
            "a": self.a,
            "stderr": {"a": self.a_stderr},
            "sigma_m": self.sigma_m,
            "switch_offset_s": self.switch_offset_s,
        }


def _with_switches(t: np.ndarray, u: np.ndarray, switch_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and held commands for `plant.simulate_cart` with every interval split where
    the next sample's command took effect: u[i] from t[i], u[i+1] from
    t[i] + switch_offset (t[i+1] - t[i]). The samples are the even entries."""
    fine_t = np.empty(2 * t.shape[0] - 1)
    fine_t[0::2] = t
    fine_t[1::2] = t[:-1] + switch_offset * np.diff(t)
    fine_u = np.empty_like(fine_t)
    fine_u[0::2] = u
    fine_u[1::2] = u[1:]
    return fine_t, fine_u


def fit_drive(record: Record) -> DriveFit:
    """Fit the drive constant a of eq. (1) to ``record`` (needs columns t, u, x)."""
    from rig.identify.fit import levenberg_marquardt, smoothed_derivatives, substeps_for

    missing = [c for c in ("u", "x") if getattr(record, c) is None]
    if missing:
        raise DataError(f"{record.source}: drive data needs columns t,u,x; missing {', '.join(missing)}")
    t, u, x = record.t, record.u, record.x
    if np.ptp(u) == 0.0:
        raise DataError(f"{record.source}: the commanded velocity u never changes: no step to identify the drive from")
    gaps = find_gaps(t)
    if gaps:
        raise DataError(
            f"{record.source}: samples are missing from the drive data ({gaps[0].text()}): the commands in effect "
            "then are unknown; record the drive steps again"
        )
    substeps = substeps_for(t)
    base = plant.PlantParameters(stiffness_per_s2=1.0).vector()
    _xs, v_s, acc_s = smoothed_derivatives(t, x, window_s=max(5 * float(np.median(np.diff(t))), 0.01))
    lag = u - v_s
    busy = np.abs(lag) > 0.05 * max(float(np.max(np.abs(lag))), 1e-12)
    a_guess = float(lag[busy] @ acc_s[busy] / (lag[busy] @ lag[busy])) if busy.any() else 10.0
    if not a_guess > 0:
        a_guess = 10.0

    def simulate(z):
        p = base.copy()
        p[plant.DRIVE] = z[0]
        fine_t, fine_u = _with_switches(t, u, z[3])
        return plant.simulate_cart(fine_t, fine_u, z[1], z[2], p, substeps)[0][0::2]

    def residuals(z):
        return simulate(z) - x

    def jacobian(z):
        h = 1e-7 * np.maximum(np.abs(z), [1.0, 1e-3, 1e-3, 10.0])
        if z[3] + h[3] > 1.0:
            h[3] = -h[3]  # stay inside the interval: a backward difference at the bound
        r0 = simulate(z)
        return np.column_stack([(simulate(z + h[j] * np.eye(4)[j]) - r0) / h[j] for j in range(4)])

    lower = np.array([1e-6, -np.inf, -np.inf, 0.0])
    upper = np.array([np.inf, np.inf, np.inf, 1.0])
    # Starts at 0.1, 0.5 and 0.9 of the interval reach the same minimum on the simulated
    # rig's steps (a to 1e-7 relative), so one start in the middle does.
    z0 = np.array([a_guess, float(x[0]), float(v_s[0]), 0.5])
    solution = levenberg_marquardt(residuals, jacobian, z0, lower, upper, max_nfev=200)
    if solution.diverged:
        raise DataError(f"{record.source}: the cart simulation diverged from the first guess: is u in m/s and x in m?")
    z = solution.x
    simulated = simulate(z)
    r = x - simulated
    n = r.shape[0]
    J = solution.jacobian
    try:
        cov = np.linalg.inv(J.T @ J) * float(r @ r) / max(n - 4, 1)
        a_err = float(math.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        a_err = math.nan
    if not z[0] > 1e-5:
        raise DataError(f"{record.source}: the fitted drive constant is not positive: is u in m/s and x in m?")
    return DriveFit(
        source=record.source,
        a=float(z[0]),
        a_stderr=a_err,
        x0=float(z[1]),
        v0=float(z[2]),
        sigma_m=float(math.sqrt(r @ r / n)),
        switch_offset=float(z[3]),
        switch_offset_s=float(z[3] * np.median(np.diff(t))),
        residuals=r,
        simulated=simulated,
        t=t,
        x=x,
        u=u,
    )
