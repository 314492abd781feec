"""Results and baseline files with a field of the wrong type, null, missing or impossible
(issue 23, sections 3 and 4): one line naming the file and the key, in every reader
(rig check, balance --swing-up, lqr), never a traceback, 'ok' or 'inf times'; and a
recording of one rig is not checked against another rig's baseline."""

from __future__ import annotations

import copy
import math
import re

import pytest
import yaml

from rig import cli, plant
from rig.check.compare import load_baseline
from rig.errors import ConfigError
from rig.results import IdentifiedParameters, coulomb_friction, load_results, plant_config
from rig.synthetic import hidden_effect_record, record_to_csv

TRUE = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A recording and the baseline `rig identify --out` makes of it (as YAML data)."""
    folder = tmp_path_factory.mktemp("baseline")
    recording = folder / "base.csv"
    record = hidden_effect_record(TRUE, duration_s=8, rate_hz=500, theta0_rad=1.0, noise_rad=2e-4, rest_s=0.5, seed=60)
    record_to_csv(record, recording)
    results = folder / "base.yaml"
    assert cli.main(["identify", str(recording), "--out", str(results), "--rig", "rig-1"]) == 0
    return recording, yaml.safe_load(results.read_text())


def _mutated(data, tmp_path, key: str, value, name="m.yaml"):
    """``data`` with the dotted ``key`` set to ``value`` (the string "<del>" deletes it)."""
    data = copy.deepcopy(data)
    *parents, last = key.split(".")
    node = data
    for part in parents:
        node = node[part]
    if value == "<del>":
        del node[last]
    else:
        node[last] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


WRONG = [
    ("fits.coulomb.params.viscous", "abc", "fits.coulomb.params.viscous: expected a number, got 'abc'"),
    ("fits.coulomb.params.viscous", None, "fits.coulomb.params.viscous: expected a number, got null"),
    ("fits.coulomb.params.viscous", [1, 2], "fits.coulomb.params.viscous: expected a number, got [1, 2]"),
    ("fits.coulomb.params.viscous", math.nan, "fits.coulomb.params.viscous: nan is not a finite number"),
    ("fits.coulomb.params.stiffness", math.inf, "fits.coulomb.params.stiffness: inf is not a finite number"),
    ("fits.coulomb.params.coulomb", "0.04", "fits.coulomb.params.coulomb: expected a number, got '0.04' (write it without quotes)"),
    ("fits.coulomb.params.c9", 1.0, "fits.coulomb.params.c9: unknown parameter"),
    ("fits.coulomb.params", "viscous", "fits.coulomb.params: expected a mapping"),
    ("fits.coulomb", None, "fits.coulomb: expected a mapping, got None"),
    ("fits.coulomb.sigma", "small", "fits.coulomb.sigma: expected a number, got 'small'"),
    ("fits.coulomb.sigma", 0, "fits.coulomb.sigma: 0 is outside its range"),
    ("fits.coulomb.sigma", -1, "fits.coulomb.sigma: -1 is outside its range"),
    ("fits.coulomb.sigma", math.nan, "fits.coulomb.sigma: nan is not a finite number"),
    ("fits.coulomb.stderr.viscous", 0, "fits.coulomb.stderr.viscous: 0 is outside its range: a standard error is above 0"),
    ("fits.coulomb.stderr.stiffness", -1, "fits.coulomb.stderr.stiffness: -1 is outside its range"),
    ("fits.coulomb.stderr.coulomb", "big", "fits.coulomb.stderr.coulomb: expected a number"),
    ("fits.coulomb.stderr", [1], "fits.coulomb.stderr: expected a mapping"),
    ("fits.coulomb.k", -29.4, "fits.coulomb.k: -29.4 is outside its range"),  # an earlier file's spelling
    ("fits.coulomb.units", ["1/s"], "fits.coulomb.units: expected a mapping of parameter names to units"),
    ("fits.coulomb.reliable.viscous", "yes", "fits.coulomb.reliable.viscous: expected true or false"),
    ("fits.coulomb.ljung_box_p", 2.0, "fits.coulomb.ljung_box_p: 2 is outside its range"),
    ("fits.linear.params.coulomb", 0.1, "fits.linear.params.coulomb: unknown parameter (this model has stiffness, viscous, c1, k)"),
    ("fits.amplitude_rad", ["a", "b"], "fits.amplitude_rad[0]: expected a number, got 'a'"),
    ("fits.amplitude_rad", [0.9, 0.2], "fits.amplitude_rad: low 0.9 is above high 0.2"),
    ("fits.amplitude_rad", [-0.1, 0.9], "fits.amplitude_rad[0]: -0.1 is outside its range"),
    ("fits.amplitude_rad", [0.5], "fits.amplitude_rad: expected [low, high]"),
    ("fits.window", [[2.0, 1.0]], "fits.window[0]: start 2 is not below end 1"),
    ("fits.window", "all", "fits.window: expected a list of [start, end] pairs"),
    ("fits.rig_id", 7, "fits.rig_id: expected a name (text), got 7"),
    ("fits.rig_id", "", "fits.rig_id: expected a name (text)"),
    ("plant", {}, "plant: give exactly one of length_m and stiffness_per_s2"),
    ("plant.viscous_per_s", "abc", "plant.viscous_per_s: expected a number, got 'abc'"),
    ("plant.stiffness_per_s2", None, "plant: give exactly one of length_m and stiffness_per_s2"),
    ("fits.coulomb.params.viscous", 10**400, "fits.coulomb.params.viscous: 100000000000... (401 digits) is too large for a number"),
    ("fits.coulomb.stderr.coulomb", -(10**309), "fits.coulomb.stderr.coulomb: -10000000000... (311 digits) is too large"),
]
SOME_WRONG = [WRONG[0], WRONG[10], WRONG[13], WRONG[22], WRONG[30]]


@pytest.mark.parametrize("key, value, words", WRONG)
def test_a_wrong_field_is_one_line_naming_the_file_and_the_key(made, tmp_path, key, value, words):
    _recording, data = made
    path = _mutated(data, tmp_path, key, value)
    for read in (load_results, load_baseline):
        with pytest.raises(ConfigError) as refused:
            read(path)
        assert str(refused.value).startswith(f"{path}: ") and words in str(refused.value) and "\n" not in str(refused.value)


@pytest.mark.parametrize("key, value, words", SOME_WRONG)
@pytest.mark.parametrize(
    "argv",
    [["lqr", "--params", "{path}"], ["balance", "--sim", "--params", "{path}", "--duration", "1"], ["identify", "{recording}", "--out", "{path}"]],
    ids=["lqr", "balance", "identify --out (merging)"],
)
def test_every_command_that_reads_a_results_file_says_it_in_one_line(made, tmp_path, capsys, key, value, words, argv):
    recording, data = made
    path = _mutated(data, tmp_path, key, value)
    before = path.read_bytes()
    code = cli.main([a.format(path=path, recording=recording) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err and str(path) in err, err
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "key, words",
    [
        ("fits.coulomb.params.viscous", "fits.coulomb.params: no viscous (nor c1) in ['coulomb', 'stiffness']"),
        ("fits.coulomb.params.coulomb", "fits.coulomb.params: no coulomb (nor c2) in ['stiffness', 'viscous']"),
        ("fits.coulomb.params", "fits.coulomb.params: required key is missing"),
        ("fits.coulomb.sigma", "fits.coulomb.sigma: required key is missing"),
        ("fits.coulomb.params.stiffness", "fits.coulomb.params.stiffness: required key is missing (k in files written before the names)"),
        ("fits.linear.params.viscous", "fits.linear.params: no viscous (nor c1) in ['stiffness']"),
    ],
)
def test_what_a_baseline_needs_and_lacks_is_named(made, tmp_path, key, words):
    _recording, data = made
    path = _mutated(data, tmp_path, key, "<del>")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: {re.escape(words)}$"):
        load_baseline(path)


def test_an_empty_params_mapping_is_named_too(made, tmp_path):
    _recording, data = made
    path = _mutated(data, tmp_path, "fits.coulomb.params", {})
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: fits.coulomb.params: no viscous \(nor c1\) in \[\]$"):
        load_baseline(path)


def _earlier(data):
    """``data`` as results files wrote it before the names: params c1/c2 and k, stderr c1/c2/k."""
    from rig.parameters import PAPER_MODELS, PAPER_SYMBOLS

    data = copy.deepcopy(data)
    for model, terms in PAPER_MODELS.items():
        entry = data["fits"][model]
        symbol = dict(zip(terms, PAPER_SYMBOLS)) | {"stiffness": "k"}
        entry["k"] = entry["params"].pop("stiffness")
        entry["params"] = {symbol[n]: v for n, v in entry["params"].items()}
        entry["stderr"] = {symbol[n]: v for n, v in entry["stderr"].items()}
        entry["reliable"] = {symbol[n]: v for n, v in entry["reliable"].items()}
        entry.pop("units", None)
    return data


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("fits.coulomb.params.c1", "abc", "fits.coulomb.params.c1: expected a number, got 'abc'"),
        ("fits.coulomb.stderr.c2", 0, "fits.coulomb.stderr.c2: 0 is outside its range"),
        ("fits.coulomb.k", None, "fits.coulomb.k: expected a number, got null"),
        ("fits.coulomb.params.c1", "<del>", "fits.coulomb.params: no viscous (nor c1) in ['c2']"),
        ("fits.coulomb.k", "<del>", "fits.coulomb.params.stiffness: required key is missing"),
    ],
)
def test_an_earlier_files_spelling_is_held_to_the_same_rule(made, tmp_path, key, value, words):
    _recording, data = made
    load_baseline(_mutated(_earlier(data), tmp_path, "fits.method", "default", name="ok.yaml"))
    path = _mutated(_earlier(data), tmp_path, key, value)
    with pytest.raises(ConfigError) as refused:
        load_baseline(path)
    assert str(refused.value).startswith(f"{path}: {words}"), refused.value


def test_an_unknown_standard_error_is_null_and_not_compared(made, tmp_path, capsys):
    """null (or NaN, what a fit that cannot tell gives) is 'unknown': compared without z, said in a note."""
    recording, data = made
    for value in (None, math.nan):
        path = _mutated(data, tmp_path, "fits.coulomb.stderr.coulomb", value)
        assert load_baseline(path, "coulomb").stderr["coulomb"] is None
        code = cli.main(["check", str(recording), "--baseline", str(path), "--model", "coulomb", "--no-history"])
        out = capsys.readouterr().out
        assert code == 0 and "not compared in standard errors" in out and "coulomb" in out.split("note:")[-1]


def test_a_baseline_without_any_standard_error_never_says_within_its_errors(made, tmp_path, capsys):
    recording, data = made
    data = copy.deepcopy(data)
    data["fits"]["coulomb"]["stderr"] = {"viscous": None, "coulomb": None, "stiffness": None}
    path = tmp_path / "no-errors.yaml"
    path.write_text(yaml.safe_dump(data))
    code = cli.main(["check", str(recording), "--baseline", str(path), "--model", "coulomb", "--no-history"])
    out = capsys.readouterr().out
    assert code == 0 and "no parameter could be compared in standard errors" in out and "within its errors" not in out


@pytest.mark.parametrize(
    "key, value",
    [("fits.coulomb.sigma", 0.0), ("fits.coulomb.sigma", -1.0), ("fits.coulomb.stderr.viscous", 0.0), ("fits.coulomb.stderr.viscous", -1.0),
     ("fits.coulomb.params.viscous", math.nan), ("fits.coulomb.params.coulomb", math.nan)],
)
def test_rig_check_refuses_nonsense_instead_of_a_verdict(made, tmp_path, capsys, key, value):
    recording, data = made
    path = _mutated(data, tmp_path, key, value)
    code = cli.main(["check", str(recording), "--baseline", str(path), "--no-history"])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert captured.err.count("\n") == 1 and key in captured.err and "inf times" not in captured.err, captured.err


def test_files_identify_and_diagnose_write_read_back(made, tmp_path):
    recording, _data = made
    out = tmp_path / "diagnosed.yaml"
    assert cli.main(["diagnose", str(recording), "--out", str(out), "--jobs", "1"]) == 0
    assert load_results(out).fits["diagnose"]["terms"]
    load_baseline(out)


@pytest.mark.parametrize("what", ["folder", "fifo"])
def test_a_results_path_that_is_not_a_file_says_what_it_is(tmp_path, what, capsys):
    import os

    path = tmp_path / "results.yaml"
    if what == "folder":
        path.mkdir()
    else:
        os.mkfifo(path)
    words = {"folder": "a folder, not a results file", "fifo": "a FIFO (named pipe), not a results file"}[what]
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: {re.escape(words)}"):
        load_results(path)
    assert cli.main(["lqr", "--params", str(path)]) == 2  # never opened: a FIFO would block
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err


# -- the swing-up's reading ------------------------------------------------------------------


def _swing_results(**coulomb) -> IdentifiedParameters:
    return IdentifiedParameters(plant=plant_config(TRUE, length_m=0.5), model="coulomb", fits={"coulomb": {"params": coulomb}})


@pytest.mark.parametrize(
    "coulomb, words",
    [
        ({"viscous": -0.01, "coulomb": 0.04}, "fits.coulomb.params.viscous: -0.01 1/s: the Coulomb fit found a negative viscous friction"),
        ({"viscous": 0.06, "coulomb": -1e-6}, "fits.coulomb.params.coulomb: -1e-06 rad/s^2: the Coulomb fit found a negative Coulomb friction"),
        ({"c1": -0.01, "c2": 0.04}, "fits.coulomb.params.c1: -0.01 1/s: the Coulomb fit found a negative viscous friction"),  # earlier spelling
        ({"c1": 0.06}, "fits.coulomb.params: no coulomb (nor c2) in ['c1']"),
        ({}, "fits.coulomb.params: no viscous (nor c1) in []"),
    ],
)
def test_the_swing_up_refuses_an_impossible_or_incomplete_coulomb_fit(coulomb, words):
    from rig.control.swingup import swing_up_plant

    with pytest.raises(ConfigError, match=rf"^r.yaml: {re.escape(words)}"):
        swing_up_plant(_swing_results(**coulomb), source="r.yaml")


def test_the_swing_up_takes_a_physical_coulomb_fit_as_it_is():
    assert coulomb_friction(_swing_results(viscous=0.0, coulomb=0.04273)) == (0.0, 0.04273)
    assert coulomb_friction(_swing_results(c1=0.0615, c2=0.04273)) == (0.0615, 0.04273)
    assert coulomb_friction(IdentifiedParameters(plant=plant_config(TRUE, length_m=0.5))) is None


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("fits.coulomb.params.viscous", -0.05, "fits.coulomb.params.viscous: -0.05 1/s: the Coulomb fit found a negative viscous friction"),
        ("fits.coulomb.params.viscous", "abc", "fits.coulomb.params.viscous: expected a number, got 'abc'"),
        ("fits.coulomb.params", {}, "fits.coulomb.params: no viscous (nor c1) in []"),
        ("fits.coulomb.params.coulomb", None, "fits.coulomb.params.coulomb: expected a number, got null"),
    ],
)
def test_rig_balance_swing_up_says_it_in_one_line_before_anything_moves(made, tmp_path, capsys, key, value, words):
    _recording, data = made
    path = _mutated(data, tmp_path, key, value)
    log = tmp_path / "balance.mcap"
    code = cli.main(["balance", "--sim", "--swing-up", "--params", str(path), "--out", str(log), "--duration", "2"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and f"{path}: {words}" in err, err
    assert not log.exists()


# -- one rig against another's baseline ------------------------------------------------------


def _sim_recording(tmp_path, rig_id: str):
    rig_yaml = tmp_path / f"{rig_id}.rig.yaml"
    rig_yaml.write_text(f"rig_id: {rig_id}\n")
    out = tmp_path / f"{rig_id}.mcap"
    assert cli.main(["record", "--sim", "--config", str(rig_yaml), "--duration", "6", "--out", str(out), "--json"]) == 0
    return out, rig_yaml


@pytest.fixture(scope="module")
def two_rigs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("two-rigs")
    one, _ = _sim_recording(folder, "rig-1")
    two, two_yaml = _sim_recording(folder, "rig-2")
    baseline = folder / "rig-1.yaml"
    assert cli.main(["identify", str(one), "--out", str(baseline)]) == 0
    assert load_results(baseline).fits["rig_id"] == "rig-1"
    return baseline, two, two_yaml


def test_a_recording_of_another_rig_is_refused_against_this_baseline(two_rigs, tmp_path, capsys):
    baseline, two, _ = two_rigs
    db = tmp_path / "h.sqlite"
    capsys.readouterr()
    code = cli.main(["check", str(two), "--baseline", str(baseline), "--history", str(db)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "the recording is of rig 'rig-2' (its rig_id), the baseline" in err and "of rig 'rig-1'" in err and "give --rig rig-2" in err
    assert not db.exists()  # refused before the history is touched


def test_asked_for_with_rig_it_is_checked_and_says_so(two_rigs, tmp_path, capsys):
    baseline, two, _ = two_rigs
    capsys.readouterr()
    cli.main(["check", str(two), "--baseline", str(baseline), "--rig", "rig-2", "--no-history"])
    out = capsys.readouterr().out
    assert "note: rig rig-2 checked against the baseline of rig rig-1 (--rig)" in out


def test_a_live_check_of_another_rig_is_refused_before_anything_is_recorded(two_rigs, tmp_path, capsys):
    baseline, _two, two_yaml = two_rigs
    out = tmp_path / "check.mcap"
    capsys.readouterr()
    code = cli.main(["check", "--sim", "--config", str(two_yaml), "--baseline", str(baseline), "--out", str(out), "--no-history"])
    err = capsys.readouterr().err
    assert code == 2 and "rig 'rig-2' (rig_id of the rig config)" in err and not out.exists()


def test_the_same_rig_is_checked_and_a_changed_firmware_is_noted(made, tmp_path, capsys):
    recording, data = made
    data = copy.deepcopy(data)
    data["fits"]["firmware_id"] = "rig-sim 0.0"
    baseline = tmp_path / "rig-1.yaml"
    baseline.write_text(yaml.safe_dump(data))
    assert cli.main(["check", str(recording), "--baseline", str(baseline), "--rig", "rig-1", "--no-history"]) == 0
    capsys.readouterr()
    from rig.check.compare import load_baseline as baseline_of
    from rig.check.session import firmware_note

    note = firmware_note("rig-sim 0.1", baseline_of(baseline))
    assert note.startswith("the firmware changed since the baseline (rig-sim 0.0 -> rig-sim 0.1)")
    assert firmware_note(None, baseline_of(baseline)) is None and firmware_note("rig-sim 0.0", baseline_of(baseline)) is None
