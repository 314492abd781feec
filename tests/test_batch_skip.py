"""A batch skips, by kind, what is not a free vibration (rig.records.not_a_free_vibration,
rig.batch.skip_by_kind): drive-step and balance logs, drive data and balance ticks as
CSV are named with the reason and are not failures; a damaged or cut-off recording stays
a failure (exit 2, it needs `rig recover`); a single file named alone is never skipped."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig import batch, cli
from rig.logio import TELEMETRY_FIELDS, McapLog
from rig.records import not_a_free_vibration
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects
from tests.logio.helpers import BASE_NS, telemetry_row, write_balance_log, write_log


def _free_csv(path: Path, seed: int = 0) -> Path:
    params = with_effects(base_plant(0.5), "coulomb")
    record = hidden_effect_record(params, rate_hz=500, duration_s=4.0, theta0_rad=0.8, noise_rad=3e-4, seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    record_to_csv(record, path)
    return path


def _drive_step_log(path: Path) -> Path:
    log = McapLog(path, metadata={"session": {"kind": "drive_step", "note": "test"}})
    telemetry = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    for i in range(200):
        log.write(telemetry, BASE_NS + i * 1_000_000, telemetry_row(i))
    log.close()
    return path


def _cut_off(source: Path, path: Path) -> Path:
    """``source`` as a killed recorder leaves it: its first half, no closing records."""
    data = source.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


@pytest.fixture
def folder(tmp_path):
    """logs/ as the quickstart leaves it, and more: two free vibrations (CSV, one in the
    earlier t,alpha spelling), a drive-step log, a balance log, drive data and a balance
    log's ticks as CSV."""
    logs = tmp_path / "logs"
    _free_csv(logs / "free.csv", seed=1)
    old = _free_csv(logs / "old.csv", seed=2)
    old.write_text(old.read_text().replace("t,theta", "t,alpha", 1))
    _drive_step_log(logs / "drive.mcap")
    write_balance_log(logs / "balance.mcap")
    (logs / "steps.csv").write_text("t,u,x\n" + "".join(f"{i * 0.01},{0.1 * (i > 5)},{0.001 * i}\n" for i in range(50)))
    (logs / "ticks.csv").write_text("tick,planned_wake_s,theta_rad,alpha_rad,x_m\n0,0,3.1,-0.04,0\n")
    return logs


def test_each_kind_that_is_not_a_free_vibration_is_named_with_its_reason(folder, tmp_path):
    assert "drive-step" in not_a_free_vibration(folder / "drive.mcap")
    assert "--drive" in not_a_free_vibration(folder / "drive.mcap")
    assert "balance log" in not_a_free_vibration(folder / "balance.mcap")
    assert "drive data" in not_a_free_vibration(folder / "steps.csv")
    assert "balance log's ticks" in not_a_free_vibration(folder / "ticks.csv")
    assert not_a_free_vibration(folder / "free.csv") is None
    assert not_a_free_vibration(folder / "old.csv") is None  # t,alpha: the angle from hanging
    free_mcap = write_log(tmp_path / "free.mcap", 400)
    assert not_a_free_vibration(free_mcap.path) is None
    # what cannot be told is left to the loader, which says what is wrong: never skipped
    assert not_a_free_vibration(_cut_off(free_mcap.path, tmp_path / "killed.mcap")) is None
    assert not_a_free_vibration(_cut_off(folder / "balance.mcap", tmp_path / "killed-balance.mcap")) is None
    (tmp_path / "odd.csv").write_text("time,angle\n0,1\n")
    assert not_a_free_vibration(tmp_path / "odd.csv") is None
    assert not_a_free_vibration(tmp_path / "missing.mcap") is None


def test_skip_by_kind_keeps_the_order_and_splits_kept_from_skipped(folder):
    paths = [str(p) for p in batch.expand_inputs([str(folder)])]
    kept, skipped = batch.skip_by_kind(paths)
    assert [Path(p).name for p in kept] == ["free.csv", "old.csv"]
    assert [Path(p).name for p, _why in skipped] == ["balance.mcap", "drive.mcap", "steps.csv", "ticks.csv"]


def test_identify_over_a_folder_identifies_the_free_vibrations_and_names_each_skip(folder, capsys):
    code = cli.main(["identify", str(folder), "--model", "coulomb", "--json", "--jobs", "2"])
    captured = capsys.readouterr()
    assert code == 0  # skips are not failures
    results = json.loads(captured.out)
    assert [Path(r["source"]).name for r in results] == ["free.csv", "old.csv"]
    assert all("error" not in r for r in results)
    lines = captured.err.splitlines()
    for name, why in [("balance.mcap", "balance log"), ("drive.mcap", "drive-step"), ("steps.csv", "drive data"), ("ticks.csv", "ticks")]:
        assert any(line.startswith(f"rig identify: skipped {folder / name}: ") and why in line for line in lines), (name, lines)
    assert "rig identify: 2 identified, 0 failed, 4 skipped (not free vibrations)" in lines


def test_a_cut_off_recording_in_the_folder_stays_a_failure_with_exit_2(folder, tmp_path, capsys):
    free = write_log(tmp_path / "whole.mcap", 20000).path  # several chunks: half of it can be recovered
    _cut_off(free, folder / "killed.mcap")
    code = cli.main(["identify", str(folder), "--model", "coulomb", "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"rig identify: error: {folder / 'killed.mcap'}: " in err and "rig recover" in err
    assert f"skipped {folder / 'killed.mcap'}" not in err
    assert "2 identified, 1 failed, 4 skipped" in err


def test_a_folder_of_one_free_vibration_among_skips_prints_its_table(folder, capsys):
    (folder / "old.csv").unlink()
    assert cli.main(["identify", str(folder), "--model", "coulomb"]) == 0
    captured = capsys.readouterr()
    assert "free.csv" in captured.out and "coulomb" in captured.out
    assert captured.err.count("rig identify: skipped ") == 4


def test_a_folder_with_nothing_to_identify_is_one_error_after_the_skips(folder, capsys):
    for name in ("free.csv", "old.csv"):
        (folder / name).unlink()
    assert cli.main(["identify", str(folder)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert sum(line.startswith("rig identify: skipped ") for line in err) == 4
    assert "no free vibration to identify among 4 recording(s)" in err[-1]


def test_a_file_named_alone_is_never_skipped(folder, capsys):
    assert cli.main(["identify", str(folder / "drive.mcap")]) == 2
    err = capsys.readouterr().err
    assert "skipped" not in err and "--drive" in err


def test_shell_expanded_names_are_a_batch_too(folder, capsys):
    names = [str(folder / n) for n in ("free.csv", "balance.mcap", "drive.mcap")]
    assert cli.main(["identify", *names, "--model", "coulomb"]) == 0
    err = capsys.readouterr().err
    assert err.count("rig identify: skipped ") == 2


def test_diagnose_over_a_folder_skips_by_kind_too(folder, capsys):
    for name in ("old.csv",):
        (folder / name).unlink()
    assert cli.main(["diagnose", str(folder), "--json", "--jobs", "1"]) == 0
    captured = capsys.readouterr()
    (entry,) = json.loads(captured.out)  # a folder is a batch: a list, of the one recording left
    assert entry["start_model"] == "linear" and entry["source"] == str(folder / "free.csv")
    assert captured.err.count("rig diagnose: skipped ") == 4
