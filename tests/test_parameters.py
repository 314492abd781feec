"""One record per plant parameter (rig.parameters), and everything that reads it."""

from __future__ import annotations

import dataclasses
import math

import pytest

from rig import plant
from rig.configuration import PlantConfig, SimConfig, SimPlantConfig, load
from rig.control.config import NominalPlantConfig
from rig.errors import ConfigError, UsageError
from rig.identify import fit
from rig.parameters import BY_NAME, FIT_TERMS, PARAMETERS, parameter
from rig.results import load_results


def test_the_plant_vector_the_dataclass_and_the_configs_follow_the_records():
    assert [f.name for f in dataclasses.fields(plant.PlantParameters)] == [p.field for p in PARAMETERS]
    assert [p.index for p in PARAMETERS] == list(range(plant.N_PARAMETERS))
    assert (plant.K, plant.DRIVE, plant.VISCOUS, plant.ANGLE_OFFSET) == (0, 1, 2, 9)
    config_fields = {f.name for f in dataclasses.fields(PlantConfig)} - {"length_m"}
    assert config_fields == {p.field for p in PARAMETERS}
    for subclass in (SimPlantConfig, NominalPlantConfig):
        assert {f.name for f in dataclasses.fields(subclass)} == {f.name for f in dataclasses.fields(PlantConfig)}


def test_the_fit_core_takes_its_terms_units_and_bounds_from_the_records():
    assert tuple(fit.TERMS) == FIT_TERMS and "drive" not in fit.TERMS
    for name in FIT_TERMS:
        assert fit.TERMS[name] == BY_NAME[name].index
        assert fit.BOUNDS[name] == BY_NAME[name].bounds
        assert fit.UNITS[name] == BY_NAME[name].unit
    params = plant.PlantParameters(stiffness_per_s2=30.0, viscous_per_s=0.1, coulomb_rad_s2=0.04)
    assert plant.PlantParameters.from_vector(params.vector()) == params
    assert params.vector()[BY_NAME["coulomb"].index] == 0.04


def test_lookup_by_either_spelling():
    assert parameter("viscous") is parameter("viscous_per_s") is BY_NAME["viscous"]
    with pytest.raises(UsageError, match="unknown plant parameter 'viscosity'"):
        parameter("viscosity")


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("viscous_per_s", -5.0, "must be at least 0"),
        ("coulomb_rad_s2", -1e-9, "must be at least 0"),
        ("quadratic_per_rad", -0.1, "must be at least 0"),
        ("stribeck_rad_s2", -0.01, "must be at least 0"),
        ("drive_per_s", 0.0, "must be positive"),
        ("stiffness_per_s2", -3.0, "must be positive"),
        ("stribeck_velocity_rad_s", 0.0, "must be positive"),
        ("viscous_per_s", math.nan, "is not a finite number: it must be a finite number"),
        ("cubic_s_rad2", math.inf, "is not a finite number: it must be a finite number"),
        ("torque_bias_rad_s2", -math.inf, "is not a finite number: it must be a finite number"),
        ("angle_offset_rad", math.nan, "is not a finite number: it must be a finite number"),
    ],
)
def test_each_parameter_refuses_values_outside_its_physical_range(field, value, words):
    with pytest.raises(ValueError, match=words) as caught:
        parameter(field).check_value(value)
    assert field in str(caught.value)
    changes = {"length_m": None, "stiffness_per_s2": 29.43} if field == "stiffness_per_s2" else {}
    changes[field] = value
    with pytest.raises(ValueError, match=words):
        PlantConfig(**changes)


def test_values_in_range_pass_unchanged():
    assert parameter("cubic").check_value(-0.1116) == -0.1116
    assert parameter("viscous").check_value(0) == 0.0
    assert parameter("torque_bias").check_value(-3.0) == -3.0


def test_a_config_file_with_an_unphysical_plant_names_the_file_and_the_key(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("plant:\n  viscous_per_s: -5\n")
    with pytest.raises(ConfigError, match=r"sim\.yaml: plant.viscous_per_s: -5 1/s is out of range: viscous friction .* must be at least 0$"):
        load(path, SimConfig)
    path.write_text("plant:\n  coulomb_rad_s2: .nan\n")
    with pytest.raises(ConfigError, match=r"sim\.yaml: plant.coulomb_rad_s2: nan is not a finite number \(allowed: at least 0 rad/s\^2\)$"):
        load(path, SimConfig)


def test_a_results_file_with_a_nan_or_negative_friction_is_refused(tmp_path):
    for value, words in ((".nan", "is not a finite number"), ("-5", "is out of range")):
        path = tmp_path / "results.yaml"
        path.write_text(f"plant:\n  length_m: null\n  stiffness_per_s2: 29.4\n  viscous_per_s: {value}\nmodel: cubic\n")
        with pytest.raises(ConfigError, match=rf"results\.yaml: plant.viscous_per_s: .*{words}"):
            load_results(path)


def test_a_results_section_without_a_friction_key_means_none_of_it():
    """A results file's plant section defaults to no friction, not to the simulator's truth."""
    config = PlantConfig()
    assert config.coulomb_rad_s2 == 0.0 and config.viscous_per_s == 0.0
    assert SimPlantConfig().coulomb_rad_s2 == 0.04273 and NominalPlantConfig().cubic_s_rad2 == -0.1116
