"""Finding the free-vibration window in a recording: where the bar was let go, and where
its motion has died into the noise.

Rules (`find_window`):

1. Rest is where the angle's standard deviation over 0.1 s stays within 2.5 noise levels
   (or 0.6 encoder steps) for at least 0.4 of a period; shorter "rests" between motion
   are the slow turning points of small swings. The free vibration is the stretch of
   motion between rests with the most angle travelled.
2. Its start: if a rest away from an equilibrium precedes it (the bar was held and let
   go), the end of that rest. If the rest was hanging (at 0) the bar was lifted by hand
   first, so the start is the last turning point (velocity zero) with a sizeable angle
   before the bar first swings through 0. If it rested upright (+-pi) it falls slowly at
   first, which makes the initial state ill-conditioned, so the start is the first
   sizeable turning point. If the file starts in motion: the start of the file, unless
   the energy 0.5 w^2 + k (1 - cos theta) (k from the period, an underestimate at large
   angles) rises by over 1% up to the turning point before the first swing, i.e. a hand
   was still moving the bar; then that turning point.
   After hand motion (either case above) the hand may still brake the bar past the
   turning point: the motion one to four periods later is fitted and traced back to the
   start with the plant run backwards in time; if it misses the record by over 15 fit
   sigmas, the start moves on to where the gap has shrunk to 3 (`_hand_let_go`).
3. Its end: the last moment the peak-to-peak angle over one period (2 sqrt 2 times its
   standard deviation) exceeds max(8 noise levels, 3 encoder steps), or, when the bar
   sticks, the start of the final rest plus a short margin; else the end of the file.

Failure modes: `DataError` naming the recording when no motion stands out of the noise
or the window found is shorter than a few periods' worth of samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.errors import DataError
from rig.identify.stats import crossing_period, rolling_std, savgol
from rig.records import Record

REST_WINDOW_S = 0.1
"""Length of the rolling window that decides rest, s."""

MIN_WINDOW_SAMPLES = 50


@dataclass(frozen=True)
class Window:
    """The free-vibration window: start_s, end_s (s), how each was found, noise level (rad)."""

    start_s: float
    end_s: float
    start_reason: str
    end_reason: str
    noise_rad: float
    quantum_rad: float


def encoder_step(theta: np.ndarray) -> float:
    """The encoder's quantisation step, rad, estimated from the smallest angle changes."""
    steps = np.abs(np.diff(theta))
    steps = steps[steps > 1e-12]
    if steps.size == 0:
        return 0.0
    return float(np.percentile(steps, 2))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs in ``mask``."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _noise_level(t: np.ndarray, theta: np.ndarray, rest: np.ndarray) -> float:
    """Angle noise, rad: the spread within rests, else the high-pass part of the motion."""
    spreads = []
    for a, b in _runs(rest):
        if b - a >= 5:
            piece = theta[a:b]
            spreads.append(float(np.std(piece - np.median(piece))))
    if spreads:
        return float(np.median(spreads))
    dt = float(np.median(np.diff(t)))
    window = max(5, int(round(0.02 / dt)) | 1)
    if window >= theta.shape[0]:
        return 0.0
    smooth = savgol(theta, window, 2)
    return float(1.4826 * np.median(np.abs(theta - smooth)))


def dominant_period(t: np.ndarray, theta: np.ndarray) -> float:
    """The dominant period, s, from zero crossings of the mean-free angle (the whole span
    when it crosses fewer than three times)."""
    period = crossing_period(t, theta)
    return float(t[-1] - t[0]) if period is None else period


def _wrap(angle: np.ndarray | float):
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


def _main_motion(record: Record, theta: np.ndarray, rest: np.ndarray) -> tuple[int, int]:
    """(start, stop) of the motion run (between rests) with the most angle travelled."""
    motion_runs = _runs(~rest)
    if not motion_runs:
        raise DataError(f"{record.source}: no free vibration found: the angle never leaves the noise")
    travel = [float(np.abs(np.diff(theta[a:b])).sum()) if b - a > 1 else 0.0 for a, b in motion_runs]
    return motion_runs[int(np.argmax(travel))]


