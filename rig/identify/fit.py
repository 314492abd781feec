"""The general output-error fitting core: any subset of the plant's terms, free vibration.

`fit_output_error` adjusts named terms of the plant (`TERMS`) and the initial state
(theta0, omega0) of every segment so that `rig.plant.simulate_clamped` (plus the encoder
offset) matches the measured angle in least squares, i.e. it minimises the paper's
sigma, eq. (4). It is shared by the identifier (`rig.identify.models`) and the
discrepancy workflow (`rig.diagnose`), which fits augmented models with the same function.

Numerics (chosen by measurement on 10 s, 1 kHz records, see benchmarks/bench_identify.py):

- The model is the plant's own integrator (RK4, event-located Coulomb switching), compiled
  by numba; one 10 s, 1 kHz simulation costs about 1 ms, so the Jacobian is taken by
  forward differences from one batched call (`plant.simulate_clamped_batch`), which is
  exact to about 1e-7 relative because the integrator is smooth in its parameters
  between stick events. Analytic sensitivities would save under a millisecond per
  iteration; process start-up dominates.
- Starting values come from equation-error least squares on Savitzky-Golay derivatives
  (`equation_error_guess`), plus any starts the caller gives; the fit with the lowest
  cost wins. The initial state is always fitted (the paper's 0.1 s linear fit biases it).
- A bounded Levenberg-Marquardt on the normal equations (`levenberg_marquardt`): the
  unknowns are few, so this beats a general trust-region solver's SVD of the full
  Jacobian by seconds on long records, and SciPy's optimiser is not even imported.
- Multiple shooting: the data may be several pieces (recordings) and each piece may be
  cut into segments of ``segment_s`` seconds; every segment has its own initial state,
  the plant terms are shared. This keeps long records (hundreds of cycles) free of
  accumulated phase error. Segments are independent (no continuity constraints).
- Memory grows with the record as a few arrays of its length: one Jacobian at a time,
  not kept after the fit (the standard errors keep its scaled Gram matrix); over
  `DENSE_JACOBIAN_BYTES` it is kept per segment (`_SegmentJacobian`: 10 minutes at 1 kHz
  in 20 s segments, 24 MB instead of 300); a recording fitted whole is shared by the
  fits, not copied (benchmarks/bench_long_recording.py). (An in-place product in the
  effective sample size's FFT would save 17 MB there, but numpy's loop for an operand
  that is also the output rounds differently: the last bits of every result moved.)

Bounds (`BOUNDS`, from `rig.parameters`), where physics demands them: stiffness > 0 (a hanging pendulum is
stable); viscous, coulomb, quadratic_drag and stribeck >= 0 (a passive bearing dissipates:
negative values would feed energy in at low speed, where these terms dominate, and make
the bar self-excite from rest); stribeck_velocity > 0 (a scale). The cubic coefficient,
torque bias and angle offset are unbounded: the paper's cubic model needs c2 < 0.
A parameter that ends on a bound (or within one standard error of it) has its standard
error flagged unreliable.

Standard errors come from the Jacobian at the solution, cov = s^2 (J^T J)^-1, inflated by
sqrt(n / n_effective) for correlated residuals (`effective_sample_size`). They are flagged
unreliable at a bound, when J^T J is near singular, or when larger than the value itself.

Work is bounded: the integrator's typical step is `MAX_STEP_S` whatever the
sample intervals, gaps cut the record into segments (`split_segments`), no segment's
simulation exceeds `MAX_SEGMENT_STEPS`, a simulation over `MAX_SIMULATION_STEPS` is
refused up front, and a fit stops after `MAX_FIT_STEPS` integration steps with a note.

Failure modes: `UsageError` for unknown term names, mismatched arrays, too few samples per
segment, or a start outside the bounds that cannot be clipped; `DataError` when gaps leave
nothing continuous or a simulation would be too long; `ModelError` when the simulation
diverges (non-finite residuals from every start).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Mapping, Sequence

import numpy as np

from rig import plant, threads
from rig.errors import DataError, ModelError, UsageError
from rig.identify.stats import chi2_survival, crossing_period, savgol
from rig.parameters import BY_NAME, FIT_TERMS

TERMS: dict[str, int] = {name: BY_NAME[name].index for name in FIT_TERMS}
"""Fit-term names (`rig.parameters` short names) and their index in the parameter vector."""

UNITS: dict[str, str] = {name: BY_NAME[name].unit for name in FIT_TERMS}

BOUNDS: dict[str, tuple[float, float]] = {name: BY_NAME[name].bounds for name in FIT_TERMS}
"""Lower and upper bound of each term: its physical range (see the module docstring for why)."""

_TYPICAL = {name: BY_NAME[name].typical for name in FIT_TERMS}
"""Typical magnitudes, for finite-difference steps on values near zero."""
_FD_RELATIVE_STEP = 1e-7
MAX_STEP_S = 1e-3
"""The longest typical integration step, s (sample intervals are split into substeps)."""

MAX_SEGMENT_STEPS = 200_000
"""The most integration steps in one segment's simulation (200 s at 1 kHz): a longer
stretch is cut into more segments, so that no single compiled call runs long enough to
delay Ctrl-C (0.11 us a step, 22 ms a call; a Jacobian's batch is 3 + terms calls)."""

MAX_SIMULATION_STEPS = 20_000_000
"""The most integration steps one simulation of a whole fit may take (over 5 h at 1 kHz);
more is refused before fitting (`DataError`): cut the window with --start/--end."""

MAX_FIT_STEPS = 1_000_000_000
"""The integration steps one fit may spend, all starts together (about 2 minutes of one
core at 0.11 us a step, README "The plant model"; the real recordings' fits take 1-15
million). When they are spent the fit stops where it is
and says so in its notes (`FitResult.success` False)."""


@dataclass(repr=False)
class FitResult:
    """The outcome of `fit_output_error`.

    terms: the free terms, in order. params: the full fitted `PlantParameters`.
    values / stderr / reliable: per free term, value (SI units of `UNITS`), standard
    error and whether that error can be trusted. initial_states: (theta0 rad, omega0 rad/s)
    per segment, with initial_stderr. sigma: eq. (4), sqrt(sum r^2 / n) in rad.
    t, measured, simulated, residuals (measured - simulated): concatenated over segments,
    with segment_slices locating each (t and measured are the caller's own arrays, read
    only, when one recording is fitted whole: fits of one record share them). columns:
    the unknowns, in the order of ``covariance`` (free terms, then theta0_i, omega0_i). n: samples;
    n_effective: samples after discounting residual correlation; n_fitted: number of
    fitted values. ljung_box / ljung_box_lags / ljung_box_p: whiteness of the residuals
    (Q statistic, lags used, p-value; small p = correlated residuals = model misses
    something). bic: n_eff ln(sigma^2) + n_fitted ln(n_eff), for model comparison.
    covariance: of ``columns``. cost, nfev, success, message: optimiser report;
    starts: how many starting points were tried.
    """

    terms: tuple[str, ...]
    params: plant.PlantParameters
    values: dict[str, float]
    stderr: dict[str, float]
    reliable: dict[str, bool]
    initial_states: list[tuple[float, float]]
    initial_stderr: list[tuple[float, float]]
    sigma: float
    t: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    residuals: np.ndarray
    segment_slices: list[slice]
    columns: tuple[str, ...]
    covariance: np.ndarray
    n: int
    n_effective: float
    n_fitted: int
    ljung_box: float
    ljung_box_lags: int
    ljung_box_p: float
    bic: float
    cost: float
    nfev: int
    success: bool
    message: str
    starts: int = 1
    notes: list[str] = field(default_factory=list)
    integration_steps: int = 0
    """Integration steps the fit spent, all starts together (bounded by its ``max_steps``)."""

    def summary(self, title: str = "fit") -> str:
        """The fit report (`rig.identify.summary.fit_report`)."""
        from rig.identify.summary import fit_report

        return fit_report(self, title)

    def __repr__(self) -> str:
        values = ", ".join(f"{n}={v:.4g}" for n, v in self.values.items())
        return f"<FitResult {values}; sigma={self.sigma:.3g} rad, {self.n} samples, {len(self.segment_slices)} segments>"


def _check_terms(free_terms: Sequence[str]) -> tuple[str, ...]:
    terms = tuple(free_terms)
    for name in terms:
        if name not in TERMS:
            raise UsageError(f"unknown fit term {name!r} (known: {', '.join(TERMS)})")
    if len(set(terms)) != len(terms):
        raise UsageError(f"fit terms repeated: {', '.join(terms)}")
    return terms


def _base_vector(fixed: Mapping[str, float] | plant.PlantParameters, terms: tuple[str, ...]) -> np.ndarray:
    if isinstance(fixed, plant.PlantParameters):
        return fixed.vector()
    unknown = [k for k in fixed if k not in TERMS]
    if unknown:
        raise UsageError(f"unknown fixed term {unknown[0]!r} (known: {', '.join(TERMS)})")
    if "stiffness" not in fixed and "stiffness" not in terms:
        raise UsageError("the stiffness must be fixed (or given as a free term): pass fixed={'stiffness': k}")
    base = plant.PlantParameters(stiffness_per_s2=float(fixed.get("stiffness", 1.0))).vector()
    for name, value in fixed.items():
        base[TERMS[name]] = float(value)
    return base


def _pieces(t, theta) -> list[tuple[np.ndarray, np.ndarray]]:
    if isinstance(t, np.ndarray) and t.ndim == 1:
        t, theta = [t], [theta]
    pieces = []
    for ti, ai in zip(t, theta, strict=True):
        ti = np.asarray(ti, dtype=np.float64)
        ai = np.asarray(ai, dtype=np.float64)
        if ti.ndim != 1 or ti.shape != ai.shape:
            raise UsageError(f"t and theta must be 1-D arrays of one length, got {ti.shape} and {ai.shape}")
        pieces.append((ti, ai))
    return pieces


def split_segments(t: np.ndarray, segment_s: float | None, min_samples: int = 20) -> list[slice]:
    """Slices cutting ``t`` into consecutive segments of about ``segment_s`` seconds, and
    at every gap (`rig.records.find_gaps`: samples missing), so no segment spans one.

    Between gaps the last segment absorbs a remainder shorter than half a segment. None:
    one segment between gaps. A piece between gaps shorter than ``min_samples`` is left
    out; `DataError` when no piece is long enough.
    """
    from rig.records import find_gaps

    n = t.shape[0]
    if segment_s is not None and not segment_s > 0:
        raise UsageError(f"segment length must be positive, got {segment_s!r} s")
    edges = [0, *[g.index + 1 for g in find_gaps(t)], n]
    slices = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a < min_samples and len(edges) > 2:
            continue
        slices.extend(slice(a + s.start, a + s.stop) for s in _split_run(t[a:b], segment_s, min_samples))
    if not slices:
        raise DataError(
            f"gaps cut the record ({t[0]:.6g} to {t[-1]:.6g} s) into pieces of fewer than {min_samples} samples: "
            "nothing continuous to fit"
        )
    return slices


def _split_run(t: np.ndarray, segment_s: float | None, min_samples: int) -> list[slice]:
    n = t.shape[0]
    steps = n * substeps_for(t)
    if steps > MAX_SEGMENT_STEPS:  # see MAX_SEGMENT_STEPS; a remainder may make one 1.5 segments long
        longest = (t[-1] - t[0]) * MAX_SEGMENT_STEPS / steps / 1.5
        segment_s = longest if segment_s is None else min(segment_s, longest)
    if segment_s is None or t[-1] - t[0] <= 1.5 * segment_s:
        return [slice(0, n)]
    count = max(1, int(round((t[-1] - t[0]) / segment_s)))
    edges = np.searchsorted(t, t[0] + segment_s * np.arange(1, count))
    bounds = [0, *[int(e) for e in edges], n]
    slices = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= min_samples]
    return slices or [slice(0, n)]


