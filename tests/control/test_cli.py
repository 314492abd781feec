"""`rig lqr` and `rig balance` from the command line: output, exit codes, bad input."""

from __future__ import annotations

import json
import os

import pytest
import yaml

from rig.cli import main
from rig.logio import read_channel, read_metadata
from rig.plant import PlantParameters
from rig.results import IdentifiedParameters, plant_config, write_results

BALANCE_KEYS = {
    "estimates",
    "outcome",
    "reason",
    "rate_hz",
    "achieved_hz",
    "ticks",
    "deadline_misses",
    "period_jitter_us",
    "max_abs_alpha",
    "max_abs_x",
    "rms_alpha",
    "log",
}


def test_lqr_prints_a_stable_verdict_and_gains(capsys):
    assert main(["lqr", "--rate", "500"]) == 0
    out = capsys.readouterr().out
    assert "verdict: STABLE" in out
    assert "delay margin" in out and "discrete LQR at 500 Hz" in out


def test_lqr_json_from_a_results_file(tmp_path, capsys):
    path = tmp_path / "results.yaml"
    params = PlantParameters.for_uniform_bar(0.6, drive_per_s=18.0, viscous_per_s=0.25, cubic_s_rad2=-0.1)
    write_results(path, IdentifiedParameters(plant=plant_config(params, length_m=0.6), model="cubic"))
    assert main(["lqr", "--params", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["params"] == str(path)
    assert summary["plant"]["drive_per_s"] == 18.0
    assert summary["plant"]["equivalent_length_m"] == pytest.approx(0.6)
    assert summary["verdict"] == "stable" and summary["stable"] is True
    assert len(summary["K_discrete"]) == 5 and len(summary["K_continuous"]) == 4
    assert all(e["re"] < 0 for e in summary["eigenvalues_continuous"])
    assert all(abs(complex(e["re"], e["im"])) < 1 for e in summary["eigenvalues_discrete_z"])
    assert summary["delay_margin_s"] > 0.01


def test_lqr_refuses_a_coulomb_results_file(tmp_path, capsys):
    path = tmp_path / "coulomb.yaml"
    params = PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06, coulomb_rad_s2=0.04)
    write_results(path, IdentifiedParameters(plant=plant_config(params, length_m=0.5), model="coulomb"))
    assert main(["lqr", "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert "cannot be linearised" in err and str(path) in err and "rig identify --out" in err


@pytest.mark.parametrize("command", [["lqr"], ["balance", "--sim"]])
def test_a_diagnose_results_file_is_refused_with_what_to_use_instead(command, tmp_path, capsys):
    path = tmp_path / "diagnosed.yaml"
    params = PlantParameters(stiffness_per_s2=29.43, viscous_per_s=0.0615, coulomb_rad_s2=0.0427, stribeck_rad_s2=0.01)
    diagnosed = {"start_model": "linear", "effects": ["coulomb", "stribeck"], "terms": ["stiffness", "viscous", "coulomb"]}
    results = IdentifiedParameters(plant=plant_config(params), model="linear+coulomb+stribeck", fits={"diagnose": diagnosed})
    write_results(path, results)
    log_argument = ["--out", str(tmp_path / "b.mcap")] if command[0] == "balance" else []
    assert main([*command, "--params", str(path), *log_argument]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and "rig diagnose --out" in err and "Coulomb" in err and "Stribeck" in err
    assert "design needs a cubic or linear model: use the file from `rig identify --out`" in err
    assert not (tmp_path / "b.mcap").exists()


def test_a_diagnose_file_without_rough_friction_is_designed_on(tmp_path, capsys):
    path = tmp_path / "diagnosed.yaml"
    params = PlantParameters(stiffness_per_s2=29.43, viscous_per_s=0.2, cubic_s_rad2=-0.1, torque_bias_rad_s2=0.01)
    write_results(path, IdentifiedParameters(plant=plant_config(params), model="cubic+bias", fits={"diagnose": {}}))
    assert main(["lqr", "--params", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["verdict"] == "stable"


@pytest.mark.parametrize("command", ["lqr", "balance"])
def test_missing_params_file_is_named(command, tmp_path, capsys):
    missing = tmp_path / "nope.yaml"
    argv = [command, "--params", str(missing)] + (["--sim"] if command == "balance" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "rig identify" in err


@pytest.mark.parametrize(
    "fault, message",
    [
        ("push", "expected NAME@T"),
        ("shove@1", "unknown fault 'shove'"),
        ("push@soon", "not a number"),
        ("push@-1", ">= 0"),
    ],
)
def test_bad_fault_syntax_is_a_usage_error(fault, message, capsys):
    assert main(["balance", "--sim", "--fault", fault]) == 2
    err = capsys.readouterr().err
    assert message in err and "--fault" in err


def test_bad_rate_and_duration(capsys):
    for argv, fragment in ((["--rate", "50"], "200 to 10000 Hz"), (["--duration", "0"], "--duration")):
        with pytest.raises(SystemExit) as exit_info:
            main(["balance", "--sim", *argv])
        assert exit_info.value.code == 2 and fragment in capsys.readouterr().err


def test_bad_balance_config_names_the_key(tmp_path, capsys):
    path = tmp_path / "balance.yaml"
    path.write_text(yaml.safe_dump({"supervisor": {"angle_limt_rad": 0.4}}))
    assert main(["lqr", "--balance-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "angle_limt_rad" in err


def test_balance_json_has_exactly_the_documented_keys_and_a_log(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    assert main(["balance", "--sim", "--duration", "1.5", "--json", "--out", str(log)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == BALANCE_KEYS
    assert result["outcome"] == "balanced" and result["reason"] == "duration"
    assert set(result["period_jitter_us"]) == {"p50", "p99", "max"}
    assert result["log"] == str(log)
    ticks = read_channel(log, "/balance/tick")
    assert len(ticks) == result["ticks"]
    assert read_metadata(log)["balance"]["outcome"] == "balanced"


def test_balance_exit_status_says_when_the_pendulum_fell(tmp_path, capsys):
    config = tmp_path / "balance.yaml"
    config.write_text(yaml.safe_dump({"encoder_sign": -1.0}))
    argv = ["balance", "--sim", "--duration", "2", "--json", "--balance-config", str(config), "--out", str(tmp_path / "f.mcap")]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["outcome"] == "fell"
    assert "angle_limit" in captured.err


@pytest.mark.parametrize(
    "key, bad, expected",
    [
        ("viscous_per_s", ".nan", "plant.viscous_per_s: nan is not a finite number (allowed: at least 0 1/s)"),
        ("viscous_per_s", "-5", "plant.viscous_per_s: -5 1/s is out of range: viscous friction (a passive bearing dissipates) must be at least 0"),
        ("drive_per_s", ".inf", "plant.drive_per_s: inf is not a finite number"),
        ("drive_per_s", "0", "plant.drive_per_s: 0 1/s is out of range: the drive constant a of eq. (1) must be positive"),
        ("length_m", "-0.6", "plant.length_m: -0.6 is outside its range"),
    ],
)
@pytest.mark.parametrize("command", [["lqr"], ["balance", "--sim", "--duration", "1"]])
def test_an_unphysical_results_file_is_refused_by_lqr_and_balance(tmp_path, capsys, key, bad, expected, command):
    path = tmp_path / "results.yaml"
    params = PlantParameters.for_uniform_bar(0.6, drive_per_s=18.0, viscous_per_s=0.25, cubic_s_rad2=-0.1)
    write_results(path, IdentifiedParameters(plant=plant_config(params, length_m=0.6), model="cubic"))
    data = yaml.safe_load(path.read_text())
    data["plant"][key] = yaml.safe_load(bad)
    path.write_text(yaml.safe_dump(data))
    assert main([*command, "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == f"rig {command[0]}: error: {path}: {expected}" + err[len(f"rig {command[0]}: error: {path}: {expected}"):] and err.count("\n") == 1
    assert "STABLE" not in capsys.readouterr().out


def test_balance_says_which_faults_it_injected_and_which_never_came(tmp_path, capsys):
    argv = ["balance", "--sim", "--lift", "--duration", "2", "--out", os.devnull, "--force",
            "--fault", "push@1", "--fault", "push@start+0.4", "--fault", "encoder_stuck@1.9"]
    code = main([*argv, "--json"])
    result = json.loads(capsys.readouterr().out)
    assert set(result) == BALANCE_KEYS | {"faults"}
    injected = result["faults"]["injected"]
    assert [(f["fault"], f["counted_from"]) for f in injected] == [("push", "start"), ("push", "catch"), ("encoder_stuck", "catch")]
    assert code == 1 and result["reason"] == "encoder_frozen"  # the stuck encoder stopped the run
    assert [round(f["t_s"], 2) for f in injected] == [0.4, 1.0, 1.9]
    assert result["faults"]["not_injected"] == []
    assert main(["balance", "--sim", "--lift", "--duration", "1", "--out", os.devnull, "--force", "--fault", "push@0.5",
                 "--fault", "push@start+30", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [f["fault"] for f in result["faults"]["injected"]] == ["push"]
    assert result["faults"]["not_injected"] == ["push@start+30"]
    assert main(["balance", "--sim", "--duration", "1", "--out", os.devnull, "--force", "--fault", "push@0.5"]) == 0
    out = capsys.readouterr().out
    assert "  faults: push at 0.50 s after the catch" in out
    assert main(["balance", "--sim", "--duration", "1", "--json", "--out", os.devnull, "--force"]) == 0
    assert "faults" not in json.loads(capsys.readouterr().out)  # none asked for: the key is left out
