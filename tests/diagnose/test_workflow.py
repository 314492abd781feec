"""The discrepancy workflow on recordings with a hidden effect (rig.synthetic).

Each case hides one effect (or two, or none) from the starting model and varies the
sample rate (100 Hz to 1 kHz), release angle, noise, pendulum length and duration, so no
single tuning passes them all. The workflow must name exactly the hidden effects, one
per step, and bring sigma to within 10% of the true noise floor; with nothing hidden it
must name nothing.
"""

from __future__ import annotations

import dataclasses

import pytest

from rig.diagnose import diagnose
from rig.synthetic import base_plant, hidden_effect_record, noise_floor, with_effects

# (id, hidden effects, start model, --length given, plant changes, record options)
HIDDEN = [
    ("coulomb-from-linear", ("coulomb",), "linear", None, dict(length_m=0.4),
     dict(rate_hz=500, duration_s=8, theta0_rad=0.8, noise_rad=3e-4, seed=1)),
    ("weak-coulomb-1khz", ("coulomb",), "linear", None, dict(length_m=0.5, coulomb_rad_s2=0.02),
     dict(rate_hz=1000, duration_s=6, theta0_rad=1.0, noise_rad=2e-4, seed=2)),
    ("quadratic-drag", ("quadratic_drag",), "linear", None, dict(length_m=0.6),
     dict(rate_hz=200, duration_s=10, theta0_rad=1.2, noise_rad=5e-4, seed=3)),
    ("encoder-offset", ("angle_offset",), "coulomb", None, dict(length_m=0.45, coulomb_rad_s2=0.03),
     dict(rate_hz=1000, duration_s=5, theta0_rad=1.0, noise_rad=2e-4, seed=4)),
    ("torque-bias-large-angle", ("torque_bias",), "linear", None, dict(length_m=0.5),
     dict(rate_hz=250, duration_s=8, theta0_rad=1.5, noise_rad=4e-4, seed=5)),
    ("wrong-length", ("natural_frequency",), "linear", 0.55, dict(length_m=0.5),
     dict(rate_hz=100, duration_s=8, theta0_rad=0.7, noise_rad=5e-4, seed=6)),
    ("stribeck-low-speed", ("stribeck",), "coulomb", None, dict(length_m=0.5),
     dict(rate_hz=500, duration_s=15, theta0_rad=0.3, noise_rad=2e-4, seed=7)),
    ("cubic-from-linear", ("cubic",), "linear", None, dict(length_m=0.35),
     dict(rate_hz=400, duration_s=6, theta0_rad=1.4, noise_rad=3e-4, seed=8)),
    ("two-effects", ("torque_bias", "coulomb"), "linear", None, dict(length_m=0.5),
     dict(rate_hz=500, duration_s=8, theta0_rad=1.3, noise_rad=3e-4, seed=9)),
]

def _plant(effects, changes):
    """The true plant: a uniform bar with the hidden effects (a wrong length is hidden
    in the command line, not the plant), then any explicit parameter changes."""
    changes = dict(changes)
    params = base_plant(changes.pop("length_m"))
    params = with_effects(params, *[e for e in effects if e != "natural_frequency"])
    return dataclasses.replace(params, **changes)


@pytest.mark.parametrize("case", HIDDEN, ids=[c[0] for c in HIDDEN])
def test_names_the_hidden_effect_and_reaches_the_noise_floor(case):
    _name, effects, model, length, changes, options = case
    record = hidden_effect_record(_plant(effects, changes), **options)
    diagnosis = diagnose(record, model=model, length_m=length)
    assert sorted(diagnosis.effects) == sorted(effects), diagnosis.stop_reason
    assert len(diagnosis.effects) == len(set(diagnosis.effects))
    floor = noise_floor(options["noise_rad"])
    assert diagnosis.final_fit.sigma < 1.1 * floor
    sigmas = [diagnosis.start_fit.sigma] + [s.fit_after.sigma for s in diagnosis.steps]
    assert all(b < a for a, b in zip(sigmas, sigmas[1:]))
    for step in diagnosis.steps:
        assert step.chosen.delta_bic < -10
        assert step.where.text()


def test_torque_bias_told_apart_from_offset_at_a_large_release_angle():
    params = base_plant(0.5, torque_bias_rad_s2=0.4)
    record = hidden_effect_record(params, rate_hz=500, duration_s=6, theta0_rad=1.2, noise_rad=3e-4, seed=11)
    diagnosis = diagnose(record)
    assert diagnosis.effects == ["torque_bias"]
    assert diagnosis.steps[0].ambiguous_with == []
    assert abs(diagnosis.final_fit.values["torque_bias"] - 0.4) < 0.02


@pytest.mark.parametrize("effect", ["angle_offset", "torque_bias"])
def test_offset_and_bias_reported_ambiguous_at_small_amplitude(effect):
    params = with_effects(base_plant(0.5), effect, scale=0.5)
    record = hidden_effect_record(params, rate_hz=500, duration_s=6, theta0_rad=0.05, noise_rad=3e-4, seed=12)
    diagnosis = diagnose(record)
    assert len(diagnosis.steps) == 1
    step = diagnosis.steps[0]
    assert {step.effect, *step.ambiguous_with} == {"angle_offset", "torque_bias"}
    assert "cannot tell them apart" in step.to_json()["where"]
    assert "larger release angle" in step.to_json()["where"]