def near_bound(value: float, lower: float, upper: float, span: float) -> bool:
    """Whether ``value`` lies within ``span`` of ``lower`` or ``upper``."""
    return value - lower <= span or upper - value <= span


def substeps_for(t: np.ndarray) -> int:
    """Integration substeps per sample interval so that the typical (median) step is <=
    MAX_STEP_S. Across a longer interval (a few dropped samples, shorter than a gap:
    `rig.records.GAP_FACTOR`) the step is longer, at most `rig.records.MIN_GAP_S`."""
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else MAX_STEP_S
    return max(1, int(math.ceil(dt / MAX_STEP_S - 1e-9)))


def smoothed_derivatives(t: np.ndarray, measured: np.ndarray, window_s: float | None = None):
    """(theta, omega, omega') from a Savitzky-Golay fit (cubic, ``window_s`` long), SI.

    The window defaults to a tenth of the dominant period found from the zero crossings
    of the mean-removed angle (at least 7 samples). Assumes near-uniform sampling.
    """
    n = t.shape[0]
    dt = float(np.median(np.diff(t)))
    if window_s is None:
        period = crossing_period(t, measured)
        window_s = (20.0 * 7 * dt if period is None else period) / 10.0
    largest = n if n % 2 else n - 1
    window = min(max(7, int(round(window_s / dt)) | 1), largest)
    order = min(3, window - 1)
    theta = savgol(measured, window, order)
    omega = savgol(measured, window, order, deriv=1, delta=dt)
    accel = savgol(measured, window, order, deriv=2, delta=dt)
    return theta, omega, accel


