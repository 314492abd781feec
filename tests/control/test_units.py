"""The estimator, the supervisor's rules and the telemetry-rate choice, on made-up samples."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.messages import Fault, Status
from rig.control.config import BalanceConfig, SupervisorConfig
from rig.control.estimator import DifferenceEstimator, upright_angle
from rig.control.loop import choose_telemetry_rate
from rig.control.supervisor import StopReason, Supervisor
from rig.errors import ConfigError, UsageError
from rig.interface import Sample


def sample(t_us, angle=math.pi, x=0.0, faults=Fault.NONE):
    return Sample(t_us, angle, x, 0.0, 0.0, Status.SIMULATED, faults, t_us * 1e-6, 0)


def test_upright_angle_wraps_and_flips():
    assert upright_angle(math.pi) == 0.0
    assert upright_angle(math.pi + 0.1) == pytest.approx(0.1)
    assert upright_angle(3 * math.pi - 0.1) == pytest.approx(-0.1)  # a turn later, same place
    assert upright_angle(math.pi + 0.1, -1.0) == pytest.approx(-0.1)
    assert abs(upright_angle(0.0)) == pytest.approx(math.pi)  # hanging is as far as it gets


def test_estimator_follows_a_ramp_and_ignores_repeated_samples():
    est = DifferenceEstimator(velocity_filter_hz=40.0)
    rate = 0.5  # rad/s
    for k in range(200):
        t_us = 1000 * k
        assert est.update(t_us, math.pi + rate * k * 1e-3, 0.001 * k, None)
        assert not est.update(t_us, math.pi + 5.0, 5.0, None)  # the same sample again: ignored
    assert est.alpha_dot == pytest.approx(rate, rel=1e-3)
    assert est.x_dot == pytest.approx(1.0, rel=1e-3)
    assert est.alpha == pytest.approx(rate * 0.199)


def test_estimator_divides_a_gap_by_its_true_length():
    est = DifferenceEstimator(velocity_filter_hz=1e6)  # no filtering to speak of
    est.update(0, math.pi, 0.0, 0.0)
    est.update(5000, math.pi + 0.005, 0.0, 0.0)  # four samples lost
    assert est.alpha_dot == pytest.approx(1.0, rel=1e-3)


def _supervisor(**changes):
    return Supervisor(SupervisorConfig(**changes), rate_hz=1000.0, travel_min_m=-0.4, travel_max_m=0.4, travel_margin_m=0.05)


def test_supervisor_names_each_stop():
    assert _supervisor().check(sample(1, x=0.36), None, 0.0, True).reason == StopReason.TRAVEL_LIMIT
    assert _supervisor().check(sample(1, faults=Fault.TRAVEL_LIMIT), None, 0.0, True).reason == StopReason.TRAVEL_LIMIT
    assert _supervisor().check(sample(1, faults=Fault.WATCHDOG), None, 0.0, True).reason == StopReason.DEVICE_FAULT
    assert _supervisor().check(sample(1), "read failed", 0.0, True).reason == StopReason.LINK_LOST
    assert _supervisor().check(sample(1), None, 0.6, True).reason == StopReason.ANGLE_LIMIT
    assert _supervisor().check(sample(1), None, 0.6, False) is None  # not engaged: no fall yet
    sup = _supervisor()
    sup.request_stop("interrupted", "stopped by Ctrl-C")
    assert sup.check(sample(1), None, 0.0, True).reason == "interrupted"


def test_supervisor_counts_stale_ticks():
    sup = _supervisor(stale_ticks=3)
    assert sup.check(sample(1), None, 0.0, True) is None
    assert sup.check(sample(1), None, 0.0, True) is None
    assert sup.check(sample(1), None, 0.0, True) is None
    assert sup.check(sample(1), None, 0.0, True).reason == StopReason.STALE_TELEMETRY
    sup = _supervisor(stale_ticks=3)
    for k in range(10):  # fresh samples every tick: never stale
        assert sup.check(sample(k + 1), None, 0.0, True) is None


def test_supervisor_frozen_encoder_needs_the_cart_to_move():
    still = _supervisor(frozen_encoder_s=0.05, frozen_encoder_travel_m=0.003)
    for k in range(200):  # the angle frozen but the cart at rest: a pendulum at rest
        assert still.check(sample(1000 * (k + 1), angle=3.0, x=0.0), None, 0.0, True) is None
    moving = _supervisor(frozen_encoder_s=0.05, frozen_encoder_travel_m=0.003)
    stops = [moving.check(sample(1000 * (k + 1), angle=3.0, x=1e-4 * k), None, 0.0, True) for k in range(100)]
    reasons = [s.reason for s in stops if s is not None]
    assert reasons and reasons[0] == StopReason.ENCODER_FROZEN


def test_choose_telemetry_rate():
    assert choose_telemetry_rate((100, 200, 500, 1000), 1000.0, None) == 1000
    assert choose_telemetry_rate((100, 200, 500, 1000), 300.0, None) == 500
    assert choose_telemetry_rate((100, 200, 500, 1000), 300.0, 1000) == 1000
    with pytest.raises(UsageError, match="below the loop rate"):
        choose_telemetry_rate((100, 200), 500.0, None)
    with pytest.raises(UsageError, match="not offered"):
        choose_telemetry_rate((100, 200), 200.0, 300)


def test_config_rejects_nonsense(tmp_path):
    from rig.control.config import load_balance_config

    path = tmp_path / "b.yaml"
    path.write_text("catch_angle_rad: 0.6\nsupervisor:\n  angle_limit_rad: 0.5\n")
    with pytest.raises(ConfigError, match="catch_angle_rad"):
        load_balance_config(path)
    path.write_text("design:\n  q: [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="4 weights"):
        load_balance_config(path)
    assert load_balance_config(None) == BalanceConfig()  # the shipped YAML mirrors the defaults


def test_realtime_session_asks_notes_and_restores():
    import gc
    import os

    from rig.control.config import RealtimeConfig
    from rig.control.realtime import RealtimeSession

    policy = os.sched_getscheduler(0)
    was_enabled = gc.isenabled()
    with RealtimeSession(RealtimeConfig(fifo_priority=10, lock_memory=False)) as session:
        assert not gc.isenabled()
        if session.fifo:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        else:
            assert any("SCHED_FIFO refused" in note for note in session.notes)
    assert os.sched_getscheduler(0) == policy
    assert gc.isenabled() == was_enabled
    with RealtimeSession(RealtimeConfig(fifo_priority=0, lock_memory=False)) as session:
        assert os.sched_getscheduler(0) == policy
    assert any("SCHED_FIFO not requested" in note for note in session.notes)
