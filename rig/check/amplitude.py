"""The amplitude range of a free vibration, and the part of another one that covers it.

A friction model fitted over one range of amplitudes is not the same model over another
when it misses something (a cubic law stands in for Coulomb friction only over the speeds
it saw), so a check compares over the baseline's range. The amplitude at a turning point
(`rig.diagnose.where.turning_points`) is half the swing to the next one; a window's range
runs from the amplitude of its first turning point to that of its last.

`matched_window` cuts a free vibration to a range: from the first turning point whose
amplitude is within `MATCH_TOLERANCE` of the range's highest or below it, to the last
one whose amplitude is still at least its lowest (within the tolerance).

Failure modes: `UsageError` when fewer than `MIN_TURNS` turning points fall within the
range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.diagnose.where import turning_points
from rig.errors import UsageError
from rig.identify.fit import smoothed_derivatives
from rig.records import Record

MATCH_TOLERANCE = 0.03
"""Relative slack on the baseline's amplitudes when matching (turning points are discrete)."""

MIN_TURNS = 6
"""The fewest turning points (three swings) a matched window may hold."""


@dataclass(frozen=True)
class AmplitudeRange:
    """Swing amplitudes from ``low`` to ``high``, rad."""

    low: float
    high: float


def swing_amplitudes(t: np.ndarray, measured: np.ndarray, noise_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(times s, amplitudes rad) at the turning points of the ``measured`` angle from
    hanging: half the swing from each turning point to the next (to the one before, at
    the last), so that an offset of the equilibrium or a decay within a few cycles cannot
    bias it."""
    theta, _w, _a = smoothed_derivatives(t, measured)
    turns = turning_points(t, measured, max(noise_rad, 1e-9))
    if turns.size < 2:
        return t[turns], np.zeros(turns.size)
    swings = 0.5 * np.abs(np.diff(theta[turns]))
    return t[turns], np.concatenate([swings, swings[-1:]])


def amplitude_range(t: np.ndarray, theta: np.ndarray, noise_rad: float) -> AmplitudeRange | None:
    """The range from the last turning point's amplitude to the first's (None: too few)."""
    _times, amplitudes = swing_amplitudes(t, theta, noise_rad)
    if amplitudes.size < 2:
        return None
    return AmplitudeRange(float(amplitudes[-1]), float(amplitudes[0]))


def common_range(a: AmplitudeRange, b: AmplitudeRange) -> AmplitudeRange | None:
    """The amplitudes both ranges hold (None: they do not overlap)."""
    low, high = max(a.low, b.low), min(a.high, b.high)
    return AmplitudeRange(low, high) if high > low else None


def covers(outer: AmplitudeRange, inner: AmplitudeRange) -> bool:
    """Whether ``outer`` holds ``inner``, within `MATCH_TOLERANCE`."""
    return outer.high >= inner.high * (1 - MATCH_TOLERANCE) and outer.low <= inner.low * (1 + MATCH_TOLERANCE)


def matched_window(record: Record, wanted: AmplitudeRange, noise_rad: float) -> tuple[float, float]:
    """(start s, end s) of the part of ``record`` (a free vibration) whose swings span
    ``wanted`` (see the module docstring)."""
    times, amplitudes = swing_amplitudes(record.t, record.theta, noise_rad)
    high, low = wanted.high * (1 + MATCH_TOLERANCE), wanted.low * (1 - MATCH_TOLERANCE)
    inside = np.flatnonzero((amplitudes <= high) & (amplitudes >= low))
    if inside.size < MIN_TURNS:
        raise UsageError(
            f"{record.source}: its swings ({_span(amplitudes)}) hold only {inside.size} turning points within the "
            f"amplitudes to compare ({wanted.low:.3g} to {wanted.high:.3g} rad), at least {MIN_TURNS} are needed: "
            "record it from the baseline's release angle, for as long"
        )
    first, last = int(inside[0]), int(inside[-1])
    start = float(times[first]) if first > 0 else float(record.t[0])
    end = float(times[last]) if last < amplitudes.size - 1 else float(record.t[-1])
    return start, end


def _span(amplitudes: np.ndarray) -> str:
    if amplitudes.size == 0:
        return "no turning points"
    return f"{amplitudes.min():.3g} to {amplitudes.max():.3g} rad"


__all__ = ["AmplitudeRange", "amplitude_range", "common_range", "covers", "matched_window", "swing_amplitudes"]
