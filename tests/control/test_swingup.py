"""`rig balance --swing-up` in virtual time: the law, the phases, faults in every phase,
the refusals, the let-down ending and the JSON object.

The swing-up is designed on the simulated rig's own Coulomb parameters here (what `rig
identify` recovers from a recording of it to within 0.01 %, see the benchmark
benchmarks/bench_swingup.py for the record -> identify -> design route) and the LQR on the
nominal cubic plant, as the balance tests do.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal

import numpy as np
import pytest

from firmware_protocol.messages import Fault
from rig import plant
from rig.configuration import SimPlantConfig
from rig.connect import open_rig
from rig.control.config import BalanceConfig, SwingUpConfig
from rig.control.faults import check_within, parse_fault
from rig.control.loop import run_balance
from rig.control.supervisor import StopReason
from rig.control.swingup import PHASE_CODE, SwingUpController, SwingUpPlant, check_catch, check_swing_up, predict, swing_up_plant
from rig.control.ticklog import McapTickLog
from rig.errors import UsageError
from rig.logio import read_events
from rig.results import IdentifiedParameters
from tests.control.helpers import nominal_design, read_ticks, sim_config

TRUE_PLANT = SimPlantConfig()
SWING_PLANT = SwingUpPlant(TRUE_PLANT.parameters(), "the simulated rig's Coulomb parameters")
UPRIGHT = 2.0 * TRUE_PLANT.parameters().stiffness_per_s2


def swing_config(**changes) -> BalanceConfig:
    return dataclasses.replace(BalanceConfig(), swing_up=dataclasses.replace(SwingUpConfig(), **changes))


QUICK_END = swing_config(hanging_energy_fraction=0.02)
"""A shorter let-down (it ends below 2 % of the upright's energy) for tests about something else."""


def swing_on_sim(*, start=0.0, config=None, duration_s=1.0, faults=(), log_path=None, sim=None, log=None):
    """A --swing-up run on a fresh in-process simulated rig: (result, rig)."""
    rig = open_rig(sim=True, sim_config=sim or sim_config(start_angle_rad=start))
    if log is None and log_path is not None:
        log = McapTickLog(log_path, when_full="wait")
    try:
        result = run_balance(rig, nominal_design(), config or BalanceConfig(), duration_s=duration_s, faults=faults, log=log,
                             swing_up=SWING_PLANT)
    finally:
        if log is not None:
            log.close()
    return result, rig


def phases_of(path) -> list[str]:
    return [e.detail["phase"] for e in read_events(path) if e.name == "phase"]


# -- the model and the law ------------------------------------------------------------


def test_energy_is_zero_hanging_and_2k_upright():
    p = TRUE_PLANT.parameters().vector()
    assert plant.energy(0.0, 0.0, p) == 0.0
    assert plant.upright_energy(p) == pytest.approx(2.0 * p[plant.K])
    assert plant.energy(0.3, 2.0, p) == pytest.approx(0.5 * 4.0 + p[plant.K] * (1 - math.cos(0.3)))


def test_the_law_pushes_against_theta_dot_cos_theta_below_the_upright_energy_and_with_it_above():
    law = SwingUpController(SWING_PLANT, SwingUpConfig(position_gain_per_s2=0.0, velocity_gain_per_s=0.0), x_ref_m=0.0, velocity_limit_m_s=1.0)
    # dE/dt = -(k/g) x'' theta' cos(theta): below E_up the cart must accelerate against s
    for theta, omega in ((0.5, 2.0), (-0.5, -2.0), (2.0, 2.0), (0.5, -2.0)):
        s = omega * math.cos(theta)
        below = law.command(theta, omega, 0.0, 0.0, UPRIGHT)
        assert below * s < 0.0
        assert law.command(theta, omega, 0.0, 0.0, 0.0) * s > 0.0  # target 0: energy out
    # from rest hanging it starts with a push of its own (s = 0 there)
    assert law.command(0.0, 0.0, 0.0, 0.0, UPRIGHT) != 0.0
    # the command is clipped to the velocity limit (here 0.9 m/s + 4 m/s^2 / a would be 1.1)
    clipped = SwingUpController(SWING_PLANT, SwingUpConfig(), x_ref_m=0.0, velocity_limit_m_s=1.0)
    assert clipped.command(1.0, -8.0, -0.3, 0.9, UPRIGHT) == 1.0
    assert clipped.command(-1.0, 8.0, 0.3, -0.9, UPRIGHT) == -1.0
    assert clipped.let_down(1.0, 8.0, -0.3, 0.9) == 1.0


def test_the_let_down_law_never_adds_energy():
    law = SwingUpController(SWING_PLANT, SwingUpConfig(let_down_position_gain_per_s2=0.0, let_down_velocity_gain_per_s=0.0), x_ref_m=0.0,
                            velocity_limit_m_s=1.0)
    for theta, omega in ((0.5, 2.0), (-0.5, -2.0), (2.0, 2.0), (0.5, -2.0), (3.0, 1.0)):
        assert law.let_down(theta, omega, 0.0, 0.0) * omega * math.cos(theta) > 0.0


def test_prediction_on_the_model_meets_the_target_and_agrees_with_the_simulated_rig(tmp_path):
    prediction = predict(SWING_PLANT, SwingUpConfig(), rate_hz=1000.0, half_span_m=0.35, velocity_limit_m_s=1.0)
    assert prediction.reached and prediction.time_s < 4.0 and prediction.max_abs_x_m < 0.3
    result, _rig = swing_on_sim(config=QUICK_END, duration_s=0.5, log_path=tmp_path / "s.mcap")
    assert result.swing_up["caught"]
    assert result.swing_up["time_s"] == pytest.approx(prediction.time_s, abs=0.1)
    assert result.swing_up["max_abs_x_m"] == pytest.approx(prediction.max_abs_x_m, abs=0.02)


def test_the_swing_up_uses_the_coulomb_fit_not_the_cubic_plant():
    fits = {"coulomb": {"params": {"c1": 0.0615, "c2": 0.0427}}}
    cubic = dataclasses.replace(SimPlantConfig(), viscous_per_s=0.2107, coulomb_rad_s2=0.0, cubic_s_rad2=-0.1116, drive_per_s=18.0)
    chosen = swing_up_plant(IdentifiedParameters(plant=cubic, fits=fits)).params
    assert (chosen.viscous_per_s, chosen.coulomb_rad_s2, chosen.cubic_s_rad2) == (0.0615, 0.0427, 0.0)
    assert chosen.drive_per_s == 18.0 and chosen.stiffness_per_s2 == cubic.parameters().stiffness_per_s2
    # no Coulomb fit in the file: the viscous c1 alone, never the anti-damping cubic c2
    alone = swing_up_plant(IdentifiedParameters(plant=cubic)).params
    assert (alone.viscous_per_s, alone.cubic_s_rad2) == (0.2107, 0.0)


# -- refusals ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params, words",
    [
        (plant.PlantParameters.for_uniform_bar(2.0, drive_per_s=20.0, viscous_per_s=0.06, coulomb_rad_s2=0.04), "l = 2.000 m"),
        (plant.PlantParameters.for_uniform_bar(5.0, drive_per_s=20.0, viscous_per_s=0.06, coulomb_rad_s2=0.04), "l = 5.000 m"),
        (plant.PlantParameters.for_uniform_bar(0.5, drive_per_s=20.0, viscous_per_s=3.0, coulomb_rad_s2=0.04), "friction loss"),
    ],
)
def test_a_plant_that_cannot_reach_upright_in_the_track_is_refused_with_the_reason(params, words):
    swing = SwingUpPlant(params, "test")
    config = SwingUpConfig()
    prediction = predict(swing, config, rate_hz=1000.0, half_span_m=0.35, velocity_limit_m_s=1.0)
    assert not prediction.reached
    with pytest.raises(UsageError, match="swing-up refused") as refused:
        check_swing_up(prediction, swing, config, half_span_m=0.35, velocity_limit_m_s=1.0)
    assert words in str(refused.value) and "energy per swing" in str(refused.value) and "track" in str(refused.value)


