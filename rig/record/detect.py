"""Release and decay detection for free-vibration recordings: pure state machines.

Both are fed one telemetry sample at a time (device time in us, angle in rad wrapped to
(-pi, pi] by `wrap_angle`), as `firmware_protocol`'s decoder is fed bytes, and touch no
rig, clock or file, so they are tested on synthetic angle traces.

`ReleaseDetector`: the bar is *lifted* when it is farther than ``lift_threshold_rad``
from hanging, *held* when it then moves less than ``release_drop_rad / 2`` over
``still_window_s``, and *released* when it falls back towards hanging by more than
``release_drop_rad`` from the held angle within ``still_window_s`` (a hand lowering it
is slower: a bar released at 0.1 rad drops that far in about 0.12 s). The release
instant is refined back to the last sample at the held level, within four noise
standard deviations (measured over the still window as sample-to-sample differences, so
a slow drift of the hand does not count) or two encoder steps.

`DecayDetector`: the amplitude (half the peak-to-peak angle over the last
``window_n`` samples) has decayed below ``threshold_rad`` once ``window_s`` have passed
since the release, or the time limit is reached.

Failure modes: none; NaN angles never count as lifted or released.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class RecordingEnd(StrEnum):
    """Why a recording ended (the summary's ``ended``)."""

    DECAYED = "decayed"  # the swing decayed into the noise
    DURATION = "duration"  # --duration after the release
    MAX_DURATION = "max_duration"  # the config's max_duration_s
    STEPS_DONE = "steps_done"  # every drive step ran
    INTERRUPTED = "interrupted"  # Ctrl-C or SIGTERM (the file is complete)
    CONNECTION_LOST = "connection_lost"  # the rig was lost (the file so far is complete)
    SAFETY_STOP = "safety_stop"  # the travel margin or a device fault stopped the drive steps
    ERROR = "error"  # anything else (the log is closed as far as it can be)


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` in (-pi, pi]: an encoder that counted a full turn still reads 0 hanging."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True)
class Lifted:
    """The bar left the hanging band at sample ``index``."""

    index: int
    device_time_us: int
    angle_rad: float


@dataclass(frozen=True)
class Release:
    """The release: sample ``index`` is the last one at the held level.

    noise_rad: the angle noise measured while held. detected_after_s: device time from
    the release to the sample that triggered the detection.
    """

    index: int
    device_time_us: int
    angle_rad: float
    held_angle_rad: float
    noise_rad: float
    detected_after_s: float


class ReleaseDetector:
    """Finds the release in a stream of samples (see the module docstring).

    ``first_index`` is the index of the first sample fed, so that the indices reported
    match the caller's own sample list. `feed` returns a `Lifted` or a `Release` when one
    happens, else None; after a `Release` it returns None.
    """

    def __init__(
        self,
        *,
        rate_hz: float,
        radians_per_count: float,
        lift_threshold_rad: float,
        still_window_s: float,
        release_drop_rad: float,
        first_index: int = 0,
    ):
        self.lift_threshold_rad = lift_threshold_rad
        self.still_window_s = still_window_s
        self.release_drop_rad = release_drop_rad
        self.radians_per_count = radians_per_count
        self.still_n = max(int(still_window_s * rate_hz), 3)
        self._window_us = still_window_s * 1e6
        self._index = first_index
        self._recent: collections.deque[float] = collections.deque(maxlen=self.still_n)
        self._history: collections.deque[tuple[int, int, float]] = collections.deque()  # (index, time_us, angle)
        self._lifted_at: int | None = None
        self.held_angle_rad: float | None = None
        self.held_since_us = 0
        self._held_from = 0
        self._noise_rad = radians_per_count
        self.release: Release | None = None

    def feed(self, device_time_us: int, angle_rad: float) -> Lifted | Release | None:
        """One sample; the event it completes, if any."""
        if self.release is not None:
            return None
        j = self._index
        self._index += 1
        self._recent.append(angle_rad)
        history = self._history
        history.append((j, device_time_us, angle_rad))
        while len(history) >= 2 and history[1][1] < device_time_us - self._window_us:
            history.popleft()
        held = self.held_angle_rad
        if held is None:
            if not abs(angle_rad) > self.lift_threshold_rad:
                self._lifted_at = None
                return None
            event = None
            if self._lifted_at is None:
                self._lifted_at = j
                event = Lifted(j, device_time_us, angle_rad)
            if j - self._lifted_at + 1 >= self.still_n:
                window = self._recent
                if max(window) - min(window) < self.release_drop_rad / 2:
                    self._hold(window, device_time_us, j - self.still_n + 1)
            return event
        if abs(angle_rad - held) <= self.release_drop_rad:
            return None
        if abs(angle_rad) < abs(held):
            release = self._released(j, device_time_us)
            if release is not None:
                self.release = release
                return release
        self.held_angle_rad = None  # lifted further, or lowered by hand: wait until it is held still again
        self._lifted_at = j
        return None

    def _hold(self, window, device_time_us: int, held_from: int) -> None:
        values = np.asarray(window)
        self.held_angle_rad = float(np.median(values))
        self.held_since_us = device_time_us
        self._held_from = held_from
        rpc = self.radians_per_count
        noise = float(np.std(np.diff(values)) / math.sqrt(2.0)) if values.size > 3 else rpc
        self._noise_rad = max(noise, rpc / math.sqrt(12.0))

    def _released(self, trigger: int, trigger_us: int) -> Release | None:
        """Walk back from the trigger to the last sample at the held level; None when that
        is longer ago than the still window (a hand lowering the bar, not gravity)."""
        held = self.held_angle_rad
        tolerance = max(4.0 * self._noise_rad, 2.0 * self.radians_per_count)
        history = self._history
        position = len(history) - 1
        while history[position][0] > self._held_from:
            if position == 0:
                return None  # walked past the kept history: further back than the still window
            if not abs(history[position - 1][2] - held) > tolerance:
                break
            position -= 1
        index, time_us, angle = history[position]
        detected_after_s = (trigger_us - time_us) * 1e-6
        if detected_after_s > self.still_window_s:
            return None
        return Release(index, time_us, angle, held, self._noise_rad, detected_after_s)


class DecayDetector:
    """Says when a free vibration has ended (see the module docstring).

    Feed the samples from the release on; `check` after each batch returns
    `RecordingEnd.DECAYED`, ``limit_reason`` once the last sample reaches ``start_us + limit_s``, or None.
    """

    def __init__(self, *, start_us: int, limit_s: float, limit_reason: RecordingEnd, window_s: float, window_n: int, threshold_rad: float):
        self.start_us = start_us
        self.end_us = start_us + round(limit_s * 1e6)
        self.limit_reason = limit_reason
        self.window_us = round(window_s * 1e6)
        self.threshold_rad = threshold_rad
        self._window: collections.deque[float] = collections.deque(maxlen=max(int(window_n), 2))
        self.last_us = start_us

    def feed(self, device_time_us: int, angle_rad: float) -> None:
        self._window.append(angle_rad)
        self.last_us = device_time_us

    @property
    def amplitude_rad(self) -> float:
        """Half the peak-to-peak angle over the window, rad (0 before any sample)."""
        window = self._window
        return (max(window) - min(window)) / 2.0 if window else 0.0

    def check(self) -> RecordingEnd | None:
        if self.last_us >= self.end_us:
            return self.limit_reason
        if self.last_us - self.start_us >= self.window_us and self.amplitude_rad < self.threshold_rad:
            return RecordingEnd.DECAYED
        return None