def find_window(record: Record) -> Window:
    """The free-vibration window of ``record`` by the rules of the module docstring."""
    t, theta = record.t, record.theta
    n = t.shape[0]
    dt = float(np.median(np.diff(t)))
    quantum = encoder_step(theta)
    width = max(5, int(round(REST_WINDOW_S / dt)))
    # A first noise guess from the whole record, refined once the rests are known.
    noise = _noise_level(t, theta, np.zeros(n, dtype=bool))
    threshold_rest = max(2.5 * noise, 0.6 * quantum, 1e-7)
    rest = rolling_std(theta, width) <= threshold_rest
    noise = _noise_level(t, theta, rest)
    threshold_rest = max(2.5 * noise, 0.6 * quantum, 1e-7)
    a, b = _main_motion(record, theta, rolling_std(theta, width) <= threshold_rest)
    rest = rolling_std(theta, width) <= threshold_rest
    # Slow turning points of small swings look like short rests: a rest shorter than 0.4
    # of a period between two stretches of motion is motion.
    shortest_rest = int(round(0.4 * dominant_period(t[a:b], theta[a:b]) / dt))
    for r0, r1 in _runs(rest):
        if r0 > 0 and r1 < n and r1 - r0 < shortest_rest:
            rest[r0:r1] = False
    a, b = _main_motion(record, theta, rest)
    if a > 0:
        # The centred window ends the rest early: walk on to the last sample at rest.
        rest_start = max((r for r, s in _runs(rest) if s <= a), default=0)
        rest_angle = float(np.median(theta[max(rest_start, a - width) : a]))
        tolerance = max(4.5 * noise, 1.5 * quantum)
        i = max(rest_start, a - width // 2)
        while i < b - 1 and abs(theta[i + 1] - rest_angle) <= tolerance:
            i += 1
        a = i
    seg_t, seg_theta = t[a:b], theta[a:b]
    if b - a < MIN_WINDOW_SAMPLES:
        raise DataError(
            f"{record.source}: the motion lasts only {b - a} samples ({t[b - 1] - t[a]:.3g} s): too short to identify"
        )
    period = dominant_period(seg_t, seg_theta)
    k_guess = (2 * math.pi / period) ** 2 if period > 0 else 1.0
    smooth_window = max(5, min(int(round(period / 20 / dt)) | 1, ((b - a) // 2) * 2 - 1))
    omega = savgol(seg_theta, smooth_window, 2, deriv=1, delta=dt)
    amplitude = float(np.max(np.abs(_wrap(seg_theta))))

    def turning_point(from_index: int, last_before_swing: bool) -> int | None:
        """The first turning point with a sizeable angle after ``from_index``, or the last
        one before the bar first swings through the hanging position."""
        signs = np.signbit(omega[from_index:])
        changes = np.flatnonzero(np.diff(signs)) + from_index + 1
        sizeable = [int(i) for i in changes if abs(float(_wrap(seg_theta[i]))) > 0.3 * amplitude]
        if not sizeable:
            return None
        if not last_before_swing:
            return sizeable[0]
        side = np.signbit(_wrap(seg_theta[sizeable[0]:]))
        crossing = sizeable[0] + int(np.argmax(side != side[0]))
        before = [i for i in sizeable if i < crossing]
        return before[-1] if before else sizeable[0]

    start = 0
    if a > 0:
        rest_angle = float(theta[a])
        near_equilibrium = min(abs(float(_wrap(rest_angle))), math.pi - abs(float(_wrap(rest_angle))))
        if near_equilibrium < max(0.05, 5 * quantum, 0.05 * amplitude):
            upright = abs(float(_wrap(rest_angle))) > 0.5 * math.pi
            turn = turning_point(0, last_before_swing=not upright)
            start = turn if turn is not None else 0
            if upright:
                start_reason = "first turning point after a rest upright, as the slow fall from upright is ill-conditioned"
            else:
                start_reason = "last turning point before the first swing, after a lift by hand from rest"
        else:
            start_reason = "release after rest"
    else:
        start_reason = "start of the file, already in motion"
        turn = turning_point(0, last_before_swing=True)
        if turn is not None:
            energy = 0.5 * omega**2 + k_guess * (1.0 - np.cos(seg_theta))
            if energy[turn] > 1.01 * energy[0]:
                start = turn
                start_reason = "last turning point before the first swing, after hand motion that raised the energy"
    # The end: motion dies into noise, or the bar sticks.
    threshold_motion = max(8.0 * noise, 3.0 * quantum)
    # Peak-to-peak of a sinusoid is 2 sqrt(2) times its standard deviation over a period.
    span = 2.0 * math.sqrt(2.0) * rolling_std(seg_theta, max(3, int(round(period / dt))))
    moving = np.flatnonzero(span[start:] > threshold_motion) + start
    end = int(moving[-1]) + 1 if moving.size else b - a
    end = min(end, b - a)
    end_reason = "motion died into noise" if end < b - a else "end of the file"
    if b < n and end == b - a:
        margin = int(round(min(1.0, 0.1 * (seg_t[-1] - seg_t[start])) / dt))
        end = min(n - a, b - a + margin)
        end_reason = "the bar came to rest and stuck"
    i0, i1 = a + start, a + end - 1
    if "hand" in start_reason:
        moved = _hand_let_go(t, theta, i0, i1, noise, quantum)
        if moved is not None:
            i0, gap_rad = moved
            start_reason += (
                f"; then on to {t[i0]:.3g} s, where the swing follows free motion (the hand was still "
                f"on the bar: {gap_rad:.2g} rad from the free motion traced back)"
            )
    if i1 - i0 + 1 < MIN_WINDOW_SAMPLES:
        raise DataError(
            f"{record.source}: the free vibration found ({t[i0]:.3g} s to {t[i1]:.3g} s) is too short "
            "to identify; give --start/--end"
        )
    return Window(float(t[i0]), float(t[i1]), start_reason, end_reason, float(noise), float(quantum))


HAND_GROSS_SIGMAS = 15.0
"""A traced-back motion this many fit sigmas from the record means a hand on the bar."""
HAND_FADED_SIGMAS = 3.0
"""...and the window starts where the gap has shrunk to this many."""


def _hand_let_go(t, theta, i0: int, i1: int, noise: float, quantum: float) -> tuple[int, float] | None:
    """Where a hand that moved the bar up to sample ``i0`` actually let go of it.

    The window's start after hand motion is a turning point, but a hand may still hold
    or brake the bar for a while after it (rotary_free_swing_1: about 0.2 s). So: fit the
    motion one to four periods after the start (stiffness, viscous, Coulomb and cubic
    friction, by output error), trace that free motion back to the start with the
    plant run backwards in time (`plant.time_reversed`), and compare with the record.
    Free motion matches within a few fit sigmas all the way back (model error grows
    slowly: 4-8 sigma on the real recordings without a hand); a hand leaves a gap of
    tens of sigmas. Returns (the first sample after the last gross gap where the gap is
    back within `HAND_FADED_SIGMAS`, the largest gap in rad), or None when there is no
    gross gap or too little motion after the start to judge.
    """
    from rig import plant
    from rig.errors import RigError
    from rig.identify.fit import fit_output_error

    seg_t, seg_theta = t[i0 : i1 + 1], theta[i0 : i1 + 1]
    dt = float(np.median(np.diff(seg_t)))
    period = dominant_period(seg_t, seg_theta)
    if not period > 0:
        return None
    j_ref = int(round(period / dt))
    j_end = j_ref + int(round(3 * period / dt))
    if j_end > seg_t.shape[0] or j_ref < 5:
        return None
    try:
        fit = fit_output_error(
            seg_t[j_ref:j_end],
            seg_theta[j_ref:j_end],
            ["stiffness", "viscous", "coulomb", "cubic"],
            {"stiffness": (2 * math.pi / period) ** 2},
        )
    except RigError:
        return None
    theta_ref, omega_ref = fit.initial_states[0]
    back_t = np.ascontiguousarray(seg_t[j_ref] - seg_t[j_ref::-1])
    traced = plant.simulate_clamped(back_t, theta_ref, -omega_ref, plant.time_reversed(fit.params.vector()), 4)
    traced += fit.params.angle_offset_rad
    gap = np.abs(seg_theta[j_ref::-1] - traced)[::-1]  # forward in time, index 0 = the start
    scale = max(fit.sigma, noise, quantum)
    gross = np.flatnonzero(gap > HAND_GROSS_SIGMAS * scale)
    if gross.size == 0:
        return None
    faded = np.flatnonzero(gap[gross[-1] :] <= HAND_FADED_SIGMAS * scale)
    step = int(gross[-1] + (faded[0] if faded.size else 1))
    return i0 + min(step, j_ref), float(gap.max())
