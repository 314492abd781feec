"""Typed configuration: the shipped YAML files load, bad files fail with file, key and problem."""

from __future__ import annotations

import dataclasses

import pytest

from rig import configuration as config
from rig.configuration import RigConfig, SimConfig
from rig.errors import ConfigError


def test_shipped_configs_load_and_match_the_defaults():
    assert config.load(config.PROJECT_CONFIG_DIR / "rig.yaml", RigConfig) == RigConfig()
    assert config.load(config.PROJECT_CONFIG_DIR / "sim.yaml", SimConfig) == SimConfig()


def test_default_sim_is_the_papers_coulomb_rig():
    params = SimConfig().plant.parameters()
    assert params.viscous_per_s == 0.06151 and params.coulomb_rad_s2 == 0.04273
    assert params.equivalent_length_m == pytest.approx(0.5)
    assert params.drive_per_s == 20.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("plant:\n  lenght_m: 0.5\n", r"plant.lenght_m: unknown key"),
        ("plant:\n  length_m: '0.5'\n", r"plant.length_m: expected a number, got the text '0.5'"),
        ("plant:\n  drive_per_s: 2e1\n", r"plant.drive_per_s: expected a number.*write 1.0e9"),
        ("counts_per_turn: 4096.5\n", r"counts_per_turn: expected an integer"),
        ("telemetry_rates_hz: 1000\n", r"telemetry_rates_hz: expected a list"),
        ("plant:\n  length_m: 0.5\n  stiffness_per_s2: 30\n", r"plant: give exactly one of length_m"),
        ("travel_min_m: 1\ntravel_max_m: 0\n", r"travel_min_m must be below"),
        ("- a\n- b\n", r"expected a mapping"),
        ("plant: [1\n", r"not valid YAML \(line"),
    ],
)
def test_bad_sim_config(tmp_path, text, message):
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as error:
        config.load(path, SimConfig)
    assert str(path) in str(error.value)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        config.load(tmp_path / "nope.yaml", RigConfig)


def test_round_trip_through_mapping():
    original = dataclasses.replace(SimConfig(), seed=7, telemetry_rates_hz=(100, 1000))
    assert config.from_mapping(config.to_mapping(original), SimConfig) == original


def test_empty_file_gives_defaults(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("")
    assert config.load(path, RigConfig) == RigConfig()


def test_binary_file_is_not_yaml(tmp_path):
    path = tmp_path / "recording.yaml"
    path.write_bytes(b"\x89MCAP0\r\n\xff\xfe")
    with pytest.raises(ConfigError, match="not a YAML text file"):
        config.load(path, RigConfig)
