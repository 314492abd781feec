"""rig check's comparison (rig.check.compare) on simulated recordings with known changes:
drifts hidden in the plant are named with what they likely mean, the same plant with
other noise seeds is ok, a missing effect is unexplained; the amplitude range is matched;
baselines that cannot be used are refused."""

from __future__ import annotations

import dataclasses

import pytest

from rig import cli, plant
from rig.check import amplitude as amplitude_module
from rig.check.compare import Baseline, check_record, load_baseline
from rig.errors import UsageError
from rig.results import IdentifiedParameters, plant_config, write_results
from rig.synthetic import hidden_effect_record, record_to_csv

TRUE = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


def _record(params=TRUE, seed=0, theta0=1.0, duration_s=10.0):
    return hidden_effect_record(
        params, duration_s=duration_s, rate_hz=500, theta0_rad=theta0, noise_rad=2e-4, rest_s=0.5, seed=seed,
        source=f"seed{seed}.csv",
    )


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Baseline:
    folder = tmp_path_factory.mktemp("baseline")
    path = folder / "base.csv"
    record_to_csv(_record(seed=100), path)
    results = folder / "base.yaml"
    assert cli.main(["identify", str(path), "--out", str(results)]) == 0
    return load_baseline(results)


def test_the_baseline_is_the_best_model_with_its_amplitudes(baseline):
    assert baseline.model == "coulomb"
    assert baseline.terms == ("stiffness", "viscous", "coulomb")
    assert baseline.values["coulomb"] == pytest.approx(0.04273, rel=0.02)
    assert baseline.fixed.cubic_s_rad2 == 0.0  # not the cubic model the plant section holds
    assert baseline.amplitude.high == pytest.approx(1.0, abs=0.05) and 0.3 < baseline.amplitude.low < 0.8


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_the_same_plant_with_other_noise_is_ok(baseline, seed):
    check = check_record(_record(seed=seed), baseline)
    assert check.verdict == "ok", check.text
    assert check.exit_code == 0 and check.text.startswith("ok: every parameter within")
    assert all(abs(d.z) < 4 for d in check.differences)


DRIFTS = [
    # (change to the true plant, the parameter named and its change in %, the words of its meaning)
    ({"coulomb_rad_s2": 0.04273 * 1.38}, "Coulomb friction up", 38, "bearing wear or dirt"),
    ({"coulomb_rad_s2": 0.04273 * 0.7}, "Coulomb friction down", 30, "ran in"),
    ({"viscous_per_s": 0.06151 * 1.25}, "viscous friction up", 25, "lubricant"),
    ({"viscous_per_s": 0.06151 * 0.8}, "viscous friction down", 20, "thinner lubricant"),
    ({"stiffness_per_s2": plant.stiffness_from_length(0.52)}, "natural frequency down", 1.9, "the bar or a mass changed"),
    ({"stiffness_per_s2": plant.stiffness_from_length(0.49)}, "natural frequency up", 1.0, "shorter"),
]


@pytest.mark.parametrize("change, named, percent, meaning", DRIFTS, ids=[f"{d[1]} {d[2]}%" for d in DRIFTS])
def test_a_drift_hidden_in_the_plant_is_named_with_what_it_means(baseline, change, named, percent, meaning):
    check = check_record(_record(dataclasses.replace(TRUE, **change), seed=7), baseline)
    assert check.verdict == "drifted" and check.exit_code == 3
    first = check.text.removeprefix("drifted: ").split("; ")[0]
    assert first.startswith(named + " ") and meaning in first and "standard errors)" in first, check.text
    said = float(first.removeprefix(named + " ").split("%")[0])
    assert said == pytest.approx(percent, rel=0.15)  # against the baseline's estimate, not the truth
    assert len(check.text.split("; ")) == 1, check.text  # the others did not move


@pytest.mark.parametrize(
    "change",
    [{"angle_offset_rad": 0.02}, {"quadratic_per_rad": 0.03}, {"torque_bias_rad_s2": 0.6}],
    ids=["encoder-offset", "quadratic-drag", "torque-bias"],
)
def test_an_effect_the_model_lacks_is_unexplained_and_sends_to_diagnose(baseline, change):
    check = check_record(_record(dataclasses.replace(TRUE, **change), seed=8), baseline)
    assert check.verdict == "unexplained" and check.exit_code == 4, check.text
    assert "no longer fits" in check.text and "run `rig diagnose seed8.csv`" in check.text


def test_a_longer_recording_is_compared_over_the_baselines_amplitudes_only(baseline):
    check = check_record(_record(seed=9, theta0=1.3, duration_s=20.0), baseline)
    assert check.verdict == "ok", check.text
    assert check.amplitude.high <= baseline.amplitude.high * (1 + amplitude_module.MATCH_TOLERANCE)
    assert check.amplitude.low >= baseline.amplitude.low * (1 - amplitude_module.MATCH_TOLERANCE)
    assert check.window_s[0] > 0.6  # the swings above the baseline's highest were cut off


def test_a_shorter_recording_is_compared_over_the_common_range_with_the_baseline_refitted(baseline, tmp_path):
    check = check_record(_record(seed=10, duration_s=5.0), baseline)
    assert check.verdict == "ok", check.text
    assert any("fitted again there" in note for note in check.notes)
    moved = dataclasses.replace(baseline, sources=(str(tmp_path / "gone.csv"),))
    with pytest.raises(UsageError, match="not at hand"):
        check_record(_record(seed=10, duration_s=5.0), moved)


def test_a_recording_below_the_baselines_amplitudes_is_refused(baseline):
    with pytest.raises(UsageError, match="do not reach the baseline's amplitudes"):
        check_record(_record(seed=11, theta0=0.2), baseline)


def test_a_baseline_without_model_fits_is_refused(tmp_path):
    path = tmp_path / "bare.yaml"
    write_results(path, IdentifiedParameters(plant=plant_config(TRUE), model="cubic", fits={}))
    with pytest.raises(UsageError, match="holds no model fits"):
        load_baseline(path)


def test_an_unknown_model_is_refused(baseline):
    with pytest.raises(UsageError, match="holds fits of linear, coulomb, cubic only"):
        load_baseline(baseline.path, "stribeck")


def test_a_baseline_written_before_amplitudes_were_stored_still_checks(baseline, tmp_path):
    import yaml

    data = yaml.safe_load(open(baseline.path).read())
    for key in ("amplitude_rad", "rig_id", "firmware_id"):
        data["fits"].pop(key, None)
    old = tmp_path / "old.yaml"
    old.write_text(yaml.safe_dump(data))
    loaded = load_baseline(old)
    assert loaded.amplitude is None and loaded.rig_id is None
    check = check_record(_record(seed=12), loaded)
    assert check.verdict == "ok", check.text
    assert any("does not say which amplitudes" in note for note in check.notes)