def equation_error_guess(
    pieces: Sequence[tuple[np.ndarray, np.ndarray]],
    terms: tuple[str, ...],
    base: np.ndarray,
    window_s: float | None = None,
) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Starting values by equation error: omega' = driving - friction, linear in the terms.

    Returns (parameter vector with the free terms set, smoothed initial state per piece).
    The basis of each term is the plant's own function evaluated with that term's unit
    vector, so no equation is written here. Samples at very low speed (where sgn is
    ambiguous) and at the ends of each piece are left out. The Stribeck velocity, which
    enters nonlinearly, keeps its base value.
    """
    rows, targets, states = [], [], []
    zeros_p = base.copy()
    for name in TERMS.values():
        zeros_p[name] = 0.0
    zeros_p[plant.STRIBECK_VELOCITY] = base[plant.STRIBECK_VELOCITY]
    linear_terms = [n for n in terms if n not in ("stribeck_velocity",)]
    for t, measured in pieces:
        theta, omega, accel = smoothed_derivatives(t, measured, window_s)
        states.append((float(theta[0]), float(omega[0])))
        offset = base[plant.ANGLE_OFFSET] if "angle_offset" not in terms else 0.0
        th = theta - offset
        zero_cart = np.zeros_like(th)
        # Fixed terms' contribution, with the free ones set to zero.
        fixed_p = base.copy()
        for name in terms:
            fixed_p[TERMS[name]] = 0.0
        fixed_p[plant.STRIBECK_VELOCITY] = base[plant.STRIBECK_VELOCITY]
        known = plant.driving_samples(th, zero_cart, fixed_p) - plant.friction_samples(omega, fixed_p)
        columns = []
        for name in linear_terms:
            unit = zeros_p.copy()
            if name == "angle_offset":
                # d/d(offset) of -k sin(theta_m - offset) at offset 0: k cos(theta_m).
                k = base[plant.K] if "stiffness" not in terms else None
                columns.append(np.cos(th) * (k if k is not None else 1.0))
                continue
            unit[TERMS[name]] = 1.0
            if name in ("stiffness", "torque_bias"):
                columns.append(plant.driving_samples(th, zero_cart, unit))
            else:
                columns.append(-plant.friction_samples(omega, unit))
        speed = np.abs(omega)
        edge = max(3, t.shape[0] // 50)
        keep = np.zeros(t.shape[0], dtype=bool)
        keep[edge:-edge] = True
        keep &= speed > 0.05 * speed.max()
        if keep.sum() < len(columns) + 2:
            keep[:] = True
        rows.append(np.column_stack(columns)[keep] if columns else np.zeros((keep.sum(), 0)))
        targets.append((accel - known)[keep])
    p = base.copy()
    if linear_terms:
        A = np.vstack(rows)
        b = np.concatenate(targets)
        scale = np.linalg.norm(A, axis=0)
        scale[scale == 0] = 1.0
        coef, *_ = np.linalg.lstsq(A / scale, b, rcond=None)
        coef /= scale
        stiffness = coef[linear_terms.index("stiffness")] if "stiffness" in linear_terms else base[plant.K]
        for name, value in zip(linear_terms, coef):
            if name == "angle_offset" and "stiffness" in terms:
                value = value / stiffness if stiffness > 0 else 0.0
            p[TERMS[name]] = value
    for name in terms:
        lo, hi = BOUNDS[name]
        p[TERMS[name]] = min(max(p[TERMS[name]], lo), hi)
    return p, states


def effective_sample_size(residuals: np.ndarray, max_lag: int = 2000) -> float:
    """n / (1 + 2 sum of the initial positive autocorrelations), at most n."""
    r = residuals - residuals.mean()
    n = r.shape[0]
    var = float(r @ r)
    if var == 0.0 or n < 4:
        return float(n)
    lags = min(max_lag, n // 2)
    size = 1 << int(2 * n - 1).bit_length()  # a power of two: pocketfft is slow on odd sizes
    spectrum = np.fft.rfft(r, size)
    acf = np.fft.irfft(spectrum * np.conj(spectrum), size)[: lags + 1] / var
    total = 0.0
    for k in range(1, lags + 1):
        if acf[k] <= 0.0:
            break
        total += acf[k]
    return float(n / (1.0 + 2.0 * total))


def ljung_box(residuals: np.ndarray, lags: int | None = None) -> tuple[float, int, float]:
    """Ljung-Box Q of the residuals over ``lags`` lags (default min(20, n/5)), with p-value."""
    r = residuals - residuals.mean()
    n = r.shape[0]
    lags = int(lags or max(1, min(20, n // 5)))
    var = float(r @ r)
    if var == 0.0:
        return 0.0, lags, 1.0
    acf = np.array([float(r[:-k] @ r[k:]) / var for k in range(1, lags + 1)])
    q = float(n * (n + 2) * np.sum(acf**2 / (n - np.arange(1, lags + 1))))
    return q, lags, chi2_survival(q, lags)


class _Problem:
    """Residuals and Jacobian over the unknowns [free terms..., theta0_i, omega0_i...]."""

    def __init__(self, segments, terms, base, substeps, whole=None, threads_to_use=None):
        self.segments = segments  # list of (t, theta)
        self.terms = terms
        self.index = np.array([TERMS[n] for n in terms], dtype=np.int64)
        self.base = base
        self.substeps = substeps
        self.n_terms = len(terms)
        self.sizes = [s[0].shape[0] for s in segments]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)])
        if whole is not None:  # the segments cut one recording whole: no copy of it
            self.t, self.measured = (_read_only(a) for a in whole)
        else:
            self.t = np.concatenate([s[0] for s in segments])
            self.measured = np.concatenate([s[1] for s in segments])
        self.steps_per_simulation = int(sum(n * k for n, k in zip(self.sizes, substeps)))
        self.steps_spent = 0
        n_columns = self.n_terms + 2 * len(segments)
        self.dense = self.offsets[-1] * n_columns * 8 <= DENSE_JACOBIAN_BYTES
        self.threads = threads.default_threads() if threads_to_use is None else max(1, int(threads_to_use))
        self._recent: list[tuple[bytes, np.ndarray]] = []

    def vector(self, x):
        p = self.base.copy()
        p[self.index] = x[: self.n_terms]
        return p

    def simulate(self, x):
        """The simulated encoder angle at ``x`` over every segment, rad. The last
        `_REMEMBERED` simulations are kept and given again for the same ``x`` (the solver
        asks for the Jacobian where it has just simulated, and the result for the
        solution): the compiled code is deterministic, so the numbers are those a new
        simulation would give; the step count is charged either way, so the budget and
        `FitResult.integration_steps` are what they would be."""
        threads.check_stop()
        self.steps_spent += self.steps_per_simulation
        key = x.tobytes()
        for known, out in self._recent:
            if known == key:
                return out
        p = self.vector(x)
        out = np.empty(self.offsets[-1])

        def segment(i):
            ic = x[self.n_terms + 2 * i : self.n_terms + 2 * i + 2]
            sim = plant.simulate_clamped(self.segments[i][0], ic[0], ic[1], p, self.substeps[i])
            out[self.offsets[i] : self.offsets[i + 1]] = sim + p[plant.ANGLE_OFFSET]

        if len(self.segments) > 1 and self.threads > 1:
            threads.run([functools.partial(segment, i) for i in range(len(self.segments))], self.threads)
        else:
            for i in range(len(self.segments)):
                segment(i)
        self._recent = [(key, out), *self._recent[: _REMEMBERED - 1]]
        return out

    def _remembered(self, x) -> np.ndarray | None:
        key = x.tobytes()
        return next((out for known, out in self._recent if known == key), None)

    def residuals(self, x):
        """Simulated minus measured angle, rad; non-finite where the simulation diverged."""
        return self.simulate(x) - self.measured

    def steps(self, x, upper):
        typical = np.array([_TYPICAL[n] for n in self.terms] + [1e-2] * (len(x) - self.n_terms))
        h = _FD_RELATIVE_STEP * np.maximum(np.abs(x), typical)
        h = np.where(x + h > upper, -h, h)
        return h

    def jacobian(self, x, upper):
        """d(simulated)/d(x) by forward differences: a dense array, or for a problem whose
        dense Jacobian would exceed `DENSE_JACOBIAN_BYTES` a `_SegmentJacobian`."""
        threads.check_stop()
        self.steps_spent += (3 + self.n_terms) * self.steps_per_simulation
        h = self.steps(x, upper)
        p0 = self.vector(x)
        k = self.n_terms
        segments = range(len(self.segments))
        if not self.dense:  # a wave of segments at a time (one per thread): memory stays a block's
            blocks = []
            for start in range(0, len(segments), self.threads):
                wave = segments[start : start + self.threads]
                for i, rows in zip(wave, self._perturbed(x, h, p0, wave)):
                    columns = self._differences(i, x, h, rows)
                    blocks.append(np.column_stack([*columns[2:], columns[0], columns[1]]))
            return _SegmentJacobian(k, blocks, self.offsets)
        sims = self._perturbed(x, h, p0, segments)
        J = np.zeros((self.offsets[-1], x.shape[0]))
        for i in segments:
            ic_col = k + 2 * i
            block = slice(self.offsets[i], self.offsets[i + 1])
            columns = self._differences(i, x, h, sims[i])
            sims[i] = None
            J[block, ic_col] = columns[0]
            J[block, ic_col + 1] = columns[1]
            for j in range(k):
                J[block, j] = columns[2 + j]
        return J

    def _perturbed(self, x, h, p0, segments: range) -> list[np.ndarray]:
        """Per segment of ``segments``, the simulations a forward-difference Jacobian needs, one row each
        (offset added): at ``x`` (row 0: the simulation just made there when it is
        remembered), theta0_i and omega0_i stepped, then each free term stepped, from
        one call per row shared out over `threads` (the same rows to the last bit
        whichever thread runs them)."""
        k = self.n_terms
        rows = 3 + k
        base = self._remembered(x)
        first = 0 if base is None else 1
        sims, jobs = [], []
        per_segment = rows if self.threads > 1 else 1  # a call per row: idle threads join in (rig.threads)
        for i in segments:
            t = self.segments[i][0]
            ic_col = k + 2 * i
            params = np.tile(p0, (rows, 1))
            initial = np.tile(x[ic_col : ic_col + 2], (rows, 1))
            initial[1, 0] += h[ic_col]
            initial[2, 1] += h[ic_col + 1]
            for j in range(k):
                params[3 + j, self.index[j]] += h[j]
            out = np.empty((rows, t.shape[0]))
            if base is not None:
                out[0] = base[self.offsets[i] : self.offsets[i + 1]]
            sims.append(out)
            edges = np.linspace(first, rows, min(per_segment, rows - first) + 1).round().astype(int)
            for a, b in zip(edges[:-1], edges[1:]):
                jobs.append(functools.partial(self._rows, t, initial[a:b], params[a:b], self.substeps[i], out[a:b]))
        if self.threads > 1 and len(jobs) > 1:
            threads.run(jobs, self.threads)
        else:
            for job in jobs:
                job()
        return sims

    @staticmethod
    def _rows(t, initial, params, substeps, out) -> None:
        threads.check_stop()
        out[:] = plant.simulate_clamped_batch(t, initial, params, substeps)
        out += params[:, plant.ANGLE_OFFSET : plant.ANGLE_OFFSET + 1]

    def _differences(self, i: int, x, h, sims) -> list[np.ndarray]:
        """Segment ``i``'s forward differences: d/d theta0_i, d/d omega0_i, then one per
        free term, from its rows of `_perturbed`."""
        ic_col = self.n_terms + 2 * i
        return [(sims[1] - sims[0]) / h[ic_col], (sims[2] - sims[0]) / h[ic_col + 1],
                *((sims[3 + j] - sims[0]) / h[j] for j in range(self.n_terms))]


_REMEMBERED = 2
"""Simulations a fit keeps for reuse: the last accepted point and the last trial step."""


DENSE_JACOBIAN_BYTES = 64 * 1024 * 1024
"""The largest Jacobian kept as one dense array (all real recordings here: at most 37
MB); a larger one (10 minutes at 1 kHz in 20 s segments: 300 MB) is kept per segment,
about 20 MB, with the same normal equations summed block by block (equal to about
1e-13 relative, not to the last bit: the sums run in another order)."""


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


class _SegmentJacobian:
    """d(simulated)/d(unknowns) of a multiple-shooting problem, one block per segment.

    The rows of segment i depend only on the shared terms and that segment's own initial
    state, so the dense matrix is zero elsewhere: block i holds its rows' columns [terms...,
    theta0_i, omega0_i], n x (terms + 2) numbers in all instead of n x (terms + 2 x
    segments). `normal_equations` and `column_norms` give what the solver and the
    standard errors need of J without forming it.
    """

    def __init__(self, n_terms: int, blocks: list[np.ndarray], offsets: np.ndarray):
        self.n_terms = n_terms
        self.blocks = blocks
        self.offsets = offsets
        self.shape = (int(offsets[-1]), n_terms + 2 * len(blocks))

    def normal_equations(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J^T J, J^T r)."""
        k = self.n_terms
        A = np.zeros((self.shape[1], self.shape[1]))
        g = np.zeros(self.shape[1])
        for i, block in enumerate(self.blocks):
            cols = np.r_[0:k, k + 2 * i, k + 2 * i + 1]
            A[np.ix_(cols, cols)] += block.T @ block
            g[cols] += block.T @ r[self.offsets[i] : self.offsets[i + 1]]
        return A, g

    def column_norms(self) -> np.ndarray:
        k = self.n_terms
        squares = np.zeros(self.shape[1])
        for i, block in enumerate(self.blocks):
            sums = np.einsum("ij,ij->j", block, block)
            squares[:k] += sums[:k]
            squares[k + 2 * i : k + 2 * i + 2] = sums[k:]
        return np.sqrt(squares)