def test_a_slow_drive_limit_is_refused_and_the_default_plant_is_not():
    config = SwingUpConfig()
    slow = predict(SWING_PLANT, config, rate_hz=1000.0, half_span_m=0.35, velocity_limit_m_s=0.2)
    with pytest.raises(UsageError, match="0.2 m/s"):
        check_swing_up(slow, SWING_PLANT, config, half_span_m=0.35, velocity_limit_m_s=0.2)
    fine = predict(SWING_PLANT, config, rate_hz=1000.0, half_span_m=0.35, velocity_limit_m_s=1.0)
    check_swing_up(fine, SWING_PLANT, config, half_span_m=0.35, velocity_limit_m_s=1.0)


def test_a_catch_the_lqr_cannot_hold_is_refused():
    kwargs = dict(angle_limit_rad=0.5, half_span_m=0.35, velocity_limit_m_s=1.0)
    check_catch(nominal_design(), SWING_PLANT, SwingUpConfig(), **kwargs)
    with pytest.raises(UsageError, match="catch is unstable"):
        check_catch(nominal_design(), SWING_PLANT, SwingUpConfig(), **{**kwargs, "velocity_limit_m_s": 0.3})
    with pytest.raises(UsageError, match="catch is unstable"):
        check_catch(nominal_design(), SWING_PLANT, SwingUpConfig(catch_angle_rad=0.45, catch_rate_rad_s=6.0), **kwargs)


