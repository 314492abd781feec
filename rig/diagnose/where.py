"""Where a model and a recording disagree, measured and said in words.

`analyse(fit, noise_floor_rad)` takes an output-error fit (`rig.identify.fit.FitResult`)
and looks at its disagreement with the record in four ways:

- the decay envelope, half-cycle by half-cycle (`envelope`): which decrement law fits
  (linear in time = Coulomb, exponential = viscous, 1/A linear in time = quadratic drag),
  the slope of log(-dA/dt) against log A (0, 1, 2 for the three), for the record and for
  the model;
- the unexplained torque: the record's acceleration (Savitzky-Golay derivatives) minus
  the model's at the recorded state, and how much of it lines up with each of w, sgn w,
  w|w|, w^3, sin(theta), cos(theta) and a constant (uncentred R^2 of each alone, after
  removing from each shape what the model's own free terms can already make);
- localisation in time (residual by thirds of the record, also relative to the swing
  there) and in state space (the
  unexplained torque at low against high speed), and the phase drift between record
  and model from their zero crossings;
- a constant part of the residual (an encoder offset or a torque bias).

Each finding with a clear signal becomes one plain sentence (`Where.sentences`). The
unexplained torque is only put into words while the simulation still follows the
record (`TRACKING_FRACTION`). The
thresholds are deliberately loose: the sentences guide the operator; the naming itself
is done by model comparison in `rig.diagnose.workflow`.

Failure modes: none beyond the fit's; with too few cycles the envelope laws and the
phase drift are left out (None) and no sentence is made about them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rig import plant
from rig.identify.fit import FitResult, smoothed_derivatives

FEATURES = ("w", "sgn w", "w|w|", "w^3", "sin theta", "cos theta", "constant")
"""Shapes the unexplained torque is compared with."""

TRACKING_FRACTION = 0.05
"""The unexplained torque is read only when the residual rms is below this fraction of
the swing's rms: it compares record and simulation sample by sample, which means
nothing once their phases have drifted apart."""

TERM_FEATURE = {
    "viscous": "w",
    "coulomb": "sgn w",
    "quadratic_drag": "w|w|",
    "cubic": "w^3",
    "stiffness": "sin theta",
    "angle_offset": "cos theta",
    "torque_bias": "constant",
}
"""The shape of the torque each fit term contributes (to first order for the offset)."""

FEATURE_MEANING = {
    "w": "viscous friction (proportional to speed)",
    "sgn w": "a friction of constant size (Coulomb)",
    "w|w|": "drag growing with the square of speed",
    "w^3": "friction growing with the cube of speed",
    "sin theta": "gravity's torque (a wrong stiffness: length or inertia)",
    "cos theta": "an angle offset (the encoder's zero)",
    "constant": "a constant torque (torque bias)",
}

LAW_EFFECT = {
    "linear": "Coulomb friction",
    "exponential": "viscous friction",
    "inverse": "quadratic drag",
}


@dataclass
class Envelope:
    """Half-cycle amplitudes: ``times`` (s), ``amplitudes`` (rad, half the swing from one
    turning point to the next), R^2 of each decrement law in ``laws`` ("linear",
    "exponential", "inverse" = 1/A linear in t), the best law, and ``log_slope``, the
    slope of log(-dA/dt) against log A. The best law is the one nearest the slope
    (0, 1, 2) when the amplitude spans enough to measure it, else the highest R^2.
    Laws and slope are None with too few cycles."""

    times: np.ndarray
    amplitudes: np.ndarray
    laws: dict[str, float] | None
    best_law: str | None
    log_slope: float | None
    law_curves: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Where:
    """The disagreement of one fit with its record (see the module docstring)."""

    sigma: float
    noise_floor: float
    envelope_record: Envelope
    envelope_model: Envelope
    feature_r2: dict[str, float]
    feature_sign: dict[str, float]
    residual_mean: float
    residual_by_third: list[float]
    relative_by_third: list[float]
    torque_low_high_ratio: float | None
    phase_drift: float | None
    sentences: list[str]
    torque_t: np.ndarray
    torque: np.ndarray

    def text(self) -> str:
        """All sentences as one paragraph."""
        return " ".join(self.sentences)

    def evidence(self) -> dict:
        """The numbers behind the sentences, JSON-ready."""
        env = self.envelope_record
        return {
            "sigma": self.sigma,
            "noise_floor": self.noise_floor,
            "envelope_law_record": env.best_law,
            "envelope_law_model": self.envelope_model.best_law,
            "envelope_log_slope_record": env.log_slope,
            "envelope_law_r2_record": env.laws,
            "torque_r2": self.feature_r2,
            "residual_mean": self.residual_mean,
            "residual_rms_by_third": self.residual_by_third,
            "residual_over_swing_by_third": self.relative_by_third,
            "torque_rms_low_over_high_speed": self.torque_low_high_ratio,
            "phase_drift": self.phase_drift,
        }


def noise_floor_estimate(residuals: np.ndarray) -> float:
    """The white part of the residual, rad: rms of its second differences / sqrt(1.5).

    A slow systematic disagreement cancels in the second difference (it changes little
    from sample to sample), white measurement noise does not.
    """
    if residuals.shape[0] < 5:
        return float(np.std(residuals))
    d = residuals[1:-1] - 0.5 * (residuals[:-2] + residuals[2:])
    return float(math.sqrt(np.mean(d * d) / 1.5))


def turning_points(t: np.ndarray, measured: np.ndarray, noise: float) -> np.ndarray:
    """Indices of the turning points of the smoothed angle: the extreme between each
    pair of crossings of its centre (the median), with a hysteresis of a few noise
    levels so that noise near a crossing or at rest makes no extra turning points."""
    theta, _w, _a = smoothed_derivatives(t, measured)
    centre = float(np.median(theta))
    band = max(3.0 * noise, 1e-9)
    side = np.zeros(theta.shape[0], dtype=np.int8)
    side[theta > centre + band] = 1
    side[theta < centre - band] = -1
    marked = np.flatnonzero(side)
    if marked.size == 0:
        return np.zeros(0, dtype=np.int64)
    # Each run of one side (ignoring the band between) is one half swing.
    sides = side[marked]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(sides)) + 1])
    ends = np.concatenate([starts[1:], [marked.size]])
    turns = []
    last = theta.shape[0] - 1
    for a, b in zip(starts, ends):
        idx = marked[a:b]
        piece = theta[idx[0] : idx[-1] + 1]
        turn = int(idx[0]) + int(np.argmax(piece) if sides[a] > 0 else np.argmin(piece))
        if turn >= last - 2 or (turn <= 2 and a > 0):
            continue  # the record ends (or a gap starts) mid-swing: not a turning point
        turns.append(turn)
    return np.asarray(turns, dtype=np.int64)


def envelope(t: np.ndarray, measured: np.ndarray, noise: float) -> Envelope:
    """Half-cycle amplitudes of the measured angle and the decrement law that fits them best."""
    theta, _w, _a = smoothed_derivatives(t, measured)
    turns = turning_points(t, measured, noise)
    if turns.size < 2:
        return Envelope(np.zeros(0), np.zeros(0), None, None, None)
    times = 0.5 * (t[turns[:-1]] + t[turns[1:]])
    amplitudes = 0.5 * np.abs(np.diff(theta[turns]))
    usable = amplitudes > 3.0 * noise
    times, amplitudes = times[usable], amplitudes[usable]
    if times.size < 5 or np.ptp(amplitudes) < 3.0 * noise:
        return Envelope(times, amplitudes, None, None, None)
    total = float(np.sum((amplitudes - amplitudes.mean()) ** 2))
    curves = {}
    line = np.polyfit(times, amplitudes, 1)
    curves["linear"] = np.polyval(line, times)
    expo = np.polyfit(times, np.log(amplitudes), 1)
    curves["exponential"] = np.exp(np.polyval(expo, times))
    inverse = np.polyfit(times, 1.0 / amplitudes, 1)
    denominator = np.polyval(inverse, times)
    curves["inverse"] = np.where(denominator > 0, 1.0 / np.maximum(denominator, 1e-12), np.inf)
    laws = {}
    for name, curve in curves.items():
        laws[name] = float(1.0 - np.sum((amplitudes - curve) ** 2) / total) if total > 0 else 0.0
    best = max(laws, key=laws.get)
    log_slope = None
    rate = -np.diff(amplitudes) / np.diff(times)
    middle = 0.5 * (amplitudes[:-1] + amplitudes[1:])
    good = rate > 0
    if good.sum() >= 4 and np.ptp(np.log(middle[good])) > 0.1:
        log_slope = float(np.polyfit(np.log(middle[good]), np.log(rate[good]), 1)[0])
        # Over a short decay the three curves are nearly alike; the slope decides then.
        best = ("linear", "exponential", "inverse")[int(min(2, max(0, round(log_slope))))]
    return Envelope(times, amplitudes, laws, best, log_slope, curves)


def _unexplained_torque(fit: FitResult):
    """(t, theta, omega, unexplained acceleration) at the recorded states, SI units.

    The record's acceleration minus the model's at the recorded state, less the same
    quantity computed on the simulated angle: the Savitzky-Golay smoothing's own bias
    (a few percent of gravity's torque) appears in both and cancels.
    """
    p = fit.params.vector()

    def equation_error(t, angle):
        theta, omega, accel = smoothed_derivatives(t, angle)
        true_theta = theta - p[plant.ANGLE_OFFSET]
        model = plant.driving_samples(true_theta, np.zeros_like(theta), p) - plant.friction_samples(omega, p)
        return true_theta, omega, accel - model

    ts, thetas, omegas, torques = [], [], [], []
    for s in fit.segment_slices:
        t = fit.t[s]
        if t.shape[0] < 15:
            continue
        theta, omega, error = equation_error(t, fit.measured[s])
        _theta, _omega, model_error = equation_error(t, fit.simulated[s])
        edge = max(3, t.shape[0] // 50)
        keep = slice(edge, t.shape[0] - edge)
        ts.append(t[keep])
        thetas.append(theta[keep])
        omegas.append(omega[keep])
        torques.append((error - model_error)[keep])
    if not ts:
        empty = np.zeros(0)
        return empty, empty, empty, empty
    return tuple(np.concatenate(x) for x in (ts, thetas, omegas, torques))


def _phase_drift(t: np.ndarray, measured: np.ndarray, simulated: np.ndarray) -> float | None:
    """Relative period error (record's period / model's - 1) from matched zero crossings,
    or None when the drift over the record is under 2% of a period (or too few cycles)."""
    centre = float(np.median(simulated))

    def crossings(x):
        s = np.signbit(x - centre)
        idx = np.flatnonzero(np.diff(s))
        a, b = x[idx] - centre, x[idx + 1] - centre
        frac = np.where(b != a, a / (a - b), 0.0)
        return t[idx] + frac * (t[idx + 1] - t[idx]), s[idx]

    tm, dm = crossings(measured)
    tsim, dsim = crossings(simulated)
    if tsim.size < 6 or tm.size < 6:
        return None
    half = float(np.median(np.diff(tsim)))
    shifts, when = [], []
    for time, direction in zip(tsim, dsim):
        same = tm[dm == direction]
        if same.size == 0:
            continue
        j = int(np.argmin(np.abs(same - time)))
        if abs(same[j] - time) < 0.5 * half:
            shifts.append(same[j] - time)
            when.append(time - t[0])
    if len(shifts) < 6:
        return None
    slope, _intercept = np.polyfit(np.asarray(when), np.asarray(shifts), 1)
    if abs(slope) * (when[-1] - when[0]) < 0.02 * 2.0 * half:
        return None
    return float(slope)


def analyse(fit: FitResult, noise_floor_rad: float | None = None) -> Where:
    """Where ``fit`` disagrees with its record (see the module docstring)."""
    r = fit.residuals
    noise = noise_floor_estimate(r) if noise_floor_rad is None else float(noise_floor_rad)
    env_record = envelope(fit.t, fit.measured, noise)
    env_model = envelope(fit.t, fit.simulated, noise)
    torque_t, theta, omega, torque = _unexplained_torque(fit)
    shapes = {
        "w": omega,
        "sgn w": np.sign(omega),
        "w|w|": omega * np.abs(omega),
        "w^3": omega**3,
        "sin theta": np.sin(theta),
        "cos theta": np.cos(theta),
        "constant": np.ones_like(omega),
    }
    energy = float(torque @ torque) if torque.size else 0.0
    # The fit has already used the shapes of its free terms: compare the unexplained
    # torque with the part of each other shape that they cannot make.
    used = [shapes[TERM_FEATURE[term]] for term in fit.terms if term in TERM_FEATURE]
    basis = np.linalg.qr(np.column_stack(used))[0] if used and torque.size else None
    r2, sign = {}, {}
    for name, shape in shapes.items():
        if basis is not None and not any(TERM_FEATURE.get(term) == name for term in fit.terms):
            shape = shape - basis @ (basis.T @ shape)
        norm = float(shape @ shape)
        if energy <= 0.0 or norm <= 0.0:
            r2[name], sign[name] = 0.0, 0.0
            continue
        projection = float(torque @ shape)
        r2[name] = projection**2 / (energy * norm)
        sign[name] = math.copysign(1.0, projection)
    thirds = [float(np.sqrt(np.mean(part**2))) for part in np.array_split(r, 3) if part.size]
    centre = float(np.median(fit.measured))
    swings = [
        float(np.sqrt(np.mean((part - centre) ** 2))) for part in np.array_split(fit.measured, 3) if part.size
    ]
    relative = [third / swing if swing > 0 else math.inf for third, swing in zip(thirds, swings)]
    ratio = None
    if omega.size:
        speed = np.abs(omega)
        low = speed < 0.15 * speed.max()
        if low.sum() > 10 and (~low).sum() > 10:
            high_rms = float(np.sqrt(np.mean(torque[~low] ** 2)))
            ratio = float(np.sqrt(np.mean(torque[low] ** 2)) / high_rms) if high_rms > 0 else None
    drift = _phase_drift(fit.t, fit.measured, fit.simulated)
    where = Where(
        sigma=fit.sigma,
        noise_floor=noise,
        envelope_record=env_record,
        envelope_model=env_model,
        feature_r2=r2,
        feature_sign=sign,
        residual_mean=float(np.mean(r)),
        residual_by_third=thirds,
        relative_by_third=relative,
        torque_low_high_ratio=ratio,
        phase_drift=drift,
        sentences=[],
        torque_t=torque_t,
        torque=torque,
    )
    where.sentences = _sentences(where, fit)
    return where


LAW_SLOPES = (("Coulomb friction", 0.0), ("viscous friction", 1.0), ("quadratic drag", 2.0), ("cubic friction", 3.0))
"""The log-log decrement slope of each friction law alone (dA/dt against A)."""

PURE_SLOPE_TOLERANCE = 0.2
"""A slope this close to a law's is called that law's mark; between two, a mix of both."""

SAME_SHAPE_TOLERANCE = 0.05
"""Record and model slopes this close: the envelope shows nothing the model lacks."""


def _slope_words(slope: float) -> str:
    for name, value in LAW_SLOPES:
        if abs(slope - value) < PURE_SLOPE_TOLERANCE:
            return f"near the {value:g} of {name} alone"
    below = max((v for v in LAW_SLOPES if v[1] < slope), key=lambda v: v[1], default=LAW_SLOPES[0])
    above = min((v for v in LAW_SLOPES if v[1] > slope), key=lambda v: v[1], default=LAW_SLOPES[-1])
    return f"between the {below[1]:g} of {below[0]} and the {above[1]:g} of {above[0]}: both at work"


def _law_sentence(env: Envelope, who: str) -> str | None:
    if env.best_law is None:
        if env.times.size:
            return (
                f"{who} envelope has too few cycles above the noise to fit a decrement law: the envelope "
                "test is inconclusive on this record."
            )
        return None
    a, t = env.amplitudes, env.times
    cycles = max((t[-1] - t[0]) / (2.0 * float(np.median(np.diff(t)))), 1e-9)
    if env.best_law == "linear":
        detail = f"by a nearly constant {abs(a[0] - a[-1]) / cycles:.3g} rad per cycle"
    elif env.best_law == "exponential":
        detail = f"by a nearly constant {100 * (1 - (a[-1] / a[0]) ** (1 / cycles)):.3g}% per cycle"
    else:
        detail = "ever more slowly: 1/amplitude grows linearly in time"
    if env.log_slope is not None:
        return f"{who} amplitude falls {detail} (log-log decrement slope {env.log_slope:.2f}, {_slope_words(env.log_slope)})."
    fits = sorted(v for v in (env.laws or {}).values() if math.isfinite(v))
    if len(fits) >= 2 and fits[-1] - fits[0] < 0.02:
        shown = ", ".join(f"{name} {value:.3f}" for name, value in (env.laws or {}).items() if math.isfinite(value))
        return (
            f"{who} amplitude falls {detail}; over so small a decay every decrement law fits alike "
            f"(R^2 {shown}): the envelope test is inconclusive on this record."
        )
    article = "an" if env.best_law[0] in "aeiou" else "a"
    return (
        f"{who} amplitude falls {detail} (best fitted by {article} {env.best_law} envelope, the mark of "
        f"{LAW_EFFECT[env.best_law]}; too little decay to measure the decrement slope)."
    )


def envelope_pointer(w: "Where") -> str | None:
    """What the envelopes point to: "dry" (the record decays more like Coulomb friction
    than the model: slope lower), "drag" (more like drag: higher), or None (same shape,
    or not measurable)."""
    record, model = w.envelope_record.log_slope, w.envelope_model.log_slope
    if record is None or model is None or abs(record - model) <= SAME_SHAPE_TOLERANCE:
        return None
    return "dry" if record < model else "drag"


POINTER_EFFECTS = {"dry": ("coulomb", "stribeck"), "drag": ("quadratic_drag", "cubic")}
FEATURE_EFFECTS = {
    "sgn w": ("coulomb", "stribeck"),
    "w|w|": ("quadratic_drag", "stribeck"),
    "w^3": ("cubic", "quadratic_drag"),
    "sin theta": ("natural_frequency",),
    "cos theta": ("angle_offset", "torque_bias"),
    "constant": ("torque_bias", "angle_offset"),
}


def reconcile(w: "Where", effect: str) -> str | None:
    """A sentence when the hints of ``w`` (the envelopes' shapes, the unexplained torque's
    best feature) point to another effect than the one the fits named, so that the words
    agree with the verdict; None when they agree or point nowhere."""
    hints = []
    pointer = envelope_pointer(w)
    if pointer is not None and effect not in POINTER_EFFECTS[pointer]:
        hints.append("the envelope" + (" (more Coulomb-like than the model)" if pointer == "dry" else " (more drag-like than the model)"))
    ranked = sorted(w.feature_r2.items(), key=lambda kv: -kv[1])
    if ranked and ranked[0][1] > 0.05 and effect not in FEATURE_EFFECTS.get(ranked[0][0], (effect,)):
        hints.append(f"the unexplained torque ({ranked[0][0]})")
    if not hints:
        return None
    return (
        f"These hints ({' and '.join(hints)}) do not single out {effect}; they look at one feature "
        f"at a time, while the fits of every candidate compare the whole motion, and name {effect}."
    )


def _envelope_comparison(w: "Where") -> str | None:
    record, model = w.envelope_record.log_slope, w.envelope_model.log_slope
    if record is None or model is None:
        return None
    pointer = envelope_pointer(w)
    if pointer is None:
        return (
            f"The model's envelope has the record's shape (decrement slope {model:.2f} against {record:.2f}): "
            "the decay does not show what is missing."
        )
    like = "Coulomb friction (slope 0)" if pointer == "dry" else "drag growing faster than speed (slope 2 or more)"
    return f"The record decays more like {like} than the model does: decrement slope {record:.2f} against the model's {model:.2f}."


def _sentences(w: Where, fit: FitResult) -> list[str]:
    out = []
    excess = w.sigma / w.noise_floor if w.noise_floor > 0 else math.inf
    if excess < 1.1 and fit.ljung_box_p > 0.01:
        out.append(
            f"The residual ({w.sigma:.3g} rad rms) is at the noise floor ({w.noise_floor:.3g} rad) and "
            "looks like white noise: nothing systematic is left."
        )
        return out
    out.append(
        f"The residual is {w.sigma:.3g} rad rms, {excess:.3g} times the noise floor ({w.noise_floor:.3g} rad)"
        + (", and it is not white noise." if fit.ljung_box_p < 0.01 else ".")
    )
    record = _law_sentence(w.envelope_record, "The recorded")
    if record:
        out.append(record)
    comparison = _envelope_comparison(w)
    if comparison:
        out.append(comparison)
    elif w.envelope_model.best_law and w.envelope_record.best_law and (
        w.envelope_model.best_law != w.envelope_record.best_law
    ):
        out.append(
            f"The model's envelope has the wrong shape: it is {w.envelope_model.best_law}, "
            f"the record's {w.envelope_record.best_law}."
        )
    if w.phase_drift is not None:
        longer = "longer" if w.phase_drift > 0 else "shorter"
        out.append(
            f"The phase drifts steadily: the recorded period is {100 * abs(w.phase_drift):.2g}% {longer} "
            "than the model's."
        )
    if abs(w.residual_mean) > 0.3 * w.sigma and abs(w.residual_mean) > 2 * w.noise_floor / math.sqrt(
        max(fit.n_effective, 1.0)
    ):
        out.append(f"The residual has a constant part of {w.residual_mean:.3g} rad.")
    thirds = w.residual_by_third
    if len(thirds) == 3 and thirds[0] > 0:
        if thirds[2] > 2 * thirds[0]:
            out.append(
                f"The disagreement grows with time: {thirds[2]:.3g} rad rms in the last third against "
                f"{thirds[0]:.3g} in the first."
            )
        elif thirds[0] > 2 * thirds[2]:
            out.append(
                f"The disagreement is largest early, in the big swings: {thirds[0]:.3g} rad rms in the first "
                f"third against {thirds[2]:.3g} in the last."
            )
        rel = w.relative_by_third
        if thirds[2] <= 2 * thirds[0] and rel[2] > 3 * rel[0] and rel[2] > 0.01:
            out.append(
                f"Relative to the swing it grows as the amplitude decays ({100 * rel[0]:.2g}% of the swing's "
                f"rms in the first third, {100 * rel[2]:.2g}% in the last): what is missing matters most in "
                "small, slow swings."
            )
    swing = float(np.sqrt(np.mean((fit.measured - np.median(fit.measured)) ** 2)))
    if not fit.sigma < TRACKING_FRACTION * swing:
        out.append(
            "The model does not follow the record closely enough (residual over "
            f"{100 * TRACKING_FRACTION:.0f}% of the swing) to read the unexplained torque sample by sample."
        )
        return out
    if w.torque_low_high_ratio is not None and w.torque_low_high_ratio > 1.5:
        out.append(
            f"The unexplained torque concentrates near zero velocity ({w.torque_low_high_ratio:.2g} times "
            "its rms at high speed)."
        )
    ranked = sorted(w.feature_r2.items(), key=lambda kv: -kv[1])
    best, value = ranked[0]
    if value > 0.05:
        direction = ""
        if best in ("w", "sgn w", "w|w|", "w^3"):
            direction = " opposing the motion" if w.feature_sign[best] < 0 else " pushing with the motion"
        others = ", ".join(f"{n} {v:.2f}" for n, v in ranked[1:3])
        strength = "best" if value > 0.3 else "weakly but best"
        out.append(
            f"The unexplained torque lines up {strength} with {best} (R^2 {value:.2f}; then {others})"
            f"{direction}: {FEATURE_MEANING[best]}."
        )
    return out