def _scaled_gram(J) -> tuple[np.ndarray, np.ndarray]:
    """(scale, Js^T Js) with Js = J / scale, scale the column norms (zero ones taken as 1):
    the conditioning and covariance of the fit come from these. A dense J is divided in
    place (the same quotients as J / scale, without a second copy): it is not used again."""
    if isinstance(J, _SegmentJacobian):
        scale = J.column_norms()
        scale[scale == 0] = 1.0
        return scale, J.normal_equations(np.zeros(J.shape[0]))[0] / np.outer(scale, scale)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    J /= scale
    return scale, J.T @ J


def _normal_equations(J, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J^T J, J^T r) of a dense Jacobian (the products as they always were) or a
    `_SegmentJacobian`."""
    if isinstance(J, _SegmentJacobian):
        return J.normal_equations(r)
    return J.T @ J, J.T @ r


class FitStatus(StrEnum):
    """How `levenberg_marquardt` ended."""

    CONVERGED = "converged"
    STALLED = "stalled"  # no step lowers the cost any further: a minimum to the solver's precision
    BUDGET = "budget"  # the evaluation (or the caller's step) budget ran out first
    SINGULAR = "singular"  # the normal equations stayed singular: no step could be solved for
    DIVERGED = "diverged"  # the simulation is not finite at the start: nothing to fit from


@dataclass
class _Solution:
    x: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray | None
    cost: float
    nfev: int
    status: FitStatus
    message: str
    gram: tuple[np.ndarray, np.ndarray] | None = None
    """(column scale, scaled J^T J): what the standard errors need of the Jacobian, kept
    instead of it (`_scaled_gram`)."""

    @property
    def success(self) -> bool:
        return self.status in (FitStatus.CONVERGED, FitStatus.STALLED)

    @property
    def diverged(self) -> bool:
        return self.status is FitStatus.DIVERGED


def levenberg_marquardt(
    residuals, jacobian, x0, lower, upper, *, max_nfev=200, tolerance=1e-8, spent=None
) -> _Solution:
    """Minimise 0.5 |residuals(x)|^2 within [lower, upper] by Levenberg-Marquardt.

    Marquardt's diagonal scaling; a step that leaves the box is projected back onto it,
    and a variable at a bound whose gradient points out of the box is held there for that
    step (a projected, active-set variant). Stops when the relative decrease of the cost
    and the scaled step both fall below ``tolerance``, or after ``max_nfev`` residual
    evaluations, or when ``spent()`` (optional) says the caller's budget is spent
    (message "gave up: ...", status BUDGET). The system is solved by normal equations:
    the unknowns are few (terms plus two per segment), the samples many. Every pass
    evaluates the residuals once, so the loop ends within ``max_nfev`` passes plus 40
    refused solves (then status SINGULAR). A step whose residuals are not finite (the
    simulation diverged there) is refused like one that raises the cost; residuals that
    are not finite at ``x0`` end the fit at once with status DIVERGED.

    Why not `scipy.optimize.least_squares`: it finds the same parameters and sigma, the
    fits take about as long, but a whole `rig identify` process is about three times
    slower with it, importing scipy.optimize being the difference
    (benchmarks/bench_least_squares.py; figures in the README, "Home-made or standard").
    """
    x = np.array(x0, dtype=np.float64)
    r = residuals(x)
    if not np.all(np.isfinite(r)):
        return _Solution(x, r, np.empty((0, x.shape[0])), math.inf, 1, FitStatus.DIVERGED, "the simulation diverged at the start")
    cost = 0.5 * float(r @ r)
    J = jacobian(x)
    nfev, lam = 1, 1e-3
    message, status = "the evaluation budget ran out", FitStatus.BUDGET
    singular = 0
    while nfev < max_nfev:
        if spent is not None and spent():
            message = spent()
            break
        A, g = _normal_equations(J, r)
        d = np.maximum(np.diag(A), 1e-30 * max(1.0, float(np.max(np.diag(A)))))
        at_lower = (x <= lower) & (g > 0)
        at_upper = (x >= upper) & (g < 0)
        free = ~(at_lower | at_upper)
        step = np.zeros_like(x)
        Af = A[np.ix_(free, free)] + lam * np.diag(d[free])
        try:
            step[free] = -np.linalg.solve(Af, g[free])
        except np.linalg.LinAlgError:
            singular += 1
            if singular > 40:
                message, status = "gave up: the normal equations stay singular", FitStatus.SINGULAR
                break
            lam *= 10.0
            continue
        x_new = np.clip(x + step, lower, upper)
        r_new = residuals(x_new)
        nfev += 1
        cost_new = 0.5 * float(r_new @ r_new) if np.all(np.isfinite(r_new)) else math.inf
        scaled_step = float(np.sqrt(np.sum(d * (x_new - x) ** 2) / max(np.sum(d * x * x), 1e-300)))
        if cost_new < cost:
            decrease = (cost - cost_new) / max(cost, 1e-300)
            x, r, cost = x_new, r_new, cost_new
            lam = max(lam / 5.0, 1e-12)
            J = None  # the old Jacobian goes before the new one is made: one at a time in memory
            if decrease < tolerance and scaled_step < 1e3 * tolerance or scaled_step < tolerance:
                message, status = "converged", FitStatus.CONVERGED
                J = jacobian(x)
                break
            J = jacobian(x)
        else:
            lam *= 4.0
            if scaled_step < tolerance or lam > 1e12:
                message, status = "converged (no step lowers the cost further)", FitStatus.STALLED
                break
    return _Solution(x, r, J, cost, nfev, status, message)


def fit_output_error(
    t: np.ndarray | Sequence[np.ndarray],
    theta: np.ndarray | Sequence[np.ndarray],
    free_terms: Sequence[str],
    fixed: Mapping[str, float] | plant.PlantParameters,
    initial: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
    *,
    segment_s: float | None = None,
    initial_states: Sequence[tuple[float, float]] | None = None,
    guess: bool = True,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    max_nfev: int = 200,
    max_steps: int = MAX_FIT_STEPS,
    threads: int | None = None,
) -> FitResult:
    """Fit ``free_terms`` and every segment's initial state to measured angles.

    t, theta: times (s) and measured angles from hanging (rad), one array each, or sequences of
    arrays for several pieces (recordings) fitted jointly. fixed: values of the terms not
    fitted (a `PlantParameters`, or a mapping of term names; the stiffness must be there
    unless it is free); also the fallback start of the free terms. initial: one starting
    mapping (term -> value) or several (multiple starts); the equation-error guess is
    added unless ``guess`` is False; the lowest cost wins. segment_s: cut each piece into
    segments of this length (multiple shooting). initial_states: starting (theta0, omega0)
    per segment (default: smoothed derivatives). bounds: overrides of `BOUNDS`.
    max_nfev: residual evaluations per start. max_steps: integration steps for the whole
    fit (`MAX_FIT_STEPS`); a fit that spends them stops and says so in its notes.
    threads: how many threads the simulations of one Jacobian (and the segments of one
    simulation) are shared out over (default `rig.threads.default_threads()`: the cores,
    when the compiled plant releases the GIL); the result is the same to the last bit.
    """
    terms = _check_terms(free_terms)
    base = _base_vector(fixed, terms)
    all_bounds = dict(BOUNDS)
    if bounds:
        for name in bounds:
            if name not in TERMS:
                raise UsageError(f"unknown bound term {name!r} (known: {', '.join(TERMS)})")
        all_bounds.update(bounds)
    pieces = _pieces(t, theta)
    segments = []
    whole = None
    for ti, ai in pieces:
        slices = split_segments(ti, segment_s)
        for s in slices:
            if s.stop - s.start < max(10, len(terms) + 3):
                raise UsageError(f"a segment of {s.stop - s.start} samples is too short to fit {len(terms)} terms")
            segments.append((ti[s], ai[s]))
        edges = [0, *[e for s in slices for e in (s.start, s.stop)], ti.shape[0]]
        if len(pieces) == 1 and all(a == b for a, b in zip(edges[::2], edges[1::2])):
            whole = (ti, ai)  # consecutive segments covering the piece: it is its own concatenation
    substeps = [substeps_for(ts) for ts, _ in segments]

    starts: list[np.ndarray] = []
    guess_states = None
    if guess:
        p_guess, guess_states = equation_error_guess(segments, terms, base)
        starts.append(p_guess[[TERMS[n] for n in terms]])
    if initial is not None:
        for mapping in [initial] if isinstance(initial, Mapping) else list(initial):
            p = base.copy()
            for name, value in mapping.items():
                if name not in TERMS:
                    raise UsageError(f"unknown start term {name!r} (known: {', '.join(TERMS)})")
                p[TERMS[name]] = float(value)
            starts.append(p[[TERMS[n] for n in terms]])
    if not starts:
        starts.append(base[[TERMS[n] for n in terms]])
    if initial_states is not None:
        states = [tuple(map(float, s)) for s in initial_states]
        if len(states) != len(segments):
            raise UsageError(f"{len(states)} initial states given for {len(segments)} segments")
    elif guess_states is not None:
        states = guess_states
    else:
        states = []
        for ts, a in segments:
            _th, om, _acc = smoothed_derivatives(ts, a)
            states.append((float(a[0]), float(om[0])))
    lower = np.array([all_bounds[n][0] for n in terms] + [-np.inf] * (2 * len(segments)))
    upper = np.array([all_bounds[n][1] for n in terms] + [np.inf] * (2 * len(segments)))
    problem = _Problem(segments, terms, base, substeps, whole, threads)
    if problem.steps_per_simulation > MAX_SIMULATION_STEPS:
        raise DataError(
            f"{sum(problem.sizes)} samples at {max(substeps)} integration steps each take "
            f"{problem.steps_per_simulation:.3g} steps per simulation (at most {MAX_SIMULATION_STEPS:.3g}): "
            "too long to fit; cut a shorter window with --start/--end"
        )
    state_vector = np.array(states, dtype=np.float64).ravel()

    def spent() -> str | None:
        if problem.steps_spent < max_steps:
            return None
        return f"gave up: the budget of {max_steps:.3g} integration steps is spent"

    best = None
    for start in starts:
        if best is not None and spent():
            break
        x0 = np.clip(np.concatenate([start, state_vector]), lower, upper)
        solution = levenberg_marquardt(
            problem.residuals, lambda x: problem.jacobian(x, upper), x0, lower, upper, max_nfev=max_nfev, spent=spent
        )
        if solution.jacobian is not None and solution.jacobian.shape[0]:  # one Jacobian in memory at a time
            solution.gram, solution.jacobian = _scaled_gram(solution.jacobian), None
        if best is None or solution.cost < best.cost:
            best = solution
    if best.diverged:
        raise ModelError("the simulation diverged from every start: check the stiffness and the window")
    return _result(problem, best, terms, lower, upper, len(starts))


def _result(problem: _Problem, solution, terms, lower, upper, n_starts) -> FitResult:
    x = solution.x
    spent = problem.steps_spent  # the solver's: the curve below is a copy of one it computed
    simulated = problem.simulate(x)
    residuals = problem.measured - simulated
    n = residuals.shape[0]
    sigma = float(math.sqrt(residuals @ residuals / n))
    scale, jtj = solution.gram
    n_fitted = x.shape[0]
    n_eff = effective_sample_size(residuals)
    notes = []
    try:
        condition = np.linalg.cond(jtj)
        cov = np.linalg.pinv(jtj) / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        condition = np.inf
        cov = np.full((n_fitted, n_fitted), np.nan)
    dof = max(n - n_fitted, 1)
    cov = cov * (residuals @ residuals) / dof * (n / n_eff)
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    singular = not condition < 1e12
    if not solution.success:
        notes.append(f"the fit stopped before it converged ({solution.message}, after {solution.nfev} evaluations)")
    if singular:
        notes.append(f"the Jacobian is near singular (condition {condition:.3g}): terms are not separable here")
    values, stderr, reliable = {}, {}, {}
    for j, name in enumerate(terms):
        values[name] = float(x[j])
        stderr[name] = float(err[j])
        # Within one standard error of a bound, the Gaussian error estimate is meaningless.
        span = max(1e-6 * max(abs(x[j]), _TYPICAL[name]), err[j] if np.isfinite(err[j]) else 0.0)
        at_bound = near_bound(x[j], lower[j], upper[j], span)
        if at_bound:
            bound = lower[j] if x[j] - lower[j] <= span else upper[j]
            notes.append(
                f"{name} = {x[j]:.3g} is at its bound {bound:g} (within one standard error): "
                "its standard error is not meaningful"
            )
        reliable[name] = bool(not at_bound and not singular and err[j] < abs(x[j]))
    k = problem.n_terms
    states = [(float(x[k + 2 * i]), float(x[k + 2 * i + 1])) for i in range(len(problem.segments))]
    state_err = [(float(err[k + 2 * i]), float(err[k + 2 * i + 1])) for i in range(len(problem.segments))]
    q, lags, p_value = ljung_box(residuals)
    columns = tuple(terms) + tuple(
        name for i in range(len(problem.segments)) for name in (f"theta0_{i}", f"omega0_{i}")
    )
    bic = float(n_eff * math.log(max(sigma, 1e-300) ** 2) + n_fitted * math.log(n_eff))
    return FitResult(
        terms=tuple(terms),
        params=plant.PlantParameters.from_vector(problem.vector(x)),
        values=values,
        stderr=stderr,
        reliable=reliable,
        initial_states=states,
        initial_stderr=state_err,
        sigma=sigma,
        t=problem.t,
        measured=problem.measured,
        simulated=simulated,
        residuals=residuals,
        segment_slices=[slice(int(a), int(b)) for a, b in zip(problem.offsets[:-1], problem.offsets[1:])],
        columns=columns,
        covariance=cov,
        n=n,
        n_effective=n_eff,
        n_fitted=n_fitted,
        ljung_box=q,
        ljung_box_lags=lags,
        ljung_box_p=p_value,
        bic=bic,
        cost=float(solution.cost),
        nfev=int(solution.nfev),
        success=bool(solution.success),
        message=str(solution.message),
        starts=n_starts,
        notes=notes,
        integration_steps=int(spent),
    )


def with_values(params: plant.PlantParameters, values: Mapping[str, float]) -> plant.PlantParameters:
    """``params`` with the named terms replaced (names as in `TERMS`)."""
    p = params.vector()
    for name, value in values.items():
        if name not in TERMS:
            raise UsageError(f"unknown term {name!r} (known: {', '.join(TERMS)})")
        p[TERMS[name]] = float(value)
    return plant.PlantParameters.from_vector(p)


__all__ = [
    "BOUNDS",
    "TERMS",
    "UNITS",
    "FitResult",
    "effective_sample_size",
    "equation_error_guess",
    "fit_output_error",
    "ljung_box",
    "smoothed_derivatives",
    "split_segments",
    "substeps_for",
    "with_values",
]