NULL = [
    ("linear-quantisation-only", (), "linear", dict(rate_hz=1000, duration_s=5, theta0_rad=0.6, noise_rad=0.0, seed=20)),
    ("linear-low-noise", (), "linear", dict(rate_hz=500, duration_s=6, theta0_rad=1.0, noise_rad=1e-4, seed=21)),
    ("linear-high-noise-100hz", (), "linear", dict(rate_hz=100, duration_s=10, theta0_rad=1.0, noise_rad=2e-3, seed=22)),
    ("coulomb-mid-noise", ("coulomb",), "coulomb", dict(rate_hz=300, duration_s=8, theta0_rad=0.9, noise_rad=5e-4, seed=23)),
    ("cubic-noise", ("cubic",), "cubic", dict(rate_hz=200, duration_s=6, theta0_rad=1.3, noise_rad=1e-3, seed=24)),
]


@pytest.mark.parametrize("case", NULL, ids=[c[0] for c in NULL])
@pytest.mark.parametrize("stop_at_floor", [True, False], ids=["with-floor-rule", "bic-alone"])
def test_negative_controls_name_nothing(case, stop_at_floor):
    _name, effects, model, options = case
    record = hidden_effect_record(with_effects(base_plant(0.5), *effects), **options)
    diagnosis = diagnose(record, model=model, stop_at_floor=stop_at_floor)
    assert diagnosis.effects == [], [c.summary() for c in diagnosis.steps[0].ranking]
    assert diagnosis.final_fit.sigma < 1.1 * noise_floor(options["noise_rad"])


def test_json_object_has_the_issue_fields():
    record = hidden_effect_record(with_effects(base_plant(0.5), "coulomb"), rate_hz=200, duration_s=6, seed=30)
    out = diagnose(record).to_json("r/report.md")
    assert set(out) == {"start_model", "sigma_start", "steps", "final_terms", "sigma_final", "report"}
    (step,) = out["steps"]
    assert set(step) == {"effect", "where", "evidence", "params", "sigma_before", "sigma_after"}
    assert step["effect"] == "coulomb"
    assert out["final_terms"] == ["stiffness", "viscous", "coulomb"]
    assert step["sigma_after"] < step["sigma_before"] == out["sigma_start"]
    assert abs(step["params"]["coulomb"] - 0.04) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("rate", [100, 250, 1000])
def test_sweep_coulomb_and_nulls(seed, rate):
    for effects in [("coulomb",), ()]:
        record = hidden_effect_record(
            with_effects(base_plant(0.3 + 0.05 * seed), *effects),
            rate_hz=rate,
            duration_s=8,
            theta0_rad=0.5 + 0.15 * seed,
            noise_rad=[1e-4, 5e-4, 1e-3][seed % 3],
            seed=100 + seed,
        )
        assert diagnose(record).effects == list(effects)


def test_release_found_after_a_rest():
    params = with_effects(base_plant(0.45), "coulomb")
    record = hidden_effect_record(params, rate_hz=500, duration_s=6, theta0_rad=0.9, rest_s=1.5, seed=31)
    diagnosis = diagnose(record)
    assert abs(diagnosis.window.start_s - 1.5) < 0.05
    assert diagnosis.effects == ["coulomb"]


def test_physically_different_rivals_that_fit_equally_well_name_nothing():
    # A weak Stribeck rise on top of the Coulomb start model at a small release angle:
    # w|w|, w^3 and the Stribeck law each earn their place and their BICs are within
    # the ambiguity margin once every rival is refined, and the Coulomb fit is already at
    # the noise floor. Naming the best of them would be a guess (quadratic drag, a false
    # alarm); the workflow reports the ambiguity instead.
    params = with_effects(base_plant(0.6, viscous_per_s=0.05), "stribeck", scale=0.7)
    record = hidden_effect_record(params, rate_hz=200, duration_s=15, theta0_rad=0.3, noise_rad=3e-4, seed=1)
    diagnosis = diagnose(record, model="coulomb")
    assert diagnosis.effects == []
    assert diagnosis.stop_reason.startswith("ambiguous between")
    assert "quadratic_drag" in diagnosis.stop_reason and "stribeck" in diagnosis.stop_reason
    earning = [c.candidate.name for c in diagnosis.last_ranking if c.earns_place]
    assert {"quadratic_drag", "stribeck"} <= set(earning)


def test_only_the_fits_the_steps_keep_hold_curves():
    """The candidates tried at each step keep their numbers; the curves (as long as the
    record) stay only on the steps' fits: memory does not grow with the candidates."""
    record = hidden_effect_record(with_effects(base_plant(0.5), "coulomb"), duration_s=8, rate_hz=250, theta0_rad=1.0, seed=1)
    diagnosis = diagnose(record, length_m=0.5, jobs=1)
    assert diagnosis.effects == ["coulomb"]
    kept = {id(diagnosis.start_fit), id(diagnosis.final_fit)} | {id(f) for s in diagnosis.steps for f in (s.fit_before, s.fit_after)}
    for ranking in [s.ranking for s in diagnosis.steps] + [diagnosis.last_ranking]:
        for candidate in ranking:
            if candidate.fit is None or id(candidate.fit) in kept:
                continue
            assert candidate.fit.residuals.shape == (0,) and candidate.fit.sigma > 0
    for fit in (diagnosis.start_fit, diagnosis.final_fit):
        assert fit.residuals.shape == fit.t.shape == (record.t.shape[0],) or fit.residuals.shape[0] > 100
