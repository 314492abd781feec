"""Tests of rig.results: the identified-parameters file."""

import dataclasses

import pytest
import yaml

from rig.configuration import SimPlantConfig
from rig.errors import ConfigError
from rig.plant import PlantParameters, stiffness_from_length
from rig.results import IdentifiedParameters, keep_identified_drive, load_results, plant_config, write_results


def example():
    params = PlantParameters(stiffness_per_s2=33.3, viscous_per_s=0.21, cubic_s_rad2=-0.11)
    return IdentifiedParameters(
        plant=plant_config(params),
        model="cubic",
        drive_identified=False,
        sources=["logs/a.csv"],
        fits={"cubic": {"c1": 0.21, "c2": -0.11, "sigma": 0.024}},
    )


def test_round_trip(tmp_path):
    path = tmp_path / "results.yaml"
    write_results(path, example())
    loaded = load_results(path)
    assert loaded == example()
    assert loaded.parameters().cubic_s_rad2 == -0.11
    assert loaded.parameters().stiffness_per_s2 == 33.3
    assert loaded.parameters().drive_per_s == 20.0


def test_plant_section_has_exactly_the_sim_config_keys(tmp_path):
    path = tmp_path / "results.yaml"
    write_results(path, example())
    data = yaml.safe_load(path.read_text())
    assert set(data["plant"]) == set(SimPlantConfig.__dataclass_fields__)
    assert data["plant"]["length_m"] is None and data["plant"]["coulomb_rad_s2"] == 0.0


def test_length_is_kept_when_k_came_from_it():
    params = PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.2)
    section = plant_config(params, length_m=0.5)
    assert section.stiffness_per_s2 is None and section.length_m == 0.5
    assert section.parameters().stiffness_per_s2 == pytest.approx(stiffness_from_length(0.5))


def test_unknown_keys_are_rejected(tmp_path):
    path = tmp_path / "results.yaml"
    write_results(path, example())
    data = yaml.safe_load(path.read_text())
    data["plant"]["friction_magic"] = 1.0
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"plant.friction_magic: unknown key"):
        load_results(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such results file"):
        load_results(tmp_path / "none.yaml")


def with_drive(params, a, source="logs/steps.mcap"):
    fits = {k: v for k, v in params.fits.items() if k != "drive_note"}
    fits["drive"] = {"source": source, "a": a, "stderr": {"a": 0.01}, "sigma_m": 1e-5}
    plant = dataclasses.replace(params.plant, drive_per_s=a)
    return dataclasses.replace(params, plant=plant, drive_identified=True, sources=[*params.sources, source], fits=fits)


def test_an_identified_drive_constant_is_kept_when_the_new_fit_has_none():
    old = with_drive(example(), 20.356)
    new = dataclasses.replace(
        example(),
        plant=dataclasses.replace(example().plant, viscous_per_s=0.3),
        sources=["logs/b.csv"],
        fits={"cubic": {"c1": 0.3}, "drive_note": "drive constant not identified"},
    )
    merged, kept = keep_identified_drive(new, old)
    assert kept and merged.drive_identified and merged.plant.drive_per_s == 20.356
    assert merged.plant.viscous_per_s == 0.3 and merged.sources == ["logs/b.csv", "logs/steps.mcap"]
    assert merged.fits == {"cubic": {"c1": 0.3}, "drive": old.fits["drive"]}


def test_a_new_or_absent_drive_constant_is_not_overridden():
    new = with_drive(example(), 15.0, source="logs/new.mcap")
    assert keep_identified_drive(new, with_drive(example(), 20.356)) == (new, False)
    assert keep_identified_drive(example(), example()) == (example(), False)
