"""`rig.outputs.OutputPlan`: an input is never an output, by any name; what exists needs
--force unless it is ours; missing folders are created and said."""

from __future__ import annotations

import os

import pytest

from rig.outputs import OutputPlan, OutputRefused


@pytest.fixture
def data(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    recording = tmp_path / "sub" / "rec.csv"
    recording.write_text("t,alpha\n")
    return recording


def _names(recording):
    """Every way a lab user may name the input again (relative to cwd = tmp_path)."""
    tmp = recording.parent.parent
    os.symlink(recording, tmp / "link.csv")
    os.link(recording, tmp / "hard.csv")
    os.symlink(recording.parent, tmp / "dirlink")
    return [
        str(recording),
        "sub/rec.csv",
        "./sub/rec.csv",
        "sub/../sub/rec.csv",
        f"../{tmp.name}/sub/rec.csv",
        "sub//rec.csv",
        "link.csv",  # a symbolic link to it
        "hard.csv",  # a hard link: another path, the same inode
        "dirlink/rec.csv",  # through a linked folder
    ]


def test_an_input_is_never_an_output_by_any_name_and_force_does_not_change_that(data):
    for name in _names(data):
        for force in (False, True):
            plan = OutputPlan("test", [str(data)], say=lambda _t: None)
            with pytest.raises(OutputRefused, match="input of this command.*never written"):
                plan.file(name, "--out", force=force)
    assert data.read_text() == "t,alpha\n"


def test_an_input_given_by_another_name_is_named_in_the_message(data):
    with pytest.raises(OutputRefused, match=r"--out hard.csv: .*\(sub/rec.csv, the same file\)") as info:
        _names(data)
        OutputPlan("test", ["sub/rec.csv"]).file("hard.csv", "--out", force=True)
    assert str(info.value).count("\n") == 0


def test_a_new_file_is_planned_and_an_existing_one_needs_force(data, tmp_path):
    plan = OutputPlan("test", [data])
    planned = plan.file("new.yaml", "--out")
    assert planned.existed is False and planned.update is False
    taken = tmp_path / "taken.yaml"
    taken.write_text("x")
    with pytest.raises(OutputRefused, match="already exists; give another name, or --force to replace it"):
        OutputPlan("test", [data]).file(taken, "--out")
    assert OutputPlan("test", [data]).file(taken, "--out", force=True).existed


def test_a_file_of_ours_is_updated_and_anything_else_needs_force(data, tmp_path):
    ours = tmp_path / "results.yaml"
    ours.write_text("ours")
    other = tmp_path / "notes.yaml"
    other.write_text("mine")
    check = lambda path: None if path.read_text() == "ours" else "it holds 'mine'"  # noqa: E731
    assert OutputPlan("t").file(ours, "--out", ours=check, kind="results file").update is True
    with pytest.raises(OutputRefused, match=r"exists and is not a results file of rig \(it holds 'mine'\).*--force"):
        OutputPlan("t").file(other, "--out", ours=check, kind="results file")
    replaced = OutputPlan("t").file(other, "--out", ours=check, kind="results file", force=True)
    assert replaced.update is False and replaced.existed
    assert OutputPlan("t").file(ours, "--out", ours=check, force=True).update is False  # --force: replace outright
    with pytest.raises(OutputRefused, match="must exist already.*identify first"):
        OutputPlan("t").file(tmp_path / "none.yaml", "--out", ours=check, must_exist="identify first")
    with pytest.raises(OutputRefused, match="not a results file of rig"):
        OutputPlan("t").file(other, "--out", ours=check, kind="results file", must_exist="x", force=True)


def test_missing_folders_are_created_and_said(data, tmp_path):
    said = []
    plan = OutputPlan("test", [data], say=said.append)
    plan.file("a/b/c/out.yaml", "--out")
    assert (tmp_path / "a" / "b" / "c").is_dir()
    assert said == ["created the folder a/b/c"]  # the folder the file goes into (review finding 24)
    plan.folder("figs/x", "--plots")
    assert (tmp_path / "figs" / "x").is_dir() and said[-1] == "created the folder figs/x"
    said.clear()
    OutputPlan("test", [data], say=said.append).file("sub/out.yaml", "--out")
    assert said == []


def test_no_folder_is_created_while_an_input_is_missing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    OutputPlan("test", ["missing.csv"], say=lambda _t: None).file("a/out.yaml", "--out")
    OutputPlan("test", ["missing.csv"], say=lambda _t: None).folder("figs", "--plots")
    assert not (tmp_path / "a").exists() and not (tmp_path / "figs").exists()


def test_a_file_in_the_way_of_a_folder_and_a_folder_in_the_way_of_a_file(data, tmp_path):
    with pytest.raises(OutputRefused, match="sub/rec.csv is a file, not a folder"):
        OutputPlan("t").file("sub/rec.csv/out.yaml", "--out")
    with pytest.raises(OutputRefused, match="is a folder; give a file name"):
        OutputPlan("t").file("sub", "--out", force=True)
    with pytest.raises(OutputRefused, match="is a file, not a folder"):
        OutputPlan("t").folder("sub/rec.csv", "--plots")


def test_two_outputs_of_one_command_are_never_one_file(data):
    plan = OutputPlan("t", [data])
    plan.file("out.yaml", "--out")
    with pytest.raises(OutputRefused, match="--out writes that file already"):
        plan.file("./out.yaml", "--out")
    plan = OutputPlan("t", [data])
    plan.file("figs/report.md", "--out")
    with pytest.raises(OutputRefused, match="--out figs/report.md is written there too"):
        plan.folder("figs", "--report", writes=("report.md", "*.png"))


def test_a_folder_may_not_hold_an_input_of_a_name_it_writes(data, tmp_path):
    picture = tmp_path / "sub" / "envelope.png"
    picture.write_bytes(b"png")
    with pytest.raises(OutputRefused, match="holds the input .*envelope.png"):
        OutputPlan("t", [picture]).folder("sub", "--report", writes=("*.png",))
    assert OutputPlan("t", [data]).folder("sub", "--report", writes=("*.png",)).resolve() == tmp_path / "sub"


def test_standard_output_is_refused_where_a_file_is_needed(data):
    with pytest.raises(OutputRefused, match="standard output"):
        OutputPlan("t", [data]).file("-", "--out")
