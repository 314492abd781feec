"""The balance loop's state machine on its own: phases and their ends, tick by tick, from
made-up samples (no rig, no clock)."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.messages import Fault, Status
from rig.control.config import BalanceConfig
from rig.control.estimator import DifferenceEstimator
from rig.control.machine import BalanceMachine
from rig.control.supervisor import StopReason, Supervisor
from rig.control.swingup import Phase, SwingUpController, swing_up_plant
from rig.interface import Sample

PERIOD = 1e-3


def sample(i: int, theta: float, x: float = 0.0) -> Sample:
    return Sample(
        device_time_us=1000 * (i + 1), angle_rad=theta, cart_position_m=x, cart_velocity_m_s=0.0, commanded_velocity_m_s=0.0,
        status=Status(0), faults=Fault(0), received_s=i * PERIOD, sequence=i,
    )


def machine(swing: bool, duration_s: float = 1.0, **overrides):
    config = BalanceConfig(**overrides)
    supervisor = Supervisor(config.supervisor, rate_hz=1000.0, travel_min_m=-0.4, travel_max_m=0.4, travel_margin_m=0.05)
    plant = swing_up_plant(nominal=config.nominal_plant.parameters())
    controller = SwingUpController(plant, config.swing_up, x_ref_m=0.0, velocity_limit_m_s=1.0) if swing else None
    events = []
    m = BalanceMachine(
        config, supervisor=supervisor, estimator=DifferenceEstimator(config.velocity_filter_hz), gains=(1.0, 0.5, 20.0, 2.0, 0.0),
        x_ref_m=0.0, duration_s=duration_s, energy_params=plant.vector, swing=controller,
        events=lambda wake, kind, **fields: events.append((wake, kind, fields)),
    )
    m.start(0.0)
    return m, events


def run(m, thetas, start: int = 0):
    """Tick through the angles; the first stop, or None."""
    for i, theta in enumerate(thetas, start):
        stop = m.tick(i * PERIOD, sample(i, theta), None)
        if stop is not None:
            return stop
        m.sent(m.command)
    return None


def test_plain_balance_waits_with_zero_command_then_balances_at_the_catch_without_a_phase_event():
    m, events = machine(swing=False)
    assert run(m, [math.pi - 0.3] * 50) is None
    assert m.phase == Phase.WAITING and m.command == 0.0 and not m.engaged
    assert run(m, [math.pi - 0.1], start=50) is None
    assert m.phase == Phase.BALANCING and m.engaged and m.first_catch_t == pytest.approx(0.05)
    assert [kind for _, kind, _ in events] == ["catch"]
    assert m.command != 0.0  # the LQR's: alpha = -0.1 rad


def test_plain_balance_ends_after_the_duration_counted_from_the_catch():
    m, _ = machine(swing=False, duration_s=0.2)
    stop = run(m, [math.pi - 0.01] * 400)
    assert stop.reason == StopReason.DURATION and m.caught
    assert m.held_s(0.2 + PERIOD) == pytest.approx(0.2, abs=2 * PERIOD)


def test_a_wait_without_a_catch_times_out_as_not_caught():
    m, _ = machine(swing=False, catch_timeout_s=0.1)
    stop = run(m, [0.0] * 200)
    assert stop.reason == StopReason.NOT_CAUGHT and not m.caught


def test_a_fall_with_attempts_left_swings_up_again_and_the_last_one_stops():
    m, events = machine(swing=True, duration_s=5.0)
    near = [math.pi - 0.1] * 5  # energy within the catch window, rate 0
    assert run(m, near) is None and m.phase == Phase.CATCHING
    assert run(m, [math.pi - 0.6], start=5) is None  # beyond the 0.5 rad limit: a fall
    assert m.phase == Phase.SWINGING and m.attempts == 2
    assert events[-1][1] == "phase" and events[-1][2]["attempt"] == 2 and "beyond the limit" in events[-1][2]["because"]


def test_the_catching_phase_turns_into_balancing_after_catching_s():
    m, events = machine(swing=True, duration_s=5.0)
    assert run(m, [math.pi - 0.05] * 600) is None
    assert m.phase == Phase.BALANCING
    phases = [(fields["previous"], fields["phase"]) for _, kind, fields in events if kind == "phase"]
    assert phases == [(Phase.SWINGING, Phase.CATCHING), (Phase.CATCHING, Phase.BALANCING)]
    change = [wake for wake, kind, fields in events if kind == "phase"][-1]
    assert change - m.first_catch_t == pytest.approx(BalanceConfig().swing_up.catching_s, abs=PERIOD)


def test_ctrl_c_lets_the_bar_down_first_and_a_second_one_stops_at_once():
    m, _ = machine(swing=True, duration_s=5.0)
    run(m, [math.pi - 0.05] * 20)
    m.supervisor.request_stop(StopReason.INTERRUPTED, "stopped by Ctrl-C")
    assert run(m, [math.pi - 0.05], start=20) is None
    assert m.phase == Phase.LETTING_DOWN and m.ending.reason == StopReason.INTERRUPTED
    m.supervisor.request_stop(StopReason.INTERRUPTED, "stopped by Ctrl-C")
    stop = run(m, [math.pi - 0.05], start=21)
    assert stop.reason == StopReason.INTERRUPTED


def test_a_non_finite_command_is_a_bad_command():
    m, _ = machine(swing=False)
    m.set_gains((math.nan,) * 5)
    stop = run(m, [math.pi - 0.05] * 3)
    assert stop.reason == StopReason.BAD_COMMAND and "non-finite" in stop.message


def test_stopped_is_a_phase_and_keeps_the_time_held():
    m, _ = machine(swing=False, duration_s=5.0)
    run(m, [math.pi - 0.05] * 100)
    m.stopped()
    assert m.phase == Phase.STOPPED and not m.engaged
    assert m.held_s(0.1) == pytest.approx(0.1, abs=2 * PERIOD)
