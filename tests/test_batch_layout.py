"""A batch is decided by the arguments, before skipping and expansion (review of main,
findings 3, 4, 5, 6, 15): several files, a folder or a pattern keep the batch layout
(--out and --report folders, a JSON list) however many recordings are left; --joint
takes folders and patterns; every batch JSON entry names its recording; recordings that
share a name get figures of their own; diagnose closes with the counts as identify does."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig import batch, cli
from tests.test_batch_skip import _drive_step_log, _free_csv


@pytest.fixture
def mixed(tmp_path):
    logs = tmp_path / "mixed"
    _free_csv(logs / "free.csv", seed=1)
    _drive_step_log(logs / "drive.mcap")
    return logs


@pytest.fixture
def same_names(tmp_path):
    """Three free vibrations named free: a/free.csv, b/free.csv, and free-2.csv."""
    root = tmp_path / "coll"
    _free_csv(root / "a" / "free.csv", seed=1)
    _free_csv(root / "b" / "free.csv", seed=2)
    _free_csv(root / "free-2.csv", seed=3)
    return root


def _layout(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("named", ["files", "folder", "pattern"])
def test_diagnose_keeps_the_batch_layout_when_one_recording_is_left(mixed, tmp_path, capsys, named):
    argv = {
        "files": [str(mixed / "free.csv"), str(mixed / "drive.mcap")],
        "folder": [str(mixed)],
        "pattern": [str(mixed / "*.csv")],
    }[named]
    out, report = tmp_path / "y.yaml", tmp_path / "r2"
    assert cli.main(["diagnose", *argv, "--out", str(out), "--report", str(report), "--json"]) == 0
    assert out.is_dir() and (out / "free.yaml").is_file()
    assert (report / "free" / "report.md").is_file() and not (report / "report.md").exists()
    captured = capsys.readouterr()
    entries = json.loads(captured.out)
    assert isinstance(entries, list) and len(entries) == 1 and entries[0]["source"] == str(mixed / "free.csv")
    if named != "pattern":
        assert "rig diagnose: 1 diagnosed, 0 failed, 1 skipped (not free vibrations)" in captured.err


def test_diagnose_of_one_file_named_alone_writes_files(mixed, tmp_path, capsys):
    out, report = tmp_path / "one.yaml", tmp_path / "rep"
    assert cli.main(["diagnose", str(mixed / "free.csv"), "--out", str(out), "--report", str(report), "--json"]) == 0
    assert out.is_file() and (report / "report.md").is_file()
    entry = json.loads(capsys.readouterr().out)
    assert isinstance(entry, dict) and entry["source"] == str(mixed / "free.csv")


def test_batch_diagnose_json_names_every_recording_and_closes_with_the_counts(tmp_path, capsys):
    folder = tmp_path / "two"
    _free_csv(folder / "one.csv", seed=1)
    _free_csv(folder / "two.csv", seed=2)
    (folder / "bad.csv").write_text("time,voltage\n0,1\n")
    _drive_step_log(folder / "drive.mcap")
    assert cli.main(["diagnose", str(folder), "--json", "--jobs", "1"]) == 2
    captured = capsys.readouterr()
    entries = json.loads(captured.out)
    assert [e["source"] for e in entries] == [str(folder / n) for n in ("bad.csv", "one.csv", "two.csv")]
    assert "error" in entries[0] and "final_terms" in entries[1] and "final_terms" in entries[2]
    assert captured.err.rstrip().splitlines()[-1] == "rig diagnose: 2 diagnosed, 1 failed, 1 skipped (not free vibrations)"


def test_identify_of_a_folder_of_one_is_a_list_of_one(mixed, capsys):
    assert cli.main(["identify", str(mixed), "--json"]) == 0
    captured = capsys.readouterr()
    entries = json.loads(captured.out)
    assert isinstance(entries, list) and [e["source"] for e in entries] == [str(mixed / "free.csv")]
    assert "rig identify: 1 identified, 0 failed, 1 skipped (not free vibrations)" in captured.err
    assert cli.main(["identify", str(mixed / "free.csv"), "--json"]) == 0
    assert isinstance(json.loads(capsys.readouterr().out), dict)


@pytest.mark.parametrize("how", ["folder", "pattern"])
def test_joint_takes_folders_and_patterns(same_names, capsys, how):
    argv = [str(same_names)] if how == "folder" else [str(same_names / "*" / "free.csv")]
    assert cli.main(["identify", *argv, "--joint", "--json", "--model", "coulomb"]) == 0
    sources = json.loads(capsys.readouterr().out)["source"]
    assert len(sources) == (3 if how == "folder" else 2)


def test_joint_of_a_folder_of_one_says_how_many_were_found(mixed, capsys):
    assert cli.main(["identify", str(mixed), "--joint"]) == 2
    assert "--joint needs at least two free vibrations (1 found)" in capsys.readouterr().err


def test_batch_plots_of_recordings_sharing_a_name_do_not_overwrite(same_names, tmp_path, capsys):
    plots = tmp_path / "plots"
    assert cli.main(["identify", str(same_names), "--plots", str(plots), "--model", "coulomb", "--jobs", "1"]) == 0
    motions = sorted(p.name for p in plots.glob("*_motion.png"))
    assert motions == ["free-2_motion.png", "free-3_motion.png", "free_motion.png"]  # a/free, free-2.csv, b/free


def test_output_names_never_take_a_name_a_recording_has():
    paths = [Path("a/free.csv"), Path("b/free.csv"), Path("free-2.csv")]
    names = batch.output_names(paths)
    assert names == ["free", "free-3", "free-2"] and len(set(names)) == 3
