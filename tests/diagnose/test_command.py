"""`rig diagnose` end to end: JSON, report, results file, and one-line errors (exit 2)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rig.cli import main
from rig.results import load_results
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects


@pytest.fixture(scope="module")
def coulomb_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "release.csv"
    record = hidden_effect_record(
        with_effects(base_plant(0.5), "coulomb"), rate_hz=250, duration_s=6, theta0_rad=0.9, noise_rad=3e-4, seed=40
    )
    record_to_csv(record, path)
    return path


def test_json_report_and_results_file(coulomb_csv, tmp_path, capsys):
    report_dir = tmp_path / "report"
    out = tmp_path / "results.yaml"
    code = main(["diagnose", str(coulomb_csv), "--report", str(report_dir), "--out", str(out), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["start_model"] == "linear"
    assert [s["effect"] for s in result["steps"]] == ["coulomb"]
    assert result["sigma_final"] < result["sigma_start"]
    assert result["report"] == str(report_dir / "report.md")
    text = (report_dir / "report.md").read_text()
    assert "## Step 1: coulomb" in text
    for png in ("sigma.png", "envelope.png", "torque.png", "fit_step_1.png"):
        assert (report_dir / png).stat().st_size > 1000
        assert f"]({png})" in text
    loaded = load_results(out)
    assert loaded.model == "linear+coulomb"
    assert abs(loaded.plant.coulomb_rad_s2 - 0.04) < 0.01
    assert loaded.plant.length_m is None and loaded.plant.stiffness_per_s2 > 0
    assert loaded.sources == [str(coulomb_csv)]


def test_length_fixes_the_stiffness_in_the_results(coulomb_csv, tmp_path, capsys):
    out = tmp_path / "results.yaml"
    assert main(["diagnose", str(coulomb_csv), "--model", "coulomb", "--length", "0.5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "nothing is missing" in text
    loaded = load_results(out)
    assert loaded.plant.length_m == 0.5 and loaded.plant.stiffness_per_s2 is None
    assert loaded.model == "coulomb"


@pytest.mark.parametrize(
    "content, match",
    [
        (None, "no such recording"),
        ("time,angle\n0,1\n", "missing column"),
        ("t,alpha\n" + "".join(f"{i * 0.01},0.5\n" for i in range(100)), "no motion"),
        ("t,alpha\n" + "".join(f"{i * 0.01},{'nan' if i == 7 else 0.1 * i}\n" for i in range(100)), "NaN"),
    ],
    ids=["missing-file", "no-columns", "no-motion", "nan"],
)
def test_bad_recordings_fail_with_one_line(tmp_path, capsys, content, match):
    path = tmp_path / "bad.csv"
    if content is not None:
        path.write_text(content)
    assert main(["diagnose", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rig diagnose: error: ") and "\n" not in err
    assert match in err and str(path) in err


@pytest.mark.parametrize("length", ["0", "-0.3", "nan"])
def test_bad_length_is_a_usage_error(coulomb_csv, capsys, length):
    with pytest.raises(SystemExit) as exit_info:  # argparse reads it: rig.config.option
        main(["diagnose", str(coulomb_csv), "--length", length])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--length" in err and err.count("\n") == 1


def test_unwritable_report_directory(coulomb_csv, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["diagnose", str(coulomb_csv), "--report", str(blocker / "sub")]) == 2
    assert "--report" in capsys.readouterr().err


def test_the_simulated_rigs_own_mcap_recording(tmp_path, capsys):
    """End to end through the recorder: the simulated rig's plant has the paper's Coulomb
    friction, hidden from the linear start model."""
    config = tmp_path / "sim.yaml"
    config.write_text(
        "plant:\n  length_m: 0.45\n  viscous_per_s: 0.06151\n  coulomb_rad_s2: 0.04273\nangle_noise_rad: 0.0003\n"
    )
    log = tmp_path / "release.mcap"
    command = ["record", "--sim", "--sim-config", str(config), "--duration", "8", "--out", str(log), "--json"]
    assert main(command) == 0
    capsys.readouterr()
    out = tmp_path / "results.yaml"
    assert main(["diagnose", str(log), "--json", "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [s["effect"] for s in result["steps"]] == ["coulomb"]
    plant = load_results(out).plant
    assert plant.coulomb_rad_s2 == pytest.approx(0.04273, rel=0.03)
    assert plant.viscous_per_s == pytest.approx(0.06151, rel=0.03)


def test_jobs_option_gives_the_same_answer(coulomb_csv, capsys):
    outputs = []
    for jobs in ("1", "2"):
        assert main(["diagnose", str(coulomb_csv), "--json", "--jobs", jobs]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    assert outputs[0] == outputs[1]


@pytest.mark.parametrize("jobs", ["0", "-2"])
def test_bad_jobs_is_a_usage_error(coulomb_csv, capsys, jobs):
    with pytest.raises(SystemExit) as refused:  # argparse's one line, before anything is read
        main(["diagnose", str(coulomb_csv), "--jobs", jobs])
    assert refused.value.code == 2
    err = capsys.readouterr().err
    assert "jobs" in err and err.count("\n") == 1


@pytest.mark.parametrize("spans", [[(2.5, 1.0)], [(2.0, 0.5), (4.0, 0.4)]])
def test_a_recording_with_gaps_is_diagnosed_in_segments_and_says_so(spans, tmp_path, capsys):
    record = hidden_effect_record(
        with_effects(base_plant(0.5), "coulomb"), rate_hz=250, duration_s=6, theta0_rad=0.9, noise_rad=3e-4, seed=40
    )
    keep = np.ones(record.t.shape[0], dtype=bool)
    for start, length in spans:
        keep &= ~((record.t > start) & (record.t < start + length))
    path = tmp_path / "gap.csv"
    record_to_csv(dataclasses.replace(record, t=record.t[keep], theta=record.theta[keep]), path)
    assert main(["diagnose", str(path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [s["effect"] for s in result["steps"]] == ["coulomb"]
    assert result["notes"][0].startswith(f"samples are missing (a gap of {spans[0][1]:.3f} s at t = {spans[0][0]:.3f} s")
    assert main(["diagnose", str(path)]) == 0
    assert "  note: samples are missing (a gap of" in capsys.readouterr().out


def test_time_in_milliseconds_is_refused_before_any_fit(tmp_path, capsys):
    record = hidden_effect_record(with_effects(base_plant(0.5), "coulomb"), rate_hz=1000, duration_s=10, seed=3)
    path = tmp_path / "ms.csv"
    record_to_csv(dataclasses.replace(record, t=record.t * 1000), path)
    assert main(["diagnose", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "time looks like milliseconds" in err
