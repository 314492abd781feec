"""The "where" analysis: decrement laws of the envelope, the noise floor, and the words."""

from __future__ import annotations

import numpy as np
import pytest

from rig import plant
from rig.diagnose.where import analyse, envelope, noise_floor_estimate, turning_points
from rig.identify.fit import fit_output_error
from rig.synthetic import base_plant, hidden_effect_record, noise_floor


@pytest.mark.parametrize(
    "friction, law, slope_range",
    [
        (dict(viscous_per_s=0.0, coulomb_rad_s2=0.08), "linear", (-0.4, 0.4)),
        (dict(viscous_per_s=0.15), "exponential", (0.7, 1.3)),
        (dict(viscous_per_s=0.0, quadratic_per_rad=0.15), "inverse", (1.6, 2.4)),
    ],
    ids=["coulomb", "viscous", "quadratic"],
)
def test_envelope_law_and_log_slope(friction, law, slope_range):
    params = plant.PlantParameters.for_uniform_bar(0.5, **friction)
    record = hidden_effect_record(params, rate_hz=500, duration_s=12, theta0_rad=0.4, noise_rad=2e-4, seed=3)
    env = envelope(record.t, record.theta, noise_floor(2e-4))
    assert env.best_law == law
    assert slope_range[0] < env.log_slope < slope_range[1]
    assert np.all(np.diff(env.amplitudes) < 0)


def test_turning_points_one_per_half_swing_despite_noise():
    params = base_plant(0.5, viscous_per_s=0.05)
    record = hidden_effect_record(params, rate_hz=1000, duration_s=6, theta0_rad=0.2, noise_rad=1e-3, seed=4)
    turns = turning_points(record.t, record.theta, 1e-3)
    half_period = np.pi / np.sqrt(params.stiffness_per_s2)
    gaps = np.diff(record.t[turns])
    assert np.all(np.abs(gaps - half_period) < 0.1 * half_period)
    assert turns.size >= int(6 / half_period) - 2


@pytest.mark.parametrize("noise", [1e-4, 1e-3])
def test_noise_floor_estimate_sees_only_the_white_part(noise):
    rng = np.random.default_rng(5)
    t = np.arange(5000) * 1e-3
    residual = rng.normal(0.0, noise, t.shape) + 5 * noise * np.sin(2 * np.pi * 0.8 * t)
    assert noise_floor_estimate(residual) == pytest.approx(noise, rel=0.05)


def _linear_fit(record, stiffness=None):
    terms = ("viscous",) if stiffness else ("stiffness", "viscous")
    return fit_output_error(record.t, record.theta, terms, {"stiffness": stiffness or 29.0})


def test_words_for_an_offset_and_for_a_wrong_stiffness():
    offset = hidden_effect_record(base_plant(0.5, angle_offset_rad=0.03), rate_hz=500, duration_s=6, seed=6)
    where = analyse(_linear_fit(offset))
    assert "constant part" in where.text()
    assert max(where.feature_r2, key=where.feature_r2.get) in ("cos theta", "constant")
    wrong = hidden_effect_record(base_plant(0.5), rate_hz=200, duration_s=8, seed=7)
    where = analyse(_linear_fit(wrong, stiffness=plant.stiffness_from_length(0.52)))
    assert "phase drifts" in where.text()
    assert where.phase_drift < 0  # the true bar is shorter: its period is shorter


def test_nothing_left_is_said_plainly():
    record = hidden_effect_record(base_plant(0.5), rate_hz=500, duration_s=6, noise_rad=5e-4, seed=8)
    where = analyse(_linear_fit(record))
    assert "nothing systematic is left" in where.text()
    assert where.noise_floor == pytest.approx(noise_floor(5e-4), rel=0.05)


def test_a_missing_coulomb_term_gives_the_envelope_the_wrong_shape():
    params = base_plant(0.5, viscous_per_s=0.02, coulomb_rad_s2=0.06)
    record = hidden_effect_record(params, rate_hz=250, duration_s=12, theta0_rad=0.6, noise_rad=2e-4, seed=9)
    where = analyse(_linear_fit(record))
    assert where.envelope_record.best_law == "linear"
    assert where.envelope_model.best_law == "exponential"
    assert "The record decays more like Coulomb friction (slope 0) than the model does" in where.text()


# --- the words agree with the verdict, or say the envelope is inconclusive (issue 10) ------


def _step_words(params, seed=5, **record):
    from rig.diagnose import diagnose

    rec = hidden_effect_record(params, noise_rad=3e-4, seed=seed, **record)
    d = diagnose(rec)
    return d, [s.to_json()["where"] for s in d.steps]


@pytest.mark.parametrize("seed", [5, 6])
def test_a_coulomb_record_is_described_as_coulomb_like_not_as_viscous_or_drag(seed):
    from rig.synthetic import with_effects

    d, words = _step_words(with_effects(base_plant(0.5), "coulomb"), seed=seed, rate_hz=500, duration_s=10, theta0_rad=1.0)
    assert d.effects[0] == "coulomb"
    assert "The record decays more like Coulomb friction (slope 0) than the model does" in words[0]
    assert "the mark of viscous friction" not in words[0]
    assert "not single out coulomb" not in words[0]  # every hint agrees


def test_a_drag_record_is_described_as_drag_like():
    from rig.synthetic import with_effects

    d, words = _step_words(with_effects(base_plant(0.5), "quadratic_drag"), rate_hz=500, duration_s=10, theta0_rad=1.0)
    assert d.effects[0] == "quadratic_drag"
    assert "The record decays more like drag growing faster than speed" in words[0]


def test_a_short_record_says_the_envelope_test_is_inconclusive():
    from rig.synthetic import with_effects

    d, words = _step_words(with_effects(base_plant(0.5), "coulomb"), rate_hz=500, duration_s=2.5, theta0_rad=0.5)
    text = " ".join(words) or d.final_where.text()
    assert "the envelope test is inconclusive on this record" in text
    assert "the mark of" not in text


def test_hints_pointing_elsewhere_are_reconciled_with_the_effect_named():
    import dataclasses

    from rig.diagnose.where import reconcile
    from rig.synthetic import with_effects

    d, _words = _step_words(with_effects(base_plant(0.5), "coulomb"), rate_hz=500, duration_s=10, theta0_rad=1.0)
    where = d.steps[0].where
    assert reconcile(where, "coulomb") is None
    sentence = reconcile(where, "quadratic_drag")
    assert sentence.startswith("These hints (the envelope (more Coulomb-like than the model)")
    assert sentence.endswith("and name quadratic_drag.")
    flat = dataclasses.replace(where, envelope_record=dataclasses.replace(where.envelope_record, log_slope=None))
    assert reconcile(flat, "coulomb") is None


@pytest.mark.parametrize("r2", [float("-inf"), float("nan"), -3.5e5, -0.01])
def test_a_law_that_does_not_fit_is_labelled_so_not_with_an_infinite_r2(r2):
    from rig.diagnose.report import law_label

    label = law_label("inverse", r2)
    assert label == "inverse law fitted to the record (does not fit: R^2 below 0)"
    assert law_label("linear", 0.9876) == "linear law fitted to the record (R^2 0.988)"
