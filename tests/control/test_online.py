"""The online estimates against known answers: eq. (1) streams with a known drive constant
and command latency, a swinging bar with known friction, and the loop on simulated rigs
whose drive is not the design's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rig import plant
from rig.connect import open_rig
from rig.control.config import BalanceConfig, OnlineConfig
from rig.control.loop import run_balance
from rig.control.online import DriveEstimator, FrictionEstimator
from rig.control.schedule import GainSchedule
from rig.control.swingup import swing_up_plant
from rig.control.ticklog import McapTickLog
from rig.logio import read_events

from .helpers import nominal_design, read_ticks, sim_config

PERIOD_US = 1000


def drive_stream(a: float, *, lag: float = 0.0, seconds: float = 3.0, seed: int = 0, quantum_m: float = 1e-6):
    """(t_us, x, v, c) of a cart under eq. (1) driven by a random staircase of commands
    that change at each sample and reach the drive ``lag`` of a period later."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 1e6 / PERIOD_US)
    commands = np.repeat(rng.uniform(-0.3, 0.3, n // 20 + 1), 20)[:n] + rng.normal(0.0, 0.05, n)
    dt = PERIOD_US * 1e-6
    x = v = 0.0
    c_prev = 0.0
    out = []
    for i in range(n):
        c = float(commands[i])
        # over the interval ending at sample i: lag * dt on the previous command, then c
        for u, h in ((c_prev, lag * dt), (c, (1.0 - lag) * dt)):
            if h > 0.0:
                decay = math.exp(-a * h)
                x += u * h + (v - u) * (1.0 - decay) / a
                v = u + (v - u) * decay
        c_prev = c
        out.append(((i + 1) * PERIOD_US, round(x / quantum_m) * quantum_m, round(v * 1e6) * 1e-6, c))
    return out


def feed(estimator: DriveEstimator, stream, *, velocity: bool = True) -> DriveEstimator:
    for t, x, v, c in stream:
        estimator.update(t, x, v if velocity else None, c)
    return estimator


@pytest.mark.parametrize("a", [12.0, 20.0, 31.0])
@pytest.mark.parametrize("lag", [0.0, 0.3, 0.9])
def test_the_drive_constant_and_the_command_latency_come_back_from_measured_velocity(a, lag):
    d = feed(DriveEstimator(), drive_stream(a, lag=lag))
    assert d.value == pytest.approx(a, rel=2e-3), d.summary()
    assert d.lag_fraction == pytest.approx(lag, abs=0.05)
    assert d.converged and d.stderr < 0.01 * a
    assert "measured velocity" in d.status


def test_ignoring_the_latency_would_bias_the_estimate():
    # the reason the latency is an unknown: with commands that change every sample the
    # one-parameter fit is several percent off
    d = feed(DriveEstimator(), drive_stream(20.0, lag=0.9))
    a_alone, _ = d._fit.solve_first()
    assert abs(a_alone / 20.0 - 1.0) > 0.02
    assert d.value == pytest.approx(20.0, rel=2e-3)


@pytest.mark.parametrize("lag", [0.0, 0.6])
def test_without_a_velocity_measurement_the_position_differences_give_it(lag):
    d = feed(DriveEstimator(), drive_stream(18.0, lag=lag), velocity=False)
    assert d.value == pytest.approx(18.0, rel=5e-3), d.summary()
    assert "position differences" in d.status and d.converged


def test_a_nan_velocity_counts_as_none():
    stream = [(t, x, math.nan, c) for t, x, _v, c in drive_stream(18.0)]
    d = feed(DriveEstimator(), stream)
    assert d.value == pytest.approx(18.0, rel=5e-3) and "position differences" in d.status


def test_a_cart_at_rest_gives_no_estimate_and_says_so():
    d = feed(DriveEstimator(), [((i + 1) * PERIOD_US, 0.0, 0.0, 0.0) for i in range(3000)])
    assert math.isnan(d.value) and d.windows == 0 and not d.converged
    assert d.status == "waiting for motion"
    assert d.summary()["value"] is None


def test_repeated_samples_change_nothing():
    stream = drive_stream(20.0)
    doubled = [s for s in stream for _ in range(2)]
    assert feed(DriveEstimator(), doubled).value == feed(DriveEstimator(), stream).value


def test_a_gap_in_the_samples_is_never_inside_a_window():
    # the commands during the gap are unknown: a window across it would be wrong
    stream = drive_stream(20.0, seconds=4.0)
    gapped = [s for s in stream if not 1_500_000 < s[0] <= 1_560_000]
    kept = feed(DriveEstimator(), gapped)
    assert kept.value == pytest.approx(20.0, rel=2e-3)
    bridged = DriveEstimator(gap_factor=1e9)  # the same stream with the gap check off
    assert abs(feed(bridged, gapped).value / 20.0 - 1.0) > 5 * abs(kept.value / 20.0 - 1.0)


def test_samples_while_the_drive_does_not_follow_are_left_out():
    stream = drive_stream(20.0)
    d = DriveEstimator()
    for i, (t, x, v, c) in enumerate(stream):
        clamped = 1000 <= i < 1500
        d.update(t, x, v, 0.5 if clamped else c, following=not clamped)  # a command the drive ignores
    assert d.value == pytest.approx(20.0, rel=2e-3)


def test_converged_needs_enough_windows_and_a_small_relative_error():
    d = DriveEstimator(min_windows=40)
    stream = drive_stream(20.0)
    feed(d, stream[:600])  # 30 windows
    assert d.windows < 40 and not d.converged and math.isfinite(d.value)
    feed(d, stream[600:])
    assert d.converged
    noisy = feed(DriveEstimator(converged_rel=1e-6), stream)
    assert not noisy.converged


def swing_samples(c1: float, c2: float, *, seconds: float = 8.0, k: float = 29.43, a: float = 20.0):
    """(t_us, theta, omega, cart acceleration) of a bar pumped by a cart (eq. (2), plant.step)."""
    p = plant.PlantParameters(stiffness_per_s2=k, drive_per_s=a, viscous_per_s=c1, coulomb_rad_s2=c2).vector()
    state = np.array([0.3, 0.0, 0.0, 0.0, 0.0])
    out = []
    v_prev = 0.0
    for i in range(int(seconds * 1000)):
        t = i * 1e-3
        u = 0.25 * math.sin(2.0 * math.pi * 0.7 * t) if t < 4.0 else 0.0  # pump, then let it swing free
        for _ in range(4):
            plant.step(state, u, 2.5e-4, False, p)
        v = float(state[3])
        out.append(((i + 1) * PERIOD_US, float(state[0]), float(state[1]), (v - v_prev) / 1e-3))
        v_prev = v
    return out


@pytest.mark.parametrize("c1, c2", [(0.06151, 0.04273), (0.2, 0.0), (0.02, 0.3)])
def test_friction_comes_back_from_the_energy_of_each_half_swing(c1, c2):
    f = FrictionEstimator(29.43)
    for t, theta, omega, accel in swing_samples(c1, c2):
        f.update(t, theta, omega, accel)
    assert f.windows >= 10
    assert f.viscous == pytest.approx(c1, abs=max(0.05 * c1, 3 * f.viscous_stderr, 0.003))
    assert f.coulomb == pytest.approx(c2, abs=max(0.05 * c2, 3 * f.coulomb_stderr, 0.005))
    assert f.viscous_stderr < 0.2 * max(c1, 0.02)


def test_friction_without_the_cart_term_is_wrong_so_the_term_matters():
    f = FrictionEstimator(29.43)
    for t, theta, omega, _accel in swing_samples(0.06151, 0.04273):
        f.update(t, theta, omega, 0.0)
    assert abs(f.viscous - 0.06151) > 0.02 or abs(f.coulomb - 0.04273) > 0.02


def test_a_reset_drops_the_half_swing_in_progress():
    f = FrictionEstimator(29.43)
    samples = swing_samples(0.06151, 0.04273)
    for t, theta, omega, accel in samples[:3000]:
        f.update(t, theta, omega, accel)
    before = f.windows
    f.reset()
    t, theta, omega, accel = samples[3000]
    assert not f.update(t, theta, omega, accel) and f.windows == before


# -- the loop -------------------------------------------------------------------------------


def _run(sim, *, swing: bool, duration_s: float = 2.0, config=None, tmp_path=None, rig_hook=None):
    config = config or BalanceConfig()
    rig = open_rig(sim=True, sim_config=sim)
    if rig_hook is not None:
        rig_hook(rig)
    path = tmp_path / "run.mcap" if tmp_path is not None else None
    log = McapTickLog(path) if path is not None else None
    plant_ = swing_up_plant(nominal=config.nominal_plant.parameters()) if swing else None
    try:
        result = run_balance(rig, nominal_design(), config, duration_s=duration_s, log=log, swing_up=plant_)
    finally:
        if log is not None:
            log.close(result.to_json() if "result" in dir() else None)
        rig.close()
    return result, path


def test_a_swing_up_on_a_slower_drive_finds_it_within_a_second_and_catches_with_its_gains(tmp_path):
    result, path = _run(sim_config(start_angle_rad=0.0, plant_drive_per_s=15.0), swing=True, tmp_path=tmp_path)
    assert result.outcome == "balanced", result.message
    estimates = result.estimates
    assert estimates["drive_per_s"]["value"] == pytest.approx(15.0, rel=0.01)
    assert estimates["design_drive_per_s"] == 20.0
    at = [r["at"] for r in estimates["redesigns"]]
    assert at == ["swinging", "catch"]
    swing, catch = estimates["redesigns"]
    assert swing["t_s"] < 1.0 and swing["drive_per_s_loaded"] == pytest.approx(15.0, rel=0.01)
    schedule = GainSchedule.around(nominal_design())
    assert catch["drive_per_s_loaded"] == schedule.nearest(15.0).drive_per_s
    assert estimates["gains_drive_per_s"] == catch["drive_per_s_loaded"]
    ticks = read_ticks(path)
    held = ticks["engaged"] > 0.5
    assert np.all(ticks["control_drive_per_s"][held] == catch["drive_per_s_loaded"])
    assert ticks["control_drive_per_s"][0] == 20.0
    moving = ticks["actual_wake_s"] > 1.0
    assert np.all(np.abs(ticks["drive_est_per_s"][moving] / 15.0 - 1.0) < 0.02)
    assert np.all(ticks["drive_est_stderr_per_s"][moving] > 0.0)
    friction = estimates["friction"]
    assert friction["windows"] >= 3 and friction["viscous_per_s"]["value"] is not None
    events = [e.name for e in read_events(path)]
    assert events.count("redesign") == 2


def test_without_the_redesign_the_gains_stay_the_designs(tmp_path):
    config = dataclasses.replace(BalanceConfig(), online=OnlineConfig(redesign=False))
    result, path = _run(sim_config(start_angle_rad=0.0, plant_drive_per_s=15.0), swing=True, config=config, tmp_path=tmp_path)
    assert result.estimates["redesigns"] == [] and result.estimates["gains_drive_per_s"] == 20.0
    assert result.estimates["drive_per_s"]["value"] == pytest.approx(15.0, rel=0.01)
    assert np.all(read_ticks(path)["control_drive_per_s"] == 20.0)


def test_plain_balance_loads_the_gains_once_while_balancing():
    result, _ = _run(sim_config(plant_drive_per_s=25.0), swing=False, duration_s=4.0)
    assert result.outcome == "balanced"
    redesigns = result.estimates["redesigns"]
    assert [r["at"] for r in redesigns] == ["balancing"]
    assert redesigns[0]["drive_per_s_loaded"] == pytest.approx(25.0, rel=0.02)
    assert "friction" not in result.estimates  # the bar does not swing


def test_the_default_plant_needs_no_redesign():
    result, _ = _run(sim_config(start_angle_rad=0.0), swing=True)
    assert result.estimates["redesigns"] == []
    assert result.estimates["drive_per_s"]["value"] == pytest.approx(20.0, rel=0.005)


def test_a_drive_that_reports_no_velocity_is_estimated_from_positions():
    def no_velocity(rig):
        latest = rig.latest

        def without():
            sample, age = latest()
            return (None if sample is None else dataclasses.replace(sample, cart_velocity_m_s=None)), age

        rig.latest = without

    result, _ = _run(sim_config(start_angle_rad=0.0, plant_drive_per_s=16.0), swing=True, rig_hook=no_velocity)
    drive = result.estimates["drive_per_s"]
    assert drive["value"] == pytest.approx(16.0, rel=0.01) and "position differences" in drive["status"]


def test_an_estimate_outside_the_schedule_is_not_used_and_said():
    config = dataclasses.replace(BalanceConfig(), online=OnlineConfig(schedule_low=0.9, schedule_high=1.1))
    result, _ = _run(sim_config(start_angle_rad=0.0, plant_drive_per_s=15.0), swing=True, config=config)
    assert result.estimates["redesigns"] == [] and result.estimates["gains_drive_per_s"] == 20.0


def test_faulted_samples_do_not_feed_the_drive_estimate():
    d = DriveEstimator()
    stream = drive_stream(20.0)
    for i, (t, x, v, c) in enumerate(stream):
        faulted = 500 <= i < 900
        d.update(t, x, v, c * 3.0 if faulted else c, following=not faulted)
    assert d.value == pytest.approx(20.0, rel=2e-3)
