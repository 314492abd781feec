"""The drive constant a of eq. (1), x'' = a (u - x'), from drive-step data (t, u, x).

`fit_drive` simulates the cart with the plant's own integrator (`plant.simulate_cart`,
eq. (1) unclamped, u held between samples) and adjusts a, the initial position and the
initial velocity to match the measured position in least squares. Its start is an
equation-error estimate on smoothed derivatives. The result carries a in 1/s, its
standard error, the position rms error (m) and the residuals.

Failure modes: `DataError` naming the recording when the columns u or x are missing,
when the commanded velocity never changes (nothing to identify a lag from), or when the
fitted a is not positive (is u in m/s and x in m?).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig import plant
from rig.errors import DataError
from rig.records import Record


@dataclass
class DriveFit:
    """a (1/s) with stderr, initial position (m) and velocity (m/s), rms error (m)."""

    source: str
    a: float
    a_stderr: float
    x0: float
    v0: float
    sigma_m: float
    residuals: np.ndarray
    simulated: np.ndarray
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def to_json(self) -> dict:
        return {"source": self.source, "a": self.a, "stderr": {"a": self.a_stderr}, "sigma_m": self.sigma_m}


def fit_drive(record: Record) -> DriveFit:
    """Fit the drive constant a of eq. (1) to ``record`` (needs columns t, u, x)."""
    from rig.identify.fit import levenberg_marquardt, smoothed_derivatives

    missing = [c for c in ("u", "x") if getattr(record, c) is None]
    if missing:
        raise DataError(f"{record.source}: drive data needs columns t,u,x; missing {', '.join(missing)}")
    t, u, x = record.t, record.u, record.x
    if np.ptp(u) == 0.0:
        raise DataError(f"{record.source}: the commanded velocity u never changes: no step to identify the drive from")
    substeps = max(1, int(math.ceil(float(np.max(np.diff(t))) / 1e-3 - 1e-9)))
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
        return plant.simulate_cart(t, u, z[1], z[2], p, substeps)[0]

    def residuals(z):
        r = simulate(z) - x
        return r if np.all(np.isfinite(r)) else np.full_like(r, 1e3)

    def jacobian(z):
        h = 1e-7 * np.maximum(np.abs(z), [1.0, 1e-3, 1e-3])
        r0 = simulate(z)
        return np.column_stack([(simulate(z + h[j] * np.eye(3)[j]) - r0) / h[j] for j in range(3)])

    z0 = np.array([a_guess, float(x[0]), float(v_s[0])])
    lower = np.array([1e-6, -np.inf, -np.inf])
    upper = np.full(3, np.inf)
    solution = levenberg_marquardt(residuals, jacobian, z0, lower, upper, max_nfev=200)
    z = solution.x
    simulated = simulate(z)
    r = x - simulated
    n = r.shape[0]
    J = solution.jacobian
    try:
        cov = np.linalg.inv(J.T @ J) * float(r @ r) / max(n - 3, 1)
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
        residuals=r,
        simulated=simulated,
        t=t,
        x=x,
        u=u,
    )
