"""Typed configuration: the shipped YAML files load, bad files fail with file, key and problem."""

from __future__ import annotations

import dataclasses
import re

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
        ("plant:\n  drive_per_s: '2e1'\n", r"plant.drive_per_s: expected a number, got the text '2e1': write it without quotes"),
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


# --- numbers: finite and in their physical range, checked where they are read (issue 10) ---

from rig.control.config import BalanceConfig  # noqa: E402
from rig.record.config import RecordConfig  # noqa: E402
from rig.results import IdentifiedParameters  # noqa: E402

NOT_FINITE = [".inf", "-.inf", ".nan", ".NaN", "+.inf"]


@pytest.mark.parametrize("value", NOT_FINITE)
@pytest.mark.parametrize(
    "cls, key",
    [
        (SimConfig, "angle_noise_rad"),
        (SimConfig, "plant.viscous_per_s"),
        (SimConfig, "plant.length_m"),
        (SimConfig, "start_angle_rad"),
        (RigConfig, "max_velocity_m_s"),
        (RigConfig, "travel_margin_m"),
        (BalanceConfig, "rate_hz"),
        (BalanceConfig, "kalman.angle_accel_noise_rad_s2"),
        (BalanceConfig, "x_ref_m"),
        (BalanceConfig, "swing_up.energy_gain"),
        (BalanceConfig, "swing_up.catch_angle_rad"),
        (BalanceConfig, "swing_up.let_down_timeout_s"),
        (RecordConfig, "flush_interval_s"),
        (RecordConfig, "drive_step.velocity_m_s"),
    ],
)
def test_a_number_that_is_not_finite_is_refused_naming_file_and_key(tmp_path, cls, key, value):
    path = tmp_path / "config.yaml"
    *parents, leaf = key.split(".")
    path.write_text("".join(f"{'  ' * i}{p}:\n" for i, p in enumerate(parents)) + f"{'  ' * len(parents)}{leaf}: {value}\n")
    with pytest.raises(ConfigError, match=rf"^{path}: {key}: .*not a finite number") as error:
        config.load(path, cls)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    "cls, text, message",
    [
        (SimConfig, "plant:\n  viscous_per_s: -5\n", r"plant.viscous_per_s: -5 1/s is out of range: viscous friction .* must be at least 0"),
        (SimConfig, "plant:\n  coulomb_rad_s2: -0.01\n", r"plant.coulomb_rad_s2: -0.01 rad/s\^2 is out of range: Coulomb"),
        (SimConfig, "plant:\n  length_m: 0\n", r"plant.length_m: 0 is outside its range: above 0 and at most 100 m"),
        (SimConfig, "angle_noise_rad: -1e-4\n", r"angle_noise_rad: -0.0001 is outside its range: 0 to 0.1 rad"),
        (SimConfig, "telemetry_rates_hz: [100, 0]\n", r"telemetry_rates_hz\[1\]: 0 is outside its range: 1 to 100000 Hz"),
        (SimConfig, "start_angle_rad: 1e9\n", r"start_angle_rad: 1e\+09 is outside its range"),
        (RigConfig, "max_velocity_m_s: 0\n", r"max_velocity_m_s: 0 is outside its range: above 0 and at most 10 m/s: the safety clip"),
        (RigConfig, "max_velocity_m_s: 1e3\n", r"max_velocity_m_s: 1000 is outside its range"),
        (RigConfig, "travel_margin_m: -0.1\n", r"travel_margin_m: -0.1 is outside its range: 0 to 5 m"),
        (BalanceConfig, "rate_hz: 1e9\n", r"rate_hz: 1e\+09 is outside its range: 200 to 10000 Hz"),
        (BalanceConfig, "rate_hz: 100\n", r"rate_hz: 100 is outside its range: 200 to 10000 Hz"),
        (BalanceConfig, "design:\n  r: 0\n", r"design.r: 0 is outside its range"),
        (BalanceConfig, "design:\n  q: [1, -1, 1, 1]\n", r"design.q\[1\]: -1 is outside its range"),
        (BalanceConfig, "nominal_plant:\n  viscous_per_s: -0.2\n", r"nominal_plant.viscous_per_s: -0.2 1/s is out of range"),
        (BalanceConfig, "realtime:\n  fifo_priority: 100\n", r"realtime.fifo_priority: 100 is outside its range: 0 to 99"),
        (BalanceConfig, "swing_up:\n  acceleration_m_s2: 1e9\n", r"swing_up.acceleration_m_s2: 1e\+09 is outside its range: above 0 and at most 100 m/s\^2"),
        (BalanceConfig, "swing_up:\n  acceleration_m_s2: 0\n", r"swing_up.acceleration_m_s2: 0 is outside its range"),
        (BalanceConfig, "swing_up:\n  energy_target_fraction: 3\n", r"swing_up.energy_target_fraction: 3 is outside its range: .*upright's energy"),
        (BalanceConfig, "swing_up:\n  energy_target_fraction: 0.5\n", r"swing_up.energy_target_fraction: 0.5 is outside its range: 1 to 2: .*never gets there"),
        (BalanceConfig, "swing_up:\n  position_gain_per_s2: -1\n", r"swing_up.position_gain_per_s2: -1 is outside its range: 0 to 10000 1/s\^2"),
        (BalanceConfig, "swing_up:\n  max_velocity_m_s: 20\n", r"swing_up.max_velocity_m_s: 20 is outside its range"),
        (BalanceConfig, "swing_up:\n  max_attempts: 0\n", r"swing_up.max_attempts: 0 is outside its range: 1 to 1000"),
        (BalanceConfig, "swing_up:\n  energy_limit_fraction: 1\n", r"swing_up.energy_limit_fraction: 1 is outside its range: above 1"),
        (BalanceConfig, "swing_up:\n  timeout_s: 1e6\n", r"swing_up.timeout_s: 1e\+06 is outside its range: above 0 and at most 3600 s"),
        (BalanceConfig, "swing_up:\n  let_down_velocity_gain_per_s: -0.5\n", r"swing_up.let_down_velocity_gain_per_s: -0.5 is outside its range"),
        (RecordConfig, "flush_interval_s: 2\n", r"flush_interval_s: 2 is outside its range: .*the crash-loss budget"),
        (RecordConfig, "drive_step:\n  cycles: 0\n", r"drive_step.cycles: 0 is outside its range"),
    ],
)
def test_a_number_outside_its_physical_range_is_refused_with_the_range(tmp_path, cls, text, message):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        config.load(path, cls)


