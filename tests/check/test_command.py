"""`rig check` and `rig history` from the command line: exit codes per verdict, sessions
appended under the rig's name, bad input in one line; the live check on the simulated
rig (unchanged: ok; a changed plant: drifted); the real recordings as sessions of their
rigs (the same rotary rig recorded again is ok, aau's second pendulum is a changed rig)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import yaml

from rig import cli, plant
from rig.configuration import PROJECT_CONFIG_DIR
from rig.history.store import open_history
from rig.results import load_results
from rig.synthetic import hidden_effect_record, record_to_csv
from tests.identify.test_real import DATA as REAL

TRUE = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


def _csv(path: Path, params=TRUE, seed=0) -> Path:
    record = hidden_effect_record(params, duration_s=8, rate_hz=500, theta0_rad=1.0, noise_rad=2e-4, rest_s=0.5, seed=seed)
    record_to_csv(record, path)
    return path


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bench")
    base = _csv(folder / "base.csv", seed=50)
    results = folder / "base.yaml"
    assert cli.main(["identify", str(base), "--out", str(results), "--rig", "bench-1"]) == 0
    return folder, results


def _check(capsys, *argv):
    code = cli.main(["check", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    "change, code, verdict",
    [
        ({}, 0, "ok"),
        ({"coulomb_rad_s2": 0.04273 * 1.3}, 3, "drifted"),
        ({"angle_offset_rad": 0.02}, 4, "unexplained"),
    ],
    ids=["ok", "drifted", "unexplained"],
)
def test_the_exit_code_says_the_verdict_and_the_session_is_kept(bench, tmp_path, capsys, change, code, verdict):
    folder, results = bench
    recording = _csv(tmp_path / "today.csv", dataclasses.replace(TRUE, **change), seed=51)
    db = tmp_path / "history.sqlite"
    got, out, err = _check(capsys, str(recording), "--baseline", str(results), "--history", str(db), "--json")
    assert (got, err) == (code, "")
    result = json.loads(out)
    assert result["verdict"] == verdict and result["rig_id"] == "bench-1"  # the baseline's name for a CSV
    with open_history(db) as history:
        (session,) = history.sessions()
    assert session.verdict == verdict and session.rig_id == "bench-1" and session.baseline == str(results)
    assert session.id == result["history"]["session"]
    if verdict != "unexplained":
        assert set(session.comparisons) == {"stiffness", "viscous", "coulomb"}


def test_the_text_names_the_drift_and_where_the_session_went(bench, tmp_path, capsys):
    _folder, results = bench
    recording = _csv(tmp_path / "worn.csv", dataclasses.replace(TRUE, coulomb_rad_s2=0.04273 * 1.38), seed=52)
    got, out, _err = _check(capsys, str(recording), "--baseline", str(results), "--history", str(tmp_path / "h.sqlite"))
    assert got == 3
    assert "verdict: drifted: Coulomb friction up 3" in out and "bearing wear or dirt" in out
    assert f"history: {tmp_path / 'h.sqlite'} (session 1)" in out


def test_a_csv_of_an_unnamed_rig_needs_a_name(tmp_path, capsys):
    base = _csv(tmp_path / "base.csv", seed=53)
    results = tmp_path / "base.yaml"
    assert cli.main(["identify", str(base), "--out", str(results)]) == 0  # no --rig: a CSV carries none
    capsys.readouterr()
    recording = _csv(tmp_path / "again.csv", seed=54)
    got, out, err = _check(capsys, str(recording), "--baseline", str(results), "--history", str(tmp_path / "h.sqlite"))
    assert got == 2 and out == "" and err.count("\n") == 1 and "give --rig NAME" in err
    assert _check(capsys, str(recording), "--baseline", str(results), "--no-history")[0] == 0
    assert _check(capsys, str(recording), "--baseline", str(results), "--rig", "r2", "--history", str(tmp_path / "h.sqlite"))[0] == 0


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--baseline", "BASE"], "give a recording FILE, or --sim"),
        (["REC", "--sim", "--baseline", "BASE"], "not both"),
        (["REC", "--baseline", "BASE", "--duration", "5"], "--duration and --out are for a recording made now"),
        (["REC", "--baseline", "BASE", "--recorded", "yesterday"], "not an ISO 8601 time"),
        (["REC", "--baseline", "MISSING"], "MISSING"),
        (["REC", "--baseline", "BASE", "--model", "stribeck"], "holds fits of"),
        (["REC", "--baseline", "BASE", "--history", "NOTOURS"], "not a rig history"),
        (["REC", "--baseline", "MISSING"], "no such results file"),
        (["REC", "--baseline", "REC"], "a recording, not a results file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(bench, tmp_path, capsys, argv, expected):
    _folder, results = bench
    recording = _csv(tmp_path / "rec.csv", seed=55)
    foreign = tmp_path / "notours.sqlite"
    foreign.write_text("not a database")
    names = {"BASE": str(results), "REC": str(recording), "MISSING": str(tmp_path / "missing.yaml"), "NOTOURS": str(foreign)}
    got, out, err = _check(capsys, *[names.get(a, a) for a in argv])
    assert got == 2 and out == "" and err.startswith("rig check: error: ") and err.count("\n") == 1, err
    assert expected.replace("MISSING", names["MISSING"]) in err


@pytest.mark.parametrize("seed, expected", [("-1", "-1 is outside its range"), ("1" + "0" * 400, "an integer of 401 digits is outside"),
                                            ("2.5", "not a whole number")])
def test_a_bad_sim_seed_is_argparses_one_line(bench, capsys, seed, expected):
    _folder, results = bench
    with pytest.raises(SystemExit) as stop:
        cli.main(["check", "--sim", "--baseline", str(results), "--sim-seed", seed])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith("rig check: error: argument --sim-seed: ") and expected in err, err


def test_history_shows_every_session_and_plots_each_parameter(bench, tmp_path, capsys):
    _folder, results = bench
    db = tmp_path / "h.sqlite"
    for seed, when in ((60, "2026-01-05T09:00:00"), (61, "2026-02-05T09:00:00")):
        recording = _csv(tmp_path / f"c{seed}.csv", seed=seed)
        assert _check(capsys, str(recording), "--baseline", str(results), "--history", str(db), "--recorded", when)[0] == 0
    assert cli.main(["history", "--history", str(db), "--plots", str(tmp_path / "plots")]) == 0
    out = capsys.readouterr().out
    assert "bench-1: 2 sessions, 2026-01-05 to 2026-02-05" in out
    assert out.count(" check    ok ") == 2
    assert "fleet: 1 rig: at least 3 are needed" in out
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "coulomb-coulomb.png", "coulomb-sigma.png", "coulomb-stiffness.png", "coulomb-viscous.png",
    ]
    assert cli.main(["history", "--history", str(db), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert [s["recorded_utc"] for s in payload["sessions"]] == ["2026-01-05T09:00:00+00:00", "2026-02-05T09:00:00+00:00"]
    assert cli.main(["history", "--history", str(db), "--rig", "other"]) == 2
    assert "no sessions of that rig" in capsys.readouterr().err
    assert cli.main(["history", "--history", str(tmp_path / "none.sqlite")]) == 2
    assert "no such history database" in capsys.readouterr().err


def test_the_fleet_flags_the_rig_whose_friction_stands_out(bench, tmp_path, capsys):
    _folder, results = bench
    dbs = []
    for rig, coulomb in (("r1", 0.0427), ("r2", 0.0431), ("r3", 0.0424), ("r4", 0.0700)):
        db = tmp_path / f"{rig}.sqlite"  # one database per lab, merged by --history
        recording = _csv(tmp_path / f"{rig}.csv", dataclasses.replace(TRUE, coulomb_rad_s2=coulomb), seed=70)
        cli.main(["check", str(recording), "--baseline", str(results), "--history", str(db), "--rig", rig])
        dbs += ["--history", str(db)]
    capsys.readouterr()
    assert cli.main(["history", *dbs]) == 0
    fleet = capsys.readouterr().out.split("fleet: ")[1]
    assert fleet.startswith("r4 stands out in coulomb (coulomb model)") and "r1" not in fleet and "r2" not in fleet


def test_the_live_check_on_the_simulated_rig(tmp_path, capsys):
    base = tmp_path / "base.mcap"
    assert cli.main(["record", "--sim", "--duration", "4", "--out", str(base), "--json"]) == 0
    results = tmp_path / "base.yaml"
    assert cli.main(["identify", str(base), "--out", str(results)]) == 0
    capsys.readouterr()
    db = tmp_path / "h.sqlite"
    got, out, _err = _check(
        capsys, "--sim", "--sim-seed", "5", "--baseline", str(results), "--history", str(db), "--out", str(tmp_path / "c1.mcap"), "--json",
    )
    assert got == 0 and json.loads(out)["verdict"] == "ok"
    sim = yaml.safe_load((PROJECT_CONFIG_DIR / "sim.yaml").read_text())
    sim["plant"]["coulomb_rad_s2"] = 0.04273 * 1.4  # worn bearings
    worn = tmp_path / "worn.yaml"
    worn.write_text(yaml.safe_dump(sim))
    got, out, _err = _check(
        capsys, "--sim", "--sim-seed", "6", "--sim-config", str(worn), "--baseline", str(results), "--history", str(db),
        "--out", str(tmp_path / "c2.mcap"), "--json",
    )
    result = json.loads(out)
    assert got == 3 and result["text"].startswith("drifted: Coulomb friction up "), result["text"]
    assert "bearing wear or dirt" in result["text"] and "; " not in result["text"]  # nothing else moved
    with open_history(db) as history:
        sessions = history.sessions()
    assert [s.verdict for s in sessions] == ["ok", "drifted"]
    assert {s.rig_id for s in sessions} == {"rig-1"} and {s.firmware_id for s in sessions} == {"rig-sim 0.1"}
    again = ["--sim", "--sim-seed", "7", "--baseline", str(results), "--no-history", "--out", str(tmp_path / "c1.mcap"), "--json"]
    got, out, err = _check(capsys, *again)
    assert got == 2 and out == "" and "--force" in err and err.count("\n") == 1, err
    assert _check(capsys, *again, "--force")[0] == 0
    got, out, err = _check(capsys, *again[:-3], "--out", str(results), "--force")
    assert got == 2 and ".mcap" in err and load_results(results).fits  # the baseline it reads is never written


def _real(name: str) -> Path:
    path = (REAL or Path("/nonexistent")) / name
    if not path.is_file():
        pytest.skip(f"{path} is not here (the real recordings: see tests/identify/test_real.py)")
    return path


def test_the_real_rotary_rig_recorded_again_is_ok(tmp_path, capsys):
    results = tmp_path / "rotary.yaml"
    db = tmp_path / "real.sqlite"
    assert cli.main(["identify", str(_real("rotary_free_swing_1.csv")), "--out", str(results), "--rig", "rotary", "--history", str(db)]) == 0
    for again in ("rotary_free_swing_2.csv", "rotary_free_swing_3.csv"):
        got, out, _err = _check(capsys, str(_real(again)), "--baseline", str(results), "--history", str(db), "--json")
        assert got == 0, out
    got, out, _err = _check(capsys, str(_real("aau_cart_pendulum_2.csv")), "--baseline", str(results), "--no-history")
    assert got in (2, 3, 4)  # another rig: not ok
    assert cli.main(["history", "--history", str(db)]) == 0
    assert "rotary: 3 sessions" in capsys.readouterr().out


def test_the_real_aau_rig_with_its_second_pendulum_has_drifted(tmp_path, capsys):
    results = tmp_path / "aau.yaml"
    assert cli.main(["identify", str(_real("aau_cart_pendulum_1.csv")), "--out", str(results), "--rig", "aau"]) == 0
    capsys.readouterr()
    got, out, _err = _check(capsys, str(_real("aau_cart_pendulum_2.csv")), "--baseline", str(results), "--no-history", "--json")
    result = json.loads(out)
    assert got == 3 and result["text"].startswith("drifted: natural frequency up 26%"), result["text"]
    assert "the bar or a mass changed" in result["text"]
