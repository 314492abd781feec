"""The paper's identification procedure, done exactly as it describes (``--method paper``).

Per model: the initial angle and velocity from a straight-line fit over the first 0.1 s
of the window (kept fixed afterwards); eq. (3) solved with SciPy's ``solve_ivp`` (RK45,
max_step 1e-3 s) with a bare sgn() inside the right-hand side (`rig.plant.friction`, whose
sgn(0) = 0); ``curve_fit`` adjusting the friction coefficients to minimise sigma, eq. (4).
The right-hand side is the plant's own functions (`driving_acceleration`, `friction`),
not a copy of the equation.

Three things the paper does not say, filled in here and nowhere else: curve_fit starts
every friction coefficient at `START_COEFFICIENT` = 0.1 (an order-of-magnitude guess;
curve_fit's own default of 1 is a heavily damped pendulum, from which it wanders for
hundreds of simulations); without a given length the stiffness k is fitted too, starting
from (2 pi / period)^2 of the window; the standard errors are curve_fit's.

Known weaknesses (kept on purpose, this is the reference to beat): the 0.1 s linear fit
biases the initial velocity low; sgn() inside adaptive RK45 makes the cost rough, so on
Coulomb data the fit can stop far from the truth; it is slow (seconds per model).

Work is bounded: windows over `MAX_WINDOW_S` are refused (`UsageError`), curve_fit gets
`MAX_SIMULATIONS_PER_TERM` evaluations per coefficient.

Failure modes: `ModelError` when curve_fit does not converge within its budget or the
simulation diverges (said in our words); the caller's window checks catch short records.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from rig import plant
from rig.errors import ModelError, UsageError

INITIAL_FIT_S = 0.1
"""Length of the paper's straight-line fit for the initial state, s."""

START_COEFFICIENT = 0.1
"""curve_fit's starting value for every friction coefficient."""

MAX_WINDOW_S = 60.0
"""The longest window the paper's procedure is run on: its RK45 takes about 10 s of CPU
per model for a 10 s window here (README), so this bounds a call at minutes."""

MAX_SIMULATIONS_PER_TERM = 200
"""curve_fit's evaluation budget per fitted coefficient and one (its default for 'lm',
stated here so the bound is ours)."""


@dataclass
class PaperFit:
    """One model fitted by the paper's procedure: values (term -> value), stderr, sigma
    (eq. 4, rad), the fixed initial state, simulated angles, residuals, time taken."""

    terms: tuple[str, ...]
    values: dict[str, float]
    stderr: dict[str, float]
    sigma: float
    initial_state: tuple[float, float]
    simulated: np.ndarray
    residuals: np.ndarray
    elapsed_s: float
    message: str


def initial_state_linear_fit(t: np.ndarray, theta: np.ndarray) -> tuple[float, float]:
    """(theta0 rad, omega0 rad/s) from a straight line through the first 0.1 s."""
    first = t - t[0] <= INITIAL_FIT_S
    if first.sum() < 2:
        first[:2] = True
    slope, intercept = np.polyfit(t[first] - t[0], theta[first], 1)
    return float(intercept), float(slope)


def simulate_rk45(t: np.ndarray, state: tuple[float, float], p: np.ndarray) -> np.ndarray:
    """Eq. (3) by solve_ivp RK45, max_step 1e-3 s, sgn() inside: theta at ``t``, rad."""
    from scipy.integrate import solve_ivp

    def rhs(_time, y):
        return (y[1], plant.driving_acceleration(y[0], 0.0, p) - plant.friction(y[1], p))

    solution = solve_ivp(rhs, (t[0], t[-1]), state, method="RK45", t_eval=t, max_step=1e-3)
    if not solution.success or solution.y.shape[1] != t.shape[0]:
        return np.full(t.shape[0], np.nan)
    return solution.y[0]


def fit_paper(
    t: np.ndarray,
    theta: np.ndarray,
    terms: tuple[str, ...],
    stiffness: float | None,
    on_simulation=None,
) -> PaperFit:
    """Fit friction ``terms`` (fit-term names) by the paper's procedure.

    ``stiffness`` fixes k (1/s^2); None fits it as well (see the module docstring).
    ``on_simulation(count, elapsed_s, budget)``, if given, is called after every
    simulation (for progress: each takes about a second on a 10 s record).
    """
    from scipy.optimize import curve_fit

    from rig.identify.fit import TERMS
    from rig.identify.window import dominant_period

    started = time.perf_counter()
    if t[-1] - t[0] > MAX_WINDOW_S:
        raise UsageError(
            f"--method paper: the window is {t[-1] - t[0]:.4g} s long; the paper's procedure is run on at "
            f"most {MAX_WINDOW_S:g} s (it takes about 10 s per model for 10 s): cut it with --start/--end, "
            "or use the default method"
        )
    state = initial_state_linear_fit(t, theta)
    names = tuple(terms) if stiffness is not None else ("stiffness", *terms)
    base = plant.PlantParameters(stiffness_per_s2=stiffness or 1.0).vector()
    p0 = np.full(len(names), START_COEFFICIENT)
    if stiffness is None:
        p0[0] = (2 * math.pi / dominant_period(t, theta)) ** 2
    index = [TERMS[n] for n in names]

    budget = MAX_SIMULATIONS_PER_TERM * (len(names) + 1)
    count = 0

    def model(times, *values):
        nonlocal count
        p = base.copy()
        p[index] = values
        simulated = simulate_rk45(times, state, p)
        count += 1
        if on_simulation is not None:
            on_simulation(count, time.perf_counter() - started, budget)
        return simulated

    try:
        values, covariance = curve_fit(model, t, theta, p0=p0, nan_policy="raise", maxfev=budget)
        message = "curve_fit converged"
    except RuntimeError:
        raise ModelError(
            f"the paper's procedure did not converge within {budget} simulations (its weakness on Coulomb "
            "friction: the default method fits this record)"
        ) from None
    except ValueError:
        raise ModelError("the paper's procedure failed: its simulation left the finite numbers (a diverging fit)") from None
    simulated = model(t, *values)
    residuals = theta - simulated
    sigma = float(math.sqrt(np.sum(residuals**2) / residuals.shape[0]))
    errors = np.sqrt(np.clip(np.diag(covariance), 0.0, None)) if np.all(np.isfinite(covariance)) else np.full(len(names), np.nan)
    return PaperFit(
        terms=names,
        values={n: float(v) for n, v in zip(names, values)},
        stderr={n: float(e) for n, e in zip(names, errors)},
        sigma=sigma,
        initial_state=state,
        simulated=simulated,
        residuals=residuals,
        elapsed_s=time.perf_counter() - started,
        message=message,
    )