@pytest.mark.parametrize(
    "cls, text, message",
    [
        (BalanceConfig, "swing_up:\n  energy_gain: 1" + "0" * 400 + "\n", r"swing_up.energy_gain: an integer of 401 digits is too large"),
        (BalanceConfig, "swing_up:\n  max_attempts: 1" + "0" * 400 + "\n", r"swing_up.max_attempts: an integer of 401 digits is outside its range"),
        (SimConfig, "seed: 1" + "0" * 40 + "\n", r"seed: 1e\+40 is outside its range"),
        (SimConfig, "plant:\n  length_m: -1" + "0" * 400 + "\n", r"plant.length_m: an integer of 401 digits is too large"),
        (RigConfig, "telemetry_rate_hz: 1" + "0" * 30 + "\n", r"telemetry_rate_hz: 1e\+30 is outside its range"),
    ],
)
def test_an_integer_too_large_for_a_float_is_one_line(tmp_path, cls, text, message):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        config.load(path, cls)


def test_the_results_file_is_checked_like_a_config(tmp_path):
    from rig.plant import PlantParameters
    from rig.results import load_results, plant_config, write_results

    good = IdentifiedParameters(plant=plant_config(PlantParameters.for_uniform_bar(0.5), length_m=0.5))
    path = tmp_path / "results.yaml"
    write_results(path, good)
    text = path.read_text()
    for key, bad, expected in (("viscous_per_s", ".nan", "not a finite number"), ("viscous_per_s", "-5", "is out of range"),
                               ("drive_per_s", ".inf", "not a finite number"), ("length_m", "-0.5", "is outside its range")):
        path.write_text(text.replace(f"  {key}: ", f"  {key}: {bad} #", 1))
        with pytest.raises(ConfigError, match=rf"{path}: plant.{key}: .*{expected}"):
            load_results(path)


