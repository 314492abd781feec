"""The catch prediction against the nonlinear plant, and the gate's decisions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig import plant
from rig.control.catch import CatchGate, CatchPredictor, catch_predictors
from rig.control.schedule import GainSchedule
from rig.plant import PlantParameters

from .helpers import design_for, nominal_design


def simulate(design, p: PlantParameters, z, limit: float = 1.0, seconds: float = 2.5):
    """max |x|, max |alpha| of the clipped LQR from z on the nonlinear plant (exact state, one-sample delay)."""
    k = np.asarray(design.K_discrete).ravel()
    state = np.array([math.pi + z[2], z[3], z[0], z[1], 0.0])
    u_prev = z[4]
    vector = p.vector()
    peak_x = peak_alpha = 0.0
    for _ in range(int(seconds * 1000)):
        alpha = math.remainder(state[0] - math.pi, 2 * math.pi)
        peak_x, peak_alpha = max(peak_x, abs(state[2])), max(peak_alpha, abs(alpha))
        u = -(k[0] * state[2] + k[1] * state[3] + k[2] * alpha + k[3] * state[1] + k[4] * u_prev)
        u = min(max(u, -limit), limit)
        for _ in range(4):
            plant.step(state, u_prev, 2.5e-4, False, vector)
        u_prev = u
    return peak_x, peak_alpha


@pytest.mark.parametrize("seed", range(4))
def test_the_prediction_with_the_clip_matches_the_nonlinear_plant_within_two_centimetres(seed):
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(12):
        p = PlantParameters.for_uniform_bar(rng.uniform(0.4, 0.6), drive_per_s=rng.uniform(16, 24), viscous_per_s=0.06)
        design = design_for(p)
        predictor = CatchPredictor(design.K_discrete.ravel(), design.Ad, design.Bd, design.period_s, 1.0)
        z = (rng.uniform(-0.1, 0.1), rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2), rng.uniform(-1.5, 1.5), rng.uniform(-1, 1))
        predicted = predictor.predict(z)
        if predicted is None:
            continue
        checked += 1
        x, alpha = simulate(design, p, z)
        assert predicted[0] == pytest.approx(x, abs=0.02) and predicted[1] == pytest.approx(alpha, abs=0.02)
    assert checked >= 6


def test_without_the_clip_the_linear_prediction_would_be_far_off():
    # the reason the prediction models the saturation: every catch at the window's edge saturates
    design = nominal_design()
    z = (0.0, 0.0, 0.1, 1.0, 0.0)  # the bar crossing the top at 1 rad/s, moving out
    clipped = CatchPredictor(design.K_discrete.ravel(), design.Ad, design.Bd, design.period_s, 1.0).predict(z)
    free = CatchPredictor(design.K_discrete.ravel(), design.Ad, design.Bd, design.period_s, 100.0).predict(z)
    x, _ = simulate(design, design.params, z)
    assert clipped[2] > 0.1  # saturated for a tenth of a second and more
    assert abs(clipped[0] - x) < 0.015 and abs(free[0] - x) > 0.05


def test_a_transient_that_stays_saturated_is_not_predicted():
    design = nominal_design()
    predictor = CatchPredictor(design.K_discrete.ravel(), design.Ad, design.Bd, design.period_s, 0.2)
    assert predictor.predict((0.0, 0.0, 0.2, -2.0, 0.0)) is None


def test_the_gate_puts_off_what_would_not_fit_and_counts_why():
    design = nominal_design()
    predictor = CatchPredictor(design.K_discrete.ravel(), design.Ad, design.Bd, design.period_s, 1.0)
    gate = CatchGate(half_span_m=0.35, angle_limit_rad=0.5, track_fraction=0.85, angle_fraction=0.9)
    assert gate.allows(predictor, (0.0, 0.0, 0.05, 0.0, 0.0))
    # the cart already off centre and the bar crossing the top away from it: the transient would run out of track
    assert not gate.allows(predictor, (-0.2, 0.0, 0.08, 0.6, 0.0))
    assert gate.refused["track"] == 1 and gate.last[0] > 0.85 * 0.35
    assert not gate.allows(predictor, (-0.1, -0.3, 0.2, 0.5, 0.0)) and gate.refused["unpredictable"] == 1
    small = CatchGate(half_span_m=0.35, angle_limit_rad=0.2, track_fraction=0.85, angle_fraction=0.9)
    assert not small.allows(predictor, (0.0, 0.0, 0.19, -1.0, 0.0)) and small.refused["angle"] == 1


def test_predictors_cover_the_schedule_near_the_design_and_the_nearest_beyond():
    design = nominal_design()
    schedule = GainSchedule.around(design)
    predictor_for = catch_predictors(design, schedule, 1.0)
    near = schedule.nearest(17.0)
    assert predictor_for(near.drive_per_s) is not predictor_for(20.0)
    assert predictor_for(200.0) is predictor_for(max(a for a in schedule.drive_values if a <= 20.0 * 1.3))


# -- the loop -------------------------------------------------------------------------------

# a randomized rig of the swing-up benchmark (trial 61: drive x0.959, length x1.014, friction
# x1.031 and x0.828, let go from 0.241 rad) whose first catch, taken as it came, ran into the
# travel margin
RIG_61 = dict(plant_drive_per_s=19.18974676115387, plant_length_m=0.507077410181275, plant_viscous_per_s=0.06343054851,
              plant_coulomb_rad_s2=0.03538618813672051, seed=61, start_angle_rad=0.2414347605077234)


def _swing_up_on_rig_61(config):
    import dataclasses

    from rig.connect import open_rig
    from rig.control.faults import parse_fault
    from rig.control.loop import run_balance
    from rig.control.swingup import SwingUpPlant

    from .helpers import sim_config

    sim = sim_config(**RIG_61)
    truth = PlantParameters.for_uniform_bar(RIG_61["plant_length_m"], drive_per_s=RIG_61["plant_drive_per_s"],
                                            viscous_per_s=RIG_61["plant_viscous_per_s"])
    swing = SwingUpPlant(dataclasses.replace(truth, coulomb_rad_s2=RIG_61["plant_coulomb_rad_s2"]), "the simulator's truth")
    rig = open_rig(sim=True, sim_config=sim)
    try:
        return run_balance(rig, design_for(truth), config, duration_s=6.0, faults=[parse_fault("push@3")], swing_up=swing)
    finally:
        rig.close()


def test_a_catch_taken_as_it_comes_runs_out_of_track_where_the_predicted_one_holds():
    import dataclasses

    from rig.control.config import BalanceConfig

    config = BalanceConfig()
    held = _swing_up_on_rig_61(config)
    assert held.outcome == "balanced", held.message
    assert held.max_abs_x < 0.35 * config.swing_up.catch_track_fraction + 0.03
    unguarded = dataclasses.replace(config, swing_up=dataclasses.replace(config.swing_up, catch_predict=False))
    lost = _swing_up_on_rig_61(unguarded)
    assert lost.reason == "travel_limit", lost.message
