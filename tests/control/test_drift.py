"""A balance run's online estimates as a drift signal for `rig check`."""

from __future__ import annotations

import dataclasses
import json

import pytest
import yaml

from rig.cli import main
from rig.control.config import BalanceConfig
from rig.control.drift import DRIVE_FLOOR, balance_estimates, compare_estimates, is_balance_log
from rig.errors import DataError
from rig.results import IdentifiedParameters, plant_config, write_results


def baseline(drive: float = 20.0, identified: bool = True, c1: float = 0.06151, c2: float = 0.04273):
    params = dataclasses.replace(BalanceConfig().nominal_plant.parameters(), drive_per_s=drive)
    fits = {"coulomb": {"params": {"c1": c1, "c2": c2}, "stderr": {"c1": 1e-5, "c2": 3e-5}}}
    if identified:
        fits["drive"] = {"a": drive, "stderr": {"a": 0.003}}
    return IdentifiedParameters(plant=plant_config(params), drive_identified=identified, fits=fits)


def estimates(drive=(20.05, 0.01), viscous=(0.062, 0.002), coulomb=(0.040, 0.009)):
    return {"drive_per_s": drive, "viscous_per_s": viscous, "coulomb_rad_s2": coulomb, "friction_windows": 10, "outcome": "balanced"}


def test_estimates_like_the_baseline_are_ok():
    drift = compare_estimates(estimates(), baseline(), source="run.mcap", baseline_path="r.yaml")
    assert drift.verdict == "ok" and drift.exit_code == 0
    assert [d.term for d in drift.differences] == ["drive_per_s", "viscous_per_s", "coulomb_rad_s2"]


def test_a_drive_constant_off_by_several_floors_has_drifted_and_says_what_it_likely_means():
    drift = compare_estimates(estimates(drive=(21.5, 0.01)), baseline(), source="run.mcap", baseline_path="r.yaml")
    assert drift.verdict == "drifted" and drift.exit_code == 3
    assert "the drive constant +7.5%" in drift.text and "amplifier" in drift.text
    # the floor: the online estimate's own (tiny) standard error is not what the z uses
    d = drift.differences[0]
    assert d.now_stderr == pytest.approx(DRIVE_FLOOR * 21.5)


def test_a_change_within_the_floor_is_not_drift():
    assert compare_estimates(estimates(drive=(20.3, 0.001)), baseline(), source="r", baseline_path="b").verdict == "ok"


def test_a_default_drive_in_the_baseline_is_not_compared_but_the_measurement_is_said():
    drift = compare_estimates(estimates(drive=(16.0, 0.01)), baseline(identified=False), source="r", baseline_path="b")
    assert "drive_per_s" not in [d.term for d in drift.differences]
    assert any("measured a = 16" in note and "--drive-step" in note for note in drift.notes)


def test_friction_drift_is_named():
    drift = compare_estimates(estimates(coulomb=(0.2, 0.009)), baseline(), source="r", baseline_path="b")
    assert drift.verdict == "drifted" and "Coulomb friction" in drift.text
    # twice the baseline's is within the online estimate's floor: Coulomb friction from a swing-up is rough
    assert compare_estimates(estimates(coulomb=(0.085, 0.009)), baseline(), source="r", baseline_path="b").verdict == "ok"


def test_a_plain_balance_run_has_no_friction_and_says_so():
    drift = compare_estimates(estimates(viscous=None, coulomb=None), baseline(), source="r", baseline_path="b")
    assert drift.verdict == "ok" and any("--swing-up" in note for note in drift.notes)


@pytest.fixture(scope="module")
def balance_log(tmp_path_factory):
    """A swing-up on a simulated rig whose drive is 10% slower than the baseline's."""
    tmp = tmp_path_factory.mktemp("drift")
    sim = tmp / "sim.yaml"
    sim.write_text(yaml.safe_dump({"plant": {"drive_per_s": 18.0}}))
    log = tmp / "run.mcap"
    assert main(["balance", "--sim", "--sim-config", str(sim), "--swing-up", "--duration", "2", "--out", str(log)]) == 0
    same, slower = tmp / "same.yaml", tmp / "old.yaml"
    write_results(same, baseline(drive=18.0))
    write_results(slower, baseline(drive=20.0))
    return log, same, slower


def test_the_estimates_come_back_from_the_log(balance_log):
    log, _same, _old = balance_log
    assert is_balance_log(log)
    found = balance_estimates(log)
    assert found["drive_per_s"][0] == pytest.approx(18.0, rel=0.01) and found["drive_per_s"][1] > 0
    assert found["friction_windows"] >= 3 and found["viscous_per_s"] is not None


def test_rig_check_on_a_balance_log(balance_log, capsys):
    log, same, old = balance_log
    assert main(["check", str(log), "--baseline", str(same)]) == 0
    out = capsys.readouterr().out
    assert "online estimates" in out and "verdict: ok" in out
    assert main(["check", str(log), "--baseline", str(old), "--json"]) == 3
    result = json.loads(capsys.readouterr().out)
    assert result["kind"] == "balance" and result["verdict"] == "drifted"
    assert result["differences"][0]["term"] == "drive_per_s" and result["differences"][0]["relative"] == pytest.approx(-0.1, abs=0.01)


def test_a_recording_is_not_a_balance_log(tmp_path):
    recording = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "2", "--out", str(recording)]) == 0
    assert not is_balance_log(recording)
    assert not is_balance_log(tmp_path / "missing.mcap")


def test_a_balance_log_without_estimates_is_refused_in_one_line(tmp_path):
    from rig.logio import McapLog

    path = tmp_path / "old.mcap"
    log = McapLog(path)
    log.add_metadata("balance", {"outcome": "balanced"})
    log.close()
    with pytest.raises(DataError, match="without online estimates"):
        balance_estimates(path)


def test_a_baseline_written_with_the_parameters_names_compares_the_same():
    named = baseline()
    fits = dict(named.fits)
    fits["coulomb"] = {"params": {"viscous": 0.06151, "coulomb": 0.04273}, "stderr": {"viscous": 1e-5, "coulomb": 3e-5}}
    named = dataclasses.replace(named, fits=fits)
    by_symbol = compare_estimates(estimates(coulomb=(0.2, 0.009)), baseline(), source="r", baseline_path="b")
    by_name = compare_estimates(estimates(coulomb=(0.2, 0.009)), named, source="r", baseline_path="b")
    assert [d.to_json() for d in by_name.differences] == [d.to_json() for d in by_symbol.differences]