@pytest.mark.parametrize(
    "text, key, expected",
    [
        ("rate_hz: 1e3\n", "rate_hz", 1000.0),
        ("rate_hz: 2.5E3\n", "rate_hz", 2500.0),
        ("duration_s: 1.0e+1\n", "duration_s", 10.0),
        ("kalman:\n  position_noise_m: 1e-5\n", "kalman.position_noise_m", 1e-5),
        ("telemetry_rate_hz: 1e3\n", "telemetry_rate_hz", 1000),
        ("supervisor:\n  stale_ticks: 2e1\n", "supervisor.stale_ticks", 20),
    ],
)
def test_exponents_without_a_dot_are_numbers(tmp_path, text, key, expected):
    path = tmp_path / "balance.yaml"
    path.write_text(text)
    value = config.load(path, BalanceConfig)
    for part in key.split("."):
        value = getattr(value, part)
    assert value == expected and type(value) is type(expected)


@pytest.mark.parametrize("text", ["rate_hz: '1000'\n", 'rate_hz: "1e3"\n', "telemetry_rate_hz: '1000'\n"])
def test_a_quoted_number_is_refused_with_a_hint_that_fits(tmp_path, text):
    path = tmp_path / "balance.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"expected a number, got the text '1(000|e3)': write it without quotes$"):
        config.load(path, BalanceConfig)


