"""The recorder's release and decay detectors on synthetic angle traces (no rig)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.record.detect import DecayDetector, Lifted, Release, ReleaseDetector, wrap_angle

RATE = 1000.0
RPC = 2 * math.pi / 16384


def detector(**changes) -> ReleaseDetector:
    options = dict(rate_hz=RATE, radians_per_count=RPC, lift_threshold_rad=0.1, still_window_s=0.2, release_drop_rad=0.02)
    options.update(changes)
    return ReleaseDetector(**options)


def feed(det: ReleaseDetector, angles, start_index: int = 0):
    events = []
    for i, a in enumerate(angles, start=start_index):
        found = det.feed(int(i * 1e6 / RATE), float(a))
        if found is not None:
            events.append(found)
    return events


def free_fall(theta0: float, seconds: float, k: float = 29.43) -> np.ndarray:
    """A frictionless pendulum released from rest at theta0 (small-step Euler is plenty here)."""
    n = int(seconds * RATE)
    theta, omega, out = theta0, 0.0, np.empty(n)
    dt = 1.0 / RATE
    for i in range(n):
        out[i] = theta
        omega -= k * math.sin(theta) * dt
        theta += omega * dt
    return out


def test_lift_hold_and_let_go_is_found_at_the_last_held_sample():
    rng = np.random.default_rng(1)
    hanging = rng.normal(0.0, 2e-4, 300)
    lifting = np.linspace(0.0, 1.0, 400)
    held = 1.0 + rng.normal(0.0, 2e-4, 600)
    fall = free_fall(1.0, 0.5)
    trace = np.concatenate([hanging, lifting, held, fall])
    events = feed(detector(), trace)
    assert isinstance(events[0], Lifted)
    release = events[-1]
    assert isinstance(release, Release)
    release_index = 300 + 400 + 600
    # the last sample within the tolerance (4 noise sd, here about 1e-3 rad) of the held
    # level: from rest at 1 rad the bar falls that far in about 10 ms
    assert release_index <= release.index <= release_index + 12
    assert release.held_angle_rad == pytest.approx(1.0, abs=1e-3)
    assert 1.5e-4 < release.noise_rad < 4e-4  # measured over the still window (its start may catch the end of the lift)
    assert 0.0 < release.detected_after_s < 0.2
    assert det_after_release_is_quiet(trace)


def det_after_release_is_quiet(trace) -> bool:
    det = detector()
    feed(det, trace)
    return det.feed(10**9, 0.5) is None  # nothing more after the release


def test_indices_count_from_first_index():
    trace = np.concatenate([np.full(300, 0.8), free_fall(0.8, 0.4)])
    events = feed(detector(first_index=5000), trace, start_index=0)
    assert isinstance(events[-1], Release) and 5300 <= events[-1].index <= 5300 + 12


def test_a_hand_lowering_the_bar_is_not_a_release():
    held = np.full(400, 0.6)
    lowered = 0.6 - 0.08 * np.arange(3000) / RATE  # 0.08 rad/s: far slower than gravity
    events = feed(detector(), np.concatenate([held, lowered]))
    assert not any(isinstance(e, Release) for e in events)


def test_lifting_further_then_holding_again_uses_the_new_hold():
    first = np.full(400, 0.5)
    up = np.linspace(0.5, 1.2, 200)
    second = np.full(400, 1.2)
    fall = free_fall(1.2, 0.4)
    events = feed(detector(), np.concatenate([first, up, second, fall]))
    release = events[-1]
    assert isinstance(release, Release) and release.held_angle_rad == pytest.approx(1.2, abs=1e-6)


def test_a_bar_at_rest_or_below_the_lift_threshold_never_counts():
    rng = np.random.default_rng(2)
    assert feed(detector(), rng.normal(0.0, 1e-3, 5000)) == []
    assert feed(detector(), np.full(3000, 0.09)) == []  # held, but not lifted far enough


def test_nan_angles_are_ignored():
    trace = np.concatenate([np.full(50, math.nan), np.full(400, 0.7), free_fall(0.7, 0.3)])
    events = feed(detector(), trace)
    assert isinstance(events[-1], Release)


def test_negative_side_release_is_found_too():
    trace = np.concatenate([np.full(400, -0.9), free_fall(-0.9, 0.4)])
    release = feed(detector(), trace)[-1]
    assert isinstance(release, Release) and release.held_angle_rad == pytest.approx(-0.9)


def test_wrap_angle_maps_turns_to_the_hanging_frame():
    assert wrap_angle(2 * math.pi + 0.1) == pytest.approx(0.1)
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(math.pi) == math.pi


def decay(**changes) -> DecayDetector:
    options = dict(start_us=0, limit_s=10.0, limit_reason="duration", window_s=2.0, window_n=2000, threshold_rad=0.01)
    options.update(changes)
    return DecayDetector(**options)


def test_decay_ends_when_the_amplitude_falls_below_the_threshold_after_the_window():
    det = decay()
    t = np.arange(0, 10.0, 1e-3)
    amplitude = 0.3 * np.exp(-t)  # 0.01 reached at t = 3.4 s
    angle = amplitude * np.cos(2 * math.pi * t)
    ended_at = None
    for i in range(0, t.size, 20):  # checked once per 20-sample batch, as the recorder does
        for j in range(i, min(i + 20, t.size)):
            det.feed(int(t[j] * 1e6), float(angle[j]))
        if det.check() is not None:
            ended_at = t[min(i + 19, t.size - 1)]
            break
    assert det.check() == "decayed"
    assert 3.4 < ended_at < 5.5  # the 2 s window must lie below the threshold


def test_decay_never_ends_before_the_first_window():
    det = decay()
    for j in range(1000):
        det.feed(j * 1000, 0.0)  # already still, but only 1 s of window
    assert det.check() is None
    det.feed(2_000_000, 0.0)
    assert det.check() == "decayed"


def test_the_time_limit_ends_a_swing_that_never_decays():
    det = decay(limit_s=1.0, limit_reason="max_duration")
    for j in range(1001):
        det.feed(j * 1000, 0.5 * math.sin(j * 0.01))
    assert det.check() == "max_duration"