def test_the_command_refuses_before_moving_and_leaves_no_log(tmp_path, capsys):
    from rig.cli import main
    from rig.results import plant_config, write_results

    long_bar = plant.PlantParameters.for_uniform_bar(2.0, drive_per_s=20.0, viscous_per_s=0.06)
    write_results(tmp_path / "long.yaml", IdentifiedParameters(plant=plant_config(long_bar), fits={"coulomb": {"params": {"c1": 0.06, "c2": 0.04}}}))
    code = main(["balance", "--sim", "--swing-up", "--params", str(tmp_path / "long.yaml"), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 2 and "swing-up refused" in err and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()
    assert main(["balance", "--sim", "--swing-up", "--lift"]) == 2


# -- phases, ending, JSON ---------------------------------------------------------------------


def test_from_hanging_at_rest_caught_within_4_s_inside_the_track_and_let_down(tmp_path, capsys):
    from rig.cli import main

    log = tmp_path / "run.mcap"
    code = main(["balance", "--sim", "--swing-up", "--duration", "2", "--json", "--out", str(log), "--plots", str(tmp_path / "plots")])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "balanced"
    assert set(out["swing_up"]) == {"caught", "time_s", "max_abs_x_m", "attempts"}
    assert out["swing_up"]["caught"] and out["swing_up"]["time_s"] < 4.0 and out["swing_up"]["attempts"] == 1
    ticks = read_ticks(log)
    assert np.abs(ticks["x_m"]).max() < 0.3
    assert out["swing_up"]["max_abs_x_m"] == pytest.approx(np.abs(ticks["x_m"][ticks["phase"] == PHASE_CODE["swinging"]]).max())
    assert phases_of(log) == ["catching", "balancing", "letting_down"]
    balancing = ticks[ticks["phase"] == PHASE_CODE["balancing"]]
    assert np.abs(np.abs(balancing["theta_rad"]) - math.pi).max() < 0.1  # held upright
    end = ticks[-50:]
    assert np.all(end["energy_rad2_s2"] < 0.01 * UPRIGHT)  # ended hanging, energy out
    assert np.all(np.cos(end["theta_rad"]) > 0.95)
    assert (tmp_path / "plots" / "balance.png").stat().st_size > 10_000


def test_balance_without_swing_up_has_no_swing_up_object(capsys):
    from rig.cli import main

    assert main(["balance", "--sim", "--duration", "0.5", "--json", "--out", os.devnull, "--force"]) == 0
    assert "swing_up" not in json.loads(capsys.readouterr().out)


def test_from_a_swinging_start_it_is_caught_too():
    result, _rig = swing_on_sim(start=-2.5, config=QUICK_END, duration_s=0.5)
    assert result.outcome == "balanced" and result.swing_up["caught"] and result.swing_up["time_s"] < 2.0


def test_the_end_lets_the_bar_down_before_the_clamp(tmp_path):
    result, rig = swing_on_sim(duration_s=0.5, log_path=tmp_path / "end.mcap")
    device = rig.link.device
    assert result.reason == "duration" and device.clamped
    assert plant.energy(float(device.state[0]), float(device.state[1]), SWING_PLANT.vector) < 0.02 * UPRIGHT
    stop = [e for e in read_events(tmp_path / "end.mcap") if e.name == "stop"][0]
    letting = [e for e in read_events(tmp_path / "end.mcap") if e.name == "phase" and e.detail["phase"] == "letting_down"][0]
    assert stop.log_time_ns - letting.log_time_ns > 1e9  # it took its time: not a drop


class _SignalAt(McapTickLog):
    """A tick log that raises SIGINT in this process at the given loop times (s)."""

    def __init__(self, path, at_s):
        super().__init__(path, when_full="wait")
        self.at = list(at_s)

    def tick(self, log_time_ns, values):
        if self.at and values[2] >= self.at[0]:
            self.at.pop(0)
            os.kill(os.getpid(), signal.SIGINT)
        super().tick(log_time_ns, values)


def test_ctrl_c_lets_down_first_and_a_second_one_stops_at_once(tmp_path):
    result, rig = swing_on_sim(duration_s=8.0, log=_SignalAt(tmp_path / "c.mcap", [3.5]))
    assert result.reason == "interrupted" and phases_of(tmp_path / "c.mcap")[-1] == "letting_down"
    assert plant.energy(float(rig.link.device.state[0]), float(rig.link.device.state[1]), SWING_PLANT.vector) < 0.02 * UPRIGHT
    result, rig = swing_on_sim(duration_s=8.0, log=_SignalAt(tmp_path / "c2.mcap", [3.5, 3.7]))
    assert result.reason == "interrupted"
    assert read_ticks(tmp_path / "c2.mcap")["actual_wake_s"][-1] < 3.8  # the second one: no let-down


# -- limits -------------------------------------------------------------------------------


def test_a_fall_swings_up_again_within_the_attempts(tmp_path):
    config = dataclasses.replace(QUICK_END, push_rad_s=6.0)
    result, _rig = swing_on_sim(config=config, duration_s=4.0, faults=[parse_fault("push@1")], log_path=tmp_path / "f.mcap")
    assert result.outcome == "balanced" and result.swing_up["attempts"] == 2
    assert phases_of(tmp_path / "f.mcap")[:4] == ["catching", "balancing", "swinging", "catching"]
    one = dataclasses.replace(swing_config(max_attempts=1, hanging_energy_fraction=0.02), push_rad_s=6.0)
    result, _rig = swing_on_sim(config=one, duration_s=4.0, faults=[parse_fault("push@1")])
    assert result.outcome == "fell" and result.reason == "angle_limit" and result.swing_up["attempts"] == 1


def test_the_swing_up_time_is_capped():
    result, _rig = swing_on_sim(config=swing_config(timeout_s=1.0))
    assert result.reason == "not_caught" and result.ticks < 1100 and not result.swing_up["caught"]


def test_the_energy_cap_stops_a_bar_flung_over_the_top(tmp_path):
    config = dataclasses.replace(BalanceConfig(), push_rad_s=6.0)
    result, rig = swing_on_sim(config=config, faults=[parse_fault("push@start+1.3")], log_path=tmp_path / "e.mcap")
    assert result.reason == StopReason.ENERGY_LIMIT and result.outcome == "aborted"
    assert rig.link.device.clamped
    ticks = read_ticks(tmp_path / "e.mcap")
    pushed = ticks["actual_wake_s"] >= 1.3
    assert ticks["energy_rad2_s2"][~pushed].max() < 0.6 * UPRIGHT < 1.2 * UPRIGHT < ticks["energy_rad2_s2"][-1]
    assert ticks["actual_wake_s"][-1] < 1.35  # stopped within a few ticks of the push


# -- faults in every phase -----------------------------------------------------------------

# when each phase is on: the default rig catches 2.44 s after the start; catching lasts
# 0.5 s; with --duration 1.5 the let-down starts 3.9 s after the start
PHASE_TIMES = {"swinging": "start+1.0", "catching": "0.2", "balancing": "1.0", "letting_down": "start+4.5"}


@pytest.mark.parametrize("phase", list(PHASE_TIMES))
@pytest.mark.parametrize("fault", ["link_down", "encoder_stuck", "push"])
def test_every_fault_in_every_phase(phase, fault, tmp_path):
    log = tmp_path / "fault.mcap"
    result, rig = swing_on_sim(config=QUICK_END, duration_s=1.5, faults=[parse_fault(f"{fault}@{PHASE_TIMES[phase]}")], log_path=log)
    injected = [e for e in read_events(log) if e.name == "fault"]
    assert [e.detail["phase"] for e in injected] == [phase]
    (event,) = injected
    assert event.detail["counted_from"] == ("start" if PHASE_TIMES[phase].startswith("start+") else "catch")
    assert event.detail["run_t_s"] >= event.detail["t_s"] - 1e-9  # the run's clock, as the phase events have it
    device = rig.link.device
    if fault == "push":  # swung up, held or let down all the same
        assert result.outcome == "balanced", result.message
        assert plant.energy(float(device.state[0]), float(device.state[1]), SWING_PLANT.vector) < 0.04 * UPRIGHT
        return
    assert result.outcome == "aborted" and result.reason == (StopReason.LINK_LOST if fault == "link_down" else StopReason.ENCODER_FROZEN)
    stopped_at = read_ticks(log)["actual_wake_s"][-1]
    assert stopped_at - injected[0].detail.get("t_s", 0) >= 0
    rig.clock.sleep(0.3)
    assert abs(device.state[3]) < 1e-3 and device.commanded_velocity_m_s == 0.0  # the cart stopped
    if fault == "link_down":
        assert device.faults & Fault.WATCHDOG


def test_faults_from_the_start_parse_and_are_checked_against_the_run_length():
    fault = parse_fault("push@start+1.5")
    assert fault.from_start and fault.at_s == 1.5 and fault.label == "push@start+1.5"
    assert not parse_fault("push@1.5").from_start
    for bad in ("push@start+", "push@start+x", "push@start+-1", "push@begin+1"):
        with pytest.raises(UsageError):
            parse_fault(bad)
    check_within([fault], 1.0, 10.0)  # after the duration from the catch, but within the run
    with pytest.raises(UsageError, match="at most 10 s"):
        check_within([parse_fault("push@start+10")], 1.0, 10.0)