def test_a_whole_number_is_still_wanted_where_one_is_expected(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("counts_per_turn: 1.5e0\n")
    with pytest.raises(ConfigError, match="counts_per_turn: expected an integer, got 1.5"):
        config.load(path, SimConfig)


def test_the_loader_leaves_pyyaml_alone():
    import yaml

    assert yaml.safe_load("a: 1e3") == {"a": "1e3"}  # other users of PyYAML see YAML 1.1
    assert yaml.load("a: 1e3\nb: 12\nc: 1_000\nd: '1e3'\ne: 1e3x\nf: 017", Loader=config.NumberLoader) == {
        "a": 1000.0, "b": 12, "c": "1_000", "d": "1e3", "e": "1e3x", "f": 17}
    assert isinstance(yaml.load("c: 1_000", Loader=config.NumberLoader)["c"], config.SuspectNumber)


def test_every_shipped_default_is_in_its_range():
    for cls in (RigConfig, SimConfig, BalanceConfig, RecordConfig):
        config.check_numbers(cls())  # the dataclasses' own defaults
        assert config.load(config.find_config(cls.__name__.removesuffix("Config").lower()), cls) == cls()


def test_a_dataclass_without_declared_ranges_still_gets_only_finite_numbers():
    @dataclasses.dataclass(frozen=True)
    class Plain:  # e.g. a later stage's config that declares no ranges yet
        gain: float = 1.0
        limits: tuple[float, ...] = (0.0, 1.0)

    assert config.from_mapping({"gain": 2.5e3}, Plain).gain == 2500.0
    for data, key in (({"gain": float("inf")}, "gain"), ({"limits": [0.0, float("nan")]}, r"limits\[1\]")):
        with pytest.raises(ConfigError, match=rf"^plain.yaml: {key}: (inf|nan) is not a finite number$"):
            config.from_mapping(data, Plain, source="plain.yaml")


@pytest.mark.parametrize(
    "cls, text, line",
    [
        (RigConfig, "max_velocity_m_s: 1.0\ntravel_margin_m: 0.05\nmax_velocity_m_s: 3.0\n",
         "line 3): the key 'max_velocity_m_s' is given twice (first on line 1)"),
        (BalanceConfig, "swing_up:\n  energy_gain: 1\n  energy_gain: 2\n", "line 3): the key 'energy_gain' is given twice (first on line 2)"),
        (SimConfig, "plant: {length_m: 0.5, length_m: 0.6}\n", "the key 'length_m' is given twice"),
        (SimConfig, "seed: 1\nplant:\n  length_m: 0.5\nseed: 2\n", "line 4): the key 'seed' is given twice (first on line 1)"),
    ],
)
def test_a_key_given_twice_is_refused_naming_both_lines(tmp_path, cls, text, line):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: not valid YAML \(.*{re.escape(line)}"):
        config.load(path, cls)


def test_a_merge_key_may_be_overridden(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("base: &base {length_m: 0.5, viscous_per_s: 0.06}\nplant:\n  <<: *base\n  length_m: 0.6\n")
    with pytest.raises(ConfigError, match="base: unknown key"):  # the anchor's holder is not a SimConfig key ...
        config.load(path, SimConfig)
    path.write_text("plant: &p\n  length_m: 0.5\n")
    assert config.load(path, SimConfig).plant.length_m == 0.5  # ... and an anchor alone changes nothing


def _alias_bomb(levels: int, width: int = 9, key: str = "telemetry_rates_hz") -> str:
    """``levels`` lists of ``width`` aliases of the list before (width**levels values)."""
    lines = ["a0: &l0 [" + ", ".join(["1"] * width) + "]"]
    lines += [f"a{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]" for i in range(1, levels)]
    return "\n".join(lines + [f"{key}: *l{levels - 1}"]) + "\n"


@pytest.mark.parametrize("cls, key", [(SimConfig, "telemetry_rates_hz"), (RigConfig, "rig_id"), (SimConfig, "plant")])
def test_an_alias_bomb_is_refused_before_it_is_expanded(tmp_path, cls, key):
    """Nine levels of nine aliases: 395 bytes that stand for 387 million values (70 s and
    3.4 GB before); refused as soon as the count passes the limit, the message short."""
    path = tmp_path / "bomb.yaml"
    path.write_text(_alias_bomb(9, key=key))
    with pytest.raises(ConfigError) as caught:
        config.load(path, cls)
    message = str(caught.value)
    assert message.startswith(f"{path}: the YAML stands for more than 100,000 values") and "alias" in message
    assert len(message) < 300


def test_the_values_aliases_stand_for_are_counted_exactly(tmp_path, monkeypatch):
    sizes = [1 + 9]  # list i: itself and nine of list i - 1
    for _ in range(3):
        sizes.append(1 + 9 * sizes[-1])
    total = 1 + sum(1 + s for s in sizes) + 1 + sizes[-1]  # the mapping, each key and list, "seed" and its alias
    path = tmp_path / "small-bomb.yaml"
    path.write_text(_alias_bomb(4, key="seed"))
    monkeypatch.setattr(config, "MAX_YAML_NODES", total)
    with pytest.raises(ConfigError, match="a0: unknown key"):  # at the limit: read, then refused as a config
        config.load(path, SimConfig)
    monkeypatch.setattr(config, "MAX_YAML_NODES", total - 1)
    with pytest.raises(ConfigError, match="stands for more than"):
        config.load(path, SimConfig)


@pytest.mark.parametrize("text", ["a: " + "[" * 3000 + "]" * 3000 + "\n", "a: " + "{b: " * 3000 + "1" + "}" * 3000 + "\n"])
def test_deep_nesting_is_refused_before_it_recurses(tmp_path, text):
    path = tmp_path / "deep.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"nest more than 64 levels deep \(line 1\)"):
        config.load(path, RigConfig)


def test_nesting_and_aliases_a_config_uses_are_fine(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("base: &b {length_m: 0.5}\n")
    assert config.load_yaml(path) == {"base": {"length_m": 0.5}}
    path.write_text("plant: &p\n  length_m: 0.5\ntelemetry_rates_hz: &r [100, 1000]\n")
    assert config.load(path, SimConfig).telemetry_rates_hz == (100, 1000)


def test_a_config_larger_than_any_config_is_refused_unread(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(ConfigError, match=r"bytes, more than a config file can hold \(1,048,576 at most\)"):
        config.load(path, RigConfig)


def test_a_config_that_is_a_fifo_or_a_device_is_refused_without_blocking(tmp_path):
    from tests.special import fifo, zero_device

    for make in (fifo, zero_device):
        path = make(tmp_path)
        with pytest.raises(ConfigError, match=rf"^{path}: a (FIFO|character device).*, not a config file"):
            config.load(path, SimConfig)


def test_a_long_value_in_a_message_is_cut_short():
    text = config._describe(list(range(10**6)))
    assert len(text) <= 40 and text.startswith("[0, 1, 2, 3")
